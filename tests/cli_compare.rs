//! `hashbeam compare` end to end: both integrators print one row per index with the
//! gain column and the stage profile, `--json` writes the figures, and bad arguments
//! (unknown index, missing scene, unknown integrator, no time) exit non-zero with one
//! line naming the argument; `hashbeam render --integrator reverse` writes its image,
//! prints its stage table and, with `--dump-photons`, its last pass's camera-point maps
//! as PLY sphere sets.

use std::path::Path;
use std::process::Command;

fn scene_file() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes/cornell_fog.json")
        .display()
        .to_string()
}

fn hashbeam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .unwrap()
}

fn rows_and_profile(stdout: &str) {
    let row = |name: &str| {
        stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("no {name} row in\n{stdout}"))
            .to_string()
    };
    let kd = row("kdtree");
    let ht = row("hashtree");
    // index, time, passes, s/pass, gain, gain s/pass
    let kd: Vec<&str> = kd.split_whitespace().collect();
    let ht: Vec<&str> = ht.split_whitespace().collect();
    assert_eq!(kd.len(), 6, "{stdout}");
    assert_eq!(ht.len(), 6, "{stdout}");
    assert_eq!(kd[4], "1.00", "the first row's gain is 1: {stdout}");
    let passes: u32 = ht[2].parse().unwrap();
    assert!(passes >= 1, "{stdout}");
    for stage in [
        "photon search",
        "photon tracing",
        "index build",
        "geometry intersection",
        "radiance computation",
    ] {
        assert!(stdout.contains(stage), "no {stage} row in\n{stdout}");
    }
}

#[test]
fn compare_photon_prints_both_rows_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("c.json");
    let o = hashbeam(&[
        "compare",
        &scene_file(),
        "--passes",
        "2",
        "--photons",
        "5000",
        "--resolution",
        "16x16",
        "--index",
        "kdtree,hashtree",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    rows_and_profile(&stdout);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0]["index"], "kdtree");
    assert_eq!(rows[1]["index"], "hashtree");
    assert_eq!(rows[0]["passes"], 2);
    assert_eq!(rows[1]["stage_seconds"].as_array().unwrap().len(), 5);
}

#[test]
fn compare_reverse_for_a_time() {
    let o = hashbeam(&[
        "compare",
        &scene_file(),
        "--time",
        "0.3",
        "--photons",
        "3000",
        "--resolution",
        "16x16",
        "--integrator",
        "reverse",
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("integrator reverse"), "{stdout}");
    rows_and_profile(&stdout);
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let o = hashbeam(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert_ne!(o.status.code(), Some(101), "{args:?} panicked: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: `{n}` not in: {stderr}");
    }
}

#[test]
fn compare_errors_are_clear() {
    let scene = scene_file();
    fails_with(
        &["compare", &scene, "--time", "1", "--index", "kdtree,octree"],
        &["--index", "octree", "kdtree, grid, bvh, hashtree"],
    );
    fails_with(
        &["compare", "/nonexistent/scene.json", "--time", "1"],
        &["/nonexistent/scene.json"],
    );
    fails_with(
        &["compare", &scene, "--time", "1", "--integrator", "path"],
        &["--integrator", "photon or reverse", "path"],
    );
    fails_with(&["compare", &scene, "--time", "-2"], &["--time", "-2"]);
    fails_with(&["compare", &scene], &["--time"]);
}

#[test]
fn render_reverse_writes_the_image_and_the_stage_table() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.exr");
    let o = hashbeam(&[
        "render",
        &scene_file(),
        "--integrator",
        "reverse",
        "--passes",
        "2",
        "--photons",
        "3000",
        "--resolution",
        "16x16",
        "--pixel-radius",
        "3",
        "--stats",
        "-o",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("2 passes in"), "{stderr}");
    assert!(out.exists() && out.with_extension("png").exists());
    for row in [
        "photon search",
        "photon tracing",
        "index build",
        "volume",
        "surface",
    ] {
        assert!(stdout.contains(row), "no {row} in\n{stdout}");
    }
    // --dump-photons: the last pass's camera-point maps, one file per kind, the largest
    // map first (its size as the line on stderr says)
    let base = dir.path().join("points.ply");
    let o = hashbeam(&[
        "render",
        &scene_file(),
        "--integrator",
        "reverse",
        "--passes",
        "2",
        "--photons",
        "3000",
        "--resolution",
        "16x16",
        "--dump-photons",
        base.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for kind in ["volume", "surface"] {
        let file = dir.path().join(format!("points-{kind}.ply"));
        let line = stderr
            .lines()
            .find(|l| l.starts_with(&format!("wrote {}", file.display())))
            .unwrap_or_else(|| panic!("no line for {kind} in\n{stderr}"));
        let first: usize = line
            .split("the first ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{line}"));
        let total: usize = line
            .split(" (")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{line}"));
        assert!(line.contains(&format!("largest map, {kind}:")), "{line}");
        let set = hashbeam::ply::read_ply(&file).unwrap();
        assert_eq!(set.spheres.len(), total, "{line}");
        assert!(0 < first && first <= total, "{line}");
        assert!(
            set.spheres
                .iter()
                .all(|s| s.radius > 0.0 && s.center.is_finite())
        );
        let w = set.power.unwrap();
        assert!(
            w.iter()
                .all(|c| [c.r, c.g, c.b].iter().all(|x| x.is_finite() && *x >= 0.0))
        );
        let d = set.direction.unwrap();
        assert!(d.iter().all(|v| (v.length() - 1.0).abs() < 1e-3));
    }
    // options of the other integrators are refused, naming the option
    fails_with(
        &[
            "render",
            &scene_file(),
            "--integrator",
            "reverse",
            "--final-gather",
        ],
        &["--final-gather", "--integrator photon"],
    );
    fails_with(
        &[
            "render",
            &scene_file(),
            "--integrator",
            "photon",
            "--pixel-radius",
            "2",
        ],
        &["--pixel-radius", "--integrator reverse"],
    );
    fails_with(
        &[
            "render",
            &scene_file(),
            "--integrator",
            "reverse",
            "--pixel-radius",
            "0",
        ],
        &["--pixel-radius", "0"],
    );
}
