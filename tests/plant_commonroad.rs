//! Validation of the plant against the CommonRoad vehicle models (parameter set 2, BMW
//! 320i), which tests/commonroad/reference.py runs at test time.
//!
//! The plant runs as shipped (default vehicle) and "as CommonRoad sees the car", i.e.
//! with aerodynamic drag and rolling resistance off, because CommonRoad's models have
//! neither (plant*), and at 5 deg also with the tyre's camber terms zeroed (plant*0),
//! because the single-track model (STD) has no roll and so no roll camber. Run with
//! `-- --nocapture` to see the side-by-side table.
//!
//! The published multi-body model (MB) is not a target at 5 deg. It sits 3.5 % above STD
//! as the sum of two things a consistent multi-body car does not do, which
//! reference.py takes out one at a time (its module doc has the details):
//! - its yaw equation leaves out the moment of the unsprung masses' lateral inertia
//!   (-3.5 %: with the camber terms zeroed MB gives 0.649, with the moment 0.671 = STD);
//! - it hands the wheels' lean to the tyre with the sign flipped, so wheels leaning out
//!   of the turn push into it (+7 %; with the tyre's own sign the camber costs 6 %).
//!
//! With both put right ("MB consistent") MB and this plant's roll camber (set 2's D_f,
//! D_r and tyre camber terms) agree, and so does the single-track formula with the
//! camber understeer added; without camber the plant, STD and the consistent MB agree.
//! The checks: 3 % for every one of those pairs, the camber effect itself against MB's to
//! one percentage point, and the published MB's two departures still there (when
//! CommonRoad changes them, this test says so and MB becomes a direct target), both as
//! gains and as facts of its steady turn that need no sign convention: its body rolls
//! out of the turn while the camber of that roll pushes the wheels towards the centre
//! (camber thrust acts towards the side a wheel leans to), and its tyres' yaw moment
//! about the whole car's centre of gravity is 2.4 % of the front axle's instead of zero.

use std::process::Command;

use integration_tests::workspace_root;
use rt_plant::maneuver::{Maneuver, SteerSpec};
use rt_plant::metrics::{self, StepSteerMetrics};
use rt_plant::params::VehicleParams;
use rt_plant::sim;
use rt_plant::trace::{Sample, Trace};
use rt_plant::vehicle::{Integrator, Vehicle};
use serde_json::Value;

/// The brief's tolerances.
const GAIN_TOLERANCE: f64 = 0.03;
const LIMIT_TOLERANCE: f64 = 0.10;
/// The camber effect (gain with camber / gain without) of the plant against the
/// consistent MB's, absolute: the effect is about 0.06, so this pins it to a sixth.
const CAMBER_EFFECT_TOLERANCE: f64 = 0.01;

fn reference() -> Value {
    let root = workspace_root();
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "no Python reference peers at {}: run `bash tests/python/setup` first",
        python.display()
    );
    let out = Command::new(&python)
        .arg(root.join("tests/commonroad/reference.py"))
        .args(["5", "100"])
        .output()
        .expect("cannot run tests/commonroad/reference.py");
    assert!(
        out.status.success(),
        "reference.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("reference.py printed no JSON")
}

fn series(run: &Value, key: &str) -> Vec<f64> {
    run[key]
        .as_array()
        .unwrap_or_else(|| panic!("reference run has no {key}"))
        .iter()
        .map(|v| v.as_f64().expect("number"))
        .collect()
}

/// A CommonRoad run as a trace, with ISO 7401's zero-offset correction: the mean yaw
/// rate and lateral acceleration of the half second before the steer are taken off
/// (CommonRoad's tyres are not mirrored left/right, so its car drifts slightly when
/// driven straight).
fn reference_trace(run: &Value) -> Trace {
    let t = series(run, "t");
    let steer = series(run, "steer_sw");
    let yaw = series(run, "yaw_rate");
    let ay = series(run, "lateral_acceleration");
    let beta = series(run, "sideslip");
    let speed = series(run, "speed");
    let before: Vec<usize> = (0..t.len())
        .filter(|&i| t[i] >= 0.5 && t[i] < 1.0)
        .collect();
    let mean = |v: &[f64]| before.iter().map(|&i| v[i]).sum::<f64>() / before.len() as f64;
    let (yaw0, ay0) = (mean(&yaw), mean(&ay));
    let mut trace = Trace::default();
    for i in 0..t.len() {
        let mut s = Sample {
            t: t[i],
            ..Sample::default()
        };
        s.input.steer_sw = steer[i];
        s.out.sensors.steer_sw = steer[i];
        s.out.sensors.yaw_rate = yaw[i] - yaw0;
        s.out.sensors.lateral_acceleration = ay[i] - ay0;
        s.out.sensors.sideslip = beta[i];
        s.out.sensors.speed = speed[i];
        trace.samples.push(s);
    }
    trace
}

fn find<'a>(reference: &'a Value, model: &str, amplitude: f64) -> &'a Value {
    reference["runs"]
        .as_array()
        .expect("runs")
        .iter()
        .find(|r| r["model"] == model && r["amplitude_deg"].as_f64() == Some(amplitude))
        .unwrap_or_else(|| panic!("no {model} run at {amplitude} deg"))
}

fn plant_run(params: &VehicleParams, amplitude: f64) -> Trace {
    let mut m = Maneuver::default_step_steer();
    let SteerSpec::Step { amplitude_deg, .. } = &mut m.steer else {
        panic!("the default maneuver is a step")
    };
    *amplitude_deg = amplitude;
    sim::simulate(params, &m, Integrator::default())
}

fn like_commonroad() -> VehicleParams {
    let mut p = VehicleParams::default();
    p.aero.drag_coefficient = 0.0;
    p.wheels.rolling_resistance = 0.0;
    p
}

/// The car with its tyre's camber terms zeroed: the wheels still lean, and push nothing.
fn without_camber(mut p: VehicleParams) -> VehicleParams {
    p.tyre.p_dx3 = 0.0;
    p.tyre.p_dy3 = 0.0;
    p.tyre.p_hy3 = 0.0;
    p.tyre.p_vy3 = 0.0;
    p.tyre.r_vy3 = 0.0;
    p
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b) / b
}

fn opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.3}"))
}

#[test]
fn plant_matches_commonroad_step_steer() {
    let reference = reference();
    let std5 = reference_trace(find(&reference, "std", 5.0));
    let mb5 = reference_trace(find(&reference, "mb", 5.0));
    let mb5_no_camber = reference_trace(find(&reference, "mb_no_camber", 5.0));
    let mb5_yaw_no_camber = reference_trace(find(&reference, "mb_unsprung_yaw_no_camber", 5.0));
    let mb5_consistent = reference_trace(find(&reference, "mb_consistent", 5.0));
    let std100 = reference_trace(find(&reference, "std", 100.0));
    let mb100 = reference_trace(find(&reference, "mb", 100.0));

    let cr_like = like_commonroad();
    let cr_like_no_camber = without_camber(cr_like.clone());
    let shipped = VehicleParams::default();
    let plant5 = plant_run(&cr_like, 5.0);
    let plant5_no_camber = plant_run(&cr_like_no_camber, 5.0);
    let default5 = plant_run(&shipped, 5.0);
    let plant100 = plant_run(&cr_like, 100.0);
    let default100 = plant_run(&shipped, 100.0);
    let speed = 100.0 / 3.6;
    let analytic = Vehicle::new(cr_like.clone(), speed).single_track_yaw_rate_gain(speed);
    let analytic_no_camber =
        Vehicle::new(cr_like_no_camber.clone(), speed).single_track_yaw_rate_gain(speed);

    let step =
        |t: &Trace| -> StepSteerMetrics { metrics::step_steer(t, 1.0).expect("a steered trace") };
    let (p5, p5_0, d5, s5, m5) = (
        step(&plant5),
        step(&plant5_no_camber),
        step(&default5),
        step(&std5),
        step(&mb5),
    );
    let (m5_0, m5_y0, m5_c) = (
        step(&mb5_no_camber),
        step(&mb5_yaw_no_camber),
        step(&mb5_consistent),
    );
    println!();
    println!("ISO 7401 step steer at 100 km/h, steering ratio 16, CommonRoad parameter set 2");
    println!(
        "plant* = plant with drag and rolling resistance off (as CommonRoad); plant = as shipped"
    );
    println!(
        "5 deg steady-state yaw-rate gain [1/s]        gain  (row / plant* - 1) (row / plant*0 - 1)"
    );
    for (name, gain) in [
        ("plant* (roll camber)", p5.yaw_rate_gain),
        ("plant*0 (tyre camber terms zeroed)", p5_0.yaw_rate_gain),
        ("plant as shipped", d5.yaw_rate_gain),
        ("analytic single track, camber understeer", analytic),
        ("analytic single track, no camber", analytic_no_camber),
        ("CR STD", s5.yaw_rate_gain),
        ("CR MB as published", m5.yaw_rate_gain),
        ("CR MB, camber terms zeroed", m5_0.yaw_rate_gain),
        ("CR MB, + unsprung yaw moment", m5_y0.yaw_rate_gain),
        (
            "CR MB consistent (yaw moment, ISO camber)",
            m5_c.yaw_rate_gain,
        ),
    ] {
        println!(
            "{:<44} {:>7.4} {:>+9.2} % {:>+9.2} %",
            name,
            gain,
            100.0 * rel(gain, p5.yaw_rate_gain),
            100.0 * rel(gain, p5_0.yaw_rate_gain)
        );
    }
    println!(
        "{:<38} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "5 deg", "plant*", "plant", "CR STD", "CR MB", "MB consist."
    );
    for (name, f) in [
        (
            "yaw-rate response time 90 % [s]",
            (|m: &StepSteerMetrics| m.yaw_rate_response_time)
                as fn(&StepSteerMetrics) -> Option<f64>,
        ),
        ("yaw-rate peak time [s]", |m| Some(m.yaw_rate_peak_time)),
        ("yaw-rate overshoot [-]", |m| Some(m.yaw_rate_overshoot)),
        ("lateral-accel response time 90 % [s]", |m| {
            m.lateral_acceleration_response_time
        }),
    ] {
        println!(
            "{:<38} {:>10} {:>10} {:>10} {:>10} {:>10}",
            name,
            opt(f(&p5)),
            opt(f(&d5)),
            opt(f(&s5)),
            opt(f(&m5)),
            opt(f(&m5_c))
        );
    }
    let ind = |t: &Trace| metrics::paper_indicators(t);
    let rows100 = [("100 deg", &plant100, &default100, &std100, &mb100)];
    for (title, a, b, c, d) in rows100 {
        let (ia, ib, ic, id) = (ind(a), ind(b), ind(c), ind(d));
        println!(
            "{:<38} {:>10} {:>10} {:>10} {:>10}",
            title, "plant*", "plant", "CR STD", "CR MB (spins)"
        );
        for (name, f) in [
            (
                "max yaw rate [deg/s]",
                (|i: &metrics::PaperIndicators| i.max_yaw_rate.to_degrees())
                    as fn(&metrics::PaperIndicators) -> f64,
            ),
            ("max lateral acceleration [m/s^2]", |i| {
                i.max_lateral_acceleration
            }),
            ("max sideslip [deg]", |i| i.max_sideslip.to_degrees()),
            ("min sideslip [deg]", |i| i.min_sideslip.to_degrees()),
        ] {
            println!(
                "{:<38} {:>10.3} {:>10.3} {:>10.3} {:>10.3}",
                name,
                f(&ia),
                f(&ib),
                f(&ic),
                f(&id)
            );
        }
    }
    let plant_camber_effect = p5.yaw_rate_gain / p5_0.yaw_rate_gain;
    let mb_camber_effect = m5_c.yaw_rate_gain / m5_y0.yaw_rate_gain;
    println!(
        "plant* vs analytic {:+.2} %, vs MB consistent {:+.2} %; plant*0 vs STD {:+.2} %, vs analytic {:+.2} %, vs MB + yaw moment {:+.2} %",
        100.0 * rel(p5.yaw_rate_gain, analytic),
        100.0 * rel(p5.yaw_rate_gain, m5_c.yaw_rate_gain),
        100.0 * rel(p5_0.yaw_rate_gain, s5.yaw_rate_gain),
        100.0 * rel(p5_0.yaw_rate_gain, analytic_no_camber),
        100.0 * rel(p5_0.yaw_rate_gain, m5_y0.yaw_rate_gain),
    );
    println!(
        "camber effect on the gain: plant {:+.2} %, MB consistent {:+.2} %, MB as published {:+.2} %; plant* vs STD {:+.2} %, vs MB as published {:+.2} % (not a target)",
        100.0 * (plant_camber_effect - 1.0),
        100.0 * (mb_camber_effect - 1.0),
        100.0 * rel(m5.yaw_rate_gain, m5_0.yaw_rate_gain),
        100.0 * rel(p5.yaw_rate_gain, s5.yaw_rate_gain),
        100.0 * rel(p5.yaw_rate_gain, m5.yaw_rate_gain),
    );

    // 5 deg: linear range. Without camber: STD, the single-track formula, and MB with
    // its yaw equation put right.
    for (name, reference_gain) in [
        ("CommonRoad STD", s5.yaw_rate_gain),
        ("analytic single track without camber", analytic_no_camber),
        (
            "CommonRoad MB (+ unsprung yaw moment, camber zeroed)",
            m5_y0.yaw_rate_gain,
        ),
    ] {
        assert!(
            rel(p5_0.yaw_rate_gain, reference_gain).abs() <= GAIN_TOLERANCE,
            "yaw-rate gain without camber {} vs {name} {reference_gain}",
            p5_0.yaw_rate_gain
        );
    }
    // With roll camber: the single-track formula with the camber understeer and MB
    // consistent.
    for (name, reference_gain) in [
        ("analytic single track with camber understeer", analytic),
        ("CommonRoad MB consistent", m5_c.yaw_rate_gain),
    ] {
        assert!(
            rel(p5.yaw_rate_gain, reference_gain).abs() <= GAIN_TOLERANCE,
            "yaw-rate gain {} vs {name} {reference_gain}",
            p5.yaw_rate_gain
        );
    }
    assert!(
        (plant_camber_effect - mb_camber_effect).abs() <= CAMBER_EFFECT_TOLERANCE,
        "camber changes the plant's gain by a factor {plant_camber_effect}, MB's by {mb_camber_effect}"
    );
    // The published MB's departures, which are why it is not compared directly.
    assert!(
        m5.yaw_rate_gain > m5_0.yaw_rate_gain && m5_c.yaw_rate_gain < m5_y0.yaw_rate_gain,
        "the published MB's camber no longer raises its gain ({} with, {} without): \
         check reference.py's mb_consistent and compare with MB directly",
        m5.yaw_rate_gain,
        m5_0.yaw_rate_gain
    );
    assert!(
        rel(m5_0.yaw_rate_gain, m5_y0.yaw_rate_gain) < -GAIN_TOLERANCE,
        "the published MB's yaw equation now carries the unsprung masses ({} vs {}): \
         check reference.py's mb_unsprung_yaw and compare with MB directly",
        m5_0.yaw_rate_gain,
        m5_y0.yaw_rate_gain
    );
    // Why the published MB is not a direct target, in terms that need no sign
    // convention (reference.py's steady_state_checks): in its steady 5 deg turn the body
    // rolls out of the turn, yet the inclination it gives the wheels from that roll makes
    // them push towards the centre, against the tyre's camber thrust; and its tyres'
    // yaw moment about the whole car's centre of gravity is not zero.
    let check = |model: &str| -> &Value {
        reference["steady_state_checks"]
            .as_array()
            .expect("steady_state_checks")
            .iter()
            .find(|c| c["model"] == model && c["amplitude_deg"].as_f64() == Some(5.0))
            .unwrap_or_else(|| panic!("no steady-state check of {model}"))
    };
    let (published, consistent) = (check("mb"), check("mb_consistent"));
    let number = |c: &Value, key: &str| {
        c[key]
            .as_f64()
            .unwrap_or_else(|| panic!("steady-state check has no {key}"))
    };
    let residual_share = number(published, "yaw_moment_residual_about_whole_car_cg_nm")
        / number(published, "front_axle_yaw_moment_nm");
    println!(
        "MB steady turn at 5 deg: body rolls out of the turn {} (consistent {}); force of the roll's camber on the outer front wheel {:+.1} N (consistent {:+.1} N) for a lateral acceleration {:+.3} m/s^2; tyres' yaw moment about the whole car's centre of gravity {:+.1} N m = {:+.2} % of the front axle's",
        published["body_rolls_out_of_the_turn"],
        consistent["body_rolls_out_of_the_turn"],
        number(published, "roll_camber_force_outer_front_n"),
        number(consistent, "roll_camber_force_outer_front_n"),
        number(published, "lateral_acceleration"),
        number(published, "yaw_moment_residual_about_whole_car_cg_nm"),
        100.0 * residual_share,
    );
    for (c, name) in [(published, "published MB"), (consistent, "MB consistent")] {
        assert_eq!(
            c["body_rolls_out_of_the_turn"],
            Value::Bool(true),
            "{name}: the body no longer rolls out of the turn: {c}"
        );
    }
    assert_eq!(
        published["roll_camber_pushes_towards_centre"],
        Value::Bool(true),
        "the published MB's wheels leaning out of the turn now push out of it: its camber \
         sign is fixed, compare with MB directly ({published})"
    );
    assert_eq!(
        consistent["roll_camber_pushes_towards_centre"],
        Value::Bool(false),
        "MB consistent's wheels leaning out of the turn push into it: {consistent}"
    );
    assert!(
        residual_share > 0.01,
        "the published MB's steady turn is now in yaw balance about the whole car's centre \
         of gravity ({residual_share}): compare with MB directly"
    );
    // 100 deg: limit handling, against STD only.
    let s = ind(&std100);
    for (label, trace) in [("plant*", &plant100), ("plant as shipped", &default100)] {
        let p = ind(trace);
        assert!(
            rel(p.max_yaw_rate, s.max_yaw_rate).abs() <= LIMIT_TOLERANCE,
            "{label}: max yaw rate {} vs STD {} deg/s",
            p.max_yaw_rate.to_degrees(),
            s.max_yaw_rate.to_degrees()
        );
        assert!(
            rel(p.max_lateral_acceleration, s.max_lateral_acceleration).abs() <= LIMIT_TOLERANCE,
            "{label}: max lateral acceleration {} vs STD {} m/s^2",
            p.max_lateral_acceleration,
            s.max_lateral_acceleration
        );
    }
}
