//! A small deterministic tuning run gives the very history, ξ and selection
//! that the recorded run in `tests/golden/deterministic-tune/` gave, byte
//! for byte: refactors of the procedure, the optimizer or the nodes must
//! not change what `tuner tune --deterministic` computes.
//!
//! The recording was made with the command of [`GOLDEN_ARGS`] (output
//! folder and node directory aside) on the code before the tuner was split
//! into crates (commit 26c15b2). A change that is meant to change the
//! results (a new parameter, another default) records it again:
//! `cargo build --release -p tuner -p shm-bridge --bins`, then run
//! `target/release/tuner tune` with these arguments and `--out DIR
//! --node-dir target/release`, and
//! copy `history.jsonl`, `movements.toml`, `selection.json`,
//! `selection.toml` and `result.json` here, and stdout without its `run
//! folder:` and `result:` lines and the wall times of its `evaluations:`
//! line as `stdout.txt`.

mod tune_support;

use std::path::{Path, PathBuf};
use std::process::Command;

use tune_support::node_dir;

/// The recorded run: three training and one selection movement of 3 s,
/// four initial points and six BO proposals, one node pair.
const GOLDEN_ARGS: &[&str] = &[
    "tune",
    "--deterministic",
    "--quiet",
    "--no-pin",
    "--budget",
    "10",
    "--initial-points",
    "4",
    "--movement-count",
    "2",
    "--human-count",
    "1",
    "--movement-duration",
    "3",
    "--selection-count",
    "1",
    "--movement-seed",
    "5",
    "--seed",
    "11",
    "--workers",
    "1",
];

/// The files compared byte for byte.
const EXACT_FILES: [&str; 4] = [
    "history.jsonl",
    "movements.toml",
    "selection.json",
    "selection.toml",
];

/// Fields of `result.json` that hold wall-clock times.
const TIMING_FIELDS: [&str; 3] = ["wall_s", "rollout_s", "proposal_s"];

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/deterministic-tune")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `result.json` without its wall-clock fields.
fn result_without_times(path: &Path) -> serde_json::Value {
    let mut value: serde_json::Value = serde_json::from_str(&read(path)).unwrap();
    let object = value.as_object_mut().expect("result.json is an object");
    for field in TIMING_FIELDS {
        assert!(
            object.remove(field).is_some(),
            "{}: no `{field}`",
            path.display()
        );
    }
    value
}

/// `line` with the run folder of a `--from <folder>` as `RUN`.
fn without_run_folder(line: &str) -> String {
    match line.split_once("--from ") {
        Some((head, tail)) => {
            let rest = tail.find('`').map_or("", |at| &tail[at..]);
            format!("{head}--from RUN{rest}")
        }
        None => line.to_owned(),
    }
}

/// Stdout without the lines that name the folder or give wall times, and
/// with the folder in the verdict as `RUN`.
fn stable_stdout(stdout: &str) -> String {
    stdout
        .lines()
        .filter(|l| !l.starts_with("run folder:") && !l.starts_with("result:"))
        .map(
            |l| match (l.starts_with("evaluations:"), l.find("; wall ")) {
                (true, Some(at)) => l[..at].to_owned(),
                _ => without_run_folder(l),
            },
        )
        .map(|l| format!("{l}\n"))
        .collect()
}

#[test]
fn a_deterministic_run_repeats_the_recorded_history_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let output = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .args(GOLDEN_ARGS)
        .arg("--out")
        .arg(&out)
        .arg("--node-dir")
        .arg(node_dir())
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "tuner tune failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let golden = golden_dir();
    for file in EXACT_FILES {
        let (got, want) = (read(&out.join(file)), read(&golden.join(file)));
        if got != want {
            let line = got
                .lines()
                .zip(want.lines())
                .position(|(a, b)| a != b)
                .map_or("a missing or extra line".to_owned(), |i| {
                    format!("line {}", i + 1)
                });
            panic!("{file} differs from the recording at {line}");
        }
    }
    assert_eq!(
        result_without_times(&out.join("result.json")),
        result_without_times(&golden.join("result.json")),
        "result.json differs from the recording"
    );
    assert_eq!(
        stable_stdout(&String::from_utf8_lossy(&output.stdout)),
        read(&golden.join("stdout.txt")),
        "the final lines differ from the recording"
    );
}
