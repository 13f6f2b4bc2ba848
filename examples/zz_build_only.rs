use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, SphereIndex};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let kind: IndexKind = a[1].parse().unwrap();
    let n: usize = a[2].parse().unwrap();
    let s = Dataset::Clustered.generate(n, 1);
    for _ in 0..a.get(3).and_then(|x| x.parse().ok()).unwrap_or(1) {
        let t = std::time::Instant::now();
        let i = Index::build(kind, &s, &BuildOptions::default()).unwrap();
        println!(
            "{kind} {:.0} ms {:.1} MB",
            t.elapsed().as_secs_f64() * 1e3,
            i.stats().bytes as f64 / 1e6
        );
    }
}
