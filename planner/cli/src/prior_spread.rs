//! `pgcem prior-spread`: the prior's standard deviation along a logged episode,
//! as a plot and as the coefficient of variation of its per-step mean.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use pgcem_planner::mcap_log::{read_topic, StepRecord};

/// Arguments of `pgcem prior-spread`.
#[derive(clap::Args, Debug, Clone)]
pub struct PriorSpreadArgs {
    /// The episode's log (`DIR/plan.mcap`) of a controller with a prior.
    pub mcap: PathBuf,
    /// Figure to write (default: `prior-spread.png` next to the log).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Coefficient of variation (population standard deviation over mean) of `values`.
pub fn coefficient_of_variation(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    var.sqrt() / mean
}

fn joint_mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / 7.0
}

pub fn run(a: &PriorSpreadArgs) -> Result<()> {
    let messages =
        read_topic(&a.mcap, Some("/plan/step")).with_context(|| format!("reading {}", a.mcap.display()))?;
    let steps: Vec<StepRecord> = messages
        .into_iter()
        .map(|m| serde_json::from_value(m.json))
        .collect::<Result<_, _>>()
        .context("a /plan/step record does not parse")?;
    let post: Vec<Vec<f64>> = steps.iter().filter_map(|s| s.policy_std.clone()).collect();
    if post.is_empty() || post.len() != steps.len() {
        bail!(
            "{}: {} of {} plan steps log the prior's standard deviation (a log of a controller with a prior, \
             written by pgcem 0.1 after the prior's spread was logged, has it on every step)",
            a.mcap.display(),
            post.len(),
            steps.len()
        );
    }
    let pre: Vec<Vec<f64>> = steps.iter().filter_map(|s| s.policy_std_pre_squash.clone()).collect();
    let t: Vec<f64> = steps.iter().map(|s| s.t_s).collect();
    let contact: Vec<bool> = steps.iter().map(|s| s.robot_touches_object).collect();
    let cv_post = coefficient_of_variation(&post.iter().map(|v| joint_mean(v)).collect::<Vec<_>>());
    println!(
        "plan steps: {} ({} with the robot touching the object)",
        steps.len(),
        contact.iter().filter(|&&c| c).count()
    );
    println!(
        "coefficient of variation of the per-step mean sqrt(Sigma_pi) (after the squashing): {cv_post:.3}"
    );
    if pre.len() == steps.len() {
        let cv_pre = coefficient_of_variation(&pre.iter().map(|v| joint_mean(v)).collect::<Vec<_>>());
        println!(
            "coefficient of variation of the per-step mean exp(log_std) (before the squashing): {cv_pre:.3}"
        );
    }
    let out = a.out.clone().unwrap_or_else(|| a.mcap.with_file_name("prior-spread.png"));
    let title = format!("The prior's standard deviation along the episode ({})", a.mcap.display());
    let spread = pgcem_eval::plots::PriorSpread {
        title: &title,
        t_s: &t,
        post_squash: &post,
        pre_squash: if pre.len() == steps.len() { &pre } else { &[] },
        contact: &contact,
    };
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    pgcem_eval::plots::prior_spread(&out, &spread)?;
    println!("plot: {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficient_of_variation_matches_a_hand_value() {
        // mean 2, population std 1 -> 0.5
        assert!((coefficient_of_variation(&[1.0, 3.0, 1.0, 3.0]) - 0.5).abs() < 1e-12);
        assert_eq!(coefficient_of_variation(&[4.0, 4.0]), 0.0);
    }
}
