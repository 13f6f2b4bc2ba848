//! Resource checks before a render allocates: an estimate of the memory the render will
//! need (film, photon or camera-point maps at the requested count per pass, their index)
//! against the memory the machine has available, a bound on the worker threads, and a
//! bound on the work of one pass (issue 13, class 2). Settings that validation accepts
//! but the machine cannot run are refused up front with the numbers, instead of an
//! allocation abort after minutes or a pass that never ends.
//!
//! # Estimate
//! | part | bytes |
//! |---|---|
//! | film | `width * height * `[`FILM_BYTES_PER_PIXEL`] |
//! | photon maps (photon integrator) | `photons per pass * `[`MAP_BYTES_PER_ENTRY`] (one stored photon per emitted photon) |
//! | camera-point maps (reverse integrator) | `width * height * pass_spp * `[`MAP_BYTES_PER_ENTRY`] |
//!
//! The estimate is deliberately low (a photon usually stores one to three records): a
//! refusal means the render cannot fit, not that it might not. The available memory is
//! `MemAvailable` from `/proc/meminfo`; where that file does not exist (not Linux) the
//! memory check is skipped.
//!
//! ```
//! use hashbeam::resources::{Request, check_with};
//! let small = Request { width: 64, height: 64, photons_per_pass: 10_000, ..Request::default() };
//! assert!(check_with(&small, Some(1 << 30), 8).is_ok());
//! let huge = Request { width: 32768, height: 32768, ..Request::default() };
//! let msg = check_with(&huge, Some(8 << 30), 8).unwrap_err().to_string();
//! assert!(msg.contains("GiB") && msg.contains("available"));
//! ```

use crate::error::{Error, Result};

/// Film memory per pixel: the `f64` RGB accumulator (24 bytes), the `f32` image written
/// to EXR (16), the PNG bytes (4), and an allowance of 20 for the integrators'
/// per-pixel state.
pub const FILM_BYTES_PER_PIXEL: u64 = 64;

/// Memory per stored photon or camera point: the record (position, direction, power,
/// normal, map key; at most 96 bytes with its sphere, checked by a unit test), its
/// sphere in the index input (16), and an allowance for the index itself.
pub const MAP_BYTES_PER_ENTRY: u64 = 112;

/// Most worker threads per hardware thread (`std::thread::available_parallelism`):
/// more only adds scheduling overhead (and at 100 000 threads, minutes of spawning).
pub const MAX_THREADS_PER_CORE: usize = 4;

/// Most work items (camera samples, or emitted photons) in one pass: 1e10. A pass is
/// the unit the render can stop at and write, so a pass of `pass_spp = u32::MAX` (4e9
/// samples per pixel) or more photons than this is refused rather than run for ever.
pub const MAX_PASS_WORK: u64 = 10_000_000_000;

/// What a render asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Request {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Photons emitted per pass (0 for the path tracer).
    pub photons_per_pass: u64,
    /// Camera samples per pixel in one pass.
    pub pass_spp: u64,
    /// True when camera points are stored in maps (the reverse integrator).
    pub stores_camera_points: bool,
    /// Worker threads asked for (`run.threads`), if any.
    pub threads: Option<usize>,
}

impl Default for Request {
    fn default() -> Self {
        Request {
            width: 1,
            height: 1,
            photons_per_pass: 0,
            pass_spp: 1,
            stores_camera_points: false,
            threads: None,
        }
    }
}

/// The memory estimate of a [`Request`], in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Estimate {
    /// Film and image buffers.
    pub film: u64,
    /// Photon or camera-point maps and their index.
    pub maps: u64,
}

impl Estimate {
    /// Film plus maps.
    pub fn total(&self) -> u64 {
        self.film.saturating_add(self.maps)
    }
}

/// The memory a request needs (see the module documentation).
pub fn estimate(r: &Request) -> Estimate {
    let pixels = r.width as u64 * r.height as u64;
    let entries = if r.stores_camera_points {
        pixels.saturating_mul(r.pass_spp)
    } else {
        r.photons_per_pass
    };
    Estimate {
        film: pixels.saturating_mul(FILM_BYTES_PER_PIXEL),
        maps: entries.saturating_mul(MAP_BYTES_PER_ENTRY),
    }
}

/// `MemAvailable` from `/proc/meminfo` in bytes; `None` where it cannot be read.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    parse_meminfo(&text)
}

/// The `MemAvailable` line of a `/proc/meminfo` text, in bytes.
fn parse_meminfo(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let mut parts = line.split_whitespace().skip(1);
    let kib: u64 = parts.next()?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}

/// Checks a request against this machine (available memory, hardware threads).
///
/// # Errors
/// As [`check_with`].
pub fn check(r: &Request) -> Result<()> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    check_with(r, available_memory(), cores)
}

/// Checks a request against `available` bytes of memory (`None`: skip the memory
/// check) and `cores` hardware threads.
///
/// # Errors
/// [`Error::Setting`] naming `run.threads` when it exceeds [`MAX_THREADS_PER_CORE`] x
/// `cores`; `pass_spp` / `photons` when one pass exceeds [`MAX_PASS_WORK`] work
/// items; [`Error::Setting`] naming the setting behind the larger part of the estimate (`resolution`, `photons` or `pass_spp`) when it exceeds `available` (the message gives both, and
/// the parts of the estimate).
pub fn check_with(r: &Request, available: Option<u64>, cores: usize) -> Result<()> {
    let max_threads = cores.max(1) * MAX_THREADS_PER_CORE;
    if let Some(t) = r.threads
        && t > max_threads
    {
        return Err(Error::Setting {
            field: "run.threads".into(),
            expected: format!(
                "at most {max_threads} ({MAX_THREADS_PER_CORE} x the {cores} hardware \
                 threads this machine reports)"
            ),
            found: t.to_string(),
        });
    }
    let pixels = r.width as u64 * r.height as u64;
    let camera = pixels.saturating_mul(r.pass_spp);
    if camera > MAX_PASS_WORK {
        return Err(Error::Setting {
            field: "pass_spp".into(),
            expected: format!(
                "at most {MAX_PASS_WORK} camera samples per pass ({pixels} pixels x \
                 pass_spp; the render stops and writes only between passes)"
            ),
            found: format!("{} ({camera} samples per pass)", r.pass_spp),
        });
    }
    if r.photons_per_pass > MAX_PASS_WORK {
        return Err(Error::Setting {
            field: "photons".into(),
            expected: format!(
                "at most {MAX_PASS_WORK} photons per pass (the render stops and writes only \
                 between passes)"
            ),
            found: r.photons_per_pass.to_string(),
        });
    }
    let e = estimate(r);
    if let Some(avail) = available
        && e.total() > avail
    {
        // Blame the setting behind the larger part, so that the CLI names its flag.
        let (field, what) = if e.film >= e.maps {
            ("resolution", format!("{}x{} pixels", r.width, r.height))
        } else if r.stores_camera_points {
            (
                "pass_spp",
                format!("{} camera points per pixel and pass", r.pass_spp),
            )
        } else {
            (
                "photons",
                format!("{} photons per pass", r.photons_per_pass),
            )
        };
        return Err(Error::Setting {
            field: field.into(),
            expected: format!(
                "a render whose memory fits the {} available (MemAvailable in /proc/meminfo)",
                gib(avail)
            ),
            found: format!(
                "{what}: an estimated {} ({} film, {} for {} maps)",
                gib(e.total()),
                gib(e.film),
                gib(e.maps),
                if r.stores_camera_points {
                    "camera-point"
                } else {
                    "photon"
                }
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: u64 = 1 << 30;

    #[test]
    fn resolution_beyond_memory_is_refused_with_both_numbers() {
        let r = Request {
            width: 32768,
            height: 32768,
            ..Request::default()
        };
        // 2^30 pixels x 64 bytes = 64 GiB
        assert_eq!(estimate(&r).film, 64 * GIB);
        let msg = check_with(&r, Some(16 * GIB), 8).unwrap_err().to_string();
        assert!(
            msg.contains("setting `resolution`")
                && msg.contains("64.0 GiB")
                && msg.contains("16.0 GiB")
                && msg.contains("32768x32768"),
            "{msg}"
        );
        assert!(check_with(&r, Some(128 * GIB), 8).is_ok());
        // no /proc/meminfo: the memory check is skipped
        assert!(check_with(&r, None, 8).is_ok());
    }

    #[test]
    fn photon_count_beyond_memory_is_refused() {
        let r = Request {
            width: 64,
            height: 64,
            photons_per_pass: u32::MAX as u64,
            ..Request::default()
        };
        let e = estimate(&r);
        assert_eq!(e.maps, u32::MAX as u64 * MAP_BYTES_PER_ENTRY);
        let msg = check_with(&r, Some(64 * GIB), 8).unwrap_err().to_string();
        assert!(
            msg.contains("setting `photons`")
                && msg.contains("memory")
                && msg.contains("photon maps"),
            "{msg}"
        );
        assert!(msg.contains("448.0 GiB"), "{msg}");
    }

    #[test]
    fn reverse_camera_points_count_pass_spp() {
        let r = Request {
            width: 1000,
            height: 1000,
            pass_spp: 1000,
            stores_camera_points: true,
            ..Request::default()
        };
        assert_eq!(estimate(&r).maps, 1_000_000_000 * MAP_BYTES_PER_ENTRY);
        let msg = check_with(&r, Some(32 * GIB), 8).unwrap_err().to_string();
        assert!(msg.contains("camera-point"), "{msg}");
    }

    #[test]
    fn pass_spp_whose_pass_cannot_finish_is_refused() {
        let r = Request {
            width: 16,
            height: 12,
            pass_spp: u32::MAX as u64,
            ..Request::default()
        };
        let msg = check_with(&r, None, 8).unwrap_err().to_string();
        assert!(
            msg.contains("pass_spp") && msg.contains("4294967295") && msg.contains("192 pixels"),
            "{msg}"
        );
        let ok = Request {
            pass_spp: 1000,
            ..r
        };
        assert!(check_with(&ok, None, 8).is_ok());
    }

    #[test]
    fn threads_beyond_the_machine_are_refused() {
        let r = Request {
            threads: Some(100_000),
            ..Request::default()
        };
        let msg = check_with(&r, None, 16).unwrap_err().to_string();
        assert!(
            msg.contains("run.threads")
                && msg.contains("at most 64")
                && msg.contains("16 hardware"),
            "{msg}"
        );
        let ok = Request {
            threads: Some(64),
            ..r
        };
        assert!(check_with(&ok, None, 16).is_ok());
    }

    #[test]
    fn meminfo_parse() {
        let text =
            "MemTotal:       16318428 kB\nMemFree:         1000 kB\nMemAvailable:    8000000 kB\n";
        assert_eq!(parse_meminfo(text), Some(8_000_000 * 1024));
        assert_eq!(parse_meminfo("MemTotal: 1 kB\n"), None);
        assert_eq!(parse_meminfo("MemAvailable: x kB\n"), None);
    }

    #[test]
    fn record_size_matches_the_photon() {
        // the estimate's record share is not below the real photon record
        let rec = std::mem::size_of::<crate::integrator::photon::Photon>() as u64;
        let sphere = std::mem::size_of::<crate::index::Sphere>() as u64;
        assert!(rec + sphere <= 96, "{rec} + {sphere}");
    }
}
