//! Service names, quality-of-service settings and the functions that open
//! each service. Every process opens services through these functions, so
//! names and settings have one definition (mirrored in `PROTOCOL.md`).

use core::fmt::Debug;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::{blackboard, publish_subscribe, request_response};

use crate::messages::{
    ConfigReply, ConfigRequest, JointCommand, LiveInput, MovementReplyByte, MovementRequestByte,
    PlantState,
};

/// The iceoryx2 service variant every process uses: inter-process, shared
/// memory under `/dev/shm`, single-threaded ports.
pub type Ipc = ipc::Service;

/// Publish-subscribe port factory of the plant state service.
pub type StateService = publish_subscribe::PortFactory<Ipc, PlantState, ()>;
/// Blackboard port factory of the joint command service (key type `u32`).
pub type CommandBoard = blackboard::PortFactory<Ipc, u32>;
/// Blackboard port factory of the live input service (key type `u32`).
pub type LiveInputBoard = blackboard::PortFactory<Ipc, u32>;
/// The blackboard key of the one [`JointCommand`] entry.
pub const COMMAND_KEY: u32 = 0;
/// Request-response port factory of the controller configuration service.
pub type ConfigService = request_response::PortFactory<Ipc, ConfigRequest, (), ConfigReply, ()>;
/// Request-response port factory of the movement service.
pub type MovementService =
    request_response::PortFactory<Ipc, [MovementRequestByte], (), [MovementReplyByte], ()>;

/// Largest number of nodes that may open one service: the two nodes, the
/// driver, a monitor, and room for a restarted node whose dead predecessor
/// has not been cleaned up yet.
pub const MAX_NODES_PER_SERVICE: usize = 8;
/// Initial capacity of a movement request slice (bytes); grows as needed.
pub const MOVEMENT_REQUEST_INITIAL_BYTES: usize = 4 * 1024;
/// Initial capacity of a movement reply slice (bytes); grows as needed.
pub const MOVEMENT_REPLY_INITIAL_BYTES: usize = 256 * 1024;

/// Why a bridge process could not set up or use its shared-memory services.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The run prefix cannot form iceoryx2 names.
    #[error("invalid run prefix `{prefix}`: {reason}")]
    BadPrefix {
        /// The prefix given.
        prefix: String,
        /// What is wrong.
        reason: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node `{node}`: {detail}")]
    Node {
        /// The node's name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// The service exists with another message type or layout version.
    #[error(
        "service `{service}` carries another message type than `{expected}`: it was created by a \
         process built against a different protocol version ({detail})"
    )]
    IncompatibleType {
        /// The service name.
        service: String,
        /// The type name this build uses.
        expected: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// The controller found the command board's entry still held by a
    /// writer: a plant keeps the board of a controller that died, so the
    /// new controller cannot write it.
    #[error(
        "the command board `{service}` still holds the entry of an earlier controller: a plant \
         kept the board of a controller that died. It closes the board when its current \
         movement ends (the driver then restarts the controller); if that plant is gone, stop \
         every process of this run and start it again"
    )]
    CommandBoardHeld {
        /// The service name.
        service: String,
    },
    /// Opening or creating a service failed for another reason.
    #[error("cannot open service `{service}`: {detail}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Creating a port (publisher, subscriber, client, server) failed.
    #[error("cannot create the {port} of `{service}`: {detail}")]
    Port {
        /// Which port.
        port: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Sending or receiving failed.
    #[error("{operation} on `{service}` failed: {detail}")]
    Transfer {
        /// What was attempted.
        operation: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Some dead nodes' resources could not be removed (reported as a
    /// warning by [`create_node`]).
    #[error(
        "{failed} dead iceoryx2 node(s) could not be cleaned up (permissions, or files missing \
         from an interrupted start); when no iceoryx2 process runs, remove by hand: {paths}"
    )]
    StaleResources {
        /// Number of failed cleanups.
        failed: u64,
        /// The paths to remove.
        paths: String,
    },
}

fn error_text(e: impl Debug) -> String {
    format!("{e:?}")
}

/// The names of every service and node of one run. All share the run's
/// prefix, so parallel runs never see each other's messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

/// Longest accepted run prefix: iceoryx2 names are bounded (255 bytes) and
/// the longest suffix added here is 20 bytes.
pub const MAX_PREFIX_LEN: usize = 200;

impl ServiceNames {
    /// Names under `prefix`, which must be 1..=[`MAX_PREFIX_LEN`] bytes of
    /// ASCII letters, digits, `-`, `_`, `.` and `/`.
    pub fn new(prefix: &str) -> Result<Self, BridgeError> {
        let bad = |reason: &str| BridgeError::BadPrefix {
            prefix: prefix.to_owned(),
            reason: reason.to_owned(),
        };
        if prefix.is_empty() || prefix.len() > MAX_PREFIX_LEN {
            return Err(bad("must be 1 to 200 bytes long"));
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_./".contains(&b))
        {
            return Err(bad(
                "only ASCII letters, digits, '-', '_', '.' and '/' are allowed",
            ));
        }
        Ok(ServiceNames {
            prefix: prefix.to_owned(),
        })
    }

    /// A prefix no other run on this machine uses: process id, wall-clock
    /// nanoseconds and a per-process counter.
    pub fn unique() -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        ServiceNames {
            prefix: format!("mpc-shm/{}-{nanos}-{n}", std::process::id()),
        }
    }

    /// The run prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `<prefix>/plant/state`: publish-subscribe of [`PlantState`].
    pub fn plant_state(&self) -> String {
        format!("{}/plant/state", self.prefix)
    }

    /// `<prefix>/controller/command`: publish-subscribe of [`JointCommand`].
    pub fn joint_command(&self) -> String {
        format!("{}/controller/command", self.prefix)
    }

    /// `<prefix>/controller/config`: request-response
    /// [`ConfigRequest`] → [`ConfigReply`].
    pub fn controller_config(&self) -> String {
        format!("{}/controller/config", self.prefix)
    }

    /// `<prefix>/plant/movement`: request-response of postcard bytes,
    /// `MovementRequest` → `MovementReply`.
    pub fn plant_movement(&self) -> String {
        format!("{}/plant/movement", self.prefix)
    }

    /// `<prefix>/live/input`: blackboard `u32 → LiveInput`, written by
    /// `tuner live`, read by `plant-node --live-input`.
    pub fn live_input(&self) -> String {
        format!("{}/live/input", self.prefix)
    }

    /// Node name of `plant-node`.
    pub fn plant_node(&self) -> String {
        format!("{}/plant-node", self.prefix)
    }

    /// Node name of `controller-node`.
    pub fn controller_node(&self) -> String {
        format!("{}/controller-node", self.prefix)
    }

    /// Node name of a driver.
    pub fn driver_node(&self) -> String {
        format!("{}/driver", self.prefix)
    }
}

/// Names the files of every dead node that is still registered.
fn stale_resources(node: &Node<Ipc>, failed: u64) -> BridgeError {
    let config = node.config();
    let root = config.global.root_path().to_string();
    let prefix = config.global.prefix.to_string();
    let nodes_dir = config.global.node_dir().to_string();
    let mut paths = Vec::new();
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let id = view.id().value();
            paths.push(format!(
                "`{nodes_dir}/{id}/`, `{nodes_dir}/{prefix}{id}.node_monitor*`"
            ));
        }
        CallbackProgression::Continue
    });
    if paths.is_empty() {
        paths.push(format!(
            "`/dev/shm/{prefix}*` and the directories under `{root}`"
        ));
    }
    BridgeError::StaleResources {
        failed,
        paths: paths.join("; "),
    }
}

fn service_name(name: &str) -> Result<ServiceName, BridgeError> {
    ServiceName::new(name).map_err(|e| BridgeError::Service {
        service: name.to_owned(),
        detail: error_text(e),
    })
}

/// Creates a node named `name` and removes the resources of every dead node
/// (crashed runs), so that stale files never pile up; what cannot be removed
/// is named in a warning on stderr.
///
/// With `handle_signals`, iceoryx2 catches SIGINT and SIGTERM so the node
/// programs can leave their loop and remove their resources; a library (the
/// driver) leaves signals to its host program.
pub fn create_node(name: &str, handle_signals: bool) -> Result<Node<Ipc>, BridgeError> {
    let node_error = |detail: String| BridgeError::Node {
        node: name.to_owned(),
        detail,
    };
    let prefix = global_config().global.prefix.to_string();
    remove_interrupted_segments(
        std::path::Path::new(SHM_DIR),
        &prefix,
        INTERRUPTED_SEGMENT_AGE,
    );
    let node_name = NodeName::new(name).map_err(|e| node_error(error_text(e)))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(if handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        })
        .create::<Ipc>()
        .map_err(|e| node_error(error_text(e)))?;
    let mut state = node.try_cleanup_dead_nodes();
    if state.failed_cleanups > 0 {
        // Another process may be removing the same dead node right now
        // (parallel runs start together); give it a moment.
        state = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
    }
    if state.failed_cleanups > 0 && repair_interrupted_creations(&node, INTERRUPTED_SEGMENT_AGE) > 0
    {
        state = node.try_cleanup_dead_nodes();
    }
    if state.failed_cleanups > 0 && take_stale_warning() {
        // Not fatal: this run's names are its own, so stale files of other
        // runs cannot disturb it. One short line per run; the paths are in
        // the error's text for whoever asks (`IOX2_STALE_DETAIL=1`).
        let detail = std::env::var_os(STALE_DETAIL_ENV).is_some();
        let stale = stale_resources(&node, state.failed_cleanups);
        eprintln!(
            "{name}: warning: {}",
            if detail {
                stale.to_string()
            } else {
                stale_warning_line(
                    state.failed_cleanups,
                    &node.config().global.node_dir().to_string(),
                )
            }
        );
    }
    Ok(node)
}

/// Where POSIX shared memory lives on Linux.
const SHM_DIR: &str = "/dev/shm";

/// A zero-size dynamic config older than this is a creation that was
/// interrupted (a process killed between creating and sizing it), not one
/// in progress, which takes microseconds.
pub const INTERRUPTED_SEGMENT_AGE: Duration = Duration::from_secs(10);

/// Removes the zero-size service dynamic configs (`<prefix>*.dynamic`) in
/// `dir` older than `age`, and returns how many. iceoryx2 0.10 waits
/// without a timeout for such a segment to be sized when it opens it, which
/// its dead-node cleanup does: one left by an interrupted service creation
/// would hang every later node's start-up.
pub fn remove_interrupted_segments(dir: &std::path::Path, prefix: &str, age: Duration) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let now = SystemTime::now();
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with(prefix) && name.ends_with(".dynamic")) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        let old = meta
            .modified()
            .ok()
            .and_then(|m| now.duration_since(m).ok())
            .is_some_and(|d| d >= age);
        if meta.is_file() && meta.len() == 0 && old && std::fs::remove_file(entry.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Whether `meta` is an iceoryx2 static file (service config, node tag)
/// whose creation was interrupted: iceoryx2 writes such a file and then
/// makes it read-only, so one still writable after `age` will never be
/// finished.
fn is_interrupted_static_file(meta: &std::fs::Metadata, now: SystemTime, age: Duration) -> bool {
    use std::os::unix::fs::PermissionsExt;
    const OWNER_WRITE: u32 = 0o200;
    meta.is_file()
        && meta.permissions().mode() & OWNER_WRITE != 0
        && meta
            .modified()
            .ok()
            .and_then(|m| now.duration_since(m).ok())
            .is_some_and(|d| d >= age)
}

/// What [`repair_interrupted_static_files`] does with an unfinished file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Repair {
    /// Delete it: nobody can use a half-written service config.
    Remove,
    /// Make it read-only, as iceoryx2 would have: a node's tags are empty
    /// files, so a finished one is whole, and iceoryx2's cleanup then
    /// processes it like any other.
    Finish,
}

/// Repairs the files in `dir` named `<prefix>…<suffix>` whose creation was
/// interrupted (see [`is_interrupted_static_file`]); returns how many.
pub fn repair_interrupted_static_files(
    dir: &std::path::Path,
    prefix: &str,
    suffix: &str,
    age: Duration,
    repair: Repair,
) -> usize {
    use std::os::unix::fs::PermissionsExt;
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let now = SystemTime::now();
    let mut repaired = 0;
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with(prefix) && name.ends_with(suffix)) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if !is_interrupted_static_file(&meta, now, age) {
            continue;
        }
        let done = match repair {
            Repair::Remove => std::fs::remove_file(entry.path()),
            Repair::Finish => {
                let read_only = meta.permissions().mode() & !0o222;
                std::fs::set_permissions(entry.path(), std::fs::Permissions::from_mode(read_only))
            }
        };
        repaired += usize::from(done.is_ok());
    }
    repaired
}

/// Repairs what interrupted creations left behind, so that iceoryx2 can
/// clean up the dead nodes it failed on: it removes service configs never
/// finished and finishes the unfinished service and port tags in dead
/// nodes' folders. iceoryx2 0.10 skips an unfinished tag when it cleans a
/// dead node, then cannot remove the node's folder because the tag is still
/// in it, and so fails on that node at every later start (a process killed
/// while opening a service leaves one). Finished, the tag is handled as
/// usual: the dead node is taken out of that service, or the tag removed if
/// the service is gone. Returns how many files were repaired.
fn repair_interrupted_creations(node: &Node<Ipc>, age: Duration) -> usize {
    let global = &node.config().global;
    let prefix = global.prefix.to_string();
    let mut repaired = repair_interrupted_static_files(
        std::path::Path::new(&global.service_dir().to_string()),
        &prefix,
        &global.service.static_config_storage_suffix.to_string(),
        age,
        Repair::Remove,
    );
    let nodes_dir = global.node_dir().to_string();
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(node.config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view.id().value().to_string());
        }
        CallbackProgression::Continue
    });
    let service_tag = global.node.service_tag_suffix.to_string();
    let port_tag = global.node.port_tag_suffix.to_string();
    let details = global.node.static_config_suffix.to_string();
    for id in dead {
        let folder = std::path::Path::new(&nodes_dir).join(id);
        for suffix in [&service_tag, &port_tag] {
            repaired +=
                repair_interrupted_static_files(&folder, &prefix, suffix, age, Repair::Finish);
        }
        repaired += remove_orphaned_port_tags(&folder, &details, &service_tag, &port_tag, age);
    }
    repaired
}

/// Removes the port tags left in a dead node's folder that iceoryx2's cleanup
/// has otherwise finished: no details and no service tag remain, so every
/// service has been told the node is gone, but a port whose resources were
/// already removed (two cleaners racing on one node) fails to be removed
/// again, its tag stays, and the node can never be removed. Only tags older
/// than `age`, so that a cleanup in progress is left alone.
fn remove_orphaned_port_tags(
    folder: &std::path::Path,
    details: &str,
    service_tag: &str,
    port_tag: &str,
    age: Duration,
) -> usize {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return 0;
    };
    let names: Vec<(std::path::PathBuf, String)> = entries
        .flatten()
        .map(|e| (e.path(), e.file_name().to_string_lossy().into_owned()))
        .collect();
    if names
        .iter()
        .any(|(_, n)| n.ends_with(details) || n.ends_with(service_tag))
    {
        return 0;
    }
    let now = SystemTime::now();
    names
        .iter()
        .filter(|(path, name)| {
            name.ends_with(port_tag)
                && std::fs::metadata(path)
                    .ok()
                    .and_then(|m| m.modified().ok())
                    .and_then(|m| now.duration_since(m).ok())
                    .is_some_and(|d| d >= age)
                && std::fs::remove_file(path).is_ok()
        })
        .count()
}

/// Set by the driver in the environment of the nodes it starts: the run has
/// already said that stale iceoryx2 files are left, so they stay quiet.
pub const STALE_WARNED_ENV: &str = "MPC_SHM_STALE_WARNED";

/// When set, the stale-resources warning lists every path to remove.
pub const STALE_DETAIL_ENV: &str = "IOX2_STALE_DETAIL";

/// Whether this process should print the stale-resources warning: once per
/// process, and not at all in a node whose driver has printed it.
fn take_stale_warning() -> bool {
    static WARNED: AtomicBool = AtomicBool::new(false);
    first_warning(&WARNED, std::env::var_os(STALE_WARNED_ENV).is_some())
}

/// Whether a warning guarded by `warned` is due: not when the parent said
/// it already, else the first time only.
fn first_warning(warned: &AtomicBool, parent_warned: bool) -> bool {
    !parent_warned && !warned.swap(true, Ordering::Relaxed)
}

/// The one-line warning about dead nodes that could not be removed.
pub fn stale_warning_line(failed: u64, node_dir: &str) -> String {
    format!(
        "{failed} dead iceoryx2 node(s) of earlier runs could not be removed from {node_dir} (harmless: names are per run); delete them when no iceoryx2 process runs, or set {STALE_DETAIL_ENV}=1 to list them"
    )
}

/// Opens (or creates) the plant state service.
///
/// QoS: one-sample subscriber buffer with safe overflow, so a reader always
/// gets the newest state and a stale one is overwritten, never queued; no
/// history (a late joiner must not act on an old state).
pub fn open_state_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<StateService, BridgeError> {
    let name = names.plant_state();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<PlantState>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .open_or_create()
        .map_err(|e| pub_sub_error(&name, "PlantState.v1", e))
}

/// Opens (or creates) the joint command blackboard: one entry, key
/// [`COMMAND_KEY`], holding the latest [`JointCommand`], initially
/// [`JointCommand::NONE`].
///
/// A blackboard rather than publish-subscribe because in iceoryx2 0.10 every
/// published sample's loan makes one heap allocation (a reference-counted
/// handle), while a blackboard update is a copy into preallocated shared
/// memory: with it the controller's loop allocates nothing. The entry has
/// latest-value semantics, like a one-sample buffer with safe overflow; the
/// reader tells a new command by its sequence number.
///
/// A writer that dies keeps the entry's producer slot, so the board must not
/// outlive the controller that writes it: the controller creates it
/// (`create = true`), and the plant opens it (`create = false`) for one
/// movement at a time. When the controller dies, its dead node is cleaned up,
/// the plant closes the board after the failed movement, the board
/// disappears, and the restarted controller creates a fresh one.
pub fn open_command_board(
    node: &Node<Ipc>,
    names: &ServiceNames,
    create: bool,
) -> Result<CommandBoard, BridgeError> {
    let name = names.joint_command();
    let service = service_name(&name)?;
    let failed = |detail: String| BridgeError::Service {
        service: name.clone(),
        detail,
    };
    let start = std::time::Instant::now();
    // Either side may come first: open, else create, else (lost the race) open again.
    loop {
        match node
            .service_builder(&service)
            .blackboard_opener::<u32>()
            .max_readers(4)
            .max_nodes(MAX_NODES_PER_SERVICE)
            .open()
        {
            Ok(board) => return Ok(board),
            Err(BlackboardOpenError::DoesNotExist) if create => {}
            Err(BlackboardOpenError::IncompatibleKeys) => {
                return Err(BridgeError::IncompatibleType {
                    service: name,
                    expected: COMMAND_BOARD_TYPE,
                    detail: "IncompatibleKeys".to_owned(),
                });
            }
            Err(e) => return Err(failed(error_text(e))),
        }
        match node
            .service_builder(&service)
            .blackboard_creator::<u32>()
            .max_readers(4)
            .max_nodes(MAX_NODES_PER_SERVICE)
            .add::<JointCommand>(COMMAND_KEY, JointCommand::NONE)
            .create()
        {
            Ok(board) => return Ok(board),
            Err(
                BlackboardCreateError::AlreadyExists
                | BlackboardCreateError::IsBeingCreatedByAnotherInstance,
            ) if start.elapsed() < Duration::from_secs(5) => {
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(failed(error_text(e))),
        }
    }
}

/// The live input board's one key.
pub const LIVE_INPUT_KEY: u32 = 0;

/// The live input board's layout as this build names it.
pub const LIVE_INPUT_BOARD_TYPE: &str = "blackboard u32 -> LiveInput.v1";

/// Creates the live input blackboard (one entry, [`LIVE_INPUT_KEY`], initially
/// [`LiveInput::NONE`]): `tuner live` owns it for as long as it runs.
pub fn create_live_input_board(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<LiveInputBoard, BridgeError> {
    let name = names.live_input();
    node.service_builder(&service_name(&name)?)
        .blackboard_creator::<u32>()
        .max_readers(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .add::<LiveInput>(LIVE_INPUT_KEY, LiveInput::NONE)
        .create()
        .map_err(|e| BridgeError::Service {
            service: name,
            detail: error_text(e),
        })
}

/// Opens the live input blackboard that `tuner live` created, waiting up to
/// `timeout` for it to appear.
pub fn open_live_input_board(
    node: &Node<Ipc>,
    names: &ServiceNames,
    timeout: Duration,
) -> Result<LiveInputBoard, BridgeError> {
    let name = names.live_input();
    let service = service_name(&name)?;
    let start = std::time::Instant::now();
    loop {
        match node
            .service_builder(&service)
            .blackboard_opener::<u32>()
            .max_readers(4)
            .max_nodes(MAX_NODES_PER_SERVICE)
            .open()
        {
            Ok(board) => return Ok(board),
            Err(BlackboardOpenError::DoesNotExist) if start.elapsed() < timeout => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(BlackboardOpenError::IncompatibleKeys) => {
                return Err(BridgeError::IncompatibleType {
                    service: name,
                    expected: LIVE_INPUT_BOARD_TYPE,
                    detail: "IncompatibleKeys".to_owned(),
                });
            }
            Err(e) => {
                return Err(BridgeError::Service {
                    service: name,
                    detail: format!(
                        "{} (the board is created by `tuner live`; waited {timeout:?})",
                        error_text(e)
                    ),
                });
            }
        }
    }
}

/// The command board's layout as this build names it (the entry's type
/// name is [`JointCommand`]'s).
pub const COMMAND_BOARD_TYPE: &str = "blackboard u32 -> JointCommand.v2";

/// The error for a command board entry the controller cannot write: held by
/// an earlier writer, or of another type.
pub fn command_writer_error(
    names: &ServiceNames,
    e: iceoryx2::port::writer::EntryHandleMutError,
) -> BridgeError {
    match e {
        iceoryx2::port::writer::EntryHandleMutError::HandleAlreadyExists => {
            BridgeError::CommandBoardHeld {
                service: names.joint_command(),
            }
        }
        other => command_entry_error(names, other),
    }
}

/// The error for a command board whose entry has another type.
pub fn command_entry_error(names: &ServiceNames, detail: impl Debug) -> BridgeError {
    BridgeError::IncompatibleType {
        service: names.joint_command(),
        expected: COMMAND_BOARD_TYPE,
        detail: error_text(detail),
    }
}

fn pub_sub_error(
    service: &str,
    expected: &'static str,
    e: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError,
) -> BridgeError {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
    };
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::IncompatibleTypes,
        ) => BridgeError::IncompatibleType {
            service: service.to_owned(),
            expected,
            detail: error_text(e),
        },
        other => BridgeError::Service {
            service: service.to_owned(),
            detail: error_text(other),
        },
    }
}

fn req_res_error(
    service: &str,
    expected: &'static str,
    e: iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError,
) -> BridgeError {
    use iceoryx2::service::builder::request_response::{
        RequestResponseOpenError, RequestResponseOpenOrCreateError,
    };
    match e {
        RequestResponseOpenOrCreateError::RequestResponseOpenError(
            RequestResponseOpenError::IncompatibleRequestOrResponseType,
        ) => BridgeError::IncompatibleType {
            service: service.to_owned(),
            expected,
            detail: error_text(e),
        },
        other => BridgeError::Service {
            service: service.to_owned(),
            detail: error_text(other),
        },
    }
}

/// Opens (or creates) the controller configuration service.
///
/// QoS: one active request per client, one buffered response, up to two
/// servers (a restarted controller next to its dead predecessor) and four
/// clients.
pub fn open_config_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<ConfigService, BridgeError> {
    let name = names.controller_config();
    node.service_builder(&service_name(&name)?)
        .request_response::<ConfigRequest, ConfigReply>()
        .max_active_requests_per_client(1)
        .max_response_buffer_size(1)
        .max_servers(2)
        .max_clients(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .open_or_create()
        .map_err(|e| req_res_error(&name, "ConfigRequest.v1 -> ConfigReply.v1", e))
}

/// Opens (or creates) the movement service; same QoS as the configuration
/// service. Payloads are byte slices that grow as needed.
pub fn open_movement_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<MovementService, BridgeError> {
    let name = names.plant_movement();
    node.service_builder(&service_name(&name)?)
        .request_response::<[MovementRequestByte], [MovementReplyByte]>()
        .max_active_requests_per_client(1)
        .max_response_buffer_size(1)
        .max_servers(2)
        .max_clients(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .open_or_create()
        .map_err(|e| {
            req_res_error(
                &name,
                "[MovementRequest.postcard.v1] -> [MovementReply.postcard.v1]",
                e,
            )
        })
}

/// Liveness of the nodes with a given name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Liveness {
    /// At least one node with the name is alive.
    Alive,
    /// Nodes with the name exist but all of them are dead (their process
    /// ended without cleaning up).
    Dead,
    /// No node with the name exists.
    Missing,
}

/// iceoryx2's global configuration, with its log level set first: iceoryx2
/// warns on stderr about the missing optional config file the first time
/// the configuration is read, and only its errors matter to a user here.
/// `IOX2_LOG_LEVEL` still overrides.
pub fn global_config() -> &'static Config {
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| set_log_level_from_env_or(LogLevel::Error));
    Config::global_config()
}

/// Whether a node named `name` is alive, from iceoryx2's node registry.
/// Lists a directory: call it off the hot path (after a timeout), not per
/// sample. It does not remove dead nodes: many processes cleaning the same
/// dead node at once can leave files half-removed, so cleanup happens only
/// when a node starts ([`create_node`]) and when a driver restarts or stops
/// its nodes.
pub fn node_liveness(name: &str) -> Liveness {
    let mut alive = false;
    let mut dead = false;
    let listed = Node::<Ipc>::list(global_config(), |state| {
        match state {
            NodeState::Alive(view) => {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name)
                {
                    alive = true;
                }
            }
            NodeState::Dead(view) => {
                if view
                    .details()
                    .as_ref()
                    .is_some_and(|d| d.name().as_str() == name)
                {
                    dead = true;
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
        CallbackProgression::Continue
    });
    match (listed.is_ok(), alive, dead) {
        (_, true, _) => Liveness::Alive,
        (_, false, true) => Liveness::Dead,
        _ => Liveness::Missing,
    }
}

/// Waits up to `timeout` for a node named `name` to be alive.
pub fn wait_for_node(name: &str, timeout: Duration) -> bool {
    let start = std::time::Instant::now();
    loop {
        if node_liveness(name) == Liveness::Alive {
            return true;
        }
        if start.elapsed() >= timeout {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn only_old_zero_size_dynamic_configs_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let old = SystemTime::now() - Duration::from_secs(60);
        let make = |name: &str, len: usize, modified: SystemTime| {
            let path = dir.path().join(name);
            std::fs::write(&path, vec![0u8; len]).unwrap();
            let file = std::fs::File::options().write(true).open(&path).unwrap();
            file.set_modified(modified).unwrap();
            path
        };
        let interrupted = make("iox2_abc_123.dynamic", 0, old);
        let kept = [
            make("iox2_def_456.dynamic", 0, SystemTime::now()),
            make("iox2_ghi_789.dynamic", 64, old),
            make("other_abc.dynamic", 0, old),
            make("iox2_abc.data", 0, old),
        ];
        let removed = remove_interrupted_segments(dir.path(), "iox2_", INTERRUPTED_SEGMENT_AGE);
        assert_eq!(removed, 1);
        assert!(!interrupted.exists());
        assert!(kept.iter().all(|p| p.exists()));
        // The prefix create_node passes is iceoryx2's own.
        let prefix = iceoryx2::config::Config::global_config()
            .global
            .prefix
            .to_string();
        assert_eq!(prefix, "iox2_");
    }

    #[test]
    fn only_unfinished_static_files_past_the_age_are_repaired() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let old = SystemTime::now() - 2 * INTERRUPTED_SEGMENT_AGE;
        let make = |name: &str, mode: u32, modified: SystemTime| {
            let path = dir.path().join(name);
            std::fs::write(&path, b"").unwrap();
            let file = std::fs::File::options().write(true).open(&path).unwrap();
            file.set_modified(modified).unwrap();
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode)).unwrap();
            path
        };
        let unfinished = make("iox2_aa.service_tag", 0o600, old);
        let kept = [
            make("iox2_bb.service_tag", 0o400, old),
            make("iox2_cc.service_tag", 0o600, SystemTime::now()),
            make("iox2_dd.port_tag", 0o600, old),
            make("other_ee.service_tag", 0o600, old),
        ];
        let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        let modes: Vec<u32> = kept.iter().map(|p| mode(p)).collect();
        let repair = |how| {
            repair_interrupted_static_files(
                dir.path(),
                "iox2_",
                ".service_tag",
                INTERRUPTED_SEGMENT_AGE,
                how,
            )
        };
        assert_eq!(repair(Repair::Finish), 1);
        assert_eq!(mode(&unfinished), 0o400);
        // Finished, it is no longer a candidate.
        assert_eq!(repair(Repair::Remove), 0);
        std::fs::set_permissions(&unfinished, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(repair(Repair::Remove), 1);
        assert!(!unfinished.exists());
        assert!(kept.iter().all(|p| p.exists()));
        assert_eq!(kept.iter().map(|p| mode(p)).collect::<Vec<_>>(), modes);
    }

    #[test]
    fn a_held_command_board_is_diagnosed_as_held_with_the_current_type_name() {
        use iceoryx2::port::writer::EntryHandleMutError;
        let names = ServiceNames::unique();
        let e = command_writer_error(&names, EntryHandleMutError::HandleAlreadyExists);
        assert!(matches!(e, BridgeError::CommandBoardHeld { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("earlier controller") && text.contains(&names.joint_command()));
        assert!(!text.contains("another message type"), "{text}");
        let e = command_writer_error(&names, EntryHandleMutError::EntryDoesNotExist);
        assert!(matches!(e, BridgeError::IncompatibleType { .. }), "{e}");
        // SAFETY: `type_name` only returns a string constant.
        let current = unsafe { <JointCommand as iceoryx2::prelude::ZeroCopySend>::type_name() };
        assert!(
            COMMAND_BOARD_TYPE.ends_with(current),
            "{COMMAND_BOARD_TYPE} vs {current}"
        );
    }

    #[test]
    fn the_stale_warning_is_one_short_line_said_once() {
        let line = stale_warning_line(6, "/tmp/iceoryx2/nodes");
        assert!(!line.contains('\n'));
        assert!(line.len() < 250, "{} characters: {line}", line.len());
        assert!(
            line.contains("6 dead") && line.contains("/tmp/iceoryx2/nodes"),
            "{line}"
        );
        // The first node of a process says it; the others do not, nor any
        // node whose driver said it.
        let warned = AtomicBool::new(false);
        assert!(first_warning(&warned, false));
        assert!(!first_warning(&warned, false));
        assert!(!first_warning(&AtomicBool::new(false), true));
    }

    use super::*;

    #[test]
    fn prefixes_are_checked() {
        assert!(ServiceNames::new("run/1").is_ok());
        assert!(ServiceNames::new("").is_err());
        assert!(ServiceNames::new("a b").is_err());
        assert!(ServiceNames::new(&"x".repeat(MAX_PREFIX_LEN + 1)).is_err());
        let a = ServiceNames::unique();
        let b = ServiceNames::unique();
        assert_ne!(a, b);
        assert!(ServiceNames::new(a.prefix()).is_ok());
    }

    #[test]
    fn wrong_message_type_is_refused_when_opening() {
        #[repr(C)]
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[type_name("PlantState.v0")]
        struct OldPlantState {
            sequence: u64,
            q: [f64; 3],
        }
        let names = ServiceNames::unique();
        let node = create_node(&names.plant_node(), false).unwrap();
        let _old = node
            .service_builder(&ServiceName::new(&names.plant_state()).unwrap())
            .publish_subscribe::<OldPlantState>()
            .create()
            .unwrap();
        let err = open_state_service(&node, &names).err().unwrap();
        assert!(
            matches!(
                err,
                BridgeError::IncompatibleType {
                    expected: "PlantState.v1",
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains(&names.plant_state()));
    }

    #[test]
    fn own_node_is_alive_and_unknown_name_is_missing() {
        let names = ServiceNames::unique();
        let _node = create_node(&names.driver_node(), false).unwrap();
        assert_eq!(node_liveness(&names.driver_node()), Liveness::Alive);
        assert_eq!(node_liveness(&names.plant_node()), Liveness::Missing);
    }
}
