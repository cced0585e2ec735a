//! The example systemd unit and configuration in `executive/systemd/` stay true: the
//! unit's `ExecStart` runs `pace supervise` with options it has, and names the example
//! configuration's install path.

use std::process::Command;

const UNIT: &str = include_str!("../systemd/pace-supervise.service");

/// The words of the unit's `ExecStart=` line.
fn exec_start() -> Vec<&'static str> {
    let line = UNIT
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("the unit has an ExecStart line");
    line.split_whitespace().collect()
}

#[test]
fn the_units_exec_start_names_options_that_pace_supervise_has() {
    let words = exec_start();
    assert!(words[0].ends_with("/pace"), "{words:?}");
    assert_eq!(words[1], "supervise", "{words:?}");
    let help = Command::new(env!("CARGO_BIN_EXE_pace"))
        .args(["supervise", "--help"])
        .output()
        .expect("run pace supervise --help");
    assert!(help.status.success());
    let help = String::from_utf8(help.stdout).unwrap();
    let options: Vec<&str> = words[2..]
        .iter()
        .copied()
        .filter(|w| w.starts_with("--"))
        .collect();
    assert!(options.contains(&"--config"), "{words:?}");
    for o in &options {
        assert!(
            help.split_whitespace()
                .any(|w| w.trim_end_matches(',') == *o),
            "ExecStart option {o} is not an option of pace supervise:\n{help}"
        );
    }
    // An option that does not exist is refused, so the check above means something.
    let bad = Command::new(env!("CARGO_BIN_EXE_pace"))
        .args(["supervise", "--no-such-option", "--help"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
}

#[test]
fn the_unit_loads_the_example_configuration_from_where_it_says_to_install_it() {
    let words = exec_start();
    let config = words
        .iter()
        .position(|w| *w == "--config")
        .and_then(|i| words.get(i + 1))
        .expect("--config FILE");
    let install = format!("pace-supervise.toml {config}");
    assert!(
        UNIT.contains(&install),
        "the unit's install comment must copy the example to {config}"
    );
    for key in [
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
        "CPUAffinity=",
        "KillSignal=SIGTERM",
    ] {
        assert!(UNIT.contains(key), "the unit sets {key}");
    }
}
