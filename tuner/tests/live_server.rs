//! `tuner live` as a page sees it, over its WebSocket, with the real nodes:
//! access control, refused input, and a page that stalls or closes bringing
//! the robot to rest within the acceleration limits (up to the controller's
//! own obstacle avoidance, a drift of a few mm/s).

mod live_support;

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use live_support::{connect, message, next_of, start};
use tokio_tungstenite::tungstenite::Message;

/// The status code of `GET path`.
fn get_status(addr: &str, path: &str) -> u16 {
    let mut stream = std::net::TcpStream::connect(addr).unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    response
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

fn triple(value: &serde_json::Value) -> [f64; 3] {
    std::array::from_fn(|i| value[i].as_f64().unwrap())
}

#[test]
fn off_loopback_every_request_needs_the_printed_token() {
    let live = start("0.0.0.0:0", &[]);
    let token = live.token.clone().expect("a token is printed off loopback");
    assert_eq!(token.len(), 32);
    assert_eq!(get_status(&live.addr, "/"), 403);
    assert_eq!(get_status(&live.addr, "/api/stats"), 403);
    assert_eq!(get_status(&live.addr, "/ws"), 403);
    assert_eq!(get_status(&live.addr, "/?token=wrong"), 403);
    assert_eq!(get_status(&live.addr, &format!("/?token={token}")), 200);
    assert_eq!(
        get_status(&live.addr, &format!("/api/stats?token={token}")),
        200
    );
    // On loopback, no token is asked for.
    let local = start("127.0.0.1:0", &[]);
    assert!(local.token.is_none());
    assert_eq!(get_status(&local.addr, "/"), 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_refused_and_a_stalled_or_closed_page_brings_the_robot_to_rest() {
    let live = start("127.0.0.1:0", &[]);
    let robot = fixtures::default_robot();
    let mut driver = connect(&live).await;
    let mut observer = connect(&live).await;
    let scene = next_of(&mut observer, "scene", Duration::from_secs(5)).await;
    assert_eq!(scene["linear_speed_max"], 0.2);

    // Beyond the joystick's limits, or not a message at all: refused, named.
    driver
        .send(message(
            serde_json::json!({"type": "input", "vx": 5.0, "vy": 0.0, "omega": 0.0}),
        ))
        .await
        .unwrap();
    let notice = next_of(&mut driver, "notice", Duration::from_secs(5)).await;
    assert!(
        notice["text"].as_str().unwrap().contains("joystick limits"),
        "{notice}"
    );
    driver
        .send(Message::Text("{\"type\": \"teleport\"}".into()))
        .await
        .unwrap();
    let notice = next_of(&mut driver, "notice", Duration::from_secs(5)).await;
    assert!(
        notice["text"].as_str().unwrap().contains("refused"),
        "{notice}"
    );
    driver
        .send(message(
            serde_json::json!({"type": "drive", "controller": "custom", "params": "Np=2000"}),
        ))
        .await
        .unwrap();
    let notice = next_of(&mut driver, "notice", Duration::from_secs(5)).await;
    assert!(notice["text"].as_str().unwrap().contains("Np"), "{notice}");

    // Drive at full speed, then let the page stall (socket open, no input),
    // then close it: each time the reference drops to zero within the
    // stall limit and the robot stops within its acceleration limits.
    driver
        .send(message(
            serde_json::json!({"type": "drive", "controller": "base"}),
        ))
        .await
        .unwrap();
    let limits = robot.model.limits;
    let ts = robot.model.sample_time;
    for close in [false, true] {
        let push = Instant::now();
        while push.elapsed() < Duration::from_millis(1500) {
            driver
                .send(message(
                    serde_json::json!({"type": "input", "vx": 0.2, "vy": 0.0, "omega": 0.0}),
                ))
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // States queued while idle come first: wait for one that moves.
        let pushed = Instant::now();
        loop {
            let state = next_of(&mut observer, "state", Duration::from_secs(1)).await;
            if triple(&state["reference"]) == [0.2, 0.0, 0.0] {
                break;
            }
            assert!(
                pushed.elapsed() < Duration::from_secs(3),
                "never moving: {state}"
            );
        }
        // Skip what queued up meanwhile: the release is timed from now.
        while let Ok(Some(_)) =
            tokio::time::timeout(Duration::from_millis(1), observer.next()).await
        {}
        let released = Instant::now();
        if close {
            driver.close(None).await.unwrap();
        }
        let mut zero_after = None;
        let mut previous: Option<[f64; 3]> = None;
        let mut at_rest = None;
        while released.elapsed() < Duration::from_secs(4) {
            let state = next_of(&mut observer, "state", Duration::from_secs(1)).await;
            if !state["moving"].as_bool().unwrap() {
                continue;
            }
            if zero_after.is_none() && triple(&state["reference"]) == [0.0; 3] {
                zero_after = Some(released.elapsed());
            }
            let q_dot = triple(&state["q_dot"]);
            if let Some(p) = previous {
                for j in 0..3 {
                    let acceleration = (q_dot[j] - p[j]).abs() / ts;
                    assert!(
                        acceleration <= limits.acceleration_max[j] * (1.0 + 1e-6) + 1e-9,
                        "joint {j}: {acceleration} > {}",
                        limits.acceleration_max[j]
                    );
                }
            }
            previous = Some(q_dot);
            // Released, the robot stops within its acceleration limits; what
            // remains is the controller's own obstacle avoidance, a drift of
            // a few mm/s away from the nearest obstacle (docs/LIVE.md).
            let v = triple(&state["ee_velocity"]);
            if zero_after.is_some() && v[0].hypot(v[1]) < 0.01 && v[2].abs() < 0.01 {
                at_rest = Some(released.elapsed());
                break;
            }
        }
        let zero_after = zero_after.expect("the reference dropped to zero");
        assert!(zero_after < Duration::from_millis(450), "{zero_after:?}");
        let at_rest = at_rest.unwrap_or_else(|| panic!("not at rest: q̇ {previous:?}"));
        // 0.2 m/s at the joints' acceleration limits takes under 0.5 s.
        assert!(at_rest < zero_after + Duration::from_secs(1), "{at_rest:?}");
    }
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
    assert_eq!(stats["refused_inputs"], 1, "{stats}");
    assert!(stats["input_stalls"].as_u64().unwrap() >= 2, "{stats}");
    assert!(stats["samples"].as_u64().unwrap() > 40, "{stats}");
}
