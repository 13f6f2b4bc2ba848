//! Quick side-by-side measurement of `kdtree` and `hashtree` (the `hashbeam bench`
//! command is the full tool; this is the index developers' loop).
//!
//! ```text
//! cargo run --release --example index_quick -- [N=1000000] [datasets=uniform,clustered,beam,plane] [reps=5]
//! ```
//!
//! Rows: `kdtree` at the default leaf size 8 (the baseline) and at 16 (its best measured
//! leaf size), `hashtree` at the defaults, and the `HT_VARIANTS` hashtree variants
//! (`HT_VARIANTS="factor=2;depth=6"`: keys big, auto, fixed, absorb, budget, depth, leaf,
//! factor, load). Ratios are kdtree time / hashtree time from the same run.
//!
//! Spheres: `Dataset::generate(N, 1)`. Point queries: 100 000 points in the balls of
//! random spheres, sorted along a Morton curve (spatially coherent). Segment queries:
//! rays of a pinhole camera looking at the data, 64x64-pixel tiles in raster order, clipped
//! to the centre box; per ray a segment of length 2 mean radii, 1/4 of the extent or the
//! whole extent, starting at a random point of the chord. Every structure gets the same
//! queries in the same order, single-threaded; each timing is the median of `reps` runs
//! after one warm-up run. Tests per hit come from a separate counted run.

use hashbeam::datasets::Dataset;
use hashbeam::index::{
    BuildOptions, HashTree, HashTreeParams, Index, IndexKind, QueryCounts, Sphere, SphereIndex,
};
use hashbeam::math::{Aabb, Vec3};
use hashbeam::sampling::{Rng, uniform_sphere};
use std::time::Instant;

type Seg = (Vec3, Vec3, f32, f32);

fn morton(p: Vec3, lo: Vec3, ext: Vec3) -> u64 {
    let q = |x: f32, l: f32, e: f32| (((x - l) / e.max(1e-30)).clamp(0.0, 1.0) * 1023.0) as u64;
    let spread = |mut v: u64| {
        let mut r = 0u64;
        for b in 0..10 {
            r |= (v & 1) << (3 * b);
            v >>= 1;
        }
        r
    };
    spread(q(p.x, lo.x, ext.x))
        | spread(q(p.y, lo.y, ext.y)) << 1
        | spread(q(p.z, lo.z, ext.z)) << 2
}

fn bounds(s: &[Sphere]) -> Aabb {
    let mut b = Aabb::EMPTY;
    for x in s {
        b.grow(x.center);
    }
    b
}

fn point_queries(s: &[Sphere], n: usize) -> Vec<Vec3> {
    let b = bounds(s);
    let mut pts: Vec<Vec3> = (0..n)
        .map(|i| {
            let mut r = Rng::keyed(&[91, i as u64]);
            let sp = s[r.below(s.len() as u32) as usize];
            sp.center + uniform_sphere(r.uniform2()) * sp.radius * r.uniform().cbrt()
        })
        .collect();
    pts.sort_by_key(|p| morton(*p, b.min, b.extent()));
    pts
}

fn segment_queries(s: &[Sphere], len: f32, res: usize) -> Vec<Seg> {
    let b = bounds(s);
    let c = b.center();
    let ext = b.extent().max_element();
    let eye = c + Vec3::new(0.3, -1.0, 0.45).normalize() * ext * 1.6;
    let fwd = (c - eye).normalize();
    let right = fwd.cross(Vec3::Z).normalize();
    let up = right.cross(fwd);
    let half = 0.45f32;
    let pad = Vec3::splat(ext * 1e-3);
    let box_ = Aabb {
        min: b.min - pad,
        max: b.max + pad,
    };
    let tile = 64;
    let mut out = Vec::with_capacity(res * res);
    for ty in (0..res).step_by(tile) {
        for tx in (0..res).step_by(tile) {
            for y in ty..(ty + tile).min(res) {
                for x in tx..(tx + tile).min(res) {
                    let u = ((x as f32 + 0.5) / res as f32 * 2.0 - 1.0) * half;
                    let v = ((y as f32 + 0.5) / res as f32 * 2.0 - 1.0) * half;
                    let d = (fwd + right * u + up * v).normalize();
                    let Some((ta, tb)) = box_.clip(eye, d.recip(), 0.0, f32::INFINITY) else {
                        out.push((eye, d, 0.0, len));
                        continue;
                    };
                    let mut r = Rng::keyed(&[92, (y * res + x) as u64]);
                    let t0 = ta + r.uniform() * ((tb - ta) - len).max(0.0);
                    out.push((eye, d, t0, t0 + len));
                }
            }
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

struct Row {
    name: String,
    build_ms: f64,
    mb: f64,
    ns: Vec<f64>,
    tph: Vec<f64>,
    sums: Vec<u64>,
}

fn run<I: SphereIndex>(
    idx: &I,
    pts: &[Vec3],
    segs: &[Vec<Seg>],
    reps: usize,
) -> (Vec<f64>, Vec<f64>, Vec<u64>) {
    let mut ns = Vec::new();
    let mut tph = Vec::new();
    let mut sums = Vec::new();
    // points
    let mut c = QueryCounts::default();
    let mut sum = 0u64;
    for &p in pts {
        idx.covering_counted(p, &mut c, |i| sum = sum.wrapping_add(i as u64));
    }
    tph.push(c.tested as f64 / c.hits.max(1) as f64);
    if std::env::var("HT_DETAILS").is_ok() {
        let q = pts.len() as f64;
        eprintln!(
            "  points: visited {:.1} tested {:.1} hits {:.1} per query",
            c.visited as f64 / q,
            c.tested as f64 / q,
            c.hits as f64 / q
        );
    }
    sums.push(sum);
    let mut times = Vec::new();
    for _ in 0..=reps {
        let t = Instant::now();
        let mut s = 0u64;
        for &p in pts {
            idx.covering(p, |i| s = s.wrapping_add(i as u64));
        }
        std::hint::black_box(s);
        times.push(t.elapsed().as_secs_f64() * 1e9 / pts.len() as f64);
    }
    times.remove(0);
    ns.push(median(times));
    for set in segs {
        let mut c = QueryCounts::default();
        let mut sum = 0u64;
        for &(o, d, a, b) in set {
            idx.crossing_counted(o, d, a, b, &mut c, |h| {
                sum = sum.wrapping_add(h.index as u64)
            });
        }
        tph.push(c.tested as f64 / c.hits.max(1) as f64);
        if std::env::var("HT_DETAILS").is_ok() {
            let q = set.len() as f64;
            eprintln!(
                "  segments: visited {:.1} tested {:.1} hits {:.1} per query",
                c.visited as f64 / q,
                c.tested as f64 / q,
                c.hits as f64 / q
            );
        }
        sums.push(sum);
        let mut times = Vec::new();
        for _ in 0..=reps {
            let t = Instant::now();
            let mut s = 0u64;
            for &(o, d, a, b) in set {
                idx.crossing(o, d, a, b, |h| s = s.wrapping_add(h.index as u64));
            }
            std::hint::black_box(s);
            times.push(t.elapsed().as_secs_f64() * 1e9 / set.len() as f64);
        }
        times.remove(0);
        ns.push(median(times));
    }
    (ns, tph, sums)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args
        .get(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let sets: Vec<Dataset> = args
        .get(2)
        .map(|s| s.split(',').map(|x| x.parse().expect("dataset")).collect())
        .unwrap_or(Dataset::BENCH.to_vec());
    let reps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    // extra hashtree variants: HT_VARIANTS="big=64,depth=16,fixed=0,leaf=8;..."
    let variants: Vec<(String, BuildOptions, HashTreeParams)> = std::env::var("HT_VARIANTS")
        .ok()
        .map(|v| {
            v.split(';')
                .filter(|s| !s.is_empty())
                .map(|spec| {
                    let mut o = BuildOptions::default();
                    let mut p = HashTreeParams::default();
                    for kv in spec.split(',') {
                        let (k, val) = kv.split_once('=').expect("k=v");
                        match k {
                            "big" => p.big_cells = val.parse().unwrap(),
                            "auto" => p.auto_table_depth = val.parse().unwrap(),
                            "fixed" => p.fixed_levels = val.parse().unwrap(),
                            "absorb" => p.absorb = val.parse().unwrap(),
                            "budget" => p.budget = val.parse().unwrap(),
                            "depth" => o.table_depth = val.parse().unwrap(),
                            "leaf" => o.max_leaf = val.parse().unwrap(),
                            "factor" => p.leaf_factor = val.parse().unwrap(),
                            "load" => o.table_load = val.parse().unwrap(),
                            _ => panic!("unknown key {k}"),
                        }
                    }
                    (format!("ht[{spec}]"), o, p)
                })
                .collect()
        })
        .unwrap_or_default();
    let kd_leaf: usize = std::env::var("KD_LEAF")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);

    println!(
        "n = {n}, single thread, median of {reps} runs after a warm-up; points sorted (Morton), segments in 64x64 tiles"
    );
    println!(
        "{:<10} {:<28} {:>9} {:>8} | {:>9} {:>6} | {:>9} {:>6} | {:>9} {:>6} | {:>9} {:>6}",
        "dataset",
        "structure",
        "build ms",
        "MB",
        "point ns",
        "t/hit",
        "seg2r ns",
        "t/hit",
        "seg1/4",
        "t/hit",
        "segfull",
        "t/hit"
    );
    for d in sets {
        let s = d.generate(n, 1);
        let mean_r = s.iter().map(|x| x.radius as f64).sum::<f64>() / n as f64;
        let ext = bounds(&s).extent().max_element();
        let pts = point_queries(&s, 100_000);
        let res = 150;
        let segs = vec![
            segment_queries(&s, 2.0 * mean_r as f32, res),
            segment_queries(&s, 0.25 * ext, res),
            segment_queries(&s, ext, res),
        ];
        let mut rows: Vec<Row> = Vec::new();
        let mut builds: Vec<(String, Box<dyn Fn() -> Index>)> = Vec::new();
        let s2 = s.clone();
        builds.push((
            format!("kdtree[leaf={kd_leaf}]"),
            Box::new(move || {
                let o = BuildOptions {
                    max_leaf: kd_leaf,
                    ..BuildOptions::default()
                };
                Index::build(IndexKind::Kdtree, &s2, &o).unwrap()
            }),
        ));
        let s5 = s.clone();
        builds.push((
            "kdtree[leaf=16]".into(),
            Box::new(move || {
                let o = BuildOptions {
                    max_leaf: 16,
                    ..BuildOptions::default()
                };
                Index::build(IndexKind::Kdtree, &s5, &o).unwrap()
            }),
        ));
        let s3 = s.clone();
        builds.push((
            "hashtree".into(),
            Box::new(move || {
                Index::build(IndexKind::Hashtree, &s3, &BuildOptions::default()).unwrap()
            }),
        ));
        for (name, o, p) in &variants {
            let s4 = s.clone();
            let (o, p) = (o.clone(), *p);
            builds.push((
                name.clone(),
                Box::new(move || {
                    Index::Hashtree(Box::new(HashTree::build_with(&s4, &o, &p).unwrap()))
                }),
            ));
        }
        let only = std::env::var("ONLY").ok();
        for (name, b) in builds {
            if let Some(o) = &only
                && !name.starts_with(o.as_str())
                && !name.starts_with("kdtree")
            {
                continue;
            }
            let t = Instant::now();
            let idx = b();
            let build_ms = t.elapsed().as_secs_f64() * 1e3;
            let st = idx.stats().clone();
            if std::env::var("HT_DETAILS").is_ok() {
                eprintln!("{name} on {d}: {:?}", st.details);
            }
            let (ns, tph, sums) = run(&idx, &pts, &segs, reps);
            rows.push(Row {
                name,
                build_ms,
                mb: st.bytes as f64 / 1e6,
                ns,
                tph,
                sums,
            });
        }
        for r in &rows {
            assert_eq!(
                r.sums, rows[0].sums,
                "{}: results differ from {}",
                r.name, rows[0].name
            );
            print!(
                "{:<10} {:<28} {:>9.1} {:>8.1}",
                d.name(),
                r.name,
                r.build_ms,
                r.mb
            );
            for k in 0..4 {
                print!(" | {:>9.1} {:>6.2}", r.ns[k], r.tph[k]);
            }
            println!();
        }
        for base in 0..2.min(rows.len()) {
            for r in rows.iter().skip(2) {
                print!(
                    "{:<10} {:<28} {:>18}",
                    d.name(),
                    format!("{} / {}", rows[base].name, r.name),
                    ""
                );
                for k in 0..4 {
                    print!(" | {:>9.2}x {:>5}", rows[base].ns[k] / r.ns[k], "");
                }
                println!();
            }
        }
    }
}
