//! Encoding: physical and raw values checked against range and bit width, the
//! multiplexing checked, and the bits written into a payload.

use super::compile::{Condition, Kind, SignalPlan};
use super::layout::PADDED;
use super::{EncodeError, MAX_PAYLOAD, MessageCodec, Payload, RawValue};

impl SignalPlan {
    fn kind_name(&self) -> &'static str {
        match self.kind {
            Kind::Unsigned => "unsigned",
            Kind::Signed => "signed",
            Kind::Float32 => "float",
            Kind::Float64 => "double",
        }
    }

    /// Smallest and largest raw integer the bit width holds.
    fn raw_limits(&self) -> (f64, f64) {
        match self.kind {
            Kind::Unsigned => (0.0, 2f64.powi(self.size as i32) - 1.0),
            Kind::Signed => {
                let half = 2f64.powi(self.size as i32 - 1);
                (-half, half - 1.0)
            }
            Kind::Float32 => (-f64::from(f32::MAX), f64::from(f32::MAX)),
            Kind::Float64 => (f64::MIN, f64::MAX),
        }
    }

    /// The raw bits for a physical value, after the range checks.
    fn physical_to_bits(&self, value: f64) -> Result<u64, EncodeError> {
        let out_of_range = |min, max, by_bit_width| EncodeError::OutOfRange {
            signal: self.name.clone(),
            value,
            min,
            max,
            by_bit_width,
        };
        let has_range = !(self.min == 0.0 && self.max == 0.0);
        if value.is_nan() || (has_range && !(value >= self.min && value <= self.max)) {
            return Err(out_of_range(self.min, self.max, false));
        }
        let scaled = (value - self.offset) / self.factor;
        let raw = match self.kind {
            Kind::Float32 | Kind::Float64 => scaled,
            Kind::Unsigned | Kind::Signed => scaled.round(),
        };
        let (lo, hi) = self.raw_limits();
        // For integers `hi` may not be representable (2^64 - 1 rounds to 2^64), so the
        // upper test is "below hi + 1" done as "below 2^size" for unsigned.
        let fits = match self.kind {
            Kind::Unsigned => raw >= 0.0 && raw < 2f64.powi(self.size as i32),
            Kind::Signed => raw >= lo && raw < 2f64.powi(self.size as i32 - 1),
            Kind::Float32 | Kind::Float64 => {
                !raw.is_nan() && (raw.is_infinite() || raw.abs() <= hi)
            }
        };
        if !fits {
            let a = lo * self.factor + self.offset;
            let b = hi * self.factor + self.offset;
            return Err(out_of_range(a.min(b), a.max(b), true));
        }
        Ok(match self.kind {
            Kind::Unsigned => raw as u64,
            Kind::Signed => (raw as i64) as u64,
            Kind::Float32 => u64::from((raw as f32).to_bits()),
            Kind::Float64 => raw.to_bits(),
        })
    }

    /// The raw bits for a raw value, checked against the bit width.
    fn raw_to_bits(&self, raw: RawValue) -> Result<u64, EncodeError> {
        let bad = || EncodeError::RawOutOfRange {
            signal: self.name.clone(),
            raw,
            bits: self.size,
            kind: self.kind_name(),
        };
        let mask = self.layout.mask;
        match (self.kind, raw) {
            (Kind::Unsigned, RawValue::Unsigned(u)) if u <= mask => Ok(u),
            (Kind::Unsigned, RawValue::Signed(i)) if i >= 0 && (i as u64) <= mask => Ok(i as u64),
            (Kind::Signed, RawValue::Signed(i)) if fits_signed(i, self.size) => Ok(i as u64 & mask),
            (Kind::Signed, RawValue::Unsigned(u))
                if i64::try_from(u).is_ok_and(|i| fits_signed(i, self.size)) =>
            {
                Ok(u & mask)
            }
            (Kind::Unsigned | Kind::Signed, RawValue::Float(f)) if f.fract() == 0.0 => {
                let as_int = if f < 0.0 {
                    RawValue::Signed(f as i64)
                } else {
                    RawValue::Unsigned(f as u64)
                };
                if (as_int.as_f64() - f).abs() > 0.0 {
                    return Err(bad());
                }
                self.raw_to_bits(as_int).map_err(|_| bad())
            }
            (Kind::Float32, r) => {
                let v = r.as_f64();
                if v.is_finite() && v.abs() > f64::from(f32::MAX) {
                    Err(bad())
                } else {
                    Ok(u64::from((v as f32).to_bits()))
                }
            }
            (Kind::Float64, r) => Ok(r.as_f64().to_bits()),
            _ => Err(bad()),
        }
    }
}

fn fits_signed(v: i64, size: u32) -> bool {
    if size >= 64 {
        return true;
    }
    let half = 1i64 << (size - 1);
    (-half..half).contains(&v)
}

impl MessageCodec {
    fn check_index(&self, index: usize) -> Result<&SignalPlan, EncodeError> {
        let s = self
            .signals
            .get(index)
            .ok_or_else(|| EncodeError::UnknownSignal {
                message: self.name.clone(),
                signal: format!("#{index}"),
            })?;
        if let Condition::Never(reason) = s.condition {
            return Err(EncodeError::Unencodable {
                signal: s.name.clone(),
                reason,
            });
        }
        if usize::from(s.layout.needed_len) > self.size {
            return Err(EncodeError::Unencodable {
                signal: s.name.clone(),
                reason: "its bits lie beyond the message length",
            });
        }
        Ok(s)
    }

    /// Checks that each given multiplexed signal's switch is given and selects it.
    /// `bits_of(k)` gives the raw bits of `values[k]`.
    fn check_mux<T>(
        &self,
        values: &[(usize, T)],
        bits_of: impl Fn(usize) -> Result<u64, EncodeError>,
    ) -> Result<(), EncodeError> {
        for &(index, _) in values {
            let s = &self.signals[index];
            let Condition::Switch {
                switch, start, len, ..
            } = s.condition
            else {
                continue;
            };
            let sw = &self.signals[usize::from(switch)];
            let Some(k) = values.iter().position(|(i, _)| *i == usize::from(switch)) else {
                return Err(EncodeError::MissingSwitch {
                    signal: s.name.clone(),
                    switch: sw.name.clone(),
                });
            };
            let ranges = &self.ranges[start as usize..(start + len) as usize];
            let bits = bits_of(k)?;
            let selected = sw
                .kind
                .selector(bits, 64 - sw.size)
                .is_some_and(|v| ranges.iter().any(|&(lo, hi)| lo <= v && v <= hi));
            if !selected {
                return Err(EncodeError::MuxMismatch {
                    signal: s.name.clone(),
                    switch: sw.name.clone(),
                    switch_value: bits,
                    needed: ranges
                        .iter()
                        .map(|&(lo, hi)| {
                            if lo == hi {
                                lo.to_string()
                            } else {
                                format!("{lo}..={hi}")
                            }
                        })
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            }
        }
        Ok(())
    }

    fn finish(&self, padded: &[u8; PADDED]) -> Payload {
        let mut bytes = [0u8; MAX_PAYLOAD];
        bytes.copy_from_slice(&padded[..MAX_PAYLOAD]);
        Payload {
            bytes,
            len: self.size as u8,
        }
    }

    /// Encodes `values` into a zeroed payload of the message's length, each value
    /// turned into raw bits by `to_bits`.
    #[inline]
    fn encode_with<T: Copy>(
        &self,
        values: &[(usize, T)],
        to_bits: impl Fn(&SignalPlan, T) -> Result<u64, EncodeError>,
    ) -> Result<Payload, EncodeError> {
        let mut padded = [0u8; PADDED];
        for &(index, value) in values {
            let s = self.check_index(index)?;
            s.layout.write_window(&mut padded, to_bits(s, value)?);
        }
        self.check_mux(values, |k| {
            let (i, v) = values[k];
            to_bits(&self.signals[i], v)
        })?;
        Ok(self.finish(&padded))
    }

    /// Encodes physical values given by signal index into a zeroed payload of the
    /// message's length. Signals not given are raw 0. Allocation-free unless it fails.
    pub fn encode(&self, values: &[(usize, f64)]) -> Result<Payload, EncodeError> {
        self.encode_with(values, SignalPlan::physical_to_bits)
    }

    /// Encodes raw values given by signal index, like [`encode`](Self::encode).
    pub fn encode_raw(&self, values: &[(usize, RawValue)]) -> Result<Payload, EncodeError> {
        self.encode_with(values, SignalPlan::raw_to_bits)
    }

    /// Encodes physical values given by signal name (allocates; for tools, not loops).
    pub fn encode_by_name(&self, values: &[(&str, f64)]) -> Result<Payload, EncodeError> {
        let mut indexed = Vec::with_capacity(values.len());
        for &(name, value) in values {
            let index = self
                .signal_index(name)
                .ok_or_else(|| EncodeError::UnknownSignal {
                    message: self.name.clone(),
                    signal: name.to_string(),
                })?;
            indexed.push((index, value));
        }
        self.encode(&indexed)
    }

    /// Writes one physical value into an existing payload in place, leaving every
    /// other bit as it was (no multiplexing check: the caller owns the switch).
    pub fn write_signal(
        &self,
        data: &mut [u8],
        index: usize,
        value: f64,
    ) -> Result<(), EncodeError> {
        let s = self.check_index(index)?;
        let bits = s.physical_to_bits(value)?;
        self.write_bits(data, s, bits)
    }

    /// Writes one raw value into an existing payload in place, like
    /// [`write_signal`](Self::write_signal).
    pub fn write_raw(
        &self,
        data: &mut [u8],
        index: usize,
        raw: RawValue,
    ) -> Result<(), EncodeError> {
        let s = self.check_index(index)?;
        let bits = s.raw_to_bits(raw)?;
        self.write_bits(data, s, bits)
    }

    fn write_bits(&self, data: &mut [u8], s: &SignalPlan, bits: u64) -> Result<(), EncodeError> {
        let len = data.len().min(MAX_PAYLOAD);
        if !s.layout.fits(len) {
            return Err(EncodeError::Unencodable {
                signal: s.name.clone(),
                reason: "its bits lie beyond the payload given",
            });
        }
        let mut padded = [0u8; PADDED];
        padded[..len].copy_from_slice(&data[..len]);
        s.layout.write_window(&mut padded, bits);
        data[..len].copy_from_slice(&padded[..len]);
        Ok(())
    }
}
