//! The locked-timing plant loop: the vehicle model exchanging signals with ECUs over one
//! CAN port, period after period on a fixed grid.
//!
//! The loop is written once against [`Clock`] and [`CanPort`]: on a
//! [`can_port::WallClock`] and a SocketCAN port it is the plant of a real rig; on a
//! [`can_port::SimClock`] and a [`can_port::SimPort`] it runs the same code in virtual
//! time, deterministically. Each period `k` (deadline `origin + k * period`):
//!
//! 1. sleep to the deadline (absolute, so the loop does not drift), note the wake-up
//!    latency; with the [`OverrunPolicy::Skip`] policy, grid points already passed are
//!    integrated without I/O and skipped;
//! 2. offer frames still pending from a full transmit queue again;
//! 3. drain the port (`try_recv` until it gives `None`): mapped actuator messages are
//!    checked (checksum, alive counter) and decoded through the DBC codec; rejected
//!    frames are counted and the last good values kept;
//! 4. step the vehicle: steering from the maneuver, throttle from the speed-hold
//!    driver, brakes from the CAN requests (or from the maneuver when open loop);
//! 5. encode the sensor messages due this period (each on its own cycle and phase,
//!    see [`map`]; a due point inside skipped periods is served once by the next
//!    period run), with counter and checksum, and `try_send` them; a full queue is
//!    counted and the frame retried once at the end of the period and then at the
//!    start of the next one (a newer frame of the message replaces it then);
//! 6. hand a [`Record`] to the writer thread through a bounded channel (`try_send`;
//!    a full channel counts a drop, never stalls);
//! 7. note the compute time; work ending after the next deadline is an overrun,
//!    handled by the [`OverrunPolicy`].
//!
//! Model time is the grid time `k * period`, never the wall clock, so a rig run and
//! a simulated run of the same maneuver compute the same values at the same `k`.
//! Nothing in a period allocates: buffers are made by [`map::compile`] and
//! [`PlantLoop::new`].

pub mod hydraulics;
pub mod io;
pub mod map;
pub mod record;
pub mod timing;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use can_port::{CanPort, Clock, PortCounters, PortError, Received, SendError};
use crossbeam_channel::{Sender, TrySendError};
use serde::Serialize;

use crate::driver::{Driver, DriverView};
use crate::ecu::params::AbsParams;
use crate::ecu::sensors::{SensorModel, SensorParams};
use crate::maneuver::Maneuver;
use crate::params::VehicleParams;
use crate::vehicle::{Input, Outputs, Vehicle};

pub use hydraulics::HydraulicUnit;
pub use io::{
    ActuatorQuantity, ActuatorValues, MAX_RECORDED, MAX_RX_MESSAGES, MAX_TX_MESSAGES, PlantIo,
    RxStats, SensorQuantity, SensorValues, TxStats,
};
pub use map::{DEFAULT_MAP_TOML, MapError};
pub use record::Record;
pub use timing::{Distribution, Histogram, OverrunPolicy, TimingStats, TimingSummary};

/// How the loop runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopConfig {
    /// The period (default 1 ms = 1 kHz).
    pub period: Duration,
    /// What to do when a period's work runs into the next one.
    pub overrun: OverrunPolicy,
    /// Brakes from the CAN brake requests (closed loop); `false` takes the maneuver's
    /// brake series instead and ignores the requests' values (they are still checked
    /// and counted).
    pub brakes_from_can: bool,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            period: Duration::from_millis(1),
            overrun: OverrunPolicy::default(),
            brakes_from_can: true,
        }
    }
}

/// Why the loop stopped before its end.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// The CAN interface went down: the plant stopped sending and stepping.
    #[error("CAN interface {name} went down at t = {at:.3?} (period {period}); the plant stopped")]
    InterfaceDown {
        /// The interface.
        name: String,
        /// Clock time when it was noticed.
        at: Duration,
        /// The period.
        period: u64,
    },
    /// A period's work ended after the next deadline and the policy is to stop.
    #[error(
        "period {period} overran: its work ended {late:.3?} after the next deadline (overrun policy: stop)"
    )]
    Overrun {
        /// The period.
        period: u64,
        /// How far past the next deadline.
        late: Duration,
    },
    /// The loop woke after later grid points had passed and the policy is to stop.
    #[error(
        "period {period} missed {missed} deadline(s): woke {late:.3?} late (overrun policy: stop)"
    )]
    MissedDeadline {
        /// The period.
        period: u64,
        /// Grid points passed.
        missed: u64,
        /// Wake-up latency.
        late: Duration,
    },
}

/// Running totals of the loop's I/O outside the per-message statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LoopCounters {
    /// Frames received (all ids).
    pub rx_frames: u64,
    /// Received frames of ids the mapping does not name.
    pub rx_unknown: u64,
    /// Bus events (error frames) received.
    pub rx_events: u64,
    /// Bus-off events among them.
    pub rx_bus_off: u64,
    /// Malformed frames the port reported.
    pub rx_malformed: u64,
    /// Other receive errors (the drain of that period stopped there).
    pub rx_errors: u64,
    /// Send errors other than a full queue (unsupported frame, OS error).
    pub tx_errors: u64,
    /// Records the writer's channel had no room for.
    pub records_dropped: u64,
    /// Periods whose drain stopped at the per-period limit (a flooded bus).
    pub rx_drain_limited: u64,
}

/// The port's own counters, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PortSummary {
    /// Frames accepted for transmission.
    pub sent: u64,
    /// Frames handed up.
    pub received: u64,
    /// Bus events handed up.
    pub events: u64,
    /// Full-queue refusals.
    pub queue_full: u64,
    /// Frames lost in the receive queue.
    pub rx_dropped: u64,
}

impl From<PortCounters> for PortSummary {
    fn from(c: PortCounters) -> Self {
        Self {
            sent: c.sent,
            received: c.received,
            events: c.events,
            queue_full: c.queue_full,
            rx_dropped: c.rx_dropped,
        }
    }
}

/// One sent message in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct TxSummary {
    /// Message name.
    pub name: String,
    /// Cycle [ms].
    pub cycle_ms: u32,
    /// Phase in the cycle [loop periods].
    pub phase_periods: u64,
    /// What happened.
    #[serde(flatten)]
    pub stats: TxStats,
}

/// One received message in the summary.
#[derive(Debug, Clone, Serialize)]
pub struct RxSummary {
    /// Message name.
    pub name: String,
    /// What happened.
    #[serde(flatten)]
    pub stats: RxStats,
}

/// Everything a run reports at its end (saved as JSON by `bench rig plant`).
#[derive(Debug, Clone, Serialize)]
pub struct RunSummary {
    /// Timing.
    pub timing: TimingSummary,
    /// Per sent message.
    pub tx: Vec<TxSummary>,
    /// Per received message.
    pub rx: Vec<RxSummary>,
    /// Other I/O totals.
    pub counters: LoopCounters,
    /// The port's counters, when given.
    pub port: Option<PortSummary>,
}

impl RunSummary {
    /// A human-readable rendering, several lines.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let t = &self.timing;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "periods: {} at {} us, overrun policy {:?}",
            t.periods, t.period_us, t.overrun_policy
        );
        let _ = writeln!(s, "wake-up latency: {}", t.wakeup_latency);
        let _ = writeln!(s, "compute time:    {}", t.compute_time);
        let _ = writeln!(
            s,
            "overruns: {}, missed deadlines: {}, skipped periods: {}",
            t.overruns, t.missed_deadlines, t.skipped_periods
        );
        for m in &self.tx {
            let _ = writeln!(
                s,
                "tx {:<18} every {:>3} ms: sent {}, queue full {}, replaced unsent {}, clamped {}, encode errors {}",
                m.name,
                m.cycle_ms,
                m.stats.sent,
                m.stats.queue_full,
                m.stats.replaced_unsent,
                m.stats.clamped,
                m.stats.encode_errors
            );
        }
        for m in &self.rx {
            let r = &m.stats;
            let _ = writeln!(
                s,
                "rx {:<18} frames {}, accepted {}, bad checksum {}, repeated {}, wrong sequence {}, short {}",
                m.name, r.frames, r.accepted, r.bad_checksum, r.repeated, r.wrong_sequence, r.short
            );
        }
        let c = &self.counters;
        let _ = writeln!(
            s,
            "rx frames {}, unknown ids {}, bus events {}, malformed {}, rx errors {}, tx errors {}, records dropped {}",
            c.rx_frames,
            c.rx_unknown,
            c.rx_events,
            c.rx_malformed,
            c.rx_errors,
            c.tx_errors,
            c.records_dropped
        );
        s
    }
}

/// Most frames taken from the port in one period: a flooded bus must not keep the
/// loop from stepping (the rest waits for the next period).
pub const MAX_DRAIN_PER_PERIOD: usize = 4096;

/// The plant loop with its model, driver, I/O and statistics.
#[derive(Debug)]
pub struct PlantLoop {
    config: LoopConfig,
    io: PlantIo,
    vehicle: Vehicle,
    driver: Driver,
    wheel_radius: f64,
    dt: f64,
    /// The next grid period to run.
    next: u64,
    origin: Option<Duration>,
    actuators: ActuatorValues,
    last_steer: f64,
    sensors: SensorValues,
    /// The vehicle's true outputs of the last period run.
    outputs: Outputs,
    /// Offset, noise and delay between the model's truth and what the sensor frames
    /// carry; `None` sends the truth (quantised by the DBC scaling only).
    sensor_model: Option<SensorModel>,
    /// Pedal and bus requests to wheel pressures (with the ABS, when fitted).
    hydraulics: HydraulicUnit,
    timing: TimingStats,
    counters: LoopCounters,
}

/// What one period did, for its record.
struct PeriodWork {
    input: Input,
    sent: io::SendOutcome,
    received: u16,
    rejected: u16,
}

impl PlantLoop {
    /// A loop running `maneuver` (already resolved: see [`crate::sim::resolve`]) on a
    /// vehicle of `params`, talking through `io`.
    pub fn new(
        config: LoopConfig,
        io: PlantIo,
        params: VehicleParams,
        maneuver: &Maneuver,
    ) -> Self {
        let speed = maneuver.initial_speed_kmh / 3.6;
        let wheel_radius = params.geometry.wheel_radius_m;
        let ratio = params.steering.ratio;
        let vehicle = Vehicle::new(params, speed);
        let driver = Driver::new(
            maneuver,
            vehicle.wheelbase(),
            ratio,
            vehicle.trim_throttle(speed),
        );
        let actuators = ActuatorValues {
            recorded: [f64::NAN; MAX_RECORDED],
            ..ActuatorValues::default()
        };
        Self {
            config,
            io,
            vehicle,
            driver,
            wheel_radius,
            dt: config.period.as_secs_f64(),
            next: 0,
            origin: None,
            actuators,
            last_steer: 0.0,
            sensors: SensorValues::default(),
            outputs: Outputs::default(),
            sensor_model: None,
            hydraulics: HydraulicUnit::direct(),
            timing: TimingStats::default(),
            counters: LoopCounters::default(),
        }
    }

    /// Puts seeded sensor models (offset, noise, delay per signal) between the model
    /// and the sensor frames; their delay lines count in loop periods.
    pub fn with_sensor_model(mut self, params: &SensorParams) -> Self {
        self.sensor_model = Some(SensorModel::new(params, self.dt));
        self
    }

    /// Fits the car with the ABS of `params` at the hydraulic unit (it runs on its own
    /// cycle, in whole loop periods).
    pub fn with_abs(mut self, params: AbsParams) -> Self {
        self.hydraulics = HydraulicUnit::with_abs(params, self.dt);
        self
    }

    /// The hydraulic unit (whether its ABS is acting).
    pub fn hydraulics(&self) -> &HydraulicUnit {
        &self.hydraulics
    }

    /// The configuration.
    pub fn config(&self) -> &LoopConfig {
        &self.config
    }

    /// The I/O mapping (names for the trace columns, per-message statistics).
    pub fn io(&self) -> &PlantIo {
        &self.io
    }

    /// The next grid period the loop will run.
    pub fn next_period(&self) -> u64 {
        self.next
    }

    /// The clock time of grid period 0, once the loop has started.
    pub fn origin(&self) -> Option<Duration> {
        self.origin
    }

    /// Timing totals so far.
    pub fn timing(&self) -> &TimingStats {
        &self.timing
    }

    /// The sensor values of the last period run.
    pub fn sensors(&self) -> &SensorValues {
        &self.sensors
    }

    /// The actuator values last received.
    pub fn actuators(&self) -> &ActuatorValues {
        &self.actuators
    }

    /// The summary of the run so far; `port` adds the port's counters.
    pub fn summary(&self, port: Option<PortCounters>) -> RunSummary {
        RunSummary {
            timing: self.timing.summary(self.config.period, self.config.overrun),
            tx: self
                .io
                .tx_schedule()
                .zip(self.io.tx_stats())
                .map(|((name, cycle_ms, phase), (_, stats))| TxSummary {
                    name: name.to_string(),
                    cycle_ms,
                    phase_periods: phase,
                    stats,
                })
                .collect(),
            rx: self
                .io
                .rx_stats()
                .map(|(name, stats)| RxSummary {
                    name: name.to_string(),
                    stats,
                })
                .collect(),
            counters: self.counters,
            port: port.map(PortSummary::from),
        }
    }

    /// Runs the next `periods` grid periods (or until `stop` is set), on `clock` and
    /// `port`, sending a [`Record`] per period to `records` when given. Returns the
    /// number of periods run with I/O (skipped ones not counted). The first call fixes
    /// the grid's origin at `clock.now()`; later calls continue on the same grid.
    pub fn run<C, P>(
        &mut self,
        clock: &mut C,
        port: &mut P,
        periods: u64,
        records: Option<&Sender<Record>>,
        stop: &AtomicBool,
    ) -> Result<u64, LoopError>
    where
        C: Clock + ?Sized,
        P: CanPort + ?Sized,
    {
        let origin = *self.origin.get_or_insert_with(|| clock.now());
        let period = self.config.period;
        let end = self.next.saturating_add(periods);
        let mut done = 0;
        while self.next < end && !stop.load(Ordering::Relaxed) {
            let mut k = self.next;
            let deadline = origin + period_offset(period, k);
            clock.sleep_until(deadline);
            let woke = clock.now();
            let late = woke.saturating_sub(deadline);
            self.timing.latency.record_duration(late);
            let mut skipped = 0;
            if late >= period {
                // Grid points after this one have passed already.
                let passed = duration_div(late, period);
                match self.config.overrun {
                    OverrunPolicy::Warn => self.timing.missed_deadlines += 1,
                    OverrunPolicy::Stop => {
                        self.timing.missed_deadlines += 1;
                        return Err(LoopError::MissedDeadline {
                            period: k,
                            missed: passed,
                            late,
                        });
                    }
                    OverrunPolicy::Skip => {
                        let n = passed.min(end - k);
                        for _ in 0..n {
                            let input = self.command(k);
                            self.step_model(&input);
                            k += 1;
                        }
                        skipped = n;
                        self.timing.skipped_periods += n;
                        self.timing.missed_deadlines += n;
                        if k >= end {
                            self.next = k;
                            break;
                        }
                    }
                }
            }
            let work = self.period_work(k, clock, port)?;
            let this_deadline = origin + period_offset(period, k);
            let finished = clock.now();
            let compute = finished.saturating_sub(woke);
            self.timing.compute.record_duration(compute);
            let next_deadline = this_deadline + period;
            let overrun = finished > next_deadline;
            if overrun {
                self.timing.overruns += 1;
                if self.config.overrun == OverrunPolicy::Stop {
                    return Err(LoopError::Overrun {
                        period: k,
                        late: finished - next_deadline,
                    });
                }
            }
            if let Some(tx) = records {
                let rec = Record {
                    period: k,
                    t: k as f64 * self.dt,
                    deadline: this_deadline,
                    woke,
                    compute,
                    input: work.input,
                    sensors: self.sensors,
                    out: self.outputs,
                    tx_mask: work.sent.mask,
                    tx_counters: work.sent.counters,
                    frames_sent: work.sent.frames,
                    frames_received: work.received,
                    rx_rejected: work.rejected,
                    recorded: self.actuators.recorded,
                    overrun,
                    skipped_before: skipped as u32,
                    abs_active: self.hydraulics.abs_active(),
                };
                match tx.try_send(rec) {
                    Ok(()) => {}
                    Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                        self.counters.records_dropped += 1
                    }
                }
            }
            self.next = k + 1;
            done += 1;
        }
        Ok(done)
    }

    /// The driver's input for grid period `k`, brakes per the configuration: closed
    /// loop, each wheel gets the higher of the pedal (the maneuver's brake) and the
    /// request on the bus, through the hydraulic unit.
    fn command(&mut self, k: u64) -> Input {
        let (x, y, yaw) = self.vehicle.pose();
        let view = DriverView {
            x,
            y,
            yaw,
            speed: self.vehicle.speed(),
        };
        let t = k as f64 * self.dt;
        let mut input = self.driver.command(t, &view, self.dt);
        let mut demand = input.brake_pa;
        if self.config.brakes_from_can {
            for (d, r) in demand.iter_mut().zip(self.actuators.brake_pa) {
                *d = d.max(r);
            }
        }
        let wheels = if self.hydraulics.has_abs() {
            self.vehicle.sensors().wheel_speed
        } else {
            [0.0; 4]
        };
        let now = period_offset(self.config.period, k);
        input.brake_pa = self.hydraulics.apply(k, now, wheels, demand);
        input
    }

    /// Steps the model over one period and updates the sensor view (at the start of
    /// the step: the instant the frames of this period describe).
    fn step_model(&mut self, input: &Input) {
        let out = self.vehicle.step(input, self.dt);
        self.outputs = out;
        // The steering sensor reads the driver's command of this period.
        let mut truth = out.sensors;
        truth.steer_sw = input.steer_sw;
        let sensed = match &mut self.sensor_model {
            Some(model) => model.apply(&truth),
            None => truth,
        };
        let s = &sensed;
        let r = self.wheel_radius;
        self.sensors = SensorValues {
            steering_wheel_angle: s.steer_sw,
            steering_wheel_speed: (input.steer_sw - self.last_steer) / self.dt,
            yaw_rate: s.yaw_rate,
            lateral_acceleration: s.lateral_acceleration,
            longitudinal_acceleration: s.longitudinal_acceleration,
            wheel_speed: s.wheel_speed.map(|w| w * r),
            vehicle_speed: s.speed,
        };
        self.last_steer = input.steer_sw;
    }

    fn period_work<C, P>(
        &mut self,
        k: u64,
        clock: &C,
        port: &mut P,
    ) -> Result<PeriodWork, LoopError>
    where
        C: Clock + ?Sized,
        P: CanPort + ?Sized,
    {
        let mut outcome = io::SendOutcome::default();
        if self.io.has_pending() {
            let r = self.io.retry_pending(port, &mut outcome);
            self.send_result(r, k, clock, port)?;
        }
        let (received, rejected) = self.drain(k, clock, port)?;
        let input = self.command(k);
        self.step_model(&input);
        let sensors = self.sensors;
        let sent = self.io.send_due(k, &sensors, port);
        let sent = self.send_result(sent, k, clock, port)?;
        if let Some(s) = sent {
            outcome.mask |= s.mask;
            for i in 0..MAX_TX_MESSAGES {
                if s.mask & (1 << i) != 0 {
                    outcome.counters[i] = s.counters[i];
                }
            }
            outcome.frames += s.frames;
        }
        if self.io.has_pending() {
            let r = self.io.retry_pending(port, &mut outcome);
            self.send_result(r, k, clock, port)?;
        }
        Ok(PeriodWork {
            input,
            sent: outcome,
            received,
            rejected,
        })
    }

    fn send_result<T, C, P>(
        &mut self,
        r: Result<T, SendError>,
        k: u64,
        clock: &C,
        port: &P,
    ) -> Result<Option<T>, LoopError>
    where
        C: Clock + ?Sized,
        P: CanPort + ?Sized,
    {
        match r {
            Ok(v) => Ok(Some(v)),
            Err(SendError::Port(PortError::InterfaceDown { .. })) => {
                Err(LoopError::InterfaceDown {
                    name: port.name().to_string(),
                    at: clock.now(),
                    period: k,
                })
            }
            Err(_) => {
                self.counters.tx_errors += 1;
                Ok(None)
            }
        }
    }

    /// Takes everything waiting at the port. Returns (frames, rejected frames).
    fn drain<C, P>(&mut self, k: u64, clock: &C, port: &mut P) -> Result<(u16, u16), LoopError>
    where
        C: Clock + ?Sized,
        P: CanPort + ?Sized,
    {
        let mut frames = 0u16;
        let mut rejected = 0u16;
        let mut taken = 0;
        loop {
            if taken >= MAX_DRAIN_PER_PERIOD {
                self.counters.rx_drain_limited += 1;
                break;
            }
            taken += 1;
            match port.try_recv() {
                Ok(None) => break,
                Ok(Some(Received::Frame { frame, .. })) => {
                    frames = frames.saturating_add(1);
                    self.counters.rx_frames += 1;
                    match self.io.receive(&frame, &mut self.actuators) {
                        None => self.counters.rx_unknown += 1,
                        Some(false) => rejected = rejected.saturating_add(1),
                        Some(true) => {}
                    }
                }
                Ok(Some(Received::Event { event, .. })) => {
                    self.counters.rx_events += 1;
                    if event.is_bus_off() {
                        self.counters.rx_bus_off += 1;
                    }
                }
                Err(PortError::InterfaceDown { name }) => {
                    return Err(LoopError::InterfaceDown {
                        name,
                        at: clock.now(),
                        period: k,
                    });
                }
                Err(PortError::Malformed { .. }) => self.counters.rx_malformed += 1,
                Err(_) => {
                    self.counters.rx_errors += 1;
                    break;
                }
            }
        }
        Ok((frames, rejected))
    }
}

/// `period * k` without overflow for any realistic run.
fn period_offset(period: Duration, k: u64) -> Duration {
    Duration::from_nanos(
        u64::try_from(period.as_nanos())
            .unwrap_or(u64::MAX)
            .saturating_mul(k),
    )
}

/// Whole periods in `d`.
fn duration_div(d: Duration, period: Duration) -> u64 {
    let p = period.as_nanos().max(1);
    u64::try_from(d.as_nanos() / p).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests;
