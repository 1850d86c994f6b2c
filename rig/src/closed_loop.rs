//! The one closed loop of the rig: the plant on branch B2, the emulated VDC on branch
//! B1, the fault gateway joining them at connector C1, over any ports and any clock.
//!
//! Each plant period `k` (deadline `k * period`), from one thread, in a fixed order:
//! the plant runs its period (it sleeps to the deadline, drains its port, steps the
//! model, sends the sensor frames due), then the gateway steps (forwards what has
//! arrived on either branch, sends delayed and injected frames due), then the VDC node
//! drains its port and runs its control step when its own cycle is due. The gateway and
//! the VDC are given the same `now`, read once after the plant's period.
//!
//! On the simulated buses ([`crate::SimRig`]) this runs in virtual time: a frame takes
//! its transmission time on the bus, so it reaches the next part at the next period and
//! each gateway hop adds one plant period of latency; same inputs and seed give the
//! same bytes. On SocketCAN ([`crate::can_rig`]) the same loop runs in wall time; one
//! thread keeps the timing honest without locks, and the gateway polled once per plant
//! period adds up to one period per hop, as on the simulated bus.
//!
//! Script time zero is the maneuver's t = 0: the clock's epoch (on the simulated bus
//! exactly the plant's period 0; on SocketCAN period 0 starts microseconds after it).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use can_port::{CanPort, Clock, PortCounters};
use fault_scripts::{Counters, Engine, FaultSink, Gateway, GatewayStats};
use rt_plant::ecu::vdc_node::NodeStats;
use rt_plant::ecu::{VdcNode, VdcOutput};
use rt_plant::plant_loop::{LoopError, PlantLoop, Record};

/// One VDC control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VdcStep {
    /// When it ran (clock time).
    pub t: Duration,
    /// What it decided.
    pub out: VdcOutput,
}

/// The parts of a rig run, before they are put on ports.
pub struct RigParts {
    /// The plant (vehicle model, driver, hydraulic unit, signal mapping).
    pub plant: PlantLoop,
    /// The emulated VDC (`None`: nothing answers on B1, or a real ECU does).
    pub vdc: Option<VdcNode>,
    /// The gateway's fault engine (an empty script passes everything).
    pub engine: Engine,
    /// Plant periods to run.
    pub periods: u64,
}

/// What the loop produced, with the counters of the rig's parts after the run.
#[derive(Debug, Clone)]
pub struct LoopOutcome {
    /// The plant's record of every period run.
    pub records: Vec<Record>,
    /// Every VDC control step.
    pub vdc_steps: Vec<VdcStep>,
    /// The VDC node's frame counts (when there is a VDC).
    pub vdc_stats: Option<NodeStats>,
    /// What the gateway did.
    pub gateway: GatewayStats,
    /// The fault engine's counts per direction (B1->B2, B2->B1).
    pub faults: [Counters; 2],
    /// The gateway's ports (B1, B2).
    pub gateway_ports: [PortCounters; 2],
    /// The plant's port.
    pub plant_port: PortCounters,
    /// The VDC's port.
    pub vdc_port: PortCounters,
    /// Why the loop stopped early, if a part failed.
    pub error: Option<String>,
    /// Whether the stop flag ended the run.
    pub interrupted: bool,
}

impl LoopOutcome {
    /// VDC steps that intervened.
    pub fn vdc_interventions(&self) -> usize {
        self.vdc_steps.iter().filter(|s| s.out.intervention).count()
    }

    /// VDC steps run degraded (sensor timeouts, implausible inputs).
    pub fn vdc_degraded(&self) -> usize {
        self.vdc_steps.iter().filter(|s| s.out.degraded).count()
    }

    /// The longest time between two VDC steps [s] (a stalled host shows here).
    pub fn max_vdc_step_gap(&self) -> f64 {
        self.vdc_steps
            .windows(2)
            .map(|w| (w[1].t - w[0].t).as_secs_f64())
            .fold(0.0, f64::max)
    }

    /// Frames forwarded in direction `d` (index 0: B1->B2): sent on the destination
    /// branch by the engine, injections not counted.
    pub fn forwarded(&self, d: usize) -> u64 {
        self.faults[d].forwarded + self.gateway.before_start[d]
    }
}

/// The rig's ports: the plant's (B2), the VDC's (B1), and the gateway's two.
pub struct RigPorts<PP, PV, G1, G2> {
    /// The plant's port on B2.
    pub plant: PP,
    /// The VDC's port on B1.
    pub vdc: PV,
    /// The gateway's port on B1.
    pub gateway_b1: G1,
    /// The gateway's port on B2.
    pub gateway_b2: G2,
}

/// Runs the rig's loop for `parts.periods` periods (or until `stop`), then, with a
/// VDC and `release`, sends its zero-pressure release request and lets the gateway
/// forward it for `release` more. Returns the plant (for its summary) and the outcome.
pub fn drive<C, PP, PV, G1, G2, S>(
    clock: &mut C,
    parts: RigParts,
    ports: RigPorts<PP, PV, G1, G2>,
    sink: &mut S,
    stop: &AtomicBool,
    release: Option<Duration>,
) -> (PlantLoop, LoopOutcome)
where
    C: Clock,
    PP: CanPort,
    PV: CanPort,
    G1: CanPort,
    G2: CanPort,
    S: FaultSink,
{
    let RigParts {
        mut plant,
        vdc: mut node,
        engine,
        periods,
    } = parts;
    let RigPorts {
        plant: mut plant_port,
        vdc: mut vdc_port,
        gateway_b1,
        gateway_b2,
    } = ports;
    let mut gateway = Gateway::new(gateway_b1, gateway_b2, engine, Default::default());
    // Room for every record: the plant never blocks on a full channel.
    let (tx, rx) = crossbeam_channel::bounded::<Record>(periods as usize + 1);
    let mut steps = Vec::with_capacity(periods as usize / 10 + 1);
    let mut error = None;
    for _ in 0..periods {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        match plant.run(clock, &mut plant_port, 1, Some(&tx), stop) {
            Ok(_) => {}
            Err(
                e @ (LoopError::InterfaceDown { .. }
                | LoopError::Overrun { .. }
                | LoopError::MissedDeadline { .. }),
            ) => {
                error = Some(format!("plant: {e}"));
                break;
            }
        }
        let now = clock.now();
        if let Err(e) = gateway.step(now, sink) {
            error = Some(format!("gateway: {e}"));
            break;
        }
        if let Some(node) = node.as_mut() {
            match node.run_port(&mut vdc_port, now) {
                Ok(Some(out)) => steps.push(VdcStep { t: now, out }),
                Ok(None) => {}
                Err(e) => {
                    error = Some(format!("VDC port: {e}"));
                    break;
                }
            }
        } else {
            // Nothing listens on B1 but its queue must not fill up.
            while let Ok(Some(_)) = vdc_port.try_recv() {}
        }
    }
    drop(tx);
    // Release: a zero-pressure brake request, forwarded to the plant's branch, so the
    // hydraulic unit lets go now rather than at its own timeout.
    if let (Some(node), Some(window)) = (node.as_mut(), release) {
        let frame = node.release_frame();
        if vdc_port.try_send(&frame).is_ok() {
            let until = clock.now() + window;
            while clock.now() < until {
                let next = clock.now() + Duration::from_micros(500);
                clock.sleep_until(next);
                if gateway.step(clock.now(), sink).is_err() {
                    break;
                }
            }
        }
    }
    let (g1, g2) = gateway.ports();
    let outcome = LoopOutcome {
        interrupted: stop.load(Ordering::Relaxed),
        records: rx.try_iter().collect(),
        vdc_steps: steps,
        vdc_stats: node.as_ref().map(VdcNode::stats),
        gateway: gateway.stats().clone(),
        faults: gateway.engine().counters_by_direction(),
        gateway_ports: [g1.counters(), g2.counters()],
        plant_port: plant_port.counters(),
        vdc_port: vdc_port.counters(),
        error,
    };
    (plant, outcome)
}
