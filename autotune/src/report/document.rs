//! The validation report as a document ([`document`]): the summary,
//! Tables II and III, the objective, the safety and real-time counts, the
//! figures, the per-movement table and the reproducibility facts.

use crate::format::{num, opt, p_clause, param};
use crate::validation::stats::{ALPHA, SampleSummary, TestResult};
use crate::validation::*;
use crate::xi::Xi;

use super::blocks::{Block, Figure};

/// Display factor and unit of a comparison row (t_C in ms).
pub fn display_unit(row: &MetricComparison) -> (f64, String) {
    if row.name == "t_C" {
        (1e3, "ms".into())
    } else {
        (1.0, row.unit.clone())
    }
}

fn mean_ci(s: &Option<SampleSummary>, factor: f64) -> String {
    match s {
        Some(s) => match s.ci_half_width {
            Some(h) => format!("{} (± {})", num(s.mean * factor), num(h * factor)),
            None => format!("{} (n = 1)", num(s.mean * factor)),
        },
        None => "-".into(),
    }
}

fn test_cell(t: &Option<TestResult>, note: &Option<String>) -> String {
    match t {
        Some(t) => format!(
            "t = {:.3}, df = {:.1}, {}",
            t.t,
            t.df,
            p_clause(t.p_one_tailed)
        ),
        None => match note {
            Some(n) if n.contains("no variance") => "no variance".into(),
            Some(n) => n.clone(),
            None => "-".into(),
        },
    }
}

fn verdict(row: &MetricComparison) -> String {
    let sig = |t: &Option<TestResult>| t.as_ref().is_some_and(TestResult::significant);
    match (sig(&row.paired), sig(&row.welch)) {
        (true, true) => "yes (both tests)".into(),
        (true, false) => "yes (paired test)".into(),
        (false, true) => "yes (Welch test)".into(),
        (false, false) if row.paired.is_none() && row.welch.is_none() => "not testable".into(),
        (false, false) => {
            // Is the tuned set significantly *worse*? The opposite tail.
            let worse =
                |t: &Option<TestResult>| t.as_ref().is_some_and(|t| 1.0 - t.p_one_tailed < ALPHA);
            if worse(&row.paired) || worse(&row.welch) {
                "no: significantly worse".into()
            } else {
                "no".into()
            }
        }
    }
}

/// The verdict on J in words, as the first thing a reader sees: what the
/// paired one-tailed test of the per-movement J says at α = [`ALPHA`], with
/// the relative change and its p-value ("significantly better", "not
/// significantly different", "significantly worse").
pub fn j_verdict(r: &ValidationReport) -> String {
    let change = match r.objective.improvement_percent {
        Some(i) if i >= 0.0 => format!("J {:.1} % lower", i),
        Some(i) => format!("J {:.1} % higher", -i),
        None => "J undefined (a movement without metrics)".into(),
    };
    let Some(test) = r
        .comparison
        .iter()
        .find(|c| c.name == OBJECTIVE_ROW)
        .and_then(|row| row.paired)
    else {
        return format!("Tuned ξ against base: not testable ({change}).");
    };
    let p_better = test.p_one_tailed;
    let p_worse = 1.0 - test.p_one_tailed;
    if p_better < ALPHA {
        format!(
            "Tuned ξ is significantly better than base: {change}, paired one-tailed {}.",
            p_clause(p_better)
        )
    } else if p_worse < ALPHA {
        format!(
            "Tuned ξ is significantly worse than base: {change}, paired one-tailed {} (towards worse).",
            p_clause(p_worse)
        )
    } else {
        format!(
            "Tuned ξ is not significantly different from base: {change}, paired one-tailed {} (α = {ALPHA}).",
            p_clause(p_better)
        )
    }
}

/// The share of the machine other work kept busy, above which times read
/// high: a quarter of the CPUs on average.
pub const OTHER_WORK_SHARE: f64 = 0.25;

/// Whether other processes keeping `other` of `cpus` CPUs busy make this
/// run's times read high ([`OTHER_WORK_SHARE`]).
pub fn other_work_was_running(other: f64, cpus: usize) -> bool {
    other >= OTHER_WORK_SHARE * cpus.max(1) as f64
}

/// The caveat that follows a load figure when other work was running.
pub const OTHER_WORK_CAVEAT: &str = "other work was running, so t_C, the solve times and the deadline misses read higher than on an idle machine";

/// The machine's load during the rollouts, in words, and a caveat when
/// other work was running: processes other than this run kept at least
/// [`OTHER_WORK_SHARE`] of the CPUs busy on average (or, in reports
/// written before that was measured, a 1-minute load average of at least
/// half the CPUs as the rollouts started): t_C, the solve times and the
/// deadline misses then read high. `None` where the load is not known.
pub fn load_note(r: &ValidationReport) -> Option<String> {
    let [start, end] = r.reproducibility.load_average?;
    let cpus = r
        .reproducibility
        .logical_cpus
        .unwrap_or(r.reproducibility.available_parallelism)
        .max(1);
    let (measured, busy) = match r.reproducibility.other_work_cpus {
        Some(other) => (
            format!(
                "other processes kept {other:.2} of the {cpus} CPUs busy on average during the rollouts (1-minute load average {start:.2} at their start and {end:.2} at their end, this run's own nodes included)"
            ),
            other_work_was_running(other, cpus),
        ),
        None => (
            format!(
                "1-minute load average {start:.2} when the rollouts started and {end:.2} when they ended (this run's own nodes included), on {cpus} CPUs"
            ),
            start >= 0.5 * cpus as f64,
        ),
    };
    Some(format!(
        "Machine load: {measured}{}",
        if busy {
            format!(": {OTHER_WORK_CAVEAT}.")
        } else {
            ".".to_owned()
        }
    ))
}

/// Table III from its rows.
fn metric_table(comparison: &[MetricComparison]) -> Block {
    let header = [
        "metric",
        "unit",
        "w",
        "better",
        "base mean (95 % CI)",
        "tuned mean (95 % CI)",
        "change",
        "Welch",
        "paired",
        "tuned better?",
    ]
    .map(str::to_owned)
    .to_vec();
    let rows = comparison
        .iter()
        .map(|c| {
            let (factor, unit) = display_unit(c);
            vec![
                c.name.clone(),
                unit,
                c.weight.map_or("-".into(), |w| format!("{w:.2}")),
                if c.higher_is_better {
                    "higher"
                } else {
                    "lower"
                }
                .into(),
                mean_ci(&c.base, factor),
                mean_ci(&c.tuned, factor),
                c.change_percent
                    .map_or("-".into(), |p| format!("{p:+.1} %")),
                test_cell(&c.welch, &c.welch_note),
                format!("{} (n = {})", test_cell(&c.paired, &c.paired_note), c.pairs),
                verdict(c),
            ]
        })
        .collect();
    Block::Table { header, rows }
}

/// A scoring's thresholds in words.
fn scoring_words(s: &crate::objective::Scoring) -> String {
    let m = &s.metrics;
    format!(
        "d_safe = {} m (sphere centre), κ of the {} from {} m/s, acceleration deadband {} m/s² on the first joint, {} normalization, clearance margin {} m, t_C {}",
        num(m.safe_distance),
        match m.curvature {
            crate::metrics::CurvatureDefinition::Path => "path",
            crate::metrics::CurvatureDefinition::Heading => "heading (|ω/v|)",
        },
        num(m.curvature_min_speed),
        num(m.acceleration_deadband[0]),
        match s.normalization {
            crate::objective::Normalization::PerMovement => "per-movement",
            crate::objective::Normalization::Set => "set",
        },
        num(s.clearance_margin),
        match s.computation_time {
            crate::objective::ComputationTime::Measured => "measured",
            crate::objective::ComputationTime::Counted => "counted",
        }
    )
}

/// A row of Table II: the label, ξ's values ([`param`]) and where ξ came
/// from.
pub fn xi_row(label: &str, xi: &Xi, source: &str) -> Vec<String> {
    let mut row = vec![label.to_owned()];
    row.extend(xi.to_array().iter().map(|v| param(*v)));
    row.push(source.to_owned());
    row
}

pub(super) fn document(r: &ValidationReport, figures: Vec<Figure>) -> Vec<Block> {
    let n = r.movement_set.movements.len();
    let mut doc = vec![Block::Heading(
        1,
        "Validation report: tuned ξ against base ξ".into(),
    )];
    doc.push(Block::Paragraph(format!(
        "Created {} UTC. Both parameter sets were played on the same {n} movements over shared memory ({}). Movement set: {} (SHA-256 {}).",
        r.created_utc,
        r.rollout.order,
        r.movement_set.source,
        &r.movement_set.sha256[..16]
    )));
    summary_section(r, &mut doc);
    parameters_section(r, &mut doc);
    metrics_section(r, &mut doc);
    objective_section(r, &mut doc);
    safety_section(r, &mut doc);
    figures_section(figures, &mut doc);
    per_movement_section(r, &mut doc);
    reproducibility_section(r, &mut doc);
    doc
}

/// The summary: J, the significant metrics, the safety counts.
fn summary_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    doc.push(Block::Heading(2, "Summary".into()));
    let mut summary = vec![format!("**{}**", j_verdict(r))];
    let o = &r.objective;
    summary.push(match (o.base, o.tuned, o.improvement_percent) {
        (Some(b), Some(t), Some(i)) => format!(
            "J: base {} → tuned {}, {} of {:.1} % (scales: {}).",
            num(b),
            num(t),
            if i >= 0.0 {
                "a relative improvement"
            } else {
                "WORSE: a relative deterioration"
            },
            i.abs(),
            r.scales_source
        ),
        _ => format!(
            "J: base {} → tuned {} (J needs metrics for every movement).",
            opt(o.base),
            opt(o.tuned)
        ),
    });
    let better: Vec<&str> = r
        .comparison
        .iter()
        .filter(|c| verdict(c).starts_with("yes"))
        .map(|c| c.name.as_str())
        .collect();
    let worse: Vec<&str> = r
        .comparison
        .iter()
        .filter(|c| verdict(c).contains("worse"))
        .map(|c| c.name.as_str())
        .collect();
    summary.push(format!(
        "Significantly better with tuned ξ (one-tailed, α = {ALPHA}): {}. Significantly worse: {}.",
        if better.is_empty() {
            "none".into()
        } else {
            better.join(", ")
        },
        if worse.is_empty() {
            "none".into()
        } else {
            worse.join(", ")
        }
    ));
    for s in [&r.base, &r.tuned] {
        let f = &s.safety;
        summary.push(format!(
            "{}: {}/{} movements succeeded; failed solves {:.2} %; deadline misses {}; collisions {}; radius violations {}; feasible: {}.",
            s.label,
            f.succeeded,
            f.movements,
            f.failed_solve_percent,
            f.deadline_misses + f.plant_deadline_misses as usize,
            f.collision_movements,
            f.radius_violation_movements,
            if s.assessment.is_feasible() { "yes" } else { "no" }
        ));
    }
    if let Some(note) = load_note(r) {
        summary.push(note);
    }
    if let Some(false) = r.movement_set.held_out {
        summary.push("WARNING: this movement set is the tuning run's training set, so this is not a held-out validation.".into());
    }
    doc.push(Block::List(summary));
}

/// Table II: both ξ (and the run's initial one), and the tuned ξ exactly.
fn parameters_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    doc.push(Block::Heading(2, "Table II: parameters".into()));
    let mut header = vec!["set".to_owned()];
    header.extend(["Np", "Nc", "Qx", "Qy", "Qθ", "c1", "c2"].map(str::to_owned));
    header.push("source".into());
    let mut rows = vec![
        xi_row("base", &r.base.params.xi, &r.base.params.source),
        xi_row("tuned", &r.tuned.params.xi, &r.tuned.params.source),
    ];
    if let Some(run) = &r.tuning_run
        && run.initial_xi != r.base.params.xi
    {
        rows.push(xi_row(
            "run's initial",
            &run.initial_xi,
            "the tuning run's initial ξ",
        ));
    }
    doc.push(Block::Table { header, rows });
    doc.push(Block::Paragraph(
        "The tuned ξ exactly, to pass to `tuner validate --params` or `tuner evaluate --params`:"
            .into(),
    ));
    doc.push(Block::Code(vec![format!(
        "--params {}",
        r.tuned.params.xi.to_exact_list()
    )]));
}

/// Table III: the metrics with intervals and tests (and the paper's definitions).
fn metrics_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    let n = r.movement_set.movements.len();
    doc.push(Block::Heading(
        2,
        format!("Table III: metrics over {n} movements"),
    ));
    doc.push(Block::Paragraph(format!(
        "Mean and 95 % confidence interval (± half-width, Student t) per set. Change: (tuned − base)/base. The tests are one-tailed towards \"tuned is better\" (lower values, higher for d_ob); the paired test uses the movements both sets have metrics for. J is the per-movement objective J_j (Eq. 7 with the report's scales); J of a set is {}. Metric definitions: {} profile (docs/METRICS.md): {}.",
        match r.scales.normalization {
            crate::objective::Normalization::PerMovement => "the geometric mean of its J_j",
            crate::objective::Normalization::Set => "the mean of its J_j",
        },
        r.scoring.metrics.profile.name(),
        scoring_words(&r.scoring)
    )));
    doc.push(metric_table(&r.comparison));
    if let (Some(paper), Some(po), Some(paper_scoring)) =
        (&r.paper_comparison, &r.paper_objective, &r.paper_scoring)
    {
        doc.push(Block::Heading(
            2,
            "Table III with the paper's definitions".into(),
        ));
        doc.push(Block::Paragraph(format!(
            "The same rollouts scored as the paper defines its metrics and objective ({}). J: base {} → tuned {}{}.",
            scoring_words(paper_scoring),
            opt(po.base),
            opt(po.tuned),
            po.improvement_percent.map_or(String::new(), |i| if i >= 0.0 {
                format!(", {i:.1} % better")
            } else {
                format!(", {:.1} % worse", -i)
            })
        )));
        doc.push(metric_table(paper));
    }
}

/// The objective J per set, its weighted costs and the scales.
fn objective_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    let o = &r.objective;
    doc.push(Block::Heading(2, "Objective J".into()));
    let mut header = vec!["set".to_owned(), "J".to_owned()];
    let per_movement = r.scales.normalization == crate::objective::Normalization::PerMovement;
    header.extend(crate::objective::METRIC_NAMES.map(|m| {
        if per_movement {
            format!("w·ln c({m})")
        } else {
            format!("w·c({m})")
        }
    }));
    header.push("feasible".into());
    let cost_row = |label: &str, j: Option<f64>, costs: &Option<[f64; 6]>, feasible: bool| {
        let mut row = vec![label.to_owned(), opt(j)];
        row.extend((0..6).map(|h| costs.map_or("-".into(), |c| num(c[h]))));
        row.push(if feasible { "yes" } else { "no" }.into());
        row
    };
    doc.push(Block::Table {
        header,
        rows: vec![
            cost_row("base", o.base, &o.base_weighted_costs, o.base_feasible),
            cost_row("tuned", o.tuned, &o.tuned_weighted_costs, o.tuned_feasible),
        ],
    });
    let scales: Vec<String> = crate::objective::METRIC_NAMES
        .iter()
        .zip(r.scales.values)
        .zip(METRIC_UNITS)
        .map(|((m, s), u)| format!("{m} {} {u}", num(s)))
        .collect();
    if per_movement {
        doc.push(Block::Paragraph(
            "Per-movement normalization: each metric of each movement is a ratio c to the base's on the same movement (offsets φ on both sides, in report.json), J = exp(mean over movements of Σ w·ln c), so J(base) = 1 and the columns above, the weighted mean log-ratios, sum to ln J; negative is better than base.".into(),
        ));
    }
    doc.push(Block::Paragraph(format!(
        "Set-level scales: {} — {}.",
        scales.join(", "),
        r.scales_source
    )));
}

/// Safety and real time: clearance, collisions, failed solves, deadlines, solve times.
fn safety_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    doc.push(Block::Heading(2, "Safety and real time".into()));
    let (b, t) = (&r.base, &r.tuned);
    let ms = |v: f64| format!("{} ms", num(v * 1e3));
    let row = |name: &str, f: &dyn Fn(&SetResult) -> String| vec![name.to_owned(), f(b), f(t)];
    let rows = vec![
        row("movements succeeded", &|s| {
            format!("{}/{}", s.safety.succeeded, s.safety.movements)
        }),
        row("samples (expected)", &|s| {
            format!("{} ({})", s.safety.samples, s.safety.expected_samples)
        }),
        row("failed solves", &|s| {
            format!(
                "{} ({:.2} %)",
                s.safety.failed_solves, s.safety.failed_solve_percent
            )
        }),
        row(
            &format!(
                "deadline misses (round trip > {})",
                ms(r.rollout.deadline_s)
            ),
            &|s| {
                format!(
                    "{} ({:.2} %)",
                    s.safety.deadline_misses, s.safety.deadline_miss_percent
                )
            },
        ),
        row("deadline misses reported by the plant", &|s| {
            s.safety.plant_deadline_misses.to_string()
        }),
        row("collisions: movements (samples)", &|s| {
            format!(
                "{} ({})",
                s.safety.collision_movements, s.safety.collision_samples
            )
        }),
        row(
            &format!(
                "radius violations (centre distance < r_cs = {} m): movements (samples)",
                num(r.rollout.sphere_radius)
            ),
            &|s| {
                format!(
                    "{} ({})",
                    s.safety.radius_violation_movements, s.safety.radius_violation_samples
                )
            },
        ),
        row(
            "tracking error: RMS of the velocity error over the joystick limits, mean over movements",
            &|s| s.assessment.mean_tracking_error.map_or("-".into(), num),
        ),
        row(
            "closest approach: the smallest clearance among the movements that came closer to an obstacle than they started (docs/METRICS.md)",
            &|s| {
                crate::objective::closest_approach(s.movements.iter().map(|m| &m.summary))
                    .map_or("-".into(), |c| format!("{} mm", num(c * 1e3)))
            },
        ),
        row("smallest sphere-surface clearance", &|s| {
            format!("{} m", num(s.safety.min_clearance))
        }),
        row(
            "time within 0 / 1 / 2 / 5 / 10 cm of an obstacle (movements)",
            &|s| {
                s.safety
                    .clearance_profile
                    .iter()
                    .map(|c| format!("{:.2} % ({})", c.percent_of_time, c.movements))
                    .collect::<Vec<_>>()
                    .join(" / ")
            },
        ),
        row("solve time mean / median / p99 / max", &|s| {
            format!(
                "{} / {} / {} / {}",
                ms(s.timing.solve_mean_s),
                ms(s.timing.solve_p50_s),
                ms(s.timing.solve_p99_s),
                ms(s.timing.solve_max_s)
            )
        }),
        row("round trip p99 / max", &|s| {
            format!(
                "{} / {}",
                ms(s.timing.round_trip_p99_s),
                ms(s.timing.round_trip_max_s)
            )
        }),
        row("controller status counts", &|s| {
            s.safety
                .status_counts
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        }),
        row("rollout wall time", &|s| format!("{:.1} s", s.rollout_s)),
    ];
    doc.push(Block::Table {
        header: vec!["".into(), "base".into(), "tuned".into()],
        rows,
    });
    doc.push(Block::Paragraph(format!(
        "Rollouts ran in lockstep with {} worker(s){}; controller idle mode {}. A deadline miss is a sample whose plant → controller → plant round trip exceeded {}, the real-time plant's deadline. A collision is a sphere penetrating an obstacle (exact geometry); a radius violation is a sphere centre closer than r_cs to an obstacle, the tuning constraint.",
        r.rollout.workers,
        if r.rollout.pinned { ", controller and plant pinned to CPUs 0 and 1" } else { ", not pinned" },
        r.rollout.controller_idle,
        ms(r.rollout.deadline_s)
    )));
}

/// The figures.
fn figures_section(figures: Vec<Figure>, doc: &mut Vec<Block>) {
    doc.push(Block::Heading(2, "Figures".into()));
    for f in figures {
        doc.push(Block::Figure(f));
    }
}

/// One row per movement: J and the metrics of both sets.
fn per_movement_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    let (b, t) = (&r.base, &r.tuned);
    doc.push(Block::Heading(2, "Per movement".into()));
    let rows = b
        .movements
        .iter()
        .zip(&t.movements)
        .map(|(mb, mt)| {
            vec![
                mb.summary.movement_id.to_string(),
                mb.summary.outcome.clone(),
                opt(mb.objective),
                mt.summary.outcome.clone(),
                opt(mt.objective),
                match (mb.objective, mt.objective) {
                    (Some(x), Some(y)) => num(y - x),
                    _ => "-".into(),
                },
            ]
        })
        .collect();
    doc.push(Block::Table {
        header: [
            "movement",
            "base outcome",
            "base J_j",
            "tuned outcome",
            "tuned J_j",
            "ΔJ_j",
        ]
        .map(str::to_owned)
        .to_vec(),
        rows,
    });
}

/// The reproducibility facts: machine, build, seeds, hashes, commands.
fn reproducibility_section(r: &ValidationReport, doc: &mut Vec<Block>) {
    let p = &r.reproducibility;
    doc.push(Block::Heading(2, "Reproducibility".into()));
    let mut facts = vec![
        format!("tuner {} ({} build)", p.tuner_version, p.build_profile),
        format!(
            "git commit: {}",
            match (&p.git_commit, p.git_dirty) {
                (Some(c), Some(true)) => format!("{c} (with uncommitted changes)"),
                (Some(c), _) => c.clone(),
                (None, _) => "unknown (source tree not found)".into(),
            }
        ),
        format!(
            "CPU: {}; {} logical CPUs, {} physical cores, {} available to the tuner",
            p.cpu_model.as_deref().unwrap_or("unknown"),
            p.logical_cpus.map_or("?".into(), |n| n.to_string()),
            p.physical_cores.map_or("?".into(), |n| n.to_string()),
            p.available_parallelism
        ),
        format!("OS: {}", p.os),
    ];
    for s in &p.seeds {
        facts.push(format!("seed, {}: {}", s.name, s.value));
    }
    if let Some(g) = &r.movement_set.generator {
        facts.push(format!(
            "held-out set generated: {} movements of {} s, {} segments each, {:.0} % aimed at obstacles, seed {}",
            g.count,
            g.duration_s,
            g.segments_per_movement,
            100.0 * g.towards_obstacle_share,
            g.seed
        ));
    }
    match r.movement_set.held_out {
        Some(true) => facts.push(
            "the movement set differs from the tuning run's training set (by content hash)".into(),
        ),
        Some(false) => facts.push("the movement set IS the tuning run's training set".into()),
        None => {}
    }
    doc.push(Block::List(facts));
    doc.push(Block::Table {
        header: ["input", "source", "bytes", "SHA-256"]
            .map(str::to_owned)
            .to_vec(),
        rows: p
            .files
            .iter()
            .map(|f| {
                vec![
                    f.role.clone(),
                    f.source.clone(),
                    f.bytes.to_string(),
                    f.sha256.clone(),
                ]
            })
            .collect(),
    });
    doc.push(Block::Paragraph(
        "Commands that reproduce this report:".into(),
    ));
    doc.push(Block::Code(p.commands.clone()));
    doc.push(Block::List(p.notes.clone()));
}
