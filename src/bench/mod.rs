//! Query benchmarks: every photon-sphere structure (and the external `kiddo` peer) on
//! the same spheres and the same query streams, side by side (`hashbeam bench`).
//!
//! * [`streams`]: photon-like points and camera-like segments of three lengths, each in a
//!   coherent order and shuffled; deterministic from the spheres, the count and a seed.
//! * [`contenders`]: the structures and `kiddo`, the query types each answers, their
//!   builds and the per-query callbacks that are timed.
//! * [`measure`]: the run: builds every contender, then times them in interleaved rounds
//!   (every contender one pass per round, the order rotated per round) on one thread,
//!   shuffled and on N threads, and counts in a separate untimed pass.
//! * [`report`]: the figures of a run (medians, spreads, ratios as medians of per-round
//!   ratios) and their assembly into tables.
//! * [`scale`]: the scale mode (cost against N).
//! * [`verify`]: brute-force answers and the comparison of every contender's with them.
//! * [`kiddo`]: `kiddo`'s `ImmutableKdTree` with a radius filter, the point-query peer.
//! * [`table`]: the printed tables.
//!
//! The photons are handed to every structure in the same order, and every structure
//! answers the same queries in the same order: layout alone moves results several-fold,
//! so the tables say which order was used.

pub mod contenders;
pub mod kiddo;
pub mod measure;
pub mod report;
pub mod scale;
pub mod streams;
pub mod table;
pub mod verify;

pub use contenders::{CONTENDER_NAMES, Contender, QueryType};
pub use measure::{BenchConfig, run_bench};
pub use report::{BenchReport, DataInfo};
pub use scale::{Fixed, ScaleReport, run_scale};
pub use streams::{QueryStreams, SegmentLength, SegmentQuery};
