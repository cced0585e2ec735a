//! `pace actuator`: an external actuator process that serves the iceoryx2 protocol backed by
//! the simulated actuator. This is the template to copy for a real robot driver: replace
//! the [`SimActuator`] by a type that implements [`crate::api::Actuator`] for the robot and
//! keep [`ActuatorServer`] as it is. Its `world_fingerprint` must report the robot's real
//! world: a restarted `pace actuator` starts with the instance's initial world, which an
//! executive recovering from the restart accepts only if nothing had changed the world.

use std::sync::atomic::AtomicBool;

use crate::ipc::{ActuatorServer, ServeError, ServeSetupError, ServeStats, ServerConfig};
use crate::rt::{self, RtConfig, RtError, RtPolicy};
use crate::sim::SimActuator;
use crate::time::{MonotonicClock, Nanos};
use crate::timeline::{DurationNoise, FaultPlan, MAX_FAIL_STEPS, TimeModel, TimelineConfig};
use crate::world::SimWorld;

/// Options of `pace actuator` (also the `pace-actuator` binary of this crate).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct ActuatorArgs {
    /// Per-run service prefix (services are `<prefix>/actuator/command` and `.../state`).
    #[cfg_attr(feature = "cli", arg(long))]
    pub prefix: String,
    /// Robotouille task of the simulated world.
    #[cfg_attr(
        feature = "cli",
        arg(long, default_value = "synchronous/0_cheese_sandwich")
    )]
    pub task: String,
    /// Instance seed of the task.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 42))]
    pub seed: u64,
    /// Factor on every action duration (0.01 = 100x faster).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 1.0))]
    pub time_scale: f64,
    /// Duration of wait / no-op actions, nominal seconds.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 1.0))]
    pub noop_secs: f64,
    /// Relative standard deviation of the duration noise (0 = none).
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0.0))]
    pub noise_sigma: f64,
    /// Probability that an action fails.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 0.0))]
    pub fail_probability: f64,
    /// Steps that always fail (repeatable).
    #[cfg_attr(feature = "cli", arg(long = "fail-step"))]
    pub fail_steps: Vec<u32>,
    /// Seed of the noise and fault generator.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 42))]
    pub timeline_seed: u64,
    /// State heartbeat period, milliseconds.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 10))]
    pub heartbeat_ms: u64,
    /// Core to pin the serving thread to.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 1))]
    pub core: usize,
    /// Pinning / SCHED_FIFO / mlockall policy: off, warn, strict.
    #[cfg_attr(feature = "cli", arg(long, default_value = "off"))]
    pub rt: RtPolicy,
    /// SCHED_FIFO priority.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = 80))]
    pub fifo_priority: i32,
}

/// Why `pace actuator` stopped.
#[derive(Debug, thiserror::Error)]
pub enum ActuatorRunError {
    /// The options are inconsistent.
    #[error("invalid options: {0}")]
    Options(String),
    /// The world could not be loaded.
    #[error("cannot load the world: {0}")]
    World(#[from] pace_sim::LoadError),
    /// A strict real-time measure failed.
    #[error(transparent)]
    Rt(#[from] RtError),
    /// The services could not be set up.
    #[error(transparent)]
    Setup(#[from] ServeSetupError),
    /// Serving failed.
    #[error(transparent)]
    Serve(#[from] ServeError),
}

impl ActuatorArgs {
    /// The timeline configuration these options describe.
    pub fn timeline(&self) -> Result<TimelineConfig, ActuatorRunError> {
        if !(self.time_scale.is_finite() && self.time_scale > 0.0) {
            return Err(ActuatorRunError::Options(
                "--time-scale must be positive".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.fail_probability) {
            return Err(ActuatorRunError::Options(
                "--fail-probability must be in [0, 1]".into(),
            ));
        }
        let mut faults = FaultPlan::fail_steps(&self.fail_steps).map_err(|_| {
            ActuatorRunError::Options(format!("at most {MAX_FAIL_STEPS} --fail-step values"))
        })?;
        faults.fail_probability = self.fail_probability;
        Ok(TimelineConfig {
            model: TimeModel {
                noop: Nanos::from_secs_f64(self.noop_secs),
                ..TimeModel::scaled(self.time_scale)
            },
            noise: DurationNoise {
                sigma: self.noise_sigma.max(0.0),
                ..DurationNoise::default()
            },
            faults,
            seed: self.timeline_seed,
        })
    }
}

/// Runs the actuator process until `stop` is set or SIGINT / SIGTERM arrives.
pub fn run_actuator(
    args: &ActuatorArgs,
    stop: &AtomicBool,
) -> Result<ServeStats, ActuatorRunError> {
    let timeline = args.timeline()?;
    let report = rt::apply(&RtConfig::all(args.rt, args.core, args.fifo_priority))?;
    if report.degraded() {
        tracing::warn!("pace actuator runs with degraded real-time settings: {report:?}");
    }
    let world = SimWorld::load(&args.task, Some(args.seed))?;
    let initial = world.initial_state();
    let actuator = SimActuator::new(world, initial, MonotonicClock, timeline);
    let mut cfg = ServerConfig::new(&args.prefix);
    cfg.heartbeat = Nanos::from_millis(args.heartbeat_ms.max(1));
    let mut server = ActuatorServer::new(actuator, cfg)?;
    tracing::info!(
        "pace actuator serving under prefix {:?} (pid {})",
        args.prefix,
        std::process::id()
    );
    // Line on stdout so a parent process knows the services are up.
    println!("ready prefix={} pid={}", args.prefix, std::process::id());
    Ok(server.run(stop)?)
}
