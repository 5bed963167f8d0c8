//! Allocation-free timing statistics for the control loop: a fixed-bucket
//! log-linear histogram per measured interval (wake latency, exchange time,
//! compute time, period), with percentiles read off the buckets.
//!
//! Hand-written rather than a crate because recording must never allocate or
//! resize, and the whole recorder lives in one preallocated block.

use serde::Serialize;

/// Linear sub-buckets per power of two (relative error ≤ 1/32 ≈ 3 %).
const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
/// Values up to 2^40 ns (≈ 18 min) are resolved; larger ones land in the top bucket.
const MAX_EXP: u32 = 40;
const BUCKETS: usize = (MAX_EXP as usize - SUB_BITS as usize + 1) * SUB + SUB;

/// A histogram of nanosecond values.
#[derive(Clone)]
pub struct Histogram {
    counts: [u64; BUCKETS],
    count: u64,
    sum: u128,
    min: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.count)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish_non_exhaustive()
    }
}

fn bucket_of(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let exp = (63 - v.leading_zeros()).min(MAX_EXP);
    if exp == MAX_EXP {
        return BUCKETS - 1;
    }
    let mantissa = ((v >> (exp - SUB_BITS)) as usize) & (SUB - 1);
    (exp - SUB_BITS + 1) as usize * SUB + mantissa
}

/// The largest value that falls into `bucket`.
fn bucket_high(bucket: usize) -> u64 {
    if bucket < SUB {
        return bucket as u64;
    }
    let group = (bucket / SUB) as u32; // ≥ 1
    let mantissa = (bucket % SUB) as u64;
    let exp = group + SUB_BITS - 1;
    let low = (1u64 << exp) + (mantissa << (exp - SUB_BITS));
    low + (1u64 << (exp - SUB_BITS)) - 1
}

impl Histogram {
    pub const fn new() -> Self {
        Self {
            counts: [0; BUCKETS],
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// Records one value (ns). Constant time, no allocation.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.count += 1;
        self.sum += u128::from(ns);
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    /// The value at quantile `q` (0..=1): the upper edge of the bucket that
    /// holds the ⌈q·count⌉-th value, never above the exact maximum. Within
    /// 1/32 of the true value; exact below 32 ns.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (bucket, &n) in self.counts.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return bucket_high(bucket).min(self.max).max(self.min);
            }
        }
        self.max
    }

    /// Count, min, mean, p50, p99, p99.9 and max.
    pub fn summary(&self) -> Percentiles {
        Percentiles {
            count: self.count,
            min_ns: if self.count == 0 { 0 } else { self.min },
            mean_ns: if self.count == 0 {
                0
            } else {
                (self.sum / u128::from(self.count)) as u64
            },
            p50_ns: self.quantile(0.50),
            p99_ns: self.quantile(0.99),
            p999_ns: self.quantile(0.999),
            max_ns: self.max,
        }
    }

    pub fn clear(&mut self) {
        *self = Self::new();
    }
}

/// One histogram's summary, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub min_ns: u64,
    pub mean_ns: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

/// The loop's recorder: one histogram per interval plus overrun counters.
#[derive(Debug, Clone, Default)]
pub struct TimingStats {
    /// Wake time − deadline.
    pub wake_latency: Histogram,
    /// Time spent in the link exchange.
    pub exchange: Histogram,
    /// Time spent estimating, controlling and checking.
    pub compute: Histogram,
    /// Wake-to-wake interval.
    pub period: Histogram,
    /// Cycles that finished after their next deadline.
    pub overruns: u64,
    /// Whole periods skipped to get back on the deadline grid.
    pub skipped_periods: u64,
    /// Telemetry samples dropped because the ring was full.
    pub telemetry_dropped: u64,
}

impl TimingStats {
    /// A recorder on the heap (the histograms are ~40 KB), allocated once.
    pub fn boxed() -> Box<Self> {
        Box::default()
    }

    pub fn summary(&self) -> TimingSummary {
        TimingSummary {
            wake_latency: self.wake_latency.summary(),
            exchange: self.exchange.summary(),
            compute: self.compute.summary(),
            period: self.period.summary(),
            overruns: self.overruns,
            skipped_periods: self.skipped_periods,
            telemetry_dropped: self.telemetry_dropped,
        }
    }
}

/// What `stats` reports: percentiles of every interval and the counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct TimingSummary {
    pub wake_latency: Percentiles,
    pub exchange: Percentiles,
    pub compute: Percentiles,
    pub period: Percentiles,
    pub overruns: u64,
    pub skipped_periods: u64,
    pub telemetry_dropped: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_ordered() {
        let mut last = 0;
        for v in (0..100_000u64).chain([1 << 39, (1 << 40) - 1]) {
            let b = bucket_of(v);
            assert!(b >= last, "bucket order at {v}");
            assert!(v <= bucket_high(b), "{v} above its bucket's high edge");
            if b > 0 {
                assert!(v > bucket_high(b - 1), "{v} belongs in an earlier bucket");
            }
            last = b;
        }
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }
}
