//! Prints the heuristic along a BFS-optimal plan (small instances only).
use pace_sim::{Problem, plan};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let p = Problem::load_instance(&a[1], Some(a[2].parse().unwrap())).unwrap();
    let s0 = p.initial_state();
    let h = plan::Heuristic::new(&p);
    let lim = plan::Limits {
        max_states: 30_000_000,
        time: Some(std::time::Duration::from_secs(300)),
        max_depth: 100,
    };
    let pl = plan::bfs(&p, &s0, &lim).unwrap();
    let mut s = s0.clone();
    let n = pl.actions.len();
    println!("h0={} opt={}", h.estimate(&p, &s), n);
    for (i, act) in pl.actions.iter().enumerate() {
        p.step(&mut s, act).unwrap();
        println!(
            "{:>2} h*={:>2} h={:>2}  {}",
            i + 1,
            n - i - 1,
            h.estimate(&p, &s),
            p.action_text(act)
        );
    }
}
