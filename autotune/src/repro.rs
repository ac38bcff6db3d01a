//! What a validation report records so that it can be reproduced: the
//! hashes of every input file, the machine, the build and the commands.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The SHA-256 of some bytes, as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// One hashed input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FileHash {
    /// What the file is for, e.g. `robot fixture`.
    pub role: String,
    /// Where it was read from (`embedded fixtures/robot.toml` for the
    /// built-in defaults).
    pub source: String,
    /// SHA-256 of its bytes.
    pub sha256: String,
    /// Its size in bytes.
    pub bytes: usize,
}

impl FileHash {
    /// Hashes bytes already in memory.
    pub fn of_bytes(role: &str, source: &str, bytes: &[u8]) -> FileHash {
        FileHash {
            role: role.to_owned(),
            source: source.to_owned(),
            sha256: sha256_hex(bytes),
            bytes: bytes.len(),
        }
    }

    /// Reads and hashes a file.
    pub fn of_file(role: &str, path: &Path) -> std::io::Result<FileHash> {
        let bytes = std::fs::read(path)?;
        Ok(FileHash::of_bytes(
            role,
            &path.display().to_string(),
            &bytes,
        ))
    }
}

/// A named seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Seed {
    /// What it seeds.
    pub name: String,
    /// The value.
    pub value: u64,
}

/// The machine, build and inputs of a validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reproducibility {
    /// Version of the tuner crate.
    pub tuner_version: String,
    /// `release` or `debug` (from `debug_assertions` of this build).
    pub build_profile: String,
    /// `git rev-parse HEAD` of the source tree this program was built from,
    /// read when the validation ran.
    pub git_commit: Option<String>,
    /// Whether that tree had uncommitted changes (`git status --porcelain`).
    pub git_dirty: Option<bool>,
    /// `model name` of `/proc/cpuinfo`.
    pub cpu_model: Option<String>,
    /// Logical CPUs in `/proc/cpuinfo`.
    pub logical_cpus: Option<usize>,
    /// Distinct (physical id, core id) pairs in `/proc/cpuinfo`.
    pub physical_cores: Option<usize>,
    /// CPUs this process may use.
    pub available_parallelism: usize,
    /// Operating system and kernel release.
    pub os: String,
    /// The seeds that determine the inputs.
    pub seeds: Vec<Seed>,
    /// Hashes of the fixtures, movement set and node programs.
    pub files: Vec<FileHash>,
    /// Commands that reproduce this report, in order.
    pub commands: Vec<String>,
    /// What is not reproduced bit for bit, and why.
    pub notes: Vec<String>,
    /// The 1-minute load average (`/proc/loadavg`) when the rollouts
    /// started and when they ended: above the CPU count, other work shared
    /// the cores, and times and deadline misses read high.
    #[serde(default)]
    pub load_average: Option<[f64; 2]>,
    /// CPUs that processes other than this run (and its nodes) kept busy
    /// on average while the rollouts ran ([`CpuSample::other_work_since`]).
    /// Unlike the load average it does not count the run's own nodes, nor
    /// the work that ended just before (a study's tuning run).
    #[serde(default)]
    pub other_work_cpus: Option<f64>,
}

/// A reading of the machine's busy CPU time and of this process's own
/// (itself and the children it has waited for, such as stopped nodes).
#[derive(Clone, Copy, Debug)]
pub struct CpuSample {
    machine_busy_s: f64,
    own_s: f64,
    at: std::time::Instant,
}

impl CpuSample {
    /// Reads `/proc/stat` and `getrusage`; `None` where either is missing.
    pub fn now() -> Option<CpuSample> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let fields: Vec<f64> = stat
            .lines()
            .find(|l| l.starts_with("cpu "))?
            .split_whitespace()
            .skip(1)
            .map(|v| v.parse().ok())
            .collect::<Option<_>>()?;
        // user nice system idle iowait irq softirq steal: all but idle and
        // iowait are busy.
        let busy_ticks: f64 = fields
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != 3 && *k != 4 && *k < 8)
            .map(|(_, v)| v)
            .sum();
        // SAFETY: sysconf has no preconditions.
        let ticks_per_s = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        if ticks_per_s <= 0 {
            return None;
        }
        let own_s = [libc::RUSAGE_SELF, libc::RUSAGE_CHILDREN]
            .into_iter()
            .map(|who| {
                // SAFETY: getrusage writes the struct we own.
                let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
                let ok = unsafe { libc::getrusage(who, &mut usage) } == 0;
                let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
                ok.then(|| seconds(usage.ru_utime) + seconds(usage.ru_stime))
            })
            .sum::<Option<f64>>()?;
        Some(CpuSample {
            machine_busy_s: busy_ticks / ticks_per_s as f64,
            own_s,
            at: std::time::Instant::now(),
        })
    }

    /// The CPUs other processes kept busy on average since this sample:
    /// the machine's busy time less this process's own, over the wall
    /// time. Children still running are not yet counted as own, so take
    /// the later sample after the nodes have stopped.
    pub fn other_work_since(&self) -> Option<f64> {
        let now = CpuSample::now()?;
        let wall = now.at.duration_since(self.at).as_secs_f64();
        (wall > 0.0).then(|| {
            ((now.machine_busy_s - self.machine_busy_s) - (now.own_s - self.own_s)).max(0.0) / wall
        })
    }
}

/// The 1-minute load average of this machine, if `/proc/loadavg` says.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The build profile of this program.
pub fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    }
}

/// CPU model, logical CPUs and physical cores from `/proc/cpuinfo` text.
pub fn parse_cpuinfo(text: &str) -> (Option<String>, Option<usize>, Option<usize>) {
    let mut model = None;
    let mut logical = 0;
    let mut cores = std::collections::BTreeSet::new();
    let mut physical_id = None;
    for line in text.lines() {
        let Some((key, value)) = line.split_once(':') else {
            continue;
        };
        let (key, value) = (key.trim(), value.trim());
        match key {
            "processor" => logical += 1,
            "model name" if model.is_none() => model = Some(value.to_owned()),
            "physical id" => physical_id = Some(value.to_owned()),
            "core id" => {
                cores.insert((physical_id.clone(), value.to_owned()));
            }
            _ => {}
        }
    }
    (
        model,
        (logical > 0).then_some(logical),
        (!cores.is_empty()).then_some(cores.len()),
    )
}

fn git(args: &[&str]) -> Option<String> {
    // The source tree this binary was built from; absent when the program
    // was copied elsewhere or git is not installed.
    let dir = env!("CARGO_MANIFEST_DIR");
    let output = std::process::Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    output
        .status
        .success()
        .then(|| String::from_utf8_lossy(&output.stdout).trim().to_owned())
}

/// Gathers the machine and build facts; `seeds`, `files`, `commands` and
/// `notes` are the caller's.
pub fn gather(
    seeds: Vec<Seed>,
    files: Vec<FileHash>,
    commands: Vec<String>,
    notes: Vec<String>,
) -> Reproducibility {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let (cpu_model, logical_cpus, physical_cores) = parse_cpuinfo(&cpuinfo);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_owned())
        .unwrap_or_default();
    let git_commit = git(&["rev-parse", "HEAD"]).filter(|s| !s.is_empty());
    let git_dirty = git_commit
        .as_ref()
        .and_then(|_| git(&["status", "--porcelain", "--untracked-files=no"]))
        .map(|s| !s.is_empty());
    Reproducibility {
        tuner_version: env!("CARGO_PKG_VERSION").to_owned(),
        build_profile: build_profile().to_owned(),
        git_commit,
        git_dirty,
        cpu_model,
        logical_cpus,
        physical_cores,
        available_parallelism: std::thread::available_parallelism().map_or(1, usize::from),
        os: format!("{} {kernel}", std::env::consts::OS)
            .trim()
            .to_owned(),
        seeds,
        files,
        commands,
        notes,
        load_average: None,
        other_work_cpus: None,
    }
}

/// Quotes a command-line word for a POSIX shell when it needs it.
pub fn shell_word(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c));
    if plain {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_abc_is_the_fips_180_example() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn cpuinfo_counts_threads_and_cores() {
        let text = "processor\t: 0\nmodel name\t: Example CPU @ 2.70GHz\nphysical id\t: 0\ncore id\t: 0\n\n\
                    processor\t: 1\nmodel name\t: Example CPU @ 2.70GHz\nphysical id\t: 0\ncore id\t: 0\n\n\
                    processor\t: 2\nmodel name\t: Example CPU @ 2.70GHz\nphysical id\t: 0\ncore id\t: 1\n";
        let (model, logical, cores) = parse_cpuinfo(text);
        assert_eq!(model.as_deref(), Some("Example CPU @ 2.70GHz"));
        assert_eq!((logical, cores), (Some(3), Some(2)));
        assert_eq!(parse_cpuinfo(""), (None, None, None));
    }

    #[test]
    fn shell_words_are_quoted_only_when_needed() {
        assert_eq!(shell_word("--out"), "--out");
        assert_eq!(shell_word("Np=21,Nc=5"), "Np=21,Nc=5");
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
        assert_eq!(shell_word(""), "''");
    }
}
