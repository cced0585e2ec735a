//! Prints every try of the recipe planner on one instance: `recipe_tries TASK SEED [N]`
//! (the last N actions of each try, default 15).
use pace_sim::{Problem, recipe::Recipe};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let p = Problem::load_instance(&a[1], a.get(2).map(|s| s.parse().unwrap())).unwrap();
    let n: usize = a.get(3).map_or(15, |s| s.parse().unwrap());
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
        for x in &t.actions[t.actions.len().saturating_sub(n)..] {
            println!("   {}", p.action_text(x));
        }
        if std::env::var_os("SHOW_END").is_some() {
            let mut s = p.initial_state();
            for x in &t.actions {
                p.step(&mut s, x).unwrap();
            }
            println!("{}", p.observation_text(&s));
        }
    }
}
