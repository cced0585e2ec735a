//! The reasoning thread: waits for grants, builds the prompt from the granted state,
//! runs the budget-bounded streaming session, publishes progress and the proposal.
//!
//! It validates the answer against the state it thought about (the model gets the
//! rejection as feedback on the retry) and remembers its last thoughts, so a grant names
//! the job whose reasoning is the prompt's history instead of carrying the text.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use pace_drivers::api::fixed_text;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos};
use pace_drivers::world::action_id;
use pace_llm_bridge::{
    Cutter, Delimiters, EventKind, ServerConfig, Session, StopReason, Template, ThinkRequest,
};
use pace_sim::{Problem, State};

use super::RunError;
use super::bus::{self, Bus, GrantMsg};
use crate::config::MethodConfig;
use crate::events::{
    GrantReason, JobId, Phase, Progress, Proposal, ProposalKind, ThinkPlan, ThoughtEnd,
};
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
    /// Grants that did not decode (another bus version, unknown code).
    pub decode_errors: u64,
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
    fn at(&self, i: Instant) -> MonoTime {
        MonoTime(self.mono.0 + i.saturating_duration_since(self.instant).as_nanos() as u64)
    }
}

/// Runs the reasoning thread until a stop grant. `ready` gets the session's cutter (or
/// the reason the session could not be created) before the first grant is read.
pub fn run(
    cfg: &ReasonConfig,
    bus: &Bus,
    ready: impl FnOnce(Result<Cutter, RunError>),
) -> Result<ReasonStats, RunError> {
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
            ready(Err(e.clone().into()));
            return Err(e.into());
        }
    };
    let mut session = match Session::new(cfg.server.clone()) {
        Ok(s) => s,
        Err(e) => {
            ready(Err(RunError::Session(e.to_string())));
            return Err(RunError::Session(e.to_string()));
        }
    };
    ready(Ok(session.cutter()));
    let speed = session.speed();
    let clock = MonoMap::new();
    let p = &*cfg.problem;
    let delims = Delimiters::default();
    let mut history: VecDeque<(JobId, History)> = VecDeque::with_capacity(HISTORY_KEPT);
    let mut last_invalid: Option<(u32, String)> = None;
    let mut stats = ReasonStats::default();
    loop {
        let mut newest: Option<(ThinkPlan, GrantMsg)> = None;
        while let Some(g) = grants.take_both() {
            if newest.is_some() {
                stats.superseded_grants += 1;
            }
            newest = Some(g);
        }
        stats.decode_errors = grants.decode_errors;
        let Some((plan, grant)) = newest else {
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(20));
            continue;
        };
        if plan.reason == GrantReason::Stop {
            break;
        }
        stats.thoughts += 1;
        let started = Instant::now();
        let mut out = Proposal::for_plan(&plan, ProposalKind::ServerError, clock.at(started));
        let state = match p.decode_state(grant.state_bytes()) {
            Ok(s) => s,
            Err(e) => {
                out.detail = fixed_text(&format!("grant {}: {e}", plan.job));
                out.ended = clock.at(Instant::now());
                out.thinking_end = out.ended;
                if !proposals.publish(&out) {
                    stats.publish_failures += 1;
                }
                let _ = wake.notify();
                continue;
            }
        };
        let hist = plan
            .history_job
            .and_then(|j| history.iter().find(|(h, _)| *h == j))
            .map(|(_, h)| h);
        let feedback = match (&last_invalid, plan.reason) {
            (Some((step, f)), GrantReason::RetryInvalid) if *step == plan.step => Some(f.as_str()),
            _ => None,
        };
        out.feedback = feedback.is_some();
        let req = request(cfg, &state, &plan, hist, feedback, &delims);

        // Progress, and the longest wait for a token (time to first token included).
        let mut last_at = started;
        let mut max_wait = Duration::ZERO;
        let mut pm = Progress {
            job: plan.job,
            phase: Phase::Started,
            tokens: 0,
            at: clock.at(started),
        };
        progress.publish(&pm);
        let mut thinking_end: Option<Instant> = None;
        let result = session.think_with(&req, &mut |ev| {
            let phase = match ev.kind {
                EventKind::Thinking => Phase::Thinking,
                EventKind::Answer => Phase::Answer,
            };
            if phase == Phase::Thinking {
                // Waits between tokens; the time to first token (prefill) is not a stall.
                if ev.tokens > 1 {
                    max_wait = max_wait.max(ev.at.saturating_duration_since(last_at));
                }
                last_at = ev.at;
            } else if thinking_end.is_none() {
                thinking_end = Some(ev.at);
            }
            if phase != pm.phase || ev.tokens % PROGRESS_EVERY == 0 {
                pm.phase = phase;
                pm.tokens = ev.tokens;
                pm.at = clock.at(ev.at);
                progress.publish(&pm);
            }
        });
        let ended = Instant::now();
        out.ended = clock.at(ended);
        out.thinking_end = out.ended;
        out.max_token_wait = Nanos(max_wait.as_nanos() as u64);
        let snap = speed.snapshot();
        if snap.samples > 0 {
            out.live_tokens_per_s = snap.tokens_per_s;
        }
        match result {
            Ok(o) => {
                out.tokens = o.thinking_tokens;
                // The watchdog is the only cutter of an accepted thought: its cuts are
                // deadline cuts (cuts of superseded jobs are never accepted).
                out.end = match o.stop_reason {
                    StopReason::Cut => ThoughtEnd::DeadlineCut,
                    r => r.into(),
                };
                out.cut_latency = o
                    .timings
                    .cut_latency_us
                    .map_or(Nanos::ZERO, |us| Nanos((us * 1000.0) as u64));
                let think_end =
                    started + Duration::from_secs_f64(o.timings.thinking_ms.max(0.0) / 1000.0);
                out.thinking_end = clock.at(think_end);
                // A thought cut while the server was silent: that silence counts too.
                let tail = Nanos(think_end.saturating_duration_since(last_at).as_nanos() as u64);
                out.max_token_wait = out.max_token_wait.max(tail);
                out.answer = fixed_text(&o.answer);
                match prompt::parse_answer(p, &state, &o.answer) {
                    Ok(a) => {
                        out.kind = ProposalKind::Valid;
                        out.action_id = action_id(p, &a).0;
                        if history.len() == HISTORY_KEPT {
                            history.pop_front();
                        }
                        history.push_back((
                            plan.job,
                            History {
                                reasoning: o.thinking,
                                action: p.action_text(&a),
                            },
                        ));
                    }
                    Err(e) => {
                        out.kind = ProposalKind::Invalid;
                        let f = e.to_string();
                        out.detail = fixed_text(&f);
                        last_invalid = Some((plan.step, f));
                    }
                }
            }
            Err(pace_llm_bridge::ThinkError::EmptyAnswer) => {
                // The model's fault, not the server's: feedback, like any invalid answer.
                out.kind = ProposalKind::Invalid;
                let f = prompt::AnswerError::NoAction.to_string();
                out.detail = fixed_text(&f);
                last_invalid = Some((plan.step, f));
            }
            Err(e) => {
                out.kind = ProposalKind::ServerError;
                out.detail = fixed_text(&e.to_string());
            }
        }
        if !proposals.publish(&out) {
            stats.publish_failures += 1;
        }
        let _ = wake.notify();
    }
    Ok(stats)
}

fn request(
    cfg: &ReasonConfig,
    state: &State,
    plan: &ThinkPlan,
    history: Option<&History>,
    feedback: Option<&str>,
    delims: &Delimiters,
) -> ThinkRequest {
    let p = &*cfg.problem;
    let obs = p.state_text(state);
    let valid = p.valid_action_texts(state);
    let budget_text = plan.budget_text();
    let user = prompt::user_message(&PromptParts {
        goal: p.goal_description(),
        observation: &obs,
        valid_actions: &valid,
        history,
        feedback,
        budget_text: budget_text.as_deref(),
    });
    // A plan without thinking gets no thinking block at all.
    let tpl = if plan.think {
        cfg.template
    } else {
        Template::Plain
    };
    let text = tpl.apply(Some(prompt::SYSTEM), &user, delims);
    let mut req = ThinkRequest::new(text, plan.hard_cap.max(1));
    req.thinking = plan.think && tpl.thinks() && plan.hard_cap > 0;
    req.soft_budget = plan.soft;
    req.c_output = cfg.method.budget.c_output;
    req.tag = plan.job.0;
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
