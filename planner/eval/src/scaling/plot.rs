//! `scaling.png`: plan-step latency and physics throughput against D, one line per layout.

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::ScalingRow;

/// The line a row belongs to: backend, W and threads, N.
fn series_key(r: &ScalingRow) -> String {
    match r.backend.as_str() {
        "in-process" => format!("in-process {}t N={}", r.threads, r.n_samples),
        b => format!("{b} W={} N={}", r.workers_per_domain, r.n_samples),
    }
}

pub(super) fn plot(rows: &[ScalingRow], path: &Path) -> Result<()> {
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(500);
    let dmax = rows.iter().map(|r| r.domains).max().unwrap_or(1) as f64;
    let tmax = rows.iter().map(|r| r.plan_ms_median).fold(1.0, f64::max) * 1.15;
    let smax = rows.iter().map(|r| r.steps_per_s).fold(1.0, f64::max) * 1.15;
    let mut series: Vec<(String, Vec<&ScalingRow>)> = Vec::new();
    for r in rows {
        let key = series_key(r);
        match series.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => series.push((key, vec![r])),
        }
    }
    for (area, title, ymax, ylabel, pick) in [
        (
            &left,
            "plan-step latency vs D",
            tmax,
            "plan step (ms, median)",
            (|r: &ScalingRow| r.plan_ms_median) as fn(&ScalingRow) -> f64,
        ),
        (&right, "rollout throughput vs D", smax, "physics steps / s", |r: &ScalingRow| r.steps_per_s),
    ] {
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5..dmax + 0.5, 0.0..ymax)?;
        chart.configure_mesh().x_desc("domains D").y_desc(ylabel).draw()?;
        for (i, (key, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|r| (r.domains as f64, pick(r))),
                    color.stroke_width(2),
                ))?
                .label(key.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
            chart.draw_series(
                pts.iter().map(|r| Circle::new((r.domains as f64, pick(r)), 3, color.filled())),
            )?;
        }
        chart
            .configure_series_labels()
            .label_font(crate::plots::legend_font())
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
