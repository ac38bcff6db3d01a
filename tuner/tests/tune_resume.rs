//! Crash safety of `tuner tune`: the process (nodes included) is killed
//! mid-run and resumed; a history cut mid-line is recovered.

mod tune_support;

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use autotune::tuning::{EvaluationLine, read_history};
use tune_support::{history_lines, node_dir};

fn tune_command(out: &Path, budget: usize) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_tuner"));
    command
        .arg("tune")
        .arg("--out")
        .arg(out)
        .arg("--node-dir")
        .arg(node_dir())
        .args(["--budget", &budget.to_string()])
        .args(["--movement-count", "2", "--movement-duration", "3"])
        .args(["--human-count", "1", "--selection-count", "1"])
        .args([
            "--movement-seed",
            "5",
            "--initial-points",
            "3",
            "--seed",
            "11",
        ])
        .args(["--no-pin", "--quiet"]);
    command
}

fn evaluations(path: &Path) -> Vec<EvaluationLine> {
    read_history(path).unwrap().evaluations
}

fn assert_complete(history: &[EvaluationLine], total: usize) {
    assert_eq!(history.len(), total);
    for (i, line) in history.iter().enumerate() {
        assert_eq!(line.index, i, "evaluation lost or repeated");
        for earlier in &history[..i] {
            assert_ne!(earlier.xi, line.xi, "evaluation {i} repeats a ξ");
        }
    }
}

#[test]
fn a_killed_run_resumes_without_repeating_or_losing_an_evaluation() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let history = out.join("history.jsonl");
    let budget = 10;
    // Its own process group, so the kill takes the nodes with it, as a
    // crash or a power cut would.
    let mut child = tune_command(&out, budget)
        .process_group(0)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    // Header plus three evaluations, then kill.
    while history_lines(&history).len() < 4 {
        assert!(started.elapsed() < Duration::from_secs(120), "no progress");
        assert!(child.try_wait().unwrap().is_none(), "tuner exited early");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) on the process group this test created.
    let killed = unsafe { libc_kill(-(child.id() as i32), 9) };
    assert_eq!(killed, 0);
    child.wait().unwrap();

    let before = evaluations(&history);
    assert!(
        before.len() >= 3 && before.len() < 1 + budget,
        "{}",
        before.len()
    );
    let status = tune_command(&out, budget)
        .arg("--resume")
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    // Measured t_C: the run says how busy the rest of the machine was.
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(
        stdout.contains("machine load: other processes kept")
            && stdout.contains("CPUs busy on average during the run"),
        "{stdout}"
    );
    let after = evaluations(&history);
    assert_complete(&after, 1 + budget);
    // What was recorded before the kill is kept as it was.
    assert_eq!(&after[..before.len()], &before[..]);
    let result: autotune::tuning::TuneResult =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    assert_eq!(result.evaluations, 1 + budget);
}

#[test]
fn a_history_cut_mid_line_keeps_every_complete_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let history = out.join("history.jsonl");
    let run = tune_command(&out, 3).output().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let complete = evaluations(&history);
    assert_eq!(complete.len(), 4);

    // Cut the last evaluation in the middle, as a crash during the write would.
    let text = std::fs::read(&history).unwrap();
    let last_start = text[..text.len() - 1]
        .iter()
        .rposition(|&b| b == b'\n')
        .unwrap()
        + 1;
    let cut = last_start + (text.len() - last_start) / 2;
    std::fs::write(&history, &text[..cut]).unwrap();
    let recovered = read_history(&history).unwrap();
    assert_eq!(recovered.evaluations, complete[..3]);
    let dropped = recovered.dropped.expect("the cut line is reported");
    assert!(dropped.contains("line 5"), "{dropped}");
    assert_eq!(recovered.valid_len, last_start as u64);

    let resumed = tune_command(&out, 3).arg("--resume").output().unwrap();
    let stderr = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{stderr}");
    assert!(stderr.contains("dropped"), "{stderr}");
    let after = evaluations(&history);
    assert_complete(&after, 4);
    assert_eq!(after[..3], complete[..3]);
    // The re-run evaluation proposes the same ξ: proposals depend on the
    // seed and the history alone.
    assert_eq!(after[3].xi, complete[3].xi);
}

#[test]
fn damage_before_the_last_line_is_an_error_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let history = out.join("history.jsonl");
    let run = tune_command(&out, 2).output().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mut lines = history_lines(&history);
    lines[2].truncate(10);
    std::fs::write(&history, lines.join("\n") + "\n").unwrap();
    let e = read_history(&history).unwrap_err().to_string();
    assert!(e.contains("line 3"), "{e}");
    let before = std::fs::read(&history).unwrap();
    let resumed = tune_command(&out, 2).arg("--resume").output().unwrap();
    assert!(!resumed.status.success());
    assert!(String::from_utf8_lossy(&resumed.stderr).contains("line 3"));
    assert_eq!(
        std::fs::read(&history).unwrap(),
        before,
        "nothing rewritten"
    );
}

unsafe extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, signal: i32) -> i32;
}
