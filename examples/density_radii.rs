//! The density radii's neighbour search (`hashbeam::index::density_radii`, the crate's
//! kd-tree with bounded queries) against kiddo's `ImmutableKdTree` with unbounded
//! `nearest_n` queries in the same Morton order (the implementation it replaced), on
//! photon maps or built-in datasets: interleaved rounds, the median time of each, their
//! ratio, and whether the radii are bit-identical.
//!
//! ```text
//! cargo run --release --example density_radii -- K R_MAX ROUNDS INPUT...
//! ```
//!
//! `INPUT`: a PLY file of spheres (`x y z radius`; the centres are used) or
//! `DATASET:N` (uniform, clustered, beam, plane, filament). `R_MAX` may be `inf`.
//! `RAYON_NUM_THREADS=1` times one thread.
use hashbeam::bench::report::median;
use hashbeam::datasets::Dataset;
use hashbeam::index::morton::morton_order;
use hashbeam::index::{DensityRadius, density_radii};
use hashbeam::math::Vec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::num::NonZeroUsize;
use std::time::Instant;

/// The replaced implementation: unbounded exact k-NN per centre, Morton order.
fn kiddo_radii(centers: &[Vec3], opt: &DensityRadius) -> Vec<f32> {
    let points: Vec<[f32; 3]> = centers.iter().map(|c| c.to_array()).collect();
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&points).expect("tree");
    let k = NonZeroUsize::new(opt.k.min(points.len()).max(1)).expect("k");
    let order = morton_order(centers.len(), |i| centers[i]);
    let sorted: Vec<f32> = order
        .par_iter()
        .map(|&i| {
            let found = tree
                .query(&points[i as usize])
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .execute();
            let d = found.iter().fold(0.0f32, |m, r| m.max(r.distance));
            d.sqrt().max(opt.r_min).min(opt.r_max)
        })
        .collect();
    let mut radii = vec![0.0; points.len()];
    for (&i, r) in order.iter().zip(sorted) {
        radii[i as usize] = r;
    }
    radii
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: density_radii K R_MAX ROUNDS INPUT...");
        std::process::exit(2);
    }
    let k: usize = a[1].parse().expect("K");
    let r_max: f32 = a[2].parse().expect("R_MAX");
    let rounds: usize = a[3].parse().expect("ROUNDS");
    let opt = DensityRadius {
        k,
        r_min: 0.0,
        r_max,
    };
    println!(
        "{:<40} {:>8} {:>11} {:>11} {:>7}  identical",
        "input", "centres", "crate ms", "kiddo ms", "speedup"
    );
    for input in &a[4..] {
        let centers: Vec<Vec3> = match input.split_once(':') {
            Some((d, n)) if !input.ends_with(".ply") => {
                let d: Dataset = d.parse().expect("dataset");
                let n = n.parse::<f64>().expect("N") as usize;
                d.generate(n, 1).iter().map(|s| s.center).collect()
            }
            _ => hashbeam::ply::read_ply(std::path::Path::new(input))
                .expect("PLY")
                .spheres
                .iter()
                .map(|s| s.center)
                .collect(),
        };
        let (mut tc, mut tk) = (Vec::new(), Vec::new());
        let (mut ours, mut theirs) = (Vec::new(), Vec::new());
        for round in 0..rounds {
            // alternate which goes first
            for j in 0..2 {
                let t = Instant::now();
                if (round + j) % 2 == 0 {
                    ours = density_radii(&centers, &opt).expect("radii");
                    tc.push(t.elapsed().as_secs_f64() * 1e3);
                } else {
                    theirs = kiddo_radii(&centers, &opt);
                    tk.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
        }
        let same = ours
            .iter()
            .zip(&theirs)
            .filter(|(x, y)| x.to_bits() == y.to_bits())
            .count();
        let ratios: Vec<f64> = tk.iter().zip(&tc).map(|(k, c)| k / c).collect();
        let name = input.rsplit('/').next().unwrap_or(input);
        println!(
            "{:<40} {:>8} {:>11.1} {:>11.1} {:>6.2}x  {same}/{}",
            name,
            centers.len(),
            median(&tc),
            median(&tk),
            median(&ratios),
            centers.len()
        );
    }
}
