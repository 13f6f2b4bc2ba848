//! Build time, memory and per-query cost of the `grid` and `bvh` baselines (and any other
//! implemented structure) on one built-in dataset, single-threaded queries.
//!
//! ```text
//! cargo run --release --example index_baselines -- [DATASET] [SIZE] [QUERIES] [KINDS]
//! cargo run --release --example index_baselines -- clustered 1000000 200000 grid,bvh
//! ```
//!
//! Point queries sit near random sphere centres (inside the ball about 3/4 of the time);
//! segments start at random points of the unit cube in random directions, with lengths
//! of 2 mean radii, a quarter of the extent and the whole extent. Every structure gets the
//! same queries in the same order; each stream runs 3 times and the fastest is printed,
//! timed by the query thread's on-CPU time (Linux `schedstat`; wall time elsewhere), so
//! that other processes on a shared machine do not inflate the figures. Build times are
//! wall times.
//! Environment: `GRID_SCALES=0.5,1,2` also builds the
//! grid at other cell scales, `BVH_LEAVES=4,8,16` the BVH at other leaf sizes.

use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, QueryCounts, SphereIndex};
use hashbeam::math::Vec3;
use hashbeam::sampling::{Rng, stream, uniform_sphere};
use std::hint::black_box;
use std::time::Instant;

/// Timed repetitions of every query stream; the minimum is reported (the machine is
/// shared, and the minimum is the least disturbed run).
const REPEATS: usize = 3;

fn min_of(n: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..n).map(|_| f()).fold(f64::INFINITY, f64::min)
}

/// A clock for the query loops: this thread's on-CPU time from
/// `/proc/thread-self/schedstat` where Linux provides it (so that other processes on a
/// shared machine do not inflate the figures), else wall time.
struct Clock {
    cpu: Option<u64>,
    wall: Instant,
}

fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

impl Clock {
    fn start() -> Self {
        Clock {
            cpu: thread_cpu_ns(),
            wall: Instant::now(),
        }
    }

    /// Nanoseconds since `start`.
    fn ns(&self) -> f64 {
        match (self.cpu, thread_cpu_ns()) {
            (Some(a), Some(b)) => (b - a) as f64,
            _ => self.wall.elapsed().as_secs_f64() * 1e9,
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dataset: Dataset = args
        .first()
        .map_or(Ok(Dataset::Clustered), |s| s.parse())
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2)
        });
    let size: usize = args
        .get(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let queries: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let kinds = args
        .get(3)
        .map_or(Ok(vec![IndexKind::Grid, IndexKind::Bvh]), |s| {
            IndexKind::parse_list(s)
        })
        .unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2)
        });
    let parse_list = |var: &str| -> Vec<String> {
        std::env::var(var)
            .map(|v| v.split(',').map(str::to_string).collect())
            .unwrap_or_default()
    };

    let t = Instant::now();
    let spheres = dataset.generate(size, 1);
    let gen_ms = t.elapsed().as_secs_f64() * 1e3;
    let mean_r = spheres.iter().map(|s| s.radius as f64).sum::<f64>() / size.max(1) as f64;
    println!(
        "dataset {dataset} n={size} (generated in {gen_ms:.0} ms, mean radius {mean_r:.3e}), \
         {queries} queries each, {} rayon threads for the build, 1 for queries",
        rayon::current_num_threads()
    );

    let mut r = Rng::keyed(&[1, stream::QUERY]);
    let points: Vec<Vec3> = (0..queries)
        .map(|_| {
            let s = spheres[r.below(size as u32) as usize];
            s.center + uniform_sphere(r.uniform2()) * s.radius * 1.33 * r.uniform().cbrt()
        })
        .collect();
    let lengths = [2.0 * mean_r as f32, 0.25, 1.0];
    let segments: Vec<[(Vec3, Vec3); 1]> = (0..queries)
        .map(|_| {
            let o = Vec3::new(r.uniform(), r.uniform(), r.uniform());
            [(o, uniform_sphere(r.uniform2()))]
        })
        .collect();

    let mut configs: Vec<(IndexKind, BuildOptions, String)> = Vec::new();
    for &k in &kinds {
        configs.push((k, BuildOptions::default(), "default".into()));
        if k == IndexKind::Grid {
            for s in parse_list("GRID_SCALES") {
                let Ok(v) = s.parse::<f32>() else { continue };
                let o = BuildOptions {
                    grid_cell_scale: v,
                    ..BuildOptions::default()
                };
                configs.push((k, o, format!("cell_scale={v}")));
            }
        }
        if k == IndexKind::Bvh {
            for s in parse_list("BVH_LEAVES") {
                let Ok(v) = s.parse::<usize>() else { continue };
                let o = BuildOptions {
                    max_leaf: v,
                    ..BuildOptions::default()
                };
                configs.push((k, o, format!("max_leaf={v}")));
            }
        }
    }

    println!(
        "{:<9} {:<15} {:>9} {:>8} {:>7} | {:>9} {:>7} {:>7} {:>7} | {:>6} {:>10} {:>10} {:>8}",
        "index",
        "options",
        "build ms",
        "MB",
        "B/sph",
        "point ns",
        "hits",
        "tests",
        "visits",
        "seg",
        "ns",
        "hits",
        "tests/hit"
    );
    for (kind, opts, label) in configs {
        let t = Instant::now();
        let idx = match Index::build(kind, &spheres, &opts) {
            Ok(i) => i,
            Err(e) => {
                println!("{kind:<9} {label:<15} build failed: {e}");
                continue;
            }
        };
        let build_ms = t.elapsed().as_secs_f64() * 1e3;
        let st = idx.stats();
        let mb = st.bytes as f64 / 1e6;
        let bps = st.bytes as f64 / size.max(1) as f64;

        // warm-up, then timed run without counters, then a counted run
        let mut sink = 0u64;
        for &p in points.iter().take(queries / 10) {
            idx.covering(p, |i| sink += i as u64);
        }
        let point_ns = min_of(REPEATS, || {
            let t = Clock::start();
            for &p in &points {
                idx.covering(p, |i| sink += i as u64);
            }
            t.ns() / queries as f64
        });
        let mut pc = QueryCounts::default();
        for &p in &points {
            idx.covering_counted(p, &mut pc, |_| {});
        }
        let mut first = true;
        for (li, &len) in lengths.iter().enumerate() {
            let seg_ns = min_of(REPEATS, || {
                let t = Clock::start();
                for s in &segments {
                    let (o, d) = s[0];
                    idx.crossing(o, d, 0.0, len, |h| sink += h.index as u64);
                }
                t.ns() / queries as f64
            });
            let mut sc = QueryCounts::default();
            for s in &segments {
                let (o, d) = s[0];
                idx.crossing_counted(o, d, 0.0, len, &mut sc, |_| {});
            }
            let q = queries as f64;
            let seg_label = ["2r", "1/4", "1"][li];
            if first {
                println!(
                    "{:<9} {:<15} {:>9.0} {:>8.1} {:>7.1} | {:>9.0} {:>7.2} {:>7.1} {:>7.1} | {:>6} {:>10.0} {:>10.2} {:>8.2}",
                    kind.name(),
                    label,
                    build_ms,
                    mb,
                    bps,
                    point_ns,
                    pc.hits as f64 / q,
                    pc.tested as f64 / q,
                    pc.visited as f64 / q,
                    seg_label,
                    seg_ns,
                    sc.hits as f64 / q,
                    sc.tested as f64 / sc.hits.max(1) as f64,
                );
                first = false;
            } else {
                println!(
                    "{:<9} {:<15} {:>9} {:>8} {:>7} | {:>9} {:>7} {:>7} {:>7} | {:>6} {:>10.0} {:>10.2} {:>8.2}",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    "",
                    seg_label,
                    seg_ns,
                    sc.hits as f64 / q,
                    sc.tested as f64 / sc.hits.max(1) as f64,
                );
            }
        }
        let details: Vec<String> = st.details.iter().map(|(k, v)| format!("{k}={v}")).collect();
        println!(
            "          depth={} nodes/cells={} {}",
            st.depth,
            st.nodes,
            details.join(" ")
        );
        black_box(sink);
    }
}
