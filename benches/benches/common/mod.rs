//! Closed-loop sampling shared by the MPC benches: the controller drives an
//! integrator plant `q += Ts·u` (clamped to the joint limits, the end stops
//! of shm-bridge's plant) through generated movements of the default
//! fixtures, and every control step's input is recorded so that a bench can
//! replay the same instances with the same warm starts.
#![allow(dead_code)] // each bench uses a different subset

use autotune::movements::{GeneratorSettings, generate};
use controller::kinematics::{LinkFrames, sphere_centre};
use controller::mpc::{
    Clock, MpcInput, MpcParams, MpcProblem, MpcWorkspace, NoObserver, SolveError, SolveReport,
    SolverSettings, safe_command, solve_with,
};
use controller::qp::BuiltinQp;
use controller::{EsdfView, RobotModel};

/// Horizon capacity of the benched workspace (the tuner's largest N_p).
pub const N: usize = 40;

/// A sample counts as near an obstacle when the closest sphere's ESDF
/// clearance (centre distance minus radius r_cs) is below this (m).
pub const NEAR_CLEARANCE: f64 = 0.3;

/// One control step of a closed-loop run.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Movement index within the set.
    pub movement: usize,
    /// Step within the movement.
    pub step: usize,
    /// What the controller was given.
    pub input: MpcInput,
    /// ESDF clearance of the closest sphere at `input.q` (m).
    pub clearance: f64,
}

impl Sample {
    /// Whether the sample is near an obstacle (see [`NEAR_CLEARANCE`]).
    pub fn is_near(&self) -> bool {
        self.clearance < NEAR_CLEARANCE
    }
}

/// The table's layers at the default robot's sphere heights, as the
/// controller node queries them; with `MPC_BENCH_NO_LAYERS` set, `None`:
/// the benches then query the 3D table (for comparison).
pub fn layers() -> Option<controller::EsdfLayers<'static>> {
    static LAYERS: std::sync::OnceLock<Option<controller::EsdfLayers<'static>>> =
        std::sync::OnceLock::new();
    *LAYERS.get_or_init(|| {
        if std::env::var_os("MPC_BENCH_NO_LAYERS").is_some() {
            return None;
        }
        let esdf = fixtures::default_esdf();
        let robot = fixtures::default_robot().model;
        Some(shm_bridge::control::leaked_layers(&esdf, &robot).expect("the default robot fits"))
    })
}

/// An environment knob's value, or `default` when unset or not a number.
pub fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Pins the calling thread to the last core, so that a measurement does
/// not migrate; returns the core, or why not.
pub fn pin_to_one_core() -> Result<usize, String> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let core = cores - 1;
    pin_to_core(core).map(|()| core)
}

/// Pins the calling thread to `core`, or says why not.
pub fn pin_to_core(core: usize) -> Result<(), String> {
    // SAFETY: `set` is a plain bit set that CPU_ZERO/CPU_SET initialize;
    // pid 0 is the calling thread.
    let status = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(core, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if status == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// The time budget's clock: nanoseconds since the closed loop began.
pub struct MonotonicClock(pub std::time::Instant);

impl Clock for MonotonicClock {
    fn now_ns(&mut self) -> u64 {
        u64::try_from(self.0.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

/// A fresh workspace on the heap, initialized in place.
pub fn workspace() -> Box<MpcWorkspace<N>> {
    let mut slot = Box::<MpcWorkspace<N>>::new_uninit();
    MpcWorkspace::init_in_place(&mut slot);
    // SAFETY: `init_in_place` initialized the whole value.
    unsafe { slot.assume_init() }
}

/// Smallest ESDF clearance over the robot's spheres at `q`.
pub fn clearance(robot: &RobotModel, esdf: &EsdfView, q: &[f64; 3]) -> f64 {
    let frames = LinkFrames::new(robot, q);
    robot
        .spheres
        .iter()
        .map(|s| esdf.distance(&sphere_centre(&frames, s)) - s.radius)
        .fold(f64::INFINITY, f64::min)
}

/// The default fixtures' movement set (the paper's: 20 s each, two
/// segments, a quarter aimed at the nearest obstacle), `count` movements.
pub fn movements(count: usize) -> Vec<shm_bridge::movement::MovementSpec> {
    let settings = GeneratorSettings {
        count,
        ..GeneratorSettings::default()
    };
    generate(
        &fixtures::default_robot(),
        &fixtures::default_room(),
        &settings,
    )
    .expect("the default fixtures generate movements")
}

/// What one closed-loop step produced: the sample and the solve's outcome.
pub struct Step {
    /// The instance.
    pub sample: Sample,
    /// The report, or the error (the safe command was applied).
    pub result: Result<SolveReport, SolveError>,
}

/// Runs every movement in closed loop with `solve` and `params`, calling
/// `on_step` after each solve (with the solve's wall time in ns, measured
/// around `solve` only) so that a caller can also act between steps.
pub fn run_closed_loop(
    params: MpcParams,
    settings: &SolverSettings,
    movements: &[shm_bridge::movement::MovementSpec],
    workspace: &mut MpcWorkspace<N>,
    mut on_step: impl FnMut(&Step, u64),
) {
    let robot = fixtures::default_robot().model;
    let esdf = fixtures::default_esdf();
    let problem = MpcProblem {
        robot: &robot,
        esdf,
        layers: layers(),
        params,
    };
    let ts = robot.sample_time;
    // Read only when the settings carry a time budget.
    let mut clock = MonotonicClock(std::time::Instant::now());
    for (m, movement) in movements.iter().enumerate() {
        // Fresh: no SQP warm start and no QP working set from the last movement.
        workspace.reset();
        let mut input = MpcInput {
            q: movement.initial_q,
            reference_velocity: [0.0; 3],
            previous_command: [0.0; 3],
            command_before_previous: [0.0; 3],
        };
        for k in 0..movement.sample_count(ts) {
            input.reference_velocity = movement.reference_velocity(k, ts);
            let started = std::time::Instant::now();
            let result = solve_with(
                &problem,
                &input,
                settings,
                workspace,
                &mut BuiltinQp,
                &mut clock,
                &mut NoObserver,
            );
            let elapsed = started.elapsed().as_nanos() as u64;
            let (command, result) = match result {
                Ok((command, report)) => (command, Ok(report)),
                Err(e) => (safe_command(&robot, &input.previous_command), Err(e)),
            };
            let sample = Sample {
                movement: m,
                step: k,
                input,
                clearance: clearance(&robot, &esdf, &input.q),
            };
            on_step(&Step { sample, result }, elapsed);
            // The plant's end stops, as in shm-bridge's plant: the soft
            // position rows may let a braking plan cross a limit.
            let limits = &robot.limits;
            for (j, (q, u)) in input.q.iter_mut().zip(command).enumerate() {
                *q = (*q + ts * u).clamp(limits.position_min[j], limits.position_max[j]);
            }
            input.command_before_previous = input.previous_command;
            input.previous_command = command;
        }
    }
}

/// The samples of closed-loop runs of `movements` with `params`.
pub fn record(params: MpcParams, movements: &[shm_bridge::movement::MovementSpec]) -> Vec<Sample> {
    let mut workspace = workspace();
    let mut samples = Vec::new();
    run_closed_loop(
        params,
        &SolverSettings::default(),
        movements,
        &mut workspace,
        |step, _| samples.push(step.sample),
    );
    samples
}
