//! Named parameter sets of the synthetic model.
//!
//! - `paper`: fitted to the PACE paper's published tables by `pace eval calibrate`
//!   (the default of `pace eval`; method, residuals and values in `SYNTHETIC.md`);
//! - `demo`: a stronger simulated reasoner, under which the quick start's default
//!   episode usually reaches its goal (the default of `pace run`).
//!
//! A profile's success rates are a property of the simulation, never a finding about a
//! language model; every summary names the profile it ran with.

use super::SyntheticConfig;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The model parameters a profile fixes (the rest of [`SyntheticConfig`] is the server's:
/// address, seed, faults, field names), in nominal units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelParams {
    /// The profile's name (`paper`, `demo`, or `custom` after an override).
    pub profile: String,
    /// Decode rate, tokens per nominal second.
    pub tokens_per_s: f64,
    /// Fixed part of the time to first token, nominal s.
    pub ttft_base_s: f64,
    /// Prefill rate of uncached prompt tokens, tokens per nominal second.
    pub prefill_tokens_per_s: f64,
    /// Median of the wanted thinking length, tokens.
    pub think_median_tokens: f64,
    /// Log-standard deviation of the wanted thinking length.
    pub think_sigma: f64,
    /// Soft-budget compliance c.
    pub soft_compliance: f64,
    /// Log-standard deviation of the compliance noise.
    pub soft_noise_sigma: f64,
    /// Probability of the right action with no thinking.
    pub p_floor: f64,
    /// Probability of the right action with unlimited thinking.
    pub p_ceil: f64,
    /// Thinking tokens for (1 - 1/e) of the way from `p_floor` to `p_ceil`.
    pub tau_tokens: f64,
    /// Log-standard deviation of a state's own tau (`None`: 0, every state alike).
    /// Absent from older stores' identities, which had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub difficulty_sigma: Option<f64>,
    /// Scale of the decline of p(t) with long thoughts, tokens (`None`: no decline).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overthink_tokens: Option<f64>,
    /// Probability of the right action of a request that does not think (`None`: as
    /// `p_floor`).
    pub p_direct: Option<f64>,
    /// Probability that one line of an open-loop plan is right (`None`: the answer's
    /// own probability). Absent from older stores' identities, which had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_line_p: Option<f64>,
    /// Median length of a visible thought (ReAct's `Thought:` before its action), tokens
    /// (`None`: the server's default, 40).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thought_median_tokens: Option<f64>,
    /// Share of wrong answers that are invalid strings (in a state of median hardness).
    pub invalid_share: f64,
    /// Rise of the invalid share's log-odds per unit of a state's hardness (`None`: 0,
    /// the same share everywhere). Absent from older stores' identities, which had none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub invalid_hardness: Option<f64>,
    /// How long every thought is when not the model's own wish (`None`: its wish after
    /// the soft budget). An analysis tool (`pace eval calibrate --only bound`), never part
    /// of a fitted profile.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thinking_rule: Option<super::ThinkingRule>,
}

const DEMO_P_FLOOR: f64 = 0.7;
const DEMO_P_CEIL: f64 = 0.995;
const DEMO_TAU_TOKENS: f64 = 250.0;

/// A named profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// Fitted to the paper's tables (`pace eval calibrate`).
    Paper,
    /// A stronger simulated reasoner for demonstrations (`pace run`).
    Demo,
}

impl Profile {
    /// Every profile, for help texts and errors.
    pub const ALL: [Profile; 2] = [Profile::Paper, Profile::Demo];

    /// `paper` or `demo`.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Paper => "paper",
            Profile::Demo => "demo",
        }
    }

    /// Parses a profile name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// One line saying what the profile is, for summaries.
    pub fn describe(self) -> &'static str {
        match self {
            Profile::Paper => {
                "synthetic model fitted to the PACE paper's tables (simulated success rates)"
            }
            Profile::Demo => {
                "synthetic model, a stronger simulated reasoner for demonstrations (simulated success rates)"
            }
        }
    }

    /// The profile's parameters.
    pub fn params(self) -> ModelParams {
        let defaults = ModelParams::from_config("demo", &SyntheticConfig::default());
        match self {
            // A stronger reasoner than the paper's Qwen3-8B fit: right more often with no
            // thinking (p_floor), nearly always with enough of it (p_ceil), and sooner
            // (tau), so the 10-step quick-start task usually reaches its goal within
            // Robotouille's step limit of 15. Timing as in `SyntheticConfig::default()`.
            Profile::Demo => ModelParams {
                p_floor: DEMO_P_FLOOR,
                p_ceil: DEMO_P_CEIL,
                tau_tokens: DEMO_TAU_TOKENS,
                ..defaults
            },
            // Time: `pace eval calibrate` on 2026-12-17 (SYNTHETIC.md, "Calibration"; the
            // run's report: bench/results/calibration_2026-12-17.md). Success curve with
            // hard states and overthinking: `--only success` on 2026-12-23
            // (bench/results/calibration_success_2026-12-23/).
            Profile::Paper => ModelParams {
                profile: "paper".into(),
                ttft_base_s: 0.8005,
                soft_compliance: 0.34720908367711734,
                soft_noise_sigma: 0.15357382702500535,
                p_floor: 0.00019635487110811545,
                p_ceil: 0.5282001276882579,
                tau_tokens: 42.485842472356794,
                difficulty_sigma: Some(1.5),
                overthink_tokens: Some(76835.83408867726),
                p_direct: Some(0.475),
                // `pace eval calibrate --only plans` on 2026-12-22, on the values above
                // (bench/results/calibration_plans_2026-12-22/).
                plan_line_p: Some(0.7578125),
                // `pace eval calibrate --only react`, 2026-12-22, on the values above
                // (bench/results/calibration_react_2026-12-22/).
                thought_median_tokens: Some(250.5),
                ..defaults
            },
        }
    }
}

impl std::fmt::Display for Profile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl ModelParams {
    /// The answer's probability of being right as a function of thinking and hardness.
    pub fn success_curve(&self) -> super::SuccessCurve {
        super::SuccessCurve {
            p_floor: self.p_floor,
            p_ceil: self.p_ceil,
            tau_tokens: self.tau_tokens,
            difficulty_sigma: self.difficulty_sigma.unwrap_or(0.0),
            overthink_tokens: self.overthink_tokens,
        }
    }

    /// The model parameters of `cfg`, named `profile`.
    pub fn from_config(profile: &str, cfg: &SyntheticConfig) -> Self {
        ModelParams {
            profile: profile.into(),
            tokens_per_s: cfg.tokens_per_s,
            ttft_base_s: cfg.ttft_base.as_secs_f64(),
            prefill_tokens_per_s: cfg.prefill_tokens_per_s,
            think_median_tokens: cfg.think_median_tokens,
            think_sigma: cfg.think_sigma,
            soft_compliance: cfg.soft_compliance,
            soft_noise_sigma: cfg.soft_noise_sigma,
            p_floor: cfg.p_floor,
            p_ceil: cfg.p_ceil,
            tau_tokens: cfg.tau_tokens,
            difficulty_sigma: (cfg.difficulty_sigma != 0.0).then_some(cfg.difficulty_sigma),
            overthink_tokens: cfg.overthink_tokens,
            p_direct: cfg.p_direct,
            plan_line_p: cfg.plan_line_p,
            thought_median_tokens: (cfg.thought_median_tokens
                != SyntheticConfig::default().thought_median_tokens)
                .then_some(cfg.thought_median_tokens),
            invalid_share: cfg.invalid_share,
            invalid_hardness: (cfg.invalid_hardness != 0.0).then_some(cfg.invalid_hardness),
            thinking_rule: cfg.thinking_rule.map(|r| r.rule),
        }
    }

    /// A server config with these parameters, seeded with `seed`, every duration scaled by
    /// `time_scale` (wall seconds per nominal second) and the decode rate with it.
    pub fn config(&self, seed: u64, time_scale: f64) -> SyntheticConfig {
        SyntheticConfig {
            seed,
            tokens_per_s: self.tokens_per_s / time_scale,
            ttft_base: Duration::from_secs_f64((self.ttft_base_s * time_scale).max(0.0)),
            prefill_tokens_per_s: self.prefill_tokens_per_s / time_scale,
            think_median_tokens: self.think_median_tokens,
            think_sigma: self.think_sigma,
            soft_compliance: self.soft_compliance,
            soft_noise_sigma: self.soft_noise_sigma,
            p_floor: self.p_floor,
            p_ceil: self.p_ceil,
            tau_tokens: self.tau_tokens,
            difficulty_sigma: self.difficulty_sigma.unwrap_or(0.0),
            overthink_tokens: self.overthink_tokens,
            p_direct: self.p_direct,
            plan_line_p: self.plan_line_p,
            thought_median_tokens: self
                .thought_median_tokens
                .unwrap_or(SyntheticConfig::default().thought_median_tokens),
            invalid_share: self.invalid_share,
            invalid_hardness: self.invalid_hardness.unwrap_or(0.0),
            thinking_rule: self.thinking_rule.map(|rule| {
                super::RuledThinking::new(
                    rule,
                    &self.success_curve(),
                    SyntheticConfig::default().think_max_tokens,
                )
            }),
            ..SyntheticConfig::default()
        }
    }

    /// Why these parameters cannot describe a model, if they cannot.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("tokens_per_s", self.tokens_per_s),
            ("prefill_tokens_per_s", self.prefill_tokens_per_s),
            ("think_median_tokens", self.think_median_tokens),
            ("tau_tokens", self.tau_tokens),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0 (got {v})"));
            }
        }
        let unit = [
            ("soft_compliance", self.soft_compliance),
            ("p_floor", self.p_floor),
            ("p_ceil", self.p_ceil),
            ("invalid_share", self.invalid_share),
        ];
        for (name, v) in unit {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} must lie in [0, 1] (got {v})"));
            }
        }
        for (name, p) in [
            ("p_direct", self.p_direct),
            ("plan_line_p", self.plan_line_p),
        ] {
            if let Some(p) = p
                && !(0.0..=1.0).contains(&p)
            {
                return Err(format!("{name} must lie in [0, 1] (got {p})"));
            }
        }
        if let Some(h) = self.invalid_hardness
            && !h.is_finite()
        {
            return Err(format!(
                "invalid_hardness must be a finite number (got {h})"
            ));
        }
        if let Some(r) = &self.thinking_rule {
            r.validate()?;
        }
        if let Some(s) = self.difficulty_sigma
            && !(s.is_finite() && s >= 0.0)
        {
            return Err(format!("difficulty_sigma must be >= 0 (got {s})"));
        }
        if let Some(o) = self.overthink_tokens
            && !(o.is_finite() && o > 0.0)
        {
            return Err(format!("overthink_tokens must be > 0 (got {o})"));
        }
        if let Some(t) = self.thought_median_tokens
            && !(t.is_finite() && t >= 1.0)
        {
            return Err(format!("thought_median_tokens must be >= 1 (got {t})"));
        }
        for (name, v) in [
            ("ttft_base_s", self.ttft_base_s),
            ("think_sigma", self.think_sigma),
            ("soft_noise_sigma", self.soft_noise_sigma),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be >= 0 (got {v})"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_round_trip_through_their_config() {
        for p in Profile::ALL {
            let params = p.params();
            params.validate().unwrap();
            assert_eq!(Profile::parse(p.name()), Some(p));
            let back = ModelParams::from_config(p.name(), &params.config(7, 1.0));
            assert_eq!(back, params);
        }
        assert_eq!(Profile::parse("nope"), None);
    }

    #[test]
    fn a_time_scale_scales_rates_and_durations_together() {
        let p = Profile::Demo.params();
        let c = p.config(1, 0.5);
        assert_eq!(c.tokens_per_s, p.tokens_per_s * 2.0);
        assert_eq!(c.ttft_base.as_secs_f64(), p.ttft_base_s * 0.5);
        assert_eq!(c.seed, 1);
    }

    #[test]
    fn invalid_parameters_are_named() {
        let mut p = Profile::Demo.params();
        p.p_ceil = 1.5;
        assert!(p.validate().unwrap_err().contains("p_ceil"));
    }
}
