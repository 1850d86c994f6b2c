//! `bench ecu ...`: the emulated ECUs. `bench ecu vdc` runs the VDC as a node on a
//! SocketCAN interface in wall time; `bench ecu sim` runs vehicle + driver + VDC +
//! ABS in-process in virtual time (every VDC input through a rig-DBC frame);
//! `bench ecu fmvss126` runs the standard's sine-with-dwell series without and with
//! the VDC and prints the criteria.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use can_port::{CanPort, Clock, SocketCanPort, WallClock};
use clap::{Args, Subcommand};
use rt_plant::Maneuver;
use rt_plant::ecu::closed_loop::{self, ClosedLoopOptions, ClosedLoopRun, Withhold};
use rt_plant::ecu::fmvss;
use rt_plant::ecu::sensors::SensorParams;
use rt_plant::ecu::vdc::VdcOutput;
use rt_plant::ecu::{AbsParams, VdcNode, VdcParams};
use rt_plant::maneuver::SteerSpec;
use rt_plant::metrics;
use rt_plant::params::VehicleParams;

use crate::inputs::{load_dbc, load_maneuver, load_vehicle};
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
    /// with 0x, or decimal), e.g. 0x130:1.3:1.6. Repeatable.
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

fn load_vdc(path: Option<&Path>) -> Result<VdcParams> {
    Ok(match path {
        Some(p) => VdcParams::from_file(p)?,
        None => VdcParams::default(),
    })
}

const STEP_CSV_HEADER: &str = "t_s,mode,active,intervention,degraded,missing_bits,held_bits,\
yaw_rate_target_rad_s,yaw_rate_rad_s,steer_sw_rad,speed_m_s,sideslip_rad,yaw_moment_nm,\
brake_fl_pa,brake_fr_pa,brake_rl_pa,brake_rr_pa";

fn step_csv_line(t: f64, o: &VdcOutput, line: &mut String) {
    use std::fmt::Write as _;
    let u = &o.used;
    let _ = writeln!(
        line,
        "{t},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        o.mode.raw(),
        u8::from(o.active),
        u8::from(o.intervention),
        u8::from(o.degraded),
        o.missing.bits(),
        o.held.bits(),
        o.yaw_rate_target,
        u.yaw_rate,
        u.steer_sw,
        u.speed,
        u.sideslip,
        u.yaw_moment,
        o.brake_pa[0],
        o.brake_pa[1],
        o.brake_pa[2],
        o.brake_pa[3]
    );
}

fn run_vdc(args: VdcArgs) -> Result<ExitCode> {
    let (dbc, dbc_name) = load_dbc(args.dbc.as_deref())?;
    let params = load_vdc(args.params.as_deref())?;
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration must be a positive number of seconds, got {d}");
    }
    let mut node = VdcNode::new(&dbc, &dbc_name, params.clone())?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("warning: cannot catch Ctrl-C ({e}); it will kill the ECU without release");
        }
    }
    // Step records go to a writer thread through a bounded channel: the control loop
    // never blocks on the file; what does not fit is counted.
    let (log_tx, writer) = match &args.log {
        Some(path) => {
            let file =
                File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            let (tx, rx) = crossbeam_channel::bounded::<(f64, VdcOutput)>(4096);
            let path = path.clone();
            let handle = std::thread::Builder::new()
                .name("vdc-log".into())
                .spawn(move || -> Result<u64> {
                    let mut out = BufWriter::new(file);
                    writeln!(out, "{STEP_CSV_HEADER}")?;
                    let mut line = String::with_capacity(256);
                    let mut rows = 0;
                    for (t, o) in rx.iter() {
                        line.clear();
                        step_csv_line(t, &o, &mut line);
                        out.write_all(line.as_bytes())
                            .with_context(|| format!("writing {}", path.display()))?;
                        rows += 1;
                    }
                    out.flush()?;
                    Ok(rows)
                })
                .context("cannot start the log writer thread")?;
            (Some(tx), Some(handle))
        }
        None => (None, None),
    };

    let mut clock = WallClock::new();
    // The port error's text names the interface and the OS error already (with `?` the
    // OS error would be printed twice, once more as the source).
    let mut port = SocketCanPort::open_default(&args.can, clock.epoch())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let cycle = node.cycle();
    let end = args.duration.map(Duration::from_secs_f64);
    outln!(
        "VDC on {} ({}), cycle {} ms, DBC {dbc_name}; Ctrl-C stops",
        args.can,
        params.name,
        cycle.as_secs_f64() * 1e3
    );
    let mut deadline = clock.now();
    let mut log_dropped = 0u64;
    let mut interventions = 0u64;
    let mut degraded_steps = 0u64;
    let mut failure = None;
    while !stop.load(Ordering::Relaxed) {
        let now = clock.now();
        if end.is_some_and(|e| now >= e) {
            break;
        }
        match node.run_port(&mut port, now) {
            Ok(Some(out)) => {
                interventions += u64::from(out.intervention);
                degraded_steps += u64::from(out.degraded);
                if let Some(tx) = &log_tx
                    && tx.try_send((now.as_secs_f64(), out)).is_err()
                {
                    log_dropped += 1;
                }
            }
            Ok(None) => {}
            Err(e) => {
                failure = Some(e);
                break;
            }
        }
        deadline += cycle;
        if deadline < clock.now() {
            deadline = clock.now();
        }
        clock.sleep_until(deadline);
    }
    // Release: one brake request with zero pressures, so the hydraulic unit lets go
    // now rather than at its own timeout.
    let release = node.release_frame();
    let released = port.try_send(&release).is_ok();
    drop(log_tx);
    let rows = match writer {
        Some(h) => Some(
            h.join()
                .map_err(|_| anyhow::anyhow!("the log writer thread panicked"))??,
        ),
        None => None,
    };
    let s = node.stats();
    let c = port.counters();
    outln!(
        "steps {}, intervening {interventions}, degraded {degraded_steps}; frames accepted {}, \
         bad checksum {}, bad counter {}, invalid {}, short {}; sent {}, send dropped {}; \
         port sent {} received {}; release {}",
        s.steps,
        s.accepted,
        s.bad_checksum,
        s.bad_counter,
        s.invalid,
        s.bad_length,
        s.sent,
        s.send_dropped,
        c.sent,
        c.received,
        if released { "sent" } else { "NOT sent" }
    );
    if let Some(rows) = rows {
        outln!("log: {rows} rows, {log_dropped} dropped");
    }
    if let Some(e) = failure {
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

/// Resolves a sine with dwell given as an amplitude factor with the FMVSS 126 angle
/// of [`fmvss::reference_angle`].
fn resolve(params: &VehicleParams, maneuver: Maneuver) -> Result<(Maneuver, Option<f64>)> {
    if let SteerSpec::SineWithDwell {
        amplitude_factor: Some(factor),
        ..
    } = maneuver.steer
    {
        let a = fmvss::reference_angle(params)
            .context("the slowly increasing steer never reached 0.3 g")?;
        return Ok((fmvss::sine_with_dwell(factor * a.to_degrees()), Some(a)));
    }
    Ok((maneuver, None))
}

fn print_indicators(label: &str, run: &ClosedLoopRun) {
    let p = metrics::paper_indicators(&run.trace);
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
    let params = load_vehicle(args.vehicle.as_deref())?;
    let (dbc, dbc_name) = load_dbc(args.dbc.as_deref())?;
    let (maneuver, reference) = resolve(&params, load_maneuver(args.maneuver.as_deref())?)?;
    let sensors = match &args.sensors {
        Some(p) => SensorParams::from_file(p)?,
        None => SensorParams::default(),
    };
    let options = ClosedLoopOptions {
        vdc: if args.no_vdc {
            None
        } else {
            Some(load_vdc(args.vdc_params.as_deref())?)
        },
        abs: if args.no_abs {
            None
        } else {
            Some(match &args.abs_params {
                Some(p) => AbsParams::from_file(p)?,
                None => AbsParams::default(),
            })
        },
        sensors,
        withhold: args
            .withhold
            .iter()
            .map(|w| parse_withhold(w))
            .collect::<Result<_>>()?,
    };
    let run = closed_loop::run(&params, &maneuver, &options, &dbc, &dbc_name)?;
    rt_plant::sim::check_finite(&run.trace)?;
    outln!("vehicle:  {}", params.name);
    outln!("maneuver: {}", maneuver.name);
    if let Some(a) = reference {
        outln!("FMVSS 126 reference angle A: {:.2} deg", a.to_degrees());
    }
    outln!(
        "ECUs: VDC {}, ABS {}; withheld-frame windows: {}",
        if options.vdc.is_some() { "on" } else { "off" },
        if options.abs.is_some() { "on" } else { "off" },
        options.withhold.len()
    );
    print_indicators("paper indicators:", &run);
    let cycles = run.ecu.len();
    let count = |f: &dyn Fn(&VdcOutput) -> bool| run.ecu.iter().filter(|s| f(&s.vdc)).count();
    outln!(
        "VDC: intervening {} of {cycles} cycles, degraded {}, peak request {:.1} bar",
        count(&|o| o.intervention),
        count(&|o| o.degraded),
        run.ecu
            .iter()
            .flat_map(|s| s.vdc.brake_pa)
            .fold(0.0f64, f64::max)
            / 1e5
    );
    outln!(
        "ABS: slip control in {} cycles",
        run.ecu.iter().filter(|s| s.abs_active).count()
    );
    if let SteerSpec::SineWithDwell { .. } = maneuver.steer
        && let Some(a) = reference.or_else(|| fmvss::reference_angle(&params))
        && let Some(r) = fmvss::evaluate(&run.trace, &maneuver, a)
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
        crate::plant_cmd::print_gates(&run.trace, gates);
    }
    if let Some(path) = &args.out {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = BufWriter::new(file);
        run.trace
            .write_csv(&mut w)
            .and_then(|()| w.flush())
            .with_context(|| format!("cannot write {}", path.display()))?;
        outln!("trace written to {}", path.display());
    }
    if let Some(path) = &args.ecu_out {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = BufWriter::new(file);
        writeln!(w, "{STEP_CSV_HEADER}")?;
        let mut line = String::new();
        for s in &run.ecu {
            line.clear();
            step_csv_line(s.t, &s.vdc, &mut line);
            w.write_all(line.as_bytes())?;
        }
        w.flush()
            .with_context(|| format!("cannot write {}", path.display()))?;
        outln!("VDC steps written to {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_fmvss(args: FmvssArgs) -> Result<ExitCode> {
    let params = load_vehicle(args.vehicle.as_deref())?;
    let vdc = load_vdc(args.vdc_params.as_deref())?;
    let (dbc, dbc_name) = load_dbc(None)?;
    let a = fmvss::reference_angle(&params)
        .context("the slowly increasing steer never reached 0.3 g")?;
    outln!("vehicle: {}", params.name);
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
    let directions: &[f64] = if args.both_directions {
        &[1.0, -1.0]
    } else {
        &[1.0]
    };
    let mut all_pass_with = true;
    let mut any_fail_without = false;
    for factor in fmvss::amplitude_series(a) {
        for &sign in directions {
            let m = fmvss::sine_with_dwell(sign * factor * a.to_degrees());
            for (tag, vdc) in [("no VDC", None), ("VDC", Some(vdc.clone()))] {
                let with = vdc.is_some();
                let options = ClosedLoopOptions {
                    vdc,
                    abs: Some(AbsParams::default()),
                    ..ClosedLoopOptions::default()
                };
                let run = closed_loop::run(&params, &m, &options, &dbc, &dbc_name)?;
                rt_plant::sim::check_finite(&run.trace)?;
                let r =
                    fmvss::evaluate(&run.trace, &m, a).context("not a sine-with-dwell trace")?;
                if with {
                    all_pass_with &= r.pass();
                } else {
                    any_fail_without |= !r.pass();
                }
                outln!(
                    "{tag:<7} {:>6.2} {:>8.1} {:>10.2} {:>8.1}% {:>8.1}% {:>7.2}m  {}",
                    sign * r.factor,
                    sign * r.amplitude_deg,
                    r.first_peak_deg_s,
                    100.0 * r.ratio_1_00,
                    100.0 * r.ratio_1_75,
                    r.displacement_m,
                    if r.pass() { "pass" } else { "FAIL" }
                );
            }
        }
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
