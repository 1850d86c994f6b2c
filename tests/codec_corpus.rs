//! The signal codec on every opendbc corpus file: random payloads (full length and
//! truncated) decode without panic, every decoded raw value equals a plain bit-by-bit
//! read of the payload, plain signals are present exactly when the payload holds
//! them, and raw values encoded into a message come back unchanged.

use dbc::codec::{DatabaseCodec, RawValue};
use dbc::{ByteOrder, Multiplexing, Signal, ValueType};

/// Payload bit numbers of a signal, most significant first, walked as DBC describes.
fn bits_msb_first(signal: &Signal) -> Vec<u32> {
    let mut bits = Vec::new();
    let mut pos = signal.start_bit;
    for _ in 0..signal.size {
        bits.push(pos);
        pos = match signal.byte_order {
            ByteOrder::LittleEndian => pos + 1,
            ByteOrder::BigEndian if pos.is_multiple_of(8) => pos + 15,
            ByteOrder::BigEndian => pos - 1,
        };
    }
    if signal.byte_order == ByteOrder::LittleEndian {
        bits.reverse();
    }
    bits
}

fn reference_raw(signal: &Signal, data: &[u8]) -> Option<RawValue> {
    let bits = bits_msb_first(signal);
    if bits.iter().any(|&b| b as usize >= data.len() * 8) {
        return None;
    }
    let v = bits.iter().fold(0u64, |acc, &b| {
        (acc << 1) | u64::from((data[(b / 8) as usize] >> (b % 8)) & 1)
    });
    Some(raw_from_bits(signal, v))
}

/// The raw value of `signal` whose `signal.size` bits, read as an unsigned number,
/// are `v`: sign-extended or reinterpreted as a float by its value type.
fn raw_from_bits(signal: &Signal, v: u64) -> RawValue {
    match signal.value_type {
        ValueType::Unsigned => RawValue::Unsigned(v),
        ValueType::Signed => {
            let shift = 64 - signal.size;
            RawValue::Signed(((v << shift) as i64) >> shift)
        }
        ValueType::Float32 => RawValue::Float(f64::from(f32::from_bits(v as u32))),
        ValueType::Float64 => RawValue::Float(f64::from_bits(v)),
    }
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

#[test]
fn corpus_decodes_match_bit_walk_and_round_trip() {
    let mut rng = Rng(0x5DEE_CE66_D1CE_4E5B);
    let (mut files, mut frames, mut signals, mut round_trips) = (0, 0, 0, 0);
    let mut out = Vec::new();
    for path in integration_tests::opendbc_files() {
        let parsed = dbc::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let codec = DatabaseCodec::new(&parsed.dbc);
        files += 1;
        for (mi, message) in parsed.dbc.messages.iter().enumerate() {
            let mc = &codec.messages()[mi];
            let size = (message.size as usize).min(64);
            for round in 0..12 {
                let mut data = [0u8; 64];
                for b in data.iter_mut() {
                    *b = rng.next() as u8;
                }
                // Every third payload is cut short at a random length.
                let len = if round % 3 == 2 && size > 0 {
                    (rng.next() as usize) % size
                } else {
                    size
                };
                let data = &data[..len];
                mc.decode(data, &mut out);
                frames += 1;
                for d in &out {
                    let signal = &message.signals[d.index];
                    let expected = reference_raw(signal, data).unwrap_or_else(|| {
                        panic!(
                            "{}: {} decoded outside the payload",
                            message.name, signal.name
                        )
                    });
                    match (d.raw, expected) {
                        (RawValue::Float(a), RawValue::Float(b)) => {
                            assert_eq!(a.to_bits(), b.to_bits())
                        }
                        (a, b) => assert_eq!(a, b, "{} {}", message.name, signal.name),
                    }
                    signals += 1;
                }
                // A plain signal is present exactly when it fits (and is decodable).
                for (i, signal) in message.signals.iter().enumerate() {
                    if signal.multiplexing != Multiplexing::None
                        || !signal.extended_multiplexing.is_empty()
                        || mc.signal_problem(i).is_some()
                    {
                        continue;
                    }
                    let present = out.iter().any(|d| d.index == i);
                    assert_eq!(
                        present,
                        reference_raw(signal, data).is_some(),
                        "{}: {} in {} bytes",
                        message.name,
                        signal.name,
                        len
                    );
                }
            }
            // Round trip of the plain, non-overlapping signals that fit the message.
            let mut used = [false; 512];
            let mut values = Vec::new();
            for (i, signal) in message.signals.iter().enumerate() {
                if signal.multiplexing != Multiplexing::None
                    || !signal.extended_multiplexing.is_empty()
                    || mc.signal_problem(i).is_some()
                {
                    continue;
                }
                let bits = bits_msb_first(signal);
                if bits
                    .iter()
                    .any(|&b| b as usize >= size * 8 || used[b as usize])
                {
                    continue;
                }
                for &b in &bits {
                    used[b as usize] = true;
                }
                let mask = if signal.size == 64 {
                    u64::MAX
                } else {
                    (1 << signal.size) - 1
                };
                let v = rng.next() & mask;
                let raw = raw_from_bits(signal, v);
                if raw.as_f64().is_nan() {
                    continue;
                }
                values.push((i, raw));
            }
            let payload = mc
                .encode_raw(&values)
                .unwrap_or_else(|e| panic!("{}: {e}", message.name));
            mc.decode(&payload, &mut out);
            for (i, raw) in &values {
                let got = out.iter().find(|d| d.index == *i).map(|d| d.raw);
                assert_eq!(
                    got,
                    Some(*raw),
                    "{} {}",
                    message.name,
                    message.signals[*i].name
                );
                round_trips += 1;
            }
        }
    }
    eprintln!(
        "{files} files, {frames} frames, {signals} decoded signals checked, \
         {round_trips} signal round trips"
    );
    assert!(files >= 115, "only {files} corpus files");
    assert!(signals > 100_000, "only {signals} signals checked");
}
