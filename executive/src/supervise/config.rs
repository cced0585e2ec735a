//! `pace supervise --config FILE`: the supervisor's TOML configuration. Every field has a
//! default, so no file is needed: the synthetic server and the simulated actuator, with
//! the defaults of `pace run` ([`EpisodeOptions::default`]) for every episode option
//! left out.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::episode::EpisodeOptions;

/// Default goal queue capacity.
pub const DEFAULT_QUEUE_CAPACITY: usize = 8;
/// Default status rate, Hz.
pub const DEFAULT_STATUS_HZ: f64 = 5.0;
/// Default trace folder.
pub const DEFAULT_TRACE_DIR: &str = "pace-supervise";
/// Default `[episode] server_outage`: how long a goal waits out a failing reasoning
/// server (retrying, nothing dispatched) before it fails, wall seconds. `pace run`'s
/// default is 0; a supervisor on a robot rides out a restart of its server.
pub const DEFAULT_SERVER_OUTAGE_S: f64 = 60.0;

/// The supervisor's configuration.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SuperviseConfig {
    /// Goals that may wait (the running one not counted); one more is rejected as
    /// `queue_full`.
    pub queue_capacity: usize,
    /// Heartbeat rate of the status service, Hz (status is also published on change).
    pub status_hz: f64,
    /// Folder of the traces: each supervisor run writes `run-<unix s>-<pid>/` in it, with
    /// `supervisor.jsonl` and one `goal-<id>.jsonl` per episode.
    pub trace_dir: PathBuf,
    /// The Prometheus text endpoint (`GET /metrics`), loopback only; absent: off
    /// (`pace supervise --metrics` overrides).
    pub metrics: Option<std::net::SocketAddr>,
    /// The episodes' options (those of `pace run`; left out: `pace run`'s default).
    pub episode: EpisodeConfig,
}

impl Default for SuperviseConfig {
    fn default() -> Self {
        SuperviseConfig {
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            status_hz: DEFAULT_STATUS_HZ,
            trace_dir: PathBuf::from(DEFAULT_TRACE_DIR),
            metrics: None,
            episode: EpisodeConfig::default(),
        }
    }
}

/// The options of `pace run` that a supervisor's episodes share (`[episode]`). A goal
/// names its task, seed and (optionally) method; everything else comes from here.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeConfig {
    /// Method preset of goals that name none (`pace run --method`).
    pub method: Option<String>,
    /// `--time-scale`.
    pub time_scale: Option<f64>,
    /// `--server` (absent: the in-process synthetic server).
    pub server: Option<String>,
    /// `--dialect`.
    pub dialect: Option<String>,
    /// `--model`.
    pub model: Option<String>,
    /// `--endpoint`.
    pub endpoint: Option<String>,
    /// `--synthetic-tokens-per-s`.
    pub synthetic_tokens_per_s: Option<f64>,
    /// `--profile`.
    pub profile: Option<String>,
    /// `--rt`.
    pub rt: Option<String>,
    /// `--actuator` (`sim` or `iceoryx2`).
    pub actuator: Option<String>,
    /// `--actuator-prefix`.
    pub actuator_prefix: Option<String>,
    /// `--actuator-timeout`.
    pub actuator_timeout: Option<f64>,
    /// `--fallback-server` (each `URL` or `DIALECT=URL`), asked in order when the server
    /// in use fails.
    pub fallback_servers: Option<Vec<String>>,
    /// `--server-outage` (default here [`DEFAULT_SERVER_OUTAGE_S`], not `pace run`'s 0).
    pub server_outage: Option<f64>,
    /// `--actuator-recovery` (seconds a lost external actuator may take to come back).
    pub actuator_recovery_timeout: Option<f64>,
    /// `--stage-restarts` (restarts of a stage thread that panics mid-episode).
    pub stage_restarts: Option<u32>,
    /// `--exec-core`: the execution thread's and the watchdog's core.
    pub exec_core: Option<usize>,
    /// `--reason-core`: the reasoning thread's core.
    pub reason_core: Option<usize>,
}

/// Why the configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this schema (unknown fields included).
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message (with the line).
        message: String,
    },
    /// A value is out of range.
    #[error("{field}: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl SuperviseConfig {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        let c = Self::parse(&text).map_err(|message| ConfigError::Parse {
            path: path.to_owned(),
            message,
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Parses TOML text (unchecked values; see [`SuperviseConfig::validate`]).
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Checks the values, the episode options included (without starting anything).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, reason: String| Err(ConfigError::Invalid { field, reason });
        if self.queue_capacity == 0 {
            return bad("queue_capacity", "must be >= 1".into());
        }
        if !(self.status_hz.is_finite() && self.status_hz > 0.0 && self.status_hz <= 1000.0) {
            return bad(
                "status_hz",
                format!("must be in (0, 1000], not {}", self.status_hz),
            );
        }
        if let Some(a) = self.metrics
            && !a.ip().is_loopback()
        {
            return bad(
                "metrics",
                format!("{a}: only a loopback address (127.0.0.1 or ::1) is served"),
            );
        }
        crate::episode::check(&self.episode_options()).map_err(|e| ConfigError::Invalid {
            field: "episode",
            reason: e.to_string(),
        })
    }

    /// The options of every episode: `pace run`'s defaults with `[episode]` on top, on
    /// the real clock (the supervisor runs real-time episodes only).
    pub fn episode_options(&self) -> EpisodeOptions {
        let e = &self.episode;
        let mut o = EpisodeOptions::default();
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &e.$f { o.$f = v.clone(); } )* };
        }
        macro_rules! copy {
            ($($f:ident),*) => { $( if let Some(v) = e.$f { o.$f = v; } )* };
        }
        set!(
            method,
            dialect,
            endpoint,
            profile,
            rt,
            actuator,
            actuator_prefix,
            fallback_servers
        );
        o.server_outage = e.server_outage.unwrap_or(DEFAULT_SERVER_OUTAGE_S);
        copy!(
            time_scale,
            synthetic_tokens_per_s,
            actuator_timeout,
            actuator_recovery_timeout,
            exec_core,
            reason_core,
            stage_restarts
        );
        if e.server.is_some() {
            o.server = e.server.clone();
        }
        if e.model.is_some() {
            o.model = e.model.clone();
        }
        o.clock = "real".into();
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_example_configuration_of_the_systemd_unit_parses_and_validates() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd/pace-supervise.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let c = SuperviseConfig::parse(&text).unwrap();
        let o = c.episode_options();
        assert_eq!(
            (o.rt.as_str(), o.exec_core, o.reason_core),
            ("strict", 3, 2)
        );
        assert_eq!(o.actuator, "iceoryx2");
        // It is for a 4-core robot computer: here a smaller machine may lack core 3,
        // which is then the one complaint.
        let cores = pace_drivers::rt::online_cores();
        match c.validate() {
            Ok(()) => assert!(cores >= 4, "{cores} cores"),
            Err(ConfigError::Invalid { field, reason }) => {
                assert!(cores < 4, "{reason}");
                assert_eq!(field, "episode");
                assert!(reason.contains("core"), "{reason}");
                let mut small = c.clone();
                small.episode.exec_core = Some(cores - 1);
                small.episode.reason_core = Some(0);
                small.validate().unwrap();
            }
            Err(e) => panic!("{e}"),
        }
        // SuperviseConfig::load reads the same file.
        assert_eq!(
            SuperviseConfig::load(&path)
                .map_err(|e| e.to_string())
                .is_ok(),
            cores >= 4
        );
    }

    #[test]
    fn no_file_means_the_documented_defaults() {
        let c = SuperviseConfig::parse("").unwrap();
        assert_eq!(c, SuperviseConfig::default());
        c.validate().unwrap();
        let o = c.episode_options();
        let run = EpisodeOptions::default();
        assert_eq!(
            (o.method.as_str(), o.time_scale, o.actuator.as_str()),
            (run.method.as_str(), run.time_scale, "sim")
        );
        assert!(o.server.is_none());
    }

    #[test]
    fn fields_override_and_unknown_or_bad_ones_are_refused() {
        let c = SuperviseConfig::parse(
            "queue_capacity = 2\n[episode]\nmethod = \"react\"\ntime_scale = 0.02\n",
        )
        .unwrap();
        assert_eq!(c.queue_capacity, 2);
        let o = c.episode_options();
        assert_eq!((o.method.as_str(), o.time_scale), ("react", 0.02));
        let e = SuperviseConfig::parse("queue_capacty = 2").unwrap_err();
        assert!(e.contains("unknown field"), "{e}");
        let e = SuperviseConfig::parse("[episode]\nseed = 3").unwrap_err();
        assert!(e.contains("unknown field"), "{e}");
        let c = SuperviseConfig::parse("[episode]\nmethod = \"nope\"").unwrap();
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Invalid {
                field: "episode",
                ..
            })
        ));
        let c = SuperviseConfig::parse("[episode]\nactuator_recovery_timeout = 2.5").unwrap();
        assert_eq!(c.episode_options().actuator_recovery_timeout, 2.5);
        c.validate().unwrap();
        let c = SuperviseConfig::parse("[episode]\nactuator_recovery_timeout = -1.0").unwrap();
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Invalid {
                field: "episode",
                ..
            })
        ));
        let c = SuperviseConfig::parse("[episode]\nexec_core = 0\nreason_core = 0").unwrap();
        c.validate().unwrap();
        let o = c.episode_options();
        assert_eq!((o.exec_core, o.reason_core), (0, 0));
        let cores = pace_drivers::rt::online_cores();
        let c = SuperviseConfig::parse(&format!("[episode]\nexec_core = {cores}")).unwrap();
        match c.validate() {
            Err(ConfigError::Invalid { field, reason }) => {
                assert_eq!(field, "episode");
                assert!(reason.contains("--exec-core"), "{reason}");
                assert!(
                    reason.contains(&format!("{cores} online cores")),
                    "{reason}"
                );
            }
            other => panic!("{other:?}"),
        }
        let c = SuperviseConfig::parse("queue_capacity = 0").unwrap();
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Invalid {
                field: "queue_capacity",
                ..
            })
        ));
    }
}
