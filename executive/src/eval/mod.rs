//! `pace eval`: the paper's experiments over many episodes, their statistics, tables and
//! plots.
//!
//! - [`stats`]: Wilson intervals, exact McNemar, Wilcoxon signed-rank, the budget-sweep
//!   curve fit.
//! - [`plot`]: the Pareto plot (success vs pipeline time) as SVG and PNG.

pub mod plot;
pub mod stats;
pub mod paper;
pub mod store;
pub mod runner;
pub mod suite;
pub mod report;
pub mod calibrate;
