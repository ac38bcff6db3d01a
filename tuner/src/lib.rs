//! The offline tuner: movement sets ([`movements`]; human-like joystick
//! input in [`human_input`]), shared-memory rollouts ([`rollout`]), the six
//! metrics ([`metrics`]), the objective and its constraints
//! ([`objective`]), the Bayesian optimizer ([`bo`]) and the
//! tuning run of the paper's Algorithm 1 ([`tuning`]), the validation of a
//! tuned ξ against a base ξ ([`validation`]) and its report ([`report`]);
//! plus ESDF tooling and the clarabel reference solver
//! ([`reference`](mod@reference)).

pub mod bo;
pub mod calibration;
pub mod human_input;
pub mod metrics;
pub mod movements;
pub mod objective;
pub mod reference;
pub mod report;
pub mod rollout;
pub mod study;
pub mod tuning;
pub mod user_study;
pub mod validation;
