//! Decoding: reading the signals present in a payload, switches first.

use super::compile::{Hot, Kind, sign_extend};
use super::layout::{BitLayout, PADDED};
use super::{DecodedSignal, MAX_PAYLOAD, MAX_SWITCHES, MessageCodec, RawValue};

impl Hot {
    #[inline(always)]
    fn convert(&self, bits: u64) -> (RawValue, f64) {
        match self.kind {
            Kind::Unsigned => (
                RawValue::Unsigned(bits),
                bits as f64 * self.factor + self.offset,
            ),
            Kind::Signed => {
                let v = sign_extend(bits, u32::from(self.sign_shift));
                (RawValue::Signed(v), v as f64 * self.factor + self.offset)
            }
            Kind::Float32 => {
                let v = f64::from(f32::from_bits(bits as u32));
                (RawValue::Float(v), v * self.factor + self.offset)
            }
            Kind::Float64 => {
                let v = f64::from_bits(bits);
                (RawValue::Float(v), v * self.factor + self.offset)
            }
        }
    }
}

impl MessageCodec {
    /// Decodes `data`, calling `visit(signal_index, raw, physical)` for each present
    /// signal in DBC order. Allocation-free.
    #[inline]
    pub fn decode_with<F: FnMut(usize, RawValue, f64)>(&self, data: &[u8], visit: F) {
        let data = &data[..data.len().min(MAX_PAYLOAD)];
        let len = data.len();
        if self.word_path {
            let mut word = [0u8; 8];
            let n = len.min(8);
            word[..n].copy_from_slice(&data[..n]);
            let le = u64::from_le_bytes(word);
            let be = le.swap_bytes();
            self.walk(len, |l| l.read_word(le, be), visit);
        } else {
            let mut padded = [0u8; PADDED];
            padded[..len].copy_from_slice(data);
            self.walk(len, |l| l.read_window(&padded), visit);
        }
    }

    /// Decodes `data` into `out` (cleared first), in DBC order. Allocates only while
    /// `out` grows to the message's signal count.
    #[inline]
    pub fn decode(&self, data: &[u8], out: &mut Vec<DecodedSignal>) {
        out.clear();
        self.decode_with(data, |index, raw, physical| {
            out.push(DecodedSignal {
                index,
                raw,
                physical,
            })
        });
    }

    /// Decodes one signal; `None` when it is absent (mux or short payload).
    pub fn decode_signal(&self, data: &[u8], index: usize) -> Option<(RawValue, f64)> {
        let mut found = None;
        self.decode_with(data, |i, raw, phys| {
            if i == index {
                found = Some((raw, phys));
            }
        });
        found
    }

    #[inline(always)]
    fn selected(&self, h: &Hot, values: &[u64; MAX_SWITCHES], active: u32) -> bool {
        if !h.muxed {
            return true;
        }
        if active & (1 << h.slot) == 0 {
            return false;
        }
        let v = values[usize::from(h.slot)];
        let start = h.ranges_start as usize;
        self.ranges[start..start + h.ranges_len as usize]
            .iter()
            .any(|&(lo, hi)| lo <= v && v <= hi)
    }

    #[inline(always)]
    fn walk<R, F>(&self, len: usize, read: R, mut visit: F)
    where
        R: Fn(&BitLayout) -> u64,
        F: FnMut(usize, RawValue, f64),
    {
        let mut values = [0u64; MAX_SWITCHES];
        let mut active = 0u32;
        for &si in &self.switch_order {
            let i = usize::from(si);
            let h = &self.hot[i];
            if h.layout.fits(len)
                && self.selected(h, &values, active)
                && let (Some(slot), Some(v)) = (
                    self.signals[i].switch_slot,
                    h.kind.selector(read(&h.layout), u32::from(h.sign_shift)),
                )
            {
                values[usize::from(slot)] = v;
                active |= 1 << slot;
            }
        }
        for (i, h) in self.hot.iter().enumerate() {
            if !h.layout.fits(len) || !self.selected(h, &values, active) {
                continue;
            }
            let (raw, physical) = h.convert(read(&h.layout));
            visit(i, raw, physical);
        }
    }
}
