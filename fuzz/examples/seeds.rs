//! Writes the generated seed corpora: `answer` (real answers and plans for the three
//! instances of the target), `bus_decode` and `actuator_decode` (real messages, written
//! field by field at their offsets). Each message seed is checked to decode to the event
//! it was encoded from. Run from anywhere:
//!
//! ```text
//! cargo run --manifest-path fuzz/Cargo.toml --example seeds
//! ```

use std::path::{Path, PathBuf};

use iceoryx2_bb_container::string::String as _;
use pace_drivers::api::{
    ActionCategory, ActionCommand, ActionId, ActuatorStatus, FailureReason, Outcome, SubmitError,
    WorldFingerprint,
};
use pace_drivers::protocol::{CommandMsg, StateMsg};
use pace_drivers::time::{MonoTime, Nanos};
use pace_executive::budget::Tier;
use pace_executive::events::{
    Cut, CutCause, EndReason, EpisodeEnd, ExecEvent, Gap, GapCause, GrantReason, JobId, Phase,
    Progress, Proposal, ProposalKind, StepEvent, StepOutcome, ThinkPlan, ThoughtEnd, WatchdogEvent,
};
use pace_executive::run::bus::{
    GrantMsg, ProgressMsg, ProposalMsg, STATE_BYTES, StepMsg, WatchdogMsg, Wire,
};
use pace_fuzz::put_fields;
use pace_fuzz::raw::{Layout, from_bytes};
use pace_sim::Problem;

use pace_drivers::api::fixed_text;
use std::mem::offset_of;

fn corpus(target: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    std::fs::create_dir_all(&dir).expect("create the corpus folder");
    dir
}

fn write(target: &str, name: &str, bytes: &[u8]) {
    let path = corpus(target).join(name);
    std::fs::write(&path, bytes).expect("write a seed");
    pace_fuzz::run_target(target, bytes);
    println!("{} ({} bytes)", path.display(), bytes.len());
}

fn with_kind(kind: u8, bytes: Vec<u8>) -> Vec<u8> {
    let mut v = vec![kind];
    v.extend(bytes);
    v
}

fn grant_bytes(m: &GrantMsg) -> Vec<u8> {
    let mut l = Layout::new::<GrantMsg>();
    put_fields!(
        l,
        GrantMsg,
        m,
        version,
        reason,
        seq,
        job,
        step,
        soft,
        hard_cap,
        tries,
        tier,
        think,
        alpha,
        v,
        answer_margin_s,
        overhead_s,
        cut_at_ns,
        action_end_ns,
        issued_ns,
        history_job,
        state_len,
        reserved
    );
    l.put(offset_of!(GrantMsg, state), &m.state);
    l.into_bytes()
}

fn progress_bytes(m: &ProgressMsg) -> Vec<u8> {
    let mut l = Layout::new::<ProgressMsg>();
    put_fields!(
        l,
        ProgressMsg,
        m,
        version,
        phase,
        seq,
        job,
        tokens,
        reserved,
        at_ns
    );
    l.into_bytes()
}

fn proposal_bytes(m: &ProposalMsg) -> Vec<u8> {
    let mut l = Layout::new::<ProposalMsg>();
    put_fields!(
        l,
        ProposalMsg,
        m,
        version,
        kind,
        seq,
        job,
        step,
        tokens,
        thought_end,
        feedback,
        action_id,
        started_ns,
        thinking_end_ns,
        ended_ns,
        cut_latency_ns,
        max_token_wait_ns,
        live_tokens_per_s,
        first_token_wait_ns,
        live_overhead_s
    );
    l.text(offset_of!(ProposalMsg, answer), &m.answer);
    l.text(offset_of!(ProposalMsg, detail), &m.detail);
    l.into_bytes()
}

fn watchdog_bytes(m: &WatchdogMsg) -> Vec<u8> {
    let mut l = Layout::new::<WatchdogMsg>();
    put_fields!(
        l,
        WatchdogMsg,
        m,
        version,
        kind,
        seq,
        job,
        step,
        cause,
        deadline_ns,
        at_ns
    );
    l.into_bytes()
}

fn step_bytes(m: &StepMsg) -> Vec<u8> {
    let mut l = Layout::new::<StepMsg>();
    put_fields!(
        l,
        StepMsg,
        m,
        version,
        kind,
        seq,
        step,
        outcome,
        job,
        start_ns,
        expected_end_ns,
        end_ns,
        gap_ns,
        handover_ns,
        tokens,
        soft,
        hard,
        thought_end,
        alpha,
        think_start_ns,
        think_end_ns,
        think_ns,
        rejected,
        reserved,
        world
    );
    l.text(offset_of!(StepMsg, action), &m.action);
    l.into_bytes()
}

fn command_bytes(m: &CommandMsg) -> Vec<u8> {
    let mut l = Layout::new::<CommandMsg>();
    put_fields!(
        l,
        CommandMsg,
        m,
        version,
        kind,
        seq,
        step,
        category,
        action_id,
        nominal_ns,
        deadline_ns
    );
    l.text(offset_of!(CommandMsg, text), &m.text);
    l.into_bytes()
}

fn state_bytes(m: &StateMsg) -> Vec<u8> {
    let mut l = Layout::new::<StateMsg>();
    put_fields!(
        l,
        StateMsg,
        m,
        version,
        status,
        seq,
        ack_seq,
        ack,
        ack_running_step,
        step,
        outcome,
        failure,
        pid,
        start_ns,
        expected_end_ns,
        end_ns,
        world,
        sent_ns,
        heartbeat_ns
    );
    l.text(offset_of!(StateMsg, detail), &m.detail);
    l.into_bytes()
}

/// Checks that `bytes`, read back as a `T`, decode to `event` (the layout is right).
fn check<T: Wire + pace_fuzz::raw::AnyBits>(bytes: &[u8], event: &T::Event)
where
    T::Event: core::fmt::Debug,
{
    let back = from_bytes::<T>(bytes).decode().expect("a seed decodes");
    assert_eq!(format!("{back:?}"), format!("{event:?}"), "seed layout");
}

fn bus() {
    let (task, seed) = pace_fuzz::bus_decode::INSTANCE;
    let p = Problem::load_instance(task, Some(seed)).expect("embedded");
    let plan = ThinkPlan {
        job: JobId(7),
        step: 3,
        reason: GrantReason::Pipelined,
        soft: 540,
        hard_cap: 648,
        tier: Some(Tier::Plan),
        think: true,
        cut_at: Some(MonoTime(5_000_000_000)),
        action_end: Some(MonoTime(5_400_000_000)),
        alpha: 1.0,
        v: 150.0,
        answer_margin_s: 0.4,
        overhead_s: 0.2,
        tries: 0,
        history_job: Some(JobId(6)),
        issued: MonoTime(4_000_000_000),
    };
    // A grant with the instance's state after one valid action.
    let mut s = p.initial_state();
    let a = p.valid_actions(&s)[0];
    p.step(&mut s, &a).expect("valid");
    let mut m = GrantMsg::encode(&plan);
    let n = s.encode(&mut m.state[..STATE_BYTES]).expect("fits");
    m.state_len = n as u32;
    let b = grant_bytes(&m);
    check::<GrantMsg>(&b, &plan);
    assert_eq!(from_bytes::<GrantMsg>(&b).state_bytes(), &m.state[..n]);
    write("bus_decode", "grant_with_state", &with_kind(0, b));

    let pr = Progress {
        job: JobId(7),
        phase: Phase::Thinking,
        tokens: 120,
        at: MonoTime(4_500_000_000),
    };
    let b = progress_bytes(&ProgressMsg::encode(&pr));
    check::<ProgressMsg>(&b, &pr);
    write("bus_decode", "progress", &with_kind(1, b));

    let mut q = Proposal::for_plan(&plan, ProposalKind::Invalid, MonoTime(4_900_000_000));
    q.end = ThoughtEnd::DeadlineCut;
    q.answer = fixed_text("I will move.\nAction: Move robot1 from table1 to table9");
    q.detail = fixed_text("The action 'Move robot1 from table1 to table9' is not valid.");
    let b = proposal_bytes(&ProposalMsg::encode(&q));
    check::<ProposalMsg>(&b, &q);
    write("bus_decode", "proposal_invalid", &with_kind(2, b));

    let cut = WatchdogEvent::Cut(Cut {
        job: JobId(8),
        step: 4,
        cause: CutCause::Deadline,
        deadline: MonoTime(30),
        at: MonoTime(31),
    });
    let b = watchdog_bytes(&WatchdogMsg::encode(&cut));
    check::<WatchdogMsg>(&b, &cut);
    write("bus_decode", "watchdog_cut", &with_kind(3, b));
    let gap = WatchdogEvent::Gap(Gap {
        job: JobId(7),
        step: 3,
        cause: GapCause::ServerStall,
        deadline: MonoTime(10),
        ready: MonoTime(20),
    });
    let b = watchdog_bytes(&WatchdogMsg::encode(&gap));
    check::<WatchdogMsg>(&b, &gap);
    write("bus_decode", "watchdog_gap", &with_kind(3, b));

    let step = ExecEvent::Step(StepEvent {
        step: 3,
        job: JobId(7),
        action: fixed_text(&p.action_text(&a)),
        outcome: StepOutcome::Succeeded,
        start: MonoTime(5_000_000_000),
        expected_end: MonoTime(9_000_000_000),
        end: Some(MonoTime(9_000_100_000)),
        gap: Nanos(0),
        handover: Nanos(50_000),
        tokens: 500,
        soft: 540,
        hard: 648,
        alpha: 1.0,
        thought_end: ThoughtEnd::Natural,
        think_start: MonoTime(1_000_000_000),
        think_end: MonoTime(4_900_000_000),
        think: Nanos(3_900_000_000),
        rejected: 0,
        world: 0xabc,
    });
    let b = step_bytes(&StepMsg::encode(&step));
    check::<StepMsg>(&b, &step);
    write("bus_decode", "step_succeeded", &with_kind(4, b));
    let end = ExecEvent::End(EpisodeEnd {
        reason: EndReason::PlanInvalid,
        steps: 4,
        at: MonoTime(99),
        world: 0xabc,
        detail: fixed_text("Move robot1 from table3 to table9"),
    });
    let b = step_bytes(&StepMsg::encode(&end));
    check::<StepMsg>(&b, &end);
    write("bus_decode", "episode_end", &with_kind(4, b));
}

fn actuator() {
    let cmd = ActionCommand::new(
        7,
        ActionId(0xdead),
        "Move robot1 from table1 to table2",
        ActionCategory::Move,
        Nanos::from_millis(3_000),
    )
    .with_deadline(MonoTime(123_000_000));
    let m = CommandMsg::execute(9, &cmd);
    let b = command_bytes(&m);
    assert_eq!(from_bytes::<CommandMsg>(&b).to_command(), Ok(cmd));
    write("actuator_decode", "command_execute", &with_kind(0, b));
    let b = command_bytes(&CommandMsg::cancel(10, 7));
    write("actuator_decode", "command_cancel", &with_kind(0, b));
    let reset = CommandMsg::reset(
        11,
        pace_drivers::api::InstanceRef {
            task: "synchronous/0_cheese_sandwich",
            seed: Some(42),
        },
    )
    .expect("the task fits");
    let b = command_bytes(&reset);
    assert_eq!(
        from_bytes::<CommandMsg>(&b).to_reset(),
        Ok(("synchronous/0_cheese_sandwich", Some(42)))
    );
    write("actuator_decode", "command_reset", &with_kind(0, b));

    let mut m = StateMsg::idle(4242, Nanos::from_millis(10));
    let running = ActuatorStatus::Running {
        step: 7,
        start: MonoTime(10),
        expected_end: MonoTime(20),
    };
    m.set_status(&running);
    m.set_submit_ack(9, &Ok(()));
    let b = state_bytes(&m);
    assert_eq!(from_bytes::<StateMsg>(&b).to_status(), Ok(running));
    write(
        "actuator_decode",
        "state_running_accepted",
        &with_kind(1, b),
    );
    let failed = ActuatorStatus::Done {
        step: 7,
        outcome: Outcome::failed(FailureReason::Injected, "gripper slipped"),
        start: MonoTime(10),
        expected_end: MonoTime(20),
        end: MonoTime(21),
        world: WorldFingerprint(99),
    };
    m.set_status(&failed);
    m.set_submit_ack(11, &Err(SubmitError::Busy { running: 7 }));
    let b = state_bytes(&m);
    let back = from_bytes::<StateMsg>(&b);
    assert_eq!(back.to_status(), Ok(failed));
    assert_eq!(back.submit_result(), Err(SubmitError::Busy { running: 7 }));
    if let Ok(ActuatorStatus::Done {
        outcome: Outcome::Failed { detail, .. },
        ..
    }) = back.to_status()
    {
        assert_eq!(detail.as_bytes(), b"gripper slipped");
    }
    write(
        "actuator_decode",
        "state_done_failed_busy",
        &with_kind(1, b),
    );
}

fn answers() {
    for (i, &(task, seed)) in pace_fuzz::answer::INSTANCES.iter().enumerate() {
        let p = Problem::load_instance(task, Some(seed)).expect("embedded");
        let s = p.initial_state();
        let v = p.valid_action_texts(&s);
        let name = task.rsplit('/').next().unwrap_or(task);
        let header = [i as u8, 0];
        let mut one = header.to_vec();
        one.extend(format!("I should start.\nAction: {}", v[0]).bytes());
        write("answer", &format!("{name}_action"), &one);
        let mut sloppy = header.to_vec();
        sloppy.extend(format!("Action: `{}.`", v[v.len() - 1].to_uppercase()).bytes());
        write("answer", &format!("{name}_sloppy"), &sloppy);
        let mut plan = header.to_vec();
        plan.extend(
            format!(
                "Here is the plan.\nPlan:\n1. {}\n2) `{}`\n- Action: {}.\nStep 4: Do nothing\n",
                v[0],
                v[1 % v.len()],
                v[2 % v.len()]
            )
            .bytes(),
        );
        write("answer", &format!("{name}_plan"), &plan);
    }
}

/// Writes a `Utf8Text<N>` at `offset` (`#[repr(C)]`: the `u32` length, then the bytes).
fn utf8(l: &mut Layout, offset: usize, s: &str) {
    l.put(offset, &(s.len() as u32).to_ne_bytes());
    l.put(offset + 4, s.as_bytes());
}

/// The supervisor's messages (`goal_decode`): requests, responses, a result, a status.
fn goals() {
    use pace_executive::supervise::proto::{
        Goal, GoalRequest, GoalResponse, ResultMsg, SUPERVISOR_VERSION, StatusMsg,
    };
    let t = "goal_decode";
    let request = |name: &str, task: &str, seed: u64, method: &str, dataset: &str| {
        let mut l = Layout::new::<GoalRequest>();
        l.put(
            offset_of!(GoalRequest, version),
            &SUPERVISOR_VERSION.to_ne_bytes(),
        );
        l.put(offset_of!(GoalRequest, client_ref), &7u64.to_ne_bytes());
        l.put(offset_of!(GoalRequest, seed), &seed.to_ne_bytes());
        utf8(&mut l, offset_of!(GoalRequest, task), task);
        utf8(&mut l, offset_of!(GoalRequest, method), method);
        utf8(&mut l, offset_of!(GoalRequest, dataset), dataset);
        let bytes = with_kind(0, l.into_bytes());
        let g = from_bytes::<GoalRequest>(&bytes[1..])
            .decode()
            .expect("seed decodes");
        let want = Goal {
            task: task.into(),
            seed,
            method: (!method.is_empty()).then(|| method.into()),
            dataset: (!dataset.is_empty()).then(|| dataset.into()),
            client_ref: 7,
        };
        assert_eq!(g, want);
        write(t, name, &bytes);
    };
    request(
        "request_full_name",
        "synchronous/0_cheese_sandwich",
        42,
        "pace",
        "",
    );
    request("request_index", "3", 84, "", "asynchronous");
    request(
        "request_unknown_method",
        "0_cheese_sandwich",
        42,
        "nope",
        "",
    );
    let mut l = Layout::new::<GoalResponse>();
    l.put(
        offset_of!(GoalResponse, version),
        &SUPERVISOR_VERSION.to_ne_bytes(),
    );
    l.put(offset_of!(GoalResponse, verdict), &3u32.to_ne_bytes());
    l.put(offset_of!(GoalResponse, pid), &1234u32.to_ne_bytes());
    utf8(
        &mut l,
        offset_of!(GoalResponse, detail),
        "task has no instance with seed 43",
    );
    let bytes = with_kind(1, l.into_bytes());
    assert!(from_bytes::<GoalResponse>(&bytes[1..]).decode().is_ok());
    write(t, "response_unknown_seed", &bytes);
    let mut l = Layout::new::<ResultMsg>();
    l.put(
        offset_of!(ResultMsg, version),
        &SUPERVISOR_VERSION.to_ne_bytes(),
    );
    l.put(offset_of!(ResultMsg, outcome), &1u32.to_ne_bytes());
    l.put(offset_of!(ResultMsg, goal_id), &1u64.to_ne_bytes());
    l.put(
        offset_of!(ResultMsg, end),
        &EndReason::Goal.code().to_ne_bytes(),
    );
    l.put(offset_of!(ResultMsg, steps), &10u32.to_ne_bytes());
    utf8(
        &mut l,
        offset_of!(ResultMsg, trace),
        "/var/lib/pace/goal-1.jsonl",
    );
    utf8(
        &mut l,
        offset_of!(ResultMsg, summary),
        r#"{"success":true,"steps":10,"end":"goal"}"#,
    );
    // Only the fields' bytes: the summary's unused capacity is zeros the target pads.
    let mut bytes = with_kind(2, l.into_bytes());
    bytes.truncate(1 + offset_of!(ResultMsg, summary) + 4 + 64);
    let m: Box<ResultMsg> = Box::new(from_bytes(&bytes[1..]));
    assert!(m.decode().is_ok());
    write(t, "result_succeeded", &bytes);
    let mut l = Layout::new::<StatusMsg>();
    l.put(
        offset_of!(StatusMsg, version),
        &SUPERVISOR_VERSION.to_ne_bytes(),
    );
    l.put(offset_of!(StatusMsg, state), &2u32.to_ne_bytes());
    l.put(offset_of!(StatusMsg, goal_id), &1u64.to_ne_bytes());
    l.put(
        offset_of!(StatusMsg, period_ns),
        &200_000_000u64.to_ne_bytes(),
    );
    utf8(
        &mut l,
        offset_of!(StatusMsg, task),
        "synchronous/0_cheese_sandwich",
    );
    utf8(&mut l, offset_of!(StatusMsg, method), "pace");
    utf8(
        &mut l,
        offset_of!(StatusMsg, episode_prefix),
        "pace/supervisor/episode/1",
    );
    let bytes = with_kind(3, l.into_bytes());
    assert!(from_bytes::<StatusMsg>(&bytes[1..]).decode().is_ok());
    write(t, "status_running", &bytes);
}

fn main() {
    bus();
    actuator();
    answers();
    goals();
    // Every committed seed runs through its target without a finding.
    for t in pace_fuzz::TARGETS {
        for e in std::fs::read_dir(corpus(t)).expect("corpus folder") {
            let path = e.expect("entry").path();
            pace_fuzz::run_target(t, &std::fs::read(&path).expect("read a seed"));
        }
    }
    println!("all seeds run clean");
}
