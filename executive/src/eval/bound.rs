//! `pace eval calibrate --only bound`: the most any allocation of thinking can buy under
//! a profile, against what the paper's adaptive rows report.
//!
//! The question behind it: the paper's PACE variants succeed more often than the fixed
//! budgets that think as much (PACE-A, at fixed-100's thinking per step, reports
//! fixed-600's rate). Under the synthetic model an answer's chance depends only on the
//! thinking it got and its state's hardness, so an allocator can win only by moving
//! tokens to the states where they raise p most. The best such allocator knows every
//! state's hardness: each state thinks until p's slope falls to one price, the price set
//! so that the mean length is a given budget ([`ThinkingRule::HardnessOptimal`]). Its
//! success rate, simulated by the executive like any method, bounds what any DBA shape,
//! PACE-A's, -B's or -C's, can reach at that thinking.
//!
//! The stage runs `pace-none` (no control: the thought is the rule's length) on every
//! instance with `replicas` model seeds:
//! 1. at each budget of the sweep (mean 1.2 b tokens, the hard cap every sweep thought of
//!    the `paper` profile reaches up to 1,200), with the uniform rule and the
//!    hardness-optimal one: what knowing the hardness is worth;
//! 2. at the thinking each published row with a thinking block spends per step, read as
//!    the sweep budget that thinks as many seconds per step in the paper (log-linear
//!    between levels; rows past the 2,400 level get the ceiling);
//! 3. with price 0 (every state thinks to p's peak): the profile's ceiling.
//!
//! Then every main-table pair (a, b) the paper orders a below b, with a a method the
//! paper fully specifies and b one that thinks: b's bound against a's simulated rate
//! under the profile as it is. Where the bound lies below, no allocation rule can give b
//! the paper's place.

use super::calibrate::{instances, jobs_for, paper_method, run_batch};
use super::paper;
use super::runner::EvalError;
use super::success_fit::wilson_pct;
use crate::config::MethodConfig;
use crate::run::Summary;
use pace_llm_bridge::synthetic::{ModelParams, ThinkingRule};
use serde::Serialize;
use std::fmt::Write as _;
use std::sync::Arc;

/// A simulated rate with what it spent.
#[derive(Debug, Clone, Serialize)]
pub struct Measured {
    /// Success rate over every instance and replica, %.
    pub sr: f64,
    /// Episodes behind it.
    pub n: usize,
    /// Its 95 % Wilson interval, %.
    pub ci: (f64, f64),
    /// Mean thinking tokens received per step.
    pub tokens_per_step: f64,
    /// Mean steps per episode.
    pub steps: f64,
}

/// One sweep budget: the uniform and the hardness-optimal rule at its mean.
#[derive(Debug, Clone, Serialize)]
pub struct BoundLevel {
    /// The sweep budget b.
    pub budget: u32,
    /// The rules' mean tokens (1.2 b).
    pub mean_tokens: f64,
    /// Every state thinks `mean_tokens`.
    pub uniform: Measured,
    /// The hardness-optimal rule with that mean.
    pub optimal: Measured,
}

/// A published row with a thinking block, against the bound at its thinking.
#[derive(Debug, Clone, Serialize)]
pub struct RowBound {
    /// Our method name.
    pub method: String,
    /// The paper's label.
    pub label: String,
    /// The paper's thinking seconds per step.
    pub paper_think_per_step_s: f64,
    /// The sweep budget that thinks as long per step in the paper (`None`: past the
    /// 2,400 level, bounded by the ceiling).
    pub equivalent_budget: Option<f64>,
    /// The hardness-optimal rule at 1.2 times that budget (the ceiling past the sweep).
    pub bound: Measured,
    /// The paper's rate, %.
    pub paper_sr: f64,
    /// The paper value's 95 % Wilson interval at n = 100, %.
    pub paper_ci: (f64, f64),
    /// Chance that one draw of 100 at the bound's rate reaches the paper's count.
    pub p_draw_reaches: f64,
}

/// A main-table pair the paper orders a below b.
#[derive(Debug, Clone, Serialize)]
pub struct PairBound {
    /// The lower method in the paper (fully specified by the paper).
    pub a: String,
    /// The higher method (thinks).
    pub b: String,
    /// The paper's rates, %.
    pub paper: (f64, f64),
    /// a's simulated rate under the profile as it is.
    pub a_simulated: Measured,
    /// b's bound at its paper thinking.
    pub b_bound: f64,
    /// b's bound lies below a's simulated rate: no allocation orders them as the paper.
    pub out_of_reach: bool,
}

/// The stage's result.
#[derive(Debug, Clone, Serialize)]
pub struct Bound {
    /// The profile.
    pub params: ModelParams,
    /// Model seeds per instance.
    pub replicas: u64,
    /// Per sweep budget.
    pub levels: Vec<BoundLevel>,
    /// Per published row with a thinking block.
    pub rows: Vec<RowBound>,
    /// Every state thinks to p's peak.
    pub ceiling: Measured,
    /// The main table's pairs.
    pub pairs: Vec<PairBound>,
    /// Episodes run.
    pub episodes: usize,
}

/// The sweep budget that thinks `think_per_step_s` per step in the paper (log-linear
/// between its levels; the lowest level below them, `None` past the last).
pub fn equivalent_budget(think_per_step_s: f64) -> Option<f64> {
    let levels: Vec<(f64, f64)> = paper::SWEEP
        .iter()
        .map(|(b, r)| (f64::from(*b), r.think_s / r.steps))
        .collect();
    let (b0, s0) = levels[0];
    if think_per_step_s <= s0 {
        return Some(b0);
    }
    for w in levels.windows(2) {
        let ((b1, s1), (b2, s2)) = (w[0], w[1]);
        if think_per_step_s <= s2 {
            let f = (think_per_step_s - s1) / (s2 - s1);
            return Some((b1.ln() + f * (b2.ln() - b1.ln())).exp());
        }
    }
    None
}

/// Rows with a thinking block whose thinking is per step (the open-loop IO+Think's
/// one request is not).
fn thinking_rows() -> Vec<(String, paper::PaperRow)> {
    let mut v = Vec::new();
    for (m, r) in paper::MAIN {
        if !matches!(m, "io" | "io-think" | "react") {
            v.push((m.to_string(), r));
        }
    }
    for m in ["pace-hard", "pace-soft", "pace-none"] {
        v.extend(paper::row_for("control", m).map(|r| (m.to_string(), r)));
    }
    for m in ["proportional", "adaptive"] {
        v.extend(paper::row_for("allocation", m).map(|r| (m.to_string(), r)));
    }
    v
}

/// The methods whose every setting the paper gives (the variants' are ours).
fn fully_specified(method: &str) -> bool {
    !matches!(method, "pace-a" | "pace-b" | "pace-c")
}

fn measure(sums: &[Summary]) -> Measured {
    let n = sums.len();
    let wins = sums.iter().filter(|s| s.success).count();
    let steps: u64 = sums.iter().map(|s| u64::from(s.steps)).sum();
    let tokens: u64 = sums
        .iter()
        .flat_map(|s| s.records.iter().map(|r| u64::from(r.tokens)))
        .sum();
    let ci = wilson_pct(wins as u64, n as u64);
    Measured {
        sr: 100.0 * wins as f64 / n.max(1) as f64,
        n,
        ci,
        tokens_per_step: tokens as f64 / steps.max(1) as f64,
        steps: steps as f64 / n.max(1) as f64,
    }
}

/// P(X >= k) for X ~ Binomial(n, p).
fn binomial_at_least(n: u64, p: f64, k: u64) -> f64 {
    use statrs::distribution::{Binomial, DiscreteCDF};
    match (k, Binomial::new(p.clamp(0.0, 1.0), n)) {
        (0, _) => 1.0,
        (_, Ok(b)) => 1.0 - b.cdf(k - 1),
        (_, Err(_)) => 0.0,
    }
}

/// Runs the stage on top of `params`.
pub fn bound(
    params: &ModelParams,
    replicas: u64,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<Bound, EvalError> {
    let all = instances(usize::MAX)?;
    let free = Arc::new(paper_method("pace-none").map_err(EvalError::Options)?);
    let mut episodes = 0usize;
    let run = |methods: &[Arc<MethodConfig>],
               p: &ModelParams,
               episodes: &mut usize|
     -> Result<Vec<Measured>, EvalError> {
        let n = all.len();
        let mut per: Vec<Vec<Summary>> = vec![Vec::new(); methods.len()];
        for r in 0..replicas.max(1) {
            let sums = run_batch(&jobs_for(methods, &all, 7919 * r), p, workers)?;
            *episodes += sums.len();
            for (i, chunk) in sums.chunks(n).enumerate() {
                per[i].extend_from_slice(chunk);
            }
        }
        Ok(per.iter().map(|s| measure(s)).collect())
    };
    let with_rule = |rule: ThinkingRule| ModelParams {
        thinking_rule: Some(rule),
        ..params.clone()
    };
    let ceiling_rule = ThinkingRule::HardnessOptimal {
        mean_tokens: f64::INFINITY,
    };
    let ceiling = run(
        std::slice::from_ref(&free),
        &with_rule(ceiling_rule),
        &mut episodes,
    )?
    .remove(0);
    progress(&format!("bound: ceiling {:.2} %", ceiling.sr));
    // A mean past what every state's peak spends resolves to the ceiling's rule: its
    // episodes are the ceiling's, so they are not run again.
    let ruled = |rule: ThinkingRule, episodes: &mut usize| -> Result<Measured, EvalError> {
        let p = with_rule(rule);
        let at_peak = matches!(rule, ThinkingRule::HardnessOptimal { .. })
            && p.config(0, 1.0)
                .thinking_rule
                .is_some_and(|r| r.price == 0.0);
        if at_peak {
            return Ok(ceiling.clone());
        }
        Ok(run(std::slice::from_ref(&free), &p, episodes)?.remove(0))
    };

    let mut levels = Vec::new();
    for (b, _) in paper::SWEEP {
        let mean_tokens = 1.2 * f64::from(b);
        let uniform = ruled(
            ThinkingRule::Uniform {
                tokens: mean_tokens,
            },
            &mut episodes,
        )?;
        let optimal = ruled(ThinkingRule::HardnessOptimal { mean_tokens }, &mut episodes)?;
        progress(&format!(
            "bound: {b} tokens: uniform {:.2} %, hardness-optimal {:.2} %",
            uniform.sr, optimal.sr
        ));
        levels.push(BoundLevel {
            budget: b,
            mean_tokens,
            uniform,
            optimal,
        });
    }
    let mut rows = Vec::new();
    for (method, r) in thinking_rows() {
        let per_step = r.think_s / r.steps;
        let equivalent = equivalent_budget(per_step);
        let bound = match equivalent {
            Some(b) => ruled(
                ThinkingRule::HardnessOptimal {
                    mean_tokens: 1.2 * b,
                },
                &mut episodes,
            )?,
            None => ceiling.clone(),
        };
        progress(&format!(
            "bound: {method} ({per_step:.2} s per step in the paper): {:.2} % at most (paper {})",
            bound.sr, r.sr
        ));
        let k = r.sr.round() as u64;
        rows.push(RowBound {
            label: r.label.to_string(),
            paper_think_per_step_s: per_step,
            equivalent_budget: equivalent,
            p_draw_reaches: binomial_at_least(100, bound.sr / 100.0, k),
            paper_sr: r.sr,
            paper_ci: wilson_pct(k, 100),
            method,
            bound,
        });
    }

    // The main table's methods as they are, for the pairs.
    let main: Vec<Arc<MethodConfig>> = paper::MAIN
        .iter()
        .map(|(m, _)| paper_method(m).map(Arc::new))
        .collect::<Result<_, _>>()
        .map_err(EvalError::Options)?;
    let simulated = run(&main, params, &mut episodes)?;
    progress("bound: the main table under the profile");
    let mut pairs = Vec::new();
    for (i, (a, ra)) in paper::MAIN.iter().enumerate() {
        if !fully_specified(a) {
            continue;
        }
        for (b, rb) in &paper::MAIN {
            let Some(row) = rows.iter().find(|r| r.method == *b) else {
                continue;
            };
            if ra.sr >= rb.sr {
                continue;
            }
            pairs.push(PairBound {
                a: a.to_string(),
                b: b.to_string(),
                paper: (ra.sr, rb.sr),
                a_simulated: simulated[i].clone(),
                b_bound: row.bound.sr,
                out_of_reach: row.bound.sr < simulated[i].sr,
            });
        }
    }
    Ok(Bound {
        params: params.clone(),
        replicas,
        levels,
        rows,
        ceiling,
        pairs,
        episodes,
    })
}

fn measured_cell(m: &Measured) -> String {
    format!("{:.2} [{:.1}, {:.1}]", m.sr, m.ci.0, m.ci.1)
}

/// The stage's report (`calibration-bound.md`).
pub fn bound_md(b: &Bound) -> String {
    let mut out = format!(
        "## What any allocation of thinking can buy\n\n\
         Profile `{}`; `pace-none` (no control) with the thought's length set by a rule, on the 100 instances with {} model seeds each ({} episodes). Simulated rates are a property of the simulation. The hardness-optimal rule knows every state's hardness and thinks in each until p's slope falls to one price, the price set so that the mean over states is the budget: no allocator with that mean does better under this model.\n\n\
         ### Knowing the hardness, at the sweep's budgets\n\n\
         | budget | mean tokens | uniform % [95% CI] | tokens/step | hardness-optimal % [95% CI] | tokens/step | paper's fixed budget % |\n|---|---|---|---|---|---|---|\n",
        b.params.profile, b.replicas, b.episodes
    );
    for (l, (_, r)) in b.levels.iter().zip(paper::SWEEP.iter()) {
        let _ = writeln!(
            out,
            "| {} | {:.0} | {} | {:.0} | {} | {:.0} | {:.0} |",
            l.budget,
            l.mean_tokens,
            measured_cell(&l.uniform),
            l.uniform.tokens_per_step,
            measured_cell(&l.optimal),
            l.optimal.tokens_per_step,
            r.sr
        );
    }
    let _ = writeln!(
        out,
        "\nCeiling (every state thinks to p's peak): {} with {:.0} tokens per step.\n\n\
         ### The paper's rows with a thinking block, against the bound at their thinking\n\n\
         Thinking per step read as the sweep budget that thinks as long per step in the paper; the bound is the hardness-optimal rule at 1.2 times that budget (the ceiling past the 2,400 level).\n\n\
         | row | method | paper think s/step | equivalent budget | bound % [95% CI] | paper % [95% CI] | P(draw of 100 at the bound reaches the paper) |\n|---|---|---|---|---|---|---|",
        measured_cell(&b.ceiling),
        b.ceiling.tokens_per_step
    );
    for r in &b.rows {
        let _ = writeln!(
            out,
            "| {} | `{}` | {:.2} | {} | {} | {:.0} [{:.1}, {:.1}] | {:.3} |",
            r.label,
            r.method,
            r.paper_think_per_step_s,
            r.equivalent_budget
                .map_or("past 2,400: ceiling".into(), |e| format!("{e:.0}")),
            measured_cell(&r.bound),
            r.paper_sr,
            r.paper_ci.0,
            r.paper_ci.1,
            r.p_draw_reaches
        );
    }
    let out_of_reach = b.pairs.iter().filter(|p| p.out_of_reach).count();
    let _ = writeln!(
        out,
        "\n### Main-table pairs the paper orders a below b\n\n\
         a is a method the paper specifies fully, simulated as it is; b's bound is its row's above. {out_of_reach} of {} pairs are out of reach of any allocation: b's bound lies below a's simulated rate.\n\n\
         | a | b | paper a, b % | a simulated % [95% CI] | b's bound % | out of reach |\n|---|---|---|---|---|---|",
        b.pairs.len()
    );
    for p in &b.pairs {
        let _ = writeln!(
            out,
            "| `{}` | `{}` | {:.0}, {:.0} | {} | {:.2} | {} |",
            p.a,
            p.b,
            p.paper.0,
            p.paper.1,
            measured_cell(&p.a_simulated),
            p.b_bound,
            if p.out_of_reach { "**yes**" } else { "no" }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_equivalent_budget_inverts_the_papers_thinking_per_step() {
        for (b, r) in paper::SWEEP {
            let e = equivalent_budget(r.think_s / r.steps).unwrap();
            assert!((e - f64::from(b)).abs() < 1e-6, "{b}: {e}");
        }
        // PACE-A thinks 99.15 s over 32.51 steps: between the 30 and 100 levels.
        let a = equivalent_budget(99.15 / 32.51).unwrap();
        assert!(a > 30.0 && a < 100.0, "{a}");
        // ReAct+Think's 32 s per step lies past the sweep.
        assert_eq!(equivalent_budget(1334.55 / 41.69), None);
    }

    #[test]
    fn a_draw_reaches_a_count_with_the_binomial_tail() {
        assert_eq!(binomial_at_least(100, 0.05, 0), 1.0);
        // scipy.stats.binom.sf(9, 100, 0.05) = 0.028188294163416
        assert!((binomial_at_least(100, 0.05, 10) - 0.028188294163416).abs() < 1e-9);
    }
}
