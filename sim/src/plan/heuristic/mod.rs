//! The kitchen heuristic: an admissible lower bound on the steps to the goal (for A*), and
//! an inadmissible variant for the fast planner's lookahead.

use std::sync::{Mutex, TryLockError};

use crate::domain::{DELAYED_GOAL_TIME, EffectKind, TypeIdx};
use crate::kitchen::KitchenPreds;
use crate::problem::{Goal, ObjId, Problem, State};

/// One candidate object for a role, with its precomputed costs.
#[derive(Debug, Clone, Copy)]
struct RoleOption {
    obj: ObjId,
    /// Cost when the role's station literal holds for the bound station.
    at: u32,
    /// Cost when it does not.
    away: u32,
    /// The station the object sits on (for the role's literal), or `ObjId::MAX`.
    station: ObjId,
    chain: u32,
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
    /// `clear(v)`: the top of its stack.
    top: bool,
}

/// What binding a station variable to one station implies for the roles on it.
#[derive(Debug, Clone, Default)]
struct StationFacts {
    station: ObjId,
    /// The item directly on the station may be the stack's bottom (or no bottom is asked).
    well_founded: bool,
    /// Some role on this station still has to bring an item there.
    needs_arrival: bool,
    /// Items at the station that sit above an item which has to leave.
    blocked: Vec<ObjId>,
}

/// A role's option with its cost for one binding of the role's station variable.
#[derive(Debug, Clone, Copy)]
struct Cand {
    obj: ObjId,
    cost: u32,
}

/// What the binding search reads.
struct Tables<'a> {
    facts: &'a [Vec<StationFacts>],
    /// Per role, one row of [`Cand`]s per choice of its station variable (one row when
    /// it has none), the rows of a role next to each other.
    rows: &'a [Cand],
    /// Per role: its first row's start and the row length.
    row_at: &'a [(usize, usize)],
    /// Per station variable, (bound, choice) in increasing order, where the bound sums
    /// the cheapest option under that choice of each role referring to the variable.
    choice_lb: &'a [Vec<(u32, usize)>],
}

/// Buffers [`Heuristic::estimate`] reuses between calls (each call overwrites them), so
/// that an evaluation does not allocate.
#[derive(Debug, Default)]
struct Scratch {
    station_of: Vec<ObjId>,
    below: Vec<ObjId>,
    bottom_on: Vec<ObjId>,
    n_above: Vec<u32>,
    cuts_done: Vec<u8>,
    /// Per item, 1 + the passive ticks of its cook / fry under way (0: none).
    cook_ticks: Vec<u8>,
    fry_ticks: Vec<u8>,
    opts: Vec<Vec<RoleOption>>,
    sv_choices: Vec<Vec<ObjId>>,
    facts: Vec<Vec<StationFacts>>,
    rows: Vec<Cand>,
    row_at: Vec<(usize, usize)>,
    /// Per role group, per binding of its station variables: its least cost once computed.
    memo: Vec<Vec<Option<u32>>>,
    choice_lb: Vec<Vec<(u32, usize)>>,
    binding: Vec<usize>,
    /// Objects in use by the assignment being built.
    taken: Vec<bool>,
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
    roles: Vec<ItemRole>,
    /// Goal literals about containers and meals: (pred, vars).
    other: Vec<(u16, Vec<usize>)>,
    /// Variables per goal literal index, with their candidates.
    cands: Vec<Vec<ObjId>>,
    items: Vec<ObjId>,
    stations: Vec<ObjId>,
    /// Station variables that item roles refer to.
    station_vars: Vec<usize>,
    /// Role indices per goal-variable kind group (bound injectively).
    role_groups: Vec<Vec<usize>>,
    /// Per group, the positions in `station_vars` its roles refer to (its assignment
    /// depends on the station binding only through these).
    group_svs: Vec<Vec<usize>>,
    item_ty: u8,
    fallback_goal: Goal,
    /// Extra steps counted per item stacked above an item that still has to be picked up
    /// (0 keeps the bound admissible; see [`Heuristic::for_lookahead`]).
    burial: u32,
    /// Per role, the position of its station variable in `station_vars`.
    role_sv: Vec<Option<usize>>,
    /// Per station variable (as in `station_vars`), the roles referring to it.
    sv_roles: Vec<Vec<usize>>,
    /// Atom bits of `item_at(i, s)` and `item_on(i, s)`, row `i` of `items`, column `s`
    /// of `stations`; of `atop(i, j)`, row `i` and column `j` of `items`.
    item_at_bit: Vec<usize>,
    item_on_bit: Vec<usize>,
    atop_bit: Vec<usize>,
    container_ty: Option<TypeIdx>,
    scratch: Mutex<Scratch>,
}

impl Heuristic {
    pub fn new(problem: &Problem) -> Self {
        let d = problem.domain();
        let preds = KitchenPreds::of(d);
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
                    Some(r) if lit.pred == pr.clear => r.top = true,
                    Some(_) => {}
                    None => other.push((lit.pred, lit.vars.clone())),
                }
            }
        }
        let mut station_vars = Vec::new();
        for r in &mut roles {
            r.station_var = r.on.or_else(|| r.at.first().copied());
            if let Some(sv) = r.station_var
                && !station_vars.contains(&sv)
            {
                station_vars.push(sv);
            }
        }
        let role_groups: Vec<Vec<usize>> = {
            let mut g: Vec<(usize, Vec<usize>)> = Vec::new();
            for (ri, r) in roles.iter().enumerate() {
                let group = goal.vars[r.var].group;
                match g.iter_mut().find(|(k, _)| *k == group) {
                    Some((_, v)) => v.push(ri),
                    None => g.push((group, vec![ri])),
                }
            }
            g.into_iter().map(|(_, v)| v).collect()
        };
        let group_svs: Vec<Vec<usize>> = role_groups
            .iter()
            .map(|g| {
                let mut v: Vec<usize> = Vec::new();
                for &ri in g {
                    if let Some(k) = roles[ri]
                        .station_var
                        .and_then(|sv| station_vars.iter().position(|&x| x == sv))
                        && !v.contains(&k)
                    {
                        v.push(k);
                    }
                }
                v
            })
            .collect();
        let role_sv: Vec<Option<usize>> = roles
            .iter()
            .map(|r| {
                r.station_var
                    .and_then(|sv| station_vars.iter().position(|&x| x == sv))
            })
            .collect();
        let sv_roles = station_vars
            .iter()
            .map(|&sv| {
                (0..roles.len())
                    .filter(|&ri| roles[ri].station_var == Some(sv))
                    .collect()
            })
            .collect();
        let init = problem.initial_state();
        let station_ty = d.type_index("station").unwrap_or(u8::MAX);
        let items: Vec<ObjId> = problem.objects_of_type(&init, item_ty).collect();
        let stations: Vec<ObjId> = problem.objects_of_type(&init, station_ty).collect();
        let (mut item_at_bit, mut item_on_bit, mut atop_bit) = (Vec::new(), Vec::new(), Vec::new());
        if let Some(pr) = preds {
            for &i in &items {
                for &s in &stations {
                    item_at_bit.push(problem.atom(pr.item_at, &[i, s]));
                    item_on_bit.push(problem.atom(pr.item_on, &[i, s]));
                }
                for &j in &items {
                    atop_bit.push(problem.atom(pr.atop, &[i, j]));
                }
            }
        }
        Self {
            role_sv,
            sv_roles,
            item_at_bit,
            item_on_bit,
            atop_bit,
            container_ty: d.type_index("container"),
            scratch: Mutex::default(),
            group_svs,
            preds,
            roles,
            other,
            cands: goal.vars.iter().map(|v| v.candidates.clone()).collect(),
            items,
            stations,
            role_groups,
            station_vars,
            item_ty,
            fallback_goal: goal.clone(),
            burial: 0,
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

    fn estimate_with(
        &self,
        problem: &Problem,
        state: &State,
        pr: KitchenPreds,
        sc: &mut Scratch,
    ) -> u32 {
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
        let Scratch {
            station_of,
            below,
            bottom_on,
            n_above,
            cuts_done,
            cook_ticks,
            fry_ticks,
            opts,
            sv_choices,
            facts,
            rows,
            row_at,
            memo,
            choice_lb,
            binding,
            taken,
        } = sc;

        // Per-item facts, read through the atom bits precomputed per (item, station) and
        // (item, item).
        let n_obj = problem.objects.len();
        let (ns, ni) = (self.stations.len(), self.items.len());
        for v in [&mut *station_of, &mut *below, &mut *bottom_on] {
            v.clear();
            v.resize(n_obj, ObjId::MAX);
        }
        for (ii, &i) in self.items.iter().enumerate() {
            let row = ii * ns..(ii + 1) * ns;
            let on_row = &self.item_on_bit[row.clone()];
            for ((&s, &at), &on) in self.stations.iter().zip(&self.item_at_bit[row]).zip(on_row) {
                if state.get(at) {
                    station_of[i as usize] = s;
                    if state.get(on) {
                        bottom_on[i as usize] = s;
                    }
                    break;
                }
            }
            if station_of[i as usize] != ObjId::MAX && bottom_on[i as usize] == ObjId::MAX {
                let atop_row = &self.atop_bit[ii * ni..(ii + 1) * ni];
                for (&j, &bit) in self.items.iter().zip(atop_row) {
                    if j != i && state.get(bit) {
                        below[i as usize] = j;
                        break;
                    }
                }
            }
        }
        n_above.clear();
        if self.burial > 0 {
            n_above.resize(n_obj, 0);
            for &i in &self.items {
                let mut x = below[i as usize];
                while x != ObjId::MAX {
                    n_above[x as usize] += 1;
                    x = below[x as usize];
                }
            }
        }
        let (station_of, below, bottom_on, n_above) =
            (&*station_of, &*below, &*bottom_on, &*n_above);
        // Progress of running timers: cuts done per item, cook/fry ticks per item.
        for v in [&mut *cuts_done, &mut *cook_ticks, &mut *fry_ticks] {
            v.clear();
            v.resize(n_obj, 0);
        }
        for e in &state.effects {
            let tree = &problem.domain.actions[e.action as usize].effects[e.tree as usize];
            let root = &tree.nodes[0];
            let arg = e.bind[root.param_slot as usize] as usize;
            if arg >= n_obj {
                continue;
            }
            if root.kind == EffectKind::Repetitive && root.fx.iter().any(|l| l.pred == pr.iscut) {
                cuts_done[arg] = cuts_done[arg].max(e.nodes[0].counter);
            }
            // A delayed effect (under a condition) that makes the item cooked or fried.
            for (n, st) in tree.nodes.iter().zip(&e.nodes) {
                if n.kind != EffectKind::Delayed {
                    continue;
                }
                let ticks = st.counter.saturating_add(1);
                if n.fx.iter().any(|l| l.pred == pr.iscooked) {
                    cook_ticks[arg] = cook_ticks[arg].max(ticks);
                }
                if n.fx.iter().any(|l| l.pred == pr.isfried) {
                    fry_ticks[arg] = fry_ticks[arg].max(ticks);
                }
            }
        }
        let (cuts_done, cook_ticks, fry_ticks) = (&*cuts_done, &*cook_ticks, &*fry_ticks);

        let is_station_kind = |s: ObjId, kind: u16| s != ObjId::MAX && get(kind, &[s]);
        // Cost of bringing object `o` into `role` when its station literal (item_on /
        // item_at) holds for the station the goal variable is bound to ("at") and when it
        // does not ("away"), and the timing chain (of the "at" case). None when `o` can no
        // longer play the role.
        let cost_of = |role: &ItemRole, o: ObjId| -> Option<(u32, u32, u32)> {
            let oi = o as usize;
            let held = held_item == Some(o);
            let st = station_of[oi];
            if let Some(m) = role.added {
                let done = self.cands[m]
                    .iter()
                    .any(|&w| problem.exists(state, w) && get(pr.addedto, &[o, w]));
                if done {
                    return Some((0, 0, 0));
                }
            }
            if !held && st == ObjId::MAX {
                return None; // inside a pot: it never comes out
            }
            // Away from the target the final placement is always still needed.
            let mut final_ok = role.added.is_none() && st != ObjId::MAX;
            for &w in &role.atop {
                final_ok &= below[oi] != ObjId::MAX && self.cands[w].contains(&below[oi]);
            }
            let needs_final_at = role.added.is_some() || !final_ok;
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
            // A delayed effect needs `delay` passive ticks with the item in place, the step
            // that starts it included; one under way has counted `ticks - 1` of them (and
            // is not started again: the item only has to be back in place). Onto the
            // station: pick, move, place (in hand: a move unless there, and the place,
            // which ticks when the effect is under way); after the ticks: pick, move, place.
            let delay = u32::from(DELAYED_GOAL_TIME);
            let timed = |on: bool, kind: u16, ticks: u8| {
                let onto = if on {
                    0
                } else if held {
                    1 + u32::from(!robot_at.is_some_and(|r| get(kind, &[r])))
                } else {
                    3
                };
                let left = if ticks == 0 {
                    delay
                } else {
                    (delay + 1 - u32::from(ticks).min(delay)).saturating_sub(u32::from(!on))
                };
                onto + left + 3
            };
            if role.cooked && !get(pr.iscooked, &[o]) {
                let on_stove = is_station_kind(bottom_on[oi], pr.isstove);
                let started = cook_ticks[oi] > 0 || get(pr.iscooking, &[o]);
                if !started {
                    actions += 1;
                }
                if !on_stove {
                    stops += 1;
                    first_stop_kind.get_or_insert(pr.isstove);
                }
                chain = chain.max(timed(on_stove, pr.isstove, cook_ticks[oi]));
            }
            if role.fried && !get(pr.isfried, &[o]) {
                let on_fryer = is_station_kind(bottom_on[oi], pr.isfryer);
                if fry_ticks[oi] == 0 {
                    actions += 1;
                }
                if !on_fryer {
                    stops += 1;
                    first_stop_kind.get_or_insert(pr.isfryer);
                }
                chain = chain.max(timed(on_fryer, pr.isfryer, fry_ticks[oi]));
            }
            let buried = if self.burial > 0 && !held {
                self.burial * n_above[oi]
            } else {
                0
            };
            // One move inside each interval, except a held item's first one when the robot
            // already stands at a station of the right kind.
            let compatible = held
                && match (first_stop_kind, robot_at) {
                    (Some(kind), Some(r)) => get(kind, &[r]),
                    (None, Some(r)) if role.added.is_some() => {
                        // Adding happens where a pot stands.
                        self.container_ty.is_some_and(|t| {
                            problem
                                .objects_of_type(state, t)
                                .any(|c| get(pr.container_at, &[c, r]))
                        })
                    }
                    (None, Some(r)) => role
                        .station_var
                        .is_none_or(|sv| self.cands[sv].contains(&r)),
                    _ => false,
                };
            let cost = |intervals: u32| {
                if intervals == 0 {
                    return actions;
                }
                let picks = intervals - u32::from(held);
                let moves = intervals - u32::from(compatible);
                // The trailing +1 is the move between this object's intervals and another's.
                actions + picks + intervals + moves + 1 + buried
            };
            let intervals_at = stops + u32::from(needs_final_at);
            let chain_at = if intervals_at == 0 { 0 } else { chain };
            Some((cost(intervals_at), cost(stops + 1), chain_at))
        };
        let match_station = |role: &ItemRole, o: ObjId| {
            if role.on.is_some() {
                bottom_on[o as usize]
            } else {
                station_of[o as usize]
            }
        };
        // Per role and candidate: cost when its station literal holds for the bound
        // station, cost when it does not, the station that would make it hold, the chain.
        opts.resize_with(self.roles.len(), Vec::new);
        for (role, v) in self.roles.iter().zip(opts.iter_mut()) {
            v.clear();
            for &o in &self.cands[role.var] {
                if problem.objects[o as usize].ty != self.item_ty || !problem.exists(state, o) {
                    continue;
                }
                let Some((at, away, chain)) = cost_of(role, o) else {
                    continue;
                };
                let (away, station) = if role.station_var.is_some() {
                    (away, match_station(role, o))
                } else {
                    (at, ObjId::MAX)
                };
                v.push(RoleOption {
                    obj: o,
                    at,
                    away,
                    station,
                    chain,
                });
            }
            if v.is_empty() {
                return u32::MAX;
            }
        }
        let opts = &*opts;
        // Station variables: only stations where some candidate already sits can make a
        // difference; every other station is one representative `ObjId::MAX`.
        sv_choices.resize_with(self.station_vars.len(), Vec::new);
        for ((&sv, on_roles), c) in self
            .station_vars
            .iter()
            .zip(&self.sv_roles)
            .zip(sv_choices.iter_mut())
        {
            c.clear();
            for &ri in on_roles {
                for o in &opts[ri] {
                    if o.station != ObjId::MAX
                        && self.cands[sv].contains(&o.station)
                        && !c.contains(&o.station)
                    {
                        c.push(o.station);
                    }
                }
            }
            if self.cands[sv].len() > c.len() {
                c.push(ObjId::MAX);
            }
        }
        // What each possible binding of each station variable implies.
        facts.resize_with(self.station_vars.len(), Vec::new);
        for (((&sv, on_roles), choices), per) in self
            .station_vars
            .iter()
            .zip(&self.sv_roles)
            .zip(sv_choices.iter())
            .zip(facts.iter_mut())
        {
            per.resize_with(choices.len(), Default::default);
            for (f, &t) in per.iter_mut().zip(choices) {
                f.station = t;
                f.well_founded = true;
                f.needs_arrival = false;
                f.blocked.clear();
                if t == ObjId::MAX {
                    continue;
                }
                let bottom = self
                    .items
                    .iter()
                    .copied()
                    .find(|&i| bottom_on[i as usize] == t);
                if let Some(bi) = on_roles.iter().find(|&&ri| self.roles[ri].on == Some(sv)) {
                    f.well_founded = bottom.is_none_or(|b| opts[*bi].iter().any(|o| o.obj == b));
                }
                // An item must leave t when every binding uses it (its kind has no
                // spare candidates) and no role can leave it at t as it is.
                let settled = |x: ObjId| {
                    let must_be_used = self.role_groups.iter().any(|g| {
                        opts[g[0]].iter().any(|o| o.obj == x) && opts[g[0]].len() <= g.len()
                    });
                    if !must_be_used {
                        return true;
                    }
                    on_roles.iter().any(|&ri| {
                        opts[ri]
                            .iter()
                            .any(|o| o.obj == x && o.station == t && o.at == 0)
                    })
                };
                for &i in &self.items {
                    if station_of[i as usize] != t {
                        continue;
                    }
                    let mut x = below[i as usize];
                    while x != ObjId::MAX {
                        if !settled(x) {
                            f.blocked.push(i);
                            break;
                        }
                        x = below[x as usize];
                    }
                }
                f.needs_arrival = on_roles.iter().any(|&ri| {
                    !self.roles[ri].top && !opts[ri].iter().any(|o| o.station == t && o.at == 0)
                });
            }
        }
        let facts = &*facts;
        // The binding search reads, per role and choice of its station variable, each
        // option's cost with the station literal already decided.
        rows.clear();
        row_at.clear();
        for ((role, o), sv) in self.roles.iter().zip(opts).zip(&self.role_sv) {
            row_at.push((rows.len(), o.len()));
            let Some(k) = *sv else {
                rows.extend(o.iter().map(|o| Cand {
                    obj: o.obj,
                    cost: o.at,
                }));
                continue;
            };
            for f in &facts[k] {
                rows.extend(o.iter().map(|o| {
                    let at_target = f.station != ObjId::MAX
                        && o.station == f.station
                        && (f.well_founded || role.on.is_some())
                        && !(role.top && f.needs_arrival)
                        && !f.blocked.contains(&o.obj);
                    Cand {
                        obj: o.obj,
                        cost: if at_target { o.at } else { o.away },
                    }
                }));
            }
        }
        // Cheapest first, for the assignment search's pruning.
        for (ri, &(start, len)) in row_at.iter().enumerate() {
            let n_rows = self.role_sv[ri].map_or(1, |k| facts[k].len());
            for r in rows[start..start + n_rows * len].chunks_mut(len) {
                r.sort_unstable_by_key(|c| c.cost);
            }
        }
        // One memo slot per binding of a group's station variables (mixed radix), for the
        // groups that do not depend on every station variable.
        memo.resize_with(self.role_groups.len(), Vec::new);
        for (m, svs) in memo.iter_mut().zip(&self.group_svs) {
            m.clear();
            if svs.len() < self.station_vars.len() {
                m.resize(svs.iter().map(|&k| facts[k].len()).product(), None);
            }
        }
        binding.clear();
        binding.resize(self.station_vars.len(), usize::MAX);
        taken.clear();
        taken.resize(n_obj, false);
        // The timing chain: the least over bindings of the largest over groups, where a
        // group's least chain does not depend on the binding.
        let mut chain_max = 0;
        for group in &self.role_groups {
            let mut g_chain = u32::MAX;
            self.group_chain(opts, group, taken, 0, &mut g_chain);
            if g_chain == u32::MAX {
                return u32::MAX; // no assignment under any binding
            }
            chain_max = chain_max.max(g_chain);
        }
        // The binding search's bound: each role's cheapest option under the choice of
        // its station variable (roles without one add a constant).
        let row_min = |ri: usize, ci: usize| {
            let (start, len) = row_at[ri];
            rows[start + ci * len].cost
        };
        let mut lb = 0;
        for (ri, sv) in self.role_sv.iter().enumerate() {
            if sv.is_none() {
                lb += row_min(ri, 0);
            }
        }
        choice_lb.resize_with(self.station_vars.len(), Vec::new);
        for ((c, on_roles), per) in choice_lb.iter_mut().zip(&self.sv_roles).zip(facts) {
            c.clear();
            c.extend(
                (0..per.len()).map(|ci| (on_roles.iter().map(|&ri| row_min(ri, ci)).sum(), ci)),
            );
            c.sort_unstable();
            let Some(&(least, _)) = c.first() else {
                return u32::MAX; // a station variable without candidates
            };
            lb += least;
        }
        let tables = Tables {
            facts,
            rows,
            row_at,
            choice_lb,
        };
        let mut best_total = u32::MAX;
        self.search_stations(&tables, 0, lb, binding, memo, taken, &mut best_total);
        if best_total == u32::MAX {
            return u32::MAX;
        }
        // `best_total` counts one move after every object's intervals (the `+1` of
        // `cost_of`); `soup_cost` corrects that count for the first interval, the free
        // transitions and the containers' intervals (see there).
        // Whether the first interval can be an item's without a move: one in hand or clear
        // at the robot's station that is a goal candidate (another item's interval is one
        // more object). `.1`: the same while the pot still has to be fetched for its fill,
        // when an item that can only go into it cannot go first either (its add comes
        // after the pot's run, so it would take two runs).
        let add_locked = |i: ObjId| {
            let b = bottom_on[i as usize];
            self.roles
                .iter()
                .filter(|r| self.cands[r.var].contains(&i))
                .all(|r| {
                    r.added.is_some()
                        && !(r.cut && !get(pr.iscut, &[i]) && !is_station_kind(b, pr.isboard))
                        && !(r.cooked && !get(pr.iscooked, &[i]) && !is_station_kind(b, pr.isstove))
                        && (!r.fried || get(pr.isfried, &[i]))
                })
        };
        let first_item = |i: ObjId| {
            let cand = self.roles.iter().any(|r| self.cands[r.var].contains(&i));
            (cand, cand && !add_locked(i))
        };
        let held_first = held_item.map_or((false, false), first_item);
        let mut here_first = (false, false);
        if let Some(r) = robot_at {
            for &i in &self.items {
                if station_of[i as usize] == r && get(pr.clear, &[i]) {
                    let f = first_item(i);
                    here_first = (here_first.0 || f.0, here_first.1 || f.1);
                }
            }
        }
        let added_left = self.adds_left(problem, state, held_item, station_of);
        match self.soup_cost(
            problem, state, pr, robot_at, held_first, here_first, added_left,
        ) {
            None => u32::MAX,
            Some((c, soup_chain)) => {
                let total = (i64::from(best_total) + c).max(0) as u32;
                total.max(chain_max).max(soup_chain)
            }
        }
    }

    /// An upper bound on the adds of goal items still to come: the add roles, at most
    /// one per candidate still outside a pot.
    fn adds_left(
        &self,
        problem: &Problem,
        state: &State,
        held_item: Option<ObjId>,
        station_of: &[ObjId],
    ) -> u32 {
        let add_roles: Vec<&ItemRole> = self.roles.iter().filter(|r| r.added.is_some()).collect();
        if add_roles.is_empty() {
            return 0;
        }
        let outside = self
            .items
            .iter()
            .filter(|&&i| {
                problem.exists(state, i)
                    && (held_item == Some(i) || station_of[i as usize] != ObjId::MAX)
                    && add_roles.iter().any(|r| self.cands[r.var].contains(&i))
            })
            .count();
        (add_roles.len().min(outside)) as u32
    }

    /// Lower bound for the pot and bowl work of a soup goal (`in(water, bowl)`,
    /// `isboiling(water)`, `container_at(bowl, table)`) plus the correction of the moves
    /// between intervals that `best_total` counts, and a timing chain of the pot; `None`
    /// when the soup can no longer be made (poured before boiling, or before every
    /// ingredient was added).
    ///
    /// Moves between intervals. From now on, the plan's intervals (pick to release; a
    /// held object's interval is under way) form a sequence over objects. A station holds
    /// one item stack or one container, so after a release at a station the only thing to
    /// pick there is what was just released, except after adding an item into a pot,
    /// where that pot can be picked. So every change of object needs a move except (a)
    /// from an add to a pick of the pot it went into, and (b) into the first interval when
    /// its object is in hand or at the robot's station. With `L` objects (the goal items
    /// with an interval, which `best_total` counts once each, the bowl when it has to
    /// move, and one per run of pot intervals), the moves outside intervals are at least
    /// `L - F` for `F` the free changes: (a) needs an add into the pot still to come and a
    /// pot run after it, (b) one change. Every extra object or pot run adds one to `L` and
    /// at most one to `F`, so the least counts of runs and adds bound it from below.
    #[allow(clippy::too_many_arguments)]
    fn soup_cost(
        &self,
        problem: &Problem,
        state: &State,
        pr: KitchenPreds,
        robot_at: Option<ObjId>,
        held_first: (bool, bool),
        here_first: (bool, bool),
        adds: u32,
    ) -> Option<(i64, u32)> {
        let get = |p: u16, args: &[ObjId]| state.get(problem.atom(p, args));
        let at_kind = |kind: u16| robot_at.is_some_and(|r| get(kind, &[r]));
        let mut cost = 0i64;
        let mut poured = None;
        let mut bowl_vars = Vec::new();
        let mut water_vars = Vec::new();
        let mut wants_boiling = false;
        for (pred, vars) in &self.other {
            if *pred == pr.in_ && vars.len() == 2 {
                water_vars.push(vars[0]);
                bowl_vars.push(vars[1]);
                poured = Some(self.lit_satisfiable_now(problem, state, *pred, vars));
            } else if *pred == pr.isboiling {
                wants_boiling = true;
            }
        }
        let boiling = self.other.iter().any(|(pred, vars)| {
            *pred == pr.isboiling && self.lit_satisfiable_now(problem, state, *pred, vars)
        });
        let player = problem.objects_of_type(state, 2).next();
        let containers: Vec<ObjId> = problem
            .domain()
            .type_index("container")
            .map(|t| problem.objects_of_type(state, t).collect())
            .unwrap_or_default();
        let held_container = player.and_then(|pl| {
            containers
                .iter()
                .copied()
                .find(|&c| get(pr.has_container, &[pl, c]))
        });
        // The bowl: pick, move, place (or place, after a move, when in hand).
        let mut bowl_open = false;
        let mut bowl_first = false;
        for (pred, vars) in &self.other {
            if *pred == pr.container_at && !self.lit_satisfiable_now(problem, state, *pred, vars) {
                bowl_open = true;
                let bowl_held = held_container.is_some_and(|c| self.cands[vars[0]].contains(&c));
                if bowl_held {
                    // Place it, after a move unless already at a possible station.
                    let here = robot_at.is_some_and(|r| self.cands[vars[1]].contains(&r));
                    cost += 1 + i64::from(!here);
                    bowl_first = true;
                } else {
                    // Pick, move, place the bowl; first put down a pot in hand.
                    cost += 3 + i64::from(held_container.is_some() && poured == Some(true));
                    bowl_first |= held_container.is_none()
                        && robot_at.is_some_and(|r| {
                            self.cands[vars[0]]
                                .iter()
                                .any(|&b| get(pr.container_at, &[b, r]))
                        });
                }
            }
        }
        // A held container that has no interval to come counts as nothing: its interval
        // is one more object and one more free change.
        let nonpot_first = |prefill: bool| {
            let (held, here) = if prefill {
                (held_first.1, here_first.1)
            } else {
                (held_first.0, here_first.0)
            };
            held || (held_container.is_none() && here) || bowl_first
        };
        let tree_of = |e: &crate::problem::ActiveEffect| {
            &problem.domain.actions[e.action as usize].effects[e.tree as usize]
        };
        // Passive ticks already counted by the delayed node of an effect.
        let ticks = |e: &crate::problem::ActiveEffect| {
            let tree = tree_of(e);
            tree.nodes
                .iter()
                .zip(&e.nodes)
                .filter(|(n, _)| n.kind == EffectKind::Delayed)
                .map(|(_, st)| u32::from(st.counter))
                .max()
                .unwrap_or(0)
        };
        // The boil under way, with its ticks: it needs no second boil action, only time.
        let boil_ticks = state
            .effects
            .iter()
            .filter(|e| {
                tree_of(e)
                    .nodes
                    .iter()
                    .any(|n| n.fx.iter().any(|l| l.pred == pr.isboiling))
            })
            .map(&ticks)
            .max();
        let mut soup_chain = 0u32;
        let mut pot_moves = i64::MIN;
        if poured == Some(true) {
            let unadded = self
                .roles
                .iter()
                .any(|r| r.added.is_some() && !self.role_done_added(problem, state, pr, r));
            // Nothing adds to a bowl; a second soup needs an empty bowl to be poured into.
            let empty_bowl = bowl_vars
                .iter()
                .flat_map(|&v| self.cands[v].iter())
                .any(|&b| get(pr.container_empty, &[b]));
            // A boil under way goes on with the water in the bowl once the pot is back
            // on its stove (the effect is bound to the water): not a dead end.
            let boil_pending = boil_ticks.is_some();
            if ((wants_boiling && !boiling && !boil_pending) || unadded) && !empty_bowl {
                return None;
            }
        } else if poured == Some(false) {
            let meals: Vec<ObjId> = water_vars
                .iter()
                .flat_map(|&v| self.cands[v].iter().copied())
                .filter(|&m| problem.exists(state, m))
                .collect();
            let pots: Vec<ObjId> = containers
                .iter()
                .copied()
                .filter(|&c| get(pr.ispot, &[c]))
                .collect();
            let station_of = |c: ObjId| {
                self.stations
                    .iter()
                    .copied()
                    .find(|&s| get(pr.container_at, &[c, s]))
            };
            // The fill under way for pot `c`, with its ticks.
            let filling = |c: ObjId| {
                state
                    .effects
                    .iter()
                    .filter(|e| {
                        let tree = tree_of(e);
                        tree.nodes
                            .iter()
                            .any(|n| matches!(n.kind, EffectKind::Creation { .. }))
                            && e.bind[tree.nodes[0].param_slot as usize] == c
                    })
                    .map(&ticks)
                    .max()
            };
            let sink = Some(pr.issink);
            let delay = u32::from(DELAYED_GOAL_TIME);
            let mut best = i64::MAX;
            let mut best_chain = u32::MAX;
            for &p in &pots {
                let held = held_container == Some(p);
                let at = station_of(p);
                let on = |kind: Option<u16>| at.is_some_and(|s| kind.is_some_and(|k| get(k, &[s])));
                // Pick, move, place; in hand, the place after a move unless already at a
                // station of the kind.
                let relocate = |kind: u16| {
                    if held {
                        1 + u32::from(!at_kind(kind))
                    } else {
                        3
                    }
                };
                let has_water = meals.iter().any(|&m| get(pr.in_, &[m, p]));
                let fill_ticks = filling(p);
                let mut c = 0u32;
                let mut moved = false;
                // Its interval before the fill: no add can come before it (adds need
                // water), so it is a pot run of its own when an add is still to come.
                let prefill = !has_water && fill_ticks.is_none() && !on(sink);
                // The timing chain: steps no plan can overlap. A delayed effect needs
                // `delay` steps with the pot in place, counting the step that starts it;
                // the pot is not in place while held, so the pour's pick, move and pour
                // come on top.
                let mut chain = 0u32;
                if !has_water {
                    if fill_ticks.is_none() {
                        c += 1;
                        if !on(sink) {
                            c += relocate(pr.issink);
                            chain += relocate(pr.issink);
                            moved = true;
                        }
                    }
                    chain += delay - fill_ticks.unwrap_or(0);
                    if wants_boiling {
                        // From the sink to a stove, then boil.
                        c += 3 + 1;
                        chain += 3 + delay + 3;
                        moved = true;
                    }
                } else if wants_boiling && !boiling {
                    if !on(Some(pr.isstove)) {
                        c += relocate(pr.isstove);
                        chain += relocate(pr.isstove);
                        moved = true;
                    }
                    match boil_ticks {
                        None => {
                            c += 1;
                            chain += delay;
                        }
                        // Placing it back on the stove is then one of the ticks.
                        Some(t) => chain += (delay - t.min(delay)).saturating_sub(u32::from(moved)),
                    }
                    chain += if held && !moved { 1 } else { 3 };
                }
                if !wants_boiling {
                    chain = 0;
                }
                // The pour: hold the pot at the bowl's station.
                c += 1;
                if !held || moved {
                    c += 1; // pick the pot up
                }
                let bowl_here = robot_at.is_some_and(|r| {
                    bowl_vars
                        .iter()
                        .flat_map(|&v| self.cands[v].iter())
                        .any(|&b| get(pr.container_at, &[b, r]))
                });
                // Picked where it stands, the pot pours at the bowl's station, another.
                if !held || moved || !bowl_here {
                    c += 1; // move to the bowl
                }
                // Pot runs still to come: the pour's, and the one before the fill when
                // an add is still to come, which no add can precede.
                let pre = u32::from(prefill && adds > 0);
                let runs = 1 + pre;
                let pot_first =
                    held || (held_container.is_none() && at.is_some() && at == robot_at);
                let free = if nonpot_first(pre == 1) {
                    1 + (runs - pre).min(adds)
                } else if pot_first {
                    1 + (runs - 1).min(adds)
                } else {
                    (runs - pre).min(adds)
                };
                let m = i64::from(runs) - i64::from(free);
                if i64::from(c) + m < best {
                    best = i64::from(c) + m;
                    pot_moves = m;
                }
                best_chain = best_chain.min(chain);
            }
            if best == i64::MAX {
                return None;
            }
            cost += best - pot_moves;
            soup_chain = best_chain;
        }
        if pot_moves == i64::MIN {
            // No pot run to come.
            pot_moves = -i64::from(nonpot_first(false));
        }
        Some((cost + i64::from(bowl_open) + pot_moves, soup_chain))
    }

    fn role_done_added(
        &self,
        problem: &Problem,
        state: &State,
        pr: KitchenPreds,
        role: &ItemRole,
    ) -> bool {
        let Some(m) = role.added else { return true };
        self.cands[role.var].iter().any(|&o| {
            self.cands[m]
                .iter()
                .any(|&w| problem.exists(state, w) && state.get(problem.atom(pr.addedto, &[o, w])))
        })
    }

    /// Branch and bound over the bindings of the station variables from `k` on for the
    /// least sum of the groups' cheapest assignments. `lb` is the bound of the binding so
    /// far: every role's cheapest option summed, for the unbound variables the least
    /// over their choices (`best` stays `u32::MAX` when there is no binding).
    #[allow(clippy::too_many_arguments)]
    fn search_stations(
        &self,
        t: &Tables<'_>,
        k: usize,
        lb: u32,
        binding: &mut [usize],
        memo: &mut [Vec<Option<u32>>],
        taken: &mut [bool],
        best: &mut u32,
    ) {
        if k == t.facts.len() {
            // The exact cost is the bound plus what injectivity adds, group by group.
            let mut sum = lb;
            for (gi, group) in self.role_groups.iter().enumerate() {
                let svs = &self.group_svs[gi];
                let excess = if svs.len() == binding.len() {
                    // Depends on the whole binding: no other leaf can reuse it.
                    self.group_excess(t, group, binding, taken)
                } else {
                    // Depends only on the binding of its own station variables: compute
                    // it once per such binding.
                    let key = svs
                        .iter()
                        .fold(0, |acc, &sv| acc * t.facts[sv].len() + binding[sv]);
                    *memo[gi][key]
                        .get_or_insert_with(|| self.group_excess(t, group, binding, taken))
                };
                sum += excess;
                if sum >= *best {
                    return;
                }
            }
            *best = sum;
            return;
        }
        // Without the least choice of this variable, the bound of the rest.
        let lb = lb - t.choice_lb[k][0].0;
        for &(c_lb, ci) in &t.choice_lb[k] {
            if lb + c_lb >= *best {
                break; // the choices are in increasing order of their bounds
            }
            let station = t.facts[k][ci].station;
            if station != ObjId::MAX && (0..k).any(|j| t.facts[j][binding[j]].station == station) {
                continue;
            }
            binding[k] = ci;
            self.search_stations(t, k + 1, lb + c_lb, binding, memo, taken, best);
        }
        binding[k] = usize::MAX;
    }

    /// The role's options with their costs under `binding`, cheapest first.
    fn row<'t>(&self, t: &Tables<'t>, ri: usize, binding: &[usize]) -> &'t [Cand] {
        let (start, len) = t.row_at[ri];
        let start = start + self.role_sv[ri].map_or(0, |sv| binding[sv] * len);
        &t.rows[start..start + len]
    }

    /// What injectivity adds to the group's cost under `binding`: the cheapest injective
    /// assignment of its roles to objects (one exists, see `group_chain`) less the sum of
    /// every role's cheapest option.
    fn group_excess(
        &self,
        t: &Tables<'_>,
        group: &[usize],
        binding: &[usize],
        taken: &mut [bool],
    ) -> u32 {
        // Nothing when the cheapest options are different objects.
        let mut lb = 0;
        let mut distinct = true;
        for &ri in group {
            let c = self.row(t, ri, binding)[0];
            lb += c.cost;
            distinct &= !std::mem::replace(&mut taken[c.obj as usize], true);
        }
        for &ri in group {
            taken[self.row(t, ri, binding)[0].obj as usize] = false;
        }
        if distinct {
            return 0;
        }
        let mut best = u32::MAX;
        self.assign_sum(t, group, binding, taken, 0, lb, &mut best);
        best - lb
    }

    /// Branch and bound over the roles of `group` in order; `rest` sums the cheapest
    /// options of these roles.
    #[allow(clippy::too_many_arguments)]
    fn assign_sum(
        &self,
        t: &Tables<'_>,
        group: &[usize],
        binding: &[usize],
        taken: &mut [bool],
        sum: u32,
        rest: u32,
        best: &mut u32,
    ) {
        let Some((&ri, group)) = group.split_first() else {
            *best = (*best).min(sum);
            return;
        };
        let row = self.row(t, ri, binding);
        let rest = rest - row[0].cost;
        for c in row {
            if sum + c.cost + rest >= *best {
                break; // the rest of the row costs no less
            }
            if taken[c.obj as usize] {
                continue;
            }
            taken[c.obj as usize] = true;
            self.assign_sum(t, group, binding, taken, sum + c.cost, rest, best);
            taken[c.obj as usize] = false;
        }
    }

    /// The smallest timing chain over the injective assignments of the group's roles to
    /// objects (`u32::MAX` when there is none). Unlike the cost it does not depend on the
    /// station binding.
    fn group_chain(
        &self,
        opts: &[Vec<RoleOption>],
        group: &[usize],
        taken: &mut [bool],
        chain: u32,
        best: &mut u32,
    ) {
        let Some((&ri, rest)) = group.split_first() else {
            *best = (*best).min(chain);
            return;
        };
        for o in &opts[ri] {
            let c = chain.max(o.chain);
            if c >= *best || taken[o.obj as usize] {
                continue;
            }
            taken[o.obj as usize] = true;
            self.group_chain(opts, rest, taken, c, best);
            taken[o.obj as usize] = false;
        }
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
