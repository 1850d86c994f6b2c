//! Fuzzing the data files: the shipped vehicle, maneuver, plant-map, ECU calibration
//! and a sensor-model file, mutated (byte flips, truncation, TOML-significant text,
//! duplicated and deleted lines, huge/NaN/negative numbers), never panic the loader;
//! an error names the file with a line and column inside the text (whatever is
//! wrong: syntax, schema or a value); an accepted file holds what the loader's checks
//! promise, and the code it configures runs on it.
//!
//! `PROPTEST_CASES` overrides the case count of every property here.

use std::time::Duration;

use std::sync::atomic::AtomicBool;

use can_port::{CanFrame, CanPort, PortCounters, PortError, Received, SendError, VirtualClock};
use proptest::prelude::*;
use rt_plant::driver::{Driver, DriverView};
use rt_plant::ecu::params::{DEFAULT_ABS_TOML, DEFAULT_VDC_TOML};
use rt_plant::ecu::sensors::{SensorModel, SensorParams};
use rt_plant::ecu::{Abs, AbsParams, Vdc, VdcInputs, VdcParams};
use rt_plant::maneuver::{BUILT_IN, Maneuver, SteerSpec};
use rt_plant::params::{DEFAULT_VEHICLE_TOML, VehicleParams};
use rt_plant::plant_loop::{ActuatorValues, DEFAULT_MAP_TOML, LoopConfig, PlantLoop, map};
use rt_plant::vehicle::{Input, Sensors, Vehicle};

use test_support::mutate::{self, cases, location, location_in_text, mutations, no_panic, rig_dbc};

/// A port that receives nothing and keeps what is sent.
#[derive(Default)]
struct SendLog {
    sent: Vec<CanFrame>,
}

impl CanPort for SendLog {
    fn try_recv(&mut self) -> Result<Option<Received>, PortError> {
        Ok(None)
    }
    fn try_send(&mut self, frame: &CanFrame) -> Result<(), SendError> {
        self.sent.push(*frame);
        Ok(())
    }
    fn name(&self) -> &str {
        "log"
    }
    fn counters(&self) -> PortCounters {
        PortCounters::default()
    }
}

/// A sensor-model file with every key (none ships: the default is perfect sensors).
const SENSOR_TOML: &str = "\
# Sensor models of the rig signals.
seed = 42

[steer_sw]
offset = 0.001
noise_std = 0.0005
delay_s = 0.01

[yaw_rate]
offset = -0.002
noise_std = 0.001
delay_s = 0.02

[lateral_acceleration]
noise_std = 0.05

[longitudinal_acceleration]
offset = 0.1
delay_s = 0.0

[wheel_speed]
noise_std = 0.2
delay_s = 0.005
";

/// The error of a mutated `text` names `file` with a line and column inside the text.
fn check_error(text: &str, file: &str, message: &str) -> Result<(), TestCaseError> {
    let Some(at) = location(message, file) else {
        return Err(TestCaseError::fail(format!(
            "error without file:line:column: {message:?}\n--- input ---\n{text}"
        )));
    };
    prop_assert!(
        location_in_text(text, at),
        "location {at:?} outside the text: {message:?}\n--- input ---\n{text}"
    );
    Ok(())
}

/// Every f64 of a value (via its Debug form, with the quoted name left out) finite.
fn all_finite(debug: &str) -> bool {
    // Strings are quoted in Debug; drop them so a name saying "inf" does not count.
    let mut unquoted = String::new();
    let mut in_string = false;
    let mut escaped = false;
    for c in debug.chars() {
        match (in_string, escaped, c) {
            (true, true, _) => escaped = false,
            (true, false, '\\') => escaped = true,
            (true, false, '"') => in_string = false,
            (true, false, _) => {}
            (false, _, '"') => in_string = true,
            (false, _, c) => unquoted.push(c),
        }
    }
    !unquoted.contains("NaN") && !unquoted.contains("inf")
}

fn vehicle_is_physical(p: &VehicleParams) -> Result<(), TestCaseError> {
    prop_assert!(all_finite(&format!("{p:?}")), "non-finite value: {p:?}");
    let positive = [
        p.mass.sprung_kg,
        p.mass.roll_inertia_kgm2,
        p.mass.pitch_inertia_kgm2,
        p.mass.yaw_inertia_kgm2,
        p.geometry.cg_to_front_axle_m,
        p.geometry.cg_to_rear_axle_m,
        p.geometry.track_front_m,
        p.geometry.track_rear_m,
        p.geometry.sprung_cg_height_m,
        p.geometry.wheel_radius_m,
        p.suspension.spring_front_n_per_m,
        p.suspension.spring_rear_n_per_m,
        p.steering.ratio,
        p.steering.max_road_wheel_angle_rad,
        p.wheels.spin_inertia_kgm2,
        p.powertrain.max_power_w,
        p.tyre.relaxation_length_longitudinal_m,
        p.tyre.relaxation_length_lateral_m,
        p.tyre.relaxation_min_speed_m_per_s,
        p.tyre.nominal_load_n,
        p.tyre.p_cx1,
        p.tyre.p_dx1,
        p.tyre.p_kx1,
        p.tyre.p_cy1,
        p.tyre.p_dy1,
    ];
    prop_assert!(positive.iter().all(|v| *v > 0.0), "a value <= 0: {p:?}");
    let non_negative = [
        p.mass.unsprung_front_axle_kg,
        p.mass.unsprung_rear_axle_kg,
        p.suspension.damper_front_ns_per_m,
        p.suspension.damper_rear_ns_per_m,
        p.suspension.anti_roll_front_nm_per_rad,
        p.suspension.anti_roll_rear_nm_per_rad,
        p.wheels.brake_gain_front_nm_per_pa,
        p.wheels.brake_gain_rear_nm_per_pa,
        p.wheels.rolling_resistance,
        p.powertrain.max_axle_torque_nm,
        p.aero.drag_coefficient,
        p.aero.frontal_area_m2,
        p.aero.air_density_kg_per_m3,
        p.aero.centre_of_pressure_height_m,
    ];
    prop_assert!(non_negative.iter().all(|v| *v >= 0.0), "a value < 0: {p:?}");
    prop_assert!(p.tyre.p_ky1 < 0.0, "p_ky1 >= 0: {p:?}");
    // The model runs on it without panicking (a clamp with NaN bounds, an index, ...);
    // with extreme values its states may leave the finite numbers, which the
    // checks, bounding nothing from above, allow.
    let mut vehicle = Vehicle::new(p.clone(), 25.0);
    let input = Input {
        steer_sw: 1.5,
        throttle: 0.3,
        brake_pa: [5e5; 4],
    };
    for _ in 0..100 {
        vehicle.step(&input, 0.001);
    }
    let _ = vehicle.sensors();
    Ok(())
}

fn maneuver_is_valid(m: &Maneuver) -> Result<(), TestCaseError> {
    prop_assert!(all_finite(&format!("{m:?}")), "non-finite value: {m:?}");
    prop_assert!(
        m.duration_s > 0.0 && m.step_s > 0.0 && m.step_s <= 0.01,
        "{m:?}"
    );
    prop_assert!(m.initial_speed_kmh >= 0.0, "{m:?}");
    // A run sizes its trace for every step up front.
    let steps = (m.duration_s / m.step_s).round();
    prop_assert!(
        steps <= rt_plant::maneuver::MAX_STEPS as f64,
        "{steps} steps"
    );
    let increasing = |t: &[f64]| !t.is_empty() && t.windows(2).all(|w| w[1] > w[0]);
    if let SteerSpec::Points { points } = &m.steer {
        prop_assert!(increasing(&points.iter().map(|p| p[0]).collect::<Vec<_>>()));
    }
    if let Some(b) = &m.brake {
        prop_assert!(increasing(
            &b.points.iter().map(|p| p[0]).collect::<Vec<_>>()
        ));
        prop_assert!(b.points.iter().all(|p| p[1..].iter().all(|v| *v >= 0.0)));
    }
    // What the simulation asks of an accepted maneuver: finite inputs at any time.
    let span = m.duration_s.min(1e6);
    for k in 0..=20 {
        let t = span * f64::from(k) / 20.0 - 1.0;
        if let Some(steer) = m.open_loop_steer(t) {
            prop_assert!(steer.is_finite(), "steer at {t}: {steer}");
        }
        if let Some(throttle) = m.throttle_at(t) {
            prop_assert!(
                (0.0..=1.0).contains(&throttle),
                "throttle at {t}: {throttle}"
            );
        }
        let brake = m.brake_at(t);
        prop_assert!(
            brake.iter().all(|p| p.is_finite() && *p >= 0.0),
            "{brake:?}"
        );
    }
    let _ = m.steer_window();
    let _ = m.mirrored();
    // The driver follows it (open loop, path or circle) with finite commands, from
    // the start and from off the path.
    let mut driver = Driver::new(m, 2.579, 16.0, 0.2);
    for k in 0..40 {
        let t = f64::from(k) * 0.05;
        let view = DriverView {
            x: 20.0 * t - 5.0,
            y: if k % 3 == 0 { 0.0 } else { 0.4 * t },
            yaw: 0.05 * t,
            speed: 22.0,
        };
        let input = driver.command(t, &view, 0.05);
        prop_assert!(
            input.steer_sw.is_finite() && input.throttle.is_finite(),
            "at {t}: {input:?} for {m:?}"
        );
    }
    Ok(())
}

fn vdc_is_valid(p: &VdcParams) -> Result<(), TestCaseError> {
    prop_assert!(all_finite(&format!("{p:?}")), "non-finite value: {p:?}");
    prop_assert!(p.cycle_s > 0.0 && p.cycle_s <= 0.1, "{p:?}");
    prop_assert!(p.brakes.max_front_bar >= 0.0 && p.brakes.max_front_bar <= 250.0);
    prop_assert!(p.brakes.max_rear_bar >= 0.0 && p.brakes.max_rear_bar <= 250.0);
    prop_assert!(p.vehicle.wheelbase_m > 0.0 && p.vehicle.steering_ratio > 0.0);
    prop_assert!(p.vehicle.wheel_radius_m > 0.0 && p.control.sideslip_leak_s > 0.0);
    // The core runs on it: brake requests stay finite and within the limits.
    let max = p.brakes.max_front_bar.max(p.brakes.max_rear_bar) * 1e5;
    let mut vdc = Vdc::new(p.clone());
    let inputs = VdcInputs {
        steer_sw: Some(1.5),
        yaw_rate: Some(0.9),
        lateral_acceleration: Some(8.0),
        wheel_speeds: Some([80.0; 4]),
    };
    let missing = VdcInputs::default();
    for k in 0..50u32 {
        let now = Duration::from_secs_f64(p.cycle_s) * k;
        let out = vdc.step(now, if k % 7 == 3 { &missing } else { &inputs });
        prop_assert!(
            out.brake_pa
                .iter()
                .all(|b| b.is_finite() && *b >= 0.0 && *b <= max * (1.0 + 1e-12)),
            "step {k}: {:?}",
            out.brake_pa
        );
        prop_assert!(out.yaw_rate_target.is_finite(), "{}", out.yaw_rate_target);
    }
    Ok(())
}

fn abs_is_valid(p: &AbsParams) -> Result<(), TestCaseError> {
    prop_assert!(all_finite(&format!("{p:?}")), "non-finite value: {p:?}");
    prop_assert!(p.cycle_s > 0.0 && p.wheel_radius_m > 0.0 && p.min_speed_kmh >= 0.0);
    prop_assert!(0.0 < p.increase_slip && p.increase_slip <= p.reduce_slip && p.reduce_slip < 1.0);
    prop_assert!(p.reduce_bar_per_s > 0.0 && p.increase_bar_per_s > 0.0);
    prop_assert!(p.max_reference_deceleration_g > 0.0);
    // The ABS runs on it without panicking, pressures within 0 and the demand (the
    // reference speed may overflow: the checks bound no value from above, so a
    // 1e308 m wheel radius loads; that is a value to see in the output, not a crash).
    let mut abs = Abs::new(p.clone());
    let demand = [80e5, 80e5, 40e5, 40e5];
    for k in 0..50u64 {
        let now = Duration::from_millis(5 * k);
        let locking = if k % 2 == 0 { 10.0 } else { 70.0 };
        let out = abs.step(now, [locking, 72.0, locking, 72.0], demand);
        for (b, d) in out.brake_pa.iter().zip(demand) {
            prop_assert!(b.is_finite() && (0.0..=d).contains(b), "{:?}", out.brake_pa);
        }
    }
    Ok(())
}

fn sensors_are_valid(p: &SensorParams) -> Result<(), TestCaseError> {
    for c in [
        p.steer_sw,
        p.yaw_rate,
        p.lateral_acceleration,
        p.longitudinal_acceleration,
        p.wheel_speed,
    ] {
        prop_assert!(c.offset.is_finite() && c.noise_std.is_finite() && c.noise_std >= 0.0);
        prop_assert!((0.0..=1.0).contains(&c.delay_s), "{c:?}");
    }
    // Sampled at the plant's 1 ms, the model's outputs stay finite while offset and
    // noise do (a Box-Muller normal stays below 9 in magnitude); beyond, the loader
    // accepts what only overflows to infinity, and the frame encoder counts and
    // replaces non-finite values.
    let bounded = [
        p.steer_sw,
        p.yaw_rate,
        p.lateral_acceleration,
        p.longitudinal_acceleration,
        p.wheel_speed,
    ]
    .iter()
    .all(|c| c.offset.abs() + 9.0 * c.noise_std < 1e300);
    if !bounded {
        return Ok(());
    }
    let mut model = SensorModel::new(p, 0.001);
    let truth = Sensors {
        yaw_rate: 0.3,
        steer_sw: 1.0,
        wheel_speed: [80.0; 4],
        ..Sensors::default()
    };
    for _ in 0..50 {
        let s = model.apply(&truth);
        prop_assert!(all_finite(&format!("{s:?}")), "{s:?}");
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(256),
        // Failures print their minimal input; no regression files in the tree.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_vehicle_files_are_loaded_or_refused_with_a_location(edits in mutations()) {
        let text = mutate::apply(DEFAULT_VEHICLE_TOML, &edits);
        let result = no_panic(|| {
            VehicleParams::from_toml_str(&text, "car.toml").map(|p| {
                let checked = vehicle_is_physical(&p);
                (p, checked)
            })
        })
        .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok((_, checked)) => checked?,
            Err(e) => check_error(&text, "car.toml", &e.to_string())?,
        }
    }

    #[test]
    fn mutated_maneuver_files_are_loaded_or_refused_with_a_location(
        which in 0..BUILT_IN.len(),
        edits in mutations(),
    ) {
        let text = mutate::apply(BUILT_IN[which].1, &edits);
        let result = no_panic(|| {
            Maneuver::from_toml_str(&text, "m.toml").map(|m| {
                let checked = maneuver_is_valid(&m);
                (m, checked)
            })
        })
        .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok((_, checked)) => {
                checked?;
            }
            Err(e) => check_error(&text, "m.toml", &e.to_string())?,
        }
    }

    #[test]
    fn mutated_plant_maps_compile_or_are_refused_with_a_location(
        edits in mutations(),
        period_ms in prop::sample::select(vec![1u64, 2, 5, 3]),
        frame_bytes in prop::collection::vec(any::<u8>(), 8),
    ) {
        let text = mutate::apply(DEFAULT_MAP_TOML, &edits);
        let period = Duration::from_millis(period_ms);
        let result = no_panic(|| map::compile(&text, "map.toml", rig_dbc(), period))
            .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok(mut io) => {
                let schedule: Vec<_> = io.tx_schedule().map(|(n, c, ph)| (n.to_string(), c, ph)).collect();
                prop_assert!(schedule.len() <= rt_plant::plant_loop::MAX_TX_MESSAGES);
                for (name, cycle_ms, phase) in &schedule {
                    prop_assert!(*cycle_ms > 0, "{name}");
                    let periods = u64::from(*cycle_ms) / period_ms;
                    prop_assert_eq!(u64::from(*cycle_ms) % period_ms, 0, "{}", name);
                    prop_assert!(*phase < periods, "{} phase {} of {}", name, phase, periods);
                }
                // A compiled mapping takes any frame of its messages without panicking.
                let mut out = ActuatorValues::default();
                for id in [0x220u32, 0x221, 0xC2] {
                    let frame = CanFrame::classic(CanFrame::make_id(id, false).unwrap(), &frame_bytes).unwrap();
                    no_panic(|| io.receive(&frame, &mut out))
                        .map_err(|p| TestCaseError::fail(format!("receive panicked: {p}\n{text}")))?;
                }
                prop_assert!(out.brake_pa.iter().all(|b| b.is_finite()), "{:?}", out.brake_pa);
                // The plant loop runs on it: every frame it sends is a classic frame of
                // a mapped message, and no value the loop encodes is refused.
                let mut plant = PlantLoop::new(
                    LoopConfig { period, ..LoopConfig::default() },
                    io,
                    VehicleParams::default(),
                    &Maneuver::default_step_steer(),
                );
                let mut port = SendLog::default();
                let ran = no_panic(|| {
                    plant.run(&mut VirtualClock::new(), &mut port, 40, None, &AtomicBool::new(false))
                })
                .map_err(|p| TestCaseError::fail(format!("the loop panicked: {p}\n{text}")))?;
                prop_assert!(matches!(ran, Ok(40)), "{ran:?}");
                prop_assert!(port.sent.iter().all(|f| !f.is_fd() && f.len() <= 8));
                for tx in plant.summary(None).tx {
                    prop_assert_eq!(tx.stats.encode_errors, 0, "{}", tx.name);
                }
            }
            Err(e) => check_error(&text, "map.toml", &e.to_string())?,
        }
    }

    #[test]
    fn mutated_vdc_calibrations_are_loaded_or_refused_with_a_location(edits in mutations()) {
        let text = mutate::apply(DEFAULT_VDC_TOML, &edits);
        let result = no_panic(|| {
            VdcParams::from_toml_str(&text, "vdc.toml").map(|p| {
                let checked = vdc_is_valid(&p);
                (p, checked)
            })
        })
        .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok((_, checked)) => {
                checked?;
            }
            Err(e) => check_error(&text, "vdc.toml", &e.to_string())?,
        }
    }

    #[test]
    fn mutated_abs_calibrations_are_loaded_or_refused_with_a_location(edits in mutations()) {
        let text = mutate::apply(DEFAULT_ABS_TOML, &edits);
        let result = no_panic(|| AbsParams::from_toml_str(&text, "abs.toml"))
            .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok(p) => {
                abs_is_valid(&p)?;
            }
            Err(e) => check_error(&text, "abs.toml", &e.to_string())?,
        }
    }

    #[test]
    fn mutated_sensor_models_are_loaded_or_refused_with_a_location(edits in mutations()) {
        let text = mutate::apply(SENSOR_TOML, &edits);
        let result = no_panic(|| {
            SensorParams::from_toml_str(&text, "sensors.toml").map(|p| {
                let checked = sensors_are_valid(&p);
                (p, checked)
            })
        })
        .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok((_, checked)) => {
                checked?;
            }
            Err(e) => check_error(&text, "sensors.toml", &e.to_string())?,
        }
    }
}

#[test]
fn the_shipped_files_are_valid_inputs_of_the_properties() {
    // Without mutations every seed loads: the properties start from accepted files.
    vehicle_is_physical(&VehicleParams::from_toml_str(DEFAULT_VEHICLE_TOML, "car.toml").unwrap())
        .unwrap();
    for (name, text) in BUILT_IN {
        maneuver_is_valid(&Maneuver::from_toml_str(text, name).unwrap()).unwrap();
    }
    map::compile(
        DEFAULT_MAP_TOML,
        "map.toml",
        rig_dbc(),
        Duration::from_millis(1),
    )
    .unwrap();
    vdc_is_valid(&VdcParams::from_toml_str(DEFAULT_VDC_TOML, "vdc.toml").unwrap()).unwrap();
    abs_is_valid(&AbsParams::from_toml_str(DEFAULT_ABS_TOML, "abs.toml").unwrap()).unwrap();
    sensors_are_valid(&SensorParams::from_toml_str(SENSOR_TOML, "sensors.toml").unwrap()).unwrap();
}

#[test]
fn the_mutator_finds_numbers_and_keeps_text_valid_utf8() {
    let edits = [mutate::Mutation::Number {
        nth: 1,
        with: "nan",
    }];
    assert_eq!(
        mutate::apply("a = 1\nb = -2.5e3\n", &edits),
        "a = 1\nb = nan\n"
    );
    let edits = [mutate::Mutation::FlipBit { at: 0, bit: 7 }];
    // 0xC3 0xA9 becomes 0x43 0xA9: "C" and a stray continuation byte.
    assert_eq!(mutate::apply("é", &edits), "C\u{fffd}");
    let edits = [mutate::Mutation::DuplicateLine { line: 1 }];
    assert_eq!(mutate::apply("a = 1\nb = 2", &edits), "a = 1\nb = 2\nb = 2");
    assert_eq!(mutate::location("f.toml:3:7: bad", "f.toml"), Some((3, 7)));
    assert_eq!(mutate::location("f.toml:0:0: bad", "f.toml"), None);
    assert_eq!(mutate::location("f.toml: cannot read", "f.toml"), None);
}
