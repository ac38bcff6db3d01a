//! What the live page is sent: the scene once, then states, statuses and
//! notices, as JSON text messages.

use serde::Serialize;
use shm_bridge::messages::CommandStatus;

use super::{INPUT_STALL, LiveOptions};

/// What the session tells the pages, as JSON text messages.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub(super) enum Event<'a> {
    State(&'a Telemetry),
    Status(&'a StatusView),
    Notice { level: &'static str, text: String },
}

/// One sphere as the page draws it.
#[derive(Clone, Debug, Serialize)]
pub(super) struct SphereView {
    pub(super) centre: [f64; 3],
    pub(super) radius: f64,
    /// Exact clearance of the sphere's surface (m).
    pub(super) clearance: f64,
}

/// One sample as the page shows it.
#[derive(Clone, Debug, Serialize)]
pub struct Telemetry {
    pub(super) movement_id: u32,
    pub(super) time_s: f64,
    pub(super) q: [f64; 3],
    pub(super) q_dot: [f64; 3],
    pub(super) ee: [f64; 3],
    /// The user's reference the plant is playing.
    pub(super) reference: [f64; 3],
    /// The end effector's realized velocity, J(q)·q̇.
    pub(super) ee_velocity: [f64; 3],
    pub(super) spheres: Vec<SphereView>,
    pub(super) min_clearance: f64,
    /// The controller's answer to the latest state it answered.
    pub(super) status: &'static str,
    pub(super) solve_ms: f64,
    pub(super) sqp_iterations: u32,
    pub(super) moving: bool,
}

/// The session's mode as the page shows it; never names the controller
/// behind a trial's label.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StatusView {
    /// `idle`, `drive` or `trial`.
    pub(super) mode: &'static str,
    /// The controller shown: `base`, `tuned`, `custom`, `front point K`, or
    /// the trial's label.
    pub(super) controller: String,
    /// The participant, in a study.
    pub(super) participant: Option<String>,
    /// Trials done and in all, for the participant.
    pub(super) trials_done: usize,
    /// Trials in the participant's schedule.
    pub(super) trials_total: usize,
    /// The running or next trial: its index, goal and label.
    pub(super) trial: Option<TrialView>,
    /// Whether the live session runs a study.
    pub(super) study: bool,
    /// The outcome of the last trial, e.g. "reached in 12.3 s".
    pub(super) last_result: Option<String>,
    /// What needs the experimenter's attention until resolved: unsaved
    /// trials, node restarts.
    pub(super) problems: Vec<String>,
}

/// A trial as the page shows it.
#[derive(Clone, Debug, Serialize)]
pub(super) struct TrialView {
    pub(super) index: usize,
    pub(super) goal: String,
    pub(super) target: [f64; 2],
    pub(super) radius: f64,
    pub(super) label: String,
    pub(super) running: bool,
}

/// The scene every page draws: room, spheres, limits, goals, and the front
/// points to drive, if any.
pub(super) fn scene_json(options: &LiveOptions) -> String {
    #[derive(Serialize)]
    struct Obstacle<'a> {
        name: &'a str,
        min: [f64; 3],
        max: [f64; 3],
    }
    #[derive(Serialize)]
    struct Goal<'a> {
        name: &'a str,
        target: [f64; 2],
        radius: f64,
    }
    #[derive(Serialize)]
    struct FrontPoint<'a> {
        point: usize,
        label: &'a str,
    }
    #[derive(Serialize)]
    struct Scene<'a> {
        r#type: &'static str,
        room_min: [f64; 3],
        room_max: [f64; 3],
        obstacles: Vec<Obstacle<'a>>,
        sample_time_s: f64,
        linear_speed_max: f64,
        angular_speed_max: f64,
        goals: Vec<Goal<'a>>,
        study: bool,
        stall_ms: u128,
        /// The front points free driving may switch among (by position).
        front: Vec<FrontPoint<'a>>,
    }
    let room = &options.room;
    let scene = Scene {
        r#type: "scene",
        room_min: room.bounds.min,
        room_max: room.bounds.max,
        obstacles: room
            .obstacles
            .iter()
            .map(|o| Obstacle {
                name: &o.name,
                min: o.aabb.min,
                max: o.aabb.max,
            })
            .collect(),
        sample_time_s: options.robot.model.sample_time,
        linear_speed_max: options.robot.joystick.linear_speed_max,
        angular_speed_max: options.robot.joystick.angular_speed_max,
        goals: options
            .study
            .iter()
            .flat_map(|s| &s.plan.goals)
            .map(|g| Goal {
                name: &g.name,
                target: g.target,
                radius: g.radius,
            })
            .collect(),
        study: options.study.is_some(),
        stall_ms: INPUT_STALL.as_millis(),
        front: options
            .front
            .iter()
            .map(|c| FrontPoint {
                point: c.point,
                label: &c.label,
            })
            .collect(),
    };
    serde_json::to_string(&scene).unwrap_or_default()
}

pub(super) fn status_name(code: u32) -> &'static str {
    match CommandStatus::from_code(code) {
        Some(CommandStatus::Converged) => "converged",
        Some(CommandStatus::IterationLimit) => "iteration limit",
        Some(CommandStatus::SolverFailed) => "solver failed",
        Some(CommandStatus::InvalidState) => "invalid state",
        Some(CommandStatus::NotConfigured) => "not configured",
        Some(CommandStatus::TimeBudget) => "time budget",
        Some(CommandStatus::LineSearchFailure) => "line search failure",
        Some(CommandStatus::BudgetFallback) => "budget fallback",
        None => "unknown",
    }
}
