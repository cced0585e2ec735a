//! TEMPORARY compile shim (replaced by the plots branch).
#![allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointKind { Baseline, Pace }
#[derive(Debug, Clone)]
pub struct ParetoPoint { pub label: String, pub kind: PointKind, pub success: f64, pub ci_lo: f64, pub ci_hi: f64, pub pipeline_s: f64 }
pub fn write_pareto(_p: &[ParetoPoint], _t: &str, _svg: &std::path::Path, _png: &std::path::Path) -> Result<(), String> { Ok(()) }
