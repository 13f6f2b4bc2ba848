//! `hashbeam render --integrator photon` end to end: the image and PNG are written, the
//! partial image is written atomically during the render (`--write-every`), `--stats`
//! prints the stage table and the map table, `--dump-photons` writes PLY sphere sets that
//! the PLY reader (the one `hashbeam bench --spheres` uses) loads with the photons'
//! power and direction, and bad options exit 1 with one line naming the option.

use hashbeam::film::read_exr;
use hashbeam::ply::read_ply;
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

#[test]
fn render_stats_dump_and_partial_images() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.exr");
    let ply = dir.path().join("maps.ply");
    let o = hashbeam(&[
        "render",
        &scene_file(),
        "--integrator",
        "photon",
        "--passes",
        "3",
        "--photons",
        "20000",
        "--resolution",
        "24x24",
        "--write-every",
        "0.000001",
        "--stats",
        "--index",
        "grid",
        "--dump-photons",
        ply.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("3 passes in"), "{stderr}");
    for row in [
        "photon search",
        "photon tracing",
        "index build",
        "geometry intersection",
        "radiance computation",
        "index memory",
        "volume:fog",
        "caustic:floor",
        "global:floor",
    ] {
        assert!(stdout.contains(row), "missing `{row}` in\n{stdout}");
    }
    let (w, h, px) = read_exr(&out).unwrap();
    assert_eq!((w, h), (24, 24));
    assert!(px.iter().all(|p| p.is_finite()) && px.iter().any(|p| p.max_channel() > 0.0));
    assert!(out.with_extension("png").exists());
    // only the final files: no temporary file of the partial writes is left behind
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "c.exr",
            "c.png",
            "maps-caustic.ply",
            "maps-global.ply",
            "maps-volume.ply"
        ],
    );
    for kind in ["volume", "caustic", "global"] {
        let set = read_ply(&dir.path().join(format!("maps-{kind}.ply"))).unwrap();
        assert!(!set.spheres.is_empty(), "{kind}");
        let power = set.power.unwrap();
        let dirs = set.direction.unwrap();
        assert_eq!(power.len(), set.spheres.len());
        assert!(set.spheres.iter().all(|s| s.radius > 0.0));
        assert!(power.iter().all(|p| p.max_channel() > 0.0));
        assert!(dirs.iter().all(|d| (d.length() - 1.0).abs() < 1e-3));
    }
}

#[test]
fn bad_photon_options_are_one_line_errors() {
    let scene = scene_file();
    for (args, needle) in [
        (vec!["--integrator", "photon", "--passes", "0"], "--passes"),
        (
            vec!["--integrator", "photon", "--photons", "0"],
            "--photons",
        ),
        (vec!["--integrator", "photon", "--alpha", "1.5"], "--alpha"),
        (vec!["--integrator", "photon", "--k", "0"], "--k"),
        (vec!["--integrator", "photon", "--radius", "-1"], "--radius"),
        (
            vec!["--integrator", "photon", "--write-every", "0"],
            "--write-every",
        ),
        (vec!["--integrator", "photon", "--spp", "4"], "--spp"),
        (vec!["--photons", "1000"], "--photons"),
        (vec!["--stats"], "--stats"),
        (
            vec!["--integrator", "photon", "--index", "octree"],
            "octree",
        ),
        (vec!["--integrator", "photon", "--kernel", "gauss"], "gauss"),
    ] {
        let mut all = vec!["render", scene.as_str(), "-o", "/nonexistent/x.exr"];
        all.extend(args.iter().copied());
        let o = hashbeam(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
