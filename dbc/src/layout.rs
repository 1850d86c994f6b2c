//! Plausibility checks of a message after parsing: identifier range, signal sizes,
//! signals that leave the payload, signals that overlap. They only warn: real files
//! carry such errors and still have to load.

use crate::model::{ByteOrder, Message, MessageId, Multiplexing, Signal};

/// The pseudo-message Vector tools use to hold signals that belong to no message.
pub(crate) const INDEPENDENT_SIGNALS_MESSAGE: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Largest CAN FD payload, in bits.
const MAX_PAYLOAD_BITS: usize = 64 * 8;

/// One payload byte's share of a signal: bits `low..high` of byte `byte`, counted from
/// the least significant bit of the byte. In DBC numbering these are the payload bits
/// `8 * byte + low .. 8 * byte + high` ([`BitSpan::bits`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BitSpan {
    /// Index of the payload byte.
    pub byte: usize,
    /// Lowest bit of the byte the signal covers (0..=7).
    pub low: u8,
    /// One past the highest bit of the byte the signal covers (1..=8).
    pub high: u8,
}

impl BitSpan {
    /// The payload bit numbers (`8 * byte + n`) of the span, lowest first.
    pub fn bits(self) -> std::ops::Range<usize> {
        let base = self.byte.saturating_mul(8);
        base.saturating_add(usize::from(self.low))..base.saturating_add(usize::from(self.high))
    }
}

/// The bytes a signal's bits lie in, one [`BitSpan`] per byte, in payload order:
/// the walk over a signal's bits, a byte at a time. Made by [`bit_spans`] or
/// [`Signal::bit_spans`].
#[derive(Debug, Clone)]
pub struct BitSpans {
    byte: usize,
    /// Bit of `byte` the walk enters at: the lowest for Intel, the highest for Motorola.
    entry: usize,
    remaining: u32,
    order: ByteOrder,
}

impl Iterator for BitSpans {
    type Item = BitSpan;

    fn next(&mut self) -> Option<BitSpan> {
        if self.remaining == 0 {
            return None;
        }
        // Within a byte a signal's bits are contiguous in both byte orders.
        let (low, high) = match self.order {
            ByteOrder::LittleEndian => {
                let take = (self.remaining as usize).min(8 - self.entry);
                let range = (self.entry, self.entry + take);
                self.entry = 0;
                range
            }
            ByteOrder::BigEndian => {
                let take = (self.remaining as usize).min(self.entry + 1);
                let range = (self.entry + 1 - take, self.entry + 1);
                self.entry = 7;
                range
            }
        };
        self.remaining -= (high - low) as u32;
        let span = BitSpan {
            byte: self.byte,
            low: low as u8,
            high: high as u8,
        };
        self.byte = self.byte.saturating_add(1);
        Some(span)
    }
}

/// Where the `size` bits of a signal starting at DBC `start_bit` lie: Intel
/// ([`ByteOrder::LittleEndian`]) counts up from the start bit, its least significant
/// bit; Motorola ([`ByteOrder::BigEndian`]) counts down from the start bit, its most
/// significant bit, and goes on at bit 7 of the next byte (DBC's sawtooth numbering).
///
/// The length is not capped (a signal the parser warns is longer than 64 bits walks
/// all its bits) and bytes only increase, so `take_while(|s| s.byte < len)` stops at
/// the end of a payload of `len` bytes. Huge start bits do not wrap around.
///
/// ```
/// use dbc::{BitSpan, ByteOrder, bit_spans};
/// // Motorola, start bit 3, 8 bits: the low nibble of byte 0, then the high nibble
/// // of byte 1.
/// let spans: Vec<BitSpan> = bit_spans(3, 8, ByteOrder::BigEndian).collect();
/// assert_eq!(spans, [
///     BitSpan { byte: 0, low: 0, high: 4 },
///     BitSpan { byte: 1, low: 4, high: 8 },
/// ]);
/// // Intel, start bit 12, 8 bits: payload bits 12 to 19.
/// let bits: Vec<usize> = bit_spans(12, 8, ByteOrder::LittleEndian)
///     .flat_map(BitSpan::bits)
///     .collect();
/// assert_eq!(bits, (12..20).collect::<Vec<_>>());
/// ```
pub fn bit_spans(start_bit: u32, size: u32, byte_order: ByteOrder) -> BitSpans {
    BitSpans {
        byte: start_bit as usize / 8,
        entry: start_bit as usize % 8,
        remaining: size,
        order: byte_order,
    }
}

impl Signal {
    /// The bytes this signal's bits lie in: [`bit_spans`] of its start bit, length and
    /// byte order.
    pub fn bit_spans(&self) -> BitSpans {
        bit_spans(self.start_bit, self.size, self.byte_order)
    }
}

/// The payload bits a signal covers as a mask over the largest CAN FD payload, in
/// DBC numbering (bit `8*byte + n`, `n` counted from the least significant bit of
/// the byte), and whether any bit falls at or past `payload_bits`. Only the first 64
/// bits of a longer (invalid) signal count.
pub(crate) fn signal_mask(signal: &Signal, payload_bits: usize) -> ([u64; 8], bool) {
    let mut mask = [0u64; 8];
    let mut outside = false;
    for span in bit_spans(signal.start_bit, signal.size.min(64), signal.byte_order) {
        let bits = span.bits();
        if bits.end > payload_bits {
            outside = true;
        }
        if bits.start < MAX_PAYLOAD_BITS {
            let word_bits = ((1u64 << (span.high - span.low)) - 1) << (bits.start % 64);
            if let Some(word) = mask.get_mut(bits.start / 64) {
                // The bits of one byte never straddle two words (64 is a multiple of 8).
                *word |= word_bits;
            }
        }
    }
    (mask, outside)
}

/// Which signals share bits with which; two signals may share bits only when they
/// are multiplexed on different switch values.
fn may_overlap(a: &Signal, b: &Signal) -> bool {
    let value = |s: &Signal| match s.multiplexing {
        Multiplexing::Multiplexed(v) | Multiplexing::MultiplexedMultiplexor(v) => Some(v),
        _ => None,
    };
    match (value(a), value(b)) {
        (Some(x), Some(y)) => x != y,
        _ => false,
    }
}

pub(crate) fn check_message(
    message: &Message,
    position: usize,
    signal_positions: &[usize],
    warnings: &mut Vec<(usize, String)>,
) {
    if message.name == INDEPENDENT_SIGNALS_MESSAGE {
        // Vector tools park signals that belong to no message here; its id and its
        // zero length are a convention, not an error.
        return;
    }
    let id = message.id;
    if !id.is_extended() && id.raw() > 0x7FF {
        warnings.push((
            position,
            format!(
                "message {} ({}): standard id 0x{:X} is above 0x7FF (11 bits) and lacks the extended flag (bit 31); kept as written, frame_format() treats it as extended",
                id.raw(),
                message.name,
                id.raw()
            ),
        ));
    }
    if id.is_extended() && id.id() > 0x1FFF_FFFF {
        warnings.push((
            position,
            format!(
                "message {} ({}) has an extended id above the 29-bit maximum",
                id.raw(),
                message.name
            ),
        ));
    }
    if message.size > 64 {
        warnings.push((
            position,
            format!(
                "message {} has {} bytes, more than the 64 of a CAN FD frame",
                message.name, message.size
            ),
        ));
    }
    // Sorted names find repeats in n log n without hashing every name.
    let mut names: Vec<(&str, usize)> = message
        .signals
        .iter()
        .enumerate()
        .map(|(i, s)| (s.name.as_str(), i))
        .collect();
    names.sort_unstable();
    for pair in names.windows(2) {
        if let [(a, _), (b, later)] = pair
            && a == b
        {
            warnings.push((
                signal_positions.get(*later).copied().unwrap_or(position),
                format!(
                    "signal {b} appears twice in message {}; both are kept, look-ups by name find the first",
                    message.name
                ),
            ));
        }
    }
    let payload_bits = (message.size as usize).saturating_mul(8);
    let mut masks: Vec<[u64; 8]> = Vec::with_capacity(message.signals.len());
    // Union of all masks so far: most signals touch no earlier one, and skip the
    // pairwise comparison.
    let mut union = [0u64; 8];
    let mut has_multiplexor = false;
    let mut has_multiplexed = false;
    for (index, signal) in message.signals.iter().enumerate() {
        let at = signal_positions.get(index).copied().unwrap_or(position);
        match signal.multiplexing {
            Multiplexing::Multiplexor => has_multiplexor = true,
            Multiplexing::MultiplexedMultiplexor(_) => {
                has_multiplexor = true;
                has_multiplexed = true;
            }
            Multiplexing::Multiplexed(_) => has_multiplexed = true,
            Multiplexing::None => {}
        }
        if signal.size == 0 || signal.size > 64 {
            warnings.push((
                at,
                format!(
                    "signal {} is {} bits long; signals have 1 to 64 bits",
                    signal.name, signal.size
                ),
            ));
        }
        let (mut mask, outside) = signal_mask(signal, payload_bits);
        // Bits past the payload are reported above, not compared.
        clear_from(&mut mask, payload_bits);
        if outside {
            warnings.push((
                at,
                format!(
                    "signal {} (start bit {}, {} bits) does not fit in the {} bytes of message {}",
                    signal.name, signal.start_bit, signal.size, message.size, message.name
                ),
            ));
        }
        if intersects(&mask, &union) {
            for (other, other_mask) in message.signals.iter().zip(&masks) {
                if intersects(&mask, other_mask) && !may_overlap(other, signal) {
                    warnings.push((
                        at,
                        format!(
                            "signal {} overlaps signal {} in message {}",
                            signal.name, other.name, message.name
                        ),
                    ));
                }
            }
        }
        for (u, m) in union.iter_mut().zip(&mask) {
            *u |= m;
        }
        masks.push(mask);
    }
    if has_multiplexed && !has_multiplexor {
        warnings.push((
            position,
            format!(
                "message {} has multiplexed signals but no multiplexor (M)",
                message.name
            ),
        ));
    }
}

/// Clears every bit at or above `bit`.
fn clear_from(mask: &mut [u64; 8], bit: usize) {
    for (i, word) in mask.iter_mut().enumerate() {
        let word_start = i * 64;
        if bit <= word_start {
            *word = 0;
        } else if bit < word_start + 64 {
            *word &= (1u64 << (bit - word_start)) - 1;
        }
    }
}

fn intersects(a: &[u64; 8], b: &[u64; 8]) -> bool {
    a.iter().zip(b).any(|(x, y)| x & y != 0)
}

/// Whether an id only fits an extended frame on the bus: flagged extended, or a
/// "standard" id above 0x7FF as some files write them.
pub(crate) fn needs_extended_frame(id: MessageId) -> bool {
    id.is_extended() || id.raw() > 0x7FF
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ValueType;

    /// The bits a signal covers, walked one at a time: the definition the spans and the
    /// mask must match.
    fn walked_bits(start_bit: u32, size: u32, order: ByteOrder) -> Vec<usize> {
        let mut bits = Vec::new();
        let mut bit = start_bit as usize;
        for _ in 0..size {
            bits.push(bit);
            bit = match order {
                ByteOrder::LittleEndian => bit + 1,
                ByteOrder::BigEndian if bit.is_multiple_of(8) => bit + 15,
                ByteOrder::BigEndian => bit - 1,
            };
        }
        bits
    }

    fn signal(start_bit: u32, size: u32, byte_order: ByteOrder) -> Signal {
        Signal {
            name: "S".into(),
            multiplexing: Multiplexing::None,
            start_bit,
            size,
            byte_order,
            value_type: ValueType::Unsigned,
            factor: 1.0,
            offset: 0.0,
            min: 0.0,
            max: 0.0,
            unit: String::new(),
            receivers: Vec::new(),
            comment: None,
            value_descriptions: Vec::new(),
            extended_multiplexing: Vec::new(),
        }
    }

    #[test]
    fn masks_match_the_bit_walk_for_every_layout() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            for start in 0..530u32 {
                for size in 0..=66u32 {
                    for payload_bytes in [0usize, 3, 8, 64] {
                        let payload_bits = payload_bytes * 8;
                        let (mask, outside) =
                            signal_mask(&signal(start, size, order), payload_bits);
                        let walked = walked_bits(start, size.min(64), order);
                        let mut expected = [0u64; 8];
                        for &b in &walked {
                            if b < 512 {
                                expected[b / 64] |= 1 << (b % 64);
                            }
                        }
                        assert_eq!(mask, expected, "{order:?} {start}|{size}");
                        let expected_outside = walked.iter().any(|&b| b >= payload_bits);
                        assert_eq!(
                            outside, expected_outside,
                            "{order:?} {start}|{size} in {payload_bytes}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn spans_match_the_bit_walk_for_every_layout() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            for start in 0..530u32 {
                for size in 0..=130u32 {
                    let spans: Vec<BitSpan> = bit_spans(start, size, order).collect();
                    let mut walked = walked_bits(start, size, order);
                    walked.sort_unstable();
                    let bits: Vec<usize> = spans.iter().flat_map(|s| s.bits()).collect();
                    assert_eq!(bits, walked, "{order:?} {start}|{size}");
                    // One span per byte, bytes in increasing order, none empty.
                    assert!(spans.windows(2).all(|w| w[1].byte == w[0].byte + 1));
                    assert!(spans.iter().all(|s| s.low < s.high && s.high <= 8));
                }
            }
        }
        let signal = signal(7, 16, ByteOrder::BigEndian);
        assert!(
            signal
                .bit_spans()
                .eq(bit_spans(7, 16, ByteOrder::BigEndian))
        );
    }

    #[test]
    fn huge_start_bits_do_not_wrap_the_spans() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            let spans: Vec<BitSpan> = bit_spans(u32::MAX, 16, order).collect();
            assert_eq!(spans.first().map(|s| s.byte), Some(u32::MAX as usize / 8));
            assert!(
                spans
                    .iter()
                    .all(|s| s.bits().start >= 8 * (u32::MAX as usize / 8))
            );
        }
    }

    #[test]
    fn huge_start_bits_do_not_overflow() {
        for order in [ByteOrder::LittleEndian, ByteOrder::BigEndian] {
            let (mask, outside) = signal_mask(&signal(u32::MAX, 64, order), 512);
            assert_eq!(mask, [0; 8]);
            assert!(outside);
        }
    }
}
