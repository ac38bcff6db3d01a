//! The multi-objective optimizer ([`MultiOptimizer`]): the single-objective
//! optimizer's initial design, constraint models and acquisition search,
//! with one GP per objective searched by exact expected hypervolume
//! improvement, or one GP on a random scalarization (ParEGO).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::acquisition::{log_expected_improvement, log_probability_below};
use crate::ehvi::log_expected_hypervolume_improvement;
use crate::error::BoError;
use crate::gp::GpError;
use crate::multi_record::{
    MULTI_HISTORY_FORMAT, MultiAcquisition, MultiEvaluation, MultiHistory, MultiRecord,
    MultiSettings,
};
use crate::pareto::{NonDominatedBoxes, ParetoError, hypervolume, non_dominated};
use crate::record::{Candidate, FittedModels, Proposal, ProposalSource};
use crate::search::{
    Model, Searcher, Told, check_constraints, group_means_where_known, initial_design,
    make_candidate, merge_duplicates,
};
use crate::settings::Settings;
use crate::space::Space;

/// At most this many front points anchor the local candidates.
const MAX_ANCHORS: usize = 10;

impl Told for MultiRecord {
    fn constraints(&self) -> &[f64] {
        &self.evaluation.constraints
    }

    fn succeeded(&self) -> bool {
        self.evaluation.objectives.is_some()
    }
}

/// What the acquisition rewards, besides feasibility.
enum Goal {
    /// Expected hypervolume improvement over the front of the posterior
    /// means, below the reference point.
    Ehvi {
        objectives: Vec<Model>,
        boxes: NonDominatedBoxes,
    },
    /// Expected improvement of a scalarization over its incumbent.
    Scalarized { model: Model, incumbent: f64 },
    /// No feasible point yet: feasibility alone.
    Feasibility,
}

/// The acquisition's ingredients for one proposal.
struct Acquisition {
    goal: Goal,
    constraints: Vec<Model>,
    cost: Option<(Model, f64)>,
}

impl Acquisition {
    /// `ln EHVI` (or `ln EI` of the scalarization) `+ Σ ln PoF − γ E[ln
    /// cost]` at a canonical unit point.
    fn value(&self, u: &[f64]) -> f64 {
        let mut total = 0.0;
        match &self.goal {
            Goal::Ehvi { objectives, boxes } => {
                let (means, stds): (Vec<f64>, Vec<f64>) =
                    objectives.iter().map(|m| m.predict_user(u)).unzip();
                total += log_expected_hypervolume_improvement(boxes, &means, &stds);
            }
            Goal::Scalarized { model, incumbent } => {
                let (m, s) = model.predict(u);
                total += log_expected_improvement(m, s, *incumbent);
            }
            Goal::Feasibility => {}
        }
        for model in &self.constraints {
            let (m, s) = model.predict(u);
            total += log_probability_below(m, s, model.standardize(0.0));
        }
        if let Some((model, weight)) = &self.cost {
            let (m, _) = model.predict(u);
            total -= weight * (model.mean + model.scale * m);
        }
        total
    }
}

/// The ask/tell multi-objective Bayesian optimizer. Every objective is
/// minimized; the result is the non-dominated set of the feasible
/// evaluations ([`MultiOptimizer::pareto_front`]).
///
/// ```
/// use bayesopt::{MultiEvaluation, MultiOptimizer, MultiSettings, Settings, Space};
///
/// let space = Space::builder().real("x", 0.0, 1.0).integer("n", 1, 4).build()?;
/// let settings = Settings { candidates: 200, ..Settings::default() };
/// let multi = MultiSettings { objectives: 2, reference_point: Some(vec![2.0, 2.0]), ..MultiSettings::default() };
/// let mut optimizer = MultiOptimizer::new(space, settings, multi, 7)?;
/// for _ in 0..8 {
///     let candidate = optimizer.ask()?;
///     let v = candidate.to_f64();
///     let objectives = vec![v[0], (1.0 - v[0]).powi(2) + 0.1 * v[1]];
///     optimizer.tell(candidate, MultiEvaluation::unconstrained(objectives))?;
/// }
/// assert!(!optimizer.pareto_front().is_empty());
/// assert!(optimizer.hypervolume(&[2.0, 2.0])? > 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone)]
pub struct MultiOptimizer {
    space: Space,
    settings: Settings,
    multi: MultiSettings,
    seed: u64,
    records: Vec<MultiRecord>,
    pending: Option<Candidate>,
    /// The initial design in canonical unit coordinates.
    design: Vec<Vec<f64>>,
}

impl MultiOptimizer {
    /// A fresh optimizer. Deterministic given `seed`; its initial design
    /// is the single-objective optimizer's for the same space, settings
    /// and seed.
    pub fn new(
        space: Space,
        settings: Settings,
        multi: MultiSettings,
        seed: u64,
    ) -> Result<MultiOptimizer, BoError> {
        space.validate()?;
        settings.validate()?;
        multi.validate()?;
        let design = initial_design(&space, &settings, seed);
        Ok(MultiOptimizer {
            space,
            settings,
            multi,
            seed,
            records: Vec::new(),
            pending: None,
            design,
        })
    }

    /// Rebuilds an optimizer from a history, validating every record.
    pub fn from_history(history: MultiHistory) -> Result<MultiOptimizer, BoError> {
        if history.format != MULTI_HISTORY_FORMAT {
            return Err(BoError::HistoryFormat {
                found: history.format,
                expected: MULTI_HISTORY_FORMAT,
            });
        }
        let mut optimizer =
            MultiOptimizer::new(history.space, history.settings, history.multi, history.seed)?;
        for (index, record) in history.records.into_iter().enumerate() {
            optimizer
                .tell(record.candidate, record.evaluation)
                .map_err(|e| BoError::HistoryRecord {
                    index,
                    reason: e.to_string(),
                })?;
        }
        Ok(optimizer)
    }

    /// The full history, for saving.
    pub fn history(&self) -> MultiHistory {
        MultiHistory {
            format: MULTI_HISTORY_FORMAT,
            space: self.space.clone(),
            settings: self.settings.clone(),
            multi: self.multi.clone(),
            seed: self.seed,
            records: self.records.clone(),
        }
    }

    /// The evaluations told so far.
    pub fn records(&self) -> &[MultiRecord] {
        &self.records
    }

    /// The search space.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// The settings shared with the single-objective optimizer.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The multi-objective settings.
    pub fn multi_settings(&self) -> &MultiSettings {
        &self.multi
    }

    /// The indices (into [`MultiOptimizer::records`]) of the feasible
    /// evaluations that no other feasible evaluation dominates, by their
    /// observed values; of identical values only the first is kept.
    pub fn pareto_indices(&self) -> Vec<usize> {
        let feasible: Vec<(usize, &Vec<f64>)> = self
            .records
            .iter()
            .enumerate()
            .filter(|(_, r)| r.evaluation.is_feasible())
            .filter_map(|(i, r)| r.evaluation.objectives.as_ref().map(|o| (i, o)))
            .collect();
        let values: Vec<Vec<f64>> = feasible.iter().map(|(_, o)| (*o).clone()).collect();
        non_dominated(&values)
            .into_iter()
            .map(|k| feasible[k].0)
            .collect()
    }

    /// The non-dominated feasible evaluations ([`MultiOptimizer::pareto_indices`]).
    pub fn pareto_front(&self) -> Vec<&MultiRecord> {
        self.pareto_indices()
            .into_iter()
            .map(|i| &self.records[i])
            .collect()
    }

    /// The hypervolume that the feasible evaluations dominate below
    /// `reference` (0 before any).
    pub fn hypervolume(&self, reference: &[f64]) -> Result<f64, ParetoError> {
        let front: Vec<Vec<f64>> = self
            .pareto_front()
            .iter()
            .filter_map(|r| r.evaluation.objectives.clone())
            .collect();
        hypervolume(&front, reference)
    }

    /// The hypervolume below `reference` of the feasible evaluations after
    /// each evaluation: entry `i` covers records `0..=i` (for a plot of
    /// hypervolume over evaluations).
    pub fn hypervolume_trace(&self, reference: &[f64]) -> Result<Vec<f64>, ParetoError> {
        let mut front: Vec<Vec<f64>> = Vec::new();
        let mut trace = Vec::with_capacity(self.records.len());
        let mut current = hypervolume(&front, reference)?;
        for r in &self.records {
            if let Some(o) = r
                .evaluation
                .objectives
                .as_ref()
                .filter(|_| r.evaluation.is_feasible())
            {
                front.push(o.clone());
                let kept = non_dominated(&front);
                front = kept.into_iter().map(|i| front[i].clone()).collect();
                current = hypervolume(&front, reference)?;
            }
            trace.push(current);
        }
        Ok(trace)
    }

    /// A manual candidate (a baseline, say) from user values, validated
    /// against the space and its known constraints.
    pub fn candidate(&self, values: &[f64]) -> Result<Candidate, BoError> {
        self.space.check(values)?;
        Ok(make_candidate(
            &self.space,
            values,
            Proposal {
                source: ProposalSource::Manual,
                iteration: self.records.len(),
                log_acquisition: None,
                models: None,
                note: None,
            },
        ))
    }

    /// Records an evaluation. The candidate must lie in the space and
    /// satisfy the known constraints; the evaluation must have one finite
    /// value per objective (or none, when it failed) and per black-box
    /// constraint. Otherwise nothing is recorded and the error names the
    /// offending value. Any pending proposal is dropped.
    pub fn tell(
        &mut self,
        candidate: Candidate,
        evaluation: MultiEvaluation,
    ) -> Result<(), BoError> {
        self.space.check(&candidate.to_f64())?;
        if let Some(objectives) = &evaluation.objectives {
            if objectives.len() != self.multi.objectives {
                return Err(BoError::ObjectiveCount {
                    expected: self.multi.objectives,
                    found: objectives.len(),
                });
            }
            if let Some((index, &value)) =
                objectives.iter().enumerate().find(|(_, v)| !v.is_finite())
            {
                return Err(BoError::NonFiniteObjectiveValue { index, value });
            }
        }
        check_constraints(&evaluation.constraints, self.settings.black_box_constraints)?;
        self.pending = None;
        self.records.push(MultiRecord {
            candidate,
            evaluation,
        });
        Ok(())
    }

    /// The next point to evaluate. Calling `ask` again before `tell`
    /// returns the same candidate.
    pub fn ask(&mut self) -> Result<Candidate, BoError> {
        if let Some(pending) = &self.pending {
            return Ok(pending.clone());
        }
        let iteration = self.records.len();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(iteration as u64);
        let observed = self
            .searcher()
            .observed_units(self.records.iter().map(|r| &r.candidate));
        let with_objectives = self
            .records
            .iter()
            .filter(|r| r.evaluation.objectives.is_some())
            .count();
        let initial = self.settings.initial_points_for(self.space.dim());
        let candidate = if iteration < initial || with_objectives < 2 {
            self.searcher()
                .design_candidate(&self.design, &observed, iteration, &mut rng)?
        } else {
            self.model_candidate(&observed, iteration, &mut rng)?
        };
        self.pending = Some(candidate.clone());
        Ok(candidate)
    }

    fn searcher(&self) -> Searcher<'_> {
        Searcher {
            space: &self.space,
            settings: &self.settings,
        }
    }

    /// The warm start: the models of the most recent acquisition proposal.
    fn warm_start(&self) -> Option<&FittedModels> {
        self.records
            .iter()
            .rev()
            .find_map(|r| r.candidate.proposal.models.as_ref())
    }

    /// Fits the models and maximizes the acquisition.
    fn model_candidate(
        &self,
        observed: &[Vec<f64>],
        iteration: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<Candidate, BoError> {
        let searcher = self.searcher();
        match self.fit_acquisition(observed, rng) {
            Ok((acquisition, models, anchors)) => {
                let (u, value) =
                    searcher.maximize(&|u| acquisition.value(u), &anchors, observed, rng)?;
                Ok(make_candidate(
                    &self.space,
                    &self.space.from_unit(&u),
                    Proposal {
                        source: ProposalSource::Acquisition,
                        iteration,
                        log_acquisition: Some(value),
                        models: Some(models),
                        note: None,
                    },
                ))
            }
            Err(e) => {
                let u = searcher.random_untried(observed, rng)?;
                Ok(make_candidate(
                    &self.space,
                    &self.space.from_unit(&u),
                    Proposal {
                        source: ProposalSource::Random,
                        iteration,
                        log_acquisition: None,
                        models: None,
                        note: Some(format!("model fit failed: {e}")),
                    },
                ))
            }
        }
    }

    /// Whether some member of a group of records is feasible.
    fn group_feasible(&self, members: &[usize]) -> bool {
        members
            .iter()
            .any(|&i| self.records[i].evaluation.is_feasible())
    }

    /// The models, the acquisition and the anchors of its local
    /// candidates (indices of observed points).
    fn fit_acquisition(
        &self,
        observed: &[Vec<f64>],
        rng: &mut ChaCha8Rng,
    ) -> Result<(Acquisition, FittedModels, Vec<usize>), FitError> {
        let searcher = self.searcher();
        let groups = merge_duplicates(observed, self.settings.duplicate_tolerance);
        let warm = self.warm_start();
        let mut models = FittedModels {
            objective: None,
            objectives: Vec::new(),
            constraints: Vec::new(),
            success: None,
            cost: None,
        };
        let (goal, anchors) = match self.multi.acquisition {
            MultiAcquisition::Ehvi => {
                let mut objectives = Vec::with_capacity(self.multi.objectives);
                for k in 0..self.multi.objectives {
                    let (inputs, values) =
                        group_means_where_known(&groups, &self.records, &|r: &MultiRecord| {
                            r.evaluation.objectives.as_ref().map(|o| o[k])
                        });
                    let model = searcher.fit_model(
                        &inputs,
                        &values,
                        warm.and_then(|w| w.objectives.get(k)),
                        rng,
                    )?;
                    models.objectives.push(model.hyper.clone());
                    objectives.push(model);
                }
                // The front of the posterior means at the feasible points.
                let means: Vec<Vec<f64>> = groups
                    .iter()
                    .filter(|(_, members)| self.group_feasible(members))
                    .map(|(u, _)| objectives.iter().map(|m| m.predict_user(u).0).collect())
                    .collect();
                let front: Vec<Vec<f64>> = non_dominated(&means)
                    .into_iter()
                    .map(|i| means[i].clone())
                    .collect();
                let goal = match self.reference_for(&front) {
                    Some(reference) => Goal::Ehvi {
                        objectives,
                        boxes: NonDominatedBoxes::new(&front, &reference)?,
                    },
                    None => Goal::Feasibility,
                };
                (goal, self.front_anchors())
            }
            MultiAcquisition::ParEgo => self.fit_scalarized(&groups, warm, &mut models, rng)?,
        };
        let feasibility = searcher.fit_feasibility(&groups, &self.records, warm, rng)?;
        models.constraints = feasibility.constraint_hypers;
        models.success = feasibility.success;
        let mut cost = None;
        if self.settings.cost_exponent > 0.0 {
            let (cost_inputs, log_costs) =
                group_means_where_known(&groups, &self.records, &|r: &MultiRecord| {
                    r.evaluation
                        .cost
                        .filter(|c| c.is_finite() && *c > 0.0)
                        .map(f64::ln)
                });
            if cost_inputs.len() >= 2 {
                let model = searcher.fit_model(
                    &cost_inputs,
                    &log_costs,
                    warm.and_then(|w| w.cost.as_ref()),
                    rng,
                )?;
                models.cost = Some(model.hyper.clone());
                cost = Some((model, self.settings.cost_exponent));
            }
        }
        Ok((
            Acquisition {
                goal,
                constraints: feasibility.models,
                cost,
            },
            models,
            anchors,
        ))
    }

    /// The configured reference point, or one inferred from `front` (its
    /// worst value per objective plus 10 % of its range, or of the value's
    /// magnitude, at least 1, when the range is zero); `None` for an empty
    /// front without a configured point.
    fn reference_for(&self, front: &[Vec<f64>]) -> Option<Vec<f64>> {
        if let Some(r) = &self.multi.reference_point {
            return Some(r.clone());
        }
        if front.is_empty() {
            return None;
        }
        Some(
            (0..self.multi.objectives)
                .map(|j| {
                    let worst = front.iter().map(|p| p[j]).fold(f64::NEG_INFINITY, f64::max);
                    let best = front.iter().map(|p| p[j]).fold(f64::INFINITY, f64::min);
                    let range = worst - best;
                    let range = if range > 1e-12 * worst.abs().max(1.0) {
                        range
                    } else {
                        worst.abs().max(1.0)
                    };
                    worst + 0.1 * range
                })
                .collect(),
        )
    }

    /// The reference point a proposal would use now: the configured one,
    /// or the one inferred from the observed feasible front.
    pub fn reference_point(&self) -> Option<Vec<f64>> {
        let front: Vec<Vec<f64>> = self
            .pareto_front()
            .iter()
            .filter_map(|r| r.evaluation.objectives.clone())
            .collect();
        self.reference_for(&front)
    }

    /// Up to [`MAX_ANCHORS`] points of the observed feasible front, evenly
    /// spaced along the first objective.
    fn front_anchors(&self) -> Vec<usize> {
        let mut front = self.pareto_indices();
        let first = |i: usize| {
            self.records[i]
                .evaluation
                .objectives
                .as_ref()
                .map_or(f64::INFINITY, |o| o[0])
        };
        front.sort_by(|a, b| first(*a).total_cmp(&first(*b)));
        if front.len() <= MAX_ANCHORS {
            return front;
        }
        let last = front.len() - 1;
        (0..MAX_ANCHORS)
            .map(|k| front[k * last / (MAX_ANCHORS - 1)])
            .collect()
    }

    /// ParEGO: draws simplex weights, scalarizes the normalized observed
    /// objectives by the augmented Chebyshev function and fits one GP to
    /// them; the anchors are the five best feasible scalarized points.
    fn fit_scalarized(
        &self,
        groups: &[(Vec<f64>, Vec<usize>)],
        warm: Option<&FittedModels>,
        models: &mut FittedModels,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Goal, Vec<usize>), FitError> {
        let m = self.multi.objectives;
        // Uniform on the simplex: normalized standard exponentials (drawn
        // also with fixed weights, so that the stream of random numbers
        // and with it the rest of the proposal is the same either way).
        let drawn: Vec<f64> = (0..m).map(|_| -(1.0 - rng.random::<f64>()).ln()).collect();
        let raw = self.multi.fixed_weights.clone().unwrap_or(drawn);
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let known: Vec<&Vec<f64>> = self
            .records
            .iter()
            .filter_map(|r| r.evaluation.objectives.as_ref())
            .collect();
        let (lo, hi): (Vec<f64>, Vec<f64>) = (0..m)
            .map(|j| {
                let lo = known.iter().map(|o| o[j]).fold(f64::INFINITY, f64::min);
                let hi = known.iter().map(|o| o[j]).fold(f64::NEG_INFINITY, f64::max);
                (lo, hi)
            })
            .unzip();
        let rho = self.multi.parego_rho;
        let scalarize = |o: &[f64]| -> f64 {
            let mut worst = f64::NEG_INFINITY;
            let mut sum = 0.0;
            for j in 0..m {
                let range = hi[j] - lo[j];
                let f = if range > 0.0 {
                    (o[j] - lo[j]) / range
                } else {
                    0.0
                };
                worst = worst.max(weights[j] * f);
                sum += weights[j] * f;
            }
            worst + rho * sum
        };
        let (inputs, values) =
            group_means_where_known(groups, &self.records, &|r: &MultiRecord| {
                r.evaluation.objectives.as_deref().map(scalarize)
            });
        let model = self.searcher().fit_model(
            &inputs,
            &values,
            warm.and_then(|w| w.objective.as_ref()),
            rng,
        )?;
        models.objective = Some(model.hyper.clone());
        let incumbent = groups
            .iter()
            .filter(|(_, members)| self.group_feasible(members))
            .map(|(u, _)| model.predict(u).0)
            .min_by(f64::total_cmp);
        let mut anchors: Vec<(f64, usize)> = self
            .records
            .iter()
            .enumerate()
            .filter(|(_, r)| r.evaluation.is_feasible())
            .filter_map(|(i, r)| {
                r.evaluation
                    .objectives
                    .as_deref()
                    .map(|o| (scalarize(o), i))
            })
            .collect();
        anchors.sort_by(|a, b| a.0.total_cmp(&b.0));
        anchors.truncate(5);
        let goal = match incumbent {
            Some(incumbent) => Goal::Scalarized { model, incumbent },
            None => Goal::Feasibility,
        };
        Ok((goal, anchors.into_iter().map(|(_, i)| i).collect()))
    }
}

/// Why the models of a proposal could not be built (the proposal then
/// falls back to a random point, with the reason in its note).
#[derive(Debug, thiserror::Error)]
enum FitError {
    #[error(transparent)]
    Gp(#[from] GpError),
    #[error(transparent)]
    Pareto(#[from] ParetoError),
}
