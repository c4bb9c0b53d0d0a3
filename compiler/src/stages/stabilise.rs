//! `stabilise` (per clip): the pose of every clip frame's camera in the clip's first camera frame
//! (`p_first = R · p_current + t`), robust to the moving hand and objects.
//!
//! As in R+X: points on the static scene are tracked frame to frame, lifted to 3D with depth, and
//! a rigid SE(3) is fitted between each frame and the first. Here:
//! - the static mask ([`mask`]) is valid, locally smooth depth minus the hand (hull of its
//!   landmarks, dilated) and its arm (a corridor from the wrist to the image border); seeds keep
//!   `edge_margin_px` inside it, off depth silhouettes (in flat-shaded scenes most corners are
//!   occlusion junctions, which no fixed 3D point stays under). The paper's CLIPSeg queries need
//!   a model that does not ship offline and MediaPipe's person segmentation is not used (it does
//!   not convert to ONNX); whatever else moves (a door, a carried object) is found by the
//!   moving-region mask ([`moving`]): after a frame's first estimate, the regions whose depth
//!   no longer fits the first frame under that camera motion (3D residual beyond the depth
//!   noise, grown as connected regions of a cell grid, with hysteresis in space and time) are
//!   left out of the tracks, the re-seeding and the ICP fit, and the pose is fitted again;
//! - tracks are pyramidal Lucas–Kanade with a forward–backward check ([`lk`]), seeded on
//!   Shi–Tomasi corners in the static mask, first on the `planes` dominant depth planes (RANSAC
//!   on the back-projected depth: table, wall, floor), then anywhere else in the mask;
//! - each frame is fitted to the current keyframe (`ransac_rigid`, then iteratively reweighted
//!   Kabsch over the inliers), and keyframes chain to the first frame. A new keyframe is taken,
//!   and the lost points re-seeded, once fewer than `keyframe_fraction` of its points remain
//!   inliers, so drift grows with the number of keyframes, not of frames.
//!
//! - ICP starts from the tracked estimate and, with the moving mask, also from the last pose
//!   (tracked points on a mover that fills the view agree with each other, not with the room);
//!   the fit explaining more of the depth wins where the depth constrains all six directions,
//!   or where too few points carried the tracked estimate (`weak_track_inliers`);
//! - where the static depth leaves directions free (a plain table and the wall behind it leave
//!   the slide along their edge), those are aligned on the image against the ICP reference
//!   ([`photometric`]: direct alignment of the reference's textured static pixels, kept only
//!   when the texture fixes them to 2 mm, away from the hand and what it holds). On the clips
//!   of `rpx-eval full --seed 1`, whose tables are plain and where LK keeps 0–43 of 400 seeds,
//!   ICP left one direction free in most frames: ATE 1.19 cm / 0.70° without, 0.78 cm / 0.11°
//!   with it.
//!
//! A frame whose fit fails (too few tracked points, no consensus) keeps the previous pose, reports
//! 0 inliers and becomes a keyframe, so the clip still gets a trajectory.
//!
//! ```
//! use rpx_compiler::stages::stabilise::{lk::GrayImage, Stabiliser, StabiliseParams};
//! use rpx_core::camera::CameraIntrinsics;
//! let k = CameraIntrinsics::pinhole(96, 72, 80.0, 80.0, 47.5, 35.5);
//! let img = GrayImage::from_fn(96, 72, |x, y| (((x / 6) + (y / 6)) % 2) as f32 * 150.0 + ((x * 31 + y * 17) % 23) as f32);
//! let depth = vec![1.0f32; 96 * 72];
//! let mut s = Stabiliser::new(StabiliseParams::default());
//! let first = s.step(&img, &depth, &k, &[]);
//! let second = s.step(&img, &depth, &k, &[]);
//! assert!(first.tracked > 10 && second.inliers == second.tracked);
//! assert!(second.pose.translation.vector.norm() < 1e-6);
//! ```
pub mod icp;
pub mod lk;
pub mod mask;
pub mod moving;
pub mod photometric;

use std::borrow::Cow;

use nalgebra::Point3;
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::{kabsch, ransac, ransac_rigid, Plane, PlaneEstimator, Pose, RansacParams};
use rpx_core::index::skill::{CameraTrajectoryDoc, SKILL_FORMAT};

use self::icp::{align, residuals, DepthFrame, IcpParams};
use self::lk::{good_features, track_forward_backward, GrayImage, LkParams, Pyramid};
use self::mask::{erode, static_mask, HandMask};
use self::moving::{MovingMask, MovingParams};
use self::photometric::{refine_free, PhotoParams, PhotoReference};
use super::clips::ClipSpan;
use super::hands::landmarks_input;
use super::ingest::FrameIndex;
use crate::stage::{Fanout, ParamKind, ParamSpec, Stage, StageContext, StageError};
use crate::store::ObjectId;

pub struct Stabilise;

static PARAMS: &[ParamSpec] = &[
    ParamSpec { name: "points", kind: ParamKind::Int, default: "400", doc: "points tracked per keyframe (re-seeded up to this)" },
    ParamSpec { name: "ransac_iterations", kind: ParamKind::Int, default: "500", doc: "RANSAC iterations per frame" },
    ParamSpec { name: "inlier_m", kind: ParamKind::Float, default: "0.02", doc: "RANSAC inlier distance, metres" },
    ParamSpec { name: "levels", kind: ParamKind::Int, default: "4", doc: "Lucas–Kanade pyramid levels" },
    ParamSpec { name: "window", kind: ParamKind::Int, default: "15", doc: "Lucas–Kanade window side, pixels (odd)" },
    ParamSpec { name: "max_fb_px", kind: ParamKind::Float, default: "1.0", doc: "forward–backward error above which a track is dropped" },
    ParamSpec { name: "hand_margin_px", kind: ParamKind::Float, default: "15.0", doc: "dilation of the hand's hull in the static mask" },
    ParamSpec { name: "edge_margin_px", kind: ParamKind::Int, default: "2", doc: "seed no corner within this many pixels of a depth silhouette or the mask's edge" },
    ParamSpec { name: "keyframe_fraction", kind: ParamKind::Float, default: "0.5", doc: "new keyframe when fewer of its points remain inliers" },
    ParamSpec { name: "min_depth_m", kind: ParamKind::Float, default: "0.1", doc: "depth below this is invalid" },
    ParamSpec { name: "max_depth_m", kind: ParamKind::Float, default: "5.0", doc: "depth above this is invalid" },
    ParamSpec { name: "planes", kind: ParamKind::Int, default: "2", doc: "seed first on this many dominant depth planes (table, wall); 0: anywhere in the static mask" },
    ParamSpec { name: "icp", kind: ParamKind::Bool, default: "true", doc: "refine every pose by point-to-plane ICP of the static depth against the clip's first frame (or the latest ICP keyframe)" },
    ParamSpec { name: "icp_points", kind: ParamKind::Int, default: "20000", doc: "ICP: about this many depth points per frame (a pixel stride is chosen from the image size)" },
    ParamSpec { name: "icp_iterations", kind: ParamKind::Int, default: "20", doc: "ICP: Gauss–Newton iterations at most" },
    ParamSpec { name: "icp_max_dist_m", kind: ParamKind::Float, default: "0.1", doc: "ICP: association gate of the first iteration (must exceed the image-based estimate's error)" },
    ParamSpec { name: "icp_min_dist_m", kind: ParamKind::Float, default: "0.01", doc: "ICP: the gate halves every iteration down to this" },
    ParamSpec { name: "icp_min_overlap", kind: ParamKind::Float, default: "0.2", doc: "ICP: a fit explaining less of the frame than this is not used (the image-based pose stays)" },
    ParamSpec { name: "photometric", kind: ParamKind::Bool, default: "true", doc: "(with icp) directions of the camera motion the static depth leaves free (a table and a wall leave the slide along their edge) are aligned by direct image alignment against the ICP reference" },
    ParamSpec { name: "moving", kind: ParamKind::Bool, default: "true", doc: "moving-region mask (with icp): regions whose depth no longer fits the reference under the estimated camera motion are left out of the tracks and the depth fit, and the pose re-fitted" },
    ParamSpec { name: "moving_min_residual_m", kind: ParamKind::Float, default: "0.015", doc: "moving mask: a point moved when its point-to-plane residual exceeds this (or 3 σ of the depth noise, 0.003 z² m, where larger)" },
    ParamSpec { name: "moving_max_fraction", kind: ParamKind::Float, default: "0.5", doc: "moving mask: a mask over more of the frame's observed cells than this is not taken (the estimate followed the mover)" },
    ParamSpec { name: "icp_keyframe_overlap", kind: ParamKind::Float, default: "0.2", doc: "ICP: below this overlap with the reference, the frame becomes the new ICP reference (at or below icp_min_overlap: the clip's first frame stays the reference, which measured best: every switch adds the new reference's error)" },
];

/// Settings of [`Stabiliser`].
#[derive(Clone, Debug)]
pub struct StabiliseParams {
    pub points: usize,
    pub ransac_iterations: usize,
    pub inlier_m: f64,
    pub lk: LkParams,
    pub hand_margin_px: f32,
    pub keyframe_fraction: f64,
    pub min_depth_m: f32,
    pub max_depth_m: f32,
    /// Fewest inliers a frame's fit needs.
    pub min_points: usize,
    /// Dominant planes seeded first.
    pub planes: usize,
    /// Seeds stay this many pixels inside the static mask (off depth silhouettes).
    pub edge_margin_px: usize,
    /// Point-to-plane ICP refinement ([`icp`]); `None`: the image-based estimate alone.
    pub icp: Option<IcpParams>,
    /// ICP target points per frame (sets [`IcpParams::stride`] from the image size).
    pub icp_points: usize,
    /// An ICP fit with less overlap than this is not used.
    pub icp_min_overlap: f64,
    /// Below this overlap with its reference, a frame becomes the ICP reference.
    pub icp_keyframe_overlap: f64,
    /// Moving-region mask ([`moving`]); `None`: off.
    pub moving: Option<MovingParams>,
    /// Direct image alignment along the directions ICP's depth leaves free ([`photometric`]);
    /// `None`: those directions keep the tracked points' estimate.
    pub photometric: Option<PhotoParams>,
}

impl Default for StabiliseParams {
    fn default() -> Self {
        StabiliseParams {
            points: 400,
            ransac_iterations: 500,
            inlier_m: 0.02,
            lk: LkParams::default(),
            hand_margin_px: 15.0,
            keyframe_fraction: 0.5,
            min_depth_m: 0.1,
            max_depth_m: 5.0,
            min_points: 8,
            planes: 2,
            edge_margin_px: 2,
            icp: Some(IcpParams::default()),
            icp_points: 20000,
            icp_min_overlap: 0.2,
            icp_keyframe_overlap: 0.2,
            moving: Some(MovingParams::default()),
            photometric: Some(PhotoParams::default()),
        }
    }
}

/// One frame's result.
#[derive(Clone, Debug)]
pub struct FramePose {
    /// Camera pose in the first frame.
    pub pose: Pose,
    pub tracked: u32,
    pub inliers: u32,
    /// The fit failed and the previous pose was kept.
    pub held: bool,
    /// The pose came from the ICP refinement (else from the tracked points alone).
    pub refined: bool,
    /// ICP inlier depth points (0 without a refinement).
    pub icp_inliers: u32,
    /// Fraction of the frame's observed grid cells in moving regions (0 without the mask).
    pub dynamic_fraction: f32,
    /// Directions of the camera motion the static depth left free in the ICP refinement (a lone
    /// plane: 3; a plane and a wall: 1), where the image had to place the camera.
    pub free_dims: u8,
}

struct Track {
    px: [f32; 2],
    /// The point in the keyframe's camera frame.
    anchor: Point3<f64>,
}

/// The frame ICP and the photometric step align to.
struct Reference {
    depth: DepthFrame,
    /// Its camera in the first frame.
    pose: Pose,
    /// Its textured static pixels (with [`StabiliseParams::photometric`]).
    photo: Option<PhotoReference>,
}

/// Streaming camera-motion estimator: feed frames in order with [`Stabiliser::step`].
pub struct Stabiliser {
    params: StabiliseParams,
    prev: Option<Pyramid>,
    tracks: Vec<Track>,
    seeded: usize,
    key_pose: Pose,
    last_pose: Pose,
    /// ICP reference: a frame's static depth and its pose in the first frame.
    reference: Option<Reference>,
    /// Moving regions of the last frame (with ICP and [`StabiliseParams::moving`]).
    moving: Option<MovingMask>,
    frame: u64,
}

/// Depth at a sub-pixel position: bilinear over the 2×2 neighbours when all are valid and within
/// 3 % of each other (never across a silhouette), else `None`.
pub fn depth_at(depth: &[f32], width: usize, height: usize, u: f32, v: f32, lo: f32, hi: f32) -> Option<f32> {
    if !(u >= 0.0 && v >= 0.0) || u > (width - 1) as f32 || v > (height - 1) as f32 {
        return None;
    }
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let z = [depth[y0 * width + x0], depth[y0 * width + x1], depth[y1 * width + x0], depth[y1 * width + x1]];
    let (mn, mx) = z.iter().fold((f32::MAX, f32::MIN), |a, &q| (a.0.min(q), a.1.max(q)));
    if mn < lo || mx > hi || mx - mn > 0.03 * mn {
        return None;
    }
    let (fx, fy) = (u - x0 as f32, v - y0 as f32);
    Some((z[0] * (1.0 - fx) + z[1] * fx) * (1.0 - fy) + (z[2] * (1.0 - fx) + z[3] * fx) * fy)
}

/// Pixels on the `n` largest planes of the depth image (each with at least 15 % of a grid of
/// samples within `threshold_m`), found one after the other by RANSAC on the back-projected grid.
pub fn dominant_planes(depth_m: &[f32], k: &CameraIntrinsics, n: usize, threshold_m: f64, lo: f32, hi: f32) -> (Vec<Plane>, Vec<bool>) {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut on = vec![false; w * h];
    if n == 0 || depth_m.len() != w * h {
        return (vec![], on);
    }
    let step = ((w * h) as f64 / 3000.0).sqrt().max(1.0) as usize;
    let mut pts: Vec<Point3<f64>> = Vec::new();
    for y in (0..h).step_by(step) {
        for x in (0..w).step_by(step) {
            let z = depth_m[y * w + x];
            if z >= lo && z <= hi {
                pts.push(lift(k, x as f32, y as f32, z));
            }
        }
    }
    let total = pts.len();
    let mut planes = Vec::new();
    for i in 0..n {
        let need = (total * 15).div_ceil(100).max(3);
        let rp = RansacParams { threshold: threshold_m, max_iterations: 300, confidence: 0.999, min_inliers: need, seed: 7 + i as u64 };
        let Ok(c) = ransac(&PlaneEstimator, &pts, &rp) else { break };
        planes.push(c.model);
        let mut keep = vec![true; pts.len()];
        for &j in &c.inliers {
            keep[j] = false;
        }
        let mut it = keep.iter();
        pts.retain(|_| *it.next().unwrap_or(&true));
    }
    if planes.is_empty() {
        return (planes, on);
    }
    for y in 0..h {
        for x in 0..w {
            let z = depth_m[y * w + x];
            if z >= lo && z <= hi {
                let p = lift(k, x as f32, y as f32, z);
                on[y * w + x] = planes.iter().any(|pl| pl.signed_distance(&p).abs() <= threshold_m);
            }
        }
    }
    (planes, on)
}

fn lift(k: &CameraIntrinsics, u: f32, v: f32, z: f32) -> Point3<f64> {
    let p = k.back_project(u as f64, v as f64, z as f64);
    Point3::new(p[0], p[1], p[2])
}

impl Stabiliser {
    pub fn new(params: StabiliseParams) -> Self {
        Stabiliser { params, prev: None, tracks: vec![], seeded: 0, key_pose: Pose::identity(), last_pose: Pose::identity(), reference: None, moving: None, frame: 0 }
    }

    /// The moving regions found up to the last frame (`None` without ICP or the moving mask).
    pub fn moving_mask(&self) -> Option<&MovingMask> {
        self.moving.as_ref()
    }

    /// The next frame: grey image, depth in metres (0 = none), intrinsics, and each hand's 2D
    /// landmarks (pixels).
    pub fn step(&mut self, gray: &GrayImage, depth_m: &[f32], k: &CameraIntrinsics, hands: &[&[[f32; 2]]]) -> FramePose {
        let p = &self.params;
        let (w, h) = (gray.width, gray.height);
        let pyr = Pyramid::new(gray, p.lk.levels);
        let hand = HandMask::new(hands, p.hand_margin_px).rasterise(w, h);
        // The frame's static depth for ICP (the same mask the seeds come from, uneroded: the
        // normals already keep off silhouettes).
        let depth_frame = p.icp.as_ref().map(|ip| {
            let ip = IcpParams { stride: icp_stride(w, h, p.icp_points), ..ip.clone() };
            DepthFrame::new(depth_m, k, &static_mask(depth_m, w, h, p.min_depth_m, p.max_depth_m, 0.03, &hand), &ip)
        });
        let seed_frame = self.frame;
        self.frame += 1;
        let Some(prev) = self.prev.take() else {
            self.tracks.clear();
            self.reseed(&pyr, depth_m, k, &hand);
            self.reference = depth_frame.map(|d| self.reference_at(d, Pose::identity(), &pyr));
            self.prev = Some(pyr);
            self.moving = self.params.moving.as_ref().filter(|_| self.params.icp.is_some()).map(|mp| MovingMask::new(w, h, mp));
            let n = self.tracks.len() as u32;
            return FramePose { pose: Pose::identity(), tracked: n, inliers: n, held: false, refined: false, icp_inliers: 0, dynamic_fraction: 0.0, free_dims: 0 };
        };
        // What moved in the previous frame (grown by what it can move in one frame) is left out
        // of this frame's tracks and depth fit.
        let dilate = p.moving.as_ref().map_or(0, |mp| mp.dilate_cells);
        let prior: Option<Vec<bool>> = self.moving.as_ref().filter(|m| m.width == w && m.height == h && !m.is_empty()).map(|m| m.pixels(dilate));
        let pts: Vec<[f32; 2]> = self.tracks.iter().map(|t| t.px).collect();
        let moved = track_forward_backward(&prev, &pyr, &pts, &p.lk);
        // Survivors off the hand and the moving regions, with depth: (track index, new pixel,
        // point in this frame).
        let mut cur: Vec<(usize, [f32; 2], Point3<f64>)> = Vec::with_capacity(pts.len());
        for (i, q) in moved.iter().enumerate() {
            let Some(q) = *q else { continue };
            let (xi, yi) = (q[0].round() as usize, q[1].round() as usize);
            if xi >= w || yi >= h || hand[yi * w + xi] || prior.as_ref().is_some_and(|m| m[yi * w + xi]) {
                continue;
            }
            if let Some(z) = depth_at(depth_m, w, h, q[0], q[1], p.min_depth_m, p.max_depth_m) {
                cur.push((i, q, lift(k, q[0], q[1], z)));
            }
        }
        let tracked = cur.len() as u32;
        let fit = self.fit(&cur, seed_frame);
        // The image-based estimate, or the last pose when the points failed: along directions
        // the depth leaves free (a lone plane) ICP keeps the guess, and a constant-velocity
        // guess would carry the camera off there frame after frame.
        let guess = match &fit {
            Some((t_key_cur, _)) => self.key_pose * t_key_cur,
            None => self.last_pose,
        };
        let keyframe_fraction = p.keyframe_fraction;
        let fit_frame: Option<Cow<'_, DepthFrame>> = match (&depth_frame, &prior) {
            (Some(d), Some(m)) => Some(Cow::Owned(d.without(m))),
            (d, _) => d.as_ref().map(Cow::Borrowed),
        };
        // Two starts for ICP, the tracked points' estimate and the last pose (the points may
        // have followed a mover): the fit explaining more of the frame's depth wins. Along a
        // direction the depth leaves free (a lone plane) each fit keeps its start and explains
        // the depth as well as the other, so there the count decides only when the points are
        // too few to outvote a mover (`weak_track_inliers`); otherwise the tracked estimate stays.
        let last = self.last_pose;
        let weak_tracks = fit.as_ref().map_or(0, |(_, m)| m.iter().filter(|&&b| b).count()) < p.moving.as_ref().map_or(0, |mp| mp.weak_track_inliers);
        let mut refined = fit_frame.as_ref().and_then(|d| {
            let a = self.refine(d, &guess, &pyr, &hand);
            let moved = (guess.translation.vector - last.translation.vector).norm() > 0.002 || guess.rotation.angle_to(&last.rotation) > 0.2f64.to_radians();
            let b = if moved && self.params.moving.is_some() { self.refine(d, &last, &pyr, &hand) } else { None };
            match (a, b) {
                (Some(a), Some(b)) => Some(if (weak_tracks || (a.2 == 0 && b.2 == 0)) && b.1 > a.1 { b } else { a }),
                (a, b) => a.or(b),
            }
        });
        // The moving regions of this frame, from the residuals of all its static depth against
        // the reference under the estimate; where they grew, the pose is fitted again without.
        let mut blocked = hand;
        if let (Some(mask), Some(full), Some((pose, _, _))) = (self.moving.take(), &depth_frame, &refined) {
            let next = self.update_moving(mask, full, pose);
            if !next.is_empty() {
                let px = next.pixels(dilate);
                let was = |i: usize| prior.as_ref().is_some_and(|q| q[i]);
                let newly = full.surfels.iter().zip(&px).enumerate().filter(|(i, (s, m))| s.is_some() && **m && !was(*i)).count();
                if newly * 100 >= full.count {
                    let exclude: Vec<bool> = blocked.iter().zip(&px).map(|(a, b)| *a || *b).collect();
                    if let Some(again) = self.refine(&full.without(&px), pose, &pyr, &exclude) {
                        refined = Some(again);
                    }
                }
                for (b, m) in blocked.iter_mut().zip(&px) {
                    *b |= *m;
                }
            }
            self.moving = Some(next);
        }
        let dynamic_fraction = self.moving.as_ref().map_or(0.0, |m| m.fraction());
        let icp_inliers = refined.as_ref().map_or(0, |r| r.1);
        let free_dims = refined.as_ref().map_or(0, |r| r.2 as u8);
        let result = match fit {
            Some((t_key_cur, inlier_mask)) => {
                let pose = refined.as_ref().map_or(self.key_pose * t_key_cur, |r| r.0);
                let mut kept = Vec::with_capacity(cur.len());
                for (&(i, q, pc), &inl) in cur.iter().zip(&inlier_mask) {
                    let (xi, yi) = (q[0].round() as usize, q[1].round() as usize);
                    // Inliers that fell into a moving region found in this frame go too.
                    if inl && !blocked[yi * w + xi] {
                        kept.push((Track { px: q, anchor: self.tracks[i].anchor }, pc));
                    }
                }
                let inliers = kept.len();
                if (inliers as f64) < keyframe_fraction * self.seeded as f64 {
                    // New keyframe: surviving points re-anchored in this frame, the rest re-seeded.
                    self.key_pose = pose;
                    self.tracks = kept.into_iter().map(|(t, pc)| Track { px: t.px, anchor: pc }).collect();
                    self.reseed(&pyr, depth_m, k, &blocked);
                } else {
                    self.tracks = kept.into_iter().map(|(t, _)| t).collect();
                }
                FramePose { pose, tracked, inliers: inliers as u32, held: false, refined: refined.is_some(), icp_inliers, dynamic_fraction, free_dims }
            }
            None => {
                // No point consensus: the depth alone may still place the frame; the points are
                // re-seeded here either way.
                let pose = refined.as_ref().map_or(self.last_pose, |r| r.0);
                self.key_pose = pose;
                self.tracks.clear();
                self.reseed(&pyr, depth_m, k, &blocked);
                FramePose { pose, tracked, inliers: 0, held: refined.is_none(), refined: refined.is_some(), icp_inliers, dynamic_fraction, free_dims }
            }
        };
        self.last_pose = result.pose;
        self.prev = Some(pyr);
        result
    }

    /// The moving-region mask after this frame: `mask` (the previous frame's) updated from the
    /// residuals of `full` (all of the frame's static depth) against the ICP reference at `pose`.
    fn update_moving(&self, mask: MovingMask, full: &DepthFrame, pose: &Pose) -> MovingMask {
        let (Some(mp), Some(ip), Some(Reference { depth: reference, pose: ref_pose, .. })) = (&self.params.moving, &self.params.icp, &self.reference) else { return mask };
        if mask.width != full.width || mask.height != full.height {
            return mask;
        }
        let ip = IcpParams { stride: icp_stride(full.width, full.height, self.params.icp_points), ..ip.clone() };
        let res = residuals(reference, full, &(ref_pose.inverse() * pose), &ip);
        mask.update(&res, mp).0
    }

    /// ICP of this frame's static depth against the reference from `guess` (pose in the first
    /// frame): the refined pose and its inlier count, or `None` when there is no depth, the fit
    /// fails or explains too little of the frame. A frame that overlaps its reference by less
    /// than `icp_keyframe_overlap` becomes the reference. Also: the directions left at the guess.
    /// With [`StabiliseParams::photometric`], the directions the depth leaves free are then
    /// aligned on the image (`image`, this frame's pyramid; `exclude`, its hand pixels).
    fn refine(&mut self, current: &DepthFrame, guess: &Pose, image: &Pyramid, exclude: &[bool]) -> Option<(Pose, u32, usize)> {
        let p = &self.params;
        let ip = p.icp.as_ref()?;
        let (w, h) = (current.width, current.height);
        let ip = IcpParams { stride: icp_stride(w, h, p.icp_points), ..ip.clone() };
        let Some(reference) = &self.reference else {
            self.reference = Some(self.reference_at(current.clone(), *guess, image));
            return None;
        };
        let fit = align(&reference.depth, current, &(reference.pose.inverse() * guess), &ip).ok().filter(|f| f.overlap() >= p.icp_min_overlap)?;
        let mut t_ref_cur = fit.pose;
        if let (Some(pp), Some(photo_ref), false) = (&p.photometric, &reference.photo, fit.free.is_empty()) {
            if let Some(photo) = refine_free(photo_ref, current, image, &reference.depth.intrinsics, &fit.pose, &fit.free, Some(exclude), pp) {
                t_ref_cur = photo.pose;
            }
        }
        let pose = reference.pose * t_ref_cur;
        if fit.overlap() < p.icp_keyframe_overlap {
            self.reference = Some(self.reference_at(current.clone(), pose, image));
        }
        Some((pose, fit.inliers as u32, fit.degenerate_dims()))
    }

    /// `depth` (a frame's static depth, its camera at `pose`, its image `image`) as the reference.
    fn reference_at(&self, depth: DepthFrame, pose: Pose, image: &Pyramid) -> Reference {
        let photo = self.params.photometric.as_ref().map(|pp| PhotoReference::new(&depth, image, pp));
        Reference { depth, pose, photo }
    }

    /// `T_key_cur` (p_key = T · p_cur) and which correspondences are inliers.
    fn fit(&self, cur: &[(usize, [f32; 2], Point3<f64>)], seed: u64) -> Option<(Pose, Vec<bool>)> {
        let p = &self.params;
        if cur.len() < p.min_points.max(3) {
            return None;
        }
        let src: Vec<Point3<f64>> = cur.iter().map(|c| c.2).collect();
        let dst: Vec<Point3<f64>> = cur.iter().map(|c| self.tracks[c.0].anchor).collect();
        let rp = RansacParams { threshold: p.inlier_m, max_iterations: p.ransac_iterations.max(1), confidence: 0.999, min_inliers: p.min_points, seed };
        let cons = ransac_rigid(&src, &dst, &rp).ok()?;
        // Refinement over the consensus: Kabsch weighted by depth noise (σ ∝ z²) and a Cauchy
        // loss on the residual, re-solved a few times.
        let mut t = cons.model;
        let mut set = cons.inliers;
        let c = p.inlier_m * 0.5;
        for _ in 0..4 {
            let (s, d): (Vec<_>, Vec<_>) = set.iter().map(|&i| (src[i], dst[i])).unzip();
            let wts: Vec<f64> = set
                .iter()
                .map(|&i| {
                    let r = (t * src[i] - dst[i]).norm() / c;
                    let z2 = src[i].z * src[i].z + dst[i].z * dst[i].z;
                    1.0 / ((1.0 + r * r) * z2.max(1e-6) * z2.max(1e-6))
                })
                .collect();
            t = kabsch(&s, &d, Some(&wts)).ok()?;
            set = (0..src.len()).filter(|&i| (t * src[i] - dst[i]).norm() <= p.inlier_m).collect();
            if set.len() < p.min_points.max(3) {
                return None;
            }
        }
        let mut mask = vec![false; src.len()];
        for i in set {
            mask[i] = true;
        }
        Some((t, mask))
    }

    /// Add corners in the static mask (away from current tracks) up to `points`; anchors in this
    /// frame, which becomes the keyframe.
    fn reseed(&mut self, pyr: &Pyramid, depth_m: &[f32], k: &CameraIntrinsics, hand: &[bool]) {
        let p = &self.params;
        let (w, h) = (pyr.base().width, pyr.base().height);
        let want = p.points.saturating_sub(self.tracks.len());
        if want > 0 {
            // Seeds keep `edge_margin_px` off depth silhouettes: in texture-poor scenes most
            // corners are occlusion junctions, which are no fixed 3D point.
            let stat = erode(&static_mask(depth_m, w, h, p.min_depth_m, p.max_depth_m, 0.03, hand), w, h, p.edge_margin_px);
            let mut existing: Vec<[f32; 2]> = self.tracks.iter().map(|t| t.px).collect();
            let min_dist = (0.5 * ((w * h) as f32 / p.points.max(1) as f32).sqrt()).max(4.0);
            // The dominant planes first (what moves is rarely a large plane), then the rest.
            let (_, on_plane) = dominant_planes(depth_m, k, p.planes, (2.0 * p.inlier_m).min(0.03), p.min_depth_m, p.max_depth_m);
            let first = if p.planes > 0 { good_features(&pyr.levels[0], |x, y| stat[y * w + x] && on_plane[y * w + x], want, 0.01, min_dist, &existing) } else { vec![] };
            existing.extend_from_slice(&first);
            let rest = good_features(&pyr.levels[0], |x, y| stat[y * w + x], want - first.len(), 0.01, min_dist, &existing);
            for q in first.into_iter().chain(rest) {
                let z = depth_m[q[1] as usize * w + q[0] as usize];
                self.tracks.push(Track { px: q, anchor: lift(k, q[0], q[1], z) });
            }
        }
        self.seeded = self.tracks.len();
    }
}

impl Stage for Stabilise {
    fn name(&self) -> &'static str {
        "stabilise"
    }
    fn version(&self) -> u32 {
        // 2: seeds on the dominant depth planes first (`planes`).
        // 3: the arm is masked along with the hand; seeds keep `edge_margin_px` off silhouettes.
        // 4: point-to-plane ICP of the static depth refines every pose (`icp`); frames where
        //    the device reports no hand mask the nearest reported hands of the clip.
        // 5: moving-region mask (`moving`): what no longer fits the first frame under the
        //    estimated motion is left out of tracks and ICP, and the pose re-fitted.
        // 6: directions the depth leaves free aligned on the image (`photometric`).
        // 7: the photometric step keeps clear of what the hand holds (`hand_clearance`).
        7
    }
    fn doc(&self) -> &'static str {
        "camera pose of every clip frame relative to the first: static mask, LK point tracks, depth, RANSAC SE(3), point-to-plane ICP, photometric alignment where the depth leaves directions free"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["clips", "frame_index", "frame_signals"]
    }
    fn output(&self) -> &'static str {
        "camera_poses"
    }
    fn fanout(&self) -> Fanout {
        Fanout::PerClip
    }
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError> {
        let span: ClipSpan = ctx.json_input(0)?;
        let idx: FrameIndex = ctx.json_input(1)?;
        let hands = landmarks_input(ctx, 2)?;
        let params = stabilise_params(ctx)?;
        let (a, b) = (span.first_frame as usize, span.last_frame as usize);
        if a > b || b >= idx.timestamps_ns.len() || b >= hands.frames.len() {
            return Err(StageError::failed(format!("{}: clip {} frames {a}..={b} outside the recording's {} frames", ctx.recording.name, ctx.inputs[0], idx.frames)));
        }
        let mut stab = Stabiliser::new(params);
        let clip_hands: Vec<Vec<Vec<[f32; 2]>>> = hands.frames[a..=b].iter().map(|hs| hs.iter().map(|hd| hd.image_landmarks.iter().map(|l| [l[0], l[1]]).collect()).collect()).collect();
        let mut doc = CameraTrajectoryDoc { format: SKILL_FORMAT, clip: ctx.inputs[0], frames: vec![], timestamps_ns: vec![], rotation_wxyz: vec![], translation_m: vec![], tracked: vec![], inliers: vec![] };
        for f in idx.span_frames(ctx.recording_path(), &ctx.recording.name, a as u64, b as u64)? {
            let f = f?;
            let i = f.index as usize;
            let (w, h) = (f.color.width as usize, f.color.height as usize);
            if f.depth.width as usize != w || f.depth.height as usize != h {
                return Err(StageError::failed(format!("{}: frame {i}: depth {}x{} is not registered to colour {w}x{h}", ctx.recording.name, f.depth.width, f.depth.height)));
            }
            let gray = GrayImage::from_rgb(w, h, &f.color.data);
            let depth = f.depth.to_metres();
            let hand_px = clip_hand_masks(&clip_hands, i - a);
            let hand_refs: Vec<&[[f32; 2]]> = hand_px.iter().map(|v| v.as_slice()).collect();
            let r = stab.step(&gray, &depth, &f.intrinsics, &hand_refs);
            let q = r.pose.rotation;
            doc.frames.push(i as u64);
            doc.timestamps_ns.push(f.timestamp_ns);
            doc.rotation_wxyz.push([q.w, q.i, q.j, q.k]);
            let t = r.pose.translation.vector;
            doc.translation_m.push([t.x, t.y, t.z]);
            doc.tracked.push(r.tracked);
            doc.inliers.push(r.inliers);
        }
        if doc.frames.len() != b - a + 1 {
            return Err(StageError::failed(format!("{}: the recording ended at frame {} inside clip frames {a}..={b}", ctx.recording.name, a + doc.frames.len())));
        }
        ctx.put_json(&doc)
    }
}

/// The hands (2D landmarks per hand) to mask in clip frame `i`, given every clip frame's hands:
/// the frame's own, or, where the tracker reported none (a dropout inside the clip: the hand is
/// still there), those of the nearest frames before and after that have hands, both, so the
/// mask covers where the hand moved in between.
pub fn clip_hand_masks(hands: &[Vec<Vec<[f32; 2]>>], i: usize) -> Vec<Vec<[f32; 2]>> {
    match hands.get(i) {
        Some(h) if !h.is_empty() => h.clone(),
        Some(_) => {
            let before = hands[..i].iter().rev().find(|h| !h.is_empty());
            let after = hands[i + 1..].iter().find(|h| !h.is_empty());
            before.into_iter().chain(after).flatten().cloned().collect()
        }
        None => vec![],
    }
}

/// The pixel stride that samples about `target` points of a `w`×`h` image.
pub fn icp_stride(w: usize, h: usize, target: usize) -> usize {
    (((w * h) as f64 / target.max(1) as f64).sqrt().ceil() as usize).max(1)
}

fn stabilise_params(ctx: &StageContext<'_>) -> Result<StabiliseParams, StageError> {
    let points = ctx.i64("points")?;
    let iters = ctx.i64("ransac_iterations")?;
    let levels = ctx.i64("levels")?;
    let window = ctx.i64("window")?;
    let inlier_m = ctx.f64("inlier_m")?;
    let frac = ctx.f64("keyframe_fraction")?;
    let planes = ctx.i64("planes")?;
    let edge = ctx.i64("edge_margin_px")?;
    let icp_points = ctx.i64("icp_points")?;
    let icp_iterations = ctx.i64("icp_iterations")?;
    let (icp_max, icp_min) = (ctx.f64("icp_max_dist_m")?, ctx.f64("icp_min_dist_m")?);
    let (icp_overlap, icp_key) = (ctx.f64("icp_min_overlap")?, ctx.f64("icp_keyframe_overlap")?);
    if icp_points < 100 || icp_iterations < 1 || !(icp_min > 0.0 && icp_max >= icp_min) || !(0.0..=1.0).contains(&icp_overlap) || !(0.0..=1.0).contains(&icp_key) {
        return Err(StageError::failed(format!(
            "stages.stabilise: icp_points ({icp_points}) >= 100, icp_iterations ({icp_iterations}) >= 1, 0 < icp_min_dist_m ({icp_min}) <= icp_max_dist_m ({icp_max}), icp_min_overlap ({icp_overlap}) and icp_keyframe_overlap ({icp_key}) in 0..=1"
        )));
    }
    if points < 8 || iters < 1 || !(1..=8).contains(&levels) || window < 3 || window % 2 == 0 || inlier_m.is_nan() || inlier_m <= 0.0 || !(0.0..=1.0).contains(&frac) || !(0..=8).contains(&planes) || !(0..=16).contains(&edge) {
        return Err(StageError::failed(format!(
            "stages.stabilise: points ({points}) >= 8, ransac_iterations ({iters}) >= 1, levels ({levels}) in 1..=8, window ({window}) odd >= 3, inlier_m ({inlier_m}) > 0, keyframe_fraction ({frac}) in 0..=1, planes ({planes}) in 0..=8, edge_margin_px ({edge}) in 0..=16"
        )));
    }
    let (moving_min, moving_max) = (ctx.f64("moving_min_residual_m")?, ctx.f64("moving_max_fraction")?);
    if !(moving_min > 0.0) || !(0.0..=1.0).contains(&moving_max) {
        return Err(StageError::failed(format!("stages.stabilise: moving_min_residual_m ({moving_min}) > 0, moving_max_fraction ({moving_max}) in 0..=1")));
    }
    let (min_depth_m, max_depth_m) = (ctx.f64("min_depth_m")? as f32, ctx.f64("max_depth_m")? as f32);
    let lk = LkParams { window: window as usize, levels: levels as usize, max_fb_error: ctx.f64("max_fb_px")? as f32, ..LkParams::default() };
    Ok(StabiliseParams {
        points: points as usize,
        ransac_iterations: iters as usize,
        inlier_m,
        lk,
        hand_margin_px: ctx.f64("hand_margin_px")? as f32,
        keyframe_fraction: frac,
        min_depth_m,
        max_depth_m,
        min_points: 8,
        planes: planes as usize,
        edge_margin_px: edge as usize,
        icp: ctx.bool("icp")?.then(|| IcpParams {
            iterations: icp_iterations as usize,
            max_dist_m: icp_max,
            min_dist_m: icp_min,
            min_depth_m,
            max_depth_m,
            ..IcpParams::default()
        }),
        icp_points: icp_points as usize,
        icp_min_overlap: icp_overlap,
        icp_keyframe_overlap: icp_key,
        moving: ctx.bool("moving")?.then(|| MovingParams { min_residual_m: moving_min, max_fraction: moving_max, ..MovingParams::default() }),
        photometric: ctx.bool("photometric")?.then(PhotoParams::default),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::geometry::pose_from_axis_angle;
    use nalgebra::Vector3;

    /// Ray-cast a textured plane z = 1 + 0.3·x (camera frame of the first view) into a camera at
    /// `pose` (first ← current).
    fn render(k: &CameraIntrinsics, pose: &Pose) -> (GrayImage, Vec<f32>) {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![0f32; w * h];
        let tex = |x: f64, y: f64| 120.0 + 50.0 * (23.0 * x).sin() * (19.0 * y).cos() + 40.0 * (61.0 * x + 7.0).sin() * (53.0 * y + 3.0).sin();
        let img = GrayImage::from_fn(w, h, |u, v| {
            let d = pose.rotation * Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let o = pose.translation.vector;
            // (o + s d).z = 1 + 0.3 (o + s d).x
            let s = (1.0 + 0.3 * o.x - o.z) / (d.z - 0.3 * d.x);
            let p = o + s * d;
            depth[v * w + u] = (s * 1.0) as f32; // d has z = 1 in the current camera: s is the depth
            tex(p.x, p.y) as f32
        });
        (img, depth)
    }

    #[test]
    fn the_image_places_the_camera_along_the_edge_the_depth_leaves_free() {
        // The camera slides 4 mm a frame along a floor–wall edge; the tracked points are made
        // useless (no fit reaches min_points), as on the plain tables of the synthetic person's
        // rooms, so ICP alone keeps the camera where it was along the edge.
        let (k, render) = photometric::tests::scene();
        let run = |photometric: Option<PhotoParams>| {
            let mut s = Stabiliser::new(StabiliseParams { points: 50, min_points: 100_000, photometric, ..Default::default() });
            let mut last = 0.0;
            for i in 0..10 {
                let truth = Pose::from_parts(nalgebra::Translation3::new(0.004 * i as f64, 0.0, 0.0), nalgebra::UnitQuaternion::identity());
                let (img, depth) = render(&truth);
                let r = s.step(&img, &depth, &k, &[]);
                last = (r.pose.translation.vector - truth.translation.vector).norm();
                if i > 0 {
                    assert_eq!(r.free_dims, 1, "frame {i}: the floor and the wall leave one direction");
                }
            }
            last
        };
        let with = run(Some(PhotoParams::default()));
        let without = run(None);
        assert!(with < 0.002, "with the photometric step: {with} m off after 3.6 cm");
        assert!(without > 0.03, "ICP alone keeps the camera still along the edge: {without} m off");
    }

    #[test]
    fn recovers_a_known_camera_motion_and_ignores_the_hand() {
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let mut s = Stabiliser::new(StabiliseParams { points: 150, ..Default::default() });
        let mut worst = 0f64;
        for i in 0..12 {
            let a = i as f64 / 11.0;
            let truth = pose_from_axis_angle(Vector3::new(0.0, 0.04 * a, 0.02 * a), Vector3::new(0.03 * a, -0.01 * a, 0.02 * a));
            let (img, depth) = render(&k, &truth);
            let hand = [[60.0f32, 40.0], [100.0, 40.0], [100.0, 90.0], [60.0, 90.0]];
            let r = s.step(&img, &depth, &k, &[&hand[..]]);
            assert!(!r.held, "frame {i}");
            worst = worst.max((r.pose.translation.vector - truth.translation.vector).norm());
        }
        assert!(worst < 0.003, "translation error {worst} m");
    }

    /// A room (floor y = 0.5, back wall z = 1.6, side walls x = −0.7 and x = 0.8; camera y down)
    /// with a door 0.55 m wide, hinged on the vertical line x = −0.3, z = 0.9 and swung `theta`
    /// towards the camera (0: closed, parallel to the back wall), each surface with its own
    /// texture (the door's moves with it), seen by a camera at `pose` (first ← current).
    fn render_door(k: &CameraIntrinsics, pose: &Pose, theta: f64) -> (GrayImage, Vec<f32>) {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut depth = vec![0f32; w * h];
        let hinge = Vector3::new(-0.3, 0.0, 0.9);
        let along = Vector3::new(theta.cos(), 0.0, -theta.sin());
        let normal = Vector3::new(theta.sin(), 0.0, theta.cos());
        let o = pose.translation.vector;
        let img = GrayImage::from_fn(w, h, |u, v| {
            let d = pose.rotation * Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let (mut best, mut shade) = (f64::INFINITY, 0.0);
            let mut hit = |n: Vector3<f64>, c: f64, tex: &dyn Fn(Vector3<f64>) -> Option<f64>| {
                let den = n.dot(&d);
                if den.abs() > 1e-9 {
                    let s = (c - n.dot(&o)) / den;
                    if s > 0.0 && s < best {
                        if let Some(g) = tex(o + s * d) {
                            best = s;
                            shade = g;
                        }
                    }
                }
            };
            let wall = |a: f64, b: f64| Some(110.0 + 45.0 * (17.0 * a).sin() * (13.0 * b).cos() + 35.0 * (47.0 * a + 3.0).sin() * (41.0 * b + 1.0).sin());
            hit(Vector3::y(), 0.5, &|p| wall(p.x, p.z));
            hit(Vector3::z(), 1.6, &|p| wall(p.x + 5.0, p.y));
            hit(Vector3::x(), -0.7, &|p| wall(p.z + 9.0, p.y));
            hit(Vector3::x(), 0.8, &|p| wall(p.z - 7.0, p.y));
            hit(normal, normal.dot(&hinge), &|p| {
                let (a, y) = ((p - hinge).dot(&along), p.y);
                ((0.0..=0.55).contains(&a) && (-0.45..=0.5).contains(&y)).then(|| 130.0 + 60.0 * (29.0 * a).sin() * (31.0 * y).sin() + 30.0 * (67.0 * a + 2.0).cos())
            });
            depth[v * w + u] = ((best * 1000.0).round() / 1000.0) as f32;
            shade as f32
        });
        (img, depth)
    }

    #[test]
    fn a_large_door_swinging_shut_does_not_move_the_camera() {
        // The camera moves 4 cm and turns 2.5° while the door, swung 60° open in the first frame
        // (at rest there, as doors are when a clip starts), closes to 5° from frame 3 on: in the
        // last frames it fills about half of the view. Once it moves it no longer fits the first
        // frame; without the mask its tracks and depth pull the estimate by millimetres as it
        // starts (Tukey weights drop it only once it is far off); with the mask it is found in
        // the frame where it starts and left out from the next.
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let n = 16;
        let run = |params: StabiliseParams| {
            let mut s = Stabiliser::new(params);
            // Worst translation (m) and rotation (°) error after the door's first moving frame,
            // and the largest moving fraction.
            let mut worst = (0f64, 0f64, 0f32);
            for i in 0..n {
                let a = i as f64 / (n - 1) as f64;
                let truth = pose_from_axis_angle(Vector3::new(0.02 * a, -0.035 * a, 0.01 * a), Vector3::new(0.025 * a, -0.01 * a, 0.03 * a));
                let door = if i < 3 { 1.05 } else { 1.05 - 0.96 * smooth((i - 3) as f64 / (n - 4) as f64) };
                let (img, depth) = render_door(&k, &truth, door);
                let r = s.step(&img, &depth, &k, &[]);
                assert!(!r.held, "frame {i}");
                if i > 4 {
                    worst.0 = worst.0.max((r.pose.translation.vector - truth.translation.vector).norm());
                    worst.1 = worst.1.max(r.pose.rotation.angle_to(&truth.rotation).to_degrees());
                }
                worst.2 = worst.2.max(r.dynamic_fraction);
            }
            worst
        };
        let with = run(StabiliseParams { points: 150, ..Default::default() });
        let without = run(StabiliseParams { points: 150, moving: None, ..Default::default() });
        assert!(with.0 < 0.001 && with.1 < 0.05, "with the moving mask: {:.2} mm {:.3}°", with.0 * 1e3, with.1);
        assert!(with.2 > 0.3, "the door is found moving: {}", with.2);
        assert!(without.0 > 0.005, "without the mask the door pulls the estimate: {:.2} mm", without.0 * 1e3);
        assert_eq!(without.2, 0.0);
    }

    /// Minimum-jerk progress on [0, 1].
    fn smooth(t: f64) -> f64 {
        let t = t.clamp(0.0, 1.0);
        t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
    }

    #[test]
    fn a_frame_without_depth_holds_the_pose_and_recovers() {
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        // The tracked points alone (ICP would place the frame after the blind one from its depth
        // at once: checked at the end).
        let mut s = Stabiliser::new(StabiliseParams { points: 120, icp: None, ..Default::default() });
        let moved = pose_from_axis_angle(Vector3::new(0.0, 0.01, 0.0), Vector3::new(0.01, 0.0, 0.0));
        let (img0, d0) = render(&k, &Pose::identity());
        let (img1, d1) = render(&k, &moved);
        assert!(!s.step(&img0, &d0, &k, &[]).held);
        let r = s.step(&img1, &d1, &k, &[]);
        assert!((r.pose.translation.vector - moved.translation.vector).norm() < 0.002);
        // Depth drops out: the pose is held, not invented.
        let blind = s.step(&img1, &vec![0.0; d1.len()], &k, &[]);
        assert!(blind.held && blind.inliers == 0);
        assert_eq!(blind.pose, r.pose);
        // Depth is back: tracking resumes from the held pose.
        let back = s.step(&img1, &d1, &k, &[]);
        assert!(back.held, "no points were seeded in the blind frame");
        let again = s.step(&img1, &d1, &k, &[]);
        assert!(!again.held && (again.pose.translation.vector - moved.translation.vector).norm() < 0.002);
        // With ICP: held while blind, then placed by the depth against the first frame.
        let mut s = Stabiliser::new(StabiliseParams { points: 120, ..Default::default() });
        s.step(&img0, &d0, &k, &[]);
        s.step(&img1, &d1, &k, &[]);
        assert!(s.step(&img1, &vec![0.0; d1.len()], &k, &[]).held);
        let back = s.step(&img1, &d1, &k, &[]);
        assert!(!back.held && back.refined && back.inliers == 0, "{back:?}");
        assert!((back.pose.translation.vector - moved.translation.vector).norm() < 0.002);
    }

    #[test]
    fn depth_places_the_camera_where_a_textureless_scene_gives_no_points() {
        // The ICP test room (floor, walls, a box, a tilted board) in flat grey: no corners, so
        // the tracked points fail every frame and the pose comes from the depth alone.
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let flat = GrayImage::from_fn(160, 120, |_, _| 128.0);
        let mut s = Stabiliser::new(StabiliseParams { points: 100, ..Default::default() });
        let mut worst = (0f64, 0f64);
        for i in 0..8 {
            let a = i as f64 / 7.0;
            let truth = pose_from_axis_angle(Vector3::new(0.02 * a, -0.03 * a, 0.01 * a), Vector3::new(0.04 * a, -0.01 * a, 0.03 * a));
            let depth = super::icp::tests::render(&k, &truth, None);
            let r = s.step(&flat, &depth, &k, &[]);
            if i > 0 {
                assert!(r.refined && !r.held && r.inliers == 0, "frame {i}: {r:?}");
            }
            worst.0 = worst.0.max((r.pose.translation.vector - truth.translation.vector).norm());
            worst.1 = worst.1.max(r.pose.rotation.angle_to(&truth.rotation).to_degrees());
        }
        assert!(worst.0 < 0.002 && worst.1 < 0.1, "worst error {:.2} mm {:.3}°", worst.0 * 1e3, worst.1);
        // Without ICP the same frames are held at the first pose.
        let mut s = Stabiliser::new(StabiliseParams { points: 100, icp: None, ..Default::default() });
        s.step(&flat, &super::icp::tests::render(&k, &Pose::identity(), None), &k, &[]);
        let moved = pose_from_axis_angle(Vector3::zeros(), Vector3::new(0.03, 0.0, 0.0));
        let r = s.step(&flat, &super::icp::tests::render(&k, &moved, None), &k, &[]);
        assert!(r.held && !r.refined && r.pose == Pose::identity());
    }

    #[test]
    fn a_dropout_masks_the_nearest_reported_hands() {
        let h = |x: f32| vec![vec![[x, 10.0f32], [x + 5.0, 20.0]]];
        let clip = vec![h(10.0), vec![], vec![], h(40.0), vec![]];
        assert_eq!(clip_hand_masks(&clip, 0), h(10.0));
        let both: Vec<Vec<[f32; 2]>> = h(10.0).into_iter().chain(h(40.0)).collect();
        assert_eq!(clip_hand_masks(&clip, 1), both);
        assert_eq!(clip_hand_masks(&clip, 2), both);
        assert_eq!(clip_hand_masks(&clip, 4), h(40.0), "after the last report: the last hands");
        assert!(clip_hand_masks(&[vec![], vec![]], 1).is_empty() && clip_hand_masks(&clip, 9).is_empty());
    }

    #[test]
    fn dominant_planes_mark_the_table_not_the_box_on_it() {
        // A table plane z = 1 + 0.3·x with a box 10 cm closer in the middle of the image.
        let k = CameraIntrinsics::pinhole(160, 120, 140.0, 140.0, 79.5, 59.5);
        let (_, mut depth) = render(&k, &Pose::identity());
        let in_box = |x: usize, y: usize| (60..100).contains(&x) && (40..80).contains(&y);
        for y in 0..120 {
            for x in 0..160 {
                if in_box(x, y) {
                    depth[y * 160 + x] -= 0.1;
                }
            }
        }
        let (planes, on) = dominant_planes(&depth, &k, 2, 0.01, 0.1, 5.0);
        assert_eq!(planes.len(), 1, "the box top is too small to count as a dominant plane");
        let n = planes[0].normal.into_inner();
        assert!((n.x.abs() / n.z.abs() - 0.3).abs() < 0.01, "{n:?}");
        assert!(on[10 * 160 + 10] && on[110 * 160 + 150], "table pixels");
        assert!(!on[60 * 160 + 80], "box pixel");
        assert!(dominant_planes(&depth, &k, 0, 0.01, 0.1, 5.0).1.iter().all(|b| !b));
    }

    #[test]
    fn depth_at_refuses_silhouettes_and_holes() {
        let d = [1.0f32, 1.0, 2.0, 1.0, 1.0, 2.0, 0.0, 1.0, 1.0];
        assert_eq!(depth_at(&d, 3, 3, 0.5, 0.5, 0.1, 5.0), Some(1.0));
        assert_eq!(depth_at(&d, 3, 3, 1.5, 0.5, 0.1, 5.0), None, "across a depth step");
        assert_eq!(depth_at(&d, 3, 3, 0.5, 1.5, 0.1, 5.0), None, "hole");
        assert_eq!(depth_at(&d, 3, 3, -0.5, 0.5, 0.1, 5.0), None);
    }
}
