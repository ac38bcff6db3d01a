//! `tuner live`: shared control in the browser, and the user study.

use std::net::SocketAddr;
use std::path::PathBuf;

use autotune::tuning::parse_xi_option;
use autotune::validation::load_tuning_run;
use autotune::xi::Xi;
use clap::Args;
use live_study::server::{check_token, is_loopback, new_token, serve};
use live_study::user_study::{
    DEFAULT_BASE_SOURCE, RECORD_VERSION, StudyControllers, StudyManifest, load_plan, read_manifest,
    write_manifest,
};
use live_study::{FrontChoice, LiveError, LiveOptions, StudySetup, session};

/// Arguments of `tuner live`.
#[derive(Debug, Args)]
pub struct LiveArgs {
    /// Address to serve the page on. Any non-loopback address needs the
    /// access token, printed at start (or given with --token).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8765")]
    pub bind: SocketAddr,
    /// Access token the page must present (default: none on loopback, a
    /// fresh random one of 128 bits otherwise). A given token must resist
    /// guessing: at least 16 characters (96 bits when drawn at random) of
    /// A-Z a-z 0-9 - _ . ~, at least 8 of them different; a shorter or
    /// empty one is refused.
    #[arg(long, value_name = "TOKEN")]
    pub token: Option<String>,
    /// Tuning run folder whose result is the tuned controller (default, as
    /// `validate`: the newest results/tune-* run, else the paper's optimized
    /// ξ; the program says which).
    #[arg(long, value_name = "DIR", conflicts_with = "params")]
    pub from: Option<PathBuf>,
    /// The tuned ξ as `Np=21,Nc=5,...` or seven values, instead of a run.
    #[arg(long, value_name = "LIST", allow_hyphen_values = true)]
    pub params: Option<String>,
    /// The base ξ, in the same forms (default: the paper's baseline).
    #[arg(long, value_name = "LIST", allow_hyphen_values = true)]
    pub base: Option<String>,
    /// A multi-objective run (`tune --objectives`): the page can switch
    /// free driving among its front's points, and `--compare` studies two
    /// of them.
    #[arg(long, value_name = "DIR")]
    pub front: Option<PathBuf>,
    /// Two points of the --front run's front, `I,J` (numbers as in
    /// front.csv and `tuner pick --index`): the study compares them,
    /// blinded, with point I in the base's place and J in the tuned's.
    #[arg(
        long,
        value_name = "I,J",
        requires_all = ["front", "study"],
        conflicts_with_all = ["from", "params", "base"]
    )]
    pub compare: Option<String>,
    /// Run the user study: every participant drives each goal with both
    /// controllers, labelled A and B, in a seeded order; trials are saved
    /// in --out.
    #[arg(long)]
    pub study: bool,
    /// Study plan file (default: the embedded fixtures/study.toml).
    #[arg(long, value_name = "FILE", requires = "study")]
    pub plan: Option<PathBuf>,
    /// Study folder (default: results/live-<UTC time>). An existing study
    /// folder is continued: its plan and controllers must match. One
    /// process at a time writes a folder (it holds the folder's .lock, as
    /// `tune` and `validate` do); a second is refused, naming the owner.
    #[arg(long, value_name = "DIR", requires = "study")]
    pub out: Option<PathBuf>,
    /// Robot fixture (default: the embedded fixtures/robot.toml).
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Room fixture (default: the embedded fixtures/room.toml).
    #[arg(long, value_name = "FILE")]
    pub room: Option<PathBuf>,
    /// Directory of the plant-node and controller-node programs.
    #[arg(long, value_name = "DIR")]
    pub node_dir: Option<PathBuf>,
}

fn input(detail: String) -> LiveError {
    LiveError::Robot(detail)
}

/// The front of a `--front` run as free driving offers it: each point with
/// its objective values as the run shows them.
fn front_choices(run: &std::path::Path) -> Result<Vec<FrontChoice>, LiveError> {
    let front = autotune::front::load_front(run).map_err(|e| input(format!("--front: {e}")))?;
    if front.points.is_empty() {
        return Err(input(format!(
            "--front: {} has no feasible point on its front: nothing to drive",
            run.display()
        )));
    }
    Ok(front
        .points
        .iter()
        .map(|p| {
            let values: Vec<String> = front
                .labels
                .iter()
                .zip(&p.shown)
                .map(|(label, value)| format!("{label} {value:.4}"))
                .collect();
            FrontChoice {
                point: p.point,
                label: format!("point {}: {}", p.point, values.join(", ")),
                xi: p.xi,
            }
        })
        .collect())
}

/// `--compare I,J`: the two front points, as the study's base and tuned
/// controllers with their sources.
fn compared_points(
    text: &str,
    front: &[FrontChoice],
    run: &std::path::Path,
) -> Result<StudyControllers, LiveError> {
    let refuse = |why: String| input(format!("--compare {text}: {why}"));
    let numbers: Vec<usize> = text
        .split(',')
        .map(|n| n.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| refuse("give two point numbers, I,J".to_owned()))?;
    let [first, second] = numbers[..] else {
        return Err(refuse(format!(
            "{} numbers where two are needed",
            numbers.len()
        )));
    };
    if first == second {
        return Err(refuse("the two points are the same point".to_owned()));
    }
    let find = |n: usize| {
        front.iter().find(|c| c.point == n).ok_or_else(|| {
            refuse(format!(
                "point {n} is not on the front of {} (points 0 to {})",
                run.display(),
                front.len() - 1
            ))
        })
    };
    let (a, b) = (find(first)?, find(second)?);
    let source = |c: &FrontChoice| format!("front {} of {}", c.label, run.display());
    Ok(StudyControllers {
        base: a.xi,
        tuned: b.xi,
        tuned_source: source(b),
        base_source: source(a),
    })
}

/// The tuned controller when none is given: the newest tuning run's result
/// (as `validate` takes it), else the paper's optimized ξ; the log says
/// which.
fn newest_tuned(robot: &fixtures::RobotSpec, room: &fixtures::RoomSpec) -> (Xi, String) {
    let newest = super::tune::newest_run()
        .ok()
        .and_then(|dir| Some((load_tuning_run(&dir, robot, room).ok()?, dir)));
    match newest {
        Some((run, dir)) => {
            tracing::info!(
                "live: the tuned controller is the newest tuning run's, {}",
                dir.display()
            );
            (run.best_xi, format!("best feasible ξ of {}", dir.display()))
        }
        None => {
            tracing::info!(
                "live: no tuning run under results/; the tuned controller is the paper's optimized ξ"
            );
            (Xi::paper_tuned(), "the paper's optimized ξ".to_owned())
        }
    }
}

/// Runs `tuner live` until SIGINT or SIGTERM.
pub fn run(args: LiveArgs, out: &mut dyn std::io::Write) -> Result<(), LiveError> {
    let label = |path: &Option<PathBuf>, embedded: &str| {
        path.as_ref()
            .map_or(embedded.to_owned(), |p| p.display().to_string())
    };
    let robot = match &args.robot {
        Some(path) => fixtures::load_robot(path).map_err(|e| input(e.to_string()))?,
        None => fixtures::default_robot(),
    };
    let room = match &args.room {
        Some(path) => fixtures::load_room(path).map_err(|e| input(e.to_string()))?,
        None => fixtures::default_room(),
    };
    fixtures::check_robot_fits_room(
        &robot,
        &room,
        &label(&args.robot, "robot.toml (embedded)"),
        &label(&args.room, "room.toml (embedded)"),
    )
    .map_err(|e| input(e.to_string()))?;
    let front = match &args.front {
        Some(run) => front_choices(run)?,
        None => Vec::new(),
    };
    let controllers = match (&args.compare, &args.front) {
        (Some(text), Some(run)) => compared_points(text, &front, run)?,
        _ => {
            let baseline = Xi::baseline();
            let base = match &args.base {
                Some(text) => {
                    parse_xi_option(text, &baseline, "--base").map_err(|e| input(e.to_string()))?
                }
                None => baseline,
            };
            let (tuned, tuned_source) = match (&args.from, &args.params) {
                (Some(dir), _) => {
                    let run =
                        load_tuning_run(dir, &robot, &room).map_err(|e| input(e.to_string()))?;
                    (run.best_xi, format!("best feasible ξ of {}", dir.display()))
                }
                (None, Some(text)) => (
                    parse_xi_option(text, &base, "--params").map_err(|e| input(e.to_string()))?,
                    format!("--params {text}"),
                ),
                (None, None) => newest_tuned(&robot, &room),
            };
            StudyControllers {
                base,
                tuned,
                tuned_source,
                base_source: args
                    .base
                    .as_ref()
                    .map_or(DEFAULT_BASE_SOURCE.to_owned(), |text| {
                        format!("--base {text}")
                    }),
            }
        }
    };
    let base = controllers.base;
    if let Some(token) = &args.token {
        check_token(token).map_err(|e| input(e.to_string()))?;
    }
    let mut _lock = None;
    let study = if args.study {
        let plan = load_plan(args.plan.as_deref(), &robot, &room)?;
        let folder = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("results/live-{}", autotune::utc_stamp())));
        std::fs::create_dir_all(&folder)
            .map_err(|e| input(format!("{}: {e}", folder.display())))?;
        // Held until the session ends: one writer per study folder.
        _lock = Some(autotune::tuning::lock_folder(&folder).map_err(|e| input(e.to_string()))?);
        let manifest = StudyManifest {
            version: RECORD_VERSION,
            created_utc: autotune::utc_stamp(),
            plan: plan.clone(),
            controllers: controllers.clone(),
            robot: label(&args.robot, "robot.toml (embedded)"),
            room: label(&args.room, "room.toml (embedded)"),
            sample_time_s: robot.model.sample_time,
            sphere_radius_m: robot
                .model
                .spheres
                .iter()
                .map(|s| s.radius)
                .fold(f64::INFINITY, f64::min),
        };
        if folder.join(live_study::user_study::MANIFEST_FILE).is_file() {
            // Continuing a study: the same plan and controllers, or refused.
            let existing = read_manifest(&folder)?;
            if existing.plan != manifest.plan || existing.controllers != manifest.controllers {
                return Err(input(format!(
                    "{} holds a study with another plan or other controllers; give a new --out",
                    folder.display()
                )));
            }
        } else {
            write_manifest(&folder, &manifest)?;
        }
        Some(StudySetup { plan, folder })
    } else {
        None
    };
    let token = match (&args.token, is_loopback(&args.bind)) {
        (Some(token), _) => Some(token.clone()),
        (None, true) => None,
        (None, false) => Some(new_token()),
    };
    let options = LiveOptions {
        bind: args.bind,
        token: token.clone(),
        robot,
        room,
        robot_path: args.robot.clone(),
        room_path: args.room.clone(),
        controllers,
        front,
        study: study.clone(),
        node_dir: args.node_dir.clone(),
        log_dir: study.as_ref().map(|s| s.folder.join("nodes")),
    };
    let (handle, session_thread) = session::start(&options)?;
    let stats = handle.stats.clone();
    let shutdown = handle.shutdown.clone();
    let served = serve(args.bind, token.clone(), base, handle, |addr| {
        let query = token
            .as_ref()
            .map_or(String::new(), |t| format!("?token={t}"));
        let _ = writeln!(out, "live: open http://{addr}/{query}");
        if let Some(study) = &study {
            let _ = writeln!(out, "live: trials are saved in {}", study.folder.display());
        }
        let _ = writeln!(out, "live: Ctrl-C ends the session");
        let _ = out.flush();
    });
    shutdown.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = session_thread.join();
    if let Ok(stats) = stats.lock() {
        let _ = writeln!(
            out,
            "live: {} samples, {} deadline misses, {} failed solves, input to command median {} ms, p99 {} ms",
            stats.samples,
            stats.deadline_misses,
            stats.failed_solves,
            stats
                .latency_median_ms
                .map_or("-".into(), |v| format!("{v:.1}")),
            stats
                .latency_p99_ms
                .map_or("-".into(), |v| format!("{v:.1}")),
        );
    }
    served
}
