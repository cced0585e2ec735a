//! Times valid-action enumeration and successor computation on seeded random walks over
//! every embedded instance, plus one walk that follows the fast planner (it reaches the
//! later actions of a recipe: boiling, adding, filling bowls), and dumps the valid action texts and successor fingerprints
//! of every visited state to a file (first argument, default `ground_dump.txt`) so that
//! two builds can be compared byte for byte. The second argument filters instances by
//! name.
use std::fmt::Write as _;
use std::time::Instant;

use pace_sim::{Problem, plan};

const WALKS: u64 = 3;
const STEPS: usize = 60;
/// Enumerations per timed batch, so that a batch is well above the clock resolution.
const REPS: u32 = 4;
const BATCHES: u32 = 5;

fn main() {
    let mut args = std::env::args().skip(1);
    let out_path = args.next().unwrap_or_else(|| "ground_dump.txt".to_owned());
    let filter = args.next().unwrap_or_default();
    let mut dump = String::new();
    let (mut all_states, mut all_enum_ns, mut all_succ, mut all_step_ns) =
        (0u64, 0u128, 0u64, 0u128);
    let (mut clone_ns, mut goal_ns) = (0u128, 0u128);
    let mut actions = Vec::new();
    for (idx, (task, seed)) in Problem::instance_names().into_iter().enumerate() {
        if !task.contains(&filter) {
            continue;
        }
        let p = Problem::load_instance(&task, Some(seed)).unwrap();
        let _ = writeln!(dump, "# {task} {seed}");
        let (mut states, mut enum_ns, mut succ, mut step_ns) = (0u64, 0u128, 0u64, 0u128);
        let mut planner = plan::FastPlanner::new(&p);
        for walk in 0..=WALKS {
            let mut rng = XorShift(0x9e37_79b9_7f4a_7c15 ^ (idx as u64 * 1000 + walk + 1));
            let mut s = p.initial_state();
            let steps = if walk < WALKS {
                STEPS
            } else {
                p.step_limit().unwrap_or(100) as usize
            };
            for step in 0..steps {
                // The best of a few batches: the machine is shared.
                let mut best = u128::MAX;
                for _ in 0..BATCHES {
                    let t = Instant::now();
                    for _ in 0..REPS {
                        actions.clear();
                        p.for_each_valid_action(&s, |a| actions.push(a));
                    }
                    best = best.min(t.elapsed().as_nanos() / u128::from(REPS));
                }
                enum_ns += best;
                states += 1;
                assert_eq!(actions, p.valid_actions(&s));
                let _ = writeln!(dump, "w{walk} s{step} {:016x}", s.fingerprint());
                let mut nexts = Vec::with_capacity(actions.len());
                let t = Instant::now();
                for a in &actions {
                    let mut next = s.clone();
                    let done = p.step(&mut next, a).unwrap().done;
                    nexts.push((next, done));
                }
                step_ns += t.elapsed().as_nanos();
                succ += actions.len() as u64;
                // The parts of a step that are not the transition itself.
                let t = Instant::now();
                for _ in &actions {
                    std::hint::black_box(s.clone());
                }
                clone_ns += t.elapsed().as_nanos();
                let t = Instant::now();
                for (next, _) in &nexts {
                    std::hint::black_box(p.is_goal(next));
                }
                goal_ns += t.elapsed().as_nanos();
                for (a, (next, done)) in actions.iter().zip(&nexts) {
                    assert!(p.is_valid(&s, a));
                    let _ = writeln!(
                        dump,
                        "  {} -> {:016x}{}",
                        p.action_text(a),
                        next.fingerprint(),
                        if *done { " done" } else { "" }
                    );
                }
                if actions.is_empty() {
                    break;
                }
                let pick = if walk < WALKS {
                    (rng.next() % actions.len() as u64) as usize
                } else {
                    match planner.next_action(&s) {
                        Ok(Some(a)) => actions.iter().position(|&b| b == a).unwrap(),
                        _ => break,
                    }
                };
                let (next, done) = nexts.swap_remove(pick);
                s = next;
                if done {
                    break;
                }
            }
        }
        println!(
            "{task} {seed}: {states} states, {:.0} ns/enumeration, {:.0} ns/successor (clone+step)",
            enum_ns as f64 / states as f64,
            step_ns as f64 / succ.max(1) as f64
        );
        all_states += states;
        all_enum_ns += enum_ns;
        all_succ += succ;
        all_step_ns += step_ns;
    }
    println!(
        "overall: {all_states} states, {:.0} ns/enumeration, {:.0} ns/successor (clone+step), {:.0} ns/state successors",
        all_enum_ns as f64 / all_states as f64,
        all_step_ns as f64 / all_succ.max(1) as f64,
        all_step_ns as f64 / all_states as f64
    );
    println!(
        "of a successor: {:.0} ns clone, {:.0} ns goal test, {:.0} ns the rest (is_valid and the transition)",
        clone_ns as f64 / all_succ as f64,
        goal_ns as f64 / all_succ as f64,
        (all_step_ns - clone_ns - goal_ns) as f64 / all_succ as f64
    );
    std::fs::write(&out_path, dump).unwrap();
}

struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}
