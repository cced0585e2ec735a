//! Prints the heuristic along an optimal plan, to see where it underestimates.
use pace_sim::{Problem, plan};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let p = Problem::load_instance(&a[1], Some(a[2].parse().unwrap())).unwrap();
    let s0 = p.initial_state();
    let h = plan::Heuristic::new(&p);
    let pl = plan::astar(&p, &s0, &Default::default()).unwrap();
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
