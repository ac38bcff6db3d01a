//! `plant-node --live-input` over real shared memory: the reference comes
//! from the live input board, a stale or invalid input is zero, and a stop
//! request ends the movement early.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use shm_bridge::driver::{Driver, DriverOptions};
use shm_bridge::messages::{LiveInput, monotonic_ns};
use shm_bridge::services::{LIVE_INPUT_KEY, create_live_input_board, create_node};
use shm_bridge::{MovementSpec, PacingMode, Segment, ServiceNames};

fn movement(id: u32, duration_s: f64) -> MovementSpec {
    MovementSpec {
        id,
        initial_q: [3.0, 0.3, -0.6],
        segments: vec![Segment {
            duration_s,
            // Ignored by a live plant: the board's input replaces it.
            velocity: [-0.1, 0.0, 0.0],
        }],
    }
}

/// A writer that keeps the board fresh with `velocity` (and a stop request
/// for `stop`) every 5 ms until `done`.
fn keep_writing(
    names: &ServiceNames,
    velocity: [f64; 3],
    stop: Option<u32>,
    done: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    let names = names.clone();
    std::thread::spawn(move || {
        let node = create_node(&format!("{}/writer", names.prefix()), false).unwrap();
        let board =
            shm_bridge::services::open_live_input_board(&node, &names, Duration::from_secs(5))
                .unwrap();
        let writer = board.writer_builder().create().unwrap();
        let entry = writer.entry::<LiveInput>(&LIVE_INPUT_KEY).unwrap();
        let mut sequence = 0;
        while !done.load(Ordering::Relaxed) {
            sequence += 1;
            entry.update_with_copy(LiveInput {
                sequence,
                velocity,
                written_ns: monotonic_ns(),
                stop: u32::from(stop.is_some()),
                stop_movement_id: stop.unwrap_or(0),
            });
            std::thread::sleep(Duration::from_millis(5));
        }
    })
}

fn live_driver(names: &ServiceNames, real_time: bool) -> Driver {
    let mut options = DriverOptions::new(
        PathBuf::from(env!("CARGO_BIN_EXE_plant-node")),
        PathBuf::from(env!("CARGO_BIN_EXE_controller-node")),
    );
    options.names = names.clone();
    options.controller_args = ["--controller", "resolved-rate", "--idle", "spin-sleep"]
        .map(String::from)
        .to_vec();
    options.plant_args = vec!["--live-input".into(), "--wait".into(), "spin-sleep".into()];
    if real_time {
        options
            .plant_args
            .extend(["--mode".into(), "real-time".into()]);
    }
    Driver::spawn(options).unwrap()
}

#[test]
fn the_live_board_drives_the_reference_and_a_stale_one_stops_the_robot() {
    let names = ServiceNames::unique();
    let owner = create_node(&names.driver_node(), false).unwrap();
    let _board = create_live_input_board(&owner, &names).unwrap();
    let mut driver = live_driver(&names, false);

    // Nothing written yet: stale, so zero reference and no motion.
    let log = driver.run_movement(&movement(1, 1.0)).unwrap();
    assert_eq!(log.samples.len(), 20);
    assert!(log.samples.iter().all(|s| s.reference_velocity == [0.0; 3]));
    let moved = |log: &shm_bridge::MovementLog| {
        let first = log.samples.first().unwrap().ee_pose;
        let last = log.samples.last().unwrap().ee_pose;
        [last[0] - first[0], last[1] - first[1]]
    };
    assert!(moved(&log)[0].abs() < 1e-9, "{:?}", moved(&log));

    // A fresh +x request is played, and the isocentre moves along +x.
    let done = Arc::new(AtomicBool::new(false));
    let writer = keep_writing(&names, [0.1, 0.0, 0.0], None, done.clone());
    std::thread::sleep(Duration::from_millis(50));
    let log = driver.run_movement(&movement(2, 2.0)).unwrap();
    done.store(true, Ordering::Relaxed);
    writer.join().unwrap();
    assert_eq!(log.samples.len(), 40);
    assert!(
        log.samples
            .iter()
            .all(|s| s.reference_velocity == [0.1, 0.0, 0.0])
    );
    let [dx, dy] = moved(&log);
    assert!(dx > 0.1 && dy.abs() < 0.02, "moved {dx} {dy}");

    // Once the writer has stopped, its last input goes stale: zero again.
    std::thread::sleep(Duration::from_millis(300));
    let log = driver.run_movement(&movement(3, 1.0)).unwrap();
    assert!(log.samples.iter().all(|s| s.reference_velocity == [0.0; 3]));
}

#[test]
fn an_out_of_range_input_is_refused_and_a_stop_request_ends_the_movement() {
    let names = ServiceNames::unique();
    let owner = create_node(&names.driver_node(), false).unwrap();
    let _board = create_live_input_board(&owner, &names).unwrap();
    let mut driver = live_driver(&names, true);
    assert_eq!(driver.plant_mode(), PacingMode::RealTime);

    // 0.5 m/s is beyond the joystick's 0.2 m/s: zero, not clamped.
    let done = Arc::new(AtomicBool::new(false));
    let writer = keep_writing(&names, [0.5, 0.0, 0.0], None, done.clone());
    std::thread::sleep(Duration::from_millis(50));
    let log = driver.run_movement(&movement(4, 0.5)).unwrap();
    done.store(true, Ordering::Relaxed);
    writer.join().unwrap();
    assert!(log.samples.iter().all(|s| s.reference_velocity == [0.0; 3]));

    // A 60 s movement ends at once when its stop is requested.
    let done = Arc::new(AtomicBool::new(false));
    let writer = keep_writing(&names, [0.0, 0.1, 0.0], Some(5), done.clone());
    std::thread::sleep(Duration::from_millis(50));
    let log = driver.run_movement(&movement(5, 60.0)).unwrap();
    done.store(true, Ordering::Relaxed);
    writer.join().unwrap();
    assert!(log.samples.len() <= 2, "{} samples", log.samples.len());
    assert_eq!(log.outcome, shm_bridge::MovementOutcome::Completed);
}
