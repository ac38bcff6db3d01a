//! The SQP with the built-in dual active-set QP solver and the same SQP with
//! clarabel as QP backend reach the same cost from the same start, on random
//! instances of the default robot and room over the tuner's parameter box.

use controller::mpc::{
    MpcInput, MpcParams, MpcProblem, MpcWorkspace, NoClock, NoObserver, SolveError, SolveStatus,
    SolverSettings, solve_with,
};
use controller::qp::BuiltinQp;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tuner::reference::ClarabelQp;

const N: usize = 40;

fn random_params(rng: &mut ChaCha8Rng) -> MpcParams {
    let np = rng.random_range(5..=N);
    MpcParams {
        prediction_horizon: np,
        control_horizon: rng.random_range(1..=np),
        tracking_weights: [0.0; 3].map(|_: f64| rng.random_range(0.1..10.0)),
        barrier_scale: rng.random_range(1.0..20.0),
        barrier_steepness: rng.random_range(5.0..50.0),
        blending: 0.5,
    }
}

/// A workspace built in place on the heap (too large for the stack).
fn workspace() -> Box<MpcWorkspace<N>> {
    let mut slot = Box::<MpcWorkspace<N>>::new_uninit();
    MpcWorkspace::init_in_place(&mut slot);
    // SAFETY: `init_in_place` initialized every byte.
    unsafe { slot.assume_init() }
}

#[test]
fn builtin_and_clarabel_backends_reach_the_same_cost() {
    let spec = fixtures::default_robot();
    let robot = &spec.model;
    let esdf = fixtures::default_esdf();
    let limits = &robot.limits;
    let mut ours = workspace();
    let mut theirs = workspace();
    // Same start for both: no warm start, many iterations so both converge.
    let settings = SolverSettings {
        warm_start: false,
        max_sqp_iterations: 300,
        ..SolverSettings::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut compared, mut near_obstacles, mut both_converged) = (0, 0, 0);
    while compared < 200 {
        let params = random_params(&mut rng);
        let problem = MpcProblem {
            robot,
            esdf,
            params,
        };
        let q: [f64; 3] = core::array::from_fn(|j| {
            rng.random_range(limits.position_min[j]..limits.position_max[j])
        });
        let linear = spec.joystick.linear_speed_max;
        let angular = spec.joystick.angular_speed_max;
        let previous: [f64; 3] =
            core::array::from_fn(|j| rng.random_range(-0.5..0.5) * limits.velocity_max[j]);
        let input = MpcInput {
            q,
            reference_velocity: [
                rng.random_range(-linear..linear),
                rng.random_range(-linear..linear),
                rng.random_range(-angular..angular),
            ],
            previous_command: previous,
            command_before_previous: previous,
        };
        let builtin = solve_with(
            &problem,
            &input,
            &settings,
            &mut *ours,
            &mut BuiltinQp,
            &mut NoClock,
            &mut NoObserver,
        );
        let (u_ours, ours_report) = match builtin {
            Ok(ok) => ok,
            // Random configurations may collide or reach out of the room.
            Err(
                SolveError::StartsInCollision { .. } | SolveError::EsdfDoesNotCoverRobot { .. },
            ) => {
                continue;
            }
            Err(e) => panic!("{e:?}"),
        };
        let (u_theirs, theirs_report) = solve_with(
            &problem,
            &input,
            &settings,
            &mut *theirs,
            &mut ClarabelQp::default(),
            &mut NoClock,
            &mut NoObserver,
        )
        .unwrap();
        for report in [&ours_report, &theirs_report] {
            assert!(
                !matches!(report.status, SolveStatus::QpFailure(_)),
                "{report:?} {params:?} {input:?}"
            );
            if report.status == SolveStatus::Converged {
                assert!(report.kkt_residual <= 1e-5, "{report:?}");
            }
        }
        both_converged += usize::from(
            ours_report.status == SolveStatus::Converged
                && theirs_report.status == SolveStatus::Converged,
        );
        let (a, b) = (ours_report.cost, theirs_report.cost);
        assert!(
            (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-9),
            "case {compared}: {a} vs {b} ({params:?}, {input:?}, {ours_report:?}, {theirs_report:?})"
        );
        for j in 0..3 {
            assert!(
                (u_ours[j] - u_theirs[j]).abs() < 1e-4,
                "{u_ours:?} vs {u_theirs:?}"
            );
        }
        compared += 1;
        near_obstacles += usize::from(a > 1e-3);
    }
    // A stall at the limit of the QP's accuracy ends in LineSearchFailure
    // with the same cost; it must stay rare.
    assert!(
        both_converged >= 190,
        "only {both_converged} of 200 converged on both"
    );
    // The comparison covers instances where the barrier matters.
    assert!(
        near_obstacles > 20,
        "only {near_obstacles} instances near obstacles"
    );
}
