//! Movement sets: the simulated user inputs of the paper's section III-B.
//!
//! A movement is a collision-free start configuration and a concatenation
//! of `n` reference end-effector velocities, each held for `T/n`
//! ([`shm_bridge::movement::MovementSpec`], the type the plant plays).
//!
//! # How movements are generated ([`generate`])
//! All draws come from one ChaCha8 stream seeded by [`GeneratorSettings::seed`],
//! so a seed always gives the same set.
//! - **Start**: joint positions uniform within the limits, rejected until
//!   every sphere's exact centre distance to the room is at least its
//!   radius `r_cs` (the plant's analytic clearance ≥ 0), at most
//!   [`MAX_START_ATTEMPTS`] draws.
//! - **Magnitude**: `k/3·v_max` with `k` uniform in {1, 2, 3}, where
//!   `v_max` is the joystick's linear speed limit.
//! - **Direction**: the linear direction is uniform on the circle. The
//!   angular rate is uniform in `[−k/3·ω_max, k/3·ω_max]`, so rotation
//!   requests scale with the same level.
//! - **Towards obstacles**: a share of the movements
//!   ([`GeneratorSettings::towards_obstacle_share`]) aim their first segment
//!   at the nearest obstacle instead: the direction of steepest descent of
//!   the exact clearance at the isocentre (at the tabletop's height), turned
//!   by a uniform ±20° so they do not all hit it head on. These are the edge
//!   cases that exercise the trade-off between tracking and avoidance.
//!
//! # File format ([`save`], [`load`])
//! TOML, meant to be written by hand as well:
//! ```toml
//! version = 1
//! [[movement]]
//! id = 0
//! initial_q = [2.0, 0.3, -0.4]          # m, rad, rad
//! segments = [
//!   { duration_s = 10.0, velocity = [0.1, 0.0, 0.0] },   # ẋ, ẏ (m/s), θ̇ (rad/s)
//!   { duration_s = 10.0, velocity = [0.0, -0.2, 0.1] },
//! ]
//! ```
//! An optional `[generator]` table records how a generated set was made.
//!
//! # Joystick traces ([`import_joystick_csv`])
//! A CSV with header `t,vx,vy,omega` (s, m/s, m/s, rad/s), times strictly
//! increasing. Row `i` holds on `[t_i, t_{i+1})`; the last row holds for the
//! median sampling interval. Consecutive equal rows merge into one segment.

use std::f64::consts::PI;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use shm_bridge::movement::{MovementSpec, Segment};
use shm_bridge::plant::{Actuator, Plant};
use thiserror::Error;

use fixtures::{RobotSpec, RoomSpec};

/// Draws allowed for one collision-free start configuration.
pub const MAX_START_ATTEMPTS: usize = 100_000;

/// The movement file format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// How a movement set is generated. Defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorSettings {
    /// Number of movements `n_mov` (paper: 40).
    pub count: usize,
    /// Velocity vectors per movement `n` (paper: 2).
    pub segments_per_movement: usize,
    /// Total duration `T` of a movement (s, paper: 20).
    pub duration_s: f64,
    /// Share of movements whose first segment heads at the nearest obstacle.
    pub towards_obstacle_share: f64,
    /// Seed of the random stream.
    pub seed: u64,
}

impl Default for GeneratorSettings {
    fn default() -> Self {
        GeneratorSettings {
            count: 40,
            segments_per_movement: 2,
            duration_s: 20.0,
            towards_obstacle_share: 0.25,
            seed: 1,
        }
    }
}

/// Why a movement set cannot be generated, read or written.
#[derive(Debug, Error)]
pub enum MovementError {
    /// Reading or writing the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML of this format (unknown key, missing
    /// field, wrong type); the message names the key and line.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What the parser says.
        message: String,
    },
    /// The content is well-formed but wrong; names the movement and field.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file (or `generator` for generated sets).
        path: String,
        /// What is wrong, naming the movement and field.
        problem: String,
    },
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MovementFile {
    version: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    generator: Option<GeneratorSettings>,
    #[serde(default, rename = "movement")]
    movements: Vec<FileMovement>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileMovement {
    id: u32,
    initial_q: [f64; 3],
    segments: Vec<FileSegment>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSegment {
    duration_s: f64,
    velocity: [f64; 3],
}

/// Checks a set against the robot and room: unique ids, finite values,
/// positive durations, starts within the joint limits and collision-free.
pub fn validate_set(
    movements: &[MovementSpec],
    robot: &RobotSpec,
    room: &RoomSpec,
    path: &str,
) -> Result<(), MovementError> {
    let invalid = |problem: String| MovementError::Invalid {
        path: path.to_owned(),
        problem,
    };
    if movements.is_empty() {
        return Err(invalid("the set has no movements".into()));
    }
    let plant = Plant::new(robot.model.clone(), room.clone(), Actuator::Ideal).map_err(invalid)?;
    let mut ids = std::collections::BTreeSet::new();
    for m in movements {
        if !ids.insert(m.id) {
            return Err(invalid(format!("movement id {} appears twice", m.id)));
        }
        m.validate(&robot.model.limits, robot.model.sample_time)
            .map_err(invalid)?;
        let clearance = plant.clearance(&m.initial_q);
        if clearance.min_clearance.is_nan() || clearance.min_clearance < 0.0 {
            return Err(invalid(format!(
                "movement {}: initial_q {:?} puts sphere {} {:.3} m inside its radius of an obstacle",
                m.id, m.initial_q, clearance.closest_sphere, -clearance.min_clearance
            )));
        }
    }
    Ok(())
}

fn check_settings(settings: &GeneratorSettings) -> Result<(), MovementError> {
    let invalid = |problem: &str| MovementError::Invalid {
        path: "generator".into(),
        problem: problem.into(),
    };
    if settings.count == 0 {
        return Err(invalid("count must be at least 1"));
    }
    if settings.segments_per_movement == 0 {
        return Err(invalid("segments_per_movement must be at least 1"));
    }
    if !(settings.duration_s.is_finite() && settings.duration_s > 0.0) {
        return Err(invalid("duration_s must be positive and finite"));
    }
    if !(0.0..=1.0).contains(&settings.towards_obstacle_share) {
        return Err(invalid("towards_obstacle_share must be within [0, 1]"));
    }
    Ok(())
}

/// A collision-free start configuration drawn uniformly within the limits.
pub fn random_start(plant: &Plant, rng: &mut impl Rng) -> Result<[f64; 3], MovementError> {
    let limits = plant.robot().limits;
    for _ in 0..MAX_START_ATTEMPTS {
        let q: [f64; 3] = core::array::from_fn(|j| {
            rng.random_range(limits.position_min[j]..=limits.position_max[j])
        });
        if plant.clearance(&q).min_clearance >= 0.0 {
            return Ok(q);
        }
    }
    Err(MovementError::Invalid {
        path: "generator".into(),
        problem: format!(
            "no collision-free start configuration in {MAX_START_ATTEMPTS} draws: \
             does the robot fit the room?"
        ),
    })
}

/// Planar direction (unit vector) in which the exact clearance of a point at
/// the isocentre falls fastest, by central differences.
fn towards_nearest_obstacle(room: &RoomSpec, xy: [f64; 2], height: f64) -> [f64; 2] {
    let h = 1e-4;
    let d = |x: f64, y: f64| room.exact_signed_distance([x, y, height]);
    let gx = (d(xy[0] + h, xy[1]) - d(xy[0] - h, xy[1])) / (2.0 * h);
    let gy = (d(xy[0], xy[1] + h) - d(xy[0], xy[1] - h)) / (2.0 * h);
    let norm = gx.hypot(gy);
    if norm > 1e-9 {
        [-gx / norm, -gy / norm]
    } else {
        [1.0, 0.0]
    }
}

/// Generates a movement set as documented in the module docs.
pub fn generate(
    robot: &RobotSpec,
    room: &RoomSpec,
    settings: &GeneratorSettings,
) -> Result<Vec<MovementSpec>, MovementError> {
    check_settings(settings)?;
    let plant =
        Plant::new(robot.model.clone(), room.clone(), Actuator::Ideal).map_err(|problem| {
            MovementError::Invalid {
                path: "generator".into(),
                problem,
            }
        })?;
    let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
    let towards = (settings.towards_obstacle_share * settings.count as f64).round() as usize;
    // The obstacle-seeking movements are spread over the set, not bunched.
    let mut seeking: Vec<bool> = (0..settings.count).map(|i| i < towards).collect();
    for i in (1..seeking.len()).rev() {
        seeking.swap(i, rng.random_range(0..=i));
    }
    let v_max = robot.joystick.linear_speed_max;
    let w_max = robot.joystick.angular_speed_max;
    let segment_duration = settings.duration_s / settings.segments_per_movement as f64;
    // The isocentre's height: that of the collision sphere at the end-effector
    // would be arbitrary, so use the tabletop's, where the clinical obstacles are.
    let probe_height = 1.0;
    let mut out = Vec::with_capacity(settings.count);
    for (id, seek) in seeking.into_iter().enumerate() {
        let initial_q = random_start(&plant, &mut rng)?;
        let mut segments = Vec::with_capacity(settings.segments_per_movement);
        for s in 0..settings.segments_per_movement {
            let level = f64::from(rng.random_range(1..=3u8)) / 3.0;
            let direction = if seek && s == 0 {
                let pose = controller::kinematics::ee_pose(&robot.model, &initial_q);
                let [dx, dy] = towards_nearest_obstacle(room, [pose.x, pose.y], probe_height);
                let turn = rng.random_range(-20.0f64..=20.0).to_radians();
                [
                    dx * turn.cos() - dy * turn.sin(),
                    dx * turn.sin() + dy * turn.cos(),
                ]
            } else {
                let a = rng.random_range(0.0..2.0 * PI);
                [a.cos(), a.sin()]
            };
            let omega = rng.random_range(-1.0f64..=1.0) * level * w_max;
            segments.push(Segment {
                duration_s: segment_duration,
                velocity: [
                    level * v_max * direction[0],
                    level * v_max * direction[1],
                    omega,
                ],
            });
        }
        out.push(MovementSpec {
            id: id as u32,
            initial_q,
            segments,
        });
    }
    Ok(out)
}

/// Parses a movement file's text; `path` names it in errors.
pub fn parse(
    text: &str,
    path: &str,
    robot: &RobotSpec,
    room: &RoomSpec,
) -> Result<Vec<MovementSpec>, MovementError> {
    let file: MovementFile = toml::from_str(text).map_err(|e| MovementError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    if file.version != FORMAT_VERSION {
        return Err(MovementError::Invalid {
            path: path.to_owned(),
            problem: format!(
                "version {} is not supported (this build reads {FORMAT_VERSION})",
                file.version
            ),
        });
    }
    let movements: Vec<MovementSpec> = file
        .movements
        .into_iter()
        .map(|m| MovementSpec {
            id: m.id,
            initial_q: m.initial_q,
            segments: m
                .segments
                .into_iter()
                .map(|s| Segment {
                    duration_s: s.duration_s,
                    velocity: s.velocity,
                })
                .collect(),
        })
        .collect();
    validate_set(&movements, robot, room, path)?;
    Ok(movements)
}

/// Reads and validates a movement file.
pub fn load(
    path: &Path,
    robot: &RobotSpec,
    room: &RoomSpec,
) -> Result<Vec<MovementSpec>, MovementError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| MovementError::Io {
        path: name.clone(),
        source,
    })?;
    parse(&text, &name, robot, room)
}

/// The TOML text of a movement set.
pub fn to_toml(movements: &[MovementSpec], generator: Option<&GeneratorSettings>) -> String {
    let file = MovementFile {
        version: FORMAT_VERSION,
        generator: generator.copied(),
        movements: movements
            .iter()
            .map(|m| FileMovement {
                id: m.id,
                initial_q: m.initial_q,
                segments: m
                    .segments
                    .iter()
                    .map(|s| FileSegment {
                        duration_s: s.duration_s,
                        velocity: s.velocity,
                    })
                    .collect(),
            })
            .collect(),
    };
    // Serializing plain numbers, strings and arrays cannot fail.
    toml::to_string(&file).expect("movement sets serialize")
}

/// Writes a movement set atomically (temp file, then rename).
pub fn save(
    path: &Path,
    movements: &[MovementSpec],
    generator: Option<&GeneratorSettings>,
) -> Result<(), MovementError> {
    fixtures::esdf_build::write_file_atomic(path, to_toml(movements, generator).as_bytes()).map_err(
        |e| MovementError::Invalid {
            path: path.display().to_string(),
            problem: e.to_string(),
        },
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JoystickRow {
    t: f64,
    vx: f64,
    vy: f64,
    omega: f64,
}

/// Imports a recorded joystick trace (CSV `t,vx,vy,omega`) as one movement
/// starting at `initial_q`.
pub fn import_joystick_csv(
    text: &str,
    path: &str,
    id: u32,
    initial_q: [f64; 3],
) -> Result<MovementSpec, MovementError> {
    let invalid = |problem: String| MovementError::Invalid {
        path: path.to_owned(),
        problem,
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    for (i, record) in reader.deserialize::<JoystickRow>().enumerate() {
        // Line numbers count the header as line 1.
        let row = record.map_err(|e| MovementError::Parse {
            path: path.to_owned(),
            message: format!("line {}: {e}", i + 2),
        })?;
        if ![row.t, row.vx, row.vy, row.omega]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(invalid(format!(
                "line {}: every value must be finite",
                i + 2
            )));
        }
        if let Some(previous) = rows.last().map(|r: &JoystickRow| r.t) {
            if row.t <= previous {
                return Err(invalid(format!(
                    "line {}: t = {} does not increase (previous {previous})",
                    i + 2,
                    row.t
                )));
            }
        }
        rows.push(row);
    }
    if rows.len() < 2 {
        return Err(invalid("a trace needs at least two rows".into()));
    }
    let mut intervals: Vec<f64> = rows.windows(2).map(|w| w[1].t - w[0].t).collect();
    let mut sorted = intervals.clone();
    sorted.sort_by(f64::total_cmp);
    intervals.push(sorted[sorted.len() / 2]);
    let mut segments: Vec<Segment> = Vec::new();
    for (row, duration_s) in rows.iter().zip(intervals) {
        let velocity = [row.vx, row.vy, row.omega];
        match segments.last_mut() {
            Some(last) if last.velocity == velocity => last.duration_s += duration_s,
            _ => segments.push(Segment {
                duration_s,
                velocity,
            }),
        }
    }
    Ok(MovementSpec {
        id,
        initial_q,
        segments,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> (RobotSpec, RoomSpec) {
        (fixtures::default_robot(), fixtures::default_room())
    }

    #[test]
    fn generation_is_seeded_and_follows_the_paper() {
        let (robot, room) = defaults();
        let settings = GeneratorSettings::default();
        let a = generate(&robot, &room, &settings).unwrap();
        let b = generate(&robot, &room, &settings).unwrap();
        assert_eq!(a, b);
        let c = generate(
            &robot,
            &room,
            &GeneratorSettings {
                seed: 2,
                ..settings
            },
        )
        .unwrap();
        assert_ne!(a, c);
        assert_eq!(a.len(), 40);
        validate_set(&a, &robot, &room, "generated").unwrap();
        let v_max = robot.joystick.linear_speed_max;
        let mut levels = std::collections::BTreeSet::new();
        for m in &a {
            assert_eq!(m.segments.len(), 2);
            assert!((m.duration_s() - 20.0).abs() < 1e-12);
            for s in &m.segments {
                let level = (s.velocity[0].hypot(s.velocity[1]) / v_max * 3.0).round();
                assert!((s.velocity[0].hypot(s.velocity[1]) - level * v_max / 3.0).abs() < 1e-12);
                assert!(s.velocity[2].abs() <= level / 3.0 * robot.joystick.angular_speed_max);
                levels.insert(level as u8);
            }
        }
        assert_eq!(levels.into_iter().collect::<Vec<_>>(), vec![1, 2, 3]);
    }

    #[test]
    fn some_movements_head_towards_obstacles() {
        let (robot, room) = defaults();
        let set = generate(&robot, &room, &GeneratorSettings::default()).unwrap();
        // Heading towards an obstacle: the first segment's direction lowers
        // the isocentre's clearance, within the ±20° jitter of the steepest descent.
        let heading_in = set
            .iter()
            .filter(|m| {
                let pose = controller::kinematics::ee_pose(&robot.model, &m.initial_q);
                let toward = towards_nearest_obstacle(&room, [pose.x, pose.y], 1.0);
                let v = m.segments[0].velocity;
                let cos = (v[0] * toward[0] + v[1] * toward[1]) / v[0].hypot(v[1]);
                cos >= 20f64.to_radians().cos() - 1e-9
            })
            .count();
        assert!(
            heading_in >= 10,
            "{heading_in} of 40 head towards an obstacle"
        );
    }

    #[test]
    fn files_round_trip_and_bad_files_are_named() {
        let (robot, room) = defaults();
        let settings = GeneratorSettings {
            count: 3,
            ..Default::default()
        };
        let set = generate(&robot, &room, &settings).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("set.toml");
        save(&path, &set, Some(&settings)).unwrap();
        assert_eq!(load(&path, &robot, &room).unwrap(), set);

        let text = to_toml(&set, None);
        let cases = [
            (text.replace("version = 1", "version = 2"), "version 2"),
            (
                text.replace("duration_s = 10.0", "duration_s = nan"),
                "duration_s",
            ),
            (
                text.replace("duration_s = 10.0", "duration_s = -1.0"),
                "duration_s",
            ),
            (text.replace("initial_q", "start_q"), "initial_q"),
            (text.replacen("id = 1", "id = 0", 1), "twice"),
            (format!("{text}\nextra = 1\n"), "extra"),
            ("version = 1\n".to_string(), "no movements"),
        ];
        for (bad, needle) in cases {
            let err = parse(&bad, "bad.toml", &robot, &room)
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("bad.toml") && err.contains(needle),
                "{needle}: {err}"
            );
        }
        // A start inside the table is refused, naming the movement.
        let mut colliding = set.clone();
        colliding[1].initial_q = [3.5, -1.2, 0.0];
        let plant = Plant::new(robot.model.clone(), room.clone(), Actuator::Ideal).unwrap();
        assert!(plant.clearance(&colliding[1].initial_q).min_clearance < 0.0);
        let err = parse(&to_toml(&colliding, None), "c.toml", &robot, &room).unwrap_err();
        assert!(err.to_string().contains("movement 1"), "{err}");
    }

    #[test]
    fn joystick_traces_import_as_segments() {
        let csv = "t,vx,vy,omega\n0.0,0.1,0,0\n0.1,0.1,0,0\n0.2,0,0.2,0.05\n0.3,0,0.2,0.05\n";
        let m = import_joystick_csv(csv, "trace.csv", 7, [1.0, 0.0, 0.0]).unwrap();
        assert_eq!(m.id, 7);
        assert_eq!(m.segments.len(), 2);
        assert!((m.segments[0].duration_s - 0.2).abs() < 1e-12);
        assert!((m.segments[1].duration_s - 0.2).abs() < 1e-12);
        assert_eq!(m.segments[1].velocity, [0.0, 0.2, 0.05]);
        for (bad, needle) in [
            ("t,vx,vy,omega\n0,0,0,0\n0,1,0,0\n", "line 3"),
            ("t,vx,vy,omega\n0,nan,0,0\n1,0,0,0\n", "finite"),
            ("t,vx,vy\n0,0,0\n1,0,0\n", "omega"),
            ("t,vx,vy,omega\n0,x,0,0\n1,0,0,0\n", "line 2"),
            ("t,vx,vy,omega\n0,0,0,0\n", "two rows"),
        ] {
            let err = import_joystick_csv(bad, "trace.csv", 0, [1.0, 0.0, 0.0]).unwrap_err();
            assert!(err.to_string().contains(needle), "{needle}: {err}");
        }
    }

    #[test]
    fn bad_generator_settings_are_refused() {
        let (robot, room) = defaults();
        for settings in [
            GeneratorSettings {
                count: 0,
                ..Default::default()
            },
            GeneratorSettings {
                segments_per_movement: 0,
                ..Default::default()
            },
            GeneratorSettings {
                duration_s: f64::NAN,
                ..Default::default()
            },
            GeneratorSettings {
                towards_obstacle_share: 1.5,
                ..Default::default()
            },
        ] {
            assert!(matches!(
                generate(&robot, &room, &settings),
                Err(MovementError::Invalid { .. })
            ));
        }
    }
}
