//! Helpers shared by the photon-mapping tests: running passes by hand, batch
//! statistics, quadrature.
#![allow(dead_code)]

use hashbeam::integrator::photon::{Estimator, PhotonMaps, PhotonOptions, Scratch, trace_pass};
use hashbeam::scene::Scene;
use std::path::Path;

/// A scene from JSON text; relative paths resolve against the repository root.
pub fn scene(json: &str) -> Scene {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("test.json");
    Scene::from_json(json, &file).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs passes `first..=last` by hand (tracing, maps, then `f(pass, estimator)`).
pub fn passes(
    scene: &Scene,
    opts: &PhotonOptions,
    first: u32,
    last: u32,
    mut f: impl FnMut(u32, &Estimator, &PhotonMaps),
) {
    let settings = opts.trace_settings();
    for pass in first..=last {
        let (photons, _) = trace_pass(scene, &settings, pass, false);
        let maps = PhotonMaps::build(scene, &photons, opts, pass).unwrap();
        drop(photons);
        let est = Estimator {
            scene,
            maps: &maps,
            opts,
        };
        f(pass, &est, &maps);
    }
}

/// A fresh scratch buffer.
pub fn scratch() -> Scratch {
    Scratch::new(false)
}

/// Mean and standard error of the mean of independent batch values.
pub fn mean_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (v / n).sqrt())
}

/// 8-point Gauss-Legendre nodes and weights on [-1, 1].
const GL8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

/// Composite 8-point Gauss-Legendre quadrature of `f` on `[a, b]` with `panels` panels.
pub fn gauss_legendre(a: f64, b: f64, panels: usize, f: impl Fn(f64) -> f64) -> f64 {
    let h = (b - a) / panels as f64;
    let mut s = 0.0;
    for i in 0..panels {
        let c = a + (i as f64 + 0.5) * h;
        for (x, w) in GL8 {
            s += w * f(c + 0.5 * h * x);
        }
    }
    s * 0.5 * h
}
