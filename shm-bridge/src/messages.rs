//! Fixed-layout messages exchanged over iceoryx2, one `#[repr(C)]` type per
//! message with a versioned iceoryx2 type name. The configuration request
//! is [`ControllerConfig`](crate::ControllerConfig) itself (`ConfigRequest.v2`).
//!
//! The type name, size and alignment are checked by iceoryx2 when a service
//! is opened, so a process built against another layout version is refused
//! before it can read a byte. A change of layout therefore bumps the `.vN`
//! suffix. Byte offsets are pinned by the tests at the bottom of this file and
//! written out in `PROTOCOL.md`.

use iceoryx2::prelude::ZeroCopySend;

/// `PlantState::flags` bit: the first sample of a movement. The controller
/// resets its command history and warm start on it, and stops accepting new
/// configurations until [`FLAG_MOVEMENT_END`].
pub const FLAG_MOVEMENT_START: u32 = 1 << 0;
/// `PlantState::flags` bit: the movement is over; this state carries the final
/// configuration and asks for no command.
pub const FLAG_MOVEMENT_END: u32 = 1 << 1;
/// `PlantState::flags` bit: real-time mode, so the command for this state is
/// expected before the plant's deadline (informational for the controller).
pub const FLAG_REAL_TIME: u32 = 1 << 2;
/// `PlantState::flags` bit: at least one sphere of this configuration
/// penetrates an obstacle (exact geometry).
pub const FLAG_COLLISION: u32 = 1 << 3;
/// `PlantState::flags` bit: the plant held the previous command for this
/// sample because the controller missed the deadline.
pub const FLAG_HELD_COMMAND: u32 = 1 << 4;

/// The plant's state at one sample, published by `plant-node`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("PlantState.v1")]
pub struct PlantState {
    /// Sample sequence number, increasing by one per published state over the
    /// plant's whole run (not reset per movement), so a late command for an
    /// earlier state can never be taken for the current one.
    pub sequence: u64,
    /// Sample time within the movement, `k · Ts` (s).
    pub time_s: f64,
    /// Joint positions q1 (m), q2, q3 (rad).
    pub q: [f64; 3],
    /// Joint velocities the plant is moving with, q̇ (m/s, rad/s).
    pub q_dot: [f64; 3],
    /// The user's reference end-effector velocity ẋ_d: ẋ, ẏ (m/s), θ̇ (rad/s).
    pub reference_velocity: [f64; 3],
    /// Identifier of the movement being played.
    pub movement_id: u32,
    /// `FLAG_*` bits.
    pub flags: u32,
}

/// Outcome class of one controller sample, carried in [`JointCommand::status`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum CommandStatus {
    /// The solver converged; `u` is its first input.
    Converged = 0,
    /// The solver stopped at its SQP iteration cap; `u` is its best iterate,
    /// inside the hard limits.
    IterationLimit = 1,
    /// A QP subproblem failed; `u` is the best iterate so far, inside the
    /// hard limits (the previous command one acceleration step slower where
    /// the first QP failed while moving without a plan).
    SolverFailed = 2,
    /// The controller refused the state (non-finite, outside the limits, a
    /// sphere inside an obstacle or outside the ESDF) and `u` is its
    /// documented safe command: the previous command slowed by one
    /// acceleration step.
    InvalidState = 3,
    /// No controller is configured (should not happen: the node starts with
    /// the baseline). `u` is zero.
    NotConfigured = 4,
    /// The solver stopped because one more iteration would exceed its time
    /// budget; `u` is its best iterate.
    TimeBudget = 5,
    /// The line search found no decrease (or only poor steps with the
    /// damping at its cap); `u` is the best iterate.
    LineSearchFailure = 6,
    /// The time budget ran out in the solver's first QP; `u` is the answer
    /// that needs none: zero at rest, else the last plan advanced by one
    /// sample (never twice in a row), else the previous command one
    /// acceleration step slower per joint (braking).
    BudgetFallback = 7,
}

impl CommandStatus {
    /// The status for a wire code, or `None` for an unknown code.
    pub fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => CommandStatus::Converged,
            1 => CommandStatus::IterationLimit,
            2 => CommandStatus::SolverFailed,
            3 => CommandStatus::InvalidState,
            4 => CommandStatus::NotConfigured,
            5 => CommandStatus::TimeBudget,
            6 => CommandStatus::LineSearchFailure,
            7 => CommandStatus::BudgetFallback,
            _ => return None,
        })
    }
}

/// The controller's reply to one [`PlantState`], published by
/// `controller-node`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("JointCommand.v2")]
pub struct JointCommand {
    /// The [`PlantState::sequence`] this command answers.
    pub sequence: u64,
    /// Commanded joint velocities u (m/s, rad/s).
    pub u: [f64; 3],
    /// Wall-clock time of the solve alone, from a monotonic clock (ns).
    pub solve_time_ns: u64,
    /// CPU time the controller's thread spent in the solve (ns), from the
    /// thread's CPU clock: the wall time less any time the thread was
    /// preempted. The tuner's t_C is its mean.
    pub solve_cpu_time_ns: u64,
    /// Largest violation of any constraint by the solution (0 when feasible).
    pub max_constraint_violation: f64,
    /// A [`CommandStatus`] code.
    pub status: u32,
    /// SQP iterations of this solve.
    pub sqp_iterations: u32,
    /// QP (active-set) iterations summed over the SQP iterations.
    pub qp_iterations: u32,
    /// Zero; keeps the size a multiple of 8 explicitly.
    pub reserved: u32,
}

impl JointCommand {
    /// The command board's initial value: no command yet. Its sequence,
    /// `u64::MAX`, matches no state.
    pub const NONE: JointCommand = JointCommand {
        sequence: u64::MAX,
        u: [0.0; 3],
        solve_time_ns: 0,
        solve_cpu_time_ns: 0,
        max_constraint_violation: 0.0,
        status: CommandStatus::NotConfigured as u32,
        sqp_iterations: 0,
        qp_iterations: 0,
        reserved: 0,
    };
}

/// Length of [`ConfigReply::reason`].
pub const REASON_LEN: usize = 120;

/// Why a configuration was rejected, carried in [`ConfigReply::reason_code`].
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RejectionCode {
    /// Accepted: no rejection.
    None = 0,
    /// A parameter is out of range; `reason` names it.
    InvalidParameter = 1,
    /// A movement is in progress; configurations change between movements.
    MovementInProgress = 2,
}

/// The controller's answer to a configuration request (a
/// [`ControllerConfig`](crate::ControllerConfig)).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("ConfigReply.v1")]
pub struct ConfigReply {
    /// 1 when the configuration is now active, 0 when it was rejected and the
    /// previous one stays active.
    pub accepted: u32,
    /// A [`RejectionCode`].
    pub reason_code: u32,
    /// Human-readable reason, UTF-8, zero-padded; empty when accepted.
    pub reason: [u8; REASON_LEN],
}

impl ConfigReply {
    /// An acceptance.
    pub fn accepted() -> Self {
        ConfigReply {
            accepted: 1,
            reason_code: RejectionCode::None as u32,
            reason: [0; REASON_LEN],
        }
    }

    /// A rejection with its reason, truncated to [`REASON_LEN`] bytes on a
    /// character boundary.
    pub fn rejected(code: RejectionCode, reason: &str) -> Self {
        let mut bytes = [0u8; REASON_LEN];
        let mut end = reason.len().min(REASON_LEN);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        bytes[..end].copy_from_slice(&reason.as_bytes()[..end]);
        ConfigReply {
            accepted: 0,
            reason_code: code as u32,
            reason: bytes,
        }
    }

    /// The reason text, up to the first zero byte (lossy on invalid UTF-8).
    pub fn reason_text(&self) -> String {
        let end = self
            .reason
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(REASON_LEN);
        String::from_utf8_lossy(&self.reason[..end]).into_owned()
    }
}

/// One byte of a postcard-encoded [`crate::movement::MovementRequest`]. A
/// distinct byte type gives the slice service its own versioned type name, so
/// that a client encoding another schema is refused when it opens the
/// service.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("MovementRequest.postcard.v1")]
pub struct MovementRequestByte(pub u8);

/// The user's live joystick input, on the `<prefix>/live/input` blackboard
/// that `tuner live` creates and a `plant-node --live-input` reads before
/// every sample: it replaces the movement's recorded reference.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("LiveInput.v1")]
pub struct LiveInput {
    /// Increases with every write; 0 is the board's initial value.
    pub sequence: u64,
    /// Reference end-effector velocity ẋ_d: ẋ, ẏ (m/s), θ̇ (rad/s). The
    /// plant takes it only when finite and within the robot's joystick
    /// limits, else zero.
    pub velocity: [f64; 3],
    /// When it was written, on the system's monotonic clock
    /// (`CLOCK_MONOTONIC`, ns). An input older than the plant's staleness
    /// limit counts as zero: a stalled or dead writer brings the robot to
    /// rest.
    pub written_ns: u64,
    /// Ends movement [`Self::stop_movement_id`] at the next sample when 1.
    pub stop: u32,
    /// The movement to end when [`Self::stop`] is 1.
    pub stop_movement_id: u32,
}

impl LiveInput {
    /// The board's initial value: no input yet (zero velocity, written at
    /// time 0, hence stale).
    pub const NONE: LiveInput = LiveInput {
        sequence: 0,
        velocity: [0.0; 3],
        written_ns: 0,
        stop: 0,
        stop_movement_id: 0,
    };
}

/// The system's monotonic clock (`CLOCK_MONOTONIC`) in ns, shared by every
/// process on the host: the time base of [`LiveInput::written_ns`].
pub fn monotonic_ns() -> u64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the pointer given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    if rc != 0 {
        return 0;
    }
    (now.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(now.tv_nsec as u64)
}

/// One byte of a postcard-encoded [`crate::movement::MovementReply`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("MovementReply.postcard.v1")]
pub struct MovementReplyByte(pub u8);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerConfig;
    use core::mem::{align_of, offset_of, size_of};
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn live_input_layout_matches_protocol() {
        assert_eq!(size_of::<LiveInput>(), 48);
        assert_eq!(align_of::<LiveInput>(), 8);
        assert_eq!(offset_of!(LiveInput, sequence), 0);
        assert_eq!(offset_of!(LiveInput, velocity), 8);
        assert_eq!(offset_of!(LiveInput, written_ns), 32);
        assert_eq!(offset_of!(LiveInput, stop), 40);
        assert_eq!(offset_of!(LiveInput, stop_movement_id), 44);
        // SAFETY: `type_name` only returns a string constant.
        assert_eq!(unsafe { LiveInput::type_name() }, "LiveInput.v1");
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }

    #[test]
    fn plant_state_layout_matches_protocol() {
        assert_eq!(size_of::<PlantState>(), 96);
        assert_eq!(align_of::<PlantState>(), 8);
        assert_eq!(offset_of!(PlantState, sequence), 0);
        assert_eq!(offset_of!(PlantState, time_s), 8);
        assert_eq!(offset_of!(PlantState, q), 16);
        assert_eq!(offset_of!(PlantState, q_dot), 40);
        assert_eq!(offset_of!(PlantState, reference_velocity), 64);
        assert_eq!(offset_of!(PlantState, movement_id), 88);
        assert_eq!(offset_of!(PlantState, flags), 92);
    }

    #[test]
    fn joint_command_layout_matches_protocol() {
        assert_eq!(size_of::<JointCommand>(), 72);
        assert_eq!(align_of::<JointCommand>(), 8);
        assert_eq!(offset_of!(JointCommand, sequence), 0);
        assert_eq!(offset_of!(JointCommand, u), 8);
        assert_eq!(offset_of!(JointCommand, solve_time_ns), 32);
        assert_eq!(offset_of!(JointCommand, solve_cpu_time_ns), 40);
        assert_eq!(offset_of!(JointCommand, max_constraint_violation), 48);
        assert_eq!(offset_of!(JointCommand, status), 56);
        assert_eq!(offset_of!(JointCommand, sqp_iterations), 60);
        assert_eq!(offset_of!(JointCommand, qp_iterations), 64);
        assert_eq!(offset_of!(JointCommand, reserved), 68);
    }

    #[test]
    fn config_layouts_match_protocol() {
        assert_eq!(size_of::<ControllerConfig>(), 104);
        assert_eq!(offset_of!(ControllerConfig, prediction_horizon), 0);
        assert_eq!(offset_of!(ControllerConfig, control_horizon), 4);
        assert_eq!(offset_of!(ControllerConfig, tracking_weights), 8);
        assert_eq!(offset_of!(ControllerConfig, barrier_scale), 32);
        assert_eq!(offset_of!(ControllerConfig, barrier_steepness), 40);
        assert_eq!(offset_of!(ControllerConfig, blending), 48);
        assert_eq!(offset_of!(ControllerConfig, barrier_offset), 56);
        assert_eq!(offset_of!(ControllerConfig, soft_penalty), 64);
        assert_eq!(offset_of!(ControllerConfig, regularization), 72);
        assert_eq!(offset_of!(ControllerConfig, qp_tolerance), 80);
        assert_eq!(offset_of!(ControllerConfig, kkt_tolerance), 88);
        assert_eq!(offset_of!(ControllerConfig, max_sqp_iterations), 96);
        assert_eq!(offset_of!(ControllerConfig, max_qp_iterations), 100);
        assert_eq!(size_of::<ConfigReply>(), 128);
        assert_eq!(align_of::<ConfigReply>(), 4);
        assert_eq!(offset_of!(ConfigReply, accepted), 0);
        assert_eq!(offset_of!(ConfigReply, reason_code), 4);
        assert_eq!(offset_of!(ConfigReply, reason), 8);
        assert_eq!(size_of::<MovementRequestByte>(), 1);
        assert_eq!(size_of::<MovementReplyByte>(), 1);
    }

    #[test]
    fn type_names_are_versioned() {
        // SAFETY: `type_name` only returns a string constant.
        let names = unsafe {
            [
                PlantState::type_name(),
                JointCommand::type_name(),
                ControllerConfig::type_name(),
                ConfigReply::type_name(),
                MovementRequestByte::type_name(),
                MovementReplyByte::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "PlantState.v1",
                "JointCommand.v2",
                "ConfigRequest.v2",
                "ConfigReply.v1",
                "MovementRequest.postcard.v1",
                "MovementReply.postcard.v1"
            ]
        );
    }

    #[test]
    fn rejection_reason_round_trips_and_truncates_on_char_boundary() {
        let reply = ConfigReply::rejected(RejectionCode::InvalidParameter, "c_2 must be > 0");
        assert_eq!(reply.accepted, 0);
        assert_eq!(reply.reason_text(), "c_2 must be > 0");
        let long: String = "é".repeat(REASON_LEN);
        let reply = ConfigReply::rejected(RejectionCode::InvalidParameter, &long);
        let text = reply.reason_text();
        assert!(text.len() <= REASON_LEN);
        assert!(text.chars().all(|c| c == 'é'));
        assert_eq!(text.len(), REASON_LEN); // 120 is even: 60 two-byte chars fit exactly
    }

    #[test]
    fn status_codes_round_trip() {
        for status in [
            CommandStatus::Converged,
            CommandStatus::IterationLimit,
            CommandStatus::SolverFailed,
            CommandStatus::InvalidState,
            CommandStatus::NotConfigured,
            CommandStatus::TimeBudget,
            CommandStatus::LineSearchFailure,
            CommandStatus::BudgetFallback,
        ] {
            assert_eq!(CommandStatus::from_code(status as u32), Some(status));
        }
        assert_eq!(CommandStatus::from_code(99), None);
    }
}
