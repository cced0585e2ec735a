//! The Interleaved Think-Act loop behind `pace run`.
//!
//! Threads (DESIGN.md section 3), each with its own iceoryx2 node on the run's services
//! ([`bus`]):
//! - **execution** ([`exec`], core 0, the real-time policy applied): the drivers'
//!   [`CycleEngine`](pace_drivers::cycle::CycleEngine) at 1 kHz drives the actuator
//!   (in-process simulated, or an external process over iceoryx2), checks speculation at
//!   hand-over, dispatches validated proposals and publishes budget grants. No allocation
//!   after start-up; never waits for another thread.
//! - **reasoning** ([`reasoner`], core 1): the bridge session; grant in, proposal out.
//! - **watchdog** ([`watchdog`], core 0 one `SCHED_FIFO` priority below execution): deadline
//!   cuts, superseded-thought cuts, gap misses.
//! - **recorder** ([`recorder`]): the JSONL trace and the progress lines.
//! - the calling thread supervises: it turns Ctrl-C (SIGINT/SIGTERM, caught by iceoryx2)
//!   into a stop request, joins everything and builds the [`Summary`].

pub mod bus;
pub mod exec;
pub mod reasoner;
pub mod recorder;
pub mod watchdog;

use iceoryx2_bb_container::string::String as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crossbeam_channel::{RecvTimeoutError, bounded};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::ipc::{ClientConfig, Iceoryx2Actuator};
use pace_drivers::rt::{RtConfig, RtPolicy};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MonotonicClock, Nanos};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::SimWorld;
use pace_llm_bridge::{ServerConfig, Template};
use pace_sim::Problem;
use serde::Serialize;

use crate::config::MethodConfig;
use exec::{End, ExecConfig, ExecOutcome};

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
    /// The reasoning server.
    pub server: ServerConfig,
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
}

impl RunSpec {
    /// A run of `method` on `problem` against `server`, simulated actuator, no trace.
    pub fn new(problem: Arc<Problem>, method: MethodConfig, server: ServerConfig) -> Self {
        RunSpec {
            problem,
            method,
            time_scale: 0.05,
            server,
            template: Template::ChatMl,
            progress: false,
            trace: None,
            actuator: ActuatorChoice::Simulated(Default::default()),
            rt: RtPolicy::Off,
            prefix: None,
            stop: None,
            exec_hook: None,
        }
    }
}

/// One executed step.
#[derive(Debug, Clone, Serialize)]
pub struct StepRecord {
    /// Step index.
    pub step: u32,
    /// Action text.
    pub action: String,
    /// Thinking time of the accepted thought (all tries of the step), nominal s.
    pub think_s: f64,
    /// Execution time, nominal s.
    pub exec_s: f64,
    /// Idle time of the actuator before this step started, nominal s.
    pub gap_s: f64,
    /// Cause of the gap, if any.
    pub gap_cause: Option<String>,
    /// Thinking tokens used / soft / hard budget of the accepted thought.
    pub tokens: u32,
    /// Soft budget.
    pub soft: u32,
    /// Hard budget.
    pub hard: u32,
    /// Alpha of the grant.
    pub alpha: f64,
    /// Whether the thought was cut (hard budget or deadline).
    pub cut: bool,
    /// How the accepted thought ended (bridge `StopReason`).
    pub stop_reason: String,
    /// Rejected proposals before this one.
    pub rejected: u32,
    /// Start of the accepted thought, nominal s since the run's start.
    pub think_start_s: f64,
    /// End of the accepted thought (answer parsed), nominal s since the run's start.
    pub think_end_s: f64,
    /// Start of execution, nominal s since the run's start.
    pub start_s: f64,
    /// End of execution, nominal s since the run's start.
    pub end_s: f64,
    /// How the action ended: succeeded, failed or cancelled.
    pub outcome: String,
    /// Action end to this dispatch when the proposal was ready at that end, us (0: it
    /// was not ready).
    pub handover_us: f64,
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
    /// Rejected (invalid) proposals.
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
    /// Server errors (retried; the episode ends after 3 in a row).
    pub server_errors: u32,
    /// Execution cycles that overran their period.
    pub cycle_overruns: u64,
    /// Actions that ended more than one execution period after their expected end
    /// (actuator deadline misses).
    pub actuator_late_ends: u32,
    /// How late actions ended (actual minus expected end), microseconds.
    pub end_lateness_us: Jitter,
    /// Trace samples lost to overflow (0 expected).
    pub trace_lost: u64,
    /// The run's iceoryx2 service prefix.
    pub prefix: String,
    /// Time scale.
    pub time_scale: f64,
    /// Method name.
    pub method: String,
    /// Instance.
    pub instance: String,
    /// Why the episode ended.
    pub end: String,
    /// Per-step records.
    pub records: Vec<StepRecord>,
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

/// Idle time below this (nominal s), or below two execution periods (2 ms wall), is
/// hand-over latency, not a gap miss.
pub const GAP_EPS_S: f64 = 0.01;

/// The execution thread's cycle period (1 kHz).
pub const PERIOD: Nanos = Nanos::from_millis(1);

/// `SCHED_FIFO` priority of the execution thread (the watchdog runs one below it).
pub const EXEC_FIFO_PRIORITY: i32 = 80;
/// `SCHED_FIFO` priority of the watchdog.
pub const WATCHDOG_FIFO_PRIORITY: i32 = 79;

/// A wait between two thinking tokens longer than this (nominal s) is a server stall:
/// about 40 tokens' time at the paper's 150 tokens/s.
pub const STALL_LIMIT_S: f64 = 0.25;

/// Consecutive server errors after which the episode ends (each is retried with a fresh
/// request before).
pub const MAX_SERVER_ERRORS: u32 = 3;

fn join<T>(h: std::thread::JoinHandle<T>, what: &str) -> Result<T, String> {
    h.join().map_err(|_| format!("the {what} thread panicked"))
}

/// How long the supervisor waits for a thread to stop after the episode ended.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(30);

/// Joins `h` if it stops within [`STOP_TIMEOUT`]; a thread that does not is reported
/// (and left to the process's exit) instead of hanging the caller.
fn join_within<T>(h: std::thread::JoinHandle<T>, what: &str) -> Result<T, String> {
    let until = std::time::Instant::now() + STOP_TIMEOUT;
    while !h.is_finished() {
        if std::time::Instant::now() > until {
            return Err(format!(
                "the {what} thread did not stop within {} s of the episode's end",
                STOP_TIMEOUT.as_secs()
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    join(h, what)
}

/// Runs one episode: starts the recorder, reasoning, watchdog and execution threads on
/// a fresh set of services, supervises them until the episode ends (goal, step limit,
/// exhausted proposals, a fatal error, Ctrl-C / [`RunSpec::stop`]) and returns the
/// summary. On Ctrl-C the summary's `end` is `interrupted` and the running action was
/// cancelled.
pub fn run_episode(spec: &RunSpec) -> Result<Summary, String> {
    if !(spec.time_scale.is_finite() && spec.time_scale > 0.0) {
        return Err("the time scale must be > 0".into());
    }
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let prefix = spec.prefix.clone().unwrap_or_else(bus::fresh_prefix);
    let p = spec.problem.clone();
    let m = &spec.method;
    let limit = p
        .step_limit()
        .map(|l| ((l as f64 / 1.5) * m.step_limit_factor).round() as u32)
        .unwrap_or(100)
        .max(1);
    let stop = spec
        .stop
        .clone()
        .unwrap_or_else(|| Arc::new(AtomicBool::new(false)));
    let supervisor = bus::Bus::open(&prefix, "pace-supervisor").map_err(|e| e.to_string())?;
    // Held for the whole run: a stop grant published here must outlive its readers' reads.
    let mut stop_pub = supervisor.grant_pub().map_err(|e| e.to_string())?;
    let stop_notifier = supervisor.grant_notifier().map_err(|e| e.to_string())?;
    let t0 = MonotonicClock.now();
    let trace_file = match &spec.trace {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::File::create(path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?,
        )),
        None => None,
    };

    // The recorder first: it must be subscribed before anything is published.
    let recorder_stop = Arc::new(AtomicBool::new(false));
    let (rec_ready_tx, rec_ready) = bounded::<Result<(), String>>(1);
    let recorder = {
        let (prefix, stop, scale, progress) = (
            prefix.clone(),
            recorder_stop.clone(),
            spec.time_scale,
            spec.progress,
        );
        std::thread::Builder::new()
            .name("pace-recorder".into())
            .spawn(move || -> Result<u64, String> {
                let setup = bus::Bus::open(&prefix, "pace-recorder")
                    .and_then(|b| recorder::Recorder::new(&b, t0.0, scale, true).map(|r| (b, r)));
                let (_bus, rec) = match setup {
                    Ok(x) => {
                        let _ = rec_ready_tx.send(Ok(()));
                        x
                    }
                    Err(e) => {
                        let _ = rec_ready_tx.send(Err(e.to_string()));
                        return Err(e.to_string());
                    }
                };
                recorder::run(rec, trace_file, progress, &stop).map_err(|e| format!("trace: {e}"))
            })
            .map_err(|e| e.to_string())?
    };
    rec_ready
        .recv()
        .map_err(|_| "the recorder thread ended".to_string())??;

    let (cut_tx, cut_rx) = bounded(1);
    let reasoning = {
        let cfg = reasoner::ReasonConfig {
            problem: p.clone(),
            method: m.clone(),
            server: spec.server.clone(),
            template: spec.template,
        };
        let (prefix, rt) = (prefix.clone(), spec.rt);
        std::thread::Builder::new()
            .name("pace-reasoning".into())
            .spawn(move || {
                let pin = RtConfig {
                    core: 1,
                    pin: if rt == RtPolicy::Off {
                        RtPolicy::Off
                    } else {
                        RtPolicy::Warn
                    },
                    ..RtConfig::default()
                };
                let _ = pace_drivers::rt::apply(&pin);
                let bus = match bus::Bus::open(&prefix, "pace-reasoning") {
                    Ok(b) => b,
                    Err(e) => {
                        let _ = cut_tx.send(Err(e.to_string()));
                        return Err(e.to_string());
                    }
                };
                reasoner::run(&cfg, &bus, cut_tx)
            })
            .map_err(|e| e.to_string())?
    };
    let cutter = match cut_rx.recv() {
        Ok(Ok(c)) => c,
        Ok(Err(e)) => {
            recorder_stop.store(true, Ordering::Relaxed);
            let _ = join(reasoning, "reasoning");
            let _ = join(recorder, "recorder");
            return Err(e);
        }
        Err(_) => return Err("the reasoning thread ended at start".into()),
    };

    let (wd_ready_tx, wd_ready) = bounded::<Result<(), String>>(1);
    let watchdog = {
        let (prefix, rt) = (prefix.clone(), spec.rt);
        let cfg = watchdog::WatchdogConfig {
            stall_limit: Nanos::from_secs_f64(STALL_LIMIT_S * spec.time_scale),
            cut_latency_limit: Nanos::from_millis(1),
        };
        std::thread::Builder::new()
            .name("pace-watchdog".into())
            .spawn(move || {
                // The watchdog shares the execution thread's core, one priority below it:
                // a cut must not wait behind ordinary threads under load.
                let rt_cfg = RtConfig {
                    core: 0,
                    pin: rt,
                    fifo: rt,
                    fifo_priority: WATCHDOG_FIFO_PRIORITY,
                    mlockall: RtPolicy::Off,
                };
                let bus = pace_drivers::rt::apply(&rt_cfg)
                    .map_err(|e| format!("watchdog real-time policy (strict): {e}"))
                    .and_then(|_| {
                        bus::Bus::open(&prefix, "pace-watchdog").map_err(|e| e.to_string())
                    });
                match bus {
                    Ok(b) => watchdog::run(cfg, &b, cutter, wd_ready_tx).map_err(|e| e.to_string()),
                    Err(e) => {
                        let _ = wd_ready_tx.send(Err(e.clone()));
                        Err(e)
                    }
                }
            })
            .map_err(|e| e.to_string())?
    };
    wd_ready
        .recv()
        .map_err(|_| "the watchdog thread ended at start".to_string())??;

    let exec_cfg = ExecConfig {
        problem: p.clone(),
        method: m.clone(),
        time_scale: spec.time_scale,
        limit,
        prefix: prefix.clone(),
        period: PERIOD,
        time_limit: Nanos::from_secs_f64(36_000.0 * spec.time_scale + 120.0),
        max_server_errors: MAX_SERVER_ERRORS,
    };
    let (exec_tx, exec_rx) = bounded::<Result<ExecOutcome, String>>(1);
    let execution = {
        let (stop, actuator, rt, scale, hook) = (
            stop.clone(),
            spec.actuator.clone(),
            spec.rt,
            spec.time_scale,
            spec.exec_hook,
        );
        std::thread::Builder::new()
            .name("pace-exec".into())
            .spawn(move || {
                let r = (|| {
                    let report = pace_drivers::rt::apply(&RtConfig::all(rt, 0, EXEC_FIFO_PRIORITY))
                        .map_err(|e| format!("real-time policy (strict): {e}"))?;
                    if report.degraded() {
                        tracing::warn!("execution thread runs degraded: {report:?}");
                    }
                    let bus =
                        bus::Bus::open(&exec_cfg.prefix, "pace-exec").map_err(|e| e.to_string())?;
                    match actuator {
                        ActuatorChoice::Simulated(faults) => {
                            let world = SimWorld::new(exec_cfg.problem.clone());
                            let mut initial = exec_cfg.problem.initial_state();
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
                            exec::run(&exec_cfg, act, &stop, &bus, hook).map_err(|e| e.to_string())
                        }
                        ActuatorChoice::External {
                            prefix,
                            connect_timeout,
                        } => {
                            let mut c = ClientConfig::new(&prefix);
                            c.connect_timeout = Nanos(connect_timeout.as_nanos() as u64);
                            let act = Iceoryx2Actuator::connect(c)
                                .map_err(|e| format!("external actuator: {e}"))?;
                            exec::run(&exec_cfg, act, &stop, &bus, hook).map_err(|e| e.to_string())
                        }
                    }
                })();
                let failed = r.is_err();
                let _ = exec_tx.send(r);
                failed
            })
            .map_err(|e| e.to_string())?
    };

    // Supervise: Ctrl-C (iceoryx2 catches SIGINT/SIGTERM; the node reports it) stops the
    // episode; the execution thread cancels the running action.
    let outcome = loop {
        match exec_rx.recv_timeout(Duration::from_millis(10)) {
            Ok(r) => break r,
            Err(RecvTimeoutError::Timeout) => {
                if supervisor.node().wait(Duration::ZERO).is_err() {
                    tracing::warn!("stop requested: ending the episode");
                    stop.store(true, Ordering::Relaxed);
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                break Err("the execution thread panicked".into());
            }
        }
    };
    let exec_failed_at_start = join(execution, "execution")?;
    if exec_failed_at_start {
        // No stop grant was published: end the others through the bus ourselves.
        let mut msg = bus::GrantMsg::zeroed();
        msg.reason = bus::GrantReason::Stop as u32;
        stop_pub.send(&mut msg);
        let _ = stop_notifier.notify();
        recorder_stop.store(true, Ordering::Relaxed);
    }
    let wd = join_within(watchdog, "watchdog")?;
    let rs = join_within(reasoning, "reasoning")?;
    // The recorder ends after the episode-end record; make sure it does.
    let rec_deadline = std::time::Instant::now() + Duration::from_secs(2);
    while !recorder.is_finished() && std::time::Instant::now() < rec_deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    recorder_stop.store(true, Ordering::Relaxed);
    let trace_lost = join(recorder, "recorder")?;
    let outcome = outcome?;
    let wd = wd?;
    if let Err(e) = rs {
        tracing::warn!("reasoning thread: {e}");
    }
    let s = summarize(
        spec,
        &prefix,
        outcome,
        &wd,
        *trace_lost.as_ref().unwrap_or(&0),
    );
    if let Some(path) = &spec.trace {
        let mut v = serde_json::to_value(&s).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("records");
            o.insert("kind".into(), "summary".into());
        }
        use std::io::Write as _;
        std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .and_then(|mut f| writeln!(f, "{v}"))
            .map_err(|e| format!("trace {}: {e}", path.display()))?;
        trace_lost?;
    }
    Ok(s)
}

fn summarize(
    spec: &RunSpec,
    prefix: &str,
    o: ExecOutcome,
    wd: &watchdog::WatchdogStats,
    trace_lost: u64,
) -> Summary {
    let p = &spec.problem;
    let m = &spec.method;
    let scale = spec.time_scale;
    let nom = |ns: u64| ns as f64 / 1e9 / scale;
    let since = |ns: u64| nom(ns.saturating_sub(o.t0.0));
    let gap_eps = GAP_EPS_S.max(0.002 / scale);
    let records: Vec<StepRecord> = o
        .records
        .iter()
        .map(|slot| {
            let s = &slot.msg;
            let gap_s = nom(s.gap_ns);
            let cause = bus::GapCause::from_code(slot.cause).map(|c| c.name());
            StepRecord {
                step: s.step,
                action: s.action.as_str().to_string(),
                think_s: nom(s.think_ns),
                exec_s: if s.end_ns > 0 {
                    nom(s.end_ns.saturating_sub(s.start_ns))
                } else {
                    0.0
                },
                gap_s,
                gap_cause: (gap_s > gap_eps && s.step > 0).then(|| {
                    cause
                        .unwrap_or(if m.pipelined() {
                            "unattributed"
                        } else {
                            "serial"
                        })
                        .to_string()
                }),
                tokens: s.tokens,
                soft: s.soft,
                hard: s.hard,
                alpha: s.alpha,
                cut: s.cut != 0,
                stop_reason: bus::stop_name(s.stop).to_string(),
                rejected: s.rejected,
                think_start_s: since(s.think_start_ns),
                think_end_s: since(s.think_end_ns),
                start_s: since(s.start_ns),
                end_s: if s.end_ns > 0 { since(s.end_ns) } else { 0.0 },
                outcome: match s.outcome {
                    1 => "succeeded",
                    2 => "failed",
                    3 => "cancelled",
                    _ => "running",
                }
                .to_string(),
                handover_us: s.handover_ns as f64 / 1e3,
            }
        })
        .collect();
    let think_s: f64 = records.iter().map(|r| r.think_s).sum();
    let exec_s: f64 = records.iter().map(|r| r.exec_s).sum();
    let gap_s: f64 = records.iter().skip(1).map(|r| r.gap_s).sum();
    let mut model_t = 0.0;
    let mut hidden = 0.0;
    for (i, r) in records.iter().enumerate() {
        if i == 0 || !m.pipelined() {
            model_t += r.think_s;
        } else {
            let prev = records[i - 1].exec_s;
            model_t += r.think_s.max(prev);
            hidden += r.think_s.min(prev);
        }
        if !m.pipelined() || i + 1 == records.len() {
            model_t += r.exec_s;
        }
    }
    let lat = o.cycle.latency;
    let mut lateness = LatencyHistogram::new();
    let mut late_ends = 0u32;
    for slot in o.records.iter().filter(|r| r.msg.end_ns > 0) {
        let late = slot.msg.end_ns.saturating_sub(slot.msg.expected_end_ns);
        lateness.record(Nanos(late));
        if late > PERIOD.0 {
            late_ends += 1;
        }
    }
    Summary {
        success: o.success,
        steps: records.len() as u32,
        think_s,
        exec_s,
        gap_s,
        pipeline_measured_s: since(o.last_end.0),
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
        cycle_overruns: o.cycle.overruns,
        actuator_late_ends: late_ends,
        end_lateness_us: Jitter::of(&lateness),
        trace_lost,
        prefix: prefix.to_string(),
        time_scale: scale,
        method: m.name.clone(),
        instance: format!(
            "{} seed {}",
            p.task().unwrap_or("?"),
            p.seed().map(|s| s.to_string()).unwrap_or_default()
        ),
        end: match &o.end {
            End::Fatal(e) => e.clone(),
            e => e.describe(),
        },
        records,
    }
}
