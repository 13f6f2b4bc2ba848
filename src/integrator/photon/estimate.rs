//! The camera pass: radiance along a camera ray from the photon maps of one pass.
//!
//! The camera path carries a weight `beta` and its medium, starting in the camera's.
//! * **Medium segment** (up to the next surface, the global medium clipped to the scene
//!   box): one `Medium::transmittance_track` walk gives an unbiased `T^(t)` for every `t`
//!   of the segment (exact in homogeneous media, ratio tracking through the real density
//!   of grids). The beam radiance estimate adds
//!   `beta * sum_p K(d_p^2 / r_p^2) / r_p^2 * phase(-d, -w_p) * T^(t_p) * Phi_p` over the
//!   photons `p` of the medium's volume map reported by `crossing` with `t_p` (the
//!   projection of the centre) inside the segment, both ends checked. With
//!   `SingleScatter::Nee` it also adds single scattering of direct light by next-event
//!   estimation along the segment (equiangular sampling towards point and spot lights;
//!   free-flight sampling and MIS direct lighting for area and directional lights).
//!   An emissive medium adds its emission seen directly, the track's estimate of
//!   `int T sigma_a Le dt` (`Transmittance::emitted`; on gather rays too: next-event
//!   estimation never reaches emissive media, and their photons are stored from the
//!   first event on). Then
//!   `beta *= T^(end)`.
//! * **Area light hit** while the path has only specular (and null) events: its
//!   emission.
//! * **Null surface**: passed, the medium changes.
//! * **Diffuse surface**: direct light by next-event estimation (one light chosen by
//!   power, a shadow ray through null surfaces weighted by the media's transmittance;
//!   for area lights also one BSDF-sampled ray to an emitter, the two combined by the
//!   power heuristic, as in the path tracer), caustics from the
//!   shape's caustic map and indirect light from its global map, both with `covering`:
//!   `sum_p K(|x - x_p|^2 / r_p^2) / r_p^2 * f(wo, -w_p) * Phi_p` over photons whose
//!   surface normal is within [`NORMAL_COS`] of the hit's. With final gathering, the
//!   global map is not used at the first diffuse hit: one BSDF-sampled gather ray
//!   continues the path (emitters it meets are ignored: direct light and caustics are
//!   counted at the first hit) to the next diffuse hit, where caustic and global maps
//!   (which then include direct photons) give the reflected radiance; media along the
//!   gather ray contribute their beam estimates as above.
//! * **Specular surface**: the BSDF is sampled and the path continues.
//! * **Boundary correction** ([`PhotonOptions::boundary_correction`], default on): the
//!   beam kernels are renormalised over the part of their disk on the inner side of the
//!   segment's end planes (the surface the ray left, unless it is a null surface inside
//!   one medium or the camera; the surface it ends on; the global medium's box faces),
//!   photons beyond an end plane dropped; the surface kernels made local-linear over the
//!   part of the disk inside the hit's quad or box face (zeroth moment 1, first moment 0
//!   there: `BoundaryParts::faces_linear`; [`crate::integrator::boundary`]).
//!
//! `max_depth` bounds the surface events of the camera path. Each camera sample uses
//! one buffer for the query hits (reused: no allocation per query once it has grown).
//!
//! **Packets** ([`Estimator::li_batch`], issue 11): the camera pass hands the estimator 8
//! neighbouring samples at a time ([`crate::integrator::progressive::camera_tiles_batched`]);
//! their paths are followed to their first medium segment, those segments are answered
//! by one [`SphereIndex::crossing_packet`] (the kd-tree tests the 8 rays against each
//! node in one 8-lane slab test), and each path goes on alone. The path steps are one
//! code ([`Estimator::li_from`]'s legs and steps), and the beam sum is one function for
//! both query forms, so a sample's radiance is the single query's (bit for bit with the
//! kd-tree, whose packet keeps each ray's hit order; to `f32` rounding with the
//! hashtree).

use super::map::PhotonMap;
use super::{Kernel, PhotonMaps, PhotonOptions, SingleScatter};
use crate::geometry::SurfaceHit;
use crate::index::{CrossingHit, PACKET, PacketRay, SphereIndex};
use crate::integrator::boundary::{BeamCuts, FaceCuts};
pub use crate::integrator::direct::shadow_transmittance;
use crate::integrator::direct::{Vertex, direct_light};
use crate::integrator::kernel::NORMAL_COS;
use crate::integrator::progressive::{CameraSample, CameraWalk, SurfaceStep};
use crate::light::Light;
use crate::material::{Material, TransportMode};
use crate::math::{Aabb, Ray, Vec3};
use crate::medium::{MediumEvent, Phase, Transmittance};
use crate::profile::{Probe, Stage};
use crate::sampling::Rng;
use crate::scene::Scene;
use crate::spectrum::Rgb;
use std::f32::consts::FRAC_PI_2;
use wide::f32x8;

/// Which terms of the camera estimate [`Estimator::li`] sums (all by default): a
/// diagnostic that splits a pixel into its parts, e.g. to see which part a boundary
/// correction changes. Each term is computed either way (the random numbers a sample
/// uses do not depend on it), only not added.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Terms {
    /// The beam estimates of the volume maps (and next-event single scattering).
    pub beam: bool,
    /// The surface estimates of the caustic and global maps.
    pub surface: bool,
    /// Everything else: direct light at surfaces, emitters and the environment seen
    /// directly, volume emission.
    pub rest: bool,
}

impl Terms {
    /// Every term: the estimate as rendered.
    pub const ALL: Terms = Terms {
        beam: true,
        surface: true,
        rest: true,
    };

    /// `x` when `on`, else black.
    #[inline]
    fn keep(on: bool, x: Rgb) -> Rgb {
        if on { x } else { Rgb::BLACK }
    }
}

/// Per-thread buffers of the camera pass.
#[derive(Debug)]
pub struct Scratch {
    hits: Vec<CrossingHit>,
    /// The packet query's hits, one buffer per sample of a batch ([`Estimator::li_batch`]).
    lanes: Vec<Vec<CrossingHit>>,
    /// The rest of [`Estimator::li_batch`]'s per-batch state, kept between batches.
    batch: BatchBuffers,
    covered: Vec<u32>,
    track: Transmittance,
    /// Stage times.
    pub probe: Probe,
}

impl Scratch {
    /// Empty buffers; `profile` enables the probe.
    pub fn new(profile: bool) -> Self {
        Self {
            hits: Vec::new(),
            lanes: Vec::new(),
            batch: BatchBuffers::default(),
            covered: Vec::new(),
            track: Transmittance::new(),
            probe: Probe::new(profile),
        }
    }
}

/// Buffers of [`Estimator::li_batch`]: each sample's path stopped at its first segment
/// (None: the path ended before one), the medium of each segment not yet queried, and
/// the rays of one medium's packets with the samples they belong to.
#[derive(Debug, Default)]
struct BatchBuffers {
    pending: Vec<Option<(CameraPath, Leg)>>,
    media: Vec<Option<u32>>,
    rays: Vec<PacketRay>,
    owner: Vec<usize>,
}

/// A camera path between the steps of [`Estimator::li_from`]: the walk, the radiance
/// gathered so far and the flags of the path's history.
#[derive(Clone, Copy, Debug)]
struct CameraPath {
    walk: CameraWalk,
    l: Rgb,
    /// Only specular (and null) events so far: emitters seen count.
    specular: bool,
    /// The final-gather ray has been taken.
    gathered: bool,
    /// The plane of the surface the walk's ray leaves (None: its start is no boundary).
    from: Option<(Vec3, Vec3)>,
}

impl CameraPath {
    fn new(ray: Ray, medium: Option<u32>) -> Self {
        Self {
            walk: CameraWalk::new(ray, medium),
            l: Rgb::BLACK,
            specular: true,
            gathered: false,
            from: None,
        }
    }
}

/// One leg of a camera path: its ray, the surface it ends on and the medium segment
/// before that surface.
#[derive(Clone, Copy, Debug)]
struct Leg {
    ray: Ray,
    hit: Option<SurfaceHit>,
    seg: Option<Segment>,
}

/// The part of a leg inside medium `m`: `sub` from its start, `[0, len]`, with the
/// kernels' cuts at its ends.
#[derive(Clone, Copy, Debug)]
struct Segment {
    m: u32,
    sub: Ray,
    len: f32,
    cuts: BeamCuts,
}

/// The camera-side estimator over one pass's maps.
pub struct Estimator<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The pass's maps.
    pub maps: &'a PhotonMaps,
    /// Options.
    pub opts: &'a PhotonOptions,
}

impl Estimator<'_> {
    /// Radiance arriving at the camera along `ray` (unit direction), one sample.
    pub fn li(&self, ray: &Ray, rng: &mut Rng, scratch: &mut Scratch) -> Rgb {
        self.li_from(ray, self.scene.camera.medium, rng, scratch)
    }

    /// Radiance arriving at `ray.o` along `-ray.d` for a path that starts in `medium`.
    pub fn li_from(
        &self,
        ray: &Ray,
        medium: Option<u32>,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        let mut path = CameraPath::new(*ray, medium);
        loop {
            let leg = self.leg(&path, scratch);
            if !self.step(&mut path, &leg, None, rng, scratch) {
                break;
            }
        }
        path.l
    }

    /// [`Estimator::li`] for a batch of camera samples (writing each one's radiance into
    /// its [`CameraSample::l`]), with the **primary medium segments** answered together:
    /// each sample's path is followed, exactly as [`Estimator::li`] follows it, up to its
    /// first medium segment whose medium has a volume map; the segments of each medium
    /// are then queried with one [`SphereIndex::crossing_packet`] per [`PACKET`] rays,
    /// and each path continues from there alone, its beam estimate summed over its own
    /// hits (the one beam sum of both query forms). The random numbers of a sample are
    /// drawn in the order of [`Estimator::li`] (the query draws none), and the kd-tree's
    /// packet reports a ray's hits in the order of its single query, so with the kd-tree
    /// each sample's radiance is bit-identical to [`Estimator::li`]'s; the hashtree's
    /// packet reports them in another order, so its sums may differ by `f32` rounding.
    pub fn li_batch(&self, batch: &mut [CameraSample], scratch: &mut Scratch) {
        let medium = self.scene.camera.medium;
        let mut buffers = std::mem::take(&mut scratch.batch);
        let BatchBuffers {
            pending,
            media,
            rays,
            owner,
        } = &mut buffers;
        pending.clear();
        // each sample's path up to its first segment with a volume map (or its end)
        for c in batch.iter_mut() {
            let mut path = CameraPath::new(c.ray, medium);
            let stop = loop {
                let leg = self.leg(&path, scratch);
                if leg
                    .seg
                    .as_ref()
                    .is_some_and(|s| self.maps.volume(s.m).is_some())
                {
                    break Some((path, leg));
                }
                if !self.step(&mut path, &leg, None, &mut c.rng, scratch) {
                    c.l = path.l;
                    break None;
                }
            };
            pending.push(stop);
        }
        // the segments' queries, medium by medium, PACKET rays at a time
        let lanes = &mut scratch.lanes;
        lanes.resize_with(lanes.len().max(batch.len()), Vec::new);
        for hits in lanes.iter_mut() {
            hits.clear();
        }
        // the medium of each pending segment; a query takes it out of the list
        media.clear();
        media.extend(
            pending
                .iter()
                .map(|p| p.as_ref().and_then(|(_, leg)| leg.seg.map(|s| s.m))),
        );
        while let Some(m) = media.iter().find_map(|&m| m) {
            let Some(map) = self.maps.volume(m) else {
                break; // not reached: pending segments have a volume map
            };
            for (k, mk) in media.iter_mut().enumerate() {
                if *mk == Some(m)
                    && let Some((_, Leg { seg: Some(s), .. })) = &pending[k]
                {
                    *mk = None;
                    rays.push(PacketRay::new(s.sub.o, s.sub.d, 0.0, s.len));
                    owner.push(k);
                }
            }
            for (rays, owner) in rays.chunks(PACKET).zip(owner.chunks(PACKET)) {
                let t = scratch.probe.start();
                map.index
                    .crossing_packet(rays, |lane, h| lanes[owner[lane]].push(h));
                scratch
                    .probe
                    .stop_many(Stage::PhotonSearch, t, rays.len() as u64);
            }
            rays.clear();
            owner.clear();
        }
        // each path on its own from its first segment
        for (k, (c, p)) in batch.iter_mut().zip(pending.drain(..)).enumerate() {
            let Some((mut path, leg)) = p else {
                continue;
            };
            let hits = std::mem::take(&mut scratch.lanes[k]);
            let mut go = self.step(&mut path, &leg, Some(&hits), &mut c.rng, scratch);
            scratch.lanes[k] = hits;
            while go {
                let leg = self.leg(&path, scratch);
                go = self.step(&mut path, &leg, None, &mut c.rng, scratch);
            }
            c.l = path.l;
        }
        scratch.batch = buffers;
    }

    /// The next leg of `path`: its ray traced to the first surface, and the medium
    /// segment before it (with the boundary cuts of its ends) when the path is in a
    /// medium.
    fn leg(&self, path: &CameraPath, scratch: &mut Scratch) -> Leg {
        let scene = self.scene;
        let ray = path.walk.ray;
        let hit = scene.intersect_timed(&ray, &mut scratch.probe);
        let seg = path.walk.medium.and_then(|m| {
            let t_hit = hit.map_or(f32::INFINITY, |h| h.t);
            let (t0, t1) = scene.medium_segment(m, &ray, t_hit)?;
            let sub = Ray::new(ray.at(t0), ray.d);
            let len = t1 - t0;
            let parts = self.opts.boundary_parts;
            let cuts = if self.opts.boundary_correction {
                let bounds = &scene.world_bounds;
                let start = if !parts.beam_start {
                    None
                } else if t0 > 0.0 {
                    Some(box_face(bounds, sub.o))
                } else {
                    path.from
                };
                let end = if !parts.beam_end {
                    None
                } else if t1 < t_hit {
                    Some(box_face(bounds, ray.at(t1)))
                } else {
                    hit.filter(|h| bounds_medium(scene, h, ray.d, Some(m)))
                        .map(|h| (h.p, h.ng))
                };
                let cuts = BeamCuts::new(sub.o, sub.d, start, end);
                let cuts = if parts.beam_sides {
                    let reach = self.maps.volume(m).map_or(0.0, |v| v.radius_max);
                    cuts.with_medium_hull(scene, m, reach, len)
                } else {
                    cuts
                };
                cuts.local_linear(parts.beam_linear)
            } else {
                BeamCuts::NONE
            };
            Some(Segment { m, sub, len, cuts })
        });
        Leg { ray, hit, seg }
    }

    /// Follows `path` along `leg`: the medium segment's estimates (the beam estimate
    /// over `hits` when given: the segment's crossing hits, else its own query), then
    /// the surface it ends on. Returns whether the path goes on.
    fn step(
        &self,
        path: &mut CameraPath,
        leg: &Leg,
        hits: Option<&[CrossingHit]>,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> bool {
        let scene = self.scene;
        let opts = self.opts;
        let terms = opts.terms;
        let ray = leg.ray;
        let walk = &mut path.walk;
        let l = &mut path.l;
        if let Some(s) = &leg.seg {
            let beam = self.inscatter_hits(&s.sub, s.m, s.len, &s.cuts, hits, rng, scratch);
            *l += walk.beta * Terms::keep(terms.beam, beam);
            // volume emission seen directly (photons carry only light that
            // scattered at least once)
            *l += walk.beta * Terms::keep(terms.rest, scratch.track.emitted());
            walk.beta *= scratch.track.eval(s.len);
            if walk.beta.is_black() {
                return false;
            }
        }
        let Some(hit) = leg.hit else {
            // the environment seen directly or through specular chains (after a
            // diffuse vertex its light is in the direct estimate and the maps)
            if path.specular
                && let Some((_, env)) = scene.environment()
            {
                *l += walk.beta * Terms::keep(terms.rest, env.le(ray.d));
            }
            return false;
        };
        let wo = -ray.d;
        if path.specular
            && let Some((_, light)) = scene.area_light(&hit)
        {
            *l += walk.beta * Terms::keep(terms.rest, light.radiance(hit.ng, wo));
        }
        let mat = scene.material(&hit);
        let medium = walk.medium;
        path.from = bounds_medium(scene, &hit, ray.d, medium).then_some((hit.p, hit.ng));
        match walk.at_surface(scene, &hit, mat, opts.max_depth) {
            SurfaceStep::Crossed => return true,
            SurfaceStep::End => return false,
            SurfaceStep::Scatter => {}
        }
        let beta = walk.beta;
        if !mat.is_specular() {
            let s = hit.shape;
            let maps = |scratch: &mut Scratch, global: bool| {
                let mut x = self.surface(self.maps.caustic(s), &hit, wo, mat, scratch);
                if global {
                    x += self.surface(self.maps.global(s), &hit, wo, mat, scratch);
                }
                beta * Terms::keep(terms.surface, x)
            };
            if path.gathered {
                *l += maps(scratch, true);
                return false;
            }
            let v = Vertex::Surface {
                hit: &hit,
                mat,
                medium,
            };
            *l += beta * Terms::keep(terms.rest, self.direct(&v, wo, false, rng, scratch));
            *l += maps(scratch, !opts.final_gather);
            if !opts.final_gather {
                return false;
            }
            path.gathered = true;
            path.specular = false;
        }
        walk.sample_bsdf(scene, &hit, mat, rng).is_some()
    }

    /// In-scattered radiance arriving at `ray.o` from the segment `[0, len]` of `ray`
    /// (unit direction) in medium `m`: the beam radiance estimate of `m`'s volume map
    /// weighted by one transmittance track (left in `scratch` for the caller), plus
    /// single scattering by next-event estimation with `SingleScatter::Nee`. This is
    /// what [`Estimator::li`] adds for every medium segment (before its `beta`), here
    /// without boundary correction ([`Estimator::inscatter_cut`] with
    /// [`BeamCuts::NONE`]).
    pub fn inscatter(
        &self,
        ray: &Ray,
        m: u32,
        len: f32,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        self.inscatter_cut(ray, m, len, &BeamCuts::NONE, rng, scratch)
    }

    /// [`Estimator::inscatter`] with the beam estimate's kernels renormalised at the
    /// segment's ends by `cuts` ([`crate::integrator::boundary`]).
    pub fn inscatter_cut(
        &self,
        ray: &Ray,
        m: u32,
        len: f32,
        cuts: &BeamCuts,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        self.inscatter_hits(ray, m, len, cuts, None, rng, scratch)
    }

    /// [`Estimator::inscatter_cut`] with the beam estimate over `hits` (the crossing
    /// hits of the segment, from a packet query) when given, else over its own query.
    #[allow(clippy::too_many_arguments)]
    fn inscatter_hits(
        &self,
        ray: &Ray,
        m: u32,
        len: f32,
        cuts: &BeamCuts,
        hits: Option<&[CrossingHit]>,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        let med = &self.scene.media[m as usize];
        med.transmittance_track(ray, len, rng, &mut scratch.track);
        let mut l = Rgb::BLACK;
        if let Some(map) = self.maps.volume(m) {
            l += match hits {
                Some(hits) => self.beam_sum(map, med.phase(), ray, len, cuts, hits, &scratch.track),
                None => self.beam(map, med.phase(), ray, len, cuts, scratch),
            };
        }
        if self.opts.single_scatter == SingleScatter::Nee {
            l += self.single_scatter(m, ray, len, rng, scratch);
        }
        l
    }

    /// The beam radiance estimate of `map` along `sub` over `[0, len]`, weighted by the
    /// transmittance track in `scratch`, the kernels renormalised by `cuts`.
    fn beam(
        &self,
        map: &PhotonMap,
        phase: Phase,
        sub: &Ray,
        len: f32,
        cuts: &BeamCuts,
        scratch: &mut Scratch,
    ) -> Rgb {
        let Scratch {
            hits, track, probe, ..
        } = scratch;
        hits.clear();
        let t = probe.start();
        map.index.crossing(sub.o, sub.d, 0.0, len, |h| hits.push(h));
        probe.stop(Stage::PhotonSearch, t);
        self.beam_sum(map, phase, sub, len, cuts, hits, track)
    }

    /// The beam radiance estimate of `map` along `sub` over `[0, len]` from the segment's
    /// crossing `hits`, in their order (the one sum of [`Estimator::beam`] and of the
    /// packet path, [`Estimator::li_batch`]): [`beam_estimate`].
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn beam_sum(
        &self,
        map: &PhotonMap,
        phase: Phase,
        sub: &Ray,
        len: f32,
        cuts: &BeamCuts,
        hits: &[CrossingHit],
        track: &Transmittance,
    ) -> Rgb {
        beam_estimate(map, self.opts.kernel, phase, sub.d, len, cuts, hits, track)
    }

    /// The surface radiance estimate of `map` (a caustic or global map) at `hit` towards
    /// `wo`, for the material `mat` of the hit.
    pub fn surface(
        &self,
        map: Option<&PhotonMap>,
        hit: &SurfaceHit,
        wo: Vec3,
        mat: &Material,
        scratch: &mut Scratch,
    ) -> Rgb {
        let Some(map) = map else {
            return Rgb::BLACK;
        };
        let Scratch { covered, probe, .. } = scratch;
        covered.clear();
        let t = probe.start();
        map.index.covering(hit.p, |i| covered.push(i));
        probe.stop(Stage::PhotonSearch, t);
        let kernel = self.opts.kernel;
        let correct = self.opts.boundary_correction && self.opts.boundary_parts.faces;
        let cuts = match self.scene.geometry.shapes()[hit.shape as usize].face(hit.prim) {
            Some(face) if correct => {
                FaceCuts::new(&face, hit.p).local_linear(self.opts.boundary_parts.faces_linear)
            }
            _ => FaceCuts::NONE,
        };
        let mut sum = Rgb::BLACK;
        for &i in covered.iter() {
            let i = i as usize;
            if map.normal[i].dot(hit.ng) < NORMAL_COS {
                continue;
            }
            let x = map.position[i];
            let w = cuts.weight_at(kernel, x, (hit.p - x).length_squared(), map.radius_sq[i]);
            if w == 0.0 {
                continue;
            }
            let f = mat.eval(wo, -map.dir[i], hit, TransportMode::Radiance);
            sum += f * map.power[i] * w;
        }
        sum
    }

    /// Direct light at a scattering vertex ([`direct_light`]).
    #[inline]
    fn direct(
        &self,
        v: &Vertex,
        wo: Vec3,
        skip_positional: bool,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        direct_light(self.scene, v, wo, skip_positional, rng, &mut scratch.probe)
    }

    /// Single scattering of direct light along the medium segment `sub`, `[0, len]`, of
    /// medium `m`, by next-event estimation, as the sum of two unbiased parts that count
    /// every light once:
    /// * point and spot lights: one chosen by the scene's light selection for the
    ///   segment ([`crate::light::LightSelector::sample_segment`]: by power, where the
    ///   other lights' share gives nothing, or by each point or spot light's
    ///   `I \int dt / d^2` along the segment), an equiangular distance towards it
    ///   (Kulla & Fajardo 2012)
    ///   weighted by the track's `T^(t)` and `sigma_s(x_t)`, a shadow ray;
    /// * area and directional lights: a free-flight distance (`sample_interaction`,
    ///   whose weight holds `sigma_s T / pdf`) and direct light there from these lights
    ///   ([`Estimator::direct`] without point and spot lights: light and phase sampling
    ///   combined by MIS).
    fn single_scatter(
        &self,
        m: u32,
        sub: &Ray,
        len: f32,
        rng: &mut Rng,
        scratch: &mut Scratch,
    ) -> Rgb {
        let scene = self.scene;
        let med = &scene.media[m as usize];
        let phase = med.phase();
        let wo = -sub.d;
        let mut l = Rgb::BLACK;
        let positional = |x: &Light| matches!(x, Light::Point { .. } | Light::Spot { .. });
        if scene.lights.iter().any(positional) {
            let u_light = rng.uniform();
            let u_t = rng.uniform();
            let u = rng.uniform2();
            if let Some((li, pmf)) = scene.light_selector.sample_segment(sub, len, u_light)
                && let light @ (Light::Point { position, .. } | Light::Spot { position, .. }) =
                    &scene.lights[li]
                && let Some((t, pdf_t)) = equiangular(*position, sub, len, u_t)
            {
                let x = sub.at(t);
                let weight = scratch.track.eval(t) * med.sigma_s(x) / pdf_t;
                if !weight.is_black()
                    && let Some(ls) = light.sample_li(scene.geometry.shapes(), x, u)
                    && !ls.li.is_black()
                {
                    let tr = shadow_transmittance(scene, x, ls.p, Some(m), rng, &mut scratch.probe);
                    l += weight * ls.li * tr * (phase.eval(wo, ls.wi) / (pmf * ls.pdf));
                }
            }
        }
        if scene.lights.iter().any(|x| !positional(x))
            && let MediumEvent::Scatter { p, weight, .. } = med.sample_interaction(sub, len, rng)
        {
            let v = Vertex::Medium {
                p,
                phase,
                medium: m,
            };
            l += weight * self.direct(&v, wo, true, rng, scratch);
        }
        l
    }
}

/// The weight `K(d^2 / r^2) / r^2` of the crossing hit `h` of `map`'s photon spheres
/// in a beam estimate over `[0, len]`, renormalised at the segment's ends by `cuts`
/// ([`BeamCuts::weight`]); 0 when the projection of the photon falls outside the segment
/// (behind its start or beyond its end: both ends checked) or the photon lies beyond a
/// cut. The one per-hit weighting of every beam query path.
#[inline]
pub fn beam_weight(
    map: &PhotonMap,
    kernel: Kernel,
    h: &CrossingHit,
    len: f32,
    cuts: &BeamCuts,
) -> f32 {
    if !(h.t_proj >= 0.0 && h.t_proj <= len) {
        return 0.0;
    }
    let i = h.index as usize;
    cuts.weight(
        kernel,
        h.dist_sq,
        map.radius_sq[i],
        h.t_proj,
        map.position[i],
    )
}

/// The beam radiance estimate of `map` along the segment `[0, len]` of a ray with unit
/// direction `d`, from its crossing `hits`: the sum over the hits of
/// `power * T(t_proj) * (w * p)`, with `w` the kernel weight ([`beam_weight`], the cuts'
/// renormalisation included), `p` the phase function towards the camera and `T` the
/// transmittance `track`, hits of weight 0 skipped. The weights are per hit; the
/// non-zero ones are packed 8 at a time into lanes for the phase function
/// ([`Phase::eval8`], bit-identical to `eval`), the transmittance
/// ([`Transmittance::eval8`]: a vectorised `exp`, a few ulps from `f32::exp`) and the
/// products, so each hit's term equals the scalar `power * track.eval(t) * (w *
/// phase.eval(..))` up to the `exp`'s ulps; the terms are summed per lane and the lanes
/// at the end (an order fixed by the hits' order: the same image for any thread count).
/// The unit tests compare it with that scalar sum.
#[allow(clippy::too_many_arguments)]
pub fn beam_estimate(
    map: &PhotonMap,
    kernel: Kernel,
    phase: Phase,
    d: Vec3,
    len: f32,
    cuts: &BeamCuts,
    hits: &[CrossingHit],
    track: &Transmittance,
) -> Rgb {
    let wo = -d;
    let mut lanes = BeamLanes::default();
    let mut sum = [f32x8::ZERO; 3];
    for h in hits {
        let w = beam_weight(map, kernel, h, len, cuts);
        if w == 0.0 {
            continue;
        }
        lanes.push(map, h, w);
        if lanes.n == LANES {
            lanes.add_to(&mut sum, phase, wo, track);
        }
    }
    if lanes.n > 0 {
        lanes.add_to(&mut sum, phase, wo, track);
    }
    Rgb::new(
        sum[0].reduce_add(),
        sum[1].reduce_add(),
        sum[2].reduce_add(),
    )
}

/// Lanes of [`beam_estimate`]'s batches.
const LANES: usize = 8;

/// Up to [`LANES`] hits of non-zero weight, as lanes: weight, `t_proj`, the direction
/// `wi = -dir` towards where the photon came from, the power.
#[derive(Default)]
struct BeamLanes {
    n: usize,
    w: [f32; LANES],
    t: [f32; LANES],
    wi: [[f32; LANES]; 3],
    power: [[f32; LANES]; 3],
}

impl BeamLanes {
    #[inline]
    fn push(&mut self, map: &PhotonMap, h: &CrossingHit, w: f32) {
        let (k, i) = (self.n, h.index as usize);
        let (wi, p) = (-map.dir[i], map.power[i]);
        self.w[k] = w;
        self.t[k] = h.t_proj;
        [self.wi[0][k], self.wi[1][k], self.wi[2][k]] = [wi.x, wi.y, wi.z];
        [self.power[0][k], self.power[1][k], self.power[2][k]] = [p.r, p.g, p.b];
        self.n += 1;
    }

    /// Adds the lanes' terms to `sum` and empties them; unused lanes (a last, partial
    /// batch) have weight and power 0, so they add exactly 0.
    #[inline]
    fn add_to(&mut self, sum: &mut [f32x8; 3], phase: Phase, wo: Vec3, track: &Transmittance) {
        for k in self.n..LANES {
            self.w[k] = 0.0;
            self.power.iter_mut().for_each(|c| c[k] = 0.0);
        }
        let p = phase.eval8(wo, self.wi.map(f32x8::new));
        let tr = track.eval8(f32x8::new(self.t));
        let wp = f32x8::new(self.w) * p;
        for c in 0..3 {
            sum[c] += f32x8::new(self.power[c]) * tr[c] * wp;
        }
        self.n = 0;
    }
}

/// True when the surface `hit` (reached along `d` in `medium`) bounds the region of
/// `medium`'s photons: any surface that is not a null surface, and a null surface that
/// changes the medium. A null surface inside one medium (no media on its sides) is
/// passed by photons, so a segment ending or starting there is not cut.
fn bounds_medium(scene: &Scene, hit: &SurfaceHit, d: Vec3, medium: Option<u32>) -> bool {
    !scene.material(hit).is_null() || scene.medium_after(hit, d, medium) != medium
}

/// The outward normal of the face of box `b` nearest to `p` (a point on the box), with
/// `p`: the plane where a segment of the global medium enters or leaves its box.
fn box_face(b: &Aabb, p: Vec3) -> (Vec3, Vec3) {
    let mut best = (f32::INFINITY, Vec3::X);
    for a in 0..3 {
        for (dist, sign) in [(p[a] - b.min[a], -1.0), (b.max[a] - p[a], 1.0)] {
            if dist.abs() < best.0 {
                let mut n = Vec3::ZERO;
                n[a] = sign;
                best = (dist.abs(), n);
            }
        }
    }
    (p, best.1)
}

/// Equiangular sampling of `t` in `[0, len]` on `ray` (unit direction) towards the
/// point `c`: pdf `h / ((theta_b - theta_a) (h^2 + (t - delta)^2))` with `delta` the
/// projection of `c` and `h` its distance from the line; `None` when the line passes
/// through `c` (a set of measure zero).
#[inline]
pub fn equiangular(c: Vec3, ray: &Ray, len: f32, u: f32) -> Option<(f32, f32)> {
    let delta = (c - ray.o).dot(ray.d);
    let h = (c - ray.at(delta)).length();
    if h.is_nan() || h <= 1e-7 || len.is_nan() || len <= 0.0 {
        return None;
    }
    let theta_a = (-delta / h).atan();
    let theta_b = if len.is_finite() {
        ((len - delta) / h).atan()
    } else {
        FRAC_PI_2
    };
    let span = theta_b - theta_a;
    if span.is_nan() || span <= 0.0 {
        return None;
    }
    let t = (delta + h * (theta_a + u * span).tan()).clamp(0.0, len);
    let d = t - delta;
    let pdf = h / (span * (h * h + d * d));
    (pdf > 0.0 && pdf.is_finite()).then_some((t, pdf))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The equiangular pdf integrates to 1 over the segment and the sampled `t` follows
    /// it: the mean of `g(t) / pdf(t)` is the integral of `g` (a 1D quadrature here).
    #[test]
    fn equiangular_pdf_is_normalised_and_matches_samples() {
        let ray = Ray::new(Vec3::ZERO, Vec3::X);
        let c = Vec3::new(1.5, 0.7, 0.0);
        let len = 4.0;
        // pdf integrates to one (midpoint rule)
        let n = 200_000;
        let mut s = 0.0f64;
        for i in 0..n {
            let u = (i as f32 + 0.5) / n as f32;
            let (t, pdf) = equiangular(c, &ray, len, u).unwrap();
            // inverse-cdf samples at midpoints: E[g / pdf] with g = t^2
            s += (t as f64).powi(2) / pdf as f64;
        }
        let est = s / n as f64;
        let want = (len as f64).powi(3) / 3.0;
        assert!((est - want).abs() < 1e-3 * want, "{est} vs {want}");
        assert!(equiangular(Vec3::new(2.0, 0.0, 0.0), &ray, len, 0.5).is_none());
    }
}
