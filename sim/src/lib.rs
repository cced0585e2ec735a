//! `pace-sim`: a bit-exact re-implementation of the Robotouille kitchen world model
//! (portal-cornell/robotouille, backend semantics as its Python code behaves, quirks
//! included), with an optimal planner ([`plan::astar`]) and a fast one
//! ([`plan::FastPlanner`]: the kitchen [`recipe`] first, a bounded real-time search where
//! the recipe is stuck; milliseconds from any reachable state).
//!
//! No threads, clocks or I/O in the core: load a [`Problem`], take its initial [`State`],
//! list [`Problem::valid_actions`], [`Problem::step`] or [`Problem::predict`], test
//! [`Problem::is_goal`], render [`Problem::observation_text`] and parse it back.
//!
//! ```
//! use pace_sim::Problem;
//!
//! let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
//! let mut state = problem.initial_state();
//! let first = problem.valid_actions(&state)[0];
//! assert_eq!(problem.action_text(&first), "Move robot1 from table1 to board1");
//! problem.step(&mut state, &first).unwrap();
//!
//! let plan = pace_sim::plan::astar(&problem, &problem.initial_state(), &Default::default()).unwrap();
//! assert_eq!(plan.actions.len(), 7); // this instance's own optimum (the task config says 10)
//!
//! // The fast planner answers "what next?" from any state in about a millisecond.
//! let mut fast = pace_sim::plan::FastPlanner::new(&problem);
//! let mut state = problem.initial_state();
//! while let Some(action) = fast.next_action(&state).unwrap() {
//!     problem.step(&mut state, &action).unwrap();
//! }
//! assert!(problem.is_goal(&state));
//! ```

mod codec;
mod data;
mod domain;
mod error;
mod json;
mod kitchen;
pub mod plan;
mod problem;
pub mod recipe;
mod text;
mod trace;

pub use codec::{DecodeStateError, EncodeStateError};
pub use data::{TaskInfo, base_tasks, robotouille_domain, tasks, testing_seeds};
pub use domain::{
    ActionCategory, DELAYED_GOAL_TIME, Domain, MAX_PARAMS, REPETITIVE_GOAL_REPETITIONS,
};
pub use error::{LoadError, ObservationParseError, ParseActionError, PlanError, StepError};
pub use problem::{Action, MAX_OBJECTS, ObjId, Problem, State, StepOutcome};
pub use trace::TraceRecord;
