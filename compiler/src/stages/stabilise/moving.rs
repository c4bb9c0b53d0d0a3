//! The moving-region mask: the static mask of R+X excludes whatever moves, not only the hand.
//! The paper gets its static parts from CLIPSeg; here they come from the geometry itself. After
//! a frame's pose is estimated, every sampled depth point is compared with the clip's first
//! frame under that camera motion ([`icp::residuals`](super::icp::residuals)): a static point
//! lands on the reference surface (within the depth noise), a point on a door that swung, a
//! carried object or an unmasked sleeve does not. The evidence is pooled in a coarse grid of
//! cells and grown into connected regions with hysteresis, in space (a cell with a weaker
//! residual joins a region seeded by clearly moved cells) and in time (a region found in the
//! previous frame persists while its residuals stay above the weak threshold), so one noisy
//! cell is no region and a mover stays masked as it slows down. The regions are then left out
//! of the point tracks, of the re-seeding and of the ICP fit, and the pose is re-estimated.
//!
//! A mover is caught while it is still a minority of the frame's residuals: as it starts to
//! move (doors, lids and carried objects start at rest in a clip's first frame) the estimate
//! is still held by the background, so its residuals stand out; once masked it cannot pull the
//! estimate when it later fills the view. A mask that would cover most of the observed cells
//! means the estimate itself is off (it followed the mover), not that the scene moved; it is
//! not taken and the previous mask stays.
//!
//! ```
//! use rpx_compiler::stages::stabilise::icp::Residual;
//! use rpx_compiler::stages::stabilise::moving::{MovingMask, MovingParams};
//! let p = MovingParams::default();
//! // 160×120 px in 4 px cells: a block of points 5 cm off the reference in the top-left corner.
//! let res: Vec<Residual> = (0..120u32).step_by(2).flat_map(|y| (0..160u32).step_by(2).map(move |x| {
//!     let r = if x < 48 && y < 32 { 0.05 } else { 0.001 };
//!     Residual { x, y, z: 1.0, r: Some(r) }
//! })).collect();
//! let (m, taken) = MovingMask::new(160, 120, &p).update(&res, &p);
//! assert!(taken);
//! assert!(m.contains(4, 4) && m.contains(44, 28) && !m.contains(60, 40));
//! ```
use std::collections::VecDeque;

use super::icp::Residual;

/// Settings of the moving-region mask.
#[derive(Clone, Debug, PartialEq)]
pub struct MovingParams {
    /// Grid cells across the image's width (cells are square).
    pub cells_across: usize,
    /// A point moved when its residual exceeds max(`min_residual_m`, `depth_sigmas` · σ(z)).
    pub min_residual_m: f64,
    /// Depth noise σ(z) = `sigma_m_per_m2` · z² (structured light and stereo grow with z²).
    pub sigma_m_per_m2: f64,
    pub depth_sigmas: f64,
    /// A cell is a seed where at least this fraction of its associated points moved; it joins a
    /// region where that many exceed half the threshold.
    pub cell_fraction: f64,
    /// Fewest associated points that make a cell observed.
    pub min_cell_points: usize,
    /// A region needs this many seed (or previously moving) cells.
    pub min_region_cells: usize,
    /// A mask over more than this fraction of the observed cells is not taken.
    pub max_fraction: f64,
    /// The mask is grown by this many cells where it is applied (what moves between frames).
    pub dilate_cells: usize,
    /// A frame's tracked estimate resting on fewer inlier points than this may follow a mover:
    /// ICP started from the last pose may replace it even along directions the depth leaves free.
    pub weak_track_inliers: usize,
}

impl Default for MovingParams {
    fn default() -> Self {
        MovingParams {
            cells_across: 40,
            min_residual_m: 0.015,
            sigma_m_per_m2: 0.003,
            depth_sigmas: 3.0,
            cell_fraction: 0.5,
            min_cell_points: 3,
            min_region_cells: 3,
            max_fraction: 0.5,
            dilate_cells: 1,
            weak_track_inliers: 30,
        }
    }
}

impl MovingParams {
    /// The residual above which a point at depth `z` moved.
    pub fn threshold(&self, z: f32) -> f32 {
        (self.min_residual_m.max(self.depth_sigmas * self.sigma_m_per_m2 * (z as f64) * (z as f64))) as f32
    }
}

/// Moving cells of one frame (a `cols`×`rows` grid of `cell`-pixel squares).
#[derive(Clone, Debug, PartialEq)]
pub struct MovingMask {
    pub width: usize,
    pub height: usize,
    pub cell: usize,
    pub cols: usize,
    pub rows: usize,
    pub cells: Vec<bool>,
    /// Cells with enough associated points in the last update.
    pub observed: usize,
}

impl MovingMask {
    /// Nothing moving, for a `width`×`height` image.
    pub fn new(width: usize, height: usize, p: &MovingParams) -> MovingMask {
        let cell = (width / p.cells_across.max(1)).max(2);
        let (cols, rows) = (width.div_ceil(cell), height.div_ceil(cell));
        MovingMask { width, height, cell, cols, rows, cells: vec![false; cols * rows], observed: 0 }
    }

    pub fn is_empty(&self) -> bool {
        !self.cells.iter().any(|&c| c)
    }

    /// Moving cells over observed cells (0 with none observed).
    pub fn fraction(&self) -> f32 {
        self.cells.iter().filter(|&&c| c).count() as f32 / self.observed.max(1) as f32
    }

    /// Whether pixel (x, y) is in a moving cell.
    pub fn contains(&self, x: usize, y: usize) -> bool {
        x < self.width && y < self.height && self.cells[(y / self.cell) * self.cols + x / self.cell]
    }

    /// Row-major pixel mask (true = moving) with the cells grown by `dilate` cells.
    pub fn pixels(&self, dilate: usize) -> Vec<bool> {
        let grown = self.dilated(dilate);
        let mut m = vec![false; self.width * self.height];
        for y in 0..self.height {
            let row = (y / self.cell) * self.cols;
            for x in 0..self.width {
                m[y * self.width + x] = grown[row + x / self.cell];
            }
        }
        m
    }

    fn dilated(&self, r: usize) -> Vec<bool> {
        if r == 0 {
            return self.cells.clone();
        }
        let mut out = vec![false; self.cells.len()];
        for cy in 0..self.rows {
            for cx in 0..self.cols {
                if self.cells[cy * self.cols + cx] {
                    for y in cy.saturating_sub(r)..=(cy + r).min(self.rows - 1) {
                        for x in cx.saturating_sub(r)..=(cx + r).min(self.cols - 1) {
                            out[y * self.cols + x] = true;
                        }
                    }
                }
            }
        }
        out
    }

    /// This frame's mask from its residuals (see the module docs), `self` being the previous
    /// frame's; and whether it was taken (false: it would cover more than `max_fraction` of the
    /// observed cells, and the previous mask is returned).
    pub fn update(&self, res: &[Residual], p: &MovingParams) -> (MovingMask, bool) {
        let n = self.cells.len();
        // Per cell: associated points, points over the threshold, points over half of it.
        let (mut assoc, mut strong, mut weak) = (vec![0u32; n], vec![0u32; n], vec![0u32; n]);
        for q in res {
            let (x, y) = (q.x as usize, q.y as usize);
            let Some(r) = q.r else { continue };
            if x >= self.width || y >= self.height {
                continue;
            }
            let c = (y / self.cell) * self.cols + x / self.cell;
            let t = p.threshold(q.z);
            assoc[c] += 1;
            if r > t {
                strong[c] += 1;
            }
            if r > 0.5 * t {
                weak[c] += 1;
            }
        }
        let observed: Vec<bool> = assoc.iter().map(|&a| a as usize >= p.min_cell_points.max(1)).collect();
        let frac = |k: &[u32], c: usize| observed[c] && k[c] as f64 >= p.cell_fraction * assoc[c] as f64;
        // Seeds: clearly moved now, or moving in the previous frame and still above the weak
        // threshold (or not observed now: no evidence that it stopped).
        let seed: Vec<bool> = (0..n).map(|c| frac(&strong, c) || (self.cells[c] && (frac(&weak, c) || !observed[c]))).collect();
        let member: Vec<bool> = (0..n).map(|c| seed[c] || frac(&weak, c)).collect();
        let mut cells = vec![false; n];
        let mut seen = vec![false; n];
        let mut queue = VecDeque::new();
        for start in 0..n {
            if !member[start] || seen[start] {
                continue;
            }
            // One 8-connected region of member cells.
            let mut region = vec![start];
            seen[start] = true;
            queue.push_back(start);
            while let Some(c) = queue.pop_front() {
                let (cx, cy) = (c % self.cols, c / self.cols);
                for y in cy.saturating_sub(1)..=(cy + 1).min(self.rows - 1) {
                    for x in cx.saturating_sub(1)..=(cx + 1).min(self.cols - 1) {
                        let d = y * self.cols + x;
                        if member[d] && !seen[d] {
                            seen[d] = true;
                            region.push(d);
                            queue.push_back(d);
                        }
                    }
                }
            }
            if region.iter().filter(|&&c| seed[c]).count() >= p.min_region_cells.max(1) {
                for c in region {
                    cells[c] = true;
                }
            }
        }
        let n_obs = observed.iter().filter(|&&o| o).count();
        let moving = cells.iter().zip(&observed).filter(|(m, o)| **m && **o).count();
        if n_obs > 0 && moving as f64 > p.max_fraction * n_obs as f64 {
            return (MovingMask { observed: n_obs, ..self.clone() }, false);
        }
        (MovingMask { cells, observed: n_obs, ..self.clone() }, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(w: u32, h: u32, r: impl Fn(u32, u32) -> Option<f32>) -> Vec<Residual> {
        (0..h).step_by(2).flat_map(|y| (0..w).step_by(2).map(move |x| (x, y))).map(|(x, y)| Residual { x, y, z: 1.0, r: r(x, y) }).collect()
    }

    #[test]
    fn one_noisy_cell_is_no_region_and_a_weak_rim_joins_a_seeded_one() {
        let p = MovingParams::default();
        let m0 = MovingMask::new(160, 120, &p);
        assert_eq!(m0.cell, 4);
        // A single cell of large residuals: noise.
        let (m, _) = m0.update(&grid(160, 120, |x, y| Some(if x < 4 && y < 4 { 0.1 } else { 0.0 })), &p);
        assert!(m.is_empty());
        // A 5×5-cell block moved 5 cm, with a rim of 1 cm (over half the 1.5 cm threshold).
        let res = grid(160, 120, |x, y| {
            let (cx, cy) = (x / 4, y / 4);
            Some(if (10..15).contains(&cx) && (10..15).contains(&cy) { 0.05 } else if (9..16).contains(&cx) && (9..16).contains(&cy) { 0.01 } else { 0.002 })
        });
        let (m, taken) = m0.update(&res, &p);
        assert!(taken);
        assert_eq!(m.cells.iter().filter(|&&c| c).count(), 49, "the block and its weak rim");
        assert!(m.contains(38, 38) && !m.contains(70, 70));
        // Next frame: the block's residuals drop to the weak level; it persists (hysteresis),
        // while a new weak-only patch elsewhere does not start a region.
        let res = grid(160, 120, |x, y| {
            let (cx, cy) = (x / 4, y / 4);
            let block = (10..15).contains(&cx) && (10..15).contains(&cy);
            let other = (30..35).contains(&cx) && (20..25).contains(&cy);
            Some(if block || other { 0.01 } else { 0.002 })
        });
        let (m2, _) = m.update(&res, &p);
        assert!(m2.contains(48, 48) && !m2.contains(130, 90));
        // And once they are back on the reference it is released.
        let (m3, _) = m2.update(&grid(160, 120, |_, _| Some(0.001)), &p);
        assert!(m3.is_empty());
        // Points without association keep a previous region (no evidence), start none.
        let (m4, _) = m.update(&grid(160, 120, |x, y| if x < 80 && y < 80 { None } else { Some(0.001) }), &p);
        assert!(m4.contains(48, 48));
        let pix = m4.pixels(1);
        assert!(pix[36 * 160 + 36] && !pix[80 * 160 + 100]);
    }

    #[test]
    fn a_mask_over_most_of_the_view_is_not_taken() {
        let p = MovingParams::default();
        let m0 = MovingMask::new(160, 120, &p);
        let (m, taken) = m0.update(&grid(160, 120, |x, _| Some(if x < 120 { 0.05 } else { 0.0 })), &p);
        assert!(!taken && m.is_empty(), "the estimate followed the mover: keep the previous mask");
        // The threshold follows the depth noise beyond the floor.
        assert!((p.threshold(1.0) - 0.015).abs() < 1e-6 && p.threshold(3.0) > 0.08);
    }
}
