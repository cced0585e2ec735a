//! Bindings of the goal's variables to objects, each followed to its end under both
//! variants, and the shortest plan among them.

use std::collections::HashMap;
use std::hash::BuildHasher;

use rustc_hash::FxBuildHasher;

use super::world::World;
use super::{NO, RECIPE_BINDINGS, RECIPE_DECISIONS, Recipe, RecipeTry, Stop};
use crate::kitchen::KitchenPreds;
use crate::problem::{Action, ObjId, Problem, State};

impl Recipe {
    /// A plan from `state` to the goal of at most `max_steps` steps, or `None` when the
    /// recipe does not get there (a goal it cannot read, a dead end, or going in circles).
    /// It tries up to [`RECIPE_BINDINGS`] bindings of the goal's tables and ingredients,
    /// each with both variants, and keeps the shortest plan, within a budget of
    /// [`RECIPE_DECISIONS`] decisions in all (a count, so the answer does not depend on
    /// the machine's speed).
    pub fn plan(&self, problem: &Problem, state: &State, max_steps: u32) -> Option<Vec<Action>> {
        let pr = self.preds?;
        let mut best: Option<Vec<Action>> = None;
        let mut budget = RECIPE_DECISIONS;
        for binding in self.bindings(problem, state, pr) {
            for variant in 0..2 {
                let cap = best
                    .as_ref()
                    .map_or(max_steps, |b| (b.len() as u32).saturating_sub(1))
                    .min(budget);
                let (plan, spent) = self.follow(problem, state, &binding, variant, pr, cap);
                budget -= spent;
                if plan.is_some() {
                    best = plan;
                }
                if budget == 0 {
                    return best;
                }
            }
        }
        best
    }

    /// Every try [`Recipe::plan`] would make, each followed to its end (for diagnosis:
    /// which binding, which variant, how far it got and why it stopped).
    pub fn tries(&self, problem: &Problem, state: &State, max_steps: u32) -> Vec<RecipeTry> {
        let Some(pr) = self.preds else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for binding in self.bindings(problem, state, pr) {
            for variant in 0..2 {
                let (actions, stop) = self.run(problem, state, &binding, variant, pr, max_steps);
                out.push(RecipeTry {
                    binding: binding
                        .iter()
                        .map(|&o| {
                            if o == NO {
                                "-".into()
                            } else {
                                problem.object_name(o).to_owned()
                            }
                        })
                        .collect(),
                    variant,
                    actions,
                    stop,
                });
            }
        }
        out
    }

    /// The plan the recipe makes under one binding and variant, and the decisions spent.
    fn follow(
        &self,
        problem: &Problem,
        start: &State,
        binding: &[ObjId],
        variant: u8,
        pr: KitchenPreds,
        max_steps: u32,
    ) -> (Option<Vec<Action>>, u32) {
        let (plan, stop) = self.run(problem, start, binding, variant, pr, max_steps);
        match stop {
            Stop::Goal => {
                let n = plan.len() as u32;
                (Some(plan), n)
            }
            Stop::StepCap | Stop::Cycle => (None, plan.len() as u32),
            Stop::Stuck | Stop::Refused => (None, plan.len() as u32 + 1),
        }
    }

    /// Follows the recipe under one binding and variant to its end: the actions taken and
    /// why it stopped.
    fn run(
        &self,
        problem: &Problem,
        start: &State,
        binding: &[ObjId],
        variant: u8,
        pr: KitchenPreds,
        max_steps: u32,
    ) -> (Vec<Action>, Stop) {
        let mut plan = Vec::new();
        let mut s = start.clone();
        let mut seen: HashMap<u64, u8, FxBuildHasher> = HashMap::default();
        let mut last_facts = 0;
        let stop = loop {
            if problem.is_goal(&s) {
                break Stop::Goal;
            }
            if plan.len() as u32 >= max_steps {
                break Stop::StepCap;
            }
            // Coming back to the same facts a third time is a cycle (once can be a detour
            // while something cooks). Timers are left out (they run on while the recipe
            // goes round), and a step that changes no fact (a cut in progress, waiting) is
            // work, not a cycle.
            let facts = FxBuildHasher.hash_one(&s.bits);
            if facts != last_facts {
                let visits = seen.entry(facts).or_insert(0);
                *visits += 1;
                if *visits > 2 {
                    break Stop::Cycle;
                }
            }
            last_facts = facts;
            let Some(a) = self.decide(problem, &s, binding, variant, pr) else {
                break Stop::Stuck;
            };
            if problem.step(&mut s, &a).is_err() {
                break Stop::Refused;
            }
            plan.push(a);
        };
        (plan, stop)
    }

    /// Candidate bindings of goal variables to objects (`NO` where the recipe does not
    /// need one): for each choice of tables, ingredients picked greedily per role.
    fn bindings(&self, problem: &Problem, state: &State, pr: KitchenPreds) -> Vec<Vec<ObjId>> {
        let goal = &problem.goal;
        let get = |p: u16, args: &[ObjId]| state.get(problem.atom(p, args));
        let w = self.world(problem, state, pr);
        // Station variables that hold stacks: rank their candidates by how much of the
        // stack already stands there; empty stations next.
        let svs: Vec<usize> = self.stacks.iter().map(|(sv, _)| *sv).collect();
        let mut ranked: Vec<Vec<ObjId>> = Vec::new();
        for (sv, members) in &self.stacks {
            let mut c: Vec<(u32, ObjId)> = goal.vars[*sv]
                .candidates
                .iter()
                .map(|&t| {
                    let bottom = self
                        .items
                        .iter()
                        .copied()
                        .find(|&i| get(pr.item_on, &[i, t]));
                    let score = match bottom {
                        None => 1,
                        Some(x)
                            if goal.vars[self.roles[members[0]].var]
                                .candidates
                                .contains(&x) =>
                        {
                            0
                        }
                        Some(x) => 2 + w.pile_above(x),
                    };
                    (score, t)
                })
                .collect();
            c.sort_by_key(|&(s, _)| s);
            ranked.push(c.into_iter().map(|(_, t)| t).take(3).collect());
        }
        let mut out = Vec::new();
        let mut choice = vec![0usize; svs.len()];
        loop {
            let tables: Vec<ObjId> = choice
                .iter()
                .enumerate()
                .map(|(k, &i)| ranked[k].get(i).copied().unwrap_or(NO))
                .collect();
            let distinct = tables
                .iter()
                .enumerate()
                .all(|(i, t)| *t == NO || !tables[..i].contains(t));
            if distinct && !tables.contains(&NO) || svs.is_empty() {
                out.push(self.bind_items(problem, state, &w, pr, &svs, &tables));
            }
            // Next combination (odometer), at most 4 bindings.
            let mut k = 0;
            while k < choice.len() {
                choice[k] += 1;
                if choice[k] < ranked[k].len() {
                    break;
                }
                choice[k] = 0;
                k += 1;
            }
            if k == choice.len() || out.len() >= RECIPE_BINDINGS {
                break;
            }
        }
        out
    }

    fn bind_items(
        &self,
        problem: &Problem,
        state: &State,
        w: &World<'_>,
        pr: KitchenPreds,
        svs: &[usize],
        tables: &[ObjId],
    ) -> Vec<ObjId> {
        let goal = &problem.goal;
        let get = |p: u16, args: &[ObjId]| state.get(problem.atom(p, args));
        let mut b = vec![NO; goal.vars.len()];
        for (k, &sv) in svs.iter().enumerate() {
            b[sv] = tables[k];
        }
        let mut used: Vec<ObjId> = Vec::new();
        // Stacks bottom-up first, so an item already in place keeps its place.
        let mut order: Vec<usize> = self
            .stacks
            .iter()
            .flat_map(|(_, m)| m.iter().copied())
            .collect();
        for ri in 0..self.roles.len() {
            if !order.contains(&ri) {
                order.push(ri);
            }
        }
        for ri in order {
            let r = &self.roles[ri];
            let table = r.station.map_or(NO, |sv| b[sv]);
            let below = r.below.map_or(NO, |v| b[v]);
            let best = goal.vars[r.var]
                .candidates
                .iter()
                .copied()
                .filter(|&o| problem.exists(state, o) && !used.contains(&o))
                .filter(|&o| w.station_of[o as usize] != NO || w.held == o)
                .min_by_key(|&o| {
                    let oi = o as usize;
                    let mut cost = 0u32;
                    let placed = table != NO
                        && w.station_of[oi] == table
                        && (below == NO || w.below[oi] == below);
                    if !placed {
                        cost += 4;
                    }
                    if r.cut && !get(pr.iscut, &[o]) {
                        cost += 3;
                    }
                    if r.cooked && !get(pr.iscooked, &[o]) {
                        cost += if get(pr.iscooking, &[o]) { 1 } else { 3 };
                    }
                    if r.fried && !get(pr.isfried, &[o]) {
                        cost += 3;
                    }
                    if w.held != o {
                        cost += 2 * w.pile_above(o);
                    }
                    cost
                });
            if let Some(o) = best {
                used.push(o);
                b[r.var] = o;
            }
        }
        // Soups: a bowl, and a table for it (where it stands if that is a table no stack
        // uses, else a free one).
        for soup in &self.soups {
            if let Some(bv) = soup.bowl {
                b[bv] = goal.vars[bv]
                    .candidates
                    .iter()
                    .copied()
                    .find(|&c| problem.exists(state, c) && !used.contains(&c))
                    .unwrap_or(NO);
                used.push(b[bv]);
            }
            if let Some(tv) = soup.table {
                let bowl_at = soup.bowl.map_or(NO, |bv| {
                    if b[bv] == NO {
                        NO
                    } else {
                        w.container_at[b[bv] as usize]
                    }
                });
                let cands = &goal.vars[tv].candidates;
                b[tv] = if cands.contains(&bowl_at) && !b.contains(&bowl_at) {
                    bowl_at
                } else {
                    cands
                        .iter()
                        .copied()
                        .find(|&t| !b.contains(&t) && w.station_free(t))
                        .or_else(|| cands.iter().copied().find(|&t| !b.contains(&t)))
                        .unwrap_or(NO)
                };
            }
        }
        b
    }
}
