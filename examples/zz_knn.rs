use hashbeam::datasets::Dataset;
use hashbeam::index::{DensityRadius, density_radii};
fn main() {
    let n: usize = std::env::args().nth(1).unwrap().parse().unwrap();
    let s = Dataset::Clustered.generate(n, 1);
    let c: Vec<_> = s.iter().map(|s| s.center).collect();
    let t = std::time::Instant::now();
    let r = density_radii(
        &c,
        &DensityRadius {
            k: 16,
            r_min: 1e-6,
            r_max: 0.1,
        },
    )
    .unwrap();
    let dt = t.elapsed().as_secs_f64();
    let mean_a = s.iter().map(|s| s.radius as f64).sum::<f64>() / n as f64;
    let mean_k = r.iter().map(|&r| r as f64).sum::<f64>() / n as f64;
    let ratio: Vec<f64> = s
        .iter()
        .zip(&r)
        .map(|(s, &r)| r as f64 / s.radius as f64)
        .collect();
    let mut rs = ratio.clone();
    rs.sort_by(f64::total_cmp);
    println!(
        "n {n}: knn {dt:.2} s, mean analytic {mean_a:.4e}, mean knn {mean_k:.4e}, ratio p10 {:.3} p50 {:.3} p90 {:.3}",
        rs[n / 10],
        rs[n / 2],
        rs[9 * n / 10]
    );
}
