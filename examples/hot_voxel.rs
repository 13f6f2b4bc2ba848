//! The dense-voxel render-time bound of issue 13 (class 4): renders the committed smoke
//! volume (resampled on a 48^3 lattice) with the path tracer, with and without one voxel
//! set to `1e8`, interleaved, and prints the time ratio, which should stay below 3 (the
//! issue's acceptance bound). Before the ray-local majorants and ratio tracking's
//! roulette, the hot voxel made every ray through its majorant cell take about
//! `1e8 * sigma_t * length` tentative collisions.
//!
//! `cargo run --release --example hot_voxel [-- ROUNDS [HOT_VALUE]]`; exits 1 when the
//! median ratio exceeds 3.

use hashbeam::integrator::path::{PathOptions, render};
use hashbeam::integrator::progressive::NoSink;
use hashbeam::math::{Mat4, UVec3};
use hashbeam::medium::{Medium, Phase};
use hashbeam::scene::Scene;
use hashbeam::spectrum::Rgb;
use hashbeam::volume::DensityGrid;
use std::path::Path;
use std::time::Instant;

/// Lattice samples per axis of the resampled field.
const N: u32 = 48;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let rounds: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let hot: f32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1e8);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let smoke = DensityGrid::from_vdb(&root.join("volumes/smoke.vdb"), "density", Mat4::IDENTITY)
        .expect("volumes/smoke.vdb");
    let b = smoke.bounds();
    let (c, r) = (b.center(), b.extent().length() * 0.5);
    let json = format!(
        r#"{{
        "camera": {{"position": [{}, {}, {}], "look_at": [{}, {}, {}], "fov": 40, "resolution": [64, 48]}},
        "render": {{"max_depth": 16}},
        "media": [{{"name": "m", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density",
                    "sigma_a": 5, "sigma_s": 20, "phase": {{"type": "hg", "g": 0.3}}}}],
        "medium": "m",
        "shapes": [{{"type": "quad", "corner": [{}, {}, {}], "edge_u": [{}, 0, 0], "edge_v": [0, {}, 0],
                     "emission": [0.3, 0.3, 0.3]}}],
        "lights": [{{"type": "point", "position": [{}, {}, {}], "intensity": [40, 40, 40]}}]
        }}"#,
        c.x,
        c.y,
        c.z + 3.0 * r,
        c.x,
        c.y,
        c.z,
        c.x - 4.0 * r,
        c.y - 4.0 * r,
        c.z - 2.0 * r,
        8.0 * r,
        8.0 * r,
        c.x + 2.0 * r,
        c.y + 2.0 * r,
        c.z + 1.0 * r,
    );
    let mut scene = Scene::from_json(&json, &root.join("hot_voxel.json")).unwrap_or_else(|e| {
        eprintln!("error: {e}");
        std::process::exit(2)
    });
    let dims = UVec3::splat(N);
    let step = b.extent() / (N - 1) as f32;
    // the hot voxel: the lattice point nearest the densest part of the core
    let hot_ijk = UVec3::new(N / 2, N / 3, N / 2);
    let hot_p = b.min + hot_ijk.as_vec3() * step;
    let field = |hot_value: Option<f32>| {
        let g = DensityGrid::from_fn(b, dims, |p| match hot_value {
            Some(h) if (p - hot_p).abs().max_element() < 0.25 * step.min_element() => h,
            _ => smoke.density(p),
        })
        .unwrap();
        Medium::grid(
            g,
            Rgb::splat(5.0),
            Rgb::splat(20.0),
            Phase::HenyeyGreenstein { g: 0.3 },
        )
        .unwrap()
    };
    let (plain, with_hot) = (field(None), field(Some(hot)));
    println!(
        "smoke resampled on {N}^3, one voxel at {hot} (density max {} without it), \
         64x48 px, 16 spp, path tracer, max_depth 16",
        plain.density().unwrap().max_value()
    );
    assert_eq!(with_hot.density().unwrap().max_value(), hot);
    let mut time = |m: &Medium| {
        scene.media[0] = m.clone();
        let mut opts = PathOptions::new(&scene, 16);
        opts.run.seed = 1;
        opts.run.threads = Some(1);
        let t = Instant::now();
        let (film, _) = render(&scene, &opts, &mut NoSink).unwrap();
        let s = t.elapsed().as_secs_f64();
        let sum: f64 = (0..48)
            .flat_map(|y| (0..64).map(move |x| (x, y)))
            .map(|(x, y)| film.pixel(x, y).average() as f64)
            .sum();
        (s, sum / (64.0 * 48.0))
    };
    let mut ratios = Vec::new();
    for k in 0..rounds {
        let (a, ma) = time(&plain);
        let (h, mh) = time(&with_hot);
        println!(
            "round {k}: without {a:.3} s (mean pixel {ma:.4}), with {h:.3} s (mean pixel {mh:.4}), ratio {:.2}",
            h / a
        );
        ratios.push(h / a);
    }
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    println!("median ratio {median:.2} (bound 3)");
    if median > 3.0 {
        std::process::exit(1);
    }
}
