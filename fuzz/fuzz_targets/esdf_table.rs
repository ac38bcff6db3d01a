//! ESDF tables (`controller::esdf`): `parse_header`, `EsdfView::from_bytes`,
//! the queries `distance`, `distance_gradient` and `distance_hessian`, and
//! the layers `EsdfLayers::build` / `check` / `distance_hessian` made from an
//! accepted table.
//!
//! The first byte chooses how the rest becomes a table file:
//! - `0`: the bytes as they are (header, length and checksum all fuzzed);
//! - `1`: the same with the CRC-32 trailer recomputed, so that the value
//!   checks and the queries are reached;
//! - otherwise: a header from the input with small dimensions (1 to 8 voxels
//!   per axis), the values from the input, the exact length and a correct
//!   trailer: the geometry and the values are fuzzed, not the framing.
//!
//! Then the table is queried at points derived from the input (finite,
//! non-finite, inside and far outside the grid) and at the corners of the
//! grid.
//!
//! Properties: nothing panics; `parse_header` accepts whatever `from_bytes`
//! accepts, with the same header; for an accepted table every query returns
//! a finite distance, gradient and Hessian (non-finite points give
//! `INVALID_QUERY_DISTANCE`), `distance` and `distance_gradient` agree with
//! `distance_hessian`, every voxel inside the grid reads back finite, and
//! layers built for a robot whose spheres sit inside the table check against
//! it and answer finite values.
#![no_main]

use controller::esdf::{
    EsdfHeader, HEADER_LEN, INVALID_QUERY_DISTANCE, MAGIC, TRAILER_LEN, parse_header,
};
use controller::{EsdfLayers, EsdfView};
use libfuzzer_sys::fuzz_target;
use mpc_fuzz::Cursor;
use nalgebra::{Matrix3, Vector3};

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn finite33(m: &Matrix3<f64>) -> bool {
    m.iter().all(|x| x.is_finite())
}

/// A framed table built from the fuzzer's header and value bytes.
fn framed(cursor: &mut Cursor<'_>) -> Vec<u8> {
    let dims = [0, 1, 2].map(|_| u32::from(cursor.u8() % 8) + 1);
    let header = EsdfHeader {
        dims,
        origin: cursor.f64x3(),
        voxel_size: cursor.f64(),
    };
    let count = dims.iter().map(|&d| d as usize).product::<usize>();
    let mut bytes = header.encode().to_vec();
    let values = cursor.take(4 * count);
    // Short of values: repeat what there is (or zeros), keeping every value
    // the fuzzer wrote.
    for i in 0..4 * count {
        bytes.push(if values.is_empty() {
            0
        } else {
            values[i % values.len()]
        });
    }
    let crc = crc32fast::hash(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

fn check_query(view: &EsdfView<'_>, p: &Vector3<f64>) {
    let (d2, g2) = view.distance_gradient(p);
    assert!(d2.is_finite() && finite3(&g2), "{p:?}: {d2} {g2:?}");
    assert_eq!(view.distance(p).to_bits(), d2.to_bits(), "{p:?}");
    let (d, g, h) = view.distance_hessian(p);
    assert!(
        d.is_finite() && finite3(&g) && finite33(&h),
        "{p:?}: {d} {g:?} {h:?}"
    );
    // The Hessian scales with 1/h², the gradient with 1/h: where the
    // Hessian overflows (1/h² itself, for h below about 1e-154, or the
    // values times 1/h²; `parse_header` accepts any finite h > 0),
    // `distance_hessian` gives the invalid answer while `distance_gradient`
    // still gives a value, although the documentation says both give the
    // same value and gradient (fuzz/artifacts-found/esdf_table/). Otherwise
    // they agree bit for bit.
    if d == INVALID_QUERY_DISTANCE && d2 != INVALID_QUERY_DISTANCE {
        let h = view.header().voxel_size;
        let inv2 = (h * h).recip();
        let [nx, ny, nz] = view.header().dims.map(|n| n as usize);
        let mut largest = 0.0f64;
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    largest = largest.max(view.voxel(ix, iy, iz).unwrap_or(0.0).abs());
                }
            }
        }
        assert!(
            !inv2.is_finite() || largest * inv2 > 1e300,
            "{p:?}: the Hessian query is invalid, h = {h}, largest |value| {largest}"
        );
    } else {
        assert_eq!(d.to_bits(), d2.to_bits(), "{p:?}");
        assert_eq!(g.map(f64::to_bits), g2.map(f64::to_bits), "{p:?}");
    }
    if !p.iter().all(|x| x.is_finite()) {
        assert_eq!(d2, INVALID_QUERY_DISTANCE);
        assert_eq!(g2, Vector3::zeros());
    }
    let _ = view.covers(p);
}

fn check_layers(view: &EsdfView<'_>, cursor: &mut Cursor<'_>, points: &[Vector3<f64>]) {
    // The default robot with its spheres moved to heights inside the table
    // (fractions of its z extent chosen by the input), a few per height.
    let header = *view.header();
    let mut robot = mpc_fuzz::default_robot().model.clone();
    let z_span = f64::from(header.dims[2] - 1) * header.voxel_size;
    for sphere in robot.spheres.iter_mut() {
        let fraction = f64::from(cursor.u8() % 5) / 4.0;
        sphere.offset[2] = header.origin[2] + fraction * z_span;
    }
    let needed = EsdfLayers::required_len(view, &robot);
    if needed > 1 << 16 {
        return;
    }
    let mut buffer = vec![0.0f32; needed];
    let Ok(layers) = EsdfLayers::build(view, &robot, &mut buffer) else {
        return;
    };
    assert!(layers.check(view, &robot).is_ok());
    for (i, p) in points.iter().enumerate() {
        let sphere = i % (robot.spheres.len() + 1); // one past the end is unknown
        let (d, g, h) = layers.distance_hessian(sphere, p);
        assert!(
            d.is_finite() && finite3(&g) && finite33(&h),
            "layer {sphere} {p:?}: {d}"
        );
        if sphere == robot.spheres.len() || !(p.x.is_finite() && p.y.is_finite()) {
            assert_eq!(d, INVALID_QUERY_DISTANCE, "layer {sphere} {p:?}");
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let mut cursor = Cursor::new(data);
    let mode = cursor.u8();
    let table: Vec<u8> = match mode {
        0 => cursor.rest().to_vec(),
        1 => {
            let mut bytes = cursor.rest().to_vec();
            if bytes.len() >= TRAILER_LEN {
                let content = bytes.len() - TRAILER_LEN;
                let crc = crc32fast::hash(&bytes[..content]);
                bytes[content..].copy_from_slice(&crc.to_le_bytes());
            }
            bytes
        }
        _ => framed(&mut cursor),
    };
    if mode < 2 {
        // The raw modes use every byte for the table.
        cursor = Cursor::new(&[]);
    }
    let header = parse_header(&table);
    let view = EsdfView::from_bytes(&table);
    let Ok(view) = view else {
        return;
    };
    assert_eq!(header.as_ref().ok(), Some(view.header()));
    assert!(table.len() >= HEADER_LEN + TRAILER_LEN && table[..8] == MAGIC);
    let h = *view.header();
    assert_eq!(h.file_len(), Some(table.len()));

    let [nx, ny, nz] = h.dims.map(|d| d as usize);
    if nx * ny * nz <= 4096 {
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    let v = view.voxel(ix, iy, iz);
                    assert!(v.is_some_and(f64::is_finite), "voxel {ix} {iy} {iz}: {v:?}");
                }
            }
        }
    }
    assert_eq!(view.voxel(nx, 0, 0), None);
    assert_eq!(view.voxel(0, ny, 0), None);
    assert_eq!(view.voxel(0, 0, nz), None);

    let (lo, hi) = h.centre_bounds();
    let mut points: Vec<Vector3<f64>> = vec![
        Vector3::from(lo),
        Vector3::from(hi),
        (Vector3::from(lo) + Vector3::from(hi)) * 0.5,
        Vector3::new(f64::NAN, lo[1], lo[2]),
        Vector3::new(lo[0], f64::INFINITY, lo[2]),
        Vector3::new(lo[0], lo[1], f64::NEG_INFINITY),
        Vector3::new(f64::MAX, f64::MIN, f64::MAX),
        Vector3::new(-1e300, 1e300, 0.0),
    ];
    // Points from the input: offsets in voxels from the origin, or absolute.
    for _ in 0..16 {
        if cursor.is_empty() {
            break;
        }
        let absolute = cursor.u8() & 1 == 1;
        let raw = Vector3::from(cursor.f64x3());
        points.push(if absolute {
            raw
        } else {
            Vector3::from(h.origin) + raw * h.voxel_size
        });
    }
    for p in &points {
        check_query(&view, p);
    }
    check_layers(&view, &mut cursor, &points);
});
