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
