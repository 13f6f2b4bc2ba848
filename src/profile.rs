//! Stage profile of the photon-mapping renderer, in the layout of the paper's Table 1
//! (PAPER.md section 1): photon search, photon tracing, index build, geometry
//! intersection, radiance computation, as shares of CPU time and seconds.
//!
//! # How it measures
//!
//! Every worker keeps a [`Probe`]: five accumulated durations, one per [`Stage`]. A timed
//! call reads [`std::time::Instant`] before and after (two `clock_gettime` vDSO calls,
//! about 20-25 ns each) and adds the difference to its stage; a disabled probe
//! ([`Probe::new`]`(false)`, the default when `--stats` is off) skips the clock entirely,
//! so an unprofiled render pays one predictable branch per call site. Probes are merged
//! after every parallel loop; nothing is shared between threads while they run.
//!
//! Stages are measured *exclusively*: the time of a whole camera sample (or photon
//! path) minus the index queries and ray-scene intersections timed inside it is charged
//! to radiance computation (or photon tracing), see [`Probe::exclusive`]. So the sum of
//! the stages is the CPU time of the timed work ("thread-seconds": per-thread durations
//! added up), and the shares compare like the paper's.
//!
//! * **photon search**: `covering` and `crossing` queries of the photon maps, hits
//!   collected into a per-thread buffer (the kernel sums run after the query and are
//!   radiance computation).
//! * **photon tracing**: emitting and propagating photons (medium sampling, BSDF
//!   sampling, storing), except their ray-scene intersections.
//! * **index build**: density radii (k nearest neighbours) and the index structures of
//!   every map; measured as wall time times the pool's thread count, because the build
//!   occupies the whole pool (threads idle at its end are part of its cost, which is
//!   what building several maps at once, largest first, reduces).
//! * **geometry intersection**: every BVH query of the scene (camera rays, shadow rays,
//!   photon rays).
//! * **radiance computation**: the rest of the camera pass: transmittance tracks,
//!   kernel sums, next-event estimation (except its shadow-ray intersections), BSDF and
//!   phase evaluation, film accumulation.
//!
//! The profile also reports `other`: wall time times threads minus the stages (serial
//! work between parallel loops: grouping photons into maps, writing images), so that the
//! table accounts for the whole render.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

/// A stage of the renderer (the rows of the paper's Table 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Index queries of the photon maps.
    PhotonSearch = 0,
    /// Photon emission and propagation (without intersections).
    PhotonTracing = 1,
    /// Density radii and index structures.
    IndexBuild = 2,
    /// Ray-scene intersection (BVH).
    GeometryIntersection = 3,
    /// The rest of the camera pass.
    RadianceComputation = 4,
}

impl Stage {
    /// The stages in the order of the paper's table.
    pub const ALL: [Stage; 5] = [
        Stage::PhotonSearch,
        Stage::PhotonTracing,
        Stage::IndexBuild,
        Stage::GeometryIntersection,
        Stage::RadianceComputation,
    ];

    /// The row name.
    pub fn name(self) -> &'static str {
        match self {
            Stage::PhotonSearch => "photon search",
            Stage::PhotonTracing => "photon tracing",
            Stage::IndexBuild => "index build",
            Stage::GeometryIntersection => "geometry intersection",
            Stage::RadianceComputation => "radiance computation",
        }
    }
}

/// A per-thread accumulator of stage times.
#[derive(Clone, Copy, Debug, Default)]
pub struct Probe {
    enabled: bool,
    nanos: [u64; 5],
    calls: [u64; 5],
}

impl Probe {
    /// A probe that measures (`true`) or does nothing (`false`).
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            ..Self::default()
        }
    }

    /// Whether it measures.
    #[inline]
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Starts a timed interval (`None` when disabled).
    #[inline(always)]
    pub fn start(&self) -> Option<Instant> {
        if self.enabled {
            Some(Instant::now())
        } else {
            None
        }
    }

    /// Ends an interval started by [`Probe::start`], charging it to `stage`.
    #[inline(always)]
    pub fn stop(&mut self, stage: Stage, t0: Option<Instant>) {
        if let Some(t0) = t0 {
            self.nanos[stage as usize] += t0.elapsed().as_nanos() as u64;
            self.calls[stage as usize] += 1;
        }
    }

    /// [`Probe::stop`] for an interval that answered `calls` queries at once (a packet
    /// query), counted as `calls` calls of `stage`.
    #[inline(always)]
    pub fn stop_many(&mut self, stage: Stage, t0: Option<Instant>, calls: u64) {
        if let Some(t0) = t0 {
            self.nanos[stage as usize] += t0.elapsed().as_nanos() as u64;
            self.calls[stage as usize] += calls;
        }
    }

    /// A snapshot for [`Probe::exclusive`].
    #[inline(always)]
    pub fn snapshot(&self) -> [u64; 5] {
        self.nanos
    }

    /// Ends an interval started by [`Probe::start`] and charges to `stage` its duration
    /// minus everything charged to the other stages since `snapshot` (the nested timed
    /// calls), so that no time is counted twice.
    #[inline(always)]
    pub fn exclusive(&mut self, stage: Stage, t0: Option<Instant>, snapshot: [u64; 5]) {
        if let Some(t0) = t0 {
            let total = t0.elapsed().as_nanos() as u64;
            let nested: u64 = (0..5)
                .filter(|&s| s != stage as usize)
                .map(|s| self.nanos[s] - snapshot[s])
                .sum();
            self.nanos[stage as usize] += total.saturating_sub(nested);
            self.calls[stage as usize] += 1;
        }
    }

    /// Adds a measured duration to `stage` (no-op when disabled).
    pub fn add(&mut self, stage: Stage, d: Duration) {
        if self.enabled {
            self.nanos[stage as usize] += d.as_nanos() as u64;
            self.calls[stage as usize] += 1;
        }
    }

    /// Adds another probe's times.
    pub fn merge(&mut self, o: &Probe) {
        for s in 0..5 {
            self.nanos[s] += o.nanos[s];
            self.calls[s] += o.calls[s];
        }
    }

    /// Accumulated time of `stage`.
    pub fn time(&self, stage: Stage) -> Duration {
        Duration::from_nanos(self.nanos[stage as usize])
    }

    /// Number of timed intervals of `stage`.
    pub fn calls(&self, stage: Stage) -> u64 {
        self.calls[stage as usize]
    }
}

/// The profile of a whole render.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    /// Stage times, merged over threads and passes.
    pub probe: Probe,
    /// Wall-clock time of the render.
    pub wall: Duration,
    /// Threads of the pool.
    pub threads: usize,
}

impl Profile {
    /// The sum of the stage times (thread-seconds).
    pub fn total(&self) -> Duration {
        Stage::ALL.iter().map(|&s| self.probe.time(s)).sum()
    }

    /// Wall time times threads minus the stages: serial and idle time outside them.
    pub fn other(&self) -> Duration {
        (self.wall * self.threads as u32).saturating_sub(self.total())
    }

    /// The table in the layout of the paper's Table 1: stage, share of CPU time (of the
    /// five stages), thread-seconds, and the number of timed calls; then `other`.
    pub fn table(&self) -> String {
        let total = self.total().as_secs_f64();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<24} {:>7} {:>10} {:>12}",
            "stage", "share", "seconds", "timed calls"
        );
        for st in Stage::ALL {
            let t = self.probe.time(st).as_secs_f64();
            let share = if total > 0.0 { 100.0 * t / total } else { 0.0 };
            let _ = writeln!(
                s,
                "{:<24} {:>6.1}% {:>10.3} {:>12}",
                st.name(),
                share,
                t,
                self.probe.calls(st)
            );
        }
        let _ = writeln!(
            s,
            "{:<24} {:>7} {:>10.3}   (wall {:.3} s x {} threads, minus the stages)",
            "other",
            "",
            self.other().as_secs_f64(),
            self.wall.as_secs_f64(),
            self.threads
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disabled_probe_records_nothing() {
        let mut p = Probe::new(false);
        let t = p.start();
        assert!(t.is_none());
        p.stop(Stage::PhotonSearch, t);
        p.add(Stage::IndexBuild, Duration::from_secs(1));
        assert_eq!(p.time(Stage::PhotonSearch), Duration::ZERO);
        assert_eq!(p.time(Stage::IndexBuild), Duration::ZERO);
    }

    #[test]
    fn exclusive_subtracts_nested_stages() {
        let mut p = Probe::new(true);
        let t0 = p.start();
        let snap = p.snapshot();
        p.add(Stage::GeometryIntersection, Duration::from_millis(3));
        std::thread::sleep(Duration::from_millis(5));
        p.exclusive(Stage::RadianceComputation, t0, snap);
        let r = p.time(Stage::RadianceComputation);
        // 5 ms slept minus 3 ms charged elsewhere: at least 2 ms, and the nested 3 ms
        // are not counted twice
        assert!(r >= Duration::from_millis(2), "{r:?}");
        assert_eq!(
            p.time(Stage::GeometryIntersection),
            Duration::from_millis(3)
        );
        let mut q = Probe::new(true);
        q.merge(&p);
        assert_eq!(q.calls(Stage::RadianceComputation), 1);
    }
}
