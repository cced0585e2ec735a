//! `pace actuator`: run the external actuator process. It serves the iceoryx2 actuator
//! protocol (`drivers/PROTOCOL.md`) under `--prefix`, backed by the simulated actuator over
//! a Robotouille instance. It is the template for wrapping a real robot driver: see
//! `pace_drivers::serve`.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use pace_drivers::serve::{ActuatorArgs, run_actuator};

/// Runs `pace actuator` until SIGINT / SIGTERM.
pub fn run(args: ActuatorArgs) -> ExitCode {
    pace_drivers::ipc::quiet_iceoryx2_logs();
    match run_actuator(&args, &AtomicBool::new(false)) {
        Ok(stats) => {
            eprintln!(
                "pace actuator: stopped after {} commands, {} state messages",
                stats.commands, stats.published
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("pace actuator: {e}");
            ExitCode::FAILURE
        }
    }
}
