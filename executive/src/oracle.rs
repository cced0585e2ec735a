//! [`RobotouilleOracle`]: the synthetic reasoning server's oracle backed by the simulator.
//!
//! The oracle reads the observation block out of a prompt (the text after the last line
//! `Observation:` up to the blank line before `Valid Actions:`, as the executive's prompt
//! builder writes it; a prompt that is a bare `observation_text` also works), parses it
//! back into a state with [`Problem::parse_observation`], asks one long-lived
//! [`FastPlanner`] (behind a mutex, so plans found once are remembered) for the next
//! action and returns its text together with the valid action texts of that state. For a
//! plan request it follows the same planner from that state to the goal, predicting each
//! state on the way, and returns every action with the valid actions of the state it is
//! taken in ([`Oracle::plan`]).

use pace_llm_bridge::{Oracle, OracleError, OracleReply, PlanStep};
use pace_sim::Problem;
use pace_sim::plan::FastPlanner;
use parking_lot::Mutex;

/// The marker line that opens the observation block in an executive prompt.
pub const OBSERVATION_MARKER: &str = "Observation:";

/// The longest plan the oracle gives (the planner is not guaranteed to reach the goal;
/// the longest Robotouille step limit is 96).
pub const MAX_PLAN_STEPS: usize = 256;

/// The simulator's planner as the synthetic server's oracle.
#[derive(Debug)]
pub struct RobotouilleOracle {
    problem: &'static Problem,
    planner: Mutex<FastPlanner<'static>>,
}

impl RobotouilleOracle {
    /// An oracle for `problem`. The problem is moved to the heap and kept for the rest of
    /// the process (the planner borrows it; one small allocation per oracle).
    pub fn new(problem: Problem) -> Self {
        let problem: &'static Problem = Box::leak(Box::new(problem));
        Self {
            problem,
            planner: Mutex::new(FastPlanner::new(problem)),
        }
    }

    /// Loads `task` (e.g. `synchronous/0_cheese_sandwich`) with `seed`.
    pub fn load(task: &str, seed: u64) -> Result<Self, String> {
        Problem::load_instance(task, Some(seed))
            .map(Self::new)
            .map_err(|e| format!("cannot load {task} seed {seed}: {e}"))
    }

    /// The problem the oracle plans on.
    pub fn problem(&self) -> &Problem {
        self.problem
    }
}

/// The observation block of a prompt: after the last `Observation:` line (or the whole
/// prompt when there is none), up to `\n\nValid Actions:` or the end.
pub fn observation_block(prompt: &str) -> &str {
    let start = prompt
        .match_indices(OBSERVATION_MARKER)
        .filter(|(i, _)| *i == 0 || prompt.as_bytes()[i - 1] == b'\n')
        .filter(|(i, _)| {
            let rest = &prompt[i + OBSERVATION_MARKER.len()..];
            rest.starts_with('\n') || rest.starts_with("\r\n")
        })
        .last()
        .map(|(i, _)| i + OBSERVATION_MARKER.len())
        .unwrap_or(0);
    let body = prompt[start..].trim_start_matches(['\r', '\n']);
    match body.find("\n\nValid Actions:") {
        Some(i) => &body[..i],
        None => body,
    }
}

impl Oracle for RobotouilleOracle {
    fn consult(&self, prompt: &str) -> Result<OracleReply, OracleError> {
        let p = self.problem;
        let state = p
            .parse_observation(observation_block(prompt))
            .map_err(|e| OracleError(format!("cannot parse the observation: {e}")))?;
        let valid_actions = p.valid_action_texts(&state);
        let next = self
            .planner
            .lock()
            .next_action(&state)
            .map_err(|e| OracleError(format!("planner: {e}")))?;
        let best_action = match next {
            Some(a) => p.action_text(&a),
            // At the goal any valid action is as good as another.
            None => valid_actions
                .first()
                .cloned()
                .ok_or_else(|| OracleError("no valid action".into()))?,
        };
        Ok(OracleReply {
            best_action,
            valid_actions,
        })
    }

    fn plan(&self, prompt: &str) -> Result<Vec<PlanStep>, OracleError> {
        let p = self.problem;
        let mut state = p
            .parse_observation(observation_block(prompt))
            .map_err(|e| OracleError(format!("cannot parse the observation: {e}")))?;
        let mut planner = self.planner.lock();
        let mut steps = Vec::new();
        while steps.len() < MAX_PLAN_STEPS {
            let Some(a) = planner
                .next_action(&state)
                .map_err(|e| OracleError(format!("planner: {e}")))?
            else {
                break;
            };
            steps.push(PlanStep {
                action: p.action_text(&a),
                valid_actions: p.valid_action_texts(&state),
            });
            p.step(&mut state, &a)
                .map_err(|e| OracleError(format!("planner step: {e}")))?;
        }
        Ok(steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_the_planner_to_the_goal() {
        let oracle = RobotouilleOracle::load("synchronous/0_cheese_sandwich", 42).unwrap();
        let p = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
        let mut s = p.initial_state();
        let mut steps = 0;
        while !p.is_goal(&s) {
            let prompt = format!(
                "Task: make it.\n\nObservation:\n{}\n\nAnswer with `Action: ...`.",
                p.observation_text(&s)
            );
            let reply = oracle.consult(&prompt).unwrap();
            assert_eq!(reply.valid_actions, p.valid_action_texts(&s));
            assert!(reply.valid_actions.contains(&reply.best_action));
            let a = p.parse_action(&s, &reply.best_action).unwrap();
            p.step(&mut s, &a).unwrap();
            steps += 1;
            assert!(steps < 40, "planner does not converge");
        }
        assert_eq!(steps, 7, "this instance's optimum");
    }

    #[test]
    fn the_plan_is_the_planner_s_path_to_the_goal_with_the_valid_actions_on_it() {
        let oracle = RobotouilleOracle::load("synchronous/3_burger", 84).unwrap();
        let p = oracle.problem();
        let s0 = p.initial_state();
        let prompt = format!("Observation:\n{}\n\nValid Actions:\n", p.state_text(&s0));
        let plan = oracle.plan(&prompt).unwrap();
        let fast = pace_sim::plan::fast_plan(p, &s0, &Default::default()).unwrap();
        assert_eq!(plan.len(), fast.actions.len());
        let mut s = s0;
        for (step, a) in plan.iter().zip(&fast.actions) {
            assert_eq!(step.action, p.action_text(a));
            assert_eq!(step.valid_actions, p.valid_action_texts(&s));
            assert!(step.valid_actions.contains(&step.action));
            p.step(&mut s, a).unwrap();
        }
        assert!(p.is_goal(&s));
        // At the goal the plan is empty.
        let done = format!("Observation:\n{}\n\nValid Actions:\n", p.state_text(&s));
        assert!(oracle.plan(&done).unwrap().is_empty());
        assert!(oracle.plan("Observation:\nGarbage line\n").is_err());
    }

    #[test]
    fn bare_observation_and_errors() {
        let oracle = RobotouilleOracle::load("synchronous/0_cheese_sandwich", 42).unwrap();
        let p = oracle.problem();
        let obs = p.observation_text(&p.initial_state());
        let r = oracle.consult(&obs).unwrap();
        assert!(r.valid_actions.contains(&r.best_action));
        assert!(oracle.consult("Observation:\nGarbage line\n").is_err());
        assert_eq!(
            observation_block("x\nObservation:\nA\nB\n\nValid Actions:\nq"),
            "A\nB"
        );
    }
}
