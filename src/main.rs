//! The `hashbeam` command-line tool: a thin dispatcher over [`cli`].

mod cli;

use clap::Parser;

/// Exits with a message on a CPU without the instructions the build targets
/// (x86-64-v3: AVX2 and FMA; see `.cargo/config.toml` and README "Build notes"), which
/// would otherwise die with SIGILL at the first vector instruction. Called first, before
/// any code the compiler may have vectorised runs.
#[cfg(target_arch = "x86_64")]
fn require_cpu_features() {
    let missing: Vec<&str> = [
        ("avx2", std::arch::is_x86_feature_detected!("avx2")),
        ("fma", std::arch::is_x86_feature_detected!("fma")),
        ("bmi2", std::arch::is_x86_feature_detected!("bmi2")),
    ]
    .into_iter()
    .filter(|(_, ok)| !ok)
    .map(|(name, _)| name)
    .collect();
    if !missing.is_empty() {
        eprintln!(
            "error: this hashbeam was built for x86-64-v3 CPUs, but this CPU lacks {}; \
             rebuild without `-C target-cpu=x86-64-v3` (see README \"Build notes\")",
            missing.join(", ")
        );
        std::process::exit(1);
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn require_cpu_features() {}

fn main() {
    require_cpu_features();
    // a bug must not print a backtrace at the user: one line, distinct exit code
    std::panic::set_hook(Box::new(|info| {
        eprintln!("hashbeam: internal error (please report): {info}");
    }));
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(0) => {}
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
