//! The reasoning thread: waits for grants, builds the prompt from the granted state,
//! runs the budget-bounded streaming session, publishes progress and the proposal.
//!
//! It validates the answer against the state it thought about (the model gets the
//! rejection as feedback on the retry) and remembers its last thoughts, so a grant names
//! the job whose reasoning is the prompt's history instead of carrying the text.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock};
use pace_drivers::world::action_id;
use pace_llm_bridge::{
    Cutter, Delimiters, EventKind, ServerConfig, Session, StopReason, Template, ThinkRequest,
};
use pace_sim::{Problem, State};

use super::bus::{self, Bus, GrantMsg, GrantReason, ProgressMsg, ProposalMsg};
use crate::config::MethodConfig;
use crate::prompt::{self, History, PromptParts};

/// What the reasoning thread needs.
#[derive(Debug, Clone)]
pub struct ReasonConfig {
    /// The problem.
    pub problem: Arc<Problem>,
    /// The method.
    pub method: MethodConfig,
    /// The server.
    pub server: ServerConfig,
    /// Chat template.
    pub template: Template,
}

/// Publish progress every this many tokens (and at every phase change).
pub const PROGRESS_EVERY: u32 = 16;
/// Thoughts remembered for the history of later prompts.
const HISTORY_KEPT: usize = 8;

/// Counters of the reasoning thread.
#[derive(Debug, Clone, Default)]
pub struct ReasonStats {
    /// Thoughts run.
    pub thoughts: u64,
    /// Grants dropped because a newer one was waiting.
    pub superseded_grants: u64,
    /// Publications that failed.
    pub publish_failures: u64,
}

/// Instants to `CLOCK_MONOTONIC` nanoseconds (both clocks are the same on Linux; the
/// offset is fixed at start).
#[derive(Debug, Clone, Copy)]
struct MonoMap {
    instant: Instant,
    mono: MonoTime,
}

impl MonoMap {
    fn new() -> Self {
        MonoMap {
            instant: Instant::now(),
            mono: MonotonicClock.now(),
        }
    }
    fn ns(&self, i: Instant) -> u64 {
        self.mono.0 + i.saturating_duration_since(self.instant).as_nanos() as u64
    }
}

/// Runs the reasoning thread until a stop grant. `ready` gets the session's cutter (or
/// the reason the session could not be created) before the first grant is read.
pub fn run(
    cfg: &ReasonConfig,
    bus: &Bus,
    ready: Sender<Result<Cutter, String>>,
) -> Result<ReasonStats, String> {
    let ports = (|| {
        Ok::<_, bus::BusError>((
            bus.grant_sub()?,
            bus.grant_listener()?,
            bus.progress_pub()?,
            bus.proposal_pub()?,
            bus.wake_notifier()?,
        ))
    })();
    let (mut grants, listener, mut progress, mut proposals, wake) = match ports {
        Ok(p) => p,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return Err(e.to_string());
        }
    };
    let mut session = match Session::new(cfg.server.clone()) {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(format!("reasoning session: {e}")));
            return Err(e.to_string());
        }
    };
    let _ = ready.send(Ok(session.cutter()));
    drop(ready);
    let speed = session.speed();
    let clock = MonoMap::new();
    let p = &*cfg.problem;
    let delims = Delimiters::default();
    let mut history: VecDeque<(u64, History)> = VecDeque::with_capacity(HISTORY_KEPT);
    let mut last_invalid: Option<(u32, String)> = None;
    let mut stats = ReasonStats::default();
    loop {
        let mut newest: Option<GrantMsg> = None;
        while let Some(g) = grants.take() {
            if newest.is_some() {
                stats.superseded_grants += 1;
            }
            newest = Some(g);
        }
        let Some(grant) = newest else {
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(20));
            continue;
        };
        match grant.grant_reason() {
            Some(GrantReason::Stop) => break,
            None => continue,
            Some(_) => {}
        }
        if grant.version != bus::BUS_VERSION {
            continue;
        }
        stats.thoughts += 1;
        let started = Instant::now();
        let mut out = ProposalMsg {
            version: bus::BUS_VERSION,
            kind: bus::PROPOSAL_ERROR,
            seq: 0,
            job: grant.job,
            step: grant.step,
            tokens: 0,
            soft: grant.soft,
            hard: grant.hard,
            stop: 0,
            cut: 0,
            feedback: 0,
            reserved: 0,
            action_id: 0,
            started_ns: clock.ns(started),
            thinking_end_ns: 0,
            ended_ns: 0,
            cut_latency_ns: 0,
            max_token_wait_ns: 0,
            live_tokens_per_s: 0.0,
            answer: bus::text(""),
            detail: bus::text(""),
        };
        let state = match p.decode_state(grant.state_bytes()) {
            Ok(s) => s,
            Err(e) => {
                out.detail = bus::text(&format!("grant {}: {e}", grant.job));
                out.ended_ns = clock.ns(Instant::now());
                if !proposals.send(&mut out) {
                    stats.publish_failures += 1;
                }
                let _ = wake.notify();
                continue;
            }
        };
        let hist = history
            .iter()
            .find(|(j, _)| *j == grant.history_job && grant.history_job != 0)
            .map(|(_, h)| h);
        let feedback = match (&last_invalid, grant.grant_reason()) {
            (Some((step, f)), Some(GrantReason::RetryInvalid)) if *step == grant.step => {
                Some(f.as_str())
            }
            _ => None,
        };
        out.feedback = u32::from(feedback.is_some());
        let req = request(cfg, &state, &grant, hist, feedback, &delims);

        // Progress, and the longest wait for a token (time to first token included).
        let mut last_at = started;
        let mut max_wait = Duration::ZERO;
        let mut last_phase = bus::PHASE_STARTED;
        let mut pm = ProgressMsg {
            version: bus::BUS_VERSION,
            phase: bus::PHASE_STARTED,
            seq: 0,
            job: grant.job,
            tokens: 0,
            reserved: 0,
            at_ns: clock.ns(started),
        };
        progress.send(&mut pm);
        let mut thinking_end: Option<Instant> = None;
        let result = session.think_with(&req, &mut |ev| {
            let phase = match ev.kind {
                EventKind::Thinking => bus::PHASE_THINKING,
                EventKind::Answer => bus::PHASE_ANSWER,
            };
            if phase == bus::PHASE_THINKING {
                // Waits between tokens; the time to first token (prefill) is not a stall.
                if ev.tokens > 1 {
                    max_wait = max_wait.max(ev.at.saturating_duration_since(last_at));
                }
                last_at = ev.at;
            } else if thinking_end.is_none() {
                thinking_end = Some(ev.at);
            }
            if phase != last_phase || ev.tokens % PROGRESS_EVERY == 0 {
                last_phase = phase;
                pm.phase = phase;
                pm.tokens = ev.tokens;
                pm.at_ns = clock.ns(ev.at);
                progress.send(&mut pm);
            }
        });
        let ended = Instant::now();
        out.ended_ns = clock.ns(ended);
        out.max_token_wait_ns = max_wait.as_nanos() as u64;
        let snap = speed.snapshot();
        if snap.samples > 0 {
            out.live_tokens_per_s = snap.tokens_per_s;
        }
        match result {
            Ok(o) => {
                out.tokens = o.thinking_tokens;
                // The watchdog is the only cutter of an accepted thought: its cuts are
                // deadline cuts (cuts of superseded jobs are never accepted).
                out.stop = match o.stop_reason {
                    StopReason::Cut => bus::stop_code(StopReason::DeadlineCut),
                    r => bus::stop_code(r),
                };
                out.cut = u32::from(matches!(
                    o.stop_reason,
                    StopReason::HardBudget | StopReason::DeadlineCut | StopReason::Cut
                ));
                out.cut_latency_ns = o
                    .timings
                    .cut_latency_us
                    .map(|us| (us * 1000.0) as u64)
                    .unwrap_or(0);
                let think_end =
                    started + Duration::from_secs_f64(o.timings.thinking_ms.max(0.0) / 1000.0);
                out.thinking_end_ns = clock.ns(think_end);
                // A thought cut while the server was silent: that silence counts too.
                let tail = think_end.saturating_duration_since(last_at);
                out.max_token_wait_ns = out.max_token_wait_ns.max(tail.as_nanos() as u64);
                out.answer = bus::text(&o.answer);
                match prompt::parse_answer(p, &state, &o.answer) {
                    Ok(a) => {
                        out.kind = bus::PROPOSAL_VALID;
                        out.action_id = action_id(p, &a).0;
                        if history.len() == HISTORY_KEPT {
                            history.pop_front();
                        }
                        history.push_back((
                            grant.job,
                            History {
                                reasoning: o.thinking,
                                action: p.action_text(&a),
                            },
                        ));
                    }
                    Err(e) => {
                        out.kind = bus::PROPOSAL_INVALID;
                        let f = e.to_string();
                        out.detail = bus::text(&f);
                        last_invalid = Some((grant.step, f));
                    }
                }
            }
            Err(pace_llm_bridge::ThinkError::EmptyAnswer) => {
                // The model's fault, not the server's: feedback, like any invalid answer.
                out.kind = bus::PROPOSAL_INVALID;
                let f = prompt::AnswerError::NoAction.to_string();
                out.detail = bus::text(&f);
                out.thinking_end_ns = out.ended_ns;
                last_invalid = Some((grant.step, f));
            }
            Err(e) => {
                out.kind = bus::PROPOSAL_ERROR;
                out.detail = bus::text(&e.to_string());
                out.thinking_end_ns = out.ended_ns;
            }
        }
        if !proposals.send(&mut out) {
            stats.publish_failures += 1;
        }
        let _ = wake.notify();
    }
    Ok(stats)
}

fn request(
    cfg: &ReasonConfig,
    state: &State,
    grant: &GrantMsg,
    history: Option<&History>,
    feedback: Option<&str>,
    delims: &Delimiters,
) -> ThinkRequest {
    let p = &*cfg.problem;
    let m = &cfg.method;
    let obs = p.state_text(state);
    let valid = p.valid_action_texts(state);
    let budget_text = crate::budget::Tier::of(grant.soft).instruction(grant.soft);
    let user = prompt::user_message(&PromptParts {
        goal: p.goal_description(),
        observation: &obs,
        valid_actions: &valid,
        history,
        feedback,
        budget_text: (m.thinking && m.control.soft()).then_some(&budget_text),
    });
    // Non-thinking methods get no thinking block at all.
    let tpl = if m.thinking {
        cfg.template
    } else {
        Template::Plain
    };
    let text = tpl.apply(Some(prompt::SYSTEM), &user, delims);
    let hard = if !m.thinking {
        0
    } else if m.control.hard() {
        grant.hard.min(m.max_think_tokens)
    } else {
        m.max_think_tokens
    };
    let mut req = ThinkRequest::new(text, hard.max(1));
    req.thinking = m.thinking && tpl.thinks() && hard > 0;
    req.soft_budget = grant.soft;
    req.c_output = m.budget.c_output;
    // No stop sequence: a model may open its answer with a newline (SmolLM2 does); the
    // answer is bounded by c_output and parsed from its `Action:` line.
    req.answer_stop = Vec::new();
    // Open the answer line for the model: even a small model then names an action.
    req.answer_prefix = "Action:".into();
    // The watchdog cuts at the deadline (see watchdog.rs); the bridge's own deadline
    // stays unset so that every deadline cut is measured the same way.
    req.deadline = None;
    req
}
