//! Validation (the paper's section IV, Table III): a base ξ and a tuned ξ
//! played on the same held-out movement set over shared memory, compared
//! metric by metric with confidence intervals and one-tailed t-tests, and
//! written as a results folder that [`crate::report`] renders.
//!
//! # The results folder
//! - `movements.toml`: the held-out movement set;
//! - `rollouts/base/`, `rollouts/tuned/`: one CSV log per movement
//!   (columns in `docs/ROLLOUTS.md`);
//! - `nodes/`: the node programs' stderr;
//! - `report.json`: every number ([`ValidationReport`]);
//! - `report.md`, `report.html`, `figures/*.svg`: rendered from the above by
//!   [`crate::report::render`], again by `tuner report` at any time.
//!
//! # Statistics
//! Per metric, the mean and its 95 % Student-t interval for each set; a
//! one-tailed Welch test (unequal variances) and a one-tailed paired test
//! over the movements both sets have metrics for. Each test is oriented so
//! that a positive effect means *the tuned set is better*: `base − tuned`
//! for the five lower-is-better metrics, `tuned − base` for `d_ob`. The
//! per-movement objective `J_j` is compared the same way.

pub mod repro;
pub mod stats;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use shm_bridge::messages::CommandStatus;
use shm_bridge::{MovementLog, MovementSpec};

use crate::metrics::MetricProfile;
use crate::movements::GeneratorSettings;
use crate::objective::{
    Assessment, METRIC_NAMES, MovementSummary, Scales, Scoring, WEIGHTS, metric_values,
};
use crate::rollout::{Rollout, RolloutOptions, write_logs};
use crate::tuning::{
    PARAM_NAMES, TuneError, TuneResult, evaluate_config, param_index, read_history, score_logs,
    validate_xi,
};
use repro::{FileHash, Reproducibility, Seed, sha256_hex};
use stats::{SampleSummary, StatsError, TestResult};

/// Version of the `report.json` layout.
pub const REPORT_VERSION: u32 = 2;

/// Movements in the default held-out set (the paper's 50).
pub const DEFAULT_MOVEMENT_COUNT: usize = 50;

/// Seed of the default held-out set: not the training default (1), so the
/// validation never replays the movements the tuner saw.
pub const DEFAULT_MOVEMENT_SEED: u64 = 1001;

/// Units of the metrics as stored (SI, [`METRIC_NAMES`] order).
pub const METRIC_UNITS: [&str; 6] = ["m", "%", "m", "rad/m²", "1/sample", "s"];

/// Whether a larger value of each metric is better ([`METRIC_NAMES`] order).
pub const HIGHER_IS_BETTER: [bool; 6] = [true, false, false, false, false, false];

/// The name of the per-movement objective row of the comparison.
pub const OBJECTIVE_ROW: &str = "J";

/// Why a validation or a report failed. Every message names the file or
/// input and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ValidationError {
    /// Setting up or running a rollout failed, or an input file is bad.
    #[error(transparent)]
    Tune(#[from] TuneError),
    /// A folder lacks files it needs.
    #[error("{folder}: {what} is incomplete, missing: {}", missing.join(", "))]
    Missing {
        /// The folder.
        folder: PathBuf,
        /// What the folder should be (`tuning run folder`, `results folder`).
        what: &'static str,
        /// The missing files, relative to the folder.
        missing: Vec<String>,
    },
    /// The two sets were not played on the same movements.
    #[error("base and tuned were run on different movement sets: {0}")]
    DifferentMovementSets(String),
    /// A file could not be read, parsed or written.
    #[error("{path}: {detail}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// An input is unusable (the message names it).
    #[error("{0}")]
    Input(String),
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> ValidationError {
    ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

/// The valid values of each ξ component, for error messages.
pub fn valid_ranges() -> String {
    format!(
        "valid parameters: Np (integer 1..={}), Nc (integer 1..=Np), Qx, Qy, Qtheta (or Qθ), c1, c2 (each finite and > 0)",
        shm_bridge::config::HORIZON_CAPACITY
    )
}

/// Parses a ξ given on the command line as `option`: either seven
/// comma-separated numbers in [`PARAM_NAMES`] order, or `NAME=VALUE` pairs
/// (`Np=21,Nc=5,c1=7.3`), where components not named keep `start`'s value.
/// The result is checked with [`validate_xi`]; every error lists the valid
/// names and ranges.
pub fn parse_xi(text: &str, start: &[f64; 7], option: &str) -> Result<[f64; 7], TuneError> {
    let with_ranges =
        |detail: String| TuneError::InvalidXi(format!("{option}: {detail}; {}", valid_ranges()));
    let number = |name: &str, value: &str| -> Result<f64, TuneError> {
        value
            .trim()
            .parse::<f64>()
            .map_err(|_| with_ranges(format!("{name} = {:?} is not a number", value.trim())))
    };
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let mut xi = *start;
    if text.contains('=') {
        for part in parts.iter().filter(|p| !p.is_empty()) {
            let (name, value) = part
                .split_once('=')
                .ok_or_else(|| with_ranges(format!("{part:?} is not NAME=VALUE")))?;
            let i = param_index(name.trim()).map_err(|e| with_ranges(e.to_string()))?;
            xi[i] = number(PARAM_NAMES[i], value)?;
        }
    } else {
        if parts.len() != 7 {
            return Err(with_ranges(format!(
                "expected 7 comma-separated values ({}) or NAME=VALUE pairs, got {} values",
                PARAM_NAMES.join(","),
                parts.len()
            )));
        }
        for (i, part) in parts.iter().enumerate() {
            xi[i] = number(PARAM_NAMES[i], part)?;
        }
    }
    validate_xi(&xi).map_err(|e| with_ranges(e.to_string()))?;
    Ok(xi)
}

/// One parameter set to validate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamSet {
    /// ξ in [`PARAM_NAMES`] order.
    pub xi: [f64; 7],
    /// Where it came from, in words.
    pub source: String,
}

/// The SHA-256 of a movement set's content (ids, start configurations,
/// segments), independent of how its file is formatted.
pub fn movement_set_sha256(movements: &[MovementSpec]) -> String {
    // Serializing plain numbers cannot fail; serde_json writes each f64 in
    // its shortest round-trip form, so equal sets hash equal.
    sha256_hex(&serde_json::to_vec(movements).expect("movement specs serialize"))
}

/// The `[generator]` table of a movement file, if it has one.
pub fn generator_of(movement_file_text: &str) -> Option<GeneratorSettings> {
    let value: toml::Table = toml::from_str(movement_file_text).ok()?;
    value.get("generator")?.clone().try_into().ok()
}

/// A tuning run folder, read for validation.
#[derive(Clone, Debug)]
pub struct TuningRun {
    /// The folder.
    pub folder: PathBuf,
    /// Its `result.json`.
    pub result: TuneResult,
    /// The tuned ξ: the best feasible one.
    pub best_xi: [f64; 7],
    /// Its header and evaluations.
    pub history: crate::tuning::RecoveredHistory,
    /// Hash of its (training) movement set ([`movement_set_sha256`]).
    pub training_sha256: String,
    /// How its movement set was generated, if it was.
    pub training_generator: Option<GeneratorSettings>,
}

/// Reads a tuning run folder: `result.json` (the best ξ and the scales),
/// `history.jsonl` (the convergence) and `movements.toml` (the training
/// set). A missing file is named; so is a run without a feasible ξ.
pub fn load_tuning_run(
    folder: &Path,
    robot: &fixtures::RobotSpec,
    room: &fixtures::RoomSpec,
) -> Result<TuningRun, ValidationError> {
    if !folder.is_dir() {
        return Err(file_error(folder, "no such tuning run folder"));
    }
    let files = ["result.json", "history.jsonl", "movements.toml"];
    let missing: Vec<String> = files
        .iter()
        .filter(|f| !folder.join(f).is_file())
        .map(|f| (*f).to_owned())
        .collect();
    if !missing.is_empty() {
        return Err(ValidationError::Missing {
            folder: folder.to_path_buf(),
            what: "tuning run folder",
            missing,
        });
    }
    let result_path = folder.join("result.json");
    let text = std::fs::read_to_string(&result_path).map_err(|e| file_error(&result_path, e))?;
    let result: TuneResult = serde_json::from_str(&text)
        .map_err(|e| file_error(&result_path, format!("not a tuner result.json: {e}")))?;
    let best_xi = result.best_xi.ok_or_else(|| {
        file_error(
            &result_path,
            "the run found no feasible ξ, so there is no tuned set to validate (pass --params instead)",
        )
    })?;
    let history = read_history(&folder.join("history.jsonl"))?;
    let movements_path = folder.join("movements.toml");
    let text =
        std::fs::read_to_string(&movements_path).map_err(|e| file_error(&movements_path, e))?;
    let training =
        crate::movements::parse(&text, &movements_path.display().to_string(), robot, room)
            .map_err(TuneError::from)?;
    Ok(TuningRun {
        folder: folder.to_path_buf(),
        result,
        best_xi,
        history,
        training_sha256: movement_set_sha256(&training),
        training_generator: generator_of(&text),
    })
}

/// Everything a validation needs.
#[derive(Clone, Debug)]
pub struct ValidationConfig {
    /// Output folder (created; must not hold a `report.json` yet).
    pub out: PathBuf,
    /// The base ξ (the paper's baseline by default).
    pub base: ParamSet,
    /// The tuned ξ.
    pub tuned: ParamSet,
    /// The tuning run the tuned ξ came from, if any: its scales normalize J
    /// and its history is the convergence figure.
    pub tuning_run: Option<TuningRun>,
    /// The held-out movement set.
    pub movements: Vec<MovementSpec>,
    /// How it was generated (`None`: read from a file).
    pub generator: Option<GeneratorSettings>,
    /// Where it came from, in words (file path or `generated`).
    pub movements_source: String,
    /// The robot.
    pub robot: fixtures::RobotSpec,
    /// Its file (`None`: embedded).
    pub robot_path: Option<PathBuf>,
    /// The room.
    pub room: fixtures::RoomSpec,
    /// Its file (`None`: embedded).
    pub room_path: Option<PathBuf>,
    /// The controller's ESDF table file, when not the embedded one.
    pub esdf_path: Option<PathBuf>,
    /// How the rollouts run.
    pub rollout: RolloutOptions,
    /// The real-time deadline a sample's round trip is held to (s).
    pub deadline_s: f64,
    /// The command line that started this validation (the program's path
    /// first), recorded for reproduction.
    pub command_line: Vec<String>,
    /// UTC time of the run, `YYYYmmddTHHMMSSZ`.
    pub created_utc: String,
    /// How the rollouts are scored: the tuning run's, else the defaults.
    pub scoring: Scoring,
}

/// Clearance thresholds (m, sphere surface to obstacle) of the clearance
/// profile: how long each set spends within a few margins of an obstacle.
pub const CLEARANCE_THRESHOLDS: [f64; 5] = [0.0, 0.01, 0.02, 0.05, 0.10];

/// Time within one clearance threshold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClearanceShare {
    /// The threshold (m).
    pub threshold: f64,
    /// Share of all samples with the clearance at or below it (%).
    pub percent_of_time: f64,
    /// Movements with at least one such sample.
    pub movements: usize,
}

/// Counts a control engineer checks before any metric.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafetyCounts {
    /// Movements played.
    pub movements: usize,
    /// Movements that succeeded (no collision, no failed solve, all played).
    pub succeeded: usize,
    /// Samples logged.
    pub samples: usize,
    /// Samples the movements should have had.
    pub expected_samples: usize,
    /// Samples with a failed solve ([`crate::objective::is_failed_solve`]).
    pub failed_solves: usize,
    /// `100 · failed_solves / samples`.
    pub failed_solve_percent: f64,
    /// Samples whose plant → controller → plant round trip exceeded the
    /// deadline: what a real-time plant would have counted as misses.
    pub deadline_misses: usize,
    /// `100 · deadline_misses / samples`.
    pub deadline_miss_percent: f64,
    /// Misses the plant itself reported (0 in lockstep pacing).
    pub plant_deadline_misses: u64,
    /// Movements with a sphere penetrating an obstacle (exact geometry,
    /// each sphere's own radius).
    pub collision_movements: usize,
    /// Penetrating samples (final states included).
    pub collision_samples: usize,
    /// Movements where a sphere centre came closer than `r_cs` to an
    /// obstacle (the paper's constraint `sd(x) ≥ r_cs`).
    pub radius_violation_movements: usize,
    /// Samples with that violation.
    pub radius_violation_samples: usize,
    /// Smallest exact sphere-surface clearance over the set (m).
    pub min_clearance: f64,
    /// Samples per controller status code, by name.
    pub status_counts: BTreeMap<String, usize>,
    /// Time within each of [`CLEARANCE_THRESHOLDS`].
    pub clearance_profile: Vec<ClearanceShare>,
}

/// Solve and round-trip times over every sample with a command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingStats {
    /// Samples with a command.
    pub samples: usize,
    /// Mean solve time (s).
    pub solve_mean_s: f64,
    /// Median solve time (s).
    pub solve_p50_s: f64,
    /// 99th percentile (nearest rank) of the solve time (s).
    pub solve_p99_s: f64,
    /// Longest solve (s).
    pub solve_max_s: f64,
    /// 99th percentile of the round trip (s).
    pub round_trip_p99_s: f64,
    /// Longest round trip (s).
    pub round_trip_max_s: f64,
}

/// One movement of one set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MovementRecord {
    /// Metrics, outcome and failure counts.
    pub summary: MovementSummary,
    /// The movement's objective `J_j = Σ_h w_h c_h` with the report's scales.
    pub objective: Option<f64>,
    /// Samples logged.
    pub samples: usize,
    /// Round trips over the deadline.
    pub deadline_misses: usize,
    /// Penetrating samples.
    pub collision_samples: usize,
    /// Samples with a centre distance below `r_cs`.
    pub radius_violation_samples: usize,
    /// Longest solve (s).
    pub solve_max_s: f64,
}

/// What one parameter set did on the movement set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetResult {
    /// `base` or `tuned`.
    pub label: String,
    /// ξ and its source.
    pub params: ParamSet,
    /// J, constraints and mean metrics of the set.
    pub assessment: Assessment,
    /// Per movement, in the movement set's order.
    pub movements: Vec<MovementRecord>,
    /// Safety and real-time counts.
    pub safety: SafetyCounts,
    /// Solve and round-trip times.
    pub timing: TimingStats,
    /// Folder of the CSV logs, relative to the results folder.
    pub log_dir: String,
    /// [`movement_set_sha256`] of the movements this set was played on.
    pub movement_set_sha256: String,
    /// Wall time of the rollout (s).
    pub rollout_s: f64,
}

/// One row of Table III.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricComparison {
    /// Metric name ([`METRIC_NAMES`] or [`OBJECTIVE_ROW`]).
    pub name: String,
    /// Unit as stored (SI).
    pub unit: String,
    /// Weight in J (`None` for the J row).
    pub weight: Option<f64>,
    /// Whether larger is better.
    pub higher_is_better: bool,
    /// The base set's sample.
    pub base: Option<SampleSummary>,
    /// The tuned set's sample.
    pub tuned: Option<SampleSummary>,
    /// `100 · (tuned − base) / |base|` of the means.
    pub change_percent: Option<f64>,
    /// One-tailed Welch test; the effect is positive when tuned is better.
    pub welch: Option<TestResult>,
    /// Why there is no Welch test.
    pub welch_note: Option<String>,
    /// One-tailed paired test over the movements both sets have values for.
    pub paired: Option<TestResult>,
    /// Why there is no paired test.
    pub paired_note: Option<String>,
    /// Pairs in the paired test.
    pub pairs: usize,
}

/// J of both sets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectiveComparison {
    /// J of the base set.
    pub base: Option<f64>,
    /// J of the tuned set.
    pub tuned: Option<f64>,
    /// `100 · (base − tuned) / base`: positive when tuned is better.
    pub improvement_percent: Option<f64>,
    /// The weighted cost of each metric for base (they sum to J).
    pub base_weighted_costs: Option<[f64; 6]>,
    /// The same for tuned.
    pub tuned_weighted_costs: Option<[f64; 6]>,
    /// Whether each set satisfies the tuning constraints.
    pub base_feasible: bool,
    /// The same for tuned.
    pub tuned_feasible: bool,
}

/// The held-out movement set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MovementSetInfo {
    /// The file in the results folder.
    pub file: String,
    /// SHA-256 of that file's bytes.
    pub file_sha256: String,
    /// [`movement_set_sha256`] of its content.
    pub sha256: String,
    /// Where the set came from.
    pub source: String,
    /// How it was generated, if it was.
    pub generator: Option<GeneratorSettings>,
    /// The movements themselves.
    pub movements: Vec<MovementSpec>,
    /// End-effector pose `(x, y, θ)` at each movement's start.
    pub start_poses: Vec<[f64; 3]>,
    /// The tuning run's training set hash, when a run was given.
    pub training_sha256: Option<String>,
    /// Whether the set differs from the training set (`None`: no run).
    pub held_out: Option<bool>,
}

/// One obstacle seen from above.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObstacleBox {
    /// Its name.
    pub name: String,
    /// Lowest corner (m).
    pub min: [f64; 3],
    /// Highest corner (m).
    pub max: [f64; 3],
}

/// The room, for the top-view figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoomInfo {
    /// Lowest corner of the room (m).
    pub min: [f64; 3],
    /// Highest corner (m).
    pub max: [f64; 3],
    /// The obstacles.
    pub obstacles: Vec<ObstacleBox>,
}

/// How the rollouts ran.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutInfo {
    /// Parallel node pairs.
    pub workers: usize,
    /// Whether the nodes were pinned to CPUs.
    pub pinned: bool,
    /// The controller's idle mode.
    pub controller_idle: String,
    /// Sample time Ts (s).
    pub sample_time_s: f64,
    /// Deadline a round trip is held to (s).
    pub deadline_s: f64,
    /// The sphere radius `r_cs` of the radius constraint (m).
    pub sphere_radius: f64,
    /// Order in which the sets were played.
    pub order: String,
}

/// One evaluation of the tuning run, for the convergence figure.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvergencePoint {
    /// Evaluation index (0: the initial ξ).
    pub index: usize,
    /// Its J on the training set.
    pub objective: Option<f64>,
    /// Whether it was feasible.
    pub feasible: bool,
}

/// The tuning run the tuned ξ came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TuningRunInfo {
    /// Its folder, as given.
    pub folder: String,
    /// The optimizer's seed.
    pub optimizer_seed: u64,
    /// BO iterations after the initial ξ.
    pub budget: usize,
    /// Its initial ξ.
    pub initial_xi: [f64; 7],
    /// Index of the best feasible evaluation.
    pub best_index: Option<usize>,
    /// Its J on the training set.
    pub best_objective: Option<f64>,
    /// Training movements.
    pub training_movements: usize,
    /// How the training set was generated, if it was.
    pub training_generator: Option<GeneratorSettings>,
    /// Every evaluation.
    pub evaluations: Vec<ConvergencePoint>,
}

/// The content of `report.json`: every number of the report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ValidationReport {
    /// [`REPORT_VERSION`].
    pub version: u32,
    /// UTC time of the validation, `YYYYmmddTHHMMSSZ`.
    pub created_utc: String,
    /// Names of ξ's components.
    pub parameter_names: [String; 7],
    /// The base set.
    pub base: SetResult,
    /// The tuned set.
    pub tuned: SetResult,
    /// The scales of J.
    pub scales: Scales,
    /// Where the scales came from.
    pub scales_source: String,
    /// Table III, one row per metric, then the J row.
    pub comparison: Vec<MetricComparison>,
    /// J of both sets.
    pub objective: ObjectiveComparison,
    /// How the rollouts were scored.
    pub scoring: Scoring,
    /// Table III with the paper's definitions (`--metrics paper`: its
    /// metrics, set normalization, no margin), from the same rollouts; absent
    /// when the report already uses them.
    pub paper_comparison: Option<Vec<MetricComparison>>,
    /// J of both sets with the paper's definitions.
    pub paper_objective: Option<ObjectiveComparison>,
    /// The paper's scoring those two use.
    pub paper_scoring: Option<Scoring>,
    /// The movement set.
    pub movement_set: MovementSetInfo,
    /// The room.
    pub room: RoomInfo,
    /// How the rollouts ran.
    pub rollout: RolloutInfo,
    /// The tuning run, if the tuned ξ came from one.
    pub tuning_run: Option<TuningRunInfo>,
    /// Seeds, hashes, machine, build, commands.
    pub reproducibility: Reproducibility,
}

/// The per-movement objective with the given scales.
pub fn movement_objective(summary: &MovementSummary, scales: &Scales) -> Option<f64> {
    scales.movement_objective(summary)
}

fn status_name(code: u32) -> String {
    match CommandStatus::from_code(code) {
        Some(s) => format!("{s:?}"),
        None if code == u32::MAX => "NoCommand".to_owned(),
        None => format!("Unknown{code}"),
    }
}

/// The nearest-rank percentile of sorted values (`q` in 0..=1).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    sorted[rank.min(sorted.len()) - 1]
}

/// One set's rollout, before it is summarized.
struct PlayedSet<'a> {
    label: &'static str,
    params: &'a ParamSet,
    logs: Vec<MovementLog>,
    summaries: Vec<MovementSummary>,
    assessment: Assessment,
    rollout_s: f64,
}

fn set_result(
    played: PlayedSet<'_>,
    scales: &Scales,
    movements: &[MovementSpec],
    sphere_radius: f64,
    deadline_s: f64,
) -> SetResult {
    let PlayedSet {
        label,
        params,
        logs,
        summaries,
        assessment,
        rollout_s,
    } = played;
    let logs = &logs[..];
    let deadline_ns = deadline_s * 1e9;
    let mut records = Vec::with_capacity(logs.len());
    let mut status_counts = BTreeMap::new();
    let mut solves = Vec::new();
    let mut round_trips = Vec::new();
    for (log, summary) in logs.iter().zip(summaries) {
        let commanded = || log.samples.iter().filter(|s| s.status != u32::MAX);
        for s in &log.samples {
            *status_counts.entry(status_name(s.status)).or_insert(0) += 1;
        }
        solves.extend(commanded().map(|s| s.solve_cpu_time_ns as f64 * 1e-9));
        round_trips.extend(commanded().map(|s| s.round_trip_ns as f64 * 1e-9));
        let collision_samples = log.samples.iter().filter(|s| s.min_clearance < 0.0).count()
            + usize::from(log.final_min_clearance < 0.0);
        records.push(MovementRecord {
            objective: movement_objective(&summary, scales),
            samples: log.samples.len(),
            deadline_misses: commanded()
                .filter(|s| s.round_trip_ns as f64 > deadline_ns)
                .count(),
            collision_samples,
            radius_violation_samples: log
                .samples
                .iter()
                .filter(|s| s.min_centre_distance < sphere_radius)
                .count(),
            solve_max_s: commanded()
                .map(|s| s.solve_cpu_time_ns as f64 * 1e-9)
                .fold(0.0, f64::max),
            summary,
        });
    }
    solves.sort_by(f64::total_cmp);
    round_trips.sort_by(f64::total_cmp);
    let samples: usize = records.iter().map(|r| r.samples).sum();
    let percent = |k: usize| {
        if samples > 0 {
            100.0 * k as f64 / samples as f64
        } else {
            0.0
        }
    };
    let failed_solves = records.iter().map(|r| r.summary.failed_solves).sum();
    let deadline_misses = records.iter().map(|r| r.deadline_misses).sum();
    let safety = SafetyCounts {
        movements: records.len(),
        succeeded: records.iter().filter(|r| r.summary.success).count(),
        samples,
        expected_samples: movements
            .iter()
            .zip(logs)
            .map(|(m, l)| m.sample_count(l.sample_time))
            .sum(),
        failed_solves,
        failed_solve_percent: percent(failed_solves),
        deadline_misses,
        deadline_miss_percent: percent(deadline_misses),
        plant_deadline_misses: logs.iter().map(|l| u64::from(l.deadline_misses)).sum(),
        collision_movements: records.iter().filter(|r| r.collision_samples > 0).count(),
        collision_samples: records.iter().map(|r| r.collision_samples).sum(),
        radius_violation_movements: records
            .iter()
            .filter(|r| r.radius_violation_samples > 0)
            .count(),
        radius_violation_samples: records.iter().map(|r| r.radius_violation_samples).sum(),
        min_clearance: logs
            .iter()
            .map(|l| l.min_clearance)
            .fold(f64::INFINITY, f64::min),
        status_counts,
        clearance_profile: CLEARANCE_THRESHOLDS
            .iter()
            .map(|&threshold| {
                let near = |l: &MovementLog| {
                    l.samples
                        .iter()
                        .filter(|s| s.min_clearance <= threshold)
                        .count()
                };
                let total: usize = logs.iter().map(near).sum();
                ClearanceShare {
                    threshold,
                    percent_of_time: percent(total),
                    movements: logs.iter().filter(|l| near(l) > 0).count(),
                }
            })
            .collect(),
    };
    let timing = TimingStats {
        samples: solves.len(),
        solve_mean_s: if solves.is_empty() {
            f64::NAN
        } else {
            solves.iter().sum::<f64>() / solves.len() as f64
        },
        solve_p50_s: percentile(&solves, 0.5),
        solve_p99_s: percentile(&solves, 0.99),
        solve_max_s: solves.last().copied().unwrap_or(f64::NAN),
        round_trip_p99_s: percentile(&round_trips, 0.99),
        round_trip_max_s: round_trips.last().copied().unwrap_or(f64::NAN),
    };
    SetResult {
        label: label.to_owned(),
        params: params.clone(),
        assessment,
        movements: records,
        safety,
        timing,
        log_dir: format!("rollouts/{label}"),
        movement_set_sha256: movement_set_sha256(movements),
        rollout_s,
    }
}

/// Compares one quantity of the two sets, given per movement (`None`
/// where a movement has no value). `higher_is_better` orients the tests.
pub fn compare(
    name: &str,
    unit: &str,
    weight: Option<f64>,
    higher_is_better: bool,
    base: &[Option<f64>],
    tuned: &[Option<f64>],
) -> MetricComparison {
    let present = |v: &[Option<f64>]| v.iter().flatten().copied().collect::<Vec<f64>>();
    let (b, t) = (present(base), present(tuned));
    let base_summary = stats::summarize(&b).ok();
    let tuned_summary = stats::summarize(&t).ok();
    // Oriented so that a positive effect means the tuned set is better.
    let (better, worse) = if higher_is_better { (&t, &b) } else { (&b, &t) };
    let note = |e: StatsError| Some(e.to_string());
    let (welch, welch_note) = match stats::welch(better, worse) {
        Ok(r) => (Some(r), None),
        Err(e) => (None, note(e)),
    };
    let pairs: Vec<(f64, f64)> = base
        .iter()
        .zip(tuned)
        .filter_map(|(b, t)| Some(((*b)?, (*t)?)))
        .collect();
    let (pb, pt): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    let (pbetter, pworse) = if higher_is_better {
        (&pt, &pb)
    } else {
        (&pb, &pt)
    };
    let (paired, paired_note) = match stats::paired(pbetter, pworse) {
        Ok(r) => (Some(r), None),
        Err(e) => (None, note(e)),
    };
    let change_percent = match (&base_summary, &tuned_summary) {
        (Some(b), Some(t)) if b.mean != 0.0 => Some(100.0 * (t.mean - b.mean) / b.mean.abs()),
        _ => None,
    };
    MetricComparison {
        name: name.to_owned(),
        unit: unit.to_owned(),
        weight,
        higher_is_better,
        base: base_summary,
        tuned: tuned_summary,
        change_percent,
        welch,
        welch_note,
        paired,
        paired_note,
        pairs: pairs.len(),
    }
}

/// Table III from the two sets' per-movement records (same movement order).
/// With per-movement normalization the J row compares `ln J_j`, whose mean
/// is `ln J` (J is their geometric mean): its paired test is the test of
/// `J(tuned) < J(base)`.
pub fn comparison_table(
    base: &SetResult,
    tuned: &SetResult,
    normalization: crate::objective::Normalization,
) -> Vec<MetricComparison> {
    let logarithmic = normalization == crate::objective::Normalization::PerMovement;
    let metric = |set: &SetResult, h: usize| -> Vec<Option<f64>> {
        set.movements
            .iter()
            .map(|r| r.summary.metrics.as_ref().map(|m| metric_values(m)[h]))
            .collect()
    };
    let mut rows: Vec<MetricComparison> = (0..6)
        .map(|h| {
            compare(
                METRIC_NAMES[h],
                METRIC_UNITS[h],
                Some(WEIGHTS[h]),
                HIGHER_IS_BETTER[h],
                &metric(base, h),
                &metric(tuned, h),
            )
        })
        .collect();
    let objective = |set: &SetResult| {
        set.movements
            .iter()
            .map(|r| r.objective.map(|j| if logarithmic { j.ln() } else { j }))
            .collect::<Vec<_>>()
    };
    rows.push(compare(
        OBJECTIVE_ROW,
        if logarithmic { "ln" } else { "-" },
        None,
        false,
        &objective(base),
        &objective(tuned),
    ));
    rows
}

/// Hashes of the fixtures the rollouts used.
fn fixture_hashes(config: &ValidationConfig) -> Result<Vec<FileHash>, ValidationError> {
    let mut files = Vec::new();
    let hash =
        |role: &str, path: &Path| FileHash::of_file(role, path).map_err(ValidationError::Input);
    files.push(match &config.robot_path {
        Some(p) => hash("robot fixture", p)?,
        None => FileHash::of_bytes(
            "robot fixture",
            "embedded fixtures/robot.toml",
            fixtures::DEFAULT_ROBOT_TOML.as_bytes(),
        ),
    });
    files.push(match &config.room_path {
        Some(p) => hash("room fixture", p)?,
        None => FileHash::of_bytes(
            "room fixture",
            "embedded fixtures/room.toml",
            fixtures::DEFAULT_ROOM_TOML.as_bytes(),
        ),
    });
    files.push(match &config.esdf_path {
        Some(p) => hash("ESDF table (controller)", p)?,
        None => FileHash::of_bytes(
            "ESDF table (controller)",
            "embedded fixtures/room.esdf",
            fixtures::DEFAULT_ESDF_TABLE,
        ),
    });
    for name in crate::rollout::NODE_PROGRAMS {
        // The node programs actually started, so a rebuilt controller shows.
        if let Ok(path) = crate::rollout::node_binary(name, config.rollout.binary_dir.as_deref()) {
            files.push(hash(&format!("{name} program"), &path)?);
        }
    }
    Ok(files)
}

/// `args` with the value of `--flag` replaced (or the flag appended).
fn with_flag(args: &[String], flag: &str, value: &str) -> Vec<String> {
    let mut out = Vec::with_capacity(args.len() + 2);
    let mut replaced = false;
    let mut i = 0;
    while i < args.len() {
        let a = &args[i];
        if a == flag {
            out.extend([flag.to_owned(), value.to_owned()]);
            replaced = true;
            i += 2;
            continue;
        }
        if a.starts_with(&format!("{flag}=")) {
            out.push(format!("{flag}={value}"));
            replaced = true;
        } else {
            out.push(a.clone());
        }
        i += 1;
    }
    if !replaced {
        out.extend([flag.to_owned(), value.to_owned()]);
    }
    out
}

fn quoted(words: &[String]) -> String {
    words
        .iter()
        .map(|w| repro::shell_word(w))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The commands that redo this validation (into new folders, since an
/// existing report is never overwritten) and, separately, its tuning run.
fn reproduce_commands(config: &ValidationConfig) -> Vec<String> {
    let program = config
        .command_line
        .first()
        .cloned()
        .unwrap_or_else(|| "tuner".into());
    let args = config.command_line.get(1..).unwrap_or_default();
    let rerun = |p: &Path| format!("{}-rerun", p.display());
    let out = rerun(&config.out);
    let mut commands = vec![
        format!("# build in the workspace; the program below is {program}"),
        match repro::build_profile() {
            "release" => "cargo build --release --workspace".to_owned(),
            _ => "cargo build --workspace".to_owned(),
        },
    ];
    if let Ok(cwd) = std::env::current_dir() {
        commands.push(format!(
            "cd {}",
            repro::shell_word(&cwd.display().to_string())
        ));
    }
    commands.push("# the validation, into a new folder, and its report".to_owned());
    let mut validate = vec![program.clone()];
    validate.extend(with_flag(args, "--out", &out));
    commands.push(quoted(&validate));
    commands.push(quoted(&[program.clone(), "report".into(), out]));
    if let Some(run) = &config.tuning_run {
        let h = &run.history.header;
        let mut tune: Vec<String> = vec![
            program.clone(),
            "tune".into(),
            "--seed".into(),
            h.seed.to_string(),
            "--budget".into(),
            h.budget.to_string(),
            "--initial".into(),
            h.initial_xi.map(|v| v.to_string()).join(","),
            "--movements".into(),
            run.folder.join("movements.toml").display().to_string(),
            "--workers".into(),
            h.workers.to_string(),
        ];
        for p in h.space.parameters() {
            tune.extend([
                "--bound".into(),
                format!("{}={}:{}", p.name, p.lower, p.upper),
            ]);
        }
        if let Some(n) = h.settings.initial_points {
            tune.extend(["--initial-points".into(), n.to_string()]);
        }
        for (flag, path) in [("--robot", &h.robot), ("--room", &h.room)] {
            if let Some(p) = path {
                tune.extend([flag.into(), p.display().to_string()]);
            }
        }
        tune.extend(["--out".into(), rerun(&run.folder)]);
        commands.push(
            "# the tuning run itself; t_C is measured and enters J, so proposals may differ after the first evaluation whose J differs"
                .to_owned(),
        );
        commands.push(quoted(&tune));
    }
    commands
}

/// Writes `value` as pretty JSON, atomically.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), ValidationError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| file_error(path, e))?;
    fixtures::esdf_build::write_file_atomic(path, (text + "\n").as_bytes())
        .map_err(|e| file_error(path, e))
}

/// Plays both sets on the movement set, writes the results folder and
/// renders the report. Refuses an output folder that already holds a
/// report, before any rollout.
pub fn run(config: &ValidationConfig) -> Result<ValidationReport, ValidationError> {
    let report_path = config.out.join("report.json");
    if report_path.exists() {
        return Err(file_error(
            &report_path,
            "a validation report already exists here; choose another --out (or rerender it with `tuner report`)",
        ));
    }
    if config.movements.is_empty() {
        return Err(ValidationError::Input(
            "the movement set has no movements".into(),
        ));
    }
    if !(config.deadline_s.is_finite() && config.deadline_s > 0.0) {
        return Err(ValidationError::Input(format!(
            "deadline {} s must be positive",
            config.deadline_s
        )));
    }
    // A tuning run's folder holds its own movements.toml, which this would
    // overwrite with the held-out set (a later --resume would then tune on
    // the wrong movements).
    if crate::tuning::history_path(&config.out).exists() {
        return Err(file_error(
            &config.out,
            "is a tuning run's folder (it has a history.jsonl); a validation writes its own movements.toml and would overwrite the run's: choose another --out",
        ));
    }
    let base_config = validate_xi(&config.base.xi)?;
    let tuned_config = validate_xi(&config.tuned.xi)?;
    std::fs::create_dir_all(&config.out).map_err(|e| file_error(&config.out, e))?;
    let _lock = crate::tuning::lock_folder(&config.out)?;
    if report_path.exists() {
        return Err(file_error(
            &report_path,
            "a validation report already exists here; choose another --out (or rerender it with `tuner report`)",
        ));
    }
    let movements_path = config.out.join("movements.toml");
    crate::movements::save(
        &movements_path,
        &config.movements,
        config.generator.as_ref(),
    )
    .map_err(TuneError::from)?;
    let movements_bytes =
        std::fs::read(&movements_path).map_err(|e| file_error(&movements_path, e))?;

    let movements = Arc::new(config.movements.clone());
    let mut rollout = Rollout::spawn(&config.rollout).map_err(TuneError::from)?;
    // Each movement's cost is normalized by the base ξ on the same movement
    // (or the set by the base's mean): J(base) ≈ 1 on any movement set.
    let started = Instant::now();
    let (base_logs, base_summaries, scales, base_assessment) = evaluate_config(
        &mut rollout,
        &base_config,
        &movements,
        &config.robot,
        None,
        &config.scoring,
    )?;
    let base_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let (tuned_logs, tuned_summaries, _, tuned_assessment) = evaluate_config(
        &mut rollout,
        &tuned_config,
        &movements,
        &config.robot,
        Some(scales.clone()),
        &config.scoring,
    )?;
    let tuned_s = started.elapsed().as_secs_f64();
    drop(rollout);
    write_logs(&config.out.join("rollouts/base"), &base_logs).map_err(TuneError::from)?;
    write_logs(&config.out.join("rollouts/tuned"), &tuned_logs).map_err(TuneError::from)?;

    let sphere_radius = config.scoring.sphere_radius;
    // The paper's Table III from the same logs, unless that is the report's own.
    let paper_scoring = Scoring {
        computation_time: config.scoring.computation_time,
        ..Scoring::for_robot(&config.robot, MetricProfile::Paper)
    };
    let paper = if paper_scoring == config.scoring {
        None
    } else {
        let (b, paper_scales, b_assessment) =
            score_logs(&base_logs, &movements, &config.robot, None, &paper_scoring)?;
        let (t, _, t_assessment) = score_logs(
            &tuned_logs,
            &movements,
            &config.robot,
            Some(paper_scales.clone()),
            &paper_scoring,
        )?;
        let played = |label, params, logs: &[MovementLog], summaries, assessment| {
            set_result(
                PlayedSet {
                    label,
                    params,
                    logs: logs.to_vec(),
                    summaries,
                    assessment,
                    rollout_s: 0.0,
                },
                &paper_scales,
                &config.movements,
                sphere_radius,
                config.deadline_s,
            )
        };
        let pb = played("base", &config.base, &base_logs, b, b_assessment);
        let pt = played("tuned", &config.tuned, &tuned_logs, t, t_assessment);
        Some((
            comparison_table(&pb, &pt, paper_scoring.normalization),
            objective_comparison(&pb, &pt),
            paper_scoring,
        ))
    };
    let summarize_set = |played| {
        set_result(
            played,
            &scales,
            &config.movements,
            sphere_radius,
            config.deadline_s,
        )
    };
    let base = summarize_set(PlayedSet {
        label: "base",
        params: &config.base,
        logs: base_logs,
        summaries: base_summaries,
        assessment: base_assessment,
        rollout_s: base_s,
    });
    let tuned = summarize_set(PlayedSet {
        label: "tuned",
        params: &config.tuned,
        logs: tuned_logs,
        summaries: tuned_summaries,
        assessment: tuned_assessment,
        rollout_s: tuned_s,
    });
    let report = build_report(config, base, tuned, scales, paper, &movements_bytes)?;
    write_json(&report_path, &report)?;
    crate::report::render(&config.out)?;
    Ok(report)
}

/// J of both sets and their weighted costs.
pub fn objective_comparison(base: &SetResult, tuned: &SetResult) -> ObjectiveComparison {
    let (bj, tj) = (base.assessment.objective, tuned.assessment.objective);
    ObjectiveComparison {
        base: bj,
        tuned: tj,
        improvement_percent: match (bj, tj) {
            (Some(b), Some(t)) if b != 0.0 => Some(100.0 * (b - t) / b),
            _ => None,
        },
        base_weighted_costs: base.assessment.weighted_costs,
        tuned_weighted_costs: tuned.assessment.weighted_costs,
        base_feasible: base.assessment.is_feasible(),
        tuned_feasible: tuned.assessment.is_feasible(),
    }
}

type PaperTables = Option<(Vec<MetricComparison>, ObjectiveComparison, Scoring)>;

fn build_report(
    config: &ValidationConfig,
    base: SetResult,
    tuned: SetResult,
    scales: Scales,
    paper: PaperTables,
    movements_bytes: &[u8],
) -> Result<ValidationReport, ValidationError> {
    let comparison = comparison_table(&base, &tuned, scales.normalization);
    let objective = objective_comparison(&base, &tuned);
    let (paper_comparison, paper_objective, paper_scoring) = match paper {
        Some((c, o, s)) => (Some(c), Some(o), Some(s)),
        None => (None, None, None),
    };
    let sha = movement_set_sha256(&config.movements);
    let training_sha256 = config
        .tuning_run
        .as_ref()
        .map(|r| r.training_sha256.clone());
    let movement_set = MovementSetInfo {
        file: "movements.toml".into(),
        file_sha256: sha256_hex(movements_bytes),
        held_out: training_sha256.as_ref().map(|t| *t != sha),
        training_sha256,
        sha256: sha,
        source: config.movements_source.clone(),
        generator: config.generator,
        start_poses: config
            .movements
            .iter()
            .map(|m| {
                let p = controller::kinematics::ee_pose(&config.robot.model, &m.initial_q);
                [p.x, p.y, p.z]
            })
            .collect(),
        movements: config.movements.clone(),
    };
    let room = RoomInfo {
        min: config.room.bounds.min,
        max: config.room.bounds.max,
        obstacles: config
            .room
            .obstacles
            .iter()
            .map(|o| ObstacleBox {
                name: o.name.clone(),
                min: o.aabb.min,
                max: o.aabb.max,
            })
            .collect(),
    };
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    let rollout = RolloutInfo {
        workers: config.rollout.workers,
        pinned: config.rollout.pin && config.rollout.workers == 1 && cpus >= 2,
        controller_idle: config.rollout.controller_idle.clone(),
        sample_time_s: config.robot.model.sample_time,
        deadline_s: config.deadline_s,
        sphere_radius: config.scoring.sphere_radius,
        order: "every movement with base, then every movement with tuned, on the same node pair(s)"
            .into(),
    };
    let tuning_run = config.tuning_run.as_ref().map(|run| TuningRunInfo {
        folder: run.folder.display().to_string(),
        optimizer_seed: run.history.header.seed,
        budget: run.history.header.budget,
        initial_xi: run.history.header.initial_xi,
        best_index: run.result.best_index,
        best_objective: run.result.best_objective,
        training_movements: run.history.header.movement_count,
        training_generator: run.training_generator,
        evaluations: run
            .history
            .evaluations
            .iter()
            .map(|e| ConvergencePoint {
                index: e.index,
                objective: e.assessment.objective,
                feasible: e.assessment.is_feasible(),
            })
            .collect(),
    });
    let scales_source = match scales.normalization {
        crate::objective::Normalization::PerMovement => {
            "each movement's own base rollout (per-movement normalization), so J(base) ≈ 1"
                .to_owned()
        }
        crate::objective::Normalization::Set => {
            "the base set's mean over this movement set (set normalization), so J(base) ≈ 1"
                .to_owned()
        }
    };
    let mut seeds = Vec::new();
    if let Some(g) = &config.generator {
        seeds.push(Seed {
            name: "held-out movement set (generator)".into(),
            value: g.seed,
        });
    }
    if let Some(run) = &config.tuning_run {
        seeds.push(Seed {
            name: "optimizer of the tuning run".into(),
            value: run.history.header.seed,
        });
        if let Some(g) = &run.training_generator {
            seeds.push(Seed {
                name: "training movement set of the tuning run (generator)".into(),
                value: g.seed,
            });
        }
    }
    let mut files = fixture_hashes(config)?;
    files.push(FileHash::of_bytes(
        "held-out movement set",
        "movements.toml",
        movements_bytes,
    ));
    if let Some(run) = &config.tuning_run {
        for name in ["result.json", "history.jsonl", "movements.toml"] {
            files.push(
                FileHash::of_file(&format!("tuning run {name}"), &run.folder.join(name))
                    .map_err(ValidationError::Input)?,
            );
        }
    }
    let notes = vec![
        "Lockstep pacing: every metric but t_C is a deterministic function of ξ, the fixtures and the movement set, so a rerun reproduces it exactly.".to_owned(),
        "t_C, solve times, round trips and deadline misses are wall-clock measurements: they vary between runs and machines, and read high on a loaded machine or with more than one worker.".to_owned(),
    ];
    let reproducibility = repro::gather(seeds, files, reproduce_commands(config), notes);
    Ok(ValidationReport {
        version: REPORT_VERSION,
        created_utc: config.created_utc.clone(),
        parameter_names: PARAM_NAMES.map(str::to_owned),
        base,
        tuned,
        scales,
        scales_source,
        comparison,
        objective,
        scoring: config.scoring,
        paper_comparison,
        paper_objective,
        paper_scoring,
        movement_set,
        room,
        rollout,
        tuning_run,
        reproducibility,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: [f64; 7] = [25.0, 13.0, 1.0, 1.0, 1.0, 5.0, 20.0];

    #[test]
    fn named_and_positional_lists_parse() {
        let xi = parse_xi("Np=21, Nc=5,c1=7.3", &BASE, "--params").unwrap();
        assert_eq!(xi, [21.0, 5.0, 1.0, 1.0, 1.0, 7.3, 20.0]);
        let xi = parse_xi("21,5,3.047,0.62117,5.9981,7.3219,20.138", &BASE, "--params").unwrap();
        assert_eq!(xi[4], 5.9981);
        let xi = parse_xi("Qθ=2", &BASE, "--params").unwrap();
        assert_eq!(xi[4], 2.0);
    }

    #[test]
    fn bad_lists_list_the_valid_names_and_ranges() {
        for (text, needle) in [
            ("Qz=1", "\"Qz\""),
            ("Np=500", "Np = 500"),
            ("Nc=30", "Nc = 30"),
            ("c1=-1", "c1 = -1"),
            ("Qx=abc", "\"abc\""),
            ("1,2,3", "got 3 values"),
            ("Np=1,Qx", "\"Qx\" is not NAME=VALUE"),
        ] {
            let e = parse_xi(text, &BASE, "--params").unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(e.starts_with("--params: "), "{e}");
            assert!(
                e.contains("Np (integer 1..=") && e.contains("Qtheta"),
                "{e}"
            );
        }
    }

    #[test]
    fn the_movement_set_hash_follows_the_content() {
        let robot = fixtures::default_robot();
        let room = fixtures::default_room();
        let settings = GeneratorSettings {
            count: 3,
            duration_s: 2.0,
            seed: 9,
            ..GeneratorSettings::default()
        };
        let set = crate::movements::generate(&robot, &room, &settings).unwrap();
        let text = crate::movements::to_toml(&set, Some(&settings));
        let reread = crate::movements::parse(&text, "t", &robot, &room).unwrap();
        assert_eq!(movement_set_sha256(&set), movement_set_sha256(&reread));
        assert_eq!(generator_of(&text), Some(settings));
        let mut changed = set.clone();
        changed[1].initial_q[0] += 1e-9;
        assert_ne!(movement_set_sha256(&set), movement_set_sha256(&changed));
    }

    #[test]
    fn comparison_is_oriented_towards_the_tuned_set() {
        // Tuned has lower values on a lower-is-better metric: positive effect.
        let base = [Some(3.0), Some(4.0), Some(5.0), None];
        let tuned = [Some(1.0), Some(2.5), Some(2.0), Some(9.0)];
        let row = compare("f_cc", "rad/m²", Some(0.25), false, &base, &tuned);
        assert_eq!(row.pairs, 3);
        assert_eq!(row.tuned.unwrap().n, 4);
        let paired = row.paired.unwrap();
        assert!((paired.difference - 6.5 / 3.0).abs() < 1e-12);
        assert!(paired.t > 0.0 && paired.p_one_tailed < 0.05);
        let flipped = compare("d_ob", "m", Some(0.15), true, &base, &tuned);
        assert!(flipped.paired.unwrap().t < 0.0);
        // Constant samples have no test, and say why.
        let zeros = [Some(0.0), Some(0.0), Some(0.0)];
        let row = compare("t_ob", "%", Some(0.3), false, &zeros, &zeros);
        assert!(row.welch.is_none() && row.welch_note.unwrap().contains("no variance"));
        assert_eq!(row.change_percent, None);
    }

    #[test]
    fn a_flag_value_is_replaced_or_appended() {
        let args: Vec<String> = ["validate", "--out", "a", "--from=r"]
            .map(str::to_owned)
            .to_vec();
        assert_eq!(
            with_flag(&args, "--out", "b"),
            ["validate", "--out", "b", "--from=r"]
        );
        assert_eq!(
            with_flag(&args, "--from", "s"),
            ["validate", "--out", "a", "--from=s"]
        );
        assert_eq!(
            with_flag(&args[..1], "--out", "c"),
            ["validate", "--out", "c"]
        );
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v[..1], 0.99), 1.0);
        assert!(percentile(&[], 0.5).is_nan());
    }
}
