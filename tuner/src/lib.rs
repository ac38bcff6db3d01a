//! The offline tuner: ESDF tooling and the clarabel reference solver.
//!
//! Movements, rollouts, metrics and Bayesian optimization arrive with the
//! tuner issue.

pub mod bo;
pub mod metrics;
pub mod movements;
pub mod objective;
pub mod reference;
pub mod rollout;
pub mod tuning;
