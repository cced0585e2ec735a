//! The iceoryx2 actuator transport: [`Iceoryx2Actuator`] (the executive's side) and
//! [`ActuatorServer`] (the robot side, serving any [`Actuator`] — the simulated one in
//! `pace actuator`, a real robot driver in a copy of it). Wire format: [`crate::protocol`]
//! and `drivers/PROTOCOL.md`.
//!
//! Liveness: the server publishes its state at least once per heartbeat period (default
//! 10 ms); the client reports [`ActuatorStatus::Lost`] when it has heard nothing for the
//! liveness timeout (default 50 ms), so a killed actuator process is detected within
//! timeout + one poll period. Both sides remove the stale resources of dead iceoryx2 nodes
//! (a crashed earlier run) when they start. Every service lives under a per-run prefix, so
//! runs with different prefixes never see each other's messages.

use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{NodeName, ServiceName, ipc_threadsafe};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as ps_factory};

use crate::api::{
    Accepted, ActionCommand, Actuator, ActuatorStatus, CancelError, InstanceRef, PollError,
    ResetError, Step, SubmitError, TransportFailure, WorldFingerprint,
};
use crate::protocol::{
    CMD_CANCEL, CMD_EXECUTE, CMD_RESET, COMMAND_SERVICE, CommandMsg, STATE_SERVICE, StateMsg,
    service_name,
};
use crate::time::{Clock, MonoTime, MonotonicClock, Nanos};

/// The iceoryx2 service flavour used on both sides (ports are `Send`, so an actuator can be
/// built on one thread and moved to the execution thread).
pub type Svc = ipc_threadsafe::Service;

/// The command publish-subscribe service.
pub type CommandService = ps_factory::PortFactory<Svc, CommandMsg, ()>;
/// The state publish-subscribe service.
pub type StateService = ps_factory::PortFactory<Svc, StateMsg, ()>;
/// An event service (the wake-up of a command or a state).
pub type EventService = event_factory::PortFactory<Svc>;

/// Why a node, a service or a port could not be set up.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SetupError {
    /// The prefix does not make a valid iceoryx2 service name.
    #[error("invalid service name {0:?}")]
    InvalidName(String),
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be opened or created (e.g. incompatible settings or payload).
    #[error("cannot open or create service {name}: {reason}")]
    Service {
        /// The service.
        name: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// A port could not be created.
    #[error("cannot create a port on {name}: {reason}")]
    Port {
        /// The service.
        name: String,
        /// iceoryx2's error.
        reason: String,
    },
}

/// Why [`Iceoryx2Actuator::connect`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConnectError {
    /// Setting up the iceoryx2 side failed.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// No actuator published its state within the connect timeout.
    #[error("no actuator answered under prefix {prefix:?} within {timeout}")]
    NoActuator {
        /// The prefix.
        prefix: String,
        /// The timeout.
        timeout: Nanos,
    },
    /// Receiving failed.
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
}

/// Why [`ActuatorServer::new`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ServeSetupError {
    /// Setting up the iceoryx2 side failed.
    #[error(transparent)]
    Setup(#[from] SetupError),
}

/// Why [`ActuatorServer::run`] stopped with an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ServeError {
    /// A port operation failed.
    #[error("transport failure: {0}")]
    Transport(TransportFailure),
    /// The served actuator failed to poll.
    #[error("actuator poll failed: {0}")]
    Poll(PollError),
}

/// The four services of `drivers/PROTOCOL.md` under one prefix, opened with its settings:
/// what [`Iceoryx2Actuator`] and [`ActuatorServer`] build their ports on, and what a driver
/// or a test that speaks the protocol message by message can use.
#[allow(missing_debug_implementations)] // iceoryx2's port factories are not Debug
pub struct Endpoints {
    /// The node the services were opened on.
    pub node: Node<Svc>,
    /// `P/actuator/command`, publish-subscribe.
    pub command: CommandService,
    /// `P/actuator/command`, event.
    pub command_event: EventService,
    /// `P/actuator/state`, publish-subscribe.
    pub state: StateService,
    /// `P/actuator/state`, event.
    pub state_event: EventService,
}

fn sname(prefix: &str, suffix: &str) -> Result<(String, ServiceName), SetupError> {
    let full = service_name(prefix, suffix);
    let name = ServiceName::new(&full).map_err(|_| SetupError::InvalidName(full.clone()))?;
    Ok((full, name))
}

/// Creates a node named `node_name`, removes the resources of dead nodes and opens (or
/// creates) the four services under `prefix`.
pub fn open_endpoints(prefix: &str, node_name: &str) -> Result<Endpoints, SetupError> {
    let name =
        NodeName::new(node_name).map_err(|_| SetupError::InvalidName(node_name.to_owned()))?;
    let node = NodeBuilder::new()
        .name(&name)
        .create::<Svc>()
        .map_err(|e| SetupError::Node(format!("{e:?}")))?;
    // Stale resources of a crashed earlier run (any prefix) are removed before we open.
    let cleanup = node.try_cleanup_dead_nodes();
    if cleanup.cleanups > 0 || cleanup.failed_cleanups > 0 {
        tracing::info!(
            "iceoryx2 dead-node cleanup: {} removed, {} failed",
            cleanup.cleanups,
            cleanup.failed_cleanups
        );
    }
    let svc_err = |full: &str, e: &dyn core::fmt::Debug| SetupError::Service {
        name: full.to_owned(),
        reason: format!("{e:?}"),
    };

    let (full, cmd_name) = sname(prefix, COMMAND_SERVICE)?;
    let command = node
        .service_builder(&cmd_name)
        .publish_subscribe::<CommandMsg>()
        .max_publishers(4)
        .max_subscribers(4)
        .history_size(0)
        .subscriber_max_buffer_size(16)
        .open_or_create()
        .map_err(|e| svc_err(&full, &e))?;
    let command_event = node
        .service_builder(&cmd_name)
        .event()
        .open_or_create()
        .map_err(|e| svc_err(&full, &e))?;

    let (full, state_name) = sname(prefix, STATE_SERVICE)?;
    let state = node
        .service_builder(&state_name)
        .publish_subscribe::<StateMsg>()
        .max_publishers(2)
        .max_subscribers(16)
        .history_size(1)
        .subscriber_max_buffer_size(64)
        .open_or_create()
        .map_err(|e| svc_err(&full, &e))?;
    let state_event = node
        .service_builder(&state_name)
        .event()
        .open_or_create()
        .map_err(|e| svc_err(&full, &e))?;
    Ok(Endpoints {
        node,
        command,
        command_event,
        state,
        state_event,
    })
}

fn port_err(name: &str, e: &dyn core::fmt::Debug) -> SetupError {
    SetupError::Port {
        name: name.to_owned(),
        reason: format!("{e:?}"),
    }
}

/// Waits until `listener` is notified or the absolute `deadline` (`CLOCK_MONOTONIC`)
/// passes, whichever comes first, and consumes the notifications; returns whether one
/// came (the caller then reads its subscriber).
///
/// Not the listener's own `timed_wait`: that timeout is a socket receive timeout with the
/// scheduler tick's granularity (4 ms at HZ=250; the actuator's action ends were 7 ms
/// late on it). Here the listener's descriptor is waited on with `ppoll`, whose timeout
/// is a high-resolution timer, so a notification still wakes the wait at once and the
/// deadline is met to the timer's slack; a timeout that returns before the deadline is
/// finished with `clock_nanosleep` on the deadline itself.
pub fn wait_event(listener: &Listener<Svc>, deadline: MonoTime) -> Result<bool, TransportFailure> {
    use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
    let clock = MonotonicClock;
    let mut notified = false;
    // A notification already pending: no wait (and its datagram is consumed).
    listener
        .try_wait(|_| notified = true)
        .map_err(|_| TransportFailure::Event)?;
    if notified {
        return Ok(true);
    }
    // SAFETY: the descriptor belongs to the listener, which outlives this call; it is
    // only polled, never closed or read here.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    loop {
        let now = clock.now();
        if now >= deadline {
            return Ok(false);
        }
        let left = deadline.saturating_since(now);
        let ts = libc::timespec {
            tv_sec: (left.0 / 1_000_000_000) as libc::time_t,
            tv_nsec: (left.0 % 1_000_000_000) as libc::c_long,
        };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is one valid pollfd, `ts` a valid timespec; a null signal mask
        // keeps the thread's mask.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if rc > 0 {
            listener
                .try_wait(|_| notified = true)
                .map_err(|_| TransportFailure::Event)?;
            // Readable without an activation (a stale datagram): report it anyway, the
            // caller's receive finds nothing and waits again.
            return Ok(true);
        }
        if rc == 0 {
            // The timer may round; never return before the deadline.
            clock.sleep_until(deadline);
            return Ok(false);
        }
        if std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return Err(TransportFailure::Event);
        }
    }
}

/// How long the waits for one awaited message (an acknowledgement, an action's end) poll
/// the event before they sleep on it, in all. The execution thread waits for news only
/// past a running action's expected end, when the end is due within tens of
/// microseconds; a sleeping thread's wake-up by the notification costs a cross-core wake
/// (about 1 ms at this VM's tail, where a timer wake-up is tens of microseconds:
/// `bench/DRIVERS.md`), the poll none. A budget, not a per-wait bound: a repeated wait
/// that polled each time would keep a real-time thread on its core and starve an
/// actuator process there.
pub const NEWS_SPIN: Nanos = Nanos::from_millis(1);

/// How long [`Actuator::reset`] waits for its acknowledgement.
pub const RESET_ACK_TIMEOUT: Nanos = Nanos::from_secs(2);

/// [`wait_event`], after polling the listener for up to `spin_left` (which the poll
/// spends): for waits whose event is due within microseconds (an action's end, an
/// acknowledgement, the command that follows an end), where a sleeping thread's wake-up
/// costs more than the poll. The caller refills `spin_left` (to [`NEWS_SPIN`]) when a
/// new event becomes due; a wait repeated for the same event then sleeps, so a
/// real-time caller cannot starve the process it waits for on its own core.
pub fn spin_then_wait(
    listener: &Listener<Svc>,
    deadline: MonoTime,
    spin_left: &mut Nanos,
) -> Result<bool, TransportFailure> {
    let started = MonotonicClock.now();
    let spin_until = started + *spin_left;
    let spent = |left: &mut Nanos| {
        *left = left.saturating_sub(MonotonicClock.now().saturating_since(started))
    };
    loop {
        let mut notified = false;
        listener
            .try_wait(|_| notified = true)
            .map_err(|_| TransportFailure::Event)?;
        if notified {
            spent(spin_left);
            return Ok(true);
        }
        let now = MonotonicClock.now();
        if now >= deadline {
            spent(spin_left);
            return Ok(false);
        }
        if now >= spin_until {
            spent(spin_left);
            return wait_event(listener, deadline);
        }
        core::hint::spin_loop();
    }
}

/// Settings of the executive's side.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientConfig {
    /// The per-run service prefix.
    pub prefix: String,
    /// How long `submit` / `cancel` wait for the acknowledgement.
    pub ack_timeout: Nanos,
    /// Silence after which the actuator is reported [`ActuatorStatus::Lost`].
    pub liveness_timeout: Nanos,
    /// How long [`Iceoryx2Actuator::connect`] waits for the first state message.
    pub connect_timeout: Nanos,
}

impl ClientConfig {
    /// Defaults (ack 50 ms, liveness 50 ms, connect 5 s) under `prefix`.
    pub fn new(prefix: &str) -> Self {
        ClientConfig {
            prefix: prefix.to_owned(),
            ack_timeout: Nanos::from_millis(50),
            liveness_timeout: Nanos::from_millis(50),
            connect_timeout: Nanos::from_secs(5),
        }
    }
}

/// The executive's side of the protocol: an [`Actuator`] backed by an external process.
///
/// `submit` and `cancel` publish the command, wake the actuator and wait (bounded by the
/// ack timeout) for the state message that acknowledges it, so their results mean the same
/// as for the in-process actuator. `poll` never blocks.
pub struct Iceoryx2Actuator<C: Clock = MonotonicClock> {
    clock: C,
    cfg: ClientConfig,
    command_pub: Publisher<Svc, CommandMsg, ()>,
    command_notifier: Notifier<Svc>,
    state_sub: Subscriber<Svc, StateMsg, ()>,
    state_listener: Listener<Svc>,
    // Dropped last: the ports above belong to it.
    _node: Node<Svc>,
    seq: u64,
    last: Option<StateMsg>,
    last_heard: MonoTime,
    status: ActuatorStatus,
    lost_since: Option<MonoTime>,
    /// A command sent with `*_nowait` whose acknowledgement has not been read: (seq, step).
    pending: Option<(u64, Step)>,
    /// Commands published.
    sent: u64,
    /// Polling left for the awaited message (an acknowledgement or a change of state):
    /// [`NEWS_SPIN`] after each command sent and each change received, spent by the
    /// waits, then they sleep. Without the bound a waiting real-time thread polls on and
    /// on, and an actuator process on the same core never runs to answer it.
    spin_left: Nanos,
    /// The actuator process last checked by [`Self::poll_budget`] and whether it may run
    /// on this thread's core (then no wait polls: the poller would keep it off the core).
    peer_core: Option<(u32, bool)>,
}

impl<C: Clock> core::fmt::Debug for Iceoryx2Actuator<C> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Iceoryx2Actuator")
            .field("prefix", &self.cfg.prefix)
            .field("seq", &self.seq)
            .field("status", &self.status)
            .finish()
    }
}

impl Iceoryx2Actuator<MonotonicClock> {
    /// Connects on the real clock: waits for the actuator's first state message.
    pub fn connect(cfg: ClientConfig) -> Result<Self, ConnectError> {
        Self::connect_with_clock(cfg, MonotonicClock)
    }
}

impl<C: Clock> Iceoryx2Actuator<C> {
    /// Connects with an injected clock (used for the liveness timeout). The connect
    /// timeout itself is measured on the real clock.
    pub fn connect_with_clock(cfg: ClientConfig, clock: C) -> Result<Self, ConnectError> {
        let ep = open_endpoints(&cfg.prefix, "pace-executive-actuator")?;
        let full = service_name(&cfg.prefix, COMMAND_SERVICE);
        let command_pub = ep
            .command
            .publisher_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let command_notifier = ep
            .command_event
            .notifier_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let full = service_name(&cfg.prefix, STATE_SERVICE);
        let state_sub = ep
            .state
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let state_listener = ep
            .state_event
            .listener_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let now = clock.now();
        let mut me = Iceoryx2Actuator {
            clock,
            cfg,
            command_pub,
            command_notifier,
            state_sub,
            state_listener,
            _node: ep.node,
            seq: 0,
            last: None,
            last_heard: now,
            status: ActuatorStatus::Idle,
            lost_since: None,
            pending: None,
            sent: 0,
            spin_left: NEWS_SPIN,
            peer_core: None,
        };
        let real = MonotonicClock;
        let until = real.now() + me.cfg.connect_timeout;
        loop {
            me.drain().map_err(ConnectError::Transport)?;
            if let Some(last) = me.last {
                // Commands are numbered after whatever the actuator acknowledged before (a
                // reconnecting executive must not reuse a sequence number).
                me.seq = last.ack_seq;
                me.status = last.to_status().map_err(ConnectError::Transport)?;
                return Ok(me);
            }
            if real.now() >= until {
                return Err(ConnectError::NoActuator {
                    prefix: me.cfg.prefix.clone(),
                    timeout: me.cfg.connect_timeout,
                });
            }
            let _ = me
                .state_listener
                .timed_wait(|_| {}, Duration::from_millis(5));
        }
    }

    /// Sends `cmd` without waiting for the acknowledgement (for a cycle that must not block
    /// for a round trip); returns its sequence number. Read the result with
    /// [`Iceoryx2Actuator::submit_result`] in a later cycle. Refused as busy while the actuator
    /// runs or while an earlier `*_nowait` command is unacknowledged.
    pub fn submit_nowait(&mut self, cmd: &ActionCommand) -> Result<u64, SubmitError> {
        match self.refresh().map_err(SubmitError::Transport)? {
            ActuatorStatus::Lost { .. } => return Err(SubmitError::Lost),
            ActuatorStatus::Running { step, .. } => {
                return Err(SubmitError::Busy { running: step });
            }
            _ => {}
        }
        if let Some((seq, step)) = self.pending
            && self.last.is_none_or(|m| m.ack_seq < seq)
        {
            return Err(SubmitError::Busy { running: step });
        }
        self.seq += 1;
        let seq = self.seq;
        self.send(CommandMsg::execute(seq, cmd))
            .map_err(SubmitError::Transport)?;
        self.pending = Some((seq, cmd.step));
        Ok(seq)
    }

    /// The result of the command `seq` sent with [`Iceoryx2Actuator::submit_nowait`]:
    /// `None` while unacknowledged (the caller applies its own deadline), `Some(Err(Lost))`
    /// if the actuator was lost meanwhile. Never blocks.
    pub fn submit_result(&mut self, seq: u64) -> Option<Result<Accepted, SubmitError>> {
        match self.refresh() {
            Err(t) => return Some(Err(SubmitError::Transport(t))),
            Ok(ActuatorStatus::Lost { .. }) => return Some(Err(SubmitError::Lost)),
            Ok(_) => {}
        }
        let last = self.last?;
        if last.ack_seq != seq {
            return None;
        }
        if self.pending.is_some_and(|(p, _)| p == seq) {
            self.pending = None;
        }
        Some(last.submit_result().map(|()| Accepted {
            step: last.step,
            start: MonoTime(last.start_ns),
            expected_end: MonoTime(last.expected_end_ns),
        }))
    }

    /// The process id the actuator reports.
    pub fn actuator_pid(&self) -> Option<u32> {
        self.last.map(|m| m.pid)
    }

    /// The last raw state message.
    pub fn last_message(&self) -> Option<&StateMsg> {
        self.last.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &ClientConfig {
        &self.cfg
    }

    /// Reads every pending state message; keeps the newest. Returns how many of this
    /// protocol version arrived.
    fn drain(&mut self) -> Result<u32, TransportFailure> {
        // Consume the wake-up notifications so they do not pile up.
        let _ = self.state_listener.try_wait(|_| {});
        let mut n = 0u32;
        loop {
            match self.state_sub.receive() {
                Ok(Some(sample)) => {
                    let msg = *sample;
                    if msg.version == crate::protocol::PROTOCOL_VERSION {
                        // A change (not a heartbeat): the next awaited message may be
                        // polled for again.
                        if self.last.is_none_or(|l| !l.same_news(&msg)) {
                            self.spin_left = NEWS_SPIN;
                        }
                        self.last = Some(msg);
                        self.last_heard = self.clock.now();
                        n = n.saturating_add(1);
                    }
                }
                Ok(None) => return Ok(n),
                Err(_) => return Err(TransportFailure::Receive),
            }
        }
    }

    /// The polling budget a wait may spend now: nothing when the actuator process may run
    /// on this thread's core (checked once per actuator process: two syscalls, no
    /// allocation), else what is left of [`NEWS_SPIN`].
    fn poll_budget(&mut self) -> &mut Nanos {
        let pid = self.last.map_or(0, |m| m.pid);
        let shares = match self.peer_core {
            Some((p, shares)) if p == pid => shares,
            _ => {
                let shares = pid == 0 || crate::rt::may_share_core(pid);
                self.peer_core = Some((pid, shares));
                shares
            }
        };
        if shares {
            self.spin_left = Nanos::ZERO;
        }
        &mut self.spin_left
    }

    fn refresh(&mut self) -> Result<ActuatorStatus, TransportFailure> {
        if let Some(since) = self.lost_since {
            self.status = ActuatorStatus::Lost { since };
            return Ok(self.status);
        }
        self.drain()?;
        let now = self.clock.now();
        if now.saturating_since(self.last_heard) > self.cfg.liveness_timeout {
            self.lost_since = Some(now);
            self.status = ActuatorStatus::Lost { since: now };
            tracing::warn!(
                "actuator under prefix {:?} lost: no state for {}",
                self.cfg.prefix,
                now.saturating_since(self.last_heard)
            );
            return Ok(self.status);
        }
        if let Some(last) = &self.last {
            self.status = last.to_status()?;
        }
        Ok(self.status)
    }

    fn send(&mut self, msg: CommandMsg) -> Result<(), TransportFailure> {
        self.command_pub
            .send_copy(msg)
            .map_err(|_| TransportFailure::Send)?;
        self.sent += 1;
        self.spin_left = NEWS_SPIN;
        self.command_notifier
            .notify()
            .map_err(|_| TransportFailure::Event)?;
        Ok(())
    }

    /// Waits for the state message acknowledging `seq`.
    fn wait_ack(&mut self, seq: u64) -> Result<StateMsg, AckWait> {
        self.wait_ack_for(seq, self.cfg.ack_timeout)
    }

    fn wait_ack_for(&mut self, seq: u64, timeout: Nanos) -> Result<StateMsg, AckWait> {
        let until = self.clock.now() + timeout;
        loop {
            let status = self.refresh().map_err(AckWait::Transport)?;
            if let ActuatorStatus::Lost { .. } = status {
                return Err(AckWait::Lost);
            }
            if let Some(last) = self.last
                && last.ack_seq == seq
            {
                return Ok(last);
            }
            let now = self.clock.now();
            if now >= until {
                return Err(AckWait::Timeout);
            }
            // Woken by the acknowledging state's notification (the bound is on the real
            // clock; with an injected mock clock it only paces the loop); polled first,
            // since the acknowledgement is one round trip away.
            let wait = until.saturating_since(now).min(Nanos::from_millis(1));
            let until = MonotonicClock.now() + wait;
            let budget = self.poll_budget();
            let mut left = *budget;
            let _ = spin_then_wait(&self.state_listener, until, &mut left);
            self.spin_left = left;
        }
    }
}

enum AckWait {
    Lost,
    Timeout,
    Transport(TransportFailure),
}

impl<C: Clock> Actuator for Iceoryx2Actuator<C> {
    fn submit(&mut self, cmd: &ActionCommand) -> Result<Accepted, SubmitError> {
        match self.refresh().map_err(SubmitError::Transport)? {
            ActuatorStatus::Lost { .. } => return Err(SubmitError::Lost),
            ActuatorStatus::Running { step, .. } => {
                return Err(SubmitError::Busy { running: step });
            }
            _ => {}
        }
        self.seq += 1;
        let seq = self.seq;
        self.send(CommandMsg::execute(seq, cmd))
            .map_err(SubmitError::Transport)?;
        let ack = self.wait_ack(seq).map_err(|e| match e {
            AckWait::Lost => SubmitError::Lost,
            AckWait::Timeout => SubmitError::Timeout,
            AckWait::Transport(t) => SubmitError::Transport(t),
        })?;
        ack.submit_result()?;
        Ok(Accepted {
            step: cmd.step,
            start: MonoTime(ack.start_ns),
            expected_end: MonoTime(ack.expected_end_ns),
        })
    }

    fn cancel(&mut self, step: Step) -> Result<(), CancelError> {
        if let ActuatorStatus::Lost { .. } = self.refresh().map_err(CancelError::Transport)? {
            return Err(CancelError::Lost);
        }
        self.seq += 1;
        let seq = self.seq;
        self.send(CommandMsg::cancel(seq, step))
            .map_err(CancelError::Transport)?;
        let ack = self.wait_ack(seq).map_err(|e| match e {
            AckWait::Lost => CancelError::Lost,
            AckWait::Timeout => CancelError::Timeout,
            AckWait::Transport(t) => CancelError::Transport(t),
        })?;
        ack.cancel_result()
    }

    fn poll(&mut self) -> Result<ActuatorStatus, PollError> {
        self.refresh().map_err(PollError::Transport)
    }

    fn status(&self) -> ActuatorStatus {
        self.status
    }

    /// Waits on the state event until `until` (`CLOCK_MONOTONIC`, whatever clock the
    /// liveness uses): first polling it for what is left of [`NEWS_SPIN`] since the last
    /// command or change (nothing if the actuator process may share this thread's
    /// core), then sleeping on it.
    fn wait_for_news(&mut self, until: MonoTime) -> bool {
        let mut left = *self.poll_budget();
        let r = spin_then_wait(&self.state_listener, until, &mut left).is_ok();
        self.spin_left = left;
        r
    }

    /// A state message received after the loss ends it: the connection is live again
    /// (commands numbered on after both sides' last sequence numbers, no pending
    /// `*_nowait` command), and its status is the new process's.
    fn reconnect(&mut self) -> Result<Option<ActuatorStatus>, PollError> {
        if self.lost_since.is_none() {
            return self.poll().map(Some);
        }
        if self.drain().map_err(PollError::Transport)? == 0 {
            return Ok(None);
        }
        let Some(last) = self.last else {
            return Ok(None);
        };
        let status = last.to_status().map_err(PollError::Transport)?;
        self.lost_since = None;
        self.pending = None;
        self.seq = self.seq.max(last.ack_seq);
        self.status = status;
        tracing::info!(
            "actuator under prefix {:?} heard again (pid {})",
            self.cfg.prefix,
            last.pid
        );
        Ok(Some(status))
    }

    /// Sends a reset and waits up to [`RESET_ACK_TIMEOUT`] (loading a world takes longer
    /// than starting an action); the acknowledging message carries the new world.
    fn reset(&mut self, instance: InstanceRef<'_>) -> Result<(), ResetError> {
        match self.refresh().map_err(ResetError::Transport)? {
            ActuatorStatus::Lost { .. } => return Err(ResetError::Lost),
            ActuatorStatus::Running { step, .. } => return Err(ResetError::Busy { running: step }),
            _ => {}
        }
        let msg = CommandMsg::reset(self.seq + 1, instance)
            .ok_or(ResetError::Transport(TransportFailure::Malformed))?;
        self.seq += 1;
        self.send(msg).map_err(ResetError::Transport)?;
        let ack = self
            .wait_ack_for(msg.seq, RESET_ACK_TIMEOUT.max(self.cfg.ack_timeout))
            .map_err(|e| match e {
                AckWait::Lost => ResetError::Lost,
                AckWait::Timeout => ResetError::Timeout,
                AckWait::Transport(t) => ResetError::Transport(t),
            })?;
        ack.reset_result()
    }

    fn messages_sent(&self) -> u64 {
        self.sent
    }

    /// The `world` field of the last state message (0, "none reported", is `None`).
    fn world_fingerprint(&self) -> Option<WorldFingerprint> {
        self.last
            .map(|m| WorldFingerprint(m.world))
            .filter(|w| w.0 != 0)
    }
}

/// Settings of the robot side.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServerConfig {
    /// The per-run service prefix.
    pub prefix: String,
    /// The state is published at least this often.
    pub heartbeat: Nanos,
}

impl ServerConfig {
    /// Defaults (heartbeat 10 ms) under `prefix`.
    pub fn new(prefix: &str) -> Self {
        ServerConfig {
            prefix: prefix.to_owned(),
            heartbeat: Nanos::from_millis(10),
        }
    }
}

/// Counters of a server run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServeStats {
    /// Commands handled.
    pub commands: u64,
    /// State messages published.
    pub published: u64,
    /// Malformed commands dropped.
    pub malformed: u64,
    /// Worlds reset to an instance's initial state.
    pub resets: u64,
}

/// Serves the protocol for any [`Actuator`]: waits for commands (woken by the command
/// event, or at the next timeline event or heartbeat), hands them to the actuator, polls
/// it and publishes its state on every change and every heartbeat.
pub struct ActuatorServer<A: Actuator> {
    actuator: A,
    cfg: ServerConfig,
    clock: MonotonicClock,
    command_sub: Subscriber<Svc, CommandMsg, ()>,
    command_listener: Listener<Svc>,
    state_pub: Publisher<Svc, StateMsg, ()>,
    state_notifier: Notifier<Svc>,
    node: Node<Svc>,
    msg: StateMsg,
    last_published: MonoTime,
    stats: ServeStats,
    /// An action ended since the last wait (the next command is imminent).
    just_ended: bool,
}

impl<A: Actuator> core::fmt::Debug for ActuatorServer<A> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ActuatorServer")
            .field("prefix", &self.cfg.prefix)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<A: Actuator> ActuatorServer<A> {
    /// Opens the services under `cfg.prefix` and publishes the first (idle) state.
    pub fn new(actuator: A, cfg: ServerConfig) -> Result<Self, ServeSetupError> {
        let ep = open_endpoints(&cfg.prefix, "pace-actuator")?;
        let full = service_name(&cfg.prefix, COMMAND_SERVICE);
        let command_sub = ep
            .command
            .subscriber_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let command_listener = ep
            .command_event
            .listener_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let full = service_name(&cfg.prefix, STATE_SERVICE);
        let state_pub = ep
            .state
            .publisher_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let state_notifier = ep
            .state_event
            .notifier_builder()
            .create()
            .map_err(|e| port_err(&full, &e))?;
        let mut msg = StateMsg::idle(std::process::id(), cfg.heartbeat);
        msg.set_status(&actuator.status());
        if let Some(w) = actuator.world_fingerprint() {
            msg.world = w.0;
        }
        let mut me = ActuatorServer {
            actuator,
            cfg,
            clock: MonotonicClock,
            command_sub,
            command_listener,
            state_pub,
            state_notifier,
            node: ep.node,
            msg,
            last_published: MonoTime::ZERO,
            stats: ServeStats::default(),
            just_ended: false,
        };
        // Publish right away so a waiting client connects without a heartbeat delay.
        me.publish().map_err(|_| {
            ServeSetupError::Setup(SetupError::Port {
                name: service_name(&me.cfg.prefix, STATE_SERVICE),
                reason: "first publication failed".into(),
            })
        })?;
        Ok(me)
    }

    /// The served actuator.
    pub fn actuator(&self) -> &A {
        &self.actuator
    }

    /// Counters so far.
    pub fn stats(&self) -> ServeStats {
        self.stats
    }

    fn publish(&mut self) -> Result<(), TransportFailure> {
        self.msg.seq += 1;
        let now = self.clock.now();
        self.msg.sent_ns = now.0;
        self.state_pub
            .send_copy(self.msg)
            .map_err(|_| TransportFailure::Send)?;
        // A missing listener is not an error: monitors may only subscribe.
        let _ = self.state_notifier.notify();
        self.last_published = now;
        self.stats.published += 1;
        Ok(())
    }

    fn handle(&mut self, cmd: CommandMsg) {
        self.stats.commands += 1;
        match cmd.kind {
            CMD_EXECUTE => match cmd.to_command() {
                Ok(c) => {
                    let r = self.actuator.submit(&c).map(|_| ());
                    self.msg.set_submit_ack(cmd.seq, &r);
                }
                Err(_) => {
                    self.stats.malformed += 1;
                    self.msg.set_malformed_ack(cmd.seq);
                }
            },
            CMD_CANCEL if cmd.version == crate::protocol::PROTOCOL_VERSION => {
                let r = self.actuator.cancel(cmd.step);
                self.msg.set_cancel_ack(cmd.seq, &r);
            }
            CMD_RESET => match cmd.to_reset() {
                Ok((task, seed)) => {
                    let r = self.actuator.reset(InstanceRef { task, seed });
                    if r.is_ok() {
                        self.stats.resets += 1;
                    }
                    self.msg.set_reset_ack(cmd.seq, &r);
                }
                Err(_) => {
                    self.stats.malformed += 1;
                    self.msg.set_malformed_ack(cmd.seq);
                }
            },
            _ => {
                self.stats.malformed += 1;
                self.msg.set_malformed_ack(cmd.seq);
            }
        }
    }

    /// One iteration: waits up to `max_wait` (less if an action ends or a heartbeat is due
    /// sooner), handles every pending command, polls the actuator, publishes if anything
    /// changed or the heartbeat is due.
    pub fn run_once(&mut self, max_wait: Nanos) -> Result<(), ServeError> {
        let now = self.clock.now();
        let heartbeat_due = self.last_published + self.cfg.heartbeat;
        let mut wake = heartbeat_due.min(now + max_wait);
        if let ActuatorStatus::Running { expected_end, .. } = self.actuator.status() {
            wake = wake.min(expected_end);
        }
        // Commands wake the wait at once; the action's end and the heartbeat are met on
        // their absolute instants (not the listener's tick-granular timeout). Right after
        // an action ended, the next command is due within the executive's hand-over:
        // polled for first.
        if matches!(self.actuator.status(), ActuatorStatus::Done { .. }) && self.just_ended {
            self.just_ended = false;
            let mut spin = NEWS_SPIN;
            spin_then_wait(&self.command_listener, wake, &mut spin)
                .map_err(ServeError::Transport)?;
        } else {
            wait_event(&self.command_listener, wake).map_err(ServeError::Transport)?;
        }
        let before = (self.msg.ack_seq, self.actuator.status());
        loop {
            match self.command_sub.receive() {
                Ok(Some(sample)) => {
                    let cmd = *sample;
                    drop(sample);
                    self.handle(cmd);
                }
                Ok(None) => break,
                Err(_) => return Err(ServeError::Transport(TransportFailure::Receive)),
            }
        }
        let status = self.actuator.poll().map_err(ServeError::Poll)?;
        self.msg.set_status(&status);
        // The world it reports when idle too: a restarted actuator tells the executive
        // which world it restarted with.
        if let Some(w) = self.actuator.world_fingerprint() {
            self.msg.world = w.0;
        }
        let changed = before != (self.msg.ack_seq, status);
        self.just_ended |= matches!(status, ActuatorStatus::Done { .. })
            && !matches!(before.1, ActuatorStatus::Done { .. });
        if changed || self.clock.now() >= self.last_published + self.cfg.heartbeat {
            self.publish().map_err(ServeError::Transport)?;
        }
        Ok(())
    }

    /// Serves until `stop` is set or the process receives SIGINT / SIGTERM. Sets the
    /// calling thread's timer slack to 1 us first: a normal thread's timers fire up to
    /// 50 us late by default, and the action ends are timed by them.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<ServeStats, ServeError> {
        // SAFETY: PR_SET_TIMERSLACK takes a plain value and changes only this thread's
        // timer slack; a failure leaves the default, so the result is not needed.
        let _ = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1000 as libc::c_ulong) };
        while !stop.load(Ordering::Relaxed) {
            if self.node.wait(Duration::ZERO).is_err() {
                break;
            }
            self.run_once(self.cfg.heartbeat)?;
        }
        Ok(self.stats)
    }
}

/// Dead iceoryx2 nodes on the machine (a killed process's, whose resources stay stale
/// until someone removes them); `None` if the node list cannot be read.
pub fn dead_node_count() -> Option<u64> {
    use iceoryx2::prelude::{CallbackProgression, Config, NodeState};
    let mut n = 0u64;
    Node::<Svc>::list(Config::global_config(), |s| {
        n += u64::from(matches!(s, NodeState::Dead(_)));
        CallbackProgression::Continue
    })
    .ok()?;
    Some(n)
}

/// Sets iceoryx2's own log level from `IOX2_LOG_LEVEL`, or to errors only (it otherwise
/// warns on every start that no config file exists). Call once at process start.
pub fn quiet_iceoryx2_logs() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn both_actuators_can_move_to_the_execution_thread() {
        assert_send::<Iceoryx2Actuator>();
        assert_send::<crate::sim::SimActuator<crate::world::SimWorld, MonotonicClock>>();
    }

    #[test]
    fn invalid_prefixes_are_reported() {
        let cfg = ClientConfig::new("iox2://reserved");
        assert!(matches!(
            Iceoryx2Actuator::connect(cfg),
            Err(ConnectError::Setup(SetupError::InvalidName(_)))
        ));
    }
}
