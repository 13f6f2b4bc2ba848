//! The `hashbeam` command-line tool.

fn main() {
    println!("hashbeam {}", env!("CARGO_PKG_VERSION"));
}
