//! The soak's latency plot: the pooled wake-up latency of the execution thread beside
//! cyclictest's, both re-binned into the same log-spaced bins, counts on a log scale,
//! each side's p99 as a dashed line. Drawn with the embedded font and PNG encoder of
//! [`crate::eval::plot`].

use std::path::Path;

use pace_drivers::histogram::LatencyHistogram;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use crate::eval::plot::{
    BASELINE_COLOR, FAMILY, PACE_COLOR, PlotError, draw_err, encode_png, ensure_font,
};

const WIDTH: u32 = 1000;
const HEIGHT: u32 = 620;
/// Bins per decade of latency.
const BINS_PER_DECADE: f64 = 20.0;
/// The lowest bin edge, microseconds.
const LO_US: f64 = 1.0;

/// Counts of `h` in log-spaced bins from [`LO_US`]: bin k covers
/// [LO * 10^(k/B), LO * 10^((k+1)/B)) microseconds; a bucket is placed by its midpoint
/// (the overflow bucket at the exact maximum).
pub fn log_bins(h: &LatencyHistogram, bins: usize) -> Vec<u64> {
    let mut out = vec![0u64; bins];
    if bins == 0 {
        return out;
    }
    for (i, c) in h.nonzero_buckets() {
        let Some((lo, hi)) = LatencyHistogram::bucket_bounds(i) else {
            continue;
        };
        let mid_us = if hi.0 == u64::MAX {
            h.max().as_micros_f64()
        } else {
            (lo.0 as f64 + hi.0 as f64) / 2e3
        };
        let k = ((mid_us.max(LO_US) / LO_US).log10() * BINS_PER_DECADE).floor();
        out[(k.max(0.0) as usize).min(bins - 1)] += c;
    }
    out
}

fn edge(k: usize) -> f64 {
    LO_US * 10f64.powf(k as f64 / BINS_PER_DECADE)
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    pace: &LatencyHistogram,
    peer: &LatencyHistogram,
    title: &str,
) -> Result<(), PlotError> {
    ensure_font()?;
    root.fill(&WHITE).map_err(draw_err)?;
    let max_us = pace
        .max()
        .as_micros_f64()
        .max(peer.max().as_micros_f64())
        .max(10.0);
    let bins = ((max_us / LO_US).log10() * BINS_PER_DECADE).ceil() as usize + 1;
    let series = [
        ("pace execution thread", pace, PACE_COLOR),
        ("cyclictest", peer, BASELINE_COLOR),
    ];
    let counts: Vec<Vec<u64>> = series.iter().map(|(_, h, _)| log_bins(h, bins)).collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f64;
    // Empty bins sit below 1 (drawn on the floor of the log axis).
    let floor = 0.5;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (LO_US..edge(bins)).log_scale(),
            (floor..top * 2.0).log_scale(),
        )
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("wake-up latency (µs, log)")
        .y_desc("samples per bin (log)")
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .x_label_formatter(&|v| crate::eval::plot::format_tick(*v))
        .y_label_formatter(&|v| crate::eval::plot::format_tick(*v))
        .draw()
        .map_err(draw_err)?;
    for ((name, h, color), c) in series.iter().zip(&counts) {
        // A step outline: each bin's count across its width.
        let mut pts = Vec::with_capacity(2 * bins);
        for (k, &n) in c.iter().enumerate() {
            let y = if n == 0 { floor } else { n as f64 };
            pts.push((edge(k), y));
            pts.push((edge(k + 1), y));
        }
        let style = color.stroke_width(2);
        chart
            .draw_series(std::iter::once(PathElement::new(pts, style)))
            .map_err(draw_err)?
            .label(format!("{name} (n = {})", h.count()))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        if h.count() > 0 {
            let p99 = h.percentile(0.99).as_micros_f64().max(LO_US);
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    [(p99, floor), (p99, top * 2.0)],
                    6,
                    4,
                    color.stroke_width(1),
                )))
                .map_err(draw_err)?
                .label(format!(
                    "{name} p99 = {}",
                    crate::eval::plot::format_tick(p99)
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(1))
                });
        }
    }
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    Ok(())
}

/// The plot as SVG text.
pub fn latency_svg(
    pace: &LatencyHistogram,
    peer: &LatencyHistogram,
    title: &str,
) -> Result<String, PlotError> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (WIDTH, HEIGHT)).into_drawing_area();
        render(&root, pace, peer, title)?;
        root.present().map_err(draw_err)?;
    }
    Ok(out)
}

/// The plot as PNG bytes.
pub fn latency_png(
    pace: &LatencyHistogram,
    peer: &LatencyHistogram,
    title: &str,
) -> Result<Vec<u8>, PlotError> {
    let mut rgb = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        render(&root, pace, peer, title)?;
        root.present().map_err(draw_err)?;
    }
    encode_png(&rgb, WIDTH, HEIGHT)
}

/// Writes `svg` and `png` (both drawn before either is written).
pub fn write_latency(
    pace: &LatencyHistogram,
    peer: &LatencyHistogram,
    title: &str,
    svg: &Path,
    png: &Path,
) -> Result<(), PlotError> {
    let s = latency_svg(pace, peer, title)?;
    let p = latency_png(pace, peer, title)?;
    for (path, bytes) in [(svg, s.as_bytes()), (png, &p[..])] {
        std::fs::write(path, bytes).map_err(|source| PlotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use pace_drivers::time::Nanos;

    #[test]
    fn bins_are_log_spaced_and_hold_every_sample() {
        let mut h = LatencyHistogram::new();
        h.record_many(Nanos::from_micros(10), 5); // bucket [10, 11) us, midpoint 10.5
        h.record(Nanos::from_millis(3));
        h.record(Nanos::from_secs(3)); // overflow bucket, at the maximum
        let b = log_bins(&h, 200);
        assert_eq!(b.iter().sum::<u64>(), 7);
        // 10.5 us: log10 = 1.02 -> bin 20.
        assert_eq!(b[20], 5);
        assert_eq!(log_bins(&h, 50)[49], 2, "past the last bin: the last bin");
        assert!(log_bins(&h, 0).is_empty());
    }

    #[test]
    fn the_plot_draws_both_sides_and_an_empty_one() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        for us in [8u64, 9, 12, 40, 700, 5_000] {
            a.record(Nanos::from_micros(us));
            b.record(Nanos::from_micros(us / 2 + 1));
        }
        let svg = latency_svg(&a, &b, "test").unwrap();
        assert!(svg.contains("cyclictest") && svg.contains("pace execution thread"));
        let png = latency_png(&a, &LatencyHistogram::new(), "test").unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
