//! `pace sim ...`: the Robotouille world model from the command line.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use clap::{Args, Subcommand};
use pace_sim::{Domain, Problem, plan};

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// List the embedded tasks, their seeds, Robotouille's per-task optimal steps and the
    /// step limit derived from them.
    List {
        /// Print one JSON object per task.
        #[arg(long)]
        json: bool,
    },
    /// Plan an instance: optimally with A* (default), exhaustively with BFS, or fast.
    Solve {
        #[command(flatten)]
        instance: InstanceArgs,
        /// Use the fast planner (the oracle's: kitchen recipe, lookahead where it is stuck):
        /// milliseconds, not guaranteed optimal.
        #[arg(long, conflicts_with = "bfs")]
        fast: bool,
        /// Use exhaustive breadth-first search (optimal, slow on large tasks).
        #[arg(long)]
        bfs: bool,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 120)]
        time_limit: u64,
        /// Give up after storing this many states.
        #[arg(long, default_value_t = 8_000_000)]
        state_limit: usize,
        /// Print the result as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Replay actions (one per line, a JSON list of strings, or a trace file with
    /// `steps[].action`) and print a record per step in Robotouille's trace format.
    Trace {
        #[command(flatten)]
        instance: InstanceArgs,
        /// File with the actions to replay.
        #[arg(long)]
        actions: PathBuf,
        /// Print one JSON record per line (the golden-trace record format).
        #[arg(long)]
        json: bool,
    },
    /// Play an instance interactively: type an action's number or its text.
    Play {
        #[command(flatten)]
        instance: InstanceArgs,
    },
}

/// Which problem to load.
#[derive(Debug, Args)]
pub struct InstanceArgs {
    /// Embedded task, e.g. `synchronous/0_cheese_sandwich`.
    #[arg(long, default_value = "synchronous/0_cheese_sandwich")]
    pub task: String,
    /// Instance seed (42, 84, ..., 420); omitted means the unseeded base task.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Load this environment JSON instead of an embedded task.
    #[arg(long, conflicts_with_all = ["seed"])]
    pub instance: Option<PathBuf>,
    /// Use this domain JSON instead of the embedded Robotouille domain.
    #[arg(long)]
    pub domain: Option<PathBuf>,
}

impl InstanceArgs {
    pub fn load(&self) -> Result<Problem, String> {
        let domain = match &self.domain {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
                Some(Arc::new(
                    Domain::from_json(&path.display().to_string(), &text)
                        .map_err(|e| e.to_string())?,
                ))
            }
            None => None,
        };
        match (&self.instance, domain) {
            (Some(path), domain) => Problem::load_env_file(domain, path).map_err(|e| e.to_string()),
            (None, None) => {
                Problem::load_instance(&self.task, self.seed).map_err(|e| e.to_string())
            }
            (None, Some(_)) => Err(
                "--domain needs --instance FILE (the embedded tasks use the embedded domain)"
                    .into(),
            ),
        }
    }

    fn label(&self) -> String {
        match (&self.instance, self.seed) {
            (Some(p), _) => p.display().to_string(),
            (None, Some(s)) => format!("{} seed {s}", self.task),
            (None, None) => format!("{} (base task)", self.task),
        }
    }
}

pub fn run(cmd: SimCommand) -> ExitCode {
    let result = match cmd {
        SimCommand::List { json } => list(json),
        SimCommand::Solve {
            instance,
            fast,
            bfs,
            time_limit,
            state_limit,
            json,
        } => solve(&instance, fast, bfs, time_limit, state_limit, json),
        SimCommand::Trace {
            instance,
            actions,
            json,
        } => trace(&instance, &actions, json),
        SimCommand::Play { instance } => play(&instance),
    };
    match result {
        Ok(code) => code,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
    }
}

fn list(json: bool) -> Result<ExitCode, String> {
    for t in pace_sim::tasks() {
        if json {
            println!("{}", serde_json::to_string(&t).map_err(|e| e.to_string())?);
        } else {
            let seeds: Vec<String> = t.seeds.iter().map(u64::to_string).collect();
            println!(
                "{:<75} optimal_steps(config) {:>3}  step_limit {:>3}  seeds {}",
                t.task,
                t.config_optimal_steps,
                t.step_limit,
                seeds.join(",")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn solve(
    instance: &InstanceArgs,
    fast: bool,
    bfs: bool,
    time_limit: u64,
    state_limit: usize,
    json: bool,
) -> Result<ExitCode, String> {
    let problem = instance.load()?;
    let limits = plan::Limits {
        max_states: state_limit,
        time: Some(Duration::from_secs(time_limit)),
        ..Default::default()
    };
    let start = problem.initial_state();
    let planner = if fast {
        "fast"
    } else if bfs {
        "bfs"
    } else {
        "astar"
    };
    let t0 = std::time::Instant::now();
    let result = if fast {
        plan::fast_plan(&problem, &start, &limits)
    } else if bfs {
        plan::bfs(&problem, &start, &limits)
    } else {
        plan::astar(&problem, &start, &limits)
    };
    let seconds = t0.elapsed().as_secs_f64();
    match result {
        Ok(p) => {
            let texts = replay_texts(&problem, &p.actions)?;
            if json {
                let out = serde_json::json!({
                    "instance": instance.label(),
                    "planner": planner,
                    "length": p.actions.len(),
                    "plan": texts,
                    "optimal": p.optimal,
                    "expanded": p.expanded,
                    "stored": p.stored,
                    "seconds": seconds,
                    "step_limit": problem.step_limit(),
                    "config_optimal_steps": problem.config_optimal_steps(),
                });
                println!("{out}");
            } else {
                println!(
                    "{}: {} plan of {} steps",
                    instance.label(),
                    planner,
                    p.actions.len()
                );
                for (i, t) in texts.iter().enumerate() {
                    println!("{:>3}. {t}", i + 1);
                }
                println!(
                    "optimal: {}  expanded: {}  stored: {}  time: {:.3} s  step limit: {}",
                    p.optimal,
                    p.expanded,
                    p.stored,
                    seconds,
                    problem
                        .step_limit()
                        .map_or("-".to_owned(), |l| l.to_string())
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => {
            if json {
                let out = serde_json::json!({
                    "instance": instance.label(),
                    "planner": planner,
                    "error": e.to_string(),
                    "seconds": seconds,
                });
                println!("{out}");
            }
            Err(format!("{}: {e}", instance.label()))
        }
    }
}

/// Action strings of a plan, produced by replaying it (texts are state-independent, but
/// replaying also checks the plan).
fn replay_texts(problem: &Problem, actions: &[pace_sim::Action]) -> Result<Vec<String>, String> {
    let mut state = problem.initial_state();
    let mut out = Vec::new();
    for a in actions {
        out.push(problem.action_text(a));
        problem.step(&mut state, a).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

fn read_actions(path: &PathBuf) -> Result<Vec<String>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let trimmed = text.trim_start();
    if trimmed.starts_with('[') || trimmed.starts_with('{') {
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| format!("{}:{}:{}: {e}", path.display(), e.line(), e.column()))?;
        let list = match &value {
            serde_json::Value::Array(a) => a.clone(),
            serde_json::Value::Object(o) => match o.get("steps") {
                Some(serde_json::Value::Array(steps)) => steps
                    .iter()
                    .map(|s| s.get("action").cloned().unwrap_or(serde_json::Value::Null))
                    .collect(),
                _ => {
                    return Err(format!(
                        "{}: field `steps`: expected a list of steps",
                        path.display()
                    ));
                }
            },
            _ => {
                return Err(format!(
                    "{}: expected a list of action strings",
                    path.display()
                ));
            }
        };
        list.into_iter()
            .enumerate()
            .map(|(i, v)| {
                v.as_str().map(str::to_owned).ok_or_else(|| {
                    format!(
                        "{}: item {i}: expected an action string, got {v}",
                        path.display()
                    )
                })
            })
            .collect()
    } else {
        Ok(text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(str::to_owned)
            .collect())
    }
}

fn trace(instance: &InstanceArgs, actions: &PathBuf, json: bool) -> Result<ExitCode, String> {
    let problem = instance.load()?;
    let actions = read_actions(actions)?;
    let mut state = problem.initial_state();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let emit =
        |out: &mut std::io::StdoutLock<'_>, rec: &pace_sim::TraceRecord| -> Result<(), String> {
            if json {
                let line = serde_json::to_string(rec).map_err(|e| e.to_string())?;
                writeln!(out, "{line}").map_err(|e| e.to_string())
            } else {
                match &rec.action {
                    Some(a) => writeln!(
                        out,
                        "t={} {a} (#{}) done={}",
                        rec.t,
                        rec.action_index.unwrap_or(0),
                        rec.done
                    ),
                    None => writeln!(
                        out,
                        "t=0 initial state, {} valid actions",
                        rec.valid_actions.len()
                    ),
                }
                .map_err(|e| e.to_string())
            }
        };
    emit(&mut out, &problem.trace_record(&state, 0, None))?;
    let mut t = 0u32;
    let mut rejected = 0usize;
    for (line, text) in actions.iter().enumerate() {
        let valid = problem.valid_action_texts(&state);
        match problem.parse_action(&state, text) {
            Ok(action) => {
                let index = valid.iter().position(|v| v == text.trim()).unwrap_or(0);
                let outcome = problem
                    .step(&mut state, &action)
                    .map_err(|e| e.to_string())?;
                t += 1;
                emit(
                    &mut out,
                    &problem.trace_record(&state, t, Some((text.trim().to_owned(), index))),
                )?;
                if outcome.done {
                    break;
                }
            }
            Err(e) => {
                // As in Robotouille: no step is consumed and the state is unchanged.
                rejected += 1;
                eprintln!("action {}: {}", line + 1, e.feedback());
            }
        }
    }
    let done = problem.is_goal(&state);
    if !json {
        writeln!(
            out,
            "steps: {t}  rejected: {rejected}  goal reached: {done}"
        )
        .map_err(|e| e.to_string())?;
    }
    Ok(ExitCode::SUCCESS)
}

fn play(instance: &InstanceArgs) -> Result<ExitCode, String> {
    let problem = instance.load()?;
    let mut state = problem.initial_state();
    let stdin = std::io::stdin();
    let mut steps = 0u32;
    let limit = problem.step_limit();
    loop {
        let valid = problem.valid_action_texts(&state);
        println!("\n{}", problem.state_text(&state));
        println!("\nGoal: {}", problem.goal_description());
        println!(
            "Step {steps}{}. Valid actions:",
            limit.map_or(String::new(), |l| format!(" of {l}"))
        );
        for (i, a) in valid.iter().enumerate() {
            println!("{:>3}. {a}", i + 1);
        }
        print!("> ");
        std::io::stdout().flush().map_err(|e| e.to_string())?;
        let mut line = String::new();
        if stdin
            .lock()
            .read_line(&mut line)
            .map_err(|e| e.to_string())?
            == 0
        {
            println!();
            return Ok(ExitCode::SUCCESS);
        }
        let line = line.trim();
        if line.eq_ignore_ascii_case("quit") || line.eq_ignore_ascii_case("exit") {
            return Ok(ExitCode::SUCCESS);
        }
        let parsed = match line.parse::<usize>() {
            Ok(n) if n >= 1 && n <= valid.len() => problem.parse_action(&state, &valid[n - 1]),
            _ => problem.parse_action_tolerant(&state, line),
        };
        match parsed {
            Ok(a) => {
                let outcome = problem.step(&mut state, &a).map_err(|e| e.to_string())?;
                steps += 1;
                if outcome.done {
                    println!("\nGoal reached in {steps} steps.");
                    return Ok(ExitCode::SUCCESS);
                }
                if limit.is_some_and(|l| steps >= l) {
                    println!("\nStep limit reached without the goal.");
                    return Ok(ExitCode::from(1));
                }
            }
            Err(e) => println!("Error Feedback: {}", e.feedback()),
        }
    }
}
