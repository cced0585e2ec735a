//! How much faster than real time `pace run --clock virtual` is: every synchronous
//! instance (10 tasks x the testing seeds) at time scale 1, the nominal episode time
//! (what a real run at time scale 1 would take on the wall) over the wall time the
//! virtual run took, per episode; plus two runs of each instance compared for
//! determinism.
//!
//! `cargo run --release -p pace-bench --bin virtual_speed -- [--method pace] [--seeds N]`

use std::time::Instant;

use clap::Parser;
use pace_executive::episode::{self, EpisodeOptions};
use serde_json::json;

#[derive(Debug, Parser)]
#[command(
    name = "virtual_speed",
    about = "Speed-up of the virtual-time mode over real time"
)]
struct Args {
    /// Method preset.
    #[arg(long, default_value = "pace")]
    method: String,
    /// Testing seeds per task (up to 10).
    #[arg(long, default_value_t = 10)]
    seeds: usize,
    /// Write the result JSON here too.
    #[arg(long)]
    json_out: Option<std::path::PathBuf>,
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> std::process::ExitCode {
    let a = Args::parse();
    let tasks: Vec<_> = pace_sim::tasks()
        .into_iter()
        .filter(|t| t.category == "synchronous")
        .collect();
    let seeds: Vec<u64> = pace_sim::testing_seeds()
        .into_iter()
        .take(a.seeds)
        .collect();
    let mut speedups = Vec::new();
    let (mut nominal_total, mut wall_total) = (0.0, 0.0);
    let mut identical = 0usize;
    let mut rows = Vec::new();
    for t in &tasks {
        for &seed in &seeds {
            let o = EpisodeOptions {
                task: t.task.clone(),
                seed,
                method: a.method.clone(),
                time_scale: 1.0,
                clock: "virtual".into(),
                ..EpisodeOptions::default()
            };
            let started = Instant::now();
            let s = match episode::run(&o) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("virtual_speed: {} seed {seed}: {e}", t.task);
                    return std::process::ExitCode::FAILURE;
                }
            };
            let wall = started.elapsed().as_secs_f64();
            let again = episode::run(&o)
                .map(|s2| serde_json::to_string(&s2).ok() == serde_json::to_string(&s).ok());
            identical += usize::from(again.unwrap_or(false));
            // The episode as a real run at time scale 1 would take it.
            let nominal = s.pipeline_measured_s;
            nominal_total += nominal;
            wall_total += wall;
            speedups.push(nominal / wall);
            println!(
                "{:<52} seed {seed:>3}  {:>3} steps  {:>8.1} s nominal  {:>8.2} ms wall  x{:>8.0}",
                t.task,
                s.steps,
                nominal,
                wall * 1e3,
                nominal / wall
            );
            rows.push(json!({"task": t.task, "seed": seed, "steps": s.steps,
                "nominal_s": nominal, "wall_s": wall, "end": s.end}));
        }
    }
    speedups.sort_by(f64::total_cmp);
    let n = speedups.len();
    let out = json!({
        "method": a.method,
        "episodes": n,
        "identical_reruns": identical,
        "speedup_p50": percentile(&speedups, 0.5),
        "speedup_min": speedups.first().copied().unwrap_or(0.0),
        "speedup_p10": percentile(&speedups, 0.1),
        "speedup_pooled": nominal_total / wall_total,
        "nominal_total_s": nominal_total,
        "wall_total_s": wall_total,
        "machine": pace_drivers::rt::MachineFacts::read().to_string(),
        "episodes_detail": rows,
    });
    println!(
        "virtual_speed: {n} episodes, {identical} identical on rerun; speed-up over real time at time scale 1: pooled x{:.0}, p50 x{:.0}, p10 x{:.0}, min x{:.0} ({:.1} nominal s in {:.2} wall s)",
        nominal_total / wall_total,
        percentile(&speedups, 0.5),
        percentile(&speedups, 0.1),
        speedups.first().copied().unwrap_or(0.0),
        nominal_total,
        wall_total
    );
    println!("{out}");
    if let Some(p) = &a.json_out
        && let Err(e) = std::fs::write(p, out.to_string())
    {
        eprintln!("virtual_speed: cannot write {}: {e}", p.display());
        return std::process::ExitCode::FAILURE;
    }
    std::process::ExitCode::SUCCESS
}
