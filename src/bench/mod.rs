//! Query benchmarks: every photon-sphere structure (and the external `kiddo` peer) on
//! the same spheres and the same query streams, side by side (`hashbeam bench`).
//!
//! * [`streams`]: photon-like points and camera-like segments of three lengths, each in a
//!   coherent order and shuffled; deterministic from the spheres, the count and a seed.
//! * [`runner`]: builds, warms up, times (median of at least 5 passes), counts in a
//!   separate untimed pass, measures in-process thread scaling, verifies against brute
//!   force, and the scale mode (cost against N).
//! * [`verify`]: the comparison of a structure's answer with the oracle's.
//! * [`kiddo`]: `kiddo`'s `ImmutableKdTree` with a radius filter, the point-query peer.
//! * [`table`]: the printed tables.
//!
//! The photons are handed to every structure in the same order, and every structure
//! answers the same queries in the same order: layout alone moves results several-fold,
//! so the tables say which order was used.

pub mod kiddo;
pub mod runner;
pub mod streams;
pub mod table;
pub mod verify;

pub use runner::{
    BenchConfig, BenchReport, Contender, DataInfo, Fixed, QueryType, ScaleReport, run_bench,
    run_scale,
};
pub use streams::{QueryStreams, SegmentLength, SegmentQuery};
