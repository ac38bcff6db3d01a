//! iceoryx2 shared-memory messages and the controller and plant node programs.
//!
//! Not built yet: the message types and nodes are the subject of the
//! shm-bridge issue. The crate exists so that the workspace has its final shape.
