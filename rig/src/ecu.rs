//! The emulated ECUs as the bench runs them: the VDC as a node on a CAN interface in
//! wall time (`bench ecu vdc`), and the closed-loop runs of the ECUs with the vehicle
//! (`bench ecu sim`, the FMVSS 126 series), which are runs of the one rig loop on the
//! simulated buses ([`crate::RigSetup::run_sim`]).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use can_port::{CanPort, Clock, PortCounters, PortError, SocketCanPort, WallClock};
use fault_scripts::{NullSink, Script};
use rt_plant::Maneuver;
use rt_plant::ecu::fmvss::{self, SwdResult};
use rt_plant::ecu::sensors::SensorParams;
use rt_plant::ecu::vdc_node::NodeStats;
use rt_plant::ecu::{AbsParams, VdcNode, VdcOutput, VdcParams};
use rt_plant::params::VehicleParams;

use crate::error::{Result, RigError};
use crate::files::{VDC_CSV_HEADER, vdc_csv_line};
use crate::inputs;
use crate::sim::{RigSetup, SimRun};

/// The plant period of a closed-loop ECU run: the maneuver's own step (whole
/// microseconds, at least one).
pub fn maneuver_period(maneuver: &Maneuver) -> Duration {
    Duration::from_micros(((maneuver.step_s * 1e6).round() as u64).max(1))
}

/// The rig of a closed-loop ECU run: `network` (DBC and name), the embedded plant
/// mapping, `vehicle`, `maneuver` (resolved here) at its own step, and the ECUs and
/// sensor models given.
pub fn ecu_setup(
    network: (dbc::Dbc, String),
    vehicle: VehicleParams,
    maneuver: Maneuver,
    vdc: Option<VdcParams>,
    abs: Option<AbsParams>,
    sensors: Option<SensorParams>,
) -> Result<RigSetup> {
    let period = maneuver_period(&maneuver);
    let mut setup = RigSetup::new(network, None, vehicle, maneuver, period)?;
    setup.vdc = vdc;
    setup.abs = abs;
    setup.sensors = sensors;
    // The VDC's calibration is the caller's: check it builds a node now.
    setup.vdc_node()?;
    Ok(setup)
}

/// One closed-loop run of `setup` through `script`; its trace must stay finite.
pub fn run_closed_loop(setup: &RigSetup, script: &Script) -> Result<SimRun> {
    let run = setup.run_sim(script, script.seed, &AtomicBool::new(false), &mut NullSink)?;
    if let Some(e) = &run.outcome.error {
        return Err(RigError::Invalid(e.clone()));
    }
    rt_plant::sim::check_finite(&run.trace())?;
    Ok(run)
}

/// One run of the FMVSS 126 series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesRun {
    /// The amplitude as a multiple of the reference angle, signed (negative: steering
    /// right first).
    pub factor: f64,
    /// Whether the VDC was on.
    pub vdc: bool,
    /// The criteria.
    pub result: SwdResult,
}

/// The FMVSS 126 series: the sine with dwell at 80 km/h over the standard's amplitudes
/// (1.5 A up to 6.5 A), each without and with the VDC (`vdc`), both with the ABS;
/// `both_directions` also steers right first. Returns the reference angle A [rad] and
/// the runs, in order.
pub fn fmvss126_series(
    vehicle: &VehicleParams,
    vdc: &VdcParams,
    both_directions: bool,
) -> Result<(f64, Vec<SeriesRun>)> {
    let a = fmvss::reference_angle(vehicle).ok_or(rt_plant::sim::RunError::ReferenceNotReached)?;
    let directions: &[f64] = if both_directions {
        &[1.0, -1.0]
    } else {
        &[1.0]
    };
    let mut runs = Vec::new();
    for factor in fmvss::amplitude_series(a) {
        for &sign in directions {
            let m = fmvss::sine_with_dwell(sign * factor * a.to_degrees());
            for with_vdc in [false, true] {
                let setup = ecu_setup(
                    inputs::load_dbc(None)?,
                    vehicle.clone(),
                    m.clone(),
                    with_vdc.then(|| vdc.clone()),
                    Some(AbsParams::default()),
                    None,
                )?;
                let run = run_closed_loop(&setup, &Script::empty())?;
                let result = fmvss::evaluate(&run.trace(), &m, a)
                    .ok_or_else(|| RigError::Invalid("not a sine-with-dwell trace".into()))?;
                runs.push(SeriesRun {
                    factor: sign * factor,
                    vdc: with_vdc,
                    result,
                });
            }
        }
    }
    Ok((a, runs))
}

/// What a VDC node run on CAN did.
#[derive(Debug)]
pub struct NodeReport {
    /// The node's frame counts.
    pub stats: NodeStats,
    /// The port's counters.
    pub port: PortCounters,
    /// Steps that intervened.
    pub interventions: u64,
    /// Steps run degraded.
    pub degraded: u64,
    /// Whether the zero-pressure release request went out at the end.
    pub released: bool,
    /// Log rows written (with a log).
    pub log_rows: Option<u64>,
    /// Log rows the writer had no room for.
    pub log_dropped: u64,
    /// The port failure that ended the run, if one did.
    pub failure: Option<PortError>,
}

/// A VDC node on SocketCAN interface `iface` in wall time, ready to run.
pub struct VdcOnCan {
    node: VdcNode,
    port: SocketCanPort,
    clock: WallClock,
}

impl VdcOnCan {
    /// Opens `iface` for a VDC of `params` on network `dbc` (named `dbc_name`).
    pub fn open(dbc: &dbc::Dbc, dbc_name: &str, params: VdcParams, iface: &str) -> Result<Self> {
        let node = VdcNode::new(dbc, dbc_name, params)?;
        let clock = WallClock::new();
        let port = SocketCanPort::open_default(iface, clock.epoch())
            .map_err(|e| RigError::port(iface, e))?;
        Ok(VdcOnCan { node, port, clock })
    }

    /// The node's control cycle.
    pub fn cycle(&self) -> Duration {
        self.node.cycle()
    }

    /// Runs the node on its cycle until `duration` (from now) or `stop`; with `log`, one
    /// CSV line per step goes to a writer thread (the control loop never blocks on the
    /// file; what does not fit is counted). At the end one brake request with zero
    /// pressures goes out, so the hydraulic unit lets go now rather than at its own
    /// timeout.
    pub fn run(
        mut self,
        duration: Option<Duration>,
        stop: &AtomicBool,
        log: Option<&Path>,
    ) -> Result<NodeReport> {
        let (log_tx, writer) = match log {
            Some(path) => {
                let (tx, handle) = spawn_step_log(path.to_path_buf())?;
                (Some(tx), Some(handle))
            }
            None => (None, None),
        };
        let cycle = self.node.cycle();
        let end = duration.map(|d| self.clock.now().saturating_add(d));
        let mut deadline = self.clock.now();
        let mut report = NodeReport {
            stats: NodeStats::default(),
            port: PortCounters::default(),
            interventions: 0,
            degraded: 0,
            released: false,
            log_rows: None,
            log_dropped: 0,
            failure: None,
        };
        while !stop.load(Ordering::Relaxed) {
            let now = self.clock.now();
            if end.is_some_and(|e| now >= e) {
                break;
            }
            match self.node.run_port(&mut self.port, now) {
                Ok(Some(out)) => {
                    report.interventions += u64::from(out.intervention);
                    report.degraded += u64::from(out.degraded);
                    if let Some(tx) = &log_tx
                        && tx.try_send((now.as_secs_f64(), out)).is_err()
                    {
                        report.log_dropped += 1;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    report.failure = Some(e);
                    break;
                }
            }
            deadline += cycle;
            if deadline < self.clock.now() {
                deadline = self.clock.now();
            }
            self.clock.sleep_until(deadline);
        }
        let release = self.node.release_frame();
        report.released = self.port.try_send(&release).is_ok();
        drop(log_tx);
        if let Some(h) = writer {
            report.log_rows = Some(
                h.join()
                    .map_err(|_| RigError::Invalid("the log writer thread panicked".into()))??,
            );
        }
        report.stats = self.node.stats();
        report.port = self.port.counters();
        Ok(report)
    }
}

type StepSender = crossbeam_channel::Sender<(f64, VdcOutput)>;

/// The step log's writer thread.
fn spawn_step_log(path: PathBuf) -> Result<(StepSender, JoinHandle<Result<u64>>)> {
    let file = File::create(&path).map_err(|e| RigError::write(&path, e))?;
    let (tx, rx) = crossbeam_channel::bounded::<(f64, VdcOutput)>(4096);
    let handle = std::thread::Builder::new()
        .name("vdc-log".into())
        .spawn(move || -> Result<u64> {
            let failed = |e| RigError::write(&path, e);
            let mut out = BufWriter::new(file);
            writeln!(out, "{VDC_CSV_HEADER}").map_err(failed)?;
            let mut line = String::with_capacity(256);
            let mut rows = 0;
            for (t, o) in rx.iter() {
                line.clear();
                vdc_csv_line(t, &o, &mut line);
                out.write_all(line.as_bytes()).map_err(failed)?;
                rows += 1;
            }
            out.flush().map_err(failed)?;
            Ok(rows)
        })
        .map_err(|e| RigError::Invalid(format!("cannot start the log writer thread: {e}")))?;
    Ok((tx, handle))
}
