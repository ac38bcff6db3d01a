//! A borrowed view of a precomputed signed distance table (ESDF), with
//! trilinear interpolation and its analytic gradient.
//!
//! # Table format, version 1
//! All numbers little-endian. The table is built by the `fixtures` crate
//! (`tuner esdf build`) and read here without copying.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `b"MPCESDF\0"` |
//! | 8 | 4 | format version, `u32` = 1 |
//! | 12 | 4 | value type, `u32`: 1 = `f32` metres |
//! | 16 | 12 | dims `nx, ny, nz`, `u32` each, all ≥ 1 |
//! | 28 | 4 | reserved, `u32` = 0 |
//! | 32 | 24 | origin, `f64` ×3: the centre of voxel (0, 0, 0), metres |
//! | 56 | 8 | voxel edge length `h`, `f64`, metres |
//! | 64 | 4·nx·ny·nz | values, index `ix + nx·(iy + ny·iz)` |
//! | end − 4 | 4 | CRC-32 (IEEE) of every preceding byte |
//!
//! Values are sampled at voxel centres. They are the exact Euclidean distance
//! between voxel centres, shifted by half a voxel so that the zero level sits
//! on the voxel faces between occupied and free cells: a free voxel next to an
//! occupied one holds `+h/2`, an occupied voxel next to a free one `−h/2`.
//!
//! # Why trilinear on the borrowed table
//! The sphere heights are fixed, so one bilinear layer per sphere would save
//! half the loads. It would also copy `nx·ny` values per sphere (about 0.9 MB
//! for 12 spheres on the default room) into the controller's memory, which an
//! embedded target cannot spare, and it would tie the table to one robot. The
//! trilinear lookup reads eight values straight from flash or the caller's
//! buffer instead; see `benches/benches/esdf.rs` for its cost.

use nalgebra::Vector3;

/// First bytes of every table file.
pub const MAGIC: [u8; 8] = *b"MPCESDF\0";
/// The format version this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// Value type code for little-endian `f32` metres.
pub const VALUE_TYPE_F32: u32 = 1;
/// Header length in bytes; values start here.
pub const HEADER_LEN: usize = 64;
/// Trailer length in bytes (the checksum).
pub const TRAILER_LEN: usize = 4;
/// Distance returned for a query that is not a finite point, or lies so far
/// out that the distance is not finite: deep inside an obstacle, so that any
/// caller treats it as a collision.
pub const INVALID_QUERY_DISTANCE: f64 = -1.0e6;

/// Geometry of a table: dimensions, origin and voxel size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EsdfHeader {
    /// Number of voxels along x, y, z.
    pub dims: [u32; 3],
    /// Centre of voxel (0, 0, 0), metres.
    pub origin: [f64; 3],
    /// Voxel edge length, metres.
    pub voxel_size: f64,
}

impl EsdfHeader {
    /// Number of voxels, or `None` if it overflows `usize`.
    pub fn voxel_count(&self) -> Option<usize> {
        let [nx, ny, nz] = self.dims.map(|d| d as usize);
        nx.checked_mul(ny)?.checked_mul(nz)
    }

    /// Total file length for this geometry, or `None` on overflow.
    pub fn file_len(&self) -> Option<usize> {
        self.voxel_count()?
            .checked_mul(4)?
            .checked_add(HEADER_LEN + TRAILER_LEN)
    }

    /// The 64 header bytes of a version-1 `f32` table.
    pub fn encode(&self) -> [u8; HEADER_LEN] {
        let mut out = [0u8; HEADER_LEN];
        out[0..8].copy_from_slice(&MAGIC);
        out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        out[12..16].copy_from_slice(&VALUE_TYPE_F32.to_le_bytes());
        for (i, d) in self.dims.iter().enumerate() {
            out[16 + 4 * i..20 + 4 * i].copy_from_slice(&d.to_le_bytes());
        }
        for (i, o) in self.origin.iter().enumerate() {
            out[32 + 8 * i..40 + 8 * i].copy_from_slice(&o.to_le_bytes());
        }
        out[56..64].copy_from_slice(&self.voxel_size.to_le_bytes());
        out
    }

    /// Smallest and largest voxel centre: the box inside which lookups
    /// interpolate without extrapolating.
    pub fn centre_bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut hi = self.origin;
        for (i, h) in hi.iter_mut().enumerate() {
            *h += f64::from(self.dims[i] - 1) * self.voxel_size;
        }
        (self.origin, hi)
    }
}

/// Why a byte string is not a usable table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EsdfError {
    /// Fewer bytes than the header and trailer, or than the dims require.
    Truncated {
        /// Bytes the table needs.
        needed: usize,
        /// Bytes given.
        actual: usize,
    },
    /// More bytes than the dims require.
    TrailingBytes {
        /// Bytes the table needs.
        needed: usize,
        /// Bytes given.
        actual: usize,
    },
    /// The first eight bytes are not [`MAGIC`]: not an ESDF table.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion {
        /// The version in the file.
        found: u32,
    },
    /// A value type this build does not read.
    UnsupportedValueType {
        /// The code in the file.
        found: u32,
    },
    /// A dimension is zero, or the voxel count overflows.
    BadDimensions,
    /// The origin is not finite or the voxel size is not positive and finite.
    BadGeometry,
    /// The stored checksum does not match the content: the file is corrupt.
    BadChecksum {
        /// Checksum in the file.
        stored: u32,
        /// Checksum of the content.
        computed: u32,
    },
}

impl core::fmt::Display for EsdfError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EsdfError::Truncated { needed, actual } => write!(
                f,
                "ESDF table is truncated: {actual} bytes, {needed} needed"
            ),
            EsdfError::TrailingBytes { needed, actual } => write!(
                f,
                "ESDF table has {} trailing bytes ({actual} bytes, {needed} expected)",
                actual - needed
            ),
            EsdfError::BadMagic => write!(f, "not an ESDF table (bad magic bytes)"),
            EsdfError::UnsupportedVersion { found } => write!(
                f,
                "ESDF table format version {found} is not supported (this build reads {FORMAT_VERSION})"
            ),
            EsdfError::UnsupportedValueType { found } => {
                write!(f, "ESDF value type {found} is not supported (1 = f32)")
            }
            EsdfError::BadDimensions => write!(f, "ESDF dims must be non-zero"),
            EsdfError::BadGeometry => write!(
                f,
                "ESDF origin must be finite and voxel size positive and finite"
            ),
            EsdfError::BadChecksum { stored, computed } => write!(
                f,
                "ESDF checksum mismatch: stored {stored:#010x}, content {computed:#010x}"
            ),
        }
    }
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    u32::from_le_bytes(b)
}

fn f64_at(bytes: &[u8], at: usize) -> f64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    f64::from_le_bytes(b)
}

/// Checks and parses the header of a table, without reading the values or
/// the checksum. Used by [`EsdfView::from_bytes`] and by tools that only want
/// the geometry.
pub fn parse_header(bytes: &[u8]) -> Result<EsdfHeader, EsdfError> {
    let minimum = HEADER_LEN + TRAILER_LEN;
    if bytes.len() < 8 || bytes[..8] != MAGIC {
        // A short prefix of a real table is reported as truncated, not foreign.
        if bytes.len() < 8 && MAGIC.starts_with(bytes) {
            return Err(EsdfError::Truncated {
                needed: minimum,
                actual: bytes.len(),
            });
        }
        return Err(EsdfError::BadMagic);
    }
    if bytes.len() < minimum {
        return Err(EsdfError::Truncated {
            needed: minimum,
            actual: bytes.len(),
        });
    }
    let version = u32_at(bytes, 8);
    if version != FORMAT_VERSION {
        return Err(EsdfError::UnsupportedVersion { found: version });
    }
    let value_type = u32_at(bytes, 12);
    if value_type != VALUE_TYPE_F32 {
        return Err(EsdfError::UnsupportedValueType { found: value_type });
    }
    let header = EsdfHeader {
        dims: [u32_at(bytes, 16), u32_at(bytes, 20), u32_at(bytes, 24)],
        origin: [f64_at(bytes, 32), f64_at(bytes, 40), f64_at(bytes, 48)],
        voxel_size: f64_at(bytes, 56),
    };
    if header.dims.contains(&0) {
        return Err(EsdfError::BadDimensions);
    }
    let geometry_ok = header.origin.iter().all(|o| o.is_finite())
        && header.voxel_size.is_finite()
        && header.voxel_size > 0.0;
    if !geometry_ok {
        return Err(EsdfError::BadGeometry);
    }
    let needed = header.file_len().ok_or(EsdfError::BadDimensions)?;
    if bytes.len() < needed {
        return Err(EsdfError::Truncated {
            needed,
            actual: bytes.len(),
        });
    }
    if bytes.len() > needed {
        return Err(EsdfError::TrailingBytes {
            needed,
            actual: bytes.len(),
        });
    }
    Ok(header)
}

/// CRC-32 (IEEE) of a table's content, i.e. every byte before the trailer.
pub fn checksum(content: &[u8]) -> u32 {
    crc32fast::hash(content)
}

/// A signed distance field borrowed from a table in memory.
#[derive(Clone, Copy, Debug)]
pub struct EsdfView<'a> {
    header: EsdfHeader,
    values: &'a [u8],
    inv_voxel: f64,
}

impl<'a> EsdfView<'a> {
    /// Validates a complete table (header, length, checksum) and borrows it.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, EsdfError> {
        let header = parse_header(bytes)?;
        let content_len = bytes.len() - TRAILER_LEN;
        let stored = u32_at(bytes, content_len);
        let computed = checksum(&bytes[..content_len]);
        if stored != computed {
            return Err(EsdfError::BadChecksum { stored, computed });
        }
        Ok(EsdfView {
            header,
            values: &bytes[HEADER_LEN..content_len],
            inv_voxel: 1.0 / header.voxel_size,
        })
    }

    /// The table's geometry.
    pub fn header(&self) -> &EsdfHeader {
        &self.header
    }

    /// Whether `p` lies inside the box spanned by the voxel centres, where
    /// lookups interpolate stored values only.
    pub fn covers(&self, p: &Vector3<f64>) -> bool {
        let (lo, hi) = self.header.centre_bounds();
        (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i])
    }

    /// Stored value of voxel `(ix, iy, iz)`, or `None` outside the grid.
    pub fn voxel(&self, ix: usize, iy: usize, iz: usize) -> Option<f64> {
        let [nx, ny, nz] = self.header.dims.map(|d| d as usize);
        if ix >= nx || iy >= ny || iz >= nz {
            return None;
        }
        self.value(ix + nx * (iy + ny * iz))
    }

    #[inline(always)]
    fn value(&self, index: usize) -> Option<f64> {
        let bytes = self.values.get(4 * index..4 * index + 4)?;
        Some(f64::from(f32::from_le_bytes([
            bytes[0], bytes[1], bytes[2], bytes[3],
        ])))
    }

    /// Signed distance at `p` (metres, negative inside obstacles).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.distance_gradient(p).0
    }

    /// Signed distance at `p` and its gradient.
    ///
    /// Inside the box of voxel centres this is trilinear interpolation and its
    /// exact derivative (continuous value, gradient piecewise smooth with
    /// jumps on voxel boundaries). Outside it, the point is projected onto the
    /// box and the projection distance is subtracted: since a distance field
    /// changes by at most one metre per metre, the result never exceeds the
    /// true clearance, so extrapolation is conservative. The gradient of the
    /// subtracted part points back into the box. Non-finite queries return
    /// [`INVALID_QUERY_DISTANCE`] with a zero gradient: never NaN.
    pub fn distance_gradient(&self, p: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let invalid = (INVALID_QUERY_DISTANCE, Vector3::zeros());
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
            return invalid;
        }
        let mut base = [0usize; 3];
        let mut frac = [0.0f64; 3];
        let mut overshoot = [0.0f64; 3];
        let mut steps = [0usize; 3];
        let [nx, ny, _] = self.header.dims.map(|d| d as usize);
        let strides = [1, nx, nx * ny];
        for axis in 0..3 {
            let n = self.header.dims[axis] as usize;
            let g = (p[axis] - self.header.origin[axis]) * self.inv_voxel;
            let last = (n - 1) as f64;
            let clamped = g.clamp(0.0, last);
            overshoot[axis] = (g - clamped) * self.header.voxel_size;
            if n == 1 {
                continue;
            }
            // `clamped` is within [0, n-1], so the cast cannot wrap.
            let i0 = (clamped as usize).min(n - 2);
            base[axis] = i0;
            frac[axis] = clamped - i0 as f64;
            steps[axis] = strides[axis];
        }
        let origin = base[0] + strides[1] * base[1] + strides[2] * base[2];
        let mut corner = [0.0f64; 8];
        for (c, slot) in corner.iter_mut().enumerate() {
            let index =
                origin + (c & 1) * steps[0] + ((c >> 1) & 1) * steps[1] + ((c >> 2) & 1) * steps[2];
            match self.value(index) {
                Some(v) => *slot = v,
                None => return invalid,
            }
        }
        let [tx, ty, tz] = frac;
        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
        // Interpolate along x, then y, then z, keeping the partial derivatives.
        let x00 = lerp(corner[0], corner[1], tx);
        let x10 = lerp(corner[2], corner[3], tx);
        let x01 = lerp(corner[4], corner[5], tx);
        let x11 = lerp(corner[6], corner[7], tx);
        let dx00 = corner[1] - corner[0];
        let dx10 = corner[3] - corner[2];
        let dx01 = corner[5] - corner[4];
        let dx11 = corner[7] - corner[6];
        let y0 = lerp(x00, x10, ty);
        let y1 = lerp(x01, x11, ty);
        let value = lerp(y0, y1, tz);
        let gx = lerp(lerp(dx00, dx10, ty), lerp(dx01, dx11, ty), tz);
        let gy = lerp(x10 - x00, x11 - x01, tz);
        let gz = y1 - y0;
        let mut gradient = Vector3::new(gx, gy, gz) * self.inv_voxel;
        for axis in 0..3 {
            if steps[axis] == 0 {
                gradient[axis] = 0.0;
            }
        }
        let out = Vector3::from(overshoot);
        let out_norm = out.norm();
        if out_norm > 0.0 {
            for axis in 0..3 {
                if overshoot[axis] != 0.0 {
                    gradient[axis] = -overshoot[axis] / out_norm;
                }
            }
        }
        let distance = value - out_norm;
        if !distance.is_finite() || !gradient.iter().all(|g| g.is_finite()) {
            return invalid;
        }
        (distance, gradient)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Builds a table in a fixed buffer from a function of the voxel centre.
    fn table<const LEN: usize>(header: EsdfHeader, f: impl Fn(Vector3<f64>) -> f32) -> [u8; LEN] {
        let mut out = [0u8; LEN];
        assert_eq!(header.file_len(), Some(LEN));
        out[..HEADER_LEN].copy_from_slice(&header.encode());
        let [nx, ny, nz] = header.dims.map(|d| d as usize);
        for iz in 0..nz {
            for iy in 0..ny {
                for ix in 0..nx {
                    let c = Vector3::new(ix as f64, iy as f64, iz as f64) * header.voxel_size
                        + Vector3::from(header.origin);
                    let at = HEADER_LEN + 4 * (ix + nx * (iy + ny * iz));
                    out[at..at + 4].copy_from_slice(&f(c).to_le_bytes());
                }
            }
        }
        let crc = checksum(&out[..LEN - TRAILER_LEN]);
        out[LEN - TRAILER_LEN..].copy_from_slice(&crc.to_le_bytes());
        out
    }

    const HEADER: EsdfHeader = EsdfHeader {
        dims: [5, 4, 3],
        origin: [0.1, -0.2, 0.05],
        voxel_size: 0.1,
    };
    const LEN: usize = HEADER_LEN + TRAILER_LEN + 4 * 60;

    fn plane(c: Vector3<f64>) -> f32 {
        (0.3 * c.x - 0.5 * c.y + 0.2 * c.z + 0.05) as f32
    }

    #[test]
    fn affine_fields_are_reproduced_with_exact_gradient() {
        let bytes = table::<LEN>(HEADER, plane);
        let view = EsdfView::from_bytes(&bytes).unwrap();
        for p in [
            Vector3::new(0.13, -0.07, 0.11),
            Vector3::new(0.5, 0.09, 0.25),
            Vector3::new(0.1, -0.2, 0.05),
        ] {
            let (d, g) = view.distance_gradient(&p);
            assert!((d - f64::from(plane(p))).abs() < 1e-6, "{d}");
            assert!((g - Vector3::new(0.3, -0.5, 0.2)).norm() < 1e-5, "{g}");
        }
    }

    #[test]
    fn outside_the_grid_is_conservative_and_points_back_in() {
        let bytes = table::<LEN>(HEADER, |_| 1.0);
        let view = EsdfView::from_bytes(&bytes).unwrap();
        // 0.3 m beyond the last centre in x: 1.0 - 0.3.
        let (d, g) = view.distance_gradient(&Vector3::new(0.5 + 0.3, 0.0, 0.1));
        assert!((d - 0.7).abs() < 1e-12);
        assert!((g - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(!view.covers(&Vector3::new(0.8, 0.0, 0.1)));
        assert!(view.covers(&Vector3::new(0.3, 0.0, 0.1)));
    }

    #[test]
    fn non_finite_queries_are_invalid_not_nan() {
        let bytes = table::<LEN>(HEADER, plane);
        let view = EsdfView::from_bytes(&bytes).unwrap();
        for p in [
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::new(0.0, f64::INFINITY, 0.0),
            Vector3::new(0.0, 0.0, 1e308),
        ] {
            let (d, g) = view.distance_gradient(&p);
            assert!(!d.is_nan() && d <= 0.0);
            assert!(g.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn decoding_errors_are_specific() {
        let good = table::<LEN>(HEADER, plane);
        assert!(EsdfView::from_bytes(&good).is_ok());
        assert!(matches!(
            EsdfView::from_bytes(&good[..LEN - 1]),
            Err(EsdfError::Truncated { .. })
        ));
        assert!(matches!(
            EsdfView::from_bytes(&good[..3]),
            Err(EsdfError::Truncated { .. })
        ));
        let mut bad = good;
        bad[0] = b'X';
        assert_eq!(EsdfView::from_bytes(&bad).unwrap_err(), EsdfError::BadMagic);
        let mut bad = good;
        bad[8] = 2;
        assert_eq!(
            EsdfView::from_bytes(&bad).unwrap_err(),
            EsdfError::UnsupportedVersion { found: 2 }
        );
        let mut bad = good;
        bad[HEADER_LEN + 7] ^= 0x40;
        assert!(matches!(
            EsdfView::from_bytes(&bad),
            Err(EsdfError::BadChecksum { .. })
        ));
    }
}
