//! Runs the recipe planner from every initial state: length vs the step limit, time.
use pace_sim::{Problem, recipe::Recipe};
fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    let verbose = std::env::args().nth(2).is_some();
    let (mut n, mut ok, mut within, mut worst) = (0, 0, 0, 0.0f64);
    for (task, seed) in Problem::instance_names() {
        if !task.contains(&filter) {
            continue;
        }
        n += 1;
        let p = Problem::load_instance(&task, Some(seed)).unwrap();
        let limit = p.step_limit().unwrap();
        let t = std::time::Instant::now();
        let r = Recipe::new(&p);
        let plan = r.plan(&p, &p.initial_state(), 3 * limit);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        worst = worst.max(ms);
        match plan {
            Some(pl) => {
                ok += 1;
                within += (pl.len() as u32 <= limit) as u32;
                if verbose || pl.len() as u32 > limit {
                    println!("{task} {seed} len={} limit={limit} {ms:.2}ms", pl.len());
                }
            }
            None => println!("{task} {seed} FAILED {ms:.2}ms"),
        }
    }
    println!("n={n} solved={ok} within={within} worst {worst:.2} ms");
}
