//! Unit tests of the multi-level hash tables: the SIMD and scalar paths agree on whole
//! structures, every parameter (level ratio, cell factor, radius classes, the block
//! rules, median or Morton blocks, a crowded hash table, segments by the block tree or
//! by the levels' walks) and the far-origin scan are exact against the brute-force
//! oracle, and degenerate input stays bounded.

use super::*;
use crate::datasets::Dataset;
use crate::index::blocks::W;
use crate::index::{BruteForce, CrossingHit, NoCount, QueryCounts};
use crate::sampling::{Rng, uniform_sphere};

type Seg = (Vec3, Vec3, f32, f32);

fn queries(s: &[Sphere], n: usize, seed: u64) -> (Vec<Vec3>, Vec<Seg>) {
    let mut r = Rng::keyed(&[seed, 17]);
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for x in s {
        lo = lo.min(x.center);
        hi = hi.max(x.center);
    }
    let ext = (hi - lo).max_element().max(1e-3);
    let pad = Vec3::splat(0.2 * ext);
    let pt = |r: &mut Rng| {
        lo - pad + (hi - lo + 2.0 * pad) * Vec3::new(r.uniform(), r.uniform(), r.uniform())
    };
    let mut pts = Vec::new();
    let mut segs = Vec::new();
    for i in 0..n {
        let p = if i % 2 == 0 && !s.is_empty() {
            let sp = s[r.below(s.len() as u32) as usize];
            sp.center + uniform_sphere(r.uniform2()) * sp.radius * r.uniform()
        } else {
            pt(&mut r)
        };
        pts.push(p);
        let d = uniform_sphere(r.uniform2()) * (0.5 + r.uniform());
        let len = ext * [0.03, 0.3, 2.0][i % 3];
        segs.push((p, d, -0.1 * len, len));
    }
    (pts, segs)
}

fn sorted(mut v: Vec<CrossingHit>) -> Vec<CrossingHit> {
    v.sort_by_key(|h| h.index);
    v
}

/// Exact against brute force, no duplicates, and SIMD == scalar (same hits, same order).
fn check(ht: &HashTree, s: &[Sphere], n: usize, seed: u64, what: &str) {
    let bf = BruteForce::build(s, &BuildOptions::default()).unwrap();
    let (pts, segs) = queries(s, n, seed);
    for &p in &pts {
        let mut a = Vec::new();
        let mut b = Vec::new();
        ht.covering_with::<true, _, _>(p, &mut NoCount, |i| a.push(i));
        ht.covering_with::<false, _, _>(p, &mut NoCount, |i| b.push(i));
        assert_eq!(a, b, "{what}: SIMD and scalar points differ at {p:?}");
        a.sort_unstable();
        assert_eq!(a, bf.covering_vec(p), "{what}: point {p:?}");
    }
    for &(o, d, t0, t1) in &segs {
        let mut a = Vec::new();
        let mut b = Vec::new();
        ht.crossing_with::<true, _, _>(o, d, t0, t1, &mut NoCount, |h| a.push(h));
        ht.crossing_with::<false, _, _>(o, d, t0, t1, &mut NoCount, |h| b.push(h));
        assert_eq!(a, b, "{what}: SIMD and scalar segments differ: {o:?} {d:?}");
        let want = bf.crossing_vec(o, d, t0, t1);
        assert_eq!(
            sorted(a),
            want,
            "{what}: segment {o:?} + t {d:?}, t in [{t0}, {t1}]"
        );
    }
}

/// The parameters with segments answered by the levels' walks instead of the block tree.
fn levels_only(p: &HashTreeParams) -> HashTreeParams {
    HashTreeParams {
        tree_cells: f64::INFINITY,
        ..*p
    }
}

#[test]
fn simd_and_scalar_agree_and_are_exact_on_datasets() {
    for d in Dataset::ALL {
        let s = d.generate(20_000, 21);
        let p = HashTreeParams::default();
        for (p, what) in [(p, "tree"), (levels_only(&p), "levels")] {
            let ht = HashTree::build_with(&s, &BuildOptions::default(), &p).unwrap();
            check(&ht, &s, 1500, 1, &format!("{} ({what})", d.name()));
        }
    }
}

#[test]
fn every_parameter_is_exact() {
    let s = Dataset::Clustered.generate(30_000, 5);
    let variants: Vec<(&str, BuildOptions, HashTreeParams)> = vec![
        // many close levels
        (
            "ratio-1.1",
            BuildOptions::default(),
            HashTreeParams {
                level_ratio: 1.1,
                sparse_refs: 0.0,
                ..Default::default()
            },
        ),
        // the same, sparse levels joined (cells of the joined levels estimated)
        (
            "ratio-1.1-joined",
            BuildOptions::default(),
            HashTreeParams {
                level_ratio: 1.1,
                ..Default::default()
            },
        ),
        // few far levels (blocks far below their cell size)
        (
            "ratio-8",
            BuildOptions::default(),
            HashTreeParams {
                level_ratio: 8.0,
                ..Default::default()
            },
        ),
        // coarse cells, crowded buckets
        (
            "factor-5",
            BuildOptions {
                table_load: 1.25,
                ..Default::default()
            },
            HashTreeParams {
                cell_factor: 5.0,
                ..Default::default()
            },
        ),
        // the radius rule alone ends blocks (no run rule)
        (
            "radius-rule-only",
            BuildOptions::default(),
            HashTreeParams {
                run_spread: 0.0,
                ..Default::default()
            },
        ),
        // wide runs: blocks spread far past their radii
        (
            "run-16",
            BuildOptions::default(),
            HashTreeParams {
                run_spread: 16.0,
                ..Default::default()
            },
        ),
        // blocks as runs of the Morton order (the rule before median blocks)
        (
            "morton-blocks",
            BuildOptions::default(),
            HashTreeParams {
                median_blocks: false,
                ..Default::default()
            },
        ),
        // every level kept, however sparse
        (
            "no-sparse-joins",
            BuildOptions::default(),
            HashTreeParams {
                sparse_refs: 0.0,
                ..Default::default()
            },
        ),
        // every level joins the coarsest one
        (
            "one-level",
            BuildOptions::default(),
            HashTreeParams {
                sparse_refs: 1e9,
                sparse_cap: f64::INFINITY,
                ..Default::default()
            },
        ),
        // no radius classes: blocks mix radii
        (
            "no-classes",
            BuildOptions::default(),
            HashTreeParams {
                radius_classes: false,
                ..Default::default()
            },
        ),
        // segments longer than 3 finest cells by the tree, the others by the levels
        (
            "tree-3",
            BuildOptions::default(),
            HashTreeParams {
                tree_cells: 3.0,
                ..Default::default()
            },
        ),
    ];
    for (name, o, p) in variants {
        let ht = HashTree::build_with(&s, &o, &p).unwrap();
        if name == "ratio-1.1" {
            assert!(ht.levels.len() > 5, "{name}: {} levels", ht.levels.len());
        }
        if name == "one-level" {
            assert_eq!(ht.levels.len(), 1, "{name}");
        }
        check(&ht, &s, 700, 2, name);
        if p.tree_cells.is_finite() {
            let ht = HashTree::build_with(&s, &o, &levels_only(&p)).unwrap();
            check(&ht, &s, 700, 2, &format!("{name} (levels)"));
        }
    }
}

/// Sparse spheres (radius a fifth of the spacing, as camera points in a thin medium are):
/// blocks stay full and the memory within budget, where ending blocks by the radius
/// alone made singleton blocks, 0.15 lane occupancy and 658 bytes per sphere on a
/// reverse-mode volume map.
#[test]
fn sparse_spheres_fill_their_blocks() {
    let n = 20_000;
    let mut rng = Rng::from_seed(11, 0);
    let spacing = 1.0 / (n as f32).cbrt();
    let s: Vec<Sphere> = (0..n)
        .map(|_| {
            let c = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
            Sphere::new(c, 0.2 * spacing * (1.0 + rng.uniform()))
        })
        .collect();
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    let occupancy = n as f64 / (8 * ht.blocks.blocks.len()) as f64;
    assert!(occupancy > 0.8, "lane occupancy {occupancy:.2}");
    let per_sphere = ht.stats().bytes as f64 / n as f64;
    assert!(per_sphere < 64.0, "{per_sphere:.1} bytes per sphere");
    check(&ht, &s, 700, 4, "sparse");
}

/// Sparse spheres of several radius classes (camera points of a reverse-mode volume map
/// are so: farther apart than their radii, radii growing with the distance) spread over
/// several levels; the default build joins the sparse ones into coarser levels (every
/// segment walks each level), and the result is exact. On a dense set (clustered, 10^6
/// spheres) no level is sparse: the levels are those of a build without joins.
#[test]
fn sparse_levels_join_coarser_ones() {
    let n = 20_000;
    let mut rng = Rng::from_seed(12, 0);
    let spacing = 1.0 / (n as f32).cbrt();
    let s: Vec<Sphere> = (0..n)
        .map(|_| {
            let c = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
            // radii over three radius classes, a fifth to two thirds of the spacing
            Sphere::new(c, spacing * (0.2 + 0.47 * rng.uniform().powi(2)))
        })
        .collect();
    let off = HashTreeParams {
        sparse_refs: 0.0,
        ..Default::default()
    };
    let o = BuildOptions::default();
    let kept = HashTree::build_with(&s, &o, &off).unwrap();
    let joined = HashTree::build(&s, &o).unwrap();
    assert!(kept.levels.len() >= 2, "{} levels", kept.levels.len());
    assert!(
        joined.levels.len() < kept.levels.len(),
        "{} levels joined, {} kept",
        joined.levels.len(),
        kept.levels.len()
    );
    // the blocks are the same, only their levels differ
    assert_eq!(joined.blocks.blocks.len(), kept.blocks.blocks.len());
    check(&joined, &s, 700, 5, "sparse joined");
    let dense = Dataset::Clustered.generate(1_000_000, 1);
    let a = HashTree::build_with(&dense, &o, &off).unwrap();
    let b = HashTree::build(&dense, &o).unwrap();
    assert_eq!(a.levels, b.levels);
}

/// Each block's lane count and the extent of its centres along each axis.
fn block_spans(ht: &HashTree) -> Vec<(usize, [f32; 3])> {
    let b = &ht.blocks;
    (0..b.blocks.len())
        .map(|k| {
            let lanes: Vec<usize> = (0..W).filter(|&l| b.index[k * W + l] != u32::MAX).collect();
            let blk = &b.blocks[k];
            let span = |v: &[f32; W]| {
                let (lo, hi) = lanes
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &l| {
                        (lo.min(v[l]), hi.max(v[l]))
                    });
                hi - lo
            };
            (lanes.len(), [span(&blk.cx), span(&blk.cy), span(&blk.cz)])
        })
        .collect()
}

/// Median blocks on an 8 x 8 x 8 lattice (spacing 1, radii 0.6) are its 64 cubes of
/// 2 x 2 x 2 centres (every block full, its centres one spacing apart along each axis),
/// and exact.
#[test]
fn median_blocks_on_a_lattice_are_its_cubes() {
    let s: Vec<Sphere> = (0..512)
        .map(|i| {
            let c = Vec3::new((i % 8) as f32, (i / 8 % 8) as f32, (i / 64) as f32);
            Sphere::new(c, 0.6)
        })
        .collect();
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    check(&ht, &s, 300, 5, "lattice");
    let spans = block_spans(&ht);
    assert_eq!(spans.len(), 64);
    assert!(
        spans.iter().all(|&(n, e)| n == W && e == [1.0; 3]),
        "{spans:?}"
    );
}

/// On 20 000 uniform random spheres (one radius class), median blocks are full (one
/// partial block at most) and more compact than runs of the Morton order: the mean of
/// their centres' largest extent is smaller (printed). The point query's tests per hit
/// follow (README, "The hashtree": 7.1 against 9.7 on uniform 1e6).
#[test]
fn median_blocks_are_full_and_more_compact_than_morton_runs() {
    let s = Dataset::Uniform.generate(20_000, 6);
    let stats = |p: &HashTreeParams| {
        let ht = HashTree::build_with(&s, &BuildOptions::default(), p).unwrap();
        let spans = block_spans(&ht);
        let partial = spans.iter().filter(|b| b.0 < W).count();
        let mean = spans
            .iter()
            .map(|b| b.1.iter().fold(0.0f32, |m, &e| m.max(e)) as f64)
            .sum::<f64>()
            / spans.len() as f64;
        (partial, mean)
    };
    let (median_partial, median_mean) = stats(&HashTreeParams::default());
    let (morton_partial, morton_mean) = stats(&HashTreeParams {
        median_blocks: false,
        ..Default::default()
    });
    eprintln!(
        "mean block extent: median {median_mean:.5} ({median_partial} partial), \
         Morton runs {morton_mean:.5} ({morton_partial} partial)"
    );
    assert!(median_partial <= 1, "{median_partial} partial blocks");
    assert!(median_mean < morton_mean, "{median_mean} >= {morton_mean}");
}

#[test]
fn far_origins_use_the_exact_scan() {
    let s = Dataset::Uniform.generate(4000, 3);
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    let bf = BruteForce::build(&s, &BuildOptions::default()).unwrap();
    let mut r = Rng::keyed(&[8]);
    for i in 0..600 {
        let target = Vec3::new(r.uniform(), r.uniform(), r.uniform());
        let d = uniform_sphere(r.uniform2());
        let far = [10.0f32, 1e3, 1e5][i % 3];
        let o = target - d * far;
        assert_eq!(
            sorted(ht.crossing_vec(o, d, 0.0, 2.0 * far)),
            bf.crossing_vec(o, d, 0.0, 2.0 * far),
            "origin {far} away"
        );
    }
}

#[test]
fn huge_and_tiny_radii() {
    let mut r = Rng::keyed(&[9]);
    let mut s: Vec<Sphere> = (0..3000)
        .map(|_| {
            let e = -6.0 + 9.0 * r.uniform();
            Sphere::new(
                Vec3::new(r.uniform(), r.uniform(), r.uniform()),
                10f32.powf(e),
            )
        })
        .collect();
    s.push(Sphere::new(Vec3::splat(0.5), 1e3));
    s.push(Sphere::new(Vec3::splat(0.5), 0.0));
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    check(&ht, &s, 600, 4, "radii 1e-6..1e3");
}

#[test]
fn degenerate_input_is_bounded() {
    // a million equal centres: one leaf, one cell, O(n) memory
    let s = vec![Sphere::new(Vec3::new(0.3, -2.0, 7.0), 0.01); 1_000_000];
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    assert_eq!(ht.levels.len(), 1);
    assert!(
        ht.stats().bytes < 64 * s.len(),
        "{} bytes",
        ht.stats().bytes
    );
    let mut n = 0;
    ht.covering(Vec3::new(0.3, -2.0, 7.0), |_| n += 1);
    assert_eq!(n, s.len());
    n = 0;
    ht.crossing(Vec3::new(0.0, -2.0, 7.0), Vec3::X, 0.0, 1.0, |_| n += 1);
    assert_eq!(n, s.len());
    // planes and lines with the largest depth
    let mut r = Rng::keyed(&[10]);
    let plane: Vec<Sphere> = (0..20_000)
        .map(|_| Sphere::new(Vec3::new(r.uniform(), r.uniform(), 0.5), 0.01 * r.uniform()))
        .collect();
    let line: Vec<Sphere> = (0..20_000)
        .map(|_| Sphere::new(Vec3::new(r.uniform(), 0.5, 0.5), 0.01 * r.uniform()))
        .collect();
    for (name, s) in [("plane", plane), ("line", line)] {
        let o = BuildOptions {
            max_leaf: 1,
            max_depth: 1000,
            ..Default::default()
        };
        let ht = HashTree::build(&s, &o).unwrap();
        assert!(ht.levels.len() <= 63);
        assert!(
            ht.stats().bytes < 4096 * s.len(),
            "{name}: {} bytes",
            ht.stats().bytes
        );
        check(&ht, &s, 400, 5, name);
    }
    // empty and single sphere
    let e = HashTree::build(&[], &BuildOptions::default()).unwrap();
    assert!(e.covering_vec(Vec3::ZERO).is_empty());
    assert!(e.crossing_vec(Vec3::ZERO, Vec3::X, 0.0, 1.0).is_empty());
    let one = [Sphere::new(Vec3::ONE, 0.5)];
    let ht = HashTree::build(&one, &BuildOptions::default()).unwrap();
    check(&ht, &one, 200, 6, "one");
}

#[test]
fn garbage_queries_do_not_panic() {
    let s = Dataset::Clustered.generate(5000, 1);
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    let bf = BruteForce::build(&s, &BuildOptions::default()).unwrap();
    let vals = [
        0.0f32,
        -0.0,
        1e-30,
        -1e-30,
        1e-20,
        0.5,
        -3.0,
        1e20,
        -1e30,
        f32::MAX,
        f32::MIN_POSITIVE,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
    ];
    let mut r = Rng::keyed(&[12]);
    for _ in 0..3000 {
        let mut v = || vals[r.below(vals.len() as u32) as usize];
        let o = Vec3::new(v(), v(), v());
        let d = Vec3::new(v(), v(), v());
        let (a, b) = (v(), v());
        // compare bit patterns: degenerate directions can make the canonical test itself
        // produce NaN distances (the same NaN for every structure)
        let bits = |v: Vec<CrossingHit>| -> Vec<(u32, u32, u32)> {
            v.iter()
                .map(|h| (h.index, h.t_proj.to_bits(), h.dist_sq.to_bits()))
                .collect()
        };
        let got = bits(sorted(ht.crossing_vec(o, d, a, b)));
        assert_eq!(
            got,
            bits(bf.crossing_vec(o, d, a, b)),
            "{o:?} {d:?} [{a}, {b}]"
        );
        assert_eq!(ht.covering_vec(o), bf.covering_vec(o));
    }
}

#[test]
fn options_are_checked() {
    let s = Dataset::Uniform.generate(100, 1);
    let bad = [
        BuildOptions {
            table_load: f32::NAN,
            ..Default::default()
        },
        BuildOptions {
            table_load: -1.0,
            ..Default::default()
        },
        BuildOptions {
            table_load: 0.0,
            ..Default::default()
        },
        BuildOptions {
            table_load: 100.0,
            ..Default::default()
        },
    ];
    for o in bad {
        assert!(HashTree::build(&s, &o).is_err(), "{o:?}");
    }
    for p in [
        HashTreeParams {
            level_ratio: 1.0,
            ..Default::default()
        },
        HashTreeParams {
            level_ratio: f64::NAN,
            ..Default::default()
        },
        HashTreeParams {
            cell_factor: 0.5,
            ..Default::default()
        },
        HashTreeParams {
            sparse_refs: f64::NAN,
            ..Default::default()
        },
        HashTreeParams {
            sparse_refs: -1.0,
            ..Default::default()
        },
        HashTreeParams {
            sparse_cap: 0.0,
            ..Default::default()
        },
        HashTreeParams {
            sparse_cap: f64::NAN,
            ..Default::default()
        },
        HashTreeParams {
            tree_cells: -1.0,
            ..Default::default()
        },
        HashTreeParams {
            tree_cells: f64::NAN,
            ..Default::default()
        },
    ] {
        assert!(HashTree::build_with(&s, &BuildOptions::default(), &p).is_err());
    }
}

#[test]
fn same_structure_for_any_thread_count() {
    let s = Dataset::Clustered.generate(80_000, 3);
    let (pts, segs) = queries(&s, 300, 7);
    let run = |k| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .unwrap()
            .install(|| {
                let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
                let mut out = Vec::new();
                for &p in &pts {
                    ht.covering(p, |i| out.push(i));
                }
                for &(o, d, a, b) in &segs {
                    ht.crossing(o, d, a, b, |h| out.push(h.index));
                }
                (
                    ht.slots,
                    ht.chunks,
                    ht.levels,
                    ht.tree.nodes,
                    ht.tree.first,
                    ht.stats.bytes,
                    out,
                )
            })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn counters_count() {
    let s = Dataset::Uniform.generate(20_000, 2);
    let ht = HashTree::build(&s, &BuildOptions::default()).unwrap();
    let mut c = QueryCounts::default();
    let mut n = 0u64;
    ht.covering_counted(s[3].center, &mut c, |_| n += 1);
    assert_eq!(c.hits, n);
    assert!(c.visited >= 1 && c.tested >= c.hits && n >= 1);
    let mut c = QueryCounts::default();
    let mut n = 0u64;
    ht.crossing_counted(s[3].center, Vec3::X, -0.2, 0.2, &mut c, |_| n += 1);
    assert_eq!(c.hits, n);
    assert!(c.tested >= c.hits && n >= 1);
    let st = ht.stats();
    assert!(st.bytes > 0 && st.spheres == s.len() && !st.details.is_empty());
}

/// Segments shorter than a cell take the byte filter ([`query`]'s `Pieces`) on every
/// level at least as coarse as their sphere's: lengths 0.05 to 0.6 radii (a cell is at
/// least a diameter: at most 19 of its 64 quanta) from points in and around the spheres,
/// in random, axis-parallel and in-plane directions (zero components: the parallel
/// slabs of the filter's clip), from the entry (`t_min = 0`) or around the origin; and
/// 2 to 8 radii for cells that switch to the slab test; by the levels' walks, and the
/// same segments by the block tree. Exact against brute force, SIMD = scalar.
#[test]
fn short_and_axis_parallel_segments_are_exact() {
    let axes = [
        Vec3::X,
        -Vec3::X,
        Vec3::Y,
        -Vec3::Y,
        Vec3::Z,
        -Vec3::Z,
        Vec3::new(1.0, 1.0, 0.0),
        Vec3::new(0.0, -1.0, 2.0),
        Vec3::new(-3.0, 0.0, 1.0),
    ];
    for (d, tree) in Dataset::ALL.iter().flat_map(|d| [(d, true), (d, false)]) {
        let s = d.generate(20_000, 8);
        let mut p = HashTreeParams::default();
        if !tree {
            p = levels_only(&p);
        }
        let ht = HashTree::build_with(&s, &BuildOptions::default(), &p).unwrap();
        let bf = BruteForce::build(&s, &BuildOptions::default()).unwrap();
        let mut r = Rng::keyed(&[8, 23]);
        let mut hits = 0;
        for i in 0..3000 {
            let sp = s[r.below(s.len() as u32) as usize];
            let o = sp.center + uniform_sphere(r.uniform2()) * sp.radius * 2.0 * r.uniform();
            let dir = if i % 2 == 0 {
                axes[r.below(axes.len() as u32) as usize]
            } else {
                uniform_sphere(r.uniform2())
            };
            let len = sp.radius * [0.05, 0.3, 0.6, 0.6, 2.0, 8.0][i % 6];
            let t0 = if i % 3 == 0 { 0.0 } else { -0.5 * len };
            let mut a = Vec::new();
            let mut b = Vec::new();
            ht.crossing_with::<true, _, _>(o, dir, t0, len, &mut NoCount, |h| a.push(h));
            ht.crossing_with::<false, _, _>(o, dir, t0, len, &mut NoCount, |h| b.push(h));
            assert_eq!(a, b, "{}: SIMD and scalar differ: {o:?} {dir:?}", d.name());
            hits += a.len();
            assert_eq!(
                sorted(a),
                bf.crossing_vec(o, dir, t0, len),
                "{}: segment {o:?} + t {dir:?}, t in [{t0}, {len}]",
                d.name()
            );
        }
        // most segments start inside or next to a sphere: the check is not vacuous
        assert!(hits > 3000, "{}: {hits} hits", d.name());
    }
}
