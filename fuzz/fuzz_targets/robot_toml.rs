//! Robot fixtures (`fixtures::parse_robot`, what `load_robot` applies to a
//! file's text), then `check_robot_fits_room` against the default room and,
//! for a robot that fits, `Plant::new` (what `plant-node` builds from it).
//!
//! Properties: nothing panics; an accepted robot passes its own model's
//! `RobotModel::validate`, has finite joystick limits, and is accepted by the
//! plant; parsing is deterministic (the same text gives the same result).
#![no_main]

use libfuzzer_sys::fuzz_target;
use mpc_fuzz::{default_room, text};
use shm_bridge::plant::{Actuator, Plant};

fuzz_target!(|data: &[u8]| {
    let Some(text) = text(data) else {
        return;
    };
    let Ok(robot) = fixtures::parse_robot(text, "fuzz/robot.toml") else {
        return;
    };
    assert!(robot.model.validate().is_ok());
    assert!(robot.joystick.linear_speed_max.is_finite());
    assert!(robot.joystick.angular_speed_max.is_finite());
    assert_eq!(
        fixtures::parse_robot(text, "again").ok().as_ref(),
        Some(&robot)
    );
    let room = default_room();
    if fixtures::check_robot_fits_room(&robot, room, "fuzz/robot.toml", "room.toml").is_ok() {
        let plant = Plant::new(robot.model.clone(), room.clone(), Actuator::Ideal);
        assert!(plant.is_ok(), "{:?}", plant.err());
    }
});
