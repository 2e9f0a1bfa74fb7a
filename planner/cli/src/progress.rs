//! The live progress of `pgcem episode` on stderr: a bar over the plan steps on a
//! terminal, a plain line every few seconds otherwise (CI, `2> file`, a pipe), so a
//! working planner can always be told from a hung one.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use pgcem_planner::episode::StepProgress;

/// Seconds between two progress lines when stderr is not a terminal.
pub const LINE_EVERY: Duration = Duration::from_secs(5);

/// The episode's progress display; feed it every [`StepProgress`].
pub struct EpisodeProgress {
    start: Instant,
    shown: Shown,
}

enum Shown {
    /// A bar redrawn in place (stderr is a terminal).
    Bar(ProgressBar),
    /// A line at the first step, then every `every`, and at the last step.
    Lines { every: Duration, last: Option<Instant> },
}

impl EpisodeProgress {
    /// A bar when stderr is a terminal, else lines every [`LINE_EVERY`].
    pub fn on_stderr() -> Self {
        let shown = if std::io::stderr().is_terminal() {
            let style = ProgressStyle::with_template(
                "{elapsed_precise} [{wide_bar}] {pos}/{len} plan steps, ETA {eta_precise} {msg}",
            )
            .expect("the progress template is valid");
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr()).with_style(style);
            Shown::Bar(bar)
        } else {
            Shown::Lines { every: LINE_EVERY, last: None }
        };
        Self { start: Instant::now(), shown }
    }

    /// Shows where the episode stands after a step.
    pub fn update(&mut self, p: &StepProgress) {
        match &mut self.shown {
            Shown::Bar(bar) => {
                bar.set_length(p.steps);
                bar.set_message(errors(p));
                bar.set_position(p.done);
                if p.done == p.steps {
                    bar.finish();
                    // The finished bar stays on screen; what is printed next starts below it.
                    eprintln!();
                }
            }
            Shown::Lines { every, last } => {
                let now = Instant::now();
                let due = last.is_none_or(|t| now.duration_since(t) >= *every) || p.done == p.steps;
                if due {
                    *last = Some(now);
                    eprintln!("{}", line(p, now.duration_since(self.start)));
                }
            }
        }
    }
}

/// The errors part of a progress report: `pos err 0.071 m, ori err 17.2 deg`, and
/// the first success if there was one.
fn errors(p: &StepProgress) -> String {
    let mut s = format!("pos err {:.3} m, ori err {:.1} deg", p.pos_err_m, p.ori_err_deg);
    if let Some(t) = p.first_success_s {
        s += &format!(", first success at {t:.2} s");
    }
    s
}

/// One progress line: `episode: plan step 120/500 (t = 2.40 s), 0:40 elapsed, about
/// 2:07 left, pos err ...`.
fn line(p: &StepProgress, elapsed: Duration) -> String {
    let left =
        if p.done == 0 { Duration::ZERO } else { elapsed.mul_f64((p.steps - p.done) as f64 / p.done as f64) };
    format!(
        "episode: plan step {}/{} (t = {:.2} s), {} elapsed, about {} left, {}",
        p.done,
        p.steps,
        p.t_s,
        clock(elapsed),
        clock(left),
        errors(p)
    )
}

/// `m:ss`.
fn clock(d: Duration) -> String {
    let s = d.as_secs();
    format!("{}:{:02}", s / 60, s % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn progress(done: u64, first_success_s: Option<f64>) -> StepProgress {
        StepProgress {
            done,
            steps: 500,
            t_s: done as f64 * 0.02,
            pos_err_m: 0.0712,
            ori_err_deg: 17.24,
            first_success_s,
        }
    }

    #[test]
    fn a_line_says_where_the_episode_stands_and_how_long_is_left() {
        // 100 of 500 steps in 40 s: 400 more take 160 s.
        let l = line(&progress(100, None), Duration::from_secs(40));
        assert_eq!(
            l,
            "episode: plan step 100/500 (t = 2.00 s), 0:40 elapsed, about 2:40 left, pos err 0.071 m, ori err 17.2 deg"
        );
        let l = line(&progress(500, Some(1.5)), Duration::from_secs(200));
        assert!(
            l.ends_with("about 0:00 left, pos err 0.071 m, ori err 17.2 deg, first success at 1.50 s"),
            "{l}"
        );
    }
}
