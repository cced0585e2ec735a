//! `pace supervise`: the long-running robot-side process that takes goals over iceoryx2
//! ([`proto`], `executive/SUPERVISOR.md`), queues them (bounded), runs one real-time
//! episode at a time through [`crate::episode::run_with_stop`] (the same threads, cores
//! and real-time policy as `pace run`), publishes each goal's result and a status
//! heartbeat, and writes a JSONL event log beside the episodes' traces.
//!
//! Threads: the calling thread owns the queue and every port (intake, status, results,
//! signals; it never waits on an episode); one worker thread runs the episodes, each of
//! which starts its own stage threads.

pub mod client;
pub mod config;
pub mod metrics;
pub mod proto;

use std::collections::VecDeque;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TryRecvError, bounded};
use iceoryx2::port::publisher::Publisher;
use iceoryx2_bb_container::string::String as _;
use iceoryx2_bb_posix::signal::{FetchableSignal, SignalGuard, SignalHandler};
use pace_drivers::ipc::Svc;
use pace_drivers::protocol::service_name;
use pace_drivers::time::{Clock, MonotonicClock};
use serde_json::json;

use crate::config::MethodConfig;
use crate::episode::EpisodeOptions;
use crate::events::ExecEvent;
use crate::run::Summary;
use config::SuperviseConfig;
use proto::{
    Answer, Goal, GoalResponse, GoalResult, Outcome, ResultMsg, ServiceError, Services, State,
    Status, StatusMsg, Verdict,
};

/// The default supervisor prefix of `pace supervise`, `pace goal` and `pace status`.
pub const DEFAULT_PREFIX: &str = "pace/supervisor";

/// How often the supervisor's thread looks at its ports (goal latency is at most this
/// plus the episode start; status and signals are checked as often).
const POLL: Duration = Duration::from_millis(2);

/// Why the supervisor could not start (or had to stop).
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] config::ConfigError),
    /// The iceoryx2 services could not be set up.
    #[error(transparent)]
    Services(#[from] ServiceError),
    /// The trace folder or the event log could not be created.
    #[error("trace folder {}: {source}", path.display())]
    TraceDir {
        /// The folder or file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The episode worker thread could not be spawned.
    #[error("cannot spawn the episode worker: {0}")]
    Worker(std::io::Error),
    /// The metrics endpoint could not start.
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
}

/// How the supervisor ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// SIGTERM (or [`Supervisor::stop_flag`]): stopped cleanly, exit status 0.
    Terminated,
    /// SIGINT: stopped cleanly, exit status 130 as `pace run`.
    Interrupted,
}

const SIG_NONE: u8 = 0;
const SIG_INT: u8 = 1;
const SIG_TERM: u8 = 2;
static SIGNAL: AtomicU8 = AtomicU8::new(SIG_NONE);

// An atomic store only: this runs in the signal handler. The supervisor records which
// signal came itself because iceoryx2's `termination_requested` is consumed by whichever
// node asks first (the episode's own supervisor thread polls it too).
fn on_signal(s: FetchableSignal) {
    let v = match s {
        FetchableSignal::Terminate => SIG_TERM,
        FetchableSignal::Interrupt => SIG_INT,
        _ => return,
    };
    let _ = SIGNAL.compare_exchange(SIG_NONE, v, Ordering::Relaxed, Ordering::Relaxed);
}

/// The first of SIGINT / SIGTERM received since [`Supervisor::new`].
fn signal_received() -> Option<Exit> {
    match SIGNAL.load(Ordering::Relaxed) {
        SIG_TERM => Some(Exit::Terminated),
        SIG_INT => Some(Exit::Interrupted),
        _ => None,
    }
}

/// The name of server `index` of the episodes' list, for status and log.
fn server_name(servers: &[String], index: u8) -> &str {
    servers
        .get(usize::from(index))
        .map_or("unknown", String::as_str)
}

/// Follows the reasoning server through the running episode's proposals: an outage
/// begins with a server error, ends with any answer; a change of server is noted. The
/// event-log record to write, if the proposal changed something.
fn follow_server(
    r: &mut Running,
    p: &crate::events::Proposal,
    servers: &[String],
) -> Option<(&'static str, serde_json::Value)> {
    use crate::events::ProposalKind;
    let (goal, step) = (r.goal.id, p.step);
    let switched = (p.server != r.server).then(|| {
        let from = std::mem::replace(&mut r.server, p.server);
        json!({"goal": goal, "step": step, "from": from, "to": p.server,
               "server": server_name(servers, p.server)})
    });
    if p.kind == ProposalKind::ServerError {
        let detail = p.detail.as_str().to_owned();
        return match &mut r.outage {
            Some(o) => {
                o.errors += 1;
                o.server = p.server;
                o.detail = detail;
                switched.map(|v| ("server_switch", v))
            }
            None => {
                let v = json!({"goal": goal, "step": step, "server": p.server,
                               "server_name": server_name(servers, p.server), "detail": detail});
                r.outage = Some(Outage {
                    since: Instant::now(),
                    errors: 1,
                    server: p.server,
                    detail,
                });
                Some(("server_outage", v))
            }
        };
    }
    match r.outage.take() {
        Some(o) => Some((
            "server_recovered",
            json!({"goal": goal, "step": step, "errors": o.errors,
                   "outage_s": o.since.elapsed().as_secs_f64(), "server": p.server,
                   "server_name": server_name(servers, p.server)}),
        )),
        None => switched.map(|v| ("server_switch", v)),
    }
}

/// The JSONL event log of one supervisor run, flushed after every record.
#[derive(Debug)]
struct EventLog {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
    started: Instant,
    /// Records that could not be written (the supervisor goes on; status says so).
    failed: u64,
}

impl EventLog {
    fn create(path: PathBuf, started: Instant) -> Result<Self, SuperviseError> {
        let file = std::fs::File::create(&path).map_err(|source| SuperviseError::TraceDir {
            path: path.clone(),
            source,
        })?;
        Ok(EventLog {
            path,
            file: std::io::BufWriter::new(file),
            started,
            failed: 0,
        })
    }

    fn write(&mut self, kind: &str, mut v: serde_json::Value) {
        if let Some(o) = v.as_object_mut() {
            o.insert("kind".into(), kind.into());
            o.insert("t_s".into(), self.started.elapsed().as_secs_f64().into());
        }
        let r = writeln!(self.file, "{v}").and_then(|_| self.file.flush());
        if let Err(e) = r {
            self.failed += 1;
            tracing::warn!("event log {}: {e}", self.path.display());
        }
    }
}

/// A goal taken into the queue.
#[derive(Debug, Clone)]
struct Queued {
    id: u64,
    task: String,
    seed: u64,
    method: String,
}

/// The goal being run.
#[derive(Debug)]
struct Running {
    goal: Queued,
    prefix: String,
    trace: PathBuf,
    stop: Arc<AtomicBool>,
    step: u32,
    /// Subscribed to the episode's services before it starts.
    watch: Option<EpisodeWatch>,
    /// The reasoning server's outage, while its requests fail.
    outage: Option<Outage>,
    /// The server of the last proposal (0: the primary).
    server: u8,
}

/// The running episode's step and proposal services, as the status reads them (the
/// status reports; the episode's execution thread decides).
struct EpisodeWatch {
    _bus: crate::run::bus::Bus,
    steps: crate::run::bus::Sub<crate::run::bus::StepMsg>,
    proposals: crate::run::bus::Sub<crate::run::bus::ProposalMsg>,
}

/// A run of failed requests of the running episode.
#[derive(Debug)]
struct Outage {
    since: Instant,
    errors: u32,
    server: u8,
    detail: String,
}

impl std::fmt::Debug for EpisodeWatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("EpisodeWatch")
    }
}

struct Job {
    id: u64,
    options: EpisodeOptions,
    stop: Arc<AtomicBool>,
}

struct Done {
    id: u64,
    result: Result<Summary, String>,
}

/// Counters of the status.
#[derive(Debug, Default, Clone, Copy)]
struct Counters {
    done: u64,
    failed: u64,
    rejected: u64,
}

/// The supervisor: services open, worker started, ready to [`Supervisor::run`].
pub struct Supervisor {
    cfg: SuperviseConfig,
    base: EpisodeOptions,
    services: Services,
    server: iceoryx2::port::server::Server<Svc, proto::GoalRequest, (), GoalResponse, ()>,
    status_pub: Publisher<Svc, StatusMsg, ()>,
    result_pub: Publisher<Svc, ResultMsg, ()>,
    run_dir: PathBuf,
    log: EventLog,
    started: Instant,
    queue: VecDeque<Queued>,
    running: Option<Running>,
    next_id: u64,
    counters: Counters,
    degraded: Option<String>,
    /// The episodes' reasoning servers by index (primary first), for status and log.
    servers: Vec<String>,
    metrics: metrics::Metrics,
    metrics_server: Option<metrics::MetricsServer>,
    shutting: Option<Exit>,
    stop: Arc<AtomicBool>,
    jobs: Option<Sender<Job>>,
    done: Receiver<Done>,
    worker: Option<std::thread::JoinHandle<()>>,
    status_seq: u64,
    result_seq: u64,
    last_status: Option<(Status, Instant)>,
    _signals: Option<SignalGuard>,
}

impl std::fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Supervisor")
            .field("prefix", &self.services.prefix())
            .field("run_dir", &self.run_dir)
            .field("queue", &self.queue.len())
            .finish_non_exhaustive()
    }
}

impl Supervisor {
    /// Checks `cfg`, opens the services under `prefix` (refused when another supervisor
    /// serves it), creates the run's trace folder and starts the episode worker.
    pub fn new(cfg: SuperviseConfig, prefix: &str) -> Result<Self, SuperviseError> {
        cfg.validate()?;
        pace_drivers::ipc::quiet_iceoryx2_logs();
        let signals = match SignalHandler::register_multiple_signals(
            &vec![FetchableSignal::Interrupt, FetchableSignal::Terminate],
            &on_signal,
        ) {
            Ok(g) => Some(g),
            Err(e) => {
                // Someone else in this process handles them; the stop flag still works.
                tracing::warn!("signal handlers not registered: {e:?}");
                None
            }
        };
        let services = Services::create(prefix, &format!("pace-supervise-{}", std::process::id()))?;
        let server = services.goal_server()?;
        let status_pub = services.status_pub()?;
        let result_pub = services.result_pub()?;
        let started = Instant::now();
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let run_dir = cfg
            .trace_dir
            .join(format!("run-{unix}-{}", std::process::id()));
        std::fs::create_dir_all(&run_dir).map_err(|source| SuperviseError::TraceDir {
            path: run_dir.clone(),
            source,
        })?;
        // Absolute, so a client in another folder can open the traces it is told of.
        let run_dir = std::fs::canonicalize(&run_dir).unwrap_or(run_dir);
        let mut log = EventLog::create(run_dir.join("supervisor.jsonl"), started)?;
        let (jobs_tx, jobs_rx) = bounded::<Job>(1);
        let (done_tx, done_rx) = bounded::<Done>(1);
        let worker = std::thread::Builder::new()
            .name("pace-supervise-episodes".into())
            .spawn(move || worker(jobs_rx, done_tx))
            .map_err(SuperviseError::Worker)?;
        let metrics_ = metrics::Metrics::new();
        let metrics_server = cfg
            .metrics
            .map(|addr| metrics::MetricsServer::start(addr, metrics_.clone()))
            .transpose()?;
        let base = cfg.episode_options();
        let servers: Vec<String> = std::iter::once(
            base.server
                .clone()
                .unwrap_or_else(|| "the in-process synthetic server".into()),
        )
        .chain(base.fallback_servers.iter().cloned())
        .collect();
        log.write(
            "start",
            json!({
                "prefix": prefix, "pid": std::process::id(),
                "queue_capacity": cfg.queue_capacity, "status_hz": cfg.status_hz,
                "method": base.method, "time_scale": base.time_scale,
                "server": base.server, "servers": servers, "server_outage_s": base.server_outage,
                "actuator": base.actuator, "rt": base.rt,
            }),
        );
        Ok(Supervisor {
            cfg,
            base,
            services,
            server,
            status_pub,
            result_pub,
            run_dir,
            log,
            started,
            queue: VecDeque::new(),
            running: None,
            next_id: 1,
            counters: Counters::default(),
            degraded: None,
            servers,
            metrics: metrics_,
            metrics_server,
            shutting: None,
            stop: Arc::new(AtomicBool::new(false)),
            jobs: Some(jobs_tx),
            done: done_rx,
            worker: Some(worker),
            status_seq: 0,
            result_seq: 0,
            last_status: None,
            _signals: signals,
        })
    }

    /// Dead iceoryx2 nodes (of a killed earlier run) whose stale resources were removed
    /// at start-up.
    pub fn dead_nodes_removed(&self) -> u64 {
        self.services.dead_nodes_removed
    }

    /// The folder of this run's event log and traces.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// Where the metrics endpoint listens, if it is on.
    pub fn metrics_addr(&self) -> Option<std::net::SocketAddr> {
        self.metrics_server
            .as_ref()
            .map(metrics::MetricsServer::addr)
    }

    /// Set to stop the supervisor as SIGTERM does (for programs that embed it).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Serves goals until SIGTERM / SIGINT / [`Supervisor::stop_flag`]: then the running
    /// action is cancelled, queued goals are answered `cancelled`, the traces are flushed
    /// and it returns how it was stopped.
    pub fn run(mut self) -> Exit {
        loop {
            if self.shutting.is_none() {
                let exit = signal_received().or_else(|| {
                    self.stop
                        .load(Ordering::Relaxed)
                        .then_some(Exit::Terminated)
                });
                if let Some(exit) = exit {
                    self.begin_shutdown(exit);
                }
            }
            self.take_requests();
            self.poll_episode();
            if self.shutting.is_none() && self.running.is_none() {
                self.start_next();
            }
            self.publish_status(false);
            if let Some(exit) = self.shutting
                && self.running.is_none()
            {
                self.publish_status(true);
                self.log.write(
                    "stop",
                    json!({"done": self.counters.done, "failed": self.counters.failed,
                           "rejected": self.counters.rejected}),
                );
                // The worker ends when its channel closes.
                self.jobs = None;
                if let Some(w) = self.worker.take() {
                    let _ = w.join();
                }
                return exit;
            }
            std::thread::sleep(POLL);
        }
    }

    fn begin_shutdown(&mut self, exit: Exit) {
        self.shutting = Some(exit);
        let signal = match exit {
            Exit::Terminated => "SIGTERM",
            Exit::Interrupted => "SIGINT",
        };
        self.log.write(
            "shutdown",
            json!({"signal": signal, "running": self.running.as_ref().map(|r| r.goal.id),
                   "queued": self.queue.len()}),
        );
        if let Some(r) = &self.running {
            r.stop.store(true, Ordering::Relaxed);
        }
        while let Some(q) = self.queue.pop_front() {
            self.counters.rejected += 1;
            let r = GoalResult {
                goal_id: q.id,
                outcome: Outcome::Cancelled,
                end: None,
                steps: 0,
                records_omitted: 0,
                detail: "shutting down: the goal was queued and did not run".into(),
                trace: String::new(),
                summary: String::new(),
            };
            self.finish(&q, &r);
        }
        self.publish_status(true);
    }

    /// Answers every waiting request (accepted into the queue, or rejected with why).
    fn take_requests(&mut self) {
        loop {
            let active = match self.server.receive() {
                Ok(Some(a)) => a,
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!("goal intake: {e:?}");
                    return;
                }
            };
            let req = *active.payload();
            let answer = self.admit(&req);
            if active.send_copy(GoalResponse::encode(&answer)).is_err() {
                // The client went away; the goal (if accepted) runs all the same.
                tracing::debug!("goal response not delivered");
            }
            self.publish_status(true);
        }
    }

    fn admit(&mut self, req: &proto::GoalRequest) -> Answer {
        let pid = std::process::id();
        let reject = |s: &mut Self, verdict: Verdict, detail: String, goal: Option<&Goal>| {
            s.counters.rejected += 1;
            s.metrics.rejected(verdict.as_str());
            s.log.write(
                "goal_rejected",
                json!({"verdict": verdict, "detail": detail,
                       "task": goal.map(|g| g.task.clone()), "seed": goal.map(|g| g.seed),
                       "method": goal.and_then(|g| g.method.clone())}),
            );
            Answer {
                verdict,
                client_ref: req.client_ref,
                goal_id: 0,
                ahead: 0,
                pid,
                detail,
            }
        };
        let goal = match req.decode() {
            Ok(g) => g,
            Err(e) => return reject(self, Verdict::Malformed, e.to_string(), None),
        };
        if self.shutting.is_some() {
            return reject(
                self,
                Verdict::ShuttingDown,
                "the supervisor is shutting down".into(),
                Some(&goal),
            );
        }
        let (task, seed, method) = match resolve(&goal, &self.base.method) {
            Ok(x) => x,
            Err((v, d)) => return reject(self, v, d, Some(&goal)),
        };
        if self.queue.len() >= self.cfg.queue_capacity {
            let d = format!(
                "the goal queue is full ({} waiting)",
                self.cfg.queue_capacity
            );
            return reject(self, Verdict::QueueFull, d, Some(&goal));
        }
        let id = self.next_id;
        self.next_id += 1;
        let ahead = (self.queue.len() + usize::from(self.running.is_some())) as u32;
        self.log.write(
            "goal_accepted",
            json!({"goal": id, "task": task, "seed": seed, "method": method, "ahead": ahead}),
        );
        self.queue.push_back(Queued {
            id,
            task,
            seed,
            method,
        });
        Answer {
            verdict: Verdict::Accepted,
            client_ref: req.client_ref,
            goal_id: id,
            ahead,
            pid,
            detail: String::new(),
        }
    }

    fn start_next(&mut self) {
        let Some(q) = self.queue.pop_front() else {
            return;
        };
        let prefix = service_name(self.services.prefix(), &format!("episode/{}", q.id));
        let trace = self.run_dir.join(format!("goal-{}.jsonl", q.id));
        let mut options = self.base.clone();
        options.task = q.task.clone();
        options.seed = q.seed;
        options.method = q.method.clone();
        options.trace = Some(trace.clone());
        options.prefix = Some(prefix.clone());
        options.progress = false;
        // Subscribed before the episode publishes: the status counts its steps.
        let watch = crate::run::bus::Bus::open(&prefix, &format!("pace-supervise-watch-{}", q.id))
            .and_then(|b| {
                Ok(EpisodeWatch {
                    steps: b.step_sub()?,
                    proposals: b.proposal_sub()?,
                    _bus: b,
                })
            })
            .map_err(|e| tracing::warn!("status will not follow the episode: {e}"))
            .ok();
        let stop = Arc::new(AtomicBool::new(false));
        self.log.write(
            "goal_started",
            json!({"goal": q.id, "task": q.task, "seed": q.seed, "method": q.method,
                   "episode_prefix": prefix, "trace": trace}),
        );
        let job = Job {
            id: q.id,
            options,
            stop: stop.clone(),
        };
        let sent = self.jobs.as_ref().is_some_and(|j| j.send(job).is_ok());
        self.running = Some(Running {
            goal: q,
            prefix,
            trace,
            stop,
            step: 0,
            watch,
            outage: None,
            server: 0,
        });
        if !sent {
            // The worker is gone (it never panics: episodes run under catch_unwind).
            self.complete(Done {
                id: self.running.as_ref().map_or(0, |r| r.goal.id),
                result: Err("the episode worker is not running".into()),
            });
        }
        self.publish_status(true);
    }

    fn poll_episode(&mut self) {
        let mut changed = false;
        if let Some(r) = &mut self.running
            && let Some(w) = &mut r.watch
        {
            while let Some(e) = w.steps.take() {
                if let ExecEvent::Step(s) = e {
                    r.step = r.step.max(s.step);
                }
            }
            let mut seen = Vec::new();
            while let Some(p) = w.proposals.take() {
                seen.push(p);
            }
            for p in &seen {
                if let Some((kind, v)) = follow_server(r, p, &self.servers) {
                    if kind == "server_outage" {
                        self.metrics.outage();
                    }
                    self.log.write(kind, v);
                    changed = true;
                }
            }
        }
        if changed {
            self.publish_status(true);
        }
        match self.done.try_recv() {
            Ok(d) => self.complete(d),
            Err(TryRecvError::Empty) => {}
            Err(TryRecvError::Disconnected) => {
                if let Some(r) = &self.running {
                    let id = r.goal.id;
                    self.complete(Done {
                        id,
                        result: Err("the episode worker stopped".into()),
                    });
                }
            }
        }
    }

    fn complete(&mut self, d: Done) {
        let Some(run) = self.running.take() else {
            return;
        };
        debug_assert_eq!(run.goal.id, d.id);
        let trace = run.trace.display().to_string();
        let r = match d.result {
            Ok(s) => {
                self.degraded = None;
                self.metrics.episode(&s);
                if s.success {
                    self.counters.done += 1;
                } else {
                    self.counters.failed += 1;
                }
                let (summary, omitted) = summary_json(&s);
                GoalResult {
                    goal_id: d.id,
                    outcome: if s.success {
                        Outcome::Succeeded
                    } else {
                        Outcome::Failed
                    },
                    end: Some(s.end),
                    steps: s.steps,
                    records_omitted: omitted,
                    detail: s.end_detail.clone().unwrap_or_default(),
                    trace,
                    summary,
                }
            }
            Err(e) => {
                self.counters.failed += 1;
                self.degraded = Some(format!("goal {} could not run: {e}", d.id));
                GoalResult {
                    goal_id: d.id,
                    outcome: Outcome::CouldNotRun,
                    end: None,
                    steps: 0,
                    records_omitted: 0,
                    detail: e,
                    trace,
                    summary: String::new(),
                }
            }
        };
        self.finish(&run.goal, &r);
        self.publish_status(true);
    }

    /// Logs a goal's end and publishes its result.
    fn finish(&mut self, q: &Queued, r: &GoalResult) {
        self.metrics.goal_ended(r.outcome.as_str());
        self.log.write(
            "goal_finished",
            json!({"goal": q.id, "task": q.task, "seed": q.seed, "method": q.method,
                   "outcome": r.outcome, "end": r.end, "steps": r.steps,
                   "detail": r.detail, "trace": r.trace}),
        );
        let mut m = match ResultMsg::encode(r) {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("result of goal {}: {e}", q.id);
                let short = GoalResult {
                    detail: format!("result not publishable: {e}"),
                    summary: String::new(),
                    trace: String::new(),
                    ..r.clone()
                };
                match ResultMsg::encode(&short) {
                    Ok(m) => m,
                    Err(_) => return,
                }
            }
        };
        self.result_seq += 1;
        m.seq = self.result_seq;
        if let Err(e) = self.result_pub.send_copy(*m) {
            tracing::warn!("result of goal {} not published: {e:?}", q.id);
        }
    }

    fn status(&self) -> Status {
        let (state, detail) = match (&self.shutting, &self.running, &self.degraded) {
            (Some(_), Some(_), _) => (
                State::SafeStop,
                "stopping: cancelling the running action".to_owned(),
            ),
            (Some(_), None, _) => (State::ShuttingDown, String::new()),
            (None, Some(r), _) => match &r.outage {
                Some(o) => (
                    State::Degraded,
                    format!(
                        "goal {} paused at step {}: reasoning server {} ({}) failing for {:.1} s ({} in a row): {}; retrying, nothing dispatched",
                        r.goal.id,
                        r.step,
                        o.server,
                        server_name(&self.servers, o.server),
                        o.since.elapsed().as_secs_f64(),
                        o.errors,
                        o.detail
                    ),
                ),
                None if r.server != 0 => (
                    State::Running,
                    format!(
                        "on fallback reasoning server {} ({})",
                        r.server,
                        server_name(&self.servers, r.server)
                    ),
                ),
                None => (State::Running, String::new()),
            },
            (None, None, Some(why)) => (State::Degraded, why.clone()),
            (None, None, None) => (State::Idle, String::new()),
        };
        let detail = if detail.is_empty() {
            if self.log.failed > 0 {
                format!("event log: {} records not written", self.log.failed)
            } else {
                self.run_dir.display().to_string()
            }
        } else {
            detail
        };
        let r = self.running.as_ref();
        Status {
            state,
            pid: std::process::id(),
            goal_id: r.map_or(0, |r| r.goal.id),
            task: r.map(|r| r.goal.task.clone()).unwrap_or_default(),
            method: r.map(|r| r.goal.method.clone()).unwrap_or_default(),
            step: r.map_or(0, |r| r.step),
            episode_prefix: r.map(|r| r.prefix.clone()).unwrap_or_default(),
            queue_len: self.queue.len() as u32,
            queue_capacity: self.cfg.queue_capacity as u32,
            done: self.counters.done,
            failed: self.counters.failed,
            rejected: self.counters.rejected,
            uptime_s: 0.0,
            period_s: 1.0 / self.cfg.status_hz,
            seq: 0,
            detail,
        }
    }

    /// Publishes the status when it changed, when the heartbeat period has passed, or
    /// when `now`.
    fn publish_status(&mut self, now: bool) {
        let s = self.status();
        self.metrics.status(s.state.as_str(), self.queue.len());
        let period = Duration::from_secs_f64(1.0 / self.cfg.status_hz);
        let due = match &self.last_status {
            None => true,
            Some((last, at)) => now || *last != s || at.elapsed() >= period,
        };
        if !due {
            return;
        }
        self.status_seq += 1;
        let mut m = StatusMsg::encode(&Status {
            uptime_s: self.started.elapsed().as_secs_f64(),
            seq: self.status_seq,
            ..s.clone()
        });
        m.sent_ns = MonotonicClock.now().0;
        if let Err(e) = self.status_pub.send_copy(m) {
            tracing::debug!("status not published: {e:?}");
        }
        self.last_status = Some((s, Instant::now()));
    }
}

/// The summary as `pace run --json` prints it, without its step records if they do not
/// fit the result message (how many were left out).
fn summary_json(s: &Summary) -> (String, u32) {
    let full = serde_json::to_string(s).unwrap_or_default();
    if full.len() <= proto::SUMMARY_BYTES {
        return (full, 0);
    }
    let short = Summary {
        records: Vec::new(),
        ..s.clone()
    };
    (
        serde_json::to_string(&short).unwrap_or_default(),
        s.records.len() as u32,
    )
}

/// The task's full name, the seed and the method of `g`, or why the goal is rejected
/// (the intake's checks after decoding; public for the `goal_decode` fuzz target).
pub fn resolve(g: &Goal, default_method: &str) -> Result<(String, u64, String), (Verdict, String)> {
    let dataset = match (&g.dataset, g.task.split_once('/')) {
        (Some(d), _) => d.clone(),
        (None, Some((d, _))) => d.to_owned(),
        (None, None) => "synchronous".to_owned(),
    };
    if dataset != "synchronous" && dataset != "asynchronous" {
        return Err((
            Verdict::UnknownDataset,
            format!("unknown dataset {dataset} (synchronous or asynchronous)"),
        ));
    }
    let found = crate::eval::suite::instances(&dataset, std::slice::from_ref(&g.task), &[])
        .map_err(|e| (Verdict::UnknownTask, e))?;
    let Some((task, seeds)) = found.into_iter().next() else {
        return Err((Verdict::UnknownTask, format!("unknown task {}", g.task)));
    };
    if !seeds.contains(&g.seed) {
        return Err((
            Verdict::UnknownSeed,
            format!(
                "task {task} has no instance with seed {} (seeds {seeds:?})",
                g.seed
            ),
        ));
    }
    let method = g
        .method
        .clone()
        .unwrap_or_else(|| default_method.to_owned());
    if MethodConfig::preset(&method).is_none() {
        return Err((
            Verdict::UnknownMethod,
            format!(
                "unknown method {method} (one of {})",
                crate::config::PRESETS.join(", ")
            ),
        ));
    }
    Ok((task, g.seed, method))
}

/// The episode worker: one episode at a time, a panic reported as the goal's error.
fn worker(jobs: Receiver<Job>, done: Sender<Done>) {
    for job in jobs {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            crate::episode::run_with_stop(&job.options, Some(job.stop.clone()))
        }));
        let result = match r {
            Ok(Ok(s)) => Ok(s),
            Ok(Err(e)) => Err(e.to_string()),
            Err(_) => Err("the episode panicked".to_owned()),
        };
        // The episode's threads freed their memory in whatever arena they had; give the
        // free pages back before the next one (bench/SOAK.md: without it the RSS grows).
        pace_drivers::rt::trim_heap();
        if done.send(Done { id: job.id, result }).is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(task: &str, seed: u64, method: Option<&str>, dataset: Option<&str>) -> Goal {
        Goal {
            task: task.into(),
            seed,
            method: method.map(Into::into),
            dataset: dataset.map(Into::into),
            client_ref: 0,
        }
    }

    #[test]
    fn goals_resolve_or_are_rejected_with_the_reason() {
        let ok = resolve(&goal("0_cheese_sandwich", 84, None, None), "pace").unwrap();
        assert_eq!(
            ok,
            ("synchronous/0_cheese_sandwich".into(), 84, "pace".into())
        );
        let ok = resolve(&goal("synchronous/0", 42, Some("react"), None), "pace").unwrap();
        assert_eq!(ok.0, "synchronous/0_cheese_sandwich");
        assert_eq!(ok.2, "react");
        let v = |g: Goal| resolve(&g, "pace").unwrap_err().0;
        assert_eq!(
            v(goal("no_such_task", 42, None, None)),
            Verdict::UnknownTask
        );
        assert_eq!(
            v(goal("0_cheese_sandwich", 43, None, None)),
            Verdict::UnknownSeed
        );
        assert_eq!(
            v(goal("0_cheese_sandwich", 42, Some("nope"), None)),
            Verdict::UnknownMethod
        );
        assert_eq!(
            v(goal("0_cheese_sandwich", 42, None, Some("weekly"))),
            Verdict::UnknownDataset
        );
        assert_eq!(
            v(goal(
                "asynchronous/0_cheese_sandwich",
                42,
                None,
                Some("synchronous")
            )),
            Verdict::UnknownTask
        );
    }
}
