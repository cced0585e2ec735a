//! The execution core on a mock clock: every decision of the execution thread, checked
//! deterministically, with the simulated actuator on the same clock and a scripted
//! reasoner in place of the bridge. Open-loop methods run with the real reasoning core
//! (`ReasonCore`, which keeps the plan) and a scripted plan answer to its one request.

use std::collections::VecDeque;
use std::sync::Arc;

use iceoryx2_bb_container::string::String as _;
use pace_drivers::api::{
    Accepted, ActionCommand, Actuator, ActuatorStatus, CancelError, PollError, Step, SubmitError,
    WorldFingerprint, fixed_text,
};
use pace_drivers::cycle::CycleEngine;
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MockClock, MockClockHandle, MonoTime, Nanos};
use pace_drivers::timeline::{FaultPlan, TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, action_id};
use pace_executive::config::MethodConfig;
use pace_executive::events::{
    ActuatorChange, EndReason, ExecEvent, Gap, GapCause, GrantReason, Proposal, ProposalKind,
    StepOutcome, ThinkPlan, ThoughtEnd,
};
use pace_executive::run::exec::{ExecConfig, ExecCore, ExecIo, ExecOutcome, ServerRetry};
use pace_executive::run::reasoner::{ReasonConfig, ReasonCore};
use pace_llm_bridge::{Dialect, ServerConfig, Template, ThinkEnd, ThinkOutcome};
use pace_sim::{Problem, State};

/// What the scripted reasoner answers to a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Answer {
    /// The planner's next action for the plan's state, after this long.
    Right(Nanos),
    /// An action that is not valid.
    Invalid(Nanos),
    /// A server error.
    ServerError(Nanos),
    /// No answer at all (a thought that never ends).
    Silent,
}

struct TestIo {
    clock: MockClock,
    problem: Arc<Problem>,
    script: Box<dyn FnMut(&ThinkPlan) -> Answer>,
    plans: Vec<ThinkPlan>,
    events: Vec<ExecEvent>,
    due: VecDeque<(MonoTime, Proposal)>,
    gaps: VecDeque<Gap>,
    /// Open-loop methods: the real reasoning core, whose one request gets this answer.
    open: Option<OpenLoop>,
}

/// The reasoning side of an open-loop method: the real [`ReasonCore`] (it keeps the
/// plan), the plan answer its one request gets, and after how long.
struct OpenLoop {
    core: ReasonCore,
    answer: String,
    delay: Nanos,
    requests: u32,
}

impl OpenLoop {
    fn propose(&mut self, plan: &ThinkPlan, state: &State) -> (MonoTime, Proposal) {
        if let Some(p) = self.core.without_request(plan, state, plan.issued) {
            return (plan.issued, p);
        }
        self.requests += 1;
        let (req, _) = self.core.request(plan, state);
        assert!(
            pace_llm_bridge::oracle::is_plan_request(&req.prompt),
            "the one request asks for the plan"
        );
        let mut o = ThinkOutcome::empty(&req, ThinkEnd::Portable);
        o.answer = self.answer.clone();
        let mut p = Proposal::for_plan(plan, ProposalKind::ServerError, plan.issued);
        self.core.conclude(plan, state, Ok(o), &mut p);
        p.ended = plan.issued + self.delay;
        p.thinking_end = p.ended;
        (p.ended, p)
    }
}

impl ExecIo for TestIo {
    fn next_proposal(&mut self) -> Option<Proposal> {
        let now = self.clock.now();
        let i = self.due.iter().position(|(at, _)| *at <= now)?;
        self.due.remove(i).map(|(_, p)| p)
    }

    fn next_gap(&mut self) -> Option<Gap> {
        self.gaps.pop_front()
    }

    fn plan(&mut self, plan: &ThinkPlan, state: &State) -> Result<(), String> {
        self.plans.push(*plan);
        if plan.reason == GrantReason::Stop {
            return Ok(());
        }
        if let Some(open) = &mut self.open {
            let due = open.propose(plan, state);
            self.due.push_back(due);
            return Ok(());
        }
        let (kind, delay, action) = match (self.script)(plan) {
            Answer::Right(d) => {
                let a = pace_sim::plan::next_action(&self.problem, state)
                    .map_err(|e| e.to_string())?
                    .ok_or("no action at the goal")?;
                (ProposalKind::Valid, d, Some(a))
            }
            Answer::Invalid(d) => (ProposalKind::Invalid, d, None),
            Answer::ServerError(d) => (ProposalKind::ServerError, d, None),
            Answer::Silent => return Ok(()),
        };
        let mut p = Proposal::for_plan(plan, kind, plan.issued);
        p.ended = plan.issued + delay;
        p.thinking_end = p.ended;
        p.end = ThoughtEnd::Natural;
        p.tokens = plan.soft.min(50);
        if let Some(a) = action {
            p.action_id = action_id(&self.problem, &a).0;
        } else {
            p.detail = fixed_text("juggle is not a valid action");
        }
        self.due.push_back((p.ended, p));
        Ok(())
    }

    fn event(&mut self, e: &ExecEvent) {
        self.events.push(*e);
    }
}

type Core<'a> = ExecCore<'a, SimActuator<SimWorld, MockClock>, MockClock, TestIo>;

struct Episode {
    cfg: ExecConfig,
    clock: MockClock,
    handle: MockClockHandle,
    faults: FaultPlan,
}

const SCALE: f64 = 0.01;
const PERIOD: Nanos = Nanos::from_millis(1);

impl Episode {
    fn new(method: &str, limit: u32) -> Self {
        let problem =
            Arc::new(Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap());
        let (clock, handle) = MockClock::mock();
        Episode {
            cfg: ExecConfig {
                problem,
                method: MethodConfig::preset(method).unwrap(),
                time_scale: SCALE,
                limit,
                prefix: "unused".into(),
                period: PERIOD,
                time_limit: Nanos::from_secs_f64(3600.0),
                max_server_errors: 3,
                server_retry: ServerRetry::DEFAULT,
                actuator_recovery: Nanos::ZERO,
            },
            clock,
            handle,
            faults: FaultPlan::default(),
        }
    }

    fn core(&self, script: impl FnMut(&ThinkPlan) -> Answer + 'static) -> Core<'_> {
        let world = SimWorld::new(self.cfg.problem.clone());
        let mut initial = self.cfg.problem.initial_state();
        SimWorld::prepare(&mut initial);
        let act = SimActuator::new(
            world,
            initial,
            self.clock.clone(),
            TimelineConfig {
                model: TimeModel::scaled(SCALE),
                faults: self.faults.clone(),
                ..TimelineConfig::default()
            },
        );
        let io = TestIo {
            clock: self.clock.clone(),
            problem: self.cfg.problem.clone(),
            script: Box::new(script),
            plans: Vec::new(),
            events: Vec::new(),
            due: VecDeque::new(),
            gaps: VecDeque::new(),
            open: None,
        };
        ExecCore::new(&self.cfg, act, self.clock.clone(), io)
    }

    /// A core for an open-loop method whose one request answers `answer` after `delay`.
    fn open_core(&self, answer: &str, delay: Nanos) -> Core<'_> {
        let mut core = self.core(|p| panic!("no scripted answer for {p:?}"));
        core.io_mut().open = Some(OpenLoop {
            core: ReasonCore::new(ReasonConfig {
                problem: self.cfg.problem.clone(),
                method: self.cfg.method.clone(),
                server: ServerConfig::new("http://127.0.0.1:9", Dialect::Vllm),
                fallbacks: Vec::new(),
                template: Template::ChatMl,
            }),
            answer: answer.into(),
            delay,
            requests: 0,
        });
        core
    }

    /// Runs cycles until the core ends or `max_cycles` pass; `stop_at` requests a stop
    /// from that instant on.
    fn run<A: Actuator>(
        &self,
        mut core: ExecCore<'_, A, MockClock, TestIo>,
        max_cycles: u64,
        stop_at: Option<MonoTime>,
    ) -> (ExecOutcome, TestIo) {
        let mut engine = CycleEngine::new(self.clock.clone(), PERIOD).unwrap();
        core.start();
        for _ in 0..max_cycles {
            let tick = engine.wait();
            let stop = stop_at.is_some_and(|t| self.clock.now() >= t);
            if core.cycle(&tick, stop).is_break() {
                break;
            }
            engine.end_cycle();
        }
        let out = core.finish(engine.stats());
        let io = std::mem::replace(
            core.io_mut(),
            TestIo {
                clock: self.clock.clone(),
                problem: self.cfg.problem.clone(),
                script: Box::new(|_| Answer::Silent),
                plans: Vec::new(),
                events: Vec::new(),
                due: VecDeque::new(),
                gaps: VecDeque::new(),
                open: None,
            },
        );
        (out, io)
    }
}

fn ms(n: u64) -> Nanos {
    Nanos::from_millis(n)
}

fn steps(io: &TestIo) -> Vec<(u32, StepOutcome)> {
    io.events
        .iter()
        .filter_map(|e| match e {
            ExecEvent::Step(s) if s.end.is_some() => Some((s.step, s.outcome)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_ready_proposal_is_dispatched_at_the_action_end_and_the_next_thought_overlaps() {
    let ep = Episode::new("pace", 4);
    // Every thought takes 5 ms wall (0.5 nominal s): ready long before a 30 ms move ends.
    let core = ep.core(|_| Answer::Right(ms(5)));
    let (out, io) = ep.run(core, 10_000, None);
    assert_eq!(out.end.reason, EndReason::StepLimit, "{:?}", out.end);
    assert_eq!(out.records.len(), 4);
    // The first plan has no window; the next ones are pipelined with a deadline cut
    // before the running action's end.
    assert_eq!(io.plans[0].reason, GrantReason::First);
    assert_eq!(io.plans[0].soft, 50);
    assert!(io.plans[0].cut_at.is_none() && io.plans[0].action_end.is_none());
    let p1 = io.plans[1];
    assert_eq!(p1.reason, GrantReason::Pipelined);
    let (cut_at, end) = (p1.cut_at.unwrap(), p1.action_end.unwrap());
    let margin = Nanos::from_secs_f64(p1.answer_margin_s * SCALE);
    assert_eq!(cut_at, MonoTime(end.0 - margin.0));
    assert_eq!(end, out.records[0].event.expected_end);
    // Hand-overs: every later step started at its predecessor's end (within the cycle
    // the mock clock woke in), with no gap and a recorded hand-over latency.
    for w in out.records.windows(2) {
        let (a, b) = (&w[0].event, &w[1].event);
        assert_eq!(b.gap, b.start.saturating_since(a.end.unwrap()));
        assert!(b.gap <= PERIOD, "{:?}", b.gap);
        assert!(b.think_end <= a.end.unwrap());
    }
    assert_eq!(out.handover.summary().count, 3);
    assert_eq!(steps(&io).len(), 4);
    assert!(steps(&io).iter().all(|(_, o)| *o == StepOutcome::Succeeded));
    // Stop plan last, beyond every job.
    let last = io.plans.last().unwrap();
    assert_eq!(last.reason, GrantReason::Stop);
    assert!(
        io.plans[..io.plans.len() - 1]
            .iter()
            .all(|p| p.job < last.job)
    );
    assert!(
        matches!(io.events.last(), Some(ExecEvent::End(e)) if e.reason == EndReason::StepLimit)
    );
}

#[test]
fn a_failed_action_is_a_misprediction_and_the_thought_restarts_from_the_real_state() {
    let mut ep = Episode::new("pace", 4);
    ep.faults = FaultPlan::fail_steps(&[1]).unwrap();
    let core = ep.core(|_| Answer::Right(ms(5)));
    let (out, io) = ep.run(core, 20_000, None);
    assert_eq!(steps(&io)[1], (1, StepOutcome::Failed));
    assert_eq!(out.mispredictions, 1);
    let re = io
        .plans
        .iter()
        .find(|p| p.reason == GrantReason::Misprediction)
        .expect("a re-plan after the failure");
    // Re-thought with no window: the actuator is idle.
    assert!(re.cut_at.is_none() && re.action_end.is_none());
    assert_eq!(re.step, 2);
    // A failure raises alpha for the next plan (x1.5 from 0.8 after one success, ...).
    let before = io
        .plans
        .iter()
        .rev()
        .find(|p| p.step == 2 && p.reason == GrantReason::Pipelined)
        .unwrap();
    assert!(re.alpha > before.alpha, "{} > {}", re.alpha, before.alpha);
    // The step after the failure starts after a gap, with the re-planned job: the
    // proposal thought about the predicted state was never dispatched.
    assert!(out.records[2].event.gap > PERIOD);
    assert_eq!(out.records[2].event.job, re.job);
    assert_ne!(out.records[2].event.job, before.job);
}

#[test]
fn invalid_answers_are_retried_with_feedback_and_exhaust_the_episode() {
    let ep = Episode::new("pace", 10);
    let core = ep.core(|p| {
        if p.step == 0 {
            Answer::Right(ms(2))
        } else {
            Answer::Invalid(ms(2))
        }
    });
    let (out, io) = ep.run(core, 50_000, None);
    assert_eq!(out.end.reason, EndReason::Exhausted);
    // 3 exhausted steps x 5 tries each.
    assert_eq!(out.invalid, 15);
    let retries: Vec<u32> = io
        .plans
        .iter()
        .filter(|p| p.reason == GrantReason::RetryInvalid)
        .map(|p| p.tries)
        .collect();
    assert_eq!(&retries[..5], &[1, 2, 3, 4, 0]);
    assert_eq!(out.records.len(), 1);
    assert!(out.unaccepted_think > Nanos::ZERO);
}

#[test]
fn server_errors_are_retried_then_end_the_episode() {
    let ep = Episode::new("pace", 10);
    let mut n = 0;
    let core = ep.core(move |_| {
        n += 1;
        if n == 1 {
            Answer::ServerError(ms(1))
        } else if n == 2 {
            Answer::Right(ms(1))
        } else {
            Answer::ServerError(ms(1))
        }
    });
    let (out, io) = ep.run(core, 50_000, None);
    assert_eq!(out.end.reason, EndReason::ServerErrors);
    assert!(out.end.detail.as_deref().unwrap().contains("3 in a row"));
    assert_eq!(out.server_errors, 4);
    // The retry of a failed first thought is a retry with the first thought's budget.
    assert_eq!(io.plans[1].reason, GrantReason::RetryServer);
    assert_eq!(io.plans[1].soft, io.plans[0].soft);
    assert_eq!(out.records.len(), 1);
}

/// Instants at which the plans of `io` were issued, relative to the first.
fn issue_offsets(io: &TestIo) -> Vec<Nanos> {
    let t0 = io.plans[0].issued;
    io.plans
        .iter()
        .map(|p| p.issued.saturating_since(t0))
        .collect()
}

#[test]
fn a_failing_server_is_retried_after_a_doubling_backoff() {
    let ep = Episode::new("pace", 10);
    let core = ep.core(|_| Answer::ServerError(ms(1)));
    let (out, io) = ep.run(core, 50_000, None);
    assert_eq!(out.end.reason, EndReason::ServerErrors);
    // Failure at 1 ms, retry 100 ms later; failure at 102 ms, retry 200 ms later.
    let t = issue_offsets(&io);
    let (first, second) = (t[1], t[2] - t[1]);
    assert!(first >= ms(101) && first <= ms(103), "{first:?}");
    assert!(second >= ms(201) && second <= ms(203), "{second:?}");
    assert_eq!(
        out.records.len(),
        0,
        "nothing dispatched without a valid proposal"
    );
    let b = ServerRetry::DEFAULT;
    assert_eq!(
        (b.backoff(1), b.backoff(2), b.backoff(7), b.backoff(40)),
        (ms(100), ms(200), ms(5_000), ms(5_000))
    );
}

#[test]
fn an_outage_within_its_limit_holds_the_robot_and_then_resumes() {
    let mut ep = Episode::new("pace", 6);
    ep.cfg.server_retry.outage_limit = Nanos::from_secs_f64(2.0);
    // Step 1's thoughts fail five times in a row (0.1 + 0.2 + 0.4 + 0.8 s of backoff,
    // inside the 2 s allowance), then the server answers again.
    let mut failures = 0;
    let core = ep.core(move |p| {
        if p.step == 1 && failures < 5 {
            failures += 1;
            Answer::ServerError(ms(1))
        } else {
            Answer::Right(ms(5))
        }
    });
    let (out, io) = ep.run(core, 200_000, None);
    assert_eq!(out.end.reason, EndReason::StepLimit, "{:?}", out.end);
    assert_eq!(out.server_errors, 5);
    assert_eq!(out.records.len(), 6);
    // Step 1 started only after the outage, on the proposal of the retry that worked.
    let retries: Vec<_> = io
        .plans
        .iter()
        .filter(|p| p.reason == GrantReason::RetryServer)
        .collect();
    assert_eq!(retries.len(), 5);
    let ok_job = retries.last().unwrap().job;
    let s1 = &out.records[1].event;
    assert_eq!(s1.job, ok_job);
    assert!(
        s1.gap >= ms(1_500),
        "the robot waited out the outage: {:?}",
        s1.gap
    );
}

#[test]
fn an_outage_beyond_its_limit_ends_the_episode_with_a_typed_reason() {
    let mut ep = Episode::new("pace", 6);
    ep.cfg.server_retry.outage_limit = Nanos::from_secs_f64(2.0);
    let core = ep.core(|p| {
        if p.step == 0 {
            Answer::Right(ms(5))
        } else {
            Answer::ServerError(ms(1))
        }
    });
    let (out, _io) = ep.run(core, 200_000, None);
    assert_eq!(out.end.reason, EndReason::ServerErrors);
    // Six failures (0.1 .. 1.6 s of backoff) pass the 2 s allowance, not three.
    assert_eq!(out.server_errors, 6);
    let detail = out.end.detail.unwrap();
    assert!(detail.contains("6 in a row over"), "{detail}");
    assert_eq!(out.records.len(), 1);
}

#[test]
fn a_stop_cancels_the_running_action_and_records_it() {
    let ep = Episode::new("pace", 10);
    let core = ep.core(|_| Answer::Right(ms(5)));
    // 10 ms after the start: the first action (dispatched at ~5 ms) is still running.
    let stop_at = ep.handle.now() + ms(10);
    let (out, io) = ep.run(core, 10_000, Some(stop_at));
    assert_eq!(out.end.reason, EndReason::Interrupted);
    assert_eq!(out.cancel_error, None);
    assert_eq!(steps(&io), vec![(0, StepOutcome::Cancelled)]);
    assert_eq!(out.records[0].event.outcome, StepOutcome::Cancelled);
    assert!(!out.success);
}

#[test]
fn serial_methods_think_only_while_the_actuator_idles() {
    let ep = Episode::new("react-think", 3);
    let core = ep.core(|_| Answer::Right(ms(5)));
    let (out, io) = ep.run(core, 10_000, None);
    assert_eq!(out.records.len(), 3);
    for p in io.plans.iter().filter(|p| p.reason != GrantReason::Stop) {
        assert!(p.action_end.is_none() && p.cut_at.is_none(), "{p:?}");
    }
    assert!(
        io.plans[1..3]
            .iter()
            .all(|p| p.reason == GrantReason::Serial)
    );
    // Each plan is issued only once the previous action ended.
    for (p, prev) in io.plans[1..3].iter().zip(&out.records) {
        assert!(p.issued >= prev.event.end.unwrap());
    }
}

#[test]
fn a_watchdog_gap_is_attached_to_its_step_even_when_it_arrives_first() {
    let ep = Episode::new("pace", 3);
    let mut core = ep.core(|_| Answer::Right(ms(5)));
    // The watchdog reports step 1's gap before step 1 is dispatched.
    core.io_mut().gaps.push_back(Gap {
        job: pace_executive::events::JobId(2),
        step: 1,
        cause: GapCause::Overrun,
        deadline: MonoTime(1),
        ready: MonoTime(2),
    });
    let (out, _) = ep.run(core, 10_000, None);
    assert_eq!(out.records[1].cause, Some(GapCause::Overrun));
    assert_eq!(out.records[0].cause, None);
}

#[test]
fn a_silent_reasoner_leaves_the_robot_idle_until_the_stop() {
    let ep = Episode::new("pace", 3);
    let core = ep.core(|_| Answer::Silent);
    let (out, io) = ep.run(core, 200, None);
    // 200 cycles later nothing was dispatched and only the first plan was issued.
    assert_eq!(out.records.len(), 0);
    assert_eq!(io.plans.len(), 2); // the first plan, then the stop plan of finish()
    assert!(out.action_text_of(0).is_none());
}

trait OutcomeExt {
    fn action_text_of(&self, step: usize) -> Option<String>;
}

impl OutcomeExt for ExecOutcome {
    fn action_text_of(&self, step: usize) -> Option<String> {
        self.records
            .get(step)
            .map(|r| r.event.action.as_str().to_string())
    }
}

#[test]
fn a_right_answer_every_time_reaches_the_goal_and_ends_there() {
    let ep = Episode::new("pace", 100);
    let core = ep.core(|_| Answer::Right(ms(5)));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::Goal, "{:?}", out.end);
    assert!(out.success);
    // The planner's plan is followed to its end: as many steps as it has actions, and no
    // further plan after the goal but the stop plan.
    let p = &ep.cfg.problem;
    let plan_len = pace_sim::plan::fast_plan(p, &p.initial_state(), &Default::default())
        .unwrap()
        .actions
        .len();
    assert_eq!(out.records.len(), plan_len);
    assert!(steps(&io).iter().all(|(_, o)| *o == StepOutcome::Succeeded));
    assert!(matches!(io.events.last(), Some(ExecEvent::End(e)) if e.reason == EndReason::Goal));
}

#[test]
fn the_time_limit_ends_the_episode_at_the_limit() {
    let mut ep = Episode::new("pace", 100);
    // 100 ms of wall time: the first action (a 30 ms move at this scale) and a few more.
    ep.cfg.time_limit = ms(100);
    let core = ep.core(|_| Answer::Right(ms(5)));
    let t0 = ep.handle.now();
    let (out, _) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::TimeLimit, "{:?}", out.end);
    assert!(!out.success);
    assert!(!out.records.is_empty());
    // Ended within the cycle after the limit passed, not before.
    let ended = out.records.last().unwrap().event.end.unwrap();
    assert!(ended >= t0 + ms(100), "{ended:?}");
    assert!(ended <= t0 + ms(100) + PERIOD + PERIOD, "{ended:?}");
}

/// The planner's plan for the test instance, as action texts (7 actions).
fn oracle_plan(ep: &Episode) -> Vec<String> {
    let p = &ep.cfg.problem;
    pace_sim::plan::fast_plan(p, &p.initial_state(), &Default::default())
        .unwrap()
        .actions
        .iter()
        .map(|a| p.action_text(a))
        .collect()
}

fn plan_answer(actions: &[String]) -> String {
    let mut s = "Plan:\n".to_string();
    for (i, a) in actions.iter().enumerate() {
        s.push_str(&format!("{}. {a}\n", i + 1));
    }
    s
}

/// What every open-loop episode shares: one request, its time on the first step only,
/// and `plan_next` grants without thinking or budget for every later step.
fn assert_open_loop(out: &ExecOutcome, io: &TestIo, think: Nanos) {
    assert_eq!(io.open.as_ref().map(|o| o.requests), Some(1), "one request");
    let plans: Vec<&ThinkPlan> = io
        .plans
        .iter()
        .filter(|p| p.reason != GrantReason::Stop)
        .collect();
    assert_eq!(plans[0].reason, GrantReason::First);
    for p in &plans[1..] {
        assert_eq!(p.reason, GrantReason::PlanNext, "{p:?}");
        assert!(!p.think && p.soft == 0 && p.hard_cap == 0 && p.tier.is_none());
        assert!(p.cut_at.is_none() && p.action_end.is_none());
    }
    for (i, r) in out.records.iter().enumerate() {
        let want = if i == 0 { think } else { Nanos::ZERO };
        assert_eq!(r.event.think, want, "think time of step {i}");
        if i > 0 {
            // Dispatched as soon as the last action ended: no thinking in between.
            let prev = out.records[i - 1].event.end.unwrap();
            assert!(r.event.start.saturating_since(prev) <= PERIOD, "step {i}");
            assert_eq!(r.event.thought_end, ThoughtEnd::NoThinking);
        }
    }
}

#[test]
fn an_open_loop_plan_that_is_right_reaches_the_goal() {
    let ep = Episode::new("io", 100);
    let plan = oracle_plan(&ep);
    let core = ep.open_core(&plan_answer(&plan), ms(40));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::Goal, "{:?}", out.end);
    assert!(out.success);
    let ran: Vec<String> = (0..out.records.len())
        .filter_map(|i| out.action_text_of(i))
        .collect();
    assert_eq!(ran, plan);
    assert_open_loop(&out, &io, ms(40));
    assert!(steps(&io).iter().all(|(_, o)| *o == StepOutcome::Succeeded));
}

#[test]
fn an_open_loop_plan_that_runs_out_ends_the_episode_plan_exhausted() {
    let ep = Episode::new("io-think", 100);
    let plan = oracle_plan(&ep);
    let core = ep.open_core(&plan_answer(&plan[..3]), ms(90));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::PlanExhausted, "{:?}", out.end);
    assert_eq!(out.end.detail, None);
    assert!(!out.success);
    assert_eq!(out.records.len(), 3);
    assert_open_loop(&out, &io, ms(90));
    // The one request thinks (io-think); the step after the plan asked and got nothing.
    assert!(io.plans[0].think && io.plans[0].hard_cap > 0);
    let asked: Vec<GrantReason> = io
        .plans
        .iter()
        .filter(|p| p.step == 3)
        .map(|p| p.reason)
        .collect();
    assert_eq!(asked, [GrantReason::PlanNext, GrantReason::Stop]);
    assert!(
        matches!(io.events.last(), Some(ExecEvent::End(e)) if e.reason == EndReason::PlanExhausted)
    );
}

#[test]
fn an_open_loop_action_not_valid_in_the_actual_state_ends_the_episode_without_retry() {
    let ep = Episode::new("io", 100);
    let plan = oracle_plan(&ep);
    // An invalid string as the third action: two steps run, then the episode ends.
    let mut bad = plan.clone();
    bad[2] = "juggle(robot1, nothing3)".into();
    let core = ep.open_core(&plan_answer(&bad), ms(40));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::PlanInvalid, "{:?}", out.end);
    assert_eq!(out.end.detail.as_deref(), Some("juggle(robot1, nothing3)"));
    assert_eq!((out.records.len(), out.invalid), (2, 1));
    assert_open_loop(&out, &io, ms(40));
    assert!(
        io.plans
            .iter()
            .all(|p| p.reason != GrantReason::RetryInvalid)
    );
    assert!(matches!(io.events.last(), Some(ExecEvent::End(e))
        if e.reason == EndReason::PlanInvalid && e.detail.as_str() == "juggle(robot1, nothing3)"));
    // A valid action of the plan's own prediction that the actual state does not allow:
    // the second action skipped, the third is due in a state where it is not valid.
    let skipped = [plan[0].clone(), plan[2].clone(), plan[3].clone()];
    let core = ep.open_core(&plan_answer(&skipped), ms(40));
    let (out, _) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::PlanInvalid, "{:?}", out.end);
    assert_eq!(out.end.detail.as_deref(), Some(plan[2].as_str()));
    assert_eq!(out.records.len(), 1);
}

#[test]
fn an_open_loop_plan_with_no_action_line_ends_before_the_first_step() {
    let ep = Episode::new("io", 100);
    let core = ep.open_core("I am sorry, I cannot plan this.", ms(40));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::PlanInvalid, "{:?}", out.end);
    assert!(
        out.end.detail.as_deref().unwrap().contains("`Plan:`"),
        "{:?}",
        out.end
    );
    assert!(out.records.is_empty());
    // Its thinking is the episode's thinking all the same.
    assert_eq!(out.unaccepted_think, ms(40));
    assert_eq!(io.open.as_ref().unwrap().requests, 1);
}

#[test]
fn an_open_loop_plan_longer_than_the_step_limit_stops_at_the_limit() {
    let ep = Episode::new("io", 4);
    let plan = oracle_plan(&ep);
    let core = ep.open_core(&plan_answer(&plan), ms(40));
    let (out, io) = ep.run(core, 100_000, None);
    assert_eq!(out.end.reason, EndReason::StepLimit, "{:?}", out.end);
    assert_eq!(out.records.len(), 4);
    assert_open_loop(&out, &io, ms(40));
    // The plan's rest stays on the reasoning side, unproposed.
    assert_eq!(
        io.open.as_ref().unwrap().core.plan_left().count(),
        plan.len() - 4
    );
}

/// What the test does to the [`Flaky`] actuator.
#[derive(Debug, Default)]
struct FlakyCtl {
    /// The process is gone: nothing is heard.
    down: bool,
    /// When it comes back, it is a fresh process at the instance's initial world (a
    /// restarted `pace actuator`); otherwise the same one (it had stalled).
    restarted: bool,
}

/// The simulated actuator as an external process that can die and come back: lost
/// (sticky, as `Iceoryx2Actuator`) once `down`, heard again through `reconnect` once not.
struct Flaky {
    inner: SimActuator<SimWorld, MockClock>,
    fresh: Box<dyn Fn() -> SimActuator<SimWorld, MockClock>>,
    ctl: std::rc::Rc<std::cell::RefCell<FlakyCtl>>,
    lost: Option<MonoTime>,
    clock: MockClock,
}

impl Actuator for Flaky {
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError> {
        if self.lost.is_some() || self.ctl.borrow().down {
            return Err(SubmitError::Lost);
        }
        self.inner.submit(cmd)
    }
    fn cancel(&mut self, step: Step) -> Result<(), CancelError> {
        if self.lost.is_some() || self.ctl.borrow().down {
            return Err(CancelError::Lost);
        }
        self.inner.cancel(step)
    }
    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        if self.ctl.borrow().down && self.lost.is_none() {
            self.lost = Some(self.clock.now());
        }
        // A stalled process keeps running its timeline meanwhile.
        let s = self.inner.poll()?;
        Ok(match self.lost {
            Some(since) => ActuatorStatus::Lost { since },
            None => s,
        })
    }
    fn status(&self) -> ActuatorStatus {
        match self.lost {
            Some(since) => ActuatorStatus::Lost { since },
            None => self.inner.status(),
        }
    }
    fn reconnect(&mut self) -> Result<Option<ActuatorStatus>, PollError> {
        if self.lost.is_none() {
            return self.poll().map(Some);
        }
        let ctl = self.ctl.borrow();
        if ctl.down {
            return Ok(None);
        }
        if ctl.restarted {
            self.inner = (self.fresh)();
        }
        drop(ctl);
        self.lost = None;
        self.inner.poll().map(Some)
    }
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        if self.lost.is_some() {
            return None;
        }
        self.inner.world_fingerprint()
    }
}

impl Episode {
    /// A core over a [`Flaky`] actuator that waits `recovery` for a lost one; the
    /// returned handle takes it down and brings it back.
    fn flaky_core(
        &mut self,
        recovery: Nanos,
        script: impl FnMut(&ThinkPlan) -> Answer + 'static,
    ) -> (
        ExecCore<'_, Flaky, MockClock, TestIo>,
        std::rc::Rc<std::cell::RefCell<FlakyCtl>>,
    ) {
        self.cfg.actuator_recovery = recovery;
        let (problem, clock) = (self.cfg.problem.clone(), self.clock.clone());
        let fresh = move || {
            let mut initial = problem.initial_state();
            SimWorld::prepare(&mut initial);
            SimActuator::new(
                SimWorld::new(problem.clone()),
                initial,
                clock.clone(),
                TimelineConfig {
                    model: TimeModel::scaled(SCALE),
                    ..TimelineConfig::default()
                },
            )
        };
        let ctl = std::rc::Rc::new(std::cell::RefCell::new(FlakyCtl::default()));
        let act = Flaky {
            inner: fresh(),
            fresh: Box::new(fresh),
            ctl: ctl.clone(),
            lost: None,
            clock: self.clock.clone(),
        };
        let io = TestIo {
            clock: self.clock.clone(),
            problem: self.cfg.problem.clone(),
            script: Box::new(script),
            plans: Vec::new(),
            events: Vec::new(),
            due: VecDeque::new(),
            gaps: VecDeque::new(),
            open: None,
        };
        (ExecCore::new(&self.cfg, act, self.clock.clone(), io), ctl)
    }
}

/// Runs `core` cycle by cycle; `at_cycle(i, now, ctl)` may take the actuator down or
/// bring it back.
fn run_flaky(
    ep_clock: &MockClock,
    mut core: ExecCore<'_, Flaky, MockClock, TestIo>,
    ctl: &std::cell::RefCell<FlakyCtl>,
    max_cycles: u64,
    mut at_cycle: impl FnMut(&ExecCore<'_, Flaky, MockClock, TestIo>, &mut FlakyCtl),
) -> (ExecOutcome, Vec<ExecEvent>) {
    let mut engine = CycleEngine::new(ep_clock.clone(), PERIOD).unwrap();
    core.start();
    for _ in 0..max_cycles {
        let tick = engine.wait();
        at_cycle(&core, &mut ctl.borrow_mut());
        if core.cycle(&tick, false).is_break() {
            break;
        }
        engine.end_cycle();
    }
    let out = core.finish(engine.stats());
    (out, core.io().events.clone())
}

fn actuator_changes(events: &[ExecEvent]) -> Vec<(ActuatorChange, u32)> {
    events
        .iter()
        .filter_map(|e| match e {
            ExecEvent::Actuator(a) => Some((a.change, a.step)),
            _ => None,
        })
        .collect()
}

/// No dispatch between a loss and the following resume.
fn assert_held_while_down(events: &[ExecEvent]) {
    let mut down = false;
    for e in events {
        match e {
            ExecEvent::Actuator(a) => {
                down = !matches!(a.change, ActuatorChange::Resumed);
            }
            ExecEvent::Step(s) if s.end.is_none() => {
                assert!(
                    !down,
                    "step {} dispatched while the actuator was down",
                    s.step
                );
            }
            _ => {}
        }
    }
}

#[test]
fn without_a_recovery_timeout_a_lost_actuator_ends_the_episode_at_once() {
    let mut ep = Episode::new("pace", 20);
    let clock = ep.clock.clone();
    let (core, ctl) = ep.flaky_core(Nanos::ZERO, |_| Answer::Right(ms(5)));
    let (out, events) = run_flaky(&clock, core, &ctl, 20_000, |c, ctl| {
        if c.steps().len() == 2 {
            ctl.down = true;
        }
    });
    assert_eq!(out.end.reason, EndReason::ActuatorFault);
    assert_eq!(out.end.detail.as_deref(), Some("actuator lost"));
    assert!(actuator_changes(&events).is_empty(), "no recovery events");
}

#[test]
fn a_lost_actuator_is_awaited_and_a_restart_with_the_models_world_resumes_the_episode() {
    let mut ep = Episode::new("pace", 20);
    let clock = ep.clock.clone();
    let (core, ctl) = ep.flaky_core(ms(500), |_| Answer::Right(ms(5)));
    let mut down_at = None;
    let (out, events) = run_flaky(&clock, core, &ctl, 50_000, |c, ctl| {
        let now = clock.now();
        // Lost while step 0 runs (nothing has changed the world yet); back 200 ms later
        // as a fresh process at the initial world.
        if c.steps().len() == 1 && down_at.is_none() {
            ctl.down = true;
            ctl.restarted = true;
            down_at = Some(now);
        }
        if down_at.is_some_and(|t| now >= t + ms(200)) {
            ctl.down = false;
        }
    });
    assert_eq!(out.end.reason, EndReason::Goal, "{:?}", out.end);
    assert_eq!(out.records[0].event.outcome, StepOutcome::Lost);
    assert_eq!(
        actuator_changes(&events),
        vec![
            (ActuatorChange::Lost, 0),
            (ActuatorChange::Back, 1),
            (ActuatorChange::Resumed, 1)
        ]
    );
    assert_held_while_down(&events);
    // The lost step is planned again (a misprediction: its predicted result never came)
    // and dispatched as step 1, the same action, after the resume.
    assert_eq!(out.records[1].event.action, out.records[0].event.action);
    assert!(out.mispredictions >= 1);
    let resumed = events
        .iter()
        .find_map(|e| match e {
            ExecEvent::Actuator(a) if a.change == ActuatorChange::Resumed => Some(*a),
            _ => None,
        })
        .unwrap();
    assert_eq!(resumed.world, resumed.model);
    assert!(resumed.at >= down_at.unwrap() + ms(200));
    assert!(out.records[1].event.start >= resumed.at);
}

#[test]
fn a_restarted_actuator_whose_world_is_not_the_models_ends_the_episode_world_diverged() {
    let mut ep = Episode::new("pace", 20);
    let clock = ep.clock.clone();
    let (core, ctl) = ep.flaky_core(ms(500), |_| Answer::Right(ms(5)));
    let mut down_at = None;
    let (out, events) = run_flaky(&clock, core, &ctl, 50_000, |c, ctl| {
        let now = clock.now();
        // Lost while step 2 runs: two actions had changed the world; the restarted
        // process starts at the initial one.
        if c.steps().len() == 3 && down_at.is_none() {
            ctl.down = true;
            ctl.restarted = true;
            down_at = Some(now);
        }
        if down_at.is_some_and(|t| now >= t + ms(100)) {
            ctl.down = false;
        }
    });
    assert_eq!(out.end.reason, EndReason::WorldDiverged, "{:?}", out.end);
    assert!(
        out.end
            .detail
            .as_deref()
            .unwrap()
            .contains("came back with world"),
        "{:?}",
        out.end
    );
    assert_eq!(out.records.len(), 3, "nothing dispatched after the loss");
    assert_eq!(out.records[2].event.outcome, StepOutcome::Lost);
    assert_eq!(
        actuator_changes(&events),
        vec![
            (ActuatorChange::Lost, 2),
            (ActuatorChange::Back, 3),
            (ActuatorChange::Diverged, 3)
        ]
    );
    let diverged = events
        .iter()
        .find_map(|e| match e {
            ExecEvent::Actuator(a) if a.change == ActuatorChange::Diverged => Some(*a),
            _ => None,
        })
        .unwrap();
    assert_ne!(diverged.world, diverged.model);
    assert_eq!(diverged.model, out.records[1].event.world);
}

#[test]
fn a_stalled_actuator_that_is_heard_again_idle_with_the_same_world_resumes() {
    let mut ep = Episode::new("react", 20);
    let clock = ep.clock.clone();
    // Serial: the actuator idles while the model thinks (20 ms); it stalls then.
    let (core, ctl) = ep.flaky_core(ms(500), |_| Answer::Right(ms(20)));
    let mut down_at = None;
    let (out, events) = run_flaky(&clock, core, &ctl, 50_000, |c, ctl| {
        let now = clock.now();
        let idle = c.actuator().inner.status().is_ready();
        if c.steps().len() == 2 && idle && down_at.is_none() {
            ctl.down = true;
            down_at = Some(now);
        }
        if down_at.is_some_and(|t| now >= t + ms(60)) {
            ctl.down = false;
        }
    });
    assert_eq!(out.end.reason, EndReason::Goal, "{:?}", out.end);
    assert_eq!(
        actuator_changes(&events),
        vec![
            (ActuatorChange::Lost, 2),
            (ActuatorChange::Back, 2),
            (ActuatorChange::Resumed, 2)
        ]
    );
    assert_held_while_down(&events);
    assert!(
        out.records
            .iter()
            .all(|r| r.event.outcome == StepOutcome::Succeeded)
    );
}

#[test]
fn an_actuator_not_back_by_the_recovery_deadline_ends_the_episode_actuator_fault() {
    let mut ep = Episode::new("pace", 20);
    let clock = ep.clock.clone();
    let (core, ctl) = ep.flaky_core(ms(300), |_| Answer::Right(ms(5)));
    let mut down_at = None;
    let (out, events) = run_flaky(&clock, core, &ctl, 50_000, |c, ctl| {
        if c.steps().len() == 2 && down_at.is_none() {
            ctl.down = true;
            down_at = Some(clock.now());
        }
    });
    assert_eq!(out.end.reason, EndReason::ActuatorFault);
    assert!(
        out.end
            .detail
            .as_deref()
            .unwrap()
            .contains("not back within 0.300 s"),
        "{:?}",
        out.end
    );
    assert_eq!(
        actuator_changes(&events),
        vec![(ActuatorChange::Lost, 1), (ActuatorChange::Timeout, 2)]
    );
    assert_held_while_down(&events);
    let timeout = events
        .iter()
        .find_map(|e| match e {
            ExecEvent::Actuator(a) if a.change == ActuatorChange::Timeout => Some(a.at),
            _ => None,
        })
        .unwrap();
    // Detected lost in the cycle it went down; given up one period after the deadline
    // at the latest.
    let lost_at = down_at.unwrap();
    assert!(timeout >= lost_at + ms(300) && timeout <= lost_at + ms(300) + PERIOD + PERIOD);
}

/// An actuator whose world and reset answer are set by the test.
struct Scripted {
    world: Option<WorldFingerprint>,
    reset: Result<Option<WorldFingerprint>, pace_drivers::api::ResetError>,
}

impl Actuator for Scripted {
    fn submit(&mut self, _: &ActionCommand) -> Result<Accepted, SubmitError> {
        Err(SubmitError::InvalidAction)
    }
    fn cancel(&mut self, _: Step) -> Result<(), CancelError> {
        Err(CancelError::NotRunning)
    }
    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        Ok(ActuatorStatus::Idle)
    }
    fn status(&self) -> ActuatorStatus {
        ActuatorStatus::Idle
    }
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        self.world
    }
    fn reset(
        &mut self,
        _: pace_drivers::api::InstanceRef<'_>,
    ) -> Result<(), pace_drivers::api::ResetError> {
        let after = self.reset?;
        self.world = after;
        Ok(())
    }
}

#[test]
fn an_episode_starts_only_on_the_instance_initial_world() {
    use pace_drivers::api::ResetError;
    use pace_executive::run::exec::{WorldAtStart, WorldStartError, prepare_world};
    let e = Episode::new("pace", 20);
    let p = e.cfg.problem.clone();
    let initial = WorldFingerprint(p.initial_state().fingerprint());
    // A simulated actuator that ran a step: it resets to the initial world.
    let mut sim = SimActuator::new(
        SimWorld::new(p.clone()),
        p.initial_state(),
        e.clock.clone(),
        TimelineConfig {
            model: TimeModel::scaled(SCALE),
            ..TimelineConfig::default()
        },
    );
    let first = p.valid_actions(&p.initial_state())[0];
    let model = TimeModel::scaled(SCALE);
    let acc = sim
        .submit(&pace_drivers::world::command_for(&p, 0, &first, &model))
        .unwrap();
    e.handle.advance(acc.expected_end - acc.start);
    sim.poll().unwrap();
    assert_ne!(sim.world_fingerprint(), Some(initial));
    assert_eq!(prepare_world(&mut sim, &p), Ok(WorldAtStart::Reset));
    assert_eq!(sim.world_fingerprint(), Some(initial));

    let scripted = |world, reset| Scripted { world, reset };
    // Cannot reset: its world must be the initial one, or it reports none.
    let mut a = scripted(Some(initial), Err(ResetError::Unsupported));
    assert_eq!(prepare_world(&mut a, &p), Ok(WorldAtStart::Matched));
    let mut a = scripted(None, Err(ResetError::Unsupported));
    assert_eq!(prepare_world(&mut a, &p), Ok(WorldAtStart::Unchecked));
    let mut a = scripted(Some(WorldFingerprint(7)), Err(ResetError::UnknownInstance));
    let err = prepare_world(&mut a, &p).unwrap_err();
    assert!(
        matches!(
            err,
            WorldStartError::Differs {
                world: 7,
                why: ResetError::UnknownInstance,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("0_cheese_sandwich seed 42"),
        "{err}"
    );
    // Reset, but to another world; busy or lost: refused.
    let mut a = scripted(Some(initial), Ok(Some(WorldFingerprint(9))));
    assert!(matches!(
        prepare_world(&mut a, &p),
        Err(WorldStartError::ResetMismatch { world: 9, .. })
    ));
    for why in [
        ResetError::Busy { running: 3 },
        ResetError::Lost,
        ResetError::Timeout,
    ] {
        let mut a = scripted(Some(initial), Err(why));
        assert_eq!(
            prepare_world(&mut a, &p),
            Err(WorldStartError::Unavailable {
                instance: "synchronous/0_cheese_sandwich seed 42".into(),
                why
            })
        );
    }
}
