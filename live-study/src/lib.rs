//! Live driving and the user study. `tuner live`: shared control in the browser. The real `plant-node`
//! (real-time, `--live-input`) and `controller-node` run over shared memory
//! at the robot's Ts; a page served by this program shows the room, the
//! robot and the controller, and sends the user's gamepad, keyboard or mouse
//! input, which reaches the plant only as the reference of the controller:
//! the command the plant applies is always the controller's. With a study
//! plan it runs the paper's user study, blinded, and records every trial
//! ([`user_study`], which also reads a study folder back into Table IV).
//!
//! - [`session`]: the robot and its session (input board, state monitor,
//!   controller switching, trials, latency and deadline figures);
//! - `robot`: the thread that owns the node processes;
//! - `views`: what the page is sent;
//! - [`server`]: the HTTP page and the WebSocket, access control;
//! - `page/`: the page itself, embedded in the binary (no network needed).

mod recorder;
mod robot;
pub mod server;
pub mod session;
pub mod user_study;
mod views;

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::user_study::{StudyControllers, StudyPlan};

/// A page's input that is not refreshed within this long is taken as
/// released: the reference drops to zero and the robot comes to rest.
pub const INPUT_STALL: std::time::Duration = std::time::Duration::from_millis(250);

/// What `tuner live` runs.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    /// Address the page is served on.
    pub bind: SocketAddr,
    /// Access token the page must present; required (and generated when
    /// absent) unless `bind` is a loopback address.
    pub token: Option<String>,
    /// The robot.
    pub robot: fixtures::RobotSpec,
    /// The room.
    pub room: fixtures::RoomSpec,
    /// The robot fixture file given to the nodes, if not the embedded one.
    pub robot_path: Option<PathBuf>,
    /// The room fixture file given to the plant, if not the embedded one.
    pub room_path: Option<PathBuf>,
    /// The base and tuned ξ.
    pub controllers: StudyControllers,
    /// The points of a multi-objective run's front (`tuner live --front`)
    /// that free driving can switch among; empty without a front.
    pub front: Vec<FrontChoice>,
    /// The study, when trials are run.
    pub study: Option<StudySetup>,
    /// Directory of the node programs.
    pub node_dir: Option<PathBuf>,
    /// Where the nodes' stderr goes (`plant-node.log`, `controller-node.log`).
    pub log_dir: Option<PathBuf>,
}

/// One point of a Pareto front, as free driving offers it.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontChoice {
    /// Its number in the front (`tuner pick --index`).
    pub point: usize,
    /// What the page shows: its number and objective values.
    pub label: String,
    /// Its ξ.
    pub xi: autotune::xi::Xi,
}

/// A study to run: its plan and the folder the trials go to.
#[derive(Clone, Debug)]
pub struct StudySetup {
    /// The plan.
    pub plan: StudyPlan,
    /// The study folder (`study.json`, `trials/`).
    pub folder: PathBuf,
}

/// Why the live session could not run.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The live session's shared memory or threads failed.
    #[error("live session: {0}")]
    Robot(String),
    /// The node programs could not be started or failed.
    #[error("live session: {0}")]
    Nodes(#[from] shm_bridge::driver::DriverError),
    /// The server could not bind or serve.
    #[error("live server on {addr}: {detail}")]
    Server {
        /// The address.
        addr: SocketAddr,
        /// What went wrong.
        detail: String,
    },
    /// Recording a trial failed.
    #[error(transparent)]
    Study(#[from] crate::user_study::StudyError),
}

/// The figures of a session so far, as `GET /api/stats` returns them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SessionStats {
    /// Seconds since the session started.
    pub uptime_s: f64,
    /// Movements played to their end.
    pub movements: usize,
    /// Samples the plant played.
    pub samples: usize,
    /// Samples whose command missed the plant's real-time deadline.
    pub deadline_misses: usize,
    /// Samples the controller answered with a failed solve (the
    /// validation's definition, `autotune::objective::is_failed_solve`).
    pub failed_solves: usize,
    /// Samples answered with the time budget's fallback command.
    pub fallback_solves: usize,
    /// Input changes whose answering command was observed.
    pub latency_samples: usize,
    /// Median latency from an input reaching the server to the command
    /// answering the first state that carries it (ms).
    pub latency_median_ms: Option<f64>,
    /// Its 99th percentile (ms).
    pub latency_p99_ms: Option<f64>,
    /// Its largest value (ms).
    pub latency_max_ms: Option<f64>,
    /// Inputs from pages refused as non-finite or beyond the joystick limits.
    pub refused_inputs: usize,
    /// Times the page's input stalled (no message for 250 ms) and the
    /// reference was set to zero.
    pub input_stalls: usize,
    /// Frame rates the pages reported (frames per second), median.
    pub page_fps_median: Option<f64>,
    /// Frame rate reports received.
    pub page_fps_reports: usize,
    /// Times the node pair was restarted after one of them died.
    pub node_restarts: usize,
}
