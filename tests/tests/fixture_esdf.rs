//! The committed ESDF table must be exactly what the builder makes from the
//! committed room file, so the fixture cannot silently rot, and it must keep
//! the builder's promise: no more than 1 mm of clearance that is not there.

use std::path::{Path, PathBuf};

use controller::EsdfView;
use fixtures::esdf_build::{CLEARANCE_TOLERANCE, build_room_esdf, check_table, dense_sample};
use fixtures::room::load_room;

const REGENERATE: &str =
    "cargo run --release -p tuner -- esdf build --room fixtures/room.toml --out fixtures/room.esdf";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ lives inside the workspace")
        .to_owned()
}

#[test]
fn committed_table_is_the_build_of_the_committed_room() {
    let root = workspace_root();
    let room = load_room(&root.join("fixtures/room.toml")).unwrap();
    let rebuilt = build_room_esdf(&room).unwrap().table_bytes().unwrap();
    let table_path = root.join("fixtures/room.esdf");
    let committed = std::fs::read(&table_path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}; create it with `{REGENERATE}`",
            table_path.display()
        )
    });
    if let Err(e) = EsdfView::from_bytes(&committed) {
        panic!("fixtures/room.esdf does not decode ({e}); regenerate it with `{REGENERATE}`");
    }
    // Not assert_eq!: printing two 4 MB buffers helps nobody.
    let first_difference = rebuilt
        .iter()
        .zip(&committed)
        .position(|(a, b)| a != b)
        .or((rebuilt.len() != committed.len()).then_some(rebuilt.len().min(committed.len())));
    assert!(
        first_difference.is_none(),
        "fixtures/room.esdf is stale: it differs from a fresh build of fixtures/room.toml \
         from byte {} on ({} vs {} bytes); regenerate it with `{REGENERATE}`",
        first_difference.unwrap_or(0),
        committed.len(),
        rebuilt.len()
    );
}

#[test]
fn embedded_table_is_the_committed_file_and_never_overstates_clearance() {
    let committed = std::fs::read(workspace_root().join("fixtures/room.esdf")).unwrap();
    assert_eq!(fixtures::DEFAULT_ESDF_TABLE, committed.as_slice());
    // A view straight on the `static`: no copy, no alignment assumptions.
    let view: EsdfView<'static> = fixtures::default_esdf();
    let room = fixtures::default_room();
    let points = dense_sample(&room, 100_000, 0xE5DF);
    let check = check_table(&room, &points, CLEARANCE_TOLERANCE, |p| {
        view.distance(&(*p).into())
    });
    assert_eq!(
        check.over_tolerance,
        0,
        "the embedded table claims up to {:.3} mm of clearance that is not there, at {:?}; \
         regenerate it with `{REGENERATE}`",
        check.worst_excess * 1e3,
        check.worst_point
    );
}
