//! The PACE executive: the Interleaved Think-Act loop (threads, channels, Dynamic Budget
//! Allocator, watchdog, speculation check, traces) and the `pace` command-line tool.
//!
//! The loop itself is not built yet; today the crate hosts the `pace` CLI, whose
//! subcommand groups live in [`cli`].

pub mod cli;
