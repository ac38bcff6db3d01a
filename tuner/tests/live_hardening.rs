//! `tuner live` under faults, with the real program, the real nodes over
//! shared memory and a real WebSocket client: a study folder has one
//! owner; a trial whose folder exists, or that cannot be written, is never
//! lost and the page and the terminal say so; a WebSocket from another
//! origin is refused; a guessable token is refused; a node killed with
//! SIGKILL is restarted and the next movement runs.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod live_support;

use futures_util::SinkExt;
use live_support::{Socket, next_where};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

/// `tuner live`, ended with SIGTERM when dropped; its stderr is collected.
struct Live {
    child: Child,
    addr: String,
    stderr: Arc<Mutex<String>>,
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Live {
    fn stop(&mut self) {
        // SAFETY: signals a child process this test started.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        let _ = self.child.wait();
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// Whether the program's stderr says `text` within 20 s: the line is
    /// written by another thread than the one that answered the page, and
    /// read from the pipe by this test's reader thread.
    fn stderr_says(&self, text: &str) -> bool {
        let start = std::time::Instant::now();
        while start.elapsed() < std::time::Duration::from_secs(20) {
            if self.stderr().contains(text) {
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        false
    }

    /// The pids of this process's children named `name`.
    fn node_pids(&self, name: &str) -> Vec<i32> {
        let mut pids = Vec::new();
        let tasks = format!("/proc/{}/task", self.child.id());
        for task in std::fs::read_dir(tasks).unwrap().flatten() {
            let children =
                std::fs::read_to_string(task.path().join("children")).unwrap_or_default();
            for pid in children.split_whitespace() {
                let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
                if comm.trim() == name {
                    pids.push(pid.parse().unwrap());
                }
            }
        }
        pids
    }
}

fn tuner(args: &[&str], folder_args: &[&Path]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_tuner"));
    command.args(args);
    for path in folder_args {
        command.arg(path);
    }
    command
}

/// Starts `tuner live` and waits for its URL.
fn start(mut command: Command) -> Live {
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = Arc::new(Mutex::new(String::new()));
    let sink = stderr.clone();
    let mut pipe = BufReader::new(child.stderr.take().unwrap());
    std::thread::spawn(move || {
        let mut line = String::new();
        while pipe.read_line(&mut line).is_ok_and(|n| n > 0) {
            sink.lock().unwrap().push_str(&line);
            line.clear();
        }
    });
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let url = loop {
        match lines.next() {
            Some(Ok(line)) => {
                if let Some(url) = line.strip_prefix("live: open ") {
                    break url.to_owned();
                }
            }
            _ => {
                let _ = child.wait();
                panic!("tuner live printed no URL: {}", stderr.lock().unwrap());
            }
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let host = url.trim_start_matches("http://").split('/').next().unwrap();
    let port = host.rsplit_once(':').unwrap().1;
    Live {
        child,
        addr: format!("127.0.0.1:{port}"),
        stderr,
    }
}

/// A plan of one goal far from its start, with a short time limit, so a
/// trial left alone ends within 1.5 s.
const PLAN: &str = r#"
seed = 3
time_limit_s = 1.5
[[goal]]
name = "right"
start_q = [3.0, 0.3, -0.6]
target = [6.35, 4.44]
radius = 0.02
"#;

fn start_study(dir: &Path) -> Live {
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let folder = dir.join("study");
    let mut command = tuner(&["live", "--bind", "127.0.0.1:0", "--study", "--plan"], &[]);
    command.arg(&plan).arg("--out").arg(&folder);
    start(command)
}

async fn connect(live: &Live) -> Socket {
    tokio_tungstenite::connect_async(format!("ws://{}/ws", live.addr))
        .await
        .unwrap()
        .0
}

async fn send(socket: &mut Socket, value: serde_json::Value) {
    socket
        .send(Message::Text(value.to_string().into()))
        .await
        .unwrap();
}

fn notice_contains(text: &'static str) -> impl Fn(&serde_json::Value) -> bool {
    move |v| v["text"].as_str().is_some_and(|t| t.contains(text))
}

/// Runs P's next trial to its time limit; returns the notice about it.
async fn run_trial(socket: &mut Socket, participant: &str, expect: &'static str) -> String {
    send(
        socket,
        serde_json::json!({"type": "participant", "id": participant}),
    )
    .await;
    send(socket, serde_json::json!({"type": "start_trial"})).await;
    let notice = next_where(
        socket,
        "notice",
        Duration::from_secs(20),
        notice_contains(expect),
    )
    .await;
    notice["text"].as_str().unwrap().to_owned()
}

/// Drives with the base ξ at +x until a state shows the robot moving with
/// that reference: the session and its nodes work.
async fn drive_moves(socket: &mut Socket) {
    send(
        socket,
        serde_json::json!({"type": "drive", "controller": "base"}),
    )
    .await;
    let start = Instant::now();
    loop {
        send(
            socket,
            serde_json::json!({"type": "input", "vx": 0.2, "vy": 0.0, "omega": 0.0}),
        )
        .await;
        let state = next_where(socket, "state", Duration::from_secs(10), |_| true).await;
        let v = state["ee_velocity"][0].as_f64().unwrap();
        if state["moving"] == true && state["reference"][0] == 0.2 && v > 0.05 {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the robot does not move: {state}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    send(
        socket,
        serde_json::json!({"type": "input", "vx": 0.0, "vy": 0.0, "omega": 0.0}),
    )
    .await;
    send(socket, serde_json::json!({"type": "idle"})).await;
}

fn first_trial_dir(folder: &Path, participant: &str) -> std::path::PathBuf {
    let plan = live_study::user_study::parse_plan(
        PLAN,
        Path::new("plan.toml"),
        &fixtures::default_robot(),
        &fixtures::default_room(),
    )
    .unwrap();
    let slot = &live_study::user_study::participant_schedule(&plan, participant)[0];
    folder.join("trials").join(participant).join(format!(
        "00-{}-{}",
        plan.goal_slug(slot.goal),
        slot.label
    ))
}

#[test]
fn a_second_live_study_on_one_folder_is_refused_naming_the_owner() {
    let dir = tempfile::tempdir().unwrap();
    let first = start_study(dir.path());
    let plan = dir.path().join("plan.toml");
    let folder = dir.path().join("study");
    let second = tuner(&["live", "--bind", "127.0.0.1:0", "--study", "--plan"], &[])
        .arg(&plan)
        .arg("--out")
        .arg(&folder)
        .output()
        .unwrap();
    assert!(!second.status.success());
    let e = String::from_utf8_lossy(&second.stderr);
    assert!(e.contains(&folder.display().to_string()), "{e}");
    assert!(
        e.contains(&format!("tuner process {} is writing", first.child.id())),
        "{e}"
    );
    assert!(e.contains("choose another --out"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trial_whose_folder_exists_is_saved_beside_it_and_the_session_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("study");
    // What an interrupted write leaves: the trial's folder, no trial.json.
    let taken = first_trial_dir(&folder, "P01");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::write(taken.join("log.csv"), "t,q1\n").unwrap();
    let live = start_study(dir.path());
    let mut socket = connect(&live).await;
    let text = run_trial(&mut socket, "P01", "existed already").await;
    assert!(text.contains(&taken.display().to_string()), "{text}");
    // Kept as it was; the trial is beside it, complete.
    assert_eq!(
        std::fs::read_to_string(taken.join("log.csv")).unwrap(),
        "t,q1\n"
    );
    let trials = live_study::user_study::read_trials(&folder).unwrap();
    assert_eq!(trials.len(), 1, "{trials:?}");
    assert_eq!(
        trials[0].0.file_name().unwrap().to_string_lossy(),
        format!("{}.2", taken.file_name().unwrap().to_string_lossy())
    );
    for file in ["trial.json", "log.csv", "joystick.csv"] {
        assert!(trials[0].0.join(file).is_file(), "{file}");
    }
    assert!(live.stderr_says("existed already"), "{}", live.stderr());
    // The session still plays: the next trial, and free driving.
    run_trial(&mut socket, "P01", "saved in").await;
    assert_eq!(
        live_study::user_study::read_trials(&folder).unwrap().len(),
        2
    );
    drive_moves(&mut socket).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trial_that_cannot_be_written_is_kept_shown_and_saved_once_it_can_be() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("study");
    // A file where the participant's folder goes: every write fails.
    std::fs::create_dir_all(folder.join("trials")).unwrap();
    let blocker = folder.join("trials").join("P01");
    std::fs::write(&blocker, "in the way").unwrap();
    let mut live = start_study(dir.path());
    let mut socket = connect(&live).await;
    let text = run_trial(&mut socket, "P01", "NOT saved").await;
    assert!(text.contains("trials/P01"), "{text}");
    let status = next_where(&mut socket, "status", Duration::from_secs(5), |s| {
        s["problems"].as_array().is_some_and(|p| !p.is_empty())
    })
    .await;
    assert!(
        status["problems"][0]
            .as_str()
            .unwrap()
            .contains("NOT saved yet"),
        "{status}"
    );
    // Done, though not on disk: the participant's trial count says so.
    assert_eq!(status["trials_done"], 1, "{status}");
    assert!(live.stderr_says("NOT saved"), "{}", live.stderr());
    // The fault goes away: the retry saves it and the page clears.
    std::fs::remove_file(&blocker).unwrap();
    let text = next_where(
        &mut socket,
        "notice",
        Duration::from_secs(10),
        notice_contains("saved in"),
    )
    .await;
    assert!(text["text"].as_str().unwrap().contains("trial 1 of P01"));
    next_where(&mut socket, "status", Duration::from_secs(5), |s| {
        s["problems"].as_array().is_some_and(|p| p.is_empty())
    })
    .await;
    let trials = live_study::user_study::read_trials(&folder).unwrap();
    assert_eq!(trials.len(), 1, "{trials:?}");
    assert_eq!(trials[0].1.participant, "P01");

    // Still unwritable when the session ends: saved elsewhere, and named.
    let blocker = folder.join("trials").join("P02");
    std::fs::write(&blocker, "in the way").unwrap();
    run_trial(&mut socket, "P02", "NOT saved").await;
    drop(socket);
    live.stop();
    let stderr = live.stderr();
    let fallback = std::env::temp_dir().join(format!("tuner-live-unsaved-{}", live.child.id()));
    assert!(
        stderr.contains(&format!("saved in {}", fallback.display())),
        "{stderr}"
    );
    let rescued: Vec<_> = std::fs::read_dir(fallback.join("P02"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(rescued.len(), 1);
    assert!(rescued[0].path().join("trial.json").is_file());
    std::fs::remove_dir_all(&fallback).unwrap();
}

/// The status line and body of a WebSocket handshake sent with `headers`.
fn handshake(addr: &str, headers: &[(&str, &str)]) -> String {
    let mut stream = std::net::TcpStream::connect(addr).unwrap();
    let mut request = "GET /ws HTTP/1.1\r\nConnection: Upgrade\r\nUpgrade: websocket\r\n\
         Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
        .to_owned();
    for (name, value) in headers {
        request.push_str(&format!("{name}: {value}\r\n"));
    }
    request.push_str("\r\n");
    stream.write_all(request.as_bytes()).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut response = vec![0u8; 4096];
    let n = stream.read(&mut response).unwrap();
    String::from_utf8_lossy(&response[..n]).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_websocket_from_another_origin_is_refused() {
    let live = start(tuner(&["live", "--bind", "127.0.0.1:0"], &[]));
    let own = format!("http://{}", live.addr);
    // A real client, as a page of another site would open it.
    let mut request = format!("ws://{}/ws", live.addr)
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Origin", "http://evil.example.com".parse().unwrap());
    match tokio_tungstenite::connect_async(request).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            assert_eq!(response.status(), 403);
            let body = String::from_utf8_lossy(response.body().as_deref().unwrap_or_default())
                .into_owned();
            assert!(body.contains("http://evil.example.com"), "{body}");
            assert!(body.contains(&own), "{body}");
        }
        other => panic!("a cross-origin WebSocket was not refused: {other:?}"),
    }
    // A DNS name pointed at 127.0.0.1 (rebinding): its Origin matches its
    // Host, and the Host is refused.
    let rebound = handshake(
        &live.addr,
        &[
            ("Host", "evil.example.com:8765"),
            ("Origin", "http://evil.example.com:8765"),
        ],
    );
    assert!(rebound.starts_with("HTTP/1.1 403"), "{rebound}");
    assert!(
        rebound.contains("Host `evil.example.com:8765`"),
        "{rebound}"
    );
    let null = handshake(&live.addr, &[("Host", &live.addr), ("Origin", "null")]);
    assert!(null.starts_with("HTTP/1.1 403"), "{null}");
    // The served origin, and a client that is no browser (no Origin), connect.
    for origin in [Some(own.as_str()), None] {
        let mut headers = vec![("Host", live.addr.as_str())];
        headers.extend(origin.map(|o| ("Origin", o)));
        let ok = handshake(&live.addr, &headers);
        assert!(ok.starts_with("HTTP/1.1 101"), "{origin:?}: {ok}");
    }
    let localhost = live.addr.replace("127.0.0.1", "localhost");
    let ok = handshake(
        &live.addr,
        &[
            ("Host", &localhost),
            ("Origin", &format!("http://{localhost}")),
        ],
    );
    assert!(ok.starts_with("HTTP/1.1 101"), "{ok}");
    // The refused connection drove nothing; a good one works.
    let mut socket = connect(&live).await;
    next_where(&mut socket, "scene", Duration::from_secs(5), |_| true).await;
}

#[test]
fn off_loopback_a_guessable_token_is_refused() {
    for (token, problem) in [
        ("", "0 characters is too short"),
        ("x", "1 characters is too short"),
        ("0123456789abcde", "15 characters is too short"),
        ("aaaaaaaaaaaaaaaaaaaa", "only 1 different characters"),
        ("0123456789abcdef&x=1", "the character '&'"),
    ] {
        let out = tuner(&["live", "--bind", "0.0.0.0:0", "--token", token], &[])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{token:?} accepted");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(e.contains(problem), "{token:?}: {e}");
        assert!(e.contains("--token") && e.contains("at least 16"), "{e}");
    }
    // 16 random URL-safe characters are enough; the page needs them.
    let token = "q7Vx-2mK_9pLr.Tz";
    let live = start(tuner(
        &["live", "--bind", "0.0.0.0:0", "--token", token],
        &[],
    ));
    let status = |query: &str| {
        let mut stream = std::net::TcpStream::connect(&live.addr).unwrap();
        write!(
            stream,
            "GET /{query} HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
            live.addr
        )
        .unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        response.split_whitespace().nth(1).unwrap().to_owned()
    };
    assert_eq!(status(""), "403");
    assert_eq!(status(&format!("?token={token}")), "200");
}

/// Kills `node` of a driving session with SIGKILL mid-movement; the
/// session says it restarted the pair and the next movement runs.
async fn survives_a_killed(node: &str) {
    let live = start(tuner(&["live", "--bind", "127.0.0.1:0"], &[]));
    let mut socket = connect(&live).await;
    drive_moves(&mut socket).await;
    send(
        &mut socket,
        serde_json::json!({"type": "drive", "controller": "base"}),
    )
    .await;
    next_where(&mut socket, "state", Duration::from_secs(10), |s| {
        s["moving"] == true
    })
    .await;
    let pids = live.node_pids(node);
    assert_eq!(pids.len(), 1, "{node}: {pids:?}");
    // SAFETY: signals a grandchild process this test started.
    unsafe {
        libc::kill(pids[0], libc::SIGKILL);
    }
    let notice = next_where(
        &mut socket,
        "notice",
        Duration::from_secs(30),
        notice_contains("were restarted"),
    )
    .await;
    assert!(
        notice["text"]
            .as_str()
            .unwrap()
            .starts_with(&format!("{node} (")),
        "{notice}"
    );
    let restarted = live.node_pids(node);
    assert_eq!(restarted.len(), 1, "{node}: {restarted:?}");
    assert_ne!(restarted[0], pids[0]);
    assert!(live.stderr_says("were restarted"), "{}", live.stderr());
    drive_moves(&mut socket).await;
    let stats: serde_json::Value = {
        let mut stream = std::net::TcpStream::connect(&live.addr).unwrap();
        write!(
            stream,
            "GET /api/stats HTTP/1.1\r\nHost: {}\r\nConnection: close\r\n\r\n",
            live.addr
        )
        .unwrap();
        let mut response = String::new();
        stream.read_to_string(&mut response).unwrap();
        serde_json::from_str(response.split("\r\n\r\n").nth(1).unwrap()).unwrap()
    };
    assert_eq!(stats["node_restarts"], 1, "{stats}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_session_survives_a_killed_controller_node() {
    survives_a_killed("controller-node").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_session_survives_a_killed_plant_node() {
    survives_a_killed("plant-node").await;
}
