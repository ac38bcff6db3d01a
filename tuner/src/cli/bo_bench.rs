//! `tuner bo-bench`: the Bayesian optimizer against random search with the
//! same budget on Branin and Hartmann6, over several seeds.

use std::io::Write;

use bayesopt::bench_functions::{
    Problem, ProblemReport, branin_problem, compare_with_random_observed, hartmann6_problem,
};
use bayesopt::{BoError, Settings};
use clap::{Args, ValueEnum};

/// Which problems to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProblemChoice {
    /// Branin and Hartmann6.
    All,
    /// Branin only.
    Branin,
    /// Hartmann6 only.
    Hartmann6,
}

/// Arguments of `tuner bo-bench`.
#[derive(Debug, Args)]
pub struct BoBenchArgs {
    /// Number of seeds per problem.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// The first seed; seeds are consecutive.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// Problems to run.
    #[arg(long, value_enum, default_value_t = ProblemChoice::All)]
    pub problem: ProblemChoice,
    /// Evaluations per Branin run (target: within 1 % of the optimum).
    #[arg(long, default_value_t = 30)]
    pub branin_budget: usize,
    /// Evaluations per Hartmann6 run (target: at most -3.2).
    #[arg(long, default_value_t = 60)]
    pub hartmann6_budget: usize,
    /// Initial design size, instead of the default `2d + 1` (at least 5).
    #[arg(long, value_name = "N")]
    pub initial_points: Option<usize>,
    /// Acquisition candidates per proposal, instead of the default.
    #[arg(long, value_name = "N")]
    pub candidates: Option<usize>,
    /// Print a JSON report instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Why the benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum BoBenchError {
    /// An argument is out of range.
    #[error("bo-bench: {0}")]
    Argument(String),
    /// The optimizer refused a setting or an evaluation.
    #[error("bo-bench: {0}")]
    Optimizer(#[from] BoError),
    /// Writing the report failed.
    #[error("bo-bench: writing the report: {0}")]
    Write(#[from] std::io::Error),
}

fn run_problem(
    problem: &Problem,
    budget: usize,
    target: f64,
    rule: String,
    args: &BoBenchArgs,
) -> Result<ProblemReport, BoBenchError> {
    let mut settings = Settings {
        initial_points: args.initial_points,
        ..Settings::default()
    };
    if let Some(candidates) = args.candidates {
        settings.candidates = candidates;
    }
    let seeds = args.first_seed..args.first_seed.saturating_add(args.seeds);
    let last = seeds.end.saturating_sub(1);
    Ok(compare_with_random_observed(
        problem,
        &settings,
        seeds,
        budget,
        target,
        rule,
        &mut |seed| tracing::info!("bo-bench: {}: seed {seed} done (last {last})", problem.name),
    )?)
}

fn write_table(report: &ProblemReport, out: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        out,
        "{}: {} evaluations per run, minimum {:.6}, target {:.6} ({})",
        report.problem, report.budget, report.minimum, report.target, report.target_rule
    )?;
    writeln!(
        out,
        "{:>6}  {:>12}  {:>12}  {:>10}  {:>10}  {:>9}  {:>9}",
        "seed", "bo best", "random best", "bo evals", "rnd evals", "ask ms", "max ms"
    )?;
    let evals = |e: Option<usize>| e.map_or_else(|| "-".to_owned(), |n| n.to_string());
    for s in &report.seeds {
        writeln!(
            out,
            "{:>6}  {:>12.6}  {:>12.6}  {:>10}  {:>10}  {:>9.1}  {:>9.1}",
            s.seed,
            s.bo_best,
            s.random_best,
            evals(s.bo_evaluations_to_target),
            evals(s.random_evaluations_to_target),
            s.bo_mean_ask_ms,
            s.bo_max_ask_ms
        )?;
    }
    for (name, q) in [("bo", report.bo), ("random", report.random)] {
        writeln!(
            out,
            "{name:>6}  median {:.6}  quartiles [{:.6}, {:.6}]",
            q.median, q.q1, q.q3
        )?;
    }
    writeln!(
        out,
        "target {}: bo median {:.6} vs {:.6}; seeds meeting it: bo {}/{}, random {}/{}; mean proposal time {:.1} ms\n",
        if report.target_met { "MET" } else { "MISSED" },
        report.bo.median,
        report.target,
        report.seeds_meeting_target.0,
        report.seeds.len(),
        report.seeds_meeting_target.1,
        report.seeds.len(),
        report.bo_mean_ask_ms
    )
}

/// Runs the benchmark and writes the report to `out`.
pub fn run(args: BoBenchArgs, out: &mut dyn Write) -> Result<(), BoBenchError> {
    // Caps keep a typo from starting a run that never ends.
    const MAX_SEEDS: u64 = 1000;
    const MAX_BUDGET: usize = 5000;
    if !(1..=MAX_SEEDS).contains(&args.seeds) {
        return Err(BoBenchError::Argument(format!(
            "--seeds must be at least 1 and at most {MAX_SEEDS}, got {}",
            args.seeds
        )));
    }
    for (flag, budget) in [
        ("--branin-budget", args.branin_budget),
        ("--hartmann6-budget", args.hartmann6_budget),
    ] {
        if !(1..=MAX_BUDGET).contains(&budget) {
            return Err(BoBenchError::Argument(format!(
                "{flag} must be at least 1 and at most {MAX_BUDGET}, got {budget}"
            )));
        }
    }
    let mut reports = Vec::new();
    if matches!(args.problem, ProblemChoice::All | ProblemChoice::Branin) {
        let p = branin_problem();
        let target = p.minimum * 1.01;
        reports.push(run_problem(
            &p,
            args.branin_budget,
            target,
            "within 1 % of the minimum".to_owned(),
            &args,
        )?);
    }
    if matches!(args.problem, ProblemChoice::All | ProblemChoice::Hartmann6) {
        let p = hartmann6_problem();
        reports.push(run_problem(
            &p,
            args.hartmann6_budget,
            -3.2,
            "at most -3.2".to_owned(),
            &args,
        )?);
    }
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &reports).map_err(std::io::Error::other)?;
        writeln!(out)?;
    } else {
        for report in &reports {
            write_table(report, out)?;
        }
    }
    Ok(())
}
