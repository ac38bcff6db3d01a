//! A tiny multi-objective run end to end: `tuner tune --objectives` writes
//! a front of non-dominated points, each validated on both held-out sets;
//! `tuner pick` makes a point the run's result by index and by rule, and
//! names what is wrong in a bad rule; `--resume` refuses other objectives.

mod tune_support;

use std::path::Path;

use autotune::front::{Front, load_front};
use autotune::tuning::TuneResult;
use bayesopt::pareto::dominates;
use tune_support::{failure, node_dir, success, tuner};

/// The golden test's small counts, with two objectives.
fn tune_args<'a>(out: &'a str, nodes: &'a str) -> Vec<&'a str> {
    vec![
        "tune",
        "--deterministic",
        "--quiet",
        "--no-pin",
        "--objectives",
        "performance,safety",
        "--safety",
        "closest",
        "--budget",
        "6",
        "--initial-points",
        "3",
        "--movement-count",
        "2",
        "--human-count",
        "1",
        "--movement-duration",
        "3",
        "--selection-count",
        "0",
        "--front-validation-count",
        "2",
        "--front-validation-duration",
        "3",
        "--movement-seed",
        "5",
        "--seed",
        "11",
        "--workers",
        "1",
        "--out",
        out,
        "--node-dir",
        nodes,
    ]
}

/// `picked.h` compiles as C11 against the C ABI's header, both structs
/// used, without a warning.
fn compiles_against_the_c_abi(run: &Path) {
    let source = run.join("use_picked.c");
    std::fs::write(
        &source,
        "#include \"picked.h\"\nint main(void) {\n    return (int)(MPC_PICKED_PARAMS.prediction_horizon + MPC_PICKED_SOLVER_TUNING.max_qp_iterations) < 0;\n}\n",
    )
    .unwrap();
    let include = Path::new(env!("CARGO_MANIFEST_DIR")).join("../controller/include");
    let output = std::process::Command::new("cc")
        .args([
            "-std=c11",
            "-fsyntax-only",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-I",
        ])
        .arg(&include)
        .arg("-I")
        .arg(run)
        .arg(&source)
        .output()
        .expect("a C compiler (cc) runs");
    assert!(
        output.status.success(),
        "picked.h does not compile: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

fn result(run: &Path) -> TuneResult {
    serde_json::from_str(&std::fs::read_to_string(run.join("result.json")).unwrap()).unwrap()
}

fn check_front(front: &Front) {
    assert_eq!(front.evaluations, 7);
    assert!(!front.points.is_empty(), "{front:?}");
    for a in &front.points {
        for b in &front.points {
            assert!(
                !dominates(&a.values, &b.values),
                "point {} dominates point {}",
                a.point,
                b.point
            );
        }
        // No feasible evaluation dominates a point of the front either.
        for e in front.evaluated.iter().filter(|e| e.feasible) {
            if let Some(v) = &e.values {
                assert!(!dominates(v, &a.values), "evaluation {} dominates", e.index);
            }
        }
        // Each point validated on both held-out sets, with Table III.
        let sets: Vec<&str> = a.validation.iter().map(|v| v.set.as_str()).collect();
        assert_eq!(sets, ["paper", "human"]);
        for v in &a.validation {
            assert_eq!(v.movements_compared, 2, "{v:?}");
            assert!(v.values.is_some() && v.base_values.is_some(), "{v:?}");
            assert!(v.comparison.iter().any(|r| r.weight.is_none()), "no J row");
            assert!(Path::new(&v.folder).is_relative());
        }
        // The closest approach is shown positive.
        assert_eq!(a.shown[1], -a.values[1]);
    }
    assert_eq!(front.hypervolume_trace.len(), front.evaluations);
    assert!(front.hypervolume_trace.windows(2).all(|w| w[1] >= w[0]));
    let labels: Vec<&str> = front.markers.iter().map(|m| m.label.as_str()).collect();
    assert_eq!(labels, ["baseline", "paper tuned"]);
}

#[test]
fn a_tiny_multi_objective_run_gives_a_validated_front_and_pick_writes_a_point() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let (run_text, nodes) = (run.display().to_string(), node_dir().display().to_string());
    let stdout = success(&tuner(dir.path(), &tune_args(&run_text, &nodes)));
    assert!(stdout.contains("front: "), "{stdout}");
    let front = load_front(&run).unwrap();
    check_front(&front);
    for file in [
        "front.csv",
        "front.html",
        "front.md",
        "figures/front-performance-safety.svg",
        "figures/front-hypervolume.svg",
    ] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    for v in &front.points[0].validation {
        assert!(run.join(&v.folder).join("report.json").is_file());
    }
    let csv = std::fs::read_to_string(run.join("front.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + front.points.len());
    // Before a pick there is no best ξ, and validate says what to do.
    assert!(result(&run).best_xi.is_none());
    let e = failure(&tuner(
        dir.path(),
        &["validate", "--from", &run_text, "--node-dir", &nodes],
    ));
    assert!(e.contains("tuner pick"), "{e}");

    // Pick by index.
    let last = front.points.len() - 1;
    let out = success(&tuner(
        dir.path(),
        &["pick", &run_text, "--index", &last.to_string()],
    ));
    assert!(
        out.contains("result.json") && out.contains("picked.h"),
        "{out}"
    );
    let picked = result(&run);
    assert_eq!(picked.best_xi, Some(front.points[last].xi));
    assert_eq!(picked.best_index, Some(front.points[last].index));
    let header = std::fs::read_to_string(run.join("picked.h")).unwrap();
    assert!(header.contains("MPC_PICKED_PARAMS"), "{header}");
    compiles_against_the_c_abi(&run);

    // Pick by rule: the best performance among the points at least as
    // clear as the median point.
    let mut closest: Vec<f64> = front.points.iter().map(|p| p.shown[1]).collect();
    closest.sort_by(f64::total_cmp);
    let floor = closest[closest.len() / 2];
    let rule = format!("best performance with closest >= {floor}");
    let expected = front
        .points
        .iter()
        .filter(|p| p.shown[1] >= floor)
        .min_by(|a, b| a.shown[0].total_cmp(&b.shown[0]))
        .unwrap();
    success(&tuner(dir.path(), &["pick", &run_text, "--rule", &rule]));
    assert_eq!(result(&run).best_xi, Some(expected.xi));

    // The same kind of rule on the validated values of the held-out
    // paper-style set: the best held-out performance among all points.
    let on_paper = |p: &autotune::front::FrontPoint| {
        p.validation
            .iter()
            .find(|v| v.set == "paper")
            .and_then(|v| v.values.as_ref())
            .map(|v| v[0])
    };
    let held_out_best = front
        .points
        .iter()
        .filter(|p| on_paper(p).is_some())
        .min_by(|a, b| on_paper(a).unwrap().total_cmp(&on_paper(b).unwrap()))
        .unwrap();
    success(&tuner(
        dir.path(),
        &[
            "pick",
            &run_text,
            "--rule",
            "best performance",
            "--on",
            "paper",
        ],
    ));
    let picked = result(&run);
    assert_eq!(picked.best_xi, Some(held_out_best.xi));
    assert!(
        picked.picked.as_ref().unwrap().how.contains("--on paper"),
        "{:?}",
        picked.picked
    );
    let e = failure(&tuner(
        dir.path(),
        &[
            "pick",
            &run_text,
            "--rule",
            "best performance",
            "--on",
            "lab",
        ],
    ));
    assert!(e.contains("--on lab") && e.contains("paper, human"), "{e}");
    // Back to the training rule for the checks below.
    success(&tuner(dir.path(), &["pick", &run_text, "--rule", &rule]));

    // A bad rule, an impossible rule and a bad index are named.
    let e = failure(&tuner(
        dir.path(),
        &[
            "pick",
            &run_text,
            "--rule",
            "best performance with time >= 1 ms",
        ],
    ));
    assert!(
        e.contains("\"time\" is not an objective of this run"),
        "{e}"
    );
    let e = failure(&tuner(
        dir.path(),
        &[
            "pick",
            &run_text,
            "--rule",
            "best performance with closest >= 5 m",
        ],
    ));
    assert!(e.contains("no point of the front"), "{e}");
    let e = failure(&tuner(
        dir.path(),
        &["pick", &run_text, "--index", &(last + 1).to_string()],
    ));
    assert!(
        e.contains(&format!("the front has {} points", last + 1)),
        "{e}"
    );

    // Resuming with other objectives is refused; with the same ones it
    // finds the run complete and rebuilds the same front without playing
    // the validations again.
    let mut other = tune_args(&run_text, &nodes);
    other.push("--resume");
    let at = other
        .iter()
        .position(|a| *a == "performance,safety")
        .unwrap();
    other[at] = "performance,time";
    let e = failure(&tuner(dir.path(), &other));
    assert!(
        e.contains("--objectives") && e.contains("performance,safety"),
        "{e}"
    );
    let e = failure(&tuner(
        dir.path(),
        &[
            "tune",
            "--quiet",
            "--resume",
            "--out",
            &run_text,
            "--objectives",
            "performance,safety",
            "--safety",
            "within:0.05",
            "--node-dir",
            &nodes,
        ],
    ));
    assert!(e.contains("within:0.05"), "{e}");
    let stdout = success(&tuner(
        dir.path(),
        &[
            "tune",
            "--quiet",
            "--resume",
            "--out",
            &run_text,
            "--node-dir",
            &nodes,
        ],
    ));
    assert!(stdout.contains("front: "), "{stdout}");
    let again = load_front(&run).unwrap();
    assert_eq!(again.points, front.points);
    // The resume kept the user's pick.
    let kept = result(&run);
    assert_eq!(kept.best_xi, Some(expected.xi));
    assert!(
        kept.picked
            .as_ref()
            .is_some_and(|p| p.index == expected.index && p.how.contains("--rule")),
        "{:?}",
        kept.picked
    );
}
