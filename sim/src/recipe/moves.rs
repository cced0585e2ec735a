//! One decision's context (the state, the world in it, the binding) and the basic moves
//! the recipe's steps are made of: going somewhere, fetching, parking what is in hand,
//! bringing an item alone onto a station, processing it.

use super::world::World;
use super::{NO, Recipe, Role};
use crate::kitchen::KitchenPreds;
use crate::problem::{Action, ObjId, Problem, State};

/// Everything one decision reads: the state, where everything is in it, and the binding
/// it decides under.
pub(super) struct Decision<'a> {
    pub(super) recipe: &'a Recipe,
    pub(super) problem: &'a Problem,
    pub(super) state: &'a State,
    pub(super) pr: KitchenPreds,
    pub(super) w: World<'a>,
    /// Goal variable → object.
    pub(super) b: &'a [ObjId],
    /// The stations of the goal's stacks and bowls.
    pub(super) reserved: Vec<ObjId>,
}

impl<'a> Decision<'a> {
    /// The context, before [`Decision::note_work`]. It is returned as is and checked by
    /// the caller: the world is large, and moving it in and out of an `Option` costs.
    #[inline]
    pub(super) fn new(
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
    pub(super) fn holds(&self, pred: u16, args: &[ObjId]) -> bool {
        self.state.get(self.problem.atom(pred, args))
    }

    // What each role still needs before it can go to its place. These run for every role
    // in every decision; inlined, they cost what the closures they replaced did.
    #[inline(always)]
    pub(super) fn needs_cut(&self, r: &Role, o: ObjId) -> bool {
        let pr = self.pr;
        (r.cut && !self.holds(pr.iscut, &[o]))
            || (r.fried
                && !self.holds(pr.isfried, &[o])
                && !self.holds(pr.isfryable, &[o])
                && self.holds(pr.isfryableifcut, &[o])
                && !self.holds(pr.iscut, &[o]))
    }

    #[inline]
    pub(super) fn needs_cook(&self, r: &Role, o: ObjId) -> bool {
        r.cooked && !self.holds(self.pr.iscooked, &[o]) && !self.holds(self.pr.iscooking, &[o])
    }

    #[inline]
    pub(super) fn cooking(&self, r: &Role, o: ObjId) -> bool {
        r.cooked && !self.holds(self.pr.iscooked, &[o]) && self.holds(self.pr.iscooking, &[o])
    }

    #[inline(always)]
    pub(super) fn frying(&self, r: &Role, o: ObjId) -> bool {
        r.fried && !self.holds(self.pr.isfried, &[o]) && self.running("fry", o)
    }

    #[inline]
    pub(super) fn needs_fry(&self, r: &Role, o: ObjId) -> bool {
        r.fried && !self.holds(self.pr.isfried, &[o]) && !self.frying(r, o)
    }

    #[inline(always)]
    pub(super) fn ready(&self, r: &Role, o: ObjId) -> bool {
        !self.needs_cut(r, o)
            && (!r.cooked || self.holds(self.pr.iscooked, &[o]))
            && (!r.fried || self.holds(self.pr.isfried, &[o]))
    }

    /// Whether a timed effect of action `name` on `obj` is under way (repeating the action
    /// would start it over).
    pub(super) fn running(&self, name: &str, obj: ObjId) -> bool {
        self.state.effects.iter().any(|e| {
            self.problem.domain.actions[e.action as usize].name == name && e.bind.contains(&obj)
        })
    }

    /// The valid action named `name` whose objects include all of `objs`.
    pub(super) fn find(&self, name: &str, objs: &[ObjId]) -> Option<Action> {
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

    pub(super) fn move_to(&self, s: ObjId) -> Option<Action> {
        self.find("move", &[self.w.at, s])
    }

    /// One step towards holding `x`: free the hand, go there, clear what lies on it, take it.
    pub(super) fn fetch(&self, x: ObjId) -> Option<Action> {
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
    pub(super) fn park(&self) -> Option<Action> {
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
    pub(super) fn bring_alone(&self, x: ObjId, kind: u16) -> Option<Action> {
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
    pub(super) fn process(&self, x: ObjId, kind: u16, action: &str) -> Option<Action> {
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

    pub(super) fn fetch_container(&self, c: ObjId) -> Option<Action> {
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
}
