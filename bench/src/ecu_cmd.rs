//! `bench ecu ...`: the emulated ECUs. `bench ecu vdc` runs the VDC as a node on a
//! SocketCAN interface in wall time; `bench ecu sim` runs vehicle + driver + VDC +
//! ABS in-process in virtual time (every VDC input through a rig-DBC frame);
//! `bench ecu fmvss126` runs the standard's sine-with-dwell series without and with
//! the VDC and prints the criteria.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use rig::ecu::{VdcOnCan, ecu_setup, fmvss126_series, run_closed_loop};
use rig::files::{self, write_atomic};
use rig::inputs::{load_abs, load_dbc, load_maneuver, load_sensors, load_vdc, load_vehicle};
use rig::{SimRun, Withhold, withhold_script};
use rt_plant::ecu::fmvss;
use rt_plant::maneuver::SteerSpec;

use crate::output::{self, outln};

/// ECU commands.
#[derive(Subcommand)]
pub enum EcuCommand {
    /// Run the VDC ECU on a CAN interface (wall time) until Ctrl-C or --duration.
    Vdc(VdcArgs),
    /// Run a maneuver in-process with the emulated VDC and ABS (virtual time) and print
    /// the paper's indicators.
    Sim(SimArgs),
    /// FMVSS 126 sine with dwell at 80 km/h over the standard's amplitude series,
    /// without and with the VDC.
    Fmvss126(FmvssArgs),
}

/// `bench ecu vdc` options.
#[derive(Args)]
pub struct VdcArgs {
    /// SocketCAN interface (can0, vcan0).
    #[arg(long, value_name = "IFACE")]
    can: String,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// VDC calibration TOML (default: the embedded rt-plant/data/ecu/vdc.toml).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Write one CSV line per control step here (from a writer thread).
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
}

/// `bench ecu sim` options.
#[derive(Args)]
pub struct SimArgs {
    /// Maneuver TOML file or built-in name (default: ISO 7401 step steer).
    maneuver: Option<String>,
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long)]
    vehicle: Option<PathBuf>,
    /// VDC calibration TOML (default: the embedded one).
    #[arg(long)]
    vdc_params: Option<PathBuf>,
    /// ABS calibration TOML (default: the embedded one).
    #[arg(long)]
    abs_params: Option<PathBuf>,
    /// Sensor model TOML (offset, noise_std, delay_s per signal; seed).
    #[arg(long)]
    sensors: Option<PathBuf>,
    /// Run without the VDC.
    #[arg(long)]
    no_vdc: bool,
    /// Run without the ABS.
    #[arg(long)]
    no_abs: bool,
    /// Keep frames of an id from the VDC in a window: ID:FROM_S:UNTIL_S (id in hex
    /// with 0x, or decimal), e.g. 0x130:1.3:1.6; a drop fault on the gateway, B2->B1.
    /// Repeatable.
    #[arg(long, value_name = "ID:FROM:UNTIL")]
    withhold: Vec<String>,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// Write the vehicle trace as CSV here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write the VDC's outputs, one line per cycle, as CSV here.
    #[arg(long)]
    ecu_out: Option<PathBuf>,
}

/// `bench ecu fmvss126` options.
#[derive(Args)]
pub struct FmvssArgs {
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long)]
    vehicle: Option<PathBuf>,
    /// VDC calibration TOML (default: the embedded one).
    #[arg(long)]
    vdc_params: Option<PathBuf>,
    /// Also run each amplitude steering right first (the standard runs both).
    #[arg(long)]
    both_directions: bool,
}

/// Runs a `bench ecu` subcommand.
pub fn run(cmd: EcuCommand) -> Result<ExitCode> {
    output::finish(match cmd {
        EcuCommand::Vdc(args) => run_vdc(args),
        EcuCommand::Sim(args) => run_sim(args),
        EcuCommand::Fmvss126(args) => run_fmvss(args),
    })
}

fn run_vdc(args: VdcArgs) -> Result<ExitCode> {
    let (dbc, dbc_name) = load_dbc(args.dbc.as_deref())?;
    let params = load_vdc(args.params.as_deref())?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    crate::signals::stop_on_ctrl_c(&stop, "it will kill the ECU without release");
    let name = params.name.clone();
    let node = VdcOnCan::open(&dbc, &dbc_name, params, &args.can)?;
    outln!(
        "VDC on {} ({name}), cycle {} ms, DBC {dbc_name}; Ctrl-C stops",
        args.can,
        node.cycle().as_secs_f64() * 1e3
    );
    let r = node.run(
        args.duration.map(Duration::from_secs_f64),
        &stop,
        args.log.as_deref(),
    )?;
    let s = &r.stats;
    let c = &r.port;
    outln!(
        "steps {}, intervening {}, degraded {}; frames accepted {}, \
         bad checksum {}, bad counter {}, invalid {}, short {}; sent {}, send dropped {}; \
         port sent {} received {}; release {}",
        s.steps,
        r.interventions,
        r.degraded,
        s.accepted,
        s.bad_checksum,
        s.bad_counter,
        s.invalid,
        s.bad_length,
        s.sent,
        s.send_dropped,
        c.sent,
        c.received,
        if r.released { "sent" } else { "NOT sent" }
    );
    if let Some(rows) = r.log_rows {
        outln!("log: {rows} rows, {} dropped", r.log_dropped);
    }
    if let Some(e) = r.failure {
        // Each port error names the interface; its Display carries the OS error.
        return Err(anyhow::anyhow!("{e}"));
    }
    Ok(ExitCode::SUCCESS)
}

fn parse_withhold(text: &str) -> Result<Withhold> {
    let parts: Vec<&str> = text.split(':').collect();
    let [id, from, until] = parts[..] else {
        bail!("--withhold {text}: expected ID:FROM_S:UNTIL_S, e.g. 0x130:1.3:1.6");
    };
    let raw_id = match id.strip_prefix("0x").or_else(|| id.strip_prefix("0X")) {
        Some(hex) => u32::from_str_radix(hex, 16),
        None => id.parse(),
    }
    .with_context(|| format!("--withhold {text}: bad frame id {id}"))?;
    let num = |s: &str| -> Result<f64> {
        let v: f64 = s
            .parse()
            .with_context(|| format!("--withhold {text}: bad time {s}"))?;
        if !v.is_finite() || v < 0.0 {
            bail!("--withhold {text}: times must be finite and >= 0");
        }
        Ok(v)
    };
    let (from_s, until_s) = (num(from)?, num(until)?);
    if until_s <= from_s {
        bail!("--withhold {text}: the window must end after it starts");
    }
    Ok(Withhold {
        raw_id,
        from_s,
        until_s,
    })
}

fn print_indicators(label: &str, run: &SimRun) {
    let p = run.indicators();
    outln!("{label}");
    outln!(
        "  max yaw rate              {:9.3} deg/s",
        p.max_yaw_rate.to_degrees()
    );
    outln!(
        "  max sideslip              {:9.3} deg",
        p.max_sideslip.to_degrees()
    );
    outln!(
        "  min sideslip              {:9.3} deg",
        p.min_sideslip.to_degrees()
    );
    outln!(
        "  max lateral acceleration  {:9.3} m/s^2",
        p.max_lateral_acceleration
    );
}

fn run_sim(args: SimArgs) -> Result<ExitCode> {
    let vehicle = load_vehicle(args.vehicle.as_deref())?;
    let network = load_dbc(args.dbc.as_deref())?;
    let withhold: Vec<Withhold> = args
        .withhold
        .iter()
        .map(|w| parse_withhold(w))
        .collect::<Result<_>>()?;
    let setup = ecu_setup(
        network,
        vehicle,
        load_maneuver(args.maneuver.as_deref())?,
        (!args.no_vdc)
            .then(|| load_vdc(args.vdc_params.as_deref()))
            .transpose()?,
        (!args.no_abs)
            .then(|| load_abs(args.abs_params.as_deref()))
            .transpose()?,
        load_sensors(args.sensors.as_deref())?,
    )?;
    let run = run_closed_loop(&setup, &withhold_script(&withhold)?)?;
    let maneuver = &setup.maneuver;
    outln!("vehicle:  {}", setup.vehicle.name);
    outln!("maneuver: {}", maneuver.name);
    if let Some(a) = setup.reference_angle {
        outln!("FMVSS 126 reference angle A: {:.2} deg", a.to_degrees());
    }
    outln!(
        "ECUs: VDC {}, ABS {}; withheld-frame windows (gateway drops B2->B1): {}",
        if setup.vdc.is_some() { "on" } else { "off" },
        if setup.abs.is_some() { "on" } else { "off" },
        withhold.len()
    );
    print_indicators("paper indicators:", &run);
    let o = &run.outcome;
    outln!(
        "VDC: intervening {} of {} cycles, degraded {}, peak request {:.1} bar",
        o.vdc_interventions(),
        o.vdc_steps.len(),
        o.vdc_degraded(),
        o.vdc_steps
            .iter()
            .flat_map(|s| s.out.brake_pa)
            .fold(0.0f64, f64::max)
            / 1e5
    );
    outln!(
        "ABS: slip control in {} of {} periods",
        run.abs_active_periods(),
        o.records.len()
    );
    let trace = run.trace();
    if let SteerSpec::SineWithDwell { .. } = maneuver.steer
        && let Some(a) = setup
            .reference_angle
            .or_else(|| fmvss::reference_angle(&setup.vehicle))
        && let Some(r) = fmvss::evaluate(&trace, maneuver, a)
    {
        outln!(
            "FMVSS 126: {:.2} A, r(1.00) {:.1} %, r(1.75) {:.1} %, y(1.07) {:.2} m: {}",
            r.factor,
            100.0 * r.ratio_1_00,
            100.0 * r.ratio_1_75,
            r.displacement_m,
            if r.pass() { "pass" } else { "FAIL" }
        );
    }
    if let SteerSpec::Path { gates, .. } = &maneuver.steer {
        crate::plant_cmd::print_gates(&trace, gates);
    }
    if let Some(path) = &args.out {
        let mut text = Vec::new();
        trace
            .write_csv(&mut text)
            .with_context(|| format!("cannot write {}", path.display()))?;
        write_atomic(path, &text)?;
        outln!("trace written to {}", path.display());
    }
    if let Some(path) = &args.ecu_out {
        write_atomic(path, files::vdc_csv(&o.vdc_steps).as_bytes())?;
        outln!("VDC steps written to {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_fmvss(args: FmvssArgs) -> Result<ExitCode> {
    let vehicle = load_vehicle(args.vehicle.as_deref())?;
    let vdc = load_vdc(args.vdc_params.as_deref())?;
    outln!("vehicle: {}", vehicle.name);
    let (a, runs) = fmvss126_series(&vehicle, &vdc, args.both_directions)?;
    outln!(
        "reference angle A = {:.2} deg (0.3 g in the slowly increasing steer at 80 km/h)",
        a.to_degrees()
    );
    outln!(
        "{:<7} {:>6} {:>8} {:>10} {:>9} {:>9} {:>8}  verdict",
        "",
        "A",
        "deg",
        "peak deg/s",
        "r(1.00)",
        "r(1.75)",
        "y(1.07)"
    );
    let mut all_pass_with = true;
    let mut any_fail_without = false;
    for run in &runs {
        let r = &run.result;
        let sign = run.factor.signum();
        if run.vdc {
            all_pass_with &= r.pass();
        } else {
            any_fail_without |= !r.pass();
        }
        outln!(
            "{:<7} {:>6.2} {:>8.1} {:>10.2} {:>8.1}% {:>8.1}% {:>7.2}m  {}",
            if run.vdc { "VDC" } else { "no VDC" },
            sign * r.factor,
            sign * r.amplitude_deg,
            r.first_peak_deg_s,
            100.0 * r.ratio_1_00,
            100.0 * r.ratio_1_75,
            r.displacement_m,
            if r.pass() { "pass" } else { "FAIL" }
        );
    }
    outln!(
        "limits: r(1.00) <= 35 %, r(1.75) <= 20 %, y(1.07) >= 1.83 m from 5 A up; \
         without VDC {}, with VDC {}",
        if any_fail_without { "fails" } else { "passes" },
        if all_pass_with { "passes" } else { "FAILS" }
    );
    Ok(if all_pass_with {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
