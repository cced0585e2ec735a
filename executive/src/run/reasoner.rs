//! The reasoning thread: waits for grants, builds the prompt from the granted state,
//! runs the budget-bounded streaming session, publishes progress and the proposal.
//!
//! It validates the answer against the state it thought about (the model gets the
//! rejection as feedback on the retry) and remembers its last thoughts, so a grant names
//! the job whose reasoning is the prompt's history instead of carrying the text.
//!
//! Open-loop methods (`Schedule::OpenLoop`): the first grant's request asks for the whole
//! plan; the reasoning side parses it and keeps the action texts not yet proposed (the
//! plan lives here, never on the execution thread). Every later grant (`plan_next`) is
//! answered at once, without a request, with the next action resolved against the
//! grant's state ([`ReasonCore::without_request`]): valid, `plan_invalid` or, when the
//! plan is used up, `plan_exhausted`.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use pace_drivers::api::fixed_text;
use pace_drivers::time::{Clock, MonoTime, MonotonicClock, Nanos};
use pace_drivers::world::action_id;
use pace_llm_bridge::{
    Cutter, Delimiters, EventKind, ServerConfig, Session, StopReason, Template, ThinkError,
    ThinkOutcome, ThinkRequest,
};
use pace_sim::{Problem, State};

use super::RunError;
use super::bus::{self, Bus, GrantMsg};
use super::failover::{Failover, PRIMARY_RECHECK, PrimaryProbe, Switch, SwitchCause};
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
    /// The server (the primary).
    pub server: ServerConfig,
    /// Servers asked, in order, when the one in use fails ([`super::failover`]).
    pub fallbacks: Vec<ServerConfig>,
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
    /// Changes of server (to a fallback, or back to the primary).
    pub server_switches: u32,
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

/// The reasoning thread's decisions, apart from the session itself: the prompt for a
/// plan (history, feedback, budget text, caps from the plan), and the proposal from what
/// the session returned (answer parsing, feedback for the retry, history kept).
#[derive(Debug)]
pub struct ReasonCore {
    cfg: ReasonConfig,
    delims: Delimiters,
    history: VecDeque<(JobId, History)>,
    last_invalid: Option<(u32, String)>,
    /// Open loop: the plan's actions not proposed yet, in order.
    plan_left: VecDeque<String>,
}

impl ReasonCore {
    /// A core with no history.
    pub fn new(cfg: ReasonConfig) -> Self {
        ReasonCore {
            cfg,
            delims: Delimiters::default(),
            history: VecDeque::with_capacity(HISTORY_KEPT),
            last_invalid: None,
            plan_left: VecDeque::new(),
        }
    }

    /// The answer to `plan` that needs no request, given at `at`: for an open-loop
    /// method's `plan_next` grant, the plan's next action resolved against `state` (no
    /// thinking, no tokens, zero think time), or `plan_exhausted` when none is left.
    /// `None`: the plan needs a request ([`ReasonCore::request`]).
    pub fn without_request(
        &mut self,
        plan: &ThinkPlan,
        state: &State,
        at: MonoTime,
    ) -> Option<Proposal> {
        if plan.reason != GrantReason::PlanNext {
            return None;
        }
        let mut out = Proposal::for_plan(plan, ProposalKind::PlanExhausted, at);
        out.end = ThoughtEnd::NoThinking;
        self.next_plan_action(state, &mut out);
        Some(out)
    }

    /// The open-loop plan's actions not proposed yet.
    pub fn plan_left(&self) -> impl ExactSizeIterator<Item = &str> {
        self.plan_left.iter().map(String::as_str)
    }

    /// Takes the plan's next action into `out`, checked against `state` only now.
    fn next_plan_action(&mut self, state: &State, out: &mut Proposal) {
        let p = &*self.cfg.problem;
        let Some(text) = self.plan_left.pop_front() else {
            out.kind = ProposalKind::PlanExhausted;
            return;
        };
        out.answer = fixed_text(&text);
        match p.parse_action_tolerant(state, &text) {
            Ok(a) => {
                out.kind = ProposalKind::Valid;
                out.action_id = action_id(p, &a).0;
            }
            // Open loop: no feedback, no retry; the action text is the episode's detail.
            Err(_) => {
                out.kind = ProposalKind::PlanInvalid;
                out.detail = fixed_text(&text);
            }
        }
    }

    /// The request that carries out `plan` on `state`, and whether its prompt carries
    /// feedback about a rejected answer.
    pub fn request(&self, plan: &ThinkPlan, state: &State) -> (ThinkRequest, bool) {
        let hist = plan
            .history_job
            .and_then(|j| self.history.iter().find(|(h, _)| *h == j))
            .map(|(_, h)| h);
        let feedback = match (&self.last_invalid, plan.reason) {
            (Some((step, f)), GrantReason::RetryInvalid) if *step == plan.step => Some(f.as_str()),
            _ => None,
        };
        (
            request(&self.cfg, state, plan, hist, feedback, &self.delims),
            feedback.is_some(),
        )
    }

    /// Open loop: reads the plan answer of the first request, keeps its actions and
    /// proposes the first; a plan with no action line is `plan_invalid` (detail: why).
    fn conclude_plan(&mut self, state: &State, answer: &str, out: &mut Proposal) {
        match prompt::parse_plan(&self.cfg.problem, state, answer) {
            Ok(actions) => {
                self.plan_left = actions.into();
                self.next_plan_action(state, out);
            }
            Err(e) => {
                self.plan_left.clear();
                out.kind = ProposalKind::PlanInvalid;
                out.detail = fixed_text(&e.to_string());
            }
        }
    }

    /// Fills `out` (started at `out.started`) from the session's result for `plan` on
    /// `state`: the kind, the action, the answer or the error, the thought's end.
    pub fn conclude(
        &mut self,
        plan: &ThinkPlan,
        state: &State,
        result: Result<ThinkOutcome, ThinkError>,
        out: &mut Proposal,
    ) {
        let p = &*self.cfg.problem;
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
                out.thinking_end =
                    out.started + Nanos::from_secs_f64(o.timings.thinking_ms.max(0.0) / 1000.0);
                out.answer = fixed_text(&o.answer);
                if self.cfg.method.open_loop() {
                    return self.conclude_plan(state, &o.answer, out);
                }
                match prompt::parse_answer(p, state, &o.answer) {
                    Ok(a) => {
                        out.kind = ProposalKind::Valid;
                        out.action_id = action_id(p, &a).0;
                        if self.history.len() == HISTORY_KEPT {
                            self.history.pop_front();
                        }
                        self.history.push_back((
                            plan.job,
                            History {
                                // A method that reasons aloud keeps its visible thought.
                                reasoning: if o.thinking.is_empty() {
                                    prompt::visible_thought(&o.answer).to_string()
                                } else {
                                    o.thinking
                                },
                                action: p.action_text(&a),
                            },
                        ));
                    }
                    Err(e) => self.reject(plan, out, e.to_string()),
                }
            }
            // An empty plan: no action line (open loop, no retry).
            Err(ThinkError::EmptyAnswer) if self.cfg.method.open_loop() => {
                self.conclude_plan(state, "", out);
            }
            // The model's fault, not the server's: feedback, like any invalid answer.
            Err(ThinkError::EmptyAnswer) => {
                self.reject(plan, out, prompt::AnswerError::NoAction.to_string());
            }
            Err(e) => {
                out.kind = ProposalKind::ServerError;
                out.detail = fixed_text(&e.to_string());
            }
        }
    }

    fn reject(&mut self, plan: &ThinkPlan, out: &mut Proposal, feedback: String) {
        out.kind = ProposalKind::Invalid;
        out.detail = fixed_text(&feedback);
        self.last_invalid = Some((plan.step, feedback));
    }
}

/// Runs the reasoning thread until a stop grant. `ready` gets the session's cutter (or
/// the reason the session could not be created) before the first grant is read.
/// `adopt`: the cutter of the session of a reasoning thread that died (this one is its
/// restart; the watchdog holds that cutter). `panics`: thoughts left that panic at their
/// start (fault injection, `RunSpec::inject_reasoner_panics`).
pub fn run(
    cfg: &ReasonConfig,
    bus: &Bus,
    adopt: Option<&Cutter>,
    panics: &AtomicU32,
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
    let servers: Vec<ServerConfig> = std::iter::once(cfg.server.clone())
        .chain(cfg.fallbacks.iter().cloned())
        .collect();
    // Every server's configuration is checked now, not when the primary first fails.
    let checked = servers.iter().enumerate().skip(1).try_for_each(|(i, c)| {
        Session::new(c.clone())
            .map(drop)
            .map_err(|e| format!("fallback server {i} ({}): {e}", c.base_url))
    });
    let session = checked.and_then(|()| {
        match adopt {
            Some(c) => Session::adopting(cfg.server.clone(), c),
            None => Session::new(cfg.server.clone()),
        }
        .map_err(|e| e.to_string())
    });
    let mut session = match session {
        Ok(s) => s,
        Err(e) => {
            ready(Err(RunError::Session(e.clone())));
            return Err(RunError::Session(e));
        }
    };
    ready(Ok(session.cutter()));
    let mut failover = Failover::new(servers.len());
    let probe = (servers.len() > 1)
        .then(|| PrimaryProbe::start(&servers[0], PRIMARY_RECHECK))
        .and_then(|p| {
            p.map_err(|e| tracing::warn!("no health probe of the primary server: {e}"))
                .ok()
        });
    let switch = |session: &mut Session, sw: Switch, stats: &mut ReasonStats| {
        let to = &servers[sw.to];
        match session.retarget(to.clone()) {
            Ok(()) => {
                stats.server_switches += 1;
                if let Some(p) = &probe {
                    p.set_active(sw.to);
                }
                match sw.cause {
                    SwitchCause::Failed => tracing::warn!(
                        "reasoning server {} ({}) failed: the next request goes to server {} ({})",
                        sw.from,
                        servers[sw.from].base_url,
                        sw.to,
                        to.base_url
                    ),
                    SwitchCause::PrimaryBack => tracing::info!(
                        "the primary reasoning server ({}) answers again: back to it",
                        to.base_url
                    ),
                }
            }
            // Checked at start, so this is not expected; stay where we are.
            Err(e) => tracing::warn!("cannot switch to server {}: {e}", sw.to),
        }
    };
    let clock = MonoMap::new();
    let p = &*cfg.problem;
    let mut core = ReasonCore::new(cfg.clone());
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
        // Open loop: the plan's next action, at once and without a request.
        if let Some(now) = core.without_request(&plan, &state, clock.at(started)) {
            if !proposals.publish(&now) {
                stats.publish_failures += 1;
            }
            let _ = wake.notify();
            continue;
        }
        stats.thoughts += 1;
        if panics
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
            .is_ok()
        {
            panic!("injected fault: the reasoning thread panics (RunSpec::inject_reasoner_panics)");
        }
        let (req, feedback) = core.request(&plan, &state);
        out.feedback = feedback;

        // Progress, and the longest wait for a token (time to first token included).
        let mut last_at = started;
        let mut first_at: Option<Instant> = None;
        let mut first_answer_at: Option<Instant> = None;
        let mut max_wait = Duration::ZERO;
        let mut pm = Progress {
            job: plan.job,
            phase: Phase::Started,
            tokens: 0,
            at: clock.at(started),
        };
        progress.publish(&pm);
        if let Some(sw) = failover.before_request(probe.as_ref().is_some_and(PrimaryProbe::take_up))
        {
            switch(&mut session, sw, &mut stats);
        }
        out.server = u8::try_from(failover.active()).unwrap_or(u8::MAX);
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
                first_at.get_or_insert(ev.at);
                last_at = ev.at;
            } else {
                first_answer_at.get_or_insert(ev.at);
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
        let snap = session.speed().snapshot();
        if let Err(e) = &result
            && let Some(sw) = failover.after_error(e)
        {
            switch(&mut session, sw, &mut stats);
        }
        if snap.samples > 0 {
            out.live_tokens_per_s = snap.tokens_per_s;
        }
        if snap.waits > 0 {
            out.live_overhead_s = snap.overhead_s;
        }
        let thought = result.as_ref().ok().map(|o| {
            let thinks = o.stop_reason != pace_llm_bridge::StopReason::NoThinking;
            let end = started + Duration::from_secs_f64(o.timings.thinking_ms.max(0.0) / 1000.0);
            (thinks, end)
        });
        core.conclude(&plan, &state, result, &mut out);
        if let Some((thinks, think_end)) = thought {
            let since =
                |a: Instant, b: Instant| Nanos(a.saturating_duration_since(b).as_nanos() as u64);
            // The longest wait for a first token over the thought's requests: the thought's
            // own (to the cut when no token came: the prefill outlasted it), and the answer
            // request's from the end of thinking.
            let mut wait = Nanos::ZERO;
            if thinks {
                match first_at {
                    // A thought cut while the server was silent after a token: a stall.
                    Some(first) => {
                        out.max_token_wait = out.max_token_wait.max(since(think_end, last_at));
                        wait = since(first, started);
                    }
                    None => wait = since(think_end, started),
                }
            }
            if let Some(a) = first_answer_at {
                let from = if thinks { think_end } else { started };
                wait = wait.max(since(a, from));
            }
            out.first_token_wait = wait;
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
    // Open loop: the one request asks for the whole plan.
    let whole_plan = cfg.method.open_loop();
    // A request without a thinking block of a method that reasons aloud (ReAct).
    let thinks = plan.think && cfg.template.thinks() && plan.hard_cap > 0;
    let aloud = !whole_plan && !thinks && cfg.method.max_thought_tokens > 0;
    let user = prompt::user_message(&PromptParts {
        goal: p.goal_description(),
        observation: &obs,
        valid_actions: &valid,
        history,
        feedback,
        budget_text: budget_text.as_deref(),
        plan: whole_plan,
        thought: aloud,
    });
    let system = if whole_plan {
        prompt::SYSTEM_PLAN
    } else {
        prompt::SYSTEM
    };
    // A plan without thinking gets no thinking block at all.
    let tpl = if plan.think {
        cfg.template
    } else {
        Template::Plain
    };
    // Both endpoints: the templated prompt (completions) and the messages (chat).
    let mut req =
        ThinkRequest::from_template(tpl, Some(system), &user, delims, plan.hard_cap.max(1));
    req.thinking = plan.think && tpl.thinks() && plan.hard_cap > 0;
    req.soft_budget = plan.soft;
    req.c_output = cfg.method.budget.c_output;
    req.tag = plan.job.0;
    // No stop sequence: a model may open its answer with a newline (SmolLM2 does); the
    // answer is bounded by c_output and parsed from its `Action:` line.
    req.answer_stop = Vec::new();
    // Open the answer line for the model: even a small model then names an action (or,
    // open loop, starts the plan, which needs room for many lines).
    if whole_plan {
        req.answer_prefix = pace_llm_bridge::oracle::PLAN_PREFIX.into();
        req.c_output = cfg.method.max_plan_tokens.max(1);
    } else if aloud {
        // The thought, then the action line; unconstrained (a choice would cover the
        // thought too).
        req.answer_prefix = pace_llm_bridge::oracle::THOUGHT_PREFIX.into();
        req.c_output = req.c_output.saturating_add(cfg.method.max_thought_tokens);
    } else {
        req.answer_prefix = "Action:".into();
        // The valid actions were listed for the prompt already; the answer may name only
        // one of them. (Plans stay free: a later action's validity depends on the ones
        // before it.)
        if cfg.method.constrain_answers {
            req.answer_choices = valid;
        }
    }
    // The watchdog cuts at the deadline (see watchdog.rs); the bridge's own deadline
    // stays unset so that every deadline cut is measured the same way.
    req.deadline = None;
    req
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::budget::Tier;
    use iceoryx2_bb_container::string::String as _;
    use pace_llm_bridge::{Dialect, EndedBy, Endpoint, ThinkEnd, ThinkTimings, TokenSource};

    fn core() -> (ReasonCore, State) {
        let problem =
            Arc::new(Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap());
        let state = problem.initial_state();
        let cfg = ReasonConfig {
            problem,
            method: MethodConfig::preset("pace").unwrap(),
            server: ServerConfig::new("http://127.0.0.1:9", Dialect::Vllm),
            fallbacks: Vec::new(),
            template: Template::ChatMl,
        };
        (ReasonCore::new(cfg), state)
    }

    fn plan(job: u64, step: u32, reason: GrantReason) -> ThinkPlan {
        ThinkPlan {
            job: JobId(job),
            step,
            reason,
            soft: 540,
            hard_cap: 648,
            tier: Some(Tier::Plan),
            think: true,
            cut_at: None,
            action_end: None,
            alpha: 1.0,
            v: 150.0,
            answer_margin_s: 0.4,
            overhead_s: 0.2,
            tries: 0,
            history_job: None,
            issued: MonoTime(1),
        }
    }

    fn outcome(answer: &str, thinking: &str, stop: StopReason) -> ThinkOutcome {
        ThinkOutcome {
            stop_reason: stop,
            ended_by: EndedBy::Model,
            thinking: thinking.into(),
            thinking_tokens: 42,
            token_source: TokenSource::Usage,
            thinking_chunks: 42,
            answer: answer.into(),
            answer_tokens: 5,
            soft_budget: 540,
            hard_budget: 648,
            timings: ThinkTimings {
                thinking_ms: 250.0,
                cut_latency_us: Some(120.0),
                ..ThinkTimings::default()
            },
            tokens_per_s: Some(150.0),
            server_timings: None,
            think_end: ThinkEnd::Portable,
            endpoint: Endpoint::Completions,
            budget_enforced_by: None,
            budget_note: None,
            chat_answer: None,
            answer_constraint: None,
            answer_constraint_note: None,
        }
    }

    fn first_valid(core: &ReasonCore, state: &State) -> String {
        core.cfg.problem.valid_action_texts(state)[0].clone()
    }

    #[test]
    fn the_request_carries_out_the_plan() {
        let (core, state) = core();
        let p = plan(1, 0, GrantReason::First);
        let (req, feedback) = core.request(&p, &state);
        assert!(!feedback);
        assert!(req.thinking);
        assert_eq!((req.hard_budget, req.soft_budget, req.tag), (648, 540, 1));
        assert!(req.prompt.contains("Thinking budget: about 540 tokens"));
        // No tier: no budget text; no thinking: no thinking block.
        let quiet = ThinkPlan {
            tier: None,
            think: false,
            hard_cap: 0,
            ..p
        };
        let (req, _) = core.request(&quiet, &state);
        assert!(!req.thinking);
        assert!(!req.prompt.contains("Thinking budget"));
        assert!(!req.prompt.contains("<think>"));
    }

    #[test]
    fn a_method_that_constrains_answers_sends_the_valid_actions_but_never_for_a_plan() {
        let (core, state) = core();
        let p = plan(1, 0, GrantReason::First);
        // The paper's methods: free answers.
        assert!(core.request(&p, &state).0.answer_choices.is_empty());
        let mut cfg = core.cfg.clone();
        cfg.method.constrain_answers = true;
        let constrained = ReasonCore::new(cfg.clone());
        let (req, _) = constrained.request(&p, &state);
        assert_eq!(req.answer_choices, cfg.problem.valid_action_texts(&state));
        assert!(!req.answer_choices.is_empty());
        // Without thinking too: the answer request is the only one.
        let quiet = ThinkPlan {
            think: false,
            hard_cap: 0,
            ..p
        };
        assert_eq!(
            constrained.request(&quiet, &state).0.answer_choices,
            req.answer_choices
        );
        // Open loop: the plan request stays free.
        cfg.method = MethodConfig::preset("io-think").unwrap();
        cfg.method.constrain_answers = true;
        let open = ReasonCore::new(cfg);
        assert!(open.request(&p, &state).0.answer_choices.is_empty());
    }

    #[test]
    fn a_rejected_answer_is_fed_back_on_the_retry_of_its_step_only() {
        let (mut core, state) = core();
        let p = plan(1, 3, GrantReason::Pipelined);
        let mut out = Proposal::for_plan(&p, ProposalKind::ServerError, MonoTime(10));
        core.conclude(
            &p,
            &state,
            Ok(outcome(
                "Action: juggle the cheese",
                "hmm",
                StopReason::Natural,
            )),
            &mut out,
        );
        assert_eq!(out.kind, ProposalKind::Invalid);
        let feedback = out.detail.as_str().to_string();
        assert!(!feedback.is_empty());
        let (req, given) = core.request(&plan(2, 3, GrantReason::RetryInvalid), &state);
        assert!(given && req.prompt.contains(&feedback), "{feedback}");
        // Not on another step, nor without a retry reason.
        assert!(
            !core
                .request(&plan(3, 4, GrantReason::RetryInvalid), &state)
                .1
        );
        assert!(
            !core
                .request(&plan(3, 3, GrantReason::Misprediction), &state)
                .1
        );
    }

    #[test]
    fn react_reasons_aloud_unconstrained_and_its_thought_is_the_next_history() {
        let (closed, state) = core();
        let mut cfg = closed.cfg.clone();
        cfg.method = MethodConfig {
            constrain_answers: true,
            ..MethodConfig::preset("react").unwrap()
        };
        let mut core = ReasonCore::new(cfg);
        let first = ThinkPlan {
            think: false,
            tier: None,
            ..plan(5, 0, GrantReason::First)
        };
        let (req, _) = core.request(&first, &state);
        assert!(!req.thinking);
        assert_eq!(req.answer_prefix, "Thought:");
        assert_eq!(
            req.c_output,
            core.cfg.method.budget.c_output + crate::config::REACT_THOUGHT_TOKENS
        );
        assert!(
            req.answer_choices.is_empty(),
            "a thought is never constrained"
        );
        assert!(req.prompt.contains(prompt::THOUGHT_INSTRUCTION));
        let action = first_valid(&core, &state);
        let mut out = Proposal::for_plan(&first, ProposalKind::ServerError, MonoTime(1));
        core.conclude(
            &first,
            &state,
            Ok(outcome(
                &format!("Thought: the bread goes first\nAction: {action}\n"),
                "",
                StopReason::NoThinking,
            )),
            &mut out,
        );
        assert_eq!(out.kind, ProposalKind::Valid);
        let later = ThinkPlan {
            history_job: Some(JobId(5)),
            ..first
        };
        let prompt = core.request(&later, &state).0.prompt;
        assert!(
            prompt.contains("Reasoning: the bread goes first\n"),
            "{prompt}"
        );
        // A method that thinks in a block does not also reason aloud.
        let (pace, _) = self::core();
        let (req, _) = pace.request(&plan(1, 0, GrantReason::First), &state);
        assert_eq!(req.answer_prefix, "Action:");
        assert!(!req.prompt.contains(prompt::THOUGHT_INSTRUCTION));
    }

    #[test]
    fn a_valid_answer_becomes_the_history_of_a_later_prompt() {
        let (mut core, state) = core();
        let action = first_valid(&core, &state);
        let p = plan(5, 0, GrantReason::First);
        let mut out = Proposal::for_plan(&p, ProposalKind::ServerError, MonoTime(1_000));
        core.conclude(
            &p,
            &state,
            Ok(outcome(
                &format!("Action: {action}"),
                "zebra reasoning",
                StopReason::Cut,
            )),
            &mut out,
        );
        assert_eq!(out.kind, ProposalKind::Valid);
        assert_ne!(out.action_id, 0);
        // A watchdog cut of an accepted thought is a deadline cut.
        assert_eq!(out.end, ThoughtEnd::DeadlineCut);
        assert_eq!((out.tokens, out.cut_latency), (42, Nanos(120_000)));
        assert_eq!(out.thinking_end, MonoTime(1_000) + Nanos::from_millis(250));
        let later = ThinkPlan {
            history_job: Some(JobId(5)),
            ..plan(6, 1, GrantReason::Pipelined)
        };
        assert!(
            core.request(&later, &state)
                .0
                .prompt
                .contains("zebra reasoning")
        );
        assert!(
            !core
                .request(&plan(6, 1, GrantReason::Pipelined), &state)
                .0
                .prompt
                .contains("zebra")
        );
    }

    #[test]
    fn errors_are_server_errors_except_an_empty_answer() {
        let (mut core, state) = core();
        let p = plan(1, 0, GrantReason::First);
        let mut out = Proposal::for_plan(&p, ProposalKind::Valid, MonoTime(1));
        core.conclude(&p, &state, Err(ThinkError::EmptyAnswer), &mut out);
        assert_eq!(out.kind, ProposalKind::Invalid);
        core.conclude(
            &p,
            &state,
            Err(ThinkError::InvalidRequest("bad".into())),
            &mut out,
        );
        assert_eq!(out.kind, ProposalKind::ServerError);
        assert!(out.detail.as_str().contains("bad"));
    }

    #[test]
    fn an_open_loop_core_asks_once_for_the_plan_and_proposes_it_action_by_action() {
        let (closed, state) = core();
        let mut cfg = closed.cfg.clone();
        cfg.method = MethodConfig::preset("io-think").unwrap();
        let mut core = ReasonCore::new(cfg);
        let p = core.cfg.problem.clone();
        let first = plan(1, 0, GrantReason::First);
        assert!(core.without_request(&first, &state, MonoTime(5)).is_none());
        let (req, _) = core.request(&first, &state);
        assert!(req.prompt.contains(prompt::PLAN_INSTRUCTION));
        assert!(req.prompt.contains(prompt::SYSTEM_PLAN));
        assert_eq!(req.answer_prefix, "Plan:");
        assert_eq!(req.c_output, 2048);
        // The plan: two valid actions of the plan's path, one the model made up.
        let a0 = first_valid(&core, &state);
        let mut s1 = state.clone();
        p.step(&mut s1, &p.parse_action(&state, &a0).unwrap())
            .unwrap();
        let a1 = p.valid_action_texts(&s1)[0].clone();
        let answer = format!("Plan:\n1. {a0}\n2. {a1}\n3. juggle(robot1, nothing3)\n4. {a0}\n");
        let mut out = Proposal::for_plan(&first, ProposalKind::ServerError, MonoTime(10));
        core.conclude(
            &first,
            &state,
            Ok(outcome(&answer, "zebra", StopReason::Natural)),
            &mut out,
        );
        assert_eq!(out.kind, ProposalKind::Valid);
        assert_eq!(out.answer.as_str(), a0);
        assert_eq!(
            out.action_id,
            action_id(&p, &p.parse_action(&state, &a0).unwrap()).0
        );
        assert_eq!(core.plan_left().count(), 3);
        // Later grants: at once, no thinking, checked against the grant's state.
        let next = |job| ThinkPlan {
            reason: GrantReason::PlanNext,
            ..plan(job, 1, GrantReason::PlanNext)
        };
        let q = core.without_request(&next(2), &s1, MonoTime(20)).unwrap();
        assert_eq!(
            (q.kind, q.answer.as_str()),
            (ProposalKind::Valid, a1.as_str())
        );
        assert_eq!(
            (q.started, q.ended, q.tokens),
            (MonoTime(20), MonoTime(20), 0)
        );
        assert_eq!(q.end, ThoughtEnd::NoThinking);
        let q = core.without_request(&next(3), &s1, MonoTime(30)).unwrap();
        assert_eq!(q.kind, ProposalKind::PlanInvalid);
        assert_eq!(q.detail.as_str(), "juggle(robot1, nothing3)");
        // Valid in the initial state, not in this one: invalid now.
        let q = core.without_request(&next(4), &s1, MonoTime(40)).unwrap();
        assert_eq!(q.kind, ProposalKind::PlanInvalid, "{}", q.answer.as_str());
        let q = core.without_request(&next(5), &s1, MonoTime(50)).unwrap();
        assert_eq!(q.kind, ProposalKind::PlanExhausted);
        // An answer with no action line, or none at all: plan_invalid with the reason.
        for result in [
            Ok(outcome("Plan:\nNo idea.\n", "", StopReason::Natural)),
            Err(ThinkError::EmptyAnswer),
        ] {
            let mut out = Proposal::for_plan(&first, ProposalKind::Valid, MonoTime(1));
            core.conclude(&first, &state, result, &mut out);
            assert_eq!(out.kind, ProposalKind::PlanInvalid);
            assert!(
                out.detail.as_str().contains("`Plan:`"),
                "{}",
                out.detail.as_str()
            );
            assert_eq!(core.plan_left().count(), 0);
        }
        // Any other grant needs a request.
        let (mut closed, _) = self::core();
        assert!(
            closed
                .without_request(&plan(7, 1, GrantReason::Serial), &state, MonoTime(1))
                .is_none()
        );
    }
}
