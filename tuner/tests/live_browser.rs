//! `tuner live` in a real browser: headless Chromium (Debian's `chromium`,
//! driven through `chromedriver`) opens the page the program serves, drives
//! the robot with real key presses, and runs two trials of a study. The
//! test checks that the robot moved the way the keys asked, that the page
//! switches free driving to a point of a front, that each trial's
//! files were written, that its joystick trace imports as a movement set,
//! and that `tuner live-report` of the two trials renders.
//!
//! `.ci/run` installs Chromium and ChromeDriver; without them the test fails
//! under CI (`CI` set) and is skipped elsewhere, saying so. With
//! `LIVE_SCREENSHOTS=DIR` (an absolute path) it saves the page's screenshots there (the ones in
//! docs/LIVE.md).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod front_support;

use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::{Client, ClientBuilder, Locator};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// WebDriver's code for the right arrow key.
const ARROW_RIGHT: char = '\u{e014}';

/// Kills a child process when dropped.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        // SIGTERM first, so `tuner live` ends its nodes itself.
        // SAFETY: signals a child process this test started.
        unsafe {
            libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM);
        }
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn browser_available() -> bool {
    let present = Path::new(CHROMIUM).is_file() && Path::new(CHROMEDRIVER).is_file();
    if !present {
        assert!(
            std::env::var_os("CI").is_none(),
            "{CHROMIUM} and {CHROMEDRIVER} are needed (.ci/run installs the Debian packages \
             chromium and chromium-driver)"
        );
        eprintln!("skipped: {CHROMIUM} or {CHROMEDRIVER} is not installed");
    }
    present
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A study plan of one goal 0.25 m to the right of the start, so that
/// holding the right arrow reaches it within a few seconds.
const PLAN: &str = r#"
seed = 3
time_limit_s = 6.0
[[goal]]
name = "right"
start_q = [3.0, 0.3, -0.6]
target = [6.35, 4.44]
radius = 0.08
"#;

/// Starts `tuner live` with the study in `folder` and the front of the
/// run `front`; returns it and the URL it printed.
fn start_live(folder: &Path, plan: &Path, front: &Path) -> (Guard, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .args(["live", "--bind", "127.0.0.1:0", "--study", "--plan"])
        .arg(plan)
        .arg("--out")
        .arg(folder)
        .arg("--front")
        .arg(front)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let guard = Guard(child);
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines.next().expect("tuner live printed its URL").unwrap();
        if let Some(url) = line.strip_prefix("live: open ") {
            break url.to_owned();
        }
    };
    // Keep draining its output so it never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (guard, url)
}

async fn text(client: &Client, id: &str) -> String {
    client
        .find(Locator::Id(id))
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

async fn wait_for(client: &Client, id: &str, want: &str, timeout: Duration) {
    let start = Instant::now();
    loop {
        let got = text(client, id).await;
        if got.contains(want) {
            return;
        }
        assert!(
            start.elapsed() < timeout,
            "#{id} shows {got:?}, not {want:?}, after {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The isocentre's (x, y) as the page shows it.
async fn isocentre(client: &Client) -> [f64; 2] {
    let ee = client.find(Locator::Id("ee")).await.unwrap();
    let read = |v: Option<String>| v.unwrap().parse::<f64>().unwrap();
    [
        read(ee.attr("data-x").await.unwrap()),
        read(ee.attr("data-y").await.unwrap()),
    ]
}

async fn click(client: &Client, id: &str) {
    client
        .find(Locator::Id(id))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

async fn key(client: &Client, action: KeyAction) {
    let actions = KeyActions::new("keyboard".into()).then(action);
    client.perform_actions(actions).await.unwrap();
}

async fn screenshot(client: &Client, name: &str) {
    if let Some(dir) = std::env::var_os("LIVE_SCREENSHOTS") {
        let png = client.screenshot().await.unwrap();
        std::fs::write(PathBuf::from(dir).join(name), png).unwrap();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_browser_drives_the_robot_and_records_two_trials() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.toml");
    std::fs::write(&plan, PLAN).unwrap();
    let folder = dir.path().join("study");
    let front = dir.path().join("front-run");
    std::fs::create_dir(&front).unwrap();
    front_support::write_front(&front);
    let (_live, url) = start_live(&folder, &plan, &front);

    let port = free_port();
    let _driver = Guard(
        Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let profile = dir.path().join("chromium-profile");
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({
            "binary": CHROMIUM,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync",
                "--window-size=1400,1350",
                format!("--user-data-dir={}", profile.display()),
            ],
        }),
    );
    let connector = hyper_util::client::legacy::connect::HttpConnector::new();
    let webdriver = format!("http://127.0.0.1:{port}");
    let start = Instant::now();
    let client = loop {
        match ClientBuilder::new(connector.clone())
            .capabilities(caps.clone())
            .connect(&webdriver)
            .await
        {
            Ok(client) => break client,
            Err(e) => {
                assert!(
                    start.elapsed() < Duration::from_secs(20),
                    "chromedriver: {e}"
                );
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        }
    };
    client.goto(&url).await.unwrap();
    wait_for(&client, "connection", "connected", Duration::from_secs(10)).await;
    wait_for(&client, "mode", "idle", Duration::from_secs(5)).await;

    // Free driving with the base ξ: two seconds of the right arrow move the
    // isocentre along +x, and hardly along y.
    click(&client, "drive-base").await;
    wait_for(&client, "mode", "drive", Duration::from_secs(5)).await;
    wait_for(&client, "controller", "base", Duration::from_secs(5)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let before = isocentre(&client).await;
    key(&client, KeyAction::Down { value: ARROW_RIGHT }).await;
    tokio::time::sleep(Duration::from_millis(2000)).await;
    wait_for(
        &client,
        "reference",
        "0.200, 0.000, 0.000",
        Duration::from_secs(1),
    )
    .await;
    screenshot(&client, "live-drive.png").await;
    key(&client, KeyAction::Up { value: ARROW_RIGHT }).await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let after = isocentre(&client).await;
    let (dx, dy) = (after[0] - before[0], after[1] - before[1]);
    assert!(
        dx > 0.15 && dx < 0.5 && dy.abs() < 0.05,
        "moved {dx:.3}, {dy:.3}"
    );
    wait_for(
        &client,
        "reference",
        "0.000, 0.000, 0.000",
        Duration::from_secs(1),
    )
    .await;

    // The front's points are offered by their values; choosing one drives
    // it, and the key still moves the robot.
    let options = client
        .find_all(Locator::Css("#front-point option"))
        .await
        .unwrap();
    assert_eq!(options.len(), 3);
    assert!(
        options[2]
            .text()
            .await
            .unwrap()
            .starts_with("point 2: performance J 0.9000"),
        "{:?}",
        options[2].text().await
    );
    options[2].click().await.unwrap();
    click(&client, "drive-front").await;
    wait_for(
        &client,
        "controller",
        "front point 2",
        Duration::from_secs(5),
    )
    .await;
    let before = isocentre(&client).await;
    key(&client, KeyAction::Down { value: ARROW_RIGHT }).await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    key(&client, KeyAction::Up { value: ARROW_RIGHT }).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = isocentre(&client).await;
    assert!(
        after[0] - before[0] > 0.05,
        "front point 2 moved {:.3} along x",
        after[0] - before[0]
    );

    // The study: a participant, then the first trial, driven to its goal.
    click(&client, "stop").await;
    wait_for(&client, "mode", "idle", Duration::from_secs(5)).await;
    let participant = client.find(Locator::Id("participant")).await.unwrap();
    participant.send_keys("P01").await.unwrap();
    click(&client, "set-participant").await;
    wait_for(
        &client,
        "progress",
        "P01: 0 of 2 trials done",
        Duration::from_secs(5),
    )
    .await;
    click(&client, "start-trial").await;
    wait_for(&client, "mode", "trial", Duration::from_secs(5)).await;
    let label = text(&client, "trial-label").await;
    assert!(
        label == "Controller A" || label == "Controller B",
        "{label}"
    );
    // The controller's name never shows during a trial.
    let controller = text(&client, "controller").await;
    assert!(controller == "A" || controller == "B", "{controller}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    screenshot(&client, "live-trial.png").await;
    key(&client, KeyAction::Down { value: ARROW_RIGHT }).await;
    wait_for(&client, "mode", "idle", Duration::from_secs(8)).await;
    key(&client, KeyAction::Up { value: ARROW_RIGHT }).await;
    wait_for(
        &client,
        "progress",
        "1 of 2 trials done",
        Duration::from_secs(5),
    )
    .await;
    wait_for(
        &client,
        "progress",
        "reached the goal",
        Duration::from_secs(1),
    )
    .await;

    // The second trial, left alone, ends at the time limit.
    click(&client, "start-trial").await;
    wait_for(&client, "mode", "trial", Duration::from_secs(5)).await;
    wait_for(&client, "mode", "idle", Duration::from_secs(12)).await;
    wait_for(
        &client,
        "progress",
        "2 of 2 trials done",
        Duration::from_secs(5),
    )
    .await;
    wait_for(
        &client,
        "progress",
        "ran out of time",
        Duration::from_secs(1),
    )
    .await;
    let fps: f64 = client
        .find(Locator::Id("fps"))
        .await
        .unwrap()
        .attr("data-value")
        .await
        .unwrap()
        .unwrap()
        .parse()
        .unwrap();
    assert!(fps > 5.0, "{fps} frames/s");
    screenshot(&client, "live-study.png").await;

    // The study report of the two trials renders in the same browser.
    let status = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .arg("live-report")
        .arg(&folder)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let report = folder.join("report.html");
    client
        .goto(&format!("file://{}", report.display()))
        .await
        .unwrap();
    let body = client
        .find(Locator::Css("body"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        body.contains("Table IV"),
        "{}",
        &body[..body.len().min(400)]
    );
    let figures = client.find_all(Locator::Css("svg, img")).await.unwrap();
    assert!(!figures.is_empty(), "the report shows Fig. 7");
    screenshot(&client, "live-report.png").await;
    client.close().await.unwrap();

    // Both trials' files: the record, the log, the joystick trace.
    let trials = live_study::user_study::read_trials(&folder).unwrap();
    assert_eq!(trials.len(), 2, "{trials:?}");
    let (first_dir, first) = &trials[0];
    assert_eq!(first.outcome, live_study::user_study::TrialOutcome::Reached);
    assert!(
        first.time_to_goal_s.is_some_and(|t| t > 0.5 && t < 6.0),
        "{first:?}"
    );
    assert_eq!(
        trials[1].1.outcome,
        live_study::user_study::TrialOutcome::TimeLimit
    );
    assert_ne!(first.label, trials[1].1.label);
    assert_ne!(first.role, trials[1].1.role);
    for (dir, _) in &trials {
        for file in ["trial.json", "log.csv", "joystick.csv"] {
            assert!(dir.join(file).is_file(), "{}", dir.join(file).display());
        }
    }
    let log = std::fs::read_to_string(first_dir.join("log.csv")).unwrap();
    assert!(log.starts_with("t,q1,q2,q3,"), "{}", &log[..40]);
    let joystick = std::fs::read_to_string(first_dir.join("joystick.csv")).unwrap();
    assert!(joystick.starts_with("t,vx,vy,omega\n"));
    assert!(
        joystick.lines().skip(1).any(|l| l.contains(",0.2,0,0")),
        "{joystick}"
    );

    // The recorded input joins a movement set as `tuner movements import` makes it.
    let set = dir.path().join("recorded.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_tuner"))
        .args([
            "movements",
            "import",
            "--initial-q",
            "3.0,0.3,-0.6",
            "--out",
        ])
        .arg(&set)
        .arg(first_dir.join("joystick.csv"))
        .arg(trials[1].0.join("joystick.csv"))
        .status()
        .unwrap();
    assert!(status.success());
    let movements =
        autotune::movements::load(&set, &fixtures::default_robot(), &fixtures::default_room())
            .unwrap();
    assert_eq!(movements.len(), 2);
    assert!(
        movements[0]
            .segments
            .iter()
            .any(|s| s.velocity == [0.2, 0.0, 0.0])
    );
}
