//! Photon tallies: per medium, how many light paths' collisions scattered and how many
//! ended absorbed, with their powers, counted by a [`LightVisitor`] on the one light
//! walk ([`crate::integrator::lightpath`]), so that tests can check the photon transport
//! without any density estimate.
//!
//! Counting follows the walk's events:
//! * a **collision** is a real scattering event of the free flight
//!   ([`LightVisitor::scatter`]; its power is the one a volume photon stores, after the
//!   scattering weight `sigma_s / pdf`);
//! * an **absorption** ends the path in the medium ([`LightVisitor::absorb`]): an
//!   `Absorb` event (media without scattering), or a collision after which Russian
//!   roulette ended the path (the walk folds absorption into the scattering weight and
//!   then plays roulette with survival `max_c(beta') / max_c(beta)`: for a grey medium
//!   of albedo `a` that is `a`, exactly analog absorption); its power is the path's power
//!   arriving there;
//! * **scattered** collisions are the collisions the path went on from:
//!   [`MediumTally::scattered`] (a collision the depth limit ended is neither).
//!
//! So in a grey medium, `absorbed.events / paths` is the probability that a photon is
//! absorbed in the medium and `scattered() / paths` the mean number of scattering events
//! per photon. Tallies of one pass are independent of those of another: the spread over
//! passes gives standard errors.
//!
//! ```
//! use hashbeam::integrator::lightpath::LightPaths;
//! use hashbeam::integrator::progressive::Cancel;
//! use hashbeam::integrator::tally::tally_pass;
//! use hashbeam::scene::Scene;
//! // a point light in a purely absorbing medium of sigma_t = 1 (a sphere of radius 1)
//! let scene = Scene::from_json(r#"{
//!     "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
//!     "media": [{"name": "ink", "type": "homogeneous", "sigma_a": 1, "sigma_s": 0}],
//!     "shapes": [{"type": "sphere", "radius": 1, "material": {"type": "null"},
//!                 "interior": "ink"}],
//!     "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 1}]
//! }"#, std::path::Path::new("doc.json")).unwrap();
//! let paths = LightPaths { count: 10_000, seed: 1, max_depth: 64 };
//! let t = tally_pass(&scene, &paths, 1, &Cancel::new()).unwrap();
//! let p = t.media[0].absorbed.events as f64 / t.paths as f64;
//! assert!((p - (1.0 - (-1.0f64).exp())).abs() < 0.03); // 1 - exp(-sigma_t R)
//! ```

use crate::integrator::lightpath::{History, LightPaths, LightVisitor, trace_chunks};
use crate::integrator::progressive::Cancel;
use crate::math::Vec3;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// A number of events and their summed power (RGB, in the units of the photon powers:
/// one pass's powers sum to the scene's emitted power).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Count {
    /// Events.
    pub events: u64,
    /// Summed power.
    pub power: [f64; 3],
}

impl Count {
    fn add(&mut self, power: Rgb) {
        self.events += 1;
        for c in 0..3 {
            self.power[c] += power[c] as f64;
        }
    }

    fn merge(&mut self, o: &Count) {
        self.events += o.events;
        for c in 0..3 {
            self.power[c] += o.power[c];
        }
    }
}

/// The tallies of one medium (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MediumTally {
    /// Real scattering events (power after the scattering weight).
    pub collisions: Count,
    /// Paths that ended absorbed in the medium (power arriving).
    pub absorbed: Count,
    /// Of `absorbed`, the collisions Russian roulette ended.
    pub roulette: u64,
}

impl MediumTally {
    /// Collisions the path went on from: scattering events in the analog sense.
    pub fn scattered(&self) -> u64 {
        self.collisions.events - self.roulette
    }
}

/// The tallies of one pass of light paths.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tally {
    /// Light paths traced (`paths.count`).
    pub paths: u64,
    /// Per medium of the scene.
    pub media: Vec<MediumTally>,
}

struct Visitor {
    media: Vec<MediumTally>,
}

impl LightVisitor for Visitor {
    fn scatter(&mut self, m: u32, _p: Vec3, _dir: Vec3, power: Rgb, _history: History) {
        self.media[m as usize].collisions.add(power);
    }

    fn absorb(&mut self, m: u32, _p: Vec3, beta: Rgb, roulette: bool) {
        let t = &mut self.media[m as usize];
        t.absorbed.add(beta);
        t.roulette += roulette as u64;
    }
}

/// The tallies of the light paths of pass `pass` (1-based; the photons of that pass of
/// the photon integrator with the same seed, count and depth); `None` when `cancel`
/// was set. The same for any thread count.
pub fn tally_pass(scene: &Scene, paths: &LightPaths, pass: u32, cancel: &Cancel) -> Option<Tally> {
    let n = scene.media.len();
    let parts = trace_chunks(scene, paths, pass, false, cancel, || Visitor {
        media: vec![MediumTally::default(); n],
    })?;
    let mut media = vec![MediumTally::default(); n];
    for (v, _) in parts {
        for (t, p) in media.iter_mut().zip(&v.media) {
            t.collisions.merge(&p.collisions);
            t.absorbed.merge(&p.absorbed);
            t.roulette += p.roulette;
        }
    }
    Some(Tally {
        paths: paths.count,
        media,
    })
}
