//! `hashbeam bench --verify`: the brute-force oracle's answers to an evenly spread
//! subset of every stream ([`OracleAnswers`]), every contender's answers compared with
//! them ([`verify_against`]) and the comparison of one answer with another.
//!
//! Index sets must be equal (each sphere reported once); for segment hits `t_proj` and
//! `dist_sq` must agree within 1e-5 relative (the structures compute them with the same
//! canonical test, so in practice they agree bit for bit).

use super::contenders::{Built, Contender, QueryType};
use super::streams::{QueryStreams, SegmentLength};
use crate::index::{CrossingHit, Index, PACKET, PacketRay, SphereIndex};
use rayon::prelude::*;
use serde::Serialize;

/// Relative tolerance of `t_proj` and `dist_sq`.
pub const REL_TOL: f32 = 1e-5;

/// True when `a` and `b` agree within [`REL_TOL`] relative (or are equal).
pub fn close(a: f32, b: f32) -> bool {
    a == b || (a - b).abs() <= REL_TOL * a.abs().max(b.abs()).max(1e-30)
}

/// At most this many indices are listed in a mismatch message.
const LIST: usize = 8;

fn list(v: &[u32]) -> String {
    let shown: Vec<String> = v.iter().take(LIST).map(u32::to_string).collect();
    if v.len() > LIST {
        format!("[{}, ... ({} in all)]", shown.join(", "), v.len())
    } else {
        format!("[{}]", shown.join(", "))
    }
}

/// Compares two sorted index lists; `Err` describes the difference.
fn compare_sorted(expected: &[u32], found: &[u32]) -> Result<(), String> {
    let dups: Vec<u32> = found
        .windows(2)
        .filter(|w| w[0] == w[1])
        .map(|w| w[0])
        .collect();
    if !dups.is_empty() {
        return Err(format!("spheres reported more than once: {}", list(&dups)));
    }
    let (mut i, mut j) = (0, 0);
    let (mut missing, mut extra) = (Vec::new(), Vec::new());
    while i < expected.len() || j < found.len() {
        match (expected.get(i), found.get(j)) {
            (Some(a), Some(b)) if a == b => {
                i += 1;
                j += 1;
            }
            (Some(a), Some(b)) if a < b => {
                missing.push(*a);
                i += 1;
            }
            (Some(_), Some(b)) => {
                extra.push(*b);
                j += 1;
            }
            (Some(a), None) => {
                missing.push(*a);
                i += 1;
            }
            (None, Some(b)) => {
                extra.push(*b);
                j += 1;
            }
            (None, None) => break,
        }
    }
    match (missing.is_empty(), extra.is_empty()) {
        (true, true) => Ok(()),
        (false, true) => Err(format!(
            "missing {} of {} spheres: {}",
            missing.len(),
            expected.len(),
            list(&missing)
        )),
        (true, false) => Err(format!(
            "{} spheres not in the oracle's set: {}",
            extra.len(),
            list(&extra)
        )),
        (false, false) => Err(format!(
            "missing {}, extra {}",
            list(&missing),
            list(&extra)
        )),
    }
}

/// Compares the spheres a structure found for a point query with the oracle's (both in
/// any order).
///
/// # Errors
/// A description of the first difference: duplicates, missing or extra spheres.
pub fn compare_covering(expected: &[u32], found: &[u32]) -> Result<(), String> {
    let mut e = expected.to_vec();
    let mut f = found.to_vec();
    e.sort_unstable();
    f.sort_unstable();
    compare_sorted(&e, &f)
}

/// Compares the hits a structure found for a segment query with the oracle's (both in
/// any order): index sets, then `t_proj` and `dist_sq` of each hit.
///
/// # Errors
/// A description of the first difference.
pub fn compare_crossing(expected: &[CrossingHit], found: &[CrossingHit]) -> Result<(), String> {
    let mut e = expected.to_vec();
    let mut f = found.to_vec();
    e.sort_unstable_by_key(|h| h.index);
    f.sort_unstable_by_key(|h| h.index);
    let ei: Vec<u32> = e.iter().map(|h| h.index).collect();
    let fi: Vec<u32> = f.iter().map(|h| h.index).collect();
    compare_sorted(&ei, &fi)?;
    for (a, b) in e.iter().zip(&f) {
        if !close(a.t_proj, b.t_proj) {
            return Err(format!(
                "sphere {}: t_proj {} (oracle {})",
                a.index, b.t_proj, a.t_proj
            ));
        }
        if !close(a.dist_sq, b.dist_sq) {
            return Err(format!(
                "sphere {}: dist_sq {} (oracle {})",
                a.index, b.dist_sq, a.dist_sq
            ));
        }
    }
    Ok(())
}

/// One difference found by `verify`.
#[derive(Clone, Debug, Serialize)]
pub struct Mismatch {
    /// Contender.
    pub structure: Contender,
    /// Query type.
    pub query: QueryType,
    /// Position of the query in the coherent stream.
    pub query_index: usize,
    /// What differs.
    pub detail: String,
}

/// Result of `verify`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct VerifyReport {
    /// `(contender, query type, queries checked)`.
    pub checked: Vec<(Contender, QueryType, usize)>,
    /// Total mismatching queries.
    pub mismatches: usize,
    /// The first mismatches (at most 10 per contender and query type).
    pub examples: Vec<Mismatch>,
}

impl VerifyReport {
    /// True when nothing differed.
    pub fn passed(&self) -> bool {
        self.mismatches == 0
    }
}

/// Evenly spread positions of about `n` of `len` queries.
pub fn subset(len: usize, n: usize) -> impl Iterator<Item = usize> {
    let step = len.div_ceil(n.max(1)).max(1);
    (0..len).step_by(step)
}

/// The brute-force answers to an evenly spread subset of every stream, computed once
/// (in parallel) and compared with every contender's.
pub struct OracleAnswers {
    /// `(position in the coherent point stream, sorted indices)`.
    points: Vec<(usize, Vec<u32>)>,
    /// Per segment length: `(position, hits sorted by index)`.
    segments: [Vec<(usize, Vec<CrossingHit>)>; 3],
}

impl OracleAnswers {
    /// Answers of `oracle` on up to `n` queries per stream.
    pub fn compute(oracle: &Index, streams: &QueryStreams, n: usize) -> OracleAnswers {
        let pts = &streams.points.coherent;
        let idx: Vec<usize> = subset(pts.len(), n).collect();
        let points = idx
            .par_iter()
            .map(|&i| (i, oracle.covering_vec(pts[i])))
            .collect();
        let segments = SegmentLength::ALL.map(|len| {
            let segs = &streams.segments(len).coherent;
            let idx: Vec<usize> = subset(segs.len(), n).collect();
            idx.par_iter()
                .map(|&i| {
                    let s = segs[i];
                    (i, oracle.crossing_vec(s.origin, s.dir, s.t_min, s.t_max))
                })
                .collect()
        });
        OracleAnswers { points, segments }
    }
}

/// Checks `b` against the oracle's answers on every query type it answers; adds to
/// `report`.
pub fn verify_against(
    c: Contender,
    b: &Built,
    oracle: &OracleAnswers,
    streams: &QueryStreams,
    report: &mut VerifyReport,
) {
    for q in QueryType::tables() {
        let mut bad = 0;
        let mut note = |report: &mut VerifyReport, i: usize, detail: String| {
            bad += 1;
            report.mismatches += 1;
            if bad <= 10 {
                report.examples.push(Mismatch {
                    structure: c,
                    query: q,
                    query_index: i,
                    detail,
                });
            }
        };
        let checked = match q {
            QueryType::Point => {
                let pts = &streams.points.coherent;
                for (i, want) in &oracle.points {
                    let got = match b {
                        Built::Index(ix) => ix.covering_vec(pts[*i]),
                        Built::Kiddo(k) => k.covering_vec(pts[*i]),
                    };
                    if let Err(d) = compare_covering(want, &got) {
                        note(report, *i, d);
                    }
                }
                oracle.points.len()
            }
            QueryType::Segment(len) => {
                // kiddo answers points only
                let Built::Index(ix) = b else { continue };
                let segs = &streams.segments(len).coherent;
                let answers = &oracle.segments[len as usize];
                for (i, want) in answers {
                    let s = segs[*i];
                    let got = ix.crossing_vec(s.origin, s.dir, s.t_min, s.t_max);
                    if let Err(d) = compare_crossing(want, &got) {
                        note(report, *i, d);
                    }
                }
                answers.len()
            }
            QueryType::Packet(len) => {
                let Built::Index(ix) = b else { continue };
                let segs = &streams.segments(len).coherent;
                let answers = &oracle.segments[len as usize];
                for (i, want) in answers {
                    // the packet of 8 consecutive segments holding query `i`, lane `i % 8`
                    let (p0, lane) = (i - i % PACKET, i % PACKET);
                    let rays: Vec<PacketRay> = segs[p0..(p0 + PACKET).min(segs.len())]
                        .iter()
                        .map(|s| PacketRay::new(s.origin, s.dir, s.t_min, s.t_max))
                        .collect();
                    let mut got = Vec::new();
                    ix.crossing_packet(&rays, |k, h| {
                        if k == lane {
                            got.push(h)
                        }
                    });
                    if let Err(d) = compare_crossing(want, &got) {
                        note(report, *i, d);
                    }
                }
                answers.len()
            }
        };
        report.checked.push((c, q, checked));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::index::{BuildOptions, IndexKind, Sphere};

    fn hit(index: u32, t_proj: f32, dist_sq: f32) -> CrossingHit {
        CrossingHit {
            index,
            t_proj,
            dist_sq,
        }
    }

    #[test]
    fn covering_sets() {
        assert!(compare_covering(&[3, 1, 2], &[1, 2, 3]).is_ok());
        assert!(compare_covering(&[], &[]).is_ok());
        let e = compare_covering(&[1, 2, 3], &[1, 3]).unwrap_err();
        assert!(e.contains("missing 1 of 3") && e.contains("[2]"), "{e}");
        let e = compare_covering(&[1, 3], &[1, 2, 3]).unwrap_err();
        assert!(e.contains("not in the oracle") && e.contains("[2]"), "{e}");
        let e = compare_covering(&[1, 2], &[1, 2, 2]).unwrap_err();
        assert!(e.contains("more than once") && e.contains("[2]"), "{e}");
        let e = compare_covering(&[1, 2], &[1, 5]).unwrap_err();
        assert!(e.contains("missing [2]") && e.contains("extra [5]"), "{e}");
        let many: Vec<u32> = (0..20).collect();
        let e = compare_covering(&many, &[]).unwrap_err();
        assert!(e.contains("20 in all"), "{e}");
    }

    #[test]
    fn crossing_hits() {
        let oracle = [hit(4, 1.0, 0.25), hit(9, -2.0, 0.0), hit(1, 3.5, 1e-3)];
        let mut same: Vec<CrossingHit> = oracle.to_vec();
        same.reverse();
        assert!(compare_crossing(&oracle, &same).is_ok());
        // within 1e-5 relative
        let near = [
            hit(4, 1.000_005, 0.25),
            hit(9, -2.0, 0.0),
            hit(1, 3.5, 1e-3 * (1.0 + 5e-6)),
        ];
        assert!(compare_crossing(&oracle, &near).is_ok());
        let far = [hit(4, 1.0001, 0.25), hit(9, -2.0, 0.0), hit(1, 3.5, 1e-3)];
        let e = compare_crossing(&oracle, &far).unwrap_err();
        assert!(e.contains("sphere 4") && e.contains("t_proj"), "{e}");
        let far = [hit(4, 1.0, 0.25), hit(9, -2.0, 1e-12), hit(1, 3.5, 1e-3)];
        let e = compare_crossing(&oracle, &far).unwrap_err();
        assert!(e.contains("sphere 9") && e.contains("dist_sq"), "{e}");
        let e = compare_crossing(&oracle, &oracle[..2]).unwrap_err();
        assert!(e.contains("missing") && e.contains("[1]"), "{e}");
        let dup = [oracle[0], oracle[1], oracle[2], oracle[2]];
        assert!(
            compare_crossing(&oracle, &dup)
                .unwrap_err()
                .contains("more than once")
        );
    }

    #[test]
    fn verify_passes_on_brute_and_catches_a_wrong_structure() {
        use crate::bench::kiddo::KiddoPoints;
        use crate::datasets::Dataset;
        let spheres = Dataset::Uniform.generate(3000, 1);
        let streams = QueryStreams::generate(&spheres, 400, 1);
        let opts = BuildOptions::default();
        let oracle = Index::build(IndexKind::Brute, &spheres, &opts).unwrap();
        let oracle = OracleAnswers::compute(&oracle, &streams, 100);
        let brute = Contender::Index(IndexKind::Brute);
        let mut r = VerifyReport::default();
        let same = Built::Index(Index::build(IndexKind::Brute, &spheres, &opts).unwrap());
        verify_against(brute, &same, &oracle, &streams, &mut r);
        let kiddo = Built::Kiddo(KiddoPoints::build(&spheres).unwrap());
        verify_against(Contender::Kiddo, &kiddo, &oracle, &streams, &mut r);
        assert!(r.passed(), "{:?}", r.examples);
        // brute: 7 query types (point, 3 segment, 3 packet) of 100 queries; kiddo: points
        let total: usize = r.checked.iter().map(|c| c.2).sum();
        assert_eq!(total, 8 * 100);

        // an index over slightly smaller radii is a structure that misses spheres
        let shrunk: Vec<Sphere> = spheres
            .iter()
            .map(|s| Sphere::new(s.center, s.radius * 0.97))
            .collect();
        let wrong = Built::Index(Index::build(IndexKind::Brute, &shrunk, &opts).unwrap());
        let mut r = VerifyReport::default();
        verify_against(brute, &wrong, &oracle, &streams, &mut r);
        assert!(!r.passed());
        assert!(r.mismatches > 50, "only {} mismatches", r.mismatches);
        assert!(r.examples.iter().all(|m| m.detail.contains("missing")));
        assert!(r.examples.len() <= 70);
        // every query type is caught
        for q in QueryType::tables() {
            assert!(r.examples.iter().any(|m| m.query == q), "{q} not caught");
        }
    }
}
