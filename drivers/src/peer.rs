//! The machine's own limit, measured beside the executive: `cyclictest` run the way the
//! execution thread runs, the `stress-ng` load both run under, and the machine figures a
//! soak reports with them (hypervisor steal time, resident memory).
//!
//! Timing figures of the executive mean little alone on a VM whose idle p99 wake-up
//! latency is tens of microseconds and whose loaded p99 is milliseconds; they are ratios
//! against this peer, measured under the same load in the same run. cyclictest's
//! histogram is read into the drivers' own [`LatencyHistogram`], so both sides are pooled
//! and reported with one bucket convention.

use crate::histogram::LatencyHistogram;
use crate::time::Nanos;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Longest latency cyclictest's histogram keeps (`-h`), in microseconds; later samples
/// count as overflows and are pooled at the reported maximum.
pub const CYCLICTEST_HISTOGRAM_US: u64 = 100_000;

/// How to run cyclictest: as the execution thread runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CyclictestSpec {
    /// `SCHED_FIFO` priority (`-p`, with `-m`); `None`: the default policy, as an
    /// execution thread without real-time rights.
    pub priority: Option<u8>,
    /// Core to pin to (`-a`).
    pub core: Option<usize>,
    /// Wake-up interval (`-i`).
    pub interval: Duration,
    /// How long (`-D`, whole seconds, at least 1).
    pub duration: Duration,
}

impl CyclictestSpec {
    /// The arguments, in the order they are passed.
    pub fn args(&self) -> Vec<String> {
        let mut a = Vec::new();
        match self.priority {
            Some(p) => a.extend(["-m".to_string(), "-p".into(), p.to_string()]),
            None => a.push("--policy=other".into()),
        }
        if let Some(c) = self.core {
            a.extend(["-a".to_string(), c.to_string()]);
        }
        a.extend([
            "-i".to_string(),
            self.interval.as_micros().max(1).to_string(),
            "-t".into(),
            "1".into(),
            "-D".into(),
            self.duration.as_secs().max(1).to_string(),
            "--laptop".into(),
            "-q".into(),
            "-h".into(),
            CYCLICTEST_HISTOGRAM_US.to_string(),
        ]);
        a
    }

    /// The command line, for reports.
    pub fn command_line(&self) -> String {
        format!("cyclictest {}", self.args().join(" "))
    }
}

/// Why the peer could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum PeerError {
    /// The tool is not installed and could not be installed.
    #[error("{tool} is not installed ({how})")]
    Missing {
        /// `cyclictest` or `stress-ng`.
        tool: &'static str,
        /// What was tried.
        how: String,
    },
    /// The tool could not be started.
    #[error("{tool}: {source}")]
    Spawn {
        /// The tool.
        tool: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// The tool ran and failed.
    #[error("{tool} failed ({status}): {stderr}")]
    Failed {
        /// The tool.
        tool: &'static str,
        /// Its exit status.
        status: String,
        /// Its standard error, trimmed.
        stderr: String,
    },
    /// cyclictest's output is not the histogram format asked for.
    #[error("cyclictest output, line {line}: {what}")]
    Parse {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        what: String,
    },
}

/// One cyclictest run: its pooled wake-up latencies and how it ran.
#[derive(Debug, Clone)]
pub struct CyclictestRun {
    /// The command line.
    pub command: String,
    /// Every sample, pooled (overflows at the reported maximum).
    pub histogram: LatencyHistogram,
    /// Samples beyond cyclictest's histogram ([`CYCLICTEST_HISTOGRAM_US`]).
    pub overflows: u64,
}

/// Runs cyclictest as `spec` says and pools its histogram.
pub fn run_cyclictest(spec: &CyclictestSpec) -> Result<CyclictestRun, PeerError> {
    spawn_cyclictest(spec)?.wait()
}

/// A cyclictest running in the background ([`spawn_cyclictest`]). Its output is read by
/// two threads as it comes (the `-h` histogram is over a megabyte: a pipe left unread
/// would stall it). Dropping it kills the process.
#[derive(Debug)]
pub struct CyclictestChild {
    child: Child,
    command: String,
    stdout: Option<std::thread::JoinHandle<String>>,
    stderr: Option<std::thread::JoinHandle<String>>,
}

fn drain(mut r: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = r.read_to_end(&mut buf);
        String::from_utf8_lossy(&buf).into_owned()
    })
}

/// Starts cyclictest as `spec` says (installing rt-tests when missing) without waiting.
pub fn spawn_cyclictest(spec: &CyclictestSpec) -> Result<CyclictestChild, PeerError> {
    ensure_tool("cyclictest", "rt-tests")?;
    let mut child = Command::new("cyclictest")
        .args(spec.args())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|source| PeerError::Spawn {
            tool: "cyclictest",
            source,
        })?;
    let stdout = child.stdout.take().map(drain);
    let stderr = child.stderr.take().map(drain);
    Ok(CyclictestChild {
        child,
        command: spec.command_line(),
        stdout,
        stderr,
    })
}

impl CyclictestChild {
    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has exited.
    pub fn finished(&mut self) -> bool {
        !matches!(self.child.try_wait(), Ok(None))
    }

    /// Ends it early with SIGINT: cyclictest then prints the histogram of what it
    /// measured and exits normally.
    pub fn interrupt(&self) {
        // SAFETY: kill(2) on our own child's pid, not yet reaped; no memory touched.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGINT);
        }
    }

    /// Waits for it to exit and pools its histogram.
    pub fn wait(mut self) -> Result<CyclictestRun, PeerError> {
        let status = self.child.wait().map_err(|source| PeerError::Spawn {
            tool: "cyclictest",
            source,
        })?;
        let join = |h: Option<std::thread::JoinHandle<String>>| {
            h.and_then(|h| h.join().ok()).unwrap_or_default()
        };
        let stdout = join(self.stdout.take());
        let stderr = join(self.stderr.take());
        if !status.success() {
            return Err(PeerError::Failed {
                tool: "cyclictest",
                status: status.to_string(),
                stderr: stderr.trim().to_string(),
            });
        }
        let (histogram, overflows) = parse_cyclictest_histogram(&stdout)?;
        Ok(CyclictestRun {
            command: std::mem::take(&mut self.command),
            histogram,
            overflows,
        })
    }
}

impl Drop for CyclictestChild {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Reads cyclictest's `-h` output (one thread): `<us> <count>` rows, then `# Min
/// Latencies`, `# Max Latencies` and `# Histogram Overflows` lines. A sample in bucket
/// k (k to k+1 us) is pooled at k us + 500 ns; overflows at the reported maximum. The
/// reported minimum and maximum become the histogram's exact extremes. Returns the
/// histogram and the number of overflows.
pub fn parse_cyclictest_histogram(text: &str) -> Result<(LatencyHistogram, u64), PeerError> {
    let mut h = LatencyHistogram::new();
    let (mut max_us, mut min_us, mut overflow) = (None::<u64>, None::<u64>, 0u64);
    let mut rows = 0usize;
    let first = |rest: &str, line: usize| -> Result<u64, PeerError> {
        rest.split_whitespace()
            .next()
            .and_then(|x| x.parse::<u64>().ok())
            .ok_or_else(|| PeerError::Parse {
                line,
                what: format!("expected a number after the label, got {:?}", rest.trim()),
            })
    };
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        let n = i + 1;
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = Some(first(rest, n)?);
        } else if let Some(rest) = line.strip_prefix("# Min Latencies:") {
            min_us = Some(first(rest, n)?);
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            overflow = first(rest, n)?;
        } else if line.is_empty() || line.starts_with('#') {
            continue;
        } else {
            let mut it = line.split_whitespace();
            let (Some(k), Some(c)) = (it.next(), it.next()) else {
                return Err(PeerError::Parse {
                    line: n,
                    what: format!("expected `<us> <count>`, got {line:?}"),
                });
            };
            let (Ok(k), Ok(c)) = (k.parse::<u64>(), c.parse::<u64>()) else {
                return Err(PeerError::Parse {
                    line: n,
                    what: format!("expected two integers, got {line:?}"),
                });
            };
            rows += 1;
            if c > 0 {
                // Within the bucket, not at its edge: the drivers' histogram then puts
                // it in the same 1 us bucket.
                h.record_many(Nanos(k * 1_000 + 500), c);
            }
        }
    }
    let Some(max_us) = max_us else {
        return Err(PeerError::Parse {
            line: text.lines().count(),
            what: "no `# Max Latencies` line (was cyclictest run with -h and -q?)".into(),
        });
    };
    if rows == 0 {
        return Err(PeerError::Parse {
            line: 1,
            what: "no histogram rows".into(),
        });
    }
    if overflow > 0 {
        h.record_many(Nanos(max_us * 1_000), overflow);
    }
    // cyclictest's own extremes are exact (to the microsecond); the pooled samples sit
    // mid-bucket.
    let min_ns = min_us.map_or(h.min(), |m| Nanos(m * 1_000));
    h.set_extremes(min_ns, Nanos(max_us * 1_000));
    Ok((h, overflow))
}

/// The load a soak runs under, as `stress-ng` stressors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Load {
    /// No load generator.
    None,
    /// One CPU hog.
    Cpu,
    /// One I/O (sync) worker.
    Io,
    /// One memory worker.
    Vm,
    /// One of each: the issue's `stress-ng --cpu 1 --io 1 --vm 1`.
    Mixed,
}

impl Load {
    /// Every load, for help texts.
    pub const ALL: [Load; 5] = [Load::None, Load::Cpu, Load::Io, Load::Vm, Load::Mixed];

    /// `none`, `cpu`, `io`, `vm` or `mixed`.
    pub fn name(self) -> &'static str {
        match self {
            Load::None => "none",
            Load::Cpu => "cpu",
            Load::Io => "io",
            Load::Vm => "vm",
            Load::Mixed => "mixed",
        }
    }

    /// Parses a load name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.name() == name)
    }

    /// stress-ng's arguments (empty for `none`).
    pub fn stress_args(self) -> Vec<&'static str> {
        let vm = ["--vm", "1", "--vm-bytes", "128M"];
        match self {
            Load::None => vec![],
            Load::Cpu => vec!["--cpu", "1"],
            Load::Io => vec!["--io", "1"],
            Load::Vm => vm.to_vec(),
            Load::Mixed => [&["--cpu", "1", "--io", "1"][..], &vm[..]].concat(),
        }
    }
}

/// A running load generator; stopped (and reaped) when dropped.
#[derive(Debug)]
pub struct LoadGenerator {
    child: Option<Child>,
    load: Load,
}

impl LoadGenerator {
    /// Starts stress-ng with `load` (nothing for [`Load::None`]), installing it with apt
    /// when missing.
    pub fn start(load: Load) -> Result<Self, PeerError> {
        if load == Load::None {
            return Ok(Self { child: None, load });
        }
        ensure_tool("stress-ng", "stress-ng")?;
        let child = Command::new("stress-ng")
            .args(load.stress_args())
            .args(["--quiet"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|source| PeerError::Spawn {
                tool: "stress-ng",
                source,
            })?;
        Ok(Self {
            child: Some(child),
            load,
        })
    }

    /// The load.
    pub fn load(&self) -> Load {
        self.load
    }

    /// The stress-ng process id (`None` for [`Load::None`]).
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// Whether the generator is still running (`true` for [`Load::None`]).
    pub fn is_running(&mut self) -> bool {
        match &mut self.child {
            None => true,
            Some(c) => matches!(c.try_wait(), Ok(None)),
        }
    }
}

impl Drop for LoadGenerator {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            // SIGTERM lets stress-ng stop its workers; kill() would orphan them.
            // SAFETY: kill(2) with a pid we spawned and have not reaped; no memory is
            // touched.
            unsafe {
                libc::kill(c.id() as libc::pid_t, libc::SIGTERM);
            }
            for _ in 0..50 {
                if matches!(c.try_wait(), Ok(Some(_))) {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Makes sure `tool` is on the PATH: if it is not, installs the Debian `package` with
/// apt-get (as root, non-interactive); says clearly why when it cannot.
pub fn ensure_tool(tool: &'static str, package: &str) -> Result<(), PeerError> {
    if on_path(tool) {
        return Ok(());
    }
    // SAFETY: geteuid(2) has no preconditions and touches no memory.
    let root = unsafe { libc::geteuid() } == 0;
    if !root {
        return Err(PeerError::Missing {
            tool,
            how: format!("not root, so not installed: run `apt-get install -y {package}`"),
        });
    }
    let apt = |args: &[&str]| {
        Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
    };
    let mut status = apt(&["install", "-y", "-q", package]);
    // A fresh machine may have no package lists yet.
    if !matches!(status, Ok(s) if s.success()) {
        let _ = apt(&["update", "-q"]);
        status = apt(&["install", "-y", "-q", package]);
    }
    match status {
        Ok(s) if s.success() && on_path(tool) => Ok(()),
        Ok(s) => Err(PeerError::Missing {
            tool,
            how: format!("`apt-get install -y {package}` ended {s}"),
        }),
        Err(e) => Err(PeerError::Missing {
            tool,
            how: format!("apt-get could not run: {e}"),
        }),
    }
}

fn on_path(tool: &str) -> bool {
    std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|d| {
            let p = d.join(tool);
            p.is_file()
                && std::fs::metadata(&p).is_ok_and(|m| {
                    use std::os::unix::fs::PermissionsExt;
                    m.permissions().mode() & 0o111 != 0
                })
        })
    })
}

/// The machine's CPU time counters (`/proc/stat`, first line), in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CpuTimes {
    /// Every field summed.
    pub total: u64,
    /// Time the hypervisor ran something else while this VM wanted the CPU.
    pub steal: u64,
    /// Idle and I/O wait.
    pub idle: u64,
}

impl CpuTimes {
    /// Reads `/proc/stat`.
    pub fn read() -> std::io::Result<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat")?).ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "/proc/stat: no `cpu` line with at least 8 fields",
            )
        })
    }

    /// Parses the aggregate `cpu` line: user nice system idle iowait irq softirq steal ...
    pub fn parse(text: &str) -> Option<Self> {
        let line = text.lines().find(|l| l.starts_with("cpu "))?;
        let v: Vec<u64> = line
            .split_whitespace()
            .skip(1)
            .map(|x| x.parse().ok())
            .collect::<Option<_>>()?;
        if v.len() < 8 {
            return None;
        }
        // guest and guest_nice (fields 9, 10) are already inside user and nice.
        let total = v.iter().take(8).sum();
        Some(Self {
            total,
            steal: v[7],
            idle: v[3] + v[4],
        })
    }

    /// The share of CPU time stolen between `earlier` and `self` (0 when no time passed).
    pub fn steal_share_since(&self, earlier: &CpuTimes) -> f64 {
        let dt = self.total.saturating_sub(earlier.total);
        if dt == 0 {
            return 0.0;
        }
        self.steal.saturating_sub(earlier.steal) as f64 / dt as f64
    }
}

/// Resident set size of process `pid` in KiB (`VmRSS` in `/proc/<pid>/status`).
pub fn rss_kib(pid: u32) -> std::io::Result<u64> {
    rss_kib_from(&Path::new("/proc").join(pid.to_string()).join("status"))
}

fn rss_kib_from(path: &Path) -> std::io::Result<u64> {
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: no VmRSS line", path.display()),
            )
        })
}

/// Least-squares slope of `samples` (seconds, value), per minute; `None` with fewer than
/// two distinct times. Used for RSS growth after warm-up.
pub fn slope_per_minute(samples: &[(f64, f64)]) -> Option<f64> {
    let n = samples.len() as f64;
    if samples.len() < 2 {
        return None;
    }
    let mt = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let mv = samples.iter().map(|s| s.1).sum::<f64>() / n;
    let sxx: f64 = samples.iter().map(|s| (s.0 - mt).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = samples.iter().map(|s| (s.0 - mt) * (s.1 - mv)).sum();
    Some(60.0 * sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;

    // The shape of `cyclictest -q -h 100000 -t 1` output (rt-tests 2.40), trimmed.
    const SAMPLE: &str = "# Histogram\n000000 000000\n000001 000000\n000002 000007\n000003 000002\n000004 000000\n000150 000001\n# Total: 000000010\n# Min Latencies: 00002\n# Avg Latencies: 00017\n# Max Latencies: 00150\n# Histogram Overflows: 00000\n# Histogram Overflow at cycle number:\n# Thread 0:\n";

    #[test]
    fn a_cyclictest_histogram_is_pooled_with_its_extremes() {
        let (h, overflows) = parse_cyclictest_histogram(SAMPLE).unwrap();
        assert_eq!(overflows, 0);
        assert_eq!(h.count(), 10);
        assert_eq!(h.min(), Nanos(2_000));
        assert_eq!(h.max(), Nanos(150_000));
        // 7 of 10 in the 2 us bucket: the median's upper edge is 3 us.
        assert_eq!(h.percentile(0.5), Nanos(3_000));
        assert_eq!(h.percentile(0.9), Nanos(4_000));
        assert_eq!(h.percentile(1.0), Nanos(150_000));
    }

    #[test]
    fn overflows_are_pooled_at_the_maximum() {
        let text = SAMPLE
            .replace("# Max Latencies: 00150", "# Max Latencies: 250000")
            .replace(
                "# Histogram Overflows: 00000",
                "# Histogram Overflows: 00002",
            );
        let (h, overflows) = parse_cyclictest_histogram(&text).unwrap();
        assert_eq!(overflows, 2);
        assert_eq!(h.count(), 12);
        assert_eq!(h.max(), Nanos(250_000_000));
        assert_eq!(h.percentile(0.99), Nanos(250_000_000));
    }

    #[test]
    fn malformed_output_names_the_line() {
        let e = parse_cyclictest_histogram("# Histogram\n000002 seven\n# Max Latencies: 3\n")
            .unwrap_err();
        assert!(matches!(e, PeerError::Parse { line: 2, .. }), "{e}");
        let e = parse_cyclictest_histogram("000002 000007\n").unwrap_err();
        assert!(e.to_string().contains("Max Latencies"), "{e}");
        let e = parse_cyclictest_histogram("# Max Latencies: x\n").unwrap_err();
        assert!(matches!(e, PeerError::Parse { line: 1, .. }), "{e}");
    }

    #[test]
    fn the_arguments_follow_the_execution_thread() {
        let spec = CyclictestSpec {
            priority: Some(80),
            core: Some(0),
            interval: Duration::from_micros(500),
            duration: Duration::from_millis(2500),
        };
        assert_eq!(
            spec.command_line(),
            "cyclictest -m -p 80 -a 0 -i 500 -t 1 -D 2 --laptop -q -h 100000"
        );
        let plain = CyclictestSpec {
            priority: None,
            core: None,
            ..spec
        };
        assert!(
            plain
                .command_line()
                .starts_with("cyclictest --policy=other -i 500")
        );
    }

    #[test]
    fn loads_name_their_stressors() {
        assert_eq!(Load::parse("mixed"), Some(Load::Mixed));
        assert_eq!(Load::parse("gpu"), None);
        assert!(Load::None.stress_args().is_empty());
        let mixed = Load::Mixed.stress_args().join(" ");
        assert_eq!(mixed, "--cpu 1 --io 1 --vm 1 --vm-bytes 128M");
    }

    #[test]
    fn steal_is_a_share_of_the_ticks_between_two_reads() {
        let a = CpuTimes::parse("cpu  100 0 50 800 10 0 0 40 0 0\ncpu0 1 2 3\n").unwrap();
        let b = CpuTimes::parse("cpu  150 0 70 900 10 0 0 60 0 0\n").unwrap();
        assert_eq!(a.total, 1000);
        assert!((b.steal_share_since(&a) - 20.0 / 190.0).abs() < 1e-12);
        assert_eq!(a.steal_share_since(&a), 0.0);
        assert_eq!(CpuTimes::parse("cpu 1 2 3\n"), None);
        assert_eq!(CpuTimes::parse("intr 5\n"), None);
    }

    #[test]
    fn rss_is_read_from_the_status_file() {
        assert!(rss_kib(std::process::id()).unwrap() > 0);
        let dir = std::env::temp_dir().join(format!("pace-rss-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("status");
        std::fs::write(&f, "Name:\tx\nVmPeak:\t 10 kB\n").unwrap();
        let e = rss_kib_from(&f).unwrap_err();
        assert!(e.to_string().contains("VmRSS"), "{e}");
        std::fs::write(&f, "VmRSS:\t  2048 kB\n").unwrap();
        assert_eq!(rss_kib_from(&f).unwrap(), 2048);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_slope_is_per_minute() {
        let s: Vec<(f64, f64)> = (0..10)
            .map(|i| (i as f64 * 6.0, 100.0 + i as f64))
            .collect();
        assert!((slope_per_minute(&s).unwrap() - 10.0).abs() < 1e-9);
        assert_eq!(slope_per_minute(&[(1.0, 2.0)]), None);
        assert_eq!(slope_per_minute(&[(1.0, 2.0), (1.0, 3.0)]), None);
    }
}
