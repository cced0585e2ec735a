//! The Interleaved Think-Act loop behind `pace run`.
//!
//! Threads (DESIGN.md section 3), each with its own iceoryx2 node on the run's services
//! ([`bus`]):
//! - **execution** ([`exec`], on `RunSpec::exec_core`, default 0, the real-time policy
//!   applied): the drivers' [`CycleEngine`](pace_drivers::cycle::CycleEngine) at 1 kHz
//!   drives the actuator (in-process simulated, or an external process over iceoryx2),
//!   checks speculation at hand-over, dispatches validated proposals and publishes budget
//!   grants. No allocation after start-up; never waits for another thread.
//! - **reasoning** ([`reasoner`], on `RunSpec::reason_core`, default 1): the bridge
//!   session; grant in, proposal out.
//! - **watchdog** ([`watchdog`], on the execution core, one `SCHED_FIFO` priority below
//!   execution): deadline cuts, superseded-thought cuts, gap misses.
//! - **recorder** ([`recorder`]): the JSONL trace and the progress lines.
//! - the calling thread supervises: it turns Ctrl-C (SIGINT/SIGTERM, caught by iceoryx2)
//!   into a stop request, joins everything and builds the [`Summary`].

pub mod bus;
pub mod exec;
pub mod failover;
pub mod reasoner;
pub mod recorder;
pub mod report;
pub mod virtual_time;
pub mod watchdog;

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{RecvTimeoutError, Sender, bounded};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::ipc::{ClientConfig, Iceoryx2Actuator};
use pace_drivers::rt::{RtConfig, RtPolicy};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos, TimeScale};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::SimWorld;
use pace_llm_bridge::{ServerConfig, Template};
use pace_sim::Problem;
use serde::Serialize;

use crate::config::MethodConfig;
use crate::events::{EndReason, JobId, ThinkPlan};
use exec::{ExecConfig, ExecOutcome};
pub use report::StepRecord;
use report::TimeBase;

/// Which actuator the execution thread drives.
#[derive(Debug, Clone)]
pub enum ActuatorChoice {
    /// The in-process simulated actuator (pace-sim world), with fault injection.
    Simulated(pace_drivers::timeline::FaultPlan),
    /// An external actuator process (`pace actuator`, a robot driver) on the iceoryx2
    /// actuator services under this prefix.
    External {
        /// The actuator's service prefix.
        prefix: String,
        /// How long to wait for it at start.
        connect_timeout: Duration,
        /// How long a lost actuator may take to come back before the episode ends
        /// (`ExecConfig::actuator_recovery`; zero: a loss ends it at once).
        recovery: Duration,
    },
}

/// What one run needs.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The problem.
    pub problem: Arc<Problem>,
    /// The method.
    pub method: MethodConfig,
    /// Wall seconds per nominal second.
    pub time_scale: f64,
    /// The reasoning server (the primary).
    pub server: ServerConfig,
    /// Servers asked, in order, when the one in use fails (`run/failover.rs`).
    pub fallbacks: Vec<ServerConfig>,
    /// Chat template.
    pub template: Template,
    /// Print a progress line per step to stderr.
    pub progress: bool,
    /// JSONL trace file, if any (flushed after every step).
    pub trace: Option<PathBuf>,
    /// The actuator.
    pub actuator: ActuatorChoice,
    /// Real-time policy of the execution thread (pinning of the reasoning thread too).
    pub rt: RtPolicy,
    /// Service prefix of the run (default: a fresh `pace/<pid>-<n>`).
    pub prefix: Option<String>,
    /// Set to stop the episode early (as Ctrl-C does); the running action is cancelled.
    pub stop: Option<Arc<AtomicBool>>,
    /// Called on the execution thread around its cycles (instrumentation).
    pub exec_hook: Option<exec::ExecHook>,
    /// Called by the recorder before it writes each record (instrumentation, e.g. a test
    /// that stalls the reader to check that overflow is counted).
    pub recorder_hook: Option<fn(&recorder::Record)>,
    /// The execution thread's cycle period (default [`PERIOD`], at least [`MIN_PERIOD`]).
    pub period: Nanos,
    /// How a failing server is retried ([`exec::ServerRetry::DEFAULT`]).
    pub server_retry: exec::ServerRetry,
    /// The core of the execution thread and the watchdog (pinned unless `rt` is off).
    pub exec_core: usize,
    /// The core of the reasoning thread (pinned unless `rt` is off).
    pub reason_core: usize,
    /// How many times a stage thread (reasoning, watchdog) that dies mid-episode is
    /// restarted before the episode fails ([`RunError::StageFailed`]); default
    /// [`STAGE_RESTART_LIMIT`].
    pub stage_restart_limit: u32,
    /// Fault injection, for tests and drills: the reasoning thread panics at the start
    /// of each of its first N thoughts (counted across its restarts). 0: never.
    pub inject_reasoner_panics: u32,
}

/// [`RunSpec::stage_restart_limit`]'s default: restarts of the stage threads per episode.
pub const STAGE_RESTART_LIMIT: u32 = 3;

impl RunSpec {
    /// A run of `method` on `problem` against `server`, simulated actuator, no trace.
    pub fn new(problem: Arc<Problem>, method: MethodConfig, server: ServerConfig) -> Self {
        RunSpec {
            problem,
            method,
            time_scale: 0.05,
            server,
            fallbacks: Vec::new(),
            template: Template::ChatMl,
            progress: false,
            trace: None,
            actuator: ActuatorChoice::Simulated(Default::default()),
            rt: RtPolicy::Off,
            prefix: None,
            stop: None,
            exec_hook: None,
            recorder_hook: None,
            period: PERIOD,
            server_retry: exec::ServerRetry::DEFAULT,
            exec_core: DEFAULT_EXEC_CORE,
            reason_core: DEFAULT_REASON_CORE,
            stage_restart_limit: STAGE_RESTART_LIMIT,
            inject_reasoner_panics: 0,
        }
    }
}

/// The episode summary (`pace run --json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Goal reached.
    pub success: bool,
    /// Steps executed.
    pub steps: u32,
    /// Total thinking, nominal s.
    pub think_s: f64,
    /// Total execution, nominal s.
    pub exec_s: f64,
    /// Total actuator idle time after the first dispatch, nominal s.
    pub gap_s: f64,
    /// Measured episode time (wall / time_scale), nominal s.
    pub pipeline_measured_s: f64,
    /// The paper's analytic pipeline time from the same think and exec times.
    pub pipeline_model_s: f64,
    /// Serial-model time: sum of think + exec.
    pub serial_model_s: f64,
    /// Hidden thinking / total thinking.
    pub hiding_rate: f64,
    /// Cut thoughts.
    pub cuts: u32,
    /// Steps that started after a gap.
    pub gap_misses: u32,
    /// Mispredictions.
    pub mispredictions: u32,
    /// Rejected (invalid) proposals, and an open-loop plan's action that was not valid.
    pub invalid: u32,
    /// Execution-loop wake-up latency percentiles, microseconds.
    pub jitter_us: Jitter,
    /// Hand-over latency (action end to next dispatch, proposal ready), microseconds.
    pub handover_us: Jitter,
    /// Watchdog: deadline to `cut()` called, microseconds.
    pub cut_lateness_us: Jitter,
    /// Watchdog: deadline to stream closed, microseconds.
    pub cut_total_us: Jitter,
    /// Deadline cuts by the watchdog.
    pub deadline_cuts: u64,
    /// Cuts of superseded thoughts.
    pub superseded_cuts: u64,
    /// Server errors (retried after a backoff; the episode ends after 3 in a row that
    /// also outlast `RunSpec::server_retry`'s outage limit).
    pub server_errors: u32,
    /// Changes of reasoning server: to a fallback after a failure, or back to the
    /// primary (`RunSpec::fallbacks`).
    pub server_switches: u32,
    /// Stage threads (reasoning, watchdog) that panicked mid-episode and were restarted
    /// (`RunSpec::stage_restart_limit`).
    pub stage_restarts: u32,
    /// Execution cycles that overran their period.
    pub cycle_overruns: u64,
    /// Actions that ended more than one execution period after their expected end
    /// (actuator deadline misses).
    pub actuator_late_ends: u32,
    /// How late actions ended (actual minus expected end), microseconds.
    pub end_lateness_us: Jitter,
    /// The histograms behind the wake-up, end-lateness and cut-lateness percentiles,
    /// sparse, so a soak pools the samples of many episodes (not their percentiles).
    pub histograms: Histograms,
    /// Trace samples lost to overflow (0 expected).
    pub trace_lost: u64,
    /// Bus messages dropped because they did not decode (0 expected: another bus
    /// version or an unknown code).
    pub decode_errors: u64,
    /// Why the running action could not be cancelled at the end, if it could not.
    pub cancel_error: Option<String>,
    /// The run's iceoryx2 service prefix.
    pub prefix: String,
    /// Time scale.
    pub time_scale: f64,
    /// Method name.
    pub method: String,
    /// Instance.
    pub instance: String,
    /// Why the episode ended.
    pub end: EndReason,
    /// What went wrong, for the ends that are faults (server errors, actuator, world),
    /// and the action text of a `plan invalid` end.
    pub end_detail: Option<String>,
    /// The synthetic model's parameters and profile, when it was the reasoner (set by
    /// [`crate::episode::run`] and `pace eval`; `None` for a real server).
    pub model: Option<pace_llm_bridge::synthetic::ModelParams>,
    /// The cores the threads were given and the ones they ran on.
    pub cores: Cores,
    /// Per-step records.
    pub records: Vec<StepRecord>,
}

/// The cores of an episode's threads: as configured, and where each thread ran when it
/// ended (`sched_getcpu`; `None` on the virtual clock or when the call failed). A pinned
/// thread reports its core; with `rt` off the threads float.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Cores {
    /// `RunSpec::exec_core`.
    pub exec_core: usize,
    /// `RunSpec::reason_core`.
    pub reason_core: usize,
    /// The execution thread's core after its last cycle.
    pub exec_ran_on: Option<usize>,
    /// The watchdog's core when it ended.
    pub watchdog_ran_on: Option<usize>,
    /// The reasoning thread's core when it ended.
    pub reason_ran_on: Option<usize>,
}

/// Latency percentiles in microseconds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Jitter {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Jitter {
    fn of(h: &LatencyHistogram) -> Self {
        let s = h.summary();
        Jitter {
            count: s.count,
            p50: s.p50.as_micros_f64(),
            p99: s.p99.as_micros_f64(),
            max: s.max.as_micros_f64(),
        }
    }
}

/// The raw histograms of one episode ([`Summary::histograms`]).
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize, PartialEq)]
pub struct Histograms {
    /// Execution-thread wake-up latency (every cycle); empty on the virtual clock.
    pub wake_up: HistogramDump,
    /// Action end lateness (actual minus expected end), one sample per ended action.
    pub end_lateness: HistogramDump,
    /// Watchdog: deadline to `cut()` called, one sample per deadline cut.
    pub cut_lateness: HistogramDump,
    /// Hand-over: an action's end to the next dispatch with the proposal ready, one
    /// sample per such step (absent in traces written before it was added).
    #[serde(default)]
    pub handover: HistogramDump,
}

/// A [`LatencyHistogram`] as its nonzero buckets plus its exact count, sum and extremes
/// (nanoseconds): a few hundred bytes for an episode's 1 kHz wake-ups, where the whole
/// histogram is 3,701 buckets.
#[derive(Debug, Clone, Default, Serialize, serde::Deserialize, PartialEq, Eq)]
pub struct HistogramDump {
    /// Samples.
    pub count: u64,
    /// Sum of the samples, ns (saturating; u64 holds 584 years of latency).
    pub sum_ns: u64,
    /// Smallest sample, ns (0 when empty).
    pub min_ns: u64,
    /// Largest sample, ns (0 when empty).
    pub max_ns: u64,
    /// (bucket index, count) of every nonzero bucket, in index order
    /// (`pace_drivers::histogram`'s log-linear buckets).
    pub buckets: Vec<(u32, u64)>,
}

impl HistogramDump {
    /// The dump of `h`.
    pub fn of(h: &LatencyHistogram) -> Self {
        HistogramDump {
            count: h.count(),
            sum_ns: u64::try_from(h.sum()).unwrap_or(u64::MAX),
            min_ns: h.min().0,
            max_ns: h.max().0,
            buckets: h.nonzero_buckets().map(|(i, c)| (i as u32, c)).collect(),
        }
    }

    /// The histogram back, or why this dump is not one.
    pub fn histogram(
        &self,
    ) -> Result<LatencyHistogram, pace_drivers::histogram::HistogramPartsError> {
        let h = LatencyHistogram::from_parts(
            self.buckets.iter().map(|&(i, c)| (i as usize, c)),
            u128::from(self.sum_ns),
            Nanos(self.min_ns),
            Nanos(self.max_ns),
        )?;
        if h.count() != self.count {
            return Err(pace_drivers::histogram::HistogramPartsError::Inconsistent(
                "count is not the sum of the bucket counts",
            ));
        }
        Ok(h)
    }
}

/// The execution thread's cycle period (1 kHz).
pub const PERIOD: Nanos = Nanos::from_millis(1);
/// The shortest cycle period the engine keeps on these machines (the kernel's timer
/// slack and wake-up latency are tens of microseconds).
pub const MIN_PERIOD: Nanos = Nanos::from_micros(100);

/// The execution thread's (and the watchdog's) core unless configured.
pub const DEFAULT_EXEC_CORE: usize = 0;
/// The reasoning thread's core unless configured.
pub const DEFAULT_REASON_CORE: usize = 1;

/// `SCHED_FIFO` priority of the execution thread (the watchdog runs one below it).
pub const EXEC_FIFO_PRIORITY: i32 = 80;
/// `SCHED_FIFO` priority of the watchdog.
pub const WATCHDOG_FIFO_PRIORITY: i32 = 79;

/// A wait between two thinking tokens longer than this (nominal s) is a server stall:
/// about 40 tokens' time at the paper's 150 tokens/s.
pub const STALL_LIMIT_S: f64 = 0.25;

/// Deadline to stream closed longer than this (wall) is a late cut (a `cut_latency` gap).
pub const CUT_LATENCY_LIMIT: Nanos = Nanos::from_millis(1);

/// Consecutive server errors after which the episode ends (each is retried with a fresh
/// request before).
pub const MAX_SERVER_ERRORS: u32 = 3;

/// An episode's wall-time limit is this many nominal seconds (10 h: far beyond any
/// Robotouille episode) ...
pub const EPISODE_TIME_LIMIT_S: f64 = 36_000.0;
/// ... plus this much wall time, for start-up and slow servers at small time scales.
pub const EPISODE_TIME_SLACK: Duration = Duration::from_secs(120);

/// The step limit of a problem without one (an environment file with no task).
pub const DEFAULT_STEP_LIMIT: u32 = 100;

/// Robotouille's step limit is 1.5 x the task's optimal steps; a method's
/// `step_limit_factor` scales the optimal steps instead.
const ROBOTOUILLE_LIMIT_FACTOR: f64 = 1.5;

/// How long the supervisor waits for a thread to stop after the episode ended.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(30);

/// How long the recorder may take to write the episode's last records.
const RECORDER_DRAIN: Duration = Duration::from_secs(2);

/// Why an episode could not run (or could not be reported). An episode that ran and
/// ended badly is a [`Summary`] with its [`EndReason`], not an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The spec cannot run.
    #[error("{field}: {reason}")]
    BadSpec {
        /// The field at fault.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// The run's iceoryx2 services could not be set up.
    #[error("iceoryx2: {0}")]
    Bus(#[from] bus::BusError),
    /// The trace file could not be created or written.
    #[error("trace {path}: {source}")]
    Trace {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The reasoning session could not be created.
    #[error("reasoning session: {0}")]
    Session(String),
    /// The external actuator could not be reached.
    #[error("external actuator: {0}")]
    Actuator(String),
    /// The real-time policy is strict and could not be applied.
    #[error("real-time policy (strict) of the {stage} thread: {reason}")]
    RealTime {
        /// The thread.
        stage: &'static str,
        /// What failed.
        reason: String,
    },
    /// A thread could not be spawned.
    #[error("cannot spawn the {stage} thread: {source}")]
    Spawn {
        /// The thread.
        stage: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// A thread ended before it was ready.
    #[error("the {0} thread ended at start")]
    EndedAtStart(&'static str),
    /// A thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// A stage thread died mid-episode once more after its restarts ran out; the
    /// episode was stopped (the running action cancelled).
    #[error(
        "the {stage} thread died mid-episode after {restarts} restart(s), the limit: the episode was stopped"
    )]
    StageFailed {
        /// The stage.
        stage: &'static str,
        /// Restarts made before.
        restarts: u32,
    },
    /// A thread did not stop after the episode ended (left to the process's exit).
    #[error("the {stage} thread did not stop within {} s of the episode's end", .waited.as_secs())]
    NotStopping {
        /// The thread.
        stage: &'static str,
        /// How long the supervisor waited.
        waited: Duration,
    },
}

/// A stage thread's start-up report: what it hands the supervisor once ready.
struct Ready<R>(Sender<Result<R, RunError>>);

impl<R> Ready<R> {
    fn ok(&self, r: R) {
        let _ = self.0.send(Ok(r));
    }
    fn fail(&self, e: RunError) {
        let _ = self.0.send(Err(e));
    }
}

/// Spawns stage thread `name` running `body`, and waits until the body reports ready
/// (with a value, e.g. the reasoning session's cutter) or failed.
fn spawn_stage<T, R, F>(name: &'static str, body: F) -> Result<(JoinHandle<T>, R), RunError>
where
    T: Send + 'static,
    R: Send + 'static,
    F: FnOnce(Ready<R>) -> T + Send + 'static,
{
    let (tx, rx) = bounded(1);
    let handle = std::thread::Builder::new()
        .name(format!("pace-{name}"))
        .spawn(move || body(Ready(tx)))
        .map_err(|source| RunError::Spawn {
            stage: name,
            source,
        })?;
    match rx.recv() {
        Ok(Ok(r)) => Ok((handle, r)),
        Ok(Err(e)) => {
            let _ = handle.join();
            Err(e)
        }
        Err(_) => Err(match handle.join() {
            Err(_) => RunError::Panicked(name),
            Ok(_) => RunError::EndedAtStart(name),
        }),
    }
}

fn join<T>(h: JoinHandle<T>, stage: &'static str) -> Result<T, RunError> {
    h.join().map_err(|_| RunError::Panicked(stage))
}

/// Joins `h` if it stops within [`STOP_TIMEOUT`]; a thread that does not is reported
/// (and left to the process's exit) instead of hanging the caller.
fn join_within<T>(h: JoinHandle<T>, stage: &'static str) -> Result<T, RunError> {
    let until = std::time::Instant::now() + STOP_TIMEOUT;
    while !h.is_finished() {
        if std::time::Instant::now() > until {
            return Err(RunError::NotStopping {
                stage,
                waited: STOP_TIMEOUT,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    join(h, stage)
}

/// A stage thread the episode's supervision loop watches.
enum Stage<T> {
    /// Running.
    Running(JoinHandle<T>),
    /// Returned (on the episode's stop), with its result.
    Ended(T),
    /// Panicked; to be restarted or given up on.
    Dead,
}

impl<T> Stage<T> {
    /// Notes a thread that ended: `true` if it panicked (the stage is [`Stage::Dead`]).
    fn died(&mut self) -> bool {
        if !matches!(self, Stage::Running(h) if h.is_finished()) {
            return false;
        }
        let Stage::Running(h) = std::mem::replace(self, Stage::Dead) else {
            return false;
        };
        match h.join() {
            Ok(t) => {
                *self = Stage::Ended(t);
                false
            }
            Err(_) => true,
        }
    }

    /// Whether the thread has ended, or does within `wait`.
    fn ends_within(&self, wait: Duration) -> bool {
        let Stage::Running(h) = self else {
            return true;
        };
        let until = std::time::Instant::now() + wait;
        while !h.is_finished() {
            if std::time::Instant::now() > until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        true
    }

    fn finish(self, stage: &'static str) -> Result<T, RunError> {
        match self {
            Stage::Running(h) => join_within(h, stage),
            Stage::Ended(t) => Ok(t),
            Stage::Dead => Err(RunError::Panicked(stage)),
        }
    }
}

type WatchdogOut = Option<(
    Result<watchdog::WatchdogStats, bus::BusError>,
    Option<usize>,
)>;
type ReasoningOut = (Result<reasoner::ReasonStats, RunError>, Option<usize>);

/// The stage threads an episode restarts when they die.
struct Stages {
    reasoning: Stage<ReasoningOut>,
    watchdog: Stage<WatchdogOut>,
    restarts: u32,
    failure: Option<RunError>,
}

impl Stages {
    /// Restarts a stage that panicked: the reasoning thread with a session that takes
    /// over the watchdog's cutter (and the outstanding plan handed over again), the
    /// watchdog with the same cutter. Past the restart limit, the error.
    fn keep_alive(
        &mut self,
        spec: &RunSpec,
        prefix: &str,
        cutter: &pace_llm_bridge::Cutter,
        panics: &Arc<AtomicU32>,
        replan: &AtomicBool,
    ) -> Result<(), RunError> {
        if self.reasoning.died() {
            self.count("reasoning", spec.stage_restart_limit)?;
            let (h, _) = start_reasoning(spec, prefix, Some(cutter.clone()), panics.clone())?;
            self.reasoning = Stage::Running(h);
            replan.store(true, Ordering::Relaxed);
        }
        if self.watchdog.died() {
            self.count("watchdog", spec.stage_restart_limit)?;
            self.watchdog = Stage::Running(start_watchdog(spec, prefix, cutter.clone())?);
        }
        Ok(())
    }

    fn count(&mut self, stage: &'static str, limit: u32) -> Result<(), RunError> {
        if self.restarts >= limit {
            return Err(RunError::StageFailed {
                stage,
                restarts: self.restarts,
            });
        }
        self.restarts += 1;
        tracing::warn!(
            "the {stage} thread panicked mid-episode: restarted ({} of {limit} restarts)",
            self.restarts
        );
        Ok(())
    }
}

impl RunSpec {
    /// Checks what would otherwise fail late or silently, naming the field.
    pub fn validate(&self) -> Result<(), RunError> {
        let bad = |field, reason: String| Err(RunError::BadSpec { field, reason });
        if !(self.time_scale.is_finite() && self.time_scale > 0.0) {
            return bad(
                "time_scale",
                format!("must be > 0, not {}", self.time_scale),
            );
        }
        let f = self.method.step_limit_factor;
        if !(f.is_finite() && f > 0.0) {
            return bad("method.step_limit_factor", format!("must be > 0, not {f}"));
        }
        if self.step_limit() == 0 {
            return bad("method.step_limit_factor", "gives a step limit of 0".into());
        }
        if let Err(e) = self.method.budget.validate() {
            return bad("method.budget", e.to_string());
        }
        if self.method.max_tries_per_step == 0 || self.method.max_exhausted == 0 {
            return bad(
                "method.max_tries_per_step / max_exhausted",
                "must be >= 1".into(),
            );
        }
        // Before anything starts: a core that does not exist would otherwise only show
        // as a degraded (warn) or refused (strict) pin inside a started thread.
        if let Err(e) = pace_drivers::rt::check_core(self.exec_core) {
            return bad("exec_core", e.to_string());
        }
        if let Err(e) = pace_drivers::rt::check_core(self.reason_core) {
            return bad("reason_core", e.to_string());
        }
        if self.period < MIN_PERIOD {
            return bad(
                "period",
                format!(
                    "{} us is shorter than the {} us the engine can keep",
                    self.period.0 / 1000,
                    MIN_PERIOD.0 / 1000
                ),
            );
        }
        Ok(())
    }

    /// The episode's step limit: the task's optimal steps x the method's factor.
    pub fn step_limit(&self) -> u32 {
        self.problem
            .step_limit()
            .map(|l| {
                ((f64::from(l) / ROBOTOUILLE_LIMIT_FACTOR) * self.method.step_limit_factor).round()
                    as u32
            })
            .unwrap_or(DEFAULT_STEP_LIMIT)
    }
}

/// Runs one episode: starts the recorder, reasoning, watchdog and execution threads on
/// a fresh set of services, supervises them until the episode ends (goal, step limit,
/// exhausted proposals, a fault, Ctrl-C / [`RunSpec::stop`]) and returns the summary.
/// On Ctrl-C the summary's `end` is [`EndReason::Interrupted`] and the running action
/// was cancelled.
pub fn run_episode(spec: &RunSpec) -> Result<Summary, RunError> {
    spec.validate()?;
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let prefix = spec.prefix.clone().unwrap_or_else(bus::fresh_prefix);
    let stop = spec
        .stop
        .clone()
        .unwrap_or_else(|| Arc::new(AtomicBool::new(false)));
    let supervisor = bus::Bus::open(&prefix, "pace-supervisor")?;
    // Held for the whole run: a stop grant published here must outlive its readers' reads.
    let mut stop_pub = supervisor.grant_pub()?;
    let stop_notifier = supervisor.grant_notifier()?;
    let trace_file = match &spec.trace {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::File::create(path).map_err(|source| RunError::Trace {
                path: path.clone(),
                source,
            })?,
        )),
        None => None,
    };

    // The recorder first: it must be subscribed before anything is published.
    let recorder_stop = Arc::new(AtomicBool::new(false));
    let recorder = start_recorder(spec, &prefix, trace_file, recorder_stop.clone())?;
    let stop_others = |stop_pub: &mut bus::Pub<bus::GrantMsg>| {
        let mut msg = bus::GrantMsg::zeroed();
        msg.set_plan(&ThinkPlan::stop(JobId(u64::MAX), 0, MonotonicClock.now()));
        stop_pub.send(&mut msg);
        let _ = stop_notifier.notify();
        recorder_stop.store(true, Ordering::Relaxed);
    };

    let panics = Arc::new(AtomicU32::new(spec.inject_reasoner_panics));
    let reasoning = start_reasoning(spec, &prefix, None, panics.clone());
    let (reasoning, cutter) = match reasoning {
        Ok(x) => x,
        Err(e) => {
            stop_others(&mut stop_pub);
            let _ = join(recorder, "recorder");
            return Err(e);
        }
    };

    let watchdog = start_watchdog(spec, &prefix, cutter.clone());
    let watchdog = match watchdog {
        Ok(h) => h,
        Err(e) => {
            stop_others(&mut stop_pub);
            let _ = join_within(reasoning, "reasoning");
            let _ = join(recorder, "recorder");
            return Err(e);
        }
    };

    let replan = Arc::new(AtomicBool::new(false));
    let (execution, exec_rx) = start_execution(spec, &prefix, stop.clone(), replan.clone())?;

    // Supervise: Ctrl-C (iceoryx2 catches SIGINT/SIGTERM; the node reports it) stops the
    // episode; the execution thread cancels the running action. A reasoning or watchdog
    // thread that panics is restarted (the robot holds its safe state meanwhile: nothing
    // is dispatched without a proposal), up to the limit; once more, and the episode is
    // stopped.
    let mut stages = Stages {
        reasoning: Stage::Running(reasoning),
        watchdog: Stage::Running(watchdog),
        restarts: 0,
        failure: None,
    };
    let outcome = loop {
        match exec_rx.recv_timeout(Duration::from_millis(10)) {
            Ok(r) => break r,
            Err(RecvTimeoutError::Timeout) => {
                if supervisor.node().wait(Duration::ZERO).is_err() {
                    tracing::warn!("stop requested: ending the episode");
                    stop.store(true, Ordering::Relaxed);
                }
                if stages.failure.is_none()
                    && let Err(e) = stages.keep_alive(spec, &prefix, &cutter, &panics, &replan)
                {
                    tracing::error!("{e}");
                    stages.failure = Some(e);
                    stop.store(true, Ordering::Relaxed);
                }
            }
            Err(RecvTimeoutError::Disconnected) => break Err(RunError::Panicked("execution")),
        }
    };
    let Stages {
        reasoning,
        watchdog,
        restarts: stage_restarts,
        failure: stage_failure,
    } = stages;
    let exec_failed_at_start = join(execution, "execution")?;
    if exec_failed_at_start {
        // No stop grant was published: end the others through the bus ourselves.
        stop_others(&mut stop_pub);
    } else if stage_restarts > 0 && !reasoning.ends_within(Duration::from_millis(200)) {
        // A reasoning thread restarted as the episode ended may have missed its stop.
        let mut msg = bus::GrantMsg::zeroed();
        msg.set_plan(&ThinkPlan::stop(JobId(u64::MAX), 0, MonotonicClock.now()));
        stop_pub.send(&mut msg);
        let _ = stop_notifier.notify();
    }
    let wd = watchdog.finish("watchdog");
    let rs = reasoning.finish("reasoning");
    // The recorder ends after the episode-end record; make sure it does.
    let rec_deadline = std::time::Instant::now() + RECORDER_DRAIN;
    while !recorder.is_finished() && std::time::Instant::now() < rec_deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    recorder_stop.store(true, Ordering::Relaxed);
    let recorded = join(recorder, "recorder")?;
    // The real-time phase is over: the execution thread's mlockall (process-wide) ends
    // with the episode, so a long-running caller's memory between episodes is not
    // locked. Another episode running concurrently in this process (tests) loses its
    // lock too; `pace run` and `pace supervise` run one at a time.
    if spec.rt != RtPolicy::Off {
        pace_drivers::rt::unlock_memory();
    }
    if let Some(e) = stage_failure {
        return Err(e);
    }
    let (wd, rs) = (wd?, rs?);
    let (outcome, exec_ran_on) = outcome?;
    let (wd, watchdog_ran_on) = match wd {
        Some((Ok(s), cpu)) => (s, cpu),
        Some((Err(e), _)) => return Err(e.into()),
        None => return Err(RunError::EndedAtStart("watchdog")),
    };
    let (rs, reason_ran_on) = rs;
    let rs = rs.unwrap_or_else(|e| {
        tracing::warn!("reasoning thread: {e}");
        reasoner::ReasonStats::default()
    });
    let counts = recorded.as_ref().map(|c| *c).unwrap_or_default();
    let mut s = summarize(
        spec,
        &prefix,
        outcome,
        &wd,
        counts.lost,
        counts.decode_errors + rs.decode_errors,
    );
    s.server_switches = rs.server_switches;
    s.stage_restarts = stage_restarts;
    s.cores.exec_ran_on = exec_ran_on;
    s.cores.watchdog_ran_on = watchdog_ran_on;
    s.cores.reason_ran_on = reason_ran_on;
    if let Some(path) = &spec.trace {
        append_summary(path, &s)?;
        recorded.map_err(|source| RunError::Trace {
            path: path.clone(),
            source,
        })?;
    }
    Ok(s)
}

/// The recorder stage: subscribed before anything is published; writes the trace and
/// the progress lines until the episode's end record (or `stop`).
fn start_recorder(
    spec: &RunSpec,
    prefix: &str,
    trace_file: Option<std::io::BufWriter<std::fs::File>>,
    stop: Arc<AtomicBool>,
) -> Result<JoinHandle<std::io::Result<recorder::RecorderCounts>>, RunError> {
    let (prefix, scale, progress) = (prefix.to_owned(), spec.time_scale, spec.progress);
    let hook = spec.recorder_hook;
    let (handle, ()) = spawn_stage("recorder", move |ready| {
        let setup = bus::Bus::open(&prefix, "pace-recorder").and_then(|b| {
            recorder::Recorder::new(&b, MonoTime::ZERO, scale, true)
                .map(|r| (b, r.counting_from_start()))
        });
        let (_bus, rec) = match setup {
            Ok(x) => x,
            Err(e) => {
                ready.fail(e.into());
                return Ok(recorder::RecorderCounts::default());
            }
        };
        ready.ok(());
        drop(ready);
        recorder::run(rec, trace_file, progress, hook, &stop)
    })?;
    Ok(handle)
}

type ReasoningHandle = JoinHandle<ReasoningOut>;

/// The reasoning stage (pinned to `reason_core` unless the policy is off); ready with its
/// session's cutter. The thread returns its stats and the core it ended on.
fn start_reasoning(
    spec: &RunSpec,
    prefix: &str,
    adopt: Option<pace_llm_bridge::Cutter>,
    panics: Arc<AtomicU32>,
) -> Result<(ReasoningHandle, pace_llm_bridge::Cutter), RunError> {
    let cfg = reasoner::ReasonConfig {
        problem: spec.problem.clone(),
        method: spec.method.clone(),
        server: spec.server.clone(),
        fallbacks: spec.fallbacks.clone(),
        template: spec.template,
    };
    let (prefix, rt, core) = (prefix.to_owned(), spec.rt, spec.reason_core);
    spawn_stage("reasoning", move |ready| {
        let pin = RtConfig {
            core,
            pin: if rt == RtPolicy::Off {
                RtPolicy::Off
            } else {
                RtPolicy::Warn
            },
            ..RtConfig::default()
        };
        let _ = pace_drivers::rt::apply(&pin);
        let r = match bus::Bus::open(&prefix, "pace-reasoning") {
            Ok(b) => reasoner::run(&cfg, &b, adopt.as_ref(), &panics, |r| match r {
                Ok(c) => ready.ok(c),
                Err(e) => ready.fail(e),
            }),
            Err(e) => {
                ready.fail(e.into());
                Ok(Default::default())
            }
        };
        (r, pace_drivers::rt::current_cpu())
    })
}

type WatchdogHandle = JoinHandle<WatchdogOut>;

/// The watchdog stage: on the execution thread's core, one `SCHED_FIFO` priority below
/// it (a cut must not wait behind ordinary threads under load).
fn start_watchdog(
    spec: &RunSpec,
    prefix: &str,
    cutter: pace_llm_bridge::Cutter,
) -> Result<WatchdogHandle, RunError> {
    let (prefix, rt, core) = (prefix.to_owned(), spec.rt, spec.exec_core);
    let cfg = watchdog::WatchdogConfig {
        stall_limit: TimeScale(spec.time_scale).wall(STALL_LIMIT_S),
        cut_latency_limit: CUT_LATENCY_LIMIT,
    };
    let (handle, ()) = spawn_stage("watchdog", move |ready| {
        let rt_cfg = RtConfig {
            core,
            pin: rt,
            fifo: rt,
            fifo_priority: WATCHDOG_FIFO_PRIORITY,
            mlockall: RtPolicy::Off,
        };
        if let Err(e) = pace_drivers::rt::apply(&rt_cfg) {
            ready.fail(RunError::RealTime {
                stage: "watchdog",
                reason: e.to_string(),
            });
            return None;
        }
        let b = match bus::Bus::open(&prefix, "pace-watchdog") {
            Ok(b) => b,
            Err(e) => {
                ready.fail(e.into());
                return None;
            }
        };
        let r = watchdog::run(cfg, MonotonicClock, &b, cutter, |r| match r {
            Ok(()) => ready.ok(()),
            Err(e) => ready.fail(e.into()),
        });
        Some((r, pace_drivers::rt::current_cpu()))
    })?;
    Ok(handle)
}

/// The execution thread's outcome and the core it ran on after its last cycle.
type ExecResult = Result<(ExecOutcome, Option<usize>), RunError>;

type ExecStage = (JoinHandle<bool>, crossbeam_channel::Receiver<ExecResult>);

/// The execution stage: its outcome (or why it could not start) comes on the channel;
/// the thread returns whether it failed before publishing a stop plan.
fn start_execution(
    spec: &RunSpec,
    prefix: &str,
    stop: Arc<AtomicBool>,
    replan: Arc<AtomicBool>,
) -> Result<ExecStage, RunError> {
    let exec_cfg = ExecConfig {
        problem: spec.problem.clone(),
        method: spec.method.clone(),
        time_scale: spec.time_scale,
        limit: spec.step_limit(),
        prefix: prefix.to_owned(),
        period: spec.period,
        time_limit: TimeScale(spec.time_scale).wall(EPISODE_TIME_LIMIT_S)
            + Nanos(EPISODE_TIME_SLACK.as_nanos() as u64),
        max_server_errors: MAX_SERVER_ERRORS,
        server_retry: spec.server_retry,
        actuator_recovery: match &spec.actuator {
            ActuatorChoice::External { recovery, .. } => Nanos::from(*recovery),
            ActuatorChoice::Simulated(_) => Nanos::ZERO,
        },
    };
    let (exec_tx, exec_rx) = bounded::<ExecResult>(1);
    let (actuator, rt, scale, hook, core) = (
        spec.actuator.clone(),
        spec.rt,
        spec.time_scale,
        spec.exec_hook,
        spec.exec_core,
    );
    let handle = std::thread::Builder::new()
        .name("pace-exec".into())
        .spawn(move || {
            let r = run_execution(&exec_cfg, actuator, rt, core, scale, &stop, &replan, hook)
                .map(|o| (o, pace_drivers::rt::current_cpu()));
            let failed = r.is_err();
            let _ = exec_tx.send(r);
            failed
        })
        .map_err(|source| RunError::Spawn {
            stage: "execution",
            source,
        })?;
    Ok((handle, exec_rx))
}

/// Appends the summary (without its records) to the trace as its last line.
fn append_summary(path: &std::path::Path, s: &Summary) -> Result<(), RunError> {
    let trace_err = |source| RunError::Trace {
        path: path.to_owned(),
        source,
    };
    let mut v = serde_json::to_value(s).map_err(|e| trace_err(e.into()))?;
    if let Some(o) = v.as_object_mut() {
        o.remove("records");
        o.insert("kind".into(), "summary".into());
    }
    use std::io::Write as _;
    std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .and_then(|mut f| writeln!(f, "{v}"))
        .map_err(trace_err)
}

/// The execution thread's body: real-time policy, bus, actuator, then the loop.
#[allow(clippy::too_many_arguments)]
fn run_execution(
    cfg: &ExecConfig,
    actuator: ActuatorChoice,
    rt: RtPolicy,
    core: usize,
    scale: f64,
    stop: &AtomicBool,
    replan: &AtomicBool,
    hook: Option<exec::ExecHook>,
) -> Result<ExecOutcome, RunError> {
    let report =
        pace_drivers::rt::apply(&RtConfig::all(rt, core, EXEC_FIFO_PRIORITY)).map_err(|e| {
            RunError::RealTime {
                stage: "execution",
                reason: e.to_string(),
            }
        })?;
    if report.degraded() {
        tracing::warn!("execution thread runs degraded: {report:?}");
    }
    let bus = bus::Bus::open(&cfg.prefix, "pace-exec")?;
    let started = match actuator {
        ActuatorChoice::Simulated(faults) => {
            let world = SimWorld::new(cfg.problem.clone());
            let mut initial = cfg.problem.initial_state();
            SimWorld::prepare(&mut initial);
            let act = SimActuator::new(
                world,
                initial,
                MonotonicClock,
                TimelineConfig {
                    model: TimeModel::scaled(scale),
                    faults,
                    ..TimelineConfig::default()
                },
            );
            exec::run(cfg, act, stop, replan, &bus, hook)
        }
        ActuatorChoice::External {
            prefix,
            connect_timeout,
            ..
        } => {
            let mut c = ClientConfig::new(&prefix);
            c.connect_timeout = Nanos(connect_timeout.as_nanos() as u64);
            let mut act =
                Iceoryx2Actuator::connect(c).map_err(|e| RunError::Actuator(e.to_string()))?;
            // The process outlives episodes: start from the instance's initial world.
            let how = exec::prepare_world(&mut act, &cfg.problem)
                .map_err(|e| RunError::Actuator(e.to_string()))?;
            if how == exec::WorldAtStart::Unchecked {
                tracing::warn!(
                    "the external actuator cannot reset and reports no world: its world is assumed to be the instance's initial one"
                );
            }
            exec::run(cfg, act, stop, replan, &bus, hook)
        }
    };
    started.map_err(|e| match e {
        exec::ExecStartError::Bus(b) => RunError::Bus(b),
        exec::ExecStartError::Cycle(c) => RunError::BadSpec {
            field: "period",
            reason: c.to_string(),
        },
    })
}

/// The paper's analytic episode time and hidden thinking from the step records:
/// serial T = sum(think + exec); pipelined T = think_0 + sum_{i>=1} max(think_i,
/// exec_{i-1}) + exec_N, hidden = sum_{i>=1} min(think_i, exec_{i-1}).
pub fn analytic_time(records: &[StepRecord], pipelined: bool) -> (f64, f64) {
    let (mut t, mut hidden) = (0.0, 0.0);
    for (i, r) in records.iter().enumerate() {
        if i == 0 || !pipelined {
            t += r.think_s;
        } else {
            let prev = records[i - 1].exec_s;
            t += r.think_s.max(prev);
            hidden += r.think_s.min(prev);
        }
        if !pipelined || i + 1 == records.len() {
            t += r.exec_s;
        }
    }
    (t, hidden)
}

fn summarize(
    spec: &RunSpec,
    prefix: &str,
    o: ExecOutcome,
    wd: &watchdog::WatchdogStats,
    trace_lost: u64,
    decode_errors: u64,
) -> Summary {
    let p = &spec.problem;
    let m = &spec.method;
    let mut tb = TimeBase {
        t0: o.t0,
        scale: spec.time_scale,
    };
    let records: Vec<StepRecord> = o
        .records
        .iter()
        .map(|slot| StepRecord::new(&slot.event, slot.cause, m.pipelined(), &mut tb))
        .collect();
    // Thinking that never led to a dispatched step (e.g. three invalid proposals at
    // step 0) is thinking all the same.
    let unaccepted_think_s = tb.dur(o.unaccepted_think);
    let think_s: f64 = records.iter().map(|r| r.think_s).sum::<f64>() + unaccepted_think_s;
    let exec_s: f64 = records.iter().map(|r| r.exec_s).sum();
    let gap_s: f64 = records.iter().skip(1).map(|r| r.gap_s).sum();
    let (mut model_t, hidden) = analytic_time(&records, m.pipelined());
    // With no step, the episode was the thinking alone; a server that never answered
    // leaves nothing to measure.
    let pipeline_measured_s = if records.is_empty() {
        model_t = unaccepted_think_s;
        unaccepted_think_s
    } else {
        tb.at(o.last_end).unwrap_or(0.0)
    };
    let mut lateness = LatencyHistogram::new();
    let mut late_ends = 0u32;
    for e in o.records.iter().map(|r| &r.event) {
        if let Some(end) = e.end {
            let late = end.saturating_since(e.expected_end);
            lateness.record(late);
            if late > spec.period {
                late_ends += 1;
            }
        }
    }
    let lat = o.cycle.latency;
    Summary {
        success: o.success,
        steps: records.len() as u32,
        think_s,
        exec_s,
        gap_s,
        pipeline_measured_s,
        pipeline_model_s: model_t,
        serial_model_s: think_s + exec_s,
        hiding_rate: if think_s > 0.0 { hidden / think_s } else { 0.0 },
        cuts: records.iter().filter(|r| r.cut).count() as u32,
        gap_misses: records.iter().filter(|r| r.gap_cause.is_some()).count() as u32,
        mispredictions: o.mispredictions,
        invalid: o.invalid,
        jitter_us: Jitter {
            count: lat.count,
            p50: lat.p50.as_micros_f64(),
            p99: lat.p99.as_micros_f64(),
            max: lat.max.as_micros_f64(),
        },
        handover_us: Jitter::of(&o.handover),
        cut_lateness_us: Jitter::of(&wd.cut_lateness),
        cut_total_us: Jitter::of(&wd.cut_total),
        deadline_cuts: wd.deadline_cuts,
        superseded_cuts: wd.superseded_cuts,
        server_errors: o.server_errors,
        server_switches: 0,
        stage_restarts: 0,
        cycle_overruns: o.cycle.overruns,
        actuator_late_ends: late_ends,
        end_lateness_us: Jitter::of(&lateness),
        histograms: Histograms {
            wake_up: o
                .wake_latency
                .as_deref()
                .map(HistogramDump::of)
                .unwrap_or_default(),
            end_lateness: HistogramDump::of(&lateness),
            cut_lateness: HistogramDump::of(&wd.cut_lateness),
            handover: HistogramDump::of(&o.handover),
        },
        trace_lost,
        decode_errors: decode_errors + o.decode_errors + wd.decode_errors,
        cancel_error: o.cancel_error,
        prefix: prefix.to_string(),
        time_scale: spec.time_scale,
        method: m.name.clone(),
        instance: format!(
            "{} seed {}",
            p.task().unwrap_or("?"),
            p.seed().map(|s| s.to_string()).unwrap_or_default()
        ),
        end: o.end.reason,
        end_detail: o.end.detail,
        model: None,
        cores: Cores {
            exec_core: spec.exec_core,
            reason_core: spec.reason_core,
            ..Cores::default()
        },
        records,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::{GapCause, StepOutcome, ThoughtEnd};

    fn rec(think_s: f64, exec_s: f64) -> StepRecord {
        StepRecord {
            step: 0,
            job: 0,
            action: String::new(),
            outcome: StepOutcome::Succeeded,
            think_s,
            exec_s,
            gap_s: 0.0,
            gap_cause: None::<GapCause>,
            tokens: 0,
            soft: 0,
            hard: 0,
            alpha: 1.0,
            cut: false,
            stop_reason: ThoughtEnd::Natural,
            rejected: 0,
            think_start_s: 0.0,
            think_end_s: 0.0,
            start_s: 0.0,
            end_s: 0.0,
            handover_us: 0.0,
            world: String::new(),
        }
    }

    #[test]
    fn a_histogram_dump_survives_json_and_rebuilds_the_histogram() {
        let mut h = LatencyHistogram::new();
        for us in [12u64, 12, 13, 40, 950, 4_200, 31_000] {
            h.record(Nanos::from_micros(us));
        }
        let d = HistogramDump::of(&h);
        assert_eq!(d.buckets.len(), 6);
        let json = serde_json::to_string(&d).unwrap();
        let back: HistogramDump = serde_json::from_str(&json).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.histogram().unwrap().summary(), h.summary());
        let empty = HistogramDump::of(&LatencyHistogram::new());
        assert_eq!(empty.histogram().unwrap().count(), 0);
        let lying = HistogramDump { count: 99, ..d };
        assert!(lying.histogram().is_err());
    }

    #[test]
    fn the_time_model_on_hand_computed_records() {
        let r = [rec(1.0, 3.0), rec(2.0, 4.0), rec(5.0, 2.0)];
        // 1 + max(2, 3) + max(5, 4) + 2 = 11; hidden min(2, 3) + min(5, 4) = 6 of 8.
        assert_eq!(analytic_time(&r, true), (11.0, 6.0));
        // Serial: every think and exec in turn.
        assert_eq!(analytic_time(&r, false), (17.0, 0.0));
        assert_eq!(analytic_time(&r[..1], true), (4.0, 0.0));
        assert_eq!(analytic_time(&[], true), (0.0, 0.0));
    }

    #[test]
    fn a_spec_with_a_core_that_does_not_exist_is_a_bad_spec() {
        let problem =
            Arc::new(Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap());
        let server = ServerConfig::new("http://127.0.0.1:9", pace_llm_bridge::Dialect::OpenAi);
        let spec = RunSpec::new(problem, MethodConfig::default(), server);
        assert_eq!((spec.exec_core, spec.reason_core), (0, 1));
        let n = pace_drivers::rt::online_cores();
        for (spec, want) in [
            (
                RunSpec {
                    exec_core: n,
                    ..spec.clone()
                },
                "exec_core",
            ),
            (
                RunSpec {
                    reason_core: n,
                    ..spec.clone()
                },
                "reason_core",
            ),
        ] {
            match spec.validate() {
                Err(RunError::BadSpec { field, reason }) => {
                    assert_eq!(field, want);
                    assert!(reason.contains(&format!("{n} online cores")), "{reason}");
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn fuzz_method_toml_a_spec_with_an_empty_alpha_range_is_a_bad_spec() {
        // The `method_toml` fuzz finding, for a method built in code: `alpha_min` above
        // `alpha_max` is refused before the execution thread's allocator would panic.
        let problem =
            Arc::new(Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap());
        let mut method = MethodConfig::default();
        method.budget.alpha_min = 5.25;
        method.budget.alpha_max = 4.0;
        let server = ServerConfig::new("http://127.0.0.1:9", pace_llm_bridge::Dialect::OpenAi);
        let spec = RunSpec::new(problem.clone(), method, server.clone());
        match spec.validate() {
            Err(RunError::BadSpec { field, reason }) => {
                assert_eq!(field, "method.budget");
                assert!(reason.contains("alpha_min"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        assert!(
            RunSpec::new(problem, MethodConfig::default(), server)
                .validate()
                .is_ok()
        );
    }
}
