//! Profiling aid: kdtree and hashtree on the same random queries, interleaved rounds,
//! median of per-round ratios (robust to a shared, noisy machine).
//! `ht_prof N dataset set rounds` with set = point|seg2r|seg4|segfull; `WARM=1` repeats
//! 64 queries (warm caches); `ONLY=kdtree|hashtree` runs one structure (for profilers).
use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, QueryCounts, SphereIndex};
use hashbeam::math::{Aabb, Vec3};
use hashbeam::sampling::{Rng, uniform_sphere};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a[1].parse().unwrap();
    let d: Dataset = a[2].parse().unwrap();
    let set = a[3].clone();
    let rounds: usize = a[4].parse().unwrap();
    let leaf: usize = std::env::var("LEAF")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let s = d.generate(n, 1);
    let opts = BuildOptions {
        max_leaf: leaf,
        ..BuildOptions::default()
    };
    let only = std::env::var("ONLY").ok();
    let kinds: Vec<IndexKind> = [IndexKind::Kdtree, IndexKind::Hashtree]
        .into_iter()
        .filter(|k| only.as_deref().is_none_or(|o| o == k.name()))
        .collect();
    let idx: Vec<Index> = kinds
        .iter()
        .map(|&k| Index::build(k, &s, &opts).unwrap())
        .collect();
    let mut b = Aabb::EMPTY;
    for x in &s {
        b.grow(x.center);
    }
    let ext = b.extent().max_element();
    let mean_r = s.iter().map(|x| x.radius).sum::<f32>() / n as f32;
    let len = match set.as_str() {
        "seg2r" => 2.0 * mean_r,
        "seg4" => 0.25 * ext,
        _ => ext,
    };
    let warm = std::env::var("WARM").is_ok();
    let nq = 20000u64;
    let run = |ix: &Index, c: Option<&mut QueryCounts>| -> (f64, u64) {
        let t = std::time::Instant::now();
        let mut sum = 0u64;
        let mut cc = QueryCounts::default();
        for i0 in 0..nq {
            let i = if warm { i0 % 64 } else { i0 };
            let mut r = Rng::keyed(&[7, i]);
            let p = b.min + b.extent() * Vec3::new(r.uniform(), r.uniform(), r.uniform());
            if set == "point" {
                let sp = s[r.below(n as u32) as usize];
                let p = sp.center + uniform_sphere(r.uniform2()) * sp.radius * r.uniform();
                if c.is_some() {
                    ix.covering_counted(p, &mut cc, |i| sum += i as u64)
                } else {
                    ix.covering(p, |i| sum += i as u64)
                }
            } else {
                let dir = uniform_sphere(r.uniform2());
                if c.is_some() {
                    ix.crossing_counted(p, dir, 0.0, len, &mut cc, |h| sum += h.index as u64)
                } else {
                    ix.crossing(p, dir, 0.0, len, |h| sum += h.index as u64)
                }
            }
        }
        if let Some(c) = c {
            *c = cc;
        }
        (t.elapsed().as_secs_f64() * 1e9 / nq as f64, sum)
    };
    let mut times = vec![Vec::new(); idx.len()];
    for (k, ix) in idx.iter().enumerate() {
        let mut c = QueryCounts::default();
        let (_, sum) = run(ix, Some(&mut c));
        let q = nq as f64;
        println!(
            "{} {set}: per query visited {:.1} tested {:.1} hits {:.1} (t/hit {:.2}); {:.1} MB; sum {sum}",
            kinds[k],
            c.visited as f64 / q,
            c.tested as f64 / q,
            c.hits as f64 / q,
            c.tested as f64 / c.hits.max(1) as f64,
            ix.stats().bytes as f64 / 1e6
        );
    }
    let mut ratios = Vec::new();
    for _ in 0..rounds {
        let t: Vec<f64> = idx.iter().map(|ix| run(ix, None).0).collect();
        for k in 0..t.len() {
            times[k].push(t[k]);
        }
        if t.len() == 2 {
            ratios.push(t[0] / t[1]);
        }
    }
    let med = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    for k in 0..idx.len() {
        println!("{}: median {:.1} ns/query", kinds[k], med(times[k].clone()));
    }
    if !ratios.is_empty() {
        println!(
            "kdtree/hashtree: median ratio {:.2}x over {rounds} rounds",
            med(ratios)
        );
    }
}
