//! # hashbeam
//!
//! A physically based renderer for participating media (fog, haze, smoke from OpenVDB
//! files) and caustics, whose photon maps are indexed by a *tree of hash tables*.
//!
//! The crate is layered; a module uses only modules in lower layers:
//!
//! | layer | modules |
//! |---|---|
//! | 0 | [`math`], [`par`] (stoppable parallel fills), [`spectrum`], [`error`] (its `Index` variant wraps [`index::IndexError`]: the one reference upwards, a type only), [`profile`] (stage profile) |
//! | 1 | [`sampling`], [`volume`] (density grids, OpenVDB, majorants), [`geometry`] (meshes, spheres, disks, BVH) |
//! | 2 | [`index`] (photon-sphere structures and the one Morton code, [`index::morton`]; knows nothing of scenes), [`datasets`], [`medium`] (media, phase functions, tracking), [`material`], [`light`], [`camera`], [`sensor`] (measuring instruments), [`film`] (EXR, PNG), [`ply`] (photon-sphere sets as PLY files) |
//! | 3 | [`scene`] (JSON scene files validated into a runtime scene), [`bench`](mod@bench) (query benchmarks over every photon-sphere structure) |
//! | 4 | [`integrator`] (the progressive engine, the path tracer, progressive photon mapping), [`resources`] (memory, thread and pass-size checks before a render allocates) |
//!
//! See `README.md` for the command-line tool.
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod bench;
pub mod camera;
pub mod datasets;
pub mod error;
pub mod film;
pub mod geometry;
pub mod index;
pub mod integrator;
pub mod light;
pub mod material;
pub mod math;
pub mod medium;
pub mod par;
pub mod ply;
pub mod profile;
pub mod resources;
pub mod sampling;
pub mod scene;
pub mod sensor;
pub mod spectrum;
pub mod volume;

pub use error::{Error, Result};
