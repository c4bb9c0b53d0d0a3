//! Stage metrics of a built skill index against the ground truth of the recording it was built
//! from: clip segmentation, stabilisation (ATE/RPE), hand joints, caption primitives, retrieval.
//!
//! ```no_run
//! use rpx_eval::{evaluate::evaluate_index, truth::Truth};
//! let truth = Truth::read(std::path::Path::new("recordings/long.mcap")).unwrap();
//! let index = rpx_core::index::Index::open(std::path::Path::new("ix"), None).unwrap();
//! let m = evaluate_index(&index, &truth, None).unwrap();
//! println!("clip F1 {:.3}", m.segmentation.frame.f1);
//! ```
use nalgebra::Isometry3;
use rpx_core::index::manifest::ClipRecord;
use rpx_core::index::skill::CameraTrajectoryDoc;
use rpx_core::index::{Index, IndexError};
use rpx_executor::retrieve::{retrieve, RetrievalParams};
use rpx_models::text_embedding::TextEmbedder;
use rpx_sim::tasks::TaskKind;
use serde::{Deserialize, Serialize};

use crate::metrics::{frame_f1, iso_wxyz, point_error, retrieval_scores, trajectory_errors, BinaryScores, RetrievalScores, Stats, TrajectoryErrors};
use crate::truth::{hand_in_first, relative, Truth};

/// Why the index could not be evaluated at all (a missing per-clip document is reported in the
/// metrics instead, as a stage problem).
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Index(#[from] IndexError),
    #[error("clip {clip}: {msg}")]
    Clip { clip: String, msg: String },
}

/// The motion primitive the embedded describer should give a demo of `task`.
pub fn expected_primitive(task: TaskKind) -> &'static str {
    match task {
        TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone => "grasp",
        TaskKind::WipeMarker => "wipe",
        TaskKind::PushRack | TaskKind::CloseMicrowave => "push",
        TaskKind::TurnOnLight => "press",
        TaskKind::OpenBox => "open",
    }
}

/// The task whose command is `label` (the ground truth's segment label).
pub fn task_of_label(label: &str) -> Option<TaskKind> {
    TaskKind::ALL.iter().copied().find(|k| k.command() == label)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipLabel {
    /// "recording#index".
    pub clip: String,
    pub first_frame: u64,
    pub last_frame: u64,
    /// Best-overlapping task (its name), or None for a clip outside every task segment.
    pub task: Option<String>,
    /// Fraction of the clip inside that task's segment.
    pub overlap: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Segmentation {
    /// Frame level: "inside a clip" against "inside a task segment".
    pub frame: BinaryScores,
    pub frames: usize,
    pub clips: usize,
    pub segments: usize,
    /// Segments covered by exactly one clip with IoU ≥ 0.5.
    pub segments_matched: usize,
    pub clip_labels: Vec<ClipLabel>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipStabilisation {
    pub clip: String,
    pub task: Option<String>,
    pub frames: usize,
    pub errors: TrajectoryErrors,
    /// Per-frame translation error (cm), for the plots.
    pub ate_cm_per_frame: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Stabilisation {
    pub clips: Vec<ClipStabilisation>,
    /// Pooled over every clip frame: translation (cm) and rotation (deg) ATE, one-step RPE.
    pub ate_cm: Option<Stats>,
    pub ate_deg: Option<Stats>,
    pub rpe_cm: Option<Stats>,
    pub rpe_deg: Option<Stats>,
    /// Clips without a camera trajectory document (a stage problem).
    pub missing: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipHands {
    pub clip: String,
    pub task: Option<String>,
    pub handedness: String,
    pub frames: usize,
    pub measured_frames: usize,
    /// Per-joint error over every frame (cm).
    pub error_cm: Stats,
    /// Mean joint error per frame (cm), for the plots.
    pub per_frame_cm: Vec<f64>,
    /// Per-joint error in each frame's own camera (the estimated camera motion undone), which
    /// separates the hand measurement from stabilisation; None without a camera trajectory.
    pub own_frame_error_cm: Option<Stats>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Hands {
    pub clips: Vec<ClipHands>,
    /// Per-joint error pooled over every clip frame (cm).
    pub error_cm: Option<Stats>,
    /// The same, over frames the device measured (not interpolated).
    pub measured_error_cm: Option<Stats>,
    /// Over the frames hand3d carried the hand into: before a clip's first measured frame, in
    /// the gaps between measured frames, after its last (None in reports from before them: a
    /// missing `Option` field deserialises as None).
    pub lead_in_error_cm: Option<Stats>,
    pub gap_error_cm: Option<Stats>,
    pub lead_out_error_cm: Option<Stats>,
    /// Pooled error in each frame's own camera (see [`ClipHands::own_frame_error_cm`]).
    pub own_frame_error_cm: Option<Stats>,
    /// Frames of the clips with a trajectory, and of those the frames before a trajectory starts
    /// (the hand entering the view before its first measurement: no joints, not scored).
    pub clip_frames: Option<usize>,
    pub unjointed_frames: Option<usize>,
    pub missing: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipCaption {
    pub clip: String,
    pub task: Option<String>,
    pub expected: Option<String>,
    pub primitive: Option<String>,
    pub caption: Option<String>,
    pub correct: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Captions {
    pub clips: Vec<ClipCaption>,
    /// Over clips that lie in a task segment.
    pub accuracy: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskRetrieval {
    pub task: String,
    pub command: String,
    /// Retrieved clips, best first: (clip, its ground-truth task, cosine).
    pub retrieved: Vec<(String, Option<String>, f32)>,
    pub scores: RetrievalScores,
    /// Why nothing came back, when nothing did.
    pub error: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Retrieval {
    pub z: usize,
    pub threshold: f32,
    pub relative_margin: f32,
    pub tasks: Vec<TaskRetrieval>,
    pub mean_precision: Option<f64>,
    pub mean_recall: Option<f64>,
    /// Why retrieval was not evaluated (no embedder, no embeddings array).
    pub not_run: Option<String>,
}

/// Every stage metric of one index.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageMetrics {
    pub segmentation: Segmentation,
    pub stabilisation: Stabilisation,
    pub hands: Hands,
    pub captions: Captions,
    pub retrieval: Retrieval,
}

fn clip_name(c: &ClipRecord) -> String {
    format!("{}#{}", c.recording, c.index)
}

fn mean(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

/// Evaluate `index` (built from the one recording `truth` describes). `embedder` embeds the
/// task commands for retrieval; `None` skips retrieval (reported as not run).
pub fn evaluate_index(index: &Index, truth: &Truth, embedder: Option<&TextEmbedder>) -> Result<StageMetrics, EvalError> {
    let clips = index.clips();
    let labels: Vec<ClipLabel> = clips
        .iter()
        .map(|c| {
            let best = truth.best_task(c.start_ns, c.end_ns);
            let len = (c.end_ns - c.start_ns).max(1) as f64;
            ClipLabel {
                clip: clip_name(c),
                first_frame: c.first_frame,
                last_frame: c.last_frame,
                task: best.and_then(|(s, _)| task_of_label(&s.label)).map(|k| k.name().to_string()),
                overlap: best.map_or(0.0, |(_, o)| o as f64 / len),
            }
        })
        .collect();
    let segmentation = segmentation(clips, truth, labels);
    let stabilisation = stabilisation(index, truth, &segmentation.clip_labels)?;
    let hands = hands(index, truth, &segmentation.clip_labels)?;
    let captions = captions(clips, &segmentation.clip_labels);
    let retrieval = retrieval_metrics(index, truth, embedder, &segmentation.clip_labels);
    Ok(StageMetrics { segmentation, stabilisation, hands, captions, retrieval })
}

fn segmentation(clips: &[ClipRecord], truth: &Truth, clip_labels: Vec<ClipLabel>) -> Segmentation {
    let times: Vec<u64> = truth.frames.iter().map(|f| f.timestamp_ns).collect();
    let predicted: Vec<bool> = times.iter().map(|&t| clips.iter().any(|c| c.start_ns <= t && t <= c.end_ns)).collect();
    let gt: Vec<bool> = times.iter().map(|&t| truth.in_task(t)).collect();
    let frame_count = |a: u64, b: u64| times.iter().filter(|&&t| a <= t && t <= b).count();
    let segments_matched = truth
        .tasks
        .iter()
        .filter(|s| {
            let over: Vec<f64> = clips
                .iter()
                .filter_map(|c| {
                    let inter = frame_count(c.start_ns.max(s.start_ns), c.end_ns.min(s.end_ns));
                    (inter > 0).then(|| inter as f64 / (frame_count(c.start_ns, c.end_ns) + frame_count(s.start_ns, s.end_ns) - inter) as f64)
                })
                .collect();
            over.len() == 1 && over[0] >= 0.5
        })
        .count();
    Segmentation { frame: frame_f1(&predicted, &gt), frames: times.len(), clips: clips.len(), segments: truth.tasks.len(), segments_matched, clip_labels }
}

fn camera_doc(index: &Index, clip: &ClipRecord) -> Result<Option<CameraTrajectoryDoc>, IndexError> {
    let Some(tree) = index.root().recordings.iter().find(|r| r.name == clip.recording) else { return Ok(None) };
    let Some(inst) = tree.stages.get("stabilise").and_then(|v| v.iter().find(|i| i.clip == Some(clip.index))) else { return Ok(None) };
    let Some(id) = inst.outputs.first() else { return Ok(None) };
    CameraTrajectoryDoc::from_bytes(&index.object(id)?, &format!("stabilise output {id}")).map(Some)
}

fn stabilisation(index: &Index, truth: &Truth, labels: &[ClipLabel]) -> Result<Stabilisation, EvalError> {
    let mut out = Stabilisation { clips: vec![], ate_cm: None, ate_deg: None, rpe_cm: None, rpe_deg: None, missing: vec![] };
    let (mut at, mut ar, mut rt, mut rr) = (vec![], vec![], vec![], vec![]);
    for (clip, label) in index.clips().iter().zip(labels) {
        let Some(doc) = camera_doc(index, clip)? else {
            out.missing.push(label.clip.clone());
            continue;
        };
        let (mut est, mut gt) = (Vec::new(), Vec::new());
        let first = doc.timestamps_ns.first().and_then(|&t| truth.frame_at(t));
        let Some(first) = first else {
            return Err(EvalError::Clip { clip: label.clip.clone(), msg: "the camera trajectory's first timestamp is no recorded frame".into() });
        };
        for ((t, q), p) in doc.timestamps_ns.iter().zip(&doc.rotation_wxyz).zip(&doc.translation_m) {
            let f = truth.frame_at(*t).ok_or_else(|| EvalError::Clip { clip: label.clip.clone(), msg: format!("camera trajectory timestamp {t} ns is no recorded frame") })?;
            est.push(iso_wxyz(*q, *p));
            gt.push(relative(first, f));
        }
        let Some(errors) = trajectory_errors(&est, &gt) else { continue };
        let per_frame: Vec<f64> = crate::metrics::translation_errors(&est, &gt).iter().map(|e| e * 100.0).collect();
        at.extend(per_frame.iter().copied());
        ar.extend(est.iter().zip(&gt).map(|(e, g)| e.rotation.angle_to(&g.rotation).to_degrees()));
        for w in est.windows(2).zip(gt.windows(2)) {
            let err: Isometry3<f64> = (w.0[0].inverse() * w.0[1]).inverse() * (w.1[0].inverse() * w.1[1]);
            rt.push(err.translation.vector.norm() * 100.0);
            rr.push(err.rotation.angle().to_degrees());
        }
        out.clips.push(ClipStabilisation { clip: label.clip.clone(), task: label.task.clone(), frames: est.len(), errors, ate_cm_per_frame: per_frame });
    }
    (out.ate_cm, out.ate_deg, out.rpe_cm, out.rpe_deg) = (Stats::of(&at), Stats::of(&ar), Stats::of(&rt), Stats::of(&rr));
    Ok(out)
}

fn hands(index: &Index, truth: &Truth, labels: &[ClipLabel]) -> Result<Hands, EvalError> {
    let mut out = Hands { clips: vec![], error_cm: None, measured_error_cm: None, lead_in_error_cm: None, gap_error_cm: None, lead_out_error_cm: None, own_frame_error_cm: None, clip_frames: None, unjointed_frames: None, missing: vec![] };
    let (mut clip_frames, mut unjointed) = (0, 0);
    let (mut all, mut measured_all, mut own_all) = (vec![], vec![], vec![]);
    let (mut lead_in, mut gap, mut lead_out) = (vec![], vec![], vec![]);
    for (clip, label) in index.clips().iter().zip(labels) {
        let Some(doc) = index.trajectory(clip)? else {
            out.missing.push(label.clip.clone());
            continue;
        };
        // The clip's first frame: the camera frame that M is expressed in (the trajectory itself
        // may start later, at the hand's first measurement).
        let Some(first) = truth.frame_at(clip.start_ns) else {
            return Err(EvalError::Clip { clip: label.clip.clone(), msg: "the clip's first timestamp is no recorded frame".into() });
        };
        clip_frames += clip.frames() as usize;
        unjointed += (clip.frames() as usize).saturating_sub(doc.frames.len());
        let cam: std::collections::HashMap<u64, Isometry3<f64>> = camera_doc(index, clip)?
            .map(|d| d.timestamps_ns.iter().zip(d.rotation_wxyz.iter().zip(&d.translation_m)).map(|(t, (q, p))| (*t, iso_wxyz(*q, *p))).collect())
            .unwrap_or_default();
        let (mut errs, mut per_frame, mut measured, mut own) = (vec![], vec![], 0, vec![]);
        let first_measured = doc.measured.iter().position(|&m| m);
        let last_measured = doc.measured.iter().rposition(|&m| m);
        for (i, (t, joints)) in doc.timestamps_ns.iter().zip(&doc.joints).enumerate() {
            let f = truth.frame_at(*t).ok_or_else(|| EvalError::Clip { clip: label.clip.clone(), msg: format!("hand trajectory timestamp {t} ns is no recorded frame") })?;
            let Some(gt) = hand_in_first(first, f) else { continue };
            let e: Vec<f64> = joints.iter().zip(&gt).map(|(p, g)| point_error(p, &g.coords) * 100.0).collect();
            if let (Some(t_est), Some(gt_cur)) = (cam.get(t), f.hand) {
                let back = t_est.inverse();
                for (p, g) in joints.iter().zip(&gt_cur) {
                    let q = back * nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                    own.push(point_error(&[q.x as f32, q.y as f32, q.z as f32], &nalgebra::Vector3::new(g[0] as f64, g[1] as f64, g[2] as f64)) * 100.0);
                }
            }
            per_frame.push(e.iter().sum::<f64>() / e.len() as f64);
            if doc.measured.get(i).copied().unwrap_or(false) {
                measured += 1;
                measured_all.extend(e.iter().copied());
            } else if first_measured.is_none_or(|f| i < f) {
                lead_in.extend(e.iter().copied());
            } else if last_measured.is_some_and(|l| i > l) {
                lead_out.extend(e.iter().copied());
            } else {
                gap.extend(e.iter().copied());
            }
            errs.extend(e);
        }
        let Some(error_cm) = Stats::of(&errs) else { continue };
        all.extend(errs);
        let own_frame_error_cm = Stats::of(&own);
        own_all.extend(own);
        out.clips.push(ClipHands { clip: label.clip.clone(), task: label.task.clone(), handedness: doc.handedness.clone(), frames: doc.joints.len(), measured_frames: measured, error_cm, per_frame_cm: per_frame, own_frame_error_cm });
    }
    out.error_cm = Stats::of(&all);
    out.own_frame_error_cm = Stats::of(&own_all);
    out.measured_error_cm = Stats::of(&measured_all);
    (out.lead_in_error_cm, out.gap_error_cm, out.lead_out_error_cm) = (Stats::of(&lead_in), Stats::of(&gap), Stats::of(&lead_out));
    (out.clip_frames, out.unjointed_frames) = (Some(clip_frames), Some(unjointed));
    Ok(out)
}

fn captions(clips: &[ClipRecord], labels: &[ClipLabel]) -> Captions {
    let rows: Vec<ClipCaption> = clips
        .iter()
        .zip(labels)
        .map(|(c, l)| {
            let expected = l.task.as_deref().and_then(|t| TaskKind::parse(t).ok()).map(|k| expected_primitive(k).to_string());
            let got = c.primitive.as_ref().map(|p| p.trim().to_ascii_lowercase());
            ClipCaption { clip: l.clip.clone(), task: l.task.clone(), correct: expected.is_some() && expected == got, expected, primitive: got, caption: c.caption.clone() }
        })
        .collect();
    let judged: Vec<f64> = rows.iter().filter(|r| r.expected.is_some()).map(|r| if r.correct { 1.0 } else { 0.0 }).collect();
    Captions { accuracy: mean(&judged), clips: rows }
}

fn retrieval_metrics(index: &Index, truth: &Truth, embedder: Option<&TextEmbedder>, labels: &[ClipLabel]) -> Retrieval {
    let params = RetrievalParams::default();
    let mut out = Retrieval { z: params.z, threshold: params.threshold, relative_margin: params.relative_margin, tasks: vec![], mean_precision: None, mean_recall: None, not_run: None };
    let Some(embedder) = embedder else {
        out.not_run = Some("no text embedder (RPX_MODELS)".into());
        return out;
    };
    let mut tasks: Vec<TaskKind> = truth.tasks.iter().filter_map(|s| task_of_label(&s.label)).collect();
    tasks.dedup();
    tasks.sort_by_key(|k| k.name());
    tasks.dedup();
    for kind in tasks {
        let relevant = labels.iter().filter(|l| l.task.as_deref() == Some(kind.name())).count();
        let (retrieved, error) = match retrieve(index, embedder, kind.command(), &params) {
            Ok(r) => (r.clips.iter().map(|c| (format!("{}#{}", c.recording, c.index), labels.get(c.row).and_then(|l| l.task.clone()), c.score)).collect::<Vec<_>>(), None),
            Err(e) => (vec![], Some(e.to_string())),
        };
        let hits: Vec<bool> = retrieved.iter().map(|r| r.1.as_deref() == Some(kind.name())).collect();
        out.tasks.push(TaskRetrieval { task: kind.name().into(), command: kind.command().into(), scores: retrieval_scores(&hits, relevant), retrieved, error });
    }
    out.mean_precision = mean(&out.tasks.iter().map(|t| t.scores.precision).collect::<Vec<_>>());
    out.mean_recall = mean(&out.tasks.iter().map(|t| t.scores.recall).collect::<Vec<_>>());
    out
}

/// The task named `name` (`rpx-sim tasks` spelling).
pub fn task_of_name(name: &str) -> Option<TaskKind> {
    TaskKind::parse(name).ok()
}
