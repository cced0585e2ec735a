//! The PACE paper's published figures (copied from its tables as published, including
//! where they disagree with each other), for the "paper" rows of `pace eval` tables and
//! for calibration. `None` where the paper does not give the figure.

use serde::Serialize;

/// One published row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperRow {
    /// The paper's label.
    pub label: &'static str,
    /// Success rate, %.
    pub sr: f64,
    /// The published 95% interval, %.
    pub ci: Option<(f64, f64)>,
    /// Mean steps.
    pub steps: f64,
    /// Standard deviation of the steps.
    pub steps_sd: Option<f64>,
    /// Thinking, s.
    pub think_s: f64,
    /// Execution, s.
    pub exec_s: Option<f64>,
    /// Pipeline time, s.
    pub pipeline_s: f64,
    /// Gap time, s.
    pub gap_s: Option<f64>,
    /// Hiding rate, %.
    pub hiding: f64,
}

const fn row(
    label: &'static str,
    sr: f64,
    steps: f64,
    think_s: f64,
    pipeline_s: f64,
    hiding: f64,
) -> PaperRow {
    PaperRow {
        label,
        sr,
        ci: None,
        steps,
        steps_sd: None,
        think_s,
        exec_s: None,
        pipeline_s,
        gap_s: None,
        hiding,
    }
}

/// A main-table row: times are (think, exec, pipeline) s.
const fn main(
    label: &'static str,
    sr: f64,
    ci: (f64, f64),
    steps: (f64, f64),
    times: (f64, f64, f64),
    hiding: f64,
) -> PaperRow {
    let (think_s, exec_s, pipeline_s) = times;
    PaperRow {
        ci: Some(ci),
        steps_sd: Some(steps.1),
        exec_s: Some(exec_s),
        ..row(label, sr, steps.0, think_s, pipeline_s, hiding)
    }
}

const fn with_gap(r: PaperRow, gap_s: f64) -> PaperRow {
    PaperRow {
        gap_s: Some(gap_s),
        ..r
    }
}

const fn with_exec(r: PaperRow, exec_s: f64) -> PaperRow {
    PaperRow {
        exec_s: Some(exec_s),
        ..r
    }
}

/// The main table, by our method names.
pub const MAIN: [(&str, PaperRow); 9] = [
    (
        "io",
        main(
            "IO",
            0.0,
            (0.0, 3.5),
            (3.71, 1.2),
            (17.39, 12.89, 30.28),
            0.0,
        ),
    ),
    (
        "io-think",
        main(
            "IO+Think",
            2.0,
            (0.4, 7.0),
            (3.86, 1.4),
            (70.20, 13.34, 83.54),
            0.0,
        ),
    ),
    (
        "react",
        main(
            "ReAct",
            5.0,
            (2.0, 10.0),
            (32.74, 8.3),
            (109.24, 106.80, 216.04),
            0.0,
        ),
    ),
    (
        "react-think",
        main(
            "ReAct+Think",
            6.0,
            (2.5, 12.0),
            (41.69, 10.2),
            (1334.55, 115.87, 1450.42),
            0.0,
        ),
    ),
    (
        "react-think-hb512",
        main(
            "ReAct+Think (HB512)",
            9.0,
            (4.5, 16.5),
            (32.85, 7.9),
            (297.76, 100.17, 397.93),
            0.0,
        ),
    ),
    (
        "pace",
        main(
            "PACE (default)",
            10.0,
            (5.8, 16.2),
            (38.33, 9.4),
            (192.74, 120.89, 196.78),
            66.8,
        ),
    ),
    (
        "pace-a",
        main(
            "PACE-A (time-optimised)",
            10.0,
            (5.8, 16.2),
            (32.51, 7.1),
            (99.15, 98.83, 123.73),
            76.2,
        ),
    ),
    (
        "pace-b",
        main(
            "PACE-B (balanced)",
            11.0,
            (6.0, 17.8),
            (38.09, 8.7),
            (172.35, 112.49, 176.55),
            69.2,
        ),
    ),
    (
        "pace-c",
        main(
            "PACE-C (precision-optimised)",
            13.0,
            (7.6, 21.0),
            (38.68, 9.0),
            (190.21, 116.41, 194.32),
            64.4,
        ),
    ),
];

/// The budget-control ablation.
pub const CONTROL: [(&str, PaperRow); 4] = [
    (
        "pace-hard",
        with_gap(row("PACE-Hard", 5.0, 36.51, 162.75, 172.06, 65.2), 61.77),
    ),
    (
        "pace-soft",
        with_gap(row("PACE-Soft", 9.0, 43.88, 674.56, 677.77, 25.4), 513.90),
    ),
    (
        "pace",
        with_gap(row("PACE-Hybrid", 10.0, 38.33, 192.74, 196.78, 66.8), 62.02),
    ),
    (
        "pace-none",
        with_gap(row("PACE-None", 6.0, 41.69, 1334.55, 1450.42, 0.0), 1218.68),
    ),
];

/// The budget-allocation ablation.
pub const ALLOCATION: [(&str, PaperRow); 5] = [
    (
        "fixed-100",
        with_gap(
            row("Fixed-Low (100)", 2.0, 24.83, 80.06, 103.14, 64.7),
            28.09,
        ),
    ),
    (
        "fixed-300",
        with_gap(
            row("Fixed-Med (300)", 8.0, 33.11, 171.57, 174.30, 60.9),
            2.73,
        ),
    ),
    (
        "fixed-600",
        with_gap(
            row("Fixed-High (600)", 10.0, 37.60, 339.26, 341.31, 35.5),
            223.18,
        ),
    ),
    (
        "proportional",
        with_gap(
            row("Proportional", 11.0, 31.98, 157.91, 160.17, 65.8),
            61.36,
        ),
    ),
    (
        "adaptive",
        with_gap(
            row("Adaptive (full DBA)", 13.0, 37.20, 178.50, 156.20, 56.0),
            78.50,
        ),
    ),
];

/// The budget sweep: (budget tokens, row).
pub const SWEEP: [(u32, PaperRow); 9] = [
    (
        30,
        with_exec(row("30", 0.0, 20.29, 40.04, 73.60, 63.5), 62.37),
    ),
    (
        100,
        with_exec(row("100", 2.0, 24.83, 80.06, 103.14, 64.7), 75.17),
    ),
    (
        200,
        with_exec(row("200", 6.0, 26.62, 114.17, 124.72, 61.7), 81.70),
    ),
    (
        300,
        with_exec(row("300", 8.0, 33.11, 171.57, 174.30, 60.9), 106.46),
    ),
    (
        450,
        with_exec(row("450", 5.0, 35.03, 266.59, 268.29, 39.6), 101.78),
    ),
    (
        600,
        with_exec(row("600", 10.0, 37.60, 339.26, 341.31, 35.5), 116.08),
    ),
    (
        900,
        with_exec(row("900", 8.0, 35.29, 445.81, 447.82, 25.7), 106.02),
    ),
    (
        1200,
        with_exec(row("1200", 8.0, 37.48, 517.98, 520.06, 22.8), 108.29),
    ),
    (
        2400,
        with_exec(row("2400", 14.0, 41.78, 714.45, 716.98, 20.7), 123.83),
    ),
];

/// The paper's fitted sweep curve: SR_min, SR_max (a range), lambda, and the budget
/// reaching 90% of SR_max (a range).
pub const SWEEP_FIT: SweepFit = SweepFit {
    sr_min: 0.0,
    sr_max: (14.0, 16.0),
    lambda: 0.001,
    b90: (1800.0, 2000.0),
};

/// The paper's sweep fit, as published.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepFit {
    /// SR_min, %.
    pub sr_min: f64,
    /// SR_max, % (published as a range).
    pub sr_max: (f64, f64),
    /// lambda, per token.
    pub lambda: f64,
    /// Budget reaching 90% of SR_max, tokens (a range).
    pub b90: (f64, f64),
}

/// One per-task row of PACE (default): task index, config optimal steps, SR %, steps,
/// steps sd, pipeline s. Tasks 6-9 are published only as a group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TaskRow {
    /// The task's name in the dataset (`0_cheese_sandwich`).
    pub task: &'static str,
    /// Success rate over its 10 seeds, %.
    pub sr: f64,
    /// Mean steps (the group's range for tasks 6-9: its lower end).
    pub steps: (f64, f64),
    /// Steps sd, when published.
    pub steps_sd: Option<f64>,
    /// Pipeline s (for tasks 6-9 a range).
    pub pipeline_s: (f64, f64),
}

/// Per-task results of PACE (default), synchronous tasks.
pub const PER_TASK: [TaskRow; 10] = [
    task("0_cheese_sandwich", 20.0, 14.0, Some(2.3), 60.0),
    task("1_lettuce_sandwich", 0.0, 19.4, Some(3.5), 85.8),
    task("2_lettuce_tomato_sandwich", 0.0, 36.0, Some(7.1), 92.1),
    task("3_burger", 30.0, 13.5, Some(2.1), 62.3),
    task("4_cheeseburger", 40.0, 19.6, Some(3.8), 87.4),
    task("5_double_cheeseburger", 10.0, 32.0, Some(6.2), 215.8),
    group("6_lettuce_tomato_cheeseburger"),
    group("7_two_lettuce_chicken_sandwich"),
    group("8_two_lettuce_tomato_burger"),
    group("9_onion_cheese_burger_and_lettuce_tomato_chicken_sandwich"),
];

const fn task(
    task: &'static str,
    sr: f64,
    steps: f64,
    steps_sd: Option<f64>,
    pipeline_s: f64,
) -> TaskRow {
    TaskRow {
        task,
        sr,
        steps: (steps, steps),
        steps_sd,
        pipeline_s: (pipeline_s, pipeline_s),
    }
}

const fn group(task: &'static str) -> TaskRow {
    TaskRow {
        task,
        sr: 0.0,
        steps: (50.3, 70.1),
        steps_sd: None,
        pipeline_s: (210.5, 437.7),
    }
}

/// One paired comparison of the paper: (A, B, delta SR %, delta time s, p time, p SR).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedRow {
    /// Method A (ours).
    pub a: &'static str,
    /// Method B (ours).
    pub b: &'static str,
    /// A minus B, success rate points.
    pub delta_sr: f64,
    /// A minus B, mean pipeline time, s.
    pub delta_time_s: f64,
    /// Wilcoxon p on time, as published (a bound).
    pub p_time: &'static str,
    /// McNemar p on success.
    pub p_sr: f64,
}

/// The paper's paired statistics.
pub const PAIRED: [PairedRow; 4] = [
    PairedRow {
        a: "pace",
        b: "react",
        delta_sr: 5.0,
        delta_time_s: -19.3,
        p_time: "< 0.001",
        p_sr: 0.12,
    },
    PairedRow {
        a: "pace",
        b: "react-think",
        delta_sr: 4.0,
        delta_time_s: -1253.6,
        p_time: "< 0.001",
        p_sr: 0.18,
    },
    PairedRow {
        a: "pace",
        b: "react-think-hb512",
        delta_sr: 1.0,
        delta_time_s: -201.2,
        p_time: "< 0.01",
        p_sr: 0.64,
    },
    PairedRow {
        a: "pace-c",
        b: "react-think",
        delta_sr: 7.0,
        delta_time_s: -1256.1,
        p_time: "< 0.001",
        p_sr: 0.06,
    },
];

/// The paper's row for `method` in `suite` (`main`, `control`, `allocation`, `sweep`).
pub fn row_for(suite: &str, method: &str) -> Option<PaperRow> {
    let find = |t: &[(&str, PaperRow)]| t.iter().find(|(m, _)| *m == method).map(|(_, r)| *r);
    match suite {
        "main" => find(&MAIN),
        "control" => find(&CONTROL),
        "allocation" => find(&ALLOCATION),
        "sweep" => {
            let n: u32 = method.strip_prefix("fixed-")?.parse().ok()?;
            SWEEP.iter().find(|(b, _)| *b == n).map(|(_, r)| *r)
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_consistent_where_the_paper_is() {
        // The per-task successes add up to the main table's 10%.
        let sum: f64 = PER_TASK.iter().map(|t| t.sr / 10.0).sum();
        assert_eq!(sum, MAIN[5].1.sr);
        // Fixed-Low/Med/High are sweep levels 100/300/600.
        for (m, r) in ALLOCATION.iter().take(3) {
            let s = row_for("sweep", m).unwrap();
            assert_eq!((s.sr, s.steps, s.think_s), (r.sr, r.steps, r.think_s));
        }
        assert_eq!(row_for("main", "pace-c").unwrap().sr, 13.0);
        assert_eq!(row_for("sweep", "fixed-2400").unwrap().sr, 14.0);
        assert!(row_for("sweep", "fixed-7").is_none());
    }
}
