//! `pace eval calibrate --only variants`: the scale of PACE-A, -B and -C's difficulty
//! factor, fitted to the paper's thinking seconds per episode.
//!
//! The paper names the three variants (time-optimised, balanced, precision-optimised)
//! and publishes their figures, but not their hyper-parameters. Each variant keeps the
//! shape of its preset (`executive/METHODS.md`: where alpha starts, how far it may
//! fall and rise, how fast a success shrinks it); one factor k multiplies its
//! `alpha_init`, `alpha_min` and `alpha_max`, so every budget it grants scales with k.
//! Bisection on ln k until the variant's mean thinking seconds per episode on the 100
//! instances (virtual time, budgets as the paper ran them) are the paper's. Thinking,
//! not pipeline time, is the target: the variants differ in how much they think, and the
//! pipeline time of a simulated episode also holds its execution, which is longer than
//! the paper's (more steps per episode, `SYNTHETIC.md`).

use super::calibrate::{bisect_rising, instances, jobs_for, paper_method, run_batch};
use super::paper;
use super::runner::EvalError;
use crate::config::{MethodConfig, PACE_VARIANTS};
use pace_llm_bridge::synthetic::ModelParams;
use serde::Serialize;
use std::fmt::Write as _;
use std::sync::Arc;

/// The preset of `name` with its alpha range scaled by `k` instead of its fitted k
/// (the shape from [`PACE_VARIANTS`]), as the paper ran it.
pub fn scaled_variant(name: &str, k: f64) -> Result<MethodConfig, String> {
    let v = PACE_VARIANTS
        .iter()
        .find(|v| v.name == name)
        .ok_or_else(|| format!("{name} is not a PACE variant"))?;
    let mut m = paper_method(name)?;
    let b = v.budget(k);
    m.budget.alpha_init = b.alpha_init;
    m.budget.alpha_min = b.alpha_min;
    m.budget.alpha_max = b.alpha_max;
    Ok(m)
}

/// One variant's fit.
#[derive(Debug, Clone, Serialize)]
pub struct VariantFit {
    /// The preset.
    pub method: String,
    /// The fitted scale of its alpha range.
    pub k: f64,
    /// alpha_init, alpha_min, alpha_max after scaling.
    pub alpha: (f64, f64, f64),
    /// The paper's thinking s per episode (the target).
    pub paper_think_s: f64,
    /// The fitted variant's, every instance.
    pub think_s: f64,
    /// The fitted variant's pipeline s, every instance.
    pub pipeline_s: f64,
    /// The paper's pipeline s.
    pub paper_pipeline_s: f64,
    /// The bisection's evaluations: (k, think s).
    pub evaluations: Vec<(f64, f64)>,
}

/// The stage's result.
#[derive(Debug, Clone, Serialize)]
pub struct VariantsFit {
    /// One per variant, in [`PACE_VARIANTS`] order.
    pub variants: Vec<VariantFit>,
    /// PACE (default) under the same model: think s and pipeline s, for the order.
    pub pace: (f64, f64),
    /// Episodes run.
    pub episodes: usize,
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    s / n.max(1) as f64
}

/// Fits every variant's k on top of `params`.
pub fn fit_variants(
    params: &ModelParams,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<VariantsFit, EvalError> {
    let all = instances(usize::MAX)?;
    let mut episodes = 0usize;
    let mut variants = Vec::new();
    let run = |m: MethodConfig, episodes: &mut usize| -> Result<(f64, f64), EvalError> {
        let sums = run_batch(&jobs_for(&[Arc::new(m)], &all, 0), params, workers)?;
        *episodes += sums.len();
        Ok((
            mean(sums.iter().map(|s| s.think_s)),
            mean(sums.iter().map(|s| s.pipeline_measured_s)),
        ))
    };
    for v in PACE_VARIANTS {
        let (name, [init, lo, hi]) = (v.name, v.shape);
        let row = paper::row_for("main", name)
            .ok_or_else(|| EvalError::Options(format!("no paper row for {name}")))?;
        let mut evaluations = Vec::new();
        let (ln_k, _) = bisect_rising(
            |x| {
                let k = x.exp();
                let m = scaled_variant(name, k).map_err(EvalError::Options)?;
                let (think, _) = run(m, &mut episodes)?;
                progress(&format!("variant fit: {name} k {k:.4}: think {think:.1} s"));
                evaluations.push((k, think));
                Ok(think)
            },
            (0.1f64.ln(), 3.0f64.ln()),
            row.think_s,
            12,
        )?;
        let k = ln_k.exp();
        let m = scaled_variant(name, k).map_err(EvalError::Options)?;
        let (think_s, pipeline_s) = run(m, &mut episodes)?;
        variants.push(VariantFit {
            method: name.into(),
            k,
            alpha: (init * k, lo * k, hi * k),
            paper_think_s: row.think_s,
            think_s,
            pipeline_s,
            paper_pipeline_s: row.pipeline_s,
            evaluations,
        });
    }
    let pace = run(
        paper_method("pace").map_err(EvalError::Options)?,
        &mut episodes,
    )?;
    Ok(VariantsFit {
        variants,
        pace,
        episodes,
    })
}

/// The stage's report (`calibration-variants.md`).
pub fn variants_md(f: &VariantsFit) -> String {
    let mut out = String::from(
        "## PACE-A, -B, -C: the scale of their difficulty factor\n\n\
         Each variant keeps its preset's shape; k multiplies alpha_init, alpha_min and alpha_max. Bisection on ln k in [0.1, 3] until the variant's thinking seconds per episode on the 100 instances are the paper's.\n\n\
         | variant | k | alpha_init, min, max | think s | paper | pipeline s | paper |\n|---|---|---|---|---|---|---|\n",
    );
    for v in &f.variants {
        let _ = writeln!(
            out,
            "| `{}` | {:.4} | {:.3}, {:.3}, {:.3} | {:.1} | {:.2} | {:.1} | {:.2} |",
            v.method,
            v.k,
            v.alpha.0,
            v.alpha.1,
            v.alpha.2,
            v.think_s,
            v.paper_think_s,
            v.pipeline_s,
            v.paper_pipeline_s
        );
    }
    let pace = paper::row_for("main", "pace");
    let _ = writeln!(
        out,
        "| `pace` (not fitted) | 1 | 1.0, 0.5, 2.0 | {:.1} | {:.2} | {:.1} | {:.2} |\n\n{} episodes.",
        f.pace.0,
        pace.map_or(f64::NAN, |r| r.think_s),
        f.pace.1,
        pace.map_or(f64::NAN, |r| r.pipeline_s),
        f.episodes
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_variant_keeps_its_shape_and_its_other_fields() {
        let m = scaled_variant("pace-c", 0.5).unwrap();
        assert_eq!(
            (m.budget.alpha_init, m.budget.alpha_min, m.budget.alpha_max),
            (0.75, 0.5, 1.0)
        );
        // At its fitted k, a scaled variant is the preset as the paper ran it.
        for v in PACE_VARIANTS {
            assert_eq!(
                scaled_variant(v.name, v.k).unwrap(),
                paper_method(v.name).unwrap()
            );
        }
        assert!(!m.deadline_cut);
        let preset = paper_method("pace-c").unwrap();
        assert_eq!(m.budget.alpha_on_success, preset.budget.alpha_on_success);
        assert!(scaled_variant("react", 1.0).is_err());
    }
}
