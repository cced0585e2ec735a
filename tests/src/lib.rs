//! Cross-crate integration, fault-injection and end-to-end tests live in `tests/tests/`.
//! This library holds what several of them share.

use std::process::ExitCode;

/// The number an [`ExitCode`] stands for (it has no stable accessor; it compares equal to
/// the `u8` it was made from). A code that is none of them counts as 1 (failure).
pub fn exit_code_number(code: ExitCode) -> i32 {
    (0..=255u8)
        .find(|n| ExitCode::from(*n) == code)
        .map_or(1, i32::from)
}

/// The entry point of a child process that runs the `pace` command line exactly as the
/// binary does: the arguments come from the environment variable `var`, separated by
/// `\x1f`. Exits with the command's own exit code. Returns (doing nothing) when `var` is
/// not set, so the test that calls it is a no-op in a normal run.
pub fn run_pace_child(var: &str) {
    let Ok(args) = std::env::var(var) else {
        return;
    };
    use clap::Parser as _;
    let argv = std::iter::once("pace".to_owned()).chain(args.split('\x1f').map(str::to_owned));
    let code = pace_executive::cli::run(pace_executive::cli::Cli::parse_from(argv));
    std::process::exit(exit_code_number(code));
}

/// The records of the JSONL trace at `path`, which is removed afterwards. Panics with the
/// line number and the parse error on a line that is not JSON.
pub fn take_trace(path: &std::path::Path) -> Vec<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("trace {}: {e}", path.display()));
    let _ = std::fs::remove_file(path);
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}:{}: {e}: {l}", path.display(), i + 1))
        })
        .collect()
}

/// A child process that is SIGKILLed and reaped when dropped, so that a failing test
/// leaves nothing running.
#[derive(Debug)]
pub struct Proc(pub std::process::Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// SIGKILL, and reap it.
    pub fn kill(&mut self) {
        self.0.kill().expect("SIGKILL the child");
        let _ = self.0.wait();
    }

    /// Sends `sig` (the child is still ours: not yet reaped).
    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid, not yet waited for; no memory involved.
        let rc = unsafe { libc::kill(self.0.id() as i32, sig) };
        assert_eq!(rc, 0, "kill({}, {sig})", self.0.id());
    }
}
