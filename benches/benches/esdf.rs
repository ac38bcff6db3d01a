//! ESDF benchmarks: the controller's per-sphere lookup (distance and
//! gradient by quadratic B-spline interpolation on the borrowed table) and the
//! builder's exact distance transform of the default room.
//!
//! Run with `cargo bench -p benches --bench esdf`. The lookup groups report
//! time per lookup through `Throughput::Elements`.

use std::hint::black_box;

use controller::EsdfView;
use controller::kinematics::SphereKinematics;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use fixtures::esdf_build::build_room_esdf;
use fixtures::robot::default_robot;
use fixtures::room::default_room;

fn lookups(c: &mut Criterion) {
    let table = build_room_esdf(&default_room())
        .and_then(|built| built.table_bytes())
        .expect("the default room builds");
    let view = EsdfView::from_bytes(&table).expect("the builder writes valid tables");
    let robot = default_robot().model;
    let limits = &robot.limits;
    // Mid-range joints: a typical pose with spheres spread over the room.
    let q = std::array::from_fn(|i| 0.5 * (limits.position_min[i] + limits.position_max[i]));
    let spheres = SphereKinematics::new(&robot, &q);
    let centres = &spheres.centres[..spheres.count];

    // Many configurations across the joint ranges, so that the table reads
    // are not all in the cache lines of one pose.
    let mut spread = Vec::new();
    for step in 0..64 {
        let t = f64::from(step) / 63.0;
        let q = std::array::from_fn(|i| {
            let phase = (t * (i as f64 + 1.0) * 2.3).fract();
            limits.position_min[i] + phase * (limits.position_max[i] - limits.position_min[i])
        });
        let s = SphereKinematics::new(&robot, &q);
        spread.extend_from_slice(&s.centres[..s.count]);
    }

    // Sums every output so the optimizer cannot drop any lookup.
    let lookup_all = |view: &EsdfView<'_>, points: &[_]| -> f64 {
        points
            .iter()
            .map(|p| {
                let (d, g) = view.distance_gradient(p);
                d + g.x + g.y + g.z
            })
            .sum()
    };
    let mut group = c.benchmark_group("esdf_lookup");
    group.throughput(Throughput::Elements(centres.len() as u64));
    group.bench_function("distance_gradient/one_pose", |b| {
        b.iter(|| lookup_all(&view, black_box(centres)))
    });
    group.throughput(Throughput::Elements(spread.len() as u64));
    group.bench_function("distance_gradient/64_poses", |b| {
        b.iter(|| lookup_all(&view, black_box(&spread)))
    });
    group.finish();
}

fn builds(c: &mut Criterion) {
    let mut group = c.benchmark_group("esdf_build");
    group.sample_size(10);
    for voxel_size in [0.05, 0.10] {
        let mut room = default_room();
        room.voxel_size = voxel_size;
        group.bench_with_input(
            BenchmarkId::new("default_room", format!("{:.0}cm", voxel_size * 100.0)),
            &room,
            |b, room| b.iter(|| build_room_esdf(black_box(room)).expect("the room builds")),
        );
    }
    group.finish();
}

criterion_group!(benches, lookups, builds);
criterion_main!(benches);
