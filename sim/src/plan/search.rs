//! The searches: exhaustive breadth-first search, A* and weighted A* over the kitchen
//! [`Heuristic`], and enforced hill climbing; with the arena of visited states that the
//! fast planner's lookahead shares.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::hash::BuildHasher;
use std::time::{Duration, Instant};

use hashbrown::HashTable;
use rustc_hash::FxBuildHasher;

use super::heuristic::Heuristic;
use crate::error::PlanError;
use crate::problem::{Action, Problem, State};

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
pub(super) struct Visited {
    pub(super) states: Vec<State>,
    pub(super) hashes: Vec<u64>,
    pub(super) parent: Vec<(u32, Action)>,
    pub(super) g: Vec<u32>,
    table: HashTable<u32>,
    hasher: FxBuildHasher,
}

pub(super) const ROOT: u32 = u32::MAX;

impl Visited {
    pub(super) fn new() -> Self {
        Self {
            states: Vec::new(),
            hashes: Vec::new(),
            parent: Vec::new(),
            g: Vec::new(),
            table: HashTable::new(),
            hasher: FxBuildHasher,
        }
    }

    #[inline]
    pub(super) fn hash(&self, s: &State) -> u64 {
        self.hasher.hash_one(s)
    }

    #[inline]
    pub(super) fn find(&self, hash: u64, s: &State) -> Option<u32> {
        self.table
            .find(hash, |&id| self.states[id as usize] == *s)
            .copied()
    }

    pub(super) fn insert(&mut self, hash: u64, s: State, parent: (u32, Action), g: u32) -> u32 {
        let id = self.states.len() as u32;
        self.states.push(s);
        self.hashes.push(hash);
        self.parent.push(parent);
        self.g.push(g);
        let hashes = &self.hashes;
        self.table.insert_unique(hash, id, |&i| hashes[i as usize]);
        id
    }

    /// Records that `s` is reachable with cost `g` through `parent`: `None` when it was
    /// already known as cheap, else its id and whether it is new (a known state gets the
    /// cheaper path).
    pub(super) fn reach(
        &mut self,
        hash: u64,
        s: State,
        parent: (u32, Action),
        g: u32,
    ) -> Option<(u32, bool)> {
        match self.find(hash, &s) {
            Some(existing) if self.g[existing as usize] <= g => None,
            Some(existing) => {
                self.g[existing as usize] = g;
                self.parent[existing as usize] = parent;
                Some((existing, false))
            }
            None => Some((self.insert(hash, s, parent, g), true)),
        }
    }

    pub(super) fn path(&self, mut id: u32) -> Vec<Action> {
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
    if expanded.is_multiple_of(1024)
        && let Some(t) = limits.time
        && start.elapsed() > t
    {
        return Err(PlanError::TimeLimit {
            millis: start.elapsed().as_millis() as u64,
            expanded,
        });
    }
    Ok(())
}

/// Every valid action of `state` with the state it leads to. `actions` is a reused buffer.
pub(super) fn successors(
    problem: &Problem,
    state: &State,
    actions: &mut Vec<Action>,
) -> Result<Vec<(Action, State)>, PlanError> {
    actions.clear();
    problem.for_each_valid_action(state, |a| actions.push(a));
    actions
        .iter()
        .map(|a| {
            let mut next = state.clone();
            problem.apply_valid_fast(&mut next, a)?;
            Ok((*a, next))
        })
        .collect()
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
        let state = v.states[id as usize].clone();
        for (a, next) in successors(problem, &state, &mut actions)? {
            let a = &a;
            let h = v.hash(&next);
            if v.find(h, &next).is_some() {
                continue;
            }
            let done = problem.is_goal(&next);
            let nid = v.insert(h, next, (id, *a), g + 1);
            if done {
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

/// Weighted A* with f = g + (w_num / w_den)·h; optimal only when the weight is 1.
pub fn weighted_astar(
    problem: &Problem,
    start: &State,
    limits: &Limits,
    w_num: u32,
    w_den: u32,
) -> Result<Plan, PlanError> {
    weighted(problem, start, limits, w_num, w_den, w_num == w_den)
}

/// [`weighted_astar`] over a given heuristic (e.g. [`Heuristic::for_lookahead`]).
pub fn weighted_astar_with(
    problem: &Problem,
    heur: &Heuristic,
    start: &State,
    limits: &Limits,
    w_num: u32,
    w_den: u32,
) -> Result<Plan, PlanError> {
    weighted_with(problem, heur, start, limits, w_num, w_den, false)
}

/// Enforced hill climbing: from the current state, breadth-first search for the nearest
/// state with a strictly smaller heuristic value, commit to the path, repeat. Fast with a
/// well-informed heuristic; `None` when a search exhausts `budget` states.
pub fn enforced_hill_climbing(
    problem: &Problem,
    start: &State,
    budget: usize,
) -> Result<Option<Vec<Action>>, PlanError> {
    let heur = Heuristic::new(problem);
    let mut plan = Vec::new();
    let mut current = start.clone();
    let mut h = heur.estimate(problem, &current);
    let mut actions = Vec::new();
    while !problem.is_goal(&current) {
        if plan.len() > 400 {
            return Ok(None);
        }
        let mut v = Visited::new();
        let hash = v.hash(&current);
        v.insert(
            hash,
            current.clone(),
            (
                ROOT,
                Action {
                    def: 0,
                    args: [0; 6],
                },
            ),
            0,
        );
        let mut frontier = std::collections::VecDeque::from([0u32]);
        let mut found = None;
        'bfs: while let Some(id) = frontier.pop_front() {
            let state = v.states[id as usize].clone();
            for (a, next) in successors(problem, &state, &mut actions)? {
                let a = &a;
                let hash = v.hash(&next);
                if v.find(hash, &next).is_some() {
                    continue;
                }
                let nh = heur.estimate(problem, &next);
                let goal = problem.is_goal(&next);
                let g = v.g[id as usize] + 1;
                let nid = v.insert(hash, next, (id, *a), g);
                if goal || nh < h {
                    found = Some((nid, nh));
                    break 'bfs;
                }
                if nh != u32::MAX {
                    frontier.push_back(nid);
                }
                if v.states.len() > budget {
                    return Ok(None);
                }
            }
        }
        let Some((nid, nh)) = found else {
            return Ok(None);
        };
        plan.extend(v.path(nid));
        current = v.states[nid as usize].clone();
        h = nh;
    }
    Ok(Some(plan))
}

fn weighted(
    problem: &Problem,
    start: &State,
    limits: &Limits,
    w_num: u32,
    w_den: u32,
    optimal: bool,
) -> Result<Plan, PlanError> {
    weighted_with(
        problem,
        &Heuristic::new(problem),
        start,
        limits,
        w_num,
        w_den,
        optimal,
    )
}

fn weighted_with(
    problem: &Problem,
    heur: &Heuristic,
    start: &State,
    limits: &Limits,
    w_num: u32,
    w_den: u32,
    optimal: bool,
) -> Result<Plan, PlanError> {
    let t0 = Instant::now();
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
    let h_start = heur.estimate(problem, start);
    // Estimates by state id, computed once per state.
    let mut hs = vec![h_start];
    open.push(Reverse((h_start * w_num / w_den, h_start, seq, 0)));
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
        let state = v.states[id as usize].clone();
        for (a, next) in successors(problem, &state, &mut actions)? {
            let hash = v.hash(&next);
            let ng = g + 1;
            let Some((nid, new)) = v.reach(hash, next, (id, a), ng) else {
                continue;
            };
            // A state reached again by a shorter path keeps its estimate.
            if new {
                hs.push(heur.estimate(problem, &v.states[nid as usize]));
            }
            let nh = hs[nid as usize];
            if nh == u32::MAX {
                continue; // dead end
            }
            seq += 1;
            open.push(Reverse((ng + nh * w_num / w_den, nh, seq, nid)));
        }
    }
    Err(PlanError::NoPlan { expanded })
}
