//! Ctrl-C (SIGINT) ends a render within about a second, inside a long pass, and the
//! image of the completed passes is written (issue 13, class 3).
//!
//! A child `hashbeam render` is interrupted with `kill -INT` and the time from the
//! signal to its exit is measured. The passes are long: millions of photons or light
//! paths per pass (a pass then lasts tens of seconds on two cores), so the signal comes
//! in the middle of the first pass and a render that only looked at the flag between
//! passes would take that long to stop. The bound asserted is 3 s, a generous margin
//! over the 1 s target on a loaded 2-core machine (the flag is checked before every
//! photon, light path and camera pixel); the measured times are printed.
#![cfg(unix)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Target: 1 s; bound asserted: 3 s (load on a shared machine).
const BOUND: Duration = Duration::from_secs(3);

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hashbeam")
}

/// `kill -INT` the child; returns its output and the seconds from the signal to exit.
fn sigint(child: Child) -> (Output, f64) {
    let t0 = Instant::now();
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("run kill")
        .success();
    assert!(ok, "kill -INT failed");
    let out = child.wait_with_output().unwrap();
    (out, t0.elapsed().as_secs_f64())
}

/// Waits until `path` exists (a partial write), at most `limit`.
fn wait_for(path: &Path, child: &mut Child, limit: Duration) {
    let t0 = Instant::now();
    while !path.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!(
                "hashbeam exited before writing {}: {status}",
                path.display()
            );
        }
        assert!(t0.elapsed() < limit, "no partial write after {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Interrupts a render of one long pass after `after`; returns the stderr and the
/// seconds from the signal to the exit.
fn interrupt_long_pass(args: &[&str], after: Duration) -> (String, f64) {
    let child = spawn(args);
    std::thread::sleep(after);
    let (out, dt) = sigint(child);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (stderr, dt)
}

fn long_pass(integrator: &str, out: &str) -> Vec<String> {
    [
        "render",
        "scenes/cornell_fog.json",
        "--integrator",
        integrator,
        "--resolution",
        "32x24",
        "--passes",
        "4",
        "--photons",
        "4000000",
        "--threads",
        "2",
        "-o",
        out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Interrupts the first long pass of `integrator` (with `extra` arguments; `what` names
/// where the signal lands) after `after`: the render stops within [`BOUND`], says no
/// pass completed and writes nothing.
fn stops_the_first_pass(integrator: &str, extra: &[&str], what: &str, after: Duration) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("first.exr");
    let args = long_pass(integrator, out.to_str().unwrap());
    let mut args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    args.extend_from_slice(extra);
    let (stderr, dt) = interrupt_long_pass(&args, after);
    eprintln!("{integrator}, {what}: SIGINT to exit {dt:.3} s (target 1 s, bound {BOUND:?})");
    assert!(dt < BOUND.as_secs_f64(), "{dt} s\n{stderr}");
    // no pass completed: the render says so (and writes nothing)
    assert!(
        stderr.contains("stopped before the first pass ended"),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn sigint_stops_the_photon_tracing_of_a_long_pass() {
    stops_the_first_pass(
        "photon",
        &[],
        "in photon tracing",
        Duration::from_millis(1500),
    );
}

/// The k-NN radius step of the map build: 4 000 000 photons are traced in about 2 s on
/// two cores (4 s while the other tests of this file still run) and, with 64 neighbours
/// per radius, their maps take about 11 s to build (2026-12-18, after the bounded
/// neighbour search: 5.7 s with the default 16, too close to a signal at 10 s), nearly
/// all of it the neighbour queries, so a signal at 6 s falls in the build. Before the
/// flag was checked there (before every neighbour query), the render stopped only when
/// the build ended: 14.4 s after the signal, measured by hand.
#[test]
fn sigint_stops_the_map_build_of_a_long_pass() {
    stops_the_first_pass(
        "photon",
        &["--k", "64"],
        "in the map build",
        Duration::from_secs(6),
    );
}

#[test]
fn sigint_stops_the_light_paths_of_a_long_reverse_pass() {
    stops_the_first_pass(
        "reverse",
        &[],
        "in light paths",
        Duration::from_millis(1500),
    );
}

/// The path tracer in a dense medium (fog 40 times denser than `cornell_fog.json`'s):
/// stopped inside a camera pass, it writes the samples of the completed passes.
#[test]
fn sigint_stops_a_path_traced_pass_and_writes_the_image() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("dense.json");
    let text = std::fs::read_to_string("scenes/cornell_fog.json").unwrap();
    let text = text.replace("\"sigma_s\": 0.2", "\"sigma_s\": 8.0");
    assert!(text.contains("8.0"), "the fog's sigma_s was not found");
    // cornell_fog.json refers to no other file: the copy renders from anywhere
    std::fs::write(&scene, text).unwrap();
    let out = dir.path().join("d.exr");
    let child = spawn(&[
        "render",
        scene.to_str().unwrap(),
        "--integrator",
        "path",
        "--resolution",
        "160x120",
        "--spp",
        "100000",
        "--threads",
        "2",
        "-o",
        out.to_str().unwrap(),
    ]);
    std::thread::sleep(Duration::from_millis(2500));
    let (o, dt) = sigint(child);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!("path, dense fog: SIGINT to exit {dt:.3} s (target 1 s, bound {BOUND:?})");
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(dt < BOUND.as_secs_f64(), "{dt} s\n{stderr}");
    let (w, h, _) = hashbeam::film::read_exr(&out).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((w, h), (160, 120));
}

/// Interrupted after a partial write (`--write-every`), a photon render ends with the
/// image of its completed passes, readable.
#[test]
fn sigint_after_a_partial_write_leaves_the_completed_passes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.exr");
    let mut child = spawn(&[
        "render",
        "scenes/cornell_fog.json",
        "--integrator",
        "photon",
        "--resolution",
        "32x24",
        "--passes",
        "100000",
        "--photons",
        "2000",
        "--write-every",
        "0.001",
        "--threads",
        "2",
        "-o",
        out.to_str().unwrap(),
    ]);
    wait_for(&out, &mut child, Duration::from_secs(60));
    let (o, dt) = sigint(child);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!("photon, short passes: SIGINT to exit {dt:.3} s");
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(dt < BOUND.as_secs_f64(), "{dt} s\n{stderr}");
    let (w, h, _) = hashbeam::film::read_exr(&out).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((w, h), (32, 24));
}

/// `hashbeam measure` with the path tracer: each sample is a batch, so a signal after
/// 2 s lands among hundreds of thousands of completed batches. The readings of those are
/// printed and written (exit 0), with fewer batches than asked for, the table and the
/// JSON saying "interrupted"/`cancelled`.
#[test]
fn sigint_stops_a_path_measurement_and_writes_the_readings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.json");
    let asked: u64 = 1_000_000_000;
    let child = Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args([
            "measure",
            "scenes/instruments/meters.json",
            "--samples",
            &asked.to_string(),
            "--threads",
            "2",
            "-o",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hashbeam");
    std::thread::sleep(Duration::from_millis(2000));
    let (o, dt) = sigint(child);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!("measure, path: SIGINT to exit {dt:.3} s (target 1 s, bound {BOUND:?})");
    assert!(o.status.success(), "{stderr}");
    assert!(dt < BOUND.as_secs_f64(), "{dt} s\n{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(stdout.contains("interrupted"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(json["cancelled"], serde_json::Value::Bool(true), "{json}");
    let readings = json["readings"].as_array().unwrap();
    assert_eq!(readings.len(), 3, "{json}");
    for r in readings {
        let n = r["batches"].as_u64().unwrap();
        assert!(n > 0 && n < asked, "{r}");
        for c in 0..3 {
            let (v, se) = (
                r["estimate"][c].as_f64().unwrap(),
                r["std_error"][c].as_f64().unwrap(),
            );
            assert!(
                v.is_finite() && v > 0.0 && se.is_finite() && se > 0.0,
                "{r}"
            );
        }
    }
}

/// `hashbeam measure` with the photon integrator, a pass of 8 000 000 photons (many
/// seconds on two cores), SIGINT after 1.5 s: it stops inside the first pass, says no
/// batch completed, exits non-zero naming `--passes`, and writes no file.
#[test]
fn sigint_stops_the_first_photon_pass_of_a_measurement() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.json");
    let (stderr, dt) = interrupt_long_pass(
        &[
            "measure",
            "scenes/instruments/meters.json",
            "--integrator",
            "photon",
            "--photons",
            "8000000",
            "--passes",
            "4",
            "--threads",
            "2",
            "-o",
            out.to_str().unwrap(),
        ],
        Duration::from_millis(1500),
    );
    eprintln!("measure, photon: SIGINT to exit {dt:.3} s (target 1 s, bound {BOUND:?})");
    assert!(dt < BOUND.as_secs_f64(), "{dt} s\n{stderr}");
    assert!(
        stderr.contains("stopped before the first batch ended") && stderr.contains("--passes"),
        "{stderr}"
    );
    assert!(!out.exists());
}

/// The library side of a stop in the map build (setup: cornell_fog, 20 000 photons of
/// pass 1; reference: the contract of `PhotonMaps::build` and `trace_pass`): with the
/// flag clear the maps are built, with it set no maps are returned (the caller drops
/// the pass) and no photons are traced.
#[test]
fn a_set_flag_returns_no_maps_and_no_photons() {
    use hashbeam::integrator::photon::{PhotonMaps, PhotonOptions, trace_pass};
    use hashbeam::scene::Scene;
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_fog.json");
    let scene = Scene::load(&path).unwrap();
    let mut opts = PhotonOptions::new(&scene);
    opts.photons = 20_000;
    let settings = opts.trace_settings();
    let (photons, _) = trace_pass(&scene, &settings, 1, false, &opts.run.cancel).unwrap();
    assert!(!photons.is_empty());
    let maps = PhotonMaps::build(&scene, &photons, &opts, 1).unwrap();
    assert!(maps.is_some_and(|m| !m.maps.is_empty()));
    opts.run.cancel.set();
    assert!(
        PhotonMaps::build(&scene, &photons, &opts, 1)
            .unwrap()
            .is_none()
    );
    assert!(trace_pass(&scene, &settings, 1, false, &opts.run.cancel).is_none());
}
