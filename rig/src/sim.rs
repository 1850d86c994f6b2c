//! The rig on two simulated buses in virtual time: the same plant, gateway and VDC code
//! as on vcan or a bench, driven by one [`SimClock`]. A run is a pure function of the
//! setup, the script and the seed: same inputs, same bytes.
//!
//! Every closed-loop run of the bench goes through here: `bench run --sim`, `bench ecu
//! sim`, `bench ecu fmvss126` and every run of a campaign. A connector cut is a fault
//! script on the gateway ([`withhold_script`]), never a shortcut in the transport.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use can_port::{CanFrame, CanPort, NodeOptions, SimBus, SimClock, SimConfig};
use fault_scripts::{Engine, FaultSink, Script};
use rt_plant::Maneuver;
use rt_plant::ecu::sensors::SensorParams;
use rt_plant::ecu::{AbsParams, VdcNode, VdcParams};
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::params::VehicleParams;
use rt_plant::plant_loop::{LoopConfig, OverrunPolicy, PlantLoop, Record};
use rt_plant::trace::{Sample, Trace};

use crate::closed_loop::{LoopOutcome, RigParts, RigPorts, drive};
use crate::error::{Result, RigError};
use crate::inputs::{self, load_plant_map};

/// What a rig is made of: the network, the plant's mapping, the vehicle, the maneuver,
/// the plant period and the ECUs.
#[derive(Debug, Clone)]
pub struct RigSetup {
    /// The network.
    pub dbc: dbc::Dbc,
    /// How errors name the network's file.
    pub dbc_name: String,
    /// The plant's signal mapping file (`None`: the embedded default).
    pub map: Option<PathBuf>,
    /// The vehicle.
    pub vehicle: VehicleParams,
    /// The maneuver, resolved (a sine-with-dwell factor already in degrees).
    pub maneuver: Maneuver,
    /// The FMVSS 126 reference angle [rad] when the maneuver's amplitude was given as
    /// a multiple of it.
    pub reference_angle: Option<f64>,
    /// The plant period.
    pub period: Duration,
    /// The emulated VDC on B1 (`None`: nothing answers there).
    pub vdc: Option<VdcParams>,
    /// The ABS at the plant's hydraulic unit (`None`: no ABS).
    pub abs: Option<AbsParams>,
    /// Sensor models between the vehicle and its sensor frames (`None`: perfect).
    pub sensors: Option<SensorParams>,
    /// Keep every frame on both simulated buses ([`SimRun::bus_frames`]).
    pub record_buses: bool,
}

impl RigSetup {
    /// The default rig: the embedded rig DBC and plant mapping, the default vehicle, the
    /// emulated VDC, no ABS, perfect sensors, a 1 ms plant period, running `maneuver`
    /// (a file or built-in name; `None`: the ISO 7401 step steer).
    pub fn default_rig(maneuver: Option<&str>) -> Result<Self> {
        Self::new(
            inputs::load_dbc(None)?,
            None,
            VehicleParams::default(),
            inputs::load_maneuver(maneuver)?,
            Duration::from_millis(1),
        )
    }

    /// A rig with the VDC and nothing else fitted: `dbc` with its name, a mapping file
    /// (`None`: embedded), the vehicle, the maneuver (resolved here) and the period.
    pub fn new(
        (dbc, dbc_name): (dbc::Dbc, String),
        map: Option<&Path>,
        vehicle: VehicleParams,
        maneuver: Maneuver,
        period: Duration,
    ) -> Result<Self> {
        if period.is_zero() {
            return Err(RigError::Invalid(
                "the plant period must be positive".into(),
            ));
        }
        let (maneuver, reference_angle) = rt_plant::sim::resolve(&vehicle, &maneuver)?;
        let setup = RigSetup {
            dbc,
            dbc_name,
            map: map.map(Path::to_path_buf),
            vehicle,
            maneuver,
            reference_angle,
            period,
            vdc: Some(VdcParams::default()),
            abs: None,
            sensors: None,
            record_buses: false,
        };
        // Checked once here, so a run fails only for what the run itself does.
        setup.plant()?;
        setup.vdc_node()?;
        setup.bitrate()?;
        Ok(setup)
    }

    /// Plant periods of one run (the maneuver's duration).
    pub fn periods(&self) -> u64 {
        (self.maneuver.duration_s / self.period.as_secs_f64()).round() as u64
    }

    /// The simulated buses' bit rate [bit/s]: the DBC's Baudrate, or 500 kbit/s.
    pub fn bitrate(&self) -> Result<u32> {
        let bitrate = self.dbc.baudrate().unwrap_or(500_000);
        SimConfig::classic(bitrate)
            .map_err(|e| RigError::Invalid(format!("{}: the Baudrate: {e}", self.dbc_name)))?;
        Ok(bitrate)
    }

    /// A fresh plant for one run: never skipping a period, so every period has its
    /// record.
    pub fn plant(&self) -> Result<PlantLoop> {
        let io = load_plant_map(self.map.as_deref(), &self.dbc, self.period)?;
        let config = LoopConfig {
            period: self.period,
            overrun: OverrunPolicy::Warn,
            brakes_from_can: true,
        };
        let mut plant = PlantLoop::new(config, io, self.vehicle.clone(), &self.maneuver);
        if let Some(abs) = &self.abs {
            plant = plant.with_abs(abs.clone());
        }
        if let Some(sensors) = &self.sensors {
            plant = plant.with_sensor_model(sensors);
        }
        Ok(plant)
    }

    /// A fresh VDC node for one run (`None` without a VDC).
    pub fn vdc_node(&self) -> Result<Option<VdcNode>> {
        self.vdc
            .as_ref()
            .map(|p| VdcNode::new(&self.dbc, &self.dbc_name, p.clone()).map_err(RigError::Vdc))
            .transpose()
    }

    /// The parts of one run through `script` with random streams from `seed`.
    pub fn parts(&self, script: &Script, seed: u64) -> Result<RigParts> {
        Ok(RigParts {
            plant: self.plant()?,
            vdc: self.vdc_node()?,
            engine: Engine::with_seed(script, seed),
            periods: self.periods(),
        })
    }

    /// One run on the simulated buses; fault records go to `sink`.
    pub fn run_sim<S: FaultSink>(
        &self,
        script: &Script,
        seed: u64,
        stop: &AtomicBool,
        sink: &mut S,
    ) -> Result<SimRun> {
        let parts = self.parts(script, seed)?;
        let config =
            SimConfig::classic(self.bitrate()?).map_err(|e| RigError::Invalid(e.to_string()))?;
        let b1 = SimBus::new(config);
        let b2 = SimBus::new(config);
        let ports = RigPorts {
            plant: b2.add_node("plant"),
            gateway_b2: b2.add_node("gateway-b2"),
            vdc: b1.add_node("vdc"),
            gateway_b1: b1.add_node("gateway-b1"),
        };
        // Recorders hear every frame; their queues hold a whole run (under one frame
        // per period on the rig's buses), drained at the end.
        let recorders = self.record_buses.then(|| {
            let opts = NodeOptions {
                rx_queue_len: Some(self.periods() as usize * 4 + 1024),
                ..NodeOptions::default()
            };
            [
                b1.add_node_with("recorder-b1", opts),
                b2.add_node_with("recorder-b2", opts),
            ]
        });
        let mut clock = SimClock::for_buses([b1, b2]);
        let (plant, outcome) = drive(&mut clock, parts, ports, sink, stop, None);
        let bus_frames = match recorders {
            Some(mut r) => {
                let take = |p: &mut can_port::SimPort| {
                    let mut frames = Vec::new();
                    while let Ok(Some(rx)) = p.try_recv() {
                        if let Some(f) = rx.frame() {
                            frames.push((rx.timestamp(), *f));
                        }
                    }
                    frames
                };
                let b1 = take(&mut r[0]);
                Some([b1, take(&mut r[1])])
            }
            None => None,
        };
        Ok(SimRun {
            bus_frames,
            complete: !outcome.interrupted
                && outcome.error.is_none()
                && outcome.records.len() as u64 >= self.periods(),
            plant,
            outcome,
        })
    }
}

/// A finished (or interrupted) run on the simulated buses.
pub struct SimRun {
    /// The plant after the run (its summary, its mapping).
    pub plant: PlantLoop,
    /// What the loop produced.
    pub outcome: LoopOutcome,
    /// Every period ran (not stopped early, no part failed).
    pub complete: bool,
    /// With [`RigSetup::record_buses`]: every frame on B1 and on B2, with its time on
    /// the bus (end of frame).
    pub bus_frames: Option<[Vec<(Duration, CanFrame)>; 2]>,
}

impl SimRun {
    /// The vehicle's trace, one sample per period.
    pub fn trace(&self) -> Trace {
        trace_of(&self.outcome.records)
    }

    /// The paper's four indicators of the run.
    pub fn indicators(&self) -> PaperIndicators {
        metrics::paper_indicators(&self.trace())
    }

    /// Periods in which the ABS had a wheel under slip control.
    pub fn abs_active_periods(&self) -> usize {
        self.outcome.records.iter().filter(|r| r.abs_active).count()
    }
}

/// The vehicle's trace from the plant's records (each carries the vehicle's outputs).
pub fn trace_of(records: &[Record]) -> Trace {
    Trace {
        samples: records
            .iter()
            .map(|r| Sample {
                t: r.t,
                input: r.input,
                out: r.out,
            })
            .collect(),
    }
}

/// Frames of one id kept from the VDC in a window: a connector cut on the gateway.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Withhold {
    /// Frame id (e.g. 0x130 for YRS_Data); ids above 0x7FF are extended.
    pub raw_id: u32,
    /// Start [s].
    pub from_s: f64,
    /// End [s].
    pub until_s: f64,
}

/// The fault script that drops each withheld id B2->B1 in its window (read by the
/// fault-scripts parser, so its checks apply).
pub fn withhold_script(withhold: &[Withhold]) -> Result<Script> {
    let mut text = String::from("version = 1\n");
    for (i, w) in withhold.iter().enumerate() {
        if !(w.from_s.is_finite() && w.until_s.is_finite() && w.from_s >= 0.0) {
            return Err(RigError::Invalid(format!(
                "withhold 0x{:X}: times must be finite and >= 0",
                w.raw_id
            )));
        }
        if w.until_s <= w.from_s {
            return Err(RigError::Invalid(format!(
                "withhold 0x{:X}: the window must end after it starts",
                w.raw_id
            )));
        }
        // Whole nanoseconds, as the fault language reads them exactly.
        let ns = |s: f64| (s * 1e9).round() as u64;
        text.push_str(&format!(
            "[[fault]]\nname = \"withhold_{}\"\ndirection = \"B2->B1\"\nmessages = [0x{:X}]\n\
             action = \"drop\"\nstart = \"{} ns\"\nduration = \"{} ns\"\n",
            i + 1,
            w.raw_id,
            ns(w.from_s),
            ns(w.until_s) - ns(w.from_s),
        ));
    }
    Ok(fault_scripts::parse(&text, None)?)
}
