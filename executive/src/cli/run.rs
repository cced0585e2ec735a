//! `pace run`: one episode of the Interleaved Think-Act loop.

use crate::config::MethodConfig;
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
}

/// Runs `pace run`.
pub fn run(a: RunArgs) -> ExitCode {
    match run_inner(&a) {
        Ok(s) => {
            if a.json {
                println!("{}", serde_json::to_string(&s).unwrap_or_default());
            } else {
                print_table(&s);
            }
            if s.success {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("pace run: {e}");
            ExitCode::FAILURE
        }
    }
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
            let cfg = SyntheticConfig {
                seed: a.seed,
                tokens_per_s: a.synthetic_tokens_per_s / a.time_scale,
                ttft_base: Duration::from_secs_f64(0.06 * a.time_scale),
                ..SyntheticConfig::default()
            };
            let oracle = Arc::new(RobotouilleOracle::new(problem.clone()));
            let server = SyntheticServer::start(cfg, oracle).map_err(|e| e.to_string())?;
            let c = ServerConfig::new(server.url(), Dialect::Vllm);
            (Some(server), c)
        }
    };
    let (sink, writer) = match &a.trace {
        Some(p) => {
            let (s, w) = crate::trace::TraceWriter::start(p)
                .map_err(|e| format!("cannot create {}: {e}", p.display()))?;
            (Some(s), Some(w))
        }
        None => (None, None),
    };
    let spec = RunSpec {
        problem: Arc::new(problem),
        method,
        time_scale: a.time_scale,
        server: server_cfg,
        template: Template::ChatMl,
        progress: !a.json,
        trace: sink,
        faults: pace_drivers::timeline::FaultPlan::fail_steps(&a.fail_steps)
            .map_err(|_| "too many --fail-step".to_string())?,
        rt: a.rt.parse().map_err(|e| format!("--rt {}: {e}", a.rt))?,
    };
    let result = run_episode(&spec);
    if let (Some(t), Ok(s)) = (&spec.trace, &result) {
        let mut v = serde_json::to_value(s).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("records");
            o.insert("kind".into(), "summary".into());
        }
        t.emit(v, true);
    }
    drop(spec);
    if let Some(w) = writer {
        w.finish().map_err(|e| format!("trace: {e}"))?;
    }
    let s = result?;
    if let Some(p) = &a.gantt {
        std::fs::write(p, crate::gantt::svg(&s))
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    Ok(s)
}

fn print_table(s: &Summary) {
    println!();
    println!("instance            {}", s.instance);
    println!("method              {}", s.method);
    println!(
        "result              {} ({}, {} steps)",
        if s.success { "success" } else { "failure" },
        s.end,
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
    println!("cuts                {}", s.cuts);
    println!("invalid proposals   {}", s.invalid);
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
