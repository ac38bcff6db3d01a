//! The live page's server: the page and its script (embedded), the scene
//! and statistics as JSON, and one WebSocket per page for the input and the
//! telemetry.
//!
//! Access: on a loopback address anyone on this machine may connect; on any
//! other address every request must carry `?token=<token>` (printed at
//! start), so no one else on the network can drive the robot. A token is
//! at least [`MIN_TOKEN_CHARS`] URL-safe characters ([`check_token`]).
//!
//! Origin: a browser sends every WebSocket handshake with the `Origin` of
//! the page that opened it, so a page of another site open in the same
//! browser could otherwise drive the robot. A handshake whose `Origin` is
//! not this server's own (`http://` and the request's `Host`) is refused
//! with 403, and so is any request on a loopback address whose `Host` is
//! not a loopback name with the served port (a DNS name that an attacker
//! points at 127.0.0.1 included). A client that is not a browser sends no
//! `Origin` and is let through: it runs on this machine (or has the token)
//! and could do anything a page can.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;

use super::LiveError;
use super::session::{DriveController, SessionHandle, UiCommand};
use autotune::xi::Xi;

/// The page, its script and its style: the whole front end, offline.
const INDEX_HTML: &str = include_str!("page/index.html");
const APP_JS: &str = include_str!("page/app.js");

/// What every request handler shares.
#[derive(Clone)]
struct App {
    session: SessionHandle,
    token: Option<String>,
    base: Xi,
    /// The address the server listens on.
    addr: SocketAddr,
}

/// The fewest characters an access token may have: 16 characters drawn at
/// random from the 64 URL-safe ones are 96 bits (the generated token is 32
/// hex digits, 128 bits).
pub const MIN_TOKEN_CHARS: usize = 16;
/// The fewest different characters a token may have (so `aaaa...` is not one).
pub const MIN_TOKEN_DISTINCT: usize = 8;

/// What to do about a refused token.
const TOKEN_ADVICE: &str = "give at least 16 random URL-safe characters (e.g. `openssl rand -hex 16`), \
                            or leave --token out and use the one printed at start";

/// Why a `--token` is refused ([`check_token`]); each says what to do.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TokenError {
    /// A character that a URL would need escaped.
    #[error("--token: the character {0:?} is not one of A-Z a-z 0-9 - _ . ~; {TOKEN_ADVICE}")]
    Character(char),
    /// Fewer than [`MIN_TOKEN_CHARS`] characters.
    #[error(
        "--token: {0} characters is too short to resist guessing (at least {MIN_TOKEN_CHARS}); {TOKEN_ADVICE}"
    )]
    TooShort(usize),
    /// Fewer than [`MIN_TOKEN_DISTINCT`] different characters.
    #[error(
        "--token: only {0} different characters (at least {MIN_TOKEN_DISTINCT}); {TOKEN_ADVICE}"
    )]
    TooFewDistinct(usize),
}

/// Checks an access token given by the user: at least [`MIN_TOKEN_CHARS`]
/// characters, only `A-Z a-z 0-9 - _ . ~` (they need no escaping in a
/// URL), at least [`MIN_TOKEN_DISTINCT`] of them different.
pub fn check_token(token: &str) -> Result<(), TokenError> {
    if let Some(c) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || "-_.~".contains(*c)))
    {
        return Err(TokenError::Character(c));
    }
    if token.len() < MIN_TOKEN_CHARS {
        return Err(TokenError::TooShort(token.len()));
    }
    let mut distinct: Vec<char> = token.chars().collect();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() < MIN_TOKEN_DISTINCT {
        return Err(TokenError::TooFewDistinct(distinct.len()));
    }
    Ok(())
}

/// Whether `host` (a `Host` header's value) names this machine's loopback
/// interface with `port`.
fn loopback_host(host: &str, port: u16) -> bool {
    let (name, given_port) = match host.rsplit_once(':') {
        Some((name, p)) if !name.ends_with(':') => (name, p.parse::<u16>().ok()),
        _ => (host, Some(80)),
    };
    let name = name.trim_start_matches('[').trim_end_matches(']');
    let loopback = name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback());
    loopback && given_port == Some(port)
}

/// Why a request is refused by [`check_origin`]; each says what to do.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
enum OriginRefusal {
    /// No `Host` header.
    #[error("the request has no Host header")]
    NoHost,
    /// On loopback, a `Host` that is not this server's (DNS rebinding).
    #[error(
        "Host `{host}` is not this live session's address ({served}); open the URL `tuner live` printed"
    )]
    ForeignHost {
        /// The request's `Host`.
        host: String,
        /// This server's address.
        served: String,
    },
    /// A WebSocket opened by a page of another origin.
    #[error(
        "a WebSocket from a page of `{origin}` is refused: only the page this live session serves ({own}) may drive the robot; open the URL `tuner live` printed"
    )]
    ForeignOrigin {
        /// The request's `Origin`.
        origin: String,
        /// The origin of the page this server serves.
        own: String,
    },
}

/// Refuses a request whose `Host` is not this server's (on loopback) or,
/// when `websocket`, whose `Origin` is not this server's own.
fn check_origin(
    headers: &HeaderMap,
    addr: &SocketAddr,
    websocket: bool,
) -> Result<(), OriginRefusal> {
    let text = |name: header::HeaderName| {
        headers.get(&name).map(|v| {
            v.to_str()
                .map(str::to_owned)
                .unwrap_or_else(|_| "<not text>".into())
        })
    };
    let Some(host) = text(header::HOST) else {
        return Err(OriginRefusal::NoHost);
    };
    if is_loopback(addr) && !loopback_host(&host, addr.port()) {
        return Err(OriginRefusal::ForeignHost {
            host,
            served: format!("http://{addr}"),
        });
    }
    if websocket && let Some(origin) = text(header::ORIGIN) {
        let own = format!("http://{host}");
        if !origin.eq_ignore_ascii_case(&own) {
            return Err(OriginRefusal::ForeignOrigin { origin, own });
        }
    }
    Ok(())
}

fn refused(reason: OriginRefusal) -> Response {
    tracing::warn!("live server: refused: {reason}");
    (StatusCode::FORBIDDEN, format!("{reason}\n")).into_response()
}

#[derive(Deserialize)]
struct Access {
    token: Option<String>,
}

impl App {
    fn allowed(&self, access: &Access) -> bool {
        match (&self.token, &access.token) {
            (None, _) => true,
            (Some(expected), Some(given)) => {
                // Length and content compared without an early exit.
                expected.len() == given.len()
                    && expected
                        .bytes()
                        .zip(given.bytes())
                        .fold(0u8, |acc, (a, b)| acc | (a ^ b))
                        == 0
            }
            (Some(_), None) => false,
        }
    }
}

fn forbidden() -> Response {
    (
        StatusCode::FORBIDDEN,
        "this live session needs the access token printed when it started: open the URL it printed\n",
    )
        .into_response()
}

/// Whether `addr` can only be reached from this machine.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

/// A fresh random access token: 128 bits as 32 hex digits.
pub fn new_token() -> String {
    use rand::Rng;
    let bits: u128 = rand::rng().random();
    format!("{bits:032x}")
}

/// Serves the page for `session` on `bind` until SIGINT or SIGTERM, then
/// sets the session's shutdown flag. `on_ready` gets the bound address.
pub fn serve(
    bind: SocketAddr,
    token: Option<String>,
    base: Xi,
    session: SessionHandle,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<(), LiveError> {
    let server_error = |detail: String| LiveError::Server { addr: bind, detail };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| server_error(e.to_string()))?;
    let shutdown = session.shutdown.clone();
    let app_failure = session.failure.clone();
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(bind)
            .await
            .map_err(|e| server_error(e.to_string()))?;
        let addr = listener
            .local_addr()
            .map_err(|e| server_error(e.to_string()))?;
        let app = App {
            session,
            token,
            base,
            addr,
        };
        let router = Router::new()
            .route("/", get(index))
            .route("/app.js", get(script))
            .route("/api/scene", get(scene))
            .route("/api/stats", get(stats))
            .route("/ws", get(socket))
            .with_state(app);
        on_ready(addr);
        let stop = shutdown.clone();
        let failure = app_failure.clone();
        axum::serve(listener, router)
            .with_graceful_shutdown(async move {
                let mut term =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
                let terminate = async {
                    match term.as_mut() {
                        Some(t) => {
                            t.recv().await;
                        }
                        None => std::future::pending::<()>().await,
                    }
                };
                let flag = async {
                    while !stop.load(Ordering::Relaxed) {
                        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                    }
                };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    () = terminate => {}
                    () = flag => {}
                }
            })
            .await
            .map_err(|e| server_error(e.to_string()))?;
        shutdown.store(true, Ordering::Relaxed);
        // The session ended on its own: `tuner live` fails with its reason.
        if let Some(reason) = failure.lock().ok().and_then(|f| f.clone()) {
            return Err(LiveError::Robot(reason));
        }
        Ok(())
    })
}

async fn index(
    State(app): State<App>,
    Query(access): Query<Access>,
    headers: HeaderMap,
) -> Response {
    if let Err(reason) = check_origin(&headers, &app.addr, false) {
        return refused(reason);
    }
    if !app.allowed(&access) {
        return forbidden();
    }
    (
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        INDEX_HTML,
    )
        .into_response()
}

/// The script is static code with nothing to protect, and a page loads it
/// by a relative URL that carries no token.
async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        APP_JS,
    )
        .into_response()
}

async fn scene(
    State(app): State<App>,
    Query(access): Query<Access>,
    headers: HeaderMap,
) -> Response {
    if let Err(reason) = check_origin(&headers, &app.addr, false) {
        return refused(reason);
    }
    if !app.allowed(&access) {
        return forbidden();
    }
    (
        [(header::CONTENT_TYPE, "application/json")],
        app.session.scene.as_str().to_owned(),
    )
        .into_response()
}

async fn stats(
    State(app): State<App>,
    Query(access): Query<Access>,
    headers: HeaderMap,
) -> Response {
    if let Err(reason) = check_origin(&headers, &app.addr, false) {
        return refused(reason);
    }
    if !app.allowed(&access) {
        return forbidden();
    }
    let stats = app
        .session
        .stats
        .lock()
        .map(|s| s.clone())
        .unwrap_or_default();
    axum::Json(stats).into_response()
}

async fn socket(
    State(app): State<App>,
    Query(access): Query<Access>,
    headers: HeaderMap,
    upgrade: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    // The token first: without it, not even whether this is a WebSocket
    // request is answered.
    if !app.allowed(&access) {
        return forbidden();
    }
    if let Err(reason) = check_origin(&headers, &app.addr, true) {
        return refused(reason);
    }
    match upgrade {
        Ok(upgrade) => upgrade.on_upgrade(move |socket| page_session(app, socket)),
        Err(rejection) => rejection.into_response(),
    }
}

/// What a page may send.
#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum PageMessage {
    Input {
        vx: f64,
        vy: f64,
        omega: f64,
    },
    Drive {
        controller: String,
        #[serde(default)]
        params: Option<String>,
        /// The front point, for `controller: "front"`.
        #[serde(default)]
        point: Option<usize>,
    },
    Idle,
    Participant {
        id: String,
    },
    StartTrial,
    AbortTrial,
    Fps {
        value: f64,
    },
}

/// Why a page's front drive is refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
enum FrontRefusal {
    /// The session was started without `--front`.
    #[error("this live session has no front to drive: start it with `tuner live --front RUN`")]
    NoFront,
    /// The message named no point.
    #[error("a front drive needs `point`, the front point's number")]
    NoPoint,
    /// The point is not on the front.
    #[error("front point {point} is not one of this front's {points} points (0 to {last})", last = points - 1)]
    OutOfRange {
        /// The point asked for.
        point: usize,
        /// The front's size.
        points: usize,
    },
}

/// The front point a page asked to drive, checked against the front's size.
fn front_position(point: Option<usize>, points: usize) -> Result<usize, FrontRefusal> {
    match (point, points) {
        (_, 0) => Err(FrontRefusal::NoFront),
        (None, _) => Err(FrontRefusal::NoPoint),
        (Some(point), points) if point >= points => Err(FrontRefusal::OutOfRange { point, points }),
        (Some(k), _) => Ok(k),
    }
}

fn notice(text: String) -> Message {
    let json = serde_json::json!({ "type": "notice", "level": "error", "text": text });
    Message::Text(json.to_string().into())
}

/// One page: the scene and the latest state first, then every event; its
/// messages become session commands.
async fn page_session(app: App, socket: WebSocket) {
    let (mut sink, mut stream) = socket.split();
    let mut events = app.session.events.subscribe();
    let (state, status) = app
        .session
        .snapshot
        .lock()
        .map(|s| s.clone())
        .unwrap_or_default();
    for text in [app.session.scene.as_str().to_owned(), status, state] {
        if !text.is_empty() && sink.send(Message::Text(text.into())).await.is_err() {
            return;
        }
    }
    let (replies, mut reply_rx) = tokio::sync::mpsc::channel::<Message>(16);
    let forward = tokio::spawn(async move {
        loop {
            tokio::select! {
                event = events.recv() => match event {
                    Ok(text) => {
                        if sink.send(Message::Text(text.into())).await.is_err() {
                            return;
                        }
                    }
                    // A slow page skips states rather than lagging behind.
                    Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => {}
                    Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
                },
                reply = reply_rx.recv() => match reply {
                    Some(message) => {
                        if sink.send(message).await.is_err() {
                            return;
                        }
                    }
                    None => return,
                },
            }
        }
    });
    let commands = app.session.commands.clone();
    while let Some(Ok(message)) = stream.next().await {
        let Message::Text(text) = message else {
            continue;
        };
        let received = Instant::now();
        let command = match serde_json::from_str::<PageMessage>(&text) {
            Err(e) => Err(format!("message refused: {e}")),
            Ok(PageMessage::Input { vx, vy, omega }) => Ok(UiCommand::Input {
                velocity: [vx, vy, omega],
                received,
            }),
            Ok(PageMessage::Drive {
                controller,
                params,
                point,
            }) => match controller.as_str() {
                "base" => Ok(UiCommand::Drive(DriveController::Base)),
                "tuned" => Ok(UiCommand::Drive(DriveController::Tuned)),
                "custom" => autotune::tuning::parse_xi_option(
                    params.as_deref().unwrap_or(""),
                    &app.base,
                    "params",
                )
                .map(|xi| UiCommand::Drive(DriveController::Custom(xi)))
                .map_err(|e| e.to_string()),
                "front" => front_position(point, app.session.front_points)
                    .map(|k| UiCommand::Drive(DriveController::Front(k)))
                    .map_err(|e| e.to_string()),
                other => Err(format!(
                    "controller `{other}` is not one of base, tuned, custom, front"
                )),
            },
            Ok(PageMessage::Idle) => Ok(UiCommand::Idle),
            Ok(PageMessage::Participant { id }) => Ok(UiCommand::Participant(id)),
            Ok(PageMessage::StartTrial) => Ok(UiCommand::StartTrial),
            Ok(PageMessage::AbortTrial) => Ok(UiCommand::AbortTrial),
            Ok(PageMessage::Fps { value }) => Ok(UiCommand::FrameRate(value)),
        };
        match command {
            Ok(command) => {
                if commands.send(command).is_err() {
                    break;
                }
            }
            Err(text) => {
                if replies.send(notice(text)).await.is_err() {
                    break;
                }
            }
        }
    }
    drop(replies);
    let _ = forward.await;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut map = HeaderMap::new();
        for (name, value) in pairs {
            map.insert(*name, value.parse().unwrap());
        }
        map
    }

    #[test]
    fn only_the_served_origin_and_loopback_hosts_pass() {
        let local: SocketAddr = "127.0.0.1:8765".parse().unwrap();
        let ok = |pairs: &[(&'static str, &str)], addr: &SocketAddr| {
            check_origin(&headers(pairs), addr, true)
        };
        assert!(ok(&[("host", "127.0.0.1:8765")], &local).is_ok());
        assert!(
            ok(
                &[
                    ("host", "localhost:8765"),
                    ("origin", "http://localhost:8765")
                ],
                &local
            )
            .is_ok()
        );
        assert!(
            ok(
                &[("host", "[::1]:8765"), ("origin", "http://[::1]:8765")],
                &local
            )
            .is_ok()
        );
        let e = ok(
            &[
                ("host", "127.0.0.1:8765"),
                ("origin", "http://evil.example.com"),
            ],
            &local,
        )
        .unwrap_err();
        assert_eq!(
            e,
            OriginRefusal::ForeignOrigin {
                origin: "http://evil.example.com".into(),
                own: "http://127.0.0.1:8765".into()
            }
        );
        let text = e.to_string();
        assert!(
            text.contains("`http://evil.example.com`") && text.contains("http://127.0.0.1:8765"),
            "{text}"
        );
        assert!(ok(&[("host", "127.0.0.1:8766")], &local).is_err());
        assert!(ok(&[("host", "evil.example.com:8765")], &local).is_err());
        assert!(ok(&[("host", "127.0.0.1")], &local).is_err());
        assert_eq!(ok(&[], &local), Err(OriginRefusal::NoHost));
        // Off loopback the host is any name of this machine; the origin must match it.
        let any: SocketAddr = "0.0.0.0:8765".parse().unwrap();
        assert!(
            ok(
                &[("host", "lab-pc:8765"), ("origin", "http://lab-pc:8765")],
                &any
            )
            .is_ok()
        );
        assert!(
            ok(
                &[
                    ("host", "lab-pc:8765"),
                    ("origin", "http://evil.example.com")
                ],
                &any
            )
            .is_err()
        );
        // The page's own requests carry no Origin check.
        assert!(
            check_origin(
                &headers(&[("host", "127.0.0.1:8765"), ("origin", "null")]),
                &local,
                false
            )
            .is_ok()
        );
    }

    #[test]
    fn a_token_must_resist_guessing() {
        assert!(check_token(&new_token()).is_ok());
        assert!(check_token("q7Vx-2mK_9pLr.Tz").is_ok());
        for bad in [
            "",
            "x",
            "0123456789abcde",
            "abababababababababab",
            "0123456789abcdef gh",
        ] {
            assert!(check_token(bad).is_err(), "{bad:?}");
        }
    }
}
