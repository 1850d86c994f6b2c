//! `bench campaign`: fault-injection campaigns in virtual time, the paper's first. A
//! campaign file names a maneuver, one fault template (any fault-scripts action with
//! its parameters) and a grid of start times, durations and optionally one numeric
//! parameter of the fault; every grid point is one closed-loop run of the default rig
//! on the simulated buses (`run_cmd::SimRig`, the `bench run --sim` loop). The file
//! and how each point's script is built: [`file`]. Standard output goes through
//! `output::outln!` (a closed pipe loses the text, never the files).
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
//! the whole maneuver and sideslip comes from replaying the records after the run, and
//! a full run costs a few milliseconds, so stopping early would save little and would
//! leave the other indicators of that run unknown for Table 1.
//!
//! Runs go to `--threads` worker threads; each result lands in its fault's slot, so
//! every file is written in fault order and its bytes do not depend on the thread
//! count. Ctrl-C abandons the runs in progress and starts no more; the finished runs
//! are written (each row names its fault index, so a gap shows; map cells with no
//! finished run are marked not run) and summary.json says `"partial": true`; the exit
//! code is then 130.
//!
//! With `--out DIR`: results.csv (one row per run), summary.json, tables.txt (Tables 1
//! and 2 and the verdict as printed), and per indicator `loss_map_<indicator>.csv` (a
//! matrix over the map's two axes) and `loss_map_<indicator>.svg` (a heatmap, cells
//! coloured by class, the loss in each cell's tooltip). The map's axes are the first
//! two swept axes in the order start, duration, parameter; a third swept axis is
//! folded into each cell by taking its largest loss.
//!
//! Sharding ([`shard`]): `--shard K/N` runs only the faults whose index i has
//! i % N == K (and the fault-free run), so N machines can share a campaign; `--merge
//! DIR...` reads their outputs back and writes the same bytes as one unsharded run.

mod file;
#[cfg(test)]
mod fuzz_tests;
mod report;
mod shard;

use std::fs;
use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use fault_scripts::Script;
use serde_json::json;

use crate::output::{self, out, outln};
use crate::run_cmd::SimRig;
use file::Campaign;
use report::{INDICATORS, Row, RunValues};
use shard::ShardSpec;

/// The default campaign, embedded.
const DEFAULT_CAMPAIGN: &str = include_str!("../../../deploy/campaigns/c1_paper.toml");
const DEFAULT_CAMPAIGN_NAME: &str = "<embedded deploy/campaigns/c1_paper.toml>";

/// When to show the progress line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ProgressMode {
    /// When stderr is a terminal.
    Auto,
    /// Always (also into a pipe or file).
    Always,
    /// Never.
    Never,
}

/// `bench campaign` options.
#[derive(Args, Debug)]
pub struct CampaignArgs {
    /// Campaign TOML (default: the paper's C1 campaign, 1310 faults).
    #[arg(value_name = "FILE")]
    file: Option<PathBuf>,
    /// Worker threads (default: the available cores).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Write results.csv, summary.json, tables.txt and the loss maps here (without it
    /// only the tables are printed).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Run only the first N faults (in fault order).
    #[arg(long, value_name = "N")]
    limit: Option<usize>,
    /// Progress on stderr (runs done, runs/s, ETA).
    #[arg(long, value_enum, default_value_t = ProgressMode::Auto)]
    progress: ProgressMode,
    /// Run only shard K of N: the faults whose index i has i % N == K (and the
    /// fault-free run); merge the shards' --out directories with --merge.
    #[arg(long, value_name = "K/N", value_parser = shard::parse_spec, requires = "out")]
    shard: Option<ShardSpec>,
    /// Merge the --out directories of `--shard K/N` runs of one campaign into the
    /// files of one unsharded run (nothing is re-run).
    #[arg(
        long,
        value_name = "SHARD_DIR",
        num_args = 1..,
        conflicts_with_all = ["file", "shard", "limit", "threads"]
    )]
    merge: Vec<PathBuf>,
}

/// The progress line on stderr: runs done of total, runs/s, time left.
struct Progress {
    enabled: bool,
    total: usize,
    started: Instant,
    last: Option<Instant>,
}

impl Progress {
    fn new(mode: ProgressMode, total: usize) -> Progress {
        Progress {
            enabled: match mode {
                ProgressMode::Auto => std::io::stderr().is_terminal(),
                ProgressMode::Always => true,
                ProgressMode::Never => false,
            },
            total,
            started: Instant::now(),
            last: None,
        }
    }

    /// Redraws at most five times a second, and always for the last run.
    fn update(&mut self, done: usize) {
        if !self.enabled {
            return;
        }
        let now = Instant::now();
        if done < self.total
            && self
                .last
                .is_some_and(|t| now - t < Duration::from_millis(200))
        {
            return;
        }
        self.last = Some(now);
        let elapsed = (now - self.started).as_secs_f64().max(1e-9);
        let rate = done as f64 / elapsed;
        let eta = if done == self.total {
            format!("done in {elapsed:.1} s")
        } else if done == 0 {
            "ETA ?".to_string()
        } else {
            let left = (self.total - done) as f64 / rate;
            format!("ETA {}:{:02}", (left / 60.0) as u64, (left % 60.0) as u64)
        };
        let width = self.total.to_string().len();
        eprint!(
            "\r{done:>width$}/{} runs, {rate:.0} runs/s, {eta}   ",
            self.total
        );
        let _ = std::io::stderr().flush();
    }

    fn finish(&self) {
        if self.enabled && self.last.is_some() {
            eprintln!();
        }
    }
}

/// Runs `bench campaign`.
pub fn run(args: CampaignArgs) -> Result<ExitCode> {
    output::finish(run_campaign(args))
}

fn run_campaign(args: CampaignArgs) -> Result<ExitCode> {
    if !args.merge.is_empty() {
        return shard::merge(&args.merge, args.out.as_deref());
    }
    let (text, file) = match &args.file {
        Some(path) => (
            fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?,
            path.display().to_string(),
        ),
        None => (
            DEFAULT_CAMPAIGN.to_string(),
            DEFAULT_CAMPAIGN_NAME.to_string(),
        ),
    };
    // The rig's network is needed to check the fault's message names; the rig itself
    // is built for the campaign's maneuver and period once they are known.
    let probe = SimRig::new(None, Duration::from_millis(1))?;
    let mut campaign = file::load_campaign(&text, &file, probe.dbc())?;
    drop(probe);
    let rig = SimRig::new(campaign.maneuver.as_deref(), campaign.period)?;
    let threads = match args.threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if let Some(limit) = args.limit {
        campaign.faults.truncate(limit);
    }
    let total = campaign.faults.len();
    let selected: Vec<usize> = (0..total)
        .filter(|&i| args.shard.is_none_or(|s| s.owns(i)))
        .collect();
    let planned = selected.len();

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed)) {
            eprintln!("warning: cannot catch Ctrl-C ({e}); it will end the campaign without files");
        }
    }
    let started = Instant::now();
    let empty = Script {
        version: 1,
        seed: campaign.seed,
        faults: Vec::new(),
    };
    let Some(reference) = rig.run(&empty, campaign.seed, &stop)? else {
        eprintln!("stopped by Ctrl-C before the fault-free run finished; nothing written");
        return Ok(ExitCode::from(130));
    };
    let reference = RunValues::of(&reference);

    let mut progress = Progress::new(args.progress, planned);
    let results = run_faults(
        &rig,
        &campaign,
        &selected,
        &reference,
        threads,
        &stop,
        &mut progress,
    )?;
    let elapsed = started.elapsed().as_secs_f64();
    let done: Vec<&Row> = results.iter().flatten().collect();
    let partial = done.len() < planned;
    let outcome = Outcome {
        campaign: &campaign,
        file: &file,
        hash: shard::campaign_hash(text.as_bytes()),
        maneuver: rig.maneuver_name(),
        reference,
        done,
        planned,
        shard: args.shard.map(|spec| (spec, total)),
        partial,
        threads,
        wall_time_s: elapsed,
    };
    if let (Some(dir), Some(_)) = (&args.out, args.shard) {
        // A shard carries its campaign, so the merge needs nothing but the shards.
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_file(&dir.join(shard::CAMPAIGN_COPY), &text)?;
    }
    report_outcome(&outcome, args.out.as_deref())?;
    if partial {
        eprintln!("stopped by Ctrl-C: results are partial");
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// What every output is made of: one campaign's runs, from this process or read back
/// from shards.
struct Outcome<'a> {
    campaign: &'a Campaign,
    /// The campaign file as the outputs name it.
    file: &'a str,
    /// [`shard::campaign_hash`] of the campaign file's bytes.
    hash: String,
    maneuver: &'a str,
    reference: RunValues,
    /// Finished faults in fault order.
    done: Vec<&'a Row>,
    /// Faults this process was to report (a shard's share, or all).
    planned: usize,
    /// A shard's spec and the campaign's fault count.
    shard: Option<(ShardSpec, usize)>,
    partial: bool,
    threads: usize,
    wall_time_s: f64,
}

/// Writes the files (with `out`) and prints the tables.
fn report_outcome(o: &Outcome, out: Option<&Path>) -> Result<()> {
    let campaign = o.campaign;
    let mut csv = report::csv_header(&campaign.axes);
    report::csv_line(&mut csv, &campaign.axes, &o.reference, None);
    for row in &o.done {
        report::csv_line(&mut csv, &campaign.axes, &row.run, Some(row));
    }
    let t = report::tables(o.done.iter().copied());
    let runs = o.done.len() as f64 + 1.0;
    let runs_per_s = runs / o.wall_time_s.max(1e-9);

    let shard_text = o.shard.map_or(String::new(), |(s, total)| {
        format!(", shard {s} of {total} faults")
    });
    let header = format!(
        "bench campaign {} ({}){shard_text}: {} of {} faults{}, {} fault, maneuver {}\n",
        campaign.name,
        o.file,
        o.done.len(),
        o.planned,
        if o.partial { " (partial: stopped)" } else { "" },
        campaign.action,
        o.maneuver
    );
    let tables_text = report::tables_text(&t);
    let verdict = report::verdict_text(campaign, &o.done);

    let mut map_files = Vec::new();
    if let Some(dir) = out {
        fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (k, (key, _, _)) in INDICATORS.iter().enumerate() {
            let map = report::loss_map(&campaign.axes, &o.done, k);
            let csv_name = format!("loss_map_{key}.csv");
            let svg_name = format!("loss_map_{key}.svg");
            write_file(&dir.join(&csv_name), &report::map_csv(&map, &campaign.axes))?;
            write_file(
                &dir.join(&svg_name),
                &report::map_svg(campaign, &map, k, &campaign.thresholds[k]),
            )?;
            map_files.push(csv_name);
            map_files.push(svg_name);
        }
        write_file(&dir.join("results.csv"), &csv)?;
        write_file(
            &dir.join("tables.txt"),
            &format!("{header}{tables_text}{verdict}"),
        )?;
        let summary = summary_json(o, &t, runs_per_s, &map_files);
        write_file(
            &dir.join("summary.json"),
            &(serde_json::to_string_pretty(&summary)? + "\n"),
        )?;
    }

    out!("{header}{tables_text}{verdict}");
    outln!(
        "wall time {:.2} s, {} runs (with the fault-free one), {:.1} runs/s on {} threads",
        o.wall_time_s,
        o.done.len() + 1,
        runs_per_s,
        o.threads
    );
    if let Some(dir) = out {
        outln!("files in {}", dir.display());
    }
    Ok(())
}

fn summary_json(
    o: &Outcome,
    t: &report::Tables,
    runs_per_s: f64,
    map_files: &[String],
) -> serde_json::Value {
    let campaign = o.campaign;
    let done = &o.done;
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
    let worst: Vec<serde_json::Value> = report::worst_faults(done, 5)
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
    let ref_values = o.reference.edge;
    let mut summary = json!({
        "campaign": campaign.name,
        "file": o.file,
        "campaign_hash": o.hash,
        "maneuver": o.maneuver,
        "fault": campaign.fault_name,
        "action": campaign.action,
        "parameter": campaign.parameter().map(|a| a.column.clone()),
        "grid": grid,
        "seed": campaign.seed,
        "period_us": u64::try_from(campaign.period.as_micros()).unwrap_or(u64::MAX),
        "faults_planned": o.planned,
        "faults_run": done.len(),
        "partial": o.partial,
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
        "survived": done.iter().filter(|r| !r.has_error()).count(),
        "worst_faults": worst,
        "maps": map_files,
        "threads": o.threads,
        "wall_time_s": o.wall_time_s,
        "runs_per_s": runs_per_s,
    });
    if let Some((spec, total)) = o.shard {
        summary["shard"] = json!({
            "index": spec.index,
            "count": spec.count,
            "faults_total": total,
        });
    }
    summary
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The `selected` faults on `threads` workers; slot `j` holds fault `selected[j]`'s
/// row (`None`: not run, the campaign was stopped).
fn run_faults(
    rig: &SimRig,
    campaign: &Campaign,
    selected: &[usize],
    reference: &RunValues,
    threads: usize,
    stop: &AtomicBool,
    progress: &mut Progress,
) -> Result<Vec<Option<Row>>> {
    let faults = &campaign.faults;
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
                    let (point, script) = &faults[i];
                    let outcome = rig.run(script, campaign.seed, stop).map(|run| {
                        run.map(|run| {
                            let run = RunValues::of(&run);
                            Row::new(i, *point, run, reference, &campaign.thresholds)
                        })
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
        progress.update(0);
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
                    first_error.get_or_insert(e.context(format!("fault {}", selected[j])));
                }
            }
            progress.update(finished);
        }
        progress.finish();
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    Ok(results)
}
