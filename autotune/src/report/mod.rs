//! The validation report: `report.md`, a self-contained `report.html` (the
//! SVG figures inlined, no external resource) and `figures/*.svg`, rendered
//! from a results folder of [`crate::validation`] — its `report.json`, its
//! `movements.toml` and its rollout logs — without rerunning anything.
//!
//! Before rendering, [`load`] checks the folder: every file it needs is
//! there (all missing ones are named at once), `movements.toml` is the file
//! the report was made with, both sets were run on that movement set (by
//! hash), and every log was played on its movement (start configuration
//! and reference velocity of every row).

pub mod figures;

use std::path::{Path, PathBuf};

use crate::repro::sha256_hex;
use crate::validation::{
    REPORT_VERSION, SetResult, ValidationError, ValidationReport, movement_set_sha256,
};
use document::document;
pub use document::{
    OTHER_WORK_CAVEAT, OTHER_WORK_SHARE, display_unit, j_verdict, load_note,
    other_work_was_running, xi_row,
};
use figures::PathTrace;

pub mod blocks;
mod document;
pub use blocks::html_escape;
use blocks::{Figure, to_html, to_markdown};

/// The figure files, relative to the results folder.
pub const PATHS_FIGURE: &str = "figures/paths.svg";
/// The movement-set figure.
pub const MOVEMENTS_FIGURE: &str = "figures/movements.svg";
/// The convergence figure (only with a tuning run).
pub const CONVERGENCE_FIGURE: &str = "figures/convergence.svg";

/// A results folder, read and checked.
#[derive(Clone, Debug)]
pub struct ResultsFolder {
    /// The folder.
    pub folder: PathBuf,
    /// Its `report.json`.
    pub report: ValidationReport,
    /// The base set's end-effector paths, in movement order.
    pub base_paths: Vec<PathTrace>,
    /// The tuned set's paths.
    pub tuned_paths: Vec<PathTrace>,
}

/// What [`render`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    /// `report.md`.
    pub markdown: PathBuf,
    /// `report.html`.
    pub html: PathBuf,
    /// The SVG figures.
    pub figures: Vec<PathBuf>,
}

fn file_error(path: &Path, e: impl std::fmt::Display) -> ValidationError {
    ValidationError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

fn log_file(set: &SetResult, id: u32) -> String {
    format!("{}/movement-{id:03}.csv", set.log_dir)
}

/// Reads one rollout CSV and checks that it was played on `spec`.
fn read_trace(
    path: &Path,
    name: &str,
    spec: &shm_bridge::MovementSpec,
    sample_time: f64,
    failed: bool,
) -> Result<PathTrace, ValidationError> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| file_error(path, e))?;
    let header = reader.headers().map_err(|e| file_error(path, e))?.clone();
    let column = |c: &str| {
        header.iter().position(|h| h == c).ok_or_else(|| {
            file_error(
                path,
                format!("no column {c:?} (expected the columns of docs/ROLLOUTS.md)"),
            )
        })
    };
    let [x, y, q1, q2, q3, vx, vy, w] = [
        "ee_x",
        "ee_y",
        "q1",
        "q2",
        "q3",
        "ref_vx",
        "ref_vy",
        "ref_omega",
    ]
    .map(column);
    let (x, y, q, v) = (x?, y?, [q1?, q2?, q3?], [vx?, vy?, w?]);
    let mut points = Vec::new();
    for (k, row) in reader.records().enumerate() {
        let row = row.map_err(|e| file_error(path, e))?;
        let value = |i: usize| -> Result<f64, ValidationError> {
            row.get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| {
                    file_error(
                        path,
                        format!(
                            "row {}: column {:?} is not a number",
                            k + 1,
                            header.get(i).unwrap_or("")
                        ),
                    )
                })
        };
        let reference = [value(v[0])?, value(v[1])?, value(v[2])?];
        if reference != spec.reference_velocity(k, sample_time) {
            return Err(ValidationError::DifferentMovementSets(format!(
                "{name} row {} has reference velocity {reference:?}, movement {} of movements.toml asks for {:?}",
                k + 1,
                spec.id,
                spec.reference_velocity(k, sample_time)
            )));
        }
        if k == 0 {
            let q0 = [value(q[0])?, value(q[1])?, value(q[2])?];
            if q0 != spec.initial_q {
                return Err(ValidationError::DifferentMovementSets(format!(
                    "{name} starts at q = {q0:?}, movement {} of movements.toml at {:?}",
                    spec.id, spec.initial_q
                )));
            }
        }
        points.push((value(x)?, value(y)?));
    }
    if points.len() > spec.sample_count(sample_time) {
        return Err(ValidationError::DifferentMovementSets(format!(
            "{name} has {} rows, movement {} of movements.toml has {} samples",
            points.len(),
            spec.id,
            spec.sample_count(sample_time)
        )));
    }
    Ok(PathTrace {
        movement_id: spec.id,
        points,
        failed,
    })
}

/// Reads and checks a results folder (see the module docs).
pub fn load(folder: &Path) -> Result<ResultsFolder, ValidationError> {
    if !folder.is_dir() {
        return Err(file_error(folder, "no such results folder"));
    }
    let report_path = folder.join("report.json");
    if !report_path.is_file() {
        if folder.join("history.jsonl").is_file() {
            return Err(ValidationError::Input(format!(
                "{}: this is a tuning run folder, not a validation results folder (no report.json); run `tuner validate --from {}` first",
                folder.display(),
                folder.display()
            )));
        }
        return Err(ValidationError::Missing {
            folder: folder.to_path_buf(),
            what: "results folder",
            missing: vec!["report.json".into()],
        });
    }
    let text = std::fs::read_to_string(&report_path).map_err(|e| file_error(&report_path, e))?;
    let version: Option<u64> = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("version")?.as_u64());
    if version.is_some_and(|v| v != u64::from(REPORT_VERSION)) {
        return Err(file_error(
            &report_path,
            format!(
                "report version {} is not supported (this build reads {REPORT_VERSION})",
                version.unwrap_or_default()
            ),
        ));
    }
    let report: ValidationReport = serde_json::from_str(&text)
        .map_err(|e| file_error(&report_path, format!("not a validation report.json: {e}")))?;
    let set = &report.movement_set;
    let mut missing = Vec::new();
    if !folder.join(&set.file).is_file() {
        missing.push(set.file.clone());
    }
    for s in [&report.base, &report.tuned] {
        for m in &set.movements {
            let file = log_file(s, m.id);
            if !folder.join(&file).is_file() {
                missing.push(file);
            }
        }
    }
    if !missing.is_empty() {
        return Err(ValidationError::Missing {
            folder: folder.to_path_buf(),
            what: "results folder",
            missing,
        });
    }
    let movements_path = folder.join(&set.file);
    let bytes = std::fs::read(&movements_path).map_err(|e| file_error(&movements_path, e))?;
    if sha256_hex(&bytes) != set.file_sha256 {
        return Err(ValidationError::DifferentMovementSets(format!(
            "{} is not the file the report was made with (its SHA-256 differs from report.json's movement_set.file_sha256)",
            movements_path.display()
        )));
    }
    let content = movement_set_sha256(&set.movements);
    for (what, hash) in [
        ("the report's movement set", &set.sha256),
        ("base", &report.base.movement_set_sha256),
        ("tuned", &report.tuned.movement_set_sha256),
    ] {
        if *hash != content {
            return Err(ValidationError::DifferentMovementSets(format!(
                "{what} has movement-set hash {hash}, the movements in report.json hash to {content}"
            )));
        }
    }
    if set.start_poses.len() != set.movements.len() {
        return Err(file_error(
            &report_path,
            format!(
                "movement_set has {} movements but {} start poses",
                set.movements.len(),
                set.start_poses.len()
            ),
        ));
    }
    let ts = report.rollout.sample_time_s;
    let traces = |s: &SetResult| -> Result<Vec<PathTrace>, ValidationError> {
        if s.movements.len() != set.movements.len() {
            return Err(ValidationError::DifferentMovementSets(format!(
                "{} has {} movement records, the movement set {}",
                s.label,
                s.movements.len(),
                set.movements.len()
            )));
        }
        set.movements
            .iter()
            .zip(&s.movements)
            .map(|(m, r)| {
                if r.summary.movement_id != m.id {
                    return Err(ValidationError::DifferentMovementSets(format!(
                        "{} record of movement {} stands where movements.toml has movement {}",
                        s.label, r.summary.movement_id, m.id
                    )));
                }
                let file = log_file(s, m.id);
                read_trace(&folder.join(&file), &file, m, ts, !r.summary.success)
            })
            .collect()
    };
    let base_paths = traces(&report.base)?;
    let tuned_paths = traces(&report.tuned)?;
    Ok(ResultsFolder {
        folder: folder.to_path_buf(),
        report,
        base_paths,
        tuned_paths,
    })
}

/// Checks a results folder and writes `report.md`, `report.html` and the
/// SVG figures into it.
pub fn render(folder: &Path) -> Result<Rendered, ValidationError> {
    let results = load(folder)?;
    let r = &results.report;
    let mut svgs = vec![
        (
            PATHS_FIGURE,
            "End-effector paths seen from above, base (left) and tuned (right), on the same movements (paper Fig. 7). Light-blue circles: starts; black dots: ends; obstacles in grey.",
            figures::paths_svg(&r.room, &results.base_paths, &results.tuned_paths),
        ),
        (
            MOVEMENTS_FIGURE,
            "The held-out movement set (paper Fig. 4): each reference velocity as the end-effector displacement it asks for, chained from the start; first vector red, second orange.",
            figures::movements_svg(&r.room, &r.movement_set),
        ),
    ];
    if let Some(run) = &r.tuning_run {
        svgs.push((
            CONVERGENCE_FIGURE,
            "Bayesian optimization on the training set: J of every evaluation (filled: feasible, hollow red: infeasible) and the best feasible J so far.",
            figures::convergence_svg(&run.evaluations),
        ));
    }
    let figures_dir = folder.join("figures");
    std::fs::create_dir_all(&figures_dir).map_err(|e| file_error(&figures_dir, e))?;
    let mut written = Vec::new();
    let mut figures = Vec::new();
    for (file, caption, svg) in svgs {
        let path = folder.join(file);
        let svg = svg.map_err(|e| file_error(&path, e))?;
        std::fs::write(&path, &svg).map_err(|e| file_error(&path, e))?;
        written.push(path);
        figures.push(Figure {
            file: file.to_owned(),
            caption: caption.to_owned(),
            svg,
        });
    }
    let doc = document(r, figures);
    let markdown = folder.join("report.md");
    std::fs::write(&markdown, to_markdown(&doc)).map_err(|e| file_error(&markdown, e))?;
    let html = folder.join("report.html");
    std::fs::write(&html, to_html(&doc, "Validation report")).map_err(|e| file_error(&html, e))?;
    Ok(Rendered {
        markdown,
        html,
        figures: written,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{num, param};
    use blocks::Block;

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(num(38.3812), "38.38");
        assert_eq!(num(0.6812), "0.6812");
        assert_eq!(num(1.2e-5), "1.20e-5");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(-0.0), "0");
        assert_eq!(num(1234.4), "1234");
        assert_eq!(num(f64::NAN), "-");
        assert_eq!(crate::format::p_value(0.00001), "< 0.0001");
        assert_eq!(param(2.592591055295124), "2.5926");
        assert_eq!(param(0.17174226523407843), "0.17174");
        assert_eq!(param(45.88642988131649), "45.886");
        assert_eq!(param(0.62117), "0.62117");
        assert_eq!((param(25.0), param(0.5)), ("25".into(), "0.5".into()));
    }

    #[test]
    fn html_is_escaped_and_markdown_tables_keep_their_columns() {
        assert_eq!(html_escape("a<b & \"c\""), "a&lt;b &amp; &quot;c&quot;");
        let doc = vec![Block::Table {
            header: vec!["a".into(), "b".into()],
            rows: vec![vec!["x|y".into(), "z".into()]],
        }];
        let md = to_markdown(&doc);
        assert!(md.contains("| x\\|y | z |"), "{md}");
        let html = to_html(&doc, "t");
        assert!(html.contains("<td>x|y</td>"), "{html}");
    }
}
