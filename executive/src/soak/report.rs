//! The soak's figures, computed from what the run collected: pooled histograms and
//! their ratios, trace records written against expected, the window schedule, RSS growth
//! after warm-up. Pure functions, so each is tested on hand-made input.

use std::collections::BTreeMap;
use std::time::Duration;

use pace_drivers::histogram::LatencyHistogram;
use serde::Serialize;

use crate::run::HistogramDump;

/// What one window measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowKind {
    /// Goals back to back on the supervisor.
    Episodes,
    /// cyclictest at the execution thread's priority, interval and core; the supervisor
    /// idle.
    Cyclictest,
}

/// Why the windows cannot be laid out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// A window that is not a whole number of seconds (cyclictest's `-D` resolution), at
    /// least one.
    #[error(
        "--window must be a whole number of seconds, at least 1 (cyclictest runs whole seconds), not {0:?}"
    )]
    Window(Duration),
    /// Not even one pair of windows fits.
    #[error(
        "--duration {duration:?} holds no pair of {window:?} windows (episodes, then cyclictest)"
    )]
    TooShort {
        /// The duration.
        duration: Duration,
        /// The window.
        window: Duration,
    },
}

/// The windows of a soak: as many (episodes, cyclictest) pairs of `window` as fit in
/// `duration`, alternating, so both sides get the same time under the same load.
pub fn schedule(duration: Duration, window: Duration) -> Result<Vec<WindowKind>, ScheduleError> {
    // cyclictest's -D takes whole seconds: a fractional window would not be equal.
    if window < Duration::from_secs(1) || window.subsec_nanos() != 0 {
        return Err(ScheduleError::Window(window));
    }
    let pairs = duration.as_nanos() / (2 * window.as_nanos());
    if pairs == 0 {
        return Err(ScheduleError::TooShort { duration, window });
    }
    Ok((0..pairs)
        .flat_map(|_| [WindowKind::Episodes, WindowKind::Cyclictest])
        .collect())
}

/// Latency figures of a pooled histogram, microseconds.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Figures {
    /// Samples.
    pub count: u64,
    /// Smallest.
    pub min_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// Median (bucket upper edge, as every percentile).
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
}

impl Figures {
    /// The figures of `h`.
    pub fn of(h: &LatencyHistogram) -> Self {
        let s = h.summary();
        Figures {
            count: s.count,
            min_us: s.min.as_micros_f64(),
            mean_us: s.mean.as_micros_f64(),
            p50_us: s.p50.as_micros_f64(),
            p90_us: s.p90.as_micros_f64(),
            p99_us: s.p99.as_micros_f64(),
            p999_us: s.p999.as_micros_f64(),
            max_us: s.max.as_micros_f64(),
        }
    }
}

/// pace's figure over cyclictest's: `None` when either side has no samples (a ratio
/// against nothing is not 0 nor infinite, it is missing).
pub fn ratio(pace: f64, peer: f64, samples: (u64, u64)) -> Option<f64> {
    (samples.0 > 0 && samples.1 > 0 && peer > 0.0).then(|| pace / peer)
}

/// The ratios of the report (pace / cyclictest at each percentile).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Ratios {
    /// Medians.
    pub p50: Option<f64>,
    /// 90th percentiles.
    pub p90: Option<f64>,
    /// 99th percentiles.
    pub p99: Option<f64>,
    /// 99.9th percentiles.
    pub p999: Option<f64>,
    /// Maxima.
    pub max: Option<f64>,
}

impl Ratios {
    /// The ratios of `pace` over `peer`.
    pub fn of(pace: &Figures, peer: &Figures) -> Self {
        let n = (pace.count, peer.count);
        Ratios {
            p50: ratio(pace.p50_us, peer.p50_us, n),
            p90: ratio(pace.p90_us, peer.p90_us, n),
            p99: ratio(pace.p99_us, peer.p99_us, n),
            p999: ratio(pace.p999_us, peer.p999_us, n),
            max: ratio(pace.max_us, peer.max_us, n),
        }
    }
}

/// Pools every dump into one histogram (all samples, not per-episode percentiles);
/// returns how many dumps did not rebuild (skipped, and reported).
pub fn pool<'a>(dumps: impl IntoIterator<Item = &'a HistogramDump>) -> (LatencyHistogram, u32) {
    let mut h = LatencyHistogram::new();
    let mut bad = 0;
    for d in dumps {
        match d.histogram() {
            Ok(x) => h.merge(&x),
            Err(_) => bad += 1,
        }
    }
    (h, bad)
}

/// What one episode's trace holds, against what its summary says it should.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TraceCheck {
    /// `step` records.
    pub step_records: u64,
    /// The `summary` record (the last of its kind), if any.
    pub summary: Option<serde_json::Value>,
    /// Samples the recorder reported lost (`lost` records).
    pub lost_samples: u64,
    /// Lines that are not JSON objects with a `kind` (a torn last line included).
    pub bad_lines: u64,
    /// Step records with a gap cause, by cause.
    pub gap_causes: BTreeMap<String, u64>,
    /// `dispatch` records whose job had no valid `proposal` before them (the safe-state
    /// rule: must be 0).
    pub unvalidated_dispatches: u64,
    /// `server_error` records: (`t_s`, detail).
    pub server_errors_at: Vec<(f64, String)>,
    /// `gap` records caused by a waiting server (`prefill`, `server_stall`): `ready_s`.
    pub stall_gaps_at: Vec<f64>,
    /// Valid `proposal` records: `t_s`.
    pub valid_at: Vec<f64>,
    /// `actuator_lost` records: `t_s`.
    pub actuator_lost_at: Vec<f64>,
    /// `dispatch` records between an `actuator_lost` and the next `actuator_resumed`
    /// (the safe-state rule while the actuator is away: must be 0).
    pub dispatches_while_lost: u64,
    /// `dispatch` records: `t_s`.
    pub dispatched_at: Vec<f64>,
}

impl TraceCheck {
    /// Reads a JSONL trace (`executive/TRACE.md`).
    pub fn of(text: &str) -> Self {
        let mut c = TraceCheck::default();
        let mut valid_jobs = std::collections::BTreeSet::new();
        let mut lost = false;
        let t = |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(0.0);
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
                c.bad_lines += 1;
                continue;
            };
            let job = v.get("job").and_then(|j| j.as_u64());
            match v.get("kind").and_then(|k| k.as_str()) {
                Some("proposal") => {
                    valid_jobs.insert(job);
                    c.valid_at.push(t(&v, "t_s"));
                }
                Some("dispatch") => {
                    if !valid_jobs.contains(&job) {
                        c.unvalidated_dispatches += 1;
                    }
                    c.dispatches_while_lost += u64::from(lost);
                    c.dispatched_at.push(t(&v, "t_s"));
                }
                Some("actuator_lost") => {
                    lost = true;
                    c.actuator_lost_at.push(t(&v, "t_s"));
                }
                Some("actuator_resumed") => lost = false,
                Some("server_error") => {
                    let detail = v.get("detail").and_then(|d| d.as_str()).unwrap_or("");
                    c.server_errors_at.push((t(&v, "t_s"), detail.to_owned()));
                }
                Some("gap") => {
                    if matches!(
                        v.get("cause").and_then(|x| x.as_str()),
                        Some("prefill" | "server_stall")
                    ) {
                        c.stall_gaps_at.push(t(&v, "ready_s"));
                    }
                }
                Some("step") => {
                    c.step_records += 1;
                    if let Some(cause) = v.get("gap_cause").and_then(|g| g.as_str()) {
                        *c.gap_causes.entry(cause.to_owned()).or_default() += 1;
                    }
                }
                Some("summary") => c.summary = Some(v),
                Some("lost") => {
                    c.lost_samples += v.get("count").and_then(|n| n.as_u64()).unwrap_or(1);
                }
                Some(_) => {}
                None => c.bad_lines += 1,
            }
        }
        c
    }

    /// Records the trace should hold: one step record per step of the episode (`steps`,
    /// from the result, since the trace's own summary may be what is missing) and the
    /// summary record.
    pub fn expected(steps: u64) -> u64 {
        steps + 1
    }

    /// Records it holds of those.
    pub fn written(&self) -> u64 {
        self.step_records + u64::from(self.summary.is_some())
    }

    /// Expected records that are not there (never negative: extra records are not
    /// losses, and are a different bug the trace tests catch).
    pub fn lost(&self, steps: u64) -> u64 {
        Self::expected(steps).saturating_sub(self.written())
    }
}

/// The RSS samples after warm-up: the first 20 % of the run or its first minute,
/// whichever is shorter. Returns (warm-up seconds, slope in KiB per minute of the samples
/// after it; `None` with fewer than two).
pub fn rss_slope(samples: &[(f64, f64)], run_s: f64) -> (f64, Option<f64>) {
    let warmup = (0.2 * run_s).min(60.0);
    let after: Vec<(f64, f64)> = samples.iter().copied().filter(|s| s.0 >= warmup).collect();
    (warmup, pace_drivers::peer::slope_per_minute(&after))
}

/// The three load averages of `/proc/loadavg`, if readable.
pub fn load_average() -> Option<[f64; 3]> {
    let t = std::fs::read_to_string("/proc/loadavg").ok()?;
    let v: Vec<f64> = t
        .split_whitespace()
        .take(3)
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    Some([*v.first()?, *v.get(1)?, *v.get(2)?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_drivers::time::Nanos;

    #[test]
    fn windows_alternate_in_equal_pairs_within_the_duration() {
        use WindowKind::{Cyclictest as C, Episodes as E};
        let w = Duration::from_secs(5);
        assert_eq!(schedule(Duration::from_secs(20), w).unwrap(), [E, C, E, C]);
        // A remainder shorter than a pair is not run (it would not be equal).
        assert_eq!(schedule(Duration::from_secs(29), w).unwrap().len(), 4);
        assert_eq!(
            schedule(Duration::from_secs(9), w),
            Err(ScheduleError::TooShort {
                duration: Duration::from_secs(9),
                window: w
            })
        );
        for w in [Duration::from_millis(500), Duration::from_millis(2500)] {
            assert_eq!(
                schedule(Duration::from_secs(90), w),
                Err(ScheduleError::Window(w))
            );
        }
    }

    #[test]
    fn pooling_keeps_every_sample_not_the_episode_medians() {
        // Two episodes: one quiet, one with a long tail. The pooled p99 sits in the tail's
        // bucket; the median of the two p99s would not.
        let mut quiet = LatencyHistogram::new();
        let mut tail = LatencyHistogram::new();
        for _ in 0..990 {
            quiet.record(Nanos::from_micros(10));
            tail.record(Nanos::from_micros(10));
        }
        for _ in 0..10 {
            quiet.record(Nanos::from_micros(11));
        }
        for _ in 0..10 {
            tail.record(Nanos::from_millis(5));
        }
        let dumps = [HistogramDump::of(&quiet), HistogramDump::of(&tail)];
        let (h, bad) = pool(&dumps);
        assert_eq!(bad, 0);
        assert_eq!(h.count(), 2000);
        assert_eq!(h.percentile(0.999), Nanos::from_millis(5));
        assert_eq!(h.max(), Nanos::from_millis(5));
        // A dump that does not rebuild is skipped and counted.
        let broken = HistogramDump {
            count: 3,
            ..HistogramDump::default()
        };
        let (h, bad) = pool([&dumps[0], &broken]);
        assert_eq!((h.count(), bad), (1000, 1));
    }

    #[test]
    fn ratios_are_missing_without_samples_on_either_side() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        a.record(Nanos::from_micros(30));
        b.record(Nanos::from_micros(10));
        let r = Ratios::of(&Figures::of(&a), &Figures::of(&b));
        // One sample each: every percentile is clamped to the exact sample.
        assert!((r.p99.unwrap() - 3.0).abs() < 1e-9, "{r:?}");
        assert!((r.max.unwrap() - 3.0).abs() < 1e-9);
        let none = Ratios::of(&Figures::of(&a), &Figures::default());
        assert_eq!(none, Ratios::default());
        assert_eq!(ratio(1.0, 0.0, (1, 1)), None);
    }

    #[test]
    fn lost_records_are_the_expected_ones_missing() {
        let full = concat!(
            "{\"kind\":\"grant\",\"t_s\":0}\n",
            "{\"kind\":\"step\",\"step\":0,\"gap_cause\":null}\n",
            "{\"kind\":\"step\",\"step\":1,\"gap_cause\":\"prefill\"}\n",
            "{\"kind\":\"step\",\"step\":2,\"gap_cause\":\"prefill\"}\n",
            "{\"kind\":\"summary\",\"steps\":3}\n",
        );
        let c = TraceCheck::of(full);
        assert_eq!((c.step_records, c.written(), c.lost(3)), (3, 4, 0));
        assert_eq!(c.gap_causes.get("prefill"), Some(&2));
        assert_eq!(c.bad_lines, 0);
        // A missing step and a torn summary line: two records lost.
        let torn = full
            .replace(
                "{\"kind\":\"step\",\"step\":1,\"gap_cause\":\"prefill\"}\n",
                "",
            )
            .replace("{\"kind\":\"summary\",\"steps\":3}\n", "{\"kind\":\"summ");
        let c = TraceCheck::of(&torn);
        assert_eq!((c.written(), c.lost(3), c.bad_lines), (2, 2, 1));
        let c = TraceCheck::of("{\"kind\":\"lost\",\"count\":4}\n");
        assert_eq!((c.lost_samples, c.lost(0)), (4, 1));
        // More records than steps is not a negative loss.
        assert_eq!(TraceCheck::of(full).lost(1), 0);
    }

    #[test]
    fn the_safe_state_rule_and_the_fault_evidence_are_read_from_the_trace() {
        let t = concat!(
            "{\"kind\":\"server_error\",\"job\":1,\"t_s\":0.5,\"detail\":\"HTTP 500\"}\n",
            "{\"kind\":\"proposal\",\"job\":2,\"t_s\":1.5}\n",
            "{\"kind\":\"dispatch\",\"job\":2,\"t_s\":1.6}\n",
            "{\"kind\":\"gap\",\"job\":3,\"cause\":\"prefill\",\"ready_s\":2.5}\n",
            "{\"kind\":\"gap\",\"job\":3,\"cause\":\"misprediction\",\"ready_s\":2.6}\n",
            "{\"kind\":\"rejected\",\"job\":3,\"t_s\":2.7}\n",
            "{\"kind\":\"dispatch\",\"job\":3,\"t_s\":2.8}\n",
        );
        let c = TraceCheck::of(t);
        assert_eq!(c.server_errors_at, vec![(0.5, "HTTP 500".to_owned())]);
        assert_eq!(c.valid_at, vec![1.5]);
        assert_eq!(c.stall_gaps_at, vec![2.5]);
        // Job 3 was dispatched on a rejected answer: a breach of the rule.
        assert_eq!(c.unvalidated_dispatches, 1);
    }

    #[test]
    fn the_rss_slope_leaves_out_the_warm_up() {
        // Growth in the first 20 s (warm-up of a 100 s run), flat after.
        let s: Vec<(f64, f64)> = (0..100)
            .map(|t| {
                (
                    t as f64,
                    if t < 20 {
                        1000.0 + 50.0 * t as f64
                    } else {
                        2000.0
                    },
                )
            })
            .collect();
        let (warm, slope) = rss_slope(&s, 100.0);
        assert_eq!(warm, 20.0);
        assert!(slope.unwrap().abs() < 1e-9);
        // A long run warms up for one minute only.
        assert_eq!(rss_slope(&s, 3600.0).0, 60.0);
        assert_eq!(rss_slope(&s[..1], 100.0).1, None);
    }
}
