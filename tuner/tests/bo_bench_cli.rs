//! `tuner bo-bench` end to end: a tiny run's JSON report and bad arguments.

use std::process::Command;

fn tuner() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tuner"))
}

#[test]
fn a_tiny_benchmark_reports_json_with_both_methods() {
    let output = tuner()
        .args([
            "bo-bench",
            "--problem",
            "branin",
            "--seeds",
            "2",
            "--branin-budget",
            "8",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let branin = &report[0];
    assert_eq!(branin["problem"], "branin");
    assert_eq!(branin["budget"], 8);
    let seeds = branin["seeds"].as_array().unwrap();
    assert_eq!(seeds.len(), 2);
    for s in seeds {
        // Nothing can beat the global minimum.
        for key in ["bo_best", "random_best"] {
            assert!(s[key].as_f64().unwrap() >= 0.397887 - 1e-6, "{s}");
        }
        assert!(s["bo_mean_ask_ms"].as_f64().unwrap() >= 0.0);
    }
    let median = branin["bo"]["median"].as_f64().unwrap();
    let (q1, q3) = (
        branin["bo"]["q1"].as_f64().unwrap(),
        branin["bo"]["q3"].as_f64().unwrap(),
    );
    assert!(q1 <= median && median <= q3);
}

#[test]
fn the_table_names_the_target_verdict() {
    let output = tuner()
        .args([
            "bo-bench",
            "--problem",
            "branin",
            "--seeds",
            "1",
            "--branin-budget",
            "6",
        ])
        .output()
        .unwrap();
    assert!(output.status.success());
    let text = String::from_utf8(output.stdout).unwrap();
    assert!(text.contains("random best"), "{text}");
    assert!(
        text.contains("target MET") || text.contains("target MISSED"),
        "{text}"
    );
}

#[test]
fn zero_seeds_or_budget_is_a_clear_error() {
    for args in [
        vec!["bo-bench", "--seeds", "0"],
        vec![
            "bo-bench",
            "--problem",
            "hartmann6",
            "--hartmann6-budget",
            "0",
        ],
    ] {
        let output = tuner().args(&args).output().unwrap();
        assert!(!output.status.success());
        let stderr = String::from_utf8(output.stderr).unwrap();
        assert!(stderr.contains("must be at least 1"), "{stderr}");
    }
}
