//! A fixed-bucket latency histogram that never allocates.
//!
//! Buckets are log-linear over nanoseconds: 1 us wide up to 1 ms, 10 us up to 10 ms,
//! 100 us up to 100 ms, 1 ms up to 1 s, and one overflow bucket. A percentile is reported
//! as the upper edge of the bucket that holds it (clamped to the exact maximum), so it is
//! never an underestimate by more than one bucket width (at most 10 % of the value above
//! 1 ms, 1 us below). Count, sum, exact minimum and exact maximum are tracked as well.

use crate::time::Nanos;

const US: u64 = 1_000;
/// Tiers: (bucket width, upper edge of the tier).
const TIERS: [(u64, u64); 4] = [
    (US, 1_000 * US),
    (10 * US, 10_000 * US),
    (100 * US, 100_000 * US),
    (1_000 * US, 1_000_000 * US),
];
const TIER_BUCKETS: [usize; 4] = [1000, 900, 900, 900];
/// Number of buckets, including the overflow bucket.
pub const BUCKETS: usize = 1000 + 900 + 900 + 900 + 1;

/// A summary of a histogram: counts and percentiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencySummary {
    /// Number of samples.
    pub count: u64,
    /// Smallest sample (exact).
    pub min: Nanos,
    /// Mean (exact).
    pub mean: Nanos,
    /// Median (bucket upper edge).
    pub p50: Nanos,
    /// 90th percentile.
    pub p90: Nanos,
    /// 99th percentile.
    pub p99: Nanos,
    /// 99.9th percentile.
    pub p999: Nanos,
    /// Largest sample (exact).
    pub max: Nanos,
    /// Samples beyond the last bucket (> 1 s).
    pub overflow: u64,
}

impl core::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "n={} min={} mean={} p50={} p90={} p99={} p99.9={} max={}",
            self.count, self.min, self.mean, self.p50, self.p90, self.p99, self.p999, self.max
        )
    }
}

/// A fixed-size latency histogram (about 29 KiB, no heap).
#[derive(Clone)]
pub struct LatencyHistogram {
    counts: [u64; BUCKETS],
    count: u64,
    sum: u128,
    min: u64,
    max: u64,
}

impl core::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LatencyHistogram")
            .field("summary", &self.summary())
            .finish()
    }
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram.
    pub const fn new() -> Self {
        LatencyHistogram {
            counts: [0; BUCKETS],
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// The bucket index for a value in nanoseconds.
    fn bucket_of(ns: u64) -> usize {
        let mut base_index = 0usize;
        let mut tier_start = 0u64;
        for (i, &(width, end)) in TIERS.iter().enumerate() {
            if ns < end {
                return base_index + ((ns - tier_start) / width) as usize;
            }
            base_index += TIER_BUCKETS[i];
            tier_start = end;
        }
        BUCKETS - 1
    }

    /// The exclusive upper edge of a bucket, in nanoseconds (`u64::MAX` for overflow).
    fn upper_edge(index: usize) -> u64 {
        let mut base_index = 0usize;
        let mut tier_start = 0u64;
        for (i, &(width, end)) in TIERS.iter().enumerate() {
            if index < base_index + TIER_BUCKETS[i] {
                return tier_start + (index - base_index + 1) as u64 * width;
            }
            base_index += TIER_BUCKETS[i];
            tier_start = end;
        }
        u64::MAX
    }

    /// Records one sample.
    #[inline]
    pub fn record(&mut self, value: Nanos) {
        let ns = value.0;
        self.counts[Self::bucket_of(ns)] += 1;
        self.count += 1;
        self.sum += ns as u128;
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Records `n` samples of one value (a histogram read from another tool).
    pub fn record_many(&mut self, value: Nanos, n: u64) {
        if n == 0 {
            return;
        }
        let ns = value.0;
        self.counts[Self::bucket_of(ns)] += n;
        self.count += n;
        self.sum += ns as u128 * n as u128;
        self.min = self.min.min(ns);
        self.max = self.max.max(ns);
    }

    /// Replaces the tracked minimum and maximum with exact values known from elsewhere
    /// (another tool's own extremes), when not empty; percentiles stay inside them.
    pub fn set_extremes(&mut self, min: Nanos, max: Nanos) {
        if self.count > 0 && min.0 <= max.0 {
            self.min = min.0;
            self.max = max.0;
        }
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest sample, zero if empty.
    pub fn max(&self) -> Nanos {
        Nanos(self.max)
    }

    /// Smallest sample, zero if empty.
    pub fn min(&self) -> Nanos {
        if self.count == 0 {
            Nanos::ZERO
        } else {
            Nanos(self.min)
        }
    }

    /// Mean of the samples, zero if empty.
    pub fn mean(&self) -> Nanos {
        if self.count == 0 {
            Nanos::ZERO
        } else {
            Nanos((self.sum / self.count as u128) as u64)
        }
    }

    /// The value below which a fraction `q` (0..=1) of the samples lie: the upper edge of
    /// the bucket holding the sample of rank `ceil(q * count)`, clamped to the maximum.
    /// Zero when empty.
    pub fn percentile(&self, q: f64) -> Nanos {
        if self.count == 0 {
            return Nanos::ZERO;
        }
        let q = if q.is_nan() { 1.0 } else { q.clamp(0.0, 1.0) };
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let edge = Self::upper_edge(i);
                // The bucket's exclusive upper edge, but never above the exact maximum and
                // never below the exact minimum.
                return Nanos(edge.min(self.max).max(self.min));
            }
        }
        Nanos(self.max)
    }

    /// Samples that fell beyond the last bucket (> 1 s).
    pub fn overflow(&self) -> u64 {
        self.counts[BUCKETS - 1]
    }

    /// All summary figures at once.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            min: self.min(),
            mean: self.mean(),
            p50: self.percentile(0.50),
            p90: self.percentile(0.90),
            p99: self.percentile(0.99),
            p999: self.percentile(0.999),
            max: self.max(),
            overflow: self.overflow(),
        }
    }

    /// Adds every sample of `other` into `self`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += *b;
        }
        self.count += other.count;
        self.sum += other.sum;
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        *self = Self::new();
    }

    /// The buckets that hold samples, as (index, count), in index order: with
    /// [`LatencyHistogram::sum`], the extremes and [`LatencyHistogram::from_parts`], a
    /// compact dump that rebuilds the histogram exactly.
    pub fn nonzero_buckets(&self) -> impl Iterator<Item = (usize, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| (i, *c))
    }

    /// The bounds of bucket `index`: [lower, upper) in nanoseconds (`u64::MAX` as the
    /// overflow bucket's upper edge); `None` past the last bucket.
    pub fn bucket_bounds(index: usize) -> Option<(Nanos, Nanos)> {
        if index >= BUCKETS {
            return None;
        }
        let lower = if index == 0 {
            0
        } else {
            Self::upper_edge(index - 1)
        };
        Some((Nanos(lower), Nanos(Self::upper_edge(index))))
    }

    /// Sum of every sample, nanoseconds (exact).
    pub fn sum(&self) -> u128 {
        self.sum
    }

    /// Rebuilds a histogram from its nonzero buckets ([`LatencyHistogram::nonzero_buckets`]),
    /// sum and exact extremes. Refuses a dump that no histogram could have produced: an
    /// index past the last bucket, counts that overflow, extremes outside their buckets'
    /// bounds or out of order, a sum outside count x [min, max].
    pub fn from_parts(
        buckets: impl IntoIterator<Item = (usize, u64)>,
        sum: u128,
        min: Nanos,
        max: Nanos,
    ) -> Result<Self, HistogramPartsError> {
        let mut h = Self::new();
        for (i, c) in buckets {
            if i >= BUCKETS {
                return Err(HistogramPartsError::Index(i));
            }
            h.counts[i] = h.counts[i]
                .checked_add(c)
                .ok_or(HistogramPartsError::Overflow)?;
            h.count = h
                .count
                .checked_add(c)
                .ok_or(HistogramPartsError::Overflow)?;
        }
        if h.count == 0 {
            return if sum == 0 {
                Ok(h)
            } else {
                Err(HistogramPartsError::Inconsistent(
                    "samples sum without samples",
                ))
            };
        }
        let first = h.counts.iter().position(|c| *c > 0).unwrap_or(0);
        let last = h.counts.iter().rposition(|c| *c > 0).unwrap_or(0);
        let inside = |v: Nanos, i: usize| {
            Self::bucket_bounds(i).is_some_and(|(lo, hi)| v >= lo && (v < hi || i == BUCKETS - 1))
        };
        if min > max || !inside(min, first) || !inside(max, last) {
            return Err(HistogramPartsError::Inconsistent(
                "extremes outside the first and last buckets",
            ));
        }
        if sum < min.0 as u128 * h.count as u128 || sum > max.0 as u128 * h.count as u128 {
            return Err(HistogramPartsError::Inconsistent(
                "sum outside count x [min, max]",
            ));
        }
        h.sum = sum;
        h.min = min.0;
        h.max = max.0;
        Ok(h)
    }
}

/// Why [`LatencyHistogram::from_parts`] refused a dump.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HistogramPartsError {
    /// A bucket index past the last bucket.
    #[error("bucket index {0} is past the last bucket ({BUCKETS} buckets)")]
    Index(usize),
    /// The counts do not fit 64 bits.
    #[error("bucket counts overflow")]
    Overflow,
    /// The figures contradict each other.
    #[error("inconsistent histogram: {0}")]
    Inconsistent(&'static str),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_ordered() {
        let mut prev_edge = 0;
        for i in 0..BUCKETS - 1 {
            let edge = LatencyHistogram::upper_edge(i);
            assert!(edge > prev_edge, "bucket {i}");
            // The value just below the edge is in bucket i, the edge itself in i + 1.
            assert_eq!(LatencyHistogram::bucket_of(edge - 1), i);
            assert_eq!(LatencyHistogram::bucket_of(edge), i + 1);
            prev_edge = edge;
        }
        assert_eq!(LatencyHistogram::bucket_of(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn empty_histogram_reports_zeros() {
        let h = LatencyHistogram::new();
        let s = h.summary();
        assert_eq!(s.count, 0);
        assert_eq!(s.p99, Nanos::ZERO);
        assert_eq!(s.min, Nanos::ZERO);
    }

    #[test]
    fn percentiles_of_uniform_microseconds() {
        let mut h = LatencyHistogram::new();
        // 1..=1000 us, each once: exact percentiles at bucket resolution (1 us).
        for us in 1..=1000u64 {
            h.record(Nanos::from_micros(us) - Nanos(1));
        }
        assert_eq!(h.count(), 1000);
        assert_eq!(h.percentile(0.5), Nanos::from_micros(500));
        assert_eq!(h.percentile(0.9), Nanos::from_micros(900));
        assert_eq!(h.percentile(0.99), Nanos::from_micros(990));
        // p100 is clamped to the exact max.
        assert_eq!(h.percentile(1.0), Nanos::from_micros(1000) - Nanos(1));
        assert_eq!(h.min(), Nanos::from_micros(1) - Nanos(1));
    }

    #[test]
    fn tail_outlier_shows_in_p999_and_max_only() {
        let mut h = LatencyHistogram::new();
        for _ in 0..9_990 {
            h.record(Nanos::from_micros(20));
        }
        for _ in 0..10 {
            h.record(Nanos::from_millis(15));
        }
        let s = h.summary();
        // Reported as the bucket's upper edge: [20 us, 21 us) -> 21 us.
        assert_eq!(s.p50, Nanos::from_micros(21));
        assert_eq!(s.p99, Nanos::from_micros(21));
        assert!(s.p999 <= Nanos::from_micros(21));
        assert_eq!(s.max, Nanos::from_millis(15));
        // One more outlier moves p99.9 into the 15 ms bucket (100 us wide).
        for _ in 0..2 {
            h.record(Nanos::from_millis(15));
        }
        let p = h.percentile(0.999);
        assert!(
            p >= Nanos::from_millis(15) && p <= Nanos::from_millis(15),
            "{p}"
        );
    }

    #[test]
    fn percentile_error_is_bounded_by_bucket_width() {
        let mut h = LatencyHistogram::new();
        let v = Nanos(3_456_789); // in the 10 us tier
        h.record(v);
        h.record(Nanos(5_000_000));
        let p = h.percentile(0.5);
        assert!(p >= v && p.0 - v.0 < 10_000, "{p}");
    }

    #[test]
    fn a_dump_of_the_nonzero_buckets_rebuilds_the_histogram() {
        let mut h = LatencyHistogram::new();
        for v in [3_456u64, 3_999, 17_000, 2_500_000, 2_000_000_000] {
            h.record(Nanos(v));
        }
        h.record_many(Nanos(40_000), 7);
        let buckets: Vec<_> = h.nonzero_buckets().collect();
        assert_eq!(buckets.len(), 5);
        assert_eq!(buckets[0], (3, 2));
        let back = LatencyHistogram::from_parts(buckets, h.sum(), h.min(), h.max()).unwrap();
        assert_eq!(back.summary(), h.summary());
        assert!(back.nonzero_buckets().eq(h.nonzero_buckets()));
        let empty = LatencyHistogram::new();
        let e = LatencyHistogram::from_parts(empty.nonzero_buckets(), 0, Nanos(0), Nanos(0));
        assert_eq!(e.unwrap().count(), 0);
        assert_eq!(
            LatencyHistogram::bucket_bounds(1000),
            Some((Nanos(1_000_000), Nanos(1_010_000)))
        );
        assert_eq!(LatencyHistogram::bucket_bounds(BUCKETS), None);
    }

    #[test]
    fn a_dump_no_histogram_could_make_is_refused() {
        let f = |b: &[(usize, u64)], sum, min, max| {
            LatencyHistogram::from_parts(b.iter().copied(), sum, min, max)
        };
        assert_eq!(
            f(&[(BUCKETS, 1)], 0, Nanos(0), Nanos(0)).unwrap_err(),
            HistogramPartsError::Index(BUCKETS)
        );
        assert_eq!(
            f(&[(1, u64::MAX), (2, 1)], 0, Nanos(1_000), Nanos(2_000)).unwrap_err(),
            HistogramPartsError::Overflow
        );
        // Extremes outside their buckets, a sum that is not count x [min, max].
        assert!(f(&[(3, 1)], 3_500, Nanos(5_000), Nanos(5_000)).is_err());
        assert!(f(&[(3, 2)], 100, Nanos(3_000), Nanos(3_999)).is_err());
        assert!(f(&[], 5, Nanos(0), Nanos(0)).is_err());
        assert!(f(&[(3, 2)], 7_000, Nanos(3_000), Nanos(3_999)).is_ok());
    }

    #[test]
    fn overflow_and_merge() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        a.record(Nanos::from_secs(2));
        b.record(Nanos::from_micros(3));
        a.merge(&b);
        assert_eq!(a.count(), 2);
        assert_eq!(a.overflow(), 1);
        assert_eq!(a.min(), Nanos::from_micros(3));
        assert_eq!(a.max(), Nanos::from_secs(2));
        a.clear();
        assert_eq!(a.count(), 0);
    }
}
