//! `pace eval calibrate`: fits the synthetic model's parameters to the paper's tables by
//! running the real executive in virtual time (SYNTHETIC.md, "Calibration", explains the
//! method and gives the result).
//!
//! Two fits, each a least-squares problem solved by Nelder-Mead on the episodes' own
//! figures:
//! 1. **Time** (`ttft_base_s`, `soft_compliance`, `soft_noise_sigma`): thinking seconds
//!    per step of the nine sweep levels and of PACE-Soft, and PACE-Soft's hiding rate,
//!    as relative residuals. Virtual time makes these smooth in the parameters.
//! 2. **Success** (`p_floor`, `p_ceil`, `tau_tokens`). Episode success is a product of
//!    many steps and their recoveries, so it is not fitted per step in the abstract:
//!    first the executive measures S(q), the episode success rate when every answer is
//!    right with probability q (a grid of q, every instance, several model seeds); then
//!    each sweep level's per-step correctness is the mean of p(t) over the thinking
//!    tokens t its steps actually received (measured in fit 1's runs), and the fit
//!    maximises the binomial likelihood of the sweep's published counts (k of 100 per
//!    level) with S(mean p(t_b)) as level b's rate. The fitted model is then run on the
//!    sweep (every instance) and its simulated success rates are the residuals
//!    reported, beside the paper's 95% Wilson intervals. `p_direct` (answers without
//!    thinking) is the q at which S(q) is ReAct's rate.
//! 3. **Open-loop plans** (`plan_line_p`, [`fit_plans`]): the probability that one line
//!    of a whole-plan answer is the oracle's, found by bisection so that IO's mean steps
//!    on every instance are the paper's (steps rise with it: the same draws decide each
//!    line, so a higher probability keeps a superset of lines).
//!
//! Budgets are the paper's (`--budgets paper`: tokens only, fixed overhead), because the
//! paper's figures come from methods without a deadline cut.

use super::paper;
use super::runner::EvalError;
use super::stats;
use super::suite::SWEEP_LEVELS;
use crate::config::MethodConfig;
use crate::oracle::RobotouilleOracle;
use crate::run::virtual_time::{VirtualSetup, run_virtual};
use crate::run::{RunSpec, Summary};
use pace_llm_bridge::synthetic::ModelParams;
use pace_llm_bridge::{Dialect, ServerConfig};
use pace_sim::Problem;
use serde::Serialize;
use std::fmt::Write as _;
use std::sync::Arc;

/// A method as the paper ran it: budgets in tokens only, the fixed overhead.
pub fn paper_method(name: &str) -> Result<MethodConfig, String> {
    let mut m = MethodConfig::preset(name).ok_or_else(|| format!("unknown method {name}"))?;
    m.deadline_cut = false;
    m.budget.live_overhead = false;
    Ok(m)
}

/// One episode to run: method, instance, model seed offset.
#[derive(Debug, Clone)]
pub struct BatchJob {
    /// The method.
    pub method: Arc<MethodConfig>,
    /// The instance.
    pub problem: Arc<Problem>,
    /// Its seed (the model is seeded with it plus `model_seed_offset`).
    pub seed: u64,
    /// Added to the model's seed: independent draws on the same instance.
    pub model_seed_offset: u64,
}

/// Runs `jobs` in virtual time with `params` on `workers` threads; summaries in job
/// order.
pub fn run_batch(
    jobs: &[BatchJob],
    params: &ModelParams,
    workers: usize,
) -> Result<Vec<Summary>, EvalError> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<parking_lot::Mutex<Option<Result<Summary, String>>>> =
        jobs.iter().map(|_| parking_lot::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(j) = jobs.get(i) else { break };
                    let r = run_virtual_job(j, params).map_err(|e| e.to_string());
                    *results[i].lock() = Some(r);
                }
            });
        }
    });
    results
        .into_iter()
        .zip(jobs)
        .map(|(r, j)| match r.into_inner() {
            Some(Ok(s)) => Ok(s),
            Some(Err(e)) => Err(EvalError::Options(format!(
                "{} on {} seed {}: {e}",
                j.method.name,
                j.problem.task().unwrap_or("?"),
                j.seed
            ))),
            None => Err(EvalError::Options("an episode did not run".into())),
        })
        .collect()
}

fn run_virtual_job(j: &BatchJob, params: &ModelParams) -> Result<Summary, crate::run::RunError> {
    let server = ServerConfig::new("http://virtual.invalid", Dialect::Vllm);
    let mut spec = RunSpec::new(j.problem.clone(), (*j.method).clone(), server);
    spec.time_scale = 1.0;
    let setup = VirtualSetup {
        model: params.config(j.seed.wrapping_add(j.model_seed_offset), 1.0),
        oracle: Arc::new(RobotouilleOracle::new((*j.problem).clone())),
        faults: Default::default(),
    };
    run_virtual(&spec, setup)
}

/// Minimises `f` from `x0` by Nelder-Mead (standard coefficients: reflection 1,
/// expansion 2, contraction 0.5, shrink 0.5), with initial steps `step`; stops after
/// `max_evals` evaluations or when the simplex's values agree within `tol`. Returns the
/// best point, its value and the evaluations used.
pub fn nelder_mead(
    mut f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: &[f64],
    max_evals: usize,
    tol: f64,
) -> (Vec<f64>, f64, usize) {
    let n = x0.len();
    let mut evals = 0;
    let mut eval = |x: &[f64], evals: &mut usize| {
        *evals += 1;
        let v = f(x);
        if v.is_finite() { v } else { f64::INFINITY }
    };
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
    simplex.push((x0.to_vec(), eval(x0, &mut evals)));
    for i in 0..n {
        let mut x = x0.to_vec();
        x[i] += step[i];
        let v = eval(&x, &mut evals);
        simplex.push((x, v));
    }
    while evals < max_evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[n].1);
        if (worst - best).abs() <= tol * (1.0 + best.abs()) {
            break;
        }
        let centroid: Vec<f64> = (0..n)
            .map(|k| simplex[..n].iter().map(|(x, _)| x[k]).sum::<f64>() / n as f64)
            .collect();
        let along = |t: f64| -> Vec<f64> {
            (0..n)
                .map(|k| centroid[k] + t * (simplex[n].0[k] - centroid[k]))
                .collect()
        };
        let xr = along(-1.0);
        let fr = eval(&xr, &mut evals);
        if fr < simplex[0].1 {
            let xe = along(-2.0);
            let fe = eval(&xe, &mut evals);
            simplex[n] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (xr, fr);
        } else {
            let (xc, fc) = if fr < simplex[n].1 {
                let x = along(-0.5);
                let v = eval(&x, &mut evals);
                (x, v)
            } else {
                let x = along(0.5);
                let v = eval(&x, &mut evals);
                (x, v)
            };
            if fc < simplex[n].1.min(fr) {
                simplex[n] = (xc, fc);
            } else {
                let b = simplex[0].0.clone();
                for (x, v) in simplex.iter_mut().skip(1) {
                    for k in 0..n {
                        x[k] = b[k] + 0.5 * (x[k] - b[k]);
                    }
                    *v = eval(x, &mut evals);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (x, v) = simplex.swap_remove(0);
    (x, v, evals)
}

/// The calibration's options.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    /// Seeds per task for the time fit (the first k testing seeds).
    pub time_seeds: usize,
    /// Model seeds per instance for S(q).
    pub success_replicas: u64,
    /// Model seeds per instance when the fitted model runs the sweep (verification).
    pub verify_replicas: u64,
    /// The q grid of S(q): from, to, step.
    pub q_grid: (f64, f64, f64),
    /// Nelder-Mead evaluations of the time fit.
    pub time_evals: usize,
    /// Worker threads.
    pub workers: usize,
    /// Where to start.
    pub start: ModelParams,
}

/// One target of the time fit.
#[derive(Debug, Clone, Serialize)]
pub struct TimeTarget {
    /// What (`sweep 300 think s/step`, ...).
    pub what: String,
    /// The paper's value.
    pub paper: f64,
    /// The fitted model's value.
    pub fitted: f64,
    /// Relative residual (fitted - paper) / paper.
    pub relative: f64,
}

/// One sweep level of the success fit and its verification.
#[derive(Debug, Clone, Serialize)]
pub struct SuccessLevel {
    /// Budget, tokens.
    pub budget: u32,
    /// Mean thinking tokens per step received.
    pub tokens_per_step: f64,
    /// Mean p(t) over the steps, fitted model.
    pub q: f64,
    /// Predicted episode SR from S(q), %.
    pub predicted_sr: f64,
    /// Simulated SR of the fitted model over every instance and verification replica
    /// (its expected SR on the 100 instances, up to the replicas' noise), %.
    pub simulated_sr: f64,
    /// Episodes behind `simulated_sr`.
    pub simulated_n: usize,
    /// The first replica alone: one draw of the 100 instances, as one `pace eval` run, %.
    pub first_draw_sr: f64,
    /// Chance that one draw of 100 episodes at `simulated_sr` lands inside `paper_ci`.
    pub p_draw_inside: f64,
    /// The paper's SR, %.
    pub paper_sr: f64,
    /// The paper value's 95% Wilson interval at n = 100, %.
    pub paper_ci: (f64, f64),
    /// The simulated SR lies inside it.
    pub inside: bool,
}

/// A check of the answers without thinking (`p_direct`).
#[derive(Debug, Clone, Serialize)]
pub struct DirectCheck {
    /// What.
    pub what: String,
    /// The paper's value.
    pub paper: f64,
    /// The fitted model's, every instance.
    pub simulated: f64,
}

/// The open-loop plan fit ([`fit_plans`]).
#[derive(Debug, Clone, Serialize)]
pub struct PlanFit {
    /// The fitted probability that one plan line is the oracle's.
    pub plan_line_p: f64,
    /// The bisection's evaluations: (plan_line_p, IO's mean steps).
    pub evaluations: Vec<(f64, f64)>,
    /// IO and IO+Think under the fitted value, every instance, against the paper.
    pub checks: Vec<DirectCheck>,
    /// Episodes run.
    pub episodes: usize,
}

/// The visible-thought fit ([`fit_react`]).
#[derive(Debug, Clone, Serialize)]
pub struct ThoughtFit {
    /// The fitted median length of a visible thought, tokens.
    pub thought_median_tokens: f64,
    /// The bisection's evaluations: (tokens, ReAct's thinking s per step).
    pub evaluations: Vec<(f64, f64)>,
    /// ReAct under the fitted value, every instance, against the paper.
    pub checks: Vec<DirectCheck>,
    /// Episodes run.
    pub episodes: usize,
}

/// The calibration's result.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// `p_direct` (fitted to ReAct's rate) checked on ReAct and IO.
    pub direct: Vec<DirectCheck>,
    /// The fitted parameters.
    pub params: ModelParams,
    /// Time fit: targets and residuals.
    pub time: Vec<TimeTarget>,
    /// Time fit: objective and evaluations.
    pub time_objective: (f64, usize),
    /// S(q): (q, episode SR) over every instance and replica, as measured.
    pub s_of_q_measured: Vec<(f64, f64)>,
    /// S(q) made non-decreasing (pool adjacent violators): the curve the fit uses. S is
    /// non-decreasing in q by construction; the measured grid is not, by sampling noise.
    pub s_of_q: Vec<(f64, f64)>,
    /// Success fit per level.
    pub success: Vec<SuccessLevel>,
    /// Success fit: objective (binomial negative log-likelihood of the paper's counts)
    /// and evaluations.
    pub success_objective: (f64, usize),
    /// Open-loop plan fit.
    pub plans: PlanFit,
    /// ReAct's visible-thought fit.
    pub react: ThoughtFit,
    /// Wall seconds.
    pub wall_s: f64,
    /// Episodes run.
    pub episodes: usize,
}

pub(super) fn instances(seeds_per_task: usize) -> Result<Vec<Arc<Problem>>, EvalError> {
    let mut out = Vec::new();
    for (task, seeds) in
        super::suite::instances("synchronous", &[], &[]).map_err(EvalError::Options)?
    {
        for s in seeds.into_iter().take(seeds_per_task) {
            out.push(Arc::new(
                Problem::load_instance(&task, Some(s))
                    .map_err(|e| EvalError::Options(e.to_string()))?,
            ));
        }
    }
    Ok(out)
}

pub(super) fn jobs_for(
    methods: &[Arc<MethodConfig>],
    problems: &[Arc<Problem>],
    offset: u64,
) -> Vec<BatchJob> {
    let mut v = Vec::new();
    for m in methods {
        for p in problems {
            v.push(BatchJob {
                method: m.clone(),
                problem: p.clone(),
                seed: p.seed().unwrap_or(0),
                model_seed_offset: offset,
            });
        }
    }
    v
}

struct TimeFigures {
    /// Per sweep level: think s per step, tokens per step (received), and every step's
    /// tokens.
    sweep: Vec<(f64, f64, Vec<u32>)>,
    soft_think_per_step: f64,
    soft_hiding: f64,
}

fn per_step(sums: &[Summary]) -> (f64, f64, Vec<u32>) {
    let steps: u32 = sums.iter().map(|s| s.steps).sum();
    let think: f64 = sums.iter().map(|s| s.think_s).sum();
    let tokens: Vec<u32> = sums
        .iter()
        .flat_map(|s| s.records.iter().map(|r| r.tokens))
        .collect();
    let n = f64::from(steps.max(1));
    (
        think / n,
        tokens.iter().map(|&t| f64::from(t)).sum::<f64>() / n,
        tokens,
    )
}

fn time_figures(
    params: &ModelParams,
    problems: &[Arc<Problem>],
    workers: usize,
    episodes: &mut usize,
) -> Result<TimeFigures, EvalError> {
    let mut methods: Vec<Arc<MethodConfig>> = SWEEP_LEVELS
        .iter()
        .map(|b| paper_method(&format!("fixed-{b}")).map(Arc::new))
        .collect::<Result<_, _>>()
        .map_err(EvalError::Options)?;
    methods.push(Arc::new(
        paper_method("pace-soft").map_err(EvalError::Options)?,
    ));
    let jobs = jobs_for(&methods, problems, 0);
    let sums = run_batch(&jobs, params, workers)?;
    *episodes += sums.len();
    let n = problems.len();
    let sweep = (0..SWEEP_LEVELS.len())
        .map(|i| per_step(&sums[i * n..(i + 1) * n]))
        .collect();
    let soft = &sums[SWEEP_LEVELS.len() * n..];
    let (soft_think_per_step, _, _) = per_step(soft);
    let think: f64 = soft.iter().map(|s| s.think_s).sum();
    let hidden: f64 = soft.iter().map(|s| s.think_s * s.hiding_rate).sum();
    Ok(TimeFigures {
        sweep,
        soft_think_per_step,
        soft_hiding: if think > 0.0 {
            100.0 * hidden / think
        } else {
            0.0
        },
    })
}

fn time_targets(f: &TimeFigures) -> Vec<TimeTarget> {
    let mut v = Vec::new();
    for (i, (b, row)) in paper::SWEEP.iter().enumerate() {
        let paper = row.think_s / row.steps;
        v.push(TimeTarget {
            what: format!("sweep {b}: think s per step"),
            paper,
            fitted: f.sweep[i].0,
            relative: (f.sweep[i].0 - paper) / paper,
        });
    }
    let soft = paper::CONTROL[1].1;
    let paper_soft = soft.think_s / soft.steps;
    v.push(TimeTarget {
        what: "PACE-Soft: think s per step".into(),
        paper: paper_soft,
        fitted: f.soft_think_per_step,
        relative: (f.soft_think_per_step - paper_soft) / paper_soft,
    });
    v.push(TimeTarget {
        what: "PACE-Soft: hiding %".into(),
        paper: soft.hiding,
        fitted: f.soft_hiding,
        relative: (f.soft_hiding - soft.hiding) / soft.hiding,
    });
    v
}

pub(super) fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

pub(super) fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

/// The non-decreasing least-squares fit to `grid`'s values (pool adjacent violators,
/// equal weights).
pub(super) fn isotonic(grid: &[(f64, f64)]) -> Vec<(f64, f64)> {
    // Blocks of (sum, count); a block whose mean falls below its predecessor's merges.
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(grid.len());
    for &(_, y) in grid {
        blocks.push((y, 1));
        while blocks.len() > 1 {
            let (s1, n1) = blocks[blocks.len() - 1];
            let (s0, n0) = blocks[blocks.len() - 2];
            if s0 / n0 as f64 <= s1 / n1 as f64 {
                break;
            }
            blocks.pop();
            let last = blocks.len() - 1;
            blocks[last] = (s0 + s1, n0 + n1);
        }
    }
    let means = blocks
        .iter()
        .flat_map(|&(s, n)| std::iter::repeat_n(s / n as f64, n));
    grid.iter().zip(means).map(|(&(q, _), m)| (q, m)).collect()
}

/// Negative log-likelihood of `k` successes in `n` at rate `p` (the binomial
/// coefficient left out: it does not depend on `p`).
pub(super) fn binomial_nll(k: f64, n: f64, p: f64) -> f64 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    -(k * p.ln() + (n - k) * (1.0 - p).ln())
}

/// P(lo <= X <= hi) for X ~ Binomial(n, p), with the bounds in percent of n.
pub(super) fn binomial_inside(n: u64, p: f64, lo_pct: f64, hi_pct: f64) -> f64 {
    use statrs::distribution::{Binomial, DiscreteCDF};
    let Ok(b) = Binomial::new(p.clamp(0.0, 1.0), n) else {
        return 0.0;
    };
    let lo = (lo_pct * n as f64 / 100.0 - 1e-9).ceil().max(0.0) as u64;
    let hi = (hi_pct * n as f64 / 100.0 + 1e-9).floor() as u64;
    if hi < lo {
        return 0.0;
    }
    let below = if lo == 0 { 0.0 } else { b.cdf(lo - 1) };
    b.cdf(hi) - below
}

/// S(q) by linear interpolation on the measured grid (clamped at its ends).
pub(super) fn s_at(grid: &[(f64, f64)], q: f64) -> f64 {
    if grid.is_empty() {
        return 0.0;
    }
    if q <= grid[0].0 {
        return grid[0].1;
    }
    for w in grid.windows(2) {
        let ((q0, s0), (q1, s1)) = (w[0], w[1]);
        if q <= q1 {
            return s0 + (s1 - s0) * (q - q0) / (q1 - q0).max(1e-12);
        }
    }
    grid[grid.len() - 1].1
}

/// The smallest q with S(q) = `target` on the measured grid (linear between points).
pub(super) fn s_inverse(grid: &[(f64, f64)], target: f64) -> f64 {
    for w in grid.windows(2) {
        let ((q0, s0), (q1, s1)) = (w[0], w[1]);
        if s0 <= target && target <= s1 && s1 > s0 {
            return q0 + (q1 - q0) * (target - s0) / (s1 - s0);
        }
    }
    grid.last().map(|(q, _)| *q).unwrap_or(0.0)
}

fn p_of(params: &ModelParams, t: u32) -> f64 {
    params.success_curve().mean_p(t)
}

/// Every method on every instance of `all` under `params`, once per model seed
/// (`replicas` of them, the same seeds for every call): `wins[method][replica]`, the
/// successes of that method over the instances in that replica.
pub(super) fn wins_per_replica(
    methods: &[Arc<MethodConfig>],
    all: &[Arc<Problem>],
    params: &ModelParams,
    replicas: u64,
    workers: usize,
    episodes: &mut usize,
) -> Result<Vec<Vec<usize>>, EvalError> {
    let n = all.len();
    let mut wins = vec![vec![0usize; replicas as usize]; methods.len()];
    for r in 0..replicas {
        let sums = run_batch(&jobs_for(methods, all, 7919 * r), params, workers)?;
        *episodes += sums.len();
        for (i, w) in wins.iter_mut().enumerate() {
            w[r as usize] = sums[i * n..(i + 1) * n]
                .iter()
                .filter(|s| s.success)
                .count();
        }
    }
    Ok(wins)
}

/// S(q): the episode success rate on every instance of `all` (`fixed-100`, `replicas`
/// model seeds each) when every answer is right with probability q, for q over the grid
/// (from, to, step), under `start`'s other parameters. No hardness and no decline: q is
/// the answer's probability, whatever the state and the thought's length.
pub(super) fn measure_s_of_q(
    start: &ModelParams,
    all: &[Arc<Problem>],
    (q_from, q_to, q_step): (f64, f64, f64),
    replicas: u64,
    workers: usize,
    episodes: &mut usize,
    progress: &mut impl FnMut(&str),
) -> Result<Vec<(f64, f64)>, EvalError> {
    let s_method = Arc::new(paper_method("fixed-100").map_err(EvalError::Options)?);
    let points = ((q_to - q_from) / q_step + 1e-9).floor() as usize + 1;
    let mut s_of_q = Vec::new();
    for k in 0..points {
        // By index, clamped: accumulated steps must not leave [0, 1].
        let q = (q_from + k as f64 * q_step).clamp(0.0, 1.0);
        let params = ModelParams {
            p_floor: q,
            p_ceil: q,
            p_direct: Some(q),
            difficulty_sigma: None,
            overthink_tokens: None,
            ..start.clone()
        };
        let (mut wins, mut n) = (0usize, 0usize);
        for r in 0..replicas {
            let jobs = jobs_for(std::slice::from_ref(&s_method), all, 7919 * r);
            let sums = run_batch(&jobs, &params, workers)?;
            *episodes += sums.len();
            wins += sums.iter().filter(|s| s.success).count();
            n += sums.len();
        }
        let sr = wins as f64 / n.max(1) as f64;
        progress(&format!("S({q:.3}) = {:.1}% over {n} episodes", 100.0 * sr));
        s_of_q.push((q, sr));
    }
    Ok(s_of_q)
}

/// Runs the calibration.
pub fn calibrate(
    o: &CalibrateOptions,
    mut progress: impl FnMut(&str),
) -> Result<Calibration, EvalError> {
    let started = std::time::Instant::now();
    let mut episodes = 0usize;
    let quick = instances(o.time_seeds)?;
    let all = instances(usize::MAX)?;

    // 1. Time.
    let start = o.start.clone();
    let x0 = [
        start.ttft_base_s.max(0.05).ln(),
        logit(start.soft_compliance),
        start.soft_noise_sigma.max(0.01).ln(),
    ];
    let with_time = |x: &[f64]| ModelParams {
        profile: "paper".into(),
        ttft_base_s: x[0].exp(),
        soft_compliance: sigmoid(x[1]),
        soft_noise_sigma: x[2].exp(),
        ..start.clone()
    };
    let mut failure: Option<EvalError> = None;
    let mut evals_done = 0usize;
    let (xt, time_obj, time_evals) = nelder_mead(
        |x| {
            evals_done += 1;
            match time_figures(&with_time(x), &quick, o.workers, &mut episodes) {
                Ok(f) => {
                    let obj: f64 = time_targets(&f).iter().map(|t| t.relative.powi(2)).sum();
                    progress(&format!(
                        "time fit {evals_done}: ttft {:.3} s, c {:.3}, sigma {:.3}: objective {obj:.4}",
                        x[0].exp(),
                        sigmoid(x[1]),
                        x[2].exp()
                    ));
                    obj
                }
                Err(e) => {
                    failure.get_or_insert(e);
                    f64::INFINITY
                }
            }
        },
        &x0,
        &[0.5, 0.7, 0.5],
        o.time_evals,
        1e-4,
    );
    if let Some(e) = failure {
        return Err(e);
    }
    let timed = with_time(&xt);
    let figures = time_figures(&timed, &quick, o.workers, &mut episodes)?;
    let time = time_targets(&figures);

    // 2. S(q): constant correctness q on every instance, several model seeds.
    let s_of_q = measure_s_of_q(
        &timed,
        &all,
        o.q_grid,
        o.success_replicas,
        o.workers,
        &mut episodes,
        &mut progress,
    )?;
    let s_of_q_measured = s_of_q;
    let s_of_q = isotonic(&s_of_q_measured);

    // 3. The success curve: maximum likelihood of the sweep's published counts (k of
    // 100 per level) with S(mean p(t_b)) as each level's rate.
    let counts: Vec<f64> = paper::SWEEP.iter().map(|(_, r)| r.sr.round()).collect();
    let tokens: Vec<&Vec<u32>> = figures.sweep.iter().map(|(_, _, t)| t).collect();
    let with_success = |x: &[f64]| {
        let p_floor = sigmoid(x[0]);
        ModelParams {
            p_floor,
            p_ceil: p_floor + (1.0 - p_floor) * sigmoid(x[1]),
            tau_tokens: x[2].exp(),
            ..timed.clone()
        }
    };
    let predict = |params: &ModelParams| -> Vec<(f64, f64)> {
        tokens
            .iter()
            .map(|ts| {
                let q = if ts.is_empty() {
                    params.p_floor
                } else {
                    ts.iter().map(|&t| p_of(params, t)).sum::<f64>() / ts.len() as f64
                };
                (q, s_at(&s_of_q, q))
            })
            .collect()
    };
    let sx0 = [
        logit(start.p_floor),
        logit((start.p_ceil - start.p_floor) / (1.0 - start.p_floor).max(1e-6)),
        start.tau_tokens.ln(),
    ];
    // The counts, not the paper's fitted curve through them: that curve (3.9% at 300
    // tokens) leaves its own level's interval ([4.1, 15.0]), and least squares on
    // rates near 0 weighs a miss at 2% like one at 14%, which the binomial does not.
    let objective = |x: &[f64]| -> f64 {
        predict(&with_success(x))
            .iter()
            .zip(&counts)
            .map(|((_, s), &k)| binomial_nll(k, 100.0, *s))
            .sum()
    };
    // A few starts: the profile in q is flat where S(q) is.
    let mut best = nelder_mead(objective, &sx0, &[1.0, 1.0, 0.7], 600, 1e-10);
    for start_x in [[0.0, 0.0, 6.0], [1.0, 1.0, 7.0], [-1.0, 2.0, 5.0]] {
        let r = nelder_mead(objective, &start_x, &[1.0, 1.0, 0.7], 600, 1e-10);
        if r.1 < best.1 {
            best = r;
        }
    }
    let (xs, success_obj, success_evals) = best;
    // 3b. Answers without thinking (ReAct, IO): the q at which S(q) is ReAct's rate.
    let react = paper::MAIN[2].1.sr / 100.0;
    let fitted = ModelParams {
        p_direct: Some(s_inverse(&s_of_q, react)),
        ..with_success(&xs)
    };

    // 4. Verification: the fitted model on the sweep, every instance.
    let sweep_methods: Vec<Arc<MethodConfig>> = SWEEP_LEVELS
        .iter()
        .map(|b| paper_method(&format!("fixed-{b}")).map(Arc::new))
        .collect::<Result<_, _>>()
        .map_err(EvalError::Options)?;
    let n = all.len();
    // wins[level][replica]
    let wins = wins_per_replica(
        &sweep_methods,
        &all,
        &fitted,
        o.verify_replicas,
        o.workers,
        &mut episodes,
    )?;
    let predicted = predict(&fitted);
    let mut success = Vec::new();
    for (i, (b, row)) in paper::SWEEP.iter().enumerate() {
        let ci = stats::wilson(row.sr.round() as u64, 100, 0.95)
            .map(|c| (100.0 * c.lo, 100.0 * c.hi))
            .unwrap_or((0.0, 100.0));
        let total: usize = wins[i].iter().sum();
        let simulated_n = n * wins[i].len();
        let sim = 100.0 * total as f64 / simulated_n.max(1) as f64;
        success.push(SuccessLevel {
            budget: *b,
            tokens_per_step: figures.sweep[i].1,
            q: predicted[i].0,
            predicted_sr: 100.0 * predicted[i].1,
            simulated_sr: sim,
            simulated_n,
            first_draw_sr: 100.0 * wins[i].first().copied().unwrap_or(0) as f64 / n.max(1) as f64,
            p_draw_inside: binomial_inside(100, sim / 100.0, ci.0, ci.1),
            paper_sr: row.sr,
            paper_ci: ci,
            inside: sim >= ci.0 - 1e-9 && sim <= ci.1 + 1e-9,
        });
    }
    let react = Arc::new(paper_method("react").map_err(EvalError::Options)?);
    let d = run_batch(&jobs_for(&[react], &all, 0), &fitted, o.workers)?;
    episodes += d.len();
    let direct_check = vec![DirectCheck {
        what: "ReAct SR %".into(),
        paper: paper::MAIN[2].1.sr,
        simulated: success_pct(&d),
    }];
    // 5. Open-loop plans and ReAct's visible thought, on top of everything else (each
    // touches only requests without a thinking block).
    let plans = fit_plans(&fitted, o.workers, &mut progress)?;
    episodes += plans.episodes;
    let react = fit_react(&fitted, o.workers, &mut progress)?;
    episodes += react.episodes;
    let fitted = ModelParams {
        plan_line_p: Some(plans.plan_line_p),
        thought_median_tokens: Some(react.thought_median_tokens),
        ..fitted
    };
    Ok(Calibration {
        direct: direct_check,
        plans,
        react,
        params: fitted,
        time,
        time_objective: (time_obj, time_evals),
        s_of_q_measured,
        s_of_q,
        success,
        success_objective: (success_obj, success_evals),
        wall_s: started.elapsed().as_secs_f64(),
        episodes,
    })
}

fn success_pct(x: &[Summary]) -> f64 {
    100.0 * x.iter().filter(|s| s.success).count() as f64 / x.len().max(1) as f64
}

fn mean_sd_steps(x: &[Summary]) -> (f64, f64) {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|s| f64::from(s.steps)).sum::<f64>() / n;
    let var = x
        .iter()
        .map(|s| (f64::from(s.steps) - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// The `x` in [lo, hi] where the non-decreasing `f` reaches `target`, by `iters`
/// bisections (the end of the range when `target` lies beyond it): of the points
/// evaluated, the one whose value is nearest the target, since a step function (steps
/// of episodes on fixed draws) may never meet it exactly. Also returns every evaluation.
pub fn bisect_rising(
    mut f: impl FnMut(f64) -> Result<f64, EvalError>,
    (mut lo, mut hi): (f64, f64),
    target: f64,
    iters: usize,
) -> Result<(f64, Vec<(f64, f64)>), EvalError> {
    let mut seen = Vec::new();
    let f_hi = f(hi)?;
    seen.push((hi, f_hi));
    if f_hi <= target {
        return Ok((hi, seen));
    }
    let f_lo = f(lo)?;
    seen.push((lo, f_lo));
    if f_lo >= target {
        return Ok((lo, seen));
    }
    for _ in 0..iters {
        let mid = 0.5 * (lo + hi);
        let v = f(mid)?;
        seen.push((mid, v));
        if v < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let best = seen
        .iter()
        .min_by(|a, b| (a.1 - target).abs().total_cmp(&(b.1 - target).abs()))
        .map_or(0.5 * (lo + hi), |p| p.0);
    Ok((best, seen))
}

/// Fits `plan_line_p` on top of `params`: IO (open loop, no thinking) on every instance,
/// bisection until its mean steps are the paper's 3.71; then IO and IO+Think are run
/// with the fitted value and checked against the paper's steps and success rates.
pub fn fit_plans(
    params: &ModelParams,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<PlanFit, EvalError> {
    let all = instances(usize::MAX)?;
    let io = Arc::new(paper_method("io").map_err(EvalError::Options)?);
    let io_think = Arc::new(paper_method("io-think").map_err(EvalError::Options)?);
    let target = paper::MAIN[0].1.steps;
    let with = |p: f64| ModelParams {
        plan_line_p: Some(p),
        ..params.clone()
    };
    let mut episodes = 0usize;
    let (plan_line_p, evaluations) = bisect_rising(
        |p| {
            let sums = run_batch(
                &jobs_for(std::slice::from_ref(&io), &all, 0),
                &with(p),
                workers,
            )?;
            episodes += sums.len();
            let steps = mean_sd_steps(&sums).0;
            progress(&format!(
                "plan fit: plan_line_p {p:.4}: IO steps {steps:.2}"
            ));
            Ok(steps)
        },
        (0.0, 1.0),
        target,
        12,
    )?;
    let fitted = with(plan_line_p);
    let sums = run_batch(&jobs_for(&[io, io_think], &all, 0), &fitted, workers)?;
    episodes += sums.len();
    let n = all.len();
    let (io_s, think_s) = sums.split_at(n);
    let (io_steps, io_sd) = mean_sd_steps(io_s);
    let (think_steps, think_sd) = mean_sd_steps(think_s);
    let row = |i: usize| paper::MAIN[i].1;
    let check = |what: &str, paper: f64, simulated: f64| DirectCheck {
        what: what.into(),
        paper,
        simulated,
    };
    let checks = vec![
        check("IO steps (mean)", row(0).steps, io_steps),
        check("IO steps (sd)", row(0).steps_sd.unwrap_or(f64::NAN), io_sd),
        check("IO SR %", row(0).sr, success_pct(io_s)),
        check("IO+Think steps (mean)", row(1).steps, think_steps),
        check(
            "IO+Think steps (sd)",
            row(1).steps_sd.unwrap_or(f64::NAN),
            think_sd,
        ),
        check("IO+Think SR %", row(1).sr, success_pct(think_s)),
    ];
    Ok(PlanFit {
        plan_line_p,
        evaluations,
        checks,
        episodes,
    })
}

/// The invalid-answer fit ([`fit_invalid`]).
#[derive(Debug, Clone, Serialize)]
pub struct InvalidFit {
    /// The fitted share of wrong answers that are invalid strings.
    pub invalid_share: f64,
    /// The bisection's evaluations: (invalid_share, the sweep's mean steps).
    pub evaluations: Vec<(f64, f64)>,
    /// Every sweep level under the fitted value, every instance, against the paper:
    /// steps, success rate, thinking seconds per step.
    pub checks: Vec<DirectCheck>,
    /// Episodes run.
    pub episodes: usize,
}

/// Fits `invalid_share` on top of `params`: the nine sweep levels on every instance,
/// bisection until their mean steps are the paper's (32.45).
///
/// Why the steps identify it: an invalid answer is retried in the same state and costs
/// no step (Robotouille's 5 tries per step, 3 exhausted steps end the episode), a wrong
/// but valid one is executed and costs the steps of its recovery. With few invalid
/// answers every level runs to its step limit (about 43 steps at every budget); with
/// many, short thoughts exhaust their tries and end early. The paper's steps rise from
/// 20.3 at 30 tokens to 41.8 at 2,400.
pub fn fit_invalid(
    params: &ModelParams,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<InvalidFit, EvalError> {
    let all = instances(usize::MAX)?;
    let n = all.len();
    let sweep: Vec<Arc<MethodConfig>> = paper::SWEEP
        .iter()
        .map(|(b, _)| paper_method(&format!("fixed-{b}")).map(Arc::new))
        .collect::<Result<_, _>>()
        .map_err(EvalError::Options)?;
    let target = paper::SWEEP.iter().map(|(_, r)| r.steps).sum::<f64>() / paper::SWEEP.len() as f64;
    let with = |share: f64| ModelParams {
        invalid_share: share,
        ..params.clone()
    };
    let mut episodes = 0usize;
    let mut evaluations = Vec::new();
    // The episodes of the evaluation nearest the target so far: the checks below are
    // those of the chosen share, which the bisection has already run (runs are
    // deterministic), so they are kept rather than run again.
    let mut nearest: Option<(f64, f64, Vec<Summary>)> = None;
    // Steps fall as the share rises: bisect on 1 - share.
    let (x, _) = bisect_rising(
        |x| {
            let share = 1.0 - x;
            let sums = run_batch(&jobs_for(&sweep, &all, 0), &with(share), workers)?;
            episodes += sums.len();
            let steps = mean_sd_steps(&sums).0;
            progress(&format!(
                "invalid fit: invalid_share {share:.4}: sweep steps {steps:.2} (paper {target:.2})"
            ));
            evaluations.push((share, steps));
            let miss = (steps - target).abs();
            if nearest.as_ref().is_none_or(|(_, m, _)| miss < *m) {
                nearest = Some((share, miss, sums));
            }
            Ok(steps)
        },
        (0.0, 1.0),
        target,
        7,
    )?;
    let invalid_share = 1.0 - x;
    let sums = match nearest {
        Some((share, _, sums)) if share == invalid_share => sums,
        _ => {
            let sums = run_batch(&jobs_for(&sweep, &all, 0), &with(invalid_share), workers)?;
            episodes += sums.len();
            sums
        }
    };
    let check = |what: String, paper: f64, simulated: f64| DirectCheck {
        what,
        paper,
        simulated,
    };
    let mut checks = vec![check(
        "sweep steps (mean of the levels)".into(),
        target,
        mean_sd_steps(&sums).0,
    )];
    for (i, (b, row)) in paper::SWEEP.iter().enumerate() {
        let level = &sums[i * n..(i + 1) * n];
        checks.push(check(
            format!("{b}: steps"),
            row.steps,
            mean_sd_steps(level).0,
        ));
        checks.push(check(format!("{b}: SR %"), row.sr, success_pct(level)));
        checks.push(check(
            format!("{b}: think s per step"),
            row.think_s / row.steps,
            per_step(level).0,
        ));
    }
    Ok(InvalidFit {
        invalid_share,
        evaluations,
        checks,
        episodes,
    })
}

/// The invalid-answer fit's report (`--only invalid`).
pub fn invalid_md(f: &InvalidFit) -> String {
    format!(
        "## Invalid answers (invalid_share)\n\nBisection on the share of wrong answers that are invalid strings (retried in the same state, no step) rather than another valid action (executed), until the budget sweep's mean steps over its nine levels on every instance are the paper's: invalid_share = {:.4} ({} evaluations, {} episodes). Checked on every sweep level:\n\n{}",
        f.invalid_share,
        f.evaluations.len(),
        f.episodes,
        stage_tables(
            &f.checks,
            &f.evaluations,
            "| invalid_share | sweep steps |",
            4
        )
    )
}

/// Fits `thought_median_tokens` on top of `params`: ReAct on every instance, bisection
/// (on the logarithm, 1 to 4096 tokens) until its thinking seconds per step are the
/// paper's 109.24 / 32.74 = 3.34 s. ReAct's thinking is its whole request: no thinking
/// block, the visible thought and the action line.
pub fn fit_react(
    params: &ModelParams,
    workers: usize,
    mut progress: impl FnMut(&str),
) -> Result<ThoughtFit, EvalError> {
    let all = instances(usize::MAX)?;
    let react = Arc::new(paper_method("react").map_err(EvalError::Options)?);
    let row = paper::MAIN[2].1;
    let target = row.think_s / row.steps;
    let with = |tokens: f64| ModelParams {
        thought_median_tokens: Some(tokens),
        ..params.clone()
    };
    let mut episodes = 0usize;
    let mut evaluations = Vec::new();
    let (log_tokens, _) = bisect_rising(
        |x| {
            let tokens = x.exp();
            let sums = run_batch(
                &jobs_for(std::slice::from_ref(&react), &all, 0),
                &with(tokens),
                workers,
            )?;
            episodes += sums.len();
            let per_step = per_step(&sums).0;
            progress(&format!(
                "thought fit: {tokens:.0} tokens: ReAct {per_step:.2} s per step"
            ));
            evaluations.push((tokens, per_step));
            Ok(per_step)
        },
        (0.0, 4096f64.ln()),
        target,
        12,
    )?;
    let tokens = log_tokens.exp();
    let sums = run_batch(&jobs_for(&[react], &all, 0), &with(tokens), workers)?;
    episodes += sums.len();
    let (steps, _) = mean_sd_steps(&sums);
    let check = |what: &str, paper: f64, simulated: f64| DirectCheck {
        what: what.into(),
        paper,
        simulated,
    };
    let n = sums.len().max(1) as f64;
    let checks = vec![
        check("ReAct think s per step", target, per_step(&sums).0),
        check(
            "ReAct think s",
            row.think_s,
            sums.iter().map(|s| s.think_s).sum::<f64>() / n,
        ),
        check("ReAct steps", row.steps, steps),
        check("ReAct SR %", row.sr, success_pct(&sums)),
        check(
            "ReAct pipeline s",
            row.pipeline_s,
            sums.iter().map(|s| s.pipeline_measured_s).sum::<f64>() / n,
        ),
    ];
    Ok(ThoughtFit {
        thought_median_tokens: tokens,
        evaluations,
        checks,
        episodes,
    })
}

/// A one-stage fit's tables: its checks against the paper, then its evaluations sorted
/// by the parameter (`digits` decimals), under `header`.
fn stage_tables(
    checks: &[DirectCheck],
    evaluations: &[(f64, f64)],
    header: &str,
    digits: usize,
) -> String {
    let mut out = String::from("| check | paper | simulated |\n|---|---|---|\n");
    for d in checks {
        let _ = writeln!(out, "| {} | {:.2} | {:.2} |", d.what, d.paper, d.simulated);
    }
    let _ = write!(out, "\n{header}\n|---|---|\n");
    let mut ev = evaluations.to_vec();
    ev.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (x, v) in ev {
        let _ = writeln!(out, "| {x:.digits$} | {v:.2} |");
    }
    out
}

/// The thought fit's section of `calibration.md` (also the report of `--only react`).
pub fn react_md(t: &ThoughtFit) -> String {
    format!(
        "## 6. ReAct's visible thought (thought_median_tokens)\n\nBisection on the median length of the thought ReAct writes before its action (lognormal with think_sigma), until ReAct's thinking seconds per step on every instance are the paper's: {:.1} tokens ({} evaluations, {} episodes). Checked on every instance:\n\n{}",
        t.thought_median_tokens,
        t.evaluations.len(),
        t.episodes,
        stage_tables(
            &t.checks,
            &t.evaluations,
            "| tokens | ReAct think s per step |",
            1
        )
    )
}

/// The plan fit's section of `calibration.md` (also the whole report of `--only plans`).
pub fn plans_md(p: &PlanFit) -> String {
    format!(
        "## 5. Open-loop plans (plan_line_p)\n\nBisection on the probability that one line of a whole-plan answer is the oracle's, until IO's mean steps on every instance are the paper's: plan_line_p = {:.4} ({} evaluations, {} episodes). Checked with IO and IO+Think on every instance:\n\n{}",
        p.plan_line_p,
        p.evaluations.len(),
        p.episodes,
        stage_tables(&p.checks, &p.evaluations, "| plan_line_p | IO steps |", 4)
    )
}

/// `calibration.md`.
pub fn report_md(c: &Calibration) -> String {
    let mut out = String::from("# Calibration of the synthetic model (`pace eval calibrate`)\n\n");
    let _ = writeln!(
        out,
        "{} episodes in virtual time, {:.0} s of wall time. Budgets as the paper ran them (tokens only).\n",
        c.episodes, c.wall_s
    );
    let _ = writeln!(
        out,
        "Fitted parameters (the `paper` profile):\n\n```json\n{}\n```\n",
        serde_json::to_string_pretty(&c.params).unwrap_or_default()
    );
    let _ = writeln!(
        out,
        "## 1. Time (ttft_base_s, soft_compliance, soft_noise_sigma)\n\nNelder-Mead on the sum of squared relative residuals: {:.4} after {} evaluations.\n",
        c.time_objective.0, c.time_objective.1
    );
    out.push_str("| target | paper | fitted | relative residual |\n|---|---|---|---|\n");
    for t in &c.time {
        let _ = writeln!(
            out,
            "| {} | {:.2} | {:.2} | {:+.1}% |",
            t.what,
            t.paper,
            t.fitted,
            100.0 * t.relative
        );
    }
    out.push_str("\n## 2. S(q): episode success when every answer is right with probability q\n\nMeasured on every instance and replica; the fit uses its non-decreasing least-squares fit (pool adjacent violators), since S cannot fall as q rises.\n\n| q | S(q) % measured | S(q) % non-decreasing |\n|---|---|---|\n");
    for ((q, m), (_, s)) in c.s_of_q_measured.iter().zip(&c.s_of_q) {
        let _ = writeln!(out, "| {q:.3} | {:.1} | {:.1} |", 100.0 * m, 100.0 * s);
    }
    let _ = writeln!(
        out,
        "\n## 3. Success (p_floor, p_ceil, tau_tokens)\n\nMaximum likelihood of the sweep's published counts (k of 100 per level, binomial) with S(mean p(t)) as each level's rate: negative log-likelihood {:.3} after {} evaluations. Then the fitted model ran the sweep on every instance, {} model seeds each: the simulated column (its expected SR, up to the replicas' noise) is the residual that counts. One `pace eval` run is one draw of 100 episodes: the first replica's draw is shown, and the chance that such a draw lands inside the paper's interval.\n",
        c.success_objective.0,
        c.success_objective.1,
        c.success.first().map(|l| l.simulated_n / 100).unwrap_or(0)
    );
    out.push_str("| budget | tokens/step | mean p(t) | predicted SR % | simulated SR % (n) | paper SR % | paper 95% CI | inside | one draw of 100: SR % | P(draw inside) |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for l in &c.success {
        let _ = writeln!(
            out,
            "| {} | {:.0} | {:.3} | {:.1} | {:.1} ({}) | {:.0} | [{:.1}, {:.1}] | {} | {:.0} | {:.2} |",
            l.budget,
            l.tokens_per_step,
            l.q,
            l.predicted_sr,
            l.simulated_sr,
            l.simulated_n,
            l.paper_sr,
            l.paper_ci.0,
            l.paper_ci.1,
            if l.inside { "yes" } else { "no" },
            l.first_draw_sr,
            l.p_draw_inside
        );
    }
    let all_inside: f64 = c.success.iter().map(|l| l.p_draw_inside).product();
    let _ = writeln!(
        out,
        "\nInside at the expected SR: {} of {}. Chance that one draw has every level inside (levels taken as independent): {:.2}.",
        c.success.iter().filter(|l| l.inside).count(),
        c.success.len(),
        all_inside
    );
    out.push_str("\n## 4. Answers without thinking (p_direct)\n\np_direct is the q at which S(q) equals ReAct's 5%. Checked on every instance:\n\n| check | paper | simulated |\n|---|---|---|\n");
    for d in &c.direct {
        let _ = writeln!(out, "| {} | {:.2} | {:.2} |", d.what, d.paper, d.simulated);
    }
    out.push('\n');
    out.push_str(&plans_md(&c.plans));
    out.push('\n');
    out.push_str(&react_md(&c.react));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_llm_bridge::synthetic::ThinkingRule;

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let (x, v, evals) = nelder_mead(
            |x| (x[0] - 1.5).powi(2) + 3.0 * (x[1] + 0.5).powi(2) + 2.0,
            &[0.0, 0.0],
            &[1.0, 1.0],
            500,
            1e-12,
        );
        assert!(
            (x[0] - 1.5).abs() < 1e-4 && (x[1] + 0.5).abs() < 1e-4,
            "{x:?}"
        );
        assert!((v - 2.0).abs() < 1e-8);
        assert!(evals <= 500);
        // Rosenbrock: the classic curved valley.
        let (x, _, _) = nelder_mead(
            |x| 100.0 * (x[1] - x[0] * x[0]).powi(2) + (1.0 - x[0]).powi(2),
            &[-1.2, 1.0],
            &[0.5, 0.5],
            5000,
            1e-14,
        );
        assert!(
            (x[0] - 1.0).abs() < 1e-3 && (x[1] - 1.0).abs() < 1e-3,
            "{x:?}"
        );
    }

    #[test]
    fn invalid_answers_cost_no_steps_so_the_share_sets_the_sweeps_steps() {
        // What `fit_invalid` stands on: at 30 tokens most answers are wrong; invalid
        // ones exhaust the tries without a step, valid ones are executed and run the
        // episode towards its step limit.
        let problems = instances(2).unwrap();
        let fixed = Arc::new(paper_method("fixed-30").unwrap());
        let steps = |share: f64| {
            let params = ModelParams {
                invalid_share: share,
                ..pace_llm_bridge::synthetic::Profile::Paper.params()
            };
            let sums = run_batch(
                &jobs_for(std::slice::from_ref(&fixed), &problems, 0),
                &params,
                2,
            )
            .unwrap();
            mean_sd_steps(&sums).0
        };
        let (none, half, all) = (steps(0.0), steps(0.5), steps(1.0));
        assert!(all < half && half < none, "{all} {half} {none}");
    }

    #[test]
    fn a_thinking_rule_sets_every_thought_the_executive_receives() {
        // What `--only bound` stands on: with no control, the rule's length is what each
        // step thinks, and the hardness-optimal rule varies it by state.
        let problems = instances(1).unwrap();
        let free = Arc::new(paper_method("pace-none").unwrap());
        let tokens = |rule| {
            let params = ModelParams {
                thinking_rule: Some(rule),
                ..pace_llm_bridge::synthetic::Profile::Paper.params()
            };
            let sums = run_batch(
                &jobs_for(std::slice::from_ref(&free), &problems[..3], 0),
                &params,
                2,
            )
            .unwrap();
            sums.iter()
                .flat_map(|s| s.records.iter().map(|r| r.tokens))
                .collect::<Vec<u32>>()
        };
        let uniform = tokens(ThinkingRule::Uniform { tokens: 77.0 });
        assert!(!uniform.is_empty());
        // The phase's stream also carries its closing newline and delimiter, 2 tokens.
        assert!(uniform.iter().all(|&t| t == 77 + 2), "{uniform:?}");
        let optimal = tokens(ThinkingRule::HardnessOptimal { mean_tokens: 300.0 });
        let distinct: std::collections::BTreeSet<u32> = optimal.iter().copied().collect();
        assert!(distinct.len() > 3, "{distinct:?}");
    }

    #[test]
    fn bisection_finds_the_crossing_and_clamps_to_the_range() {
        let f = |x: f64| Ok::<f64, EvalError>(10.0 * x * x);
        let (x, seen) = bisect_rising(f, (0.0, 1.0), 2.5, 30).unwrap();
        assert!((x - 0.5).abs() < 1e-6, "{x}");
        assert_eq!(seen.len(), 32);
        // A step function: the evaluated point whose value is nearest.
        let step = |x: f64| Ok::<f64, EvalError>(if x < 0.3 { 1.0 } else { 4.0 });
        let (x, seen) = bisect_rising(step, (0.0, 1.0), 3.0, 10).unwrap();
        assert_eq!(step(x).unwrap(), 4.0);
        assert!(seen.iter().any(|p| p.0 == x));
        // Beyond the range: its ends, after one or two evaluations.
        assert_eq!(bisect_rising(f, (0.0, 1.0), 11.0, 30).unwrap().0, 1.0);
        let (x, seen) = bisect_rising(f, (0.2, 1.0), 0.1, 30).unwrap();
        assert_eq!((x, seen.len()), (0.2, 2));
        // An error stops it.
        let err = bisect_rising(|_| Err(EvalError::Options("x".into())), (0.0, 1.0), 1.0, 5);
        assert!(err.is_err());
    }

    #[test]
    fn isotonic_pools_adjacent_violators() {
        let g = [
            (0.0, 0.0),
            (0.1, 0.03),
            (0.2, 0.01),
            (0.3, 0.02),
            (0.4, 0.5),
        ];
        let v: Vec<f64> = isotonic(&g).iter().map(|p| p.1).collect();
        // 0.03, 0.01, 0.02 pool to their mean 0.02.
        let want = [0.0, 0.02, 0.02, 0.02, 0.5];
        for (x, w) in v.iter().zip(want) {
            assert!((x - w).abs() < 1e-12, "{v:?}");
        }
        assert_eq!(isotonic(&g)[2].0, 0.2);
        // Already non-decreasing: unchanged.
        let up = [(0.0, 0.1), (0.5, 0.2), (1.0, 0.9)];
        assert_eq!(isotonic(&up), up.to_vec());
    }

    #[test]
    fn binomial_inside_matches_the_exact_sum() {
        // Exact sums of C(n,i) p^i (1-p)^(n-i) in Python: i = 5..15 at p 0.08, i = 0..3
        // at p 0.02 (n = 100); the bounds are percent and round inward.
        assert!((binomial_inside(100, 0.08, 4.1, 15.0) - 0.9038138599712798).abs() < 1e-9);
        assert!((binomial_inside(100, 0.02, 0.0, 3.7) - 0.8589615633982938).abs() < 1e-9);
        assert_eq!(binomial_inside(100, 0.5, 40.2, 40.8), 0.0);
    }

    #[test]
    fn binomial_nll_is_least_at_the_observed_rate() {
        let at = |p| binomial_nll(8.0, 100.0, p);
        assert!(at(0.08) < at(0.07) && at(0.08) < at(0.09));
        assert!(at(0.0).is_finite());
    }

    #[test]
    fn s_inverts_where_it_crosses() {
        let g = [(0.5, 0.0), (0.7, 0.1), (0.9, 0.5)];
        assert!((s_inverse(&g, 0.05) - 0.6).abs() < 1e-12);
        assert!((s_inverse(&g, 0.3) - 0.8).abs() < 1e-12);
        assert_eq!(s_inverse(&g, 0.9), 0.9);
    }

    #[test]
    fn s_interpolates_and_clamps() {
        let g = [(0.5, 0.0), (0.7, 0.1), (0.9, 0.5)];
        assert_eq!(s_at(&g, 0.4), 0.0);
        assert!((s_at(&g, 0.8) - 0.3).abs() < 1e-12);
        assert_eq!(s_at(&g, 1.0), 0.5);
    }

    #[test]
    fn paper_methods_have_no_deadline_cut_and_a_fixed_overhead() {
        let m = paper_method("fixed-300").unwrap();
        assert!(!m.deadline_cut && !m.budget.live_overhead);
        assert!(paper_method("nope").is_err());
    }
}
