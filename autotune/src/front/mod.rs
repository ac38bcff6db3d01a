//! A multi-objective tuning run's result (`tuner tune --objectives`): its
//! front, each point validated on the held-out sets, the front's report,
//! `tuner pick`, which makes one point the run's result, and
//! `tuner front-compare`, the hypervolume of several runs below one
//! reference ([`compare_fronts`]).
//!
//! # Files in the run folder
//! - `front.json`: every number ([`Front`]); `front.csv`: a row per point;
//! - `front.md`, `front.html`, `figures/front-*.svg`: the report
//!   ([`render`]);
//! - `front/<set>/point-<evaluation>/`: each point's validation against
//!   the baseline on held-out set `<set>`, a `tuner validate` results
//!   folder, with `point.json` (its summary, so a rerun skips it);
//! - after `tuner pick`: `result.json` with the point as its best ξ, and
//!   `picked.h`.

mod build;
mod compare;
mod pick;
mod records;
mod render;

pub use build::{FrontConfig, HeldOutSettings, build, hypervolume_over};
pub use compare::{FrontComparison, RunHypervolume, compare_fronts};
pub use pick::{PickOutcome, Rule, Selector, c_header, pick};
pub use records::{
    EvaluatedPoint, FRONT_CSV, FRONT_FILE, FRONT_VERSION, Front, FrontPoint, HeldOutSet, Marker,
    PointValidation, load_front, save_front,
};
pub use render::{RenderedFront, hypervolume_svg, pair_svg, render};
