//! # hashbeam
//!
//! A physically based renderer for participating media (fog, haze, smoke from OpenVDB
//! files) and caustics, whose photon maps are indexed by a *tree of hash tables*.
//!
//! The crate is layered; a module uses only modules in lower layers:
//!
//! | layer | modules |
//! |---|---|
//! | 0 | [`math`], [`spectrum`], [`error`] |
//! | 1 | [`sampling`], [`volume`] (density grids, OpenVDB, majorants) |
//! | 2 | [`index`] (photon-sphere structures; knows nothing of scenes), [`datasets`], [`medium`] (media, phase functions, tracking), [`ply`] (sphere sets as files) |
//! | 3 | [`bench`](mod@bench) (query benchmarks over every structure) |
//! | 4 | [`cli`] (subcommands of the `hashbeam` tool) |
//!
//! See `README.md` for the command-line tool.
#![deny(missing_docs)]

pub mod bench;
pub mod cli;
pub mod datasets;
pub mod error;
pub mod index;
pub mod math;
pub mod medium;
pub mod ply;
pub mod sampling;
pub mod spectrum;
pub mod volume;

pub use error::{Error, Result};
