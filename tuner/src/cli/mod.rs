//! Command-line parsing and dispatch. Each subcommand group has its own
//! module with its arguments, its runner and its errors.

mod bo_bench;
mod error;
mod esdf;
mod evaluate;
mod front;
#[cfg(test)]
mod help_defaults;
mod live;
mod live_report;
mod metrics_data;
mod movements;
mod report;
mod sensitivity;
mod study;
mod tune;
mod validate;
mod worker;

use std::ffi::OsString;
use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};

pub use error::CliError;

/// Offline tools for the MPC shared controller.
#[derive(Debug, Parser)]
#[command(name = "tuner", version, about)]
pub struct Cli {
    /// Only warnings and errors on stderr, and no progress bar.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// More detail on stderr: `-v` debug, `-vv` trace (`RUST_LOG` overrides
    /// both this and `--quiet`).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// What to do; without one, the help is printed.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommand groups.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Build and inspect signed distance tables (ESDF).
    #[command(subcommand)]
    Esdf(esdf::EsdfCommand),
    /// Benchmark the Bayesian optimizer against random search (Branin, Hartmann6).
    BoBench(bo_bench::BoBenchArgs),
    /// Tune ξ with Bayesian optimization over shared-memory rollouts (Algorithm 1).
    Tune(tune::TuneArgs),
    /// Make one point of a multi-objective run's front its result, by number or by a rule.
    Pick(front::PickArgs),
    /// Compare multi-objective runs by the hypervolume of their evaluations below one reference point.
    FrontCompare(front::FrontCompareArgs),
    /// Run one ξ on a movement set and print its metrics and J.
    Evaluate(evaluate::EvaluateArgs),
    /// Write movement sets: a generated one, or recorded joystick traces.
    #[command(subcommand)]
    Movements(movements::MovementsCommand),
    /// Compare a tuned ξ with the base ξ on held-out movements (Table III) and write a report.
    Validate(validate::ValidateArgs),
    /// Render a validation results folder's report again, without rerunning.
    Report(report::ReportArgs),
    /// The user-study report of a `tuner live` study folder: Table IV, task and safety counts, Fig. 7.
    LiveReport(live_report::LiveReportArgs),
    /// The data behind the metric thresholds, from rollout logs (docs/METRICS.md).
    MetricsData(metrics_data::MetricsDataArgs),
    /// Elementary effects of ξ's parameters on J and the metrics: which parameters to tune.
    Sensitivity(sensitivity::SensitivityArgs),
    /// k seeds of tune + validate on held-out paper-style and human-like sets: does tuning help?
    Study(study::StudyArgs),
    /// Drive the robot live in the browser (gamepad, keyboard, mouse), and run the user study.
    Live(live::LiveArgs),
    /// Join a NATS JetStream cluster and play the rollouts that `--cluster` commands send.
    Worker(worker::WorkerArgs),
}

/// Parses `args` (program name first), runs the subcommand and maps the
/// outcome to an exit code: errors go to stderr and exit with failure.
pub fn run(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        // Usage errors, --help and --version: clap prints and picks the code.
        Err(e) => e.exit(),
    };
    crate::logging::init(u8::from(cli.quiet), cli.verbose);
    match execute(cli, &mut std::io::stdout().lock()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs a parsed command, writing its report to `out`.
pub fn execute(cli: Cli, out: &mut dyn std::io::Write) -> Result<(), CliError> {
    match cli.command {
        None => {
            // Failing to print the help is not worth an error of its own.
            let _ = write!(out, "{}", Cli::command().render_help());
            Ok(())
        }
        Some(Command::Esdf(command)) => Ok(esdf::run(command, out)?),
        Some(Command::BoBench(args)) => Ok(bo_bench::run(args, out)?),
        Some(Command::Tune(args)) => tune::run(args, cli.quiet, out),
        Some(Command::Pick(args)) => Ok(front::pick(args, out)?),
        Some(Command::FrontCompare(args)) => Ok(front::front_compare(args, out)?),
        Some(Command::Evaluate(args)) => Ok(evaluate::run(args, out)?),
        Some(Command::Movements(command)) => Ok(movements::run(command, out)?),
        Some(Command::Validate(args)) => Ok(validate::run(args, out)?),
        Some(Command::Report(args)) => Ok(report::run(args, out)?),
        Some(Command::LiveReport(args)) => live_report::run(args, out),
        Some(Command::Sensitivity(args)) => Ok(sensitivity::run(args, out)?),
        Some(Command::Study(args)) => study::run(args, out, &run_inner),
        Some(Command::MetricsData(args)) => Ok(metrics_data::run(args, out)?),
        Some(Command::Live(args)) => Ok(live::run(args, out)?),
        Some(Command::Worker(args)) => worker::run(args),
    }
}

/// Runs one subcommand of this program in-process, its report discarded:
/// how `tuner study` runs its inner commands.
fn run_inner(words: Vec<String>) -> Result<(), CliError> {
    let mut argv: Vec<OsString> = vec!["tuner".into()];
    argv.extend(words.into_iter().map(OsString::from));
    let cli = Cli::try_parse_from(argv).map_err(|e| {
        autotune::validation::ValidationError::Input(format!(
            "study: an inner command is malformed: {e}"
        ))
    })?;
    execute(cli, &mut std::io::sink())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn no_subcommand_prints_the_help() {
        let cli = Cli::try_parse_from(["tuner"]).unwrap();
        let mut out = Vec::new();
        execute(cli, &mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("Usage: tuner"), "{text}");
        assert!(text.contains("esdf"), "{text}");
    }
}
