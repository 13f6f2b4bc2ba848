//! Profiling aid: repeats one query set on one structure.
//! `ht_prof N dataset kind set reps` with set = point|seg2r|seg4|segfull.
use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, QueryCounts, SphereIndex};
use hashbeam::math::{Aabb, Vec3};
use hashbeam::sampling::{Rng, uniform_sphere};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a[1].parse().unwrap();
    let d: Dataset = a[2].parse().unwrap();
    let kind: IndexKind = a[3].parse().unwrap();
    let set = a[4].clone();
    let reps: usize = a[5].parse().unwrap();
    let s = d.generate(n, 1);
    let idx = Index::build(kind, &s, &BuildOptions::default()).unwrap();
    let mut b = Aabb::EMPTY;
    for x in &s { b.grow(x.center); }
    let ext = b.extent().max_element();
    let mean_r = s.iter().map(|x| x.radius).sum::<f32>() / n as f32;
    let len = match set.as_str() { "seg2r" => 2.0 * mean_r, "seg4" => 0.25 * ext, _ => ext };
    let mut c = QueryCounts::default();
    let t = std::time::Instant::now();
    let mut sum = 0u64;
    for rep in 0..reps {
        for i in 0..20000u64 {
            let mut r = Rng::keyed(&[7, i]);
            let p = b.min + b.extent() * Vec3::new(r.uniform(), r.uniform(), r.uniform());
            if set == "point" {
                let sp = s[r.below(n as u32) as usize];
                let p = sp.center + uniform_sphere(r.uniform2()) * sp.radius * r.uniform();
                if rep == 0 { idx.covering_counted(p, &mut c, |i| sum += i as u64) } else { idx.covering(p, |i| sum += i as u64) }
            } else {
                let dir = uniform_sphere(r.uniform2());
                if rep == 0 { idx.crossing_counted(p, dir, 0.0, len, &mut c, |h| sum += h.index as u64) } else { idx.crossing(p, dir, 0.0, len, |h| sum += h.index as u64) }
            }
        }
    }
    let q = (20000 * reps) as f64;
    println!("{kind} {set}: {:.1} ns/query; per query visited {:.1} tested {:.1} hits {:.1}; sum {sum}", t.elapsed().as_secs_f64() * 1e9 / q, c.visited as f64 / 2e4, c.tested as f64 / 2e4, c.hits as f64 / 2e4);
}
