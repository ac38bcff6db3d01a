//! Who owns a run prefix and how the node programs end: one plant and one
//! controller per prefix (a second one is refused, naming the prefix's
//! node and its owner), SIGTERM ends a plant promptly and cleanly in the
//! middle of a movement, while it waits for the live board and while it
//! starts (as does the controller), an idle
//! controller sleeps instead of spinning, and the controller refuses
//! corrupt states (a non-finite time, a sequence that goes backwards).
//! Real `plant-node` and `controller-node` processes over iceoryx2 shared
//! memory.

use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use shm_bridge::driver::{Driver, DriverOptions};
use shm_bridge::messages::{FLAG_MOVEMENT_START, JointCommand, PlantState};
use shm_bridge::services::{
    COMMAND_KEY, Liveness, create_node, node_liveness, open_command_board, open_state_service,
    wait_for_node,
};
use shm_bridge::{MovementSpec, Segment, ServiceNames};

const PLANT: &str = env!("CARGO_BIN_EXE_plant-node");
const CONTROLLER: &str = env!("CARGO_BIN_EXE_controller-node");

fn driver_options(controller_idle: &str, plant_args: &[&str]) -> DriverOptions {
    let mut options = DriverOptions::new(PathBuf::from(PLANT), PathBuf::from(CONTROLLER));
    options.controller_args = ["--controller", "resolved-rate", "--idle", controller_idle]
        .map(str::to_owned)
        .to_vec();
    options.plant_args = plant_args.iter().map(|s| s.to_string()).collect();
    options
}

fn movement(id: u32, seconds: f64) -> MovementSpec {
    MovementSpec {
        id,
        initial_q: [3.0, 0.3, -0.6],
        segments: vec![Segment {
            duration_s: seconds,
            velocity: [0.02, 0.01, 0.0],
        }],
    }
}

/// A node process on `prefix` with its stderr captured.
fn spawn(binary: &str, prefix: &str, args: &[&str]) -> Child {
    Command::new(binary)
        .args(["--prefix", prefix])
        .args(args)
        .arg("--parent-pid")
        .arg(std::process::id().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for a process to exit (at most `limit`, else kills it and fails).
fn exited(mut child: Child, limit: Duration, what: &str) -> Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("{what}: still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

fn terminate(pid: u32) {
    // SAFETY: kill(2) on a process this test started.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGTERM) }, 0);
}

#[test]
fn a_second_plant_on_a_prefix_is_refused_naming_the_prefix_and_the_owner() {
    let mut driver = Driver::spawn(driver_options("spin-sleep", &[])).unwrap();
    let names = driver.names().clone();
    let owner = driver.plant_pid().unwrap();
    let before = driver.run_movement(&movement(1, 1.0)).unwrap();
    let second = exited(
        spawn(PLANT, names.prefix(), &[]),
        Duration::from_secs(30),
        "second plant",
    );
    assert!(!second.status.success());
    let stderr = String::from_utf8_lossy(&second.stderr);
    for word in [
        "another plant-node already runs",
        &names.plant_node(),
        &format!("process {owner}"),
        &format!("kill {owner}"),
        "--prefix",
    ] {
        assert!(stderr.contains(word), "no {word:?} in: {stderr}");
    }
    // The owner goes on as before: the same trajectory.
    let after = driver.run_movement(&movement(1, 1.0)).unwrap();
    assert_eq!(before.samples.len(), after.samples.len());
    for (a, b) in before.samples.iter().zip(&after.samples) {
        assert_eq!(a.q, b.q);
        assert_eq!(a.command, b.command);
    }
    // Likewise a second controller.
    let owner = driver.controller_pid().unwrap();
    let second = exited(
        spawn(
            CONTROLLER,
            names.prefix(),
            &["--controller", "resolved-rate"],
        ),
        Duration::from_secs(30),
        "second controller",
    );
    assert!(!second.status.success());
    let stderr = String::from_utf8_lossy(&second.stderr);
    for word in [
        "another controller-node already runs",
        &names.controller_node(),
        &format!("process {owner}"),
    ] {
        assert!(stderr.contains(word), "no {word:?} in: {stderr}");
    }
    driver.run_movement(&movement(2, 0.5)).unwrap();
}

#[test]
fn of_two_plants_started_together_exactly_one_keeps_the_prefix() {
    let names = ServiceNames::unique();
    let first = spawn(PLANT, names.prefix(), &[]);
    let second = spawn(PLANT, names.prefix(), &[]);
    assert!(wait_for_node(&names.plant_node(), Duration::from_secs(20)));
    // The refused one exits on its own; the other stays.
    let mut children = vec![first, second];
    let start = Instant::now();
    let refused = loop {
        if let Some(i) = children
            .iter_mut()
            .position(|c| c.try_wait().unwrap().is_some())
        {
            break children.remove(i);
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "both plants still run"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let output = refused.wait_with_output().unwrap();
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("another plant-node already runs"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let survivor = children.remove(0);
    std::thread::sleep(Duration::from_millis(300));
    let mut survivor = survivor;
    assert!(survivor.try_wait().unwrap().is_none(), "no plant kept it");
    assert_eq!(node_liveness(&names.plant_node()), Liveness::Alive);
    terminate(survivor.id());
    let output = exited(survivor, Duration::from_secs(20), "surviving plant");
    assert!(output.status.success());
}

#[test]
fn sigterm_ends_a_plant_in_the_middle_of_a_movement_cleanly() {
    let names = ServiceNames::unique();
    let controller = spawn(
        CONTROLLER,
        names.prefix(),
        &["--controller", "resolved-rate", "--idle", "spin-sleep"],
    );
    let plant = spawn(PLANT, names.prefix(), &["--mode", "real-time"]);
    assert!(wait_for_node(&names.plant_node(), Duration::from_secs(20)));
    assert!(wait_for_node(
        &names.controller_node(),
        Duration::from_secs(20)
    ));
    // A 600 s movement in real time, from a driver on its own thread.
    let player = {
        let names = names.clone();
        std::thread::spawn(move || {
            let mut driver = Driver::connect(names).unwrap();
            driver.run_movement(&movement(9, 600.0))
        })
    };
    std::thread::sleep(Duration::from_secs(1));
    terminate(plant.id());
    // Long before the movement's end.
    let output = exited(plant, Duration::from_secs(30), "plant after SIGTERM");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // Its node is gone, not left dead.
    assert_eq!(node_liveness(&names.plant_node()), Liveness::Missing);
    let reply = player.join().unwrap();
    let text = format!("{reply:?}");
    assert!(text.contains("terminate"), "{text}");
    // The controller saw the movement end: with a new plant, it takes
    // configurations again (not "a movement is in progress").
    let plant = spawn(PLANT, names.prefix(), &[]);
    assert!(wait_for_node(&names.plant_node(), Duration::from_secs(20)));
    let mut driver = Driver::connect(names.clone()).unwrap();
    driver
        .configure(&shm_bridge::ControllerConfig::paper_tuned())
        .unwrap();
    drop(driver);
    terminate(plant.id());
    let output = exited(plant, Duration::from_secs(20), "new plant");
    assert!(
        output.status.success(),
        "{:?}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    terminate(controller.id());
    assert!(
        exited(controller, Duration::from_secs(20), "controller")
            .status
            .success()
    );
    assert_eq!(node_liveness(&names.controller_node()), Liveness::Missing);
}

#[test]
fn sigterm_ends_a_plant_waiting_for_the_live_board_cleanly() {
    let names = ServiceNames::unique();
    let plant = spawn(PLANT, names.prefix(), &["--live-input"]);
    assert!(wait_for_node(&names.plant_node(), Duration::from_secs(20)));
    std::thread::sleep(Duration::from_millis(300));
    terminate(plant.id());
    // The board's wait is 10 s: the plant must not sit it out, nor die in it.
    let output = exited(plant, Duration::from_secs(8), "plant waiting for the board");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(node_liveness(&names.plant_node()), Liveness::Missing);
}

/// Whether `pid` holds SIGTERM blocked (`SigBlk` in `/proc/<pid>/status`):
/// the node program's first act, so from then on a SIGTERM cannot meet the
/// default action.
fn holds_sigterm(pid: u32) -> bool {
    let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return false;
    };
    status
        .lines()
        .find_map(|line| line.strip_prefix("SigBlk:"))
        .and_then(|mask| u64::from_str_radix(mask.trim(), 16).ok())
        .is_some_and(|mask| mask & (1 << (libc::SIGTERM - 1)) != 0)
}

#[test]
fn sigterm_during_start_up_ends_a_node_cleanly_instead_of_killing_it() {
    use std::os::unix::process::ExitStatusExt;
    // From the moment `main` runs to the first look for a signal, a node
    // was killed by a SIGTERM with its registry entry half-written. Each
    // delay lands at another point of the start-up, including before the
    // node exists at all.
    for (binary, name) in [(PLANT, "plant-node"), (CONTROLLER, "controller-node")] {
        for delay_ms in [0, 1, 3, 10, 30, 100] {
            let names = ServiceNames::unique();
            let child = spawn(binary, names.prefix(), &[]);
            let start = Instant::now();
            while !holds_sigterm(child.id()) {
                assert!(
                    start.elapsed() < Duration::from_secs(10),
                    "{name} never held SIGTERM while it started"
                );
                std::thread::sleep(Duration::from_micros(200));
            }
            std::thread::sleep(Duration::from_millis(delay_ms));
            terminate(child.id());
            let output = exited(child, Duration::from_secs(10), name);
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert_eq!(
                output.status.signal(),
                None,
                "{name} was killed by a SIGTERM {delay_ms} ms into its start-up: {stderr}"
            );
            assert!(
                output.status.success(),
                "{name}, SIGTERM {delay_ms} ms into its start-up: {:?} {stderr}",
                output.status
            );
            let node = if name == "plant-node" {
                names.plant_node()
            } else {
                names.controller_node()
            };
            assert_eq!(
                node_liveness(&node),
                Liveness::Missing,
                "{name}, SIGTERM {delay_ms} ms into its start-up, left its node behind"
            );
        }
    }
}

/// The scheduler state of a process (`R` running, `S` sleeping, ...), from
/// `/proc/<pid>/stat`.
fn process_state(pid: u32) -> char {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // The command name is in parentheses and may hold spaces.
    let after = &stat[stat.rfind(')').unwrap() + 2..];
    after.chars().next().unwrap()
}

#[test]
fn an_idle_node_pair_sleeps_instead_of_spinning() {
    // `yield` keeps a waiting controller runnable at every poll: without
    // the long-idle sleep the node is always `R`.
    let mut driver = Driver::spawn(driver_options("yield", &["--wait", "yield"])).unwrap();
    driver.run_movement(&movement(3, 0.5)).unwrap();
    let controller = driver.controller_pid().unwrap();
    let plant = driver.plant_pid().unwrap();
    // Past the long-idle threshold.
    std::thread::sleep(shm_bridge::nodes::LONG_IDLE * 3);
    let mut sleeping = [0usize; 2];
    let polls = 50;
    for _ in 0..polls {
        for (count, pid) in sleeping.iter_mut().zip([controller, plant]) {
            if process_state(pid) == 'S' {
                *count += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(7));
    }
    assert!(
        sleeping.iter().all(|&n| n * 10 >= polls * 9),
        "sleeping at {sleeping:?} of {polls} polls (controller, plant)"
    );
    // And it still answers at once when work comes.
    driver.run_movement(&movement(4, 0.5)).unwrap();
}

/// Publishes `state` to a real controller-node and returns its answer.
fn answer(
    publisher: &shm_bridge::iceoryx2::port::publisher::Publisher<
        shm_bridge::services::Ipc,
        PlantState,
        (),
    >,
    entry: &shm_bridge::iceoryx2::port::reader::EntryHandle<
        shm_bridge::services::Ipc,
        u32,
        JointCommand,
    >,
    state: PlantState,
    previous: u64,
) -> JointCommand {
    publisher.send_copy(state).unwrap();
    let start = Instant::now();
    loop {
        let command: JointCommand = *entry.get();
        if command.sequence == state.sequence && command.sequence != previous {
            return command;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no answer to {state:?}"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
}

#[test]
fn the_controller_refuses_a_non_finite_time_and_a_sequence_that_goes_back() {
    use shm_bridge::iceoryx2::port::update_connections::UpdateConnections;
    use shm_bridge::iceoryx2::service::port_factory::PortFactory;
    let names = ServiceNames::unique();
    let controller = spawn(
        CONTROLLER,
        names.prefix(),
        &["--controller", "resolved-rate", "--idle", "spin-sleep"],
    );
    assert!(wait_for_node(
        &names.controller_node(),
        Duration::from_secs(20)
    ));
    let node = create_node(&format!("{}/test-plant", names.prefix()), false).unwrap();
    let states = open_state_service(&node, &names).unwrap();
    let publisher = states.publisher_builder().create().unwrap();
    let start = Instant::now();
    while states.dynamic_config().number_of_subscribers() == 0 {
        assert!(start.elapsed() < Duration::from_secs(20));
        std::thread::sleep(Duration::from_millis(5));
    }
    publisher.update_connections().unwrap();
    let board = open_command_board(&node, &names, false).unwrap();
    let reader = board.reader_builder().create().unwrap();
    let entry = reader.entry::<JointCommand>(&COMMAND_KEY).unwrap();
    let state = |sequence: u64, time_s: f64, flags: u32| PlantState {
        sequence,
        time_s,
        q: [3.0, 0.3, -0.6],
        q_dot: [0.0; 3],
        reference_velocity: [0.05, 0.0, 0.0],
        movement_id: 7,
        flags,
    };
    let first = answer(&publisher, &entry, state(10, 0.0, FLAG_MOVEMENT_START), 0);
    assert_eq!(first.status, 0, "{first:?}");
    let good = answer(&publisher, &entry, state(11, 0.05, 0), first.sequence);
    assert_eq!(good.status, 0);
    // A non-finite time.
    let nan_time = answer(&publisher, &entry, state(12, f64::NAN, 0), good.sequence);
    assert_eq!(nan_time.status, 3, "{nan_time:?}");
    // Backwards: 5 after 11.
    let back = answer(&publisher, &entry, state(5, 0.1, 0), nan_time.sequence);
    assert_eq!(back.status, 3, "{back:?}");
    // The movement goes on from where it was.
    let next = answer(&publisher, &entry, state(13, 0.15, 0), back.sequence);
    assert_eq!(next.status, 0, "{next:?}");
    // A new movement may start over at any sequence.
    let restart = answer(&publisher, &entry, state(2, 0.0, FLAG_MOVEMENT_START), 13);
    assert_eq!(restart.status, 0, "{restart:?}");
    drop(entry);
    drop(reader);
    drop(board);
    drop(publisher);
    drop(states);
    drop(node);
    terminate(controller.id());
    assert!(
        exited(controller, Duration::from_secs(20), "controller")
            .status
            .success()
    );
}

#[test]
fn a_state_service_created_with_other_qos_is_refused_by_the_controller() {
    use shm_bridge::iceoryx2::prelude::*;
    let names = ServiceNames::unique();
    // A plant that creates P/plant/state with iceoryx2's defaults (a
    // two-sample buffer), which iceoryx2 lets the controller open.
    let node = create_node(&format!("{}/foreign-plant", names.prefix()), false).unwrap();
    let name = ServiceName::new(&names.plant_state()).unwrap();
    let _service = node
        .service_builder(&name)
        .publish_subscribe::<PlantState>()
        .create()
        .unwrap();
    let output = exited(
        spawn(
            CONTROLLER,
            names.prefix(),
            &["--controller", "resolved-rate"],
        ),
        Duration::from_secs(30),
        "controller on a foreign state service",
    );
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    for word in [
        names.plant_state().as_str(),
        "subscriber_max_buffer_size = 2",
        "not 1",
        "PROTOCOL.md",
    ] {
        assert!(stderr.contains(word), "no {word:?} in: {stderr}");
    }
}
