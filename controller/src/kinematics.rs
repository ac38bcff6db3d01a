//! Planar forward kinematics of the rail–arm–C-arm chain, and Jacobians.
//!
//! Frames (world z up, all joints act in the x-y plane):
//! - the carriage frame sits at `rail_origin + q1·e(rail_angle)` with heading
//!   `rail_angle`;
//! - the arm frame shares the carriage origin, heading `rail_angle + q2`;
//! - the C-arm frame sits at the arm's end, `arm_length` along the arm, with
//!   heading `θ = rail_angle + q2 + q3`;
//! - the end-effector (the isocentre) is `c_arm_reach` along the C-arm frame's
//!   x axis, and its pose is `(x, y, θ)`.
//!
//! where `e(a) = (cos a, sin a)`.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

use crate::robot::{CollisionSphere, MAX_SPHERES, NUM_JOINTS, RobotModel};

/// Origin and heading of the three link frames for one configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkFrames {
    /// Frame origins in the world plane: carriage, arm, C-arm.
    pub origins: [Vector2<f64>; 3],
    /// Unit heading of each frame's x axis.
    pub headings: [Vector2<f64>; 3],
    /// Heading angle of the C-arm frame, which is the end-effector's θ (rad).
    pub theta: f64,
}

/// Counter-clockwise quarter turn: the derivative of a rotating point.
#[inline]
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// The rail's unit heading, `(cos, sin)` of the rail angle.
pub(crate) fn rail_heading(robot: &RobotModel) -> Vector2<f64> {
    unit(robot.rail_angle)
}

fn unit(angle: f64) -> Vector2<f64> {
    let (sin, cos) = crate::math::sin_cos(angle);
    Vector2::new(cos, sin)
}

impl LinkFrames {
    /// Computes all link frames for joint positions `q`.
    pub fn new(robot: &RobotModel, q: &[f64; NUM_JOINTS]) -> Self {
        Self::on_rail(robot, rail_heading(robot), q)
    }

    /// [`new`](Self::new) with the rail's unit heading given
    /// ([`rail_heading`]): it is the same for every configuration, and the
    /// MPC's evaluation builds the frames of 25 stages twice per solve.
    pub(crate) fn on_rail(robot: &RobotModel, rail: Vector2<f64>, q: &[f64; NUM_JOINTS]) -> Self {
        let carriage = Vector2::new(robot.rail_origin[0], robot.rail_origin[1]) + rail * q[0];
        let arm_heading = unit(robot.rail_angle + q[1]);
        let theta = robot.rail_angle + q[1] + q[2];
        let c_arm_origin = carriage + arm_heading * robot.arm_length;
        LinkFrames {
            origins: [carriage, carriage, c_arm_origin],
            headings: [rail, arm_heading, unit(theta)],
            theta,
        }
    }

    /// World position of a point given in link `link_index`'s frame as
    /// (along, left).
    #[inline]
    pub fn point(&self, link_index: usize, along: f64, left: f64) -> Vector2<f64> {
        let h = self.headings[link_index];
        self.origins[link_index] + h * along + perp(h) * left
    }

    /// Jacobian of a world point rigidly attached to link `link_index` with
    /// respect to `q`: columns are ∂p/∂q1, ∂p/∂q2, ∂p/∂q3.
    pub fn point_jacobian(&self, link_index: usize, p: Vector2<f64>) -> Matrix2x3<f64> {
        let mut jac = Matrix2x3::zeros();
        jac.set_column(0, &self.headings[0]);
        if link_index >= 1 {
            jac.set_column(1, &perp(p - self.origins[1]));
        }
        if link_index >= 2 {
            jac.set_column(2, &perp(p - self.origins[2]));
        }
        jac
    }
}

/// End-effector pose `(x, y, θ)`.
pub fn ee_pose(robot: &RobotModel, q: &[f64; NUM_JOINTS]) -> Vector3<f64> {
    let frames = LinkFrames::new(robot, q);
    let p = frames.point(2, robot.c_arm_reach, 0.0);
    Vector3::new(p.x, p.y, frames.theta)
}

/// End-effector pose and its 3×3 Jacobian `∂(x, y, θ)/∂q`.
pub fn ee_pose_jacobian(robot: &RobotModel, q: &[f64; NUM_JOINTS]) -> (Vector3<f64>, Matrix3<f64>) {
    let frames = LinkFrames::new(robot, q);
    let p = frames.point(2, robot.c_arm_reach, 0.0);
    let planar = frames.point_jacobian(2, p);
    let mut jac = Matrix3::zeros();
    jac.fixed_view_mut::<2, 3>(0, 0).copy_from(&planar);
    jac[(2, 1)] = 1.0;
    jac[(2, 2)] = 1.0;
    (Vector3::new(p.x, p.y, frames.theta), jac)
}

/// Centre of one collision sphere in the world (x, y, z). Inlined: the
/// solver's evaluation takes it for every sphere of every stage, and as a
/// call (another codegen unit) it was 7 % of the closed loop's time.
#[inline]
pub fn sphere_centre(frames: &LinkFrames, sphere: &CollisionSphere) -> Vector3<f64> {
    let p = frames.point(sphere.link.index(), sphere.offset[0], sphere.offset[1]);
    Vector3::new(p.x, p.y, sphere.offset[2])
}

/// Centres of all collision spheres and their planar Jacobians.
///
/// The z row of each centre's Jacobian is zero (heights are fixed), so only
/// the 2×3 planar part is stored.
#[derive(Clone, Debug, PartialEq)]
pub struct SphereKinematics {
    /// Number of valid entries, equal to the robot's sphere count.
    pub count: usize,
    /// World centres; entries at and beyond `count` are zero.
    pub centres: [Vector3<f64>; MAX_SPHERES],
    /// `∂(x, y)/∂q` of each centre.
    pub jacobians: [Matrix2x3<f64>; MAX_SPHERES],
}

impl SphereKinematics {
    /// Computes every sphere centre and its Jacobian for joint positions `q`.
    pub fn new(robot: &RobotModel, q: &[f64; NUM_JOINTS]) -> Self {
        let frames = LinkFrames::new(robot, q);
        let mut out = SphereKinematics {
            count: robot.spheres.len(),
            centres: [Vector3::zeros(); MAX_SPHERES],
            jacobians: [Matrix2x3::zeros(); MAX_SPHERES],
        };
        for (i, sphere) in robot.spheres.iter().enumerate() {
            let c = sphere_centre(&frames, sphere);
            out.centres[i] = c;
            out.jacobians[i] = frames.point_jacobian(sphere.link.index(), c.xy());
        }
        out
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::robot::{JointLimits, Link};

    pub(crate) fn test_robot() -> RobotModel {
        let mut spheres = heapless::Vec::new();
        for (link, offset) in [
            (Link::Carriage, [0.1, -0.2, 2.3]),
            (Link::Arm, [0.5, 0.1, 2.3]),
            (Link::CArm, [0.2, 0.3, 1.0]),
            (Link::CArm, [1.2, 0.0, 0.4]),
        ] {
            spheres
                .push(CollisionSphere {
                    link,
                    offset,
                    radius: 0.4,
                })
                .unwrap();
        }
        RobotModel {
            rail_origin: [1.0, 4.5],
            rail_angle: 0.3,
            arm_length: 1.0,
            c_arm_reach: 1.2,
            spheres,
            limits: JointLimits {
                position_min: [0.0, -3.0, -3.0],
                position_max: [6.0, 3.0, 3.0],
                velocity_max: [0.3, 0.5, 0.5],
                acceleration_max: [0.5, 1.0, 1.0],
                jerk_max: [5.0, 10.0, 10.0],
            },
            ee_velocity_max: [0.3, 0.3, 0.5],
            sample_time: 0.05,
        }
    }

    const CONFIGS: [[f64; 3]; 5] = [
        [0.0, 0.0, 0.0],
        [1.5, 0.7, -1.2],
        [3.0, -2.1, 2.5],
        [5.9, 2.9, 0.1],
        [0.3, -0.4, -2.9],
    ];

    fn perturbed(q: &[f64; 3], j: usize, h: f64) -> [f64; 3] {
        let mut p = *q;
        p[j] += h;
        p
    }

    #[test]
    fn robot_validates() {
        test_robot().validate().unwrap();
    }

    #[test]
    fn ee_pose_at_zero_is_straight_along_the_rail() {
        let mut robot = test_robot();
        robot.rail_angle = 0.0;
        let pose = ee_pose(&robot, &[2.0, 0.0, 0.0]);
        assert!((pose - Vector3::new(1.0 + 2.0 + 1.0 + 1.2, 4.5, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn ee_jacobian_matches_central_differences() {
        let robot = test_robot();
        let h = 1e-6;
        for q in CONFIGS {
            let (_, jac) = ee_pose_jacobian(&robot, &q);
            for j in 0..3 {
                let fd = (ee_pose(&robot, &perturbed(&q, j, h))
                    - ee_pose(&robot, &perturbed(&q, j, -h)))
                    / (2.0 * h);
                assert!(
                    (jac.column(j) - fd).norm() < 1e-8,
                    "q={q:?} column {j}: {} vs {fd}",
                    jac.column(j)
                );
            }
        }
    }

    #[test]
    fn sphere_jacobians_match_central_differences() {
        let robot = test_robot();
        let h = 1e-6;
        for q in CONFIGS {
            let kin = SphereKinematics::new(&robot, &q);
            assert_eq!(kin.count, robot.spheres.len());
            for j in 0..3 {
                let plus = SphereKinematics::new(&robot, &perturbed(&q, j, h));
                let minus = SphereKinematics::new(&robot, &perturbed(&q, j, -h));
                for s in 0..kin.count {
                    let fd = (plus.centres[s] - minus.centres[s]) / (2.0 * h);
                    assert!(fd.z.abs() < 1e-12, "heights are fixed");
                    assert!(
                        (kin.jacobians[s].column(j) - fd.xy()).norm() < 1e-8,
                        "q={q:?} sphere {s} column {j}"
                    );
                }
            }
        }
    }

    #[test]
    fn sphere_on_c_arm_at_reach_is_the_isocentre() {
        let robot = test_robot();
        let q = [1.0, 0.4, -0.9];
        let kin = SphereKinematics::new(&robot, &q);
        let pose = ee_pose(&robot, &q);
        assert!((kin.centres[3].xy() - pose.xy()).norm() < 1e-12);
        assert_eq!(kin.centres[3].z, 0.4);
    }
}
