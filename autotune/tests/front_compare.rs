//! `compare_fronts`: runs of the same objectives measured below one common
//! reference point, with hypervolumes computed by hand here.

use std::path::Path;

use autotune::front::{EvaluatedPoint, FRONT_VERSION, Front, compare_fronts, save_front};
use autotune::tuning::{ObjectiveSet, SafetyDefinition};
use bayesopt::MultiAcquisition;

/// A front whose history is `evaluated` (values, feasible), with the run's
/// own reference point.
fn write(
    run: &Path,
    safety: SafetyDefinition,
    fixed_weights: Option<Vec<f64>>,
    reference: [f64; 2],
    evaluated: &[([f64; 2], bool)],
) {
    let front = Front {
        version: FRONT_VERSION,
        objectives: ObjectiveSet::parse("performance,safety", safety).unwrap(),
        acquisition: if fixed_weights.is_some() {
            MultiAcquisition::ParEgo
        } else {
            MultiAcquisition::Ehvi
        },
        fixed_weights,
        labels: vec!["performance J".into(), "closest approach (m)".into()],
        evaluations: evaluated.len(),
        feasible_evaluations: evaluated.iter().filter(|(_, f)| *f).count(),
        reference_point: Some(reference.to_vec()),
        hypervolume: 0.0,
        hypervolume_trace: Vec::new(),
        mean_proposal_s: None,
        points: Vec::new(),
        evaluated: evaluated
            .iter()
            .enumerate()
            .map(|(index, (values, feasible))| EvaluatedPoint {
                index,
                values: Some(values.to_vec()),
                feasible: *feasible,
            })
            .collect(),
        markers: Vec::new(),
        held_out: Vec::new(),
    };
    std::fs::create_dir_all(run).unwrap();
    save_front(run, &front).unwrap();
}

#[test]
fn runs_are_measured_below_the_worst_of_their_reference_points() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("ehvi"), dir.path().join("weights"));
    write(
        &a,
        SafetyDefinition::Closest,
        None,
        [1.0, 1.0],
        &[([0.5, 0.5], true), ([0.2, 0.8], true)],
    );
    write(
        &b,
        SafetyDefinition::Closest,
        Some(vec![0.5, 0.5]),
        [1.2, 0.9],
        &[([0.6, 0.6], true), ([0.1, 0.1], false)],
    );
    let comparison = compare_fronts(&[&a, &b]).unwrap();
    assert_eq!(comparison.reference_point, vec![1.2, 1.0]);
    let close = |x: Option<f64>, want: f64| (x.unwrap() - want).abs() < 1e-12;
    let (ehvi, weights) = (&comparison.runs[0], &comparison.runs[1]);
    // 0.7 × 0.5, then the union with 1.0 × 0.2 less their overlap 0.7 × 0.2.
    assert!(
        close(ehvi.at(1), 0.35) && close(ehvi.at(2), 0.41),
        "{ehvi:?}"
    );
    // The infeasible second point adds nothing.
    assert!(
        close(weights.at(1), 0.24) && close(weights.at(2), 0.24),
        "{weights:?}"
    );
    assert_eq!(weights.proposals, "fixed weights (0.5, 0.5)");
    assert!(ehvi.proposals.starts_with("EHVI"), "{}", ehvi.proposals);
    // Past its end a run keeps its last value.
    assert!(close(ehvi.at(9), 0.41));
}

#[test]
fn runs_of_other_objectives_or_a_single_run_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("closest"), dir.path().join("within"));
    write(
        &a,
        SafetyDefinition::Closest,
        None,
        [1.0, 1.0],
        &[([0.5, 0.5], true)],
    );
    write(
        &b,
        SafetyDefinition::Within { d_safe: 0.05 },
        None,
        [1.0, 1.0],
        &[([0.5, 0.5], true)],
    );
    let e = compare_fronts(&[&a, &b]).unwrap_err().to_string();
    assert!(e.contains("do not compare") && e.contains("within"), "{e}");
    let e = compare_fronts(&[&a]).unwrap_err().to_string();
    assert!(e.contains("at least two"), "{e}");
    let e = compare_fronts(&[&a, &dir.path().join("missing")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("front.json"), "{e}");
}
