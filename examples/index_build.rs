//! Builds one structure and prints its build time, memory and details:
//! `index_build KIND N DATASET` (for memory checks with `/usr/bin/time -v`).
use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, SphereIndex};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let kind: IndexKind = a[1].parse().expect("kind");
    let n: usize = a[2].parse().expect("N");
    let d: Dataset = a[3].parse().expect("dataset");
    let s = d.generate(n, 1);
    let t = std::time::Instant::now();
    let idx = Index::build(kind, &s, &BuildOptions::default()).expect("build");
    let st = idx.stats();
    println!(
        "{kind} {d} {n}: build {:.0} ms ({:.0} ms inside), {:.1} MB ({:.1} B/sphere), depth {}",
        t.elapsed().as_secs_f64() * 1e3,
        st.build_time.as_secs_f64() * 1e3,
        st.bytes as f64 / 1e6,
        st.bytes as f64 / n as f64,
        st.depth
    );
    for (k, v) in &st.details {
        if v.len() < 120 {
            println!("  {k}: {v}");
        }
    }
    let mut hits = 0u64;
    idx.covering(s[n / 2].center, |_| hits += 1);
    println!("  probe query: {hits} hits");
}
