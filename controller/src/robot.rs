//! The robot model: kinematic structure, collision spheres and limits.
//!
//! The structure is the IGT C-arm's: a prismatic rail joint `q1`, then two
//! revolute joints `q2`, `q3` about vertical axes, all acting in the horizontal
//! plane. Numbers come from a fixture file (see the `fixtures` crate), never
//! from code; this type only holds them, fixed-size, so that the controller can
//! keep one by value without a heap.

use heapless::Vec;

/// Number of joints: rail `q1` (m), `q2` (rad), `q3` (rad).
pub const NUM_JOINTS: usize = 3;

/// The most collision spheres a robot model can carry.
pub const MAX_SPHERES: usize = 16;

/// The link a collision sphere is rigidly attached to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Link {
    /// The carriage on the rail, moved by `q1`; its frame points along the rail.
    Carriage,
    /// The arm turned by `q2` about a vertical axis through the carriage.
    Arm,
    /// The C-arm turned by `q3` about a vertical axis at the arm's end. Its
    /// frame's x axis points from that axis to the isocentre.
    CArm,
}

impl Link {
    /// Index of the link's frame in [`crate::kinematics::LinkFrames`].
    pub const fn index(self) -> usize {
        match self {
            Link::Carriage => 0,
            Link::Arm => 1,
            Link::CArm => 2,
        }
    }
}

/// A collision sphere: a link, an offset in that link's frame and a radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionSphere {
    /// The link the sphere moves with.
    pub link: Link,
    /// Offset of the centre in the link frame: along the link (m), to the
    /// link's left (m), and the absolute height above the floor (m). Heights
    /// are fixed because every joint moves in the horizontal plane.
    pub offset: [f64; 3],
    /// Radius (m).
    pub radius: f64,
}

/// Joint limits; index `i` is joint `q_{i+1}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position bound (m or rad).
    pub position_min: [f64; NUM_JOINTS],
    /// Upper position bound (m or rad).
    pub position_max: [f64; NUM_JOINTS],
    /// Symmetric velocity bound (m/s or rad/s).
    pub velocity_max: [f64; NUM_JOINTS],
    /// Symmetric acceleration bound (m/s² or rad/s²).
    pub acceleration_max: [f64; NUM_JOINTS],
    /// Symmetric jerk bound (m/s³ or rad/s³).
    pub jerk_max: [f64; NUM_JOINTS],
}

/// The complete robot model used by the kinematics and the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    /// World position (x, y) of the rail's origin, where `q1 = 0` (m).
    pub rail_origin: [f64; 2],
    /// Direction of the rail in the world plane, from the x axis (rad).
    pub rail_angle: f64,
    /// Distance from the `q2` axis to the `q3` axis (m).
    pub arm_length: f64,
    /// Distance from the `q3` axis to the isocentre, the end-effector (m).
    pub c_arm_reach: f64,
    /// Collision spheres, at most [`MAX_SPHERES`].
    pub spheres: Vec<CollisionSphere, MAX_SPHERES>,
    /// Joint limits.
    pub limits: JointLimits,
    /// Symmetric bound on the end-effector velocity components
    /// (ẋ m/s, ẏ m/s, θ̇ rad/s). A box keeps the constraint linear in the
    /// joint velocities for a given Jacobian.
    pub ee_velocity_max: [f64; 3],
    /// Controller sample time Ts (s).
    pub sample_time: f64,
}

/// Why a [`RobotModel`] is not usable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobotError {
    /// A geometric parameter is NaN or infinite.
    NonFinite {
        /// Which parameter.
        field: &'static str,
    },
    /// A parameter that must be strictly positive is not.
    NotPositive {
        /// Which parameter.
        field: &'static str,
        /// Index within the parameter (joint or sphere), 0 when scalar.
        index: usize,
    },
    /// A lower joint bound is not below the upper one.
    InvertedPositionLimits {
        /// Joint index, 0-based.
        joint: usize,
    },
    /// The model has no collision spheres.
    NoSpheres,
}

impl core::fmt::Display for RobotError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RobotError::NonFinite { field } => write!(f, "{field} must be finite"),
            RobotError::NotPositive { field, index } => {
                write!(f, "{field}[{index}] must be positive and finite")
            }
            RobotError::InvertedPositionLimits { joint } => write!(
                f,
                "joint {} position_min must be below position_max",
                joint + 1
            ),
            RobotError::NoSpheres => write!(f, "the robot needs at least one collision sphere"),
        }
    }
}

fn positive(values: &[f64], field: &'static str) -> Result<(), RobotError> {
    match values.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
        Some(index) => Err(RobotError::NotPositive { field, index }),
        None => Ok(()),
    }
}

fn finite(values: &[f64], field: &'static str) -> Result<(), RobotError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(RobotError::NonFinite { field })
    }
}

impl RobotModel {
    /// Checks every number; a model that passes is safe to hand to the
    /// kinematics and the controller.
    pub fn validate(&self) -> Result<(), RobotError> {
        finite(&self.rail_origin, "rail_origin")?;
        finite(&[self.rail_angle], "rail_angle")?;
        positive(&[self.arm_length], "arm_length")?;
        positive(&[self.c_arm_reach], "c_arm_reach")?;
        if self.spheres.is_empty() {
            return Err(RobotError::NoSpheres);
        }
        for sphere in &self.spheres {
            finite(&sphere.offset, "sphere offset")?;
        }
        for (index, sphere) in self.spheres.iter().enumerate() {
            if !(sphere.radius.is_finite() && sphere.radius > 0.0) {
                return Err(RobotError::NotPositive {
                    field: "sphere radius",
                    index,
                });
            }
        }
        let l = &self.limits;
        finite(&l.position_min, "position_min")?;
        finite(&l.position_max, "position_max")?;
        if let Some(joint) = (0..NUM_JOINTS).find(|&j| l.position_min[j] >= l.position_max[j]) {
            return Err(RobotError::InvertedPositionLimits { joint });
        }
        positive(&l.velocity_max, "velocity_max")?;
        positive(&l.acceleration_max, "acceleration_max")?;
        positive(&l.jerk_max, "jerk_max")?;
        positive(&self.ee_velocity_max, "ee_velocity_max")?;
        positive(&[self.sample_time], "sample_time")?;
        Ok(())
    }

    /// Whether `q` lies within the position limits (inclusive).
    pub fn within_position_limits(&self, q: &[f64; NUM_JOINTS]) -> bool {
        (0..NUM_JOINTS)
            .all(|j| q[j] >= self.limits.position_min[j] && q[j] <= self.limits.position_max[j])
    }
}
