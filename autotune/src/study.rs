//! `tuner study`: the evidence a user needs before trusting a tuned ξ. For
//! each of k seeds, one default tuning run (its own optimizer seed and its
//! own training and selection movements) and its validation on the held-out
//! sets, paper-style and human-like; then one table, one figure of the
//! spread and a one-line verdict against the targets.
//!
//! This module holds the study's numbers and its report; the command that
//! runs the tuning runs and validations is `tuner study` (`cli/study.rs`).
//!
//! # The study folder
//! - `seed-<s>/tune/`: the tuning run of seed `s`;
//! - `seed-<s>/validate-<set>/`: its validation on held-out set `<set>`;
//! - `ceiling-<set>/`: a tuning run on held-out set `<set>` itself (its
//!   in-sample ceiling, [`CeilingResult`]);
//! - `study.json` ([`StudyReport`]), `study.md`, `study.html` and
//!   `figures/spread.svg`, rendered by [`render`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::format::opt;
use crate::report::blocks::{Block, Figure, to_html, to_markdown};
use crate::svg::FigureError;
use crate::validation::{OBJECTIVE_ROW, ValidationError, ValidationReport};
use crate::xi::Xi;

/// Version of the `study.json` layout.
pub const STUDY_VERSION: u32 = 1;

/// Default number of seeds.
pub const DEFAULT_SEEDS: usize = 5;

/// The spread figure, relative to the study folder.
pub const SPREAD_FIGURE: &str = "figures/spread.svg";

/// What "tuning helps" means, per seed and held-out set.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Targets {
    /// Smallest improvement of J (%).
    pub min_improvement_percent: f64,
    /// Largest one-tailed p of the paired test of J_j.
    pub max_p: f64,
    /// Smallest share of movements on which tuned J_j is below base J_j.
    pub min_better_share: f64,
}

impl Default for Targets {
    fn default() -> Targets {
        Targets {
            min_improvement_percent: 14.0,
            max_p: 0.05,
            min_better_share: 0.6,
        }
    }
}

/// One validation of one seed's tuned ξ on one held-out set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeldOutResult {
    /// The held-out set's name (`paper`, `human`).
    pub set: String,
    /// The validation's results folder, relative to the study folder.
    pub folder: String,
    /// Movements in the set.
    pub movements: usize,
    /// J of the base ξ (≈ 1 with per-movement normalization).
    pub base_objective: Option<f64>,
    /// J of the tuned ξ.
    pub tuned_objective: Option<f64>,
    /// `100 · (base − tuned) / base`.
    pub improvement_percent: Option<f64>,
    /// One-tailed p of the paired t-test of J_j (tuned better).
    pub paired_p: Option<f64>,
    /// Movements with both J_j, and with tuned J_j below base J_j.
    pub compared: usize,
    /// Movements on which tuned is better.
    pub better: usize,
    /// Share of the set's gain `Σ_j (ln J_j base − ln J_j tuned)` (the units
    /// J aggregates) carried by the three movements with the largest gains
    /// (`None` without a gain).
    pub top3_gain_share: Option<f64>,
    /// Share of the positive gains (those of the movements the tuned ξ
    /// improves) carried by the same three movements (`None`: none
    /// improved). Unlike the net share it stays meaningful when gains and
    /// losses nearly cancel.
    pub top3_positive_gain_share: Option<f64>,
    /// Movements with a collision, base and tuned.
    pub collisions: [usize; 2],
    /// Movements with a sphere centre closer than `r_cs`, base and tuned.
    pub radius_violations: [usize; 2],
    /// Samples with a failed solve, base and tuned.
    pub failed_solves: [usize; 2],
    /// Smallest sphere-surface clearance (m), base and tuned.
    pub min_clearance: [f64; 2],
    /// Closest approach (m), base and tuned: the smallest clearance of the
    /// movements that came closer to an obstacle than they started
    /// ([`crate::objective::closest_approach`]); what the clearance margin bounds.
    pub closest_approach: [Option<f64>; 2],
    /// Share of time within 5 cm of an obstacle (%), base and tuned.
    pub near_5cm_percent: [f64; 2],
    /// Whether every target holds.
    pub meets_targets: bool,
    /// The targets missed, in words.
    pub missed: Vec<String>,
    /// The 1-minute load average when the validation's rollouts started
    /// and ended (`None`: not recorded, as in studies written before it).
    #[serde(default)]
    pub load_average: Option<[f64; 2]>,
    /// The machine's logical CPUs.
    #[serde(default)]
    pub cpus: Option<usize>,
    /// CPUs other processes kept busy on average during the validation's
    /// rollouts (`None`: not measured).
    #[serde(default)]
    pub other_work_cpus: Option<f64>,
}

/// One seed: its tuning run and its validations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    /// The seed (optimizer and movement sets).
    pub seed: u64,
    /// The tuning run's folder, relative to the study folder.
    pub tune_folder: String,
    /// The tuned ξ.
    pub tuned_xi: Option<Xi>,
    /// Its evaluation index (0: the selection kept the initial ξ).
    pub chosen_index: Option<usize>,
    /// Why the selection chose it.
    pub selection_reason: Option<String>,
    /// J of the initial and of the chosen ξ on the training set.
    pub training_objective: [Option<f64>; 2],
    /// The chosen ξ's [`crate::objective::closest_approach`] on its training movements (m).
    pub training_closest_approach: Option<f64>,
    /// Wall time of the tuning run (s).
    pub tune_wall_s: f64,
    /// The held-out validations.
    pub held_out: Vec<HeldOutResult>,
}

/// The in-sample ceiling on one held-out set: the best J that the same
/// search finds when it tunes on that set itself (no selection step). A
/// seed's held-out gain against it says how much of the possible gain the
/// seed's run found; the ceiling itself says how much this search space
/// allows on that kind of input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CeilingResult {
    /// The held-out set's name (`paper`, `human`).
    pub set: String,
    /// The tuning run, relative to the study folder.
    pub folder: String,
    /// Evaluations of the tuning run (its budget plus the initial ξ).
    pub evaluations: usize,
    /// J on the held-out set of the initial ξ (the baseline) and of the best
    /// ξ found.
    pub objective: [Option<f64>; 2],
    /// The best ξ found.
    pub xi: Option<Xi>,
}

impl CeilingResult {
    /// How much lower the best ξ's J is than the baseline's (%).
    pub fn gain_percent(&self) -> Option<f64> {
        gain_percent(self.objective)
    }
}

/// The content of `study.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyReport {
    /// [`STUDY_VERSION`].
    pub version: u32,
    /// UTC time, `YYYYmmddTHHMMSSZ`.
    pub created_utc: String,
    /// The targets.
    pub targets: Targets,
    /// The parameters the runs tuned, comma-separated (empty in a study
    /// written before `tune --tune` existed: the paper's seven).
    #[serde(default)]
    pub tuned: String,
    /// Per seed.
    pub seeds: Vec<SeedResult>,
    /// The in-sample ceiling per held-out set (empty when the study ran
    /// none).
    #[serde(default)]
    pub ceiling: Vec<CeilingResult>,
    /// Seed × held-out set pairs that meet every target, and all pairs.
    pub passed: [usize; 2],
    /// The verdict in one line.
    pub verdict: String,
    /// The command that ran the study.
    pub command_line: Vec<String>,
    /// Wall time of the whole study (s).
    pub wall_s: f64,
}

/// A seed's in-sample gain (%): how much lower the chosen ξ's J is than the
/// initial ξ's on the training movements the optimizer searched on. The
/// held-out gain is what of it carries over.
pub fn in_sample_gain_percent(seed: &SeedResult) -> Option<f64> {
    gain_percent(seed.training_objective)
}

/// How much lower the second J is than the first (%).
fn gain_percent([initial, later]: [Option<f64>; 2]) -> Option<f64> {
    let (initial, later) = (initial?, later?);
    (initial > 0.0).then(|| 100.0 * (1.0 - later / initial))
}

/// One line per held-out set: its ceiling beside the seeds' gains there,
/// e.g. `ceiling paper: J 0.899 (+10.1 %) tuning on the set itself (51
/// evaluations); the seeds found +1.9 % to +5.3 % there (19-52 % of it)`.
pub fn ceiling_lines(report: &StudyReport) -> Vec<String> {
    report
        .ceiling
        .iter()
        .map(|c| {
            let gains: Vec<f64> = report
                .seeds
                .iter()
                .flat_map(|s| &s.held_out)
                .filter(|h| h.set == c.set)
                .filter_map(|h| h.improvement_percent)
                .collect();
            let (lo, hi) = gains
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                });
            let seeds = if gains.is_empty() {
                String::new()
            } else {
                let share = c
                    .gain_percent()
                    .filter(|g| *g > 0.0)
                    .map_or(String::new(), |g| {
                        format!(
                            " ({:.0} % to {:.0} % of it)",
                            100.0 * lo / g,
                            100.0 * hi / g
                        )
                    });
                format!("; the seeds' held-out gains there: {lo:+.1} % to {hi:+.1} %{share}")
            };
            format!(
                "ceiling {}: J {} ({}) tuning on the held-out set itself ({} evaluations){seeds}",
                c.set,
                opt(c.objective[1]),
                c.gain_percent()
                    .map_or("-".into(), |g| format!("{g:+.1} %")),
                c.evaluations,
            )
        })
        .collect()
}

/// The numbers of one validation report, checked against `targets`.
pub fn held_out_result(
    set: &str,
    folder: &str,
    report: &ValidationReport,
    targets: &Targets,
) -> HeldOutResult {
    let o = &report.objective;
    let j_row = report.comparison.iter().find(|c| c.name == OBJECTIVE_ROW);
    let paired_p = j_row
        .and_then(|r| r.paired.as_ref())
        .map(|t| t.p_one_tailed);
    let pairs = report.objective_pairs();
    let better = pairs.iter().filter(|(b, t)| t < b).count();
    let mut gains: Vec<f64> = pairs.iter().map(|(b, t)| b.ln() - t.ln()).collect();
    let total: f64 = gains.iter().sum();
    gains.sort_by(|a, b| b.total_cmp(a));
    let top3: f64 = gains.iter().take(3).filter(|g| **g > 0.0).sum();
    let top3_gain_share = (total > 0.0).then(|| top3 / total);
    let positive: f64 = gains.iter().filter(|g| **g > 0.0).sum();
    let top3_positive_gain_share = (positive > 0.0).then(|| top3 / positive);
    let near = |s: &crate::validation::SetResult| {
        s.safety
            .clearance_profile
            .iter()
            .find(|c| (c.threshold - 0.05).abs() < 1e-12)
            .map_or(f64::NAN, |c| c.percent_of_time)
    };
    let (b, t) = (&report.base.safety, &report.tuned.safety);
    let mut missed = Vec::new();
    match o.improvement_percent {
        Some(i) if i >= targets.min_improvement_percent => {}
        Some(i) => missed.push(format!(
            "J improved {i:.1} % < {} %",
            targets.min_improvement_percent
        )),
        None => missed.push("no J".into()),
    }
    match paired_p {
        Some(p) if p < targets.max_p => {}
        Some(p) => missed.push(format!("paired p = {p:.3} ≥ {}", targets.max_p)),
        None => missed.push("no paired test".into()),
    }
    let share = if pairs.is_empty() {
        0.0
    } else {
        better as f64 / pairs.len() as f64
    };
    if share < targets.min_better_share {
        missed.push(format!(
            "better on {:.0} % of movements < {:.0} %",
            100.0 * share,
            100.0 * targets.min_better_share
        ));
    }
    if t.collision_movements > 0 {
        missed.push(format!("{} collisions", t.collision_movements));
    }
    if t.radius_violation_movements > 0 {
        missed.push(format!(
            "{} radius violations",
            t.radius_violation_movements
        ));
    }
    if t.failed_solves > 0 {
        missed.push(format!("{} failed solves", t.failed_solves));
    }
    HeldOutResult {
        set: set.to_owned(),
        folder: folder.to_owned(),
        movements: report.base.movements.len(),
        base_objective: o.base,
        tuned_objective: o.tuned,
        improvement_percent: o.improvement_percent,
        paired_p,
        compared: pairs.len(),
        better,
        top3_gain_share,
        top3_positive_gain_share,
        collisions: [b.collision_movements, t.collision_movements],
        radius_violations: [b.radius_violation_movements, t.radius_violation_movements],
        failed_solves: [b.failed_solves, t.failed_solves],
        min_clearance: [b.min_clearance, t.min_clearance],
        closest_approach: [
            crate::objective::closest_approach(report.base.movements.iter().map(|m| &m.summary)),
            crate::objective::closest_approach(report.tuned.movements.iter().map(|m| &m.summary)),
        ],
        near_5cm_percent: [near(&report.base), near(&report.tuned)],
        meets_targets: missed.is_empty(),
        missed,
        load_average: report.reproducibility.load_average,
        other_work_cpus: report.reproducibility.other_work_cpus,
        cpus: Some(
            report
                .reproducibility
                .logical_cpus
                .unwrap_or(report.reproducibility.available_parallelism),
        ),
    }
}

/// The machine's load during the study's validations, in words, with a
/// caveat when other work was running during some of them (other
/// processes kept at least [`crate::report::OTHER_WORK_SHARE`] of the CPUs
/// busy, or, where that was not measured, a load average of at least half
/// the CPUs as a validation started): t_C and the solve times, and with
/// them J, then read higher than on an idle machine. `None` when no
/// validation recorded its load.
pub fn load_line(report: &StudyReport) -> Option<String> {
    let held_out: Vec<&HeldOutResult> = report.seeds.iter().flat_map(|s| &s.held_out).collect();
    let loads: Vec<[f64; 2]> = held_out.iter().filter_map(|h| h.load_average).collect();
    if loads.is_empty() {
        return None;
    }
    let cpus = held_out
        .iter()
        .filter_map(|h| h.cpus)
        .max()
        .unwrap_or(1)
        .max(1);
    let range = |values: &mut dyn Iterator<Item = f64>| {
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
    };
    let (lo, hi) = range(&mut loads.iter().flatten().copied());
    let other: Vec<f64> = held_out.iter().filter_map(|h| h.other_work_cpus).collect();
    let (measured, busy) = if other.len() == held_out.len() {
        let (other_lo, other_hi) = range(&mut other.iter().copied());
        (
            format!(
                "other processes kept {other_lo:.2} to {other_hi:.2} of the {cpus} CPUs busy on average during the {} validations (1-minute load average {lo:.2} to {hi:.2}, the study's own nodes included)",
                other.len()
            ),
            other
                .iter()
                .filter(|&&o| crate::report::other_work_was_running(o, cpus))
                .count(),
        )
    } else {
        (
            format!(
                "1-minute load average {lo:.2} to {hi:.2} during the {} validations (their own nodes included), on {cpus} CPUs",
                loads.len()
            ),
            loads
                .iter()
                .filter(|[start, _]| *start >= 0.5 * cpus as f64)
                .count(),
        )
    };
    Some(format!(
        "machine load: {measured}{}",
        if busy > 0 {
            format!(
                "; other work was running during {busy} of them, so their t_C, solve times and deadline misses read higher than on an idle machine"
            )
        } else {
            String::new()
        }
    ))
}

/// The verdict line and the pass counts of a study.
pub fn verdict(seeds: &[SeedResult], targets: &Targets) -> ([usize; 2], String) {
    let all: Vec<&HeldOutResult> = seeds.iter().flat_map(|s| &s.held_out).collect();
    let passed = all.iter().filter(|h| h.meets_targets).count();
    let improvements: Vec<f64> = all.iter().filter_map(|h| h.improvement_percent).collect();
    let (lo, hi) = improvements
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let unsafe_runs = all
        .iter()
        .filter(|h| h.collisions[1] + h.radius_violations[1] + h.failed_solves[1] > 0)
        .count();
    let range = if improvements.is_empty() {
        "no J".to_owned()
    } else {
        format!("J improved {lo:.1} % to {hi:.1} %")
    };
    let sets = seeds.first().map_or(0, |s| s.held_out.len());
    let runs = format!(
        "{} validation{} ({} seed{} × {sets} held-out set{})",
        all.len(),
        if all.len() == 1 { "" } else { "s" },
        seeds.len(),
        if seeds.len() == 1 { "" } else { "s" },
        if sets == 1 { "" } else { "s" },
    );
    let line = if passed == all.len() && !all.is_empty() {
        format!(
            "Tuning helps: every one of {runs} meets every target ({range}; ≥ {} %, paired p < {}, better on ≥ {:.0} % of movements, no collision, radius violation or failed solve).",
            targets.min_improvement_percent,
            targets.max_p,
            100.0 * targets.min_better_share
        )
    } else {
        format!(
            "Tuning does not reliably help: {passed} of {runs} meet every target ({range}; {unsafe_runs} with a collision, radius violation or failed solve)."
        )
    };
    ([passed, all.len()], line)
}

fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |m| format!("{:.1}", 1e3 * m))
}

fn p_text(p: Option<f64>) -> String {
    p.map_or("-".into(), crate::format::p_value)
}

/// The spread figure: J improvement and the share of movements improved,
/// per seed and held-out set, against the targets.
pub fn spread_svg(report: &StudyReport) -> Result<String, FigureError> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| FigureError(e.to_string());
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 380)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let (left, right) = root.split_horizontally(450);
        let sets = ["paper", "human"];
        let colours = [RGBColor(31, 119, 180), RGBColor(230, 110, 20)];
        let n = report.seeds.len().max(1) as f64;
        let panels: [(&str, f64, f64, f64); 2] = [
            (
                "J improvement on held-out sets (%)",
                -40.0,
                60.0,
                report.targets.min_improvement_percent,
            ),
            (
                "movements with tuned J_j below base (%)",
                0.0,
                100.0,
                100.0 * report.targets.min_better_share,
            ),
        ];
        for (panel, area) in [left, right].iter().enumerate() {
            let (caption, mut lo, mut hi, target) = panels[panel];
            let value = |h: &HeldOutResult| -> Option<f64> {
                if panel == 0 {
                    h.improvement_percent
                } else if h.compared > 0 {
                    Some(100.0 * h.better as f64 / h.compared as f64)
                } else {
                    None
                }
            };
            for s in &report.seeds {
                for h in &s.held_out {
                    if let Some(v) = value(h) {
                        lo = lo.min(v - 5.0);
                        hi = hi.max(v + 5.0);
                    }
                }
            }
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(-0.5..n - 0.5, lo..hi)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_labels(report.seeds.len().max(1))
                .x_label_formatter(&|x| {
                    let i = x.round();
                    report
                        .seeds
                        .get(i as usize)
                        .filter(|_| (x - i).abs() < 1e-6)
                        .map_or(String::new(), |s| format!("seed {}", s.seed))
                })
                .y_desc(if panel == 0 { "%" } else { "% of movements" })
                .draw()
                .map_err(|e| err(&e))?;
            chart
                .draw_series(LineSeries::new(
                    [(-0.5, target), (n - 0.5, target)],
                    BLACK.mix(0.6).stroke_width(1),
                ))
                .map_err(|e| err(&e))?
                .label("target")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.6)));
            for (k, set) in sets.iter().enumerate() {
                let offset = if k == 0 { -0.12 } else { 0.12 };
                let points: Vec<(f64, f64, bool)> = report
                    .seeds
                    .iter()
                    .enumerate()
                    .filter_map(|(i, s)| {
                        let h = s.held_out.iter().find(|h| h.set == *set)?;
                        Some((i as f64 + offset, value(h)?, h.meets_targets))
                    })
                    .collect();
                let colour = colours[k];
                chart
                    .draw_series(points.iter().map(|&(x, y, ok)| {
                        let style = if ok {
                            colour.filled()
                        } else {
                            colour.stroke_width(2)
                        };
                        Circle::new((x, y), 6, style)
                    }))
                    .map_err(|e| err(&e))?
                    .label(format!("held-out {set} (hollow: a target missed)"))
                    .legend(move |(x, y)| Circle::new((x + 8, y), 5, colour.filled()));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

fn document(report: &StudyReport, figure: Figure) -> Vec<Block> {
    let mut doc = vec![Block::Heading(1, "Tuning study".into())];
    doc.push(Block::Paragraph(report.verdict.clone()));
    if let Some(line) = load_line(report) {
        doc.push(Block::Paragraph(format!(
            "{}{}.",
            line[..1].to_uppercase(),
            &line[1..]
        )));
    }
    doc.push(Block::Paragraph(format!(
        "Created {} UTC, {} seeds, {:.0} s in all. Each seed tunes with its own optimizer seed and its own training and selection movements, then validates the chosen ξ against the paper's hand-tuned baseline on the same held-out sets (50 paper-style and 50 human-like movements, never seen in tuning). J is normalized per movement by the baseline, so J(base) ≈ 1. Targets per seed and set: J improved ≥ {} %, paired one-tailed p < {}, tuned better on ≥ {:.0} % of movements, and no collision, radius violation or failed solve.",
        report.created_utc,
        report.seeds.len(),
        report.wall_s,
        report.targets.min_improvement_percent,
        report.targets.max_p,
        100.0 * report.targets.min_better_share
    )));
    doc.push(Block::Heading(2, "Per seed and held-out set".into()));
    let header = [
        "seed",
        "set",
        "J base",
        "J tuned",
        "improvement",
        "paired p",
        "better on",
        "top-3 share of gain: net / positive",
        "collisions b/t",
        "radius viol. b/t",
        "failed solves b/t",
        "closest approach b/t (mm)",
        "time < 5 cm b/t",
        "targets",
    ]
    .map(str::to_owned)
    .to_vec();
    let mut rows = Vec::new();
    for s in &report.seeds {
        for h in &s.held_out {
            rows.push(vec![
                s.seed.to_string(),
                h.set.clone(),
                opt(h.base_objective),
                opt(h.tuned_objective),
                h.improvement_percent
                    .map_or("-".into(), |i| format!("{i:+.1} %")),
                p_text(h.paired_p),
                format!("{}/{}", h.better, h.compared),
                format!(
                    "{} / {}",
                    h.top3_gain_share
                        .map_or("-".into(), |v| format!("{:.0} %", 100.0 * v)),
                    h.top3_positive_gain_share
                        .map_or("-".into(), |v| format!("{:.0} %", 100.0 * v))
                ),
                format!("{}/{}", h.collisions[0], h.collisions[1]),
                format!("{}/{}", h.radius_violations[0], h.radius_violations[1]),
                format!("{}/{}", h.failed_solves[0], h.failed_solves[1]),
                format!(
                    "{}/{}",
                    mm(h.closest_approach[0]),
                    mm(h.closest_approach[1])
                ),
                format!(
                    "{:.2} %/{:.2} %",
                    h.near_5cm_percent[0], h.near_5cm_percent[1]
                ),
                if h.meets_targets {
                    "met".into()
                } else {
                    format!("missed: {}", h.missed.join("; "))
                },
            ]);
        }
    }
    doc.push(Block::Table { header, rows });
    doc.push(Block::Figure(figure));
    if !report.ceiling.is_empty() {
        doc.push(Block::Heading(2, "In-sample ceiling".into()));
        doc.push(Block::Paragraph(
            "The same search tuned on each held-out set itself, with no selection step: the J it reaches there is what this search space and budget find on that input when they may look at it (in-sample: an estimate of what a seed could carry over, not a bound, since one search is one sample). A seed's held-out gain against it says how much of that the seed's run found.".into(),
        ));
        for line in ceiling_lines(report) {
            doc.push(Block::Paragraph(line));
        }
        let header = [
            "set",
            "evaluations",
            "J base → best",
            "gain",
            "best ξ",
            "run",
        ]
        .map(str::to_owned)
        .to_vec();
        let rows = report
            .ceiling
            .iter()
            .map(|c| {
                vec![
                    c.set.clone(),
                    c.evaluations.to_string(),
                    format!("{} → {}", opt(c.objective[0]), opt(c.objective[1])),
                    c.gain_percent()
                        .map_or("-".into(), |g| format!("{g:+.1} %")),
                    c.xi.map_or("-".into(), |xi| xi.to_text(", ")),
                    c.folder.clone(),
                ]
            })
            .collect();
        doc.push(Block::Table { header, rows });
    }
    doc.push(Block::Heading(2, "Tuning runs".into()));
    doc.push(Block::Paragraph(format!(
        "Tuned parameters: {}. The in-sample gain is the chosen ξ's J against the initial ξ's on the run's own training movements: the most the search found where it looked; the held-out gains above are what carried over.",
        if report.tuned.is_empty() { "Np, Nc, Qx, Qy, Qθ, c1, c2 (the paper's seven)" } else { &report.tuned }
    )));
    let header = [
        "seed",
        "tuned ξ",
        "evaluation",
        "training J initial → chosen",
        "in-sample gain",
        "training closest approach (mm)",
        "selection",
        "wall (s)",
    ]
    .map(str::to_owned)
    .to_vec();
    let rows = report
        .seeds
        .iter()
        .map(|s| {
            vec![
                s.seed.to_string(),
                s.tuned_xi.map_or("-".into(), |xi| xi.to_text(", ")),
                s.chosen_index.map_or("-".into(), |i| i.to_string()),
                format!(
                    "{} → {}",
                    opt(s.training_objective[0]),
                    opt(s.training_objective[1])
                ),
                in_sample_gain_percent(s).map_or("-".into(), |g| format!("{g:+.1} %")),
                mm(s.training_closest_approach),
                s.selection_reason.clone().unwrap_or_else(|| "-".into()),
                format!("{:.1}", s.tune_wall_s),
            ]
        })
        .collect();
    doc.push(Block::Table { header, rows });
    doc.push(Block::Paragraph(
        "Each validation folder holds its full report (Table III in the default and the paper's definitions, the clearance profile, every path).".into(),
    ));
    doc.push(Block::Code(vec![
        report
            .command_line
            .iter()
            .map(|w| crate::repro::shell_word(w))
            .collect::<Vec<_>>()
            .join(" "),
    ]));
    doc
}

/// Writes `study.json`, `study.md`, `study.html` and the spread figure.
pub fn render(folder: &Path, report: &StudyReport) -> Result<Vec<PathBuf>, ValidationError> {
    let file_error = |path: &Path, e: &dyn std::fmt::Display| ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let json = folder.join("study.json");
    crate::validation::write_json(&json, report)?;
    let svg = spread_svg(report).map_err(|e| file_error(&folder.join(SPREAD_FIGURE), &e))?;
    let figure_path = folder.join(SPREAD_FIGURE);
    if let Some(parent) = figure_path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| file_error(parent, &e))?;
    }
    std::fs::write(&figure_path, &svg).map_err(|e| file_error(&figure_path, &e))?;
    let doc = document(
        report,
        Figure {
            file: SPREAD_FIGURE.to_owned(),
            caption: "Per seed: the held-out J improvement (left) and the share of held-out movements the tuned ξ improves (right); the line is the target, a hollow marker a seed and set that misses a target.".to_owned(),
            svg,
        },
    );
    let md = folder.join("study.md");
    std::fs::write(&md, to_markdown(&doc)).map_err(|e| file_error(&md, &e))?;
    let html = folder.join("study.html");
    std::fs::write(&html, to_html(&doc, "Tuning study")).map_err(|e| file_error(&html, &e))?;
    Ok(vec![json, md, html, figure_path])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn held_out(set: &str, improvement: f64, better: usize, collisions: usize) -> HeldOutResult {
        HeldOutResult {
            set: set.into(),
            folder: format!("seed-1/validate-{set}"),
            movements: 50,
            base_objective: Some(1.0),
            tuned_objective: Some(1.0 - improvement / 100.0),
            improvement_percent: Some(improvement),
            paired_p: Some(0.01),
            compared: 50,
            better,
            top3_gain_share: Some(0.2),
            top3_positive_gain_share: Some(0.15),
            collisions: [0, collisions],
            radius_violations: [0, 0],
            failed_solves: [0, 0],
            min_clearance: [0.02, 0.015],
            closest_approach: [Some(0.2), Some(0.07)],
            near_5cm_percent: [1.0, 2.0],
            meets_targets: improvement >= 14.0 && better >= 30 && collisions == 0,
            missed: vec![],
            load_average: Some([0.4, 1.2 + improvement / 100.0]),
            cpus: Some(2),
            other_work_cpus: None,
        }
    }

    fn seed(s: u64, held_out: Vec<HeldOutResult>) -> SeedResult {
        SeedResult {
            seed: s,
            tune_folder: format!("seed-{s}/tune"),
            tuned_xi: Some(Xi::from_array([9.0, 5.0, 1.0, 1.0, 1.0, 5.0, 20.0])),
            chosen_index: Some(12),
            selection_reason: Some("lowest J".into()),
            training_objective: [Some(0.7), Some(0.5)],
            training_closest_approach: Some(0.06),
            tune_wall_s: 60.0,
            held_out,
        }
    }

    #[test]
    fn the_verdict_needs_every_seed_and_set() {
        let targets = Targets::default();
        let good = vec![
            seed(
                1,
                vec![
                    held_out("paper", 20.0, 40, 0),
                    held_out("human", 18.0, 35, 0),
                ],
            ),
            seed(
                2,
                vec![
                    held_out("paper", 16.0, 33, 0),
                    held_out("human", 15.0, 31, 0),
                ],
            ),
        ];
        let (passed, line) = verdict(&good, &targets);
        assert_eq!(passed, [4, 4]);
        assert!(line.starts_with("Tuning helps"), "{line}");
        assert!(
            line.contains("every one of 4 validations (2 seeds × 2 held-out sets)"),
            "{line}"
        );
        let mut bad = good.clone();
        bad[1].held_out[1] = held_out("human", 20.0, 40, 1);
        let (passed, line) = verdict(&bad, &targets);
        assert_eq!(passed, [3, 4]);
        assert!(line.starts_with("Tuning does not reliably help"), "{line}");
        assert!(line.contains("1 with a collision"), "{line}");
        // One seed reads as one seed, not as "of 2 seeds".
        let (_, line) = verdict(&bad[1..], &targets);
        assert!(
            line.contains("1 of 2 validations (1 seed × 2 held-out sets)"),
            "{line}"
        );
    }

    #[test]
    fn the_load_line_gives_the_range_and_says_when_other_work_ran() {
        let mut seeds = vec![seed(
            1,
            vec![held_out("paper", 5.0, 30, 0), held_out("human", 8.0, 30, 0)],
        )];
        let report = |seeds: &[SeedResult]| StudyReport {
            version: STUDY_VERSION,
            created_utc: String::new(),
            targets: Targets::default(),
            tuned: String::new(),
            seeds: seeds.to_vec(),
            passed: [0, 2],
            verdict: String::new(),
            command_line: Vec::new(),
            wall_s: 1.0,
            ceiling: Vec::new(),
        };
        let line = load_line(&report(&seeds)).unwrap();
        assert!(
            line.contains("0.40 to 1.28 during the 2 validations") && line.contains("on 2 CPUs"),
            "{line}"
        );
        assert!(!line.contains("other work"), "{line}");
        seeds[0].held_out[1].load_average = Some([3.5, 4.0]);
        let line = load_line(&report(&seeds)).unwrap();
        assert!(
            line.contains("0.40 to 4.00")
                && line.contains("other work was running during 1 of them"),
            "{line}"
        );
        // Where other work was measured, a high load of the study's own
        // nodes is no caveat; other processes' CPUs are.
        seeds[0].held_out[0].other_work_cpus = Some(0.05);
        seeds[0].held_out[1].other_work_cpus = Some(0.1);
        let line = load_line(&report(&seeds)).unwrap();
        assert!(
            line.contains("other processes kept 0.05 to 0.10 of the 2 CPUs busy")
                && !line.contains("other work was running"),
            "{line}"
        );
        seeds[0].held_out[1].other_work_cpus = Some(0.9);
        let line = load_line(&report(&seeds)).unwrap();
        assert!(
            line.contains("other work was running during 1 of them"),
            "{line}"
        );
        for h in &mut seeds[0].held_out {
            h.load_average = None;
        }
        assert_eq!(load_line(&report(&seeds)), None);
    }

    #[test]
    fn the_report_renders_with_its_figure() {
        let dir = tempfile::tempdir().unwrap();
        let seeds = vec![
            seed(
                1,
                vec![
                    held_out("paper", 20.0, 40, 0),
                    held_out("human", 8.0, 25, 0),
                ],
            ),
            seed(
                2,
                vec![
                    held_out("paper", 16.0, 33, 0),
                    held_out("human", 15.0, 31, 0),
                ],
            ),
        ];
        let targets = Targets::default();
        let (passed, line) = verdict(&seeds, &targets);
        let report = StudyReport {
            version: STUDY_VERSION,
            created_utc: "20261224T000000Z".into(),
            targets,
            tuned: String::new(),
            seeds,
            ceiling: vec![CeilingResult {
                set: "paper".into(),
                folder: "ceiling-paper".into(),
                evaluations: 51,
                objective: [Some(1.0), Some(0.75)],
                xi: Some(Xi::BASELINE),
            }],
            passed,
            verdict: line,
            command_line: vec!["tuner".into(), "study".into()],
            wall_s: 1.0,
        };
        let files = render(dir.path(), &report).unwrap();
        assert_eq!(files.len(), 4);
        let html = std::fs::read_to_string(dir.path().join("study.html")).unwrap();
        assert!(html.contains("<svg") && html.contains("Tuning does not reliably help"));
        // The paper set's seeds gained 20 % and 16 % of a 25 % ceiling.
        let lines = ceiling_lines(&report);
        assert_eq!(lines.len(), 1);
        assert!(
            lines[0].contains("J 0.7500 (+25.0 %)")
                && lines[0].contains("+16.0 % to +20.0 % (64 % to 80 % of it)"),
            "{}",
            lines[0]
        );
        assert!(html.contains("In-sample ceiling"));
        let svg = std::fs::read_to_string(dir.path().join(SPREAD_FIGURE)).unwrap();
        // Four markers a panel, two panels, plus two legend markers each.
        assert_eq!(svg.matches("<circle").count(), 2 * (4 + 2), "{svg}");
        let back: StudyReport =
            serde_json::from_str(&std::fs::read_to_string(&files[0]).unwrap()).unwrap();
        assert_eq!(back, report);
    }
}
