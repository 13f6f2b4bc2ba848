//! `--light-selection power|spatial` on the command line (issue 14): it reaches the
//! render of `hashbeam render` (path and photon integrators), `measure` and `compare`
//! take it, a bad value exits non-zero naming the flag and the accepted values, and a
//! `--resume` must give the selection the image was started with.
//!
//! The scene: a floor lit by a bright spot far above and a dim point lamp near it, at
//! 8x8 pixels and a few samples, with the scene's own `render.light_selection` left at
//! its default (spatial). Checks: `--light-selection spatial` gives the image without
//! the flag bit for bit, `--light-selection power` a different one (the choice of light
//! differs, so the samples do), for both integrators.

use std::path::Path;
use std::process::Command;

const SCENE: &str = r#"{
  "camera": {"position": [0, 1.5, 4], "look_at": [0, 0, 0], "fov": 50, "resolution": [8, 8]},
  "materials": [{"name": "grey", "type": "diffuse", "albedo": 0.5}],
  "media": [{"name": "haze", "type": "homogeneous", "sigma_a": 0.01, "sigma_s": 0.05}],
  "medium": "haze",
  "shapes": [{"type": "quad", "corner": [-2, 0, 2], "edge_u": [4, 0, 0], "edge_v": [0, 0, -4],
              "material": "grey"}],
  "lights": [
    {"type": "spot", "position": [0, 20, 0], "look_at": [0, 0, 0], "intensity": 4000,
     "cone_angle": 10, "falloff_start": 8},
    {"type": "point", "position": [1, 0.5, 0.5], "intensity": 1}
  ],
  "render": {"spp": 4, "passes": 2, "photons": 2000}
}"#;

fn hashbeam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .unwrap()
}

/// Renders `scene` with `extra` flags into `out`, returning the image.
fn render(scene: &Path, out: &Path, extra: &[&str]) -> Vec<hashbeam::spectrum::Rgb> {
    let mut a = vec![
        "render",
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--force",
        "--threads",
        "2",
    ];
    a.extend_from_slice(extra);
    let o = hashbeam(&a);
    assert!(
        o.status.success(),
        "{a:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    hashbeam::film::read_exr(out).unwrap().2
}

#[test]
fn the_flag_reaches_the_render() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    std::fs::write(&scene, SCENE).unwrap();
    let out = dir.path().join("x.exr");
    for integrator in ["path", "photon"] {
        // photon: next-event single scattering, where the equiangular part chooses too
        let base: Vec<&str> = match integrator {
            "path" => vec!["--integrator", "path"],
            _ => vec!["--integrator", "photon", "--single-scatter", "nee"],
        };
        let with = |sel: Option<&str>| {
            let mut a = base.clone();
            if let Some(s) = sel {
                a.extend(["--light-selection", s]);
            }
            render(&scene, &out, &a)
        };
        let default = with(None);
        assert!(
            default.iter().any(|p| p.max_channel() > 0.0),
            "{integrator}: black image"
        );
        assert!(
            with(Some("spatial")) == default,
            "{integrator}: spatial is the scene's default"
        );
        assert!(
            with(Some("power")) != default,
            "{integrator}: --light-selection power changed nothing"
        );
    }
}

#[test]
fn compare_and_measure_take_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    std::fs::write(&scene, SCENE).unwrap();
    let s = scene.to_str().unwrap();
    let o = hashbeam(&[
        "compare",
        s,
        "--passes",
        "1",
        "--index",
        "kdtree",
        "--light-selection",
        "power",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let meters = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/instruments/meters.json");
    let o = hashbeam(&[
        "measure",
        meters.to_str().unwrap(),
        "--samples",
        "2",
        "--light-selection",
        "power",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_bad_value_names_the_flag_and_the_choices() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    std::fs::write(&scene, SCENE).unwrap();
    let s = scene.to_str().unwrap();
    for cmd in [
        vec!["render", s, "-o", "/nonexistent/x.exr"],
        vec!["compare", s, "--passes", "1"],
        vec!["measure", s],
    ] {
        let mut a = cmd.clone();
        a.extend(["--light-selection", "bvh"]);
        let o = hashbeam(&a);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{a:?} succeeded");
        assert!(
            e.contains("--light-selection") && e.contains("expected power or spatial, found `bvh`"),
            "{a:?}: {e}"
        );
    }
}

/// The flag is recorded with the image: a `--resume` with another selection is refused
/// naming it, one with the same selection continues.
#[test]
fn resume_refuses_another_selection() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("s.json");
    std::fs::write(&scene, SCENE).unwrap();
    let part = dir.path().join("part.exr");
    let (s, p) = (scene.to_str().unwrap(), part.to_str().unwrap());
    let base = [
        "render",
        s,
        "--integrator",
        "photon",
        "--threads",
        "2",
        "--force",
    ];
    let run = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        hashbeam(&a)
    };
    let o = run(&[
        "-o",
        p,
        "--pass-range",
        "0..1",
        "--light-selection",
        "power",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["--resume", p, "--light-selection", "spatial"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("--light-selection"),
        "{e}"
    );
    let o = run(&["--resume", p, "--light-selection", "power"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
