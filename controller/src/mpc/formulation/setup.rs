//! What one solve fixes before its SQP iterations: the model of the QP's
//! Hessian, the [`Setup`] of the solve, and the small helpers `clamp` and
//! `perp` that every part of the formulation uses.

// Loops over the three joints or components index several arrays at once;
// an index reads better there than zipped iterators.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Vector2, Vector3};

use crate::esdf::EsdfView;
use crate::esdf_layers::EsdfLayers;
use crate::mpc::params::MpcParams;
use crate::robot::{MAX_SPHERES, RobotModel};

/// How much of the cost's curvature the QP's Hessian holds. The SQP builds
/// the most exact one [`SolverSettings::hessian_model`](super::SolverSettings)
/// allows and steps down this list while the Hessian is not positive
/// definite (the QP must be convex).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HessianModel {
    /// The exact Hessian of the cost: the tracking term's, with the
    /// residual's curvature, and the barrier's, each stage's as it is.
    Exact,
    /// The tracking term's exact Hessian and the barrier's curvature with
    /// each stage's negative eigenvalues set to zero.
    ExactTracking,
    /// The tracking term's Gauss-Newton part and the barrier's projected
    /// curvature: positive semidefinite by construction.
    GaussNewton,
}

/// Everything about one solve that does not change between SQP iterations.
#[derive(Clone, Copy)]
pub(crate) struct Setup<'a> {
    pub robot: &'a RobotModel,
    pub esdf: &'a EsdfView<'a>,
    /// The table's layers at the sphere heights, queried instead of `esdf`.
    pub layers: Option<&'a EsdfLayers<'a>>,
    pub np: usize,
    pub nc: usize,
    pub ts: f64,
    /// α·Q_i, the tracking weight per end-effector component.
    pub tracking_weights: [f64; 3],
    /// 1 − α.
    pub barrier_weight: f64,
    pub barrier_scale: f64,
    pub barrier_steepness: f64,
    /// c_3 − r_m, the same for every sphere m (m).
    pub barrier_offset: f64,
    pub q0: Vector3<f64>,
    pub reference: Vector3<f64>,
    /// The last applied command clamped into the velocity box: the hard
    /// acceleration constraint starts from it so that the hard set is never
    /// empty. The jerk rows use it too (a command outside the box was never
    /// feasible, and a huge one would overflow the rows).
    pub previous_in_box: Vector3<f64>,
    /// The command before, clamped the same way.
    pub before_previous: Vector3<f64>,
    /// L1 weight ρ of every soft row.
    pub soft_penalty: f64,
    /// Levenberg-Marquardt term added to the Hessian diagonal.
    pub regularization: f64,
    /// The most exact model the QP's Hessian is built with
    /// ([`SolverSettings::hessian_model`](super::SolverSettings)).
    pub hessian_model: HessianModel,
    pub velocity_max: Vector3<f64>,
    /// a_max·Ts: the largest velocity change per step.
    pub acceleration_step: Vector3<f64>,
    /// j_max·Ts²: the largest second difference of velocity per step.
    pub jerk_step: Vector3<f64>,
    /// Per sphere, the first sphere on the same link at the same planar
    /// offset (itself if none): their centres project onto the same point,
    /// so the curvature pass takes their summed planar terms through the
    /// kinematic chain once. On the C-arm, 12 spheres stand on 8 such points.
    pub planar_leader: [usize; MAX_SPHERES],
}

impl<'a> Setup<'a> {
    /// Collects the data of one solve. Inputs must have been validated.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        robot: &'a RobotModel,
        esdf: &'a EsdfView<'a>,
        layers: Option<&'a EsdfLayers<'a>>,
        params: &MpcParams,
        q0: [f64; 3],
        reference: [f64; 3],
        previous: [f64; 3],
        before_previous: [f64; 3],
        soft_penalty: f64,
        regularization: f64,
    ) -> Self {
        let ts = robot.sample_time;
        let limits = &robot.limits;
        let velocity_max = Vector3::from(limits.velocity_max);
        let in_box = |p: [f64; 3]| Vector3::from(p).zip_map(&velocity_max, |p, v| clamp(p, -v, v));
        let alpha = params.blending;
        let mut planar_leader = [0; MAX_SPHERES];
        for (i, (leader, sphere)) in planar_leader
            .iter_mut()
            .zip(robot.spheres.iter())
            .enumerate()
        {
            *leader = robot.spheres[..i]
                .iter()
                .position(|other| {
                    other.link == sphere.link
                        && other.offset[0] == sphere.offset[0]
                        && other.offset[1] == sphere.offset[1]
                })
                .unwrap_or(i);
        }
        Setup {
            robot,
            esdf,
            layers,
            np: params.prediction_horizon,
            nc: params.control_horizon,
            ts,
            tracking_weights: params.tracking_weights.map(|w| alpha * w),
            barrier_weight: 1.0 - alpha,
            barrier_scale: params.barrier_scale,
            barrier_steepness: params.barrier_steepness,
            barrier_offset: params.barrier_offset,
            q0: Vector3::from(q0),
            reference: Vector3::from(reference),
            previous_in_box: in_box(previous),
            before_previous: in_box(before_previous),
            soft_penalty,
            regularization,
            hessian_model: HessianModel::Exact,
            velocity_max,
            acceleration_step: Vector3::from(limits.acceleration_max) * ts,
            jerk_step: Vector3::from(limits.jerk_max) * (ts * ts),
            planar_leader,
        }
    }

    /// Number of decision variables, 3·N_c.
    pub fn variables(&self) -> usize {
        3 * self.nc
    }

    /// Number of QP rows: positions 3·N_p, accelerations 3·(N_c − 1) (the
    /// first step is a variable bound), jerks 3·N_c, end-effector 3·N_c.
    pub fn rows(&self) -> usize {
        3 * self.np + 9 * self.nc - 3
    }

    pub(super) fn acceleration_rows_start(&self) -> usize {
        3 * self.np
    }

    pub(super) fn jerk_rows_start(&self) -> usize {
        3 * self.np + 3 * (self.nc - 1)
    }

    pub(super) fn ee_rows_start(&self) -> usize {
        3 * self.np + 6 * self.nc - 3
    }

    /// Hold count `c(k, j)`: how often input `j` enters `q_k`.
    pub fn hold_count(&self, k: usize, j: usize) -> f64 {
        if j + 1 < self.nc {
            if j < k { 1.0 } else { 0.0 }
        } else {
            (k + 1).saturating_sub(self.nc) as f64
        }
    }

    /// Velocity bounds of input block `j`: the box, intersected for `u_0`
    /// with the acceleration step from the (clamped) previous command.
    pub fn input_bounds(&self, j: usize) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = -self.velocity_max;
        let mut hi = self.velocity_max;
        if j == 0 {
            lo = lo.sup(&(self.previous_in_box - self.acceleration_step));
            hi = hi.inf(&(self.previous_in_box + self.acceleration_step));
        }
        (lo, hi)
    }

    /// The plan that slows every joint by one acceleration step per input
    /// from the previous command (clamped into the velocity box) until it
    /// is at rest: hard-feasible by construction (each input within the
    /// box and one acceleration step of the one before).
    pub fn braking_plan(&self, u: &mut [[f64; 3]]) {
        let mut speed = self.previous_in_box;
        for uj in u.iter_mut().take(self.nc) {
            for i in 0..3 {
                speed[i] = braked(speed[i], self.velocity_max[i], self.acceleration_step[i]);
                uj[i] = speed[i];
            }
        }
        // A no-op for a finite history; a guard against rounding.
        self.project_hard(u);
    }

    /// Moves `u` onto the hard constraint set (velocity box and acceleration
    /// steps) by clamping each input into the interval its predecessor
    /// allows. The interval always contains the predecessor, which is inside
    /// the box, so it is never empty. A feasible `u` is unchanged.
    pub fn project_hard(&self, u: &mut [[f64; 3]]) {
        let mut before = self.previous_in_box;
        for (j, uj) in u.iter_mut().take(self.nc).enumerate() {
            for i in 0..3 {
                let (lo, hi) = if j == 0 {
                    let (lo, hi) = self.input_bounds(0);
                    (lo[i], hi[i])
                } else {
                    (
                        f64::max(-self.velocity_max[i], before[i] - self.acceleration_step[i]),
                        f64::min(self.velocity_max[i], before[i] + self.acceleration_step[i]),
                    )
                };
                // NaN compares false everywhere: send it to the interval's middle.
                uj[i] = if uj[i].is_nan() {
                    0.5 * (lo + hi)
                } else {
                    clamp(uj[i], lo, hi)
                };
            }
            before = Vector3::from(*uj);
        }
    }
}

/// One sample of braking: `v` clamped into `±v_max`, then one
/// acceleration `step` closer to zero, not past it (the safe command's rule
/// and the braking plan's).
pub(crate) fn braked(v: f64, v_max: f64, step: f64) -> f64 {
    let v = clamp(v, -v_max.abs(), v_max.abs());
    let slowed = libm::fabs(v) - step.abs();
    if slowed > 0.0 {
        libm::copysign(slowed, v)
    } else {
        0.0
    }
}

/// `x` limited to `[lo, hi]`; `lo ≤ hi` is the caller's invariant.
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    f64::min(f64::max(x, lo), hi)
}
/// Counter-clockwise quarter turn.
pub(crate) fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}
