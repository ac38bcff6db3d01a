//! Live joystick input for `plant-node --live-input`: what the plant takes
//! from the `<prefix>/live/input` board that `tuner live` writes.

use std::time::Duration;

use fixtures::robot::JoystickLimits;

use crate::messages::LiveInput;

/// How `plant-node` treats the live input board.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiveInputSettings {
    /// The robot's joystick limits: a larger request is refused (zero).
    pub joystick: JoystickLimits,
    /// An input older than this counts as zero, so a stalled or dead writer
    /// brings the robot to rest (within the controller's acceleration
    /// limits).
    pub staleness: Duration,
    /// How long `plant-node` waits at start for the board to exist.
    pub open_timeout: Duration,
}

impl LiveInputSettings {
    /// The settings for a robot's joystick: 250 ms staleness (five samples
    /// at 20 Hz, several input messages of a page), 10 s to find the board.
    pub fn for_joystick(joystick: JoystickLimits) -> Self {
        LiveInputSettings {
            joystick,
            staleness: Duration::from_millis(250),
            open_timeout: Duration::from_secs(10),
        }
    }
}

/// What the plant makes of the board's current value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LiveReference {
    /// A fresh, valid request: the reference to play.
    Fresh([f64; 3]),
    /// Older than the staleness limit (or never written): zero.
    Stale,
    /// Not finite or beyond the joystick limits: zero.
    Invalid,
}

impl LiveReference {
    /// The reference velocity to publish.
    pub fn velocity(self) -> [f64; 3] {
        match self {
            LiveReference::Fresh(v) => v,
            LiveReference::Stale | LiveReference::Invalid => [0.0; 3],
        }
    }
}

/// Relative slack on the joystick limits, for requests computed as
/// `axis · limit` in another language's floating point.
const LIMIT_TOLERANCE: f64 = 1e-9;

/// Judges `input` read at `now_ns` (the monotonic clock of
/// [`crate::messages::monotonic_ns`]).
pub fn live_reference(
    input: &LiveInput,
    settings: &LiveInputSettings,
    now_ns: u64,
) -> LiveReference {
    let age = now_ns.saturating_sub(input.written_ns);
    if input.sequence == 0 || input.written_ns == 0 || age > settings.staleness.as_nanos() as u64 {
        return LiveReference::Stale;
    }
    let [vx, vy, omega] = input.velocity;
    if !(vx.is_finite() && vy.is_finite() && omega.is_finite()) {
        return LiveReference::Invalid;
    }
    let linear = settings.joystick.linear_speed_max * (1.0 + LIMIT_TOLERANCE);
    let angular = settings.joystick.angular_speed_max * (1.0 + LIMIT_TOLERANCE);
    if vx.hypot(vy) > linear || omega.abs() > angular {
        return LiveReference::Invalid;
    }
    LiveReference::Fresh(input.velocity)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> LiveInputSettings {
        LiveInputSettings::for_joystick(fixtures::default_robot().joystick)
    }

    fn input(velocity: [f64; 3], written_ns: u64) -> LiveInput {
        LiveInput {
            sequence: 1,
            velocity,
            written_ns,
            ..LiveInput::NONE
        }
    }

    #[test]
    fn fresh_valid_input_is_played_and_everything_else_is_zero() {
        let s = settings();
        let now = 10_000_000_000;
        let fresh = input([0.1, -0.1, 0.2], now - 1_000_000);
        assert_eq!(
            live_reference(&fresh, &s, now),
            LiveReference::Fresh([0.1, -0.1, 0.2])
        );
        let old = input([0.1, 0.0, 0.0], now - 300_000_000);
        assert_eq!(live_reference(&old, &s, now), LiveReference::Stale);
        assert_eq!(
            live_reference(&LiveInput::NONE, &s, now),
            LiveReference::Stale
        );
        for bad in [
            [f64::NAN, 0.0, 0.0],
            [0.0, f64::INFINITY, 0.0],
            [0.15, 0.15, 0.0], // 0.21 m/s > 0.2
            [0.0, 0.0, -0.31],
        ] {
            let r = live_reference(&input(bad, now), &s, now);
            assert_eq!(r, LiveReference::Invalid, "{bad:?}");
            assert_eq!(r.velocity(), [0.0; 3]);
        }
        // Exactly at the limit is a valid request.
        let edge = input([0.2, 0.0, 0.3], now);
        assert!(matches!(
            live_reference(&edge, &s, now),
            LiveReference::Fresh(_)
        ));
    }
}
