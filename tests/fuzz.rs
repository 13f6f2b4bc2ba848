//! A mutation fuzzer on stable Rust (issue 13): structure-aware generators and byte
//! mutators for the scene JSON, OBJ, VDB and PLY readers and for the index builders on
//! extreme values, through the library API. Every input runs under `catch_unwind`: a
//! panic is a failure (the input is written to `target/fuzz-findings/` and the test fails
//! at the end); for index builds that succeed, every structure must equal the
//! brute-force oracle on the set's queries.
//!
//! Bounded by default (fixed seed, about 40 s of inputs, inside `cargo test --release`).
//! `HASHBEAM_FUZZ_SECS=600 cargo test --release --test fuzz -- --nocapture` runs longer;
//! `HASHBEAM_FUZZ_SEED` changes the seed. The run prints the inputs per target.

use hashbeam::geometry::TriangleMesh;
use hashbeam::index::{BuildOptions, Index, IndexKind, Sphere, SphereIndex};
use hashbeam::math::{Mat4, Vec3};
use hashbeam::ply::read_ply_from;
use hashbeam::sampling::Rng;
use hashbeam::scene::Scene;
use hashbeam::volume::DensityGrid;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Values that break arithmetic: extremes, denormals, signed zeros, specials.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "0.5",
    "1e38",
    "-3.4e38",
    "3.4028235e38",
    "1e39",
    "1e-38",
    "1e-45",
    "1e-320",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "-2147483648",
    "99999999999999999999",
    "0.99999",
    "-0.99999",
    "1.0000001",
    "2",
    "7e7",
];

fn u(r: &mut Rng, n: usize) -> usize {
    if n == 0 {
        0
    } else {
        r.below(n as u32) as usize
    }
}

/// One random byte-level mutation.
fn mutate_bytes(r: &mut Rng, data: &mut Vec<u8>) {
    let n = data.len();
    match r.below(8) {
        0 if n > 0 => {
            let i = u(r, n);
            data[i] ^= 1 << r.below(8);
        }
        1 if n > 0 => {
            let i = u(r, n);
            data[i] = [0u8, 0xff, 0x7f, 0x80, b'"', b'{', b'}', b',', b'\n'][u(r, 9)];
        }
        2 if n > 0 => {
            let (a, len) = (u(r, n), 1 + u(r, 16));
            data.drain(a..(a + len).min(n));
        }
        3 if n > 0 => {
            let (a, len) = (u(r, n), 1 + u(r, 32));
            let chunk: Vec<u8> = data[a..(a + len).min(n)].to_vec();
            let at = u(r, n);
            data.splice(at..at, chunk);
        }
        4 if n > 0 => data.truncate(u(r, n)),
        5 => {
            let at = u(r, n + 1);
            let s = NUMBERS[u(r, NUMBERS.len())].as_bytes().to_vec();
            data.splice(at..at, s);
        }
        6 if n >= 4 => {
            // an extreme little-endian f32 or u32 over 4 bytes
            let at = u(r, n - 3);
            let v: [u8; 4] = match r.below(5) {
                0 => f32::MAX.to_le_bytes(),
                1 => f32::NAN.to_le_bytes(),
                2 => 1e-45f32.to_le_bytes(),
                3 => u32::MAX.to_le_bytes(),
                _ => (r.below(u32::MAX)).to_le_bytes(),
            };
            data[at..at + 4].copy_from_slice(&v);
        }
        _ => {
            let at = u(r, n + 1);
            data.insert(at.min(data.len()), r.below(256) as u8);
        }
    }
}

/// Structure-aware text mutation: replaces a number token by an extreme one.
fn mutate_number(r: &mut Rng, text: &str) -> String {
    let b = text.as_bytes();
    let starts: Vec<usize> = (0..b.len())
        .filter(|&i| {
            (b[i].is_ascii_digit() || b[i] == b'-')
                && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.'))
        })
        .collect();
    if starts.is_empty() {
        return text.to_string();
    }
    let s = starts[u(r, starts.len())];
    let mut e = s + 1;
    while e < b.len() && (b[e].is_ascii_digit() || b"-+.eE".contains(&b[e])) {
        e += 1;
    }
    format!(
        "{}{}{}",
        &text[..s],
        NUMBERS[u(r, NUMBERS.len())],
        &text[e..]
    )
}

fn mutate_text(r: &mut Rng, text: &str, rounds: usize) -> Vec<u8> {
    let mut t = text.to_string();
    let k = 1 + u(r, rounds);
    for _ in 0..k {
        if r.below(3) > 0 {
            t = mutate_number(r, &t);
        } else {
            let mut b = t.into_bytes();
            mutate_bytes(r, &mut b);
            t = String::from_utf8_lossy(&b).into_owned();
        }
    }
    t.into_bytes()
}

struct Fuzz {
    findings: Vec<String>,
    dir: PathBuf,
    tmp: tempfile::TempDir,
}

impl Fuzz {
    /// Runs `f` on `input`; a panic is recorded with the input.
    fn run(&mut self, target: &str, k: u64, input: &[u8], f: impl FnOnce(&[u8])) {
        if catch_unwind(AssertUnwindSafe(|| f(input))).is_err() {
            std::fs::create_dir_all(&self.dir).unwrap();
            let path = self.dir.join(format!("{target}-{k}.bin"));
            std::fs::write(&path, input).unwrap();
            self.findings.push(format!(
                "{target} input {k} panicked (saved to {})",
                path.display()
            ));
        }
    }
}

fn shipped(dir: &str, ext: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(Path::new(ROOT).join(dir))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some(ext))
        .map(|p| {
            let b = std::fs::read(&p).unwrap();
            (p, b)
        })
        .collect();
    v.sort();
    v
}

/// A random OBJ text: vertices with extreme values, faces with bad indices.
fn gen_obj(r: &mut Rng) -> String {
    let mut s = String::new();
    let nv = 1 + u(r, 8);
    for _ in 0..nv {
        let c = |r: &mut Rng| {
            if r.below(4) == 0 {
                NUMBERS[u(r, NUMBERS.len())].to_string()
            } else {
                format!("{}", r.uniform() * 4.0 - 2.0)
            }
        };
        s += &format!("v {} {} {}\n", c(r), c(r), c(r));
        if r.below(2) == 0 {
            s += &format!("vn {} {} {}\n", c(r), c(r), c(r));
        }
    }
    for _ in 0..1 + u(r, 6) {
        let idx = |r: &mut Rng| -> String {
            match r.below(6) {
                0 => NUMBERS[u(r, NUMBERS.len())].to_string(),
                1 => format!("{}//{}", 1 + u(r, nv), 1 + u(r, nv + 2)),
                2 => format!("-{}", 1 + u(r, nv + 1)),
                _ => format!("{}", 1 + u(r, nv)),
            }
        };
        let k = 1 + u(r, 5);
        let f: Vec<String> = (0..k).map(|_| idx(r)).collect();
        s += &format!("f {}\n", f.join(" "));
    }
    s
}

/// A random PLY file: header variants and a body with extreme values.
fn gen_ply(r: &mut Rng) -> Vec<u8> {
    let n = u(r, 6);
    let format = ["binary_little_endian", "binary_big_endian", "ascii"][u(r, 3)];
    let ty = ["float", "double", "float", "int", "uchar"][u(r, 5)];
    let mut h = format!("ply\nformat {format} 1.0\nelement vertex {n}\n");
    for p in ["x", "y", "z", "radius"] {
        if r.below(12) > 0 {
            h += &format!("property {ty} {p}\n");
        }
    }
    h += "end_header\n";
    let mut b = h.into_bytes();
    let val = |r: &mut Rng| -> f64 {
        match r.below(4) {
            0 => NUMBERS[u(r, NUMBERS.len())].parse().unwrap_or(0.0),
            _ => r.uniform() as f64 * 2.0 - 1.0,
        }
    };
    for _ in 0..n * 4 {
        let v = val(r);
        match (format, ty) {
            ("ascii", _) => b.extend(format!("{v} ").bytes()),
            (_, "double") if format.ends_with("little_endian") => b.extend(v.to_le_bytes()),
            (_, "double") => b.extend(v.to_be_bytes()),
            (f, _) if f.ends_with("little_endian") => b.extend((v as f32).to_le_bytes()),
            _ => b.extend((v as f32).to_be_bytes()),
        }
    }
    if r.below(3) == 0 {
        mutate_bytes(r, &mut b);
    }
    b
}

/// A random extreme sphere set.
fn gen_spheres(r: &mut Rng) -> Vec<Sphere> {
    let n = 1 + u(r, 300);
    let scale = [1.0f32, 1e-18, 1e18, 1e-30, 1e30, 3e38, 1e-40][u(r, 7)];
    let rscale = [0.01f32, 0.0, 1e-18, 1e18, 1e-38, 1e30, 1.0][u(r, 7)];
    let same = r.below(4) == 0;
    let c0 = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * scale;
    (0..n)
        .map(|_| {
            let c = if same {
                c0
            } else {
                Vec3::new(r.uniform() - 0.5, r.uniform() - 0.5, r.uniform() - 0.5) * scale
            };
            let rad = match r.below(5) {
                0 => 0.0,
                _ => rscale * r.uniform(),
            };
            Sphere::new(c, rad)
        })
        .collect()
}

fn index_case(spheres: &[Sphere], r: &mut Rng) -> Result<(), String> {
    let opts = BuildOptions::default();
    let Ok(oracle) = Index::build(IndexKind::Brute, spheres, &opts) else {
        for k in IndexKind::ALL {
            if Index::build(k, spheres, &opts).is_ok() {
                return Err(format!("{k} accepted a set the oracle refuses"));
            }
        }
        return Ok(());
    };
    for k in [
        IndexKind::Kdtree,
        IndexKind::Grid,
        IndexKind::Bvh,
        IndexKind::Hashtree,
    ] {
        let idx = Index::build(k, spheres, &opts).map_err(|e| format!("{k}: {e}"))?;
        for _ in 0..20 {
            let a = spheres[u(r, spheres.len())];
            let b = spheres[u(r, spheres.len())];
            let p = a.center * 0.5 + b.center * 0.5;
            let mut got = Vec::new();
            idx.covering(p, |i| got.push(i));
            got.sort_unstable();
            if got != oracle.covering_vec(p) {
                return Err(format!("{k}: covering({p:?}) differs from brute force"));
            }
            let d = b.center * 0.5 - a.center * 0.5;
            let mut got: Vec<u32> = Vec::new();
            idx.crossing(a.center, d, 0.0, 2.0, |h| got.push(h.index));
            got.sort_unstable();
            let want: Vec<u32> = oracle
                .crossing_vec(a.center, d, 0.0, 2.0)
                .iter()
                .map(|h| h.index)
                .collect();
            if got != want {
                return Err(format!(
                    "{k}: crossing from {:?} differs from brute force",
                    a.center
                ));
            }
        }
    }
    Ok(())
}

#[test]
fn fuzz_readers_and_index_builders() {
    let secs: f64 = std::env::var("HASHBEAM_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40.0);
    let seed: u64 = std::env::var("HASHBEAM_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let mut fz = Fuzz {
        findings: Vec::new(),
        dir: Path::new(ROOT).join("target/fuzz-findings"),
        tmp: tempfile::tempdir().unwrap(),
    };
    let scenes = shipped("scenes", "json");
    let objs = shipped("scenes/meshes", "obj");
    let vdbs = shipped("volumes", "vdb");
    let targets = ["scene", "obj", "vdb", "ply", "index"];
    // equal shares of the time, one target after another (time-bounded, so the count of
    // inputs varies with the machine; the sequence for a given count does not)
    let share = Duration::from_secs_f64(secs / targets.len() as f64);
    let mut counts = Vec::new();
    for (ti, target) in targets.iter().enumerate() {
        let mut r = Rng::keyed(&[seed, 13, ti as u64]);
        let start = Instant::now();
        let mut k = 0u64;
        while start.elapsed() < share {
            k += 1;
            match *target {
                "scene" => {
                    let (path, text) = &scenes[u(&mut r, scenes.len())];
                    let input = mutate_text(&mut r, &String::from_utf8_lossy(text), 4);
                    fz.run(target, k, &input, |b| {
                        let _ = Scene::from_json(&String::from_utf8_lossy(b), path);
                    });
                }
                "obj" => {
                    let input = if r.below(2) == 0 {
                        gen_obj(&mut r).into_bytes()
                    } else {
                        let (_, text) = &objs[u(&mut r, objs.len())];
                        mutate_text(&mut r, &String::from_utf8_lossy(text), 4)
                    };
                    let path = fz.tmp.path().join("m.obj");
                    std::fs::write(&path, &input).unwrap();
                    fz.run(target, k, &input, |_| {
                        let _ = TriangleMesh::load_obj(&path);
                    });
                }
                "vdb" => {
                    let (_, bytes) = &vdbs[u(&mut r, vdbs.len())];
                    let mut input = bytes.clone();
                    for _ in 0..1 + u(&mut r, 3) {
                        mutate_bytes(&mut r, &mut input);
                    }
                    let path = fz.tmp.path().join("v.vdb");
                    std::fs::write(&path, &input).unwrap();
                    fz.run(target, k, &input, |_| {
                        for g in ["density", "density_half", "temperature"] {
                            let _ = DensityGrid::from_vdb(&path, g, Mat4::IDENTITY);
                        }
                    });
                }
                "ply" => {
                    let input = gen_ply(&mut r);
                    fz.run(target, k, &input, |b| {
                        let _ = read_ply_from(b, Path::new("fuzz.ply"), Some(b.len() as u64));
                    });
                }
                _ => {
                    let spheres = gen_spheres(&mut r);
                    let mut q = Rng::keyed(&[seed, k]);
                    let mut bytes = Vec::new();
                    for s in &spheres {
                        for v in [s.center.x, s.center.y, s.center.z, s.radius] {
                            bytes.extend(v.to_le_bytes());
                        }
                    }
                    let mut result = Ok(());
                    fz.run(target, k, &bytes, |_| result = index_case(&spheres, &mut q));
                    if let Err(e) = result {
                        fz.findings.push(format!("index input {k}: {e}"));
                    }
                }
            }
        }
        counts.push((target, k));
    }
    let total: u64 = counts.iter().map(|c| c.1).sum();
    println!("fuzz: seed {seed}, {secs} s, {total} inputs: {counts:?}");
    assert!(fz.findings.is_empty(), "{}", fz.findings.join("\n"));
}
