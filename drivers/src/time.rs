//! Time newtypes and the injected [`Clock`].
//!
//! All deadline logic in this crate reads time through a [`Clock`], so it can be driven by
//! the real [`MonotonicClock`] (`CLOCK_MONOTONIC`, shared by every process on the machine) or
//! by a [`MockClock`] whose [`MockClockHandle`] a test advances: deadline logic is then
//! tested deterministically, without sleeping.

use core::fmt;
use core::ops::{Add, AddAssign, Sub};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A span of time in nanoseconds.
#[derive(Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(transparent)]
pub struct Nanos(pub u64);

impl Nanos {
    /// Zero length.
    pub const ZERO: Nanos = Nanos(0);
    /// The longest representable span.
    pub const MAX: Nanos = Nanos(u64::MAX);

    /// `us` microseconds.
    pub const fn from_micros(us: u64) -> Nanos {
        Nanos(us.saturating_mul(1_000))
    }
    /// `ms` milliseconds.
    pub const fn from_millis(ms: u64) -> Nanos {
        Nanos(ms.saturating_mul(1_000_000))
    }
    /// `s` seconds.
    pub const fn from_secs(s: u64) -> Nanos {
        Nanos(s.saturating_mul(1_000_000_000))
    }
    /// Seconds as a float; negative and non-finite inputs give zero, huge ones saturate.
    pub fn from_secs_f64(s: f64) -> Nanos {
        if s.is_finite() && s > 0.0 {
            let ns = s * 1e9;
            if ns >= u64::MAX as f64 {
                Nanos::MAX
            } else {
                Nanos(ns.round() as u64)
            }
        } else {
            Nanos::ZERO
        }
    }
    /// The span in nanoseconds.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }
    /// The span in (fractional) seconds.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 / 1e9
    }
    /// The span in (fractional) microseconds.
    pub fn as_micros_f64(self) -> f64 {
        self.0 as f64 / 1e3
    }
    /// `self * factor`, saturating; a negative or non-finite factor gives zero.
    pub fn scale(self, factor: f64) -> Nanos {
        Nanos::from_secs_f64(self.as_secs_f64() * factor)
    }
    /// Saturating subtraction.
    pub const fn saturating_sub(self, other: Nanos) -> Nanos {
        Nanos(self.0.saturating_sub(other.0))
    }
    /// Conversion to the standard library's duration.
    pub const fn to_std(self) -> core::time::Duration {
        core::time::Duration::from_nanos(self.0)
    }
}

impl From<core::time::Duration> for Nanos {
    fn from(d: core::time::Duration) -> Self {
        Nanos(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
    }
}

impl Add for Nanos {
    type Output = Nanos;
    fn add(self, rhs: Nanos) -> Nanos {
        Nanos(self.0.saturating_add(rhs.0))
    }
}

impl core::ops::AddAssign for Nanos {
    fn add_assign(&mut self, rhs: Nanos) {
        *self = *self + rhs;
    }
}

impl Sub for Nanos {
    type Output = Nanos;
    /// Saturating: never below zero.
    fn sub(self, rhs: Nanos) -> Nanos {
        self.saturating_sub(rhs)
    }
}

impl fmt::Debug for Nanos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}ns", self.0)
    }
}

impl fmt::Display for Nanos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 >= 1_000_000_000 {
            write!(f, "{:.3}s", self.as_secs_f64())
        } else if self.0 >= 1_000_000 {
            write!(f, "{:.3}ms", self.0 as f64 / 1e6)
        } else if self.0 >= 1_000 {
            write!(f, "{:.3}us", self.as_micros_f64())
        } else {
            write!(f, "{}ns", self.0)
        }
    }
}

/// A point on a monotonic clock, in nanoseconds since that clock's epoch.
///
/// For [`MonotonicClock`] this is `CLOCK_MONOTONIC`, which every process on one machine
/// shares, so a `MonoTime` can cross a process boundary (the iceoryx2 protocol does this).
#[derive(Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(transparent)]
pub struct MonoTime(pub u64);

impl MonoTime {
    /// The clock's epoch.
    pub const ZERO: MonoTime = MonoTime(0);

    /// Nanoseconds since the epoch.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }
    /// The span from `earlier` to `self`, zero if `earlier` is later.
    pub const fn saturating_since(self, earlier: MonoTime) -> Nanos {
        Nanos(self.0.saturating_sub(earlier.0))
    }
    /// The signed difference `self - other` in nanoseconds.
    pub const fn signed_since(self, other: MonoTime) -> i64 {
        (self.0 as i128 - other.0 as i128) as i64
    }
}

impl Add<Nanos> for MonoTime {
    type Output = MonoTime;
    fn add(self, rhs: Nanos) -> MonoTime {
        MonoTime(self.0.saturating_add(rhs.0))
    }
}

impl AddAssign<Nanos> for MonoTime {
    fn add_assign(&mut self, rhs: Nanos) {
        *self = *self + rhs;
    }
}

impl Sub<MonoTime> for MonoTime {
    type Output = Nanos;
    /// Saturating: a later `rhs` gives zero.
    fn sub(self, rhs: MonoTime) -> Nanos {
        self.saturating_since(rhs)
    }
}

impl fmt::Debug for MonoTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "t+{}ns", self.0)
    }
}

/// Wall seconds per nominal second: the one conversion between the nominal seconds of
/// reports and budgets and the wall (or virtual) time of clocks. Every duration and
/// token rate of a run scales by it, so a run at 0.01 has the shape of one at 1.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct TimeScale(pub f64);

impl TimeScale {
    /// The wall duration of `nominal_s` nominal seconds.
    pub fn wall(self, nominal_s: f64) -> Nanos {
        Nanos::from_secs_f64(nominal_s * self.0)
    }
    /// The nominal seconds of a wall duration.
    pub fn nominal(self, wall: Nanos) -> f64 {
        wall.as_secs_f64() / self.0
    }
    /// A rate per wall second as a rate per nominal second.
    pub fn nominal_rate(self, per_wall_s: f64) -> f64 {
        per_wall_s * self.0
    }
}

/// A source of monotonic time that can also sleep until an absolute instant.
pub trait Clock: Send + Sync {
    /// The current time.
    fn now(&self) -> MonoTime;
    /// Blocks until `deadline` (absolute); returns at once if it has passed.
    fn sleep_until(&self, deadline: MonoTime);
}

impl<C: Clock + ?Sized> Clock for &C {
    fn now(&self) -> MonoTime {
        (**self).now()
    }
    fn sleep_until(&self, deadline: MonoTime) {
        (**self).sleep_until(deadline)
    }
}

impl<C: Clock + ?Sized> Clock for Arc<C> {
    fn now(&self) -> MonoTime {
        (**self).now()
    }
    fn sleep_until(&self, deadline: MonoTime) {
        (**self).sleep_until(deadline)
    }
}

/// The real clock: `CLOCK_MONOTONIC`, sleeping with
/// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// The real clock.
    pub const fn new() -> Self {
        MonotonicClock
    }
}

impl Clock for MonotonicClock {
    fn now(&self) -> MonoTime {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always supported on
        // Linux, so the call cannot fail with valid arguments.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        debug_assert_eq!(rc, 0);
        MonoTime((ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64)
    }

    fn sleep_until(&self, deadline: MonoTime) {
        let ts = libc::timespec {
            tv_sec: (deadline.0 / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline.0 % 1_000_000_000) as libc::c_long,
        };
        loop {
            // SAFETY: `ts` is a valid timespec; with TIMER_ABSTIME the remainder argument is
            // unused and may be null.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    core::ptr::null_mut(),
                )
            };
            // clock_nanosleep returns the error number directly; on EINTR (a signal) the
            // absolute deadline is still valid, so simply sleep again.
            if rc != libc::EINTR {
                break;
            }
        }
    }
}

#[derive(Debug, Default)]
struct MockInner {
    now: AtomicU64,
    wake_latency: AtomicU64,
    sleeps: AtomicU64,
}

/// A clock that only moves when its [`MockClockHandle`] (or a sleep) moves it.
///
/// `sleep_until(t)` does not block: if `t` is in the future it sets the time to `t` plus the
/// configured wake-up latency, as if the thread had slept and woken late by that much.
#[derive(Debug, Clone)]
pub struct MockClock {
    inner: Arc<MockInner>,
}

/// The test's side of a [`MockClock`]: sets and advances the time.
#[derive(Debug, Clone)]
pub struct MockClockHandle {
    inner: Arc<MockInner>,
}

impl MockClock {
    /// A mock clock starting at `start`, and the handle that moves it.
    pub fn new(start: MonoTime) -> (MockClock, MockClockHandle) {
        let inner = Arc::new(MockInner::default());
        inner.now.store(start.0, Ordering::SeqCst);
        (
            MockClock {
                inner: inner.clone(),
            },
            MockClockHandle { inner },
        )
    }

    /// A mock clock starting at one second (so that "zero" is never a valid reading).
    pub fn mock() -> (MockClock, MockClockHandle) {
        MockClock::new(MonoTime(1_000_000_000))
    }
}

impl Clock for MockClock {
    fn now(&self) -> MonoTime {
        MonoTime(self.inner.now.load(Ordering::SeqCst))
    }

    fn sleep_until(&self, deadline: MonoTime) {
        self.inner.sleeps.fetch_add(1, Ordering::SeqCst);
        let latency = self.inner.wake_latency.load(Ordering::SeqCst);
        let _ = self
            .inner
            .now
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |now| {
                (now < deadline.0).then(|| deadline.0.saturating_add(latency))
            });
    }
}

impl MockClockHandle {
    /// The current mock time.
    pub fn now(&self) -> MonoTime {
        MonoTime(self.inner.now.load(Ordering::SeqCst))
    }
    /// Moves the time forward by `d`.
    pub fn advance(&self, d: Nanos) {
        self.inner.now.fetch_add(d.0, Ordering::SeqCst);
    }
    /// Sets the time (tests may move it backwards to check robustness).
    pub fn set(&self, t: MonoTime) {
        self.inner.now.store(t.0, Ordering::SeqCst);
    }
    /// Every future sleep wakes this much after its deadline.
    pub fn set_wake_latency(&self, d: Nanos) {
        self.inner.wake_latency.store(d.0, Ordering::SeqCst);
    }
    /// How many times `sleep_until` was called.
    pub fn sleeps(&self) -> u64 {
        self.inner.sleeps.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_conversions() {
        assert_eq!(Nanos::from_millis(3).as_nanos(), 3_000_000);
        assert_eq!(Nanos::from_secs_f64(1.5), Nanos(1_500_000_000));
        assert_eq!(Nanos::from_secs_f64(-1.0), Nanos::ZERO);
        assert_eq!(Nanos::from_secs_f64(f64::NAN), Nanos::ZERO);
        assert_eq!(Nanos::from_secs(4).scale(0.01), Nanos::from_millis(40));
        assert_eq!(Nanos::MAX + Nanos(1), Nanos::MAX);
        assert_eq!(format!("{}", Nanos::from_micros(1500)), "1.500ms");
    }

    #[test]
    fn mono_time_arithmetic_saturates() {
        let a = MonoTime(100);
        let b = a + Nanos(50);
        assert_eq!(b - a, Nanos(50));
        assert_eq!(a - b, Nanos::ZERO);
        assert_eq!(a.signed_since(b), -50);
    }

    #[test]
    fn monotonic_clock_moves_forward_and_sleeps_absolute() {
        let c = MonotonicClock::new();
        let t0 = c.now();
        let deadline = t0 + Nanos::from_millis(2);
        c.sleep_until(deadline);
        let t1 = c.now();
        assert!(t1 >= deadline, "woke before the absolute deadline");
        // A deadline in the past returns at once (no assertion on how fast).
        c.sleep_until(t0);
        assert!(c.now() >= t1);
    }

    #[test]
    fn mock_clock_sleep_jumps_to_deadline_plus_latency() {
        let (clock, handle) = MockClock::mock();
        let t0 = clock.now();
        clock.sleep_until(t0 + Nanos(1000));
        assert_eq!(clock.now(), t0 + Nanos(1000));
        handle.set_wake_latency(Nanos(7));
        clock.sleep_until(t0 + Nanos(2000));
        assert_eq!(clock.now(), t0 + Nanos(2007));
        // A past deadline does not move time.
        clock.sleep_until(t0);
        assert_eq!(clock.now(), t0 + Nanos(2007));
        handle.advance(Nanos(3));
        assert_eq!(handle.now(), t0 + Nanos(2010));
        assert_eq!(handle.sleeps(), 3);
    }
}
