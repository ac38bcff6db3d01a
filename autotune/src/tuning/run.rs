//! The run itself ([`run`]): a new history or a resumed one, the loop of
//! proposals and evaluations, the selection stage and `result.json`.

use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use bayesopt::{
    Candidate, MultiEvaluation, MultiOptimizer, MultiRecord, Optimizer, Record, Settings,
};
use shm_bridge::{ControllerConfig, MovementSpec};

use crate::objective::{CONSTRAINT_COUNT, ComputationTime};
use crate::rollout::{Rollout, RolloutOptions, write_logs};

use super::config::*;
use super::error::{TuneError, file_error};
use super::evaluate::*;
use super::folder::lock_folder;
use super::history::append_line;
use super::history::*;
use super::identity::{check_fixtures, record_fixtures};
use super::objectives::ObjectiveSet;
use super::result::{TuneResult, best_line, summarize_run};
use super::selection;

/// Runs (or resumes) a tuning run and writes `result.json`.
pub fn run(config: &TuneConfig, progress: &mut dyn Progress) -> Result<TuneResult, TuneError> {
    let started = Instant::now();
    let history_file = history_path(&config.out);
    let mut settings = config.settings.clone();
    settings.black_box_constraints = CONSTRAINT_COUNT;
    // Bad settings are refused before anything is written.
    check_settings(config, &settings)?;
    if let Some(multi) = &config.multi {
        multi.settings.validate()?;
    }
    let selection_file = config.out.join("selection.toml");
    if !config.resume {
        std::fs::create_dir_all(&config.out).map_err(|e| file_error(&config.out, e))?;
    } else if !config.out.is_dir() {
        return Err(file_error(&config.out, "no such run folder to resume"));
    }
    let _lock = lock_folder(&config.out)?;
    let (header, lines, note, movements) = if config.resume {
        let opened = resume_history(config, &history_file)?;
        check_objectives(config, &opened.0, &history_file)?;
        opened
    } else {
        start_history(config, &settings, &history_file, &selection_file)?
    };
    if header.budget == 0 {
        return Err(TuneError::Setting {
            name: "budget",
            reason: "must be at least 1 iteration".into(),
        });
    }
    let mut run = Evaluations::new(config, header, lines, movements, history_file)?;
    let total = 1 + run.header.budget;
    progress.start(run.lines.len().min(total), total, note.as_deref());
    if run.lines.len() < total {
        let mut rollout = Rollout::spawn(&remote_scoped(&config.rollout, &run.history_file))?;
        while run.lines.len() < total {
            run.evaluate_next(&mut rollout)?;
            progress.evaluated(
                run.lines.len(),
                run.lines.last().unwrap_or(&run.lines[0]),
                best_line(&run.lines).and_then(|l| l.assessment.objective),
            );
        }
    }
    progress.finish();
    finish_run(config, &run, &selection_file, started)
}

/// Refuses a new run's bad settings before anything is written (a resumed
/// run's are its history's).
fn check_settings(config: &TuneConfig, settings: &Settings) -> Result<(), TuneError> {
    if config.budget == Some(0) {
        return Err(TuneError::Setting {
            name: "budget",
            reason: "must be at least 1 iteration".into(),
        });
    }
    if !config.resume {
        config.bounds.space(&config.tuned, &config.initial_xi)?;
        settings.validate()?;
        config.initial_xi.validate()?;
        config.scoring.validate().map_err(|e| TuneError::Setting {
            name: "scoring",
            reason: e.message,
        })?;
        if config.deterministic && config.scoring.computation_time != ComputationTime::Counted {
            return Err(TuneError::Setting {
                name: "deterministic",
                reason: "a deterministic run needs counted computation time".into(),
            });
        }
    }
    Ok(())
}

/// Refuses to resume a run with other objectives than it was started
/// with (a single-objective run as a multi-objective one, or the reverse).
fn check_objectives(
    config: &TuneConfig,
    header: &HistoryHeader,
    history_file: &Path,
) -> Result<(), TuneError> {
    let run = header.multi.as_ref().map(|m| &m.objectives);
    let given = config.multi.as_ref().map(|m| &m.objectives);
    if !config.objectives_given || header.multi == config.multi {
        return Ok(());
    }
    let describe = |o: Option<&ObjectiveSet>| match o {
        Some(o) => format!("objectives {} (safety {})", o.names(), o.safety.to_text()),
        None => "the single objective J".to_owned(),
    };
    Err(TuneError::Setting {
        name: "--objectives",
        reason: format!(
            "{} differs from the run's {} ({}'s header); --resume continues a run as it was started: drop the option, give it as the run was started, or start a new run with another --out",
            describe(given),
            describe(run),
            history_file.display()
        ),
    })
}

/// A run's history as it stands: the header, the evaluations so far, a note
/// on a dropped damaged line, and the training movements.
type OpenedHistory = (
    HistoryHeader,
    Vec<EvaluationLine>,
    Option<String>,
    Vec<MovementSpec>,
);

/// Reads a run's history and movements to continue it; a damaged last line
/// is cut off the file before anything is appended.
fn resume_history(config: &TuneConfig, history_file: &Path) -> Result<OpenedHistory, TuneError> {
    let movements_file = config.out.join("movements.toml");
    let recovered = read_history(history_file)?;
    check_fixtures(
        &config.out,
        config.robot_path.as_deref(),
        config.room_path.as_deref(),
    )?;
    let movements =
        crate::movements::load(&movements_file, &config.robot, &fixtures_room(config)?)?;
    if movements.len() != recovered.header.movement_count {
        return Err(TuneError::History {
            path: history_file.to_path_buf(),
            detail: format!(
                "the header says {} movements, {} has {}",
                recovered.header.movement_count,
                movements_file.display(),
                movements.len()
            ),
        });
    }
    // Drop a damaged last line before appending after it.
    let file = OpenOptions::new()
        .write(true)
        .open(history_file)
        .map_err(|e| file_error(history_file, e))?;
    file.set_len(recovered.valid_len)
        .and_then(|()| file.sync_all())
        .map_err(|e| file_error(history_file, e))?;
    let mut header = recovered.header;
    if let Some(budget) = config.budget {
        header.budget = budget;
    }
    Ok((header, recovered.evaluations, recovered.dropped, movements))
}

/// Writes a new run's movement sets and its history's header.
fn start_history(
    config: &TuneConfig,
    settings: &Settings,
    history_file: &Path,
    selection_file: &Path,
) -> Result<OpenedHistory, TuneError> {
    if history_file.exists() {
        return Err(TuneError::File {
            path: history_file.to_path_buf(),
            detail: "a history already exists here; pass --resume to continue it or choose another --out".to_owned(),
        });
    }
    std::fs::create_dir_all(&config.out).map_err(|e| file_error(&config.out, e))?;
    record_fixtures(
        &config.out,
        config.robot_path.as_deref(),
        config.room_path.as_deref(),
    )?;
    crate::movements::save(&config.out.join("movements.toml"), &config.movements, None)?;
    if !config.selection_movements.is_empty() {
        crate::movements::save(selection_file, &config.selection_movements, None)?;
    }
    let space = config.bounds.space(&config.tuned, &config.initial_xi)?;
    let header = HistoryHeader {
        kind: "header".into(),
        version: HISTORY_VERSION,
        space,
        settings: settings.clone(),
        seed: config.seed,
        budget: config.budget.unwrap_or(DEFAULT_BUDGET),
        initial_xi: config.initial_xi,
        robot: config.robot_path.clone(),
        room: config.room_path.clone(),
        movement_count: config.movements.len(),
        workers: config.rollout.workers,
        scoring: config.scoring,
        deterministic: config.deterministic,
        selection: config.selection,
        multi: config.multi.clone(),
    };
    let mut file = File::create(history_file).map_err(|e| file_error(history_file, e))?;
    append_line(&mut file, history_file, &header)?;
    Ok((header, Vec::new(), None, config.movements.clone()))
}

/// The optimizer of a run: of J alone, or of several objectives.
enum Engine {
    Single(Optimizer),
    Multi(MultiOptimizer, ObjectiveSet),
}

impl Engine {
    fn candidate(&self, values: &[f64]) -> Result<Candidate, bayesopt::BoError> {
        match self {
            Engine::Single(o) => o.candidate(values),
            Engine::Multi(o, _) => o.candidate(values),
        }
    }

    fn ask(&mut self) -> Result<Candidate, bayesopt::BoError> {
        match self {
            Engine::Single(o) => o.ask(),
            Engine::Multi(o, _) => o.ask(),
        }
    }
}

/// The loop's state: the optimizer told every recorded evaluation, the
/// history file open for appending, and the times spent in this
/// invocation.
struct Evaluations<'a> {
    config: &'a TuneConfig,
    header: HistoryHeader,
    lines: Vec<EvaluationLine>,
    optimizer: Engine,
    initial_config: ControllerConfig,
    /// The parameters the space searches (named by its parameters).
    tuned: TunedParameters,
    movements: Arc<Vec<MovementSpec>>,
    history_file: PathBuf,
    file: File,
    rollout_s: f64,
    proposal_s: f64,
}

impl<'a> Evaluations<'a> {
    fn new(
        config: &'a TuneConfig,
        header: HistoryHeader,
        lines: Vec<EvaluationLine>,
        movements: Vec<MovementSpec>,
        history_file: PathBuf,
    ) -> Result<Evaluations<'a>, TuneError> {
        let initial_config = header.initial_xi.validate()?;
        let tuned = TunedParameters::of_space(&header.space).map_err(|e| TuneError::History {
            path: history_file.clone(),
            detail: format!("the header's space: {e}"),
        })?;
        let told = |line: &EvaluationLine, e: bayesopt::BoError| TuneError::History {
            path: history_file.clone(),
            detail: format!("evaluation {}: {e}", line.index),
        };
        let optimizer = match &header.multi {
            None => {
                let mut optimizer =
                    Optimizer::new(header.space.clone(), header.settings.clone(), header.seed)?;
                for line in &lines {
                    if let Some(record) = &line.record {
                        optimizer
                            .tell(record.candidate.clone(), record.evaluation.clone())
                            .map_err(|e| told(line, e))?;
                    }
                }
                Engine::Single(optimizer)
            }
            Some(multi) => {
                let mut optimizer = MultiOptimizer::new(
                    header.space.clone(),
                    header.settings.clone(),
                    multi.settings.clone(),
                    header.seed,
                )?;
                for line in &lines {
                    if let Some(record) = line.multi.as_ref().and_then(|m| m.record.as_ref()) {
                        optimizer
                            .tell(record.candidate.clone(), record.evaluation.clone())
                            .map_err(|e| told(line, e))?;
                    }
                }
                Engine::Multi(optimizer, multi.objectives.clone())
            }
        };
        let file = OpenOptions::new()
            .append(true)
            .open(&history_file)
            .map_err(|e| file_error(&history_file, e))?;
        Ok(Evaluations {
            config,
            header,
            lines,
            optimizer,
            initial_config,
            tuned,
            movements: Arc::new(movements),
            history_file,
            file,
            rollout_s: 0.0,
            proposal_s: 0.0,
        })
    }

    /// Proposes the next ξ (the initial one first), plays it, tells the
    /// optimizer, appends its line and writes the logs of the initial and
    /// of each new best ξ.
    fn evaluate_next(&mut self, rollout: &mut Rollout) -> Result<(), TuneError> {
        let index = self.lines.len();
        let proposal_start = Instant::now();
        let (xi, candidate) = if index == 0 {
            let xi = self.header.initial_xi;
            let candidate = self.optimizer.candidate(&self.tuned.values_of(&xi)).ok();
            (xi, candidate)
        } else {
            let candidate = self.optimizer.ask()?;
            let xi = self
                .tuned
                .apply(&candidate.to_f64(), &self.header.initial_xi);
            (xi, Some(candidate))
        };
        let proposal_time = proposal_start.elapsed().as_secs_f64();
        let controller = if index == 0 {
            self.initial_config
        } else {
            xi.to_config()
        };
        let rollout_start = Instant::now();
        let scales = self
            .lines
            .first()
            .map(|l: &EvaluationLine| l.scales.clone());
        let (logs, summaries, scales, assessment) = evaluate_config(
            rollout,
            &controller,
            &self.movements,
            &self.config.robot,
            scales,
            &self.header.scoring,
        )?;
        let rollout_time = rollout_start.elapsed().as_secs_f64();
        let deterministic = self.header.deterministic;
        let cost = if deterministic {
            counted_cost(&summaries)
        } else {
            rollout_time
        };
        let wall = |t: f64| (!deterministic).then_some(t);
        let (record, multi) = match &mut self.optimizer {
            Engine::Single(optimizer) => {
                let evaluation = to_evaluation(&assessment, cost);
                let record = candidate.map(|candidate| Record {
                    candidate,
                    evaluation,
                });
                if let Some(record) = &record {
                    optimizer.tell(record.candidate.clone(), record.evaluation.clone())?;
                }
                (record, None)
            }
            Engine::Multi(optimizer, objectives) => {
                let values =
                    objectives.values(&logs, &summaries, &assessment, scales.normalization);
                let evaluation = MultiEvaluation {
                    objectives: values.clone(),
                    constraints: assessment.constraints.to_vec(),
                    cost: Some(cost),
                };
                let record = candidate.map(|candidate| MultiRecord {
                    candidate,
                    evaluation,
                });
                if let Some(record) = &record {
                    optimizer.tell(record.candidate.clone(), record.evaluation.clone())?;
                }
                (None, Some(MultiLine { values, record }))
            }
        };
        let previous_best = best_line(&self.lines).map(|l| l.index);
        let line = EvaluationLine {
            kind: "evaluation".into(),
            index,
            xi,
            record,
            assessment,
            scales,
            movements: summaries,
            rollout_s: wall(rollout_time),
            proposal_s: wall(proposal_time),
            multi,
        };
        append_line(&mut self.file, &self.history_file, &line)?;
        self.rollout_s += rollout_time;
        self.proposal_s += proposal_time;
        self.lines.push(line);
        let best = best_line(&self.lines);
        let rollouts_dir = self.config.out.join("rollouts");
        if index == 0 {
            write_logs(&rollouts_dir.join("initial"), &logs)?;
        }
        let single = matches!(self.optimizer, Engine::Single(_));
        if single && best.map(|l| l.index) == Some(index) && previous_best != Some(index) {
            write_logs(&rollouts_dir.join("best"), &logs)?;
        }
        Ok(())
    }
}

/// The selection stage (when the run has one) and `result.json`.
fn finish_run(
    config: &TuneConfig,
    run: &Evaluations<'_>,
    selection_file: &Path,
    started: Instant,
) -> Result<TuneResult, TuneError> {
    let multi = run.header.multi.is_some();
    let selection = if !multi && run.header.selection.candidates > 0 && selection_file.is_file() {
        let room = fixtures_room(config)?;
        let selection_set = crate::movements::load(selection_file, &config.robot, &room)?;
        Some(selection::select(
            &config.rollout,
            &run.lines,
            &selection_set,
            &config.robot,
            &run.header,
            &config.out,
        )?)
    } else {
        None
    };
    let mut result = summarize_run(
        &run.lines,
        started.elapsed().as_secs_f64(),
        run.rollout_s,
        run.proposal_s,
    )
    .ok_or_else(|| TuneError::History {
        path: run.history_file.clone(),
        detail: "no evaluation recorded".into(),
    })?;
    if let Some(outcome) = selection {
        super::result::apply_selection(&mut result, &run.lines, outcome);
    }
    let result_path = config.out.join("result.json");
    if multi {
        let names = run.header.multi.as_ref().map(|m| m.objectives.names());
        super::result::clear_best_for_front(&mut result, names.unwrap_or_default());
        // A resumed run keeps the user's `tuner pick`: history lines never
        // change, so the picked evaluation is the same one.
        let earlier = std::fs::read_to_string(&result_path)
            .ok()
            .and_then(|text| serde_json::from_str::<TuneResult>(&text).ok())
            .and_then(|r| r.picked);
        if let Some(picked) = earlier
            && let Some(line) = run.lines.iter().find(|l| l.index == picked.index)
        {
            tracing::info!(
                "tune: kept the pick of evaluation {} ({}); `tuner pick` again to choose from the front as it is now",
                picked.index,
                picked.how
            );
            super::result::apply_pick(&mut result, line, picked);
        }
    }
    let text = serde_json::to_string_pretty(&result).map_err(|e| file_error(&result_path, e))?;
    std::fs::write(&result_path, text + "\n").map_err(|e| file_error(&result_path, e))?;
    Ok(result)
}

/// The rollout options with, on a remote pool, the run's own result scope:
/// a hash of the run folder, its history's header line and the history
/// file's identity (inode), so that a resumed run finds the results stored
/// for it while it was down, and a new run in a recreated folder does not.
fn remote_scoped(options: &RolloutOptions, history_file: &Path) -> RolloutOptions {
    let mut options = options.clone();
    if options.remote.is_some() {
        use std::os::unix::fs::MetadataExt;
        let folder = history_file
            .parent()
            .and_then(|p| p.canonicalize().ok())
            .unwrap_or_default();
        let header = std::fs::read_to_string(history_file)
            .ok()
            .and_then(|text| text.lines().next().map(str::to_owned))
            .unwrap_or_default();
        let inode = std::fs::metadata(history_file).map_or(0, |m| m.ino());
        let identity = format!("{}|{inode}|{header}", folder.display());
        options.scope = Some(crate::repro::sha256_hex(identity.as_bytes())[..16].to_owned());
    }
    options
}

fn fixtures_room(config: &TuneConfig) -> Result<fixtures::RoomSpec, TuneError> {
    match &config.room_path {
        Some(path) => fixtures::load_room(path).map_err(|e| file_error(path, e)),
        None => Ok(fixtures::default_room()),
    }
}

/// Progress reports of a run.
pub trait Progress {
    /// Called once before the loop: evaluations done and total.
    fn start(&mut self, done: usize, total: usize, note: Option<&str>);
    /// Called after each evaluation.
    fn evaluated(&mut self, done: usize, line: &EvaluationLine, best: Option<f64>);
    /// Called at the end.
    fn finish(&mut self);
}

/// A [`Progress`] that reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&mut self, _: usize, _: usize, _: Option<&str>) {}
    fn evaluated(&mut self, _: usize, _: &EvaluationLine, _: Option<f64>) {}
    fn finish(&mut self) {}
}
