//! `hand3d` (per clip): the trajectory M of R+X — the manipulating hand's 21 joints in the clip's
//! frames from its first measurement on (`lead_in = "drop"`, the default), metric, in the clip's
//! first camera frame ([`HandTrajectoryDoc`]).
//!
//! Per frame, in that frame's camera:
//! - device hand tracking (`hands` with `source = "device"`): its metric joints, moved along the
//!   hand's viewing ray to sit `surface_offset_m` behind the depth image's surface at their
//!   pixels (`device_depth`; [`device_depth_error`], its median over nearby frames): headset
//!   tracking errs most in depth;
//! - the image model: each 2D landmark is lifted with the median depth of a small window around
//!   it, depths far from the hand's median depth are rejected (background seen between fingers,
//!   the object held), and the model's metric hand shape (MediaPipe world landmarks) is fitted to
//!   the lifted joints by RANSAC over similarity transforms (`umeyama`, scale 0.6–1.6). Joints
//!   without a usable depth, or off the fit, take the fitted shape's position; the fit's RMS is the
//!   residual. Without a consensus the lifted joints stay and the residual is a free-scale fit's.
//!
//! Then every frame is moved into the first camera frame with the `stabilise` poses. The hand
//! followed is the one seen in most clip frames (the right hand on a tie). Frames without it, or
//! without a usable fit, are interpolated linearly in time between measured frames (at the ends,
//! the end frame's hand carried on rigidly at its fitted velocity) and marked `measured = false`.
//!
//! A clip is extended back to where its hand enters the view ([`super::clips`]), and in those
//! frames nothing has measured the hand. `lead_in` says what the trajectory holds there:
//! - `"drop"` (default): the trajectory starts at the first measured frame, still in the clip's
//!   first camera frame (where the first frame's descriptors are). Hand error 1.47 cm on the
//!   full eval (seed 1); the frames before the first measurement carry no joints.
//! - `"extrapolate"`: the first measured hand carried back at its fitted velocity. On the same
//!   eval (244 such frames) it is 13.9 cm off the truth on average, up to 52 cm on box openings,
//!   whose hands come in on a curve; the whole hand error is 2.01 cm. Those frames made every
//!   clip start at the hand entering the view, which the executor's mean of demonstrations in
//!   normalised time leaned on (box 7 of 10 against 5 with "drop"); it now time-warps them onto
//!   one another first (`rpx_executor::imitate::geometric::GeometricParams::warp_band`), and
//!   "drop" opened the box in 6 (README, full Table 1).
//!
//! ```
//! use rpx_compiler::stages::hand3d::window_median_depth;
//! let mut depth = vec![1.0f32; 25];
//! depth[12] = 0.0; // a hole under the landmark
//! depth[13] = 3.0; // one far sample
//! assert_eq!(window_median_depth(&depth, 5, 5, 2.0, 2.0, 1, 0.1, 5.0), Some(1.0));
//! ```
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::{ransac, umeyama, Estimator, RansacParams, Sim3};
use rpx_core::index::skill::{CameraTrajectoryDoc, HandTrajectoryDoc, SKILL_FORMAT};

use super::clips::ClipSpan;
use super::hands::{landmarks_input, FrameHand};
use super::ingest::FrameIndex;
use crate::stage::{Fanout, ParamKind, ParamSpec, Stage, StageContext, StageError};
use crate::store::ObjectId;

pub struct Hand3d;

static PARAMS: &[ParamSpec] = &[
    ParamSpec { name: "depth_window", kind: ParamKind::Int, default: "2", doc: "radius (pixels) of the window whose median depth lifts a landmark" },
    ParamSpec { name: "max_depth_dev_m", kind: ParamKind::Float, default: "0.08", doc: "joint depths further than this from the hand's median depth are rejected" },
    ParamSpec { name: "fit_inlier_m", kind: ParamKind::Float, default: "0.02", doc: "RANSAC inlier distance of the hand-shape fit" },
    ParamSpec { name: "joints", kind: ParamKind::Str, default: "\"measured\"", doc: "measured: lifted joints where they agree with the fit, the fitted shape elsewhere | fitted: the fitted shape everywhere" },
    ParamSpec { name: "min_depth_m", kind: ParamKind::Float, default: "0.1", doc: "depth below this is invalid" },
    ParamSpec { name: "max_depth_m", kind: ParamKind::Float, default: "5.0", doc: "depth above this is invalid" },
    ParamSpec { name: "device_depth", kind: ParamKind::Bool, default: "true", doc: "device hand joints are moved along the hand's viewing ray to sit surface_offset_m behind the depth image's surface at their pixels (a headset's stereo tracking errs most in depth)" },
    ParamSpec { name: "surface_offset_m", kind: ParamKind::Float, default: "0.01", doc: "how far joints lie behind the hand's visible surface (about a finger's half-thickness)" },
    ParamSpec { name: "device_depth_dev_m", kind: ParamKind::Float, default: "0.04", doc: "joints whose surface depth disagrees with the device by more than this (background, an occluder) are not used for device_depth" },
    ParamSpec { name: "device_depth_window", kind: ParamKind::Int, default: "7", doc: "device_depth: the depth error applied to a frame is the median of those within this many frames of it" },
    ParamSpec { name: "extrapolate_fit_s", kind: ParamKind::Float, default: "0.3", doc: "clip frames after the last (with lead_in = \"extrapolate\", also before the first) measured frame carry the hand on at the velocity fitted to the measured frames within this long of it (0: hold the first/last joints)" },
    ParamSpec { name: "lead_in", kind: ParamKind::Str, default: "\"drop\"", doc: "clip frames before the hand's first measurement (it is entering the view, not reported yet): drop: the trajectory starts at the first measured frame, still in the clip's first camera frame | extrapolate: the first measured hand carried back at its fitted velocity (13.9 cm off the truth there on the full eval)" },
];

/// Median of the valid depths (within [lo, hi]) in the (2r+1)² window around (u, v).
#[allow(clippy::too_many_arguments)]
pub fn window_median_depth(depth: &[f32], width: usize, height: usize, u: f32, v: f32, r: usize, lo: f32, hi: f32) -> Option<f32> {
    if !(u.is_finite() && v.is_finite()) {
        return None;
    }
    let (cx, cy) = (u.round() as isize, v.round() as isize);
    let r = r as isize;
    let mut vals: Vec<f32> = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
    for y in cy - r..=cy + r {
        for x in cx - r..=cx + r {
            if x < 0 || y < 0 || x as usize >= width || y as usize >= height {
                continue;
            }
            let z = depth[y as usize * width + x as usize];
            if z >= lo && z <= hi {
                vals.push(z);
            }
        }
    }
    median(&mut vals)
}

/// Mean of the 21 joints.
fn centroid<T: Copy + Into<f64>>(joints: &[[T; 3]; 21]) -> [f64; 3] {
    std::array::from_fn(|c| joints.iter().map(|p| p[c].into()).sum::<f64>() / 21.0)
}

/// The upper of the middle two for an even count (the device-depth estimates; `median` below
/// averages them).
fn upper_median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Settings of [`lift_hand`].
#[derive(Clone, Debug)]
pub struct LiftParams {
    pub window: usize,
    pub max_depth_dev_m: f32,
    pub fit_inlier_m: f64,
    pub fitted_only: bool,
    pub min_depth_m: f32,
    pub max_depth_m: f32,
}

impl Default for LiftParams {
    fn default() -> Self {
        LiftParams { window: 2, max_depth_dev_m: 0.08, fit_inlier_m: 0.02, fitted_only: false, min_depth_m: 0.1, max_depth_m: 5.0 }
    }
}

/// Similarity fit of the hand shape (src) to lifted joints (dst): minimal sample 3.
struct ShapeFit;

impl Estimator for ShapeFit {
    type Datum = (Point3<f64>, Point3<f64>);
    type Model = Sim3;
    fn sample_size(&self) -> usize {
        3
    }
    fn fit(&self, data: &[Self::Datum], indices: &[usize]) -> Option<Sim3> {
        let (s, d): (Vec<_>, Vec<_>) = indices.iter().map(|&i| data[i]).unzip();
        let m = umeyama(&s, &d, None).ok()?;
        // A hand shape in metres scaled by more than this is a bad sample, not a hand.
        (0.6..=1.6).contains(&m.scaling()).then_some(m)
    }
    fn residual(&self, m: &Sim3, d: &Self::Datum) -> f64 {
        (m * d.0 - d.1).norm()
    }
}

/// Metric camera-frame joints of one model-detected hand from its landmarks and the depth image;
/// `None` when fewer than 4 joints have a usable depth. Without a hand-sized consensus the lifted
/// joints are kept as they are and the residual is that of a free-scale fit.
/// Returns the joints and the fit's RMS residual (metres).
pub fn lift_hand(hand: &FrameHand, depth: &[f32], k: &CameraIntrinsics, p: &LiftParams) -> Option<([[f64; 3]; 21], f64)> {
    if hand.image_landmarks.len() != 21 || hand.world_landmarks.len() != 21 {
        return None;
    }
    let (w, h) = (k.width as usize, k.height as usize);
    if depth.len() != w * h {
        return None;
    }
    let z: Vec<Option<f32>> = hand.image_landmarks.iter().map(|l| window_median_depth(depth, w, h, l[0], l[1], p.window, p.min_depth_m, p.max_depth_m)).collect();
    let mut zs: Vec<f32> = z.iter().flatten().copied().collect();
    let hand_z = median(&mut zs)?;
    let lifted: Vec<Option<Point3<f64>>> = z
        .iter()
        .zip(&hand.image_landmarks)
        .map(|(z, l)| {
            let z = (*z).filter(|z| (z - hand_z).abs() <= p.max_depth_dev_m)?;
            let q = k.back_project(l[0] as f64, l[1] as f64, z as f64);
            Some(Point3::new(q[0], q[1], q[2]))
        })
        .collect();
    let shape: Vec<Point3<f64>> = hand.world_landmarks.iter().map(|s| Point3::new(s[0] as f64, s[1] as f64, s[2] as f64)).collect();
    let (data, joint_of): (Vec<_>, Vec<usize>) = lifted.iter().enumerate().filter_map(|(j, q)| q.map(|q| ((shape[j], q), j))).unzip();
    if data.len() < 4 {
        return None;
    }
    let rp = RansacParams { threshold: p.fit_inlier_m, max_iterations: 200, confidence: 0.999, min_inliers: 4, seed: 21 };
    let (model, inliers, rms) = match ransac(&ShapeFit, &data, &rp) {
        Ok(c) => (c.model, c.inliers, c.rms),
        // No hand-sized consensus (landmarks whose image size disagrees with the depth, as with a
        // photo pasted on a plane): keep the lifted joints, fill the others from a free-scale fit
        // of all of them; the residual says how poorly the shape agreed.
        Err(_) => {
            let (s, d): (Vec<_>, Vec<_>) = data.iter().copied().unzip();
            let m = umeyama(&s, &d, None).ok()?;
            let rms = (data.iter().map(|(a, b)| (m * a - b).norm_squared()).sum::<f64>() / data.len() as f64).sqrt();
            (m, (0..data.len()).collect(), rms)
        }
    };
    let mut inlier = [false; 21];
    for &i in &inliers {
        inlier[joint_of[i]] = true;
    }
    let mut out = [[0f64; 3]; 21];
    for j in 0..21 {
        let q = match lifted[j] {
            Some(q) if inlier[j] && !p.fitted_only => q,
            _ => model * shape[j],
        };
        out[j] = [q.x, q.y, q.z];
    }
    Some((out, rms))
}

/// The label followed through the clip: most frames, right first on a tie.
pub fn pick_hand(frames: &[Vec<FrameHand>]) -> Option<String> {
    let count = |label: &str| frames.iter().filter(|f| f.iter().any(|h| h.handedness == label)).count();
    let (r, l) = (count("right"), count("left"));
    match (r, l) {
        (0, 0) => None,
        _ if r >= l => Some("right".into()),
        _ => Some("left".into()),
    }
}

/// Fill unmeasured frames linearly in time between measured neighbours, holding at the ends.
pub fn interpolate_gaps(ts: &[u64], joints: &mut [[[f32; 3]; 21]], measured: &[bool]) {
    let idx: Vec<usize> = (0..measured.len()).filter(|&i| measured[i]).collect();
    let (Some(&first), Some(&last)) = (idx.first(), idx.last()) else { return };
    for i in 0..measured.len() {
        if measured[i] {
            continue;
        }
        if i < first {
            joints[i] = joints[first];
        } else if i > last {
            joints[i] = joints[last];
        } else {
            let b = idx[idx.partition_point(|&m| m < i)];
            let a = idx[idx.partition_point(|&m| m < i) - 1];
            let span = ts[b].saturating_sub(ts[a]).max(1) as f64;
            let t = (ts[i].saturating_sub(ts[a]) as f64 / span) as f32;
            let (ja, jb) = (joints[a], joints[b]);
            for j in 0..21 {
                for c in 0..3 {
                    joints[i][j][c] = ja[j][c] + t * (jb[j][c] - ja[j][c]);
                }
            }
        }
    }
}

/// Frames before the first and after the last measured frame carry that end frame's hand on,
/// rigidly, at the velocity of the joints' centroid fitted by least squares to the measured
/// frames within `fit_ns` of that end (clips are extended to where the hand enters and leaves
/// the view, where the tracker has not reported it yet: the hand is moving there, and holding
/// it still would misplace it by all of that motion). The shape is the end frame's: joints
/// extrapolated each at its own velocity spread the hand apart (a 26 cm grip aperture on the
/// full eval's box openings, which the describer then read as a grip opening). Ends with fewer
/// than two measured frames in the window are left as they are.
pub fn extrapolate_ends(ts: &[u64], joints: &mut [[[f32; 3]; 21]], measured: &[bool], fit_ns: u64) {
    let n = measured.len().min(ts.len()).min(joints.len());
    let idx: Vec<usize> = (0..n).filter(|&i| measured[i]).collect();
    let (Some(&first), Some(&last)) = (idx.first(), idx.last()) else { return };
    if fit_ns == 0 {
        return;
    }
    // Centroid velocity (m/ns) over `frames`, by least squares.
    let velocity = |frames: Vec<usize>, joints: &[[[f32; 3]; 21]]| -> Option<[f64; 3]> {
        if frames.len() < 2 {
            return None;
        }
        let t: Vec<f64> = frames.iter().map(|&i| ts[i] as f64).collect();
        let mt = t.iter().sum::<f64>() / t.len() as f64;
        let stt: f64 = t.iter().map(|d| (d - mt) * (d - mt)).sum();
        if !(stt > 0.0) {
            return None;
        }
        let c: Vec<[f64; 3]> = frames.iter().map(|&i| centroid(&joints[i])).collect();
        Some(std::array::from_fn(|k| {
            let m = c.iter().map(|p| p[k]).sum::<f64>() / c.len() as f64;
            c.iter().zip(&t).map(|(p, d)| (d - mt) * (p[k] - m)).sum::<f64>() / stt
        }))
    };
    let carry = |joints: &mut [[[f32; 3]; 21]], from: usize, to: std::ops::Range<usize>, v: [f64; 3]| {
        let base = joints[from];
        for i in to {
            let d = ts[i] as f64 - ts[from] as f64;
            joints[i] = base.map(|p| std::array::from_fn(|c| (p[c] as f64 + v[c] * d) as f32));
        }
    };
    if let Some(v) = velocity(idx.iter().copied().filter(|&i| ts[i] - ts[first] <= fit_ns).collect(), joints) {
        carry(joints, first, 0..first, v);
    }
    if let Some(v) = velocity(idx.iter().copied().filter(|&i| ts[last] - ts[i] <= fit_ns).collect(), joints) {
        carry(joints, last, last + 1..n, v);
    }
}

/// How far device joints (camera frame, m) must move in depth to sit `surface_offset_m` behind
/// the depth image's surface at their pixels: the median, over the joints whose surface is within
/// `max_dev_m` of where it should be, of (surface depth + offset − joint depth). A headset's
/// stereo hand tracking errs most in depth (centimetres), where the RGB-D camera measures the
/// hand's surface directly; joints lie inside the fingers and palm, about a finger's
/// half-thickness behind it. `None` when fewer than `min_joints` joints have a usable depth.
pub fn device_depth_error(joints: &[[f64; 3]; 21], depth: &[f32], k: &CameraIntrinsics, p: &LiftParams, surface_offset_m: f64, max_dev_m: f64, min_joints: usize) -> Option<f64> {
    let (w, h) = (k.width as usize, k.height as usize);
    if depth.len() != w * h {
        return None;
    }
    let shifts: Vec<f64> = joints
        .iter()
        .filter_map(|q| {
            let [u, v] = k.project(*q)?;
            let z = window_median_depth(depth, w, h, u as f32, v as f32, p.window, p.min_depth_m, p.max_depth_m)? as f64;
            let s = z + surface_offset_m - q[2];
            (s.abs() <= max_dev_m).then_some(s)
        })
        .collect();
    if shifts.len() < min_joints.max(1) {
        return None;
    }
    upper_median(shifts)
}

/// The hand moved by `dz` in depth along the ray through its centroid (its pixel stays).
pub fn shift_in_depth(joints: &[[f64; 3]; 21], dz: f64) -> [[f64; 3]; 21] {
    let c = centroid(joints);
    if !(c[2] > 1e-3) {
        return *joints;
    }
    let step = c.map(|x| x * dz / c[2]);
    joints.map(|q| std::array::from_fn(|i| q[i] + step[i]))
}

/// Per frame, the median of the depth errors within `r` frames (a tracker's depth bias drifts
/// over seconds; one frame's estimate is noisier than that).
pub fn smooth_depth_errors(dz: &[Option<f64>], r: usize) -> Vec<Option<f64>> {
    (0..dz.len())
        .map(|t| upper_median(dz[t.saturating_sub(r)..=(t + r).min(dz.len() - 1)].iter().flatten().copied().collect()))
        .collect()
}

impl Stage for Hand3d {
    fn name(&self) -> &'static str {
        "hand3d"
    }
    fn version(&self) -> u32 {
        // 2: lifted joints kept (free-scale residual) when the shape fit finds no consensus.
        // 3: frames before the first / after the last measured one are extrapolated
        //    (`extrapolate_fit_s`), not held.
        // 4: extrapolated rigidly (the end frame's hand at its centroid's velocity); device
        //    joints corrected in depth against the depth image (`device_depth`).
        // 5: `lead_in` (with "drop" the trajectory starts at the first measured frame).
        5
    }
    fn doc(&self) -> &'static str {
        "metric 3D hand joints of the clip's frames from the hand's first measurement on (lead_in = \"drop\", the default), in the clip's first camera frame"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["clips", "frame_signals", "camera_poses", "frame_index"]
    }
    fn output(&self) -> &'static str {
        "hand_trajectory"
    }
    fn fanout(&self) -> Fanout {
        Fanout::PerClip
    }
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError> {
        let span: ClipSpan = ctx.json_input(0)?;
        let hands = landmarks_input(ctx, 1)?;
        let cam: CameraTrajectoryDoc = ctx.json_input(2)?;
        let idx: FrameIndex = ctx.json_input(3)?;
        let (a, b) = (span.first_frame as usize, span.last_frame as usize);
        let want: Vec<u64> = (a as u64..=b as u64).collect();
        if a > b || b >= hands.frames.len() || b >= idx.timestamps_ns.len() {
            return Err(StageError::failed(format!("{}: clip {} frames {a}..={b} outside the recording's {} frames", ctx.recording.name, ctx.inputs[0], idx.frames)));
        }
        if cam.frames != want || cam.rotation_wxyz.len() != want.len() || cam.translation_m.len() != want.len() {
            return Err(StageError::failed(format!("{}: camera trajectory {} does not cover clip frames {a}..={b} (input #2 must be `stabilise` of the same clip)", ctx.recording.name, ctx.inputs[2])));
        }
        let mode = ctx.str("joints")?;
        let lp = LiftParams {
            window: ctx.i64("depth_window")?.clamp(0, 32) as usize,
            max_depth_dev_m: ctx.f64("max_depth_dev_m")? as f32,
            fit_inlier_m: ctx.f64("fit_inlier_m")?,
            fitted_only: match mode {
                "measured" => false,
                "fitted" => true,
                other => return Err(StageError::failed(format!("stages.hand3d: joints = {other:?}: expected \"measured\" or \"fitted\""))),
            },
            min_depth_m: ctx.f64("min_depth_m")? as f32,
            max_depth_m: ctx.f64("max_depth_m")? as f32,
        };
        let clip_hands = &hands.frames[a..=b];
        let label = pick_hand(clip_hands).ok_or_else(|| StageError::failed(format!("{}: clip {} (frames {a}..={b}) has no hand in any frame", ctx.recording.name, span.index)))?;
        // Per clip frame: the followed hand (best confidence of that label).
        let chosen: Vec<Option<&FrameHand>> = clip_hands.iter().map(|f| f.iter().filter(|h| h.handedness == label).max_by(|x, y| x.confidence.total_cmp(&y.confidence))).collect();

        let n = want.len();
        let mut joints = vec![[[0f32; 3]; 21]; n];
        let mut measured = vec![false; n];
        let mut residual = vec![0f32; n];
        let mut camera: Vec<Option<([[f64; 3]; 21], f64)>> = chosen.iter().map(|h| h.and_then(|h| h.camera_joints_m.as_ref()).filter(|j| j.len() == 21).map(|j| (std::array::from_fn(|k| [j[k][0] as f64, j[k][1] as f64, j[k][2] as f64]), 0.0))).collect();
        // Model-source hands need the depth images of their frames; device hands too, to be
        // corrected in depth against them.
        let device_depth = ctx.bool("device_depth")?;
        let (surface_offset, depth_dev) = (ctx.f64("surface_offset_m")?, ctx.f64("device_depth_dev_m")?);
        // Frames whose joints came from the device (the rest are lifted from depth below).
        let device: Vec<bool> = camera.iter().map(Option::is_some).collect();
        let need_depth: Vec<bool> = chosen.iter().zip(&device).map(|(h, &d)| h.is_some() && (!d || device_depth)).collect();
        let mut depth_error: Vec<Option<f64>> = vec![None; camera.len()];
        if need_depth.iter().any(|&x| x) {
            // Only the frames from the first to the last that need depth.
            let first = a + need_depth.iter().position(|&x| x).unwrap_or(0);
            let last = a + need_depth.iter().rposition(|&x| x).unwrap_or(0);
            let mut seen = 0;
            for f in idx.span_frames(ctx.recording_path(), &ctx.recording.name, first as u64, last as u64)? {
                let f = f?;
                seen += 1;
                let i = f.index as usize;
                if !need_depth[i - a] {
                    continue;
                }
                if let Some(h) = chosen[i - a] {
                    let metres = f.depth.to_metres();
                    match camera[i - a] {
                        // Six joints: a hand mostly off its surface (entering the view, behind
                        // an object) says nothing about the tracker's depth.
                        Some((cj, _)) => depth_error[i - a] = device_depth_error(&cj, &metres, &f.intrinsics, &lp, surface_offset, depth_dev, 6),
                        None => camera[i - a] = lift_hand(h, &metres, &f.intrinsics, &lp),
                    }
                }
            }
            if seen != last - first + 1 {
                return Err(StageError::failed(format!("{}: the recording ended at frame {} inside clip frames {first}..={last}", ctx.recording.name, first + seen)));
            }
        }
        if device_depth {
            let smoothed = smooth_depth_errors(&depth_error, ctx.i64("device_depth_window")?.clamp(0, 300) as usize);
            for (t, dz) in smoothed.iter().enumerate() {
                if let (true, Some(dz), Some((cj, r))) = (device[t], dz, camera[t]) {
                    camera[t] = Some((shift_in_depth(&cj, *dz), r));
                }
            }
        }
        for t in 0..n {
            let Some((cj, res)) = camera[t] else { continue };
            let [qw, qx, qy, qz] = cam.rotation_wxyz[t];
            let r = UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz));
            let tr = Vector3::from(cam.translation_m[t]);
            for j in 0..21 {
                let p = r * Vector3::from(cj[j]) + tr;
                joints[t][j] = [p.x as f32, p.y as f32, p.z as f32];
            }
            measured[t] = true;
            residual[t] = res as f32;
        }
        if !measured.iter().any(|&m| m) {
            return Err(StageError::failed(format!("{}: clip {} (frames {a}..={b}): the {label} hand has no frame with usable depth (check depth validity around the hand)", ctx.recording.name, span.index)));
        }
        let mut frames = want;
        let start = match ctx.str("lead_in")? {
            "drop" => measured.iter().position(|&m| m).unwrap_or(0),
            "extrapolate" => 0,
            other => return Err(StageError::failed(format!("stages.hand3d: lead_in = {other:?}: expected \"drop\" or \"extrapolate\""))),
        };
        frames.drain(..start);
        joints.drain(..start);
        measured.drain(..start);
        residual.drain(..start);
        let ts: Vec<u64> = frames.iter().map(|&i| idx.timestamps_ns[i as usize]).collect();
        interpolate_gaps(&ts, &mut joints, &measured);
        extrapolate_ends(&ts, &mut joints, &measured, (ctx.f64("extrapolate_fit_s")?.max(0.0) * 1e9) as u64);
        ctx.put_json(&HandTrajectoryDoc { format: SKILL_FORMAT, clip: ctx.inputs[0], handedness: label, frames, timestamps_ns: ts, joints, measured, residual_m: residual })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::geometry::pose_from_axis_angle;

    #[test]
    fn window_median_rejects_outliers_and_holes() {
        let (w, h) = (9, 9);
        let mut d = vec![0.8f32; w * h];
        // Two of the nine samples around (4, 4) are background, one a hole: the median is the hand.
        d[3 * w + 3] = 2.5;
        d[3 * w + 4] = 2.5;
        d[4 * w + 4] = 0.0;
        assert_eq!(window_median_depth(&d, w, h, 4.2, 3.9, 1, 0.1, 5.0), Some(0.8));
        // At the corner only the in-image samples count.
        assert_eq!(window_median_depth(&d, w, h, 0.0, 0.0, 1, 0.1, 5.0), Some(0.8));
        assert_eq!(window_median_depth(&vec![0.0; w * h], w, h, 4.0, 4.0, 2, 0.1, 5.0), None);
        let mut even = vec![1.0f32, 2.0];
        assert_eq!(median(&mut even), Some(1.5));
    }

    /// A hand shape 60 cm in front of a camera, rendered as depth (a disc of the joint's depth at
    /// each joint), with the ring finger over a far background (its depth missing).
    #[test]
    fn lift_recovers_metric_joints_and_fills_missing_ones() {
        let k = CameraIntrinsics::pinhole(320, 240, 300.0, 300.0, 159.5, 119.5);
        let shape: Vec<[f32; 3]> = (0..21).map(|j| {
            let (f, s) = (j / 4, j % 4);
            if j == 0 { [0.0, 0.04, 0.0] } else { [-0.03 + 0.015 * f as f32, 0.02 - 0.02 * s as f32, 0.005 * s as f32] }
        }).collect();
        let pose = pose_from_axis_angle(nalgebra::Vector3::new(0.2, -0.1, 0.3), nalgebra::Vector3::new(0.02, -0.01, 0.6));
        let truth: Vec<Point3<f64>> = shape.iter().map(|s| pose * Point3::new(s[0] as f64, s[1] as f64, s[2] as f64)).collect();
        let mut depth = vec![1.5f32; 320 * 240];
        let mut image = Vec::new();
        for (j, p) in truth.iter().enumerate() {
            let [u, v] = k.project([p.x, p.y, p.z]).unwrap();
            image.push([u as f32, v as f32, 0.0]);
            if (13..=16).contains(&j) {
                continue; // ring finger: only background under it
            }
            for y in (v as isize - 2)..=(v as isize + 2) {
                for x in (u as isize - 2)..=(u as isize + 2) {
                    depth[y as usize * 320 + x as usize] = p.z as f32;
                }
            }
        }
        let hand = FrameHand { handedness: "right".into(), confidence: 1.0, image_landmarks: image, world_landmarks: shape, camera_joints_m: None };
        let (joints, rms) = lift_hand(&hand, &depth, &k, &LiftParams::default()).expect("lifted");
        assert!(rms < 0.005, "rms {rms}");
        for (j, p) in truth.iter().enumerate() {
            let e = (Point3::from(joints[j]) - p).norm();
            assert!(e < 0.01, "joint {j}: error {e} m");
        }
        // Without depth anywhere near the hand there is nothing to lift.
        assert!(lift_hand(&hand, &vec![0.0; 320 * 240], &k, &LiftParams::default()).is_none());
    }

    #[test]
    fn picks_the_hand_seen_most_and_interpolates_gaps() {
        let h = |label: &str| FrameHand { handedness: label.into(), confidence: 0.9, image_landmarks: vec![], world_landmarks: vec![], camera_joints_m: None };
        assert_eq!(pick_hand(&[vec![h("left")], vec![h("left"), h("right")], vec![]]), Some("left".into()));
        assert_eq!(pick_hand(&[vec![h("left")], vec![h("right")]]), Some("right".into()));
        assert_eq!(pick_hand(&[vec![], vec![]]), None);
        let ts = [0u64, 10, 20, 40, 50];
        let mut j = vec![[[0f32; 3]; 21]; 5];
        j[1] = [[1.0; 3]; 21];
        j[3] = [[4.0; 3]; 21];
        let m = [false, true, false, true, false];
        interpolate_gaps(&ts, &mut j, &m);
        assert_eq!(j[0][5], [1.0; 3]);
        assert!((j[2][7][0] - 2.0).abs() < 1e-6, "{:?}", j[2][7]);
        assert_eq!(j[4][20], [4.0; 3]);
    }

    /// A hand measured in frames 2..=5 moving 1 cm per 10 ns along x; frames 0, 1 and 6, 7 are not.
    fn hand_moving_along_x() -> (Vec<u64>, [bool; 8], Vec<[[f32; 3]; 21]>) {
        let ts: Vec<u64> = (0..8).map(|i| i * 10).collect();
        let m = [false, false, true, true, true, true, false, false];
        let mut j = vec![[[0f32; 3]; 21]; 8];
        for i in 2..=5 {
            j[i] = [[0.01 * i as f32, 0.2, 0.5]; 21];
        }
        (ts, m, j)
    }

    #[test]
    fn clip_ends_carry_the_hand_on_at_its_fitted_velocity() {
        let (ts, m, mut j) = hand_moving_along_x();
        interpolate_gaps(&ts, &mut j, &m);
        let held = j.clone();
        extrapolate_ends(&ts, &mut j, &m, 30);
        for i in [0usize, 1, 6, 7] {
            assert!((j[i][3][0] - 0.01 * i as f32).abs() < 1e-5 && (j[i][3][1] - 0.2).abs() < 1e-6, "frame {i}: {:?}", j[i][3]);
        }
        assert_eq!(&j[2..=5], &held[2..=5], "measured frames are untouched");
        // Off, or one measured frame only: held.
        let mut k = held.clone();
        extrapolate_ends(&ts, &mut k, &m, 0);
        assert_eq!(k, held);
        let one = [false, false, true, false, false, false, false, false];
        let mut k = held.clone();
        extrapolate_ends(&ts, &mut k, &one, 30);
        assert_eq!(k, held);
    }

    #[test]
    fn extrapolation_keeps_the_end_frames_hand_shape() {
        // The thumb tip (4) and index tip (8) close in the measured frames while the hand moves
        // along x: extrapolated per joint they would keep closing (or spread apart backwards).
        let (ts, m, mut j) = hand_moving_along_x();
        for i in 2..=5 {
            j[i][4][1] = 0.2 + 0.02 * (6 - i) as f32;
        }
        extrapolate_ends(&ts, &mut j, &m, 30);
        let aperture = |f: &[[f32; 3]; 21]| ((f[4][0] - f[8][0]).powi(2) + (f[4][1] - f[8][1]).powi(2)).sqrt();
        assert!((aperture(&j[0]) - aperture(&j[2])).abs() < 1e-5, "{} vs {}", aperture(&j[0]), aperture(&j[2]));
        assert!((aperture(&j[7]) - aperture(&j[5])).abs() < 1e-5, "{} vs {}", aperture(&j[7]), aperture(&j[5]));
        // Still carried on along x at the centroid's velocity (1 cm per 10 ns).
        assert!((j[0][8][0] - 0.0).abs() < 1e-4 && (j[7][8][0] - 0.07).abs() < 1e-4, "{:?} {:?}", j[0][8], j[7][8]);
    }

    #[test]
    fn device_joints_are_moved_to_sit_behind_the_depth_surface() {
        let k = CameraIntrinsics::pinhole(640, 480, 600.0, 600.0, 320.0, 240.0);
        // The true hand: joints 1 cm behind a surface at 0.5 m, 23.5 px apart along u (joint j
        // at u ≈ 320 + 22.6 (j − 10) as reported); the device reports them 2 cm too far.
        let truth: [[f64; 3]; 21] = std::array::from_fn(|j| [(j as f64 - 10.0) * 0.02, (j % 5) as f64 * 0.005, 0.51]);
        let reported = truth.map(|q| [q[0], q[1], 0.53]);
        // Background (2 m) behind joints 0..=11, the surface behind the other nine.
        let depth: Vec<f32> = (0..640 * 480).map(|i| if i % 640 < 355 { 2.0 } else { 0.5 }).collect();
        let lp = LiftParams { window: 1, ..LiftParams::default() };
        let dz = device_depth_error(&reported, &depth, &k, &lp, 0.01, 0.04, 6).expect("enough joints on the surface");
        assert!((dz + 0.02).abs() < 1e-3, "dz {dz}");
        // Without the disagreement bound the background's majority would win.
        let unbounded = device_depth_error(&reported, &depth, &k, &lp, 0.01, 10.0, 6).unwrap();
        assert!(unbounded > 1.0, "{unbounded}");
        let fixed = shift_in_depth(&reported, dz);
        for (f, t) in fixed.iter().zip(&truth) {
            let e = ((f[0] - t[0]).powi(2) + (f[1] - t[1]).powi(2) + (f[2] - t[2]).powi(2)).sqrt();
            assert!(e < 2e-3, "{f:?} vs {t:?}");
        }
        // A hand with its joints off every surface (all background): left to the caller.
        let far = vec![2.0f32; 640 * 480];
        assert!(device_depth_error(&reported, &far, &k, &lp, 0.01, 0.04, 6).is_none());
        // Smoothing: an outlier frame is outvoted by its neighbours; frames without any are left.
        let s = smooth_depth_errors(&[Some(-0.02), Some(-0.02), Some(0.03), Some(-0.02), Some(-0.02), None, None], 1);
        assert_eq!(&s[..6], &[Some(-0.02); 6]);
        assert_eq!(s[6], None);
    }
}
