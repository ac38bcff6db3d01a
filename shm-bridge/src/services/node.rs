//! The iceoryx2 node of a process (created with the dead nodes of earlier
//! runs removed), iceoryx2's global configuration, and the liveness of
//! nodes by name.

use super::cleanup::{
    INTERRUPTED_SEGMENT_AGE, SHM_DIR, STALE_DETAIL_ENV, remove_interrupted_segments,
    repair_interrupted_creations, stale_resources, stale_warning_line, take_stale_warning,
};
use core::fmt::Debug;
use std::time::Duration;

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;

use super::error::{BridgeError, error_text};
use super::ports::Ipc;

/// The termination signals a node program catches.
fn termination_signals() -> libc::sigset_t {
    // SAFETY: sigemptyset and sigaddset only write the set we own, with
    // valid signal numbers.
    unsafe {
        let mut set: libc::sigset_t = core::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::sigaddset(&mut set, libc::SIGINT);
        set
    }
}

/// Holds SIGTERM and SIGINT pending in the calling thread until
/// [`create_node`] with `handle_signals` has iceoryx2's handler in place.
///
/// A node program calls this first thing in `main`: a termination request
/// that arrives while it loads its fixtures and tables would otherwise meet
/// the default action and kill it mid-start, leaving registry files behind.
/// Held, the request is delivered to the handler as soon as there is one,
/// and the node ends cleanly. A program that exits before creating its node
/// simply exits.
pub fn hold_termination_signals() {
    let set = termination_signals();
    // SAFETY: pthread_sigmask reads the set we pass and has no other
    // preconditions; a null old set is allowed.
    unsafe {
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, core::ptr::null_mut());
    }
}

/// Creates a node named `name` and removes the resources of every dead node
/// (crashed runs), so that stale files never pile up; what cannot be removed
/// is named in a logged warning (`tracing`).
///
/// With `handle_signals`, iceoryx2 catches SIGINT and SIGTERM so the node
/// programs can leave their loop and remove their resources; a library (the
/// driver) leaves signals to its host program. Signals held by
/// [`hold_termination_signals`] are released once the handler is in place.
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
    if handle_signals {
        release_termination_signals(&node);
    }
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
        tracing::warn!(
            "{name}: {}",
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

/// Installs iceoryx2's handler (it is registered at the first look for a
/// signal, not when the node is created), then lets any held termination
/// request through to it, where the node's next look finds it.
fn release_termination_signals(node: &Node<Ipc>) {
    // Nothing can be pending for the handler yet: the signals are still
    // held, so this look only installs it.
    let _ = node.wait(Duration::ZERO);
    let set = termination_signals();
    // SAFETY: as in `hold_termination_signals`.
    unsafe {
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, core::ptr::null_mut());
    }
}

/// Refuses to be a second live node named like `node`: one plant and one
/// controller per run prefix. Two plants on one prefix would both publish
/// states to the one controller, which would mix their movements in its
/// warm start and its movement state; two controllers would both answer
/// every state. The node that was created first keeps the name: each
/// process compares its own node with every other live one of the same
/// name, by creation time then pid, so when two start together exactly
/// one of them is refused. `role` names the program in the message
/// (`plant-node`, `controller-node`).
pub fn claim_node_name(node: &Node<Ipc>, role: &str) -> Result<(), BridgeError> {
    // The registry alone cannot settle two nodes created at the same
    // moment (the younger may list the registry before the older's files
    // appear): an exclusive lock on a file named after the node settles
    // it, and the kernel releases it when the process ends, however it ends.
    // The registry is the fallback where no lock file can be had: with
    // the lock held, an older namesake still listed is one that lost the
    // lock and is on its way out.
    if claim_lock_file(node.name().as_str(), role)? {
        return Ok(());
    }
    older_node_named_like(node, role)
}

/// The lock file of a node name, in the temporary directory.
fn lock_path(name: &str) -> std::path::PathBuf {
    let file: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    std::env::temp_dir().join(format!("shm-bridge-{file}.lock"))
}

/// Takes the exclusive lock of `name`'s lock file for the life of the
/// process, writing this process's pid into it, and says whether it did; a
/// process that holds it already is named in the error. A file that cannot
/// be opened (a read-only temporary directory) gives `false`.
fn claim_lock_file(name: &str, role: &str) -> Result<bool, BridgeError> {
    use std::io::{Read, Seek, Write};
    use std::os::fd::AsRawFd;
    let path = lock_path(name);
    let Ok(mut file) = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
    else {
        tracing::warn!("{name}: cannot open the lock file {}", path.display());
        return Ok(false);
    };
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut text = String::new();
        let _ = file.read_to_string(&mut text);
        let age_s = file
            .metadata()
            .and_then(|m| m.modified())
            .ok()
            .and_then(|t| t.elapsed().ok())
            .map_or(f64::NAN, |d| d.as_secs_f64());
        return Err(BridgeError::PrefixTaken {
            role: role.to_owned(),
            node: name.to_owned(),
            pid: text.trim().parse().unwrap_or(0),
            age_s,
        });
    }
    let _ = file.set_len(0);
    let _ = file.rewind();
    let _ = write!(file, "{}", std::process::id());
    let _ = file.flush();
    // Held until the process ends: the kernel drops the lock with the
    // descriptor.
    std::mem::forget(file);
    Ok(true)
}

/// One look at the registry for an older live node with this node's name.
fn older_node_named_like(node: &Node<Ipc>, role: &str) -> Result<(), BridgeError> {
    let name = node.name().as_str().to_owned();
    let created = |id: &UniqueNodeId| id.creation_time::<Ipc>().ok().map(|t| t.as_duration());
    let pid_of = |id: &UniqueNodeId| id.pid::<Ipc>().map_or(0, |p| p.value().unsigned_abs());
    let key = |id: &UniqueNodeId| (created(id).unwrap_or(Duration::MAX), pid_of(id), id.value());
    let own = key(node.id());
    let mut older: Option<(u32, f64)> = None;
    let listed = Node::<Ipc>::list(global_config(), |state| {
        if let NodeState::Alive(view) = state
            && view.id() != node.id()
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
            && key(view.id()) < own
        {
            // This node was created just now: its age is the other's.
            let age = match (created(node.id()), created(view.id())) {
                (Some(own), Some(other)) => own.saturating_sub(other).as_secs_f64(),
                _ => f64::NAN,
            };
            older = Some((pid_of(view.id()), age));
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!("{name}: cannot list the node registry to check for a second {role}: {e:?}");
    }
    match older {
        None => Ok(()),
        Some((pid, age_s)) => Err(BridgeError::PrefixTaken {
            role: role.to_owned(),
            node: name,
            pid,
            age_s,
        }),
    }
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
