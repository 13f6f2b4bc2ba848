//! One rule per render setting, shared by the scene file (`render.*`, errors naming the
//! JSON field) and the library's options (`PhotonOptions::validate` and the others,
//! errors naming the option as on the command line): each function returns what was
//! expected when the value breaks the rule.

/// Photons (light paths) per pass: `1..=u32::MAX` (photon indices are `u32`).
pub fn photons(n: u64) -> Option<&'static str> {
    (n == 0 || n > u32::MAX as u64).then_some("a photon count in 1..=4294967295")
}

/// Passes: at least 1.
pub fn passes(n: u32) -> Option<&'static str> {
    (n == 0).then_some("at least 1 pass")
}

/// Samples per pixel: at least 1.
pub fn spp(n: u32) -> Option<&'static str> {
    (n == 0).then_some("at least 1 sample per pixel")
}

/// Camera samples per pixel per pass: at least 1.
pub fn pass_spp(n: u32) -> Option<&'static str> {
    (n == 0).then_some("at least 1 sample per pixel per pass")
}

/// Neighbours of the density radius: at least 1.
pub fn neighbours(k: u64) -> Option<&'static str> {
    (k == 0).then_some("at least 1 neighbour")
}

/// A radius in scene units (`r_max`, a fixed radius): finite and positive.
pub fn radius(r: f32) -> Option<&'static str> {
    (!(r.is_finite() && r > 0.0)).then_some("a finite radius > 0")
}

/// The progressive radius parameter: in (0, 1).
pub fn alpha(a: f32) -> Option<&'static str> {
    (!(a > 0.0 && a < 1.0)).then_some("a number in (0, 1)")
}
