//! Where everything is in one state: the robot, what it holds, each item's station and
//! the items below and above it, each container's station.

use super::{NO, Recipe};
use crate::kitchen::KitchenPreds;
use crate::problem::{ObjId, Problem, State};

/// Where everything is in one state.
pub(super) struct World<'a> {
    /// The kitchen's items and containers (the recipe's lists).
    pub(super) items: &'a [ObjId],
    pub(super) containers: &'a [ObjId],
    pub(super) robot: ObjId,
    pub(super) at: ObjId,
    pub(super) held: ObjId,
    pub(super) held_container: ObjId,
    /// Per object slot: the station an item is at, the item below it, the item above it.
    pub(super) station_of: Vec<ObjId>,
    pub(super) below: Vec<ObjId>,
    pub(super) above: Vec<ObjId>,
    /// Per object slot: the station a container stands on.
    pub(super) container_at: Vec<ObjId>,
    /// Items the goal binding uses (a parked item must not bury them).
    pub(super) needed: Vec<ObjId>,
    /// Which of the recipe's variants decides (see [`Recipe::plan`]).
    pub(super) variant: u8,
    /// Station kinds (board, stove, fryer) some goal item still has to be processed on.
    pub(super) kinds_needed: Vec<u16>,
    /// Goal items standing alone on a station that processes them (or is about to).
    pub(super) working: Vec<ObjId>,
    /// Goal items that still have to be cut, cooked or fried.
    pub(super) unready: Vec<ObjId>,
    /// Stations those items are headed for: where they stand alone on the right kind, else
    /// the first free station of that kind.
    pub(super) targets: Vec<ObjId>,
}

impl Recipe {
    pub(super) fn world(&self, problem: &Problem, state: &State, pr: KitchenPreds) -> World<'_> {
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
}

impl World<'_> {
    /// A goal item stands alone on `s` and is (or is about to be) processed there.
    #[inline]
    pub(super) fn at_work(&self, s: ObjId) -> bool {
        let x = self.bottom_at(s);
        x != NO && self.working.contains(&x)
    }

    /// Whether the pile on `s` holds any of `items`.
    #[inline]
    pub(super) fn pile_holds(&self, s: ObjId, items: &[ObjId]) -> bool {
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
    #[inline]
    pub(super) fn pile_above(&self, x: ObjId) -> u32 {
        let mut n = 0;
        let mut y = self.above[x as usize];
        while y != NO {
            n += 1;
            y = self.above[y as usize];
        }
        n
    }

    /// The item directly on station `s` (the bottom of its pile).
    #[inline]
    pub(super) fn bottom_at(&self, s: ObjId) -> ObjId {
        self.items
            .iter()
            .copied()
            .find(|&i| self.station_of[i as usize] == s && self.below[i as usize] == NO)
            .unwrap_or(NO)
    }

    #[inline]
    pub(super) fn top_of_pile(&self, x: ObjId) -> ObjId {
        let mut t = x;
        while self.above[t as usize] != NO {
            t = self.above[t as usize];
        }
        t
    }

    #[inline]
    pub(super) fn station_free(&self, s: ObjId) -> bool {
        self.bottom_at(s) == NO
            && !self
                .containers
                .iter()
                .any(|&c| self.container_at[c as usize] == s)
    }
}
