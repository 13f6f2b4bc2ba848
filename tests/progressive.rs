//! Pass ranges, merge and resume through the one progressive engine (issue 12): every
//! split of a schedule, merged, and every interrupted render, resumed, ends with the
//! image of the single uninterrupted run.
//!
//! Each case runs the built `hashbeam` as a child process on cornell_fog at a tiny
//! resolution. The reference is the single run of the same command line; the images
//! (the EXRs' `f32` means) must agree within a relative 1e-5 per value (the parts'
//! `f64` sums are stored losslessly, so only the order of the additions can differ,
//! far below the `f32` image's rounding; in practice they are bit-identical).
#![cfg(unix)]

use hashbeam::film::read_checkpoint;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_hashbeam");

fn run(args: &[String]) -> Output {
    let out = Command::new(BIN).args(args).output().expect("run hashbeam");
    assert!(
        out.status.success(),
        "hashbeam {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn strings(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// The render command of `integrator` (without output).
fn command(integrator: &str, extra: &[&str]) -> Vec<String> {
    let mut v = strings(&[
        "render",
        "scenes/cornell_fog.json",
        "--integrator",
        integrator,
        "--resolution",
        "16x12",
        "--seed",
        "5",
        "--threads",
        "2",
        "--force",
    ]);
    v.extend(strings(extra));
    v
}

fn with_output(mut v: Vec<String>, out: &Path) -> Vec<String> {
    v.push("-o".into());
    v.push(out.display().to_string());
    v
}

/// Largest relative difference between two EXR images (over values not both zero).
fn max_rel_diff(a: &Path, b: &Path) -> f64 {
    let (wa, ha, pa) = hashbeam::film::read_exr(a).unwrap();
    let (wb, hb, pb) = hashbeam::film::read_exr(b).unwrap();
    assert_eq!((wa, ha), (wb, hb));
    let mut m = 0f64;
    for (x, y) in pa.iter().zip(&pb) {
        for (u, v) in [(x.r, y.r), (x.g, y.g), (x.b, y.b)] {
            let (u, v) = (u as f64, v as f64);
            let s = u.abs().max(v.abs());
            if s > 0.0 {
                m = m.max((u - v).abs() / s);
            }
        }
    }
    m
}

/// Renders the single run, the parts of `ranges`, merges them and compares.
fn split_and_merge(integrator: &str, schedule: &[&str], range_flag: &str, ranges: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let single = dir.path().join("single.exr");
    run(&with_output(command(integrator, schedule), &single));
    let mut parts: Vec<PathBuf> = Vec::new();
    for (i, r) in ranges.iter().enumerate() {
        let p = dir.path().join(format!("part{i}.exr"));
        let mut c = command(integrator, schedule);
        c.extend(strings(&[range_flag, r]));
        run(&with_output(c, &p));
        parts.push(p);
    }
    let merged = dir.path().join("merged.exr");
    let mut m = vec!["merge".to_string()];
    m.extend(parts.iter().map(|p| p.display().to_string()));
    m.extend(strings(&["-o", merged.to_str().unwrap()]));
    let out = run(&m);
    let said =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("complete"), "{said}");
    let d = max_rel_diff(&single, &merged);
    eprintln!(
        "{integrator}: {} parts merged vs single run: max relative difference {d:e}",
        ranges.len()
    );
    assert!(d < 1e-5, "{integrator}: {d}");
}

#[test]
fn photon_split_into_three_ranges_and_merged_equals_the_single_run() {
    split_and_merge(
        "photon",
        &["--passes", "5", "--photons", "4000"],
        "--pass-range",
        &["0..1", "1..3", "3..5"],
    );
}

#[test]
fn reverse_split_into_two_ranges_and_merged_equals_the_single_run() {
    split_and_merge(
        "reverse",
        &["--passes", "4", "--photons", "4000"],
        "--pass-range",
        &["2..4", "0..2"],
    );
}

#[test]
fn path_split_into_three_sample_ranges_and_merged_equals_the_single_run() {
    split_and_merge(
        "path",
        &["--spp", "12"],
        "--spp-range",
        &["0..5", "5..6", "6..12"],
    );
}

fn spawn(args: &[String]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn hashbeam")
}

/// Waits until `path` is written anew: it exists and its modification time is not
/// `before` (the time it had when the child started, `None` when absent).
fn wait_for_write(path: &Path, before: Option<std::time::SystemTime>, child: &mut Child) {
    let t0 = Instant::now();
    loop {
        let now = std::fs::metadata(path).and_then(|m| m.modified()).ok();
        if now.is_some() && now != before {
            return;
        }
        if let Some(s) = child.try_wait().unwrap() {
            panic!("hashbeam exited ({s}) before writing {}", path.display());
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "no partial write");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn mtime(path: &Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
}

/// A schedule of many short passes, written after every pass.
fn long_photon() -> Vec<String> {
    command(
        "photon",
        &[
            "--passes",
            "60",
            "--photons",
            "3000",
            "--write-every",
            "0.001",
        ],
    )
}

#[test]
fn interrupted_by_sigint_and_resumed_equals_the_single_run() {
    let dir = tempfile::tempdir().unwrap();
    let single = dir.path().join("single.exr");
    run(&with_output(
        command("photon", &["--passes", "60", "--photons", "3000"]),
        &single,
    ));
    let part = dir.path().join("part.exr");
    let mut child = spawn(&with_output(long_photon(), &part));
    wait_for_write(&part, None, &mut child);
    std::thread::sleep(Duration::from_millis(200));
    signal(&child, "-INT");
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let (_, rec) = read_checkpoint(&part).unwrap();
    eprintln!(
        "interrupted with {} of 60 passes ({})",
        rec.held.len(),
        rec.held
    );
    assert!(
        rec.held.len() < 60,
        "the render finished before the signal: {stderr}"
    );
    let mut c = long_photon();
    c.extend(strings(&["--resume", part.to_str().unwrap()]));
    run(&c);
    let (_, rec) = read_checkpoint(&part).unwrap();
    assert_eq!(rec.held.to_string(), "0..60");
    let d = max_rel_diff(&single, &part);
    eprintln!("resumed vs single run: max relative difference {d:e}");
    assert!(d < 1e-5, "{d}");
}

/// SIGKILL at moments spread over the periodic writes (0, 37 and 151 ms after a new
/// write of the output, each run resuming the last): the output is always a readable
/// checkpoint of the completed passes (writes are atomic), and resuming it ends with
/// the single run's image.
#[test]
fn sigkill_during_periodic_writes_leaves_a_readable_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let single = dir.path().join("single.exr");
    run(&with_output(
        command("photon", &["--passes", "60", "--photons", "3000"]),
        &single,
    ));
    let part = dir.path().join("part.exr");
    for delay_ms in [0u64, 37, 151] {
        let mut c = long_photon();
        if part.exists() {
            c.extend(strings(&["--resume", part.to_str().unwrap()]));
        }
        let before = mtime(&part);
        let mut child = spawn(&with_output(c, &part));
        wait_for_write(&part, before, &mut child);
        std::thread::sleep(Duration::from_millis(delay_ms));
        signal(&child, "-KILL");
        let _ = child.wait();
        let (film, rec) =
            read_checkpoint(&part).unwrap_or_else(|e| panic!("unreadable after SIGKILL: {e}"));
        assert!(film.samples() > 0);
        eprintln!(
            "after SIGKILL at +{delay_ms} ms: {} passes held ({})",
            rec.held.len(),
            rec.held
        );
    }
    let mut c = long_photon();
    c.extend(strings(&["--resume", part.to_str().unwrap()]));
    run(&with_output(c, &part));
    let d = max_rel_diff(&single, &part);
    eprintln!("killed three times, resumed vs single run: max relative difference {d:e}");
    assert!(d < 1e-5, "{d}");
}

#[test]
fn resume_refuses_a_changed_setting_or_seed_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let part = dir.path().join("part.exr");
    let base = ["--passes", "4", "--photons", "2000"];
    let mut c = command("photon", &base);
    c.extend(strings(&["--pass-range", "0..2"]));
    run(&with_output(c, &part));
    let refused = |extra: &[&str], seed: Option<&str>, want: &str| {
        let mut c = command("photon", extra);
        if let Some(s) = seed {
            let i = c.iter().position(|a| a == "--seed").unwrap();
            c[i + 1] = s.into();
        }
        c.extend(strings(&["--resume", part.to_str().unwrap()]));
        let out = Command::new(BIN).args(&c).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "accepted: {}", c.join(" "));
        assert!(stderr.contains(want), "expected `{want}` in: {stderr}");
    };
    refused(
        &["--passes", "4", "--photons", "3000"],
        None,
        "setting photons: 3000 here, 2000 in",
    );
    refused(
        &["--passes", "4", "--photons", "2000", "--alpha", "0.5"],
        None,
        "setting alpha",
    );
    refused(&base, Some("6"), "seed 6 here, 5 in");
    refused(
        &["--passes", "8", "--photons", "2000"],
        None,
        "schedule total 8 here, 4 in",
    );
}
