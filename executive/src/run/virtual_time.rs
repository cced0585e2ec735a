//! The deterministic virtual-time mode (`pace run --clock virtual`): the execution,
//! watchdog and reasoning cores of the real-time mode, in one thread, under a
//! discrete-event scheduler on a [`MockClock`]. The synthetic reasoning model is called
//! in process ([`VirtualModel`]: its token times come from its rate model) and the
//! simulated actuator runs on the same clock. Nothing sleeps and nothing is sent over a
//! socket or a bus, so the same spec gives the same episode, bit for bit, and an episode
//! takes milliseconds.
//!
//! How it differs from real time, by construction:
//! - The execution core acts at event instants (an action's end, a proposal's arrival,
//!   the watchdog's deadline) instead of on 1 kHz cycle boundaries: hand-overs take no
//!   time and wake-up jitter is zero.
//! - The watchdog cuts exactly at `cut_at`; the bridge's cut latency and the loopback
//!   round trips are zero.
//! - Token arrival times are the model's (no scheduling noise), so where a real deadline
//!   cut lands between two tokens the virtual one may keep one token more or less, and
//!   the answer's correctness (drawn from the token count) may differ from there on.
//!
//! Decisions that do not hinge on sub-millisecond timing come out the same as in real
//! time (`tests/tests/virtual_time.rs` checks a fixed budget and a serial baseline).
//!
//! A plan the reasoning core answers without a request (an open-loop method's next plan
//! action) is answered at the instant the reasoning side takes it: no model call, zero
//! think time, and the execution core runs again at that instant.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use pace_drivers::cycle::{CycleStats, Tick};
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::sim::SimActuator;
use pace_drivers::time::{Clock, MockClock, MockClockHandle, MonoTime, Nanos, TimeScale};
use pace_drivers::timeline::{FaultPlan, TimeModel, TimelineConfig};
use pace_drivers::world::SimWorld;
use pace_llm_bridge::synthetic::{SyntheticConfig, VirtualModel, VirtualThought};
use pace_llm_bridge::{Oracle, ThinkRequest};
use pace_sim::State;

use super::exec::{ExecConfig, ExecCore, ExecIo};
use super::reasoner::{PROGRESS_EVERY, ReasonConfig, ReasonCore};
use super::recorder::{TraceFormat, write_record};
use super::watchdog::{CutPort, WatchdogConfig, WatchdogCore};
use super::{CUT_LATENCY_LIMIT, RunError, RunSpec, STALL_LIMIT_S, Summary};
use crate::events::{
    EndReason, ExecEvent, Gap, GrantReason, JobId, Phase, Progress, Proposal, ProposalKind,
    ThinkPlan, WatchdogEvent,
};

/// The virtual clock starts here (any instant works; zero means "unset" in events).
const VIRTUAL_START: MonoTime = MonoTime(1_000_000_000);

/// The execution core's side of the scheduler.
#[derive(Debug, Default)]
struct VirtualIo {
    plans: Vec<(ThinkPlan, State)>,
    events: Vec<ExecEvent>,
    proposals: VecDeque<Proposal>,
    gaps: VecDeque<Gap>,
}

impl ExecIo for VirtualIo {
    fn next_proposal(&mut self) -> Option<Proposal> {
        self.proposals.pop_front()
    }
    fn next_gap(&mut self) -> Option<Gap> {
        self.gaps.pop_front()
    }
    fn plan(&mut self, plan: &ThinkPlan, state: &State) -> Result<(), String> {
        self.plans.push((*plan, state.clone()));
        Ok(())
    }
    fn event(&mut self, e: &ExecEvent) {
        self.events.push(*e);
    }
}

/// The thought the reasoning side is carrying out.
struct InFlight {
    plan: ThinkPlan,
    state: State,
    req: ThinkRequest,
    feedback: bool,
    started: MonoTime,
    thought: Result<VirtualThought, pace_llm_bridge::ThinkError>,
    cut: bool,
}

impl InFlight {
    /// Until when a cut lands (the thinking phase; the whole request if it failed).
    fn streaming_until(&self) -> MonoTime {
        match &self.thought {
            Ok(t) => self.started + Nanos(t.timeline.thinking_done.as_nanos() as u64),
            Err(_) => self.started,
        }
    }
    fn done_at(&self) -> MonoTime {
        match &self.thought {
            Ok(t) => self.started + Nanos(t.timeline.end.as_nanos() as u64),
            Err(_) => self.started,
        }
    }
}

/// The watchdog's cutter in virtual time: a cut lands on the thought in flight while it
/// is in its thinking phase, and is carried out by the scheduler.
struct VirtualCutter<'a> {
    in_flight: Option<&'a InFlight>,
    now: MonoTime,
    requested: Option<JobId>,
}

impl CutPort for VirtualCutter<'_> {
    fn cut(&mut self, job: JobId) -> bool {
        let Some(f) = self.in_flight else {
            return false;
        };
        if f.plan.job != job || f.cut || self.now >= f.streaming_until() || self.requested.is_some()
        {
            return false;
        }
        self.requested = Some(job);
        true
    }
}

/// Everything one virtual episode needs besides the spec.
pub struct VirtualSetup {
    /// The synthetic model's parameters (rates already scaled like the real server's).
    pub model: SyntheticConfig,
    /// Its oracle.
    pub oracle: Arc<dyn Oracle>,
    /// Faults of the simulated actuator.
    pub faults: FaultPlan,
}

impl std::fmt::Debug for VirtualSetup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VirtualSetup")
            .field("model", &self.model)
            .field("faults", &self.faults)
            .finish_non_exhaustive()
    }
}

struct Scheduler<'a> {
    clock: MockClock,
    handle: MockClockHandle,
    core: ExecCore<'a, SimActuator<SimWorld, MockClock>, MockClock, VirtualIo>,
    watchdog: WatchdogCore,
    watchdog_wake: Option<MonoTime>,
    reasoner: ReasonCore,
    model: VirtualModel,
    in_flight: Option<InFlight>,
    waiting: Option<(ThinkPlan, State)>,
    format: TraceFormat,
    trace: Option<(std::io::BufWriter<std::fs::File>, std::path::PathBuf)>,
    progress: bool,
    trace_error: Option<RunError>,
    cycles: u64,
    period: Nanos,
}

impl Scheduler<'_> {
    fn record(&mut self, f: impl FnOnce(&mut TraceFormat) -> super::recorder::Record) {
        if self.trace.is_none() && !self.progress {
            return;
        }
        let r = f(&mut self.format);
        if self.progress
            && let Some(l) = &r.line
        {
            eprintln!("{l}");
        }
        if let Some((w, path)) = &mut self.trace
            && let Err(source) = write_record(w, &r)
            && self.trace_error.is_none()
        {
            self.trace_error = Some(RunError::Trace {
                path: path.clone(),
                source,
            });
        }
    }

    fn now(&self) -> MonoTime {
        self.clock.now()
    }

    /// One execution cycle at the current instant, then everything it caused.
    fn exec_cycle(&mut self) {
        let now = self.now();
        // A deadline one period back: the core's "action ends before the next cycle"
        // wake-up never applies, the scheduler wakes it at that end itself.
        let tick = Tick {
            index: self.cycles,
            deadline: MonoTime(now.0.saturating_sub(self.period.0)),
            woke: now,
            latency: Nanos::ZERO,
        };
        self.cycles += 1;
        let _ = self.core.cycle(&tick, false);
        self.drain_exec();
    }

    fn drain_exec(&mut self) {
        let events = std::mem::take(&mut self.core.io_mut().events);
        for e in &events {
            self.record(|f| f.exec(e));
        }
        let plans = std::mem::take(&mut self.core.io_mut().plans);
        for (plan, state) in plans {
            self.record(|f| f.plan(&plan));
            self.watchdog_plan(&plan);
            if plan.reason == GrantReason::Stop {
                continue;
            }
            // The reasoning side takes the newest plan once it is free.
            self.waiting = Some((plan, state));
        }
        self.start_waiting();
        self.watchdog_time();
    }

    /// Runs `f` on the watchdog with a cutter on the thought in flight, then carries out
    /// its cut and records its events; returns what `f` returned.
    fn with_watchdog<R>(
        &mut self,
        f: impl FnOnce(
            &mut WatchdogCore,
            MonoTime,
            &mut VirtualCutter<'_>,
            &mut dyn FnMut(WatchdogEvent),
        ) -> R,
    ) -> R {
        let now = self.clock.now();
        let mut cutter = VirtualCutter {
            in_flight: self.in_flight.as_ref(),
            now,
            requested: None,
        };
        let mut out = Vec::new();
        let r = f(&mut self.watchdog, now, &mut cutter, &mut |e| out.push(e));
        let requested = cutter.requested;
        self.after_watchdog(requested, out);
        r
    }

    fn watchdog_plan(&mut self, plan: &ThinkPlan) {
        self.with_watchdog(|wd, now, cutter, out| wd.on_plan(plan, now, cutter, out));
    }

    fn watchdog_time(&mut self) {
        self.watchdog_wake =
            self.with_watchdog(|wd, now, cutter, out| wd.on_time(now, cutter, out));
    }

    fn after_watchdog(&mut self, cut: Option<JobId>, out: Vec<WatchdogEvent>) {
        if cut.is_some()
            && let Some(f) = &mut self.in_flight
        {
            // The thought as it is when cut now.
            let after = Duration::from_nanos(self.clock.now().saturating_since(f.started).0);
            f.thought = self.model.compute(&f.req, Some(after));
            f.cut = true;
        }
        for e in out {
            self.record(|f| f.watchdog(&e));
            if let WatchdogEvent::Gap(g) = e {
                self.core.io_mut().gaps.push_back(g);
            }
        }
    }

    fn start_waiting(&mut self) {
        if self.in_flight.is_some() {
            return;
        }
        let Some((plan, state)) = self.waiting.take() else {
            return;
        };
        let started = self.now();
        if let Some(p) = self.reasoner.without_request(&plan, &state, started) {
            return self.deliver(p);
        }
        let (req, feedback) = self.reasoner.request(&plan, &state);
        let thought = self.model.compute(&req, None);
        self.in_flight = Some(InFlight {
            plan,
            state,
            req,
            feedback,
            started,
            thought,
            cut: false,
        });
        // The watchdog may cut it at once (a deadline already passed).
        self.watchdog_time();
    }

    /// The thought in flight is over: its proposal goes to the execution core and the
    /// watchdog, and the reasoning side takes the next plan.
    fn finish_thought(&mut self) {
        let Some(f) = self.in_flight.take() else {
            return;
        };
        let ended = f.done_at();
        let mut p = Proposal::for_plan(&f.plan, ProposalKind::ServerError, f.started);
        p.feedback = f.feedback;
        p.ended = ended;
        p.thinking_end = ended;
        let result = match f.thought {
            Ok(t) => {
                self.model.commit(&t);
                let at = |d: &Duration| f.started + Nanos(d.as_nanos() as u64);
                // Progress as the real thread throttles it.
                self.record(|fmt| {
                    fmt.progress(&Progress {
                        job: f.plan.job,
                        phase: Phase::Started,
                        tokens: 0,
                        at: f.started,
                    })
                });
                let tl = &t.timeline;
                for (i, d) in tl.thinking.iter().enumerate() {
                    let n = i as u32 + 1;
                    if n == 1 || n.is_multiple_of(PROGRESS_EVERY) {
                        let pr = Progress {
                            job: f.plan.job,
                            phase: Phase::Thinking,
                            tokens: n,
                            at: at(d),
                        };
                        self.record(|fmt| fmt.progress(&pr));
                    }
                }
                if let Some(d) = tl.answer.first() {
                    let pr = Progress {
                        job: f.plan.job,
                        phase: Phase::Answer,
                        tokens: 1,
                        at: at(d),
                    };
                    self.record(|fmt| fmt.progress(&pr));
                }
                // The longest wait between thinking tokens, and from the last to a cut.
                let mut wait = tl
                    .thinking
                    .windows(2)
                    .map(|w| w[1] - w[0])
                    .max()
                    .unwrap_or_default();
                if let Some(last) = tl.thinking.last() {
                    wait = wait.max(tl.thinking_done.saturating_sub(*last));
                }
                p.max_token_wait = Nanos(wait.as_nanos() as u64);
                // The longest wait for a first token, as the real reasoner measures it.
                let thinks = t.outcome.stop_reason != pace_llm_bridge::StopReason::NoThinking;
                let mut first_wait = if thinks {
                    tl.thinking.first().copied().unwrap_or(tl.thinking_done)
                } else {
                    Duration::ZERO
                };
                if let Some(a) = tl.answer.first() {
                    let from = if thinks {
                        tl.thinking_done
                    } else {
                        Duration::ZERO
                    };
                    first_wait = first_wait.max(a.saturating_sub(from));
                }
                p.first_token_wait = Nanos(first_wait.as_nanos() as u64);
                let snap = self.model.speed().snapshot();
                if snap.samples > 0 {
                    p.live_tokens_per_s = snap.tokens_per_s;
                }
                if snap.waits > 0 {
                    p.live_overhead_s = snap.overhead_s;
                }
                Ok(t.outcome)
            }
            Err(e) => Err(e),
        };
        self.reasoner.conclude(&f.plan, &f.state, result, &mut p);
        self.deliver(p);
    }

    /// A proposal goes to the trace, the watchdog and the execution core, and the
    /// reasoning side takes the next plan.
    fn deliver(&mut self, p: Proposal) {
        self.record(|fmt| fmt.proposal(&p));
        let mut out = Vec::new();
        self.watchdog.on_proposal(&p, &mut |e| out.push(e));
        self.after_watchdog(None, out);
        self.core.io_mut().proposals.push_back(p);
        self.start_waiting();
    }

    /// The next instant anything happens, if anything will (now, when a proposal waits
    /// for the execution core).
    fn next_event(&self) -> Option<MonoTime> {
        let waiting = !self.core.io().proposals.is_empty();
        [
            waiting.then(|| self.now()),
            self.in_flight.as_ref().map(InFlight::done_at),
            self.core.running_until(),
            self.core.retry_at(),
            self.watchdog_wake,
        ]
        .into_iter()
        .flatten()
        .min()
    }
}

/// Runs one episode of `spec` in virtual time (see the module docs). The spec's server
/// and actuator choices are replaced by `setup`'s in-process model and simulated
/// actuator; its time scale, method, trace and step limit apply as in real time.
pub fn run_virtual(spec: &RunSpec, setup: VirtualSetup) -> Result<Summary, RunError> {
    spec.validate()?;
    let (clock, handle) = MockClock::new(VIRTUAL_START);
    let p = spec.problem.clone();
    let exec_cfg = ExecConfig {
        problem: p.clone(),
        method: spec.method.clone(),
        time_scale: spec.time_scale,
        limit: spec.step_limit(),
        prefix: "virtual".into(),
        period: spec.period,
        time_limit: TimeScale(spec.time_scale).wall(super::EPISODE_TIME_LIMIT_S),
        max_server_errors: super::MAX_SERVER_ERRORS,
        server_retry: spec.server_retry,
        // The simulated actuator is never lost.
        actuator_recovery: Nanos::ZERO,
    };
    let world = SimWorld::new(p.clone());
    let mut initial = p.initial_state();
    SimWorld::prepare(&mut initial);
    let act = SimActuator::new(
        world,
        initial,
        clock.clone(),
        TimelineConfig {
            model: TimeModel::scaled(spec.time_scale),
            faults: setup.faults,
            ..TimelineConfig::default()
        },
    );
    let model = VirtualModel::new(setup.model, setup.oracle)
        .map_err(|e| RunError::Session(e.to_string()))?;
    let trace = match &spec.trace {
        Some(path) => Some((
            std::io::BufWriter::new(std::fs::File::create(path).map_err(|source| {
                RunError::Trace {
                    path: path.clone(),
                    source,
                }
            })?),
            path.clone(),
        )),
        None => None,
    };
    let mut s = Scheduler {
        clock: clock.clone(),
        handle,
        core: ExecCore::new(&exec_cfg, act, clock, VirtualIo::default()),
        watchdog: WatchdogCore::new(WatchdogConfig {
            stall_limit: TimeScale(spec.time_scale).wall(STALL_LIMIT_S),
            cut_latency_limit: CUT_LATENCY_LIMIT,
        }),
        watchdog_wake: None,
        reasoner: ReasonCore::new(ReasonConfig {
            problem: p.clone(),
            method: spec.method.clone(),
            server: spec.server.clone(),
            fallbacks: Vec::new(),
            template: spec.template,
        }),
        model,
        in_flight: None,
        waiting: None,
        format: TraceFormat::new(MonoTime::ZERO, spec.time_scale),
        trace,
        progress: spec.progress,
        trace_error: None,
        cycles: 0,
        period: spec.period,
    };
    s.core.start();
    s.exec_cycle();
    while s.core.ended().is_none() {
        if spec
            .stop
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::Relaxed))
        {
            let now = s.now();
            let tick = Tick {
                index: s.cycles,
                deadline: now,
                woke: now,
                latency: Nanos::ZERO,
            };
            let _ = s.core.cycle(&tick, true);
            break;
        }
        let Some(next) = s.next_event() else {
            s.core.abort(
                EndReason::Fatal,
                "virtual time: nothing left to happen (no thought, no action)".into(),
            );
            break;
        };
        if next > s.now() {
            s.handle.set(next);
        }
        if s.in_flight.as_ref().is_some_and(|f| f.done_at() <= s.now()) {
            s.finish_thought();
        }
        if s.watchdog_wake.is_some_and(|w| w <= s.now()) {
            s.watchdog_time();
        }
        s.exec_cycle();
    }
    let stats = CycleStats {
        cycles: s.cycles,
        missed: 0,
        overruns: 0,
        latency: LatencyHistogram::new().summary(),
    };
    let outcome = s.core.finish(stats);
    let io = std::mem::take(s.core.io_mut());
    for e in &io.events {
        s.record(|f| f.exec(e));
    }
    // The stop plan cuts the thought still in flight, as the watchdog does in real time.
    for (plan, _) in &io.plans {
        s.record(|f| f.plan(plan));
        s.watchdog_plan(plan);
    }
    let Scheduler {
        watchdog,
        trace,
        trace_error,
        ..
    } = s;
    if let Some(e) = trace_error {
        return Err(e);
    }
    let wd = watchdog.into_stats();
    let summary = super::summarize(spec, "virtual", outcome, &wd, 0, 0);
    if let Some((mut w, path)) = trace {
        use std::io::Write as _;
        let mut v = serde_json::to_value(&summary).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("records");
            o.insert("kind".into(), "summary".into());
        }
        writeln!(w, "{v}")
            .and_then(|()| w.flush())
            .map_err(|source| RunError::Trace { path, source })?;
    }
    Ok(summary)
}
