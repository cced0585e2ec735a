//! An SVG Gantt chart of an episode (`pace run --gantt FILE`).
//!
//! - A header: method, instance, how the episode ended, pipeline time (measured, the
//!   analytic model, serial), steps, hiding rate, cuts and gap misses.
//! - A legend.
//! - Two lanes on one time axis (nominal seconds, ticks at 1, 2 or 5 x 10^k): **think**,
//!   one bar per step for its accepted thought (`think_start_s..think_end_s`), and
//!   **act**, one bar per step for its execution (`start_s..end_s`; an action still
//!   running or cancelled at the end runs to the episode's end, lighter; a failed one is
//!   grey with a red border).
//! - Gaps: the actuator's idle time before a step that the summary counts as a gap miss
//!   (`gap_s` before `start_s`, with a `gap_cause`) as a hatched red band in the act lane.
//! - Cuts: a marker at the end of each truncated thought, a red triangle for a deadline
//!   cut by the watchdog, a purple diamond for the hard budget, a grey one for another
//!   cut.
//!
//! Every bar, band and marker has a `<title>` (a tooltip in browsers) with the step, the
//! action, times, tokens and causes; the action name is also written inside its act bar
//! when it fits, the tokens inside the think bar likewise, and nowhere else, so no two
//! labels overlap: every text's box (its font size x [`CHAR_WIDTH_EM`] per character)
//! is checked against the texts already written before it is written.
//!
//! The chart is a plain SVG string (no plotting crate): it is small, needs no font to
//! write, and its structure is what the tests check.

use std::fmt::Write as _;

use crate::eval::plot::{format_tick, nice_step};
use crate::events::{StepOutcome, ThoughtEnd};
use crate::run::{StepRecord, Summary};

/// The assumed advance of one character, in em: wider than the average of common
/// sans-serif fonts, so that a text fits where its estimated box fits.
pub const CHAR_WIDTH_EM: f64 = 0.62;

const LEFT: f64 = 64.0;
const RIGHT: f64 = 28.0;
/// Baselines of the header's three lines.
const HEADER_Y: [f64; 3] = [22.0, 41.0, 57.0];
/// Centre of the legend's first row, and the distance between rows.
const LEGEND_Y: f64 = 80.0;
const LEGEND_ROW: f64 = 18.0;
const LANE_H: f64 = 28.0;
const LANE_GAP: f64 = 10.0;

/// Vertical positions below the legend (which may take several rows).
#[derive(Debug, Clone, Copy)]
struct Geom {
    think_y: f64,
    act_y: f64,
    axis_y: f64,
    height: f64,
}

impl Geom {
    fn below_legend(rows: usize) -> Geom {
        let think_y = LEGEND_Y + (rows.max(1) - 1) as f64 * LEGEND_ROW + 20.0;
        let act_y = think_y + LANE_H + LANE_GAP;
        let axis_y = act_y + LANE_H + LANE_GAP;
        Geom {
            think_y,
            act_y,
            axis_y,
            height: axis_y + 48.0,
        }
    }
}

const THINK_COLOR: &str = "#3498db";
const REJECTED_COLOR: &str = "#aed6f1";
const ACT_COLOR: &str = "#27ae60";
const ACT_OPEN_COLOR: &str = "#a9dfbf";
const FAILED_COLOR: &str = "#95a5a6";
const GAP_COLOR: &str = "#e74c3c";
const DEADLINE_COLOR: &str = "#c0392b";
const HARD_COLOR: &str = "#8e44ad";
const OTHER_CUT_COLOR: &str = "#7f8c8d";

/// Font size of the texts inside bars.
const BAR_TEXT_SIZE: f64 = 11.0;

/// The fewest characters of an action name written before an ellipsis.
const MIN_SHORT_CHARS: usize = 6;

/// XML-escapes a text.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A finite value or 0.
fn fin(x: f64) -> f64 {
    if x.is_finite() { x } else { 0.0 }
}

/// How a text is anchored at its x.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Anchor {
    Start,
    Middle,
    End,
}

impl Anchor {
    fn as_str(self) -> &'static str {
        match self {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        }
    }

    #[cfg(test)]
    fn parse(s: &str) -> Anchor {
        match s {
            "middle" => Anchor::Middle,
            "end" => Anchor::End,
            _ => Anchor::Start,
        }
    }
}

/// The box a text is assumed to take (`[x0, y0, x1, y1]`): `size` x [`CHAR_WIDTH_EM`]
/// per character wide, from the ascender to the descender around the baseline `y`.
pub(crate) fn text_box(x: f64, y: f64, size: f64, anchor: Anchor, text: &str) -> [f64; 4] {
    let w = text.chars().count() as f64 * size * CHAR_WIDTH_EM;
    let x0 = match anchor {
        Anchor::Start => x,
        Anchor::Middle => x - w / 2.0,
        Anchor::End => x - w,
    };
    [x0, y - 0.8 * size, x0 + w, y + 0.25 * size]
}

fn overlaps(a: &[f64; 4], b: &[f64; 4]) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

/// The SVG being written, and the boxes of its texts so far.
struct Doc {
    out: String,
    texts: Vec<[f64; 4]>,
}

impl Doc {
    /// Writes a text unless its box overlaps one already written; whether it was written.
    fn text(&mut self, x: f64, y: f64, size: f64, anchor: Anchor, attrs: &str, s: &str) -> bool {
        let b = text_box(x, y, size, anchor, s);
        if self.texts.iter().any(|t| overlaps(t, &b)) {
            return false;
        }
        self.texts.push(b);
        let _ = write!(
            self.out,
            r#"<text x="{x:.1}" y="{y:.1}" font-size="{size}" text-anchor="{}"{attrs}>{}</text>"#,
            anchor.as_str(),
            esc(s)
        );
        true
    }

    /// Writes a text ([`BAR_TEXT_SIZE`]) inside `[x0, x1]` (centred) if it fits there, with
    /// 2 px to spare on each side, and overlaps no other text.
    fn text_in(&mut self, x0: f64, x1: f64, y: f64, attrs: &str, s: &str) -> bool {
        let size = BAR_TEXT_SIZE;
        let w = s.chars().count() as f64 * size * CHAR_WIDTH_EM;
        w + 4.0 <= x1 - x0 && self.text((x0 + x1) / 2.0, y, size, Anchor::Middle, attrs, s)
    }

    /// Writes `s` inside `[x0, x1]`: whole if it fits, else cut short with an ellipsis
    /// if at least [`MIN_SHORT_CHARS`] characters fit, else `short` if that fits, else
    /// nothing.
    fn label_in(&mut self, x0: f64, x1: f64, y: f64, attrs: &str, s: &str, short: &str) {
        if self.text_in(x0, x1, y, attrs, s) {
            return;
        }
        let fit = ((x1 - x0 - 4.0) / (BAR_TEXT_SIZE * CHAR_WIDTH_EM)).floor();
        let n = s.chars().count();
        if fit >= (MIN_SHORT_CHARS + 1) as f64 && n > MIN_SHORT_CHARS {
            let keep = (fit as usize - 1).min(n - 1);
            let cut: String = s.chars().take(keep).collect();
            let cut = format!("{}\u{2026}", cut.trim_end());
            if self.text_in(x0, x1, y, attrs, &cut) {
                return;
            }
        }
        let _ = self.text_in(x0, x1, y, attrs, short);
    }

    fn raw(&mut self, s: &str) {
        self.out.push_str(s);
    }
}

/// The end of the chart's time axis: the episode's measured time or the last instant of
/// any record, whichever is later (at least a millisecond).
fn time_end(s: &Summary) -> f64 {
    s.records
        .iter()
        .flat_map(|r| [r.end_s, r.start_s, r.think_end_s, r.think_start_s])
        .chain([s.pipeline_measured_s])
        .map(fin)
        .fold(1e-3, f64::max)
}

/// Ticks `0, step, 2 step, ..` up to `end`, the step a 1, 2 or 5 x 10^k at least `min_step`.
fn ticks(end: f64, min_step: f64) -> Vec<f64> {
    let step = nice_step(min_step.max(end / 12.0));
    let n = (end / step + 1e-9).floor() as usize;
    (0..=n.min(1000)).map(|k| k as f64 * step).collect()
}

/// Whether the step's action did not end (running or cancelled with no end time).
fn open_ended(r: &StepRecord) -> bool {
    r.end_s <= 0.0 || matches!(r.outcome, StepOutcome::Running)
}

fn cut_kind(r: &StepRecord) -> Option<(&'static str, &'static str, &'static str)> {
    if !(r.cut || r.stop_reason.is_cut()) {
        return None;
    }
    Some(match r.stop_reason {
        ThoughtEnd::DeadlineCut => (
            "deadline",
            DEADLINE_COLOR,
            "cut by the watchdog at the deadline",
        ),
        ThoughtEnd::HardBudget => ("hard", HARD_COLOR, "truncated at the hard budget"),
        _ => ("other", OTHER_CUT_COLOR, "cut"),
    })
}

/// A marker shape centred at `(x, y)`: a down-pointing triangle, a diamond or a square.
fn marker(kind: &str, x: f64, y: f64, color: &str) -> String {
    match kind {
        "deadline" => format!(
            r##"<polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="{color}" stroke="#fff" stroke-width="0.8""##,
            x - 5.0,
            y - 5.0,
            x + 5.0,
            y - 5.0,
            x,
            y + 4.0
        ),
        "hard" => format!(
            r##"<polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="{color}" stroke="#fff" stroke-width="0.8""##,
            x,
            y - 5.0,
            x + 4.5,
            y,
            x,
            y + 5.0,
            x - 4.5,
            y
        ),
        _ => format!(
            r##"<rect x="{:.1}" y="{:.1}" width="8" height="8" fill="{color}" stroke="#fff" stroke-width="0.8""##,
            x - 4.0,
            y - 4.0
        ),
    }
}

/// One legend entry: its symbol (drawn at the origin, 18 x 11 px) and its text.
type Entry = (String, &'static str);

/// The legend's entries: think, act, gap, the two cuts, and failed / open actions and
/// other cuts when the episode has them.
fn legend_entries(s: &Summary) -> Vec<Entry> {
    let swatch = |fill: &str, stroke: &str| {
        format!(r#"<rect x="0" y="-6" width="18" height="11" fill="{fill}" stroke="{stroke}"/>"#)
    };
    let mut entries: Vec<Entry> = vec![
        (swatch(THINK_COLOR, "none"), "think (tokens/soft)"),
        (swatch(ACT_COLOR, "none"), "act"),
        (swatch("url(#hatch)", GAP_COLOR), "gap (actuator idle)"),
        (
            format!("{}/>", marker("deadline", 9.0, 0.0, DEADLINE_COLOR)),
            "cut: deadline",
        ),
        (
            format!("{}/>", marker("hard", 9.0, 0.0, HARD_COLOR)),
            "cut: hard budget",
        ),
    ];
    if s.records
        .iter()
        .any(|r| cut_kind(r).is_some_and(|(k, _, _)| k == "other"))
    {
        entries.push((
            format!("{}/>", marker("other", 9.0, 0.0, OTHER_CUT_COLOR)),
            "cut: other",
        ));
    }
    if s.records.iter().any(|r| rejected_span(r).is_some()) {
        entries.push((swatch(REJECTED_COLOR, "none"), "rejected proposals"));
    }
    if s.records.iter().any(|r| r.outcome == StepOutcome::Failed) {
        entries.push((swatch(FAILED_COLOR, DEADLINE_COLOR), "failed action"));
    }
    if s.records.iter().any(open_ended) {
        entries.push((
            swatch(ACT_OPEN_COLOR, "none"),
            "running or cancelled at the end",
        ));
    }
    entries
}

const LEGEND_SIZE: f64 = 11.0;

/// Where each legend entry goes (`x`, row), in rows that fit `width`; and the rows.
fn legend_layout(entries: &[Entry], width: f64) -> (Vec<(f64, usize)>, usize) {
    let mut at = Vec::with_capacity(entries.len());
    let (mut x, mut row) = (10.0, 0);
    for (_, text) in entries {
        let w = 24.0 + text.chars().count() as f64 * LEGEND_SIZE * CHAR_WIDTH_EM;
        if x > 10.0 && x + w > width - 10.0 {
            x = 10.0;
            row += 1;
        }
        at.push((x, row));
        x += w + 18.0;
    }
    (at, row + 1)
}

/// The width of the time axis, px: the median action gets [`MEDIAN_ACT_PX`], within
/// 900..=2400 px.
fn plot_width(s: &Summary, end: f64) -> f64 {
    let mut exec: Vec<f64> = s
        .records
        .iter()
        .map(|r| fin(r.exec_s))
        .filter(|&e| e > 0.0)
        .collect();
    exec.sort_by(f64::total_cmp);
    match exec.get(exec.len() / 2) {
        Some(&median) => (end / median * MEDIAN_ACT_PX).clamp(900.0, 2400.0),
        None => 900.0,
    }
}

/// The width the median action's bar gets when the chart is not at its widest, px.
const MEDIAN_ACT_PX: f64 = 130.0;

/// Renders the chart.
pub fn svg(s: &Summary) -> String {
    let end = time_end(s);
    let plot_w = plot_width(s, end);
    let width = LEFT + plot_w + RIGHT;
    let px = plot_w / end;
    let x = |t: f64| LEFT + fin(t).clamp(0.0, end) * px;
    let entries = legend_entries(s);
    let (legend_at, rows) = legend_layout(&entries, width);
    let g = Geom::below_legend(rows);

    let mut d = Doc {
        out: String::new(),
        texts: Vec::new(),
    };
    let _ = write!(
        d.out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{h:.0}" viewBox="0 0 {width:.0} {h:.0}" font-family="DejaVu Sans, Verdana, sans-serif">"#,
        h = g.height
    );
    d.raw(concat!(
        r#"<defs><pattern id="hatch" patternUnits="userSpaceOnUse" width="6" height="6" patternTransform="rotate(45)">"#,
        r##"<rect width="6" height="6" fill="#e74c3c" fill-opacity="0.3"/>"##,
        r##"<line x1="0" y1="0" x2="0" y2="6" stroke="#e74c3c" stroke-width="3"/></pattern></defs>"##,
        r#"<rect width="100%" height="100%" fill="white"/>"#
    ));

    // Header: what ran and how it ended; times; cuts and gaps.
    let outcome = if s.success {
        "goal reached".to_string()
    } else {
        format!("failed: {}", s.end)
    };
    let detail = s
        .end_detail
        .as_deref()
        .map(|d| format!(" ({d})"))
        .unwrap_or_default();
    let header = [
        (
            15.0,
            r#" font-weight="bold""#,
            format!("{} on {}: {outcome}{detail}", s.method, s.instance),
        ),
        (
            12.0,
            "",
            format!(
                "pipeline time {:.1} s measured (analytic {:.1} s, serial {:.1} s); {} steps; {:.1} % of the thinking hidden",
                s.pipeline_measured_s,
                s.pipeline_model_s,
                s.serial_model_s,
                s.steps,
                100.0 * fin(s.hiding_rate)
            ),
        ),
        (
            12.0,
            "",
            format!(
                "{} cuts ({} deadline, {} superseded); {} gap misses ({:.2} s idle); {} invalid proposals, {} mispredictions",
                s.cuts,
                s.deadline_cuts,
                s.superseded_cuts,
                s.gap_misses,
                s.gap_s,
                s.invalid,
                s.mispredictions
            ),
        ),
    ];
    for ((size, attrs, text), y) in header.iter().zip(HEADER_Y) {
        d.text(10.0, y, *size, Anchor::Start, attrs, text);
    }

    for ((shape, text), (lx, row)) in entries.iter().zip(&legend_at) {
        let ly = LEGEND_Y + *row as f64 * LEGEND_ROW;
        let _ = write!(
            d.out,
            r#"<g class="legend" transform="translate({lx:.1},{ly})">{shape}</g>"#
        );
        d.text(lx + 24.0, ly + 4.0, LEGEND_SIZE, Anchor::Start, "", text);
    }

    // Lanes, grid lines at the ticks.
    let axis_size = 11.0;
    let widest = format_tick(end).chars().count().max(3) as f64 * axis_size * CHAR_WIDTH_EM;
    let tick_values = ticks(end, (widest + 14.0) / px);
    for (name, y) in [("think", g.think_y), ("act", g.act_y)] {
        let _ = write!(
            d.out,
            r##"<rect x="{LEFT}" y="{y}" width="{plot_w:.1}" height="{LANE_H}" fill="#f4f6f7"/>"##
        );
        d.text(
            LEFT - 8.0,
            y + LANE_H / 2.0 + 4.0,
            12.0,
            Anchor::End,
            "",
            name,
        );
    }
    for &t in &tick_values {
        let _ = write!(
            d.out,
            r##"<line x1="{0:.2}" y1="{1}" x2="{0:.2}" y2="{2}" stroke="#000" stroke-opacity="0.12"/>"##,
            x(t),
            g.think_y - 4.0,
            g.axis_y
        );
    }

    for r in &s.records {
        think_bar(&mut d, g, r, &x);
    }
    for r in &s.records {
        gap_band(&mut d, g, r, &x);
    }
    for r in &s.records {
        act_bar(&mut d, g, r, &x, end);
    }
    // Cut markers over the bars: a line at the thought's end, a shape above it.
    for r in &s.records {
        if let Some((kind, color, what)) = cut_kind(r) {
            let cx = x(r.think_end_s);
            let _ = write!(
                d.out,
                r#"<line class="cut {kind}" x1="{cx:.2}" y1="{}" x2="{cx:.2}" y2="{}" stroke="{color}" stroke-width="2"/>"#,
                g.think_y,
                g.think_y + LANE_H
            );
            let _ = write!(
                d.out,
                r#"{} class="cut {kind}"><title>step {}: thought {what} at {:.2} s ({} tokens; soft {}, hard {})</title>{}"#,
                marker(kind, cx, g.think_y - 1.0, color),
                r.step,
                r.think_end_s,
                r.tokens,
                r.soft,
                r.hard,
                if kind == "other" {
                    "</rect>"
                } else {
                    "</polygon>"
                }
            );
        }
    }

    // The axis.
    let _ = write!(
        d.out,
        r##"<line x1="{LEFT}" y1="{0}" x2="{1:.2}" y2="{0}" stroke="#000"/>"##,
        g.axis_y,
        LEFT + plot_w
    );
    for &t in &tick_values {
        let _ = write!(
            d.out,
            r##"<line x1="{0:.2}" y1="{1}" x2="{0:.2}" y2="{2}" stroke="#000"/>"##,
            x(t),
            g.axis_y,
            g.axis_y + 5.0
        );
        d.text(
            x(t),
            g.axis_y + 17.0,
            axis_size,
            Anchor::Middle,
            r#" class="tick""#,
            &format_tick(t),
        );
    }
    d.text(
        LEFT + plot_w / 2.0,
        g.axis_y + 38.0,
        12.0,
        Anchor::Middle,
        "",
        "time since the episode's start (nominal s)",
    );
    if s.records.is_empty() {
        d.text(
            LEFT + plot_w / 2.0,
            g.act_y + LANE_H / 2.0 + 4.0,
            12.0,
            Anchor::Middle,
            "",
            "no steps were executed",
        );
    }
    d.raw("</svg>\n");
    d.out
}

/// The span of a step's rejected tries: from the first try's start (`think_s` before the
/// accepted thought's end; the tries are sequential) to the accepted thought's start.
fn rejected_span(r: &StepRecord) -> Option<(f64, f64)> {
    let t0 = r.think_end_s - r.think_s;
    (r.rejected > 0 && r.think_start_s - t0 > 1e-6).then_some((t0.max(0.0), r.think_start_s))
}

fn think_bar(d: &mut Doc, g: Geom, r: &StepRecord, x: &impl Fn(f64) -> f64) {
    if let Some((t0, t1)) = rejected_span(r) {
        let (x0, x1) = (x(t0), x(t1));
        let _ = write!(
            d.out,
            r##"<rect class="think rejected" x="{x0:.2}" y="{}" width="{:.2}" height="{LANE_H}" fill="{REJECTED_COLOR}" stroke="#fff" stroke-width="0.5"><title>step {}: {} rejected {} {t0:.2}..{t1:.2} s</title></rect>"##,
            g.think_y,
            (x1 - x0).max(1.0),
            r.step,
            r.rejected,
            if r.rejected == 1 {
                "proposal"
            } else {
                "proposals"
            },
        );
    }
    let (x0, x1) = (x(r.think_start_s), x(r.think_end_s));
    let w = (x1 - x0).max(1.0);
    let rejected = match r.rejected {
        0 => String::new(),
        1 => "; 1 rejected proposal before it".to_string(),
        k => format!("; {k} rejected proposals before it"),
    };
    let _ = write!(
        d.out,
        r##"<rect class="think" x="{x0:.2}" y="{}" width="{w:.2}" height="{LANE_H}" fill="{THINK_COLOR}" stroke="#fff" stroke-width="0.5"><title>step {}: think {:.2}..{:.2} s ({:.2} s over all tries{rejected}); {} tokens (soft {}, hard {}, alpha {:.2}), {}; action: {}</title></rect>"##,
        g.think_y,
        r.step,
        r.think_start_s,
        r.think_end_s,
        r.think_s,
        r.tokens,
        r.soft,
        r.hard,
        r.alpha,
        r.stop_reason,
        esc(&r.action)
    );
    let attrs = r##" fill="#fff""##;
    let y = g.think_y + LANE_H / 2.0 + 4.0;
    let _ = d.text_in(x0, x0 + w, y, attrs, &format!("{}/{}", r.tokens, r.soft))
        || d.text_in(x0, x0 + w, y, attrs, &r.tokens.to_string());
}

fn gap_band(d: &mut Doc, g: Geom, r: &StepRecord, x: &impl Fn(f64) -> f64) {
    let Some(cause) = r.gap_cause else {
        return;
    };
    let g0 = x(r.start_s - r.gap_s);
    let g1 = x(r.start_s);
    let w = (g1 - g0).max(2.0);
    let _ = write!(
        d.out,
        r#"<rect class="gap" x="{:.2}" y="{}" width="{w:.2}" height="{LANE_H}" fill="url(#hatch)" stroke="{GAP_COLOR}" stroke-width="1"><title>gap {:.2} s before step {}: {}</title></rect>"#,
        g1 - w,
        g.act_y,
        r.gap_s,
        r.step,
        cause.as_str()
    );
}

fn act_bar(d: &mut Doc, g: Geom, r: &StepRecord, x: &impl Fn(f64) -> f64, end: f64) {
    let open = open_ended(r);
    let t1 = if open { end } else { r.end_s };
    let (x0, x1) = (x(r.start_s), x(t1));
    let w = (x1 - x0).max(1.0);
    let (class, fill, stroke, note) = match (r.outcome, open) {
        (StepOutcome::Failed | StepOutcome::Lost, _) => (
            "act failed",
            FAILED_COLOR,
            DEADLINE_COLOR,
            r.outcome.to_string(),
        ),
        (_, true) => (
            "act open",
            ACT_OPEN_COLOR,
            "#fff",
            format!("{} at the episode's end", r.outcome),
        ),
        _ => ("act", ACT_COLOR, "#fff", r.outcome.to_string()),
    };
    let _ = write!(
        d.out,
        r#"<rect class="{class}" x="{x0:.2}" y="{}" width="{w:.2}" height="{LANE_H}" fill="{fill}" stroke="{stroke}" stroke-width="1"><title>step {}: {} ({:.2}..{:.2} s, {:.2} s, {note})</title></rect>"#,
        g.act_y,
        r.step,
        esc(&r.action),
        r.start_s,
        t1,
        if open { t1 - r.start_s } else { r.exec_s },
    );
    let color = if class == "act" { "#fff" } else { "#000" };
    let attrs = format!(r#" fill="{color}""#);
    let y = g.act_y + LANE_H / 2.0 + 4.0;
    d.label_in(x0, x0 + w, y, &attrs, &r.action, &format!("#{}", r.step));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::{EndReason, GapCause};
    use crate::run::Jitter;

    fn record(step: u32, action: &str, think: (f64, f64), exec: (f64, f64)) -> StepRecord {
        StepRecord {
            step,
            job: u64::from(step) + 1,
            action: action.to_string(),
            outcome: StepOutcome::Succeeded,
            think_s: think.1 - think.0,
            exec_s: exec.1 - exec.0,
            gap_s: 0.0,
            gap_cause: None,
            tokens: 100,
            soft: 120,
            hard: 144,
            alpha: 1.0,
            cut: false,
            stop_reason: ThoughtEnd::Natural,
            rejected: 0,
            think_start_s: think.0,
            think_end_s: think.1,
            start_s: exec.0,
            end_s: exec.1,
            handover_us: 0.0,
            world: "0".repeat(16),
        }
    }

    fn summary(records: Vec<StepRecord>) -> Summary {
        let end = records.iter().map(|r| r.end_s).fold(0.0, f64::max);
        Summary {
            success: true,
            steps: records.len() as u32,
            think_s: records.iter().map(|r| r.think_s).sum(),
            exec_s: records.iter().map(|r| r.exec_s).sum(),
            gap_s: records.iter().map(|r| r.gap_s).sum(),
            pipeline_measured_s: end,
            pipeline_model_s: end,
            serial_model_s: end * 1.5,
            hiding_rate: 0.8,
            cuts: records.iter().filter(|r| r.cut).count() as u32,
            gap_misses: records.iter().filter(|r| r.gap_cause.is_some()).count() as u32,
            mispredictions: 0,
            invalid: 0,
            jitter_us: Jitter::default(),
            handover_us: Jitter::default(),
            cut_lateness_us: Jitter::default(),
            cut_total_us: Jitter::default(),
            deadline_cuts: 1,
            superseded_cuts: 0,
            server_errors: 0,
            server_switches: 0,
            stage_restarts: 0,
            cycle_overruns: 0,
            actuator_late_ends: 0,
            end_lateness_us: Jitter::default(),
            histograms: Default::default(),
            trace_lost: 0,
            decode_errors: 0,
            cancel_error: None,
            prefix: "test".into(),
            time_scale: 1.0,
            method: "pace".into(),
            instance: "synchronous/0_cheese_sandwich seed 42".into(),
            end: EndReason::Goal,
            end_detail: None,
            model: None,
            cores: Default::default(),
            records,
        }
    }

    /// A hand-made episode: a hard-budget cut, a deadline cut, a gap (overrun) before a
    /// failed step, a long and a short action, and one running at the end.
    fn hand_made() -> Summary {
        let mut a = record(
            0,
            "Move robot1 from table1 to board1",
            (0.0, 1.5),
            (1.5, 4.5),
        );
        a.cut = true;
        a.stop_reason = ThoughtEnd::HardBudget;
        let mut b = record(
            1,
            "Pick up lettuce1 from board1 using robot1",
            (1.5, 3.2),
            (4.5, 8.5),
        );
        b.cut = true;
        b.stop_reason = ThoughtEnd::DeadlineCut;
        let mut c = record(2, "Cut <lettuce1> & \"go\"", (4.5, 10.0), (10.0, 11.0));
        c.gap_s = 1.5;
        c.gap_cause = Some(GapCause::Overrun);
        c.outcome = StepOutcome::Failed;
        c.rejected = 2;
        c.think_s = 6.8;
        let mut e = record(
            3,
            "Stack lettuce1 on top of bread1 using robot1",
            (10.0, 10.8),
            (11.0, 0.0),
        );
        e.outcome = StepOutcome::Running;
        e.exec_s = 0.0;
        let mut s = summary(vec![a, b, c, e]);
        s.pipeline_measured_s = 12.0;
        s
    }

    /// Every `<text>`: (x, y, size, anchor, text) with the text unescaped.
    fn texts(svg: &str) -> Vec<(f64, f64, f64, Anchor, String)> {
        let attr = |tag: &str, name: &str| -> String {
            let key = format!(" {name}=\"");
            let i = tag.find(&key).unwrap_or_else(|| panic!("{name} in {tag}")) + key.len();
            tag[i..].split('"').next().unwrap().to_string()
        };
        svg.split("<text ")
            .skip(1)
            .map(|rest| {
                let (tag, body) = rest.split_once('>').unwrap();
                let tag = format!(" {tag}");
                let content = body.split("</text>").next().unwrap();
                let content = content
                    .replace("&lt;", "<")
                    .replace("&gt;", ">")
                    .replace("&quot;", "\"")
                    .replace("&amp;", "&");
                (
                    attr(&tag, "x").parse().unwrap(),
                    attr(&tag, "y").parse().unwrap(),
                    attr(&tag, "font-size").parse().unwrap(),
                    Anchor::parse(&attr(&tag, "text-anchor")),
                    content,
                )
            })
            .collect()
    }

    fn titles(svg: &str) -> Vec<String> {
        svg.split("<title>")
            .skip(1)
            .map(|t| t.split("</title>").next().unwrap().to_string())
            .collect()
    }

    fn assert_readable(svg: &str) {
        assert!(svg.starts_with("<svg ") && svg.trim_end().ends_with("</svg>"));
        let t = texts(svg);
        let boxes: Vec<[f64; 4]> = t
            .iter()
            .map(|(x, y, size, a, s)| text_box(*x, *y, *size, *a, s))
            .collect();
        for i in 0..boxes.len() {
            for j in i + 1..boxes.len() {
                assert!(
                    !overlaps(&boxes[i], &boxes[j]),
                    "{:?} overlaps {:?}",
                    t[i].4,
                    t[j].4
                );
            }
        }
        // Ticks: numbers, increasing, left to right.
        let ticks: Vec<(f64, f64)> = svg
            .split("<text ")
            .filter(|s| s.contains(r#"class="tick""#))
            .map(|s| {
                let x: f64 = s
                    .split("x=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap();
                let v: f64 = s
                    .split('>')
                    .nth(1)
                    .unwrap()
                    .split('<')
                    .next()
                    .unwrap()
                    .parse()
                    .unwrap();
                (x, v)
            })
            .collect();
        assert!(ticks.len() >= 3, "{ticks:?}");
        assert_eq!(ticks[0].1, 0.0);
        for w in ticks.windows(2) {
            assert!(w[1].0 > w[0].0 && w[1].1 > w[0].1, "{ticks:?}");
        }
        // 1, 2 or 5 x 10^k apart.
        let step = ticks[1].1 - ticks[0].1;
        let mant = step / 10f64.powf(step.log10().floor());
        assert!(
            [1.0, 2.0, 5.0].iter().any(|m| (mant - m).abs() < 1e-9),
            "step {step}"
        );
        for legend in ["think", "act", "gap", "cut: deadline", "cut: hard budget"] {
            assert!(t.iter().any(|x| x.4.starts_with(legend)), "legend {legend}");
        }
    }

    #[test]
    fn hand_made_episode() {
        let s = hand_made();
        let svg = svg(&s);
        assert_readable(&svg);
        let titles = titles(&svg);
        // One act title and one think title per step, both naming the action.
        for r in &s.records {
            let act: Vec<&String> = titles
                .iter()
                .filter(|t| t.starts_with(&format!("step {}: {}", r.step, esc(&r.action))))
                .collect();
            assert_eq!(act.len(), 1, "{}: {titles:?}", r.step);
            let think = titles
                .iter()
                .filter(|t| t.starts_with(&format!("step {}: think", r.step)))
                .filter(|t| t.ends_with(&format!("action: {}", esc(&r.action))))
                .count();
            assert_eq!(think, 1);
        }
        // The gap: a band with its cause in its title.
        assert_eq!(svg.matches(r#"<rect class="gap""#).count(), 1);
        assert!(
            titles
                .iter()
                .any(|t| t == "gap 1.50 s before step 2: overrun")
        );
        // The cuts: one deadline and one hard-budget marker (line + shape each).
        assert_eq!(svg.matches(r#"class="cut deadline""#).count(), 2);
        assert_eq!(svg.matches(r#"class="cut hard""#).count(), 2);
        assert!(
            titles
                .iter()
                .any(|t| t.starts_with("step 1: thought cut by the watchdog at the deadline"))
        );
        assert!(
            titles
                .iter()
                .any(|t| t.starts_with("step 0: thought truncated at the hard budget"))
        );
        // Failed and running actions, and their legend entries.
        assert_eq!(svg.matches(r#"class="act failed""#).count(), 1);
        assert_eq!(svg.matches(r#"class="act open""#).count(), 1);
        let t: Vec<String> = texts(&svg).into_iter().map(|t| t.4).collect();
        assert!(t.contains(&"failed action".to_string()));
        assert!(t.contains(&"running or cancelled at the end".to_string()));
        assert!(titles.iter().any(|t| t.contains("2 rejected proposals")));
        // Action names inside the bars where they fit (the long steps), never half.
        assert!(t.contains(&"Pick up lettuce1 from board1 using robot1".to_string()));
        // The failed step's bar is too short for its name: cut short with an ellipsis.
        assert!(
            t.iter()
                .any(|t| t.starts_with("Cut <") && t.ends_with('\u{2026}')),
            "{t:?}"
        );
        // The rejected tries of step 2 (4.5 s of thinking before its accepted thought).
        assert!(
            titles
                .iter()
                .any(|t| t == "step 2: 2 rejected proposals 3.20..4.50 s"),
            "{titles:?}"
        );
        assert!(t.contains(&"rejected proposals".to_string()));
        // The header.
        assert!(t[0].starts_with("pace on synchronous/0_cheese_sandwich seed 42: goal reached"));
        assert!(t[1].starts_with("pipeline time 12.0 s measured"));
        assert!(t[2].starts_with("2 cuts (1 deadline, 0 superseded); 1 gap misses"));
        // No records at all: a chart still, with its axis.
        let empty = svg_of_empty();
        assert!(empty.contains("no steps were executed"));
    }

    fn svg_of_empty() -> String {
        let mut s = summary(Vec::new());
        s.success = false;
        s.end = EndReason::Fatal;
        s.end_detail = Some("server down".into());
        s.pipeline_measured_s = f64::NAN;
        let svg = svg(&s);
        assert!(svg.contains("failed: fatal (server down)"));
        svg
    }

    /// Crowded: many short steps; labels that do not fit are left out, none overlap.
    #[test]
    fn crowded_episode_has_no_overlapping_labels() {
        let mut recs = Vec::new();
        let mut t = 0.0;
        for k in 0..60 {
            let think = (t, t + 0.3 + 0.1 * f64::from(k % 3));
            let exec = (think.1, think.1 + 0.5 + f64::from(k % 4));
            let mut r = record(k, "Move robot1 from table1 to table2", think, exec);
            if k % 5 == 1 {
                r.gap_s = 0.2;
                r.gap_cause = Some(GapCause::ServerStall);
                r.start_s += 0.2;
                r.end_s += 0.2;
            }
            if k % 7 == 0 {
                r.cut = true;
                r.stop_reason = ThoughtEnd::DeadlineCut;
            }
            t = r.end_s;
            recs.push(r);
        }
        let svg = svg(&summary(recs));
        assert_readable(&svg);
        assert_eq!(svg.matches(r#"<rect class="gap""#).count(), 12);
        assert_eq!(
            titles(&svg)
                .iter()
                .filter(|t| t.ends_with("server_stall"))
                .count(),
            12
        );
    }

    /// A real (virtual-time) episode.
    #[test]
    fn virtual_episode() {
        let opts = crate::episode::EpisodeOptions {
            clock: "virtual".into(),
            ..Default::default()
        };
        let s = crate::episode::run(&opts).unwrap();
        assert!(!s.records.is_empty());
        let svg = svg(&s);
        assert_readable(&svg);
        let titles = titles(&svg);
        for r in &s.records {
            let prefix = format!("step {}: {}", r.step, esc(&r.action));
            assert_eq!(titles.iter().filter(|t| t.starts_with(&prefix)).count(), 1);
        }
        let cuts = s.records.iter().filter(|r| cut_kind(r).is_some()).count();
        assert_eq!(svg.matches("<line class=\"cut ").count(), cuts);
        if let Some(dir) = std::env::var_os("PACE_PLOT_SAMPLES") {
            let dir = std::path::PathBuf::from(dir);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("gantt-virtual.svg"), &svg).unwrap();
            std::fs::write(dir.join("gantt-hand.svg"), super::svg(&hand_made())).unwrap();
        }
    }
}
