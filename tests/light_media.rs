//! The medium a light emits into (`Scene::light_media`): the `medium` field of a light,
//! point location by default, the sides of an emissive shape with media; and the errors
//! of a bad `medium` field.

mod common;

use common::scene;
use hashbeam::scene::{LightMedium, MediumInterface, Scene};
use std::path::Path;

const BASE: &str = r#"
  "camera": {"position": [0, 1, 5], "look_at": [0, 1, 0]},
  "media": [{"name": "fog", "type": "homogeneous", "sigma_s": 0.5},
            {"name": "haze", "type": "homogeneous", "sigma_s": 0.05}],
  "medium": "haze",
  "materials": [{"name": "white", "type": "diffuse", "albedo": 0.5}],
"#;

fn with(shapes_and_lights: &str) -> Scene {
    scene(&format!("{{{BASE}{shapes_and_lights}}}"))
}

#[test]
fn point_location_and_explicit_media() {
    let s = with(
        r#""shapes": [
          {"type": "box", "min": [-1, 0, -1], "max": [1, 2, 1], "material": {"type": "null"},
           "interior": "fog"},
          {"type": "quad", "corner": [-3, 0, -3], "edge_u": [0, 0, 6], "edge_v": [6, 0, 0], "material": "white"}
        ],
        "lights": [
          {"type": "point", "position": [0, 1, 0], "intensity": 1},
          {"type": "spot", "position": [2, 1, 0], "look_at": [0, 0, 0], "intensity": 1},
          {"type": "point", "position": [0, 1, 0], "intensity": 1, "medium": "vacuum"},
          {"type": "directional", "direction": [0, -1, 0], "irradiance": 1}
        ]"#,
    );
    assert_eq!(
        s.light_media,
        vec![
            LightMedium::Fixed(Some(0)), // inside the fog box
            LightMedium::Fixed(Some(1)), // outside it: the global haze
            LightMedium::Fixed(None),    // named
            LightMedium::Fixed(Some(1)), // directional: the global medium
        ]
    );
    // the query itself, from both sides of the box and through the opaque floor
    assert_eq!(
        s.medium_at([0.0, 1.0, 0.0].into(), [1.0, 0.1, 0.0].into()),
        Some(0)
    );
    assert_eq!(
        s.medium_at([0.0, 3.0, 0.0].into(), [0.0, -1.0, 0.0].into()),
        Some(1)
    );
    assert_eq!(
        s.medium_at([0.0, -1.0, 0.0].into(), [0.0, 1.0, 0.0].into()),
        Some(1)
    );
}

#[test]
fn emissive_shapes_with_media_emit_into_their_sides() {
    let s = with(
        r#""shapes": [
          {"type": "box", "min": [-1, 0, -1], "max": [1, 2, 1], "material": "white",
           "emission": 1, "two_sided": true, "interior": "fog", "exterior": "vacuum"},
          {"type": "sphere", "center": [0, 1, 0], "radius": 0.2, "emission": 1}
        ]"#,
    );
    assert_eq!(
        s.light_media,
        vec![
            LightMedium::Sides(MediumInterface {
                interior: Some(0),
                exterior: None
            }),
            LightMedium::Fixed(Some(0)),
        ]
    );
}

#[test]
fn a_bad_medium_name_is_an_error_naming_the_field() {
    let json = format!(
        "{{{BASE}\"lights\": [{{\"type\": \"point\", \"position\": [0, 1, 0], \"intensity\": 1, \"medium\": \"smog\"}}]}}"
    );
    let e = Scene::from_json(&json, Path::new("m.json"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("m.json") && e.contains("lights[0].medium") && e.contains("smog"),
        "{e}"
    );
    assert!(
        e.contains("fog") && e.contains("haze") && e.contains("vacuum"),
        "{e}"
    );
}
