//! `pace eval calibrate --only success`: the success curve with hard and easy states and
//! a decline with long thoughts (`p_floor`, `p_ceil`, `tau_tokens`, `difficulty_sigma`,
//! `overthink_tokens`), fitted by maximum likelihood to the paper's published counts of
//! the methods whose budgets do not adapt, then checked on those that do.
//!
//! Why a second success model: under one tau for every state, p(t) saturates by about
//! 300 tokens, so every method that thinks at all lands within a few points of the same
//! episode rate and their order is one draw's noise. The paper's figures need two more
//! things: states of different hardness (its sweep keeps rising up to 2,400 tokens, and
//! its adaptive allocator beats fixed budgets of the same mean), and a decline with very
//! long thoughts (ReAct+Think thinks about 4,800 tokens per step for 6 %, against 14 %
//! with thinking cut at 2,400).
//!
//! The method, as in the first success fit ([`super::calibrate`], stage 3):
//! 1. **Thinking received**: every fit row's method runs once on the 100 instances under
//!    the starting profile; every step's thinking tokens are kept.
//! 2. **S(q)**: the episode success rate when every answer is right with probability q,
//!    measured (`fixed-100`, every instance, several model seeds), made non-decreasing.
//! 3. **Likelihood**: a row's rate is S(mean over its steps of E_z[p(t, z)]), E_z over
//!    the states' hardness by quadrature; the fit maximises the binomial likelihood of
//!    the published counts (k of 100) by Nelder-Mead from several starts.
//!    `p_direct` is the q where S(q) is ReAct's 5 %.
//! 4. **Verification by simulation**: the fitted model runs the fit rows and the
//!    adaptive methods (PACE and its variants, PACE-Hard, Proportional, Adaptive) on
//!    every instance with several model seeds. Those rates, not the surrogate's, are the
//!    residuals; the adaptive rows are out of sample (S(mean p) cannot see that a DBA
//!    gives its budget to the states it failed on).
//!
//! `--sweep-margin Z` holds the sweep target as a constraint: a penalty in the
//! surrogate's objective when a sweep level's rate is less than Z binomial standard
//! deviations inside the paper's 95% interval, and candidates with more simulated sweep
//! levels inside are preferred over a better likelihood. Off by default: the `paper`
//! profile was fitted without it, and the one constrained fit (sigma_d 3) that put every
//! level inside lost the adaptive rows (bench/results/calibration_success_sweep_margin_2026-12-23/).

use super::calibrate::{
    DirectCheck, binomial_inside, binomial_nll, instances, isotonic, jobs_for, measure_s_of_q,
    nelder_mead, paper_method, run_batch, s_at, s_inverse, sigmoid, wins_per_replica,
};
use super::paper;
use super::runner::EvalError;
use super::stats;
use crate::config::MethodConfig;
use pace_llm_bridge::synthetic::ModelParams;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Arc;

/// The options of the success stage.
#[derive(Debug, Clone)]
pub struct SuccessFitOptions {
    /// The q grid of S(q): from, to, step.
    pub q_grid: (f64, f64, f64),
    /// Model seeds per instance for S(q).
    pub replicas: u64,
    /// Model seeds per instance when a candidate is simulated.
    pub verify_replicas: u64,
    /// The hardness values (difficulty_sigma) the profile holds the surrogate fit at,
    /// besides leaving it free.
    pub sigma_grid: Vec<f64>,
    /// The target as a constraint: every sweep level's expected rate at least
    /// this many binomial standard deviations (of one draw of 100) inside the paper's
    /// 95% Wilson interval, by a penalty in the surrogate's likelihood and by preferring
    /// candidates whose simulated levels are inside. `None`: the likelihood alone.
    pub sweep_margin: Option<f64>,
    /// Worker threads.
    pub workers: usize,
}

/// Weight of the sweep constraint, per squared standard deviation outside: large
/// against the likelihood's own slopes (a few units of nll per level), so the fit
/// treats it as a wall, yet smooth for Nelder-Mead.
const SWEEP_PENALTY: f64 = 100.0;

/// The penalty of a level whose expected rate is `rate` (a fraction) against the
/// interval `[lo, hi]` (percent) shrunk by `margin` standard deviations of one draw of
/// 100 at that rate: 0 inside, quadratic in the shortfall outside.
fn sweep_penalty(rate: f64, (lo, hi): (f64, f64), margin: f64) -> f64 {
    let sd = (rate * (1.0 - rate) / 100.0).sqrt().max(1e-3);
    let below = (lo / 100.0 + margin * sd - rate).max(0.0);
    let above = (rate - (hi / 100.0 - margin * sd)).max(0.0);
    SWEEP_PENALTY * ((below / sd).powi(2) + (above / sd).powi(2))
}

/// One published row the fit uses or checks.
#[derive(Debug, Clone, Serialize)]
pub struct FitRow {
    /// Our method name (`fixed-300`, `react-think`, ...).
    pub method: String,
    /// The paper's label.
    pub label: String,
    /// Whether the likelihood uses it (else: checked only).
    pub in_fit: bool,
    /// Mean thinking tokens per step received (step 1's run).
    pub tokens_per_step: f64,
    /// Mean p over its steps under the fitted curve (fit rows only).
    pub q: Option<f64>,
    /// The surrogate's rate S(q), % (fit rows only).
    pub predicted_sr: Option<f64>,
    /// Simulated rate over every instance and verification replica, %.
    pub simulated_sr: f64,
    /// Episodes behind it.
    pub simulated_n: usize,
    /// Its 95 % Wilson interval, %.
    pub simulated_ci: (f64, f64),
    /// The first replica alone (one draw of the 100 instances, as one `pace eval`), %.
    pub first_draw_sr: f64,
    /// The paper's rate, %.
    pub paper_sr: f64,
    /// The paper value's 95 % Wilson interval at n = 100, %.
    pub paper_ci: (f64, f64),
    /// The simulated rate lies inside it.
    pub inside: bool,
    /// Chance that one draw of 100 at the simulated rate lands inside the paper's
    /// interval.
    pub p_draw_inside: f64,
}

/// A pair of main-table methods whose order by success the paper and the simulation
/// give.
#[derive(Debug, Clone, Serialize)]
pub struct OrderPair {
    /// The pair.
    pub a: String,
    /// The pair.
    pub b: String,
    /// Paper: a's rate minus b's, points.
    pub paper_delta: f64,
    /// Simulation (every replica): a's rate minus b's, points.
    pub simulated_delta: f64,
    /// Same sign, or the paper ties them.
    pub agrees: bool,
}

/// One candidate of the fit: the surrogate's optimum with the hardness free (`None`) or
/// held at a grid value, and its simulation on every row.
#[derive(Debug, Clone, Serialize)]
pub struct ProfilePoint {
    /// The hardness the surrogate fit was held at (`None`: free).
    pub sigma_grid: Option<f64>,
    /// The candidate's parameters.
    pub params: ModelParams,
    /// The surrogate's negative log-likelihood of the fit rows' counts, and its
    /// Nelder-Mead evaluations.
    pub surrogate_nll: f64,
    /// See `surrogate_nll`.
    pub surrogate_evals: usize,
    /// Negative log-likelihood of every row's published count (fit and check) at the
    /// simulated rates.
    pub simulated_nll: f64,
    /// Simulated success rate per row, %.
    pub sr: Vec<(String, f64)>,
    /// Sweep levels whose simulated rate (every replica) is inside the paper's interval.
    pub sweep_inside: usize,
}

/// Nelder-Mead starts of the surrogate fit, in its coordinates (logit p_floor, logit of
/// p_ceil's share above it, ln tau, ln sigma_d, ln T_o), and the initial steps.
const SURROGATE_STARTS: [[f64; 5]; 4] = [
    [-6.0, 0.0, 4.5, 0.0, 9.0],
    [-4.0, 0.3, 6.0, 0.3, 9.5],
    [-3.0, 0.0, 5.0, -0.5, 10.5],
    [-5.0, 0.5, 7.0, 0.7, 8.5],
];
const SURROGATE_STEP: [f64; 5] = [1.0, 1.0, 0.7, 0.5, 0.7];

/// The stage's result.
#[derive(Debug, Clone, Serialize)]
pub struct SuccessFit {
    /// The parameters, on top of the starting profile.
    pub params: ModelParams,
    /// S(q) as measured and made non-decreasing.
    pub s_of_q_measured: Vec<(f64, f64)>,
    /// The curve the likelihood uses.
    pub s_of_q: Vec<(f64, f64)>,
    /// Every candidate: the hardness free, then held at each grid value.
    pub profile: Vec<ProfilePoint>,
    /// The index of the chosen candidate in `profile` (least simulated nll).
    pub chosen: usize,
    /// Every row, fit and check.
    pub rows: Vec<FitRow>,
    /// Main-table pairs by success rate.
    pub order: Vec<OrderPair>,
    /// ReAct with the refitted `p_direct`.
    pub direct: Vec<DirectCheck>,
    /// The sweep constraint's margin in standard deviations (`None`: off).
    pub sweep_margin: Option<f64>,
    /// Episodes run.
    pub episodes: usize,
}

/// The rows of the fit: budgets that do not adapt (the sweep, HB512) and no control at
/// all (ReAct+Think), plus PACE-Soft, whose thoughts follow its prompt only weakly and
/// so are the only published rate between 2,400 tokens and none cut.
fn fit_rows() -> Vec<(String, paper::PaperRow)> {
    let mut v = sweep_rows();
    for m in ["react-think", "react-think-hb512"] {
        v.extend(paper::row_for("main", m).map(|r| (m.to_string(), r)));
    }
    v.extend(paper::row_for("control", "pace-soft").map(|r| ("pace-soft".to_string(), r)));
    v
}

/// The budget sweep's levels as rows (`fixed-N` and the paper's figures).
fn sweep_rows() -> Vec<(String, paper::PaperRow)> {
    paper::SWEEP
        .iter()
        .map(|(b, r)| (format!("fixed-{b}"), *r))
        .collect()
}

/// Whether a fit row is a level of the budget sweep (the rows the target holds).
fn is_sweep_level(method: &str) -> bool {
    paper::SWEEP
        .iter()
        .any(|(b, _)| method == format!("fixed-{b}"))
}

/// The rows checked only: budgets that adapt to the episode.
fn check_rows() -> Vec<(String, paper::PaperRow)> {
    let mut v = Vec::new();
    for m in ["pace", "pace-a", "pace-b", "pace-c"] {
        v.extend(paper::row_for("main", m).map(|r| (m.to_string(), r)));
    }
    v.extend(paper::row_for("control", "pace-hard").map(|r| ("pace-hard".to_string(), r)));
    for m in ["proportional", "adaptive"] {
        v.extend(paper::row_for("allocation", m).map(|r| (m.to_string(), r)));
    }
    v
}

/// Thinking tokens received per step, as a histogram (tokens -> steps).
type Received = BTreeMap<u32, u32>;

fn mean_p(params: &ModelParams, received: &Received) -> f64 {
    let curve = params.success_curve();
    let steps: u32 = received.values().sum();
    if steps == 0 {
        return params.p_floor;
    }
    received
        .iter()
        .map(|(&t, &n)| curve.mean_p(t) * f64::from(n))
        .sum::<f64>()
        / f64::from(steps)
}

/// Parameters from the optimiser's unconstrained coordinates.
fn from_x(start: &ModelParams, x: &[f64]) -> ModelParams {
    let p_floor = sigmoid(x[0]);
    ModelParams {
        p_floor,
        p_ceil: p_floor + (1.0 - p_floor) * sigmoid(x[1]),
        tau_tokens: x[2].exp(),
        difficulty_sigma: Some(x[3].exp()),
        overthink_tokens: Some(x[4].exp()),
        ..start.clone()
    }
}

/// Runs the stage on top of `start`.
pub fn fit_success(
    start: &ModelParams,
    o: &SuccessFitOptions,
    mut progress: impl FnMut(&str),
) -> Result<SuccessFit, EvalError> {
    let all = instances(usize::MAX)?;
    let n = all.len();
    let mut episodes = 0usize;
    let method = |m: &str| paper_method(m).map(Arc::new).map_err(EvalError::Options);
    let fit = fit_rows();
    let checks = check_rows();

    // 1. Thinking received per step, under the starting profile.
    let fit_methods: Vec<Arc<MethodConfig>> = fit
        .iter()
        .map(|(m, _)| method(m))
        .collect::<Result<_, _>>()?;
    let sums = run_batch(&jobs_for(&fit_methods, &all, 0), start, o.workers)?;
    episodes += sums.len();
    let received: Vec<Received> = (0..fit.len())
        .map(|i| {
            let mut h = Received::new();
            for s in &sums[i * n..(i + 1) * n] {
                for r in &s.records {
                    *h.entry(r.tokens).or_default() += 1;
                }
            }
            h
        })
        .collect();
    progress(&format!(
        "success fit: thinking received on {} rows ({} episodes)",
        fit.len(),
        sums.len()
    ));

    // 2. S(q).
    let s_of_q_measured = measure_s_of_q(
        start,
        &all,
        o.q_grid,
        o.replicas,
        o.workers,
        &mut episodes,
        &mut progress,
    )?;
    let s_of_q = isotonic(&s_of_q_measured);

    // 3. Maximum likelihood of the published counts through the surrogate, with the
    // hardness free, then held at each value of the profile grid.
    let counts: Vec<f64> = fit.iter().map(|(_, r)| r.sr.round()).collect();
    // The interval each sweep level must land in (None: not a sweep level).
    let sweep_bounds: Vec<Option<(f64, f64)>> = fit
        .iter()
        .zip(&counts)
        .map(|((m, _), &k)| is_sweep_level(m).then(|| wilson_pct(k as u64, 100)))
        .collect();
    let react_sr = paper::row_for("main", "react").map_or(5.0, |r| r.sr) / 100.0;
    let p_direct = Some(s_inverse(&s_of_q, react_sr));
    let surrogate = |sigma: Option<f64>| -> (ModelParams, f64, usize) {
        let full = |x: &[f64]| -> Vec<f64> {
            match sigma {
                // The grid's value, on the optimiser's log scale (0 is far below any
                // effect: e^-30).
                Some(s) => vec![x[0], x[1], x[2], s.max(1e-13).ln(), x[3]],
                None => x.to_vec(),
            }
        };
        // (likelihood, penalty) of the fit rows.
        let score = |x: &[f64]| -> (f64, f64) {
            let p = from_x(start, &full(x));
            received
                .iter()
                .zip(&counts)
                .zip(&sweep_bounds)
                .map(|((h, &k), bounds)| {
                    let rate = s_at(&s_of_q, mean_p(&p, h));
                    let wall = match (bounds, o.sweep_margin) {
                        (Some(b), Some(z)) => sweep_penalty(rate, *b, z),
                        _ => 0.0,
                    };
                    (binomial_nll(k, 100.0, rate), wall)
                })
                .fold((0.0, 0.0), |(a, b), (c, d)| (a + c, b + d))
        };
        let objective = |x: &[f64]| -> f64 {
            let (nll, wall) = score(x);
            nll + wall
        };
        let (mut best, mut evals) = ((Vec::new(), f64::INFINITY, 0usize), 0);
        for x0 in SURROGATE_STARTS {
            let (x0, step): (Vec<f64>, Vec<f64>) = match sigma {
                Some(_) => (
                    [&x0[..3], &x0[4..]].concat(),
                    [&SURROGATE_STEP[..3], &SURROGATE_STEP[4..]].concat(),
                ),
                None => (x0.to_vec(), SURROGATE_STEP.to_vec()),
            };
            let r = nelder_mead(&objective, &x0, &step, 3000, 1e-12);
            evals += r.2;
            if r.1 < best.1 {
                best = r;
            }
        }
        let params = ModelParams {
            p_direct,
            ..from_x(start, &full(&best.0))
        };
        (params, score(&best.0).0, evals)
    };

    // 4. Every candidate, simulated on every row (fit and check) and ReAct with the
    // same model seeds; the one whose simulated rates give the published counts the
    // highest likelihood wins.
    let mut names: Vec<(String, paper::PaperRow, bool)> =
        fit.iter().map(|(m, r)| (m.clone(), *r, true)).collect();
    names.extend(checks.iter().map(|(m, r)| (m.clone(), *r, false)));
    let react = paper::row_for("main", "react")
        .ok_or_else(|| EvalError::Options("the paper's main table has no react row".into()))?;
    names.push(("react".into(), react, false));
    let methods: Vec<Arc<MethodConfig>> = names
        .iter()
        .map(|(m, _, _)| method(m))
        .collect::<Result<_, _>>()?;
    let mut candidates = Vec::new();
    let grid: Vec<Option<f64>> = std::iter::once(None)
        .chain(o.sigma_grid.iter().copied().map(Some))
        .collect();
    for sigma in grid {
        let (params, nll, evals) = surrogate(sigma);
        progress(&format!(
            "success fit ({}): p_floor {:.4}, p_ceil {:.4}, tau {:.1}, sigma_d {:.3}, overthink {}: surrogate nll {nll:.3} ({evals} evaluations)",
            sigma.map_or("free".to_string(), |s| format!("sigma_d = {s}")),
            params.p_floor,
            params.p_ceil,
            params.tau_tokens,
            params.difficulty_sigma.unwrap_or(0.0),
            overthink(params.overthink_tokens),
        ));
        let wins = wins_per_replica(
            &methods,
            &all,
            &params,
            o.verify_replicas,
            o.workers,
            &mut episodes,
        )?;
        let simulated_nll: f64 = names
            .iter()
            .zip(&wins)
            .map(|((_, row, _), w)| {
                let rate = w.iter().sum::<usize>() as f64 / (n * w.len()).max(1) as f64;
                binomial_nll(row.sr.round(), 100.0, rate)
            })
            .sum();
        progress(&format!(
            "success fit: simulated nll of every row {simulated_nll:.3}"
        ));
        let sr: Vec<(String, f64)> = names
            .iter()
            .zip(&wins)
            .map(|((m, _, _), w)| {
                let rate = w.iter().sum::<usize>() as f64 / (n * w.len()).max(1) as f64;
                (m.clone(), 100.0 * rate)
            })
            .collect();
        let sweep_inside = names
            .iter()
            .zip(&sr)
            .filter(|((m, row, _), (_, rate))| {
                let (lo, hi) = wilson_pct(row.sr.round() as u64, 100);
                is_sweep_level(m) && *rate >= lo - 1e-9 && *rate <= hi + 1e-9
            })
            .count();
        candidates.push((
            ProfilePoint {
                sigma_grid: sigma,
                params,
                surrogate_nll: nll,
                surrogate_evals: evals,
                simulated_nll,
                sr,
                sweep_inside,
            },
            wins,
        ));
    }
    // Under the constraint, the most sweep levels inside first; then the likelihood.
    let best_i = (0..candidates.len())
        .min_by(|&a, &b| {
            let (a, b) = (&candidates[a].0, &candidates[b].0);
            let inside = |c: &ProfilePoint| {
                if o.sweep_margin.is_some() {
                    c.sweep_inside
                } else {
                    0
                }
            };
            inside(b)
                .cmp(&inside(a))
                .then(a.simulated_nll.total_cmp(&b.simulated_nll))
        })
        .unwrap_or(0);
    let (chosen, chosen_wins) = &candidates[best_i];
    let fitted = chosen.params.clone();
    let mut rows = Vec::new();
    for (i, (m, paper_row, in_fit)) in names.iter().enumerate() {
        let q = in_fit.then(|| mean_p(&fitted, &received[i]));
        let tokens_per_step = received.get(i).filter(|_| *in_fit).map_or(f64::NAN, |h| {
            let steps: u32 = h.values().sum();
            h.iter()
                .map(|(&t, &c)| f64::from(t) * f64::from(c))
                .sum::<f64>()
                / f64::from(steps.max(1))
        });
        rows.push(FitRow {
            in_fit: *in_fit,
            tokens_per_step,
            q,
            predicted_sr: q.map(|q| 100.0 * s_at(&s_of_q, q)),
            ..simulated_row(m, paper_row, &chosen_wins[i], n)
        });
    }
    let profile = candidates.into_iter().map(|(p, _)| p).collect();
    let order = main_order(&rows);
    let react_row = rows.iter().find(|r| r.method == "react");
    let direct = vec![DirectCheck {
        what: "ReAct SR %".into(),
        paper: react.sr,
        simulated: react_row.map_or(f64::NAN, |r| r.simulated_sr),
    }];
    Ok(SuccessFit {
        params: fitted,
        s_of_q_measured,
        s_of_q,
        profile,
        chosen: best_i,
        rows,
        order,
        direct,
        sweep_margin: o.sweep_margin,
        episodes,
    })
}

pub(super) fn wilson_pct(k: u64, n: u64) -> (f64, f64) {
    stats::wilson(k, n, 0.95)
        .map(|c| (100.0 * c.lo, 100.0 * c.hi))
        .unwrap_or((0.0, 100.0))
}

/// A row's simulated rate from its wins per replica (of `n` instances each), against the
/// paper's; a checked row (no fit fields).
fn simulated_row(method: &str, paper_row: &paper::PaperRow, wins: &[usize], n: usize) -> FitRow {
    let total: usize = wins.iter().sum();
    let sim_n = n * wins.len();
    let sim = 100.0 * total as f64 / sim_n.max(1) as f64;
    let paper_ci = wilson_pct(paper_row.sr.round() as u64, 100);
    FitRow {
        method: method.to_string(),
        label: paper_row.label.to_string(),
        in_fit: false,
        tokens_per_step: f64::NAN,
        q: None,
        predicted_sr: None,
        simulated_sr: sim,
        simulated_n: sim_n,
        simulated_ci: wilson_pct(total as u64, sim_n as u64),
        first_draw_sr: 100.0 * wins.first().copied().unwrap_or(0) as f64 / n.max(1) as f64,
        paper_sr: paper_row.sr,
        paper_ci,
        inside: sim >= paper_ci.0 - 1e-9 && sim <= paper_ci.1 + 1e-9,
        p_draw_inside: binomial_inside(100, sim / 100.0, paper_ci.0, paper_ci.1),
    }
}

/// `--only check`: the profile as it is, every published row with a success rate
/// (the sweep, the main table with IO, the control and allocation ablations) simulated
/// with `replicas` model seeds per instance: the expected rates against the paper's
/// intervals, and the main table's order by success rate in expectation.
#[derive(Debug, Clone, Serialize)]
pub struct ProfileCheck {
    /// The profile checked.
    pub params: ModelParams,
    /// Model seeds per instance.
    pub replicas: u64,
    /// Every row.
    pub rows: Vec<FitRow>,
    /// Main-table pairs by success rate.
    pub order: Vec<OrderPair>,
    /// Draws (replicas) whose nine sweep levels all lie inside the paper's intervals.
    pub sweep_draws_all_inside: usize,
    /// Episodes run.
    pub episodes: usize,
}

/// The rows of the check: every method of every published table, once.
fn check_profile_rows() -> Vec<(String, paper::PaperRow)> {
    let mut v = sweep_rows();
    for (m, r) in paper::MAIN {
        v.push((m.to_string(), r));
    }
    for m in ["pace-hard", "pace-soft", "pace-none"] {
        v.extend(paper::row_for("control", m).map(|r| (m.to_string(), r)));
    }
    for m in ["proportional", "adaptive"] {
        v.extend(paper::row_for("allocation", m).map(|r| (m.to_string(), r)));
    }
    v
}

/// Runs the check stage.
pub fn check_profile(
    params: &ModelParams,
    replicas: u64,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<ProfileCheck, EvalError> {
    let all = instances(usize::MAX)?;
    let n = all.len();
    let names = check_profile_rows();
    let methods: Vec<Arc<MethodConfig>> = names
        .iter()
        .map(|(m, _)| paper_method(m).map(Arc::new).map_err(EvalError::Options))
        .collect::<Result<_, _>>()?;
    let mut episodes = 0;
    progress(&format!(
        "check: {} rows x {n} instances x {replicas} model seeds",
        names.len()
    ));
    let wins = wins_per_replica(&methods, &all, params, replicas, workers, &mut episodes)?;
    let rows: Vec<FitRow> = names
        .iter()
        .zip(&wins)
        .map(|((m, r), w)| simulated_row(m, r, w, n))
        .collect();
    let sweep: Vec<(&Vec<usize>, (f64, f64))> = names
        .iter()
        .zip(&wins)
        .filter(|((m, _), _)| is_sweep_level(m))
        .map(|((_, r), w)| (w, wilson_pct(r.sr.round() as u64, 100)))
        .collect();
    let sweep_draws_all_inside = (0..replicas as usize)
        .filter(|&d| {
            sweep.iter().all(|(w, (lo, hi))| {
                let sr = 100.0 * w[d] as f64 / n.max(1) as f64;
                sr >= lo - 1e-9 && sr <= hi + 1e-9
            })
        })
        .count();
    Ok(ProfileCheck {
        params: params.clone(),
        replicas,
        order: main_order(&rows),
        rows,
        sweep_draws_all_inside,
        episodes,
    })
}

/// The check's report (`calibration-check.md`).
pub fn check_md(c: &ProfileCheck) -> String {
    let mut out = format!(
        "## The profile in expectation\n\n\
         Profile `{}` as it is (no fit): every published row simulated on the 100 instances with {} model seeds each ({} episodes). Simulated rates are a property of the simulation.\n\n\
         | row | method | simulated % [95% CI] | one draw % (replica 0) | paper % [95% CI] | inside | P(draw inside) |\n|---|---|---|---|---|---|---|\n",
        c.params.profile, c.replicas, c.episodes
    );
    for r in &c.rows {
        let _ = writeln!(
            out,
            "| {} | `{}` | {:.2} [{:.1}, {:.1}] (n = {}) | {:.0} | {:.0} [{:.1}, {:.1}] | {} | {:.2} |",
            r.label,
            r.method,
            r.simulated_sr,
            r.simulated_ci.0,
            r.simulated_ci.1,
            r.simulated_n,
            r.first_draw_sr,
            r.paper_sr,
            r.paper_ci.0,
            r.paper_ci.1,
            if r.inside { "yes" } else { "**no**" },
            r.p_draw_inside,
        );
    }
    let sweep_inside = c
        .rows
        .iter()
        .filter(|r| is_sweep_level(&r.method) && r.inside)
        .count();
    let _ = writeln!(
        out,
        "\nSweep: {sweep_inside} of {} levels inside the paper's interval in expectation; {} of {} draws of 100 (replicas) have all of them inside.",
        paper::SWEEP.len(),
        c.sweep_draws_all_inside,
        c.replicas
    );
    order_md(&mut out, &c.order);
    out
}

/// The order table, shared by the fit's and the check's reports.
fn order_md(out: &mut String, order: &[OrderPair]) {
    let agree = order.iter().filter(|o| o.agrees).count();
    let _ = writeln!(
        out,
        "\n### Main-table order by success rate\n\n{agree} of {} pairs in the paper's order (a tie in the paper agrees with either order).\n\n| a | b | paper a - b | simulated a - b | agrees |\n|---|---|---|---|---|",
        order.len()
    );
    for o in order {
        let _ = writeln!(
            out,
            "| `{}` | `{}` | {:+.0} | {:+.1} | {} |",
            o.a,
            o.b,
            o.paper_delta,
            o.simulated_delta,
            if o.agrees { "yes" } else { "**no**" }
        );
    }
}

/// Every pair of main-table methods among `rows`, by success rate: the paper's order
/// against the simulation's (a tie in the paper agrees with any order).
fn main_order(rows: &[FitRow]) -> Vec<OrderPair> {
    let main: Vec<&FitRow> = paper::MAIN
        .iter()
        .filter_map(|(m, _)| rows.iter().find(|r| r.method == *m))
        .collect();
    let mut out = Vec::new();
    for (i, a) in main.iter().enumerate() {
        for b in &main[i + 1..] {
            let paper_delta = a.paper_sr - b.paper_sr;
            let simulated_delta = a.simulated_sr - b.simulated_sr;
            out.push(OrderPair {
                a: a.method.clone(),
                b: b.method.clone(),
                paper_delta,
                simulated_delta,
                agrees: paper_delta == 0.0 || paper_delta * simulated_delta > 0.0,
            });
        }
    }
    out
}

fn overthink(t: Option<f64>) -> String {
    match t {
        Some(t) if t < 1e7 => format!("{t:.0}"),
        _ => "none (> 10^7)".into(),
    }
}

/// The stage's report (`calibration-success.md`).
pub fn success_md(f: &SuccessFit) -> String {
    let p = &f.params;
    let mut out = String::from("## The success curve with hard states and overthinking\n\n");
    let _ = writeln!(
        out,
        "p(t, z) = (p_floor + (p_ceil - p_floor)(1 - e^(-t / (tau e^(sigma_d z))))) e^(-t / T_o), z ~ N(0, 1) per state.\n\n\
         | parameter | chosen |\n|---|---|\n\
         | p_floor | {:.4} |\n| p_ceil | {:.4} |\n| tau_tokens | {:.1} |\n| difficulty_sigma | {:.3} |\n| overthink_tokens (T_o) | {} |\n| p_direct (S(q) = ReAct's rate) | {:.4} |\n\n\
         {} episodes in all.\n\n\
         ### Candidates\n\n\
         The surrogate (S(mean p) as each fit row's rate, maximum likelihood of the published counts, Nelder-Mead from 4 starts) with the hardness free, then held at each grid value; each candidate then simulated on every row with the same model seeds. {}\n\n\
         | sigma_d | p_floor | p_ceil | tau | T_o | surrogate nll (fit rows) | simulated nll (every row) | sweep levels inside (simulated) | chosen |\n|---|---|---|---|---|---|---|---|---|",
        p.p_floor,
        p.p_ceil,
        p.tau_tokens,
        p.difficulty_sigma.unwrap_or(0.0),
        overthink(p.overthink_tokens),
        p.p_direct.unwrap_or(f64::NAN),
        f.episodes,
        match f.sweep_margin {
            Some(z) => format!(
                "The target held as a constraint: the surrogate's rate at every sweep level at least {z} binomial sd (one draw of 100) inside the paper's 95% interval (a penalty of {SWEEP_PENALTY} per squared sd outside, not part of the nll shown). The chosen candidate has the most simulated sweep levels inside, then the least simulated negative log-likelihood of all {} published counts.",
                f.rows.len()
            ),
            None => format!(
                "The chosen one has the least simulated negative log-likelihood of all {} published counts.",
                f.rows.len()
            ),
        },
    );
    for (i, c) in f.profile.iter().enumerate() {
        let _ = writeln!(
            out,
            "| {} | {:.4} | {:.4} | {:.1} | {} | {:.3} | {:.3} | {} of {} | {} |",
            c.sigma_grid.map_or_else(
                || format!("free: {:.3}", c.params.difficulty_sigma.unwrap_or(0.0)),
                |s| format!("{s}")
            ),
            c.params.p_floor,
            c.params.p_ceil,
            c.params.tau_tokens,
            overthink(c.params.overthink_tokens),
            c.surrogate_nll,
            c.simulated_nll,
            c.sweep_inside,
            paper::SWEEP.len(),
            if i == f.chosen { "**yes**" } else { "" },
        );
    }
    out.push_str("\nSimulated success rate per row and candidate, %:\n\n| row |");
    for c in &f.profile {
        let _ = write!(
            out,
            " {} |",
            c.sigma_grid
                .map_or("free".to_string(), |s| format!("sigma_d {s}"))
        );
    }
    out.push_str(" paper |\n|---|");
    for _ in &f.profile {
        out.push_str("---|");
    }
    out.push_str("---|\n");
    for (i, r) in f.rows.iter().enumerate() {
        let _ = write!(out, "| `{}` |", r.method);
        for c in &f.profile {
            let _ = write!(out, " {:.1} |", c.sr.get(i).map_or(f64::NAN, |x| x.1));
        }
        let _ = writeln!(out, " {:.0} |", r.paper_sr);
    }
    out.push('\n');
    out.push_str(
        "### Residuals of the chosen candidate (simulated: every instance, every replica)\n\n\
         | row | method | role | tokens/step | q | S(q) % | simulated % [95% CI] | one draw % | paper % [95% CI] | inside | P(draw inside) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
    for r in &f.rows {
        let _ = writeln!(
            out,
            "| {} | `{}` | {} | {} | {} | {} | {:.1} [{:.1}, {:.1}] (n = {}) | {:.0} | {:.0} [{:.1}, {:.1}] | {} | {:.2} |",
            r.label,
            r.method,
            if r.in_fit { "fit" } else { "check" },
            if r.tokens_per_step.is_finite() {
                format!("{:.0}", r.tokens_per_step)
            } else {
                "-".into()
            },
            opt(r.q, 3),
            opt(r.predicted_sr, 1),
            r.simulated_sr,
            r.simulated_ci.0,
            r.simulated_ci.1,
            r.simulated_n,
            r.first_draw_sr,
            r.paper_sr,
            r.paper_ci.0,
            r.paper_ci.1,
            if r.inside { "yes" } else { "**no**" },
            r.p_draw_inside,
        );
    }
    order_md(&mut out, &f.order);
    out.push_str("\n### S(q)\n\n| q | measured % | non-decreasing % |\n|---|---|---|\n");
    for ((q, m), (_, s)) in f.s_of_q_measured.iter().zip(&f.s_of_q) {
        let _ = writeln!(out, "| {q:.3} | {:.1} | {:.1} |", 100.0 * m, 100.0 * s);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::suite::SWEEP_LEVELS;

    #[test]
    fn the_rows_cover_the_sweep_and_the_adaptive_methods() {
        let fit = fit_rows();
        assert_eq!(fit.len(), SWEEP_LEVELS.len() + 3);
        assert!(fit.iter().any(|(m, _)| m == "react-think"));
        let checks = check_rows();
        assert!(checks.iter().any(|(m, _)| m == "pace-c"));
        assert!(checks.iter().any(|(m, _)| m == "adaptive"));
        for (m, _) in fit.iter().chain(&checks) {
            paper_method(m).unwrap();
        }
    }

    #[test]
    fn the_sweep_constraint_is_a_wall_outside_the_shrunk_interval_only() {
        // 14 of 100: Wilson [8.5, 22.1] %. At 12 % one draw's sd is 3.25 points, so
        // one sd inside the lower bound is 11.75 %: 12 % is free, 10 % is not.
        let bounds = (8.5, 22.1);
        assert_eq!(sweep_penalty(0.12, bounds, 1.0), 0.0);
        let short = sweep_penalty(0.10, bounds, 1.0);
        assert!(short > 0.0);
        // Farther out costs more, on either side.
        assert!(sweep_penalty(0.07, bounds, 1.0) > short);
        assert!(sweep_penalty(0.21, bounds, 1.0) > 0.0);
        assert_eq!(sweep_penalty(0.15, bounds, 1.0), 0.0);
        // With no margin the interval itself is the wall.
        assert_eq!(sweep_penalty(0.086, bounds, 0.0), 0.0);
        assert!(sweep_penalty(0.084, bounds, 0.0) > 0.0);
        // At 10 % the sd is 3 points: the wall is at 11.5 %, half an sd away.
        let want = SWEEP_PENALTY * 0.5f64.powi(2);
        assert!((short - want).abs() < 1e-9, "{short} vs {want}");
    }

    /// The calibration's acceptance check, slow (about 4 minutes on 2 cores, release):
    /// `cargo test --release -p pace-executive --lib -- --ignored --nocapture
    /// every_sweep_level`. Under the `paper` profile, every sweep level's rate over 8
    /// model seeds per instance (n = 800) lies inside the paper value's 95% Wilson
    /// interval at n = 100: the target in expectation. One draw of 100 per level
    /// (what `pace eval` reports) can still fall outside.
    #[test]
    #[ignore = "slow: 7,200 episodes"]
    fn every_sweep_level_lies_inside_the_papers_interval_in_expectation() {
        let all = instances(usize::MAX).unwrap();
        let params = pace_llm_bridge::synthetic::Profile::Paper.params();
        let levels = sweep_rows();
        let methods: Vec<Arc<MethodConfig>> = levels
            .iter()
            .map(|(m, _)| Arc::new(paper_method(m).unwrap()))
            .collect();
        let mut episodes = 0;
        let wins = wins_per_replica(&methods, &all, &params, 8, 2, &mut episodes).unwrap();
        let mut outside = Vec::new();
        for ((m, row), w) in levels.iter().zip(&wins) {
            let rate = 100.0 * w.iter().sum::<usize>() as f64 / (all.len() * w.len()) as f64;
            let ci = stats::wilson(row.sr.round() as u64, 100, 0.95).unwrap();
            let (lo, hi) = (100.0 * ci.lo, 100.0 * ci.hi);
            eprintln!(
                "{m}: {rate:.2} % over {} episodes (per draw of 100: {w:?}); paper {} [{lo:.1}, {hi:.1}]",
                all.len() * w.len(),
                row.sr
            );
            if !(lo..=hi).contains(&rate) {
                outside.push(m.clone());
            }
        }
        assert!(
            outside.is_empty(),
            "outside the paper's interval: {outside:?}"
        );
    }

    #[test]
    fn the_check_covers_every_published_rate_once() {
        let rows = check_profile_rows();
        let names: Vec<&str> = rows.iter().map(|(m, _)| m.as_str()).collect();
        assert_eq!(rows.len(), 9 + 9 + 3 + 2, "{names:?}");
        for m in [
            "io",
            "io-think",
            "fixed-2400",
            "pace-c",
            "pace-none",
            "adaptive",
        ] {
            assert!(names.contains(&m), "{m} missing: {names:?}");
            paper_method(m).unwrap();
        }
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "a row twice: {names:?}");
    }

    #[test]
    fn a_simulated_row_counts_every_replica_and_keeps_the_first_draw() {
        let row = paper::row_for("main", "pace").unwrap();
        let r = simulated_row("pace", &row, &[7, 13], 100);
        assert_eq!(r.simulated_n, 200);
        assert!((r.simulated_sr - 10.0).abs() < 1e-12);
        assert!((r.first_draw_sr - 7.0).abs() < 1e-12);
        assert!(r.inside, "10 % inside [5.5, 17.4]");
        // The paper's 10 of 100: Wilson [5.52, 17.44] (statsmodels proportion_confint
        // method="wilson").
        assert!((r.paper_ci.0 - 5.52).abs() < 0.01 && (r.paper_ci.1 - 17.44).abs() < 0.01);
        let low = simulated_row("pace", &row, &[2, 2], 100);
        assert!(!low.inside && low.p_draw_inside < 0.1);
    }

    #[test]
    fn the_check_report_is_markdown_with_every_row_and_the_order() {
        let main = paper::row_for("main", "pace").unwrap();
        let react = paper::row_for("main", "react").unwrap();
        let rows = vec![
            simulated_row("pace", &main, &[10], 100),
            simulated_row("react", &react, &[4], 100),
        ];
        let c = ProfileCheck {
            params: pace_llm_bridge::synthetic::Profile::Paper.params(),
            replicas: 1,
            order: main_order(&rows),
            rows,
            sweep_draws_all_inside: 0,
            episodes: 200,
        };
        let md = check_md(&c);
        assert!(md.lines().all(|l| !l.starts_with(' ')), "{md}");
        assert!(
            md.contains("| PACE (default) | `pace` | 10.00 [5.5, 17.4] (n = 100) | 10 |"),
            "{md}"
        );
        assert!(md.contains("1 of 1 pairs in the paper's order"), "{md}");
    }

    #[test]
    fn only_the_sweep_levels_are_held() {
        assert!(is_sweep_level("fixed-2400") && is_sweep_level("fixed-30"));
        assert!(!is_sweep_level("fixed-512") && !is_sweep_level("react-think-hb512"));
        assert!(!is_sweep_level("pace-soft"));
    }

    #[test]
    fn the_mean_p_weighs_every_step() {
        let p = ModelParams {
            p_floor: 0.1,
            p_ceil: 0.5,
            tau_tokens: 100.0,
            difficulty_sigma: None,
            overthink_tokens: None,
            ..pace_llm_bridge::synthetic::Profile::Paper.params()
        };
        let h: Received = [(0, 3), (100_000, 1)].into_iter().collect();
        assert!((mean_p(&p, &h) - (3.0 * 0.1 + 0.5) / 4.0).abs() < 1e-9);
        assert_eq!(mean_p(&p, &Received::new()), 0.1);
    }

    #[test]
    fn a_tie_in_the_paper_agrees_with_either_order() {
        let row = |m: &str, paper_sr: f64, simulated_sr: f64| FitRow {
            method: m.into(),
            label: m.into(),
            in_fit: false,
            tokens_per_step: f64::NAN,
            q: None,
            predicted_sr: None,
            simulated_sr,
            simulated_n: 100,
            simulated_ci: (0.0, 100.0),
            first_draw_sr: simulated_sr,
            paper_sr,
            paper_ci: (0.0, 100.0),
            inside: true,
            p_draw_inside: 1.0,
        };
        let rows = [
            row("pace", 10.0, 8.0),
            row("pace-a", 10.0, 9.0),
            row("react", 5.0, 9.5),
        ];
        let order = main_order(&rows);
        assert_eq!(order.len(), 3);
        // In the main table's order: ReAct before PACE.
        let find = |a: &str, b: &str| order.iter().find(|o| o.a == a && o.b == b).unwrap();
        assert!(find("pace", "pace-a").agrees);
        assert!(!find("react", "pace").agrees);
        assert!(!find("react", "pace-a").agrees);
    }
}
