//! Hand joints → Robotiq 2F-85 poses, after the R+X authors' hand-to-action mapping
//! (FACTS.md "Hand → gripper").
//!
//! **Gripper frame** (the grip site, see `robots/sawyer/README.md`): origin between the
//! fingertip pads, `z` the approach axis (from the gripper body out through the fingers), `y` the
//! closing axis (finger to finger), `x = y × z`. The body (base) of the gripper lies along −z.
//!
//! - **grasp**: the fingertips go to the index tip and the thumb tip; the roll about that axis
//!   brings the gripper base nearest the midpoint of index MCP and thumb IP (MediaPipe's thumb
//!   joint 3, the "thumb DIP" of the authors' code). The authors search 1000 roll angles; the
//!   distance from the base to that midpoint is minimised exactly by pointing the base along the
//!   midpoint's component perpendicular to the tip axis, so that point is used directly, and the
//!   three point pairs (two tips, base) are fitted by SVD (weighted Kabsch). Opening =
//!   min(|index tip − thumb tip| / 85 mm, 1). The pose is then moved `approach_offset` along +z.
//! - **press**: gripper closed; its contact line (z axis through the grip site) is fitted by SVD
//!   to index tip, DIP, PIP and MCP; the grip site sits at the fitted tip; the closing axis lies
//!   across the palm (pinky MCP → index MCP), so the two closed fingers sit side by side like the
//!   human's.
//! - **push**: as press, on the midpoints of index and middle finger tip, DIP, PIP and MCP.
//!
//! ```
//! use rpx_core::hand::{HandJoint, HandPose, Handedness};
//! use rpx_executor::gripper::{hand_to_gripper, GripperParams, Interaction};
//! # fn hand() -> HandPose {
//! #     let mut h = HandPose::new(Handedness::Right);
//! #     let mut set = |j: HandJoint, p: [f32; 3]| h.joints[j.index()] = p;
//! #     set(HandJoint::IndexTip, [0.0, 0.03, 0.0]); set(HandJoint::ThumbTip, [0.0, -0.03, 0.0]);
//! #     set(HandJoint::IndexMcp, [0.0, 0.03, -0.08]); set(HandJoint::ThumbIp, [0.0, -0.02, -0.05]);
//! #     h
//! # }
//! let g = hand_to_gripper(&hand(), Interaction::Grasp, &GripperParams::default()).unwrap();
//! assert!((g.opening - 0.06 / 0.085).abs() < 1e-6);
//! ```

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rpx_core::geometry::{interpolate_pose, kabsch, pose_distance, GeometryError, Pose};
use rpx_core::hand::{HandError, HandJoint, HandPose};
use serde::{Deserialize, Serialize};

/// Robotiq 2F-85 stroke (fully open finger gap), metres.
pub const STROKE_M: f64 = 0.085;

/// How the hand interacts with the object (chosen from the command, as in the paper).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interaction {
    Grasp,
    Press,
    Push,
}

impl std::str::FromStr for Interaction {
    type Err = GripperError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "grasp" => Ok(Self::Grasp),
            "press" => Ok(Self::Press),
            "push" => Ok(Self::Push),
            _ => Err(GripperError::UnknownInteraction(s.to_string())),
        }
    }
}

/// Parameters of the mapping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GripperParams {
    /// Shift along the approach axis (+z) applied to every pose, metres (authors: +1 cm).
    pub approach_offset: f64,
    /// Distance from the grip site back to the point of the gripper body used for the grasp roll
    /// fit, metres (only its direction matters for the result; it weights the roll in the fit).
    pub base_distance: f64,
    /// Below this tip distance the tip axis is too short to trust; the grasp axis is then taken
    /// from index DIP and thumb IP instead, metres.
    pub min_tip_distance: f64,
}

impl Default for GripperParams {
    fn default() -> Self {
        Self { approach_offset: 0.01, base_distance: 0.10, min_tip_distance: 0.005 }
    }
}

/// A gripper pose: the grip-site frame and the opening (0 closed … 1 fully open).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperPose {
    pub pose: Pose,
    pub opening: f64,
}

/// Why a hand could not be mapped.
#[derive(Debug, thiserror::Error)]
pub enum GripperError {
    #[error("hand pose {index}: {source}")]
    Hand { index: usize, source: HandError },
    #[error("hand pose {index}: cannot place the gripper ({reason})")]
    Degenerate { index: usize, reason: &'static str },
    #[error("hand pose {index}: fit failed: {source}")]
    Fit { index: usize, source: GeometryError },
    #[error("unknown interaction {0:?} (expected grasp, press or push)")]
    UnknownInteraction(String),
}

/// Map one hand pose to a gripper pose.
pub fn hand_to_gripper(hand: &HandPose, kind: Interaction, params: &GripperParams) -> Result<GripperPose, GripperError> {
    map_one(0, hand, kind, params)
}

/// Map a hand trajectory; an error names the offending pose's index.
pub fn hands_to_gripper(hands: &[HandPose], kind: Interaction, params: &GripperParams) -> Result<Vec<GripperPose>, GripperError> {
    hands.iter().enumerate().map(|(i, h)| map_one(i, h, kind, params)).collect()
}

fn map_one(index: usize, hand: &HandPose, kind: Interaction, params: &GripperParams) -> Result<GripperPose, GripperError> {
    hand.validate().map_err(|source| GripperError::Hand { index, source })?;
    let mut g = match kind {
        Interaction::Grasp => grasp(index, hand, params)?,
        Interaction::Press => {
            let pts = [HandJoint::IndexTip, HandJoint::IndexDip, HandJoint::IndexPip, HandJoint::IndexMcp].map(|j| hand.point(j));
            contact_line(index, hand, &pts)?
        }
        Interaction::Push => {
            let mid = |a: HandJoint, b: HandJoint| nalgebra::center(&hand.point(a), &hand.point(b));
            let pts = [
                mid(HandJoint::IndexTip, HandJoint::MiddleTip),
                mid(HandJoint::IndexDip, HandJoint::MiddleDip),
                mid(HandJoint::IndexPip, HandJoint::MiddlePip),
                mid(HandJoint::IndexMcp, HandJoint::MiddleMcp),
            ];
            contact_line(index, hand, &pts)?
        }
    };
    let shift = g.pose.rotation * Vector3::new(0.0, 0.0, params.approach_offset);
    g.pose.translation.vector += shift;
    Ok(g)
}

fn grasp(index: usize, hand: &HandPose, params: &GripperParams) -> Result<GripperPose, GripperError> {
    let index_tip = hand.point(HandJoint::IndexTip);
    let thumb_tip = hand.point(HandJoint::ThumbTip);
    let gap = (index_tip - thumb_tip).norm();
    // Tips (nearly) touching: the tip axis is unreliable, take it from the next joints inward.
    let (a, b) = if gap >= params.min_tip_distance {
        (index_tip, thumb_tip)
    } else {
        (hand.point(HandJoint::IndexDip), hand.point(HandJoint::ThumbIp))
    };
    let axis = (a - b)
        .try_normalize(1e-9)
        .ok_or(GripperError::Degenerate { index, reason: "index and thumb joints coincide" })?;
    let centre = nalgebra::center(&index_tip, &thumb_tip);
    let knuckles = nalgebra::center(&hand.point(HandJoint::IndexMcp), &hand.point(HandJoint::ThumbIp));
    let to_knuckles = knuckles - centre;
    let towards_base = (to_knuckles - axis * axis.dot(&to_knuckles))
        .try_normalize(1e-6)
        .ok_or(GripperError::Degenerate { index, reason: "index-MCP/thumb-IP midpoint lies on the fingertip axis" })?;
    let half = 0.5 * gap.max(params.min_tip_distance);
    let model = [Point3::new(0.0, half, 0.0), Point3::new(0.0, -half, 0.0), Point3::new(0.0, 0.0, -params.base_distance)];
    let target = [centre + axis * half, centre - axis * half, centre + towards_base * params.base_distance];
    let pose = kabsch(&model, &target, None).map_err(|source| GripperError::Fit { index, source })?;
    Ok(GripperPose { pose, opening: (gap / STROKE_M).min(1.0) })
}

/// Closed gripper whose contact line (grip-site z axis) is the SVD line fit of `pts`
/// (ordered tip first, palm last).
fn contact_line(index: usize, hand: &HandPose, pts: &[Point3<f64>; 4]) -> Result<GripperPose, GripperError> {
    let centroid = pts.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / pts.len() as f64;
    let cov = pts.iter().fold(Matrix3::zeros(), |s, p| s + (p.coords - centroid) * (p.coords - centroid).transpose());
    let svd = cov.svd(true, false);
    let u = svd.u.ok_or(GripperError::Degenerate { index, reason: "finger line SVD did not converge" })?;
    if svd.singular_values[0] < 1e-10 {
        return Err(GripperError::Degenerate { index, reason: "finger joints coincide" });
    }
    let mut z: Vector3<f64> = u.column(0).into_owned();
    // Point the approach axis from the palm towards the fingertip.
    if z.dot(&(pts[0] - pts[3])) < 0.0 {
        z = -z;
    }
    let tip = Point3::from(centroid + z * z.dot(&(pts[0].coords - centroid)));
    let across = hand.point(HandJoint::IndexMcp) - hand.point(HandJoint::PinkyMcp);
    let y = (across - z * z.dot(&across))
        .try_normalize(1e-6)
        .ok_or(GripperError::Degenerate { index, reason: "palm width (pinky MCP → index MCP) is parallel to the finger" })?;
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let pose = Pose::from_parts(Translation3::from(tip.coords), UnitQuaternion::from_rotation_matrix(&r));
    Ok(GripperPose { pose, opening: 0.0 })
}

/// The gripper pose a fraction `t` of the way from `a` to `b` (SLERP + linear; opening linear).
pub fn interpolate_gripper(a: &GripperPose, b: &GripperPose, t: f64) -> GripperPose {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    GripperPose { pose: interpolate_pose(&a.pose, &b.pose, t), opening: a.opening + (b.opening - a.opening) * t }
}

/// Insert interpolated poses so that consecutive poses differ by at most `max_step_m` and
/// `max_step_rad` (and 0.25 in opening).
pub fn densify_gripper_path(poses: &[GripperPose], max_step_m: f64, max_step_rad: f64) -> Vec<GripperPose> {
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        if i > 0 {
            let a = &poses[i - 1];
            let (dt, dr) = pose_distance(&a.pose, &p.pose);
            let ratio = |d: f64, step: f64| if step > 0.0 { d / step } else { 1.0 };
            let n = ratio(dt, max_step_m).max(ratio(dr, max_step_rad)).max(ratio((p.opening - a.opening).abs(), 0.25)).ceil();
            let n = n.clamp(1.0, 100_000.0) as usize;
            for k in 1..n {
                out.push(interpolate_gripper(a, p, k as f64 / n as f64));
            }
        }
        out.push(*p);
    }
    out
}

/// Wiping with the fingertips, as the 2F-85 can: each pose turned to point straight down
/// (approach axis −`up`, the table's normal) with its closing axis kept as near its own as the
/// turn allows (projected onto the table), and moved so that the closed fingertips (`reach`
/// past the grip site) sit where the mapped contact point (the grip site) was. A person wipes
/// with the flat of the fingers; mapped as they are, the gripper would lie on its side with its
/// body on the table.
pub fn point_down(poses: &[GripperPose], up: &Vector3<f64>, reach: f64) -> Vec<GripperPose> {
    let Some(up) = up.try_normalize(1e-9) else { return poses.to_vec() };
    poses
        .iter()
        .map(|g| {
            let z = -up;
            let y0 = g.pose.rotation * Vector3::y();
            let x0 = g.pose.rotation * Vector3::x();
            let y = (y0 - up * up.dot(&y0)).try_normalize(1e-6).or_else(|| (x0 - up * up.dot(&x0)).try_normalize(1e-6)).unwrap_or_else(|| up.cross(&Vector3::x()).normalize());
            let x = y.cross(&z);
            let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
            let site = g.pose.translation.vector + up * reach;
            GripperPose { pose: Pose::from_parts(Translation3::from(site), UnitQuaternion::from_rotation_matrix(&r)), opening: g.opening }
        })
        .collect()
}

/// The same grasp turned half a turn about the approach axis (grip-site z): the 2F-85's two
/// fingers and its body map onto themselves, so the pose is equivalent for the gripper.
pub fn half_turn(p: &GripperPose) -> GripperPose {
    let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    GripperPose { pose: Pose::from_parts(p.pose.translation, p.pose.rotation * flip), opening: p.opening }
}

/// Of a trajectory and its [`half_turn`], the one whose first pose is nearer (rotation angle)
/// `reference` — the robot's current grip-site orientation — so the wrist does not have to
/// turn round (or jump to another IK branch) for an equivalent grasp. Returns the poses and
/// whether they were turned.
///
/// ```
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{nearer_half_turn, GripperPose};
/// use nalgebra::{UnitQuaternion, Vector3};
/// let turned = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 3.0);
/// let path = [GripperPose { pose: Pose::from_parts(Default::default(), turned), opening: 1.0 }];
/// let (out, flipped) = nearer_half_turn(&path, &UnitQuaternion::identity());
/// assert!(flipped && out[0].pose.rotation.angle() < 0.2);
/// ```
pub fn nearer_half_turn(poses: &[GripperPose], reference: &UnitQuaternion<f64>) -> (Vec<GripperPose>, bool) {
    let Some(first) = poses.first() else { return (Vec::new(), false) };
    let as_is = first.pose.rotation.angle_to(reference);
    let turned = half_turn(first).pose.rotation.angle_to(reference);
    if turned + 1e-9 < as_is {
        (poses.iter().map(half_turn).collect(), true)
    } else {
        (poses.to_vec(), false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::geometry::pose_from_axis_angle;
    use rpx_core::hand::Handedness;

    /// A hand built around a known gripper pose `g`: tips on the gripper's y axis `gap` apart,
    /// knuckle midpoint behind (−z) and slightly sideways, the rest of the hand further back.
    fn synthetic_hand(g: &Pose, gap: f64) -> HandPose {
        let mut pts = [Point3::origin(); 21];
        let h = gap / 2.0;
        let local = |j: HandJoint| -> Point3<f64> {
            match j {
                HandJoint::IndexTip => Point3::new(0.0, h, 0.0),
                HandJoint::ThumbTip => Point3::new(0.0, -h, 0.0),
                // Midpoint of these two = (0, 0.01, −0.06): a y component (along the tip
                // axis) that the roll must ignore.
                HandJoint::IndexMcp => Point3::new(0.0, 0.04, -0.08),
                HandJoint::ThumbIp => Point3::new(0.0, -0.02, -0.04),
                HandJoint::Wrist => Point3::new(0.0, 0.0, -0.15),
                other => Point3::new(0.01 * other.index() as f64 - 0.1, 0.02, -0.10),
            }
        };
        for j in HandJoint::ALL {
            pts[j.index()] = g * local(j);
        }
        HandPose::from_points(Handedness::Right, &pts)
    }

    #[test]
    fn grasp_recovers_known_pose() {
        let params = GripperParams::default();
        for (k, rot) in [[0.0, 0.0, 0.0], [0.4, -1.1, 2.0], [-2.5, 0.3, 0.7]].iter().enumerate() {
            let g = pose_from_axis_angle(Vector3::from(*rot), Vector3::new(0.6, -0.1 * k as f64, 0.2));
            let hand = synthetic_hand(&g, 0.05);
            let out = hand_to_gripper(&hand, Interaction::Grasp, &params).unwrap();
            let expected = g * Translation3::new(0.0, 0.0, params.approach_offset);
            let (dt, dr) = pose_distance(&out.pose, &expected);
            // f32 storage of the joints limits agreement to ~1e-7 m.
            assert!(dt < 1e-5 && dr < 1e-4, "case {k}: dt {dt} dr {dr}");
            assert!((out.opening - 0.05 / STROKE_M).abs() < 1e-5);
        }
    }

    #[test]
    fn grasp_opening_saturates() {
        let hand = synthetic_hand(&Pose::identity(), 0.12);
        let out = hand_to_gripper(&hand, Interaction::Grasp, &GripperParams::default()).unwrap();
        assert_eq!(out.opening, 1.0);
    }

    #[test]
    fn press_lies_along_index_finger() {
        let mut hand = HandPose::new(Handedness::Right);
        let mut set = |j: HandJoint, p: [f32; 3]| hand.joints[j.index()] = p;
        // A straight index finger pointing down −z (pressing), palm across x.
        set(HandJoint::IndexTip, [0.5, 0.0, 0.10]);
        set(HandJoint::IndexDip, [0.5, 0.0, 0.12]);
        set(HandJoint::IndexPip, [0.5, 0.0, 0.15]);
        set(HandJoint::IndexMcp, [0.5, 0.0, 0.19]);
        set(HandJoint::PinkyMcp, [0.42, 0.0, 0.19]);
        set(HandJoint::Wrist, [0.46, 0.0, 0.27]);
        let params = GripperParams { approach_offset: 0.0, ..Default::default() };
        let out = hand_to_gripper(&hand, Interaction::Press, &params).unwrap();
        let z = out.pose.rotation * Vector3::z();
        let y = out.pose.rotation * Vector3::y();
        assert!((z - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-6, "{z}");
        assert!((y - Vector3::x()).norm() < 1e-6, "{y}");
        assert!((out.pose.translation.vector - Vector3::new(0.5, 0.0, 0.10)).norm() < 1e-6);
        assert_eq!(out.opening, 0.0);
        // Offset moves along the approach axis (down, into the button).
        let out2 = hand_to_gripper(&hand, Interaction::Press, &GripperParams::default()).unwrap();
        assert!((out2.pose.translation.z - 0.09).abs() < 1e-6);
    }

    #[test]
    fn bad_hands_are_named() {
        let mut hands = vec![synthetic_hand(&Pose::identity(), 0.05); 3];
        hands[2].joints[4][0] = f32::NAN;
        let e = hands_to_gripper(&hands, Interaction::Grasp, &GripperParams::default()).unwrap_err().to_string();
        assert!(e.starts_with("hand pose 2:") && e.contains("THUMB_TIP"), "{e}");
        let flat = HandPose::new(Handedness::Left);
        assert!(matches!(hand_to_gripper(&flat, Interaction::Press, &GripperParams::default()), Err(GripperError::Degenerate { .. })));
        assert!("wave".parse::<Interaction>().is_err());
        assert_eq!("Push".parse::<Interaction>().unwrap(), Interaction::Push);
    }

    #[test]
    fn densify_keeps_endpoints_and_steps() {
        let a = GripperPose { pose: Pose::identity(), opening: 1.0 };
        let b = GripperPose { pose: pose_from_axis_angle(Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.0, 0.0)), opening: 0.0 };
        let path = densify_gripper_path(&[a, b], 0.01, 0.1);
        assert_eq!(path.len(), 21);
        assert_eq!(path[0], a);
        assert_eq!(*path.last().unwrap(), b);
        assert!((path[10].opening - 0.5).abs() < 1e-12);
    }

    #[test]
    fn half_turn_is_chosen_towards_the_current_wrist() {
        // A downward grasp whose closing axis is turned 170° about the approach axis from the
        // wrist's: the half turn brings it within 10° of the wrist.
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let wrist = down;
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 170f64.to_radians());
        let path: Vec<GripperPose> = (0..5)
            .map(|k| GripperPose { pose: Pose::from_parts(Translation3::new(0.6, 0.0, 0.1 - 0.01 * k as f64), down * yaw), opening: 0.5 })
            .collect();
        let (out, flipped) = nearer_half_turn(&path, &wrist);
        assert!(flipped);
        for (a, b) in out.iter().zip(&path) {
            // Same grip site, same approach axis, closing axis reversed.
            assert!((a.pose.translation.vector - b.pose.translation.vector).norm() < 1e-12);
            assert!((a.pose.rotation * Vector3::z() - b.pose.rotation * Vector3::z()).norm() < 1e-9);
            assert!((a.pose.rotation * Vector3::y() + b.pose.rotation * Vector3::y()).norm() < 1e-9);
            assert!((a.pose.rotation.angle_to(&wrist) - 10f64.to_radians()).abs() < 1e-9);
        }
        // Already the nearer one: unchanged.
        let (same, flipped) = nearer_half_turn(&out, &wrist);
        assert!(!flipped && same == out);
        assert!(nearer_half_turn(&[], &wrist).0.is_empty());
    }

    #[test]
    fn wiping_poses_point_down_with_the_fingertips_on_the_contact() {
        // A flat-fingered wipe: approach axis along +x (horizontal), closing axis tilted.
        let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let g = GripperPose { pose: Pose::from_parts(Translation3::new(0.6, 0.1, -0.1), r), opening: 0.0 };
        let out = point_down(&[g], &Vector3::z(), 0.018);
        let p = &out[0].pose;
        assert!((p.rotation * Vector3::z() + Vector3::z()).norm() < 1e-9);
        assert!((p.rotation * Vector3::y()).z.abs() < 1e-9);
        // The closed fingertips are where the contact point was.
        let tips = p * Point3::new(0.0, 0.0, 0.018);
        assert!((tips - Point3::new(0.6, 0.1, -0.1)).norm() < 1e-9, "{tips}");
        // The closing axis keeps its direction on the table.
        let y0 = r * Vector3::y();
        let y0 = Vector3::new(y0.x, y0.y, 0.0).normalize();
        assert!((p.rotation * Vector3::y() - y0).norm() < 1e-9);
    }
}
