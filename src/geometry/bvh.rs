//! Bounding volume hierarchy over the primitives of all shapes: binned SAH build,
//! 32-byte nodes in depth-first order, stack traversal.
//!
//! Build: at every node the primitives' centroids are binned into 16 bins on each axis
//! and the split with the lowest surface area heuristic cost
//! `1 + (A_l n_l + A_r n_r) / A` is taken, unless a leaf (cost `n`) is cheaper and holds
//! at most [`MAX_LEAF`] primitives. Subtrees with more than [`PARALLEL_THRESHOLD`]
//! primitives build their two children with `rayon::join`; the node layout does not
//! depend on the thread count. Below depth [`MAX_SAH_DEPTH`] the split falls back to
//! the median, which bounds the depth (and the traversal stack).
//!
//! Traversal visits the nearer child first (by the sign of the ray direction on the
//! split axis) and shrinks the interval as hits are found. Box tests widen the far
//! bound by `2 gamma(3)` (Ize 2013) so rounding never culls a box the ray touches.

use super::shape::{Disk, Shape, Sphere};
use super::triangle::WatertightRay;
use super::{PrimHit, gamma};
use crate::math::{Aabb, Ray, Vec2, Vec3};

/// Largest number of primitives in a leaf chosen by the SAH.
pub const MAX_LEAF: usize = 8;
/// Subtrees larger than this are built in parallel.
pub const PARALLEL_THRESHOLD: usize = 4096;
/// Depth below which splits fall back to the median.
pub const MAX_SAH_DEPTH: usize = 64;
const BINS: usize = 16;
const STACK: usize = 128;

/// Which shape and which of its primitives a BVH primitive is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PrimRef {
    /// Shape index.
    pub shape: u32,
    /// Primitive index in the shape (triangle index; 0 for spheres and disks).
    pub index: u32,
}

/// A primitive's data copied in tree order (cache-friendly leaves).
#[derive(Clone, Copy, Debug)]
enum Prim {
    Triangle([Vec3; 3]),
    Sphere(Sphere),
    Disk(Disk),
}

/// A 32-byte node: bounds, and either the right child's index (interior; the left child
/// follows its parent) or the first primitive (leaf).
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Node {
    min: Vec3,
    offset: u32,
    max: Vec3,
    /// `count << 2 | axis`; `count == 0` marks an interior node.
    meta: u32,
}

impl Node {
    #[inline]
    fn count(&self) -> u32 {
        self.meta >> 2
    }
    #[inline]
    fn axis(&self) -> usize {
        (self.meta & 3) as usize
    }
}

/// Size statistics of a BVH.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BvhStats {
    /// Nodes.
    pub nodes: usize,
    /// Leaves.
    pub leaves: usize,
    /// Primitives.
    pub prims: usize,
    /// Largest depth (root = 1).
    pub depth: usize,
    /// Bytes allocated by nodes, primitives and ids.
    pub bytes: usize,
}

/// The BVH over the primitives of a list of shapes.
#[derive(Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    prims: Vec<Prim>,
    refs: Vec<PrimRef>,
}

#[derive(Clone, Copy)]
struct Item {
    bounds: Aabb,
    centroid: Vec3,
    id: u32,
}

impl Bvh {
    /// Builds the BVH over every primitive of `shapes` (parallel, deterministic).
    pub fn build(shapes: &[Shape]) -> Self {
        let mut refs = Vec::new();
        for (s, shape) in shapes.iter().enumerate() {
            for i in 0..shape.prim_count() {
                refs.push(PrimRef {
                    shape: s as u32,
                    index: i as u32,
                });
            }
        }
        let mut items: Vec<Item> = refs
            .iter()
            .enumerate()
            .map(|(id, r)| {
                let bounds = shapes[r.shape as usize].prim_bounds(r.index);
                Item {
                    bounds,
                    centroid: bounds.center(),
                    id: id as u32,
                }
            })
            .collect();
        let mut nodes = Vec::with_capacity(2 * items.len());
        if !items.is_empty() {
            build_into(&mut items, 0, 1, &mut nodes);
        }
        let prims = items
            .iter()
            .map(|it| {
                let r = refs[it.id as usize];
                match &shapes[r.shape as usize] {
                    Shape::Mesh(m) => Prim::Triangle(m.vertices(r.index)),
                    Shape::Sphere(s) => Prim::Sphere(*s),
                    Shape::Disk(d) => Prim::Disk(*d),
                }
            })
            .collect();
        let refs = items.iter().map(|it| refs[it.id as usize]).collect();
        Self { nodes, prims, refs }
    }

    /// Bounds of everything (empty without primitives).
    pub fn bounds(&self) -> Aabb {
        self.nodes.first().map_or(Aabb::EMPTY, |n| Aabb {
            min: n.min,
            max: n.max,
        })
    }

    /// The shape and primitive of tree-order primitive `i`.
    #[inline]
    pub fn prim_ref(&self, i: u32) -> PrimRef {
        self.refs[i as usize]
    }

    /// Size statistics.
    pub fn stats(&self) -> BvhStats {
        let mut s = BvhStats {
            nodes: self.nodes.len(),
            prims: self.prims.len(),
            bytes: self.nodes.capacity() * size_of::<Node>()
                + self.prims.capacity() * size_of::<Prim>()
                + self.refs.capacity() * size_of::<PrimRef>(),
            ..Default::default()
        };
        if self.nodes.is_empty() {
            return s;
        }
        let mut stack = vec![(0usize, 1usize)];
        while let Some((i, d)) = stack.pop() {
            s.depth = s.depth.max(d);
            let n = &self.nodes[i];
            if n.count() > 0 {
                s.leaves += 1;
            } else {
                stack.push((i + 1, d + 1));
                stack.push((n.offset as usize, d + 1));
            }
        }
        s
    }

    /// Closest primitive hit in `(0, t_max)`: tree-order primitive index and hit.
    pub(crate) fn intersect(&self, ray: &Ray, t_max: f32) -> Option<(u32, PrimHit)> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv_d = ray.d.recip();
        let neg = [inv_d.x < 0.0, inv_d.y < 0.0, inv_d.z < 0.0];
        let wt = WatertightRay::new(ray);
        let mut closest = t_max;
        let mut best = None;
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if box_hit(n, ray.o, inv_d, closest) {
                let count = n.count();
                if count == 0 {
                    // interior: nearer child first
                    let (near, far) = if neg[n.axis()] {
                        (n.offset as usize, node + 1)
                    } else {
                        (node + 1, n.offset as usize)
                    };
                    debug_assert!(sp < STACK);
                    stack[sp] = far as u32;
                    sp += 1;
                    node = near;
                    continue;
                }
                let first = n.offset as usize;
                for i in first..first + count as usize {
                    let hit = match &self.prims[i] {
                        Prim::Triangle([a, b, c]) => wt
                            .intersect(*a, *b, *c, closest)
                            .map(|(t, b)| PrimHit { t, b }),
                        Prim::Sphere(s) => s
                            .intersect(ray, closest)
                            .map(|t| PrimHit { t, b: Vec2::ZERO }),
                        Prim::Disk(d) => d
                            .intersect(ray, closest)
                            .map(|t| PrimHit { t, b: Vec2::ZERO }),
                    };
                    if let Some(h) = hit {
                        closest = h.t;
                        best = Some((i as u32, h));
                    }
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            node = stack[sp] as usize;
        }
        best
    }

    /// True when any primitive is hit in `(0, t_max)`.
    pub(crate) fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let inv_d = ray.d.recip();
        let neg = [inv_d.x < 0.0, inv_d.y < 0.0, inv_d.z < 0.0];
        let wt = WatertightRay::new(ray);
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if box_hit(n, ray.o, inv_d, t_max) {
                let count = n.count();
                if count == 0 {
                    let (near, far) = if neg[n.axis()] {
                        (n.offset as usize, node + 1)
                    } else {
                        (node + 1, n.offset as usize)
                    };
                    stack[sp] = far as u32;
                    sp += 1;
                    node = near;
                    continue;
                }
                let first = n.offset as usize;
                for i in first..first + count as usize {
                    let hit = match &self.prims[i] {
                        Prim::Triangle([a, b, c]) => wt.intersect(*a, *b, *c, t_max).is_some(),
                        Prim::Sphere(s) => s.intersect(ray, t_max).is_some(),
                        Prim::Disk(d) => d.intersect(ray, t_max).is_some(),
                    };
                    if hit {
                        return true;
                    }
                }
            }
            if sp == 0 {
                return false;
            }
            sp -= 1;
            node = stack[sp] as usize;
        }
    }
}

/// Slab test of a node against `[0, t_max]`, far bound widened by `2 gamma(3)`.
#[inline(always)]
fn box_hit(n: &Node, o: Vec3, inv_d: Vec3, t_max: f32) -> bool {
    let t0 = (n.min - o) * inv_d;
    let t1 = (n.max - o) * inv_d;
    let tmin = t0.min(t1);
    let tmax = t0.max(t1);
    let enter = tmin.max_element().max(0.0);
    let exit = tmax.min_element().min(t_max) * (1.0 + 2.0 * gamma(3));
    enter <= exit
}

fn leaf(items: &[Item], first: u32, bounds: Aabb) -> Node {
    Node {
        min: bounds.min,
        offset: first,
        max: bounds.max,
        meta: (items.len() as u32) << 2,
    }
}

/// Builds the subtree over `items` (which start at tree-order position `first`) and
/// appends its nodes to `out`; child indices are relative to `out`'s start.
fn build_into(items: &mut [Item], first: u32, depth: usize, out: &mut Vec<Node>) {
    let mut bounds = Aabb::EMPTY;
    let mut cbounds = Aabb::EMPTY;
    for it in items.iter() {
        bounds = bounds.union(&it.bounds);
        cbounds.grow(it.centroid);
    }
    let n = items.len();
    if n == 1 {
        out.push(leaf(items, first, bounds));
        return;
    }
    let split = if depth < MAX_SAH_DEPTH {
        sah_split(items, &bounds, &cbounds)
    } else {
        None
    };
    let (axis, mid) = match split {
        Some(Split::Leaf) => {
            out.push(leaf(items, first, bounds));
            return;
        }
        Some(Split::At { axis, bin }) => {
            let scale = BINS as f32 / cbounds.extent()[axis];
            let lo = cbounds.min[axis];
            let mid = partition(items, |it| bin_of(it.centroid[axis], lo, scale) < bin);
            (axis, mid)
        }
        None => {
            // median split on the longest centroid axis (degenerate or too deep)
            let axis = cbounds.longest_axis();
            let mid = n / 2;
            items.select_nth_unstable_by(mid, |a, b| {
                a.centroid[axis]
                    .total_cmp(&b.centroid[axis])
                    .then(a.id.cmp(&b.id))
            });
            (axis, mid)
        }
    };
    debug_assert!(mid > 0 && mid < n);
    let me = out.len();
    out.push(Node {
        min: bounds.min,
        offset: 0,
        max: bounds.max,
        meta: axis as u32,
    });
    let (left, right) = items.split_at_mut(mid);
    if n > PARALLEL_THRESHOLD {
        let (lv, rv) = rayon::join(
            || {
                let mut v = Vec::with_capacity(2 * left.len());
                build_into(left, first, depth + 1, &mut v);
                v
            },
            || {
                let mut v = Vec::with_capacity(2 * right.len());
                build_into(right, first + mid as u32, depth + 1, &mut v);
                v
            },
        );
        append_shifted(out, &lv);
        let right_index = out.len();
        append_shifted(out, &rv);
        out[me].offset = right_index as u32;
    } else {
        build_into(left, first, depth + 1, out);
        let right_index = out.len();
        build_into(right, first + mid as u32, depth + 1, out);
        out[me].offset = right_index as u32;
    }
}

/// Appends `nodes` (child indices relative to their own start) to `out`, shifting the
/// interior nodes' child indices.
fn append_shifted(out: &mut Vec<Node>, nodes: &[Node]) {
    let shift = out.len() as u32;
    out.extend(nodes.iter().map(|n| {
        let mut n = *n;
        if n.count() == 0 {
            n.offset += shift;
        }
        n
    }));
}

enum Split {
    Leaf,
    At { axis: usize, bin: usize },
}

#[inline]
fn bin_of(c: f32, lo: f32, scale: f32) -> usize {
    (((c - lo) * scale) as usize).min(BINS - 1)
}

/// The cheapest SAH split, `Leaf` when a leaf is cheaper, `None` when the centroids
/// coincide (no axis has extent).
fn sah_split(items: &[Item], bounds: &Aabb, cbounds: &Aabb) -> Option<Split> {
    let n = items.len();
    let ext = cbounds.extent();
    let area = bounds.area().max(f32::MIN_POSITIVE);
    let mut best: Option<(f32, usize, usize)> = None;
    for axis in 0..3 {
        if ext[axis].is_nan() || ext[axis] <= 0.0 {
            continue;
        }
        let scale = BINS as f32 / ext[axis];
        let lo = cbounds.min[axis];
        let mut counts = [0u32; BINS];
        let mut boxes = [Aabb::EMPTY; BINS];
        for it in items {
            let b = bin_of(it.centroid[axis], lo, scale);
            counts[b] += 1;
            boxes[b] = boxes[b].union(&it.bounds);
        }
        // sweep from the right: area and count of bins >= i
        let mut right_area = [0.0f32; BINS];
        let mut right_count = [0u32; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for i in (1..BINS).rev() {
            acc = acc.union(&boxes[i]);
            cnt += counts[i];
            right_area[i] = acc.area();
            right_count[i] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for i in 1..BINS {
            acc = acc.union(&boxes[i - 1]);
            cnt += counts[i - 1];
            if cnt == 0 || right_count[i] == 0 {
                continue;
            }
            let cost =
                1.0 + (acc.area() * cnt as f32 + right_area[i] * right_count[i] as f32) / area;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, i));
            }
        }
    }
    let (cost, axis, bin) = best?;
    if n <= MAX_LEAF && cost >= n as f32 {
        return Some(Split::Leaf);
    }
    Some(Split::At { axis, bin })
}

/// Moves the items satisfying `pred` to the front; returns their count.
fn partition(items: &mut [Item], pred: impl Fn(&Item) -> bool) -> usize {
    let mut i = 0;
    for j in 0..items.len() {
        if pred(&items[j]) {
            items.swap(i, j);
            i += 1;
        }
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::TriangleMesh;
    use crate::sampling::Rng;

    fn random_soup(n: usize, seed: u64) -> Vec<Shape> {
        let mut r = Rng::keyed(&[seed]);
        let mut m = TriangleMesh::default();
        for i in 0..n {
            let c = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 10.0;
            for _ in 0..3 {
                m.positions
                    .push(c + Vec3::new(r.uniform(), r.uniform(), r.uniform()) - 0.5);
            }
            let b = 3 * i as u32;
            m.indices.push([b, b + 1, b + 2]);
        }
        vec![
            Shape::Mesh(m),
            Shape::Sphere(Sphere {
                center: Vec3::splat(5.0),
                radius: 1.5,
            }),
            Shape::Disk(Disk {
                center: Vec3::new(5.0, 0.0, 5.0),
                normal: Vec3::Y,
                radius: 3.0,
            }),
        ]
    }

    /// Brute-force closest hit over all primitives.
    fn brute(shapes: &[Shape], ray: &Ray, t_max: f32) -> Option<(PrimRef, f32)> {
        let wt = WatertightRay::new(ray);
        let mut best: Option<(PrimRef, f32)> = None;
        for (s, shape) in shapes.iter().enumerate() {
            for i in 0..shape.prim_count() as u32 {
                let t = match shape {
                    Shape::Mesh(m) => {
                        let [a, b, c] = m.vertices(i);
                        wt.intersect(a, b, c, t_max).map(|h| h.0)
                    }
                    Shape::Sphere(sp) => sp.intersect(ray, t_max),
                    Shape::Disk(d) => d.intersect(ray, t_max),
                };
                if let Some(t) = t
                    && best.is_none_or(|(_, bt)| t < bt)
                {
                    best = Some((
                        PrimRef {
                            shape: s as u32,
                            index: i,
                        },
                        t,
                    ));
                }
            }
        }
        best
    }

    #[test]
    fn matches_brute_force() {
        for n in [1, 7, 300, 5000] {
            let shapes = random_soup(n, n as u64);
            let bvh = Bvh::build(&shapes);
            assert_eq!(bvh.stats().prims, n + 2);
            let mut r = Rng::keyed(&[99, n as u64]);
            for _ in 0..2000 {
                let o = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 14.0 - 2.0;
                let d = crate::sampling::uniform_sphere(r.uniform2());
                let ray = Ray::new(o, d);
                let t_max = if r.uniform() < 0.5 {
                    f32::INFINITY
                } else {
                    5.0
                };
                let got = bvh
                    .intersect(&ray, t_max)
                    .map(|(i, h)| (bvh.prim_ref(i), h.t));
                let want = brute(&shapes, &ray, t_max);
                match (got, want) {
                    (None, None) => {}
                    (Some((gr, gt)), Some((wr, wtt))) => {
                        assert!(gt == wtt, "t {gt} vs {wtt}");
                        assert_eq!(gr, wr);
                    }
                    _ => panic!("bvh {got:?} vs brute {want:?}"),
                }
                assert_eq!(bvh.occluded(&ray, t_max), want.is_some());
            }
        }
    }

    #[test]
    fn build_is_thread_independent() {
        let shapes = random_soup(20_000, 5);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| Bvh::build(&shapes));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| Bvh::build(&shapes));
        assert_eq!(one.refs, two.refs);
        assert_eq!(one.nodes.len(), two.nodes.len());
        for (a, b) in one.nodes.iter().zip(&two.nodes) {
            assert_eq!(
                (a.min, a.max, a.offset, a.meta),
                (b.min, b.max, b.offset, b.meta)
            );
        }
    }
}
