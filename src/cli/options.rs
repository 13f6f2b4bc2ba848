//! What `render` and `compare` share on the command line: the argument groups flattened
//! into both, the one parser of each value type and the one rule of each setting that
//! only the command line has (the library validates the rest and names the option's
//! field, [`Error::Setting`]; [`flag_error`] reports the flag that sets it).

use clap::Args;
use hashbeam::integrator::Integrator;
use hashbeam::integrator::photon::{Balance, PhotonOptions, balance};
use hashbeam::integrator::progressive::Cancel;
use hashbeam::light::LightSelection;
use hashbeam::scene::{LoadOptions, Scene};
use hashbeam::{Error, Result};
use std::ops::Range;

/// The flag that sets an option field of `integrator`'s options (the fields the library
/// names in [`Error::Setting`]); `None` for a field no flag sets.
pub fn flag_of(field: &str, integrator: Integrator) -> Option<&'static str> {
    let path = integrator == Integrator::Path;
    Some(match field {
        "run.passes" if path => "--spp",
        "run.passes" => "--passes",
        "run.range" if path => "--spp-range",
        "run.range" => "--pass-range",
        "run.time_limit" => "--time",
        "run.write_every" => "--write-every",
        "run.threads" => "--threads",
        "photons" | "light_paths" => "--photons",
        "pass_spp" => "--pass-spp",
        "alpha" => "--alpha",
        "radius.k" => "--k",
        "radius.r_max" => "--r-max",
        "radius" => "--radius",
        "pixel_radius" => "--pixel-radius",
        "resolution" => "--resolution",
        _ => return None,
    })
}

/// A library error naming an option field, reported as the flag that sets it (the
/// message is otherwise unchanged); other errors pass through.
pub fn flag_error(e: Error, integrator: Integrator) -> Error {
    match e {
        Error::Setting {
            field,
            expected,
            found,
        } => match flag_of(&field, integrator) {
            Some(flag) => Error::Argument {
                arg: flag.into(),
                expected,
                found,
            },
            None => Error::Setting {
                field,
                expected,
                found,
            },
        },
        e => e,
    }
}

/// How the scene file is read, for `render` and `info`: Mitsuba XML's `-D` parameters
/// and `--lenient`.
#[derive(Clone, Debug, Default, Args)]
pub struct SceneArgs {
    /// Mitsuba XML: set the scene's `<default>` parameter NAME to VALUE (repeatable; as
    /// Mitsuba's own `-D`), e.g. `-D spp=16 -D res=128`.
    #[arg(short = 'D', value_name = "NAME=VALUE", value_parser = parse_define)]
    pub define: Vec<(String, String)>,
    /// Mitsuba XML: use the nearest supported element in place of an unsupported one
    /// (a rough BSDF, an unknown plugin, a textured colour), with one warning for each
    /// substitution, instead of failing.
    #[arg(long)]
    pub lenient: bool,
}

impl SceneArgs {
    /// The library's load options.
    pub fn options(&self) -> LoadOptions {
        LoadOptions {
            defines: self.define.clone(),
            lenient: self.lenient,
        }
    }

    /// Loads the scene, printing the import's warnings to stderr.
    pub fn load(&self, path: &std::path::Path) -> Result<Scene> {
        let (scene, warnings) = Scene::load_with(path, &self.options())?;
        for w in warnings {
            eprintln!("{w}");
        }
        Ok(scene)
    }

    /// The `-D` parameters as render settings (recorded in checkpoints, so that a
    /// `--resume` with other parameters is refused).
    pub fn settings(&self) -> Vec<(String, String)> {
        self.define
            .iter()
            .map(|(k, v)| (format!("-D {k}"), v.clone()))
            .collect()
    }
}

/// Parses `-D NAME=VALUE`.
pub fn parse_define(s: &str) -> std::result::Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => Err(format!("expected NAME=VALUE, found `{s}`")),
    }
}

/// The options of every render: threads, seed, resolution, light selection.
#[derive(Clone, Debug, Args)]
pub struct RunArgs {
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the random numbers.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Override the camera resolution, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// How next-event estimation (and the photon integrator's equiangular single
    /// scattering) chooses a light: `power` or `spatial` (README "Light selection")
    /// [default: the scene's `render.light_selection`, else spatial].
    #[arg(long, value_parser = parse_light_selection, value_name = "power|spatial")]
    pub light_selection: Option<LightSelection>,
}

/// The schedule of the photon integrators: passes, photons and camera samples per pass.
#[derive(Clone, Debug, Args)]
pub struct PassArgs {
    /// photon, reverse: passes (photon tracing, map build, camera pass), an upper bound
    /// with `--time` [render: the scene's `render.passes`, else 16; unbounded with
    /// `--time`].
    #[arg(long)]
    pub passes: Option<u32>,
    /// photon, reverse: photons (light paths) emitted per pass, or `auto` (photon: the
    /// balance of equal photon and camera work per pass, README "Photon and camera
    /// balance") [default: the scene's `render.photons`; photon: auto when neither it
    /// nor `render.pass_spp` nor `--pass-spp N` is set, else 200000; reverse: 200000].
    #[arg(long, value_parser = parse_count::<u64>, value_name = "N|auto")]
    pub photons: Option<Count<u64>>,
    /// photon, reverse: camera samples per pixel per pass, or `auto` (photon: the
    /// balance) [default: the scene's `render.pass_spp`; photon: auto when neither it
    /// nor `render.photons` nor `--photons N` is set, else 1; reverse: 1].
    #[arg(long, value_parser = parse_count::<u32>, value_name = "N|auto")]
    pub pass_spp: Option<Count<u32>>,
}

/// A per-pass count on the command line: a number, or `auto` (the photon integrator's
/// balance chooses it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Count<T> {
    /// The balance chooses.
    Auto,
    /// This many.
    Fixed(T),
}

/// `N` or `auto` (the range of `N` is the library's rule, reported by [`flag_error`]).
pub fn parse_count<T: std::str::FromStr>(s: &str) -> std::result::Result<Count<T>, String> {
    if s == "auto" {
        return Ok(Count::Auto);
    }
    s.trim()
        .parse()
        .map(Count::Fixed)
        .map_err(|_| format!("expected a non-negative whole number or `auto`, found `{s}`"))
}

impl PassArgs {
    /// The one place the command line sets the photon integrator's `photons` and
    /// `pass_spp`: a number fixes it, `auto` leaves it to the balance
    /// ([`PhotonOptions::resolve_balance`], called here, after every other flag), no
    /// flag keeps the scene's choice (the balance of both when the scene sets neither; a
    /// number for either flag turns that implied balance off, as a scene setting either
    /// does). Returns the balance when one was chosen.
    pub fn resolve_photon(&self, scene: &Scene, o: &mut PhotonOptions) -> Result<Option<Balance>> {
        // a number given for either turns off the balance a scene without both implied
        // (as a scene that sets either keeps the other's default); `auto` turns it on
        let fixed = |c: Option<Count<u64>>| matches!(c, Some(Count::Fixed(_)));
        if fixed(self.photons) || matches!(self.pass_spp, Some(Count::Fixed(_))) {
            o.auto = Default::default();
        }
        match self.photons {
            Some(Count::Fixed(n)) => (o.photons, o.auto.photons) = (n, false),
            Some(Count::Auto) => o.auto.photons = true,
            None => {}
        }
        match self.pass_spp {
            Some(Count::Fixed(n)) => (o.pass_spp, o.auto.pass_spp) = (n, false),
            Some(Count::Auto) => o.auto.pass_spp = true,
            None => {}
        }
        if o.auto.any() {
            // the pilot runs on the render's threads before the render's own resource
            // check: a thread count this machine cannot run is refused first
            hashbeam::resources::check(&hashbeam::resources::Request {
                width: scene.camera.width,
                height: scene.camera.height,
                photons_per_pass: balance::PILOT_PHOTONS,
                pass_spp: 1,
                stores_camera_points: false,
                threads: o.run.threads,
            })?;
        }
        o.resolve_balance(scene)
    }

    /// The reverse integrator's `light_paths` and `pass_spp` (the scene's unless a flag
    /// sets them); `auto` is refused: the balance is the photon integrator's.
    pub fn resolve_reverse(&self, light_paths: &mut u64, pass_spp: &mut u32) -> Result<()> {
        fn fixed<T: Copy>(flag: &str, v: Option<Count<T>>, out: &mut T) -> Result<()> {
            match v {
                Some(Count::Fixed(n)) => *out = n,
                Some(Count::Auto) => {
                    return Err(Error::Argument {
                        arg: flag.into(),
                        expected: "a number with --integrator reverse (the automatic \
                                   balance is the photon integrator's)"
                            .into(),
                        found: "auto".into(),
                    });
                }
                None => {}
            }
            Ok(())
        }
        fixed("--photons", self.photons, light_paths)?;
        fixed("--pass-spp", self.pass_spp, pass_spp)
    }
}

impl RunArgs {
    /// The one place the command line changes the loaded scene: `--resolution` and
    /// `--light-selection`.
    pub fn apply(&self, scene: &mut Scene) {
        if let Some((w, h)) = self.resolution {
            scene.camera = scene.camera.clone().with_resolution(w, h);
        }
        if let Some(mode) = self.light_selection {
            scene.light_selector.set_mode(mode);
        }
    }

    /// What the command line changes in the image beyond the integrator's options, as
    /// checkpoint settings: `--light-selection` when given (a `--resume` must give the
    /// same).
    pub fn settings(&self) -> Vec<(String, String)> {
        self.light_selection
            .map(|m| ("--light-selection".to_string(), m.name().to_string()))
            .into_iter()
            .collect()
    }

    /// The rule of `--threads`: at least 1.
    pub fn check(&self) -> Result<()> {
        if self.threads == Some(0) {
            return Err(Error::Argument {
                arg: "--threads".into(),
                expected: "at least 1".into(),
                found: "0".into(),
            });
        }
        Ok(())
    }
}

/// The rule of a number of seconds (`--time`, `--write-every`): finite and positive.
pub fn check_seconds(flag: &str, v: Option<f64>) -> Result<()> {
    if let Some(t) = v
        && !(t.is_finite() && t > 0.0)
    {
        return Err(Error::Argument {
            arg: flag.into(),
            expected: "a positive number of seconds".into(),
            found: t.to_string(),
        });
    }
    Ok(())
}

/// `WIDTHxHEIGHT`, each in `1..=MAX_RESOLUTION`.
pub fn parse_resolution(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT such as 640x480, found `{s}`");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    let max = hashbeam::scene::MAX_RESOLUTION;
    if w == 0 || h == 0 || w > max || h > max {
        return Err(format!(
            "expected width and height in 1..={max}, found `{s}`"
        ));
    }
    Ok((w, h))
}

/// `A..B` (0-based, half-open, `A < B`): passes or samples of a schedule.
pub fn parse_range(s: &str) -> std::result::Result<Range<u32>, String> {
    let bad = || format!("expected a range A..B of indices with A < B, such as 0..8, found `{s}`");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: u32 = a.trim().parse().map_err(|_| bad())?;
    let b: u32 = b.trim().parse().map_err(|_| bad())?;
    if a >= b {
        return Err(bad());
    }
    Ok(a..b)
}

/// `path`, `photon` or `reverse`.
pub fn parse_integrator(s: &str) -> std::result::Result<Integrator, String> {
    s.parse()
}

/// `power` or `spatial`.
pub fn parse_light_selection(s: &str) -> std::result::Result<LightSelection, String> {
    s.parse()
}

/// An index structure name.
pub fn parse_index(s: &str) -> std::result::Result<hashbeam::index::IndexKind, String> {
    s.parse()
        .map_err(|e: hashbeam::index::IndexError| e.to_string())
}

/// Largest `--exposure` magnitude in stops: `2^±126` is still a normal f32 factor.
pub const MAX_EXPOSURE_STOPS: f32 = 126.0;

/// `--exposure`: a finite number of stops in `-126..=126`.
pub fn parse_exposure(s: &str) -> std::result::Result<f32, String> {
    let bad = || {
        format!(
            "expected a number of stops in -{MAX_EXPOSURE_STOPS}..={MAX_EXPOSURE_STOPS}, \
             found `{s}`"
        )
    };
    let v: f32 = s.trim().parse().map_err(|_| bad())?;
    if !v.is_finite() || v.abs() > MAX_EXPOSURE_STOPS {
        return Err(bad());
    }
    Ok(v)
}

/// The cancel flag of a command, set by Ctrl-C (which prints `message`); a second
/// Ctrl-C aborts the process (exit code 130).
pub fn ctrl_c_cancel(message: &'static str) -> Cancel {
    let cancel = Cancel::new();
    let c = cancel.clone();
    let _ = ctrlc::set_handler(move || {
        if c.set() {
            eprintln!("\naborted");
            std::process::exit(130);
        }
        eprintln!("\n{message}");
    });
    cancel
}
