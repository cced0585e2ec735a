//! Runs the episodes of an evaluation: plans them (methods x instances, minus what the
//! episodes file already holds), runs them on `jobs` worker threads, and appends each
//! finished episode to the file as it arrives. Ctrl-C stops taking new episodes; a
//! real-time episode in flight is cancelled and not stored, so a rerun resumes.

use super::store::{EpisodeKey, EpisodeMetrics, EpisodeRow, ROW_VERSION, RunIdentity, Store};
use crate::config::MethodConfig;
use crate::episode::{EpisodeError, synthetic_server_with};
use crate::events::EndReason;
use crate::oracle::RobotouilleOracle;
use crate::run::virtual_time::{VirtualSetup, run_virtual};
use crate::run::{RunSpec, Summary, run_episode};
use pace_llm_bridge::synthetic::ModelParams;
use pace_llm_bridge::{Dialect, ServerConfig};
use pace_sim::Problem;
use serde_json::Value;
use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The clock an evaluation runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvalClock {
    /// The deterministic virtual-time mode: success tables in seconds.
    Virtual,
    /// Real time: threads, iceoryx2, the wall clock; the only mode with a real server.
    Real,
}

impl EvalClock {
    /// `virtual` or `real`.
    pub fn name(self) -> &'static str {
        match self {
            EvalClock::Virtual => "virtual",
            EvalClock::Real => "real",
        }
    }
}

/// A method to run: its name, configuration and configuration hash.
#[derive(Debug, Clone)]
pub struct MethodEntry {
    /// The name (a preset or the TOML file's `name`).
    pub name: String,
    /// The configuration.
    pub config: MethodConfig,
    /// [`method_hash`] of it.
    pub hash: String,
}

/// The hash of a method's configuration without its name (two names of one
/// configuration share their episodes).
pub fn method_hash(m: &MethodConfig) -> (String, Value) {
    let mut anon = m.clone();
    anon.name.clear();
    anon.base = None;
    let v = serde_json::to_value(&anon).unwrap_or(Value::Null);
    (super::store::hash_json(&v), v)
}

impl MethodEntry {
    /// The entry of `config`.
    pub fn new(config: MethodConfig) -> Self {
        let (hash, _) = method_hash(&config);
        MethodEntry {
            name: config.name.clone(),
            config,
            hash,
        }
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct EvalPlan {
    /// The methods, deduplicated by name.
    pub methods: Vec<MethodEntry>,
    /// Tasks and their seeds.
    pub instances: Vec<(String, Vec<u64>)>,
    /// The clock.
    pub clock: EvalClock,
    /// Wall seconds per nominal second (real time; 1 in virtual time, where it only
    /// scales the model's rates and the action durations together).
    pub time_scale: f64,
    /// Worker threads. In real time worker w pins its episodes' execution thread and
    /// watchdog to core w mod cores and their reasoning thread to the next core (when
    /// `rt` is not off), so two workers never share an execution core on 2 cores.
    pub jobs: usize,
    /// Real-time policy of the real-time episodes' execution threads (off, warn, strict).
    pub rt: pace_drivers::rt::RtPolicy,
    /// The synthetic model (`None` with a real server).
    pub model: Option<ModelParams>,
    /// A real server.
    pub server: Option<ServerConfig>,
    /// `paper` (budgets in tokens only) or `executive` (with the deadline cut).
    pub budgets: String,
    /// Keep the Gantt charts of this many episodes per method (of those run now).
    pub gantt: usize,
    /// The output folder (charts go to `gantt/` in it).
    pub out: PathBuf,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

impl EvalPlan {
    /// The run identity its episodes are stored under.
    pub fn identity(&self) -> RunIdentity {
        RunIdentity {
            clock: self.clock.name().into(),
            time_scale: self.time_scale,
            model: self.model.clone(),
            server: self.server.as_ref().map(|s| super::store::ServerIdentity {
                url: s.base_url.clone(),
                dialect: format!("{:?}", s.dialect).to_ascii_lowercase(),
                model: s.model.clone(),
                endpoint: format!("{:?}", s.endpoint).to_ascii_lowercase(),
            }),
        }
    }

    /// Every episode key of the plan, in plan order (method, task, seed), deduplicated.
    pub fn keys(&self) -> Vec<(EpisodeKey, usize)> {
        let mut seen = HashSet::new();
        let mut out = Vec::new();
        for (mi, m) in self.methods.iter().enumerate() {
            for (task, seeds) in &self.instances {
                for &seed in seeds {
                    let k = (m.hash.clone(), task.clone(), seed);
                    if seen.insert(k.clone()) {
                        out.push((k, mi));
                    }
                }
            }
        }
        out
    }
}

/// How a run went.
#[derive(Debug, Clone, Default)]
pub struct RunReport {
    /// Episodes in the plan.
    pub planned: usize,
    /// Episodes found in the file and skipped.
    pub skipped: usize,
    /// Episodes run now.
    pub ran: usize,
    /// Wall time of this run, s.
    pub wall_s: f64,
    /// Ctrl-C stopped it before the end.
    pub interrupted: bool,
    /// Gantt charts written.
    pub charts: Vec<PathBuf>,
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// An option is wrong; nothing ran.
    #[error("{0}")]
    Options(String),
    /// The episodes file.
    #[error(transparent)]
    Store(#[from] super::store::StoreError),
    /// An episode could not run (the episodes before it are stored).
    #[error("{method} on {task} seed {seed}: {source}")]
    Episode {
        /// The method.
        method: String,
        /// The task.
        task: String,
        /// The seed.
        seed: u64,
        /// The error.
        source: EpisodeError,
    },
    /// Writing a report file failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

struct Job {
    method: usize,
    task: String,
    seed: u64,
    problem: Arc<Problem>,
    chart: bool,
}

/// Runs what `plan` needs and `store` lacks.
pub fn execute(plan: &EvalPlan, store: &mut Store) -> Result<RunReport, EvalError> {
    let started = Instant::now();
    for m in &plan.methods {
        let (_, v) = method_hash(&m.config);
        store.check_method(&m.name, &m.hash, &v)?;
    }
    let done: HashSet<EpisodeKey> = store.rows().iter().map(|r| r.key()).collect();
    let keys = plan.keys();
    let mut report = RunReport {
        planned: keys.len(),
        ..Default::default()
    };
    let mut problems: BTreeMap<(String, u64), Arc<Problem>> = BTreeMap::new();
    let mut charts_left: Vec<usize> = vec![plan.gantt; plan.methods.len()];
    let mut jobs = Vec::new();
    for ((_, task, seed), mi) in keys {
        let chart = charts_left[mi] > 0;
        if done.contains(&(plan.methods[mi].hash.clone(), task.clone(), seed)) {
            report.skipped += 1;
            continue;
        }
        if chart {
            charts_left[mi] -= 1;
        }
        let problem = match problems.get(&(task.clone(), seed)) {
            Some(p) => p.clone(),
            None => {
                let p = Arc::new(
                    Problem::load_instance(&task, Some(seed))
                        .map_err(|e| EvalError::Options(e.to_string()))?,
                );
                problems.insert((task.clone(), seed), p.clone());
                p
            }
        };
        jobs.push(Job {
            method: mi,
            task,
            seed,
            problem,
            chart,
        });
    }
    if jobs.is_empty() {
        report.wall_s = started.elapsed().as_secs_f64();
        return Ok(report);
    }
    if plan.gantt > 0 {
        let dir = plan.out.join("gantt");
        std::fs::create_dir_all(&dir).map_err(|source| EvalError::Write { path: dir, source })?;
    }

    let bar = progress_bar(plan.progress, jobs.len() as u64);
    let stop = Arc::new(AtomicBool::new(false));
    let (job_tx, job_rx) = crossbeam_channel::bounded::<Job>(jobs.len());
    for j in jobs {
        let _ = job_tx.send(j);
    }
    drop(job_tx);
    type Done = (Job, Result<Summary, EpisodeError>, f64);
    let (done_tx, done_rx) = crossbeam_channel::unbounded::<Done>();
    let identity = plan.identity();
    let run_hash = identity.hash();
    let commit = env!("PACE_COMMIT");

    let outcome = std::thread::scope(|scope| -> Result<(), EvalError> {
        for worker in 0..plan.jobs.max(1) {
            let (rx, tx, stop) = (job_rx.clone(), done_tx.clone(), stop.clone());
            scope.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let Ok(job) = rx.recv() else { break };
                    let t = Instant::now();
                    let r = run_one(plan, &job, &stop, worker);
                    if tx.send((job, r, t.elapsed().as_secs_f64())).is_err() {
                        break;
                    }
                }
            });
        }
        drop(done_tx);
        let mut first_error = None;
        loop {
            if termination_requested() && !stop.swap(true, Ordering::Relaxed) {
                report.interrupted = true;
                bar.println("pace eval: stop requested; finishing the episodes in flight");
            }
            let (job, result, wall_s) = match done_rx.recv_timeout(Duration::from_millis(50)) {
                Ok(d) => d,
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => continue,
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            };
            let m = &plan.methods[job.method];
            let mut s = match result {
                Ok(s) => s,
                Err(source) => {
                    stop.store(true, Ordering::Relaxed);
                    first_error.get_or_insert(EvalError::Episode {
                        method: m.name.clone(),
                        task: job.task.clone(),
                        seed: job.seed,
                        source,
                    });
                    continue;
                }
            };
            if s.end == EndReason::Interrupted {
                // Cancelled, not finished: it runs again on the next invocation.
                stop.store(true, Ordering::Relaxed);
                report.interrupted = true;
                continue;
            }
            s.model = plan.model.clone();
            if job.chart {
                let short = job
                    .task
                    .split_once('/')
                    .map(|(_, n)| n)
                    .unwrap_or(&job.task);
                let path = plan
                    .out
                    .join("gantt")
                    .join(format!("{}_{short}_{}.svg", m.name, job.seed));
                std::fs::write(&path, crate::gantt::svg(&s)).map_err(|source| {
                    EvalError::Write {
                        path: path.clone(),
                        source,
                    }
                })?;
                report.charts.push(path);
            }
            let (_, method_config) = method_hash(&m.config);
            store.append(EpisodeRow {
                v: ROW_VERSION,
                method: m.name.clone(),
                method_hash: m.hash.clone(),
                method_config,
                task: job.task.clone(),
                seed: job.seed,
                run_hash: run_hash.clone(),
                run: identity.clone(),
                commit: commit.into(),
                wall_s,
                finished_unix_s: std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0),
                metrics: EpisodeMetrics::of(&s),
            })?;
            report.ran += 1;
            bar.set_message(format!("{} {} {}", m.name, job.task, job.seed));
            bar.inc(1);
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    });
    bar.finish_and_clear();
    report.wall_s = started.elapsed().as_secs_f64();
    outcome.map(|()| report)
}

/// SIGINT or SIGTERM since the last call (iceoryx2's handler, which the real-time
/// episodes use too).
fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

fn progress_bar(visible: bool, n: u64) -> indicatif::ProgressBar {
    if !visible {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(n);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {pos}/{len} episodes, ETA {eta} {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// The execution and reasoning cores of real-time worker `worker` on `cores` cores.
pub fn worker_cores(worker: usize, cores: usize) -> (usize, usize) {
    let cores = cores.max(1);
    (worker % cores, (worker + 1) % cores)
}

fn run_one(
    plan: &EvalPlan,
    job: &Job,
    stop: &Arc<AtomicBool>,
    worker: usize,
) -> Result<Summary, EpisodeError> {
    let m = &plan.methods[job.method];
    let mut method = m.config.clone();
    method.name = m.name.clone();
    let virtual_server = || ServerConfig::new("http://virtual.invalid", Dialect::Vllm);
    let mut spec = RunSpec::new(job.problem.clone(), method, virtual_server());
    spec.time_scale = plan.time_scale;
    spec.stop = Some(stop.clone());
    match plan.clock {
        EvalClock::Virtual => {
            let params = plan
                .model
                .as_ref()
                .ok_or("virtual time runs the synthetic model only")?;
            let setup = VirtualSetup {
                model: params.config(job.seed, plan.time_scale),
                oracle: Arc::new(RobotouilleOracle::new((*job.problem).clone())),
                faults: Default::default(),
            };
            Ok(run_virtual(&spec, setup)?)
        }
        EvalClock::Real => {
            spec.rt = plan.rt;
            (spec.exec_core, spec.reason_core) =
                worker_cores(worker, pace_drivers::rt::online_cores());
            let _server = match (&plan.server, &plan.model) {
                (Some(s), _) => {
                    spec.server = s.clone();
                    None
                }
                (None, Some(params)) => {
                    let (server, c) =
                        synthetic_server_with(&job.problem, params, job.seed, plan.time_scale)?;
                    spec.server = c;
                    Some(server)
                }
                (None, None) => return Err("no server and no synthetic model".into()),
            };
            Ok(run_episode(&spec)?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::worker_cores;

    #[test]
    fn workers_take_execution_cores_in_turn_and_reason_on_the_next() {
        assert_eq!(worker_cores(0, 2), (0, 1));
        assert_eq!(worker_cores(1, 2), (1, 0));
        assert_eq!(worker_cores(2, 2), (0, 1));
        assert_eq!(worker_cores(3, 4), (3, 0));
        // One core: everything on it.
        assert_eq!(worker_cores(5, 1), (0, 0));
        assert_eq!(worker_cores(1, 0), (0, 0));
    }
}
