//! The tuning objective (paper Eq. 7, Table I) and its constraints, from the
//! logs of one rollout. The normalization and every convention are written
//! out in `docs/METRICS.md`, section "Objective".
//!
//! `J = (1/n_mov) Σ_j Σ_h w_h · c_h(F_hj)`, where `c_h` turns metric `h`
//! into a dimensionless cost with a scale taken from the baseline ξ's own
//! rollout ([`Scales::from_baseline`]), so `J(baseline) ≈ 1` and a lower J
//! reads as a ratio to the baseline. The paper's leading factor `n_mov` is
//! a typo for `1/n_mov`: a sum over movements scaled by their number is a
//! mean, and its reported J values (0.42, 0.36) are of that size.

use serde::{Deserialize, Serialize};
use shm_bridge::messages::CommandStatus;
use shm_bridge::{MovementLog, MovementOutcome};

use crate::metrics::{MetricSettings, Metrics, TrajectoryView, compute};

/// Table I's weights, in the order d_ob, t_ob, f_ps, f_cc, f_vs, t_C.
pub const WEIGHTS: [f64; 6] = [0.15, 0.30, 0.15, 0.25, 0.10, 0.05];

/// Metric names in [`WEIGHTS`] order.
pub const METRIC_NAMES: [&str; 6] = ["d_ob", "t_ob", "f_ps", "f_cc", "f_vs", "t_C"];

/// Smallest scale of each metric, in its unit (m, %, m, rad/m², 1/sample,
/// s): a baseline that scores 0 on a metric (no time near obstacles, say)
/// would otherwise make its cost infinite.
pub const SCALE_FLOORS: [f64; 6] = [0.05, 1.0, 1e-7, 0.1, 0.01, 5e-4];

/// `d_ob` below this (m) counts as this in the clearance cost, so that a
/// touching or penetrating trajectory has a large but finite cost.
pub const CLEARANCE_FLOOR: f64 = 0.05;

/// Number of black-box constraints reported to the optimizer.
pub const CONSTRAINT_COUNT: usize = 2;

/// Names of the black-box constraints, in evaluation order.
pub const CONSTRAINT_NAMES: [&str; CONSTRAINT_COUNT] = ["clearance_deficit", "failed_share"];

/// Whether a command status counts as a failed solve: the solver failed,
/// refused the state, was not configured, or no command arrived. Iteration
/// and time limits and a stalled line search still return a usable iterate.
pub fn is_failed_solve(status: u32) -> bool {
    matches!(
        CommandStatus::from_code(status),
        None | Some(
            CommandStatus::SolverFailed
                | CommandStatus::InvalidState
                | CommandStatus::NotConfigured
        )
    )
}

/// What one movement's log says, for the objective and the constraints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MovementSummary {
    /// The movement.
    pub movement_id: u32,
    /// The six metrics, when the log has enough finite samples.
    pub metrics: Option<Metrics>,
    /// Why the metrics are missing.
    pub metrics_error: Option<String>,
    /// How the movement ended, as text.
    pub outcome: String,
    /// Smallest exact clearance (sphere surface to obstacle, m) over the
    /// samples and the final state.
    pub min_clearance: f64,
    /// Samples with a failed solve.
    pub failed_solves: usize,
    /// Samples that failed: failed solves, penetrating samples, and the
    /// samples never played after a controller fault.
    pub failed_samples: usize,
    /// Samples the movement should have had.
    pub expected_samples: usize,
    /// No collision, no failed solve, every sample played.
    pub success: bool,
}

/// Summarizes one log. `expected_samples` is the movement's sample count
/// (a log cut short by a controller fault has fewer).
pub fn summarize(
    log: &MovementLog,
    expected_samples: usize,
    settings: &MetricSettings,
) -> MovementSummary {
    let samples = &log.samples;
    // Only samples that got a command enter the metrics: a missing command
    // has no solve time and no applied velocity of its own.
    let time: Vec<f64> = samples.iter().map(|s| s.time_s).collect();
    let ee_pose: Vec<[f64; 3]> = samples.iter().map(|s| s.ee_pose).collect();
    let joint_velocity: Vec<[f64; 3]> = samples.iter().map(|s| s.applied_velocity).collect();
    let centre_distance: Vec<f64> = samples.iter().map(|s| s.min_centre_distance).collect();
    let solve_time: Vec<f64> = samples
        .iter()
        .map(|s| s.solve_cpu_time_ns as f64 * 1e-9)
        .collect();
    let view = TrajectoryView {
        time: &time,
        ee_pose: &ee_pose,
        joint_velocity: &joint_velocity,
        min_clearance: &centre_distance,
        solve_time: &solve_time,
    };
    let (metrics, metrics_error) = match compute(&view, settings) {
        Ok(m) => (Some(m), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let failed_solves = samples.iter().filter(|s| is_failed_solve(s.status)).count();
    let penetrating = samples
        .iter()
        .filter(|s| !is_failed_solve(s.status) && s.min_clearance < 0.0)
        .count()
        + usize::from(log.final_min_clearance < 0.0);
    let unplayed = expected_samples.saturating_sub(samples.len());
    let mut failed_samples = failed_solves + penetrating + unplayed;
    if !log.outcome.is_success() && failed_samples == 0 {
        // An outcome the counts above do not see still fails the movement.
        failed_samples = 1;
    }
    let outcome = match log.outcome {
        MovementOutcome::Completed => "completed".to_owned(),
        MovementOutcome::Collision { first_sample } => {
            format!("collision at sample {first_sample}")
        }
        MovementOutcome::ControllerDied { at_sample } => {
            format!("controller died at sample {at_sample}")
        }
        MovementOutcome::ControllerUnresponsive { at_sample } => {
            format!("controller unresponsive at sample {at_sample}")
        }
    };
    MovementSummary {
        movement_id: log.movement_id,
        metrics,
        metrics_error,
        outcome,
        min_clearance: log.min_clearance,
        failed_solves,
        failed_samples,
        expected_samples,
        success: failed_samples == 0 && log.outcome.is_success(),
    }
}

/// The metrics as an array in [`WEIGHTS`] order.
pub fn metric_values(m: &Metrics) -> [f64; 6] {
    [
        m.obstacle_proximity,
        m.time_near_obstacles,
        m.path_smoothness,
        m.curvature_change,
        m.velocity_smoothness,
        m.computation_time,
    ]
}

/// The normalization scale of each metric, in its unit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scales {
    /// Per metric, in [`WEIGHTS`] order.
    pub values: [f64; 6],
}

/// Why scales cannot be formed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObjectiveError {
    /// The baseline rollout has a movement without metrics.
    #[error(
        "the baseline rollout cannot set the scales: movement {movement_id} has no metrics ({reason})"
    )]
    BaselineWithoutMetrics {
        /// The movement.
        movement_id: u32,
        /// Why.
        reason: String,
    },
    /// No movements.
    #[error("the rollout has no movements")]
    Empty,
}

impl Scales {
    /// Scales from the baseline's rollout: the harmonic mean of `d_ob` (so
    /// that the mean of `s/d_ob` over the baseline's movements is exactly 1)
    /// and the arithmetic mean of the others, each at least its
    /// [`SCALE_FLOORS`] entry.
    pub fn from_baseline(summaries: &[MovementSummary]) -> Result<Scales, ObjectiveError> {
        if summaries.is_empty() {
            return Err(ObjectiveError::Empty);
        }
        let mut rows = Vec::with_capacity(summaries.len());
        for s in summaries {
            match &s.metrics {
                Some(m) => rows.push(metric_values(m)),
                None => {
                    return Err(ObjectiveError::BaselineWithoutMetrics {
                        movement_id: s.movement_id,
                        reason: s.metrics_error.clone().unwrap_or_default(),
                    });
                }
            }
        }
        let n = rows.len() as f64;
        let mut values = [0.0; 6];
        let inverse_mean = rows
            .iter()
            .map(|r| 1.0 / r[0].max(CLEARANCE_FLOOR))
            .sum::<f64>()
            / n;
        values[0] = 1.0 / inverse_mean;
        for (h, value) in values.iter_mut().enumerate().skip(1) {
            *value = rows.iter().map(|r| r[h]).sum::<f64>() / n;
        }
        for (value, floor) in values.iter_mut().zip(SCALE_FLOORS) {
            *value = value.max(floor);
        }
        Ok(Scales { values })
    }

    /// The dimensionless costs of one movement's metrics, unweighted.
    pub fn costs(&self, m: &Metrics) -> [f64; 6] {
        let v = metric_values(m);
        let mut costs = [0.0; 6];
        // More clearance is better: the cost is the inverse ratio.
        costs[0] = self.values[0] / v[0].max(CLEARANCE_FLOOR);
        for h in 1..6 {
            costs[h] = v[h] / self.values[h];
        }
        costs
    }
}

/// The assessment of one rollout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assessment {
    /// J, when every movement has metrics.
    pub objective: Option<f64>,
    /// The weighted cost of each metric averaged over the movements (they
    /// sum to J).
    pub weighted_costs: Option<[f64; 6]>,
    /// Each metric averaged over the movements with metrics, in its unit.
    pub mean_metrics: Option<Metrics>,
    /// `d_ob` of the whole set: the smallest over the movements (m).
    pub min_obstacle_proximity: f64,
    /// Black-box constraint values, [`CONSTRAINT_NAMES`] order, `<= 0`
    /// feasible.
    pub constraints: [f64; CONSTRAINT_COUNT],
    /// Movements that succeeded (n_succ).
    pub succeeded: usize,
    /// Movements played (n_mov).
    pub movements: usize,
}

impl Assessment {
    /// Whether every constraint holds and J exists.
    pub fn is_feasible(&self) -> bool {
        self.objective.is_some() && self.constraints.iter().all(|c| *c <= 0.0)
    }
}

/// Combines per-movement summaries into J and the constraint values.
///
/// Constraints (each `<= 0` when satisfied, continuous so the optimizer's
/// feasibility model can interpolate):
/// - `clearance_deficit = (r_cs − min_j d_ob_j) / r_cs`, with `d_ob` the
///   smallest sphere-centre distance (the paper's `sd(x) ≥ r_cs`);
/// - `failed_share = Σ failed samples / Σ expected samples`, zero exactly
///   when every movement succeeds (`n_succ = n_mov`).
pub fn assess(summaries: &[MovementSummary], scales: &Scales, sphere_radius: f64) -> Assessment {
    let n = summaries.len();
    let all: Option<Vec<&Metrics>> = summaries.iter().map(|s| s.metrics.as_ref()).collect();
    let with_metrics: Vec<&Metrics> = summaries
        .iter()
        .filter_map(|s| s.metrics.as_ref())
        .collect();
    let mean_metrics = (!with_metrics.is_empty()).then(|| {
        let k = with_metrics.len() as f64;
        let mean = |f: fn(&Metrics) -> f64| with_metrics.iter().map(|m| f(m)).sum::<f64>() / k;
        Metrics {
            obstacle_proximity: mean(|m| m.obstacle_proximity),
            time_near_obstacles: mean(|m| m.time_near_obstacles),
            path_smoothness: mean(|m| m.path_smoothness),
            curvature_change: mean(|m| m.curvature_change),
            velocity_smoothness: mean(|m| m.velocity_smoothness),
            computation_time: mean(|m| m.computation_time),
        }
    });
    let weighted_costs = all.filter(|a| !a.is_empty()).map(|all| {
        let mut total = [0.0; 6];
        for m in &all {
            for (t, c) in total.iter_mut().zip(scales.costs(m)) {
                *t += c;
            }
        }
        let k = all.len() as f64;
        let mut weighted = [0.0; 6];
        for h in 0..6 {
            weighted[h] = WEIGHTS[h] * total[h] / k;
        }
        weighted
    });
    let objective = weighted_costs
        .map(|w| w.iter().sum::<f64>())
        .filter(|j: &f64| j.is_finite());
    // A movement without metrics still has a clearance from the plant: the
    // centre distance is the exact clearance plus the radius.
    let min_obstacle_proximity = summaries
        .iter()
        .map(|s| {
            s.metrics
                .map_or(s.min_clearance + sphere_radius, |m| m.obstacle_proximity)
                .min(s.min_clearance + sphere_radius)
        })
        .fold(f64::INFINITY, f64::min);
    let clearance_deficit = if min_obstacle_proximity.is_finite() && sphere_radius > 0.0 {
        (sphere_radius - min_obstacle_proximity) / sphere_radius
    } else {
        1.0
    };
    let failed: usize = summaries.iter().map(|s| s.failed_samples).sum();
    let expected: usize = summaries.iter().map(|s| s.expected_samples.max(1)).sum();
    let failed_share = if expected > 0 {
        failed as f64 / expected as f64
    } else {
        1.0
    };
    Assessment {
        objective,
        weighted_costs: weighted_costs.filter(|_| objective.is_some()),
        mean_metrics,
        min_obstacle_proximity,
        constraints: [clearance_deficit, failed_share],
        succeeded: summaries.iter().filter(|s| s.success).count(),
        movements: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(d: f64, t: f64, ps: f64, cc: f64, vs: f64, tc: f64) -> Metrics {
        Metrics {
            obstacle_proximity: d,
            time_near_obstacles: t,
            path_smoothness: ps,
            curvature_change: cc,
            velocity_smoothness: vs,
            computation_time: tc,
        }
    }

    fn summary(id: u32, m: Metrics) -> MovementSummary {
        MovementSummary {
            movement_id: id,
            metrics: Some(m),
            metrics_error: None,
            outcome: "completed".into(),
            min_clearance: m.obstacle_proximity - 0.4,
            failed_solves: 0,
            failed_samples: 0,
            expected_samples: 400,
            success: true,
        }
    }

    #[test]
    fn weights_sum_to_one() {
        assert!((WEIGHTS.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn baseline_scores_one_when_no_floor_applies() {
        let set = vec![
            summary(0, metrics(0.6, 2.0, 1e-5, 30.0, 0.3, 0.004)),
            summary(1, metrics(0.9, 4.0, 3e-5, 50.0, 0.2, 0.006)),
        ];
        let scales = Scales::from_baseline(&set).unwrap();
        // Harmonic mean of 0.6 and 0.9.
        assert!((scales.values[0] - 0.72).abs() < 1e-12);
        assert!((scales.values[3] - 40.0).abs() < 1e-12);
        let a = assess(&set, &scales, 0.4);
        assert!((a.objective.unwrap() - 1.0).abs() < 1e-12, "{a:?}");
        assert!(a.is_feasible());
        assert_eq!(a.succeeded, 2);
        assert!((a.min_obstacle_proximity - 0.6).abs() < 1e-12);
        assert!((a.constraints[0] - (0.4 - 0.6) / 0.4).abs() < 1e-12);
    }

    #[test]
    fn more_clearance_and_less_curvature_score_better() {
        let base = vec![summary(0, metrics(0.6, 2.0, 1e-5, 30.0, 0.3, 0.004))];
        let scales = Scales::from_baseline(&base).unwrap();
        let j = |m| assess(&[summary(0, m)], &scales, 0.4).objective.unwrap();
        let reference = j(metrics(0.6, 2.0, 1e-5, 30.0, 0.3, 0.004));
        assert!(j(metrics(1.2, 2.0, 1e-5, 30.0, 0.3, 0.004)) < reference);
        // Halving f_cc removes half of its weight 0.25.
        let halved = j(metrics(0.6, 2.0, 1e-5, 15.0, 0.3, 0.004));
        assert!((reference - halved - 0.125).abs() < 1e-12);
    }

    #[test]
    fn zero_baseline_metrics_use_the_floors() {
        let base = vec![summary(0, metrics(0.6, 0.0, 1e-5, 30.0, 0.3, 0.004))];
        let scales = Scales::from_baseline(&base).unwrap();
        assert_eq!(scales.values[1], SCALE_FLOORS[1]);
        let a = assess(&base, &scales, 0.4);
        // The t_ob term is 0, so J is one minus its weight.
        assert!((a.objective.unwrap() - (1.0 - WEIGHTS[1])).abs() < 1e-12);
    }

    #[test]
    fn failures_make_the_constraints_positive() {
        let base = vec![summary(0, metrics(0.6, 0.0, 1e-5, 30.0, 0.3, 0.004))];
        let scales = Scales::from_baseline(&base).unwrap();
        let mut bad = summary(1, metrics(0.3, 10.0, 1e-5, 30.0, 0.3, 0.004));
        bad.failed_samples = 40;
        bad.success = false;
        let a = assess(&[base[0].clone(), bad], &scales, 0.4);
        assert!(!a.is_feasible());
        assert!(a.constraints[0] > 0.0);
        assert!((a.constraints[1] - 40.0 / 800.0).abs() < 1e-12);
        assert_eq!(a.succeeded, 1);
    }

    #[test]
    fn a_movement_without_metrics_removes_the_objective() {
        let base = vec![summary(0, metrics(0.6, 0.0, 1e-5, 30.0, 0.3, 0.004))];
        let scales = Scales::from_baseline(&base).unwrap();
        let mut cut = summary(1, metrics(0.6, 0.0, 1e-5, 30.0, 0.3, 0.004));
        cut.metrics = None;
        cut.metrics_error = Some("too short".into());
        cut.min_clearance = 0.1;
        let a = assess(&[base[0].clone(), cut.clone()], &scales, 0.4);
        assert_eq!(a.objective, None);
        assert!(!a.is_feasible());
        assert!(Scales::from_baseline(&[cut]).is_err());
    }

    #[test]
    fn failed_solve_statuses() {
        assert!(!is_failed_solve(CommandStatus::Converged as u32));
        assert!(!is_failed_solve(CommandStatus::IterationLimit as u32));
        assert!(!is_failed_solve(CommandStatus::BudgetFallback as u32));
        assert!(is_failed_solve(CommandStatus::SolverFailed as u32));
        assert!(is_failed_solve(u32::MAX));
    }
}
