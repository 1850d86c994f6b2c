//! `bench plant ...`: run the vehicle model open loop and print its metrics.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Subcommand;
use rt_plant::maneuver::SteerSpec;
use rt_plant::metrics;
use rt_plant::sim;
use rt_plant::vehicle::GRAVITY;

use crate::output::{self, outln};
use rig::inputs::{load_maneuver, load_vehicle};

/// Vehicle-model commands.
#[derive(Subcommand)]
pub enum PlantCommand {
    /// Run one maneuver open loop (no ECUs) and print its metrics.
    Run {
        /// Maneuver TOML file, or the name of a built-in one (default: the ISO 7401
        /// step steer, 100 deg in 0.25 s at 100 km/h). Built-ins: iso7401_step,
        /// iso7401_sine, iso7401_pulse, fmvss126_sis, fmvss126_sine_with_dwell,
        /// iso4138_circle, iso3888_2_lane_change.
        maneuver: Option<String>,
        /// Vehicle parameter TOML file (default: the embedded BMW 320i).
        #[arg(long)]
        vehicle: Option<PathBuf>,
        /// Write the trace as CSV here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Runs a `bench plant` subcommand.
pub fn run(cmd: PlantCommand) -> Result<ExitCode> {
    output::finish(match cmd {
        PlantCommand::Run {
            maneuver,
            vehicle,
            out,
        } => run_one(maneuver.as_deref(), vehicle.as_deref(), out.as_deref()),
    })
}

fn run_one(
    maneuver: Option<&str>,
    vehicle: Option<&std::path::Path>,
    out: Option<&std::path::Path>,
) -> Result<ExitCode> {
    let params = load_vehicle(vehicle)?;
    let maneuver = load_maneuver(maneuver)?;
    let run = sim::run(&params, &maneuver)?;
    let trace = &run.trace;

    outln!("vehicle:  {}", params.name);
    outln!("maneuver: {}", run.maneuver.name);
    if let Some(a) = run.reference_angle {
        outln!(
            "FMVSS 126 reference angle A (0.3 g in the slowly increasing steer): {:.2} deg",
            a.to_degrees()
        );
    }
    let last = trace.samples.last().context("empty trace")?;
    outln!(
        "duration {:.3} s, {} samples, final speed {:.2} km/h",
        last.t,
        trace.samples.len(),
        last.out.sensors.speed * 3.6
    );

    let ind = metrics::paper_indicators(trace);
    outln!("paper indicators:");
    outln!(
        "  max yaw rate              {:9.3} deg/s",
        ind.max_yaw_rate.to_degrees()
    );
    outln!(
        "  max sideslip              {:9.3} deg",
        ind.max_sideslip.to_degrees()
    );
    outln!(
        "  min sideslip              {:9.3} deg",
        ind.min_sideslip.to_degrees()
    );
    outln!(
        "  max lateral acceleration  {:9.3} m/s^2 ({:.3} g)",
        ind.max_lateral_acceleration,
        ind.max_lateral_acceleration / GRAVITY
    );

    match &run.maneuver.steer {
        SteerSpec::Step { .. } => {
            if let Some(m) = metrics::step_steer(trace, 1.0) {
                let opt =
                    |v: Option<f64>| v.map_or("not reached".to_string(), |t| format!("{t:.3} s"));
                outln!("ISO 7401 step input (steady state = mean of the last 1 s):");
                outln!(
                    "  steady yaw rate           {:9.3} deg/s",
                    m.yaw_rate_steady.to_degrees()
                );
                outln!(
                    "  steady lateral accel      {:9.3} m/s^2 ({:.3} g)",
                    m.lateral_acceleration_steady,
                    m.lateral_acceleration_steady / GRAVITY
                );
                outln!(
                    "  yaw-rate gain             {:9.4} (deg/s)/deg steering-wheel angle",
                    m.yaw_rate_gain
                );
                outln!(
                    "  yaw-rate response time    {:>9} (50 % steer to 90 % yaw rate)",
                    opt(m.yaw_rate_response_time)
                );
                outln!(
                    "  yaw-rate peak             {:9.3} deg/s",
                    m.yaw_rate_peak.to_degrees()
                );
                outln!("  peak response time        {:9.3} s", m.yaw_rate_peak_time);
                outln!(
                    "  yaw-rate overshoot        {:9.1} %",
                    100.0 * m.yaw_rate_overshoot
                );
                outln!(
                    "  lateral-accel response    {:>9} (50 % steer to 90 % lateral accel)",
                    opt(m.lateral_acceleration_response_time)
                );
            }
        }
        SteerSpec::SineWithDwell {
            start_s,
            frequency_hz,
            dwell_s,
            amplitude_deg,
            ..
        } => {
            let amplitude = amplitude_deg.unwrap_or(0.0);
            let cos = start_s + 1.0 / frequency_hz + dwell_s;
            if let Some(f) =
                metrics::fmvss126(trace, *start_s, cos, *frequency_hz, amplitude.signum())
            {
                outln!("FMVSS 126 sine with dwell, amplitude {amplitude:.1} deg:");
                outln!(
                    "  first peak yaw rate       {:9.3} deg/s",
                    f.first_peak_yaw_rate.to_degrees()
                );
                outln!(
                    "  yaw rate 1.00 s after COS {:9.1} % of peak (limit 35 %)",
                    100.0 * f.ratio_at_1_00
                );
                outln!(
                    "  yaw rate 1.75 s after COS {:9.1} % of peak (limit 20 %)",
                    100.0 * f.ratio_at_1_75
                );
                outln!(
                    "  lateral displacement      {:9.3} m at 1.07 s after BOS (at least 1.83 m)",
                    f.lateral_displacement_1_07
                );
                outln!(
                    "  lateral stability {}, responsiveness {}",
                    if f.lateral_stability_pass() {
                        "PASS"
                    } else {
                        "FAIL"
                    },
                    if f.responsiveness_pass() {
                        "PASS"
                    } else {
                        "FAIL"
                    }
                );
            }
        }
        SteerSpec::Ramp { .. } => {
            if let Some(a) = metrics::sis_reference_angle(trace) {
                outln!(
                    "FMVSS 126 slowly increasing steer: 0.3 g at {:.2} deg steering-wheel angle",
                    a.to_degrees()
                );
            }
        }
        SteerSpec::Circle { .. } => {
            if let Some(c) = metrics::circle(trace, params.steering.ratio) {
                outln!("ISO 4138 constant radius (fit 0.5 to 4 m/s^2):");
                outln!(
                    "  steering-wheel gradient   {:9.2} deg/g",
                    (c.steer_gradient * GRAVITY).to_degrees()
                );
                outln!(
                    "  understeer gradient       {:9.3} deg/g",
                    (c.understeer_gradient * GRAVITY).to_degrees()
                );
                outln!(
                    "  max lateral acceleration  {:9.3} m/s^2 ({:.3} g)",
                    c.max_lateral_acceleration,
                    c.max_lateral_acceleration / GRAVITY
                );
            }
        }
        SteerSpec::Sine {
            start_s,
            frequency_hz,
            ..
        } => print_first_lobe(trace, *start_s, 0.5 / frequency_hz),
        SteerSpec::Pulse {
            start_s, width_s, ..
        } => print_first_lobe(trace, *start_s, *width_s),
        SteerSpec::Path { gates, .. } => print_gates(trace, gates),
        _ => {}
    }

    if let Some(path) = out {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = std::io::BufWriter::new(file);
        trace
            .write_csv(&mut w)
            .and_then(|()| w.flush())
            .with_context(|| format!("cannot write {}", path.display()))?;
        outln!("trace written to {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// ISO 3888-2 cone lanes: passed or not, the worst margin and the exit speed (nothing
/// when the run ended before the last gate).
pub(crate) fn print_gates(trace: &rt_plant::trace::Trace, gates: &[[f64; 4]]) {
    if let Some(g) = metrics::gates(trace, gates) {
        outln!("gates (centre of gravity inside each cone-lane band):");
        outln!(
            "  {}, worst margin {:.3} m, exit speed {:.2} km/h",
            if g.passed { "PASSED" } else { "HIT A CONE" },
            g.worst_margin,
            g.exit_speed * 3.6
        );
    }
}

/// ISO 7401 sinusoidal and pulse inputs: peaks, lags and gains of the first lobe.
fn print_first_lobe(trace: &rt_plant::trace::Trace, start: f64, lobe: f64) {
    let Some(p) = metrics::peak_response(trace, start, start + lobe) else {
        return;
    };
    outln!("ISO 7401 first steering lobe (peaks of the same sign):");
    outln!(
        "  steering-wheel peak       {:9.3} deg at {:.3} s",
        p.steer_peak.to_degrees(),
        p.steer_peak_time
    );
    outln!(
        "  yaw-rate peak             {:9.3} deg/s, lag {:.3} s, gain {:.4} (deg/s)/deg",
        p.yaw_rate_peak.to_degrees(),
        p.yaw_rate_lag,
        p.yaw_rate_peak / p.steer_peak
    );
    outln!(
        "  lateral-accel peak        {:9.3} m/s^2, lag {:.3} s, gain {:.4} (m/s^2)/deg",
        p.lateral_acceleration_peak,
        p.lateral_acceleration_lag,
        p.lateral_acceleration_peak / p.steer_peak.to_degrees()
    );
}
