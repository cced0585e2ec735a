//! The outputs of `pace eval` in its folder, computed from the stored episodes (reporting
//! only; nothing here decides what runs): `table-<suite>.md` / `.csv` with the paper's
//! row beside each measured one, `stats.md` (the paired tests), `sweep-fit.md`,
//! `pareto.svg` / `pareto.png`, `summary.json` and `README.md`.

use super::paper::{self, PaperRow};
use super::runner::{EvalError, EvalPlan, MethodEntry, RunReport};
use super::stats;
use super::store::{EpisodeRow, Store};
use super::suite::{Suite, label};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The aggregate of one method over its episodes.
#[derive(Debug, Clone, Serialize)]
pub struct MethodStats {
    /// Method name.
    pub method: String,
    /// Label in tables.
    pub label: String,
    /// A PACE variant (pipelined) rather than a serial baseline.
    pub pace: bool,
    /// Episodes.
    pub n: usize,
    /// Successful episodes.
    pub successes: usize,
    /// Success rate, %.
    pub sr: f64,
    /// Wilson 95% interval, %.
    pub ci: (f64, f64),
    /// Steps, mean and sd.
    pub steps: (f64, f64),
    /// Mean thinking, s.
    pub think_s: f64,
    /// Mean execution, s.
    pub exec_s: f64,
    /// Mean measured pipeline time, s.
    pub pipeline_s: f64,
    /// Mean analytic pipeline time, s.
    pub pipeline_model_s: f64,
    /// Mean gap time, s.
    pub gap_s: f64,
    /// Hidden / total thinking over all episodes, %.
    pub hiding: f64,
    /// Thinking tokens per step.
    pub tokens_per_step: f64,
    /// Gap misses by cause (all episodes).
    pub gap_causes: BTreeMap<String, u32>,
    /// Episode ends by reason.
    pub ends: BTreeMap<String, u32>,
    /// Cuts per episode.
    pub cuts: f64,
    /// Rejected proposals per episode.
    pub invalid: f64,
    /// Server errors (all episodes).
    pub server_errors: u32,
    /// Wall seconds the episodes took (sum).
    pub wall_s: f64,
}

/// The stored episodes of `m` over the plan's instances, in instance order.
fn episodes_of<'a>(
    rows: &'a BTreeMap<(String, String, u64), &'a EpisodeRow>,
    m: &MethodEntry,
    plan: &EvalPlan,
) -> Vec<&'a EpisodeRow> {
    let mut out = Vec::new();
    for (task, seeds) in &plan.instances {
        for &seed in seeds {
            if let Some(r) = rows.get(&(m.hash.clone(), task.clone(), seed)) {
                out.push(*r);
            }
        }
    }
    out
}

fn aggregate(method: &MethodEntry, label: String, eps: &[&EpisodeRow]) -> Option<MethodStats> {
    let n = eps.len();
    if n == 0 {
        return None;
    }
    let mean = |f: &dyn Fn(&EpisodeRow) -> f64| eps.iter().map(|r| f(r)).sum::<f64>() / n as f64;
    let successes = eps.iter().filter(|r| r.metrics.success).count();
    let ci = stats::wilson(successes as u64, n as u64, 0.95)
        .map(|i| (100.0 * i.lo, 100.0 * i.hi))
        .unwrap_or((0.0, 100.0));
    let steps: Vec<f64> = eps.iter().map(|r| f64::from(r.metrics.steps)).collect();
    let steps = stats::mean_sd(&steps)
        .map(|m| (m.mean, m.sd))
        .unwrap_or((0.0, 0.0));
    let think: f64 = eps.iter().map(|r| r.metrics.think_s).sum();
    let hidden: f64 = eps
        .iter()
        .map(|r| r.metrics.hiding_rate * r.metrics.think_s)
        .sum();
    let total_steps: f64 = eps.iter().map(|r| f64::from(r.metrics.steps)).sum();
    let tokens: f64 = eps.iter().map(|r| r.metrics.think_tokens as f64).sum();
    let mut gap_causes = BTreeMap::new();
    let mut ends = BTreeMap::new();
    for r in eps {
        for (c, k) in &r.metrics.gap_causes {
            *gap_causes.entry(c.clone()).or_insert(0) += k;
        }
        *ends.entry(r.metrics.end.clone()).or_insert(0) += 1;
    }
    Some(MethodStats {
        method: method.name.clone(),
        label,
        pace: method.config.pipelined(),
        n,
        successes,
        sr: 100.0 * successes as f64 / n as f64,
        ci,
        steps,
        think_s: mean(&|r| r.metrics.think_s),
        exec_s: mean(&|r| r.metrics.exec_s),
        pipeline_s: mean(&|r| r.metrics.pipeline_measured_s),
        pipeline_model_s: mean(&|r| r.metrics.pipeline_model_s),
        gap_s: mean(&|r| r.metrics.gap_s),
        hiding: if think > 0.0 {
            100.0 * hidden / think
        } else {
            0.0
        },
        tokens_per_step: if total_steps > 0.0 {
            tokens / total_steps
        } else {
            0.0
        },
        gap_causes,
        ends,
        cuts: mean(&|r| f64::from(r.metrics.cuts)),
        invalid: mean(&|r| f64::from(r.metrics.invalid)),
        server_errors: eps.iter().map(|r| r.metrics.server_errors).sum(),
        wall_s: eps.iter().map(|r| r.wall_s).sum(),
    })
}

/// One suite's rows: measured and the paper's.
#[derive(Debug, Clone, Serialize)]
pub struct SuiteTable {
    /// The suite.
    pub suite: Suite,
    /// Rows in the suite's order (methods with no episode are left out).
    pub rows: Vec<(MethodStats, Option<PaperRow>)>,
}

/// One task's row of the complexity suite.
#[derive(Debug, Clone, Serialize)]
pub struct TaskStats {
    /// The task.
    pub task: String,
    /// Measured.
    pub measured: MethodStats,
    /// The paper's.
    pub paper: Option<paper::TaskRow>,
}

/// One paired comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Paired {
    /// Method A.
    pub a: String,
    /// Method B.
    pub b: String,
    /// Pairs (instances both ran).
    pub n: usize,
    /// A minus B success rate, points.
    pub delta_sr: f64,
    /// Mean of A minus B pipeline time, s.
    pub delta_time_s: f64,
    /// Wilcoxon signed-rank on pipeline times: statistic, p, method.
    pub wilcoxon: Option<(f64, f64, String)>,
    /// Exact McNemar on success: b, c, p.
    pub mcnemar: Option<(u64, u64, f64)>,
    /// The paper's figures.
    pub paper: Option<paper::PairedRow>,
}

/// The sweep's fit.
#[derive(Debug, Clone, Serialize)]
pub struct SweepFitReport {
    /// Budget levels and measured SR (fractions).
    pub points: Vec<(f64, f64)>,
    /// SR_min, SR_max (%), lambda, b90, RMSE (%), residuals (% points): free SR_min.
    pub free: Option<FitSummary>,
    /// The same with SR_min = 0.
    pub zero_floor: Option<FitSummary>,
    /// The same fit of the paper's own points.
    pub paper_points: Option<FitSummary>,
}

/// A fitted curve for reports.
#[derive(Debug, Clone, Serialize)]
pub struct FitSummary {
    /// SR_min, %.
    pub sr_min: f64,
    /// SR_max, %.
    pub sr_max: f64,
    /// lambda per token.
    pub lambda: f64,
    /// Budget reaching 90% of SR_max, tokens.
    pub b90: Option<f64>,
    /// RMSE, % points.
    pub rmse: f64,
    /// Residuals per level, % points.
    pub residuals: Vec<f64>,
    /// lambda at the end of the searched bracket.
    pub lambda_at_bound: bool,
}

fn fit_summary(f: &stats::BudgetFit) -> FitSummary {
    FitSummary {
        sr_min: 100.0 * f.sr_min,
        sr_max: 100.0 * f.sr_max,
        lambda: f.lambda,
        b90: f.budget_for_fraction(0.9).ok(),
        rmse: 100.0 * f.rmse,
        residuals: f.residuals.iter().map(|r| 100.0 * r).collect(),
        lambda_at_bound: f.lambda_at_bound,
    }
}

/// Pearson's chi-square test of homogeneity over one suite's methods: on the measured
/// counts, and on the paper's published counts (k of 100) for the same methods.
#[derive(Debug, Clone, Serialize)]
pub struct SuiteHomogeneity {
    /// The suite.
    pub suite: Suite,
    /// Methods tested (every row of the table).
    pub methods: Vec<String>,
    /// (statistic, dof, p) on the measured counts; `None` if not testable (fewer than
    /// two rows, or no row or every row succeeded).
    pub measured: Option<(f64, u64, f64)>,
    /// The same on the paper's counts, where every row has a paper row.
    pub paper: Option<(f64, u64, f64)>,
}

fn homogeneity_of(t: &SuiteTable) -> SuiteHomogeneity {
    let test = |groups: &[(u64, u64)]| {
        stats::homogeneity(groups)
            .ok()
            .map(|h| (h.statistic, h.dof, h.p))
    };
    let measured: Vec<(u64, u64)> = t
        .rows
        .iter()
        .map(|(m, _)| (m.successes as u64, m.n as u64))
        .collect();
    let paper: Option<Vec<(u64, u64)>> = t
        .rows
        .iter()
        .map(|(_, p)| p.map(|p| (p.sr.round() as u64, 100)))
        .collect();
    SuiteHomogeneity {
        suite: t.suite,
        methods: t.rows.iter().map(|(m, _)| m.method.clone()).collect(),
        measured: test(&measured),
        paper: paper.as_deref().and_then(test),
    }
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct EvalSummary {
    /// The command line.
    pub command: String,
    /// The run identity.
    pub run: super::store::RunIdentity,
    /// `paper` or `executive` budgets.
    pub budgets: String,
    /// Commits of the stored episodes.
    pub commits: Vec<String>,
    /// Suites.
    pub tables: Vec<SuiteTable>,
    /// Per-task results (complexity).
    pub per_task: Vec<TaskStats>,
    /// Paired tests.
    pub paired: Vec<Paired>,
    /// Sweep fit.
    pub sweep_fit: Option<SweepFitReport>,
    /// Per suite: could its methods share one success rate (measured and paper)?
    pub homogeneity: Vec<SuiteHomogeneity>,
    /// Episodes in the plan / run now / skipped.
    pub episodes: (usize, usize, usize),
    /// Wall seconds of this invocation.
    pub wall_s: f64,
    /// Wall seconds of all stored episodes of the plan (sum over workers).
    pub episode_wall_s: f64,
    /// What each suite cost.
    pub suite_time: Vec<SuiteTime>,
}

/// The episodes of one suite and the worker time they took.
#[derive(Debug, Clone, Serialize)]
pub struct SuiteTime {
    /// The suite.
    pub suite: Suite,
    /// Its methods in this plan.
    pub methods: usize,
    /// Its stored episodes (an episode several suites share counts in each).
    pub episodes: usize,
    /// Wall seconds of those episodes, summed over workers.
    pub worker_s: f64,
}

/// Builds the report of `plan` from `store`.
pub fn build(
    plan: &EvalPlan,
    suites: &[Suite],
    store: &Store,
    run: &RunReport,
    command: &str,
) -> EvalSummary {
    let rows: BTreeMap<(String, String, u64), &EpisodeRow> =
        store.rows().iter().map(|r| (r.key(), r)).collect();
    let entry = |name: &str| plan.methods.iter().find(|m| m.name == name);
    // The paper's figures are of the synchronous dataset only.
    let synchronous = plan
        .instances
        .iter()
        .all(|(t, _)| t.starts_with("synchronous/"));
    let mut tables = Vec::new();
    for &suite in suites {
        let mut t = SuiteTable {
            suite,
            rows: Vec::new(),
        };
        for name in suite_methods(plan, suites, suite) {
            let Some(m) = entry(&name) else { continue };
            let eps = episodes_of(&rows, m, plan);
            if let Some(s) = aggregate(m, label(suite, &name), &eps) {
                let paper_row = paper::row_for(suite.name(), &name).filter(|_| synchronous);
                t.rows.push((s, paper_row));
            }
        }
        tables.push(t);
    }
    let mut per_task = Vec::new();
    if suites.contains(&Suite::Complexity)
        && let Some(m) = entry("pace")
    {
        for (task, seeds) in &plan.instances {
            let eps: Vec<&EpisodeRow> = seeds
                .iter()
                .filter_map(|&s| rows.get(&(m.hash.clone(), task.clone(), s)).copied())
                .collect();
            let short = task.split_once('/').map(|(_, n)| n).unwrap_or(task);
            if let Some(measured) = aggregate(m, short.to_string(), &eps) {
                per_task.push(TaskStats {
                    task: task.clone(),
                    measured,
                    paper: task
                        .starts_with("synchronous/")
                        .then(|| paper::PER_TASK.iter().find(|r| r.task == short).copied())
                        .flatten(),
                });
            }
        }
    }
    let mut paired = Vec::new();
    for p in paper::PAIRED {
        let (Some(a), Some(b)) = (entry(p.a), entry(p.b)) else {
            continue;
        };
        if let Some(x) = pair(plan, &rows, a, b, synchronous.then_some(p)) {
            paired.push(x);
        }
    }
    let sweep_fit = suites
        .contains(&Suite::Sweep)
        .then(|| sweep_fit(&tables))
        .flatten();
    let mut commits: Vec<String> = store.rows().iter().map(|r| r.commit.clone()).collect();
    commits.sort();
    commits.dedup();
    let episode_wall_s = plan
        .methods
        .iter()
        .flat_map(|m| episodes_of(&rows, m, plan))
        .map(|r| r.wall_s)
        .sum();
    let suite_time = suites
        .iter()
        .map(|&suite| {
            let methods: Vec<&MethodEntry> = suite_methods(plan, suites, suite)
                .iter()
                .filter_map(|n| entry(n))
                .collect();
            let eps: Vec<&EpisodeRow> = methods
                .iter()
                .flat_map(|m| episodes_of(&rows, m, plan))
                .collect();
            SuiteTime {
                suite,
                methods: methods.len(),
                episodes: eps.len(),
                worker_s: eps.iter().map(|r| r.wall_s).sum(),
            }
        })
        .collect();
    let homogeneity = tables.iter().map(homogeneity_of).collect();
    EvalSummary {
        command: command.into(),
        run: plan.identity(),
        budgets: plan.budgets.clone(),
        commits,
        tables,
        per_task,
        paired,
        sweep_fit,
        homogeneity,
        episodes: (run.planned, run.ran, run.skipped),
        wall_s: run.wall_s,
        episode_wall_s,
        suite_time,
    }
}

/// The methods of `suite` in this plan, in the suite's order; methods of no selected
/// suite (`--methods` with a TOML method, say) go to the first suite's table.
fn suite_methods(plan: &EvalPlan, suites: &[Suite], suite: Suite) -> Vec<String> {
    let in_plan = |m: &String| plan.methods.iter().any(|e| &e.name == m);
    let mut out: Vec<String> = suite.methods().into_iter().filter(in_plan).collect();
    if suites.first() == Some(&suite) {
        for e in &plan.methods {
            if !suites.iter().any(|s| s.methods().contains(&e.name)) {
                out.push(e.name.clone());
            }
        }
    }
    out
}

fn pair(
    plan: &EvalPlan,
    rows: &BTreeMap<(String, String, u64), &EpisodeRow>,
    a: &MethodEntry,
    b: &MethodEntry,
    paper: Option<paper::PairedRow>,
) -> Option<Paired> {
    let (mut sa, mut sb, mut ta, mut tb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (task, seeds) in &plan.instances {
        for &seed in seeds {
            let ka = (a.hash.clone(), task.clone(), seed);
            let kb = (b.hash.clone(), task.clone(), seed);
            if let (Some(x), Some(y)) = (rows.get(&ka), rows.get(&kb)) {
                sa.push(x.metrics.success);
                sb.push(y.metrics.success);
                ta.push(x.metrics.pipeline_measured_s);
                tb.push(y.metrics.pipeline_measured_s);
            }
        }
    }
    let n = sa.len();
    if n == 0 {
        return None;
    }
    let rate = |s: &[bool]| 100.0 * s.iter().filter(|&&x| x).count() as f64 / n as f64;
    let delta_time_s = ta.iter().zip(&tb).map(|(x, y)| x - y).sum::<f64>() / n as f64;
    Some(Paired {
        a: a.name.clone(),
        b: b.name.clone(),
        n,
        delta_sr: rate(&sa) - rate(&sb),
        delta_time_s,
        wilcoxon: stats::wilcoxon_signed_rank(&ta, &tb).ok().map(|w| {
            (
                w.statistic,
                w.p_value,
                format!("{:?}", w.method).to_lowercase(),
            )
        }),
        mcnemar: stats::mcnemar_paired(&sa, &sb)
            .ok()
            .map(|m| (m.b, m.c, m.p_value)),
        paper,
    })
}

fn sweep_fit(tables: &[SuiteTable]) -> Option<SweepFitReport> {
    let t = tables.iter().find(|t| t.suite == Suite::Sweep)?;
    let points: Vec<(f64, f64)> = t
        .rows
        .iter()
        .filter_map(|(s, _)| {
            let b: f64 = s.method.strip_prefix("fixed-")?.parse().ok()?;
            Some((b, s.sr / 100.0))
        })
        .collect();
    if points.len() < 3 {
        return None;
    }
    let paper_points: Vec<(f64, f64)> = paper::SWEEP
        .iter()
        .map(|(b, r)| (f64::from(*b), r.sr / 100.0))
        .collect();
    Some(SweepFitReport {
        free: stats::fit_budget_curve(&points)
            .ok()
            .map(|f| fit_summary(&f)),
        zero_floor: stats::fit_budget_curve_zero_floor(&points)
            .ok()
            .map(|f| fit_summary(&f)),
        paper_points: stats::fit_budget_curve(&paper_points)
            .ok()
            .map(|f| fit_summary(&f)),
        points,
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}"))
        .unwrap_or_else(|| "–".into())
}

/// The simulation label every table with the synthetic model carries.
const SIMULATED: &str = "Success rates under the synthetic model are a property of the \
simulation (profile named above), not findings about a language model. Its times are the \
executive's own.";

fn model_line(s: &EvalSummary) -> String {
    let budgets = if s.budgets == "paper" {
        "Budgets: `paper` (enforced in tokens only, fixed 0.2 s overhead, as the paper ran its methods; no deadline cut).\n\n"
    } else {
        "Budgets: `executive` (the presets as `pace run` runs them: the watchdog also cuts at the action's deadline, live overhead).\n\n"
    };
    budgets.to_string()
        + &match (&s.run.model, &s.run.server) {
            (Some(m), _) => format!(
                "Model: synthetic, profile `{}`; clock {}, time scale {}.\n\n{SIMULATED}\n",
                m.profile, s.run.clock, s.run.time_scale
            ),
            (None, Some(srv)) => format!(
                "Model: real server {} ({}, {} endpoint{}); clock {}, time scale {}.\n",
                srv.url,
                srv.dialect,
                srv.endpoint,
                srv.model
                    .as_deref()
                    .map(|m| format!(", model {m}"))
                    .unwrap_or_default(),
                s.run.clock,
                s.run.time_scale
            ),
            (None, None) => String::new(),
        }
}

/// `table-<suite>.md`.
pub fn table_md(s: &EvalSummary, t: &SuiteTable) -> String {
    let mut out = format!("# {}\n\n{}\n", t.suite.title(), model_line(s));
    if t.suite == Suite::Complexity {
        out.push_str("| task | n | SR % | 95% CI | steps | pipeline s | paper SR % | paper steps | paper pipeline s |\n|---|---|---|---|---|---|---|---|---|\n");
        for r in &s.per_task {
            let m = &r.measured;
            let (psr, psteps, ppipe) = match &r.paper {
                Some(p) if p.steps.0 == p.steps.1 => (
                    format!("{:.0}", p.sr),
                    format!(
                        "{:.1}{}",
                        p.steps.0,
                        p.steps_sd
                            .map(|sd| format!(" ± {sd:.1}"))
                            .unwrap_or_default()
                    ),
                    format!("{:.1}", p.pipeline_s.0),
                ),
                Some(p) => (
                    format!("{:.0} (tasks 6-9)", p.sr),
                    format!("{:.1}-{:.1}", p.steps.0, p.steps.1),
                    format!("{:.1}-{:.1}", p.pipeline_s.0, p.pipeline_s.1),
                ),
                None => ("–".into(), "–".into(), "–".into()),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {:.0} | [{:.1}, {:.1}] | {:.1} ± {:.1} | {:.1} | {psr} | {psteps} | {ppipe} |",
                m.label, m.n, m.sr, m.ci.0, m.ci.1, m.steps.0, m.steps.1, m.pipeline_s
            );
        }
        return out;
    }
    out.push_str("Each method's measured row, then the paper's published row (↳ paper).\n\n");
    out.push_str("| method | n | SR % | 95% CI | steps | think s | exec s | pipeline s (measured) | pipeline s (analytic) | gap s | hiding % | tokens/step |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (m, p) in &t.rows {
        let _ = writeln!(
            out,
            "| {} | {} | {:.0} | [{:.1}, {:.1}] | {:.2} ± {:.1} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.0} |",
            m.label,
            m.n,
            m.sr,
            m.ci.0,
            m.ci.1,
            m.steps.0,
            m.steps.1,
            m.think_s,
            m.exec_s,
            m.pipeline_s,
            m.pipeline_model_s,
            m.gap_s,
            m.hiding,
            m.tokens_per_step
        );
        if let Some(p) = p {
            let _ = writeln!(
                out,
                "| ↳ paper | 100 | {:.0} | {} | {:.2}{} | {:.2} | {} | {:.2} | – | {} | {:.1} | – |",
                p.sr,
                p.ci.map(|(a, b)| format!("[{a:.1}, {b:.1}]"))
                    .unwrap_or_else(|| "–".into()),
                p.steps,
                p.steps_sd
                    .map(|sd| format!(" ± {sd:.1}"))
                    .unwrap_or_default(),
                p.think_s,
                opt(p.exec_s, 2),
                p.pipeline_s,
                opt(p.gap_s, 2),
                p.hiding
            );
        }
    }
    out
}

/// One measured CSV line.
fn measured_csv(suite: &str, label: &str, m: &MethodStats) -> String {
    format!(
        "{suite},{},{label},measured,{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
        m.method,
        m.n,
        m.sr,
        m.ci.0,
        m.ci.1,
        m.steps.0,
        m.steps.1,
        m.think_s,
        m.exec_s,
        m.pipeline_s,
        m.pipeline_model_s,
        m.gap_s,
        m.hiding,
        m.tokens_per_step
    )
}

/// `table-<suite>.csv`: one line per measured and per paper row.
pub fn table_csv(s: &EvalSummary, t: &SuiteTable) -> String {
    let mut out = String::from(
        "suite,method,label,source,n,sr,ci_lo,ci_hi,steps,steps_sd,think_s,exec_s,pipeline_measured_s,pipeline_model_s,gap_s,hiding,tokens_per_step\n",
    );
    let q = |x: &str| format!("\"{}\"", x.replace('"', "\"\""));
    let o = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    if t.suite == Suite::Complexity {
        for r in &s.per_task {
            let m = &r.measured;
            out.push_str(&measured_csv("complexity", &q(&r.task), m));
            if let Some(p) = &r.paper {
                let _ = writeln!(
                    out,
                    "complexity,{},{},paper,10,{},,,{},{},,,{},,,,",
                    m.method,
                    q(&r.task),
                    p.sr,
                    p.steps.0,
                    o(p.steps_sd),
                    p.pipeline_s.0
                );
            }
        }
        return out;
    }
    for (m, p) in &t.rows {
        out.push_str(&measured_csv(t.suite.name(), &q(&m.label), m));
        if let Some(p) = p {
            let _ = writeln!(
                out,
                "{},{},{},paper,100,{},{},{},{},{},{},{},{},,{},{},",
                t.suite.name(),
                m.method,
                q(p.label),
                p.sr,
                o(p.ci.map(|c| c.0)),
                o(p.ci.map(|c| c.1)),
                p.steps,
                o(p.steps_sd),
                p.think_s,
                o(p.exec_s),
                p.pipeline_s,
                o(p.gap_s),
                p.hiding
            );
        }
    }
    out
}

/// `stats.md`.
pub fn stats_md(s: &EvalSummary) -> String {
    let mut out = format!("# Paired statistics\n\n{}\n", model_line(s));
    out.push_str(
        "Paired over the instances both methods ran. Success: exact McNemar on the discordant \
pairs (b = A succeeded and B failed, c = the reverse). Time: Wilcoxon signed-rank on the \
measured pipeline times (scipy's defaults: zero differences dropped, average ranks for ties, \
exact distribution for n <= 50 without ties, else the normal approximation with the tie \
correction). No multiple-comparison correction, as in the paper.\n\n",
    );
    out.push_str("| A vs B | n | Δ SR % | Δ time s | p (time, Wilcoxon) | p (SR, McNemar; b, c) | paper Δ SR | paper Δ time | paper p time | paper p SR |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for p in &s.paired {
        let (pd_sr, pd_t, pp_t, pp_sr) = match &p.paper {
            Some(x) => (
                format!("{:+.1}", x.delta_sr),
                format!("{:+.1}", x.delta_time_s),
                x.p_time.to_string(),
                format!("{:.2}", x.p_sr),
            ),
            None => ("–".into(), "–".into(), "–".into(), "–".into()),
        };
        let _ = writeln!(
            out,
            "| {} vs {} | {} | {:+.1} | {:+.1} | {} | {} | {pd_sr} | {pd_t} | {pp_t} | {pp_sr} |",
            p.a,
            p.b,
            p.n,
            p.delta_sr,
            p.delta_time_s,
            p.wilcoxon
                .as_ref()
                .map(|(_, pv, m)| format!("{} ({m})", p_fmt(*pv)))
                .unwrap_or_else(|| "–".into()),
            p.mcnemar
                .map(|(b, c, pv)| format!("{:.3} ({b}, {c})", pv))
                .unwrap_or_else(|| "–".into()),
        );
    }
    if s.paired.is_empty() {
        out.push_str("\n(No pair of the paper's comparisons was run: run the main suite.)\n");
    }
    out.push_str(
        "\n## Could a suite's methods share one success rate?\n\n\
Pearson's chi-square test of homogeneity over every method of the table (as scipy \
`chi2_contingency(..., correction=False)`), on the measured counts and on the paper's \
published counts (k of 100) of the same methods. A large p means the rates cannot be told \
apart at this n: their order is then not evidence of anything.\n\n\
| suite | methods | measured chi² (dof), p | paper chi² (dof), p |\n|---|---|---|---|\n",
    );
    let cell = |t: Option<(f64, u64, f64)>| {
        t.map_or("–".to_string(), |(x, d, p)| {
            format!("{x:.2} ({d}), {}", p_fmt(p))
        })
    };
    for h in &s.homogeneity {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} |",
            h.suite.name(),
            h.methods.len(),
            cell(h.measured),
            cell(h.paper)
        );
    }
    out
}

fn p_fmt(p: f64) -> String {
    if p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

/// `sweep-fit.md`.
pub fn sweep_md(s: &EvalSummary, f: &SweepFitReport) -> String {
    let mut out = format!(
        "# Budget sweep fit\n\n{}\nSR(b) = SR_max (1 - e^(-lambda b)) + SR_min, least squares over the levels \
(for each lambda the model is linear in SR_max and SR_min; lambda by a log grid and \
golden-section search). b90 = ln(10) / lambda, the budget reaching 90% of SR_max.\n\n",
        model_line(s)
    );
    out.push_str(
        "| fit | SR_min % | SR_max % | lambda | b90 tokens | RMSE % |\n|---|---|---|---|---|---|\n",
    );
    let line = |out: &mut String, name: &str, x: &Option<FitSummary>| {
        if let Some(x) = x {
            let _ = writeln!(
                out,
                "| {name} | {:.2} | {:.2} | {:.5}{} | {} | {:.2} |",
                x.sr_min,
                x.sr_max,
                x.lambda,
                if x.lambda_at_bound { " (at bound)" } else { "" },
                opt(x.b90, 0),
                x.rmse
            );
        }
    };
    line(&mut out, "measured, SR_min free", &f.free);
    line(&mut out, "measured, SR_min = 0", &f.zero_floor);
    line(&mut out, "paper's points, SR_min free", &f.paper_points);
    let p = paper::SWEEP_FIT;
    let _ = writeln!(
        out,
        "| paper's published fit | ~{:.0} | {:.0}-{:.0} | ~{} | {:.0}-{:.0} | – |",
        p.sr_min, p.sr_max.0, p.sr_max.1, p.lambda, p.b90.0, p.b90.1
    );
    out.push_str("\n| budget | measured SR % | fit (SR_min free) % | residual | paper SR % |\n|---|---|---|---|---|\n");
    for (i, (b, sr)) in f.points.iter().enumerate() {
        let paper_sr = paper::SWEEP
            .iter()
            .find(|(x, _)| f64::from(*x) == *b)
            .map(|(_, r)| format!("{:.0}", r.sr))
            .unwrap_or_else(|| "–".into());
        let (fit, res) = match &f.free {
            Some(x) => (
                format!("{:.1}", 100.0 * sr - x.residuals[i]),
                format!("{:+.1}", x.residuals[i]),
            ),
            None => ("–".into(), "–".into()),
        };
        let _ = writeln!(
            out,
            "| {b:.0} | {:.0} | {fit} | {res} | {paper_sr} |",
            100.0 * sr
        );
    }
    out
}

/// The machine, for the README.
fn machine() -> String {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let kernel = read("/proc/sys/kernel/osrelease").trim().to_string();
    let cpu = read("/proc/cpuinfo")
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .unwrap_or_default();
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    format!("Linux {kernel}, {cores} cores ({cpu})")
}

/// `README.md` of the folder.
pub fn readme(s: &EvalSummary, suites: &[Suite], files: &[String]) -> String {
    let mut out = String::from("# pace eval results\n\n");
    let _ = writeln!(out, "Command: `{}`\n", s.command);
    let _ = writeln!(out, "Machine: {}\n", machine());
    out.push_str(&model_line(s));
    if let Some(m) = &s.run.model {
        let _ = writeln!(
            out,
            "\nModel parameters: {}\n",
            serde_json::to_string(m).unwrap_or_default()
        );
    }
    let names: Vec<&str> = suites.iter().map(|x| x.name()).collect();
    let _ = writeln!(
        out,
        "Suites: {}. Episodes: {} planned, {} run by the last invocation, {} taken from \
earlier invocations (`episodes.jsonl`).\n",
        names.join(", "),
        s.episodes.0,
        s.episodes.1,
        s.episodes.2
    );
    let _ = writeln!(
        out,
        "Time: the last invocation took {:.1} s of wall time; the stored episodes took {:.1} \
worker-seconds in all.\n",
        s.wall_s, s.episode_wall_s
    );
    if s.suite_time.len() > 1 {
        out.push_str(
            "Per suite (an episode several suites share, PACE's say, is run once and \
counted in each):\n\n| suite | methods | episodes | worker-seconds |\n|---|---|---|---|\n",
        );
        for t in &s.suite_time {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.1} |",
                t.suite.name(),
                t.methods,
                t.episodes,
                t.worker_s
            );
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "Commits of the stored episodes: {}\n",
        s.commits.join(", ")
    );
    out.push_str("Files:\n");
    for f in files {
        let _ = writeln!(out, "- `{f}`");
    }
    out
}

/// The Pareto points of the main suite (or of every measured method).
pub fn pareto_points(s: &EvalSummary) -> Vec<super::plot::ParetoPoint> {
    let table = s
        .tables
        .iter()
        .find(|t| t.suite == Suite::Main && !t.rows.is_empty())
        .or_else(|| s.tables.iter().find(|t| !t.rows.is_empty()));
    table
        .map(|t| {
            t.rows
                .iter()
                .map(|(m, _)| super::plot::ParetoPoint {
                    label: m.label.clone(),
                    kind: if m.pace {
                        super::plot::PointKind::Pace
                    } else {
                        super::plot::PointKind::Baseline
                    },
                    success: m.sr / 100.0,
                    ci_lo: m.ci.0 / 100.0,
                    ci_hi: m.ci.1 / 100.0,
                    pipeline_s: m.pipeline_s,
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Writes every output file into `dir`; returns their names.
pub fn write_all(dir: &Path, s: &EvalSummary, suites: &[Suite]) -> Result<Vec<String>, EvalError> {
    let write = |name: &str, text: &str| -> Result<(), EvalError> {
        let path: PathBuf = dir.join(name);
        std::fs::write(&path, text).map_err(|source| EvalError::Write { path, source })
    };
    let mut files = vec!["episodes.jsonl".to_string()];
    for t in &s.tables {
        let name = t.suite.name();
        write(&format!("table-{name}.md"), &table_md(s, t))?;
        write(&format!("table-{name}.csv"), &table_csv(s, t))?;
        files.push(format!("table-{name}.md"));
        files.push(format!("table-{name}.csv"));
    }
    write("stats.md", &stats_md(s))?;
    files.push("stats.md".into());
    if let Some(f) = &s.sweep_fit {
        write("sweep-fit.md", &sweep_md(s, f))?;
        files.push("sweep-fit.md".into());
    }
    let points = pareto_points(s);
    if !points.is_empty() {
        let title = "Success rate vs pipeline time";
        super::plot::write_pareto(
            &points,
            title,
            &dir.join("pareto.svg"),
            &dir.join("pareto.png"),
        )
        .map_err(|e| EvalError::Write {
            path: dir.join("pareto.svg"),
            source: std::io::Error::other(e.to_string()),
        })?;
        files.push("pareto.svg".into());
        files.push("pareto.png".into());
    }
    files.push("summary.json".into());
    files.push("README.md".into());
    write(
        "summary.json",
        &serde_json::to_string_pretty(s).unwrap_or_default(),
    )?;
    write("README.md", &readme(s, suites, &files))?;
    Ok(files)
}
