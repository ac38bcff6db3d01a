//! A seeded model of a human on the joystick: movement sets whose reference
//! velocity changes every sample, as an operator's hand would make it.
//!
//! The paper's movements ([`crate::movements::generate`]) hold two constant
//! velocities for 10 s each. A person positioning a C-arm does not: the stick
//! is pushed in strokes, eased in and let go, the aim wanders and is
//! corrected, the hand rests between strokes and trembles while on the stick.
//! [`generate_human`] draws such inputs; `docs/USER_INPUT.md` describes both
//! models with every parameter and why its default was chosen.
//!
//! # The model
//! A movement lasts [`HumanInputSettings::duration_s`], sampled every
//! `Ts = robot.model.sample_time` (0.05 s). Sample `k` holds on
//! `[k·Ts, (k+1)·Ts)`; each sample is one [`Segment`] of one `Ts`, and runs
//! of identical samples (the pauses) merge into one segment of `n·Ts`.
//! All draws come from one ChaCha8 stream seeded by
//! [`HumanInputSettings::seed`], and the transcendental functions are
//! [`libm`]'s, so the same settings give the same set bit for bit.
//!
//! - **Start**: [`crate::movements::random_start`], a collision-free
//!   configuration uniform within the joint limits.
//! - **Timeline**: with probability `initial_pause_probability` the movement
//!   opens with a pause; then strokes follow one another, each followed by a
//!   pause of `pause_s`, until the movement's time is up (the last stroke may
//!   be cut short, the hand still on the stick).
//! - **Stroke**: a heading uniform on the circle (for the share
//!   `towards_obstacle_share` of the movements, the first stroke heads at the
//!   nearest obstacle, exactly as the paper-style generator aims), a target
//!   speed `speed_fraction·v_max`, and with probability
//!   `rotation_probability` a rotation request of either sign,
//!   `rotation_fraction·ω_max`. The linear and angular requests share one
//!   envelope `e(t)` (one hand on a three-axis stick):
//!   - **onset**: minimum-jerk, `e = 10s³ − 15s⁴ + 6s⁵`, `s = t/T_on`, with
//!     `T_on` drawn in `onset_s`: zero velocity and acceleration of the
//!     stick at both ends;
//!   - **hold** for `hold_s`, with **corrections**: the heading drifts as an
//!     Ornstein-Uhlenbeck process low-passed once more, so that it is smooth
//!     (stationary standard deviation `heading_drift_deg`, time constant
//!     `drift_time_s`, starting at 0: the stroke starts on target; see
//!     `Drift`), the speed likewise by a relative
//!     `speed_drift_fraction`; at a Poisson rate `reaim_rate_per_s` the
//!     operator **re-aims**: over a minimum-jerk transition of `reaim_s` the
//!     aim turns back by the drift accumulated so far and on by a further
//!     angle uniform in `±reaim_angle_deg`;
//!   - **release**: the stick returns to centre as a damped second-order
//!     step response `e(t) = e^{−ζω_n t}(cos ω_d t + ζ/√(1−ζ²)·sin ω_d t)`
//!     (critically damped `(1 + ω_n t)e^{−ω_n t}` without overshoot), heading
//!     and speed frozen at their last hold values. The overshoot `M` drawn in
//!     `overshoot_fraction` is the fraction by which the command dips past
//!     zero (it reverses briefly): `ζ = −ln M/√(π² + ln² M)`. The natural
//!     frequency is `ω_n = 4.744/T_rel` with `T_rel` drawn in `release_s`,
//!     the time in which a release without overshoot falls to 5 %. The
//!     stroke ends when `|e| ≤ e^{−ζω_n t}(1 + ζω_n t) ≤ 0.5 %`; from there
//!     the input is exactly zero.
//! - **Pause**: exactly zero input (a released stick recentres) for a time
//!   drawn in `pause_s`.
//! - **Tremor**: physiological tremor is 8-12 Hz. Sampled at 20 Hz without
//!   an anti-alias filter (a joystick read once per control sample), the
//!   Nyquist frequency is 10 Hz and a tremor at `f` in (10, 12] Hz shows up
//!   at `20 − f` Hz: the model draws each stroke's tremor frequency in
//!   `tremor_band_hz` (default 8-12 Hz, physical) and evaluates the tremor
//!   at the sample instants, so the reference carries it at 8-10 Hz, the
//!   top of the band a 20 Hz controller sees (a sample-to-sample zig-zag).
//!   On each axis (vx, vy, ω; independent phases) it is
//!   `A·w(t)·sin φ_k`, `φ_{k+1} = φ_k + 2πf·Ts + σ·N(0, 1)`, a narrow band
//!   of full width `tremor_bandwidth_hz` around `f` (phase diffusion,
//!   `σ² = 2π·bandwidth·Ts`), with amplitude `A = tremor_fraction·v_max`
//!   (`·ω_max` for ω). The weight `w` is the deflection the hand holds: the
//!   onset's envelope, 1 during the hold, the release's envelope where it
//!   is above centre and 0 where it swings past; so there is no tremor
//!   during pauses.
//! - **Limits**: every sample is clamped to the joystick's limits, linear
//!   speed `‖(vx, vy)‖ ≤ v_max` (scaled along its direction) and
//!   `|ω| ≤ ω_max`, and then cut towards zero to a multiple of
//!   [`COMMAND_RESOLUTION`], which never raises a magnitude: every sample is
//!   within the limits the rest of the tool checks.

use std::f64::consts::PI;

use fixtures::{JoystickLimits, RobotSpec, RoomSpec};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shm_bridge::movement::{MAX_SAMPLES, MovementSpec, Segment};
use shm_bridge::plant::{Actuator, Plant};

use crate::movements::{MovementError, aim_at_nearest_obstacle, random_start};

/// Every generated command is a multiple of this (m/s, rad/s), cut towards
/// zero: a micrometre per second, far below any meaningful input, keeps the
/// files short and makes a set's numbers the same on any platform.
pub const COMMAND_RESOLUTION: f64 = 1e-6;

/// `ω_n·T_rel`: the critically damped release `(1 + x)e^{−x}` falls to 5 %
/// at `x = 4.7439`.
const RELEASE_RATE: f64 = 4.743_864_518_390_578;

/// `ζω_n·t` at which the release's bound `(1 + x)e^{−x}` is 0.5 %; the
/// stroke ends there and the input is zero after.
const RELEASE_SETTLED: f64 = 7.430_129_500_280_122;

/// How a human-like movement set is generated ([`generate_human`]).
///
/// Ranges `[lo, hi]` are drawn uniformly, once per stroke (or per pause,
/// re-aim). Fractions are of the joystick's limits `v_max`
/// (`robot.joystick.linear_speed_max`) and `ω_max`
/// (`robot.joystick.angular_speed_max`). `docs/USER_INPUT.md` explains each
/// default.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanInputSettings {
    /// Number of movements (default 40, as the paper's sets).
    pub count: usize,
    /// Duration of each movement (s, default 20, as the paper's).
    pub duration_s: f64,
    /// Seed of the random stream (default 1).
    pub seed: u64,
    /// Id of the first movement; the others follow (default 0). Lets a
    /// human-like set be appended to a paper-style one with unique ids.
    pub first_id: u32,
    /// Share of movements whose first stroke heads at the nearest obstacle
    /// (default 0.25, as [`crate::movements::GeneratorSettings`]).
    pub towards_obstacle_share: f64,
    /// Target speed of a stroke as a fraction of `v_max` (default
    /// [0.15, 1.0]: from a careful nudge to the stick's full deflection).
    pub speed_fraction: [f64; 2],
    /// Probability that a stroke also asks for a rotation (default 0.4).
    pub rotation_probability: f64,
    /// Rotation request of a rotating stroke as a fraction of `ω_max`,
    /// either sign (default [0.15, 1.0]).
    pub rotation_fraction: [f64; 2],
    /// Minimum-jerk onset duration (s, default [0.2, 1.0]).
    pub onset_s: [f64; 2],
    /// Hold duration between onset and release (s, default [1.0, 6.0]).
    pub hold_s: [f64; 2],
    /// Release time: in it a release without overshoot falls to 5 % (s,
    /// default [0.2, 0.6]).
    pub release_s: [f64; 2],
    /// Fraction of the held command by which the release dips past zero,
    /// within [0, 1) (default [0.0, 0.2]).
    pub overshoot_fraction: [f64; 2],
    /// Pause between strokes, zero input (s, default [0.3, 2.0]).
    pub pause_s: [f64; 2],
    /// Probability that a movement opens with a pause (default 0.5).
    pub initial_pause_probability: f64,
    /// Stationary standard deviation of the heading's drift during a
    /// stroke (degrees, default 6).
    pub heading_drift_deg: f64,
    /// Correlation time of the heading and speed drift (s, default 1.5).
    pub drift_time_s: f64,
    /// Stationary standard deviation of the relative speed drift (default
    /// 0.05).
    pub speed_drift_fraction: f64,
    /// Rate of corrective re-aims during a hold (1/s, default 0.15).
    pub reaim_rate_per_s: f64,
    /// Largest new aim of a re-aim beyond undoing the drift (degrees,
    /// either way, default 25).
    pub reaim_angle_deg: f64,
    /// Duration of a re-aim's minimum-jerk transition (s, default
    /// [0.3, 0.8]).
    pub reaim_s: [f64; 2],
    /// Tremor amplitude as a fraction of `v_max` (of `ω_max` for ω; default
    /// 0.02).
    pub tremor_fraction: f64,
    /// Physical tremor frequency, drawn per stroke (Hz, default [8, 12]);
    /// above the Nyquist frequency `1/(2·Ts)` it aliases (module docs).
    pub tremor_band_hz: [f64; 2],
    /// Full width of the tremor's band around its frequency (Hz, default
    /// 1.0), by phase diffusion.
    pub tremor_bandwidth_hz: f64,
}

impl Default for HumanInputSettings {
    fn default() -> Self {
        HumanInputSettings {
            count: 40,
            duration_s: 20.0,
            seed: 1,
            first_id: 0,
            towards_obstacle_share: 0.25,
            speed_fraction: [0.15, 1.0],
            rotation_probability: 0.4,
            rotation_fraction: [0.15, 1.0],
            onset_s: [0.2, 1.0],
            hold_s: [1.0, 6.0],
            release_s: [0.2, 0.6],
            overshoot_fraction: [0.0, 0.2],
            pause_s: [0.3, 2.0],
            initial_pause_probability: 0.5,
            heading_drift_deg: 6.0,
            drift_time_s: 1.5,
            speed_drift_fraction: 0.05,
            reaim_rate_per_s: 0.15,
            reaim_angle_deg: 25.0,
            reaim_s: [0.3, 0.8],
            tremor_fraction: 0.02,
            tremor_band_hz: [8.0, 12.0],
            tremor_bandwidth_hz: 1.0,
        }
    }
}

/// Checks the settings; the error names the field.
fn check_settings(s: &HumanInputSettings, sample_time: f64) -> Result<(), MovementError> {
    fn fail(problem: String) -> Result<(), MovementError> {
        Err(MovementError::Invalid {
            path: "human generator".into(),
            problem,
        })
    }
    fn probability(name: &str, p: f64) -> Result<(), MovementError> {
        if (0.0..=1.0).contains(&p) {
            Ok(())
        } else {
            fail(format!("{name} = {p} must be within [0, 1]"))
        }
    }
    fn non_negative(name: &str, v: f64) -> Result<(), MovementError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            fail(format!("{name} = {v} must be finite and at least 0"))
        }
    }
    fn positive(name: &str, v: f64) -> Result<(), MovementError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            fail(format!("{name} = {v} must be positive and finite"))
        }
    }
    /// `[lo, hi]` with `min ≤ lo ≤ hi ≤ max` (`lo > min` when `open_low`,
    /// `hi < max` when `open_high`).
    fn range(
        name: &str,
        [lo, hi]: [f64; 2],
        (min, max): (f64, f64),
        (open_low, open_high): (bool, bool),
    ) -> Result<(), MovementError> {
        let low_ok = if open_low { lo > min } else { lo >= min };
        let high_ok = if open_high { hi < max } else { hi <= max };
        if lo.is_finite() && hi.is_finite() && low_ok && lo <= hi && high_ok {
            return Ok(());
        }
        let bounds = format!(
            "{}{min}, {max}{}",
            if open_low { "(" } else { "[" },
            if open_high { ")" } else { "]" }
        );
        fail(format!(
            "{name} = [{lo}, {hi}] must be an ordered range [lo, hi] within {bounds}"
        ))
    }
    const FRACTION: (f64, f64) = (0.0, 1.0);
    const TIME: (f64, f64) = (0.0, f64::MAX);
    const CLOSED: (bool, bool) = (false, false);
    const POSITIVE: (bool, bool) = (true, false);

    if s.count == 0 {
        return fail("count must be at least 1".into());
    }
    let last = u32::try_from(s.count - 1)
        .ok()
        .and_then(|n| s.first_id.checked_add(n));
    if last.is_none() {
        return fail(format!(
            "first_id = {} with count = {}: the last id would pass {}",
            s.first_id,
            s.count,
            u32::MAX
        ));
    }
    positive("duration_s", s.duration_s)?;
    let samples = (s.duration_s / sample_time).round();
    if !(1.0..=MAX_SAMPLES as f64).contains(&samples) {
        return fail(format!(
            "duration_s = {} is {samples} samples at Ts = {sample_time} s; must be 1..={MAX_SAMPLES}",
            s.duration_s
        ));
    }
    probability("towards_obstacle_share", s.towards_obstacle_share)?;
    range("speed_fraction", s.speed_fraction, FRACTION, CLOSED)?;
    probability("rotation_probability", s.rotation_probability)?;
    range("rotation_fraction", s.rotation_fraction, FRACTION, CLOSED)?;
    range("onset_s", s.onset_s, TIME, POSITIVE)?;
    range("hold_s", s.hold_s, TIME, CLOSED)?;
    range("release_s", s.release_s, TIME, POSITIVE)?;
    range(
        "overshoot_fraction",
        s.overshoot_fraction,
        FRACTION,
        (false, true),
    )?;
    range("pause_s", s.pause_s, TIME, CLOSED)?;
    probability("initial_pause_probability", s.initial_pause_probability)?;
    non_negative("heading_drift_deg", s.heading_drift_deg)?;
    positive("drift_time_s", s.drift_time_s)?;
    if !(0.0..=1.0).contains(&s.speed_drift_fraction) {
        return fail(format!(
            "speed_drift_fraction = {} must be within [0, 1]",
            s.speed_drift_fraction
        ));
    }
    non_negative("reaim_rate_per_s", s.reaim_rate_per_s)?;
    if !(0.0..=180.0).contains(&s.reaim_angle_deg) {
        return fail(format!(
            "reaim_angle_deg = {} must be within [0, 180]",
            s.reaim_angle_deg
        ));
    }
    range("reaim_s", s.reaim_s, TIME, POSITIVE)?;
    if !(0.0..=1.0).contains(&s.tremor_fraction) {
        return fail(format!(
            "tremor_fraction = {} must be within [0, 1]",
            s.tremor_fraction
        ));
    }
    range("tremor_band_hz", s.tremor_band_hz, TIME, POSITIVE)?;
    non_negative("tremor_bandwidth_hz", s.tremor_bandwidth_hz)?;
    Ok(())
}

/// What the hand is doing at a sample (tests look at the phases).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    /// Off the stick: zero input.
    Pause,
    /// Easing the stick in.
    Onset,
    /// Holding, with drift, re-aims and tremor.
    Hold,
    /// Letting go: the stick returns to centre, perhaps past it.
    Release,
}

/// One movement's commands, one per sample, and the phase of each.
struct Trace {
    samples: Vec<[f64; 3]>,
    phases: Vec<Phase>,
}

/// What every stroke of a set shares.
struct Context<'a> {
    settings: &'a HumanInputSettings,
    sample_time: f64,
    samples: usize,
    joystick: JoystickLimits,
}

/// Uniform in `[lo, hi]` (can't panic on `lo == hi`).
fn uniform(rng: &mut impl Rng, [lo, hi]: [f64; 2]) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A standard normal draw (Box-Muller; two uniforms per draw).
fn normal(rng: &mut impl Rng) -> f64 {
    let u = 1.0 - rng.random::<f64>(); // (0, 1]
    let v = rng.random::<f64>();
    libm::sqrt(-2.0 * libm::log(u)) * libm::cos(2.0 * PI * v)
}

/// Waiting time to the next event of a Poisson process with `rate` (1/s):
/// infinite at rate 0. Always one draw, so the stream does not depend on it.
fn exponential_wait(rng: &mut impl Rng, rate: f64) -> f64 {
    let u = 1.0 - rng.random::<f64>(); // (0, 1]
    if rate > 0.0 {
        -libm::log(u) / rate
    } else {
        f64::INFINITY
    }
}

/// The minimum-jerk profile from 0 to 1 over `s ∈ [0, 1]`.
fn minimum_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// The stick's return to centre: a unit step down of a second-order system
/// with overshoot `m` past zero and natural frequency `omega_n`.
struct Release {
    zeta: f64,
    omega_n: f64,
}

impl Release {
    fn new(overshoot: f64, release_time: f64) -> Release {
        let zeta = if overshoot > 0.0 {
            let l = libm::log(overshoot);
            -l / libm::sqrt(PI * PI + l * l)
        } else {
            1.0
        };
        Release {
            zeta,
            omega_n: RELEASE_RATE / release_time,
        }
    }

    /// Time from the start of the release after which it counts as settled.
    fn settle_time(&self) -> f64 {
        RELEASE_SETTLED / (self.zeta * self.omega_n)
    }

    /// The envelope `t` after the start of the release: 1 at `t = 0` with
    /// zero slope, a dip to `−overshoot`, then to 0.
    fn at(&self, t: f64) -> f64 {
        let x = self.omega_n * t;
        if self.zeta >= 1.0 {
            (1.0 + x) * libm::exp(-x)
        } else {
            let s = libm::sqrt(1.0 - self.zeta * self.zeta);
            libm::exp(-self.zeta * x) * (libm::cos(s * x) + self.zeta / s * libm::sin(s * x))
        }
    }
}

/// Cuts towards zero to a multiple of [`COMMAND_RESOLUTION`], never raising
/// the magnitude; `-0.0` becomes `0.0`.
fn quantize(x: f64) -> f64 {
    let scale = 1.0 / COMMAND_RESOLUTION;
    let n = (x * scale).trunc();
    let mut q = n / scale;
    if q.abs() > x.abs() {
        // The product rounded up to the next integer: one step back.
        q = (n - x.signum()) / scale;
    }
    q + 0.0
}

/// Clamps a command to the joystick's limits and quantizes it.
fn limit(v: [f64; 3], joystick: &JoystickLimits) -> [f64; 3] {
    // A hair inside the limits, so that no way of computing the norm finds
    // the quantized command above them.
    let v_max = joystick.linear_speed_max * (1.0 - 1e-9);
    let w_max = joystick.angular_speed_max * (1.0 - 1e-9);
    let norm = libm::hypot(v[0], v[1]);
    let scale = if norm > v_max { v_max / norm } else { 1.0 };
    [
        quantize(v[0] * scale),
        quantize(v[1] * scale),
        quantize(v[2].clamp(-w_max, w_max)),
    ]
}

/// A smooth drift with unit stationary standard deviation: white noise
/// through two first-order lags of time constant `τ`, an Ornstein-Uhlenbeck
/// process low-passed once more. The OU process alone would change by
/// `O(√Ts)` every sample, a roughness no hand has; the second lag makes the
/// steps `O(Ts)`. Starts at 0.
struct Drift {
    /// The pole `a = e^{−Ts/τ}` of each lag.
    decay: f64,
    /// `√(1 − a²)`: the first lag's input gain for unit variance.
    innovation: f64,
    /// `(1 + a)/√(1 + a²)`: the second lag's output gain for unit variance
    /// (its variance is `(1 + a²)/(1 + a)²` of the first's).
    gain: f64,
    first: f64,
    second: f64,
}

impl Drift {
    fn new(sample_time: f64, time_constant: f64) -> Drift {
        let decay = libm::exp(-sample_time / time_constant);
        Drift {
            decay,
            innovation: libm::sqrt(1.0 - decay * decay),
            gain: (1.0 + decay) / libm::sqrt(1.0 + decay * decay),
            first: 0.0,
            second: 0.0,
        }
    }

    /// Advances one sample (one normal draw) and gives the new value.
    fn step(&mut self, rng: &mut impl Rng) -> f64 {
        self.first = self.decay * self.first + self.innovation * normal(rng);
        self.second = self.decay * self.second + (1.0 - self.decay) * self.first;
        self.gain * self.second
    }
}

/// A re-aim in progress: the aim moves from `from` to `to` (rad, relative
/// to the stroke's heading) over `duration` from `start` (stroke time).
struct Reaim {
    start: f64,
    duration: f64,
    from: f64,
    to: f64,
}

/// Plays one stroke from sample `start` into `trace`; returns the first
/// sample after it (its release settled, or the movement's end).
fn stroke(
    rng: &mut impl Rng,
    ctx: &Context,
    aim: Option<[f64; 2]>,
    start: usize,
    trace: &mut Trace,
) -> usize {
    let s = ctx.settings;
    let ts = ctx.sample_time;
    let v_max = ctx.joystick.linear_speed_max;
    let w_max = ctx.joystick.angular_speed_max;
    // Every stroke draws the same values in the same order, whatever the
    // settings make of them.
    let heading0 = match aim {
        Some([dx, dy]) => libm::atan2(dy, dx),
        None => uniform(rng, [0.0, 2.0 * PI]),
    };
    let speed = uniform(rng, s.speed_fraction) * v_max;
    let rotates = rng.random_bool(s.rotation_probability);
    let rotation = uniform(rng, s.rotation_fraction) * w_max;
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let omega = if rotates { sign * rotation } else { 0.0 };
    let t_on = uniform(rng, s.onset_s);
    let t_hold = uniform(rng, s.hold_s);
    let release = Release::new(
        uniform(rng, s.overshoot_fraction),
        uniform(rng, s.release_s),
    );
    let tremor_frequency = uniform(rng, s.tremor_band_hz);
    let mut tremor_phase: [f64; 3] = core::array::from_fn(|_| uniform(rng, [0.0, 2.0 * PI]));
    let mut next_reaim = t_on + exponential_wait(rng, s.reaim_rate_per_s);

    let tremor_amplitude = [
        s.tremor_fraction * v_max,
        s.tremor_fraction * v_max,
        s.tremor_fraction * w_max,
    ];
    let tremor_step = 2.0 * PI * tremor_frequency * ts;
    let tremor_jitter = libm::sqrt(2.0 * PI * s.tremor_bandwidth_hz * ts);
    let heading_sd = s.heading_drift_deg.to_radians();
    let mut heading_process = Drift::new(ts, s.drift_time_s);
    let mut speed_process = Drift::new(ts, s.drift_time_s);
    let mut aim_offset = 0.0;
    let mut reaim: Option<Reaim> = None;
    // Heading and gain (1 + speed drift) the release freezes.
    let mut held = (heading0, 1.0);

    let mut j = 0;
    loop {
        let k = start + j;
        if k >= ctx.samples {
            return k;
        }
        let t = (j + 1) as f64 * ts;
        let (phase, envelope, weight) = if t <= t_on {
            let e = minimum_jerk(t / t_on);
            (Phase::Onset, e, e)
        } else if t <= t_on + t_hold {
            (Phase::Hold, 1.0, 1.0)
        } else {
            let since = t - t_on - t_hold;
            if since > release.settle_time() {
                return k;
            }
            let e = release.at(since);
            (Phase::Release, e, e.max(0.0))
        };
        if phase != Phase::Release {
            let heading_drift = heading_sd * heading_process.step(rng);
            let speed_drift = s.speed_drift_fraction * speed_process.step(rng);
            if phase == Phase::Hold {
                if reaim.as_ref().is_some_and(|r| t >= r.start + r.duration) {
                    aim_offset = reaim.take().map_or(aim_offset, |r| r.to);
                }
                if reaim.is_none() && t >= next_reaim {
                    let turn = uniform(rng, [-s.reaim_angle_deg, s.reaim_angle_deg]).to_radians();
                    let duration = uniform(rng, s.reaim_s);
                    next_reaim = t + duration + exponential_wait(rng, s.reaim_rate_per_s);
                    reaim = Some(Reaim {
                        start: t,
                        duration,
                        from: aim_offset,
                        to: aim_offset - heading_drift + turn,
                    });
                }
                if let Some(r) = &reaim {
                    aim_offset =
                        r.from + (r.to - r.from) * minimum_jerk((t - r.start) / r.duration);
                }
            }
            held = (
                heading0 + aim_offset + heading_drift,
                (1.0 + speed_drift).max(0.0),
            );
        }
        let (heading, gain) = held;
        let mut v = [
            envelope * gain * speed * libm::cos(heading),
            envelope * gain * speed * libm::sin(heading),
            envelope * gain * omega,
        ];
        for ((v, phase), amplitude) in v.iter_mut().zip(&mut tremor_phase).zip(tremor_amplitude) {
            *v += amplitude * weight * libm::sin(*phase);
            *phase = (*phase + tremor_step + tremor_jitter * normal(rng)).rem_euclid(2.0 * PI);
        }
        trace.samples[k] = limit(v, &ctx.joystick);
        trace.phases[k] = phase;
        j += 1;
    }
}

/// Samples of a pause drawn in `pause_s`.
fn pause(rng: &mut impl Rng, ctx: &Context) -> usize {
    // Non-negative and finite (checked), so the cast is exact.
    (uniform(rng, ctx.settings.pause_s) / ctx.sample_time).round() as usize
}

/// One movement's samples: an optional opening pause, then strokes and
/// pauses until the time is up. `aim` is the first stroke's direction, if
/// it heads at an obstacle.
fn play(rng: &mut impl Rng, ctx: &Context, aim: Option<[f64; 2]>) -> Trace {
    let mut trace = Trace {
        samples: vec![[0.0; 3]; ctx.samples],
        phases: vec![Phase::Pause; ctx.samples],
    };
    let mut k = 0;
    if rng.random_bool(ctx.settings.initial_pause_probability) {
        k += pause(rng, ctx);
    }
    let mut aim = aim;
    while k < ctx.samples {
        // A stroke too short to reach a sample (all its times far below Ts)
        // leaves a zero sample, so that the loop always moves on.
        k = stroke(rng, ctx, aim.take(), k, &mut trace).max(k + 1);
        k += pause(rng, ctx);
    }
    trace
}

/// Segments of one sample time each, runs of identical samples merged.
fn to_segments(samples: &[[f64; 3]], sample_time: f64) -> Vec<Segment> {
    let mut runs: Vec<([f64; 3], usize)> = Vec::new();
    for v in samples {
        match runs.last_mut() {
            Some((last, n)) if last == v => *n += 1,
            _ => runs.push((*v, 1)),
        }
    }
    runs.into_iter()
        .map(|(velocity, n)| Segment {
            duration_s: n as f64 * sample_time,
            velocity,
        })
        .collect()
}

/// The sets [`generate_human`] makes, with each movement's phases (tests).
fn generate_traces(
    robot: &RobotSpec,
    room: &RoomSpec,
    settings: &HumanInputSettings,
) -> Result<Vec<(MovementSpec, Trace)>, MovementError> {
    let sample_time = robot.model.sample_time;
    check_settings(settings, sample_time)?;
    let plant =
        Plant::new(robot.model.clone(), room.clone(), Actuator::Ideal).map_err(|problem| {
            MovementError::Invalid {
                path: "human generator".into(),
                problem,
            }
        })?;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let towards = (settings.towards_obstacle_share * settings.count as f64).round() as usize;
    // The obstacle-seeking movements are spread over the set, not bunched.
    let mut seeking: Vec<bool> = (0..settings.count).map(|i| i < towards).collect();
    for i in (1..seeking.len()).rev() {
        seeking.swap(i, rng.random_range(0..=i));
    }
    let ctx = Context {
        settings,
        sample_time,
        // Checked to be 1..=MAX_SAMPLES.
        samples: (settings.duration_s / sample_time).round() as usize,
        joystick: robot.joystick,
    };
    let mut out = Vec::with_capacity(settings.count);
    for (i, seek) in seeking.into_iter().enumerate() {
        let initial_q = random_start(&plant, &mut rng)?;
        let aim = seek.then(|| aim_at_nearest_obstacle(robot, room, &initial_q, &mut rng));
        let trace = play(&mut rng, &ctx, aim);
        let movement = MovementSpec {
            // Checked: first_id + count − 1 fits.
            id: settings.first_id + i as u32,
            initial_q,
            segments: to_segments(&trace.samples, sample_time),
        };
        out.push((movement, trace));
    }
    Ok(out)
}

/// Generates a human-like movement set as documented in the module docs:
/// `settings.count` movements with ids from `settings.first_id`, the
/// reference velocity changing every sample time of `robot`, always within
/// `robot.joystick`'s limits. The same settings give the same set bit for
/// bit. Bad settings are [`MovementError::Invalid`] naming the field.
pub fn generate_human(
    robot: &RobotSpec,
    room: &RoomSpec,
    settings: &HumanInputSettings,
) -> Result<Vec<MovementSpec>, MovementError> {
    Ok(generate_traces(robot, room, settings)?
        .into_iter()
        .map(|(movement, _)| movement)
        .collect())
}

/// A movement's reference velocity at every sample, `k = 0..sample_count`
/// (what the plant plays).
pub fn sampled_reference(movement: &MovementSpec, sample_time: f64) -> Vec<[f64; 3]> {
    (0..movement.sample_count(sample_time))
        .map(|k| movement.reference_velocity(k, sample_time))
        .collect()
}

/// One panel of [`traces_svg`]: a movement's reference over a time window.
#[derive(Clone, Debug)]
pub struct TracePanel<'a> {
    /// The movement.
    pub movement: &'a MovementSpec,
    /// The window (s from the movement's start).
    pub window: std::ops::Range<f64>,
    /// The panel's caption.
    pub title: String,
    /// Scale the vertical axis to the samples in the window (a close-up)
    /// rather than to the joystick's limits.
    pub fit: bool,
}

/// An SVG figure of reference traces, one panel per row: vx and vy (m/s)
/// and ω (rad/s) over time as the plant plays them (a step per sample),
/// with the joystick's limits dashed where they are in view.
/// `docs/user-input.svg` is drawn by it (the ignored test
/// `human_input::tests::user_input_figure`, see `docs/USER_INPUT.md`).
pub fn traces_svg(
    panels: &[TracePanel],
    sample_time: f64,
    joystick: &JoystickLimits,
) -> Result<String, String> {
    let error = |e: &dyn std::fmt::Display| format!("drawing the input traces: {e}");
    let colours = [
        ("vx (m/s)", RGBColor(31, 119, 180)),
        ("vy (m/s)", RGBColor(230, 110, 20)),
        ("ω (rad/s)", RGBColor(40, 150, 60)),
    ];
    let (width, row) = (900u32, 230u32);
    let limits = [
        (joystick.linear_speed_max, "v_max"),
        (joystick.angular_speed_max, "ω_max"),
    ];
    let mut svg = String::new();
    {
        let rows = u32::try_from(panels.len().max(1)).map_err(|e| error(&e))?;
        let root = SVGBackend::with_string(&mut svg, (width, row * rows)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| error(&e))?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        for (area, panel) in areas.iter().zip(panels) {
            let samples = sampled_reference(panel.movement, sample_time);
            // A step per sample: the value holds on [k·Ts, (k+1)·Ts).
            let steps: [Vec<(f64, f64)>; 3] = core::array::from_fn(|axis| {
                let mut points = Vec::new();
                for (k, v) in samples.iter().enumerate() {
                    let t0 = (k as f64 * sample_time).max(panel.window.start);
                    let t1 = ((k + 1) as f64 * sample_time).min(panel.window.end);
                    if t0 <= t1 {
                        points.push((t0, v[axis]));
                        points.push((t1, v[axis]));
                    }
                }
                points
            });
            let y = if panel.fit {
                let (lo, hi) = steps
                    .iter()
                    .flatten()
                    .fold((0.0f64, 0.0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
                let pad = 0.1 * (hi - lo).max(1e-3);
                (lo - pad)..(hi + pad)
            } else {
                let bound = 1.1 * limits[0].0.max(limits[1].0);
                -bound..bound
            };
            let mut chart = ChartBuilder::on(area)
                .caption(panel.title.as_str(), ("sans-serif", 14))
                .margin(8)
                .margin_right(24)
                .x_label_area_size(30)
                .y_label_area_size(56)
                .build_cartesian_2d(panel.window.clone(), y.clone())
                .map_err(|e| error(&e))?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("m/s, rad/s")
                .light_line_style(BLACK.mix(0.05))
                .draw()
                .map_err(|e| error(&e))?;
            for (limit, name) in limits {
                for sign in [1.0, -1.0] {
                    let level = sign * limit;
                    if !y.contains(&level) {
                        continue;
                    }
                    chart
                        .draw_series(DashedLineSeries::new(
                            [(panel.window.start, level), (panel.window.end, level)],
                            4,
                            4,
                            BLACK.mix(0.4).stroke_width(1),
                        ))
                        .map_err(|e| error(&e))?;
                    let label = format!("{}{name}", if sign > 0.0 { "+" } else { "−" });
                    chart
                        .draw_series(std::iter::once(
                            EmptyElement::at((panel.window.start, level))
                                + Text::new(
                                    label,
                                    (4, -12),
                                    ("sans-serif", 10).into_font().color(&BLACK.mix(0.6)),
                                ),
                        ))
                        .map_err(|e| error(&e))?;
                }
            }
            for (points, (label, colour)) in steps.into_iter().zip(colours) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        points,
                        colour.stroke_width(1),
                    )))
                    .map_err(|e| error(&e))?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .draw()
                .map_err(|e| error(&e))?;
        }
        root.present().map_err(|e| error(&e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::movements::{SetOrigin, load_with_origin, save_with, validate_set};

    fn defaults() -> (RobotSpec, RoomSpec) {
        (fixtures::default_robot(), fixtures::default_room())
    }

    fn small(count: usize) -> HumanInputSettings {
        HumanInputSettings {
            count,
            ..Default::default()
        }
    }

    #[test]
    fn generation_is_seeded() {
        let (robot, room) = defaults();
        let settings = small(6);
        let a = generate_human(&robot, &room, &settings).unwrap();
        let b = generate_human(&robot, &room, &settings).unwrap();
        assert_eq!(a, b);
        let c = generate_human(
            &robot,
            &room,
            &HumanInputSettings {
                seed: 2,
                ..settings
            },
        )
        .unwrap();
        assert_ne!(a, c);
        // Bit for bit, not merely equal as numbers.
        let bits = |set: &[MovementSpec]| -> Vec<u64> {
            set.iter()
                .flat_map(|m| m.segments.iter())
                .flat_map(|s| s.velocity.into_iter().chain([s.duration_s]))
                .map(f64::to_bits)
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
    }

    #[test]
    fn the_default_set_is_valid_within_the_limits_and_changes_every_sample() {
        let (robot, room) = defaults();
        let settings = HumanInputSettings::default();
        let set = generate_human(&robot, &room, &settings).unwrap();
        assert_eq!(set.len(), 40);
        validate_set(&set, &robot, &room, "human").unwrap();
        let ts = robot.model.sample_time;
        let (v_max, w_max) = (
            robot.joystick.linear_speed_max,
            robot.joystick.angular_speed_max,
        );
        for (i, m) in set.iter().enumerate() {
            assert_eq!(m.id, i as u32);
            assert_eq!(m.sample_count(ts), 400);
            assert!((m.duration_s() - 20.0).abs() < 1e-9);
            // One segment per sample but for the runs of identical samples.
            assert!(m.segments.len() > 200, "{} segments", m.segments.len());
            for w in m.segments.windows(2) {
                assert_ne!(w[0].velocity, w[1].velocity);
            }
            for s in &m.segments {
                let n = s.duration_s / ts;
                assert!((n - n.round()).abs() < 1e-9 && n >= 1.0);
                let [vx, vy, w] = s.velocity;
                assert!(vx.hypot(vy) <= v_max, "{:?}", s.velocity);
                assert!(w.abs() <= w_max, "{:?}", s.velocity);
                // Multiples of the resolution.
                for v in s.velocity {
                    let n = v / COMMAND_RESOLUTION;
                    assert!((n - n.round()).abs() < 1e-6, "{v}");
                }
            }
        }
        // The plant plays exactly the samples generated.
        let traces = generate_traces(&robot, &room, &small(3)).unwrap();
        for (m, trace) in &traces {
            assert_eq!(sampled_reference(m, ts), trace.samples);
        }
    }

    #[test]
    fn the_limits_hold_when_every_stroke_pushes_them() {
        let (robot, room) = defaults();
        let settings = HumanInputSettings {
            count: 8,
            speed_fraction: [1.0, 1.0],
            rotation_probability: 1.0,
            rotation_fraction: [1.0, 1.0],
            tremor_fraction: 0.2,
            speed_drift_fraction: 0.5,
            ..Default::default()
        };
        let set = generate_human(&robot, &room, &settings).unwrap();
        let mut at_limit = 0;
        for m in &set {
            for s in &m.segments {
                let [vx, vy, w] = s.velocity;
                assert!(vx.hypot(vy) <= robot.joystick.linear_speed_max);
                assert!(w.abs() <= robot.joystick.angular_speed_max);
                if vx.hypot(vy) > 0.999 * robot.joystick.linear_speed_max {
                    at_limit += 1;
                }
            }
        }
        assert!(at_limit > 100, "{at_limit} samples at the limit");
    }

    /// The strokes: runs of samples with the hand on the stick, a new one
    /// starting after a pause or where a release gives way to an onset.
    fn strokes(phases: &[Phase]) -> Vec<std::ops::Range<usize>> {
        let mut out: Vec<std::ops::Range<usize>> = Vec::new();
        for (k, &phase) in phases.iter().enumerate() {
            if phase == Phase::Pause {
                continue;
            }
            let continues = k > 0
                && phases[k - 1] != Phase::Pause
                && !(phases[k - 1] == Phase::Release && phase != Phase::Release);
            match out.last_mut() {
                Some(run) if continues => run.end = k + 1,
                _ => out.push(k..k + 1),
            }
        }
        out
    }

    #[test]
    fn strokes_pause_ease_in_spread_their_speeds_and_overshoot() {
        let (robot, room) = defaults();
        let traces = generate_traces(&robot, &room, &HumanInputSettings::default()).unwrap();
        let v_max = robot.joystick.linear_speed_max;
        let w_max = robot.joystick.angular_speed_max;
        let (mut paused, mut opening_pauses, mut total) = (0, 0, 0);
        let (mut peaks, mut overshoots, mut rotating) = (Vec::new(), 0, 0);
        for (_, trace) in &traces {
            let samples = &trace.samples;
            total += samples.len();
            paused += samples.iter().filter(|v| **v == [0.0; 3]).count();
            if samples[0] == [0.0; 3] {
                opening_pauses += 1;
            }
            // Pauses are zero (the hand is off the stick); a stroke is
            // zero at most where a release crosses centre.
            for (v, phase) in samples.iter().zip(&trace.phases) {
                match phase {
                    Phase::Pause => assert_eq!(*v, [0.0; 3]),
                    Phase::Release => {}
                    _ => assert_ne!(*v, [0.0; 3], "{phase:?}"),
                }
            }
            // Smooth onsets: from rest, the first sample is small.
            for w in std::iter::once([[0.0; 3], samples[0]].as_slice()).chain(samples.windows(2)) {
                if w[0] == [0.0; 3] {
                    assert!(w[1][0].hypot(w[1][1]) <= 0.3 * v_max, "{:?}", w[1]);
                    assert!(w[1][2].abs() <= 0.3 * w_max, "{:?}", w[1]);
                }
            }
            let runs = strokes(&trace.phases);
            assert!(runs.len() >= 2, "{} strokes", runs.len());
            for run in runs {
                let stroke = &samples[run.clone()];
                let peak = stroke
                    .iter()
                    .copied()
                    .max_by(|a, b| a[0].hypot(a[1]).total_cmp(&b[0].hypot(b[1])))
                    .unwrap();
                let peak_speed = peak[0].hypot(peak[1]);
                // Only strokes that end before the movement does were released.
                let released = run.end < samples.len();
                if released {
                    peaks.push(peak_speed / v_max);
                    // The deepest reversal against the peak's direction.
                    let dip = stroke
                        .iter()
                        .map(|v| -(v[0] * peak[0] + v[1] * peak[1]) / (peak_speed * peak_speed))
                        .fold(0.0f64, f64::max);
                    assert!(dip <= 0.25, "overshoot {dip}");
                    if dip > 0.03 {
                        overshoots += 1;
                    }
                }
                if stroke.iter().any(|v| v[2].abs() > 0.1 * w_max) {
                    rotating += 1;
                }
            }
        }
        let share = paused as f64 / total as f64;
        assert!(
            (0.05..0.5).contains(&share),
            "{share} of the samples paused"
        );
        assert!(
            (5..35).contains(&opening_pauses),
            "{opening_pauses} of 40 open with a pause"
        );
        let released = peaks.len();
        assert!(released > 60, "{released} released strokes");
        assert!(peaks.iter().filter(|&&p| p < 0.4).count() > released / 10);
        assert!(peaks.iter().filter(|&&p| p > 0.8).count() > released / 10);
        assert!(
            overshoots > released / 4 && overshoots < released,
            "{overshoots} of {released} overshoot"
        );
        assert!(rotating > released / 5, "{rotating} rotate");
    }

    #[test]
    fn first_strokes_of_a_share_head_at_obstacles() {
        let (robot, room) = defaults();
        let (all, none) = (
            HumanInputSettings {
                count: 8,
                towards_obstacle_share: 1.0,
                initial_pause_probability: 0.0,
                // No drift or tremor, so the first sample points where the stroke aims.
                heading_drift_deg: 0.0,
                tremor_fraction: 0.0,
                ..Default::default()
            },
            HumanInputSettings {
                count: 8,
                towards_obstacle_share: 0.0,
                initial_pause_probability: 0.0,
                heading_drift_deg: 0.0,
                tremor_fraction: 0.0,
                ..Default::default()
            },
        );
        let heading_in = |settings: &HumanInputSettings| {
            generate_human(&robot, &room, settings)
                .unwrap()
                .iter()
                .filter(|m| {
                    let pose = controller::kinematics::ee_pose(&robot.model, &m.initial_q);
                    let toward =
                        crate::movements::towards_nearest_obstacle(&room, [pose.x, pose.y], 1.0);
                    // The first sample points where the first stroke aims:
                    // the steepest descent, turned by at most ±20°.
                    let v = m.segments[0].velocity;
                    let cos = (v[0] * toward[0] + v[1] * toward[1]) / v[0].hypot(v[1]);
                    cos >= 20f64.to_radians().cos() - 1e-6
                })
                .count()
        };
        assert_eq!(heading_in(&all), 8);
        assert!(heading_in(&none) < 8);
    }

    /// Lag-1 autocorrelation of a signal.
    fn lag1(x: &[f64]) -> f64 {
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let var: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
        let cov: f64 = x.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum();
        cov / var
    }

    #[test]
    fn tremor_is_small_high_frequency_and_only_on_the_stick() {
        let (robot, room) = defaults();
        let v_max = robot.joystick.linear_speed_max;
        let settings = small(10);
        let with = generate_traces(&robot, &room, &settings).unwrap();
        let without = generate_traces(
            &robot,
            &room,
            &HumanInputSettings {
                tremor_fraction: 0.0,
                ..settings
            },
        )
        .unwrap();
        // RMS of the second difference of vx during holds.
        let roughness = |traces: &[(MovementSpec, Trace)]| {
            let (mut sum, mut n) = (0.0, 0);
            for (_, t) in traces {
                for k in 1..t.samples.len() - 1 {
                    if t.phases[k - 1..=k + 1].iter().all(|p| *p == Phase::Hold) {
                        let d = t.samples[k + 1][0] - 2.0 * t.samples[k][0] + t.samples[k - 1][0];
                        sum += d * d;
                        n += 1;
                    }
                }
            }
            (sum / f64::from(n)).sqrt()
        };
        let (rough, smooth) = (roughness(&with), roughness(&without));
        assert!(rough > 0.0 && rough < 0.1 * v_max, "{rough}");
        assert!(rough > 5.0 * smooth, "tremor {rough}, without {smooth}");
        // The same draws either way, so the difference is the tremor alone
        // (up to clamping and quantization): 8-10 Hz at 20 Hz alternates
        // sign from sample to sample, and it is zero in pauses.
        let mut difference = Vec::new();
        for ((_, a), (_, b)) in with.iter().zip(&without) {
            assert_eq!(a.phases, b.phases);
            for k in 0..a.samples.len() {
                let d = a.samples[k][0] - b.samples[k][0];
                // Clamping the speed is a projection onto a disc, which
                // shortens no difference: at most the tremor's (x, y) length.
                let dy = a.samples[k][1] - b.samples[k][1];
                assert!(
                    d.hypot(dy) <= 0.02 * v_max * 2f64.sqrt() + 1e-5,
                    "{d}, {dy}"
                );
                if a.phases[k] == Phase::Pause {
                    assert_eq!(d, 0.0);
                }
                if a.phases[k] == Phase::Hold {
                    difference.push(d);
                }
            }
        }
        let r = lag1(&difference);
        assert!(r < -0.5, "lag-1 autocorrelation {r}");
    }

    #[test]
    fn first_id_offsets_the_ids_and_renumber_does_too() {
        let (robot, room) = defaults();
        let base = generate_human(&robot, &room, &small(3)).unwrap();
        let offset = generate_human(
            &robot,
            &room,
            &HumanInputSettings {
                first_id: 40,
                ..small(3)
            },
        )
        .unwrap();
        assert_eq!(
            offset.iter().map(|m| m.id).collect::<Vec<_>>(),
            [40, 41, 42]
        );
        let mut renumbered = base.clone();
        crate::movements::renumber(&mut renumbered, 40);
        assert_eq!(renumbered, offset);
        // Appended to a paper-style set, the ids stay unique.
        let mut both = crate::movements::generate(
            &robot,
            &room,
            &crate::movements::GeneratorSettings::default(),
        )
        .unwrap();
        both.extend(offset);
        validate_set(&both, &robot, &room, "both").unwrap();
    }

    #[test]
    fn files_round_trip_with_the_human_generator_table() {
        let (robot, room) = defaults();
        let settings = HumanInputSettings {
            first_id: 7,
            ..small(3)
        };
        let set = generate_human(&robot, &room, &settings).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("human.toml");
        save_with(&path, &set, &SetOrigin::human(&settings)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("[human_generator]"), "{text}");
        let (loaded, origin) = load_with_origin(&path, &robot, &room).unwrap();
        assert_eq!(loaded, set);
        assert_eq!(origin, SetOrigin::human(&settings));
        // Both tables in one file; the plain loader still reads it.
        let paper = crate::movements::GeneratorSettings::default();
        let both = SetOrigin {
            generator: Some(paper),
            human_generator: Some(settings),
        };
        let text = crate::movements::to_toml_with(&set, &both);
        let (reread, origin) =
            crate::movements::parse_with_origin(&text, "both.toml", &robot, &room).unwrap();
        assert_eq!((reread, origin), (set.clone(), both));
        assert_eq!(
            crate::movements::parse(&text, "both.toml", &robot, &room).unwrap(),
            set
        );
        // An unknown key in the table is refused, naming it.
        let bad = text.replace("tremor_fraction", "tremor_fractoin");
        let err = crate::movements::parse(&bad, "bad.toml", &robot, &room)
            .unwrap_err()
            .to_string();
        assert!(err.contains("tremor_fractoin"), "{err}");
    }

    #[test]
    fn extreme_settings_still_give_valid_sets() {
        let (robot, room) = defaults();
        for settings in [
            // Strokes too short to reach a sample, back to back.
            HumanInputSettings {
                onset_s: [1e-9, 1e-9],
                hold_s: [0.0, 0.0],
                release_s: [1e-9, 1e-9],
                pause_s: [0.0, 0.0],
                ..small(2)
            },
            // Barely damped releases, one sample long movements.
            HumanInputSettings {
                overshoot_fraction: [0.999, 0.999],
                ..small(2)
            },
            HumanInputSettings {
                duration_s: 0.05,
                ..small(2)
            },
        ] {
            let set = generate_human(&robot, &room, &settings).unwrap();
            validate_set(&set, &robot, &room, "extreme").unwrap();
        }
    }

    #[test]
    fn bad_settings_are_refused_naming_the_field() {
        let (robot, room) = defaults();
        let d = HumanInputSettings::default();
        let cases = [
            (HumanInputSettings { count: 0, ..d }, "count"),
            (
                HumanInputSettings {
                    first_id: u32::MAX,
                    count: 2,
                    ..d
                },
                "first_id",
            ),
            (
                HumanInputSettings {
                    duration_s: f64::NAN,
                    ..d
                },
                "duration_s",
            ),
            (
                HumanInputSettings {
                    duration_s: 1e6,
                    ..d
                },
                "duration_s",
            ),
            (
                HumanInputSettings {
                    towards_obstacle_share: 1.5,
                    ..d
                },
                "towards_obstacle_share",
            ),
            (
                HumanInputSettings {
                    speed_fraction: [0.8, 0.2],
                    ..d
                },
                "speed_fraction",
            ),
            (
                HumanInputSettings {
                    speed_fraction: [0.5, 1.2],
                    ..d
                },
                "speed_fraction",
            ),
            (
                HumanInputSettings {
                    rotation_probability: -0.1,
                    ..d
                },
                "rotation_probability",
            ),
            (
                HumanInputSettings {
                    rotation_fraction: [f64::NAN, 1.0],
                    ..d
                },
                "rotation_fraction",
            ),
            (
                HumanInputSettings {
                    onset_s: [0.0, 1.0],
                    ..d
                },
                "onset_s",
            ),
            (
                HumanInputSettings {
                    hold_s: [2.0, f64::INFINITY],
                    ..d
                },
                "hold_s",
            ),
            (
                HumanInputSettings {
                    release_s: [0.5, 0.2],
                    ..d
                },
                "release_s",
            ),
            (
                HumanInputSettings {
                    overshoot_fraction: [0.0, 1.0],
                    ..d
                },
                "overshoot_fraction",
            ),
            (
                HumanInputSettings {
                    pause_s: [-1.0, 1.0],
                    ..d
                },
                "pause_s",
            ),
            (
                HumanInputSettings {
                    initial_pause_probability: 2.0,
                    ..d
                },
                "initial_pause_probability",
            ),
            (
                HumanInputSettings {
                    heading_drift_deg: -1.0,
                    ..d
                },
                "heading_drift_deg",
            ),
            (
                HumanInputSettings {
                    drift_time_s: 0.0,
                    ..d
                },
                "drift_time_s",
            ),
            (
                HumanInputSettings {
                    speed_drift_fraction: 1.5,
                    ..d
                },
                "speed_drift_fraction",
            ),
            (
                HumanInputSettings {
                    reaim_rate_per_s: f64::NAN,
                    ..d
                },
                "reaim_rate_per_s",
            ),
            (
                HumanInputSettings {
                    reaim_angle_deg: 270.0,
                    ..d
                },
                "reaim_angle_deg",
            ),
            (
                HumanInputSettings {
                    reaim_s: [0.0, 0.0],
                    ..d
                },
                "reaim_s",
            ),
            (
                HumanInputSettings {
                    tremor_fraction: 2.0,
                    ..d
                },
                "tremor_fraction",
            ),
            (
                HumanInputSettings {
                    tremor_band_hz: [12.0, 8.0],
                    ..d
                },
                "tremor_band_hz",
            ),
            (
                HumanInputSettings {
                    tremor_bandwidth_hz: -1.0,
                    ..d
                },
                "tremor_bandwidth_hz",
            ),
        ];
        for (settings, field) in cases {
            match generate_human(&robot, &room, &settings) {
                Err(MovementError::Invalid { path, problem }) => {
                    assert_eq!(path, "human generator");
                    assert!(problem.starts_with(field), "{field}: {problem}");
                }
                other => panic!("{field}: {other:?}"),
            }
        }
    }

    /// Five panels: three whole movements, then close-ups of an onset and
    /// of the release with the deepest overshoot among them (tremor visible
    /// in both).
    fn figure() -> String {
        let (robot, room) = defaults();
        let settings = HumanInputSettings {
            count: 3,
            seed: 3,
            ..Default::default()
        };
        let traces = generate_traces(&robot, &room, &settings).unwrap();
        let ts = robot.model.sample_time;
        let mut panels: Vec<TracePanel> = traces
            .iter()
            .map(|(m, _)| TracePanel {
                movement: m,
                window: 0.0..m.duration_s(),
                title: format!(
                    "movement {}: reference velocity (seed {}, defaults)",
                    m.id, settings.seed
                ),
                fit: false,
            })
            .collect();
        // The released stroke whose command dips furthest below zero.
        let (movement, trace, stroke) = traces
            .iter()
            .flat_map(|(m, t)| {
                strokes(&t.phases)
                    .into_iter()
                    .filter(|r| r.end < t.phases.len())
                    .map(move |r| (m, t, r))
            })
            .max_by(|a, b| {
                let dip = |(_, t, r): &(&MovementSpec, &Trace, std::ops::Range<usize>)| {
                    let peak = t.samples[r.clone()]
                        .iter()
                        .map(|v| v[0].hypot(v[1]))
                        .fold(0.0, f64::max);
                    let last_hold = t.samples[r.clone()]
                        .iter()
                        .zip(&t.phases[r.clone()])
                        .rfind(|(_, p)| **p != Phase::Release)
                        .map_or([0.0; 3], |(v, _)| *v);
                    -t.samples[r.clone()]
                        .iter()
                        .map(|v| v[0] * last_hold[0] + v[1] * last_hold[1])
                        .fold(0.0, f64::min)
                        / (peak * peak).max(1e-12)
                };
                dip(a).total_cmp(&dip(b))
            })
            .unwrap();
        let release = stroke
            .clone()
            .find(|&k| trace.phases[k] == Phase::Release)
            .unwrap() as f64
            * ts;
        let end = stroke.end as f64 * ts;
        // A slow onset to a high speed: the most onset samples × speed.
        let (slow, slow_trace, slow_stroke) = traces
            .iter()
            .flat_map(|(m, t)| strokes(&t.phases).into_iter().map(move |r| (m, t, r)))
            .max_by(|a, b| {
                let size = |(_, t, r): &(&MovementSpec, &Trace, std::ops::Range<usize>)| {
                    let onset = t.phases[r.clone()]
                        .iter()
                        .filter(|p| **p == Phase::Onset)
                        .count();
                    let peak = t.samples[r.clone()]
                        .iter()
                        .map(|v| v[0].hypot(v[1]))
                        .fold(0.0, f64::max);
                    onset as f64 * peak
                };
                size(a).total_cmp(&size(b))
            })
            .unwrap();
        let onset = slow_stroke.start as f64 * ts;
        let onset_s = slow_trace.phases[slow_stroke]
            .iter()
            .filter(|p| **p == Phase::Onset)
            .count() as f64
            * ts;
        panels.push(TracePanel {
            movement: slow,
            window: (onset - 0.3).max(0.0)..onset + onset_s + 1.0,
            title: format!(
                "movement {}, close-up: a {onset_s:.2} s minimum-jerk onset, drift and tremor",
                slow.id
            ),
            fit: true,
        });
        panels.push(TracePanel {
            movement,
            window: release - 1.0..end + 0.5,
            title: format!(
                "movement {}, close-up: release with overshoot past zero, then the pause",
                movement.id
            ),
            fit: true,
        });
        traces_svg(&panels, ts, &robot.joystick).unwrap()
    }

    #[test]
    fn the_figure_draws_three_traces_per_panel() {
        let svg = figure();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let polylines = doc
            .descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .count();
        // Three traces and three legend marks per panel, at least.
        assert!(polylines >= 5 * 6, "{polylines} polylines");
    }

    /// Writes `docs/user-input.svg`:
    /// `cargo test --release -p tuner --lib human_input::tests::user_input_figure -- --ignored`.
    #[test]
    #[ignore = "writes docs/user-input.svg"]
    fn user_input_figure() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/user-input.svg");
        std::fs::write(&path, figure()).unwrap();
    }
}
