//! The files of a study folder: the manifest, and per trial its record, its
//! log and the user's joystick trace.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shm_bridge::MovementLog;

use super::error::StudyError;
use super::plan::{ControllerRole, StudyPlan};
use autotune::xi::Xi;

/// Version of `study.json` and `trial.json`.
pub const RECORD_VERSION: u32 = 1;
/// The manifest at the folder's root.
pub const MANIFEST_FILE: &str = "study.json";
/// The folder of the trials, one sub-folder per participant.
pub const TRIALS_DIR: &str = "trials";
/// A trial's record.
pub const TRIAL_FILE: &str = "trial.json";
/// A trial's log: every sample, in the columns of `autotune::rollout::CSV_COLUMNS`.
pub const LOG_FILE: &str = "log.csv";
/// A trial's joystick trace, `t,vx,vy,omega` (s, m/s, m/s, rad/s).
pub const JOYSTICK_FILE: &str = "joystick.csv";

/// The two controllers of a study.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyControllers {
    /// The base ξ `(Np, Nc, Qx, Qy, Qθ, c1, c2)`.
    pub base: Xi,
    /// The tuned ξ.
    pub tuned: Xi,
    /// Where the tuned ξ came from: a tuning run's folder, `--params`, or a
    /// front point (`--compare`).
    pub tuned_source: String,
    /// Where the base ξ came from: the paper's baseline, `--base`, or a
    /// front point (`--compare`). Studies recorded before it read as
    /// [`DEFAULT_BASE_SOURCE`].
    #[serde(default = "default_base_source")]
    pub base_source: String,
}

/// The base ξ's source when neither `--base` nor `--compare` names one.
pub const DEFAULT_BASE_SOURCE: &str = "the paper's baseline ξ";

fn default_base_source() -> String {
    DEFAULT_BASE_SOURCE.to_owned()
}

impl StudyControllers {
    /// The ξ a role stands for.
    pub fn params(&self, role: ControllerRole) -> Xi {
        match role {
            ControllerRole::Base => self.base,
            ControllerRole::Tuned => self.tuned,
        }
    }
}

/// `study.json`: what every trial of the folder was run with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyManifest {
    /// [`RECORD_VERSION`].
    pub version: u32,
    /// When the study folder was created (UTC).
    pub created_utc: String,
    /// The plan.
    pub plan: StudyPlan,
    /// The controllers behind the labels.
    pub controllers: StudyControllers,
    /// The robot fixture's label (file or embedded).
    pub robot: String,
    /// The room fixture's label.
    pub room: String,
    /// The robot's sample time (s).
    pub sample_time_s: f64,
    /// The collision spheres' smallest radius (m), for radius violations.
    pub sphere_radius_m: f64,
}

/// How a trial ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "detail")]
pub enum TrialOutcome {
    /// The isocentre entered the goal region.
    Reached,
    /// The time limit passed first.
    TimeLimit,
    /// The experimenter or a fault ended it (the reason).
    Aborted(String),
}

/// `trial.json`: one trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// [`RECORD_VERSION`].
    pub version: u32,
    /// The participant's id.
    pub participant: String,
    /// Position in the participant's order, from 0.
    pub index: usize,
    /// The goal's name.
    pub goal: String,
    /// The label shown, `"A"` or `"B"`.
    pub label: String,
    /// The controller behind it.
    pub role: ControllerRole,
    /// Its ξ.
    pub params: Xi,
    /// How the trial ended.
    pub outcome: TrialOutcome,
    /// From the first sample to the goal (s), when reached.
    pub time_to_goal_s: Option<f64>,
    /// Samples played.
    pub samples: usize,
    /// When the trial started (UTC).
    pub started_utc: String,
    /// The plant's outcome of the movement (`Completed`, `Collision`, ...).
    pub movement_outcome: String,
    /// Joint positions after the last sample.
    #[serde(default)]
    pub final_q: Option<[f64; 3]>,
    /// Exact clearance of the final configuration (m).
    #[serde(default)]
    pub final_min_clearance: Option<f64>,
    /// Samples whose command missed the plant's deadline, as the plant counted them.
    #[serde(default)]
    pub deadline_misses: Option<u32>,
    /// Commands the plant refused as non-finite.
    #[serde(default)]
    pub rejected_commands: Option<u32>,
    /// Commands the plant clamped to the velocity limits.
    #[serde(default)]
    pub clamped_commands: Option<u32>,
}

/// `trials/<participant>/<NN>-<goal slug>-<label>` of `folder`.
pub fn trial_dir(folder: &Path, plan: &StudyPlan, record: &TrialRecord, goal: usize) -> PathBuf {
    folder
        .join(TRIALS_DIR)
        .join(&record.participant)
        .join(format!(
            "{:02}-{}-{}",
            record.index,
            plan.goal_slug(goal),
            record.label
        ))
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> StudyError {
    StudyError::File {
        path: path.to_owned(),
        detail: e.to_string(),
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), StudyError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| file_error(path, e))?;
    fixtures::esdf_build::write_file_atomic(path, (text + "\n").as_bytes())
        .map_err(|e| file_error(path, e))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, StudyError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_error(path, e))?;
    serde_json::from_str(&text).map_err(|e| StudyError::Invalid {
        path: path.to_owned(),
        problem: e.to_string(),
    })
}

/// Writes `study.json` into `folder`, creating it.
pub fn write_manifest(folder: &Path, manifest: &StudyManifest) -> Result<(), StudyError> {
    std::fs::create_dir_all(folder).map_err(|e| file_error(folder, e))?;
    write_json(&folder.join(MANIFEST_FILE), manifest)
}

/// Reads `study.json` of `folder`.
pub fn read_manifest(folder: &Path) -> Result<StudyManifest, StudyError> {
    let path = folder.join(MANIFEST_FILE);
    let manifest: StudyManifest = read_json(&path)?;
    if manifest.version != RECORD_VERSION {
        return Err(StudyError::Invalid {
            path,
            problem: format!(
                "version {} where this tuner reads {RECORD_VERSION}",
                manifest.version
            ),
        });
    }
    Ok(manifest)
}

/// Writes the user's reference of `log` as `t,vx,vy,omega`.
pub fn write_joystick_csv(path: &Path, log: &MovementLog) -> Result<(), StudyError> {
    let mut writer = csv::Writer::from_path(path).map_err(|e| file_error(path, e))?;
    writer
        .write_record(["t", "vx", "vy", "omega"])
        .map_err(|e| file_error(path, e))?;
    for s in &log.samples {
        let [vx, vy, omega] = s.reference_velocity;
        writer
            .write_record([s.time_s, vx, vy, omega].map(|v| v.to_string()))
            .map_err(|e| file_error(path, e))?;
    }
    writer.flush().map_err(|e| file_error(path, e))
}

/// Writes a finished trial: its record, log and joystick trace, into a new
/// folder (an existing one is refused, so nothing recorded is overwritten).
/// Returns the folder.
pub fn write_trial(
    folder: &Path,
    plan: &StudyPlan,
    goal: usize,
    record: &TrialRecord,
    log: &MovementLog,
) -> Result<PathBuf, StudyError> {
    let dir = trial_dir(folder, plan, record, goal);
    if dir.exists() {
        return Err(StudyError::Invalid {
            path: dir,
            problem: "this trial was recorded already; it is kept as it is".into(),
        });
    }
    write_trial_files(&dir, record, log)?;
    Ok(dir)
}

/// Writes a trial's log, joystick trace and record (last: a folder with
/// `trial.json` is complete) into `dir`, creating it; files already in
/// `dir` are replaced.
pub fn write_trial_files(
    dir: &Path,
    record: &TrialRecord,
    log: &MovementLog,
) -> Result<(), StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| file_error(dir, e))?;
    autotune::rollout::write_log_csv(&dir.join(LOG_FILE), log)
        .map_err(|e| file_error(&dir.join(LOG_FILE), e))?;
    write_joystick_csv(&dir.join(JOYSTICK_FILE), log)?;
    write_json(&dir.join(TRIAL_FILE), record)
}

/// Every complete trial under `folder` (those with a `trial.json`), by
/// participant and index, with its folder.
pub fn read_trials(folder: &Path) -> Result<Vec<(PathBuf, TrialRecord)>, StudyError> {
    let root = folder.join(TRIALS_DIR);
    let mut trials = Vec::new();
    let participants = match std::fs::read_dir(&root) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(trials),
        Err(e) => return Err(file_error(&root, e)),
    };
    for participant in participants.flatten() {
        let Ok(entries) = std::fs::read_dir(participant.path()) else {
            continue;
        };
        for trial in entries.flatten() {
            let path = trial.path().join(TRIAL_FILE);
            if !path.is_file() {
                continue;
            }
            let record: TrialRecord = read_json(&path)?;
            if record.version != RECORD_VERSION {
                return Err(StudyError::Invalid {
                    path,
                    problem: format!(
                        "version {} where this tuner reads {RECORD_VERSION}",
                        record.version
                    ),
                });
            }
            trials.push((trial.path(), record));
        }
    }
    trials.sort_by(|a, b| {
        (a.1.participant.as_str(), a.1.index).cmp(&(b.1.participant.as_str(), b.1.index))
    });
    Ok(trials)
}
