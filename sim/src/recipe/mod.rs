//! A constructive planner for Robotouille kitchens: it follows the recipe the goal spells
//! out (stack by stack from the bottom, each ingredient cut, cooked or fried first; soups
//! filled, boiled, seasoned and poured), deciding each step from the state alone, and
//! simulates itself to the goal. It answers with a complete plan in well under a
//! millisecond on most kitchens (bench/SIM.md has the figures); plans are good, not
//! optimal. [`crate::plan::FastPlanner`] uses it first and searches only
//! where it gets stuck.
//!
//! The recipe's rooms, from the goal down to the plan:
//!
//! - this file: what the goal asks, read once per problem ([`Recipe::new`]);
//! - `world`: where everything is in one state;
//! - `moves`: one decision's context and its basic moves (fetch, park, bring an item
//!   alone onto a station, process it);
//! - `soup`: the pot's fill, boil, adds and pour, and carrying containers;
//! - `decide`: the next step: the stacks level by level, the item in hand, processing;
//! - `tries`: bindings of the goal, each followed to its end, and the best plan.

mod decide;
mod moves;
mod soup;
mod tries;
mod world;

use crate::kitchen::KitchenPreds;
use crate::problem::{Action, Goal, ObjId, Problem};

const NO: ObjId = ObjId::MAX;

/// Bindings of the goal's variables [`Recipe::plan`] tries.
pub const RECIPE_BINDINGS: usize = 4;

/// Decisions (simulated steps) one [`Recipe::plan`] call may spend over all its tries.
pub const RECIPE_DECISIONS: u32 = 600;

/// One goal item variable: what it must become and where it must end up.
#[derive(Debug, Clone, Default)]
struct Role {
    var: usize,
    /// Station variable of its `item_on` / `item_at`.
    station: Option<usize>,
    /// `item_on`: the bottom of its stack.
    bottom: bool,
    /// `atop(v, w)`: the variable directly below.
    below: Option<usize>,
    /// `clear(v)`: the top of its stack.
    top: bool,
    /// `addedto(v, m)`: the meal variable it goes into.
    meal: Option<usize>,
    cut: bool,
    cooked: bool,
    fried: bool,
}

/// A soup: a meal variable, the bowl it must end in and the table the bowl must stand on.
#[derive(Debug, Clone, Default)]
struct Soup {
    meal: usize,
    bowl: Option<usize>,
    table: Option<usize>,
    boiling: bool,
}

/// Why one try of the recipe ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// It reached the goal.
    Goal,
    /// It used up its steps.
    StepCap,
    /// It came back to a state it had been in (decisions depend on the state only, so it
    /// would go round forever).
    Cycle,
    /// It found nothing to do (a goal or a kitchen it cannot read, or a dead end).
    Stuck,
    /// The simulator refused its action (a bug in the recipe; the try is dropped).
    Refused,
}

/// One binding and variant of the recipe, followed to its end ([`Recipe::tries`]).
#[derive(Debug, Clone)]
pub struct RecipeTry {
    /// The object bound to each goal variable, `-` where the recipe needs none.
    pub binding: Vec<String>,
    pub variant: u8,
    pub actions: Vec<Action>,
    pub stop: Stop,
}

/// The constructive planner of one problem (see the module docs).
#[derive(Debug)]
pub struct Recipe {
    preds: Option<KitchenPreds>,
    roles: Vec<Role>,
    soups: Vec<Soup>,
    /// Per station variable, the roles that stand on it, bottom first.
    stacks: Vec<(usize, Vec<usize>)>,
    stations: Vec<ObjId>,
    items: Vec<ObjId>,
    containers: Vec<ObjId>,
    meal_ty: u8,
}

impl Recipe {
    pub fn new(problem: &Problem) -> Self {
        let d = problem.domain();
        let preds = KitchenPreds::of(d);
        let ty = |n: &str| d.type_index(n).unwrap_or(u8::MAX);
        let (item_ty, station_ty, container_ty, meal_ty) =
            (ty("item"), ty("station"), ty("container"), ty("meal"));
        let goal: &Goal = &problem.goal;
        let kind_of = |v: usize| {
            goal.vars[v]
                .candidates
                .first()
                .map_or(u8::MAX, |&o| problem.objects[o as usize].ty)
        };
        let mut roles: Vec<Role> = Vec::new();
        let mut soups: Vec<Soup> = Vec::new();
        if let Some(pr) = preds {
            for (v, _) in goal.vars.iter().enumerate() {
                if kind_of(v) == item_ty {
                    roles.push(Role {
                        var: v,
                        ..Default::default()
                    });
                }
            }
            let soup_of = |soups: &mut Vec<Soup>, m: usize| -> usize {
                match soups.iter().position(|s| s.meal == m) {
                    Some(i) => i,
                    None => {
                        soups.push(Soup {
                            meal: m,
                            ..Default::default()
                        });
                        soups.len() - 1
                    }
                }
            };
            for lit in &goal.lits {
                let v0 = lit.vars[0];
                if let Some(r) = roles.iter_mut().find(|r| r.var == v0) {
                    match lit.pred {
                        x if x == pr.item_on => {
                            r.station = Some(lit.vars[1]);
                            r.bottom = true;
                        }
                        x if x == pr.item_at => r.station = r.station.or(Some(lit.vars[1])),
                        x if x == pr.atop => r.below = Some(lit.vars[1]),
                        x if x == pr.clear => r.top = true,
                        x if x == pr.addedto => r.meal = Some(lit.vars[1]),
                        x if x == pr.iscut => r.cut = true,
                        x if x == pr.iscooked => r.cooked = true,
                        x if x == pr.isfried => r.fried = true,
                        _ => {}
                    }
                } else if lit.pred == pr.in_ && kind_of(v0) == meal_ty {
                    let i = soup_of(&mut soups, v0);
                    soups[i].bowl = Some(lit.vars[1]);
                } else if lit.pred == pr.isboiling {
                    let i = soup_of(&mut soups, v0);
                    soups[i].boiling = true;
                }
            }
            // A bowl's table literal may come before the bowl is known.
            for lit in &goal.lits {
                if lit.pred == pr.container_at
                    && let Some(s) = soups.iter_mut().find(|s| s.bowl == Some(lit.vars[0]))
                {
                    s.table = Some(lit.vars[1]);
                }
            }
        }
        // A role known only as `atop` another stands in that one's stack.
        for _ in 0..roles.len() {
            for i in 0..roles.len() {
                if roles[i].station.is_none()
                    && let Some(w) = roles[i].below
                    && let Some(st) = roles.iter().find(|r| r.var == w).and_then(|r| r.station)
                {
                    roles[i].station = Some(st);
                }
            }
        }
        // Stack order per station variable: the bottom, then `atop` chains, then the
        // unordered middle in goal order, the top last.
        let mut stacks: Vec<(usize, Vec<usize>)> = Vec::new();
        for (ri, r) in roles.iter().enumerate() {
            if let Some(sv) = r.station {
                match stacks.iter_mut().find(|(s, _)| *s == sv) {
                    Some((_, v)) => v.push(ri),
                    None => stacks.push((sv, vec![ri])),
                }
            }
        }
        for (_, members) in &mut stacks {
            let mut order: Vec<usize> = Vec::new();
            let mut rest = members.clone();
            let take = |rest: &mut Vec<usize>, i: usize| rest.remove(i);
            if let Some(i) = rest.iter().position(|&ri| roles[ri].bottom) {
                order.push(take(&mut rest, i));
            }
            while !rest.is_empty() {
                let last_var = order.last().map(|&ri| roles[ri].var);
                let next = rest
                    .iter()
                    .position(|&ri| last_var.is_some() && roles[ri].below == last_var)
                    .or_else(|| {
                        rest.iter()
                            .position(|&ri| !roles[ri].top && roles[ri].below.is_none())
                    })
                    .or_else(|| rest.iter().position(|&ri| !roles[ri].top))
                    .unwrap_or(0);
                order.push(take(&mut rest, next));
            }
            *members = order;
        }
        let init = problem.initial_state();
        Self {
            preds,
            roles,
            soups,
            stacks,
            stations: problem.objects_of_type(&init, station_ty).collect(),
            items: problem.objects_of_type(&init, item_ty).collect(),
            containers: problem.objects_of_type(&init, container_ty).collect(),
            meal_ty,
        }
    }
}
