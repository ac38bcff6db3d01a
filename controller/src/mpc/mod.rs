//! MPC formulation and SQP solver (in progress: the SQP lands with the QP
//! solver).

// Used by the SQP, which lands with the QP solver.
#[allow(dead_code)]
mod formulation;
mod params;

pub use params::{DEFAULT_BLENDING, MpcParams, ParamsError};
