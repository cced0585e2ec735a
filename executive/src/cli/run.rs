//! `pace run`: one episode of the Interleaved Think-Act loop.

use crate::config::MethodConfig;
use crate::events::EndReason;
use crate::oracle::RobotouilleOracle;
use crate::run::{RunSpec, Summary, run_episode};
use clap::Args;
use pace_llm_bridge::synthetic::{SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Dialect, ServerConfig, Template};
use pace_sim::Problem;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// Run one episode (defaults: synthetic server and simulated actuator in-process).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Robotouille task.
    #[arg(long, default_value = "synchronous/0_cheese_sandwich")]
    pub task: String,
    /// Instance seed.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Environment JSON file of an instance (instead of --task/--seed).
    #[arg(long)]
    pub instance: Option<std::path::PathBuf>,
    /// Method preset (see executive/METHODS.md).
    #[arg(long, default_value = "pace")]
    pub method: String,
    /// TOML method file (overrides --method).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Wall seconds per nominal second (durations and token rates scale together).
    #[arg(long, default_value_t = 0.05)]
    pub time_scale: f64,
    /// Base URL of a real server (default: the synthetic server in-process).
    #[arg(long)]
    pub server: Option<String>,
    /// Dialect of --server: vllm, llamacpp, sglang or openai.
    #[arg(long, default_value = "openai")]
    pub dialect: String,
    /// `model` field for --server.
    #[arg(long)]
    pub model: Option<String>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write a JSONL trace (schema: executive/TRACE.md).
    #[arg(long)]
    pub trace: Option<std::path::PathBuf>,
    /// Write an SVG Gantt chart of the episode.
    #[arg(long)]
    pub gantt: Option<std::path::PathBuf>,
    /// Decode rate of the in-process synthetic model, tokens per nominal second.
    #[arg(long, default_value_t = 150.0)]
    pub synthetic_tokens_per_s: f64,
    /// Real-time policy of the execution thread: off, warn or strict.
    #[arg(long, default_value = "off")]
    pub rt: String,
    /// Make the simulated actuator fail this step (repeatable; fault injection).
    #[arg(long = "fail-step")]
    pub fail_steps: Vec<u32>,
    /// The actuator: `sim` (in-process simulated) or `iceoryx2` (an external process such
    /// as `pace actuator`, found by --actuator-prefix).
    #[arg(long, default_value = "sim")]
    pub actuator: String,
    /// Service prefix of the external actuator (with --actuator iceoryx2).
    #[arg(long, default_value = "pace/actuator")]
    pub actuator_prefix: String,
    /// Seconds to wait for the external actuator at start.
    #[arg(long, default_value_t = 5.0)]
    pub actuator_timeout: f64,
    /// Service prefix of this run's grant/progress/proposal/gap/step services (default:
    /// `pace/<pid>-<n>`); `pace monitor --prefix P` attaches to it.
    #[arg(long)]
    pub prefix: Option<String>,
}

impl Default for RunArgs {
    /// The documented defaults of `pace run` (as if run with no options).
    fn default() -> Self {
        use clap::{Args as _, FromArgMatches as _};
        let cmd = RunArgs::augment_args(clap::Command::new("run"));
        let m = cmd
            .try_get_matches_from(["run"])
            .expect("pace run parses with no arguments");
        RunArgs::from_arg_matches(&m).expect("defaults are valid")
    }
}

/// Exit code of an episode stopped by Ctrl-C (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;
/// Exit code of an episode that ran but did not reach the goal.
pub const EXIT_FAILED_EPISODE: u8 = 2;

/// Runs `pace run`.
pub fn run(a: RunArgs) -> ExitCode {
    match run_inner(&a) {
        Ok(s) => {
            if a.json {
                println!("{}", serde_json::to_string(&s).unwrap_or_default());
            } else {
                print_table(&s);
            }
            match (s.success, s.end) {
                (true, _) => ExitCode::SUCCESS,
                (false, EndReason::Interrupted) => ExitCode::from(EXIT_INTERRUPTED),
                (false, _) => ExitCode::from(EXIT_FAILED_EPISODE),
            }
        }
        Err(e) => {
            eprintln!("pace run: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Starts the in-process synthetic reasoning server for `problem` (its planner is the
/// oracle) at `tokens_per_s` per nominal second, with every duration scaled by
/// `time_scale`; returns it (keep it alive for the run) and the session config for it.
pub fn synthetic_server(
    problem: &Problem,
    seed: u64,
    tokens_per_s: f64,
    time_scale: f64,
) -> Result<(SyntheticServer, ServerConfig), String> {
    let cfg = SyntheticConfig {
        seed,
        tokens_per_s: tokens_per_s / time_scale,
        ttft_base: Duration::from_secs_f64(0.06 * time_scale),
        // Prefill scales with time like decoding does.
        prefill_tokens_per_s: SyntheticConfig::default().prefill_tokens_per_s / time_scale,
        ..SyntheticConfig::default()
    };
    let oracle = Arc::new(RobotouilleOracle::new(problem.clone()));
    let server = SyntheticServer::start(cfg, oracle).map_err(|e| e.to_string())?;
    let c = ServerConfig::new(server.url(), Dialect::Vllm);
    Ok((server, c))
}

/// Loads the instance and method, starts the synthetic server unless `--server` is
/// given, and runs the episode.
pub fn run_inner(a: &RunArgs) -> Result<Summary, String> {
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        return Err("--time-scale must be > 0".into());
    }
    let problem = match &a.instance {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            Problem::from_env_json(
                pace_sim::robotouille_domain(),
                &path.display().to_string(),
                &text,
            )
            .map_err(|e| e.to_string())?
        }
        None => Problem::load_instance(&a.task, Some(a.seed)).map_err(|e| e.to_string())?,
    };
    let method = match &a.config {
        Some(p) => MethodConfig::load(p)?,
        None => MethodConfig::preset(&a.method).ok_or_else(|| {
            format!(
                "unknown method {} (one of {})",
                a.method,
                crate::config::PRESETS.join(", ")
            )
        })?,
    };
    let (_server, server_cfg) = match &a.server {
        Some(url) => {
            let d = Dialect::parse(&a.dialect)
                .ok_or_else(|| format!("unknown dialect {}", a.dialect))?;
            let mut c = ServerConfig::new(url.clone(), d);
            c.model = a.model.clone();
            (None, c)
        }
        None => {
            let (server, c) =
                synthetic_server(&problem, a.seed, a.synthetic_tokens_per_s, a.time_scale)?;
            (Some(server), c)
        }
    };
    let actuator = match a.actuator.as_str() {
        "sim" => crate::run::ActuatorChoice::Simulated(
            pace_drivers::timeline::FaultPlan::fail_steps(&a.fail_steps)
                .map_err(|_| "too many --fail-step".to_string())?,
        ),
        "iceoryx2" => {
            if !a.fail_steps.is_empty() {
                return Err("--fail-step applies to --actuator sim only (give the external actuator its own faults)".into());
            }
            if !(a.actuator_timeout.is_finite() && a.actuator_timeout >= 0.0) {
                return Err("--actuator-timeout must be >= 0".into());
            }
            crate::run::ActuatorChoice::External {
                prefix: a.actuator_prefix.clone(),
                connect_timeout: Duration::from_secs_f64(a.actuator_timeout),
            }
        }
        other => return Err(format!("unknown --actuator {other} (sim or iceoryx2)")),
    };
    let spec = RunSpec {
        problem: Arc::new(problem),
        method,
        time_scale: a.time_scale,
        server: server_cfg,
        template: Template::ChatMl,
        progress: !a.json,
        trace: a.trace.clone(),
        actuator,
        rt: a.rt.parse().map_err(|e| format!("--rt {}: {e}", a.rt))?,
        prefix: a.prefix.clone(),
        stop: None,
        exec_hook: None,
        period: crate::run::PERIOD,
    };
    let s = run_episode(&spec).map_err(|e| e.to_string())?;
    if let Some(p) = &a.gantt {
        std::fs::write(p, crate::gantt::svg(&s))
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    Ok(s)
}

fn print_table(s: &Summary) {
    println!();
    println!("services            {}", s.prefix);
    println!("instance            {}", s.instance);
    println!("method              {}", s.method);
    println!(
        "result              {} ({}{}, {} steps)",
        if s.success { "success" } else { "failure" },
        s.end,
        s.end_detail
            .as_deref()
            .map(|d| format!(": {d}"))
            .unwrap_or_default(),
        s.steps
    );
    println!("think               {:.2} s", s.think_s);
    println!("exec                {:.2} s", s.exec_s);
    println!(
        "gaps                {:.2} s ({} gap misses)",
        s.gap_s, s.gap_misses
    );
    println!("pipeline measured   {:.2} s", s.pipeline_measured_s);
    println!("pipeline analytic   {:.2} s", s.pipeline_model_s);
    println!("serial model        {:.2} s", s.serial_model_s);
    println!("hiding rate         {:.1} %", 100.0 * s.hiding_rate);
    println!(
        "cuts                {} ({} by the watchdog at the deadline, {} superseded)",
        s.cuts, s.deadline_cuts, s.superseded_cuts
    );
    if s.deadline_cuts > 0 {
        println!(
            "cut latency         deadline to stream closed p50 {:.0} us, p99 {:.0} us (deadline to cut() p50 {:.0} us, p99 {:.0} us)",
            s.cut_total_us.p50, s.cut_total_us.p99, s.cut_lateness_us.p50, s.cut_lateness_us.p99
        );
    }
    if s.handover_us.count > 0 {
        println!(
            "hand-over latency   p50 {:.0} us, p99 {:.0} us over {} ready hand-overs",
            s.handover_us.p50, s.handover_us.p99, s.handover_us.count
        );
    }
    println!("invalid proposals   {}", s.invalid);
    println!(
        "actuator end        p50 {:.0} us, p99 {:.0} us after the expected end ({} late by more than a cycle)",
        s.end_lateness_us.p50, s.end_lateness_us.p99, s.actuator_late_ends
    );
    println!("mispredictions      {}", s.mispredictions);
    println!(
        "wake-up latency     p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        s.jitter_us.p50, s.jitter_us.p99, s.jitter_us.max
    );
    println!(
        "time scale          {} (times in nominal seconds)",
        s.time_scale
    );
}
