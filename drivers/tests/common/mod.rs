//! Shared helpers of the drivers integration tests: the external actuator process harness.
#![allow(dead_code, unused_imports)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

pub use pace_drivers::conformance::{
    FAIL_STEP, SEED, TASK, TIME_SCALE, conformance, wait_done, world,
};

/// A prefix no other test (or run) uses.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "pace-test-{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A running `pace-actuator` process.
pub struct ActuatorProcess {
    pub child: Child,
    pub prefix: String,
}

impl ActuatorProcess {
    /// Starts the binary under `prefix` with extra arguments and waits for its ready line.
    pub fn start(prefix: &str, time_scale: f64, extra: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_pace-actuator"))
            .args(["--prefix", prefix, "--task", TASK, "--seed"])
            .arg(SEED.to_string())
            .arg("--time-scale")
            .arg(time_scale.to_string())
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn pace-actuator");
        let stdout = child.stdout.take().unwrap();
        let mut line = String::new();
        BufReader::new(stdout).read_line(&mut line).unwrap();
        assert!(line.starts_with("ready"), "unexpected first line {line:?}");
        ActuatorProcess {
            child,
            prefix: prefix.to_owned(),
        }
    }

    /// The conformance configuration (fails [`FAIL_STEP`]).
    pub fn start_conformance(prefix: &str) -> Self {
        Self::start(prefix, TIME_SCALE, &["--fail-step", &FAIL_STEP.to_string()])
    }

    /// SIGKILL: the process gets no chance to clean up.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ActuatorProcess {
    fn drop(&mut self) {
        self.kill();
    }
}
