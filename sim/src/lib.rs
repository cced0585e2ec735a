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
//!
//! # Module map
//!
//! Each module uses only those listed above it (`lib.rs` re-exports the public names):
//!
//! - `error`: one error enum per operation (load, step, parse, plan).
//! - `json`: serde mirrors of Robotouille's domain, environment and index files.
//! - `domain`: the compiled domain: types, predicates, actions resolved to indices, and
//!   each action's grounding plan.
//! - `problem`: a loaded problem and its transition function:
//!   - `problem/state.rs`: object slots, grounded actions, states, effects under way;
//!   - `problem/goal.rs`: the compiled goal and its test;
//!   - `problem/mod.rs`: the problem: objects, bit layout, queries over a state;
//!   - `problem/load.rs`: building a problem from an environment (objects, bits,
//!     initial facts, goal);
//!   - `problem/ground.rs`: valid actions, the validity test, action strings;
//!   - `problem/step.rs`: step, predict, special effects, the turn.
//! - `data`: the embedded Robotouille files and the loaders that default to them.
//! - `kitchen`: the kitchen predicates the planners read, looked up once.
//! - `text`: the observation text and its parser.
//! - `codec`: states as bytes, and copies that reuse storage.
//! - `trace`: step records in the format of Robotouille's traces.
//! - [`recipe`]: the constructive kitchen planner:
//!   - `recipe/mod.rs`: the recipe the goal spells out, read once;
//!   - `recipe/world.rs`: where everything is in one state;
//!   - `recipe/moves.rs`: one decision's context and its basic moves;
//!   - `recipe/soup.rs`: soup and container steps;
//!   - `recipe/decide.rs`: the next step (stacks, the item in hand, processing);
//!   - `recipe/tries.rs`: bindings of the goal, each followed to its end.
//! - [`plan`]: the planners:
//!   - `plan/heuristic/goal.rs`: what the goal asks of the kitchen, read once;
//!   - `plan/heuristic/stacks.rs`: one state read per estimate, each role's costs;
//!   - `plan/heuristic/binding.rs`: the cheapest binding and assignment, timing chain;
//!   - `plan/heuristic/soup.rs`: pot and bowl work, moves between intervals;
//!   - `plan/heuristic/mod.rs`: the [`plan::Heuristic`] and its estimate;
//!   - `plan/search.rs`: BFS, A*, weighted A*, hill climbing, the visited-state arena;
//!   - `plan/fast.rs`: the [`plan::FastPlanner`] and [`plan::fast_plan`];
//!   - `plan/mod.rs`: the module's face (docs and re-exports).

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
