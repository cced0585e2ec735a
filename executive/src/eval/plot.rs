//! The Pareto plot of `pace eval`: success rate against pipeline time, one point per
//! method (or per method and budget), as SVG and PNG, as in the paper.
//!
//! - x: pipeline time in seconds, on a log scale when the points span more than
//!   [`LOG_SCALE_RATIO`] (ticks at 1, 2 and 5 x 10^k), linear otherwise;
//! - y: success rate in percent, with the Wilson interval of each point as a vertical
//!   error bar;
//! - the empirical Pareto frontier ([`pareto_frontier`]) as a dashed line;
//! - baselines as open circles, PACE variants as filled triangles, each labelled: a
//!   greedy placement (most crowded points first) tries offsets around each point in
//!   rings of growing distance and keeps the nearest one that overlaps no other label and
//!   no marker, preferring spots that cross no error bar, frontier or leader line; labels
//!   from the third ring on get a thin leader line to their point;
//! - a legend and axis titles.
//!
//! An empty point list is an error ([`PlotError::Empty`]), as is a point with a
//! non-finite or out-of-range value ([`PlotError::InvalidPoint`]): nothing here panics on
//! input. Points that coincide, or a single point (a zero range), are fine: the ranges
//! are padded.
//!
//! **Fonts.** The PNG is drawn by plotters' bitmap backend with text rasterised by
//! `ab_glyph` from a font embedded in the binary (`executive/assets/`: a subset of
//! DejaVu Sans, Bitstream Vera licence), registered as `sans-serif`. plotters' default
//! `ttf` feature would look fonts up through font-kit and fontconfig instead, and draw
//! no text (or fail) on a machine without system fonts. The SVG names the `sans-serif`
//! family and leaves the rendering to the viewer; its layout (label boxes, margins) is
//! measured with the same embedded font, whose glyphs are wider than most sans-serif
//! fonts, so the boxes are conservative for whatever font the viewer picks.
//!
//! ```
//! use pace_executive::eval::plot::{ParetoPoint, PointKind, pareto_frontier, pareto_svg};
//!
//! let points = vec![
//!     ParetoPoint::new("serial", PointKind::Baseline, 0.62, 0.52, 0.71, 1450.0),
//!     ParetoPoint::new("pace", PointKind::Pace, 0.60, 0.50, 0.69, 310.0),
//!     ParetoPoint::new("pace-fast", PointKind::Pace, 0.41, 0.32, 0.51, 35.0),
//!     ParetoPoint::new("reactive", PointKind::Baseline, 0.30, 0.22, 0.40, 120.0),
//! ];
//! // "reactive" is dominated (slower than pace-fast, and less successful).
//! assert_eq!(pareto_frontier(&points), [2, 1, 0]);
//! let svg = pareto_svg(&points, "synchronous tasks")?;
//! assert!(svg.contains("<svg") && svg.contains("pace-fast"));
//! // write_pareto(&points, "synchronous tasks", "pareto.svg".as_ref(), "pareto.png".as_ref())?;
//! # Ok::<(), pace_executive::eval::plot::PlotError>(())
//! ```

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Width of the plot, pixels (SVG user units and PNG pixels alike).
pub const WIDTH: u32 = 960;
/// Height of the plot, pixels.
pub const HEIGHT: u32 = 640;
/// The time axis is logarithmic when the largest time is more than this many times the
/// smallest (and the smallest is positive).
pub const LOG_SCALE_RATIO: f64 = 10.0;

/// The embedded font (see the module docs and `executive/assets/README.md`).
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans-subset.ttf");
/// The family the font is registered as (the SVG's `font-family`).
pub(crate) const FAMILY: &str = "sans-serif";

// Text sizes in plotters' unit (about 1.24 x the em size; the SVG's font-size is
// size / 1.24).
const TITLE_SIZE: f64 = 22.0;
const LEGEND_SIZE: f64 = 15.0;
const TICK_SIZE: f64 = 15.0;
const DESC_SIZE: f64 = 17.0;
const LABEL_SIZE: f64 = 14.0;

pub(crate) const BASELINE_COLOR: RGBColor = RGBColor(31, 119, 180);
pub(crate) const PACE_COLOR: RGBColor = RGBColor(214, 39, 40);
const FRONTIER_COLOR: RGBColor = RGBColor(70, 70, 70);
const LEADER_COLOR: RGBColor = RGBColor(150, 150, 150);

/// Half the size of a marker's box, pixels.
const MARKER_R: f64 = 7.0;
/// Dash and gap of the frontier line, pixels.
const DASH: (i32, i32) = (9, 6);

/// Which kind of method a point is: drawn as an open circle or a filled triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PointKind {
    /// A baseline method (open circle).
    Baseline,
    /// A PACE variant (filled triangle).
    Pace,
}

/// One point of the Pareto plot.
#[derive(Debug, Clone, PartialEq)]
pub struct ParetoPoint {
    /// Label next to the point (method, budget).
    pub label: String,
    /// Baseline or PACE.
    pub kind: PointKind,
    /// Success rate, 0..=1.
    pub success: f64,
    /// Lower end of its confidence interval (Wilson), 0..=success.
    pub ci_lo: f64,
    /// Upper end of its confidence interval, success..=1.
    pub ci_hi: f64,
    /// Pipeline time, nominal s (>= 0; the mean over episodes).
    pub pipeline_s: f64,
}

impl ParetoPoint {
    /// A point (fields in declaration order).
    pub fn new(
        label: impl Into<String>,
        kind: PointKind,
        success: f64,
        ci_lo: f64,
        ci_hi: f64,
        pipeline_s: f64,
    ) -> Self {
        ParetoPoint {
            label: label.into(),
            kind,
            success,
            ci_lo,
            ci_hi,
            pipeline_s,
        }
    }
}

/// Why a plot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// No points: there is nothing to scale the axes to.
    #[error("no points to plot")]
    Empty,
    /// A point has a non-finite or out-of-range value.
    #[error("point {index} ({label:?}): {problem}")]
    InvalidPoint {
        /// Its index in the input.
        index: usize,
        /// Its label.
        label: String,
        /// What is wrong.
        problem: String,
    },
    /// The embedded font did not load (a corrupt build).
    #[error("the embedded font could not be loaded")]
    Font,
    /// plotters failed to draw.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The PNG encoder failed.
    #[error("PNG encoding failed: {0}")]
    Png(String),
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

pub(crate) fn draw_err(e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw(e.to_string())
}

/// The indices of the points on the empirical Pareto frontier, by increasing time (ties:
/// higher success first, then input order).
///
/// A point is on the frontier unless another point dominates it: is at most as slow and
/// at least as successful, and strictly better in one of the two. So of two points with
/// the same success rate only the faster one is on the frontier, of two with the same
/// time only the more successful one, and exact duplicates are both on it. Points with a
/// non-finite time or success are never on it (and never dominate).
pub fn pareto_frontier(points: &[ParetoPoint]) -> Vec<usize> {
    let ok = |p: &ParetoPoint| p.pipeline_s.is_finite() && p.success.is_finite();
    let dominates = |a: &ParetoPoint, b: &ParetoPoint| {
        a.pipeline_s <= b.pipeline_s
            && a.success >= b.success
            && (a.pipeline_s < b.pipeline_s || a.success > b.success)
    };
    let mut on: Vec<usize> = (0..points.len())
        .filter(|&i| ok(&points[i]) && !points.iter().any(|q| ok(q) && dominates(q, &points[i])))
        .collect();
    on.sort_by(|&a, &b| {
        let (p, q) = (&points[a], &points[b]);
        p.pipeline_s
            .total_cmp(&q.pipeline_s)
            .then(q.success.total_cmp(&p.success))
            .then(a.cmp(&b))
    });
    on
}

/// Checks every point (see [`PlotError::InvalidPoint`]).
fn validate(points: &[ParetoPoint]) -> Result<(), PlotError> {
    if points.is_empty() {
        return Err(PlotError::Empty);
    }
    const EPS: f64 = 1e-9;
    for (index, p) in points.iter().enumerate() {
        let bad = |problem: String| PlotError::InvalidPoint {
            index,
            label: p.label.clone(),
            problem,
        };
        for (name, v) in [
            ("success", p.success),
            ("ci_lo", p.ci_lo),
            ("ci_hi", p.ci_hi),
            ("pipeline_s", p.pipeline_s),
        ] {
            if !v.is_finite() {
                return Err(bad(format!("{name} is {v}")));
            }
        }
        if p.pipeline_s < 0.0 {
            return Err(bad(format!("negative pipeline time {}", p.pipeline_s)));
        }
        if !(-EPS..=1.0 + EPS).contains(&p.success) {
            return Err(bad(format!("success {} outside 0..=1", p.success)));
        }
        if !(p.ci_lo >= -EPS && p.ci_lo <= p.success + EPS && p.success <= p.ci_hi + EPS)
            || p.ci_hi > 1.0 + EPS
        {
            return Err(bad(format!(
                "interval {}..{} does not hold {} within 0..=1",
                p.ci_lo, p.ci_hi, p.success
            )));
        }
    }
    Ok(())
}

/// Registers the embedded font with plotters once per process.
pub(crate) fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Ticks at multiples of a 1, 2 or 5 x 10^k step covering `lo..=hi`, at most about
/// `max_ticks` of them. Empty for a non-finite or empty range; `[lo]` when `lo == hi`.
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Vec::new();
    }
    if hi == lo {
        return vec![lo];
    }
    let step = nice_step((hi - lo) / max_ticks.max(1) as f64);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last)
        .take(max_ticks.max(1) * 3)
        .map(|k| k as f64 * step + 0.0)
        .collect()
}

/// The smallest 1, 2 or 5 x 10^k at least `raw` (`raw` > 0 and finite).
pub fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw * (1.0 - 1e-12))
        .unwrap_or(10.0 * mag)
}

/// A tick value as text: at most 6 significant digits, no trailing zeros.
pub fn format_tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{}", if v.is_finite() { 0.0 } else { v });
    }
    let digits = 6 - v.abs().log10().ceil() as i32;
    let p = 10f64.powi(digits);
    let r = (v * p).round() / p;
    format!("{r}")
}

/// One axis, in plot units (log10 of the value for a log axis).
#[derive(Debug, Clone)]
struct Axis {
    log: bool,
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    minor: Vec<f64>,
}

impl Axis {
    fn to_plot(&self, v: f64) -> f64 {
        if self.log { v.log10() } else { v }
    }

    fn value(&self, u: f64) -> f64 {
        if self.log { 10f64.powf(u) } else { u }
    }
}

fn time_axis(times: &[f64]) -> Axis {
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let max = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if min > 0.0 && max / min > LOG_SCALE_RATIO {
        let (ul, uh) = (min.log10(), max.log10());
        let pad = 0.06 * (uh - ul);
        let (lo, hi) = (ul - pad, uh + pad);
        let decades = (lo.floor() as i32)..=(hi.ceil() as i32);
        let at = |ms: &[f64]| -> Vec<f64> {
            decades
                .clone()
                .flat_map(|k| ms.iter().map(move |m| (m * 10f64.powi(k)).log10()))
                .filter(|u| (lo..=hi).contains(u))
                .collect()
        };
        let mut ticks = at(&[1.0, 2.0, 5.0]);
        if ticks.len() > 10 {
            ticks = at(&[1.0]);
        }
        let minor = at(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        return Axis {
            log: true,
            lo,
            hi,
            ticks,
            minor,
        };
    }
    let pad = if max > min {
        0.06 * (max - min)
    } else {
        (0.1 * max.abs()).max(1.0)
    };
    let lo = if min > 0.0 {
        (min - pad).max(0.0)
    } else {
        min - pad
    };
    let hi = max + pad;
    let ticks = nice_ticks(lo, hi, 8);
    let minor = match ticks.as_slice() {
        [a, b, ..] => nice_ticks(lo, hi, 8 * ((b - a) / nice_step((b - a) / 5.0)) as usize),
        _ => Vec::new(),
    };
    Axis {
        log: false,
        lo,
        hi,
        ticks,
        minor,
    }
}

fn success_axis(lo_pct: f64, hi_pct: f64) -> Axis {
    let pad = (0.06 * (hi_pct - lo_pct)).max(4.0);
    let lo = (lo_pct - pad).max(-3.0);
    let hi = hi_pct + pad;
    let ticks: Vec<f64> = nice_ticks(lo, hi, 8)
        .into_iter()
        .filter(|t| (0.0..=100.0).contains(t))
        .collect();
    Axis {
        log: false,
        lo,
        hi,
        ticks,
        minor: Vec::new(),
    }
}

/// An axis-aligned box in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Rect {
    fn around(cx: f64, cy: f64, r: f64) -> Rect {
        Rect {
            x0: cx - r,
            y0: cy - r,
            x1: cx + r,
            y1: cy + r,
        }
    }

    /// The same centre, `h` high.
    fn with_height(self, h: f64) -> Rect {
        let cy = (self.y0 + self.y1) / 2.0;
        Rect {
            y0: cy - h / 2.0,
            y1: cy + h / 2.0,
            ..self
        }
    }

    fn overlap(&self, o: &Rect) -> f64 {
        let w = self.x1.min(o.x1) - self.x0.max(o.x0);
        let h = self.y1.min(o.y1) - self.y0.max(o.y0);
        if w > 0.0 && h > 0.0 { w * h } else { 0.0 }
    }

    fn inside(&self, area: &Rect) -> bool {
        self.x0 >= area.x0 && self.y0 >= area.y0 && self.x1 <= area.x1 && self.y1 <= area.y1
    }

    /// The point of the box nearest to `(x, y)`.
    fn nearest(&self, x: f64, y: f64) -> (f64, f64) {
        (x.clamp(self.x0, self.x1), y.clamp(self.y0, self.y1))
    }
}

/// Where a label went.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Placed {
    rect: Rect,
    /// Far from its point: drawn with a leader line.
    leader: bool,
}

/// Gaps between a marker's box and its label, by ring (nearest first); labels from
/// [`LEADER_RING`] on get a leader line.
const GAPS: [f64; 6] = [3.0, 12.0, 24.0, 40.0, 60.0, 85.0];
const LEADER_RING: usize = 2;
/// Directions tried on each ring, in order of preference: right, upper right, lower
/// right, above, below, left, upper left, lower left.
const DIRS: [(i8, i8); 8] = [
    (1, 0),
    (1, -1),
    (1, 1),
    (0, -1),
    (0, 1),
    (-1, 0),
    (-1, -1),
    (-1, 1),
];

/// The start (on the marker's edge) and end (on the label box) of a leader line.
fn leader_ends(rect: &Rect, (cx, cy): (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let (lx, ly) = rect.nearest(cx, cy);
    let d = (lx - cx).hypot(ly - cy).max(1.0);
    let start = (cx + (lx - cx) * MARKER_R / d, cy + (ly - cy) * MARKER_R / d);
    (start, (lx, ly))
}

/// Small boxes every 3 pixels along a segment (to score what a line crosses).
fn samples((ax, ay): (f64, f64), (bx, by): (f64, f64), r: f64) -> Vec<Rect> {
    let n = ((bx - ax).hypot(by - ay) / 3.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            Rect::around(ax + t * (bx - ax), ay + t * (by - ay), r)
        })
        .collect()
}

/// Greedy label placement: labels of the most crowded points first; for each, every
/// candidate offset (rings x directions, nearest first) is scored by what the box (and
/// its leader line, from [`LEADER_RING`] on) overlaps: markers and labels placed so far
/// (weighted so that any overlap loses to any free spot), `soft` obstacles (error bars,
/// the frontier) and leader lines placed so far (a crossing costs about one ring), plus
/// its distance. Candidates outside `area` are skipped unless there is no other. Returns
/// one box per anchor.
fn place_labels(
    anchors: &[(f64, f64)],
    sizes: &[(f64, f64)],
    soft: &[Rect],
    area: Rect,
) -> Vec<Placed> {
    const HARD: f64 = 1e6;
    const SOFT: f64 = 10.0;
    const RING: f64 = 350.0;
    const DIR: f64 = 10.0;
    let n = anchors.len();
    let markers: Vec<Rect> = anchors
        .iter()
        .map(|&(x, y)| Rect::around(x, y, MARKER_R + 1.0))
        .collect();
    let crowd = |i: usize| {
        anchors
            .iter()
            .filter(|&&(x, y)| (x - anchors[i].0).hypot(y - anchors[i].1) < 90.0)
            .count()
    };
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(crowd(i)), i));
    let mut placed: Vec<Option<Placed>> = vec![None; n];
    let mut taken: Vec<Rect> = Vec::with_capacity(n);
    let mut leaders: Vec<Rect> = Vec::new();
    for &i in &order {
        let (cx, cy) = anchors[i];
        let (w, h) = sizes[i];
        let mut best: Option<(f64, Placed)> = None;
        let mut fallback: Option<Placed> = None;
        for (ring, gap) in GAPS.iter().enumerate() {
            for (k, &(dx, dy)) in DIRS.iter().enumerate() {
                let diag = dx != 0 && dy != 0;
                let off = MARKER_R + if diag { gap * 0.7 } else { *gap };
                let x0 = match dx {
                    1 => cx + off,
                    -1 => cx - off - w,
                    _ => cx - w / 2.0,
                };
                let y0 = match dy {
                    -1 => cy - off - h,
                    1 => cy + off,
                    _ => cy - h / 2.0,
                };
                let rect = Rect {
                    x0,
                    y0,
                    x1: x0 + w,
                    y1: y0 + h,
                };
                let p = Placed {
                    rect,
                    leader: ring >= LEADER_RING,
                };
                if !rect.inside(&area) {
                    fallback.get_or_insert(p);
                    continue;
                }
                let hard: f64 = markers.iter().chain(&taken).map(|m| rect.overlap(m)).sum();
                let mut soft_area: f64 = soft.iter().chain(&leaders).map(|s| rect.overlap(s)).sum();
                let mut hard_line = 0.0;
                if p.leader {
                    let (a, b) = leader_ends(&rect, (cx, cy));
                    for d in samples(a, b, 1.0) {
                        hard_line += markers
                            .iter()
                            .enumerate()
                            .filter(|&(j, _)| j != i)
                            .map(|(_, m)| d.overlap(m))
                            .chain(taken.iter().map(|t| d.overlap(t)))
                            .sum::<f64>();
                        soft_area += soft.iter().map(|s| d.overlap(s)).sum::<f64>();
                    }
                }
                let cost = HARD * (hard + hard_line)
                    + SOFT * soft_area
                    + RING * ring as f64
                    + DIR * k as f64;
                if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((cost, p));
                }
            }
        }
        let p = match (best, fallback) {
            (Some((_, p)), _) => p,
            (None, Some(mut p)) => {
                // Nothing fits inside the area (a label wider than the plot): clamp.
                let (w, h) = (p.rect.x1 - p.rect.x0, p.rect.y1 - p.rect.y0);
                p.rect.x0 = p.rect.x0.clamp(area.x0, (area.x1 - w).max(area.x0));
                p.rect.y0 = p.rect.y0.clamp(area.y0, (area.y1 - h).max(area.y0));
                p.rect.x1 = p.rect.x0 + w;
                p.rect.y1 = p.rect.y0 + h;
                p
            }
            (None, None) => Placed {
                rect: Rect::around(cx, cy, 0.0),
                leader: false,
            },
        };
        if p.leader {
            let (a, b) = leader_ends(&p.rect, (cx, cy));
            leaders.extend(samples(a, b, 1.0));
        }
        taken.push(p.rect);
        placed[i] = Some(p);
    }
    placed
        .into_iter()
        .zip(anchors)
        .map(|(p, &(x, y))| {
            p.unwrap_or(Placed {
                rect: Rect::around(x, y, 0.0),
                leader: false,
            })
        })
        .collect()
}

/// What [`render`] laid out (for the tests).
#[derive(Debug, Clone)]
#[cfg_attr(not(test), allow(dead_code))]
struct Layout {
    /// Marker boxes, by point.
    markers: Vec<Rect>,
    /// Label boxes, by point.
    labels: Vec<Placed>,
    /// The plotting area.
    area: Rect,
    /// Whether the time axis is logarithmic.
    log_x: bool,
    /// Time-axis tick values (s).
    x_ticks: Vec<f64>,
}

fn kind_color(k: PointKind) -> RGBColor {
    match k {
        PointKind::Baseline => BASELINE_COLOR,
        PointKind::Pace => PACE_COLOR,
    }
}

fn draw_marker<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    kind: PointKind,
    (x, y): (i32, i32),
) -> Result<(), PlotError> {
    match kind {
        PointKind::Baseline => {
            root.draw(&Circle::new((x, y), 6, WHITE.filled()))
                .map_err(draw_err)?;
            root.draw(&Circle::new((x, y), 6, BASELINE_COLOR.stroke_width(2)))
                .map_err(draw_err)?;
        }
        PointKind::Pace => {
            root.draw(&Polygon::new(
                vec![(x, y - 8), (x - 7, y + 5), (x + 7, y + 5)],
                PACE_COLOR.filled(),
            ))
            .map_err(draw_err)?;
        }
    }
    Ok(())
}

/// Draws the plot on `root` (any plotters backend).
fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[ParetoPoint],
    title: &str,
) -> Result<Layout, PlotError> {
    validate(points)?;
    ensure_font()?;
    let (w, _) = root.dim_in_pixel();
    root.fill(&WHITE).map_err(draw_err)?;

    // Title and legend above the chart.
    if !title.is_empty() {
        let style = TextStyle::from((FAMILY, TITLE_SIZE).into_font())
            .pos(Pos::new(HPos::Center, VPos::Center));
        root.draw(&Text::new(title.to_string(), (w as i32 / 2, 20), style))
            .map_err(draw_err)?;
    }
    draw_legend(root, points, (w as i32 / 2, 52))?;

    let times: Vec<f64> = points.iter().map(|p| p.pipeline_s).collect();
    let xa = time_axis(&times);
    let lo_pct = points.iter().map(|p| p.ci_lo).fold(f64::INFINITY, f64::min) * 100.0;
    let hi_pct = points
        .iter()
        .map(|p| p.ci_hi)
        .fold(f64::NEG_INFINITY, f64::max)
        * 100.0;
    let ya = success_axis(lo_pct, hi_pct);

    // plotters maps the coordinates; the axes are drawn here, at exactly the ticks chosen
    // above (its mesh picks its own key points).
    let chart = ChartBuilder::on(root)
        .margin_top(76)
        .margin_right(24)
        .margin_left(12)
        .margin_bottom(8)
        .x_label_area_size(52)
        .y_label_area_size(64)
        .build_cartesian_2d(xa.lo..xa.hi, ya.lo..ya.hi)
        .map_err(draw_err)?;
    let (xpix, ypix) = chart.plotting_area().get_pixel_range();
    let (left, right, top, bottom) = (xpix.start, xpix.end - 1, ypix.start, ypix.end - 1);
    draw_axes(root, &chart, &xa, &ya, (left, right, top, bottom))?;
    let area = Rect {
        x0: f64::from(left) + 2.0,
        y0: f64::from(top) + 2.0,
        x1: f64::from(right) - 2.0,
        y1: f64::from(bottom) - 2.0,
    };
    let px = |t: f64, s: f64| chart.backend_coord(&(xa.to_plot(t), 100.0 * s));
    let centres: Vec<(i32, i32)> = points.iter().map(|p| px(p.pipeline_s, p.success)).collect();

    // Error bars.
    let mut soft = Vec::new();
    for (p, &(x, _)) in points.iter().zip(&centres) {
        let (_, ylo) = px(p.pipeline_s, p.ci_lo);
        let (_, yhi) = px(p.pipeline_s, p.ci_hi);
        let style = kind_color(p.kind).mix(0.65).stroke_width(1);
        root.draw(&PathElement::new(vec![(x, ylo), (x, yhi)], style))
            .map_err(draw_err)?;
        for y in [ylo, yhi] {
            root.draw(&PathElement::new(vec![(x - 4, y), (x + 4, y)], style))
                .map_err(draw_err)?;
        }
        soft.push(Rect {
            x0: f64::from(x) - 1.5,
            y0: f64::from(yhi) - 1.0,
            x1: f64::from(x) + 1.5,
            y1: f64::from(ylo) + 1.0,
        });
        for y in [ylo, yhi] {
            soft.push(Rect::around(f64::from(x), f64::from(y), 4.5).with_height(3.0));
        }
    }

    // The frontier.
    let frontier: Vec<(i32, i32)> = pareto_frontier(points)
        .into_iter()
        .map(|i| centres[i])
        .collect();
    if frontier.len() > 1 {
        root.draw(&DashedPathElement::new(
            frontier.clone(),
            DASH.0,
            DASH.1,
            FRONTIER_COLOR.stroke_width(2),
        ))
        .map_err(draw_err)?;
        for seg in frontier.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let len = f64::from(b.0 - a.0).hypot(f64::from(b.1 - a.1));
            let n = (len / 4.0).ceil().max(1.0) as usize;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let x = f64::from(a.0) + t * f64::from(b.0 - a.0);
                let y = f64::from(a.1) + t * f64::from(b.1 - a.1);
                soft.push(Rect::around(x, y, 1.5));
            }
        }
    }

    // Labels (placed before the markers are drawn, drawn after them).
    let label_style =
        TextStyle::from((FAMILY, LABEL_SIZE).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    let mut sizes = Vec::with_capacity(points.len());
    for p in points {
        let (tw, _) = root
            .estimate_text_size(&p.label, &label_style)
            .map_err(draw_err)?;
        sizes.push((f64::from(tw) + 4.0, (LABEL_SIZE * 1.1).ceil()));
    }
    let anchors: Vec<(f64, f64)> = centres
        .iter()
        .map(|&(x, y)| (f64::from(x), f64::from(y)))
        .collect();
    let labels = place_labels(&anchors, &sizes, &soft, area);

    for (l, &c) in labels.iter().zip(&anchors) {
        if l.leader {
            let ((sx, sy), (lx, ly)) = leader_ends(&l.rect, c);
            root.draw(&PathElement::new(
                vec![
                    (sx.round() as i32, sy.round() as i32),
                    (lx.round() as i32, ly.round() as i32),
                ],
                LEADER_COLOR.stroke_width(1),
            ))
            .map_err(draw_err)?;
        }
    }
    for (p, &c) in points.iter().zip(&centres) {
        draw_marker(root, p.kind, c)?;
    }
    for (p, l) in points.iter().zip(&labels) {
        let r = l.rect;
        root.draw(&Rectangle::new(
            [
                (r.x0.round() as i32, r.y0.round() as i32),
                (r.x1.round() as i32, r.y1.round() as i32),
            ],
            WHITE.mix(0.75).filled(),
        ))
        .map_err(draw_err)?;
        let pos = (
            (r.x0 + 2.0).round() as i32,
            ((r.y0 + r.y1) / 2.0).round() as i32,
        );
        root.draw(&Text::new(p.label.clone(), pos, label_style.clone()))
            .map_err(draw_err)?;
    }

    Ok(Layout {
        markers: anchors
            .iter()
            .map(|&(x, y)| Rect::around(x, y, MARKER_R))
            .collect(),
        labels,
        area,
        log_x: xa.log,
        x_ticks: xa.ticks.iter().map(|&u| xa.value(u)).collect(),
    })
}

/// Grid, axis lines, ticks, tick labels and axis titles of the chart's plotting area
/// (`left, right, top, bottom` in pixels).
fn draw_axes<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    xa: &Axis,
    ya: &Axis,
    (left, right, top, bottom): (i32, i32, i32, i32),
) -> Result<(), PlotError> {
    let line = |a: (i32, i32), b: (i32, i32), style: ShapeStyle| {
        root.draw(&PathElement::new(vec![a, b], style))
            .map_err(draw_err)
    };
    let light = BLACK.mix(0.05).stroke_width(1);
    let bold = BLACK.mix(0.14).stroke_width(1);
    let axis = BLACK.stroke_width(1);
    let xpx = |u: f64| chart.backend_coord(&(u, ya.lo)).0;
    let ypx = |v: f64| chart.backend_coord(&(xa.lo, v)).1;
    for &u in &xa.minor {
        line((xpx(u), top), (xpx(u), bottom), light)?;
    }
    for &v in &ya.minor {
        line((left, ypx(v)), (right, ypx(v)), light)?;
    }
    for &u in &xa.ticks {
        line((xpx(u), top), (xpx(u), bottom), bold)?;
    }
    for &v in &ya.ticks {
        line((left, ypx(v)), (right, ypx(v)), bold)?;
    }
    line((left, top), (left, bottom), axis)?;
    line((left, bottom), (right, bottom), axis)?;
    let tick = TextStyle::from((FAMILY, TICK_SIZE).into_font());
    for &u in &xa.ticks {
        let x = xpx(u);
        line((x, bottom), (x, bottom + 5), axis)?;
        root.draw(&Text::new(
            format_tick(xa.value(u)),
            (x, bottom + 9),
            tick.pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(draw_err)?;
    }
    for &v in &ya.ticks {
        let y = ypx(v);
        line((left - 5, y), (left, y), axis)?;
        root.draw(&Text::new(
            format_tick(ya.value(v)),
            (left - 9, y),
            tick.pos(Pos::new(HPos::Right, VPos::Center)),
        ))
        .map_err(draw_err)?;
    }
    let desc = TextStyle::from((FAMILY, DESC_SIZE).into_font());
    let x_desc = if xa.log {
        "pipeline time (s, log scale)"
    } else {
        "pipeline time (s)"
    };
    root.draw(&Text::new(
        x_desc,
        ((left + right) / 2, bottom + 32),
        desc.pos(Pos::new(HPos::Center, VPos::Top)),
    ))
    .map_err(draw_err)?;
    root.draw(&Text::new(
        "success rate (%)",
        (left - 50, (top + bottom) / 2),
        desc.pos(Pos::new(HPos::Center, VPos::Center))
            .transform(FontTransform::Rotate270),
    ))
    .map_err(draw_err)?;
    Ok(())
}

/// The legend: one row centred at `(cx, cy)`, an entry per kind present, the frontier and
/// the interval.
fn draw_legend<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[ParetoPoint],
    (cx, cy): (i32, i32),
) -> Result<(), PlotError> {
    #[derive(Clone, Copy)]
    enum Sym {
        Kind(PointKind),
        Frontier,
        Interval,
    }
    let mut entries = Vec::new();
    if points.iter().any(|p| p.kind == PointKind::Baseline) {
        entries.push((Sym::Kind(PointKind::Baseline), "baseline"));
    }
    if points.iter().any(|p| p.kind == PointKind::Pace) {
        entries.push((Sym::Kind(PointKind::Pace), "PACE"));
    }
    entries.push((Sym::Frontier, "empirical Pareto frontier"));
    entries.push((Sym::Interval, "95% Wilson interval"));
    let style =
        TextStyle::from((FAMILY, LEGEND_SIZE).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    const SYM_W: i32 = 28;
    const SPACING: i32 = 26;
    let mut widths = Vec::new();
    for (_, text) in &entries {
        let (tw, _) = root.estimate_text_size(text, &style).map_err(draw_err)?;
        widths.push(SYM_W + 6 + tw as i32);
    }
    let total: i32 = widths.iter().sum::<i32>() + SPACING * (widths.len() as i32 - 1);
    let mut x = cx - total / 2;
    for ((sym, text), w) in entries.iter().zip(&widths) {
        let mid = x + SYM_W / 2;
        match *sym {
            Sym::Kind(k) => draw_marker(root, k, (mid, cy))?,
            Sym::Frontier => root
                .draw(&DashedPathElement::new(
                    vec![(x, cy), (x + SYM_W, cy)],
                    DASH.0,
                    DASH.1,
                    FRONTIER_COLOR.stroke_width(2),
                ))
                .map_err(draw_err)?,
            Sym::Interval => {
                let s = BLACK.mix(0.65).stroke_width(1);
                root.draw(&PathElement::new(vec![(mid, cy - 8), (mid, cy + 8)], s))
                    .map_err(draw_err)?;
                for y in [cy - 8, cy + 8] {
                    root.draw(&PathElement::new(vec![(mid - 4, y), (mid + 4, y)], s))
                        .map_err(draw_err)?;
                }
            }
        }
        root.draw(&Text::new(
            text.to_string(),
            (x + SYM_W + 6, cy),
            style.clone(),
        ))
        .map_err(draw_err)?;
        x += w + SPACING;
    }
    Ok(())
}

fn svg_with_layout(points: &[ParetoPoint], title: &str) -> Result<(String, Layout), PlotError> {
    let mut out = String::new();
    let layout = {
        let root = SVGBackend::with_string(&mut out, (WIDTH, HEIGHT)).into_drawing_area();
        let layout = render(&root, points, title)?;
        root.present().map_err(draw_err)?;
        layout
    };
    Ok((out, layout))
}

/// The plot as an SVG document ([`WIDTH`] x [`HEIGHT`]).
///
/// Errors: [`PlotError::Empty`] for no points, [`PlotError::InvalidPoint`] for a point
/// with a non-finite value, a negative time, a success outside 0..=1 or an interval that
/// does not hold it.
pub fn pareto_svg(points: &[ParetoPoint], title: &str) -> Result<String, PlotError> {
    svg_with_layout(points, title).map(|(s, _)| s)
}

/// The plot as a PNG file's bytes (RGB, [`WIDTH`] x [`HEIGHT`]); errors as
/// [`pareto_svg`].
pub fn pareto_png(points: &[ParetoPoint], title: &str) -> Result<Vec<u8>, PlotError> {
    let mut rgb = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        render(&root, points, title)?;
        root.present().map_err(draw_err)?;
    }
    encode_png(&rgb, WIDTH, HEIGHT)
}

pub(crate) fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, PlotError> {
    let png_err = |e: png::EncodingError| PlotError::Png(e.to_string());
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    Ok(out)
}

/// Writes the plot as SVG to `svg` and as PNG to `png` (both are made before either is
/// written, so an invalid input writes nothing).
pub fn write_pareto(
    points: &[ParetoPoint],
    title: &str,
    svg: &Path,
    png: &Path,
) -> Result<(), PlotError> {
    let s = pareto_svg(points, title)?;
    let p = pareto_png(points, title)?;
    let write = |path: &Path, bytes: &[u8]| {
        std::fs::write(path, bytes).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    write(svg, s.as_bytes())?;
    write(png, &p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(label: &str, kind: PointKind, success: f64, t: f64) -> ParetoPoint {
        ParetoPoint::new(
            label,
            kind,
            success,
            (success - 0.08).max(0.0),
            (success + 0.08).min(1.0),
            t,
        )
    }

    /// A paper-like set: 9 methods x budgets, several sharing a success rate, times from
    /// 30 s to 1450 s.
    fn paper_points() -> Vec<ParetoPoint> {
        use PointKind::{Baseline as B, Pace as P};
        vec![
            pt("serial ReAct", B, 0.62, 1450.0),
            pt("serial CoT", B, 0.58, 1210.0),
            pt("no-think", B, 0.20, 30.0),
            pt("fixed budget 256", B, 0.40, 260.0),
            pt("fixed budget 1024", B, 0.58, 640.0),
            pt("PACE", P, 0.60, 310.0),
            pt("PACE b=128", P, 0.40, 95.0),
            pt("PACE b=512", P, 0.58, 180.0),
            pt("PACE no-spec", P, 0.58, 420.0),
        ]
    }

    #[test]
    fn frontier_of_hand_cases() {
        use PointKind::Baseline as B;
        assert!(pareto_frontier(&[]).is_empty());
        // A chain: every point is faster but worse than the next.
        let chain = [
            pt("a", B, 0.9, 100.0),
            pt("b", B, 0.5, 10.0),
            pt("c", B, 0.7, 50.0),
        ];
        assert_eq!(pareto_frontier(&chain), [1, 2, 0]);
        // Dominated: slower and worse; same success but slower; same time but worse.
        let dom = [
            pt("fast", B, 0.6, 10.0),
            pt("slow-worse", B, 0.5, 20.0),
            pt("slow-same", B, 0.6, 30.0),
            pt("same-time-worse", B, 0.4, 10.0),
            pt("best", B, 0.8, 40.0),
        ];
        assert_eq!(pareto_frontier(&dom), [0, 4]);
        // Exact duplicates are both on it, in input order.
        let dup = [
            pt("x", B, 0.6, 10.0),
            pt("y", B, 0.6, 10.0),
            pt("z", B, 0.3, 50.0),
        ];
        assert_eq!(pareto_frontier(&dup), [0, 1]);
        // Same time, different success: the better one only; ties by time sort higher
        // success first.
        let same_t = [pt("lo", B, 0.3, 10.0), pt("hi", B, 0.7, 10.0)];
        assert_eq!(pareto_frontier(&same_t), [1]);
        // NaN never on the frontier, never dominating.
        let nan = [pt("nan", B, f64::NAN, 1.0), pt("ok", B, 0.1, 99.0)];
        assert_eq!(pareto_frontier(&nan), [1]);
        let nan_t = [pt("nan", B, 1.0, f64::NAN), pt("ok", B, 0.1, 99.0)];
        assert_eq!(pareto_frontier(&nan_t), [1]);
        // The paper set.
        let paper = paper_points();
        let f = pareto_frontier(&paper);
        let labels: Vec<&str> = f.iter().map(|&i| paper[i].label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "no-think",
                "PACE b=128",
                "PACE b=512",
                "PACE",
                "serial ReAct"
            ]
        );
    }

    #[test]
    fn ticks_are_nice() {
        assert_eq!(nice_ticks(0.0, 10.0, 5), [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(nice_ticks(0.3, 0.9, 4), [0.4, 0.6000000000000001, 0.8]);
        assert_eq!(nice_ticks(5.0, 5.0, 5), [5.0]);
        assert!(nice_ticks(f64::NAN, 1.0, 5).is_empty());
        assert!(nice_ticks(2.0, 1.0, 5).is_empty());
        assert_eq!(nice_step(0.0), 1.0);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(0.11), 0.2);
        assert_eq!(format_tick(0.6000000000000001), "0.6");
        assert_eq!(format_tick(1000.0), "1000");
        assert_eq!(format_tick(-0.0), "0");
        // Log axis over 30..1450 s: 1-2-5 ticks.
        let a = time_axis(&[30.0, 1450.0]);
        assert!(a.log);
        let t: Vec<String> = a.ticks.iter().map(|&u| format_tick(a.value(u))).collect();
        assert_eq!(t, ["50", "100", "200", "500", "1000"]);
        // Linear under 10x; a single value gets a padded range.
        assert!(!time_axis(&[100.0, 900.0]).log);
        let one = time_axis(&[0.0]);
        assert!(one.hi > one.lo && !one.ticks.is_empty());
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        use PointKind::Pace as P;
        assert!(matches!(pareto_svg(&[], "t"), Err(PlotError::Empty)));
        assert!(matches!(pareto_png(&[], "t"), Err(PlotError::Empty)));
        let cases = [
            pt("nan", P, f64::NAN, 1.0),
            pt("inf", P, 0.5, f64::INFINITY),
            pt("neg", P, 0.5, -1.0),
            ParetoPoint::new("out", P, 1.5, 1.0, 1.6, 10.0),
            ParetoPoint::new("ci", P, 0.5, 0.6, 0.7, 10.0),
        ];
        for c in cases {
            let label = c.label.clone();
            match pareto_svg(&[pt("fine", P, 0.5, 3.0), c], "t") {
                Err(PlotError::InvalidPoint {
                    index: 1, label: l, ..
                }) => assert_eq!(l, label),
                other => panic!("{label}: {other:?}"),
            }
        }
        // Zero ranges: one point, identical points, time zero, success 0 and 1.
        for pts in [
            vec![pt("one", P, 0.5, 100.0)],
            vec![pt("a", P, 0.5, 100.0), pt("b", P, 0.5, 100.0)],
            vec![ParetoPoint::new("zero", P, 0.0, 0.0, 0.0, 0.0)],
            vec![
                ParetoPoint::new("all", P, 1.0, 1.0, 1.0, 5.0),
                pt("z", P, 0.0, 5.0),
            ],
        ] {
            let (svg, layout) = svg_with_layout(&pts, "").unwrap();
            assert!(svg.contains("</svg>"));
            assert!(layout.area.x1 > layout.area.x0);
            assert!(!layout.x_ticks.is_empty());
        }
        let e = PlotError::InvalidPoint {
            index: 2,
            label: "x".into(),
            problem: "success is NaN".into(),
        };
        assert_eq!(e.to_string(), "point 2 (\"x\"): success is NaN");
    }

    /// The SVG has every label, a dashed frontier, open circles for baselines and
    /// triangles for PACE; labels overlap no other label and no marker.
    #[test]
    fn svg_has_labels_frontier_and_markers() {
        let mut pts = paper_points();
        pts.push(pt("a <b> & \"c\"", PointKind::Baseline, 0.3, 70.0));
        let (svg, layout) = svg_with_layout(&pts, "Pareto").unwrap();
        assert!(layout.log_x);
        assert!(svg.contains("pipeline time (s, log scale)"));
        assert!(svg.contains("success rate (%)"));
        for p in &pts {
            let escaped = p
                .label
                .replace('&', "&amp;")
                .replace('<', "&lt;")
                .replace('>', "&gt;")
                .replace('"', "&quot;");
            assert!(
                svg.contains(&format!(">\n{escaped}\n<")) || svg.contains(&escaped),
                "{}",
                p.label
            );
        }
        for legend in [
            "baseline",
            "PACE",
            "empirical Pareto frontier",
            "95% Wilson interval",
        ] {
            assert!(svg.contains(legend), "{legend}");
        }
        // Dashes: many short polylines in the frontier colour.
        let hex = |c: RGBColor| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
        let front = format!("stroke=\"{}\"", hex(FRONTIER_COLOR));
        let dashes = svg
            .lines()
            .filter(|l| l.starts_with("<polyline") && l.contains(&front))
            .count();
        assert!(dashes > 10, "{dashes} dashes");
        // Open circles (no fill) for every baseline, filled triangles for every PACE point.
        let circles = svg
            .lines()
            .filter(|l| {
                l.starts_with("<circle")
                    && l.contains("fill=\"none\"")
                    && l.contains(&format!("stroke=\"{}\"", hex(BASELINE_COLOR)))
            })
            .count();
        let triangles = svg
            .lines()
            .filter(|l| {
                l.starts_with("<polygon")
                    && l.contains(&format!("fill=\"{}\"", hex(PACE_COLOR)))
                    && l.split("points=\"")
                        .nth(1)
                        .map(|s| s.split_whitespace().count())
                        == Some(3 + 1)
            })
            .count();
        let n_base = pts.iter().filter(|p| p.kind == PointKind::Baseline).count();
        let n_pace = pts.len() - n_base;
        // One more of each in the legend.
        assert_eq!(circles, n_base + 1, "{svg}");
        assert_eq!(triangles, n_pace + 1);
        assert_no_overlap(&layout);
    }

    fn assert_no_overlap(layout: &Layout) {
        for (i, a) in layout.labels.iter().enumerate() {
            assert!(a.rect.inside(&layout.area), "label {i} outside: {a:?}");
            for (j, b) in layout.labels.iter().enumerate().skip(i + 1) {
                assert_eq!(a.rect.overlap(&b.rect), 0.0, "labels {i} and {j}");
            }
            for (j, m) in layout.markers.iter().enumerate() {
                assert_eq!(a.rect.overlap(m), 0.0, "label {i} and marker {j}");
            }
        }
    }

    /// 27 points: 9 methods x 3 budgets, many sharing a success rate.
    fn crowded_points() -> Vec<ParetoPoint> {
        let mut pts = Vec::new();
        for m in 0..9 {
            for b in 0..3 {
                let kind = if m < 4 {
                    PointKind::Baseline
                } else {
                    PointKind::Pace
                };
                let t = 30.0 * 1.16f64.powi(m * 3 + b) + 8.0 * f64::from(m);
                let s =
                    [0.4, 0.5, 0.5, 0.6, 0.6, 0.6, 0.7, 0.5, 0.6][m as usize] + 0.05 * f64::from(b);
                pts.push(pt(&format!("method{m} b={}", 128 << b), kind, s, t));
            }
        }
        pts
    }

    /// 27 points still get non-overlapping labels.
    #[test]
    fn crowded_labels_do_not_overlap() {
        let pts = crowded_points();
        let (_, layout) = svg_with_layout(&pts, "27 points").unwrap();
        assert_no_overlap(&layout);
        assert!(pareto_frontier(&pts).len() >= 2);
    }

    #[test]
    fn png_is_written_and_not_blank() {
        let dir = std::env::temp_dir().join(format!("pace-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (svg, png) = (dir.join("p.svg"), dir.join("p.png"));
        write_pareto(&paper_points(), "Pareto", &svg, &png).unwrap();
        assert!(
            std::fs::read_to_string(&svg)
                .unwrap()
                .contains("PACE b=512")
        );
        let bytes = std::fs::read(&png).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (WIDTH, HEIGHT));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let px = &buf[..info.buffer_size()];
        let white = px.chunks(3).filter(|c| c == &[255, 255, 255]).count();
        let total = px.len() / 3;
        // Mostly white background, but a good share of ink (axes, grid, text, markers).
        assert!(
            white < total * 99 / 100 && white > total / 2,
            "{white}/{total}"
        );
        // Text is drawn: the title band (rows 8..34 around the centre) has dark pixels.
        let dark_in = |y0: usize, y1: usize, x0: usize, x1: usize| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (y, x)))
                .filter(|&(y, x)| {
                    let i = (y * WIDTH as usize + x) * 3;
                    px[i] < 100 && px[i + 1] < 100 && px[i + 2] < 100
                })
                .count()
        };
        assert!(dark_in(8, 34, 380, 580) > 50, "no title text");
        // Both marker colours appear.
        let has = |c: RGBColor| px.chunks(3).any(|p| p == [c.0, c.1, c.2]);
        assert!(has(PACE_COLOR) && has(BASELINE_COLOR));
        // A write into a missing folder is an Io error naming the file.
        let bad = dir.join("missing").join("p.svg");
        match write_pareto(&paper_points(), "x", &bad, &png) {
            Err(PlotError::Io { path, .. }) => assert_eq!(path, bad),
            other => panic!("{other:?}"),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Writes sample plots into `$PACE_PLOT_SAMPLES` when it is set (for looking at them).
    #[test]
    fn samples() {
        let Some(dir) = std::env::var_os("PACE_PLOT_SAMPLES") else {
            return;
        };
        let dir = std::path::PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        let pts = paper_points();
        write_pareto(
            &pts,
            "Robotouille: success vs pipeline time",
            &dir.join("pareto.svg"),
            &dir.join("pareto.png"),
        )
        .unwrap();
        let lin: Vec<ParetoPoint> = pts
            .iter()
            .filter(|p| p.pipeline_s > 90.0 && p.pipeline_s < 700.0)
            .cloned()
            .collect();
        write_pareto(
            &lin,
            "linear axis",
            &dir.join("pareto-linear.svg"),
            &dir.join("pareto-linear.png"),
        )
        .unwrap();
        let many = crowded_points();
        write_pareto(
            &many,
            "27 points",
            &dir.join("pareto-27.svg"),
            &dir.join("pareto-27.png"),
        )
        .unwrap();
    }
}
