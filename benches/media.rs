//! Throughput of the media estimators on the committed smoke volume: free-flight sampling
//! (delta tracking), transmittance (ratio tracking), the transmittance track and the exact
//! optical depth, each over a fixed set of rays through the volume; plus the homogeneous
//! medium as a floor. Quote ratios from one run (`cargo bench --bench media`).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use hashbeam::math::{Mat4, Ray, Vec3};
use hashbeam::medium::{Medium, Phase, Transmittance};
use hashbeam::sampling::{Rng, stream, uniform_sphere};
use hashbeam::spectrum::Rgb;
use hashbeam::volume::DensityGrid;
use std::hint::black_box;
use std::path::Path;

const RAYS: usize = 4096;

fn rays(m: &Medium) -> Vec<(Ray, f32)> {
    let b = m.bounds().unwrap();
    let (c, r) = (b.center(), b.extent().length() * 0.5);
    let mut rng = Rng::keyed(&[stream::QUERY, 7]);
    (0..RAYS)
        .map(|_| {
            // from a point on the bounding sphere towards a point near the centre
            let o = c + uniform_sphere(rng.uniform2()) * r;
            let target = c + uniform_sphere(rng.uniform2()) * (0.3 * r * rng.uniform());
            let d = (target - o).normalize();
            (Ray::new(o, d), 2.0 * r)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("volumes/smoke.vdb");
    let grid = DensityGrid::from_vdb(&path, "density", Mat4::IDENTITY).unwrap();
    // about 4 mean free paths across the dense core (voxel size 0.04, density up to 1.25)
    let smoke = Medium::grid(grid, Rgb::splat(5.0), Rgb::splat(20.0), Phase::Isotropic).unwrap();
    let homog = Medium::homogeneous(Rgb::splat(0.5), Rgb::splat(2.0), Phase::Isotropic).unwrap();
    let rs = rays(&smoke);
    let mut g = c.benchmark_group("media");
    g.throughput(Throughput::Elements(RAYS as u64));
    let mut rng = Rng::keyed(&[stream::QUERY, 8]);
    g.bench_function("grid/sample_interaction", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                black_box(smoke.sample_interaction(ray, *t, &mut rng));
            }
        })
    });
    g.bench_function("grid/transmittance", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                black_box(smoke.transmittance(ray, *t, &mut rng));
            }
        })
    });
    let mut track = Transmittance::new();
    g.bench_function("grid/transmittance_track", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                smoke.transmittance_track(ray, *t, &mut rng, &mut track);
                black_box(track.eval(0.5 * t));
            }
        })
    });
    g.bench_function("grid/optical_depth", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                black_box(smoke.optical_depth(ray, 0.0, *t));
            }
        })
    });
    g.bench_function("homogeneous/sample_interaction", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                black_box(homog.sample_interaction(ray, *t, &mut rng));
            }
        })
    });
    g.bench_function("grid/density_lookup", |b| {
        b.iter(|| {
            for (ray, t) in &rs {
                black_box(smoke.sigma_t(ray.at(0.5 * t) + Vec3::splat(0.01)));
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
