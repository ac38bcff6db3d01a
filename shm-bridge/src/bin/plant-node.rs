//! `plant-node`: the simulated IGT robot, served over iceoryx2.
//!
//! Serves movement requests on `<prefix>/plant/movement`, plays each against
//! the controller through `<prefix>/plant/state` and
//! `<prefix>/controller/command`, and answers with the trajectory log. See
//! `PROTOCOL.md`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use shm_bridge::ServiceNames;
use shm_bridge::live::LiveInputSettings;
use shm_bridge::movement::PacingMode;
use shm_bridge::nodes::{
    IdleStrategy, PlantTiming, exit_with_parent, log_to_stderr, pin_to_cpu, run_plant_node,
};
use shm_bridge::plant::{Actuator, Plant};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Mode {
    /// Sample k+1 only after the command for sample k, as fast as possible.
    Lockstep,
    /// Paced at Ts wall clock; a late command is a deadline miss.
    RealTime,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Wait {
    /// Spin: the lowest latency, one core busy (the plant is the timing reference).
    Busy,
    /// Spin briefly, then sleep between polls.
    SpinSleep,
    /// Yield the core between polls (node pairs sharing cores).
    Yield,
}

/// Command-line options of `plant-node`.
#[derive(Parser, Debug)]
#[command(
    version,
    about = "Simulated IGT C-arm plant over iceoryx2 shared memory"
)]
struct Args {
    /// Run prefix of every service and node name.
    #[arg(long)]
    prefix: String,
    /// Robot fixture (default: the embedded fixtures/robot.toml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Room fixture (default: the embedded fixtures/room.toml).
    #[arg(long)]
    room: Option<PathBuf>,
    /// Pacing mode.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    mode: Mode,
    /// Real-time mode: command deadline after each state (ms); default 0.8·Ts.
    #[arg(long)]
    deadline_ms: Option<f64>,
    /// First-order actuator lag time constant (ms); ideal actuators without it.
    #[arg(long)]
    lag_ms: Option<f64>,
    /// Fail a movement after this long without a command from a live controller (ms).
    #[arg(long, default_value_t = 10_000.0)]
    unresponsive_timeout_ms: f64,
    /// Controller liveness check interval while waiting for a command (ms).
    #[arg(long, default_value_t = 20.0)]
    liveness_ms: f64,
    /// How to wait for each command.
    #[arg(long, value_enum, default_value_t = Wait::Busy)]
    wait: Wait,
    /// Take every movement's reference from the `<prefix>/live/input` board
    /// that `tuner live` creates, instead of its segments (PROTOCOL.md §10).
    #[arg(long)]
    live_input: bool,
    /// With --live-input: an input older than this counts as zero (ms).
    #[arg(long, default_value_t = 250.0)]
    live_staleness_ms: f64,
    /// Pin the process to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Exit when the process with this pid (the driver that started it) exits.
    #[arg(long)]
    parent_pid: Option<u32>,
}

fn millis(name: &str, value: f64) -> Result<Duration, String> {
    if value.is_finite() && value > 0.0 {
        Ok(Duration::from_secs_f64(value / 1000.0))
    } else {
        Err(format!("--{name} must be positive and finite, got {value}"))
    }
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
    let room = match &args.room {
        Some(path) => fixtures::load_room(path).map_err(|e| e.to_string())?,
        None => fixtures::default_room(),
    };
    let actuator = match args.lag_ms {
        None => Actuator::Ideal,
        Some(ms) => Actuator::FirstOrderLag {
            time_constant_s: millis("lag-ms", ms)?.as_secs_f64(),
        },
    };
    let ts = robot.model.sample_time;
    let deadline = match args.deadline_ms {
        Some(ms) => millis("deadline-ms", ms)?,
        None => Duration::from_secs_f64(0.8 * ts),
    };
    if deadline.as_secs_f64() > ts {
        return Err(format!(
            "--deadline-ms {} exceeds the sample time Ts = {} ms",
            deadline.as_secs_f64() * 1e3,
            ts * 1e3
        ));
    }
    let timing = PlantTiming {
        mode: match args.mode {
            Mode::Lockstep => PacingMode::Lockstep,
            Mode::RealTime => PacingMode::RealTime,
        },
        deadline,
        unresponsive_timeout: millis("unresponsive-timeout-ms", args.unresponsive_timeout_ms)?,
        liveness_interval: millis("liveness-ms", args.liveness_ms)?,
        command_wait: match args.wait {
            Wait::Busy => IdleStrategy::BusyPoll,
            Wait::SpinSleep => IdleStrategy::SpinThenSleep,
            Wait::Yield => IdleStrategy::Yield,
        },
        live_input: if args.live_input {
            Some(LiveInputSettings {
                staleness: millis("live-staleness-ms", args.live_staleness_ms)?,
                ..LiveInputSettings::for_joystick(robot.joystick)
            })
        } else {
            None
        },
        ..PlantTiming::default()
    };
    let mut plant = Plant::new(robot.model, room, actuator).map_err(|e| e.to_string())?;
    run_plant_node(&names, &mut plant, timing).map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    // Before anything else: a SIGTERM during start-up must end the node
    // cleanly, not kill it half-registered.
    shm_bridge::services::hold_termination_signals();
    log_to_stderr();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("plant-node: {e}");
            ExitCode::FAILURE
        }
    }
}
