//! Reference solvers built on clarabel, used to cross-check the controller.
