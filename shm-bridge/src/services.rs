//! Service names, quality-of-service settings and the functions that open
//! each service. Every process opens services through these functions, so
//! names and settings have one definition (mirrored in `PROTOCOL.md`).

use core::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};

mod cleanup;
mod error;
mod node;
mod ports;
#[cfg(test)]
mod tests;

pub use cleanup::{STALE_DETAIL_ENV, STALE_WARNED_ENV, stale_warning_line};
pub use error::BridgeError;
pub use node::{
    Liveness, claim_node_name, create_node, global_config, hold_termination_signals, node_liveness,
    wait_for_node,
};
pub use ports::{CommandBoard, ConfigService, Ipc, LiveInputBoard, MovementService, StateService};

use error::error_text;

use crate::config::ControllerConfig;
use crate::messages::{
    ConfigReply, JointCommand, LiveInput, MovementReplyByte, MovementRequestByte, PlantState,
};

/// The blackboard key of the one [`JointCommand`] entry.
pub const COMMAND_KEY: u32 = 0;
/// Largest number of nodes that may open one service: the two nodes, the
/// driver, a monitor, and room for a restarted node whose dead predecessor
/// has not been cleaned up yet.
pub const MAX_NODES_PER_SERVICE: usize = 8;
/// Initial capacity of a movement request slice (bytes); grows as needed.
pub const MOVEMENT_REQUEST_INITIAL_BYTES: usize = 4 * 1024;
/// Initial capacity of a movement reply slice (bytes); grows as needed.
pub const MOVEMENT_REPLY_INITIAL_BYTES: usize = 256 * 1024;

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
    /// [`ControllerConfig`] → [`ConfigReply`].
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

fn service_name(name: &str) -> Result<ServiceName, BridgeError> {
    ServiceName::new(name).map_err(|e| BridgeError::Service {
        service: name.to_owned(),
        detail: error_text(e),
    })
}

/// Opens (or creates) the plant state service: whichever of the plant and
/// the controller comes first creates it.
///
/// QoS: one-sample subscriber buffer with safe overflow, so a reader always
/// gets the newest state and a stale one is overwritten, never queued; no
/// history (a late joiner must not act on an old state). A service created
/// by another process with a larger buffer, a history or more borrowed
/// samples is refused ([`BridgeError::WrongQos`]).
pub fn open_state_service(
    node: &Node<Ipc>,
    names: &ServiceNames,
) -> Result<StateService, BridgeError> {
    let name = names.plant_state();
    let service = node
        .service_builder(&service_name(&name)?)
        .publish_subscribe::<PlantState>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(2)
        .max_subscribers(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .open_or_create()
        .map_err(|e| pub_sub_error(&name, "PlantState.v1", e))?;
    // iceoryx2 accepts an existing service whose limits are at least the
    // requested ones; a larger buffer or a history would hand out stale
    // states, so these must be exactly the protocol's.
    let config = service.static_config();
    for (setting, found, expected) in [
        (
            "subscriber_max_buffer_size",
            config.subscriber_max_buffer_size(),
            1,
        ),
        ("history_size", config.history_size(), 0),
        (
            "subscriber_max_borrowed_samples",
            config.subscriber_max_borrowed_samples(),
            1,
        ),
    ] {
        if found != expected {
            return Err(BridgeError::WrongQos {
                service: name,
                setting,
                found,
                expected,
            });
        }
    }
    Ok(service)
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
/// `timeout` for it to appear; a termination request (SIGTERM, SIGINT, with
/// the node's signal handling on) ends the wait with
/// [`BridgeError::Terminated`].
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
                // A node with signal handling sleeps here and hears SIGTERM.
                if node.wait(Duration::from_millis(5)).is_err() {
                    return Err(BridgeError::Terminated { waiting_for: name });
                }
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
        .request_response::<ControllerConfig, ConfigReply>()
        .max_active_requests_per_client(1)
        .max_response_buffer_size(1)
        .max_servers(2)
        .max_clients(4)
        .max_nodes(MAX_NODES_PER_SERVICE)
        .open_or_create()
        .map_err(|e| req_res_error(&name, "ConfigRequest.v2 -> ConfigReply.v1", e))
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
