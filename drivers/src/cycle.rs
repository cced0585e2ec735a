//! The cycle engine: a periodic loop on absolute deadlines.
//!
//! `next` starts one period after [`CycleEngine::start`] and advances by exactly one period
//! per cycle (`next += period`), so wake-up errors never accumulate. When a cycle overruns
//! (the body ends after the next deadline has already passed) the engine skips ahead to the
//! first deadline still in the future and counts the skipped cycles: it never bursts
//! through a backlog. Every cycle's wake-up latency (actual wake time minus deadline) is
//! recorded in a [`LatencyHistogram`]; nothing here allocates after construction.

use core::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::histogram::{LatencyHistogram, LatencySummary};
use crate::rt::{self, RtConfig, RtError, RtReport};
use crate::time::{Clock, MonoTime, Nanos};

/// Default rate: 1 kHz.
pub const DEFAULT_PERIOD: Nanos = Nanos::from_millis(1);

/// The cycle's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleConfig {
    /// The period (default 1 ms).
    pub period: Nanos,
    /// The real-time policy applied at thread start (see [`spawn_cycle_thread`]).
    pub rt: RtConfig,
}

impl Default for CycleConfig {
    fn default() -> Self {
        CycleConfig {
            period: DEFAULT_PERIOD,
            rt: RtConfig::default(),
        }
    }
}

impl CycleConfig {
    /// A configuration at `hz` cycles per second with real-time measures off.
    pub fn with_rate_hz(hz: u32) -> Result<Self, CycleCreateError> {
        if hz == 0 {
            return Err(CycleCreateError::ZeroPeriod);
        }
        Ok(CycleConfig {
            period: Nanos(1_000_000_000 / hz as u64),
            rt: RtConfig::default(),
        })
    }
}

/// Why a [`CycleEngine`] could not be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CycleCreateError {
    /// The period is zero.
    #[error("the cycle period must be positive")]
    ZeroPeriod,
}

/// One cycle, as seen by the body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Cycle index since start (counts skipped cycles too, so `deadline` =
    /// start + (index + 1) * period).
    pub index: u64,
    /// The absolute deadline this cycle was scheduled for.
    pub deadline: MonoTime,
    /// When the thread actually woke.
    pub woke: MonoTime,
    /// `woke - deadline`.
    pub latency: Nanos,
}

/// Counters and latency figures of a cycle loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStats {
    /// Cycles whose body ran.
    pub cycles: u64,
    /// Cycles skipped because of overruns.
    pub missed: u64,
    /// Cycles that overran (each may have skipped several).
    pub overruns: u64,
    /// The wake-up latency summary.
    pub latency: LatencySummary,
}

/// The periodic loop. `C` is the injected clock.
#[derive(Debug)]
pub struct CycleEngine<C: Clock> {
    clock: C,
    period: Nanos,
    next: MonoTime,
    index: u64,
    cycles: u64,
    missed: u64,
    overruns: u64,
    started: bool,
    histogram: LatencyHistogram,
}

impl<C: Clock> CycleEngine<C> {
    /// An engine with `period` on `clock`. Not started yet.
    pub fn new(clock: C, period: Nanos) -> Result<Self, CycleCreateError> {
        if period == Nanos::ZERO {
            return Err(CycleCreateError::ZeroPeriod);
        }
        Ok(CycleEngine {
            clock,
            period,
            next: MonoTime::ZERO,
            index: 0,
            cycles: 0,
            missed: 0,
            overruns: 0,
            started: false,
            histogram: LatencyHistogram::new(),
        })
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The period.
    pub fn period(&self) -> Nanos {
        self.period
    }

    /// The next absolute deadline.
    pub fn next_deadline(&self) -> MonoTime {
        self.next
    }

    /// Sets the first deadline one period from now. Called implicitly by the first
    /// [`CycleEngine::wait`].
    pub fn start(&mut self) {
        self.next = self.clock.now() + self.period;
        self.index = 0;
        self.started = true;
    }

    /// Sleeps until the next deadline and records the wake-up latency.
    pub fn wait(&mut self) -> Tick {
        if !self.started {
            self.start();
        }
        self.clock.sleep_until(self.next);
        let woke = self.clock.now();
        let latency = woke.saturating_since(self.next);
        self.histogram.record(latency);
        self.cycles += 1;
        Tick {
            index: self.index,
            deadline: self.next,
            woke,
            latency,
        }
    }

    /// Ends the current cycle: `next += period`, then, if that deadline has already passed,
    /// skips ahead to the first deadline in the future and counts the skipped cycles.
    /// Returns the number of cycles skipped.
    pub fn end_cycle(&mut self) -> u64 {
        self.next += self.period;
        self.index += 1;
        let now = self.clock.now();
        if now > self.next {
            let behind = now.saturating_since(self.next).0;
            let skip = behind.div_ceil(self.period.0);
            self.next += Nanos(skip.saturating_mul(self.period.0));
            self.index += skip;
            self.missed += skip;
            self.overruns += 1;
            skip
        } else {
            0
        }
    }

    /// Runs `body` once per cycle until it returns `Break` or `stop` is set.
    pub fn run<F: FnMut(&Tick) -> ControlFlow<()>>(&mut self, stop: &AtomicBool, mut body: F) {
        while !stop.load(Ordering::Relaxed) {
            let tick = self.wait();
            if body(&tick).is_break() {
                break;
            }
            self.end_cycle();
        }
    }

    /// Runs `body` for exactly `n` cycles (or until it returns `Break`).
    pub fn run_for<F: FnMut(&Tick) -> ControlFlow<()>>(&mut self, n: u64, mut body: F) {
        for _ in 0..n {
            let tick = self.wait();
            if body(&tick).is_break() {
                break;
            }
            self.end_cycle();
        }
    }

    /// The wake-up latency histogram.
    pub fn histogram(&self) -> &LatencyHistogram {
        &self.histogram
    }

    /// Counters and the latency summary.
    pub fn stats(&self) -> CycleStats {
        CycleStats {
            cycles: self.cycles,
            missed: self.missed,
            overruns: self.overruns,
            latency: self.histogram.summary(),
        }
    }
}

/// A running cycle thread; see [`spawn_cycle_thread`].
#[derive(Debug)]
pub struct CycleThread<T> {
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<Result<(T, CycleStats, RtReport), CycleThreadError>>,
}

/// Why a cycle thread did not run.
#[derive(Debug, thiserror::Error)]
pub enum CycleThreadError {
    /// The OS refused to create the thread.
    #[error("cannot spawn the cycle thread: {0}")]
    Spawn(#[from] std::io::Error),
    /// A strict real-time measure failed.
    #[error(transparent)]
    Rt(#[from] RtError),
    /// The engine could not be created.
    #[error(transparent)]
    Create(#[from] CycleCreateError),
    /// The thread panicked.
    #[error("the cycle thread panicked")]
    Panicked,
}

impl<T> CycleThread<T> {
    /// Asks the loop to stop after the current cycle.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Stops the loop and returns the state, the statistics and the real-time report.
    pub fn stop_and_join(self) -> Result<(T, CycleStats, RtReport), CycleThreadError> {
        self.request_stop();
        self.join()
    }

    /// Waits for the loop to end by itself (the body returned `Break`).
    pub fn join(self) -> Result<(T, CycleStats, RtReport), CycleThreadError> {
        self.handle.join().map_err(|_| CycleThreadError::Panicked)?
    }
}

/// Spawns the execution thread: applies `cfg.rt` once at thread start (refusing to run if a
/// `Strict` measure fails), builds `state` *on the thread* with `init` (so thread-bound
/// resources such as iceoryx2 ports are created where they are used), then runs `body`
/// every cycle until it returns `Break` or the thread is stopped.
pub fn spawn_cycle_thread<C, T, I, F>(
    name: &str,
    cfg: CycleConfig,
    clock: C,
    init: I,
    mut body: F,
) -> Result<CycleThread<T>, CycleThreadError>
where
    C: Clock + 'static,
    T: Send + 'static,
    I: FnOnce() -> T + Send + 'static,
    F: FnMut(&mut T, &Tick) -> ControlFlow<()> + Send + 'static,
{
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let handle = std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            let report = rt::apply(&cfg.rt)?;
            let mut state = init();
            let mut engine = CycleEngine::new(clock, cfg.period)?;
            engine.run(&stop2, |tick| body(&mut state, tick));
            Ok((state, engine.stats(), report))
        })?;
    Ok(CycleThread { stop, handle })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::time::{MockClock, MonotonicClock};

    #[test]
    fn zero_period_is_rejected() {
        let (clock, _) = MockClock::mock();
        assert_eq!(
            CycleEngine::new(clock, Nanos::ZERO).unwrap_err(),
            CycleCreateError::ZeroPeriod
        );
        assert!(CycleConfig::with_rate_hz(0).is_err());
        assert_eq!(
            CycleConfig::with_rate_hz(1000).unwrap().period,
            Nanos::from_millis(1)
        );
    }

    #[test]
    fn deadlines_are_absolute_and_do_not_drift() {
        let (clock, handle) = MockClock::mock();
        let t0 = clock.now();
        let period = Nanos::from_millis(1);
        let mut e = CycleEngine::new(clock, period).unwrap();
        handle.set_wake_latency(Nanos::from_micros(30));
        let mut deadlines = Vec::new();
        e.run_for(100, |t| {
            deadlines.push(t.deadline);
            assert_eq!(t.latency, Nanos::from_micros(30));
            ControlFlow::Continue(())
        });
        // Each deadline is exactly start + k * period despite a 30 us late wake every cycle.
        for (k, d) in deadlines.iter().enumerate() {
            assert_eq!(*d, t0 + Nanos(period.0 * (k as u64 + 1)));
        }
        let s = e.stats();
        assert_eq!(s.cycles, 100);
        assert_eq!(s.missed, 0);
        assert_eq!(s.latency.count, 100);
        assert_eq!(s.latency.max, Nanos::from_micros(30));
    }

    #[test]
    fn overrun_skips_ahead_and_counts_missed_cycles() {
        let (clock, handle) = MockClock::mock();
        let t0 = clock.now();
        let period = Nanos::from_millis(1);
        let mut e = CycleEngine::new(clock, period).unwrap();
        let mut ticks = Vec::new();
        e.run_for(5, |t| {
            ticks.push(*t);
            if t.index == 1 {
                // The body takes 3.5 periods: deadlines 3, 4 and 5 (ms) pass while it runs.
                handle.advance(Nanos::from_micros(3_500));
            }
            ControlFlow::Continue(())
        });
        let idx: Vec<u64> = ticks.iter().map(|t| t.index).collect();
        assert_eq!(idx, vec![0, 1, 5, 6, 7]);
        // No burst: the cycle after the overrun is the first future deadline, 6 ms.
        assert_eq!(ticks[2].deadline, t0 + Nanos::from_millis(6));
        let s = e.stats();
        assert_eq!(s.missed, 3);
        assert_eq!(s.overruns, 1);
        assert_eq!(s.cycles, 5);
    }

    #[test]
    fn finishing_exactly_on_the_next_deadline_is_not_an_overrun() {
        let (clock, handle) = MockClock::mock();
        let mut e = CycleEngine::new(clock, Nanos::from_millis(1)).unwrap();
        let t = e.wait();
        handle.set(t.deadline + Nanos::from_millis(1));
        assert_eq!(e.end_cycle(), 0);
        let _ = e.wait();
        // One nanosecond past the following deadline: that cycle is skipped.
        handle.advance(Nanos::from_millis(1) + Nanos(1));
        assert_eq!(e.end_cycle(), 1);
    }

    #[test]
    fn run_stops_on_break_and_on_flag() {
        let (clock, _) = MockClock::mock();
        let mut e = CycleEngine::new(clock, Nanos::from_millis(1)).unwrap();
        let stop = AtomicBool::new(false);
        let mut n = 0;
        e.run(&stop, |_| {
            n += 1;
            if n == 10 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        assert_eq!(n, 10);
        stop.store(true, Ordering::Relaxed);
        e.run(&stop, |_| panic!("must not run"));
    }

    #[test]
    fn real_clock_thread_runs_and_reports() {
        let cfg = CycleConfig::with_rate_hz(2000).unwrap();
        let th = spawn_cycle_thread(
            "pace-test-cycle",
            cfg,
            MonotonicClock::new(),
            || 0u64,
            |n, t| {
                *n += 1;
                assert!(t.woke >= t.deadline);
                if *n == 50 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
        )
        .unwrap();
        let (n, stats, report) = th.join().unwrap();
        assert_eq!(n, 50);
        assert_eq!(stats.cycles, 50);
        assert!(!report.degraded());
        assert_eq!(stats.latency.count, 50);
    }

    #[test]
    fn strict_rt_failure_refuses_to_start() {
        let mut cfg = CycleConfig::default();
        cfg.rt.core = 100_000;
        cfg.rt.pin = crate::rt::RtPolicy::Strict;
        let th = spawn_cycle_thread(
            "pace-test-strict",
            cfg,
            MonotonicClock::new(),
            || (),
            |_, _| panic!("the body must not run"),
        )
        .unwrap();
        assert!(matches!(th.join(), Err(CycleThreadError::Rt(_))));
    }
}
