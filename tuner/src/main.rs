//! The `tuner` command-line program: ESDF tooling now; tuning, evaluation
//! and validation subcommands join the tree in [`cli`] later.

mod cli;

fn main() -> std::process::ExitCode {
    cli::run(std::env::args_os())
}
