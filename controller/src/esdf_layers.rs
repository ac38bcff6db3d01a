//! The ESDF collapsed onto the robot's sphere heights: one 2D layer per
//! distinct height, in memory the caller provides.
//!
//! # Why
//! Every joint moves in the horizontal plane, so each collision sphere stays
//! at its height. The quadratic B-spline of the 3D table is separable, so at
//! a fixed height `z` it equals the 2D B-spline of the layer
//! `L(x, y) = Σ_c w_c(z)·V(x, y, c)`: a query then reads 9 values instead
//! of 27 and skips the z sums. The ESDF queries were 36 % of a solve's
//! instructions at the baseline ξ (benches/README.md at 24daa1d).
//!
//! The layers cost `nx·ny` `f32` per distinct height (5 heights on the
//! default robot and room: 384 kB), which an embedded target may not have,
//! so they are optional ([`MpcProblem::layers`](crate::mpc::MpcProblem)):
//! without them the controller reads the borrowed 3D table. Values differ
//! from the 3D spline's only by the `f32` rounding of the layer (about
//! `1e-7` of the distance).

use nalgebra::{Matrix3, Vector3};

use crate::esdf::{AxisStencil, EsdfHeader, EsdfView, FACE_TOLERANCE, INVALID_QUERY_DISTANCE};
use crate::robot::{MAX_SPHERES, RobotModel};

/// Why layers cannot be built, or do not fit a robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EsdfLayersError {
    /// The buffer is shorter than [`EsdfLayers::required_len`].
    BufferTooSmall {
        /// `f32` values needed.
        needed: usize,
        /// `f32` values given.
        found: usize,
    },
    /// A sphere's height lies outside the table's voxel centres in z, where
    /// the layer would not be the table's spline.
    HeightOutsideTable {
        /// The sphere.
        sphere: usize,
        /// Its height (m).
        height: f64,
    },
    /// The layers were built for other sphere heights than this robot's.
    RobotMismatch,
    /// The layers were built from a table of another geometry or content.
    TableMismatch,
}

impl core::fmt::Display for EsdfLayersError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EsdfLayersError::BufferTooSmall { needed, found } => {
                write!(f, "layer buffer holds {found} values, needs {needed}")
            }
            EsdfLayersError::HeightOutsideTable { sphere, height } => write!(
                f,
                "sphere {sphere} at height {height} m lies outside the table's z range"
            ),
            EsdfLayersError::RobotMismatch => {
                write!(f, "the layers were built for other sphere heights")
            }
            EsdfLayersError::TableMismatch => {
                write!(f, "the layers were built from another ESDF table")
            }
        }
    }
}

/// 2D layers of an [`EsdfView`] at a robot's sphere heights, borrowed from
/// a caller's buffer.
#[derive(Clone, Copy, Debug)]
pub struct EsdfLayers<'a> {
    values: &'a [f32],
    /// The source table's geometry and checksum, to refuse another table.
    table: (EsdfHeader, u32),
    dims: [usize; 2],
    origin: [f64; 2],
    voxel_size: f64,
    inv_voxel: f64,
    heights: [f64; MAX_SPHERES],
    layer_of_sphere: [usize; MAX_SPHERES],
    spheres: usize,
}

/// A distance query in the plane of a sphere's layer: the value, the x-y
/// gradient and the x-y block of the Hessian `(xx, xy, yy)` (see
/// [`EsdfLayers::distance_hessian`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PlanarDistance {
    pub distance: f64,
    pub gradient: [f64; 2],
    pub hessian: [f64; 3],
}

impl PlanarDistance {
    /// What an unknown sphere or a non-finite point gives.
    pub const INVALID: Self = PlanarDistance {
        distance: INVALID_QUERY_DISTANCE,
        gradient: [0.0; 2],
        hessian: [0.0; 3],
    };

    /// The planar part of a 3D query (z is fixed for every sphere).
    pub fn from_3d(distance: f64, gradient: &Vector3<f64>, hessian: &Matrix3<f64>) -> Self {
        PlanarDistance {
            distance,
            gradient: [gradient.x, gradient.y],
            hessian: [hessian[(0, 0)], hessian[(0, 1)], hessian[(1, 1)]],
        }
    }
}

/// The x-y part of a layer query at one point: the spline stencils and how
/// far the point lies outside the grid. Spheres whose centres project onto
/// the same point (the same link and planar offset, other heights) share it
/// and differ only in the layer they sample ([`EsdfLayers::sample`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct PlanarStencil {
    first: [usize; 2],
    stencils: [AxisStencil; 2],
    overshoot: [f64; 2],
    finite: bool,
}

/// `2⁵²`: adding and subtracting it rounds a non-negative double below
/// `2⁵¹` to the nearest integer.
const ROUNDING_SHIFT: f64 = 4_503_599_627_370_496.0;

/// Lanes of a batched query ([`EsdfLayers::sample_spheres`]): lane `i` is
/// sphere `i`.
pub(crate) const LANES: usize = MAX_SPHERES;

/// The planar queries of every sphere at one stage, lane by lane: what
/// [`EsdfLayers::planar`] gives for each sphere, bit for bit.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PlanarBatch {
    distance: [f64; LANES],
    gradient: [[f64; LANES]; 2],
    hessian: [[f64; LANES]; 3],
    /// Scratch: the 3 × 3 voxels of each lane, `[row][column][lane]`, as
    /// the table stores them (converted lane-wise in the sums). Kept here so
    /// that a query does not clear it: every lane the sums read was loaded
    /// by the same query or is replaced after them.
    voxels: [[[f32; LANES]; 3]; 3],
}

impl PlanarBatch {
    /// Every lane [`PlanarDistance::INVALID`].
    pub(crate) const INVALID: Self = PlanarBatch {
        distance: [INVALID_QUERY_DISTANCE; LANES],
        gradient: [[0.0; LANES]; 2],
        hessian: [[0.0; LANES]; 3],
        voxels: [[[0.0f32; LANES]; 3]; 3],
    };

    /// The query of lane `lane` (an unknown lane gives
    /// [`PlanarDistance::INVALID`]).
    #[cfg(test)]
    pub(crate) fn get(&self, lane: usize) -> PlanarDistance {
        if lane >= LANES {
            return PlanarDistance::INVALID;
        }
        PlanarDistance {
            distance: self.distance[lane],
            gradient: [self.gradient[0][lane], self.gradient[1][lane]],
            hessian: [
                self.hessian[0][lane],
                self.hessian[1][lane],
                self.hessian[2][lane],
            ],
        }
    }

    /// The distances of all lanes.
    #[inline(always)]
    pub(crate) fn distances(&self) -> &[f64; LANES] {
        &self.distance
    }

    /// The x and y gradients of all lanes.
    #[inline(always)]
    pub(crate) fn gradients(&self) -> [&[f64; LANES]; 2] {
        [&self.gradient[0], &self.gradient[1]]
    }

    /// The Hessians `(xx, xy, yy)` of all lanes.
    #[inline(always)]
    pub(crate) fn hessians(&self) -> [&[f64; LANES]; 3] {
        [&self.hessian[0], &self.hessian[1], &self.hessian[2]]
    }

    /// Sets lane `lane` to `query` (an unknown lane is ignored).
    pub(crate) fn set(&mut self, lane: usize, query: &PlanarDistance) {
        if lane >= LANES {
            return;
        }
        self.distance[lane] = query.distance;
        self.gradient[0][lane] = query.gradient[0];
        self.gradient[1][lane] = query.gradient[1];
        self.hessian[0][lane] = query.hessian[0];
        self.hessian[1][lane] = query.hessian[1];
        self.hessian[2][lane] = query.hessian[2];
    }
}

/// The distinct sphere heights of `robot`, and each sphere's index among them.
fn distinct_heights(robot: &RobotModel) -> ([f64; MAX_SPHERES], usize, [usize; MAX_SPHERES]) {
    let mut heights = [0.0; MAX_SPHERES];
    let mut count = 0;
    let mut layer_of_sphere = [0; MAX_SPHERES];
    for (sphere, slot) in robot.spheres.iter().zip(layer_of_sphere.iter_mut()) {
        let z = sphere.offset[2];
        *slot = match heights[..count].iter().position(|&h| h == z) {
            Some(index) => index,
            None => {
                heights[count] = z;
                count += 1;
                count - 1
            }
        };
    }
    (heights, count, layer_of_sphere)
}

impl<'a> EsdfLayers<'a> {
    /// Number of `f32` values the layers of `robot` on `view` need.
    pub fn required_len(view: &EsdfView, robot: &RobotModel) -> usize {
        let [nx, ny, _] = view.header().dims.map(|d| d as usize);
        distinct_heights(robot).1 * nx * ny
    }

    /// Collapses `view` onto the sphere heights of `robot`, writing the
    /// layers into `buffer` (at least [`required_len`](Self::required_len)
    /// values).
    pub fn build(
        view: &EsdfView,
        robot: &RobotModel,
        buffer: &'a mut [f32],
    ) -> Result<Self, EsdfLayersError> {
        let header = *view.header();
        let [nx, ny, nz] = header.dims.map(|d| d as usize);
        let needed = Self::required_len(view, robot);
        let found = buffer.len();
        let Some(buffer) = buffer.get_mut(..needed) else {
            return Err(EsdfLayersError::BufferTooSmall { needed, found });
        };
        let (heights, count, layer_of_sphere) = distinct_heights(robot);
        let z_lo = header.origin[2];
        let z_hi = z_lo + (nz - 1) as f64 * header.voxel_size;
        for (sphere, s) in robot.spheres.iter().enumerate() {
            let z = s.offset[2];
            if !(z >= z_lo - FACE_TOLERANCE * header.voxel_size
                && z <= z_hi + FACE_TOLERANCE * header.voxel_size)
            {
                return Err(EsdfLayersError::HeightOutsideTable { sphere, height: z });
            }
        }
        for (layer, &z) in heights[..count].iter().enumerate() {
            let (first, stencil) = view.z_stencil(z);
            let out = &mut buffer[layer * nx * ny..(layer + 1) * nx * ny];
            for iy in 0..ny {
                for ix in 0..nx {
                    let mut sum = 0.0;
                    for c in 0..stencil.len {
                        sum += stencil.weight[c] * view.voxel(ix, iy, first + c).unwrap_or(0.0);
                    }
                    // Rounds to the table's own precision.
                    out[ix + nx * iy] = sum as f32;
                }
            }
        }
        Ok(EsdfLayers {
            values: buffer,
            table: (header, view.checksum()),
            dims: [nx, ny],
            origin: [header.origin[0], header.origin[1]],
            voxel_size: header.voxel_size,
            inv_voxel: 1.0 / header.voxel_size,
            heights,
            layer_of_sphere,
            spheres: robot.spheres.len(),
        })
    }

    /// Whether these layers were built from `view` (same geometry and
    /// checksum) for `robot`'s sphere heights.
    pub fn check(&self, view: &EsdfView, robot: &RobotModel) -> Result<(), EsdfLayersError> {
        if self.table != (*view.header(), view.checksum()) {
            return Err(EsdfLayersError::TableMismatch);
        }
        let matches = robot.spheres.len() == self.spheres
            && robot
                .spheres
                .iter()
                .zip(&self.layer_of_sphere)
                .all(|(s, &layer)| self.heights[layer] == s.offset[2]);
        if matches {
            Ok(())
        } else {
            Err(EsdfLayersError::RobotMismatch)
        }
    }

    /// Signed distance, gradient and Hessian at sphere `sphere`'s centre
    /// `p` (its z is the sphere's height): the table's spline, as
    /// [`EsdfView::distance_hessian`] gives it, with the z components zero
    /// (heights are fixed). Outside the grid in x-y, the same conservative
    /// extrapolation. Never NaN; an unknown sphere or a non-finite point
    /// gives [`INVALID_QUERY_DISTANCE`].
    pub fn distance_hessian(
        &self,
        sphere: usize,
        p: &Vector3<f64>,
    ) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let d = self.planar(sphere, p.x, p.y);
        let [gx, gy] = d.gradient;
        let [hxx, hxy, hyy] = d.hessian;
        (
            d.distance,
            Vector3::new(gx, gy, 0.0),
            Matrix3::new(hxx, hxy, 0.0, hxy, hyy, 0.0, 0.0, 0.0, 0.0),
        )
    }

    /// [`distance_hessian`](Self::distance_hessian) in the plane only, as
    /// the solver consumes it: the z parts are zero, and leaving them out
    /// keeps a query's result in registers. The solver's evaluation asks for
    /// a whole stage at once ([`sample_spheres`](Self::sample_spheres)).
    #[inline]
    pub(crate) fn planar(&self, sphere: usize, x: f64, y: f64) -> PlanarDistance {
        self.sample(sphere, &self.stencil(x, y))
    }

    /// The x-y stencils at `(x, y)`, for [`sample`](Self::sample).
    #[inline]
    pub(crate) fn stencil(&self, x: f64, y: f64) -> PlanarStencil {
        let mut out = PlanarStencil {
            first: [0; 2],
            stencils: [AxisStencil::CONSTANT; 2],
            overshoot: [0.0; 2],
            finite: x.is_finite() && y.is_finite(),
        };
        if !out.finite {
            return out;
        }
        for (axis, p) in [x, y].into_iter().enumerate() {
            let n = self.dims[axis];
            let g = (p - self.origin[axis]) * self.inv_voxel;
            let clamped = g.clamp(0.0, (n - 1) as f64);
            if libm::fabs(g - clamped) > FACE_TOLERANCE {
                out.overshoot[axis] = (g - clamped) * self.voxel_size;
            }
            (out.first[axis], out.stencils[axis]) = AxisStencil::at(clamped, n);
        }
        out
    }

    /// [`planar`](Self::planar) for sphere `sphere` at the point `stencil`
    /// was taken at: the sums over the sphere's layer.
    #[inline]
    pub(crate) fn sample(&self, sphere: usize, stencil: &PlanarStencil) -> PlanarDistance {
        let Some(&layer) = self
            .layer_of_sphere
            .get(sphere)
            .filter(|_| sphere < self.spheres)
        else {
            return PlanarDistance::INVALID;
        };
        if !stencil.finite {
            return PlanarDistance::INVALID;
        }
        let [nx, ny] = self.dims;
        let PlanarStencil {
            first,
            stencils: [sx, sy],
            overshoot,
            ..
        } = *stencil;
        let base = layer * nx * ny + first[0] + nx * first[1];
        // The common case (three voxels both ways) with fixed trip counts,
        // which the compiler unrolls; small grids take the general loop.
        let sums = if sx.len == 3 && sy.len == 3 {
            self.sums::<3>(base, &sx, &sy, 3)
        } else {
            self.sums::<1>(base, &sx, &sy, sy.len)
        };
        let Some((v, gx, gy, hxx, hxy, hyy)) = sums else {
            return PlanarDistance::INVALID;
        };
        let scale = self.inv_voxel * self.inv_voxel;
        let mut out = PlanarDistance {
            distance: v,
            gradient: [gx * self.inv_voxel, gy * self.inv_voxel],
            hessian: [hxx * scale, hxy * scale, hyy * scale],
        };
        if overshoot != [0.0; 2] {
            let out_norm = libm::hypot(overshoot[0], overshoot[1]);
            for (axis, &over) in overshoot.iter().enumerate() {
                if over != 0.0 {
                    out.gradient[axis] = -over / out_norm;
                    // The row and column of that axis: xx, xy for x; xy, yy for y.
                    out.hessian[axis * 2] = 0.0;
                    out.hessian[1] = 0.0;
                }
            }
            out.distance -= out_norm;
        }
        let [gx, gy] = out.gradient;
        let [hxx, hxy, hyy] = out.hessian;
        if !(out.distance + gx + gy + hxx + hxy + hyy).is_finite() {
            return PlanarDistance::INVALID;
        }
        out
    }

    /// [`planar`](Self::planar) for every sphere at once, sphere `i` at
    /// `(x[i], y[i])`, into `out` (lanes beyond the robot's spheres are
    /// [`PlanarDistance::INVALID`]).
    ///
    /// Why a batch: a stage's spheres are independent, so the spline's
    /// arithmetic runs lane-wise over arrays, which the compiler turns into
    /// vector instructions where the target has them (four lanes with
    /// AVX2); one query at a time, each sphere's chain of dependent steps
    /// ran alone. The common case, a point inside the grid with the
    /// interior stencil on both axes, takes the lane-wise path with the
    /// same operations in the same order as `planar`, so every lane equals
    /// it bit for bit; the other lanes (near the grid's faces, outside it,
    /// non-finite) are answered by `planar` itself.
    // Lane loops index several arrays by lane: clearer than zipped iterators.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn sample_spheres(&self, x: &[f64; LANES], y: &[f64; LANES], out: &mut PlanarBatch) {
        let [nx, ny] = self.dims;
        // The voxel indices are found in doubles (exact below 2⁵¹) rather
        // than by saturating casts, which took more instructions than the
        // arithmetic; larger grids take the one-at-a-time path.
        let exact = |n: usize| u64::try_from(n).is_ok_and(|n| n < 1 << 51);
        let fits = exact(nx) && exact(ny) && nx >= 3 && ny >= 3;
        // The robot's lanes only (12 of 16 on the C-arm).
        let active = self.spheres.min(LANES);
        let mut interior = [fits; LANES];
        // Per axis and lane: the offset from the nearest voxel centre and
        // that centre (see `AxisStencil::at`).
        let mut offset = [[0.0; LANES]; 2];
        let mut centre = [[0.0; LANES]; 2];
        for (axis, p) in [x, y].into_iter().enumerate() {
            let n = self.dims[axis];
            let last = n.saturating_sub(1) as f64;
            for lane in 0..active {
                let g = (p[lane] - self.origin[axis]) * self.inv_voxel;
                // `max` then `min` is `clamp` for every non-NaN g; a NaN
                // lane fails the tolerance test below either way.
                let clamped = g.max(0.0).min(last);
                // `(clamped + 0.5) as i64` of `AxisStencil::at`, the floor
                // of a double in [0.5, 2⁵¹): rounded to the nearest integer
                // by the 2⁵² shift, less one where that rounded up.
                let shifted = clamped + 0.5;
                let nearest = (shifted + ROUNDING_SHIFT) - ROUNDING_SHIFT;
                let c = if nearest > shifted {
                    nearest - 1.0
                } else {
                    nearest
                };
                offset[axis][lane] = clamped - c;
                centre[axis][lane] = c;
                interior[lane] &= libm::fabs(g - clamped) <= FACE_TOLERANCE && c >= 1.0 && c < last;
            }
        }
        // The 3 × 3 voxels of each interior lane (loads cannot be lane-wise).
        let voxels = &mut out.voxels;
        let layer_len = nx * ny;
        for lane in 0..active {
            if !interior[lane] {
                continue;
            }
            // Interior: both centres are whole numbers in 1..n − 1 (through
            // i64: one instruction on x86-64, as in `AxisStencil::at`).
            let base = self.layer_of_sphere[lane] * layer_len
                + (centre[0][lane] as i64 - 1) as usize
                + nx * (centre[1][lane] as i64 - 1) as usize;
            for (b, row) in voxels.iter_mut().enumerate() {
                let start = base + nx * b;
                match self.values.get(start..start + 3) {
                    Some(values) => {
                        for (a, slot) in row.iter_mut().enumerate() {
                            slot[lane] = values[a];
                        }
                    }
                    None => interior[lane] = false,
                }
            }
        }
        // The spline sums and the scaling of `sample`, lane-wise.
        let scale = self.inv_voxel * self.inv_voxel;
        for lane in 0..active {
            let sx = AxisStencil::interior(offset[0][lane]);
            let sy = AxisStencil::interior(offset[1][lane]);
            let voxels = &out.voxels;
            let [v, gx, gy, hxx, hxy, hyy] =
                spline_sums(&sx, &sy, 3, 3, |b, a| f64::from(voxels[b][a][lane]));
            let (gx, gy) = (gx * self.inv_voxel, gy * self.inv_voxel);
            let (hxx, hxy, hyy) = (hxx * scale, hxy * scale, hyy * scale);
            let finite = (v + gx + gy + hxx + hxy + hyy).is_finite();
            out.distance[lane] = if finite { v } else { INVALID_QUERY_DISTANCE };
            out.gradient[0][lane] = if finite { gx } else { 0.0 };
            out.gradient[1][lane] = if finite { gy } else { 0.0 };
            out.hessian[0][lane] = if finite { hxx } else { 0.0 };
            out.hessian[1][lane] = if finite { hxy } else { 0.0 };
            out.hessian[2][lane] = if finite { hyy } else { 0.0 };
        }
        for lane in 0..LANES {
            if lane >= self.spheres {
                out.set(lane, &PlanarDistance::INVALID);
            } else if !interior[lane] {
                out.set(lane, &self.planar(lane, x[lane], y[lane]));
            }
        }
    }

    /// The spline sums over rows `0..rows` of the stencil from `base`:
    /// value, d/dx, d/dy, d²/dx², d²/dxdy, d²/dy² per voxel length. `X` is
    /// the row length when fixed (3), or 1 to take `sx.len`.
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    fn sums<const X: usize>(
        &self,
        base: usize,
        sx: &AxisStencil,
        sy: &AxisStencil,
        rows: usize,
    ) -> Option<(f64, f64, f64, f64, f64, f64)> {
        let [nx, _] = self.dims;
        let len = if X == 3 { 3 } else { sx.len };
        let rows = rows.min(3);
        if rows > 0 {
            let last_row = base + nx * (rows - 1);
            self.values.get(last_row..last_row + len)?;
        }
        let [v, gx, gy, hxx, hxy, hyy] = spline_sums(sx, sy, rows, len, |b, a| {
            self.values
                .get(base + nx * b + a)
                .map_or(0.0, |&v| f64::from(v))
        });
        Some((v, gx, gy, hxx, hxy, hyy))
    }
}

/// The six sums of the quadratic B-spline over `rows × len` voxels (at
/// most 3 × 3), `value(b, a)` the voxel in row `b` and column `a`: value,
/// d/dx, d/dy, d²/dx², d²/dxdy, d²/dy² per voxel length. The one definition
/// of the sums, and of their order: the one-at-a-time query and the batch
/// both take it, so their results agree bit for bit.
#[inline(always)]
fn spline_sums(
    sx: &AxisStencil,
    sy: &AxisStencil,
    rows: usize,
    len: usize,
    value: impl Fn(usize, usize) -> f64,
) -> [f64; 6] {
    let (mut v, mut gx, mut gy, mut hxx, mut hxy, mut hyy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for b in 0..rows.min(3) {
        let (mut lv, mut lx, mut lxx) = (0.0, 0.0, 0.0);
        for a in 0..len.min(3) {
            let value = value(b, a);
            lv += sx.weight[a] * value;
            lx += sx.slope[a] * value;
            lxx += sx.bend[a] * value;
        }
        v += sy.weight[b] * lv;
        gx += sy.weight[b] * lx;
        gy += sy.slope[b] * lv;
        hxx += sy.weight[b] * lxx;
        hxy += sy.slope[b] * lx;
        hyy += sy.bend[b] * lv;
    }
    [v, gx, gy, hxx, hxy, hyy]
}

#[cfg(test)]
mod tests {
    extern crate std;
    use std::vec;
    use std::vec::Vec;

    use rand::{Rng, SeedableRng};

    use super::*;
    use crate::esdf::{EsdfHeader, HEADER_LEN, TRAILER_LEN, checksum};

    /// A curved field (distance to a vertical cylinder) on a grid that
    /// covers heights 0.2..2.6 m, so the test robot's 2.3, 1.0 and 0.4 m fit.
    fn table() -> Vec<u8> {
        let header = EsdfHeader {
            dims: [40, 30, 13],
            origin: [-0.5, 2.0, 0.2],
            voxel_size: 0.2,
        };
        let mut out = vec![0u8; header.file_len().unwrap()];
        out[..HEADER_LEN].copy_from_slice(&header.encode());
        for iz in 0..13usize {
            for iy in 0..30usize {
                for ix in 0..40usize {
                    let (x, y, z) = (
                        -0.5 + 0.2 * ix as f64,
                        2.0 + 0.2 * iy as f64,
                        0.2 + 0.2 * iz as f64,
                    );
                    let d = libm::hypot(x - 3.0, y - 4.0) - 0.5 + 0.1 * z;
                    let at = HEADER_LEN + 4 * (ix + 40 * (iy + 30 * iz));
                    out[at..at + 4].copy_from_slice(&(d as f32).to_le_bytes());
                }
            }
        }
        let n = out.len();
        let crc = checksum(&out[..n - TRAILER_LEN]);
        out[n - TRAILER_LEN..].copy_from_slice(&crc.to_le_bytes());
        out
    }

    #[test]
    fn layers_are_the_table_at_each_sphere_height() {
        let robot = crate::kinematics::tests::test_robot();
        let bytes = table();
        let view = EsdfView::from_bytes(&bytes).unwrap();
        // Three distinct heights among four spheres.
        assert_eq!(EsdfLayers::required_len(&view, &robot), 3 * 40 * 30);
        let mut buffer = vec![0.0f32; EsdfLayers::required_len(&view, &robot)];
        let layers = EsdfLayers::build(&view, &robot, &mut buffer).unwrap();
        layers.check(&view, &robot).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            // Inside and up to a metre outside the grid in x-y.
            let (x, y) = (rng.random_range(-1.5..8.5), rng.random_range(1.0..9.0));
            for (sphere, s) in robot.spheres.iter().enumerate() {
                let p = Vector3::new(x, y, s.offset[2]);
                let (d3, g3, h3) = view.distance_hessian(&p);
                let (d2, g2, h2) = layers.distance_hessian(sphere, &p);
                assert!((d3 - d2).abs() < 1e-5, "{p}: {d3} vs {d2}");
                assert!((g3.xy() - g2.xy()).amax() < 1e-4, "{p}: {g3} vs {g2}");
                assert_eq!(g2.z, 0.0);
                let (h3xy, h2xy) = (
                    h3.fixed_view::<2, 2>(0, 0).into_owned(),
                    h2.fixed_view::<2, 2>(0, 0).into_owned(),
                );
                assert!((h3xy - h2xy).amax() < 1e-3, "{p}: {h3} vs {h2}");
            }
        }
    }

    /// The batch is `planar` lane by lane, bit for bit: inside the grid,
    /// on and near its faces, outside it, and at non-finite points; lanes
    /// beyond the robot's spheres are invalid.
    #[test]
    fn a_batch_query_is_each_spheres_query_bit_for_bit() {
        let robot = crate::kinematics::tests::test_robot();
        let bytes = table();
        let view = EsdfView::from_bytes(&bytes).unwrap();
        let mut buffer = vec![0.0f32; EsdfLayers::required_len(&view, &robot)];
        let layers = EsdfLayers::build(&view, &robot, &mut buffer).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // The grid's voxel centres span x -0.5..7.3 and y 2.0..7.8.
        let special = [
            -0.5,
            2.0,
            7.3,
            7.8,
            -0.5 + 0.2,
            7.3 - 0.2,
            -0.5 + 1e-10,
            7.8 - 1e-10,
            // Halfway between voxel centres (0.2 m apart): `t + 0.5` whole.
            -0.4,
            2.3,
            3.1,
            6.5,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut batch = PlanarBatch::INVALID;
        for round in 0..3000 {
            let mut xs = [0.0; LANES];
            let mut ys = [0.0; LANES];
            for lane in 0..LANES {
                let pick = |rng: &mut rand_chacha::ChaCha8Rng, lo: f64, hi: f64| {
                    if round % 4 == 0 && rng.random_bool(0.3) {
                        special[rng.random_range(0..special.len())]
                    } else {
                        rng.random_range(lo..hi)
                    }
                };
                xs[lane] = pick(&mut rng, -1.5, 8.5);
                ys[lane] = pick(&mut rng, 1.0, 9.0);
            }
            layers.sample_spheres(&xs, &ys, &mut batch);
            for lane in 0..LANES {
                let expected = if lane < robot.spheres.len() {
                    layers.planar(lane, xs[lane], ys[lane])
                } else {
                    PlanarDistance::INVALID
                };
                let found = batch.get(lane);
                let bits = |d: &PlanarDistance| {
                    [
                        d.distance.to_bits(),
                        d.gradient[0].to_bits(),
                        d.gradient[1].to_bits(),
                        d.hessian[0].to_bits(),
                        d.hessian[1].to_bits(),
                        d.hessian[2].to_bits(),
                    ]
                };
                assert_eq!(
                    bits(&found),
                    bits(&expected),
                    "lane {lane} at ({}, {}): {found:?} vs {expected:?}",
                    xs[lane],
                    ys[lane]
                );
            }
        }
    }

    #[test]
    fn bad_buffers_heights_robots_and_queries_are_named() {
        let mut robot = crate::kinematics::tests::test_robot();
        let bytes = table();
        let view = EsdfView::from_bytes(&bytes).unwrap();
        let needed = EsdfLayers::required_len(&view, &robot);
        let mut short = vec![0.0f32; needed - 1];
        assert_eq!(
            EsdfLayers::build(&view, &robot, &mut short).unwrap_err(),
            EsdfLayersError::BufferTooSmall {
                needed,
                found: needed - 1
            }
        );
        let mut buffer = vec![0.0f32; needed];
        let layers = EsdfLayers::build(&view, &robot, &mut buffer).unwrap();
        // Unknown sphere and non-finite points: invalid, never NaN.
        for (sphere, p) in [
            (4, Vector3::new(1.0, 3.0, 0.4)),
            (0, Vector3::new(f64::NAN, 3.0, 2.3)),
        ] {
            let (d, g, h) = layers.distance_hessian(sphere, &p);
            assert_eq!(d, INVALID_QUERY_DISTANCE);
            assert!(g.iter().chain(h.iter()).all(|v| *v == 0.0));
        }
        // Another table: same geometry, other content.
        let mut changed = table();
        changed[HEADER_LEN] ^= 1;
        let n = changed.len();
        let crc = checksum(&changed[..n - TRAILER_LEN]);
        changed[n - TRAILER_LEN..].copy_from_slice(&crc.to_le_bytes());
        let other_view = EsdfView::from_bytes(&changed).unwrap();
        assert_eq!(
            layers.check(&other_view, &robot).unwrap_err(),
            EsdfLayersError::TableMismatch
        );
        let mut other = robot.clone();
        other.spheres[1].offset[2] = 1.5;
        assert_eq!(
            layers.check(&view, &other).unwrap_err(),
            EsdfLayersError::RobotMismatch
        );
        robot.spheres[2].offset[2] = 2.9;
        let mut buffer = vec![0.0f32; EsdfLayers::required_len(&view, &robot)];
        assert_eq!(
            EsdfLayers::build(&view, &robot, &mut buffer).unwrap_err(),
            EsdfLayersError::HeightOutsideTable {
                sphere: 2,
                height: 2.9
            }
        );
    }
}
