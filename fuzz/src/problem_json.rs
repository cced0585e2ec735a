//! Target `problem_json`: `pace_sim::Problem::from_env_json` with the embedded Robotouille
//! domain on arbitrary text (an environment JSON: a base task or a generated instance).
//!
//! A problem that loads is exercised ([`crate::exercise_problem`]): its initial state is
//! rendered, parsed back, encoded and decoded, and a few valid actions are stepped.

use pace_sim::{Problem, robotouille_domain};

use crate::Choices;

/// The target.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(problem) = Problem::from_env_json(robotouille_domain(), "fuzz/task.json", text) else {
        return;
    };
    let _ = problem.task();
    let _ = problem.seed();
    let mut choices = Choices::new(data);
    crate::exercise_problem(&problem, &mut choices, 6);
}
