//! Follows one [`plan::FastPlanner`] (kept for the whole episode, as the oracle does) from
//! the start to the goal on every instance whose name contains the first argument, timing
//! each query. The second argument sets the expansions per query.
use pace_sim::{Problem, plan};
fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    let count = |i: usize, default: u32| {
        std::env::args().nth(i).map_or(default, |c| {
            c.parse().unwrap_or_else(|e| {
                eprintln!(
                    "argument {i} ({c:?}): {e}; usage: fast_all [FILTER [EXPANSIONS [EVALUATIONS]]]"
                );
                std::process::exit(2)
            })
        })
    };
    let cap = count(2, plan::FAST_EXPANSIONS_PER_QUERY);
    let evals = count(3, plan::FAST_EVALUATIONS_PER_QUERY);
    let (mut reached, mut within, mut n, mut worst) = (0, 0, 0, 0.0f64);
    for (task, seed) in Problem::instance_names() {
        if !task.contains(&filter) {
            continue;
        }
        n += 1;
        let p = Problem::load_instance(&task, Some(seed)).unwrap();
        let limit = p.step_limit().unwrap();
        let t = std::time::Instant::now();
        let mut fp = plan::FastPlanner::with_budget(&p, cap, evals);
        let build = t.elapsed().as_secs_f64() * 1e3;
        let mut s = p.initial_state();
        let mut times = Vec::new();
        let (mut steps, mut max_exp, mut max_eval, mut found_at) = (0, 0, 0, None);
        let mut err = None;
        while !p.is_goal(&s) && steps < 3 * limit {
            let t = std::time::Instant::now();
            let r = fp.next_action(&s);
            times.push(t.elapsed().as_secs_f64() * 1e3);
            max_exp = max_exp.max(fp.last_query().expanded);
            max_eval = max_eval.max(fp.last_query().evaluated);
            if fp.last_query().found_plan && found_at.is_none() {
                found_at = Some(steps);
            }
            match r {
                Ok(Some(a)) => {
                    p.step(&mut s, &a).unwrap();
                    steps += 1;
                }
                Ok(None) => break,
                Err(e) => {
                    err = Some(e);
                    break;
                }
            }
        }
        let goal = p.is_goal(&s);
        reached += goal as u32;
        within += (goal && steps <= limit) as u32;
        let first = times.first().copied().unwrap_or(0.0);
        times.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let max = times.last().copied().unwrap_or(0.0);
        let p99 = times[((times.len() * 99).div_ceil(100)).max(1) - 1];
        worst = worst.max(p99);
        println!(
            "{task} {seed} steps={steps} limit={limit} goal={goal} plan_at={} max_exp={max_exp} max_eval={max_eval} build={build:.2}ms first={first:.2}ms p99={p99:.2}ms max={max:.2}ms {}",
            found_at.map_or("-".into(), |x: u32| x.to_string()),
            err.map(|e| e.to_string()).unwrap_or_default()
        );
    }
    println!("reached {reached}/{n}, within limit {within}, worst p99 {worst:.2} ms");
}
