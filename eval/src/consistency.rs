//! Keypoint consistency against the ground truth: for each task, the K common keypoints the
//! executor would find in the first frames of that task's demonstrations
//! ([`rpx_executor::keypoints::common_keypoints_near`], focused on the first demo's hand, as
//! `rpx-exec` does), each demo's points carried from its first camera frame into the task
//! object's frame with the true camera and object poses, and their spread across demos
//! ([`crate::metrics::keypoint_spread`]). A keypoint that lands on the same physical point of
//! the object in every demo has spread 0; one that lands on the background, which moves
//! relative to the object between demos, has a large one.
//!
//! ```no_run
//! # let (index, truth, labels): (rpx_core::index::Index, rpx_eval::truth::Truth, Vec<rpx_eval::evaluate::ClipLabel>) = todo!();
//! for t in rpx_eval::consistency::keypoint_consistency(&index, &truth, &labels) {
//!     println!("{}: {:?}", t.task, t.spread.as_ref().and_then(|s| s.cm).map(|s| s.median));
//! }
//! ```
use nalgebra::Point3;
use rpx_core::index::Index;
use rpx_core::hand::{HandPose, Handedness};
use rpx_executor::keypoints::{common_keypoints_near, KeypointParams, PatchSet};
use serde::{Deserialize, Serialize};

use crate::evaluate::ClipLabel;
use crate::metrics::{keypoint_spread, KeypointSpread};
use crate::truth::Truth;

/// One task's keypoint consistency.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskSpread {
    pub task: String,
    /// The task's clips used (ground-truth label), reference first.
    pub clips: Vec<String>,
    pub k: usize,
    pub spread: Option<KeypointSpread>,
    /// Why there is no spread (fewer than two clips, no descriptors, no object pose…).
    pub error: Option<String>,
}

/// Keypoint consistency per task over the clips `labels` assign to it.
pub fn keypoint_consistency(index: &Index, truth: &Truth, labels: &[ClipLabel]) -> Vec<TaskSpread> {
    let params = KeypointParams::default();
    let mut tasks: Vec<String> = labels.iter().filter_map(|l| l.task.clone()).collect();
    tasks.sort();
    tasks.dedup();
    tasks
        .into_iter()
        .map(|task| {
            let rows: Vec<usize> = (0..labels.len()).filter(|&i| labels[i].task.as_deref() == Some(task.as_str())).collect();
            let clips: Vec<String> = rows.iter().map(|&i| labels[i].clip.clone()).collect();
            match spread_of(index, truth, &rows, &params) {
                Ok(s) => TaskSpread { task, clips, k: params.k, spread: Some(s), error: None },
                Err(e) => TaskSpread { task, clips, k: params.k, spread: None, error: Some(e) },
            }
        })
        .collect()
}

fn spread_of(index: &Index, truth: &Truth, rows: &[usize], params: &KeypointParams) -> Result<KeypointSpread, String> {
    if rows.len() < 2 {
        return Err(format!("{} clip(s) of the task; a spread needs two", rows.len()));
    }
    let mut sets = Vec::new();
    let mut to_object = Vec::new();
    let mut focus = None;
    for &r in rows {
        let clip = &index.clips()[r];
        let label = format!("{}#{}", clip.recording, clip.index);
        let doc = index.descriptors(clip).map_err(|e| format!("{label}: {e}"))?.ok_or_else(|| format!("{label}: no descriptors"))?;
        let bytes = index.object(&doc.descriptors).map_err(|e| format!("{label}: {e}"))?;
        let mut set = PatchSet::from_document(&doc, &bytes, &label).map_err(|e| e.to_string())?;
        let traj = index.trajectory(clip).map_err(|e| format!("{label}: {e}"))?.ok_or_else(|| format!("{label}: no hand trajectory"))?;
        // As rpx-exec: no keypoint on the person's hand in the first frame.
        if let Some(first) = traj.joints_at(doc.frame) {
            set.mask_hand(&HandPose { handedness: Handedness::Right, joints: *first, confidence: [1.0; 21] });
        }
        sets.push(set);
        let f = truth.frames.get(doc.frame as usize).ok_or_else(|| format!("{label}: described frame {} is not in the ground truth", doc.frame))?;
        let obj = f.object.ok_or_else(|| format!("{label}: no ground-truth object pose at frame {}", doc.frame))?;
        to_object.push(obj.inverse() * f.camera);
        if focus.is_none() {
            // Every joint of every frame, as rpx-exec focuses on the reference demo's hand.
            focus = Some(traj.joints.iter().flat_map(|j| j.iter().map(|p| Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))).collect::<Vec<_>>());
        }
    }
    let common = common_keypoints_near(&sets, focus.as_deref(), params).map_err(|e| e.to_string())?;
    let in_object: Vec<Vec<Option<Point3<f64>>>> = common.per_clip.iter().zip(&to_object).map(|(m, t)| m.points.iter().map(|p| p.map(|p| t * p)).collect()).collect();
    Ok(keypoint_spread(&in_object))
}
