//! The embedded Robotouille data: the domain, the base tasks, the 200 generated instances
//! and the index that gives each task its configured optimal steps and step limit, with
//! the loaders that default to them. Everything that reads the embedded files lives here,
//! so the domain compiler and the problem loader know nothing of them.

use std::sync::{Arc, OnceLock};

use crate::domain::Domain;
use crate::error::LoadError;
use crate::json::IndexJson;
use crate::problem::Problem;

include!(concat!(env!("OUT_DIR"), "/embedded.rs"));

const DOMAIN_FILE: &str = "domain/robotouille.json";
const DOMAIN_JSON: &str = include_str!("../data/robotouille/domain/robotouille.json");

/// One benchmark task of the embedded index.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TaskInfo {
    /// `synchronous/0_cheese_sandwich`.
    pub task: String,
    /// `synchronous` or `asynchronous`.
    pub category: String,
    /// Robotouille's configured "optimal steps" for the task (the basis of the limit).
    pub config_optimal_steps: u32,
    /// The step limit: ceil(1.5 x config optimal steps).
    pub step_limit: u32,
    /// The testing seeds with a generated instance.
    pub seeds: Vec<u64>,
}

impl Domain {
    /// The embedded Robotouille domain.
    pub fn robotouille() -> Self {
        Self::from_json(DOMAIN_FILE, DOMAIN_JSON)
            .expect("the embedded Robotouille domain compiles (checked by tests)")
    }
}

fn embedded(path: &str) -> Option<&'static str> {
    FILES.iter().find(|(p, _)| *p == path).map(|(_, t)| *t)
}

fn index() -> &'static IndexJson {
    static INDEX: OnceLock<IndexJson> = OnceLock::new();
    INDEX.get_or_init(|| {
        crate::json::parse(
            "instances/index.json",
            embedded("instances/index.json").unwrap_or(""),
        )
        .expect("the embedded instance index parses (checked by tests)")
    })
}

/// The embedded domain, compiled once.
pub fn robotouille_domain() -> Arc<Domain> {
    static DOMAIN: OnceLock<Arc<Domain>> = OnceLock::new();
    DOMAIN
        .get_or_init(|| Arc::new(Domain::robotouille()))
        .clone()
}

/// The benchmark tasks in index order (synchronous 0..9, then asynchronous 0..9).
pub fn tasks() -> Vec<TaskInfo> {
    let mut out: Vec<TaskInfo> = Vec::new();
    for e in &index().instances {
        match out.iter_mut().find(|t| t.task == e.task) {
            Some(t) => t.seeds.push(e.seed),
            None => out.push(TaskInfo {
                task: e.task.clone(),
                category: e.category.clone(),
                config_optimal_steps: e.optimal_steps,
                step_limit: e.max_steps_effective,
                seeds: vec![e.seed],
            }),
        }
    }
    out
}

/// The testing seeds of the benchmark (42, 84, ..., 420).
pub fn testing_seeds() -> Vec<u64> {
    index().testing_seeds.clone()
}

/// Every embedded base task file (`synchronous/0_cheese_sandwich`, ...), including the
/// asynchronous `3.1_lettuce_cheeseburger` that the evaluation does not use.
pub fn base_tasks() -> Vec<String> {
    FILES
        .iter()
        .filter_map(|(p, _)| p.strip_prefix("base/")?.strip_suffix(".json"))
        .map(str::to_owned)
        .collect()
}

impl Problem {
    /// Loads an embedded problem: `task` like `synchronous/0_cheese_sandwich` (the
    /// `.json` suffix and a leading `base/` are accepted); `seed` picks a generated
    /// instance, `None` the unseeded base task. The step limit comes from the index.
    pub fn load_instance(task: &str, seed: Option<u64>) -> Result<Problem, LoadError> {
        let task = task.trim_start_matches("base/").trim_end_matches(".json");
        let path = match seed {
            Some(s) => {
                let (cat, name) = task.split_once('/').unwrap_or(("", task));
                format!("instances/{cat}/{name}_{s}.json")
            }
            None => format!("base/{task}.json"),
        };
        let text = embedded(&path).ok_or_else(|| LoadError::UnknownInstance {
            name: match seed {
                Some(s) => format!("{task} seed {s}"),
                None => task.to_owned(),
            },
        })?;
        let mut problem = Problem::from_env_json(robotouille_domain(), &path, text)?;
        if problem.task.is_none() {
            problem.task = Some(task.to_owned());
        }
        if let Some(info) = index().instances.iter().find(|e| e.task == task) {
            problem.step_limit = Some(info.max_steps_effective);
            problem.config_optimal_steps = Some(info.optimal_steps);
        }
        Ok(problem)
    }

    /// Loads an environment JSON file from disk with the embedded domain (or `domain`).
    pub fn load_env_file(
        domain: Option<Arc<Domain>>,
        path: &std::path::Path,
    ) -> Result<Self, LoadError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| LoadError::Io {
            file: file.clone(),
            message: e.to_string(),
        })?;
        let domain = domain.unwrap_or_else(|| Arc::new(Domain::robotouille()));
        Self::from_env_json(domain, &file, &text)
    }

    /// Every embedded generated instance as (task, seed), in index order.
    pub fn instance_names() -> Vec<(String, u64)> {
        index()
            .instances
            .iter()
            .map(|e| (e.task.clone(), e.seed))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_lists_200_instances_that_all_load() {
        let names = Problem::instance_names();
        assert_eq!(names.len(), 200);
        for (task, seed) in names {
            let p = Problem::load_instance(&task, Some(seed)).unwrap();
            assert!(p.step_limit().is_some());
        }
        for base in base_tasks() {
            Problem::load_instance(&base, None).unwrap();
        }
    }
}
