//! Soups, and the moves between intervals: the pot's fill, boil and pour, the bowl's
//! placement, and the correction of the one move per object that the item costs count
//! (for the first interval, the free changes and the containers' intervals).

use super::goal::{ItemRole, KitchenGoal};
use super::stacks::Scene;
use crate::domain::{DELAYED_GOAL_TIME, EffectKind, EffectTree};
use crate::kitchen::KitchenPreds;
use crate::problem::{ActiveEffect, ObjId, Problem, State};

/// A soup goal as one state stands.
struct SoupScene<'s, 'a> {
    sc: &'s Scene<'a>,
    /// `Some` when the goal pours (`in(water, bowl)`): whether that already holds.
    poured: Option<bool>,
    bowl_vars: Vec<usize>,
    water_vars: Vec<usize>,
    wants_boiling: bool,
    boiling: bool,
    containers: Vec<ObjId>,
    held_container: Option<ObjId>,
    /// The boil under way, with its ticks: it needs no second boil action, only time.
    boil_ticks: Option<u32>,
}

impl SoupScene<'_, '_> {
    fn get(&self, p: u16, args: &[ObjId]) -> bool {
        self.sc.get(p, args)
    }

    /// The special-effect tree of an effect under way.
    fn tree_of(&self, e: &ActiveEffect) -> &EffectTree {
        &self.sc.problem.domain.actions[e.action as usize].effects[e.tree as usize]
    }
}

/// Passive ticks already counted by the delayed node of an effect.
fn ticks(tree: &EffectTree, e: &ActiveEffect) -> u32 {
    tree.nodes
        .iter()
        .zip(&e.nodes)
        .filter(|(n, _)| n.kind == EffectKind::Delayed)
        .map(|(_, st)| u32::from(st.counter))
        .max()
        .unwrap_or(0)
}

/// What one pot's fill and boil still take.
struct PotWork {
    /// Actions still to take.
    c: u32,
    /// The timing chain: steps no plan can overlap.
    chain: u32,
    /// It goes onto a sink or a stove first, so the pour needs a pick (and a move).
    moved: bool,
    /// Its interval before the fill is still to come.
    prefill: bool,
    held: bool,
    at: Option<ObjId>,
}

impl KitchenGoal {
    /// What the soups add to the item costs, and their timing chain (see
    /// [`KitchenGoal::soup_cost`]); `None` when the soup can no longer be made.
    pub fn soup_and_moves(&self, sc: &Scene<'_>) -> Option<(i64, u32)> {
        let (held_first, here_first) = self.first_interval(sc);
        let added_left = self.adds_left(sc.problem, sc.state, sc.held_item, sc.station_of);
        self.soup_cost(sc, held_first, here_first, added_left)
    }

    /// Whether the first interval can be an item's without a move: one in hand, and one
    /// clear at the robot's station, that is a goal candidate (another item's interval is
    /// one more object). `.1`: the same while the pot still has to be fetched for its
    /// fill, when an item that can only go into it cannot go first either (its add comes
    /// after the pot's run, so it would take two runs).
    fn first_interval(&self, sc: &Scene<'_>) -> ((bool, bool), (bool, bool)) {
        let pr = sc.pr;
        let add_locked = |i: ObjId| {
            let b = sc.bottom_on[i as usize];
            self.roles
                .iter()
                .filter(|r| self.cands[r.var].contains(&i))
                .all(|r| {
                    r.added.is_some()
                        && !(r.cut && !sc.get(pr.iscut, &[i]) && !sc.is_station_kind(b, pr.isboard))
                        && !(r.cooked
                            && !sc.get(pr.iscooked, &[i])
                            && !sc.is_station_kind(b, pr.isstove))
                        && (!r.fried || sc.get(pr.isfried, &[i]))
                })
        };
        let first_item = |i: ObjId| {
            let cand = self.roles.iter().any(|r| self.cands[r.var].contains(&i));
            (cand, cand && !add_locked(i))
        };
        let held_first = sc.held_item.map_or((false, false), first_item);
        let mut here_first = (false, false);
        if let Some(r) = sc.robot_at {
            for &i in &self.items {
                if sc.station_of[i as usize] == r && sc.get(pr.clear, &[i]) {
                    let f = first_item(i);
                    here_first = (here_first.0 || f.0, here_first.1 || f.1);
                }
            }
        }
        (held_first, here_first)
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
    fn soup_cost(
        &self,
        sc: &Scene<'_>,
        held_first: (bool, bool),
        here_first: (bool, bool),
        adds: u32,
    ) -> Option<(i64, u32)> {
        let s = self.soup_scene(sc);
        let (mut cost, bowl_open, bowl_first) = self.bowl_cost(&s);
        // A held container that has no interval to come counts as nothing: its interval
        // is one more object and one more free change.
        let nonpot_first = |prefill: bool| {
            let (held, here) = if prefill {
                (held_first.1, here_first.1)
            } else {
                (held_first.0, here_first.0)
            };
            held || (s.held_container.is_none() && here) || bowl_first
        };
        let mut soup_chain = 0u32;
        let mut pot_moves = i64::MIN;
        if s.poured == Some(true) {
            if !self.poured_soup_alive(&s) {
                return None;
            }
        } else if s.poured == Some(false) {
            let (best, moves, best_chain) = self.best_pot(&s, adds, &nonpot_first)?;
            pot_moves = moves;
            cost += best - pot_moves;
            soup_chain = best_chain;
        }
        if pot_moves == i64::MIN {
            // No pot run to come.
            pot_moves = -i64::from(nonpot_first(false));
        }
        Some((cost + i64::from(bowl_open) + pot_moves, soup_chain))
    }

    /// Reads the soup literals of the goal and the containers of `sc`.
    fn soup_scene<'s, 'a>(&self, sc: &'s Scene<'a>) -> SoupScene<'s, 'a> {
        let (problem, state, pr) = (sc.problem, sc.state, sc.pr);
        let get = |p: u16, args: &[ObjId]| sc.get(p, args);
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
        let mut s = SoupScene {
            sc,
            poured,
            bowl_vars,
            water_vars,
            wants_boiling,
            boiling,
            containers,
            held_container,
            boil_ticks: None,
        };
        s.boil_ticks = state
            .effects
            .iter()
            .filter(|e| {
                s.tree_of(e)
                    .nodes
                    .iter()
                    .any(|n| n.fx.iter().any(|l| l.pred == pr.isboiling))
            })
            .map(|e| ticks(s.tree_of(e), e))
            .max();
        s
    }

    /// The bowl: pick, move, place (or place, after a move, when in hand). Returns its
    /// cost, whether it has to move, and whether its interval can come first without a
    /// move.
    fn bowl_cost(&self, s: &SoupScene<'_, '_>) -> (i64, bool, bool) {
        let (problem, state, pr, robot_at) = (s.sc.problem, s.sc.state, s.sc.pr, s.sc.robot_at);
        let mut cost = 0i64;
        let mut bowl_open = false;
        let mut bowl_first = false;
        for (pred, vars) in &self.other {
            if *pred == pr.container_at && !self.lit_satisfiable_now(problem, state, *pred, vars) {
                bowl_open = true;
                let bowl_held = s
                    .held_container
                    .is_some_and(|c| self.cands[vars[0]].contains(&c));
                if bowl_held {
                    // Place it, after a move unless already at a possible station.
                    let here = robot_at.is_some_and(|r| self.cands[vars[1]].contains(&r));
                    cost += 1 + i64::from(!here);
                    bowl_first = true;
                } else {
                    // Pick, move, place the bowl; first put down a pot in hand.
                    cost += 3 + i64::from(s.held_container.is_some() && s.poured == Some(true));
                    bowl_first |= s.held_container.is_none()
                        && robot_at.is_some_and(|r| {
                            self.cands[vars[0]]
                                .iter()
                                .any(|&b| s.get(pr.container_at, &[b, r]))
                        });
                }
            }
        }
        (cost, bowl_open, bowl_first)
    }

    /// After the pour: whether the soup can still be made.
    fn poured_soup_alive(&self, s: &SoupScene<'_, '_>) -> bool {
        let (problem, state, pr) = (s.sc.problem, s.sc.state, s.sc.pr);
        let unadded = self
            .roles
            .iter()
            .any(|r| r.added.is_some() && !self.role_done_added(problem, state, pr, r));
        // Nothing adds to a bowl; a second soup needs an empty bowl to be poured into.
        let empty_bowl = s
            .bowl_vars
            .iter()
            .flat_map(|&v| self.cands[v].iter())
            .any(|&b| s.get(pr.container_empty, &[b]));
        // A boil under way goes on with the water in the bowl once the pot is back
        // on its stove (the effect is bound to the water): not a dead end.
        let boil_pending = s.boil_ticks.is_some();
        !(((s.wants_boiling && !s.boiling && !boil_pending) || unadded) && !empty_bowl)
    }

    /// Before the pour: over the pots, the least of the actions still to take plus the
    /// moves between the pot's runs and the other intervals, with those moves and the
    /// least timing chain; `None` without a pot.
    fn best_pot(
        &self,
        s: &SoupScene<'_, '_>,
        adds: u32,
        nonpot_first: &dyn Fn(bool) -> bool,
    ) -> Option<(i64, i64, u32)> {
        let (problem, state, pr, robot_at) = (s.sc.problem, s.sc.state, s.sc.pr, s.sc.robot_at);
        let meals: Vec<ObjId> = s
            .water_vars
            .iter()
            .flat_map(|&v| self.cands[v].iter().copied())
            .filter(|&m| problem.exists(state, m))
            .collect();
        let pots: Vec<ObjId> = s
            .containers
            .iter()
            .copied()
            .filter(|&c| s.get(pr.ispot, &[c]))
            .collect();
        let mut best = i64::MAX;
        let mut best_chain = u32::MAX;
        let mut pot_moves = i64::MIN;
        for &p in &pots {
            let PotWork {
                mut c,
                chain,
                moved,
                prefill,
                held,
                at,
            } = self.pot_work(s, p, &meals);
            // The pour: hold the pot at the bowl's station.
            c += 1;
            if !held || moved {
                c += 1; // pick the pot up
            }
            let bowl_here = robot_at.is_some_and(|r| {
                s.bowl_vars
                    .iter()
                    .flat_map(|&v| self.cands[v].iter())
                    .any(|&b| s.get(pr.container_at, &[b, r]))
            });
            // Picked where it stands, the pot pours at the bowl's station, another.
            if !held || moved || !bowl_here {
                c += 1; // move to the bowl
            }
            // Pot runs still to come: the pour's, and the one before the fill when
            // an add is still to come, which no add can precede.
            let pre = u32::from(prefill && adds > 0);
            let runs = 1 + pre;
            let pot_first = held || (s.held_container.is_none() && at.is_some() && at == robot_at);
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
        Some((best, pot_moves, best_chain))
    }

    /// What pot `p`'s fill and boil still take, water in `meals`.
    fn pot_work(&self, s: &SoupScene<'_, '_>, p: ObjId, meals: &[ObjId]) -> PotWork {
        let (pr, robot_at) = (s.sc.pr, s.sc.robot_at);
        let get = |p: u16, args: &[ObjId]| s.get(p, args);
        let at_kind = |kind: u16| robot_at.is_some_and(|r| get(kind, &[r]));
        let held = s.held_container == Some(p);
        let at = self
            .stations
            .iter()
            .copied()
            .find(|&st| get(pr.container_at, &[p, st]));
        let on = |kind: Option<u16>| at.is_some_and(|st| kind.is_some_and(|k| get(k, &[st])));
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
        // The fill under way for the pot, with its ticks.
        let fill_ticks =
            s.sc.state
                .effects
                .iter()
                .filter(|e| {
                    let tree = s.tree_of(e);
                    tree.nodes
                        .iter()
                        .any(|n| matches!(n.kind, EffectKind::Creation { .. }))
                        && e.bind[tree.nodes[0].param_slot as usize] == p
                })
                .map(|e| ticks(s.tree_of(e), e))
                .max();
        let sink = Some(pr.issink);
        let delay = u32::from(DELAYED_GOAL_TIME);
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
            if s.wants_boiling {
                // From the sink to a stove, then boil.
                c += 3 + 1;
                chain += 3 + delay + 3;
                moved = true;
            }
        } else if s.wants_boiling && !s.boiling {
            if !on(Some(pr.isstove)) {
                c += relocate(pr.isstove);
                chain += relocate(pr.isstove);
                moved = true;
            }
            match s.boil_ticks {
                None => {
                    c += 1;
                    chain += delay;
                }
                // Placing it back on the stove is then one of the ticks.
                Some(t) => chain += (delay - t.min(delay)).saturating_sub(u32::from(moved)),
            }
            chain += if held && !moved { 1 } else { 3 };
        }
        if !s.wants_boiling {
            chain = 0;
        }
        PotWork {
            c,
            chain,
            moved,
            prefill,
            held,
            at,
        }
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
            h: &KitchenGoal,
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
