//! End to end over real shared memory with the real node programs: a tiny
//! tuning run, `tuner validate --from` it on a few short held-out
//! movements, then the results folder: report.json against the logs, the
//! SVG figures as XML with one path per movement, the self-contained HTML,
//! `tuner report` regenerating the same files, and every damaged folder
//! refused with the reason. Plus `--params` with a movement file.

mod tune_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use autotune::rollout::RolloutOptions;
use autotune::tuning::{SearchBounds, Silent, TuneConfig, TuneResult, TunedParameters};
use autotune::validation::{DEFAULT_MOVEMENT_SEED, ValidationReport};
use bayesopt::Settings;
use tune_support::{failure, node_dir, short_movements, success, tuner};

const HELD_OUT: usize = 3;
const BUDGET: usize = 2;

struct Fixture {
    root: PathBuf,
    run: PathBuf,
    results: PathBuf,
    stdout: String,
}

/// One tuning run and one validation, shared by the tests of this file
/// (they only read it, or copy it before damaging it).
fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        // Folders of earlier runs whose process is gone are removed; a
        // concurrent run of this test keeps its own.
        for entry in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("validate-e2e-")
                && !Path::new("/proc").join(pid).exists()
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let root = tmp.join(format!("validate-e2e-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let run = root.join("run");
        let config = TuneConfig {
            out: run.clone(),
            resume: false,
            budget: Some(BUDGET),
            seed: 3,
            movements: short_movements(2, 3.0, 5),
            robot_path: None,
            room_path: None,
            robot: fixtures::default_robot(),
            bounds: SearchBounds::default(),
            tuned: TunedParameters::default(),
            initial_xi: autotune::xi::Xi::baseline(),
            rollout: RolloutOptions {
                binary_dir: Some(node_dir()),
                pin: false,
                ..RolloutOptions::default()
            },
            settings: Settings {
                initial_points: Some(2),
                candidates: 200,
                ..Settings::default()
            },
            scoring: autotune::objective::Scoring::for_robot(
                &fixtures::default_robot(),
                autotune::metrics::MetricProfile::Default,
            ),
            deterministic: false,
            selection_movements: short_movements(2, 3.0, 77),
            selection: autotune::tuning::SelectionSettings { candidates: 2 },
            multi: None,
            objectives_given: false,
        };
        autotune::tuning::run(&config, &mut Silent).unwrap();
        let results = root.join("validation");
        let nodes = node_dir();
        let stdout = success(&tuner(
            &root,
            &[
                "validate",
                "--from",
                "run",
                "--movement-count",
                &HELD_OUT.to_string(),
                "--movement-duration",
                "3",
                "--no-pin",
                "--node-dir",
                nodes.to_str().unwrap(),
                "--out",
                "validation",
            ],
        ));
        Fixture {
            root,
            run,
            results,
            stdout,
        }
    })
}

fn report(folder: &Path) -> ValidationReport {
    serde_json::from_str(&std::fs::read_to_string(folder.join("report.json")).unwrap()).unwrap()
}

/// A copy of the results folder to damage.
fn copy_results(name: &str) -> PathBuf {
    let f = fixture();
    let to = f.root.join(name);
    let _ = std::fs::remove_dir_all(&to);
    copy_dir(&f.results, &to);
    to
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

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
fn the_report_holds_both_sets_on_the_same_held_out_movements() {
    let f = fixture();
    let r = report(&f.results);
    let result: TuneResult =
        serde_json::from_str(&std::fs::read_to_string(f.run.join("result.json")).unwrap()).unwrap();
    assert_eq!(
        r.base.params.xi.to_array(),
        [25.0, 13.0, 1.0, 1.0, 1.0, 5.0, 20.0]
    );
    assert_eq!(Some(r.tuned.params.xi), result.best_xi);
    // J is normalized per movement by the base on the held-out movements
    // themselves (the run's scales belong to its training movements), and
    // says so; the run's scoring is the report's.
    let ids: Vec<u32> = r.movement_set.movements.iter().map(|m| m.id).collect();
    assert_eq!(
        r.scales.per_movement.keys().copied().collect::<Vec<_>>(),
        ids
    );
    assert_ne!(r.scales, result.scales);
    assert!(
        r.scales_source.contains("per-movement"),
        "{}",
        r.scales_source
    );
    let run = autotune::tuning::read_history(&f.run.join("history.jsonl")).unwrap();
    assert_eq!(r.scoring, run.header.scoring);
    // The paper's Table III from the same logs, beside the default one.
    let paper = r.paper_comparison.as_ref().expect("a paper-profile table");
    assert_eq!(paper.len(), r.comparison.len());
    assert_eq!(
        r.paper_scoring.map(|s| s.metrics.profile),
        Some(autotune::metrics::MetricProfile::Paper)
    );
    // The clearance profile: time within each threshold grows with it.
    for set in [&r.base, &r.tuned] {
        let shares: Vec<f64> = set
            .safety
            .clearance_profile
            .iter()
            .map(|c| c.percent_of_time)
            .collect();
        assert_eq!(shares.len(), 5);
        assert!(shares.windows(2).all(|w| w[0] <= w[1]), "{shares:?}");
    }
    // Held out: generated with the validation seed, not the training set.
    let set = &r.movement_set;
    assert_eq!(set.movements.len(), HELD_OUT);
    assert_eq!(set.generator.map(|g| g.seed), Some(DEFAULT_MOVEMENT_SEED));
    assert_eq!(set.held_out, Some(true));
    assert_eq!(r.base.movement_set_sha256, r.tuned.movement_set_sha256);

    // Table III: six metrics and J, n = movements, CIs around the means.
    assert_eq!(r.comparison.len(), 7);
    for row in &r.comparison {
        for s in [row.base, row.tuned].into_iter().flatten() {
            assert_eq!(s.n, HELD_OUT, "{}", row.name);
            let h = s.ci_half_width.unwrap();
            assert!(
                h >= 0.0 && s.min <= s.mean && s.mean <= s.max,
                "{}",
                row.name
            );
        }
        assert_eq!(row.pairs, HELD_OUT, "{}", row.name);
        // Every row has its tests, or says why not (t_ob is 0 everywhere
        // for collision-free sets).
        assert!(
            row.paired.is_some() || row.paired_note.is_some(),
            "{}",
            row.name
        );
        assert!(
            row.welch.is_some() || row.welch_note.is_some(),
            "{}",
            row.name
        );
    }
    // With per-movement scales a set's J is the geometric mean of its
    // movements' J_j, and the improvement is theirs.
    let (bj, tj) = (r.objective.base.unwrap(), r.objective.tuned.unwrap());
    for (set, j) in [(&r.base, bj), (&r.tuned, tj)] {
        let logs: Vec<f64> = set
            .movements
            .iter()
            .map(|m| m.objective.unwrap().ln())
            .collect();
        let geometric = (logs.iter().sum::<f64>() / logs.len() as f64).exp();
        assert!((geometric - j).abs() < 1e-12, "{geometric} vs {j}");
    }
    let improvement = r.objective.improvement_percent.unwrap();
    assert!((improvement - 100.0 * (bj - tj) / bj).abs() < 1e-9);

    // The numbers agree with the logs: d_ob is the smallest centre
    // distance of each movement's CSV.
    for s in [&r.base, &r.tuned] {
        assert_eq!(s.movements.len(), HELD_OUT);
        let mut samples = 0;
        for m in &s.movements {
            let csv = f
                .results
                .join(&s.log_dir)
                .join(format!("movement-{:03}.csv", m.summary.movement_id));
            let d = column(&csv, "min_centre_distance");
            samples += d.len();
            let d_ob = d.iter().copied().fold(f64::INFINITY, f64::min);
            assert_eq!(Some(d_ob), m.summary.metrics.map(|m| m.obstacle_proximity));
            assert_eq!(d.len(), 60, "3 s at Ts = 0.05 s");
        }
        assert_eq!(s.safety.samples, samples);
        assert_eq!(s.safety.movements, HELD_OUT);
        assert!(s.safety.failed_solve_percent >= 0.0);
        assert_eq!(
            s.safety.status_counts.values().sum::<usize>(),
            samples,
            "every sample has a status"
        );
    }

    // Reproducibility: seeds, hashes, machine, build, commands.
    let p = &r.reproducibility;
    assert!(p.seeds.iter().any(|s| s.value == DEFAULT_MOVEMENT_SEED));
    assert!(p.seeds.iter().any(|s| s.value == 3), "optimizer seed");
    for role in [
        "robot fixture",
        "room fixture",
        "ESDF table (controller)",
        "controller-node program",
    ] {
        let file = p
            .files
            .iter()
            .find(|h| h.role == role)
            .unwrap_or_else(|| panic!("{role}"));
        assert_eq!(file.sha256.len(), 64);
        assert!(file.sha256.chars().all(|c| c.is_ascii_hexdigit()));
    }
    assert!(p.logical_cpus.unwrap_or(0) >= 1);
    assert_eq!(
        p.build_profile,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
    );
    let has = |needle: &str| p.commands.iter().any(|c| c.contains(needle));
    let build = if cfg!(debug_assertions) {
        "cargo build --workspace"
    } else {
        "cargo build --release --workspace"
    };
    assert!(has(build), "{:?}", p.commands);
    assert!(has(&format!("cd {}", f.root.display())), "{:?}", p.commands);
    assert!(
        has(" validate --from run --movement-count 3 --movement-duration 3 --no-pin --node-dir "),
        "{:?}",
        p.commands
    );
    assert!(
        has("--out validation-rerun") && has(" report validation-rerun"),
        "{:?}",
        p.commands
    );
    assert!(
        has(" tune --seed 3 --budget 2 --initial 25,13,1,1,1,5,20 --movements run/movements.toml")
            && has("--bound Np=5:40")
            && has("--initial-points 2 --out run-rerun"),
        "{:?}",
        p.commands
    );
    // The convergence of the run is in the report.
    let run = r.tuning_run.as_ref().unwrap();
    assert_eq!(run.evaluations.len(), 1 + BUDGET);
    assert_eq!(run.best_index, result.best_index);

    // The command's summary names the report.
    assert!(
        f.stdout.contains("J: base") && f.stdout.contains("report.html"),
        "{}",
        f.stdout
    );
    // It leads with a verdict in words that agrees with the paired test of J.
    let first = f.stdout.lines().next().unwrap_or_default();
    let j_row = r.comparison.iter().find(|c| c.name == "J").unwrap();
    let p = j_row.paired.unwrap().p_one_tailed;
    let expected = if p < 0.05 {
        "significantly better"
    } else if 1.0 - p < 0.05 {
        "significantly worse"
    } else {
        "not significantly different"
    };
    assert!(first.contains(expected), "p = {p}: {first}");
    assert_eq!(first, autotune::report::j_verdict(&r));
    // The closest approach, as README and the study quote it, is in the report.
    let md = std::fs::read_to_string(f.root.join("validation/report.md")).unwrap();
    assert!(
        md.contains("closest approach"),
        "no closest approach in report.md"
    );
    // The machine's load during the rollouts is recorded and shown.
    let [start, end] = r
        .reproducibility
        .load_average
        .expect("/proc/loadavg is read");
    assert!(start >= 0.0 && end >= 0.0, "{start} {end}");
    // Other processes' share is measured apart from the run's own nodes:
    // at most every CPU of the machine.
    let other = r
        .reproducibility
        .other_work_cpus
        .expect("/proc/stat and getrusage are read");
    let cpus = r.reproducibility.logical_cpus.unwrap_or(64) as f64;
    assert!((0.0..=cpus + 0.5).contains(&other), "{other}");
    assert!(
        f.stdout.contains("Machine load: other processes kept")
            && f.stdout
                .contains("CPUs busy on average during the rollouts (1-minute load average"),
        "{}",
        f.stdout
    );
}

#[test]
fn the_markdown_has_tables_two_and_three_and_the_reproducibility_section() {
    let f = fixture();
    let md = std::fs::read_to_string(f.results.join("report.md")).unwrap();
    for needle in [
        "## Table II: parameters",
        "## Table III: metrics over 3 movements",
        "| base | 25 | 13 | 1 | 1 | 1 | 5 | 20 |",
        "## Safety and real time",
        "failed solves",
        "deadline misses",
        "collisions",
        "radius violations",
        "## Reproducibility",
        "CPU: ",
        "SHA-256",
        "```sh",
        "![figures/paths.svg](figures/paths.svg)",
        "![figures/movements.svg](figures/movements.svg)",
        "![figures/convergence.svg](figures/convergence.svg)",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}");
    }
    for metric in ["d_ob", "t_ob", "f_ps", "f_cc", "f_vs", "t_C"] {
        assert!(
            md.contains(&format!("| {metric} |")),
            "Table III lacks {metric}"
        );
    }
}

fn svg(folder: &Path, file: &str) -> String {
    std::fs::read_to_string(folder.join(file)).unwrap()
}

/// Counts elements by tag; `data_polylines` are polylines drawn in a
/// colour (axes and ticks are black).
struct Elements {
    data_polylines: usize,
    circles: usize,
}

fn elements(text: &str) -> Elements {
    let doc = roxmltree::Document::parse(text).expect("the SVG is well-formed XML");
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    let nodes: Vec<_> = doc.descendants().filter(|n| n.is_element()).collect();
    Elements {
        data_polylines: nodes
            .iter()
            .filter(|n| {
                n.tag_name().name() == "polyline" && n.attribute("stroke") != Some("#000000")
            })
            .count(),
        circles: nodes
            .iter()
            .filter(|n| n.tag_name().name() == "circle")
            .count(),
    }
}

#[test]
fn the_figures_are_xml_with_one_path_per_movement_and_set() {
    let f = fixture();
    let r = report(&f.results);
    let paths = elements(&svg(&f.results, "figures/paths.svg"));
    assert_eq!(
        paths.data_polylines,
        2 * HELD_OUT,
        "a path per movement and set"
    );
    assert_eq!(paths.circles, 4 * HELD_OUT, "a start and an end per path");

    let segments: usize = r
        .movement_set
        .movements
        .iter()
        .map(|m| m.segments.len())
        .sum();
    let movements = elements(&svg(&f.results, "figures/movements.svg"));
    assert_eq!(movements.data_polylines, segments, "an arrow per segment");
    assert_eq!(movements.circles, HELD_OUT, "a start per movement");

    let convergence = elements(&svg(&f.results, "figures/convergence.svg"));
    assert_eq!(convergence.data_polylines, 1, "the best-so-far line");
    let with_j = r
        .tuning_run
        .unwrap()
        .evaluations
        .iter()
        .filter(|e| e.objective.is_some())
        .count();
    assert_eq!(convergence.circles, with_j, "a dot per evaluation");
}

#[test]
fn the_html_is_self_contained() {
    let f = fixture();
    let html = std::fs::read_to_string(f.results.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert_eq!(html.matches("<svg").count(), 3, "the three figures inlined");
    for external in [
        "<img", "<link", "<script", "src=", "href=", "url(", "@import",
    ] {
        assert!(!html.contains(external), "report.html has {external:?}");
    }
    // The only URLs are the SVG namespace, which is a name, not a resource.
    let urls = html.matches("http").count();
    let namespaces = html.matches("xmlns=\"http://www.w3.org/2000/svg\"").count();
    assert_eq!(urls, namespaces);
    // Each inlined figure is the SVG file's element.
    for file in [
        "figures/paths.svg",
        "figures/movements.svg",
        "figures/convergence.svg",
    ] {
        let text = svg(&f.results, file);
        let element = &text[text.find("<svg").unwrap()..];
        assert!(html.contains(element.trim_end()), "{file} is not inlined");
    }
    // Tables II, III (default and paper definitions), J, safety, per
    // movement, hashes.
    assert_eq!(html.matches("<table>").count(), 7);
}

#[test]
fn tuner_report_regenerates_the_same_files_without_rerunning() {
    let f = fixture();
    let copy = copy_results("regenerated");
    let files = [
        "report.md",
        "report.html",
        "figures/paths.svg",
        "figures/movements.svg",
        "figures/convergence.svg",
    ];
    for file in files {
        std::fs::remove_file(copy.join(file)).unwrap();
    }
    let before: Vec<_> = std::fs::read_dir(copy.join("rollouts/base"))
        .unwrap()
        .collect();
    let out = success(&tuner(&f.root, &["report", "regenerated"]));
    assert!(out.contains("report.html"), "{out}");
    for file in files {
        assert_eq!(
            std::fs::read(copy.join(file)).unwrap(),
            std::fs::read(f.results.join(file)).unwrap(),
            "{file} differs after tuner report"
        );
    }
    // Nothing was rerun: the logs are untouched and no node log appeared.
    let after: Vec<_> = std::fs::read_dir(copy.join("rollouts/base"))
        .unwrap()
        .collect();
    assert_eq!(before.len(), after.len());
    assert_eq!(
        std::fs::read(copy.join("report.json")).unwrap(),
        std::fs::read(f.results.join("report.json")).unwrap()
    );
}

#[test]
fn a_missing_or_partial_results_folder_names_what_is_missing() {
    let f = fixture();
    let e = failure(&tuner(&f.root, &["report", "nowhere"]));
    assert!(
        e.contains("nowhere") && e.contains("no such results folder"),
        "{e}"
    );

    let copy = copy_results("partial");
    std::fs::remove_file(copy.join("rollouts/tuned/movement-001.csv")).unwrap();
    std::fs::remove_file(copy.join("movements.toml")).unwrap();
    let e = failure(&tuner(&f.root, &["report", "partial"]));
    assert!(
        e.contains(
            "results folder is incomplete, missing: movements.toml, rollouts/tuned/movement-001.csv"
        ),
        "{e}"
    );
    std::fs::remove_file(copy.join("report.json")).unwrap();
    let e = failure(&tuner(&f.root, &["report", "partial"]));
    assert!(e.contains("missing: report.json"), "{e}");

    // A tuning run folder is not a results folder, and the error says what to run.
    let e = failure(&tuner(&f.root, &["report", "run"]));
    assert!(
        e.contains("tuning run folder") && e.contains("tuner validate --from run"),
        "{e}"
    );

    let copy = copy_results("truncated-json");
    std::fs::write(copy.join("report.json"), "{\"version\": 1, \"base\": ").unwrap();
    let e = failure(&tuner(&f.root, &["report", "truncated-json"]));
    assert!(
        e.contains("report.json") && e.contains("not a validation report.json"),
        "{e}"
    );
}

#[test]
fn sets_on_different_movements_are_refused() {
    let f = fixture();
    // The tuned set's recorded movement-set hash differs.
    let copy = copy_results("other-hash");
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(copy.join("report.json")).unwrap()).unwrap();
    value["tuned"]["movement_set_sha256"] = serde_json::Value::String("0".repeat(64));
    std::fs::write(copy.join("report.json"), value.to_string()).unwrap();
    let e = failure(&tuner(&f.root, &["report", "other-hash"]));
    assert!(
        e.contains("different movement sets") && e.contains("tuned"),
        "{e}"
    );

    // A tuned log played on another movement.
    let copy = copy_results("other-log");
    std::fs::copy(
        copy.join("rollouts/tuned/movement-000.csv"),
        copy.join("rollouts/tuned/movement-001.csv"),
    )
    .unwrap();
    let e = failure(&tuner(&f.root, &["report", "other-log"]));
    assert!(
        e.contains("different movement sets") && e.contains("rollouts/tuned/movement-001.csv"),
        "{e}"
    );

    // movements.toml replaced by another set.
    let copy = copy_results("other-movements");
    std::fs::copy(f.run.join("movements.toml"), copy.join("movements.toml")).unwrap();
    let e = failure(&tuner(&f.root, &["report", "other-movements"]));
    assert!(
        e.contains("different movement sets") && e.contains("movements.toml"),
        "{e}"
    );
    // Nothing was rendered into a refused folder.
    let md = std::fs::read(copy.join("report.md")).unwrap();
    assert_eq!(md, std::fs::read(f.results.join("report.md")).unwrap());
}

#[test]
fn params_and_a_movement_file_validate_with_the_base_sets_scales() {
    let f = fixture();
    let dir = f.root.join("params");
    std::fs::create_dir_all(&dir).unwrap();
    let movements = short_movements(2, 2.0, 77);
    autotune::movements::save(&dir.join("held-out.toml"), &movements, None).unwrap();
    let nodes = node_dir();
    success(&tuner(
        &dir,
        &[
            "validate",
            "--params",
            "Np=21,Nc=5,Qx=3.047,Qy=0.62117,Qtheta=5.9981,c1=7.3219,c2=20.138",
            "--movements",
            "held-out.toml",
            "--no-pin",
            "--node-dir",
            nodes.to_str().unwrap(),
            "--out",
            "out",
        ],
    ));
    let r = report(&dir.join("out"));
    assert_eq!(
        r.tuned.params.xi.to_array(),
        [21.0, 5.0, 3.047, 0.62117, 5.9981, 7.3219, 20.138]
    );
    assert!(
        r.scales_source.contains("base rollout"),
        "{}",
        r.scales_source
    );
    assert_eq!(r.movement_set.movements, movements);
    assert_eq!(
        (r.movement_set.generator, r.movement_set.held_out),
        (None, None)
    );
    assert!(r.tuning_run.is_none());
    // Self-scaled: J(base) is 1 less the weight of metrics at their floor.
    let j = r.objective.base.unwrap();
    assert!(j <= 1.0 + 1e-9 && j > 0.3, "{j}");
    assert!(!dir.join("out/figures/convergence.svg").exists());
    let md = std::fs::read_to_string(dir.join("out/report.md")).unwrap();
    assert!(
        md.contains("| tuned | 21 | 5 | 3.047 | 0.62117 | 5.9981 | 7.3219 | 20.138 |"),
        "{md}"
    );
    let paths = elements(&svg(&dir.join("out"), "figures/paths.svg"));
    assert_eq!(paths.data_polylines, 4);
}

#[test]
fn the_reports_commands_reproduce_every_metric_but_the_timing() {
    let f = fixture();
    let r = report(&f.results);
    let commands = &r.reproducibility.commands;
    let cwd = commands
        .iter()
        .find_map(|c| c.strip_prefix("cd "))
        .expect("a cd line");
    let validate = commands
        .iter()
        .find(|c| c.contains(" validate "))
        .expect("a validate line");
    // The test's paths need no shell quoting, so splitting on spaces is exact.
    assert!(!validate.contains('\''), "{validate}");
    let words: Vec<&str> = validate.split(' ').collect();
    let output = Command::new(words[0])
        .args(&words[1..])
        .current_dir(cwd)
        .output()
        .unwrap();
    success(&output);
    let again = report(&f.root.join("validation-rerun"));
    assert_eq!(again.movement_set.sha256, r.movement_set.sha256);
    // The scales repeat but for t_C's, which is measured.
    let untimed = |s: &autotune::objective::Scales| -> Vec<[f64; 5]> {
        std::iter::once(&s.values)
            .chain(s.per_movement.values())
            .map(|v| core::array::from_fn(|h| v[h]))
            .collect()
    };
    assert_eq!(untimed(&again.scales), untimed(&r.scales));
    for (first, second) in [(&r.base, &again.base), (&r.tuned, &again.tuned)] {
        assert_eq!(first.params, second.params);
        for (a, b) in first.movements.iter().zip(&second.movements) {
            let (a, b) = (a.summary.metrics.unwrap(), b.summary.metrics.unwrap());
            // Lockstep: everything but the measured computation time repeats.
            assert_eq!(
                (
                    a.obstacle_proximity,
                    a.time_near_obstacles,
                    a.path_smoothness
                ),
                (
                    b.obstacle_proximity,
                    b.time_near_obstacles,
                    b.path_smoothness
                )
            );
            assert_eq!(
                (a.curvature_change, a.velocity_smoothness),
                (b.curvature_change, b.velocity_smoothness)
            );
        }
    }
    let report_line = commands
        .iter()
        .find(|c| c.contains(" report "))
        .expect("a report line");
    let words: Vec<&str> = report_line.split(' ').collect();
    success(
        &Command::new(words[0])
            .args(&words[1..])
            .current_dir(cwd)
            .output()
            .unwrap(),
    );
}
