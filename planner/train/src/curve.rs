//! The learning curve: one CSV row per PPO iteration, and a PNG plot of it.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One iteration of training. Times are cumulative seconds since the run began
/// (across resumes); mean return (unscaled rewards) and success rate are over the
/// last `stats_window` finished episodes (NaN before the first); `episodes` counts
/// the episodes that ended in this iteration.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CurveRow {
    pub iteration: u64,
    pub env_steps: u64,
    pub wall_s: f64,
    pub mean_return: f64,
    pub success_rate: f64,
    pub episodes: u64,
    /// Time inside `VecEnv::step`.
    pub physics_s: f64,
    /// Time in policy inference during rollouts.
    pub inference_s: f64,
    /// Time in the PPO update (normalisation, value targets, GAE, SGD epochs).
    pub update_s: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_frac: f64,
    pub grad_norm: f64,
}

/// The CSV header: [`CurveRow`]'s field names, in order.
pub const CSV_HEADER: &str = "iteration,env_steps,wall_s,mean_return,success_rate,episodes,physics_s,inference_s,update_s,policy_loss,value_loss,entropy,approx_kl,clip_frac,grad_norm";

/// Reads a curve CSV written by [`write_csv`] / [`append_csv`].
pub fn read_csv(path: &Path) -> Result<Vec<CurveRow>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading learning curve {}", path.display()))?;
    let header = r.headers().with_context(|| format!("reading {}", path.display()))?;
    if header.iter().collect::<Vec<_>>().join(",") != CSV_HEADER {
        bail!("{}: missing or unexpected CSV header", path.display());
    }
    r.deserialize()
        .enumerate()
        .map(|(i, row)| row.with_context(|| format!("{} line {}", path.display(), i + 2)))
        .collect()
}

/// Writes the header and `rows`, replacing the file (the header also without rows,
/// so that [`append_csv`] can add to it).
pub fn write_csv(path: &Path, rows: &[CurveRow]) -> Result<()> {
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_path(path)
        .with_context(|| format!("writing learning curve {}", path.display()))?;
    w.write_record(CSV_HEADER.split(','))?;
    for r in rows {
        w.serialize(r)?;
    }
    w.flush().with_context(|| format!("writing learning curve {}", path.display()))
}

/// Appends one row.
pub fn append_csv(path: &Path, row: &CurveRow) -> Result<()> {
    let f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("opening learning curve {}", path.display()))?;
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(f);
    w.serialize(row)?;
    w.flush().with_context(|| format!("appending to {}", path.display()))
}

/// Plots mean return and success rate against env steps into a PNG.
pub fn plot_png(rows: &[CurveRow], path: &Path) -> Result<()> {
    use plotters::prelude::*;
    let pts = |f: fn(&CurveRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.env_steps as f64, f(r))).filter(|p| p.1.is_finite()).collect()
    };
    let returns = pts(|r| r.mean_return);
    let success = pts(|r| 100.0 * r.success_rate);
    let x_max = rows.iter().map(|r| r.env_steps as f64).fold(1.0, f64::max);
    let (lo, hi) =
        returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let pad = ((hi - lo) * 0.05).max(1e-6);

    let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically(350);
        let mut c = ChartBuilder::on(&top)
            .caption("PPO learning curve: mean episode return", ("sans-serif", 20))
            .margin(10)
            .margin_right(30)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))?;
        c.configure_mesh()
            .x_desc("env steps")
            .y_desc("mean return")
            .x_label_formatter(&steps_label)
            .draw()?;
        c.draw_series(LineSeries::new(returns.iter().copied(), &BLUE))?;
        let mut c = ChartBuilder::on(&bottom)
            .caption("success rate", ("sans-serif", 20))
            .margin(10)
            .margin_right(30)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, 0.0..100.0)?;
        c.configure_mesh().x_desc("env steps").y_desc("success %").x_label_formatter(&steps_label).draw()?;
        c.draw_series(LineSeries::new(success.iter().copied(), &RED))?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("plotting {}: {e}", path.display()))
}

/// Axis label for a step count: 250k, 1.5M.
fn steps_label(v: &f64) -> String {
    if v.abs() >= 1e6 {
        format!("{}M", (v / 1e5).round() / 10.0)
    } else if v.abs() >= 1e3 {
        format!("{}k", (v / 1e2).round() / 10.0)
    } else {
        format!("{v:.0}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_including_nan() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        let a = CurveRow {
            iteration: 1,
            env_steps: 640,
            wall_s: 1.5,
            mean_return: -3.25,
            success_rate: 0.5,
            episodes: 4,
            ..Default::default()
        };
        let b =
            CurveRow { iteration: 2, env_steps: 1280, mean_return: f64::NAN, success_rate: f64::NAN, ..a };
        write_csv(&p, &[]).unwrap();
        append_csv(&p, &a).unwrap();
        assert_eq!(read_csv(&p).unwrap(), [a]);
        write_csv(&p, &[a]).unwrap();
        append_csv(&p, &b).unwrap();
        let rows = read_csv(&p).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0], a);
        assert!(rows[1].mean_return.is_nan() && rows[1].env_steps == 1280);
        std::fs::write(&p, "x,y\n1,2\n").unwrap();
        assert!(read_csv(&p).unwrap_err().to_string().contains("unexpected CSV header"));
    }
}
