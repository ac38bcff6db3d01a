//! Several multi-objective runs of the same objectives compared by the
//! hypervolume of their feasible evaluations below one common reference
//! point (`tuner front-compare`): EHVI against random search or a fixed
//! weighting, at equal evaluations.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::build::hypervolume_over;
use super::records::{Front, load_front};
use crate::validation::ValidationError;

/// One run's hypervolume under the common reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunHypervolume {
    /// The run folder.
    pub run: PathBuf,
    /// How it proposed, in words.
    pub proposals: String,
    /// Evaluations in its history.
    pub evaluations: usize,
    /// Feasible evaluations with every objective's value.
    pub feasible_evaluations: usize,
    /// Points on its front.
    pub front_points: usize,
    /// The hypervolume after each evaluation (the common reference).
    pub trace: Vec<f64>,
}

impl RunHypervolume {
    /// The hypervolume after `evaluations` evaluations (its last value when
    /// the run is shorter, `None` for 0).
    pub fn at(&self, evaluations: usize) -> Option<f64> {
        let k = evaluations.min(self.trace.len());
        (k > 0).then(|| self.trace[k - 1])
    }
}

/// The runs compared.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrontComparison {
    /// The objectives, as the runs name them.
    pub objectives: String,
    /// Their labels (name and unit).
    pub labels: Vec<String>,
    /// The common reference point (minimized units): of each objective the
    /// worst coordinate of the runs' own reference points, so every run's
    /// front counts in full.
    pub reference_point: Vec<f64>,
    /// Each run, in the order given.
    pub runs: Vec<RunHypervolume>,
}

/// How a run proposed, in words: a run whose initial design covers its
/// whole history (`--initial-points` above `--budget`) is a random search
/// whatever its acquisition (read from its `history.jsonl`, when present).
fn proposals(run: &Path, front: &Front) -> String {
    let design_only = crate::tuning::read_history(&crate::tuning::history_path(run))
        .ok()
        .is_some_and(|h| {
            h.header
                .settings
                .initial_points
                .is_some_and(|n| n >= front.evaluated.len())
        });
    if design_only {
        return "initial design only (random search)".to_owned();
    }
    front.proposal_rule()
}

/// Reads each run's `front.json` and computes its hypervolume trace below
/// the common reference point. The runs must have the same objectives and
/// safety definition; a run without a feasible evaluation counts 0.
pub fn compare_fronts(runs: &[&Path]) -> Result<FrontComparison, ValidationError> {
    if runs.len() < 2 {
        return Err(ValidationError::Input(format!(
            "give at least two multi-objective run folders to compare ({} given)",
            runs.len()
        )));
    }
    let fronts = runs
        .iter()
        .map(|run| load_front(run))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &fronts[0];
    for (run, front) in runs.iter().zip(&fronts).skip(1) {
        if front.objectives != first.objectives {
            return Err(ValidationError::Input(format!(
                "{} tunes {} ({:?}) but {} tunes {} ({:?}): hypervolumes of other objectives do not compare",
                run.display(),
                front.objectives.names(),
                front.objectives.safety,
                runs[0].display(),
                first.objectives.names(),
                first.objectives.safety
            )));
        }
    }
    let m = first.labels.len();
    let mut reference = vec![f64::NEG_INFINITY; m];
    for front in &fronts {
        if let Some(r) = &front.reference_point {
            for (c, v) in reference.iter_mut().zip(r) {
                *c = c.max(*v);
            }
        }
    }
    if reference.iter().any(|c| !c.is_finite()) {
        return Err(ValidationError::Input(
            "no run has a feasible evaluation, so there is no reference point to compare below"
                .into(),
        ));
    }
    let runs = runs
        .iter()
        .zip(&fronts)
        .map(|(run, front)| {
            let (_, trace) = hypervolume_over(&front.evaluated, &reference).map_err(|e| {
                ValidationError::Input(format!("{}: hypervolume: {e}", run.display()))
            })?;
            Ok(RunHypervolume {
                run: run.to_path_buf(),
                proposals: proposals(run, front),
                evaluations: front.evaluated.len(),
                feasible_evaluations: front.feasible_evaluations,
                front_points: front.points.len(),
                trace,
            })
        })
        .collect::<Result<Vec<_>, ValidationError>>()?;
    Ok(FrontComparison {
        objectives: first.objectives.names(),
        labels: first.labels.clone(),
        reference_point: reference,
        runs,
    })
}
