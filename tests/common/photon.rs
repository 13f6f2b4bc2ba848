//! Helpers of the photon-mapping tests (`common::photon`): running passes by hand, batch
//! statistics, quadrature.
#![allow(dead_code)]

use hashbeam::film::Film;
use hashbeam::integrator::PathOptions;
use hashbeam::integrator::path::render;
use hashbeam::integrator::photon::{Estimator, PhotonMaps, PhotonOptions, Scratch, trace_pass};
use hashbeam::integrator::progressive::{Cancel, NoSink};
use hashbeam::scene::Scene;
use std::path::Path;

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
        let (photons, _) = trace_pass(scene, &settings, pass, false, &Cancel::new()).unwrap();
        let maps = PhotonMaps::build(scene, &photons, opts, pass)
            .unwrap()
            .unwrap();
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

/// Region (block) means of an image, `b x b` pixel blocks, per channel.
pub fn regions(img: &[[f64; 3]], w: u32, h: u32, b: u32) -> Vec<[f64; 3]> {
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

pub fn film_f64(f: &Film) -> Vec<[f64; 3]> {
    f.image()
        .iter()
        .map(|p| [p.r as f64, p.g as f64, p.b as f64])
        .collect()
}

/// Path-tracer batches: region means of `k` renders of `spp` samples.
pub fn path_batches(s: &Scene, k: u32, spp: u32, block: u32) -> Vec<Vec<[f64; 3]>> {
    (0..k)
        .map(|i| {
            let mut opts = PathOptions::new(s, spp);
            opts.run.seed = 1000 + i as u64;
            let (film, st) = render(s, &opts, &mut NoSink).unwrap();
            assert_eq!(st.rejected, 0);
            regions(&film_f64(&film), s.camera.width, s.camera.height, block)
        })
        .collect()
}

/// Compares region means; returns the largest `|diff| / se`.
/// Checks region means of an estimator's batches `est` against the path tracer's `pt`:
/// every region and channel within `z` combined standard errors plus `b` times the
/// path mean (the estimator's kernel-bias allowance); prints the summary, returns the
/// largest deviation in standard errors. `label` names the estimator in the messages.
pub fn compare(
    name: &str,
    label: &str,
    pt: &[Vec<[f64; 3]>],
    rv: &[Vec<[f64; 3]>],
    z: f64,
    b: f64,
) -> f64 {
    let n = pt[0].len();
    let mut worst = 0.0f64;
    let mut worst_rel = 0.0f64;
    let mut rel_sum = 0.0;
    let mut failures = 0;
    let (mut se_pt_sum, mut se_rv_sum) = (0.0, 0.0);
    for r in 0..n {
        for c in 0..3 {
            let a: Vec<f64> = pt.iter().map(|v| v[r][c]).collect();
            let p: Vec<f64> = rv.iter().map(|v| v[r][c]).collect();
            let (ma, sa) = mean_se(&a);
            let (mp, sp) = mean_se(&p);
            let se = (sa * sa + sp * sp).sqrt();
            se_pt_sum += sa / ma.abs().max(1e-12);
            se_rv_sum += sp / ma.abs().max(1e-12);
            let d = (mp - ma).abs();
            worst = worst.max(d / se.max(1e-30));
            worst_rel = worst_rel.max(d / ma.abs().max(1e-12));
            rel_sum += (mp - ma) / ma.abs().max(1e-12);
            if d > z * se + b * ma.abs() {
                eprintln!(
                    "{name}: region {r} channel {c}: {label} {mp:.5} (se {sp:.1e}), path {ma:.5} (se {sa:.1e}) FAIL"
                );
                failures += 1;
            }
        }
    }
    eprintln!(
        "{name}: {n} regions x 3 channels, largest |diff| / se = {worst:.2}, largest relative diff {:.2} %, mean relative diff {:+.3} %, mean relative se: path {:.2} %, {label} {:.2} %",
        100.0 * worst_rel,
        100.0 * rel_sum / (3 * n) as f64,
        100.0 * se_pt_sum / (3 * n) as f64,
        100.0 * se_rv_sum / (3 * n) as f64
    );
    assert_eq!(failures, 0, "{name}: regions outside the bound");
    worst
}

/// `scenes/cornell_fog.json` at `res x res` pixels.
pub fn cornell_fog(res: u32) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_fog.json");
    let mut s = Scene::load(&path).unwrap();
    s.camera = s.camera.clone().with_resolution(res, res);
    s
}

/// Region means of each pass's own image, recovered from the running average the
/// progressive integrators report after every pass.
pub struct PassRegions {
    w: u32,
    h: u32,
    block: u32,
    prev: Option<Vec<[f64; 3]>>,
    /// One entry per pass.
    pub out: Vec<Vec<[f64; 3]>>,
}

impl PassRegions {
    /// For a `w x h` film and `block x block` regions.
    pub fn new(w: u32, h: u32, block: u32) -> Self {
        Self {
            w,
            h,
            block,
            prev: None,
            out: Vec::new(),
        }
    }

    /// After pass `pass` (1-based) whose running average is `film`.
    pub fn push(&mut self, film: &Film, pass: u32) {
        let cum = film_f64(film);
        let k = pass as f64;
        let this: Vec<[f64; 3]> = match &self.prev {
            None => cum.clone(),
            Some(p) => cum
                .iter()
                .zip(p)
                .map(|(c, q)| std::array::from_fn(|i| k * c[i] - (k - 1.0) * q[i]))
                .collect(),
        };
        self.out.push(regions(&this, self.w, self.h, self.block));
        self.prev = Some(cum);
    }
}
