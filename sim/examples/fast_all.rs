//! Follows the fast planner's next action from the start to the goal on every instance,
//! timing each query (fresh planner per instance; remembered plans make repeats cheap).
use pace_sim::{Problem, plan};
fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    for (task, seed) in Problem::instance_names() {
        if !task.contains(&filter) {
            continue;
        }
        let p = Problem::load_instance(&task, Some(seed)).unwrap();
        let mut fp = plan::FastPlanner::new(&p);
        let mut s = p.initial_state();
        let mut times = Vec::new();
        let mut steps = 0;
        let mut err = None;
        while !p.is_goal(&s) && steps < 200 {
            let t = std::time::Instant::now();
            match fp.next_action(&s) {
                Ok(Some(a)) => {
                    times.push(t.elapsed().as_secs_f64() * 1e3);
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
        let first = times.first().copied().unwrap_or(0.0);
        times.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let max = times.last().copied().unwrap_or(0.0);
        let p50 = times.get(times.len() / 2).copied().unwrap_or(0.0);
        println!(
            "{task} {seed} steps={steps} limit={} goal={} first={first:.2}ms p50={p50:.3}ms max={max:.2}ms {}",
            p.step_limit().unwrap(),
            p.is_goal(&s),
            err.map(|e| e.to_string()).unwrap_or_default()
        );
    }
}
