//! Building the tree of hash tables (see the parent module's docs for the design).

use super::{Bucket, EMPTY, Entry, HOME, HashTree, HashTreeParams, Refs, Table};
use crate::index::kdtree::check_options;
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
    params: HashTreeParams,
    depth_bound: u32,
    load: f64,
}

#[derive(Clone, Copy, Debug)]
struct Cand {
    pos: u32,
    intro: bool,
}

/// A table under construction, with its sub-tables.
struct TableBuild {
    table: Table,
    buckets: Vec<Bucket>,
    /// `start` relative to this table's references (after the big list); `sub` is the
    /// index into `subs`.
    entries: Vec<Entry>,
    /// `(tree position, flags)`: the big list, then the cells in entry order.
    refs: Vec<(u32, u8)>,
    subs: Vec<TableBuild>,
}

/// What one candidate contributes to a table.
#[derive(Default)]
struct Acc {
    /// `(key << 32 | class << 31 | pos, flags)`; class 0 = segment+point, 1 = point only.
    refs: Vec<(u64, u8)>,
    /// `(sub-table index, pos, introduced there)`.
    pushes: Vec<(u32, u32, bool)>,
    /// `(class << 32 | pos, flags)`.
    bigs: Vec<(u64, u8)>,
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
    level: u32,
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
    let tree = SplitTree::build(spheres, opts.max_leaf, opts.max_depth);
    let g = &tree.grid;
    let sph: Vec<Sphere> = tree
        .order
        .par_iter()
        .map(|&i| spheres[i as usize])
        .collect();
    let depth_bound = if opts.table_depth == 0 {
        params.auto_table_depth.clamp(1, MAX_TABLE_LEVELS)
    } else {
        opts.table_depth
    };
    let ctx = Ctx {
        grid: g,
        nodes: &tree.nodes,
        sph: &sph,
        params: *params,
        depth_bound,
        load: (opts.table_load as f64).max(1.0),
    };

    let n = spheres.len();
    let mut ht = HashTree {
        grid: g.clone(),
        tables: Vec::new(),
        buckets: Vec::new(),
        entries: Vec::new(),
        refs: Refs::default(),
        clip_lo: [0.0; 3],
        clip_hi: [0.0; 3],
        empty: n == 0,
        stats: IndexStats::default(),
    };
    if n > 0 {
        let (lo, hi) = sph
            .par_iter()
            .map(|s| g.ball_box(s.center, s.radius))
            .reduce(
                || ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]),
                |a, b| {
                    (
                        std::array::from_fn(|k| a.0[k].min(b.0[k])),
                        std::array::from_fn(|k| a.1[k].max(b.1[k])),
                    )
                },
            );
        ht.clip_lo = lo;
        ht.clip_hi = hi;
        let cands: Vec<Cand> = (0..n as u32).map(|pos| Cand { pos, intro: true }).collect();
        let root = build_table(&ctx, 0, 0, cands);
        let mut pos_flags: Vec<(u32, u8)> = Vec::new();
        flatten(root, &mut ht, &mut pos_flags);
        ht.refs = gather_refs(&sph, &tree.order, &pos_flags);
        ht.tables.shrink_to_fit();
        ht.buckets.shrink_to_fit();
        ht.entries.shrink_to_fit();
    }
    ht.stats = stats(&ht, &tree, n, depth_bound);
    ht.stats.build_time = t0.elapsed();
    Ok(ht)
}

/// The columns of the references.
fn gather_refs(sph: &[Sphere], order: &[u32], pos_flags: &[(u32, u8)]) -> Refs {
    let m = pos_flags.len() + 7;
    let col = |f: &(dyn Fn(&Sphere) -> f32 + Sync), pad: f32| {
        let mut v: Vec<f32> = Vec::with_capacity(m);
        pos_flags
            .par_iter()
            .map(|&(p, _)| f(&sph[p as usize]))
            .collect_into_vec(&mut v);
        v.reserve_exact(7);
        v.extend(std::iter::repeat_n(pad, 7));
        v
    };
    let mut index: Vec<u32> = Vec::with_capacity(m);
    pos_flags
        .par_iter()
        .map(|&(p, _)| order[p as usize])
        .collect_into_vec(&mut index);
    index.reserve_exact(7);
    index.extend(std::iter::repeat_n(u32::MAX, 7));
    let mut flags: Vec<u8> = Vec::with_capacity(m);
    pos_flags
        .par_iter()
        .map(|&(_, f)| f)
        .collect_into_vec(&mut flags);
    flags.reserve_exact(7);
    // dummies: every neighbour bit set (never needed by a face entry), not home
    flags.extend(std::iter::repeat_n(0x3f, 7));
    Refs {
        cx: col(&|s| s.center.x, 0.0),
        cy: col(&|s| s.center.y, 0.0),
        cz: col(&|s| s.center.z, 0.0),
        radius_sq: col(&|s| s.radius * s.radius, -1.0),
        index,
        flags,
    }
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
        level,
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

    // references, hand-downs and big spheres of every candidate
    let big_cells = ctx.params.big_cells as f64;
    let process = |mut acc: Acc, cand: &Cand| -> Acc {
        let s = ctx.sph[cand.pos as usize];
        let (blo, bhi) = g.ball_box(s.center, s.radius);
        let mut lo = [0u32; 3];
        let mut hi = [0u32; 3];
        let mut cells = 1.0f64;
        for a in 0..3 {
            let glo = g.quant(a, blo[a]) >> frame.shift[a];
            let ghi = g.quant(a, bhi[a]) >> frame.shift[a];
            cells *= (ghi - glo + 1) as f64;
            lo[a] = frame.local(a, glo);
            hi[a] = frame.local(a, ghi);
        }
        let pos = cand.pos as u64;
        if cand.intro && lo == hi {
            if let Ok(k) = sub_keys.binary_search(&frame.key(lo)) {
                acc.pushes.push((k as u32, cand.pos, true));
                return acc;
            }
        }
        if cells > big_cells {
            if cand.intro {
                acc.bigs.push((pos, HOME));
            } else {
                acc.bigs.push((1 << 32 | pos, 0));
            }
            return acc;
        }
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    let c = [x, y, z];
                    let key = frame.key(c);
                    let flags = if cand.intro {
                        let mut f = 0u8;
                        for a in 0..3 {
                            if c[a] > lo[a] {
                                f |= 1 << (2 * a);
                            }
                            if c[a] < hi[a] {
                                f |= 1 << (2 * a + 1);
                            }
                        }
                        if c == lo {
                            f |= HOME;
                        }
                        f
                    } else {
                        0
                    };
                    let sub = if sub_keys.is_empty() {
                        Err(0)
                    } else {
                        sub_keys.binary_search(&key)
                    };
                    match sub {
                        Ok(k) => {
                            if cand.intro {
                                // pass-through reference for segments
                                acc.refs.push(((key as u64) << 32 | pos, flags));
                            }
                            acc.pushes.push((k as u32, cand.pos, false));
                        }
                        Err(_) => {
                            let class = if cand.intro { 0 } else { 1u64 << 31 };
                            acc.refs.push(((key as u64) << 32 | class | pos, flags));
                        }
                    }
                }
            }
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
    bigs.sort_unstable_by_key(|r| r.0);
    pushes.par_sort_unstable();

    // the table's references: big list, then cells in key order
    let big_seg = bigs.iter().filter(|b| b.0 >> 32 == 0).count() as u32;
    let big_all = bigs.len() as u32;
    let mut out_refs: Vec<(u32, u8)> = Vec::with_capacity(bigs.len() + refs.len());
    out_refs.extend(bigs.iter().map(|&(k, f)| (k as u32, f)));
    let mut entries: Vec<Entry> = Vec::new();
    let mut keys: Vec<u32> = Vec::new();
    let mut i = 0;
    let mut si = 0;
    while i < refs.len() || si < sub_keys.len() {
        let rk = refs.get(i).map(|r| (r.0 >> 32) as u32).unwrap_or(u32::MAX);
        let sk = sub_keys.get(si).copied().unwrap_or(u32::MAX);
        let key = rk.min(sk);
        let start = out_refs.len() as u32;
        let mut n_seg = 0;
        while i < refs.len() && (refs[i].0 >> 32) as u32 == key {
            if refs[i].0 & (1 << 31) == 0 {
                n_seg += 1;
            }
            out_refs.push((refs[i].0 as u32 & 0x7fff_ffff, refs[i].1));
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
            n_seg,
            n_all: out_refs.len() as u32 - start,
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
    for (k, pos, intro) in pushes {
        lists[k as usize].push(Cand { pos, intro });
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
            bucket_start: 0,
            bucket_bits: bits,
            big_start: 0,
            big_seg,
            big_all,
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

/// Appends a table and its sub-tables (pre-order ids); returns the table's id.
fn flatten(tb: TableBuild, ht: &mut HashTree, pos_flags: &mut Vec<(u32, u8)>) -> u32 {
    let id = ht.tables.len() as u32;
    ht.tables.push(tb.table);
    let child_ids: Vec<u32> = tb
        .subs
        .into_iter()
        .map(|s| flatten(s, ht, pos_flags))
        .collect();
    let ref_off = pos_flags.len() as u32;
    pos_flags.extend_from_slice(&tb.refs);
    let entry_off = ht.entries.len() as u32;
    ht.entries.extend(tb.entries.iter().map(|e| Entry {
        start: e.start + ref_off,
        sub: if e.sub == NONE {
            NONE
        } else {
            child_ids[e.sub as usize]
        },
        ..*e
    }));
    let bucket_off = ht.buckets.len() as u32;
    ht.buckets.extend(tb.buckets.iter().map(|b| {
        let mut b = *b;
        for k in 0..8 {
            if b.keys[k] != EMPTY {
                b.vals[k] += entry_off;
            }
        }
        b
    }));
    let t = &mut ht.tables[id as usize];
    t.bucket_start = bucket_off;
    t.big_start = ref_off;
    id
}

fn stats(ht: &HashTree, tree: &SplitTree, n: usize, depth_bound: u32) -> IndexStats {
    let refs = ht.refs.index.len().saturating_sub(7);
    let seg_refs: u64 = ht.entries.iter().map(|e| e.n_seg as u64).sum::<u64>()
        + ht.tables.iter().map(|t| t.big_seg as u64).sum::<u64>();
    let big: u64 = ht.tables.iter().map(|t| t.big_all as u64).sum();
    let nesting = ht.tables.iter().map(|t| t.nesting).max().unwrap_or(0);
    let mut per_nesting = vec![(0usize, 0usize); nesting as usize + 1];
    for t in &ht.tables {
        per_nesting[t.nesting as usize].0 += 1;
    }
    for (ti, t) in ht.tables.iter().enumerate() {
        let next = ht
            .tables
            .get(ti + 1)
            .map(|x| x.bucket_start)
            .unwrap_or(ht.buckets.len() as u32);
        let _ = next;
        per_nesting[t.nesting as usize].1 += 1usize << t.bucket_bits;
    }
    let root = ht.tables.first();
    let bytes = ht.refs.bytes()
        + vec_bytes(&ht.tables)
        + vec_bytes(&ht.buckets)
        + vec_bytes(&ht.entries)
        + vec_bytes(&ht.grid.axis)
        + vec_bytes(&ht.grid.splits);
    let mut details = vec![
        ("tables", ht.tables.len().to_string()),
        ("table nesting", (nesting + 1).to_string()),
        (
            "tables per nesting",
            per_nesting
                .iter()
                .map(|x| x.0.to_string())
                .collect::<Vec<_>>()
                .join("/"),
        ),
        (
            "buckets per nesting",
            per_nesting
                .iter()
                .map(|x| x.1.to_string())
                .collect::<Vec<_>>()
                .join("/"),
        ),
        (
            "root table",
            root.map(|t| format!("core level {} -> level {}", t.core_level, t.level))
                .unwrap_or_default(),
        ),
        ("table depth bound", depth_bound.to_string()),
        ("entries", ht.entries.len().to_string()),
        ("buckets", ht.buckets.len().to_string()),
        ("references", refs.to_string()),
        (
            "references per sphere",
            format!("{:.2}", refs as f64 / n.max(1) as f64),
        ),
        ("segment references", seg_refs.to_string()),
        ("big references", big.to_string()),
        (
            "leaves per level",
            tree.leaves_per_level
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(","),
        ),
    ];
    details.push(("reference bytes", ht.refs.bytes().to_string()));
    IndexStats {
        spheres: n,
        bytes,
        build_time: Default::default(),
        depth: tree.max_leaf_level(),
        nodes: ht.entries.len(),
        details,
    }
}
