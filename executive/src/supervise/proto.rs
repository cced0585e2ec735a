//! The supervisor's iceoryx2 protocol (`executive/SUPERVISOR.md`): goal intake
//! (request-response), episode results and status (publish-subscribe), all under the
//! supervisor's prefix `P`. Messages are `#[repr(C)]`, fixed size, with a version field;
//! [`GoalRequest::decode`], [`ResultMsg::decode`] and [`StatusMsg::decode`] are the only
//! ways from a message to its meaning, and a message that breaks its invariants is a
//! typed [`DecodeError`], never a panic.

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{NodeName, ServiceName, ZeroCopySend};
use iceoryx2::service::port_factory::{
    publish_subscribe as ps_factory, request_response as rr_factory,
};
use pace_drivers::ipc::Svc;
use pace_drivers::protocol::service_name;

use crate::events::EndReason;
use crate::wire::{UnknownCode, wire_enum};

/// Version of every supervisor message; a reader refuses other versions.
pub const SUPERVISOR_VERSION: u32 = 1;

/// Goal intake (request-response: [`GoalRequest`] -> [`GoalResponse`]).
pub const GOAL: &str = "supervisor/goal";
/// Episode results ([`ResultMsg`], publish-subscribe).
pub const RESULT: &str = "supervisor/result";
/// Heartbeat and status ([`StatusMsg`], publish-subscribe, history 1).
pub const STATUS: &str = "supervisor/status";

/// Capacity of a task name (`synchronous/0_cheese_sandwich`).
pub const TASK_BYTES: usize = 96;
/// Capacity of a method or dataset name.
pub const NAME_BYTES: usize = 64;
/// Capacity of a reason or detail text.
pub const DETAIL_BYTES: usize = 256;
/// Capacity of a service prefix.
pub const PREFIX_BYTES: usize = 128;
/// Capacity of a file path.
pub const PATH_BYTES: usize = 512;
/// Capacity of the episode summary's JSON (the largest Robotouille episode, 95 steps,
/// is about 45 KB with its step records).
pub const SUMMARY_BYTES: usize = 64 * 1024;

/// UTF-8 text of at most `N` bytes in a fixed field: a length, then the bytes.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct Utf8Text<const N: usize> {
    len: u32,
    bytes: [u8; N],
}

/// A text that does not fit its field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("text of {len} bytes exceeds the field's {capacity} bytes")]
pub struct TooLong {
    /// The text's length.
    pub len: usize,
    /// The field's capacity.
    pub capacity: usize,
}

impl<const N: usize> Utf8Text<N> {
    /// The empty text.
    pub const EMPTY: Self = Utf8Text {
        len: 0,
        bytes: [0; N],
    };

    /// `s` in the field, or why it does not fit.
    pub fn new(s: &str) -> Result<Self, TooLong> {
        if s.len() > N {
            return Err(TooLong {
                len: s.len(),
                capacity: N,
            });
        }
        let mut t = Self::EMPTY;
        t.bytes[..s.len()].copy_from_slice(s.as_bytes());
        t.len = s.len() as u32;
        Ok(t)
    }

    /// `s` cut to the field at a character boundary (for texts the writer composes, such
    /// as error details, where a shortened text is better than none).
    pub fn truncated(s: &str) -> Self {
        let mut end = s.len().min(N);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        Self::new(&s[..end]).unwrap_or(Self::EMPTY)
    }

    /// The text, or why the field breaks its invariant (`field` names it in the error).
    pub fn get(&self, field: &'static str) -> Result<&str, DecodeError> {
        let len = self.len as usize;
        if len > N {
            return Err(DecodeError::TextTooLong {
                field,
                len: self.len,
                capacity: N,
            });
        }
        std::str::from_utf8(&self.bytes[..len]).map_err(|_| DecodeError::NotUtf8 { field })
    }
}

/// Why a message could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Written by another version of the protocol.
    #[error("supervisor message version {found}, this reader speaks {SUPERVISOR_VERSION}")]
    Version {
        /// The version read.
        found: u32,
    },
    /// A code that names nothing.
    #[error(transparent)]
    Code(#[from] UnknownCode),
    /// A text whose length field exceeds its capacity.
    #[error("text field `{field}` claims {len} bytes, its capacity is {capacity}")]
    TextTooLong {
        /// The field.
        field: &'static str,
        /// The length read.
        len: u32,
        /// The capacity.
        capacity: usize,
    },
    /// A text that is not UTF-8.
    #[error("text field `{field}` is not UTF-8")]
    NotUtf8 {
        /// The field.
        field: &'static str,
    },
    /// A required text that is empty.
    #[error("text field `{field}` is empty")]
    Empty {
        /// The field.
        field: &'static str,
    },
}

fn check_version(v: u32) -> Result<(), DecodeError> {
    if v == SUPERVISOR_VERSION {
        Ok(())
    } else {
        Err(DecodeError::Version { found: v })
    }
}

fn optional(s: &str) -> Option<String> {
    (!s.is_empty()).then(|| s.to_owned())
}

/// A goal as the supervisor reads it from a [`GoalRequest`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Goal {
    /// The task (`synchronous/0_cheese_sandwich`, `0_cheese_sandwich` or its index `0`).
    pub task: String,
    /// The instance seed.
    pub seed: u64,
    /// A method preset (`None`: the supervisor's configured method).
    pub method: Option<String>,
    /// The dataset (`None`: the task's own prefix, else `synchronous`).
    pub dataset: Option<String>,
    /// The client's own reference, echoed in the response.
    pub client_ref: u64,
}

/// A goal submitted to the supervisor (`P/supervisor/goal` request).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceGoalRequestV1")]
#[repr(C)]
pub struct GoalRequest {
    /// [`SUPERVISOR_VERSION`].
    pub version: u32,
    /// Padding.
    pub reserved: u32,
    /// The client's reference (echoed in [`GoalResponse::client_ref`]).
    pub client_ref: u64,
    /// Instance seed.
    pub seed: u64,
    /// Task name.
    pub task: Utf8Text<TASK_BYTES>,
    /// Method preset (empty: the supervisor's default).
    pub method: Utf8Text<NAME_BYTES>,
    /// Dataset (empty: from the task name, else `synchronous`).
    pub dataset: Utf8Text<NAME_BYTES>,
}

/// Why a goal could not be put into a [`GoalRequest`] (the client's side).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A text does not fit its field.
    #[error("{field}: {source}")]
    TooLong {
        /// The field.
        field: &'static str,
        /// The sizes.
        source: TooLong,
    },
}

impl GoalRequest {
    /// The request for `g`, or which text does not fit.
    pub fn encode(g: &Goal) -> Result<Self, EncodeError> {
        let t = |field, s: &str| -> Result<Utf8Text<NAME_BYTES>, EncodeError> {
            Utf8Text::new(s).map_err(|source| EncodeError::TooLong { field, source })
        };
        Ok(GoalRequest {
            version: SUPERVISOR_VERSION,
            reserved: 0,
            client_ref: g.client_ref,
            seed: g.seed,
            task: Utf8Text::new(&g.task).map_err(|source| EncodeError::TooLong {
                field: "task",
                source,
            })?,
            method: t("method", g.method.as_deref().unwrap_or(""))?,
            dataset: t("dataset", g.dataset.as_deref().unwrap_or(""))?,
        })
    }

    /// The goal, or why this request is malformed.
    pub fn decode(&self) -> Result<Goal, DecodeError> {
        check_version(self.version)?;
        let task = self.task.get("task")?;
        if task.is_empty() {
            return Err(DecodeError::Empty { field: "task" });
        }
        Ok(Goal {
            task: task.to_owned(),
            seed: self.seed,
            method: optional(self.method.get("method")?),
            dataset: optional(self.dataset.get("dataset")?),
            client_ref: self.client_ref,
        })
    }
}

wire_enum! {
    /// The supervisor's answer to a goal: accepted, or the reason it was rejected.
    pub enum Verdict {
        /// Queued; [`GoalResponse::goal_id`] names it.
        Accepted = 1 => "accepted",
        /// The task names no embedded task.
        UnknownTask = 2 => "unknown_task",
        /// The task has no instance with this seed.
        UnknownSeed = 3 => "unknown_seed",
        /// The method names no preset.
        UnknownMethod = 4 => "unknown_method",
        /// The dataset is neither `synchronous` nor `asynchronous`.
        UnknownDataset = 5 => "unknown_dataset",
        /// The request did not decode (version, text too long or not UTF-8, empty task).
        Malformed = 6 => "malformed",
        /// The goal queue is full.
        QueueFull = 7 => "queue_full",
        /// The supervisor is shutting down.
        ShuttingDown = 8 => "shutting_down",
    }
}

/// The supervisor's answer to one [`GoalRequest`] (`P/supervisor/goal` response).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceGoalResponseV1")]
#[repr(C)]
pub struct GoalResponse {
    /// [`SUPERVISOR_VERSION`].
    pub version: u32,
    /// [`Verdict`] code.
    pub verdict: u32,
    /// The request's `client_ref`.
    pub client_ref: u64,
    /// The goal's id (accepted goals; 0 otherwise).
    pub goal_id: u64,
    /// Goals ahead of this one (0: it runs next or now).
    pub ahead: u32,
    /// The supervisor's process id.
    pub pid: u32,
    /// Why it was rejected, in words.
    pub detail: Utf8Text<DETAIL_BYTES>,
}

/// A [`GoalResponse`] as read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Answer {
    /// Accepted or why not.
    pub verdict: Verdict,
    /// The request's reference.
    pub client_ref: u64,
    /// The goal id (0 unless accepted).
    pub goal_id: u64,
    /// Goals ahead of it.
    pub ahead: u32,
    /// The supervisor's pid.
    pub pid: u32,
    /// The reason in words.
    pub detail: String,
}

impl GoalResponse {
    /// The message for `a` (the detail is shortened to its field).
    pub fn encode(a: &Answer) -> Self {
        GoalResponse {
            version: SUPERVISOR_VERSION,
            verdict: a.verdict.code(),
            client_ref: a.client_ref,
            goal_id: a.goal_id,
            ahead: a.ahead,
            pid: a.pid,
            detail: Utf8Text::truncated(&a.detail),
        }
    }

    /// The answer, or why the message is malformed.
    pub fn decode(&self) -> Result<Answer, DecodeError> {
        check_version(self.version)?;
        Ok(Answer {
            verdict: Verdict::try_from(self.verdict)?,
            client_ref: self.client_ref,
            goal_id: self.goal_id,
            ahead: self.ahead,
            pid: self.pid,
            detail: self.detail.get("detail")?.to_owned(),
        })
    }
}

wire_enum! {
    /// How a goal ended.
    pub enum Outcome {
        /// The episode reached the goal.
        Succeeded = 1 => "succeeded",
        /// The episode ran and ended without reaching it ([`ResultMsg::end`] says why).
        Failed = 2 => "failed",
        /// The episode could not run (the detail says why: a server, an actuator, a file).
        CouldNotRun = 3 => "error",
        /// Not run: the supervisor shut down while the goal was queued.
        Cancelled = 4 => "cancelled",
    }
}

/// The end of one goal (`P/supervisor/result`).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceGoalResultV1")]
#[repr(C)]
pub struct ResultMsg {
    /// [`SUPERVISOR_VERSION`].
    pub version: u32,
    /// [`Outcome`] code.
    pub outcome: u32,
    /// Publication counter.
    pub seq: u64,
    /// The goal.
    pub goal_id: u64,
    /// [`EndReason`] code of a run episode (0: it did not run).
    pub end: u32,
    /// Steps executed.
    pub steps: u32,
    /// Step records left out of `summary` because they did not fit (0: all there; the
    /// trace has every one).
    pub records_omitted: u32,
    /// Padding.
    pub reserved: u32,
    /// What went wrong (error, cancelled, a faulty end).
    pub detail: Utf8Text<DETAIL_BYTES>,
    /// The episode's JSONL trace.
    pub trace: Utf8Text<PATH_BYTES>,
    /// The episode summary as `pace run --json` prints it (empty when it did not run).
    pub summary: Utf8Text<SUMMARY_BYTES>,
}

/// A [`ResultMsg`] as read.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalResult {
    /// The goal.
    pub goal_id: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// The episode's end (when it ran).
    pub end: Option<EndReason>,
    /// Steps executed.
    pub steps: u32,
    /// Step records left out of the summary.
    pub records_omitted: u32,
    /// What went wrong.
    pub detail: String,
    /// The trace file (empty when none).
    pub trace: String,
    /// The summary JSON (empty when it did not run).
    pub summary: String,
}

impl ResultMsg {
    /// The message for `r` (sequence number 0; the detail is shortened to its field).
    /// The summary must fit ([`SUMMARY_BYTES`]) and the path too.
    pub fn encode(r: &GoalResult) -> Result<Box<Self>, EncodeError> {
        let mut m = Box::new(ResultMsg {
            version: SUPERVISOR_VERSION,
            outcome: r.outcome.code(),
            seq: 0,
            goal_id: r.goal_id,
            end: r.end.map_or(0, EndReason::code),
            steps: r.steps,
            records_omitted: r.records_omitted,
            reserved: 0,
            detail: Utf8Text::truncated(&r.detail),
            trace: Utf8Text::new(&r.trace).map_err(|source| EncodeError::TooLong {
                field: "trace",
                source,
            })?,
            summary: Utf8Text::EMPTY,
        });
        m.summary = Utf8Text::new(&r.summary).map_err(|source| EncodeError::TooLong {
            field: "summary",
            source,
        })?;
        Ok(m)
    }

    /// The result, or why the message is malformed.
    pub fn decode(&self) -> Result<GoalResult, DecodeError> {
        check_version(self.version)?;
        Ok(GoalResult {
            goal_id: self.goal_id,
            outcome: Outcome::try_from(self.outcome)?,
            end: match self.end {
                0 => None,
                c => Some(EndReason::try_from(c)?),
            },
            steps: self.steps,
            records_omitted: self.records_omitted,
            detail: self.detail.get("detail")?.to_owned(),
            trace: self.trace.get("trace")?.to_owned(),
            summary: self.summary.get("summary")?.to_owned(),
        })
    }
}

wire_enum! {
    /// What the supervisor is doing.
    pub enum State {
        /// Waiting for goals.
        Idle = 1 => "idle",
        /// Running a goal's episode.
        Running = 2 => "running",
        /// Taking goals, but the last episode could not run (the detail says why).
        Degraded = 3 => "degraded",
        /// Stop requested: the running action is being cancelled, nothing new dispatched.
        SafeStop = 4 => "safe_stop",
        /// Queued goals rejected, traces flushed; the process exits.
        ShuttingDown = 5 => "shutting_down",
    }
}

/// Heartbeat and status (`P/supervisor/status`): published every status period and on
/// every change.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("PaceSupervisorStatusV1")]
#[repr(C)]
pub struct StatusMsg {
    /// [`SUPERVISOR_VERSION`].
    pub version: u32,
    /// [`State`] code.
    pub state: u32,
    /// Publication counter.
    pub seq: u64,
    /// The supervisor's process id.
    pub pid: u32,
    /// The running goal's step (steps dispatched so far; running only).
    pub step: u32,
    /// The running goal (0: none).
    pub goal_id: u64,
    /// Goals waiting.
    pub queue_len: u32,
    /// The queue's capacity.
    pub queue_capacity: u32,
    /// Goals that reached their goal.
    pub done: u64,
    /// Goals that ran and failed, or could not run.
    pub failed: u64,
    /// Goals rejected at intake or cancelled in the queue by a shutdown.
    pub rejected: u64,
    /// Since the supervisor started, ns.
    pub uptime_ns: u64,
    /// When this was published (`CLOCK_MONOTONIC` ns).
    pub sent_ns: u64,
    /// The heartbeat period, ns.
    pub period_ns: u64,
    /// The running goal's task.
    pub task: Utf8Text<TASK_BYTES>,
    /// The running goal's method.
    pub method: Utf8Text<NAME_BYTES>,
    /// The running episode's service prefix (`pace monitor --prefix`).
    pub episode_prefix: Utf8Text<PREFIX_BYTES>,
    /// Why degraded, or the supervisor's trace folder otherwise.
    pub detail: Utf8Text<DETAIL_BYTES>,
}

/// A [`StatusMsg`] as read (also what `pace status --json` prints).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Status {
    /// What the supervisor is doing.
    pub state: State,
    /// Its process id.
    pub pid: u32,
    /// The running goal (0: none).
    pub goal_id: u64,
    /// Its task.
    pub task: String,
    /// Its method.
    pub method: String,
    /// Steps dispatched so far.
    pub step: u32,
    /// The running episode's prefix.
    pub episode_prefix: String,
    /// Goals waiting.
    pub queue_len: u32,
    /// The queue's capacity.
    pub queue_capacity: u32,
    /// Goals that reached their goal.
    pub done: u64,
    /// Goals that failed or could not run.
    pub failed: u64,
    /// Goals rejected or cancelled.
    pub rejected: u64,
    /// Uptime, seconds.
    pub uptime_s: f64,
    /// Heartbeat period, seconds.
    pub period_s: f64,
    /// Publication counter.
    pub seq: u64,
    /// Why degraded, or the trace folder.
    pub detail: String,
}

impl StatusMsg {
    /// The message for `s` (texts shortened to their fields; `sent_ns` 0, set at send).
    pub fn encode(s: &Status) -> Self {
        StatusMsg {
            version: SUPERVISOR_VERSION,
            state: s.state.code(),
            seq: s.seq,
            pid: s.pid,
            step: s.step,
            goal_id: s.goal_id,
            queue_len: s.queue_len,
            queue_capacity: s.queue_capacity,
            done: s.done,
            failed: s.failed,
            rejected: s.rejected,
            uptime_ns: (s.uptime_s * 1e9) as u64,
            sent_ns: 0,
            period_ns: (s.period_s * 1e9) as u64,
            task: Utf8Text::truncated(&s.task),
            method: Utf8Text::truncated(&s.method),
            episode_prefix: Utf8Text::truncated(&s.episode_prefix),
            detail: Utf8Text::truncated(&s.detail),
        }
    }

    /// The status, or why the message is malformed.
    pub fn decode(&self) -> Result<Status, DecodeError> {
        check_version(self.version)?;
        Ok(Status {
            state: State::try_from(self.state)?,
            pid: self.pid,
            goal_id: self.goal_id,
            task: self.task.get("task")?.to_owned(),
            method: self.method.get("method")?.to_owned(),
            step: self.step,
            episode_prefix: self.episode_prefix.get("episode_prefix")?.to_owned(),
            queue_len: self.queue_len,
            queue_capacity: self.queue_capacity,
            done: self.done,
            failed: self.failed,
            rejected: self.rejected,
            uptime_s: self.uptime_ns as f64 / 1e9,
            period_s: self.period_ns as f64 / 1e9,
            seq: self.seq,
            detail: self.detail.get("detail")?.to_owned(),
        })
    }
}

/// Why the supervisor's services could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// A name that iceoryx2 refuses.
    #[error("invalid iceoryx2 name {0:?}")]
    InvalidName(String),
    /// The node could not be created.
    #[error("iceoryx2 node: {0}")]
    Node(String),
    /// No supervisor has created its services under this prefix.
    #[error("no supervisor is running under prefix {prefix:?} (service {service} does not exist)")]
    NoSupervisor {
        /// The prefix.
        prefix: String,
        /// The missing service.
        service: String,
    },
    /// Another supervisor serves this prefix.
    #[error("another supervisor already serves prefix {0:?}")]
    Taken(String),
    /// A service could not be opened or created.
    #[error("service {name}: {reason}")]
    Service {
        /// The service.
        name: String,
        /// The iceoryx2 error.
        reason: String,
    },
    /// A port could not be created.
    #[error("port on {name}: {reason}")]
    Port {
        /// The service.
        name: String,
        /// The iceoryx2 error.
        reason: String,
    },
}

/// The goal service.
pub type GoalService = rr_factory::PortFactory<Svc, GoalRequest, (), GoalResponse, ()>;
/// The result service.
pub type ResultService = ps_factory::PortFactory<Svc, ResultMsg, ()>;
/// The status service.
pub type StatusService = ps_factory::PortFactory<Svc, StatusMsg, ()>;

/// A node with the supervisor's three services opened.
#[derive(Debug)]
pub struct Services {
    prefix: String,
    /// The node.
    pub node: Node<Svc>,
    /// Goal intake.
    pub goal: GoalService,
    /// Results.
    pub result: ResultService,
    /// Status.
    pub status: StatusService,
    /// Dead nodes (a killed earlier run's, any prefix) whose stale resources were
    /// removed when the node was created.
    pub dead_nodes_removed: u64,
}

fn sname(prefix: &str, suffix: &str) -> Result<(String, ServiceName), ServiceError> {
    let full = service_name(prefix, suffix);
    let n = ServiceName::new(&full).map_err(|_| ServiceError::InvalidName(full.clone()))?;
    Ok((full, n))
}

/// Creates node `node_name` and removes the resources of dead nodes (a supervisor that
/// was killed leaves its services behind; a client must not mistake them for a live one).
pub fn node(node_name: &str) -> Result<Node<Svc>, ServiceError> {
    node_and_cleanup(node_name).map(|(n, _)| n)
}

/// [`node`], and how many dead nodes' stale resources it removed.
fn node_and_cleanup(node_name: &str) -> Result<(Node<Svc>, u64), ServiceError> {
    let dead_before = pace_drivers::ipc::dead_node_count().unwrap_or(0);
    let name =
        NodeName::new(node_name).map_err(|_| ServiceError::InvalidName(node_name.to_owned()))?;
    let node = NodeBuilder::new()
        .name(&name)
        .create::<Svc>()
        .map_err(|e| ServiceError::Node(format!("{node_name}: {e:?}")))?;
    let cleanup = node.try_cleanup_dead_nodes();
    // iceoryx2 already removes dead nodes while creating one (its default config), so
    // what this start removed is the difference of the counts.
    let after = pace_drivers::ipc::dead_node_count().unwrap_or(0);
    let removed = dead_before.saturating_sub(after).max(cleanup.cleanups);
    if removed > 0 {
        tracing::info!("iceoryx2: removed {removed} dead nodes");
    }
    Ok((node, removed))
}

impl Services {
    /// The supervisor's side: creates (or opens) the services under `prefix`.
    pub fn create(prefix: &str, node_name: &str) -> Result<Services, ServiceError> {
        Self::with(prefix, node_name, true)
    }

    /// A client's side: opens the services of the supervisor running under `prefix`
    /// ([`ServiceError::NoSupervisor`] when there is none).
    pub fn open(prefix: &str, node_name: &str) -> Result<Services, ServiceError> {
        Self::with(prefix, node_name, false)
    }

    fn with(prefix: &str, node_name: &str, create: bool) -> Result<Services, ServiceError> {
        let (node, dead_nodes_removed) = node_and_cleanup(node_name)?;
        let err = |full: &str, e: &dyn core::fmt::Debug| {
            let reason = format!("{e:?}");
            if reason.contains("DoesNotExist") {
                ServiceError::NoSupervisor {
                    prefix: prefix.to_owned(),
                    service: full.to_owned(),
                }
            } else {
                ServiceError::Service {
                    name: full.to_owned(),
                    reason,
                }
            }
        };
        let (full, n) = sname(prefix, GOAL)?;
        let b = node
            .service_builder(&n)
            .request_response::<GoalRequest, GoalResponse>();
        let goal = if create {
            b.max_servers(1)
                .max_clients(32)
                .max_active_requests_per_client(2)
                .max_response_buffer_size(2)
                .open_or_create()
                .map_err(|e| err(&full, &e))?
        } else {
            b.open().map_err(|e| err(&full, &e))?
        };
        let (full, n) = sname(prefix, RESULT)?;
        let b = node.service_builder(&n).publish_subscribe::<ResultMsg>();
        let result = if create {
            b.max_publishers(1)
                .max_subscribers(32)
                .history_size(0)
                .subscriber_max_buffer_size(4)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(|e| err(&full, &e))?
        } else {
            b.open().map_err(|e| err(&full, &e))?
        };
        let (full, n) = sname(prefix, STATUS)?;
        let b = node.service_builder(&n).publish_subscribe::<StatusMsg>();
        let status = if create {
            b.max_publishers(1)
                .max_subscribers(32)
                .history_size(1)
                .subscriber_max_buffer_size(8)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(|e| err(&full, &e))?
        } else {
            b.open().map_err(|e| err(&full, &e))?
        };
        Ok(Services {
            prefix: prefix.to_owned(),
            node,
            goal,
            result,
            status,
            dead_nodes_removed,
        })
    }

    /// The supervisor's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn port_err(&self, suffix: &str, e: &dyn core::fmt::Debug) -> ServiceError {
        ServiceError::Port {
            name: service_name(&self.prefix, suffix),
            reason: format!("{e:?}"),
        }
    }

    /// The goal server (one per prefix: a second supervisor gets [`ServiceError::Taken`]).
    pub fn goal_server(
        &self,
    ) -> Result<Server<Svc, GoalRequest, (), GoalResponse, ()>, ServiceError> {
        self.goal.server_builder().create().map_err(|e| {
            if format!("{e:?}").contains("ExceedsMaxSupportedServers") {
                ServiceError::Taken(self.prefix.clone())
            } else {
                self.port_err(GOAL, &e)
            }
        })
    }

    /// The result publisher.
    pub fn result_pub(&self) -> Result<Publisher<Svc, ResultMsg, ()>, ServiceError> {
        self.result
            .publisher_builder()
            .create()
            .map_err(|e| self.port_err(RESULT, &e))
    }

    /// A result subscriber.
    pub fn result_sub(&self) -> Result<Subscriber<Svc, ResultMsg, ()>, ServiceError> {
        self.result
            .subscriber_builder()
            .create()
            .map_err(|e| self.port_err(RESULT, &e))
    }

    /// The status publisher.
    pub fn status_pub(&self) -> Result<Publisher<Svc, StatusMsg, ()>, ServiceError> {
        self.status
            .publisher_builder()
            .create()
            .map_err(|e| self.port_err(STATUS, &e))
    }

    /// A status subscriber.
    pub fn status_sub(&self) -> Result<Subscriber<Svc, StatusMsg, ()>, ServiceError> {
        self.status
            .subscriber_builder()
            .create()
            .map_err(|e| self.port_err(STATUS, &e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal() -> Goal {
        Goal {
            task: "synchronous/0_cheese_sandwich".into(),
            seed: 84,
            method: Some("react".into()),
            dataset: None,
            client_ref: 7,
        }
    }

    #[test]
    fn every_message_round_trips() {
        let g = goal();
        assert_eq!(GoalRequest::encode(&g).unwrap().decode(), Ok(g));
        let a = Answer {
            verdict: Verdict::QueueFull,
            client_ref: 7,
            goal_id: 0,
            ahead: 0,
            pid: 12,
            detail: "queue full (8 goals)".into(),
        };
        assert_eq!(GoalResponse::encode(&a).decode(), Ok(a));
        let r = GoalResult {
            goal_id: 3,
            outcome: Outcome::Failed,
            end: Some(EndReason::StepLimit),
            steps: 15,
            records_omitted: 0,
            detail: String::new(),
            trace: "/tmp/x/goal-3.jsonl".into(),
            summary: "{\"success\":false}".into(),
        };
        assert_eq!(ResultMsg::encode(&r).unwrap().decode(), Ok(r));
        let s = Status {
            state: State::Running,
            pid: 1,
            goal_id: 3,
            task: "synchronous/0_cheese_sandwich".into(),
            method: "pace".into(),
            step: 4,
            episode_prefix: "sup/episode/3".into(),
            queue_len: 2,
            queue_capacity: 8,
            done: 1,
            failed: 0,
            rejected: 5,
            uptime_s: 2.5,
            period_s: 0.2,
            seq: 9,
            detail: String::new(),
        };
        assert_eq!(StatusMsg::encode(&s).decode(), Ok(s));
        crate::wire::assert_round_trips(Verdict::ALL, Verdict::code, Verdict::as_str);
        crate::wire::assert_round_trips(Outcome::ALL, Outcome::code, Outcome::as_str);
        crate::wire::assert_round_trips(State::ALL, State::code, State::as_str);
    }

    #[test]
    fn malformed_requests_are_typed_errors() {
        let good = GoalRequest::encode(&goal()).unwrap();
        let mut m = good;
        m.version = 2;
        assert_eq!(m.decode(), Err(DecodeError::Version { found: 2 }));
        let mut m = good;
        m.task.len = TASK_BYTES as u32 + 1;
        assert_eq!(
            m.decode(),
            Err(DecodeError::TextTooLong {
                field: "task",
                len: TASK_BYTES as u32 + 1,
                capacity: TASK_BYTES
            })
        );
        let mut m = good;
        m.method.len = u32::MAX;
        assert!(matches!(
            m.decode(),
            Err(DecodeError::TextTooLong {
                field: "method",
                ..
            })
        ));
        let mut m = good;
        m.dataset.bytes[0] = 0xff;
        m.dataset.len = 1;
        assert_eq!(m.decode(), Err(DecodeError::NotUtf8 { field: "dataset" }));
        let mut m = good;
        m.task.len = 0;
        assert_eq!(m.decode(), Err(DecodeError::Empty { field: "task" }));
        let mut r = GoalResponse::encode(&Answer {
            verdict: Verdict::Accepted,
            client_ref: 1,
            goal_id: 1,
            ahead: 0,
            pid: 1,
            detail: String::new(),
        });
        r.verdict = 99;
        assert!(matches!(r.decode(), Err(DecodeError::Code(_))));
        // UTF-8 (not only ASCII) is a text.
        let mut g = goal();
        g.task = "t\u{e2}che".into();
        assert_eq!(GoalRequest::encode(&g).unwrap().decode(), Ok(g));
    }

    #[test]
    fn texts_that_do_not_fit_are_refused_or_cut_at_a_character() {
        let mut g = goal();
        g.task = "x".repeat(TASK_BYTES + 1);
        assert_eq!(
            GoalRequest::encode(&g).err(),
            Some(EncodeError::TooLong {
                field: "task",
                source: TooLong {
                    len: TASK_BYTES + 1,
                    capacity: TASK_BYTES
                }
            })
        );
        let s = "\u{e9}".repeat(DETAIL_BYTES); // two bytes each
        let t = Utf8Text::<DETAIL_BYTES>::truncated(&s);
        assert_eq!(t.get("d").unwrap().len(), DETAIL_BYTES);
        let t = Utf8Text::<5>::truncated("ab\u{e9}\u{e9}");
        assert_eq!(t.get("d"), Ok("ab\u{e9}"));
    }
}
