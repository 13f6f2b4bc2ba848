//! Dumps the table structure of a hashtree (development aid).
use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, HashTree, HashTreeParams};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: usize = a[1].parse().unwrap();
    let d: Dataset = a[2].parse().unwrap();
    let big: u64 = a.get(3).map(|s| s.parse().unwrap()).unwrap_or(64);
    let s = d.generate(n, 1);
    let p = HashTreeParams { big_cells: big, ..Default::default() };
    let h = HashTree::build_with(&s, &BuildOptions::default(), &p).unwrap();
    let t = h.table_summary();
    let mut by: std::collections::BTreeMap<(u32, u32), (usize, usize, u64, u64, u32)> = Default::default();
    for x in &t {
        let e = by.entry((x.0, x.2 - x.1)).or_default();
        e.0 += 1; e.1 += x.3; e.2 += x.4 as u64; e.3 += x.5; e.4 = e.4.max(x.4);
    }
    println!("nesting levels-in-table: tables cells big(sum,max) refs");
    for (k, v) in by { println!("{:?}: {} {} {} {} {}", k, v.0, v.1, v.2, v.4, v.3); }
    println!("root: {:?}", t[0]);
}
