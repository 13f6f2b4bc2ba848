//! Packets of primary camera segments in the photon integrator's camera pass
//! (`ProgressiveOptions::packets`, `Estimator::li_batch`, issue 11): the image does not
//! depend on them. With the kd-tree (whose packet query reports every ray's hits in the
//! order of its single query) the image is bit-identical with packets on and off, for 1
//! and 2 threads; with the hashtree (whose packet reports a ray's hits level by level in
//! cell order) the beam sums are the same terms added in another order, so the images
//! agree to `f32` rounding, per pixel relative difference <= 1e-4 (the cross-index rule
//! of `tests/determinism.rs`, for the same reason), and bit for bit across threads.

use hashbeam::film::Film;
use hashbeam::index::IndexKind;
use hashbeam::integrator::photon::{
    self, Estimator, PhotonMaps, PhotonOptions, Scratch, SingleScatter, trace_pass,
};
use hashbeam::integrator::progressive::{CameraSample, NoSink};
use hashbeam::sampling::Rng;
use hashbeam::scene::Scene;
use hashbeam::spectrum::Rgb;
use std::path::Path;

/// A shipped scene at a small resolution.
fn small(name: &str, w: u32, h: u32) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name);
    let mut s = Scene::load(&path).unwrap();
    s.camera = s.camera.clone().with_resolution(w, h);
    s
}

fn options(s: &Scene, kind: IndexKind, single: SingleScatter, fg: bool) -> PhotonOptions {
    let mut opts = PhotonOptions::new(s);
    opts.photons = 20_000;
    opts.run.passes = 2;
    opts.index = kind;
    opts.single_scatter = single;
    opts.final_gather = fg;
    opts.run.seed = 5;
    opts
}

fn render(s: &Scene, opts: &PhotonOptions, packets: bool, threads: usize) -> Film {
    let mut opts = opts.clone();
    opts.run.packets = packets;
    opts.run.threads = Some(threads);
    let out = photon::render(s, &opts, &mut NoSink).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.stats.rejected, 0);
    assert!(out.stats.stored[0] > 0, "the volume map is used");
    out.film
}

/// The largest per-pixel, per-channel relative difference of two images (with a floor
/// of 1e-6 of the peak for black pixels), and whether any pixel is lit.
fn worst_relative(a: &[Rgb], b: &[Rgb]) -> f32 {
    let peak = a.iter().map(|p| p.max_channel()).fold(0.0f32, f32::max);
    assert!(peak > 0.0, "the image is not black");
    let mut worst = 0.0f32;
    for (p, q) in a.iter().zip(b) {
        for c in 0..3 {
            let (x, y) = (p.to_array()[c], q.to_array()[c]);
            let d = (x - y).abs() / x.abs().max(y.abs()).max(1e-6 * peak);
            worst = worst.max(d);
        }
    }
    worst
}

/// The scenes and modes: cornell_fog (camera outside the fog: the first segment starts
/// after a null crossing; glass ball), room (camera inside the global haze, two samples
/// per pixel per pass: batches of 4 pixels x 2 samples), and cornell_fog with
/// next-event single scattering and final gathering (random numbers drawn between and
/// after the beam estimates).
fn cases() -> Vec<(&'static str, Scene, SingleScatter, bool, u32)> {
    vec![
        (
            "cornell_fog",
            small("cornell_fog.json", 24, 24),
            SingleScatter::Photons,
            false,
            1,
        ),
        (
            "room",
            small("room.json", 24, 16),
            SingleScatter::Photons,
            false,
            2,
        ),
        (
            "cornell_fog nee+fg",
            small("cornell_fog.json", 24, 24),
            SingleScatter::Nee,
            true,
            1,
        ),
    ]
}

#[test]
fn kdtree_packets_give_the_same_image_bit_for_bit() {
    for (name, s, single, fg, spp) in cases() {
        let mut opts = options(&s, IndexKind::Kdtree, single, fg);
        opts.pass_spp = spp;
        let off = render(&s, &opts, false, 1).image();
        for threads in [1, 2] {
            let on = render(&s, &opts, true, threads).image();
            assert!(on.iter().any(|p| p.max_channel() > 0.0), "{name}");
            assert_eq!(off, on, "{name}: packets on, {threads} threads");
        }
    }
}

#[test]
fn hashtree_packets_agree_to_rounding_and_across_threads() {
    for (name, s, single, fg, spp) in cases() {
        let mut opts = options(&s, IndexKind::Hashtree, single, fg);
        opts.pass_spp = spp;
        let off = render(&s, &opts, false, 2).image();
        let on1 = render(&s, &opts, true, 1).image();
        let on2 = render(&s, &opts, true, 2).image();
        assert_eq!(on1, on2, "{name}: packets on, 1 and 2 threads");
        let worst = worst_relative(&off, &on1);
        eprintln!("{name}: hashtree packets on / off, largest relative difference {worst:e}");
        assert!(worst <= 1e-4, "{name}: {worst}");
    }
}

/// `Estimator::li_batch` directly against `Estimator::li` per sample, on batches of 1
/// to 11 samples (a partial packet, a full one, more than one packet) of rays of
/// neighbouring pixels, each with its own keyed random numbers: the kd-tree's radiance
/// bit-identical, the hashtree's within the rounding rule above.
#[test]
fn li_batch_matches_li_per_sample() {
    let s = small("cornell_fog.json", 32, 32);
    for kind in [IndexKind::Kdtree, IndexKind::Hashtree] {
        let opts = options(&s, kind, SingleScatter::Nee, false);
        let (photons, _) =
            trace_pass(&s, &opts.trace_settings(), 1, false, &opts.run.cancel).unwrap();
        let maps = PhotonMaps::build(&s, &photons, &opts, 1).unwrap().unwrap();
        let est = Estimator {
            scene: &s,
            maps: &maps,
            opts: &opts,
        };
        let mut scratch = Scratch::new(false);
        let mut single = Vec::new();
        let mut batched = Vec::new();
        let mut start = 0u32;
        for n in [1u32, 3, 8, 11, 8, 5] {
            let samples: Vec<CameraSample> = (start..start + n)
                .map(|k| {
                    let (x, y) = (8 + k % 16, 10 + k / 16);
                    CameraSample {
                        ray: s.camera.generate_ray(x as f32 + 0.5, y as f32 + 0.5),
                        rng: Rng::keyed(&[7, k as u64]),
                        x,
                        y,
                        l: Rgb::BLACK,
                    }
                })
                .collect();
            for c in &samples {
                let mut rng = c.rng.clone();
                single.push(est.li(&c.ray, &mut rng, &mut scratch));
            }
            let mut b = samples.clone();
            est.li_batch(&mut b, &mut scratch);
            batched.extend(b.iter().map(|c| c.l));
            start += n;
        }
        if kind == IndexKind::Kdtree {
            assert_eq!(single, batched, "{kind}");
        } else {
            let worst = worst_relative(&single, &batched);
            assert!(worst <= 1e-4, "{kind}: {worst}");
        }
    }
}

fn hashbeam(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .unwrap()
}

/// `hashbeam compare --packets off,on`: a row per index and mode, in that order, with
/// the same passes (a fixed count); bad lists and packets with the reverse integrator
/// exit 1 naming `--packets`.
#[test]
fn compare_runs_packets_off_and_on() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/cornell_fog.json")
        .display()
        .to_string();
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("c.json");
    let o = hashbeam(&[
        "compare",
        &scene,
        "--passes",
        "1",
        "--photons",
        "5000",
        "--resolution",
        "16x16",
        "--index",
        "kdtree",
        "--packets",
        "off,on",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["index"].as_str().unwrap()).collect();
    assert_eq!(names, ["kdtree", "kdtree+packets"]);
    assert_eq!(rows[0]["packets"], false);
    assert_eq!(rows[1]["packets"], true);
    assert_eq!(rows[0]["passes"], 1);
    assert_eq!(rows[1]["passes"], 1);
    // one search query per segment either way: the same counts
    assert_eq!(rows[0]["search_queries"], rows[1]["search_queries"]);
    for (args, needle) in [
        (vec!["--packets", "sideways"], "sideways"),
        (vec!["--packets", "on,on"], "on,on"),
        (
            vec!["--packets", "off", "--integrator", "reverse"],
            "reverse",
        ),
    ] {
        let mut a = vec!["compare", &scene, "--passes", "1"];
        a.extend(args);
        let o = hashbeam(&a);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {stderr}");
        assert!(
            stderr.contains("--packets") && stderr.contains(needle),
            "{stderr}"
        );
    }
}
