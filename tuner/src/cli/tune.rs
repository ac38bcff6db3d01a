//! `tuner tune`: the tuning run of the paper's Algorithm 1 (see
//! [`autotune::tuning`]), with a progress bar.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use autotune::tuning::{
    DEFAULT_SEED, EvaluationLine, Progress, SearchBounds, TuneConfig, TuneError, TuneResult,
    TunedParameters, history_path, parse_xi_option,
};
use autotune::xi::Xi;
use bayesopt::Settings;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use super::evaluate::{ScoringArgs, SetupArgs, load_setup};
use autotune::front::FrontConfig;

/// Arguments of `tuner tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// BO iterations after the baseline (default 50; on --resume, the
    /// run's own unless given).
    #[arg(long, value_name = "N")]
    pub budget: Option<usize>,
    /// Seed of the optimizer (default 7; on --resume, the run's own: another
    /// value is refused).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder (default: results/tune-<UTC timestamp>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Continue the run in --out (default: the newest results/tune-*),
    /// without repeating or losing an evaluation.
    #[arg(long)]
    pub resume: bool,
    /// The parameters to tune: comma-separated names of the candidate set
    /// (Np, Nc, Qx, Qy, Qtheta, c1, c2, alpha, c3_offset, rho, lm_floor,
    /// sqp_iters, qp_iters, qp_tol, kkt_tol; docs/SENSITIVITY.md), `all`,
    /// or `paper` (default: the paper's seven, Np..c2; on the default
    /// fixtures the sensitivity analysis also recommends alpha, kkt_tol
    /// and c3_offset, which did as well held-out with less clearance:
    /// docs/SENSITIVITY.md). The others stay at the initial ξ's values.
    #[arg(long, value_name = "NAMES")]
    pub tune: Option<String>,
    /// Search bound of one parameter, `NAME=LOWER:UPPER` (repeatable);
    /// defaults Np=5:40 Nc=1:40 (and Nc ≤ Np) Qx,Qy,Qtheta=0.1:10 c1=1:20
    /// c2=5:50 alpha=0.1:0.9 c3_offset=-0.05:0.2 rho=1e2:1e6
    /// lm_floor=1e-10:1e-4 sqp_iters=3:30 qp_iters=25:500 qp_tol=1e-12:1e-6
    /// kkt_tol=1e-7:1e-2.
    #[arg(long = "bound", value_name = "NAME=LO:HI")]
    pub bounds: Vec<String>,
    /// Initial ξ `Np,Nc,Qx,Qy,Qtheta,c1,c2` or `NAME=VALUE` pairs of any
    /// parameter (default: the paper's baseline 25,13,1,1,1,5,20 with the
    /// controller's defaults for the rest); it sets the objective's scales.
    #[arg(long, value_name = "LIST")]
    pub initial: Option<String>,
    /// Size of the optimizer's initial space-filling design (default 2d+1 = 15).
    #[arg(long, value_name = "N")]
    pub initial_points: Option<usize>,
    /// Weight γ of an evaluation's wall time in the acquisition (EI per
    /// second^γ; 0 ignores the cost; default 1).
    #[arg(long, value_name = "GAMMA")]
    pub cost_exponent: Option<f64>,
    /// Reproducible line for line: t_C and the acquisition's cost come from
    /// the solver's counted work instead of measured time, and the history
    /// holds no wall time, so the same seed and inputs give the same
    /// history file.
    #[arg(long)]
    pub deterministic: bool,
    /// Selection movements per style (paper-style and human-like, seed
    /// --movement-seed + 100): the best training candidates are played
    /// again on them and the final ξ is the best there (0: the training
    /// set's best, as in the paper; default 20).
    #[arg(long, value_name = "N")]
    pub selection_count: Option<usize>,
    /// Training-best candidates played on the selection set (default 8).
    #[arg(long, value_name = "K")]
    pub selection_candidates: Option<usize>,
    /// How rollouts are scored.
    #[command(flatten)]
    pub scoring: ScoringArgs,
    /// Several objectives and their front.
    #[command(flatten)]
    pub multi: super::front::ObjectiveArgs,
    /// Fixtures, movements and nodes.
    #[command(flatten)]
    pub setup: SetupArgs,
}

impl TuneArgs {
    /// Selection movements per style.
    pub fn selection_count(&self) -> usize {
        self.selection_count.unwrap_or(20)
    }
}

/// Offset of the selection set's seed from the training set's.
pub const SELECTION_SEED_OFFSET: u64 = 100;

/// `results/tune-YYYYmmddTHHMMSSZ` (UTC, from the system clock).
fn default_out() -> PathBuf {
    PathBuf::from(format!("results/tune-{}", autotune::utc_stamp()))
}

/// The newest `results/tune-*` folder with a history (`--resume`, and
/// `validate` without `--from`).
pub(super) fn newest_run() -> Result<PathBuf, TuneError> {
    let dir = PathBuf::from("results");
    let mut runs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| TuneError::File {
            path: dir.clone(),
            detail: format!("{e} (no run to resume; pass --out)"),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("tune-"))
                && history_path(p).is_file()
        })
        .collect();
    runs.sort();
    runs.pop().ok_or(TuneError::File {
        path: dir,
        detail: "no results/tune-* folder with a history.jsonl to resume; pass --out".into(),
    })
}

/// On `--resume` the run continues as it was started: an option that would
/// change what it optimizes, or how, is refused rather than ignored.
fn check_resume_options(
    args: &TuneArgs,
    header: &autotune::tuning::HistoryHeader,
    bounds: &SearchBounds,
    tuned: &TunedParameters,
    initial_xi: &Xi,
    robot: &fixtures::RobotSpec,
) -> Result<(), TuneError> {
    let refuse = |option: &'static str, given: String, run: String| {
        Err(TuneError::Setting {
            name: option,
            reason: format!(
                "{given} differs from the run's {run} (its history.jsonl header); --resume continues a run as it was started: drop the option, or start a new run with another --out"
            ),
        })
    };
    if let Some(seed) = args.seed
        && seed != header.seed
    {
        return refuse("--seed", seed.to_string(), header.seed.to_string());
    }
    let run_tuned = TunedParameters::of_space(&header.space)?;
    if args.tune.is_some() && *tuned != run_tuned {
        return refuse(
            "--tune",
            tuned.names(),
            format!("tuned set {}", run_tuned.names()),
        );
    }
    if !args.bounds.is_empty() {
        let space = bounds.space(&run_tuned, &header.initial_xi)?;
        if space != header.space {
            return refuse("--bound", args.bounds.join(" "), "search box".to_owned());
        }
    }
    if args.initial.is_some() && *initial_xi != header.initial_xi {
        return refuse(
            "--initial",
            format!("{initial_xi:?}"),
            format!("initial ξ {:?}", header.initial_xi),
        );
    }
    if let Some(g) = args.cost_exponent
        && g != header.settings.cost_exponent
    {
        return refuse(
            "--cost-exponent",
            g.to_string(),
            header.settings.cost_exponent.to_string(),
        );
    }
    if args.initial_points.is_some() && args.initial_points != header.settings.initial_points {
        return refuse(
            "--initial-points",
            format!("{:?}", args.initial_points),
            format!("{:?}", header.settings.initial_points),
        );
    }
    if let Some(k) = args.selection_candidates
        && k != header.selection.candidates
    {
        return refuse(
            "--selection-candidates",
            k.to_string(),
            header.selection.candidates.to_string(),
        );
    }
    if args.deterministic && !header.deterministic {
        return refuse(
            "--deterministic",
            "deterministic".to_owned(),
            "measured mode".to_owned(),
        );
    }
    if args.scoring.given() {
        let mut scoring = args.scoring.scoring(robot)?;
        scoring.computation_time = header.scoring.computation_time;
        if scoring != header.scoring {
            return refuse(
                "--metrics/--clearance-margin/--normalization/--tracking-tolerance",
                format!("{scoring:?}"),
                format!("scoring {:?}", header.scoring),
            );
        }
    }
    Ok(())
}

/// A run started before runs recorded their fixtures' hashes
/// (`fixtures.json`) can only be held to its fixtures' paths: another
/// `--robot` or `--room` path than its header's is refused.
fn check_resume_fixture_paths(
    setup: &SetupArgs,
    header: &autotune::tuning::HistoryHeader,
    out_dir: &Path,
) -> Result<(), TuneError> {
    if out_dir.join(autotune::tuning::FIXTURES_FILE).is_file() {
        return Ok(());
    }
    for (option, given, run) in [
        ("--robot", &setup.robot, &header.robot),
        ("--room", &setup.room, &header.room),
    ] {
        if let Some(given) = given
            && Some(given) != run.as_ref()
        {
            let run = run.as_ref().map_or("the embedded default".to_owned(), |p| {
                p.display().to_string()
            });
            return Err(TuneError::Setting {
                name: option,
                reason: format!(
                    "{} is not the run's fixture ({run}, its history.jsonl header); --resume continues a run on its own fixtures: drop the option, or start a new run with another --out",
                    given.display()
                ),
            });
        }
    }
    Ok(())
}

/// On `--resume` the run plays its own movement sets (`movements.toml`,
/// `selection.toml`): movement options that would generate other sets
/// are refused, not ignored. Options left out take their defaults, as
/// they did when the run was started.
fn check_resume_movements(
    args: &TuneArgs,
    header: &autotune::tuning::HistoryHeader,
    out_dir: &Path,
    robot: &fixtures::RobotSpec,
    room: &fixtures::RoomSpec,
) -> Result<(), TuneError> {
    let setup = &args.setup;
    let given = setup.given_movement_options();
    if !given.is_empty() {
        let file = out_dir.join("movements.toml");
        let run_set = autotune::movements::load(&file, robot, room)?;
        let generated = autotune::movements::mixed_set(
            robot,
            room,
            setup.movement_count(),
            setup.human_count(),
            setup.movement_duration(),
            setup.movement_seed(),
        );
        if generated.as_ref().ok() != Some(&run_set) {
            return Err(TuneError::Setting {
                name: "--movement-count/--human-count/--movement-duration/--movement-seed",
                reason: format!(
                    "{} (options not given at their defaults: --movement-count {} --human-count {} --movement-duration {} --movement-seed {}) does not generate the run's movement set {} ({} movements); --resume plays the run's own set: drop these options, give all of them as the run was started, or start a new run with another --out",
                    given.join(" "),
                    setup.movement_count(),
                    setup.human_count(),
                    setup.movement_duration(),
                    setup.movement_seed(),
                    file.display(),
                    run_set.len()
                ),
            });
        }
    }
    if let Some(count) = args.selection_count {
        let file = out_dir.join("selection.toml");
        let run_set = if file.is_file() {
            autotune::movements::load(&file, robot, room)?
        } else {
            Vec::new()
        };
        let expected = if count == 0 || header.selection.candidates == 0 {
            Ok(Vec::new())
        } else {
            autotune::movements::mixed_set(
                robot,
                room,
                count,
                count,
                setup.movement_duration(),
                setup.movement_seed() + SELECTION_SEED_OFFSET,
            )
        };
        if expected.as_ref().ok() != Some(&run_set) {
            return Err(TuneError::Setting {
                name: "--selection-count",
                reason: format!(
                    "{count} (with --movement-duration {} --movement-seed {}, options not given at their defaults) does not generate the run's selection set ({}: {} movements); --resume plays the run's own set: drop the option, give it as the run was started, or start a new run with another --out",
                    setup.movement_duration(),
                    setup.movement_seed(),
                    if file.is_file() {
                        file.display().to_string()
                    } else {
                        "none".to_owned()
                    },
                    run_set.len()
                ),
            });
        }
    }
    Ok(())
}

/// Applies one `--bound NAME=LOWER:UPPER` to `bounds`.
pub(super) fn parse_bound(text: &str, bounds: &mut SearchBounds) -> Result<(), TuneError> {
    let bad = || TuneError::Bounds(format!("--bound {text:?}: expected NAME=LOWER:UPPER"));
    let (name, range) = text.split_once('=').ok_or_else(bad)?;
    let (lo, hi) = range.split_once(':').ok_or_else(bad)?;
    let lo: f64 = lo.trim().parse().map_err(|_| bad())?;
    let hi: f64 = hi.trim().parse().map_err(|_| bad())?;
    bounds.set(name.trim(), lo, hi)
}

/// Progress bar on stderr: iteration, best J (a multi-objective run: the
/// last evaluation's objectives), ETA.
/// Without a terminal (or with `--quiet`) there is no bar, and each
/// evaluation is a log line instead.
struct Bar {
    bar: Option<ProgressBar>,
    total: usize,
    /// A multi-objective run's objective names, in the header's order.
    objectives: Option<Vec<&'static str>>,
}

impl Progress for Bar {
    fn start(&mut self, done: usize, total: usize, note: Option<&str>) {
        self.total = total;
        if let Some(note) = note {
            tracing::warn!("resume: {note}");
        }
        if done > 0 {
            tracing::info!(
                "resume: {done} evaluations recovered, {} to go",
                total - done
            );
        }
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            bar.reset_eta();
            bar.set_message("-");
        }
    }

    fn evaluated(&mut self, done: usize, line: &EvaluationLine, best: Option<f64>) {
        if let Some(names) = &self.objectives {
            // No single "best" on a front: the evaluation's own values.
            let values = line.multi.as_ref().and_then(|m| m.values.as_ref());
            let shown = values.map_or("no values".to_owned(), |v| {
                names
                    .iter()
                    .zip(v)
                    .map(|(n, x)| format!("{n} {x:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            });
            let feasible = if line.assessment.is_feasible() {
                ""
            } else {
                " (infeasible)"
            };
            match &self.bar {
                Some(bar) => {
                    bar.set_position(done as u64);
                    bar.set_message(format!("last {shown}{feasible}"));
                }
                None => tracing::info!(
                    "tune: evaluation {done} of {} (objectives as minimized): {shown}{feasible}",
                    self.total
                ),
            }
            return;
        }
        let last = line
            .assessment
            .objective
            .map_or("-".to_owned(), |j| format!("{j:.4}"));
        let best = best.map_or("-".to_owned(), |j| format!("{j:.4}"));
        match &self.bar {
            Some(bar) => {
                bar.set_position(done as u64);
                bar.set_message(format!("{best} (last {last})"));
            }
            None => tracing::info!(
                "tune: evaluation {done} of {}: J {last}, best J {best}",
                self.total
            ),
        }
    }

    fn finish(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
            crate::logging::detach_bar();
        }
    }
}

/// Runs `tuner tune`; `quiet` (`-q`) draws no progress bar.
pub fn run(args: TuneArgs, quiet: bool, out: &mut dyn Write) -> Result<(), super::error::CliError> {
    if args.budget == Some(0) {
        return Err(TuneError::Setting {
            name: "--budget",
            reason: "must be at least 1 iteration".into(),
        }
        .into());
    }
    let out_dir = match (&args.out, args.resume) {
        (Some(dir), _) => dir.clone(),
        (None, true) => newest_run()?,
        (None, false) => default_out(),
    };
    let mut bounds = SearchBounds::default();
    for b in &args.bounds {
        parse_bound(b, &mut bounds)?;
    }
    let initial_xi = match &args.initial {
        Some(list) => parse_xi_option(list, &Xi::baseline(), "--initial")?,
        None => Xi::baseline(),
    };
    let tuned = match &args.tune {
        Some(names) => TunedParameters::parse(names)?,
        None => TunedParameters::default(),
    };
    bounds.space(&tuned, &initial_xi)?;
    let multi = args.multi.header()?;
    let held_out = args.multi.held_out()?;
    let mut setup_args = args.setup.clone();
    let mut resumed_header = None;
    if args.resume {
        // The run's own movements and fixtures.
        if let Some(given) = &setup_args.movements
            && *given != out_dir.join("movements.toml")
        {
            return Err(TuneError::Setting {
                name: "--movements",
                reason: format!(
                    "{} is not the run's own movements.toml; --resume plays the run's movement set",
                    given.display()
                ),
            }
            .into());
        }
        setup_args.movements = Some(out_dir.join("movements.toml"));
        let header = autotune::tuning::read_history(&history_path(&out_dir))?.header;
        check_resume_fixture_paths(&setup_args, &header, &out_dir)?;
        setup_args.robot = setup_args.robot.or(header.robot.clone());
        setup_args.room = setup_args.room.or(header.room.clone());
        // Before the setup rebuilds the run's ESDF table from the room.
        autotune::tuning::check_fixtures(
            &out_dir,
            setup_args.robot.as_deref(),
            setup_args.room.as_deref(),
        )?;
        resumed_header = Some(header);
    }
    let mut setup = load_setup(&setup_args, &out_dir)?;
    let room = match &setup_args.room {
        Some(path) => fixtures::load_room(path).map_err(|e| TuneError::File {
            path: path.clone(),
            detail: e.to_string(),
        })?,
        None => fixtures::default_room(),
    };
    if let Some(header) = &resumed_header {
        check_resume_options(&args, header, &bounds, &tuned, &initial_xi, &setup.robot)?;
        check_resume_movements(&args, header, &out_dir, &setup.robot, &room)?;
    }
    // The nodes' stderr (a line per movement) would scroll the progress bar away.
    setup.rollout.node_log_dir = Some(out_dir.join("nodes"));
    let settings = Settings {
        initial_points: args.initial_points,
        cost_exponent: args
            .cost_exponent
            .unwrap_or(autotune::tuning::DEFAULT_COST_EXPONENT),
        ..Settings::default()
    };
    let mut scoring = args.scoring.scoring(&setup.robot)?;
    if args.deterministic {
        scoring.computation_time = autotune::objective::ComputationTime::Counted;
    }
    let selection_candidates = args
        .selection_candidates
        .unwrap_or(autotune::tuning::DEFAULT_SELECTION_CANDIDATES);
    let selection_movements = if args.resume || selection_candidates == 0 {
        Vec::new()
    } else {
        autotune::movements::mixed_set(
            &setup.robot,
            &room,
            args.selection_count(),
            args.selection_count(),
            setup_args.movement_duration(),
            setup_args.movement_seed() + SELECTION_SEED_OFFSET,
        )?
    };
    let config = TuneConfig {
        out: out_dir.clone(),
        resume: args.resume,
        budget: args.budget,
        seed: args.seed.unwrap_or(DEFAULT_SEED),
        movements: setup.movements,
        robot_path: setup_args.robot.clone(),
        room_path: setup_args.room.clone(),
        robot: setup.robot,
        bounds,
        tuned,
        initial_xi,
        rollout: setup.rollout,
        settings,
        scoring,
        deterministic: args.deterministic,
        selection_movements,
        selection: autotune::tuning::SelectionSettings {
            candidates: selection_candidates,
        },
        multi: multi.clone(),
        objectives_given: args.multi.given(),
    };
    let terminal = std::io::stderr().is_terminal();
    let objectives = multi
        .as_ref()
        .map(|m| m.objectives.objectives.iter().map(|o| o.name()).collect());
    let bar = (!quiet && terminal).then(|| {
        let bar = ProgressBar::with_draw_target(Some(1), ProgressDrawTarget::stderr());
        let template = if multi.is_some() {
            "{elapsed_precise} {bar:20} {pos}/{len} {msg} ETA {eta}"
        } else {
            "{elapsed_precise} {bar:20} {pos}/{len} best J {msg} ETA {eta}"
        };
        if let Ok(style) = ProgressStyle::with_template(template) {
            bar.set_style(style);
        }
        crate::logging::attach_bar(&bar);
        bar
    });
    // Measured t_C reads high when other work shares the cores; counted
    // work (--deterministic) does not depend on it.
    let cpu_at_start = if args.deterministic {
        None
    } else {
        autotune::repro::CpuSample::now()
    };
    let result = autotune::tuning::run(
        &config,
        &mut Bar {
            bar,
            total: 0,
            objectives,
        },
    )?;
    let stdout_error = |e: std::io::Error| TuneError::File {
        path: PathBuf::from("<stdout>"),
        detail: e.to_string(),
    };
    let load = cpu_at_start
        .and_then(|s| s.other_work_since())
        .map(|other| {
            let cpus = std::thread::available_parallelism().map_or(1, usize::from);
            format!(
                "machine load: other processes kept {other:.2} of the {cpus} CPUs busy on average during the run{}",
                if autotune::report::other_work_was_running(other, cpus) {
                    format!("; {}", autotune::report::OTHER_WORK_CAVEAT)
                } else {
                    String::new()
                }
            )
        });
    if result.objectives.is_none() {
        report(out, &out_dir, &result).map_err(stdout_error)?;
        if let Some(line) = load {
            writeln!(out, "{line}").map_err(stdout_error)?;
        }
        return Ok(());
    }
    writeln!(out, "run folder: {}", out_dir.display()).map_err(stdout_error)?;
    writeln!(
        out,
        "evaluations: {} ({} feasible); wall {:.1} s (rollouts {:.1} s, proposals {:.1} s)",
        result.evaluations,
        result.feasible_evaluations,
        result.wall_s,
        result.rollout_s,
        result.proposal_s
    )
    .map_err(stdout_error)?;
    if let Some(line) = load {
        writeln!(out, "{line}").map_err(stdout_error)?;
    }
    let front = FrontConfig {
        run: out_dir.clone(),
        robot: config.robot.clone(),
        robot_path: config.robot_path.clone(),
        room,
        room_path: config.room_path.clone(),
        rollout: config.rollout.clone(),
        held_out,
        single_objective_run: args.multi.single_objective_run.clone(),
        deadline_s: 0.8 * config.robot.model.sample_time,
        command_line: std::env::args().collect(),
    };
    super::front::finish(&front, out)?;
    Ok(())
}

/// The first line of `tune`'s output: what the run found, in words, and
/// that it is an in-sample figure which only `validate` tests.
fn verdict(dir: &std::path::Path, r: &TuneResult) -> String {
    let lower = |j0: f64, j: f64| {
        let change = 100.0 * (1.0 - j / j0);
        if change >= 0.0 {
            format!("{change:.1} % lower")
        } else {
            format!("{:.1} % higher", -change)
        }
    };
    let validate = format!(
        "in-sample, no significance test: `tuner validate --from {}` tests it on held-out movements",
        dir.display()
    );
    let (Some(_), Some(j)) = (&r.best_xi, r.best_objective) else {
        return "verdict: no feasible ξ was found; the initial ξ stays".to_owned();
    };
    match &r.selection {
        Some(sel) if sel.chosen_index == 0 => format!(
            "verdict: no candidate beat the initial ξ on every input style of the {} selection movements; the initial ξ is kept",
            sel.movements
        ),
        Some(sel) => {
            let on_selection = |index: usize| {
                sel.candidates
                    .iter()
                    .find(|c| c.index == index)
                    .map(|c| c.worst_style_objective())
            };
            match (on_selection(0), on_selection(sel.chosen_index)) {
                (Some(j0), Some(j)) if j0.is_finite() && j.is_finite() => format!(
                    "verdict: the chosen ξ's J on its worst input style of the {} selection movements is {j:.4} against the initial ξ's {j0:.4} ({}; {validate})",
                    sel.movements,
                    lower(j0, j)
                ),
                _ => format!("verdict: {} ({validate})", sel.reason),
            }
        }
        None => match r.initial_objective {
            Some(j0) => format!(
                "verdict: the best ξ's training J is {j:.4} against the initial ξ's {j0:.4} ({}; {validate})",
                lower(j0, j)
            ),
            None => format!("verdict: the best ξ's training J is {j:.4} ({validate})"),
        },
    }
}

fn report(out: &mut dyn Write, dir: &std::path::Path, r: &TuneResult) -> std::io::Result<()> {
    writeln!(out, "{}", verdict(dir, r))?;
    writeln!(out, "run folder: {}", dir.display())?;
    writeln!(
        out,
        "evaluations: {} ({} feasible); wall {:.1} s (rollouts {:.1} s, proposals {:.1} s)",
        r.evaluations, r.feasible_evaluations, r.wall_s, r.rollout_s, r.proposal_s
    )?;
    let fmt = |xi: &Xi| xi.to_string();
    writeln!(
        out,
        "initial: {}  J = {}",
        fmt(&r.initial_xi),
        r.initial_objective
            .map_or("-".into(), |j| format!("{j:.4}"))
    )?;
    match (&r.best_xi, r.best_objective) {
        (Some(xi), Some(j)) => writeln!(
            out,
            "{}: {}  J = {j:.4} (training, evaluation {})",
            if r.selection.is_some() {
                "chosen"
            } else {
                "best"
            },
            fmt(xi),
            r.best_index.map_or("-".into(), |i| i.to_string())
        )?,
        _ => writeln!(out, "no feasible ξ was found")?,
    }
    if let Some(sel) = &r.selection {
        writeln!(
            out,
            "selection on {} held-back movements: {}",
            sel.movements, sel.reason
        )?;
        for c in &sel.candidates {
            writeln!(
                out,
                "  evaluation {:>3}: training J {}, selection J {}{}",
                c.index,
                c.training_objective
                    .map_or("-".into(), |j| format!("{j:.4}")),
                c.assessment
                    .objective
                    .map_or("-".into(), |j| format!("{j:.4}")),
                if c.assessment.is_feasible() {
                    ""
                } else {
                    " (infeasible there)"
                }
            )?;
        }
    }
    writeln!(out, "result: {}", dir.join("result.json").display())
}
