//! Shared-memory benchmarks (figures, not tests).
//!
//! 1. Round-trip overhead plant → controller → plant, excluding the solve,
//!    in lockstep with both nodes busy-polling, each pinned to its own core:
//!    the plant's measured round trip minus the solve time the controller
//!    reports, over at least 100k samples.
//! 2. The 2-core worst case (`--worst-case`): the MPC controller pinned to
//!    core 0 and the plant to core 1, at least 20 movements at the baseline ξ
//!    and at the paper's tuned ξ; prints the solve time and round-trip
//!    figures.
//!
//! ```text
//! cargo bench -p shm-bridge --bench round_trip -- [--samples N] [--worst-case] [--movements M]
//! ```

use std::time::Duration;

use shm_bridge::driver::{Driver, DriverOptions};
use shm_bridge::plant::{Actuator, Plant};
use shm_bridge::{ControllerConfig, MovementLog, MovementSpec, Segment};

struct Args {
    samples: usize,
    worst_case: bool,
    movements: usize,
    controller_cpu: usize,
    plant_cpu: usize,
}

fn parse_args() -> Args {
    let mut args = Args {
        samples: 120_000,
        worst_case: false,
        movements: 20,
        controller_cpu: 0,
        plant_cpu: 1,
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut number = |name: &str| -> usize {
            it.next()
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{name} needs a number"))
        };
        match a.as_str() {
            "--samples" => args.samples = number("--samples"),
            "--movements" => args.movements = number("--movements"),
            "--controller-cpu" => args.controller_cpu = number("--controller-cpu"),
            "--plant-cpu" => args.plant_cpu = number("--plant-cpu"),
            "--worst-case" => args.worst_case = true,
            // cargo passes `--bench`; ignore anything else too.
            _ => {}
        }
    }
    args
}

/// p-quantile (nearest rank) of sorted values.
fn quantile(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

fn print_stats(label: &str, mut values: Vec<u64>) {
    values.sort_unstable();
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / values.len().max(1) as f64;
    println!(
        "{label:<44} n={:<7} p50={:>8.2} µs  p99={:>8.2} µs  p99.9={:>8.2} µs  max={:>9.2} µs  mean={:>8.2} µs",
        values.len(),
        quantile(&values, 0.5) as f64 / 1e3,
        quantile(&values, 0.99) as f64 / 1e3,
        quantile(&values, 0.999) as f64 / 1e3,
        values.last().copied().unwrap_or(0) as f64 / 1e3,
        mean / 1e3,
    );
}

fn driver(controller_args: &[String], args: &Args) -> Driver {
    // Cargo builds the package's programs, in the bench profile, for benches.
    let mut options = DriverOptions::new(
        env!("CARGO_BIN_EXE_plant-node").into(),
        env!("CARGO_BIN_EXE_controller-node").into(),
    );
    options.controller_args = controller_args.to_vec();
    options
        .controller_args
        .extend(["--cpu".into(), args.controller_cpu.to_string()]);
    options
        .controller_args
        .extend(["--idle".into(), "busy".into()]);
    options.plant_args = vec!["--cpu".into(), args.plant_cpu.to_string()];
    options.movement_slack = Duration::from_secs(600);
    Driver::spawn(options).expect("spawn the nodes")
}

fn overheads(logs: &[MovementLog]) -> (Vec<u64>, Vec<u64>, Vec<u64>) {
    let mut overhead = Vec::new();
    let mut round_trip = Vec::new();
    let mut solve = Vec::new();
    for s in logs.iter().flat_map(|l| &l.samples) {
        if s.deadline_missed {
            continue;
        }
        overhead.push(s.round_trip_ns.saturating_sub(s.solve_time_ns));
        round_trip.push(s.round_trip_ns);
        solve.push(s.solve_time_ns);
    }
    (overhead, round_trip, solve)
}

fn overhead_benchmark(args: &Args) {
    let mut driver = driver(&["--controller".into(), "resolved-rate".into()], args);
    let ts = fixtures::default_robot().model.sample_time;
    let per_movement = 24_000usize;
    let mut logs = Vec::new();
    let mut collected = 0;
    let mut id = 0;
    while collected < args.samples {
        let n = per_movement.min(args.samples - collected);
        let movement = MovementSpec {
            id,
            initial_q: [3.0, 0.3, -0.6],
            segments: vec![Segment {
                duration_s: n as f64 * ts,
                velocity: [0.0; 3],
            }],
        };
        let log = driver.run_movement(&movement).expect("movement");
        collected += log.samples.len();
        logs.push(log);
        id += 1;
    }
    println!(
        "round-trip overhead, lockstep, busy-poll, controller on CPU {} and plant on CPU {}:",
        args.controller_cpu, args.plant_cpu
    );
    let (overhead, round_trip, solve) = overheads(&logs);
    print_stats("  round trip minus solve (overhead)", overhead);
    print_stats("  round trip including solve", round_trip);
    print_stats("  solve (resolved-rate, for reference)", solve);
}

/// Paper-style movements: a random collision-free start and two velocity
/// vectors of magnitude k/3·v_max, 10 s each; deterministic.
fn movements(count: usize) -> Vec<MovementSpec> {
    let spec = fixtures::default_robot();
    let robot = spec.model.clone();
    let plant = Plant::new(robot.clone(), fixtures::default_room(), Actuator::Ideal).unwrap();
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        // xorshift64*: reproducible without a dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    };
    let limits = robot.limits;
    let mut out = Vec::new();
    while out.len() < count {
        let q: [f64; 3] = std::array::from_fn(|j| {
            limits.position_min[j] + next() * (limits.position_max[j] - limits.position_min[j])
        });
        if plant.clearance(&q).min_clearance < 0.05 {
            continue;
        }
        let segment = |a: f64, b: f64, k: f64| {
            let heading = a * std::f64::consts::TAU;
            let speed = k / 3.0 * spec.joystick.linear_speed_max;
            Segment {
                duration_s: 10.0,
                velocity: [
                    speed * heading.cos(),
                    speed * heading.sin(),
                    (b - 0.5) * spec.joystick.angular_speed_max,
                ],
            }
        };
        let s1 = segment(next(), next(), (1.0 + (next() * 3.0).floor()).min(3.0));
        let s2 = segment(next(), next(), (1.0 + (next() * 3.0).floor()).min(3.0));
        out.push(MovementSpec {
            id: out.len() as u32,
            initial_q: q,
            segments: vec![s1, s2],
        });
    }
    out
}

fn worst_case_benchmark(args: &Args) {
    let set = movements(args.movements);
    for (label, config) in [
        ("baseline ξ", ControllerConfig::baseline()),
        ("paper-tuned ξ", ControllerConfig::paper_tuned()),
    ] {
        let mut driver = driver(&["--controller".into(), "mpc".into()], args);
        driver.configure(&config).expect("configure");
        let logs: Vec<MovementLog> = set
            .iter()
            .map(|m| driver.run_movement(m).expect("movement"))
            .collect();
        let failed = logs.iter().filter(|l| !l.outcome.is_success()).count();
        println!(
            "2-core worst case, {label}: {} movements ({failed} not successful), MPC on CPU {}, plant on CPU {}",
            logs.len(),
            args.controller_cpu,
            args.plant_cpu
        );
        let (overhead, round_trip, solve) = overheads(&logs);
        print_stats("  solve time", solve);
        print_stats("  round trip including solve", round_trip);
        print_stats("  round trip minus solve (overhead)", overhead);
    }
}

fn main() {
    let args = parse_args();
    overhead_benchmark(&args);
    if args.worst_case {
        worst_case_benchmark(&args);
    }
}
