//! Planners.
use crate::{Problem, State, Action, PlanError};
#[derive(Debug, Clone, Default)]
pub struct Limits;
#[derive(Debug, Clone)]
pub struct Plan { pub actions: Vec<Action> }
pub fn astar(_p: &Problem, _s: &State, _l: &Limits) -> Result<Plan, PlanError> { Err(PlanError::DepthLimit{limit:0}) }
