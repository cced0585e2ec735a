//! The in-process and the external (iceoryx2) actuator under the execution core, in one
//! session, with the same action sequences: hand-over latency (action end -> next
//! command accepted, `ExecOutcome::handover`) and action-end lateness (actual minus
//! expected end, from the step records), plus a plain request/ack ping over the same
//! kind of iceoryx2 services (publish-subscribe + event) as the transport's floor.
//!
//! ```text
//! actuator_path [--episodes 10] [--time-scale 0.01] [--pings 2000] [--rt warn]
//!               [--json-out FILE]
//! actuator_path --serve PREFIX --task T --seed S --time-scale X [--rt warn]   # the child
//! ```
//! Every episode runs `ExecCore::cycle` on a 1 kHz `CycleEngine` (the execution thread's
//! loop, pinned to core 0, `SCHED_FIFO` 80 under `--rt warn|strict`) with an oracle in
//! place of the reasoning side: each plan is answered at once with the next action of
//! the instance's precomputed plan, so every step after the first has its proposal ready
//! at the previous action's end and yields one hand-over sample. Episode `i` runs task
//! `i % 10` of the synchronous tasks, seed 42. The in-process episodes use
//! `SimActuator` on the same clock; the external ones a child process of this binary
//! (`--serve`: `pace_drivers::serve::run_actuator`, exactly `pace actuator`, on core 1
//! with the same policy), started fresh per episode so its world starts at the
//! instance's initial state. The ping child echoes on `<prefix>/ping` with a blocking
//! listener wait (no timeouts involved). The external hand-over is also broken down by
//! the messages' own timestamps (`StateMsg::sent_ns`, `start_ns`): the actuator's
//! publication of the end, the execution side's detection of it, its decision, the
//! command's way to the actuator's start of the action, and the acknowledgement's way
//! back. See `bench/DRIVERS.md`.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use pace_drivers::api::{
    Accepted, ActionCommand, Actuator, ActuatorStatus, CancelError, PollError, Step, SubmitError,
    WorldFingerprint,
};
use pace_drivers::cycle::CycleEngine;
use pace_drivers::histogram::LatencyHistogram;
use pace_drivers::ipc::{ClientConfig, Iceoryx2Actuator, open_endpoints};
use pace_drivers::protocol::{CommandMsg, StateMsg};
use pace_drivers::rt::{self, MachineFacts, RtConfig, RtPolicy};
use pace_drivers::serve::{ActuatorArgs, run_actuator};
use pace_drivers::sim::SimActuator;
use pace_drivers::time::MonoTime;
use pace_drivers::time::{Clock, MonotonicClock, Nanos};
use pace_drivers::timeline::{TimeModel, TimelineConfig};
use pace_drivers::world::{SimWorld, action_id};
use pace_executive::config::MethodConfig;
use pace_executive::events::{ExecEvent, Gap, Proposal, ProposalKind, ThinkPlan, ThoughtEnd};
use pace_executive::run::exec::{ExecConfig, ExecCore, ExecIo};
use pace_sim::{Problem, State};
use serde_json::json;

/// Targets of the task (reported, never asserted).
const LATENESS_P99_TARGET_US: f64 = 200.0;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> T {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The reasoning side replaced by the precomputed plan: every plan is answered at its
/// issue time with the plan's action for its step.
struct OracleIo {
    actions: Vec<u64>,
    due: Option<Proposal>,
    events: Vec<ExecEvent>,
}

impl ExecIo for OracleIo {
    fn next_proposal(&mut self) -> Option<Proposal> {
        self.due.take()
    }
    fn next_gap(&mut self) -> Option<Gap> {
        None
    }
    fn plan(&mut self, plan: &ThinkPlan, _state: &State) -> Result<(), String> {
        let Some(&id) = self.actions.get(plan.step as usize) else {
            return Ok(()); // the stop plan, or past the plan's end
        };
        let mut p = Proposal::for_plan(plan, ProposalKind::Valid, plan.issued);
        p.action_id = id;
        p.end = ThoughtEnd::Natural;
        self.due = Some(p);
        Ok(())
    }
    fn event(&mut self, e: &ExecEvent) {
        if self.events.len() < self.events.capacity() {
            self.events.push(*e);
        }
    }
}

/// The external actuator with the hand-over's parts timed (see the module docs).
struct Traced {
    inner: Iceoryx2Actuator,
    /// The step whose end was seen, when, and its state message.
    seen: Option<(Step, MonoTime, StateMsg)>,
    parts: Parts,
}

/// The external hand-over's parts, one sample per hand-over.
#[derive(Default)]
struct Parts {
    /// Actuator: the action's end to its state message's publication.
    publish: LatencyHistogram,
    /// Execution side: that publication to the poll that saw it.
    detect: LatencyHistogram,
    /// Execution side: seeing the end to submitting the next command.
    decide: LatencyHistogram,
    /// The command's publication to the actuator's start of the action.
    command: LatencyHistogram,
    /// The acknowledgement's publication to `submit` returning.
    ack: LatencyHistogram,
}

impl Actuator for Traced {
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError> {
        let called = MonotonicClock.now();
        let r = self.inner.submit(cmd);
        let back = MonotonicClock.now();
        if let (Ok(acc), Some((_, seen, done))) = (&r, self.seen.take()) {
            let ack = self.inner.last_message().copied();
            let ns = |a: u64, b: u64| Nanos(b.saturating_sub(a));
            self.parts.publish.record(ns(done.end_ns, done.sent_ns));
            self.parts.detect.record(ns(done.sent_ns, seen.0));
            self.parts.decide.record(called.saturating_since(seen));
            self.parts.command.record(ns(called.0, acc.start.0));
            if let Some(a) = ack {
                self.parts.ack.record(ns(a.sent_ns, back.0));
            }
        }
        r
    }
    fn cancel(&mut self, step: Step) -> Result<(), CancelError> {
        self.inner.cancel(step)
    }
    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        let s = self.inner.poll()?;
        if let ActuatorStatus::Done { step, .. } = s
            && self.seen.is_none_or(|(k, ..)| k != step)
            && let Some(m) = self.inner.last_message()
        {
            let now = MonotonicClock.now();
            self.seen = Some((step, now, *m));
        }
        Ok(s)
    }
    fn status(&self) -> ActuatorStatus {
        self.inner.status()
    }
    fn wait_for_news(&mut self, until: MonoTime) -> bool {
        self.inner.wait_for_news(until)
    }
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        self.inner.world_fingerprint()
    }
}

#[derive(Default)]
struct Figures {
    handover: LatencyHistogram,
    lateness: LatencyHistogram,
    steps: u64,
    goals: u32,
    wake: LatencyHistogram,
}

fn instance(i: u32) -> (String, u64) {
    let tasks: Vec<String> = pace_sim::tasks()
        .into_iter()
        .filter(|t| t.category == "synchronous")
        .map(|t| t.task)
        .collect();
    (tasks[i as usize % tasks.len()].clone(), 42)
}

fn episode<A: Actuator>(problem: &Arc<Problem>, scale: f64, act: A, fig: &mut Figures) -> A {
    let plan = pace_sim::plan::fast_plan(problem, &problem.initial_state(), &Default::default())
        .expect("plan");
    let actions: Vec<u64> = plan
        .actions
        .iter()
        .map(|a| action_id(problem, a).0)
        .collect();
    let cfg = ExecConfig {
        problem: problem.clone(),
        method: MethodConfig::preset("pace").expect("preset"),
        time_scale: scale,
        limit: actions.len() as u32 + 1,
        prefix: "unused".into(),
        period: Nanos::from_millis(1),
        time_limit: Nanos::from_secs(600),
        max_server_errors: 3,
        server_retry: pace_executive::run::exec::ServerRetry::DEFAULT,
        actuator_recovery: Nanos::ZERO,
    };
    let io = OracleIo {
        actions,
        due: None,
        events: Vec::with_capacity(1024),
    };
    let mut engine = CycleEngine::new(MonotonicClock, cfg.period).expect("engine");
    let mut core = ExecCore::new(&cfg, act, MonotonicClock, io);
    core.start();
    let never = AtomicBool::new(false);
    engine.run(&never, |tick| core.cycle(tick, false));
    let out = core.finish(engine.stats());
    let act = core.into_actuator();
    if !out.success {
        eprintln!("episode ended without the goal: {:?}", out.end);
    }
    fig.handover.merge(&out.handover);
    fig.wake.merge(engine.histogram());
    if out.success {
        fig.goals += 1;
    }
    for s in &out.records {
        if let Some(end) = s.event.end {
            fig.lateness
                .record(end.saturating_since(s.event.expected_end));
            fig.steps += 1;
        }
    }
    act
}

fn spawn_child(prefix: &str, task: &str, seed: u64, scale: f64, rt: &str) -> Child {
    let mut child = Command::new(std::env::current_exe().expect("exe"))
        .args([
            "--serve",
            prefix,
            "--task",
            task,
            "--seed",
            &seed.to_string(),
            "--time-scale",
            &scale.to_string(),
            "--rt",
            rt,
        ])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn the actuator child");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("ready line");
    assert!(line.starts_with("ready"), "{line:?}");
    child
}

/// The child: `pace actuator` under `prefix` and a ping echo under `prefix/ping`.
fn serve(args: &[String]) {
    let prefix: String = arg(args, "--serve", String::new());
    let rt_policy: RtPolicy = arg(args, "--rt", RtPolicy::Warn);
    let ping_prefix = format!("{prefix}/ping");
    std::thread::spawn(move || {
        let _ = rt::apply(&RtConfig::all(rt_policy, 1, 79));
        let ep = open_endpoints(&ping_prefix, "pace-bench-ping").expect("ping endpoints");
        let sub = ep.command.subscriber_builder().create().expect("sub");
        let listener = ep.command_event.listener_builder().create().expect("lsn");
        let publ = ep.state.publisher_builder().create().expect("pub");
        let notifier = ep.state_event.notifier_builder().create().expect("ntf");
        let mut reply = StateMsg::idle(std::process::id(), Nanos::from_millis(10));
        loop {
            let _ = listener.blocking_wait(|_| {});
            while let Ok(Some(s)) = sub.receive() {
                reply.ack_seq = s.seq;
                let _ = publ.send_copy(reply);
                let _ = notifier.notify();
            }
        }
    });
    let a = ActuatorArgs {
        prefix: prefix.clone(),
        task: arg(args, "--task", "synchronous/0_cheese_sandwich".to_owned()),
        seed: arg(args, "--seed", 42),
        time_scale: arg(args, "--time-scale", 0.01),
        noop_secs: 1.0,
        noise_sigma: 0.0,
        fail_probability: 0.0,
        fail_steps: Vec::new(),
        timeline_seed: 42,
        heartbeat_ms: 10,
        core: 1,
        rt: rt_policy,
        fifo_priority: 80,
    };
    let stop = AtomicBool::new(false);
    run_actuator(&a, &stop).expect("actuator");
}

/// Request/ack over a command pub-sub + event and a state pub-sub + event, the client
/// waiting on its listener (woken by the echo's notification).
fn ping(prefix: &str, n: u32) -> LatencyHistogram {
    let ep = open_endpoints(&format!("{prefix}/ping"), "pace-bench-pinger").expect("endpoints");
    let publ = ep.command.publisher_builder().create().expect("pub");
    let notifier = ep.command_event.notifier_builder().create().expect("ntf");
    let sub = ep.state.subscriber_builder().create().expect("sub");
    let listener = ep.state_event.listener_builder().create().expect("lsn");
    let clock = MonotonicClock;
    let mut h = LatencyHistogram::new();
    let mut msg = CommandMsg::cancel(0, 0);
    for i in 1..=u64::from(n) + 100 {
        msg.seq = i;
        let t0 = clock.now();
        publ.send_copy(msg).expect("send");
        notifier.notify().expect("notify");
        'wait: loop {
            while let Ok(Some(s)) = sub.receive() {
                if s.ack_seq == i {
                    break 'wait;
                }
            }
            let _ = listener.timed_wait(|_| {}, core::time::Duration::from_millis(100));
        }
        if i > 100 {
            h.record(clock.now() - t0);
        }
    }
    h
}

fn us(h: &LatencyHistogram, q: f64) -> f64 {
    h.percentile(q).as_micros_f64()
}

fn stats(h: &LatencyHistogram) -> serde_json::Value {
    json!({"n": h.count(), "p50_us": us(h, 0.5), "p90_us": us(h, 0.9), "p99_us": us(h, 0.99),
        "max_us": h.max().as_micros_f64()})
}

fn row(name: &str, h: &LatencyHistogram) {
    println!(
        "| {name} | {} | {:.0} | {:.0} | {:.0} | {:.0} |",
        h.count(),
        us(h, 0.5),
        us(h, 0.9),
        us(h, 0.99),
        h.max().as_micros_f64()
    );
}

fn main() {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--serve") {
        return serve(&args);
    }
    let episodes: u32 = arg(&args, "--episodes", 10);
    let scale: f64 = arg(&args, "--time-scale", 0.01);
    let pings: u32 = arg(&args, "--pings", 2000);
    let rt_name: String = arg(&args, "--rt", "warn".to_owned());
    let rt_policy: RtPolicy = rt_name.parse().expect("--rt off|warn|strict");
    let json_out: Option<String> = args
        .iter()
        .position(|a| a == "--json-out")
        .and_then(|i| args.get(i + 1).cloned());
    let facts = MachineFacts::read();
    println!("machine: {facts}");
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!("load before: {}", load.trim());
    let started = MonotonicClock.now();

    // Everything below runs on the measured thread, as the execution thread would.
    let child_rt = rt_name.clone();
    let body = move || {
        let report = rt::apply(&RtConfig::all(rt_policy, 0, 80)).expect("rt");
        if report.degraded() {
            eprintln!("execution side degraded: {report:?}");
        }
        let mut inproc = Figures::default();
        let mut external = Figures::default();
        let mut rtt = LatencyHistogram::new();
        let mut parts = Parts::default();
        for i in 0..episodes {
            let (task, seed) = instance(i);
            let problem = Arc::new(Problem::load_instance(&task, Some(seed)).expect("instance"));
            let world = SimWorld::new(problem.clone());
            let timeline = TimelineConfig {
                model: TimeModel::scaled(scale),
                ..TimelineConfig::default()
            };
            let sim = SimActuator::new(
                world.clone(),
                world.initial_state(),
                MonotonicClock,
                timeline,
            );
            let _ = episode(&problem, scale, sim, &mut inproc);

            let prefix = format!("pace-bench-actpath-{}-{i}", std::process::id());
            let mut child = spawn_child(&prefix, &task, seed, scale, &child_rt);
            if i == 0 {
                rtt = ping(&prefix, pings);
            }
            let ext = Traced {
                inner: Iceoryx2Actuator::connect(ClientConfig::new(&prefix)).expect("connect"),
                seen: None,
                parts: std::mem::take(&mut parts),
            };
            parts = episode(&problem, scale, ext, &mut external).parts;
            let _ = child.kill();
            let _ = child.wait();
            eprintln!(
                "episode {i} {task}: in-process {} steps, external {} steps",
                inproc.steps, external.steps
            );
        }
        (inproc, external, rtt, parts)
    };
    let (inproc, external, rtt, parts) = std::thread::Builder::new()
        // The histograms are large values.
        .stack_size(64 << 20)
        .spawn(body)
        .expect("bench thread")
        .join()
        .expect("bench thread");
    let secs = MonotonicClock.now().saturating_since(started).as_secs_f64();

    println!("| actuator / figure | n | p50 us | p90 us | p99 us | max us |");
    println!("|---|---|---|---|---|---|");
    row("in-process hand-over", &inproc.handover);
    row("external hand-over", &external.handover);
    row("in-process end lateness", &inproc.lateness);
    row("external end lateness", &external.lateness);
    row("iceoryx2 ping round trip", &rtt);
    row("external hand-over: end published", &parts.publish);
    row("external hand-over: end detected", &parts.detect);
    row("external hand-over: next command decided", &parts.decide);
    row(
        "external hand-over: command to action start",
        &parts.command,
    );
    row("external hand-over: ack back", &parts.ack);
    row("in-process cycle wake-up", &inproc.wake);
    row("external cycle wake-up", &external.wake);
    let target = 2.0 * us(&inproc.handover, 0.99) + us(&rtt, 0.99);
    println!(
        "external hand-over p99 {:.0} us vs target 2 x in-process p99 + ping p99 = {target:.0} us; \
         external lateness p99 {:.0} us vs target {LATENESS_P99_TARGET_US:.0} us",
        us(&external.handover, 0.99),
        us(&external.lateness, 0.99)
    );
    let out = json!({
        "bench": "actuator_path", "episodes": episodes, "time_scale": scale, "rt": rt_name,
        "goals": {"in_process": inproc.goals, "external": external.goals},
        "handover": {"in_process": stats(&inproc.handover), "external": stats(&external.handover)},
        "end_lateness": {"in_process": stats(&inproc.lateness), "external": stats(&external.lateness)},
        "cycle_wakeup": {"in_process": stats(&inproc.wake), "external": stats(&external.wake)},
        "ping_rtt": stats(&rtt),
        "handover_parts": {"end_published": stats(&parts.publish), "end_detected": stats(&parts.detect),
            "next_decided": stats(&parts.decide), "command_to_start": stats(&parts.command),
            "ack_back": stats(&parts.ack)},
        "targets": {"handover_p99_us": target, "handover_met": us(&external.handover, 0.99) <= target,
            "lateness_p99_us": LATENESS_P99_TARGET_US,
            "lateness_met": us(&external.lateness, 0.99) <= LATENESS_P99_TARGET_US},
        "kernel": facts.kernel, "preemption": facts.preemption, "cores": facts.cores,
        "load_before": load.trim(), "wall_s": secs,
    });
    println!("{out}");
    if let Some(path) = json_out {
        std::fs::write(
            &path,
            serde_json::to_string_pretty(&out).unwrap_or_default() + "\n",
        )
        .expect("write --json-out");
    }
}
