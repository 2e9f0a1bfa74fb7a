//! `scaling.png`: plan-step latency and physics throughput against D at one N (96, Table
//! I's, when measured, else the largest), one line per layout.

use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;

use super::ScalingRow;

/// The line a row belongs to: backend, and W or threads.
fn series_key(r: &ScalingRow) -> String {
    match r.backend.as_str() {
        "in-process" => format!("in-process, {} thread(s)", r.threads),
        b => format!("{b}, W = {}", r.workers_per_domain),
    }
}

/// Draws the figure of `all`'s rows into `path` (also `pgcem scaling-model --plot`).
pub fn plot(all: &[ScalingRow], path: &Path) -> Result<()> {
    let n = if all.iter().any(|r| r.n_samples == 96) {
        96
    } else {
        all.iter().map(|r| r.n_samples).max().unwrap_or(0)
    };
    let rows: Vec<&ScalingRow> = all.iter().filter(|r| r.n_samples == n).collect();
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(500);
    let dmax = rows.iter().map(|r| r.domains).max().unwrap_or(1) as f64;
    let tmax = rows.iter().map(|r| r.plan_ms_median).fold(1.0, f64::max) * 1.15;
    let smax = rows.iter().map(|r| r.steps_per_s).fold(1.0, f64::max) * 1.15;
    let mut series: Vec<(String, Vec<&ScalingRow>)> = Vec::new();
    for &r in &rows {
        let key = series_key(r);
        match series.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => series.push((key, vec![r])),
        }
    }
    for (area, title, ymax, ylabel, pick, legend_at) in [
        (
            &left,
            &format!("plan-step latency vs D (N = {n})"),
            tmax,
            "plan step (ms, median)",
            (|r: &ScalingRow| r.plan_ms_median) as fn(&ScalingRow) -> f64,
            SeriesLabelPosition::UpperLeft,
        ),
        (
            &right,
            &format!("rollout throughput vs D (N = {n})"),
            smax,
            "physics steps / s",
            |r: &ScalingRow| r.steps_per_s,
            SeriesLabelPosition::LowerRight,
        ),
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
            .position(legend_at)
            .label_font(crate::plots::legend_font())
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
