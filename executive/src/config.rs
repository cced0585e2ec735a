//! Methods as configurations of one loop: a TOML file or a named preset.
//!
//! Every field has a documented default (the `pace` preset). A TOML file may name a
//! preset to start from with `base = "NAME"` and override any field:
//!
//! ```toml
//! base = "pace"
//! name = "my-pace"
//! [budget]
//! alpha_init = 1.2
//! allocation = { kind = "fixed", tokens = 256 }
//! ```
//!
//! `constrain_answers = true` (default false) constrains every answer to the valid
//! actions; see [`MethodConfig::constrain_answers`] and `executive/METHODS.md`.
//!
//! Presets: `io`, `io-think` (open loop: one request for the whole plan), `io-step`,
//! `io-think-step`, `react`, `react-think`, `react-think-hb512` (serial), `pace` (= `adaptive`), `pace-a`, `pace-b`, `pace-c`, `pace-hard`, `pace-soft`,
//! `pace-none`, `fixed-100`, `fixed-300`, `fixed-600`, `fixed-N`, `proportional`,
//! `adaptive`. The A/B/C choices are explained in `executive/METHODS.md`.

use crate::budget::{Allocation, BudgetParams, Grant, Tier};
use serde::{Deserialize, Serialize};

/// Whether thinking overlaps acting, or happens once for the whole episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// Think, then act, then think (ReAct baselines, `io-step`).
    Serial,
    /// Think about action i while action i-1 runs (PACE).
    Pipelined,
    /// Open loop (the paper's IO baselines): one request at the start returns the
    /// complete plan, whose actions then run in order with no further request and no
    /// feedback; the episode ends when the plan runs out (`plan exhausted`), an action is
    /// not valid in the actual state (`plan invalid`), the goal holds or the step limit
    /// is reached.
    OpenLoop,
}

/// How the budget is enforced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Control {
    /// Soft tier text in the prompt and hard truncation plus the deadline cut.
    Hybrid,
    /// Hard truncation and deadline cut only (no budget text in the prompt).
    Hard,
    /// Budget text in the prompt only; the thought runs to `max_think_tokens`.
    Soft,
    /// Neither: the thought runs to `max_think_tokens`.
    None,
}

impl Control {
    /// Whether the prompt carries the soft-budget tier text.
    pub fn soft(self) -> bool {
        matches!(self, Control::Hybrid | Control::Soft)
    }

    /// Whether the bridge truncates at the hard budget and the watchdog cuts at the
    /// deadline.
    pub fn hard(self) -> bool {
        matches!(self, Control::Hybrid | Control::Hard)
    }
}

/// One method: a configuration of the Interleaved Think-Act loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MethodConfig {
    /// Preset this file starts from (only read from TOML files; default `pace`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<String>,
    /// Name shown in summaries. Default `pace`.
    pub name: String,
    /// Serial, pipelined or open-loop (`serial`, `pipelined`, `open-loop`). Default
    /// pipelined.
    pub schedule: Schedule,
    /// Whether the model thinks before answering. Default true.
    pub thinking: bool,
    /// Whether the prompt carries the last reasoning and action (ReAct history). Default true.
    pub history: bool,
    /// Budget enforcement. Default hybrid.
    pub control: Control,
    /// Whether the watchdog also cuts a hard-controlled thought at the running action's
    /// deadline (this executive's addition; the paper enforces budgets in tokens only).
    /// Default true.
    pub deadline_cut: bool,
    /// Thinking cap when hard control is off (and the absolute cap always). Default 4096.
    pub max_think_tokens: u32,
    /// Tries per step before the proposal counts as exhausted (Robotouille: 5).
    pub max_tries_per_step: u32,
    /// Exhausted steps that end the episode (Robotouille: 3).
    pub max_exhausted: u32,
    /// Step limit as a multiple of the task's optimal steps (Robotouille: 1.5).
    pub step_limit_factor: f64,
    /// Open loop: the answer cap (`max_tokens`) of the plan request, tokens. Default 2048
    /// (the longest oracle plan of the 10 tasks is about 60 actions of 5 to 9 tokens).
    pub max_plan_tokens: u32,
    /// Whether every answer request is constrained to the valid actions of the state the
    /// thought is about (the dialect's grammar / choice / regex field: see the bridge's
    /// README), so the model cannot name an invalid action. Plan requests of open-loop
    /// methods stay unconstrained. Default false in every preset (the paper's models
    /// answer freely). Left out of the serialized form while false, so the hashes of
    /// methods stored before the field existed stay the same.
    #[serde(skip_serializing_if = "is_false")]
    pub constrain_answers: bool,
    /// A visible thought before the action, ReAct's format: a request without a thinking
    /// block opens its answer with `Thought:`, the model reasons in the answer, then
    /// writes its `Action:` line. The thought's cap in tokens (added to the answer's
    /// `c_output`); 0 = none, the answer opens with `Action:`. `react`: 1024, every other
    /// preset 0. Such answers are never constrained (a constraint would cover the
    /// thought). Left out of the serialized form while 0, so older hashes stay the same.
    #[serde(skip_serializing_if = "is_zero")]
    pub max_thought_tokens: u32,
    /// The Dynamic Budget Allocator's parameters (paper defaults).
    pub budget: BudgetParams,
}

impl Default for MethodConfig {
    fn default() -> Self {
        Self {
            base: None,
            name: "pace".into(),
            schedule: Schedule::Pipelined,
            thinking: true,
            history: true,
            control: Control::Hybrid,
            deadline_cut: true,
            max_think_tokens: 4096,
            max_tries_per_step: 5,
            max_exhausted: 3,
            step_limit_factor: 1.5,
            max_plan_tokens: 2048,
            constrain_answers: false,
            max_thought_tokens: 0,
            budget: BudgetParams::default(),
        }
    }
}

/// The cap of ReAct's visible thought, tokens (`react`'s `max_thought_tokens`).
pub const REACT_THOUGHT_TOKENS: u32 = 1024;

/// The names [`MethodConfig::preset`] knows (`fixed-N` stands for any N).
pub const PRESETS: &[&str] = &[
    "io",
    "io-think",
    "io-step",
    "io-think-step",
    "react",
    "react-think",
    "react-think-hb512",
    "pace",
    "pace-a",
    "pace-b",
    "pace-c",
    "pace-hard",
    "pace-soft",
    "pace-none",
    "fixed-100",
    "fixed-300",
    "fixed-600",
    "fixed-N",
    "proportional",
    "adaptive",
];

/// One PACE variant (the paper names them, but publishes no hyper-parameters): the
/// shape of its difficulty factor, and the scale `k` that `pace eval calibrate --only
/// variants` fitted so that its thinking seconds per episode are the paper's
/// (`executive/METHODS.md`; `bench/results/calibration_variants_2026-12-23/`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaceVariant {
    /// The preset's name.
    pub name: &'static str,
    /// alpha_init, alpha_min, alpha_max before scaling.
    pub shape: [f64; 3],
    /// alpha's multiplier after a success.
    pub alpha_on_success: f64,
    /// The fitted scale of the alpha range.
    pub k: f64,
}

impl PaceVariant {
    /// The paper's budget parameters with this variant's alpha range scaled by `k`.
    pub fn budget(&self, k: f64) -> BudgetParams {
        BudgetParams {
            alpha_init: self.shape[0] * k,
            alpha_min: self.shape[1] * k,
            alpha_max: self.shape[2] * k,
            alpha_on_success: self.alpha_on_success,
            ..BudgetParams::default()
        }
    }
}

/// PACE-A (time-optimised: starts below the window and never grows far past it),
/// PACE-B (balanced: the default's shape) and PACE-C (precision-optimised: never below
/// its window's share, a success shrinks it gently). The k values: 2026-12-23, on the
/// `paper` profile; PACE-A's is the fit range's floor (0.1): with more steps per episode
/// than the paper's, its thinking cannot fall to the paper's 99 s.
pub const PACE_VARIANTS: [PaceVariant; 3] = [
    PaceVariant {
        name: "pace-a",
        shape: [0.7, 0.5, 1.2],
        alpha_on_success: 0.8,
        k: 0.1,
    },
    PaceVariant {
        name: "pace-b",
        shape: [1.0, 0.5, 2.0],
        alpha_on_success: 0.8,
        k: 0.7919144423319789,
    },
    PaceVariant {
        name: "pace-c",
        shape: [1.5, 1.0, 2.0],
        alpha_on_success: 0.9,
        k: 0.46894692785828024,
    },
];

impl MethodConfig {
    /// A named preset, `None` for an unknown name.
    pub fn preset(name: &str) -> Option<Self> {
        let pace = Self::default();
        let serial = |thinking: bool, history: bool| Self {
            name: name.into(),
            schedule: Schedule::Serial,
            thinking,
            history,
            control: Control::None,
            ..Self::default()
        };
        let with_budget = |budget: BudgetParams| Self {
            name: name.into(),
            budget,
            ..Self::default()
        };
        let b = BudgetParams::default();
        let cfg = match name {
            // The paper's IO baselines: the whole plan in one request, no feedback.
            "io" => Self {
                schedule: Schedule::OpenLoop,
                ..serial(false, false)
            },
            "io-think" => Self {
                schedule: Schedule::OpenLoop,
                ..serial(true, false)
            },
            // Closed-loop variants: one action per request, no history.
            "io-step" => serial(false, false),
            "io-think-step" => serial(true, false),
            // ReAct reasons aloud before each action (Yao et al.; the paper's ReAct spends
            // 3.3 s per step without a thinking block).
            "react" => Self {
                max_thought_tokens: REACT_THOUGHT_TOKENS,
                ..serial(false, true)
            },
            "react-think" => serial(true, true),
            "react-think-hb512" => Self {
                control: Control::Hard,
                budget: BudgetParams {
                    allocation: Allocation::Fixed(512),
                    hard_ratio: 1.0,
                    ..b
                },
                ..serial(true, true)
            },
            "pace" | "adaptive" => Self {
                name: name.into(),
                ..pace
            },
            // PACE-A, -B, -C: each variant's shape scaled by its fitted k.
            "pace-a" | "pace-b" | "pace-c" => {
                let v = PACE_VARIANTS.iter().find(|v| v.name == name)?;
                with_budget(v.budget(v.k))
            }
            "pace-hard" => Self {
                name: name.into(),
                control: Control::Hard,
                ..pace
            },
            "pace-soft" => Self {
                name: name.into(),
                control: Control::Soft,
                ..pace
            },
            "pace-none" => Self {
                name: name.into(),
                control: Control::None,
                ..pace
            },
            "proportional" => with_budget(BudgetParams {
                allocation: Allocation::Proportional,
                ..b
            }),
            other => {
                let n: u32 = other.strip_prefix("fixed-")?.parse().ok()?;
                if n == 0 {
                    return None;
                }
                with_budget(BudgetParams {
                    allocation: Allocation::Fixed(n),
                    ..b
                })
            }
        };
        Some(cfg)
    }

    /// Parses a TOML method file: starts from `base` (default `pace`) and applies every
    /// field the file sets. The budget parameters must pass [`BudgetParams::validate`].
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let file: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let base_name = match file.get("base") {
            Some(toml::Value::String(s)) => s.clone(),
            Some(_) => return Err("`base` must be a string".into()),
            None => "pace".into(),
        };
        let base =
            Self::preset(&base_name).ok_or_else(|| format!("unknown base preset {base_name}"))?;
        let mut merged = toml::Table::try_from(&base).map_err(|e| e.to_string())?;
        merge(&mut merged, file);
        let mut cfg: Self = merged
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string())?;
        cfg.base = Some(base_name);
        cfg.budget.validate().map_err(|e| e.to_string())?;
        Ok(cfg)
    }

    /// Reads a TOML method file.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Self::from_toml(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Whether thinking overlaps acting.
    pub fn pipelined(&self) -> bool {
        self.schedule == Schedule::Pipelined
    }

    /// Whether one request at the start gives the whole plan (no later request).
    pub fn open_loop(&self) -> bool {
        self.schedule == Schedule::OpenLoop
    }

    /// The hard cap the bridge truncates a thought at under `grant`: none without
    /// thinking, the grant's hard budget under hard control, else `max_think_tokens`
    /// (which also caps the hard budget).
    pub fn hard_cap(&self, grant: &Grant) -> u32 {
        if !self.thinking {
            0
        } else if self.control.hard() {
            grant.hard.min(self.max_think_tokens)
        } else {
            self.max_think_tokens
        }
    }

    /// The tier whose instruction the prompt carries under `grant` (soft control of a
    /// thinking method), if any.
    pub fn prompt_tier(&self, grant: &Grant) -> Option<Tier> {
        (self.thinking && self.control.soft()).then_some(grant.tier)
    }
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) if k != "allocation" => {
                merge(a, b)
            }
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_resolves() {
        for &p in PRESETS {
            let name = if p == "fixed-N" { "fixed-1200" } else { p };
            let c = MethodConfig::preset(name).unwrap_or_else(|| panic!("{name}"));
            assert_eq!(c.name, name);
        }
        assert!(MethodConfig::preset("nope").is_none());
        assert!(MethodConfig::preset("fixed-0").is_none());
        let hb = MethodConfig::preset("react-think-hb512").unwrap();
        assert_eq!(hb.budget.allocation, Allocation::Fixed(512));
        assert!(!hb.pipelined() && hb.control.hard());
        assert_eq!(
            MethodConfig::preset("fixed-2400")
                .unwrap()
                .budget
                .allocation,
            Allocation::Fixed(2400)
        );
        assert_eq!(
            MethodConfig::preset("pace").unwrap(),
            MethodConfig::default()
        );
        // Only ReAct reasons aloud; the field stays out of every other preset's TOML (and
        // hash).
        for name in PRESETS.iter().filter(|n| **n != "fixed-N") {
            let c = MethodConfig::preset(name).unwrap();
            let text = toml::to_string(&c).unwrap();
            if *name == "react" {
                assert_eq!(c.max_thought_tokens, REACT_THOUGHT_TOKENS);
                assert!(text.contains("max_thought_tokens = 1024"), "{text}");
            } else {
                assert_eq!(c.max_thought_tokens, 0, "{name}");
                assert!(!text.contains("max_thought_tokens"), "{name}: {text}");
            }
        }
        // IO as the paper runs it is open loop; the `-step` variants are closed loop.
        for (name, open, thinking) in [
            ("io", true, false),
            ("io-think", true, true),
            ("io-step", false, false),
            ("io-think-step", false, true),
        ] {
            let c = MethodConfig::preset(name).unwrap();
            assert_eq!((c.open_loop(), c.thinking), (open, thinking), "{name}");
            assert!(!c.pipelined() && !c.history, "{name}");
            assert_eq!(c.control, Control::None, "{name}");
        }
        assert!(!MethodConfig::preset("react").unwrap().open_loop());
    }

    #[test]
    fn the_schedule_is_named_in_toml() {
        let c = MethodConfig::from_toml("base = \"io\"").unwrap();
        assert_eq!(c.schedule, Schedule::OpenLoop);
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("schedule = \"open-loop\""), "{text}");
        assert!(text.contains("max_plan_tokens = 2048"), "{text}");
        let closed = MethodConfig::from_toml("base = \"io\"\nschedule = \"serial\"").unwrap();
        assert_eq!(closed.schedule, Schedule::Serial);
        let c = MethodConfig::from_toml("schedule = \"open-loop\"\nmax_plan_tokens = 512").unwrap();
        assert!(c.open_loop() && c.max_plan_tokens == 512);
        assert!(MethodConfig::from_toml("schedule = \"open\"").is_err());
    }

    #[test]
    fn constrained_answers_are_off_in_every_preset_and_named_only_when_on() {
        for &p in PRESETS {
            let name = if p == "fixed-N" { "fixed-1200" } else { p };
            let c = MethodConfig::preset(name).unwrap();
            assert!(!c.constrain_answers, "{name}");
            let text = toml::to_string(&c).unwrap();
            assert!(!text.contains("constrain_answers"), "{name}: {text}");
        }
        let c = MethodConfig::from_toml("base = \"pace\"\nconstrain_answers = true\n").unwrap();
        assert!(c.constrain_answers);
        let text = toml::to_string(&c).unwrap();
        assert!(text.contains("constrain_answers = true"), "{text}");
        assert!(MethodConfig::from_toml(&text).unwrap().constrain_answers);
        assert!(MethodConfig::from_toml("constrain_answers = 1").is_err());
    }

    #[test]
    fn toml_overrides_a_base() {
        let c = MethodConfig::from_toml(
            "base = \"pace-a\"\nname = \"x\"\n[budget]\nc_output = 40\nallocation = { kind = \"fixed\", tokens = 256 }\n",
        )
        .unwrap();
        assert_eq!(c.name, "x");
        assert_eq!(c.budget.c_output, 40);
        let a = PACE_VARIANTS[0];
        assert_eq!(c.budget.alpha_init, a.shape[0] * a.k);
        assert_eq!(c.budget.allocation, Allocation::Fixed(256));
        let d = MethodConfig::from_toml("").unwrap();
        assert_eq!(d.budget, BudgetParams::default());
        assert!(MethodConfig::from_toml("bogus = 1").is_err());
        assert!(MethodConfig::from_toml("base = \"nope\"").is_err());
        // Round trip.
        let text = toml::to_string(&MethodConfig::default()).unwrap();
        assert_eq!(
            MethodConfig::from_toml(&text).unwrap().budget,
            BudgetParams::default()
        );
    }

    #[test]
    fn fuzz_method_toml_alpha_min_above_alpha_max_is_an_error() {
        // Found by the `method_toml` fuzz target (its crash input, shortened): the file
        // parsed, then the budget allocator panicked (`f64::clamp` with min > max).
        let text = "base = \"react-think\"\ncontrol = \"hard\"\n[budget]\nalpha_min = 5.25\nalpha_max = 4.0\n";
        let e = MethodConfig::from_toml(text).unwrap_err();
        assert!(e.contains("budget.alpha_min"), "{e}");
        let e = MethodConfig::from_toml("[budget]\nalpha_max = nan\n").unwrap_err();
        assert!(e.contains("budget.alpha_max"), "{e}");
        // Every preset's budget is valid.
        for &p in PRESETS {
            let name = if p == "fixed-N" { "fixed-1200" } else { p };
            let c = MethodConfig::from_toml(&format!("base = \"{name}\"")).unwrap();
            assert_eq!(c.budget.validate(), Ok(()), "{name}");
        }
    }
}
