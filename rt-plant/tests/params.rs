//! Vehicle parameter files: the default, and errors that name file, line, column, key.

use rt_plant::params::{DEFAULT_VEHICLE_TOML, VehicleParams};

#[test]
fn default_vehicle_is_commonroad_set_2() {
    let p = VehicleParams::default();
    assert_eq!(p.mass.sprung_kg, 965.7108098804363);
    assert_eq!(p.geometry.cg_to_front_axle_m, 1.1561957064);
    assert_eq!(p.tyre.p_ky1, -21.92);
    assert_eq!(p.steering.ratio, 16.0);
}

#[test]
fn unknown_key_is_located() {
    let text = DEFAULT_VEHICLE_TOML.replace("sprung_kg =", "sprung_mass_kg =");
    let err = VehicleParams::from_toml_str(&text, "car.toml")
        .unwrap_err()
        .to_string();
    let line = text
        .lines()
        .position(|l| l.starts_with("sprung_mass_kg"))
        .unwrap()
        + 1;
    assert!(err.starts_with(&format!("car.toml:{line}:")), "{err}");
    assert!(err.contains("sprung_mass_kg"), "{err}");
}

#[test]
fn missing_value_is_named() {
    let text: String = DEFAULT_VEHICLE_TOML
        .lines()
        .filter(|l| !l.starts_with("yaw_inertia_kgm2"))
        .map(|l| format!("{l}\n"))
        .collect();
    let err = VehicleParams::from_toml_str(&text, "car.toml")
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("car.toml:"), "{err}");
    assert!(err.contains("yaw_inertia_kgm2"), "{err}");
}

#[test]
fn negative_mass_names_the_key_and_line() {
    let text = DEFAULT_VEHICLE_TOML.replace("sprung_kg = 965.7108098804363", "sprung_kg = -965.7");
    let err = VehicleParams::from_toml_str(&text, "car.toml")
        .unwrap_err()
        .to_string();
    let line = text
        .lines()
        .position(|l| l.starts_with("sprung_kg"))
        .unwrap()
        + 1;
    assert!(err.starts_with(&format!("car.toml:{line}:13:")), "{err}");
    assert!(
        err.contains("mass.sprung_kg") && err.contains("> 0"),
        "{err}"
    );
}

#[test]
fn syntax_error_is_located() {
    let text = DEFAULT_VEHICLE_TOML.replace("ratio = 16.0", "ratio = = 16.0");
    let err = VehicleParams::from_toml_str(&text, "car.toml")
        .unwrap_err()
        .to_string();
    let line = text.lines().position(|l| l.starts_with("ratio")).unwrap() + 1;
    assert!(err.starts_with(&format!("car.toml:{line}:")), "{err}");
}

#[test]
fn missing_file_is_named() {
    let err = VehicleParams::from_file(std::path::Path::new("/nonexistent/car.toml")).unwrap_err();
    // The OS reason is in the message, and not again as a source.
    assert!(std::error::Error::source(&err).is_none());
    let err = err.to_string();
    assert!(err.contains("/nonexistent/car.toml"), "{err}");
    assert!(err.contains("(os error 2)"), "{err}");
}

#[test]
fn a_run_that_leaves_the_finite_numbers_is_an_error_saying_when() {
    let maneuver = rt_plant::Maneuver::default_step_steer();
    // Passes the file's checks (finite, positive), and is absurd.
    let mut p = VehicleParams::default();
    p.geometry.wheel_radius_m = 1e300;
    let err = rt_plant::sim::run(&p, &maneuver).unwrap_err();
    let text = err.to_string();
    let rt_plant::sim::RunError::Diverged { t, value, .. } = err else {
        panic!("expected a divergence, got {text}")
    };
    assert!((0.0..5.0).contains(&t), "{t}");
    assert!(!value.is_finite());
    assert!(text.contains("diverged at t ="), "{text}");
    // The shipped car runs through.
    assert!(rt_plant::sim::run(&VehicleParams::default(), &maneuver).is_ok());
}
