//! Fallback reasoning servers: which server of the run's list the reasoning thread asks.
//!
//! The list is the primary (`RunSpec::server`, e.g. the remote GPU server) then the
//! fallbacks in order (e.g. a local llama-server). A request that fails at the server
//! ([`ThinkError::is_server_failure`]: down, stalled, 5xx/429, a broken stream) moves the
//! thread to the next server for the retry; a refused request does not (it would fail
//! anywhere). While a fallback serves, a prober thread asks the primary's `/health`
//! every [`PRIMARY_RECHECK`]; once it answers, the next request goes to the primary
//! again. The decisions are in [`Failover`] (no I/O, tested on its own); the prober only
//! reports.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use pace_llm_bridge::{ServerConfig, Session, ThinkError};

/// How often the primary's health is asked while a fallback serves.
pub const PRIMARY_RECHECK: Duration = Duration::from_secs(5);

/// Why the reasoning thread changed server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwitchCause {
    /// The server in use failed a request.
    Failed,
    /// The primary answers its health probe again.
    PrimaryBack,
}

/// A change of server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Switch {
    /// Index of the server left.
    pub from: usize,
    /// Index of the server now in use.
    pub to: usize,
    /// Why.
    pub cause: SwitchCause,
}

/// The choice of server (decisions only).
#[derive(Debug)]
pub struct Failover {
    count: usize,
    active: usize,
}

impl Failover {
    /// A choice among `count` servers (at least one), starting on the primary.
    pub fn new(count: usize) -> Self {
        Failover {
            count: count.max(1),
            active: 0,
        }
    }

    /// The server in use.
    pub fn active(&self) -> usize {
        self.active
    }

    /// After a request ended in `error`: the next server, if the server failed and
    /// there is another.
    pub fn after_error(&mut self, error: &ThinkError) -> Option<Switch> {
        if self.count < 2 || !error.is_server_failure() {
            return None;
        }
        let from = self.active;
        self.active = (self.active + 1) % self.count;
        Some(Switch {
            from,
            to: self.active,
            cause: SwitchCause::Failed,
        })
    }

    /// Before a request: back to the primary if a fallback serves and the primary
    /// answered its probe.
    pub fn before_request(&mut self, primary_up: bool) -> Option<Switch> {
        if self.active == 0 || !primary_up {
            return None;
        }
        let from = self.active;
        self.active = 0;
        Some(Switch {
            from,
            to: 0,
            cause: SwitchCause::PrimaryBack,
        })
    }
}

/// The primary's health prober: a thread that, while `active` is not the primary, asks
/// the primary's `/health` every `every` and raises `up` when it answers. Stopped and
/// joined on drop.
#[derive(Debug)]
pub struct PrimaryProbe {
    up: Arc<AtomicBool>,
    active: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PrimaryProbe {
    /// Starts probing `primary` (nothing is probed while the primary is in use).
    pub fn start(primary: &ServerConfig, every: Duration) -> std::io::Result<Self> {
        let (up, active, stop) = (
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicUsize::new(0)),
            Arc::new(AtomicBool::new(false)),
        );
        let mut cfg = primary.clone();
        cfg.connect_timeout = cfg.connect_timeout.min(Duration::from_secs(1));
        cfg.first_token_timeout = cfg.first_token_timeout.min(Duration::from_secs(2));
        let (u, a, s) = (up.clone(), active.clone(), stop.clone());
        let thread = std::thread::Builder::new()
            .name("pace-probe".into())
            .spawn(move || {
                let Ok(session) = Session::new(cfg) else {
                    return; // the primary's config was checked when the run started
                };
                let mut next = Instant::now() + every;
                while !s.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(20));
                    if Instant::now() < next {
                        continue;
                    }
                    next = Instant::now() + every;
                    if a.load(Ordering::Acquire) != 0 && session.health().is_ok() {
                        u.store(true, Ordering::Release);
                    }
                }
            })?;
        Ok(PrimaryProbe {
            up,
            active,
            stop,
            thread: Some(thread),
        })
    }

    /// Tells the prober which server is in use (it probes only while not the primary).
    pub fn set_active(&self, index: usize) {
        self.active.store(index, Ordering::Release);
        if index == 0 {
            self.up.store(false, Ordering::Release);
        }
    }

    /// Whether the primary answered since the last switch away from it (consumed).
    pub fn take_up(&self) -> bool {
        self.up.swap(false, Ordering::AcqRel)
    }
}

impl Drop for PrimaryProbe {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_llm_bridge::Phase;

    fn refused() -> ThinkError {
        ThinkError::Connect {
            url: "http://127.0.0.1:9".into(),
            phase: Phase::Connect,
            attempts: 3,
            detail: "connection refused".into(),
        }
    }

    #[test]
    fn a_failed_server_moves_to_the_next_and_wraps() {
        let mut f = Failover::new(3);
        let s = f.after_error(&refused()).unwrap();
        assert_eq!((s.from, s.to, s.cause), (0, 1, SwitchCause::Failed));
        assert_eq!(f.after_error(&refused()).unwrap().to, 2);
        assert_eq!(f.after_error(&refused()).unwrap().to, 0);
    }

    #[test]
    fn a_refused_request_or_a_single_server_stays() {
        let mut f = Failover::new(2);
        assert_eq!(f.after_error(&ThinkError::EmptyAnswer), None);
        assert_eq!(f.after_error(&ThinkError::InvalidRequest("x".into())), None);
        let mut one = Failover::new(1);
        assert_eq!(one.after_error(&refused()), None);
        assert_eq!(one.active(), 0);
        let http = |status| ThinkError::Http {
            status,
            phase: Phase::FirstToken,
            body: String::new(),
        };
        assert_eq!(f.after_error(&http(404)), None);
        assert_eq!(f.after_error(&http(429)).map(|s| s.to), Some(1));
    }

    #[test]
    fn back_to_the_primary_only_when_it_answers() {
        let mut f = Failover::new(2);
        assert_eq!(f.before_request(true), None, "already on the primary");
        f.after_error(&refused());
        assert_eq!(f.before_request(false), None);
        let s = f.before_request(true).unwrap();
        assert_eq!((s.from, s.to, s.cause), (1, 0, SwitchCause::PrimaryBack));
        assert_eq!(f.active(), 0);
    }
}
