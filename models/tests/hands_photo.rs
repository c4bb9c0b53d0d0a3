//! The hands pipeline on real photos from Debian's `opencv-doc`, against the MediaPipe Python
//! reference.
//!
//! `handSrc.jpg` (640×480): an open hand on a table, fingers pointing right, the wrist at the left
//! edge. The reference numbers below were produced once with `mediapipe==0.10.21` from the venv
//! that `make setup` builds:
//!
//! ```text
//! .rpx/venv-perception/bin/python - <<'EOF'
//! import cv2, mediapipe as mp
//! img = cv2.cvtColor(cv2.imread("/usr/share/doc/opencv-doc/opencv4/html/handSrc.jpg"), cv2.COLOR_BGR2RGB)
//! h, w = img.shape[:2]
//! with mp.solutions.hands.Hands(static_image_mode=True, max_num_hands=2, model_complexity=1) as hands:
//!     r = hands.process(img)
//! print(r.multi_handedness[0].classification[0])
//! for p in r.multi_hand_landmarks[0].landmark: print(f"[{p.x*w:.2f}, {p.y*h:.2f}, {p.z*w:.2f}],")
//! for p in r.multi_hand_world_landmarks[0].landmark: print(f"[{p.x:.5f}, {p.y:.5f}, {p.z:.5f}],")
//! EOF
//! ```
//!
//! The palm detection and ROI references come from the same graph run through
//! `mediapipe.python.solution_base.SolutionBase` with outputs `palm_detections` and
//! `hand_rects_from_palm_detections`. MediaPipe finds no hand in `fruits.jpg` (the no-hand test).
//!
//! These tests need `make setup` (models and opencv-doc); without it they fail saying so.

mod support;


use rpx_core::hand::{Finger, HandJoint, Handedness};
use rpx_models::hands::{HandLandmarker, HandTracker, HandTrackerConfig, PalmDetector, RgbImageView, RoiSource};
use rpx_models::registry::Registry;

/// MediaPipe's 21 image landmarks on handSrc.jpg: x, y in pixels, z = normalised z × width.
const REFERENCE_LANDMARKS: [[f32; 3]; 21] = [
    [9.23, 259.47, 0.00],
    [48.00, 162.40, -18.70],
    [128.47, 98.97, -25.73],
    [196.12, 57.72, -32.95],
    [244.12, 21.52, -40.34],
    [268.84, 186.94, 2.32],
    [367.88, 161.48, -10.44],
    [429.36, 148.44, -27.09],
    [477.26, 139.62, -40.78],
    [281.52, 254.56, -7.08],
    [399.73, 256.61, -15.72],
    [473.55, 258.63, -32.61],
    [528.39, 259.72, -45.95],
    [270.30, 316.23, -21.22],
    [380.05, 324.57, -37.48],
    [447.72, 327.42, -56.15],
    [503.19, 327.13, -69.49],
    [239.46, 373.41, -37.33],
    [320.40, 404.83, -53.52],
    [372.55, 422.67, -61.67],
    [419.64, 437.10, -67.05],
];

/// MediaPipe's world landmarks (metres) on handSrc.jpg.
const REFERENCE_WORLD: [[f32; 3]; 21] = [
    [-0.08380, -0.00340, 0.00608],
    [-0.06299, -0.02605, 0.00298],
    [-0.04335, -0.04148, 0.01151],
    [-0.02161, -0.05697, 0.02187],
    [-0.00359, -0.07149, 0.02751],
    [0.00094, -0.02271, 0.00710],
    [0.02399, -0.02585, 0.00434],
    [0.04375, -0.03310, 0.00053],
    [0.05482, -0.03893, -0.01276],
    [0.00335, -0.00361, 0.00539],
    [0.03635, -0.00092, -0.00146],
    [0.05703, -0.00529, -0.01077],
    [0.07487, -0.00875, -0.01268],
    [0.00210, 0.01518, -0.00407],
    [0.02478, 0.01643, -0.00852],
    [0.04756, 0.01687, -0.01469],
    [0.06356, 0.01300, -0.02091],
    [-0.01273, 0.02577, -0.00993],
    [0.00674, 0.03636, -0.01095],
    [0.02651, 0.04207, -0.01346],
    [0.03855, 0.04332, -0.02264],
];

/// MediaPipe's handedness on handSrc.jpg (it assumes a mirrored image).
const REFERENCE_HANDEDNESS: (Handedness, f32) = (Handedness::Right, 0.6510);
/// MediaPipe's palm: score, box `[xmin, ymin, w, h]` px, wrist and middle-MCP keypoints.
const REFERENCE_PALM: (f32, [f32; 4], [f32; 2], [f32; 2]) =
    (0.98928, [15.19, 117.71, 282.00, 281.96], [22.68, 288.79], [282.07, 263.59]);
/// MediaPipe's hand ROI from that palm: centre, side, rotation.
const REFERENCE_ROI: ([f32; 2], f32, f32) = ([296.51, 245.06], 733.21, 1.47396);

/// Regions (pixels, `[xmin, ymin, xmax, ymax]`) each finger of the photo lies in, drawn around the
/// fingers as seen in the photo with a margin; independent of either implementation's output.
const FINGER_REGIONS: [(Finger, [f32; 4]); 5] = [
    (Finger::Thumb, [20.0, 0.0, 280.0, 200.0]),
    (Finger::Index, [240.0, 110.0, 510.0, 215.0]),
    (Finger::Middle, [250.0, 225.0, 560.0, 290.0]),
    (Finger::Ring, [240.0, 290.0, 535.0, 355.0]),
    (Finger::Pinky, [210.0, 350.0, 450.0, 465.0]),
];

fn registry() -> Registry {
    Registry::from_env().unwrap_or_else(|e| panic!("the hands tests need the converted models (run `make setup`): {e}"))
}

use support::opencv_doc_photo as load_photo;

fn view(img: &image::RgbImage) -> RgbImageView<'_> {
    RgbImageView::new(img.width(), img.height(), img.as_raw()).expect("an RGB8 buffer")
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[test]
fn palm_detection_matches_mediapipe() {
    let photo = load_photo("handSrc.jpg");
    let detector = PalmDetector::from_registry(&registry()).expect("palm detector");
    let palms = detector.detect(view(&photo)).expect("detect");
    assert_eq!(palms.len(), 1, "one palm in handSrc.jpg, got {palms:?}");
    let p = &palms[0];
    let (score, bbox, wrist, middle) = REFERENCE_PALM;
    assert!((p.score - score).abs() < 0.01, "score {} vs MediaPipe {score}", p.score);
    for k in 0..4 {
        assert!((p.bbox[k] - bbox[k]).abs() < 3.0, "box {:?} vs MediaPipe {bbox:?}", p.bbox);
    }
    assert!(dist2([p.keypoints[0][0], p.keypoints[0][1], 0.0], [wrist[0], wrist[1], 0.0]) < 3.0, "{:?}", p.keypoints);
    assert!(dist2([p.keypoints[2][0], p.keypoints[2][1], 0.0], [middle[0], middle[1], 0.0]) < 3.0, "{:?}", p.keypoints);
    let roi = p.hand_roi();
    let (center, side, rotation) = REFERENCE_ROI;
    assert!(dist2([roi.center[0], roi.center[1], 0.0], [center[0], center[1], 0.0]) < 4.0, "{roi:?}");
    assert!((roi.size[0] - side).abs() < 6.0 && (roi.rotation - rotation).abs() < 0.02, "{roi:?}");
}

#[test]
fn landmarks_match_mediapipe_within_a_few_pixels() {
    let photo = load_photo("handSrc.jpg");
    let mut tracker = HandTracker::from_registry(&registry(), HandTrackerConfig::default()).expect("models");
    let hands = tracker.track(view(&photo)).expect("track");
    assert_eq!(hands.len(), 1, "one hand in handSrc.jpg");
    let hand = &hands[0];
    assert_eq!(hand.source, RoiSource::Detection);
    assert!(hand.confidence > 0.9, "presence {}", hand.confidence);
    assert_eq!(hand.handedness, REFERENCE_HANDEDNESS.0);
    assert!((hand.handedness_score - REFERENCE_HANDEDNESS.1).abs() < 0.05, "handedness score {}", hand.handedness_score);

    let errors: Vec<f32> =
        hand.image_landmarks.iter().zip(&REFERENCE_LANDMARKS).map(|(a, b)| dist2(*a, *b)).collect();
    let max = errors.iter().copied().fold(0.0, f32::max);
    let mean = errors.iter().sum::<f32>() / errors.len() as f32;
    let z_max = hand.image_landmarks.iter().zip(&REFERENCE_LANDMARKS).map(|(a, b)| (a[2] - b[2]).abs()).fold(0.0, f32::max);
    let world_max = hand
        .world_landmarks
        .iter()
        .zip(&REFERENCE_WORLD)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
        .fold(0.0, f32::max);
    println!(
        "landmarks vs MediaPipe: mean {mean:.2} px, max {max:.2} px (joint {}); z max {z_max:.2} px; world max {:.2} mm",
        errors.iter().position(|e| *e == max).unwrap_or(0),
        world_max * 1e3
    );
    for (j, e) in errors.iter().enumerate() {
        assert!(*e < 4.0, "{} is {e:.2} px from MediaPipe's", HandJoint::ALL[j].name());
    }
    assert!(mean < 2.0, "mean error {mean:.2} px");
    assert!(z_max < 4.0, "z differs by {z_max:.2} px");
    assert!(world_max < 0.003, "world landmarks differ by {:.2} mm", world_max * 1e3);

    // Every finger lies where the photo shows it, and points away from the wrist.
    for (finger, [x0, y0, x1, y1]) in FINGER_REGIONS {
        for joint in finger.chain() {
            let [x, y, _] = hand.image_landmarks[joint.index()];
            assert!(x >= x0 && x <= x1 && y >= y0 && y <= y1, "{} at ({x:.0}, {y:.0}) outside {finger:?}'s region", joint.name());
        }
        let wrist = hand.image_landmarks[HandJoint::Wrist.index()];
        let [base, .., tip] = finger.chain();
        assert!(dist2(hand.image_landmarks[tip.index()], wrist) > dist2(hand.image_landmarks[base.index()], wrist));
    }
    let [wx, wy, _] = hand.image_landmarks[0];
    assert!((0.0..40.0).contains(&wx) && (230.0..290.0).contains(&wy), "wrist at ({wx}, {wy})");
}

#[test]
fn photos_without_hands_yield_no_hands() {
    let registry = registry();
    let mut tracker = HandTracker::from_registry(&registry, HandTrackerConfig::default()).expect("models");
    let fruits = load_photo("fruits.jpg");
    assert!(tracker.track(view(&fruits)).expect("track").is_empty(), "a hand in fruits.jpg");
    let flat = image::RgbImage::from_pixel(640, 480, image::Rgb([180, 140, 120]));
    assert!(tracker.track(view(&flat)).expect("track").is_empty(), "a hand in a flat skin-coloured frame");
    // Nothing to track: every frame looked for palms.
    assert_eq!(tracker.stats().detections, 2);
    // And the landmark model alone says "no hand" on a crop of fruit.
    let landmarker = HandLandmarker::from_registry(&registry).expect("landmark model");
    let roi = rpx_models::hands::RotatedRect::new([256.0, 240.0], [300.0, 300.0], 0.0);
    let r = landmarker.run(view(&fruits), &roi).expect("landmarks");
    assert!(r.presence < 0.5, "presence {} on fruit", r.presence);
}

/// `photo` moved by (dx, dy) pixels, the uncovered border filled with the nearest edge pixel.
fn shifted(photo: &image::RgbImage, dx: i64, dy: i64) -> image::RgbImage {
    let (w, h) = (photo.width() as i64, photo.height() as i64);
    image::RgbImage::from_fn(photo.width(), photo.height(), |x, y| {
        let sx = (x as i64 - dx).clamp(0, w - 1);
        let sy = (y as i64 - dy).clamp(0, h - 1);
        *photo.get_pixel(sx as u32, sy as u32)
    })
}

#[test]
fn tracker_detects_once_then_follows_the_hand() {
    let photo = load_photo("handSrc.jpg");
    let registry = registry();
    let frames: Vec<(i64, i64, image::RgbImage)> =
        (0..8).map(|k| (5 * k, -2 * k)).map(|(dx, dy)| (dx, dy, shifted(&photo, dx, dy))).collect();

    let mut tracker = HandTracker::from_registry(&registry, HandTrackerConfig::default()).expect("models");
    let mut worst_tip = 0f32;
    for (k, (dx, dy, frame)) in frames.iter().enumerate() {
        let hands = tracker.track(view(frame)).expect("track");
        assert_eq!(hands.len(), 1, "frame {k}: {} hands", hands.len());
        let want = if k == 0 { RoiSource::Detection } else { RoiSource::Tracking };
        assert_eq!(hands[0].source, want, "frame {k}");
        // The fingertips move with the photo.
        for finger in Finger::ALL {
            let tip = finger.tip().index();
            let r = REFERENCE_LANDMARKS[tip];
            let e = dist2(hands[0].image_landmarks[tip], [r[0] + *dx as f32, r[1] + *dy as f32, 0.0]);
            worst_tip = worst_tip.max(e);
            assert!(e < 12.0, "frame {k}: {:?} tip {e:.1} px off the shifted reference", finger);
        }
    }
    println!("tracking over {} shifted frames: worst fingertip error {worst_tip:.1} px", frames.len());
    let stats = tracker.stats();
    assert_eq!(stats.frames, 8);
    assert_eq!(stats.detections, 1, "re-detected while tracking: {stats:?}");
    assert_eq!(stats.landmark_runs, 8, "{stats:?}");

    // Looking for a second hand every 3 frames finds the tracked one again; it must not be
    // reported twice.
    let config = HandTrackerConfig { redetect_interval: 3, ..HandTrackerConfig::default() };
    let mut tracker = HandTracker::from_registry(&registry, config).expect("models");
    for (k, (_, _, frame)) in frames.iter().enumerate() {
        assert_eq!(tracker.track(view(frame)).expect("track").len(), 1, "frame {k}");
    }
    assert_eq!(tracker.stats().detections, 3, "frames 0, 3 and 6: {:?}", tracker.stats());

    // After a cut (reset) the tracker detects again.
    tracker.reset();
    assert_eq!(tracker.track(view(&frames[0].2)).expect("track")[0].source, RoiSource::Detection);

    // The hand disappears: the track is lost (presence under the threshold) and the detector runs
    // on that same frame, finds nothing, and keeps looking on the next frames.
    let before = tracker.stats();
    let empty = image::RgbImage::from_pixel(640, 480, image::Rgb([90, 90, 90]));
    assert!(tracker.track(view(&empty)).expect("track").is_empty());
    assert!(tracker.track(view(&empty)).expect("track").is_empty());
    let after = tracker.stats();
    assert_eq!(after.detections - before.detections, 2, "{before:?} → {after:?}");
    assert_eq!(after.landmark_runs - before.landmark_runs, 1, "only the lost track ran the landmark model");
    assert_eq!(tracker.track(view(&frames[0].2)).expect("track")[0].source, RoiSource::Detection);
}

#[test]
fn a_sparse_search_follows_the_found_hand_back_through_the_skipped_frames() {
    let photo = load_photo("handSrc.jpg");
    let registry = registry();
    let empty = image::RgbImage::from_pixel(640, 480, image::Rgb([90, 90, 90]));
    // No hand, then the hand moving right and up: with a search every 3 frames, frame 0 searches
    // (a fresh tracker always does), frames 1 and 2 do not, frame 3 finds the hand.
    let mut frames = vec![(0, 0, empty.clone())];
    frames.extend((0..5).map(|k| (5 * k, -2 * k)).map(|(dx, dy)| (dx, dy, shifted(&photo, dx, dy))));
    let config = HandTrackerConfig { search_interval: 3, ..HandTrackerConfig::default() };
    let mut tracker = HandTracker::from_registry(&registry, config).expect("models");
    let mut searched = vec![];
    let mut seen = vec![];
    for (_, _, frame) in &frames[..4] {
        seen.push(tracker.track(view(frame)).expect("track"));
        searched.push(tracker.searched_last_frame());
    }
    assert_eq!(searched, [true, false, false, true]);
    assert!(seen[0].is_empty() && seen[1].is_empty() && seen[2].is_empty(), "frames 1 and 2 were not searched: no hand yet");
    assert_eq!(seen[3].len(), 1);
    assert_eq!(seen[3][0].source, RoiSource::Detection);
    let stats = tracker.stats();
    assert_eq!((stats.detections, stats.searches_skipped), (2, 2), "{stats:?}");

    // Back from frame 3 through frames 2 and 1 (most recent first), then frame 0, which has no
    // hand: the landmark model alone puts the hand where the photo was moved.
    let back = tracker.track_back(&seen[3][0], [2, 1, 0].map(|k| view(&frames[k].2))).expect("track back");
    assert_eq!(back.len(), 2, "followed into frames 2 and 1 and stopped at the empty frame 0");
    for (hand, k) in back.iter().zip([2, 1]) {
        assert_eq!(hand.source, RoiSource::Backward);
        let (dx, dy) = (frames[k].0 as f32, frames[k].1 as f32);
        for finger in Finger::ALL {
            let tip = finger.tip().index();
            let r = REFERENCE_LANDMARKS[tip];
            let e = dist2(hand.image_landmarks[tip], [r[0] + dx, r[1] + dy, 0.0]);
            assert!(e < 12.0, "frame {k}: {finger:?} tip {e:.1} px off the shifted reference");
        }
    }
    // Following back leaves the forward track alone: frame 4 is tracked, not detected.
    let next = tracker.track(view(&frames[4].2)).expect("track");
    assert_eq!(next.len(), 1);
    assert_eq!(next[0].source, RoiSource::Tracking);
    assert!(!tracker.searched_last_frame());

    // A fork shares the models and starts afresh: its first frame searches.
    let mut fork = tracker.fork();
    assert_eq!(fork.stats(), rpx_models::hands::TrackerStats::default());
    assert_eq!(fork.track(view(&frames[5].2)).expect("track")[0].source, RoiSource::Detection);
}

#[test]
fn missing_manifest_says_run_make_setup() {
    let dir = tempfile::tempdir().expect("temp dir");
    let err = Registry::open(dir.path().join("manifest.toml")).map(|_| ()).unwrap_err();
    let err = rpx_models::hands::HandsError::from(err);
    assert!(err.to_string().contains("make setup"), "{err}");
}
