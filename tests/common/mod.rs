//! Helpers shared by the integration tests (the one helper module: `photon` for the
//! photon-mapping tests, `reference` for closed forms and statistics).
#![allow(dead_code)]

pub mod photon;
pub mod reference;

use hashbeam::film::Film;
use hashbeam::integrator::PathOptions;
use hashbeam::integrator::path::render;
use hashbeam::integrator::progressive::NoSink;
use hashbeam::scene::Scene;
use std::path::Path;

/// A scene from JSON text, reported as `test.json`; relative paths (meshes, volumes)
/// resolve against the repository root.
pub fn scene(json: &str) -> Scene {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("test.json");
    Scene::from_json(json, &file).unwrap_or_else(|e| panic!("{e}"))
}

/// Renders `spp` samples per pixel with the path tracer.
pub fn render_path(scene: &Scene, spp: u32, seed: u64, threads: Option<usize>) -> Film {
    let mut opts = PathOptions::new(scene, spp);
    opts.run.seed = seed;
    opts.run.threads = threads;
    let (film, stats) = render(scene, &opts, &mut NoSink).unwrap();
    assert_eq!(stats.rejected, 0, "non-finite samples");
    assert_eq!(stats.spp, spp as u64);
    film
}

/// Checks pixel estimates against per-pixel expectations: the residuals
/// `estimate - expected` are independent with mean zero if the renderer is right; their
/// spread estimates the noise, and the mean residual must lie within `k` standard
/// errors (plus a relative rounding allowance `rel` of the expected mean). Returns the
/// mean residual in standard errors.
pub fn check_residuals(name: &str, est: &[f64], expected: &[f64], k: f64, rel: f64) -> f64 {
    assert_eq!(est.len(), expected.len());
    let n = est.len() as f64;
    let r: Vec<f64> = est.iter().zip(expected).map(|(a, b)| a - b).collect();
    let mean = r.iter().sum::<f64>() / n;
    let var = r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let se = (var / n).sqrt();
    let exp_mean = expected.iter().sum::<f64>() / n;
    let tol = k * se + rel * exp_mean.abs();
    assert!(
        mean.abs() <= tol,
        "{name}: mean residual {mean:e} exceeds {tol:e} (se {se:e}, expected mean {exp_mean})"
    );
    if se > 0.0 { mean / se } else { 0.0 }
}
