//! `tuner live` as a page sees it: the program started with its real
//! nodes, its printed address and token, and its WebSocket. Shared by the
//! tests that speak to it over the socket.

// Each test file uses its own part of these helpers.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use tokio_tungstenite::tungstenite::Message;

/// Ends `tuner live` with SIGTERM when dropped.
pub struct Live {
    child: Child,
    /// `host:port` to connect to.
    pub addr: String,
    /// The token in the printed URL, if any.
    pub token: Option<String>,
}

impl Drop for Live {
    fn drop(&mut self) {
        // SAFETY: signals a child process this test started.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let _ = self.child.wait();
    }
}

/// Starts `tuner live --bind BIND ARGS...` and waits for its URL.
pub fn start(bind: &str, args: &[&str]) -> Live {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .args(["live", "--bind", bind])
        .args(args)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let url = loop {
        let line = lines.next().expect("tuner live printed its URL").unwrap();
        if let Some(url) = line.strip_prefix("live: open ") {
            break url.to_owned();
        }
    };
    // Keep draining its output so it never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    let rest = url.trim_start_matches("http://");
    let (host, query) = rest.split_once('/').unwrap();
    let port = host.rsplit_once(':').unwrap().1;
    Live {
        child,
        addr: format!("127.0.0.1:{port}"),
        token: query.strip_prefix("?token=").map(str::to_owned),
    }
}

/// A WebSocket to a live session.
pub type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Connects to the session's WebSocket, with its token if it has one.
pub async fn connect(live: &Live) -> Socket {
    let query = live
        .token
        .as_ref()
        .map_or(String::new(), |t| format!("?token={t}"));
    tokio_tungstenite::connect_async(format!("ws://{}/ws{query}", live.addr))
        .await
        .unwrap()
        .0
}

/// A page's JSON message.
pub fn message(value: serde_json::Value) -> Message {
    Message::Text(value.to_string().into())
}

/// The next message of `kind` that `accept` takes, within `timeout`.
pub async fn next_where(
    socket: &mut Socket,
    kind: &str,
    timeout: Duration,
    accept: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let received = tokio::time::timeout(left, socket.next())
            .await
            .unwrap_or_else(|_| panic!("no such {kind} message within {timeout:?}"));
        match received {
            Some(Ok(Message::Text(text))) => {
                let value: serde_json::Value = serde_json::from_str(&text).unwrap();
                if value["type"] == kind && accept(&value) {
                    return value;
                }
            }
            Some(Ok(_)) => {}
            other => panic!("the socket ended waiting for {kind}: {other:?}"),
        }
    }
}

/// The next message of `kind` within `timeout`.
pub async fn next_of(socket: &mut Socket, kind: &str, timeout: Duration) -> serde_json::Value {
    next_where(socket, kind, timeout, |_| true).await
}
