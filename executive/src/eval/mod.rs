//! `pace eval`: the paper's experiments over many episodes, their statistics, tables and
//! plots.
//!
//! - [`stats`]: Wilson intervals, exact McNemar, Wilcoxon signed-rank, the budget-sweep
//!   curve fit.
//! - [`plot`]: the Pareto plot (success vs pipeline time) as SVG and PNG.

pub mod bound;
pub mod calibrate;
pub mod paper;
pub mod plot;
pub mod report;
pub mod runner;
pub mod stats;
pub mod store;
pub mod success_fit;
pub mod suite;
pub mod variant_fit;
