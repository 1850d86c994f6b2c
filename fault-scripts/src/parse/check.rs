//! Checks across faults (two unconditional faults that contradict each other on the
//! same frames) and the small helpers the readers share.

use std::ops::Range;

use dbc::{ByteOrder, ValueType};

use super::{Ctx, Res};
use crate::script::*;

impl<'s> Ctx<'s> {
    pub(super) fn check_contradictions(
        &self,
        faults: &[Fault],
        action_spans: &[Range<usize>],
    ) -> Res<()> {
        for (j, b) in faults.iter().enumerate() {
            for a in &faults[..j] {
                if !(unconditional(a) && unconditional(b)) {
                    continue;
                }
                let Some(what) = contradiction(&a.action, &b.action) else {
                    continue;
                };
                if a.directions.overlaps(b.directions)
                    && a.targets.overlaps(&b.targets)
                    && a.trigger.window.overlaps(&b.trigger.window)
                {
                    return self.err(
                        action_spans[j].clone(),
                        format!(
                            "fault `{}` contradicts fault `{}` (line {}): {what} on the same frames while both are active",
                            b.name, a.name, a.line
                        ),
                    );
                }
            }
        }
        Ok(())
    }
}
fn unconditional(f: &Fault) -> bool {
    f.trigger.condition.is_none() && f.trigger.every_nth == 1
}

/// Why two actions cannot both apply to one frame, if they cannot.
fn contradiction(a: &Action, b: &Action) -> Option<String> {
    use SignalChange::*;
    match (a, b) {
        (
            Action::Signal {
                signal: sa,
                change: ca,
            },
            Action::Signal {
                signal: sb,
                change: cb,
            },
        ) if sa == sb
            && matches!(ca, Set(_) | Freeze | Invalid(_))
            && matches!(cb, Set(_) | Freeze | Invalid(_))
            && ca != cb =>
        {
            Some(format!(
                "both replace signal `{}` with different values",
                sa.qualified_name()
            ))
        }
        (
            Action::Counter {
                counter: la,
                change: ca,
            },
            Action::Counter {
                counter: lb,
                change: cb,
            },
        ) if la.start_bit == lb.start_bit && ca != cb => {
            Some("both change the same alive counter differently".to_string())
        }
        (Action::ChecksumBreak { layout: la, .. }, Action::ChecksumRecompute { layout: lb })
        | (Action::ChecksumRecompute { layout: la }, Action::ChecksumBreak { layout: lb, .. })
            if la.byte == lb.byte =>
        {
            Some(format!(
                "one breaks and one recomputes the checksum in byte {}",
                la.byte
            ))
        }
        (
            Action::Dlc {
                op: BitOp::Set,
                value: va,
            },
            Action::Dlc {
                op: BitOp::Set,
                value: vb,
            },
        ) if va != vb => Some(format!("both set the DLC, to {va} and to {vb}")),
        (
            Action::Id {
                op: BitOp::Set,
                value: va,
            },
            Action::Id {
                op: BitOp::Set,
                value: vb,
            },
        ) if va != vb => Some(format!("both set the id, to {va:#X} and to {vb:#X}")),
        _ => None,
    }
}

/// A counter signal's bits as an Intel range: Intel signals, or Motorola ones that
/// stay within one byte (where both orders name the same bits).
pub(super) fn intel_bits(s: &dbc::Signal) -> Option<(u16, u8)> {
    if s.value_type != ValueType::Unsigned || s.size == 0 || s.size > 16 {
        return None;
    }
    let start = match s.byte_order {
        ByteOrder::LittleEndian => s.start_bit,
        ByteOrder::BigEndian => {
            // Motorola start bit is the MSB; within one byte the LSB is start - size + 1.
            let lsb = s.start_bit.checked_sub(s.size - 1)?;
            if lsb / 8 != s.start_bit / 8 {
                return None;
            }
            lsb
        }
    };
    if start + s.size > 512 {
        return None;
    }
    Some((start as u16, s.size as u8))
}

/// The byte index of an 8-bit, byte-aligned checksum signal.
pub(super) fn checksum_byte(s: &dbc::Signal) -> Option<u8> {
    if s.size != 8 || s.value_type != ValueType::Unsigned {
        return None;
    }
    let byte = match s.byte_order {
        ByteOrder::LittleEndian if s.start_bit.is_multiple_of(8) => s.start_bit / 8,
        ByteOrder::BigEndian if s.start_bit % 8 == 7 => s.start_bit / 8,
        _ => return None,
    };
    u8::try_from(byte).ok().filter(|&b| b < 64)
}

/// The candidate closest to `name` by edit distance, when it is close enough to help.
pub(super) fn closest<'a>(
    name: &str,
    candidates: impl Iterator<Item = &'a str>,
) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(2);
    candidates
        .map(|c| {
            (
                edit_distance(&name.to_ascii_lowercase(), &c.to_ascii_lowercase()),
                c,
            )
        })
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
