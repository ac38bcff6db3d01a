//! `tuner live --front RUN`: free driving switches among the points of a
//! multi-objective run's front, and `--study --compare I,J` compares two of
//! them blinded. The real `tuner live` with its real nodes over shared
//! memory, spoken to over its WebSocket as the page does.

use std::process::Command;
use std::time::{Duration, Instant};

mod front_support;
mod live_support;

use front_support::{front_xis, write_front};
use futures_util::SinkExt;
use live_support::{connect, message, next_where};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn free_driving_switches_among_the_points_of_a_front() {
    let run = tempfile::tempdir().unwrap();
    write_front(run.path());
    let live = live_support::start("127.0.0.1:0", &["--front", run.path().to_str().unwrap()]);
    let mut socket = connect(&live).await;
    let scene = next_where(&mut socket, "scene", Duration::from_secs(10), |_| true).await;
    let labels: Vec<&str> = scene["front"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["label"].as_str().unwrap())
        .collect();
    assert_eq!(labels.len(), 3, "{scene}");
    assert!(
        labels[1].starts_with("point 1: performance J 0.9500, closest approach (m) 0.1500"),
        "{labels:?}"
    );

    // Switch among the points while driving: each switch is the status's
    // controller, and the robot goes on answering the input.
    for point in [2, 0, 1] {
        socket
            .send(message(
                serde_json::json!({"type": "drive", "controller": "front", "point": point}),
            ))
            .await
            .unwrap();
        let wanted = format!("front point {point}");
        next_where(&mut socket, "status", Duration::from_secs(20), |s| {
            s["mode"] == "drive" && s["controller"] == wanted.as_str()
        })
        .await;
        let push = Instant::now();
        let start = next_where(&mut socket, "state", Duration::from_secs(5), |_| true).await;
        while push.elapsed() < Duration::from_millis(800) {
            socket
                .send(message(
                    serde_json::json!({"type": "input", "vx": 0.1, "vy": 0.0, "omega": 0.0}),
                ))
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let moved = next_where(&mut socket, "state", Duration::from_secs(5), |s| {
            s["q"][0].as_f64() != start["q"][0].as_f64()
        })
        .await;
        assert_ne!(moved["q"][0], start["q"][0], "point {point}: {moved}");
    }

    // A point the front does not have is refused, naming the front's size.
    socket
        .send(message(
            serde_json::json!({"type": "drive", "controller": "front", "point": 7}),
        ))
        .await
        .unwrap();
    let notice = next_where(&mut socket, "notice", Duration::from_secs(5), |_| true).await;
    assert!(
        notice["text"]
            .as_str()
            .unwrap()
            .contains("front point 7 is not one of this front's 3 points"),
        "{notice}"
    );
}

#[test]
fn a_study_compares_two_front_points_and_refuses_points_the_front_lacks() {
    let run = tempfile::tempdir().unwrap();
    write_front(run.path());
    let run_text = run.path().to_str().unwrap();
    let studies = tempfile::tempdir().unwrap();
    let folder = studies.path().join("study");
    let folder_text = folder.to_str().unwrap();
    {
        let _live = live_support::start(
            "127.0.0.1:0",
            &[
                "--study",
                "--front",
                run_text,
                "--compare",
                "0,2",
                "--out",
                folder_text,
            ],
        );
    }
    let manifest = live_study::user_study::read_manifest(&folder).unwrap();
    let [first, _, third] = front_xis();
    assert_eq!(manifest.controllers.base, first);
    assert_eq!(manifest.controllers.tuned, third);
    assert!(
        manifest
            .controllers
            .base_source
            .starts_with("front point 0:")
            && manifest
                .controllers
                .tuned_source
                .starts_with("front point 2:")
            && manifest.controllers.tuned_source.contains(run_text),
        "{:?}",
        manifest.controllers
    );

    for (compare, why) in [
        ("0,5", "point 5 is not on the front"),
        ("1,1", "the same point"),
        ("1", "1 numbers where two are needed"),
        ("a,b", "give two point numbers"),
    ] {
        let output = Command::new(env!("CARGO_BIN_EXE_tuner"))
            .args([
                "live",
                "--bind",
                "127.0.0.1:0",
                "--study",
                "--front",
                run_text,
            ])
            .args(["--compare", compare, "--out"])
            .arg(studies.path().join(format!("refused-{compare}")))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "--compare {compare}: {stderr}");
        assert!(
            stderr.contains(&format!("--compare {compare}: ")) && stderr.contains(why),
            "--compare {compare}: {stderr}"
        );
    }

    // A folder without a front says what writes one.
    let empty = tempfile::tempdir().unwrap();
    let output = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .args(["live", "--bind", "127.0.0.1:0", "--front"])
        .arg(empty.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success() && stderr.contains("--front") && stderr.contains("--objectives"),
        "{stderr}"
    );
}
