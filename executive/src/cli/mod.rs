//! The `pace` command line. Each subcommand group lives in its own module so the crates
//! that own a feature can grow their commands independently.

use clap::{Parser, Subcommand};

pub mod sim;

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
    /// The Robotouille world model: list, solve, trace and play instances.
    #[command(subcommand)]
    Sim(sim::SimCommand),
}

/// Runs the parsed command; returns the process exit code.
pub fn run(cli: Cli) -> std::process::ExitCode {
    match cli.command {
        Command::Sim(cmd) => sim::run(cmd),
    }
}
