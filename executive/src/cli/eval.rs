//! `pace eval`: the paper's experiments over many episodes, resumable, with tables,
//! statistics and plots in one folder.

use crate::config::MethodConfig;
use crate::eval::runner::{EvalClock, EvalPlan, MethodEntry};
use crate::eval::store::Store;
use crate::eval::suite::{Suite, instances};
use crate::eval::{report, runner};
use clap::Args;
use pace_llm_bridge::{Dialect, Endpoint, ServerConfig};
use std::path::PathBuf;
use std::process::ExitCode;

/// `pace eval [OPTIONS]` runs a suite; `pace eval calibrate` fits the synthetic model.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct EvalCommand {
    /// `calibrate`, or nothing to run a suite.
    #[command(subcommand)]
    pub sub: Option<EvalSub>,
    /// The suite's options.
    #[command(flatten)]
    pub args: EvalArgs,
}

/// Subcommands of `pace eval`.
#[derive(Debug, clap::Subcommand)]
pub enum EvalSub {
    /// Fit the synthetic model's parameters to the paper's tables by running the
    /// executive in virtual time (writes calibration.md and calibration.json to --out).
    Calibrate(CalibrateArgs),
}

/// Options of `pace eval calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds per task in the time fit (of the 10 testing seeds).
    #[arg(long, default_value_t = 2)]
    pub time_seeds: usize,
    /// Nelder-Mead evaluations of the time fit.
    #[arg(long, default_value_t = 40)]
    pub time_evals: usize,
    /// Model seeds per instance when measuring S(q).
    #[arg(long, default_value_t = 3)]
    pub replicas: u64,
    /// Model seeds per instance when the fitted model runs the sweep (verification).
    #[arg(long, default_value_t = 5)]
    pub verify_replicas: u64,
    /// The q grid of S(q): FROM:TO:STEP.
    #[arg(long, default_value = "0.0:1.0:0.025")]
    pub q_grid: String,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Start from this profile's parameters (`paper`, `demo` or a TOML profile file).
    #[arg(long, default_value = "paper")]
    pub profile: String,
    /// `--only success`: the hardness values the surrogate fit is held at (each
    /// candidate is then simulated on every row), besides leaving it free.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1,1.5,2")]
    pub sigma_grid: Vec<f64>,
    /// `--only success`: hold the sweep target as a constraint, every sweep level's
    /// expected rate this many binomial standard deviations (one draw of 100) inside the
    /// paper's 95% interval, and prefer the candidates with the most simulated levels
    /// inside; `off` (default, as the `paper` profile was fitted): the likelihood alone.
    #[arg(long, default_value = "off")]
    pub sweep_margin: String,
    /// Fit one stage only, on top of the starting profile: `plans` (plan_line_p),
    /// `react` (thought_median_tokens), about a minute each, `invalid` (invalid_share,
    /// from the budget sweep's steps, about 5 minutes), or `success` (the success
    /// curve with hard states and overthinking, checked on the adaptive methods) or
    /// `variants` (the alpha scale of PACE-A, -B, -C, fitted to their thinking), or
    /// `check` (no fit: every published row's rate under the profile with
    /// --verify-replicas model seeds, against the paper's intervals, and the main table's
    /// order in expectation), or `bound` (no fit: the success rate of a thinker that knows
    /// every state's hardness, at the sweep's budgets and at each published row's thinking,
    /// the most any allocation rule can reach); writes calibration-STAGE.md and .json.
    /// Default: every stage.
    #[arg(long)]
    pub only: Option<String>,
}

/// Run an evaluation suite (defaults: synthetic model, `paper` profile, virtual time).
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Suite: main, control, allocation, sweep, complexity or all.
    #[arg(long, default_value = "main")]
    pub suite: String,
    /// Dataset: synchronous or asynchronous.
    #[arg(long, default_value = "synchronous")]
    pub dataset: String,
    /// Tasks (default: all of the dataset), by name (`0_cheese_sandwich`) or index (`0`).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Instance seeds (default: the 10 testing seeds 42, 84, ..., 420).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Methods instead of the suite's own: presets (`pace`, `fixed-N`, ...) or TOML
    /// method files (`*.toml`).
    #[arg(long, value_delimiter = ',')]
    pub methods: Vec<String>,
    /// 2 seeds per task (42, 84): a quick look (with the main suite unless --suite says).
    #[arg(long)]
    pub quick: bool,
    /// Clock: virtual (default with the synthetic model: deterministic, milliseconds per
    /// episode) or real (threads and the wall clock; the only mode with --server).
    #[arg(long)]
    pub clock: Option<String>,
    /// Wall seconds per nominal second (default 1 in virtual time, where it changes
    /// nothing but rounding; 0.01 in real time).
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Episodes in parallel (default: every core in virtual time, and in real time under
    /// `--rt warn|strict`; 1 in real time with `--rt off`). In real time worker w runs
    /// its episodes' execution thread and watchdog on core w mod cores and their
    /// reasoning thread on the next one, pinned and prioritised under `--rt warn|strict`:
    /// with 2 workers on 2 cores each execution thread has a core of its own and
    /// preempts the other episode's reasoning there (measured against 1 worker in
    /// bench/EVAL.md: the same jitter, half the wall time).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Real-time policy of the real-time episodes' execution threads: off (default, as
    /// `pace run`), warn or strict.
    #[arg(long, default_value = "off")]
    pub rt: String,
    /// How budgets are enforced: `paper` (in tokens only, with the fixed 0.2 s overhead,
    /// as the paper ran its methods: `deadline_cut = false`, `budget.live_overhead =
    /// false`) or `executive` (the presets as `pace run` runs them: the watchdog also cuts
    /// at the running action's deadline, the overhead is measured live).
    #[arg(long, default_value = "paper")]
    pub budgets: String,
    /// Synthetic model profile: paper (fitted to the paper's tables), demo, or a TOML file
    /// of parameters on top of one (`base = "paper"`, `name`, any model parameter).
    #[arg(long, default_value = "paper")]
    pub profile: String,
    /// Base URL of a real server (instead of the synthetic model; real time).
    #[arg(long)]
    pub server: Option<String>,
    /// Dialect of --server: vllm, llamacpp, sglang or openai.
    #[arg(long, default_value = "openai")]
    pub dialect: String,
    /// `model` field for --server.
    #[arg(long)]
    pub model: Option<String>,
    /// Endpoint of --server: completions or chat.
    #[arg(long, default_value = "completions")]
    pub endpoint: String,
    /// Keep the Gantt charts of this many episodes per method (in DIR/gantt).
    #[arg(long, default_value_t = 0)]
    pub gantt: usize,
    /// Output folder: episodes.jsonl (resumable), tables, stats, plots, summary.json.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Exit code of an evaluation stopped by Ctrl-C (resumable).
pub const EXIT_INTERRUPTED: u8 = 130;

/// Runs `pace eval`.
pub fn run(c: EvalCommand) -> ExitCode {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let result = match c.sub {
        Some(EvalSub::Calibrate(a)) => calibrate(a),
        None => eval(c.args, &command),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pace eval: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Resolves the options into a plan (every name checked before anything runs).
pub fn plan(a: &EvalArgs) -> Result<(EvalPlan, Vec<Suite>), String> {
    let suites = Suite::parse_list(&a.suite)?;
    let mut names: Vec<String> = Vec::new();
    if a.methods.is_empty() {
        for s in &suites {
            names.extend(s.methods());
        }
    } else {
        names = a.methods.clone();
    }
    let paper_budgets = match a.budgets.as_str() {
        "paper" => true,
        "executive" => false,
        other => return Err(format!("unknown --budgets {other} (paper or executive)")),
    };
    let mut methods: Vec<MethodEntry> = Vec::new();
    for n in names {
        let cfg = if n.ends_with(".toml") {
            MethodConfig::load(std::path::Path::new(&n))?
        } else {
            MethodConfig::preset(&n).ok_or_else(|| {
                format!(
                    "unknown method {n} (one of {}, or a .toml file)",
                    crate::config::PRESETS.join(", ")
                )
            })?
        };
        let mut cfg = cfg;
        if paper_budgets {
            cfg.deadline_cut = false;
            cfg.budget.live_overhead = false;
        }
        if !methods.iter().any(|m| m.name == cfg.name) {
            methods.push(MethodEntry::new(cfg));
        }
    }
    let seeds: Vec<u64> = if a.quick && a.seeds.is_empty() {
        pace_sim::testing_seeds().into_iter().take(2).collect()
    } else {
        a.seeds.clone()
    };
    let instances = instances(&a.dataset, &a.tasks, &seeds)?;
    let clock = match (a.clock.as_deref(), &a.server) {
        (Some("virtual"), Some(_)) => {
            return Err("--clock virtual runs the synthetic model in process: no --server".into());
        }
        (Some("virtual"), None) | (None, None) => EvalClock::Virtual,
        (Some("real"), _) | (None, Some(_)) => EvalClock::Real,
        (Some(other), _) => return Err(format!("unknown --clock {other} (virtual or real)")),
    };
    let time_scale = a.time_scale.unwrap_or(match clock {
        EvalClock::Virtual => 1.0,
        EvalClock::Real => 0.01,
    });
    if !(time_scale.is_finite() && time_scale > 0.0) {
        return Err("--time-scale must be > 0".into());
    }
    let rt: pace_drivers::rt::RtPolicy = a.rt.parse().map_err(|e| format!("--rt {}: {e}", a.rt))?;
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let jobs = match (a.jobs, clock) {
        (Some(0), _) => return Err("--jobs must be >= 1".into()),
        (Some(n), _) => n,
        (None, EvalClock::Virtual) => cores,
        // Pinned and prioritised, parallel episodes kept their execution threads' jitter
        // (bench/EVAL.md); unpinned, one episode's reasoning would share the other's core.
        (None, EvalClock::Real) if rt != pace_drivers::rt::RtPolicy::Off => cores,
        (None, EvalClock::Real) => 1,
    };
    if rt != pace_drivers::rt::RtPolicy::Off && clock == EvalClock::Virtual {
        return Err("--rt applies to --clock real (virtual time has no real-time threads)".into());
    }
    let endpoint = Endpoint::parse(&a.endpoint)
        .ok_or_else(|| format!("unknown --endpoint {} (completions or chat)", a.endpoint))?;
    let (model, server) = match &a.server {
        Some(url) => {
            let d = Dialect::parse(&a.dialect)
                .ok_or_else(|| format!("unknown dialect {}", a.dialect))?;
            let mut c = ServerConfig::new(url.clone(), d);
            c.model = a.model.clone();
            c.endpoint = endpoint;
            (None, Some(c))
        }
        None => {
            if endpoint != Endpoint::Completions {
                return Err("--endpoint applies to --server".into());
            }
            (Some(crate::episode::model_params(&a.profile, 150.0)?), None)
        }
    };
    Ok((
        EvalPlan {
            methods,
            instances,
            clock,
            time_scale,
            jobs,
            rt,
            model,
            server,
            gantt: a.gantt,
            budgets: a.budgets.clone(),
            out: a.out.clone().ok_or("--out is required")?,
            progress: !a.quiet,
        },
        suites,
    ))
}

fn eval(a: EvalArgs, command: &str) -> Result<ExitCode, String> {
    let (plan, suites) = plan(&a)?;
    let mut store = Store::open(&plan.out, &plan.identity()).map_err(|e| e.to_string())?;
    if let Some(w) = &store.repaired {
        tracing::warn!("{w}");
        eprintln!("pace eval: warning: {w}");
    }
    let planned = plan.keys().len();
    let done = {
        let have: std::collections::HashSet<_> = store.rows().iter().map(|r| r.key()).collect();
        plan.keys().iter().filter(|(k, _)| have.contains(k)).count()
    };
    eprintln!(
        "pace eval: {} methods x {} instances = {planned} episodes ({} clock, {}); {done} already in {}, {} to run on {} worker(s)",
        plan.methods.len(),
        plan.instances.iter().map(|(_, s)| s.len()).sum::<usize>(),
        plan.clock.name(),
        plan.model
            .as_ref()
            .map(|m| format!("synthetic model, profile {}", m.profile))
            .unwrap_or_else(|| "real server".into()),
        store.path().display(),
        planned - done,
        plan.jobs
    );
    let run = runner::execute(&plan, &mut store).map_err(|e| e.to_string())?;
    let summary = report::build(&plan, &suites, &store, &run, command);
    let files = report::write_all(&plan.out, &summary, &suites).map_err(|e| e.to_string())?;
    for t in &summary.tables {
        println!("{}", report::table_md(&summary, t));
    }
    eprintln!(
        "pace eval: {} episodes run in {:.1} s, {} skipped; wrote {} files to {}",
        run.ran,
        run.wall_s,
        run.skipped,
        files.len(),
        plan.out.display()
    );
    if run.interrupted {
        eprintln!(
            "pace eval: interrupted; the finished episodes are stored, rerun the same command to resume"
        );
        return Ok(ExitCode::from(EXIT_INTERRUPTED));
    }
    Ok(ExitCode::SUCCESS)
}

fn calibrate(a: CalibrateArgs) -> Result<ExitCode, String> {
    use crate::eval::calibrate::{CalibrateOptions, calibrate, report_md};
    let grid: Vec<f64> = a
        .q_grid
        .split(':')
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("--q-grid {}: {e} (FROM:TO:STEP)", a.q_grid))?;
    let [from, to, step] = grid[..] else {
        return Err(format!("--q-grid {}: expected FROM:TO:STEP", a.q_grid));
    };
    if !(0.0..=1.0).contains(&from) || !(from..=1.0).contains(&to) || step <= 0.0 {
        return Err(format!(
            "--q-grid {}: need 0 <= FROM <= TO <= 1 and STEP > 0",
            a.q_grid
        ));
    }
    if a.time_seeds == 0 || a.replicas == 0 || a.verify_replicas == 0 {
        return Err("--time-seeds, --replicas and --verify-replicas must be >= 1".into());
    }
    let start = crate::episode::model_params(&a.profile, 150.0)?;
    let workers = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    if let Some(stage) = a.only.as_deref() {
        use crate::eval::calibrate::{fit_plans, fit_react, plans_md, react_md};
        let progress = |line: &str| eprintln!("pace eval calibrate: {line}");
        let started = std::time::Instant::now();
        let (section, json) = match stage {
            "plans" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let p = fit_plans(&start, workers, progress).map_err(|e| e.to_string())?;
                (plans_md(&p), serde_json::to_string_pretty(&p))
            }
            "react" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let t = fit_react(&start, workers, progress).map_err(|e| e.to_string())?;
                (react_md(&t), serde_json::to_string_pretty(&t))
            }
            "success" => {
                if let Some(s) = a.sigma_grid.iter().find(|s| !(s.is_finite() && **s >= 0.0)) {
                    return Err(format!("--sigma-grid: {s} is not a hardness (>= 0)"));
                }
                let sweep_margin = match a.sweep_margin.as_str() {
                    "off" => None,
                    z => match z.parse::<f64>() {
                        Ok(z) if z.is_finite() && z >= 0.0 => Some(z),
                        _ => {
                            return Err(format!(
                                "--sweep-margin: {z} is neither `off` nor a number of standard deviations (>= 0)"
                            ));
                        }
                    },
                };
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let o = crate::eval::success_fit::SuccessFitOptions {
                    sweep_margin,
                    q_grid: (from, to, step),
                    replicas: a.replicas,
                    verify_replicas: a.verify_replicas,
                    sigma_grid: a.sigma_grid.clone(),
                    workers,
                };
                let f = crate::eval::success_fit::fit_success(&start, &o, progress)
                    .map_err(|e| e.to_string())?;
                (
                    crate::eval::success_fit::success_md(&f),
                    serde_json::to_string_pretty(&f),
                )
            }
            "invalid" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let f = crate::eval::calibrate::fit_invalid(&start, workers, progress)
                    .map_err(|e| e.to_string())?;
                (
                    crate::eval::calibrate::invalid_md(&f),
                    serde_json::to_string_pretty(&f),
                )
            }
            "variants" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let f = crate::eval::variant_fit::fit_variants(&start, workers, progress)
                    .map_err(|e| e.to_string())?;
                (
                    crate::eval::variant_fit::variants_md(&f),
                    serde_json::to_string_pretty(&f),
                )
            }
            "bound" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let b = crate::eval::bound::bound(&start, a.verify_replicas, workers, progress)
                    .map_err(|e| e.to_string())?;
                (
                    crate::eval::bound::bound_md(&b),
                    serde_json::to_string_pretty(&b),
                )
            }
            "check" => {
                std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
                let c = crate::eval::success_fit::check_profile(
                    &start,
                    a.verify_replicas,
                    workers,
                    progress,
                )
                .map_err(|e| e.to_string())?;
                (
                    crate::eval::success_fit::check_md(&c),
                    serde_json::to_string_pretty(&c),
                )
            }
            other => {
                return Err(format!(
                    "--only {other}: the stages that run alone are `plans`, `react`, `invalid`, `success`, `variants`, `check` and `bound`"
                ));
            }
        };
        let md = format!(
            "# Calibration of the synthetic model: one stage (`pace eval calibrate --only {stage}`)\n\nOn top of the `{}` profile as it stands; {:.0} s of wall time.\n\n{section}",
            a.profile,
            started.elapsed().as_secs_f64(),
        );
        for (name, text) in [
            (format!("calibration-{stage}.md"), md.clone()),
            (
                format!("calibration-{stage}.json"),
                json.unwrap_or_default(),
            ),
        ] {
            let path = a.out.join(name);
            std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
        }
        println!("{md}");
        return Ok(ExitCode::SUCCESS);
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let o = CalibrateOptions {
        time_seeds: a.time_seeds,
        success_replicas: a.replicas,
        verify_replicas: a.verify_replicas,
        q_grid: (from, to, step),
        time_evals: a.time_evals,
        workers,
        start,
    };
    let c = calibrate(&o, |line| eprintln!("pace eval calibrate: {line}"))
        .map_err(|e| e.to_string())?;
    let md = report_md(&c);
    let write = |name: &str, text: &str| {
        let p = a.out.join(name);
        std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))
    };
    write("calibration.md", &md)?;
    write(
        "calibration.json",
        &serde_json::to_string_pretty(&c).unwrap_or_default(),
    )?;
    println!("{md}");
    Ok(ExitCode::SUCCESS)
}
