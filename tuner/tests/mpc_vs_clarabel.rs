//! The SQP with the built-in dual active-set QP solver and the same SQP with
//! clarabel as QP backend reach the same cost from the same start, on random
//! instances of the default robot and room over the tuner's parameter box;
//! and at the baseline ξ the default iteration cap suffices.

use controller::kinematics::{LinkFrames, sphere_centre};
use controller::mpc::{
    MpcInput, MpcParams, MpcProblem, MpcWorkspace, NoClock, NoObserver, SolveStatus,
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

/// Instances the tests share: `count` random collision-free states (every
/// sphere at least its radius r_cs from obstacles in the ESDF, the
/// project's definition, as for movement starts), random user velocities
/// and previous commands, with `params` drawn by `draw_params`.
fn instances(
    seed: u64,
    count: usize,
    mut draw_params: impl FnMut(&mut ChaCha8Rng) -> MpcParams,
) -> Vec<(MpcParams, MpcInput)> {
    let spec = fixtures::default_robot();
    let robot = &spec.model;
    let esdf = fixtures::default_esdf();
    let limits = &robot.limits;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let params = draw_params(&mut rng);
        let q: [f64; 3] = core::array::from_fn(|j| {
            rng.random_range(limits.position_min[j]..limits.position_max[j])
        });
        let frames = LinkFrames::new(robot, &q);
        let collision_free = robot.spheres.iter().all(|s| {
            let c = sphere_centre(&frames, s);
            esdf.covers(&c) && esdf.distance(&c) >= s.radius
        });
        if !collision_free {
            continue;
        }
        let linear = spec.joystick.linear_speed_max;
        let angular = spec.joystick.angular_speed_max;
        let previous: [f64; 3] =
            core::array::from_fn(|j| rng.random_range(-0.5..0.5) * limits.velocity_max[j]);
        out.push((
            params,
            MpcInput {
                q,
                reference_velocity: [
                    rng.random_range(-linear..linear),
                    rng.random_range(-linear..linear),
                    rng.random_range(-angular..angular),
                ],
                previous_command: previous,
                command_before_previous: previous,
            },
        ));
    }
    out
}

/// At the paper's baseline ξ and the default settings (30 SQP iterations),
/// at least 99 % of 500 random instances converge, each from a cold start.
#[test]
fn baseline_instances_converge_within_the_iteration_cap() {
    let spec = fixtures::default_robot();
    let esdf = fixtures::default_esdf();
    let mut workspace = workspace();
    let settings = SolverSettings::default();
    let cases = instances(7, 500, |_| MpcParams::baseline());
    let mut converged = 0;
    let mut others = Vec::new();
    for (i, (params, input)) in cases.iter().enumerate() {
        let problem = MpcProblem {
            robot: &spec.model,
            esdf,
            layers: None,
            params: *params,
        };
        workspace.reset();
        let (_, report) = solve_with(
            &problem,
            input,
            &settings,
            &mut *workspace,
            &mut BuiltinQp,
            &mut NoClock,
            &mut NoObserver,
        )
        .unwrap_or_else(|e| panic!("instance {i}: {e:?} ({input:?})"));
        if report.status == SolveStatus::Converged {
            assert!(report.kkt_residual <= 1e-5, "instance {i}: {report:?}");
            converged += 1;
        } else {
            others.push((i, report.status, report.kkt_residual));
        }
    }
    eprintln!(
        "baseline ξ: {converged} of {} converged; others {others:?}",
        cases.len()
    );
    assert!(
        converged * 100 >= 99 * cases.len(),
        "only {converged} of {} converged: {others:?}",
        cases.len()
    );
}

#[test]
fn builtin_and_clarabel_backends_reach_the_same_cost() {
    let spec = fixtures::default_robot();
    let robot = &spec.model;
    let esdf = fixtures::default_esdf();
    let mut ours = workspace();
    let mut theirs = workspace();
    // Same start for both: no warm start, many iterations so both converge.
    let settings = SolverSettings {
        warm_start: false,
        max_sqp_iterations: 300,
        ..SolverSettings::default()
    };
    let cases = instances(2024, 500, random_params);
    let (mut near_obstacles, mut both_converged) = (0, 0);
    for (compared, (params, input)) in cases.iter().enumerate() {
        let (params, input) = (*params, *input);
        let problem = MpcProblem {
            robot,
            esdf,
            layers: None,
            params,
        };
        ours.reset();
        theirs.reset();
        let builtin = solve_with(
            &problem,
            &input,
            &settings,
            &mut *ours,
            &mut BuiltinQp,
            &mut NoClock,
            &mut NoObserver,
        );
        let (u_ours, ours_report) = builtin.unwrap_or_else(|e| panic!("{e:?} ({input:?})"));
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
        if !(ours_report.status == SolveStatus::Converged
            && theirs_report.status == SolveStatus::Converged)
        {
            eprintln!("DIAG {compared}: {params:?} {input:?}");
            eprintln!(
                "DIAG {compared}: ours {:?} its {} kkt {:.2e} | theirs {:?} its {} kkt {:.2e}",
                ours_report.status,
                ours_report.sqp_iterations,
                ours_report.kkt_residual,
                theirs_report.status,
                theirs_report.sqp_iterations,
                theirs_report.kkt_residual
            );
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
        near_obstacles += usize::from(a > 1e-3);
    }
    // A stall at the limit of the QP's accuracy ends in LineSearchFailure
    // with the same cost; it must stay rare.
    eprintln!(
        "random ξ: {both_converged} of {} converged with both backends, {near_obstacles} near obstacles",
        cases.len()
    );
    assert!(
        both_converged * 100 >= 97 * cases.len(),
        "only {both_converged} of {} converged on both",
        cases.len()
    );
    // The comparison covers instances where the barrier matters.
    assert!(
        near_obstacles > cases.len() / 10,
        "only {near_obstacles} instances near obstacles"
    );
}

/// The controller node's layers of the table at the sphere heights give the
/// solutions the 3D table gives, on 200 random instances over the box.
#[test]
fn layers_and_the_3d_table_give_the_same_solutions() {
    let spec = fixtures::default_robot();
    let esdf = fixtures::default_esdf();
    let mut buffer = vec![0.0f32; controller::EsdfLayers::required_len(&esdf, &spec.model)];
    let layers = controller::EsdfLayers::build(&esdf, &spec.model, &mut buffer).unwrap();
    let mut plain = workspace();
    let mut layered = workspace();
    let settings = SolverSettings::default();
    let mut converged_both = 0;
    let cases = instances(99, 200, random_params);
    for (i, (params, input)) in cases.iter().enumerate() {
        let solve = |layers, workspace: &mut MpcWorkspace<N>| {
            workspace.reset();
            let problem = MpcProblem {
                robot: &spec.model,
                esdf,
                layers,
                params: *params,
            };
            solve_with(
                &problem,
                input,
                &settings,
                workspace,
                &mut BuiltinQp,
                &mut NoClock,
                &mut NoObserver,
            )
            .unwrap_or_else(|e| panic!("instance {i}: {e:?}"))
        };
        let (u_plain, plain_report) = solve(None, &mut plain);
        let (u_layered, layered_report) = solve(Some(layers), &mut layered);
        let (a, b) = (plain_report.cost, layered_report.cost);
        assert!(
            (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-9),
            "instance {i}: cost {a} vs {b}"
        );
        for j in 0..3 {
            assert!(
                (u_plain[j] - u_layered[j]).abs() < 1e-4,
                "instance {i}: {u_plain:?} vs {u_layered:?}"
            );
        }
        converged_both += usize::from(
            plain_report.status == SolveStatus::Converged
                && layered_report.status == SolveStatus::Converged,
        );
    }
    assert!(
        converged_both >= 198,
        "{converged_both} of 200 converged with both"
    );
}
