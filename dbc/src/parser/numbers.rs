//! Numbers: integers, unsigned ids and lengths, and floats (with a fast path for
//! plain decimals), each tolerant of the oddities real files contain.

use super::{PResult, Parser};

/// Exact powers of ten up to 10^22 (the largest an f64 holds exactly).
const POWERS_OF_TEN: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Plain decimals such as `-0.25` or `655.35` without the general float parser:
/// when the digits form an integer below 2^53 and there are at most 22 fraction
/// digits, one division of two exactly represented numbers is correctly rounded
/// (Clinger's fast path), so the result equals `str::parse`. `None` for anything
/// else (exponents, long mantissas), which then goes to `str::parse`.
fn fast_decimal(text: &str) -> Option<f64> {
    let bytes = text.as_bytes();
    let (negative, digits) = match bytes.first() {
        Some(b'-') => (true, bytes.get(1..)?),
        Some(b'+') => (false, bytes.get(1..)?),
        _ => (false, bytes),
    };
    let mut mantissa: u64 = 0;
    let mut fraction_digits: Option<usize> = None;
    let mut count = 0usize;
    for &b in digits {
        match b {
            b'0'..=b'9' => {
                mantissa = mantissa.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
                count += 1;
                if let Some(f) = fraction_digits.as_mut() {
                    *f += 1;
                }
            }
            b'.' if fraction_digits.is_none() => fraction_digits = Some(0),
            _ => return None,
        }
    }
    if count == 0 || mantissa >= 1 << 53 {
        return None;
    }
    let scale = POWERS_OF_TEN.get(fraction_digits.unwrap_or(0))?;
    let value = mantissa as f64 / scale;
    Some(if negative { -value } else { value })
}

/// A number as scanned: its text and how it was written.
pub(super) struct NumberText<'a> {
    text: &'a str,
    start: usize,
    /// Has a fraction or an exponent.
    pub(super) is_float: bool,
    /// Written like `.25` (no digit before the point).
    no_leading_digit: bool,
}

impl<'a> Parser<'a> {
    /// Scans a decimal number: optional sign, digits, optional fraction and exponent.
    pub(super) fn number_text(&mut self, what: &str) -> PResult<NumberText<'a>> {
        self.skip_ws();
        let start = self.pos;
        let mut i = start;
        let at = |i: usize| self.bytes.get(i).copied();
        if matches!(at(i), Some(b'+' | b'-')) {
            i += 1;
        }
        let int_start = i;
        while at(i).is_some_and(|b| b.is_ascii_digit()) {
            i += 1;
        }
        let int_digits = i - int_start;
        let mut is_float = false;
        let mut frac_digits = 0;
        if at(i) == Some(b'.') {
            let mut j = i + 1;
            while at(j).is_some_and(|b| b.is_ascii_digit()) {
                j += 1;
            }
            frac_digits = j - i - 1;
            if int_digits > 0 || frac_digits > 0 {
                is_float = true;
                i = j;
            }
        }
        if int_digits == 0 && frac_digits == 0 {
            return Err(self.error_at(start, what));
        }
        if matches!(at(i), Some(b'e' | b'E')) {
            let mut j = i + 1;
            if matches!(at(j), Some(b'+' | b'-')) {
                j += 1;
            }
            let exp_start = j;
            while at(j).is_some_and(|b| b.is_ascii_digit()) {
                j += 1;
            }
            if j > exp_start {
                is_float = true;
                i = j;
            }
        }
        self.pos = i;
        Ok(NumberText {
            text: self.slice(start, i),
            start,
            is_float,
            no_leading_digit: int_digits == 0,
        })
    }

    pub(super) fn float(&mut self, what: &str) -> PResult<f64> {
        let number = self.number_text(what)?;
        if number.no_leading_digit {
            self.warn(
                number.start,
                format!(
                    "number `{}` has no digit before the decimal point; read as {}",
                    number.text,
                    number.text.parse::<f64>().unwrap_or(0.0)
                ),
            );
        }
        if let Some(value) = fast_decimal(number.text) {
            return Ok(value);
        }
        let value = number
            .text
            .parse::<f64>()
            .map_err(|_| self.error_at(number.start, what))?;
        if value.is_infinite() {
            // Infinity cannot be written back as a DBC number; the largest finite
            // value keeps the sign and the intent ("no limit").
            let clamped = f64::MAX.copysign(value);
            self.warn(
                number.start,
                format!(
                    "number `{}` is beyond the range of a 64-bit float; read as {clamped:e}",
                    number.text
                ),
            );
            return Ok(clamped);
        }
        Ok(value)
    }

    /// `[min|max]`, as in `SG_`, `SGTYPE_` and `EV_`.
    pub(super) fn range(&mut self) -> PResult<(f64, f64)> {
        self.expect(b'[', "'[' before the minimum")?;
        let min = self.float("minimum")?;
        self.expect(b'|', "'|' between minimum and maximum")?;
        let max = self.float("maximum")?;
        self.expect(b']', "']' after the maximum")?;
        Ok((min, max))
    }

    /// An unsigned integer (digits only).
    pub(super) fn unsigned(&mut self, what: &str) -> PResult<u64> {
        self.skip_ws();
        let start = self.pos;
        let mut value: Option<u64> = Some(0);
        while let Some(&b) = self.bytes.get(self.pos) {
            if !b.is_ascii_digit() {
                break;
            }
            value = value
                .and_then(|v| v.checked_mul(10))
                .and_then(|v| v.checked_add(u64::from(b - b'0')));
            self.pos += 1;
        }
        match value {
            Some(v) if self.pos > start => Ok(v),
            _ => {
                let e = self.error_at(start, what);
                self.pos = start;
                Err(e)
            }
        }
    }

    pub(super) fn u32(&mut self, what: &str) -> PResult<u32> {
        self.skip_ws();
        let start = self.pos;
        let value = self.unsigned(what)?;
        u32::try_from(value)
            .map_err(|_| self.error_at(start, format!("{what} (at most 4294967295)")))
    }

    /// A signed integer; a fraction is truncated with a warning, values above
    /// `i64::MAX` wrap to two's complement with a warning (the bits are kept).
    pub(super) fn integer(&mut self, what: &str) -> PResult<i64> {
        let number = self.number_text(what)?;
        if number.is_float {
            let value = number
                .text
                .parse::<f64>()
                .map_err(|_| self.error_at(number.start, what))?;
            self.warn(
                number.start,
                format!("{what} `{}` is not an integer; truncated", number.text),
            );
            return Ok(value as i64);
        }
        if let Ok(value) = number.text.parse::<i64>() {
            return Ok(value);
        }
        match number.text.trim_start_matches('+').parse::<u64>() {
            Ok(value) => {
                self.warn(
                    number.start,
                    format!(
                        "{what} `{}` is above 9223372036854775807; kept as the 64-bit pattern {}",
                        number.text, value as i64
                    ),
                );
                Ok(value as i64)
            }
            Err(_) => Err(self.error_at(number.start, format!("{what} (a 64-bit integer)"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fast_decimal;

    #[test]
    fn fast_decimal_agrees_with_the_standard_parser() {
        let cases = [
            "0",
            "-0",
            "1",
            "+3",
            "0.01",
            "655.35",
            "-2048",
            ".25",
            "1.",
            "0.0078125",
            "511.984375",
            "0.06944444444",
            "123456789012345",
            "9007199254740991",
            "0.1234567890123",
        ];
        for text in cases {
            let expected: f64 = text.parse().unwrap();
            let got = fast_decimal(text).unwrap_or_else(|| panic!("{text} has no fast path"));
            assert_eq!(got.to_bits(), expected.to_bits(), "{text}");
        }
        // Outside the exact range the general parser takes over.
        for text in [
            "9007199254740993",
            "1e5",
            "0.1234567890123456789012",
            "",
            "-",
            ".",
        ] {
            assert_eq!(fast_decimal(text), None, "{text}");
        }
    }

    #[test]
    fn fast_decimal_agrees_on_many_generated_decimals() {
        // A fixed xorshift sequence: deterministic, no dependency.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for _ in 0..100_000 {
            let mantissa = (next() % (1 << 53)) >> (next() % 53);
            let digits = mantissa.to_string();
            let point = (next() % 23) as usize;
            let text = if point >= digits.len() {
                format!("0.{}{digits}", "0".repeat(point - digits.len()))
            } else {
                let (a, b) = digits.split_at(digits.len() - point);
                format!("{a}.{b}")
            };
            let expected: f64 = text.parse().unwrap();
            if let Some(got) = fast_decimal(&text) {
                assert_eq!(got.to_bits(), expected.to_bits(), "{text}");
            }
        }
    }
}
