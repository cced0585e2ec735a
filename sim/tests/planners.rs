//! The planners: A* is optimal (its heuristic never exceeds an exact BFS distance, it
//! matches exhaustive BFS wherever BFS finishes, and it finds the optimal lengths of the
//! golden traces), and the fast planner keeps its per-query work budget and reaches the
//! goal within the step limit on every instance.

use pace_sim::recipe::{Recipe, Stop};
use pace_sim::{PlanError, Problem, State, plan};

fn bfs_limits() -> plan::Limits {
    plan::Limits {
        max_states: 300_000,
        time: None,
        max_depth: 200,
    }
}

/// Runs `f` over `items` on every core.
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    let r = f(item);
                    results.lock().unwrap().push((i, r));
                }
            });
        }
    });
    let mut r = results.into_inner().unwrap();
    r.sort_by_key(|(i, _)| *i);
    r.into_iter().map(|(_, r)| r).collect()
}

/// xorshift64*, seeded per instance and test: the states are the same on every run.
struct Walker(u64);

impl Walker {
    fn new(salt: u64, seed: u64) -> Self {
        Self(salt ^ seed.wrapping_mul(0x2545_F491_4F6C_DD1D))
    }

    /// A number below `n`.
    fn below(&mut self, n: u64) -> u64 {
        let x = &mut self.0;
        *x ^= *x >> 12;
        *x ^= *x << 25;
        *x ^= *x >> 27;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D) % n
    }

    /// Takes up to `steps` random valid actions from `state`, stopping at the goal or
    /// where no action is valid.
    fn walk(&mut self, problem: &Problem, state: &mut State, steps: u64) {
        for _ in 0..steps {
            let actions = problem.valid_actions(state);
            if actions.is_empty() || problem.is_goal(state) {
                break;
            }
            let a = actions[self.below(actions.len() as u64) as usize];
            problem.step(state, &a).unwrap();
        }
    }
}

#[test]
fn astar_matches_exhaustive_bfs_wherever_bfs_finishes() {
    let names = Problem::instance_names();
    let outcomes = par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let start = problem.initial_state();
        let bfs = match plan::bfs(&problem, &start, &bfs_limits()) {
            Ok(p) => p,
            // No time limit: which instances BFS finishes depends on states only.
            Err(PlanError::StateLimit { .. }) => {
                return None;
            }
            Err(e) => panic!("{task} {seed}: {e}"),
        };
        let astar = plan::astar(&problem, &start, &plan::Limits::default()).unwrap();
        assert_eq!(
            astar.actions.len(),
            bfs.actions.len(),
            "{task} seed {seed}: A* is not optimal"
        );
        for p in [&astar, &bfs] {
            let mut s = start.clone();
            for a in &p.actions {
                problem.step(&mut s, a).unwrap();
            }
            assert!(
                problem.is_goal(&s),
                "{task} {seed}: plan does not reach the goal"
            );
        }
        Some(format!("{task}_{seed}={}", bfs.actions.len()))
    });
    let compared: Vec<String> = outcomes.into_iter().flatten().collect();
    eprintln!(
        "A* equals BFS on {} instances: {compared:?}",
        compared.len()
    );
    // BFS has a state limit only, so where it finishes does not depend on the machine.
    assert_eq!(
        compared.len(),
        47,
        "BFS finished on {} instances",
        compared.len()
    );
}

#[test]
fn bfs_returns_the_golden_plan_on_small_instances() {
    // Robotouille's BFS agent returns the first shortest plan in valid-action order; the
    // golden traces hold exactly that plan.
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/traces/synchronous"
    );
    for name in [
        "0_cheese_sandwich_42",
        "0_cheese_sandwich_84",
        "3_burger_42",
        "1_lettuce_sandwich_42",
    ] {
        let text = std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap();
        let trace: serde_json::Value = serde_json::from_str(&text).unwrap();
        let problem =
            Problem::load_instance(trace["task"].as_str().unwrap(), trace["seed"].as_u64())
                .unwrap();
        let plan = plan::bfs(&problem, &problem.initial_state(), &bfs_limits()).unwrap();
        let ours: Vec<String> = plan
            .actions
            .iter()
            .map(|a| problem.action_text(a))
            .collect();
        let golden: Vec<String> = trace["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["action"].as_str().unwrap().to_owned())
            .collect();
        assert_eq!(ours, golden, "{name}");
    }
}

#[test]
fn astar_finds_the_golden_optimal_lengths() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/traces/synchronous"
    );
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let trace: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let problem =
            Problem::load_instance(trace["task"].as_str().unwrap(), trace["seed"].as_u64())
                .unwrap();
        let plan = plan::astar(&problem, &problem.initial_state(), &plan::Limits::default())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(
            plan.actions.len() as u64,
            trace["plan_length"].as_u64().unwrap(),
            "{}",
            path.display()
        );
    }
}

#[test]
fn fast_planner_reaches_the_goal_within_the_step_limit_with_bounded_queries() {
    let names: Vec<(String, u64)> = Problem::instance_names();
    let outcomes = par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let limit = problem.step_limit().unwrap();
        let mut planner = plan::FastPlanner::new(&problem);
        let (cap, eval_cap) = (
            planner.expansions_per_query(),
            planner.evaluations_per_query(),
        );
        let mut state = problem.initial_state();
        let mut steps = 0;
        // Query the next action from every state on the way, as the synthetic model's
        // oracle does, a little past the step limit.
        while !problem.is_goal(&state) && steps < 2 * limit {
            let action = planner
                .next_action(&state)
                .unwrap_or_else(|e| panic!("{task} {seed} after {steps} steps: {e}"))
                .expect("not at the goal, so there is a next action");
            let q = planner.last_query();
            let branching = problem.valid_actions(&state).len() as u32;
            assert!(
                q.expanded <= cap,
                "{task} {seed}: {q:?} over {cap} expansions"
            );
            // Evaluation is checked before each expansion, so the last expansion may
            // add up to its successors (at most `branching` for any expanded state; the
            // bound below uses a generous allowance for successors of other states).
            assert!(
                q.evaluated <= eval_cap + 4 * branching.max(16),
                "{task} {seed}: {q:?} over {eval_cap} evaluations"
            );
            problem.step(&mut state, &action).unwrap();
            steps += 1;
        }
        let goal = problem.is_goal(&state);
        if goal {
            assert_eq!(planner.next_action(&state).unwrap(), None);
        }
        (format!("{task}_{seed}"), goal && steps <= limit)
    });
    // Every instance, synchronous and asynchronous.
    let missed: Vec<&String> = outcomes
        .iter()
        .filter(|(_, ok)| !*ok)
        .map(|(n, _)| n)
        .collect();
    assert!(
        missed.is_empty(),
        "fast planner missed the step limit on {} of {} instances: {missed:?}",
        missed.len(),
        outcomes.len()
    );
}

#[test]
fn recipe_plans_are_valid_and_reach_the_goal() {
    let names = Problem::instance_names();
    let outcomes = par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let limit = problem.step_limit().unwrap();
        let Some(plan) = Recipe::new(&problem).plan(&problem, &problem.initial_state(), 3 * limit)
        else {
            return (format!("{task}_{seed}"), false);
        };
        // Replayed through the simulator, every step is valid and the last reaches the goal.
        let mut state = problem.initial_state();
        for (i, a) in plan.iter().enumerate() {
            assert!(
                !problem.is_goal(&state),
                "{task} {seed}: goal before step {i}"
            );
            problem
                .step(&mut state, a)
                .unwrap_or_else(|e| panic!("{task} {seed} step {i}: {e}"));
        }
        assert!(
            problem.is_goal(&state),
            "{task} {seed}: the plan ends short of the goal"
        );
        (format!("{task}_{seed}"), plan.len() as u32 <= limit)
    });
    let within = outcomes.iter().filter(|(_, ok)| *ok).count();
    let missed: Vec<&String> = outcomes
        .iter()
        .filter(|(_, ok)| !*ok)
        .map(|(n, _)| n)
        .collect();
    eprintln!("recipe within the step limit on {within}/200; missed: {missed:?}");
    // The recipe is deterministic, so the count is exact: the one instance it misses is
    // left to the fast planner's lookahead (bench/SIM.md).
    assert_eq!(
        missed,
        ["asynchronous/2_lettuce_tomato_fried_chicken_sandwich_168"],
        "recipe within the step limit on {within}/200"
    );
}

#[test]
fn recipe_and_fast_planner_answer_from_random_reachable_states() {
    let names = Problem::instance_names();
    par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let limit = problem.step_limit().unwrap() as u64;
        let recipe = Recipe::new(&problem);
        let mut walker = Walker::new(0x9E37_79B9_7F4A_7C15, *seed);
        for _ in 0..5 {
            let mut state = problem.initial_state();
            let steps = walker.below(limit + 1);
            walker.walk(&problem, &mut state, steps);
            if let Some(plan) = recipe.plan(&problem, &state, 3 * limit as u32) {
                let mut s = state.clone();
                for a in &plan {
                    problem.step(&mut s, a).unwrap();
                }
                assert!(
                    problem.is_goal(&s),
                    "{task} {seed}: recipe plan short of the goal"
                );
            }
            match plan::FastPlanner::new(&problem).next_action(&state) {
                Ok(Some(a)) => assert!(problem.is_valid(&state, &a), "{task} {seed}"),
                Ok(None) => assert!(problem.is_goal(&state)),
                // A random walk can make the goal unreachable (an ingredient poured away):
                // then the planner must say so by exhausting the reachable states, and the
                // recipe must not have had a plan either.
                Err(e) => {
                    assert!(matches!(e, PlanError::NoPlan { .. }), "{task} {seed}: {e}");
                    assert!(
                        recipe.plan(&problem, &state, 3 * limit as u32).is_none(),
                        "{task} {seed}: the recipe had a plan, the fast planner failed: {e}"
                    );
                }
            }
        }
    });
}

#[test]
fn recipe_tries_say_why_they_stopped() {
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let tries = Recipe::new(&problem).tries(&problem, &problem.initial_state(), 40);
    assert!(!tries.is_empty());
    assert!(tries.iter().any(|t| t.stop == Stop::Goal));
    // With no steps to spend, every try stops at the cap.
    let none = Recipe::new(&problem).tries(&problem, &problem.initial_state(), 0);
    assert!(
        none.iter()
            .all(|t| t.stop == Stop::StepCap && t.actions.is_empty())
    );
}

#[test]
fn fast_planner_plans_a_small_instance_in_one_query() {
    // The first query makes a whole plan (the recipe's), every later one follows it.
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let mut planner = plan::FastPlanner::new(&problem);
    let mut state = problem.initial_state();
    let mut steps = 0;
    while let Some(a) = planner.next_action(&state).unwrap() {
        if steps == 0 {
            assert!(planner.last_query().recipe);
        } else {
            assert!(planner.last_query().remembered);
        }
        problem.step(&mut state, &a).unwrap();
        steps += 1;
    }
    assert!(steps <= problem.step_limit().unwrap());
}

#[test]
fn fast_planner_lookahead_alone_plans_a_small_instance_optimally() {
    // 0_cheese_sandwich_42 is small: the first lookahead reaches the goal, the plan is
    // remembered, and it has the instance's optimal length.
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let mut planner = plan::FastPlanner::without_recipe(&problem);
    let mut state = problem.initial_state();
    let mut steps = 0;
    while let Some(a) = planner.next_action(&state).unwrap() {
        if steps == 0 {
            assert!(planner.last_query().found_plan);
        } else {
            assert!(planner.last_query().remembered);
        }
        problem.step(&mut state, &a).unwrap();
        steps += 1;
    }
    assert_eq!(steps, 7);
}

#[test]
fn fast_planner_recovers_from_states_off_its_plan() {
    // Take a few wrong (valid) turns, as a weak model would, then ask again.
    let problem = Problem::load_instance("synchronous/4_cheeseburger", Some(126)).unwrap();
    let mut planner = plan::FastPlanner::new(&problem);
    let mut state = problem.initial_state();
    let mut steps = 0;
    while !problem.is_goal(&state) {
        let best = planner.next_action(&state).unwrap().unwrap();
        let action = if steps % 4 == 1 {
            *problem
                .valid_actions(&state)
                .iter()
                .find(|a| **a != best)
                .unwrap()
        } else {
            best
        };
        problem.step(&mut state, &action).unwrap();
        steps += 1;
        assert!(steps < 200, "does not converge");
    }
}

#[test]
fn limits_are_reported_as_errors() {
    let problem =
        Problem::load_instance("synchronous/8_two_lettuce_tomato_burger", Some(42)).unwrap();
    let tiny = plan::Limits {
        max_states: 100,
        time: None,
        max_depth: 200,
    };
    let err = plan::bfs(&problem, &problem.initial_state(), &tiny).unwrap_err();
    assert!(
        matches!(err, pace_sim::PlanError::StateLimit { limit: 100, .. }),
        "{err}"
    );
    let err = plan::astar(&problem, &problem.initial_state(), &tiny).unwrap_err();
    assert!(err.to_string().contains("state limit"), "{err}");
}

#[test]
fn fast_plan_reports_a_depth_limit_as_such() {
    let problem = Problem::load_instance("synchronous/0_cheese_sandwich", Some(42)).unwrap();
    let start = problem.initial_state();
    let plan = plan::fast_plan(&problem, &start, &plan::Limits::default()).unwrap();
    assert!(plan.actions.len() <= problem.step_limit().unwrap() as usize);
    let short = plan::Limits {
        max_depth: 3,
        ..Default::default()
    };
    let err = plan::fast_plan(&problem, &start, &short).unwrap_err();
    assert!(matches!(err, PlanError::DepthLimit { limit: 3 }), "{err}");
}

/// Checks the admissible heuristic against the exact distance at every state of a shortest
/// plan from `state` (BFS within `limits`); returns how many states it checked, 0 when BFS
/// did not finish.
fn check_along_shortest_plan(
    problem: &Problem,
    heuristic: &plan::Heuristic,
    mut state: State,
    limits: &plan::Limits,
    what: &str,
) -> u32 {
    let Ok(shortest) = plan::bfs(problem, &state, limits) else {
        return 0;
    };
    let n = shortest.actions.len() as u32;
    for (k, a) in shortest.actions.iter().enumerate() {
        let h = heuristic.estimate(problem, &state);
        assert!(
            h <= n - k as u32,
            "{what}: h = {h} over the true distance {} at {:?}",
            n - k as u32,
            problem.observation_text(&state)
        );
        problem.step(&mut state, a).unwrap();
    }
    assert_eq!(heuristic.estimate(problem, &state), 0, "{what}: goal");
    n
}

/// A* is optimal only if its heuristic never overestimates. This checks the bound
/// directly against exact distances from exhaustive BFS, on every instance (timers
/// included): from random reachable states, and from every state along each shortest
/// plan found (a suffix of a shortest plan is a shortest plan).
#[test]
fn heuristic_never_exceeds_the_true_distance() {
    let limits = plan::Limits {
        max_states: 60_000,
        time: None,
        max_depth: 200,
    };
    let names = Problem::instance_names();
    let counts = par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let heuristic = plan::Heuristic::new(&problem);
        let limit = problem.step_limit().unwrap() as u64;
        let fast =
            plan::fast_plan(&problem, &problem.initial_state(), &plan::Limits::default()).unwrap();
        let mut walker = Walker::new(0xD1B5_4A32_D192_ED03, *seed);
        let mut checked = 0u32;
        for sample in 0..12 {
            // Half the samples walk at random from the start; the other half leave the
            // fast plan near its end by a few random steps, so that BFS finishes on every
            // instance, the largest included.
            let mut state = problem.initial_state();
            let steps = if sample % 2 == 0 {
                walker.below(limit + 1)
            } else {
                let len = fast.actions.len() as u64;
                let from = len - walker.below(len.min(12) + 1);
                for a in &fast.actions[..from as usize] {
                    problem.step(&mut state, a).unwrap();
                }
                walker.below(4)
            };
            walker.walk(&problem, &mut state, steps);
            let what = format!("{task} {seed}");
            checked += check_along_shortest_plan(&problem, &heuristic, state, &limits, &what);
        }
        checked
    });
    let checked: u32 = counts.iter().sum();
    let instances = counts.iter().filter(|&&c| c > 0).count();
    // 7,807 states when this was written; no time limit, so it does not vary by machine.
    eprintln!("heuristic checked on {checked} states of {instances} instances");
    assert!(
        checked >= 5_000 && instances == names.len(),
        "too few exact distances: {checked} states on {instances} instances"
    );
}

/// A 31-step plan of `asynchronous/2_lettuce_tomato_fried_chicken_sandwich` seed 42, along
/// which the heuristic must stay within the steps left (each is an upper bound on the true
/// distance). An earlier heuristic counted a fry already under way as one more action, went
/// over here right after the fry (12 with 11 steps left) and made A* return 32 steps.
#[test]
fn heuristic_stays_within_a_known_plan_past_a_fry_under_way() {
    let plan_text = [
        "Move robot1 from table1 to board1",
        "Cut tomato1 on board1 using robot1",
        "Cut tomato1 on board1 using robot1",
        "Cut tomato1 on board1 using robot1",
        "Pick up tomato1 from board1 using robot1",
        "Move robot1 from board1 to table1",
        "Stack tomato1 on top of bread1 using robot1",
        "Move robot1 from table1 to fryer1",
        "Pick up lettuce1 from fryer1 using robot1",
        "Move robot1 from fryer1 to board1",
        "Place lettuce1 on board1 using robot1",
        "Cut lettuce1 on board1 using robot1",
        "Cut lettuce1 on board1 using robot1",
        "Cut lettuce1 on board1 using robot1",
        "Move robot1 from board1 to table3",
        "Pick up chicken1 from table3 using robot1",
        "Move robot1 from table3 to fryer1",
        "Place chicken1 on fryer1 using robot1",
        "Fry chicken1 on fryer1 using robot1",
        "Move robot1 from fryer1 to board1",
        "Pick up lettuce1 from board1 using robot1",
        "Move robot1 from board1 to table1",
        "Stack lettuce1 on top of tomato1 using robot1",
        "Move robot1 from table1 to fryer1",
        "Pick up chicken1 from fryer1 using robot1",
        "Move robot1 from fryer1 to table1",
        "Stack chicken1 on top of lettuce1 using robot1",
        "Move robot1 from table1 to table4",
        "Pick up bread2 from table4 using robot1",
        "Move robot1 from table4 to table1",
        "Stack bread2 on top of chicken1 using robot1",
    ];
    let problem = Problem::load_instance(
        "asynchronous/2_lettuce_tomato_fried_chicken_sandwich",
        Some(42),
    )
    .unwrap();
    let heuristic = plan::Heuristic::new(&problem);
    let mut state = problem.initial_state();
    let n = plan_text.len() as u32;
    for (k, text) in plan_text.iter().enumerate() {
        let h = heuristic.estimate(&problem, &state);
        assert!(
            h <= n - k as u32,
            "step {k}: h = {h} over the {} steps left",
            n - k as u32
        );
        let action = problem.parse_action(&state, text).unwrap();
        problem.step(&mut state, &action).unwrap();
    }
    assert!(problem.is_goal(&state));
    let astar = plan::astar(&problem, &problem.initial_state(), &plan::Limits::default()).unwrap();
    assert_eq!(astar.actions.len(), plan_text.len());
}

/// The same on soup instances (a pot to fill, boil and pour, a bowl to place), from states
/// farther from the goal: up to 16 steps before the end of the fast plan, then a few random
/// steps (pots held, fills and boils under way).
#[test]
fn heuristic_never_exceeds_the_true_distance_on_soups() {
    let limits = plan::Limits {
        max_states: 150_000,
        time: None,
        max_depth: 200,
    };
    let names: Vec<_> = Problem::instance_names()
        .into_iter()
        .filter(|(task, _)| task.contains("soup"))
        .collect();
    assert!(!names.is_empty());
    let counts = par_map(&names, |(task, seed)| {
        let problem = Problem::load_instance(task, Some(*seed)).unwrap();
        let heuristic = plan::Heuristic::new(&problem);
        let mut walker = Walker::new(0x9E37_79B9_7F4A_7C15, *seed);
        let fast =
            plan::fast_plan(&problem, &problem.initial_state(), &plan::Limits::default()).unwrap();
        let mut checked = 0u32;
        for _ in 0..8 {
            let len = fast.actions.len() as u64;
            let from = len - walker.below(len.min(16) + 1);
            let mut state = problem.initial_state();
            for a in &fast.actions[..from as usize] {
                problem.step(&mut state, a).unwrap();
            }
            let steps = walker.below(6);
            walker.walk(&problem, &mut state, steps);
            let what = format!("{task} {seed}");
            checked += check_along_shortest_plan(&problem, &heuristic, state, &limits, &what);
        }
        checked
    });
    let mut per_task: Vec<(&str, u32)> = Vec::new();
    for ((task, _), c) in names.iter().zip(&counts) {
        match per_task.iter_mut().find(|(t, _)| t == task) {
            Some((_, n)) => *n += c,
            None => per_task.push((task, *c)),
        }
    }
    eprintln!("soup states checked per task: {per_task:?}");
    assert!(
        per_task.iter().all(|&(_, c)| c >= 100),
        "too few exact distances on some soup task: {per_task:?}"
    );
}

/// Takes the action Robotouille shows as `text`.
fn step_by_text(problem: &Problem, state: &mut State, text: &str) {
    let action = problem
        .parse_action(state, text)
        .unwrap_or_else(|e| panic!("{text}: {e}"));
    problem.step(state, &action).unwrap();
}

/// A boil keeps its count while the pot is off the stove, and the water it boils is bound
/// to the effect, not to the pot: soup poured into the bowl before it boiled still boils
/// once the empty pot is back on the stove. Such a state is not a dead end, so the
/// heuristic must not call it one (A* would prune a path to the goal).
#[test]
fn soup_poured_before_it_boiled_is_not_a_dead_end() {
    let problem = Problem::load_instance("asynchronous/5_potato_soup", Some(42)).unwrap();
    let mut state = problem.initial_state();
    for text in [
        "Move robot1 from sink1 to board1",
        "Pick up pot1 from board1 using robot1",
        "Move robot1 from board1 to sink2",
        "Place pot1 on sink2 using robot1",
        "Fill pot1 with water from sink2 using robot1",
        "Do nothing",
        "Do nothing",
        "Do nothing",
        "Pick up pot1 from sink2 using robot1",
        "Move robot1 from sink2 to stove1",
        "Place pot1 on stove1 using robot1",
        "Move robot1 from stove1 to sink1",
        "Pick up potato1 from sink1 using robot1",
        "Move robot1 from sink1 to stove1",
        "Add potato1 into pot1 using robot1",
        "Boil pot1's contents on stove1 using robot1",
        "Pick up pot1 from stove1 using robot1",
        "Move robot1 from stove1 to board2",
        "Fill bowl1 with pot1's contents using robot1",
    ] {
        step_by_text(&problem, &mut state, text);
    }
    let obs = problem.observation_text(&state);
    assert!(obs.contains("water1 is inside of bowl1"), "{obs}");
    assert!(!obs.contains("is boiling"), "{obs}");
    let shortest = plan::bfs(&problem, &state, &bfs_limits()).unwrap();
    let h = plan::Heuristic::new(&problem).estimate(&problem, &state);
    assert!(
        h as usize <= shortest.actions.len(),
        "h = {h}, but the goal is {} steps away: {:?}",
        shortest.actions.len(),
        shortest
            .actions
            .iter()
            .map(|a| problem.action_text(a))
            .collect::<Vec<_>>()
    );
}

/// A cook taken off the stove keeps its count and resumes when the item is back on that
/// stove, with no second cook action: the heuristic must not count one.
#[test]
fn cooking_resumes_after_the_item_leaves_the_stove() {
    let problem =
        Problem::load_instance("asynchronous/0_cheese_chicken_sandwich", Some(42)).unwrap();
    let heuristic = plan::Heuristic::new(&problem);
    let mut state = problem.initial_state();
    let mut checked = 0;
    for text in [
        "Move robot1 from table1 to stove1",
        "Pick up cheese1 from stove1 using robot1",
        "Move robot1 from stove1 to table3",
        "Place cheese1 on table3 using robot1",
        "Move robot1 from table3 to table2",
        "Pick up chicken1 from table2 using robot1",
        "Move robot1 from table2 to stove1",
        "Place chicken1 on stove1 using robot1",
        "Cook chicken1 on stove1 using robot1",
        "Do nothing",
        "Pick up chicken1 from stove1 using robot1",
        "Place chicken1 on stove1 using robot1",
        "Pick up chicken1 from stove1 using robot1",
        "Move robot1 from stove1 to table2",
        "Place chicken1 on table2 using robot1",
    ] {
        step_by_text(&problem, &mut state, text);
        if !text.starts_with("Cook") && checked == 0 {
            continue; // far from the goal: BFS would not finish
        }
        let limits = plan::Limits {
            max_states: 4_000_000,
            ..bfs_limits()
        };
        let shortest = plan::bfs(&problem, &state, &limits).unwrap();
        let h = heuristic.estimate(&problem, &state);
        assert!(
            h as usize <= shortest.actions.len(),
            "after {text:?}: h = {h}, but the goal is {} steps away",
            shortest.actions.len()
        );
        checked += 1;
    }
    assert_eq!(checked, 7);
}
