//! Cold-start harness (`harness = false`): the first solve of each of the
//! default fixtures' generated movements, the solves that set the
//! worst-case harness's max. Each is solved from a reset workspace (no warm
//! start, no QP working set, as when a movement begins), pinned to one core,
//! `COLD_START_REPEATS` times (default 5); the minimum time is kept. It
//! prints, per movement, the time, the status, the SQP iterations and each
//! SQP iteration's QP active-set iterations, then the mean and the max.
//!
//! Run with `cargo bench -p benches --bench cold_start` (seconds).
//! `COLD_START_MOVEMENTS` (default 40) and `COLD_START_REPEATS` override
//! the defaults; `COLD_START_XI=tuned` takes the paper's tuned ξ instead of
//! the baseline.

mod common;

use std::time::Instant;

use common::N;
use controller::mpc::{
    MpcInput, MpcParams, MpcProblem, NoClock, SolverSettings, SqpObserver, solve_with,
};
use controller::qp::{BuiltinQp, QpReport, QpWorkspace};

/// Each SQP iteration's QP iterations.
#[derive(Default)]
struct QpIterations(Vec<u32>);

impl SqpObserver<N> for QpIterations {
    fn qp_solved(&mut self, _iteration: u32, _qp: &QpWorkspace<N>, report: &QpReport) {
        self.0.push(report.iterations);
    }
}

fn main() {
    let count = common::env_usize("COLD_START_MOVEMENTS", 40);
    let repeats = common::env_usize("COLD_START_REPEATS", 5).max(1);
    let (label, params) = match std::env::var("COLD_START_XI").as_deref() {
        Ok("tuned") => ("tuned", MpcParams::paper_tuned()),
        Ok("baseline") | Err(_) => ("baseline", MpcParams::baseline()),
        Ok(other) => panic!("COLD_START_XI: {other:?} is not baseline or tuned"),
    };
    match common::pin_to_one_core() {
        Ok(core) => println!("pinned to core {core}"),
        Err(e) => println!("WARNING: could not pin to one core: {e}"),
    }
    let movements = common::movements(count);
    let robot = fixtures::default_robot().model;
    let problem = MpcProblem {
        robot: &robot,
        esdf: fixtures::default_esdf(),
        layers: common::layers(),
        params,
    };
    let settings = SolverSettings::default();
    let ts = robot.sample_time;
    let mut workspace = common::workspace();
    println!(
        "{} first solves at the {label} ξ, minimum of {repeats} from a reset workspace",
        movements.len()
    );
    println!("movement: µs, status, SQP its, QP its per SQP iteration");
    let mut times = Vec::new();
    let (mut sqp_total, mut qp_total) = (0, 0);
    for (m, movement) in movements.iter().enumerate() {
        let input = MpcInput {
            q: movement.initial_q,
            reference_velocity: movement.reference_velocity(0, ts),
            previous_command: [0.0; 3],
            command_before_previous: [0.0; 3],
        };
        let mut best = u64::MAX;
        let mut outcome = None;
        for _ in 0..repeats {
            workspace.reset();
            let mut observer = QpIterations::default();
            let started = Instant::now();
            let result = solve_with(
                &problem,
                &input,
                &settings,
                &mut workspace,
                &mut BuiltinQp,
                &mut NoClock,
                &mut observer,
            );
            best = best.min(started.elapsed().as_nanos() as u64);
            outcome = Some((result, observer.0));
        }
        let Some((result, qps)) = outcome else {
            continue;
        };
        let us = best as f64 / 1e3;
        match result {
            Ok((_, report)) => {
                println!(
                    "  {m:2}/0: {us:7.1}  {:?}  {:2}  {qps:?}",
                    report.status, report.sqp_iterations
                );
                sqp_total += report.sqp_iterations;
                qp_total += report.qp_iterations;
                times.push(us);
            }
            Err(e) => println!("  {m:2}/0: error {e}"),
        }
    }
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let max = times.iter().copied().fold(0.0, f64::max);
    println!(
        "mean {mean:.1} µs, max {max:.1} µs; SQP iterations {sqp_total}, QP iterations {qp_total}"
    );
}
