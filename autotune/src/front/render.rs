//! The front's report: `front.md`, a self-contained `front.html` and
//! `figures/front-*.svg` in the run folder, from `front.json` alone: one
//! scatter plot per pair of objectives (every evaluation, the front, and
//! the marked reference ξ), the hypervolume over evaluations, and the
//! table of the points with their held-out validation.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::records::{Front, file_error};
use crate::report::blocks::{Block, Figure, to_html, to_markdown};
use crate::svg::{FigureError, error};
use crate::validation::ValidationError;

const EVALUATED: RGBColor = RGBColor(170, 170, 170);
const INFEASIBLE: RGBColor = RGBColor(200, 0, 0);
const FRONT: RGBColor = RGBColor(31, 119, 180);
/// Baseline, paper tuned, single-objective.
const MARKERS: [RGBColor; 3] = [
    RGBColor(0, 0, 0),
    RGBColor(40, 160, 40),
    RGBColor(230, 110, 20),
];

/// What [`render`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFront {
    /// `front.md`.
    pub markdown: PathBuf,
    /// `front.html`.
    pub html: PathBuf,
    /// The SVG figures.
    pub figures: Vec<PathBuf>,
}

/// The range of some values, padded by 5 % (a unit range when empty).
fn padded(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9 * hi.abs().max(1e-12));
    (lo - pad, hi + pad)
}

/// The scatter plot of objectives `a` and `b` (shown values): every
/// evaluation (grey, infeasible hollow red), the front (blue, numbered)
/// and the markers.
pub fn pair_svg(front: &Front, a: usize, b: usize) -> Result<String, FigureError> {
    let o = &front.objectives;
    let shown = |v: &[f64]| (o.shown(a, v[a]), o.shown(b, v[b]));
    let mut all: Vec<(f64, f64)> = front
        .evaluated
        .iter()
        .filter_map(|e| e.values.as_deref().map(shown))
        .collect();
    all.extend(
        front
            .markers
            .iter()
            .filter_map(|m| m.values.as_deref().map(shown)),
    );
    let (x0, x1) = padded(all.iter().map(|p| p.0));
    let (y0, y1) = padded(all.iter().map(|p| p.1));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 460)).into_drawing_area();
        root.fill(&WHITE).map_err(error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{} against {}", front.labels[b], front.labels[a]),
                ("sans-serif", 14),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(error)?;
        chart
            .configure_mesh()
            .x_desc(front.labels[a].as_str())
            .y_desc(front.labels[b].as_str())
            .light_line_style(BLACK.mix(0.05))
            .draw()
            .map_err(error)?;
        chart
            .draw_series(front.evaluated.iter().filter_map(|e| {
                let p = shown(e.values.as_deref()?);
                let style = if e.feasible {
                    EVALUATED.filled()
                } else {
                    INFEASIBLE.stroke_width(1)
                };
                Some(Circle::new(p, 3, style))
            }))
            .map_err(error)?
            .label("evaluations (hollow red: infeasible)")
            .legend(|(x, y)| Circle::new((x + 8, y), 3, EVALUATED.filled()));
        chart
            .draw_series(front.points.iter().map(|p| {
                let (x, y) = shown(&p.values);
                EmptyElement::at((x, y))
                    + Circle::new((0, 0), 5, FRONT.filled())
                    + Text::new(p.point.to_string(), (6, -12), ("sans-serif", 11))
            }))
            .map_err(error)?
            .label("front (numbered as tuner pick --index)")
            .legend(|(x, y)| Circle::new((x + 8, y), 5, FRONT.filled()));
        for (marker, colour) in front.markers.iter().zip(MARKERS) {
            let Some(v) = marker.values.as_deref() else {
                continue;
            };
            let p = shown(v);
            chart
                .draw_series(std::iter::once(TriangleMarker::new(p, 7, colour.filled())))
                .map_err(error)?
                .label(marker.label.clone())
                .legend(move |(x, y)| TriangleMarker::new((x + 8, y), 6, colour.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(error)?;
        root.present().map_err(error)?;
    }
    Ok(svg)
}

/// The hypervolume of the feasible evaluations after each evaluation.
pub fn hypervolume_svg(front: &Front) -> Result<String, FigureError> {
    let trace = &front.hypervolume_trace;
    let (_, hi) = padded(trace.iter().copied().chain([0.0]));
    let last = trace.len().max(1) as i32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 360)).into_drawing_area();
        root.fill(&WHITE).map_err(error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Hypervolume of the feasible evaluations so far",
                ("sans-serif", 14),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(-1..last, 0.0..hi.max(1e-12))
            .map_err(error)?;
        chart
            .configure_mesh()
            .x_desc("evaluation (0: initial ξ)")
            .y_desc("hypervolume")
            .light_line_style(BLACK.mix(0.05))
            .draw()
            .map_err(error)?;
        chart
            .draw_series(LineSeries::new(
                trace.iter().enumerate().map(|(i, h)| (i as i32, *h)),
                FRONT.stroke_width(2),
            ))
            .map_err(error)?;
        root.present().map_err(error)?;
    }
    Ok(svg)
}

fn num(v: f64) -> String {
    crate::format::num(v)
}

/// The report's blocks.
fn document(front: &Front, figures: Vec<Figure>) -> Vec<Block> {
    let mut doc = vec![Block::Heading(
        1,
        "Multi-objective tuning: the front".into(),
    )];
    doc.push(Block::Paragraph(format!(
        "Objectives {} (all minimized by the optimizer; the closest approach is shown positive, more is better), proposals by {}. {} evaluations, {} feasible; the front has {} points. Hypervolume {} below the reference point {}.{}",
        front.objectives.names(),
        front.proposal_rule(),
        front.evaluations,
        front.feasible_evaluations,
        front.points.len(),
        num(front.hypervolume),
        front.reference_point.as_ref().map_or("(none: no feasible evaluation)".into(), |r| format!(
            "({})",
            r.iter().map(|v| num(*v)).collect::<Vec<_>>().join(", ")
        )),
        front.mean_proposal_s.map_or(String::new(), |s| format!(" Mean proposal time {} s.", num(s)))
    )));
    let mut header: Vec<String> = vec!["point".into(), "evaluation".into()];
    header.extend(front.labels.iter().cloned());
    header.push("training J".into());
    for set in &front.held_out {
        header.push(format!(
            "{} ({} movements): J change, paired p, better on",
            set.name, set.movements
        ));
        header.push(format!("{}: collisions", set.name));
    }
    header.push("ξ".into());
    let rows = front
        .points
        .iter()
        .map(|p| {
            let mut row = vec![p.point.to_string(), p.index.to_string()];
            row.extend(p.shown.iter().map(|v| num(*v)));
            row.push(p.training_j.map_or("-".into(), num));
            for v in &p.validation {
                row.push(format!(
                    "{} %, p {}, {}/{}",
                    v.improvement_percent
                        .map_or("-".into(), |x| format!("{x:.1}")),
                    v.j_paired_p.map_or("-".into(), |x| format!("{x:.4}")),
                    v.movements_better,
                    v.movements_compared
                ));
                row.push(v.collision_movements.to_string());
            }
            row.push(p.xi.to_string());
            row
        })
        .collect();
    doc.push(Block::Heading(2, "Points".into()));
    doc.push(Block::Paragraph(
        "Values on the training movements. Each point is validated against the paper's baseline on the held-out sets with `tuner validate`'s statistics (J improvement, one-tailed paired t-test of the per-movement J); the full Table III of each is in front.json and in its folder front/<set>/point-<evaluation>/ (`tuner report` renders it).".into(),
    ));
    doc.push(Block::Table { header, rows });
    let mut header: Vec<String> = vec!["marked ξ".into()];
    header.extend(front.labels.iter().cloned());
    header.push("feasible".into());
    let rows = front
        .markers
        .iter()
        .map(|m| {
            let mut row = vec![format!("{} ({})", m.label, m.source)];
            match &m.values {
                Some(v) => row.extend(
                    v.iter()
                        .enumerate()
                        .map(|(k, x)| num(front.objectives.shown(k, *x))),
                ),
                None => row.extend(front.labels.iter().map(|_| "-".to_owned())),
            }
            row.push(if m.feasible { "yes" } else { "no" }.into());
            row
        })
        .collect();
    doc.push(Block::Table { header, rows });
    doc.push(Block::Heading(2, "Figures".into()));
    doc.extend(figures.into_iter().map(Block::Figure));
    doc.push(Block::Paragraph(
        "Pick a point with `tuner pick <run> --index K` or `--rule \"best performance with closest >= 150 mm\"`: it becomes result.json's best ξ (read by `tuner validate --from` and `tuner live --from`) and picked.h (the C ABI's structs).".into(),
    ));
    doc
}

/// Writes the front's report into the run folder.
pub fn render(run: &Path, front: &Front) -> Result<RenderedFront, ValidationError> {
    let dir = run.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| file_error(&dir, e))?;
    let n = front.objectives.objectives.len();
    let mut figures = Vec::new();
    let figure_error = |e: FigureError| ValidationError::Input(e.to_string());
    for a in 0..n {
        for b in a + 1..n {
            let names = &front.objectives.objectives;
            figures.push(Figure {
                file: format!("figures/front-{}-{}.svg", names[a].name(), names[b].name()),
                caption: format!(
                    "{} against {}: every evaluation on the training movements, the front numbered, and the marked ξ (triangles).",
                    front.labels[b], front.labels[a]
                ),
                svg: pair_svg(front, a, b).map_err(figure_error)?,
            });
        }
    }
    figures.push(Figure {
        file: "figures/front-hypervolume.svg".into(),
        caption: "Hypervolume of the feasible evaluations after each evaluation, below the front's reference point.".into(),
        svg: hypervolume_svg(front).map_err(figure_error)?,
    });
    let mut written = Vec::new();
    for f in &figures {
        let path = run.join(&f.file);
        std::fs::write(&path, &f.svg).map_err(|e| file_error(&path, e))?;
        written.push(path);
    }
    let doc = document(front, figures);
    let markdown = run.join("front.md");
    std::fs::write(&markdown, to_markdown(&doc)).map_err(|e| file_error(&markdown, e))?;
    let html = run.join("front.html");
    std::fs::write(&html, to_html(&doc, "Multi-objective tuning: the front"))
        .map_err(|e| file_error(&html, e))?;
    Ok(RenderedFront {
        markdown,
        html,
        figures: written,
    })
}
