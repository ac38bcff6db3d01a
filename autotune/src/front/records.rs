//! What a multi-objective run's result is on disk: `front.json` (every
//! number: the non-dominated set with each point's ξ and validation, the
//! marked reference ξ, the hypervolume over evaluations) and `front.csv`
//! (one row per point, for a spreadsheet).

use std::path::{Path, PathBuf};

use bayesopt::MultiAcquisition;
use serde::{Deserialize, Serialize};

use crate::tuning::ObjectiveSet;
use crate::validation::{MetricComparison, ValidationError};
use crate::xi::Xi;

/// Version of the `front.json` layout.
pub const FRONT_VERSION: u32 = 1;

/// The front file of a run folder.
pub const FRONT_FILE: &str = "front.json";

/// The front table of a run folder.
pub const FRONT_CSV: &str = "front.csv";

/// A multi-objective run's result (`front.json`). Values are in the
/// optimizer's minimized form unless a field says "shown" (the closest
/// approach positive, see [`ObjectiveSet::shown`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Front {
    /// [`FRONT_VERSION`].
    pub version: u32,
    /// The objectives and the safety definition.
    pub objectives: ObjectiveSet,
    /// The proposal rule of the run.
    pub acquisition: MultiAcquisition,
    /// ParEGO's fixed weights, when the run had them (`--acquisition
    /// weights:...`); fronts written before read as none.
    #[serde(default)]
    pub fixed_weights: Option<Vec<f64>>,
    /// Each objective's label as shown (name and unit).
    pub labels: Vec<String>,
    /// Evaluations in the history (the initial ξ included).
    pub evaluations: usize,
    /// Feasible evaluations with every objective's value.
    pub feasible_evaluations: usize,
    /// The hypervolume's reference point (minimized units): the run's
    /// configured one, else the optimizer's rule on the final front (its
    /// worst value of each objective plus 10 % of the front's range).
    pub reference_point: Option<Vec<f64>>,
    /// The hypervolume of the feasible evaluations below the reference.
    pub hypervolume: f64,
    /// The hypervolume after each evaluation (same reference).
    pub hypervolume_trace: Vec<f64>,
    /// Mean wall time of a proposal (s; `None` in a deterministic run).
    pub mean_proposal_s: Option<f64>,
    /// The non-dominated feasible evaluations, by the first objective.
    pub points: Vec<FrontPoint>,
    /// Every evaluation, for the scatter plots.
    pub evaluated: Vec<EvaluatedPoint>,
    /// Reference ξ marked in the figures: the initial ξ (the baseline by
    /// default), the paper's tuned ξ, a single-objective run's result.
    pub markers: Vec<Marker>,
    /// The held-out sets every point was validated on.
    pub held_out: Vec<HeldOutSet>,
}

/// One evaluation of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvaluatedPoint {
    /// Its evaluation index.
    pub index: usize,
    /// Its objectives' values (minimized), when it has all of them.
    pub values: Option<Vec<f64>>,
    /// Whether every constraint held.
    pub feasible: bool,
}

/// One point of the front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrontPoint {
    /// Its number in the front (`tuner pick --index`), from 0 in order of
    /// the first objective.
    pub point: usize,
    /// Its evaluation index in the history.
    pub index: usize,
    /// ξ.
    pub xi: Xi,
    /// Its objectives' values on the training set (minimized).
    pub values: Vec<f64>,
    /// The same, as shown.
    pub shown: Vec<f64>,
    /// The single-objective J (with t_C) on the training set.
    pub training_j: Option<f64>,
    /// Its validation on each held-out set, in [`Front::held_out`] order.
    pub validation: Vec<PointValidation>,
}

/// A reference ξ marked in the figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// What it is (`baseline`, `paper tuned`, `single-objective`).
    pub label: String,
    /// Where it came from, in words.
    pub source: String,
    /// ξ.
    pub xi: Xi,
    /// Its objectives' values on the training set (minimized).
    pub values: Option<Vec<f64>>,
    /// Whether it satisfies the run's constraints there.
    pub feasible: bool,
}

/// A held-out set of the validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutSet {
    /// `paper` (piecewise-constant input) or `human` (human-like input).
    pub name: String,
    /// Movements in it.
    pub movements: usize,
    /// Its generator seed.
    pub seed: u64,
    /// Duration of each movement (s).
    pub duration_s: f64,
}

/// One point validated on one held-out set against the base ξ, with the
/// paired statistics of `tuner validate` (Table III).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointValidation {
    /// The held-out set's name.
    pub set: String,
    /// The validation's results folder (relative to the run folder), a
    /// `tuner validate` folder that `tuner report` renders.
    pub folder: String,
    /// The point's objectives' values on the set (minimized).
    pub values: Option<Vec<f64>>,
    /// The base ξ's values on the set (minimized).
    pub base_values: Option<Vec<f64>>,
    /// J of the base (≈ 1) and of the point, normalized by the base.
    pub j_base: Option<f64>,
    /// J of the point.
    pub j_tuned: Option<f64>,
    /// `100 · (base − tuned) / base`.
    pub improvement_percent: Option<f64>,
    /// One-tailed paired p of the per-movement J (tuned better).
    pub j_paired_p: Option<f64>,
    /// Movements on which the point's J_j is below the base's.
    pub movements_better: usize,
    /// Movements with a J_j for both.
    pub movements_compared: usize,
    /// Movements with a collision.
    pub collision_movements: usize,
    /// Samples with a failed solve.
    pub failed_solves: usize,
    /// Whether the point satisfies the run's constraints on the set.
    pub feasible: bool,
    /// Table III: every metric and J, with both tests.
    pub comparison: Vec<MetricComparison>,
}

pub(super) fn file_error(path: &Path, e: impl std::fmt::Display) -> ValidationError {
    ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

impl Front {
    /// How the run proposed, in words: `EHVI (exact expected hypervolume
    /// improvement)`, `ParEGO` or `fixed weights (w1, w2)`.
    pub fn proposal_rule(&self) -> String {
        match (self.acquisition, &self.fixed_weights) {
            (MultiAcquisition::Ehvi, _) => {
                "EHVI (exact expected hypervolume improvement)".to_owned()
            }
            (MultiAcquisition::ParEgo, None) => "ParEGO".to_owned(),
            (MultiAcquisition::ParEgo, Some(w)) => format!(
                "fixed weights ({})",
                w.iter().map(f64::to_string).collect::<Vec<_>>().join(", ")
            ),
        }
    }
}

/// Reads a run folder's `front.json`.
pub fn load_front(run: &Path) -> Result<Front, ValidationError> {
    let path = run.join(FRONT_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        file_error(
            &path,
            format!("{e} (a multi-objective run writes it when it finishes: `tuner tune --objectives ...`)"),
        )
    })?;
    let front: Front = serde_json::from_str(&text)
        .map_err(|e| file_error(&path, format!("not a front.json: {e}")))?;
    if front.version != FRONT_VERSION {
        return Err(file_error(
            &path,
            format!(
                "front.json version {} where {FRONT_VERSION} was expected",
                front.version
            ),
        ));
    }
    Ok(front)
}

/// Writes `front.json` and `front.csv` into the run folder; returns both
/// paths.
pub fn save_front(run: &Path, front: &Front) -> Result<[PathBuf; 2], ValidationError> {
    let json = run.join(FRONT_FILE);
    crate::validation::write_json(&json, front)?;
    let csv_path = run.join(FRONT_CSV);
    let mut header: Vec<String> = vec!["point".into(), "evaluation".into()];
    header.extend(front.labels.iter().cloned());
    header.push("training J".into());
    for set in &front.held_out {
        header.push(format!("{} J improvement (%)", set.name));
        header.push(format!("{} paired p", set.name));
        header.push(format!("{} collisions", set.name));
    }
    header.push("xi".into());
    let mut writer = csv::Writer::from_path(&csv_path).map_err(|e| file_error(&csv_path, e))?;
    writer
        .write_record(&header)
        .map_err(|e| file_error(&csv_path, e))?;
    let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    for p in &front.points {
        let mut row = vec![p.point.to_string(), p.index.to_string()];
        row.extend(p.shown.iter().map(|v| format!("{v}")));
        row.push(opt(p.training_j));
        for v in &p.validation {
            row.push(opt(v.improvement_percent));
            row.push(opt(v.j_paired_p));
            row.push(v.collision_movements.to_string());
        }
        row.push(p.xi.to_text(" "));
        writer
            .write_record(&row)
            .map_err(|e| file_error(&csv_path, e))?;
    }
    writer.flush().map_err(|e| file_error(&csv_path, e))?;
    Ok([json, csv_path])
}
