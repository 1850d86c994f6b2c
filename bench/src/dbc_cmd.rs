//! `bench dbc ...`: check, decode, encode and dump DBC files.

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use can_port::CanFrame;
use can_port::candump::{LogEvent, LogReader, ReadError};
use clap::Subcommand;
use dbc::codec::{DatabaseCodec, MessageCodec, RawValue};
use dbc::{ByteOrder, Dbc, Message, Multiplexing, Signal, ValueType};

use crate::output::{self, outln};

/// The `bench dbc` subcommands.
#[derive(Subcommand)]
pub enum DbcCommand {
    /// Parse DBC files and print their warnings and errors.
    Check {
        /// DBC files to check.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Decode a candump -L log into one JSON line per frame.
    Decode {
        /// The DBC file.
        dbc: PathBuf,
        /// The candump -L log (standard input when omitted).
        log: Option<PathBuf>,
    },
    /// Encode one message and print it as a candump frame (`123#0011...`).
    Encode {
        /// The DBC file.
        dbc: PathBuf,
        /// The message name.
        message: String,
        /// Physical signal values, `SIGNAL=VALUE` (VALUE a number or a value
        /// description of the signal).
        values: Vec<String>,
    },
    /// List messages, signals and the bit layout of each message.
    Dump {
        /// The DBC file.
        dbc: PathBuf,
    },
}

/// Runs a `bench dbc` subcommand.
pub fn run(cmd: DbcCommand) -> anyhow::Result<ExitCode> {
    // A closed stdout (`bench dbc decode ... | head`) ends the output, not an error:
    // the first failed write stops the command, and `finish` makes that a success.
    output::finish(run_inner(cmd))
}

fn run_inner(cmd: DbcCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        DbcCommand::Check { files } => check(&files),
        DbcCommand::Decode { dbc, log } => decode(&dbc, log.as_deref()),
        DbcCommand::Encode {
            dbc,
            message,
            values,
        } => encode(&dbc, &message, &values),
        DbcCommand::Dump { dbc } => dump(&dbc),
    }
}

fn load(path: &Path) -> anyhow::Result<Dbc> {
    let parsed = dbc::load(path).with_context(|| format!("loading {}", path.display()))?;
    Ok(parsed.dbc)
}

fn check(files: &[PathBuf]) -> anyhow::Result<ExitCode> {
    let mut out = BufWriter::new(output::stdout());
    let mut failed = 0;
    for path in files {
        match dbc::load(path) {
            Ok(parsed) => {
                for warning in &parsed.warnings {
                    writeln!(out, "{warning}")?;
                }
                // Signals the codec can never decode (the parser has warned about
                // most of them already, with their position).
                let codec = DatabaseCodec::new(&parsed.dbc);
                for (message, mc) in parsed.dbc.messages.iter().zip(codec.messages()) {
                    for (i, signal) in message.signals.iter().enumerate() {
                        if let Some(why) = mc.signal_problem(i) {
                            writeln!(
                                out,
                                "{}: note: signal {} of message {} is never decoded: {why}",
                                path.display(),
                                signal.name,
                                message.name
                            )?;
                        }
                    }
                }
                let signals: usize = parsed.dbc.messages.iter().map(|m| m.signals.len()).sum();
                writeln!(
                    out,
                    "{}: ok: {} messages, {} signals, {} warnings",
                    path.display(),
                    parsed.dbc.messages.len(),
                    signals,
                    parsed.warnings.len()
                )?;
            }
            Err(err) => {
                failed += 1;
                writeln!(out, "{err}")?;
                writeln!(out, "{}: failed", path.display())?;
            }
        }
    }
    if files.len() > 1 {
        writeln!(out, "{} files checked, {} failed", files.len(), failed)?;
    }
    out.flush()?;
    Ok(if failed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Writes a JSON string (escaped by serde_json).
fn json_str(out: &mut impl Write, s: &str) -> io::Result<()> {
    serde_json::to_writer(&mut *out, s).map_err(io::Error::other)
}

/// Writes a JSON number in its shortest round-trip form; NaN and infinities, which
/// JSON cannot hold, are written as `null`.
fn json_f64(out: &mut impl Write, v: f64) -> io::Result<()> {
    if v.is_finite() {
        serde_json::to_writer(&mut *out, &v).map_err(io::Error::other)
    } else {
        out.write_all(b"null")
    }
}

fn json_raw(out: &mut impl Write, raw: RawValue) -> io::Result<()> {
    match raw {
        RawValue::Unsigned(u) => write!(out, "{u}"),
        RawValue::Signed(i) => write!(out, "{i}"),
        RawValue::Float(f) => json_f64(out, f),
    }
}

/// One decoded frame as a JSON line.
fn write_frame_json(
    out: &mut impl Write,
    t: f64,
    frame: &CanFrame,
    message: Option<&MessageCodec>,
    decoded: &mut Vec<dbc::codec::DecodedSignal>,
) -> io::Result<()> {
    out.write_all(b"{\"t\": ")?;
    json_f64(out, t)?;
    write!(
        out,
        ", \"id\": {}, \"extended\": {}, \"message\": ",
        frame.raw_id(),
        frame.is_extended()
    )?;
    let Some(message) = message else {
        return out.write_all(b"null, \"signals\": {}, \"raw\": {}}\n");
    };
    json_str(out, message.name())?;
    message.decode(frame.data(), decoded);
    out.write_all(b", \"signals\": {")?;
    for (k, d) in decoded.iter().enumerate() {
        if k > 0 {
            out.write_all(b", ")?;
        }
        json_str(out, message.signal_name(d.index).unwrap_or_default())?;
        out.write_all(b": ")?;
        json_f64(out, d.physical)?;
    }
    out.write_all(b"}, \"raw\": {")?;
    for (k, d) in decoded.iter().enumerate() {
        if k > 0 {
            out.write_all(b", ")?;
        }
        json_str(out, message.signal_name(d.index).unwrap_or_default())?;
        out.write_all(b": ")?;
        json_raw(out, d.raw)?;
    }
    out.write_all(b"}}\n")
}

fn decode(dbc_path: &Path, log: Option<&Path>) -> anyhow::Result<ExitCode> {
    let dbc = load(dbc_path)?;
    let codec = DatabaseCodec::new(&dbc);
    let (input, log_name): (Box<dyn BufRead>, String) = match log {
        Some(path) => (
            Box::new(BufReader::with_capacity(
                1 << 16,
                File::open(path).with_context(|| format!("opening log {}", path.display()))?,
            )),
            path.display().to_string(),
        ),
        None => (Box::new(io::stdin().lock()), "<stdin>".to_string()),
    };
    let mut out = BufWriter::with_capacity(1 << 16, output::stdout());
    let mut reader = LogReader::new(input);
    let mut decoded = Vec::new();
    let mut time_text = String::new();
    let mut bad_lines = 0usize;
    loop {
        let line = match reader.next_line() {
            Ok(Some(line)) => line,
            Ok(None) => break,
            Err(ReadError::Line(e)) => {
                bad_lines += 1;
                out.flush()?;
                eprintln!(
                    "{log_name}:{}:{}: expected {}, found {}",
                    e.line, e.column, e.expected, e.found
                );
                continue;
            }
            Err(ReadError::Io(e)) => {
                return Err(e).with_context(|| format!("reading {log_name}"));
            }
        };
        // The decimal timestamp parsed as one number, so `t` is the f64 nearest to
        // what the log says.
        time_text.clear();
        use std::fmt::Write as _;
        let _ = write!(
            time_text,
            "{}.{:09}",
            line.timestamp.as_secs(),
            line.timestamp.subsec_nanos()
        );
        let t: f64 = time_text.parse().unwrap_or(line.timestamp.as_secs_f64());
        match line.event {
            LogEvent::Frame(frame) => {
                let message = codec.frame_message(frame.raw_id(), frame.is_extended());
                write_frame_json(&mut out, t, &frame, message, &mut decoded)?;
            }
            LogEvent::Error(e) => {
                out.write_all(b"{\"t\": ")?;
                json_f64(&mut out, t)?;
                writeln!(out, ", \"error_class\": {}}}", e.class)?;
            }
        }
    }
    out.flush()?;
    if bad_lines > 0 {
        eprintln!("{log_name}: {bad_lines} malformed lines skipped");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The physical value of `text` for `signal`: a number, or one of its value
/// descriptions.
fn physical_value(signal: &Signal, text: &str) -> anyhow::Result<f64> {
    if let Ok(v) = text.parse::<f64>() {
        return Ok(v);
    }
    if let Some(d) = signal
        .value_descriptions
        .iter()
        .find(|d| d.description == text)
    {
        return Ok(d.value as f64 * signal.factor + signal.offset);
    }
    bail!(
        "value `{text}` of signal {} is neither a number nor one of its value descriptions{}",
        signal.name,
        if signal.value_descriptions.is_empty() {
            String::new()
        } else {
            format!(
                " ({})",
                signal
                    .value_descriptions
                    .iter()
                    .map(|d| format!("{}={}", d.value, d.description))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    )
}

fn encode(dbc_path: &Path, message_name: &str, assignments: &[String]) -> anyhow::Result<ExitCode> {
    let dbc = load(dbc_path)?;
    let message: &Message = dbc
        .message_by_name(message_name)
        .with_context(|| format!("{} has no message {message_name}", dbc_path.display()))?;
    let codec = MessageCodec::new(message);
    let mut values = Vec::new();
    for assignment in assignments {
        let (name, text) = assignment
            .split_once('=')
            .with_context(|| format!("`{assignment}` is not SIGNAL=VALUE"))?;
        let index = codec.signal_index(name.trim()).with_context(|| {
            format!(
                "message {} has no signal {}; it has: {}",
                message.name,
                name.trim(),
                message
                    .signals
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        values.push((index, physical_value(&message.signals[index], text.trim())?));
    }
    let mut payload = codec
        .encode(&values)
        .with_context(|| format!("encoding {}", message.name))?;

    // Signals not given take their GenSigStartValue (raw) when they are present in
    // the payload so far; repeated so start values of nested switches take effect.
    let mut done: Vec<bool> = (0..message.signals.len())
        .map(|i| values.iter().any(|(k, _)| *k == i))
        .collect();
    for _ in 0..=dbc::codec::MAX_SWITCHES {
        let mut changed = false;
        for (i, signal) in message.signals.iter().enumerate() {
            if done[i] {
                continue;
            }
            let Some(start) = dbc.signal_start_value(message.id, &signal.name) else {
                done[i] = true;
                continue;
            };
            if codec.decode_signal(&payload, i).is_none() {
                continue;
            }
            done[i] = true;
            if let Err(e) = codec.write_raw(payload.as_mut_slice(), i, RawValue::Float(start)) {
                eprintln!("warning: GenSigStartValue of {} not used: {e}", signal.name);
            } else {
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }

    let format = dbc.frame_format(message.id);
    let id = CanFrame::make_id(message.id.id(), format.is_extended())
        .with_context(|| format!("message {} id", message.name))?;
    let frame = if format.is_fd() || payload.len() > 8 {
        let mut data = payload.to_vec();
        let len = can_port::frame::FD_LENGTHS
            .iter()
            .map(|&l| usize::from(l))
            .find(|&l| l >= data.len())
            .unwrap_or(64);
        data.resize(len, 0);
        CanFrame::fd(id, &data, true)?
    } else {
        CanFrame::classic(id, &payload)?
    };
    outln!("{frame}");
    Ok(ExitCode::SUCCESS)
}

fn mux_role(signal: &Signal) -> String {
    let own = match signal.multiplexing {
        Multiplexing::None => String::new(),
        Multiplexing::Multiplexor => "switch".into(),
        Multiplexing::Multiplexed(n) => format!("m{n}"),
        Multiplexing::MultiplexedMultiplexor(n) => format!("m{n} switch"),
    };
    let ext: Vec<String> = signal
        .extended_multiplexing
        .iter()
        .map(|e| {
            let ranges: Vec<String> = e
                .ranges
                .iter()
                .map(|&(a, b)| {
                    if a == b {
                        a.to_string()
                    } else {
                        format!("{a}-{b}")
                    }
                })
                .collect();
            format!("{} in {}", e.switch, ranges.join(","))
        })
        .collect();
    match (own.is_empty(), ext.is_empty()) {
        (_, true) => own,
        (true, false) => ext.join("; "),
        (false, false) => format!("{own} ({})", ext.join("; ")),
    }
}

fn dump(dbc_path: &Path) -> anyhow::Result<ExitCode> {
    let dbc = load(dbc_path)?;
    let mut out = BufWriter::new(output::stdout());
    let signal_count: usize = dbc.messages.iter().map(|m| m.signals.len()).sum();
    writeln!(
        out,
        "{}: {} messages, {} signals, {} nodes",
        dbc_path.display(),
        dbc.messages.len(),
        signal_count,
        dbc.nodes.len()
    )?;
    for message in &dbc.messages {
        let cycle = dbc
            .message_cycle_time(message.id)
            .map_or("-".to_string(), |ms| format!("{ms} ms"));
        writeln!(out)?;
        writeln!(
            out,
            "{} 0x{:X}{} ({}): {} bytes, sender {}, cycle {}",
            message.name,
            message.id.id(),
            if dbc.frame_format(message.id).is_extended() {
                " extended"
            } else {
                ""
            },
            message.id.id(),
            message.size,
            message.transmitter,
            cycle
        )?;
        if message.signals.is_empty() {
            continue;
        }
        writeln!(
            out,
            "  {:>2}  {:<28} {:>5} {:>3} {:<8} {:<8} {:>12} {:>12} {:>25} {:<8} {:<14} receivers",
            "#",
            "signal",
            "start",
            "len",
            "order",
            "type",
            "factor",
            "offset",
            "[min|max]",
            "unit",
            "mux"
        )?;
        for (i, s) in message.signals.iter().enumerate() {
            let order = match s.byte_order {
                ByteOrder::LittleEndian => "intel",
                ByteOrder::BigEndian => "motorola",
            };
            let vt = match s.value_type {
                ValueType::Unsigned => "unsigned",
                ValueType::Signed => "signed",
                ValueType::Float32 => "float",
                ValueType::Float64 => "double",
            };
            writeln!(
                out,
                "  {:>2}  {:<28} {:>5} {:>3} {:<8} {:<8} {:>12} {:>12} {:>25} {:<8} {:<14} {}",
                i,
                s.name,
                s.start_bit,
                s.size,
                order,
                vt,
                s.factor,
                s.offset,
                format!("[{}|{}]", s.min, s.max),
                s.unit,
                mux_role(s),
                s.receivers.join(",")
            )?;
        }
        write_grid(&mut out, message)?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// A grid of the payload bits (rows: bytes, columns: bit 7 .. 0) labelled with the
/// index of the signal covering each bit; `+` where several (multiplexed) signals
/// share a bit, `.` where none does.
fn write_grid(out: &mut impl Write, message: &Message) -> io::Result<()> {
    let bytes = (message.size as usize).clamp(1, 64);
    let mut owner: Vec<Option<usize>> = vec![None; bytes * 8];
    let mut shared = vec![false; bytes * 8];
    for (i, s) in message.signals.iter().enumerate() {
        for span in s.bit_spans().take_while(|span| span.byte < bytes) {
            for b in span.bits() {
                if owner[b].is_some() {
                    shared[b] = true;
                } else {
                    owner[b] = Some(i);
                }
            }
        }
    }
    writeln!(out, "  bit:     7   6   5   4   3   2   1   0")?;
    for byte in 0..bytes {
        write!(out, "  byte {byte:>2}")?;
        for bit in (0..8).rev() {
            let k = byte * 8 + bit;
            match (owner[k], shared[k]) {
                (_, true) => write!(out, "   +")?,
                (Some(i), false) => write!(out, " {i:>3}")?,
                (None, false) => write!(out, "   .")?,
            }
        }
        writeln!(out)?;
    }
    Ok(())
}
