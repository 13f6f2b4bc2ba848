//! The photon integrator's image depends only on the seed: bit-identical for 1 and 2
//! threads, and the same (per-pixel relative difference <= 1e-4, the summation order of
//! the estimates being the only difference) for every index structure.

mod common;

use hashbeam::film::Film;
use hashbeam::index::IndexKind;
use hashbeam::integrator::photon::{self, PhotonOptions, SingleScatter};
use hashbeam::integrator::progressive::NoSink;
use hashbeam::scene::Scene;
use std::path::Path;

/// `scenes/cornell_fog.json` (haze, VDB smoke in a null box, glass ball: volume,
/// caustic and global maps) at 24x24 pixels.
fn small_cornell() -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_fog.json");
    let mut s = Scene::load(&path).unwrap();
    s.camera = s.camera.clone().with_resolution(24, 24);
    s
}

fn render(s: &Scene, kind: IndexKind, threads: usize, single: SingleScatter, fg: bool) -> Film {
    let mut opts = PhotonOptions::new(s);
    opts.photons = 20_000;
    opts.run.passes = 2;
    opts.index = kind;
    opts.run.threads = Some(threads);
    opts.single_scatter = single;
    opts.final_gather = fg;
    opts.run.seed = 9;
    let out = photon::render(s, &opts, &mut NoSink).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(out.stats.rejected, 0);
    assert!(
        out.stats.stored.iter().all(|&n| n > 0),
        "every kind of map is used"
    );
    out.film
}

#[test]
fn one_and_two_threads_give_the_same_image() {
    let s = small_cornell();
    for (single, fg) in [(SingleScatter::Photons, false), (SingleScatter::Nee, true)] {
        let a = render(&s, IndexKind::Brute, 1, single, fg).image();
        let b = render(&s, IndexKind::Brute, 2, single, fg).image();
        assert!(a.iter().any(|p| p.max_channel() > 0.0));
        assert_eq!(a, b, "{single} final gather {fg}");
    }
}

#[test]
fn every_index_gives_the_same_image() {
    let s = small_cornell();
    let reference = render(&s, IndexKind::Brute, 2, SingleScatter::Photons, false).image();
    let peak = reference
        .iter()
        .map(|p| p.max_channel())
        .fold(0.0f32, f32::max);
    for kind in IndexKind::ALL {
        let img = render(&s, kind, 2, SingleScatter::Photons, false).image();
        let mut worst = 0.0f32;
        for (a, b) in reference.iter().zip(&img) {
            for c in 0..3 {
                let (x, y) = (a.to_array()[c], b.to_array()[c]);
                // relative, with a floor far below any visible value for black pixels
                let d = (x - y).abs() / x.abs().max(y.abs()).max(1e-6 * peak);
                worst = worst.max(d);
            }
        }
        eprintln!("{kind}: largest per-pixel relative difference {worst:e}");
        assert!(worst <= 1e-4, "{kind}: {worst}");
    }
}
