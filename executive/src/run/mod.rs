//! The Interleaved Think-Act loop (first version).
//!
//! Threads: the calling thread is the **execution thread**: a 1 kHz loop on absolute
//! deadlines that polls the simulated actuator, hands validated proposals over, and only
//! ever `try_recv`s from the reasoning thread (it never blocks on it). The **reasoning
//! thread** owns the bridge [`Session`] and thinks about one job at a time. The deadline
//! cut is the bridge's own deadline (`ThinkRequest::deadline` = the running action's end
//! minus the answer margin); there is no separate watchdog thread yet.
//!
//! Channels: crossbeam bounded channels (not iceoryx2 yet). Jobs: capacity 1, the
//! execution thread sends a job only when the reasoning thread is idle (it tracks the one
//! outstanding job), so a send never finds the channel full; proposals: capacity 4, one
//! per job, so the reasoning thread's send never blocks for long.

use crate::budget::{BudgetAllocator, Grant};
use crate::config::MethodConfig;
use crate::prompt::{self, History, PromptParts};
use crossbeam_channel::{Receiver, Sender, TryRecvError, bounded};
use pace_drivers::api::{Actuator, ActuatorStatus};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, command_for};
use pace_llm_bridge::{Delimiters, ServerConfig, Session, StopReason, Template, ThinkRequest};
use pace_sim::{Problem, State};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    /// JSONL trace sink, if any.
    pub trace: Option<crate::trace::TraceSink>,
    /// Actuator fault injection (failed actions leave the world unchanged).
    pub faults: pace_drivers::timeline::FaultPlan,
    /// Real-time policy of the execution thread.
    pub rt: pace_drivers::rt::RtPolicy,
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

/// Wake-up latency percentiles in microseconds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Jitter {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// The step on the actuator: (step, action text, predicted state, grant, tokens, cut,
/// think seconds, rejected proposals, stop reason, accepted thought's start/end).
type RunningStep = (
    u32,
    String,
    State,
    Grant,
    u32,
    bool,
    f64,
    u32,
    String,
    (f64, f64),
);

/// Idle time below this (nominal s), or below two execution periods (2 ms wall), is
/// hand-over latency, not a gap miss.
pub const GAP_EPS_S: f64 = 0.01;

struct Job {
    id: u64,
    state: State,
    grant: Grant,
    deadline: Option<Instant>,
    history: Option<History>,
    feedback: Option<String>,
}

struct Proposal {
    id: u64,
    answer: String,
    thinking: String,
    tokens: u32,
    cut: bool,
    cut_reason: String,
    started: Instant,
    ended: Instant,
    error: Option<String>,
    live_v: Option<f64>,
}

fn reasoning_thread(
    problem: Arc<Problem>,
    method: MethodConfig,
    server: ServerConfig,
    template: Template,
    jobs: Receiver<Job>,
    out: Sender<Proposal>,
    cutter_out: Sender<pace_llm_bridge::Cutter>,
) {
    let mut session = match Session::new(server) {
        Ok(s) => s,
        Err(e) => {
            let now = Instant::now();
            let _ = out.send(Proposal {
                id: 0,
                answer: String::new(),
                thinking: String::new(),
                tokens: 0,
                cut: false,
                cut_reason: String::new(),
                started: now,
                ended: now,
                error: Some(e.to_string()),
                live_v: None,
            });
            return;
        }
    };
    // The execution side cuts a running thought when the episode ends.
    let _ = cutter_out.try_send(session.cutter());
    drop(cutter_out);
    let speed = session.speed();
    let delims = Delimiters::default();
    while let Ok(job) = jobs.recv() {
        let obs = problem.state_text(&job.state);
        let valid = problem.valid_action_texts(&job.state);
        let budget_text = job.grant.tier.instruction(job.grant.soft);
        let user = prompt::user_message(&PromptParts {
            goal: problem.goal_description(),
            observation: &obs,
            valid_actions: &valid,
            history: job.history.as_ref(),
            feedback: job.feedback.as_deref(),
            budget_text: (method.thinking && method.control.soft()).then_some(&budget_text),
        });
        // Non-thinking methods get no thinking block at all.
        let tpl = if method.thinking {
            template
        } else {
            Template::Plain
        };
        let text = tpl.apply(Some(prompt::SYSTEM), &user, &delims);
        let hard = if !method.thinking {
            0
        } else if method.control.hard() {
            job.grant.hard.min(method.max_think_tokens)
        } else {
            method.max_think_tokens
        };
        let mut req = ThinkRequest::new(text, hard);
        req.thinking = method.thinking && tpl.thinks() && hard > 0;
        req.soft_budget = job.grant.soft;
        req.c_output = method.budget.c_output;
        req.answer_stop = vec!["\n".into()];
        req.deadline = if method.control.hard() {
            job.deadline
        } else {
            None
        };
        let started = Instant::now();
        let r = session.think(&req);
        let ended = Instant::now();
        let snap = speed.snapshot();
        let live_v = (snap.samples > 0).then_some(snap.tokens_per_s);
        let p = match r {
            Ok(o) => Proposal {
                id: job.id,
                cut: matches!(
                    o.stop_reason,
                    StopReason::HardBudget | StopReason::DeadlineCut | StopReason::Cut
                ),
                cut_reason: format!("{:?}", o.stop_reason),
                answer: o.answer,
                thinking: o.thinking,
                tokens: o.thinking_tokens,
                started,
                ended,
                error: None,
                live_v,
            },
            Err(e) => Proposal {
                id: job.id,
                answer: String::new(),
                thinking: String::new(),
                tokens: 0,
                cut: false,
                cut_reason: String::new(),
                started,
                ended,
                error: Some(e.to_string()),
                live_v,
            },
        };
        if out.send(p).is_err() {
            return;
        }
    }
}

fn percentile(sorted: &[u64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i] as f64 / 1000.0
}

/// Runs one episode on a dedicated execution thread (`pace-exec`, with the real-time
/// policy `spec.rt` applied to it: pinned to core 0, `SCHED_FIFO` 80, `mlockall`);
/// returns the summary.
pub fn run_episode(spec: &RunSpec) -> Result<Summary, String> {
    std::thread::scope(|sc| {
        let h = std::thread::Builder::new()
            .name("pace-exec".into())
            .spawn_scoped(sc, || {
                let report =
                    pace_drivers::rt::apply(&pace_drivers::rt::RtConfig::all(spec.rt, 0, 80))
                        .map_err(|e| format!("real-time policy (strict): {e}"))?;
                if report.degraded() {
                    tracing::warn!("execution thread runs degraded: {report:?}");
                }
                episode_loop(spec)
            })
            .map_err(|e| e.to_string())?;
        h.join()
            .map_err(|_| "execution thread panicked".to_string())?
    })
}

fn episode_loop(spec: &RunSpec) -> Result<Summary, String> {
    let p = spec.problem.clone();
    let m = &spec.method;
    let scale = spec.time_scale;
    let model = TimeModel::scaled(scale);
    let world = SimWorld::new(p.clone());
    let clock = MonotonicClock;
    let mut act = SimActuator::new(
        world,
        p.initial_state(),
        MonotonicClock,
        TimelineConfig {
            model,
            faults: spec.faults.clone(),
            ..TimelineConfig::default()
        },
    );
    let (job_tx, job_rx) = bounded::<Job>(1);
    let (prop_tx, prop_rx) = bounded::<Proposal>(4);
    let (cut_tx, cut_rx) = bounded::<pace_llm_bridge::Cutter>(1);
    let reasoner = {
        let (p, m, s, t) = (p.clone(), m.clone(), spec.server.clone(), spec.template);
        std::thread::Builder::new()
            .name("pace-reasoning".into())
            .spawn(move || reasoning_thread(p, m, s, t, job_rx, prop_tx, cut_tx))
            .map_err(|e| e.to_string())?
    };
    let limit = p
        .step_limit()
        .map(|l| ((l as f64 / 1.5) * m.step_limit_factor).round() as u32)
        .unwrap_or(100);
    let mut alloc = BudgetAllocator::new(m.budget.clone());
    let to_nom = |d: Duration| d.as_secs_f64() / scale;
    let nanos_nom = |n: Nanos| n.as_secs_f64() / scale;

    let t0 = Instant::now();
    let mono0 = clock.now();
    let mut actual = p.initial_state();
    let mut records: Vec<StepRecord> = Vec::new();
    let mut lat: Vec<u64> = Vec::with_capacity(1 << 16);
    let mut next_id = 1u64;
    // The outstanding job: (id, state it thinks about, grant, thought on a prediction).
    let mut ready: Option<(Proposal, State, Grant)> = None;
    let mut history: Option<History> = None;
    let mut feedback: Option<String> = None;
    let (mut tries, mut exhausted, mut invalid, mut mispred, mut cuts) =
        (0u32, 0u32, 0u32, 0u32, 0u32);
    let mut step_think = 0.0f64;
    let mut mispred_pending = false;
    let gap_eps = GAP_EPS_S.max(0.002 / scale);
    let mut step_rejected = 0u32;
    let mut last_end: Option<MonoTime> = None;
    let mut running: Option<RunningStep> = None;
    let mut last_v: Option<f64> = None;
    let end_reason: String;
    let period = Duration::from_millis(1);
    let mut next_wake = Instant::now();

    // First job: the initial state, b_first.
    let g = alloc.first(None);
    job_tx
        .try_send(Job {
            id: next_id,
            state: actual.clone(),
            grant: g,
            deadline: None,
            history: None,
            feedback: None,
        })
        .map_err(|_| "reasoning thread gone".to_string())?;
    let mut outstanding: Option<(u64, State, Grant, bool)> =
        Some((next_id, actual.clone(), g, false));
    next_id += 1;

    loop {
        // Absolute-deadline period, skip ahead on overrun.
        next_wake += period;
        let now = Instant::now();
        if next_wake > now {
            std::thread::sleep(next_wake - now);
        } else {
            next_wake = now;
        }
        lat.push(
            Instant::now()
                .saturating_duration_since(next_wake)
                .as_nanos() as u64,
        );

        let status = act.poll().map_err(|e| format!("actuator: {e}"))?;
        // An action finished.
        if let (
            ActuatorStatus::Done {
                outcome,
                start,
                end,
                ..
            },
            Some(r),
        ) = (status, &running)
        {
            let (step, action, _pred, grant, tokens, cut, think, rejected, stop_reason, tw) =
                r.clone();
            let ok = outcome.is_success();
            actual = act.world_state().clone();
            let gap_s = match last_end {
                Some(le) if start.0 > le.0 => nanos_nom(Nanos(start.0 - le.0)),
                _ => 0.0,
            };
            records.push(StepRecord {
                step,
                action: action.clone(),
                think_s: think,
                exec_s: nanos_nom(Nanos(end.0.saturating_sub(start.0))),
                gap_s,
                gap_cause: (gap_s > gap_eps).then(|| {
                    if rejected > 0 {
                        "invalid_action"
                    } else if mispred_pending {
                        "misprediction"
                    } else {
                        "overrun"
                    }
                    .to_string()
                }),
                tokens,
                soft: grant.soft,
                hard: grant.hard,
                alpha: grant.alpha,
                cut,
                stop_reason: stop_reason.clone(),
                rejected,
                think_start_s: tw.0,
                think_end_s: tw.1,
                start_s: nanos_nom(Nanos(start.0.saturating_sub(mono0.0))),
                end_s: nanos_nom(Nanos(end.0.saturating_sub(mono0.0))),
            });
            if let Some(t) = &spec.trace {
                let mut v = serde_json::to_value(records.last()).unwrap_or_default();
                if let Some(o) = v.as_object_mut() {
                    o.insert("kind".into(), "step".into());
                }
                t.emit(v, true);
            }
            mispred_pending = false;
            last_end = Some(end);
            running = None;
            alloc.record(ok);
            if spec.progress {
                eprintln!(
                    "step {step:>3}  {action:<40} think {tokens:>5}/{:<5} gap {gap_s:>6.2}s{}",
                    grant.soft,
                    if cut {
                        format!("  cut ({stop_reason})")
                    } else {
                        String::new()
                    }
                );
            }
            if p.is_goal(&actual) {
                end_reason = "goal".into();
                break;
            }
            if records.len() as u32 >= limit {
                end_reason = "step limit".into();
                break;
            }
            // Speculation check: the job in flight or the ready proposal was about the
            // predicted state.
            let stale = |s: &State| !s.same_observable(&actual);
            if let Some((_, s, _, _)) = &outstanding
                && stale(s)
            {
                mispred += 1;
                mispred_pending = true;
                if let Some(t) = &spec.trace {
                    t.emit(
                        serde_json::json!({"kind": "misprediction", "after_step": step}),
                        false,
                    );
                }
                outstanding = None; // its proposal is dropped when it arrives
            }
            if let Some((_, s, _)) = &ready
                && stale(s)
            {
                mispred += 1;
                mispred_pending = true;
                ready = None;
            }
        }
        // A proposal arrived.
        let mut arrived: Option<(Proposal, State, Grant)> = None;
        match prop_rx.try_recv() {
            Ok(prop) => {
                if let Some(e) = &prop.error {
                    end_reason = format!("server error: {e}");
                    break;
                }
                if let Some((id, s, g, _)) = outstanding.take() {
                    if id == prop.id {
                        last_v = prop.live_v.map(|v| v * scale);
                        arrived = Some((prop, s, g));
                    } else {
                        outstanding = Some((id, s, g, false));
                    }
                }
            }
            Err(TryRecvError::Empty) => {}
            Err(TryRecvError::Disconnected) => {
                end_reason = "reasoning thread ended".into();
                break;
            }
        }
        // Validate a proposal once, when it arrives.
        if let Some((prop, s, g)) = arrived.take() {
            let think = to_nom(prop.ended - prop.started);
            match prompt::parse_answer(&p, &s, &prop.answer) {
                Ok(a) => {
                    if prop.cut {
                        cuts += 1;
                    }
                    ready = Some((prop, s, g));
                    let _ = a;
                    step_think += think;
                }
                Err(e) => {
                    if let Some(t) = &spec.trace {
                        t.emit(
                            serde_json::json!({"kind": "rejected", "answer": prop.answer, "feedback": e.to_string(), "think_s": think, "t_s": to_nom(prop.ended - t0)}),
                            false,
                        );
                    }
                    invalid += 1;
                    step_rejected += 1;
                    step_think += think;
                    tries += 1;
                    alloc.record(false);
                    feedback = Some(e.to_string());
                    if tries >= m.max_tries_per_step {
                        exhausted += 1;
                        tries = 0;
                        if exhausted >= m.max_exhausted {
                            end_reason = "proposals exhausted".into();
                            break;
                        }
                    }
                }
            }
        }
        // Dispatch when the actuator is ready and a validated proposal is there.
        if running.is_none()
            && act.status().is_ready()
            && let Some((prop, s, g)) = ready.take()
        {
            {
                let a = prompt::parse_answer(&p, &s, &prop.answer).map_err(|e| e.to_string())?;
                let step = records.len() as u32;
                let cmd = command_for(&p, step, &a, &model);
                let acc = act.submit(&cmd).map_err(|e| format!("submit: {e}"))?;
                let predicted = p.predict(&s, &a).map_err(|e| e.to_string())?;
                let text = p.action_text(&a);
                running = Some((
                    step,
                    text.clone(),
                    predicted.clone(),
                    g,
                    prop.tokens,
                    prop.cut,
                    step_think,
                    step_rejected,
                    prop.cut_reason.clone(),
                    (to_nom(prop.started - t0), to_nom(prop.ended - t0)),
                ));
                history = m.history.then(|| History {
                    reasoning: prop.thinking.clone(),
                    action: text,
                });
                feedback = None;
                tries = 0;
                step_think = 0.0;
                step_rejected = 0;
                if m.pipelined() && !p.is_goal(&predicted) {
                    let g = alloc.next(nanos_nom(cmd.nominal), last_v);
                    let margin = Duration::from_secs_f64(g.answer_margin_s * scale);
                    let end_wall =
                        t0 + Duration::from_nanos(acc.expected_end.0.saturating_sub(mono0.0));
                    if job_tx
                        .try_send(Job {
                            id: next_id,
                            state: predicted.clone(),
                            grant: g,
                            deadline: Some(end_wall.checked_sub(margin).unwrap_or(end_wall)),
                            history: history.clone(),
                            feedback: None,
                        })
                        .is_ok()
                    {
                        outstanding = Some((next_id, predicted, g, true));
                        next_id += 1;
                    }
                }
            }
        }
        // Keep the reasoning thread busy: a job on the actual state when none is in
        // flight and nothing is ready (serial: only while the actuator is idle).
        if outstanding.is_none() && ready.is_none() && (running.is_none() || m.pipelined()) {
            let base = match &running {
                Some(r) => r.2.clone(),
                None => actual.clone(),
            };
            if running.is_none() || !p.is_goal(&base) {
                let g = if records.is_empty() && running.is_none() {
                    alloc.first(last_v)
                } else if let Some(last) = records.last() {
                    alloc.next(last.exec_s, last_v)
                } else {
                    alloc.first(last_v)
                };
                // Full channel: the reasoning thread is still busy; try next cycle.
                if job_tx
                    .try_send(Job {
                        id: next_id,
                        state: base.clone(),
                        grant: g,
                        deadline: None,
                        history: history.clone(),
                        feedback: feedback.clone(),
                    })
                    .is_ok()
                {
                    outstanding = Some((next_id, base, g, false));
                    next_id += 1;
                }
            }
        }
        if t0.elapsed() > Duration::from_secs_f64(36_000.0 * scale + 120.0) {
            end_reason = "time limit".into();
            break;
        }
    }
    let measured = last_end
        .map(|e| nanos_nom(Nanos(e.0.saturating_sub(mono0.0))))
        .unwrap_or_else(|| to_nom(t0.elapsed()));
    // End the thought in flight (it is about a step that will not run), then join.
    drop(job_tx);
    if let Ok(c) = cut_rx.try_recv() {
        c.cut();
    }
    let _ = reasoner.join();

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
    lat.sort_unstable();
    Ok(Summary {
        success: p.is_goal(&actual),
        steps: records.len() as u32,
        think_s,
        exec_s,
        gap_s,
        pipeline_measured_s: measured,
        pipeline_model_s: model_t,
        serial_model_s: think_s + exec_s,
        hiding_rate: if think_s > 0.0 { hidden / think_s } else { 0.0 },
        cuts,
        gap_misses: records.iter().skip(1).filter(|r| r.gap_s > gap_eps).count() as u32,
        mispredictions: mispred,
        invalid,
        jitter_us: Jitter {
            p50: percentile(&lat, 0.5),
            p99: percentile(&lat, 0.99),
            max: percentile(&lat, 1.0),
        },
        time_scale: scale,
        method: m.name.clone(),
        instance: format!(
            "{} seed {}",
            p.task().unwrap_or("?"),
            p.seed().map(|s| s.to_string()).unwrap_or_default()
        ),
        end: end_reason,
        records,
    })
}
