//! `bench campaign`: a fault-injection campaign in virtual time (`rig::campaign`), with
//! a progress line on stderr, and the merge of shards.

use std::io::{IsTerminal as _, Write as _};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use rig::campaign::shard::{self, ShardSpec};
use rig::campaign::{CampaignOutcome, CampaignRun};

use crate::output::{self, out, outln};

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
    started: Instant,
    last: Option<Instant>,
}

impl Progress {
    fn new(mode: ProgressMode) -> Progress {
        Progress {
            enabled: match mode {
                ProgressMode::Auto => std::io::stderr().is_terminal(),
                ProgressMode::Always => true,
                ProgressMode::Never => false,
            },
            started: Instant::now(),
            last: None,
        }
    }

    /// Redraws at most five times a second, and always for the last run.
    fn update(&mut self, done: usize, total: usize) {
        if !self.enabled {
            return;
        }
        let now = Instant::now();
        if done < total
            && self
                .last
                .is_some_and(|t| now - t < Duration::from_millis(200))
        {
            return;
        }
        self.last = Some(now);
        let elapsed = (now - self.started).as_secs_f64().max(1e-9);
        let rate = done as f64 / elapsed;
        let eta = if done == total {
            format!("done in {elapsed:.1} s")
        } else if done == 0 {
            "ETA ?".to_string()
        } else {
            let left = (total - done) as f64 / rate;
            format!("ETA {}:{:02}", (left / 60.0) as u64, (left % 60.0) as u64)
        };
        let width = total.to_string().len();
        eprint!("\r{done:>width$}/{total} runs, {rate:.0} runs/s, {eta}   ");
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
        let merged = shard::merge(&args.merge)?;
        report(&merged.outcome(), args.out.as_ref())?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut campaign = match &args.file {
        Some(path) => {
            let text = std::fs::read_to_string(path).map_err(|e| rig::RigError::read(path, e))?;
            CampaignRun::load(text, path.display().to_string())?
        }
        None => CampaignRun::default_campaign()?,
    };
    let threads = match args.threads {
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if let Some(limit) = args.limit {
        campaign.limit(limit);
    }
    let stop = Arc::new(AtomicBool::new(false));
    crate::signals::stop_on_ctrl_c(&stop, "it will end the campaign without files");
    let mut progress = Progress::new(args.progress);
    let outcome = campaign.run(threads, args.shard, &stop, &mut |done, total| {
        progress.update(done, total)
    });
    progress.finish();
    let Some(outcome) = outcome? else {
        eprintln!("stopped by Ctrl-C before the fault-free run finished; nothing written");
        return Ok(ExitCode::from(130));
    };
    report(&outcome, args.out.as_ref())?;
    if outcome.partial {
        eprintln!("stopped by Ctrl-C: results are partial");
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the files (with `out`) and prints the tables.
fn report(o: &CampaignOutcome<'_>, out: Option<&PathBuf>) -> Result<()> {
    if let Some(dir) = out {
        o.write_files(dir)?;
    }
    out!("{}", o.text());
    outln!(
        "wall time {:.2} s, {} runs (with the fault-free one), {:.1} runs/s on {} threads",
        o.wall_time_s,
        o.rows.len() + 1,
        o.runs_per_s(),
        o.threads
    );
    if let Some(dir) = out {
        outln!("files in {}", dir.display());
    }
    Ok(())
}
