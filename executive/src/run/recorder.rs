//! The recorder: a non-real-time reader of the run's services that turns every message
//! into a JSONL trace record (schema in `executive/TRACE.md`), flushed after every dispatch
//! and step record, and prints the per-step progress line. `pace monitor` is the same reader in
//! another process. Reporting lives here, deciding in the execution thread and watchdog.

use iceoryx2_bb_container::string::String as _;
use std::collections::HashMap;
use std::io::Write;
use std::time::Duration;

use pace_drivers::time::MonoTime;
use serde_json::{Value, json};

use super::bus::{self, Bus, BusError, GrantMsg, ProgressMsg, ProposalMsg, StepMsg, WatchdogMsg};
use super::report::{StepRecord, TimeBase};
use crate::events::{
    ExecEvent, GapCause, GrantReason, JobId, Progress, Proposal, ThinkPlan, WatchdogEvent,
};

/// Plans remembered for the budget fields of proposal records.
const PLANS_KEPT: usize = 64;

/// The reader's ports.
#[derive(Debug)]
pub struct Recorder {
    grants: bus::Sub<GrantMsg>,
    proposals: bus::Sub<ProposalMsg>,
    gaps: bus::Sub<WatchdogMsg>,
    steps: bus::Sub<StepMsg>,
    progress: Option<bus::Sub<ProgressMsg>>,
    format: TraceFormat,
}

/// Turns typed events into trace records (the schema of `executive/TRACE.md`): the
/// in-process recorder, `pace monitor` and the virtual-time mode all format through it.
#[derive(Debug)]
pub struct TraceFormat {
    tb: TimeBase,
    pipelined: bool,
    causes: HashMap<u32, GapCause>,
    budgets: HashMap<JobId, (u32, u32)>,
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
    /// `t0` (`MonoTime::ZERO`: since the first message seen). `progress` also reads the
    /// (throttled) thinking progress. Whether the method is serial is learnt from its
    /// grants.
    pub fn new(bus: &Bus, t0: MonoTime, time_scale: f64, progress: bool) -> Result<Self, BusError> {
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
            format: TraceFormat::new(t0, time_scale),
        })
    }

    /// For the in-process recorder, subscribed before the run publishes anything: samples
    /// missing before the first one of a service count as lost too (`pace monitor`, which
    /// may attach mid-run, does not count those).
    pub fn counting_from_start(mut self) -> Self {
        self.grants = self.grants.counting_from_start();
        self.proposals = self.proposals.counting_from_start();
        self.gaps = self.gaps.counting_from_start();
        self.steps = self.steps.counting_from_start();
        self.progress = self.progress.map(bus::Sub::counting_from_start);
        self
    }

    /// Samples lost to overflow so far, over all services.
    pub fn lost(&self) -> u64 {
        self.grants.lost
            + self.proposals.lost
            + self.gaps.lost
            + self.steps.lost
            + self.progress.as_ref().map_or(0, |p| p.lost)
    }

    /// Samples that did not decode so far, over all services.
    pub fn decode_errors(&self) -> u64 {
        self.grants.decode_errors
            + self.proposals.decode_errors
            + self.gaps.decode_errors
            + self.steps.decode_errors
            + self.progress.as_ref().map_or(0, |p| p.decode_errors)
    }

    /// Everything that arrived since the last call, in service order (grants, proposals,
    /// watchdog, steps); `f` gets each record.
    pub fn poll(&mut self, f: &mut dyn FnMut(Record)) {
        // Step events first into a buffer: an episode start sets the time origin before
        // the grants of the same poll are timed.
        let mut exec_events = Vec::new();
        while let Some(e) = self.steps.take() {
            if let ExecEvent::Start { .. } = e {
                f(self.format.exec(&e));
            } else {
                exec_events.push(e);
            }
        }
        while let Some(g) = self.grants.take() {
            f(self.format.plan(&g));
        }
        if let Some(mut ps) = self.progress.take() {
            while let Some(p) = ps.take() {
                f(self.format.progress(&p));
            }
            self.progress = Some(ps);
        }
        while let Some(p) = self.proposals.take() {
            f(self.format.proposal(&p));
        }
        while let Some(w) = self.gaps.take() {
            f(self.format.watchdog(&w));
        }
        for e in exec_events {
            f(self.format.exec(&e));
        }
    }
}

impl TraceFormat {
    /// Times in nominal seconds since `t0` (`MonoTime::ZERO`: the episode start, or the
    /// first instant seen).
    pub fn new(t0: MonoTime, time_scale: f64) -> Self {
        TraceFormat {
            tb: TimeBase {
                t0,
                scale: time_scale,
            },
            pipelined: true,
            causes: HashMap::new(),
            budgets: HashMap::new(),
        }
    }

    /// A `grant` record.
    pub fn plan(&mut self, g: &ThinkPlan) -> Record {
        if matches!(g.reason, GrantReason::Serial | GrantReason::PlanNext) {
            self.pipelined = false;
        }
        if self.budgets.len() >= PLANS_KEPT {
            self.budgets.clear();
        }
        self.budgets.insert(g.job, (g.soft, g.hard_cap));
        plain(json!({
            "kind": "grant", "job": g.job.0, "step": g.step, "reason": g.reason,
            "soft": g.soft, "hard": g.hard_cap, "tier": g.tier, "think": g.think,
            "alpha": g.alpha, "v": g.v,
            "answer_margin_s": g.answer_margin_s, "overhead_s": g.overhead_s, "tries": g.tries,
            "cut_at_s": g.cut_at.and_then(|t| self.tb.at(t)),
            "action_end_s": g.action_end.and_then(|t| self.tb.at(t)),
            "t_s": self.tb.at(g.issued),
        }))
    }

    /// A `progress` record.
    pub fn progress(&mut self, p: &Progress) -> Record {
        plain(json!({"kind": "progress", "job": p.job.0, "phase": p.phase,
            "tokens": p.tokens, "t_s": self.tb.at(p.at)}))
    }

    /// A `proposal`, `rejected`, `server_error`, `plan_invalid` or `plan_exhausted`
    /// record.
    pub fn proposal(&mut self, p: &Proposal) -> Record {
        let (soft, hard) = self.budgets.remove(&p.job).unwrap_or_default();
        plain(json!({
            "kind": p.kind, "job": p.job.0, "step": p.step, "tokens": p.tokens,
            "soft": soft, "hard": hard, "stop_reason": p.end,
            "cut": p.end.is_cut(), "feedback_given": p.feedback,
            "answer": p.answer.as_str(), "detail": p.detail.as_str(),
            "server": p.server,
            "think_s": self.tb.dur(p.think_time()),
            "cut_latency_us": p.cut_latency.0 as f64 / 1e3,
            "max_token_wait_s": self.tb.dur(p.max_token_wait),
            "first_token_wait_s": self.tb.dur(p.first_token_wait),
            "start_s": self.tb.at(p.started), "t_s": self.tb.at(p.ended),
        }))
    }

    /// A `cut` or `gap` record.
    pub fn watchdog(&mut self, w: &WatchdogEvent) -> Record {
        plain(match w {
            WatchdogEvent::Cut(c) => json!({"kind": "cut", "job": c.job.0, "step": c.step,
                "why": c.cause, "deadline_s": self.tb.at(c.deadline), "t_s": self.tb.at(c.at),
                "lateness_us": c.at.saturating_since(c.deadline).0 as f64 / 1e3}),
            WatchdogEvent::Gap(g) => {
                self.causes.insert(g.step, g.cause);
                json!({"kind": "gap", "job": g.job.0, "step": g.step, "cause": g.cause,
                    "deadline_s": self.tb.at(g.deadline), "ready_s": self.tb.at(g.ready),
                    "gap_s": self.tb.dur(g.gap())})
            }
        })
    }

    /// An `episode_start`, `dispatch`, `step` or `episode_end` record.
    pub fn exec(&mut self, e: &ExecEvent) -> Record {
        match e {
            ExecEvent::Start { at } => {
                if self.tb.t0 == MonoTime::ZERO {
                    self.tb.t0 = *at;
                }
                plain(json!({"kind": "episode_start", "t_s": self.tb.at(*at)}))
            }
            // Flushed too: a reader of the file sees which action the robot is running.
            ExecEvent::Step(s) if s.end.is_none() => Record {
                flush: true,
                ..plain(json!({"kind": "dispatch",
                    "step": s.step, "job": s.job.0,
                    "action": s.action.as_str(), "t_s": self.tb.at(s.start),
                    "expected_end_s": self.tb.at(s.expected_end),
                    "handover_us": s.handover.0 as f64 / 1e3}))
            },
            ExecEvent::Step(s) => {
                let cause = self.causes.get(&s.step).copied();
                let r = StepRecord::new(s, cause, self.pipelined, &mut self.tb);
                let line = progress_line(&r);
                let mut v = serde_json::to_value(&r).unwrap_or_default();
                if let Some(o) = v.as_object_mut() {
                    o.insert("kind".into(), "step".into());
                }
                Record {
                    value: v,
                    flush: true,
                    end: false,
                    line: Some(line),
                }
            }
            // Flushed: a fault campaign reads from the file when the robot was held.
            ExecEvent::Actuator(a) => Record {
                flush: true,
                ..plain(
                    json!({"kind": a.change, "step": a.step, "t_s": self.tb.at(a.at),
                    "world": format!("{:016x}", a.world),
                    "model_world": format!("{:016x}", a.model)}),
                )
            },
            ExecEvent::End(end) => Record {
                value: json!({"kind": "episode_end", "end": end.reason, "steps": end.steps,
                    "detail": end.detail.as_str(), "t_s": self.tb.at(end.at),
                    "world": format!("{:016x}", end.world)}),
                flush: true,
                end: true,
                line: None,
            },
        }
    }
}

/// The per-step line `pace run` prints.
pub fn progress_line(r: &StepRecord) -> String {
    format!(
        "step {:>3}  {:<40} {:<9} think {:>5}/{:<5} gap {:>6.2}s{}{}",
        r.step,
        r.action,
        r.outcome.as_str(),
        r.tokens,
        r.soft,
        r.gap_s,
        r.gap_cause.map(|c| format!(" ({c})")).unwrap_or_default(),
        if r.cut {
            format!("  cut ({})", r.stop_reason)
        } else {
            String::new()
        }
    )
}

/// Writes `r` as one JSONL line, flushing after dispatch, step and episode-end records.
pub fn write_record(w: &mut impl Write, r: &Record) -> std::io::Result<()> {
    serde_json::to_writer(&mut *w, &r.value).map_err(std::io::Error::other)?;
    w.write_all(b"\n")?;
    if r.flush { w.flush() } else { Ok(()) }
}

/// What the recorder could not record.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecorderCounts {
    /// Samples lost to overflow.
    pub lost: u64,
    /// Samples that did not decode.
    pub decode_errors: u64,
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
/// `progress`); `hook` sees each record first. Returns the samples lost and undecodable.
pub fn run(
    mut rec: Recorder,
    mut trace: Option<std::io::BufWriter<std::fs::File>>,
    progress: bool,
    hook: Option<fn(&Record)>,
    stop: &std::sync::atomic::AtomicBool,
) -> std::io::Result<RecorderCounts> {
    let mut ended_at: Option<std::time::Instant> = None;
    let mut err: Option<std::io::Error> = None;
    loop {
        rec.poll(&mut |r| {
            if let Some(h) = hook {
                h(&r);
            }
            if let Some(w) = trace.as_mut()
                && let Err(e) = write_record(w, &r)
                && err.is_none()
            {
                err = Some(e);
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
    let counts = RecorderCounts {
        lost: rec.lost(),
        decode_errors: rec.decode_errors(),
    };
    if let Some(w) = trace.as_mut() {
        if counts.lost > 0 {
            writeln!(w, "{}", json!({"kind": "lost", "count": counts.lost}))?;
        }
        w.flush()?;
    }
    Ok(counts)
}
