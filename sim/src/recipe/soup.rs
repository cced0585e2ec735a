//! Soups and containers: the pot filled at a sink, boiled on a stove, the ingredients
//! added, the soup poured into the bowl on its table; carrying containers where they go.

use super::NO;
use super::moves::Decision;
use crate::problem::{Action, ObjId};

impl<'a> Decision<'a> {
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

    pub(super) fn added(&self, x: ObjId) -> bool {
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

    pub(super) fn add_to_soup(&self, x: ObjId) -> Option<Action> {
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
    pub(super) fn soup_step(&self, late: bool) -> Option<Action> {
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
    pub(super) fn container_step(&self) -> Option<Action> {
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
