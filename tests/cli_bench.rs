//! `hashbeam bench` end to end through the binary: a verified run with JSON output, a
//! run on a PLY file, interleaved rounds with their spread, the scale mode, the help's
//! examples, and clear errors for bad arguments.

use hashbeam::datasets::Dataset;
use hashbeam::index::Sphere;
use hashbeam::math::Vec3;
use hashbeam::ply::{SphereSet, write_ply};
use std::path::PathBuf;
use std::process::{Command, Output};

fn hashbeam(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .output()
        .expect("run hashbeam")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hashbeam-bench-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn verified_run_with_json() {
    let json = tmp("uniform.json");
    let o = hashbeam(&[
        "bench",
        "--dataset",
        "uniform",
        "--size",
        "20000",
        "--queries",
        "2000",
        "--verify",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains("verify: every structure matches brute force"),
        "{out}"
    );
    for t in ["== point queries", "short", "quarter", "whole"] {
        assert!(out.contains(t), "missing table {t}:\n{out}");
    }
    assert!(out.contains("photons: input"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let tables = v["tables"].as_array().unwrap();
    assert_eq!(tables.len(), 7);
    // the point table has brute and kiddo at least; every row reports the same hits
    let point = &tables[0]["rows"].as_array().unwrap();
    let names: Vec<&str> = point
        .iter()
        .map(|r| r["structure"].as_str().unwrap())
        .collect();
    assert!(
        names.contains(&"brute") && names.contains(&"kiddo"),
        "{names:?}"
    );
    for t in tables {
        let rows = t["rows"].as_array().unwrap();
        assert!(!rows.is_empty());
        let hits: Vec<u64> = rows
            .iter()
            .map(|r| r["coherent"]["hits"].as_u64().unwrap())
            .collect();
        assert!(hits.iter().all(|h| *h == hits[0] && *h > 0), "{hits:?}");
        for r in rows {
            assert_eq!(r["coherent"]["passes_s"].as_array().unwrap().len(), 5);
            assert_eq!(r["counts"]["hits"].as_u64(), Some(hits[0]));
        }
    }
    assert_eq!(v["verify"]["mismatches"].as_u64(), Some(0));
    assert_eq!(v["data"]["spheres"].as_u64(), Some(20000));
}

#[test]
fn run_on_a_ply_file() {
    let path = tmp("clustered.ply");
    write_ply(
        &path,
        &SphereSet::from_spheres(Dataset::Clustered.generate(3000, 5)),
    )
    .unwrap();
    let o = hashbeam(&[
        "bench",
        "--spheres",
        path.to_str().unwrap(),
        "--index",
        "brute,kiddo",
        "--queries",
        "400",
        "--threads",
        "2",
        "--photon-order",
        "morton",
        "--verify",
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        out.contains("clustered.ply") && out.contains("3000 spheres"),
        "{out}"
    );
    assert!(out.contains("2thr Mq/s") && out.contains("Morton"), "{out}");
}

/// A PLY file whose spheres no structure accepts (a centre near the `f32` limit, a
/// radius of 1e-38: issue 13 class 5) is refused before any build, the message naming
/// the file, the sphere, the value and the supported range.
#[test]
fn ply_outside_the_supported_range_is_refused_naming_the_file() {
    for (name, bad) in [
        (
            "far.ply",
            Sphere {
                center: Vec3::new(3.3e38, 0.5, 0.5),
                radius: 0.1,
            },
        ),
        (
            "tiny.ply",
            Sphere {
                center: Vec3::new(0.5, 0.5, 0.5),
                radius: 1e-38,
            },
        ),
    ] {
        let path = tmp(name);
        let mut spheres = Dataset::Uniform.generate(500, 3);
        spheres[7] = bad;
        write_ply(&path, &SphereSet::from_spheres(spheres)).unwrap();
        let o = hashbeam(&["bench", "--spheres", path.to_str().unwrap(), "--verify"]);
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "stdout:\n{out}\nstderr:\n{err}");
        assert!(
            err.contains(name) && err.contains("sphere 7") && err.contains("supported range"),
            "{err}"
        );
        assert!(!out.contains("Mq/s"), "nothing is benchmarked:\n{out}");
    }
}

#[test]
fn interleaved_rounds_report_their_spread() {
    let json = tmp("rounds.json");
    let o = hashbeam(&[
        "bench",
        "--dataset",
        "beam",
        "--size",
        "5000",
        "--queries",
        "500",
        "--index",
        "kdtree,hashtree,kiddo",
        "--rounds",
        "2",
        "--threads",
        "2",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    assert!(out.contains("2 interleaved rounds"), "{out}");
    for col in ["spread", "shuf spread", "2thr spread", "scaling"] {
        assert!(out.contains(col), "no `{col}` column:\n{out}");
    }
    // every row has its spreads: three in the point table, two (no kiddo) in each of
    // the three segment tables and in each of the three packet tables
    let spreads = out.lines().filter(|l| l.contains('±')).count();
    assert_eq!(spreads, 3 + 6 * 2, "{out}");
    if std::path::Path::new("/proc/loadavg").exists() {
        assert!(out.contains("load average"), "{out}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["settings"]["rounds"].as_u64(), Some(2));
    for t in v["tables"].as_array().unwrap() {
        for r in t["rows"].as_array().unwrap() {
            for timing in [&r["coherent"], &r["shuffled"], &r["scaling"]["timing"]] {
                assert_eq!(timing["passes_s"].as_array().unwrap().len(), 2, "{r}");
                let (lo, mid, hi) = (
                    timing["min_mqueries_per_s"].as_f64().unwrap(),
                    timing["mqueries_per_s"].as_f64().unwrap(),
                    timing["max_mqueries_per_s"].as_f64().unwrap(),
                );
                assert!(lo > 0.0 && lo <= mid && mid <= hi, "{r}");
                assert!(timing["spread_pct"].as_f64().unwrap() >= 0.0, "{r}");
            }
            let kd = r["vs_kdtree"]["coherent"].as_f64().unwrap();
            assert!(kd > 0.0 && kd.is_finite(), "{r}");
        }
    }
}

#[test]
fn help_has_examples() {
    let o = hashbeam(&["bench", "--help"]);
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(0));
    for w in [
        "Examples:",
        "hashbeam bench --dataset clustered",
        "--spheres room-volume.ply",
        "--scale",
        "scripts/photon_maps.sh",
        "--rounds",
        "[alias: --repeat]",
    ] {
        assert!(out.contains(w), "`{w}` not in:\n{out}");
    }
}

#[test]
fn scale_mode() {
    let o = hashbeam(&[
        "bench",
        "--scale",
        "--dataset",
        "beam",
        "--sizes",
        "4e3,1000",
        "--fixed",
        "density",
        "--index",
        "brute,kiddo",
        "--queries",
        "300",
        "--verify",
        "--quiet",
    ]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    assert!(err.is_empty(), "--quiet printed {err}");
    assert!(
        out.contains("fixed density") && out.contains("N=1000") && out.contains("N=4000"),
        "{out}"
    );
    assert!(
        out.contains("~N^a") && out.contains("(hits/query)"),
        "{out}"
    );
    assert!(out.contains("verify: every structure matches"), "{out}");
}

#[test]
fn bad_arguments_are_clear() {
    let cases: [(&[&str], &[&str]); 12] = [
        (
            &["bench", "--size", "100", "--pass-budget", "-1"],
            &["--pass-budget", "a positive number of seconds", "-1"],
        ),
        (
            &["bench", "--size", "100", "--pass-budget", "NaN"],
            &["--pass-budget", "a positive number of seconds", "NaN"],
        ),
        (
            &["bench", "--index", "kdtree,octree"],
            &["octree", "brute, kdtree, grid, bvh, hashtree, kiddo"],
        ),
        (
            &["bench", "--dataset", "spiral"],
            &["spiral", "uniform, clustered, beam, plane, filament"],
        ),
        (&["bench", "--size", "1.5"], &["--size", "whole number"]),
        (
            &["bench", "--size", "100", "--rounds", "0"],
            &["--rounds", "at least 2"],
        ),
        (
            &["bench", "--size", "100", "--rounds", "1"],
            &["--rounds", "at least 2"],
        ),
        // `--repeat` is the old name of `--rounds`
        (
            &["bench", "--size", "100", "--repeat", "1"],
            &["--rounds", "at least 2"],
        ),
        (
            &["bench", "--size", "100", "--threads", "0"],
            &["--threads"],
        ),
        (
            &["bench", "--size", "100", "--queries", "0"],
            &["--queries"],
        ),
        (
            &["bench", "--spheres", "/nonexistent/p.ply"],
            &["/nonexistent/p.ply"],
        ),
        (
            &["bench", "--scale", "--fixed", "volume"],
            &["--fixed", "density or extent"],
        ),
    ];
    for (args, want) in cases {
        let o = hashbeam(args);
        let (_, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: `{w}` not in: {err}");
        }
    }
    // a malformed PLY file is named with what is wrong
    let bad = tmp("bad.ply");
    std::fs::write(&bad, b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nproperty float radius\nend_header\n").unwrap();
    let o = hashbeam(&["bench", "--spheres", bad.to_str().unwrap()]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("bad.ply") && err.contains("4000000000 vertices"),
        "{err}"
    );
    // clap rejects conflicting sources (its usage errors exit with 2)
    let o = hashbeam(&["bench", "--spheres", "a.ply", "--dataset", "uniform"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("cannot be used with"));
}
