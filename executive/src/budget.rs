//! The Dynamic Budget Allocator (DESIGN.md section 4; defaults are the paper's table).
//!
//! ```text
//! b(i+1) = alpha * max(floor((t_exec(a_i) - t_overhead) * v) - c_output, b_min)
//! ```
//!
//! * `v`: inference speed in tokens/s, fixed (paper: 150) or the bridge's live estimate
//!   once it has samples (the fixed value is the cold-start prior);
//! * `t_overhead` 0.2 s, `c_output` 30 tokens, `b_min` 30, `b_first` 50 (the first step
//!   has no execution window); with a live speed source, `t_overhead` is the bridge's
//!   live per-request overhead (a high percentile of recent waits for a first token,
//!   prefill included) whenever that is longer than the configured value, the floor;
//! * `alpha` in [0.5, 2.0], x1.5 after a failed action, x0.8 after a success;
//! * soft budget = the allocation; hard budget = 1.2 x soft;
//! * deadline cut at the running action's end minus `c_output / v + t_overhead`.

use crate::wire::wire_enum;
use serde::{Deserialize, Serialize};

/// Where `v` comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SpeedSource {
    /// Always the configured `v`.
    Fixed,
    /// The live estimate once it has at least one sample, the configured `v` before.
    Live,
}

/// How the soft budget is derived.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "tokens")]
pub enum Allocation {
    /// The full DBA: window-proportional, times the adaptive alpha.
    Dynamic,
    /// Window-proportional with alpha fixed at 1 (ablation "Proportional").
    Proportional,
    /// The same budget every step (ablations Fixed-Low/Med/High and the sweep).
    Fixed(u32),
}

/// The allocator's parameters (paper defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BudgetParams {
    /// Allocation rule.
    pub allocation: Allocation,
    /// Inference speed prior / fixed value, tokens per nominal second.
    pub v_tokens_per_s: f64,
    /// Fixed or live `v`.
    pub speed: SpeedSource,
    /// Per-step overhead in nominal seconds (with `live_overhead`, the floor).
    pub t_overhead_s: f64,
    /// With a live speed source, use the bridge's measured per-request overhead when it
    /// is longer than `t_overhead_s` (false: the paper's fixed overhead).
    pub live_overhead: bool,
    /// Tokens reserved for the answer.
    pub c_output: u32,
    /// Smallest window budget.
    pub b_min: u32,
    /// Budget of the first step (no execution window yet).
    pub b_first: u32,
    /// Initial difficulty factor.
    pub alpha_init: f64,
    /// Lower clamp of alpha.
    pub alpha_min: f64,
    /// Upper clamp of alpha.
    pub alpha_max: f64,
    /// Multiplier after a failure (invalid proposal or failed action).
    pub alpha_on_failure: f64,
    /// Multiplier after a success.
    pub alpha_on_success: f64,
    /// Hard budget = ratio x soft budget.
    pub hard_ratio: f64,
}

impl Default for BudgetParams {
    fn default() -> Self {
        Self {
            allocation: Allocation::Dynamic,
            v_tokens_per_s: 150.0,
            speed: SpeedSource::Live,
            t_overhead_s: 0.2,
            live_overhead: true,
            c_output: 30,
            b_min: 30,
            b_first: 50,
            alpha_init: 1.0,
            alpha_min: 0.5,
            alpha_max: 2.0,
            alpha_on_failure: 1.5,
            alpha_on_success: 0.8,
            hard_ratio: 1.2,
        }
    }
}

/// A budget parameter the allocator cannot work with (found by
/// [`BudgetParams::validate`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("budget.{field}: {reason}")]
pub struct BadBudget {
    /// The parameter at fault.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl BudgetParams {
    /// Checks what [`BudgetAllocator`] needs: every rate, factor and bound a finite
    /// number > 0 (`t_overhead_s` >= 0), and `alpha_min <= alpha_max` (the clamp would
    /// panic otherwise).
    pub fn validate(&self) -> Result<(), BadBudget> {
        let positive = [
            ("v_tokens_per_s", self.v_tokens_per_s),
            ("alpha_init", self.alpha_init),
            ("alpha_min", self.alpha_min),
            ("alpha_max", self.alpha_max),
            ("alpha_on_failure", self.alpha_on_failure),
            ("alpha_on_success", self.alpha_on_success),
            ("hard_ratio", self.hard_ratio),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(BadBudget {
                    field,
                    reason: format!("must be a finite number > 0, not {v}"),
                });
            }
        }
        if !(self.t_overhead_s.is_finite() && self.t_overhead_s >= 0.0) {
            return Err(BadBudget {
                field: "t_overhead_s",
                reason: format!("must be a finite number >= 0, not {}", self.t_overhead_s),
            });
        }
        if self.alpha_min > self.alpha_max {
            return Err(BadBudget {
                field: "alpha_min",
                reason: format!(
                    "{} is above alpha_max {}: alpha has no range",
                    self.alpha_min, self.alpha_max
                ),
            });
        }
        Ok(())
    }
}

wire_enum! {
    /// The soft-budget tier told to the model in the prompt.
    pub enum Tier {
        /// Fewer than 100 tokens: answer at once.
        Immediate = 1 => "immediate",
        /// 100 to 600 tokens: plan a few steps ahead.
        Plan = 2 => "plan",
        /// More than 600 tokens: analyse the dependencies fully.
        Analyse = 3 => "analyse",
    }
}

impl Tier {
    /// The tier of a soft budget.
    pub fn of(soft: u32) -> Self {
        match soft {
            0..100 => Tier::Immediate,
            100..=600 => Tier::Plan,
            _ => Tier::Analyse,
        }
    }

    /// The instruction given to the model (our words).
    pub fn instruction(self, soft: u32) -> String {
        match self {
            Tier::Immediate => format!(
                "Thinking budget: about {soft} tokens. Time is short: decide at once, with at most a sentence or two of reasoning."
            ),
            Tier::Plan => format!(
                "Thinking budget: about {soft} tokens. Look a few steps ahead, check that the action is valid now, then decide."
            ),
            Tier::Analyse => format!(
                "Thinking budget: about {soft} tokens. Work out the remaining sub-goals and their order (what must be cut, cooked or stacked first), then decide."
            ),
        }
    }
}

/// What the bridge has measured of the server so far, in nominal units (`None`: nothing
/// yet, the configured priors apply).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LiveSpeed {
    /// Decode rate, tokens per nominal second.
    pub v: Option<f64>,
    /// Per-request overhead, nominal seconds.
    pub overhead_s: Option<f64>,
}

impl LiveSpeed {
    /// Nothing measured yet.
    pub const NONE: LiveSpeed = LiveSpeed {
        v: None,
        overhead_s: None,
    };
}

/// One step's budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grant {
    /// Soft budget (told to the model).
    pub soft: u32,
    /// Hard budget (the bridge truncates there).
    pub hard: u32,
    /// Alpha used for this grant.
    pub alpha: f64,
    /// `v` used for this grant, tokens per nominal second.
    pub v: f64,
    /// Prompt tier.
    pub tier: Tier,
    /// Answer margin in nominal seconds: the watchdog cuts this long before the deadline.
    pub answer_margin_s: f64,
    /// `t_overhead` used for this grant, nominal seconds.
    pub overhead_s: f64,
}

/// The allocator: parameters plus the running alpha.
#[derive(Debug, Clone)]
pub struct BudgetAllocator {
    params: BudgetParams,
    alpha: f64,
}

impl BudgetAllocator {
    /// A fresh allocator (alpha = `alpha_init`, clamped). `params` must pass
    /// [`BudgetParams::validate`] (method files and run specs are checked with it): the
    /// clamp panics when `alpha_min > alpha_max` or either is NaN.
    pub fn new(params: BudgetParams) -> Self {
        let alpha = params.alpha_init.clamp(params.alpha_min, params.alpha_max);
        Self { params, alpha }
    }

    /// The parameters.
    pub fn params(&self) -> &BudgetParams {
        &self.params
    }

    /// The current difficulty factor.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The `v` to use, given the live estimate (`None` or zero samples: the prior).
    pub fn speed(&self, live: Option<f64>) -> f64 {
        match (self.params.speed, live) {
            (SpeedSource::Live, Some(v)) if v.is_finite() && v > 0.0 => v,
            _ => self.params.v_tokens_per_s,
        }
    }

    /// The `t_overhead` to use: with a live speed source, the live overhead when it is
    /// longer than the configured value (the floor); the configured value otherwise.
    pub fn overhead(&self, live: Option<f64>) -> f64 {
        match (self.params.speed, live) {
            (SpeedSource::Live, Some(o)) if o.is_finite() && self.params.live_overhead => {
                o.max(self.params.t_overhead_s)
            }
            _ => self.params.t_overhead_s,
        }
    }

    /// The window budget before alpha:
    /// `max(floor((t_exec - t_overhead) * v) - c_output, b_min)`.
    pub fn window_tokens(&self, t_exec_s: f64, v: f64, overhead_s: f64) -> u32 {
        let p = &self.params;
        let raw = ((t_exec_s - overhead_s) * v).floor() - f64::from(p.c_output);
        let raw = if raw.is_finite() { raw } else { 0.0 };
        (raw.max(0.0) as u32).max(p.b_min)
    }

    /// The answer margin `c_output / v + t_overhead` in nominal seconds.
    pub fn answer_margin_s(&self, v: f64, overhead_s: f64) -> f64 {
        f64::from(self.params.c_output) / v.max(1e-9) + overhead_s
    }

    fn grant_from_soft(&self, soft: u32, alpha: f64, v: f64, overhead_s: f64) -> Grant {
        let soft = soft.max(1);
        let hard = ((f64::from(soft) * self.params.hard_ratio).round() as u32).max(soft);
        Grant {
            soft,
            hard,
            alpha,
            v,
            tier: Tier::of(soft),
            answer_margin_s: self.answer_margin_s(v, overhead_s),
            overhead_s,
        }
    }

    /// The grant for the first step (no window): `b_first` (a fixed allocation keeps
    /// its fixed budget).
    pub fn first(&self, live: LiveSpeed) -> Grant {
        let (v, o) = (self.speed(live.v), self.overhead(live.overhead_s));
        match self.params.allocation {
            Allocation::Fixed(n) => self.grant_from_soft(n, 1.0, v, o),
            _ => self.grant_from_soft(self.params.b_first, self.alpha, v, o),
        }
    }

    /// The grant for the thought that overlaps an action lasting `t_exec_s` nominal s.
    pub fn next(&self, t_exec_s: f64, live: LiveSpeed) -> Grant {
        let (v, o) = (self.speed(live.v), self.overhead(live.overhead_s));
        match self.params.allocation {
            Allocation::Fixed(n) => self.grant_from_soft(n, 1.0, v, o),
            Allocation::Proportional => {
                self.grant_from_soft(self.window_tokens(t_exec_s, v, o), 1.0, v, o)
            }
            Allocation::Dynamic => {
                let b = (self.alpha * f64::from(self.window_tokens(t_exec_s, v, o))).floor() as u32;
                self.grant_from_soft(b, self.alpha, v, o)
            }
        }
    }

    /// Records a step's outcome: a failure (invalid proposal or failed action) multiplies
    /// alpha by `alpha_on_failure`, a success by `alpha_on_success`; then clamps. Only the
    /// dynamic allocation adapts.
    pub fn record(&mut self, success: bool) {
        if self.params.allocation != Allocation::Dynamic {
            return;
        }
        let p = &self.params;
        let f = if success {
            p.alpha_on_success
        } else {
            p.alpha_on_failure
        };
        self.alpha = (self.alpha * f).clamp(p.alpha_min, p.alpha_max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_worked_example() {
        // A 4.0 s manipulation at 150 tok/s: floor(3.8 * 150) - 30 = 540 before alpha.
        let a = BudgetAllocator::new(BudgetParams::default());
        assert_eq!(a.window_tokens(4.0, 150.0, 0.2), 540);
        let g = a.next(4.0, LiveSpeed::NONE);
        assert_eq!((g.soft, g.hard, g.tier), (540, 648, Tier::Plan));
        assert_eq!(g.v, 150.0);
        assert!((g.answer_margin_s - 0.4).abs() < 1e-12);
        // The other categories.
        assert_eq!(a.window_tokens(3.0, 150.0, 0.2), 390);
        assert_eq!(a.window_tokens(5.0, 150.0, 0.2), 690);
        assert_eq!(a.window_tokens(6.0, 150.0, 0.2), 840);
        // b_min floor and the first step.
        assert_eq!(a.window_tokens(0.1, 150.0, 0.2), 30);
        assert_eq!(a.first(LiveSpeed::NONE).soft, 50);
        assert_eq!(a.first(LiveSpeed::NONE).hard, 60);
    }

    #[test]
    fn alpha_rules_and_clamps() {
        let mut a = BudgetAllocator::new(BudgetParams::default());
        a.record(false);
        assert!((a.alpha() - 1.5).abs() < 1e-12);
        assert_eq!(a.next(4.0, LiveSpeed::NONE).soft, 810);
        a.record(false);
        assert_eq!(a.alpha(), 2.0);
        for _ in 0..10 {
            a.record(true);
        }
        assert_eq!(a.alpha(), 0.5);
        assert_eq!(a.next(4.0, LiveSpeed::NONE).soft, 270);
    }

    #[test]
    fn live_or_fixed_speed_and_ablations() {
        let a = BudgetAllocator::new(BudgetParams::default());
        assert_eq!(
            a.next(
                4.0,
                LiveSpeed {
                    v: Some(100.0),
                    overhead_s: None
                }
            )
            .soft,
            350
        );
        assert_eq!(
            a.next(
                4.0,
                LiveSpeed {
                    v: Some(0.0),
                    overhead_s: None
                }
            )
            .soft,
            540
        );
        let f = BudgetAllocator::new(BudgetParams {
            speed: SpeedSource::Fixed,
            ..BudgetParams::default()
        });
        assert_eq!(
            f.next(
                4.0,
                LiveSpeed {
                    v: Some(100.0),
                    overhead_s: None
                }
            )
            .soft,
            540
        );
        let mut p = BudgetAllocator::new(BudgetParams {
            allocation: Allocation::Proportional,
            ..BudgetParams::default()
        });
        p.record(false);
        assert_eq!(p.next(4.0, LiveSpeed::NONE).soft, 540);
        let x = BudgetAllocator::new(BudgetParams {
            allocation: Allocation::Fixed(300),
            ..BudgetParams::default()
        });
        assert_eq!(
            (
                x.first(LiveSpeed::NONE).soft,
                x.next(6.0, LiveSpeed::NONE).hard
            ),
            (300, 360)
        );
        assert_eq!(Tier::of(99), Tier::Immediate);
        assert_eq!(Tier::of(601), Tier::Analyse);
        assert!(Tier::of(540).instruction(540).contains("540"));
    }

    #[test]
    fn a_live_overhead_over_the_floor_shrinks_the_window_and_widens_the_margin() {
        let a = BudgetAllocator::new(BudgetParams::default());
        let live = |o: f64| LiveSpeed {
            v: None,
            overhead_s: Some(o),
        };
        // Below the paper's 0.2 s the floor applies: the worked example is unchanged.
        let g = a.next(4.0, live(0.05));
        assert_eq!((g.soft, g.overhead_s), (540, 0.2));
        // A 1.2 s prefill: floor((4.0 - 1.2) * 150) - 30 = 390; margin 30/150 + 1.2.
        let g = a.next(4.0, live(1.2));
        assert_eq!((g.soft, g.overhead_s), (390, 1.2));
        assert!((g.answer_margin_s - 1.4).abs() < 1e-12);
        // Longer than the window: the floor b_min.
        assert_eq!(a.next(4.0, live(11.0)).soft, 30);
        // A fixed speed source ignores what is measured.
        let f = BudgetAllocator::new(BudgetParams {
            speed: SpeedSource::Fixed,
            ..BudgetParams::default()
        });
        assert_eq!(f.next(4.0, live(1.2)).overhead_s, 0.2);
        let paper = BudgetAllocator::new(BudgetParams {
            live_overhead: false,
            ..BudgetParams::default()
        });
        assert_eq!(paper.next(4.0, live(1.2)).soft, 540);
    }

    #[test]
    fn fuzz_method_toml_alpha_min_above_alpha_max_is_refused() {
        // Found by the `method_toml` fuzz target: a method file with alpha_min 5.25 and
        // alpha_max 4.0 parsed, and `BudgetAllocator::new` then panicked in the clamp.
        let p = BudgetParams {
            alpha_min: 5.25,
            alpha_max: 4.0,
            ..BudgetParams::default()
        };
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "alpha_min");
        assert!(
            e.to_string().starts_with("budget.alpha_min: 5.25 is above"),
            "{e}"
        );
        for (field, bad) in [
            (
                "alpha_max",
                BudgetParams {
                    alpha_max: f64::NAN,
                    ..BudgetParams::default()
                },
            ),
            (
                "alpha_min",
                BudgetParams {
                    alpha_min: 0.0,
                    ..BudgetParams::default()
                },
            ),
            (
                "v_tokens_per_s",
                BudgetParams {
                    v_tokens_per_s: f64::INFINITY,
                    ..BudgetParams::default()
                },
            ),
            (
                "hard_ratio",
                BudgetParams {
                    hard_ratio: -1.0,
                    ..BudgetParams::default()
                },
            ),
            (
                "t_overhead_s",
                BudgetParams {
                    t_overhead_s: f64::NAN,
                    ..BudgetParams::default()
                },
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().field, field);
        }
        assert_eq!(BudgetParams::default().validate(), Ok(()));
        // Equal bounds are a fixed alpha, not an error.
        let fixed = BudgetParams {
            alpha_min: 1.0,
            alpha_max: 1.0,
            ..BudgetParams::default()
        };
        assert_eq!(fixed.validate(), Ok(()));
        assert_eq!(BudgetAllocator::new(fixed).alpha(), 1.0);
    }
}
