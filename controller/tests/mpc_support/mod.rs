//! Shared fixtures of the MPC tests: a robot model literal and a synthetic
//! room ESDF built in memory.
#![allow(dead_code)] // each test file uses a different subset

use controller::esdf::{EsdfHeader, EsdfView, HEADER_LEN, checksum};
use controller::mpc::{Clock, MpcInput, MpcParams, MpcProblem, MpcWorkspace};
use controller::{CollisionSphere, JointLimits, Link, RobotModel};

/// Capacity used by the tests: the tuner's largest horizon.
pub const N: usize = 40;

/// A clock that advances a fixed amount per reading, so that a time
/// budget binds at a reproducible point of a solve.
pub struct Ticking {
    /// The last reading (ns).
    pub now: u64,
    /// The advance per reading (ns).
    pub tick: u64,
}

impl Ticking {
    /// From zero, one microsecond per reading.
    pub fn per_microsecond() -> Self {
        Ticking {
            now: 0,
            tick: 1_000,
        }
    }
}

impl Clock for Ticking {
    fn now_ns(&mut self) -> u64 {
        self.now += self.tick;
        self.now
    }
}

/// The kinematics tests' C-arm-like robot with six spheres.
pub fn robot() -> RobotModel {
    let mut spheres = heapless::Vec::new();
    for (link, offset) in [
        (Link::Carriage, [0.1, -0.2, 2.3]),
        (Link::Arm, [0.5, 0.1, 2.3]),
        (Link::Arm, [1.0, 0.0, 1.8]),
        (Link::CArm, [0.2, 0.3, 1.0]),
        (Link::CArm, [0.7, 0.4, 0.6]),
        (Link::CArm, [1.2, 0.0, 0.4]),
    ] {
        spheres
            .push(CollisionSphere {
                link,
                offset,
                radius: 0.4,
            })
            .unwrap();
    }
    RobotModel {
        rail_origin: [1.0, 4.5],
        rail_angle: 0.3,
        arm_length: 1.0,
        c_arm_reach: 1.2,
        spheres,
        limits: JointLimits {
            position_min: [0.0, -3.0, -3.0],
            position_max: [6.0, 3.0, 3.0],
            velocity_max: [0.3, 0.5, 0.5],
            acceleration_max: [0.5, 1.0, 1.0],
            jerk_max: [5.0, 10.0, 10.0],
        },
        ee_velocity_max: [0.3, 0.3, 0.5],
        sample_time: 0.05,
    }
}

/// x of the room's wall; the free side is x < WALL_X.
pub const WALL_X: f64 = 7.0;
/// y of the second wall; the free side is y < WALL_Y.
pub const WALL_Y: f64 = 9.5;

/// Exact signed distance of the room: two walls meeting in a corner.
pub fn room_distance(x: f64, y: f64) -> f64 {
    let dx = WALL_X - x;
    let dy = WALL_Y - y;
    if dx < 0.0 && dy < 0.0 {
        -(dx * dx + dy * dy).sqrt()
    } else {
        dx.min(dy)
    }
}

/// A table of the room, 0.2 m voxels, covering every reachable sphere.
pub fn room_table() -> Vec<u8> {
    let header = EsdfHeader {
        dims: [61, 71, 13],
        origin: [-3.0, -3.0, 0.0],
        voxel_size: 0.2,
    };
    let [nx, ny, nz] = header.dims.map(|d| d as usize);
    let mut out = vec![0u8; header.file_len().unwrap()];
    out[..HEADER_LEN].copy_from_slice(&header.encode());
    for iz in 0..nz {
        for iy in 0..ny {
            for ix in 0..nx {
                let x = header.origin[0] + 0.2 * ix as f64;
                let y = header.origin[1] + 0.2 * iy as f64;
                let at = HEADER_LEN + 4 * (ix + nx * (iy + ny * iz));
                out[at..at + 4].copy_from_slice(&(room_distance(x, y) as f32).to_le_bytes());
            }
        }
    }
    let n = out.len();
    let crc = checksum(&out[..n - 4]);
    out[n - 4..].copy_from_slice(&crc.to_le_bytes());
    out
}

/// A problem on the room with the given parameters.
pub fn problem<'a>(robot: &'a RobotModel, table: &'a [u8], params: MpcParams) -> MpcProblem<'a> {
    MpcProblem {
        robot,
        esdf: EsdfView::from_bytes(table).unwrap(),
        layers: None,
        params,
    }
}

/// A fresh workspace on the heap, built in place (as a value it would not
/// fit on a test thread's stack).
pub fn workspace() -> Box<MpcWorkspace<N>> {
    let mut slot = Box::<MpcWorkspace<N>>::new_uninit();
    MpcWorkspace::init_in_place(&mut slot);
    // SAFETY: `init_in_place` initialized every byte.
    unsafe { slot.assume_init() }
}

/// One step of the integrator plant under command `u`: `q += Ts·u`, and the
/// command history moves on (the closed loop of the tests).
pub fn apply_command(input: &mut MpcInput, robot: &RobotModel, u: [f64; 3]) {
    input.command_before_previous = input.previous_command;
    input.previous_command = u;
    for i in 0..3 {
        input.q[i] += robot.sample_time * u[i];
    }
}

/// An input at rest at `q` with reference `reference`.
pub fn at_rest(q: [f64; 3], reference: [f64; 3]) -> MpcInput {
    MpcInput {
        q,
        reference_velocity: reference,
        previous_command: [0.0; 3],
        command_before_previous: [0.0; 3],
    }
}

/// Cholesky factorization succeeds exactly for symmetric positive definite
/// matrices (row-major `n × n`).
pub fn is_positive_definite(h: &[f64], n: usize) -> bool {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            if h[i * n + j] != h[j * n + i] {
                return false;
            }
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return false;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    true
}

/// Smallest distance from any sphere centre to the room's walls, per the
/// table, minus that sphere's radius: the clearance of the robot.
pub fn clearance(robot: &RobotModel, esdf: &EsdfView, q: &[f64; 3]) -> f64 {
    let frames = controller::kinematics::LinkFrames::new(robot, q);
    robot
        .spheres
        .iter()
        .map(|s| esdf.distance(&controller::kinematics::sphere_centre(&frames, s)) - s.radius)
        .fold(f64::INFINITY, f64::min)
}
