//! Workspace-level benchmarks; the code is under `benches/`.
