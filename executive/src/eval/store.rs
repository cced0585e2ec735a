//! `DIR/episodes.jsonl`: one line per finished episode, appended and flushed as it
//! finishes, so an interrupted evaluation loses at most the episodes in flight and a
//! rerun of the same command skips what is done.
//!
//! Each line carries the run's identity (clock, time scale, model parameters or server)
//! and its hash; a file of another identity is refused with the difference named, never
//! mixed into one table. A method's configuration is hashed without its name, so two
//! names of one configuration (`pace` and `adaptive`) share their episodes; a method
//! name stored with another configuration is refused the same way.

use crate::run::Summary;
use pace_llm_bridge::synthetic::ModelParams;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file name inside the output folder.
pub const EPISODES_FILE: &str = "episodes.jsonl";

/// The schema version of a line.
pub const ROW_VERSION: u32 = 1;

/// What makes episodes comparable: everything except the method and the instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunIdentity {
    /// `virtual` or `real`.
    pub clock: String,
    /// Wall seconds per nominal second.
    pub time_scale: f64,
    /// The synthetic model's parameters (`None` with a real server).
    pub model: Option<ModelParams>,
    /// The real server (`None` with the synthetic model).
    pub server: Option<ServerIdentity>,
}

/// A real server, as far as it decides the results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerIdentity {
    /// Base URL.
    pub url: String,
    /// Dialect name.
    pub dialect: String,
    /// `model` field, if any.
    pub model: Option<String>,
    /// `completions` or `chat`.
    pub endpoint: String,
}

impl RunIdentity {
    /// Its hash (hex FNV-1a of its JSON).
    pub fn hash(&self) -> String {
        hash_json(&serde_json::to_value(self).unwrap_or(Value::Null))
    }
}

/// The metrics of one episode (the summary's scalars plus what tables need from its
/// steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Goal reached.
    pub success: bool,
    /// Why it ended (`goal`, `step limit`, ...).
    pub end: String,
    /// Detail of a fault end.
    pub end_detail: Option<String>,
    /// Steps executed.
    pub steps: u32,
    /// Thinking, nominal s.
    pub think_s: f64,
    /// Execution, nominal s.
    pub exec_s: f64,
    /// Actuator idle time after the first dispatch, nominal s.
    pub gap_s: f64,
    /// Measured episode time, nominal s.
    pub pipeline_measured_s: f64,
    /// The paper's analytic pipeline time.
    pub pipeline_model_s: f64,
    /// Serial model time.
    pub serial_model_s: f64,
    /// Hidden thinking / total thinking.
    pub hiding_rate: f64,
    /// Thinking tokens over the dispatched steps.
    pub think_tokens: u64,
    /// Cut thoughts.
    pub cuts: u32,
    /// Deadline cuts by the watchdog.
    pub deadline_cuts: u64,
    /// Cuts of superseded thoughts.
    pub superseded_cuts: u64,
    /// Steps that started after a gap.
    pub gap_misses: u32,
    /// Gap misses by cause.
    pub gap_causes: BTreeMap<String, u32>,
    /// Mispredictions.
    pub mispredictions: u32,
    /// Rejected proposals.
    pub invalid: u32,
    /// Server errors.
    pub server_errors: u32,
    /// Execution cycles that overran (real time).
    pub cycle_overruns: u64,
    /// Actions that ended late by more than a cycle (real time).
    pub actuator_late_ends: u32,
    /// Wake-up latency p99, us (real time).
    pub jitter_p99_us: f64,
    /// Hand-over latency p99, us (real time).
    pub handover_p99_us: f64,
    /// Deadline to stream closed p99, us (real time).
    pub cut_total_p99_us: f64,
    /// Trace samples lost.
    pub trace_lost: u64,
    /// Bus messages that did not decode.
    pub decode_errors: u64,
    /// The core the execution thread ran on at its end (real time; pinned unless `--rt
    /// off`). Absent from rows written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exec_ran_on: Option<usize>,
}

impl EpisodeMetrics {
    /// The metrics of a summary.
    pub fn of(s: &Summary) -> Self {
        let mut gap_causes = BTreeMap::new();
        for r in &s.records {
            if let Some(c) = r.gap_cause {
                *gap_causes.entry(c.to_string()).or_insert(0) += 1;
            }
        }
        EpisodeMetrics {
            success: s.success,
            end: s.end.to_string(),
            end_detail: s.end_detail.clone(),
            steps: s.steps,
            think_s: s.think_s,
            exec_s: s.exec_s,
            gap_s: s.gap_s,
            pipeline_measured_s: s.pipeline_measured_s,
            pipeline_model_s: s.pipeline_model_s,
            serial_model_s: s.serial_model_s,
            hiding_rate: s.hiding_rate,
            think_tokens: s.records.iter().map(|r| u64::from(r.tokens)).sum(),
            cuts: s.cuts,
            deadline_cuts: s.deadline_cuts,
            superseded_cuts: s.superseded_cuts,
            gap_misses: s.gap_misses,
            gap_causes,
            mispredictions: s.mispredictions,
            invalid: s.invalid,
            server_errors: s.server_errors,
            cycle_overruns: s.cycle_overruns,
            actuator_late_ends: s.actuator_late_ends,
            jitter_p99_us: s.jitter_us.p99,
            handover_p99_us: s.handover_us.p99,
            cut_total_p99_us: s.cut_total_us.p99,
            trace_lost: s.trace_lost,
            decode_errors: s.decode_errors,
            exec_ran_on: s.cores.exec_ran_on,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// [`ROW_VERSION`].
    pub v: u32,
    /// The method's name.
    pub method: String,
    /// Hash of the method's configuration without its name.
    pub method_hash: String,
    /// The method's configuration.
    pub method_config: Value,
    /// `synchronous/0_cheese_sandwich`.
    pub task: String,
    /// Instance seed.
    pub seed: u64,
    /// Hash of [`EpisodeRow::run`].
    pub run_hash: String,
    /// The run's identity.
    pub run: RunIdentity,
    /// The commit the `pace` binary was built from.
    pub commit: String,
    /// Wall seconds the episode took.
    pub wall_s: f64,
    /// Unix time the episode finished.
    pub finished_unix_s: u64,
    /// Its metrics.
    pub metrics: EpisodeMetrics,
}

/// The key of an episode: method configuration, task, seed.
pub type EpisodeKey = (String, String, u64);

impl EpisodeRow {
    /// Its key.
    pub fn key(&self) -> EpisodeKey {
        (self.method_hash.clone(), self.task.clone(), self.seed)
    }
}

/// Why the episodes file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// Reading, writing or creating failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line before the last one does not parse.
    #[error("{}:{line}: not an episode record ({message}); the file is damaged before its last line, so it is not repaired automatically", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The parser's message (with the field path).
        message: String,
    },
    /// The file holds episodes of another run configuration.
    #[error("{}:{line} holds episodes of another configuration ({diff}); use another --out folder or remove the file", path.display())]
    ForeignRun {
        /// The file.
        path: PathBuf,
        /// 1-based line number of the first such episode.
        line: usize,
        /// What differs: `field: stored -> this run`.
        diff: String,
    },
    /// A method name is stored with another configuration.
    #[error("{}: method {method} is stored with another configuration ({diff}); use another --out folder or another method name", path.display())]
    ForeignMethod {
        /// The file.
        path: PathBuf,
        /// The method.
        method: String,
        /// What differs.
        diff: String,
    },
}

/// The open episodes file.
#[derive(Debug)]
pub struct Store {
    path: PathBuf,
    file: std::fs::File,
    rows: Vec<EpisodeRow>,
    /// A damaged last line was dropped at open (the warning text).
    pub repaired: Option<String>,
}

impl Store {
    /// Opens (creating) `dir/episodes.jsonl` for a run of `identity`. A last line that does
    /// not parse (an interrupted write) is dropped with a warning; any other damage, or an
    /// episode of another identity, is an error.
    pub fn open(dir: &Path, identity: &RunIdentity) -> Result<Self, StoreError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| StoreError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(EPISODES_FILE);
        let text = match std::fs::read(&path) {
            Ok(b) => String::from_utf8_lossy(&b).into_owned(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(io(&path)(e)),
        };
        let (rows, good_len, repaired) = parse_rows(&path, &text)?;
        if good_len < text.len() {
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(&path)
                .map_err(io(&path))?;
            f.set_len(good_len as u64).map_err(io(&path))?;
        }
        let want = identity.hash();
        let want_json = serde_json::to_value(identity).unwrap_or(Value::Null);
        for (i, r) in rows.iter().enumerate() {
            if r.run_hash != want || r.run != *identity {
                let stored = serde_json::to_value(&r.run).unwrap_or(Value::Null);
                return Err(StoreError::ForeignRun {
                    path,
                    line: i + 1,
                    diff: json_diff(&stored, &want_json),
                });
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Store {
            path,
            file,
            rows,
            repaired,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every stored episode, in file order.
    pub fn rows(&self) -> &[EpisodeRow] {
        &self.rows
    }

    /// Refuses a method whose name is stored with another configuration.
    pub fn check_method(&self, name: &str, hash: &str, config: &Value) -> Result<(), StoreError> {
        if let Some(r) = self
            .rows
            .iter()
            .find(|r| r.method == name && r.method_hash != hash)
        {
            return Err(StoreError::ForeignMethod {
                path: self.path.clone(),
                method: name.into(),
                diff: json_diff(&r.method_config, config),
            });
        }
        Ok(())
    }

    /// Appends one episode and flushes it to the file.
    pub fn append(&mut self, row: EpisodeRow) -> Result<(), StoreError> {
        let mut line = serde_json::to_string(&row).unwrap_or_default();
        line.push('\n');
        // One write per line: a crash leaves at most a partial last line, which `open`
        // drops.
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|source| StoreError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.rows.push(row);
        Ok(())
    }
}

/// Parses the file's rows: returns them, the length of the good prefix, and the warning
/// for a dropped last line.
fn parse_rows(
    path: &Path,
    text: &str,
) -> Result<(Vec<EpisodeRow>, usize, Option<String>), StoreError> {
    let mut rows = Vec::new();
    let mut offset = 0;
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    for (i, line) in lines.iter().enumerate() {
        let last = i + 1 == lines.len();
        let body = line.trim_end_matches('\n');
        if body.trim().is_empty() {
            offset += line.len();
            continue;
        }
        let parsed = serde_json::from_str::<Value>(body)
            .map_err(|e| e.to_string())
            .and_then(|v| {
                serde_path_to_error::deserialize::<_, EpisodeRow>(v)
                    .map_err(|e| format!("field `{}`: {}", e.path(), e.inner()))
            })
            .and_then(|r| {
                if r.v == ROW_VERSION {
                    Ok(r)
                } else {
                    Err(format!(
                        "record version {} (this pace writes {ROW_VERSION})",
                        r.v
                    ))
                }
            });
        match parsed {
            Ok(r) if line.ends_with('\n') => {
                rows.push(r);
                offset += line.len();
            }
            Err(message) if !last => {
                return Err(StoreError::Corrupt {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message,
                });
            }
            // The last line, torn (only the last line can lack its line end).
            torn => {
                let why = torn.err().unwrap_or_else(|| "no line end".to_string());
                let warning = format!(
                    "{}:{}: dropped a damaged last line ({why}), probably an interrupted write; its episode runs again",
                    path.display(),
                    i + 1
                );
                return Ok((rows, offset, Some(warning)));
            }
        }
    }
    Ok((rows, offset, None))
}

/// Hex FNV-1a 64 of a JSON value's compact text (field order as serialized).
pub fn hash_json(v: &Value) -> String {
    let text = v.to_string();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The fields where two JSON values differ, as `a.b: stored -> new`, comma separated.
pub fn json_diff(stored: &Value, new: &Value) -> String {
    let mut out = Vec::new();
    diff_into("", stored, new, &mut out);
    if out.is_empty() {
        "hash differs".into()
    } else {
        out.join(", ")
    }
}

fn diff_into(at: &str, a: &Value, b: &Value, out: &mut Vec<String>) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                diff_into(
                    &path,
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                    out,
                );
            }
        }
        _ if a != b => out.push(format!("{at}: {a} -> {b}")),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_llm_bridge::synthetic::Profile;

    fn identity() -> RunIdentity {
        RunIdentity {
            clock: "virtual".into(),
            time_scale: 1.0,
            model: Some(Profile::Paper.params()),
            server: None,
        }
    }

    fn row(method: &str, hash: &str, seed: u64) -> EpisodeRow {
        let id = identity();
        EpisodeRow {
            v: ROW_VERSION,
            method: method.into(),
            method_hash: hash.into(),
            method_config: serde_json::json!({"alpha": 1.0}),
            task: "synchronous/0_cheese_sandwich".into(),
            seed,
            run_hash: id.hash(),
            run: id,
            commit: "abc".into(),
            wall_s: 0.01,
            finished_unix_s: 1,
            metrics: EpisodeMetrics {
                success: true,
                end: "goal".into(),
                end_detail: None,
                steps: 10,
                think_s: 1.0,
                exec_s: 2.0,
                gap_s: 0.0,
                pipeline_measured_s: 3.0,
                pipeline_model_s: 3.0,
                serial_model_s: 3.0,
                hiding_rate: 0.5,
                think_tokens: 100,
                cuts: 0,
                deadline_cuts: 0,
                superseded_cuts: 0,
                gap_misses: 0,
                gap_causes: BTreeMap::new(),
                mispredictions: 0,
                invalid: 0,
                server_errors: 0,
                cycle_overruns: 0,
                actuator_late_ends: 0,
                jitter_p99_us: 0.0,
                handover_p99_us: 0.0,
                cut_total_p99_us: 0.0,
                trace_lost: 0,
                decode_errors: 0,
                exec_ran_on: None,
            },
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pace-store-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn model_parameters_round_trip_exactly() {
        // Without serde_json's `float_roundtrip` these two came back one ulp off, and a
        // rerun was refused as another configuration.
        let mut id = identity();
        let mut m = Profile::Paper.params();
        m.p_floor = 0.0019393792552873342;
        m.tau_tokens = 95.38887586464193;
        id.model = Some(m);
        let d = tmp("roundtrip");
        let mut s = Store::open(&d, &id).unwrap();
        let mut r = row("pace", "h1", 42);
        r.run_hash = id.hash();
        r.run = id.clone();
        s.append(r).unwrap();
        drop(s);
        assert_eq!(Store::open(&d, &id).unwrap().rows().len(), 1);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn rows_survive_reopening_and_a_torn_last_line_is_dropped() {
        let d = tmp("torn");
        let mut s = Store::open(&d, &identity()).unwrap();
        s.append(row("pace", "h1", 42)).unwrap();
        s.append(row("pace", "h1", 84)).unwrap();
        drop(s);
        // Power loss in the middle of the third line.
        let full = serde_json::to_string(&row("pace", "h1", 126)).unwrap();
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(d.join(EPISODES_FILE))
            .unwrap();
        f.write_all(&full.as_bytes()[..full.len() / 2]).unwrap();
        drop(f);
        let mut s = Store::open(&d, &identity()).unwrap();
        assert_eq!(s.rows().len(), 2);
        let w = s.repaired.clone().unwrap();
        assert!(w.contains(":3: dropped a damaged last line"), "{w}");
        s.append(row("pace", "h1", 126)).unwrap();
        drop(s);
        let s = Store::open(&d, &identity()).unwrap();
        assert_eq!(s.rows().len(), 3);
        assert!(s.repaired.is_none());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn damage_before_the_last_line_names_the_line_and_field() {
        let d = tmp("mid");
        std::fs::create_dir_all(&d).unwrap();
        let good = serde_json::to_string(&row("pace", "h1", 42)).unwrap();
        let bad = good.replace("\"steps\":10", "\"steps\":\"ten\"");
        std::fs::write(d.join(EPISODES_FILE), format!("{good}\n{bad}\n{good}\n")).unwrap();
        let e = Store::open(&d, &identity()).unwrap_err().to_string();
        assert!(e.contains("episodes.jsonl:2:"), "{e}");
        assert!(e.contains("metrics.steps"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn another_configuration_is_refused_with_the_difference_named() {
        let d = tmp("foreign");
        let mut s = Store::open(&d, &identity()).unwrap();
        s.append(row("pace", "h1", 42)).unwrap();
        let e = s
            .check_method("pace", "h2", &serde_json::json!({"alpha": 1.2}))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("method pace") && e.contains("alpha: 1.0 -> 1.2"),
            "{e}"
        );
        s.check_method("pace", "h1", &serde_json::json!({}))
            .unwrap();
        drop(s);
        let mut other = identity();
        other.model.as_mut().unwrap().p_ceil = 0.5;
        let e = Store::open(&d, &other).unwrap_err().to_string();
        assert!(e.contains("model.p_ceil"), "{e}");
        assert!(e.contains("-> 0.5"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
