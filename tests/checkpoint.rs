//! Checkpoint files (issue 12): lossless round trip, the scene digest, `merge` and its
//! refusals, atomic writes, and `hashbeam merge` end to end. Cases are described in
//! tests/README.md.

use hashbeam::film::checkpoint::read_checkpoint_with_meta;
use hashbeam::film::{
    ExrMetadata, Film, RangeSet, RenderRecord, SceneDigest, Unit, read_checkpoint, read_exr,
    write_checkpoint,
};
use std::path::{Path, PathBuf};

/// splitmix64: a fixed stream of test bits.
struct Bits(u64);
impl Bits {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// A positive sum of radiance-like magnitude spread over many decades.
    fn sum(&mut self) -> f64 {
        let u = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        let e = (self.next() % 40) as i32 - 20;
        u * 10f64.powi(e)
    }
}

fn record(held: &str) -> RenderRecord {
    RenderRecord {
        digest: SceneDigest {
            scene: ("scenes/cornell.json".into(), "a".repeat(64)),
            inputs: vec![("meshes/bunny.obj".into(), "b".repeat(64))],
        },
        integrator: "photon".into(),
        settings: vec![
            ("k".into(), "50".into()),
            ("photons".into(), "100000".into()),
        ],
        seed: 1,
        unit: Unit::Passes,
        total: Some(16),
        held: held.parse().unwrap(),
    }
}

fn film(w: u32, h: u32, samples: u64, seed: u64) -> Film {
    let mut b = Bits(seed);
    let sums = (0..w * h).map(|_| [b.sum(), b.sum(), b.sum()]).collect();
    Film::from_sums(w, h, sums, samples).unwrap()
}

fn no_temp_files(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect()
}

#[test]
fn round_trip_is_bit_exact_and_keeps_the_record() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("part.exr");
    // arbitrary bit patterns too: infinities, NaN payloads, subnormals, negative zero
    let mut b = Bits(7);
    let (w, h) = (13, 7);
    let sums: Vec<[f64; 3]> = (0..w * h)
        .map(|i| {
            if i % 3 == 0 {
                [
                    f64::from_bits(b.next()),
                    f64::from_bits(b.next()),
                    f64::from_bits(b.next()),
                ]
            } else {
                [b.sum(), b.sum(), -0.0]
            }
        })
        .collect();
    let f = Film::from_sums(w, h, sums, 12_345_678_901).unwrap();
    let mut rec = record("0..3, 5..9");
    rec.digest.scene.0 = "scènes/cornell €.json".into();
    rec.settings
        .push(("note".into(), "ünïcode \u{1d11e}".into()));
    rec.seed = u64::MAX;
    rec.total = None;
    let meta = ExrMetadata {
        command_line: "hashbeam render x".into(),
        scene: "x.json".into(),
        integrator: "photon".into(),
        spp: 3,
        seed: 9,
        render_time_s: 1.25,
    };
    write_checkpoint(&path, &f, &rec, &meta).unwrap();
    let (g, r, m) = read_checkpoint_with_meta(&path).unwrap();
    assert_eq!((g.width(), g.height(), g.samples()), (w, h, 12_345_678_901));
    for (a, b) in f.sums().iter().zip(g.sums()) {
        for c in 0..3 {
            assert_eq!(a[c].to_bits(), b[c].to_bits());
        }
    }
    assert_eq!(r, rec);
    assert_eq!(m.command_line, meta.command_line);
    assert_eq!(m.render_time_s, 1.25);
    // the visible channels are the mean, readable by any EXR reader
    let (rw, rh, px) = read_exr(&path).unwrap();
    assert_eq!((rw, rh), (w, h));
    let mean = f.image();
    for (a, b) in px.iter().zip(&mean) {
        for (x, y) in [(a.r, b.r), (a.g, b.g), (a.b, b.b)] {
            assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()));
        }
    }
    assert!(no_temp_files(dir.path()).is_empty());
}

/// Writes `film` with `record` as `dir/name` and returns its path.
fn part(dir: &Path, name: &str, film: &Film, record: &RenderRecord) -> PathBuf {
    let p = dir.join(name);
    write_checkpoint(&p, film, record, &ExrMetadata::default()).unwrap();
    p
}

/// Reads the parts back and merges them, returning the error text on refusal.
fn merge_files(paths: &[PathBuf]) -> Result<(Film, RenderRecord), String> {
    let mut parts = Vec::new();
    for p in paths {
        let (f, r) = read_checkpoint(p).map_err(|e| e.to_string())?;
        parts.push((p.clone(), f, r));
    }
    hashbeam::film::merge(&parts).map_err(|e| e.to_string())
}

fn assert_has(msg: &str, needles: &[&str]) {
    for n in needles {
        assert!(msg.contains(n), "expected `{n}` in: {msg}");
    }
}

#[test]
fn merge_sums_the_parts_in_pass_order() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (9, 5);
    let fa = film(w, h, 4, 1);
    let fb = film(w, h, 4, 2);
    let fc = film(w, h, 2, 3);
    let a = part(dir.path(), "a.exr", &fa, &record("0..4"));
    let b = part(dir.path(), "b.exr", &fb, &record("4..8"));
    let c = part(dir.path(), "c.exr", &fc, &record("12..14"));
    let (m, r) = merge_files(&[c.clone(), a.clone(), b.clone()]).unwrap();
    assert_eq!(r.held.to_string(), "0..8, 12..14");
    assert_eq!(r.held.missing(16).to_string(), "8..12, 14..16");
    assert_eq!(m.samples(), 10);
    // reference: the sums added in pass order, starting from zero as one run does
    for (i, s) in m.sums().iter().enumerate() {
        for (ch, got) in s.iter().enumerate() {
            let want = ((0.0 + fa.sums()[i][ch]) + fb.sums()[i][ch]) + fc.sums()[i][ch];
            assert_eq!(got.to_bits(), want.to_bits(), "pixel {i} channel {ch}");
        }
    }
    // any order of the arguments gives the same bits
    let (m2, _) = merge_files(&[b, c, a]).unwrap();
    assert_eq!(m.sums(), m2.sums());
    // the result is a checkpoint and merges again
    let out = part(dir.path(), "ab.exr", &m, &r);
    let fd = film(w, h, 2, 4);
    let d = part(dir.path(), "d.exr", &fd, &record("8..12, 14..16"));
    let (all, rall) = merge_files(&[out, d]).unwrap();
    assert_eq!(rall.held.missing(16), RangeSet::new());
    assert_eq!(all.samples(), 12);
}

#[test]
fn merge_refuses_overlapping_ranges_naming_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = part(dir.path(), "a.exr", &film(4, 4, 6, 1), &record("0..6"));
    let b = part(dir.path(), "b.exr", &film(4, 4, 6, 2), &record("4..10"));
    let e = merge_files(&[a, b]).unwrap_err();
    assert_has(
        &e,
        &["a.exr", "b.exr", "holds passes 4..6", "0..6", "4..10"],
    );
}

#[test]
fn merge_refuses_another_render_naming_each_difference() {
    let dir = tempfile::tempdir().unwrap();
    let base = record("0..4");
    let a = part(dir.path(), "a.exr", &film(4, 4, 4, 1), &base);
    type Edit = Box<dyn Fn(&mut RenderRecord)>;
    let cases: Vec<(&str, Edit, Vec<&str>)> = vec![
        (
            "scene",
            Box::new(|r| r.digest.scene.1 = "c".repeat(64)),
            vec!["scene edited", "scenes/cornell.json"],
        ),
        (
            "mesh",
            Box::new(|r| r.digest.inputs[0].1 = "d".repeat(64)),
            vec!["mesh meshes/bunny.obj changed"],
        ),
        (
            "setting",
            Box::new(|r| r.settings[1].1 = "200000".into()),
            vec!["setting photons: 100000 in ", "a.exr, 200000 in ", "b.exr"],
        ),
        (
            "seed",
            Box::new(|r| r.seed = 2),
            vec!["seed 1 in ", "a.exr, 2 in "],
        ),
        (
            "integrator",
            Box::new(|r| r.integrator = "reverse".into()),
            vec!["integrator photon in ", "reverse in "],
        ),
        (
            "total",
            Box::new(|r| r.total = Some(32)),
            vec!["schedule total 16 in ", "32 in "],
        ),
        (
            "two at once",
            Box::new(|r| {
                r.seed = 5;
                r.settings.remove(0);
            }),
            vec!["setting k: 50 in ", "not set in ", "seed 1 in "],
        ),
    ];
    for (what, edit, needles) in cases {
        let mut r = base.clone();
        r.held = "4..8".parse().unwrap();
        edit(&mut r);
        let b = part(dir.path(), "b.exr", &film(4, 4, 4, 2), &r);
        let e = merge_files(&[a.clone(), b]).expect_err(what);
        assert_has(&e, &needles);
        assert_has(&e, &["b.exr: not the same render as "]);
    }
    // another image size
    let b = part(dir.path(), "b.exr", &film(5, 4, 4, 2), &record("4..8"));
    let e = merge_files(&[a, b]).unwrap_err();
    assert_has(&e, &["b.exr", "image size 5 x 4", "4 x 4"]);
}

#[test]
fn files_that_are_not_checkpoints_are_refused_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.exr");
    hashbeam::film::write_exr(
        &plain,
        2,
        2,
        &[hashbeam::spectrum::Rgb::splat(1.0); 4],
        &ExrMetadata::default(),
    )
    .unwrap();
    let e = read_checkpoint(&plain).unwrap_err().to_string();
    assert_has(
        &e,
        &[
            "plain.exr",
            "not a hashbeam checkpoint",
            "hashbeam.checkpoint",
        ],
    );
    let text = dir.path().join("notes.exr");
    std::fs::write(&text, "hello, not an image").unwrap();
    let e = read_checkpoint(&text).unwrap_err().to_string();
    assert_has(
        &e,
        &[
            "notes.exr",
            "not a hashbeam checkpoint",
            "not an OpenEXR file",
        ],
    );
    let empty = dir.path().join("empty.exr");
    std::fs::write(&empty, "").unwrap();
    let e = read_checkpoint(&empty).unwrap_err().to_string();
    assert_has(&e, &["empty.exr", "an empty file"]);
    let e = read_checkpoint(&dir.path().join("absent.exr"))
        .unwrap_err()
        .to_string();
    assert_has(&e, &["absent.exr"]);
}

/// A scene referencing a mesh and a VDB, copied into `dir`.
fn scene_in(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    std::fs::create_dir_all(dir.join("vol")).unwrap();
    std::fs::copy(
        root.join("scenes/meshes/lampshade.obj"),
        dir.join("meshes/shade.obj"),
    )
    .unwrap();
    std::fs::copy(root.join("volumes/ramp.vdb"), dir.join("vol/ramp.vdb")).unwrap();
    let scene = dir.join("scene.json");
    std::fs::write(
        &scene,
        r#"{
  "camera": { "position": [0, 0, 5], "look_at": [0, 0, 0], "resolution": [8, 8] },
  "media": [ { "name": "fog", "type": "grid", "file": "vol/ramp.vdb", "grid": "density",
               "sigma_a": 0.1, "sigma_s": 0.5 } ],
  "shapes": [
    { "type": "mesh", "file": "meshes/shade.obj", "material": { "type": "diffuse", "albedo": 0.5 } },
    { "type": "mesh", "file": "meshes/shade.obj", "material": { "type": "diffuse", "albedo": 0.2 } }
  ]
}"#,
    )
    .unwrap();
    scene
}

fn with_digest(d: SceneDigest) -> RenderRecord {
    RenderRecord {
        digest: d,
        ..record("0..4")
    }
}

fn append(path: &Path, bytes: &[u8]) {
    let mut v = std::fs::read(path).unwrap();
    v.extend_from_slice(bytes);
    std::fs::write(path, v).unwrap();
}

#[test]
fn scene_digest_names_the_edited_scene_mesh_or_vdb() {
    use hashbeam::scene::{referenced_files, scene_digest};
    let dir = tempfile::tempdir().unwrap();
    let scene = scene_in(dir.path());
    let files = referenced_files(&scene).unwrap();
    let written: Vec<&str> = files.iter().map(|f| f.written.as_str()).collect();
    // the mesh is named twice and listed once; shapes come before media
    assert_eq!(written, ["meshes/shade.obj", "vol/ramp.vdb"]);
    assert_eq!(files[0].field, "shapes[0].file");
    assert_eq!(files[1].field, "media[0].file");
    let d0 = scene_digest(&scene).unwrap();
    assert_eq!(d0.scene.0, scene.display().to_string());
    // reference: coreutils' `sha256sum` of each file
    let sha256sum = |p: &Path| {
        let out = std::process::Command::new("sha256sum")
            .arg(p)
            .output()
            .unwrap();
        String::from_utf8(out.stdout).unwrap()[..64].to_string()
    };
    assert_eq!(d0.scene.1, sha256sum(&scene));
    assert_eq!(
        d0.inputs[0].1,
        sha256sum(&dir.path().join("meshes/shade.obj"))
    );
    assert_eq!(d0.inputs[1].1, sha256sum(&dir.path().join("vol/ramp.vdb")));
    let r0 = with_digest(d0.clone());
    let check = |what: &str| {
        let r = with_digest(scene_digest(&scene).unwrap());
        r0.check_same_render(&r, "part.exr")
            .map_err(|e| e.to_string())
            .map(|()| what.to_string())
    };
    assert!(check("unchanged").is_ok());

    let orig = std::fs::read(&scene).unwrap();
    append(&scene, b"\n");
    let e = check("scene").unwrap_err();
    assert_has(&e, &["part.exr: not the same render", "scene edited"]);
    assert!(!e.contains("changed"), "{e}");
    std::fs::write(&scene, &orig).unwrap();
    assert!(check("restored").is_ok());

    let mesh = dir.path().join("meshes/shade.obj");
    let orig_mesh = std::fs::read(&mesh).unwrap();
    append(&mesh, b"# edited\n");
    let e = check("mesh").unwrap_err();
    assert_has(&e, &["mesh meshes/shade.obj changed"]);
    assert!(!e.contains("scene edited") && !e.contains("VDB"), "{e}");
    std::fs::write(&mesh, &orig_mesh).unwrap();

    let vdb = dir.path().join("vol/ramp.vdb");
    append(&vdb, &[0]);
    let e = check("vdb").unwrap_err();
    assert_has(&e, &["VDB vol/ramp.vdb changed"]);
    assert!(!e.contains("mesh"), "{e}");

    // the same files elsewhere (another machine's checkout) are the same render
    let other = tempfile::tempdir().unwrap();
    let moved = scene_in(other.path());
    let rm = with_digest(scene_digest(&moved).unwrap());
    r0.check_same_render(&rm, "moved.exr").unwrap();

    // a referenced file that cannot be read is named with its field
    std::fs::remove_file(&vdb).unwrap();
    let e = scene_digest(&scene).unwrap_err().to_string();
    assert_has(&e, &["scene.json", "media[0].file", "ramp.vdb"]);
}

fn hashbeam(args: &[&std::ffi::OsStr]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn merge_cli_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (w, h) = (6, 4);
    let films = [film(w, h, 4, 11), film(w, h, 4, 12), film(w, h, 4, 13)];
    let p0 = part(d, "part0.exr", &films[0], &record("0..4"));
    let p1 = part(d, "part1.exr", &films[1], &record("4..8"));
    let p2 = part(d, "part2.exr", &films[2], &record("12..16"));
    let out = d.join("final.exr");
    let (code, stdout, stderr) = hashbeam(&[
        "merge".as_ref(),
        p0.as_os_str(),
        p1.as_os_str(),
        p2.as_os_str(),
        "-o".as_ref(),
        out.as_os_str(),
        "--exposure".as_ref(),
        "-1".as_ref(),
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert_has(
        &stdout,
        &[
            "merged 3 parts: holds passes 0..8, 12..16 (12 passes, 12 samples per pixel)",
            "missing passes 8..12 (4 of 16)",
            "final.exr",
            "final.png",
        ],
    );
    let (m, r) = read_checkpoint(&out).unwrap();
    assert_eq!(r.held.to_string(), "0..8, 12..16");
    assert_eq!(m.samples(), 12);
    for (i, s) in m.sums().iter().enumerate() {
        for (c, got) in s.iter().enumerate() {
            let want: f64 = films.iter().map(|f| f.sums()[i][c]).sum();
            assert!((got - want).abs() <= 1e-12 * want.abs(), "pixel {i}");
        }
    }
    assert!(d.join("final.png").is_file());
    assert!(no_temp_files(d).is_empty(), "{:?}", no_temp_files(d));

    // the missing range completes it
    let p3 = part(d, "part3.exr", &film(w, h, 4, 14), &record("8..12"));
    let (code, stdout, _) = hashbeam(&[
        "merge".as_ref(),
        out.as_os_str(),
        p3.as_os_str(),
        "-o".as_ref(),
        d.join("all.exr").as_os_str(),
    ]);
    assert_eq!(code, 0);
    assert_has(&stdout, &["complete: all 16 passes"]);

    // refusals: exit status 1, the message on stderr
    let (code, _, stderr) = hashbeam(&[
        "merge".as_ref(),
        p0.as_os_str(),
        out.as_os_str(),
        "-o".as_ref(),
        d.join("x.exr").as_os_str(),
    ]);
    assert_eq!(code, 1);
    assert_has(&stderr, &["final.exr", "part0.exr", "holds passes 0..4"]);
    let plain = d.join("plain.exr");
    hashbeam::film::write_exr(&plain, w, h, &films[0].image(), &ExrMetadata::default()).unwrap();
    let (code, _, stderr) = hashbeam(&[
        "merge".as_ref(),
        p0.as_os_str(),
        plain.as_os_str(),
        "-o".as_ref(),
        d.join("x.exr").as_os_str(),
    ]);
    assert_eq!(code, 1);
    assert_has(&stderr, &["plain.exr", "not a hashbeam checkpoint"]);
    assert!(!d.join("x.exr").exists());

    // an output that cannot be written is refused before any part is read (the part
    // named here does not exist)
    let (code, _, stderr) = hashbeam(&[
        "merge".as_ref(),
        d.join("absent.exr").as_os_str(),
        "-o".as_ref(),
        d.join("no/such/dir/x.exr").as_os_str(),
    ]);
    assert_eq!(code, 1);
    assert_has(&stderr, &["no/such/dir"]);
    assert!(!stderr.contains("absent.exr"), "{stderr}");

    // help with examples
    let (code, stdout, _) = hashbeam(&["merge".as_ref(), "--help".as_ref()]);
    assert_eq!(code, 0);
    assert_has(
        &stdout,
        &[
            "Examples:",
            "hashbeam merge part0.exr part1.exr -o final.exr",
        ],
    );
}
