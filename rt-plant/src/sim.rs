//! Runs a maneuver open loop (no ECUs): driver + vehicle, one fixed step at a time.

use crate::driver::{Driver, DriverView};
use crate::maneuver::{Maneuver, SteerSpec};
use crate::metrics;
use crate::params::VehicleParams;
use crate::trace::{Sample, Trace};
use crate::vehicle::{Integrator, Vehicle};

/// A maneuver that cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The slowly increasing steer never reached 0.3 g, so the sine-with-dwell
    /// amplitude factor has nothing to multiply.
    #[error("the slowly increasing steer at 80 km/h never reached 0.3 g lateral acceleration")]
    ReferenceNotReached,
    /// The state left the finite numbers: parameters that pass the file's checks can
    /// still be too stiff or too light for the maneuver's step, or simply absurd.
    #[error(
        "the model diverged at t = {t:.3} s ({quantity} = {value}): check the vehicle \
         file's values and the maneuver's step_s"
    )]
    Diverged {
        /// Time of the first sample that is not finite [s].
        t: f64,
        /// The output that went first.
        quantity: &'static str,
        /// Its value (infinite or NaN).
        value: f64,
    },
}

/// The first output of `sample` that is not finite, by name.
fn non_finite(sample: &Sample) -> Option<(&'static str, f64)> {
    let o = &sample.out;
    let s = &o.sensors;
    [
        ("yaw_rate", s.yaw_rate),
        ("lateral_acceleration", s.lateral_acceleration),
        ("speed", s.speed),
        ("sideslip", s.sideslip),
        ("x", o.x),
        ("y", o.y),
        ("roll", o.roll),
        ("pitch", o.pitch),
        ("heave", o.heave),
    ]
    .into_iter()
    .chain(s.wheel_speed.map(|w| ("wheel_speed", w)))
    .chain(o.normal_load.map(|f| ("normal_load", f)))
    .find(|(_, v)| !v.is_finite())
}

/// Where `trace` first left the finite numbers, as [`RunError::Diverged`] (for any
/// trace: the open-loop runs here check theirs, a closed-loop caller checks its own).
pub fn check_finite(trace: &Trace) -> Result<(), RunError> {
    match trace
        .samples
        .iter()
        .find_map(|s| non_finite(s).map(|(q, v)| (s.t, q, v)))
    {
        Some((t, quantity, value)) => Err(RunError::Diverged { t, quantity, value }),
        None => Ok(()),
    }
}

fn finite(trace: Trace) -> Result<Trace, RunError> {
    check_finite(&trace).map(|()| trace)
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Run {
    /// The maneuver as run (a sine-with-dwell factor resolved to degrees).
    pub maneuver: Maneuver,
    /// The FMVSS 126 reference angle "A" [rad], when one was computed.
    pub reference_angle: Option<f64>,
    /// What happened.
    pub trace: Trace,
}

/// Resolves a sine with dwell given as a multiple of the 0.3 g angle: runs the slowly
/// increasing steer (built-in `fmvss126_sis`) to find that angle "A".
pub fn resolve(
    params: &VehicleParams,
    maneuver: &Maneuver,
) -> Result<(Maneuver, Option<f64>), RunError> {
    let SteerSpec::SineWithDwell {
        amplitude_factor: Some(factor),
        start_s,
        frequency_hz,
        dwell_s,
        ..
    } = maneuver.steer
    else {
        return Ok((maneuver.clone(), None));
    };
    let sis = Maneuver::built_in("fmvss126_sis").expect("built in");
    let trace = finite(simulate(params, &sis, Integrator::default()))?;
    let a = metrics::sis_reference_angle(&trace).ok_or(RunError::ReferenceNotReached)?;
    let mut resolved = maneuver.clone();
    resolved.steer = SteerSpec::SineWithDwell {
        start_s,
        frequency_hz,
        dwell_s,
        amplitude_deg: Some(factor * a.to_degrees()),
        amplitude_factor: None,
    };
    Ok((resolved, Some(a)))
}

/// Runs `maneuver` on `params` (resolving a sine-with-dwell factor first); a run whose
/// state leaves the finite numbers is an error saying when and where.
pub fn run(params: &VehicleParams, maneuver: &Maneuver) -> Result<Run, RunError> {
    let (resolved, reference_angle) = resolve(params, maneuver)?;
    let trace = finite(simulate(params, &resolved, Integrator::default()))?;
    Ok(Run {
        maneuver: resolved,
        reference_angle,
        trace,
    })
}

/// Runs an already resolved maneuver with a given integrator; one sample per step,
/// plus the final instant.
pub fn simulate(params: &VehicleParams, maneuver: &Maneuver, integrator: Integrator) -> Trace {
    let speed = maneuver.initial_speed_kmh / 3.6;
    let mut vehicle = Vehicle::new(params.clone(), speed).with_integrator(integrator);
    let mut driver = Driver::new(
        maneuver,
        vehicle.wheelbase(),
        params.steering.ratio,
        vehicle.trim_throttle(speed),
    );
    let dt = maneuver.step_s;
    // Step count rounded, so 5 s at 1 ms is exactly 5000 steps.
    let steps = (maneuver.duration_s / dt).round() as usize;
    let mut trace = Trace::with_capacity(steps + 1);
    let view = |v: &Vehicle| {
        let (x, y, yaw) = v.pose();
        DriverView {
            x,
            y,
            yaw,
            speed: v.speed(),
        }
    };
    for n in 0..steps {
        // Time from the step count, not accumulated, so it carries no rounding drift.
        let t = n as f64 * dt;
        let input = driver.command(t, &view(&vehicle), dt);
        let out = vehicle.step(&input, dt);
        trace.samples.push(Sample { t, input, out });
    }
    let t = steps as f64 * dt;
    let input = driver.command(t, &view(&vehicle), dt);
    trace.samples.push(Sample {
        t,
        input,
        out: vehicle.outputs(&input),
    });
    trace
}
