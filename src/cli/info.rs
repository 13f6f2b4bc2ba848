//! `hashbeam info`: print what a scene holds.

use clap::Args;
use hashbeam::Result;
use hashbeam::geometry::Shape;
use hashbeam::light::{Light, LightSelection};
use hashbeam::material::Material;
use hashbeam::math::Vec3;
use hashbeam::medium::{Emission, Phase};
use hashbeam::scene::Scene;
use hashbeam::spectrum::Rgb;
use std::path::PathBuf;

/// Arguments of `hashbeam info`.
#[derive(Debug, Args)]
#[command(after_help = "Example:\n  hashbeam info scenes/cornell.json")]
pub struct InfoArgs {
    /// The scene file (JSON or Mitsuba 3 XML).
    pub scene: PathBuf,
    /// How the scene is read (Mitsuba XML).
    #[command(flatten)]
    pub scene_args: crate::cli::options::SceneArgs,
}

/// Runs `hashbeam info`.
pub fn run(args: InfoArgs) -> Result<()> {
    let scene = args.scene_args.load(&args.scene)?;
    let b = scene.bounds();
    let st = scene.geometry.bvh().stats();
    println!("scene      {}", args.scene.display());
    let c = &scene.camera;
    let projection = match c.projection {
        hashbeam::camera::Projection::Perspective => format!("fov {} deg", c.fov_y),
        hashbeam::camera::Projection::Orthographic { width } => {
            format!("orthographic, width {width}")
        }
    };
    println!(
        "camera     {}x{}, {projection}, at {} looking {}",
        c.width,
        c.height,
        v3(c.position),
        v3(c.forward())
    );
    for s in &scene.sensors {
        let k = s.kind;
        println!(
            "sensor     {} ({}) at {}, medium {}",
            s.name,
            k.name(),
            v3(k.center()),
            s.medium
                .map_or("vacuum".to_string(), |m| scene.medium_names[m as usize]
                    .clone())
        );
    }
    println!(
        "shapes     {} ({} triangles)",
        scene.shapes.len(),
        scene.geometry.triangle_count()
    );
    for (i, (s, info)) in scene
        .geometry
        .shapes()
        .iter()
        .zip(&scene.shapes)
        .enumerate()
    {
        let kind = match s {
            Shape::Mesh(m) => format!("mesh, {} triangles", m.triangle_count()),
            Shape::Sphere(sp) => format!("sphere, radius {}", sp.radius + 0.0),
            Shape::Disk(d) => format!("disk, radius {}", d.radius + 0.0),
        };
        let mat = match &scene.materials[info.material as usize] {
            Material::Diffuse { .. } => "diffuse",
            Material::Mirror { .. } => "mirror",
            Material::Dielectric { .. } => "dielectric",
            Material::Null => "null",
        };
        let name = &scene.material_names[info.material as usize];
        let name = if name.is_empty() {
            String::new()
        } else {
            format!(" `{name}`")
        };
        let emits = if info.light.is_some() {
            ", emissive"
        } else {
            ""
        };
        let media = match info.media {
            Some(mi) => format!(
                "; inside {}, outside {}",
                medium_name(&scene, mi.interior),
                medium_name(&scene, mi.exterior)
            ),
            None => String::new(),
        };
        println!(
            "  [{i}] {}{kind}; {mat}{name}{emits}{media}",
            label(&info.name)
        );
    }
    println!(
        "lights     {} (next-event selection: {}{})",
        scene.lights.len(),
        scene.light_selector.mode().name(),
        match scene.light_selector.mode() {
            LightSelection::Power => "",
            LightSelection::Spatial => ", varying with the point; p (next-event) below is by power",
        }
    );
    for (i, l) in scene.lights.iter().enumerate() {
        let kind = match l {
            Light::Point { .. } => "point",
            Light::Spot { .. } => "spot",
            Light::Area { .. } => "area",
            Light::Directional { .. } => "directional",
            Light::Environment(_) => "environment",
        };
        let p = l.power();
        println!(
            "  [{i}] {kind}, power [{:.4}, {:.4}, {:.4}] W, picked with p = {:.4} (next-event), {:.4} (photons)",
            p.r + 0.0,
            p.g + 0.0,
            p.b + 0.0,
            scene.light_sampler.pmf(i),
            scene.photon_sampler.pmf(i)
        );
    }
    if !scene.volume_emitters.is_empty() {
        println!(
            "volume emitters {} (photon sources; the path tracer collects their emission along paths)",
            scene.volume_emitters.len()
        );
        for (k, e) in scene.volume_emitters.iter().enumerate() {
            let m = e.medium as usize;
            let p = scene.media[m].emission_power_estimate(e.bounds);
            println!(
                "  [{k}] medium `{}`, selection power (a bound) [{:.4}, {:.4}, {:.4}] W, picked with p = {:.4} (photons)",
                scene.medium_names[m],
                p.r + 0.0,
                p.g + 0.0,
                p.b + 0.0,
                scene.photon_sampler.pmf(scene.lights.len() + k)
            );
        }
    }
    // `scene.materials` also holds one entry per inline material and per emitter
    // without a material: count what the scene declares, and say what else there is
    let declared = scene
        .material_names
        .iter()
        .filter(|n| !n.is_empty())
        .count();
    let other = scene.materials.len() - declared;
    println!(
        "materials  {declared}{}",
        if other > 0 {
            format!(" (plus {other} unnamed: inline in shapes or the black default of emitters)")
        } else {
            String::new()
        }
    );
    println!("media      {}", scene.media.len());
    for (i, m) in scene.media.iter().enumerate() {
        let name = &scene.medium_names[i];
        let phase = match m.phase() {
            Phase::Isotropic => "isotropic".to_string(),
            Phase::HenyeyGreenstein { g } => format!("hg g = {g}"),
        };
        let rgb = |c: Rgb| format!("[{}, {}, {}]", c.r + 0.0, c.g + 0.0, c.b + 0.0);
        let emits = match m.grid_emission() {
            _ if !m.emits() => String::new(),
            None | Some(Emission::Constant(_)) => {
                format!(", emits Le {} (source sigma_a Le)", rgb(m.le(Vec3::ZERO)))
            }
            Some(Emission::Scaled { grid, scale }) => format!(
                ", emits Le = grid `{}` x {} (source sigma_a Le)",
                grid.info().name,
                rgb(*scale)
            ),
            Some(Emission::Blackbody { grid, scale }) => format!(
                ", emits Le = blackbody of grid `{}` (kelvin) x {} (source sigma_a Le)",
                grid.info().name,
                rgb(*scale)
            ),
        };
        match m.density() {
            None => {
                let (sa, ss) = (m.sigma_a(Vec3::ZERO), m.sigma_s(Vec3::ZERO));
                println!(
                    "  [{i}] `{name}`: homogeneous, sigma_a [{}, {}, {}], sigma_s [{}, {}, {}] per unit, {phase}{emits}",
                    sa.r + 0.0,
                    sa.g + 0.0,
                    sa.b + 0.0,
                    ss.r + 0.0,
                    ss.g + 0.0,
                    ss.b + 0.0
                )
            }
            Some(d) => {
                let gi = d.info();
                println!(
                    "  [{i}] `{name}`: grid `{}`, {}x{}x{} voxels ({} active, density {}..{}), voxel {}, bounds {} .. {}, {:.2} MiB, {phase}{emits}",
                    gi.name,
                    gi.dims.x,
                    gi.dims.y,
                    gi.dims.z,
                    gi.active_voxels,
                    gi.min + 0.0,
                    gi.max + 0.0,
                    v3(gi.voxel_size),
                    v3(gi.bounds.min),
                    v3(gi.bounds.max),
                    gi.memory_bytes as f64 / (1 << 20) as f64
                );
            }
        }
    }
    println!(
        "           global medium {}, camera in {}",
        medium_name(&scene, scene.global_medium),
        medium_name(&scene, scene.camera.medium)
    );
    if b.is_empty() {
        println!("bounds     (empty)");
    } else {
        println!("bounds     {} .. {}", v3(b.min), v3(b.max));
    }
    println!(
        "bvh        {} nodes, {} leaves, depth {}, {:.2} MiB",
        st.nodes,
        st.leaves,
        st.depth,
        st.bytes as f64 / (1 << 20) as f64
    );
    let set = &scene.settings;
    let mut photon = Vec::new();
    if let Some(n) = set.passes {
        photon.push(format!("{n} passes"));
    }
    if let Some(n) = set.photons {
        photon.push(format!("{n} photons/pass"));
    }
    if let Some(n) = set.pass_spp {
        photon.push(format!("{n} spp/pass"));
    }
    if let Some(fg) = set.final_gather {
        photon.push(format!("final gather {}", if fg { "on" } else { "off" }));
    }
    if let Some(bc) = set.boundary_correction {
        photon.push(format!(
            "boundary correction {}",
            if bc { "on" } else { "off" }
        ));
    }
    if let Some(s) = set.single_scatter {
        photon.push(format!("single scatter {}", s.name()));
    }
    if let Some(k) = set.k {
        photon.push(format!("k {k}"));
    }
    if let Some(r) = set.r_max {
        photon.push(format!("r_max {r}"));
    }
    println!(
        "render     integrator {}; path: {} spp; max depth {}{}",
        set.integrator.name(),
        set.spp,
        set.max_depth,
        if photon.is_empty() {
            String::new()
        } else {
            format!("; photon: {}", photon.join(", "))
        }
    );
    Ok(())
}

/// `[x, y, z]` as `{:?}` writes each number, but never `-0.0` (adding `0.0` turns a
/// negative zero into `0.0` and changes nothing else).
fn v3(v: Vec3) -> String {
    let [x, y, z] = v.to_array().map(|c| c + 0.0);
    format!("[{x:?}, {y:?}, {z:?}]")
}

fn medium_name(scene: &Scene, m: Option<u32>) -> String {
    match m {
        Some(i) => format!("`{}`", scene.medium_names[i as usize]),
        None => "vacuum".to_string(),
    }
}

fn label(name: &str) -> String {
    if name.is_empty() {
        String::new()
    } else {
        format!("`{name}`: ")
    }
}
