//! Scalar density fields on voxel grids: read from OpenVDB files ([`DensityGrid::from_vdb`])
//! or sampled from a function ([`DensityGrid::from_fn`]), with trilinear interpolation, an
//! index-to-world transform, exact line integrals, and a coarse [`MajorantGrid`] walked
//! by 3D-DDA ([`Dda`]).
//!
//! # Contract
//! * **Sample positions.** Voxel `(i, j, k)` holds the density *at* the integer index
//!   coordinate `(i, j, k)` (OpenVDB's convention: voxel centres at integer index
//!   coordinates; there is no half-voxel offset). Between them the field is the trilinear
//!   interpolation of the 8 surrounding voxels, so it is continuous, piecewise cubic along
//!   a line, and reproduces affine fields exactly.
//! * **Support.** The field is defined on an index-space box, the *support*: for a VDB,
//!   the active voxels' bounding box grown by one voxel on every side (exactly where
//!   trilinear interpolation can see an active voxel); for [`DensityGrid::from_fn`], the
//!   sample lattice `[0, dims - 1]`. Outside the support the density is 0, so every
//!   medium built on a grid is bounded.
//! * **Transform.** `world = transform * vdb_index_to_world * index`, where the VDB's own
//!   map (scale and translation) is composed with the caller's scene transform (any
//!   invertible affine `Mat4`). Densities are not rescaled by the transform: a medium
//!   multiplies them by its coefficients per world unit.
//! * **Values** are finite and non-negative. Negative values in a VDB (simulation noise)
//!   are clamped to 0 and counted in [`GridInfo::clamped_negative`]; non-finite ones are
//!   an error.
//!
//! # Design and memory
//! Storage is a dense array of 8^3 *bricks* over the support, aligned to OpenVDB's leaf
//! grid: one `u32` slot per brick, which either names a data brick (512 `f32`, a VDB
//! leaf: 2 KiB) or a constant (tiles and empty space: no voxel storage). Real smoke
//! (a few hundred voxels across, mostly empty) costs 2 KiB per stored leaf plus 4 bytes
//! per 512 voxels of bounding box: for a 512^3 box that is 1 MiB of slots, against
//! 512 MiB for a dense array. Lookup is O(1) (no hashing, no tree descent). Grids whose
//! support would need more than 2^24 bricks (an 8.6e9-voxel box) are refused.

mod dda;
mod majorant;
mod vdb;
pub mod vol;

pub use dda::Dda;
pub use majorant::{DEFAULT_MAJORANT_CELL, MajorantGrid};
pub use vdb::{VdbGridEntry, list_grids};

use crate::error::{Error, Result};
use crate::math::{Aabb, IVec3, Mat4, UVec3, Vec3};
use glam::{DMat4, DVec3};
use std::collections::HashMap;
use std::path::Path;

/// Voxels per brick side (OpenVDB's leaf size).
const BRICK: i32 = 8;
/// The number of 8^3 bricks a dense `dims` lattice needs, or the error naming the limit.
fn check_brick_count(dims: UVec3) -> Result<u64> {
    let b = (dims.as_u64vec3() + glam::U64Vec3::splat(BRICK as u64 - 1)) / BRICK as u64;
    let count = b.x.saturating_mul(b.y).saturating_mul(b.z);
    if count > MAX_BRICKS {
        return Err(Error::invalid(
            "",
            "dims",
            format!("at most {MAX_BRICKS} bricks of 8^3 voxels"),
            format!("{dims}"),
        ));
    }
    Ok(count)
}

/// Voxels per brick.
const BRICK_VOXELS: usize = 512;
/// Slot flag: the low bits index [`DensityGrid::consts`], not a data brick.
const CONST_BIT: u32 = 1 << 31;
/// Most bricks a grid's support may span.
const MAX_BRICKS: u64 = 1 << 24;

/// A scalar density field on a voxel grid (see the module documentation).
#[derive(Clone)]
pub struct DensityGrid {
    name: String,
    index_to_world: Mat4,
    world_to_index: Mat4,
    /// Support in index space (density 0 outside).
    support_lo: Vec3,
    support_hi: Vec3,
    /// Index coordinate of the first voxel of brick (0, 0, 0) (a multiple of 8 for VDBs).
    brick_origin: IVec3,
    /// Bricks per axis.
    brick_dims: IVec3,
    /// One slot per brick, z fastest: a data brick index or `CONST_BIT | const index`.
    slots: Vec<u32>,
    /// Data bricks, 512 values each, offset `64 x + 8 y + z`.
    bricks: Vec<f32>,
    /// Constant values of tile and empty bricks (`consts[0] == 0`).
    consts: Vec<f32>,
    /// Largest value anywhere in the storage.
    max_value: f32,
    /// Range of the active values.
    active_range: (f32, f32),
    active_voxels: u64,
    active_bbox: (IVec3, IVec3),
    clamped_negative: u64,
}

/// What `hashbeam info` prints about a grid.
#[derive(Clone, Debug, PartialEq)]
pub struct GridInfo {
    /// Grid name (`from_fn` grids are named `function`).
    pub name: String,
    /// Voxels per axis of the active bounding box.
    pub dims: UVec3,
    /// World length of one voxel step along each index axis (scene units).
    pub voxel_size: Vec3,
    /// Smallest active value.
    pub min: f32,
    /// Largest active value.
    pub max: f32,
    /// Number of active voxels (leaf voxels and tile volumes).
    pub active_voxels: u64,
    /// World bounds of the field's support (scene units).
    pub bounds: Aabb,
    /// Negative values clamped to 0 while reading.
    pub clamped_negative: u64,
    /// Bytes the grid allocated.
    pub memory_bytes: usize,
}

impl DensityGrid {
    /// Reads the scalar float grid `grid_name` of an OpenVDB file and places it in the
    /// scene with `transform` (applied after the file's own index-to-world map).
    ///
    /// # Errors
    /// [`Error::Io`] with the path when the file cannot be read; [`Error::Format`] naming
    /// the file when it is truncated or corrupt, holds no grid of that name (the message
    /// lists the grids it holds), the grid is not a scalar float grid, has no active
    /// voxels, a non-zero background, non-finite values or an unsupported transform, or
    /// spans too many voxels; [`Error::Invalid`] (field `transform`) when `transform`
    /// is not an invertible affine matrix.
    pub fn from_vdb(path: &Path, grid_name: &str, transform: Mat4) -> Result<DensityGrid> {
        let g = vdb::read_grid(path, grid_name)?;
        let Some((lo, hi)) = g.active_bbox else {
            return Err(Error::format(
                path,
                format!("grid `{grid_name}` has no active voxels"),
            ));
        };
        let support_lo = lo - IVec3::ONE;
        let support_hi = hi + IVec3::ONE;
        let brick_origin = floor_div(support_lo, BRICK) * BRICK;
        let brick_end = floor_div(support_hi, BRICK) + IVec3::ONE;
        let brick_dims = brick_end - floor_div(support_lo, BRICK);
        let count = brick_dims.as_i64vec3();
        let count = count.x * count.y * count.z;
        if count as u64 > MAX_BRICKS {
            return Err(Error::format(
                path,
                format!(
                    "grid `{grid_name}`: active voxels span {} x {} x {} voxels, more than \
                     this renderer's limit of {MAX_BRICKS} bricks of 8^3 voxels",
                    hi.x as i64 - lo.x as i64 + 1,
                    hi.y as i64 - lo.y as i64 + 1,
                    hi.z as i64 - lo.z as i64 + 1
                ),
            ));
        }
        let mut grid = DensityGrid {
            name: grid_name.to_string(),
            index_to_world: Mat4::IDENTITY,
            world_to_index: Mat4::IDENTITY,
            support_lo: support_lo.as_vec3(),
            support_hi: support_hi.as_vec3(),
            brick_origin,
            brick_dims,
            slots: vec![CONST_BIT; count as usize],
            bricks: Vec::with_capacity(g.leaf_origins.len() * BRICK_VOXELS),
            consts: vec![0.0],
            max_value: 0.0,
            active_range: (f32::INFINITY, f32::NEG_INFINITY),
            active_voxels: g.active_voxels,
            active_bbox: (lo, hi),
            clamped_negative: 0,
        };
        grid.set_transform(transform * g.index_to_world)?;
        let mut const_ids: HashMap<u32, u32> = HashMap::from([(0.0f32.to_bits(), 0)]);
        // tiles: constant bricks (clipped to the brick grid)
        for t in &g.tiles {
            let mut value = t.value;
            if value < 0.0 {
                grid.clamped_negative += (t.size as u64).pow(3);
                value = 0.0;
            }
            if t.active {
                grid.widen_active(value);
            }
            let id = *const_ids.entry(value.to_bits()).or_insert_with(|| {
                grid.consts.push(value);
                (grid.consts.len() - 1) as u32
            });
            let b0 = (floor_div(t.origin, BRICK) * BRICK - brick_origin) / BRICK;
            let b1 = b0 + IVec3::splat(t.size / BRICK);
            let lo_b = b0.max(IVec3::ZERO);
            let hi_b = b1.min(brick_dims);
            for bx in lo_b.x..hi_b.x {
                for by in lo_b.y..hi_b.y {
                    for bz in lo_b.z..hi_b.z {
                        let s = grid.slot_index(IVec3::new(bx, by, bz));
                        grid.slots[s] = CONST_BIT | id;
                    }
                }
            }
        }
        // leaves: data bricks (those outside the brick grid hold only inactive voxels)
        for (li, &origin) in g.leaf_origins.iter().enumerate() {
            let b = (origin - brick_origin) / BRICK;
            if (origin - brick_origin).cmplt(IVec3::ZERO).any() || b.cmpge(brick_dims).any() {
                continue;
            }
            let src = &g.values[li * BRICK_VOXELS..(li + 1) * BRICK_VOXELS];
            let mask = &g.active_masks[li * 8..li * 8 + 8];
            let id = (grid.bricks.len() / BRICK_VOXELS) as u32;
            for (k, &v) in src.iter().enumerate() {
                let v = if v < 0.0 {
                    grid.clamped_negative += 1;
                    0.0
                } else {
                    v
                };
                if mask[k >> 6] >> (k & 63) & 1 == 1 {
                    grid.widen_active(v);
                }
                grid.bricks.push(v);
            }
            let s = grid.slot_index(b);
            grid.slots[s] = id;
        }
        grid.finish_max();
        Ok(grid)
    }

    /// A grid sampling `f` (world position to density) on a `dims` lattice spanning
    /// `bounds`: voxel `(i, j, k)` sits at `bounds.min + (i, j, k) * extent / (dims - 1)`,
    /// so the lattice's corner voxels lie on the corners of `bounds`, and the support is
    /// exactly `bounds`. For tests and analytic fields.
    ///
    /// # Errors
    /// [`Error::Invalid`] (field `dims`, `bounds` or `density`) when a dimension is below
    /// 2, the box is empty, flat or not finite, the grid would be too large, or `f`
    /// returns a negative or non-finite value.
    pub fn from_fn(
        bounds: Aabb,
        dims: UVec3,
        mut f: impl FnMut(Vec3) -> f32,
    ) -> Result<DensityGrid> {
        if dims.cmplt(UVec3::splat(2)).any() {
            return Err(Error::invalid(
                "",
                "dims",
                "at least 2 samples per axis",
                format!("{dims}"),
            ));
        }
        let ext = bounds.extent();
        if !(ext.is_finite() && bounds.min.is_finite() && ext.cmpgt(Vec3::ZERO).all()) {
            return Err(Error::invalid(
                "",
                "bounds",
                "a finite box with positive extent on every axis",
                format!("{:?}..{:?}", bounds.min, bounds.max),
            ));
        }
        let step = ext / (dims - UVec3::ONE).as_vec3();
        let lattice = Mat4::from_translation(bounds.min) * Mat4::from_scale(step);
        let n = dims;
        let mut values = Vec::with_capacity(n.as_u64vec3().element_product().min(1 << 27) as usize);
        // refuse an oversized lattice before sampling it
        check_brick_count(dims)?;
        for k in 0..n.z {
            for j in 0..n.y {
                for i in 0..n.x {
                    let ijk = UVec3::new(i, j, k).as_vec3();
                    values.push(f(lattice.transform_point3(ijk)));
                }
            }
        }
        Self::from_dense("function", dims, &values, lattice)
    }

    /// A grid from dense voxel values, `values[(k * dims.y + j) * dims.x + i]` the
    /// density at index `(i, j, k)`, placed by `index_to_world`; the support is the
    /// lattice `[0, dims - 1]`. The one dense constructor ([`DensityGrid::from_fn`] and
    /// the `.vol` reader use it).
    ///
    /// ```
    /// use hashbeam::math::{Mat4, UVec3, Vec3};
    /// use hashbeam::volume::DensityGrid;
    /// let g = DensityGrid::from_dense("d", UVec3::new(2, 2, 2), &[1.0; 8], Mat4::IDENTITY)
    ///     .unwrap();
    /// assert_eq!(g.density(Vec3::splat(0.5)), 1.0);
    /// ```
    ///
    /// # Errors
    /// [`Error::Invalid`] (field `dims`, `density` or `transform`) when a dimension is
    /// below 2, `values` has another length, the grid would be too large, a value is
    /// negative or not finite, or the transform is not invertible and affine.
    pub fn from_dense(
        name: &str,
        dims: UVec3,
        values: &[f32],
        index_to_world: Mat4,
    ) -> Result<DensityGrid> {
        if dims.cmplt(UVec3::splat(2)).any() {
            return Err(Error::invalid(
                "",
                "dims",
                "at least 2 samples per axis",
                format!("{dims}"),
            ));
        }
        let count = check_brick_count(dims)?;
        if values.len() as u64 != dims.as_u64vec3().element_product() {
            return Err(Error::invalid(
                "",
                "density",
                format!("{} values ({dims})", dims.as_u64vec3().element_product()),
                format!("{} values", values.len()),
            ));
        }
        let n = dims.as_ivec3();
        let brick_dims = (n + IVec3::splat(BRICK - 1)) / BRICK;
        let mut grid = DensityGrid {
            name: name.to_string(),
            index_to_world: Mat4::IDENTITY,
            world_to_index: Mat4::IDENTITY,
            support_lo: Vec3::ZERO,
            support_hi: (n - IVec3::ONE).as_vec3(),
            brick_origin: IVec3::ZERO,
            brick_dims,
            slots: (0..count as u32).collect(),
            bricks: vec![0.0; count as usize * BRICK_VOXELS],
            consts: vec![0.0],
            max_value: 0.0,
            active_range: (f32::INFINITY, f32::NEG_INFINITY),
            active_voxels: dims.as_u64vec3().element_product(),
            active_bbox: (IVec3::ZERO, n - IVec3::ONE),
            clamped_negative: 0,
        };
        grid.set_transform(index_to_world)?;
        let mut it = values.iter();
        for k in 0..n.z {
            for j in 0..n.y {
                for i in 0..n.x {
                    let v = *it.next().unwrap_or(&0.0);
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(Error::invalid(
                            "",
                            "density",
                            "finite values >= 0",
                            format!("{v} at voxel ({i}, {j}, {k})"),
                        ));
                    }
                    let ijk = IVec3::new(i, j, k);
                    grid.widen_active(v);
                    let s = grid.slots[grid.slot_index(ijk / BRICK)] as usize;
                    grid.bricks[s * BRICK_VOXELS + local_offset(ijk)] = v;
                }
            }
        }
        grid.finish_max();
        Ok(grid)
    }

    fn set_transform(&mut self, index_to_world: Mat4) -> Result<()> {
        let m = index_to_world;
        let affine = m.row(3) == glam::Vec4::new(0.0, 0.0, 0.0, 1.0);
        let det = m.determinant();
        let inv = m.inverse();
        if !(affine && m.is_finite() && det.is_finite() && det != 0.0 && inv.is_finite()) {
            return Err(Error::invalid(
                "",
                "transform",
                "an invertible affine matrix",
                format!("{:?}", m.to_cols_array_2d()),
            ));
        }
        self.index_to_world = m;
        self.world_to_index = inv;
        Ok(())
    }

    fn widen_active(&mut self, v: f32) {
        self.active_range.0 = self.active_range.0.min(v);
        self.active_range.1 = self.active_range.1.max(v);
    }

    fn finish_max(&mut self) {
        let used_consts = self
            .slots
            .iter()
            .filter(|&&s| s & CONST_BIT != 0)
            .map(|&s| self.consts[(s & !CONST_BIT) as usize]);
        self.max_value = self
            .bricks
            .iter()
            .copied()
            .chain(used_consts)
            .fold(0.0f32, f32::max);
    }

    #[inline]
    fn slot_index(&self, b: IVec3) -> usize {
        debug_assert!(b.cmpge(IVec3::ZERO).all() && b.cmplt(self.brick_dims).all());
        ((b.x * self.brick_dims.y + b.y) * self.brick_dims.z + b.z) as usize
    }

    /// The stored value of voxel `ijk` (index space); 0 outside the storage.
    #[inline]
    pub fn voxel(&self, ijk: IVec3) -> f32 {
        let r = ijk - self.brick_origin;
        let b: IVec3 = r >> IVec3::splat(3);
        if r.cmplt(IVec3::ZERO).any() || b.cmpge(self.brick_dims).any() {
            return 0.0;
        }
        let s = self.slots[self.slot_index(b)];
        if s & CONST_BIT != 0 {
            self.consts[(s & !CONST_BIT) as usize]
        } else {
            self.bricks[s as usize * BRICK_VOXELS + local_offset(r)]
        }
    }

    /// The 8 voxels of the lattice cell whose lowest corner is `i`, in the order
    /// `v[dx * 4 + dy * 2 + dz]`.
    #[inline]
    fn corners(&self, i: IVec3) -> [f32; 8] {
        let r = i - self.brick_origin;
        let b: IVec3 = r >> IVec3::splat(3);
        let l = r & IVec3::splat(7);
        if l.cmplt(IVec3::splat(7)).all()
            && r.cmpge(IVec3::ZERO).all()
            && b.cmplt(self.brick_dims).all()
        {
            // fast path: the cell lies inside one brick
            let s = self.slots[self.slot_index(b)];
            if s & CONST_BIT != 0 {
                return [self.consts[(s & !CONST_BIT) as usize]; 8];
            }
            let base = s as usize * BRICK_VOXELS + local_offset(l);
            let d = &self.bricks[base..base + 74];
            return [d[0], d[1], d[8], d[9], d[64], d[65], d[72], d[73]];
        }
        let mut v = [0.0; 8];
        for (c, out) in v.iter_mut().enumerate() {
            let o = IVec3::new((c >> 2) as i32, ((c >> 1) & 1) as i32, (c & 1) as i32);
            *out = self.voxel(i + o);
        }
        v
    }

    /// Density at an index-space point (trilinear; 0 outside the support).
    #[inline]
    pub fn density_index(&self, p: Vec3) -> f32 {
        if !(p.cmpge(self.support_lo).all() && p.cmple(self.support_hi).all()) {
            return 0.0;
        }
        let f = p.floor();
        let t = p - f;
        let v = self.corners(f.as_ivec3());
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let x00 = lerp(v[0], v[4], t.x);
        let x01 = lerp(v[1], v[5], t.x);
        let x10 = lerp(v[2], v[6], t.x);
        let x11 = lerp(v[3], v[7], t.x);
        let y0 = lerp(x00, x10, t.y);
        let y1 = lerp(x01, x11, t.y);
        lerp(y0, y1, t.z)
    }

    /// Density at a world point.
    #[inline]
    pub fn density(&self, p: Vec3) -> f32 {
        self.density_index(self.world_to_index.transform_point3(p))
    }

    /// Exact integral of the density along the world ray `o + t d` for `t` in
    /// `[t0, t1]` (units: density times the world length of `d` times the `t` range).
    ///
    /// Along a line, trilinear interpolation inside one lattice cell is a cubic in `t`,
    /// so the ray is split at the lattice cells (by [`Dda`]) and each piece is integrated
    /// with 2-point Gauss-Legendre, which is exact for cubics; sums are in `f64`. The
    /// only errors are `f32` rounding of the cell boundaries and of the stored values.
    pub fn integrate(&self, o: Vec3, d: Vec3, t0: f32, t1: f32) -> f64 {
        if t1.is_nan() || t0.is_nan() || t1 <= t0 {
            return 0.0;
        }
        let oi = self.world_to_index.transform_point3(o);
        let di = self.world_to_index.transform_vector3(d);
        let w2i: DMat4 = self.world_to_index.as_dmat4();
        let od = w2i.transform_point3(o.as_dvec3());
        let dd = w2i.transform_vector3(d.as_dvec3());
        let dims = (self.support_hi - self.support_lo)
            .as_ivec3()
            .max(IVec3::ONE);
        let Some(dda) = Dda::new(oi, di, t0, t1, self.support_lo, 1.0, dims) else {
            return 0.0;
        };
        let g = 0.5 / 3.0f64.sqrt();
        let mut sum = 0.0f64;
        for (cell, ta, tb) in dda {
            let base = (self.support_lo.as_ivec3() + cell).as_dvec3();
            let v = self.corners(base.as_ivec3());
            let (ta, tb) = (ta as f64, tb as f64);
            let (mid, half) = ((ta + tb) * 0.5, (tb - ta) * 0.5);
            for s in [-1.0, 1.0] {
                let t = mid + s * 2.0 * g * half;
                let p = od + dd * t - base;
                sum += half * trilinear_f64(&v, p);
            }
        }
        sum
    }

    /// Walks the index-space ray `o + t d` over `[t0, t1]` lattice cell by lattice cell
    /// (the cells between integer index coordinates, by [`Dda`]), calling
    /// `f(ta, tb, majorant)` for each piece inside the support, in order, until `f`
    /// returns false (then this returns false).
    ///
    /// `majorant` bounds the density *on the ray's own piece*, not on the whole cell:
    /// along a line the trilinear field of one cell is a cubic in `t`, a sum of products
    /// of three non-negative linear factors, and the largest of its four Bernstein
    /// coefficients on `[ta, tb]` bounds it there (the convex-hull property), within a
    /// constant factor of the true maximum (the degree is 3). A relative allowance for the `f32` rounding of the sample points is added
    /// (`6 eps (|p| + 1)` times the cell's largest corner). So a single very hot voxel
    /// raises the majorant only of the pieces that really pass near it, and tracking
    /// through them costs in proportion to the optical depth, not to the peak density.
    ///
    /// Cost O(lattice cells crossed), one 8-corner read each; no allocation.
    pub fn ray_majorants(
        &self,
        o: Vec3,
        d: Vec3,
        t0: f32,
        t1: f32,
        mut f: impl FnMut(f32, f32, f32) -> bool,
    ) -> bool {
        let dims = (self.support_hi - self.support_lo)
            .as_ivec3()
            .max(IVec3::ONE);
        let Some(dda) = Dda::new(o, d, t0, t1, self.support_lo, 1.0, dims) else {
            return true;
        };
        let lo = self.support_lo.as_ivec3();
        for (cell, ta, tb) in dda {
            if tb <= ta {
                continue;
            }
            let base = lo + cell;
            let v = self.corners(base);
            let vmax = v.iter().copied().fold(0.0f32, f32::max);
            if vmax == 0.0 {
                continue;
            }
            let b = base.as_vec3();
            let p0 = o + d * ta;
            let p1 = o + d * tb;
            let q0 = (p0 - b).clamp(Vec3::ZERO, Vec3::ONE).as_dvec3();
            let q1 = (p1 - b).clamp(Vec3::ZERO, Vec3::ONE).as_dvec3();
            let mut c = [0.0f64; 4];
            for (k, &val) in v.iter().enumerate() {
                if val == 0.0 {
                    continue;
                }
                // the corner's weight is a product of three linear factors in s in [0, 1]
                let mut fa = [0.0f64; 3];
                let mut fb = [0.0f64; 3];
                for a in 0..3 {
                    let bit = (k >> (2 - a)) & 1 == 1;
                    let (x0, x1) = (q0[a], q1[a]);
                    (fa[a], fb[a]) = if bit { (x0, x1) } else { (1.0 - x0, 1.0 - x1) };
                }
                let w = val as f64;
                c[0] += w * fa[0] * fa[1] * fa[2];
                c[1] += w * (fb[0] * fa[1] * fa[2] + fa[0] * fb[1] * fa[2] + fa[0] * fa[1] * fb[2])
                    / 3.0;
                c[2] += w * (fa[0] * fb[1] * fb[2] + fb[0] * fa[1] * fb[2] + fb[0] * fb[1] * fa[2])
                    / 3.0;
                c[3] += w * fb[0] * fb[1] * fb[2];
            }
            let bound = c.iter().copied().fold(0.0f64, f64::max);
            let scale = p0.abs().max(p1.abs()).max_element() + 1.0;
            let slack = 6.0 * f32::EPSILON as f64 * scale as f64 * vmax as f64;
            let maj = ((bound * (1.0 + 1e-6) + slack) as f32).min(vmax);
            if maj > 0.0 && !f(ta, tb, maj) {
                return false;
            }
        }
        true
    }

    /// Largest value of the voxels in the inclusive index box `[lo, hi]` (0 for voxels
    /// outside the storage). Constant bricks are taken whole, data bricks voxel by voxel.
    pub fn max_over(&self, lo: IVec3, hi: IVec3) -> f32 {
        let mut m = 0.0f32;
        let rlo = (lo - self.brick_origin).max(IVec3::ZERO);
        let rhi = (hi - self.brick_origin).min(self.brick_dims * BRICK - IVec3::ONE);
        if rlo.cmpgt(rhi).any() {
            return 0.0;
        }
        let (blo, bhi) = (rlo >> IVec3::splat(3), rhi >> IVec3::splat(3));
        for bx in blo.x..=bhi.x {
            for by in blo.y..=bhi.y {
                for bz in blo.z..=bhi.z {
                    let b = IVec3::new(bx, by, bz);
                    let s = self.slots[self.slot_index(b)];
                    if s & CONST_BIT != 0 {
                        m = m.max(self.consts[(s & !CONST_BIT) as usize]);
                        continue;
                    }
                    let l0 = (rlo - b * BRICK).max(IVec3::ZERO);
                    let l1 = (rhi - b * BRICK).min(IVec3::splat(BRICK - 1));
                    let d =
                        &self.bricks[s as usize * BRICK_VOXELS..(s as usize + 1) * BRICK_VOXELS];
                    for x in l0.x..=l1.x {
                        for y in l0.y..=l1.y {
                            for z in l0.z..=l1.z {
                                m = m.max(d[(x * 64 + y * 8 + z) as usize]);
                            }
                        }
                    }
                }
            }
        }
        m
    }

    /// Grid name (the VDB grid's, or `function`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Index-to-world matrix (the scene transform times the VDB's map).
    pub fn index_to_world(&self) -> Mat4 {
        self.index_to_world
    }

    /// World-to-index matrix.
    pub fn world_to_index(&self) -> Mat4 {
        self.world_to_index
    }

    /// Support in index space, `(lo, hi)`: the density is 0 outside.
    pub fn support(&self) -> (Vec3, Vec3) {
        (self.support_lo, self.support_hi)
    }

    /// World bounds of the support (the box around its 8 transformed corners).
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for c in 0..8 {
            let p = Vec3::new(
                if c & 4 != 0 {
                    self.support_hi.x
                } else {
                    self.support_lo.x
                },
                if c & 2 != 0 {
                    self.support_hi.y
                } else {
                    self.support_lo.y
                },
                if c & 1 != 0 {
                    self.support_hi.z
                } else {
                    self.support_lo.z
                },
            );
            b.grow(self.index_to_world.transform_point3(p));
        }
        b
    }

    /// Largest density anywhere (an upper bound of the field).
    pub fn max_value(&self) -> f32 {
        self.max_value
    }

    /// Number of active voxels.
    pub fn active_voxels(&self) -> u64 {
        self.active_voxels
    }

    /// Inclusive index bounding box of the active voxels.
    pub fn active_bbox(&self) -> (IVec3, IVec3) {
        self.active_bbox
    }

    /// Voxels per axis of the active bounding box.
    pub fn dims(&self) -> UVec3 {
        (self.active_bbox.1 - self.active_bbox.0 + IVec3::ONE).as_uvec3()
    }

    /// Bytes allocated by the grid.
    pub fn memory_bytes(&self) -> usize {
        self.slots.capacity() * 4 + self.bricks.capacity() * 4 + self.consts.capacity() * 4
    }

    /// Summary for `hashbeam info`.
    pub fn info(&self) -> GridInfo {
        let m = self.index_to_world;
        GridInfo {
            name: self.name.clone(),
            dims: self.dims(),
            voxel_size: Vec3::new(
                m.x_axis.truncate().length(),
                m.y_axis.truncate().length(),
                m.z_axis.truncate().length(),
            ),
            min: self.active_range.0,
            max: self.active_range.1,
            active_voxels: self.active_voxels,
            bounds: self.bounds(),
            clamped_negative: self.clamped_negative,
            memory_bytes: self.memory_bytes(),
        }
    }
}

impl std::fmt::Debug for DensityGrid {
    /// A summary (the voxel data would be megabytes).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DensityGrid")
            .field("name", &self.name)
            .field("dims", &self.dims())
            .field("support", &(self.support_lo, self.support_hi))
            .field("index_to_world", &self.index_to_world)
            .field("data_bricks", &(self.bricks.len() / BRICK_VOXELS))
            .field("max_value", &self.max_value)
            .field("active_voxels", &self.active_voxels)
            .finish_non_exhaustive()
    }
}

/// Offset of a voxel inside its brick (`64 x + 8 y + z`, OpenVDB's leaf order).
#[inline]
fn local_offset(r: IVec3) -> usize {
    (((r.x & 7) << 6) | ((r.y & 7) << 3) | (r.z & 7)) as usize
}

/// Componentwise floor division by a positive divisor.
#[inline]
fn floor_div(v: IVec3, d: i32) -> IVec3 {
    IVec3::new(v.x.div_euclid(d), v.y.div_euclid(d), v.z.div_euclid(d))
}

/// Trilinear interpolation of the corner values `v[dx * 4 + dy * 2 + dz]` at the local
/// coordinates `p` (not clamped: the cell's polynomial, also a little outside).
#[inline]
fn trilinear_f64(v: &[f32; 8], p: DVec3) -> f64 {
    let l = |a: f32, b: f32, t: f64| a as f64 + (b as f64 - a as f64) * t;
    let x00 = l(v[0], v[4], p.x);
    let x01 = l(v[1], v[5], p.x);
    let x10 = l(v[2], v[6], p.x);
    let x11 = l(v[3], v[7], p.x);
    let y0 = x00 + (x10 - x00) * p.y;
    let y1 = x01 + (x11 - x01) * p.y;
    y0 + (y1 - y0) * p.z
}
