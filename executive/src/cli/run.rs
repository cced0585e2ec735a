//! `pace run`: one episode of the Interleaved Think-Act loop.

use crate::episode::EpisodeOptions;
use crate::events::EndReason;
use crate::run::Summary;
use clap::Args;
use std::process::ExitCode;

/// Run one episode (defaults: synthetic server and simulated actuator in-process).
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The episode.
    #[command(flatten)]
    pub episode: EpisodeOptions,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Exit code of an episode stopped by Ctrl-C (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;
/// Exit code of an episode that ran but did not reach the goal.
pub const EXIT_FAILED_EPISODE: u8 = 2;

/// Runs `pace run`.
pub fn run(a: RunArgs) -> ExitCode {
    let mut options = a.episode;
    options.progress = !a.json;
    match crate::episode::run(&options) {
        Ok(s) => {
            if a.json {
                println!("{}", serde_json::to_string(&s).unwrap_or_default());
            } else {
                print_table(&s);
            }
            match (s.success, s.end) {
                (true, _) => ExitCode::SUCCESS,
                (false, EndReason::Interrupted) => ExitCode::from(EXIT_INTERRUPTED),
                (false, _) => ExitCode::from(EXIT_FAILED_EPISODE),
            }
        }
        Err(e) => {
            eprintln!("pace run: {e}");
            ExitCode::FAILURE
        }
    }
}

fn print_table(s: &Summary) {
    println!();
    println!("services            {}", s.prefix);
    println!("instance            {}", s.instance);
    println!("method              {}", s.method);
    if let Some(m) = &s.model {
        let what = pace_llm_bridge::synthetic::Profile::parse(&m.profile)
            .map(|p| p.describe())
            .unwrap_or("synthetic model, custom parameters (simulated success rates)");
        println!("model profile       {}: {what}", m.profile);
    }
    println!(
        "result              {} ({}{}, {} steps)",
        if s.success { "success" } else { "failure" },
        s.end,
        s.end_detail
            .as_deref()
            .map(|d| format!(": {d}"))
            .unwrap_or_default(),
        s.steps
    );
    println!("think               {:.2} s", s.think_s);
    println!("exec                {:.2} s", s.exec_s);
    println!(
        "gaps                {:.2} s ({} gap misses)",
        s.gap_s, s.gap_misses
    );
    println!("pipeline measured   {:.2} s", s.pipeline_measured_s);
    println!("pipeline analytic   {:.2} s", s.pipeline_model_s);
    println!("serial model        {:.2} s", s.serial_model_s);
    println!("hiding rate         {:.1} %", 100.0 * s.hiding_rate);
    println!(
        "cuts                {} ({} by the watchdog at the deadline, {} superseded)",
        s.cuts, s.deadline_cuts, s.superseded_cuts
    );
    if s.deadline_cuts > 0 {
        println!(
            "cut latency         deadline to stream closed p50 {:.0} us, p99 {:.0} us (deadline to cut() p50 {:.0} us, p99 {:.0} us)",
            s.cut_total_us.p50, s.cut_total_us.p99, s.cut_lateness_us.p50, s.cut_lateness_us.p99
        );
    }
    if s.handover_us.count > 0 {
        println!(
            "hand-over latency   p50 {:.0} us, p99 {:.0} us over {} ready hand-overs",
            s.handover_us.p50, s.handover_us.p99, s.handover_us.count
        );
    }
    println!("invalid proposals   {}", s.invalid);
    println!(
        "actuator end        p50 {:.0} us, p99 {:.0} us after the expected end ({} late by more than a cycle)",
        s.end_lateness_us.p50, s.end_lateness_us.p99, s.actuator_late_ends
    );
    println!("mispredictions      {}", s.mispredictions);
    println!(
        "wake-up latency     p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        s.jitter_us.p50, s.jitter_us.p99, s.jitter_us.max
    );
    println!(
        "time scale          {} (times in nominal seconds)",
        s.time_scale
    );
}
