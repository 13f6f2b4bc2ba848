//! PLY sphere sets: round trips through `write_ply` / `read_ply`, the other encodings and
//! property types the reader accepts, and every malformed case it must reject with a
//! clear error (never a panic, never an allocation of a claimed count).

use hashbeam::Error;
use hashbeam::datasets::Dataset;
use hashbeam::index::Sphere;
use hashbeam::math::Vec3;
use hashbeam::ply::{SphereSet, read_ply, read_ply_from, write_ply, write_ply_to};
use hashbeam::spectrum::Rgb;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hashbeam-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Reads `bytes` as the file `name` (with its length known, as for a real file).
fn read_bytes(bytes: &[u8], name: &str) -> Result<SphereSet, Error> {
    read_ply_from(bytes, Path::new(name), Some(bytes.len() as u64))
}

/// The error's message, checking that it names the file.
fn err_text(r: Result<SphereSet, Error>, name: &str) -> String {
    let e = r.expect_err("expected an error");
    let s = e.to_string();
    assert!(s.contains(name), "error does not name the file {name}: {s}");
    s
}

fn header(format: &str, count: usize, props: &[(&str, &str)]) -> Vec<u8> {
    let mut h = format!("ply\nformat {format} 1.0\nelement vertex {count}\n");
    for (t, n) in props {
        h += &format!("property {t} {n}\n");
    }
    h += "end_header\n";
    h.into_bytes()
}

const XYZR: [(&str, &str); 4] = [
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("float", "radius"),
];

fn le_payload(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn sample_set(n: usize, extras: bool) -> SphereSet {
    let spheres = Dataset::Clustered.generate(n, 7);
    let power = extras.then(|| {
        (0..n)
            .map(|i| Rgb::new(i as f32 * 0.5, 1e-3, 3.0e4 / (i + 1) as f32))
            .collect()
    });
    let direction = extras.then(|| {
        (0..n)
            .map(|i| Vec3::new((i as f32).sin(), (i as f32).cos(), -0.25))
            .collect()
    });
    SphereSet {
        spheres,
        power,
        direction,
    }
}

#[test]
fn round_trip_file() {
    for extras in [false, true] {
        let set = sample_set(3000, extras);
        let path = tmp(&format!("round-{extras}.ply"));
        write_ply(&path, &set).unwrap();
        let back = read_ply(&path).unwrap();
        assert_eq!(back, set, "round trip with extras = {extras}");
        // the header is what MeshLab / CloudCompare expect
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes[..200]);
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(text.contains("element vertex 3000\nproperty float x\n"));
        std::fs::remove_file(&path).unwrap();
    }
}

#[test]
fn round_trip_empty_and_in_memory() {
    let empty = SphereSet::default();
    let mut buf = Vec::new();
    write_ply_to(&mut buf, &empty, Path::new("mem")).unwrap();
    assert_eq!(read_bytes(&buf, "mem").unwrap(), empty);

    let set = sample_set(10, true);
    let mut buf = Vec::new();
    write_ply_to(&mut buf, &set, Path::new("mem")).unwrap();
    // without a known length the reader still works (no early size check)
    assert_eq!(
        read_ply_from(&buf[..], Path::new("mem"), None).unwrap(),
        set
    );
}

#[test]
fn write_rejects_mismatched_columns() {
    let mut set = sample_set(5, true);
    set.power.as_mut().unwrap().pop();
    let e = write_ply_to(&mut Vec::new(), &set, Path::new("out.ply")).unwrap_err();
    let s = e.to_string();
    assert!(
        s.contains("out.ply") && s.contains("power") && s.contains('4'),
        "{s}"
    );
}

#[test]
fn reads_big_endian_ascii_and_double() {
    let expect = vec![
        Sphere::new(Vec3::new(1.0, 2.0, 3.0), 0.5),
        Sphere::new(Vec3::new(-1.5, 0.0, 1e-3), 0.0),
    ];
    let vals: Vec<f32> = expect
        .iter()
        .flat_map(|s| [s.center.x, s.center.y, s.center.z, s.radius])
        .collect();

    let mut be = header("binary_big_endian", 2, &XYZR);
    be.extend(vals.iter().flat_map(|v| v.to_be_bytes()));
    assert_eq!(read_bytes(&be, "be.ply").unwrap().spheres, expect);

    let mut ascii = header("ascii", 2, &XYZR);
    ascii.extend_from_slice(b"1 2 3 0.5\n-1.5 0 0.001 0\n");
    assert_eq!(read_bytes(&ascii, "a.ply").unwrap().spheres, expect);

    // double x and radius, properties in another order, unknown ones ignored
    let props = [
        ("uchar", "red"),
        ("double", "radius"),
        ("float", "z"),
        ("double", "x"),
        ("float", "y"),
    ];
    let mut d = header("binary_little_endian", 2, &props);
    for s in &expect {
        d.push(200);
        d.extend((s.radius as f64).to_le_bytes());
        d.extend(s.center.z.to_le_bytes());
        d.extend((s.center.x as f64).to_le_bytes());
        d.extend(s.center.y.to_le_bytes());
    }
    assert_eq!(read_bytes(&d, "d.ply").unwrap().spheres, expect);
}

#[test]
fn skips_elements_before_vertex() {
    let mut f = b"ply\nformat binary_little_endian 1.0\nelement camera 2\nproperty float fov\n\
property list uchar int idx\nelement vertex 1\nproperty float x\nproperty float y\n\
property float z\nproperty float radius\nelement face 1\n\
property list uchar int vertex_indices\nend_header\n"
        .to_vec();
    for _ in 0..2 {
        f.extend(1.0f32.to_le_bytes());
        f.push(2);
        f.extend(7i32.to_le_bytes());
        f.extend(8i32.to_le_bytes());
    }
    f.extend(le_payload(&[0.1, 0.2, 0.3, 0.4]));
    // the element after `vertex` is read and ignored
    f.push(3);
    for i in 0..3i32 {
        f.extend(i.to_le_bytes());
    }
    let set = read_bytes(&f, "cam.ply").unwrap();
    assert_eq!(
        set.spheres,
        vec![Sphere::new(Vec3::new(0.1, 0.2, 0.3), 0.4)]
    );
    // but it must be there: a claimed count without its data is truncation
    let text = String::from_utf8_lossy(&f).replace("element face 1\n", "element face 4000000000\n");
    let g = text.into_bytes();
    let msg = err_text(read_bytes(&g[..g.len() - 13], "cam.ply"), "cam.ply");
    assert!(msg.contains("truncated or absurd size"), "{msg}");
}

#[test]
fn rejects_wrong_property_types() {
    let mut props = XYZR.to_vec();
    props[3] = ("uchar", "radius");
    let mut f = header("binary_little_endian", 1, &props);
    f.extend(le_payload(&[0.0, 0.0, 0.0]));
    f.push(3);
    let s = err_text(read_bytes(&f, "uchar.ply"), "uchar.ply");
    assert!(
        s.contains("radius") && s.contains("float or double") && s.contains("uchar"),
        "{s}"
    );

    let mut props = XYZR.to_vec();
    props[0] = ("int", "x");
    let s = err_text(
        read_bytes(&header("ascii", 0, &props), "int.ply"),
        "int.ply",
    );
    assert!(s.contains("`x`") && s.contains("int"), "{s}");

    let mut props = XYZR.to_vec();
    props[1] = ("list uchar float", "y");
    let s = err_text(
        read_bytes(&header("ascii", 0, &props), "list.ply"),
        "list.ply",
    );
    assert!(s.contains("`y`") && s.contains("list"), "{s}");
}

#[test]
fn rejects_missing_and_partial_properties() {
    let s = err_text(
        read_bytes(&header("binary_little_endian", 0, &XYZR[..3]), "nor.ply"),
        "nor.ply",
    );
    assert!(
        s.contains("missing radius") && s.contains("found: x, y, z"),
        "{s}"
    );

    let mut props = XYZR.to_vec();
    props.extend([("float", "r"), ("float", "g")]);
    let s = err_text(read_bytes(&header("ascii", 0, &props), "rg.ply"), "rg.ply");
    assert!(s.contains("r, g, b") && s.contains("power"), "{s}");

    let f = b"ply\nformat ascii 1.0\nelement face 0\nproperty float x\nend_header\n";
    let s = err_text(read_bytes(f, "face.ply"), "face.ply");
    assert!(
        s.contains("element `vertex`") && s.contains("[face]"),
        "{s}"
    );
}

#[test]
fn rejects_duplicate_properties() {
    let mut props = XYZR.to_vec();
    props.push(("float", "x"));
    let mut f = header("binary_little_endian", 1, &props);
    f.extend(le_payload(&[1.0, 2.0, 3.0, 0.5, 9.0]));
    let s = err_text(read_bytes(&f, "dup.ply"), "dup.ply");
    assert!(s.contains("`x` twice"), "{s}");
}

#[test]
fn rejects_truncated_payload() {
    let set = sample_set(100, true);
    let mut buf = Vec::new();
    write_ply_to(&mut buf, &set, Path::new("t")).unwrap();
    let cut = &buf[..buf.len() - 37];
    let s = err_text(read_bytes(cut, "cut.ply"), "cut.ply");
    assert!(s.contains("truncated") && s.contains("100 vertices"), "{s}");
    // without the file length the parser itself reports the early end
    let s = read_ply_from(cut, Path::new("cut.ply"), None)
        .unwrap_err()
        .to_string();
    assert!(
        s.contains("cut.ply") && s.to_lowercase().contains("end of file"),
        "{s}"
    );

    let mut ascii = header("ascii", 3, &XYZR);
    ascii.extend_from_slice(b"1 2 3 0.5\n1 2 3 0.5\n");
    let s = err_text(read_bytes(&ascii, "a.ply"), "a.ply");
    assert!(s.contains("3 vertices"), "{s}");
}

#[test]
fn rejects_absurd_counts_without_allocating() {
    // 4e9 vertices claimed in a file of about 1 KB: refused before reading any data
    let mut f = header("binary_little_endian", 4_000_000_000, &XYZR);
    f.resize(1024, 0);
    let s = err_text(read_bytes(&f, "huge.ply"), "huge.ply");
    assert!(
        s.contains("4000000000 vertices") && s.contains("16 bytes"),
        "{s}"
    );

    let mut f = header("ascii", 4_000_000_000, &XYZR);
    f.extend_from_slice(b"0 0 0 1\n");
    let s = err_text(read_bytes(&f, "huge-ascii.ply"), "huge-ascii.ply");
    assert!(s.contains("4000000000 vertices"), "{s}");

    // a count that does not fit at all is a header error
    let f = header("binary_little_endian", 0, &XYZR);
    let f = String::from_utf8(f)
        .unwrap()
        .replace("vertex 0", "vertex 99999999999999999999999");
    let s = err_text(read_bytes(f.as_bytes(), "over.ply"), "over.ply");
    assert!(s.contains("header"), "{s}");

    // with the length unknown the reader grows only as data arrives and hits the end
    let mut f = header("binary_little_endian", 4_000_000_000, &XYZR);
    f.extend(le_payload(&[0.0; 40]));
    let s = read_ply_from(&f[..], Path::new("stream"), None)
        .unwrap_err()
        .to_string();
    assert!(
        s.contains("stream") && s.to_lowercase().contains("end of file"),
        "{s}"
    );
}

#[test]
fn rejects_bad_values() {
    let mut f = header("binary_little_endian", 2, &XYZR);
    f.extend(le_payload(&[0.0, 0.0, 0.0, 1.0, 0.0, f32::NAN, 0.0, 1.0]));
    let s = err_text(read_bytes(&f, "nan.ply"), "nan.ply");
    assert!(s.contains("vertex[1].y") && s.contains("finite"), "{s}");

    let mut f = header("binary_little_endian", 1, &XYZR);
    f.extend(le_payload(&[0.0, 0.0, 0.0, -2.0]));
    let s = err_text(read_bytes(&f, "neg.ply"), "neg.ply");
    assert!(s.contains("vertex[0].radius") && s.contains(">= 0"), "{s}");

    // a double that overflows f32
    let props = [
        ("double", "x"),
        ("float", "y"),
        ("float", "z"),
        ("float", "radius"),
    ];
    let mut f = header("binary_little_endian", 1, &props);
    f.extend(1e300f64.to_le_bytes());
    f.extend(le_payload(&[0.0, 0.0, 1.0]));
    let s = err_text(read_bytes(&f, "big.ply"), "big.ply");
    assert!(s.contains("vertex[0].x"), "{s}");
}

#[test]
fn rejects_garbage_headers() {
    let cases: [(&str, &[u8]); 6] = [
        ("empty.ply", b""),
        ("text.ply", b"hello world\n"),
        ("nomagic.ply", b"format ascii 1.0\nend_header\n"),
        ("noend.ply", b"ply\nformat ascii 1.0\nelement vertex 1\n"),
        (
            "badfmt.ply",
            b"ply\nformat binary_middle_endian 1.0\nend_header\n",
        ),
        ("binary.ply", &[0xff, 0xfe, 0x00, 0x12, 0x80, b'\n', 0x99]),
    ];
    for (name, bytes) in cases {
        let s = err_text(read_bytes(bytes, name), name);
        assert!(s.contains("header"), "{name}: {s}");
    }
    let e = read_ply(Path::new("/nonexistent/dir/photons.ply")).unwrap_err();
    assert!(matches!(e, Error::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/dir/photons.ply"));
}

/// Every prefix and many corrupted copies of a valid file give `Err` (or, for the full
/// file, the set): never a panic.
#[test]
fn prefixes_and_corruptions_never_panic() {
    let set = sample_set(20, true);
    let mut buf = Vec::new();
    write_ply_to(&mut buf, &set, Path::new("x")).unwrap();
    for len in 0..buf.len() {
        assert!(
            read_bytes(&buf[..len], "p.ply").is_err(),
            "prefix {len} accepted"
        );
        assert!(read_ply_from(&buf[..len], Path::new("p"), None).is_err());
    }
    assert_eq!(read_bytes(&buf, "p.ply").unwrap(), set);
    let header_len = buf.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let mut rng = hashbeam::sampling::Rng::keyed(&[99]);
    for _ in 0..2000 {
        let mut b = buf.clone();
        let at = rng.below(header_len as u32 + 16) as usize;
        b[at] = rng.next_u32() as u8;
        let _ = read_bytes(&b, "c.ply");
        let _ = read_ply_from(&b[..], Path::new("c"), None);
    }
}

#[test]
fn rejects_a_binary_header_over_an_ascii_body() {
    let mut f = header("binary_little_endian", 2, &XYZR);
    f.extend_from_slice(b"0.5 0.25 1 0.1\n1 2 3 0.5\n");
    let msg = err_text(read_bytes(&f, "mixed.ply"), "mixed.ply");
    assert!(
        msg.contains("binary_little_endian")
            && msg.contains("ASCII text")
            && msg.contains("line 9"),
        "{msg}"
    );
}

#[test]
fn rejects_bytes_after_the_declared_body() {
    let mut f = header("binary_little_endian", 1, &XYZR);
    f.extend_from_slice(&le_payload(&[0.0, 0.0, 0.0, 1.0]));
    f.extend_from_slice(&[7u8; 5]);
    let msg = err_text(read_bytes(&f, "long.ply"), "long.ply");
    assert!(msg.contains("5 bytes follow the body"), "{msg}");
    // the same without the length known up front
    let msg = err_text(
        read_ply_from(&f[..], Path::new("long.ply"), None),
        "long.ply",
    );
    assert!(msg.contains("5 bytes follow the body"), "{msg}");
    // ASCII: a row beyond the count is refused, trailing blank lines are fine
    let mut f = header("ascii", 1, &XYZR);
    f.extend_from_slice(b"0 0 0 1\n\n");
    read_bytes(&f, "a.ply").unwrap();
    f.extend_from_slice(b"1 1 1 1\n");
    let msg = err_text(read_bytes(&f, "a.ply"), "a.ply");
    assert!(
        msg.contains("a.ply:11:") && msg.contains("expected the end of the file"),
        "{msg}"
    );
}

#[test]
fn rejects_ply_versions_other_than_1_0() {
    let f = String::from_utf8(header("ascii", 1, &XYZR))
        .unwrap()
        .replace("ascii 1.0", "ascii 2.0")
        + "0 0 0 1\n";
    let msg = err_text(read_bytes(f.as_bytes(), "v2.ply"), "v2.ply");
    assert!(
        msg.contains("format ascii 1.0") && msg.contains("found version 2.0"),
        "{msg}"
    );
}

#[test]
fn rejects_ascii_rows_with_extra_or_missing_values() {
    let mut f = header("ascii", 2, &XYZR);
    f.extend_from_slice(b"0 0 0 1\n1 1 1 1 9\n");
    let msg = err_text(read_bytes(&f, "extra.ply"), "extra.ply");
    assert!(
        msg.contains("extra.ply:10:")
            && msg.contains("expected 4 values")
            && msg.contains("found 5"),
        "{msg}"
    );
    let mut f = header("ascii", 1, &XYZR);
    f.extend_from_slice(b"0 0 1.5\n");
    let msg = err_text(read_bytes(&f, "short.ply"), "short.ply");
    assert!(
        msg.contains("short.ply:9:") && msg.contains("found 3"),
        "{msg}"
    );
}
