//! The client side of the supervisor's protocol ([`super::proto`], `SUPERVISOR.md`):
//! submit a goal, read the status heartbeat, wait for a goal's result. `pace goal`,
//! `pace status` and `pace soak` use it.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client as RrClient;
use iceoryx2::port::subscriber::Subscriber;
use pace_drivers::ipc::Svc;

use super::proto::{
    Answer, DecodeError, EncodeError, Goal, GoalRequest, GoalResponse, GoalResult, ResultMsg,
    ServiceError, Services, Status, StatusMsg,
};

/// Why a client operation did not get its answer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The services could not be opened (no supervisor under the prefix, ...).
    #[error(transparent)]
    Services(#[from] ServiceError),
    /// The goal does not fit the request message.
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// The supervisor did not answer in time.
    #[error("no answer from the supervisor under {prefix:?} within {secs} s")]
    NoAnswer {
        /// The prefix.
        prefix: String,
        /// The timeout.
        secs: f64,
    },
    /// The supervisor's heartbeat stopped while waiting.
    #[error("the supervisor under {prefix:?} stopped publishing its status for {secs:.1} s")]
    Gone {
        /// The prefix.
        prefix: String,
        /// Seconds since the last status.
        secs: f64,
    },
    /// An iceoryx2 port failed.
    #[error("iceoryx2: {0}")]
    Port(String),
    /// A message from the supervisor did not decode.
    #[error("malformed message from the supervisor: {0}")]
    Decode(#[from] DecodeError),
    /// SIGINT / SIGTERM while waiting (iceoryx2's node saw it), or the caller's stop.
    #[error("interrupted")]
    Interrupted,
}

/// How long without a status message before a waiting client calls the supervisor gone:
/// ten heartbeat periods, at least 2 s.
pub fn liveness(period_s: f64) -> Duration {
    Duration::from_secs_f64((10.0 * period_s).max(2.0))
}

/// A client of the supervisor under one prefix: the goal client port and result and
/// status subscribers, created at once so no result published after [`Client::open`]
/// passes unseen.
pub struct Client {
    svc: Services,
    goals: RrClient<Svc, GoalRequest, (), GoalResponse, ()>,
    results: Subscriber<Svc, ResultMsg, ()>,
    status: Subscriber<Svc, StatusMsg, ()>,
    /// Results received but not asked for yet, by goal id.
    unclaimed: HashMap<u64, GoalResult>,
    latest: Option<(Status, u64)>,
    last_beat: Instant,
    alive: Duration,
    next_ref: u64,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("prefix", &self.svc.prefix())
            .finish_non_exhaustive()
    }
}

impl Client {
    /// Opens the services of the supervisor under `prefix` as node `node_name`.
    pub fn open(prefix: &str, node_name: &str) -> Result<Self, ClientError> {
        let svc = Services::open(prefix, node_name)?;
        let results = svc.result_sub()?;
        let status = svc.status_sub()?;
        let goals = svc
            .goal
            .client_builder()
            .create()
            .map_err(|e| ClientError::Port(format!("goal client: {e:?}")))?;
        Ok(Client {
            svc,
            goals,
            results,
            status,
            unclaimed: HashMap::new(),
            latest: None,
            last_beat: Instant::now(),
            alive: liveness(0.2),
            next_ref: u64::from(std::process::id()) << 32,
        })
    }

    /// The supervisor's prefix.
    pub fn prefix(&self) -> &str {
        self.svc.prefix()
    }

    /// Sleeps up to `d` on the node; [`ClientError::Interrupted`] when iceoryx2 saw a
    /// termination request.
    pub fn nap(&self, d: Duration) -> Result<(), ClientError> {
        self.svc.node.wait(d).map_err(|_| ClientError::Interrupted)
    }

    /// Takes every status published since the last call; returns the newest status seen
    /// so far with its `sent_ns` (`None` before the first heartbeat).
    pub fn status(&mut self) -> Result<Option<&Status>, ClientError> {
        let mut newest = None;
        while let Ok(Some(s)) = self.status.receive() {
            newest = Some(*s.payload());
        }
        if let Some(m) = newest {
            let s = m.decode()?;
            self.last_beat = Instant::now();
            self.alive = liveness(s.period_s);
            self.latest = Some((s, m.sent_ns));
        }
        Ok(self.latest.as_ref().map(|(s, _)| s))
    }

    /// The newest status's publication time (`CLOCK_MONOTONIC` ns), if any.
    pub fn status_sent_ns(&self) -> Option<u64> {
        self.latest.as_ref().map(|(_, t)| *t)
    }

    /// Time since the last status message, and how long the heartbeat may pause before
    /// the supervisor counts as gone.
    pub fn heartbeat_age(&self) -> (Duration, Duration) {
        (self.last_beat.elapsed(), self.alive)
    }

    /// Submits `goal` (its `client_ref` is replaced by the client's own counter) and
    /// waits up to `timeout` for the verdict.
    pub fn submit(&mut self, goal: &Goal, timeout: Duration) -> Result<Answer, ClientError> {
        self.next_ref += 1;
        let req = GoalRequest::encode(&Goal {
            client_ref: self.next_ref,
            ..goal.clone()
        })?;
        let pending = self
            .goals
            .send_copy(req)
            .map_err(|e| ClientError::Port(format!("goal request: {e:?}")))?;
        let until = Instant::now() + timeout;
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(r.payload().decode()?),
                Ok(None) => {}
                Err(e) => return Err(ClientError::Port(format!("goal response: {e:?}"))),
            }
            if Instant::now() >= until {
                return Err(ClientError::NoAnswer {
                    prefix: self.prefix().to_owned(),
                    secs: timeout.as_secs_f64(),
                });
            }
            self.nap(Duration::from_millis(1))?;
        }
    }

    /// The result of goal `goal_id` if it has been published (results of other goals
    /// are kept for later calls).
    pub fn try_result(&mut self, goal_id: u64) -> Result<Option<GoalResult>, ClientError> {
        while let Ok(Some(r)) = self.results.receive() {
            let g = r.payload().decode()?;
            self.unclaimed.insert(g.goal_id, g);
        }
        Ok(self.unclaimed.remove(&goal_id))
    }

    /// Waits for the result of goal `goal_id`, polling every `poll`; [`ClientError::Gone`]
    /// when the heartbeat stops, [`ClientError::Interrupted`] when `stop()` says so or
    /// the node sees a termination request.
    pub fn wait_result(
        &mut self,
        goal_id: u64,
        poll: Duration,
        stop: impl Fn() -> bool,
    ) -> Result<GoalResult, ClientError> {
        loop {
            self.status()?;
            if let Some(r) = self.try_result(goal_id)? {
                return Ok(r);
            }
            let (age, alive) = self.heartbeat_age();
            if age > alive {
                return Err(ClientError::Gone {
                    prefix: self.prefix().to_owned(),
                    secs: age.as_secs_f64(),
                });
            }
            if stop() {
                return Err(ClientError::Interrupted);
            }
            self.nap(poll)?;
        }
    }
}
