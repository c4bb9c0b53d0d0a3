//! Point-to-plane ICP on depth images with projective data association: the geometric
//! refinement of [`Stabiliser`](super::Stabiliser)'s Lucas–Kanade + Kabsch estimate.
//!
//! The depth is dense and metric, so every static pixel constrains the camera, not only the few
//! corners a flat-shaded scene has. A [`DepthFrame`] is one frame's vertex and normal maps over
//! its static mask (valid, locally smooth depth minus the hand and arm). [`align`] finds
//! `T_ref_cur` (`p_ref = T · p_cur`) from an initial guess by Gauss–Newton on the point-to-plane
//! residuals `n_ref · (T p_cur − p_ref)`:
//! - association is projective (KinectFusion): a current point is moved by the current estimate,
//!   projected into the reference camera, and paired with the reference point under that pixel;
//!   no k-d tree is needed. Pairs farther apart than a gate (which shrinks from `max_dist_m` to
//!   `min_dist_m` over the iterations) or whose normals disagree are dropped, so silhouettes and
//!   newly visible surfaces do not pull;
//! - residuals are weighted with Tukey's biweight on a robust scale (1.4826 × their median
//!   absolute value, floored at `min_sigma_m`), so what moves and is not masked (a carried
//!   object, an opening door) gets zero weight once it is a few σ off;
//! - directions the geometry does not constrain (a single plane leaves its in-plane translation
//!   and the rotation about its normal free) are not updated: the step is solved in the
//!   eigenbasis of the normal matrix and eigenvalues below `degenerate_ratio` × the largest keep
//!   the initial guess along them (degeneracy-aware ICP, Zhang et al. 2016), so the image-based
//!   estimate survives where depth says nothing.
//!
//! ```
//! use nalgebra::Vector3;
//! use rpx_compiler::stages::stabilise::icp::{align, DepthFrame, IcpParams};
//! use rpx_core::camera::CameraIntrinsics;
//! use rpx_core::geometry::{pose_from_axis_angle, Pose};
//! // A camera 1.6 m from a wall, moved 3 cm towards it and tilted: the depth fixes the distance
//! // and the tilts; the wall leaves x, y and the roll to the guess (here: none).
//! let k = CameraIntrinsics::pinhole(120, 90, 100.0, 100.0, 59.5, 44.5);
//! let wall = |pose: &Pose| -> Vec<f32> {
//!     (0..90 * 120).map(|i| {
//!         // The pixel's ray with z = 1 in the moved camera, so the ray parameter is the depth.
//!         let d = pose.rotation * Vector3::new(((i % 120) as f64 - 59.5) / 100.0, ((i / 120) as f64 - 44.5) / 100.0, 1.0);
//!         ((1.6 - pose.translation.vector.z) / d.z) as f32
//!     }).collect()
//! };
//! let truth = pose_from_axis_angle(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.03));
//! let p = IcpParams::default();
//! let all = vec![true; 120 * 90];
//! let reference = DepthFrame::new(&wall(&Pose::identity()), &k, &all, &p);
//! let current = DepthFrame::new(&wall(&truth), &k, &all, &p);
//! let fit = align(&reference, &current, &Pose::identity(), &p).unwrap();
//! assert_eq!(fit.degenerate_dims(), 3);
//! assert!((fit.pose.translation.vector.z - 0.03).abs() < 1e-3);
//! assert!(fit.pose.rotation.angle_to(&truth.rotation).to_degrees() < 0.1);
//! ```
use nalgebra::{Matrix6, SymmetricEigen, Translation3, UnitQuaternion, Vector3, Vector6};
use rpx_core::camera::{CameraIntrinsics, Distortion};
use rpx_core::geometry::Pose;

/// Settings of [`DepthFrame::new`] and [`align`].
#[derive(Clone, Debug, PartialEq)]
pub struct IcpParams {
    /// Every `stride`-th pixel (in x and y) of the current frame is a residual.
    pub stride: usize,
    /// Gauss–Newton iterations at most.
    pub iterations: usize,
    /// Association gate of the first iteration (metres): the initial guess's error must be below.
    pub max_dist_m: f64,
    /// The gate shrinks (halving every iteration) down to this.
    pub min_dist_m: f64,
    /// Pairs whose normals differ by more than this are not associated.
    pub max_normal_deg: f64,
    /// Tukey's constant in robust σ (4.685: 95 % efficiency on Gaussian residuals).
    pub tukey_k: f64,
    /// Floor of the robust scale (metres): the depth's own resolution, so an exact fit does not
    /// drive the scale, and with it every weight, to zero.
    pub min_sigma_m: f64,
    /// Fewest associated residuals a fit needs.
    pub min_points: usize,
    /// Normals from the neighbours this many pixels away (a wider baseline averages the depth's
    /// quantisation steps).
    pub normal_step: usize,
    /// Neighbours whose depth differs by more than this fraction are across a silhouette: no
    /// normal there.
    pub max_step: f32,
    /// Directions of the 6×6 normal matrix with an eigenvalue below this fraction of the
    /// largest are left at the initial guess.
    pub degenerate_ratio: f64,
    /// Depth outside [min, max] (metres) is no measurement.
    pub min_depth_m: f32,
    pub max_depth_m: f32,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            stride: 2,
            iterations: 20,
            max_dist_m: 0.1,
            min_dist_m: 0.01,
            max_normal_deg: 30.0,
            tukey_k: 4.685,
            min_sigma_m: 0.001,
            min_points: 200,
            normal_step: 2,
            max_step: 0.03,
            degenerate_ratio: 1e-3,
            min_depth_m: 0.1,
            max_depth_m: 5.0,
        }
    }
}

/// Why [`align`] gave no pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IcpError {
    #[error("ICP: {got} associated depth points, needs {needed} (too little static depth overlaps the reference)")]
    TooFewPoints { got: usize, needed: usize },
    #[error("ICP: frames of {cur_w}×{cur_h} and {ref_w}×{ref_h} px cannot be aligned with one camera")]
    SizeMismatch { cur_w: usize, cur_h: usize, ref_w: usize, ref_h: usize },
    #[error("ICP: the normal equations are degenerate in every direction")]
    Degenerate,
}

/// One frame's static depth as vertex and normal maps (camera frame, metres).
#[derive(Clone, Debug)]
pub struct DepthFrame {
    pub width: usize,
    pub height: usize,
    pub intrinsics: CameraIntrinsics,
    /// Per pixel: the back-projected point and its unit normal (towards the camera), or `None`
    /// off the mask, without depth, or next to a silhouette.
    pub surfels: Vec<Option<([f32; 3], [f32; 3])>>,
    /// Pixels with a surfel.
    pub count: usize,
}

impl DepthFrame {
    /// Vertex and normal maps of `depth_m` (row-major, registered to `k`) over `mask` (true =
    /// static; same size). A mask or depth of the wrong size gives an empty frame.
    pub fn new(depth_m: &[f32], k: &CameraIntrinsics, mask: &[bool], p: &IcpParams) -> DepthFrame {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut surfels = vec![None; w * h];
        let mut count = 0;
        if depth_m.len() != w * h || mask.len() != w * h {
            return DepthFrame { width: w, height: h, intrinsics: *k, surfels, count };
        }
        let valid = |z: f32| z >= p.min_depth_m && z <= p.max_depth_m;
        let undistorted = matches!(k.distortion, Distortion::None);
        let lift = |x: usize, y: usize, z: f32| -> Vector3<f32> {
            if undistorted {
                Vector3::new(((x as f64 - k.cx) / k.fx) as f32 * z, ((y as f64 - k.cy) / k.fy) as f32 * z, z)
            } else {
                let q = k.back_project(x as f64, y as f64, z as f64);
                Vector3::new(q[0] as f32, q[1] as f32, q[2] as f32)
            }
        };
        let s = p.normal_step.max(1);
        for y in s..h.saturating_sub(s) {
            for x in s..w.saturating_sub(s) {
                let i = y * w + x;
                let z = depth_m[i];
                if !mask[i] || !valid(z) {
                    continue;
                }
                let (zl, zr, zu, zd) = (depth_m[i - s], depth_m[i + s], depth_m[i - s * w], depth_m[i + s * w]);
                // Each neighbour on the same surface: valid and within max_step of the centre
                // (per pixel of baseline), so normals are never taken across a silhouette.
                let near = |q: f32| valid(q) && (q - z).abs() <= p.max_step * z * s as f32;
                if !(near(zl) && near(zr) && near(zu) && near(zd)) {
                    continue;
                }
                let c = lift(x, y, z);
                let dx = lift(x + s, y, zr) - lift(x - s, y, zl);
                let dy = lift(x, y + s, zd) - lift(x, y - s, zu);
                let mut n = dx.cross(&dy);
                let len = n.norm();
                if !(len > 1e-12) {
                    continue;
                }
                n /= len;
                if n.dot(&c) > 0.0 {
                    n = -n;
                }
                surfels[i] = Some(([c.x, c.y, c.z], [n.x, n.y, n.z]));
                count += 1;
            }
        }
        DepthFrame { width: w, height: h, intrinsics: *k, surfels, count }
    }

    /// A copy without the surfels where `exclude` is true (same size; a mask of another size
    /// excludes nothing): the frame's depth with its moving regions left out of a fit.
    pub fn without(&self, exclude: &[bool]) -> DepthFrame {
        let mut out = self.clone();
        if exclude.len() == out.surfels.len() {
            for (s, &x) in out.surfels.iter_mut().zip(exclude) {
                if x && s.is_some() {
                    *s = None;
                    out.count -= 1;
                }
            }
        }
        out
    }

    /// The surfel under the pixel nearest to the projection of `q` (reference camera frame).
    #[inline]
    fn lookup(&self, q: &Vector3<f64>) -> Option<&([f32; 3], [f32; 3])> {
        if !(q.z > 0.0) {
            return None;
        }
        let k = &self.intrinsics;
        let [u, v] = if matches!(k.distortion, Distortion::None) { [k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy] } else { k.project([q.x, q.y, q.z])? };
        let (x, y) = ((u + 0.5).floor(), (v + 0.5).floor());
        if x < 0.0 || y < 0.0 || x >= self.width as f64 || y >= self.height as f64 {
            return None;
        }
        self.surfels[y as usize * self.width + x as usize].as_ref()
    }
}

/// The result of [`align`].
#[derive(Clone, Debug, PartialEq)]
pub struct IcpFit {
    /// `T_ref_cur`: a current-frame point in the reference camera frame is `pose · p`.
    pub pose: Pose,
    /// Residuals with non-zero weight in the last iteration.
    pub inliers: usize,
    /// Current-frame points tried (every `stride`-th surfel).
    pub sampled: usize,
    /// Robust RMS of the inlier residuals (metres).
    pub rms_m: f64,
    /// Directions left at the initial guess (none when the geometry constrains all six): unit
    /// twists (ω, τ) of `T ← exp(ξ) T`, from the last iteration.
    pub free: Vec<Vector6<f64>>,
    pub iterations: usize,
}

impl IcpFit {
    /// How many directions were left at the initial guess.
    pub fn degenerate_dims(&self) -> usize {
        self.free.len()
    }
    /// Inliers over sampled points: how much of the current frame the reference explains.
    pub fn overlap(&self) -> f64 {
        self.inliers as f64 / self.sampled.max(1) as f64
    }
}

fn tukey(r: f64, c: f64) -> f64 {
    if r.abs() >= c {
        0.0
    } else {
        let a = 1.0 - (r / c) * (r / c);
        a * a
    }
}

/// `T_ref_cur` from `init` by robust point-to-plane Gauss–Newton (see the module docs).
pub fn align(reference: &DepthFrame, current: &DepthFrame, init: &Pose, p: &IcpParams) -> Result<IcpFit, IcpError> {
    if reference.width != current.width || reference.height != current.height {
        return Err(IcpError::SizeMismatch { cur_w: current.width, cur_h: current.height, ref_w: reference.width, ref_h: reference.height });
    }
    let needed = p.min_points.max(6);
    let stride = p.stride.max(1);
    let (w, h) = (current.width, current.height);
    let mut src: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::with_capacity((w / stride + 1) * (h / stride + 1));
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            if let Some((q, n)) = &current.surfels[y * w + x] {
                src.push((Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64), Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64)));
            }
        }
    }
    if src.len() < needed {
        return Err(IcpError::TooFewPoints { got: src.len(), needed });
    }
    let cos_max = p.max_normal_deg.to_radians().cos();
    let mut t = *init;
    let mut gate = p.max_dist_m.max(p.min_dist_m);
    // (q = T p_cur, reference normal, residual) of the current iteration's pairs.
    let mut pairs: Vec<(Vector3<f64>, Vector3<f64>, f64)> = Vec::with_capacity(src.len());
    let mut abs_r: Vec<f64> = Vec::with_capacity(src.len());
    let mut fit = IcpFit { pose: t, inliers: 0, sampled: src.len(), rms_m: 0.0, free: Vec::new(), iterations: 0 };
    for it in 0..p.iterations.max(1) {
        pairs.clear();
        let rot = t.rotation.to_rotation_matrix();
        let tr = t.translation.vector;
        for (pc, nc) in &src {
            let q = rot * pc + tr;
            let Some((pr, nr)) = reference.lookup(&q) else { continue };
            let pr = Vector3::new(pr[0] as f64, pr[1] as f64, pr[2] as f64);
            let nr = Vector3::new(nr[0] as f64, nr[1] as f64, nr[2] as f64);
            let d = q - pr;
            if d.norm_squared() > gate * gate || (rot * nc).dot(&nr) < cos_max {
                continue;
            }
            pairs.push((q, nr, nr.dot(&d)));
        }
        if pairs.len() < needed {
            return Err(IcpError::TooFewPoints { got: pairs.len(), needed });
        }
        abs_r.clear();
        abs_r.extend(pairs.iter().map(|x| x.2.abs()));
        let mid = abs_r.len() / 2;
        let med = *abs_r.select_nth_unstable_by(mid, f64::total_cmp).1;
        let c = p.tukey_k * (1.4826 * med).max(p.min_sigma_m);
        let mut hm = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let (mut inliers, mut sq, mut wsum) = (0usize, 0.0, 0.0);
        for (q, n, r) in &pairs {
            let wt = tukey(*r, c);
            if wt <= 0.0 {
                continue;
            }
            // r(ξ) ≈ r + (q × n)·ω + n·τ for T ← exp(ξ) T.
            let qn = q.cross(n);
            let j = Vector6::new(qn.x, qn.y, qn.z, n.x, n.y, n.z);
            hm += (wt * j) * j.transpose();
            g += (wt * r) * j;
            inliers += 1;
            sq += wt * r * r;
            wsum += wt;
        }
        if inliers < needed {
            return Err(IcpError::TooFewPoints { got: inliers, needed });
        }
        // Solve in the eigenbasis, skipping directions the geometry leaves free.
        let eig = SymmetricEigen::new(hm);
        let top = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
        if !(top > 0.0) {
            return Err(IcpError::Degenerate);
        }
        let mut xi = Vector6::<f64>::zeros();
        let mut free = Vec::new();
        for k in 0..6 {
            let lam = eig.eigenvalues[k];
            if lam < p.degenerate_ratio * top {
                free.push(eig.eigenvectors.column(k).into_owned());
                continue;
            }
            let v = eig.eigenvectors.column(k);
            xi -= v * (v.dot(&g) / lam);
        }
        let omega = Vector3::new(xi[0], xi[1], xi[2]);
        let tau = Vector3::new(xi[3], xi[4], xi[5]);
        t = Pose::from_parts(Translation3::from(tau), UnitQuaternion::from_scaled_axis(omega)) * t;
        fit = IcpFit { pose: t, inliers, sampled: src.len(), rms_m: (sq / wsum.max(1e-12)).sqrt(), free, iterations: it + 1 };
        let small = omega.norm() < 1e-6 && tau.norm() < 1e-6;
        if small && gate <= p.min_dist_m {
            break;
        }
        gate = (gate * 0.5).max(p.min_dist_m);
    }
    Ok(fit)
}

/// One sampled current-frame surfel's agreement with the reference under a pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Residual {
    /// Pixel of the current frame.
    pub x: u32,
    pub y: u32,
    /// Depth of the current point (metres).
    pub z: f32,
    /// |n_ref · (T p_cur − p_ref)| (metres), or infinity where the normals disagree by more than
    /// `max_normal_deg` (another surface); `None` where the point projects onto no reference
    /// surfel (outside the reference view, onto the masked hand, a hole): no evidence either way.
    pub r: Option<f32>,
}

/// Residuals of every `stride`-th surfel of `current` against `reference` at `t` (`T_ref_cur`),
/// with the same projective association as [`align`] but no gate: what the moving-region mask
/// reads (a point far from the reference surface under the camera's motion moved, or was
/// hidden in the reference).
pub fn residuals(reference: &DepthFrame, current: &DepthFrame, t: &Pose, p: &IcpParams) -> Vec<Residual> {
    let mut out = Vec::new();
    if reference.width != current.width || reference.height != current.height {
        return out;
    }
    let stride = p.stride.max(1);
    let cos_max = p.max_normal_deg.to_radians().cos();
    let rot = t.rotation.to_rotation_matrix();
    let tr = t.translation.vector;
    let (w, h) = (current.width, current.height);
    for y in (0..h).step_by(stride) {
        for x in (0..w).step_by(stride) {
            let Some((pc, nc)) = &current.surfels[y * w + x] else { continue };
            let q = rot * Vector3::new(pc[0] as f64, pc[1] as f64, pc[2] as f64) + tr;
            let r = reference.lookup(&q).map(|(pr, nr)| {
                let nr = Vector3::new(nr[0] as f64, nr[1] as f64, nr[2] as f64);
                let nq = rot * Vector3::new(nc[0] as f64, nc[1] as f64, nc[2] as f64);
                if nq.dot(&nr) < cos_max {
                    f32::INFINITY
                } else {
                    nr.dot(&(q - Vector3::new(pr[0] as f64, pr[1] as f64, pr[2] as f64))).abs() as f32
                }
            });
            out.push(Residual { x: x as u32, y: y as u32, z: pc[2], r });
        }
    }
    out
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use rpx_core::geometry::pose_from_axis_angle;

    /// A room corner seen from about 1.2 m: floor (y = 0.5, camera y down), back wall (z = 1.6),
    /// left wall (x = −0.7), a box on the floor and a tilted board; plus, optionally, a sphere
    /// that is in only one of the frames (a moving object). Depth of each pixel of a camera at
    /// `pose` (reference ← camera).
    pub(in crate::stages::stabilise) fn render(k: &CameraIntrinsics, pose: &Pose, blob: Option<(Vector3<f64>, f64)>) -> Vec<f32> {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![0f32; w * h];
        let o = pose.translation.vector;
        for v in 0..h {
            for u in 0..w {
                let d = pose.rotation * Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let mut best = f64::INFINITY;
                let mut plane = |n: Vector3<f64>, c: f64, inside: &dyn Fn(Vector3<f64>) -> bool| {
                    // n·(o + s d) = c
                    let den = n.dot(&d);
                    if den.abs() > 1e-9 {
                        let s = (c - n.dot(&o)) / den;
                        if s > 0.0 && s < best && inside(o + s * d) {
                            best = s;
                        }
                    }
                };
                plane(Vector3::y(), 0.5, &|_| true);
                plane(Vector3::z(), 1.6, &|_| true);
                plane(Vector3::x(), -0.7, &|_| true);
                // Box: x in [0.1, 0.4], y in [0.25, 0.5], z in [0.9, 1.2].
                let in_box = |p: Vector3<f64>, skip: usize| {
                    let lo = [0.1, 0.25, 0.9];
                    let hi = [0.4, 0.5, 1.2];
                    (0..3).all(|a| a == skip || (p[a] >= lo[a] - 1e-9 && p[a] <= hi[a] + 1e-9))
                };
                plane(Vector3::y(), 0.25, &|p| in_box(p, 1));
                plane(Vector3::x(), 0.1, &|p| in_box(p, 0));
                plane(Vector3::z(), 0.9, &|p| in_box(p, 2));
                // A board tilted about x, hanging on the back wall's right side.
                let n = Vector3::new(0.3, -0.4, 1.0).normalize();
                let c = n.dot(&Vector3::new(0.5, -0.2, 1.45));
                plane(n, c, &|p| p.x > 0.3 && p.x < 0.7 && p.y > -0.4 && p.y < 0.0);
                if let Some((centre, r)) = blob {
                    // |o + s d − c|² = r²
                    let oc = o - centre;
                    let (a, b, cc) = (d.dot(&d), 2.0 * d.dot(&oc), oc.dot(&oc) - r * r);
                    let disc = b * b - 4.0 * a * cc;
                    if disc >= 0.0 {
                        let s = (-b - disc.sqrt()) / (2.0 * a);
                        if s > 0.0 && s < best {
                            best = s;
                        }
                    }
                }
                // d has z = 1 in the camera: the ray parameter is the depth; quantise to 1 mm as
                // the recordings do.
                depth[v * w + u] = ((best * 1000.0).round() / 1000.0) as f32;
            }
        }
        depth
    }

    fn errors(a: &Pose, b: &Pose) -> (f64, f64) {
        ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation).to_degrees())
    }

    #[test]
    fn recovers_a_known_motion_to_a_millimetre() {
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let p = IcpParams::default();
        let all = vec![true; 160 * 120];
        let reference = DepthFrame::new(&render(&k, &Pose::identity(), None), &k, &all, &p);
        let truth = pose_from_axis_angle(Vector3::new(0.02, -0.035, 0.015), Vector3::new(0.04, -0.02, 0.03));
        let current = DepthFrame::new(&render(&k, &truth, None), &k, &all, &p);
        // From identity (4–5 cm and 2.5° off) and from a guess off the other way.
        for init in [Pose::identity(), pose_from_axis_angle(Vector3::new(0.03, -0.02, 0.0), Vector3::new(0.06, 0.0, 0.01))] {
            let fit = align(&reference, &current, &init, &p).expect("aligned");
            let (et, er) = errors(&fit.pose, &truth);
            assert!(et < 1e-3 && er < 0.05, "error {:.2} mm {:.3}° (init {:?})", et * 1e3, er, init);
            assert_eq!(fit.degenerate_dims(), 0);
            assert!(fit.overlap() > 0.8, "overlap {}", fit.overlap());
        }
    }

    #[test]
    fn a_moving_blob_gets_no_weight() {
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let p = IcpParams::default();
        let all = vec![true; 160 * 120];
        let truth = pose_from_axis_angle(Vector3::new(-0.01, 0.03, 0.0), Vector3::new(-0.03, 0.01, 0.02));
        // A 15 cm ball in front of the box in the reference, moved 12 cm left and nearer in the
        // current frame: about a fifth of the image, unmasked.
        let reference = DepthFrame::new(&render(&k, &Pose::identity(), Some((Vector3::new(0.15, 0.05, 0.75), 0.15))), &k, &all, &p);
        let cur_depth = render(&k, &truth, Some((Vector3::new(0.03, 0.02, 0.68), 0.15)));
        let on_blob = {
            let clean = render(&k, &truth, None);
            cur_depth.iter().zip(&clean).filter(|(a, b)| (*a - *b).abs() > 0.02).count()
        };
        assert!(on_blob > 160 * 120 / 8, "the blob covers {on_blob} px");
        let current = DepthFrame::new(&cur_depth, &k, &all, &p);
        let fit = align(&reference, &current, &Pose::identity(), &p).expect("aligned");
        let (et, er) = errors(&fit.pose, &truth);
        assert!(et < 1e-3 && er < 0.05, "error {:.2} mm {:.3}°", et * 1e3, er);
        // Plain least squares (no robust weights, a wide gate) is pulled off by the blob: the
        // test scene does exercise the robustness.
        let naive = IcpParams { tukey_k: 1e9, max_dist_m: 0.3, min_dist_m: 0.3, max_normal_deg: 90.0, ..p.clone() };
        let bad = align(&reference, &current, &Pose::identity(), &naive).expect("aligned");
        assert!(errors(&bad.pose, &truth).0 > 2e-3, "least squares error {:.2} mm", errors(&bad.pose, &truth).0 * 1e3);
    }

    #[test]
    fn a_single_plane_keeps_the_guess_along_its_free_directions() {
        // Only the back wall (z = 1.6): ICP fixes depth and the two tilts, the rest stays.
        let k = CameraIntrinsics::pinhole(120, 90, 100.0, 100.0, 59.5, 44.5);
        let p = IcpParams { min_points: 50, ..IcpParams::default() };
        let wall = |pose: &Pose| -> Vec<f32> {
            (0..90 * 120)
                .map(|i| {
                    let d = pose.rotation * Vector3::new(((i % 120) as f64 - 59.5) / 100.0, ((i / 120) as f64 - 44.5) / 100.0, 1.0);
                    ((1.6 - pose.translation.vector.z) / d.z) as f32
                })
                .collect()
        };
        let all = vec![true; 120 * 90];
        let truth = pose_from_axis_angle(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.03));
        let reference = DepthFrame::new(&wall(&Pose::identity()), &k, &all, &p);
        let current = DepthFrame::new(&wall(&truth), &k, &all, &p);
        // The guess knows the in-plane motion (5 mm sideways) but not the depth.
        let init = pose_from_axis_angle(Vector3::zeros(), Vector3::new(0.005, 0.0, 0.0));
        let fit = align(&reference, &current, &init, &p).expect("aligned");
        assert_eq!(fit.degenerate_dims(), 3, "x, y and the roll are free");
        let t = fit.pose.translation.vector;
        assert!((t.z - 0.03).abs() < 1e-3, "depth fixed: {t:?}");
        assert!((t.x - 0.005).abs() < 1e-3 && t.y.abs() < 1e-3, "in-plane translation kept from the guess: {t:?}");
        assert!(fit.pose.rotation.angle_to(&truth.rotation).to_degrees() < 0.1);
    }

    #[test]
    fn no_depth_or_no_overlap_is_an_error() {
        let k = CameraIntrinsics::pinhole(80, 60, 70.0, 70.0, 39.5, 29.5);
        let p = IcpParams::default();
        let all = vec![true; 80 * 60];
        let reference = DepthFrame::new(&render(&k, &Pose::identity(), None), &k, &all, &p);
        let blind = DepthFrame::new(&vec![0.0; 80 * 60], &k, &all, &p);
        assert_eq!(blind.count, 0);
        assert!(matches!(align(&reference, &blind, &Pose::identity(), &p), Err(IcpError::TooFewPoints { got: 0, .. })));
        // A mask that leaves nothing static.
        let masked = DepthFrame::new(&render(&k, &Pose::identity(), None), &k, &vec![false; 80 * 60], &p);
        assert!(align(&reference, &masked, &Pose::identity(), &p).is_err());
        // Turned away by 90°: nothing projects onto the reference's surfels.
        let away = pose_from_axis_angle(Vector3::new(0.0, std::f64::consts::FRAC_PI_2, 0.0), Vector3::zeros());
        let current = DepthFrame::new(&render(&k, &Pose::identity(), None), &k, &all, &p);
        assert!(align(&reference, &current, &away, &p).is_err());
        let small = DepthFrame::new(&vec![1.0; 40 * 30], &CameraIntrinsics::pinhole(40, 30, 35.0, 35.0, 19.5, 14.5), &vec![true; 40 * 30], &p);
        assert!(matches!(align(&reference, &small, &Pose::identity(), &p), Err(IcpError::SizeMismatch { .. })));
    }
}
