//! `bench rig ...`: run sides of the rig. `bench rig plant` runs the plant: the vehicle
//! model in the locked-timing loop (rt_plant::plant_loop), emulating the rig's sensors
//! (SAS, YRS, WSS) and taking the VDC's brake requests, on SocketCAN in wall time
//! (`--can`), on the simulated bus in virtual time (`--sim`), or on a UDP loopback
//! socket in wall time (`--loopback`, for timing benchmarks on hosts without CAN).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Result, bail};
use clap::{ArgGroup, Args, Subcommand, ValueEnum};
use rig::inputs::{load_dbc, load_maneuver, load_plant_map, load_sensors, load_vehicle};
use rig::plant_run::{PlantPort, run_plant};
use rig::rt::RtRequest;
use rt_plant::plant_loop::{LoopConfig, OverrunPolicy, PlantLoop};

use crate::output::{self, out, outln};

/// Rig commands.
#[derive(Subcommand)]
pub enum RigCommand {
    /// Run the plant side of the rig: the vehicle model as the rig's sensors and brake
    /// actuator, at a fixed period, on a CAN interface or the simulated bus.
    Plant(PlantArgs),
}

/// How a period's overrun is handled.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Overrun {
    /// Count and go on; late periods run back to back.
    Warn,
    /// Count and skip the grid points already passed (the model integrates them).
    Skip,
    /// Stop the run.
    Stop,
}

/// `bench rig plant` options.
#[derive(Args)]
#[command(group(ArgGroup::new("port").required(true).args(["can", "sim", "loopback"])))]
pub struct PlantArgs {
    /// SocketCAN interface (can0, vcan0): wall time, the plant of a real rig.
    #[arg(long, value_name = "IFACE")]
    can: Option<String>,
    /// The simulated bus in virtual time (as fast as the model runs); also writes the
    /// bus's frames as frames.log (candump -L format) into --out.
    #[arg(long)]
    sim: bool,
    /// A UDP socket on 127.0.0.1 that receives its own frames: wall time, one
    /// send/receive syscall per frame as on SocketCAN, no kernel CAN needed (for the
    /// loop-latency benchmark).
    #[arg(long)]
    loopback: bool,
    /// Maneuver TOML file or built-in name (default: ISO 7401 step steer). Built-ins:
    /// iso7401_step, iso7401_sine, iso7401_pulse, fmvss126_sis,
    /// fmvss126_sine_with_dwell, iso4138_circle, iso3888_2_lane_change.
    #[arg(long)]
    maneuver: Option<String>,
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long)]
    vehicle: Option<PathBuf>,
    /// Signal mapping TOML (default: the embedded deploy/rig/plant-map.toml).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc).
    #[arg(long)]
    dbc: Option<PathBuf>,
    /// Loop period [us].
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Run length [s] (default: the maneuver's duration).
    #[arg(long)]
    duration: Option<f64>,
    /// Run the loop SCHED_FIFO at this priority (1..=99).
    #[arg(long, value_name = "N")]
    rt_priority: Option<i32>,
    /// Pin the loop to this CPU.
    #[arg(long, value_name = "K")]
    cpu: Option<usize>,
    /// What to do when a period overruns.
    #[arg(long, value_enum, default_value = "skip")]
    overrun: Overrun,
    /// Take brakes from the maneuver, not from the CAN brake requests.
    #[arg(long)]
    open_loop: bool,
    /// Sensor model TOML (seed; offset, noise_std, delay_s per signal, SI units)
    /// applied between the model and the sensor frames.
    #[arg(long, value_name = "FILE")]
    sensors: Option<PathBuf>,
    /// Write trace.csv, summary.json (and frames.log with --sim) here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// Runs a `bench rig` subcommand.
pub fn run(cmd: RigCommand) -> Result<ExitCode> {
    output::finish(match cmd {
        RigCommand::Plant(args) => run_plant_cmd(args),
    })
}

fn run_plant_cmd(args: PlantArgs) -> Result<ExitCode> {
    if args.period_us == 0 {
        bail!("--period-us must be at least 1");
    }
    let period = Duration::from_micros(args.period_us);
    let (dbc, _) = load_dbc(args.dbc.as_deref())?;
    let io = load_plant_map(args.map.as_deref(), &dbc, period)?;
    let params = load_vehicle(args.vehicle.as_deref())?;
    let maneuver = load_maneuver(args.maneuver.as_deref())?;
    let (maneuver, _) = rt_plant::sim::resolve(&params, &maneuver)?;
    let duration = args.duration.unwrap_or(maneuver.duration_s);
    if !(duration.is_finite() && duration > 0.0) {
        bail!("--duration must be a positive number of seconds, got {duration}");
    }
    let periods = (duration / period.as_secs_f64()).round() as u64;
    let overrun = match args.overrun {
        Overrun::Warn => OverrunPolicy::Warn,
        Overrun::Skip => OverrunPolicy::Skip,
        Overrun::Stop => OverrunPolicy::Stop,
    };
    let config = LoopConfig {
        period,
        overrun,
        brakes_from_can: !args.open_loop,
    };
    let mut plant = PlantLoop::new(config, io, params, &maneuver);
    if let Some(sensors) = load_sensors(args.sensors.as_deref())? {
        plant = plant.with_sensor_model(&sensors);
    }
    let port = if let Some(iface) = &args.can {
        PlantPort::Can(iface.clone())
    } else if args.loopback {
        PlantPort::Loopback
    } else {
        PlantPort::Sim(dbc.baudrate().unwrap_or(500_000))
    };
    let stop = Arc::new(AtomicBool::new(false));
    crate::signals::stop_on_ctrl_c(&stop, "it will kill the run without files");
    let report = run_plant(
        plant,
        port,
        periods,
        args.out.as_deref(),
        RtRequest {
            priority: args.rt_priority,
            cpu: args.cpu,
        },
        &stop,
        Arc::new(|w: &str| eprintln!("warning: {w}")),
    )?;
    out!("{}", report.summary.to_text());
    outln!(
        "mode {}: {} periods in {:.3} s wall{}",
        report.port.describe(),
        report.summary.timing.periods,
        report.wall_time_s,
        report
            .trace_rows
            .map_or(String::new(), |r| format!(", {r} trace rows"))
    );
    if let Some(dir) = &args.out {
        outln!("files in {}", dir.display());
    }
    match (&report.result, report.stopped_text()) {
        (Err(e), _) => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(1))
        }
        (Ok(_), Some(why)) => {
            eprintln!("{why}");
            Ok(ExitCode::SUCCESS)
        }
        (Ok(_), None) => Ok(ExitCode::SUCCESS),
    }
}
