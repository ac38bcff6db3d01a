//! The six performance metrics of one movement (paper eqs. 8-14).
//!
//! Every formula and edge-case convention is written out in
//! `docs/METRICS.md`; the doc comment of each field repeats the short form.
//! Samples are indexed `g = 0..N-1` here (the paper counts from 1).

use thiserror::Error;

/// The samples of one movement that the metrics read, as parallel slices.
#[derive(Clone, Copy, Debug)]
pub struct TrajectoryView<'a> {
    /// Sample times (s), strictly increasing.
    pub time: &'a [f64],
    /// End-effector pose `(x, y, θ)` per sample (m, m, rad).
    pub ee_pose: &'a [[f64; 3]],
    /// Joint velocities per sample (m/s or rad/s): the commands applied.
    pub joint_velocity: &'a [[f64; 3]],
    /// Minimum exact clearance over the collision spheres per sample (m),
    /// measured from the sphere centres as in the paper.
    pub min_clearance: &'a [f64],
    /// The controller's measured computation time per sample (s).
    pub solve_time: &'a [f64],
}

/// Thresholds the metrics need, with the paper's or documented defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricSettings {
    /// `d_safe` of `t_ob` (m). The paper uses the sphere radius `r_cs`.
    pub safe_distance: f64,
    /// Below this end-effector speed (m/s) the curvature `|ω/v|` is
    /// undefined and the sample is left out of `f_cc`.
    pub curvature_min_speed: f64,
    /// Per-joint deadband on the acceleration for `f_vs`: accelerations with
    /// a smaller magnitude count as sign 0, so numerical noise around a
    /// constant velocity is not counted as oscillation.
    pub acceleration_deadband: [f64; 3],
}

impl MetricSettings {
    /// The defaults used by the tuner: `d_safe = r_cs`, curvature ignored
    /// below 1 mm/s, acceleration deadband 1 % of each joint's limit.
    pub fn for_robot(robot: &controller::RobotModel) -> Self {
        let radius = robot.spheres.iter().map(|s| s.radius).fold(0.0, f64::max);
        MetricSettings {
            safe_distance: radius,
            curvature_min_speed: 1e-3,
            acceleration_deadband: robot.limits.acceleration_max.map(|a| 0.01 * a),
        }
    }
}

/// The six metrics of one movement, in the paper's units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    /// `d_ob` (m): minimum clearance over samples and spheres.
    pub obstacle_proximity: f64,
    /// `t_ob` (%): share of the movement's duration with the minimum
    /// clearance at or below `d_safe`.
    pub time_near_obstacles: f64,
    /// `f_ps` (m): `Σ‖Δp_{g+1} − Δp_g‖² / S` with `S` the path length.
    pub path_smoothness: f64,
    /// `f_cc`: `Σ|κ_{g+1} − κ_g| / S` over consecutive samples where the
    /// curvature is defined.
    pub curvature_change: f64,
    /// `f_vs`: the acceleration zero-crossing rate, summed over the joints.
    pub velocity_smoothness: f64,
    /// `t_C` (s): mean controller computation time per sample.
    pub computation_time: f64,
}

/// Why the metrics of a trajectory cannot be computed.
#[derive(Debug, Error, PartialEq)]
pub enum MetricsError {
    /// The slices do not all have the same length.
    #[error("trajectory field `{field}` has {actual} samples, `time` has {expected}")]
    LengthMismatch {
        /// The field whose length differs.
        field: &'static str,
        /// Length of `time`.
        expected: usize,
        /// Length of the field.
        actual: usize,
    },
    /// Too few samples for second differences.
    #[error("a trajectory needs at least 3 samples, got {0}")]
    TooShort(usize),
    /// A value is NaN or infinite.
    #[error("trajectory field `{field}` is not finite at sample {sample}")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Sample index.
        sample: usize,
    },
    /// Time does not strictly increase.
    #[error("time does not increase at sample {0}")]
    TimeNotIncreasing(usize),
}

fn check(view: &TrajectoryView<'_>) -> Result<(), MetricsError> {
    let n = view.time.len();
    let lengths = [
        ("ee_pose", view.ee_pose.len()),
        ("joint_velocity", view.joint_velocity.len()),
        ("min_clearance", view.min_clearance.len()),
        ("solve_time", view.solve_time.len()),
    ];
    for (field, actual) in lengths {
        if actual != n {
            return Err(MetricsError::LengthMismatch {
                field,
                expected: n,
                actual,
            });
        }
    }
    if n < 3 {
        return Err(MetricsError::TooShort(n));
    }
    fn first_non_finite<'v, const W: usize>(
        rows: impl Iterator<Item = &'v [f64; W]>,
    ) -> Option<usize> {
        rows.enumerate()
            .find(|(_, row)| !row.iter().all(|v| v.is_finite()))
            .map(|(g, _)| g)
    }
    let scalar = |values: &'_ [f64]| first_non_finite(values.iter().map(core::array::from_ref));
    let checks = [
        ("time", scalar(view.time)),
        ("ee_pose", first_non_finite(view.ee_pose.iter())),
        (
            "joint_velocity",
            first_non_finite(view.joint_velocity.iter()),
        ),
        ("min_clearance", scalar(view.min_clearance)),
        ("solve_time", scalar(view.solve_time)),
    ];
    if let Some((field, Some(sample))) = checks.into_iter().find(|(_, bad)| bad.is_some()) {
        return Err(MetricsError::NonFinite { field, sample });
    }
    if let Some(g) = (1..n).find(|&g| view.time[g] <= view.time[g - 1]) {
        return Err(MetricsError::TimeNotIncreasing(g));
    }
    Ok(())
}

/// Wraps an angle difference into `(−π, π]`, so that a heading passing ±π
/// is not read as a full turn.
fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    let w = a - two_pi * (a / two_pi).round();
    if w <= -core::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

fn sign_with_deadband(a: f64, deadband: f64) -> f64 {
    if a > deadband {
        1.0
    } else if a < -deadband {
        -1.0
    } else {
        0.0
    }
}

/// Curvature `|ω/v|` between samples `g` and `g+1`, or `None` where the
/// speed is below `min_speed` and curvature is undefined.
pub fn curvature(p0: &[f64; 3], p1: &[f64; 3], dt: f64, min_speed: f64) -> Option<f64> {
    let speed = (p1[0] - p0[0]).hypot(p1[1] - p0[1]) / dt;
    (speed >= min_speed).then(|| (wrap_angle(p1[2] - p0[2]) / dt).abs() / speed)
}

/// Computes the six metrics of one movement.
pub fn compute(
    view: &TrajectoryView<'_>,
    settings: &MetricSettings,
) -> Result<Metrics, MetricsError> {
    check(view)?;
    let n = view.time.len();
    let duration = view.time[n - 1] - view.time[0];

    let obstacle_proximity = view
        .min_clearance
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);

    // Left-point rule: interval [t_g, t_{g+1}) is near an obstacle when
    // sample g is.
    let near: f64 = (0..n - 1)
        .filter(|&g| view.min_clearance[g] <= settings.safe_distance)
        .map(|g| view.time[g + 1] - view.time[g])
        .sum();
    let time_near_obstacles = 100.0 * near / duration;

    let step = |g: usize| {
        let (a, b) = (view.ee_pose[g - 1], view.ee_pose[g]);
        [b[0] - a[0], b[1] - a[1]]
    };
    let path_length: f64 = (1..n).map(|g| step(g)[0].hypot(step(g)[1])).sum();
    let second_differences: f64 = (1..n - 1)
        .map(|g| {
            let (d0, d1) = (step(g), step(g + 1));
            (d1[0] - d0[0]).powi(2) + (d1[1] - d0[1]).powi(2)
        })
        .sum();
    // A movement that does not move has no path to be smooth or curved along.
    let per_length = |total: f64| {
        if path_length > 0.0 {
            total / path_length
        } else {
            0.0
        }
    };
    let path_smoothness = per_length(second_differences);

    let kappa = |g: usize| {
        curvature(
            &view.ee_pose[g],
            &view.ee_pose[g + 1],
            view.time[g + 1] - view.time[g],
            settings.curvature_min_speed,
        )
    };
    let curvature_total: f64 = (0..n - 2)
        .filter_map(|g| Some((kappa(g + 1)? - kappa(g)?).abs()))
        .sum();
    let curvature_change = per_length(curvature_total);

    let mut velocity_smoothness = 0.0;
    for joint in 0..3 {
        let deadband = settings.acceleration_deadband[joint];
        let acceleration_sign = |g: usize| {
            let a = (view.joint_velocity[g + 1][joint] - view.joint_velocity[g][joint])
                / (view.time[g + 1] - view.time[g]);
            sign_with_deadband(a, deadband)
        };
        let changes: f64 = (1..n - 1)
            .map(|g| (acceleration_sign(g) - acceleration_sign(g - 1)).abs())
            .sum();
        velocity_smoothness += changes / (n - 1) as f64;
    }

    let computation_time = view.solve_time.iter().sum::<f64>() / n as f64;

    Ok(Metrics {
        obstacle_proximity,
        time_near_obstacles,
        path_smoothness,
        curvature_change,
        velocity_smoothness,
        computation_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SETTINGS: MetricSettings = MetricSettings {
        safe_distance: 0.4,
        curvature_min_speed: 1e-3,
        acceleration_deadband: [1e-6; 3],
    };

    struct Owned {
        time: Vec<f64>,
        pose: Vec<[f64; 3]>,
        velocity: Vec<[f64; 3]>,
        clearance: Vec<f64>,
        solve: Vec<f64>,
    }

    impl Owned {
        fn new(n: usize, dt: f64, pose: impl Fn(f64) -> [f64; 3]) -> Self {
            let time: Vec<f64> = (0..n).map(|g| g as f64 * dt).collect();
            Owned {
                pose: time.iter().map(|&t| pose(t)).collect(),
                velocity: vec![[0.1, 0.0, 0.0]; n],
                clearance: vec![1.0; n],
                solve: vec![2e-5; n],
                time,
            }
        }
        fn view(&self) -> TrajectoryView<'_> {
            TrajectoryView {
                time: &self.time,
                ee_pose: &self.pose,
                joint_velocity: &self.velocity,
                min_clearance: &self.clearance,
                solve_time: &self.solve,
            }
        }
    }

    #[test]
    fn straight_line_is_smooth_and_uncurved() {
        let traj = Owned::new(200, 0.05, |t| [1.0 + 0.2 * t, 2.0 - 0.1 * t, 0.3]);
        let m = compute(&traj.view(), &SETTINGS).unwrap();
        assert!(m.path_smoothness < 1e-20, "{}", m.path_smoothness);
        assert_eq!(m.curvature_change, 0.0);
        assert_eq!(m.velocity_smoothness, 0.0);
        assert_eq!(m.time_near_obstacles, 0.0);
        assert_eq!(m.obstacle_proximity, 1.0);
        assert!((m.computation_time - 2e-5).abs() < 1e-18);
    }

    #[test]
    fn circle_has_curvature_one_over_radius_and_no_curvature_change() {
        let (radius, omega) = (0.5, 0.4);
        let pose = |t: f64| {
            let a = omega * t;
            // Heading tangent to the circle: θ = a + π/2.
            [
                radius * a.cos(),
                radius * a.sin(),
                a + core::f64::consts::FRAC_PI_2,
            ]
        };
        let dt = 0.01;
        let k = curvature(&pose(1.0), &pose(1.0 + dt), dt, 1e-3).unwrap();
        // The chord is slightly shorter than the arc: κ = θ/(2R sin(θ/2)).
        let dtheta = omega * dt;
        let chord_kappa = dtheta / (2.0 * radius * (dtheta / 2.0).sin());
        assert!((k - chord_kappa).abs() < 1e-9);
        assert!((k - 1.0 / radius).abs() < 1e-5);
        let traj = Owned::new(300, dt, pose);
        let m = compute(&traj.view(), &SETTINGS).unwrap();
        assert!(m.curvature_change < 1e-9, "{}", m.curvature_change);
        // f_ps of a circle sampled at the chord angle φ: each second
        // difference has length 2·chord·sin(φ/2); S = (N-1)·chord.
        let chord = 2.0 * radius * (dtheta / 2.0).sin();
        let second = 2.0 * chord * (dtheta / 2.0).sin();
        let expected = 298.0 * second * second / (299.0 * chord);
        assert!((m.path_smoothness - expected).abs() < 1e-12 * expected.max(1.0));
    }

    #[test]
    fn heading_through_pi_is_not_a_turn() {
        let k = curvature(&[0.0, 0.0, 3.1], &[0.01, 0.0, -3.1], 0.05, 1e-3).unwrap();
        let expected = (2.0 * core::f64::consts::PI - 6.2) / 0.05 / 0.2;
        assert!((k - expected).abs() < 1e-9, "{k} vs {expected}");
    }

    #[test]
    fn known_oscillation_has_known_zero_crossing_count() {
        // Joint 1 velocity alternates +, -, +, ... every sample: accelerations
        // alternate in sign, so every consecutive pair changes by 2.
        let n = 11;
        let mut traj = Owned::new(n, 0.1, |t| [t, 0.0, 0.0]);
        for (g, v) in traj.velocity.iter_mut().enumerate() {
            v[0] = if g % 2 == 0 { 0.1 } else { -0.1 };
        }
        let m = compute(&traj.view(), &SETTINGS).unwrap();
        // n-1 = 10 accelerations, 9 sign changes of size 2.
        assert!((m.velocity_smoothness - 18.0 / 10.0).abs() < 1e-12);

        // One ramp up and one ramp down: a single crossing (+1 → −1).
        let mut ramp = Owned::new(n, 0.1, |t| [t, 0.0, 0.0]);
        for (g, v) in ramp.velocity.iter_mut().enumerate() {
            v[1] = if g <= 5 {
                0.02 * g as f64
            } else {
                0.02 * (10 - g) as f64
            };
        }
        let m = compute(&ramp.view(), &SETTINGS).unwrap();
        assert!((m.velocity_smoothness - 2.0 / 10.0).abs() < 1e-12);
    }

    #[test]
    fn deadband_hides_noise() {
        let mut traj = Owned::new(50, 0.05, |t| [t, 0.0, 0.0]);
        for (g, v) in traj.velocity.iter_mut().enumerate() {
            v[2] = 1e-6 * if g % 2 == 0 { 1.0 } else { -1.0 };
        }
        let settings = MetricSettings {
            acceleration_deadband: [1e-3; 3],
            ..SETTINGS
        };
        assert_eq!(
            compute(&traj.view(), &settings)
                .unwrap()
                .velocity_smoothness,
            0.0
        );
        assert!(
            compute(&traj.view(), &SETTINGS)
                .unwrap()
                .velocity_smoothness
                > 1.0
        );
    }

    #[test]
    fn time_near_obstacles_uses_left_point_intervals() {
        let mut traj = Owned::new(11, 0.1, |t| [t, 0.0, 0.0]);
        // Samples 2, 3 and 10 are within d_safe: intervals 2 and 3 count
        // (the last sample starts no interval).
        for g in [2, 3, 10] {
            traj.clearance[g] = 0.35;
        }
        traj.clearance[3] = 0.4; // at d_safe counts as near
        let m = compute(&traj.view(), &SETTINGS).unwrap();
        assert!((m.time_near_obstacles - 20.0).abs() < 1e-9);
        assert_eq!(m.obstacle_proximity, 0.35);
    }

    #[test]
    fn standing_still_is_zero_not_nan() {
        let traj = Owned::new(20, 0.05, |_| [1.0, 1.0, 0.0]);
        let m = compute(&traj.view(), &SETTINGS).unwrap();
        assert_eq!(m.path_smoothness, 0.0);
        assert_eq!(m.curvature_change, 0.0);
    }

    #[test]
    fn bad_trajectories_are_named() {
        let mut traj = Owned::new(10, 0.05, |t| [t, 0.0, 0.0]);
        traj.clearance.pop();
        assert!(matches!(
            compute(&traj.view(), &SETTINGS),
            Err(MetricsError::LengthMismatch {
                field: "min_clearance",
                ..
            })
        ));
        let mut traj = Owned::new(10, 0.05, |t| [t, 0.0, 0.0]);
        traj.pose[4][2] = f64::NAN;
        assert_eq!(
            compute(&traj.view(), &SETTINGS),
            Err(MetricsError::NonFinite {
                field: "ee_pose",
                sample: 4
            })
        );
        let mut traj = Owned::new(10, 0.05, |t| [t, 0.0, 0.0]);
        traj.time[6] = traj.time[5];
        assert_eq!(
            compute(&traj.view(), &SETTINGS),
            Err(MetricsError::TimeNotIncreasing(6))
        );
        let traj = Owned::new(2, 0.05, |t| [t, 0.0, 0.0]);
        assert_eq!(
            compute(&traj.view(), &SETTINGS),
            Err(MetricsError::TooShort(2))
        );
    }
}
