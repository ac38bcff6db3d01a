//! The MPC shared controller for the IGT C-arm, `no_std` and allocation-free.
//!
//! This crate holds everything that runs in the real-time loop:
//! - [`robot`]: the robot model (kinematic structure, collision spheres,
//!   limits), fixed-size;
//! - [`kinematics`]: end-effector pose, sphere centres and their Jacobians;
//! - [`esdf`]: a borrowed view of a precomputed signed distance table with
//!   C¹ quadratic B-spline interpolation and analytic derivatives;
//! - [`esdf_layers`]: optional 2D layers of the table at the spheres'
//!   fixed heights, in caller memory, for faster queries.
//!
//! It never allocates and never needs `std`; tests run on the host.
#![no_std]

#[cfg(feature = "capi")]
pub mod capi;
pub mod esdf;
pub mod esdf_layers;
pub mod kinematics;
mod math;
pub mod mpc;
pub mod qp;
pub mod robot;

pub use esdf::{EsdfError, EsdfHeader, EsdfView};
pub use esdf_layers::{EsdfLayers, EsdfLayersError};
pub use mpc::{
    MpcInput, MpcParams, MpcProblem, MpcWorkspace, SolveError, SolveReport, SolveStatus,
    SolverSettings,
};
pub use robot::{
    CollisionSphere, JointLimits, Link, MAX_SPHERES, NUM_JOINTS, RobotError, RobotModel,
};
