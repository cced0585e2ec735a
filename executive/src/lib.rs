//! The PACE executive: the Interleaved Think-Act loop (threads on iceoryx2 services,
//! Dynamic Budget Allocator, watchdog, speculation check, traces) and the `pace`
//! command-line tool.
//!
//! Modules: [`events`] (the typed events the threads speak) and [`wire`] (their wire
//! codes), [`budget`] (the Dynamic Budget Allocator), [`config`] (methods as
//! configurations, see `METHODS.md`), [`prompt`] (prompt builder and answer parsing),
//! [`oracle`] (the simulator as the synthetic server's oracle), [`episode`] (episodes as a
//! library: the options of `pace run`), [`run`] (the execution, reasoning and watchdog
//! cores, their real-time threads on iceoryx2 and the virtual-time scheduler; trace schema
//! in `TRACE.md`), [`gantt`] (SVG chart) and [`cli`] (the `pace` command line). The map of
//! how they fit is `DESIGN.md`.
//!
//! One episode against the in-process synthetic reasoning server, 200x faster than
//! nominal time:
//!
//! ```
//! use std::sync::Arc;
//! use pace_executive::episode::synthetic_server;
//! use pace_executive::config::MethodConfig;
//! use pace_executive::run::{RunSpec, run_episode};
//!
//! let problem = pace_sim::Problem::load_instance("synchronous/0_cheese_sandwich", Some(42))?;
//! let scale = 0.005;
//! let (_server, server) = synthetic_server(&problem, 42, 150.0, scale)?;
//! let mut spec = RunSpec::new(Arc::new(problem), MethodConfig::preset("pace").unwrap(), server);
//! spec.time_scale = scale;
//! let s = run_episode(&spec)?;
//! assert!(s.steps > 0);
//! println!("{} after {} steps; {:.0}% of the thinking hidden", s.end, s.steps, 100.0 * s.hiding_rate);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod wire;

pub mod budget;
pub mod cli;
pub mod config;
pub mod episode;
pub mod eval;
pub mod events;
pub mod gantt;
pub mod oracle;
pub mod prompt;
pub mod run;
pub mod soak;
pub mod supervise;
