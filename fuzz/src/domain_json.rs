//! Target `domain_json`: `pace_sim::Domain::from_json` on arbitrary text.
//!
//! A domain that compiles is then used: a fixed Robotouille base task is loaded against
//! it (`Problem::from_env_json`) and, if that loads, the problem is exercised
//! ([`crate::exercise_problem`]).

use std::sync::Arc;

use pace_sim::{Domain, Problem};

use crate::Choices;

/// The base task loaded against a fuzzed domain.
pub const TASK_JSON: &str =
    include_str!("../../sim/data/robotouille/base/synchronous/0_cheese_sandwich.json");

/// The target.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(domain) = Domain::from_json("fuzz/domain.json", text) else {
        return;
    };
    let _ = domain.name();
    let _ = domain.object_types();
    let _ = domain.action_names().count();
    let Ok(problem) = Problem::from_env_json(Arc::new(domain), "fuzz/task.json", TASK_JSON) else {
        return;
    };
    let mut choices = Choices::new(data);
    crate::exercise_problem(&problem, &mut choices, 3);
}
