//! Sharding a campaign across machines: `--shard K/N` runs the faults whose index i
//! has i % N == K (every shard also runs the fault-free reference, which each loss
//! needs), and `--merge DIR...` reads the shards' outputs back into the files of one
//! unsharded run. Nothing is re-run: results.csv holds every indicator value exactly
//! (shortest round-trip decimals), so each row's losses and flags are recomputed from
//! it bit for bit; the regenerated line must equal the shard's, which catches a shard
//! written by a different build or edited by hand.
//!
//! A shard directory holds, besides the usual files, `campaign.toml`, a copy of the
//! campaign file it ran, and its summary.json names the shard, the campaign's hash
//! and the campaign's fault count. The merge refuses shards of different campaigns
//! (hashes differ) and names the fault indices missing or present twice.
//!
//! The hash is a 64-bit FNV-1a of the campaign file's bytes, written here: it guards
//! against merging the wrong directories by mistake, not against an adversary, so a
//! cryptographic hash (and a dependency for it) buys nothing; 64 bits make an
//! accidental collision between two campaign files practically impossible.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};

use serde_json::Value;

use super::CampaignOutcome;
use super::file::{self, Campaign};
use super::report::{self, Row, RunValues};
use crate::error::{Result, RigError};

/// `Err(RigError::Invalid(format!(...)))`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err(RigError::Invalid(format!($($arg)*)))
    };
}

/// The copy of the campaign file in a shard's directory.
pub const CAMPAIGN_COPY: &str = "campaign.toml";

/// `K/N`: shard K of N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// K, from 0.
    pub index: usize,
    /// N, at least 1.
    pub count: usize,
}

impl ShardSpec {
    /// Whether fault `i` belongs to this shard.
    pub fn owns(self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Parses `K/N` (the message says what is wrong, for the caller to show with the value).
pub fn parse_spec(text: &str) -> Result<ShardSpec, String> {
    let (k, n) = text
        .split_once('/')
        .ok_or("expected K/N, shard K of N shards (e.g. 0/2)")?;
    let number = |part: &str, what: &str| {
        part.trim()
            .parse::<usize>()
            .map_err(|_| format!("{what} {part:?} is not a whole number (expected K/N, e.g. 0/2)"))
    };
    let index = number(k, "K")?;
    let count = number(n, "N")?;
    if count == 0 {
        return Err("N must be at least 1 (expected K/N, e.g. 0/2)".into());
    }
    if index >= count {
        return Err(format!(
            "K must be below N: the shards of {count} are 0/{count} to {}/{count}",
            count - 1
        ));
    }
    Ok(ShardSpec { index, count })
}

/// 64-bit FNV-1a.
fn fnv1a64(bytes: &[u8]) -> u64 {
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes
        .iter()
        .fold(OFFSET_BASIS, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

/// The campaign file's identity as summary.json names it: `fnv1a64:<16 hex digits>`.
pub fn campaign_hash(bytes: &[u8]) -> String {
    format!("fnv1a64:{:016x}", fnv1a64(bytes))
}

/// What the merge reads of one shard directory.
struct ShardOutput {
    dir: PathBuf,
    spec: ShardSpec,
    total: usize,
    hash: String,
    campaign_name: String,
    file: String,
    maneuver: String,
    threads: usize,
    wall_time_s: f64,
    campaign_text: String,
}

fn read_text(path: &Path) -> Result<String> {
    fs::read_to_string(path).map_err(|e| RigError::read(path, e))
}

fn read_shard(dir: &Path) -> Result<ShardOutput> {
    let summary_path = dir.join("summary.json");
    let at = summary_path.display();
    let summary: Value = serde_json::from_str(&read_text(&summary_path)?)
        .map_err(|e| RigError::Invalid(format!("{at}: not JSON: {e}")))?;
    let Some(shard) = summary.get("shard") else {
        bail!(
            "{at}: no \"shard\": not the output of `bench campaign --shard K/N` (an unsharded \
             run needs no merge)"
        );
    };
    let missing = |key: &str| RigError::Invalid(format!("{at}: missing or bad {key:?}"));
    let uint = |v: &Value, key: &str| -> Result<usize> {
        v.get(key)
            .and_then(Value::as_u64)
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| missing(key))
    };
    let string = |key: &str| -> Result<String> {
        summary
            .get(key)
            .and_then(Value::as_str)
            .map(str::to_string)
            .ok_or_else(|| missing(key))
    };
    let index = uint(shard, "index")?;
    let count = uint(shard, "count")?;
    if count == 0 || index >= count {
        bail!("{at}: shard {index}/{count} is not a shard");
    }
    let hash = string("campaign_hash")?;
    let copy = dir.join(CAMPAIGN_COPY);
    let campaign_text = read_text(&copy)?;
    let copy_hash = campaign_hash(campaign_text.as_bytes());
    if copy_hash != hash {
        bail!(
            "{}: hashes to {copy_hash}, but {at} says the shard ran {hash} (was it edited?)",
            copy.display()
        );
    }
    Ok(ShardOutput {
        dir: dir.to_path_buf(),
        spec: ShardSpec { index, count },
        total: uint(shard, "faults_total")?,
        hash,
        campaign_name: string("campaign")?,
        file: string("file")?,
        maneuver: string("maneuver")?,
        threads: uint(&summary, "threads")?,
        wall_time_s: summary
            .get("wall_time_s")
            .and_then(Value::as_f64)
            .ok_or_else(|| missing("wall_time_s"))?,
        campaign_text,
    })
}

/// Fault indices for a message: runs of consecutive ones as `a-b`, at most 24 items.
fn index_list(indices: &[usize]) -> String {
    let mut items = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let mut end = k;
        while end + 1 < indices.len() && indices[end + 1] == indices[end] + 1 {
            end += 1;
        }
        items.push(if end > k {
            format!("{}-{}", indices[k], indices[end])
        } else {
            indices[k].to_string()
        });
        k = end + 1;
    }
    const SHOWN: usize = 24;
    if items.len() > SHOWN {
        let more = items.len() - SHOWN;
        items.truncate(SHOWN);
        items.push(format!("... ({more} more)"));
    }
    items.join(", ")
}

/// One results.csv line's run values, read back: (fault index or None for the
/// fault-free run, values).
fn parse_line(line: &str, axes: usize, at: &str) -> Result<(Option<usize>, RunValues)> {
    let cells: Vec<&str> = line.split(',').collect();
    let expected = 1 + axes + 4 * 4 + 4;
    if cells.len() != expected {
        bail!(
            "{at}: {} columns, the campaign's rows have {expected}",
            cells.len()
        );
    }
    let index = match cells[0] {
        "none" => None,
        c => Some(
            c.parse::<usize>()
                .map_err(|_| RigError::Invalid(format!("{at}: fault {c:?} is not an index")))?,
        ),
    };
    let mut edge = [0.0; 4];
    for (k, v) in edge.iter_mut().enumerate() {
        let c = cells[1 + axes + k];
        *v = c.parse().map_err(|_| {
            RigError::Invalid(format!("{at}: indicator value {c:?} is not a number"))
        })?;
    }
    let counter = |c: &str| {
        c.parse::<u64>()
            .map_err(|_| RigError::Invalid(format!("{at}: counter {c:?} is not a whole number")))
    };
    let values = RunValues {
        edge,
        dropped_b2_to_b1: counter(cells[expected - 2])?,
        vdc_degraded_steps: counter(cells[expected - 1])?,
    };
    Ok((index, values))
}

/// Shards read back into one campaign's runs: [`Merged::outcome`] reports the same
/// bytes as one unsharded run (timing fields aside).
pub struct Merged {
    campaign: Campaign,
    file: String,
    hash: String,
    maneuver: String,
    reference: RunValues,
    rows: Vec<Row>,
    threads: usize,
    wall_time_s: f64,
}

impl Merged {
    /// The merged runs as one campaign's outcome (the shards' summed wall time).
    pub fn outcome(&self) -> CampaignOutcome<'_> {
        CampaignOutcome {
            campaign: &self.campaign,
            file: self.file.clone(),
            hash: self.hash.clone(),
            maneuver: self.maneuver.clone(),
            reference: self.reference,
            rows: self.rows.clone(),
            planned: self.rows.len(),
            shard: None,
            campaign_text: None,
            partial: false,
            threads: self.threads,
            wall_time_s: self.wall_time_s,
        }
    }
}

/// Reads the `--shard K/N` output folders `dirs` of one campaign: checks they are one
/// campaign (same hash) covering every fault exactly once (else names the missing or
/// repeated fault indices), and that every row is what this build reports for its
/// values. Nothing is re-run.
pub fn merge(dirs: &[PathBuf]) -> Result<Merged> {
    if dirs.is_empty() {
        bail!("no shard folders to merge");
    }
    let mut shards = dirs
        .iter()
        .map(|d| read_shard(d))
        .collect::<Result<Vec<_>>>()?;
    shards.sort_by_key(|s| (s.spec.count, s.spec.index));
    let first = &shards[0];
    if let Some(other) = shards.iter().find(|s| s.hash != first.hash) {
        let list: Vec<String> = shards
            .iter()
            .map(|s| {
                format!(
                    "{} ({:?}, {}, shard {})",
                    s.dir.display(),
                    s.campaign_name,
                    s.hash,
                    s.spec
                )
            })
            .collect();
        bail!(
            "the shards come from different campaign files ({} differs from {}): {}",
            other.dir.display(),
            first.dir.display(),
            list.join("; ")
        );
    }
    if let Some(other) = shards.iter().find(|s| s.total != first.total) {
        bail!(
            "the shards ran different numbers of faults of the campaign ({} of them in {}, \
             {} in {}; was --limit different?)",
            first.total,
            first.dir.display(),
            other.total,
            other.dir.display()
        );
    }
    let total = first.total;
    let copy_name = first.dir.join(CAMPAIGN_COPY).display().to_string();
    let mut campaign =
        file::load_campaign(&first.campaign_text, &copy_name, &crate::inputs::rig_dbc())?;
    if total > campaign.faults.len() {
        bail!(
            "{}: the shards say the campaign has {total} faults, its file has {}",
            first.dir.display(),
            campaign.faults.len()
        );
    }
    campaign.faults.truncate(total);
    let axes = &campaign.axes;
    let header = report::csv_header(axes);

    let mut reference: Option<(RunValues, &Path)> = None;
    let mut slots: Vec<Vec<(Row, &Path)>> = vec![Vec::new(); total];
    for s in &shards {
        let path = s.dir.join("results.csv");
        let text = read_text(&path)?;
        let name = path.display();
        let mut lines = text.split_inclusive('\n');
        if lines.next() != Some(header.as_str()) {
            bail!("{name}:1: the header is not the campaign's results.csv header");
        }
        let (values, _) = match lines.next() {
            Some(line) => {
                let at = format!("{name}:2");
                let (index, values) = parse_line(line.trim_end_matches('\n'), axes.len(), &at)?;
                if index.is_some() {
                    bail!("{at}: expected the fault-free run (fault \"none\")");
                }
                (values, line)
            }
            None => bail!("{name}: no fault-free run"),
        };
        match &reference {
            None => reference = Some((values, &s.dir)),
            Some((r, dir)) if *r != values => bail!(
                "{name}:2: the fault-free run differs from the one in {} (shards of different \
                 builds of bench?)",
                dir.display()
            ),
            Some(_) => {}
        }
        let reference_values = reference.expect("set above").0;
        for (n, line) in lines.enumerate() {
            let at = format!("{name}:{}", n + 3);
            let (index, run) = parse_line(line.trim_end_matches('\n'), axes.len(), &at)?;
            let Some(i) = index else {
                bail!("{at}: a second fault-free run");
            };
            if i >= total {
                bail!(
                    "{at}: fault {i}, but the campaign has {total} faults (0-{})",
                    total - 1
                );
            }
            let row = Row::new(
                i,
                campaign.faults[i].0,
                run,
                &reference_values,
                &campaign.thresholds,
            );
            let mut again = String::new();
            report::csv_line(&mut again, axes, &run, Some(&row));
            if again != line {
                bail!(
                    "{at}: fault {i}'s row is not what this campaign reports for its values \
                     (another build of bench, or edited?):\n  file:     {}\n  expected: {}",
                    line.trim_end(),
                    again.trim_end()
                );
            }
            slots[i].push((row, &s.dir));
        }
    }

    let missing: Vec<usize> = (0..total).filter(|&i| slots[i].is_empty()).collect();
    let twice: Vec<usize> = (0..total).filter(|&i| slots[i].len() > 1).collect();
    let mut problems = Vec::new();
    if !twice.is_empty() {
        let where_: Vec<String> = slots[twice[0]]
            .iter()
            .map(|(_, d)| d.display().to_string())
            .collect();
        problems.push(format!(
            "{} faults are in more than one shard: {} (fault {} is in {})",
            twice.len(),
            index_list(&twice),
            twice[0],
            where_.join(" and ")
        ));
    }
    if !missing.is_empty() {
        let mut absent = Vec::new();
        let mut counts: Vec<usize> = shards.iter().map(|s| s.spec.count).collect();
        counts.dedup();
        for n in counts {
            for k in 0..n {
                if !shards
                    .iter()
                    .any(|s| s.spec == ShardSpec { index: k, count: n })
                {
                    absent.push(format!("{k}/{n}"));
                }
            }
        }
        let hint = if absent.is_empty() {
            " (a shard was stopped early: see its summary.json \"partial\")".to_string()
        } else {
            format!(" (no shard {} among the directories)", absent.join(", "))
        };
        problems.push(format!(
            "{} of the {total} faults are in no shard: {}{hint}",
            missing.len(),
            index_list(&missing)
        ));
    }
    if !problems.is_empty() {
        bail!(
            "the shards do not cover every fault exactly once: {}",
            problems.join("; ")
        );
    }

    let rows: Vec<Row> = slots
        .into_iter()
        .map(|mut v| v.pop().expect("one row per fault").0)
        .collect();
    Ok(Merged {
        file: first.file.clone(),
        hash: first.hash.clone(),
        maneuver: first.maneuver.clone(),
        reference: reference.expect("at least one shard").0,
        rows,
        // The merged run's timing: the compute the shards spent together.
        threads: shards.iter().map(|s| s.threads).max().unwrap_or(1),
        wall_time_s: shards.iter().map(|s| s.wall_time_s).sum(),
        campaign,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_the_published_test_vectors() {
        // From the FNV reference test suite.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn shard_specs_parse_and_bad_ones_say_why() {
        assert_eq!(parse_spec("1/3"), Ok(ShardSpec { index: 1, count: 3 }));
        assert!(parse_spec("2/2").unwrap_err().contains("K must be below N"));
        assert!(
            parse_spec("0/0")
                .unwrap_err()
                .contains("N must be at least 1")
        );
        assert!(parse_spec("02").unwrap_err().contains("expected K/N"));
        assert!(
            parse_spec("a/2")
                .unwrap_err()
                .contains("not a whole number")
        );
        assert!(
            parse_spec("-1/2")
                .unwrap_err()
                .contains("not a whole number")
        );
    }

    #[test]
    fn index_lists_join_runs_and_stop_after_24_items() {
        assert_eq!(index_list(&[1, 3, 4, 5, 9]), "1, 3-5, 9");
        let odd: Vec<usize> = (0..100).map(|i| 2 * i + 1).collect();
        let text = index_list(&odd);
        assert!(text.starts_with("1, 3, 5"), "{text}");
        assert!(text.ends_with("47, ... (76 more)"), "{text}");
    }

    #[test]
    fn every_fault_is_in_exactly_one_shard() {
        for n in 1..5 {
            for i in 0..20 {
                let owners = (0..n)
                    .filter(|&k| ShardSpec { index: k, count: n }.owns(i))
                    .count();
                assert_eq!(owners, 1, "fault {i} of {n} shards");
            }
        }
    }
}
