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
        // cornell_fog.json asks for the photon integrator: --integrator path overrides it
        (
            vec!["--integrator", "path", "--photons", "1000"],
            "--photons",
        ),
        (vec!["--integrator", "path", "--stats"], "--stats"),
        (
            vec!["--integrator", "path", "--no-final-gather"],
            "--no-final-gather",
        ),
        // the scene's integrator is photon: --spp names where that choice came from
        (vec!["--spp", "4"], "render.integrator"),
        (
            vec![
                "--integrator",
                "photon",
                "--final-gather",
                "--no-final-gather",
            ],
            "cannot be used with",
        ),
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

/// The scene's `render` block chooses the integrator and its settings; the command line
/// overrides them.
#[test]
fn scene_render_block_sets_the_integrator_and_the_command_line_overrides_it() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    std::fs::write(
        &scene,
        r#"{"camera": {"position": [0, 1, 3.9], "look_at": [0, 1, 0], "resolution": [12, 8]},
            "render": {"integrator": "photon", "passes": 3, "photons": 2000, "pass_spp": 2, "spp": 5},
            "media": [{"name": "fog", "type": "homogeneous", "sigma_s": 0.3}],
            "medium": "fog",
            "shapes": [{"type": "quad", "corner": [-1, 0, -1], "edge_u": [0, 0, 2], "edge_v": [2, 0, 0],
                        "material": {"type": "diffuse"}}],
            "lights": [{"type": "point", "position": [0, 1.5, 0], "intensity": 2}]}"#,
    )
    .unwrap();
    let out = dir.path().join("s.exr");
    let run = |extra: &[&str]| {
        let mut all = vec![
            "render",
            scene.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ];
        all.extend(extra);
        let o = hashbeam(&all);
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{extra:?}: {stderr}");
        stderr
    };
    let e = run(&[]);
    assert!(
        e.contains("3 passes in") && e.contains("2000 photons/pass") && e.contains("6 spp"),
        "{e}"
    );
    let e = run(&["--passes", "2", "--photons", "1000", "--pass-spp", "1"]);
    assert!(
        e.contains("2 passes in") && e.contains("1000 photons/pass") && e.contains("2 spp"),
        "{e}"
    );
    // the path tracer takes the scene's spp
    let e = run(&["--integrator", "path"]);
    assert!(e.contains("5 spp in"), "{e}");
}

/// The library names the option's field, the command line the flag that sets it (one
/// rule per setting, `scene::rules`): an infinite `r_max` is refused by
/// `PhotonOptions::validate` as `radius.r_max` and by `render` as `--r-max`; a range past
/// the schedule as `run.range` and `--pass-range`.
#[test]
fn library_errors_name_the_field_and_the_cli_the_flag() {
    use hashbeam::Error;
    use hashbeam::integrator::photon::{PhotonOptions, RadiusMode};
    use hashbeam::scene::Scene;
    let scene = Scene::load(Path::new(&scene_file())).unwrap();
    let field = |o: &PhotonOptions| match o.validate().unwrap_err() {
        Error::Setting { field, .. } => field,
        e => panic!("expected a setting error, found {e}"),
    };
    let mut o = PhotonOptions::new(&scene);
    o.radius = RadiusMode::Density {
        k: 16,
        r_max: f32::INFINITY,
    };
    assert_eq!(field(&o), "radius.r_max");
    let mut o = PhotonOptions::new(&scene);
    o.run.passes = 4;
    o.run.range = Some(2..9);
    assert_eq!(field(&o), "run.range");
    for (args, flag) in [
        (vec!["--r-max", "inf"], "--r-max"),
        (
            vec!["--passes", "4", "--pass-range", "2..9"],
            "--pass-range",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x.exr");
        let mut a = vec![
            "render",
            &scene_file(),
            "--integrator",
            "photon",
            "-o",
            out.to_str().unwrap(),
        ]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
        a.extend(args.iter().map(|s| s.to_string()));
        let o = hashbeam(&a.iter().map(String::as_str).collect::<Vec<_>>());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(&format!("argument `{flag}`")),
            "{args:?}: {err}"
        );
    }
}
