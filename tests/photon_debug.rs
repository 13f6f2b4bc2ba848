mod photon_common;
use hashbeam::integrator::photon::PhotonOptions;
use photon_common::{passes, scene};
#[test]
fn debug_power() {
    let json = r#"{
        "camera": {"position": [0.2, -0.3, 0.5], "look_at": [0, 0.1, 0], "fov": 40, "resolution": [16, 16], "medium": "m"},
        "render": {"max_depth": 100000},
        "media": [{"name": "m", "type": "homogeneous", "sigma_s": [0.5, 1, 2]}],
        "shapes": [{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1],
                     "emission": [0.5, 1, 1.5], "two_sided": true,
                     "material": {"type": "diffuse", "albedo": 0}, "interior": "m"}]
    }"#;
    let s = scene(json);
    eprintln!(
        "light media {:?} lights {} power {:?}",
        s.light_media,
        s.lights.len(),
        s.lights[0].power()
    );
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 100_000;
    passes(&s, &opts, 1, 1, |_, _, maps| {
        for m in &maps.maps {
            let mut sum = [0.0f64; 3];
            for p in &m.power {
                for c in 0..3 {
                    sum[c] += p.to_array()[c] as f64;
                }
            }
            let inside = m
                .position
                .iter()
                .filter(|p| p.abs().max_element() <= 1.0)
                .count();
            eprintln!(
                "{:?}: {} photons ({} inside), power {:?}",
                m.key,
                m.len(),
                inside,
                sum
            );
        }
    });
    eprintln!(
        "expected sigma_s 4 pi Le V = {:?}",
        [0.5 * 0.5, 1.0 * 1.0, 2.0 * 1.5].map(|x: f64| x * 4.0 * std::f64::consts::PI * 8.0)
    );
}
#[test]
fn debug_sides() {
    use hashbeam::math::{Ray, Vec2};
    use hashbeam::sampling::Rng;
    let json = r#"{
        "camera": {"position": [0.2, -0.3, 0.5], "look_at": [0, 0.1, 0], "fov": 40, "resolution": [16, 16], "medium": "m"},
        "media": [{"name": "m", "type": "homogeneous", "sigma_s": [0.5, 1, 2]}],
        "shapes": [{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1],
                     "emission": [0.5, 1, 1.5], "two_sided": true,
                     "material": {"type": "diffuse", "albedo": 0}, "interior": "m"}]
    }"#;
    let s = scene(json);
    let mut rng = Rng::keyed(&[1]);
    for _ in 0..6 {
        let e = s.lights[0]
            .sample_emission(s.geometry.shapes(), rng.uniform2(), rng.uniform2())
            .unwrap();
        let back = s.intersect(&Ray::new(e.ray.o, -e.ray.d), f32::INFINITY);
        let fwd = s.intersect(&e.ray, f32::INFINITY);
        eprintln!(
            "o {:?} d {:?} n {:?} back {:?} fwd {:?}",
            e.ray.o,
            e.ray.d,
            e.n,
            back.map(|h| (h.t, h.ng)),
            fwd.map(|h| (h.t, h.ng))
        );
        let _ = Vec2::ZERO;
    }
}
