//! Dense convex QP solver (in progress).
