//! An SVG Gantt chart of an episode (`pace run --gantt FILE`): one lane for thinking,
//! one for execution; think bars blue (orange when cut), exec bars green, gaps red;
//! the budget (tokens used / soft) as text above each think bar.

use crate::run::Summary;
use std::fmt::Write as _;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Renders the chart.
pub fn svg(s: &Summary) -> String {
    let end = s
        .records
        .iter()
        .map(|r| r.end_s.max(r.think_end_s))
        .fold(1.0f64, f64::max);
    let width = 1200.0;
    let left = 80.0;
    let px = (width - left - 20.0) / end;
    let x = |t: f64| left + t * px;
    let mut o = String::new();
    let _ = write!(
        o,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="200" font-family="sans-serif" font-size="10">"#
    );
    let _ = write!(
        o,
        r#"<text x="10" y="15" font-size="12">{} on {}: measured {:.1} s, analytic {:.1} s, serial {:.1} s, hiding {:.1} %</text>"#,
        esc(&s.method),
        esc(&s.instance),
        s.pipeline_measured_s,
        s.pipeline_model_s,
        s.serial_model_s,
        100.0 * s.hiding_rate
    );
    let _ = write!(
        o,
        r#"<text x="10" y="70">think</text><text x="10" y="130">exec</text>"#
    );
    let mut prev_end: Option<f64> = None;
    for r in &s.records {
        let color = if r.cut { "#f39c12" } else { "#3498db" };
        let _ = write!(
            o,
            r#"<rect x="{:.2}" y="55" width="{:.2}" height="22" fill="{color}"><title>step {} think {:.2} s, {} / {} tokens ({})</title></rect>"#,
            x(r.think_start_s),
            ((r.think_end_s - r.think_start_s) * px).max(0.5),
            r.step,
            r.think_s,
            r.tokens,
            r.soft,
            r.stop_reason
        );
        let _ = write!(
            o,
            r#"<text x="{:.2}" y="50">{}/{}</text>"#,
            x(r.think_start_s),
            r.tokens,
            r.soft
        );
        if let Some(pe) = prev_end
            && r.start_s > pe
        {
            let _ = write!(
                o,
                r##"<rect x="{:.2}" y="115" width="{:.2}" height="22" fill="#e74c3c"><title>gap {:.2} s</title></rect>"##,
                x(pe),
                (r.start_s - pe) * px,
                r.start_s - pe
            );
        }
        let _ = write!(
            o,
            r##"<rect x="{:.2}" y="115" width="{:.2}" height="22" fill="#27ae60" stroke="#fff"><title>step {}: {} ({:.2} s)</title></rect>"##,
            x(r.start_s),
            ((r.end_s - r.start_s) * px).max(0.5),
            r.step,
            esc(&r.action),
            r.exec_s
        );
        prev_end = Some(r.end_s);
    }
    let _ = write!(
        o,
        r#"<line x1="{left}" y1="150" x2="{:.2}" y2="150" stroke="black"/><text x="{left}" y="165">0 s</text><text x="{:.2}" y="165" text-anchor="end">{end:.1} s (nominal)</text></svg>"#,
        x(end),
        x(end)
    );
    o
}
