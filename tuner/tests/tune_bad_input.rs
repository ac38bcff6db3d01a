//! Bad input to `tuner tune` and `tuner evaluate`: each case fails with an
//! error naming the input, and no completed evaluation is lost.

mod tune_support;

use std::os::unix::fs::PermissionsExt;

use tune_support::{failure, history_lines, node_dir, tuner};

const SMALL: [&str; 7] = [
    "--movement-count",
    "1",
    "--human-count",
    "0",
    "--movement-duration",
    "2",
    "--no-pin",
];

#[test]
fn a_budget_of_zero_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--budget", "0", "--out", "run"],
    ));
    assert!(e.contains("--budget") && e.contains("at least 1"), "{e}");
    assert!(!dir.path().join("run").exists());
    assert!(!dir.path().join("results").exists());
}

#[test]
fn inverted_or_unknown_bounds_name_the_parameter() {
    let dir = tempfile::tempdir().unwrap();
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--bound", "c1=20:1", "--out", "run"],
    ));
    assert!(
        e.contains("c1") && e.contains("below the upper bound"),
        "{e}"
    );
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--bound", "Qz=1:2", "--out", "run"],
    ));
    assert!(e.contains("Qz") && e.contains("Qtheta"), "{e}");
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--bound", "Np=5-40", "--out", "run"],
    ));
    assert!(e.contains("NAME=LOWER:UPPER"), "{e}");
    assert!(!dir.path().join("run").exists());
}

#[test]
fn malformed_movement_files_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let nan = dir.path().join("nan.toml");
    std::fs::write(
        &nan,
        "version = 1\n[[movement]]\nid = 0\ninitial_q = [2.0, 0.3, -0.4]\n\
         segments = [{ duration_s = 1.0, velocity = [nan, 0.0, 0.0] }]\n",
    )
    .unwrap();
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--movements", "nan.toml", "--out", "run"],
    ));
    assert!(e.contains("nan.toml") && e.contains("velocity"), "{e}");
    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "version = 1\n[[movement]\nid = 0\n").unwrap();
    let e = failure(&tuner(
        dir.path(),
        &["evaluate", "--movements", "broken.toml"],
    ));
    assert!(e.contains("broken.toml"), "{e}");
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--movements", "missing.toml", "--out", "run"],
    ));
    assert!(e.contains("missing.toml"), "{e}");
    assert!(!dir.path().join("run").exists());
}

#[test]
fn missing_or_failing_nodes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let mut args = vec!["evaluate", "--node-dir", empty.to_str().unwrap()];
    args.extend(SMALL);
    let e = failure(&tuner(dir.path(), &args));
    assert!(e.contains("plant-node") && e.contains("not found"), "{e}");

    // A plant program that exits at once, next to the real controller.
    let failing = dir.path().join("failing");
    std::fs::create_dir(&failing).unwrap();
    let plant = failing.join("plant-node");
    std::fs::write(
        &plant,
        "#!/bin/sh\necho 'plant-node: broken on purpose' >&2\nexit 3\n",
    )
    .unwrap();
    std::fs::set_permissions(&plant, std::fs::Permissions::from_mode(0o755)).unwrap();
    std::os::unix::fs::symlink(
        node_dir().join("controller-node"),
        failing.join("controller-node"),
    )
    .unwrap();
    let mut args = vec!["evaluate", "--node-dir", failing.to_str().unwrap()];
    args.extend(SMALL);
    let e = failure(&tuner(dir.path(), &args));
    assert!(e.contains("plant-node") && e.contains("exited"), "{e}");

    // A run with completed evaluations, resumed with the failing plant:
    // the error names the node and the history keeps every evaluation.
    let real = node_dir();
    let mut args = vec![
        "tune",
        "--out",
        "run",
        "--budget",
        "1",
        "--initial-points",
        "1",
    ];
    args.extend(["--node-dir", real.to_str().unwrap()]);
    args.extend(SMALL);
    let ok = tuner(dir.path(), &args);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let history = dir.path().join("run").join("history.jsonl");
    let before = std::fs::read(&history).unwrap();
    assert_eq!(history_lines(&history).len(), 3);
    let mut args = vec!["tune", "--out", "run", "--resume", "--budget", "3"];
    args.extend(["--node-dir", failing.to_str().unwrap()]);
    args.extend(SMALL);
    let e = failure(&tuner(dir.path(), &args));
    assert!(e.contains("plant-node"), "{e}");
    assert_eq!(std::fs::read(&history).unwrap(), before);
}

#[test]
fn evaluate_lists_valid_names_and_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let e = failure(&tuner(dir.path(), &["evaluate", "--set", "Qz=1"]));
    assert!(
        e.contains("Qz") && e.contains("Np, Nc, Qx, Qy, Qtheta"),
        "{e}"
    );
    let e = failure(&tuner(dir.path(), &["evaluate", "--params", "25,13,1"]));
    assert!(
        e.contains("7 comma-separated") && e.contains("Np,Nc,Qx,Qy,Qtheta,c1,c2"),
        "{e}"
    );
    let e = failure(&tuner(dir.path(), &["evaluate", "--np", "50"]));
    assert!(e.contains("Np") && e.contains("1..=40"), "{e}");
    let e = failure(&tuner(dir.path(), &["evaluate", "--nc", "30"]));
    assert!(e.contains("Nc") && e.contains("Np"), "{e}");
    let e = failure(&tuner(dir.path(), &["evaluate", "--set", "c1=-2"]));
    assert!(e.contains("c1"), "{e}");
}

#[test]
fn evaluate_prints_json_with_metrics_and_j() {
    let dir = tempfile::tempdir().unwrap();
    let real = node_dir();
    let mut args = vec![
        "evaluate",
        "--params",
        "21,5,3.047,0.62117,5.9981,7.3219,20.138",
    ];
    args.extend([
        "--json",
        "--node-dir",
        real.to_str().unwrap(),
        "--logs",
        "logs",
    ]);
    args.extend(SMALL);
    let out = tuner(dir.path(), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["xi"][1], 5.0);
    let j = report["assessment"]["objective"].as_f64().unwrap();
    assert!(j > 0.0 && j <= 1.0 + 1e-9, "self-scaled J {j}");
    assert_eq!(report["movements"].as_array().unwrap().len(), 1);
    assert!(report["assessment"]["mean_metrics"]["curvature_change"].is_number());
    assert!(dir.path().join("logs").join("movement-000.csv").is_file());
}

#[test]
fn a_bound_beyond_the_horizon_capacity_is_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let e = failure(&tuner(
        dir.path(),
        &["tune", "--bound", "Np=5:1000", "--out", "run"],
    ));
    assert!(e.contains("Np=5:1000") && e.contains("1..=40"), "{e}");
    assert!(!dir.path().join("run").exists());
}

/// A finished one-evaluation run to resume.
fn tiny_run(dir: &std::path::Path) {
    let nodes = node_dir();
    let mut args = vec![
        "tune",
        "--budget",
        "1",
        "--selection-candidates",
        "0",
        "--node-dir",
        nodes.to_str().unwrap(),
        "--out",
        "run",
        "--quiet",
    ];
    args.extend(SMALL);
    let out = tuner(dir, &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn resume_refuses_options_that_would_change_the_run() {
    let dir = tempfile::tempdir().unwrap();
    tiny_run(dir.path());
    let before = history_lines(&dir.path().join("run/history.jsonl"));
    for (extra, needle) in [
        (&["--seed", "99"][..], "--seed"),
        (&["--bound", "c1=2:20"][..], "--bound"),
        (&["--initial", "20,10,1,1,1,5,20"][..], "--initial"),
        (&["--cost-exponent", "0"][..], "--cost-exponent"),
        (&["--metrics", "paper"][..], "--metrics"),
        (&["--deterministic"][..], "--deterministic"),
        (&["--movements", "other.toml"][..], "--movements"),
    ] {
        let mut args = vec!["tune", "--resume", "--budget", "2", "--out", "run"];
        args.extend_from_slice(extra);
        let e = failure(&tuner(dir.path(), &args));
        assert!(
            e.contains(needle) && (e.contains("differs") || e.contains("not the run's")),
            "{extra:?}: {e}"
        );
    }
    // Nothing was evaluated or written by the refused calls.
    assert_eq!(history_lines(&dir.path().join("run/history.jsonl")), before);
    // The run's own values are accepted.
    let e = tuner(
        dir.path(),
        &[
            "tune", "--resume", "--seed", "7", "--budget", "1", "--out", "run",
        ],
    );
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
}

#[test]
fn a_folder_another_process_writes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir(&run).unwrap();
    // This test process holds the folder's lock, as a running tune would.
    let _held = autotune::tuning::lock_folder(&run).unwrap();
    let mut args = vec!["tune", "--out", "run", "--quiet"];
    args.extend(SMALL);
    let e = failure(&tuner(dir.path(), &args));
    let owner = format!("tuner process {} is writing", std::process::id());
    assert!(e.contains(&owner), "{e}");
    assert!(!run.join("history.jsonl").exists());
    let e = failure(&tuner(
        dir.path(),
        &["validate", "--params", "Np=21", "--out", "run"],
    ));
    assert!(e.contains(&owner), "{e}");
}

#[test]
fn evaluate_takes_named_parameters_like_validate() {
    let dir = tempfile::tempdir().unwrap();
    let real = node_dir();
    let mut args = vec![
        "evaluate",
        "--params",
        "Np=21,Nc=5",
        "--json",
        "--node-dir",
        real.to_str().unwrap(),
    ];
    args.extend(SMALL);
    let out = tuner(dir.path(), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // Named components change, the others keep the baseline's values.
    assert_eq!(report["xi"][0], 21.0);
    assert_eq!(report["xi"][1], 5.0);
    assert_eq!(report["xi"][5], 5.0);
    let e = failure(&tuner(dir.path(), &["evaluate", "--params", "Np=25,Nc=x"]));
    assert!(e.contains("Nc") && e.contains("\"x\""), "{e}");
}

#[test]
fn validate_without_a_source_takes_the_newest_tuning_run() {
    let dir = tempfile::tempdir().unwrap();
    let nodes = node_dir();
    for stamp in ["20260101T000000Z", "20261224T000000Z"] {
        let out = format!("results/tune-{stamp}");
        let mut args = vec![
            "tune",
            "--budget",
            "1",
            "--selection-candidates",
            "0",
            "--node-dir",
            nodes.to_str().unwrap(),
            "--out",
            &out,
            "--quiet",
        ];
        args.extend(SMALL);
        let run = tuner(dir.path(), &args);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let out = tuner(
        dir.path(),
        &[
            "validate",
            "--movement-count",
            "1",
            "--movement-duration",
            "2",
            "--no-pin",
            "--node-dir",
            nodes.to_str().unwrap(),
            "--out",
            "v",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("v/report.json")).unwrap())
            .unwrap();
    assert!(
        report["tuning_run"]["folder"]
            .as_str()
            .unwrap()
            .ends_with("tune-20261224T000000Z"),
        "{}",
        report["tuning_run"]
    );
}

#[test]
fn malformed_fixed_weights_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    for (rule, wanted) in [
        ("weights:1", "1 weights for 2 objectives"),
        ("weights:a,b", "must be numbers"),
        ("weights:0.5,-1", "weight 1 is -1"),
        ("weights:0,0", "sum to 0"),
        ("chebyshev", "valid: ehvi, parego, weights:"),
    ] {
        let e = failure(&tuner(
            dir.path(),
            &[
                "tune",
                "--objectives",
                "performance,safety",
                "--acquisition",
                rule,
                "--out",
                "run",
            ],
        ));
        assert!(
            e.contains("--acquisition") && e.contains(wanted),
            "{rule}: {e}"
        );
        assert!(!dir.path().join("run").exists());
    }
}
