//! The action time model (DESIGN.md section 4), duration noise and fault injection.

use crate::api::{ActionCategory, Step};
use crate::time::Nanos;

/// Nominal durations per category, all multiplied by `time_scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeModel {
    /// `move`: 3.0 s.
    pub move_: Nanos,
    /// `pick` / `place` / `stack` / `unstack`: 4.0 s.
    pub manipulate: Nanos,
    /// `cut` / `cook` / `fry` / `boil`: 5.0 s.
    pub process: Nanos,
    /// `fill`: 6.0 s.
    pub fill: Nanos,
    /// `wait` / no-op: configurable, 1.0 s by default.
    pub noop: Nanos,
    /// Factor applied to every duration (0.01 runs 100x faster with the same shape).
    pub time_scale: f64,
}

impl Default for TimeModel {
    fn default() -> Self {
        TimeModel {
            move_: Nanos::from_millis(3_000),
            manipulate: Nanos::from_millis(4_000),
            process: Nanos::from_millis(5_000),
            fill: Nanos::from_millis(6_000),
            noop: Nanos::from_millis(1_000),
            time_scale: 1.0,
        }
    }
}

impl TimeModel {
    /// The paper's model scaled by `time_scale`.
    pub fn scaled(time_scale: f64) -> Self {
        TimeModel {
            time_scale,
            ..TimeModel::default()
        }
    }

    /// The unscaled (nominal) duration of a category.
    pub fn nominal(&self, category: ActionCategory) -> Nanos {
        match category {
            ActionCategory::Move => self.move_,
            ActionCategory::Manipulate => self.manipulate,
            ActionCategory::Process => self.process,
            ActionCategory::Fill => self.fill,
            ActionCategory::Noop => self.noop,
        }
    }

    /// The scaled duration of a category: what the timeline actually waits.
    pub fn duration(&self, category: ActionCategory) -> Nanos {
        self.nominal(category).scale(self.time_scale)
    }
}

/// SplitMix64: a small, seeded, allocation-free generator (deterministic per seed).
#[derive(Debug, Clone)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator from `seed`.
    pub const fn new(seed: u64) -> Self {
        SplitMix64 { state: seed }
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box-Muller).
    pub fn next_gaussian(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }
}

/// Multiplicative Gaussian duration noise: `d * max(min_factor, 1 + sigma * N(0,1))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DurationNoise {
    /// Relative standard deviation (0.05 = 5 %). Zero disables noise.
    pub sigma: f64,
    /// Lower clamp on the factor, so a duration never goes to zero or negative.
    pub min_factor: f64,
}

impl Default for DurationNoise {
    fn default() -> Self {
        DurationNoise {
            sigma: 0.0,
            min_factor: 0.1,
        }
    }
}

/// Most steps that can be listed for deterministic failure.
pub const MAX_FAIL_STEPS: usize = 32;

/// Fault injection: which actions fail (a failed action takes its time and leaves the
/// world unchanged).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultPlan {
    /// Probability that any action fails (drawn from the seeded generator).
    pub fail_probability: f64,
    /// Steps that always fail.
    pub fail_steps: heapless::Vec<Step, MAX_FAIL_STEPS>,
}

impl Default for FaultPlan {
    fn default() -> Self {
        FaultPlan {
            fail_probability: 0.0,
            fail_steps: heapless::Vec::new(),
        }
    }
}

impl FaultPlan {
    /// Fails exactly the listed steps; errors if more than [`MAX_FAIL_STEPS`] are given.
    pub fn fail_steps(steps: &[Step]) -> Result<Self, TooManyFailSteps> {
        let mut v = heapless::Vec::new();
        v.extend_from_slice(steps).map_err(|_| TooManyFailSteps)?;
        Ok(FaultPlan {
            fail_probability: 0.0,
            fail_steps: v,
        })
    }
}

/// More fail steps than [`MAX_FAIL_STEPS`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("at most {MAX_FAIL_STEPS} fail steps can be listed")]
pub struct TooManyFailSteps;

/// Everything that shapes the simulated timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct TimelineConfig {
    /// Durations.
    pub model: TimeModel,
    /// Duration noise.
    pub noise: DurationNoise,
    /// Fault injection.
    pub faults: FaultPlan,
    /// Seed for noise and probabilistic faults.
    pub seed: u64,
}

impl Default for TimelineConfig {
    fn default() -> Self {
        TimelineConfig {
            model: TimeModel::default(),
            noise: DurationNoise::default(),
            faults: FaultPlan::default(),
            seed: 42,
        }
    }
}

/// The timeline's random decisions: noisy durations and injected failures.
#[derive(Debug, Clone)]
pub struct Timeline {
    cfg: TimelineConfig,
    rng: SplitMix64,
}

impl Timeline {
    /// A timeline from its configuration.
    pub fn new(cfg: TimelineConfig) -> Self {
        let rng = SplitMix64::new(cfg.seed);
        Timeline { cfg, rng }
    }

    /// The configuration.
    pub fn config(&self) -> &TimelineConfig {
        &self.cfg
    }

    /// The duration of the next action of `category` (scaled, with noise).
    pub fn draw_duration(&mut self, category: ActionCategory) -> Nanos {
        let d = self.cfg.model.duration(category);
        if self.cfg.noise.sigma > 0.0 {
            let f = (1.0 + self.cfg.noise.sigma * self.rng.next_gaussian())
                .max(self.cfg.noise.min_factor);
            d.scale(f)
        } else {
            d
        }
    }

    /// Whether the action of `step` fails.
    pub fn draw_failure(&mut self, step: Step) -> bool {
        if self.cfg.faults.fail_steps.contains(&step) {
            return true;
        }
        let p = self.cfg.faults.fail_probability;
        p > 0.0 && self.rng.next_f64() < p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_durations_and_scale() {
        let m = TimeModel::default();
        assert_eq!(m.duration(ActionCategory::Move), Nanos::from_secs(3));
        assert_eq!(m.duration(ActionCategory::Manipulate), Nanos::from_secs(4));
        assert_eq!(m.duration(ActionCategory::Process), Nanos::from_secs(5));
        assert_eq!(m.duration(ActionCategory::Fill), Nanos::from_secs(6));
        let fast = TimeModel::scaled(0.01);
        assert_eq!(fast.duration(ActionCategory::Fill), Nanos::from_millis(60));
        assert_eq!(fast.nominal(ActionCategory::Fill), Nanos::from_secs(6));
    }

    #[test]
    fn noise_is_seeded_and_bounded_below() {
        let cfg = TimelineConfig {
            noise: DurationNoise {
                sigma: 0.2,
                min_factor: 0.5,
            },
            seed: 7,
            ..TimelineConfig::default()
        };
        let mut a = Timeline::new(cfg.clone());
        let mut b = Timeline::new(cfg);
        let mut distinct = std::collections::HashSet::new();
        let mut sum = 0.0;
        for _ in 0..2000 {
            let da = a.draw_duration(ActionCategory::Move);
            assert_eq!(da, b.draw_duration(ActionCategory::Move));
            assert!(da >= Nanos::from_millis(1500));
            distinct.insert(da);
            sum += da.as_secs_f64();
        }
        assert!(distinct.len() > 1000);
        let mean = sum / 2000.0;
        assert!((mean - 3.0).abs() < 0.1, "mean {mean}");
    }

    #[test]
    fn listed_steps_fail_and_probability_is_respected() {
        let mut t = Timeline::new(TimelineConfig {
            faults: FaultPlan::fail_steps(&[2, 5]).unwrap(),
            ..TimelineConfig::default()
        });
        let fails: Vec<Step> = (0..8).filter(|s| t.draw_failure(*s)).collect();
        assert_eq!(fails, vec![2, 5]);

        let mut t = Timeline::new(TimelineConfig {
            faults: FaultPlan {
                fail_probability: 0.25,
                ..FaultPlan::default()
            },
            ..TimelineConfig::default()
        });
        let n = (0..10_000).filter(|s| t.draw_failure(*s)).count();
        assert!((2_200..2_800).contains(&n), "{n}");
        assert!(FaultPlan::fail_steps(&[0; 33]).is_err());
    }
}
