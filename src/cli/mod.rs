//! Subcommands of the `hashbeam` tool, as clap argument structs and `run` functions that
//! return the process exit code (the binary only parses and exits).

pub mod bench;
