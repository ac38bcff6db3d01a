//! The multi-objective optimizer: the shared initial design, integers and
//! known constraints, black-box constraints and failures, bad values,
//! determinism and resume, and hypervolume against random search.

use bayesopt::mo_bench_functions::{
    MoProblem, dtlz2_problem, run_multi, run_random_multi, zdt1_problem, zdt2_problem,
};
use bayesopt::{
    BoError, Evaluation, MultiAcquisition, MultiEvaluation, MultiHistory, MultiOptimizer,
    MultiSettings, Optimizer, ProposalSource, Settings, Space,
};

/// A cheap setting for tests: fewer candidates and restarts.
fn quick() -> Settings {
    Settings {
        candidates: 500,
        hyper_random_starts: 1,
        hyper_iterations: 30,
        ..Settings::default()
    }
}

fn two(reference: [f64; 2]) -> MultiSettings {
    MultiSettings {
        objectives: 2,
        reference_point: Some(reference.to_vec()),
        ..MultiSettings::default()
    }
}

fn mpc_like_space() -> Space {
    Space::builder()
        .integer("Np", 5, 40)
        .integer("Nc", 1, 20)
        .log_real("Qx", 0.01, 100.0)
        .at_least("Np", "Nc")
        .build()
        .unwrap()
}

/// Tracking error against compute time over the MPC-like space: longer
/// horizons track better and cost more.
fn mpc_like_objectives(v: &[f64]) -> Vec<f64> {
    let (np, nc, qx) = (v[0], v[1], v[2]);
    vec![
        10.0 / np + 5.0 / nc + (qx.ln() - 1.0).powi(2),
        0.02 * np * nc + 0.1 * qx.ln().abs(),
    ]
}

#[test]
fn the_initial_design_is_the_single_objective_one() {
    let space = mpc_like_space();
    let mut single = Optimizer::new(space.clone(), quick(), 9).unwrap();
    let mut multi = MultiOptimizer::new(space, quick(), MultiSettings::default(), 9).unwrap();
    let initial = quick().initial_points_for(3);
    for _ in 0..initial {
        let a = single.ask().unwrap();
        let b = multi.ask().unwrap();
        assert_eq!(a.values, b.values);
        assert_eq!(b.proposal.source, ProposalSource::InitialDesign);
        let v = a.to_f64();
        single
            .tell(a, Evaluation::unconstrained(mpc_like_objectives(&v)[0]))
            .unwrap();
        multi
            .tell(b, MultiEvaluation::unconstrained(mpc_like_objectives(&v)))
            .unwrap();
    }
    let next = multi.ask().unwrap();
    assert_eq!(next.proposal.source, ProposalSource::Acquisition);
    let models = next.proposal.models.unwrap();
    assert_eq!(models.objectives.len(), 2, "one GP per objective");
    assert!(models.objective.is_none());
}

#[test]
fn known_constraints_and_integers_hold_for_both_acquisitions() {
    for acquisition in [MultiAcquisition::Ehvi, MultiAcquisition::ParEgo] {
        let multi = MultiSettings {
            acquisition,
            ..MultiSettings::default()
        };
        let mut optimizer = MultiOptimizer::new(mpc_like_space(), quick(), multi, 4).unwrap();
        for _ in 0..18 {
            let c = optimizer.ask().unwrap();
            let np = c.integer(0).expect("Np is an integer");
            let nc = c.integer(1).expect("Nc is an integer");
            assert!(np >= nc, "{acquisition:?} proposed Np = {np} < Nc = {nc}");
            let v = c.to_f64();
            assert!((0.01..=100.0).contains(&v[2]));
            optimizer
                .tell(c, MultiEvaluation::unconstrained(mpc_like_objectives(&v)))
                .unwrap();
        }
        let last = optimizer.records().last().unwrap();
        assert_eq!(last.candidate.proposal.source, ProposalSource::Acquisition);
        // The inferred reference point lies beyond the front's worst values.
        let reference = optimizer.reference_point().unwrap();
        for r in optimizer.pareto_front() {
            let o = r.evaluation.objectives.as_ref().unwrap();
            assert!(o.iter().zip(&reference).all(|(v, r)| v < r));
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_run_and_a_resume_continues_it() {
    let run = |seed: u64, n: usize| {
        let mut o =
            MultiOptimizer::new(mpc_like_space(), quick(), MultiSettings::default(), seed).unwrap();
        for _ in 0..n {
            let c = o.ask().unwrap();
            let v = c.to_f64();
            o.tell(c, MultiEvaluation::unconstrained(mpc_like_objectives(&v)))
                .unwrap();
        }
        o
    };
    let a = run(3, 12);
    let b = run(3, 12);
    assert_eq!(a.history(), b.history());
    assert_ne!(a.history().records, run(4, 12).history().records);
    // ask is idempotent until tell.
    let mut a = a;
    let first = a.ask().unwrap();
    assert_eq!(a.ask().unwrap(), first);
    // Save, reload, continue: the same proposal.
    let json = serde_json::to_string(&a.history()).unwrap();
    let history: MultiHistory = serde_json::from_str(&json).unwrap();
    let mut resumed = MultiOptimizer::from_history(history).unwrap();
    assert_eq!(resumed.ask().unwrap(), first);
}

#[test]
fn bad_evaluations_and_settings_are_named_and_not_recorded() {
    let mut o =
        MultiOptimizer::new(mpc_like_space(), quick(), MultiSettings::default(), 1).unwrap();
    let c = o.ask().unwrap();
    let err = o
        .tell(c.clone(), MultiEvaluation::unconstrained(vec![1.0]))
        .unwrap_err();
    assert_eq!(
        err,
        BoError::ObjectiveCount {
            expected: 2,
            found: 1
        }
    );
    let err = o
        .tell(
            c.clone(),
            MultiEvaluation::unconstrained(vec![1.0, f64::NAN]),
        )
        .unwrap_err();
    assert!(err.to_string().contains("objective 1 value NaN"), "{err}");
    let err = o
        .tell(c.clone(), MultiEvaluation::new(vec![1.0, 2.0], vec![0.5]))
        .unwrap_err();
    assert!(matches!(
        err,
        BoError::ConstraintCount {
            expected: 0,
            found: 1
        }
    ));
    assert!(o.records().is_empty());
    o.tell(c, MultiEvaluation::unconstrained(vec![1.0, 2.0]))
        .unwrap();
    assert_eq!(o.records().len(), 1);
    let bad = |multi: MultiSettings| {
        MultiOptimizer::new(mpc_like_space(), quick(), multi, 1)
            .unwrap_err()
            .to_string()
    };
    let one = bad(MultiSettings {
        objectives: 1,
        ..MultiSettings::default()
    });
    assert!(
        one.contains("objectives") && one.contains("outside 2..=6"),
        "{one}"
    );
    let short = bad(MultiSettings {
        reference_point: Some(vec![1.0]),
        ..MultiSettings::default()
    });
    assert!(
        short.contains("reference_point: 1 coordinates for 2 objectives"),
        "{short}"
    );
    let inf = bad(MultiSettings {
        reference_point: Some(vec![1.0, f64::INFINITY]),
        ..MultiSettings::default()
    });
    assert!(inf.contains("coordinate 1 is inf"), "{inf}");
    let rho = bad(MultiSettings {
        parego_rho: -1.0,
        ..MultiSettings::default()
    });
    assert!(rho.contains("parego_rho"), "{rho}");
}

/// Two objectives on the unit square, `x` and `1 - x + y^2` (front at
/// `y = 0`), with the black-box constraint `x + y >= 0.6` (so the
/// constrained front bends up to `y = 0.6 - x`) and failures for
/// `x > 0.9` (no objectives, only the constraint value).
fn constrained_run(acquisition: MultiAcquisition, seed: u64, budget: usize) -> MultiOptimizer {
    let space = Space::builder()
        .real("x", 0.0, 1.0)
        .real("y", 0.0, 1.0)
        .build()
        .unwrap();
    let settings = Settings {
        black_box_constraints: 1,
        ..quick()
    };
    let multi = MultiSettings {
        acquisition,
        ..two([1.2, 1.5])
    };
    let mut o = MultiOptimizer::new(space, settings, multi, seed).unwrap();
    for _ in 0..budget {
        let c = o.ask().unwrap();
        let v = c.to_f64();
        let constraint = 0.6 - v[0] - v[1];
        let evaluation = if v[0] > 0.9 {
            MultiEvaluation::failed(vec![constraint])
        } else {
            MultiEvaluation::new(vec![v[0], 1.0 - v[0] + v[1] * v[1]], vec![constraint])
        };
        o.tell(c, evaluation).unwrap();
    }
    o
}

#[test]
fn black_box_constraints_and_failures_steer_the_search() {
    for acquisition in [MultiAcquisition::Ehvi, MultiAcquisition::ParEgo] {
        let o = constrained_run(acquisition, 5, 30);
        let design = quick().initial_points_for(2);
        let later = &o.records()[design..];
        let feasible = later.iter().filter(|r| r.evaluation.is_feasible()).count();
        let failed = later
            .iter()
            .filter(|r| r.evaluation.objectives.is_none())
            .count();
        assert!(
            feasible * 10 >= later.len() * 7,
            "{acquisition:?}: {feasible} of {} proposals feasible",
            later.len()
        );
        // The front ends at the failure boundary x = 0.9, which the
        // proposals probe from both sides; they do not keep failing.
        assert!(
            failed * 3 <= later.len(),
            "{acquisition:?}: {failed} of {} proposals failed",
            later.len()
        );
        // The front holds feasible points only, near the constrained front.
        let front = o.pareto_front();
        assert!(
            front.len() >= 4,
            "{acquisition:?}: front of {}",
            front.len()
        );
        for r in &front {
            assert!(r.evaluation.is_feasible());
            let v = r.candidate.to_f64();
            let ideal_y = (0.6 - v[0]).max(0.0);
            assert!(
                v[1] - ideal_y < 0.15,
                "{acquisition:?}: {v:?} is far from the front"
            );
        }
        let models = o
            .records()
            .last()
            .unwrap()
            .candidate
            .proposal
            .models
            .clone();
        let models = models.expect("an acquisition proposal");
        assert_eq!(models.constraints.len(), 1);
        if o.records()
            .iter()
            .any(|r| r.evaluation.objectives.is_none())
        {
            assert!(
                models.success.is_some(),
                "the success model joins the constraints"
            );
        }
    }
}

/// Final hypervolumes of EHVI and random search on `problem` over
/// `seeds`.
fn versus_random(problem: &MoProblem, seeds: u64, budget: usize) -> Vec<(f64, f64)> {
    let multi = MultiSettings {
        reference_point: Some(problem.reference.clone()),
        ..MultiSettings::default()
    };
    (0..seeds)
        .map(|seed| {
            let bo = run_multi(problem, &quick(), &multi, seed, budget).unwrap();
            let random = run_random_multi(problem, seed, budget);
            (bo.final_hypervolume(), random.final_hypervolume())
        })
        .collect()
}

/// `log10` of the gap to the true front's hypervolume.
fn gap(problem: &MoProblem, hv: f64) -> f64 {
    (problem.max_hypervolume - hv).max(1e-12).log10()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[test]
fn ehvi_beats_random_search_on_zdt_over_seeds() {
    for problem in [zdt1_problem(4), zdt2_problem(4)] {
        let runs = versus_random(&problem, 5, 30);
        for (seed, (bo, random)) in runs.iter().enumerate() {
            assert!(
                bo > random,
                "{} seed {seed}: EHVI {bo} vs random {random}",
                problem.name
            );
        }
        let bo_gap = median(runs.iter().map(|r| gap(&problem, r.0)).collect());
        let random_gap = median(runs.iter().map(|r| gap(&problem, r.1)).collect());
        assert!(
            bo_gap < random_gap - 1.0,
            "{}: median log10 gap {bo_gap} (EHVI) vs {random_gap} (random)",
            problem.name
        );
    }
}

#[test]
fn ehvi_beats_random_search_on_three_objective_dtlz2() {
    let problem = dtlz2_problem(4);
    let runs = versus_random(&problem, 4, 30);
    for (seed, (bo, random)) in runs.iter().enumerate() {
        assert!(bo > random, "seed {seed}: EHVI {bo} vs random {random}");
    }
    let bo = median(runs.iter().map(|r| r.0).collect());
    let random = median(runs.iter().map(|r| r.1).collect());
    assert!(bo > random + 0.05, "median EHVI {bo} vs random {random}");
}

#[test]
fn fixed_weights_pull_the_search_to_their_end_of_the_front() {
    // Weighting one objective alone, the acquisition proposals find a
    // lower value of that objective than the other weighting does.
    let best_after = |weights: [f64; 2]| {
        let multi = MultiSettings {
            acquisition: MultiAcquisition::ParEgo,
            fixed_weights: Some(weights.to_vec()),
            ..MultiSettings::default()
        };
        let mut o = MultiOptimizer::new(mpc_like_space(), quick(), multi, 5).unwrap();
        let mut best = [f64::INFINITY; 2];
        for _ in 0..20 {
            let c = o.ask().unwrap();
            let from_acquisition = c.proposal.source == ProposalSource::Acquisition;
            let v = c.to_f64();
            let values = mpc_like_objectives(&v);
            if from_acquisition {
                for (b, x) in best.iter_mut().zip(&values) {
                    *b = b.min(*x);
                }
            }
            o.tell(c, MultiEvaluation::unconstrained(values)).unwrap();
        }
        best
    };
    let tracking = best_after([1.0, 0.0]);
    let time = best_after([0.0, 1.0]);
    assert!(
        tracking[0] < time[0] && time[1] < tracking[1],
        "weights (1, 0) found {tracking:?}, weights (0, 1) {time:?}"
    );
}

#[test]
fn fixed_weights_are_checked() {
    let space = mpc_like_space();
    for (acquisition, weights, wanted) in [
        (
            MultiAcquisition::Ehvi,
            vec![0.5, 0.5],
            "set acquisition to ParEgo",
        ),
        (
            MultiAcquisition::ParEgo,
            vec![1.0],
            "1 weights for 2 objectives",
        ),
        (
            MultiAcquisition::ParEgo,
            vec![1.0, -0.1],
            "weight 1 is -0.1",
        ),
        (MultiAcquisition::ParEgo, vec![0.0, 0.0], "sum to 0"),
        (
            MultiAcquisition::ParEgo,
            vec![f64::NAN, 1.0],
            "weight 0 is NaN",
        ),
    ] {
        let multi = MultiSettings {
            acquisition,
            fixed_weights: Some(weights.clone()),
            ..MultiSettings::default()
        };
        let error = MultiOptimizer::new(space.clone(), quick(), multi, 1)
            .err()
            .unwrap_or_else(|| panic!("{acquisition:?} {weights:?} was accepted"));
        assert!(
            matches!(&error, BoError::InvalidSetting { name: "fixed_weights", reason } if reason.contains(wanted)),
            "{error}"
        );
    }
}
