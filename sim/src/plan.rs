//! Planners over the world model: exhaustive breadth-first search, A* with an admissible
//! kitchen heuristic (optimal), and a fast weighted search for the next good action.
//!
//! Every action costs one step, so a shortest plan is an optimal one.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::hash::BuildHasher;
use std::time::{Duration, Instant};

use hashbrown::HashTable;
use rustc_hash::FxBuildHasher;

use crate::domain::EffectKind;
use crate::error::PlanError;
use crate::goal::Goal;
use crate::problem::{Action, ObjId, Problem, State};

/// Bounds on a search. Hitting one is a [`PlanError`], never a wrong answer.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Most distinct states to store.
    pub max_states: usize,
    /// Wall-clock budget.
    pub time: Option<Duration>,
    /// Longest plan to consider.
    pub max_depth: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_states: 8_000_000,
            time: Some(Duration::from_secs(120)),
            max_depth: 400,
        }
    }
}

/// A plan and what finding it cost.
#[derive(Debug, Clone)]
pub struct Plan {
    pub actions: Vec<Action>,
    /// Whether the planner guarantees that no shorter plan exists.
    pub optimal: bool,
    /// States taken off the frontier and expanded.
    pub expanded: u64,
    /// Distinct states stored.
    pub stored: usize,
    pub elapsed: Duration,
}

/// Arena of visited states with duplicate detection by hash.
struct Visited {
    states: Vec<State>,
    hashes: Vec<u64>,
    parent: Vec<(u32, Action)>,
    g: Vec<u32>,
    table: HashTable<u32>,
    hasher: FxBuildHasher,
}

const ROOT: u32 = u32::MAX;

impl Visited {
    fn new() -> Self {
        Self {
            states: Vec::new(),
            hashes: Vec::new(),
            parent: Vec::new(),
            g: Vec::new(),
            table: HashTable::new(),
            hasher: FxBuildHasher,
        }
    }

    fn hash(&self, s: &State) -> u64 {
        self.hasher.hash_one(s)
    }

    fn find(&self, hash: u64, s: &State) -> Option<u32> {
        self.table
            .find(hash, |&id| self.states[id as usize] == *s)
            .copied()
    }

    fn insert(&mut self, hash: u64, s: State, parent: (u32, Action), g: u32) -> u32 {
        let id = self.states.len() as u32;
        self.states.push(s);
        self.hashes.push(hash);
        self.parent.push(parent);
        self.g.push(g);
        let hashes = &self.hashes;
        self.table.insert_unique(hash, id, |&i| hashes[i as usize]);
        id
    }

    fn path(&self, mut id: u32) -> Vec<Action> {
        let mut out = Vec::new();
        while self.parent[id as usize].0 != ROOT {
            let (p, a) = self.parent[id as usize];
            out.push(a);
            id = p;
        }
        out.reverse();
        out
    }
}

fn check_limits(
    limits: &Limits,
    start: Instant,
    stored: usize,
    expanded: u64,
) -> Result<(), PlanError> {
    if stored > limits.max_states {
        return Err(PlanError::StateLimit {
            limit: limits.max_states,
            expanded,
        });
    }
    if expanded % 1024 == 0 {
        if let Some(t) = limits.time {
            if start.elapsed() > t {
                return Err(PlanError::TimeLimit {
                    millis: start.elapsed().as_millis() as u64,
                    expanded,
                });
            }
        }
    }
    Ok(())
}

/// Exhaustive breadth-first search: the shortest plan, found level by level. Its plan is
/// the first shortest one in Robotouille's valid-action order (what its BFS agent returns).
pub fn bfs(problem: &Problem, start: &State, limits: &Limits) -> Result<Plan, PlanError> {
    let t0 = Instant::now();
    let mut v = Visited::new();
    let h = v.hash(start);
    v.insert(
        h,
        start.clone(),
        (
            ROOT,
            Action {
                def: 0,
                args: [0; 6],
            },
        ),
        0,
    );
    if problem.is_goal(start) {
        return Ok(Plan {
            actions: Vec::new(),
            optimal: true,
            expanded: 0,
            stored: 1,
            elapsed: t0.elapsed(),
        });
    }
    let mut frontier = std::collections::VecDeque::from([0u32]);
    let mut expanded = 0u64;
    let mut actions = Vec::new();
    while let Some(id) = frontier.pop_front() {
        expanded += 1;
        check_limits(limits, t0, v.states.len(), expanded)?;
        let g = v.g[id as usize];
        if g >= limits.max_depth {
            return Err(PlanError::DepthLimit {
                limit: limits.max_depth,
            });
        }
        actions.clear();
        let state = v.states[id as usize].clone();
        problem.for_each_valid_action(&state, |a| actions.push(a));
        for a in &actions {
            let mut next = state.clone();
            let outcome = problem.step(&mut next, a)?;
            let h = v.hash(&next);
            if v.find(h, &next).is_some() {
                continue;
            }
            let nid = v.insert(h, next, (id, *a), g + 1);
            if outcome.done {
                return Ok(Plan {
                    actions: v.path(nid),
                    optimal: true,
                    expanded,
                    stored: v.states.len(),
                    elapsed: t0.elapsed(),
                });
            }
            frontier.push_back(nid);
        }
    }
    Err(PlanError::NoPlan { expanded })
}

/// A* with the admissible [`Heuristic`]: an optimal plan. Nodes are re-opened when found
/// again with a shorter path, so optimality does not rely on the heuristic's consistency.
pub fn astar(problem: &Problem, start: &State, limits: &Limits) -> Result<Plan, PlanError> {
    weighted(problem, start, limits, 1, 1, true)
}

/// A fast, usually near-optimal plan: weighted A* (f = g + 3h). Not guaranteed optimal.
pub fn fast_plan(problem: &Problem, start: &State, limits: &Limits) -> Result<Plan, PlanError> {
    weighted(problem, start, limits, 3, 1, false)
}

/// The first action of a fast plan from `state`, or `None` when the goal already holds.
pub fn next_action(problem: &Problem, state: &State) -> Result<Option<Action>, PlanError> {
    let limits = Limits {
        max_states: 400_000,
        time: Some(Duration::from_secs(5)),
        max_depth: 400,
    };
    let plan = fast_plan(problem, state, &limits)?;
    Ok(plan.actions.first().copied())
}

fn weighted(
    problem: &Problem,
    start: &State,
    limits: &Limits,
    w_num: u32,
    w_den: u32,
    optimal: bool,
) -> Result<Plan, PlanError> {
    let t0 = Instant::now();
    let heur = Heuristic::new(problem);
    let mut v = Visited::new();
    let h0 = v.hash(start);
    v.insert(
        h0,
        start.clone(),
        (
            ROOT,
            Action {
                def: 0,
                args: [0; 6],
            },
        ),
        0,
    );
    // (f, h, insertion order) min-heap; ties go to the smaller h (deeper) and then FIFO.
    let mut open: BinaryHeap<Reverse<(u32, u32, u64, u32)>> = BinaryHeap::new();
    let mut seq = 0u64;
    let hs = heur.estimate(problem, start);
    open.push(Reverse((hs * w_num / w_den, hs, seq, 0)));
    let mut expanded = 0u64;
    let mut actions = Vec::new();
    while let Some(Reverse((f, h, _, id))) = open.pop() {
        let g = v.g[id as usize];
        if f != g + h * w_num / w_den {
            continue; // stale entry: the node was re-reached with a shorter path
        }
        if problem.is_goal(&v.states[id as usize]) {
            return Ok(Plan {
                actions: v.path(id),
                optimal,
                expanded,
                stored: v.states.len(),
                elapsed: t0.elapsed(),
            });
        }
        expanded += 1;
        check_limits(limits, t0, v.states.len(), expanded)?;
        if g >= limits.max_depth {
            continue;
        }
        actions.clear();
        let state = v.states[id as usize].clone();
        problem.for_each_valid_action(&state, |a| actions.push(a));
        for a in &actions {
            let mut next = state.clone();
            problem.step(&mut next, a)?;
            let hash = v.hash(&next);
            let ng = g + 1;
            let nid = match v.find(hash, &next) {
                Some(existing) => {
                    if v.g[existing as usize] <= ng {
                        continue;
                    }
                    v.g[existing as usize] = ng;
                    v.parent[existing as usize] = (id, *a);
                    existing
                }
                None => v.insert(hash, next, (id, *a), ng),
            };
            let nh = heur.estimate(problem, &v.states[nid as usize]);
            if nh == u32::MAX {
                continue; // dead end
            }
            seq += 1;
            open.push(Reverse((ng + nh * w_num / w_den, nh, seq, nid)));
        }
    }
    Err(PlanError::NoPlan { expanded })
}

/// Predicate ids the kitchen heuristic reads; `None` when the domain lacks one.
#[derive(Debug, Clone, Copy)]
struct Preds {
    item_at: u16,
    item_on: u16,
    atop: u16,
    clear: u16,
    has_item: u16,
    loc: u16,
    iscut: u16,
    iscooked: u16,
    iscooking: u16,
    isfried: u16,
    isfryable: u16,
    isfryableifcut: u16,
    isboard: u16,
    isstove: u16,
    isfryer: u16,
    addedto: u16,
    in_: u16,
    isboiling: u16,
    container_at: u16,
    has_container: u16,
}

/// What the goal asks of one item variable.
#[derive(Debug, Clone, Default)]
struct ItemRole {
    var: usize,
    /// `item_on(v, S)`: the stations S may be.
    on: Option<usize>,
    /// `atop(v, w)`: the variables w.
    atop: Vec<usize>,
    /// `item_at(v, S)`.
    at: Vec<usize>,
    /// The station variable of `item_on` / `item_at` (one per role in Robotouille goals).
    station_var: Option<usize>,
    /// `addedto(v, m)`.
    added: Option<usize>,
    cut: bool,
    cooked: bool,
    fried: bool,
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
    preds: Option<Preds>,
    roles: Vec<ItemRole>,
    /// Goal literals about containers and meals: (pred, vars).
    other: Vec<(u16, Vec<usize>)>,
    /// Variables per goal literal index, with their candidates.
    cands: Vec<Vec<ObjId>>,
    items: Vec<ObjId>,
    stations: Vec<ObjId>,
    /// Station variables that item roles refer to.
    station_vars: Vec<usize>,
    item_ty: u8,
    has_containers: bool,
    fallback_goal: Goal,
}

impl Heuristic {
    pub fn new(problem: &Problem) -> Self {
        let d = problem.domain();
        let p = |n: &str| d.pred_by_name.get(n).copied();
        let preds = (|| {
            Some(Preds {
                item_at: p("item_at")?,
                item_on: p("item_on")?,
                atop: p("atop")?,
                clear: p("clear")?,
                has_item: p("has_item")?,
                loc: p("loc")?,
                iscut: p("iscut")?,
                iscooked: p("iscooked")?,
                iscooking: p("iscooking")?,
                isfried: p("isfried")?,
                isfryable: p("isfryable")?,
                isfryableifcut: p("isfryableifcut")?,
                isboard: p("isboard")?,
                isstove: p("isstove")?,
                isfryer: p("isfryer")?,
                addedto: p("addedto")?,
                in_: p("in")?,
                isboiling: p("isboiling")?,
                container_at: p("container_at")?,
                has_container: p("has_container")?,
            })
        })();
        let goal = &problem.goal;
        let item_ty = d.type_index("item").unwrap_or(u8::MAX);
        let mut roles: Vec<ItemRole> = Vec::new();
        let mut other = Vec::new();
        if let Some(pr) = preds {
            for (v, var) in goal.vars.iter().enumerate() {
                let is_item = var
                    .candidates
                    .first()
                    .is_some_and(|&o| problem.objects[o as usize].ty == item_ty);
                if is_item {
                    roles.push(ItemRole {
                        var: v,
                        ..Default::default()
                    });
                }
            }
            for lit in &goal.lits {
                let role = roles.iter_mut().find(|r| r.var == lit.vars[0]);
                match role {
                    Some(r) if lit.pred == pr.item_on => r.on = Some(lit.vars[1]),
                    Some(r) if lit.pred == pr.atop => r.atop.push(lit.vars[1]),
                    Some(r) if lit.pred == pr.item_at => r.at.push(lit.vars[1]),
                    Some(r) if lit.pred == pr.addedto => r.added = Some(lit.vars[1]),
                    Some(r) if lit.pred == pr.iscut => r.cut = true,
                    Some(r) if lit.pred == pr.iscooked => r.cooked = true,
                    Some(r) if lit.pred == pr.isfried => r.fried = true,
                    Some(_) => {}
                    None => other.push((lit.pred, lit.vars.clone())),
                }
            }
        }
        let mut station_vars = Vec::new();
        for r in &mut roles {
            r.station_var = r.on.or_else(|| r.at.first().copied());
            if let Some(sv) = r.station_var {
                if !station_vars.contains(&sv) {
                    station_vars.push(sv);
                }
            }
        }
        let init = problem.initial_state();
        let station_ty = d.type_index("station").unwrap_or(u8::MAX);
        Self {
            preds,
            roles,
            other,
            cands: goal.vars.iter().map(|v| v.candidates.clone()).collect(),
            items: problem.objects_of_type(&init, item_ty).collect(),
            stations: problem.objects_of_type(&init, station_ty).collect(),
            station_vars,
            item_ty,
            has_containers: problem
                .domain()
                .type_index("container")
                .is_some_and(|t| !problem.type_range[t as usize].is_empty()),
            fallback_goal: goal.clone(),
        }
    }

    /// The lower bound for `state` (0 at the goal).
    pub fn estimate(&self, problem: &Problem, state: &State) -> u32 {
        let Some(pr) = self.preds else {
            return u32::from(!self.fallback_goal.holds(problem, state));
        };
        let get = |p: u16, args: &[ObjId]| state.get(problem.atom(p, args));
        let player = problem.objects_of_type(state, 2).next();
        let robot_at = player.and_then(|pl| {
            self.stations
                .iter()
                .copied()
                .find(|&s| get(pr.loc, &[pl, s]))
        });
        let held_item = player.and_then(|pl| {
            self.items
                .iter()
                .copied()
                .find(|&i| get(pr.has_item, &[pl, i]))
        });

        // Per-item facts.
        let n_obj = problem.objects.len();
        let mut station_of = vec![ObjId::MAX; n_obj];
        let mut below = vec![ObjId::MAX; n_obj];
        let mut bottom_on = vec![ObjId::MAX; n_obj];
        for &i in &self.items {
            for &s in &self.stations {
                if get(pr.item_at, &[i, s]) {
                    station_of[i as usize] = s;
                    if get(pr.item_on, &[i, s]) {
                        bottom_on[i as usize] = s;
                    }
                    break;
                }
            }
            if station_of[i as usize] != ObjId::MAX && bottom_on[i as usize] == ObjId::MAX {
                for &j in &self.items {
                    if j != i && get(pr.atop, &[i, j]) {
                        below[i as usize] = j;
                        break;
                    }
                }
            }
        }
        // Progress of running timers: cuts done per item, cook/fry ticks per item.
        let mut cuts_done = vec![0u8; n_obj];
        for e in &state.effects {
            let tree = &problem.domain.actions[e.action as usize].effects[e.tree as usize];
            let root = &tree.nodes[0];
            if root.kind == EffectKind::Repetitive && root.fx.iter().any(|l| l.pred == pr.iscut) {
                let arg = e.bind[root.param_slot as usize];
                if (arg as usize) < n_obj {
                    cuts_done[arg as usize] = cuts_done[arg as usize].max(e.nodes[0].counter);
                }
            }
        }

        let is_station_kind = |s: ObjId, kind: u16| s != ObjId::MAX && get(kind, &[s]);
        // Cost of bringing object `o` into `role`; `at_target` says whether its station
        // literal (item_on / item_at) holds for the station the goal variable is bound to.
        // Returns (cost, timing chain), or None when `o` can no longer play the role.
        let cost_of = |role: &ItemRole, o: ObjId, at_target: bool| -> Option<(u32, u32)> {
            let oi = o as usize;
            let held = held_item == Some(o);
            let st = station_of[oi];
            if let Some(m) = role.added {
                let done = self.cands[m]
                    .iter()
                    .any(|&w| problem.exists(state, w) && get(pr.addedto, &[o, w]));
                if done {
                    return Some((0, 0));
                }
            }
            if !held && st == ObjId::MAX {
                return None; // inside a pot: it never comes out
            }
            let mut final_ok = role.added.is_none() && st != ObjId::MAX && at_target;
            for &w in &role.atop {
                final_ok &= below[oi] != ObjId::MAX && self.cands[w].contains(&below[oi]);
            }
            let needs_final = role.added.is_some() || !final_ok;
            let mut actions = 0u32;
            let mut stops = 0u32;
            let mut first_stop_kind = None;
            let mut chain = 0u32;
            let mut cut_needed = role.cut && !get(pr.iscut, &[o]);
            if role.fried
                && !get(pr.isfried, &[o])
                && !get(pr.isfryable, &[o])
                && get(pr.isfryableifcut, &[o])
                && !get(pr.iscut, &[o])
            {
                cut_needed = true;
            }
            if cut_needed {
                actions += 3u32.saturating_sub(u32::from(cuts_done[oi]));
                if !is_station_kind(bottom_on[oi], pr.isboard) {
                    stops += 1;
                    first_stop_kind.get_or_insert(pr.isboard);
                }
            }
            if role.cooked && !get(pr.iscooked, &[o]) {
                let on_stove = is_station_kind(bottom_on[oi], pr.isstove);
                let cooking = get(pr.iscooking, &[o]);
                if !cooking {
                    actions += 1;
                }
                if !on_stove {
                    stops += 1;
                    first_stop_kind.get_or_insert(pr.isstove);
                }
                // Get it onto the stove, cook, three more ticks, then pick, move, place.
                chain = chain.max(
                    u32::from(!on_stove) * (u32::from(!held) + 2) + u32::from(!cooking) + 3 + 3,
                );
            }
            if role.fried && !get(pr.isfried, &[o]) {
                let on_fryer = is_station_kind(bottom_on[oi], pr.isfryer);
                actions += 1;
                if !on_fryer {
                    stops += 1;
                    first_stop_kind.get_or_insert(pr.isfryer);
                }
                chain = chain.max(u32::from(!on_fryer) * (u32::from(!held) + 2) + 1 + 3 + 3);
            }
            let intervals = stops + u32::from(needs_final);
            if intervals == 0 {
                return Some((actions, 0));
            }
            let picks = intervals - u32::from(held);
            // One move inside each interval, except a held item's first one when the robot
            // already stands at a station of the right kind.
            let mut moves = intervals;
            if held {
                let compatible = match (first_stop_kind, robot_at) {
                    (Some(kind), Some(r)) => get(kind, &[r]),
                    (None, Some(r)) => {
                        role.added.is_none()
                            && role
                                .station_var
                                .is_none_or(|sv| self.cands[sv].contains(&r))
                    }
                    _ => false,
                };
                if compatible {
                    moves -= 1;
                }
            }
            // The trailing +1 is the move between this object's intervals and another's.
            Some((actions + picks + intervals + moves + 1, chain))
        };
        let match_station = |role: &ItemRole, o: ObjId| {
            if role.on.is_some() {
                bottom_on[o as usize]
            } else {
                station_of[o as usize]
            }
        };
        let mut total: u32 = 0;
        let mut chain_max: u32 = 0;
        // Roles without a station variable: each takes its cheapest candidate.
        for role in self.roles.iter().filter(|r| r.station_var.is_none()) {
            let mut best: Option<(u32, u32)> = None;
            for &o in &self.cands[role.var] {
                if problem.objects[o as usize].ty != self.item_ty || !problem.exists(state, o) {
                    continue;
                }
                if let Some((c, ch)) = cost_of(role, o, true) {
                    if best.is_none_or(|(b, _)| c < b) {
                        best = Some((c, ch));
                    }
                }
            }
            let Some((c, ch)) = best else { return u32::MAX };
            total += c;
            chain_max = chain_max.max(ch);
        }
        // Roles sharing a station variable (the items of one stack): bind the station,
        // then each role takes its cheapest candidate given that station.
        for &sv in &self.station_vars {
            let mut best_t: Option<(u32, u32)> = None;
            for &t in &self.cands[sv] {
                let mut sum = 0u32;
                let mut ch_max = 0u32;
                let mut feasible = true;
                for role in self.roles.iter().filter(|r| r.station_var == Some(sv)) {
                    let mut best: Option<(u32, u32)> = None;
                    for &o in &self.cands[role.var] {
                        if problem.objects[o as usize].ty != self.item_ty
                            || !problem.exists(state, o)
                        {
                            continue;
                        }
                        if let Some((c, ch)) = cost_of(role, o, match_station(role, o) == t) {
                            if best.is_none_or(|(b, _)| c < b) {
                                best = Some((c, ch));
                            }
                        }
                    }
                    match best {
                        Some((c, ch)) => {
                            sum += c;
                            ch_max = ch_max.max(ch);
                        }
                        None => feasible = false,
                    }
                }
                if feasible && best_t.is_none_or(|(b, _)| sum < b) {
                    best_t = Some((sum, ch_max));
                }
            }
            let Some((c, ch)) = best_t else {
                return u32::MAX;
            };
            total += c;
            chain_max = chain_max.max(ch);
        }
        if total > 0 {
            total -= 1;
            // The first interval starts with a pick at the robot's station, or a move.
            let clear_here = robot_at.is_some_and(|r| {
                self.items
                    .iter()
                    .any(|&i| station_of[i as usize] == r && get(pr.clear, &[i]))
            });
            if held_item.is_none() && !self.has_containers && !clear_here {
                total += 1;
            }
        }
        // Containers and meals (soups).
        for (pred, vars) in &self.other {
            let sat = self.lit_satisfiable_now(problem, state, *pred, vars);
            if sat {
                continue;
            }
            if *pred == pr.in_ || *pred == pr.isboiling {
                total += 1; // a pour into the bowl, a boil
            } else if *pred == pr.container_at {
                total += 3; // pick, move, place the bowl
            }
        }
        let _ = pr.has_container;
        total.max(chain_max)
    }

    fn lit_satisfiable_now(
        &self,
        problem: &Problem,
        state: &State,
        pred: u16,
        vars: &[usize],
    ) -> bool {
        // Some combination of candidates makes the literal true (optimistic, non-injective).
        let mut args = [0 as ObjId; 3];
        fn rec(
            h: &Heuristic,
            problem: &Problem,
            state: &State,
            pred: u16,
            vars: &[usize],
            k: usize,
            args: &mut [ObjId; 3],
        ) -> bool {
            if k == vars.len() {
                return state.get(problem.atom(pred, &args[..k]));
            }
            for &c in &h.cands[vars[k]] {
                if !problem.exists(state, c) {
                    continue;
                }
                args[k] = c;
                if rec(h, problem, state, pred, vars, k + 1, args) {
                    return true;
                }
            }
            false
        }
        rec(self, problem, state, pred, vars, 0, &mut args)
    }
}
