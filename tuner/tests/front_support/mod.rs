//! A multi-objective run's front written as `tune --objectives` writes it,
//! for the tests of `tuner live --front`.

use std::path::Path;

use autotune::front::{FRONT_VERSION, Front, FrontPoint, save_front};
use autotune::tuning::{ObjectiveSet, SafetyDefinition};
use autotune::xi::Xi;

/// The three ξ of the written front, in point order.
pub fn front_xis() -> [Xi; 3] {
    let mut third = Xi::baseline();
    third.np = 30.0;
    third.c2 = 10.0;
    [Xi::baseline(), Xi::paper_tuned(), third]
}

/// A run folder holding a front of three points (input for `--front`, as
/// `tune --objectives` writes it).
pub fn write_front(run: &Path) {
    let objectives = ObjectiveSet::parse("performance,safety", SafetyDefinition::Closest).unwrap();
    let points = front_xis()
        .into_iter()
        .enumerate()
        .map(|(k, xi)| FrontPoint {
            point: k,
            index: k,
            xi,
            values: vec![1.0 - 0.05 * k as f64, -0.2 + 0.05 * k as f64],
            shown: vec![1.0 - 0.05 * k as f64, 0.2 - 0.05 * k as f64],
            training_j: Some(1.0 - 0.05 * k as f64),
            validation: Vec::new(),
        })
        .collect();
    let front = Front {
        version: FRONT_VERSION,
        objectives,
        acquisition: Default::default(),
        fixed_weights: None,
        labels: vec!["performance J".into(), "closest approach (m)".into()],
        evaluations: 3,
        feasible_evaluations: 3,
        reference_point: None,
        hypervolume: 0.0,
        hypervolume_trace: Vec::new(),
        mean_proposal_s: None,
        points,
        evaluated: Vec::new(),
        markers: Vec::new(),
        held_out: Vec::new(),
    };
    save_front(run, &front).unwrap();
}
