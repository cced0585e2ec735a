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
