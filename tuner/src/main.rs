//! The `tuner` command-line program: ESDF tooling, tuning, evaluation,
//! validation and reports; the subcommands are in [`cli`].

mod cli;

fn main() -> std::process::ExitCode {
    cli::run(std::env::args_os())
}
