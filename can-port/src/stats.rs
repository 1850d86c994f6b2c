//! Distributions of durations in fixed memory: the one histogram of the rig (the plant
//! loop's wake-up and compute times, the gateway's forwarding latency, the simulated
//! bus's delivery latency), so every timing figure has the same resolution.

use serde::Serialize;
use std::time::Duration;

/// Sub-buckets per power of two: 2^5 = 32, so a bucket is at most 1/32 (3.1 %) of its
/// values wide.
const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Buckets for every u64: values below 32 exactly, then 32 per octave.
const BUCKETS: usize = SUB * (64 - SUB_BITS as usize + 1);

/// A histogram of nanosecond values: exact below 32 ns, then 32 linear sub-buckets
/// per power of two (relative resolution 3 %), plus exact count, sum, min and max.
/// Fixed memory (about 15 KiB), no allocation after construction.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    count: u64,
    sum: u128,
    min: u64,
    max: u64,
}

impl core::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.count)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish()
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket_of(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let exp = 63 - v.leading_zeros(); // >= SUB_BITS
    let sub = ((v >> (exp - SUB_BITS)) as usize) & (SUB - 1);
    (exp - SUB_BITS + 1) as usize * SUB + sub
}

/// Largest value that falls in bucket `b`.
fn bucket_high(b: usize) -> u64 {
    if b < SUB {
        return b as u64;
    }
    let octave = (b / SUB) as u32 - 1; // exp - SUB_BITS
    let sub = (b % SUB) as u64;
    let exp = octave + SUB_BITS;
    let low = (1u64 << exp) | (sub << octave);
    low.saturating_add((1u64 << octave) - 1)
}

impl Histogram {
    /// An empty histogram.
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// Adds one value [ns].
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.count += 1;
        self.sum += u128::from(ns);
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Adds a duration (saturating at u64 nanoseconds).
    #[inline]
    pub fn record_duration(&mut self, d: Duration) {
        self.record(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Sum of the values [ns].
    pub fn sum(&self) -> u128 {
        self.sum
    }

    /// Smallest value, 0 when empty.
    pub fn min(&self) -> u64 {
        if self.count == 0 { 0 } else { self.min }
    }

    /// Largest value.
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Mean, 0 when empty.
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum as f64 / self.count as f64
        }
    }

    /// The value at quantile `q` (0..=1): the upper end of the bucket holding the
    /// value of rank ceil(q * count), capped by the maximum; 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_high(b).min(self.max).max(self.min);
            }
        }
        self.max
    }

    /// The non-empty buckets as (largest value of the bucket [ns], count), in
    /// increasing order: the whole distribution, for merging runs.
    pub fn buckets(&self) -> Vec<(u64, u64)> {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(b, c)| (bucket_high(b), *c))
            .collect()
    }

    /// The distribution in microseconds.
    pub fn summary_us(&self) -> Distribution {
        let us = |ns: u64| ns as f64 / 1000.0;
        Distribution {
            count: self.count,
            min_us: us(self.min()),
            mean_us: self.mean() / 1000.0,
            p50_us: us(self.quantile(0.5)),
            p99_us: us(self.quantile(0.99)),
            p99_9_us: us(self.quantile(0.999)),
            max_us: us(self.max),
        }
    }
}

/// A distribution's summary in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Distribution {
    /// Number of values.
    pub count: u64,
    /// Smallest [us].
    pub min_us: f64,
    /// Mean [us].
    pub mean_us: f64,
    /// Median [us].
    pub p50_us: f64,
    /// 99th percentile [us].
    pub p99_us: f64,
    /// 99.9th percentile [us].
    pub p99_9_us: f64,
    /// Largest [us].
    pub max_us: f64,
}

impl core::fmt::Display for Distribution {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "min {:.1} mean {:.1} p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} us (n={})",
            self.min_us,
            self.mean_us,
            self.p50_us,
            self.p99_us,
            self.p99_9_us,
            self.max_us,
            self.count
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_every_value_in_order() {
        let mut last = 0;
        for v in (0..5000u64).chain([1 << 40, u64::MAX - 1, u64::MAX]) {
            let b = bucket_of(v);
            assert!(b < BUCKETS, "{v} -> bucket {b}");
            assert!(b >= last, "buckets not monotonic at {v}");
            last = b;
            assert!(
                bucket_high(b) >= v,
                "{v} above its bucket's top {}",
                bucket_high(b)
            );
            if b > 0 {
                assert!(bucket_high(b - 1) < v, "{v} belongs below bucket {b}");
            }
        }
    }

    #[test]
    fn quantiles_are_within_the_bucket_resolution() {
        let mut h = Histogram::new();
        for v in 1..=100_000u64 {
            h.record(v * 10);
        }
        assert_eq!(h.count(), 100_000);
        assert_eq!(h.min(), 10);
        assert_eq!(h.max(), 1_000_000);
        assert!((h.mean() - 500_005.0).abs() < 1e-6);
        for (q, exact) in [(0.5, 500_000.0), (0.99, 990_000.0), (0.999, 999_000.0)] {
            let got = h.quantile(q) as f64;
            assert!(
                got >= exact && got <= exact * (1.0 + 1.0 / 32.0),
                "q{q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.quantile(1.0), 1_000_000);
        let buckets = h.buckets();
        assert_eq!(buckets.iter().map(|b| b.1).sum::<u64>(), 100_000);
        assert!(buckets.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(buckets[0], (10, 1));
        let empty = Histogram::new();
        assert_eq!(empty.quantile(0.99), 0);
        assert_eq!(empty.min(), 0);
    }
}
