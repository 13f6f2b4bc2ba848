//! Morton (Z-order) codes: the one bit interleave used by the grid's cell keys, the
//! density step's spatial order, the bench's Morton-sorted streams and the integrators'
//! Morton-ordered maps.
//!
//! * [`interleave`] spreads three coordinates of up to 21 bits each: bit `k` of `c[a]`
//!   becomes bit `3 k + a` of the code (axis 0 in the lowest bit of each triple).
//! * [`morton`] quantises a point to 21 bits per axis of a box and interleaves the result
//!   with `x` in the *highest* bit of each triple (`interleave([z, y, x])`), so that codes
//!   order first by the `x` half of the box.
//! * [`morton_order`] is the permutation sorting points by [`morton`] in their bounds,
//!   ties by input index.

use crate::math::{Aabb, Vec3};
use crate::par::collect_until;
use rayon::prelude::*;
use std::sync::atomic::AtomicBool;

/// Bits per axis.
pub const BITS: u32 = 21;
/// Largest coordinate per axis, `2^21 - 1`.
pub const MAX_COORD: u64 = (1 << BITS) - 1;

/// Spreads the low 21 bits of `x` to every third bit.
#[inline(always)]
fn part1by2(x: u64) -> u64 {
    let mut x = x & MAX_COORD;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// The Morton code of lattice coordinates `c` (each at most [`MAX_COORD`]; higher bits
/// are ignored): bit `k` of `c[a]` is bit `3 k + a` of the code.
#[inline(always)]
pub fn interleave(c: [u64; 3]) -> u64 {
    part1by2(c[0]) | part1by2(c[1]) << 1 | part1by2(c[2]) << 2
}

/// Lattice coordinates of `p` on `2^21` steps per axis of `b` (clamped to the box; an
/// axis of zero extent quantises to 0).
#[inline]
pub fn quantise(p: Vec3, b: &Aabb) -> [u64; 3] {
    let ext = b.extent();
    std::array::from_fn(|a| {
        let t = if ext[a] > 0.0 {
            ((p[a] - b.min[a]) / ext[a]).clamp(0.0, 1.0)
        } else {
            0.0
        };
        ((t * MAX_COORD as f32) as u64).min(MAX_COORD)
    })
}

/// Morton code (21 bits per axis) of `p` in `b`, `x` in the highest bit of each triple.
#[inline]
pub fn morton(p: Vec3, b: &Aabb) -> u64 {
    let [x, y, z] = quantise(p, b);
    interleave([z, y, x])
}

/// The permutation that sorts the `n` points `position(i)` by the [`morton`] code of the
/// point in their bounding box, ties by index: points near in space become near in memory.
/// `O(n log n)`, parallel.
pub fn morton_order(n: usize, position: impl Fn(usize) -> Vec3 + Sync + Send) -> Vec<u32> {
    morton_order_until(n, position, &AtomicBool::new(false)).unwrap_or_default()
}

/// [`morton_order`], its arrays written in steps that read `stop` first
/// ([`crate::par::collect_until`]); `None` once `stop` is set.
pub fn morton_order_until(
    n: usize,
    position: impl Fn(usize) -> Vec3 + Sync + Send,
    stop: &AtomicBool,
) -> Option<Vec<u32>> {
    let bounds = (0..n).fold(Aabb::EMPTY, |mut b, i| {
        b.grow(position(i));
        b
    });
    let mut order: Vec<(u64, u32)> =
        collect_until(n, stop, |i| (morton(position(i), &bounds), i as u32))?;
    order.par_sort_unstable();
    let order = &order;
    collect_until(n, stop, |k| order[k].1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;

    #[test]
    fn morton_is_an_interleave() {
        assert_eq!(interleave([1, 0, 0]), 1);
        assert_eq!(interleave([0, 1, 0]), 2);
        assert_eq!(interleave([0, 0, 1]), 4);
        assert_eq!(interleave([3, 3, 3]), 63);
        let m = MAX_COORD;
        assert_eq!(interleave([m, m, m]), (1u64 << 63) - 1);
        // bit by bit, as the bench's loop used to build it
        let mut r = Rng::keyed(&[17]);
        for _ in 0..1000 {
            let c: [u64; 3] = std::array::from_fn(|_| r.next_u64() & MAX_COORD);
            let mut code = 0u64;
            for bit in (0..BITS).rev() {
                code =
                    code << 3 | (c[2] >> bit & 1) << 2 | (c[1] >> bit & 1) << 1 | c[0] >> bit & 1;
            }
            assert_eq!(interleave(c), code);
        }
    }

    #[test]
    fn morton_orders_by_octant() {
        let b = Aabb::from_corners(Vec3::ZERO, Vec3::ONE);
        let lo = morton(Vec3::splat(0.1), &b);
        let hi = morton(Vec3::splat(0.9), &b);
        assert!(lo < hi);
        assert_eq!(morton(Vec3::ONE, &b), (1u64 << 63) - 1);
        assert_eq!(morton(Vec3::ZERO, &b), 0);
        // x decides first
        assert!(morton(Vec3::new(0.6, 0.0, 0.0), &b) > morton(Vec3::new(0.4, 1.0, 1.0), &b));
    }

    #[test]
    fn morton_order_is_a_permutation_with_ties_by_index() {
        let pts = [Vec3::ONE, Vec3::ZERO, Vec3::ONE, Vec3::splat(0.5)];
        let o = morton_order(pts.len(), |i| pts[i]);
        assert_eq!(o, vec![1, 3, 0, 2]);
        let set = AtomicBool::new(true);
        assert_eq!(morton_order_until(pts.len(), |i| pts[i], &set), None);
    }
}
