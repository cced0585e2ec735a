//! Episodes as a library: the options of `pace run` ([`EpisodeOptions`], with their
//! documented defaults) and [`run`], which loads the instance and the method, starts the
//! in-process synthetic reasoning server unless a server is named, and runs the episode.
//! `pace run`, the benchmarks and the end-to-end tests all go through here.

use crate::config::MethodConfig;
use crate::oracle::RobotouilleOracle;
use crate::run::{RunError, RunSpec, Summary, run_episode};
use clap::Args;
use pace_llm_bridge::synthetic::{ModelParams, Profile, SyntheticConfig, SyntheticServer};
use pace_llm_bridge::{Dialect, Endpoint, ServerConfig, Template};
use pace_sim::Problem;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

impl From<String> for EpisodeError {
    fn from(m: String) -> Self {
        EpisodeError::Options(m)
    }
}

impl From<&str> for EpisodeError {
    fn from(m: &str) -> Self {
        EpisodeError::Options(m.to_owned())
    }
}

/// Why an episode could not run.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// An option is wrong (unknown method, task, dialect or actuator, unreadable file).
    #[error("{0}")]
    Options(String),
    /// The run itself could not start or finish.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The Gantt chart could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Gantt {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// What one episode runs on: the options of `pace run` (and their documented defaults),
/// for programs that run episodes without the command line.
#[derive(Debug, Clone, Args)]
pub struct EpisodeOptions {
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
    /// Endpoint of the server (--server, or the synthetic one): completions (the bridge
    /// applies the chat template) or chat (/v1/chat/completions, the server's template
    /// and reasoning parser).
    #[arg(long, default_value = "completions")]
    pub endpoint: String,
    /// A server to ask when the one in use fails (repeatable, asked in order after the
    /// primary): `URL` (the dialect of --dialect, the endpoint of --endpoint) or
    /// `DIALECT=URL`, e.g. `llamacpp=http://127.0.0.1:8080` for a local llama-server
    /// behind a remote GPU server. The primary's health is probed every 5 s while a
    /// fallback serves; requests return to it when it answers.
    #[arg(long = "fallback-server", value_name = "[DIALECT=]URL")]
    pub fallback_servers: Vec<String>,
    /// How long a failing reasoning server (down, stalled, HTTP 5xx/429, broken stream)
    /// is retried, with a backoff of 0.1 s doubling to 5 s, before the episode ends with
    /// `server errors` (wall seconds; 0: after 3 failures in a row). Nothing is
    /// dispatched meanwhile: the running action finishes and the robot waits.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub server_outage: f64,
    /// Restarts of a stage thread (reasoning, watchdog) that panics mid-episode before
    /// the episode fails.
    #[arg(long, default_value_t = crate::run::STAGE_RESTART_LIMIT)]
    pub stage_restarts: u32,
    /// Fault drill: the reasoning thread panics at the start of its first N thoughts
    /// (exercises the stage restart).
    #[arg(long, default_value_t = 0, hide = true)]
    pub inject_reasoner_panics: u32,
    /// Write a JSONL trace (schema: executive/TRACE.md).
    #[arg(long)]
    pub trace: Option<std::path::PathBuf>,
    /// Write an SVG Gantt chart of the episode.
    #[arg(long)]
    pub gantt: Option<std::path::PathBuf>,
    /// Decode rate of the in-process synthetic model, tokens per nominal second.
    #[arg(long, default_value_t = 150.0)]
    pub synthetic_tokens_per_s: f64,
    /// Parameters of the in-process synthetic model: `demo` (a stronger simulated
    /// reasoner: the default episode usually reaches its goal) or `paper` (fitted to the
    /// paper's tables, as `pace eval` uses), or a TOML file of parameters on top of one
    /// (`base`, `name`, any model parameter). Success under any is a property of the
    /// simulation.
    #[arg(long, default_value = "demo")]
    pub profile: String,
    /// Real-time policy of the execution thread: off, warn or strict.
    #[arg(long, default_value = "off")]
    pub rt: String,
    /// Core of the execution thread and the watchdog (pinned unless --rt off).
    #[arg(long, default_value_t = crate::run::DEFAULT_EXEC_CORE)]
    pub exec_core: usize,
    /// Core of the reasoning thread (pinned unless --rt off).
    #[arg(long, default_value_t = crate::run::DEFAULT_REASON_CORE)]
    pub reason_core: usize,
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
    /// Seconds (wall) a lost external actuator may take to come back (e.g. restarted)
    /// before the episode ends; meanwhile nothing is dispatched, and it resumes only if
    /// the world the actuator reports matches the model. 0: a loss ends the episode at
    /// once (actuator fault).
    #[arg(long = "actuator-recovery", default_value_t = 0.0)]
    pub actuator_recovery_timeout: f64,
    /// Service prefix of this run's grant/progress/proposal/gap/step services (default:
    /// `pace/<pid>-<n>`); `pace monitor --prefix P` attaches to it.
    #[arg(long)]
    pub prefix: Option<String>,
    /// The clock: `real` (threads on iceoryx2, the wall clock) or `virtual` (the same
    /// cores in one thread on a virtual clock: deterministic, milliseconds per episode;
    /// the in-process synthetic model and the simulated actuator only).
    #[arg(long, default_value = "real")]
    pub clock: String,
    /// Print a progress line per step to stderr (not an option of `pace run`: on unless
    /// `--json`).
    #[arg(skip)]
    pub progress: bool,
}

impl Default for EpisodeOptions {
    /// The documented defaults of `pace run` (as if run with no options).
    fn default() -> Self {
        use clap::{Args as _, FromArgMatches as _};
        let cmd = EpisodeOptions::augment_args(clap::Command::new("run"));
        let m = cmd
            .try_get_matches_from(["run"])
            .expect("pace run parses with no arguments");
        EpisodeOptions::from_arg_matches(&m).expect("defaults are valid")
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
    let cfg = synthetic_config(seed, tokens_per_s, time_scale);
    let oracle = Arc::new(RobotouilleOracle::new(problem.clone()));
    let server = SyntheticServer::start(cfg, oracle).map_err(|e| e.to_string())?;
    let c = ServerConfig::new(server.url(), Dialect::Vllm);
    Ok((server, c))
}

/// The synthetic model of `pace run` under the `demo` profile: seeded by the instance
/// seed, decoding at `tokens_per_s` per nominal second, every duration scaled by
/// `time_scale`.
pub fn synthetic_config(seed: u64, tokens_per_s: f64, time_scale: f64) -> SyntheticConfig {
    ModelParams {
        tokens_per_s,
        ..Profile::Demo.params()
    }
    .config(seed, time_scale)
}

/// Starts the in-process synthetic server with `params` for `problem` (its planner is
/// the oracle), seeded with `seed`, every duration scaled by `time_scale`.
pub fn synthetic_server_with(
    problem: &Problem,
    params: &ModelParams,
    seed: u64,
    time_scale: f64,
) -> Result<(SyntheticServer, ServerConfig), String> {
    let oracle = Arc::new(RobotouilleOracle::new(problem.clone()));
    let server = SyntheticServer::start(params.config(seed, time_scale), oracle)
        .map_err(|e| e.to_string())?;
    let c = ServerConfig::new(server.url(), Dialect::Vllm);
    Ok((server, c))
}

/// The model parameters of `--profile` with `--synthetic-tokens-per-s`: a profile name,
/// or a TOML file (`*.toml`) of parameters on top of a named profile (see
/// [`profile_file`]).
pub fn model_params(profile: &str, tokens_per_s: f64) -> Result<ModelParams, String> {
    if profile.ends_with(".toml") {
        let text = std::fs::read_to_string(profile)
            .map_err(|e| format!("--profile {profile}: cannot read it: {e}"))?;
        return profile_file(profile, &text, tokens_per_s);
    }
    let base = named_profile(profile)?;
    let params = ModelParams {
        tokens_per_s,
        ..base.params()
    };
    params
        .validate()
        .map_err(|e| format!("--synthetic-tokens-per-s: {e}"))?;
    Ok(params)
}

fn named_profile(name: &str) -> Result<Profile, String> {
    Profile::parse(name).ok_or_else(|| {
        let names: Vec<&str> = Profile::ALL.iter().map(|p| p.name()).collect();
        format!(
            "unknown --profile {name} (one of {}, or a TOML file *.toml)",
            names.join(", ")
        )
    })
}

/// A profile file: `base = "paper"` (or `demo`; default `paper`), `name = "..."` (default:
/// the file's stem) and any [`ModelParams`] field, which replaces the base's value, e.g.
///
/// ```toml
/// base = "paper"
/// name = "paper-more-invalid"
/// invalid_share = 0.5
/// ```
///
/// `tokens_per_s` from the file wins over `tokens_per_s` (the CLI's). An unknown field,
/// a value of the wrong type or one out of its range is an error naming the file and the
/// field.
pub fn profile_file(path: &str, text: &str, tokens_per_s: f64) -> Result<ModelParams, String> {
    let err = |e: String| format!("--profile {path}: {e}");
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| err(e.to_string()))?;
    let base = match table.remove("base") {
        None => Profile::Paper,
        Some(toml::Value::String(b)) => named_profile(&b).map_err(|e| err(format!("base: {e}")))?,
        Some(v) => return Err(err(format!("base: expected a profile name, got {v}"))),
    };
    let name = match table.remove("name") {
        None => std::path::Path::new(path)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("custom")
            .to_string(),
        Some(toml::Value::String(n)) if !n.trim().is_empty() => n,
        Some(v) => return Err(err(format!("name: expected a non-empty string, got {v}"))),
    };
    if table.contains_key("profile") {
        return Err(err(
            "`profile` is not a parameter: name the profile with `name`".into(),
        ));
    }
    if let Some(p) = Profile::parse(&name) {
        return Err(err(format!(
            "name: `{p}` is a built-in profile's name; choose another so tables cannot mix them"
        )));
    }
    let start = ModelParams {
        tokens_per_s,
        profile: name,
        ..base.params()
    };
    let mut merged = toml::Table::try_from(&start).map_err(|e| err(e.to_string()))?;
    merged.extend(table);
    let params: ModelParams = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| err(e.to_string()))?;
    params.validate().map_err(err)?;
    Ok(params)
}

/// What [`check`] reads from the options, besides the instance.
struct Parsed {
    method: MethodConfig,
    virtual_clock: bool,
    endpoint: Endpoint,
    params: ModelParams,
    fallbacks: Vec<ServerConfig>,
}

/// Checks every option except the instance (task, seed or file) without starting
/// anything: what a long-running caller (`pace supervise`) checks once at start.
pub fn check(a: &EpisodeOptions) -> Result<(), EpisodeError> {
    parse(a).map(|_| ())
}

fn parse(a: &EpisodeOptions) -> Result<Parsed, EpisodeError> {
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        return Err("--time-scale must be > 0".into());
    }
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
    if !(a.actuator_recovery_timeout.is_finite() && a.actuator_recovery_timeout >= 0.0) {
        return Err("--actuator-recovery must be >= 0".into());
    }
    let virtual_clock = match a.clock.as_str() {
        "real" => false,
        "virtual" => true,
        other => return Err(format!("unknown --clock {other} (real or virtual)").into()),
    };
    if virtual_clock && (a.server.is_some() || a.actuator != "sim") {
        return Err("--clock virtual runs the in-process synthetic model and the simulated actuator only (no --server, --actuator sim)".into());
    }
    let endpoint = Endpoint::parse(&a.endpoint)
        .ok_or_else(|| format!("unknown --endpoint {} (completions or chat)", a.endpoint))?;
    if virtual_clock && endpoint != Endpoint::Completions {
        return Err("--clock virtual runs the model in process: no --endpoint".into());
    }
    let params = model_params(&a.profile, a.synthetic_tokens_per_s)?;
    if a.server.is_some() && Dialect::parse(&a.dialect).is_none() {
        return Err(format!("unknown dialect {}", a.dialect).into());
    }
    if !matches!(a.actuator.as_str(), "sim" | "iceoryx2") {
        return Err(format!("unknown --actuator {} (sim or iceoryx2)", a.actuator).into());
    }
    let _: pace_drivers::rt::RtPolicy = a.rt.parse().map_err(|e| format!("--rt {}: {e}", a.rt))?;
    if !(a.server_outage.is_finite() && a.server_outage >= 0.0) {
        return Err("--server-outage must be >= 0 seconds".into());
    }
    if virtual_clock && !a.fallback_servers.is_empty() {
        return Err("--clock virtual runs the model in process: no --fallback-server".into());
    }
    let fallbacks = a
        .fallback_servers
        .iter()
        .map(|f| fallback_server(f, &a.dialect, a.model.as_deref(), endpoint))
        .collect::<Result<Vec<_>, _>>()?;
    pace_drivers::rt::check_core(a.exec_core).map_err(|e| format!("--exec-core: {e}"))?;
    pace_drivers::rt::check_core(a.reason_core).map_err(|e| format!("--reason-core: {e}"))?;
    Ok(Parsed {
        method,
        virtual_clock,
        endpoint,
        params,
        fallbacks,
    })
}

/// A `--fallback-server` value: `URL` or `DIALECT=URL`. The `model` of --model goes with
/// a fallback of the primary's dialect only (another server serves another model).
fn fallback_server(
    spec: &str,
    primary_dialect: &str,
    model: Option<&str>,
    endpoint: Endpoint,
) -> Result<ServerConfig, EpisodeError> {
    let (dialect, url, same) = match spec.split_once('=') {
        Some((d, url)) if !d.contains('/') => (d, url, false),
        _ => (primary_dialect, spec, true),
    };
    let d = Dialect::parse(dialect).ok_or_else(|| {
        format!(
            "--fallback-server {spec}: unknown dialect {dialect} (vllm, llamacpp, sglang or openai)"
        )
    })?;
    if !(url.starts_with("http://") || url.starts_with("https://")) {
        return Err(format!(
            "--fallback-server {spec}: the URL must start with http:// or https://"
        )
        .into());
    }
    let mut c = ServerConfig::new(url, d);
    c.endpoint = endpoint;
    if same {
        c.model = model.map(str::to_owned);
    }
    Ok(c)
}

/// Loads the instance and method, starts the synthetic server unless `server` is given,
/// runs the episode and writes its Gantt chart if asked.
pub fn run(a: &EpisodeOptions) -> Result<Summary, EpisodeError> {
    run_with_stop(a, None)
}

/// [`run`], stopped early (the running action cancelled, as Ctrl-C does) when `stop` is
/// set.
pub fn run_with_stop(
    a: &EpisodeOptions,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Summary, EpisodeError> {
    let Parsed {
        method,
        virtual_clock,
        endpoint,
        params,
        fallbacks,
    } = parse(a)?;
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
    let (_server, mut server_cfg) = match &a.server {
        Some(url) => {
            let d = Dialect::parse(&a.dialect)
                .ok_or_else(|| format!("unknown dialect {}", a.dialect))?;
            let mut c = ServerConfig::new(url.clone(), d);
            c.model = a.model.clone();
            (None, c)
        }
        // Virtual time calls the model in process: no server to start.
        None if virtual_clock => (
            None,
            ServerConfig::new("http://virtual.invalid", Dialect::Vllm),
        ),
        None => {
            let (server, c) = synthetic_server_with(&problem, &params, a.seed, a.time_scale)?;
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
                recovery: Duration::from_secs_f64(a.actuator_recovery_timeout),
            }
        }
        other => return Err(format!("unknown --actuator {other} (sim or iceoryx2)").into()),
    };
    server_cfg.endpoint = endpoint;
    let spec = RunSpec {
        problem: Arc::new(problem),
        method,
        time_scale: a.time_scale,
        server: server_cfg,
        fallbacks,
        template: Template::ChatMl,
        progress: a.progress,
        trace: a.trace.clone(),
        actuator,
        rt: a.rt.parse().map_err(|e| format!("--rt {}: {e}", a.rt))?,
        prefix: a.prefix.clone(),
        stop,
        exec_hook: None,
        recorder_hook: None,
        period: crate::run::PERIOD,
        server_retry: crate::run::exec::ServerRetry {
            outage_limit: pace_drivers::time::Nanos::from_secs_f64(a.server_outage),
            ..crate::run::exec::ServerRetry::DEFAULT
        },
        exec_core: a.exec_core,
        reason_core: a.reason_core,
        stage_restart_limit: a.stage_restarts,
        inject_reasoner_panics: a.inject_reasoner_panics,
    };
    let s = if virtual_clock {
        let crate::run::ActuatorChoice::Simulated(faults) = spec.actuator.clone() else {
            return Err("--clock virtual drives the simulated actuator only".into());
        };
        let setup = crate::run::virtual_time::VirtualSetup {
            model: params.config(a.seed, a.time_scale),
            oracle: Arc::new(RobotouilleOracle::new((*spec.problem).clone())),
            faults,
        };
        crate::run::virtual_time::run_virtual(&spec, setup)?
    } else {
        run_episode(&spec)?
    };
    let mut s = s;
    if a.server.is_none() {
        s.model = Some(params);
    }
    if let Some(p) = &a.gantt {
        std::fs::write(p, crate::gantt::svg(&s)).map_err(|source| EpisodeError::Gantt {
            path: p.clone(),
            source,
        })?;
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_profile_file_overrides_its_base() {
        let p = profile_file(
            "dir/more-invalid.toml",
            "base = \"paper\"\ninvalid_share = 0.5\ndifficulty_sigma = 0.7\n",
            150.0,
        )
        .unwrap();
        let paper = Profile::Paper.params();
        assert_eq!(p.profile, "more-invalid");
        assert_eq!(p.invalid_share, 0.5);
        assert_eq!(p.difficulty_sigma, Some(0.7));
        assert_eq!(
            ModelParams {
                profile: "paper".into(),
                invalid_share: paper.invalid_share,
                difficulty_sigma: paper.difficulty_sigma,
                ..p.clone()
            },
            paper
        );
        let demo = profile_file("x.toml", "base = \"demo\"\nname = \"d2\"\n", 99.0).unwrap();
        assert_eq!(demo.profile, "d2");
        assert_eq!(demo.tokens_per_s, 99.0);
        assert_eq!(demo.p_ceil, Profile::Demo.params().p_ceil);
        let own_rate = profile_file("x.toml", "tokens_per_s = 40.0\n", 99.0).unwrap();
        assert_eq!(own_rate.tokens_per_s, 40.0);
        // The analysis rule of `--only bound`, as a file sets it.
        let ruled = profile_file(
            "x.toml",
            "thinking_rule = { rule = \"hardness-optimal\", mean_tokens = 360 }\n",
            150.0,
        )
        .unwrap();
        assert_eq!(
            ruled.thinking_rule,
            Some(pace_llm_bridge::synthetic::ThinkingRule::HardnessOptimal { mean_tokens: 360.0 })
        );
    }

    #[test]
    fn a_bad_profile_file_is_an_error_naming_the_file_and_field() {
        let bad = |text: &str| profile_file("m.toml", text, 150.0).unwrap_err();
        let e = bad("invalid_shares = 0.5\n");
        assert!(e.contains("m.toml") && e.contains("invalid_shares"), "{e}");
        let e = bad("p_ceil = \"high\"\n");
        assert!(e.contains("m.toml") && e.contains("p_ceil"), "{e}");
        let e = bad("p_ceil = 1.5\n");
        assert!(e.contains("p_ceil must lie in [0, 1]"), "{e}");
        let e = bad("base = \"gpt\"\n");
        assert!(e.contains("base") && e.contains("gpt"), "{e}");
        let e = bad("name = \"paper\"\n");
        assert!(e.contains("built-in"), "{e}");
        let e = bad("profile = \"x\"\n");
        assert!(e.contains("`name`"), "{e}");
        let e = bad("thinking_rule = { rule = \"clairvoyant\" }\n");
        assert!(e.contains("m.toml") && e.contains("clairvoyant"), "{e}");
        let e = bad("thinking_rule = { rule = \"uniform\", tokens = -1 }\n");
        assert!(e.contains("thinking_rule.tokens must be >= 0"), "{e}");
        let e = bad("p_ceil = \n");
        assert!(e.contains("m.toml"), "{e}");
        let e = model_params("/nonexistent/m.toml", 150.0).unwrap_err();
        assert!(e.contains("cannot read"), "{e}");
    }
}
