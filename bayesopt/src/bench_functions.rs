//! Standard test functions for the optimizer and a small harness that runs
//! it, or random search with the same budget, on them. Used by
//! `tuner bo-bench` and the tests.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{BoError, Evaluation, Optimizer, Settings, Space};

/// Global minimum of Branin.
pub const BRANIN_MINIMUM: f64 = 0.397_887_357_729_738;
/// Global minimum of Hartmann6.
pub const HARTMANN6_MINIMUM: f64 = -3.322_368_011_391_339;

/// Branin–Hoo on `[-5, 10] x [0, 15]`; three global minima of 0.397887.
/// NaN unless `x` has two entries.
pub fn branin(x: &[f64]) -> f64 {
    use std::f64::consts::PI;
    let &[x1, x2] = x else {
        return f64::NAN;
    };
    let b = 5.1 / (4.0 * PI * PI);
    let c = 5.0 / PI;
    let t = 1.0 / (8.0 * PI);
    (x2 - b * x1 * x1 + c * x1 - 6.0).powi(2) + 10.0 * (1.0 - t) * x1.cos() + 10.0
}

/// Hartmann6 on `[0, 1]^6`; global minimum −3.32237. NaN unless `x` has
/// six entries.
pub fn hartmann6(x: &[f64]) -> f64 {
    const ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];
    const A: [[f64; 6]; 4] = [
        [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
        [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
        [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
        [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
    ];
    const P: [[f64; 6]; 4] = [
        [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
        [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
        [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
        [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
    ];
    let Ok(x) = <&[f64; 6]>::try_from(x) else {
        return f64::NAN;
    };
    -(0..4)
        .map(|i| {
            let inner: f64 = (0..6).map(|j| A[i][j] * (x[j] - P[i][j]).powi(2)).sum();
            ALPHA[i] * (-inner).exp()
        })
        .sum::<f64>()
}

/// A named test problem.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Display name.
    pub name: &'static str,
    /// Search space.
    pub space: Space,
    /// The function.
    pub function: fn(&[f64]) -> f64,
    /// Known global minimum.
    pub minimum: f64,
}

/// The Branin problem.
pub fn branin_problem() -> Problem {
    Problem {
        name: "branin",
        space: Space::builder()
            .real("x1", -5.0, 10.0)
            .real("x2", 0.0, 15.0)
            .build()
            .unwrap_or_else(|e| unreachable!("constant space is valid: {e}")),
        function: branin,
        minimum: BRANIN_MINIMUM,
    }
}

/// The Hartmann6 problem.
pub fn hartmann6_problem() -> Problem {
    let mut builder = Space::builder();
    for name in ["x1", "x2", "x3", "x4", "x5", "x6"] {
        builder = builder.real(name, 0.0, 1.0);
    }
    Problem {
        name: "hartmann6",
        space: builder
            .build()
            .unwrap_or_else(|e| unreachable!("constant space is valid: {e}")),
        function: hartmann6,
        minimum: HARTMANN6_MINIMUM,
    }
}

/// The outcome of one optimization run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunTrace {
    /// Best value found after each evaluation.
    pub best_so_far: Vec<f64>,
    /// Wall time of each proposal (`ask`), seconds.
    pub ask_seconds: Vec<f64>,
}

impl RunTrace {
    /// The best value at the end of the run.
    pub fn best(&self) -> f64 {
        self.best_so_far.last().copied().unwrap_or(f64::INFINITY)
    }

    /// Number of evaluations until the best value first reached `target`.
    pub fn evaluations_to(&self, target: f64) -> Option<usize> {
        self.best_so_far
            .iter()
            .position(|b| *b <= target)
            .map(|i| i + 1)
    }
}

fn push_best(trace: &mut Vec<f64>, value: f64) {
    let best = trace.last().map_or(value, |b| b.min(value));
    trace.push(best);
}

/// Runs the optimizer for `budget` evaluations.
pub fn run_bo(
    problem: &Problem,
    settings: &Settings,
    seed: u64,
    budget: usize,
) -> Result<RunTrace, BoError> {
    let mut optimizer = Optimizer::new(problem.space.clone(), settings.clone(), seed)?;
    let mut trace = RunTrace {
        best_so_far: Vec::with_capacity(budget),
        ask_seconds: Vec::with_capacity(budget),
    };
    for _ in 0..budget {
        let start = Instant::now();
        let candidate = optimizer.ask()?;
        trace.ask_seconds.push(start.elapsed().as_secs_f64());
        let value = (problem.function)(&candidate.to_f64());
        optimizer.tell(candidate, Evaluation::unconstrained(value))?;
        push_best(&mut trace.best_so_far, value);
    }
    Ok(trace)
}

/// Uniform random search with the same budget.
pub fn run_random(problem: &Problem, seed: u64, budget: usize) -> RunTrace {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = problem.space.dim();
    let mut trace = RunTrace {
        best_so_far: Vec::with_capacity(budget),
        ask_seconds: Vec::new(),
    };
    for _ in 0..budget {
        let u: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
        let value = (problem.function)(&problem.space.from_unit(&u));
        push_best(&mut trace.best_so_far, value);
    }
    trace
}

/// Median and quartiles.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quartiles {
    /// 25th percentile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// 75th percentile.
    pub q3: f64,
}

/// Linear-interpolation quantiles of `values` (which must be non-empty).
pub fn quartiles(values: &[f64]) -> Quartiles {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let pos = p * (v.len().saturating_sub(1)) as f64;
        let lo = pos.floor() as usize;
        let hi = pos.ceil() as usize;
        let (a, b) = (
            v.get(lo).copied().unwrap_or(f64::NAN),
            v.get(hi).copied().unwrap_or(f64::NAN),
        );
        a + (b - a) * (pos - lo as f64)
    };
    Quartiles {
        q1: q(0.25),
        median: q(0.5),
        q3: q(0.75),
    }
}

/// One seed's results.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    /// The seed (used by both methods).
    pub seed: u64,
    /// Best value found by the optimizer.
    pub bo_best: f64,
    /// Best value found by random search.
    pub random_best: f64,
    /// Optimizer evaluations until the target was first met.
    pub bo_evaluations_to_target: Option<usize>,
    /// Random-search evaluations until the target was first met.
    pub random_evaluations_to_target: Option<usize>,
    /// Mean wall time of one optimizer proposal, milliseconds.
    pub bo_mean_ask_ms: f64,
    /// Slowest proposal, milliseconds.
    pub bo_max_ask_ms: f64,
}

/// One problem's results.
#[derive(Debug, Clone, Serialize)]
pub struct ProblemReport {
    /// Problem name.
    pub problem: &'static str,
    /// Known minimum.
    pub minimum: f64,
    /// Evaluations per run.
    pub budget: usize,
    /// The target value.
    pub target: f64,
    /// How the target is defined.
    pub target_rule: String,
    /// Per-seed results.
    pub seeds: Vec<SeedResult>,
    /// Quartiles of the optimizer's best values.
    pub bo: Quartiles,
    /// Quartiles of random search's best values.
    pub random: Quartiles,
    /// Whether the optimizer's median meets the target.
    pub target_met: bool,
    /// Seeds whose optimizer run met the target, and the same for random
    /// search.
    pub seeds_meeting_target: (usize, usize),
    /// Mean proposal time over all runs, milliseconds.
    pub bo_mean_ask_ms: f64,
}

/// The per-seed results of both methods on `problem`, their quartiles and
/// whether each meets `target` (`rule` says how the target was chosen).
pub fn summarize(
    problem: &Problem,
    budget: usize,
    target: f64,
    rule: String,
    runs: Vec<(u64, RunTrace, RunTrace)>,
) -> ProblemReport {
    let ms =
        |t: &RunTrace| 1e3 * t.ask_seconds.iter().sum::<f64>() / t.ask_seconds.len().max(1) as f64;
    let seeds: Vec<SeedResult> = runs
        .iter()
        .map(|(seed, bo, random)| SeedResult {
            seed: *seed,
            bo_best: bo.best(),
            random_best: random.best(),
            bo_evaluations_to_target: bo.evaluations_to(target),
            random_evaluations_to_target: random.evaluations_to(target),
            bo_mean_ask_ms: ms(bo),
            bo_max_ask_ms: 1e3 * bo.ask_seconds.iter().copied().fold(0.0, f64::max),
        })
        .collect();
    let bo = quartiles(&seeds.iter().map(|s| s.bo_best).collect::<Vec<_>>());
    let random = quartiles(&seeds.iter().map(|s| s.random_best).collect::<Vec<_>>());
    let bo_mean_ask_ms =
        seeds.iter().map(|s| s.bo_mean_ask_ms).sum::<f64>() / seeds.len().max(1) as f64;
    ProblemReport {
        problem: problem.name,
        minimum: problem.minimum,
        budget,
        target,
        target_rule: rule,
        target_met: bo.median <= target,
        seeds_meeting_target: (
            seeds.iter().filter(|s| s.bo_best <= target).count(),
            seeds.iter().filter(|s| s.random_best <= target).count(),
        ),
        seeds,
        bo,
        random,
        bo_mean_ask_ms,
    }
}

/// Runs the optimizer and random search with the same `budget` on
/// `problem` for every seed, and summarizes them ([`summarize`]).
pub fn compare_with_random(
    problem: &Problem,
    settings: &Settings,
    seeds: std::ops::Range<u64>,
    budget: usize,
    target: f64,
    rule: String,
) -> Result<ProblemReport, BoError> {
    compare_with_random_observed(problem, settings, seeds, budget, target, rule, &mut |_| {})
}

/// [`compare_with_random`], telling `seed_done` each seed as it finishes
/// (a long comparison's progress; this crate does no logging of its own).
pub fn compare_with_random_observed(
    problem: &Problem,
    settings: &Settings,
    seeds: std::ops::Range<u64>,
    budget: usize,
    target: f64,
    rule: String,
    seed_done: &mut dyn FnMut(u64),
) -> Result<ProblemReport, BoError> {
    let mut runs = Vec::new();
    for seed in seeds {
        let bo = run_bo(problem, settings, seed, budget)?;
        let random = run_random(problem, seed, budget);
        runs.push((seed, bo, random));
        seed_done(seed);
    }
    Ok(summarize(problem, budget, target, rule, runs))
}
