//! Prints the heuristic along a golden plan, to see where it underestimates.
use pace_sim::{Problem, plan};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&a[1]).unwrap();
    let trace: serde_json::Value = serde_json::from_str(&text).unwrap();
    let p =
        Problem::load_instance(trace["task"].as_str().unwrap(), trace["seed"].as_u64()).unwrap();
    let mut s = p.initial_state();
    let h = plan::Heuristic::new(&p);
    let steps = trace["steps"].as_array().unwrap();
    let n = steps.len();
    println!("h0={} opt={}", h.estimate(&p, &s), n);
    for (i, st) in steps.iter().enumerate() {
        let act = p.parse_action(&s, st["action"].as_str().unwrap()).unwrap();
        p.step(&mut s, &act).unwrap();
        println!(
            "{:>2} h*={:>2} h={:>2}  {}",
            i + 1,
            n - i - 1,
            h.estimate(&p, &s),
            p.action_text(&act)
        );
    }
}
