//! MPC formulation and SQP solver (in progress).
