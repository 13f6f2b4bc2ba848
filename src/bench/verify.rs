//! The comparison behind `hashbeam bench --verify`: a structure's answer against the
//! brute-force oracle's.
//!
//! Index sets must be equal (each sphere reported once); for segment hits `t_proj` and
//! `dist_sq` must agree within 1e-5 relative (the structures compute them with the same
//! canonical test, so in practice they agree bit for bit).

use crate::index::CrossingHit;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
