//! `tuner study`: k seeds of `tune` followed by `validate` on the
//! paper-style and the human-like held-out sets, and the study report (see
//! [`autotune::study`]).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use autotune::study::{
    CeilingResult, DEFAULT_SEEDS, HeldOutResult, SeedResult, StudyReport, Targets,
};
use autotune::tuning::TuneResult;
use autotune::validation::{ValidationError, ValidationReport};
use clap::Args;

use super::error::CliError;

/// Arguments of `tuner study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// Number of seeds; seed s tunes with optimizer seed s and training and
    /// selection movements of seed s.
    #[arg(long, value_name = "K", default_value_t = DEFAULT_SEEDS)]
    pub seeds: usize,
    /// The first seed.
    #[arg(long, value_name = "SEED", default_value_t = 1)]
    pub first_seed: u64,
    /// BO iterations of each tuning run (default: `tune`'s).
    #[arg(long, value_name = "N")]
    pub budget: Option<usize>,
    /// Tune with `--deterministic`.
    #[arg(long)]
    pub deterministic: bool,
    /// The parameters each `tune` searches (its `--tune`; default: `tune`'s,
    /// the paper's seven).
    #[arg(long, value_name = "NAMES")]
    pub tune: Option<String>,
    /// BO iterations of the in-sample ceiling: a tuning run on each held-out
    /// set itself, no selection step (default: the seeds' `--budget`; 0
    /// runs none).
    #[arg(long, value_name = "N")]
    pub ceiling_budget: Option<usize>,
    /// Movements in each held-out set.
    #[arg(long, value_name = "N", default_value_t = autotune::validation::DEFAULT_MOVEMENT_COUNT)]
    pub held_out_count: usize,
    /// Seed of the held-out sets (the same for every tuning seed).
    #[arg(long, value_name = "SEED", default_value_t = autotune::validation::DEFAULT_MOVEMENT_SEED)]
    pub held_out_seed: u64,
    /// Paper-style and human-like movements of each training set (default:
    /// `tune`'s).
    #[arg(long, value_name = "N")]
    pub training_count: Option<usize>,
    /// Movements per style of each selection set (default: `tune`'s).
    #[arg(long, value_name = "N")]
    pub selection_count: Option<usize>,
    /// How the node programs run, locally or on a cluster; passed to every
    /// `tune` and `validate` the study runs.
    #[command(flatten)]
    pub nodes: super::evaluate::NodeArgs,
    /// Output folder (default: results/study-<UTC timestamp>); an existing
    /// seed's finished runs are reused, so an interrupted study continues.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ValidationError> {
    let text = std::fs::read_to_string(path).map_err(|e| ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    serde_json::from_str(&text).map_err(|e| ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// The words of one seed's `tune` (resuming a run cut short).
fn tune_words(args: &StudyArgs, seed: u64, tune_dir: &Path, nodes: &[String]) -> Vec<String> {
    let resume = tune_dir.join("history.jsonl").is_file();
    let mut words: Vec<String> = ["tune", "--quiet", "--seed"].map(str::to_owned).to_vec();
    words.extend([
        seed.to_string(),
        "--movement-seed".into(),
        seed.to_string(),
        "--out".into(),
        tune_dir.display().to_string(),
    ]);
    if resume {
        words.push("--resume".into());
    }
    if let Some(b) = args.budget {
        words.extend(["--budget".into(), b.to_string()]);
    }
    if let Some(n) = args.training_count {
        words.extend([
            "--movement-count".into(),
            n.to_string(),
            "--human-count".into(),
            n.to_string(),
        ]);
    }
    if let Some(n) = args.selection_count {
        words.extend(["--selection-count".into(), n.to_string()]);
    }
    search_words(args, &mut words, nodes);
    words
}

/// The options every `tune` of the study shares: the cost model, the tuned
/// parameters and the nodes.
fn search_words(args: &StudyArgs, words: &mut Vec<String>, nodes: &[String]) {
    if args.deterministic {
        words.push("--deterministic".into());
    }
    if let Some(names) = &args.tune {
        words.extend(["--tune".into(), names.clone()]);
    }
    words.extend(nodes.iter().cloned());
}

/// The words of the ceiling's `tune` on the held-out set in `movements`
/// (resuming a run cut short).
fn ceiling_words(
    args: &StudyArgs,
    budget: Option<usize>,
    movements: &Path,
    dir: &Path,
    nodes: &[String],
) -> Vec<String> {
    let mut words: Vec<String> = vec![
        "tune".into(),
        "--quiet".into(),
        "--seed".into(),
        args.first_seed.to_string(),
        "--movements".into(),
        movements.display().to_string(),
        "--selection-candidates".into(),
        "0".into(),
        "--out".into(),
        dir.display().to_string(),
    ];
    if dir.join("history.jsonl").is_file() {
        words.push("--resume".into());
    }
    if let Some(b) = budget {
        words.extend(["--budget".into(), b.to_string()]);
    }
    search_words(args, &mut words, nodes);
    words
}

/// The words of one seed's `validate` on the held-out `set`.
fn validate_words(
    args: &StudyArgs,
    tune_dir: &Path,
    set: &str,
    dir: &Path,
    nodes: &[String],
) -> Vec<String> {
    let mut words: Vec<String> = vec![
        "validate".into(),
        "--from".into(),
        tune_dir.display().to_string(),
        "--style".into(),
        set.into(),
        "--movement-count".into(),
        args.held_out_count.to_string(),
        "--movement-seed".into(),
        args.held_out_seed.to_string(),
        "--out".into(),
        dir.display().to_string(),
    ];
    words.extend(nodes.iter().cloned());
    words
}

/// A seed's held-out improvements in one line, e.g. `paper +2.1 %, human +6.3 %`.
fn held_out_line(seed: &SeedResult) -> String {
    seed.held_out
        .iter()
        .map(|h: &HeldOutResult| {
            format!(
                "{} {}",
                h.set,
                h.improvement_percent
                    .map_or("-".into(), |i| format!("{i:+.1} %"))
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The verdict, each seed's held-out results and where the report is.
fn print_study(
    out: &mut dyn Write,
    report: &StudyReport,
    folder: &Path,
    files: &[PathBuf],
) -> Result<(), ValidationError> {
    let io = |e: std::io::Error| ValidationError::File {
        path: PathBuf::from("<stdout>"),
        detail: e.to_string(),
    };
    writeln!(out, "{}", report.verdict).map_err(io)?;
    if let Some(line) = autotune::study::load_line(report) {
        writeln!(out, "{line}").map_err(io)?;
    }
    if !report.tuned.is_empty() {
        writeln!(out, "tuned parameters: {}", report.tuned).map_err(io)?;
    }
    for s in &report.seeds {
        writeln!(
            out,
            "seed {} in-sample: J {} on its training set ({}), the most the run found where it searched",
            s.seed,
            s.training_objective[1].map_or("-".into(), autotune::format::num),
            autotune::study::in_sample_gain_percent(s)
                .map_or("-".into(), |g| format!("{g:+.1} %"))
        )
        .map_err(io)?;
        for h in &s.held_out {
            writeln!(
                out,
                "seed {} {:<5}: J {} -> {} ({}), paired p {}, better on {}/{}{}",
                s.seed,
                h.set,
                h.base_objective.map_or("-".into(), autotune::format::num),
                h.tuned_objective.map_or("-".into(), autotune::format::num),
                h.improvement_percent
                    .map_or("-".into(), |i| format!("{i:+.1} %")),
                h.paired_p.map_or("-".into(), |p| format!("{p:.4}")),
                h.better,
                h.compared,
                if h.missed.is_empty() {
                    String::new()
                } else {
                    format!("; missed: {}", h.missed.join("; "))
                }
            )
            .map_err(io)?;
        }
    }
    for line in autotune::study::ceiling_lines(report) {
        writeln!(out, "{line}").map_err(io)?;
    }
    writeln!(
        out,
        "study: {} (report {})",
        folder.display(),
        files
            .get(2)
            .map_or(String::new(), |p| p.display().to_string())
    )
    .map_err(io)?;
    Ok(())
}

/// Runs `tuner study`; `sub` runs one inner command of this program (its
/// words without the program name).
pub fn run(
    args: StudyArgs,
    out: &mut dyn Write,
    sub: &dyn Fn(Vec<String>) -> Result<(), CliError>,
) -> Result<(), CliError> {
    if args.seeds == 0 {
        return Err(ValidationError::Input("--seeds must be at least 1".into()).into());
    }
    let started = Instant::now();
    let folder = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("results/study-{}", autotune::utc_stamp())));
    // Checked once here rather than in each inner command.
    args.nodes.cluster_options()?;
    let nodes = args.nodes.words();
    let targets = Targets::default();
    let mut seeds = Vec::new();
    let mut tuned = String::new();
    for k in 0..args.seeds {
        let seed = args.first_seed + k as u64;
        let tune_dir = folder.join(format!("seed-{seed}/tune"));
        if !tune_dir.join("result.json").is_file() {
            let words = tune_words(&args, seed, &tune_dir, &nodes);
            tracing::info!("study: seed {seed}: tuning into {}", tune_dir.display());
            sub(words)?;
        }
        let result: TuneResult = read_json(&tune_dir.join("result.json"))?;
        let mut held_out = Vec::new();
        for set in ["paper", "human"] {
            let name = format!("seed-{seed}/validate-{set}");
            let dir = folder.join(&name);
            if !dir.join("report.json").is_file() {
                // A validation cut short left rollouts but no report: redo it.
                if dir.exists() {
                    std::fs::remove_dir_all(&dir).map_err(|e| ValidationError::File {
                        path: dir.clone(),
                        detail: e.to_string(),
                    })?;
                }
                let words = validate_words(&args, &tune_dir, set, &dir, &nodes);
                tracing::info!("study: seed {seed}: validating on the held-out {set} set");
                sub(words)?;
            }
            let report: ValidationReport = read_json(&dir.join("report.json"))?;
            held_out.push(autotune::study::held_out_result(
                set, &name, &report, &targets,
            ));
        }
        let chosen = result.best_index;
        let history = autotune::tuning::read_history(&tune_dir.join("history.jsonl"))?;
        if tuned.is_empty() {
            tuned = autotune::tuning::TunedParameters::of_space(&history.header.space)
                .map(|t| t.names())
                .unwrap_or_default();
        }
        let training_closest_approach = chosen
            .and_then(|i| history.evaluations.get(i))
            .and_then(|line| autotune::objective::closest_approach(line.movements.iter()));
        seeds.push(SeedResult {
            seed,
            tune_folder: format!("seed-{seed}/tune"),
            tuned_xi: result.best_xi,
            chosen_index: chosen,
            selection_reason: result.selection.as_ref().map(|s| s.reason.clone()),
            training_objective: [result.initial_objective, result.best_objective],
            training_closest_approach,
            tune_wall_s: result.wall_s,
            held_out,
        });
        if let Some(last) = seeds.last() {
            tracing::info!("study: seed {seed}: {}", held_out_line(last));
        }
    }
    let ceiling = match args.ceiling_budget.or(args.budget) {
        Some(0) => Vec::new(),
        budget => run_ceiling(&args, budget, &folder, &nodes, sub)?,
    };
    let (passed, verdict) = autotune::study::verdict(&seeds, &targets);
    let report = StudyReport {
        version: autotune::study::STUDY_VERSION,
        created_utc: autotune::utc_stamp(),
        targets,
        tuned,
        seeds,
        ceiling,
        passed,
        verdict,
        command_line: std::env::args().collect(),
        wall_s: started.elapsed().as_secs_f64(),
    };
    let files = autotune::study::render(&folder, &report)?;
    print_study(out, &report, &folder, &files)?;
    Ok(())
}

/// The in-sample ceiling on each held-out set: a tuning run on the set
/// itself (the first seed's validation wrote it; every seed validates on the
/// same one).
fn run_ceiling(
    args: &StudyArgs,
    budget: Option<usize>,
    folder: &Path,
    nodes: &[String],
    sub: &dyn Fn(Vec<String>) -> Result<(), CliError>,
) -> Result<Vec<CeilingResult>, CliError> {
    let mut ceiling = Vec::new();
    for set in ["paper", "human"] {
        let movements = folder.join(format!(
            "seed-{}/validate-{set}/movements.toml",
            args.first_seed
        ));
        let name = format!("ceiling-{set}");
        let dir = folder.join(&name);
        if !dir.join("result.json").is_file() {
            tracing::info!(
                "study: in-sample ceiling: tuning on the held-out {set} set into {}",
                dir.display()
            );
            sub(ceiling_words(args, budget, &movements, &dir, nodes))?;
        }
        let result: TuneResult = read_json(&dir.join("result.json"))?;
        ceiling.push(CeilingResult {
            set: set.into(),
            folder: name,
            evaluations: result.evaluations,
            objective: [result.initial_objective, result.best_objective],
            xi: result.best_xi,
        });
    }
    Ok(ceiling)
}
