//! The vehicle with its emulated ECUs in one process, honest about the bus: every
//! value the VDC sees went through a rig-DBC frame (quantised by the DBC scaling, with
//! counter and checksum), sensor frames go out on their DBC cycles, the VDC runs on its
//! own cycle, and its brake request reaches the brakes one VDC cycle later (the
//! transport delay of a frame sent at the end of the ECU's task and picked up by the
//! hydraulic unit at its next cycle).
//!
//! The ABS sits with the hydraulic unit: it modulates the demand (driver's brake or
//! the VDC's, whichever is higher per wheel) on its own cycle from the sensed wheel
//! speeds.
//!
//! Frames of chosen ids can be withheld from the VDC during a window (a connector
//! cut, as in the paper's campaign), to watch its stale-input handling.

use core::time::Duration;

use dbc::model::Dbc;

use super::abs::Abs;
use super::params::{AbsParams, PA_PER_BAR, VdcParams};
use super::sensors::{SensorModel, SensorParams};
use super::vdc::VdcOutput;
use super::vdc_node::{NodeStats, VdcNode};
use super::wire::{MessagePlan, RxCounter, TxCounter, WireError};
use crate::driver::{Driver, DriverView};
use crate::maneuver::Maneuver;
use crate::params::VehicleParams;
use crate::trace::{Sample, Trace};
use crate::vehicle::{Input, Vehicle};

/// Frames of one id kept from the VDC in `[from, until)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Withhold {
    /// Frame id (e.g. 0x130 for YRS_Data).
    pub raw_id: u32,
    /// Start [s].
    pub from_s: f64,
    /// End [s].
    pub until_s: f64,
}

/// What runs around the vehicle.
#[derive(Debug, Clone, Default)]
pub struct ClosedLoopOptions {
    /// The VDC, or none (the car alone; the ABS still works).
    pub vdc: Option<VdcParams>,
    /// The ABS, or none.
    pub abs: Option<AbsParams>,
    /// Sensor imperfections.
    pub sensors: SensorParams,
    /// Frames kept from the VDC.
    pub withhold: Vec<Withhold>,
}

/// The ECUs' view of one VDC cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EcuSample {
    /// Time of the VDC step [s].
    pub t: f64,
    /// The VDC's output (default when there is no VDC).
    pub vdc: VdcOutput,
    /// The ABS had a wheel under slip control in the cycle that ended at this step.
    pub abs_active: bool,
}

/// A finished closed-loop run.
#[derive(Debug, Clone)]
pub struct ClosedLoopRun {
    /// The vehicle, step by step (`input.brake_pa` is what the brakes got).
    pub trace: Trace,
    /// The ECUs, cycle by cycle.
    pub ecu: Vec<EcuSample>,
    /// The VDC node's frame counts.
    pub vdc_stats: NodeStats,
    /// Brake requests the hydraulic unit rejected (checksum, counter).
    pub brake_request_rejected: u64,
    /// The VDC_Status frames the VDC sent, with their time [s].
    pub status_frames: Vec<(f64, can_port::CanFrame)>,
}

/// Plant side of the rig messages: what the sensors and the hydraulic unit do.
struct PlantWire {
    sas: MessagePlan,
    yrs: MessagePlan,
    wss: MessagePlan,
    brake: MessagePlan,
    sas_tx: TxCounter,
    yrs_tx: TxCounter,
    wss_tx: TxCounter,
    brake_rx: RxCounter,
}

impl PlantWire {
    fn new(dbc: &Dbc, file: &str) -> Result<Self, WireError> {
        Ok(Self {
            sas: MessagePlan::new(
                dbc,
                file,
                "SAS_Data",
                &["SteeringWheelAngle", "SAS_Status"],
                Some("SAS_AliveCounter"),
                Some("SAS_Checksum"),
            )?,
            yrs: MessagePlan::new(
                dbc,
                file,
                "YRS_Data",
                &[
                    "YawRate",
                    "LateralAcceleration",
                    "LongitudinalAcceleration",
                    "YRS_Status",
                ],
                Some("YRS_AliveCounter"),
                Some("YRS_Checksum"),
            )?,
            wss: MessagePlan::new(
                dbc,
                file,
                "WSS_Data",
                &[
                    "WheelSpeedFL",
                    "WheelSpeedFR",
                    "WheelSpeedRL",
                    "WheelSpeedRR",
                    "WSS_Status",
                ],
                Some("WSS_AliveCounter"),
                None,
            )?,
            brake: MessagePlan::brake_pressures(dbc, file)?,
            sas_tx: TxCounter::default(),
            yrs_tx: TxCounter::default(),
            wss_tx: TxCounter::default(),
            brake_rx: RxCounter::default(),
        })
    }
}

fn steps_of(period_s: f64, dt: f64) -> usize {
    ((period_s / dt).round() as usize).max(1)
}

/// Runs an already resolved maneuver (see [`crate::sim::resolve`] or
/// [`super::fmvss::resolve`]) with the ECUs of `options` on the messages of `dbc`.
pub fn run(
    params: &VehicleParams,
    maneuver: &Maneuver,
    options: &ClosedLoopOptions,
    dbc: &Dbc,
    dbc_file: &str,
) -> Result<ClosedLoopRun, WireError> {
    let dt = maneuver.step_s;
    let speed = maneuver.initial_speed_kmh / 3.6;
    let mut vehicle = Vehicle::new(params.clone(), speed);
    let mut driver = Driver::new(
        maneuver,
        vehicle.wheelbase(),
        params.steering.ratio,
        vehicle.trim_throttle(speed),
    );
    let mut wire = PlantWire::new(dbc, dbc_file)?;
    let mut node = match &options.vdc {
        Some(p) => Some(VdcNode::new(dbc, dbc_file, p.clone())?),
        None => None,
    };
    let mut abs = options.abs.clone().map(Abs::new);
    let vdc_cycle_s = options.vdc.as_ref().map_or(0.01, |p| p.cycle_s);
    let cycle_steps = steps_of(vdc_cycle_s, dt);
    let ms_steps =
        |plan: &MessagePlan| steps_of(f64::from(plan.cycle_ms().unwrap_or(10)) / 1000.0, dt);
    let sas_steps = ms_steps(&wire.sas);
    let yrs_steps = ms_steps(&wire.yrs);
    let wss_steps = ms_steps(&wire.wss);
    let abs_steps = options.abs.as_ref().map_or(1, |p| steps_of(p.cycle_s, dt));
    let mut sensor_model = SensorModel::new(&options.sensors, vdc_cycle_s);

    let steps = (maneuver.duration_s / dt).round() as usize;
    let mut trace = Trace::with_capacity(steps + 1);
    let mut ecu = Vec::with_capacity(steps / cycle_steps + 1);
    let mut in_flight: Option<can_port::CanFrame> = None;
    let mut vdc_pa = [0.0; 4];
    let mut brake_pa = [0.0; 4];
    let mut rejected = 0u64;
    let mut abs_active_cycle = false;
    let mut status_frames = Vec::with_capacity(steps / cycle_steps / 2 + 1);
    let view = |v: &Vehicle| {
        let (x, y, yaw) = v.pose();
        DriverView {
            x,
            y,
            yaw,
            speed: v.speed(),
        }
    };
    let withheld = |raw_id: u32, t: f64| {
        options
            .withhold
            .iter()
            .any(|w| w.raw_id == raw_id && t >= w.from_s && t < w.until_s)
    };
    for n in 0..=steps {
        let t = n as f64 * dt;
        let now = Duration::from_secs_f64(t);
        let mut input = driver.command(t, &view(&vehicle), dt);
        if n % cycle_steps == 0 {
            // The request sent last cycle arrives now.
            if let Some(frame) = in_flight.take() {
                let mut out = [None; 4];
                match wire.brake.decode(frame.data(), &mut out) {
                    Ok(Some(c)) if wire.brake_rx.accept(c) => {
                        vdc_pa = out.map(|bar| bar.unwrap_or(0.0) * PA_PER_BAR);
                    }
                    _ => rejected += 1,
                }
            }
            let sensed = sensor_model.apply(&vehicle.sensors());
            if let Some(node) = node.as_mut() {
                let mut deliver = |frame: can_port::CanFrame| {
                    if !withheld(frame.raw_id(), t) {
                        node.receive(&frame);
                    }
                };
                if n % sas_steps == 0 {
                    deliver(wire.sas.encode(
                        &[sensed.steer_sw.to_degrees(), 0.0],
                        wire.sas_tx.next_value(),
                    ));
                }
                if n % yrs_steps == 0 {
                    deliver(wire.yrs.encode(
                        &[
                            sensed.yaw_rate.to_degrees(),
                            sensed.lateral_acceleration,
                            sensed.longitudinal_acceleration,
                            0.0,
                        ],
                        wire.yrs_tx.next_value(),
                    ));
                }
                if n % wss_steps == 0 {
                    let kmh = sensed
                        .wheel_speed
                        .map(|w| w * params.geometry.wheel_radius_m * 3.6);
                    deliver(wire.wss.encode(
                        &[kmh[0], kmh[1], kmh[2], kmh[3], 0.0],
                        wire.wss_tx.next_value(),
                    ));
                }
                let mut sent = None;
                let out = node.poll(now, |f| {
                    if f.raw_id() == wire.brake.raw_id() {
                        sent = Some(*f);
                    } else {
                        status_frames.push((t, *f));
                    }
                });
                in_flight = sent;
                ecu.push(EcuSample {
                    t,
                    vdc: out.unwrap_or_default(),
                    abs_active: abs_active_cycle,
                });
            } else {
                ecu.push(EcuSample {
                    t,
                    vdc: VdcOutput::default(),
                    abs_active: abs_active_cycle,
                });
            }
            abs_active_cycle = false;
        }
        let mut demand = input.brake_pa;
        for (d, v) in demand.iter_mut().zip(vdc_pa) {
            *d = d.max(v);
        }
        match abs.as_mut() {
            Some(abs) => {
                if n % abs_steps == 0 {
                    let wheels = vehicle.sensors().wheel_speed;
                    let out = abs.step(now, wheels, demand);
                    abs_active_cycle |= out.active();
                    brake_pa = out.brake_pa;
                } else {
                    // Between ABS cycles the valves hold; a falling demand still
                    // lowers the pressure at once.
                    for (b, d) in brake_pa.iter_mut().zip(demand) {
                        *b = b.min(d);
                    }
                }
            }
            None => brake_pa = demand,
        }
        input = Input { brake_pa, ..input };
        if n == steps {
            trace.samples.push(Sample {
                t,
                input,
                out: vehicle.outputs(&input),
            });
        } else {
            let out = vehicle.step(&input, dt);
            trace.samples.push(Sample { t, input, out });
        }
    }
    Ok(ClosedLoopRun {
        trace,
        ecu,
        vdc_stats: node.map(|n| n.stats()).unwrap_or_default(),
        brake_request_rejected: rejected,
        status_frames,
    })
}
