//! Cross-estimator checks (issue 6 case 6, issue 5 acceptance): the photon integrator
//! and the unbiased path tracer agree on small mixed scenes (diffuse walls, a glass ball,
//! fog; homogeneous haze, and a VDB smoke cloud), on region means of the image.
//!
//! Statistics: each estimator gives `K` independent batches (path tracer: renders with
//! seeds `s0 + k`; photon integrator: its passes, each an independent photon set and
//! camera sample); the region's batch means give standard errors `se_pt`, `se_ph`. A
//! region passes when `|m_ph - m_pt| <= z sqrt(se_pt^2 + se_ph^2) + b |m_pt|`, with
//! `z = 5` and `b` an allowance for the photon estimate's kernel bias (its size is
//! printed; the radii here are small against the regions). The path tracer's noise
//! dominates the bound, which is the point of the comparison. Light focused by glass
//! reaches the path tracer only through BSDF- and phase-sampled paths that happen to hit
//! the small emitter, so its batch means are heavy-tailed (rare large samples); its
//! budget is sized so that the batch standard error is trustworthy (with 16 x 64
//! samples the VDB scene's largest deviation was 4.0 SE, with 32 x 128 it is 1.3).

mod common;

use common::photon::{PassRegions, compare, cornell_fog, path_batches};
use common::scene;
use hashbeam::integrator::photon::{self, PhotonOptions, SingleScatter};
use hashbeam::scene::Scene;
use std::time::Instant;

/// Photon batches: region means of every pass's own image.
fn photon_batches(s: &Scene, opts: &PhotonOptions, block: u32) -> Vec<Vec<[f64; 3]>> {
    let mut passes = PassRegions::new(s.camera.width, s.camera.height, block);
    let mut on_pass = |r: &photon::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = photon::render(s, opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    passes.out
}

/// A small VDB scene: the smoke cloud of `scenes/smoke.json` in its null box over a
/// floor, lit by a small sphere light whose light a glass ball focuses into the cloud (a
/// volumetric caustic in a heterogeneous medium), and a dim sky. The key light is an
/// area light, not the spot of `smoke.json`: the path tracer cannot find light from a
/// delta light through glass (`L S+ D`, `L S+ V` paths), so it would not be a reference.
const SMOKE: &str = r#"{
  "camera": {"position": [0, 1.5, 5.2], "look_at": [0, 1.15, 0], "fov": 36, "resolution": [32, 24]},
  "render": {"max_depth": 32},
  "media": [{"name": "smoke", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density",
             "sigma_a": 1.5, "sigma_s": 8, "phase": {"type": "hg", "g": 0.3},
             "transform": {"translate": [-0.3, 0.35, 0.5]}}],
  "materials": [
    {"name": "floor", "type": "diffuse", "albedo": [0.55, 0.55, 0.52]},
    {"name": "wall", "type": "diffuse", "albedo": [0.35, 0.38, 0.42]},
    {"name": "glass", "type": "dielectric", "ior": 1.5}
  ],
  "shapes": [
    {"name": "floor", "type": "quad", "corner": [-6, 0, -3], "edge_u": [0, 0, 9], "edge_v": [12, 0, 0], "material": "floor"},
    {"name": "back wall", "type": "quad", "corner": [-6, 0, -3], "edge_u": [12, 0, 0], "edge_v": [0, 6, 0], "material": "wall"},
    {"name": "smoke bounds", "type": "box", "min": [-1.2, 0.3, -1.2], "max": [1.2, 2.7, 1.2],
     "material": {"type": "null"}, "interior": "smoke"},
    {"name": "lens", "type": "sphere", "center": [-1.75, 2.5, 0.65], "radius": 0.3, "material": "glass"},
    {"name": "sky", "type": "quad", "corner": [-6, 6, -3], "edge_u": [12, 0, 0], "edge_v": [0, 0, 9],
     "emission": [0.08, 0.1, 0.14]},
    {"name": "key", "type": "sphere", "center": [-3.2, 3.6, 1.2], "radius": 0.15, "emission": [400, 360, 300]}
  ]
}"#;

#[test]
fn cornell_fog_photon_matches_path() {
    let s = cornell_fog(32);
    let t = Instant::now();
    let pt = path_batches(&s, 16, 64, 8);
    let t_pt = t.elapsed();
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 50_000;
    opts.run.passes = 16;
    opts.pass_spp = 4;
    opts.run.seed = 5;
    let t = Instant::now();
    let ph = photon_batches(&s, &opts, 8);
    let t_ph = t.elapsed();
    eprintln!("cornell fog: path {t_pt:.2?}, photon {t_ph:.2?}");
    compare("cornell fog", "photon", &pt, &ph, 5.0, 0.01);
}

/// The same with final gathering (one BSDF-sampled gather ray at the first diffuse hit,
/// the global maps then holding direct photons too) and single scattering by NEE: the
/// other bookkeeping of the same light paths.
#[test]
fn cornell_fog_final_gather_and_nee_match_path() {
    let s = cornell_fog(32);
    let pt = path_batches(&s, 16, 64, 8);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 50_000;
    opts.run.passes = 16;
    opts.pass_spp = 4;
    opts.final_gather = true;
    opts.single_scatter = SingleScatter::Nee;
    opts.run.seed = 6;
    let ph = photon_batches(&s, &opts, 8);
    compare(
        "cornell fog, final gather, nee",
        "photon",
        &pt,
        &ph,
        5.0,
        0.01,
    );
}

#[test]
fn vdb_smoke_photon_matches_path() {
    let s = scene(SMOKE);
    let t = Instant::now();
    let pt = path_batches(&s, 32, 128, 8);
    let t_pt = t.elapsed();
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 100_000;
    opts.run.passes = 32;
    opts.run.seed = 5;
    let t = Instant::now();
    let ph = photon_batches(&s, &opts, 8);
    let t_ph = t.elapsed();
    eprintln!("vdb smoke: path {t_pt:.2?}, photon {t_ph:.2?}");
    compare("vdb smoke", "photon", &pt, &ph, 5.0, 0.01);
}
