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

mod records;
pub mod stats;
mod table;

pub use records::{
    CLEARANCE_THRESHOLDS, ClearanceShare, ConvergencePoint, HIGHER_IS_BETTER, METRIC_LEGEND,
    METRIC_UNITS, MetricComparison, MovementRecord, MovementSetInfo, OBJECTIVE_ROW,
    ObjectiveComparison, ObstacleBox, ParamSet, RolloutInfo, RoomInfo, SafetyCounts, SetResult,
    TimingStats, TuningRunInfo, ValidationReport,
};
pub use table::{compare, comparison_table, objective_comparison};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;
use shm_bridge::messages::CommandStatus;
use shm_bridge::{MovementLog, MovementSpec};

use crate::metrics::MetricProfile;
use crate::movements::GeneratorSettings;
use crate::objective::{Assessment, MovementSummary, Scales, Scoring};
use crate::repro::{self, FileHash, Seed, sha256_hex};
use crate::rollout::{Rollout, RolloutOptions, write_logs};
use crate::tuning::{TuneError, TuneResult, evaluate_config, read_history, score_logs};
use crate::xi::Xi;

/// Version of the `report.json` layout.
pub const REPORT_VERSION: u32 = 2;

/// Movements in the default held-out set (the paper's 50).
pub const DEFAULT_MOVEMENT_COUNT: usize = 50;

/// Seed of the default held-out set: not the training default (1), so the
/// validation never replays the movements the tuner saw.
pub const DEFAULT_MOVEMENT_SEED: u64 = 1001;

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
    pub best_xi: Xi,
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
    let best_xi = match (result.best_xi, &result.objectives) {
        (Some(xi), _) => xi,
        (None, Some(objectives)) => {
            return Err(file_error(
                &result_path,
                format!(
                    "a multi-objective run ({objectives}) has a front, not one best ξ: pick a point first with `tuner pick {} --index K` or `--rule \"...\"` (its front.csv lists them), or pass --params",
                    folder.display()
                ),
            ));
        }
        (None, None) => {
            return Err(file_error(
                &result_path,
                "the run found no feasible ξ, so there is no tuned set to validate (pass --params instead)",
            ));
        }
    };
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

/// Hashes of the fixtures the rollouts used.
fn fixture_hashes(config: &ValidationConfig) -> Result<Vec<FileHash>, ValidationError> {
    let mut files = Vec::new();
    let hash =
        |role: &str, path: &Path| FileHash::of_file(role, path).map_err(|e| file_error(path, e));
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
    let mut validate_args = with_flag(args, "--out", &out);
    // Named explicitly: without `--from` a later `validate` would take
    // whatever run is newest by then.
    if let Some(run) = &config.tuning_run {
        validate_args = with_flag(&validate_args, "--from", &run.folder.display().to_string());
    }
    validate.extend(validate_args);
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
            h.initial_xi.to_exact_list(),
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

/// The base ξ played on a validation's movement set, for comparing
/// several tuned ξ with it (the points of a front) without playing it
/// again for each ([`run_against`]).
#[derive(Clone, Debug)]
pub struct BaseRollout {
    /// The logs, in movement order.
    pub logs: Vec<MovementLog>,
    /// Their summaries.
    pub summaries: Vec<MovementSummary>,
    /// The scales the base sets (J(base) ≈ 1).
    pub scales: Scales,
    /// Its assessment.
    pub assessment: Assessment,
    /// Wall time of its rollout (s).
    pub rollout_s: f64,
}

/// Plays `config`'s base ξ on its movements.
pub fn play_base(config: &ValidationConfig) -> Result<BaseRollout, ValidationError> {
    let base_config = config.base.xi.validate().map_err(TuneError::from)?;
    let movements = Arc::new(config.movements.clone());
    let mut rollout = Rollout::spawn(&config.rollout).map_err(TuneError::from)?;
    play_base_on(&mut rollout, config, &base_config, &movements)
}

/// Plays the base ξ (`base_config`) on `movements` with `rollout`.
fn play_base_on(
    rollout: &mut Rollout,
    config: &ValidationConfig,
    base_config: &shm_bridge::ControllerConfig,
    movements: &Arc<Vec<MovementSpec>>,
) -> Result<BaseRollout, ValidationError> {
    let started = Instant::now();
    let (logs, summaries, scales, assessment) = evaluate_config(
        rollout,
        base_config,
        movements,
        &config.robot,
        None,
        &config.scoring,
    )?;
    Ok(BaseRollout {
        logs,
        summaries,
        scales,
        assessment,
        rollout_s: started.elapsed().as_secs_f64(),
    })
}

/// Plays both sets on the movement set, writes the results folder and
/// renders the report. Refuses an output folder that already holds a
/// report, before any rollout.
pub fn run(config: &ValidationConfig) -> Result<ValidationReport, ValidationError> {
    run_against(config, None).map(|(report, _)| report)
}

/// [`run`], with the base's rollout given when it was played already
/// ([`play_base`]: it must be of `config`'s base ξ and movements, which is
/// checked by its movement ids); also returns the tuned set's logs.
pub fn run_against(
    config: &ValidationConfig,
    played_base: Option<&BaseRollout>,
) -> Result<(ValidationReport, Vec<MovementLog>), ValidationError> {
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
    let base_config = config.base.xi.validate().map_err(TuneError::from)?;
    let tuned_config = config.tuned.xi.validate().map_err(TuneError::from)?;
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
    let load_at_start = repro::load_average();
    let cpu_at_start = repro::CpuSample::now();
    let mut rollout = Rollout::spawn(&config.rollout).map_err(TuneError::from)?;
    // Each movement's cost is normalized by the base ξ on the same movement
    // (or the set by the base's mean): J(base) ≈ 1 on any movement set.
    let base_played = match played_base {
        Some(base) => {
            let ids = |logs: &[MovementLog]| logs.iter().map(|l| l.movement_id).collect::<Vec<_>>();
            let wanted: Vec<u32> = config.movements.iter().map(|m| m.id).collect();
            if ids(&base.logs) != wanted {
                return Err(ValidationError::DifferentMovementSets(
                    "the base rollout given was played on other movements".into(),
                ));
            }
            base.clone()
        }
        None => play_base_on(&mut rollout, config, &base_config, &movements)?,
    };
    let BaseRollout {
        logs: base_logs,
        summaries: base_summaries,
        scales,
        assessment: base_assessment,
        rollout_s: base_s,
    } = base_played;
    // Each controller's rollout is long: say where the run is, also
    // without a terminal.
    tracing::info!(
        "validate: base ξ played on {} movements in {base_s:.1} s; now the tuned ξ",
        config.movements.len()
    );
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
    tracing::info!("validate: tuned ξ played in {tuned_s:.1} s; writing the report");
    drop(rollout);
    let load_average = load_at_start
        .zip(repro::load_average())
        .map(|(a, b)| [a, b]);
    // After the nodes have stopped, so that their time counts as this run's.
    let other_work_cpus = cpu_at_start.and_then(|s| s.other_work_since());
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
    let tuned_logs_kept = tuned_logs.clone();
    let tuned = summarize_set(PlayedSet {
        label: "tuned",
        params: &config.tuned,
        logs: tuned_logs,
        summaries: tuned_summaries,
        assessment: tuned_assessment,
        rollout_s: tuned_s,
    });
    let mut report = build_report(config, base, tuned, scales, paper, &movements_bytes)?;
    report.reproducibility.load_average = load_average;
    report.reproducibility.other_work_cpus = other_work_cpus;
    write_json(&report_path, &report)?;
    Ok((report, tuned_logs_kept))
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
            let path = run.folder.join(name);
            files.push(
                FileHash::of_file(&format!("tuning run {name}"), &path)
                    .map_err(|e| file_error(&path, e))?,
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
        parameter_names: Xi::NAMES.map(str::to_owned),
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
mod tests;
