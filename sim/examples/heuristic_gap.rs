//! Prints the admissible heuristic beside the true distance along an optimal (A*) plan, to
//! see where it underestimates: `heuristic_gap TASK [SEED]`, e.g.
//! `cargo run --release -p pace-sim --example heuristic_gap -- synchronous/3_burger 42`.
use std::error::Error;

use pace_sim::{Problem, plan};

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let task = args.next().ok_or("usage: heuristic_gap TASK [SEED]")?;
    let seed = args
        .next()
        .map(|s| s.parse::<u64>().map_err(|e| format!("SEED {s:?}: {e}")))
        .transpose()?;
    let problem = Problem::load_instance(&task, seed)?;
    let heuristic = plan::Heuristic::new(&problem);
    let mut state = problem.initial_state();
    let optimal = plan::astar(&problem, &state, &plan::Limits::default())?;
    let n = optimal.actions.len();
    println!("h0={} optimal={n}", heuristic.estimate(&problem, &state));
    for (i, action) in optimal.actions.iter().enumerate() {
        problem.step(&mut state, action)?;
        println!(
            "{:>2} h*={:>2} h={:>2}  {}",
            i + 1,
            n - i - 1,
            heuristic.estimate(&problem, &state),
            problem.action_text(action)
        );
    }
    Ok(())
}
