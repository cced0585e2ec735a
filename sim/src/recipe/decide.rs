//! The next step of the recipe: the goal's stacks level by level, what to do with the
//! item in hand, processing, with the soups and containers when the stacks wait.

use super::moves::Decision;
use super::{NO, Recipe, Role};
use crate::kitchen::KitchenPreds;
use crate::problem::{Action, ObjId, Problem, State};

/// The next level of a stack: the role that goes there, the item it goes onto (`NO`: the
/// station itself) and the station.
struct Next {
    role: usize,
    onto: ObjId,
    table: ObjId,
}

impl Recipe {
    /// The next step of the recipe under `b` (goal variable → object).
    pub(super) fn decide(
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

impl<'a> Decision<'a> {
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
}
