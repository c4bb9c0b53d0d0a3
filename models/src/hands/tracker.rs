//! Hand tracking over a video: the palm detector finds hands, then each hand's next ROI comes from
//! its own landmarks (MediaPipe's `HandLandmarkLandmarksToRoi`), so most frames run only the
//! landmark model.
//!
//! Where this differs from MediaPipe's `HandLandmarkTrackingCpu`, and why:
//! - MediaPipe runs the palm detector on every frame while fewer than `num_hands` hands are
//!   tracked, so with one hand in view and `max_num_hands = 2` it never skips detection. Here the
//!   detector runs when nothing is tracked, when a track is lost (presence under the threshold, or
//!   the ROI centre left the frame) — on the same frame, so a lost hand costs no frame — and,
//!   while fewer than `max_hands` are tracked, every `redetect_interval` frames to pick up a hand
//!   that enters the view.
//! - While nothing is tracked, the detector may run on every `search_interval`-th frame only
//!   (1, MediaPipe's behaviour, by default): on an empty scene it is most of the cost. A hand
//!   found after skipped searches is then followed back through the skipped frames with the
//!   landmark model alone ([`HandTracker::track_back`]), so its first frames are not lost.
//! - Tracks whose next ROIs overlap (IoU > 0.5, as MediaPipe's association step) have converged
//!   on the same hand; the less confident one is dropped.
//!
//! ```no_run
//! use rpx_models::hands::{HandTracker, HandTrackerConfig, RgbImageView};
//! use rpx_models::registry::Registry;
//! let mut tracker = HandTracker::from_registry(&Registry::from_env()?, HandTrackerConfig::default())?;
//! let pixels = vec![0u8; 640 * 480 * 3];
//! for _frame in 0..3 {
//!     for hand in tracker.track(RgbImageView::new(640, 480, &pixels)?)? {
//!         println!("{:?} hand, wrist at {:?}", hand.handedness, hand.image_landmarks[0]);
//!     }
//! }
//! println!("{:?}", tracker.stats());
//! # Ok::<(), rpx_models::hands::HandsError>(())
//! ```

use rpx_core::hand::{Handedness, NUM_JOINTS};

use super::image::{RgbImageView, RotatedRect};
use super::landmarks::HandLandmarker;
use super::palm::PalmDetector;
use super::roi::{landmarks_to_rect, transform_rect, RectTransform};
use super::HandsError;
use crate::registry::Registry;

/// Where an observation's ROI came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoiSource {
    /// A palm detection on this frame.
    Detection,
    /// The previous frame's landmarks.
    Tracking,
    /// The next frame's landmarks, followed back from a detection ([`HandTracker::track_back`]).
    Backward,
}

/// One hand in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct HandObservation {
    /// MediaPipe order (see `rpx_core::hand::HandJoint`); x, y in frame pixels, z relative to the
    /// wrist on the x scale (negative = towards the camera).
    pub image_landmarks: [[f32; 3]; NUM_JOINTS],
    /// Metres, centred on the hand, axes of the camera (x right, y down, z away).
    pub world_landmarks: [[f32; 3]; NUM_JOINTS],
    /// Hand presence score of the landmark model, in `[0, 1]`.
    pub confidence: f32,
    /// The landmark model's label. Like MediaPipe it assumes a mirrored (selfie) image: for an
    /// unmirrored camera the anatomical hand is usually the other one.
    pub handedness: Handedness,
    pub handedness_score: f32,
    /// The ROI the landmarks were computed in (frame pixels).
    pub roi: RotatedRect,
    pub source: RoiSource,
}

/// Tracker parameters; the defaults are MediaPipe Hands' (`max_num_hands = 2`,
/// `min_detection_confidence = min_tracking_confidence = 0.5`).
#[derive(Debug, Clone, PartialEq)]
pub struct HandTrackerConfig {
    pub max_hands: usize,
    /// Minimum palm score for a detection.
    pub min_detection_score: f32,
    /// Minimum hand presence to report a hand and keep tracking it.
    pub min_presence: f32,
    /// While fewer than `max_hands` are tracked, look for more every this many frames
    /// (0 = never while at least one hand is tracked).
    pub redetect_interval: u32,
    /// While no hand is tracked, run the palm detector on every this many frames (1 = every
    /// frame, as MediaPipe; 0 counts as 1).
    pub search_interval: u32,
    /// Tracks whose ROIs overlap more than this are the same hand.
    pub duplicate_iou: f32,
}

impl Default for HandTrackerConfig {
    fn default() -> Self {
        HandTrackerConfig {
            max_hands: 2,
            min_detection_score: 0.5,
            min_presence: 0.5,
            redetect_interval: 30,
            search_interval: 1,
            duplicate_iou: 0.5,
        }
    }
}

/// Work done so far (to check that tracking saves detections, and for benchmarks).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    pub frames: u64,
    /// Frames on which the palm detector ran.
    pub detections: u64,
    pub landmark_runs: u64,
    /// Frames without a tracked hand on which the detector did not run (`search_interval`).
    pub searches_skipped: u64,
}

/// Palm detector + landmark model + the ROIs carried from frame to frame.
#[derive(Debug)]
pub struct HandTracker {
    detector: PalmDetector,
    landmarker: HandLandmarker,
    config: HandTrackerConfig,
    /// Next-frame ROIs of the hands tracked now.
    tracks: Vec<RotatedRect>,
    frames_since_detection: u32,
    /// Frames since the last search while nothing was tracked (`u32::MAX` at the start and
    /// after a reset: the first frame searches).
    idle_frames: u32,
    /// Whether the detector ran on the last frame.
    searched: bool,
    stats: TrackerStats,
}

impl HandTracker {
    pub fn new(mut detector: PalmDetector, landmarker: HandLandmarker, config: HandTrackerConfig) -> Self {
        detector.set_min_score(config.min_detection_score);
        HandTracker { detector, landmarker, config, tracks: Vec::new(), frames_since_detection: 0, idle_frames: u32::MAX, searched: false, stats: TrackerStats::default() }
    }

    /// Loads the registry's palm detector and (first) hand landmark model.
    pub fn from_registry(registry: &Registry, config: HandTrackerConfig) -> Result<Self, HandsError> {
        Ok(Self::new(PalmDetector::from_registry(registry)?, HandLandmarker::from_registry(registry)?, config))
    }

    /// A fresh tracker (nothing tracked, stats at zero) with this one's models and config: the
    /// models are shared, not loaded again.
    pub fn fork(&self) -> HandTracker {
        HandTracker::new(self.detector.clone(), self.landmarker.clone(), self.config.clone())
    }

    pub fn config(&self) -> &HandTrackerConfig {
        &self.config
    }

    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Forgets the tracked hands (e.g. at a cut in the video); the next frame detects afresh.
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.idle_frames = u32::MAX;
    }

    /// Whether the palm detector ran on the last frame given to [`Self::track`] (with
    /// `search_interval` > 1 it skips some frames while nothing is tracked).
    pub fn searched_last_frame(&self) -> bool {
        self.searched
    }

    /// Hands in `frame`, the next frame of the video, each with its 21 landmarks.
    pub fn track(&mut self, frame: RgbImageView<'_>) -> Result<Vec<HandObservation>, HandsError> {
        self.stats.frames += 1;
        let (w, h) = (frame.width(), frame.height());
        let previous = std::mem::take(&mut self.tracks);
        let mut lost = previous.len();
        let mut hands = Vec::new();
        for roi in previous.into_iter().filter(|r| r.center_inside(w, h)) {
            if let Some(hand) = self.observe(frame, roi, RoiSource::Tracking)? {
                hands.push(hand);
                lost -= 1;
            }
        }
        self.frames_since_detection = self.frames_since_detection.saturating_add(1);
        let want_more = hands.len() < self.config.max_hands;
        let periodic = self.config.redetect_interval > 0 && self.frames_since_detection >= self.config.redetect_interval;
        // Nothing was tracked into this frame (a lost track searches on its own frame).
        let idle = hands.is_empty() && lost == 0;
        let search_due = !idle || self.idle_frames.saturating_add(1) >= self.config.search_interval.max(1);
        self.searched = false;
        if idle && !search_due {
            self.idle_frames += 1;
            self.stats.searches_skipped += 1;
        } else if want_more && (hands.is_empty() || lost > 0 || periodic) {
            self.stats.detections += 1;
            self.frames_since_detection = 0;
            self.idle_frames = 0;
            self.searched = true;
            for palm in self.detector.detect(frame)? {
                if hands.len() >= self.config.max_hands {
                    break;
                }
                let roi = palm.hand_roi();
                // A palm on a hand we already track adds nothing (the tracked ROI wins, as in
                // MediaPipe's association step).
                if hands.iter().any(|t: &HandObservation| t.roi.iou_unrotated(&roi) > self.config.duplicate_iou) {
                    continue;
                }
                if let Some(hand) = self.observe(frame, roi, RoiSource::Detection)? {
                    hands.push(hand);
                }
            }
        }
        self.tracks = self.dedup_next_rois(&mut hands);
        Ok(hands)
    }

    /// Follows `hand` back in time through `earlier` (the frames before the one it was seen in,
    /// most recent first) with the landmark model alone, each frame's ROI from the later frame's
    /// landmarks, until the model no longer sees a hand. Returns the hand in
    /// `earlier[0]`, `earlier[1]`, … as far as it was followed. Does not change the tracks.
    pub fn track_back<'a>(&mut self, hand: &HandObservation, earlier: impl IntoIterator<Item = RgbImageView<'a>>) -> Result<Vec<HandObservation>, HandsError> {
        let mut found = Vec::new();
        let mut landmarks = hand.image_landmarks;
        for frame in earlier {
            let roi = next_roi(&landmarks);
            if !roi.center_inside(frame.width(), frame.height()) {
                break;
            }
            match self.observe(frame, roi, RoiSource::Backward)? {
                Some(h) => {
                    landmarks = h.image_landmarks;
                    found.push(h);
                }
                None => break,
            }
        }
        Ok(found)
    }

    /// Landmarks in `roi`, if the model says a hand is there.
    fn observe(&mut self, frame: RgbImageView<'_>, roi: RotatedRect, source: RoiSource) -> Result<Option<HandObservation>, HandsError> {
        self.stats.landmark_runs += 1;
        let r = self.landmarker.run(frame, &roi)?;
        // NaN presence counts as absent.
        if r.presence.is_nan() || r.presence < self.config.min_presence {
            return Ok(None);
        }
        Ok(Some(HandObservation {
            image_landmarks: r.image_landmarks,
            world_landmarks: r.world_landmarks,
            confidence: r.presence,
            handedness: r.handedness,
            handedness_score: r.handedness_score,
            roi,
            source,
        }))
    }

    /// Next-frame ROIs of `hands`; of two hands whose next ROIs overlap, the less confident is
    /// removed from `hands` too.
    fn dedup_next_rois(&self, hands: &mut Vec<HandObservation>) -> Vec<RotatedRect> {
        hands.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
        let mut kept = Vec::with_capacity(hands.len());
        let mut rois: Vec<RotatedRect> = Vec::with_capacity(hands.len());
        for hand in hands.drain(..) {
            let next = next_roi(&hand.image_landmarks);
            if rois.iter().all(|r| r.iou_unrotated(&next) <= self.config.duplicate_iou) && rois.len() < self.config.max_hands {
                rois.push(next);
                kept.push(hand);
            }
        }
        *hands = kept;
        rois
    }
}

/// The ROI for the next frame from this frame's landmarks (MediaPipe's `HandLandmarkLandmarksToRoi`).
pub fn next_roi(image_landmarks: &[[f32; 3]; NUM_JOINTS]) -> RotatedRect {
    transform_rect(&landmarks_to_rect(image_landmarks), &RectTransform::LANDMARKS_TO_HAND)
}
