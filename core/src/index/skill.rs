//! The per-clip skill documents that the compiler's perception stages write and the executor
//! reads: the camera trajectory (`stabilise`), the hand trajectory M in the first camera frame
//! (`hand3d`), the first frame's DINO descriptors with their 3D points (`descriptors`) and the
//! caption (`captions`). One definition here keeps writer and reader from drifting.
//!
//! Coordinates are the camera's optical frame (x right, y down, z forward), metres.
//!
//! ```
//! use rpx_core::index::skill::CaptionDoc;
//! let c = CaptionDoc { format: 1, text: "grasp and lift a small red object".into(), primitive: Some("grasp".into()), backend: "embedded".into() };
//! let back: CaptionDoc = serde_json::from_slice(&serde_json::to_vec(&c).unwrap()).unwrap();
//! assert_eq!(back, c);
//! ```
use serde::{Deserialize, Serialize};

use super::object::ObjectId;
use crate::camera::CameraIntrinsics;

/// Version of these documents.
pub const SKILL_FORMAT: u32 = 1;

/// `stabilise`: pose of each clip frame's camera in the clip's first camera frame
/// (`p_first = R · p_current + t`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraTrajectoryDoc {
    pub format: u32,
    pub clip: ObjectId,
    /// Recording frame indices, first to last frame of the clip.
    pub frames: Vec<u64>,
    pub timestamps_ns: Vec<u64>,
    /// Unit quaternion (w, x, y, z) per frame; identity for the first.
    pub rotation_wxyz: Vec<[f64; 4]>,
    pub translation_m: Vec<[f64; 3]>,
    /// Points tracked into the frame and the rigid fit's inliers among them.
    pub tracked: Vec<u32>,
    pub inliers: Vec<u32>,
}

/// `hand3d`: the trajectory M of the paper — 21 MediaPipe-order joints of the manipulating hand
/// per clip frame, metric, in the clip's first camera frame. It may start after that frame: the
/// frames before the hand was first measured (entering the view) carry no joints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandTrajectoryDoc {
    pub format: u32,
    pub clip: ObjectId,
    /// "left" or "right": the hand followed through the clip.
    pub handedness: String,
    /// Recording frame indices, consecutive, ending at the clip's last frame.
    pub frames: Vec<u64>,
    pub timestamps_ns: Vec<u64>,
    /// `joints[t][j]`, metres, first camera frame.
    pub joints: Vec<[[f32; 3]; 21]>,
    /// False where the frame had no usable measurement and the joints were filled in (interpolated).
    pub measured: Vec<bool>,
    /// Per-frame residual of the metric shape fit (metres; 0 where not measured).
    pub residual_m: Vec<f32>,
}

/// `descriptors`: the first frame's DINO patch descriptors and, per patch, the 3D point under its
/// centre (first camera frame), so a keypoint chosen among patches has a position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FirstFrameDescriptorsDoc {
    pub format: u32,
    pub clip: ObjectId,
    /// Recording frame index of the described frame.
    pub frame: u64,
    /// The descriptor object: `rpx_models::dino` f16 layout (`PatchView::parse`), row-major over the grid.
    pub descriptors: ObjectId,
    /// Intrinsics of the described image (so the executor can reproject).
    pub intrinsics: CameraIntrinsics,
    /// Per patch: the back-projected centre, or `None` where the depth there is invalid.
    pub points: Vec<Option<[f32; 3]>>,
}

/// `captions`: the text used for retrieval and, when known, the interaction type
/// ("grasp", "press", "push", "wipe", …) the executor maps to a gripper behaviour.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CaptionDoc {
    pub format: u32,
    pub text: String,
    pub primitive: Option<String>,
    /// "embedded" (the describer) or "vlm:<model>".
    pub backend: String,
}

macro_rules! json_doc {
    ($t:ty) => {
        impl $t {
            /// Canonical bytes (deterministic JSON).
            pub fn to_bytes(&self) -> Vec<u8> {
                serde_json::to_vec(self).unwrap_or_default()
            }
            /// Parse, naming `what` (an object id or path) in the error.
            pub fn from_bytes(bytes: &[u8], what: &str) -> Result<Self, super::IndexError> {
                serde_json::from_slice(bytes).map_err(|e| super::IndexError::Format { what: what.to_string(), msg: e.to_string() })
            }
        }
    };
}
json_doc!(CameraTrajectoryDoc);
json_doc!(HandTrajectoryDoc);

impl HandTrajectoryDoc {
    /// The joints at recording frame `frame`, if the trajectory covers it.
    pub fn joints_at(&self, frame: u64) -> Option<&[[f32; 3]; 21]> {
        self.frames.iter().position(|&f| f == frame).and_then(|i| self.joints.get(i))
    }
}
json_doc!(FirstFrameDescriptorsDoc);
json_doc!(CaptionDoc);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trajectory_that_starts_late_has_no_joints_before_its_first_frame() {
        let doc = HandTrajectoryDoc { format: SKILL_FORMAT, clip: blake3::hash(b"clip").into(), handedness: "right".into(), frames: vec![12, 13], timestamps_ns: vec![0, 1], joints: vec![[[0.1; 3]; 21], [[0.2; 3]; 21]], measured: vec![true, true], residual_m: vec![0.0; 2] };
        assert_eq!(doc.joints_at(10), None);
        assert_eq!(doc.joints_at(13).map(|j| j[0][0]), Some(0.2));
    }
}
