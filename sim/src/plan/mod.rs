//! Planners over the world model: exhaustive breadth-first search, A* with an admissible
//! kitchen heuristic (optimal), weighted A*, and the fast planner for the next good action
//! with a bounded amount of work per query ([`FastPlanner`]: the kitchen
//! [`Recipe`](crate::recipe::Recipe), and a real-time search where the recipe is stuck).
//!
//! Every action costs one step, so a shortest plan is an optimal one. This file is the
//! module's face; the planners live in
//!
//! - `search`: [`bfs`], [`astar`], weighted A*, enforced hill climbing, and the arena of
//!   visited states they share with the fast planner;
//! - `fast`: the [`FastPlanner`] and [`fast_plan`];
//! - `heuristic`: the kitchen [`Heuristic`].

mod fast;
mod heuristic;
mod search;

pub use fast::{
    FAST_EVALUATIONS_PER_QUERY, FAST_EXPANSIONS_PER_QUERY, FastPlanner, H_CACHE_STATES, QueryStats,
    RECIPE_MAX_STEPS, RECIPE_RETRY_INTERVAL, fast_plan, next_action,
};
pub use heuristic::Heuristic;
pub use search::{
    Limits, Plan, astar, bfs, enforced_hill_climbing, weighted_astar, weighted_astar_with,
};
