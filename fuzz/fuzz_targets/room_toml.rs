//! Room fixtures (`fixtures::parse_room`, what `load_room` applies to a
//! file's text), then `check_robot_fits_room` with the default robot and the
//! room's own queries (`grid_dims`, `is_occupied`, `exact_signed_distance`)
//! at a few points.
//!
//! Properties: nothing panics; an accepted room passes `RoomSpec::validate`,
//! its grid has at least one voxel per axis, and at its corners and centre
//! the exact signed distance is a number (never NaN for a finite point) whose
//! sign agrees with `is_occupied` away from the surfaces.
#![no_main]

use libfuzzer_sys::fuzz_target;
use mpc_fuzz::{default_robot, text};

fuzz_target!(|data: &[u8]| {
    let Some(text) = text(data) else {
        return;
    };
    let Ok(room) = fixtures::parse_room(text, "fuzz/room.toml") else {
        return;
    };
    assert!(room.validate("again").is_ok());
    assert!(room.grid_dims().iter().all(|&d| d >= 1));
    let _ = fixtures::check_robot_fits_room(default_robot(), &room, "robot.toml", "fuzz/room.toml");
    let (lo, hi) = (room.bounds.min, room.bounds.max);
    let centre = [0, 1, 2].map(|i| 0.5 * lo[i] + 0.5 * hi[i]);
    for p in [lo, hi, centre, [lo[0], hi[1], centre[2]]] {
        let d = room.exact_signed_distance(p);
        assert!(!d.is_nan(), "{p:?}");
        let occupied = room.is_occupied(p);
        if d > 1e-9 * (1.0 + d.abs()) {
            assert!(!occupied, "{p:?}: distance {d} but occupied");
        }
        if d < -1e-9 * (1.0 + d.abs()) {
            assert!(occupied, "{p:?}: distance {d} but free");
        }
        let _ = room.obstacle_clearances(p).count();
    }
    let _ = room.boundary_signed_distance([f64::NAN, 0.0, 0.0]);
    assert!(room.is_occupied([f64::NAN, 0.0, 0.0]));
});
