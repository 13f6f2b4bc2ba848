//! Stoppable parallel fills: the large arrays of a map build, written in steps with the
//! stop flag read before each.
//!
//! A step that writes hundreds of megabytes into fresh memory is not bounded by its
//! arithmetic: its page faults are. On a machine whose memory was just freed by other
//! work (the CI machine after a compile), filling the 4 million photons of one pass
//! took 1 to 5 s, and a Ctrl-C in such a step waited for its end. Filled [`STEP`]
//! elements at a time, a stop is seen within one step's writes.
//!
//! ```
//! use std::sync::atomic::AtomicBool;
//! let go = AtomicBool::new(false);
//! let squares = hashbeam::par::collect_until(5, &go, |i| i * i).unwrap();
//! assert_eq!(squares, vec![0, 1, 4, 9, 16]);
//! let stop = AtomicBool::new(true);
//! assert!(hashbeam::par::collect_until(5, &stop, |i| i).is_none());
//! ```

use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Elements written between two reads of the stop flag (64 Ki: a few megabytes).
pub const STEP: usize = 1 << 16;

/// `(0..n).map(f)` collected in parallel, [`STEP`] elements at a time, in index order
/// (the result does not depend on the thread count); `None` once `stop` is set.
pub fn collect_until<T: Send>(
    n: usize,
    stop: &AtomicBool,
    f: impl Fn(usize) -> T + Sync + Send,
) -> Option<Vec<T>> {
    let mut out = Vec::with_capacity(n);
    let mut start = 0;
    while start < n {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        let end = (start + STEP).min(n);
        out.par_extend((start..end).into_par_iter().map(&f));
        start = end;
    }
    Some(out)
}

/// [`collect_until`] over the elements of `items`.
pub fn map_until<S: Sync, T: Send>(
    items: &[S],
    stop: &AtomicBool,
    f: impl Fn(&S) -> T + Sync + Send,
) -> Option<Vec<T>> {
    collect_until(items.len(), stop, |i| f(&items[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_in_order_across_steps() {
        let go = AtomicBool::new(false);
        let n = 3 * STEP + 17;
        let v = collect_until(n, &go, |i| i as u64 * 3).unwrap();
        assert_eq!(v.len(), n);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as u64 * 3));
        assert!(
            collect_until(0, &AtomicBool::new(true), |i| i)
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn a_stop_during_the_fill_ends_it_within_a_step() {
        let stop = AtomicBool::new(false);
        let calls = std::sync::atomic::AtomicUsize::new(0);
        let n = 10 * STEP;
        let v = collect_until(n, &stop, |i| {
            calls.fetch_add(1, Ordering::Relaxed);
            if i == STEP + 5 {
                stop.store(true, Ordering::Relaxed);
            }
            i
        });
        assert!(v.is_none());
        // the step under way is finished, no later one started
        assert_eq!(calls.load(Ordering::Relaxed), 2 * STEP);
    }
}
