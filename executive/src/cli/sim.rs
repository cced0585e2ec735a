//! `pace sim ...`: the Robotouille world model from the command line.

use clap::Subcommand;

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// List the embedded tasks, their seeds and Robotouille's per-task optimal steps.
    List,
}

pub fn run(cmd: SimCommand) -> std::process::ExitCode {
    match cmd {
        SimCommand::List => {
            println!("(the world model is being built)");
            std::process::ExitCode::SUCCESS
        }
    }
}
