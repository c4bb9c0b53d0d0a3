//! Direct (photometric) alignment along the directions the depth leaves free: the step after
//! [`icp::align`](super::icp::align) where the static scene is a table and a wall.
//!
//! Point-to-plane ICP cannot see a camera slide along a plane, nor along the line where two
//! planes meet (a table top and the wall behind it: the horizontal translation along the table
//! edge). ICP keeps the Lucas–Kanade estimate there (degeneracy-aware, Zhang et al. 2016), and on
//! a plain table LK has only a few corners, often on the object being handled, so the camera
//! there slides with the hand or stays where it was. The image still sees that motion (the
//! object's and the placemat's edges, the ink spot before it is wiped), so [`refine_free`]
//! solves for it by direct image alignment against the ICP reference frame (as in LSD-SLAM and
//! DSO): the reference's static pixels with image gradient, lifted with their depth, are moved
//! by the pose, projected into the current frame and compared in intensity; Gauss–Newton over
//! the free directions only (the ones ICP fixed stay as ICP left them), coarse to fine over the
//! image pyramid, residuals Huber-weighted on a robust scale so the hand and its shadow passing
//! over reference pixels do not pull. The update is kept only when it lowers the robust
//! photometric cost at full resolution.
//!
//! ```
//! use nalgebra::{Vector3, Vector6};
//! use rpx_compiler::stages::stabilise::icp::{DepthFrame, IcpParams};
//! use rpx_compiler::stages::stabilise::lk::{GrayImage, Pyramid};
//! use rpx_compiler::stages::stabilise::photometric::{refine_free, PhotoParams, PhotoReference};
//! use rpx_core::camera::CameraIntrinsics;
//! use rpx_core::geometry::Pose;
//! // A textured wall 1 m in front of the camera; the camera moved 2 cm sideways. The wall's
//! // depth is the same from both poses: depth leaves x free, the texture does not.
//! let k = CameraIntrinsics::pinhole(160, 120, 150.0, 150.0, 79.5, 59.5);
//! let wall = |x: f64, y: f64| (128.0 + 60.0 * (x * 40.0).sin() * (y * 33.0).cos()) as f32;
//! let render = |cx: f64| GrayImage::from_fn(160, 120, |u, v| wall((u as f64 - 79.5) / 150.0 + cx, (v as f64 - 59.5) / 150.0));
//! let depth = vec![1.0f32; 160 * 120];
//! let reference = DepthFrame::new(&depth, &k, &vec![true; 160 * 120], &IcpParams::default());
//! let (ref_img, cur_img) = (Pyramid::new(&render(0.0), 3), Pyramid::new(&render(0.02), 3));
//! let x = Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
//! let p = PhotoParams::default();
//! let fit = refine_free(&PhotoReference::new(&reference, &ref_img, &p), &reference, &cur_img, &k, &Pose::identity(), &[x], None, &p).unwrap();
//! assert!((fit.pose.translation.vector.x - 0.02).abs() < 1e-3);
//! assert!(fit.cost < fit.cost_before);
//! ```
use nalgebra::{DMatrix, DVector, Translation3, UnitQuaternion, Vector3, Vector6};
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::Pose;

use super::icp::DepthFrame;
use super::lk::{GrayImage, Pyramid};
use super::mask::dilate;

/// Settings of [`refine_free`].
#[derive(Clone, Debug, PartialEq)]
pub struct PhotoParams {
    /// Reference pixels need at least this image gradient (intensity per pixel, 0–255 scale).
    pub min_gradient: f32,
    /// About this many reference pixels per pyramid level at most (a stride is chosen).
    pub max_points: usize,
    /// Gauss–Newton iterations per pyramid level at most.
    pub iterations: usize,
    /// Huber's constant on the robust scale (1.4826 × median absolute residual).
    pub huber_k: f64,
    /// Floor of the robust scale (intensity units): sensor noise and interpolation.
    pub min_sigma: f64,
    /// An update moving the camera farther than this along the free directions is refused
    /// (metres; radians count as metres at 1 m).
    pub max_step: f64,
    /// A reference point whose depth in the current frame (predicted by the pose) differs from
    /// the current frame's static depth under it by more than this is occluded or has moved
    /// (a lifted bottle, the hand over the table) and is not compared (metres).
    pub max_depth_diff_m: f64,
    /// The fit is kept only when its standard deviation along each free direction (robust
    /// residual scale through the inverse of the normal matrix) is below this (metres).
    pub max_sigma_m: f64,
    /// The excluded pixels (the hand) are grown by this fraction of the image width: what the
    /// hand holds moves with it, sits next to it and is often the most textured thing in view
    /// (quick seed-1 recording: a held can pulled clip #2 2.3 cm off; ATE 0.47 cm with no
    /// clearance, 0.18 with 0.04; the full recording 0.75 and 0.78).
    pub hand_clearance: f64,
}

impl Default for PhotoParams {
    fn default() -> Self {
        PhotoParams { min_gradient: 4.0, max_points: 3000, iterations: 12, huber_k: 1.345, min_sigma: 2.0, max_step: 0.15, max_depth_diff_m: 0.03, max_sigma_m: 0.002, hand_clearance: 0.04 }
    }
}

/// The result of [`refine_free`].
#[derive(Clone, Debug, PartialEq)]
pub struct PhotoFit {
    /// `T_ref_cur` (`p_ref = T · p_cur`), moved along the free directions only.
    pub pose: Pose,
    /// Robust photometric cost (mean Huber loss per pixel, full resolution) before and after.
    pub cost_before: f64,
    pub cost: f64,
    /// Reference pixels that landed in the current frame at full resolution.
    pub points: usize,
}

/// One reference pixel at a pyramid level: its point in the reference camera and intensity.
#[derive(Clone, Debug)]
struct RefPoint {
    p: Vector3<f64>,
    intensity: f32,
}

/// What [`refine_free`] aligns against: a reference frame's static textured pixels per pyramid
/// level, chosen once per reference (the ICP reference changes rarely; every frame is aligned
/// to it).
#[derive(Clone, Debug)]
pub struct PhotoReference {
    width: usize,
    height: usize,
    /// Per pyramid level (0: full resolution).
    levels: Vec<Vec<RefPoint>>,
}

impl PhotoReference {
    /// The pixels of `reference`'s surfels (static depth) with image gradient in `image` (the
    /// same frame's pyramid); empty when the sizes differ.
    pub fn new(reference: &DepthFrame, image: &Pyramid, p: &PhotoParams) -> PhotoReference {
        let (width, height) = (reference.width, reference.height);
        let sized = image.base().width == width && image.base().height == height;
        let levels = if sized { (0..image.levels.len()).map(|l| reference_points(reference, image, l, p)).collect() } else { Vec::new() };
        PhotoReference { width, height, levels }
    }
}

/// Reference pixels of level `l`: static (a surfel at the full-resolution pixel) with gradient.
fn reference_points(reference: &DepthFrame, image: &Pyramid, l: usize, p: &PhotoParams) -> Vec<RefPoint> {
    let lv = &image.levels[l];
    let (w, h) = (lv.image.width, lv.image.height);
    let g2 = p.min_gradient * p.min_gradient;
    let strong = |i: usize| lv.gx.data[i] * lv.gx.data[i] + lv.gy.data[i] * lv.gy.data[i] >= g2;
    let surfel = |x: usize, y: usize| {
        let (fx, fy) = (x << l, y << l);
        (fx < reference.width && fy < reference.height).then(|| reference.surfels[fy * reference.width + fx].as_ref()).flatten()
    };
    let candidates = (1..h.saturating_sub(1)).flat_map(|y| (1..w.saturating_sub(1)).map(move |x| (x, y))).filter(|&(x, y)| strong(y * w + x) && surfel(x, y).is_some()).count();
    // A regular subsample: every stride-th candidate in raster order.
    let stride = candidates.div_ceil(p.max_points.max(1)).max(1);
    let mut out = Vec::with_capacity(candidates / stride + 1);
    let mut n = 0usize;
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            if !strong(y * w + x) {
                continue;
            }
            let Some((q, _)) = surfel(x, y) else { continue };
            if n % stride == 0 {
                out.push(RefPoint { p: Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64), intensity: lv.image.data[y * w + x] });
            }
            n += 1;
        }
    }
    out
}

fn huber(r: f64, c: f64) -> (f64, f64) {
    let a = r.abs();
    if a <= c {
        (0.5 * r * r, 1.0)
    } else {
        (c * (a - 0.5 * c), c / a)
    }
}

/// Exponential map of the twist (ω, τ) as ICP applies it: `T ← exp(ξ) T`.
fn apply(xi: &Vector6<f64>, t: &Pose) -> Pose {
    Pose::from_parts(Translation3::new(xi[3], xi[4], xi[5]), UnitQuaternion::from_scaled_axis(Vector3::new(xi[0], xi[1], xi[2]))) * t
}

/// What a reference point is compared against: the current frame's image at one pyramid level,
/// its static depth and the pixels to leave out.
struct Target<'a> {
    image: &'a GrayImage,
    level: usize,
    depth: &'a DepthFrame,
    exclude: Option<&'a [bool]>,
    max_depth_diff_m: f64,
}

/// Per point under `t` (`T_ref_cur`): the residual and its derivative with respect to the twist,
/// or `None` off the image, behind the camera, on excluded pixels or where the current frame's
/// static depth disagrees with the point's (occluded, moved, or no static surface there).
fn residual(rp: &RefPoint, t: &Pose, target: &Target<'_>, k: &CameraIntrinsics) -> Option<(f64, Vector6<f64>)> {
    let (cur, l) = (target.image, target.level);
    let s = 1.0 / (1u32 << l) as f64;
    let rot = t.rotation.to_rotation_matrix();
    let pc = rot.transpose() * (rp.p - t.translation.vector);
    if !(pc.z > 1e-3) {
        return None;
    }
    let (fx, fy) = (k.fx * s, k.fy * s);
    let u = fx * pc.x / pc.z + k.cx * s;
    let v = fy * pc.y / pc.z + k.cy * s;
    let (w, h) = (cur.width as f64, cur.height as f64);
    if !(u >= 1.0 && v >= 1.0 && u < w - 2.0 && v < h - 2.0) {
        return None;
    }
    let (x, y) = ((u / s).round() as usize, (v / s).round() as usize);
    let i = y * target.depth.width + x;
    if x >= target.depth.width || target.exclude.is_some_and(|m| m.get(i).copied().unwrap_or(true)) {
        return None;
    }
    let (q, _) = target.depth.surfels.get(i)?.as_ref()?;
    if (q[2] as f64 - pc.z).abs() > target.max_depth_diff_m {
        return None;
    }
    let (uf, vf) = (u as f32, v as f32);
    let r = (cur.bilinear(uf, vf) - rp.intensity) as f64;
    let gx = 0.5 * (cur.bilinear(uf + 1.0, vf) - cur.bilinear(uf - 1.0, vf)) as f64;
    let gy = 0.5 * (cur.bilinear(uf, vf + 1.0) - cur.bilinear(uf, vf - 1.0)) as f64;
    // ∂r/∂p_c, then p_c(ξ) = Rᵀ(exp(−ξ)… ) ≈ p_c − Rᵀ(ω × p_ref + τ).
    let a = Vector3::new(gx * fx / pc.z, gy * fy / pc.z, -(gx * fx * pc.x + gy * fy * pc.y) / (pc.z * pc.z));
    let ra = rot * a;
    let dw = ra.cross(&rp.p);
    Some((r, Vector6::new(dw.x, dw.y, dw.z, -ra.x, -ra.y, -ra.z)))
}

/// Mean Huber cost of the residuals of `pts` under `t` at the target's level, and their count.
fn cost(pts: &[RefPoint], t: &Pose, target: &Target<'_>, k: &CameraIntrinsics, p: &PhotoParams) -> Option<(f64, usize)> {
    let rs: Vec<f64> = pts.iter().filter_map(|rp| residual(rp, t, target, k).map(|x| x.0)).collect();
    if rs.len() < 20 {
        return None;
    }
    // A fixed scale (Huber's constant at four times the noise floor), not the robust scale of
    // each pose's own residuals, so that two poses are compared on the same loss.
    let c = p.huber_k * p.min_sigma * 4.0;
    Some((rs.iter().map(|&r| huber(r, c).0).sum::<f64>() / rs.len() as f64, rs.len()))
}

/// `T_ref_cur` moved along `free` (unit twists, as [`IcpFit::free`](super::icp::IcpFit::free))
/// so that the reference frame's static textured pixels ([`PhotoReference`]) land on the same
/// intensities in the current frame's pyramid `cur_image`.
/// `current`: the current frame's static depth (points are compared only where it agrees with
/// theirs); `exclude`: full-resolution pixels of the current frame not to compare against (the
/// hand). `None` when there is nothing to solve, too little texture, or the texture there
/// does not fix the free directions to [`PhotoParams::max_sigma_m`]; a fit whose cost did not
/// drop comes back with the pose unchanged.
#[allow(clippy::too_many_arguments)]
pub fn refine_free(reference: &PhotoReference, current: &DepthFrame, cur_image: &Pyramid, k: &CameraIntrinsics, t_ref_cur: &Pose, free: &[Vector6<f64>], exclude: Option<&[bool]>, p: &PhotoParams) -> Option<PhotoFit> {
    let m = free.len();
    let same = |w: usize, h: usize| w == reference.width && h == reference.height;
    if m == 0 || reference.levels.is_empty() || !same(cur_image.base().width, cur_image.base().height) || !same(current.width, current.height) {
        return None;
    }
    let grown = exclude.filter(|e| e.len() == reference.width * reference.height).map(|e| dilate(e, reference.width, reference.height, (p.hand_clearance.max(0.0) * reference.width as f64).round() as usize));
    let exclude = grown.as_deref();
    let target = |l: usize| Target { image: &cur_image.levels[l].image, level: l, depth: current, exclude, max_depth_diff_m: p.max_depth_diff_m };
    let levels = reference.levels.len().min(cur_image.levels.len());
    let base_pts = &reference.levels[0];
    let (cost_before, _) = cost(base_pts, t_ref_cur, &target(0), k, p)?;
    let mut t = *t_ref_cur;
    let mut moved = DVector::<f64>::zeros(m);
    for l in (0..levels).rev() {
        let pts = &reference.levels[l];
        let tg = target(l);
        for _ in 0..p.iterations {
            let res: Vec<(f64, Vector6<f64>)> = pts.iter().filter_map(|rp| residual(rp, &t, &tg, k)).collect();
            if res.len() < 20 {
                break;
            }
            let mut abs: Vec<f64> = res.iter().map(|x| x.0.abs()).collect();
            let mid = abs.len() / 2;
            let med = *abs.select_nth_unstable_by(mid, f64::total_cmp).1;
            let c = p.huber_k * (1.4826 * med).max(p.min_sigma);
            let mut hm = DMatrix::<f64>::zeros(m, m);
            let mut g = DVector::<f64>::zeros(m);
            for (r, j) in &res {
                let (_, wt) = huber(*r, c);
                let ja = DVector::from_iterator(m, free.iter().map(|b| j.dot(b)));
                hm += wt * &ja * ja.transpose();
                g += (wt * r) * &ja;
            }
            let Some(step) = hm.clone().cholesky().map(|ch| -ch.solve(&g)) else { break };
            moved += &step;
            if moved.norm() > p.max_step {
                return Some(PhotoFit { pose: *t_ref_cur, cost_before, cost: cost_before, points: base_pts.len() });
            }
            let xi: Vector6<f64> = free.iter().zip(step.iter()).fold(Vector6::zeros(), |acc, (b, s)| acc + b * *s);
            t = apply(&xi, &t);
            if step.norm() < 1e-5 {
                break;
            }
        }
    }
    // How well the texture fixes the free directions at the result: σ² (JᵀWJ)⁻¹ at full size.
    let res: Vec<(f64, Vector6<f64>)> = base_pts.iter().filter_map(|rp| residual(rp, &t, &target(0), k)).collect();
    if res.len() < 20 {
        return None;
    }
    let mut abs: Vec<f64> = res.iter().map(|x| x.0.abs()).collect();
    let mid = abs.len() / 2;
    let sigma = (1.4826 * *abs.select_nth_unstable_by(mid, f64::total_cmp).1).max(p.min_sigma);
    let c = p.huber_k * sigma;
    let mut hm = DMatrix::<f64>::zeros(m, m);
    for (r, j) in &res {
        let ja = DVector::from_iterator(m, free.iter().map(|b| j.dot(b)));
        hm += huber(*r, c).1 * &ja * ja.transpose();
    }
    let cov = hm.try_inverse()? * (sigma * sigma);
    if (0..m).any(|i| !(cov[(i, i)].sqrt() <= p.max_sigma_m)) {
        return None;
    }
    let (after, n) = cost(base_pts, &t, &target(0), k, p)?;
    if after < cost_before {
        Some(PhotoFit { pose: t, cost_before, cost: after, points: n })
    } else {
        Some(PhotoFit { pose: *t_ref_cur, cost_before, cost: cost_before, points: n })
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::stages::stabilise::icp::IcpParams;

    /// A textured floor 0.4 m below the camera and a plain wall 1.5 m ahead (camera at `pose`,
    /// in the first camera's frame): the depth leaves the slide along x free.
    pub(in crate::stages::stabilise) fn scene() -> (CameraIntrinsics, impl Fn(&Pose) -> (GrayImage, Vec<f32>)) {
        // A floor (y = 0.4 m below the camera, x/z textured) and a plain wall at z = 1.5 m: the
        // depth leaves x free (the line where they meet), the floor's texture does not.
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let kk = k.clone();
        let render = move |pose: &Pose| {
            let (mut img, mut depth) = (vec![0f32; 160 * 120], vec![0f32; 160 * 120]);
            for v in 0..120 {
                for u in 0..160 {
                    let d = pose.rotation * Vector3::new((u as f64 - kk.cx) / kk.fx, (v as f64 - kk.cy) / kk.fy, 1.0);
                    let o = pose.translation.vector;
                    let t_floor = if d.y > 1e-6 { (0.4 - o.y) / d.y } else { f64::INFINITY };
                    let t_wall = if d.z > 1e-6 { (1.5 - o.z) / d.z } else { f64::INFINITY };
                    let (t, tex) = if t_floor < t_wall {
                        let q = o + d * t_floor;
                        (t_floor, 128.0 + 50.0 * (q.x * 37.0).sin() * (q.z * 29.0).cos())
                    } else {
                        (t_wall, 90.0)
                    };
                    // Depth is z in the camera frame.
                    let pc = pose.rotation.inverse() * (d * t);
                    depth[v * 160 + u] = pc.z as f32;
                    img[v * 160 + u] = tex as f32;
                }
            }
            (GrayImage { width: 160, height: 120, data: img }, depth)
        };
        (k, render)
    }

    #[test]
    fn recovers_the_slide_along_the_line_two_planes_share() {
        let (k, render) = scene();
        let ip = IcpParams::default();
        let (img0, d0) = render(&Pose::identity());
        let truth = Pose::from_parts(Translation3::new(0.03, 0.0, 0.0), UnitQuaternion::identity());
        let (img1, d1) = render(&truth);
        let all = vec![true; 160 * 120];
        let reference = DepthFrame::new(&d0, &k, &all, &ip);
        let current = DepthFrame::new(&d1, &k, &all, &ip);
        // ICP alone: x is free and stays at the guess (no motion).
        let icp = crate::stages::stabilise::icp::align(&reference, &current, &Pose::identity(), &ip).unwrap();
        assert_eq!(icp.degenerate_dims(), 1, "the floor and the wall leave one direction");
        assert!(icp.pose.translation.vector.x.abs() < 1e-3);
        let p = PhotoParams::default();
        let fit = refine_free(&PhotoReference::new(&reference, &Pyramid::new(&img0, 4), &p), &current, &Pyramid::new(&img1, 4), &k, &icp.pose, &icp.free, None, &p).unwrap();
        let err = (fit.pose.translation.vector - truth.translation.vector).norm();
        assert!(err < 2e-3, "photometric fit {:?} vs the truth's 3 cm (err {err})", fit.pose.translation.vector);
        assert!(fit.cost < 0.5 * fit.cost_before);
        // The directions ICP fixed are untouched.
        assert!((fit.pose.translation.vector.z - icp.pose.translation.vector.z).abs() < 1e-3);
    }

    #[test]
    fn a_textureless_scene_or_no_free_direction_changes_nothing() {
        let (k, render) = scene();
        let ip = IcpParams::default();
        let (_, d0) = render(&Pose::identity());
        let flat = GrayImage { width: 160, height: 120, data: vec![100.0; 160 * 120] };
        let reference = DepthFrame::new(&d0, &k, &vec![true; 160 * 120], &ip);
        let x = Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let pyr = Pyramid::new(&flat, 3);
        let p = PhotoParams::default();
        let flat_ref = PhotoReference::new(&reference, &pyr, &p);
        assert!(refine_free(&flat_ref, &reference, &pyr, &k, &Pose::identity(), &[x], None, &p).is_none(), "no gradient: nothing to compare");
        assert!(refine_free(&flat_ref, &reference, &pyr, &k, &Pose::identity(), &[], None, &p).is_none(), "no free direction");
    }

    #[test]
    fn pixels_on_the_excluded_hand_do_not_pull() {
        let (k, render) = scene();
        let ip = IcpParams::default();
        let (img0, d0) = render(&Pose::identity());
        let truth = Pose::from_parts(Translation3::new(-0.02, 0.0, 0.0), UnitQuaternion::identity());
        let (mut img1, d1) = render(&truth);
        // A bright "hand" moving the other way covers the lower left quarter of the new frame.
        let mut hand = vec![false; 160 * 120];
        for v in 60..120 {
            for u in 0..80 {
                img1.data[v * 160 + u] = 230.0 + 20.0 * ((u as f32) * 0.9).sin();
                hand[v * 160 + u] = true;
            }
        }
        let reference = DepthFrame::new(&d0, &k, &vec![true; 160 * 120], &ip);
        let current = DepthFrame::new(&d1, &k, &vec![true; 160 * 120], &ip);
        let x = Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let p = PhotoParams::default();
        let fit = refine_free(&PhotoReference::new(&reference, &Pyramid::new(&img0, 4), &p), &current, &Pyramid::new(&img1, 4), &k, &Pose::identity(), &[x], Some(&hand), &p).unwrap();
        assert!((fit.pose.translation.vector.x + 0.02).abs() < 2e-3, "{:?}", fit.pose.translation.vector);
    }
}
