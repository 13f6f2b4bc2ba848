//! Index developers' comparison on the bench's own query streams: structures (with
//! per-structure options) answer the same coherent streams as `hashbeam bench`, in
//! interleaved rounds; the ratio column is the median over rounds of the first row's
//! time over each row's (robust on a shared, noisy machine).
//!
//! ```text
//! cargo run --release --example ht_cmp -- N DATASET SETS ROUNDS [QUERIES=20000]
//! ```
//!
//! `DATASET` may be a PLY file of spheres (its first `N` are used).
//! `SETS`: comma-separated of point, short, quarter, whole (or `all`). Rows come from
//! `SPECS` (default `kdtree;hashtree`): `;`-separated `kind[,key=value...]` with keys
//! leaf, load, cell (grid cell scale), tuned (1 = start from
//! `BuildOptions::tuned(kind)`, the default; 0 = `BuildOptions::default()`) and the
//! hashtree's ratio (level ratio), factor (cell factor), classes (0: no radius classes), spread (block spread), share (min level share), sparse / cap (the sparse joins), tree (`tree_cells`: `inf` for segments by the levels). `packet=1` answers the segment sets in packets of 8
//! consecutive (coherent: tile-ordered) queries with `crossing_packet` (ns/q stays per
//! segment). `ONLY=k` runs the
//! `k`-th row alone (for profilers: one build, one counted pass, `ROUNDS` timed passes).
//! `ORDER=shuffled` uses the streams' shuffled order (the bench's `shuf` columns).
use hashbeam::bench::streams::{QueryStreams, SegmentLength, SegmentQuery};
use hashbeam::datasets::Dataset;
use hashbeam::index::{
    BuildOptions, HashTree, HashTreeParams, Index, IndexKind, PACKET, PacketRay, QueryCounts,
    Sphere, SphereIndex,
};
use hashbeam::math::Vec3;
use std::time::Instant;

struct Spec {
    name: String,
    kind: IndexKind,
    opts: BuildOptions,
    params: Option<HashTreeParams>,
    /// Segments answered as packets of 8 consecutive queries (`packet=1`).
    packet: bool,
}

fn parse_spec(s: &str) -> Spec {
    let mut it = s.split(',');
    let kind: IndexKind = it.next().expect("kind").trim().parse().expect("kind");
    let kv: Vec<(String, String)> = it
        .map(|x| {
            let (k, v) = x.split_once('=').expect("key=value");
            (k.trim().to_string(), v.trim().to_string())
        })
        .collect();
    let tuned = kv.iter().all(|(k, v)| k != "tuned" || v != "0");
    let mut opts = if tuned {
        BuildOptions::tuned(kind)
    } else {
        BuildOptions::default()
    };
    let mut params: Option<HashTreeParams> = None;
    let mut packet = false;
    for (k, v) in &kv {
        let p = || -> HashTreeParams { HashTreeParams::default() };
        match k.as_str() {
            "tuned" => {}
            "packet" => packet = v != "0",
            "leaf" => opts.max_leaf = v.parse().unwrap(),
            "load" => opts.table_load = v.parse().unwrap(),
            "cell" => opts.grid_cell_scale = v.parse().unwrap(),
            _ => {
                let pp = params.get_or_insert_with(p);
                match k.as_str() {
                    "ratio" => pp.level_ratio = v.parse().unwrap(),
                    "factor" => pp.cell_factor = v.parse().unwrap(),
                    "classes" => pp.radius_classes = v != "0",
                    "spread" => pp.block_spread = v.parse().unwrap(),
                    "run" => pp.run_spread = v.parse().unwrap(),
                    "share" => pp.min_level_share = v.parse().unwrap(),
                    "median" => pp.median_blocks = v != "0",
                    "sparse" => pp.sparse_refs = v.parse().unwrap(),
                    "cap" => pp.sparse_cap = v.parse().unwrap(),
                    "tree" => pp.tree_cells = v.parse().unwrap(),
                    _ => panic!("unknown key {k}"),
                }
            }
        }
    }
    Spec {
        name: s.to_string(),
        kind,
        opts,
        params,
        packet,
    }
}

fn build(sp: &Spec, s: &[Sphere]) -> Index {
    match sp.params {
        Some(p) => Index::Hashtree(Box::new(HashTree::build_with(s, &sp.opts, &p).unwrap())),
        None => Index::build(sp.kind, s, &sp.opts).unwrap(),
    }
}

enum Set<'a> {
    Points(&'a [Vec3]),
    Segs(&'a [SegmentQuery]),
}

fn pass(ix: &Index, packet: bool, set: &Set, c: Option<&mut QueryCounts>) -> (f64, u64) {
    let t = Instant::now();
    let mut sum = 0u64;
    let mut cc = QueryCounts::default();
    let counted = c.is_some();
    match set {
        Set::Points(ps) => {
            for &p in ps.iter() {
                if counted {
                    ix.covering_counted(p, &mut cc, |i| sum = sum.wrapping_add(i as u64))
                } else {
                    ix.covering(p, |i| sum = sum.wrapping_add(i as u64))
                }
            }
        }
        Set::Segs(qs) if packet => {
            for ch in qs.chunks(PACKET) {
                let mut rays = [PacketRay::new(Vec3::ZERO, Vec3::ZERO, 0.0, 0.0); PACKET];
                for (r, q) in rays.iter_mut().zip(ch) {
                    *r = PacketRay::new(q.origin, q.dir, q.t_min, q.t_max);
                }
                let rays = &rays[..ch.len()];
                let f = |_: usize, h: hashbeam::index::CrossingHit| {
                    sum = sum
                        .wrapping_add(h.index as u64)
                        .wrapping_add((h.t_proj.to_bits() ^ h.dist_sq.to_bits()) as u64)
                };
                if counted {
                    ix.crossing_packet_counted(rays, &mut cc, f)
                } else {
                    ix.crossing_packet(rays, f)
                }
            }
        }
        Set::Segs(qs) => {
            for q in qs.iter() {
                let f = |h: hashbeam::index::CrossingHit| {
                    sum = sum
                        .wrapping_add(h.index as u64)
                        .wrapping_add((h.t_proj.to_bits() ^ h.dist_sq.to_bits()) as u64)
                };
                if counted {
                    ix.crossing_counted(q.origin, q.dir, q.t_min, q.t_max, &mut cc, f)
                } else {
                    ix.crossing(q.origin, q.dir, q.t_min, q.t_max, f)
                }
            }
        }
    }
    let n = match set {
        Set::Points(p) => p.len(),
        Set::Segs(q) => q.len(),
    };
    if let Some(c) = c {
        *c = cc;
    }
    (
        t.elapsed().as_secs_f64() * 1e9 / n as f64,
        std::hint::black_box(sum),
    )
}

/// The dataset, cached as raw `f32`s under `/tmp/ht_cmp_cache` (generation dominates a
/// run under valgrind).
fn spheres(d: Dataset, n: usize) -> Vec<Sphere> {
    let path = format!("/tmp/ht_cmp_cache/{d}_{n}.f32");
    if let Ok(b) = std::fs::read(&path)
        && b.len() == n * 16
    {
        return b
            .chunks_exact(16)
            .map(|c| {
                let f = |k: usize| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap());
                Sphere::new(Vec3::new(f(0), f(1), f(2)), f(3))
            })
            .collect();
    }
    let s = d.generate(n, 1);
    let mut b = Vec::with_capacity(n * 16);
    for x in &s {
        for v in [x.center.x, x.center.y, x.center.z, x.radius] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    let _ = std::fs::create_dir_all("/tmp/ht_cmp_cache");
    let _ = std::fs::write(&path, b);
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: ht_cmp N DATASET SETS ROUNDS [QUERIES]");
        std::process::exit(2);
    }
    let n: usize = a[1].parse().expect("N");
    let ply = a[2].ends_with(".ply");
    let d: Dataset = if ply {
        Dataset::Uniform
    } else {
        a[2].parse().expect("dataset")
    };
    // a PLY input is named by its file, not by the placeholder dataset
    let label = if ply {
        std::path::Path::new(&a[2])
            .file_stem()
            .map_or_else(|| a[2].clone(), |s| s.to_string_lossy().into_owned())
    } else {
        d.to_string()
    };
    let sets: Vec<String> = if a[3] == "all" {
        ["point", "short", "quarter", "whole"]
            .map(String::from)
            .to_vec()
    } else {
        a[3].split(',').map(String::from).collect()
    };
    let rounds: usize = a[4].parse().expect("rounds");
    let nq: usize = a
        .get(5)
        .map(|x| x.parse().expect("queries"))
        .unwrap_or(20000);
    let specs: Vec<Spec> = std::env::var("SPECS")
        .unwrap_or_else(|_| "kdtree;hashtree".into())
        .split(';')
        .filter(|x| !x.trim().is_empty())
        .map(parse_spec)
        .collect();
    let only: Option<usize> = std::env::var("ONLY").ok().map(|x| x.parse().expect("ONLY"));
    let s = if ply {
        let mut v = hashbeam::ply::read_ply(std::path::Path::new(&a[2]))
            .expect("PLY")
            .spheres;
        v.truncate(n.max(1));
        v
    } else {
        spheres(d, n)
    };
    let st = QueryStreams::generate(&s, nq, 1);
    let rows: Vec<usize> = match only {
        Some(k) => vec![k],
        None => (0..specs.len()).collect(),
    };
    // BUILDS=k: every row built k times more, the rows alternating; the median and the
    // range of the k builds are printed, and each row's over the first row's
    let builds: usize = std::env::var("BUILDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    if builds > 0 {
        let mut ms = vec![Vec::new(); rows.len()];
        for _ in 0..builds {
            for (j, &k) in rows.iter().enumerate() {
                let t = Instant::now();
                let ix = build(&specs[k], &s);
                ms[j].push(t.elapsed().as_secs_f64() * 1e3);
                drop(ix);
            }
        }
        let med = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let m0 = med(&mut ms[0].clone());
        for (j, &k) in rows.iter().enumerate() {
            let m = med(&mut ms[j]);
            println!(
                "{label} {n}: {:<40} {builds} builds: median {m:>8.2} ms, range {:.2}-{:.2}, x first {:.2}",
                specs[k].name,
                ms[j][0],
                ms[j][builds - 1],
                m / m0
            );
        }
    }
    let mut idx = Vec::new();
    for &k in &rows {
        let t = Instant::now();
        let ix = build(&specs[k], &s);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "{label} {n}: {:<40} build {:>8.1} ms {:>7.1} MB",
            specs[k].name,
            ms,
            ix.stats().bytes as f64 / 1e6
        );
        if std::env::var("DETAILS").is_ok() {
            for (k, v) in &ix.stats().details {
                if v.len() < 200 {
                    println!("    {k}: {v}");
                }
            }
        }
        idx.push(ix);
    }
    let shuffled = std::env::var("ORDER").is_ok_and(|o| o == "shuffled");
    fn pick(s: &hashbeam::bench::streams::Stream<SegmentQuery>, shuffled: bool) -> &[SegmentQuery] {
        if shuffled { &s.shuffled } else { &s.coherent }
    }
    for name in &sets {
        let set = match name.as_str() {
            "point" if shuffled => Set::Points(&st.points.shuffled),
            "point" => Set::Points(&st.points.coherent),
            "short" => Set::Segs(pick(st.segments(SegmentLength::Short), shuffled)),
            "quarter" => Set::Segs(pick(st.segments(SegmentLength::Quarter), shuffled)),
            "whole" => Set::Segs(pick(st.segments(SegmentLength::Whole), shuffled)),
            _ => panic!("set {name}"),
        };
        let mut sums = Vec::new();
        let mut counts = Vec::new();
        for ix in &idx {
            let mut c = QueryCounts::default();
            let (_, sum) = pass(ix, specs[rows[sums.len()]].packet, &set, Some(&mut c));
            sums.push(sum);
            counts.push(c);
        }
        let mut times = vec![Vec::new(); idx.len()];
        let mut ratios = vec![Vec::new(); idx.len()];
        for _ in 0..rounds {
            let t: Vec<f64> = idx
                .iter()
                .zip(&rows)
                .map(|(ix, &k)| pass(ix, specs[k].packet, &set, None).0)
                .collect();
            for k in 0..t.len() {
                times[k].push(t[k]);
                ratios[k].push(t[0] / t[k]);
            }
        }
        for (j, &k) in rows.iter().enumerate() {
            let c = counts[j];
            let q = nq as f64;
            println!(
                "  {name:<8} {:<40} {:>8.1} ns/q  x{:<5.2} vis/q {:>7.1} tests/q {:>7.1} hits/q {:>6.1} t/hit {:>5.2}{}",
                specs[k].name,
                median(times[j].clone()),
                median(ratios[j].clone()),
                c.visited as f64 / q,
                c.tested as f64 / q,
                c.hits as f64 / q,
                c.tested as f64 / c.hits.max(1) as f64,
                if sums[j] == sums[0] {
                    ""
                } else {
                    "  RESULTS DIFFER"
                }
            );
        }
    }
}
