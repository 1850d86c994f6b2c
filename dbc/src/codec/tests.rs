//! Codec tests against hand-built messages and a naive bit-by-bit reference.

use proptest::prelude::*;

use super::*;
use crate::model::{
    ByteOrder, ExtendedMultiplexing, Message, MessageId, Multiplexing, Signal, ValueType,
};

fn signal(name: &str, start_bit: u32, size: u32, order: ByteOrder, vt: ValueType) -> Signal {
    Signal {
        name: name.into(),
        multiplexing: Multiplexing::None,
        start_bit,
        size,
        byte_order: order,
        value_type: vt,
        factor: 1.0,
        offset: 0.0,
        min: 0.0,
        max: 0.0,
        unit: String::new(),
        receivers: vec![],
        comment: None,
        value_descriptions: vec![],
        extended_multiplexing: vec![],
    }
}

fn message(size: u32, signals: Vec<Signal>) -> Message {
    Message {
        id: MessageId::standard(0x123),
        name: "Msg".into(),
        size,
        transmitter: "ECU".into(),
        extra_transmitters: vec![],
        signals,
        comment: None,
    }
}

/// Payload bit numbers of a signal, most significant first, walked bit by bit as the
/// DBC format describes (bit k of byte b is 8b + k).
fn reference_bits(start_bit: u32, size: u32, order: ByteOrder) -> Vec<u32> {
    let mut bits = Vec::new();
    match order {
        ByteOrder::LittleEndian => {
            for k in (0..size).rev() {
                bits.push(start_bit + k);
            }
        }
        ByteOrder::BigEndian => {
            let mut pos = start_bit;
            for _ in 0..size {
                bits.push(pos);
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
        }
    }
    bits
}

fn reference_read(data: &[u8], bits: &[u32]) -> u64 {
    bits.iter().fold(0u64, |acc, &b| {
        (acc << 1) | u64::from((data[(b / 8) as usize] >> (b % 8)) & 1)
    })
}

fn decode_all(codec: &MessageCodec, data: &[u8]) -> Vec<DecodedSignal> {
    let mut out = Vec::new();
    codec.decode(data, &mut out);
    out
}

#[test]
fn intel_and_motorola_known_frames() {
    let m = message(
        8,
        vec![
            signal("A", 0, 12, ByteOrder::LittleEndian, ValueType::Unsigned),
            signal("B", 12, 4, ByteOrder::LittleEndian, ValueType::Signed),
            signal("C", 23, 16, ByteOrder::BigEndian, ValueType::Unsigned),
            signal("D", 36, 9, ByteOrder::BigEndian, ValueType::Signed),
        ],
    );
    let codec = MessageCodec::new(&m);
    let data = [0x21, 0xF3, 0xBE, 0xEF, 0x1F, 0x80, 0, 0];
    let out = decode_all(&codec, &data);
    assert_eq!(out.len(), 4);
    assert_eq!(out[0].raw, RawValue::Unsigned(0x321));
    assert_eq!(out[1].raw, RawValue::Signed(-1)); // 0xF
    assert_eq!(out[2].raw, RawValue::Unsigned(0xBEEF));
    // D: MSB at bit 36 (byte 4 bit 4) down to byte 5 bit 4: 0b1_1111_1000 = -8.
    assert_eq!(out[3].raw, RawValue::Signed(-8));
}

#[test]
fn scale_offset_and_rounding_half_away_from_zero() {
    let mut s = signal("S", 0, 8, ByteOrder::LittleEndian, ValueType::Signed);
    s.factor = 0.5;
    s.offset = 10.0;
    let codec = MessageCodec::new(&message(1, vec![s]));
    let enc = |v: f64| codec.encode(&[(0, v)]).map(|p| p[0] as i8);
    // (10.25 - 10) / 0.5 = 0.5 exactly -> 1; (9.75 - 10) / 0.5 = -0.5 -> -1.
    assert_eq!(enc(10.25), Ok(1));
    assert_eq!(enc(9.75), Ok(-1));
    // 1.25 -> 2.5 -> 3; 10.74 -> 1.48 -> 1.
    assert_eq!(enc(11.25), Ok(3));
    assert_eq!(enc(10.74), Ok(1));
    let out = decode_all(&codec, &[0xFD]);
    assert_eq!(out[0].raw, RawValue::Signed(-3));
    assert_eq!(out[0].physical, 8.5);
}

#[test]
fn floats_round_trip() {
    let mut f32s = signal("F", 7, 32, ByteOrder::BigEndian, ValueType::Float32);
    f32s.factor = 2.0;
    let d = signal("D", 32, 64, ByteOrder::LittleEndian, ValueType::Float64);
    let codec = MessageCodec::new(&message(12, vec![f32s, d]));
    let p = codec.encode(&[(0, 3.0), (1, -1.0e-300)]).unwrap();
    assert_eq!(&p[..4], &1.5f32.to_be_bytes());
    assert_eq!(&p[4..12], &(-1.0e-300f64).to_le_bytes());
    let out = decode_all(&codec, &p);
    assert_eq!(out[0].raw, RawValue::Float(1.5));
    assert_eq!(out[0].physical, 3.0);
    assert_eq!(out[1].raw, RawValue::Float(-1.0e-300));
    // A float too large for f32 is refused.
    assert!(matches!(
        codec.encode(&[(0, 1e300)]),
        Err(EncodeError::OutOfRange {
            by_bit_width: true,
            ..
        })
    ));
}

#[test]
fn float_of_wrong_length_is_never_decoded() {
    let codec = MessageCodec::new(&message(
        8,
        vec![signal(
            "F",
            0,
            16,
            ByteOrder::LittleEndian,
            ValueType::Float32,
        )],
    ));
    assert!(decode_all(&codec, &[0xFF; 8]).is_empty());
    assert!(codec.signal_problem(0).is_some());
    assert!(matches!(
        codec.encode(&[(0, 1.0)]),
        Err(EncodeError::Unencodable { .. })
    ));
}

#[test]
fn short_payload_reports_signals_absent() {
    let m = message(
        8,
        vec![
            signal("A", 0, 8, ByteOrder::LittleEndian, ValueType::Unsigned),
            signal("B", 8, 16, ByteOrder::LittleEndian, ValueType::Unsigned),
            signal("C", 15, 16, ByteOrder::BigEndian, ValueType::Unsigned),
        ],
    );
    let codec = MessageCodec::new(&m);
    let out = decode_all(&codec, &[0xAA, 0xBB]);
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].index, 0);
    assert!(decode_all(&codec, &[]).is_empty());
    assert_eq!(decode_all(&codec, &[1, 2, 3]).len(), 3);
}

#[test]
fn fd_payload_signals_past_byte_eight() {
    let m = message(
        64,
        vec![
            signal("Low", 0, 8, ByteOrder::LittleEndian, ValueType::Unsigned),
            signal(
                "High",
                500,
                12,
                ByteOrder::LittleEndian,
                ValueType::Unsigned,
            ),
            signal("Mot", 439, 64, ByteOrder::BigEndian, ValueType::Unsigned),
        ],
    );
    let codec = MessageCodec::new(&m);
    let p = codec
        .encode_raw(&[
            (0, RawValue::Unsigned(7)),
            (1, RawValue::Unsigned(0xABC)),
            (2, RawValue::Unsigned(u64::MAX - 5)),
        ])
        .unwrap();
    assert_eq!(p.len(), 64);
    assert_eq!(p[62] >> 4, 0xC);
    assert_eq!(p[63], 0xAB);
    assert_eq!(&p[54..62], &(u64::MAX - 5).to_be_bytes());
    let out = decode_all(&codec, &p);
    assert_eq!(
        out.iter().map(|d| d.raw).collect::<Vec<_>>(),
        vec![
            RawValue::Unsigned(7),
            RawValue::Unsigned(0xABC),
            RawValue::Unsigned(u64::MAX - 5)
        ]
    );
    // 48 bytes: only Low fits.
    assert_eq!(decode_all(&codec, &p[..48]).len(), 1);
}

fn mux_message() -> Message {
    let mut sw = signal("Sw", 0, 4, ByteOrder::LittleEndian, ValueType::Unsigned);
    sw.multiplexing = Multiplexing::Multiplexor;
    let mut a = signal("A", 8, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    a.multiplexing = Multiplexing::Multiplexed(1);
    let mut b = signal("B", 8, 16, ByteOrder::LittleEndian, ValueType::Unsigned);
    b.multiplexing = Multiplexing::Multiplexed(2);
    let plain = signal("P", 56, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    message(8, vec![sw, a, b, plain])
}

#[test]
fn simple_multiplexing_selects_by_switch() {
    let codec = MessageCodec::new(&mux_message());
    let names = |data: &[u8]| {
        decode_all(&codec, data)
            .iter()
            .map(|d| codec.signal_name(d.index).unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(names(&[1, 5, 6, 0, 0, 0, 0, 9]), ["Sw", "A", "P"]);
    assert_eq!(names(&[2, 5, 6, 0, 0, 0, 0, 9]), ["Sw", "B", "P"]);
    assert_eq!(names(&[0xF3, 5, 6, 0, 0, 0, 0, 9]), ["Sw", "P"]);

    let p = codec.encode(&[(0, 2.0), (2, 513.0)]).unwrap();
    assert_eq!(&p[..3], &[2, 1, 2]);
    assert!(matches!(
        codec.encode(&[(0, 1.0), (2, 5.0)]),
        Err(EncodeError::MuxMismatch { .. })
    ));
    let err = codec.encode(&[(2, 5.0)]).unwrap_err();
    assert!(matches!(err, EncodeError::MissingSwitch { .. }));
    assert_eq!(
        err.to_string(),
        "signal B is multiplexed: give a value for its switch Sw"
    );
}

#[test]
fn extended_multiplexing_nests() {
    // Sw (M) -> Sub (m1M, selected by Sw in 1..=2 via SG_MUL_VAL_) -> X (m0, Sub in 0..=0),
    // Y (Sub in 3..=5).
    let mut sw = signal("Sw", 0, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    sw.multiplexing = Multiplexing::Multiplexor;
    let mut sub = signal("Sub", 8, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    sub.multiplexing = Multiplexing::MultiplexedMultiplexor(1);
    sub.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "Sw".into(),
        ranges: vec![(1, 2)],
    }];
    let mut x = signal("X", 16, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    x.multiplexing = Multiplexing::Multiplexed(0);
    x.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "Sub".into(),
        ranges: vec![(0, 0)],
    }];
    let mut y = signal("Y", 24, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    y.multiplexing = Multiplexing::Multiplexed(3);
    y.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "Sub".into(),
        ranges: vec![(3, 5)],
    }];
    // X comes first in DBC order, before its switch: order must not matter.
    let codec = MessageCodec::new(&message(4, vec![x, y, sub, sw]));
    let present = |data: &[u8]| {
        decode_all(&codec, data)
            .iter()
            .map(|d| d.index)
            .collect::<Vec<_>>()
    };
    assert_eq!(present(&[2, 0, 7, 7]), [0, 2, 3]);
    assert_eq!(present(&[1, 4, 7, 7]), [1, 2, 3]);
    // Sw = 3 deactivates Sub, and with it X and Y.
    assert_eq!(present(&[3, 0, 7, 7]), [3]);
    assert!(matches!(
        codec.encode(&[(3, 3.0), (2, 0.0), (0, 1.0)]),
        Err(EncodeError::MuxMismatch { .. })
    ));
    assert!(codec.encode(&[(3, 2.0), (2, 4.0), (1, 9.0)]).is_ok());
}

#[test]
fn mux_loop_and_unknown_switch_are_never_active() {
    let mut a = signal("A", 0, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    a.multiplexing = Multiplexing::MultiplexedMultiplexor(0);
    a.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "B".into(),
        ranges: vec![(0, 255)],
    }];
    let mut b = signal("B", 8, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    b.multiplexing = Multiplexing::MultiplexedMultiplexor(0);
    b.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "A".into(),
        ranges: vec![(0, 255)],
    }];
    let mut c = signal("C", 16, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    c.multiplexing = Multiplexing::Multiplexed(0);
    c.extended_multiplexing = vec![ExtendedMultiplexing {
        switch: "Nope".into(),
        ranges: vec![(0, 255)],
    }];
    let codec = MessageCodec::new(&message(3, vec![a, b, c]));
    assert!(decode_all(&codec, &[0, 0, 0]).is_empty());
    for i in 0..3 {
        assert!(codec.signal_problem(i).is_some(), "signal {i}");
    }
}

#[test]
fn range_checks_name_signal_and_limits() {
    let mut s = signal("Temp", 0, 8, ByteOrder::LittleEndian, ValueType::Unsigned);
    s.factor = 1.0;
    s.offset = -40.0;
    s.min = -40.0;
    s.max = 100.0;
    let codec = MessageCodec::new(&message(1, vec![s.clone()]));
    let err = codec.encode(&[(0, 150.0)]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "signal Temp: value 150 is out of range [-40, 100]"
    );
    assert!(codec.encode(&[(0, f64::NAN)]).is_err());
    assert_eq!(codec.encode(&[(0, 100.0)]).unwrap()[0], 140);
    // [0|0]: no declared range, only the bit width limits.
    s.min = 0.0;
    s.max = 0.0;
    let codec = MessageCodec::new(&message(1, vec![s]));
    assert_eq!(codec.encode(&[(0, 215.0)]).unwrap()[0], 255);
    let err = codec.encode(&[(0, 215.6)]).unwrap_err();
    assert_eq!(
        err,
        EncodeError::OutOfRange {
            signal: "Temp".into(),
            value: 215.6,
            min: -40.0,
            max: 215.0,
            by_bit_width: true
        }
    );
    assert!(matches!(
        codec.encode_raw(&[(0, RawValue::Unsigned(256))]),
        Err(EncodeError::RawOutOfRange { bits: 8, .. })
    ));
    assert!(matches!(
        codec.encode(&[(5, 1.0)]),
        Err(EncodeError::UnknownSignal { .. })
    ));
    assert!(matches!(
        codec.encode_by_name(&[("Nope", 1.0)]),
        Err(EncodeError::UnknownSignal { .. })
    ));
}

#[test]
fn signed_limits_and_full_width() {
    let codec = MessageCodec::new(&message(
        8,
        vec![signal(
            "S",
            0,
            64,
            ByteOrder::LittleEndian,
            ValueType::Signed,
        )],
    ));
    let p = codec
        .encode_raw(&[(0, RawValue::Signed(i64::MIN))])
        .unwrap();
    assert_eq!(decode_all(&codec, &p)[0].raw, RawValue::Signed(i64::MIN));
    let codec = MessageCodec::new(&message(
        1,
        vec![signal(
            "S",
            0,
            3,
            ByteOrder::LittleEndian,
            ValueType::Signed,
        )],
    ));
    assert!(codec.encode(&[(0, -4.0)]).is_ok());
    assert!(codec.encode(&[(0, 3.0)]).is_ok());
    assert!(codec.encode(&[(0, 4.0)]).is_err());
    assert!(codec.encode(&[(0, -5.0)]).is_err());
}

#[test]
fn write_signal_keeps_other_bits() {
    let codec = MessageCodec::new(&mux_message());
    let mut data = [0xFFu8; 8];
    codec.write_signal(&mut data, 3, 0x12 as f64).unwrap();
    assert_eq!(data, [0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x12]);
    assert!(codec.write_signal(&mut data[..4], 3, 1.0).is_err());
}

#[test]
fn database_lookup_by_id_and_name() {
    let mut dbc = Dbc::default();
    for k in 0..300u32 {
        let mut m = message(8, vec![]);
        m.id = if k % 2 == 0 {
            MessageId::standard(k as u16)
        } else {
            MessageId::extended(k * 77_777)
        };
        m.name = format!("M{k}");
        dbc.messages.push(m);
    }
    let mut dup = message(8, vec![]);
    dup.id = MessageId::standard(4);
    dup.name = "Later".into();
    dbc.messages.push(dup);
    let codec = DatabaseCodec::new(&dbc);
    for k in 0..300u32 {
        let name = format!("M{k}");
        let by_id = if k % 2 == 0 {
            codec.frame_message(k, false)
        } else {
            codec.frame_message(k * 77_777, true)
        };
        assert_eq!(by_id.map(|m| m.name()), Some(name.as_str()));
        assert_eq!(codec.by_name(&name).unwrap().name(), name);
    }
    assert_eq!(codec.frame_message(4, false).unwrap().name(), "M4");
    assert!(codec.frame_message(1, false).is_none());
    assert!(codec.frame_message(77_777 * 2, true).is_none());
    assert!(codec.by_name("Nope").is_none());

    let mut plain29 = message(8, vec![]);
    plain29.id = MessageId(0x18FE_F100);
    let codec = DatabaseCodec::new(&Dbc {
        messages: vec![plain29],
        ..Dbc::default()
    });
    assert!(codec.frame_message(0x18FE_F100, true).is_some());
    assert!(codec.frame_message(0x18FE_F100, false).is_none());
}

/// A random signal layout that fits in `len` bytes.
fn arb_layout() -> impl Strategy<Value = (u32, u32, ByteOrder, ValueType, usize)> {
    (
        prop::sample::select(vec![1usize, 2, 3, 5, 8, 12, 16, 20, 24, 32, 48, 64]),
        any::<bool>(),
        0u8..4,
        1u32..=64,
        any::<u32>(),
    )
        .prop_map(|(len, motorola, vt, size, seed)| {
            let vt = match vt {
                0 => ValueType::Unsigned,
                1 => ValueType::Signed,
                2 => ValueType::Float32,
                _ => ValueType::Float64,
            };
            let size = match vt {
                ValueType::Float32 => 32,
                ValueType::Float64 => 64,
                _ => size,
            }
            .min(len as u32 * 8);
            let vt =
                if size < 32 && vt == ValueType::Float32 || size < 64 && vt == ValueType::Float64 {
                    ValueType::Unsigned
                } else {
                    vt
                };
            let order = if motorola {
                ByteOrder::BigEndian
            } else {
                ByteOrder::LittleEndian
            };
            // Pick the start bit among those that keep the signal inside the payload.
            let starts: Vec<u32> = (0..len as u32 * 8)
                .filter(|&s| {
                    reference_bits(s, size, order)
                        .iter()
                        .all(|&x| x < len as u32 * 8)
                })
                .collect();
            let start = starts[seed as usize % starts.len()];
            (start, size, order, vt, len)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Decoding any payload matches the naive bit walk, for every layout; and
    /// encode-then-decode returns the raw value exactly whatever fills the other bits.
    #[test]
    fn random_layouts_match_reference(
        (start, size, order, vt, len) in arb_layout(),
        payload in prop::collection::vec(any::<u8>(), 64),
        raw_bits in any::<u64>(),
    ) {
        let m = message(len as u32, vec![signal("S", start, size, order, vt)]);
        let codec = MessageCodec::new(&m);
        let bits = reference_bits(start, size, order);
        let data = &payload[..len];
        let out = decode_all(&codec, data);
        prop_assert_eq!(out.len(), 1);
        let expected_bits = reference_read(data, &bits);
        let expected = match vt {
            ValueType::Unsigned => RawValue::Unsigned(expected_bits),
            ValueType::Signed => {
                let sh = 64 - size;
                RawValue::Signed(((expected_bits << sh) as i64) >> sh)
            }
            ValueType::Float32 => RawValue::Float(f64::from(f32::from_bits(expected_bits as u32))),
            ValueType::Float64 => RawValue::Float(f64::from_bits(expected_bits)),
        };
        match (out[0].raw, expected) {
            (RawValue::Float(a), RawValue::Float(b)) => prop_assert_eq!(a.to_bits(), b.to_bits()),
            (a, b) => prop_assert_eq!(a, b),
        }

        // Encode a random raw value, then overwrite every other bit with garbage.
        let mask = if size == 64 { u64::MAX } else { (1u64 << size) - 1 };
        let raw = match vt {
            ValueType::Unsigned => RawValue::Unsigned(raw_bits & mask),
            ValueType::Signed => {
                let sh = 64 - size;
                RawValue::Signed((((raw_bits & mask) << sh) as i64) >> sh)
            }
            ValueType::Float32 => RawValue::Float(f64::from(f32::from_bits(raw_bits as u32))),
            ValueType::Float64 => RawValue::Float(f64::from_bits(raw_bits)),
        };
        prop_assume!(!raw.as_f64().is_nan());
        let encoded = codec.encode_raw(&[(0, raw)]).unwrap();
        prop_assert_eq!(encoded.len(), len);
        let mut dirty = payload[..len].to_vec();
        for &b in &bits {
            let (byte, bit) = ((b / 8) as usize, b % 8);
            dirty[byte] = (dirty[byte] & !(1 << bit)) | (encoded[byte] & (1 << bit));
        }
        // Bits outside the signal in the encoded payload are zero.
        for b in 0..len as u32 * 8 {
            if !bits.contains(&b) {
                prop_assert_eq!((encoded[(b / 8) as usize] >> (b % 8)) & 1, 0);
            }
        }
        let out = decode_all(&codec, &dirty);
        prop_assert_eq!(out[0].raw, raw);
        // One byte short of the signal's last byte: absent.
        let last = bits.iter().max().unwrap() / 8;
        prop_assert!(decode_all(&codec, &dirty[..last as usize]).is_empty());
    }

    /// A multiplexed message with random non-overlapping signals: the active ones
    /// come back exactly, garbage in every other bit (including inactive signals)
    /// changes nothing.
    #[test]
    fn multiplexed_messages_round_trip(
        layouts in prop::collection::vec((0u32..64, 1u32..=16, any::<bool>(), any::<bool>(), 0u64..4), 1..10),
        switch_value in 0u64..4,
        raws in prop::collection::vec(any::<u64>(), 10),
        garbage in prop::collection::vec(any::<u8>(), 8),
    ) {
        let mut used = [false; 64];
        let mut sw = signal("Sw", 0, 2, ByteOrder::LittleEndian, ValueType::Unsigned);
        sw.multiplexing = Multiplexing::Multiplexor;
        used[0] = true;
        used[1] = true;
        let mut signals = vec![sw];
        let mut bit_sets = vec![vec![1, 0]];
        for (k, &(start, size, motorola, signed, mux)) in layouts.iter().enumerate() {
            let order = if motorola { ByteOrder::BigEndian } else { ByteOrder::LittleEndian };
            let bits = reference_bits(start, size, order);
            if bits.iter().any(|&b| b >= 64 || used[b as usize]) {
                continue;
            }
            for &b in &bits {
                used[b as usize] = true;
            }
            let vt = if signed { ValueType::Signed } else { ValueType::Unsigned };
            let mut s = signal(&format!("S{k}"), start, size, order, vt);
            if mux > 0 {
                s.multiplexing = Multiplexing::Multiplexed(mux - 1);
            }
            signals.push(s);
            bit_sets.push(bits);
        }
        let m = message(8, signals.clone());
        let codec = MessageCodec::new(&m);
        let active: Vec<usize> = (0..signals.len())
            .filter(|&i| match signals[i].multiplexing {
                Multiplexing::Multiplexed(n) => n == switch_value,
                _ => true,
            })
            .collect();
        let mut values = Vec::new();
        for &i in &active {
            let size = signals[i].size;
            let mask = (1u64 << size) - 1;
            let raw = if i == 0 {
                RawValue::Unsigned(switch_value)
            } else if signals[i].value_type == ValueType::Signed {
                let sh = 64 - size;
                RawValue::Signed((((raws[i] & mask) << sh) as i64) >> sh)
            } else {
                RawValue::Unsigned(raws[i] & mask)
            };
            values.push((i, raw));
        }
        let encoded = codec.encode_raw(&values).unwrap();
        let mut dirty = garbage.clone();
        for &i in &active {
            for &b in &bit_sets[i] {
                let (byte, bit) = ((b / 8) as usize, b % 8);
                dirty[byte] = (dirty[byte] & !(1 << bit)) | (encoded[byte] & (1 << bit));
            }
        }
        let out = decode_all(&codec, &dirty);
        let got: Vec<(usize, RawValue)> = out.iter().map(|d| (d.index, d.raw)).collect();
        prop_assert_eq!(got, values);
    }

    /// Encoding a physical value rounds half away from zero and decodes back within
    /// half a step.
    #[test]
    fn physical_round_trip(raw in -2000i64..2000, frac in -0.5f64..0.5, factor in prop::sample::select(vec![0.1, 0.25, 1.0, 3.0, -0.5]), offset in -100.0f64..100.0) {
        let mut s = signal("S", 0, 16, ByteOrder::LittleEndian, ValueType::Signed);
        s.factor = factor;
        s.offset = offset;
        let codec = MessageCodec::new(&message(2, vec![s]));
        let phys = (raw as f64 + frac) * factor + offset;
        let p = codec.encode(&[(0, phys)]).unwrap();
        let out = decode_all(&codec, &p);
        let expected = ((phys - offset) / factor).round() as i64;
        prop_assert_eq!(out[0].raw, RawValue::Signed(expected));
        prop_assert!((out[0].physical - phys).abs() <= factor.abs() * 0.5 + 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Extended multiplexing, two levels: Top (bits 0..2) selects Sub (bits 2..4,
    /// `m?M` with an SG_MUL_VAL_ range of Top), Sub selects leaves by ranges. A decode
    /// of any payload shows exactly the signals whose chain of switches selects them;
    /// an encode of the active ones with garbage elsewhere decodes back exactly.
    #[test]
    fn extended_multiplexing_chains(
        sub_range in (0u64..4, 0u64..4),
        leaf_ranges in prop::collection::vec((0u64..4, 0u64..4, any::<bool>()), 1..5),
        payload in any::<[u8; 8]>(),
        raws in prop::collection::vec(any::<u64>(), 5),
    ) {
        let range = |(a, b): (u64, u64)| (a.min(b), a.max(b));
        let mut top = signal("Top", 0, 2, ByteOrder::LittleEndian, ValueType::Unsigned);
        top.multiplexing = Multiplexing::Multiplexor;
        let sub_r = range(sub_range);
        let mut sub = signal("Sub", 2, 2, ByteOrder::LittleEndian, ValueType::Unsigned);
        sub.multiplexing = Multiplexing::MultiplexedMultiplexor(sub_r.0);
        sub.extended_multiplexing = vec![ExtendedMultiplexing { switch: "Top".into(), ranges: vec![sub_r] }];
        let mut signals = vec![top, sub];
        let mut leaf_r = Vec::new();
        for (k, &(a, b, motorola)) in leaf_ranges.iter().enumerate() {
            let r = range((a, b));
            // Leaves each own one byte (1..=4) so they never overlap.
            let (start, order) = if motorola {
                (8 * (k as u32 + 1) + 7, ByteOrder::BigEndian)
            } else {
                (8 * (k as u32 + 1), ByteOrder::LittleEndian)
            };
            let mut leaf = signal(&format!("L{k}"), start, 8, order, ValueType::Signed);
            leaf.multiplexing = Multiplexing::Multiplexed(r.0);
            leaf.extended_multiplexing = vec![ExtendedMultiplexing { switch: "Sub".into(), ranges: vec![r] }];
            signals.push(leaf);
            leaf_r.push(r);
        }
        let codec = MessageCodec::new(&message(8, signals.clone()));
        // Several switches (Top and Sub), so `m?` alone selects nothing: only the ranges.
        let top_v = u64::from(payload[0] & 3);
        let sub_v = u64::from((payload[0] >> 2) & 3);
        let sub_on = sub_r.0 <= top_v && top_v <= sub_r.1;
        let mut expected = vec![0];
        if sub_on {
            expected.push(1);
            for (k, r) in leaf_r.iter().enumerate() {
                if r.0 <= sub_v && sub_v <= r.1 {
                    expected.push(k + 2);
                }
            }
        }
        let got: Vec<usize> = decode_all(&codec, &payload).iter().map(|d| d.index).collect();
        prop_assert_eq!(&got, &expected);

        // Encode the active signals, garbage-fill everything else, decode back.
        let mut values = vec![(0, RawValue::Unsigned(top_v))];
        if sub_on {
            values.push((1, RawValue::Unsigned(sub_v)));
        }
        for &i in expected.iter().skip(2) {
            values.push((i, RawValue::Signed(i64::from(raws[i - 2] as i8))));
        }
        let encoded = codec.encode_raw(&values).unwrap();
        let mut dirty = payload;
        dirty[0] = (dirty[0] & !0x0F) | encoded[0];
        for &i in expected.iter().skip(2) {
            dirty[i - 1] = encoded[i - 1];
        }
        let back: Vec<(usize, RawValue)> = decode_all(&codec, &dirty).iter().map(|d| (d.index, d.raw)).collect();
        prop_assert_eq!(back, values);

        // A leaf given with a Sub value outside its range is refused.
        if sub_on
            && let Some(k) = (0..leaf_r.len()).find(|&k| !(leaf_r[k].0 <= sub_v && sub_v <= leaf_r[k].1))
        {
            let refused = codec.encode_raw(&[
                (0, RawValue::Unsigned(top_v)),
                (1, RawValue::Unsigned(sub_v)),
                (k + 2, RawValue::Signed(1)),
            ]);
            prop_assert!(
                matches!(refused, Err(EncodeError::MuxMismatch { .. })),
                "{:?}",
                refused
            );
        }
    }
}
