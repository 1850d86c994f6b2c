//! `bench run`: the default rig in closed loop (`rig::run`): the plant on branch B2,
//! the emulated VDC on branch B1, the fault gateway at connector C1, on two simulated
//! buses in virtual time (`--sim`, the default) or on SocketCAN in wall time.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Result, bail};
use clap::Args;
use fault_scripts::Script;
use rig::RigSetup;
use rig::inputs::{load_dbc, load_maneuver, load_script, load_vehicle};
use rig::run::Mode;

use crate::output::{self, out, outln};

/// `bench run` options.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The simulated buses in virtual time (the default).
    #[arg(long, conflicts_with_all = ["b1", "b2"])]
    sim: bool,
    /// Branch B1 interface (the VDC's side), e.g. vcan0; needs --b2.
    #[arg(long, value_name = "IFACE", requires = "b2")]
    b1: Option<String>,
    /// Branch B2 interface (the plant's side), e.g. vcan1; needs --b1.
    #[arg(long, value_name = "IFACE", requires = "b1")]
    b2: Option<String>,
    /// Maneuver TOML file or built-in name (default: ISO 7401 step steer).
    #[arg(long, value_name = "FILE|NAME")]
    maneuver: Option<String>,
    /// Fault script for the gateway (default: pass everything through).
    #[arg(long, value_name = "FAULTS.toml")]
    script: Option<PathBuf>,
    /// Network DBC (default: the embedded deploy/rig/bench.dbc). The emulated VDC needs
    /// the rig's messages; with real ECUs on another network, give their DBC, the
    /// plant's --map for it, and --no-vdc.
    #[arg(long, value_name = "FILE.dbc")]
    dbc: Option<PathBuf>,
    /// The plant's signal mapping (default: the embedded deploy/rig/plant-map.toml).
    #[arg(long, value_name = "FILE.toml")]
    map: Option<PathBuf>,
    /// Vehicle parameter TOML (default: the embedded BMW 320i).
    #[arg(long, value_name = "FILE.toml")]
    vehicle: Option<PathBuf>,
    /// Seed of the script's random faults (default: the script's `seed`).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Run without the VDC (the car alone; nothing answers on B1).
    #[arg(long)]
    no_vdc: bool,
    /// Write trace.csv, vdc.csv, faults.jsonl (with --script) and summary.json here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Plant period [us].
    #[arg(long, value_name = "N", default_value_t = 1000)]
    period_us: u64,
    /// On CAN: run the rig's loop (plant, gateway, VDC) SCHED_FIFO at this priority
    /// (1..=99), with memory locked. Virtual time needs none of it.
    #[arg(long, value_name = "N", requires = "b1", conflicts_with = "sim")]
    rt_priority: Option<i32>,
    /// On CAN: pin the rig's loop to this CPU.
    #[arg(long, value_name = "K", requires = "b1", conflicts_with = "sim")]
    cpu: Option<usize>,
}

/// Runs `bench run`.
pub fn run(args: RunArgs) -> Result<ExitCode> {
    output::finish(run_rig(args))
}

fn run_rig(args: RunArgs) -> Result<ExitCode> {
    if args.period_us == 0 {
        bail!("--period-us must be at least 1");
    }
    let period = Duration::from_micros(args.period_us);
    let network = load_dbc(args.dbc.as_deref())?;
    let mut setup = RigSetup::new(
        network,
        args.map.as_deref(),
        load_vehicle(args.vehicle.as_deref())?,
        load_maneuver(args.maneuver.as_deref())?,
        period,
    )?;
    if args.no_vdc {
        setup.vdc = None;
    }
    let (script, seed) = match &args.script {
        Some(path) => {
            let script = load_script(path, &setup.dbc)?;
            let seed = args.seed.unwrap_or(script.seed);
            (script, seed)
        }
        None => (Script::empty(), args.seed.unwrap_or(0)),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let (mode, rt) = match (&args.b1, &args.b2) {
        (Some(b1), Some(b2)) => {
            crate::signals::stop_on_ctrl_c(&stop, "it will end the run without files");
            // After the Ctrl-C thread exists: it stays an ordinary time-shared thread.
            let rt = crate::realtime(args.rt_priority, args.cpu);
            (
                Mode::Can {
                    b1: b1.clone(),
                    b2: b2.clone(),
                },
                Some(rt),
            )
        }
        _ => (Mode::Sim, None),
    };
    let mut report = rig::run::run(&setup, &script, args.script.as_deref(), seed, mode, &stop)?;
    report.rt = rt;
    out!("{}", report.text());
    if let Some(dir) = &args.out {
        report.write_files(dir)?;
        outln!("files in {}", dir.display());
    }
    if let Some(e) = &report.outcome.error {
        eprintln!("error: {e}");
        return Ok(ExitCode::from(1));
    }
    if report.outcome.interrupted && stop.load(Ordering::Relaxed) {
        eprintln!("stopped by Ctrl-C");
    }
    Ok(ExitCode::SUCCESS)
}
