//! One period's record, as the loop hands it to the writer thread, and its CSV form.

use std::time::Duration;

use super::io::{MAX_RECORDED, MAX_TX_MESSAGES, PlantIo, SensorValues};
use crate::vehicle::{Input, Outputs};

/// What one period did: a `Copy` value, so sending it through the channel does not
/// allocate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Record {
    /// Grid period index `k`.
    pub period: u64,
    /// Model time `k * period` [s].
    pub t: f64,
    /// The deadline on the clock's axis.
    pub deadline: Duration,
    /// When the loop woke for it.
    pub woke: Duration,
    /// Work time of the period.
    pub compute: Duration,
    /// The input the model got (steering, throttle, brakes [Pa]).
    pub input: Input,
    /// The sensor values of the period (what its frames carry), SI.
    pub sensors: SensorValues,
    /// The vehicle's true outputs after the period's step (sideslip and everything
    /// the sensors do not see), so a run's indicators need no second pass.
    pub out: Outputs,
    /// Bit i: sent message i (mapping order) went out in this period.
    pub tx_mask: u32,
    /// Alive counter of each message sent in this period.
    pub tx_counters: [u8; MAX_TX_MESSAGES],
    /// Frames that went out.
    pub frames_sent: u16,
    /// Frames received.
    pub frames_received: u16,
    /// Received frames rejected (checksum, counter, length).
    pub rx_rejected: u16,
    /// Recorded received signals (DBC units; NaN before the first good frame).
    pub recorded: [f64; MAX_RECORDED],
    /// The period's work ended after the next deadline.
    pub overrun: bool,
    /// Periods skipped just before this one (the skip policy).
    pub skipped_before: u32,
    /// The ABS had a wheel under slip control in its last cycle (not in the CSV).
    pub abs_active: bool,
}

/// The CSV header line (no newline) for records of a loop with this mapping.
///
/// Columns: `period,t_s,deadline_s,woke_s,latency_us,compute_us,overrun,skipped,`
/// inputs (`steer_sw_rad,throttle,brake_fl_pa..brake_rr_pa`), sensors (SI),
/// `frames_sent,frames_received,rx_rejected`, one `tx_<Message>` column per sent
/// message (its alive counter when it went out in the period, empty otherwise), one
/// column per recorded signal.
pub fn csv_header(io: &PlantIo) -> String {
    let mut s = String::from(
        "period,t_s,deadline_s,woke_s,latency_us,compute_us,overrun,skipped,\
         steer_sw_rad,throttle,brake_fl_pa,brake_fr_pa,brake_rl_pa,brake_rr_pa,\
         steering_wheel_angle_rad,steering_wheel_speed_rad_s,yaw_rate_rad_s,\
         lateral_acceleration_m_s2,longitudinal_acceleration_m_s2,\
         wheel_speed_fl_m_s,wheel_speed_fr_m_s,wheel_speed_rl_m_s,wheel_speed_rr_m_s,\
         vehicle_speed_m_s,frames_sent,frames_received,rx_rejected",
    );
    for name in io.tx_names() {
        s.push_str(",tx_");
        s.push_str(name);
    }
    for name in io.recorded_names() {
        s.push(',');
        s.push_str(name);
    }
    s
}

impl Record {
    /// Appends this record as one CSV line (with newline) for a loop with `tx_count`
    /// sent messages and `recorded_count` recorded signals. Floats are written in
    /// Rust's shortest round-trip form, so the file holds the exact values.
    pub fn write_csv(&self, tx_count: usize, recorded_count: usize, out: &mut String) {
        use std::fmt::Write as _;
        let us = |d: Duration| d.as_nanos() as f64 / 1000.0;
        let s = &self.sensors;
        let i = &self.input;
        let latency = self.woke.saturating_sub(self.deadline);
        let _ = write!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.period,
            self.t,
            self.deadline.as_secs_f64(),
            self.woke.as_secs_f64(),
            us(latency),
            us(self.compute),
            u8::from(self.overrun),
            self.skipped_before,
            i.steer_sw,
            i.throttle,
            i.brake_pa[0],
            i.brake_pa[1],
            i.brake_pa[2],
            i.brake_pa[3],
            s.steering_wheel_angle,
            s.steering_wheel_speed,
            s.yaw_rate,
            s.lateral_acceleration,
            s.longitudinal_acceleration,
            s.wheel_speed[0],
            s.wheel_speed[1],
            s.wheel_speed[2],
            s.wheel_speed[3],
            s.vehicle_speed,
            self.frames_sent,
            self.frames_received,
            self.rx_rejected,
        );
        for m in 0..tx_count.min(MAX_TX_MESSAGES) {
            out.push(',');
            if self.tx_mask & (1 << m) != 0 {
                let _ = write!(out, "{}", self.tx_counters[m]);
            }
        }
        for v in &self.recorded[..recorded_count.min(MAX_RECORDED)] {
            out.push(',');
            if v.is_finite() {
                let _ = write!(out, "{v}");
            }
        }
        out.push('\n');
    }
}
