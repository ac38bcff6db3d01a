//! `tuner esdf build` and `tuner esdf info`.

use std::io::Write;
use std::path::{Path, PathBuf};

use clap::Subcommand;
use controller::esdf::{FORMAT_VERSION, TRAILER_LEN};
use controller::{EsdfError, EsdfView};
use fixtures::error::FixtureError;
use fixtures::esdf_build::{EsdfBuildError, TableStats, build_room_esdf, write_table_atomic};
use fixtures::room::{RoomSpec, default_room, load_room};

/// Label of the embedded room in messages.
const EMBEDDED_ROOM: &str = "room.toml (embedded)";

/// The `esdf` subcommands.
#[derive(Debug, Subcommand)]
pub enum EsdfCommand {
    /// Voxelize a room, compute its signed distance table and write it.
    Build {
        /// Room file; the embedded default room when absent.
        #[arg(long, value_name = "FILE")]
        room: Option<PathBuf>,
        /// Table file to write (replaced atomically).
        #[arg(long, value_name = "FILE", default_value = "fixtures/room.esdf")]
        out: PathBuf,
        /// Voxel edge in metres, instead of the room file's.
        #[arg(long, value_name = "M")]
        voxel_size: Option<f64>,
        /// Also write occupancy.npy and distance.npy, shape (nz, ny, nx), here.
        #[arg(long, value_name = "DIR")]
        npy: Option<PathBuf>,
    },
    /// Decode and validate a table; print its header and statistics.
    Info {
        /// The table file.
        file: PathBuf,
    },
}

/// Why an `esdf` subcommand failed; every message names its file.
#[derive(Debug, thiserror::Error)]
pub enum EsdfCliError {
    /// The room file could not be loaded, or the voxel size does not fit it.
    #[error(transparent)]
    Room(#[from] FixtureError),
    /// The room loaded but its table could not be built.
    #[error("{room}: {source}")]
    Build {
        /// The room's file or label.
        room: String,
        /// What went wrong.
        #[source]
        source: EsdfBuildError,
    },
    /// Writing an output failed; the error names the file.
    #[error(transparent)]
    Write(EsdfBuildError),
    /// The table file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The table file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The table file is not a valid table.
    #[error("{}: {error}", path.display())]
    Decode {
        /// The table file.
        path: PathBuf,
        /// What the reader rejected.
        error: EsdfError,
    },
}

/// Runs an `esdf` subcommand, writing its report to `out`.
pub fn run(command: EsdfCommand, out: &mut dyn Write) -> Result<(), EsdfCliError> {
    match command {
        EsdfCommand::Build {
            room,
            out: table_path,
            voxel_size,
            npy,
        } => build(
            room.as_deref(),
            &table_path,
            voxel_size,
            npy.as_deref(),
            out,
        ),
        EsdfCommand::Info { file } => info(&file, out),
    }
}

/// Loads the room (or the embedded one) and applies a voxel size override,
/// re-validating so that a size that does not divide the room is an error
/// naming the file. Returns the room and its label for messages.
fn load(room: Option<&Path>, voxel_size: Option<f64>) -> Result<(RoomSpec, String), FixtureError> {
    let (mut spec, mut label) = match room {
        Some(path) => (load_room(path)?, path.display().to_string()),
        None => (default_room(), EMBEDDED_ROOM.to_owned()),
    };
    if let Some(h) = voxel_size {
        spec.voxel_size = h;
        label = format!("{label} with --voxel-size {h}");
        spec.validate(&label)?;
    }
    Ok((spec, label))
}

fn build(
    room: Option<&Path>,
    table_path: &Path,
    voxel_size: Option<f64>,
    npy: Option<&Path>,
    out: &mut dyn Write,
) -> Result<(), EsdfCliError> {
    let (spec, label) = load(room, voxel_size)?;
    let build_error = |source| EsdfCliError::Build {
        room: label.clone(),
        source,
    };
    let built = build_room_esdf(&spec).map_err(build_error)?;
    let bytes = built.table_bytes().map_err(build_error)?;
    write_table_atomic(table_path, &bytes).map_err(EsdfCliError::Write)?;
    // The report is informational: a closed stdout must not fail the build.
    let _ = writeln!(
        out,
        "built {} ({} bytes) from {label} in {:.1} ms",
        table_path.display(),
        bytes.len(),
        built.build_time.as_secs_f64() * 1e3
    );
    let _ = writeln!(out, "{}", built.stats());
    if let Some(dir) = npy {
        let paths = built.write_npy_files(dir).map_err(EsdfCliError::Write)?;
        for path in paths {
            let _ = writeln!(out, "wrote {}", path.display());
        }
    }
    Ok(())
}

fn info(path: &Path, out: &mut dyn Write) -> Result<(), EsdfCliError> {
    let bytes = std::fs::read(path).map_err(|source| EsdfCliError::Read {
        path: path.to_owned(),
        source,
    })?;
    let decode_error = |error| EsdfCliError::Decode {
        path: path.to_owned(),
        error,
    };
    let view = EsdfView::from_bytes(&bytes).map_err(decode_error)?;
    let trailer = bytes.len() - TRAILER_LEN;
    let crc = bytes
        .get(trailer..)
        .and_then(|b| <[u8; 4]>::try_from(b).ok())
        .map_or(0, u32::from_le_bytes);
    let o = view.header().origin;
    let _ = writeln!(
        out,
        "{}: ESDF table, format {FORMAT_VERSION}, f32 values, {} bytes, CRC-32 {crc:#010x} (valid)",
        path.display(),
        bytes.len()
    );
    let _ = writeln!(
        out,
        "origin      [{}, {}, {}] m (centre of voxel 0, 0, 0)",
        o[0], o[1], o[2]
    );
    let _ = writeln!(out, "{}", TableStats::from_view(&view));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, CliError, execute};
    use clap::Parser;

    fn run_args(args: &[&str]) -> (Result<(), CliError>, String) {
        let cli = Cli::try_parse_from(args).expect("valid arguments");
        let mut out = Vec::new();
        let result = execute(cli, &mut out);
        (result, String::from_utf8(out).unwrap())
    }

    #[test]
    fn build_then_info_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let table = dir.path().join("coarse.esdf");
        let npy = dir.path().join("npy");
        let (result, text) = run_args(&[
            "tuner",
            "esdf",
            "build",
            "--voxel-size",
            "0.2",
            "--out",
            table.to_str().unwrap(),
            "--npy",
            npy.to_str().unwrap(),
        ]);
        result.unwrap();
        assert!(text.contains("40 x 30 x 14"), "{text}");
        assert!(npy.join("distance.npy").is_file());
        assert!(npy.join("occupancy.npy").is_file());
        let (result, text) = run_args(&["tuner", "esdf", "info", table.to_str().unwrap()]);
        result.unwrap();
        assert!(text.contains("40 x 30 x 14"), "{text}");
        assert!(text.contains("voxel size  0.2 m"), "{text}");
    }

    #[test]
    fn a_voxel_size_that_does_not_divide_the_room_names_the_room() {
        let (result, _) = run_args(&["tuner", "esdf", "build", "--voxel-size", "0.07"]);
        let message = result.unwrap_err().to_string();
        assert!(message.contains(EMBEDDED_ROOM), "{message}");
        assert!(message.contains("voxel_size"), "{message}");
    }

    #[test]
    fn info_reports_the_typed_error_and_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("junk.esdf");
        std::fs::write(&path, b"definitely not a table").unwrap();
        let (result, _) = run_args(&["tuner", "esdf", "info", path.to_str().unwrap()]);
        let err = result.unwrap_err();
        assert!(
            matches!(
                &err,
                CliError::Esdf(EsdfCliError::Decode {
                    error: EsdfError::BadMagic,
                    ..
                })
            ),
            "{err}"
        );
        assert!(err.to_string().contains("junk.esdf"), "{err}");
        let missing = dir.path().join("missing.esdf");
        let (result, _) = run_args(&["tuner", "esdf", "info", missing.to_str().unwrap()]);
        let err = result.unwrap_err();
        assert!(
            matches!(&err, CliError::Esdf(EsdfCliError::Read { .. })),
            "{err}"
        );
        assert!(err.to_string().contains("missing.esdf"), "{err}");
    }

    #[test]
    fn info_refuses_a_table_with_a_non_finite_value() {
        use controller::esdf::{EsdfHeader, HEADER_LEN, checksum};
        let header = EsdfHeader {
            dims: [3, 2, 2],
            origin: [0.05, 0.05, 0.05],
            voxel_size: 0.1,
        };
        let dir = tempfile::tempdir().unwrap();
        for (name, value) in [("nan.esdf", f32::NAN), ("inf.esdf", f32::INFINITY)] {
            let mut bytes = header.encode().to_vec();
            for i in 0..12 {
                let v = if i == 7 { value } else { 0.1 * i as f32 };
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            let crc = checksum(&bytes);
            bytes.extend_from_slice(&crc.to_le_bytes());
            let path = dir.path().join(name);
            std::fs::write(&path, &bytes).unwrap();
            assert_eq!(bytes.len(), HEADER_LEN + 4 * 12 + 4);
            let (result, text) = run_args(&["tuner", "esdf", "info", path.to_str().unwrap()]);
            assert!(!text.contains("(valid)"), "{text}");
            let err = result.unwrap_err();
            assert!(
                matches!(
                    &err,
                    CliError::Esdf(EsdfCliError::Decode {
                        error: EsdfError::NonFiniteValue {
                            voxel: [1, 0, 1],
                            index: 7,
                            ..
                        },
                        ..
                    })
                ),
                "{err}"
            );
            let err = err.to_string();
            assert!(err.contains(name), "{err}");
            assert!(err.contains("voxel (1, 0, 1)"), "{err}");
            assert!(err.contains(&value.to_string()), "{err}");
        }
    }

    #[test]
    fn a_missing_room_file_is_named() {
        let (result, _) = run_args(&["tuner", "esdf", "build", "--room", "/nonexistent/room.toml"]);
        let message = result.unwrap_err().to_string();
        assert!(message.contains("/nonexistent/room.toml"), "{message}");
    }
}
