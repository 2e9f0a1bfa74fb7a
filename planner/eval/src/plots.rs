//! PNG figures of the evaluation (plotters, bitmap backend).
//!
//! Text is drawn with a system font found through fontconfig; without one,
//! every figure fails with [`PlotError::NoFont`].

use std::path::{Path, PathBuf};

use pgcem_worker::task::push::params::Workspace;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::metrics::{Band, SuccessRate};

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error(
        "cannot render text for {path}: no usable system font ({reason}); install fontconfig and a TrueType \
         font (Debian: apt-get install fontconfig fonts-dejavu-core)"
    )]
    NoFont { path: PathBuf, reason: String },
    #[error("drawing {path} failed: {reason}")]
    Draw { path: PathBuf, reason: String },
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| {
        let reason = e.to_string();
        if reason.to_lowercase().contains("font") {
            PlotError::NoFont { path: path.into(), reason }
        } else {
            PlotError::Draw { path: path.into(), reason }
        }
    }
}

/// Draws a figure into a hidden sibling of `path` and renames it into place once it
/// is whole, so `path` is either the complete figure or absent (a full disk never
/// leaves a 0-byte PNG). The partial file keeps the `.png` extension plotters
/// picks the format from.
fn write_atomically(path: &Path, draw: impl FnOnce(&Path) -> Result<(), PlotError>) -> Result<(), PlotError> {
    let name = path.file_name().map_or_else(|| "figure.png".into(), |n| n.to_string_lossy().into_owned());
    let partial = path.with_file_name(format!(".{name}.partial.png"));
    let outcome = draw(&partial).map_err(|e| e.at(path)).and_then(|()| {
        std::fs::rename(&partial, path).map_err(|e| PlotError::Draw {
            path: path.into(),
            reason: format!("cannot move it into place: {e}"),
        })
    });
    if outcome.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    outcome
}

impl PlotError {
    /// The same error, naming `path` (the figure) instead of its partial file.
    fn at(self, path: &Path) -> Self {
        match self {
            PlotError::NoFont { reason, .. } => PlotError::NoFont { path: path.into(), reason },
            PlotError::Draw { reason, .. } => PlotError::Draw { path: path.into(), reason },
        }
    }
}

/// Smallest text size of the figures (px). plotters rasterises each glyph into a box that
/// starts at its origin, so a glyph with a negative left bearing loses its left columns: in
/// DejaVu Sans below 15 px that is the whole stem of a 'j' ("joint" drew as ",oint").
pub const MIN_TEXT_PX: u32 = 15;

/// The legend's text style (see [`MIN_TEXT_PX`]).
pub fn legend_font() -> FontDesc<'static> {
    FontDesc::new(FontFamily::SansSerif, MIN_TEXT_PX as f64, FontStyle::Normal)
}

/// The series legend every figure draws: upper right, on a light box.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(legend_font())
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
}

/// Fails early, with a clear error, when no font can be loaded.
pub fn check_fonts(path: &Path) -> Result<(), PlotError> {
    FontDesc::new(FontFamily::SansSerif, 14.0, FontStyle::Normal)
        .box_size("Ag")
        .map(|_| ())
        .map_err(|e| PlotError::NoFont { path: path.into(), reason: format!("{e:?}") })
}

/// Series colours, in order (the first, blue, is the paper's PG-CEM blue in Fig. 6).
fn colour(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    COLOURS[i % COLOURS.len()]
}

/// One series of a grouped bar chart: a success rate per group (`None`: no data).
#[derive(Clone, Debug, PartialEq)]
pub struct BarSeries {
    pub label: String,
    pub values: Vec<Option<SuccessRate>>,
}

/// Grouped success-rate bars (%) with Wilson 95% whiskers (Figs. 4-6).
pub fn success_bars(
    path: &Path,
    title: &str,
    groups: &[String],
    series: &[BarSeries],
) -> Result<(), PlotError> {
    write_atomically(path, |tmp| draw_success_bars(tmp, title, groups, series))
}

fn draw_success_bars(
    path: &Path,
    title: &str,
    groups: &[String],
    series: &[BarSeries],
) -> Result<(), PlotError> {
    check_fonts(path)?;
    let e = draw_err(path);
    let width = (240 + 110 * groups.len() * series.len().max(1)).clamp(640, 1800) as u32;
    let root = BitMapBackend::new(path, (width, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    // x in integer units, UNITS per group (plotters formats key points of integer axes only).
    const UNITS: i32 = 1000;
    let n_groups = groups.len().max(1) as i32;
    let centres: Vec<i32> = (0..n_groups).map(|g| g * UNITS + UNITS / 2).collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        // Head room above 100% for the value labels and the legend.
        .build_cartesian_2d(
            (0..n_groups * UNITS).with_key_points(centres),
            0f64..(115.0 + 9.0 * series.len() as f64),
        )
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&|x| groups.get((x / UNITS) as usize).cloned().unwrap_or_default())
        .light_line_style(TRANSPARENT)
        .y_desc("Success rate [%]")
        .y_label_formatter(&|y| if *y <= 100.0 { format!("{y:.0}") } else { String::new() })
        .draw()
        .map_err(&e)?;

    let slot = (UNITS * 8 / 10) / series.len().max(1) as i32;
    for (s, ser) in series.iter().enumerate() {
        let c = colour(s);
        let left = |g: usize| g as i32 * UNITS + UNITS / 10 + s as i32 * slot;
        let bars = ser.values.iter().enumerate().filter_map(|(g, v)| v.map(|v| (g, v)));
        chart
            .draw_series(bars.clone().map(|(g, v)| {
                Rectangle::new(
                    [(left(g) + slot / 20, 0.0), (left(g) + slot - slot / 20, 100.0 * v.rate)],
                    c.filled(),
                )
            }))
            .map_err(&e)?
            .label(ser.label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.filled()));
        for (g, v) in bars {
            let mid = left(g) + slot / 2;
            let cap = slot / 6;
            let (lo, hi) = (100.0 * v.ci_low, 100.0 * v.ci_high);
            let whisker = [
                vec![(mid, lo), (mid, hi)],
                vec![(mid - cap, lo), (mid + cap, lo)],
                vec![(mid - cap, hi), (mid + cap, hi)],
            ];
            chart
                .draw_series(whisker.into_iter().map(|pts| PathElement::new(pts, BLACK.stroke_width(1))))
                .map_err(&e)?;
            // The rate, and under it the episode count it rests on.
            let style = |size| {
                ("sans-serif", size).into_font().color(&BLACK).pos(Pos::new(HPos::Center, VPos::Bottom))
            };
            let labels = [
                Text::new(format!("n={}", v.n), (mid, hi + 1.0), style(11)),
                Text::new(format!("{:.0}", 100.0 * v.rate), (mid, hi + 6.0), style(12)),
            ];
            chart.draw_series(labels).map_err(&e)?;
        }
    }
    draw_legend(&mut chart).map_err(&e)?;
    root.present().map_err(&e)
}

/// Mean error against time of one controller.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceSeries {
    pub label: String,
    /// Trace sampling interval (s).
    pub dt_s: f64,
    /// Position error (m).
    pub pos: Band,
    /// Orientation error (deg).
    pub ori: Band,
    /// The time the series first met the success test (one episode), marked with a
    /// vertical line; `None`: not marked (never succeeded, or a mean over episodes).
    pub first_success_s: Option<f64>,
}

/// The success tolerances the error plots draw (a task's [`Tolerance`]).
pub use pgcem_worker::task::pose::Tolerance as Tolerances;

/// Two panels: mean position error and mean orientation error against time,
/// each with a one-standard-deviation band per series (Fig. 2), the success
/// tolerances as dashed lines and each series' first success as a dotted vertical line.
pub fn error_traces(
    path: &Path,
    title: &str,
    series: &[TraceSeries],
    tolerances: &Tolerances,
) -> Result<(), PlotError> {
    write_atomically(path, |tmp| draw_error_traces(tmp, title, series, tolerances))
}

fn draw_error_traces(
    path: &Path,
    title: &str,
    series: &[TraceSeries],
    tolerances: &Tolerances,
) -> Result<(), PlotError> {
    check_fonts(path)?;
    let e = draw_err(path);
    let root = BitMapBackend::new(path, (1280, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(&e)?;
    let panels = root.split_evenly((1, 2));
    type BandOf = fn(&TraceSeries) -> &Band;
    let panel_specs: [(&str, &str, BandOf, f64, &str); 2] = [
        ("(a) Position error", "Position error [m]", |s| &s.pos, tolerances.pos_m, "m"),
        ("(b) Orientation error", "Orientation error [deg]", |s| &s.ori, tolerances.ori_deg, "deg"),
    ];
    for (area, (caption, y_desc, band_of, tol, unit)) in panels.iter().zip(panel_specs) {
        let t_max =
            series.iter().map(|s| s.dt_s * s.pos.mean.len().saturating_sub(1) as f64).fold(0.0, f64::max);
        let y_max = series
            .iter()
            .flat_map(|s| {
                let b = band_of(s);
                b.mean.iter().zip(&b.std).map(|(m, sd)| m + sd)
            })
            .filter(|v| v.is_finite())
            .fold(tol, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..t_max.max(1e-3), 0f64..(1.05 * y_max).max(1e-6))
            .map_err(&e)?;
        chart.configure_mesh().x_desc("Time [s]").y_desc(y_desc).draw().map_err(&e)?;
        // Every band first, then every mean line, so no band veils another series' line.
        for (s, ser) in series.iter().enumerate() {
            let band = band_of(ser);
            let t = |i: usize| i as f64 * ser.dt_s;
            let upper = band.mean.iter().zip(&band.std).enumerate().map(|(i, (m, sd))| (t(i), m + sd));
            let lower =
                band.mean.iter().zip(&band.std).enumerate().map(|(i, (m, sd))| (t(i), (m - sd).max(0.0)));
            let mut outline: Vec<(f64, f64)> = upper.collect();
            outline.extend(lower.collect::<Vec<_>>().into_iter().rev());
            chart
                .draw_series(std::iter::once(Polygon::new(outline, colour(s).mix(0.18).filled())))
                .map_err(&e)?;
        }
        for (s, ser) in series.iter().enumerate() {
            let c = colour(s);
            let mean = band_of(ser).mean.iter().enumerate().map(|(i, m)| (i as f64 * ser.dt_s, *m));
            chart
                .draw_series(LineSeries::new(mean, c.stroke_width(2)))
                .map_err(&e)?
                .label(ser.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        let grey = RGBColor(90, 90, 90);
        let t_end = t_max.max(1e-3);
        chart
            .draw_series(DashedLineSeries::new([(0.0, tol), (t_end, tol)], 8, 5, grey.stroke_width(2)))
            .map_err(&e)?
            .label(format!("success tolerance ({tol} {unit})"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], grey.stroke_width(2)));
        let top = 1.05 * y_max;
        for (s, ser) in series.iter().enumerate() {
            let Some(t) = ser.first_success_s else { continue };
            let c = colour(s);
            chart
                .draw_series(DashedLineSeries::new([(t, 0.0), (t, top)], 3, 4, c.stroke_width(2)))
                .map_err(&e)?
                .label(format!("first success at {t:.2} s"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart).map_err(&e)?;
    }
    root.present().map_err(&e)
}

/// Top-down view of the constraint experiment (Fig. 7): the workspace boundary
/// of Eq. (20) in blue, initial object positions in grey, targets in green.
pub fn workspace_plot(
    path: &Path,
    title: &str,
    workspace: &Workspace,
    initial: &[[f64; 2]],
    targets: &[[f64; 2]],
) -> Result<(), PlotError> {
    write_atomically(path, |tmp| draw_workspace_plot(tmp, title, workspace, initial, targets))
}

fn draw_workspace_plot(
    path: &Path,
    title: &str,
    workspace: &Workspace,
    initial: &[[f64; 2]],
    targets: &[[f64; 2]],
) -> Result<(), PlotError> {
    check_fonts(path)?;
    let e = draw_err(path);
    let points = initial.iter().chain(targets).filter(|p| p[0].is_finite() && p[1].is_finite());
    let (mut x0, mut x1, mut y0, mut y1) =
        (workspace.x_min, workspace.x_max, workspace.y_min, workspace.y_max);
    for p in points {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let pad = 0.08 * (x1 - x0).max(y1 - y0).max(1e-3);
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    // Equal scale on both axes: size the plotting area to the data's aspect.
    let scale = 900.0 / (x1 - x0).max(y1 - y0);
    let size = (((x1 - x0) * scale) as u32 + 120, ((y1 - y0) * scale) as u32 + 110);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&e)?;
    let metres = |v: &f64| format!("{:.2}", if v.abs() < 1e-9 { 0.0 } else { *v });
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .x_label_formatter(&metres)
        .y_label_formatter(&metres)
        .draw()
        .map_err(&e)?;
    let blue = colour(0);
    let green = RGBColor(44, 160, 44);
    let grey = RGBColor(110, 110, 110);
    let corners = vec![
        (workspace.x_min, workspace.y_min),
        (workspace.x_max, workspace.y_min),
        (workspace.x_max, workspace.y_max),
        (workspace.x_min, workspace.y_max),
        (workspace.x_min, workspace.y_min),
    ];
    chart
        .draw_series(std::iter::once(PathElement::new(corners, blue.stroke_width(3))))
        .map_err(&e)?
        .label("workspace boundary")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], blue.stroke_width(3)));
    chart
        .draw_series(
            initial.iter().zip(targets).map(|(a, b)| {
                PathElement::new(vec![(a[0], a[1]), (b[0], b[1])], grey.mix(0.25).stroke_width(1))
            }),
        )
        .map_err(&e)?;
    chart
        .draw_series(initial.iter().map(|p| Circle::new((p[0], p[1]), 3, grey.filled())))
        .map_err(&e)?
        .label("initial position")
        .legend(move |(x, y)| Circle::new((x + 9, y), 4, grey.filled()));
    chart
        .draw_series(targets.iter().map(|p| Circle::new((p[0], p[1]), 4, green.filled())))
        .map_err(&e)?
        .label("target")
        .legend(move |(x, y)| Circle::new((x + 9, y), 4, green.filled()));
    draw_legend(&mut chart).map_err(&e)?;
    root.present().map_err(&e)
}

/// The prior's standard deviation along one episode (issue: Sigma_pi(x) made
/// visible): one line per joint against time, after the tanh squashing (left) and
/// before it (right, when the prior has one), with the steps where the robot
/// touches the object shaded.
pub struct PriorSpread<'a> {
    pub title: &'a str,
    /// Time of each plan step (s).
    pub t_s: &'a [f64],
    /// sqrt(Sigma_pi(x_t)) per action entry (a joint of the push task).
    pub post_squash: &'a [Vec<f64>],
    /// exp(log_std(x_t)) per action entry (empty: not drawn).
    pub pre_squash: &'a [Vec<f64>],
    /// Whether the robot touches the object at each step.
    pub contact: &'a [bool],
}

/// Draws a [`PriorSpread`] into `path`.
pub fn prior_spread(path: &Path, p: &PriorSpread<'_>) -> Result<(), PlotError> {
    write_atomically(path, |tmp| draw_prior_spread(tmp, p))
}

fn draw_prior_spread(path: &Path, p: &PriorSpread<'_>) -> Result<(), PlotError> {
    check_fonts(path)?;
    let e = draw_err(path);
    let root = BitMapBackend::new(path, (1280, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(p.title, ("sans-serif", 22)).map_err(&e)?;
    let panels = root.split_evenly((1, 2));
    let specs: [(&str, &[Vec<f64>]); 2] = [
        ("(a) after the tanh squashing: sqrt(Sigma_pi)", p.post_squash),
        ("(b) before it: exp(log_std)", p.pre_squash),
    ];
    let t_max = p.t_s.last().copied().unwrap_or(0.0).max(1e-3);
    for (area, (caption, values)) in panels.iter().zip(specs) {
        if values.is_empty() {
            continue;
        }
        let y_max = values.iter().flatten().copied().filter(|v| v.is_finite()).fold(0.0, f64::max);
        // Head room above the lines for the legend.
        let y_top = (1.6 * y_max).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0f64..t_max, 0f64..y_top)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("Time [s]")
            .y_desc("Standard deviation (normalised action)")
            .draw()
            .map_err(&e)?;
        // Contact: one grey bar per touching step, from this step to the next.
        let bars = p.t_s.windows(2).zip(p.contact).filter(|(_, &c)| c).map(|(w, _)| {
            Rectangle::new([(w[0], 0.0), (w[1], y_top)], RGBColor(128, 128, 128).mix(0.18).filled())
        });
        chart.draw_series(bars).map_err(&e)?.label("robot touches the object").legend(|(x, y)| {
            Rectangle::new([(x, y - 5), (x + 18, y + 5)], RGBColor(128, 128, 128).mix(0.3).filled())
        });
        for joint in 0..values[0].len() {
            let c = colour(joint);
            let line = p.t_s.iter().zip(values).map(|(&t, v)| (t, v[joint]));
            chart
                .draw_series(LineSeries::new(line, c.stroke_width(2)))
                .map_err(&e)?
                .label(format!("joint {}", joint + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart).map_err(&e)?;
    }
    root.present().map_err(&e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dark pixels of "j" drawn at `size` px in rows [top, top + 0.6 size): the dot and the
    /// upper stem, above the baseline (the hook lies below it).
    fn upper_ink_of_j(size: u32) -> usize {
        let (w, h) = (40u32, 40u32);
        let mut buf = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let font = FontDesc::new(FontFamily::SansSerif, size as f64, FontStyle::Normal);
            root.draw(&Text::new("j", (10, 5), font)).unwrap();
            root.present().unwrap();
        }
        let rows = 5..5 + (0.6 * size as f64) as u32;
        rows.flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| buf[((y * w + x) * 3) as usize] < 128)
            .count()
    }

    #[test]
    fn a_figure_is_whole_or_absent() {
        if check_fonts(Path::new("x.png")).is_err() {
            eprintln!("no sans-serif font on this machine: nothing to check");
            return;
        }
        let series = TraceSeries {
            label: "s".into(),
            dt_s: 0.1,
            pos: Band { mean: vec![0.2, 0.1, 0.04], std: vec![0.0; 3] },
            ori: Band { mean: vec![30.0, 20.0, 10.0], std: vec![0.0; 3] },
            first_success_s: Some(0.2),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("errors.png");
        error_traces(&path, "t", std::slice::from_ref(&series), &pgcem_worker::task::push::cost::TOLERANCE)
            .unwrap();
        let names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, ["errors.png"], "no partial file stays behind");
        assert!(std::fs::read(&path).unwrap().starts_with(b"\x89PNG"));
        // A folder that does not exist: an error naming the figure, and no file anywhere.
        let missing = dir.path().join("no-such-folder").join("errors.png");
        let e =
            error_traces(&missing, "t", &[series], &pgcem_worker::task::push::cost::TOLERANCE).unwrap_err();
        assert!(matches!(&e, PlotError::Draw { path, .. } if *path == missing), "{e}");
        assert!(!missing.parent().unwrap().exists());
    }

    #[test]
    fn the_smallest_text_size_draws_the_whole_of_a_j() {
        if FontDesc::new(FontFamily::SansSerif, 15.0, FontStyle::Normal).box_size("j").is_err() {
            eprintln!("no sans-serif font on this machine: nothing to check");
            return;
        }
        // Under MIN_TEXT_PX plotters clipped the stem of a 'j' ("joint" drew as ",oint").
        for size in [MIN_TEXT_PX, MIN_TEXT_PX + 3] {
            assert!(upper_ink_of_j(size) >= 3, "the 'j' at {size} px lost its stem");
        }
    }
}
