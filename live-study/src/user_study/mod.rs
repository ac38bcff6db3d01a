//! The paper's user study (section IV-B) as files: the study plan (goals as
//! start/target pairs, the seeded order of every participant's trials, the
//! blinded A/B labels) and the record of each trial as `tuner live` writes
//! it and `tuner live-report` reads it. The live session itself is
//! `tuner live` (in the `tuner` program); the report is `tuner live-report`.
//!
//! # Folder layout
//! ```text
//! <study folder>/
//!   study.json                      the plan and both controllers (StudyManifest)
//!   trials/<participant>/<NN>-<goal slug>-<A|B>/
//!     trial.json                    what the trial was and how it ended (TrialRecord)
//!     log.csv                       every sample, the rollouts' columns
//!     joystick.csv                  the user's input, t,vx,vy,omega: `tuner movements import` reads it
//! ```

mod error;
mod plan;
mod record;
pub mod report;

pub use plan::{
    ControllerRole, DEFAULT_PLAN_TOML, Goal, StudyPlan, TrialSlot, load_plan, parse_plan,
    participant_schedule, validate_participant_id,
};
pub use record::{
    DEFAULT_BASE_SOURCE, JOYSTICK_FILE, LOG_FILE, MANIFEST_FILE, RECORD_VERSION, StudyControllers,
    StudyManifest, TRIAL_FILE, TRIALS_DIR, TrialOutcome, TrialRecord, read_manifest, read_trials,
    trial_dir, write_joystick_csv, write_manifest, write_trial, write_trial_files,
};

pub use error::StudyError;
