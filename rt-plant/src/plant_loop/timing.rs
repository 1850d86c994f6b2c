//! Timing accounting of the loop: wake-up latency and compute time distributions in
//! fixed-memory log-linear histograms, overruns and missed deadlines.

use std::time::Duration;

use serde::Serialize;

pub use can_port::stats::{Distribution, Histogram};

/// What the loop does when a period's work does not finish before the next deadline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Count it and go on: late periods run back to back until the loop is on time
    /// again (every period's frames are sent, some late).
    Warn,
    /// Count it and skip the grid points already passed: the model integrates the
    /// skipped periods (same inputs, no I/O) and the loop resumes at the next grid
    /// point, so frames stay on the cycle grid and some are not sent (a due point
    /// inside the skipped stretch is served once, late). Integrating the skipped
    /// periods costs their model steps: this keeps the loop locked only while a
    /// model step costs less than a period on average.
    #[default]
    Skip,
    /// Stop the run with [`super::LoopError::Overrun`].
    Stop,
}

impl OverrunPolicy {
    /// From `warn`, `skip` or `stop`.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "warn" => Some(Self::Warn),
            "skip" => Some(Self::Skip),
            "stop" => Some(Self::Stop),
            _ => None,
        }
    }
}

/// Running timing totals of the loop.
#[derive(Debug, Clone, Default)]
pub struct TimingStats {
    /// Actual wake − deadline, per period.
    pub latency: Histogram,
    /// Work time from wake-up to the end of the period's work.
    pub compute: Histogram,
    /// Periods whose work ended after the next deadline.
    pub overruns: u64,
    /// Periods that started a whole period late or later (the next deadline had
    /// passed), plus those skipped outright.
    pub missed_deadlines: u64,
    /// Periods skipped (the skip policy), integrated without I/O.
    pub skipped_periods: u64,
}

/// The timing part of a run's summary.
#[derive(Debug, Clone, Serialize)]
pub struct TimingSummary {
    /// Loop period [us].
    pub period_us: f64,
    /// Periods run (with I/O).
    pub periods: u64,
    /// The overrun policy in force.
    pub overrun_policy: OverrunPolicy,
    /// Wake-up latency (actual wake − deadline).
    pub wakeup_latency: Distribution,
    /// Compute time per period.
    pub compute_time: Distribution,
    /// Periods whose work ended after the next deadline.
    pub overruns: u64,
    /// Periods started a whole period late or later, or skipped.
    pub missed_deadlines: u64,
    /// Periods skipped by the skip policy.
    pub skipped_periods: u64,
    /// The wake-up latency histogram: (bucket's largest value [ns], count) of each
    /// non-empty bucket (buckets 1/32 of an octave wide).
    pub wakeup_latency_buckets_ns: Vec<(u64, u64)>,
    /// The compute time histogram, the same way.
    pub compute_time_buckets_ns: Vec<(u64, u64)>,
}

impl TimingStats {
    /// The summary of these totals.
    pub fn summary(&self, period: Duration, policy: OverrunPolicy) -> TimingSummary {
        TimingSummary {
            period_us: period.as_secs_f64() * 1e6,
            periods: self.latency.count(),
            overrun_policy: policy,
            wakeup_latency: self.latency.summary_us(),
            compute_time: self.compute.summary_us(),
            overruns: self.overruns,
            missed_deadlines: self.missed_deadlines,
            skipped_periods: self.skipped_periods,
            wakeup_latency_buckets_ns: self.latency.buckets(),
            compute_time_buckets_ns: self.compute.buckets(),
        }
    }
}
