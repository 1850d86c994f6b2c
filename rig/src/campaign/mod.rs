//! Fault-injection campaigns in virtual time, the paper's first. A campaign file names a
//! maneuver, one fault template (any fault-scripts action with its parameters) and a
//! grid of start times, durations and optionally one numeric parameter of the fault;
//! every grid point is one closed-loop run of the default rig on the simulated buses
//! ([`crate::RigSetup::run_sim`], the `bench run --sim` loop). The file and how each
//! point's script is built: [`file`]; the grid: [`grid`].
//!
//! The fault-free reference runs first. Each fault's four indicators are compared with
//! it as a performance loss in percent of the reference, signed so that positive means
//! less stable (the paper: larger maxima, a smaller minimum):
//! `(x - ref) / |ref|` for max yaw rate, max sideslip, max lateral acceleration and
//! `(ref - x) / |ref|` for min sideslip. A loss at or above an indicator's warning
//! threshold raises its warning flag, at or above its error threshold its error flag
//! (an error implies the warning of the same indicator, as in the paper's Table 2).
//! A fault the vehicle survives is one with no error flag.
//!
//! The paper's threshold manager stops a run at its first error. Here every run is
//! computed to the end and the error flagged instead: the indicators are maxima over
//! the whole maneuver, and stopping early would leave the other indicators of that run
//! unknown for Table 1.
//!
//! Runs go to worker threads; each result lands in its fault's slot, so every file is
//! written in fault order and its bytes do not depend on the thread count. A stop
//! request abandons the runs in progress and starts no more; the finished runs are
//! reported (each row names its fault index, so a gap shows; map cells with no
//! finished run are marked not run) and summary.json says `"partial": true`.
//!
//! The outputs ([`CampaignOutcome::write_files`]): results.csv (one row per run),
//! summary.json (written last: the mark of a complete set), tables.txt (Tables 1 and 2
//! and the verdict as printed), and per indicator `loss_map_<indicator>.csv` (a matrix
//! over the map's two axes) and `loss_map_<indicator>.svg` (a heatmap, cells coloured
//! by class, the loss in each cell's tooltip). The map's axes are the first two swept
//! axes in the order start, duration, parameter; a third swept axis is folded into
//! each cell by taking its largest loss.
//!
//! Sharding ([`shard`]): a shard runs only the faults whose index i has i % N == K (and
//! the fault-free run), so N machines can share a campaign; [`shard::merge`] reads
//! their outputs back and reports the same bytes as one unsharded run.

pub mod file;
#[cfg(test)]
mod fuzz_tests;
pub mod grid;
pub mod report;
pub mod shard;

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use fault_scripts::{NullSink, Script};
use serde_json::json;

pub use file::{Campaign, FaultPoint, Threshold, load_campaign};
pub use report::{INDICATORS, Row, RunValues, Tables};
pub use shard::ShardSpec;

use crate::error::{Result, RigError};
use crate::files::{self, write_atomic};
use crate::sim::RigSetup;

/// The default campaign (`deploy/campaigns/c1_paper.toml`), embedded.
pub const DEFAULT_CAMPAIGN: &str = include_str!("../../../deploy/campaigns/c1_paper.toml");
/// How errors and outputs name the embedded default campaign.
pub const DEFAULT_CAMPAIGN_NAME: &str = "<embedded deploy/campaigns/c1_paper.toml>";

/// A campaign ready to run: its file's text and name, the checked campaign, and the
/// rig it runs on.
pub struct CampaignRun {
    /// The campaign file's text (its hash names the campaign in shards).
    pub text: String,
    /// The campaign file as the outputs name it.
    pub file: String,
    /// The checked campaign.
    pub campaign: Campaign,
    /// The rig every run uses.
    pub setup: RigSetup,
}

impl CampaignRun {
    /// Loads the campaign `text` (named `file` in errors and outputs) and builds the
    /// default rig for its maneuver and period.
    pub fn load(text: String, file: String) -> Result<Self> {
        let rig_dbc = crate::inputs::rig_dbc();
        let campaign = load_campaign(&text, &file, &rig_dbc)?;
        let mut setup = RigSetup::default_rig(campaign.maneuver.as_deref())?;
        if setup.period != campaign.period {
            setup = RigSetup::new(
                (setup.dbc, setup.dbc_name),
                None,
                setup.vehicle,
                setup.maneuver,
                campaign.period,
            )?;
        }
        Ok(CampaignRun {
            text,
            file,
            campaign,
            setup,
        })
    }

    /// The embedded default campaign, the paper's C1.
    pub fn default_campaign() -> Result<Self> {
        Self::load(
            DEFAULT_CAMPAIGN.to_string(),
            DEFAULT_CAMPAIGN_NAME.to_string(),
        )
    }

    /// Keeps only the first `n` faults.
    pub fn limit(&mut self, n: usize) {
        self.campaign.faults.truncate(n);
    }

    /// Runs the fault-free reference, then the faults of `shard` (all without one) on
    /// `threads` workers; `progress(done, planned)` is called as runs finish. `stop`
    /// ends the campaign early: the runs done so far are reported, marked partial.
    /// `Ok(None)` when it was stopped before the reference finished.
    pub fn run(
        &self,
        threads: usize,
        shard: Option<ShardSpec>,
        stop: &AtomicBool,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Option<CampaignOutcome<'_>>> {
        let threads = threads.max(1);
        let total = self.campaign.faults.len();
        let selected: Vec<usize> = (0..total)
            .filter(|&i| shard.is_none_or(|s| s.owns(i)))
            .collect();
        let started = Instant::now();
        let empty = Script {
            seed: self.campaign.seed,
            ..Script::empty()
        };
        let reference = self
            .setup
            .run_sim(&empty, self.campaign.seed, stop, &mut NullSink)?;
        if let Some(e) = &reference.outcome.error {
            return Err(RigError::Invalid(format!("the fault-free run: {e}")));
        }
        if !reference.complete {
            return Ok(None);
        }
        let reference = RunValues::of(&reference);
        let results = self.run_faults(&selected, &reference, threads, stop, progress)?;
        let rows: Vec<Row> = results.into_iter().flatten().collect();
        let partial = rows.len() < selected.len();
        Ok(Some(CampaignOutcome {
            campaign: &self.campaign,
            file: self.file.clone(),
            hash: shard::campaign_hash(self.text.as_bytes()),
            maneuver: self.setup.maneuver.name.clone(),
            reference,
            rows,
            planned: selected.len(),
            shard: shard.map(|spec| (spec, total)),
            campaign_text: shard.map(|_| self.text.clone()),
            partial,
            threads,
            wall_time_s: started.elapsed().as_secs_f64(),
        }))
    }

    /// The `selected` faults on `threads` workers; slot `j` holds fault `selected[j]`'s
    /// row (`None`: not run, the campaign was stopped).
    fn run_faults(
        &self,
        selected: &[usize],
        reference: &RunValues,
        threads: usize,
        stop: &AtomicBool,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Option<Row>>> {
        let campaign = &self.campaign;
        let next = AtomicUsize::new(0);
        let (tx, rx) = crossbeam_channel::unbounded::<(usize, Result<Option<Row>>)>();
        let mut results: Vec<Option<Row>> = vec![None; selected.len()];
        let mut first_error = None;
        std::thread::scope(|scope| {
            for _ in 0..threads.min(selected.len().max(1)) {
                let tx = tx.clone();
                let next = &next;
                scope.spawn(move || {
                    loop {
                        if stop.load(Ordering::Relaxed) {
                            break;
                        }
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&i) = selected.get(j) else {
                            break;
                        };
                        let (point, script) = &campaign.faults[i];
                        let outcome = self
                            .setup
                            .run_sim(script, campaign.seed, stop, &mut NullSink)
                            .and_then(|run| {
                                if let Some(e) = &run.outcome.error {
                                    return Err(RigError::Invalid(e.clone()));
                                }
                                Ok(run.complete.then(|| {
                                    Row::new(
                                        i,
                                        *point,
                                        RunValues::of(&run),
                                        reference,
                                        &campaign.thresholds,
                                    )
                                }))
                            });
                        let failed = outcome.is_err();
                        if tx.send((j, outcome)).is_err() || failed {
                            break;
                        }
                    }
                });
            }
            drop(tx);
            let mut finished = 0usize;
            progress(0, selected.len());
            for (j, outcome) in rx.iter() {
                match outcome {
                    Ok(row) => {
                        if row.is_some() {
                            finished += 1;
                        }
                        results[j] = row;
                    }
                    Err(e) => {
                        stop.store(true, Ordering::Relaxed);
                        first_error.get_or_insert(RigError::Invalid(format!(
                            "fault {}: {e}",
                            selected[j]
                        )));
                    }
                }
                progress(finished, selected.len());
            }
        });
        if let Some(e) = first_error {
            return Err(e);
        }
        Ok(results)
    }
}

/// One campaign's runs, from this process or read back from shards: everything the
/// outputs are made of.
pub struct CampaignOutcome<'a> {
    /// The campaign.
    pub campaign: &'a Campaign,
    /// The campaign file as the outputs name it.
    pub file: String,
    /// [`shard::campaign_hash`] of the campaign file's bytes.
    pub hash: String,
    /// The maneuver's name.
    pub maneuver: String,
    /// The fault-free run.
    pub reference: RunValues,
    /// Finished faults in fault order.
    pub rows: Vec<Row>,
    /// Faults this process was to report (a shard's share, or all).
    pub planned: usize,
    /// A shard's spec and the campaign's fault count.
    pub shard: Option<(ShardSpec, usize)>,
    /// A shard's copy of its campaign file (written as `campaign.toml`).
    pub campaign_text: Option<String>,
    /// Stopped before every planned fault ran.
    pub partial: bool,
    /// Worker threads.
    pub threads: usize,
    /// Wall time [s].
    pub wall_time_s: f64,
}

impl CampaignOutcome<'_> {
    /// Table 1 and Table 2 counts.
    pub fn tables(&self) -> Tables {
        report::tables(self.rows.iter())
    }

    /// Runs per second, the fault-free one included.
    pub fn runs_per_s(&self) -> f64 {
        (self.rows.len() as f64 + 1.0) / self.wall_time_s.max(1e-9)
    }

    /// The header line of the text report.
    fn header(&self) -> String {
        let campaign = self.campaign;
        let shard_text = self.shard.map_or(String::new(), |(s, total)| {
            format!(", shard {s} of {total} faults")
        });
        format!(
            "bench campaign {} ({}){shard_text}: {} of {} faults{}, {} fault, maneuver {}\n",
            campaign.name,
            self.file,
            self.rows.len(),
            self.planned,
            if self.partial {
                " (partial: stopped)"
            } else {
                ""
            },
            campaign.action,
            self.maneuver
        )
    }

    /// What the terminal shows and tables.txt holds: the header, Tables 1 and 2, the
    /// worst faults and the verdict.
    pub fn text(&self) -> String {
        let rows: Vec<&Row> = self.rows.iter().collect();
        format!(
            "{}{}{}",
            self.header(),
            report::tables_text(&self.tables()),
            report::verdict_text(self.campaign, &rows)
        )
    }

    /// results.csv.
    pub fn results_csv(&self) -> String {
        let axes = &self.campaign.axes;
        let mut csv = report::csv_header(axes);
        report::csv_line(&mut csv, axes, &self.reference, None);
        for row in &self.rows {
            report::csv_line(&mut csv, axes, &row.run, Some(row));
        }
        csv
    }

    /// The loss maps' file names, per indicator the CSV then the SVG.
    pub fn map_files() -> Vec<String> {
        INDICATORS
            .iter()
            .flat_map(|(key, _, _)| [format!("loss_map_{key}.csv"), format!("loss_map_{key}.svg")])
            .collect()
    }

    /// Writes every output into `dir` (created), each file atomically and summary.json
    /// last, so a folder with a summary.json holds a complete set.
    pub fn write_files(&self, dir: &Path) -> Result<()> {
        files::create_dir(dir)?;
        let campaign = self.campaign;
        let rows: Vec<&Row> = self.rows.iter().collect();
        if let Some(text) = &self.campaign_text {
            // A shard carries its campaign, so the merge needs nothing but the shards.
            write_atomic(&dir.join(shard::CAMPAIGN_COPY), text.as_bytes())?;
        }
        for (k, (key, _, _)) in INDICATORS.iter().enumerate() {
            let map = report::loss_map(&campaign.axes, &rows, k);
            write_atomic(
                &dir.join(format!("loss_map_{key}.csv")),
                report::map_csv(&map, &campaign.axes).as_bytes(),
            )?;
            write_atomic(
                &dir.join(format!("loss_map_{key}.svg")),
                report::map_svg(campaign, &map, k, &campaign.thresholds[k]).as_bytes(),
            )?;
        }
        write_atomic(&dir.join("results.csv"), self.results_csv().as_bytes())?;
        write_atomic(&dir.join("tables.txt"), self.text().as_bytes())?;
        let summary = serde_json::to_string_pretty(&self.summary_json())
            .map_err(|e| RigError::Invalid(format!("summary.json: {e}")))?
            + "\n";
        write_atomic(&dir.join("summary.json"), summary.as_bytes())
    }

    /// summary.json.
    pub fn summary_json(&self) -> serde_json::Value {
        let campaign = self.campaign;
        let t = self.tables();
        let rows: Vec<&Row> = self.rows.iter().collect();
        let threshold_json: serde_json::Map<String, serde_json::Value> = INDICATORS
            .iter()
            .zip(&campaign.thresholds)
            .map(|((key, _, _), th)| {
                (
                    key.to_string(),
                    json!({"warning_pct": th.warning_pct, "error_pct": th.error_pct}),
                )
            })
            .collect();
        let table1: serde_json::Map<String, serde_json::Value> = INDICATORS
            .iter()
            .enumerate()
            .map(|(k, (key, _, _))| {
                (
                    key.to_string(),
                    json!({"warnings": t.warnings[k], "errors": t.errors[k]}),
                )
            })
            .collect();
        let grid: serde_json::Map<String, serde_json::Value> = campaign
            .axes
            .iter()
            .map(|a| (a.column.clone(), json!(a.len())))
            .collect();
        let worst: Vec<serde_json::Value> = report::worst_faults(&rows, 5)
            .iter()
            .map(|r| {
                let (k, loss) = r.worst();
                let mut point = serde_json::Map::new();
                point.insert("fault".into(), json!(r.index));
                for (axis, &i) in campaign.axes.iter().zip(&r.point.at) {
                    point.insert(axis.column.clone(), json!(axis.labels[i]));
                }
                point.insert("indicator".into(), json!(INDICATORS[k].0));
                point.insert("loss_pct".into(), json!(loss));
                point.insert(
                    "class".into(),
                    json!(report::Class::of(loss, &campaign.thresholds[k]).name()),
                );
                serde_json::Value::Object(point)
            })
            .collect();
        let ref_values = self.reference.edge;
        let mut summary = json!({
            "campaign": campaign.name,
            "file": self.file,
            "campaign_hash": self.hash,
            "maneuver": self.maneuver,
            "fault": campaign.fault_name,
            "action": campaign.action,
            "parameter": campaign.parameter().map(|a| a.column.clone()),
            "grid": grid,
            "seed": campaign.seed,
            "period_us": u64::try_from(campaign.period.as_micros()).unwrap_or(u64::MAX),
            "faults_planned": self.planned,
            "faults_run": rows.len(),
            "partial": self.partial,
            "error_threshold_policy": "run to the end, flagged",
            "reference": {
                "max_yaw_rate_deg_s": ref_values[0],
                "max_sideslip_deg": ref_values[1],
                "min_sideslip_deg": ref_values[2],
                "max_lateral_acceleration_m_s2": ref_values[3],
            },
            "thresholds": threshold_json,
            "table1": table1,
            "table2": {
                "correct_executions": t.by_warnings[0],
                "one_warning": t.by_warnings[1],
                "two_warnings": t.by_warnings[2],
                "three_warnings": t.by_warnings[3],
                "four_warnings": t.by_warnings[4],
                "errors": t.runs_with_error,
            },
            "survived": rows.iter().filter(|r| !r.has_error()).count(),
            "worst_faults": worst,
            "maps": Self::map_files(),
            "threads": self.threads,
            "wall_time_s": self.wall_time_s,
            "runs_per_s": self.runs_per_s(),
        });
        if let Some((spec, total)) = self.shard {
            summary["shard"] = json!({
                "index": spec.index,
                "count": spec.count,
                "faults_total": total,
            });
        }
        summary
    }
}
