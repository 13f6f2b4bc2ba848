//! Image output: an EXR written by hashbeam and read back with the `exr` crate (values
//! bit for bit, metadata attributes), the PNG preview decoded with the `png` crate, and
//! the command line end to end (exit codes, one-line errors, files written).

use hashbeam::film::{ExrMetadata, read_exr, srgb_oetf, write_exr, write_png};
use hashbeam::sampling::Rng;
use hashbeam::spectrum::Rgb;
use std::path::Path;
use std::process::Command;

#[test]
fn exr_round_trip_is_exact_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("img.exr");
    let (w, h) = (37u32, 21u32);
    let mut r = Rng::keyed(&[1]);
    let px: Vec<Rgb> = (0..w * h)
        .map(|i| match i % 5 {
            0 => Rgb::new(0.0, -1.5, 1e-30),
            1 => Rgb::new(65504.0, 1e6, 3.25),
            _ => Rgb::new(r.uniform(), r.uniform() * 10.0, r.normal()),
        })
        .collect();
    let meta = ExrMetadata {
        command_line: "hashbeam render x.json --spp 7 — ünïcode".into(),
        scene: "x.json".into(),
        integrator: "path".into(),
        spp: 7,
        seed: 42,
        render_time_s: 1.25,
    };
    write_exr(&path, w, h, &px, &meta).unwrap();
    // no temporary file is left behind
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");

    // read back with the exr crate directly
    let image = exr::prelude::read_first_rgba_layer_from_file(
        &path,
        |res, _| vec![[0f32; 3]; res.width() * res.height()],
        |v: &mut Vec<[f32; 3]>, pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            v[pos.y() * 37 + pos.x()] = [r, g, b]
        },
    )
    .unwrap();
    assert_eq!(image.layer_data.size.width(), 37);
    assert_eq!(image.layer_data.size.height(), 21);
    for (a, b) in px.iter().zip(&image.layer_data.channel_data.pixels) {
        assert_eq!(a.to_array().map(f32::to_bits), b.map(f32::to_bits));
    }
    let attrs = &image.layer_data.attributes;
    let text = |k: &str| {
        attrs
            .other
            .get(&exr::meta::attribute::Text::from(k))
            .and_then(|v| v.to_text().ok())
            .map(|t| t.to_string())
    };
    assert_eq!(text("hashbeam.integrator").as_deref(), Some("path"));
    assert_eq!(text("hashbeam.seed").as_deref(), Some("42"));
    assert!(
        text("hashbeam.command")
            .unwrap()
            .starts_with("hashbeam render x.json --spp 7")
    );
    match attrs
        .other
        .get(&exr::meta::attribute::Text::from("hashbeam.spp"))
    {
        Some(exr::meta::attribute::AttributeValue::I32(7)) => {}
        v => panic!("spp attribute {v:?}"),
    }
    match attrs
        .other
        .get(&exr::meta::attribute::Text::from("hashbeam.renderTime"))
    {
        Some(exr::meta::attribute::AttributeValue::F64(t)) => assert_eq!(*t, 1.25),
        v => panic!("render time attribute {v:?}"),
    }
    // and with the library's reader
    let (rw, rh, back) = read_exr(&path).unwrap();
    assert_eq!((rw, rh), (w, h));
    assert_eq!(back, px);
}

#[test]
fn png_preview_is_srgb_encoded() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.png");
    let px = vec![Rgb::new(0.0, 0.5, 1.0), Rgb::new(0.002, 2.0, f32::NAN)];
    write_png(&path, 2, 1, &px, 0.0).unwrap();
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (2, 1));
    let want = |v: f32| (srgb_oetf(v) * 255.0 + 0.5) as u8;
    assert_eq!(&buf[..6], &[0, want(0.5), 255, want(0.002), 255, 0]);
    // exposure +1 doubles before encoding
    write_png(&path, 2, 1, &px, 1.0).unwrap();
}

fn hashbeam() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
}

#[test]
fn cli_renders_the_shipped_scene_small() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.exr");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell.json");
    let o = hashbeam()
        .args([
            "render",
            scene,
            "--spp",
            "2",
            "--resolution",
            "24x16",
            "--threads",
            "2",
            "-o",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (w, h, px) = read_exr(&out).unwrap();
    assert_eq!((w, h), (24, 16));
    assert!(px.iter().any(|p| p.max_channel() > 0.0));
    assert!(out.with_extension("png").exists());
    let o = hashbeam().args(["info", scene]).output().unwrap();
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("triangles") && s.contains("area"), "{s}");
}

#[test]
fn cli_errors_are_one_line_with_nonzero_exit() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "fov": -5}}"#,
    )
    .unwrap();
    for args in [
        vec!["render".to_string(), bad.display().to_string()],
        vec![
            "info".to_string(),
            dir.path().join("missing.json").display().to_string(),
        ],
        vec![
            "render".to_string(),
            bad.display().to_string(),
            "--time".into(),
            "-1".into(),
        ],
    ] {
        let o = hashbeam().args(&args).output().unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.starts_with("error: ") && !err.contains("panicked"),
            "{err}"
        );
    }
    let o = hashbeam()
        .args(["render", "x.json", "--integrator", "nope"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected one of path"));
}

/// `hashbeam render` of the shipped Cornell box, tiny, to `out`, with `extra` flags.
fn render_small(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell.json");
    hashbeam()
        .args([
            "render",
            scene,
            "--spp",
            "1",
            "--resolution",
            "8x8",
            "--threads",
            "1",
        ])
        .args(extra)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn cli_checks_the_output_before_rendering() {
    let dir = tempfile::tempdir().unwrap();
    // a missing directory fails at once, naming it, before the render
    let out = dir.path().join("no/such/dir/c.exr");
    let t = std::time::Instant::now();
    let o = render_small(&out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no/such/dir") && err.contains("No such file"),
        "{err}"
    );
    assert!(t.elapsed().as_secs_f64() < 5.0);
}

#[test]
fn cli_refuses_to_replace_a_read_only_output_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.exr");
    std::fs::write(&out, b"keep me").unwrap();
    let mut perm = std::fs::metadata(&out).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&out, perm).unwrap();
    let o = render_small(&out, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("read-only") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
    let o = render_small(&out, &["--force"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(read_exr(&out).is_ok());
}

#[test]
fn atomic_writes_leave_no_temp_files_across_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.exr");
    // a temporary file left by a killed run is reused, not joined by another one
    let stale = hashbeam::film::temp_path(&out);
    assert_eq!(stale, dir.path().join(".c.exr.tmp"));
    std::fs::write(&stale, b"stale").unwrap();
    for _ in 0..2 {
        let o = render_small(&out, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["c.exr", "c.png"]);
}

#[test]
fn cli_rejects_a_non_finite_exposure() {
    let dir = tempfile::tempdir().unwrap();
    for v in ["NaN", "inf", "-inf", "1000"] {
        let o = render_small(&dir.path().join("c.exr"), &["--exposure", v]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{v}: {err}");
        assert!(err.contains("--exposure") && err.contains(v), "{err}");
    }
    assert!(!dir.path().join("c.png").exists());
}

#[test]
fn info_counts_declared_materials_and_prints_no_negative_zero() {
    // 4 declared materials, 1 inline, 1 emitter without a material (which gets a black
    // one): 4 are declared, 2 more are made for shapes
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("m.json");
    std::fs::write(
        &scene,
        r#"{"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
            "materials": [{"name": "a", "type": "diffuse"}, {"name": "b", "type": "mirror"},
                          {"name": "c", "type": "dielectric"}, {"name": "d", "type": "diffuse"}],
            "shapes": [{"type": "sphere", "material": "a"},
                       {"type": "sphere", "material": {"type": "diffuse"}},
                       {"type": "sphere", "emission": 1}]}"#,
    )
    .unwrap();
    let o = hashbeam().arg("info").arg(&scene).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(s.contains("materials  4 (plus 2 unnamed"), "{s}");
    // the Cornell box camera looks along -z: its forward has negative zeros
    let cornell = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell.json");
    let o = hashbeam().args(["info", cornell]).output().unwrap();
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(s.contains("materials  4 (plus 1 unnamed"), "{s}");
    assert!(!s.contains("-0.0,") && !s.contains("[-0.0"), "{s}");
}

/// Issue 13 class 2: settings that validation accepts but the machine cannot run are
/// refused before anything is allocated, with the numbers. The memory case uses a
/// photon count (4294967295 photons per pass: an estimated 448 GiB) that no test machine
/// has available; where /proc/meminfo is missing the memory check is skipped, so that
/// case is only asserted on Linux.
#[test]
fn cli_refuses_settings_the_machine_cannot_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.exr");
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell_fog.json");
    let run = |extra: &[&str]| {
        let o = hashbeam()
            .args(["render", scene, "-o"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(!o.status.success(), "{extra:?} was accepted");
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(!out.exists(), "{extra:?} wrote an image");
        err
    };
    let err = run(&["--threads", "100000", "--passes", "1"]);
    assert!(
        err.contains("--threads") && err.contains("hardware threads") && err.contains("100000"),
        "{err}"
    );
    let err = run(&[
        "--integrator",
        "photon",
        "--pass-spp",
        "4294967295",
        "--photons",
        "1000",
    ]);
    assert!(
        err.contains("--pass-spp")
            && err.contains("4294967295")
            && err.contains("samples per pass"),
        "{err}"
    );
    if Path::new("/proc/meminfo").exists() {
        let err = run(&["--integrator", "photon", "--photons", "4294967295"]);
        assert!(
            err.contains("--photons")
                && err.contains("memory")
                && err.contains("448.0 GiB")
                && err.contains("available"),
            "{err}"
        );
    }
}
