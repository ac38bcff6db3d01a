//! `controller-node`: the MPC shared controller, served over iceoryx2.
//!
//! Subscribes to `<prefix>/plant/state`, solves, publishes on
//! `<prefix>/controller/command`, and serves configurations on
//! `<prefix>/controller/config`. See `PROTOCOL.md`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use controller::mpc::SolverSettings;
use shm_bridge::ServiceNames;
use shm_bridge::control::{ControllerCore, MpcController, ResolvedRate};
use shm_bridge::nodes::{
    CountingAllocator, Fault, IdleStrategy, exit_with_parent, log_to_stderr, pin_to_cpu,
    run_controller_node,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Idle {
    /// Spin on the subscriber: lowest latency, one core busy.
    Busy,
    /// Spin briefly after each message, then sleep between polls.
    SpinSleep,
    /// Yield the core between polls (node pairs sharing cores).
    Yield,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Kind {
    /// The paper's MPC shared controller (SQP with the built-in QP solver).
    Mpc,
    /// Damped least-squares resolved rate: cheap, ignores obstacles (protocol tests).
    ResolvedRate,
}

/// Command-line options of `controller-node`.
#[derive(Parser, Debug)]
#[command(version, about = "MPC shared controller over iceoryx2 shared memory")]
struct Args {
    /// Run prefix of every service and node name.
    #[arg(long)]
    prefix: String,
    /// Robot fixture (default: the embedded fixtures/robot.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Query the 3D ESDF table instead of its layers at the sphere heights
    /// (the same field up to f32 rounding; the layers are faster).
    #[arg(long)]
    no_esdf_layers: bool,
    /// ESDF table of the room (default: the embedded fixtures/room.esdf).
    #[arg(long)]
    esdf: Option<PathBuf>,
    /// Which controller to run.
    #[arg(long, value_enum, default_value_t = Kind::Mpc)]
    controller: Kind,
    /// Wall-time budget of one solve (µs); none by default.
    #[arg(long)]
    time_budget_us: Option<u64>,
    /// How to wait for the next state.
    #[arg(long, value_enum, default_value_t = Idle::Busy)]
    idle: Idle,
    /// Print every movement's sample count and hot-path heap allocations on
    /// stderr (by default only a movement whose hot path allocated is
    /// reported).
    #[arg(long)]
    report_allocations: bool,
    /// Pin the process to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Exit when the process with this pid (the driver that started it) exits.
    #[arg(long)]
    parent_pid: Option<u32>,
    /// Fault injection for tests: abort the process at the n-th command.
    #[arg(long)]
    fault_abort_after: Option<u64>,
    /// Fault injection for tests: apply the --fault-* option only in the
    /// first process that creates this file (a restarted node finds it and
    /// runs without the fault): a one-off crash.
    #[arg(long, value_name = "FILE")]
    fault_once: Option<std::path::PathBuf>,
    /// Fault injection for tests: stop answering (staying alive) after n commands.
    #[arg(long)]
    fault_stall_after: Option<u64>,
    /// Fault injection for tests: send NaN and huge velocities.
    #[arg(long)]
    fault_hostile_commands: bool,
    /// Fault injection for tests: send every n-th command 60 ms late.
    #[arg(long)]
    fault_late_every: Option<u64>,
    /// Fault injection for tests: sleep this many µs between an empty poll of
    /// the states and the poll of the configuration requests.
    #[arg(long)]
    fault_slow_idle_poll_us: Option<u64>,
}

fn run(args: Args) -> Result<(), String> {
    if let Some(parent) = args.parent_pid {
        exit_with_parent(parent).map_err(|e| e.to_string())?;
    }
    if let Some(cpu) = args.cpu {
        pin_to_cpu(cpu).map_err(|e| e.to_string())?;
    }
    let names = ServiceNames::new(&args.prefix).map_err(|e| e.to_string())?;
    let robot = match &args.robot {
        Some(path) => fixtures::load_robot(path).map_err(|e| e.to_string())?,
        None => fixtures::default_robot(),
    };
    let idle = match args.idle {
        Idle::Busy => IdleStrategy::BusyPoll,
        Idle::SpinSleep => IdleStrategy::SpinThenSleep,
        Idle::Yield => IdleStrategy::Yield,
    };
    let faults = [
        args.fault_abort_after.map(Fault::AbortAfter),
        args.fault_stall_after.map(Fault::StallAfter),
        args.fault_hostile_commands
            .then_some(Fault::HostileCommands),
        args.fault_late_every.map(Fault::LateEvery),
        args.fault_slow_idle_poll_us.map(Fault::SlowIdlePoll),
    ];
    let mut given = faults.into_iter().flatten();
    let fault = given.next().unwrap_or(Fault::None);
    if given.next().is_some() {
        return Err("at most one --fault-* option may be given".to_owned());
    }
    let fault = match &args.fault_once {
        Some(path) if std::fs::File::create_new(path).is_err() => Fault::None,
        _ => fault,
    };
    match args.controller {
        Kind::Mpc => {
            let table: &'static [u8] = match &args.esdf {
                // Read once and kept for the life of the process: the view borrows it.
                Some(path) => Box::leak(
                    std::fs::read(path)
                        .map_err(|e| format!("cannot read ESDF table {}: {e}", path.display()))?
                        .into_boxed_slice(),
                ),
                None => fixtures::DEFAULT_ESDF_TABLE,
            };
            let esdf = controller::EsdfView::from_bytes(table).map_err(|e| {
                format!(
                    "ESDF table {}: {e}",
                    args.esdf
                        .as_ref()
                        .map_or("(embedded)".to_owned(), |p| p.display().to_string())
                )
            })?;
            // A table beside the room would refuse every state as a collision.
            fixtures::esdf_build::check_covers_robot(esdf.header(), &robot.model).map_err(|e| {
                format!(
                    "ESDF table {} does not cover the robot {}: {e}",
                    args.esdf
                        .as_ref()
                        .map_or("(embedded)".to_owned(), |p| p.display().to_string()),
                    args.robot
                        .as_ref()
                        .map_or("(embedded)".to_owned(), |p| p.display().to_string())
                )
            })?;
            // The tunable settings (caps, tolerances, ρ) come with each
            // configuration; the budget is the node's.
            let settings = SolverSettings {
                time_budget_ns: args.time_budget_us.map(|us| us.saturating_mul(1000)),
                ..SolverSettings::default()
            };
            // The table and its layers live as long as the process.
            let layers = if args.no_esdf_layers {
                None
            } else {
                Some(
                    shm_bridge::control::leaked_layers(&esdf, &robot.model)
                        .map_err(|e| e.to_string())?,
                )
            };
            let mpc = MpcController::new(robot.model, esdf, layers, settings)
                .map_err(|e| e.to_string())?;
            let mut core = ControllerCore::new(mpc);
            run_controller_node(&names, &mut core, idle, fault, args.report_allocations)
                .map_err(|e| e.to_string())
        }
        Kind::ResolvedRate => {
            let mut core = ControllerCore::new(ResolvedRate::new(robot.model));
            run_controller_node(&names, &mut core, idle, fault, args.report_allocations)
                .map_err(|e| e.to_string())
        }
    }
}

fn main() -> ExitCode {
    // Before anything else: a SIGTERM during start-up must end the node
    // cleanly, not kill it half-registered.
    shm_bridge::services::hold_termination_signals();
    log_to_stderr();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("controller-node: {e}");
            ExitCode::FAILURE
        }
    }
}
