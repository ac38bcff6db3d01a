//! Whatever the numbers, a solve returns: a finite command inside the
//! velocity box, or a typed error. Never a panic.

// Per-joint loops index several arrays at once.
#![allow(clippy::needless_range_loop)]

mod mpc_support;

use controller::mpc::{
    MpcInput, MpcParams, MpcWorkspace, NoObserver, SolverSettings, safe_command, solve, solve_with,
};
use controller::qp::BuiltinQp;
use mpc_support::*;
use proptest::prelude::*;
use std::cell::RefCell;

/// Ordinary values, boundaries and the IEEE specials.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -4.0..4.0f64,
        1 => prop::sample::select(vec![
            0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, f64::MAX, f64::MIN,
            f64::MIN_POSITIVE, f64::EPSILON, f64::NAN, f64::INFINITY, f64::NEG_INFINITY,
            3.0, -3.0, 6.0, 0.3, 0.5,
        ]),
    ]
}

fn triple() -> impl Strategy<Value = [f64; 3]> {
    [number(), number(), number()]
}

fn params() -> impl Strategy<Value = MpcParams> {
    (
        0usize..45,
        0usize..45,
        triple(),
        number(),
        number(),
        number(),
    )
        .prop_map(
            |(np, nc, tracking_weights, barrier_scale, barrier_steepness, blending)| MpcParams {
                prediction_horizon: np,
                control_horizon: nc,
                tracking_weights,
                barrier_scale,
                barrier_steepness,
                blending,
                barrier_offset: 0.0,
            },
        )
}

thread_local! {
    static WORKSPACE: RefCell<Box<MpcWorkspace<N>>> = RefCell::new(workspace());
    static TABLE: Vec<u8> = room_table();
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, ..ProptestConfig::default() })]

    #[test]
    fn never_panics(
        params in params(),
        q in triple(),
        reference in triple(),
        previous in triple(),
        before in triple(),
        few_iterations in any::<bool>(),
    ) {
        let robot = robot();
        let settings = SolverSettings {
            max_sqp_iterations: if few_iterations { 2 } else { 30 },
            ..SolverSettings::default()
        };
        let input = MpcInput {
            q,
            reference_velocity: reference,
            previous_command: previous,
            command_before_previous: before,
        };
        TABLE.with(|table| WORKSPACE.with(|ws| {
            let problem = problem(&robot, table, params);
            let result = solve(&problem, &input, &settings, &mut **ws.borrow_mut());
            let command = match result {
                Ok((u, report)) => {
                    prop_assert!(report.cost.is_finite());
                    prop_assert!(!report.command_clamped);
                    u
                }
                Err(_) => safe_command(&robot, &previous),
            };
            for i in 0..3 {
                prop_assert!(command[i].is_finite());
                prop_assert!(command[i].abs() <= robot.limits.velocity_max[i]);
            }
            Ok(())
        }))?;
    }
}

/// Valid parameters across (and beyond) the tuner's box, extremes included.
fn valid_params() -> impl Strategy<Value = MpcParams> {
    let weight = prop_oneof![
        4 => 0.1..10.0f64,
        1 => prop::sample::select(vec![1e-6, 1e-3, 1e3, 1e6]),
    ];
    (
        1usize..=N,
        0.0..1.0f64,
        [weight.clone(), weight.clone(), weight.clone()],
        weight.clone(),
        weight,
        prop::sample::select(vec![0.0, 0.5, 1.0, 0.01, 0.99]),
    )
        .prop_map(
            |(np, nc_fraction, tracking_weights, barrier_scale, barrier_steepness, blending)| {
                MpcParams {
                    prediction_horizon: np,
                    control_horizon: 1 + ((np - 1) as f64 * nc_fraction) as usize,
                    tracking_weights,
                    barrier_scale,
                    barrier_steepness,
                    blending,
                    barrier_offset: 0.0,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3_000, ..ProptestConfig::default() })]

    #[test]
    fn valid_problems_always_give_a_command(
        params in valid_params(),
        q in (0.0..=6.0f64, -3.0..=3.0f64, -3.0..=3.0f64),
        reference in triple(),
        previous in triple(),
        before in triple(),
        at_rest in any::<bool>(),
        // Clock readings (one µs each) a budget allows: from none to a
        // whole solve, so that the first QP's fallback (at rest and
        // moving, after whatever the shared workspace solved last) and the
        // SQP's stop both occur.
        budget_ticks in prop::option::of(0u64..60),
    ) {
        let robot = robot();
        let (previous, before) = if at_rest { ([0.0; 3], [0.0; 3]) } else { (previous, before) };
        let input = MpcInput {
            q: [q.0, q.1, q.2],
            reference_velocity: reference,
            previous_command: previous,
            command_before_previous: before,
        };
        let finite = [reference, previous, before].iter().flatten().all(|x| x.is_finite());
        let settings = SolverSettings {
            time_budget_ns: budget_ticks.map(|ticks| ticks * 1_000),
            ..SolverSettings::default()
        };
        let mut clock = Ticking::per_microsecond();
        TABLE.with(|table| WORKSPACE.with(|ws| {
            let problem = problem(&robot, table, params);
            let result = solve_with(
                &problem,
                &input,
                &settings,
                &mut **ws.borrow_mut(),
                &mut BuiltinQp,
                &mut clock,
                &mut NoObserver,
            );
            match result {
                Ok((u, report)) => {
                    prop_assert!(finite);
                    prop_assert!(report.cost.is_finite() && !report.command_clamped);
                    // Every status's command is hard-feasible: inside the
                    // velocity box and one acceleration step of the previous
                    // command (taken into the box), fallbacks included.
                    let limits = &robot.limits;
                    for i in 0..3 {
                        let v_max = limits.velocity_max[i];
                        let step = limits.acceleration_max[i] * robot.sample_time;
                        let held = previous[i].clamp(-v_max, v_max);
                        prop_assert!(u[i].abs() <= v_max);
                        prop_assert!(
                            (u[i] - held).abs() <= step * (1.0 + 1e-9),
                            "joint {i}: {u:?} from {previous:?}, {:?}", report.status
                        );
                    }
                }
                Err(controller::mpc::SolveError::NonFiniteInput { .. }) => prop_assert!(!finite),
                Err(controller::mpc::SolveError::StartsInCollision { .. }) => {}
                Err(controller::mpc::SolveError::NumericalOverflow) => {
                    prop_assert!(reference.iter().any(|r| r.abs() > 1e100));
                }
                Err(e) => prop_assert!(false, "unexpected {e:?}"),
            }
            Ok(())
        }))?;
    }
}
