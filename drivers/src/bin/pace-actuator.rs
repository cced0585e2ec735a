//! `pace-actuator`: the external actuator process (the same as `pace actuator`), built with
//! this crate so its conformance tests can start it. See `drivers/PROTOCOL.md`.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use pace_drivers::serve::{ActuatorArgs, run_actuator};

/// Serves the iceoryx2 actuator protocol backed by the simulated actuator.
#[derive(Debug, Parser)]
#[command(name = "pace-actuator", version, about)]
struct Cli {
    #[command(flatten)]
    args: ActuatorArgs,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PACE_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    // iceoryx2 warns on stderr that it found no config file; keep it quiet unless asked.
    pace_drivers::ipc::quiet_iceoryx2_logs();
    let cli = Cli::parse();
    match run_actuator(&cli.args, &AtomicBool::new(false)) {
        Ok(stats) => {
            eprintln!(
                "pace-actuator: stopped after {} commands, {} state messages",
                stats.commands, stats.published
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("pace-actuator: {e}");
            ExitCode::FAILURE
        }
    }
}
