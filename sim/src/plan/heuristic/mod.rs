//! The kitchen heuristic: an admissible lower bound on the steps to the goal (for A*), and
//! an inadmissible variant for the fast planner's lookahead. This file holds the
//! [`Heuristic`] and its estimate, which sums the steps that live in
//!
//! - `goal`: what the goal asks of the kitchen, read once per problem;
//! - `stacks`: the state read once per estimate, and each role's candidate costs;
//! - `binding`: the cheapest binding of station variables and injective assignment of
//!   roles to objects, and the timing chain;
//! - `soup`: the pot and bowl work of soups, and the moves between intervals.

mod binding;
mod goal;
mod soup;
mod stacks;

use std::sync::{Mutex, TryLockError};

use binding::BindingBufs;
use goal::KitchenGoal;
use stacks::{ItemFacts, RoleOption};

use crate::kitchen::KitchenPreds;
use crate::problem::{Goal, Problem, State};

/// Buffers [`Heuristic::estimate`] reuses between calls (each call overwrites them), so
/// that an evaluation does not allocate.
#[derive(Debug, Default)]
struct Scratch {
    items: ItemFacts,
    opts: Vec<Vec<RoleOption>>,
    binding: BindingBufs,
}

/// An admissible lower bound on the steps to the goal for Robotouille kitchens.
///
/// For each item the goal mentions, it counts the picks, placements and processing
/// actions (cuts left, cook, fry, add) the cheapest candidate object still needs, plus one
/// move inside every pick-to-release interval (an item is never usefully put back where
/// it was picked) and one move between the intervals of two different objects (after a
/// release the only clear thing at that station is what was just released). The sum is
/// relaxed over the goal binding (each variable takes its cheapest candidate), and a
/// per-item timing chain for cooking and frying bounds it from below as well. Soup goals
/// add one action per missing fill, boil and pour, and a relocation for a misplaced bowl.
#[derive(Debug)]
pub struct Heuristic {
    preds: Option<KitchenPreds>,
    goal: KitchenGoal,
    fallback_goal: Goal,
    /// Extra steps counted per item stacked above an item that still has to be picked up
    /// (0 keeps the bound admissible; see [`Heuristic::for_lookahead`]).
    burial: u32,
    scratch: Mutex<Scratch>,
}

impl Heuristic {
    pub fn new(problem: &Problem) -> Self {
        let preds = KitchenPreds::of(problem.domain());
        Self {
            preds,
            goal: KitchenGoal::new(problem, preds),
            fallback_goal: problem.goal.clone(),
            burial: 0,
            scratch: Mutex::default(),
        }
    }

    /// An inadmissible variant for the fast planner's lookahead: an item that still has
    /// to be picked up but has `n` items stacked on it costs `2n` more steps (each of them
    /// must be unstacked and put down elsewhere first). The admissible bound ignores this,
    /// which leaves wide plateaus (a slice stacked on an unfinished base looks nearly
    /// done) that a bounded lookahead cannot see past.
    pub fn for_lookahead(problem: &Problem) -> Self {
        Self {
            burial: 2,
            ..Self::new(problem)
        }
    }

    /// The lower bound for `state` (0 at the goal). `problem` must be the one the
    /// heuristic was built for.
    pub fn estimate(&self, problem: &Problem, state: &State) -> u32 {
        let Some(pr) = self.preds else {
            return u32::from(
                !self
                    .fallback_goal
                    .holds(|p, args| state.get(problem.atom(p, args))),
            );
        };
        // Every call overwrites the buffers, so a poisoned lock's contents are fine; a
        // concurrent call (the lock is busy) just uses buffers of its own.
        match self.scratch.try_lock() {
            Ok(mut sc) => self.estimate_with(problem, state, pr, &mut sc),
            Err(TryLockError::Poisoned(p)) => {
                self.estimate_with(problem, state, pr, &mut p.into_inner())
            }
            Err(TryLockError::WouldBlock) => {
                self.estimate_with(problem, state, pr, &mut Scratch::default())
            }
        }
    }

    /// The estimate with the kitchen predicates `pr`; `u32::MAX` at a dead end.
    fn estimate_with(
        &self,
        problem: &Problem,
        state: &State,
        pr: KitchenPreds,
        sc: &mut Scratch,
    ) -> u32 {
        let goal = &self.goal;
        let Scratch {
            items,
            opts,
            binding,
        } = sc;
        let scene = goal.read_scene(problem, state, pr, self.burial, items);
        if goal.role_options(&scene, opts).is_none() {
            return u32::MAX;
        }
        let Some((best_total, chain_max)) = goal.least_binding(&scene, opts, binding) else {
            return u32::MAX;
        };
        // `best_total` counts one move after every object's intervals (the `+1` of
        // `cost_of`); `soup_cost` corrects that count for the first interval, the free
        // transitions and the containers' intervals (see there).
        match goal.soup_and_moves(&scene) {
            None => u32::MAX,
            Some((c, soup_chain)) => {
                let total = (i64::from(best_total) + c).max(0) as u32;
                total.max(chain_max).max(soup_chain)
            }
        }
    }
}
