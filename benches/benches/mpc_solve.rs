//! Criterion bench of one MPC `solve` (built-in QP backend, default
//! settings) at the paper's baseline ξ = [25, 13, 1, 1, 1, 5, 20] and its
//! tuned ξ = [21, 5, 3.047, 0.62117, 5.9981, 7.3219, 20.138].
//!
//! The instances are states of closed-loop runs (integrator plant, the
//! default fixtures' generated movements), split into `free` (closest
//! sphere more than 0.3 m of ESDF clearance beyond its radius) and `near`
//! (less). They are warm started as in the real loop: each run of
//! consecutive samples of one class is replayed in order after an untimed
//! solve of the sample just before it, and only the solves of the class are
//! timed (`iter_custom`, one iteration = one solve, cycling through the
//! samples), so criterion's time is the mean time per solve.
//!
//! Run with `cargo bench -p benches --bench mpc_solve`.

mod common;

use std::hint::black_box;
use std::time::{Duration, Instant};

use common::{N, Sample};
use controller::mpc::{MpcParams, MpcProblem, MpcWorkspace, SolverSettings, solve};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

/// Movements recorded per ξ (20 s at 20 Hz = 400 samples each).
const MOVEMENTS: usize = 8;
/// About this many samples per class (whole runs, spread over the
/// movements), cycled through in order.
const MAX_TIMED: usize = 400;

/// Runs of consecutive samples of one class: `(primer, timed)`, the primer
/// being the sample before the run (none at a movement's start).
type Run = (Option<Sample>, Vec<Sample>);

fn runs(samples: &[Sample], near: bool) -> (Vec<Run>, usize) {
    let mut all: Vec<Run> = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        if s.is_near() != near {
            continue;
        }
        let continues = i > 0
            && samples[i - 1].movement == s.movement
            && samples[i - 1].is_near() == near
            && !all.is_empty();
        if continues {
            if let Some((_, run)) = all.last_mut() {
                run.push(*s);
            }
        } else {
            let primer = (i > 0 && samples[i - 1].movement == s.movement).then(|| samples[i - 1]);
            all.push((primer, vec![*s]));
        }
    }
    // Runs spread evenly over all movements, about MAX_TIMED samples.
    let total: usize = all.iter().map(|(_, run)| run.len()).sum();
    let step = total.div_ceil(MAX_TIMED).max(1);
    let runs: Vec<Run> = all.into_iter().step_by(step).collect();
    let timed = runs.iter().map(|(_, run)| run.len()).sum();
    (runs, timed)
}

/// Position in the runs, kept across measurements so that every timed
/// solve is warm started from the solve of the sample before it.
#[derive(Default)]
struct Cursor {
    run: usize,
    index: usize,
}

/// Times `count` consecutive class samples (one criterion iteration is one
/// solve), priming the warm start untimed whenever a run begins.
fn replay(
    problem: &MpcProblem,
    settings: &SolverSettings,
    runs: &[Run],
    cursor: &mut Cursor,
    count: u64,
    workspace: &mut MpcWorkspace<N>,
) -> Duration {
    let mut total = Duration::ZERO;
    for _ in 0..count {
        if cursor.run >= runs.len() {
            cursor.run = 0;
        }
        let (primer, run) = &runs[cursor.run];
        if cursor.index == 0 {
            workspace.forget_warm_start();
            if let Some(p) = primer {
                let _ = black_box(solve(problem, &p.input, settings, workspace));
            }
        }
        let sample = &run[cursor.index];
        let started = Instant::now();
        let result = solve(problem, black_box(&sample.input), settings, workspace);
        total += started.elapsed();
        let _ = black_box(result);
        cursor.index += 1;
        if cursor.index == run.len() {
            cursor.index = 0;
            cursor.run += 1;
        }
    }
    total
}

fn mpc_solve(c: &mut Criterion) {
    let robot = fixtures::default_robot().model;
    let esdf = fixtures::default_esdf();
    let movements = common::movements(MOVEMENTS);
    let settings = SolverSettings::default();
    let mut workspace = common::workspace();
    let mut group = c.benchmark_group("mpc_solve");
    group.sample_size(30);
    group.measurement_time(Duration::from_secs(5));
    for (name, params) in [
        ("baseline", MpcParams::baseline()),
        ("tuned", MpcParams::paper_tuned()),
    ] {
        let samples = common::record(params, &movements);
        let problem = MpcProblem {
            robot: &robot,
            esdf,
            layers: common::layers(),
            params,
        };
        for (class, near) in [("free", false), ("near", true)] {
            let (runs, timed) = runs(&samples, near);
            if timed == 0 {
                eprintln!("mpc_solve/{class}/{name}: no samples of this class");
                continue;
            }
            eprintln!(
                "mpc_solve/{class}/{name}: {timed} timed samples in {} runs",
                runs.len()
            );
            let mut cursor = Cursor::default();
            group.bench_function(BenchmarkId::new(class, name), |b| {
                b.iter_custom(|iterations| {
                    replay(
                        &problem,
                        &settings,
                        &runs,
                        &mut cursor,
                        iterations,
                        &mut workspace,
                    )
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, mpc_solve);
criterion_main!(benches);
