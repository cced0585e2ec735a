//! Live speed estimate of one server: exponential moving averages of the decode rate
//! (tokens/s) and of the time to first token. The budget allocator reads it.

use parking_lot::Mutex;
use serde::Serialize;
use std::sync::Arc;
use std::time::Duration;

/// A snapshot of the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedSnapshot {
    /// Decode rate in tokens per second (the prior until the first measurement).
    pub tokens_per_s: f64,
    /// Time to first token in seconds (the prior until the first measurement).
    pub ttft_s: f64,
    /// How many measured thoughts went into the estimate.
    pub samples: u64,
}

#[derive(Debug)]
struct Inner {
    snap: SpeedSnapshot,
    weight: f64,
}

/// Moving-average speed estimator; cheap to clone, shared between threads.
#[derive(Debug, Clone)]
pub struct SpeedEstimator {
    inner: Arc<Mutex<Inner>>,
}

impl SpeedEstimator {
    /// `prior_tps` / `prior_ttft` are used until measurements arrive; `weight` (0, 1] is
    /// the weight of a new sample in the moving average.
    pub fn new(prior_tps: f64, prior_ttft: Duration, weight: f64) -> Self {
        Self {
            inner: Arc::new(Mutex::new(Inner {
                snap: SpeedSnapshot {
                    tokens_per_s: prior_tps,
                    ttft_s: prior_ttft.as_secs_f64(),
                    samples: 0,
                },
                weight: weight.clamp(1e-3, 1.0),
            })),
        }
    }

    /// Current estimate.
    pub fn snapshot(&self) -> SpeedSnapshot {
        self.inner.lock().snap
    }

    /// Adds one measurement: `tokens` decoded in `decode` (first token to last token),
    /// and the request's time to first token. Measurements with fewer than 2 tokens do
    /// not update the rate.
    pub fn record(&self, tokens: u32, decode: Duration, ttft: Option<Duration>) {
        let mut g = self.inner.lock();
        let w = g.weight;
        let first = g.snap.samples == 0;
        if tokens >= 2 && decode > Duration::ZERO {
            // tokens - 1 intervals between first and last token
            let rate = f64::from(tokens - 1) / decode.as_secs_f64();
            g.snap.tokens_per_s = if first {
                rate
            } else {
                (1.0 - w) * g.snap.tokens_per_s + w * rate
            };
        }
        if let Some(t) = ttft {
            let t = t.as_secs_f64();
            g.snap.ttft_s = if first {
                t
            } else {
                (1.0 - w) * g.snap.ttft_s + w * t
            };
        }
        g.snap.samples += 1;
    }
}

impl Default for SpeedEstimator {
    /// The paper's fixed 150 tokens/s as the prior, 0.2 s TTFT, weight 0.3.
    fn default() -> Self {
        Self::new(150.0, Duration::from_millis(200), 0.3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prior_then_moving_average() {
        let s = SpeedEstimator::new(150.0, Duration::from_millis(200), 0.5);
        assert_eq!(s.snapshot().tokens_per_s, 150.0);
        s.record(
            101,
            Duration::from_secs(1),
            Some(Duration::from_millis(100)),
        );
        let a = s.snapshot();
        assert!((a.tokens_per_s - 100.0).abs() < 1e-9);
        assert!((a.ttft_s - 0.1).abs() < 1e-9);
        s.record(51, Duration::from_secs(1), None);
        assert!((s.snapshot().tokens_per_s - 75.0).abs() < 1e-9);
        s.record(1, Duration::from_secs(1), None);
        assert!((s.snapshot().tokens_per_s - 75.0).abs() < 1e-9);
        assert_eq!(s.snapshot().samples, 3);
    }
}
