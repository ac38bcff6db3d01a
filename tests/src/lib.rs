//! Workspace-level integration tests; the code is under `tests/`.
