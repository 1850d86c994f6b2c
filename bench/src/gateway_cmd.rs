//! `bench gateway`: the fault gateway between two CAN branches on SocketCAN, in wall
//! time (`rig::gateway_run`, the one gateway loop of fault-scripts).
//!
//! Script time zero is the moment the gateway starts (`--start-now`, the default), or,
//! with `--start-on ID`, the receive timestamp of the first frame with that id on either
//! branch; until then the gateway forwards everything untouched. `--duration` counts
//! from script time zero. By default the gateway blocks in `ppoll(2)` on both sockets;
//! `--poll-us N` polls every N us instead, `--poll-us 0` spins.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{ArgGroup, Args};
use rig::gateway_run::{GatewayJob, Wake, parse_id, parse_routes, run_gateway};
use rig::inputs::{load_dbc, load_script};
use rig::rt::RtRequest;

use crate::output::{self, out};

/// `bench gateway` options.
#[derive(Args, Debug)]
#[command(group(ArgGroup::new("start").args(["start_on", "start_now"])))]
pub struct GatewayArgs {
    /// Branch B1 interface (e.g. vcan0: the VDC's side).
    #[arg(long, value_name = "IFACE")]
    b1: String,
    /// Branch B2 interface (e.g. vcan1: the sensors' side).
    #[arg(long, value_name = "IFACE")]
    b2: String,
    /// Network DBC the script's names refer to (default: the embedded deploy/rig/bench.dbc).
    #[arg(long, value_name = "FILE")]
    dbc: Option<PathBuf>,
    /// Fault script (TOML, see the fault-scripts crate docs).
    #[arg(long, value_name = "FILE")]
    script: PathBuf,
    /// Seed of the random faults (default: the script's `seed`).
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Write one JSON line per fault action here.
    #[arg(long, value_name = "FILE.jsonl")]
    log: Option<PathBuf>,
    /// Write the end-of-run counters as JSON here.
    #[arg(long, value_name = "FILE.json")]
    summary: Option<PathBuf>,
    /// Stop this many seconds after script time zero (default: run until Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Start script time at the first frame with this id (hex 0x0C2, decimal, or a DBC
    /// message name) on either branch; forward untouched until then.
    #[arg(long, value_name = "FRAME-ID")]
    start_on: Option<String>,
    /// Start script time when the gateway starts (the default).
    #[arg(long)]
    start_now: bool,
    /// Poll the sockets every N us instead of blocking until a frame arrives; 0 spins.
    #[arg(long, value_name = "N")]
    poll_us: Option<u64>,
    /// Routing: `B1->B2=SPEC` or `B2->B1=SPEC`, SPEC one of `all`, `none`,
    /// `only:ID,ID..`, `except:ID,ID..` (ids as for --start-on, `ID/MASK` for a mask).
    /// Default: every frame both ways.
    #[arg(long, value_name = "DIR=SPEC")]
    route: Vec<String>,
    /// Run the gateway thread SCHED_FIFO at this priority (1..=99).
    #[arg(long, value_name = "N")]
    rt_priority: Option<i32>,
    /// Pin the gateway thread to this CPU.
    #[arg(long, value_name = "K")]
    cpu: Option<usize>,
}

/// Runs `bench gateway`.
pub fn run(args: GatewayArgs) -> Result<ExitCode> {
    output::finish(run_gateway_cmd(args))
}

fn run_gateway_cmd(args: GatewayArgs) -> Result<ExitCode> {
    let (dbc, _) = load_dbc(args.dbc.as_deref())?;
    let script = load_script(&args.script, &dbc)?;
    let seed = args.seed.unwrap_or(script.seed);
    let until = match args.duration {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(Duration::from_secs_f64(s)),
        Some(s) => bail!("--duration must be a positive number of seconds, got {s}"),
    };
    let job = GatewayJob {
        routes: parse_routes(&args.route, &dbc)?,
        start_on: match &args.start_on {
            Some(text) => Some(parse_id(text, &dbc).context("--start-on")?),
            None => None,
        },
        b1: args.b1.clone(),
        b2: args.b2.clone(),
        script,
        seed,
        until,
        wake: match args.poll_us {
            None => Wake::Event,
            Some(0) => Wake::Spin,
            Some(us) => Wake::Period(Duration::from_micros(us)),
        },
        log: args.log.clone(),
        rt: RtRequest {
            priority: args.rt_priority,
            cpu: args.cpu,
        },
    };
    let stop = Arc::new(AtomicBool::new(false));
    crate::signals::stop_on_ctrl_c(&stop, "it will end the run without a summary");
    let script_path = args.script.display().to_string();
    let report = run_gateway(job, &stop, &mut |job, clock_read, clocksource| {
        if clock_read > Duration::from_micros(1) {
            eprintln!(
                "warning: one clock reading costs {:.1} us (clocksource {clocksource}); \
                 the gateway reads the clock several times per frame",
                clock_read.as_secs_f64() * 1e6
            );
        }
        eprintln!(
            "gateway: B1 {} <-> B2 {}, script {script_path} ({} faults, seed {}), {}",
            job.b1,
            job.b2,
            job.script.faults.len(),
            job.seed,
            match &args.start_on {
                Some(id) => format!("script time starts at the first frame {id}"),
                None => "script time starts now".to_string(),
            }
        );
    })?;
    for what in &report.rt.refused {
        eprintln!("warning: {what}; running without it");
    }
    out!("{}", report.text());
    if let Some(path) = &args.summary {
        report.write_summary(path)?;
    }
    match &report.end {
        Err(e) => {
            eprintln!("error: {e}; gateway stopped");
            Ok(ExitCode::from(1))
        }
        Ok(fault_scripts::RunEnd::Stopped) => {
            eprintln!("stopped by Ctrl-C");
            Ok(ExitCode::SUCCESS)
        }
        Ok(_) => Ok(ExitCode::SUCCESS),
    }
}
