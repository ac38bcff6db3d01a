//! What the multi-objective optimizer ([`crate::MultiOptimizer`]) is set
//! up with and told: its settings, evaluations with one value per
//! objective, records and the history that resumes a run.

use serde::{Deserialize, Serialize};

use crate::error::BoError;
use crate::record::Candidate;
use crate::settings::Settings;
use crate::space::Space;

/// Version of the [`MultiHistory`] layout.
pub const MULTI_HISTORY_FORMAT: u32 = 1;

/// The most objectives a [`MultiSettings`] accepts (the exact EHVI's box
/// count grows like `n^(d-1)` in the front size `n`).
pub const MAX_OBJECTIVES: usize = 6;

/// How the multi-objective optimizer chooses its proposals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MultiAcquisition {
    /// Exact expected hypervolume improvement, with one GP per objective
    /// (the default: see docs/MULTI_OBJECTIVE.md for the measurement).
    #[default]
    Ehvi,
    /// ParEGO (J. Knowles, IEEE Trans. Evol. Comput. 10 (2006) 50–66): at
    /// every proposal, a weight vector drawn uniformly from the simplex
    /// scalarizes the normalized objectives by the augmented Chebyshev
    /// function, and one GP on the scalarized values is searched by log
    /// expected improvement.
    ParEgo,
}

/// The multi-objective part of the optimizer's settings (the rest are the
/// single-objective [`Settings`], with the same meaning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MultiSettings {
    /// Number of objectives, all minimized (2 to [`MAX_OBJECTIVES`]).
    pub objectives: usize,
    /// The proposal rule.
    pub acquisition: MultiAcquisition,
    /// The hypervolume's reference point in objective units: the worst
    /// value of each objective still worth anything (an objective
    /// threshold, in Ax's terms). `None` infers one at every proposal
    /// from the current front: its worst value of each objective plus 10 %
    /// of the front's range (BoTorch's `infer_reference_point` rule).
    pub reference_point: Option<Vec<f64>>,
    /// The weight `rho` of the sum term in ParEGO's augmented Chebyshev
    /// scalarization `max_j w_j f_j + rho sum_j w_j f_j` (0.05 in Knowles
    /// 2006).
    pub parego_rho: f64,
    /// Fixed scalarization weights, one per objective (normalized to sum
    /// 1): with [`MultiAcquisition::ParEgo`] every proposal uses them
    /// instead of a fresh draw, so the search optimizes one weighted trade,
    /// the classic single-objective stand-in a front is compared with.
    /// `None`: ParEGO's random weights.
    pub fixed_weights: Option<Vec<f64>>,
}

impl Default for MultiSettings {
    fn default() -> MultiSettings {
        MultiSettings {
            objectives: 2,
            acquisition: MultiAcquisition::default(),
            reference_point: None,
            parego_rho: 0.05,
            fixed_weights: None,
        }
    }
}

impl MultiSettings {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), BoError> {
        let bad = |name, reason: String| Err(BoError::InvalidSetting { name, reason });
        if !(2..=MAX_OBJECTIVES).contains(&self.objectives) {
            return bad(
                "objectives",
                format!("{} is outside 2..={MAX_OBJECTIVES}", self.objectives),
            );
        }
        if let Some(r) = &self.reference_point {
            if r.len() != self.objectives {
                return bad(
                    "reference_point",
                    format!("{} coordinates for {} objectives", r.len(), self.objectives),
                );
            }
            if let Some((j, v)) = r.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return bad(
                    "reference_point",
                    format!("coordinate {j} is {v}, not a finite number"),
                );
            }
        }
        if let Some(w) = &self.fixed_weights {
            if self.acquisition != MultiAcquisition::ParEgo {
                return bad(
                    "fixed_weights",
                    "fixed weights scalarize ParEGO's proposals; set acquisition to ParEgo".into(),
                );
            }
            if w.len() != self.objectives {
                return bad(
                    "fixed_weights",
                    format!("{} weights for {} objectives", w.len(), self.objectives),
                );
            }
            if let Some((j, v)) = w
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
            {
                return bad(
                    "fixed_weights",
                    format!("weight {j} is {v}, not a finite number >= 0"),
                );
            }
            if w.iter().sum::<f64>() <= 0.0 {
                return bad("fixed_weights", "the weights sum to 0".into());
            }
        }
        if !(self.parego_rho.is_finite() && (0.0..=1.0).contains(&self.parego_rho)) {
            return bad(
                "parego_rho",
                format!("{} is not in [0, 1]", self.parego_rho),
            );
        }
        Ok(())
    }
}

/// The outcome of evaluating a candidate on several objectives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiEvaluation {
    /// One value per objective, all minimized; `None` when the evaluation
    /// failed and produced no values.
    pub objectives: Option<Vec<f64>>,
    /// Black-box constraint values, feasible when `<= 0`.
    pub constraints: Vec<f64>,
    /// What the evaluation cost (positive, e.g. seconds), for
    /// [`Settings::cost_exponent`]; `None` if unknown.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
}

impl MultiEvaluation {
    /// An evaluation with objective and constraint values.
    pub fn new(objectives: Vec<f64>, constraints: Vec<f64>) -> MultiEvaluation {
        MultiEvaluation {
            objectives: Some(objectives),
            constraints,
            cost: None,
        }
    }

    /// Objective values for an optimizer without black-box constraints.
    pub fn unconstrained(objectives: Vec<f64>) -> MultiEvaluation {
        MultiEvaluation::new(objectives, Vec::new())
    }

    /// A failed evaluation: no objectives, only constraint values.
    pub fn failed(constraints: Vec<f64>) -> MultiEvaluation {
        MultiEvaluation {
            objectives: None,
            constraints,
            cost: None,
        }
    }

    /// The same evaluation with its cost recorded.
    pub fn with_cost(self, cost: f64) -> MultiEvaluation {
        MultiEvaluation {
            cost: Some(cost),
            ..self
        }
    }

    /// Whether the objectives exist and every constraint is `<= 0`.
    pub fn is_feasible(&self) -> bool {
        self.objectives.is_some() && self.constraints.iter().all(|c| *c <= 0.0)
    }
}

/// A told multi-objective evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiRecord {
    /// What was evaluated (the same candidate type as the single-objective
    /// optimizer's; its proposal's models hold one GP per objective).
    pub candidate: Candidate,
    /// What came out.
    pub evaluation: MultiEvaluation,
}

/// Everything needed to resume a multi-objective run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiHistory {
    /// [`MULTI_HISTORY_FORMAT`].
    pub format: u32,
    /// The search space.
    pub space: Space,
    /// The settings shared with the single-objective optimizer.
    pub settings: Settings,
    /// The multi-objective settings.
    pub multi: MultiSettings,
    /// The seed.
    pub seed: u64,
    /// Evaluations, in the order they were told.
    pub records: Vec<MultiRecord>,
}
