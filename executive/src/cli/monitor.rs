//! `pace monitor`: attach to a running episode's services (by prefix) from another
//! process and print what happens: grants, progress, proposals, cuts, gap misses, steps.

use crate::run::bus::Bus;
use crate::run::recorder::Recorder;
use clap::Args;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Attach to a running episode and print its events.
#[derive(Debug, Args)]
pub struct MonitorArgs {
    /// The run's service prefix (`pace run --prefix P`; `pace run` prints its prefix).
    #[arg(long)]
    pub prefix: String,
    /// Print one JSON object per event (the trace's schema, executive/TRACE.md).
    #[arg(long)]
    pub json: bool,
    /// Also print the thinking progress (throttled).
    #[arg(long)]
    pub progress: bool,
    /// Time scale of the run, for nominal seconds in the output.
    #[arg(long, default_value_t = 0.05)]
    pub time_scale: f64,
    /// Give up after this many seconds (0 = wait for the episode's end or Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    pub timeout: f64,
}

/// Runs `pace monitor`.
pub fn run(a: MonitorArgs) -> ExitCode {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    if !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        eprintln!("pace monitor: --time-scale must be > 0");
        return ExitCode::FAILURE;
    }
    let name = format!("pace-monitor-{}", std::process::id());
    let bus = match Bus::open(&a.prefix, &name) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("pace monitor: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut rec = match Recorder::new(
        &bus,
        pace_drivers::time::MonoTime::ZERO,
        a.time_scale,
        a.progress,
    ) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("pace monitor: {e}");
            return ExitCode::FAILURE;
        }
    };
    // The readiness signal: from here on every message published under the prefix is seen.
    eprintln!("pace monitor: subscribed to {}", a.prefix);
    let started = Instant::now();
    let mut ended = false;
    loop {
        rec.poll(&mut |r| {
            if a.json {
                println!("{}", r.value);
            } else if let Some(l) = &r.line {
                println!("{l}");
            } else if r.value["kind"] != "progress" || a.progress {
                println!("{}", human(&r.value));
            }
            ended |= r.end;
        });
        if ended {
            return ExitCode::SUCCESS;
        }
        if a.timeout > 0.0 && started.elapsed().as_secs_f64() > a.timeout {
            eprintln!("pace monitor: no episode end within {} s", a.timeout);
            return ExitCode::from(3);
        }
        if bus.node().wait(Duration::from_millis(5)).is_err() {
            return ExitCode::from(crate::cli::run::EXIT_INTERRUPTED);
        }
    }
}

/// A short line for a record: its kind, then its fields.
fn human(v: &serde_json::Value) -> String {
    let mut s = String::new();
    if let Some(o) = v.as_object() {
        s.push_str(o.get("kind").and_then(|k| k.as_str()).unwrap_or("?"));
        for (k, x) in o {
            if k == "kind" || x.is_null() {
                continue;
            }
            s.push_str(&format!("  {k}={x}"));
        }
    }
    s
}
