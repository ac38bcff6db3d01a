//! The report as document blocks, rendered to Markdown and HTML by
//! [`autotune::report::blocks`].

use super::log::TrialSummary;
use super::summary::{LiveReport, REPORT_JSON};
use super::table::ControllerSummary;
use crate::user_study::{ControllerRole, TrialOutcome};
use autotune::format::{num, opt, p_clause};
use autotune::report::blocks::{Block, Figure};
use autotune::report::{display_unit, xi_row};
use autotune::validation::MetricComparison;
use autotune::validation::stats::{ALPHA, SampleSummary, TestResult};

/// Below this many participants the report warns that the tests have little
/// power and the intervals are wide.
const FEW_PARTICIPANTS: usize = 10;

fn mean_ci(s: &Option<SampleSummary>, factor: f64) -> String {
    match s {
        Some(s) => match s.ci_half_width {
            Some(h) => format!(
                "{} (± {}, n = {})",
                num(s.mean * factor),
                num(h * factor),
                s.n
            ),
            None => format!("{} (n = 1, no interval)", num(s.mean * factor)),
        },
        None => "-".into(),
    }
}

/// [`mean_ci`] followed by a unit, or `-`.
fn mean_ci_unit(s: &Option<SampleSummary>, unit: &str) -> String {
    match s {
        Some(_) => format!("{} {unit}", mean_ci(s, 1.0)),
        None => "-".into(),
    }
}

fn paired_cell(row: &MetricComparison) -> String {
    match (&row.paired, &row.paired_note) {
        (Some(t), _) => format!(
            "t = {:.3}, df = {:.0}, {} (n = {})",
            t.t,
            t.df,
            p_clause(t.p_one_tailed),
            row.pairs
        ),
        (None, Some(n)) if n.contains("no variance") => {
            format!("no variance (n = {})", row.pairs)
        }
        (None, Some(n)) => format!("{n} (n = {})", row.pairs),
        (None, None) => "-".into(),
    }
}

/// "yes", "no", "no: significantly worse" or "not testable", by the paired
/// test at [`ALPHA`].
fn verdict(row: &MetricComparison) -> &'static str {
    match &row.paired {
        None => "not testable",
        Some(t) if TestResult::significant(t) => "yes",
        Some(t) if 1.0 - t.p_one_tailed < ALPHA => "no: significantly worse",
        Some(_) => "no",
    }
}

fn table_iv(rows: &[&MetricComparison]) -> Block {
    let header = [
        "metric",
        "unit",
        "better",
        "base mean (95 % CI)",
        "tuned mean (95 % CI)",
        "change",
        "paired t-test, one-tailed",
        "tuned better?",
    ]
    .map(str::to_owned)
    .to_vec();
    let rows = rows
        .iter()
        .map(|c| {
            let (factor, unit) = display_unit(c);
            vec![
                c.name.clone(),
                unit,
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
                paired_cell(c),
                verdict(c).into(),
            ]
        })
        .collect();
    Block::Table { header, rows }
}

fn role_name(role: Option<ControllerRole>) -> String {
    role.map_or("-".into(), |r| r.name().to_owned())
}

fn outcome(o: &TrialOutcome) -> String {
    match o {
        TrialOutcome::Reached => "reached".into(),
        TrialOutcome::TimeLimit => "time limit".into(),
        TrialOutcome::Aborted(why) => format!("aborted: {why}"),
    }
}

fn list_or_none(items: &[&str]) -> String {
    if items.is_empty() {
        "none".into()
    } else {
        items.join(", ")
    }
}

fn summary(r: &LiveReport) -> Vec<String> {
    let n = r.participants.len();
    let mut out = Vec::new();
    out.push(format!(
        "{n} participant(s){}, {} trials ({} with base, {} with tuned), {} goal(s).",
        if r.excluded.is_empty() {
            String::new()
        } else {
            format!(" (excluded: {})", r.excluded.join(", "))
        },
        r.trials.len(),
        r.controllers[0].trials,
        r.controllers[1].trials,
        r.study.manifest.plan.goals.len()
    ));
    let better: Vec<&str> = r
        .table
        .iter()
        .filter(|c| verdict(c) == "yes")
        .map(|c| c.name.as_str())
        .collect();
    let worse: Vec<&str> = r
        .table
        .iter()
        .filter(|c| verdict(c).contains("worse"))
        .map(|c| c.name.as_str())
        .collect();
    out.push(format!(
        "Table IV, paired over participants (one-tailed, α = {ALPHA}): tuned significantly better in {}; significantly worse in {}.",
        list_or_none(&better),
        list_or_none(&worse)
    ));
    if n < FEW_PARTICIPANTS {
        out.push(format!(
            "With n = {n} participant(s) the intervals are wide and the tests have little power: a non-significant row is no evidence that the controllers are alike, and six metrics tested at α = {ALPHA} without correction can give a false positive."
        ));
    }
    for c in &r.controllers {
        out.push(format!(
            "{}: goal reached in {}/{} trials ({:.0} %), time to goal {}; failed or fallback solves {:.2} % of {} samples; collisions {} trial(s), radius violations {} trial(s); closest approach {} m (sphere surface).",
            c.role.name(),
            c.reached,
            c.trials,
            c.reached_percent,
            mean_ci_unit(&c.time_to_goal, "s"),
            c.failed_or_fallback_percent,
            c.samples,
            c.collision_trials,
            c.radius_violation_trials,
            num(c.min_clearance)
        ));
    }
    out
}

fn blinding(r: &LiveReport) -> Vec<Block> {
    let base_a = r
        .participants
        .iter()
        .filter(|p| p.label_a == Some(ControllerRole::Base))
        .count();
    vec![
        Block::Heading(2, "Blinding: labels A and B".into()),
        Block::Paragraph(format!(
            "Participants saw only the labels A and B. Which controller stands behind each label was drawn per participant from the plan's seed ({}) and the participant's id, and is revealed here only. Base was A for {base_a} of {} participant(s).",
            r.study.manifest.plan.seed,
            r.participants.len()
        )),
        Block::Table {
            header: ["participant", "A", "B", "trials", "order (goal/label)"]
                .map(str::to_owned)
                .to_vec(),
            rows: r
                .participants
                .iter()
                .map(|p| {
                    vec![
                        p.id.clone(),
                        role_name(p.label_a),
                        role_name(p.label_b),
                        p.trials.to_string(),
                        p.order.join(", "),
                    ]
                })
                .collect(),
        },
    ]
}

fn safety(r: &LiveReport) -> Block {
    let (b, t) = (&r.controllers[0], &r.controllers[1]);
    let row =
        |name: &str, f: &dyn Fn(&ControllerSummary) -> String| vec![name.to_owned(), f(b), f(t)];
    let rows = vec![
        row("trials (participants)", &|c| {
            format!("{} ({})", c.trials, c.participants)
        }),
        row("goal reached", &|c| {
            format!("{}/{} ({:.0} %)", c.reached, c.trials, c.reached_percent)
        }),
        row("ran out of time / aborted", &|c| {
            format!("{} / {}", c.time_limit, c.aborted)
        }),
        row("time to goal, reached trials: mean (95 % CI)", &|c| {
            mean_ci_unit(&c.time_to_goal, "s")
        }),
        row("samples", &|c| c.samples.to_string()),
        row("failed solves", &|c| {
            format!("{} ({:.2} %)", c.failed_solves, c.failed_solve_percent)
        }),
        row("budget fallbacks", &|c| {
            format!("{} ({:.2} %)", c.fallback_solves, c.fallback_solve_percent)
        }),
        row("failed or fallback solves", &|c| {
            format!("{:.2} %", c.failed_or_fallback_percent)
        }),
        row("smallest sphere-surface clearance (trial)", &|c| {
            format!(
                "{} m ({})",
                num(c.min_clearance),
                c.min_clearance_trial.as_deref().unwrap_or("-")
            )
        }),
        row("smallest clearance per trial: mean (95 % CI)", &|c| {
            mean_ci_unit(&c.trial_min_clearance, "m")
        }),
        row("collisions: trials (samples)", &|c| {
            format!("{} ({})", c.collision_trials, c.collision_samples)
        }),
        row(
            &format!(
                "radius violations (centre distance < r_cs = {} m): trials (samples)",
                num(r.sphere_radius_m)
            ),
            &|c| {
                format!(
                    "{} ({})",
                    c.radius_violation_trials, c.radius_violation_samples
                )
            },
        ),
        row(
            &format!(
                "deadline misses (round trip > {} ms)",
                num(r.deadline_s * 1e3)
            ),
            &|c| format!("{} ({:.2} %)", c.deadline_misses, c.deadline_miss_percent),
        ),
        row("longest solve (CPU time)", &|c| {
            format!("{} ms", num(c.solve_max_s * 1e3))
        }),
        row("controller status counts", &|c| {
            c.status_counts
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        }),
    ];
    Block::Table {
        header: vec!["".into(), "base".into(), "tuned".into()],
        rows,
    }
}

fn trial_row(t: &TrialSummary) -> Vec<String> {
    let m = t.log.metrics.as_ref();
    vec![
        t.participant.clone(),
        t.index.to_string(),
        t.goal.clone(),
        t.label.clone(),
        t.role.name().into(),
        outcome(&t.outcome),
        opt(t.time_to_goal_s),
        t.log.samples.to_string(),
        opt(m.map(|m| m.obstacle_proximity)),
        opt(m.map(|m| m.curvature_change)),
        num(t.log.min_clearance),
        format!("{} / {}", t.log.failed_solves, t.log.fallback_solves),
        format!(
            "{} / {}",
            t.log.collision_samples, t.log.radius_violation_samples
        ),
    ]
}

/// The whole report; `svgs` are the figures in `r.figures`' order.
pub(super) fn document(r: &LiveReport, svgs: Vec<String>) -> Vec<Block> {
    let m = &r.study.manifest;
    let n = r.participants.len();
    let mut doc = vec![Block::Heading(
        1,
        "User study report: tuned ξ against base ξ".into(),
    )];
    doc.push(Block::Paragraph(format!(
        "Study folder {} (created {} UTC; study.json SHA-256 {}). Every participant drove each of the plan's {} goal(s) once with each controller, in a seeded order, with a time limit of {} s per trial. Robot: {}; room: {}; Ts = {} s.",
        r.study.folder,
        m.created_utc,
        &r.study.manifest_sha256[..16],
        m.plan.goals.len(),
        num(m.plan.time_limit_s),
        r.study.robot_source,
        r.study.room_source,
        num(m.sample_time_s)
    )));
    doc.push(Block::Heading(2, "Summary".into()));
    doc.push(Block::List(summary(r)));
    doc.extend(blinding(r));

    doc.push(Block::Heading(2, "Controllers".into()));
    let mut header = vec!["controller".to_owned()];
    header.extend(["Np", "Nc", "Qx", "Qy", "Qθ", "c1", "c2"].map(str::to_owned));
    header.push("source".into());
    doc.push(Block::Table {
        header,
        rows: vec![
            xi_row("base", &m.controllers.base, &m.controllers.base_source),
            xi_row("tuned", &m.controllers.tuned, &m.controllers.tuned_source),
        ],
    });

    doc.push(Block::Heading(
        2,
        format!("Table IV: metrics over {n} participant(s)"),
    ));
    doc.push(Block::Paragraph(format!(
        "Each participant's value of a metric for a controller is the mean over that participant's trials with it (one per goal); the table gives the mean over participants with its 95 % Student-t interval (± half-width) and the one-tailed paired t-test across the participants who drove both controllers, towards \"tuned is better\" (lower values; higher for d_ob). n is the number of participants, not of trials. Time to goal is compared on the goals a participant reached with both controllers. Metric definitions: {} profile (docs/METRICS.md), d_safe = {} m (sphere centre), t_C the solves' CPU time; see docs/LIVE_REPORT.md.",
        r.metric_settings.profile.name(),
        num(r.metric_settings.safe_distance)
    )));
    let mut rows: Vec<&MetricComparison> = r.table.iter().collect();
    rows.push(&r.time_to_goal);
    doc.push(table_iv(&rows));

    doc.push(Block::Heading(2, "Table IV per goal".into()));
    doc.push(Block::Paragraph(
        "The same, for each goal alone: each participant's one trial per controller on that goal."
            .into(),
    ));
    for g in &r.per_goal {
        doc.push(Block::Heading(3, format!("Goal `{}`", g.goal)));
        doc.push(Block::Paragraph(format!(
            "Reached: base {}/{}, tuned {}/{}.",
            g.reached[0], g.trials[0], g.reached[1], g.trials[1]
        )));
        let mut rows: Vec<&MetricComparison> = g.rows.iter().collect();
        rows.push(&g.time_to_goal);
        doc.push(table_iv(&rows));
    }

    doc.push(Block::Heading(2, "Task and safety".into()));
    doc.push(safety(r));
    doc.push(Block::Paragraph(format!(
        "Over every sample of every trial with the controller. A failed solve is a status of SolverFailed, InvalidState, NotConfigured or no command (as in the validation); a budget fallback is BudgetFallback, the command the solver gives when its time budget runs out in the first QP. A collision is a sample with a sphere penetrating an obstacle (sphere-surface clearance < 0); a radius violation is a sample with a sphere centre closer than r_cs = {} m to an obstacle (the paper's sd ≥ r_cs). A deadline miss is a sample whose plant → controller → plant round trip exceeded {} ms, what the real-time plant counts. The time-to-goal interval takes the trials as independent.",
        num(r.sphere_radius_m),
        num(r.deadline_s * 1e3)
    )));

    doc.push(Block::Heading(2, "Figures".into()));
    for ((file, svg), g) in r.figures.iter().zip(svgs).zip(&m.plan.goals) {
        doc.push(Block::Figure(Figure {
            file: file.clone(),
            caption: format!(
                "Goal `{}` (paper Fig. 7): the isocentre path of every participant, base ξ (left) and tuned ξ (right), seen from above; the light-blue circle is the start, the red disc the goal region (radius {} m); a path ends in a black dot where it reached the goal, in a dark red ring where it ran out of time or was aborted; obstacles in grey.",
                g.name,
                num(g.radius)
            ),
            svg,
        }));
    }

    doc.push(Block::Heading(2, "Per trial".into()));
    doc.push(Block::Table {
        header: [
            "participant",
            "#",
            "goal",
            "label",
            "controller",
            "outcome",
            "time to goal (s)",
            "samples",
            "d_ob (m)",
            "f_cc",
            "min clearance (m)",
            "failed / fallback",
            "collision / radius samples",
        ]
        .map(str::to_owned)
        .to_vec(),
        rows: r.trials.iter().map(trial_row).collect(),
    });

    if !r.notes.is_empty() {
        doc.push(Block::Heading(2, "Notes".into()));
        doc.push(Block::List(r.notes.clone()));
    }
    doc.push(Block::Heading(2, "Reproducibility".into()));
    doc.push(Block::Paragraph(format!(
        "Every number is in {REPORT_JSON}, with the SHA-256 of each trial's log.csv. Rendered by tuner {}; render again (after more trials) with:",
        r.tuner_version
    )));
    let mut command = format!("tuner live-report {}", r.study.folder);
    if r.metric_settings.profile != autotune::metrics::MetricProfile::Default {
        command.push_str(&format!(" --metrics {}", r.metric_settings.profile.name()));
    }
    for p in &r.excluded {
        command.push_str(&format!(" --exclude {p}"));
    }
    doc.push(Block::Code(vec![command]));
    doc
}
