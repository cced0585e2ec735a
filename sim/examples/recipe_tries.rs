//! Prints every try of the recipe planner on one instance: `recipe_tries TASK [SEED [N]]`
//! (the last N actions of each try, default 15). `SHOW=1` prints the goal and the initial
//! observation first; `SHOW_END=1` prints the state each try ends in.
use std::error::Error;

use pace_sim::{Problem, recipe::Recipe};

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let task = args.next().ok_or("usage: recipe_tries TASK [SEED [N]]")?;
    let seed = args
        .next()
        .map(|s| s.parse::<u64>().map_err(|e| format!("SEED {s:?}: {e}")))
        .transpose()?;
    let shown: usize = args
        .next()
        .map_or(Ok(15), |s| s.parse().map_err(|e| format!("N {s:?}: {e}")))?;
    let p = Problem::load_instance(&task, seed)?;
    let limit = p.step_limit().unwrap_or(100);
    if std::env::var_os("SHOW").is_some() {
        println!(
            "{}\n{}",
            p.goal_description(),
            p.observation_text(&p.initial_state())
        );
    }
    for t in Recipe::new(&p).tries(&p, &p.initial_state(), 3 * limit) {
        println!(
            "binding {:?} variant {} -> {:?} after {} steps",
            t.binding,
            t.variant,
            t.stop,
            t.actions.len()
        );
        for x in &t.actions[t.actions.len().saturating_sub(shown)..] {
            println!("   {}", p.action_text(x));
        }
        if std::env::var_os("SHOW_END").is_some() {
            let mut s = p.initial_state();
            for x in &t.actions {
                p.step(&mut s, x)?;
            }
            println!("{}", p.observation_text(&s));
        }
    }
    Ok(())
}
