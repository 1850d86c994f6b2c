//! The mapping file: which plant quantity goes into which DBC signal, in which unit,
//! and which signals are alive counters and checksums (TOML; the default is
//! deploy/rig/plant-map.toml, embedded as [`DEFAULT_MAP_TOML`]).
//!
//! [`compile`] checks the file against a DBC and the loop period and builds the
//! [`PlantIo`] the loop runs with. Every mistake (an unknown message or signal, a unit
//! that is not the quantity's kind or not the DBC signal's unit, a cycle that is not a
//! whole number of periods, a checksum that is not one whole byte) is a [`MapError`]
//! naming the file, line and column of the offending value.

use std::ops::Range;
use std::time::Duration;

use can_port::e2e::{AliveCounter, ChecksumKind};
use dbc::codec::MessageCodec;
use dbc::{ByteOrder, Dbc, Message, Signal, ValueType};
use serde::Deserialize;
use toml::Spanned;

use super::io::{
    ActuatorQuantity, Checksum, Counter, MAX_RECORDED, MAX_RX_MESSAGES, MAX_TX_MESSAGES, PlantIo,
    RxMessage, RxTarget, SensorQuantity, TxMessage, TxSignal, TxSource,
};

/// The default mapping of the plant onto the rig network DBC (deploy/rig/bench.dbc).
pub const DEFAULT_MAP_TOML: &str = include_str!("../../../deploy/rig/plant-map.toml");

/// A mapping file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file.
        file: String,
        /// What the OS said (in the message, so not also a `source()`).
        reason: std::io::Error,
    },
    /// Syntax, a wrong key, or a value that does not fit the DBC or the loop.
    #[error("{file}:{line}:{column}: {message}")]
    Invalid {
        /// The file.
        file: String,
        /// 1-based line (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    #[serde(default)]
    send: Vec<SendSpec>,
    #[serde(default)]
    receive: Vec<ReceiveSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SendSpec {
    message: Spanned<String>,
    cycle_ms: Option<Spanned<u32>>,
    offset_ms: Option<Spanned<u32>>,
    counter: Option<CounterSpec>,
    checksum: Option<ChecksumSpec>,
    signals: Vec<SignalSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ReceiveSpec {
    message: Spanned<String>,
    counter: Option<CounterSpec>,
    checksum: Option<ChecksumSpec>,
    max_counter_jump: Option<Spanned<u32>>,
    signals: Vec<SignalSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CounterSpec {
    signal: Spanned<String>,
    modulus: Option<Spanned<u32>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ChecksumSpec {
    signal: Spanned<String>,
    kind: Spanned<String>,
    data_id: Option<Spanned<u32>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SignalSpec {
    signal: Spanned<String>,
    quantity: Option<Spanned<String>>,
    unit: Option<Spanned<String>>,
    value: Option<Spanned<f64>>,
    #[serde(default)]
    record: bool,
}

/// What kind of physical quantity a unit measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dimension {
    Angle,
    AngularRate,
    Acceleration,
    Speed,
    Pressure,
}

/// The unit's name, its dimension, and the factor from SI to it.
const UNITS: &[(&str, Dimension, f64)] = &[
    ("rad", Dimension::Angle, 1.0),
    ("deg", Dimension::Angle, 180.0 / std::f64::consts::PI),
    ("rad/s", Dimension::AngularRate, 1.0),
    (
        "deg/s",
        Dimension::AngularRate,
        180.0 / std::f64::consts::PI,
    ),
    ("m/s^2", Dimension::Acceleration, 1.0),
    // Standard gravity (ISO 80000-3), as acceleration sensors specify it.
    ("g", Dimension::Acceleration, 1.0 / 9.806_65),
    ("m/s", Dimension::Speed, 1.0),
    ("km/h", Dimension::Speed, 3.6),
    ("Pa", Dimension::Pressure, 1.0),
    ("kPa", Dimension::Pressure, 1e-3),
    ("bar", Dimension::Pressure, 1e-5),
];

const SENSORS: &[(&str, SensorQuantity, Dimension)] = &[
    (
        "steering_wheel_angle",
        SensorQuantity::SteeringWheelAngle,
        Dimension::Angle,
    ),
    (
        "steering_wheel_speed",
        SensorQuantity::SteeringWheelSpeed,
        Dimension::AngularRate,
    ),
    ("yaw_rate", SensorQuantity::YawRate, Dimension::AngularRate),
    (
        "lateral_acceleration",
        SensorQuantity::LateralAcceleration,
        Dimension::Acceleration,
    ),
    (
        "longitudinal_acceleration",
        SensorQuantity::LongitudinalAcceleration,
        Dimension::Acceleration,
    ),
    (
        "wheel_speed_fl",
        SensorQuantity::WheelSpeed(0),
        Dimension::Speed,
    ),
    (
        "wheel_speed_fr",
        SensorQuantity::WheelSpeed(1),
        Dimension::Speed,
    ),
    (
        "wheel_speed_rl",
        SensorQuantity::WheelSpeed(2),
        Dimension::Speed,
    ),
    (
        "wheel_speed_rr",
        SensorQuantity::WheelSpeed(3),
        Dimension::Speed,
    ),
    (
        "vehicle_speed",
        SensorQuantity::VehicleSpeed,
        Dimension::Speed,
    ),
];

const ACTUATORS: &[(&str, ActuatorQuantity, Dimension)] = &[
    (
        "brake_pressure_fl",
        ActuatorQuantity::BrakePressure(0),
        Dimension::Pressure,
    ),
    (
        "brake_pressure_fr",
        ActuatorQuantity::BrakePressure(1),
        Dimension::Pressure,
    ),
    (
        "brake_pressure_rl",
        ActuatorQuantity::BrakePressure(2),
        Dimension::Pressure,
    ),
    (
        "brake_pressure_rr",
        ActuatorQuantity::BrakePressure(3),
        Dimension::Pressure,
    ),
];

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>) -> MapError {
        let (line, column) = line_column(self.text, span.start);
        MapError::Invalid {
            file: self.file.to_string(),
            line,
            column,
            message: message.into(),
        }
    }
}

fn line_column(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let before = text.get(..at).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[line_start..].chars().count() + 1)
}

/// Reads a mapping file and compiles it (see [`compile`]).
pub fn load(path: &std::path::Path, dbc: &Dbc, period: Duration) -> Result<PlantIo, MapError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|reason| MapError::Io {
        file: file.clone(),
        reason,
    })?;
    compile(&text, &file, dbc, period)
}

/// Parses mapping TOML (`file` names it in errors) and checks it against `dbc` and
/// the loop `period`.
pub fn compile(text: &str, file: &str, dbc: &Dbc, period: Duration) -> Result<PlantIo, MapError> {
    let cx = Ctx { text, file };
    let map: MapFile = toml::from_str(text).map_err(|e| {
        cx.err(
            e.span().unwrap_or(0..0),
            e.message().trim().replace('\n', " "),
        )
    })?;
    let period_us = period.as_micros();
    if period_us == 0 {
        return Err(cx.err(0..0, "the loop period must be at least 1 us"));
    }
    if map.send.len() > MAX_TX_MESSAGES {
        return Err(cx.err(0..0, format!("at most {MAX_TX_MESSAGES} [[send]] messages")));
    }
    if map.receive.len() > MAX_RX_MESSAGES {
        return Err(cx.err(
            0..0,
            format!("at most {MAX_RX_MESSAGES} [[receive]] messages"),
        ));
    }

    let mut tx = Vec::with_capacity(map.send.len());
    // Messages seen per cycle length so far, to spread them over successive periods.
    let mut per_cycle: Vec<(u32, u32)> = Vec::new();
    for spec in &map.send {
        let message = find_message(&cx, dbc, &spec.message)?;
        if tx.iter().any(|t: &TxMessage| t.name == message.name)
            || map
                .receive
                .iter()
                .any(|r| *r.message.get_ref() == message.name)
        {
            return Err(cx.err(
                spec.message.span(),
                format!("message {} is mapped twice", message.name),
            ));
        }
        let codec = MessageCodec::new(message);
        let cycle_ms = match &spec.cycle_ms {
            Some(c) if *c.get_ref() == 0 => {
                return Err(cx.err(c.span(), "cycle_ms must be > 0"));
            }
            Some(c) => *c.get_ref(),
            None => dbc.message_cycle_time(message.id).ok_or_else(|| {
                cx.err(
                    spec.message.span(),
                    format!(
                        "message {} has no GenMsgCycleTime in the DBC: give cycle_ms",
                        message.name
                    ),
                )
            })?,
        };
        let cycle_us = u128::from(cycle_ms) * 1000;
        if cycle_us % period_us != 0 {
            let span = spec
                .cycle_ms
                .as_ref()
                .map_or(spec.message.span(), |c| c.span());
            return Err(cx.err(
                span,
                format!(
                    "the {cycle_ms} ms cycle of {} is not a whole number of {period_us} us loop periods",
                    message.name
                ),
            ));
        }
        let cycle_periods = (cycle_us / period_us) as u64;
        let phase = match &spec.offset_ms {
            Some(o) => {
                let off_us = u128::from(*o.get_ref()) * 1000;
                if off_us % period_us != 0 || off_us >= cycle_us {
                    return Err(cx.err(
                        o.span(),
                        format!(
                            "offset_ms must be a whole number of loop periods below the cycle ({cycle_ms} ms)"
                        ),
                    ));
                }
                (off_us / period_us) as u64
            }
            None => {
                let slot = match per_cycle.iter_mut().find(|(c, _)| *c == cycle_ms) {
                    Some(entry) => {
                        entry.1 += 1;
                        entry.1
                    }
                    None => {
                        per_cycle.push((cycle_ms, 0));
                        0
                    }
                };
                u64::from(slot) % cycle_periods
            }
        };
        let counter = spec
            .counter
            .as_ref()
            .map(|c| counter(&cx, message, &codec, c))
            .transpose()?;
        let checksum = spec
            .checksum
            .as_ref()
            .map(|c| checksum(&cx, dbc, message, &codec, c))
            .transpose()?;
        let mut signals = Vec::with_capacity(spec.signals.len());
        for s in &spec.signals {
            let (index, signal) = find_signal(&cx, message, &codec, &s.signal)?;
            if counter.as_ref().is_some_and(|c| c.signal == index)
                || checksum.as_ref().is_some_and(|c| c.signal == index)
            {
                return Err(cx.err(
                    s.signal.span(),
                    format!(
                        "{} is the message's counter or checksum; the plant fills it",
                        signal.name
                    ),
                ));
            }
            if signals.iter().any(|t: &TxSignal| t.index == index) {
                return Err(cx.err(
                    s.signal.span(),
                    format!("signal {} is mapped twice", signal.name),
                ));
            }
            if s.record {
                return Err(cx.err(
                    s.signal.span(),
                    "`record` is for received signals; sent values are in the trace anyway",
                ));
            }
            let source = match (&s.quantity, &s.value) {
                (Some(q), None) => {
                    let Some(&(_, quantity, dim)) =
                        SENSORS.iter().find(|(n, _, _)| n == q.get_ref())
                    else {
                        let names: Vec<&str> = SENSORS.iter().map(|(n, _, _)| *n).collect();
                        return Err(cx.err(
                            q.span(),
                            format!(
                                "unknown sensor quantity `{}` (known: {})",
                                q.get_ref(),
                                names.join(", ")
                            ),
                        ));
                    };
                    let scale = unit_scale(&cx, signal, s, dim)?;
                    TxSource::Quantity { quantity, scale }
                }
                (None, Some(v)) => {
                    if s.unit.is_some() {
                        return Err(cx.err(
                            s.signal.span(),
                            "a constant `value` is given in the DBC signal's own unit; drop `unit`",
                        ));
                    }
                    TxSource::Constant(*v.get_ref())
                }
                _ => {
                    return Err(cx.err(
                        s.signal.span(),
                        "a sent signal needs exactly one of `quantity` (with `unit`) or `value`",
                    ));
                }
            };
            let (lo, hi) = encodable_range(signal);
            if let TxSource::Constant(v) = source
                && !(lo..=hi).contains(&v)
            {
                let span = s.value.as_ref().map_or(s.signal.span(), |v| v.span());
                return Err(cx.err(
                    span,
                    format!("value {v} is outside {}'s range [{lo}, {hi}]", signal.name),
                ));
            }
            signals.push(TxSignal {
                index,
                source,
                lo,
                hi,
            });
        }
        let id = can_port::CanFrame::make_id(message.id.id(), message.id.is_extended())
            .map_err(|e| cx.err(spec.message.span(), format!("{}: {e}", message.name)))?;
        if message.size > 8 {
            return Err(cx.err(
                spec.message.span(),
                format!(
                    "{} is {} bytes long; the plant sends classic frames (at most 8)",
                    message.name, message.size
                ),
            ));
        }
        tx.push(TxMessage::new(
            message.name.clone(),
            codec,
            id,
            cycle_ms,
            cycle_periods,
            phase,
            counter,
            checksum,
            signals,
        ));
    }

    let mut rx = Vec::with_capacity(map.receive.len());
    let mut recorded = Vec::new();
    for spec in &map.receive {
        let message = find_message(&cx, dbc, &spec.message)?;
        if rx.iter().any(|r: &RxMessage| r.name == message.name) {
            return Err(cx.err(
                spec.message.span(),
                format!("message {} is mapped twice", message.name),
            ));
        }
        let codec = MessageCodec::new(message);
        let counter = spec
            .counter
            .as_ref()
            .map(|c| counter(&cx, message, &codec, c))
            .transpose()?;
        let checksum = spec
            .checksum
            .as_ref()
            .map(|c| checksum(&cx, dbc, message, &codec, c))
            .transpose()?;
        let max_jump = match &spec.max_counter_jump {
            Some(j) => {
                let modulus = counter
                    .as_ref()
                    .map_or(0, |c| u32::from(c.counter.modulus()));
                if counter.is_none() {
                    return Err(cx.err(j.span(), "max_counter_jump needs a `counter`"));
                }
                if *j.get_ref() == 0 || *j.get_ref() >= modulus {
                    return Err(cx.err(
                        j.span(),
                        format!("max_counter_jump must be 1..{}", modulus.saturating_sub(1)),
                    ));
                }
                *j.get_ref() as u8
            }
            None => 1,
        };
        let mut targets = vec![None; codec.signal_count()];
        for s in &spec.signals {
            let (index, signal) = find_signal(&cx, message, &codec, &s.signal)?;
            if targets[index].is_some() {
                return Err(cx.err(
                    s.signal.span(),
                    format!("signal {} is mapped twice", signal.name),
                ));
            }
            if s.value.is_some() {
                return Err(cx.err(
                    s.signal.span(),
                    "`value` is for sent signals; a received one has a `quantity` or `record`",
                ));
            }
            let target = match (&s.quantity, s.record) {
                (Some(q), false) => {
                    let Some(&(_, quantity, dim)) =
                        ACTUATORS.iter().find(|(n, _, _)| n == q.get_ref())
                    else {
                        let names: Vec<&str> = ACTUATORS.iter().map(|(n, _, _)| *n).collect();
                        return Err(cx.err(
                            q.span(),
                            format!(
                                "unknown actuator quantity `{}` (known: {})",
                                q.get_ref(),
                                names.join(", ")
                            ),
                        ));
                    };
                    let scale = unit_scale(&cx, signal, s, dim)?;
                    let to_si = 1.0 / scale;
                    let range_si = if signal.max > signal.min {
                        (signal.min * to_si, signal.max * to_si)
                    } else {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    };
                    RxTarget::Actuator {
                        quantity,
                        to_si,
                        range_si,
                    }
                }
                (None, true) => {
                    if recorded.len() >= MAX_RECORDED {
                        return Err(cx.err(
                            s.signal.span(),
                            format!("at most {MAX_RECORDED} recorded signals"),
                        ));
                    }
                    recorded.push(format!("{}.{}", message.name, signal.name));
                    RxTarget::Record(recorded.len() - 1)
                }
                _ => {
                    return Err(cx.err(
                        s.signal.span(),
                        "a received signal needs exactly one of `quantity` (with `unit`) or `record = true`",
                    ));
                }
            };
            targets[index] = Some(target);
        }
        if message.id.is_extended() && message.id.id() > 0x1FFF_FFFF
            || !message.id.is_extended() && message.id.id() > 0x7FF
        {
            return Err(cx.err(
                spec.message.span(),
                format!("{} has an id that no CAN frame carries", message.name),
            ));
        }
        rx.push(RxMessage::new(
            message.name.clone(),
            codec,
            message.id.id(),
            message.id.is_extended(),
            counter,
            checksum,
            max_jump,
            targets,
        ));
    }
    Ok(PlantIo::new(tx, rx, recorded))
}

fn find_message<'d>(
    cx: &Ctx<'_>,
    dbc: &'d Dbc,
    name: &Spanned<String>,
) -> Result<&'d Message, MapError> {
    dbc.messages
        .iter()
        .find(|m| m.name == *name.get_ref())
        .ok_or_else(|| {
            cx.err(
                name.span(),
                format!(
                    "unknown message `{}`: the DBC has no such message",
                    name.get_ref()
                ),
            )
        })
}

fn find_signal<'m>(
    cx: &Ctx<'_>,
    message: &'m Message,
    codec: &MessageCodec,
    name: &Spanned<String>,
) -> Result<(usize, &'m Signal), MapError> {
    let index = codec.signal_index(name.get_ref()).ok_or_else(|| {
        cx.err(
            name.span(),
            format!(
                "unknown signal `{}.{}`: message {} has no such signal",
                message.name,
                name.get_ref(),
                message.name
            ),
        )
    })?;
    if let Some(problem) = codec.signal_problem(index) {
        return Err(cx.err(
            name.span(),
            format!(
                "signal {}.{} cannot be used: {problem}",
                message.name,
                name.get_ref()
            ),
        ));
    }
    if !matches!(
        signal_of(message, index).multiplexing,
        dbc::Multiplexing::None
    ) {
        return Err(cx.err(
            name.span(),
            format!(
                "signal {}.{} is multiplexed; the plant maps plain signals only",
                message.name,
                name.get_ref()
            ),
        ));
    }
    Ok((index, signal_of(message, index)))
}

fn signal_of(message: &Message, index: usize) -> &Signal {
    &message.signals[index]
}

/// The SI-to-unit factor, after checking the unit against the quantity and the DBC.
fn unit_scale(
    cx: &Ctx<'_>,
    signal: &Signal,
    spec: &SignalSpec,
    dim: Dimension,
) -> Result<f64, MapError> {
    let Some(unit) = &spec.unit else {
        return Err(cx.err(
            spec.signal.span(),
            format!(
                "signal {} needs a `unit` (the DBC signal's unit)",
                signal.name
            ),
        ));
    };
    let Some(&(_, unit_dim, scale)) = UNITS.iter().find(|(n, _, _)| n == unit.get_ref()) else {
        let names: Vec<&str> = UNITS.iter().map(|(n, _, _)| *n).collect();
        return Err(cx.err(
            unit.span(),
            format!(
                "unknown unit `{}` (known: {})",
                unit.get_ref(),
                names.join(", ")
            ),
        ));
    };
    if unit_dim != dim {
        return Err(cx.err(
            unit.span(),
            format!("unit `{}` does not measure this quantity", unit.get_ref()),
        ));
    }
    if !signal.unit.is_empty() && signal.unit != *unit.get_ref() {
        return Err(cx.err(
            unit.span(),
            format!(
                "unit `{}` is not the DBC's unit of {} (`{}`)",
                unit.get_ref(),
                signal.name,
                signal.unit
            ),
        ));
    }
    Ok(scale)
}

/// The physical values a signal can carry: its `[min|max]` (when it gives one)
/// intersected with what its raw bits can hold.
pub(crate) fn encodable_range(signal: &Signal) -> (f64, f64) {
    let (raw_lo, raw_hi) = match signal.value_type {
        ValueType::Unsigned => (0.0, 2f64.powi(signal.size.min(64) as i32) - 1.0),
        ValueType::Signed => {
            let half = 2f64.powi(signal.size.clamp(1, 64) as i32 - 1);
            (-half, half - 1.0)
        }
        ValueType::Float32 => (f64::from(f32::MIN), f64::from(f32::MAX)),
        ValueType::Float64 => (f64::MIN, f64::MAX),
    };
    let a = raw_lo * signal.factor + signal.offset;
    let b = raw_hi * signal.factor + signal.offset;
    let (mut lo, mut hi) = if a <= b { (a, b) } else { (b, a) };
    if signal.min < signal.max {
        lo = lo.max(signal.min);
        hi = hi.min(signal.max);
    }
    (lo, hi)
}

fn counter(
    cx: &Ctx<'_>,
    message: &Message,
    codec: &MessageCodec,
    spec: &CounterSpec,
) -> Result<Counter, MapError> {
    let (index, signal) = find_signal(cx, message, codec, &spec.signal)?;
    if signal.value_type != ValueType::Unsigned || signal.size > 8 {
        return Err(cx.err(
            spec.signal.span(),
            format!(
                "counter {} must be an unsigned signal of at most 8 bits",
                signal.name
            ),
        ));
    }
    let full = 1u32 << signal.size;
    let modulus = match &spec.modulus {
        Some(m) if *m.get_ref() < 2 || *m.get_ref() > full => {
            return Err(cx.err(
                m.span(),
                format!(
                    "modulus must be 2..={full} for the {}-bit {}",
                    signal.size, signal.name
                ),
            ));
        }
        Some(m) => *m.get_ref(),
        None => full,
    };
    Ok(Counter {
        signal: index,
        counter: AliveCounter::new(u8::try_from(modulus).unwrap_or(u8::MAX)),
    })
}

fn checksum(
    cx: &Ctx<'_>,
    dbc: &Dbc,
    message: &Message,
    codec: &MessageCodec,
    spec: &ChecksumSpec,
) -> Result<Checksum, MapError> {
    let (index, signal) = find_signal(cx, message, codec, &spec.signal)?;
    let Some(kind) = ChecksumKind::from_name(spec.kind.get_ref()) else {
        return Err(cx.err(
            spec.kind.span(),
            format!(
                "unknown checksum kind `{}` (known: crc8_j1850, crc8_h2f, xor)",
                spec.kind.get_ref()
            ),
        ));
    };
    let aligned = match signal.byte_order {
        ByteOrder::LittleEndian => signal.start_bit % 8 == 0,
        ByteOrder::BigEndian => signal.start_bit % 8 == 7,
    };
    if signal.size != 8 || !aligned || signal.value_type != ValueType::Unsigned {
        return Err(cx.err(
            spec.signal.span(),
            format!("checksum {} must be one whole unsigned byte", signal.name),
        ));
    }
    let byte = (signal.start_bit / 8) as usize;
    if byte >= message.size as usize {
        return Err(cx.err(
            spec.signal.span(),
            format!("checksum {} lies beyond the message", signal.name),
        ));
    }
    let data_id = match &spec.data_id {
        Some(d) => Some(
            u16::try_from(*d.get_ref())
                .map_err(|_| cx.err(d.span(), "data_id must be 0..=65535"))?,
        ),
        None => dbc.e2e_data_id(message.id),
    };
    Ok(Checksum {
        signal: index,
        kind,
        byte,
        data_id,
    })
}
