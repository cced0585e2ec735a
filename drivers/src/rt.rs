//! Real-time policy, applied once at thread start: pin to a core, `SCHED_FIFO` priority,
//! `mlockall`. Each item has its own [`RtPolicy`]: `Off` skips it, `Warn` logs a failure and
//! continues degraded, `Strict` refuses to start ([`apply`] returns an error).

use core::fmt;

/// What to do about one real-time measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RtPolicy {
    /// Do not apply it.
    #[default]
    Off,
    /// Try; on failure log a warning and continue.
    Warn,
    /// Try; on failure refuse to start.
    Strict,
}

impl core::str::FromStr for RtPolicy {
    type Err = ParseRtPolicyError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "off" => Ok(RtPolicy::Off),
            "warn" => Ok(RtPolicy::Warn),
            "strict" => Ok(RtPolicy::Strict),
            _ => Err(ParseRtPolicyError),
        }
    }
}

/// The text was not `off`, `warn` or `strict`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("expected one of off, warn, strict")]
pub struct ParseRtPolicyError;

/// The real-time configuration of one thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtConfig {
    /// Core to pin to.
    pub core: usize,
    /// Policy for pinning.
    pub pin: RtPolicy,
    /// `SCHED_FIFO` priority (1..=99).
    pub fifo_priority: i32,
    /// Policy for `SCHED_FIFO`.
    pub fifo: RtPolicy,
    /// Policy for `mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)` (and the calling
    /// thread's stack faulted in; [`unlock_memory`] ends it).
    pub mlockall: RtPolicy,
}

impl Default for RtConfig {
    /// Everything off (a laptop without privileges runs unchanged).
    fn default() -> Self {
        RtConfig {
            core: 0,
            pin: RtPolicy::Off,
            fifo_priority: 80,
            fifo: RtPolicy::Off,
            mlockall: RtPolicy::Off,
        }
    }
}

impl RtConfig {
    /// The same policy for all three measures.
    pub fn all(policy: RtPolicy, core: usize, fifo_priority: i32) -> Self {
        RtConfig {
            core,
            pin: policy,
            fifo_priority,
            fifo: policy,
            mlockall: policy,
        }
    }
}

/// The result of one measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtItem {
    /// Not requested.
    Skipped,
    /// Applied.
    Applied,
    /// Failed, continued under `Warn`.
    Degraded(RtFailure),
}

/// What was applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtReport {
    /// Pinning.
    pub pin: RtItem,
    /// `SCHED_FIFO`.
    pub fifo: RtItem,
    /// `mlockall`.
    pub mlockall: RtItem,
}

impl RtReport {
    /// `true` if some requested measure could not be applied.
    pub fn degraded(&self) -> bool {
        [self.pin, self.fifo, self.mlockall]
            .iter()
            .any(|i| matches!(i, RtItem::Degraded(_)))
    }
}

/// Why one measure failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtFailure {
    /// The core does not exist or the affinity call failed.
    Pin {
        /// The requested core.
        core: usize,
    },
    /// The priority is outside the range the kernel accepts.
    BadPriority {
        /// The requested priority.
        priority: i32,
    },
    /// `pthread_setschedparam` failed with this errno.
    Fifo {
        /// errno.
        errno: i32,
    },
    /// `mlockall` failed with this errno.
    Mlockall {
        /// errno.
        errno: i32,
    },
}

impl fmt::Display for RtFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RtFailure::Pin { core } => write!(f, "cannot pin to core {core}"),
            RtFailure::BadPriority { priority } => {
                write!(f, "SCHED_FIFO priority {priority} outside 1..=99")
            }
            RtFailure::Fifo { errno } => write!(f, "SCHED_FIFO refused (errno {errno})"),
            RtFailure::Mlockall { errno } => write!(f, "mlockall refused (errno {errno})"),
        }
    }
}

/// A measure under `Strict` policy could not be applied: the thread must not start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("real-time policy is strict and could not be applied: {0}")]
pub struct RtError(pub RtFailure);

/// A core number that names no online core.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("core {core} does not exist: this machine has {cores} online cores (0..={})", .cores.saturating_sub(1))]
pub struct NoSuchCore {
    /// The requested core.
    pub core: usize,
    /// Online cores.
    pub cores: usize,
}

/// Online cores (`sysconf(_SC_NPROCESSORS_ONLN)`): every core a thread may be pinned to,
/// isolated ones (`isolcpus=`) included, whatever the process's own affinity mask.
pub fn online_cores() -> usize {
    // SAFETY: sysconf takes a name constant and has no memory-safety preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 {
        n as usize
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// `Ok` when `core` is an online core (checked before anything starts), else which
/// cores exist.
pub fn check_core(core: usize) -> Result<(), NoSuchCore> {
    let cores = online_cores();
    // The affinity set holds CPU_SETSIZE cores; beyond it there is nothing to pin to.
    if core < cores && core < libc::CPU_SETSIZE as usize {
        Ok(())
    } else {
        Err(NoSuchCore { core, cores })
    }
}

/// The core the calling thread runs on now (`sched_getcpu`), `None` if the call fails.
pub fn current_cpu() -> Option<usize> {
    // SAFETY: sched_getcpu takes no arguments and touches no memory of ours.
    let c = unsafe { libc::sched_getcpu() };
    usize::try_from(c).ok()
}

/// Whether process (or thread) `pid` may run on the core the calling thread runs on now:
/// its affinity mask holds that core. `true` when either cannot be read, so a caller that
/// would otherwise poll for `pid`'s answer sleeps instead.
pub fn may_share_core(pid: u32) -> bool {
    let (Some(cpu), Ok(pid)) = (current_cpu(), libc::pid_t::try_from(pid)) else {
        return true;
    };
    if cpu >= libc::CPU_SETSIZE as usize {
        return true;
    }
    // SAFETY: an all-zero cpu_set_t is a valid empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed; the call only writes it.
    let rc =
        unsafe { libc::sched_getaffinity(pid, core::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    // SAFETY: `cpu` is below CPU_SETSIZE (checked above) and `set` was initialised.
    rc != 0 || unsafe { libc::CPU_ISSET(cpu, &set) }
}

// Checked against the online cores, not the process's affinity mask: on a robot computer
// the execution core is isolated (`isolcpus=`, systemd `CPUAffinity=` of the
// housekeeping cores), so it is outside the mask the process starts with, and
// `sched_setaffinity` still moves a thread there.
fn pin(core: usize) -> Result<(), RtFailure> {
    let ok = check_core(core).is_ok()
        && core_affinity::set_for_current(core_affinity::CoreId { id: core });
    if ok {
        Ok(())
    } else {
        Err(RtFailure::Pin { core })
    }
}

fn fifo(priority: i32) -> Result<(), RtFailure> {
    // SAFETY: sched_get_priority_min/max take a policy constant and have no preconditions.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if priority < lo || priority > hi {
        return Err(RtFailure::BadPriority { priority });
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is always a valid handle for the calling thread and `param` is
    // a valid sched_param that outlives the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RtFailure::Fifo { errno: rc })
    }
}

/// Stack the calling thread faults in (and so locks) right after `mlockall`: more than
/// the execution loop uses, so its cycles never fault on a new stack page.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

// MCL_ONFAULT: pages are locked as they are touched, not populated when mapped. Without
// it a long-running process (`pace supervise`) keeps every later mapping whole and
// resident: each new thread's 2 MiB stack (glibc caches up to 40 MiB of them), each
// episode's iceoryx2 segments, every arena's reserve (bench/SOAK.md measured it). The
// calling thread's stack is faulted in at once instead.
fn lock_memory() -> Result<(), RtFailure> {
    // SAFETY: mlockall takes flags only and has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE | libc::MCL_ONFAULT) };
    if rc == 0 {
        prefault_stack();
        Ok(())
    } else {
        Err(RtFailure::Mlockall {
            errno: std::io::Error::last_os_error().raw_os_error().unwrap_or(0),
        })
    }
}

/// Touches [`PREFAULT_STACK_BYTES`] of the calling thread's stack, one write per page.
#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    for i in (0..PREFAULT_STACK_BYTES).step_by(4096) {
        // SAFETY: `i` is inside `buf`; the volatile write keeps the touch from being
        // optimised away.
        unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&buf);
}

/// Ends the memory lock of [`apply`] (`munlockall`), for a process that outlives its
/// real-time phase: `pace supervise` between episodes, so that freed memory can go back
/// to the kernel (glibc's `MADV_DONTNEED` fails on locked pages). Returns whether the
/// call succeeded.
pub fn unlock_memory() -> bool {
    // SAFETY: munlockall takes no arguments and has no memory-safety preconditions.
    unsafe { libc::munlockall() == 0 }
}

/// Returns the free memory of every malloc arena to the kernel (glibc's
/// `malloc_trim(0)`); `false` when nothing was released or the C library has no such
/// call.
pub fn trim_heap() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // SAFETY: malloc_trim takes a size and only works on glibc's own heap state.
        unsafe { libc::malloc_trim(0) == 1 }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

fn one(
    policy: RtPolicy,
    what: &str,
    f: impl FnOnce() -> Result<(), RtFailure>,
) -> Result<RtItem, RtError> {
    match policy {
        RtPolicy::Off => Ok(RtItem::Skipped),
        RtPolicy::Warn => match f() {
            Ok(()) => Ok(RtItem::Applied),
            Err(e) => {
                tracing::warn!("real-time {what} not applied, continuing degraded: {e}");
                Ok(RtItem::Degraded(e))
            }
        },
        RtPolicy::Strict => f().map(|()| RtItem::Applied).map_err(RtError),
    }
}

/// Applies `cfg` to the calling thread (and `mlockall` to the process). Call it once, at
/// the start of the thread it is for.
pub fn apply(cfg: &RtConfig) -> Result<RtReport, RtError> {
    let pin = one(cfg.pin, "pinning", || pin(cfg.core))?;
    let fifo = one(cfg.fifo, "SCHED_FIFO", || fifo(cfg.fifo_priority))?;
    let mlockall = one(cfg.mlockall, "mlockall", lock_memory)?;
    Ok(RtReport {
        pin,
        fifo,
        mlockall,
    })
}

/// The calling thread's scheduling policy and priority (for reports and tests).
pub fn current_scheduling() -> (i32, i32) {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both out-pointers are valid for writes; pthread_self() is valid.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc != 0 {
        return (-1, -1);
    }
    (policy, param.sched_priority)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_pinned_elsewhere_does_not_share_the_callers_core() {
        if online_cores() < 2 {
            eprintln!("skipped: one core");
            return;
        }
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = child.id();
        let set_child = |cores: &[usize]| {
            // SAFETY: an all-zero cpu_set_t is a valid empty set.
            let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
            for &c in cores {
                // SAFETY: `c` is a core below CPU_SETSIZE and `set` is initialised.
                unsafe { libc::CPU_SET(c, &mut set) };
            }
            // SAFETY: `set` is a valid cpu_set_t of the size passed.
            let rc = unsafe {
                libc::sched_setaffinity(
                    pid as libc::pid_t,
                    core::mem::size_of::<libc::cpu_set_t>(),
                    &set,
                )
            };
            assert_eq!(rc, 0);
        };
        let from_core_0 = move || {
            std::thread::spawn(move || {
                assert!(core_affinity::set_for_current(core_affinity::CoreId {
                    id: 0
                }));
                may_share_core(pid)
            })
            .join()
            .unwrap()
        };
        set_child(&[1]);
        assert!(!from_core_0());
        set_child(&[0, 1]);
        assert!(from_core_0());
        // Unknown processes count as sharing.
        assert!(may_share_core(u32::MAX));
        child.kill().unwrap();
        child.wait().unwrap();
    }

    #[test]
    fn off_applies_nothing() {
        let r = apply(&RtConfig::default()).unwrap();
        assert_eq!(r.pin, RtItem::Skipped);
        assert_eq!(r.fifo, RtItem::Skipped);
        assert_eq!(r.mlockall, RtItem::Skipped);
        assert!(!r.degraded());
    }

    #[test]
    fn strict_refuses_an_impossible_core_and_warn_continues() {
        let cfg = RtConfig {
            core: 100_000,
            pin: RtPolicy::Strict,
            ..RtConfig::default()
        };
        assert_eq!(apply(&cfg), Err(RtError(RtFailure::Pin { core: 100_000 })));
        let cfg = RtConfig {
            pin: RtPolicy::Warn,
            ..cfg
        };
        let r = apply(&cfg).unwrap();
        assert_eq!(r.pin, RtItem::Degraded(RtFailure::Pin { core: 100_000 }));
        assert!(r.degraded());
    }

    #[test]
    fn strict_refuses_a_bad_priority() {
        let cfg = RtConfig {
            fifo_priority: 1000,
            fifo: RtPolicy::Strict,
            ..RtConfig::default()
        };
        assert_eq!(
            apply(&cfg),
            Err(RtError(RtFailure::BadPriority { priority: 1000 }))
        );
    }

    #[test]
    fn a_core_beyond_the_online_ones_is_refused_naming_how_many_exist() {
        let n = online_cores();
        assert!(n >= 1);
        assert_eq!(check_core(n - 1), Ok(()));
        let e = check_core(n).unwrap_err();
        assert_eq!(e, NoSuchCore { core: n, cores: n });
        assert!(e.to_string().contains(&format!("{n} online cores")), "{e}");
        assert!(check_core(usize::MAX).is_err());
    }

    #[test]
    fn a_thread_pins_to_the_last_core_from_outside_its_affinity_mask() {
        // As an isolated execution core: the thread starts confined to core 0 and pins
        // itself to the last core all the same; sched_getcpu then reports that core.
        let last = online_cores() - 1;
        std::thread::spawn(move || {
            assert!(core_affinity::set_for_current(core_affinity::CoreId {
                id: 0
            }));
            assert_eq!(current_cpu(), Some(0));
            let cfg = RtConfig {
                core: last,
                pin: RtPolicy::Strict,
                ..RtConfig::default()
            };
            assert_eq!(apply(&cfg).unwrap().pin, RtItem::Applied);
            assert_eq!(current_cpu(), Some(last));
        })
        .join()
        .unwrap();
    }

    fn status_kib(key: &str) -> u64 {
        std::fs::read_to_string("/proc/self/status")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|r| r.split_whitespace().next()?.parse().ok())
            .unwrap()
    }

    #[test]
    fn the_memory_lock_populates_nothing_new_and_ends_on_unlock() {
        let cfg = RtConfig {
            mlockall: RtPolicy::Warn,
            ..RtConfig::default()
        };
        if apply(&cfg).unwrap().mlockall != RtItem::Applied {
            // Without CAP_IPC_LOCK or RLIMIT_MEMLOCK there is no lock to check.
            eprintln!("mlockall not permitted here; nothing to check");
            return;
        }
        assert!(status_kib("VmLck:") > 0);
        // A fresh 64 MiB mapping (glibc mmaps an allocation this large), untouched: with
        // MCL_ONFAULT it is locked as it is touched, not populated whole (without the flag
        // the RSS would grow by the whole 64 MiB).
        let before = status_kib("VmRSS:");
        let v: Vec<u8> = Vec::with_capacity(64 << 20);
        let grown = status_kib("VmRSS:").saturating_sub(before);
        drop(v);
        assert!(
            grown < 32 << 10,
            "RSS grew {grown} KiB for an untouched mapping"
        );
        assert!(unlock_memory());
        assert_eq!(status_kib("VmLck:"), 0);
    }

    #[test]
    fn pinning_to_core_zero_works_in_a_thread() {
        std::thread::spawn(|| {
            let cfg = RtConfig {
                core: 0,
                pin: RtPolicy::Strict,
                ..RtConfig::default()
            };
            assert_eq!(apply(&cfg).unwrap().pin, RtItem::Applied);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn fifo_under_warn_reports_what_happened() {
        // Root gets SCHED_FIFO; an unprivileged user gets a Degraded report, never an error.
        std::thread::spawn(|| {
            let cfg = RtConfig {
                fifo_priority: 10,
                fifo: RtPolicy::Warn,
                ..RtConfig::default()
            };
            let r = apply(&cfg).unwrap();
            match r.fifo {
                RtItem::Applied => assert_eq!(current_scheduling(), (libc::SCHED_FIFO, 10)),
                RtItem::Degraded(RtFailure::Fifo { .. }) => {}
                other => panic!("unexpected {other:?}"),
            }
        })
        .join()
        .unwrap();
    }

    #[test]
    fn policy_parses() {
        assert_eq!("Strict".parse::<RtPolicy>(), Ok(RtPolicy::Strict));
        assert!("sometimes".parse::<RtPolicy>().is_err());
    }
}

/// Facts about the machine that every timing figure must carry: kernel, preemption mode,
/// core count.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MachineFacts {
    /// `uname -r`.
    pub kernel: String,
    /// `uname -v` (build flags such as `PREEMPT_DYNAMIC`).
    pub kernel_version: String,
    /// The active preemption mode: `/sys/kernel/debug/sched/preempt` (the bracketed entry),
    /// else a `preempt=` on the kernel command line, else what `uname -v` says.
    pub preemption: String,
    /// Online cores.
    pub cores: usize,
}

impl MachineFacts {
    /// Reads the facts of this machine (never fails; unknowns are `"unknown"`).
    pub fn read() -> Self {
        let read = |p: &str| std::fs::read_to_string(p).ok().map(|s| s.trim().to_owned());
        let kernel = read("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into());
        let kernel_version = read("/proc/sys/kernel/version").unwrap_or_else(|| "unknown".into());
        let from_debugfs = read("/sys/kernel/debug/sched/preempt").and_then(|s| {
            let open = s.find('(')?;
            let close = s[open..].find(')')? + open;
            Some(format!("{} (debugfs)", &s[open + 1..close]))
        });
        let from_cmdline = || {
            read("/proc/cmdline").and_then(|c| {
                c.split_whitespace()
                    .find_map(|w| w.strip_prefix("preempt=").map(|m| format!("{m} (cmdline)")))
            })
        };
        let from_uname = || {
            ["PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT"]
                .iter()
                .find(|k| kernel_version.contains(*k))
                .map(|k| format!("{k} (uname; active mode unknown)"))
                .unwrap_or_else(|| "none (uname)".into())
        };
        // The build-time default from the kernel config (`zcat /proc/config.gz`).
        let from_config = || {
            let out = std::process::Command::new("zcat")
                .arg("/proc/config.gz")
                .output()
                .ok()?;
            let cfg = String::from_utf8_lossy(&out.stdout);
            let default = [
                ("CONFIG_PREEMPT_NONE=y", "none"),
                ("CONFIG_PREEMPT_VOLUNTARY=y", "voluntary"),
                ("CONFIG_PREEMPT_LAZY=y", "lazy"),
                ("CONFIG_PREEMPT=y", "full"),
                ("CONFIG_PREEMPT_RT=y", "rt"),
            ]
            .iter()
            .find(|(k, _)| cfg.lines().any(|l| l == *k))
            .map(|(_, v)| *v)?;
            let dynamic = cfg.lines().any(|l| l == "CONFIG_PREEMPT_DYNAMIC=y");
            Some(format!(
                "{default} (kernel config default{})",
                if dynamic { ", PREEMPT_DYNAMIC" } else { "" }
            ))
        };
        let preemption = from_debugfs
            .or_else(from_cmdline)
            .or_else(from_config)
            .unwrap_or_else(from_uname);
        let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
        MachineFacts {
            kernel,
            kernel_version,
            preemption,
            cores,
        }
    }
}

impl fmt::Display for MachineFacts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "kernel {} | {} | preemption {} | {} cores",
            self.kernel, self.kernel_version, self.preemption, self.cores
        )
    }
}

/// Asks the kernel's PM QoS to keep CPU wake-up latency at most `us` microseconds (0: no
/// deep idle states) for as long as the returned file stays open — what `cyclictest` does
/// by default. `None` if `/dev/cpu_dma_latency` cannot be opened (no privilege, no file).
pub fn hold_cpu_dma_latency(us: i32) -> Option<std::fs::File> {
    use std::io::Write as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .ok()?;
    f.write_all(&us.to_ne_bytes()).ok()?;
    Some(f)
}
