//! A campaign's grid axes, read exactly from their decimal text: `start` and
//! `duration` in whole nanoseconds (so 1.0..2.3 step 0.01 has exactly 131 points), a
//! swept fault parameter as exact decimals (0.01 step 0.01 gives 0.03, not
//! 0.030000000000000002). Each axis is a number (fixed), an increasing array, or
//! `{ from, to, step }` (inclusive).

use std::ops::Range;

use fault_scripts::parse::Value;
use fault_scripts::time::parse_duration;
use toml::de::DeValue;

/// Most points of one axis.
pub const MAX_AXIS_POINTS: u64 = 1_000_000;

/// A time longer than this is refused (about 11.6 days: no maneuver is that long).
const MAX_SECONDS: u64 = 1_000_000;

/// An axis as written: values, or a range.
enum AxisSpec<'v, 'i> {
    Values(Vec<&'v Value<'i>>),
    Range {
        from: &'v Value<'i>,
        to: &'v Value<'i>,
        step: &'v Value<'i>,
    },
}

fn is_number(v: &Value<'_>) -> bool {
    matches!(v.get_ref(), DeValue::Integer(_) | DeValue::Float(_))
}

fn axis_spec<'v, 'i>(key: &str, v: &'v Value<'i>) -> Result<AxisSpec<'v, 'i>, String> {
    let need = || {
        format!(
            "grid.{key} must be a number, an array of numbers or {{ from = .., to = .., step = .. }}"
        )
    };
    match v.get_ref() {
        DeValue::Integer(_) | DeValue::Float(_) => Ok(AxisSpec::Values(vec![v])),
        DeValue::Array(items) => {
            let items: Vec<&Value<'i>> = items.iter().collect();
            if items.is_empty() || items.iter().any(|i| !is_number(i)) {
                return Err(need());
            }
            Ok(AxisSpec::Values(items))
        }
        DeValue::Table(t) => {
            let mut keys: Vec<_> = t.iter().collect();
            keys.sort_by_key(|(k, _)| k.span().start);
            if let Some((k, _)) = keys
                .iter()
                .find(|(k, _)| !["from", "to", "step"].contains(&k.get_ref().as_ref()))
            {
                return Err(format!(
                    "grid.{key}: unknown key `{}` (expected from, to, step)",
                    k.get_ref()
                ));
            }
            let get = |name: &str| {
                keys.iter()
                    .find(|(k, _)| k.get_ref().as_ref() == name)
                    .map(|(_, v)| *v)
                    .filter(|v| is_number(v))
                    .ok_or_else(|| format!("grid.{key}.{name} must be a number"))
            };
            Ok(AxisSpec::Range {
                from: get("from")?,
                to: get("to")?,
                step: get("step")?,
            })
        }
        _ => Err(need()),
    }
}

/// A TOML number's text in decimal (hex, octal and binary integers converted).
fn number_text(v: &Value<'_>) -> Option<String> {
    match v.get_ref() {
        DeValue::Integer(i) if i.radix() == 10 => Some(i.as_str().to_string()),
        DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
            .ok()
            .map(|n| n.to_string()),
        DeValue::Float(f) => Some(f.as_str().to_string()),
        _ => None,
    }
}

/// A time axis (`start` or `duration`) in whole nanoseconds.
pub fn time_axis(key: &str, v: &Value<'_>, positive: bool) -> Result<Vec<u64>, String> {
    let ns = |x: &Value<'_>, what: &str| -> Result<u64, String> {
        let bad = || format!("grid.{key}{what}: times must be finite, non-negative seconds");
        let text = number_text(x).ok_or_else(bad)?;
        let d = parse_duration(&text).map_err(|_| bad())?;
        if d.as_secs() >= MAX_SECONDS {
            return Err(bad());
        }
        u64::try_from(d.as_nanos()).map_err(|_| bad())
    };
    let points = match axis_spec(key, v)? {
        AxisSpec::Values(values) => {
            let mut out = Vec::with_capacity(values.len());
            for x in values {
                out.push(ns(x, "")?);
            }
            if out.windows(2).any(|w| w[1] <= w[0]) {
                return Err(format!("grid.{key}: the values must increase"));
            }
            out
        }
        AxisSpec::Range { from, to, step } => {
            let (from_ns, to_ns, step_ns) =
                (ns(from, ".from")?, ns(to, ".to")?, ns(step, ".step")?);
            if step_ns == 0 {
                return Err(format!("grid.{key}.step must be positive"));
            }
            if to_ns < from_ns {
                return Err(format!(
                    "grid.{key}: to ({} s) is before from ({} s)",
                    number_text(to).unwrap_or_default(),
                    number_text(from).unwrap_or_default()
                ));
            }
            let count = (to_ns - from_ns) / step_ns + 1;
            if count > MAX_AXIS_POINTS {
                return Err(format!(
                    "grid.{key} has {count} points (limit {MAX_AXIS_POINTS})"
                ));
            }
            (0..count).map(|k| from_ns + k * step_ns).collect()
        }
    };
    if positive && points.contains(&0) {
        return Err(format!("grid.{key}: a duration must be positive"));
    }
    Ok(points)
}

/// Fewest decimals (at least 3, at most 9) that show every time exactly.
pub fn time_decimals(ns: &[u64]) -> usize {
    (3..=9)
        .find(|&d| ns.iter().all(|v| v % 10u64.pow(9 - d as u32) == 0))
        .unwrap_or(9)
}

/// An exact decimal: `mantissa / 10^scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Decimal {
    mantissa: i128,
    scale: u32,
}

/// Most decimal places a swept value may have.
const MAX_SCALE: u32 = 18;

impl Decimal {
    /// Reads TOML decimal number text (`-20.0`, `0.01`, `1e-3`, `1_000`); `None` for
    /// inf, nan or a value beyond the exact range.
    fn parse(text: &str) -> Option<Decimal> {
        let text: String = text.chars().filter(|&c| c != '_').collect();
        let (negative, body) = match text.strip_prefix('-') {
            Some(rest) => (true, rest),
            None => (false, text.strip_prefix('+').unwrap_or(&text)),
        };
        let (mantissa, exponent) = match body.find(['e', 'E']) {
            Some(at) => (&body[..at], body[at + 1..].parse::<i32>().ok()?),
            None => (body, 0),
        };
        let (int_part, frac_part) = mantissa.split_once('.').unwrap_or((mantissa, ""));
        if int_part.is_empty()
            || !int_part.chars().all(|c| c.is_ascii_digit())
            || !frac_part.chars().all(|c| c.is_ascii_digit())
        {
            return None;
        }
        let digits: String = int_part.chars().chain(frac_part.chars()).collect();
        let mut m: i128 = digits.trim_start_matches('0').parse().unwrap_or(0);
        if digits.trim_start_matches('0').len() > 30 {
            return None;
        }
        let mut scale = i64::try_from(frac_part.len()).ok()? - i64::from(exponent);
        while scale < 0 {
            m = m.checked_mul(10)?;
            scale += 1;
        }
        if scale > i64::from(MAX_SCALE) {
            return None;
        }
        Some(Decimal {
            mantissa: if negative { -m } else { m },
            scale: scale as u32,
        })
    }

    /// The mantissa at a scale at least this one's.
    fn rescaled(self, scale: u32) -> Option<i128> {
        self.mantissa
            .checked_mul(10i128.checked_pow(scale.checked_sub(self.scale)?)?)
    }

    /// Both at the larger scale.
    fn align(a: Decimal, b: Decimal) -> Option<(i128, i128, u32)> {
        let scale = a.scale.max(b.scale);
        Some((a.rescaled(scale)?, b.rescaled(scale)?, scale))
    }

    /// Shortest text: no trailing zeros in the fraction, but at least one decimal
    /// (`-16.0`, `0.1`), as a TOML float.
    fn float_text(self) -> String {
        let mut m = self.mantissa;
        let mut scale = self.scale;
        while scale > 1 && m % 10 == 0 {
            m /= 10;
            scale -= 1;
        }
        if scale == 0 {
            return format!("{m}.0");
        }
        let sign = if m < 0 { "-" } else { "" };
        let digits = m.unsigned_abs().to_string();
        let scale = scale as usize;
        let digits = format!("{digits:0>width$}", width = scale + 1);
        let (int_part, frac_part) = digits.split_at(digits.len() - scale);
        let text = format!("{sign}{int_part}.{frac_part}");
        if text == "-0.0" { "0.0".into() } else { text }
    }
}

/// The swept parameter's values as script text: integers when every number of the
/// axis is written as one (`copies`, `count` need integers), exact decimals otherwise.
pub fn parameter_axis(key: &str, v: &Value<'_>) -> Result<Vec<String>, String> {
    let finite = || format!("grid.{key}: the values must be finite");
    let decimal = |x: &Value<'_>| {
        number_text(x)
            .and_then(|t| Decimal::parse(&t))
            .ok_or_else(finite)
    };
    match axis_spec(key, v)? {
        AxisSpec::Values(values) => {
            let mut texts = Vec::with_capacity(values.len());
            let mut last: Option<Decimal> = None;
            for x in values {
                let d = decimal(x)?;
                if let Some(prev) = last {
                    let (a, b, _) = Decimal::align(prev, d).ok_or_else(finite)?;
                    if b <= a {
                        return Err(format!("grid.{key}: the values must increase"));
                    }
                }
                last = Some(d);
                texts.push(match x.get_ref() {
                    DeValue::Integer(_) => d.mantissa.to_string(),
                    _ => d.float_text(),
                });
            }
            Ok(texts)
        }
        AxisSpec::Range { from, to, step } => {
            let all_integers = [from, to, step]
                .iter()
                .all(|x| matches!(x.get_ref(), DeValue::Integer(_)));
            let (f, t, s) = (decimal(from)?, decimal(to)?, decimal(step)?);
            let scale = f.scale.max(t.scale).max(s.scale);
            let at = |d: Decimal| d.rescaled(scale).ok_or_else(finite);
            let (fm, tm, sm) = (at(f)?, at(t)?, at(s)?);
            if sm <= 0 {
                return Err(format!("grid.{key}.step must be positive"));
            }
            if tm < fm {
                return Err(format!(
                    "grid.{key}: to ({}) is before from ({})",
                    number_text(to).unwrap_or_default(),
                    number_text(from).unwrap_or_default()
                ));
            }
            let count = (tm - fm) / sm + 1;
            if count > i128::from(MAX_AXIS_POINTS) {
                return Err(format!(
                    "grid.{key} has {count} points (limit {MAX_AXIS_POINTS})"
                ));
            }
            Ok((0..count)
                .map(|k| {
                    let d = Decimal {
                        mantissa: fm + k * sm,
                        scale,
                    };
                    if all_integers {
                        d.mantissa.to_string()
                    } else {
                        d.float_text()
                    }
                })
                .collect())
        }
    }
}

/// The TOML value text of a grid point's time (exact nanoseconds).
pub fn time_value_text(ns: u64) -> String {
    format!("\"{ns} ns\"")
}

/// A span's start, for errors at an axis.
pub fn span_start(v: &Value<'_>) -> usize {
    let Range { start, .. } = v.span();
    start
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(text: &str) -> Value<'_> {
        DeValue::parse(text).unwrap()
    }

    #[test]
    fn float_axis_has_its_last_point_and_exact_texts() {
        let v = value("{ from = 0.01, to = 0.2, step = 0.01 }");
        let texts = parameter_axis("delay", &v).unwrap();
        assert_eq!(texts.len(), 20);
        assert_eq!(texts[2], "0.03");
        assert_eq!(texts[9], "0.1");
        assert_eq!(texts[19], "0.2");
        let v = value("{ from = -20.0, to = 20.0, step = 4.0 }");
        let texts = parameter_axis("value", &v).unwrap();
        assert_eq!(texts.len(), 11);
        assert_eq!(texts[0], "-20.0");
        assert_eq!(texts[5], "0.0");
        assert_eq!(texts[10], "20.0");
        let v = value("{ from = 0, to = 1, step = 0.3 }");
        assert_eq!(
            parameter_axis("p", &v).unwrap(),
            ["0.0", "0.3", "0.6", "0.9"]
        );
        let v = value("[1e-3, 2.5e-1]");
        assert_eq!(parameter_axis("p", &v).unwrap(), ["0.001", "0.25"]);
    }

    #[test]
    fn integer_axis_stays_integer() {
        assert_eq!(
            parameter_axis("copies", &value("[1, 2, 4]")).unwrap(),
            ["1", "2", "4"]
        );
        assert!(parameter_axis("copies", &value("[2, 1]")).is_err());
        let v = value("{ from = 1, to = 7, step = 3 }");
        assert_eq!(parameter_axis("copies", &v).unwrap(), ["1", "4", "7"]);
        assert!(parameter_axis("p", &value("[inf]")).is_err());
        assert!(parameter_axis("p", &value("{ from = 1, to = 0, step = 1 }")).is_err());
        assert!(parameter_axis("p", &value("{ from = 0, to = 1, step = 0 }")).is_err());
    }

    #[test]
    fn time_axes_are_whole_nanoseconds() {
        let v = value("{ from = 1.0, to = 2.3, step = 0.01 }");
        let ns = time_axis("start", &v, false).unwrap();
        assert_eq!(ns.len(), 131);
        assert_eq!(ns[1], 1_010_000_000);
        assert_eq!(ns[130], 2_300_000_000);
        assert_eq!(time_decimals(&ns), 3);
        assert!(time_axis("duration", &value("[0, 0.1]"), true).is_err());
        assert!(time_axis("start", &value("-1.0"), false).is_err());
        assert!(time_axis("start", &value("nan"), false).is_err());
        assert_eq!(time_decimals(&[1_000_500_000]), 4);
    }
}
