//! Grouping of stored points into maps, the Morton order inside a map, and the
//! concurrent build of several maps, largest first: shared by the photon maps of
//! `photon` and the camera-point maps of `reverse` (PAPER.md section 5: maps grouped by
//! scene object parts, sorted by size, the largest processed first).
//!
//! All three are deterministic: the result does not depend on the thread count.

use crate::error::Result;
/// The Morton order of a map's points (the index layer's [`crate::index::morton`]).
pub use crate::index::morton::{morton_order, morton_order_until};
use crate::par::STEP;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// A stable counting sort of `items` into `slots` groups by `slot(item)`: returns the
/// sorted items and the `slots + 1` group starts (group `s` is
/// `sorted[starts[s]..starts[s + 1]]`, items in their input order). `O(n + slots)`.
pub fn group_by_slot<T: Copy>(
    items: &[T],
    slots: usize,
    slot: impl Fn(&T) -> usize,
) -> (Vec<T>, Vec<usize>) {
    group_by_slot_until(items, slots, slot, &AtomicBool::new(false)).unwrap_or_default()
}

/// [`group_by_slot`], the sorted items written [`STEP`] at a time with `stop` read
/// before each step (the copy of a pass's millions of photons is bound by its page
/// faults: [`crate::par`]); `None` once `stop` is set.
pub fn group_by_slot_until<T: Copy>(
    items: &[T],
    slots: usize,
    slot: impl Fn(&T) -> usize,
    stop: &AtomicBool,
) -> Option<(Vec<T>, Vec<usize>)> {
    let mut count = vec![0usize; slots + 1];
    for p in items {
        count[slot(p) + 1] += 1;
    }
    for i in 0..slots {
        count[i + 1] += count[i];
    }
    let starts = count.clone();
    let Some(&first) = items.first() else {
        return Some((Vec::new(), starts));
    };
    let mut sorted = Vec::with_capacity(items.len());
    while sorted.len() < items.len() {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        sorted.resize((sorted.len() + STEP).min(items.len()), first);
    }
    for part in items.chunks(STEP) {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        for p in part {
            let s = slot(p);
            sorted[count[s]] = *p;
            count[s] += 1;
        }
    }
    Some((sorted, starts))
}

/// Builds one value per group with `build`: concurrently, the largest groups (by
/// `size`) first so that the last builds to start are the short ones, when `parallel`;
/// else one after the other. The results are in the order of `groups`; when builds fail,
/// one of their errors is returned.
pub fn build_largest_first<G: Sync, T: Send>(
    groups: &[G],
    size: impl Fn(&G) -> usize,
    parallel: bool,
    build: impl Fn(&G) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    if !parallel {
        return groups.iter().map(build).collect();
    }
    let mut order: Vec<usize> = (0..groups.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(size(&groups[i])), i));
    let built: Vec<(usize, Result<T>)> =
        order.par_iter().map(|&i| (i, build(&groups[i]))).collect();
    let mut out: Vec<Option<T>> = (0..groups.len()).map(|_| None).collect();
    for (i, m) in built {
        out[i] = Some(m?);
    }
    Ok(out.into_iter().flatten().collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counting_sort_is_stable_and_complete() {
        let items: Vec<(usize, u32)> = vec![(2, 0), (0, 1), (2, 2), (1, 3), (0, 4)];
        let (sorted, starts) = group_by_slot(&items, 4, |p| p.0);
        assert_eq!(starts, vec![0, 2, 3, 5, 5]);
        let ids: Vec<u32> = sorted.iter().map(|p| p.1).collect();
        assert_eq!(ids, vec![1, 4, 3, 0, 2]);
        let (e, s) = group_by_slot::<(usize, u32)>(&[], 2, |p| p.0);
        assert!(e.is_empty());
        assert_eq!(s, vec![0, 0, 0]);
        let set = AtomicBool::new(true);
        assert!(group_by_slot_until(&items, 4, |p| p.0, &set).is_none());
    }

    #[test]
    fn largest_first_keeps_the_group_order() {
        let groups = vec![3usize, 10, 1, 7];
        for parallel in [false, true] {
            let out = build_largest_first(&groups, |&g| g, parallel, |&g| Ok(g * 2)).unwrap();
            assert_eq!(out, vec![6, 20, 2, 14]);
        }
    }
}
