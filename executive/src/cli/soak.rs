//! `pace soak`: a supervisor fed goals under load, in windows alternating with
//! cyclictest; report, JSON and latency plot in `--out` (`executive/src/soak/`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Args;
use pace_drivers::peer::Load;

use crate::soak::{SoakError, SoakSpec};
use crate::supervise::config::EpisodeConfig;

/// Soak the supervisor under load against cyclictest in the same run.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Total length: `90s`, `3m`, `2h` or seconds (whole pairs of windows are run).
    #[arg(long, value_parser = parse_duration)]
    pub duration: Duration,
    /// Length of each window (episodes, then cyclictest, alternating), whole seconds.
    #[arg(long, value_parser = parse_duration, default_value = "30s")]
    pub window: Duration,
    /// stress-ng load: none, cpu, io, vm or mixed.
    #[arg(long, value_parser = parse_load, default_value = "none")]
    pub load: Load,
    /// Base URL of a real server (default: the synthetic server in the supervisor).
    #[arg(long)]
    pub server: Option<String>,
    /// Dialect of --server: vllm, llamacpp, sglang or openai.
    #[arg(long)]
    pub dialect: Option<String>,
    /// `model` field for --server.
    #[arg(long)]
    pub model: Option<String>,
    /// completions or chat.
    #[arg(long)]
    pub endpoint: Option<String>,
    /// Synthetic model profile: demo, paper, or a TOML profile file.
    #[arg(long)]
    pub profile: Option<String>,
    /// Method preset of the goals.
    #[arg(long, default_value = "pace")]
    pub method: String,
    /// Wall seconds per nominal second.
    #[arg(long, default_value_t = 0.05)]
    pub time_scale: f64,
    /// Real-time policy of the episodes' execution thread (cyclictest follows it).
    #[arg(long, default_value = "warn")]
    pub rt: String,
    /// Core of the episodes' execution thread and watchdog (cyclictest runs there too).
    #[arg(long)]
    pub exec_core: Option<usize>,
    /// Core of the episodes' reasoning thread.
    #[arg(long)]
    pub reason_core: Option<usize>,
    /// Synchronous tasks to cycle over (comma-separated names or indices; default all).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Seeds to cycle over (comma-separated; default the dataset's).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Output folder (report.md, report.json, latency.svg/png, the supervisor's files).
    #[arg(long)]
    pub out: PathBuf,
    /// Run the fault campaign: the reasoning server is a `pace serve-synthetic --admin`
    /// child of the soak, and in each episode window one fault is injected into it and
    /// cleared (SIGKILL and restart, HTTP 500, malformed SSE, a stall beyond the
    /// deadlines, HTTP 429, in turn), then SIGTERM to the supervisor at the end; the
    /// report judges each from the traces. The goals are the first task and seed only.
    #[arg(long)]
    pub faults: bool,
    /// The actuator of the episodes: `sim` (in-process) or `iceoryx2` (a `pace actuator`
    /// process the soak starts; with --faults it is also SIGKILLed and restarted).
    #[arg(long, default_value = "sim", value_parser = ["sim", "iceoryx2"])]
    pub actuator: String,
    /// The `pace` executable that runs `pace supervise` (default: this one).
    #[arg(long, hide = true)]
    pub pace_bin: Option<PathBuf>,
}

/// `90s`, `3m`, `2h`, `1500ms` or plain seconds.
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (num, unit) = match s.find(|c: char| c.is_ascii_alphabetic()) {
        Some(i) => s.split_at(i),
        None => (s, "s"),
    };
    let v: f64 = num
        .parse()
        .map_err(|_| format!("{s:?}: expected a number with s, m, h or ms"))?;
    let secs = match unit {
        "ms" => v / 1e3,
        "s" => v,
        "m" | "min" => v * 60.0,
        "h" => v * 3600.0,
        _ => return Err(format!("{s:?}: unknown unit {unit:?} (ms, s, m, h)")),
    };
    if !(secs.is_finite() && secs > 0.0 && secs < 1e9) {
        return Err(format!("{s:?}: must be positive"));
    }
    Ok(Duration::from_secs_f64(secs))
}

fn parse_load(s: &str) -> Result<Load, String> {
    Load::parse(s).ok_or_else(|| {
        let all: Vec<&str> = Load::ALL.iter().map(|l| l.name()).collect();
        format!("unknown load {s:?} (one of {})", all.join(", "))
    })
}

/// Runs `pace soak`.
pub fn run(a: SoakArgs) -> ExitCode {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let pace_bin = match a.pace_bin.clone().map_or_else(std::env::current_exe, Ok) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("pace soak: cannot find the pace executable: {e}");
            return ExitCode::FAILURE;
        }
    };
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        eprintln!("pace soak: --time-scale must be > 0");
        return ExitCode::FAILURE;
    }
    let spec = SoakSpec {
        duration: a.duration,
        window: a.window,
        load: a.load,
        episode: EpisodeConfig {
            method: Some(a.method),
            time_scale: Some(a.time_scale),
            server: a.server,
            dialect: a.dialect,
            model: a.model,
            endpoint: a.endpoint,
            profile: a.profile,
            rt: Some(a.rt),
            exec_core: a.exec_core,
            reason_core: a.reason_core,
            ..EpisodeConfig::default()
        },
        tasks: a.tasks,
        seeds: a.seeds,
        out: a.out,
        pace_bin,
        faults: a.faults,
        external_actuator: a.actuator == "iceoryx2",
    };
    match crate::soak::run(&spec) {
        Ok(r) => {
            eprintln!(
                "pace soak: {} goals, p99 ratio {}, p99.9 ratio {}, {} lost records; report {}",
                r.report.goals_done,
                r.report
                    .p99_ratio
                    .map_or("n/a".into(), |v| format!("{v:.2}")),
                r.report
                    .p999_ratio
                    .map_or("n/a".into(), |v| format!("{v:.2}")),
                r.report.lost_records,
                r.report_md.display()
            );
            if r.report.interrupted {
                eprintln!("pace soak: interrupted; the report covers what ran");
                ExitCode::from(crate::cli::run::EXIT_INTERRUPTED)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e @ SoakError::Peer(_)) => {
            eprintln!("pace soak: cannot measure the machine's peer: {e}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("pace soak: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_take_units() {
        assert_eq!(parse_duration("20s"), Ok(Duration::from_secs(20)));
        assert_eq!(parse_duration("3m"), Ok(Duration::from_secs(180)));
        assert_eq!(parse_duration("2h"), Ok(Duration::from_secs(7200)));
        assert_eq!(parse_duration("1500ms"), Ok(Duration::from_millis(1500)));
        assert_eq!(parse_duration("12"), Ok(Duration::from_secs(12)));
        assert!(parse_duration("3 weeks").is_err());
        assert!(parse_duration("-1s").is_err());
        assert!(parse_duration("s").is_err());
    }
}
