//! The `pace` command line. Each subcommand group lives in its own module so the crates
//! that own a feature can grow their commands independently.

use clap::{Parser, Subcommand};

pub mod actuator;
pub mod bridge;
pub mod eval;
pub mod monitor;
pub mod run;
pub mod sim;
pub mod soak;
pub mod supervise;

/// PACE: a real-time executive that lets a reasoning LLM plan a robot's next action while
/// the current action executes.
#[derive(Debug, Parser)]
#[command(name = "pace", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run one episode of the Interleaved Think-Act loop (defaults work out of the box:
    /// synthetic server and simulated actuator in-process).
    Run(run::RunArgs),
    /// Run the paper's experiments (suites of methods over the benchmark's instances):
    /// resumable episodes, tables with the paper's figures beside them, paired
    /// statistics, the sweep fit and the Pareto plot.
    Eval(eval::EvalCommand),
    /// The Robotouille world model: list, solve, trace and play instances.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Serve the iceoryx2 actuator protocol backed by the simulated actuator (an external
    /// robot process; the template for wrapping a real robot driver).
    Actuator(pace_drivers::serve::ActuatorArgs),
    /// One budgeted thought against an OpenAI-compatible server (vLLM, llama.cpp, SGLang,
    /// generic); `--json` prints the outcome as one JSON object.
    Think(bridge::ThinkArgs),
    /// Serve the synthetic reasoning model over HTTP, with the Robotouille planner as its
    /// oracle (`--oracle prompt-list`: the first listed valid action is "right").
    ServeSynthetic(bridge::ServeSyntheticArgs),
    /// Attach to a running episode's iceoryx2 services (by prefix) and print its grants,
    /// proposals, cuts, gap misses and steps.
    Monitor(monitor::MonitorArgs),
    /// Run the supervisor: take goals over iceoryx2 (`pace goal`), queue them, run one
    /// real-time episode at a time, publish results and status (`pace status`).
    Supervise(supervise::SuperviseArgs),
    /// Submit a goal to a running supervisor; with --wait, print its episode summary.
    Goal(supervise::GoalArgs),
    /// Print a running supervisor's status (state, goal and step, queue, counters).
    Status(supervise::StatusArgs),
    /// Soak a supervisor under stress-ng load: goals back to back in windows alternating
    /// with cyclictest at the execution thread's priority, interval and core; writes
    /// report.md, report.json and latency.svg/png.
    Soak(soak::SoakArgs),
}

/// Runs the parsed command; returns the process exit code.
pub fn run(cli: Cli) -> std::process::ExitCode {
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Sim(cmd) => sim::run(cmd),
        Command::Actuator(args) => actuator::run(args),
        Command::Think(args) => bridge::think(args),
        Command::ServeSynthetic(args) => bridge::serve_synthetic(args),
        Command::Monitor(args) => monitor::run(args),
        Command::Supervise(args) => supervise::supervise(args),
        Command::Goal(args) => supervise::goal(args),
        Command::Status(args) => supervise::status(args),
        Command::Soak(args) => soak::run(args),
    }
}
