//! Times `Heuristic::estimate` (both variants) on states visited by seeded random walks
//! over every embedded instance.
//!
//! `cargo run --release -p pace-sim --example heur_bench [-- --dump FILE] [--reps N]`
//! `--dump` writes every value (one line per instance and variant) so that two builds can
//! be diffed; `--reps` repeats the timed pass (default 5, the best pass counts).
use pace_sim::{Problem, State, plan::Heuristic};
use std::io::Write;
use std::time::Instant;

const WALKS: usize = 3;
const STEPS: usize = 60;

fn xorshift(x: &mut u64) -> u64 {
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
    *x
}

fn walk_states(problem: &Problem, seed: u64) -> Vec<State> {
    let mut out = Vec::new();
    let mut rng = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    for _ in 0..WALKS {
        let mut s = problem.initial_state();
        out.push(s.clone());
        for _ in 0..STEPS {
            let acts = problem.valid_actions(&s);
            if acts.is_empty() {
                break;
            }
            let a = acts[(xorshift(&mut rng) % acts.len() as u64) as usize];
            if problem.step(&mut s, &a).is_err() {
                break;
            }
            out.push(s.clone());
        }
    }
    out
}

/// Best-of-`reps` mean ns per evaluation, and the values.
fn time(h: &Heuristic, problem: &Problem, states: &[State], reps: usize) -> (f64, Vec<u32>) {
    let values: Vec<u32> = states.iter().map(|s| h.estimate(problem, s)).collect();
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        let mut acc = 0u64;
        for s in states {
            acc = acc.wrapping_add(u64::from(std::hint::black_box(h.estimate(problem, s))));
        }
        std::hint::black_box(acc);
        best = best.min(t.elapsed().as_nanos() as f64 / states.len() as f64);
    }
    (best, values)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let mut dump = flag("--dump").map(|p| std::fs::File::create(p).unwrap());
    let reps: usize = flag("--reps").map_or(5, |r| r.parse().unwrap());
    let filter = flag("--only");
    let (mut sum_a, mut sum_l, mut n_states, mut n_inst) = (0.0, 0.0, 0usize, 0usize);
    for (task, seed) in Problem::instance_names() {
        if filter.as_ref().is_some_and(|f| !task.contains(f.as_str())) {
            continue;
        }
        let problem = Problem::load_instance(&task, Some(seed)).unwrap();
        let states = walk_states(&problem, seed);
        let adm = Heuristic::new(&problem);
        let look = Heuristic::for_lookahead(&problem);
        let (ta, va) = time(&adm, &problem, &states, reps);
        let (tl, vl) = time(&look, &problem, &states, reps);
        println!(
            "{task:<60} {seed:>4} states {:>4}  new {ta:>9.0} ns  lookahead {tl:>9.0} ns",
            states.len()
        );
        if let Some(f) = dump.as_mut() {
            writeln!(f, "{task} {seed} new {va:?}").unwrap();
            writeln!(f, "{task} {seed} lookahead {vl:?}").unwrap();
        }
        // Per-state mean over all instances (weighted by state count).
        sum_a += ta * states.len() as f64;
        sum_l += tl * states.len() as f64;
        n_states += states.len();
        n_inst += 1;
    }
    println!(
        "TOTAL {n_inst} instances, {n_states} states: new {:.0} ns/eval, lookahead {:.0} ns/eval",
        sum_a / n_states as f64,
        sum_l / n_states as f64
    );
}
