//! Target `method_toml`: `pace_executive::config::MethodConfig::from_toml` on arbitrary
//! text.
//!
//! A configuration that parses is then used the way an episode uses it: its hard cap and
//! prompt tier for a grant, and a budget allocator over its parameters
//! (`BudgetAllocator::new`, the first grant, grants for the four action durations,
//! `record` after failures and successes). It must also serialise and parse back to the
//! same configuration (compared as TOML text, so that a NaN compares equal).

use pace_executive::budget::{BudgetAllocator, LiveSpeed};
use pace_executive::config::MethodConfig;

/// The target.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = MethodConfig::from_toml(text) else {
        return;
    };
    let shown = toml_text(&cfg);
    match MethodConfig::from_toml(&shown) {
        Ok(back) => assert_eq!(toml_text(&back), shown, "the configuration round-trips"),
        Err(e) => panic!("a parsed configuration does not parse back: {e}\n{shown}"),
    }
    let _ = (cfg.pipelined(), cfg.open_loop());
    let mut alloc = BudgetAllocator::new(cfg.budget.clone());
    let lives = [
        LiveSpeed::NONE,
        LiveSpeed {
            v: Some(80.0),
            overhead_s: Some(0.5),
        },
    ];
    for live in lives {
        let g = alloc.first(live);
        let _ = (cfg.hard_cap(&g), cfg.prompt_tier(&g));
        for (i, t) in [3.0, 4.0, 5.0, 6.0].into_iter().enumerate() {
            let g = alloc.next(t, live);
            let _ = (
                cfg.hard_cap(&g),
                cfg.prompt_tier(&g),
                g.tier.instruction(g.soft),
            );
            alloc.record(i % 2 == 0);
        }
    }
}

fn toml_text(cfg: &MethodConfig) -> String {
    match toml::to_string(cfg) {
        Ok(s) => s,
        Err(e) => panic!("a parsed configuration does not serialise: {e}\n{cfg:?}"),
    }
}
