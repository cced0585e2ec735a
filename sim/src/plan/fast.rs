//! The fast planner: the next good action from any state with a bounded amount of work
//! per query ([`FastPlanner`]), and the plans it makes.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::hash::BuildHasher;
use std::time::Instant;

use hashbrown::HashTable;
use rustc_hash::FxBuildHasher;

use super::heuristic::Heuristic;
use super::search::{Limits, Plan, ROOT, Visited, successors};
use crate::error::PlanError;
use crate::problem::{Action, Problem, State};
use crate::recipe::Recipe;

/// The plan the [`FastPlanner`] makes, followed from `start` to the goal (what the
/// synthetic model's oracle would do with no mistakes). Not guaranteed optimal; `expanded`
/// counts the lookahead's expansions (0 when the recipe planned it all). A plan longer than
/// `limits.max_depth`, or a search past `limits.time`, is an error.
pub fn fast_plan(problem: &Problem, start: &State, limits: &Limits) -> Result<Plan, PlanError> {
    let t0 = Instant::now();
    let mut planner = FastPlanner::new(problem);
    let mut state = start.clone();
    let mut actions = Vec::new();
    let mut expanded = 0u64;
    while let Some(a) = planner.next_action(&state)? {
        expanded += u64::from(planner.last_query().expanded);
        if actions.len() as u32 >= limits.max_depth {
            return Err(PlanError::DepthLimit {
                limit: limits.max_depth,
            });
        }
        if let Some(t) = limits.time
            && t0.elapsed() > t
        {
            return Err(PlanError::TimeLimit {
                millis: t0.elapsed().as_millis() as u64,
                expanded,
            });
        }
        problem.step(&mut state, &a)?;
        actions.push(a);
    }
    Ok(Plan {
        stored: planner.memo.len(),
        actions,
        optimal: false,
        expanded,
        elapsed: t0.elapsed(),
    })
}

/// The first action towards the goal from `state`, or `None` when the goal already holds.
/// A one-off query: a fresh [`FastPlanner`] answers it, so it learns nothing for the next
/// call (a real-time lookahead that can revisit states). Keep one [`FastPlanner`] for a
/// whole episode instead: it remembers plans and learned estimates across queries.
pub fn next_action(problem: &Problem, state: &State) -> Result<Option<Action>, PlanError> {
    FastPlanner::new(problem).next_action(state)
}

/// A map keyed by states that stores each key's hash beside it, so growing the table
/// moves entries without hashing a state again (no latency spike on a resize).
#[derive(Debug)]
struct StateMap<V> {
    table: HashTable<(u64, State, V)>,
}

impl<V: Copy> StateMap<V> {
    fn new() -> Self {
        Self {
            table: HashTable::new(),
        }
    }

    fn get(&self, hash: u64, s: &State) -> Option<V> {
        self.table
            .find(hash, |e| e.0 == hash && e.1 == *s)
            .map(|e| e.2)
    }

    /// Inserts or overwrites.
    fn insert(&mut self, hash: u64, s: &State, v: V) {
        match self.table.find_mut(hash, |e| e.0 == hash && e.1 == *s) {
            Some(e) => e.2 = v,
            None => {
                self.table
                    .insert_unique(hash, (hash, s.clone(), v), |e| e.0);
            }
        }
    }

    fn len(&self) -> usize {
        self.table.len()
    }

    fn clear(&mut self) {
        self.table.clear();
    }
}

/// Expansions one [`FastPlanner::next_action`] query may spend (the default).
pub const FAST_EXPANSIONS_PER_QUERY: u32 = 100;

/// Heuristic evaluations (cache misses) after which a query starts no further expansion
/// (the default). One expansion evaluates at most its successors, so a query evaluates
/// at most this many plus one state's successors.
pub const FAST_EVALUATIONS_PER_QUERY: u32 = 200;

/// What the last [`FastPlanner::next_action`] query did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueryStats {
    /// States expanded by this query's lookahead (0 on a remembered state or at the goal).
    pub expanded: u32,
    /// The answer came from a remembered plan.
    pub remembered: bool,
    /// The lookahead reached the goal, and the plan to it was remembered.
    pub found_plan: bool,
    /// Heuristic evaluations that were not answered from the cache.
    pub evaluated: u32,
    /// The answer starts a plan [`Recipe`] made (and that is now remembered).
    pub recipe: bool,
}

/// Longest plan the fast planner accepts from [`Recipe`].
pub const RECIPE_MAX_STEPS: u32 = 400;

/// After [`Recipe`] failed, the fast planner asks it again after this many queries.
pub const RECIPE_RETRY_INTERVAL: u32 = 8;

/// Heuristic values the fast planner caches before it starts the cache afresh.
pub const H_CACHE_STATES: usize = 200_000;

/// Answers "what next?" from any reachable state with a bounded amount of work: the
/// kitchen [`Recipe`] first, a real-time heuristic search (RTAA*, Koenig and Likhachev
/// 2006) where the recipe gets stuck.
///
/// A query on a state that is not on a remembered plan asks the recipe for a whole plan
/// (a bounded number of simulated decisions); the plan is remembered state by state, so
/// following it costs a hash lookup per step. Where the recipe finds none, the query runs
/// an A* lookahead from the state, with
/// at most [`FastPlanner::expansions_per_query`] expansions (and no new expansion once
/// [`FastPlanner::evaluations_per_query`] heuristic evaluations are spent), over
/// [`Heuristic::for_lookahead`] raised by what earlier queries learned. When the lookahead
/// reaches the goal, the path is the shortest under those estimates (optimal when they are
/// admissible; the lookahead heuristic is not always, so such plans are usually but not
/// always optimal). It is remembered state by state, so following it costs a hash lookup
/// per step. Otherwise the answer is the first action towards the most promising frontier
/// state (least f = g + h, ties to the smaller h), and every expanded state learns
/// `h(x) = f_best - g(x)`. Learned estimates only grow, which is what lets RTAA* escape
/// plateaus instead of cycling on them; the work per query is fixed by counts, not by the
/// clock or the machine's load. The goal is not guaranteed within a step limit.
#[derive(Debug)]
pub struct FastPlanner<'p> {
    problem: &'p Problem,
    recipe: Recipe,
    use_recipe: bool,
    /// Queries since the recipe last failed to reach the goal (`None`: it never failed).
    since_recipe_failed: Option<u32>,
    heur: Heuristic,
    memo: StateMap<Action>,
    learned: StateMap<u32>,
    hcache: StateMap<u32>,
    cap: u32,
    eval_cap: u32,
    last: QueryStats,
}

impl<'p> FastPlanner<'p> {
    pub fn new(problem: &'p Problem) -> Self {
        Self::with_expansions(problem, FAST_EXPANSIONS_PER_QUERY)
    }

    /// A planner whose queries expand at most `cap` states (at least 1).
    pub fn with_expansions(problem: &'p Problem, cap: u32) -> Self {
        Self::with_budget(problem, cap, FAST_EVALUATIONS_PER_QUERY)
    }

    /// A planner that never asks the [`Recipe`]: every query not on a remembered plan runs
    /// the lookahead (to measure the lookahead on its own).
    pub fn without_recipe(problem: &'p Problem) -> Self {
        Self {
            use_recipe: false,
            ..Self::new(problem)
        }
    }

    /// A planner whose queries expand at most `expansions` states and start no expansion
    /// once `evaluations` heuristic evaluations were spent (both at least 1).
    pub fn with_budget(problem: &'p Problem, expansions: u32, evaluations: u32) -> Self {
        Self {
            use_recipe: true,
            eval_cap: evaluations.max(1),
            problem,
            recipe: Recipe::new(problem),
            since_recipe_failed: None,
            heur: Heuristic::for_lookahead(problem),
            memo: StateMap::new(),
            learned: StateMap::new(),
            hcache: StateMap::new(),
            cap: expansions.max(1),
            last: QueryStats::default(),
        }
    }

    /// The expansion budget of one query.
    pub fn expansions_per_query(&self) -> u32 {
        self.cap
    }

    /// The heuristic-evaluation budget of one query (see [`FAST_EVALUATIONS_PER_QUERY`]).
    pub fn evaluations_per_query(&self) -> u32 {
        self.eval_cap
    }

    /// What the last query did.
    pub fn last_query(&self) -> QueryStats {
        self.last
    }

    /// The next action towards the goal, `None` at the goal.
    pub fn next_action(&mut self, state: &State) -> Result<Option<Action>, PlanError> {
        self.last = QueryStats::default();
        if self.problem.is_goal(state) {
            return Ok(None);
        }
        if let Some(a) = self.memo.get(FxBuildHasher.hash_one(state), state) {
            self.last.remembered = true;
            return Ok(Some(a));
        }
        // Once the recipe has failed in this kitchen, ask it again only now and then, so
        // queries that fall back to the lookahead do not pay for both every time.
        let try_recipe = self.use_recipe
            && self
                .since_recipe_failed
                .is_none_or(|n| n >= RECIPE_RETRY_INTERVAL);
        if try_recipe {
            match self.recipe.plan(self.problem, state, RECIPE_MAX_STEPS) {
                Some(plan) if !plan.is_empty() => {
                    let mut s = state.clone();
                    for a in &plan {
                        self.memo.insert(FxBuildHasher.hash_one(&s), &s, *a);
                        self.problem.step(&mut s, a)?;
                    }
                    self.last.recipe = true;
                    return Ok(Some(plan[0]));
                }
                _ => self.since_recipe_failed = Some(0),
            }
        } else if let Some(n) = &mut self.since_recipe_failed {
            *n += 1;
        }
        self.lookahead(state).map(Some)
    }

    /// The lookahead's estimate for `s`: what an earlier query learned, else the
    /// heuristic (cached; the cache is dropped when it grows past [`H_CACHE_STATES`]).
    fn h(&mut self, hash: u64, s: &State) -> u32 {
        if let Some(l) = self.learned.get(hash, s) {
            return l;
        }
        if let Some(h) = self.hcache.get(hash, s) {
            return h;
        }
        self.last.evaluated += 1;
        let h = self.heur.estimate(self.problem, s);
        if self.hcache.len() >= H_CACHE_STATES {
            self.hcache.clear();
        }
        self.hcache.insert(hash, s, h);
        h
    }

    fn lookahead(&mut self, start: &State) -> Result<Action, PlanError> {
        let problem = self.problem;
        let mut v = Visited::new();
        let root_hash = v.hash(start);
        v.insert(
            root_hash,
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
        let h0 = self.h(root_hash, start);
        if h0 == u32::MAX {
            return Err(PlanError::NoPlan { expanded: 0 });
        }
        let mut hs = vec![h0];
        let mut open: BinaryHeap<Reverse<(u32, u32, u64, u32)>> = BinaryHeap::new();
        open.push(Reverse((h0, h0, 0, 0)));
        let mut seq = 0u64;
        let mut closed: Vec<u32> = Vec::new();
        let mut actions = Vec::new();
        let best = loop {
            let Some(&Reverse((f, h, _, id))) = open.peek() else {
                return Err(PlanError::NoPlan {
                    expanded: closed.len() as u64,
                });
            };
            let g = v.g[id as usize];
            if f != g + h {
                open.pop();
                continue; // stale: re-reached with a shorter path
            }
            if problem.is_goal(&v.states[id as usize]) {
                let plan = v.path(id);
                self.last.expanded = closed.len() as u32;
                self.last.found_plan = true;
                let mut s = start.clone();
                for a in &plan {
                    self.memo.insert(FxBuildHasher.hash_one(&s), &s, *a);
                    problem.step(&mut s, a)?;
                }
                return Ok(plan[0]);
            }
            if closed.len() as u32 >= self.cap || self.last.evaluated >= self.eval_cap {
                break (f, id);
            }
            open.pop();
            closed.push(id);
            let state = v.states[id as usize].clone();
            for (a, next) in successors(problem, &state, &mut actions)? {
                let hash = v.hash(&next);
                let ng = g + 1;
                let Some((nid, new)) = v.reach(hash, next, (id, a), ng) else {
                    continue;
                };
                if new {
                    let nh = self.h(hash, &v.states[nid as usize]);
                    hs.push(nh);
                }
                let nh = hs[nid as usize];
                if nh == u32::MAX {
                    continue; // dead end
                }
                seq += 1;
                open.push(Reverse((ng + nh, nh, seq, nid)));
            }
        };
        let (f_best, best_id) = best;
        self.last.expanded = closed.len() as u32;
        // RTAA* learning: every expanded state is at least f_best - g away from the goal
        // (with an inconsistent heuristic an expanded state's own f can exceed f_best;
        // then it keeps what it had).
        for &id in &closed {
            let learned = f_best.saturating_sub(v.g[id as usize]);
            if learned > hs[id as usize] {
                self.learned
                    .insert(v.hashes[id as usize], &v.states[id as usize], learned);
            }
        }
        let mut id = best_id;
        while v.parent[id as usize].0 != 0 && v.parent[id as usize].0 != ROOT {
            id = v.parent[id as usize].0;
        }
        Ok(v.parent[id as usize].1)
    }

    /// Forgets remembered plans and learned estimates (for a new episode on the same
    /// problem; keeping them is also correct, and makes a repeat faster).
    pub fn clear(&mut self) {
        self.memo.clear();
        self.learned.clear();
        self.hcache.clear();
    }
}
