//! The reverse photon-mapping integrator (issue 7): it agrees with the unbiased path
//! tracer on `scenes/cornell_fog.json` (fog, diffuse walls, a glass ball making surface
//! and volume caustics), its image does not depend on the thread count, and the index
//! switch changes only the summation order.
//!
//! Statistics (as `tests/integrators_agree.rs`): each estimator gives `K` independent
//! batches (path tracer: renders with seeds `s0 + k`; reverse: its passes, each an
//! independent set of camera points and light paths); the batch means of `8 x 8` pixel
//! regions give standard errors `se_pt`, `se_rev`, and a region passes when
//! `|m_rev - m_pt| <= z sqrt(se_pt^2 + se_rev^2) + b |m_pt|` with `z = 5`. The bias
//! allowance `b` bounds the kernel bias: camera points with disks of radius `r` that
//! reach over a face's edge lose the part of the disk off the face (the normal test
//! keeps light hits of the adjacent face out), and light is blurred across region
//! borders. With `r <= 1` pixel footprint (pass 1; `r` shrinks with the passes) a
//! region's pixels within `r` of one of its borders are at most `4 r / B = 1/2` of an
//! `B = 8` pixel region, the mean loss in that band is at most a quarter of the disk
//! (a point at distance `u` from an edge loses less than `1/2 - u / (2r)` of its disk,
//! averaging `1/4` over the band), and an edge cuts a region at most once each way:
//! `b = 2 x (r / B) x 1/4 = 0.0625`, rounded to `b = 0.06`. (With the camera in the
//! fog, points nearer than `ReverseOptions::near` get larger spheres; they hold a few
//! per cent of the in-scattered light, over fog that varies slowly.) The measured
//! largest relative deviation is printed.

mod common;

use common::photon::{PassRegions, compare, cornell_fog, film_f64, path_batches};
use hashbeam::camera::Camera;
use hashbeam::index::IndexKind;
use hashbeam::integrator::progressive::NoSink;
use hashbeam::integrator::reverse::{self, ReverseOptions};
use hashbeam::math::Vec3;
use hashbeam::scene::Scene;
use std::time::Instant;

/// Reverse batches: region means of every pass's own image.
fn reverse_batches(s: &Scene, opts: &ReverseOptions, block: u32) -> Vec<Vec<[f64; 3]>> {
    let mut passes = PassRegions::new(s.camera.width, s.camera.height, block);
    let mut on_pass = |r: &reverse::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = reverse::render(s, opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    assert!(res.stats.points[0] > 0 && res.stats.points[1] > 0);
    passes.out
}

#[test]
fn cornell_fog_reverse_matches_path() {
    let s = cornell_fog(32);
    let t = Instant::now();
    let pt = path_batches(&s, 16, 64, 8);
    let t_pt = t.elapsed();
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 50_000;
    opts.run.passes = 16;
    opts.pass_spp = 4;
    opts.pixel_radius = 1.0;
    opts.run.seed = 5;
    let t = Instant::now();
    let rv = reverse_batches(&s, &opts, 8);
    let t_rv = t.elapsed();
    eprintln!("cornell fog: path {t_pt:.2?}, reverse {t_rv:.2?}");
    compare("cornell fog reverse", "reverse", &pt, &rv, 5.0, 0.06);
}

/// The camera inside the fog (the box's interior), so that volume points reach down to
/// the eye (the radius floor `near` applies there): the same comparison.
#[test]
fn camera_in_fog_reverse_matches_path() {
    let mut s = cornell_fog(32);
    let fog = s.medium_names.iter().position(|n| n == "fog").unwrap() as u32;
    let mut cam = Camera::look_at(
        Vec3::new(0.0, 1.0, 0.9),
        Vec3::new(0.0, 0.9, 0.0),
        Vec3::Y,
        60.0,
        32,
        32,
    )
    .unwrap();
    cam.medium = Some(fog);
    s.camera = cam;
    let pt = path_batches(&s, 16, 64, 8);
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 50_000;
    opts.run.passes = 16;
    opts.pass_spp = 4;
    opts.pixel_radius = 1.0;
    opts.run.seed = 7;
    let rv = reverse_batches(&s, &opts, 8);
    compare("camera in fog reverse", "reverse", &pt, &rv, 5.0, 0.06);
}

fn small_render(threads: usize, index: IndexKind) -> Vec<[f64; 3]> {
    let s = cornell_fog(24);
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 6_000;
    opts.run.passes = 2;
    opts.pass_spp = 2;
    opts.run.seed = 3;
    opts.run.threads = Some(threads);
    opts.index = index;
    let r = reverse::render(&s, &opts, &mut NoSink).unwrap();
    assert!(r.stats.deposits > 0);
    film_f64(&r.film)
}

#[test]
fn one_and_three_threads_give_the_same_image() {
    let a = small_render(1, IndexKind::Hashtree);
    let b = small_render(3, IndexKind::Hashtree);
    assert!(a.iter().any(|p| p[0] > 0.0));
    assert_eq!(a, b, "the image depends on the thread count");
}

#[test]
fn kdtree_and_hashtree_give_the_same_image() {
    let a = small_render(2, IndexKind::Kdtree);
    let b = small_render(2, IndexKind::Hashtree);
    let num: f64 = a
        .iter()
        .zip(&b)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs()).sum::<f64>())
        .sum();
    let den: f64 = a.iter().map(|p| p.iter().sum::<f64>()).sum();
    let rel = num / den;
    eprintln!("kdtree vs hashtree: relative L1 difference {rel:.2e}");
    assert!(rel <= 1e-4, "relative difference {rel}");
}

/// `ReverseRender::maps` holds the *last* pass's camera-point maps (the sink's last
/// report gives that pass's point count, different from the first pass's), and
/// `write_ply_point_maps` writes them so that the PLY reader returns every point's
/// position, radius (`sqrt` of the stored square), camera weight and direction bit for
/// bit, in map order.
#[test]
fn the_last_passs_camera_maps_round_trip_through_ply() {
    let s = cornell_fog(24);
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 2_000;
    opts.run.passes = 3;
    opts.pass_spp = 2;
    opts.run.seed = 11;
    let mut counts = Vec::new();
    let mut on_pass = |r: &reverse::PassReport| {
        counts.push(r.report.points);
        Ok(())
    };
    let r = reverse::render(&s, &opts, &mut on_pass).unwrap();
    let maps = r.maps.expect("the last pass's maps");
    assert_eq!(counts.len(), 3);
    assert_ne!(
        counts[0], counts[2],
        "the passes' point counts should differ"
    );
    assert_eq!(maps.total, counts[2]);
    assert_eq!(maps.maps.iter().map(|m| m.len()).sum::<usize>(), counts[2]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("points.ply");
    let all: Vec<&reverse::PointMap> = maps.maps.iter().collect();
    reverse::write_ply_point_maps(&path, &all).unwrap();
    let set = hashbeam::ply::read_ply(&path).unwrap();
    assert_eq!(set.spheres.len(), counts[2]);
    let (power, dirs) = (set.power.unwrap(), set.direction.unwrap());
    let mut i = 0;
    for m in &maps.maps {
        for k in 0..m.len() {
            let sp = &set.spheres[i];
            assert_eq!(sp.center, m.position[k]);
            assert_eq!(sp.radius.to_bits(), m.radius_sq[k].sqrt().to_bits());
            assert_eq!(power[i], m.weight[k]);
            assert_eq!(dirs[i], m.wo[k]);
            i += 1;
        }
    }
    // both kinds are named as the CLI prints them
    let names: Vec<String> = maps.maps.iter().map(|m| maps.name(&s, m.key)).collect();
    assert!(names.iter().any(|n| n == "volume:fog"), "{names:?}");
    assert!(names.iter().any(|n| n.starts_with("surface:")), "{names:?}");
}
