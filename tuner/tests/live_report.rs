//! `tuner live-report` on a study folder made of real closed-loop trials:
//! the MPC controller in-process with the plant (`closed_loop`), three
//! participants driving the default plan's goals with both controllers in
//! their seeded order, written with the study folder's own writers. The
//! report's numbers are checked against an independent computation from
//! the files, its figures and HTML for what they must contain, and broken
//! folders for the errors they must give.

mod tune_support;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use autotune::objective::METRIC_NAMES;
use autotune::xi::Xi;
use live_study::user_study::report::{LiveReport, ReportOptions, render};
use live_study::user_study::{
    ControllerRole, StudyControllers, StudyManifest, StudyPlan, TrialOutcome, TrialRecord,
    load_plan, participant_schedule, write_manifest, write_trial,
};
use shm_bridge::closed_loop;
use shm_bridge::control::{ControllerCore, MpcController};
use shm_bridge::plant::{Actuator, Advance, Plant};
use shm_bridge::{MovementLog, MovementSpec, PacingMode, Segment};
use tune_support::{failure, success, tuner};

const PARTICIPANTS: [&str; 3] = ["P01", "P02", "P03"];
/// Short trials keep the test fast: at most 45 s at 20 Hz.
const TIME_LIMIT_S: f64 = 45.0;

struct Trial {
    goal: usize,
    record: TrialRecord,
    log: MovementLog,
}

struct Study {
    manifest: StudyManifest,
    trials: Vec<Trial>,
}

fn plan() -> StudyPlan {
    let mut plan = load_plan(None, &fixtures::default_robot(), &fixtures::default_room()).unwrap();
    plan.time_limit_s = TIME_LIMIT_S;
    plan
}

fn mpc_core() -> ControllerCore<MpcController<'static>> {
    let robot = fixtures::default_robot().model;
    let esdf = fixtures::default_esdf();
    let layers = shm_bridge::control::leaked_layers(&esdf, &robot).unwrap();
    let mpc = MpcController::new(
        robot,
        esdf,
        Some(layers),
        controller::mpc::SolverSettings::default(),
    )
    .unwrap();
    ControllerCore::new(mpc)
}

/// A participant driving one trial live: each sample the joystick points
/// the isocentre at the target (each participant with their own speed and
/// a slight bias of aim), slowing down near it. The controller sees that
/// input in the plant's state; the trial is then replayed as a movement
/// of one segment per sample with exactly that input (the same states, so
/// the same trajectory), so that the log records the input the controller
/// saw. The trial ends on the first sample inside the goal region, or at
/// the time limit.
fn drive(
    core: &mut ControllerCore<MpcController<'static>>,
    goal: &live_study::user_study::Goal,
    participant: usize,
    id: u32,
) -> (MovementLog, TrialOutcome, Option<f64>) {
    let robot = fixtures::default_robot().model;
    let ts = robot.sample_time;
    let plant = || Plant::new(robot.clone(), fixtures::default_room(), Actuator::Ideal).unwrap();
    let speed = 0.16 + 0.02 * participant as f64;
    let bias = 0.2 * (participant as f64 - 1.0);
    let user = |q: &[f64; 3]| {
        let ee = controller::kinematics::ee_pose(&robot, q);
        let (dx, dy) = (goal.target[0] - ee[0], goal.target[1] - ee[1]);
        let aim = dy.atan2(dx) + bias;
        let v = speed.min(0.8 * dx.hypot(dy));
        (
            [v * aim.cos(), v * aim.sin(), 0.0],
            dx.hypot(dy) <= goal.radius,
        )
    };
    let samples = (TIME_LIMIT_S / ts).round() as usize;
    let mut live = plant();
    let mut state = live
        .begin(
            MovementSpec {
                id,
                initial_q: goal.start_q,
                segments: vec![Segment {
                    duration_s: TIME_LIMIT_S,
                    velocity: [0.0; 3],
                }],
            },
            PacingMode::Lockstep,
        )
        .unwrap();
    let mut input = Vec::new();
    loop {
        let (reference, reached) = user(&state.q);
        input.push(reference);
        state.reference_velocity = reference;
        let command = core.handle_state(&state).unwrap();
        if reached || input.len() == samples {
            break;
        }
        match live.advance(Some(&command), 0).unwrap() {
            Advance::Next(next) => state = next,
            Advance::Done { .. } => break,
        }
    }
    let movement = MovementSpec {
        id,
        initial_q: goal.start_q,
        segments: input
            .iter()
            .map(|&velocity| Segment {
                duration_s: ts,
                velocity,
            })
            .collect(),
    };
    let mut log = closed_loop::run_movement(&mut plant(), core, movement).unwrap();
    let inside = log.samples.iter().position(|s| user(&s.q).1);
    match inside {
        Some(k) => {
            log.samples.truncate(k + 1);
            let t = log.samples[k].time_s;
            (log, TrialOutcome::Reached, Some(t))
        }
        None => (log, TrialOutcome::TimeLimit, None),
    }
}

/// Every participant's trials, played once for all tests (they only write
/// them into their own folders).
fn study() -> &'static Study {
    static STUDY: OnceLock<Study> = OnceLock::new();
    STUDY.get_or_init(|| {
        let robot = fixtures::default_robot();
        let plan = plan();
        let controllers = StudyControllers {
            base: Xi::baseline(),
            tuned: Xi::paper_tuned(),
            tuned_source: "the paper's Table II".into(),
            base_source: "the paper's Table II".into(),
        };
        let mut core = mpc_core();
        let mut trials = Vec::new();
        for (p, participant) in PARTICIPANTS.iter().enumerate() {
            for slot in participant_schedule(&plan, participant) {
                let goal = &plan.goals[slot.goal];
                let params = controllers.params(slot.role);
                let reply = core.handle_config(&params.to_config());
                assert_eq!(reply.accepted, 1, "{}", reply.reason_text());
                let (log, outcome, time_to_goal_s) = drive(&mut core, goal, p, trials.len() as u32);
                let record = TrialRecord {
                    version: live_study::user_study::RECORD_VERSION,
                    participant: participant.to_string(),
                    index: slot.index,
                    goal: goal.name.clone(),
                    label: slot.label.to_string(),
                    role: slot.role,
                    params,
                    outcome,
                    time_to_goal_s,
                    samples: log.samples.len(),
                    started_utc: "20270101T000000Z".into(),
                    movement_outcome: format!("{:?}", log.outcome),
                    final_q: Some(log.final_q),
                    final_min_clearance: Some(log.final_min_clearance),
                    deadline_misses: Some(log.deadline_misses),
                    rejected_commands: Some(log.rejected_commands),
                    clamped_commands: Some(log.clamped_commands),
                };
                trials.push(Trial {
                    goal: slot.goal,
                    record,
                    log,
                });
            }
        }
        let manifest = StudyManifest {
            version: live_study::user_study::RECORD_VERSION,
            created_utc: "20270101T000000Z".into(),
            plan,
            controllers,
            robot: "robot.toml (embedded)".into(),
            room: "room.toml (embedded)".into(),
            sample_time_s: robot.model.sample_time,
            sphere_radius_m: robot
                .model
                .spheres
                .iter()
                .map(|s| s.radius)
                .fold(f64::INFINITY, f64::min),
        };
        Study { manifest, trials }
    })
}

/// Writes the study into a new folder `dir/study` and returns it.
fn write_study(dir: &Path) -> PathBuf {
    let s = study();
    let folder = dir.join("study");
    write_manifest(&folder, &s.manifest).unwrap();
    for t in &s.trials {
        write_trial(&folder, &s.manifest.plan, t.goal, &t.record, &t.log).unwrap();
    }
    folder
}

fn report_of(folder: &Path) -> LiveReport {
    let text = std::fs::read_to_string(folder.join("report.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// A rendered study, shared by the tests that only read it.
fn rendered() -> &'static (tempfile::TempDir, PathBuf, LiveReport) {
    static RENDERED: OnceLock<(tempfile::TempDir, PathBuf, LiveReport)> = OnceLock::new();
    RENDERED.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let folder = write_study(dir.path());
        render(&folder, &ReportOptions::default()).unwrap();
        let report = report_of(&folder);
        (dir, folder, report)
    })
}

fn trial_dir(folder: &Path, t: &Trial) -> PathBuf {
    live_study::user_study::trial_dir(folder, &study().manifest.plan, &t.record, t.goal)
}

#[test]
fn the_report_has_table_iv_for_every_metric_and_both_controllers() {
    let (_, folder, r) = rendered();
    for file in ["report.json", "report.md", "report.html"] {
        assert!(folder.join(file).is_file(), "{file}");
    }
    assert_eq!(r.participants.len(), 3);
    assert_eq!(r.trials.len(), 18);
    let names: Vec<&str> = r.table.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, METRIC_NAMES);
    for row in &r.table {
        let (b, t) = (row.base.unwrap(), row.tuned.unwrap());
        assert_eq!(
            (b.n, t.n),
            (3, 3),
            "{}: one value per participant",
            row.name
        );
        assert!(b.ci_half_width.is_some() && t.ci_half_width.is_some());
        assert_eq!(row.pairs, 3, "{}", row.name);
        assert!(
            row.paired.is_some() || row.paired_note.is_some(),
            "{}",
            row.name
        );
    }
    assert_eq!(r.per_goal.len(), 3);
    for g in &r.per_goal {
        assert_eq!(g.rows.len(), 6);
        assert_eq!(g.trials, [3, 3], "{}", g.goal);
        assert!(g.rows.iter().all(|c| c.pairs == 3), "{}", g.goal);
    }
    assert_eq!(r.controllers.len(), 2);
    assert_eq!(r.controllers[0].role, ControllerRole::Base);
    assert_eq!(r.controllers[1].role, ControllerRole::Tuned);
    assert!(r.controllers.iter().all(|c| c.trials == 9));
    // The label mapping is revealed per participant and matches the schedule.
    for p in &r.participants {
        let schedule = participant_schedule(&study().manifest.plan, &p.id);
        let a = schedule.iter().find(|s| s.label == 'A').unwrap().role;
        assert_eq!(p.label_a, Some(a));
        assert_ne!(p.label_a, p.label_b);
    }
    let md = std::fs::read_to_string(folder.join("report.md")).unwrap();
    for needle in [
        "Table IV: metrics over 3 participant(s)",
        "Blinding: labels A and B",
        "| P01 |",
        "With n = 3 participant(s)",
        "failed or fallback solves",
        "radius violations",
        "Goal `head end`",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}");
    }
    for name in METRIC_NAMES {
        assert!(
            md.contains(&format!("| {name} |")),
            "report.md lacks {name}"
        );
    }
    assert!(r.notes.is_empty(), "{:?}", r.notes);
}

/// Reads one column of a log as numbers, independently of the report.
fn column(path: &Path, name: &str) -> Vec<f64> {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let i = reader
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == name)
        .unwrap();
    reader
        .records()
        .map(|r| r.unwrap()[i].parse().unwrap())
        .collect()
}

#[test]
fn the_numbers_match_an_independent_computation_from_the_files() {
    let (_, folder, r) = rendered();
    let s = study();
    // d_ob: each trial's smallest sphere-centre distance, per participant
    // the mean over the goals, then the mean over participants and the
    // paired t of tuned − base (higher is better).
    let per_participant = |role: ControllerRole| -> Vec<f64> {
        PARTICIPANTS
            .iter()
            .map(|p| {
                let values: Vec<f64> = s
                    .trials
                    .iter()
                    .filter(|t| t.record.participant == *p && t.record.role == role)
                    .map(|t| {
                        column(&trial_dir(folder, t).join("log.csv"), "min_centre_distance")
                            .into_iter()
                            .fold(f64::INFINITY, f64::min)
                    })
                    .collect();
                values.iter().sum::<f64>() / values.len() as f64
            })
            .collect()
    };
    let (base, tuned) = (
        per_participant(ControllerRole::Base),
        per_participant(ControllerRole::Tuned),
    );
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let row = &r.table[0];
    assert_eq!(row.name, "d_ob");
    assert!((row.base.unwrap().mean - mean(&base)).abs() < 1e-12);
    assert!((row.tuned.unwrap().mean - mean(&tuned)).abs() < 1e-12);
    let d: Vec<f64> = tuned.iter().zip(&base).map(|(t, b)| t - b).collect();
    let sd = (d.iter().map(|x| (x - mean(&d)).powi(2)).sum::<f64>() / 2.0).sqrt();
    let t = mean(&d) / (sd / 3f64.sqrt());
    let paired = row.paired.unwrap();
    assert!(
        (paired.t - t).abs() < 1e-9 * t.abs().max(1.0),
        "{} vs {t}",
        paired.t
    );
    assert_eq!(paired.df, 2.0);
    // 95 % interval of base: t(0.975, 2) = 4.302653 (t tables).
    let sb = (base.iter().map(|x| (x - mean(&base)).powi(2)).sum::<f64>() / 2.0).sqrt();
    let half = 4.302_652_729_911_275 * sb / 3f64.sqrt();
    assert!((row.base.unwrap().ci_half_width.unwrap() - half).abs() < 1e-9);

    // Failed and fallback solves from the status column; time to goal and
    // goal reached from the records.
    for c in &r.controllers {
        let mine: Vec<&Trial> = s
            .trials
            .iter()
            .filter(|t| t.record.role == c.role)
            .collect();
        let statuses: Vec<f64> = mine
            .iter()
            .flat_map(|t| column(&trial_dir(folder, t).join("log.csv"), "status"))
            .collect();
        let failed = statuses
            .iter()
            .filter(|&&s| [2.0, 3.0, 4.0].contains(&s) || s > 7.0)
            .count();
        let fallback = statuses.iter().filter(|&&s| s == 7.0).count();
        assert_eq!(c.samples, statuses.len());
        assert_eq!((c.failed_solves, c.fallback_solves), (failed, fallback));
        let reached: Vec<f64> = mine
            .iter()
            .filter_map(|t| t.record.time_to_goal_s)
            .collect();
        assert_eq!(c.reached, reached.len());
        if let Some(ttg) = c.time_to_goal {
            assert!((ttg.mean - mean(&reached)).abs() < 1e-12);
        }
        let clearance = mine
            .iter()
            .flat_map(|t| column(&trial_dir(folder, t).join("log.csv"), "min_clearance"))
            .fold(f64::INFINITY, f64::min);
        assert_eq!(c.min_clearance, clearance);
        let below = mine
            .iter()
            .flat_map(|t| column(&trial_dir(folder, t).join("log.csv"), "min_centre_distance"))
            .filter(|&d| d < s.manifest.sphere_radius_m)
            .count();
        assert_eq!(c.radius_violation_samples, below);
        // In-process rollouts have no transport: every round trip is 0.
        assert_eq!(c.deadline_misses, 0);
        assert_eq!(r.deadline_s, 0.8 * s.manifest.sample_time_s);
    }
}

/// The `<polyline>`s drawn in a colour (axes are black) and the circles.
fn elements(text: &str) -> (usize, usize, usize) {
    let doc = roxmltree::Document::parse(text).expect("the SVG is well-formed XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let nodes: Vec<_> = doc.descendants().filter(|n| n.is_element()).collect();
    let count = |tag: &str| {
        nodes
            .iter()
            .filter(|n| n.tag_name().name() == tag && n.attribute("stroke") != Some("#000000"))
            .count()
    };
    (count("polyline"), count("circle"), count("polygon"))
}

#[test]
fn each_goal_has_a_figure_with_one_path_per_trial() {
    let (_, folder, r) = rendered();
    assert_eq!(
        r.figures,
        [
            "figures/paths-head-end.svg",
            "figures/paths-far-side.svg",
            "figures/paths-near-side.svg"
        ]
    );
    for (g, file) in r.figures.iter().enumerate() {
        let text = std::fs::read_to_string(folder.join(file)).unwrap();
        let trials = r.trials.iter().filter(|t| t.goal_index == g).count();
        assert_eq!(trials, 6);
        let (paths, circles, polygons) = elements(&text);
        assert_eq!(paths, trials, "{file}: a path per trial");
        assert_eq!(
            circles,
            2 + trials,
            "{file}: a start per panel, an end per path"
        );
        assert_eq!(polygons, 2, "{file}: the goal region in each panel");
    }
}

#[test]
fn the_html_is_self_contained() {
    let (_, folder, r) = rendered();
    let html = std::fs::read_to_string(folder.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert_eq!(html.matches("<svg").count(), r.figures.len());
    for external in [
        "<img", "<link", "<script", "src=", "href=", "url(", "@import",
    ] {
        assert!(!html.contains(external), "report.html has {external:?}");
    }
    let urls = html.matches("http://").count() + html.matches("https://").count();
    let namespaces = html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count();
    assert_eq!(urls, namespaces, "only the SVG namespace, which is a name");
}

#[test]
fn the_command_prints_a_summary_and_writes_to_out() {
    let dir = tempfile::tempdir().unwrap();
    let folder = write_study(dir.path());
    let out = success(&tuner(
        dir.path(),
        &[
            "live-report",
            "study",
            "--out",
            "elsewhere",
            "--exclude",
            "P03",
        ],
    ));
    assert!(
        out.contains("2 participant(s), 12 trial(s), 3 goal(s)"),
        "{out}"
    );
    assert!(
        out.contains(" base: reached ") && out.contains("tuned: reached "),
        "{out}"
    );
    assert!(out.contains("d_ob: base "), "{out}");
    assert!(out.contains("report: elsewhere/report.html"), "{out}");
    let r = report_of(&dir.path().join("elsewhere"));
    assert_eq!(r.excluded, ["P03"]);
    assert!(r.trials.iter().all(|t| t.participant != "P03"));
    assert!(
        dir.path()
            .join("elsewhere/figures/paths-far-side.svg")
            .is_file()
    );
    assert!(!folder.join("report.json").exists());
    let e = failure(&tuner(
        dir.path(),
        &["live-report", "study", "--exclude", "P9"],
    ));
    assert!(
        e.contains("--exclude P9: no trial of this participant"),
        "{e}"
    );
    let e = failure(&tuner(
        dir.path(),
        &["live-report", "study", "--deadline-ms", "0"],
    ));
    assert!(e.contains("--deadline-ms 0 must be a positive"), "{e}");
}

/// Renders a damaged copy of the study; returns the error.
fn broken(damage: impl FnOnce(&Path)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let folder = write_study(dir.path());
    damage(&folder);
    let e = render(&folder, &ReportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(!folder.join("report.json").exists(), "{e}");
    e
}

fn first_trial(folder: &Path) -> PathBuf {
    trial_dir(folder, &study().trials[0])
}

fn edit(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{} lacks {from:?}", path.display());
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

#[test]
fn bad_folders_give_errors_naming_the_file_and_the_problem() {
    let e = broken(|f| std::fs::remove_file(f.join("study.json")).unwrap());
    assert!(
        e.contains("study.json") && e.contains("not a study folder"),
        "{e}"
    );

    let e = broken(|f| {
        let json = first_trial(f).join("trial.json");
        edit(&json, "\"participant\"", "\"participant\": 1, \"x\"");
    });
    assert!(e.contains("trial.json"), "{e}");

    let e = broken(|f| {
        let log = first_trial(f).join("log.csv");
        let text = std::fs::read_to_string(&log).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
        let mut cells: Vec<&str> = lines[3].split(',').collect();
        cells[13] = "oops";
        lines[3] = cells.join(",");
        std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    });
    assert!(
        e.contains("log.csv") && e.contains("row 3") && e.contains("\"ee_x\""),
        "{e}"
    );

    let e = broken(|f| {
        let json = first_trial(f).join("trial.json");
        let goal = &study().trials[0].record.goal;
        edit(
            &json,
            &format!("\"goal\": \"{goal}\""),
            "\"goal\": \"roof\"",
        );
    });
    assert!(
        e.contains("trial.json") && e.contains("goal `roof` is not in the study plan"),
        "{e}"
    );

    let e = broken(|f| {
        let json = first_trial(f).join("trial.json");
        let n = study().trials[0].record.samples;
        edit(
            &json,
            &format!("\"samples\": {n}"),
            &format!("\"samples\": {}", n + 5),
        );
    });
    assert!(e.contains("log.csv") && e.contains("samples"), "{e}");

    let e = broken(|f| {
        std::fs::remove_dir_all(f.join("trials")).unwrap();
        std::fs::create_dir_all(f.join("trials/P01/00-head-end-A")).unwrap();
    });
    assert!(
        e.contains("trials") && e.contains("no trials recorded"),
        "{e}"
    );

    let e = broken(|f| std::fs::remove_file(first_trial(f).join("log.csv")).unwrap());
    assert!(e.contains("log.csv"), "{e}");

    let e = broken(|f| {
        edit(
            &f.join("study.json"),
            "room.toml (embedded)",
            "no-room.toml",
        )
    });
    assert!(
        e.contains("study.json") && e.contains("`no-room.toml`") && e.contains("--room"),
        "{e}"
    );
}

#[test]
fn an_interrupted_trial_is_left_out_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let folder = write_study(dir.path());
    std::fs::remove_file(first_trial(&folder).join("trial.json")).unwrap();
    let r = render(&folder, &ReportOptions::default()).unwrap().report;
    assert_eq!(r.trials.len(), 17);
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("interrupted") && n.contains("P01")),
        "{:?}",
        r.notes
    );
}

/// Rewrites one field of a trial's `trial.json`.
fn set_field(json: &Path, field: &str, value: serde_json::Value) {
    let mut record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    record[field] = value;
    std::fs::write(json, serde_json::to_string_pretty(&record).unwrap()).unwrap();
}

/// Rewrites one cell of a trial's `log.csv` (row 1 is the first after the header).
fn set_cell(log: &Path, row: usize, column: &str, value: &str) {
    let text = std::fs::read_to_string(log).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let index = lines[0].split(',').position(|c| c == column).unwrap();
    let mut cells: Vec<&str> = lines[row].split(',').collect();
    cells[index] = value;
    lines[row] = cells.join(",");
    std::fs::write(log, lines.join("\n") + "\n").unwrap();
}

#[test]
fn recorded_values_that_cannot_be_are_refused_naming_file_field_and_value() {
    let reached = study()
        .trials
        .iter()
        .find(|t| t.record.outcome == TrialOutcome::Reached)
        .expect("a trial that reached its goal");
    let e = broken(|f| {
        set_field(
            &trial_dir(f, reached).join("trial.json"),
            "time_to_goal_s",
            serde_json::json!(1e308),
        );
    });
    assert!(
        e.contains("trial.json")
            && e.contains("time_to_goal_s = 1")
            && e.contains(&format!("time_limit_s = {TIME_LIMIT_S}")),
        "{e}"
    );
    // Within the limit, but after the trial's last logged sample.
    let last = reached.log.samples.last().unwrap().time_s;
    let e = broken(|f| {
        set_field(
            &trial_dir(f, reached).join("trial.json"),
            "time_to_goal_s",
            serde_json::json!(last + 1.0),
        );
    });
    assert!(
        e.contains("trial.json") && e.contains("after the last row of log.csv"),
        "{e}"
    );
    let e = broken(|f| {
        set_cell(
            &first_trial(f).join("log.csv"),
            3,
            "min_centre_distance",
            "1e300",
        )
    });
    assert!(
        e.contains("log.csv")
            && e.contains("row 3: min_centre_distance = 1e300")
            && e.contains("exact room distances"),
        "{e}"
    );
    let e = broken(|f| set_cell(&first_trial(f).join("log.csv"), 3, "min_clearance", "0.5"));
    assert!(e.contains("row 3: min_clearance = 0.5"), "{e}");
    let e = broken(|f| set_cell(&first_trial(f).join("log.csv"), 3, "ee_x", "1000000"));
    assert!(
        e.contains("log.csv")
            && e.contains("row 3: ee_x = 1000000")
            && e.contains("forward kinematics"),
        "{e}"
    );
    let e = broken(|f| set_cell(&first_trial(f).join("log.csv"), 2, "ee_theta", "inf"));
    assert!(
        e.contains("row 2") && e.contains("\"ee_theta\"") && e.contains("not a finite number"),
        "{e}"
    );
    let e = broken(|f| {
        // JSON has no infinity: a number beyond f64's range stands for one.
        let json = first_trial(f).join("trial.json");
        set_field(&json, "final_q", serde_json::json!("beyond"));
        edit(&json, "\"beyond\"", "[1e400, 0.0, 0.0]");
    });
    assert!(e.contains("trial.json"), "{e}");
}
