//! The `hashbeam` command-line tool: a thin dispatcher over [`cli`].

mod cli;

use clap::Parser;

fn main() {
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
