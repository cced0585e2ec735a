//! What each goal item still needs: the state read once per estimate (where every item
//! is, the timers under way), and for every role the cost of each candidate object.

use super::goal::{ItemRole, KitchenGoal};
use crate::domain::{DELAYED_GOAL_TIME, EffectKind};
use crate::kitchen::KitchenPreds;
use crate::problem::{ObjId, Problem, State};

/// Per object slot, what [`KitchenGoal::read_scene`] finds (buffers reused between
/// estimates, each overwritten).
#[derive(Debug, Default)]
pub(super) struct ItemFacts {
    /// The station an item is at (`ObjId::MAX`: in hand or in a pot).
    station_of: Vec<ObjId>,
    /// The item directly below an item in a stack.
    below: Vec<ObjId>,
    /// The station an item is the bottom of a stack on.
    bottom_on: Vec<ObjId>,
    /// Items stacked above an item (read only when burial counts).
    n_above: Vec<u32>,
    cuts_done: Vec<u8>,
    /// Per item, 1 + the passive ticks of its cook / fry under way (0: none).
    cook_ticks: Vec<u8>,
    fry_ticks: Vec<u8>,
}

/// One state as the estimate reads it: the robot, what it holds, and the [`ItemFacts`].
pub(super) struct Scene<'a> {
    pub problem: &'a Problem,
    pub state: &'a State,
    pub pr: KitchenPreds,
    /// Extra steps per item stacked above one that still has to be picked up.
    pub burial: u32,
    pub robot_at: Option<ObjId>,
    pub held_item: Option<ObjId>,
    pub station_of: &'a [ObjId],
    pub below: &'a [ObjId],
    pub bottom_on: &'a [ObjId],
    pub n_above: &'a [u32],
    pub cuts_done: &'a [u8],
    pub cook_ticks: &'a [u8],
    pub fry_ticks: &'a [u8],
}

impl Scene<'_> {
    /// Whether the ground predicate `p(args)` holds.
    #[inline]
    pub fn get(&self, p: u16, args: &[ObjId]) -> bool {
        self.state.get(self.problem.atom(p, args))
    }

    /// Whether `s` is a station with the property `kind` (`isboard`, ...).
    #[inline]
    pub fn is_station_kind(&self, s: ObjId, kind: u16) -> bool {
        s != ObjId::MAX && self.get(kind, &[s])
    }
}

/// One candidate object for a role, with its precomputed costs.
#[derive(Debug, Clone, Copy)]
pub(super) struct RoleOption {
    pub obj: ObjId,
    /// Cost when the role's station literal holds for the bound station.
    pub at: u32,
    /// Cost when it does not.
    pub away: u32,
    /// The station the object sits on (for the role's literal), or `ObjId::MAX`.
    pub station: ObjId,
    pub chain: u32,
}

/// The processing an object still needs for its role (cuts, cook, fry).
struct Work {
    actions: u32,
    /// Pick-to-release intervals the processing needs (one per station it goes to).
    stops: u32,
    /// The kind of station of the first of them.
    first_stop_kind: Option<u16>,
    /// The timing chain of cooking and frying.
    chain: u32,
}

impl KitchenGoal {
    /// Reads `state` into `facts`: per item its station, the item below it and the station
    /// it is the bottom of, the items above it (with burial), and the progress of running
    /// timers.
    pub fn read_scene<'a>(
        &self,
        problem: &'a Problem,
        state: &'a State,
        pr: KitchenPreds,
        burial: u32,
        facts: &'a mut ItemFacts,
    ) -> Scene<'a> {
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
        let ItemFacts {
            station_of,
            below,
            bottom_on,
            n_above,
            cuts_done,
            cook_ticks,
            fry_ticks,
        } = facts;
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
        if burial > 0 {
            n_above.resize(n_obj, 0);
            for &i in &self.items {
                let mut x = below[i as usize];
                while x != ObjId::MAX {
                    n_above[x as usize] += 1;
                    x = below[x as usize];
                }
            }
        }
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
        Scene {
            problem,
            state,
            pr,
            burial,
            robot_at,
            held_item,
            station_of,
            below,
            bottom_on,
            n_above,
            cuts_done,
            cook_ticks,
            fry_ticks,
        }
    }

    /// Per role and candidate: cost when its station literal holds for the bound
    /// station, cost when it does not, the station that would make it hold, the chain.
    /// `None` when some role has no candidate left.
    pub fn role_options(&self, sc: &Scene<'_>, opts: &mut Vec<Vec<RoleOption>>) -> Option<()> {
        let match_station = |role: &ItemRole, o: ObjId| {
            if role.on.is_some() {
                sc.bottom_on[o as usize]
            } else {
                sc.station_of[o as usize]
            }
        };
        opts.resize_with(self.roles.len(), Vec::new);
        for (role, v) in self.roles.iter().zip(opts.iter_mut()) {
            v.clear();
            for &o in &self.cands[role.var] {
                if sc.problem.objects[o as usize].ty != self.item_ty
                    || !sc.problem.exists(sc.state, o)
                {
                    continue;
                }
                let Some((at, away, chain)) = self.cost_of(sc, role, o) else {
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
                return None;
            }
        }
        Some(())
    }

    /// Cost of bringing object `o` into `role` when its station literal (item_on /
    /// item_at) holds for the station the goal variable is bound to ("at") and when it
    /// does not ("away"), and the timing chain (of the "at" case). None when `o` can no
    /// longer play the role.
    fn cost_of(&self, sc: &Scene<'_>, role: &ItemRole, o: ObjId) -> Option<(u32, u32, u32)> {
        let pr = sc.pr;
        let oi = o as usize;
        let held = sc.held_item == Some(o);
        let st = sc.station_of[oi];
        if let Some(m) = role.added {
            let done = self.cands[m]
                .iter()
                .any(|&w| sc.problem.exists(sc.state, w) && sc.get(pr.addedto, &[o, w]));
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
            final_ok &= sc.below[oi] != ObjId::MAX && self.cands[w].contains(&sc.below[oi]);
        }
        let needs_final_at = role.added.is_some() || !final_ok;
        let Work {
            actions,
            stops,
            first_stop_kind,
            chain,
        } = work_left(sc, role, o, held);
        let buried = if sc.burial > 0 && !held {
            sc.burial * sc.n_above[oi]
        } else {
            0
        };
        let compatible = held && self.first_move_free(sc, role, first_stop_kind);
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
    }

    /// One move inside each interval, except a held item's first one when the robot
    /// already stands at a station of the right kind: whether that is so.
    fn first_move_free(
        &self,
        sc: &Scene<'_>,
        role: &ItemRole,
        first_stop_kind: Option<u16>,
    ) -> bool {
        match (first_stop_kind, sc.robot_at) {
            (Some(kind), Some(r)) => sc.get(kind, &[r]),
            (None, Some(r)) if role.added.is_some() => {
                // Adding happens where a pot stands.
                self.container_ty.is_some_and(|t| {
                    sc.problem
                        .objects_of_type(sc.state, t)
                        .any(|c| sc.get(sc.pr.container_at, &[c, r]))
                })
            }
            (None, Some(r)) => role
                .station_var
                .is_none_or(|sv| self.cands[sv].contains(&r)),
            _ => false,
        }
    }
}

/// The cuts, cook and fry `o` still needs for `role`, with the stations they take it to
/// and their timing chain.
fn work_left(sc: &Scene<'_>, role: &ItemRole, o: ObjId, held: bool) -> Work {
    let pr = sc.pr;
    let get = |p: u16, args: &[ObjId]| sc.get(p, args);
    let oi = o as usize;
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
        actions += 3u32.saturating_sub(u32::from(sc.cuts_done[oi]));
        if !sc.is_station_kind(sc.bottom_on[oi], pr.isboard) {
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
            1 + u32::from(!sc.robot_at.is_some_and(|r| get(kind, &[r])))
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
        let on_stove = sc.is_station_kind(sc.bottom_on[oi], pr.isstove);
        let started = sc.cook_ticks[oi] > 0 || get(pr.iscooking, &[o]);
        if !started {
            actions += 1;
        }
        if !on_stove {
            stops += 1;
            first_stop_kind.get_or_insert(pr.isstove);
        }
        chain = chain.max(timed(on_stove, pr.isstove, sc.cook_ticks[oi]));
    }
    if role.fried && !get(pr.isfried, &[o]) {
        let on_fryer = sc.is_station_kind(sc.bottom_on[oi], pr.isfryer);
        if sc.fry_ticks[oi] == 0 {
            actions += 1;
        }
        if !on_fryer {
            stops += 1;
            first_stop_kind.get_or_insert(pr.isfryer);
        }
        chain = chain.max(timed(on_fryer, pr.isfryer, sc.fry_ticks[oi]));
    }
    Work {
        actions,
        stops,
        first_stop_kind,
        chain,
    }
}
