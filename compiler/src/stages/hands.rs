//! `hands`: hands and their 21 joints in every frame, with MediaPipe's palm detector and hand
//! landmark model run in Rust through tract (`rpx_models::hands`).
//!
//! As in R+X, this is what decides which frames belong to clips: the primary output is a
//! `frame_signals` table whose `hands` column (hands seen in the frame) and `hand_confidence`
//! column (best hand-presence score) the `clips` stage splits on. The per-frame landmarks are
//! an extra output object of kind `hand_landmarks` (JSON, see [`HandLandmarksDoc`]) that the
//! `hand3d` stage lifts to metric 3D.
//!
//! The tracker re-detects palms only when a track is lost (or every `redetect_interval` frames
//! while fewer than `max_hands` hands are tracked), so most frames run just the landmark model.
//! While no hand is tracked it looks for palms on every `search_interval`-th frame, and a hand
//! it then finds is followed back through the frames it skipped (the landmark model alone, from
//! the later frame's landmarks), so a hand's first frames are kept (at `search_interval = 1` and
//! one segment the stage takes 2.9× as long on a 640×480 recording:
//! `cargo bench -p rpx-compiler --bench compile`).
//!
//! The recording is tracked in segments of `segment_frames` frames, in parallel on the build's
//! threads (`-j`), each streamed from its own seek and started afresh with a palm search, as after
//! a cut: the boundaries depend on the frame count alone, so the output is the same for any
//! number of threads.
//!
//! With `source = "device"` the hands come from the recording's `/device/hands` stream instead
//! (a headset's own hand tracking): the nearest sample within `device_tolerance_ms` of each frame,
//! its metric camera-frame joints kept as [`FrameHand::camera_joints_m`] and projected to pixels
//! with the frame's intrinsics for the 2D landmarks. Frames without a sample have no hand.
//!
//! The primary output ([`HandSignals`]) is a `frame_signals` table that also names the landmarks
//! object, so per-clip stages that take `hands` as input (`stabilise`, `hand3d`) can read it.
use std::collections::{BTreeMap, VecDeque};
use std::path::Path;

use rpx_core::camera::CameraIntrinsics;
use rayon::prelude::*;
use rpx_core::recording::{ColorImage, DeviceSample, HandJoints, HandsSample};
use rpx_models::hands::{HandLandmarker, HandObservation, HandTracker, HandTrackerConfig, PalmDecodeOptions, PalmDetector, RgbImageView, RoiSource, TensorLayout};
use rpx_models::onnx::OnnxModel;
use serde::{Deserialize, Serialize};

use super::frame_stats::FrameSignals;
use super::ingest::FrameIndex;
use crate::stage::{ParamKind, ParamSpec, Stage, StageContext, StageError};
use crate::store::ObjectId;

pub struct Hands;

/// One hand in one frame.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FrameHand {
    /// "left" or "right" as MediaPipe labels it (it assumes a mirrored, selfie view).
    pub handedness: String,
    /// Hand presence score of the landmark model, 0..1.
    pub confidence: f32,
    /// 21 joints in MediaPipe order: x, y in source pixels, z relative (MediaPipe's scale).
    pub image_landmarks: Vec<[f32; 3]>,
    /// 21 joints in metres around the hand's centre (MediaPipe world landmarks).
    pub world_landmarks: Vec<[f32; 3]>,
    /// Metric joints in the colour camera frame, when the source measured them (device hand
    /// tracking); `None` for the image model, whose joints `hand3d` lifts with depth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_joints_m: Option<Vec<[f32; 3]>>,
}

/// The `hand_landmarks` object: the hands of every frame.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HandLandmarksDoc {
    pub timestamps_ns: Vec<u64>,
    /// Per frame, the hands seen (empty when none, or when the frame was skipped by `stride`).
    pub frames: Vec<Vec<FrameHand>>,
    /// Frames on which the palm detector ran (the rest were tracked).
    pub detections_run: u64,
    /// Width and height of the images the landmarks are in (pixels), so later stages can tell
    /// whether a landmark is in view; `None` in documents written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_size: Option<[u32; 2]>,
}

/// The `hands` stage's primary output: the `frame_signals` columns (what `clips` reads) and the
/// id of its [`HandLandmarksDoc`].
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HandSignals {
    #[serde(flatten)]
    pub signals: FrameSignals,
    pub landmarks: ObjectId,
}

/// The landmarks document behind input `i` of `ctx`, which must be a `hands` stage's output.
pub fn landmarks_input(ctx: &StageContext<'_>, i: usize) -> Result<HandLandmarksDoc, StageError> {
    let sig: HandSignals = ctx.json_input(i).map_err(|e| StageError::failed(format!("{e} (input #{i} must be the `hands` stage: it names the hand landmarks)")))?;
    let bytes = ctx.store.get(&sig.landmarks)?;
    serde_json::from_slice(&bytes).map_err(|e| StageError::failed(format!("hand landmarks {}: {e}", sig.landmarks)))
}

static PARAMS: &[ParamSpec] = &[
    ParamSpec { name: "min_score", kind: ParamKind::Float, default: "0.5", doc: "palm detection score threshold" },
    ParamSpec { name: "min_presence", kind: ParamKind::Float, default: "0.5", doc: "hand presence needed to report and keep tracking a hand" },
    ParamSpec { name: "max_hands", kind: ParamKind::Int, default: "2", doc: "hands per frame" },
    ParamSpec { name: "redetect_interval", kind: ParamKind::Int, default: "30", doc: "look for more hands every n frames while fewer than max_hands are tracked" },
    ParamSpec { name: "search_interval", kind: ParamKind::Int, default: "1", doc: "while no hand is tracked, look for palms every n frames (a hand found is followed back through the skipped ones); 1 = every frame, as MediaPipe" },
    ParamSpec { name: "segment_frames", kind: ParamKind::Int, default: "0", doc: "track the recording in segments of this many frames, in parallel (each starts with a palm search); 0 = one segment" },
    ParamSpec { name: "stride", kind: ParamKind::Int, default: "1", doc: "run on every n-th frame; skipped frames repeat the last signal" },
    ParamSpec { name: "source", kind: ParamKind::Str, default: "\"model\"", doc: "model (MediaPipe on the colour images) | device (the recording's /device/hands)" },
    ParamSpec { name: "device_tolerance_ms", kind: ParamKind::Float, default: "50.0", doc: "source = device: max distance from a frame to a hand sample" },
];

const PALM_INPUT: usize = 192;
const LANDMARK_INPUT: usize = 224;

fn tracker(models: &BTreeMap<String, std::path::PathBuf>, config: HandTrackerConfig) -> Result<HandTracker, StageError> {
    let path = |role: &str| -> Result<&Path, StageError> {
        models.get(role).map(|p| p.as_path()).ok_or_else(|| StageError::failed(format!("the pipeline gives no `{role}` model file for stage `hands` (stages.hands.models.{role})")))
    };
    let fail = |e: rpx_models::hands::HandsError| StageError::failed(e.to_string());
    // The converted MediaPipe models: palm detector NHWC 192², landmarks NCHW 224² (make setup).
    let palm = OnnxModel::load(path("palm_detector")?, &[&TensorLayout::Nhwc.shape(PALM_INPUT, PALM_INPUT)]).map_err(|e| StageError::failed(e.to_string()))?;
    let detector = PalmDetector::new(palm, TensorLayout::Nhwc, PALM_INPUT, PalmDecodeOptions::default()).map_err(fail)?;
    let lm = OnnxModel::load(path("hand_landmarks")?, &[&TensorLayout::Nchw.shape(LANDMARK_INPUT, LANDMARK_INPUT)]).map_err(|e| StageError::failed(e.to_string()))?;
    let landmarker = HandLandmarker::new(lm, TensorLayout::Nchw, LANDMARK_INPUT).map_err(fail)?;
    Ok(HandTracker::new(detector, landmarker, config))
}

impl Stage for Hands {
    fn name(&self) -> &'static str {
        "hands"
    }
    fn version(&self) -> u32 {
        // 2: the primary output names the landmarks object; device source.
        // 3: the landmarks document records the image size (for the clips' hand-entry extension).
        // 4: search_interval (hands followed back through skipped searches) and segment_frames.
        4
    }
    fn doc(&self) -> &'static str {
        "detect hands and their 21 joints in every frame (MediaPipe palm detector + landmarks, tract)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["frame_index"]
    }
    fn output(&self) -> &'static str {
        "frame_signals"
    }
    fn models(&self) -> &'static [&'static str] {
        &["palm_detector", "hand_landmarks"]
    }
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError> {
        let idx: FrameIndex = ctx.json_input(0)?;
        match ctx.str("source")? {
            "model" => {}
            "device" => return device_hands(ctx, &idx),
            other => return Err(StageError::failed(format!("stages.hands: source = {other:?}: expected \"model\" or \"device\""))),
        }
        let stride = ctx.i64("stride")?;
        let max_hands = ctx.i64("max_hands")?;
        let redetect = ctx.i64("redetect_interval")?;
        let search = ctx.i64("search_interval")?;
        let segment = ctx.i64("segment_frames")?;
        if stride < 1 || max_hands < 1 || redetect < 0 || search < 1 || segment < 0 {
            return Err(StageError::failed(format!(
                "stages.hands: stride ({stride}), max_hands ({max_hands}) and search_interval ({search}) must be >= 1, redetect_interval ({redetect}) and segment_frames ({segment}) >= 0"
            )));
        }
        let config = HandTrackerConfig {
            max_hands: max_hands as usize,
            min_detection_score: ctx.f64("min_score")? as f32,
            min_presence: ctx.f64("min_presence")? as f32,
            redetect_interval: redetect as u32,
            search_interval: search as u32,
            ..HandTrackerConfig::default()
        };
        let first = tracker(&ctx.models, config)?;
        let n = idx.frames;
        if n == 0 {
            return write_outputs(ctx, HandLandmarksDoc { timestamps_ns: vec![], frames: vec![], detections_run: 0, image_size: None }, vec![], vec![]);
        }
        let per = if segment == 0 { n } else { segment as u64 };
        let spans: Vec<(u64, u64)> = (0..n.div_ceil(per)).map(|k| (k * per, ((k + 1) * per).min(n) - 1)).collect();
        let (path, name) = (ctx.recording_path().to_path_buf(), ctx.recording.name.clone());
        // On the build's pool: the other threads pick up segments while this one tracks.
        let segments: Vec<Result<Segment, StageError>> =
            spans.par_iter().map(|&(a, b)| track_segment(first.fork(), &idx, &path, &name, a, b, stride as u64)).collect();
        let (mut frames, mut detections_run, mut image_size) = (Vec::with_capacity(n as usize), 0, None);
        for s in segments {
            let s = s?;
            frames.extend(s.frames);
            detections_run += s.detections;
            image_size = image_size.or(s.image_size);
        }
        // Frames skipped by `stride` repeat the last signal.
        let (mut count, mut best) = (Vec::with_capacity(frames.len()), Vec::with_capacity(frames.len()));
        for (i, f) in frames.iter().enumerate() {
            if i as i64 % stride != 0 {
                count.push(count.last().copied().unwrap_or(0.0));
                best.push(best.last().copied().unwrap_or(0.0));
            } else {
                count.push(f.len() as f64);
                best.push(f.iter().map(|h: &HandObservation| h.confidence as f64).fold(0.0, f64::max));
            }
        }
        let frames = frames.into_iter().map(|f| f.iter().map(frame_hand).collect()).collect();
        write_outputs(ctx, HandLandmarksDoc { timestamps_ns: idx.timestamps_ns.clone(), frames, detections_run, image_size }, count, best)
    }
}

/// The hands of frames `first..=last`.
struct Segment {
    frames: Vec<Vec<HandObservation>>,
    detections: u64,
    image_size: Option<[u32; 2]>,
}

/// Tracks frames `first..=last` of the recording with `tracker` (fresh: it starts with a palm
/// search), following each hand the detector finds back through the frames whose search was
/// skipped.
fn track_segment(mut tracker: HandTracker, idx: &FrameIndex, path: &Path, name: &str, first: u64, last: u64, stride: u64) -> Result<Segment, StageError> {
    let search_interval = tracker.config().search_interval.max(1) as usize;
    let mut frames: Vec<Vec<HandObservation>> = Vec::with_capacity((last - first + 1) as usize);
    let mut image_size = None;
    // Frames since the last search with no hand and no search: (position in `frames`, image).
    let mut skipped: VecDeque<(usize, ColorImage)> = VecDeque::new();
    for f in idx.span_frames(path, name, first, last)? {
        let f = f?;
        let i = f.index;
        image_size = image_size.or(Some([f.color.width, f.color.height]));
        let at = frames.len();
        if i % stride != 0 {
            frames.push(vec![]);
            continue;
        }
        let view = RgbImageView::new(f.color.width, f.color.height, &f.color.data).map_err(|e| StageError::failed(format!("{name}: frame {i}: {e}")))?;
        let seen = tracker.track(view).map_err(|e| StageError::failed(format!("{name}: frame {i}: {e}")))?;
        if seen.is_empty() && !tracker.searched_last_frame() {
            frames.push(vec![]);
            skipped.push_back((at, f.color));
            // Only the frames since the last search can hold a hand it missed.
            while skipped.len() >= search_interval {
                skipped.pop_front();
            }
            continue;
        }
        if tracker.searched_last_frame() && !skipped.is_empty() {
            let views = skipped.iter().rev().map(|(_, c)| RgbImageView::new(c.width, c.height, &c.data)).collect::<Result<Vec<_>, _>>().map_err(|e| StageError::failed(format!("{name}: frame {i}: {e}")))?;
            for hand in seen.iter().filter(|h| h.source == RoiSource::Detection) {
                let back = tracker.track_back(hand, views.iter().copied()).map_err(|e| StageError::failed(format!("{name}: frame {i}: {e}")))?;
                for (k, h) in back.into_iter().enumerate() {
                    let (j, _) = skipped[skipped.len() - 1 - k];
                    // Two detections followed back onto one hand: keep the first.
                    if frames[j].iter().all(|o| o.roi.iou_unrotated(&h.roi) <= tracker.config().duplicate_iou) && frames[j].len() < tracker.config().max_hands {
                        frames[j].push(h);
                    }
                }
            }
        }
        skipped.clear();
        frames.push(seen);
    }
    if frames.len() as u64 != last - first + 1 {
        return Err(StageError::failed(format!("{name}: frames {first}..={last}: the recording ended after {} of them (the frame index has {})", frames.len(), idx.frames)));
    }
    Ok(Segment { frames, detections: tracker.stats().detections, image_size })
}

fn frame_hand(h: &HandObservation) -> FrameHand {
    FrameHand {
        handedness: format!("{:?}", h.handedness).to_lowercase(),
        confidence: h.confidence,
        image_landmarks: h.image_landmarks.to_vec(),
        world_landmarks: h.world_landmarks.to_vec(),
        camera_joints_m: None,
    }
}

/// The landmarks object (an extra output) and the signals naming it (the primary output).
fn write_outputs(ctx: &mut StageContext<'_>, doc: HandLandmarksDoc, count: Vec<f64>, best: Vec<f64>) -> Result<ObjectId, StageError> {
    let timestamps_ns = doc.timestamps_ns.clone();
    let landmarks = ctx.put_json(&doc)?;
    ctx.add_output(landmarks);
    let mut columns = BTreeMap::new();
    columns.insert("hands".into(), count);
    columns.insert("hand_confidence".into(), best);
    ctx.put_json(&HandSignals { signals: FrameSignals { timestamps_ns, columns }, landmarks })
}

/// `source = "device"`: the recording's own hand tracking, nearest sample per frame.
fn device_hands(ctx: &mut StageContext<'_>, idx: &FrameIndex) -> Result<ObjectId, StageError> {
    let fail = |e: rpx_core::recording::RecordingError| StageError::failed(e.to_string());
    let tol = (ctx.f64("device_tolerance_ms")?.max(0.0) * 1e6) as u64;
    let rec = idx.open_recording(ctx.recording_path())?;
    let mut samples: Vec<HandsSample> = Vec::new();
    for s in rec.device_streams().map_err(fail)? {
        if let DeviceSample::Hands(h) = s.map_err(fail)? {
            samples.push(h);
        }
    }
    if samples.is_empty() {
        return Err(StageError::failed(format!("{}: stages.hands: source = \"device\" but the recording has no /device/hands stream (use source = \"model\")", ctx.recording.name)));
    }
    samples.sort_by_key(|s| s.timestamp_ns);
    let k = idx.intrinsics.ok_or_else(|| StageError::failed(format!("{}: the frame index has no intrinsics (no frames)", ctx.recording.name)))?;
    let frames: Vec<Vec<FrameHand>> = idx.timestamps_ns.iter().map(|&t| nearest_sample(&samples, t, tol).map(|s| s.hands.iter().filter_map(|h| device_hand(h, &k)).collect()).unwrap_or_default()).collect();
    let count = frames.iter().map(|f| f.len() as f64).collect();
    let best = frames.iter().map(|f| f.iter().map(|h| h.confidence as f64).fold(0.0, f64::max)).collect();
    write_outputs(ctx, HandLandmarksDoc { timestamps_ns: idx.timestamps_ns.clone(), frames, detections_run: 0, image_size: Some([k.width, k.height]) }, count, best)
}

fn nearest_sample(samples: &[HandsSample], t: u64, tol: u64) -> Option<&HandsSample> {
    let i = samples.partition_point(|s| s.timestamp_ns < t);
    [i.checked_sub(1), Some(i)].into_iter().flatten().filter_map(|j| samples.get(j)).filter(|s| s.timestamp_ns.abs_diff(t) <= tol).min_by_key(|s| s.timestamp_ns.abs_diff(t))
}

/// One device hand as a [`FrameHand`]: pixels from the intrinsics, `z` relative to the wrist in
/// pixel units (MediaPipe's convention), world landmarks around the joints' centroid. `None` when
/// a joint is not finite or not in front of the camera.
pub fn device_hand(h: &HandJoints, k: &CameraIntrinsics) -> Option<FrameHand> {
    let wrist_z = h.joints[0][2] as f64;
    let mut image = Vec::with_capacity(21);
    for j in &h.joints {
        let [u, v] = k.project([j[0] as f64, j[1] as f64, j[2] as f64])?;
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        image.push([u as f32, v as f32, ((j[2] as f64 - wrist_z) * k.fx / wrist_z) as f32]);
    }
    let n = h.joints.len() as f32;
    let c = h.joints.iter().fold([0f32; 3], |a, j| [a[0] + j[0] / n, a[1] + j[1] / n, a[2] + j[2] / n]);
    Some(FrameHand {
        handedness: format!("{:?}", h.handedness).to_lowercase(),
        confidence: h.confidence.iter().sum::<f32>() / n,
        image_landmarks: image,
        world_landmarks: h.joints.iter().map(|j| [j[0] - c[0], j[1] - c[1], j[2] - c[2]]).collect(),
        camera_joints_m: Some(h.joints.to_vec()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::recording::Handedness;

    #[test]
    fn device_hand_projects_joints_and_keeps_metric_ones() {
        let k = CameraIntrinsics::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0);
        let mut h = HandJoints::new(Handedness::Left);
        for (i, j) in h.joints.iter_mut().enumerate() {
            *j = [0.01 * i as f32, -0.005 * i as f32, 0.5 + 0.002 * i as f32];
        }
        let f = device_hand(&h, &k).expect("in front of the camera");
        assert_eq!(f.handedness, "left");
        let j5 = h.joints[5];
        let want = [320.0 + 500.0 * j5[0] / j5[2], 240.0 + 500.0 * j5[1] / j5[2]];
        assert!((f.image_landmarks[5][0] - want[0]).abs() < 1e-3 && (f.image_landmarks[5][1] - want[1]).abs() < 1e-3);
        assert_eq!(f.camera_joints_m.as_deref(), Some(&h.joints[..]));
        assert_eq!(f.image_landmarks[0][2], 0.0);
        h.joints[3][2] = -0.1;
        assert!(device_hand(&h, &k).is_none(), "a joint behind the camera");
    }

    #[test]
    fn nearest_device_sample_within_tolerance() {
        let s: Vec<HandsSample> = [100u64, 200].iter().map(|&t| HandsSample { timestamp_ns: t, hands: vec![] }).collect();
        assert_eq!(nearest_sample(&s, 190, 20).map(|s| s.timestamp_ns), Some(200));
        assert!(nearest_sample(&s, 150, 20).is_none());
    }
}
