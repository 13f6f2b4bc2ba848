//! A coarse grid of density majorants over a [`DensityGrid`], walked by [`Dda`], so that
//! tracking through sparse volumes samples each region at its own maximum instead of the
//! global one.
//!
//! # Contract
//! The cells are cubes of `cell` voxels in index space, from the grid's support corner.
//! A cell's majorant is the largest voxel value that trilinear interpolation can read
//! anywhere in the cell: for a cell covering the index box `[a, b]` that is every voxel
//! in `[floor(a), floor(b) + 1]`, which includes the neighbouring voxels across the
//! cell's upper faces. So `density(p) <= majorant(cell of p)` for every `p` in the
//! support (exactly, not up to sampling), and [`MajorantGrid::walk`] reports segments
//! `(t0, t1, majorant)` that tile the ray's part inside the support.
//!
//! # Cost
//! Building reads each voxel of the support about `(1 + 1/cell)^3` times, constant
//! (tile or empty) bricks once; memory is one `f32` per cell. A walk is O(cells crossed).

use super::{Dda, DensityGrid};
use crate::math::{IVec3, Vec3};

/// Default majorant cell side, in voxels: the leaf size. Smaller cells give tighter
/// majorants (fewer null collisions) but more DDA steps.
pub const DEFAULT_MAJORANT_CELL: u32 = 8;

/// Per-cell density majorants over a grid's support (see the module documentation).
#[derive(Clone, Debug)]
pub struct MajorantGrid {
    origin: Vec3,
    cell: f32,
    dims: IVec3,
    max: Vec<f32>,
    support_lo: Vec3,
    support_hi: Vec3,
    conservative: bool,
}

impl MajorantGrid {
    /// Builds the majorants of `grid` with cubic cells of `cell_voxels` voxels (at least 1).
    pub fn new(grid: &DensityGrid, cell_voxels: u32) -> MajorantGrid {
        let k = cell_voxels.max(1) as i32;
        let (lo, hi) = grid.support();
        let ext = (hi - lo).as_ivec3().max(IVec3::ONE);
        let dims = (ext + IVec3::splat(k - 1)) / k;
        let lo_i = lo.as_ivec3();
        let mut max = Vec::with_capacity((dims.x * dims.y * dims.z) as usize);
        for x in 0..dims.x {
            for y in 0..dims.y {
                for z in 0..dims.z {
                    let c = IVec3::new(x, y, z);
                    let a = lo_i + c * k;
                    // voxels read by interpolation anywhere in [a, a + k]
                    let b = a + IVec3::splat(k) + IVec3::ONE;
                    max.push(grid.max_over(a, b));
                }
            }
        }
        MajorantGrid {
            origin: lo,
            cell: k as f32,
            dims,
            max,
            support_lo: lo,
            support_hi: hi,
            conservative: true,
        }
    }

    /// A copy with every majorant multiplied by `factor`. A factor below 1 makes the
    /// majorants *not* conservative: tracking becomes biased. For tests that show the
    /// estimators detect it, and for diagnostics.
    pub fn scaled(&self, factor: f32) -> MajorantGrid {
        MajorantGrid {
            max: self.max.iter().map(|m| m * factor).collect(),
            conservative: self.conservative && factor >= 1.0,
            ..self.clone()
        }
    }

    /// False when the majorants were scaled below the true bound.
    pub fn is_conservative(&self) -> bool {
        self.conservative
    }

    /// Cells per axis.
    pub fn dims(&self) -> IVec3 {
        self.dims
    }

    /// Cell side in voxels.
    pub fn cell_voxels(&self) -> f32 {
        self.cell
    }

    /// The majorant of cell `c` (0 outside the grid).
    pub fn cell_max(&self, c: IVec3) -> f32 {
        if c.cmplt(IVec3::ZERO).any() || c.cmpge(self.dims).any() {
            return 0.0;
        }
        self.max[((c.x * self.dims.y + c.y) * self.dims.z + c.z) as usize]
    }

    /// The majorant at an index-space point (0 outside the support).
    pub fn at_index(&self, p: Vec3) -> f32 {
        if !(p.cmpge(self.support_lo).all() && p.cmple(self.support_hi).all()) {
            return 0.0;
        }
        let c = ((p - self.origin) / self.cell)
            .floor()
            .as_ivec3()
            .min(self.dims - IVec3::ONE);
        self.cell_max(c)
    }

    /// Walks the index-space ray `o + t d` over `[t_min, t_max]`, calling
    /// `f(t0, t1, majorant)` for consecutive segments inside the support, in order, until
    /// `f` returns false. Returns false when `f` stopped the walk. Outside the support
    /// the density is 0 and nothing is reported.
    #[inline]
    pub fn walk(
        &self,
        o: Vec3,
        d: Vec3,
        t_min: f32,
        t_max: f32,
        mut f: impl FnMut(f32, f32, f32) -> bool,
    ) -> bool {
        let support = crate::math::Aabb {
            min: self.support_lo,
            max: self.support_hi,
        };
        let Some((t0, t1)) = support.clip(o, d.recip(), t_min, t_max) else {
            return true;
        };
        let Some(dda) = Dda::new(o, d, t0, t1, self.origin, self.cell, self.dims) else {
            return true;
        };
        for (c, ta, tb) in dda {
            if tb > ta && !f(ta, tb, self.cell_max(c)) {
                return false;
            }
        }
        true
    }

    /// Bytes allocated.
    pub fn memory_bytes(&self) -> usize {
        self.max.capacity() * 4
    }
}
