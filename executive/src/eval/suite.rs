//! The paper's experiments as suites of methods, and the instances they run on.

use crate::config::MethodConfig;
use serde::Serialize;

/// One experiment of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Suite {
    /// The main table: serial baselines and PACE variants.
    Main,
    /// The budget-control ablation: hard, soft, hybrid, none.
    Control,
    /// The budget-allocation ablation: fixed, proportional, adaptive.
    Allocation,
    /// The fixed-budget sweep, 30 to 2400 tokens.
    Sweep,
    /// Task complexity: PACE (default) per task.
    Complexity,
}

/// The sweep's budget levels (tokens).
pub const SWEEP_LEVELS: [u32; 9] = [30, 100, 200, 300, 450, 600, 900, 1200, 2400];

impl Suite {
    /// Every suite, in report order.
    pub const ALL: [Suite; 5] = [
        Suite::Main,
        Suite::Control,
        Suite::Allocation,
        Suite::Sweep,
        Suite::Complexity,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Suite::Main => "main",
            Suite::Control => "control",
            Suite::Allocation => "allocation",
            Suite::Sweep => "sweep",
            Suite::Complexity => "complexity",
        }
    }

    /// Its title in reports.
    pub fn title(self) -> &'static str {
        match self {
            Suite::Main => "Main results",
            Suite::Control => "Budget control ablation",
            Suite::Allocation => "Budget allocation ablation",
            Suite::Sweep => "Budget sweep (fixed budget per step)",
            Suite::Complexity => "Task complexity (PACE default, per task)",
        }
    }

    /// The methods it runs (preset names).
    pub fn methods(self) -> Vec<String> {
        let v: &[&str] = match self {
            Suite::Main => &[
                "io",
                "io-think",
                "react",
                "react-think",
                "react-think-hb512",
                "pace",
                "pace-a",
                "pace-b",
                "pace-c",
            ],
            Suite::Control => &["pace-hard", "pace-soft", "pace", "pace-none"],
            Suite::Allocation => &[
                "fixed-100",
                "fixed-300",
                "fixed-600",
                "proportional",
                "adaptive",
            ],
            Suite::Sweep => return SWEEP_LEVELS.iter().map(|b| format!("fixed-{b}")).collect(),
            Suite::Complexity => &["pace"],
        };
        v.iter().map(|s| s.to_string()).collect()
    }

    /// Parses `main`, ..., or `all` (every suite).
    pub fn parse_list(name: &str) -> Result<Vec<Suite>, String> {
        if name == "all" {
            return Ok(Self::ALL.to_vec());
        }
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .map(|s| vec![s])
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|s| s.name()).collect();
                format!("unknown suite {name} (one of {}, all)", names.join(", "))
            })
    }
}

/// A method's label in tables: the paper's name where it has one.
pub fn label(suite: Suite, method: &str) -> String {
    super::paper::row_for(suite.name(), method)
        .map(|r| r.label.to_string())
        .unwrap_or_else(|| method.to_string())
}

/// Whether a method is a PACE variant (pipelined) rather than a serial baseline.
pub fn is_pace(config: &MethodConfig) -> bool {
    config.pipelined()
}

/// The instances of a dataset: its tasks (all, or the named ones: `0_cheese_sandwich`,
/// `synchronous/0_cheese_sandwich` or the index `0`) and seeds (the testing seeds, or the
/// named ones). Unknown tasks and seeds are errors naming what exists.
pub fn instances(
    dataset: &str,
    tasks: &[String],
    seeds: &[u64],
) -> Result<Vec<(String, Vec<u64>)>, String> {
    if dataset != "synchronous" && dataset != "asynchronous" {
        return Err(format!(
            "unknown dataset {dataset} (synchronous or asynchronous)"
        ));
    }
    let all: Vec<pace_sim::TaskInfo> = pace_sim::tasks()
        .into_iter()
        .filter(|t| t.category == dataset)
        .collect();
    let chosen: Vec<&pace_sim::TaskInfo> = if tasks.is_empty() {
        all.iter().collect()
    } else {
        let mut v = Vec::new();
        for want in tasks {
            let short = want.strip_prefix(&format!("{dataset}/")).unwrap_or(want);
            let t = all
                .iter()
                .find(|t| {
                    let name = t.task.split_once('/').map(|(_, n)| n).unwrap_or(&t.task);
                    name == short || name.split('_').next() == Some(short)
                })
                .ok_or_else(|| {
                    let names: Vec<&str> = all
                        .iter()
                        .map(|t| t.task.split_once('/').map(|(_, n)| n).unwrap_or(&t.task))
                        .collect();
                    format!(
                        "unknown {dataset} task {want} (one of {})",
                        names.join(", ")
                    )
                })?;
            if !v.contains(&t) {
                v.push(t);
            }
        }
        v
    };
    let mut out = Vec::new();
    for t in chosen {
        let s = if seeds.is_empty() {
            t.seeds.clone()
        } else {
            for s in seeds {
                if !t.seeds.contains(s) {
                    return Err(format!(
                        "task {} has no instance with seed {s} (seeds {:?})",
                        t.task, t.seeds
                    ));
                }
            }
            seeds.to_vec()
        };
        out.push((t.task.clone(), s));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suites_name_their_methods_and_every_method_resolves() {
        for s in Suite::ALL {
            for m in s.methods() {
                assert!(MethodConfig::preset(&m).is_some(), "{m}");
            }
        }
        assert_eq!(Suite::parse_list("all").unwrap().len(), 5);
        let e = Suite::parse_list("mian").unwrap_err();
        assert!(
            e.contains("unknown suite mian") && e.contains("sweep"),
            "{e}"
        );
        assert_eq!(label(Suite::Main, "pace-c"), "PACE-C (precision-optimised)");
        assert_eq!(label(Suite::Sweep, "fixed-450"), "450");
    }

    #[test]
    fn instances_by_name_index_and_seed_with_clear_errors() {
        let all = instances("synchronous", &[], &[]).unwrap();
        assert_eq!(all.len(), 10);
        assert!(all.iter().all(|(_, s)| s.len() == 10));
        let one = instances(
            "synchronous",
            &["3".into(), "0_cheese_sandwich".into()],
            &[42],
        )
        .unwrap();
        assert_eq!(
            one,
            vec![
                ("synchronous/3_burger".to_string(), vec![42]),
                ("synchronous/0_cheese_sandwich".to_string(), vec![42])
            ]
        );
        let e = instances("synchronous", &["pizza".into()], &[]).unwrap_err();
        assert!(
            e.contains("unknown synchronous task pizza") && e.contains("3_burger"),
            "{e}"
        );
        let e = instances("synchronous", &[], &[43]).unwrap_err();
        assert!(e.contains("seed 43"), "{e}");
        assert!(instances("sync", &[], &[]).is_err());
    }
}
