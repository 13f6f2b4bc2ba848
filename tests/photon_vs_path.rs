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
//! dominates the bound, which is the point of the comparison.

mod photon_common;

use hashbeam::film::Film;
use hashbeam::integrator::photon::{self, PhotonOptions};
use hashbeam::integrator::{Integrator, IntegratorKind};
use hashbeam::render::{RenderOptions, render};
use hashbeam::scene::Scene;
use photon_common::{mean_se, scene};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Region (block) means of an image, `b x b` pixel blocks, per channel.
fn regions(img: &[[f64; 3]], w: u32, h: u32, b: u32) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for by in 0..h / b {
        for bx in 0..w / b {
            let mut m = [0.0; 3];
            for y in by * b..(by + 1) * b {
                for x in bx * b..(bx + 1) * b {
                    let p = img[(y * w + x) as usize];
                    for c in 0..3 {
                        m[c] += p[c] / (b * b) as f64;
                    }
                }
            }
            out.push(m);
        }
    }
    out
}

fn film_f64(f: &Film) -> Vec<[f64; 3]> {
    f.image()
        .iter()
        .map(|p| [p.r as f64, p.g as f64, p.b as f64])
        .collect()
}

/// Path-tracer batches: region means of `k` renders of `spp` samples.
fn path_batches(s: &Scene, k: u32, spp: u32, block: u32) -> Vec<Vec<[f64; 3]>> {
    (0..k)
        .map(|i| {
            let opts = RenderOptions {
                spp,
                time_limit: None,
                seed: 1000 + i as u64,
                threads: None,
                integrator: Integrator::new(IntegratorKind::Path, s),
            };
            let (film, st) = render(s, &opts, &|_| {}, &AtomicBool::new(false)).unwrap();
            assert_eq!(st.rejected, 0);
            regions(&film_f64(&film), s.camera.width, s.camera.height, block)
        })
        .collect()
}

/// Photon batches: region means of every pass's own image.
fn photon_batches(s: &Scene, opts: &PhotonOptions, block: u32) -> Vec<Vec<[f64; 3]>> {
    let (w, h) = (s.camera.width, s.camera.height);
    let mut prev: Option<Vec<[f64; 3]>> = None;
    let mut out = Vec::new();
    let mut on_pass = |r: &photon::PassReport| {
        let cum = film_f64(r.film);
        let k = r.pass as f64;
        let this: Vec<[f64; 3]> = match &prev {
            None => cum.clone(),
            Some(p) => cum
                .iter()
                .zip(p)
                .map(|(c, q)| std::array::from_fn(|i| k * c[i] - (k - 1.0) * q[i]))
                .collect(),
        };
        out.push(regions(&this, w, h, block));
        prev = Some(cum);
        Ok(())
    };
    let res = photon::render(s, opts, &mut on_pass, &AtomicBool::new(false)).unwrap();
    assert_eq!(res.stats.rejected, 0);
    out
}

/// Compares region means; returns the largest `|diff| / sqrt(se^2 + se^2)`.
fn compare(name: &str, pt: &[Vec<[f64; 3]>], ph: &[Vec<[f64; 3]>], z: f64, b: f64) -> f64 {
    let n = pt[0].len();
    let mut worst = 0.0f64;
    let mut rel_sum = 0.0;
    for r in 0..n {
        for c in 0..3 {
            let a: Vec<f64> = pt.iter().map(|v| v[r][c]).collect();
            let p: Vec<f64> = ph.iter().map(|v| v[r][c]).collect();
            let (ma, sa) = mean_se(&a);
            let (mp, sp) = mean_se(&p);
            let se = (sa * sa + sp * sp).sqrt();
            let d = (mp - ma).abs();
            worst = worst.max(d / se.max(1e-30));
            rel_sum += (mp - ma) / ma.abs().max(1e-12);
            assert!(
                d <= z * se + b * ma.abs(),
                "{name}: region {r} channel {c}: photon {mp:.5} (se {sp:.1e}), path {ma:.5} (se {sa:.1e})"
            );
        }
    }
    eprintln!(
        "{name}: {n} regions x 3 channels, largest |diff| / se = {worst:.2}, mean relative diff {:+.3} %",
        100.0 * rel_sum / (3 * n) as f64
    );
    worst
}

/// A test-sized Cornell box in homogeneous haze with a glass ball (surface and
/// volumetric caustic).
const CORNELL: &str = r#"{
  "camera": {"position": [0, 1, 3.9], "look_at": [0, 1, 0], "fov": 39.3, "resolution": [32, 32]},
  "render": {"max_depth": 64},
  "media": [{"name": "haze", "type": "homogeneous", "sigma_a": 0.02, "sigma_s": 0.2,
             "phase": {"type": "hg", "g": 0.5}}],
  "medium": "haze",
  "materials": [
    {"name": "white", "type": "diffuse", "albedo": [0.73, 0.73, 0.73]},
    {"name": "red", "type": "diffuse", "albedo": [0.65, 0.05, 0.05]},
    {"name": "green", "type": "diffuse", "albedo": [0.12, 0.45, 0.15]},
    {"name": "glass", "type": "dielectric", "ior": 1.5}
  ],
  "shapes": [
    {"name": "floor", "type": "quad", "corner": [-1, 0, -1], "edge_u": [0, 0, 2], "edge_v": [2, 0, 0], "material": "white"},
    {"name": "ceiling", "type": "quad", "corner": [-1, 2, -1], "edge_u": [2, 0, 0], "edge_v": [0, 0, 2], "material": "white"},
    {"name": "back", "type": "quad", "corner": [-1, 0, -1], "edge_u": [2, 0, 0], "edge_v": [0, 2, 0], "material": "white"},
    {"name": "left", "type": "quad", "corner": [-1, 0, -1], "edge_u": [0, 2, 0], "edge_v": [0, 0, 2], "material": "red"},
    {"name": "right", "type": "quad", "corner": [1, 0, -1], "edge_u": [0, 0, 2], "edge_v": [0, 2, 0], "material": "green"},
    {"name": "light", "type": "quad", "corner": [-0.25, 1.98, -0.2], "edge_u": [0.5, 0, 0], "edge_v": [0, 0, 0.4],
     "emission": [17, 12, 4]},
    {"name": "glass ball", "type": "sphere", "center": [0.1, 0.75, 0.0], "radius": 0.35, "material": "glass"}
  ]
}"#;

#[test]
fn cornell_haze_glass_photon_matches_path() {
    let s = scene(CORNELL);
    let t = Instant::now();
    let pt = path_batches(&s, 16, 64, 8);
    let t_pt = t.elapsed();
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 50_000;
    opts.passes = 16;
    opts.seed = 5;
    let t = Instant::now();
    let ph = photon_batches(&s, &opts, 8);
    let t_ph = t.elapsed();
    eprintln!("path {t_pt:.2?}, photon {t_ph:.2?}");
    compare("cornell haze", &pt, &ph, 5.0, 0.03);
}
