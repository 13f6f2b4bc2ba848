//! criterion benches of the photon-sphere structures: build, `covering` and `crossing`
//! per structure, dataset and size (Throughput::Elements: spheres for builds, queries
//! for queries), with `kiddo` beside them for builds and point queries.
//!
//! Sizes: 1e4, 1e5 on every benchmark dataset and 1e6 on `uniform` and `clustered`;
//! `brute` only at 1e4. Queries: 1000 photon-like points and 1000 camera segments of a
//! quarter of the extent, in coherent order (see `hashbeam::bench::streams`).
//! Structures this version does not build are left out, and so is `kiddo`'s point query
//! where one batch takes more than 0.25 s (clustered 1e6). Filter as usual:
//! `cargo bench --bench index -- covering/clustered`.

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use hashbeam::bench::SegmentLength;
use hashbeam::bench::kiddo::KiddoPoints;
use hashbeam::bench::streams::QueryStreams;
use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, SphereIndex};
use std::hint::black_box;
use std::time::Duration;

const QUERIES: usize = 1000;

fn sizes(d: Dataset) -> &'static [usize] {
    match d {
        Dataset::Uniform | Dataset::Clustered => &[10_000, 100_000, 1_000_000],
        _ => &[10_000, 100_000],
    }
}

fn index(c: &mut Criterion) {
    let opts = BuildOptions::default();
    for d in Dataset::BENCH {
        for &n in sizes(d) {
            let spheres = d.generate(n, 1);
            let streams = QueryStreams::generate(&spheres, QUERIES, 1);
            let points = &streams.points.coherent;
            let segments = &streams.segments(SegmentLength::Quarter).coherent;
            for kind in IndexKind::ALL {
                if kind == IndexKind::Brute && n > 10_000 {
                    continue;
                }
                // structures not built by this version are left out
                let Ok(ix) = Index::build(kind, &spheres, &opts) else {
                    continue;
                };
                let id = BenchmarkId::new(kind.name(), n);

                let mut g = c.benchmark_group(format!("build/{d}"));
                g.throughput(Throughput::Elements(n as u64));
                g.bench_function(id.clone(), |b| {
                    b.iter_batched(
                        || (),
                        |()| Index::build(kind, black_box(&spheres), &opts),
                        BatchSize::PerIteration,
                    )
                });
                g.finish();

                let mut g = c.benchmark_group(format!("covering/{d}"));
                g.throughput(Throughput::Elements(points.len() as u64));
                g.bench_function(id.clone(), |b| {
                    b.iter(|| {
                        let mut acc = 0u64;
                        for &p in points {
                            ix.covering(p, |i| acc = acc.wrapping_add(i as u64));
                        }
                        black_box(acc)
                    })
                });
                g.finish();

                let mut g = c.benchmark_group(format!("crossing-quarter/{d}"));
                g.throughput(Throughput::Elements(segments.len() as u64));
                g.bench_function(id, |b| {
                    b.iter(|| {
                        let mut acc = 0u64;
                        for s in segments {
                            ix.crossing(s.origin, s.dir, s.t_min, s.t_max, |h| {
                                acc = acc
                                    .wrapping_add(h.index as u64)
                                    .wrapping_add((h.t_proj + h.dist_sq).to_bits() as u64)
                            });
                        }
                        black_box(acc)
                    })
                });
                g.finish();
            }

            // the external peer: kiddo's kd-tree over the centres + radius filter
            let id = BenchmarkId::new("kiddo", n);
            let mut g = c.benchmark_group(format!("build/{d}"));
            g.throughput(Throughput::Elements(n as u64));
            g.bench_function(id.clone(), |b| {
                b.iter_batched(
                    || (),
                    |()| KiddoPoints::build(black_box(&spheres)),
                    BatchSize::PerIteration,
                )
            });
            g.finish();
            let Ok(k) = KiddoPoints::build(&spheres) else {
                continue;
            };
            // kiddo's query at the largest radius is very slow on data with varying radii
            // (clustered 1e6: seconds per batch); such points are left to `hashbeam bench`
            let batch = |k: &KiddoPoints| {
                let mut acc = 0u64;
                for &p in points {
                    k.covering(p, |i| acc = acc.wrapping_add(i as u64));
                }
                black_box(acc)
            };
            let t0 = std::time::Instant::now();
            batch(&k);
            if t0.elapsed() > Duration::from_millis(250) {
                eprintln!(
                    "covering/{d}/kiddo/{n}: skipped (one batch takes {:.2?})",
                    t0.elapsed()
                );
                continue;
            }
            let mut g = c.benchmark_group(format!("covering/{d}"));
            g.throughput(Throughput::Elements(points.len() as u64));
            g.bench_function(id, |b| b.iter(|| batch(&k)));
            g.finish();
        }
    }
}

fn config() -> Criterion {
    // about 1.5 s per benchmark: the whole sweep takes a few minutes
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
}

criterion_group! {
    name = benches;
    config = config();
    targets = index
}
criterion_main!(benches);
