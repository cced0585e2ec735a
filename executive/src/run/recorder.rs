//! The recorder: a non-real-time reader of the run's services that turns every message
//! into a JSONL trace record (schema in `executive/TRACE.md`), flushed after every step
//! record, and prints the per-step progress line. `pace monitor` is the same reader in
//! another process. Reporting lives here, deciding in the execution thread and watchdog.

use iceoryx2_bb_container::string::String as _;
use std::collections::HashMap;
use std::io::Write;
use std::time::Duration;

use serde_json::{Value, json};

use super::bus::{
    self, Bus, BusError, GapCause, GrantMsg, GrantReason, ProgressMsg, ProposalMsg, StepMsg,
    WatchdogMsg,
};

/// The reader's ports.
#[derive(Debug)]
pub struct Recorder {
    grants: bus::Sub<GrantMsg>,
    proposals: bus::Sub<ProposalMsg>,
    gaps: bus::Sub<WatchdogMsg>,
    steps: bus::Sub<StepMsg>,
    progress: Option<bus::Sub<ProgressMsg>>,
    t0_ns: u64,
    time_scale: f64,
    causes: HashMap<u32, u32>,
}

/// One record produced by [`Recorder::poll`].
#[derive(Debug, Clone)]
pub struct Record {
    /// The JSON object.
    pub value: Value,
    /// A step ended or the episode ended: flush after writing.
    pub flush: bool,
    /// The episode ended.
    pub end: bool,
    /// For ended steps: the progress line.
    pub line: Option<String>,
}

impl Recorder {
    /// Subscribes to the run's services; times are reported in nominal seconds since
    /// `t0_ns` (`CLOCK_MONOTONIC`; 0: since the first message seen). `progress` also
    /// reads the (throttled) thinking progress.
    pub fn new(bus: &Bus, t0_ns: u64, time_scale: f64, progress: bool) -> Result<Self, BusError> {
        Ok(Recorder {
            grants: bus.grant_sub()?,
            proposals: bus.proposal_sub()?,
            gaps: bus.gap_sub()?,
            steps: bus.step_sub()?,
            progress: if progress {
                Some(bus.progress_sub()?)
            } else {
                None
            },
            t0_ns,
            time_scale,
            causes: HashMap::new(),
        })
    }

    /// Samples lost to overflow so far, over all services.
    pub fn lost(&self) -> u64 {
        self.grants.lost
            + self.proposals.lost
            + self.gaps.lost
            + self.steps.lost
            + self.progress.as_ref().map_or(0, |p| p.lost)
    }

    fn t(&mut self, ns: u64) -> Value {
        if ns == 0 {
            return Value::Null;
        }
        if self.t0_ns == 0 {
            self.t0_ns = ns;
        }
        let s = (ns as f64 - self.t0_ns as f64) / 1e9 / self.time_scale;
        json!((s * 1e6).round() / 1e6)
    }

    fn dur(&self, ns: u64) -> f64 {
        (ns as f64 / 1e9 / self.time_scale * 1e6).round() / 1e6
    }

    /// Everything that arrived since the last call, in service order (grants, proposals,
    /// watchdog, steps); `f` gets each record.
    pub fn poll(&mut self, f: &mut dyn FnMut(Record)) {
        while let Some(g) = self.grants.take() {
            let reason = g.grant_reason().map_or("unknown", GrantReason::name);
            let v = json!({
                "kind": "grant", "job": g.job, "step": g.step, "reason": reason,
                "soft": g.soft, "hard": g.hard, "alpha": g.alpha, "v": g.v,
                "answer_margin_s": g.answer_margin_s, "tries": g.tries,
                "cut_at_s": self.t(g.cut_at_ns), "action_end_s": self.t(g.action_end_ns),
                "t_s": self.t(g.issued_ns),
            });
            f(plain(v));
        }
        if let Some(mut ps) = self.progress.take() {
            while let Some(p) = ps.take() {
                let phase = match p.phase {
                    bus::PHASE_STARTED => "started",
                    bus::PHASE_THINKING => "thinking",
                    _ => "answer",
                };
                let v = json!({"kind": "progress", "job": p.job, "phase": phase,
                    "tokens": p.tokens, "t_s": self.t(p.at_ns)});
                f(plain(v));
            }
            self.progress = Some(ps);
        }
        while let Some(p) = self.proposals.take() {
            let kind = match p.kind {
                bus::PROPOSAL_VALID => "proposal",
                bus::PROPOSAL_INVALID => "rejected",
                _ => "server_error",
            };
            let v = json!({
                "kind": kind, "job": p.job, "step": p.step, "tokens": p.tokens,
                "soft": p.soft, "hard": p.hard, "stop_reason": bus::stop_name(p.stop),
                "cut": p.cut != 0, "feedback_given": p.feedback != 0, "answer": p.answer.as_str(), "detail": p.detail.as_str(),
                "think_s": self.dur(p.ended_ns.saturating_sub(p.started_ns)),
                "cut_latency_us": p.cut_latency_ns as f64 / 1e3,
                "max_token_wait_s": self.dur(p.max_token_wait_ns),
                "start_s": self.t(p.started_ns), "t_s": self.t(p.ended_ns),
            });
            f(plain(v));
        }
        while let Some(w) = self.gaps.take() {
            let v = if w.kind == bus::WD_CUT {
                let why = match w.cause {
                    1 => "deadline",
                    2 => "superseded",
                    _ => "stop",
                };
                json!({"kind": "cut", "job": w.job, "step": w.step, "why": why,
                    "deadline_s": self.t(w.deadline_ns), "t_s": self.t(w.at_ns),
                    "lateness_us": w.at_ns.saturating_sub(w.deadline_ns) as f64 / 1e3})
            } else {
                self.causes.insert(w.step, w.cause);
                let cause = GapCause::from_code(w.cause).map_or("unknown", GapCause::name);
                json!({"kind": "gap", "job": w.job, "step": w.step, "cause": cause,
                    "deadline_s": self.t(w.deadline_ns), "ready_s": self.t(w.at_ns),
                    "gap_s": self.dur(w.gap_ns)})
            };
            f(plain(v));
        }
        while let Some(s) = self.steps.take() {
            match s.kind {
                bus::STEP_STARTED => {
                    let v = json!({"kind": "dispatch", "step": s.step, "job": s.job,
                        "action": s.action.as_str(), "t_s": self.t(s.start_ns),
                        "expected_end_s": self.t(s.expected_end_ns),
                        "handover_us": s.handover_ns as f64 / 1e3});
                    f(plain(v));
                }
                bus::STEP_DONE => {
                    let cause = self
                        .causes
                        .get(&s.step)
                        .and_then(|c| GapCause::from_code(*c))
                        .map(GapCause::name);
                    let outcome = match s.outcome {
                        1 => "succeeded",
                        2 => "failed",
                        _ => "cancelled",
                    };
                    let gap_s = self.dur(s.gap_ns);
                    let line = format!(
                        "step {:>3}  {:<40} {outcome:<9} think {:>5}/{:<5} gap {gap_s:>6.2}s{}{}",
                        s.step,
                        s.action.as_str(),
                        s.tokens,
                        s.soft,
                        cause.map(|c| format!(" ({c})")).unwrap_or_default(),
                        if s.cut != 0 {
                            format!("  cut ({})", bus::stop_name(s.stop))
                        } else {
                            String::new()
                        }
                    );
                    let v = json!({
                        "kind": "step", "step": s.step, "job": s.job,
                        "action": s.action.as_str(), "outcome": outcome,
                        "think_s": self.dur(s.think_ns),
                        "exec_s": self.dur(s.end_ns.saturating_sub(s.start_ns)),
                        "gap_s": gap_s, "gap_cause": cause,
                        "tokens": s.tokens, "soft": s.soft, "hard": s.hard, "alpha": s.alpha,
                        "cut": s.cut != 0, "stop_reason": bus::stop_name(s.stop),
                        "rejected": s.rejected,
                        "think_start_s": self.t(s.think_start_ns),
                        "think_end_s": self.t(s.think_end_ns),
                        "start_s": self.t(s.start_ns), "end_s": self.t(s.end_ns),
                        "handover_us": s.handover_ns as f64 / 1e3,
                        "world": format!("{:016x}", s.world),
                    });
                    f(Record {
                        value: v,
                        flush: true,
                        end: false,
                        line: Some(line),
                    });
                }
                _ => {
                    let end = match s.outcome {
                        bus::END_GOAL => "goal",
                        bus::END_STEP_LIMIT => "step limit",
                        bus::END_EXHAUSTED => "proposals exhausted",
                        bus::END_INTERRUPTED => "interrupted",
                        bus::END_TIME_LIMIT => "time limit",
                        _ => "fatal",
                    };
                    let v = json!({"kind": "episode_end", "end": end, "steps": s.step,
                        "detail": s.action.as_str(), "t_s": self.t(s.end_ns),
                        "world": format!("{:016x}", s.world)});
                    f(Record {
                        value: v,
                        flush: true,
                        end: true,
                        line: None,
                    });
                }
            }
        }
    }
}

fn plain(value: Value) -> Record {
    Record {
        value,
        flush: false,
        end: false,
        line: None,
    }
}

/// Runs the in-process recorder until the episode-end record (plus a short drain for
/// late records) or `stop`: writes the trace (if any) and prints progress lines (if
/// `progress`). Returns the samples lost to overflow.
pub fn run(
    mut rec: Recorder,
    mut trace: Option<std::io::BufWriter<std::fs::File>>,
    progress: bool,
    stop: &std::sync::atomic::AtomicBool,
) -> std::io::Result<u64> {
    let mut ended_at: Option<std::time::Instant> = None;
    let mut err: Option<std::io::Error> = None;
    loop {
        rec.poll(&mut |r| {
            if let Some(w) = trace.as_mut() {
                let res = serde_json::to_writer(&mut *w, &r.value)
                    .map_err(std::io::Error::other)
                    .and_then(|()| w.write_all(b"\n"))
                    .and_then(|()| if r.flush { w.flush() } else { Ok(()) });
                if let Err(e) = res
                    && err.is_none()
                {
                    err = Some(e);
                }
            }
            if progress && let Some(l) = &r.line {
                eprintln!("{l}");
            }
            if r.end {
                ended_at.get_or_insert_with(std::time::Instant::now);
            }
        });
        if let Some(e) = err.take() {
            return Err(e);
        }
        let done = ended_at.is_some_and(|t| t.elapsed() > Duration::from_millis(30))
            || stop.load(std::sync::atomic::Ordering::Relaxed);
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let lost = rec.lost();
    if let Some(w) = trace.as_mut() {
        if lost > 0 {
            writeln!(w, "{}", json!({"kind": "lost", "count": lost}))?;
        }
        w.flush()?;
    }
    Ok(lost)
}
