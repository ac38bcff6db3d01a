//! Real-time figures of `tuner live`: the real program with its real nodes
//! at the robot's Ts, driven over its WebSocket as a page drives it, for
//! `LIVE_MINUTES` minutes (default 10). The input steps through right,
//! rest, left, rest, up, rest, down, rest and turns, holding each for a
//! seeded random 1-2 s (so that changes fall at every phase of the plant's
//! 50 ms tick, as a person's do), with a heartbeat every 20 ms, like the
//! page's. Prints the samples played, the deadline
//! misses, the failed solves and the latency from an input change reaching
//! the server to the command that answers the first state carrying it.
//!
//! Build the programs first: `cargo build --release -p tuner -p shm-bridge`,
//! then `cargo bench -p benches --bench live_session`.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::SinkExt;
use tokio_tungstenite::tungstenite::Message;

fn stats(addr: &str) -> serde_json::Value {
    let mut stream = std::net::TcpStream::connect(addr).expect("the live server answers");
    write!(
        stream,
        "GET /api/stats HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let body = response.split("\r\n\r\n").nth(1).unwrap_or_default();
    serde_json::from_str(body).expect("stats are JSON")
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    // `cargo bench` passes `--bench`; this harness takes no arguments.
    let minutes: f64 = std::env::var("LIVE_MINUTES")
        .ok()
        .and_then(|m| m.parse().ok())
        .unwrap_or(10.0);
    let tuner = shm_bridge::driver::find_binary("tuner")
        .expect("build the programs first: cargo build --release -p tuner -p shm-bridge");
    let mut child = Command::new(&tuner)
        .args(["live", "--bind", "127.0.0.1:0"])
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
    std::thread::spawn(move || for _ in lines {});
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_owned();
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let send = |value: serde_json::Value| Message::Text(value.to_string().into());
    socket
        .send(send(
            serde_json::json!({"type": "drive", "controller": "base"}),
        ))
        .await
        .unwrap();
    // Drain what the server sends, so its queue never fills.
    let (mut sink, mut stream) = futures_util::StreamExt::split(socket);
    tokio::spawn(
        async move { while futures_util::StreamExt::next(&mut stream).await.is_some() {} },
    );
    let pattern: [[f64; 3]; 10] = [
        [0.2, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [-0.2, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, -0.1, 0.0],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.3],
        [0.0, 0.0, -0.3],
    ];
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let start = Instant::now();
    let duration = Duration::from_secs_f64(minutes * 60.0);
    let mut heartbeat = tokio::time::interval(Duration::from_millis(20));
    let mut step = 0;
    let mut next_change = start + Duration::from_secs_f64(rng.random_range(1.0..2.0));
    while start.elapsed() < duration {
        // Between heartbeats, so that a change is sent when it is due.
        let now = Instant::now();
        if now >= next_change {
            step = (step + 1) % pattern.len();
            next_change = now + Duration::from_secs_f64(rng.random_range(1.0..2.0));
        } else {
            tokio::select! {
                _ = heartbeat.tick() => {}
                () = tokio::time::sleep_until(next_change.into()) => continue,
            }
        }
        let [vx, vy, omega] = pattern[step];
        sink.send(send(
            serde_json::json!({"type": "input", "vx": vx, "vy": vy, "omega": omega}),
        ))
        .await
        .unwrap();
    }
    let elapsed = start.elapsed().as_secs_f64();
    let s = stats(&addr);
    // SAFETY: signals the child this harness started; SIGTERM lets it end its nodes.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
    }
    let _ = child.wait();
    let field = |name: &str| s.get(name).cloned().unwrap_or(serde_json::Value::Null);
    println!("live session: {elapsed:.0} s of driving with the base ξ (Ts = 50 ms)");
    println!(
        "samples {}, deadline misses {}, failed solves {}, input stalls {}",
        field("samples"),
        field("deadline_misses"),
        field("failed_solves"),
        field("input_stalls")
    );
    println!(
        "input change to answering command: median {} ms, p99 {} ms, max {} ms (n = {})",
        field("latency_median_ms"),
        field("latency_p99_ms"),
        field("latency_max_ms"),
        field("latency_samples")
    );
}
