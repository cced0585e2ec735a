//! Live speed estimate of one server: exponential moving averages of the decode rate
//! (tokens/s) and of the time to first token, and the per-request overhead the budget
//! must leave room for: a high percentile of the recent waits for a first token (prefill
//! included), or the server's own prefill time when it reports one and it is longer. The
//! budget allocator reads it.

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
    /// The per-request overhead in seconds: the 90th percentile of the last
    /// [`RECENT_WAITS`] waits for a first token (of a thought or of an answer request; a
    /// thought cut before its first token counts with the time it waited), or the
    /// server-reported prefill time of the latest request if that is longer. The prior
    /// TTFT until a wait is recorded.
    pub overhead_s: f64,
    /// Waits recorded for [`SpeedSnapshot::overhead_s`].
    pub waits: u64,
}

/// How many recent first-token waits the overhead percentile looks at.
pub const RECENT_WAITS: usize = 16;

#[derive(Debug)]
struct Inner {
    snap: SpeedSnapshot,
    weight: f64,
    waits: [f64; RECENT_WAITS],
    next_wait: usize,
    prefill_s: f64,
}

impl Inner {
    fn update_overhead(&mut self) {
        let n = (self.snap.waits as usize).min(RECENT_WAITS);
        if n == 0 {
            return;
        }
        let mut w = self.waits;
        let w = &mut w[..n];
        w.sort_by(f64::total_cmp);
        // Nearest rank: with fewer than 10 waits this is the largest.
        let rank = ((0.9 * n as f64).ceil() as usize).clamp(1, n);
        self.snap.overhead_s = w[rank - 1].max(self.prefill_s);
    }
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
                    overhead_s: prior_ttft.as_secs_f64(),
                    waits: 0,
                },
                weight: weight.clamp(1e-3, 1.0),
                waits: [0.0; RECENT_WAITS],
                next_wait: 0,
                prefill_s: 0.0,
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

    /// Adds one wait for a first token: request sent to the first token of a thought or of
    /// an answer request, or, for a thought cut before any token came, the time it waited.
    pub fn record_first_token_wait(&self, wait: Duration) {
        let mut g = self.inner.lock();
        let i = g.next_wait;
        g.waits[i] = wait.as_secs_f64();
        g.next_wait = (i + 1) % RECENT_WAITS;
        g.snap.waits += 1;
        g.update_overhead();
    }

    /// The server's own measure of the latest request's prefill (llama.cpp `timings.
    /// prompt_ms`: the uncached prompt tokens over its prefill rate).
    pub fn record_server_prefill(&self, prefill: Duration) {
        let mut g = self.inner.lock();
        g.prefill_s = prefill.as_secs_f64();
        g.update_overhead();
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

    #[test]
    fn overhead_is_a_high_percentile_of_recent_first_token_waits() {
        let s = SpeedEstimator::new(150.0, Duration::from_millis(200), 0.5);
        assert_eq!(s.snapshot().overhead_s, 0.2, "the prior before any wait");
        s.record_first_token_wait(Duration::from_millis(50));
        assert_eq!(s.snapshot().overhead_s, 0.05);
        // One slow prefill among few waits: the estimate is the slowest.
        s.record_first_token_wait(Duration::from_secs(11));
        assert_eq!(s.snapshot().overhead_s, 11.0);
        // Twenty fast waits push it out of the window of 16.
        for _ in 0..20 {
            s.record_first_token_wait(Duration::from_millis(40));
        }
        assert_eq!(s.snapshot().overhead_s, 0.04);
        assert_eq!(s.snapshot().waits, 22);
        // 15 waits of 40 ms and one of 1 s: p90 of 16 is the 15th smallest (40 ms).
        s.record_first_token_wait(Duration::from_secs(1));
        assert_eq!(s.snapshot().overhead_s, 0.04);
        // Two slow ones: the 15th smallest is now slow.
        s.record_first_token_wait(Duration::from_secs(2));
        assert_eq!(s.snapshot().overhead_s, 1.0);
        // A longer server-reported prefill wins.
        s.record_server_prefill(Duration::from_secs(3));
        assert_eq!(s.snapshot().overhead_s, 3.0);
    }
}
