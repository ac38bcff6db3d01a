//! The robot side of a live session: the nodes, the live input board, the
//! state monitor, controller switching and the study's trials.
//!
//! Two threads, because iceoryx2 ports stay on the thread that made them:
//! - the *robot thread* owns the [`Driver`] (both node processes) and plays
//!   one movement at a time, blocking until it ends;
//! - the *session thread* owns the input board's writer, a subscriber to the
//!   plant's states and a reader of the controller's command board. It runs
//!   a 250 µs loop: it takes the page's commands, writes the user's input,
//!   watches every state (telemetry for the pages, goal detection, latency
//!   and deadline figures) and decides what the robot plays next.

use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use controller::kinematics::{SphereKinematics, ee_pose, ee_pose_jacobian};
use shm_bridge::messages::{
    CommandStatus, FLAG_HELD_COMMAND, FLAG_MOVEMENT_END, JointCommand, LiveInput, PlantState,
    monotonic_ns,
};
use shm_bridge::services::{
    COMMAND_KEY, LIVE_INPUT_KEY, create_live_input_board, create_node, open_command_board,
    open_state_service,
};
use shm_bridge::{MovementLog, MovementSpec, Segment, ServiceNames};

use super::recorder::{Recorder, Rescued, Saved};
use super::robot::{RobotCommand, RobotEvent, spawn_robot};
use super::views::{Event, SphereView, StatusView, Telemetry, TrialView, scene_json, status_name};
use super::{INPUT_STALL, LiveError, LiveOptions, SessionStats, StudySetup};
use crate::user_study::{
    RECORD_VERSION, StudyError, TrialOutcome, TrialRecord, TrialSlot, participant_schedule,
    read_trials, validate_participant_id,
};
use autotune::xi::Xi;

/// The board is rewritten at least this often, so the plant's staleness
/// check (250 ms) only fires when this process stops.
const BOARD_HEARTBEAT: Duration = Duration::from_millis(20);
/// The session loop's period.
const LOOP_PERIOD: Duration = Duration::from_micros(250);
/// Longest free-drive movement; a new one continues from where it ended.
const FREE_DRIVE_S: f64 = 600.0;
/// Where the robot waits before the first movement, without a study.
pub const HOME_Q: [f64; 3] = [3.0, 0.3, -0.6];

/// Which controller free driving uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriveController {
    /// The base ξ.
    Base,
    /// The tuned ξ.
    Tuned,
    /// Any ξ.
    Custom(Xi),
    /// The front point at this position of [`LiveOptions::front`].
    Front(usize),
}

/// What a page asks of the session.
#[derive(Clone, Debug, PartialEq)]
pub enum UiCommand {
    /// The user's reference velocity (m/s, m/s, rad/s), received at `received`.
    Input {
        /// ẋ, ẏ, θ̇.
        velocity: [f64; 3],
        /// When the server received it.
        received: Instant,
    },
    /// Drive freely with a controller (outside a trial).
    Drive(DriveController),
    /// Stop driving.
    Idle,
    /// The participant of the next trials.
    Participant(String),
    /// Start the participant's next trial.
    StartTrial,
    /// End the running trial without a result.
    AbortTrial,
    /// A page's measured frame rate (frames per second).
    FrameRate(f64),
}

/// Shared with the server: the session's channels and figures.
#[derive(Clone)]
pub struct SessionHandle {
    /// Commands for the session thread.
    pub commands: Sender<UiCommand>,
    /// JSON messages for every connected page.
    pub events: tokio::sync::broadcast::Sender<String>,
    /// The figures so far.
    pub stats: Arc<Mutex<SessionStats>>,
    /// The last state and status messages, for a page that connects.
    pub snapshot: Arc<Mutex<(String, String)>>,
    /// The scene: room, robot, joystick limits, goals (JSON).
    pub scene: Arc<String>,
    /// Set to end the session.
    pub shutdown: Arc<std::sync::atomic::AtomicBool>,
    /// Why the session ended on its own, when it did: the server then
    /// stops too, and `tuner live` exits with this error.
    pub failure: Arc<Mutex<Option<String>>>,
    /// How many front points free driving may switch among.
    pub front_points: usize,
}

/// Starts the robot and the session; returns the handle and the session
/// thread, which ends when [`SessionHandle::shutdown`] is set.
pub fn start(options: &LiveOptions) -> Result<(SessionHandle, JoinHandle<()>), LiveError> {
    let names = ServiceNames::unique();
    let (events, _) = tokio::sync::broadcast::channel(256);
    let (commands, command_rx) = mpsc::channel();
    let handle = SessionHandle {
        commands,
        events,
        stats: Arc::new(Mutex::new(SessionStats::default())),
        snapshot: Arc::new(Mutex::new((String::new(), String::new()))),
        scene: Arc::new(scene_json(options)),
        shutdown: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        failure: Arc::new(Mutex::new(None)),
        front_points: options.front.len(),
    };
    let (ready_tx, ready_rx) = mpsc::channel();
    let thread_handle = handle.clone();
    let thread_options = options.clone();
    let thread = std::thread::Builder::new()
        .name("live-session".into())
        .spawn(move || {
            let mut session = match Session::new(&thread_options, names, thread_handle, command_rx)
            {
                Ok(session) => session,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let _ = ready_tx.send(Ok(()));
            let result = session.run();
            session.finish();
            if let Err(e) = result {
                // Never silent: the pages, the terminal, and `tuner live`'s exit.
                let text = format!("the session ended: {e}; restart `tuner live`");
                session.notice("error", text.clone());
                if let Ok(mut failure) = session.handle.failure.lock() {
                    *failure = Some(e.to_string());
                }
                session
                    .handle
                    .shutdown
                    .store(true, std::sync::atomic::Ordering::Relaxed);
            }
        })
        .map_err(|e| LiveError::Robot(e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok((handle, thread)),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(LiveError::Robot("the session thread ended at start".into())),
    }
}

/// What the robot is doing.
enum Mode {
    Idle,
    Drive {
        controller: DriveController,
        movement: u32,
    },
    Trial(RunningTrial),
}

struct RunningTrial {
    participant: String,
    slot: TrialSlot,
    movement: u32,
    started_utc: String,
    reached_at: Option<f64>,
    aborted: Option<String>,
}

/// What to play once the current movement has ended.
enum Next {
    Nothing,
    Drive(DriveController),
    Trial,
}

struct Session {
    options: LiveOptions,
    handle: SessionHandle,
    commands: Receiver<UiCommand>,
    robot: Sender<RobotCommand>,
    robot_events: Receiver<RobotEvent>,
    _robot_thread: JoinHandle<()>,
    names: ServiceNames,
    node: shm_bridge::iceoryx2::prelude::Node<shm_bridge::services::Ipc>,
    input: shm_bridge::iceoryx2::port::writer::EntryHandleMut<
        shm_bridge::services::Ipc,
        u32,
        LiveInput,
    >,
    _input_writer: shm_bridge::iceoryx2::port::writer::Writer<shm_bridge::services::Ipc, u32>,
    _input_board: shm_bridge::services::LiveInputBoard,
    states: shm_bridge::iceoryx2::port::subscriber::Subscriber<
        shm_bridge::services::Ipc,
        PlantState,
        (),
    >,
    _state_service: shm_bridge::services::StateService,
    command_reader: Option<CommandReader>,
    started: Instant,
    // Input.
    velocity: [f64; 3],
    last_input: Option<Instant>,
    input_sequence: u64,
    last_write: Option<Instant>,
    stop_movement: Option<u32>,
    pending_change: Option<([f64; 3], Instant)>,
    awaiting_command: Option<(u64, Instant)>,
    latencies_ms: Vec<f64>,
    fps: Vec<f64>,
    // Robot.
    q: [f64; 3],
    mode: Mode,
    next: Next,
    next_movement_id: u32,
    last_command: JointCommand,
    last_state_sequence: Option<u64>,
    // Study.
    participant: Option<String>,
    last_result: Option<String>,
    recorder: Option<Recorder>,
    /// What the page shows until it is resolved (unsaved trials, restarts).
    restarts: Vec<String>,
}

/// The controller's board, open while the controller runs. Fields drop in
/// order: entry, reader, board.
struct CommandReader {
    entry: shm_bridge::iceoryx2::port::reader::EntryHandle<
        shm_bridge::services::Ipc,
        u32,
        JointCommand,
    >,
    _reader: shm_bridge::iceoryx2::port::reader::Reader<shm_bridge::services::Ipc, u32>,
    _board: shm_bridge::services::CommandBoard,
}

fn bridge(e: impl std::fmt::Display) -> LiveError {
    LiveError::Robot(e.to_string())
}

impl Session {
    fn new(
        options: &LiveOptions,
        names: ServiceNames,
        handle: SessionHandle,
        commands: Receiver<UiCommand>,
    ) -> Result<Self, LiveError> {
        let node = create_node(&format!("{}/live", names.prefix()), false).map_err(bridge)?;
        // The board exists before the plant starts: the plant opens it once.
        let input_board = create_live_input_board(&node, &names).map_err(bridge)?;
        let input_writer = input_board
            .writer_builder()
            .create()
            .map_err(|e| bridge(format!("live input writer: {e:?}")))?;
        let input = input_writer
            .entry::<LiveInput>(&LIVE_INPUT_KEY)
            .map_err(|e| bridge(format!("live input entry: {e:?}")))?;
        let state_service = open_state_service(&node, &names).map_err(bridge)?;
        let states = state_service
            .subscriber_builder()
            .create()
            .map_err(|e| bridge(format!("state subscriber: {e:?}")))?;
        let (robot, robot_rx) = mpsc::channel();
        let (events_tx, robot_events) = mpsc::channel();
        let robot_thread = spawn_robot(options, &names, robot_rx, events_tx)?;
        match robot_events.recv_timeout(Duration::from_secs(30)) {
            Ok(RobotEvent::Ready) => {}
            Ok(RobotEvent::Finished { result: Err(e), .. }) => return Err(LiveError::Nodes(e)),
            _ => return Err(LiveError::Robot("the nodes did not come up".into())),
        }
        let q = options
            .study
            .as_ref()
            .and_then(|s| s.plan.goals.first())
            .map_or(HOME_Q, |g| g.start_q);
        let session = Session {
            options: options.clone(),
            handle,
            commands,
            robot,
            robot_events,
            _robot_thread: robot_thread,
            names,
            node,
            input,
            _input_writer: input_writer,
            _input_board: input_board,
            states,
            _state_service: state_service,
            command_reader: None,
            started: Instant::now(),
            velocity: [0.0; 3],
            last_input: None,
            input_sequence: 0,
            last_write: None,
            stop_movement: None,
            pending_change: None,
            awaiting_command: None,
            latencies_ms: Vec::new(),
            fps: Vec::new(),
            q,
            mode: Mode::Idle,
            next: Next::Nothing,
            next_movement_id: 1,
            last_command: JointCommand::NONE,
            last_state_sequence: None,
            participant: None,
            last_result: None,
            recorder: options.study.clone().map(Recorder::new),
            restarts: Vec::new(),
        };
        session.publish_pose(None);
        session.publish_status();
        Ok(session)
    }

    fn run(&mut self) -> Result<(), LiveError> {
        use std::sync::atomic::Ordering;
        while !self.handle.shutdown.load(Ordering::Relaxed) {
            loop {
                match self.commands.try_recv() {
                    Ok(command) => self.command(command),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => return Ok(()),
                }
            }
            while let Ok(event) = self.robot_events.try_recv() {
                self.robot_event(event);
            }
            self.retry_unsaved();
            self.watch_states()?;
            self.watch_commands();
            self.write_input();
            std::thread::sleep(LOOP_PERIOD);
        }
        // Leave the robot at rest: a running movement is ended.
        self.velocity = [0.0; 3];
        if let Some(id) = self.running_movement() {
            self.stop_movement = Some(id);
        }
        self.write_input();
        Ok(())
    }

    /// Tells the page, and the terminal's log: an error there is a warning
    /// of the session, the rest is information.
    fn notice(&self, level: &'static str, text: String) {
        match level {
            "error" => tracing::warn!("live session: {text}"),
            _ => tracing::info!("live session: {text}"),
        }
        if let Ok(json) = serde_json::to_string(&Event::Notice { level, text }) {
            let _ = self.handle.events.send(json);
        }
    }

    fn running_movement(&self) -> Option<u32> {
        match &self.mode {
            Mode::Idle => None,
            Mode::Drive { movement, .. } => Some(*movement),
            Mode::Trial(t) => Some(t.movement),
        }
    }

    fn command(&mut self, command: UiCommand) {
        match command {
            UiCommand::Input { velocity, received } => self.input(velocity, received),
            UiCommand::FrameRate(fps) => {
                if fps.is_finite() && fps > 0.0 && fps < 1000.0 {
                    self.fps.push(fps);
                    self.update_latency_stats();
                }
            }
            UiCommand::Drive(controller) => {
                if matches!(self.mode, Mode::Trial(_)) {
                    self.notice("error", "a trial is running: abort it first".into());
                    return;
                }
                self.switch_to(Next::Drive(controller));
            }
            UiCommand::Idle => {
                if matches!(self.mode, Mode::Trial(_)) {
                    self.notice("error", "a trial is running: abort it first".into());
                    return;
                }
                self.switch_to(Next::Nothing);
            }
            UiCommand::Participant(id) => {
                if self.options.study.is_none() {
                    self.notice(
                        "error",
                        "this live session runs no study (start it with --study)".into(),
                    );
                } else if matches!(self.mode, Mode::Trial(_)) {
                    self.notice("error", "a trial is running".into());
                } else if let Err(e) = validate_participant_id(&id) {
                    self.notice("error", e.to_string());
                } else {
                    self.participant = Some(id);
                    self.last_result = None;
                    self.publish_status();
                }
            }
            UiCommand::StartTrial => {
                if self.options.study.is_none() || self.participant.is_none() {
                    self.notice("error", "enter a participant id first".into());
                } else if matches!(self.mode, Mode::Trial(_)) {
                    self.notice("error", "a trial is running".into());
                } else if self.next_slot().is_none() {
                    self.notice("info", "this participant has done every trial".into());
                } else {
                    self.switch_to(Next::Trial);
                }
            }
            UiCommand::AbortTrial => {
                if let Mode::Trial(trial) = &mut self.mode {
                    trial.aborted = Some("aborted by the experimenter".into());
                    self.stop_movement = Some(trial.movement);
                    self.last_write = None;
                }
            }
        }
    }

    fn input(&mut self, velocity: [f64; 3], received: Instant) {
        let joystick = &self.options.robot.joystick;
        let valid = velocity.iter().all(|v| v.is_finite())
            && autotune::movements::joystick_excess(&velocity, joystick).is_none();
        let velocity = if valid {
            velocity
        } else {
            if let Ok(mut stats) = self.handle.stats.lock() {
                stats.refused_inputs += 1;
            }
            self.notice(
                "error",
                format!(
                    "input {velocity:?} refused: every value must be finite and within the \
                     joystick limits ({} m/s, {} rad/s); the reference is zero",
                    joystick.linear_speed_max, joystick.angular_speed_max
                ),
            );
            [0.0; 3]
        };
        self.last_input = Some(received);
        if velocity != self.velocity {
            self.velocity = velocity;
            // Timed only while the robot plays a movement: an input given
            // at rest waits for the next movement, not for the controller.
            self.pending_change = self.running_movement().map(|_| (velocity, received));
            self.last_write = None;
        }
    }

    /// Ends the current movement (if any) and plays `next` after it.
    fn switch_to(&mut self, next: Next) {
        self.next = next;
        match self.running_movement() {
            Some(id) => {
                self.stop_movement = Some(id);
                self.last_write = None;
            }
            None => self.play_next(),
        }
    }

    fn next_slot(&self) -> Option<TrialSlot> {
        let study = self.options.study.as_ref()?;
        let participant = self.participant.as_ref()?;
        let done = self.done_trials(study, participant);
        participant_schedule(&study.plan, participant)
            .into_iter()
            .find(|slot| !done.contains(&slot.index))
    }

    fn new_movement(&mut self, start_q: [f64; 3], duration_s: f64) -> MovementSpec {
        let id = self.next_movement_id;
        self.next_movement_id += 1;
        MovementSpec {
            id,
            initial_q: start_q,
            segments: vec![Segment {
                duration_s,
                velocity: [0.0; 3],
            }],
        }
    }

    fn play_next(&mut self) {
        self.pending_change = None;
        self.awaiting_command = None;
        match std::mem::replace(&mut self.next, Next::Nothing) {
            Next::Nothing => self.mode = Mode::Idle,
            Next::Drive(controller) => {
                let xi = match controller {
                    DriveController::Base => self.options.controllers.base,
                    DriveController::Tuned => self.options.controllers.tuned,
                    DriveController::Custom(xi) => xi,
                    // The server admits only positions of the front.
                    DriveController::Front(k) => match self.options.front.get(k) {
                        Some(choice) => choice.xi,
                        None => {
                            self.mode = Mode::Idle;
                            self.publish_status();
                            return;
                        }
                    },
                };
                let movement = self.new_movement(self.q, FREE_DRIVE_S);
                self.mode = Mode::Drive {
                    controller,
                    movement: movement.id,
                };
                let _ = self.robot.send(RobotCommand::Play {
                    movement,
                    config: xi.to_config(),
                });
            }
            Next::Trial => {
                let (Some(slot), Some(study), Some(participant)) = (
                    self.next_slot(),
                    self.options.study.clone(),
                    self.participant.clone(),
                ) else {
                    self.mode = Mode::Idle;
                    self.publish_status();
                    return;
                };
                let goal = &study.plan.goals[slot.goal];
                let movement = self.new_movement(goal.start_q, study.plan.time_limit_s);
                self.q = goal.start_q;
                let xi = self.options.controllers.params(slot.role);
                self.mode = Mode::Trial(RunningTrial {
                    participant,
                    slot,
                    movement: movement.id,
                    started_utc: autotune::utc_stamp(),
                    reached_at: None,
                    aborted: None,
                });
                let _ = self.robot.send(RobotCommand::Play {
                    movement,
                    config: xi.to_config(),
                });
            }
        }
        self.publish_status();
    }

    fn robot_event(&mut self, event: RobotEvent) {
        let (movement_id, result) = match event {
            RobotEvent::Finished {
                movement_id,
                result,
            } => (movement_id, result),
            RobotEvent::Ready => return,
            RobotEvent::Restarted { reason } => {
                self.nodes_restarted(reason);
                return;
            }
            RobotEvent::RestartFailed { reason, error } => {
                let text = format!(
                    "{reason}; restarting the nodes failed: {error}; no movement can run: \
                     restart `tuner live`"
                );
                self.notice("error", text.clone());
                self.restarts.push(text);
                self.publish_status();
                return;
            }
        };
        if self.running_movement() != Some(movement_id) {
            return;
        }
        let log = match result {
            Ok(log) => log,
            Err(e) => {
                self.notice("error", format!("movement {movement_id} failed: {e}"));
                if let Mode::Trial(trial) = &mut self.mode {
                    trial.aborted = Some(format!("the movement failed: {e}"));
                }
                MovementLog {
                    movement_id,
                    sample_time: self.options.robot.model.sample_time,
                    mode: shm_bridge::PacingMode::RealTime,
                    config: None,
                    samples: Vec::new(),
                    final_q: self.q,
                    final_min_clearance: f64::NAN,
                    min_clearance: f64::NAN,
                    outcome: shm_bridge::MovementOutcome::Completed,
                    deadline_misses: 0,
                    rejected_commands: 0,
                    clamped_commands: 0,
                }
            }
        };
        if log
            .samples
            .iter()
            .all(|s| s.q.iter().all(|v| v.is_finite()))
        {
            self.q = log.final_q;
        }
        if let Ok(mut stats) = self.handle.stats.lock() {
            stats.movements += 1;
        }
        self.command_reader = None;
        let crashed = matches!(
            log.outcome,
            shm_bridge::MovementOutcome::ControllerDied { .. }
        );
        if crashed {
            self.notice(
                "error",
                format!(
                    "controller-node died during movement {movement_id}: the plant held the \
                     robot at rest"
                ),
            );
        } else if !log.samples.is_empty() {
            // A movement played through: earlier restarts are history.
            self.restarts.clear();
        }
        let mode = std::mem::replace(&mut self.mode, Mode::Idle);
        match mode {
            Mode::Trial(mut trial) => {
                if crashed && trial.aborted.is_none() {
                    trial.aborted = Some("controller-node died during the trial".into());
                }
                self.record_trial(trial, log);
            }
            Mode::Drive { controller, .. } => {
                // A free drive that ran out continues where it ended; one
                // that a crash ended does not.
                if matches!(self.next, Next::Nothing)
                    && self.stop_movement != Some(movement_id)
                    && !crashed
                {
                    self.next = Next::Drive(controller);
                }
            }
            Mode::Idle => {}
        }
        self.stop_movement = None;
        self.last_write = None;
        self.play_next();
        self.publish_pose(None);
    }

    fn record_trial(&mut self, trial: RunningTrial, log: MovementLog) {
        let (Some(study), Some(recorder)) = (self.options.study.clone(), self.recorder.as_mut())
        else {
            return;
        };
        let goal = &study.plan.goals[trial.slot.goal];
        let outcome = match (&trial.aborted, trial.reached_at) {
            (Some(reason), _) => TrialOutcome::Aborted(reason.clone()),
            (None, Some(_)) => TrialOutcome::Reached,
            (None, None) => TrialOutcome::TimeLimit,
        };
        let record = TrialRecord {
            version: RECORD_VERSION,
            participant: trial.participant.clone(),
            index: trial.slot.index,
            goal: goal.name.clone(),
            label: trial.slot.label.to_string(),
            role: trial.slot.role,
            params: self.options.controllers.params(trial.slot.role),
            outcome: outcome.clone(),
            time_to_goal_s: trial.reached_at,
            samples: log.samples.len(),
            started_utc: trial.started_utc,
            movement_outcome: format!("{:?}", log.outcome),
            final_q: Some(log.final_q),
            final_min_clearance: Some(log.final_min_clearance),
            deadline_misses: Some(log.deadline_misses),
            rejected_commands: Some(log.rejected_commands),
            clamped_commands: Some(log.clamped_commands),
        };
        let saved = recorder.save(trial.slot.goal, record, log);
        let result = match outcome {
            TrialOutcome::Reached => format!(
                "trial {} reached the goal in {:.1} s",
                trial.slot.index + 1,
                trial.reached_at.unwrap_or(0.0)
            ),
            TrialOutcome::TimeLimit => format!("trial {} ran out of time", trial.slot.index + 1),
            TrialOutcome::Aborted(reason) => {
                format!("trial {} ended: {reason}", trial.slot.index + 1)
            }
        };
        self.last_result = Some(result.clone());
        self.saved(&result, saved);
    }

    /// Says where a trial went, or that it is not saved yet.
    fn saved(&mut self, what: &str, saved: Result<Saved, StudyError>) {
        match saved {
            Ok(Saved::Folder(dir)) => {
                self.notice("info", format!("{what}; saved in {}", dir.display()));
            }
            Ok(Saved::Beside { taken, dir }) => self.notice(
                "error",
                format!(
                    "{what}; its folder {} existed already (an interrupted or concurrent \
                     recording), so it is kept as it is and this trial is saved in {}: \
                     check both before `tuner live-report`",
                    taken.display(),
                    dir.display()
                ),
            ),
            Err(e) => self.notice(
                "error",
                format!(
                    "{what}, but it is NOT saved: {e}; it is kept in memory and written again \
                     every {} s (free the disk or fix the folder; do not end the session \
                     before it is saved)",
                    super::recorder::RETRY_PERIOD.as_secs()
                ),
            ),
        }
        self.publish_status();
    }

    fn retry_unsaved(&mut self) {
        let Some(recorder) = self.recorder.as_mut() else {
            return;
        };
        for (record, result) in recorder.retry_due() {
            let what = format!("trial {} of {}", record.index + 1, record.participant);
            self.saved(&what, result);
        }
    }

    /// The robot thread restarted the nodes: every port to them starts over.
    fn nodes_restarted(&mut self, reason: String) {
        self.command_reader = None;
        self.last_state_sequence = None;
        self.last_command = JointCommand::NONE;
        self.awaiting_command = None;
        self.pending_change = None;
        self.last_write = None;
        if let Ok(mut stats) = self.handle.stats.lock() {
            stats.node_restarts += 1;
        }
        let text = format!(
            "{reason}; plant-node and controller-node were restarted at {} and the robot is \
             at rest: start the next movement",
            autotune::utc_stamp()
        );
        self.notice("error", text.clone());
        self.restarts.push(text);
        self.restarts.drain(..self.restarts.len().saturating_sub(3));
        self.publish_status();
    }

    /// At the end of the session: every unsaved trial is saved somewhere,
    /// or the terminal says it is lost.
    fn finish(&mut self) {
        let Some(recorder) = self.recorder.as_mut() else {
            return;
        };
        let fallback =
            std::env::temp_dir().join(format!("tuner-live-unsaved-{}", std::process::id()));
        for line in recorder.rescue(&fallback) {
            match line {
                Rescued::InPlace(text) => tracing::info!("live session: {text}"),
                Rescued::Elsewhere(text) | Rescued::Lost(text) => {
                    tracing::error!("live session: {text}")
                }
            }
        }
    }

    fn watch_states(&mut self) -> Result<(), LiveError> {
        loop {
            let sample = self
                .states
                .receive()
                .map_err(|e| bridge(format!("state receive: {e:?}")))?;
            let Some(sample) = sample else {
                return Ok(());
            };
            let state: PlantState = *sample.payload();
            drop(sample);
            self.state(&state);
        }
    }

    fn state(&mut self, state: &PlantState) {
        if self
            .last_state_sequence
            .is_some_and(|s| state.sequence <= s)
        {
            return;
        }
        self.last_state_sequence = Some(state.sequence);
        if state.flags & FLAG_MOVEMENT_END != 0 {
            return;
        }
        if self.command_reader.is_none() {
            self.command_reader = open_reader(&self.node, &self.names);
        }
        if let Ok(mut stats) = self.handle.stats.lock() {
            stats.samples += 1;
            if state.flags & FLAG_HELD_COMMAND != 0 {
                stats.deadline_misses += 1;
            }
        }
        // The first state that carries a changed input starts its clock.
        if let Some((velocity, received)) = self.pending_change
            && state.reference_velocity == velocity
        {
            self.awaiting_command = Some((state.sequence, received));
            self.pending_change = None;
        }
        self.q = state.q;
        let ee = ee_pose(&self.options.robot.model, &state.q);
        if let Mode::Trial(trial) = &mut self.mode
            && trial.reached_at.is_none()
            && trial.aborted.is_none()
            && state.movement_id == trial.movement
            && let Some(study) = &self.options.study
        {
            let goal = &study.plan.goals[trial.slot.goal];
            if (ee[0] - goal.target[0]).hypot(ee[1] - goal.target[1]) <= goal.radius {
                trial.reached_at = Some(state.time_s);
                self.stop_movement = Some(trial.movement);
                self.last_write = None;
            }
        }
        self.publish_pose(Some(state));
    }

    /// Reads the controller's latest answer: its status for the pages, and
    /// the end of a latency measurement.
    fn watch_commands(&mut self) {
        let Some(reader) = &self.command_reader else {
            return;
        };
        let command: JointCommand = *reader.entry.get();
        if command.sequence == self.last_command.sequence {
            return;
        }
        self.last_command = command;
        // The validation's definitions, so the page and the study report agree.
        let failed = autotune::objective::is_failed_solve(command.status);
        let fallback =
            CommandStatus::from_code(command.status) == Some(CommandStatus::BudgetFallback);
        if let Ok(mut stats) = self.handle.stats.lock()
            && command.sequence != u64::MAX
        {
            stats.failed_solves += usize::from(failed);
            stats.fallback_solves += usize::from(fallback);
        }
        if let Some((sequence, received)) = self.awaiting_command
            && command.sequence >= sequence
        {
            self.latencies_ms
                .push(received.elapsed().as_secs_f64() * 1e3);
            self.awaiting_command = None;
            self.update_latency_stats();
        }
    }

    /// Recomputes the latency and frame-rate figures of [`SessionStats`].
    fn update_latency_stats(&self) {
        let mut sorted = self.latencies_ms.clone();
        sorted.sort_by(f64::total_cmp);
        let quantile = |p: f64| {
            (!sorted.is_empty()).then(|| sorted[((sorted.len() - 1) as f64 * p).round() as usize])
        };
        let mut fps = self.fps.clone();
        fps.sort_by(f64::total_cmp);
        if let Ok(mut stats) = self.handle.stats.lock() {
            stats.latency_samples = sorted.len();
            stats.latency_median_ms = quantile(0.5);
            stats.latency_p99_ms = quantile(0.99);
            stats.latency_max_ms = sorted.last().copied();
            stats.page_fps_reports = fps.len();
            stats.page_fps_median = (!fps.is_empty()).then(|| fps[fps.len() / 2]);
        }
    }

    fn write_input(&mut self) {
        let now = Instant::now();
        if let Some(last) = self.last_input
            && now - last > INPUT_STALL
            && self.velocity != [0.0; 3]
        {
            // The page went quiet with a key or stick held: release it.
            self.velocity = [0.0; 3];
            self.pending_change = Some(([0.0; 3], now));
            self.last_write = None;
            if let Ok(mut stats) = self.handle.stats.lock() {
                stats.input_stalls += 1;
            }
            self.notice(
                "warning",
                "no input from the page for 250 ms: reference set to zero".into(),
            );
        }
        if self.last_write.is_some_and(|t| now - t < BOARD_HEARTBEAT) {
            return;
        }
        self.input_sequence += 1;
        self.input.update_with_copy(LiveInput {
            sequence: self.input_sequence,
            velocity: self.velocity,
            written_ns: monotonic_ns(),
            stop: u32::from(self.stop_movement.is_some()),
            stop_movement_id: self.stop_movement.unwrap_or(0),
        });
        self.last_write = Some(now);
        if let Ok(mut stats) = self.handle.stats.lock() {
            stats.uptime_s = self.started.elapsed().as_secs_f64();
        }
    }

    /// Sends the robot's pose (and the state's details when there is one).
    fn publish_pose(&self, state: Option<&PlantState>) {
        let robot = &self.options.robot.model;
        let q = state.map_or(self.q, |s| s.q);
        let kinematics = SphereKinematics::new(robot, &q);
        let spheres: Vec<SphereView> = robot
            .spheres
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let c = kinematics.centres[i];
                let centre = [c.x, c.y, c.z];
                SphereView {
                    centre,
                    radius: s.radius,
                    clearance: self.options.room.exact_signed_distance(centre) - s.radius,
                }
            })
            .collect();
        let min_clearance = spheres
            .iter()
            .map(|s| s.clearance)
            .fold(f64::INFINITY, f64::min);
        let (pose, jacobian) = ee_pose_jacobian(robot, &q);
        let q_dot = state.map_or([0.0; 3], |s| s.q_dot);
        let v = jacobian * nalgebra::Vector3::from(q_dot);
        let command = &self.last_command;
        let telemetry = Telemetry {
            movement_id: state.map_or(0, |s| s.movement_id),
            time_s: state.map_or(0.0, |s| s.time_s),
            q,
            q_dot,
            ee: [pose[0], pose[1], pose[2]],
            reference: state.map_or([0.0; 3], |s| s.reference_velocity),
            ee_velocity: [v[0], v[1], v[2]],
            spheres,
            min_clearance,
            status: status_name(command.status),
            solve_ms: command.solve_time_ns as f64 * 1e-6,
            sqp_iterations: command.sqp_iterations,
            moving: state.is_some(),
        };
        if let Ok(json) = serde_json::to_string(&Event::State(&telemetry)) {
            if let Ok(mut snapshot) = self.handle.snapshot.lock() {
                snapshot.0.clone_from(&json);
            }
            let _ = self.handle.events.send(json);
        }
    }

    fn publish_status(&self) {
        let study = self.options.study.as_ref();
        let (mode, controller, trial) = match &self.mode {
            Mode::Idle => ("idle", String::new(), None),
            Mode::Drive { controller, .. } => (
                "drive",
                match controller {
                    DriveController::Base => "base".to_owned(),
                    DriveController::Tuned => "tuned".to_owned(),
                    DriveController::Custom(_) => "custom".to_owned(),
                    DriveController::Front(k) => self
                        .options
                        .front
                        .get(*k)
                        .map_or("front".to_owned(), |c| format!("front point {}", c.point)),
                },
                None,
            ),
            Mode::Trial(t) => (
                "trial",
                t.slot.label.to_string(),
                Some((t.slot.clone(), true)),
            ),
        };
        let trial = trial.or_else(|| self.next_slot().map(|s| (s, false)));
        let (trials_done, trials_total) = match (study, &self.participant) {
            (Some(study), Some(p)) => (
                self.done_trials(study, p).len(),
                participant_schedule(&study.plan, p).len(),
            ),
            _ => (0, 0),
        };
        let view = StatusView {
            mode,
            controller,
            participant: self.participant.clone(),
            trials_done,
            trials_total,
            trial: trial.and_then(|(slot, running)| {
                let goal = study?.plan.goals.get(slot.goal)?;
                Some(TrialView {
                    index: slot.index,
                    goal: goal.name.clone(),
                    target: goal.target,
                    radius: goal.radius,
                    label: slot.label.to_string(),
                    running,
                })
            }),
            study: study.is_some(),
            last_result: self.last_result.clone(),
            problems: self
                .recorder
                .as_ref()
                .map(Recorder::problems)
                .unwrap_or_default()
                .into_iter()
                .chain(self.restarts.iter().cloned())
                .collect(),
        };
        if let Ok(json) = serde_json::to_string(&Event::Status(&view)) {
            if let Ok(mut snapshot) = self.handle.snapshot.lock() {
                snapshot.1.clone_from(&json);
            }
            let _ = self.handle.events.send(json);
        }
    }
}

impl Session {
    /// The indices of `participant`'s trials: recorded, or done and not
    /// saved yet.
    fn done_trials(&self, study: &StudySetup, participant: &str) -> Vec<usize> {
        let mut done: Vec<usize> = read_trials(&study.folder)
            .map(|trials| {
                trials
                    .into_iter()
                    .filter(|(_, r)| r.participant == participant)
                    .map(|(_, r)| r.index)
                    .collect()
            })
            .unwrap_or_default();
        if let Some(recorder) = &self.recorder {
            done.extend(recorder.unsaved_indices(participant));
        }
        done
    }
}

fn open_reader(
    node: &shm_bridge::iceoryx2::prelude::Node<shm_bridge::services::Ipc>,
    names: &ServiceNames,
) -> Option<CommandReader> {
    let board = open_command_board(node, names, false).ok()?;
    let reader = board.reader_builder().create().ok()?;
    let entry = reader.entry::<JointCommand>(&COMMAND_KEY).ok()?;
    Some(CommandReader {
        entry,
        _reader: reader,
        _board: board,
    })
}
