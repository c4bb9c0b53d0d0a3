//! The metric arithmetic, free of any file format: frame-level segmentation scores, trajectory
//! errors (ATE, RPE) of anchored SE(3) trajectories, summary statistics, retrieval precision and
//! recall.
//!
//! ```
//! use rpx_eval::metrics::{frame_f1, Stats};
//! let s = frame_f1(&[true, true, false, false], &[true, false, false, true]);
//! assert_eq!((s.tp, s.fp, s.fn_), (1, 1, 1));
//! assert!((s.f1 - 0.5).abs() < 1e-12);
//! assert_eq!(Stats::of(&[1.0, 3.0, 2.0]).unwrap().median, 2.0);
//! ```
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Frame-level binary segmentation scores (positive = "inside a clip / task segment").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BinaryScores {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

/// Precision, recall and F1 of `predicted` against `truth`, frame by frame. An empty class on
/// both sides scores 1 (nothing to find, nothing claimed).
pub fn frame_f1(predicted: &[bool], truth: &[bool]) -> BinaryScores {
    let (mut tp, mut fp, mut fn_) = (0u64, 0u64, 0u64);
    for (&p, &t) in predicted.iter().zip(truth) {
        match (p, t) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            (false, false) => {}
        }
    }
    let ratio = |a: u64, b: u64| if a + b == 0 { 1.0 } else { a as f64 / (a + b) as f64 };
    let (precision, recall) = (ratio(tp, fp), ratio(tp, fn_));
    let f1 = if precision + recall == 0.0 { 0.0 } else { 2.0 * precision * recall / (precision + recall) };
    BinaryScores { tp, fp, fn_, precision, recall, f1 }
}

/// Mean, median, RMS and max of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    pub median: f64,
    pub rms: f64,
    pub max: f64,
}

impl Stats {
    /// `None` for an empty sample (or one with a non-finite value, which is a bug upstream).
    pub fn of(xs: &[f64]) -> Option<Stats> {
        if xs.is_empty() || xs.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let n = xs.len();
        let mut s = xs.to_vec();
        s.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) };
        let mean = s.iter().sum::<f64>() / n as f64;
        let rms = (s.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt();
        Some(Stats { n, mean, median, rms, max: s[n - 1] })
    }
    /// The same statistics scaled (e.g. metres → centimetres).
    pub fn scaled(self, k: f64) -> Stats {
        Stats { n: self.n, mean: self.mean * k, median: self.median * k, rms: self.rms * k, max: self.max * k }
    }
}

/// A rigid pose from a `[w, x, y, z]` quaternion and a translation.
pub fn iso_wxyz(q: [f64; 4], t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])))
}

/// A rigid pose from an `[x, y, z, w]` quaternion (the recording's convention) and a position.
pub fn iso_xyzw(q: [f64; 4], t: [f64; 3]) -> Isometry3<f64> {
    iso_wxyz([q[3], q[0], q[1], q[2]], t)
}

/// Errors of an estimated trajectory against the truth, both anchored at the same first frame
/// (so no alignment is fitted: the clip's first camera frame is the common origin).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryErrors {
    /// Absolute trajectory error, translation (m), per frame statistics.
    pub ate_m: Stats,
    /// Absolute rotation error (degrees).
    pub ate_deg: Stats,
    /// Relative pose error over one frame step, translation (m).
    pub rpe_m: Stats,
    /// Relative pose error over one frame step, rotation (degrees).
    pub rpe_deg: Stats,
    /// Length of the true path (m), so an error can be read against how far the camera moved.
    pub path_m: f64,
}

/// Per-frame translation error (m) of `est` against `truth` (same length, same frames).
pub fn translation_errors(est: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> Vec<f64> {
    est.iter().zip(truth).map(|(e, t)| (e.translation.vector - t.translation.vector).norm()).collect()
}

/// ATE and RPE of `est` against `truth`; `None` when fewer than two frames.
pub fn trajectory_errors(est: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> Option<TrajectoryErrors> {
    let n = est.len().min(truth.len());
    if n < 2 {
        return None;
    }
    let (est, truth) = (&est[..n], &truth[..n]);
    let at = translation_errors(est, truth);
    let ar: Vec<f64> = est.iter().zip(truth).map(|(e, t)| e.rotation.angle_to(&t.rotation).to_degrees()).collect();
    let (mut rt, mut rr) = (Vec::with_capacity(n - 1), Vec::with_capacity(n - 1));
    let mut path = 0.0;
    for i in 0..n - 1 {
        let de = est[i].inverse() * est[i + 1];
        let dt = truth[i].inverse() * truth[i + 1];
        let err = de.inverse() * dt;
        rt.push(err.translation.vector.norm());
        rr.push(err.rotation.angle().to_degrees());
        path += dt.translation.vector.norm();
    }
    Some(TrajectoryErrors { ate_m: Stats::of(&at)?, ate_deg: Stats::of(&ar)?, rpe_m: Stats::of(&rt)?, rpe_deg: Stats::of(&rr)?, path_m: path })
}

/// Distance between two points given as f32 and f64 triples.
pub fn point_error(est: &[f32; 3], truth: &Vector3<f64>) -> f64 {
    (Vector3::new(est[0] as f64, est[1] as f64, est[2] as f64) - truth).norm()
}

/// Precision and recall of a retrieved set against the relevant set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RetrievalScores {
    pub retrieved: usize,
    pub relevant: usize,
    pub hits: usize,
    /// 0 when nothing was retrieved.
    pub precision: f64,
    /// 1 when nothing was relevant.
    pub recall: f64,
}

/// `retrieved`: whether each retrieved item is relevant; `relevant`: how many relevant items
/// exist in the whole collection.
pub fn retrieval_scores(retrieved: &[bool], relevant: usize) -> RetrievalScores {
    let hits = retrieved.iter().filter(|r| **r).count();
    let precision = if retrieved.is_empty() { 0.0 } else { hits as f64 / retrieved.len() as f64 };
    let recall = if relevant == 0 { 1.0 } else { hits as f64 / relevant as f64 };
    RetrievalScores { retrieved: retrieved.len(), relevant, hits, precision, recall }
}

/// Keypoint consistency: how far the "same" keypoint lies from itself across demonstrations once
/// every demonstration is in one common frame (the task object's, from the ground truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointSpread {
    /// Per keypoint: RMS distance (cm) of its points from their centroid, over the
    /// demonstrations where it has a point; None with fewer than two.
    pub per_keypoint_cm: Vec<Option<f64>>,
    /// Over the keypoints that have a spread.
    pub cm: Option<Stats>,
    pub demonstrations: usize,
}

/// The spread of `points[demo][k]` (all demonstrations in one frame, metres).
pub fn keypoint_spread(points: &[Vec<Option<nalgebra::Point3<f64>>>]) -> KeypointSpread {
    let k = points.iter().map(Vec::len).max().unwrap_or(0);
    let per_keypoint_cm: Vec<Option<f64>> = (0..k)
        .map(|j| {
            let ps: Vec<Vector3<f64>> = points.iter().filter_map(|d| d.get(j).copied().flatten()).map(|p| p.coords).collect();
            if ps.len() < 2 {
                return None;
            }
            let c = ps.iter().sum::<Vector3<f64>>() / ps.len() as f64;
            Some((ps.iter().map(|p| (p - c).norm_squared()).sum::<f64>() / ps.len() as f64).sqrt() * 100.0)
        })
        .collect();
    let cm = Stats::of(&per_keypoint_cm.iter().flatten().copied().collect::<Vec<_>>());
    KeypointSpread { per_keypoint_cm, cm, demonstrations: points.len() }
}

/// Mean and (population) standard deviation; None for an empty sample.
pub fn mean_std(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    Some((m, (xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f1_counts_and_edge_cases() {
        let s = frame_f1(&[true, true, true, false], &[true, true, false, false]);
        assert_eq!((s.tp, s.fp, s.fn_), (2, 1, 0));
        assert!((s.precision - 2.0 / 3.0).abs() < 1e-12 && s.recall == 1.0);
        assert!((s.f1 - 0.8).abs() < 1e-12);
        assert_eq!(frame_f1(&[false; 3], &[false; 3]).f1, 1.0);
        assert_eq!(frame_f1(&[false; 3], &[true; 3]).f1, 0.0);
    }

    #[test]
    fn stats_median_even_and_non_finite() {
        let s = Stats::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((s.median, s.mean, s.max, s.n), (2.5, 2.5, 4.0, 4));
        assert!((s.rms - (30.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!(Stats::of(&[]).is_none());
        assert!(Stats::of(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn trajectory_errors_of_a_known_offset() {
        // Truth moves 1 cm per frame along x; the estimate is 2 mm off in y everywhere after the
        // first frame and rotated by 1° about z in the last.
        let truth: Vec<_> = (0..5).map(|i| iso_wxyz([1.0, 0.0, 0.0, 0.0], [0.01 * i as f64, 0.0, 0.0])).collect();
        let mut est: Vec<_> = (0..5).map(|i| iso_wxyz([1.0, 0.0, 0.0, 0.0], [0.01 * i as f64, if i > 0 { 0.002 } else { 0.0 }, 0.0])).collect();
        est[4].rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, 1f64.to_radians());
        let e = trajectory_errors(&est, &truth).unwrap();
        assert!((e.ate_m.max - 0.002).abs() < 1e-12, "{e:?}");
        assert!((e.ate_m.median - 0.002).abs() < 1e-12);
        assert!((e.ate_deg.max - 1.0).abs() < 1e-9);
        // Only the first step has a relative translation error (the 2 mm jump).
        assert!((e.rpe_m.max - 0.002).abs() < 1e-6, "{e:?}");
        assert!((e.path_m - 0.04).abs() < 1e-12);
        assert!(trajectory_errors(&est[..1], &truth[..1]).is_none());
    }

    #[test]
    fn xyzw_and_wxyz_agree() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let a = iso_wxyz([q.w, q.i, q.j, q.k], [1.0, 2.0, 3.0]);
        let b = iso_xyzw([q.i, q.j, q.k, q.w], [1.0, 2.0, 3.0]);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12 && a.rotation.angle_to(&q) < 1e-12);
    }

    #[test]
    fn keypoint_spread_of_a_known_configuration() {
        use nalgebra::Point3;
        // Three keypoints of an object seen in three demonstrations, each demo's camera elsewhere.
        // Keypoint 0 is exact in all; keypoint 1 is displaced ±1 cm along x in two demos and exact in
        // the third (RMS from the centroid: sqrt(2/3) cm); keypoint 2 is seen only once.
        let object = [Point3::new(0.0, 0.0, 0.0), Point3::new(0.1, 0.0, 0.0), Point3::new(0.0, 0.1, 0.0)];
        let offsets = [0.01, -0.01, 0.0];
        let demos: Vec<Vec<Option<Point3<f64>>>> = (0..3)
            .map(|d| {
                let cam = Isometry3::from_parts(Translation3::new(0.3 * d as f64, -0.2, 1.0), UnitQuaternion::from_euler_angles(0.2 * d as f64, 0.1, -0.3));
                // Points as the camera sees them, then back to the object frame with the truth:
                // the round trip must not add spread.
                let seen: Vec<Option<Point3<f64>>> = object.iter().enumerate().map(|(k, p)| (k < 2 || d == 0).then(|| cam.inverse() * (p + Vector3::new(if k == 1 { offsets[d] } else { 0.0 }, 0.0, 0.0)))).collect();
                seen.into_iter().map(|p| p.map(|p| cam * p)).collect()
            })
            .collect();
        let s = keypoint_spread(&demos);
        assert_eq!(s.demonstrations, 3);
        assert!(s.per_keypoint_cm[0].unwrap() < 1e-9);
        assert!((s.per_keypoint_cm[1].unwrap() - (2.0f64 / 3.0).sqrt()).abs() < 1e-9, "{s:?}");
        assert_eq!(s.per_keypoint_cm[2], None);
        assert_eq!(s.cm.unwrap().n, 2);
        assert!(keypoint_spread(&[]).cm.is_none());
        let (m, sd) = mean_std(&[0.0, 1.0]).unwrap();
        assert!((m - 0.5).abs() < 1e-12 && (sd - 0.5).abs() < 1e-12);
    }

    #[test]
    fn retrieval_precision_recall() {
        let s = retrieval_scores(&[true, false, true], 4);
        assert_eq!(s.hits, 2);
        assert!((s.precision - 2.0 / 3.0).abs() < 1e-12 && (s.recall - 0.5).abs() < 1e-12);
        assert_eq!(retrieval_scores(&[], 2).precision, 0.0);
    }
}
