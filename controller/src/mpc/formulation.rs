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

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::esdf::EsdfView;
use crate::esdf_layers::{EsdfLayers, LANES, PlanarBatch, PlanarDistance};
use crate::kinematics::{LinkFrames, rail_heading, sphere_centre};
use crate::robot::{MAX_SPHERES, RobotModel};

use super::params::MpcParams;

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

    fn acceleration_rows_start(&self) -> usize {
        3 * self.np
    }

    fn jerk_rows_start(&self) -> usize {
        3 * self.np + 3 * (self.nc - 1)
    }

    fn ee_rows_start(&self) -> usize {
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

/// `x` limited to `[lo, hi]`; `lo ≤ hi` is the caller's invariant.
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    f64::min(f64::max(x, lo), hi)
}

/// Bound on how fast the interpolated ESDF distance changes per metre the
/// query point moves. The table holds distances (1-Lipschitz), so each
/// spline gradient component is a blend of differences of at most one
/// voxel per voxel and the gradient norm is at most √3; 2 leaves room for
/// the f32 rounding of the table. With it a sphere whose last looked-up
/// distance, minus this times the distance its centre moved since, is
/// beyond the barrier's cutoff contributes exactly zero without a lookup.
/// Most spheres are far from every obstacle most of the time, and the
/// lookups were a quarter of a solve's instructions. (With layers a stage's
/// queries now run as one batch whenever any sphere needs one, so there the
/// skip saves the stage's batch only when it answers every sphere; at the
/// paper's c2 = 20 it never fires in the closed loop.)
const DISTANCE_LIPSCHITZ: f64 = 2.0;

/// `ln(2⁵³)`: where `exp(−z)` drops below the unit roundoff.
const BARRIER_CUTOFF: f64 = 36.736_800_569_677_1;

/// The sigmoid barrier `c1 / (1 + exp(c2·(sd − c3)))` and its first and
/// second derivative in `sd`. Written with `exp` of a non-positive argument
/// only, so that no intermediate overflows for any finite `sd`, and without
/// a branch (the cases are selects), so that the evaluation's loop over a
/// stage's spheres runs it in vector lanes.
#[inline(always)]
pub(crate) fn sigmoid_barrier(sd: f64, c1: f64, c2: f64, c3: f64) -> (f64, f64, f64) {
    let z = c2 * (sd - c3);
    // p = 1 / (1 + e^z) and 1 − p, each from e^{-|z|} ∈ (0, 1].
    let e = crate::math::exp(-libm::fabs(z));
    let inverse = 1.0 / (1.0 + e);
    let (p, one_minus_p) = if z > 0.0 {
        (e * inverse, inverse)
    } else {
        (inverse, e * inverse)
    };
    let spread = p * one_minus_p;
    // Beyond the cutoff the term is below c1·2⁻⁵³, under the resolution of
    // one barrier term: exactly zero.
    if z > BARRIER_CUTOFF {
        (0.0, 0.0, 0.0)
    } else {
        (
            c1 * p,
            -c1 * c2 * spread,
            c1 * c2 * c2 * spread * (one_minus_p - p),
        )
    }
}

/// The planar part of the barrier's curvature at one planar point, summed
/// over its spheres: `A = Σ (B''·∇sd ∇sdᵀ + B'·∇²sd)` (x-y blocks, as
/// `(xx, xy, yy)`) and `b = Σ B'·∇sd`, with the point's centre.
#[derive(Clone, Copy)]
struct PlanarCurvature {
    curvature: [f64; 3],
    slope: [f64; 2],
    centre: [f64; 2],
    used: bool,
}

impl PlanarCurvature {
    const ZERO: Self = PlanarCurvature {
        curvature: [0.0; 3],
        slope: [0.0; 2],
        centre: [0.0; 2],
        used: false,
    };

    /// Adds one sphere's term, found at `centre` (the x-y of every sphere
    /// of the point).
    #[inline(always)]
    fn add(&mut self, term: &SphereTerm, centre: [f64; 2]) {
        let [nx, ny] = term.gradient;
        let [hxx, hxy, hyy] = term.hessian;
        let (slope, bend) = (term.slope, term.bend);
        self.curvature[0] += bend * nx * nx + slope * hxx;
        self.curvature[1] += bend * nx * ny + slope * hxy;
        self.curvature[2] += bend * ny * ny + slope * hyy;
        self.slope[0] += slope * nx;
        self.slope[1] += slope * ny;
        self.centre = centre;
        self.used = true;
    }
}

/// A planar point's exact barrier Hessian in `q` (its gradient is the sum
/// of its spheres' [`barrier_gradient`]s): per sphere
/// `B''·∇sd ∇sdᵀ + B'·(J_cᵀ ∇²sd J_c + Σ_a ∂sd/∂c_a ∂²c_a/∂q²)`, with `J_c`
/// the planar Jacobian of the centre `c` (heights are fixed, so only the
/// x-y block of the ESDF Hessian enters), which is `J_cᵀ A J_c` plus the
/// chain's term in `b` for the sums of [`PlanarCurvature`]. For revolute
/// joints `i, j` of a planar chain, `∂²c/∂q_i∂q_j = −(c − o_{max(i, j)})`,
/// `o` the joint origin; the prismatic rail contributes no second
/// derivative.
fn barrier_hessian(frames: &LinkFrames, link: usize, point: &PlanarCurvature) -> Matrix3<f64> {
    let [axx, axy, ayy] = point.curvature;
    let b = Vector2::from(point.slope);
    let c = Vector2::from(point.centre);
    let columns = centre_jacobian_columns(frames, link, &c);
    let a_times = |v: &Vector2<f64>| Vector2::new(axx * v.x + axy * v.y, axy * v.x + ayy * v.y);
    let ac = [
        a_times(&columns[0]),
        a_times(&columns[1]),
        a_times(&columns[2]),
    ];
    // Second derivatives of the chain, `−b·(c − o_{max(i, j)})` for the
    // revolute joints q2 (about origins[1]) and q3 (about origins[2]), each
    // present only if the point's link follows it.
    let about_arm = if link >= 1 {
        -b.dot(&(c - frames.origins[1]))
    } else {
        0.0
    };
    let about_c_arm = if link >= 2 {
        -b.dot(&(c - frames.origins[2]))
    } else {
        0.0
    };
    let entry = |i: usize, j: usize, chain: f64| columns[i].dot(&ac[j]) + chain;
    let (m00, m01, m02) = (entry(0, 0, 0.0), entry(0, 1, 0.0), entry(0, 2, 0.0));
    let (m11, m12, m22) = (
        entry(1, 1, about_arm),
        entry(1, 2, about_c_arm),
        entry(2, 2, about_c_arm),
    );
    Matrix3::new(m00, m01, m02, m01, m11, m12, m02, m12, m22)
}

/// Columns of the planar Jacobian `∂c/∂q` of a sphere centre `c` on `link`
/// (see `LinkFrames::point_jacobian`), written out: this runs for every
/// sphere of every stage.
fn centre_jacobian_columns(
    frames: &LinkFrames,
    link: usize,
    c: &Vector2<f64>,
) -> [Vector2<f64>; 3] {
    let c = *c;
    let zero = Vector2::zeros();
    [
        frames.headings[0],
        if link >= 1 {
            perp(c - frames.origins[1])
        } else {
            zero
        },
        if link >= 2 {
            perp(c - frames.origins[2])
        } else {
            zero
        },
    ]
}

/// One sphere's barrier gradient `B'·∇_q sd` in the rail and the two
/// revolute joints, for a sphere on `link` centred at `(x, y)` with distance
/// gradient `normal`: `∇sd` dotted with the columns of
/// [`centre_jacobian_columns`], written out in scalars
/// (`n·perp(v) = v_x·n_y − v_y·n_x`) because it runs for every sphere of
/// every stage of every evaluation (lane by lane in `barrier_stage`). A
/// joint the link does not follow gets zero.
#[inline(always)]
fn barrier_gradient(
    frames: &LinkFrames,
    link: usize,
    x: f64,
    y: f64,
    normal: [f64; 2],
    slope: f64,
) -> [f64; 3] {
    let [nx, ny] = normal;
    let rail = frames.headings[0];
    let about = |origin: &Vector2<f64>| (x - origin.x) * ny - (y - origin.y) * nx;
    [
        slope * (nx * rail.x + ny * rail.y),
        if link >= 1 {
            slope * about(&frames.origins[1])
        } else {
            0.0
        },
        if link >= 2 {
            slope * about(&frames.origins[2])
        } else {
            0.0
        },
    ]
}

/// The nearest positive semidefinite matrix to the symmetric `m` (in the
/// Frobenius norm): negative eigenvalues set to zero. A barrier stage's
/// exact Hessian is indefinite where the sigmoid is concave or the distance
/// field curves away (about two stages in three on the closed-loop
/// benchmark); the QP needs a convex model, and keeping the positive part
/// keeps all the curvature that is there (Newton-like convergence where the
/// exact Hessian is PSD, instead of Gauss-Newton's linear rate).
///
/// Closed form rather than an iterative eigensolver (it runs once per stage
/// and evaluation, and nalgebra's `SymmetricEigen` took about 2000
/// instructions for a 3×3): eigenvalues by the trigonometric formula, and
/// only the eigenvector of the eigenvalue whose sign is alone, as the
/// cross product of two rows of `m − λI`. That eigenvalue is separated from
/// the others by at least its own magnitude, so an inaccurate vector can
/// only come with a negligible correction.
pub(crate) fn psd_part(m: &Matrix3<f64>) -> Matrix3<f64> {
    let a = (m + m.transpose()) * 0.5;
    if !a.iter().all(|x| x.is_finite()) {
        return Matrix3::zeros();
    }
    if is_positive_semidefinite(&a) {
        // Most PSD stages: no eigenvalues needed.
        return a;
    }
    let off = a[(0, 1)] * a[(0, 1)] + a[(0, 2)] * a[(0, 2)] + a[(1, 2)] * a[(1, 2)];
    if off == 0.0 {
        return Matrix3::from_diagonal(&a.diagonal().map(|x| x.max(0.0)));
    }
    let mean = a.trace() / 3.0;
    let centred = a.diagonal().map(|x| x - mean);
    let spread2 = centred.dot(&centred) + 2.0 * off;
    let spread = libm::sqrt(spread2 / 6.0);
    let b = (a - Matrix3::identity() * mean) / spread;
    let half_det = clamp(b.determinant() / 2.0, -1.0, 1.0);
    let angle = libm::acos(half_det) / 3.0;
    let largest = mean + 2.0 * spread * libm::cos(angle);
    let smallest = mean + 2.0 * spread * libm::cos(angle + 2.0 * core::f64::consts::FRAC_PI_3);
    let middle = 3.0 * mean - largest - smallest;
    if smallest >= 0.0 {
        return a;
    }
    if largest <= 0.0 {
        return Matrix3::zeros();
    }
    let alone = if middle >= 0.0 { smallest } else { largest };
    let shifted = a - Matrix3::identity() * alone;
    let rows = [shifted.row(0), shifted.row(1), shifted.row(2)];
    let mut best = Vector3::zeros();
    for (i, j) in [(0, 1), (0, 2), (1, 2)] {
        let c = rows[i].transpose().cross(&rows[j].transpose());
        if c.norm_squared() > best.norm_squared() {
            best = c;
        }
    }
    let norm = best.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        // Degenerate to rounding: no reliable direction, keep the shift
        // that makes the matrix PSD.
        return a - Matrix3::identity() * smallest;
    }
    let v = best / norm;
    let projector = v * v.transpose();
    if middle >= 0.0 {
        // One negative eigenvalue: remove it.
        a - projector * smallest
    } else {
        // One positive eigenvalue: keep only it.
        projector * largest
    }
}

/// Whether the symmetric `m` is positive definite, or semidefinite with a
/// zero last pivot, by an LDLᵀ factorization (a cheap sufficient test; the
/// zero matrix counts too).
fn is_positive_semidefinite(m: &Matrix3<f64>) -> bool {
    if m.iter().all(|&x| x == 0.0) {
        return true;
    }
    let d1 = m[(0, 0)];
    if d1 <= 0.0 {
        return false;
    }
    let l10 = m[(1, 0)] / d1;
    let l20 = m[(2, 0)] / d1;
    let d2 = m[(1, 1)] - l10 * m[(1, 0)];
    if d2 <= 0.0 {
        return false;
    }
    let l21 = (m[(2, 1)] - l20 * m[(1, 0)]) / d2;
    let d3 = m[(2, 2)] - l20 * m[(2, 0)] - l21 * l21 * d2;
    d3 >= 0.0
}

/// Counter-clockwise quarter turn.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// End-effector Jacobian `J_e(q)` from the link frames.
pub(crate) fn ee_jacobian(robot: &RobotModel, frames: &LinkFrames) -> Matrix3<f64> {
    let p = frames.point(2, robot.c_arm_reach, 0.0);
    let to_arm = perp(p - frames.origins[1]);
    let to_c_arm = perp(p - frames.origins[2]);
    let rail = frames.headings[0];
    Matrix3::new(
        rail.x, to_arm.x, to_c_arm.x, //
        rail.y, to_arm.y, to_c_arm.y, //
        0.0, 1.0, 1.0,
    )
}

/// `∂(J_e(q)·v)/∂q` for a fixed joint velocity `v`.
///
/// With `a = p − o_arm` and `b = p − o_carm` the planar part of `J_e·v` is
/// `e_rail·v1 + perp(a)·v2 + perp(b)·v3`; turning `q2` rotates `a` and `b`,
/// turning `q3` rotates only `b` (so `∂a/∂q3 = perp(b)`), and `q1` translates
/// everything. With `perp∘perp = −1` that gives the columns below; the θ row
/// of `J_e` is constant.
pub(crate) fn ee_jacobian_rate(
    robot: &RobotModel,
    frames: &LinkFrames,
    v: &Vector3<f64>,
) -> Matrix3<f64> {
    let p = frames.point(2, robot.c_arm_reach, 0.0);
    let a = p - frames.origins[1];
    let b = p - frames.origins[2];
    let column2 = -(a * v.y + b * v.z);
    let column3 = -b * (v.y + v.z);
    Matrix3::new(
        0.0, column2.x, column3.x, //
        0.0, column2.y, column3.y, //
        0.0, 0.0, 0.0,
    )
}

/// The tracking residual's second-order terms at one stage, for the exact
/// Hessian of `‖J_e(q)·v − ẋ_d‖²_W` (the Gauss-Newton model keeps only
/// `2·[∂(J_e v)/∂q, J_e]ᵀ·W·[…]`). With `w = 2·W·(J_e·v − ẋ_d)`, returns
/// `Σ_i w_i·∂²(J_e v)_i/∂q²` (3×3, symmetric) and `Σ_i w_i·∂J_e,i·/∂q`
/// (rows: the q derivative, columns: the component of v).
///
/// Continuing [`ee_jacobian_rate`]: its columns for q2 and q3 are `−a·v2 −
/// b·v3` and `−b·(v2 + v3)`, and differentiating them again with
/// `∂a/∂q2 = perp(a)`, `∂a/∂q3 = ∂b/∂q2 = ∂b/∂q3 = perp(b)` gives the
/// second derivatives; the rail translates everything (no q1 terms) and the
/// θ row is constant, so only the planar part of `w` enters.
pub(crate) fn tracking_second_order(
    robot: &RobotModel,
    frames: &LinkFrames,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let p = frames.point(2, robot.c_arm_reach, 0.0);
    let a = p - frames.origins[1];
    let b = p - frames.origins[2];
    let w = w.xy();
    let (wa, wb) = (w.dot(&a), w.dot(&b));
    let (w_perp_a, w_perp_b) = (w.dot(&perp(a)), w.dot(&perp(b)));
    let q2q2 = -(w_perp_a * v.y + w_perp_b * v.z);
    let q2q3 = -w_perp_b * (v.y + v.z);
    let curvature = Matrix3::new(0.0, 0.0, 0.0, 0.0, q2q2, q2q3, 0.0, q2q3, q2q3);
    let coupling = Matrix3::new(0.0, 0.0, 0.0, 0.0, -wa, -wb, 0.0, -wb, -wb);
    (curvature, coupling)
}

/// Per-stage data of one evaluation, sized by the capacity `N`.
pub(crate) struct Stages<const N: usize> {
    /// `J_e(q_k)` for `k < N_c`.
    ee_jacobian: [Matrix3<f64>; N],
    /// `Ts·∂(J_e(q)·u_k)/∂q` at `q_k`, for `k < N_c`: the sensitivity of
    /// stage `k`'s end-effector velocity to every earlier input.
    ee_jacobian_rate: [Matrix3<f64>; N],
    /// `J_e(q_k)·u_k` for `k < N_c`.
    ee_velocity: [Vector3<f64>; N],
    /// `Ts²·Σ_i w_i·∂²(J_e u_k)_i/∂q²` at `q_k`, for `k < N_c` (see
    /// [`tracking_second_order`]): the residual's curvature between any two
    /// earlier inputs.
    tracking_curvature: [Matrix3<f64>; N],
    /// `Ts·Σ_i w_i·∂J_e,i·/∂q` at `q_k`, for `k < N_c`: the residual's
    /// curvature between an earlier input (rows) and `u_k` (columns).
    tracking_coupling: [Matrix3<f64>; N],
    /// `Σ_m B'_m·∇_q sd_m` at `q_k`, index `k − 1` for `k = 1..N_p`.
    barrier_gradient: [Vector3<f64>; N],
    /// The exact Hessian of `Σ_m B_m` in `q` at `q_k` (see
    /// [`barrier_hessian`]), symmetrized, index `k − 1`. The models other
    /// than [`HessianModel::Exact`] take its positive semidefinite part
    /// ([`psd_part`]) when the Hessian is built: four QPs in five keep the
    /// exact one, and projecting every stage of every Hessian-level
    /// evaluation was 3 % of the closed loop's solve time (`perf`).
    barrier_curvature: [Matrix3<f64>; N],
    /// Per stage `k − 1` and sphere: the terms of the last evaluation with
    /// derivatives, from which [`curvature`] builds the barrier's Hessian
    /// (the centres are the distance cache's).
    sphere_terms: [StageTerms; N],
    /// The link frames at `q_k`, index `k − 1`, of the last evaluation with
    /// derivatives: [`curvature`] needs them and recomputing them (two
    /// sines and cosines per stage) made the curvature pass 3 % dearer than
    /// the in-line one it replaced.
    stage_frames: [LinkFrames; N],
    /// Per stage `k − 1`: the spheres' centres and ESDF distances at the
    /// last lookups there by an evaluation with derivatives (see
    /// [`StageCache`]).
    distance_cache: [StageCache; N],
}

impl<const N: usize> Stages<N> {
    pub const fn new() -> Self {
        Stages {
            ee_jacobian: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); N],
            ee_jacobian_rate: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); N],
            ee_velocity: [Vector3::new(0.0, 0.0, 0.0); N],
            tracking_curvature: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); N],
            tracking_coupling: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); N],
            barrier_gradient: [Vector3::new(0.0, 0.0, 0.0); N],
            barrier_curvature: [Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0); N],
            sphere_terms: [StageTerms::ZERO; N],
            stage_frames: [LinkFrames {
                origins: [Vector2::new(0.0, 0.0); 3],
                headings: [Vector2::new(0.0, 0.0); 3],
                theta: 0.0,
            }; N],
            distance_cache: [StageCache::EMPTY; N],
        }
    }

    /// Whether projecting the barrier's curvature changes any of stages
    /// `1..=np` of the last [`curvature`] pass (if not,
    /// [`HessianModel::Exact`] is [`HessianModel::ExactTracking`]).
    pub fn barrier_clipped(&self, np: usize) -> bool {
        self.barrier_curvature
            .iter()
            .take(np)
            .any(|m| psd_part(m) != *m)
    }

    /// Forgets the cached distances: the ESDF or the robot may differ from
    /// the last solve's. Called once per solve.
    pub fn forget_distances(&mut self) {
        for stage in self.distance_cache.iter_mut() {
            stage.distance = [f64::NEG_INFINITY; LANES];
        }
    }
}

/// What the curvature pass needs of one sphere at one stage, kept by the
/// evaluation that looked its distance up: the ESDF's planar gradient and
/// Hessian `(xx, xy, yy)` at the centre and the barrier's first and second
/// derivative in the distance there (zero where the sphere is beyond the
/// barrier's reach).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SphereTerm {
    pub gradient: [f64; 2],
    pub hessian: [f64; 3],
    pub slope: f64,
    pub bend: f64,
}

/// One stage's distance cache, lane by lane (sphere `i` in lane `i`): each
/// sphere's centre `(x, y, z)` and ESDF distance at the last lookup there by
/// an evaluation with derivatives, or a distance of `−inf` for none (see
/// [`DISTANCE_LIPSCHITZ`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct StageCache {
    centre: [[f64; LANES]; 3],
    distance: [f64; LANES],
}

impl StageCache {
    const EMPTY: Self = StageCache {
        centre: [[0.0; LANES]; 3],
        distance: [f64::NEG_INFINITY; LANES],
    };
}

/// The [`SphereTerm`]s of one stage's spheres, lane by lane (sphere `i` in
/// lane `i`), as `barrier_stage` writes them from its lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct StageTerms {
    gradient: [[f64; LANES]; 2],
    hessian: [[f64; LANES]; 3],
    slope: [f64; LANES],
    bend: [f64; LANES],
}

impl StageTerms {
    const ZERO: Self = StageTerms {
        gradient: [[0.0; LANES]; 2],
        hessian: [[0.0; LANES]; 3],
        slope: [0.0; LANES],
        bend: [0.0; LANES],
    };

    /// Sphere `lane`'s term (zero for an unknown lane).
    #[inline(always)]
    pub fn get(&self, lane: usize) -> SphereTerm {
        if lane >= LANES {
            return SphereTerm {
                gradient: [0.0; 2],
                hessian: [0.0; 3],
                slope: 0.0,
                bend: 0.0,
            };
        }
        SphereTerm {
            gradient: [self.gradient[0][lane], self.gradient[1][lane]],
            hessian: [
                self.hessian[0][lane],
                self.hessian[1][lane],
                self.hessian[2][lane],
            ],
            slope: self.slope[lane],
            bend: self.bend[lane],
        }
    }
}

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

/// The barrier over the spheres of stage `stage + 1` at `frames`: adds
/// each sphere's term to `barrier` (in sphere order, as one sum over the
/// horizon) and returns its gradient in `q`. With `derivatives` it also
/// stores the sphere terms and the distance cache's entries that the
/// curvature pass and the next evaluation read.
///
/// Lane by lane (see `EsdfLayers::sample_spheres`): the centres, then the
/// distance queries (with layers, of all the stage's spheres at once unless
/// the cache answers every one; without, of those it does not answer), the
/// sigmoid,
/// and each sphere's gradient in the three joints, each as a loop over the
/// stage's spheres that the compiler vectorizes; the sums and stores that
/// follow run in sphere order, so every result equals the one-sphere-at-a-
/// time loop this replaced bit for bit (a masked lane adds `+0.0` to a sum
/// that starts at `+0.0`, which changes nothing).
#[allow(clippy::needless_range_loop)] // lanes index several arrays
#[inline(always)]
fn barrier_stage<const N: usize>(
    setup: &Setup,
    frames: &LinkFrames,
    stage: usize,
    stages: &mut Stages<N>,
    derivatives: bool,
    batch: &mut PlanarBatch,
    barrier: &mut f64,
) -> Vector3<f64> {
    let robot = setup.robot;
    let spheres = robot.spheres.len().min(LANES);
    let (c1, c2) = (setup.barrier_scale, setup.barrier_steepness);
    // Distances beyond this give a barrier term of exactly zero.
    let far = BARRIER_CUTOFF / c2;
    let mut xs = [0.0; LANES];
    let mut ys = [0.0; LANES];
    let mut radii = [0.0; LANES];
    let mut links = [0usize; LANES];
    let mut heights = [0.0; LANES];
    // Which spheres the distance cache answers.
    let mut skipped = [false; LANES];
    let cache = stages.distance_cache.get(stage);
    for (index, sphere) in robot.spheres.iter().enumerate().take(LANES) {
        let centre = sphere_centre(frames, sphere);
        (xs[index], ys[index], heights[index]) = (centre.x, centre.y, centre.z);
        radii[index] = sphere.radius;
        links[index] = sphere.link.index();
        // The distance moved only where the skip can fire at all (most
        // spheres are within the cutoff: a norm per sphere saved).
        if let Some(cache) = cache
            && cache.distance[index] - sphere.radius > far
        {
            let [x, y, z] = cache.centre;
            let moved = (centre - Vector3::new(x[index], y[index], z[index])).norm();
            skipped[index] =
                cache.distance[index] - DISTANCE_LIPSCHITZ * moved - sphere.radius > far;
        }
    }
    if skipped[..spheres].iter().any(|&s| !s) {
        match setup.layers {
            Some(layers) => layers.sample_spheres(&xs, &ys, batch),
            None => {
                for (index, sphere) in robot.spheres.iter().enumerate().take(LANES) {
                    if skipped[index] {
                        continue;
                    }
                    let centre = Vector3::new(xs[index], ys[index], sphere.offset[2]);
                    // With derivatives, the distance's Hessian too: the
                    // curvature pass may need it later.
                    let query = if derivatives {
                        let (sd, g, h) = setup.esdf.distance_hessian(&centre);
                        PlanarDistance::from_3d(sd, &g, &h)
                    } else {
                        let (sd, g) = setup.esdf.distance_gradient(&centre);
                        PlanarDistance::from_3d(sd, &g, &Matrix3::zeros())
                    };
                    batch.set(index, &query);
                }
            }
        }
    }
    let distances = batch.distances();
    // The sigmoid (skipped lanes computed, never used).
    let mut values = [0.0; LANES];
    let mut slopes = [0.0; LANES];
    let mut bends = [0.0; LANES];
    for lane in 0..spheres {
        (values[lane], slopes[lane], bends[lane]) =
            sigmoid_barrier(distances[lane], c1, c2, radii[lane]);
    }
    // Each sphere's gradient in the rail and the two revolute joints (see
    // `barrier_gradient`), zero where it does not apply.
    let mut parts = [[0.0; LANES]; 3];
    if derivatives {
        let [normal_x, normal_y] = batch.gradients();
        for lane in 0..spheres {
            let normal = [normal_x[lane], normal_y[lane]];
            let slope = slopes[lane];
            let part = barrier_gradient(frames, links[lane], xs[lane], ys[lane], normal, slope);
            let applies = !skipped[lane] && slope != 0.0;
            for (joint, value) in part.into_iter().enumerate() {
                parts[joint][lane] = if applies { value } else { 0.0 };
            }
        }
    }
    if derivatives && let Some(terms) = stages.sphere_terms.get_mut(stage) {
        // Skipped spheres get zero: no stale term for the curvature pass.
        let [gx, gy] = batch.gradients();
        let [hxx, hxy, hyy] = batch.hessians();
        for lane in 0..spheres {
            let keep = !skipped[lane];
            let kept = |value: f64| if keep { value } else { 0.0 };
            terms.gradient[0][lane] = kept(gx[lane]);
            terms.gradient[1][lane] = kept(gy[lane]);
            terms.hessian[0][lane] = kept(hxx[lane]);
            terms.hessian[1][lane] = kept(hxy[lane]);
            terms.hessian[2][lane] = kept(hyy[lane]);
            terms.slope[lane] = kept(slopes[lane]);
            terms.bend[lane] = kept(bends[lane]);
        }
    }
    // Only with derivatives: the curvature pass reads these as the centres
    // of the stored sphere terms, which an evaluation without derivatives
    // (the SQP's probe of a longer step) does not write either. A skipped
    // sphere keeps its entry.
    if derivatives && let Some(cache) = stages.distance_cache.get_mut(stage) {
        for lane in 0..spheres {
            let keep = !skipped[lane];
            let [x, y, z] = &mut cache.centre;
            x[lane] = if keep { xs[lane] } else { x[lane] };
            y[lane] = if keep { ys[lane] } else { y[lane] };
            z[lane] = if keep { heights[lane] } else { z[lane] };
            cache.distance[lane] = if keep {
                distances[lane]
            } else {
                cache.distance[lane]
            };
        }
    }
    // The sums in sphere order; a skipped sphere adds `+0.0`.
    let mut gradient = Vector3::zeros();
    for index in 0..spheres {
        *barrier += if skipped[index] { 0.0 } else { values[index] };
        if derivatives {
            gradient.x += parts[0][index];
            gradient.y += parts[1][index];
            gradient.z += parts[2][index];
        }
    }
    gradient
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

/// The QP data the formulation writes. Implemented by the QP workspace.
pub(crate) trait QpSink {
    /// `n × n` row-major Hessian.
    fn hessian_mut(&mut self) -> &mut [f64];
    /// Linear term, length `n`.
    fn linear_mut(&mut self) -> &mut [f64];
    /// Variable bounds, length `n` each.
    fn bounds_mut(&mut self) -> (&mut [f64], &mut [f64]);
    /// Coefficients `first..end` of row `i`, zero on entry: the only part
    /// of the row the formulation writes (the rest stays zero), so that the
    /// QP can skip the rest.
    fn row_segment_mut(&mut self, i: usize, first: usize, end: usize) -> &mut [f64];
    /// Limits of row `i`; `soft` rows get the L1 weight ρ. Returns false if
    /// the QP refused them.
    fn set_row_limits(&mut self, i: usize, lower: f64, upper: f64, soft: Option<f64>) -> bool;
}

/// Writes the 3×3 block `m` at block row `row_block` and block column
/// `col_block` of the row-major `n × n` matrix `h` (a block out of range is
/// skipped), a row slice at a time.
fn set_block(h: &mut [f64], n: usize, row_block: usize, col_block: usize, m: &Matrix3<f64>) {
    for r in 0..3 {
        let start = (3 * row_block + r) * n + 3 * col_block;
        if let Some(row) = h.get_mut(start..start + 3) {
            for (c, x) in row.iter_mut().enumerate() {
                *x = m[(r, c)];
            }
        }
    }
}

fn set_vector(target: &mut [f64], block: usize, v: &Vector3<f64>) {
    if let Some(slot) = target.get_mut(3 * block..3 * block + 3) {
        slot.copy_from_slice(v.as_slice());
    }
}

/// Writes the exact cost gradient at the point of the last derivative
/// evaluation into `g` (length 3·N_c).
///
/// Tracking: `2·G_kᵀ·αQ·r_k` with `G_k`'s block `k` = `J_k` and blocks
/// `j < k` = `A_k`, summed as a suffix over `k`. Barrier: `(1−α)·Ts·Σ_k c(k, j)·w_k`.
pub(crate) fn gradient<const N: usize>(setup: &Setup, stages: &Stages<N>, g: &mut [f64]) {
    let nc = setup.nc;
    let weights = Vector3::from(setup.tracking_weights);
    let mut later = Vector3::zeros();
    let beta = setup.barrier_weight * setup.ts;
    // Barrier suffix Σ_{k ≥ j+1} w_k for the blocks j < N_c − 1.
    let mut barrier_suffix = Vector3::zeros();
    let mut held_sum = Vector3::zeros();
    for k in (1..=setup.np).rev() {
        let w = stages.barrier_gradient[k - 1];
        barrier_suffix += w;
        if k >= nc {
            held_sum += w * (k + 1 - nc) as f64;
        }
        // Barrier contribution of block j = k − 1 for j < N_c − 1.
        if k < nc {
            set_vector(g, k - 1, &(barrier_suffix * beta));
        }
    }
    set_vector(g, nc - 1, &(held_sum * beta));
    for j in (0..nc).rev() {
        let t = (stages.ee_velocity[j] - setup.reference).component_mul(&weights) * 2.0;
        let block = stages.ee_jacobian[j].transpose() * t + later;
        if let Some(slot) = g.get_mut(3 * j..3 * j + 3) {
            for (s, b) in slot.iter_mut().zip(block.iter()) {
                *s += b;
            }
        }
        later += stages.ee_jacobian_rate[j].transpose() * t;
    }
}

/// Writes the Hessian of `model` (plus the Levenberg-Marquardt term) into
/// `h`, `n × n` row-major, `n = 3·N_c`: the tracking term's Gauss-Newton
/// part, unless Gauss-Newton also its residual part (then the tracking
/// term's Hessian is exact), and the barrier's curvature, projected per
/// stage unless exact.
///
/// Every block `(j, l)` with `j < l` is the same matrix `X_l`, so the fill is
/// `O(N_c²)` block copies after `O(N_p)` suffix sums:
/// `X_l = 2·A_lᵀ·αQ·J_l + Σ_{k>l} 2·A_kᵀ·αQ·A_k + γ·Σ_k c(k, j)·c(k, l)·M_k`,
/// and the diagonal block has `2·J_lᵀ·αQ·J_l` in place of the first term,
/// with `γ = (1 − α)·Ts²`. The residual part adds `C_l + Σ_{k>l} R_k` to
/// `X_l` and `Σ_{k>l} R_k` to the diagonal block (`R`, `C`: the stages'
/// `tracking_curvature` and `tracking_coupling`), so it keeps the pattern.
pub(crate) fn hessian<const N: usize>(
    setup: &Setup,
    stages: &Stages<N>,
    h: &mut [f64],
    model: HessianModel,
) {
    let nc = setup.nc;
    let np = setup.np;
    let n = 3 * nc;
    let q = Matrix3::from_diagonal(&Vector3::from(setup.tracking_weights)) * 2.0;
    let gamma = setup.barrier_weight * setup.ts * setup.ts;
    let barrier_curvature = |i: usize| {
        let exact = &stages.barrier_curvature[i];
        if model == HessianModel::Exact {
            *exact
        } else {
            psd_part(exact)
        }
    };
    let mut held_once = Matrix3::zeros();
    let mut held_twice = Matrix3::zeros();
    let mut suffix = Matrix3::zeros();
    for k in nc..=np {
        let c = (k + 1 - nc) as f64;
        let m = barrier_curvature(k - 1);
        held_once += m * c;
        held_twice += m * (c * c);
        suffix += m;
    }
    let mut tracking_suffix = Matrix3::zeros();
    let mut residual_suffix = Matrix3::zeros();
    let residual = if model == HessianModel::GaussNewton {
        0.0
    } else {
        1.0
    };
    let lm = Matrix3::identity() * setup.regularization;
    for l in (0..nc).rev() {
        let (barrier_off, barrier_diag) = if l + 1 == nc {
            (held_once, held_twice)
        } else {
            suffix += barrier_curvature(l);
            (suffix, suffix)
        };
        let jac = &stages.ee_jacobian[l];
        let rate = &stages.ee_jacobian_rate[l];
        let qj = q * jac;
        let diag =
            jac.transpose() * qj + tracking_suffix + residual_suffix + barrier_diag * gamma + lm;
        // Symmetric in exact arithmetic; make it so in floating point too.
        let diag = (diag + diag.transpose()) * 0.5;
        let off = rate.transpose() * qj
            + tracking_suffix
            + residual_suffix
            + stages.tracking_coupling[l] * residual
            + barrier_off * gamma;
        set_block(h, n, l, l, &diag);
        let off_t = off.transpose();
        for j in 0..l {
            set_block(h, n, j, l, &off);
            set_block(h, n, l, j, &off_t);
        }
        tracking_suffix += rate.transpose() * q * rate;
        residual_suffix += stages.tracking_curvature[l] * residual;
    }
}

/// What is written besides the gradient, the bounds and the row limits:
/// the row coefficients do not depend on `u` (the constraints are linear in
/// u, and the end-effector rows use `J_e(q_0)`), so within one solve they
/// are written once, and from one solve to the next (same horizons) only
/// the end-effector rows; a kept Hessian is not written either.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct QpParts {
    pub hessian: bool,
    /// All row coefficients.
    pub rows: bool,
    /// The end-effector rows' coefficients (`J_e(q_0)`, so they change from
    /// one solve to the next; the other rows depend only on N_p and N_c).
    pub end_effector_rows: bool,
}

impl QpParts {
    /// Everything.
    pub const ALL: Self = QpParts {
        hessian: true,
        rows: true,
        end_effector_rows: true,
    };
}

/// Fills the QP at the current point: Hessian, gradient, bounds on the step
/// `d` and all rows, linearized so that the rows constrain `a_iᵀ·d` (of the
/// Hessian and the row coefficients, what `parts` asks for). Returns false
/// if the sink refused a row (non-finite data).
pub(crate) fn build_qp<const N: usize>(
    setup: &Setup,
    u: &[[f64; 3]],
    stages: &Stages<N>,
    qp: &mut impl QpSink,
    parts: QpParts,
) -> bool {
    let nc = setup.nc;
    let write_rows = parts.rows;
    if parts.hessian {
        hessian(setup, stages, qp.hessian_mut(), setup.hessian_model);
    }
    gradient(setup, stages, qp.linear_mut());
    {
        let (lb, ub) = qp.bounds_mut();
        for (j, uj) in u.iter().take(nc).enumerate() {
            let (lo, hi) = setup.input_bounds(j);
            for i in 0..3 {
                if let (Some(l), Some(h)) = (lb.get_mut(3 * j + i), ub.get_mut(3 * j + i)) {
                    *l = f64::min(lo[i] - uj[i], 0.0);
                    *h = f64::max(hi[i] - uj[i], 0.0);
                }
            }
        }
    }
    let rho = Some(setup.soft_penalty);
    let mut ok = true;
    // Position rows, scaled by 1/Ts so that they read in velocity units like
    // every other row: Σ_j c(k, j)·u_j ∈ [(q_min − q0)/Ts, (q_max − q0)/Ts].
    let limits = &setup.robot.limits;
    // Σ_{j<k} u_j for k < N_c: the row values below without the O(N_p·N_c)
    // double loop.
    let mut prefix = [0.0; 3];
    for k in 1..=setup.np {
        // Inputs 0..=last enter q_k (k ≥ 1), each with a nonzero count.
        let last = (k - 1).min(nc - 1);
        if k < nc
            && let Some(uj) = u.get(k - 1)
        {
            for i in 0..3 {
                prefix[i] += uj[i];
            }
        }
        for i in 0..3 {
            let r = 3 * (k - 1) + i;
            if write_rows {
                let row = qp.row_segment_mut(r, i, 3 * last + i + 1);
                for j in 0..=last {
                    if let Some(x) = row.get_mut(3 * j) {
                        *x = setup.hold_count(k, j);
                    }
                }
            }
            // Σ_j c(k, j)·u_j: the prefix, and from k = N_c on the held
            // last input, counted k − N_c + 1 times.
            let value = if k < nc {
                prefix[i]
            } else {
                prefix[i] + setup.hold_count(k, nc - 1) * u.get(nc - 1).map_or(0.0, |ul| ul[i])
            };

            let lower = (limits.position_min[i] - setup.q0[i]) / setup.ts - value;
            let upper = (limits.position_max[i] - setup.q0[i]) / setup.ts - value;
            ok &= qp.set_row_limits(r, lower, upper, rho);
        }
    }
    // Hard acceleration rows u_k − u_{k−1}, k = 1..N_c−1.
    for k in 1..nc {
        for i in 0..3 {
            let r = setup.acceleration_rows_start() + 3 * (k - 1) + i;
            if write_rows {
                let row = qp.row_segment_mut(r, 3 * (k - 1) + i, 3 * k + i + 1);
                if let Some(x) = row.get_mut(3) {
                    *x = 1.0;
                }
                if let Some(x) = row.get_mut(0) {
                    *x = -1.0;
                }
            }
            let step = u[k][i] - u[k - 1][i];
            let a = setup.acceleration_step[i];
            // The current point is feasible, so 0 lies within the limits up
            // to rounding; keep it there so the QP stays feasible.
            ok &= qp.set_row_limits(r, f64::min(-a - step, 0.0), f64::max(a - step, 0.0), None);
        }
    }
    // Soft jerk rows u_k − 2u_{k−1} + u_{k−2}, history from the input.
    for k in 0..nc {
        for i in 0..3 {
            let r = setup.jerk_rows_start() + 3 * k + i;
            // Entries at inputs k − 2..=k that exist; `first` is input k − 2's
            // (or the first one's) entry.
            let first = 3 * k.saturating_sub(2) + i;
            let at = |j: usize| if j < nc { u[j][i] } else { 0.0 };
            let (minus1, minus2) = match k {
                0 => (setup.previous_in_box[i], setup.before_previous[i]),
                1 => (at(0), setup.previous_in_box[i]),
                _ => (at(k - 1), at(k - 2)),
            };
            if write_rows {
                let row = qp.row_segment_mut(r, first, 3 * k + i + 1);
                let offset = |entry: usize| entry - first;
                if let Some(x) = row.get_mut(offset(3 * k + i)) {
                    *x = 1.0;
                }
                if k >= 1
                    && let Some(x) = row.get_mut(offset(3 * (k - 1) + i))
                {
                    *x = -2.0;
                }
                if k >= 2
                    && let Some(x) = row.get_mut(offset(3 * (k - 2) + i))
                {
                    *x = 1.0;
                }
            }
            let jerk = at(k) - 2.0 * minus1 + minus2;
            let b = setup.jerk_step[i];
            ok &= qp.set_row_limits(r, -b - jerk, b - jerk, rho);
        }
    }
    // Soft end-effector velocity rows `J_e(q_0)·(u_k + d_k)`: linear in u,
    // so the QP's rows are exact (see the module documentation).
    let jac = &stages.ee_jacobian[0];
    for (k, uk) in u.iter().take(nc).enumerate() {
        let velocity = jac * Vector3::from(*uk);
        for i in 0..3 {
            let r = setup.ee_rows_start() + 3 * k + i;
            if write_rows || parts.end_effector_rows {
                let row = qp.row_segment_mut(r, 3 * k, 3 * k + 3);
                for (c, x) in row.iter_mut().enumerate() {
                    *x = jac[(i, c)];
                }
            }
            let e = setup.robot.ee_velocity_max[i];
            ok &= qp.set_row_limits(r, -e - velocity[i], e - velocity[i], rho);
        }
    }
    ok
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use super::*;
    use crate::esdf::{EsdfHeader, HEADER_LEN, checksum};
    use crate::kinematics::ee_pose_jacobian;

    /// The closed-form projection agrees with an eigendecomposition on
    /// random symmetric matrices of every inertia, including repeated and
    /// near-zero eigenvalues.
    #[test]
    fn psd_part_matches_the_eigendecomposition() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let reference = |a: &Matrix3<f64>| {
            let e = a.symmetric_eigen();
            let mut out = Matrix3::zeros();
            for (i, &l) in e.eigenvalues.iter().enumerate() {
                let v = e.eigenvectors.column(i);
                out += v * v.transpose() * l.max(0.0);
            }
            out
        };
        for case in 0..20_000 {
            // Random orthogonal basis and eigenvalues from a small set, so
            // that repeats and zeros occur.
            let raw = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let basis = raw.qr().q();
            let pick = [-2.0, -1.0, -1e-9, 0.0, 1e-9, 0.5, 1.0, 3.0];
            let scale = 10f64.powi(rng.random_range(-3..4));
            let eigen = Vector3::from_fn(|_, _| {
                if case % 2 == 0 {
                    pick[rng.random_range(0..pick.len())] * scale
                } else {
                    rng.random_range(-1.0..1.0) * scale
                }
            });
            let a = basis * Matrix3::from_diagonal(&eigen) * basis.transpose();
            let a = (a + a.transpose()) * 0.5;
            let got = psd_part(&a);
            let want = reference(&a);
            let tol = 1e-7 * scale * 3.0;
            assert!(
                (got - want).norm() <= tol,
                "case {case}: {a} gave {got}, want {want}"
            );
        }
    }

    /// The deferred curvature pass reads only what the evaluation at the
    /// same point stored: after an evaluation elsewhere (which fills the
    /// distance cache, so that far spheres are then skipped) and one without
    /// curvature here, it gives bit for bit the blocks of a fresh
    /// Hessian-level evaluation here.
    #[test]
    fn the_curvature_pass_matches_a_fresh_hessian_level_evaluation() {
        let robot = robot();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        // Steep enough that the barrier's reach (36.7 / c2 ≈ 0.7 m beyond
        // the radius) leaves a sphere beyond it; here the spheres' distances
        // are 0.8-1.4 m.
        let params = MpcParams {
            barrier_steepness: 50.0,
            ..params()
        };
        let setup = test_setup(&robot, &esdf, None, &params, [1.5, 0.4, -0.8]);
        let before = inputs();
        let here: Vec<[f64; 3]> = before
            .iter()
            .map(|u| [u[0] + 0.01, u[1] - 0.02, u[2] + 0.015])
            .collect();
        let mut reused = Stages::<N>::new();
        evaluate(&setup, &before, &mut reused, Derivatives::Hessian);
        let values = evaluate(&setup, &here, &mut reused, Derivatives::Gradient);
        // An evaluation without derivatives elsewhere in between (the SQP's
        // probe of a longer step) changes nothing the pass reads.
        evaluate(&setup, &before, &mut reused, Derivatives::None);
        curvature(&setup, &here, &mut reused);
        let mut fresh = Stages::<N>::new();
        let fresh_values = evaluate(&setup, &here, &mut fresh, Derivatives::Hessian);
        assert_eq!(values, fresh_values);
        let (np, nc) = (params.prediction_horizon, params.control_horizon);
        let terms = || {
            fresh.sphere_terms[..np]
                .iter()
                .flat_map(|t| (0..robot.spheres.len()).map(|i| t.get(i)))
        };
        assert!(terms().any(|t| t.slope != 0.0), "no sphere in reach");
        assert!(terms().any(|t| t.slope == 0.0), "no sphere beyond reach");
        assert_eq!(reused.barrier_gradient[..np], fresh.barrier_gradient[..np]);
        assert_eq!(
            reused.barrier_curvature[..np],
            fresh.barrier_curvature[..np]
        );
        assert_eq!(
            reused.tracking_curvature[..nc],
            fresh.tracking_curvature[..nc]
        );
        assert_eq!(
            reused.tracking_coupling[..nc],
            fresh.tracking_coupling[..nc]
        );
    }

    /// Spheres on one planar point are taken through the kinematic chain
    /// together by the curvature pass: the evaluation is bit for bit the one
    /// with a point per sphere, and the curvature the same up to rounding.
    #[test]
    fn spheres_on_one_planar_point_share_the_chain_without_changing_anything() {
        let mut robot = robot();
        // Heights inside the test table's z range, and a fifth sphere above
        // the third, on the same link at the same planar offset.
        for (sphere, z) in robot.spheres.iter_mut().zip([0.1, 0.3, 0.05, 0.2]) {
            sphere.offset[2] = z;
        }
        let mut above = robot.spheres[2];
        above.offset[2] = 0.35;
        robot.spheres.push(above).unwrap();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        let mut buffer = vec![0.0f32; EsdfLayers::required_len(&esdf, &robot)];
        let layers = EsdfLayers::build(&esdf, &robot, &mut buffer).unwrap();
        let params = params();
        let shared = test_setup(&robot, &esdf, Some(&layers), &params, [3.0, 0.4, -0.8]);
        assert_eq!(shared.planar_leader[..5], [0, 1, 2, 3, 2]);
        let mut alone = shared;
        for (i, leader) in alone.planar_leader.iter_mut().enumerate() {
            *leader = i;
        }
        let u = inputs();
        let (mut a, mut b) = (Stages::<N>::new(), Stages::<N>::new());
        let ea = evaluate(&shared, &u, &mut a, Derivatives::Hessian);
        let eb = evaluate(&alone, &u, &mut b, Derivatives::Hessian);
        assert_eq!(ea.cost.to_bits(), eb.cost.to_bits());
        // The shared sphere is within the barrier's reach.
        let np = params.prediction_horizon;
        assert!(a.sphere_terms[..np].iter().any(|t| t.get(4).slope != 0.0));
        for k in 0..params.prediction_horizon {
            assert_eq!(a.barrier_gradient[k], b.barrier_gradient[k], "stage {k}");
            // The curvature sums a point's spheres before the chain: the
            // same up to rounding.
            let (ca, cb) = (a.barrier_curvature[k], b.barrier_curvature[k]);
            assert!((ca - cb).amax() <= 1e-12 * (1.0 + cb.amax()), "stage {k}");
            assert_eq!(
                a.sphere_terms[k].get(4),
                b.sphere_terms[k].get(4),
                "stage {k}"
            );
        }
    }

    /// One sphere's barrier gradient and Hessian in q, before the
    /// projection, against central differences of the value and the
    /// gradient, for every link of the chain.
    #[test]
    fn barrier_hessian_is_the_exact_second_derivative() {
        use rand::{Rng, SeedableRng};
        let robot = robot();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        let (c1, c2) = (5.0, 20.0);
        let derivatives = |q: &[f64; 3], sphere: &crate::robot::CollisionSphere| {
            let frames = LinkFrames::new(&robot, q);
            let centre = sphere_centre(&frames, sphere);
            let (sd, sd_gradient, sd_hessian) = esdf.distance_hessian(&centre);
            let query = PlanarDistance::from_3d(sd, &sd_gradient, &sd_hessian);
            let (value, slope, bend) = sigmoid_barrier(sd, c1, c2, sphere.radius);
            let link = sphere.link.index();
            let gradient = Vector3::from(barrier_gradient(
                &frames,
                link,
                centre.x,
                centre.y,
                query.gradient,
                slope,
            ));
            let term = SphereTerm {
                gradient: query.gradient,
                hessian: query.hessian,
                slope,
                bend,
            };
            let mut point = PlanarCurvature::ZERO;
            point.add(&term, [centre.x, centre.y]);
            let hessian = barrier_hessian(&frames, link, &point);
            (value, gradient, hessian)
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut checked = 0;
        for _ in 0..200 {
            let q = [
                rng.random_range(0.5..4.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            ];
            for sphere in &robot.spheres {
                let (_, gradient, hessian) = derivatives(&q, sphere);
                let step = 1e-6;
                for j in 0..3 {
                    let (mut ahead, mut behind) = (q, q);
                    ahead[j] += step;
                    behind[j] -= step;
                    let (va, ga, _) = derivatives(&ahead, sphere);
                    let (vb, gb, _) = derivatives(&behind, sphere);
                    let scale = 1.0 + hessian.amax();
                    assert!(((va - vb) / (2.0 * step) - gradient[j]).abs() < 1e-6 * scale);
                    let column = (ga - gb) / (2.0 * step);
                    assert!(
                        (column - hessian.column(j)).amax() < 1e-4 * scale,
                        "q {q:?} joint {j}: {column} vs {hessian}"
                    );
                }
                checked += usize::from(hessian.amax() > 1e-6);
            }
        }
        assert!(checked > 100, "only {checked} spheres near the wall");
    }

    /// The kinematics tests' robot: one sphere per link plus one at the isocentre.
    fn robot() -> RobotModel {
        crate::kinematics::tests::test_robot()
    }

    /// A smooth field: the distance to a wall along the line x = 5.5, so
    /// that obstacles are in reach, with curvature from a gentle bump.
    fn table() -> Vec<u8> {
        let header = EsdfHeader {
            dims: [60, 50, 3],
            origin: [-1.0, 0.0, 0.0],
            voxel_size: 0.2,
        };
        let mut out = vec![0u8; header.file_len().unwrap()];
        out[..HEADER_LEN].copy_from_slice(&header.encode());
        for iz in 0..3usize {
            for iy in 0..50usize {
                for ix in 0..60usize {
                    let x = -1.0 + 0.2 * ix as f64;
                    let y = 0.2 * iy as f64;
                    let d = 5.5 - x + 0.05 * libm::sin(y);
                    let at = HEADER_LEN + 4 * (ix + 60 * (iy + 50 * iz));
                    out[at..at + 4].copy_from_slice(&(d as f32).to_le_bytes());
                }
            }
        }
        let n = out.len();
        let crc = checksum(&out[..n - 4]);
        out[n - 4..].copy_from_slice(&crc.to_le_bytes());
        out
    }

    struct DenseQp {
        h: Vec<f64>,
        f: Vec<f64>,
        lb: Vec<f64>,
        ub: Vec<f64>,
        rows: Vec<Vec<f64>>,
        limits: Vec<(f64, f64, Option<f64>)>,
    }

    impl DenseQp {
        fn new(n: usize, m: usize) -> Self {
            DenseQp {
                h: vec![0.0; n * n],
                f: vec![0.0; n],
                lb: vec![0.0; n],
                ub: vec![0.0; n],
                rows: vec![vec![0.0; n]; m],
                limits: vec![(f64::NAN, f64::NAN, None); m],
            }
        }
    }

    impl QpSink for DenseQp {
        fn hessian_mut(&mut self) -> &mut [f64] {
            &mut self.h
        }
        fn linear_mut(&mut self) -> &mut [f64] {
            &mut self.f
        }
        fn bounds_mut(&mut self) -> (&mut [f64], &mut [f64]) {
            (&mut self.lb, &mut self.ub)
        }
        fn row_segment_mut(&mut self, i: usize, first: usize, end: usize) -> &mut [f64] {
            &mut self.rows[i][first..end]
        }
        fn set_row_limits(&mut self, i: usize, lower: f64, upper: f64, soft: Option<f64>) -> bool {
            self.limits[i] = (lower, upper, soft);
            lower <= upper
        }
    }

    const N: usize = 12;

    fn params() -> MpcParams {
        MpcParams {
            prediction_horizon: 9,
            control_horizon: 4,
            tracking_weights: [1.5, 0.7, 2.0],
            barrier_scale: 5.0,
            barrier_steepness: 6.0,
            blending: 0.4,
        }
    }

    fn inputs() -> Vec<[f64; 3]> {
        vec![
            [0.2, -0.1, 0.3],
            [0.22, -0.05, 0.25],
            [0.25, 0.0, 0.2],
            [0.27, 0.04, 0.18],
        ]
    }

    fn with_setup<R>(f: impl FnOnce(&Setup) -> R) -> R {
        let robot = robot();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        let params = params();
        params.validate::<N>().unwrap();
        let setup = test_setup(&robot, &esdf, None, &params, [3.0, 0.4, -0.8]);
        f(&setup)
    }

    /// The tests' setup at `q0`: a fixed reference and command history.
    fn test_setup<'a>(
        robot: &'a RobotModel,
        esdf: &'a EsdfView<'a>,
        layers: Option<&'a EsdfLayers<'a>>,
        params: &MpcParams,
        q0: [f64; 3],
    ) -> Setup<'a> {
        Setup::new(
            robot,
            esdf,
            layers,
            params,
            q0,
            [0.1, -0.05, 0.2],
            [0.19, -0.12, 0.28],
            [0.18, -0.13, 0.27],
            1e4,
            1e-8,
        )
    }

    fn cost(setup: &Setup, u: &[[f64; 3]]) -> f64 {
        let mut stages = Stages::<N>::new();
        evaluate(setup, u, &mut stages, Derivatives::None).cost
    }

    fn linearized(setup: &Setup, u: &[[f64; 3]]) -> (DenseQp, Evaluation) {
        let mut stages = Stages::<N>::new();
        let eval = evaluate(setup, u, &mut stages, Derivatives::Hessian);
        let mut qp = DenseQp::new(setup.variables(), setup.rows());
        assert!(build_qp(setup, u, &stages, &mut qp, QpParts::ALL));
        (qp, eval)
    }

    fn perturbed(u: &[[f64; 3]], var: usize, h: f64) -> Vec<[f64; 3]> {
        let mut p = u.to_vec();
        p[var / 3][var % 3] += h;
        p
    }

    /// `∂²cost/∂u_a∂u_b` by central second differences with step `h`.
    fn second_difference(setup: &Setup, u: &[[f64; 3]], a: usize, b: usize, h: f64) -> f64 {
        let at = |sa: f64, sb: f64| cost(setup, &perturbed(&perturbed(u, a, sa * h), b, sb * h));
        (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * h * h)
    }

    #[test]
    fn barrier_derivatives_match_differences_and_stay_finite() {
        for sd in [-0.3, 0.2, 0.4, 0.45, 1.0] {
            let (_, d1, d2) = sigmoid_barrier(sd, 5.0, 20.0, 0.4);
            let h = 1e-6;
            let (p, d1p, _) = sigmoid_barrier(sd + h, 5.0, 20.0, 0.4);
            let (m, d1m, _) = sigmoid_barrier(sd - h, 5.0, 20.0, 0.4);
            assert!((d1 - (p - m) / (2.0 * h)).abs() < 1e-6);
            assert!((d2 - (d1p - d1m) / (2.0 * h)).abs() < 1e-4);
        }
        for sd in [-1e6, -1e300, 1e300, f64::MAX, -f64::MAX] {
            let (v, d1, d2) = sigmoid_barrier(sd, 20.0, 50.0, 0.4);
            assert!(v.is_finite() && d1.is_finite() && d2.is_finite(), "{sd}");
        }
        assert_eq!(sigmoid_barrier(-1e6, 5.0, 20.0, 0.4).0, 5.0);
        assert_eq!(sigmoid_barrier(1e6, 5.0, 20.0, 0.4).0, 0.0);
        // The cutoff drops only what is below c1's resolution.
        let just_inside = 0.4 + (BARRIER_CUTOFF - 1e-9) / 20.0;
        let v = sigmoid_barrier(just_inside, 5.0, 20.0, 0.4).0;
        assert!(v > 0.0 && v < 5.0 * f64::EPSILON);
        assert_eq!(
            sigmoid_barrier(just_inside + 1e-6, 5.0, 20.0, 0.4),
            (0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn ee_jacobian_matches_kinematics_and_its_rate_matches_differences() {
        let robot = robot();
        let v = Vector3::new(0.3, -0.4, 0.7);
        for q in [[0.5, 0.3, -1.0], [2.0, -2.0, 2.5], [4.0, 1.0, 0.2]] {
            let frames = LinkFrames::new(&robot, &q);
            let jac = ee_jacobian(&robot, &frames);
            assert!((jac - ee_pose_jacobian(&robot, &q).1).norm() < 1e-12);
            let rate = ee_jacobian_rate(&robot, &frames, &v);
            for c in 0..3 {
                let h = 1e-6;
                let mut qp = q;
                let mut qm = q;
                qp[c] += h;
                qm[c] -= h;
                let fd = (ee_pose_jacobian(&robot, &qp).1 * v
                    - ee_pose_jacobian(&robot, &qm).1 * v)
                    / (2.0 * h);
                assert!((rate.column(c) - fd).norm() < 1e-8, "q {q:?} column {c}");
            }
        }
    }

    #[test]
    fn gradient_matches_central_differences() {
        with_setup(|setup| {
            let u = inputs();
            let (qp, _) = linearized(setup, &u);
            let h = 1e-6;
            let mut barrier_active = false;
            for var in 0..setup.variables() {
                let fd = (cost(setup, &perturbed(&u, var, h))
                    - cost(setup, &perturbed(&u, var, -h)))
                    / (2.0 * h);
                assert!(
                    (qp.f[var] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                    "variable {var}: {} vs {fd}",
                    qp.f[var]
                );
                barrier_active |= fd.abs() > 1e-3;
            }
            assert!(barrier_active);
        });
    }

    /// Cholesky factorization succeeds exactly for symmetric positive
    /// definite matrices.
    fn is_spd(h: &[f64], n: usize) -> bool {
        let mut l = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let mut s = h[i * n + j];
                for k in 0..j {
                    s -= l[i * n + k] * l[j * n + k];
                }
                if i == j {
                    if s <= 0.0 {
                        return false;
                    }
                    l[i * n + i] = s.sqrt();
                } else {
                    l[i * n + j] = s / l[j * n + j];
                }
            }
        }
        true
    }

    /// Both models are symmetric and fill every entry; Gauss-Newton's is
    /// positive definite everywhere (the exact one only where the residual
    /// is small).
    #[test]
    fn hessian_is_symmetric_and_gauss_newton_positive_definite() {
        with_setup(|setup| {
            let mut stages = Stages::<N>::new();
            evaluate(setup, &inputs(), &mut stages, Derivatives::Hessian);
            let n = setup.variables();
            for model in [
                HessianModel::GaussNewton,
                HessianModel::ExactTracking,
                HessianModel::Exact,
            ] {
                // NaN first: every entry must be written (the SQP does not
                // zero H before a new fill, `reset_except_rows_and_hessian`).
                let mut h = vec![f64::NAN; n * n];
                hessian(setup, &stages, &mut h, model);
                for i in 0..n {
                    for j in 0..n {
                        assert!(h[i * n + j].is_finite(), "({i}, {j}) not written");
                        assert_eq!(h[i * n + j], h[j * n + i]);
                    }
                }
                if model == HessianModel::GaussNewton {
                    assert!(is_spd(&h, n));
                }
            }
        });
    }

    /// Dense reference for the Hessian: the same model, summed term by term
    /// over stages and spheres from the per-stage data.
    #[test]
    fn hessian_equals_the_dense_sum_of_its_terms() {
        with_setup(|setup| {
            let u = inputs();
            let mut stages = Stages::<N>::new();
            evaluate(setup, &u, &mut stages, Derivatives::Hessian);
            let n = setup.variables();
            for model in [HessianModel::ExactTracking, HessianModel::Exact] {
                let barrier: Vec<Matrix3<f64>> = stages
                    .barrier_curvature
                    .iter()
                    .map(|m| {
                        if model == HessianModel::Exact {
                            *m
                        } else {
                            psd_part(m)
                        }
                    })
                    .collect();
                let mut fast = vec![0.0; n * n];
                hessian(setup, &stages, &mut fast, model);
                let mut dense = vec![0.0; n * n];
                let add_outer = |dense: &mut [f64], row: &[f64], w: f64| {
                    for a in 0..n {
                        for b in 0..n {
                            dense[a * n + b] += w * row[a] * row[b];
                        }
                    }
                };
                for k in 0..setup.nc {
                    for i in 0..3 {
                        let mut g = vec![0.0; n];
                        for j in 0..=k {
                            for c in 0..3 {
                                g[3 * j + c] = if j == k {
                                    stages.ee_jacobian[k][(i, c)]
                                } else {
                                    stages.ee_jacobian_rate[k][(i, c)]
                                };
                            }
                        }
                        add_outer(&mut dense, &g, 2.0 * setup.tracking_weights[i]);
                    }
                    // The residual part: R_k between inputs before k, C_k
                    // between an input before k and u_k.
                    for a in 0..3 * k {
                        for b in 0..3 * k {
                            dense[a * n + b] += stages.tracking_curvature[k][(a % 3, b % 3)];
                        }
                        for c in 0..3 {
                            let coupling = stages.tracking_coupling[k][(a % 3, c)];
                            dense[a * n + 3 * k + c] += coupling;
                            dense[(3 * k + c) * n + a] += coupling;
                        }
                    }
                }
                for k in 1..=setup.np {
                    // M_k is a sum of outer products; use its symmetric square
                    // root through the dense form Σ_{a,b} directly.
                    let m = barrier[k - 1];
                    for a in 0..n {
                        for b in 0..n {
                            let ca = setup.hold_count(k, a / 3);
                            let cb = setup.hold_count(k, b / 3);
                            dense[a * n + b] += setup.barrier_weight
                                * setup.ts
                                * setup.ts
                                * ca
                                * cb
                                * m[(a % 3, b % 3)];
                        }
                    }
                }
                for a in 0..n {
                    dense[a * n + a] += setup.regularization;
                }
                for (x, y) in fast.iter().zip(&dense) {
                    assert!(
                        (x - y).abs() < 1e-12 * (1.0 + y.abs()),
                        "{model:?}: {x} vs {y}"
                    );
                }
            }
        });
    }

    /// Near the obstacles the exact model is the cost's Hessian, barrier
    /// included: compare with second differences of the cost.
    #[test]
    fn exact_hessian_matches_differences_near_obstacles() {
        with_setup(|setup| {
            let u = inputs();
            let mut stages = Stages::<N>::new();
            evaluate(setup, &u, &mut stages, Derivatives::Hessian);
            let n = setup.variables();
            let mut h = vec![0.0; n * n];
            hessian(setup, &stages, &mut h, HessianModel::Exact);
            let step = 1e-4;
            let scale = h.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for a in 0..n {
                for b in 0..n {
                    let fd = second_difference(setup, &u, a, b, step);
                    // The Levenberg-Marquardt term is on the diagonal only.
                    let model = h[a * n + b] - if a == b { setup.regularization } else { 0.0 };
                    assert!(
                        (model - fd).abs() < 1e-5 * scale,
                        "({a}, {b}): {model} vs {fd} (scale {scale})"
                    );
                }
            }
        });
    }

    /// With a negligible barrier and zero tracking residual, Gauss-Newton is
    /// the exact Hessian: compare with second differences of the cost.
    #[test]
    fn hessian_is_exact_at_zero_residual_without_obstacles() {
        let robot = robot();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        let mut params = params();
        params.barrier_steepness = 50.0; // the wall is ≥ 1 m away: B ≈ 1e-20
        let q0 = [1.0, 0.4, -0.8];
        let u0 = [0.05, 0.1, -0.05];
        let reference = ee_pose_jacobian(&robot, &q0).1 * Vector3::from(u0);
        let setup = Setup::new(
            &robot,
            &esdf,
            None,
            &params,
            q0,
            reference.into(),
            u0,
            u0,
            1e4,
            0.0,
        );
        // Zero residual along the horizon: u_k = J(q_k)⁻¹·reference.
        let mut u = vec![[0.0; 3]; setup.nc];
        let mut q = Vector3::from(q0);
        for uk in u.iter_mut() {
            let jac = ee_pose_jacobian(&robot, &q.into()).1;
            let v = jac.try_inverse().unwrap() * reference;
            *uk = v.into();
            q += v * setup.ts;
        }
        let (qp, _) = linearized(&setup, &u);
        let n = setup.variables();
        let h = 1e-4;
        for a in 0..n {
            for b in 0..n {
                let fd = second_difference(&setup, &u, a, b, h);
                assert!(
                    (qp.h[a * n + b] - fd).abs() < 1e-5,
                    "({a}, {b}): {} vs {fd}",
                    qp.h[a * n + b]
                );
            }
        }
    }

    /// Far from any residual-free plan (the reference is not the velocity of
    /// these inputs), the Gauss-Newton model misses the residual's curvature
    /// and the exact model matches second differences of the cost.
    #[test]
    fn exact_tracking_hessian_matches_differences_at_a_large_residual() {
        let robot = robot();
        let bytes = table();
        let esdf = EsdfView::from_bytes(&bytes).unwrap();
        let mut params = params();
        params.barrier_steepness = 50.0; // the wall is ≥ 1 m away: B ≈ 1e-20
        let history = [0.05, 0.1, -0.05];
        let setup = Setup::new(
            &robot,
            &esdf,
            None,
            &params,
            [1.0, 0.4, -0.8],
            [0.2, -0.3, 0.4],
            history,
            history,
            1e4,
            0.0,
        );
        let u: Vec<[f64; 3]> = (0..setup.nc)
            .map(|k| {
                let k = k as f64;
                [0.05 + 0.01 * k, 0.1 - 0.02 * k, -0.05 + 0.03 * k]
            })
            .collect();
        let mut stages = Stages::<N>::new();
        evaluate(&setup, &u, &mut stages, Derivatives::Hessian);
        let n = setup.variables();
        let step = 1e-4;
        let worst_error = |model| {
            let mut h = vec![0.0; n * n];
            hessian(&setup, &stages, &mut h, model);
            let mut worst = 0.0f64;
            for a in 0..n {
                for b in 0..n {
                    let fd = second_difference(&setup, &u, a, b, step);
                    worst = worst.max((h[a * n + b] - fd).abs());
                }
            }
            worst
        };
        let exact = worst_error(HessianModel::ExactTracking);
        let gauss_newton = worst_error(HessianModel::GaussNewton);
        assert!(exact < 1e-5, "exact model off by {exact}");
        assert!(
            gauss_newton > 1e-3,
            "Gauss-Newton off by only {gauss_newton}"
        );
    }

    /// Each row's coefficients are the derivative of its constraint function
    /// and its limits put the current value inside [lower, upper] + value.
    #[test]
    fn rows_are_the_linearized_constraints() {
        with_setup(|setup| {
            let u = inputs();
            let (qp, _) = linearized(setup, &u);
            // Constraint functions, in the same order and units as the rows.
            let values = |u: &[[f64; 3]]| -> Vec<f64> {
                let mut out = Vec::new();
                let mut q = setup.q0;
                let mut states = Vec::new();
                for k in 0..setup.np {
                    q += Vector3::from(u[k.min(setup.nc - 1)]) * setup.ts;
                    states.push(q);
                }
                for q in &states {
                    for i in 0..3 {
                        out.push((q[i] - setup.q0[i]) / setup.ts);
                    }
                }
                for k in 1..setup.nc {
                    for i in 0..3 {
                        out.push(u[k][i] - u[k - 1][i]);
                    }
                }
                for k in 0..setup.nc {
                    for i in 0..3 {
                        let m1 = if k >= 1 {
                            u[k - 1][i]
                        } else {
                            setup.previous_in_box[i]
                        };
                        let m2 = match k {
                            0 => setup.before_previous[i],
                            1 => setup.previous_in_box[i],
                            _ => u[k - 2][i],
                        };
                        out.push(u[k][i] - 2.0 * m1 + m2);
                    }
                }
                // End-effector velocity with the Jacobian at the measured state.
                let start = ee_pose_jacobian(setup.robot, &setup.q0.into()).1;
                for uk in u.iter().take(setup.nc) {
                    let v = start * Vector3::from(*uk);
                    for i in 0..3 {
                        out.push(v[i]);
                    }
                }
                out
            };
            let base = values(&u);
            assert_eq!(base.len(), setup.rows());
            let h = 1e-6;
            for var in 0..setup.variables() {
                let plus = values(&perturbed(&u, var, h));
                let minus = values(&perturbed(&u, var, -h));
                for r in 0..setup.rows() {
                    let fd = (plus[r] - minus[r]) / (2.0 * h);
                    assert!((qp.rows[r][var] - fd).abs() < 1e-7, "row {r} var {var}");
                }
            }
            // Natural limits of each row family, in row units.
            let l = &setup.robot.limits;
            for r in 0..setup.rows() {
                let (lower, upper, soft) = qp.limits[r];
                let (lo, hi) = if r < 3 * setup.np {
                    let i = r % 3;
                    (
                        (l.position_min[i] - setup.q0[i]) / setup.ts,
                        (l.position_max[i] - setup.q0[i]) / setup.ts,
                    )
                } else if r < setup.jerk_rows_start() {
                    let a = setup.acceleration_step[r % 3];
                    (-a, a)
                } else if r < setup.ee_rows_start() {
                    let j = setup.jerk_step[r % 3];
                    (-j, j)
                } else {
                    let e = setup.robot.ee_velocity_max[r % 3];
                    (-e, e)
                };
                let is_hard = (3 * setup.np..setup.jerk_rows_start()).contains(&r);
                assert_eq!(soft.is_none(), is_hard, "row {r}");
                if !is_hard {
                    assert!((lower - (lo - base[r])).abs() < 1e-12, "row {r}");
                    assert!((upper - (hi - base[r])).abs() < 1e-12, "row {r}");
                }
            }
        });
    }

    #[test]
    fn projection_makes_any_point_hard_feasible() {
        with_setup(|setup| {
            let mut u = vec![
                [5.0, f64::NAN, -9.0],
                [-1.0, 1.0, 0.0],
                [0.3, 0.3, 0.3],
                [f64::INFINITY; 3],
            ];
            setup.project_hard(&mut u);
            let mut stages = Stages::<N>::new();
            let eval = evaluate(setup, &u, &mut stages, Derivatives::None);
            assert!(eval.cost.is_finite());
            let mut before = setup.previous_in_box;
            for uk in &u {
                for i in 0..3 {
                    assert!(uk[i].abs() <= setup.velocity_max[i]);
                    assert!((uk[i] - before[i]).abs() <= setup.acceleration_step[i] + 1e-15);
                }
                before = Vector3::from(*uk);
            }
            let copy = u.clone();
            setup.project_hard(&mut u);
            assert_eq!(u, copy);
        });
    }
}
