//! Building the tree of hash tables (see the parent module's docs for the design).

use super::{Bucket, EMPTY, Group, HAS_SUB, HashTree, HashTreeParams, RefBlock, SUB, SUBS, Table};
use crate::index::blocks::{Blocks, W};
use crate::index::kdtree::{Node, check_options, f32_down, f32_up};
use crate::index::split::{Grid, NONE, SplitNode, SplitTree};
use crate::index::{BuildOptions, IndexError, IndexStats, Sphere, vec_bytes};
use rayon::prelude::*;
use std::time::Instant;

/// Largest number of levels one table spans (local keys must fit 31 bits).
const MAX_TABLE_LEVELS: u32 = 31;

/// Candidates above this count are processed in parallel.
const PAR_MIN: usize = 2048;

/// Fibonacci hash of a local key into `bits` bits.
#[inline(always)]
pub(crate) fn hash(key: u32, bits: u32) -> u32 {
    if bits == 0 {
        0
    } else {
        key.wrapping_mul(0x9E37_79B1) >> (32 - bits)
    }
}

struct Ctx<'a> {
    grid: &'a Grid,
    nodes: &'a [SplitNode],
    /// Spheres in tree order.
    sph: &'a [Sphere],
    /// Quantised group bounds.
    /// Group bounds.
    groups: &'a [Node],
    group_q: &'a [[u64; 6]],
    params: HashTreeParams,
    max_leaf: usize,
    depth_bound: u32,
    load: f64,
}

/// A group (by id) whose bounds overlap a table's region.
type Cand = u32;

/// A table under construction, with its sub-tables.
/// A stored cell during the build: references `start .. start + count` (relative to the
/// table) or the sub-table `sub` (an index into `subs`).
#[derive(Clone, Copy)]
struct Entry {
    start: u32,
    count: u32,
    sub: u32,
}

struct TableBuild {
    table: Table,
    buckets: Vec<Bucket>,
    /// `start` relative to this table's references (after the big list); `sub` is the
    /// index into `subs`.
    entries: Vec<Entry>,
    /// `(group, flags)`: the big list, then the cells in entry order.
    refs: Vec<(u32, u8)>,
    subs: Vec<TableBuild>,
}

/// What one candidate contributes to a table.
#[derive(Default)]
struct Acc {
    /// `(key << 32 | group, flags)`.
    refs: Vec<(u64, u8)>,
    /// `(sub-table index, group)`: handed down to a sub-table.
    pushes: Vec<(u32, u32)>,
    /// The big groups.
    bigs: Vec<u32>,
}

impl Acc {
    fn merge(mut self, mut o: Acc) -> Acc {
        self.refs.append(&mut o.refs);
        self.pushes.append(&mut o.pushes);
        self.bigs.append(&mut o.bigs);
        self
    }
}

/// Geometry of one table's grid.
#[derive(Clone, Copy)]
struct Frame {
    shift: [u32; 3],
    base: [u64; 3],
    dims_m1: [u32; 3],
    key_shift: [u32; 3],
}

impl Frame {
    #[inline(always)]
    fn local(&self, a: usize, level_coord: u64) -> u32 {
        if level_coord <= self.base[a] {
            0
        } else {
            (level_coord - self.base[a]).min(self.dims_m1[a] as u64) as u32
        }
    }

    #[inline(always)]
    fn key(&self, c: [u32; 3]) -> u32 {
        c[0] << self.key_shift[0] | c[1] << self.key_shift[1] | c[2] << self.key_shift[2]
    }
}

pub(super) fn build(
    spheres: &[Sphere],
    opts: &BuildOptions,
    params: &HashTreeParams,
) -> Result<HashTree, IndexError> {
    crate::index::validate(spheres)?;
    check_options(opts)?;
    if !(opts.table_load.is_finite() && opts.table_load > 0.0) {
        return Err(IndexError::Option {
            option: "table_load",
            expected: "a finite number > 0",
            found: opts.table_load.to_string(),
        });
    }
    if opts.table_depth > MAX_TABLE_LEVELS {
        return Err(IndexError::Option {
            option: "table_depth",
            expected: "0 (automatic) or 1..=31 levels",
            found: opts.table_depth.to_string(),
        });
    }
    if params.big_cells == 0 {
        return Err(IndexError::Option {
            option: "big_cells",
            expected: "at least 1",
            found: "0".into(),
        });
    }
    if spheres.len() > i32::MAX as usize {
        return Err(IndexError::TooMany {
            count: spheres.len(),
            max: i32::MAX as usize,
        });
    }
    let t0 = Instant::now();
    let leaf = opts
        .max_leaf
        .saturating_mul(params.leaf_factor.max(1) as usize);
    let tree = SplitTree::build(spheres, leaf, opts.max_depth);
    let g = &tree.grid;
    let sph: Vec<Sphere> = tree
        .order
        .par_iter()
        .map(|&i| spheres[i as usize])
        .collect();
    let made = make_groups(spheres, &tree);
    let groups = made.bounds;
    let group_q: Vec<[u64; 6]> = groups.par_iter().map(|nd| quant_bounds(g, nd)).collect();
    let depth_bound = if opts.table_depth == 0 {
        params.auto_table_depth.clamp(1, MAX_TABLE_LEVELS)
    } else {
        opts.table_depth
    };
    let ctx = Ctx {
        grid: g,
        nodes: &tree.nodes,
        sph: &sph,
        groups: &groups,
        group_q: &group_q,
        params: *params,
        max_leaf: leaf,
        depth_bound,
        load: (opts.table_load as f64).max(1.0),
    };

    let n = spheres.len();
    let mut ht = HashTree {
        grid: g.clone(),
        tables: Vec::new(),
        buckets: Vec::new(),
        refs: Vec::new(),
        groups: Vec::new(),
        bounds: Vec::new(),
        group_q: Vec::new(),
        blocks: Blocks::default(),
        clip_lo: [0.0; 3],
        clip_hi: [0.0; 3],
        empty: n == 0,
        pending_cap: params.pending.min(64),
        stats: IndexStats::default(),
    };
    if n > 0 {
        let (lo, hi) = union_bounds(&groups, None);
        ht.clip_lo = lo;
        ht.clip_hi = hi;
        let cands: Vec<Cand> = (0..groups.len() as u32).collect();
        let root = build_table(&ctx, 0, 0, cands);
        flatten(root, &mut ht, &groups);
        ht.blocks = Blocks::gather(spheres, &made.order, &made.block_starts);
        ht.tables.shrink_to_fit();
        ht.buckets.shrink_to_fit();
        ht.refs.shrink_to_fit();
    }
    ht.groups = made.groups;
    ht.bounds = groups;
    ht.group_q = group_q;
    ht.stats = stats(&ht, &tree, n, depth_bound);
    ht.stats.build_time = t0.elapsed();
    Ok(ht)
}

/// Union of the bounds of `groups` (or of the listed ones), in `f64`.
fn union_bounds(groups: &[Node], list: Option<&[u32]>) -> ([f64; 3], [f64; 3]) {
    let one = |nd: &Node| (nd.min.map(|x| x as f64), nd.max.map(|x| x as f64));
    let join = |a: ([f64; 3], [f64; 3]), b: ([f64; 3], [f64; 3])| {
        (
            std::array::from_fn(|k| a.0[k].min(b.0[k])),
            std::array::from_fn(|k| a.1[k].max(b.1[k])),
        )
    };
    let empty = || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    match list {
        None => groups.par_iter().map(one).reduce(empty, join),
        Some(l) if l.len() >= PAR_MIN => l
            .par_iter()
            .map(|&i| one(&groups[i as usize]))
            .reduce(empty, join),
        Some(l) => l
            .iter()
            .map(|&i| one(&groups[i as usize]))
            .fold(empty(), join),
    }
}

/// The groups and their sphere blocks.
struct Made {
    /// Input indices in block order (blocks are `order[block_starts[b]..block_starts[b + 1]]`).
    order: Vec<u32>,
    block_starts: Vec<u32>,
    groups: Vec<Group>,
    /// Union bounds of each group (`a` = first block, `b` = spheres).
    bounds: Vec<Node>,
}

/// Splits `ids` (one radius class of a leaf, at `base` in the leaf's order) into blocks of
/// at most 8 spatially close spheres: recursive splits along the longest axis of the
/// centres, the first part a multiple of 8, so that every block but the last is full.
/// Appends the blocks' `(start, len)`.
fn split_blocks(spheres: &[Sphere], ids: &mut [u32], base: usize, out: &mut Vec<(usize, usize)>) {
    if ids.len() <= W {
        out.push((base, ids.len()));
        return;
    }
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in ids.iter() {
        let c = spheres[i as usize].center;
        for a in 0..3 {
            lo[a] = lo[a].min(c[a]);
            hi[a] = hi[a].max(c[a]);
        }
    }
    let mut axis = 0;
    for a in 1..3 {
        if hi[a] - lo[a] > hi[axis] - lo[axis] {
            axis = a;
        }
    }
    let k = W * ids.len().div_ceil(2 * W);
    if hi[axis] > lo[axis] {
        ids.select_nth_unstable_by(k, |&a, &b| {
            spheres[a as usize].center[axis]
                .total_cmp(&spheres[b as usize].center[axis])
                .then(a.cmp(&b))
        });
    }
    let (l, r) = ids.split_at_mut(k);
    split_blocks(spheres, l, base, out);
    split_blocks(spheres, r, base + k, out);
}

/// Box of a sub-group (`f64`, before rounding to `f32`).
type SubBox = ([f64; 3], [f64; 3]);

/// One leaf's spheres in block order, its blocks `(start, len)` and its groups (first
/// block, sub-boxes, spheres), all relative to the leaf.
type LeafGroups = (
    Vec<u32>,
    Vec<(usize, usize)>,
    Vec<(usize, Vec<SubBox>, u32)>,
);

/// Splits every kd leaf into groups: its spheres sorted by radius form *radius classes*
/// (a new class starts where a radius exceeds twice the class's first radius plus the
/// leaf's centre spread, so one large sphere does not inflate the bounds of its small
/// neighbours); each class is split into blocks of at most 8 spatially close spheres
/// ([`split_blocks`]), and every [`SUBS`] consecutive blocks of a class form a group.
/// Bounds are ball bounds (radius inflated and margin added, rounded outward to `f32`).
fn make_groups(spheres: &[Sphere], tree: &SplitTree) -> Made {
    let g = &tree.grid;
    let mut leaves: Vec<&SplitNode> = tree
        .nodes
        .iter()
        .filter(|nd| nd.is_leaf() && nd.count > 0)
        .collect();
    leaves.sort_unstable_by_key(|nd| nd.start);
    // per leaf: ids in block order, blocks (start, len) relative to the leaf, groups
    // (first block relative to the leaf, blocks, sub-box bounds)
    let per_leaf: Vec<LeafGroups> = leaves
        .par_iter()
        .map(|nd| {
            let mut ids: Vec<u32> =
                tree.order[nd.start as usize..(nd.start + nd.count) as usize].to_vec();
            ids.sort_unstable_by(|&a, &b| {
                spheres[a as usize]
                    .radius
                    .total_cmp(&spheres[b as usize].radius)
                    .then(a.cmp(&b))
            });
            let mut clo = [f32::INFINITY; 3];
            let mut chi = [f32::NEG_INFINITY; 3];
            for &i in &ids {
                let c = spheres[i as usize].center;
                for a in 0..3 {
                    clo[a] = clo[a].min(c[a]);
                    chi[a] = chi[a].max(c[a]);
                }
            }
            let spread = (0..3).map(|a| chi[a] - clo[a]).fold(0.0f32, f32::max);
            let mut blocks = Vec::new();
            let mut groups = Vec::new();
            let mut k = 0usize;
            while k < ids.len() {
                let r0 = spheres[ids[k] as usize].radius;
                let mut e = k + 1;
                while e < ids.len() && spheres[ids[e] as usize].radius <= 2.0 * r0 + spread {
                    e += 1;
                }
                let first = blocks.len();
                split_blocks(spheres, &mut ids[k..e], k, &mut blocks);
                for c in (first..blocks.len()).step_by(SUBS) {
                    let end = (c + SUBS).min(blocks.len());
                    let mut subs = Vec::with_capacity(end - c);
                    let mut count = 0u32;
                    for &(bs, bl) in &blocks[c..end] {
                        let mut lo = [f64::INFINITY; 3];
                        let mut hi = [f64::NEG_INFINITY; 3];
                        for &i in &ids[bs..bs + bl] {
                            let s = spheres[i as usize];
                            let (bl, bh) = g.ball_box(s.center, s.radius);
                            for a in 0..3 {
                                lo[a] = lo[a].min(bl[a]);
                                hi[a] = hi[a].max(bh[a]);
                            }
                        }
                        subs.push((lo, hi));
                        count += bl as u32;
                    }
                    groups.push((c, subs, count));
                }
                k = e;
            }
            (ids, blocks, groups)
        })
        .collect();
    let mut made = Made {
        order: Vec::with_capacity(spheres.len()),
        block_starts: Vec::new(),
        groups: Vec::new(),
        bounds: Vec::new(),
    };
    for (ids, blocks, groups) in per_leaf {
        let id0 = made.order.len();
        let b0 = made.block_starts.len();
        made.order.extend_from_slice(&ids);
        made.block_starts
            .extend(blocks.iter().map(|&(s, _)| (id0 + s) as u32));
        for (c, subs, count) in groups {
            let mut grp = Group {
                lo: [[f32::INFINITY; SUBS]; 3],
                hi: [[f32::NEG_INFINITY; SUBS]; 3],
                block: (b0 + c) as u32,
                nblocks: subs.len() as u32,
                count,
            };
            let mut lo = [f32::INFINITY; 3];
            let mut hi = [f32::NEG_INFINITY; 3];
            for (j, (sl, sh)) in subs.iter().enumerate() {
                for a in 0..3 {
                    grp.lo[a][j] = f32_down(sl[a]);
                    grp.hi[a][j] = f32_up(sh[a]);
                    lo[a] = lo[a].min(grp.lo[a][j]);
                    hi[a] = hi[a].max(grp.hi[a][j]);
                }
            }
            made.groups.push(grp);
            made.bounds.push(Node {
                min: lo,
                a: grp.block,
                max: hi,
                b: count,
            });
        }
    }
    made.block_starts.push(made.order.len() as u32);
    made
}

/// Finest quantised coordinates of a group's bounds (`[lo; 3]`, `[hi; 3]`).
fn quant_bounds(g: &Grid, nd: &Node) -> [u64; 6] {
    let mut q = [0u64; 6];
    for a in 0..3 {
        q[a] = g.quant(a, nd.min[a] as f64);
        q[3 + a] = g.quant(a, nd.max[a] as f64);
    }
    q
}

/// Cell range of a group's bounds on a table's grid, in global level coordinates.
#[inline(always)]
pub(crate) fn group_range(q: &[u64; 6], shift: [u32; 3]) -> ([u64; 3], [u64; 3]) {
    (
        std::array::from_fn(|a| q[a] >> shift[a]),
        std::array::from_fn(|a| q[3 + a] >> shift[a]),
    )
}

/// Per-level leaf statistics of the sub-tree under `root`.
fn subtree_hist(ctx: &Ctx, root: usize) -> (Vec<u64>, Vec<u64>, Vec<i64>, u32) {
    let levels = ctx.grid.depth as usize + 2;
    let mut leaves = vec![0u64; levels];
    let mut spheres = vec![0u64; levels];
    let mut cross = vec![0i64; levels + 1];
    let mut deepest = 0u32;
    let mut stack = vec![root];
    while let Some(m) = stack.pop() {
        let nd = ctx.nodes[m];
        if nd.is_leaf() {
            leaves[nd.level as usize] += 1;
            spheres[nd.level as usize] += nd.count as u64;
            deepest = deepest.max(nd.level as u32);
        } else {
            // the node is one internal cell on levels chain..=level
            cross[nd.chain as usize] += 1;
            cross[nd.level as usize + 1] -= 1;
            stack.push(nd.child as usize);
            stack.push(nd.child as usize + 1);
        }
    }
    (leaves, spheres, cross, deepest)
}

/// The table level of the sub-tree under the internal node `root` (see the module docs:
/// maximal filling by terminal leaves within the depth bound).
fn choose_level(ctx: &Ctx, root: usize) -> u32 {
    let nd = ctx.nodes[root];
    let core = nd.level as u32;
    let (leaves, spheres, cross, deepest) = subtree_hist(ctx, root);
    let hi = (core + ctx.depth_bound)
        .min(core + MAX_TABLE_LEVELS)
        .min(deepest.max(core + 1));
    let lo = core + 1;
    if ctx.params.fixed_levels > 0 {
        return (core + ctx.params.fixed_levels).clamp(lo, hi.max(lo));
    }
    let mut best = lo;
    let mut best_fill = -1.0f64;
    let mut crossing = 0i64;
    for &c in &cross[..=core as usize] {
        crossing += c;
    }
    for l in lo..=hi.max(lo) {
        crossing += cross[l as usize];
        let mut resolved = 0u64;
        let mut cells = crossing.max(0) as f64;
        for d in 0..=l as usize {
            resolved += spheres[d];
            cells += leaves[d] as f64 * ((l as usize - d) as f64).exp2();
        }
        let fill = resolved as f64 / cells.max(1.0);
        if fill > best_fill {
            best_fill = fill;
            best = l;
        }
    }
    best
}

fn build_table(ctx: &Ctx, root: usize, nesting: u32, cands: Vec<Cand>) -> TableBuild {
    let g = ctx.grid;
    let nd = ctx.nodes[root];
    let core_level = nd.level as u32;
    let level = if nd.is_leaf() {
        core_level
    } else {
        choose_level(ctx, root)
    };
    // the core: the cell of the root node on its own level
    let c0 = ctx.sph[nd.start as usize].center;
    let mut frame = Frame {
        shift: [0; 3],
        base: [0; 3],
        dims_m1: [0; 3],
        key_shift: [0; 3],
    };
    let mut ks = 0;
    for a in 0..3 {
        let core = g.quant(a, c0[a] as f64) >> g.shift(a, core_level);
        let extra = g.splits[level as usize][a] - g.splits[core_level as usize][a];
        frame.shift[a] = g.shift(a, level);
        frame.base[a] = core << extra;
        frame.dims_m1[a] = (1u32 << extra) - 1;
        frame.key_shift[a] = ks;
        ks += extra;
    }

    // sub-table cells: internal nodes whose chain crosses the level
    let mut subs_found: Vec<(u32, usize)> = Vec::new();
    if !nd.is_leaf() {
        let mut stack = vec![nd.child as usize, nd.child as usize + 1];
        while let Some(m) = stack.pop() {
            let mn = ctx.nodes[m];
            if mn.is_leaf() {
                continue;
            }
            if mn.level as u32 >= level {
                if (mn.count as u64) <= ctx.params.absorb as u64 * ctx.max_leaf as u64 {
                    // small enough to stay in its cell
                    continue;
                }
                let c = ctx.sph[mn.start as usize].center;
                let cell = std::array::from_fn(|a| {
                    frame.local(a, g.quant(a, c[a] as f64) >> frame.shift[a])
                });
                subs_found.push((frame.key(cell), m));
            } else {
                stack.push(mn.child as usize);
                stack.push(mn.child as usize + 1);
            }
        }
        subs_found.sort_unstable();
    }
    let sub_keys: Vec<u32> = subs_found.iter().map(|s| s.0).collect();

    // the big-list threshold: `big_cells`, lowered until the references fit the budget
    let cell_count = |gi: u32| -> f64 {
        let (glo, ghi) = group_range(&ctx.group_q[gi as usize], frame.shift);
        (0..3).map(|a| (ghi[a] - glo[a] + 1) as f64).product()
    };
    let mut big_cells = ctx.params.big_cells as f64;
    let budget = ctx.params.budget as f64 * cands.len() as f64;
    let mut counts: Vec<f64> = if cands.len() >= PAR_MIN {
        cands.par_iter().map(|&p| cell_count(p)).collect()
    } else {
        cands.iter().map(|&p| cell_count(p)).collect()
    };
    let total: f64 = counts.iter().filter(|&&c| c <= big_cells).sum();
    if total > budget {
        counts.sort_unstable_by(|a, b| a.total_cmp(b));
        let mut acc = 0.0;
        big_cells = 0.0;
        for &c in &counts {
            if acc + c > budget {
                break;
            }
            acc += c;
            big_cells = c;
        }
        // keep at least the spheres of one cell
        big_cells = big_cells.max(1.0);
    }
    drop(counts);
    let (clip_lo, clip_hi) = union_bounds(ctx.groups, Some(&cands));
    // references, hand-downs and big spheres of every candidate
    let process = |mut acc: Acc, &pos: &Cand| -> Acc {
        let (glo, ghi) = group_range(&ctx.group_q[pos as usize], frame.shift);
        let mut lo = [0u32; 3];
        let mut hi = [0u32; 3];
        let mut cells = 1.0f64;
        for a in 0..3 {
            cells *= (ghi[a] - glo[a] + 1) as f64;
            lo[a] = frame.local(a, glo[a]);
            hi[a] = frame.local(a, ghi[a]);
        }
        if cells > big_cells {
            acc.bigs.push(pos);
            return acc;
        }
        let cells_in_range = || {
            (lo[2]..=hi[2]).flat_map(move |z| {
                (lo[1]..=hi[1]).flat_map(move |y| (lo[0]..=hi[0]).map(move |x| [x, y, z]))
            })
        };
        let is_sub = |key: u32| -> Option<usize> {
            if sub_keys.is_empty() {
                None
            } else {
                sub_keys.binary_search(&key).ok()
            }
        };
        let has_sub =
            !sub_keys.is_empty() && cells_in_range().any(|c| is_sub(frame.key(c)).is_some());
        for c in cells_in_range() {
            let key = frame.key(c);
            if let Some(k) = is_sub(key) {
                // a case-2 cell: the sub-table references the group
                acc.pushes.push((k as u32, pos));
                continue;
            }
            // face bits: the neighbour is in the range and is a cell of this table
            let mut flags = if has_sub { HAS_SUB } else { 0 };
            for a in 0..3 {
                if c[a] > lo[a] {
                    let mut n = c;
                    n[a] -= 1;
                    if is_sub(frame.key(n)).is_none() {
                        flags |= 1 << (2 * a);
                    }
                }
                if c[a] < hi[a] {
                    let mut n = c;
                    n[a] += 1;
                    if is_sub(frame.key(n)).is_none() {
                        flags |= 1 << (2 * a + 1);
                    }
                }
            }
            acc.refs.push(((key as u64) << 32 | pos as u64, flags));
        }
        acc
    };
    let acc = if cands.len() >= PAR_MIN {
        cands
            .par_iter()
            .fold(Acc::default, process)
            .reduce(Acc::default, Acc::merge)
    } else {
        cands.iter().fold(Acc::default(), process)
    };
    drop(cands);
    let Acc {
        mut refs,
        mut pushes,
        mut bigs,
    } = acc;
    if refs.len() >= PAR_MIN {
        refs.par_sort_unstable_by_key(|r| r.0);
    } else {
        refs.sort_unstable_by_key(|r| r.0);
    }
    bigs.sort_unstable();
    pushes.par_sort_unstable();

    // the table's references: big list, then cells in key order
    let big_count = bigs.len() as u32;
    let mut out_refs: Vec<(u32, u8)> = Vec::with_capacity(bigs.len() + refs.len());
    out_refs.extend(bigs.iter().map(|&p| (p, 0x3f)));
    let mut entries: Vec<Entry> = Vec::new();
    let mut keys: Vec<u32> = Vec::new();
    let mut i = 0;
    let mut si = 0;
    while i < refs.len() || si < sub_keys.len() {
        let rk = refs.get(i).map(|r| (r.0 >> 32) as u32).unwrap_or(u32::MAX);
        let sk = sub_keys.get(si).copied().unwrap_or(u32::MAX);
        let key = rk.min(sk);
        let start = out_refs.len() as u32;
        while i < refs.len() && (refs[i].0 >> 32) as u32 == key {
            out_refs.push((refs[i].0 as u32, refs[i].1));
            i += 1;
        }
        let sub = if sk == key {
            si += 1;
            (si - 1) as u32
        } else {
            NONE
        };
        entries.push(Entry {
            start,
            count: out_refs.len() as u32 - start,
            sub,
        });
        keys.push(key);
    }
    drop(refs);

    // the hash table: buckets of 8, Fibonacci hashing, linear probing by bucket
    let slots = ((entries.len() as f64 * ctx.load).ceil() as usize).max(entries.len() + 1);
    let nb = slots.div_ceil(8).next_power_of_two();
    let bits = nb.trailing_zeros();
    let mut buckets = vec![
        Bucket {
            keys: [EMPTY; 8],
            vals: [0; 8],
        };
        nb
    ];
    // slots hold the entry index for now; `flatten` turns them into cells
    for (e, &key) in keys.iter().enumerate() {
        let mut b = hash(key, bits) as usize;
        loop {
            if let Some(slot) = buckets[b].keys.iter().position(|&k| k == EMPTY) {
                buckets[b].keys[slot] = key;
                buckets[b].vals[slot] = e as u32;
                break;
            }
            b = (b + 1) & (nb - 1);
        }
    }

    // sub-tables, in key order, in parallel
    let mut lists: Vec<Vec<Cand>> = vec![Vec::new(); subs_found.len()];
    for (k, pos) in pushes {
        lists[k as usize].push(pos);
    }
    let subs: Vec<TableBuild> = lists
        .into_par_iter()
        .zip(subs_found.par_iter())
        .map(|(list, &(_, m))| build_table(ctx, m, nesting + 1, list))
        .collect();

    let width = std::array::from_fn(|a| g.width(a, level));
    TableBuild {
        table: Table {
            shift: frame.shift,
            base: frame.base,
            dims_m1: frame.dims_m1,
            key_shift: frame.key_shift,
            width,
            clip_lo,
            clip_hi,
            bucket_start: 0,
            bucket_bits: bits,
            big_start: 0,
            big_count,
            level,
            core_level,
            nesting,
        },
        buckets,
        entries,
        refs: out_refs,
        subs,
    }
}

/// An unused reference lane (never tested: the lane masks exclude it).
const EMPTY_REF: RefBlock = RefBlock {
    flags: [0x3f; 8],
    count: 0,
    _pad: [0; 5],
    group: [0; 8],
    lo: [[f32::INFINITY; 8]; 3],
    hi: [[f32::NEG_INFINITY; 8]; 3],
};

/// Appends the references `refs` (group, flags) as whole blocks; returns the first block.
fn push_refs(out: &mut Vec<RefBlock>, refs: &[(u32, u8)], groups: &[Node]) -> u32 {
    let first = out.len();
    for chunk in refs.chunks(W) {
        let mut rb = EMPTY_REF;
        for (k, &(gi, f)) in chunk.iter().enumerate() {
            let nd = &groups[gi as usize];
            rb.flags[k] = f;
            rb.group[k] = gi;
            for a in 0..3 {
                rb.lo[a][k] = nd.min[a];
                rb.hi[a][k] = nd.max[a];
            }
        }
        out.push(rb);
    }
    if let Some(rb) = out.get_mut(first) {
        rb.count = refs.len() as u32;
    }
    first as u32
}

/// Appends a table and its sub-tables (pre-order ids); returns the table's id.
fn flatten(tb: TableBuild, ht: &mut HashTree, groups: &[Node]) -> u32 {
    let id = ht.tables.len() as u32;
    ht.tables.push(tb.table);
    let child_ids: Vec<u32> = tb
        .subs
        .into_iter()
        .map(|s| flatten(s, ht, groups))
        .collect();
    let big = ht.tables[id as usize].big_count as usize;
    let big_start = push_refs(&mut ht.refs, &tb.refs[..big], groups);
    let first: Vec<u32> = tb
        .entries
        .iter()
        .map(|e| {
            if e.sub == NONE {
                let r = e.start as usize..(e.start + e.count) as usize;
                push_refs(&mut ht.refs, &tb.refs[r], groups)
            } else {
                SUB | child_ids[e.sub as usize]
            }
        })
        .collect();
    let bucket_off = ht.buckets.len() as u32;
    ht.buckets.extend(tb.buckets.iter().map(|b| {
        let mut b = *b;
        for k in 0..8 {
            if b.keys[k] != EMPTY {
                b.vals[k] = first[b.vals[k] as usize];
            }
        }
        b
    }));
    let t = &mut ht.tables[id as usize];
    t.bucket_start = bucket_off;
    t.big_start = big_start;
    id
}

fn stats(ht: &HashTree, tree: &SplitTree, n: usize, depth_bound: u32) -> IndexStats {
    let cell_refs: u64 = ht
        .buckets
        .iter()
        .flat_map(|b| {
            (0..8)
                .filter(move |&k| b.keys[k] != EMPTY && b.vals[k] & SUB == 0)
                .map(move |k| b.vals[k])
        })
        .map(|v| ht.refs[v as usize].count as u64)
        .sum();
    let big: u64 = ht.tables.iter().map(|t| t.big_count as u64).sum();
    let refs = cell_refs + big;
    let nesting = ht.tables.iter().map(|t| t.nesting).max().unwrap_or(0);
    let mut per_nesting = vec![(0usize, 0usize); nesting as usize + 1];
    for t in &ht.tables {
        per_nesting[t.nesting as usize].0 += 1;
        per_nesting[t.nesting as usize].1 += 1usize << t.bucket_bits;
    }
    let join = |v: Vec<String>| v.join("/");
    let root = ht.tables.first();
    let ref_bytes = vec_bytes(&ht.refs);
    let bytes = ref_bytes
        + vec_bytes(&ht.groups)
        + vec_bytes(&ht.bounds)
        + vec_bytes(&ht.group_q)
        + ht.blocks.bytes()
        + vec_bytes(&ht.tables)
        + vec_bytes(&ht.buckets)
        + vec_bytes(&ht.grid.axis)
        + vec_bytes(&ht.grid.splits);
    let blocks = ht.blocks.blocks.len();
    let details = vec![
        ("tables", ht.tables.len().to_string()),
        ("table nesting", (nesting + 1).to_string()),
        (
            "tables per nesting",
            join(per_nesting.iter().map(|x| x.0.to_string()).collect()),
        ),
        (
            "buckets per nesting",
            join(per_nesting.iter().map(|x| x.1.to_string()).collect()),
        ),
        (
            "root table",
            root.map(|t| format!("core level {} -> level {}", t.core_level, t.level))
                .unwrap_or_default(),
        ),
        ("table depth bound", depth_bound.to_string()),
        (
            "cells",
            ht.buckets
                .iter()
                .map(|b| b.keys.iter().filter(|&&k| k != EMPTY).count())
                .sum::<usize>()
                .to_string(),
        ),
        ("buckets", ht.buckets.len().to_string()),
        ("references", refs.to_string()),
        ("groups", ht.groups.len().to_string()),
        (
            "references per group",
            format!("{:.2}", refs as f64 / ht.groups.len().max(1) as f64),
        ),
        ("big references", big.to_string()),
        ("reference blocks", ht.refs.len().to_string()),
        ("sphere blocks", blocks.to_string()),
        (
            "lane occupancy",
            format!("{:.2}", n as f64 / (blocks * W).max(1) as f64),
        ),
        ("reference bytes", ref_bytes.to_string()),
        (
            "leaves per level",
            tree.leaves_per_level
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(","),
        ),
    ];
    IndexStats {
        spheres: n,
        bytes,
        build_time: Default::default(),
        depth: tree.max_leaf_level(),
        nodes: ht.groups.len(),
        details,
    }
}
