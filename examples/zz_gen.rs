use hashbeam::datasets::Dataset;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let d: Dataset = a[1].parse().unwrap();
    let n: usize = a[2].parse().unwrap();
    let t = std::time::Instant::now();
    let s = d.generate(n, 1);
    println!(
        "{d} {n}: {:.2} s wall, mean r {:.4e}",
        t.elapsed().as_secs_f64(),
        s.iter().map(|s| s.radius as f64).sum::<f64>() / n as f64
    );
}
