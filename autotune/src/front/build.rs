//! Building a multi-objective run's result from its history: the
//! non-dominated set, the hypervolume over evaluations, the reference ξ
//! played on the training movements, and each point validated on the
//! held-out sets with `tuner validate`'s code ([`crate::validation`]).
//!
//! Every step reuses what an earlier invocation finished: a marker already
//! in `front.json` with the same ξ, a point's validation folder with its
//! `point.json`. A resumed or rerun build plays only what is missing.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bayesopt::pareto::{hypervolume, non_dominated};
use bayesopt::{MultiOptimizer, MultiRecord};
use shm_bridge::MovementSpec;

use super::records::*;
use crate::movements::GeneratorSettings;
use crate::rollout::{Rollout, RolloutOptions};
use crate::tuning::{EvaluationLine, TuneError, TuneResult, evaluate_config, read_history};
use crate::validation::{
    BaseRollout, ParamSet, TuningRun, ValidationConfig, ValidationError, generator_of,
    movement_set_sha256, play_base, run_against,
};
use crate::xi::Xi;

/// How the points are validated: movements per held-out set, both
/// generated as `tuner validate` generates its sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOutSettings {
    /// Paper-style movements (0: no such set).
    pub paper: usize,
    /// Human-like movements (0: no such set).
    pub human: usize,
    /// Duration of each movement (s).
    pub duration_s: f64,
    /// Seed of both sets.
    pub seed: u64,
}

impl Default for HeldOutSettings {
    fn default() -> HeldOutSettings {
        HeldOutSettings {
            paper: crate::validation::DEFAULT_MOVEMENT_COUNT,
            human: crate::validation::DEFAULT_MOVEMENT_COUNT,
            duration_s: 20.0,
            seed: crate::validation::DEFAULT_MOVEMENT_SEED,
        }
    }
}

/// Everything [`build`] needs besides the run folder's files.
#[derive(Clone, Debug)]
pub struct FrontConfig {
    /// The run folder.
    pub run: PathBuf,
    /// The robot.
    pub robot: fixtures::RobotSpec,
    /// Its file (`None`: embedded).
    pub robot_path: Option<PathBuf>,
    /// The room.
    pub room: fixtures::RoomSpec,
    /// Its file (`None`: embedded).
    pub room_path: Option<PathBuf>,
    /// How rollouts run (the run's own options).
    pub rollout: RolloutOptions,
    /// The held-out validation (`None`: the one of the run's `front.json`
    /// if it has one, else the defaults).
    pub held_out: Option<HeldOutSettings>,
    /// A single-objective run whose result is marked in the figures.
    pub single_objective_run: Option<PathBuf>,
    /// The deadline of a sample's round trip (s), for the validation.
    pub deadline_s: f64,
    /// The command line, recorded in each validation's report.
    pub command_line: Vec<String>,
}

fn tune_error(e: impl Into<TuneError>) -> ValidationError {
    ValidationError::Tune(e.into())
}

/// Builds the front of the run in `config.run`, validates its points,
/// writes `front.json` and `front.csv`, and returns the front.
pub fn build(config: &FrontConfig) -> Result<Front, ValidationError> {
    let history_path = crate::tuning::history_path(&config.run);
    let history = read_history(&history_path)?;
    let header = &history.header;
    let multi = header.multi.as_ref().ok_or_else(|| {
        file_error(
            &history_path,
            "a single-objective run: its result is result.json, not a front (start a run with --objectives)",
        )
    })?;
    let objectives = &multi.objectives;
    let lines = &history.evaluations;
    let previous = load_front(&config.run).ok();

    let evaluated: Vec<EvaluatedPoint> = lines
        .iter()
        .map(|l| EvaluatedPoint {
            index: l.index,
            values: line_values(l),
            feasible: l.assessment.is_feasible(),
        })
        .collect();
    let feasible: Vec<(usize, Vec<f64>)> = evaluated
        .iter()
        .filter(|e| e.feasible)
        .filter_map(|e| Some((e.index, e.values.clone()?)))
        .collect();
    let values: Vec<Vec<f64>> = feasible.iter().map(|(_, v)| v.clone()).collect();
    let mut front_indices: Vec<usize> = non_dominated(&values)
        .into_iter()
        .map(|k| feasible[k].0)
        .collect();
    front_indices.sort_by(|a, b| {
        let first = |i: usize| line_values(&lines[i]).map_or(f64::INFINITY, |v| v[0]);
        first(*a).total_cmp(&first(*b))
    });

    // The reference point: the configured one, else the optimizer's rule
    // on the final front.
    let mut optimizer = MultiOptimizer::new(
        header.space.clone(),
        header.settings.clone(),
        multi.settings.clone(),
        header.seed,
    )
    .map_err(tune_error)?;
    for record in lines.iter().filter_map(line_record) {
        optimizer
            .tell(record.candidate.clone(), record.evaluation.clone())
            .map_err(tune_error)?;
    }
    let reference_point = optimizer.reference_point();
    let (hv, trace) = match &reference_point {
        Some(reference) => hypervolume_over(&evaluated, reference)
            .map_err(|e| file_error(&history_path, format!("hypervolume: {e}")))?,
        None => (0.0, vec![0.0; evaluated.len()]),
    };
    let proposals: Vec<f64> = lines.iter().skip(1).filter_map(|l| l.proposal_s).collect();
    let mean_proposal_s =
        (!proposals.is_empty()).then(|| proposals.iter().sum::<f64>() / proposals.len() as f64);

    let markers = markers(config, header, lines, previous.as_ref())?;
    let held_out = match (&config.held_out, &previous) {
        (Some(settings), _) => held_out_sets(settings),
        (None, Some(previous)) => previous.held_out.clone(),
        (None, None) => held_out_sets(&HeldOutSettings::default()),
    };
    let mut points = Vec::new();
    for (point, &index) in front_indices.iter().enumerate() {
        let line = &lines[index];
        let values = line_values(line).unwrap_or_default();
        points.push(FrontPoint {
            point,
            index,
            xi: line.xi,
            shown: values
                .iter()
                .enumerate()
                .map(|(k, v)| objectives.shown(k, *v))
                .collect(),
            values,
            training_j: line.assessment.objective,
            validation: Vec::new(),
        });
    }
    let front_so_far = Front {
        version: FRONT_VERSION,
        objectives: objectives.clone(),
        acquisition: multi.settings.acquisition,
        fixed_weights: multi.settings.fixed_weights.clone(),
        labels: (0..objectives.objectives.len())
            .map(|k| objectives.label(k))
            .collect(),
        evaluations: lines.len(),
        feasible_evaluations: feasible.len(),
        reference_point,
        hypervolume: hv,
        hypervolume_trace: trace,
        mean_proposal_s,
        points,
        evaluated,
        markers,
        held_out,
    };
    let mut front = front_so_far;
    validate_points(config, &history, &mut front)?;
    save_front(&config.run, &front)?;
    Ok(front)
}

/// A line's objective values (a multi-objective run's lines have them).
fn line_values(line: &EvaluationLine) -> Option<Vec<f64>> {
    line.multi.as_ref().and_then(|m| m.values.clone())
}

fn line_record(line: &EvaluationLine) -> Option<&MultiRecord> {
    line.multi.as_ref().and_then(|m| m.record.as_ref())
}

/// The hypervolume of the feasible evaluations below `reference`, in all
/// and after each evaluation.
pub fn hypervolume_over(
    evaluated: &[EvaluatedPoint],
    reference: &[f64],
) -> Result<(f64, Vec<f64>), bayesopt::pareto::ParetoError> {
    let mut front: Vec<Vec<f64>> = Vec::new();
    let mut trace = Vec::with_capacity(evaluated.len());
    let mut current = 0.0;
    for e in evaluated {
        if let (true, Some(v)) = (e.feasible, &e.values) {
            front.push(v.clone());
            let kept = non_dominated(&front);
            front = kept.into_iter().map(|i| front[i].clone()).collect();
            current = hypervolume(&front, reference)?;
        }
        trace.push(current);
    }
    Ok((current, trace))
}

/// The initial ξ (from the history), and the paper's tuned ξ and a
/// single-objective run's result played on the training movements.
fn markers(
    config: &FrontConfig,
    header: &crate::tuning::HistoryHeader,
    lines: &[EvaluationLine],
    previous: Option<&Front>,
) -> Result<Vec<Marker>, ValidationError> {
    let Some(objectives) = header.multi.as_ref().map(|m| &m.objectives) else {
        return Ok(Vec::new());
    };
    let Some(initial) = lines.first() else {
        return Ok(Vec::new());
    };
    let mut markers = vec![Marker {
        label: if initial.xi == Xi::baseline() {
            "baseline".into()
        } else {
            "initial".into()
        },
        source: "evaluation 0 of the run (the initial ξ)".into(),
        xi: initial.xi,
        values: line_values(initial),
        feasible: initial.assessment.is_feasible(),
    }];
    let mut wanted = vec![(
        "paper tuned".to_owned(),
        "the paper's Bayesian-optimized ξ".to_owned(),
        Xi::paper_tuned(),
    )];
    if let Some(dir) = &config.single_objective_run {
        let path = dir.join("result.json");
        let text = std::fs::read_to_string(&path).map_err(|e| file_error(&path, e))?;
        let result: TuneResult = serde_json::from_str(&text)
            .map_err(|e| file_error(&path, format!("not a tuner result.json: {e}")))?;
        let xi = result.best_xi.ok_or_else(|| {
            file_error(
                &path,
                "--single-objective-run: that run has no best ξ to mark",
            )
        })?;
        wanted.push((
            "single-objective".to_owned(),
            format!("best ξ of {}", path.display()),
            xi,
        ));
    }
    let movements_path = config.run.join("movements.toml");
    let movements =
        crate::movements::load(&movements_path, &config.robot, &config.room).map_err(tune_error)?;
    let movements = Arc::new(movements);
    let mut rollout: Option<Rollout> = None;
    for (label, source, xi) in wanted {
        let known = previous
            .and_then(|f| f.markers.iter().find(|m| m.label == label && m.xi == xi))
            .cloned();
        if let Some(marker) = known {
            markers.push(marker);
            continue;
        }
        let controller = xi.validate().map_err(tune_error)?;
        if rollout.is_none() {
            rollout = Some(Rollout::spawn(&config.rollout).map_err(tune_error)?);
        }
        let Some(rollout) = rollout.as_mut() else {
            continue;
        };
        let (logs, summaries, scales, assessment) = evaluate_config(
            rollout,
            &controller,
            &movements,
            &config.robot,
            Some(initial.scales.clone()),
            &header.scoring,
        )?;
        markers.push(Marker {
            label,
            source,
            xi,
            values: objectives.values(&logs, &summaries, &assessment, scales.normalization),
            feasible: assessment.is_feasible(),
        });
    }
    Ok(markers)
}

fn held_out_sets(settings: &HeldOutSettings) -> Vec<HeldOutSet> {
    [("paper", settings.paper), ("human", settings.human)]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .map(|(name, movements)| HeldOutSet {
            name: name.into(),
            movements,
            seed: settings.seed,
            duration_s: settings.duration_s,
        })
        .collect()
}

/// The file in a point's validation folder that holds its summary.
const POINT_FILE: &str = "point.json";

/// Validates every point of `front` on each held-out set: the base played
/// once per set, each point against it with `tuner validate`'s code, into
/// `front/<set>/point-<evaluation>/`.
fn validate_points(
    config: &FrontConfig,
    history: &crate::tuning::RecoveredHistory,
    front: &mut Front,
) -> Result<(), ValidationError> {
    let result_path = config.run.join("result.json");
    let result: TuneResult = std::fs::read_to_string(&result_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .ok_or_else(|| file_error(&result_path, "missing or not a tuner result.json"))?;
    let training_text = std::fs::read_to_string(config.run.join("movements.toml"))
        .map_err(|e| file_error(&config.run.join("movements.toml"), e))?;
    let training = crate::movements::parse(
        &training_text,
        "movements.toml",
        &config.robot,
        &config.room,
    )
    .map_err(tune_error)?;
    let objectives = front.objectives.clone();
    for set in front.held_out.clone() {
        let human = set.name == "human";
        let movements: Vec<MovementSpec> = crate::movements::mixed_set(
            &config.robot,
            &config.room,
            if human { 0 } else { set.movements },
            if human { set.movements } else { 0 },
            set.duration_s,
            set.seed,
        )
        .map_err(tune_error)?;
        let generator = (!human).then(|| GeneratorSettings {
            count: set.movements,
            duration_s: set.duration_s,
            seed: set.seed,
            ..GeneratorSettings::default()
        });
        let mut base: Option<BaseRollout> = None;
        for point in &mut front.points {
            let folder = format!("front/{}/point-{:03}", set.name, point.index);
            let out = config.run.join(&folder);
            if let Some(done) = read_point(&out, &point.xi, &set) {
                point.validation.push(done);
                continue;
            }
            if out.exists() {
                // A validation of another ξ or set, or one cut short: this
                // folder is the front's own, made again.
                tracing::warn!("front: {} is redone", out.display());
                std::fs::remove_dir_all(&out).map_err(|e| file_error(&out, e))?;
            }
            let validation = ValidationConfig {
                out: out.clone(),
                base: ParamSet {
                    xi: Xi::baseline(),
                    source: "the paper's hand-tuned baseline".into(),
                },
                tuned: ParamSet {
                    xi: point.xi,
                    source: format!(
                        "point {} (evaluation {}) of the front of {}",
                        point.point,
                        point.index,
                        config.run.display()
                    ),
                },
                tuning_run: Some(TuningRun {
                    folder: config.run.clone(),
                    result: result.clone(),
                    best_xi: point.xi,
                    history: history.clone(),
                    training_sha256: movement_set_sha256(&training),
                    training_generator: generator_of(&training_text),
                }),
                movements: movements.clone(),
                generator,
                movements_source: format!(
                    "generated ({} {} movements of {} s, seed {})",
                    set.movements,
                    if human { "human-like" } else { "paper-style" },
                    set.duration_s,
                    set.seed
                ),
                robot: config.robot.clone(),
                robot_path: config.robot_path.clone(),
                room: config.room.clone(),
                room_path: config.room_path.clone(),
                esdf_path: config.rollout.esdf.clone(),
                rollout: RolloutOptions {
                    node_log_dir: Some(out.join("nodes")),
                    ..config.rollout.clone()
                },
                deadline_s: config.deadline_s,
                command_line: config.command_line.clone(),
                created_utc: crate::utc_stamp(),
                scoring: history.header.scoring,
            };
            if base.is_none() {
                tracing::info!(
                    "front: the baseline on the {} {} held-out movements",
                    set.movements,
                    set.name
                );
                base = Some(play_base(&validation)?);
            }
            tracing::info!(
                "front: point {} (evaluation {}) on the {} held-out set",
                point.point,
                point.index,
                set.name
            );
            let (report, logs) = run_against(&validation, base.as_ref())?;
            let base_played = base
                .as_ref()
                .ok_or_else(|| ValidationError::Input("the base rollout is missing".into()))?;
            let normalization = report.scales.normalization;
            let pairs = report.objective_pairs();
            let j_row = report.comparison.iter().find(|r| r.weight.is_none());
            let summaries: Vec<_> = report
                .tuned
                .movements
                .iter()
                .map(|m| m.summary.clone())
                .collect();
            let done = PointValidation {
                set: set.name.clone(),
                folder,
                values: objectives.values(
                    &logs,
                    &summaries,
                    &report.tuned.assessment,
                    normalization,
                ),
                base_values: objectives.values(
                    &base_played.logs,
                    &base_played.summaries,
                    &base_played.assessment,
                    normalization,
                ),
                j_base: report.objective.base,
                j_tuned: report.objective.tuned,
                improvement_percent: report.objective.improvement_percent,
                j_paired_p: j_row.and_then(|r| r.paired.map(|t| t.p_one_tailed)),
                movements_better: pairs.iter().filter(|(b, t)| t < b).count(),
                movements_compared: pairs.len(),
                collision_movements: report.tuned.safety.collision_movements,
                failed_solves: report.tuned.safety.failed_solves,
                feasible: report.objective.tuned_feasible,
                comparison: report.comparison.clone(),
            };
            write_point(&out, &point.xi, &set, &done)?;
            point.validation.push(done);
        }
    }
    Ok(())
}

/// A point's finished validation, if its folder has one for this ξ and
/// held-out set.
fn read_point(out: &Path, xi: &Xi, set: &HeldOutSet) -> Option<PointValidation> {
    let text = std::fs::read_to_string(out.join(POINT_FILE)).ok()?;
    let (stored, stored_set, done): (Xi, HeldOutSet, PointValidation) =
        serde_json::from_str(&text).ok()?;
    (stored == *xi && stored_set == *set).then_some(done)
}

fn write_point(
    out: &Path,
    xi: &Xi,
    set: &HeldOutSet,
    done: &PointValidation,
) -> Result<(), ValidationError> {
    crate::validation::write_json(&out.join(POINT_FILE), &(xi, set, done))
}
