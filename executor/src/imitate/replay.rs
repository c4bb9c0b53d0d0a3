//! The non-conditioned baseline of the evaluation (`--imitate replay`): the best-retrieved
//! demonstration's hand trajectory, replayed as it was recorded — its first camera frame taken
//! to be the live camera frame, with no keypoint alignment at all. It keeps everything else of
//! R+X (retrieval, the hand → gripper mapping, IK, safety), so the gap between it and the
//! geometric imitator is what conditioning on the live keypoints buys.
//!
//! The live keypoints are ignored on purpose; the demonstrations after the first are reported
//! as unused.
//!
//! ```
//! use nalgebra::Point3;
//! use rpx_core::hand::{HandJoint, HandPose, Handedness};
//! use rpx_executor::imitate::{replay, Demonstration, LivePoints};
//! let hand = HandPose::from_points(Handedness::Right, &[Point3::new(0.1, 0.0, 0.8); 21]);
//! let demo = Demonstration { label: "best".into(), keypoints: vec![], hands: vec![hand.clone(); 3], times_s: vec![0.0, 0.5, 1.0] };
//! let live = LivePoints { points: vec![], weights: vec![] };
//! let out = replay::imitate(&[demo], &live).unwrap();
//! assert_eq!(out.hands.len(), 3);
//! assert_eq!(out.hands[2].point(HandJoint::Wrist), hand.point(HandJoint::Wrist));
//! ```

use rpx_core::geometry::Pose;

use super::{DemoFit, Demonstration, ImitateError, Imitation, LivePoints};

/// Replay `demos[0]` (the best-retrieved clip) unchanged in the live camera frame.
pub fn imitate(demos: &[Demonstration], _live: &LivePoints) -> Result<Imitation, ImitateError> {
    let best = demos.first().ok_or(ImitateError::NoDemonstrations)?;
    if best.hands.len() < 2 {
        return Err(ImitateError::BadDemonstration { label: best.label.clone(), msg: format!("{} hand poses; a trajectory needs at least 2", best.hands.len()) });
    }
    if best.times_s.len() != best.hands.len() {
        return Err(ImitateError::BadDemonstration { label: best.label.clone(), msg: format!("{} times for {} hand poses", best.times_s.len(), best.hands.len()) });
    }
    let fit = |d: &Demonstration, used: bool| DemoFit {
        label: d.label.clone(),
        transform: used.then(Pose::identity),
        pairs: 0,
        used: 0,
        inliers: 0,
        rms_m: 0.0,
        support: 0.0,
        rotation_from_scene: false,
        disagreement_m: 0.0,
        weight: if used { 1.0 } else { 0.0 },
        rejected: (!used).then(|| "replay uses only the best-retrieved demonstration".to_string()),
    };
    let fits = demos.iter().enumerate().map(|(i, d)| fit(d, i == 0)).collect();
    Ok(Imitation { hands: best.hands.clone(), times_s: best.times_s.clone(), fits })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use rpx_core::hand::{HandJoint, HandPose, Handedness};

    fn demo(label: &str, x: f64, n: usize) -> Demonstration {
        let hands = (0..n).map(|i| HandPose::from_points(Handedness::Right, &[Point3::new(x, 0.01 * i as f64, 0.7); 21])).collect();
        Demonstration { label: label.into(), keypoints: vec![Some(Point3::new(5.0, 5.0, 5.0)); 4], hands, times_s: (0..n).map(|i| i as f64 * 0.1).collect() }
    }

    #[test]
    fn replays_the_first_demo_untransformed_whatever_the_live_keypoints() {
        // Live keypoints far from the demo's: an aligning imitator would move the trajectory.
        let live = LivePoints { points: vec![Some(Point3::new(-3.0, 2.0, 1.0)); 4], weights: vec![1.0; 4] };
        let out = imitate(&[demo("a", 0.2, 5), demo("b", -0.4, 7)], &live).unwrap();
        assert_eq!(out.hands.len(), 5);
        assert_eq!(out.times_s, vec![0.0, 0.1, 0.2, 0.30000000000000004, 0.4]);
        let w = out.hands[4].point(HandJoint::Wrist);
        assert!((w - Point3::new(0.2, 0.04, 0.7)).norm() < 1e-6, "{w}");
        assert_eq!(out.fits.len(), 2);
        assert_eq!(out.fits[0].weight, 1.0);
        assert!(out.fits[0].rejected.is_none() && out.fits[1].rejected.is_some());
    }

    #[test]
    fn refuses_empty_or_inconsistent_demonstrations() {
        let live = LivePoints { points: vec![], weights: vec![] };
        assert!(matches!(imitate(&[], &live), Err(ImitateError::NoDemonstrations)));
        assert!(imitate(&[demo("short", 0.0, 1)], &live).unwrap_err().to_string().contains("at least 2"));
        let mut bad = demo("bad", 0.0, 3);
        bad.times_s.pop();
        assert!(imitate(&[bad], &live).unwrap_err().to_string().contains("2 times for 3 hand poses"));
    }
}
