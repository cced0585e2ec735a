//! Solves every embedded instance with A* and prints length, expansions and time.
use pace_sim::{Problem, plan};

fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    let mut total = 0.0;
    for (task, seed) in Problem::instance_names() {
        if !task.contains(&filter) {
            continue;
        }
        let p = Problem::load_instance(&task, Some(seed)).unwrap();
        let s = p.initial_state();
        let t = std::time::Instant::now();
        let r = plan::astar(
            &p,
            &s,
            &plan::Limits {
                time: Some(std::time::Duration::from_secs(60)),
                ..Default::default()
            },
        );
        let secs = t.elapsed().as_secs_f64();
        total += secs;
        match r {
            Ok(pl) => println!(
                "{task} {seed} len={} expanded={} stored={} {:.3}s",
                pl.actions.len(),
                pl.expanded,
                pl.stored,
                secs
            ),
            Err(e) => println!("{task} {seed} ERR {e} {secs:.3}s"),
        }
    }
    println!("total {total:.2}s");
}
