//! The PACE executive: the Interleaved Think-Act loop (threads, channels, Dynamic Budget
//! Allocator, watchdog, speculation check, traces) and the `pace` command-line tool.
//!
//! Modules: [`oracle`] (the simulator as the synthetic server's oracle), [`budget`] (the
//! Dynamic Budget Allocator), [`config`] (methods as configurations, see `METHODS.md`),
//! [`prompt`] (prompt builder and answer parsing), [`run`] (the loop behind `pace run`),
//! [`trace`] (JSONL trace, see `TRACE.md`), [`gantt`] (SVG chart) and [`cli`] (the `pace`
//! command line).

pub mod budget;
pub mod cli;
pub mod config;
pub mod gantt;
pub mod oracle;
pub mod prompt;
pub mod run;
pub mod trace;
