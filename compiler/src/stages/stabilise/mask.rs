//! The static-scene mask of a frame: pixels with valid, locally smooth depth, minus the hand
//! (the convex hull of its 2D landmarks, dilated by a margin so the fingers' silhouettes stay
//! out) and minus its arm (a corridor from the wrist away from the fingers to the image border).
//!
//! The paper segments static parts with CLIPSeg ("floor", "wall", "table" minus "arm", "hand",
//! "person"); no such model ships offline and MediaPipe's person segmentation does not convert to
//! ONNX (MODELS.md), so moving parts other than the hand are found from the geometry instead
//! ([`super::moving`]).
//!
//! ```
//! use rpx_compiler::stages::stabilise::mask::HandMask;
//! let hand = [[40.0f32, 40.0], [60.0, 40.0], [60.0, 60.0], [40.0, 60.0]];
//! let m = HandMask::new(&[&hand[..]], 5.0);
//! assert!(m.contains(50.0, 50.0) && m.contains(64.0, 50.0) && !m.contains(70.0, 50.0));
//! ```

/// Convex hull (counter-clockwise in image coordinates, no repeated end point); Andrew's monotone
/// chain.
pub fn convex_hull(points: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut p: Vec<[f32; 2]> = points.iter().copied().filter(|q| q[0].is_finite() && q[1].is_finite()).collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f32; 2], a: [f32; 2], b: [f32; 2]| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<[f32; 2]> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f32; 2]>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// The hands of one frame as dilated convex polygons.
#[derive(Clone, Debug, Default)]
pub struct HandMask {
    hulls: Vec<Vec<[f32; 2]>>,
    margin: f32,
}

impl HandMask {
    /// One hull per hand from its 2D landmarks (pixels), grown by `margin` pixels.
    /// A hand given as the 21 MediaPipe landmarks also masks its arm: one hull of the hand and
    /// its [`arm_corridor`].
    pub fn new(hands: &[&[[f32; 2]]], margin: f32) -> Self {
        let hull = |h: &&[[f32; 2]]| match arm_corridor(h) {
            Some(arm) => convex_hull(&[*h, &arm[..]].concat()),
            None => convex_hull(h),
        };
        HandMask { hulls: hands.iter().map(hull).filter(|h| !h.is_empty()).collect(), margin: margin.max(0.0) }
    }

    pub fn is_empty(&self) -> bool {
        self.hulls.is_empty()
    }

    /// Inside a hull or within `margin` of it.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        self.hulls.iter().any(|h| inside_or_near(h, x, y, self.margin))
    }

    /// Row-major boolean image (true = hand) of `width`×`height`, rasterised per hull bounding box.
    pub fn rasterise(&self, width: usize, height: usize) -> Vec<bool> {
        let mut m = vec![false; width * height];
        for h in &self.hulls {
            let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
            for p in h {
                x0 = x0.min(p[0]);
                y0 = y0.min(p[1]);
                x1 = x1.max(p[0]);
                y1 = y1.max(p[1]);
            }
            let clampx = |v: f32| (v.max(0.0) as usize).min(width.saturating_sub(1));
            let clampy = |v: f32| (v.max(0.0) as usize).min(height.saturating_sub(1));
            if x1 + self.margin < 0.0 || y1 + self.margin < 0.0 || x0 - self.margin > width as f32 || y0 - self.margin > height as f32 {
                continue;
            }
            for y in clampy((y0 - self.margin).floor())..=clampy((y1 + self.margin).ceil()) {
                for x in clampx((x0 - self.margin).floor())..=clampx((x1 + self.margin).ceil()) {
                    if !m[y * width + x] && inside_or_near(h, x as f32, y as f32, self.margin) {
                        m[y * width + x] = true;
                    }
                }
            }
        }
        m
    }
}

/// The forearm (and the upper arm beyond it) of a hand given as the 21 MediaPipe landmarks: a
/// corridor from the wrist (landmark 0) away from the middle finger's MCP (landmark 9) to far
/// past the image border, as wide as the palm at the wrist and twice that at the far end (the
/// arm nears the camera). The arm moves with the hand, so points on it must not be tracked; the
/// hand's hull alone leaves it in the static mask. `None` for other landmark sets.
pub fn arm_corridor(hand: &[[f32; 2]]) -> Option<[[f32; 2]; 4]> {
    if hand.len() != 21 || hand.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return None;
    }
    let (wr, mcp) = (hand[0], hand[9]);
    let d = [wr[0] - mcp[0], wr[1] - mcp[1]];
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if n < 1e-3 {
        return None;
    }
    let u = [d[0] / n, d[1] / n];
    let perp = [-u[1], u[0]];
    let (half, far) = (n, 1.0e4f32);
    let at = |along: f32, side: f32| [wr[0] + along * u[0] + side * perp[0], wr[1] + along * u[1] + side * perp[1]];
    Some([at(0.0, -half), at(0.0, half), at(far, 2.0 * half), at(far, -2.0 * half)])
}

/// `mask` eroded by `r` pixels (Chebyshev): true only where the whole (2r+1)² square is true and
/// inside the image.
pub fn erode(mask: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    square_filter(mask, width, height, r, false)
}

/// `mask` dilated by `r` pixels (Chebyshev): true where any pixel of the (2r+1)² square is.
pub fn dilate(mask: &[bool], width: usize, height: usize, r: usize) -> Vec<bool> {
    square_filter(mask, width, height, r, true)
}

/// Separable (2r+1)² square filter: any (`grow`) or all (squares reaching outside: false).
fn square_filter(mask: &[bool], width: usize, height: usize, r: usize, grow: bool) -> Vec<bool> {
    if r == 0 || mask.len() != width * height {
        return mask.to_vec();
    }
    let pass = |src: &[bool], horizontal: bool| -> Vec<bool> {
        let mut out = vec![false; width * height];
        for y in 0..height {
            for x in 0..width {
                let (c, lim) = if horizontal { (x, width) } else { (y, height) };
                let at = |k: usize| if horizontal { src[y * width + k] } else { src[k * width + x] };
                out[y * width + x] = if grow {
                    (c.saturating_sub(r)..=(c + r).min(lim - 1)).any(at)
                } else {
                    c >= r && c + r < lim && (c - r..=c + r).all(at)
                };
            }
        }
        out
    };
    pass(&pass(mask, true), false)
}

fn inside_or_near(hull: &[[f32; 2]], x: f32, y: f32, margin: f32) -> bool {
    let n = hull.len();
    let dist2_seg = |a: [f32; 2], b: [f32; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 { (((x - a[0]) * dx + (y - a[1]) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let (px, py) = (a[0] + t * dx - x, a[1] + t * dy - y);
        px * px + py * py
    };
    if n == 1 {
        return dist2_seg(hull[0], hull[0]) <= margin * margin;
    }
    // Inside a counter-clockwise convex polygon: left of (or on) every edge.
    if n >= 3 && (0..n).all(|i| {
        let (a, b) = (hull[i], hull[(i + 1) % n]);
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) >= 0.0
    }) {
        return true;
    }
    (0..n).any(|i| dist2_seg(hull[i], hull[(i + 1) % n]) <= margin * margin)
}

/// Static mask: depth within [min_m, max_m], no depth step above `max_step` (relative to the
/// depth) to a 4-neighbour (so points are not lifted across silhouettes), and not in `hand`.
pub fn static_mask(depth_m: &[f32], width: usize, height: usize, min_m: f32, max_m: f32, max_step: f32, hand: &[bool]) -> Vec<bool> {
    let valid = |z: f32| z >= min_m && z <= max_m;
    let mut m = vec![false; width * height];
    for y in 1..height.saturating_sub(1) {
        for x in 1..width.saturating_sub(1) {
            let i = y * width + x;
            let z = depth_m[i];
            if !valid(z) || hand.get(i).copied().unwrap_or(false) {
                continue;
            }
            let smooth = [i - 1, i + 1, i - width, i + width].iter().all(|&j| {
                let q = depth_m[j];
                valid(q) && (q - z).abs() <= max_step * z
            });
            m[i] = smooth;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_hand_like_point_set() {
        let pts = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [5.0, 5.0], [3.0, 7.0], [10.0, 5.0]];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4, "{h:?}");
        assert!(!h.contains(&[5.0, 5.0]));
    }

    #[test]
    fn hand_mask_covers_the_hull_plus_margin_only() {
        // A rough open hand: wrist at the bottom, five finger tips fanned out above.
        let hand = [[50.0f32, 90.0], [30.0, 70.0], [20.0, 40.0], [40.0, 25.0], [55.0, 20.0], [70.0, 28.0], [85.0, 50.0], [50.0, 60.0]];
        let m = HandMask::new(&[&hand[..]], 6.0);
        let r = m.rasterise(120, 110);
        let at = |x: usize, y: usize| r[y * 120 + x];
        assert!(at(50, 50) && at(50, 89), "inside the hull");
        assert!(at(50, 95), "within the margin below the wrist");
        assert!(!at(50, 98), "beyond the margin");
        assert!(!at(5, 5) && !at(110, 100), "far corners");
        // Rasterised and point queries agree everywhere.
        for y in 0..110 {
            for x in 0..120 {
                assert_eq!(at(x, y), m.contains(x as f32, y as f32), "({x}, {y})");
            }
        }
        // The masked area is about hull area + perimeter·margin + π·margin².
        let count = r.iter().filter(|&&b| b).count() as f32;
        let hull = convex_hull(&hand);
        let area: f32 = (0..hull.len()).map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            a[0] * b[1] - b[0] * a[1]
        }).sum::<f32>() / 2.0;
        let perim: f32 = (0..hull.len()).map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        }).sum();
        let want = area + perim * 6.0 + std::f32::consts::PI * 36.0;
        assert!((count - want).abs() / want < 0.05, "{count} px vs {want}");
        assert!(HandMask::new(&[], 6.0).rasterise(10, 10).iter().all(|b| !b));
    }

    #[test]
    fn a_full_hand_masks_its_arm_to_the_border() {
        // Wrist at (50, 60), middle MCP straight above at (50, 40): the arm runs down.
        let mut hand = [[50.0f32, 40.0]; 21];
        hand[0] = [50.0, 60.0];
        for (i, p) in hand.iter_mut().enumerate().skip(1) {
            *p = [40.0 + (i % 5) as f32 * 5.0, 20.0 + (i / 5) as f32 * 5.0];
        }
        hand[9] = [50.0, 40.0];
        let r = HandMask::new(&[&hand[..]], 2.0).rasterise(100, 120);
        assert!(r[100 * 100 + 50] && r[119 * 100 + 50], "forearm below the wrist, to the border");
        assert!(!r[100 * 100 + 5] && !r[10 * 100 + 95], "beside the arm, away from the hand");
        let e = erode(&[true; 25], 5, 5, 1);
        assert_eq!(e.iter().filter(|&&b| b).count(), 9);
    }

    #[test]
    fn dilation_grows_a_pixel_to_a_square_clipped_at_the_border() {
        let (w, h) = (6, 5);
        let mut m = vec![false; w * h];
        m[w + 1] = true;
        let d = dilate(&m, w, h, 1);
        let on: Vec<usize> = (0..w * h).filter(|&i| d[i]).collect();
        assert_eq!(on, vec![0, 1, 2, w, w + 1, w + 2, 2 * w, 2 * w + 1, 2 * w + 2]);
        assert_eq!(dilate(&m, w, h, 0), m);
    }

    #[test]
    fn static_mask_drops_invalid_depth_edges_and_hand() {
        let (w, h) = (20, 10);
        let mut d = vec![1.0f32; w * h];
        for y in 0..h {
            for x in 10..w {
                d[y * w + x] = 2.0; // a depth step between columns 9 and 10
            }
        }
        d[5 * w + 3] = 0.0; // a hole
        let mut hand = vec![false; w * h];
        hand[5 * w + 15] = true;
        let m = static_mask(&d, w, h, 0.1, 5.0, 0.05, &hand);
        assert!(m[2 * w + 5] && m[2 * w + 15]);
        assert!(!m[2 * w + 9] && !m[2 * w + 10], "depth step");
        assert!(!m[5 * w + 3] && !m[5 * w + 4], "hole and its neighbour");
        assert!(!m[5 * w + 15], "hand");
        assert!(!m[0] && !m[w * h - 1], "border");
    }
}
