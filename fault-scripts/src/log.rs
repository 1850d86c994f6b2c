//! Fault records leaving the frame path: the one JSONL schema of a fault event, the
//! sinks that take records without blocking, and the writer thread of a live log.
//!
//! Every command that logs fault actions (`bench gateway --log`, `bench run`'s
//! `faults.jsonl`, campaigns) writes the same line for the same [`FaultEvent`]
//! ([`event_json`]); per-direction frame counts come from the engine
//! ([`crate::Engine::counters_by_direction`]), never from counting records.
//!
//! # The line
//!
//! One JSON object per record, keys in alphabetical order:
//!
//! | key | value |
//! |---|---|
//! | `time_s`, `time_ns` | script time of the action (receive time, or the injection's scheduled time) |
//! | `fault`, `fault_index` | the fault's name and index in the script; `"(engine)"` and no index for a frame the full delay queue lost |
//! | `action` | the action's script name |
//! | `direction` | `B1->B2` or `B2->B1` |
//! | `id` | the frame id in hex (`0x130`) |
//! | `change` | `dropped`, `delayed`, `duplicated`, `bits_flipped`, `bytes_changed`, `dlc_changed`, `id_changed`, `signal_changed`, `counter_changed`, `checksum_broken`, `checksum_recomputed`, `injected`, `queue_full` |
//! | `until_s`, `until_ns`; `copies`; `count`; `from`, `to` | the change's own values (delay end; extra copies; bits flipped; old and new dlc, id, signal, counter or checksum) |
//! | `dropped` | whether the frame was lost |
//! | `before`, `after` | the frame before and after this action, candump notation (`after` null when lost) |
//! | `changed_bytes` | payload byte indices that differ, when some do |
//! | `text` | the change in words |

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, TrySendError};
use serde_json::{Value, json};

use crate::engine::{Change, FaultEvent, FaultRecord, FaultSink};
use crate::script::{EXTENDED_KEY_FLAG, frame_key};

/// One fault event as its JSON object (see the module docs); `names` are the script's
/// fault names by index.
pub fn event_json(e: &FaultEvent, names: &[String]) -> Value {
    let fault = names.get(e.fault_index).map_or("(engine)", String::as_str);
    let mut v = json!({
        "time_s": e.time.as_secs_f64(),
        "time_ns": u64::try_from(e.time.as_nanos()).unwrap_or(u64::MAX),
        "fault": fault,
        "action": e.action,
        "direction": e.direction.name(),
        "id": format!("0x{:X}", frame_key(&e.before) & !EXTENDED_KEY_FLAG),
        "dropped": matches!(e.change, Change::Dropped | Change::QueueFull),
        "before": e.before.to_string(),
        "after": e.after.map(|f| f.to_string()),
        "text": e.change.to_string(),
    });
    let Some(obj) = v.as_object_mut() else {
        return v;
    };
    if e.fault_index != usize::MAX {
        obj.insert("fault_index".into(), e.fault_index.into());
    }
    let num = |x: f64| {
        serde_json::Number::from_f64(x)
            .map(Value::Number)
            .unwrap_or(Value::Null)
    };
    let ns = |d: std::time::Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
    let (kind, extra): (&str, Vec<(&str, Value)>) = match e.change {
        Change::Dropped => ("dropped", vec![]),
        Change::Delayed { until } => (
            "delayed",
            vec![
                ("until_s", until.as_secs_f64().into()),
                ("until_ns", ns(until).into()),
            ],
        ),
        Change::Duplicated { copies } => ("duplicated", vec![("copies", copies.into())]),
        Change::BitsFlipped { count } => ("bits_flipped", vec![("count", count.into())]),
        Change::BytesChanged => ("bytes_changed", vec![]),
        Change::DlcChanged { from, to } => (
            "dlc_changed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::IdChanged { from, to } => (
            "id_changed",
            vec![
                ("from", format!("0x{from:X}").into()),
                ("to", format!("0x{to:X}").into()),
            ],
        ),
        Change::SignalChanged { from, to } => {
            ("signal_changed", vec![("from", num(from)), ("to", num(to))])
        }
        Change::CounterChanged { from, to } => (
            "counter_changed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::ChecksumBroken { from, to } => (
            "checksum_broken",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::ChecksumRecomputed { from, to } => (
            "checksum_recomputed",
            vec![("from", from.into()), ("to", to.into())],
        ),
        Change::Injected => ("injected", vec![]),
        Change::QueueFull => ("queue_full", vec![]),
    };
    obj.insert("change".into(), kind.into());
    for (k, val) in extra {
        obj.insert(k.into(), val);
    }
    if let Some(after) = &e.after {
        let (b, a) = (e.before.data(), after.data());
        let changed: Vec<Value> = (0..b.len().max(a.len()))
            .filter(|&i| b.get(i) != a.get(i))
            .map(Value::from)
            .collect();
        if !changed.is_empty() {
            obj.insert("changed_bytes".into(), Value::Array(changed));
        }
    }
    v
}

/// Appends the JSONL lines of `events` to `out`.
pub fn write_events<W: Write>(
    out: &mut W,
    events: &[FaultEvent],
    names: &[String],
) -> io::Result<()> {
    for e in events {
        serde_json::to_writer(&mut *out, &event_json(e, names))?;
        out.write_all(b"\n")?;
    }
    Ok(())
}

/// Keeps records in memory for a log written after the run (virtual time), up to a
/// limit; beyond it they are counted, not kept.
#[derive(Debug, Clone)]
pub struct CollectSink {
    events: Vec<FaultEvent>,
    limit: usize,
    not_kept: u64,
}

impl CollectSink {
    /// A sink keeping at most `limit` records.
    pub fn new(limit: usize) -> Self {
        CollectSink {
            events: Vec::with_capacity(limit.min(4096)),
            limit,
            not_kept: 0,
        }
    }

    /// The records kept, in order.
    pub fn events(&self) -> &[FaultEvent] {
        &self.events
    }

    /// Records beyond the limit.
    pub fn not_kept(&self) -> u64 {
        self.not_kept
    }

    /// Records seen in all.
    pub fn total(&self) -> u64 {
        self.events.len() as u64 + self.not_kept
    }
}

impl FaultSink for CollectSink {
    fn record(&mut self, r: &FaultRecord<'_>) {
        if self.events.len() < self.limit {
            self.events.push(r.event());
        } else {
            self.not_kept += 1;
        }
    }
}

/// Hands each record to a [`FaultLog`] writer thread without blocking: a full channel
/// drops the record and counts it (the frame path never stalls on the disk).
#[derive(Debug)]
pub struct ChannelSink {
    tx: Option<Sender<FaultEvent>>,
    sent: u64,
    dropped: u64,
}

impl ChannelSink {
    /// A sink that only counts (no log).
    pub fn counting() -> Self {
        ChannelSink {
            tx: None,
            sent: 0,
            dropped: 0,
        }
    }

    /// Records handed to the writer.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Records the writer had no room for (or all, without a writer).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Closes the channel: the writer drains it and ends.
    pub fn close(&mut self) {
        self.tx = None;
    }
}

impl FaultSink for ChannelSink {
    fn record(&mut self, r: &FaultRecord<'_>) {
        match &self.tx {
            Some(tx) => match tx.try_send(r.event()) {
                Ok(()) => self.sent += 1,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => self.dropped += 1,
            },
            None => self.dropped += 1,
        }
    }
}

/// A live fault log: a writer thread that turns the records of a [`ChannelSink`] into
/// JSONL lines in a file.
#[derive(Debug)]
pub struct FaultLog {
    handle: JoinHandle<io::Result<u64>>,
    path: PathBuf,
}

impl FaultLog {
    /// Creates `path` and starts the writer; the sink's channel holds `capacity`
    /// records. `names` are the script's fault names by index.
    pub fn create(
        path: &Path,
        names: Vec<String>,
        capacity: usize,
    ) -> io::Result<(FaultLog, ChannelSink)> {
        let file = File::create(path)?;
        let (tx, rx): (Sender<FaultEvent>, Receiver<FaultEvent>) =
            crossbeam_channel::bounded(capacity);
        let handle = std::thread::Builder::new().name("fault-log".into()).spawn(
            move || -> io::Result<u64> {
                let mut out = BufWriter::with_capacity(1 << 16, file);
                let mut lines = 0u64;
                for event in rx.iter() {
                    write_events(&mut out, &[event], &names)?;
                    lines += 1;
                }
                out.flush()?;
                Ok(lines)
            },
        )?;
        let sink = ChannelSink {
            tx: Some(tx),
            sent: 0,
            dropped: 0,
        };
        Ok((
            FaultLog {
                handle,
                path: path.to_path_buf(),
            },
            sink,
        ))
    }

    /// The log's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Waits for the writer (close the sink first) and returns the lines written.
    pub fn finish(self) -> io::Result<u64> {
        self.handle
            .join()
            .unwrap_or_else(|_| Err(io::Error::other("the fault log writer thread panicked")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::Direction;
    use can_port::CanFrame;
    use std::time::Duration;

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::classic(CanFrame::make_id(id, false).unwrap(), data).unwrap()
    }

    #[test]
    fn lines_carry_names_frames_and_what_changed() {
        let names = vec!["flip".to_string()];
        let e = FaultEvent {
            time: Duration::from_micros(500_250),
            fault_index: 0,
            action: "bytes",
            direction: Direction::B2ToB1,
            before: frame(0x1A0, &[0x12, 0x34]),
            after: Some(frame(0x1A0, &[0xED, 0x34])),
            change: Change::BytesChanged,
        };
        let v = event_json(&e, &names);
        assert_eq!(v["fault"], "flip");
        assert_eq!(v["fault_index"], 0);
        assert_eq!(v["time_ns"], 500_250_000u64);
        assert_eq!(v["direction"], "B2->B1");
        assert_eq!(v["id"], "0x1A0");
        assert_eq!(v["before"], "1A0#1234");
        assert_eq!(v["after"], "1A0#ED34");
        assert_eq!(v["change"], "bytes_changed");
        assert_eq!(v["dropped"], false);
        assert_eq!(v["changed_bytes"], json!([0]));
        let q = FaultEvent {
            fault_index: usize::MAX,
            after: None,
            change: Change::QueueFull,
            ..e
        };
        let v = event_json(&q, &names);
        assert_eq!(v["fault"], "(engine)");
        assert_eq!(v["dropped"], true);
        assert!(v["after"].is_null());
        assert!(v.get("fault_index").is_none());
        let mut text = Vec::new();
        write_events(&mut text, &[e, q], &names).unwrap();
        let text = String::from_utf8(text).unwrap();
        assert_eq!(text.lines().count(), 2);
        assert!(text.starts_with("{\"action\":\"bytes\","), "{text}");
    }

    #[test]
    fn the_writer_thread_writes_what_the_sink_took() {
        let dir = std::env::temp_dir().join(format!("fault-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("faults.jsonl");
        let (log, mut sink) = FaultLog::create(&path, vec!["cut".into()], 2).unwrap();
        let before = frame(0x130, &[1]);
        let record = FaultRecord {
            time: Duration::from_millis(3),
            fault_index: 0,
            fault_name: "cut",
            action: "drop",
            direction: Direction::B2ToB1,
            before,
            after: None,
            change: Change::Dropped,
        };
        for _ in 0..5 {
            sink.record(&record);
        }
        // A channel of two: some were taken, the rest counted, none lost silently.
        assert_eq!(sink.sent() + sink.dropped(), 5);
        sink.close();
        let lines = log.finish().unwrap();
        assert_eq!(lines, sink.sent());
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().count() as u64, sink.sent());
        assert!(text.lines().all(|l| l.contains("\"change\":\"dropped\"")));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
