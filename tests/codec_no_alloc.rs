//! The real-time paths of the codec allocate nothing: decoding through the visitor
//! or into a grown buffer, encoding by signal index, writing a signal in place.
//! Counted by a global allocator wrapper, per thread.

use dbc::codec::{DatabaseCodec, RawValue};
use test_support::counting_alloc::{CountingAllocator, allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn decode_and_encode_by_index_do_not_allocate() {
    let mut checked = 0;
    let mut encodes = 0;
    for path in integration_tests::opendbc_files().iter().take(40) {
        let parsed = dbc::load(path).unwrap_or_else(|e| panic!("{e}"));
        let codec = DatabaseCodec::new(&parsed.dbc);
        let mut out = Vec::with_capacity(512);
        let data = [0xA5u8; 64];
        for (mi, message) in parsed.dbc.messages.iter().enumerate() {
            let mc = &codec.messages()[mi];
            let len = mc.size();
            // Plain signals with raw 0 encode whatever their range.
            let values: Vec<(usize, RawValue)> = (0..mc.signal_count())
                .filter(|&i| {
                    message.signals[i].multiplexing == dbc::Multiplexing::None
                        && message.signals[i].extended_multiplexing.is_empty()
                        && mc.signal_problem(i).is_none()
                })
                .map(|i| (i, RawValue::Unsigned(0)))
                .collect();
            let physical: Vec<(usize, f64)> = values
                .iter()
                .map(|&(i, _)| (i, message.signals[i].offset))
                .filter(|&(i, v)| {
                    let s = &message.signals[i];
                    (s.min == 0.0 && s.max == 0.0) || (s.min <= v && v <= s.max)
                })
                .collect();
            let mut frame = [0u8; 64];

            let before = allocations();
            let mut sum = 0.0;
            let looked_up = codec.message(message.id).map_or(0, |m| m.signal_count());
            mc.decode_with(&data[..len], |_, _, p| sum += p);
            mc.decode(&data[..len], &mut out);
            let encoded = mc.encode_raw(&values).is_ok();
            let encoded_physical = mc.encode(&physical).is_ok();
            for &(i, raw) in &values {
                let _ = mc.write_raw(&mut frame[..len], i, raw);
            }
            let after = allocations();

            assert_eq!(
                after, before,
                "{}: allocated while decoding/encoding",
                message.name
            );
            // Signals beyond a message's length refuse to encode (the error does not
            // allocate either); count the encodes that went through.
            encodes += usize::from(encoded) + usize::from(encoded_physical);
            std::hint::black_box((sum, looked_up));
            checked += 1;
        }
    }
    assert!(checked > 1000, "only {checked} messages checked");
    assert!(encodes > 2 * 1000, "only {encodes} encodes succeeded");
}
