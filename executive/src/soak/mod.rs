//! `pace soak`: a supervisor (`pace supervise`, a child process) fed goals back to back
//! under a `stress-ng` load, in windows of equal length alternating with `cyclictest` at
//! the execution thread's priority, interval and core under the same load, the
//! supervisor idle meanwhile. The execution thread's wake-up latency is pooled from
//! every episode's raw histogram ([`crate::run::Summary::histograms`]) and reported as a
//! ratio against cyclictest's, beside the steal time, the supervisor's RSS over time,
//! the traces' records written against expected and the machine's facts
//! (`DIR/report.md`, `DIR/report.json`, `DIR/latency.svg` and `.png`).

pub mod faults;
pub mod plot;
pub mod report;

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::time::{Duration, Instant};

use iceoryx2_bb_posix::signal::{FetchableSignal, SignalGuard, SignalHandler};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::peer::{self, CpuTimes, CyclictestSpec, Load, LoadGenerator, PeerError};
use pace_drivers::rt::{MachineFacts, RtConfig, RtItem, RtPolicy};
use serde::Serialize;
use serde_json::Value;

use crate::run::{EXEC_FIFO_PRIORITY, HistogramDump, PERIOD};
use crate::supervise::client::{Client, ClientError};
use crate::supervise::config::EpisodeConfig;
use crate::supervise::proto::{Goal, GoalResult, Outcome, Verdict};
use report::{Figures, Ratios, TraceCheck, WindowKind};

/// How long the supervisor may take to publish its first status.
const READY_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the supervisor may take to exit after SIGTERM (it finishes the running
/// action's cancellation and its traces) before it is killed.
const EXIT_TIMEOUT: Duration = Duration::from_secs(30);
/// How long the supervisor's episodes wait for a lost external actuator in a soak.
const ACTUATOR_RECOVERY_S: f64 = 30.0;

/// RSS sampling period.
const RSS_PERIOD: Duration = Duration::from_secs(1);

/// What one soak runs.
#[derive(Debug, Clone)]
pub struct SoakSpec {
    /// Total length of the windows (whole pairs of windows are run).
    pub duration: Duration,
    /// Length of each window.
    pub window: Duration,
    /// The load both sides run under.
    pub load: Load,
    /// The supervisor's episode options (server, method, time scale, rt ...).
    pub episode: EpisodeConfig,
    /// Tasks of the synchronous dataset to cycle over (empty: all).
    pub tasks: Vec<String>,
    /// Seeds to cycle over (empty: the dataset's).
    pub seeds: Vec<u64>,
    /// The output folder.
    pub out: PathBuf,
    /// The `pace` executable that runs `pace supervise`.
    pub pace_bin: PathBuf,
    /// Run the fault campaign ([`faults`]): the reasoning server is the soak's own
    /// `pace serve-synthetic` child, and the goals are the first task and seed only (its
    /// oracle's instance).
    pub faults: bool,
    /// Run the episodes on an external `pace actuator` process (a child of the soak, over
    /// iceoryx2) instead of the in-process simulated actuator; with `faults`, it is also
    /// SIGKILLed and restarted once per cycle of faults.
    pub external_actuator: bool,
}

/// Why a soak could not run (or its report could not be written).
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// The windows do not fit.
    #[error(transparent)]
    Schedule(#[from] report::ScheduleError),
    /// An option is unusable.
    #[error("{0}")]
    Usage(String),
    /// cyclictest or stress-ng is missing (and could not be installed) or failed.
    #[error("{0} (a soak needs cyclictest always and stress-ng for a load)")]
    Peer(#[from] PeerError),
    /// A file or folder of the output could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The supervisor could not be started or did not become ready.
    #[error("supervisor: {0}")]
    Supervisor(String),
    /// Talking to the supervisor failed.
    #[error("supervisor protocol: {0}")]
    Client(#[from] ClientError),
    /// The plot could not be drawn.
    #[error("latency plot: {0}")]
    Plot(#[from] crate::eval::plot::PlotError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SoakError + '_ {
    move |source| SoakError::Io {
        path: path.to_owned(),
        source,
    }
}

static INTERRUPTED: AtomicU8 = AtomicU8::new(0);

// An atomic store only: this runs in the signal handler.
fn on_signal(s: FetchableSignal) {
    if matches!(s, FetchableSignal::Interrupt | FetchableSignal::Terminate) {
        INTERRUPTED.store(1, Ordering::Relaxed);
    }
}

fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::Relaxed) != 0
}

/// The supervisor child; SIGTERM and reaped (killed after [`EXIT_TIMEOUT`]) when dropped.
struct SupervisorProc {
    child: Child,
    exit: Option<std::process::ExitStatus>,
}

impl SupervisorProc {
    fn terminate(&mut self) -> Option<std::process::ExitStatus> {
        if let Some(s) = self.exit {
            return Some(s);
        }
        if let Ok(Some(s)) = self.child.try_wait() {
            self.exit = Some(s);
            return Some(s);
        }
        // SAFETY: kill(2) on our own child's pid, not yet reaped; no memory touched.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let until = Instant::now() + EXIT_TIMEOUT;
        while Instant::now() < until {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.exit = Some(s);
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        self.exit = self.child.wait().ok();
        self.exit
    }
}

impl Drop for SupervisorProc {
    fn drop(&mut self) {
        self.terminate();
    }
}

/// One goal as the soak saw it.
#[derive(Debug, Clone, Serialize)]
pub struct GoalRecord {
    /// Window index.
    pub window: usize,
    /// The supervisor's goal id.
    pub goal_id: u64,
    /// Task.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// `succeeded`, `failed`, `error`, `cancelled`.
    pub outcome: String,
    /// The episode's end reason.
    pub end: Option<String>,
    /// Steps executed.
    pub steps: u32,
    /// Submitted, seconds since the soak's start.
    pub start_s: f64,
    /// Wall seconds from submission to result.
    pub wall_s: f64,
    /// The episode's trace.
    pub trace: String,
    /// Execution-thread wake-up samples of the episode.
    pub wake_samples: u64,
    /// Trace records expected (steps + summary) and written.
    pub records_expected: u64,
    /// Trace records found.
    pub records_written: u64,
    #[serde(skip)]
    summary: Option<Value>,
    #[serde(skip)]
    check: TraceCheck,
}

/// One window as it ran.
#[derive(Debug, Clone, Serialize)]
pub struct WindowRecord {
    /// Index from 0.
    pub index: usize,
    /// What it measured.
    pub kind: WindowKind,
    /// Seconds since the first window's start.
    pub start_s: f64,
    /// Seconds it measured (the window, or less when interrupted).
    pub length_s: f64,
    /// Seconds spent after the window waiting for the running goal (not counted).
    pub drain_s: f64,
    /// Goals finished in it.
    pub goals: u32,
    /// Wake-up samples it contributed.
    pub samples: u64,
    /// Share of CPU time the hypervisor stole during it.
    pub steal_share: f64,
    /// What went wrong in it, if anything (a cyclictest that failed, ...).
    pub note: Option<String>,
}

/// The real-time policy as applied, probed on a throwaway thread of the soak process
/// (pin and `SCHED_FIFO`; `mlockall` would lock the soak's own memory, so not probed).
#[derive(Debug, Clone, Serialize)]
pub struct RtFacts {
    /// The episodes' `rt` option.
    pub policy: String,
    /// Execution core (when pinned): the supervisor's `exec_core`, cyclictest's `-a`.
    pub core: Option<usize>,
    /// The cores the episodes' execution threads reported after their last cycle
    /// (`cores.exec_ran_on` of the summaries, distinct, sorted): the check that
    /// cyclictest measured the core the execution thread really used.
    pub exec_ran_on: Vec<usize>,
    /// `SCHED_FIFO` priority (when real-time).
    pub fifo_priority: Option<i32>,
    /// Pinning: applied, skipped or degraded (why).
    pub pin: String,
    /// `SCHED_FIFO`: applied, skipped or degraded (why).
    pub fifo: String,
}

fn item(i: RtItem) -> String {
    match i {
        RtItem::Skipped => "skipped".into(),
        RtItem::Applied => "applied".into(),
        RtItem::Degraded(f) => format!("degraded: {f:?}"),
    }
}

fn probe_rt(policy: RtPolicy, name: &str, core: usize) -> RtFacts {
    let cfg = RtConfig {
        mlockall: RtPolicy::Off,
        ..RtConfig::all(policy, core, EXEC_FIFO_PRIORITY)
    };
    let probed = std::thread::spawn(move || pace_drivers::rt::apply(&cfg))
        .join()
        .ok();
    let (pin, fifo) = match probed {
        Some(Ok(r)) => (item(r.pin), item(r.fifo)),
        Some(Err(e)) => (format!("refused: {e}"), format!("refused: {e}")),
        None => ("probe panicked".into(), "probe panicked".into()),
    };
    let on = policy != RtPolicy::Off;
    RtFacts {
        policy: name.to_owned(),
        core: on.then_some(core),
        exec_ran_on: Vec::new(),
        fifo_priority: on.then_some(EXEC_FIFO_PRIORITY),
        pin,
        fifo,
    }
}

/// The machine facts of the report.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v`.
    pub kernel_version: String,
    /// Active preemption mode.
    pub preemption: String,
    /// Online cores.
    pub cores: usize,
    /// `/proc/loadavg` at the start.
    pub load_average_start: Option<[f64; 3]>,
    /// `/proc/loadavg` at the end.
    pub load_average_end: Option<[f64; 3]>,
}

/// Trace records written against expected, over every goal that ran.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TraceFigures {
    /// Traces read.
    pub traces: u32,
    /// Step records + summary records expected.
    pub expected: u64,
    /// Of those, written.
    pub written: u64,
    /// Expected records missing.
    pub lost_records: u64,
    /// Samples the recorders reported lost (`lost` records, `trace_lost`).
    pub lost_samples: u64,
    /// Lines that were not trace records.
    pub bad_lines: u64,
}

/// RSS of the supervisor process over the run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RssFigures {
    /// (seconds since the first window, KiB), one per second.
    pub samples: Vec<(f64, u64)>,
    /// First sample.
    pub first_kib: Option<u64>,
    /// Last sample.
    pub last_kib: Option<u64>,
    /// Largest sample.
    pub max_kib: Option<u64>,
    /// Warm-up left out of the slope, seconds.
    pub warmup_s: f64,
    /// Least-squares slope after warm-up, KiB per minute.
    pub slope_kib_per_min: Option<f64>,
}

/// Event counts summed over every episode.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    /// Steps executed.
    pub steps: u64,
    /// Steps that started after a gap.
    pub gap_misses: u64,
    /// Gap misses by cause (from the traces' step records).
    pub gap_misses_by_cause: BTreeMap<String, u64>,
    /// Cut thoughts.
    pub cuts: u64,
    /// Deadline cuts by the watchdog.
    pub deadline_cuts: u64,
    /// Cuts of superseded thoughts.
    pub superseded_cuts: u64,
    /// Server errors.
    pub server_errors: u64,
    /// Execution cycles that overran.
    pub cycle_overruns: u64,
    /// Actions that ended more than one period late.
    pub actuator_late_ends: u64,
    /// Bus messages that did not decode.
    pub decode_errors: u64,
    /// Histogram dumps that did not rebuild (0 expected).
    pub bad_histograms: u32,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// Stopped by Ctrl-C / SIGTERM before the last window: the figures are of what ran.
    pub interrupted: bool,
    /// Requested duration, seconds.
    pub duration_s: f64,
    /// Window length, seconds.
    pub window_s: f64,
    /// Wall seconds from the first window's start to the last's end (drains included).
    pub ran_s: f64,
    /// The load.
    pub load: String,
    /// The stress-ng arguments.
    pub load_args: String,
    /// The episodes' method, time scale and server (`null`: the synthetic server).
    pub method: String,
    /// Time scale.
    pub time_scale: f64,
    /// Server URL.
    pub server: Option<String>,
    /// Goals whose episode ran to an end (succeeded or failed).
    pub goals_done: u64,
    /// Of those, goal reached.
    pub goals_succeeded: u64,
    /// Goals that could not run or were cancelled.
    pub goals_not_run: u64,
    /// pace p99 / cyclictest p99 of the wake-up latency.
    pub p99_ratio: Option<f64>,
    /// pace p99.9 / cyclictest p99.9.
    pub p999_ratio: Option<f64>,
    /// Every ratio.
    pub ratios: Ratios,
    /// Pooled execution-thread wake-up latency.
    pub pace: Figures,
    /// Pooled cyclictest latency.
    pub cyclictest: Figures,
    /// cyclictest's command line.
    pub cyclictest_command: String,
    /// cyclictest samples beyond its histogram (pooled at its maximum).
    pub cyclictest_overflows: u64,
    /// The actuator: `sim` (in-process) or `iceoryx2` (the `pace actuator` process).
    pub actuator: String,
    /// Hand-over (an action's end to the next dispatch with its proposal ready), pooled.
    pub handover: Figures,
    /// Action end lateness (actual minus expected end), pooled.
    pub end_lateness: Figures,
    /// Watchdog: deadline to `cut()` called, pooled.
    pub cut_lateness: Figures,
    /// Event counts.
    pub counts: Counts,
    /// Trace records.
    pub trace: TraceFigures,
    /// Expected trace records missing (0 expected).
    pub lost_records: u64,
    /// Faults injected (`--faults`; 0 without).
    pub faults_injected: u64,
    /// Faults survived ([`faults::judge`]).
    pub faults_survived: u64,
    /// Each fault, with its evidence.
    pub faults: Vec<faults::FaultRecord>,
    /// `dispatch` records without a valid proposal, over every trace (must be 0).
    pub unvalidated_dispatches: u64,
    /// Supervisor RSS.
    pub rss: RssFigures,
    /// RSS slope after warm-up, KiB / min.
    pub rss_slope_kib_per_min: Option<f64>,
    /// Steal share over the whole run.
    pub steal_share: f64,
    /// Steal share during the episode windows.
    pub steal_share_episodes: f64,
    /// Steal share during the cyclictest windows.
    pub steal_share_cyclictest: f64,
    /// Machine facts.
    pub machine: Machine,
    /// Real-time policy.
    pub rt: RtFacts,
    /// The supervisor's prefix, exit status and files.
    pub supervisor: BTreeMap<String, String>,
    /// Each window.
    pub windows: Vec<WindowRecord>,
    /// Each goal.
    pub goals: Vec<GoalRecord>,
}

/// The goals in the order they are fed: task by task within a seed, then the next seed.
fn goal_list(tasks: &[String], seeds: &[u64]) -> Result<Vec<(String, u64)>, SoakError> {
    let found =
        crate::eval::suite::instances("synchronous", tasks, seeds).map_err(SoakError::Usage)?;
    let rounds = found.iter().map(|(_, s)| s.len()).max().unwrap_or(0);
    let list: Vec<(String, u64)> = (0..rounds)
        .flat_map(|k| {
            found
                .iter()
                .filter_map(move |(t, s)| s.get(k).map(|seed| (t.clone(), *seed)))
        })
        .collect();
    if list.is_empty() {
        return Err(SoakError::Usage("no instances to run".into()));
    }
    Ok(list)
}

/// The supervisor's configuration file for `spec`.
fn supervisor_toml(spec: &SoakSpec, trace_dir: &Path) -> String {
    let e = &spec.episode;
    let mut ep = toml::Table::new();
    let mut put = |k: &str, v: Option<toml::Value>| {
        if let Some(v) = v {
            ep.insert(k.to_owned(), v);
        }
    };
    let s = |x: &Option<String>| x.clone().map(toml::Value::String);
    let f = |x: Option<f64>| x.map(toml::Value::Float);
    put("method", s(&e.method));
    put("time_scale", f(e.time_scale));
    put("server", s(&e.server));
    put("dialect", s(&e.dialect));
    put("model", s(&e.model));
    put("endpoint", s(&e.endpoint));
    put("synthetic_tokens_per_s", f(e.synthetic_tokens_per_s));
    put("profile", s(&e.profile));
    put("rt", s(&e.rt));
    put("actuator", s(&e.actuator));
    put("actuator_prefix", s(&e.actuator_prefix));
    put("actuator_timeout", f(e.actuator_timeout));
    put("actuator_recovery_timeout", f(e.actuator_recovery_timeout));
    let core = |x: Option<usize>| x.map(|c| toml::Value::Integer(c as i64));
    put("exec_core", core(e.exec_core));
    put("reason_core", core(e.reason_core));
    let mut top = toml::Table::new();
    // One goal runs, the next is submitted after its result: no queue needed.
    top.insert("queue_capacity".into(), toml::Value::Integer(2));
    top.insert(
        "trace_dir".into(),
        toml::Value::String(trace_dir.display().to_string()),
    );
    top.insert("episode".into(), toml::Value::Table(ep));
    toml::to_string(&top).unwrap_or_default()
}

fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(5)..].join(" | ")
}

/// Starts the supervisor and waits for its first status heartbeat.
fn start_supervisor(
    spec: &SoakSpec,
    config: &Path,
    prefix: &str,
    log: &Path,
) -> Result<(SupervisorProc, Client), SoakError> {
    let log_file = File::create(log).map_err(io_err(log))?;
    let child = Command::new(&spec.pace_bin)
        .args(["supervise", "--config"])
        .arg(config)
        .args(["--prefix", prefix])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log_file)
        .spawn()
        .map_err(|e| {
            SoakError::Supervisor(format!("cannot start {}: {e}", spec.pace_bin.display()))
        })?;
    let mut proc_ = SupervisorProc { child, exit: None };
    let until = Instant::now() + READY_TIMEOUT;
    let node = format!("pace-soak-{}", std::process::id());
    let mut client = None;
    loop {
        if let Ok(Some(s)) = proc_.child.try_wait() {
            return Err(SoakError::Supervisor(format!(
                "exited {s} before it was ready: {}",
                log_tail(log)
            )));
        }
        // Not before its readiness line: after a kill, the supervisor (not this client's
        // node) is the one to find and remove the dead nodes' stale resources.
        let said_ready = || {
            std::fs::read_to_string(log)
                .is_ok_and(|t| t.contains("pace supervise: serving goals on"))
        };
        if client.is_none() && said_ready() {
            client = Client::open(prefix, &node).ok();
        }
        if let Some(c) = client.as_mut()
            && c.status()?.is_some()
        {
            break;
        }
        if Instant::now() >= until || interrupted() {
            return Err(SoakError::Supervisor(format!(
                "no status heartbeat under {prefix} within {} s: {}",
                READY_TIMEOUT.as_secs(),
                log_tail(log)
            )));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok((
        proc_,
        client.unwrap_or_else(|| unreachable!("loop breaks with a client")),
    ))
}

fn rss_sampler(
    pid: u32,
    t0: Instant,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Vec<(f64, u64)>> {
    std::thread::spawn(move || {
        let mut v = Vec::new();
        let mut next = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if Instant::now() >= next {
                match peer::rss_kib(pid) {
                    Ok(k) => v.push((t0.elapsed().as_secs_f64(), k)),
                    Err(_) => break, // the process is gone
                }
                next += RSS_PERIOD;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        v
    })
}

/// How the soak ended.
#[derive(Debug)]
pub struct SoakRun {
    /// The report.
    pub report: SoakReport,
    /// `DIR/report.md`.
    pub report_md: PathBuf,
}

/// The goal loop's state.
struct Feeder {
    client: Client,
    goals: Vec<(String, u64)>,
    next: usize,
    method: Option<String>,
    records: Vec<GoalRecord>,
    t0: Instant,
}

impl Feeder {
    /// Runs one goal to its result; `None` when interrupted before a result (the
    /// supervisor then publishes it while shutting down, read by [`Feeder::collect`]).
    fn run_one(
        &mut self,
        window: usize,
        sup: &mut SupervisorProc,
        gone: &AtomicBool,
    ) -> Result<Ran, SoakError> {
        let is_gone = || gone.load(Ordering::Relaxed);
        let (task, seed) = self.goals[self.next % self.goals.len()].clone();
        self.next += 1;
        let started = Instant::now();
        let answer = self.client.submit(
            &Goal {
                task: task.clone(),
                seed,
                method: self.method.clone(),
                dataset: Some("synchronous".into()),
                client_ref: 0,
            },
            Duration::from_secs(10),
        );
        let answer = match answer {
            Ok(a) => a,
            Err(_) if is_gone() => return Ok(Ran::SupervisorGone),
            Err(e) => return Err(e.into()),
        };
        if answer.verdict != Verdict::Accepted {
            return Err(SoakError::Supervisor(format!(
                "goal {task} seed {seed} rejected ({}): {}",
                answer.verdict, answer.detail
            )));
        }
        let r = match self
            .client
            .wait_result(answer.goal_id, Duration::from_millis(5), || {
                interrupted() || is_gone()
            }) {
            Ok(r) => r,
            Err(ClientError::Interrupted) if is_gone() && !interrupted() => {
                return Ok(Ran::SupervisorGone);
            }
            Err(ClientError::Interrupted) => {
                // Stop the supervisor (it cancels the running action and publishes the
                // interrupted episode's result), then take that result.
                INTERRUPTED.store(1, Ordering::Relaxed);
                // SAFETY: kill(2) on our own child's pid; no memory touched.
                unsafe {
                    libc::kill(sup.child.id() as libc::pid_t, libc::SIGTERM);
                }
                match self
                    .client
                    .wait_result(answer.goal_id, Duration::from_millis(5), || false)
                {
                    Ok(r) => r,
                    Err(_) => return Ok(Ran::Interrupted),
                }
            }
            Err(e) => return Err(e.into()),
        };
        let start_s = started.saturating_duration_since(self.t0).as_secs_f64();
        self.records
            .push(record(window, &task, seed, &r, start_s, started.elapsed()));
        Ok(Ran::Done)
    }
}

/// How [`Feeder::run_one`] ended.
enum Ran {
    /// The goal's result came.
    Done,
    /// Ctrl-C / SIGTERM before it came.
    Interrupted,
    /// The fault campaign SIGKILLed the supervisor while the goal ran.
    SupervisorGone,
}

fn record(
    window: usize,
    task: &str,
    seed: u64,
    r: &GoalResult,
    start_s: f64,
    wall: Duration,
) -> GoalRecord {
    let ran = matches!(r.outcome, Outcome::Succeeded | Outcome::Failed);
    let check = if ran {
        std::fs::read_to_string(&r.trace)
            .map(|t| TraceCheck::of(&t))
            .unwrap_or_default()
    } else {
        TraceCheck::default()
    };
    // The result's summary first; the trace's summary record when the result had to
    // leave it out (it did not fit the message).
    let summary = serde_json::from_str::<Value>(&r.summary)
        .ok()
        .or_else(|| check.summary.clone());
    let wake_samples = summary
        .as_ref()
        .and_then(|s| s.pointer("/histograms/wake_up/count"))
        .and_then(Value::as_u64)
        .unwrap_or(0);
    let steps = u64::from(r.steps);
    GoalRecord {
        window,
        goal_id: r.goal_id,
        task: task.to_owned(),
        seed,
        outcome: r.outcome.as_str().to_owned(),
        end: r.end.map(|e| e.to_string()),
        steps: r.steps,
        start_s,
        wall_s: wall.as_secs_f64(),
        trace: r.trace.clone(),
        wake_samples,
        records_expected: if ran { TraceCheck::expected(steps) } else { 0 },
        records_written: if ran { check.written() } else { 0 },
        summary,
        check,
    }
}

/// The traces under `dir` (`run-*/goal-*.jsonl`) of goals whose result never came (a
/// killed supervisor's running goal), read.
fn unreported_traces(dir: &Path, reported: &[GoalRecord]) -> Vec<TraceCheck> {
    let known: std::collections::BTreeSet<&str> =
        reported.iter().map(|g| g.trace.as_str()).collect();
    let mut out = Vec::new();
    let runs = std::fs::read_dir(dir).into_iter().flatten().flatten();
    for run in runs {
        for f in std::fs::read_dir(run.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let p = f.path();
            let is_goal = p.extension().is_some_and(|e| e == "jsonl")
                && p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("goal-"));
            if is_goal
                && !known.contains(p.to_string_lossy().as_ref())
                && let Ok(text) = std::fs::read_to_string(&p)
            {
                out.push(TraceCheck::of(&text));
            }
        }
    }
    out
}

fn steal(a: &Option<CpuTimes>, b: &Option<CpuTimes>) -> f64 {
    match (a, b) {
        (Some(a), Some(b)) => b.steal_share_since(a),
        _ => 0.0,
    }
}

/// Steal share over several (start, end) reads: stolen ticks over all ticks.
fn steal_over(pairs: &[(CpuTimes, CpuTimes)]) -> f64 {
    let (s, t) = pairs.iter().fold((0u64, 0u64), |(s, t), (a, b)| {
        (
            s + b.steal.saturating_sub(a.steal),
            t + b.total.saturating_sub(a.total),
        )
    });
    if t == 0 { 0.0 } else { s as f64 / t as f64 }
}

/// Runs the soak and writes its report (also when interrupted: then of what ran).
pub fn run(spec: &SoakSpec) -> Result<SoakRun, SoakError> {
    let windows = report::schedule(spec.duration, spec.window)?;
    let mut goals = goal_list(&spec.tasks, &spec.seeds)?;
    if spec.faults && spec.episode.server.is_some() {
        return Err(SoakError::Usage(
            "--faults injects into the soak's own synthetic server: no --server".into(),
        ));
    }
    let rt_name = spec.episode.rt.clone().unwrap_or_else(|| "off".into());
    let rt: RtPolicy = rt_name
        .parse()
        .map_err(|e| SoakError::Usage(format!("--rt {rt_name}: {e}")))?;
    for (name, core) in [
        ("--exec-core", spec.episode.exec_core),
        ("--reason-core", spec.episode.reason_core),
    ] {
        if let Some(c) = core {
            pace_drivers::rt::check_core(c)
                .map_err(|e| SoakError::Usage(format!("{name}: {e}")))?;
        }
    }
    // Both tools before anything starts: a soak without its peer means nothing.
    peer::ensure_tool("cyclictest", "rt-tests")?;
    if spec.load != Load::None {
        peer::ensure_tool("stress-ng", "stress-ng")?;
    }
    std::fs::create_dir_all(&spec.out).map_err(io_err(&spec.out))?;
    let out = std::fs::canonicalize(&spec.out).map_err(io_err(&spec.out))?;
    let _signals: Option<SignalGuard> = SignalHandler::register_multiple_signals(
        &vec![FetchableSignal::Interrupt, FetchableSignal::Terminate],
        &on_signal,
    )
    .ok();
    let config = out.join("supervisor.toml");
    let traces = out.join("traces");
    let time_scale = spec.episode.time_scale.unwrap_or(0.05);
    // The fault campaign's server: one instance (its oracle plans on it), the episodes
    // pointed at it.
    let (server, spec) = if spec.faults {
        goals.truncate(1);
        let (task, seed) = goals
            .first()
            .cloned()
            .ok_or_else(|| SoakError::Usage("no goal to run".into()))?;
        let profile = spec
            .episode
            .profile
            .clone()
            .unwrap_or_else(|| "demo".into());
        let srv = faults::ServerChild::start(
            &spec.pace_bin,
            &task,
            seed,
            &profile,
            time_scale,
            &out.join("server.log"),
        )?;
        eprintln!(
            "pace soak: fault campaign against {} ({task} seed {seed})",
            srv.url()
        );
        let mut eff = spec.clone();
        eff.episode.server = Some(srv.url());
        eff.episode.dialect = Some("vllm".into());
        (Some(Arc::new(parking_lot::Mutex::new(srv))), eff)
    } else {
        (None, spec.clone())
    };
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let prefix = format!("pace/soak/{}-{unix}", std::process::id());
    // The external actuator: started on the first goal's instance (each episode resets
    // it to its own), under a prefix of its own.
    let (actuator, spec) = if spec.external_actuator {
        let (task, seed) = goals
            .first()
            .cloned()
            .ok_or_else(|| SoakError::Usage("no goal to run".into()))?;
        let act_prefix = format!("{prefix}/act");
        let a = faults::ActuatorChild::start(
            &spec.pace_bin,
            &act_prefix,
            &task,
            seed,
            time_scale,
            &out.join("actuator.log"),
        )?;
        eprintln!("pace soak: external actuator under {act_prefix}");
        let mut eff = spec;
        eff.episode.actuator = Some("iceoryx2".into());
        eff.episode.actuator_prefix = Some(act_prefix);
        // Longer than a fault's hold plus a restart: a killed actuator is waited for.
        eff.episode
            .actuator_recovery_timeout
            .get_or_insert(ACTUATOR_RECOVERY_S);
        (Some(Arc::new(parking_lot::Mutex::new(a))), eff)
    } else {
        (None, spec)
    };
    let spec = &spec;
    std::fs::write(&config, supervisor_toml(spec, &traces)).map_err(io_err(&config))?;
    let log = out.join("supervisor.log");
    let load_start = report::load_average();
    eprintln!("pace soak: starting the supervisor under {prefix}");
    let (mut sup, client) = start_supervisor(spec, &config, &prefix, &log)?;
    let exec_core = spec
        .episode
        .exec_core
        .unwrap_or(crate::run::DEFAULT_EXEC_CORE);
    let rt_facts = probe_rt(rt, &rt_name, exec_core);
    // cyclictest gets what the execution thread gets: its core, and the probe says
    // whether pinning and SCHED_FIFO took (under `warn` without privileges, neither does).
    let ct_spec = CyclictestSpec {
        priority: (rt_facts.fifo == "applied").then_some(EXEC_FIFO_PRIORITY as u8),
        core: (rt_facts.pin == "applied").then_some(exec_core),
        interval: Duration::from_nanos(PERIOD.0),
        duration: spec.window,
    };
    let mut load = LoadGenerator::start(spec.load)?;
    eprintln!(
        "pace soak: {} windows of {} s ({}), load {} ({})",
        windows.len(),
        spec.window.as_secs(),
        ct_spec.command_line(),
        spec.load.name(),
        spec.load.stress_args().join(" ")
    );
    let t0 = Instant::now();
    let mut fault_records = Vec::new();
    let mut episode_windows = 0usize;
    let stop_rss = Arc::new(AtomicBool::new(false));
    let sampler = rss_sampler(sup.child.id(), t0, stop_rss.clone());
    let cpu0 = CpuTimes::read().ok();
    let mut feeder = Feeder {
        client,
        goals,
        next: 0,
        method: spec.episode.method.clone(),
        records: Vec::new(),
        t0,
    };
    let mut peer_hist = LatencyHistogram::new();
    let mut overflows = 0u64;
    let mut window_records = Vec::new();
    let mut steal_pairs: BTreeMap<&'static str, Vec<(CpuTimes, CpuTimes)>> = BTreeMap::new();
    let mut failure = None;
    let fault_cycle = faults::cycle(actuator.is_some());
    // The supervisor's kill (stale iceoryx2 resources, then a start on them) takes the
    // last episode window of a campaign of at least three.
    let episode_window_list: Vec<usize> = windows
        .iter()
        .enumerate()
        .filter(|(_, k)| **k == WindowKind::Episodes)
        .map(|(i, _)| i)
        .collect();
    let kill_window = (server.is_some() && episode_window_list.len() >= 3)
        .then(|| episode_window_list.last().copied())
        .flatten();
    let (mut restarts, mut supervisor_kill) = (0u32, None::<faults::SupervisorKill>);
    for (index, kind) in windows.iter().copied().enumerate() {
        if interrupted() {
            break;
        }
        let start = Instant::now();
        let c0 = CpuTimes::read().ok();
        let (mut goals_in, mut samples, mut note, mut measured) = (0u32, 0u64, None, spec.window);
        match kind {
            WindowKind::Episodes => {
                let injector = server
                    .as_ref()
                    .filter(|_| kill_window != Some(index))
                    .map(|srv| {
                        let kind = fault_cycle[episode_windows % fault_cycle.len()];
                        let (srv, act, length) = (srv.clone(), actuator.clone(), spec.window);
                        let sup_prefix = prefix.clone();
                        std::thread::spawn(move || {
                            faults::inject(
                                kind,
                                index,
                                &srv,
                                act.as_ref(),
                                &sup_prefix,
                                t0,
                                start,
                                length,
                                time_scale,
                            )
                        })
                    });
                episode_windows += 1;
                let gone = Arc::new(AtomicBool::new(false));
                let killer = (kill_window == Some(index)).then(|| {
                    let (gone, pid, sup_prefix) = (gone.clone(), sup.child.id(), prefix.clone());
                    let length = spec.window;
                    std::thread::spawn(move || {
                        faults::kill_supervisor(pid, &sup_prefix, &gone, t0, start, length)
                    })
                });
                while start.elapsed() < spec.window && !interrupted() {
                    match feeder.run_one(index, &mut sup, &gone) {
                        Ok(Ran::Done) => {
                            goals_in += 1;
                            samples += feeder.records.last().map_or(0, |g| g.wake_samples);
                        }
                        Ok(Ran::Interrupted) => break,
                        Ok(Ran::SupervisorGone) => {
                            // Start again on the dead one's stale resources.
                            let killed_at = t0.elapsed().as_secs_f64();
                            let old_exit = sup.terminate();
                            let stale_before = faults::dead_nodes();
                            gone.store(false, Ordering::Relaxed);
                            restarts += 1;
                            let log_n = out.join(format!("supervisor-{}.log", restarts + 1));
                            let restarted = start_supervisor(spec, &config, &prefix, &log_n);
                            let mut record = faults::SupervisorKill {
                                killed_s: killed_at,
                                ready_s: t0.elapsed().as_secs_f64(),
                                old_exit: old_exit.map(|e| e.to_string()),
                                stale_before,
                                log: log_n,
                                error: None,
                            };
                            match restarted {
                                Ok((s, c)) => {
                                    sup = s;
                                    feeder.client = c;
                                    supervisor_kill = Some(record);
                                }
                                Err(e) => {
                                    note = Some(format!("restarting the killed supervisor: {e}"));
                                    record.error = Some(e.to_string());
                                    supervisor_kill = Some(record);
                                    failure = Some(e);
                                    break;
                                }
                            }
                        }
                        Err(e) => {
                            note = Some(e.to_string());
                            failure = Some(e);
                            break;
                        }
                    }
                }
                if let Some(k) = killer {
                    match k.join() {
                        Ok(mut f) => {
                            f.window = index;
                            eprintln!(
                                "pace soak: fault {} in window {} ({:.1} s)",
                                f.name,
                                index + 1,
                                f.injected_s
                            );
                            if let Some(k) = &supervisor_kill {
                                f.cleared_s = k.ready_s;
                                if let Some(e) = &k.error {
                                    f.injector_error.get_or_insert(e.clone());
                                }
                            } else if f.injector_error.is_none() {
                                f.injector_error = Some("no goal saw the supervisor go".into());
                            }
                            fault_records.push(f);
                        }
                        Err(_) => note = Some("the supervisor killer panicked".into()),
                    }
                }
                measured = start.elapsed().min(spec.window);
                if let Some(h) = injector {
                    match h.join() {
                        Ok(f) => {
                            eprintln!(
                                "pace soak: fault {} in window {} ({:.1}-{:.1} s){}",
                                f.name,
                                index + 1,
                                f.injected_s,
                                f.cleared_s,
                                f.injector_error
                                    .as_deref()
                                    .map(|e| format!(": {e}"))
                                    .unwrap_or_default()
                            );
                            fault_records.push(f);
                        }
                        Err(_) => note = Some("the fault injector panicked".into()),
                    }
                }
            }
            WindowKind::Cyclictest => match peer::spawn_cyclictest(&ct_spec) {
                Ok(mut c) => {
                    while !c.finished() {
                        if interrupted() {
                            c.interrupt();
                            break;
                        }
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    measured = start.elapsed().min(spec.window);
                    match c.wait() {
                        Ok(run) => {
                            samples = run.histogram.count();
                            overflows += run.overflows;
                            peer_hist.merge(&run.histogram);
                        }
                        Err(e) => note = Some(e.to_string()),
                    }
                }
                Err(e) => {
                    note = Some(e.to_string());
                    failure = Some(e.into());
                }
            },
        }
        let c1 = CpuTimes::read().ok();
        if let (Some(a), Some(b)) = (c0, c1) {
            let key = match kind {
                WindowKind::Episodes => "episodes",
                WindowKind::Cyclictest => "cyclictest",
            };
            steal_pairs.entry(key).or_default().push((a, b));
        }
        let w = WindowRecord {
            index,
            kind,
            start_s: start.duration_since(t0).as_secs_f64(),
            length_s: measured.as_secs_f64(),
            drain_s: start.elapsed().saturating_sub(measured).as_secs_f64(),
            goals: goals_in,
            samples,
            steal_share: steal(&c0, &c1),
            note,
        };
        eprintln!(
            "pace soak: window {}/{} {:?}: {:.1} s, {} goals, {} samples{}",
            index + 1,
            windows.len(),
            kind,
            w.length_s,
            w.goals,
            w.samples,
            w.note
                .as_deref()
                .map(|n| format!(" ({n})"))
                .unwrap_or_default()
        );
        window_records.push(w);
        if failure.is_some() {
            break;
        }
        if !load.is_running() {
            failure = Some(SoakError::Supervisor(
                "stress-ng stopped during the soak".into(),
            ));
            break;
        }
        if let Some(a) = &actuator
            && !a.lock().is_running()
        {
            failure = Some(SoakError::Supervisor(format!(
                "the pace actuator process exited during the soak: {}",
                log_tail(&out.join("actuator.log"))
            )));
            break;
        }
    }
    let ran_s = t0.elapsed().as_secs_f64();
    let cpu1 = CpuTimes::read().ok();
    drop(load);
    let term_at = t0.elapsed().as_secs_f64();
    let exit = sup.terminate();
    stop_rss.store(true, Ordering::Relaxed);
    if let Some(srv) = &server {
        let views: Vec<faults::GoalView<'_>> = feeder
            .records
            .iter()
            .map(|g| faults::GoalView {
                start_s: g.start_s,
                end_s: g.start_s + g.wall_s,
                check: &g.check,
                time_scale,
            })
            .collect();
        let stall_s = (20.0 * time_scale).max(1.0);
        for f in &mut fault_records {
            match (f.kind, &supervisor_kill) {
                (faults::FaultKind::SupervisorKill, Some(k)) => {
                    let killed = unreported_traces(&traces, &feeder.records);
                    faults::judge_supervisor_kill(f, k, &killed, &views);
                }
                (faults::FaultKind::SupervisorKill, None) => {}
                _ => faults::judge(f, &views, stall_s),
            }
        }
        // The last fault: SIGTERM, survived with exit 0 and no unsafe dispatch anywhere.
        let clean = exit.is_some_and(|s| s.code() == Some(0));
        let safe = views.iter().all(|g| g.check.unvalidated_dispatches == 0);
        fault_records.push(faults::FaultRecord {
            kind: faults::FaultKind::SupervisorTerm,
            name: faults::FaultKind::SupervisorTerm.name(),
            window: window_records.len().saturating_sub(1),
            injected_s: term_at,
            cleared_s: t0.elapsed().as_secs_f64(),
            injector_error: None,
            observed: exit.is_some(),
            evidence: exit.map_or("no exit status".into(), |s| format!("supervisor {s}")),
            safe,
            recovered: clean,
            survived: clean && safe,
        });
        srv.lock().kill();
    }
    let rss_samples = sampler.join().unwrap_or_default();
    let supervisor = BTreeMap::from([
        ("prefix".to_owned(), prefix),
        (
            "exit".to_owned(),
            exit.map_or("unknown".into(), |s| s.to_string()),
        ),
        ("config".to_owned(), config.display().to_string()),
        ("log".to_owned(), log.display().to_string()),
        ("traces".to_owned(), traces.display().to_string()),
        // A killed supervisor's successor logs to supervisor-2.log; the RSS samples are
        // of the first process only (up to its kill).
        ("restarts".to_owned(), restarts.to_string()),
    ]);
    let facts = MachineFacts::read();
    let machine = Machine {
        kernel: facts.kernel,
        kernel_version: facts.kernel_version,
        preemption: facts.preemption,
        cores: facts.cores,
        load_average_start: load_start,
        load_average_end: report::load_average(),
    };
    let peer_hist_plot = peer_hist.clone();
    let (report, pace_hist) = build_report(
        spec,
        Collected {
            interrupted: interrupted() || failure.is_some(),
            ran_s,
            goals: feeder.records,
            peer: peer_hist,
            overflows,
            cyclictest_command: ct_spec.command_line(),
            windows: window_records,
            rss: rss_samples,
            steal_share: steal(&cpu0, &cpu1),
            steal_episodes: steal_over(steal_pairs.get("episodes").map_or(&[], |v| v)),
            steal_cyclictest: steal_over(steal_pairs.get("cyclictest").map_or(&[], |v| v)),
            machine,
            rt: rt_facts,
            supervisor,
            faults: fault_records,
        },
    );
    plot::write_latency(
        &pace_hist,
        &peer_hist_plot,
        &format!(
            "wake-up latency, load {} ({} + {} samples)",
            report.load, report.pace.count, report.cyclictest.count
        ),
        &out.join("latency.svg"),
        &out.join("latency.png"),
    )?;
    let json_path = out.join("report.json");
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    std::fs::write(&json_path, json + "\n").map_err(io_err(&json_path))?;
    let md_path = out.join("report.md");
    std::fs::write(&md_path, markdown(&report)).map_err(io_err(&md_path))?;
    if let Some(e) = failure {
        eprintln!(
            "pace soak: stopped early: {e} (report of what ran: {})",
            md_path.display()
        );
        return Err(e);
    }
    Ok(SoakRun {
        report,
        report_md: md_path,
    })
}

/// What a run collected, for [`build_report`].
struct Collected {
    interrupted: bool,
    ran_s: f64,
    goals: Vec<GoalRecord>,
    peer: LatencyHistogram,
    overflows: u64,
    cyclictest_command: String,
    windows: Vec<WindowRecord>,
    rss: Vec<(f64, u64)>,
    steal_share: f64,
    steal_episodes: f64,
    steal_cyclictest: f64,
    machine: Machine,
    rt: RtFacts,
    supervisor: BTreeMap<String, String>,
    faults: Vec<faults::FaultRecord>,
}

fn dump_at(summary: &Option<Value>, name: &str) -> Option<HistogramDump> {
    summary
        .as_ref()?
        .pointer(&format!("/histograms/{name}"))
        .and_then(|v| serde_json::from_value(v.clone()).ok())
}

/// The distinct cores the episodes' execution threads ran on (`cores.exec_ran_on`).
fn exec_ran_on(ran: &[&GoalRecord]) -> Vec<usize> {
    let mut v: Vec<usize> = ran
        .iter()
        .filter_map(|g| g.summary.as_ref()?.pointer("/cores/exec_ran_on")?.as_u64())
        .map(|c| c as usize)
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The report's figures from what the run collected; also the pooled wake-up histogram.
fn build_report(spec: &SoakSpec, c: Collected) -> (SoakReport, LatencyHistogram) {
    let ran: Vec<&GoalRecord> = c
        .goals
        .iter()
        .filter(|g| g.outcome == "succeeded" || g.outcome == "failed")
        .collect();
    let mut counts = Counts::default();
    let mut pools: [Vec<HistogramDump>; 4] = Default::default();
    let mut trace = TraceFigures::default();
    for g in &ran {
        let n = |k: &str| {
            g.summary
                .as_ref()
                .and_then(|s| s.get(k))
                .and_then(Value::as_u64)
                .unwrap_or(0)
        };
        counts.steps += u64::from(g.steps);
        counts.gap_misses += n("gap_misses");
        counts.cuts += n("cuts");
        counts.deadline_cuts += n("deadline_cuts");
        counts.superseded_cuts += n("superseded_cuts");
        counts.server_errors += n("server_errors");
        counts.cycle_overruns += n("cycle_overruns");
        counts.actuator_late_ends += n("actuator_late_ends");
        counts.decode_errors += n("decode_errors");
        for (cause, k) in &g.check.gap_causes {
            *counts.gap_misses_by_cause.entry(cause.clone()).or_default() += k;
        }
        for (pool, name) in
            pools
                .iter_mut()
                .zip(["wake_up", "end_lateness", "cut_lateness", "handover"])
        {
            match dump_at(&g.summary, name) {
                Some(d) => pool.push(d),
                None => counts.bad_histograms += 1,
            }
        }
        trace.traces += 1;
        trace.expected += g.records_expected;
        trace.written += g.records_written;
        trace.lost_records += g.check.lost(u64::from(g.steps));
        trace.lost_samples += g.check.lost_samples.max(n("trace_lost"));
        trace.bad_lines += g.check.bad_lines;
    }
    let [wake, end, cut, handover] = pools;
    let (pace_hist, b1) = report::pool(&wake);
    let (end_hist, b2) = report::pool(&end);
    let (cut_hist, b3) = report::pool(&cut);
    let (handover_hist, b4) = report::pool(&handover);
    counts.bad_histograms += b1 + b2 + b3 + b4;
    let pace = Figures::of(&pace_hist);
    let cyclictest = Figures::of(&c.peer);
    let ratios = Ratios::of(&pace, &cyclictest);
    let samples: Vec<(f64, f64)> = c.rss.iter().map(|&(t, k)| (t, k as f64)).collect();
    let (warmup_s, slope) = report::rss_slope(&samples, c.ran_s);
    let rss = RssFigures {
        first_kib: c.rss.first().map(|s| s.1),
        last_kib: c.rss.last().map(|s| s.1),
        max_kib: c.rss.iter().map(|s| s.1).max(),
        samples: c.rss,
        warmup_s,
        slope_kib_per_min: slope,
    };
    let e = &spec.episode;
    let report = SoakReport {
        interrupted: c.interrupted,
        duration_s: spec.duration.as_secs_f64(),
        window_s: spec.window.as_secs_f64(),
        ran_s: c.ran_s,
        load: spec.load.name().to_owned(),
        load_args: spec.load.stress_args().join(" "),
        method: e.method.clone().unwrap_or_else(|| "pace".into()),
        time_scale: e.time_scale.unwrap_or(0.05),
        server: e.server.clone(),
        goals_done: ran.len() as u64,
        goals_succeeded: ran.iter().filter(|g| g.outcome == "succeeded").count() as u64,
        goals_not_run: (c.goals.len() - ran.len()) as u64,
        p99_ratio: ratios.p99,
        p999_ratio: ratios.p999,
        ratios,
        pace,
        cyclictest,
        cyclictest_command: c.cyclictest_command,
        cyclictest_overflows: c.overflows,
        actuator: if spec.external_actuator {
            "iceoryx2"
        } else {
            "sim"
        }
        .into(),
        handover: Figures::of(&handover_hist),
        end_lateness: Figures::of(&end_hist),
        cut_lateness: Figures::of(&cut_hist),
        counts,
        lost_records: trace.lost_records,
        trace,
        faults_injected: c.faults.len() as u64,
        faults_survived: c.faults.iter().filter(|f| f.survived).count() as u64,
        unvalidated_dispatches: c.goals.iter().map(|g| g.check.unvalidated_dispatches).sum(),
        faults: c.faults.clone(),
        rss_slope_kib_per_min: rss.slope_kib_per_min,
        rss,
        steal_share: c.steal_share,
        steal_share_episodes: c.steal_episodes,
        steal_share_cyclictest: c.steal_cyclictest,
        machine: c.machine,
        rt: RtFacts {
            exec_ran_on: exec_ran_on(&ran),
            ..c.rt
        },
        supervisor: c.supervisor,
        windows: c.windows,
        goals: c.goals,
    };
    (report, pace_hist)
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("n/a".into(), |v| format!("{v:.digits$}"))
}

/// `report.md`.
pub fn markdown(r: &SoakReport) -> String {
    use std::fmt::Write as _;
    let mut m = String::new();
    let _ = writeln!(m, "# pace soak: load {}\n", r.load);
    if r.interrupted {
        let _ = writeln!(
            m,
            "**Interrupted** after {:.0} s of the {:.0} s planned: the figures are of what ran.\n",
            r.ran_s, r.duration_s
        );
    }
    let _ = writeln!(
        m,
        "{} windows of {:.0} s alternating episodes and cyclictest ({:.0} s wall with the drains); \
         load `stress-ng {}`; method {}, time scale {}, server {}, actuator {}.\n",
        r.windows.len(),
        r.window_s,
        r.ran_s,
        if r.load_args.is_empty() {
            "(none)"
        } else {
            &r.load_args
        },
        r.method,
        r.time_scale,
        r.server.as_deref().unwrap_or("synthetic (in-process)"),
        if r.actuator == "iceoryx2" {
            "external (`pace actuator` over iceoryx2)"
        } else {
            "simulated (in-process)"
        }
    );
    let _ = writeln!(m, "## Machine\n");
    let la = |x: Option<[f64; 3]>| {
        x.map_or("n/a".into(), |a| {
            format!("{:.2} {:.2} {:.2}", a[0], a[1], a[2])
        })
    };
    let _ = writeln!(
        m,
        "- kernel {} ({}), preemption {}, {} cores\n- load average at start {}, at end {}\n\
         - real-time policy `{}`: pin {}, SCHED_FIFO {} (priority {}, core {}; probed in the soak process); \
         the execution threads ran on core(s) {}\n\
         - steal share: {:.1} % over the run, {:.1} % in the episode windows, {:.1} % in the cyclictest windows\n",
        r.machine.kernel,
        r.machine.kernel_version,
        r.machine.preemption,
        r.machine.cores,
        la(r.machine.load_average_start),
        la(r.machine.load_average_end),
        r.rt.policy,
        r.rt.pin,
        r.rt.fifo,
        r.rt.fifo_priority.map_or("-".into(), |p| p.to_string()),
        r.rt.core.map_or("any".into(), |c| c.to_string()),
        if r.rt.exec_ran_on.is_empty() {
            "n/a".to_owned()
        } else {
            r.rt.exec_ran_on
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        },
        100.0 * r.steal_share,
        100.0 * r.steal_share_episodes,
        100.0 * r.steal_share_cyclictest
    );
    let _ = writeln!(m, "## Wake-up latency, pooled (µs)\n");
    let _ = writeln!(
        m,
        "| | samples | p50 | p90 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|---:|---:|"
    );
    for (name, f) in [
        ("pace execution thread", &r.pace),
        ("cyclictest", &r.cyclictest),
    ] {
        let _ = writeln!(
            m,
            "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.0} |",
            f.count, f.p50_us, f.p90_us, f.p99_us, f.p999_us, f.max_us
        );
    }
    let q = &r.ratios;
    let _ = writeln!(
        m,
        "| ratio pace / cyclictest | | {} | {} | {} | {} | {} |\n",
        opt(q.p50, 2),
        opt(q.p90, 2),
        opt(q.p99, 2),
        opt(q.p999, 2),
        opt(q.max, 2)
    );
    let _ = writeln!(
        m,
        "cyclictest: `{}` ({} overflows past its histogram). Percentiles are bucket upper \
         edges (1 µs below 1 ms, 10 µs to 10 ms); pace's samples are every execution cycle \
         of every episode, pooled. Plot: `latency.svg`, `latency.png`.\n",
        r.cyclictest_command, r.cyclictest_overflows
    );
    let _ = writeln!(m, "## Deadlines (µs, pooled)\n");
    let _ = writeln!(
        m,
        "| | samples | p50 | p99 | p99.9 | max |\n|---|---:|---:|---:|---:|---:|"
    );
    for (name, f) in [
        ("hand-over (action end to next dispatch)", &r.handover),
        ("action end lateness", &r.end_lateness),
        ("watchdog cut lateness", &r.cut_lateness),
    ] {
        let _ = writeln!(
            m,
            "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} |",
            f.count, f.p50_us, f.p99_us, f.p999_us, f.max_us
        );
    }
    let c = &r.counts;
    let causes = if c.gap_misses_by_cause.is_empty() {
        "none".to_owned()
    } else {
        c.gap_misses_by_cause
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        m,
        "\n## Episodes\n\n- goals done {} ({} reached their goal), not run {}; {} steps\n\
         - gap misses {} ({causes})\n- cuts {} (deadline {}, superseded {}); server errors {}; \
         cycle overruns {}; actions ended over a period late {}; decode errors {}\n\
         - trace records written {} of {} expected in {} traces: **{} lost**; recorder samples \
         lost {}; unreadable lines {}\n- faults injected {}, survived {}{}\n",
        r.goals_done,
        r.goals_succeeded,
        r.goals_not_run,
        c.steps,
        c.gap_misses,
        c.cuts,
        c.deadline_cuts,
        c.superseded_cuts,
        c.server_errors,
        c.cycle_overruns,
        c.actuator_late_ends,
        c.decode_errors,
        r.trace.written,
        r.trace.expected,
        r.trace.traces,
        r.lost_records,
        r.trace.lost_samples,
        r.trace.bad_lines,
        r.faults_injected,
        r.faults_survived,
        if r.faults.is_empty() {
            " (no fault campaign in this run)"
        } else {
            ""
        }
    );
    if !r.faults.is_empty() {
        let _ = writeln!(
            m,
            "## Faults\n\n{} dispatches without a valid proposal over all traces.\n\n| window | fault | injected s | cleared s | seen | safe | recovered | survived | evidence |\n|---:|---|---:|---:|---|---|---|---|---|",
            r.unvalidated_dispatches
        );
        let yn = |b: bool| if b { "yes" } else { "**no**" };
        for f in &r.faults {
            let _ = writeln!(
                m,
                "| {} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {}{} |",
                f.window,
                f.name,
                f.injected_s,
                f.cleared_s,
                yn(f.observed),
                yn(f.safe),
                yn(f.recovered),
                yn(f.survived),
                f.evidence.replace('|', "/"),
                f.injector_error
                    .as_deref()
                    .map(|e| format!(" (injector: {e})"))
                    .unwrap_or_default()
            );
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "## Supervisor memory\n\nRSS {} KiB first, {} KiB last, {} KiB max over {} samples (1 s); \
         slope after the {:.0} s warm-up: {} KiB/min.\n",
        r.rss.first_kib.map_or("n/a".into(), |k| k.to_string()),
        r.rss.last_kib.map_or("n/a".into(), |k| k.to_string()),
        r.rss.max_kib.map_or("n/a".into(), |k| k.to_string()),
        r.rss.samples.len(),
        r.rss.warmup_s,
        opt(r.rss.slope_kib_per_min, 1)
    );
    let _ = writeln!(
        m,
        "## Windows\n\n| # | kind | start s | length s | drain s | goals | samples | steal % | note |\n|---:|---|---:|---:|---:|---:|---:|---:|---|"
    );
    for w in &r.windows {
        let _ = writeln!(
            m,
            "| {} | {:?} | {:.1} | {:.1} | {:.1} | {} | {} | {:.1} | {} |",
            w.index,
            w.kind,
            w.start_s,
            w.length_s,
            w.drain_s,
            w.goals,
            w.samples,
            100.0 * w.steal_share,
            w.note.as_deref().unwrap_or("")
        );
    }
    m
}
