//! The automatic balance of photons and camera samples per pass (issue 14,
//! `hashbeam::integrator::photon::balance`): deterministic (the same choice for 1 and 2
//! threads), bounded, and the equal-work rule it documents holds on the shipped scenes
//! (checked against a brute-force search, not against recorded numbers); on the command
//! line `auto` selects it, a scene setting neither count implies it, a number turns it
//! off, and bad values are refused naming the flag or field.

use hashbeam::integrator::photon::PhotonOptions;
use hashbeam::integrator::photon::balance::{
    ANCHOR_PHOTONS, Auto, Balance, MAX_PASS_SPP, MAX_PHOTONS, MIN_PHOTONS,
};
use hashbeam::scene::Scene;
use std::path::{Path, PathBuf};
use std::process::Command;

const SCENES: [&str; 3] = ["cornell_fog", "smoke", "room"];

fn scene_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{name}.json"))
}

fn scene(name: &str, width: u32) -> Scene {
    let mut s = Scene::load(&scene_path(name)).unwrap();
    let h = (width as u64 * s.camera.height as u64 / s.camera.width as u64).max(1) as u32;
    s.camera = s.camera.clone().with_resolution(width, h);
    s
}

fn balance(s: &Scene, auto: Auto, threads: usize, photons: u64) -> Balance {
    let mut o = PhotonOptions::from_scene(s);
    o.photons = photons;
    o.auto = auto;
    o.run.threads = Some(threads);
    let b = o.resolve_balance(s).unwrap().expect("a balance");
    assert_eq!((o.photons, o.pass_spp), (b.photons, b.pass_spp));
    assert_eq!(o.auto, Auto::default(), "resolved: nothing left to choose");
    b
}

const BOTH: Auto = Auto {
    photons: true,
    pass_spp: true,
};

#[test]
fn the_same_choice_for_one_and_two_threads() {
    for name in SCENES {
        let s = scene(name, 32);
        let one = balance(&s, BOTH, 1, 200_000);
        let two = balance(&s, BOTH, 2, 200_000);
        assert_eq!(one, two, "{name}: 1 and 2 threads differ");
        let c = &one.counts;
        assert!(
            c.photons > 0 && c.samples > 0 && c.photon_rays >= c.photons && c.sample_rays > 0,
            "{name}: pilot counted nothing: {c:?}"
        );
        assert!(c.stored > 0 && c.queries > 0, "{name}: {c:?}");
    }
}

/// `|photon work - camera work|` is within half the work of one unit of the number the
/// rule rounds (one photon, or one camera sample per pixel), unless `pass_spp` sits at
/// its bound.
fn assert_equal_work(name: &str, b: &Balance) {
    let diff = (b.photon_work() - b.camera_work()).abs();
    let unit = b.photon_cost.max(b.pixels as f64 * b.sample_cost);
    assert!(
        b.pass_spp == MAX_PASS_SPP || diff <= 0.5 * unit * (1.0 + 1e-9),
        "{name}: photon work {} ns, camera work {} ns ({} x {})",
        b.photon_work(),
        b.camera_work(),
        b.photons,
        b.pass_spp
    );
}

#[test]
fn both_chosen_follow_the_equal_work_rule_and_stay_bounded() {
    for name in SCENES {
        let mut last: Option<Balance> = None;
        for width in [16, 64, 384] {
            let s = scene(name, width);
            let b = balance(&s, BOTH, 2, 200_000);
            assert!(b.photon_cost > 0.0 && b.sample_cost > 0.0, "{name}: {b:?}");
            assert!(
                (1..=MAX_PASS_SPP).contains(&b.pass_spp),
                "{name} {width}: {b:?}"
            );
            assert!(
                (ANCHOR_PHOTONS.max(MIN_PHOTONS)..=MAX_PHOTONS).contains(&b.photons),
                "{name} {width}: {b:?}"
            );
            assert_equal_work(name, &b);
            // a larger image: no more camera samples per pixel (photons move only by
            // the rounding of the count matched to the camera work, or up once one
            // sample per pixel costs more than the anchor's photons)
            if let Some(p) = &last {
                assert!(
                    b.pass_spp <= p.pass_spp,
                    "{name}: {width} px wide chose {} x {}, narrower {} x {}",
                    b.photons,
                    b.pass_spp,
                    p.photons,
                    p.pass_spp
                );
            }
            last = Some(b);
        }
    }
}

#[test]
fn one_fixed_the_other_is_the_brute_force_equal_work_count() {
    let spp_only = Auto {
        photons: false,
        pass_spp: true,
    };
    for name in SCENES {
        let s = scene(name, 48);
        for photons in [20_000, 150_000, 1_000_000] {
            let b = balance(&s, spp_only, 2, photons);
            assert_eq!(b.photons, photons, "{name}: the fixed count is kept");
            let cam = |spp: u32| spp as f64 * b.pixels as f64 * b.sample_cost;
            let best = (1..=MAX_PASS_SPP)
                .min_by(|&x, &y| {
                    let (dx, dy) = (
                        (cam(x) - b.photon_work()).abs(),
                        (cam(y) - b.photon_work()).abs(),
                    );
                    dx.total_cmp(&dy)
                })
                .unwrap();
            assert_eq!(b.pass_spp, best, "{name}, {photons} photons: {b:?}");
        }
    }
}

fn hashbeam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .unwrap()
}

/// `balance: P photons x S spp per pass` from stderr.
fn chosen(stderr: &str) -> Option<(u64, u32)> {
    let line = stderr.lines().find(|l| l.starts_with("balance: "))?;
    let w: Vec<&str> = line.split_whitespace().collect();
    Some((w[1].parse().ok()?, w[4].parse().ok()?))
}

#[test]
fn command_line_auto_implied_and_off() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    let fog = std::fs::read_to_string(scene_path("cornell_fog")).unwrap();
    let mut desc: serde_json::Value = serde_json::from_str(&fog).unwrap();
    // a scene that sets neither count: the balance is implied
    let render = desc["render"].as_object_mut().unwrap();
    render.remove("photons");
    render.remove("pass_spp");
    let file = |d: &serde_json::Value| {
        for key in ["media", "shapes", "lights"] {
            assert!(d.get(key).is_none_or(|v| {
                v.as_array()
                    .unwrap()
                    .iter()
                    .all(|e| e.get("file").is_none())
            }));
        }
        std::fs::write(&scene, serde_json::to_string(d).unwrap()).unwrap();
    };
    file(&desc);
    let s = scene.to_str().unwrap();
    let out = |name: &str| dir.path().join(name).display().to_string();
    let run = |extra: &[&str], o: &str| {
        let mut a = vec![
            "render",
            s,
            "--integrator",
            "photon",
            "--passes",
            "1",
            "--resolution",
            "16x16",
            "-o",
            o,
            "--force",
        ];
        a.extend_from_slice(extra);
        let r = hashbeam(&a);
        let e = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(r.status.success(), "{a:?}: {e}");
        e
    };
    let (a, b) = (out("a.exr"), out("b.exr"));
    let e1 = run(&["--threads", "1"], &a);
    let e2 = run(&["--threads", "2"], &b);
    let (p, spp) = chosen(&e1).unwrap_or_else(|| panic!("no balance line: {e1}"));
    assert_eq!(chosen(&e2), Some((p, spp)), "{e2}");
    assert!(e1.contains(&format!("{p} photons/pass, {spp} spp")), "{e1}");
    let (ia, ib) = (
        hashbeam::film::read_exr(Path::new(&a)).unwrap(),
        hashbeam::film::read_exr(Path::new(&b)).unwrap(),
    );
    assert!(ia == ib, "1 and 2 threads give different images");
    // explicit auto is the same choice
    let e = run(&["--photons", "auto", "--pass-spp", "auto"], &a);
    assert_eq!(chosen(&e), Some((p, spp)), "{e}");
    // a number for either turns the implied balance off: the other keeps its default
    let e = run(&["--photons", "3000"], &a);
    assert!(
        chosen(&e).is_none() && e.contains("3000 photons/pass, 1 spp"),
        "{e}"
    );
    let e = run(&["--pass-spp", "2"], &a);
    assert!(
        chosen(&e).is_none() && e.contains("200000 photons/pass, 2 spp"),
        "{e}"
    );
    // ... unless the other is asked for
    let e = run(&["--photons", "3000", "--pass-spp", "auto"], &a);
    let (p3, _) = chosen(&e).unwrap_or_else(|| panic!("no balance line: {e}"));
    assert_eq!(p3, 3000, "{e}");
    // a scene that sets either count: no balance
    desc["render"]["photons"] = 3000.into();
    file(&desc);
    let e = run(&[], &a);
    assert!(
        chosen(&e).is_none() && e.contains("3000 photons/pass, 1 spp"),
        "{e}"
    );
}

#[test]
fn bad_values_name_the_flag_or_field() {
    let fog = scene_path("cornell_fog");
    let fog = fog.to_str().unwrap();
    for (args, needles) in [
        (
            vec!["--photons", "autox"],
            vec!["--photons", "autox", "auto"],
        ),
        (vec!["--pass-spp=-1"], vec!["--pass-spp", "-1", "auto"]),
        (vec!["--pass-spp", "0"], vec!["--pass-spp", "at least 1"]),
        (
            vec!["--photons", "0", "--pass-spp", "auto"],
            vec!["--photons", "1..=4294967295", "0"],
        ),
        (
            vec!["--integrator", "reverse", "--photons", "auto"],
            vec!["--photons", "photon integrator", "auto"],
        ),
    ] {
        let mut a = vec!["render", fog, "--passes", "1", "-o", "/nonexistent/x.exr"];
        a.extend_from_slice(&args);
        let r = hashbeam(&a);
        let e = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{args:?} accepted");
        for n in needles {
            assert!(e.contains(n), "{args:?}: `{n}` not in {e}");
        }
    }
    // the scene file takes numbers only (omit both counts for the balance)
    let json = r#"{"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
        "render": {"photons": "auto"}}"#;
    let msg = match Scene::from_json(json, Path::new("test.json")) {
        Ok(_) => panic!("accepted photons: auto"),
        Err(e) => e.to_string(),
    };
    for n in [
        "test.json:2:",
        "render.photons",
        "invalid type: string \"auto\"",
    ] {
        assert!(msg.contains(n), "`{n}` not in {msg}");
    }
}
