//! One closed-loop run of the rig as `bench run` reports it: the paper's four
//! indicators, the VDC's activity, the gateway's per-direction counters, and the files
//! `trace.csv`, `vdc.csv`, `faults.jsonl` and `summary.json`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use can_port::PortCounters;
use fault_scripts::Script;
use fault_scripts::log::{CollectSink, write_events};
use rt_plant::metrics::{self, PaperIndicators};
use rt_plant::plant_loop::PlantLoop;
use serde_json::{Value, json};

use crate::can_rig::run_can;
use crate::closed_loop::LoopOutcome;
use crate::error::{Result, RigError};
use crate::files::{self, write_atomic};
use crate::rt::RtReport;
use crate::sim::{RigSetup, trace_of};

/// Fault records kept in memory for the log; beyond it they are counted, not kept.
pub const MAX_FAULT_RECORDS: usize = 1 << 20;

/// Where a run happens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Mode {
    /// Two simulated buses in virtual time.
    Sim,
    /// SocketCAN in wall time: branch B1 (the VDC's side) and B2 (the plant's).
    Can {
        /// Branch B1's interface.
        b1: String,
        /// Branch B2's interface.
        b2: String,
    },
}

impl Mode {
    /// `sim`, or `can B1 vcan0 B2 vcan1`.
    pub fn describe(&self) -> String {
        match self {
            Mode::Sim => "sim".into(),
            Mode::Can { b1, b2 } => format!("can B1 {b1} B2 {b2}"),
        }
    }
}

/// A finished run with everything its report needs.
pub struct RunReport {
    /// Where it ran.
    pub mode: Mode,
    /// The maneuver's name.
    pub maneuver: String,
    /// The script file (`None`: pass everything).
    pub script_path: Option<PathBuf>,
    /// The script's fault names by index (for the fault log).
    pub fault_names: Vec<String>,
    /// The seed of the script's random faults.
    pub seed: u64,
    /// The plant period.
    pub period: Duration,
    /// Periods asked for.
    pub periods: u64,
    /// The plant after the run.
    pub plant: PlantLoop,
    /// What the loop produced.
    pub outcome: LoopOutcome,
    /// The fault records.
    pub faults: CollectSink,
    /// The paper's four indicators.
    pub indicators: PaperIndicators,
    /// Wall time of a run on CAN [s].
    pub wall_time_s: Option<f64>,
    /// The loop thread's real-time setup (CAN runs).
    pub rt: Option<RtReport>,
}

/// Runs `setup` through `script` (file `script_path`, seed `seed`) in `mode` until its
/// periods are done or `stop` is set.
pub fn run(
    setup: &RigSetup,
    script: &Script,
    script_path: Option<&Path>,
    seed: u64,
    mode: Mode,
    stop: &AtomicBool,
) -> Result<RunReport> {
    let mut faults = CollectSink::new(MAX_FAULT_RECORDS);
    let started = Instant::now();
    let (plant, outcome, wall_time_s) = match &mode {
        Mode::Sim => {
            let r = setup.run_sim(script, seed, stop, &mut faults)?;
            (r.plant, r.outcome, None)
        }
        Mode::Can { b1, b2 } => {
            let (plant, outcome) = run_can(setup, script, seed, (b1, b2), stop, &mut faults)?;
            (plant, outcome, Some(started.elapsed().as_secs_f64()))
        }
    };
    let indicators = metrics::paper_indicators(&trace_of(&outcome.records));
    Ok(RunReport {
        mode,
        maneuver: setup.maneuver.name.clone(),
        script_path: script_path.map(Path::to_path_buf),
        fault_names: script.faults.iter().map(|f| f.name.clone()).collect(),
        seed,
        period: setup.period,
        periods: setup.periods(),
        plant,
        outcome,
        faults,
        indicators,
        wall_time_s,
        rt: None,
    })
}

fn port_json(c: &PortCounters) -> Value {
    json!({"sent": c.sent, "received": c.received, "queue_full": c.queue_full, "rx_dropped": c.rx_dropped})
}

impl RunReport {
    /// `summary.json`.
    pub fn summary_json(&self) -> Result<Value> {
        let o = &self.outcome;
        let g = &o.gateway;
        let ind = &self.indicators;
        let direction = |i: usize| {
            let c = &o.faults[i];
            json!({
                "received": g.received[i],
                "forwarded": o.forwarded(i),
                "dropped": c.dropped,
                "modified": c.modified,
                "delayed": c.delayed,
                "duplicated": c.duplicated,
                "injected": c.injected,
            })
        };
        // Whole nanoseconds as a duration, in us.
        let us = |ns: u128| {
            Duration::from_nanos(u64::try_from(ns).unwrap_or(u64::MAX)).as_secs_f64() * 1e6
        };
        let mean_us = |h: &can_port::stats::Histogram| {
            us(h.sum().checked_div(u128::from(h.count())).unwrap_or(0))
        };
        let plant = serde_json::to_value(self.plant.summary(Some(o.plant_port)))
            .map_err(|e| RigError::Invalid(format!("the plant summary: {e}")))?;
        let mut v = json!({
            "mode": self.mode.describe(),
            "maneuver": self.maneuver,
            "script": self.script_path.as_ref().map(|s| s.display().to_string()),
            "seed": self.seed,
            "period_us": u64::try_from(self.period.as_micros()).unwrap_or(u64::MAX),
            "periods_requested": self.periods,
            "periods_run": o.records.len(),
            "interrupted": o.interrupted,
            "error": o.error,
            "indicators": {
                "max_yaw_rate_deg_s": ind.max_yaw_rate.to_degrees(),
                "max_sideslip_deg": ind.max_sideslip.to_degrees(),
                "min_sideslip_deg": ind.min_sideslip.to_degrees(),
                "max_lateral_acceleration_m_s2": ind.max_lateral_acceleration,
            },
            "vdc": match &o.vdc_stats {
                None => Value::Null,
                Some(n) => json!({
                    "steps": n.steps,
                    "interventions": o.vdc_interventions(),
                    "degraded": o.vdc_degraded(),
                    "max_step_gap_s": o.max_vdc_step_gap(),
                    "accepted": n.accepted,
                    "bad_length": n.bad_length,
                    "bad_checksum": n.bad_checksum,
                    "bad_counter": n.bad_counter,
                    "invalid": n.invalid,
                    "sent": n.sent,
                    "send_dropped": n.send_dropped,
                    "port": port_json(&o.vdc_port),
                }),
            },
            "gateway": {
                "B1->B2": direction(0),
                "B2->B1": direction(1),
                "echoes_suppressed": g.echoes_suppressed,
                "send_queue_full": g.send_queue_full,
                "backlog_dropped": g.backlog_dropped,
                "fault_records": self.faults.total(),
                "fault_records_not_kept": self.faults.not_kept(),
                "forwarding_latency_max_us": us(u128::from(g.forwarding.max())),
                "forwarding_latency_mean_us": mean_us(&g.forwarding),
                "ports": {"B1": port_json(&o.gateway_ports[0]), "B2": port_json(&o.gateway_ports[1])},
            },
            "plant": plant,
        });
        if let Some(obj) = v.as_object_mut() {
            if let Some(w) = self.wall_time_s {
                obj.insert("wall_time_s".into(), w.into());
            }
            if let Some(rt) = &self.rt {
                obj.insert("rt".into(), json!(rt));
            }
        }
        Ok(v)
    }

    /// What the terminal shows.
    pub fn text(&self) -> String {
        let o = &self.outcome;
        let ind = &self.indicators;
        let mut t = String::new();
        let _ = writeln!(
            t,
            "bench run ({}): {} periods",
            self.mode.describe(),
            o.records.len()
        );
        let _ = writeln!(t, "paper indicators:");
        let _ = writeln!(
            t,
            "  max yaw rate            {:9.3} deg/s",
            ind.max_yaw_rate.to_degrees()
        );
        let _ = writeln!(
            t,
            "  max sideslip            {:9.3} deg",
            ind.max_sideslip.to_degrees()
        );
        let _ = writeln!(
            t,
            "  min sideslip            {:9.3} deg",
            ind.min_sideslip.to_degrees()
        );
        let _ = writeln!(
            t,
            "  max lateral accel.      {:9.3} m/s^2",
            ind.max_lateral_acceleration
        );
        match &o.vdc_stats {
            None => {
                let _ = writeln!(t, "VDC: none (--no-vdc)");
            }
            Some(n) => {
                let _ = writeln!(
                    t,
                    "VDC: {} steps, {} intervening, {} degraded; longest gap \
                     between steps {:.1} ms; frames accepted {}, bad checksum {}, bad counter {}, \
                     invalid {}",
                    n.steps,
                    o.vdc_interventions(),
                    o.vdc_degraded(),
                    o.max_vdc_step_gap() * 1e3,
                    n.accepted,
                    n.bad_checksum,
                    n.bad_counter,
                    n.invalid
                );
            }
        }
        for (i, name) in [(0, "B1->B2"), (1, "B2->B1")] {
            let c = &o.faults[i];
            let _ = writeln!(
                t,
                "gateway {name}: received {}, forwarded {}, dropped {}, modified {}, delayed {}, injected {}",
                o.gateway.received[i],
                o.forwarded(i),
                c.dropped,
                c.modified,
                c.delayed,
                c.injected
            );
        }
        t
    }

    /// Writes `trace.csv`, `vdc.csv`, `faults.jsonl` (with a script) and, last, as the
    /// mark of a complete set, `summary.json` into `dir`.
    pub fn write_files(&self, dir: &Path) -> Result<()> {
        files::create_dir(dir)?;
        let trace = files::trace_csv(self.plant.io(), &self.outcome.records);
        write_atomic(&dir.join("trace.csv"), trace.as_bytes())?;
        let vdc = files::vdc_csv(&self.outcome.vdc_steps);
        write_atomic(&dir.join("vdc.csv"), vdc.as_bytes())?;
        if self.script_path.is_some() {
            let mut text = Vec::new();
            let path = dir.join("faults.jsonl");
            write_events(&mut text, self.faults.events(), &self.fault_names)
                .map_err(|e| RigError::write(&path, e))?;
            write_atomic(&path, &text)?;
        }
        let summary = self.summary_json()?;
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| RigError::Invalid(format!("summary.json: {e}")))?
            + "\n";
        write_atomic(&dir.join("summary.json"), text.as_bytes())
    }
}
