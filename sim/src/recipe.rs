//! A constructive planner for Robotouille kitchens: it follows the recipe the goal spells
//! out (stack by stack from the bottom, each ingredient cut, cooked or fried first; soups
//! filled, boiled, seasoned and poured), deciding each step from the state alone, and
//! simulates itself to the goal. It answers with a complete plan in well under a
//! millisecond on most kitchens (bench/SIM.md has the figures); plans are good, not
//! optimal. [`crate::plan::FastPlanner`] uses it first and searches only
//! where it gets stuck.

use std::collections::HashMap;
use std::hash::BuildHasher;

use rustc_hash::FxBuildHasher;

use crate::kitchen::KitchenPreds;
use crate::problem::{Action, Goal, ObjId, Problem, State};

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

/// Where everything is in one state.
struct World<'a> {
    /// The kitchen's items and containers (the recipe's lists).
    items: &'a [ObjId],
    containers: &'a [ObjId],
    robot: ObjId,
    at: ObjId,
    held: ObjId,
    held_container: ObjId,
    /// Per object slot: the station an item is at, the item below it, the item above it.
    station_of: Vec<ObjId>,
    below: Vec<ObjId>,
    above: Vec<ObjId>,
    /// Per object slot: the station a container stands on.
    container_at: Vec<ObjId>,
    /// Items the goal binding uses (a parked item must not bury them).
    needed: Vec<ObjId>,
    /// Which of the recipe's variants decides (see [`Recipe::plan`]).
    variant: u8,
    /// Station kinds (board, stove, fryer) some goal item still has to be processed on.
    kinds_needed: Vec<u16>,
    /// Goal items standing alone on a station that processes them (or is about to).
    working: Vec<ObjId>,
    /// Goal items that still have to be cut, cooked or fried.
    unready: Vec<ObjId>,
    /// Stations those items are headed for: where they stand alone on the right kind, else
    /// the first free station of that kind.
    targets: Vec<ObjId>,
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

    fn world(&self, problem: &Problem, state: &State, pr: KitchenPreds) -> World<'_> {
        let get = |p: u16, args: &[ObjId]| state.get(problem.atom(p, args));
        let n = problem.objects.len();
        let robot = problem.objects_of_type(state, 2).next().unwrap_or(NO);
        let mut w = World {
            items: &self.items,
            containers: &self.containers,
            robot,
            at: NO,
            held: NO,
            held_container: NO,
            station_of: vec![NO; n],
            below: vec![NO; n],
            above: vec![NO; n],
            container_at: vec![NO; n],
            needed: Vec::new(),
            variant: 0,
            kinds_needed: Vec::new(),
            working: Vec::new(),
            unready: Vec::new(),
            targets: Vec::new(),
        };
        if robot == NO {
            return w;
        }
        w.at = self
            .stations
            .iter()
            .copied()
            .find(|&s| get(pr.loc, &[robot, s]))
            .unwrap_or(NO);
        for &i in &self.items {
            if get(pr.has_item, &[robot, i]) {
                w.held = i;
                continue;
            }
            if let Some(s) = self
                .stations
                .iter()
                .copied()
                .find(|&s| get(pr.item_at, &[i, s]))
            {
                w.station_of[i as usize] = s;
                if !get(pr.item_on, &[i, s])
                    && let Some(j) = self
                        .items
                        .iter()
                        .copied()
                        .find(|&j| j != i && get(pr.atop, &[i, j]))
                {
                    w.below[i as usize] = j;
                    w.above[j as usize] = i;
                }
            }
        }
        for &c in &self.containers {
            if get(pr.has_container, &[robot, c]) {
                w.held_container = c;
            } else if let Some(s) = self
                .stations
                .iter()
                .copied()
                .find(|&s| get(pr.container_at, &[c, s]))
            {
                w.container_at[c as usize] = s;
            }
        }
        w
    }

    /// The next step of the recipe under `b` (goal variable → object).
    fn decide(
        &self,
        problem: &Problem,
        state: &State,
        b: &[ObjId],
        variant: u8,
        pr: KitchenPreds,
    ) -> Option<Action> {
        let mut d = Decision::new(self, problem, state, b, variant, pr);
        if d.w.robot == NO || d.w.at == NO {
            return None;
        }
        d.note_work();
        d.next_step()
    }
}

impl World<'_> {
    /// A goal item stands alone on `s` and is (or is about to be) processed there.
    fn at_work(&self, s: ObjId) -> bool {
        let x = self.bottom_at(s);
        x != NO && self.working.contains(&x)
    }

    /// Whether the pile on `s` holds any of `items`.
    fn pile_holds(&self, s: ObjId, items: &[ObjId]) -> bool {
        let mut y = self.bottom_at(s);
        while y != NO {
            if items.contains(&y) {
                return true;
            }
            y = self.above[y as usize];
        }
        false
    }

    /// Items stacked above `x`.
    fn pile_above(&self, x: ObjId) -> u32 {
        let mut n = 0;
        let mut y = self.above[x as usize];
        while y != NO {
            n += 1;
            y = self.above[y as usize];
        }
        n
    }

    /// The item directly on station `s` (the bottom of its pile).
    fn bottom_at(&self, s: ObjId) -> ObjId {
        self.items
            .iter()
            .copied()
            .find(|&i| self.station_of[i as usize] == s && self.below[i as usize] == NO)
            .unwrap_or(NO)
    }

    fn top_of_pile(&self, x: ObjId) -> ObjId {
        let mut t = x;
        while self.above[t as usize] != NO {
            t = self.above[t as usize];
        }
        t
    }

    fn station_free(&self, s: ObjId) -> bool {
        self.bottom_at(s) == NO
            && !self
                .containers
                .iter()
                .any(|&c| self.container_at[c as usize] == s)
    }
}

/// Everything one decision reads: the state, where everything is in it, and the binding
/// it decides under.
struct Decision<'a> {
    recipe: &'a Recipe,
    problem: &'a Problem,
    state: &'a State,
    pr: KitchenPreds,
    w: World<'a>,
    /// Goal variable → object.
    b: &'a [ObjId],
    /// The stations of the goal's stacks and bowls.
    reserved: Vec<ObjId>,
}

/// The next level of a stack: the role that goes there, the item it goes onto (`NO`: the
/// station itself) and the station.
struct Next {
    role: usize,
    onto: ObjId,
    table: ObjId,
}

impl<'a> Decision<'a> {
    /// The context, before [`Decision::note_work`]. It is returned as is and checked by
    /// the caller: the world is large, and moving it in and out of an `Option` costs.
    #[inline]
    fn new(
        recipe: &'a Recipe,
        problem: &'a Problem,
        state: &'a State,
        b: &'a [ObjId],
        variant: u8,
        pr: KitchenPreds,
    ) -> Self {
        let mut d = Decision {
            recipe,
            problem,
            state,
            pr,
            w: recipe.world(problem, state, pr),
            b,
            reserved: Vec::new(),
        };
        d.w.variant = variant;
        d.w.needed = recipe
            .roles
            .iter()
            .map(|r| b[r.var])
            .filter(|&o| o != NO)
            .collect();
        d.reserved = recipe
            .stacks
            .iter()
            .map(|(sv, _)| b[*sv])
            .chain(recipe.soups.iter().filter_map(|s| s.table.map(|t| b[t])))
            .collect();
        d
    }

    #[inline]
    fn holds(&self, pred: u16, args: &[ObjId]) -> bool {
        self.state.get(self.problem.atom(pred, args))
    }

    // What each role still needs before it can go to its place. These run for every role
    // in every decision; inlined, they cost what the closures they replaced did.
    #[inline(always)]
    fn needs_cut(&self, r: &Role, o: ObjId) -> bool {
        let pr = self.pr;
        (r.cut && !self.holds(pr.iscut, &[o]))
            || (r.fried
                && !self.holds(pr.isfried, &[o])
                && !self.holds(pr.isfryable, &[o])
                && self.holds(pr.isfryableifcut, &[o])
                && !self.holds(pr.iscut, &[o]))
    }

    #[inline]
    fn needs_cook(&self, r: &Role, o: ObjId) -> bool {
        r.cooked && !self.holds(self.pr.iscooked, &[o]) && !self.holds(self.pr.iscooking, &[o])
    }

    #[inline]
    fn cooking(&self, r: &Role, o: ObjId) -> bool {
        r.cooked && !self.holds(self.pr.iscooked, &[o]) && self.holds(self.pr.iscooking, &[o])
    }

    #[inline(always)]
    fn frying(&self, r: &Role, o: ObjId) -> bool {
        r.fried && !self.holds(self.pr.isfried, &[o]) && self.running("fry", o)
    }

    #[inline]
    fn needs_fry(&self, r: &Role, o: ObjId) -> bool {
        r.fried && !self.holds(self.pr.isfried, &[o]) && !self.frying(r, o)
    }

    #[inline(always)]
    fn ready(&self, r: &Role, o: ObjId) -> bool {
        !self.needs_cut(r, o)
            && (!r.cooked || self.holds(self.pr.iscooked, &[o]))
            && (!r.fried || self.holds(self.pr.isfried, &[o]))
    }

    /// Notes in the world which goal items are unready, which station kinds they still
    /// need, and which stations they are at work on or headed for.
    fn note_work(&mut self) {
        let (recipe, pr) = (self.recipe, self.pr);
        for r in &recipe.roles {
            let o = self.b[r.var];
            if o == NO {
                continue;
            }
            if !self.ready(r, o) {
                self.w.unready.push(o);
            }
            let st = self.w.station_of[o as usize];
            let alone =
                st != NO && self.w.below[o as usize] == NO && self.w.above[o as usize] == NO;
            for (need, busy, kind) in [
                (self.needs_cut(r, o), false, pr.isboard),
                (self.needs_cook(r, o), self.cooking(r, o), pr.isstove),
                (self.needs_fry(r, o), self.frying(r, o), pr.isfryer),
            ] {
                if need && !self.w.kinds_needed.contains(&kind) {
                    self.w.kinds_needed.push(kind);
                }
                if (need || busy) && alone && self.holds(kind, &[st]) {
                    self.w.working.push(o);
                    self.w.targets.push(st);
                } else if need
                    && let Some(t) = recipe
                        .stations
                        .iter()
                        .copied()
                        .find(|&t| self.holds(kind, &[t]) && self.w.station_free(t))
                {
                    self.w.targets.push(t);
                }
            }
        }
    }

    /// Stacks: how far each stands correctly; the next levels to place, and the top of
    /// the first pile that stands wrongly on a stack. `None` when a stack has no station.
    fn stack_levels(&self) -> Option<(Vec<Next>, Option<ObjId>)> {
        let (recipe, w, b) = (self.recipe, &self.w, self.b);
        let mut next_levels: Vec<Next> = Vec::new();
        let mut wrong_on_stack: Option<ObjId> = None;
        for (sv, members) in &recipe.stacks {
            let t = b[*sv];
            if t == NO {
                return None;
            }
            let mut cur = w.bottom_at(t);
            let mut below = NO;
            let mut k = 0;
            while k < members.len() && cur != NO {
                let r = &recipe.roles[members[k]];
                if b[r.var] != cur || !self.ready(r, cur) {
                    break;
                }
                below = cur;
                cur = w.above[cur as usize];
                k += 1;
            }
            // The right item, not processed yet, with nothing on it: it leaves when its
            // processing starts (taking it off now would only park it somewhere).
            let right_but_unready = cur != NO
                && k < members.len()
                && b[recipe.roles[members[k]].var] == cur
                && w.above[cur as usize] == NO;
            if cur != NO && !right_but_unready {
                // Something wrong stands on the correct part: take it off, top first.
                wrong_on_stack.get_or_insert(w.top_of_pile(cur));
            } else if k < members.len() && cur == NO {
                next_levels.push(Next {
                    role: members[k],
                    onto: below,
                    table: t,
                });
            }
        }
        Some((next_levels, wrong_on_stack))
    }

    /// The next step of the recipe, in order of priority.
    fn next_step(&self) -> Option<Action> {
        let (recipe, w, b) = (self.recipe, &self.w, self.b);
        let (next_levels, wrong_on_stack) = self.stack_levels()?;
        // 1. The hand is full: finish what that item is for.
        if w.held != NO {
            return self.use_held(&next_levels);
        }
        if w.held_container != NO {
            return self.container_step();
        }
        // 2. Clear a stack of what does not belong there.
        if let Some(x) = wrong_on_stack {
            return self.fetch(x);
        }
        // 3. Soups: get the pot filled and boiling early.
        if let Some(a) = self.soup_step(false) {
            return Some(a);
        }
        // 4-6. Processing.
        if let Some(a) = self.process_next() {
            return Some(a);
        }
        // 7. Soup ingredients, then pour.
        if let Some(a) = self.soup_step(true) {
            return Some(a);
        }
        // 8. The next level of a stack whose item is ready.
        for n in &next_levels {
            let r = &recipe.roles[n.role];
            let o = b[r.var];
            if o != NO && self.ready(r, o) {
                return self.fetch(o);
            }
        }
        // 9. Something is cooking, frying or boiling: wait for it.
        let busy = recipe
            .roles
            .iter()
            .any(|r| b[r.var] != NO && self.cooking(r, b[r.var]))
            || recipe
                .roles
                .iter()
                .any(|r| b[r.var] != NO && self.frying(r, b[r.var]))
            || !self.state.effects.is_empty();
        if busy {
            return self.find("wait", &[]);
        }
        None
    }

    /// The robot holds an item: add it to its soup, take it to be processed, put it on
    /// its stack, or park it.
    fn use_held(&self, next_levels: &[Next]) -> Option<Action> {
        let (recipe, w, pr, b) = (self.recipe, &self.w, self.pr, self.b);
        let x = w.held;
        if let Some(r) = recipe.roles.iter().find(|r| b[r.var] == x) {
            if r.meal.is_some()
                && self.ready(r, x)
                && !self.added(x)
                && let Some(a) = self.add_to_soup(x)
            {
                return Some(a);
            }
            if self.needs_cut(r, x) {
                return self.bring_alone(x, pr.isboard);
            }
            if self.needs_cook(r, x) {
                return self.bring_alone(x, pr.isstove);
            }
            if self.needs_fry(r, x) {
                return self.bring_alone(x, pr.isfryer);
            }
            if let Some(n) = next_levels
                .iter()
                .find(|n| b[recipe.roles[n.role].var] == x)
            {
                if w.at != n.table {
                    return self.move_to(n.table);
                }
                return if n.onto == NO {
                    self.find("place-item", &[x, n.table])
                } else {
                    self.find("stack", &[x, n.onto])
                };
            }
        }
        self.park()
    }

    /// Steps 4-6: first what is already set up (an item alone on the station it needs),
    /// then cooking and frying (they take time), then cutting.
    fn process_next(&self) -> Option<Action> {
        let (recipe, w, pr, b) = (self.recipe, &self.w, self.pr, self.b);
        let job = |r: &Role, o: ObjId| -> Option<(u16, &'static str)> {
            if self.needs_cut(r, o) {
                Some((pr.isboard, "cut"))
            } else if self.needs_cook(r, o) {
                Some((pr.isstove, "cook"))
            } else if self.needs_fry(r, o) && self.holds(pr.isfryable, &[o]) {
                Some((pr.isfryer, "fry"))
            } else {
                None
            }
        };
        let alone_on = |o: ObjId, kind: u16| {
            let s = w.station_of[o as usize];
            s != NO
                && self.holds(kind, &[s])
                && w.below[o as usize] == NO
                && w.above[o as usize] == NO
        };
        for pass in 0..3 {
            for r in &recipe.roles {
                let o = b[r.var];
                if o == NO {
                    continue;
                }
                let Some((kind, action)) = job(r, o) else {
                    continue;
                };
                let now = match pass {
                    0 => alone_on(o, kind),
                    1 => kind != pr.isboard,
                    _ => true,
                };
                if now && let Some(a) = self.process(o, kind, action) {
                    return Some(a);
                }
            }
        }
        None
    }

    /// Whether a timed effect of action `name` on `obj` is under way (repeating the action
    /// would start it over).
    fn running(&self, name: &str, obj: ObjId) -> bool {
        self.state.effects.iter().any(|e| {
            self.problem.domain.actions[e.action as usize].name == name && e.bind.contains(&obj)
        })
    }

    /// The valid action named `name` whose objects include all of `objs`.
    fn find(&self, name: &str, objs: &[ObjId]) -> Option<Action> {
        let problem = self.problem;
        let mut found = None;
        problem.for_each_valid_action(self.state, |a| {
            if found.is_none()
                && problem.action_name(&a) == name
                && objs.iter().all(|o| problem.action_objects(&a).contains(o))
            {
                found = Some(a);
            }
        });
        found
    }

    fn move_to(&self, s: ObjId) -> Option<Action> {
        self.find("move", &[self.w.at, s])
    }

    /// One step towards holding `x`: free the hand, go there, clear what lies on it, take it.
    fn fetch(&self, x: ObjId) -> Option<Action> {
        let w = &self.w;
        if x == NO {
            return None;
        }
        let s = w.station_of[x as usize];
        if s == NO {
            return None;
        }
        if w.at != s {
            return self.move_to(s);
        }
        let top = w.top_of_pile(x);
        if w.below[top as usize] == NO {
            self.find("pick-up-item", &[top, s])
        } else {
            self.find("unstack", &[top, w.below[top as usize]])
        }
    }

    /// Puts the held item down where it is in nobody's way. The stations, in order of
    /// preference (the first that exists wins; "here" first where it says so):
    /// 1. a free plain table no goal needs, here first;
    /// 2. a pile on such a table with no goal item in it, here first;
    /// 3. and 4. (in the variant's order: each one gets some kitchens wrong) the first free
    ///    station of a kind no goal item still needs, and the first pile with nothing in it
    ///    that still has to be cut, cooked or fried (it would be dug out again);
    /// 5. the first free station no pending cut, cook or fry is headed for;
    /// 6. the first pile of all;
    /// 7. any free station but this one.
    ///
    /// Choices 3 to 6 do not depend on where the robot stands, so it cannot go back and
    /// forth between two of them.
    fn park(&self) -> Option<Action> {
        let (recipe, w, pr, reserved) = (self.recipe, &self.w, self.pr, &self.reserved);
        let plain = |s: ObjId| {
            !self.holds(pr.isboard, &[s])
                && !self.holds(pr.isstove, &[s])
                && !self.holds(pr.isfryer, &[s])
                && !self.holds(pr.issink, &[s])
        };
        let open = |s: ObjId| !reserved.contains(&s);
        let pile = |s: ObjId| open(s) && w.bottom_at(s) != NO;
        let first = |ok: &dyn Fn(ObjId) -> bool| recipe.stations.iter().copied().find(|&s| ok(s));
        let here_first = |ok: &dyn Fn(ObjId) -> bool| if ok(w.at) { Some(w.at) } else { first(ok) };
        let free_plain = || here_first(&|s| open(s) && w.station_free(s) && plain(s));
        let harmless_pile = || here_first(&|s| pile(s) && plain(s) && !w.pile_holds(s, &w.needed));
        let free_unneeded = || {
            first(&|s| {
                open(s) && w.station_free(s) && !w.kinds_needed.iter().any(|&k| self.holds(k, &[s]))
            })
        };
        let ready_pile = || first(&|s| pile(s) && !w.pile_holds(s, &w.unready));
        let (third, fourth): (&dyn Fn() -> Option<ObjId>, &dyn Fn() -> Option<ObjId>) =
            if w.variant == 1 {
                (&ready_pile, &free_unneeded)
            } else {
                (&free_unneeded, &ready_pile)
            };
        let s = free_plain()
            .or_else(harmless_pile)
            .or_else(third)
            .or_else(fourth)
            .or_else(|| first(&|s| open(s) && w.station_free(s) && !w.targets.contains(&s)))
            .or_else(|| first(&pile))
            .or_else(|| first(&|s| s != w.at && open(s) && w.station_free(s)))?;
        self.put_down_at(s)
    }

    /// One step towards putting the held item down at `s`: go there, then place it (a
    /// free station) or stack it on the top of the pile.
    fn put_down_at(&self, s: ObjId) -> Option<Action> {
        let w = &self.w;
        if s != w.at {
            return self.move_to(s);
        }
        if w.station_free(s) {
            self.find("place-item", &[w.held, s])
        } else {
            self.find("stack", &[w.held, w.top_of_pile(w.bottom_at(s))])
        }
    }

    /// One step towards `x` standing alone on a station of `kind` with the robot there.
    fn bring_alone(&self, x: ObjId, kind: u16) -> Option<Action> {
        let (recipe, w, pr) = (self.recipe, &self.w, self.pr);
        let free: Vec<ObjId> = recipe
            .stations
            .iter()
            .copied()
            .filter(|&s| self.holds(kind, &[s]) && w.station_free(s))
            .collect();
        if w.held == x {
            if free.contains(&w.at) {
                return self.find("place-item", &[x, w.at]);
            }
            if let Some(&s) = free.first() {
                return self.move_to(s);
            }
            return self.park();
        }
        if w.held != NO || w.held_container != NO {
            return self.park();
        }
        if free.is_empty() {
            // Clear the station of that kind with the least on it, or take away a
            // container that has done its work.
            if let Some(s) = recipe
                .stations
                .iter()
                .copied()
                .filter(|&s| self.holds(kind, &[s]) && w.bottom_at(s) != NO && !w.at_work(s))
                .min_by_key(|&s| w.pile_above(w.bottom_at(s)))
            {
                return self.fetch(w.bottom_at(s));
            }
            let spent = recipe.containers.iter().copied().find(|&c| {
                let s = w.container_at[c as usize];
                s != NO && self.holds(kind, &[s]) && self.holds(pr.container_empty, &[c])
            })?;
            return self.fetch_container(spent);
        }
        self.fetch(x)
    }

    /// One step towards processing `x` with `action` (`cut`, `cook`, `fry`).
    fn process(&self, x: ObjId, kind: u16, action: &str) -> Option<Action> {
        let w = &self.w;
        let s = w.station_of[x as usize];
        let alone = s != NO
            && self.holds(kind, &[s])
            && w.below[x as usize] == NO
            && w.above[x as usize] == NO;
        if alone {
            if w.held != NO || w.held_container != NO {
                return self.park();
            }
            if w.at != s {
                return self.move_to(s);
            }
            return self.find(action, &[x, s]);
        }
        self.bring_alone(x, kind)
    }

    /// The first pot with water in it and that water, else the first pot and `NO`.
    fn pot_of(&self) -> (ObjId, ObjId) {
        let (recipe, pr) = (self.recipe, self.pr);
        let pots: Vec<ObjId> = recipe
            .containers
            .iter()
            .copied()
            .filter(|&c| self.holds(pr.ispot, &[c]))
            .collect();
        for &c in &pots {
            if let Some(water) = self
                .problem
                .objects_of_type(self.state, recipe.meal_ty)
                .find(|&mw| self.holds(pr.in_, &[mw, c]))
            {
                return (c, water);
            }
        }
        (pots.first().copied().unwrap_or(NO), NO)
    }

    fn added(&self, x: ObjId) -> bool {
        self.problem
            .objects_of_type(self.state, self.recipe.meal_ty)
            .any(|m| self.holds(self.pr.addedto, &[x, m]))
    }

    /// Whether something is in `bowl` (the soup is poured).
    fn poured(&self, bowl: ObjId) -> bool {
        self.problem
            .objects_of_type(self.state, self.recipe.meal_ty)
            .any(|m| self.holds(self.pr.in_, &[m, bowl]))
    }

    fn add_to_soup(&self, x: ObjId) -> Option<Action> {
        let w = &self.w;
        let (pot, water) = self.pot_of();
        if pot == NO || water == NO {
            return None;
        }
        let s = w.container_at[pot as usize];
        if s == NO {
            return None;
        }
        if w.at != s {
            return self.move_to(s);
        }
        self.find("add-to", &[x, water, pot])
    }

    /// The soup's next step. Early (`late == false`): fill and boil. Late: add the
    /// ingredients, put the bowl on its table, pour.
    fn soup_step(&self, late: bool) -> Option<Action> {
        let (recipe, w, pr, b) = (self.recipe, &self.w, self.pr, self.b);
        for soup in &recipe.soups {
            let bowl = soup.bowl.map_or(NO, |v| b[v]);
            let table = soup.table.map_or(NO, |v| b[v]);
            if bowl != NO && self.poured(bowl) {
                // Poured: the bowl may still have to reach its table.
                if table != NO && w.container_at[bowl as usize] != table {
                    return self.carry_container(bowl, table);
                }
                continue;
            }
            let (pot, water) = self.pot_of();
            if pot == NO {
                return None;
            }
            let pot_at = w.container_at[pot as usize];
            if water == NO {
                // Fill it at a sink.
                if pot_at != NO && self.holds(pr.issink, &[pot_at]) {
                    if self.running("fill-pot", pot) {
                        continue; // filling: do something else meanwhile
                    }
                    if w.at != pot_at {
                        return self.move_to(pot_at);
                    }
                    return self.find("fill-pot", &[pot, pot_at]);
                }
                let sink = self.station_for(pr.issink)?;
                return self.carry_container(pot, sink);
            }
            let boiling = self.holds(pr.isboiling, &[water]);
            if !boiling {
                if pot_at != NO && self.holds(pr.isstove, &[pot_at]) {
                    if !late && !self.running("boil-water", water) {
                        if w.at != pot_at {
                            return self.move_to(pot_at);
                        }
                        if let Some(a) = self.find("boil-water", &[water, pot]) {
                            return Some(a);
                        }
                    }
                } else {
                    let stove = self.station_for(pr.isstove)?;
                    return self.carry_container(pot, stove);
                }
            }
            if !late {
                continue;
            }
            // Ingredients in.
            for r in &recipe.roles {
                if r.meal != Some(soup.meal) {
                    continue;
                }
                let o = b[r.var];
                if o == NO || self.added(o) {
                    continue;
                }
                let cut_needed = r.cut && !self.holds(pr.iscut, &[o]);
                if cut_needed {
                    continue; // step 5 cuts it first
                }
                return self.fetch(o);
            }
            // The bowl to its table, then pour once boiling.
            if table != NO && bowl != NO && w.container_at[bowl as usize] != table {
                return self.carry_container(bowl, table);
            }
            if boiling && bowl != NO {
                return self.fetch_container(pot);
            }
        }
        None
    }

    fn fetch_container(&self, c: ObjId) -> Option<Action> {
        let w = &self.w;
        if w.held != NO {
            return self.park();
        }
        let s = w.container_at[c as usize];
        if s == NO {
            return None;
        }
        if w.at != s {
            return self.move_to(s);
        }
        self.find("pick-up-container", &[c, s])
    }

    /// A station of `kind` for a container: a free one, else the one with the smallest
    /// pile of items (to be cleared) and no container on it.
    fn station_for(&self, kind: u16) -> Option<ObjId> {
        let (recipe, w) = (self.recipe, &self.w);
        let of_kind = || {
            recipe
                .stations
                .iter()
                .copied()
                .filter(move |&s| self.holds(kind, &[s]))
        };
        // A station where a goal item stands alone is at work (or about to be).
        let sink = kind == self.pr.issink;
        let at_work = |s: ObjId| !sink && w.at_work(s); // nothing is processed on a sink
        of_kind()
            .find(|&s| w.station_free(s))
            .or_else(|| {
                of_kind()
                    .filter(|&s| !at_work(s))
                    .filter(|&s| {
                        !recipe
                            .containers
                            .iter()
                            .any(|&c| w.container_at[c as usize] == s)
                    })
                    .min_by_key(|&s| w.pile_above(w.bottom_at(s)))
            })
            .or_else(|| of_kind().find(|&s| !at_work(s)))
    }

    fn carry_container(&self, c: ObjId, to: ObjId) -> Option<Action> {
        let (recipe, w, reserved) = (self.recipe, &self.w, &self.reserved);
        if w.held_container == c && !w.station_free(to) && w.at != to {
            // The way is not clear yet: put the container down to free the hand.
            if w.station_free(w.at) && !reserved.contains(&w.at) {
                return self.find("place-container", &[c, w.at]);
            }
            let s = recipe
                .stations
                .iter()
                .copied()
                .find(|&s| w.station_free(s) && !reserved.contains(&s))?;
            return self.move_to(s);
        }
        if w.held_container == c {
            if w.at != to {
                return self.move_to(to);
            }
            return self.find("place-container", &[c, to]);
        }
        if let Some(&other) = recipe
            .containers
            .iter()
            .find(|&&o| o != c && w.container_at[o as usize] == to)
        {
            // Another container stands there: move it first.
            return self.fetch_container(other);
        }
        if !w.station_free(to) {
            let x = w.bottom_at(to);
            if x != NO {
                return if w.held != NO {
                    self.park()
                } else {
                    self.fetch(x)
                };
            }
            return None;
        }
        self.fetch_container(c)
    }

    /// The robot holds a container: pour (a boiling pot at the bowl), or put it where the
    /// soup needs it.
    fn container_step(&self) -> Option<Action> {
        let (recipe, w, pr, b, reserved) = (self.recipe, &self.w, self.pr, self.b, &self.reserved);
        let c = w.held_container;
        for soup in &recipe.soups {
            let bowl = soup.bowl.map_or(NO, |v| b[v]);
            let table = soup.table.map_or(NO, |v| b[v]);
            if c == bowl {
                let to = if table != NO { table } else { w.at };
                return self.carry_container(c, to);
            }
            let poured = bowl != NO && self.poured(bowl);
            let (pot, water) = self.pot_of();
            if c != pot || poured {
                continue;
            }
            if water == NO {
                let sink = self.station_for(pr.issink)?;
                return self.carry_container(c, sink);
            }
            let all_added = recipe
                .roles
                .iter()
                .filter(|r| r.meal == Some(soup.meal))
                .all(|r| b[r.var] != NO && self.added(b[r.var]));
            if self.holds(pr.isboiling, &[water]) && all_added && bowl != NO {
                let bs = w.container_at[bowl as usize];
                if bs == NO {
                    return None;
                }
                if w.at != bs {
                    return self.move_to(bs);
                }
                return self.find("fill-bowl", &[bowl, pot, water]);
            }
            let stove = self.station_for(pr.isstove)?;
            return self.carry_container(c, stove);
        }
        // Not needed: put it down, not where a goal item still has to be processed.
        let out_of_the_way = |s: ObjId| {
            w.station_free(s)
                && !reserved.contains(&s)
                && !w.kinds_needed.iter().any(|&k| self.holds(k, &[s]))
        };
        if out_of_the_way(w.at) {
            return self.find("place-container", &[c, w.at]);
        }
        let s = recipe
            .stations
            .iter()
            .copied()
            .find(|&s| out_of_the_way(s))
            .or_else(|| {
                recipe
                    .stations
                    .iter()
                    .copied()
                    .find(|&s| s != w.at && w.station_free(s) && !reserved.contains(&s))
            })?;
        self.move_to(s)
    }
}
