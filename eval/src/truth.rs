//! The ground truth of one synthetic recording, gathered per frame: the true camera pose
//! (`/groundtruth/camera_pose`, T_world_camera), the true hand joints (`/groundtruth/hands`,
//! current camera frame), the task object's pose (`/groundtruth/objects`, the first object of
//! each message: the demo's task object) and the task segments (`/groundtruth/task`).
//!
//! ```no_run
//! let truth = rpx_eval::truth::Truth::read(std::path::Path::new("long.mcap")).unwrap();
//! println!("{} frames, {} task segments", truth.frames.len(), truth.tasks.len());
//! ```
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};
use rpx_core::recording::ground_truth::{GroundTruth, GroundTruthReader};
use rpx_core::recording::{RecordingError, TaskSegment};

use crate::metrics::iso_xyzw;

/// Why the ground truth could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{path}: {msg}")]
    Missing { path: PathBuf, msg: String },
}

/// The truth at one frame.
#[derive(Debug, Clone)]
pub struct FrameTruth {
    pub timestamp_ns: u64,
    /// T_world_camera.
    pub camera: Isometry3<f64>,
    /// The right hand's 21 joints in this frame's camera frame (in view or not).
    pub hand: Option<[[f32; 3]; 21]>,
    /// T_world_object of the demo's task object, when the recording has object poses.
    pub object: Option<Isometry3<f64>>,
}

/// Everything the evaluation compares against.
#[derive(Debug, Clone)]
pub struct Truth {
    /// One entry per recording frame, in recording order (frame index = position).
    pub frames: Vec<FrameTruth>,
    pub tasks: Vec<TaskSegment>,
    by_time: HashMap<u64, usize>,
}

impl Truth {
    /// Read every ground-truth topic of `path`. Frames are the camera-pose messages (one per
    /// recorded frame); hands join them by timestamp.
    pub fn read(path: &Path) -> Result<Truth, TruthError> {
        let mut cams: Vec<(u64, Isometry3<f64>)> = Vec::new();
        let mut hands: HashMap<u64, [[f32; 3]; 21]> = HashMap::new();
        let mut objects: HashMap<u64, Isometry3<f64>> = HashMap::new();
        let mut tasks = Vec::new();
        for gt in GroundTruthReader::open(path)? {
            match gt? {
                GroundTruth::CameraPose(p) => cams.push((p.timestamp_ns, iso_xyzw(p.pose.orientation, p.pose.position))),
                GroundTruth::Hands(h) => {
                    if let Some(j) = h.hands.first() {
                        hands.insert(h.timestamp_ns, j.joints);
                    }
                }
                GroundTruth::Task(t) => tasks.push(t),
                GroundTruth::Objects(o) => {
                    if let Some(first) = o.objects.first() {
                        objects.insert(o.timestamp_ns, iso_xyzw(first.pose.orientation, first.pose.position));
                    }
                }
            }
        }
        if cams.is_empty() {
            return Err(TruthError::Missing { path: path.to_path_buf(), msg: "no /groundtruth/camera_pose messages (not an rpx-sim record-human recording?)".into() });
        }
        cams.sort_by_key(|c| c.0);
        tasks.sort_by_key(|t| t.start_ns);
        let frames: Vec<FrameTruth> = cams.into_iter().map(|(t, camera)| FrameTruth { timestamp_ns: t, camera, hand: hands.get(&t).copied(), object: objects.get(&t).copied() }).collect();
        Ok(Truth::from_parts(frames, tasks))
    }

    /// A truth from its frames (recording order) and task segments — for tests and for
    /// recordings whose ground truth comes from elsewhere.
    pub fn from_parts(frames: Vec<FrameTruth>, tasks: Vec<TaskSegment>) -> Truth {
        let by_time = frames.iter().enumerate().map(|(i, f)| (f.timestamp_ns, i)).collect();
        Truth { frames, tasks, by_time }
    }

    /// The frame stamped exactly `t_ns`.
    pub fn frame_at(&self, t_ns: u64) -> Option<&FrameTruth> {
        self.by_time.get(&t_ns).map(|&i| &self.frames[i])
    }

    /// Whether `t_ns` lies inside a task segment (ends included).
    pub fn in_task(&self, t_ns: u64) -> bool {
        self.tasks.iter().any(|s| s.start_ns <= t_ns && t_ns <= s.end_ns)
    }

    /// The task segment overlapping `[start_ns, end_ns]` the most, with the overlap in ns.
    pub fn best_task(&self, start_ns: u64, end_ns: u64) -> Option<(&TaskSegment, u64)> {
        self.tasks
            .iter()
            .map(|s| (s, end_ns.min(s.end_ns).saturating_sub(start_ns.max(s.start_ns))))
            .filter(|(_, o)| *o > 0)
            .max_by_key(|(_, o)| *o)
    }
}

/// The pose of camera `cur` in the frame of camera `first` (`p_first = T · p_cur`).
pub fn relative(first: &FrameTruth, cur: &FrameTruth) -> Isometry3<f64> {
    first.camera.inverse() * cur.camera
}

/// Joints of frame `cur` expressed in the camera frame of `first`.
pub fn hand_in_first(first: &FrameTruth, cur: &FrameTruth) -> Option<[Point3<f64>; 21]> {
    let t = relative(first, cur);
    cur.hand.map(|j| j.map(|p| t * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64)))
}
