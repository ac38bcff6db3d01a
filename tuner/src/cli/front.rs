//! The multi-objective part of `tuner tune` (`--objectives`, see
//! [`autotune::front`]) and `tuner pick`.

use std::io::Write;
use std::path::PathBuf;

use autotune::front::{Front, FrontConfig, HeldOutSettings, Selector};
use autotune::tuning::{MultiHeader, ObjectiveSet, SafetyDefinition, TuneError};
use autotune::validation::ValidationError;
use bayesopt::{MultiAcquisition, MultiSettings};
use clap::Args;

/// The options of a multi-objective `tuner tune`.
#[derive(Debug, Clone, Args)]
pub struct ObjectiveArgs {
    /// Tune for several objectives at once and return their front instead
    /// of one ξ: 2 or 3 of `performance` (J of the five performance
    /// metrics, without t_C), `safety` (see --safety) and `time` (t_C),
    /// comma-separated (default: the single objective J). docs/MULTI_OBJECTIVE.md.
    #[arg(long, value_name = "NAMES")]
    pub objectives: Option<String>,
    /// What `safety` measures: `closest` (the closest approach, maximized)
    /// or `within:<d_safe metres>` (the share of samples whose clearance is
    /// at most d_safe, minimized; e.g. within:0.05). Default closest.
    #[arg(long, value_name = "DEF")]
    pub safety: Option<String>,
    /// The multi-objective proposal rule: `ehvi` (exact expected
    /// hypervolume improvement, the default), `parego` (a random weighting
    /// per proposal) or `weights:<w1>,<w2>[,<w3>]` (ParEGO's scalarization
    /// with these fixed weights, one per objective in --objectives order:
    /// a single-objective search of one trade, to compare a front with).
    #[arg(long, value_name = "RULE")]
    pub acquisition: Option<String>,
    /// Movements in each held-out set the front's points are validated on
    /// (paper-style and human-like, 20 s, seed 1001 as `tuner validate`;
    /// 0: no validation). Default 50.
    #[arg(long, value_name = "N")]
    pub front_validation_count: Option<usize>,
    /// Duration of each held-out movement (s, default 20).
    #[arg(long, value_name = "S")]
    pub front_validation_duration: Option<f64>,
    /// A single-objective run folder whose result is marked in the front's
    /// figures (played on this run's training movements).
    #[arg(long, value_name = "DIR")]
    pub single_objective_run: Option<PathBuf>,
}

impl ObjectiveArgs {
    /// Whether any multi-objective option was given.
    pub fn given(&self) -> bool {
        self.objectives.is_some() || self.safety.is_some() || self.acquisition.is_some()
    }

    /// The run's objectives and optimizer settings (`None`: single
    /// objective). `--safety` and `--acquisition` need `--objectives`.
    pub fn header(&self) -> Result<Option<MultiHeader>, TuneError> {
        let Some(names) = &self.objectives else {
            for (option, given) in [
                ("--safety", self.safety.is_some()),
                ("--acquisition", self.acquisition.is_some()),
            ] {
                if given {
                    return Err(TuneError::Setting {
                        name: "--objectives",
                        reason: format!(
                            "{option} applies to a multi-objective run: give --objectives too (e.g. --objectives performance,safety)"
                        ),
                    });
                }
            }
            return Ok(None);
        };
        let safety = match &self.safety {
            Some(text) => SafetyDefinition::parse(text)?,
            None => SafetyDefinition::Closest,
        };
        let objectives = ObjectiveSet::parse(names, safety)?;
        let bad_rule = |reason: String| TuneError::Setting {
            name: "--acquisition",
            reason,
        };
        let (acquisition, fixed_weights) = match self.acquisition.as_deref() {
            None | Some("ehvi") => (MultiAcquisition::Ehvi, None),
            Some("parego") => (MultiAcquisition::ParEgo, None),
            Some(rule) if rule.starts_with("weights:") => {
                let list = &rule["weights:".len()..];
                let weights = list
                    .split(',')
                    .map(|w| w.trim().parse::<f64>())
                    .collect::<Result<Vec<f64>, _>>()
                    .map_err(|_| {
                        bad_rule(format!(
                            "{rule:?}: the weights must be numbers, e.g. weights:0.5,0.5"
                        ))
                    })?;
                (MultiAcquisition::ParEgo, Some(weights))
            }
            Some(other) => {
                return Err(bad_rule(format!(
                    "{other:?} is not a proposal rule; valid: ehvi, parego, weights:<w1>,<w2>[,<w3>]"
                )));
            }
        };
        let settings = MultiSettings {
            objectives: objectives.objectives.len(),
            acquisition,
            fixed_weights,
            ..MultiSettings::default()
        };
        settings.validate().map_err(|e| {
            bad_rule(format!(
                "{e} (one weight per objective of --objectives, each >= 0)"
            ))
        })?;
        Ok(Some(MultiHeader {
            settings,
            objectives,
        }))
    }

    /// The held-out validation of the points (`None`: not given, so a
    /// resumed run keeps its own, a new one the defaults).
    pub fn held_out(&self) -> Result<Option<HeldOutSettings>, TuneError> {
        if self.front_validation_count.is_none() && self.front_validation_duration.is_none() {
            return Ok(None);
        }
        let mut settings = HeldOutSettings::default();
        if let Some(n) = self.front_validation_count {
            settings.paper = n;
            settings.human = n;
        }
        if let Some(d) = self.front_validation_duration {
            if !(d.is_finite() && d > 0.0) {
                return Err(TuneError::Setting {
                    name: "--front-validation-duration",
                    reason: format!("{d} s must be a positive duration"),
                });
            }
            settings.duration_s = d;
        }
        Ok(Some(settings))
    }
}

/// Builds, validates and renders the front of a finished run and prints
/// what it holds.
pub fn finish(config: &FrontConfig, out: &mut dyn Write) -> Result<Front, ValidationError> {
    let front = autotune::front::build(config)?;
    let rendered = autotune::front::render(&config.run, &front)?;
    print_front(out, &front, &config.run, &rendered.html).map_err(|e| ValidationError::File {
        path: PathBuf::from("<stdout>"),
        detail: e.to_string(),
    })?;
    Ok(front)
}

fn print_front(
    out: &mut dyn Write,
    front: &Front,
    run: &std::path::Path,
    html: &std::path::Path,
) -> std::io::Result<()> {
    let num = autotune::format::num;
    writeln!(
        out,
        "front: {} points of {} evaluations ({} feasible); hypervolume {}{}",
        front.points.len(),
        front.evaluations,
        front.feasible_evaluations,
        num(front.hypervolume),
        front
            .mean_proposal_s
            .map_or(String::new(), |s| format!("; mean proposal {} s", num(s)))
    )?;
    writeln!(out, "  point evaluation  {}", front.labels.join("  "))?;
    for p in &front.points {
        let values: Vec<String> = p.shown.iter().map(|v| num(*v)).collect();
        let held: Vec<String> = p
            .validation
            .iter()
            .map(|v| {
                format!(
                    "{} J {} % (p {})",
                    v.set,
                    v.improvement_percent
                        .map_or("-".into(), |x| format!("{x:+.1}")),
                    v.j_paired_p.map_or("-".into(), |x| format!("{x:.3}"))
                )
            })
            .collect();
        writeln!(
            out,
            "  {:>5} {:>10}  {}  {}",
            p.point,
            p.index,
            values.join("  "),
            held.join(", ")
        )?;
    }
    writeln!(
        out,
        "front: {}",
        run.join(autotune::front::FRONT_FILE).display()
    )?;
    writeln!(out, "report: {}", html.display())?;
    writeln!(
        out,
        "pick a point: tuner pick {} --index K (or --rule \"best performance with closest >= 150 mm\")",
        run.display()
    )
}

/// Arguments of `tuner front-compare`.
#[derive(Debug, Args)]
pub struct FrontCompareArgs {
    /// Multi-objective run folders (each with its front.json) of the same
    /// objectives, e.g. an EHVI run, a random search (--initial-points
    /// above the budget) and a fixed weighting (--acquisition weights:...).
    #[arg(value_name = "RUN", num_args = 2.., required = true)]
    pub runs: Vec<PathBuf>,
    /// Evaluation counts at which to show the hypervolume (comma-separated;
    /// default: a quarter, half, three quarters and all of the longest run).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub at: Option<Vec<usize>>,
    /// Also write the comparison, every run's whole trace included, as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Runs `tuner front-compare`.
pub fn front_compare(args: FrontCompareArgs, out: &mut dyn Write) -> Result<(), ValidationError> {
    let runs: Vec<&std::path::Path> = args.runs.iter().map(PathBuf::as_path).collect();
    let comparison = autotune::front::compare_fronts(&runs)?;
    let io = |path: PathBuf| {
        move |e: std::io::Error| ValidationError::File {
            path: path.clone(),
            detail: e.to_string(),
        }
    };
    let longest = comparison
        .runs
        .iter()
        .map(|r| r.evaluations)
        .max()
        .unwrap_or(0);
    let at = args.at.clone().unwrap_or_else(|| {
        let mut at: Vec<usize> = (1..=4)
            .map(|quarter| longest * quarter / 4)
            .filter(|&k| k > 0)
            .collect();
        at.sort_unstable();
        at.dedup();
        at
    });
    let num = autotune::format::num;
    let stdout = io(PathBuf::from("<stdout>"));
    writeln!(
        out,
        "objectives {} ({}); hypervolume below the common reference ({})",
        comparison.objectives,
        comparison.labels.join(", "),
        comparison
            .reference_point
            .iter()
            .map(|v| num(*v))
            .collect::<Vec<_>>()
            .join(", ")
    )
    .map_err(&stdout)?;
    let header: Vec<String> = at.iter().map(|k| format!("after {k}")).collect();
    writeln!(
        out,
        "| run | proposals | evaluations | feasible | front | {} |",
        header.join(" | ")
    )
    .map_err(&stdout)?;
    writeln!(out, "|---|---|---|---|---|{}", "---|".repeat(at.len())).map_err(&stdout)?;
    for run in &comparison.runs {
        let values: Vec<String> = at
            .iter()
            .map(|&k| {
                if k > run.evaluations {
                    "-".to_owned()
                } else {
                    run.at(k).map_or("-".to_owned(), num)
                }
            })
            .collect();
        writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            run.run.display(),
            run.proposals,
            run.evaluations,
            run.feasible_evaluations,
            run.front_points,
            values.join(" | ")
        )
        .map_err(&stdout)?;
    }
    if let Some(path) = &args.json {
        let text =
            serde_json::to_string_pretty(&comparison).map_err(|e| ValidationError::File {
                path: path.clone(),
                detail: e.to_string(),
            })?;
        std::fs::write(path, text + "\n").map_err(io(path.clone()))?;
        writeln!(out, "written: {}", path.display()).map_err(&stdout)?;
    }
    Ok(())
}

/// Arguments of `tuner pick`.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("how").required(true).args(["index", "rule"])))]
pub struct PickArgs {
    /// The multi-objective run folder (with its front.json).
    #[arg(value_name = "RUN")]
    pub run: PathBuf,
    /// The point's number in the front (front.csv's `point` column).
    #[arg(long, value_name = "K")]
    pub index: Option<usize>,
    /// A rule: `best <objective> [with <objective> <op> <value>[unit] [and
    /// ...]]`, e.g. "best performance with closest >= 150 mm and time <=
    /// 0.5 ms"; objectives performance, safety (or closest/within), time;
    /// ops >=, <=, >, <; units mm/cm/m, us/ms/s, %.
    #[arg(long, value_name = "RULE", allow_hyphen_values = true)]
    pub rule: Option<String>,
    /// The values the rule reads: `training` (the movements the search
    /// saw; default) or a held-out set the front's points were validated
    /// on (`paper`, `human`).
    #[arg(long, value_name = "SET", requires = "rule")]
    pub on: Option<String>,
}

/// Runs `tuner pick`.
pub fn pick(args: PickArgs, out: &mut dyn Write) -> Result<(), ValidationError> {
    let selector = match (args.index, args.rule) {
        (Some(k), _) => Selector::Index(k),
        (None, Some(rule)) => match args.on.as_deref() {
            None | Some("training") => Selector::Rule(rule),
            Some(set) => Selector::RuleOn {
                rule,
                set: set.to_owned(),
            },
        },
        (None, None) => {
            return Err(ValidationError::Input(
                "give --index K or --rule RULE".into(),
            ));
        }
    };
    let picked = autotune::front::pick(&args.run, &selector)?;
    let io = |e: std::io::Error| ValidationError::File {
        path: PathBuf::from("<stdout>"),
        detail: e.to_string(),
    };
    let front = autotune::front::load_front(&args.run)?;
    let values: Vec<String> = front
        .labels
        .iter()
        .zip(&picked.point.shown)
        .map(|(l, v)| format!("{l} {}", autotune::format::num(*v)))
        .collect();
    writeln!(
        out,
        "picked point {} (evaluation {}) by {}: {}",
        picked.point.point,
        picked.point.index,
        picked.how,
        values.join(", ")
    )
    .map_err(io)?;
    writeln!(out, "ξ: {}", picked.point.xi).map_err(io)?;
    writeln!(
        out,
        "wrote {}: its best ξ, read by `tuner validate --from {}` and `tuner live --from {}` (which send it to the controller node)",
        picked.result.display(),
        args.run.display(),
        args.run.display()
    )
    .map_err(io)?;
    writeln!(
        out,
        "wrote {}: MPC_PICKED_PARAMS and MPC_PICKED_SOLVER_TUNING for the C ABI's mpc_set_params and mpc_set_solver_tuning",
        picked.header.display()
    )
    .map_err(io)?;
    writeln!(out, "as --params: {}", picked.point.xi.to_exact_list()).map_err(io)
}
