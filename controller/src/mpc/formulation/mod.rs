//! The condensed NLP of paper eqs. 1-6: evaluation of cost and constraints
//! along the predicted trajectory, the exact gradient, the convexified
//! Gauss-Newton Hessian and the linearized constraint rows.
//!
//! Everything here works on the decision vector `u = (u_0, …, u_{N_c-1})`
//! and writes into a [`QpSink`], so it can be checked without a QP solver.
//!
//! Indices: `k` is a stage, `j`, `l` are input blocks (3 variables each). The
//! state `q_k = q_0 + Ts·Σ_j c(k, j)·u_j` with the hold count
//! `c(k, j) = [j < k]` for `j < N_c − 1` and `max(0, k − N_c + 1)` for the last
//! input, which is held from stage `N_c − 1` on.

// Loops over the three joints or components index several arrays at once;
// an index reads better there than zipped iterators.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix3, Vector3};

use crate::esdf_layers::{LANES, PlanarBatch};
use crate::kinematics::{LinkFrames, rail_heading};
use crate::robot::MAX_SPHERES;

mod barrier;
mod convexify;
mod linearization;
mod setup;
mod stages;
#[cfg(test)]
mod tests;
mod tracking;

pub use setup::HessianModel;
pub(crate) use setup::{Setup, braked, clamp};
pub(crate) use stages::Stages;

use barrier::{PlanarCurvature, barrier_hessian, barrier_stage};
pub(crate) use linearization::{QpParts, QpSink, build_qp, hessian};
use tracking::{ee_jacobian, ee_jacobian_rate, tracking_second_order};

/// Values of the NLP at one point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Evaluation {
    /// α·Σ tracking + (1 − α)·Σ barrier.
    pub cost: f64,
    /// Σ of soft-row violations in row units (what ρ multiplies).
    pub soft_violation: f64,
    /// Largest violation of any constraint, hard or soft, in its natural
    /// unit (m, rad, m/s, rad/s).
    pub max_violation: f64,
}

impl Evaluation {
    /// The L1 merit `cost + ρ·Σ soft violations`.
    pub fn merit(&self, soft_penalty: f64) -> f64 {
        self.cost + soft_penalty * self.soft_violation
    }
}

fn excess(value: f64, bound: f64) -> f64 {
    f64::max(libm::fabs(value) - bound, 0.0)
}

/// How much of the stage data an evaluation stores besides the values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Derivatives {
    /// Cost and violations only.
    None,
    /// Also what the gradient and the rows need, and the sphere terms and
    /// frames a later [`curvature`] pass at the same point reads; the
    /// curvature blocks keep the values of the last pass (for an SQP step
    /// that keeps its Hessian).
    Gradient,
    /// [`Derivatives::Gradient`], then the [`curvature`] pass.
    Hessian,
}

/// Evaluates cost and constraint violations at `u` (length ≥ N_c) and
/// stores the stage data that `derivatives` asks for.
pub(crate) fn evaluate<const N: usize>(
    setup: &Setup,
    u: &[[f64; 3]],
    stages: &mut Stages<N>,
    derivatives: Derivatives,
) -> Evaluation {
    let curvature_wanted = derivatives == Derivatives::Hessian;
    let derivatives = derivatives != Derivatives::None;
    let robot = setup.robot;
    let limits = &robot.limits;
    let mut tracking = 0.0;
    let mut barrier = 0.0;
    let mut soft = 0.0;
    let mut worst = 0.0f64;
    let mut q = setup.q0;
    let mut before = setup.previous_in_box;
    let mut before_that = setup.before_previous;
    let mut start_jacobian = Matrix3::zeros();
    let rail = rail_heading(robot);
    // A stage's distance queries, renewed per stage.
    let mut batch = PlanarBatch::INVALID;
    for k in 0..=setup.np {
        let frames = LinkFrames::on_rail(robot, rail, &[q.x, q.y, q.z]);
        if k >= 1 {
            // Barrier and position limits on q_k, k = 1..N_p.
            if derivatives && let Some(slot) = stages.stage_frames.get_mut(k - 1) {
                *slot = frames;
            }
            let gradient = barrier_stage(
                setup,
                &frames,
                k - 1,
                stages,
                derivatives,
                &mut batch,
                &mut barrier,
            );
            if derivatives {
                stages.barrier_gradient[k - 1] = gradient;
            }
            for i in 0..3 {
                let out = f64::max(
                    f64::max(limits.position_min[i] - q[i], q[i] - limits.position_max[i]),
                    0.0,
                );
                soft += out / setup.ts;
                worst = worst.max(out);
            }
        }
        if k == setup.np {
            break;
        }
        let held = Vector3::from(u[k.min(setup.nc - 1)]);
        if k < setup.nc {
            let jacobian = ee_jacobian(robot, &frames);
            if k == 0 {
                start_jacobian = jacobian;
            }
            let velocity = jacobian * held;
            let error = velocity - setup.reference;
            // The bound is on the velocity at the measured state's Jacobian
            // (see the module documentation): linear in u.
            let bounded_velocity = start_jacobian * held;
            for i in 0..3 {
                tracking += setup.tracking_weights[i] * error[i] * error[i];
                let ee = excess(bounded_velocity[i], robot.ee_velocity_max[i]);
                let jerk = excess(
                    held[i] - 2.0 * before[i] + before_that[i],
                    setup.jerk_step[i],
                );
                soft += ee + jerk;
                let box_excess = excess(held[i], setup.velocity_max[i]);
                let step_excess = excess(held[i] - before[i], setup.acceleration_step[i]);
                worst = worst.max(ee).max(jerk).max(box_excess).max(step_excess);
            }
            if derivatives {
                stages.ee_jacobian[k] = jacobian;
                stages.ee_velocity[k] = velocity;
                stages.ee_jacobian_rate[k] = ee_jacobian_rate(robot, &frames, &held) * setup.ts;
            }
            before_that = before;
            before = held;
        }
        q += held * setup.ts;
    }
    if curvature_wanted {
        curvature(setup, u, stages);
    }
    Evaluation {
        cost: tracking + setup.barrier_weight * barrier,
        soft_violation: soft,
        max_violation: worst,
    }
}

/// The curvature blocks at `u` from the terms the last evaluation with
/// derivatives stored there: the barrier's exact Hessian per stage and the
/// tracking residual's second order. Separate from [`evaluate`] so that an
/// SQP step can be evaluated first without them: where the KKT test at the
/// new iterate passes (the median closed-loop solve), the Hessian there is
/// never needed. It reads the frames, centres and sphere terms that
/// evaluation stored; neither the ESDF nor the kinematics are computed again.
pub(crate) fn curvature<const N: usize>(setup: &Setup, u: &[[f64; 3]], stages: &mut Stages<N>) {
    let robot = setup.robot;
    for k in 1..=setup.np.min(N) {
        let frames = &stages.stage_frames[k - 1];
        // Spheres on one planar point share the centre's Jacobian and the
        // chain's second derivatives: their planar terms are summed first
        // and taken through the chain once per point (12 spheres, 8 points
        // on the C-arm).
        let mut points = [PlanarCurvature::ZERO; MAX_SPHERES];
        let terms = &stages.sphere_terms[k - 1];
        let [x, y, _] = &stages.distance_cache[k - 1].centre;
        for index in 0..robot.spheres.len().min(LANES) {
            let term = terms.get(index);
            if term.slope != 0.0 || term.bend != 0.0 {
                let leader = setup.planar_leader.get(index).copied().unwrap_or(index);
                if let Some(point) = points.get_mut(leader) {
                    point.add(&term, [x[index], y[index]]);
                }
            }
        }
        let mut curvature = Matrix3::zeros();
        for (point, sphere) in points.iter().zip(robot.spheres.iter()) {
            if point.used {
                curvature += barrier_hessian(frames, sphere.link.index(), point);
            }
        }
        let exact = (curvature + curvature.transpose()) * 0.5;
        stages.barrier_curvature[k - 1] = if exact.iter().all(|x| x.is_finite()) {
            exact
        } else {
            Matrix3::zeros()
        };
    }
    let weights = Vector3::from(setup.tracking_weights);
    let start = LinkFrames::new(robot, &[setup.q0.x, setup.q0.y, setup.q0.z]);
    for (k, uk) in u.iter().enumerate().take(setup.nc.min(N)) {
        let frames = if k == 0 {
            &start
        } else {
            &stages.stage_frames[k - 1]
        };
        let error = stages.ee_velocity[k] - setup.reference;
        let w = error.component_mul(&weights) * 2.0;
        let (curvature, coupling) = tracking_second_order(robot, frames, &Vector3::from(*uk), &w);
        stages.tracking_curvature[k] = curvature * (setup.ts * setup.ts);
        stages.tracking_coupling[k] = coupling * setup.ts;
    }
}
