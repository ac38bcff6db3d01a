//! `tuner pick`: one point of a multi-objective run's front made the run's
//! result, by its number or by a rule, and written where the other tools
//! read a tuned ξ.
//!
//! # The rule
//! `best <objective> [with <objective> <op> <value>[unit] [and ...]]`:
//! among the points whose training values meet every condition, the best
//! in the first objective. Objectives are `performance`, `safety` (also
//! `closest` or `within`, the run's safety definition) and `time`; the
//! operators `>=`, `<=`, `>`, `<`; values are in the objective's shown
//! unit (closest approach in m, time within d_safe in %, t_C in s), or
//! with a unit: `mm`, `cm`, `m` for the closest approach, `us`, `ms`, `s`
//! for t_C, `%` for the time within d_safe. Example: `best performance
//! with closest >= 150 mm and time <= 0.5 ms`.

use std::path::{Path, PathBuf};

use super::records::{Front, FrontPoint, file_error, load_front};
use crate::tuning::{
    Objective, ObjectiveSet, Picked, SafetyDefinition, TuneResult, apply_pick, read_history,
};
use crate::validation::ValidationError;
use crate::xi::Xi;

/// How the point is chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum Selector {
    /// The point's number in the front (`front.csv`'s `point`).
    Index(usize),
    /// A rule (see the module docs), on the training values.
    Rule(String),
    /// A rule on the values of the held-out set `set` (`paper`, `human`)
    /// that the front's points were validated on: a choice by validated
    /// figures rather than by those the search saw.
    RuleOn {
        /// The rule.
        rule: String,
        /// The held-out set's name.
        set: String,
    },
}

/// The front's points with their values on held-out set `set` in place of
/// the training values; a point without values there is left out.
fn points_on_set(front: &Front, set: &str) -> Result<Vec<FrontPoint>, ValidationError> {
    if front.held_out.is_empty() {
        return Err(ValidationError::Input(format!(
            "--on {set}: the front's points were not validated (the run had --front-validation-count 0); use the training values or validate the run again with `tuner tune --resume --front-validation-count N`"
        )));
    }
    if !front.held_out.iter().any(|h| h.name == set) {
        let names: Vec<&str> = front.held_out.iter().map(|h| h.name.as_str()).collect();
        return Err(ValidationError::Input(format!(
            "--on {set}: no held-out set of that name; the front's points were validated on {} (or use training)",
            names.join(", ")
        )));
    }
    let points: Vec<FrontPoint> = front
        .points
        .iter()
        .filter_map(|p| {
            let values = p
                .validation
                .iter()
                .find(|v| v.set == set)?
                .values
                .as_ref()?;
            let mut on_set = p.clone();
            on_set.shown = values
                .iter()
                .enumerate()
                .map(|(k, v)| front.objectives.shown(k, *v))
                .collect();
            Some(on_set)
        })
        .collect();
    if points.is_empty() {
        return Err(ValidationError::Input(format!(
            "--on {set}: no point of the front has every objective's value on that set"
        )));
    }
    Ok(points)
}

/// What [`pick`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct PickOutcome {
    /// The point.
    pub point: FrontPoint,
    /// How it was chosen, in words.
    pub how: String,
    /// `result.json`, now holding the point as the run's best ξ.
    pub result: PathBuf,
    /// `picked.h`: the point as C initializers of the C ABI's structs.
    pub header: PathBuf,
}

/// A comparison of a rule.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Op {
    AtLeast,
    AtMost,
    Above,
    Below,
}

impl Op {
    fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Op::AtLeast => a >= b,
            Op::AtMost => a <= b,
            Op::Above => a > b,
            Op::Below => a < b,
        }
    }

    fn text(self) -> &'static str {
        match self {
            Op::AtLeast => ">=",
            Op::AtMost => "<=",
            Op::Above => ">",
            Op::Below => "<",
        }
    }
}

/// A parsed rule: the objective to optimize and the conditions, each on
/// an objective's shown value.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    best: usize,
    conditions: Vec<(usize, Op, f64)>,
}

fn rule_error(rule: &str, detail: String) -> ValidationError {
    ValidationError::Input(format!(
        "--rule {rule:?}: {detail}; the form is `best <objective> [with <objective> <op> <value>[unit] [and ...]]`, e.g. \"best performance with closest >= 150 mm\""
    ))
}

/// Splits a rule into words, operators and numbers.
fn tokens(rule: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let chars: Vec<char> = rule.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let start = i;
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if matches!(c, '<' | '>' | '=') {
            i += 1;
            if i < chars.len() && chars[i] == '=' {
                i += 1;
            }
        } else if c.is_ascii_digit() || c == '.' || c == '-' || c == '+' {
            i += 1;
            while i < chars.len()
                && (chars[i].is_ascii_digit()
                    || chars[i] == '.'
                    || ((chars[i] == 'e' || chars[i] == 'E')
                        && chars
                            .get(i + 1)
                            .is_some_and(|n| n.is_ascii_digit() || *n == '-')))
            {
                if chars[i] == 'e' || chars[i] == 'E' {
                    i += 1;
                }
                i += 1;
            }
        } else if c.is_alphabetic() || c == '_' {
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
        } else {
            i += 1;
        }
        out.push(chars[start..i].iter().collect());
    }
    out
}

impl Rule {
    /// Parses a rule for a run's objectives; an error names the word that
    /// is wrong and what was expected.
    pub fn parse(rule: &str, objectives: &ObjectiveSet) -> Result<Rule, ValidationError> {
        let words = tokens(rule);
        let mut at = 0;
        let next = |at: &mut usize| {
            let w = words.get(*at).cloned();
            *at += 1;
            w
        };
        let objective = |word: Option<String>| -> Result<usize, ValidationError> {
            let word =
                word.ok_or_else(|| rule_error(rule, "an objective is missing at the end".into()))?;
            let lower = word.to_lowercase();
            let wanted = match lower.as_str() {
                "performance" => Some(Objective::Performance),
                "time" => Some(Objective::Time),
                "safety" => Some(Objective::Safety),
                "closest" if objectives.safety == SafetyDefinition::Closest => {
                    Some(Objective::Safety)
                }
                "within" if matches!(objectives.safety, SafetyDefinition::Within { .. }) => {
                    Some(Objective::Safety)
                }
                _ => None,
            };
            wanted
                .and_then(|o| objectives.objectives.iter().position(|x| *x == o))
                .ok_or_else(|| {
                    rule_error(
                        rule,
                        format!(
                            "{word:?} is not an objective of this run; its objectives: {} (safety as {})",
                            objectives.names(),
                            objectives.safety.to_text()
                        ),
                    )
                })
        };
        match next(&mut at) {
            Some(w) if w.eq_ignore_ascii_case("best") => {}
            other => {
                return Err(rule_error(
                    rule,
                    format!("it must start with `best`, not {other:?}"),
                ));
            }
        }
        let best = objective(next(&mut at))?;
        let mut conditions = Vec::new();
        let mut joiner = "with";
        while let Some(word) = next(&mut at) {
            if !word.eq_ignore_ascii_case(joiner) {
                return Err(rule_error(
                    rule,
                    format!("expected `{joiner}` before a condition, found {word:?}"),
                ));
            }
            joiner = "and";
            let k = objective(next(&mut at))?;
            let op = match next(&mut at).as_deref() {
                Some(">=") => Op::AtLeast,
                Some("<=") => Op::AtMost,
                Some(">") => Op::Above,
                Some("<") => Op::Below,
                other => {
                    return Err(rule_error(
                        rule,
                        format!(
                            "expected one of >=, <=, >, < after {}, found {other:?}",
                            objectives.objectives[k].name()
                        ),
                    ));
                }
            };
            let number =
                next(&mut at).ok_or_else(|| rule_error(rule, "a value is missing".into()))?;
            let value: f64 = number
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| rule_error(rule, format!("{number:?} is not a number")))?;
            let unit = words
                .get(at)
                .filter(|w| !w.eq_ignore_ascii_case("and"))
                .cloned();
            let factor = match unit.as_deref() {
                None => None,
                Some(u) => unit_factor(objectives, k, u),
            };
            let value = match (unit, factor) {
                (Some(_), Some(f)) => {
                    at += 1;
                    value * f
                }
                (None, _) => value,
                (Some(u), None) => {
                    return Err(rule_error(
                        rule,
                        format!(
                            "{u:?} is not a unit of {} (its values are in {})",
                            objectives.objectives[k].name(),
                            objectives.label(k)
                        ),
                    ));
                }
            };
            conditions.push((k, op, value));
        }
        Ok(Rule { best, conditions })
    }

    /// The best point of `points` that meets every condition.
    fn choose<'a>(
        &self,
        rule: &str,
        objectives: &ObjectiveSet,
        points: &'a [FrontPoint],
    ) -> Result<&'a FrontPoint, ValidationError> {
        let meets = |p: &FrontPoint| {
            self.conditions
                .iter()
                .all(|(k, op, v)| op.holds(p.shown[*k], *v))
        };
        let sign = if objectives.higher_is_better(self.best) {
            -1.0
        } else {
            1.0
        };
        points
            .iter()
            .filter(|p| meets(p))
            .min_by(|a, b| (sign * a.shown[self.best]).total_cmp(&(sign * b.shown[self.best])))
            .ok_or_else(|| {
                let ranges: Vec<String> = self
                    .conditions
                    .iter()
                    .map(|(k, op, v)| {
                        let (lo, hi) = points
                            .iter()
                            .map(|p| p.shown[*k])
                            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                                (lo.min(x), hi.max(x))
                            });
                        format!(
                            "{} {} {v} wanted, the front's {} spans {lo:.6}..{hi:.6}",
                            objectives.objectives[*k].name(),
                            op.text(),
                            objectives.label(*k)
                        )
                    })
                    .collect();
                ValidationError::Input(format!(
                    "--rule {rule:?}: no point of the front ({} points) meets every condition: {}",
                    points.len(),
                    ranges.join("; ")
                ))
            })
    }
}

/// The factor from `unit` to objective `k`'s shown unit, if it is one of
/// its units.
fn unit_factor(objectives: &ObjectiveSet, k: usize, unit: &str) -> Option<f64> {
    match (objectives.objectives[k], objectives.safety, unit) {
        (Objective::Safety, SafetyDefinition::Closest, "m") => Some(1.0),
        (Objective::Safety, SafetyDefinition::Closest, "cm") => Some(1e-2),
        (Objective::Safety, SafetyDefinition::Closest, "mm") => Some(1e-3),
        (Objective::Safety, SafetyDefinition::Within { .. }, "%") => Some(1.0),
        (Objective::Time, _, "s") => Some(1.0),
        (Objective::Time, _, "ms") => Some(1e-3),
        (Objective::Time, _, "us" | "µs") => Some(1e-6),
        _ => None,
    }
}

/// Chooses a point of the front of the run in `run` and makes it the
/// run's result: `result.json`'s best ξ (which `tuner validate --from`,
/// `tuner live --from` and the newest-run default of both read; they send
/// it to the controller node) and `picked.h` (the C ABI's structs).
pub fn pick(run: &Path, selector: &Selector) -> Result<PickOutcome, ValidationError> {
    let front: Front = load_front(run)?;
    if front.points.is_empty() {
        return Err(ValidationError::Input(format!(
            "{}: the front has no point (no feasible evaluation): nothing to pick",
            run.display()
        )));
    }
    let (point, how) = match selector {
        Selector::Index(k) => {
            let point = front.points.get(*k).ok_or_else(|| {
                ValidationError::Input(format!(
                    "--index {k}: the front has {} points, numbered 0..={} (front.csv's `point` column)",
                    front.points.len(),
                    front.points.len() - 1
                ))
            })?;
            (point, format!("--index {k}"))
        }
        Selector::Rule(text) => {
            let rule = Rule::parse(text, &front.objectives)?;
            (
                rule.choose(text, &front.objectives, &front.points)?,
                format!("--rule {text:?}"),
            )
        }
        Selector::RuleOn { rule: text, set } => {
            let rule = Rule::parse(text, &front.objectives)?;
            let on_set = points_on_set(&front, set)?;
            let chosen = rule.choose(text, &front.objectives, &on_set)?;
            let point = front
                .points
                .iter()
                .find(|p| p.point == chosen.point)
                .ok_or_else(|| {
                    ValidationError::Input(format!("front point {} vanished", chosen.point))
                })?;
            (point, format!("--rule {text:?} --on {set}"))
        }
    };
    let history = read_history(&crate::tuning::history_path(run))?;
    let line = history
        .evaluations
        .get(point.index)
        .filter(|l| l.xi == point.xi)
        .ok_or_else(|| {
            file_error(
                &crate::tuning::history_path(run),
                format!(
                    "evaluation {} is not the front's point {} (front.json is of another history: rerun `tuner tune --resume`)",
                    point.index, point.point
                ),
            )
        })?;
    let result_path = run.join("result.json");
    let text = std::fs::read_to_string(&result_path).map_err(|e| file_error(&result_path, e))?;
    let mut result: TuneResult = serde_json::from_str(&text)
        .map_err(|e| file_error(&result_path, format!("not a tuner result.json: {e}")))?;
    apply_pick(
        &mut result,
        line,
        Picked {
            index: point.index,
            how: how.clone(),
            labels: front.labels.clone(),
            values: point.shown.clone(),
        },
    );
    crate::validation::write_json(&result_path, &result)?;
    let header = run.join("picked.h");
    let described: Vec<String> = front
        .labels
        .iter()
        .zip(&point.shown)
        .map(|(l, v)| format!("{l} {v}"))
        .collect();
    let text = c_header(
        &point.xi,
        &format!(
            "point {} (evaluation {}) of the front of {}, chosen by {how}: {}",
            point.point,
            point.index,
            run.display(),
            described.join(", ")
        ),
    );
    fixtures::esdf_build::write_file_atomic(&header, text.as_bytes())
        .map_err(|e| file_error(&header, e))?;
    Ok(PickOutcome {
        point: point.clone(),
        how,
        result: result_path,
        header,
    })
}

/// ξ as initializers of the C ABI's `mpc_params_t` and
/// `mpc_solver_tuning_t` (controller/include/mpc_controller.h).
pub fn c_header(xi: &Xi, what: &str) -> String {
    let what = what.replace("*/", "* /");
    format!(
        "/* {what}.\n * Written by `tuner pick`; pass these to mpc_set_params and mpc_set_solver_tuning. */\n\
#include \"mpc_controller.h\"\n\n\
static const mpc_params_t MPC_PICKED_PARAMS = {{\n\
    .prediction_horizon = {np},\n\
    .control_horizon = {nc},\n\
    .tracking_weights = {{{qx:?}, {qy:?}, {qt:?}}},\n\
    .barrier_scale = {c1:?},\n\
    .barrier_steepness = {c2:?},\n\
    .blending = {alpha:?},\n\
}};\n\n\
static const mpc_solver_tuning_t MPC_PICKED_SOLVER_TUNING = {{\n\
    .max_sqp_iterations = {sqp},\n\
    .max_qp_iterations = {qp},\n\
    .barrier_offset = {c3:?},\n\
    .soft_penalty = {rho:?},\n\
    .regularization = {lm:?},\n\
    .qp_tolerance = {qptol:?},\n\
    .kkt_tolerance = {kkt:?},\n\
}};\n",
        np = xi.np as u32,
        nc = xi.nc as u32,
        qx = xi.qx,
        qy = xi.qy,
        qt = xi.qtheta,
        c1 = xi.c1,
        c2 = xi.c2,
        alpha = xi.alpha,
        sqp = xi.sqp_iters as u32,
        qp = xi.qp_iters as u32,
        c3 = xi.c3_offset,
        rho = xi.rho,
        lm = xi.lm_floor,
        qptol = xi.qp_tol,
        kkt = xi.kkt_tol,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set() -> ObjectiveSet {
        ObjectiveSet::parse("performance,safety,time", SafetyDefinition::Closest).unwrap()
    }

    fn point(shown: [f64; 3]) -> FrontPoint {
        FrontPoint {
            point: 0,
            index: 0,
            xi: Xi::baseline(),
            values: vec![shown[0], -shown[1], shown[2]],
            shown: shown.to_vec(),
            training_j: None,
            validation: Vec::new(),
        }
    }

    #[test]
    fn a_rule_parses_with_units_and_chooses_the_best_that_meets_it() {
        let rule = Rule::parse(
            "best performance with closest >= 150 mm and time<=0.5ms",
            &set(),
        )
        .unwrap();
        assert_eq!(rule.best, 0);
        assert_eq!(rule.conditions[0].0, 1);
        assert!((rule.conditions[0].2 - 0.15).abs() < 1e-12);
        assert!((rule.conditions[1].2 - 5e-4).abs() < 1e-15);
        let points = [
            point([0.8, 0.10, 1e-4]),
            point([0.9, 0.20, 1e-4]),
            point([0.95, 0.30, 1e-4]),
            point([0.7, 0.40, 1e-3]),
        ];
        let chosen = rule.choose("r", &set(), &points).unwrap();
        assert_eq!(chosen.shown[0], 0.9);
        // More clearance is better: `best safety` takes the largest.
        let rule = Rule::parse("best closest", &set()).unwrap();
        assert_eq!(rule.choose("r", &set(), &points).unwrap().shown[1], 0.40);
        let e = Rule::parse("best performance with closest >= 2", &set())
            .unwrap()
            .choose("r", &set(), &points)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no point") && e.contains("0.100000..0.400000"),
            "{e}"
        );
    }

    #[test]
    fn a_bad_rule_names_what_is_wrong() {
        for (rule, word) in [
            ("performance", "start with `best`"),
            ("best speed", "\"speed\" is not an objective"),
            ("best performance with closest = 3", "expected one of"),
            (
                "best performance with closest >= x",
                "\"x\" is not a number",
            ),
            (
                "best performance with closest >= 3 ms",
                "\"ms\" is not a unit",
            ),
            ("best performance closest >= 3", "expected `with`"),
            (
                "best performance with within >= 3",
                "\"within\" is not an objective",
            ),
            ("best performance with", "objective is missing"),
        ] {
            let e = Rule::parse(rule, &set()).unwrap_err().to_string();
            assert!(e.contains(word) && e.contains("--rule"), "{rule}: {e}");
        }
    }

    #[test]
    fn the_c_header_names_every_field_of_both_structs() {
        let text = c_header(&Xi::paper_tuned(), "test");
        for field in [
            ".prediction_horizon = 21",
            ".control_horizon = 5",
            ".tracking_weights",
            ".barrier_steepness",
            ".blending",
            ".kkt_tolerance",
            ".soft_penalty",
        ] {
            assert!(text.contains(field), "{field}: {text}");
        }
    }
}
