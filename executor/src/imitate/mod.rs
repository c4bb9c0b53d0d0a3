//! In-context imitation: from the Z demonstrations ([Λ, M]: each clip's keypoints and hand
//! trajectory, in its first camera frame) and the live keypoints K_live, the hand-joint
//! trajectory J_live in the live camera frame.
//!
//! - [`geometric`] (the embedded default, no model): a robust rigid fit per demonstration,
//!   carrying its hand trajectory into the live frame, combined over the demonstrations.
//! - [`kat`]: Keypoint Action Tokens — the demonstrations written as text for an LLM behind an
//!   OpenAI-compatible server, which continues the live trajectory; parsed and validated.
//! - [`replay`]: the evaluation's non-conditioned baseline — the best-retrieved demonstration
//!   replayed in the live camera frame without keypoint alignment.
//!
//! ```
//! use rpx_executor::imitate::Method;
//! assert_eq!("geometric".parse::<Method>().unwrap(), Method::Geometric);
//! assert!("kat".parse::<Method>().is_ok());
//! ```

pub mod geometric;
pub mod kat;
pub mod replay;

use nalgebra::Point3;
use rpx_core::geometry::Pose;
use rpx_core::hand::HandPose;
use serde::Serialize;

/// Which imitation method turns the demonstrations into the live trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Geometric,
    Kat,
    /// Baseline: the best demonstration as recorded, no alignment ([`replay`]).
    Replay,
}

impl std::str::FromStr for Method {
    type Err = ImitateError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "geometric" => Ok(Self::Geometric),
            "kat" => Ok(Self::Kat),
            "replay" => Ok(Self::Replay),
            other => Err(ImitateError::UnknownMethod(other.to_string())),
        }
    }
}

/// One retrieved clip as a demonstration.
#[derive(Debug, Clone)]
pub struct Demonstration {
    /// A name for messages (recording and clip number).
    pub label: String,
    /// The K keypoints in the clip's first camera frame (Λ_c); `None` where the depth was invalid.
    pub keypoints: Vec<Option<Point3<f64>>>,
    /// The hand trajectory M_c, same frame.
    pub hands: Vec<HandPose>,
    /// Time of each hand pose from the clip's start, seconds.
    pub times_s: Vec<f64>,
}

/// The live keypoints: a point (live camera frame) and a weight per keypoint; `None` or weight
/// 0 for rejected matches.
#[derive(Debug, Clone, PartialEq)]
pub struct LivePoints {
    pub points: Vec<Option<Point3<f64>>>,
    pub weights: Vec<f64>,
}

/// How one demonstration was used.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoFit {
    pub label: String,
    /// Demonstration camera → live camera.
    #[serde(skip)]
    pub transform: Option<Pose>,
    /// Keypoints with a valid point in both the demonstration and the live frame.
    pub pairs: usize,
    /// Keypoints with relevance ≥ 0.1 (near the demonstrated fingertips), and the inliers of the
    /// fit (of all pairs).
    pub used: usize,
    pub inliers: usize,
    /// RMS residual of the fit over its inliers, metres.
    pub rms_m: f64,
    /// Total weight (relevance × live match quality) of the fit's inliers: how much evidence
    /// agrees with it. A one-point consensus has no residual, and no more than one match's support.
    pub support: f64,
    /// Whether the rotation came from all keypoints because the task keypoints were too close
    /// together to fix it.
    pub rotation_from_scene: bool,
    /// RMS distance of its carried trajectory from the demonstrations' median, metres; with
    /// [`geometric::Combination::Medoid`], its trajectory centroid's distance to the chosen one's.
    pub disagreement_m: f64,
    /// Weight in the combination (0 when rejected).
    pub weight: f64,
    pub rejected: Option<String>,
}

impl DemoFit {
    /// A demonstration not fitted (yet): no transform, infinite residual, no weight.
    pub fn unfitted(label: &str, rotation_from_scene: bool) -> Self {
        Self { label: label.to_string(), transform: None, pairs: 0, used: 0, inliers: 0, rms_m: f64::INFINITY, support: 0.0, rotation_from_scene, disagreement_m: 0.0, weight: 0.0, rejected: None }
    }
}

/// The imitated trajectory.
#[derive(Debug, Clone)]
pub struct Imitation {
    /// J_live: hand poses in the live camera frame.
    pub hands: Vec<HandPose>,
    pub times_s: Vec<f64>,
    pub fits: Vec<DemoFit>,
}

/// Why no trajectory could be imitated.
#[derive(Debug, thiserror::Error)]
pub enum ImitateError {
    #[error("unknown imitation method {0:?} (expected geometric, kat or replay)")]
    UnknownMethod(String),
    #[error("no demonstrations to imitate")]
    NoDemonstrations,
    #[error("demonstration {label}: {msg}")]
    BadDemonstration { label: String, msg: String },
    #[error("only {valid} of {total} live keypoints are usable (a rigid fit needs 3); is the task's object in view of the camera?")]
    TooFewLive { valid: usize, total: usize },
    #[error("every demonstration was rejected: {}", .0.join("; "))]
    AllRejected(Vec<String>),
    #[error("kat: {0}")]
    Kat(#[from] kat::KatError),
}
