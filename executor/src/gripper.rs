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
//! - **wrap** (power) grasps, an addition behind [`GripperParams::wrap_grasps`]: where the index and middle fingers are curled round an
//!   object (each tip no further from the wrist than its PIP, [`is_wrap`]), the object lies
//!   inside the curl, not between index tip and thumb tip, and the paper's rule would close the
//!   jaws along the thumb (across the top of a can held from the side). A wrapped hand puts the
//!   grip site on the axis the fingers curl about (a circle fit to the knuckles and finger
//!   joints), approaches along the fingers (wrist → middle MCP) and closes
//!   across that axis. Over a trajectory ([`hands_to_gripper`]) the gripper then moves
//!   rigidly with the palm: the wrap pose at the middle of the longest wrapped run, expressed in
//!   the palm's frame, is carried by every pose's palm, closed during that run and open after
//!   it — so the jaws hold the object as the palm did. Before the run the gripper waits, open,
//!   at the hold's first pose: the hand arrives palm first, along the jaws' closing axis, which
//!   would push the object with a jaw, so the robot's own approach replaces it.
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
    /// Map grasps whose fingers wrap round the object as wrap grasps (module docs). Off by
    /// default: in the simulated scenes it avoids the wrist-under-the-table refusals of side
    /// grasps but does not yet lift the can (README, Status).
    #[serde(default)]
    pub wrap_grasps: bool,
}

impl Default for GripperParams {
    fn default() -> Self {
        Self { approach_offset: 0.01, base_distance: 0.10, min_tip_distance: 0.005, wrap_grasps: false }
    }
}

/// A gripper pose: the grip-site frame and the opening (0 closed … 1 fully open).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperPose {
    pub pose: Pose,
    pub opening: f64,
}

impl GripperPose {
    /// Commanded closed: under half open (openings between are only ever interpolated).
    pub fn is_closed(&self) -> bool {
        self.opening < 0.5
    }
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

/// Map a hand trajectory; an error names the offending pose's index. Grasps whose hand wraps
/// round the object are mapped as wrap grasps (module docs).
pub fn hands_to_gripper(hands: &[HandPose], kind: Interaction, params: &GripperParams) -> Result<Vec<GripperPose>, GripperError> {
    let mapped: Vec<GripperPose> = hands.iter().enumerate().map(|(i, h)| map_one(i, h, kind, params)).collect::<Result<_, _>>()?;
    if kind != Interaction::Grasp || !params.wrap_grasps {
        return Ok(mapped);
    }
    let wrapped: Vec<bool> = hands.iter().map(is_wrap).collect();
    // The longest run of wrapped poses: the hold.
    let (mut best, mut run) = ((0, 0), (0, 0));
    for (i, &w) in wrapped.iter().enumerate() {
        run = if w { (if run.1 == i { run.0 } else { i }, i + 1) } else { (i + 1, i + 1) };
        if run.1 - run.0 > best.1 - best.0 {
            best = run;
        }
    }
    // A wrap for less than three poses is a hand passing through a curled shape, not a hold.
    if best.1 - best.0 < 3 {
        return Ok(mapped);
    }
    let k = (best.0 + best.1) / 2;
    let (Some(palm_k), Some(mut wrap)) = (palm_frame(&hands[k]), wrap_pose(&hands[k])) else {
        return Ok(mapped);
    };
    wrap.translation.vector += wrap.rotation * Vector3::new(0.0, 0.0, params.approach_offset);
    let in_palm = palm_k.inverse() * wrap;
    let carried: Vec<GripperPose> = hands
        .iter()
        .zip(mapped)
        .enumerate()
        .map(|(i, (h, m))| match palm_frame(h) {
            Some(palm) => GripperPose { pose: palm * in_palm, opening: if (best.0..best.1).contains(&i) { 0.0 } else { 1.0 } },
            None => m,
        })
        .collect();
    // The hand reaches the object palm first, i.e. along the jaws' closing axis, which would
    // push the object away with one jaw: until the hold the gripper waits, open, at the hold's
    // first pose, which the planner's own approach (down the table normal) reaches.
    let first_hold = carried[best.0].pose;
    Ok(carried.into_iter().enumerate().map(|(i, g)| if i < best.0 { GripperPose { pose: first_hold, opening: 1.0 } } else { g }).collect())
}

/// Whether the index and middle fingers are curled round something: each tip no further from
/// the wrist than its PIP joint (an open or pinching finger reaches well past its PIP).
pub fn is_wrap(hand: &HandPose) -> bool {
    let w = hand.point(HandJoint::Wrist);
    let curled = |tip: HandJoint, pip: HandJoint| (hand.point(tip) - w).norm() <= WRAP_TIP_TO_PIP * (hand.point(pip) - w).norm();
    curled(HandJoint::IndexTip, HandJoint::IndexPip) && curled(HandJoint::MiddleTip, HandJoint::MiddlePip)
}

/// Largest tip-to-wrist / PIP-to-wrist distance ratio of a curled finger (a relaxed open finger
/// is about 1.3, one wrapped round a can about 1.0–1.1).
const WRAP_TIP_TO_PIP: f64 = 1.15;

/// The palm's frame: origin at the wrist, x towards the index MCP, z the palm normal (index MCP
/// × pinky MCP about the wrist), y completing it. None for a degenerate hand.
fn palm_frame(hand: &HandPose) -> Option<Pose> {
    let w = hand.point(HandJoint::Wrist);
    let a = (hand.point(HandJoint::IndexMcp) - w).try_normalize(1e-9)?;
    let b = hand.point(HandJoint::PinkyMcp) - w;
    let z = a.cross(&b).try_normalize(1e-9)?;
    let y = z.cross(&a);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[a, y, z]));
    Some(Pose::from_parts(Translation3::from(w.coords), UnitQuaternion::from_rotation_matrix(&r)))
}

/// The gripper pose of a wrapped hand (module docs), before the approach offset. The fingers
/// curl about the line through the knuckles (index MCP → pinky MCP): the object's axis. Its
/// centre is the circle through the knuckles and the index, middle and ring joints seen along
/// that line (an algebraic least-squares fit, Kåsa's); the jaws close across it, perpendicular to
/// the fingers' direction (wrist → middle MCP), which is the approach.
fn wrap_pose(hand: &HandPose) -> Option<Pose> {
    use HandJoint::*;
    let axis = (hand.point(PinkyMcp) - hand.point(IndexMcp)).try_normalize(1e-9)?;
    let along = hand.point(MiddleMcp) - hand.point(Wrist);
    let z = (along - axis * axis.dot(&along)).try_normalize(1e-6)?;
    let y = axis.cross(&z);
    let x = y.cross(&z);
    let ring = [IndexMcp, MiddleMcp, RingMcp, PinkyMcp, IndexPip, IndexDip, IndexTip, MiddlePip, MiddleDip, MiddleTip, RingPip, RingDip, RingTip];
    let pts: Vec<Vector3<f64>> = ring.iter().map(|j| hand.point(*j).coords).collect();
    // Circle u² + v² + D u + E v + F = 0 in the plane across the axis.
    let a = nalgebra::DMatrix::from_fn(pts.len(), 3, |r, c| [pts[r].dot(&z), pts[r].dot(&y), 1.0][c]);
    let rhs = nalgebra::DVector::from_fn(pts.len(), |r, _| -(pts[r].dot(&z).powi(2) + pts[r].dot(&y).powi(2)));
    let sol = a.svd(true, true).solve(&rhs, 1e-12).ok()?;
    let (uc, vc) = (-0.5 * sol[0], -0.5 * sol[1]);
    let radius = (uc * uc + vc * vc - sol[2]).max(0.0).sqrt();
    // Joints on no sensible circle (a flat or fist-closed hand): no wrap pose.
    if !(0.01..=0.10).contains(&radius) {
        return None;
    }
    let w = pts.iter().map(|p| p.dot(&axis)).sum::<f64>() / pts.len() as f64;
    let centre = z * uc + y * vc + axis * w;
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(Pose::from_parts(Translation3::from(centre), UnitQuaternion::from_rotation_matrix(&r)))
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

/// Turn a grasp about its approach axis until its closing axis is level (across `up`, the table
/// normal), where that takes a turn of at most `max_tilt` (rad); returns the turn (rad), `None`
/// when nothing was turned (no closed pose, a larger turn, or an approach straight down, under
/// which every closing axis is level). Every pose turns alike (its position kept). An addition to
/// the paper's mapping: a person's thumb rests a little above or below the index tip on an
/// upright can (14–19° in `rpx-sim`'s grasps), and the pads closing at that slant hold it
/// by contact normals that do not face each other; lifted, it turned in the pads and fell.
pub fn level_jaws(poses: &mut [GripperPose], up: &Vector3<f64>, max_tilt: f64) -> Option<f64> {
    let grasp = poses.iter().find(|g| g.is_closed())?.pose;
    let (approach, closing) = (grasp.rotation * Vector3::z(), grasp.rotation * Vector3::y());
    let level = up.cross(&approach).try_normalize(1e-3)?;
    let level = if level.dot(&closing) < 0.0 { -level } else { level };
    let turn = closing.cross(&level).dot(&approach).atan2(closing.dot(&level));
    if turn.abs() > max_tilt || turn.abs() < 1e-9 {
        return None;
    }
    let r = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(approach), turn);
    for g in poses.iter_mut() {
        g.pose.rotation = r * g.pose.rotation;
    }
    Some(turn)
}

/// Replace a grasp's reach by the robot's own approach: drop the poses before the first closed
/// one and start instead `standoff` back along that pose's approach axis, open, then at the
/// grasp pose, open, before it closes. Returns how many poses went. A person's hand arrives
/// opened wider than the 2F-85 can open (14–16 cm between the tips for a 6.6 cm can, against an
/// 85 mm stroke) along a path that curls round the object, here from 10 cm beside the can at
/// its own height; jaws that follow it meet the object side-on before they close. Straight in,
/// as robot picks are made, the open jaws pass either side of it.
/// "Straight in" keeps each jaw's position across `up` (the table normal) along the closing
/// axis: where the closing axis is tilted out of level and the approach comes from above, the
/// approach axis itself has a sideways part that would sweep a jaw across the object's top;
/// that part is left out. A path that never closes is left whole.
pub fn approach_along_axis(poses: &mut Vec<GripperPose>, standoff: f64, up: &Vector3<f64>) -> usize {
    let Some(first) = poses.iter().position(GripperPose::is_closed) else { return 0 };
    let grasp = GripperPose { opening: 1.0, ..poses[first] };
    let approach = grasp.pose.rotation * Vector3::z();
    let closing = grasp.pose.rotation * Vector3::y();
    let sideways = (closing - up * up.dot(&closing)).try_normalize(1e-6);
    let direction = sideways.and_then(|s| (approach - s * s.dot(&approach)).try_normalize(1e-6)).unwrap_or(approach);
    let mut start = grasp;
    start.pose.translation.vector -= direction * standoff;
    poses.splice(..first, [start, grasp]);
    first
}

/// End a grasp at the top of its lift: drop the poses after the highest one (along `up`)
/// that follows the first closed pose, and return how many went. A person who picks something up
/// carries it away and lowers it, out of the chest camera's view below the table's edge; the
/// task is the grasp and the lift, and that low tail would only make [`crate::safety::fit_to_table`]
/// raise the whole path off the object. A path that never closes is left whole.
pub fn end_at_lift_apex(poses: &mut Vec<GripperPose>, up: &Vector3<f64>) -> usize {
    let Some(closed) = poses.iter().position(GripperPose::is_closed) else { return 0 };
    let height = |g: &GripperPose| g.pose.translation.vector.dot(up);
    let apex = (closed..poses.len()).fold(closed, |best, i| if height(&poses[i]) > height(&poses[best]) { i } else { best });
    let dropped = poses.len() - 1 - apex;
    poses.truncate(apex + 1);
    dropped
}

/// Keep a push at the height it works at: drop the leading and trailing poses more than `drop`
/// (m) below the path's median height along `up`, and return how many went at each end. A
/// person pushing a door shut raises the hand into their chest camera's view from below and
/// lowers it out of view again afterwards; the push is the part at the door, the robot's own
/// approach replaces the rise, and the fall — back towards the robot's base — only folds the
/// arm into itself. A push along the table keeps every pose (nothing is below its median).
///
/// ```
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{keep_working_height, GripperPose};
/// let at = |x: f64, z: f64| GripperPose { pose: Pose::translation(x, 0.0, z), opening: 0.0 };
/// let mut push = vec![at(0.5, 0.0), at(0.55, 0.22), at(0.6, 0.24), at(0.65, 0.24), at(0.7, 0.25), at(0.68, 0.28), at(0.6, 0.05)];
/// assert_eq!(keep_working_height(&mut push, &nalgebra::Vector3::z(), 0.03), (1, 1));
/// assert_eq!(push.len(), 5);
/// ```
pub fn keep_working_height(poses: &mut Vec<GripperPose>, up: &Vector3<f64>, drop: f64) -> (usize, usize) {
    if poses.is_empty() {
        return (0, 0);
    }
    let height = |g: &GripperPose| g.pose.translation.vector.dot(up);
    let mut heights: Vec<f64> = poses.iter().map(height).collect();
    heights.sort_by(f64::total_cmp);
    let floor = heights[heights.len() / 2] - drop;
    keep_span(poses, |g| height(g) >= floor)
}

/// Keep the poses from the first to the last that `keep` accepts (those between stay whatever
/// they are), and return how many went at the start and at the end; all stay when none is.
pub fn keep_span(poses: &mut Vec<GripperPose>, keep: impl Fn(&GripperPose) -> bool) -> (usize, usize) {
    let (Some(first), Some(last)) = (poses.iter().position(&keep), poses.iter().rposition(&keep)) else { return (0, 0) };
    let dropped = (first, poses.len() - 1 - last);
    poses.truncate(last + 1);
    poses.drain(..first);
    dropped
}

/// End a push at its farthest reach: drop the poses after the one farthest from the first, and
/// return how many went. The person draws the hand back once the door is shut or the object
/// is where it goes; the task is done at the reach, and the rest is their retreat.
///
/// ```
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{end_at_push_reach, GripperPose};
/// let at = |x: f64| GripperPose { pose: Pose::translation(x, 0.0, 0.2), opening: 0.0 };
/// let mut push = vec![at(0.40), at(0.50), at(0.64), at(0.60), at(0.54)];
/// assert_eq!(end_at_push_reach(&mut push), 2);
/// assert_eq!(push.last().unwrap().pose.translation.x, 0.64);
/// ```
pub fn end_at_push_reach(poses: &mut Vec<GripperPose>) -> usize {
    let Some(first) = poses.first().map(|g| g.pose.translation.vector) else { return 0 };
    let far = (0..poses.len()).fold(0, |best, i| {
        if (poses[i].pose.translation.vector - first).norm() > (poses[best].pose.translation.vector - first).norm() {
            i
        } else {
            best
        }
    });
    let dropped = poses.len() - 1 - far;
    poses.truncate(far + 1);
    dropped
}

/// How far back along a push its final direction is taken from ([`push_through`]), m: a few
/// times the hand tracker's jitter, short of the door's arc turning.
pub const PUSH_DIRECTION_SPAN: f64 = 0.05;

/// Push on past the demonstrated end by `distance` (m) along the push's final direction (from
/// the last pose at least `span` m of straight distance before the end), in 6 even steps, the
/// gripper's orientation and opening kept; returns the distance added (0 when the whole path
/// lies within `span` of its end). On the simulated microwave the demonstrated reach (after
/// [`end_at_push_reach`]) put the grip site 3–4 cm short of the closed door's face (at 0.643 m
/// along the base's x in scene 1; the face at about 0.680 m), likely because the tracker's joints lie
/// inside the hand, behind the skin that touched the door, and the gripper's fingertips are
/// not where the hand's contact was.
///
/// ```
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{push_through, GripperPose};
/// let at = |x: f64| GripperPose { pose: Pose::translation(x, 0.0, 0.2), opening: 0.0 };
/// let mut push = vec![at(0.50), at(0.55), at(0.60), at(0.62), at(0.63)];
/// assert_eq!(push_through(&mut push, 0.05, 0.05), 0.05);
/// assert_eq!(push.len(), 11);
/// assert!((push.last().unwrap().pose.translation.x - 0.68).abs() < 1e-12);
/// ```
pub fn push_through(poses: &mut Vec<GripperPose>, span: f64, distance: f64) -> f64 {
    let Some(last) = poses.last().copied() else { return 0.0 };
    let end = last.pose.translation.vector;
    let Some(from) = poses.iter().rev().map(|g| g.pose.translation.vector).find(|p| (end - p).norm() >= span) else { return 0.0 };
    let dir = (end - from).normalize();
    let steps = 6;
    for k in 1..=steps {
        let mut g = last;
        g.pose.translation.vector += dir * distance * k as f64 / steps as f64;
        poses.push(g);
    }
    distance
}

/// The middle of the palm: halfway from the wrist to the knuckles' centroid (index to pinky
/// MCP). A person wipes with the flat of the hand, and the patch in contact is centred there;
/// the push mapping's contact point is the fingertips', 8–10 cm further out, which would wipe
/// beside the spot. [`point_down`] then puts the closed fingertips on it.
pub fn palm_centre(hand: &HandPose) -> Point3<f64> {
    use HandJoint::*;
    let knuckles = [IndexMcp, MiddleMcp, RingMcp, PinkyMcp].iter().fold(Vector3::zeros(), |s, j| s + hand.point(*j).coords) / 4.0;
    Point3::from((hand.point(Wrist).coords + knuckles) / 2.0)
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

/// The trajectory with each pose whose approach axis points less than `steepness` (radians)
/// below level turned about its own closing axis (through the grip site) until it does, or as
/// far down as that turn can take it: the fingertips stay where they were and the jaws still
/// close along the same line, but the gripper's body comes from higher up. A hand takes a can
/// from the side with its wrist low, which the hand-to-gripper mapping turns into an approach
/// that points up (20–30° in the simulated demonstrations); the 2F-85's body is 15 cm long
/// and the Sawyer's wrist links bulkier than a human's, and along such an approach they meet
/// the table. The planner tries these tilts when the demonstrated approach fails the table
/// check. Poses already steep enough, and poses whose closing axis is vertical (no turn about
/// it lowers the approach), are kept.
///
/// ```
/// use nalgebra::{UnitQuaternion, Vector3};
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{tilt_up, GripperPose};
/// // Approaching along +x and 20° upwards, fingers closing along y: the body lies below.
/// let up20 = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2 - 20f64.to_radians());
/// let g = GripperPose { pose: Pose::from_parts(Vector3::new(0.5, 0.0, 0.1).into(), up20), opening: 1.0 };
/// let t = tilt_up(&[g], &Vector3::z(), 30f64.to_radians());
/// let z = t[0].pose.rotation * Vector3::z();
/// assert!((z.z + 0.5).abs() < 1e-9, "the approach now points 30° down");
/// assert_eq!(t[0].pose.translation, g.pose.translation);
/// ```
pub fn tilt_up(poses: &[GripperPose], up: &Vector3<f64>, steepness: f64) -> Vec<GripperPose> {
    let Some(up) = up.try_normalize(1e-9) else { return poses.to_vec() };
    let want = steepness.sin();
    poses
        .iter()
        .map(|g| {
            // About the local y, z turns towards ±x: how far below level it points, as a
            // function of the turn θ towards down, is R sin(θ + φ) with R sin φ = −z·up and
            // R cos φ = |x·up|.
            let (x_up, z_up) = ((g.pose.rotation * Vector3::x()).dot(&up), (g.pose.rotation * Vector3::z()).dot(&up));
            let r = x_up.hypot(z_up);
            if -z_up >= want || x_up.abs() < 1e-6 {
                return *g;
            }
            let phi = (-z_up).atan2(x_up.abs());
            let theta = if want < r { (want / r).asin() - phi } else { std::f64::consts::FRAC_PI_2 - phi };
            let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -theta.max(0.0) * x_up.signum());
            GripperPose { pose: Pose::from_parts(g.pose.translation, g.pose.rotation * turn), opening: g.opening }
        })
        .collect()
}

/// [`tilt_up`] for a push: each pose turned by θ also has its grip site moved `contact_back`·sin θ
/// back along its own untilted approach axis. A push's pose sits at the fitted tip of the
/// index and middle fingers ([`hand_to_gripper`]), but the hand pushed with its fingers' whole
/// length: a palm closing a door has its fingers up along the door, and turned level the
/// gripper would meet the door at the fingertips' height — on the simulated microwave above
/// the door's top edge (aligned scene 0: grip site 28 cm above the table, the door's top edge
/// 26 cm). Moved back, the level fingers meet the door where the person's fingers lay on it.
///
/// ```
/// use nalgebra::{UnitQuaternion, Vector3};
/// use rpx_core::geometry::Pose;
/// use rpx_executor::gripper::{tilt_push_up, GripperPose};
/// // Fingers up, leaning 0.2 rad towards +x (approach axis z), pushing towards +x.
/// let lean = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2);
/// let g = GripperPose { pose: Pose::from_parts(Vector3::new(0.6, 0.0, 0.2).into(), lean), opening: 0.0 };
/// let t = tilt_push_up(&[g], &Vector3::z(), 0.0, 0.04);
/// assert!((t[0].pose.rotation * Vector3::z()).z.abs() < 1e-9, "turned level");
/// // Turned by θ = 90° − 0.2 rad: 0.04·sin θ back down the old finger axis.
/// let back = 0.04 * 0.2f64.cos();
/// assert!((t[0].pose.translation.z - (0.2 - back * 0.2f64.cos())).abs() < 1e-9);
/// assert!((t[0].pose.translation.x - (0.6 - back * 0.2f64.sin())).abs() < 1e-9);
/// ```
pub fn tilt_push_up(poses: &[GripperPose], up: &Vector3<f64>, steepness: f64, contact_back: f64) -> Vec<GripperPose> {
    tilt_up(poses, up, steepness)
        .into_iter()
        .zip(poses)
        .map(|(mut t, g)| {
            let (before, after) = (g.pose.rotation * Vector3::z(), t.pose.rotation * Vector3::z());
            let sin_turn = before.cross(&after).norm().min(1.0);
            t.pose.translation.vector -= before * (contact_back * sin_turn);
            t
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::geometry::pose_from_axis_angle;
    use rpx_core::hand::Handedness;

    #[test]
    fn a_push_ends_at_its_reach_at_its_working_height_and_pushes_on() {
        let at = |x: f64, y: f64, z: f64| GripperPose { pose: Pose::from_parts(Vector3::new(x, y, z).into(), UnitQuaternion::identity()), opening: 0.0 };
        // Up into view, along the door's arc to x = 0.64, a lift and a draw back, down out of view.
        let mut path = vec![at(0.38, 0.27, 0.02), at(0.40, 0.30, 0.19), at(0.43, 0.25, 0.165), at(0.50, 0.11, 0.165), at(0.60, 0.03, 0.165), at(0.64, 0.016, 0.165), at(0.62, 0.02, 0.17), at(0.54, 0.04, 0.21), at(0.53, 0.0, 0.05)];
        assert_eq!(keep_working_height(&mut path, &Vector3::z(), 0.03), (1, 1));
        assert_eq!(end_at_push_reach(&mut path), 2);
        assert_eq!(path.last().unwrap().pose.translation.vector, Vector3::new(0.64, 0.016, 0.165));
        // On along the direction from the last pose at least 5 cm back (x = 0.50; the one at
        // x = 0.60 is 4.2 cm back), level and with the gripper as it was.
        assert_eq!(push_through(&mut path, 0.05, 0.05), 0.05);
        let added = path.last().unwrap().pose.translation.vector - Vector3::new(0.64, 0.016, 0.165);
        let dir = Vector3::new(0.14, -0.094, 0.0).normalize();
        assert!((added - dir * 0.05).norm() < 1e-12, "{added:?}");
        assert!(path.iter().all(|g| g.pose.rotation == UnitQuaternion::identity() && g.opening == 0.0));
        // A path shorter than the span: nothing added.
        let mut short = vec![at(0.6, 0.0, 0.2), at(0.62, 0.0, 0.2)];
        assert_eq!(push_through(&mut short, 0.05, 0.05), 0.0);
        assert_eq!(short.len(), 2);
    }

    proptest::proptest! {
        /// Tilting keeps both fingertips (they lie on the closing axis it turns about), never
        /// lowers the gripper's body, and leaves the approach at least as steep as asked where
        /// a turn about that axis can make it so.
        #[test]
        fn a_tilt_keeps_the_fingertips_and_steepens_the_approach(ax in -1.0f64..1.0, ay in -1.0f64..1.0, az in -1.0f64..1.0, deg in 0.0f64..60.0, x in -0.5f64..0.5, z in -0.2f64..0.4) {
            let axis = Vector3::new(ax, ay, az);
            proptest::prop_assume!(axis.norm() > 0.1);
            let rot = UnitQuaternion::from_scaled_axis(axis.normalize() * 2.0 * axis.norm());
            let g = GripperPose { pose: Pose::from_parts(Translation3::new(x, 0.1, z), rot), opening: 0.7 };
            let up = Vector3::z();
            let t = tilt_up(&[g], &up, deg.to_radians())[0];
            for side in [-1.0, 1.0] {
                let tip = Point3::new(0.0, side * STROKE_M / 2.0, 0.0);
                proptest::prop_assert!((t.pose * tip - g.pose * tip).norm() < 1e-9);
            }
            let steep = |p: &GripperPose| -(p.pose.rotation * Vector3::z()).z;
            let body = Point3::new(0.0, 0.0, -0.15);
            proptest::prop_assert!((t.pose * body).z >= (g.pose * body).z - 1e-9, "the body does not drop");
            let (x_up, z_up) = ((rot * Vector3::x()).z, (rot * Vector3::z()).z);
            let reachable = x_up.hypot(z_up) >= deg.to_radians().sin();
            if reachable && x_up.abs() > 1e-6 {
                proptest::prop_assert!(steep(&t) >= deg.to_radians().sin() - 1e-9, "{} < {}", steep(&t), deg.to_radians().sin());
            }
            if steep(&g) >= deg.to_radians().sin() {
                proptest::prop_assert_eq!(t.pose, g.pose);
            }
            proptest::prop_assert_eq!(t.opening, g.opening);
        }
    }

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

    /// A right hand wrapped round a vertical can of radius 33 mm at the origin (palm on its −y
    /// side, fingers along +x curled round to +y), moved by `t`; `curl` 0 opens the fingers
    /// straight along +x.
    fn wrapped_hand(t: &Pose, curl: bool) -> HandPose {
        let mut h = HandPose::new(rpx_core::hand::Handedness::Right);
        let mut set = |j: HandJoint, p: [f64; 3]| {
            let q = t * Point3::new(p[0], p[1], p[2]);
            h.joints[j.index()] = [q.x as f32, q.y as f32, q.z as f32];
        };
        use HandJoint::*;
        set(Wrist, [-0.10, -0.043, 0.0]);
        for (mcp, pip, dip, tip, z) in [(IndexMcp, IndexPip, IndexDip, IndexTip, 0.03), (MiddleMcp, MiddlePip, MiddleDip, MiddleTip, 0.01), (RingMcp, RingPip, RingDip, RingTip, -0.01), (PinkyMcp, PinkyPip, PinkyDip, PinkyTip, -0.03)] {
            set(mcp, [-0.01, -0.043, z]);
            if curl {
                set(pip, [0.035, -0.02, z]);
                set(dip, [0.045, 0.015, z]);
                set(tip, [0.02, 0.045, z]);
            } else {
                set(pip, [0.035, -0.043, z]);
                set(dip, [0.06, -0.043, z]);
                set(tip, [0.08, -0.043, z]);
            }
        }
        set(ThumbCmc, [-0.08, -0.03, 0.03]);
        set(ThumbMcp, [-0.05, -0.03, 0.05]);
        set(ThumbIp, [-0.03, -0.02, 0.07]);
        set(ThumbTip, [-0.01, -0.01, 0.075]);
        h
    }

    #[test]
    fn a_hand_wrapped_round_a_can_closes_the_jaws_across_it() {
        let params = GripperParams { approach_offset: 0.0, wrap_grasps: true, ..GripperParams::default() };
        for (k, t) in [Pose::identity(), Pose::from_parts(Translation3::new(0.6, -0.1, 0.05), UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1))].into_iter().enumerate() {
            let can_axis = t.rotation * Vector3::z();
            let can_centre = t * Point3::origin();
            assert!(is_wrap(&wrapped_hand(&t, true)) && !is_wrap(&wrapped_hand(&t, false)), "case {k}");
            // Reach with open fingers, hold for four poses, let go.
            let hands: Vec<HandPose> = [false, false, true, true, true, true, false].iter().map(|&c| wrapped_hand(&t, c)).collect();
            let g = hands_to_gripper(&hands, Interaction::Grasp, &params).unwrap();
            let openings: Vec<f64> = g.iter().map(|p| p.opening).collect();
            assert_eq!(openings, vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], "case {k}");
            let hold = g[3].pose;
            let off_axis = (hold * Point3::origin() - can_centre).cross(&can_axis).norm();
            assert!(off_axis < 0.015, "case {k}: grip site {off_axis:.4} m from the can's axis");
            // Jaws close across the can and approach it from the side, not along its axis.
            assert!((hold.rotation * Vector3::y()).dot(&can_axis).abs() < 0.2, "case {k}");
            assert!((hold.rotation * Vector3::z()).dot(&can_axis).abs() < 0.2, "case {k}");
            // Before the hold the gripper waits, open, at the hold's first pose.
            assert!(pose_distance(&g[0].pose, &g[2].pose).0 < 1e-9 && pose_distance(&g[0].pose, &g[2].pose).1 < 1e-9, "case {k}");
        }
        // Off by default: the paper's mapping.
        let hands: Vec<HandPose> = (0..5).map(|_| wrapped_hand(&Pose::identity(), true)).collect();
        let paper = hands_to_gripper(&hands, Interaction::Grasp, &GripperParams::default()).unwrap();
        assert!(paper.iter().all(|g| g.opening > 0.0));
        // The paper's pinch mapping (tips apart on the jaws' axis) is not mistaken for a wrap.
        let pinch = synthetic_hand(&Pose::identity(), 0.05);
        assert!(!is_wrap(&pinch));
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
    fn a_grasp_ends_at_the_top_of_its_lift() {
        let at = |z: f64, opening: f64| GripperPose { pose: Pose::translation(0.6, 0.0, z), opening };
        // Approach high, close low, lift, then carry away and down.
        let mut p = vec![at(0.3, 1.0), at(0.05, 1.0), at(0.05, 0.0), at(0.12, 0.0), at(0.18, 0.0), at(0.10, 0.0), at(0.01, 0.0)];
        assert_eq!(end_at_lift_apex(&mut p, &Vector3::z()), 2);
        assert_eq!(p.len(), 5);
        assert!((p[4].pose.translation.z - 0.18).abs() < 1e-12);
        // Never closed: untouched.
        let mut open = vec![at(0.3, 1.0), at(0.05, 1.0)];
        assert_eq!(end_at_lift_apex(&mut open, &Vector3::z()), 0);
    }

    #[test]
    fn a_slanted_grasp_is_levelled_about_its_approach() {
        // Approach 40° down along +x, the closing axis slanted 15° out of level.
        let approach = Vector3::new(40f64.to_radians().cos(), 0.0, -40f64.to_radians().sin());
        let level = Vector3::y();
        let slant = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(approach), 15f64.to_radians()) * level;
        let frame = |y: Vector3<f64>, z: Vector3<f64>| UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[y.cross(&z), y, z])));
        let g = |opening: f64| GripperPose { pose: Pose::from_parts(Translation3::new(0.5, 0.1, 0.1), frame(slant, approach)), opening };
        let mut p = vec![g(1.0), g(0.0), g(0.0)];
        let turn = level_jaws(&mut p, &Vector3::z(), 30f64.to_radians()).unwrap();
        assert!((turn.abs() - 15f64.to_radians()).abs() < 1e-9, "{turn}");
        for q in &p {
            assert!((q.pose.rotation * Vector3::y()).z.abs() < 1e-9 && ((q.pose.rotation * Vector3::z()) - approach).norm() < 1e-9);
            assert_eq!(q.pose.translation, g(0.0).pose.translation);
        }
        // A larger turn than the limit asks, or an approach straight down: left as it is.
        let mut steep = vec![g(0.0)];
        assert_eq!(level_jaws(&mut steep, &Vector3::z(), 10f64.to_radians()), None);
        let mut down = vec![GripperPose { pose: Pose::from_parts(Translation3::identity(), frame(slant, -Vector3::z())), opening: 0.0 }];
        assert_eq!(level_jaws(&mut down, &Vector3::z(), 30f64.to_radians()), None);
    }

    #[test]
    fn a_grasp_is_approached_straight_along_its_axis() {
        // A reach that sweeps in sideways, then closes at the origin pointing down (+z of the
        // gripper = −z of the world) and lifts.
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let at = |x: f64, z: f64, opening: f64| GripperPose { pose: Pose::from_parts(Translation3::new(x, 0.0, z), down), opening };
        let mut p = vec![at(-0.2, 0.0, 1.0), at(-0.1, 0.01, 1.0), at(-0.02, 0.0, 1.0), at(0.0, 0.0, 0.0), at(0.0, 0.1, 0.0)];
        assert_eq!(approach_along_axis(&mut p, 0.08, &Vector3::z()), 3);
        let z: Vec<f64> = p.iter().map(|g| g.pose.translation.z).collect();
        let x: Vec<f64> = p.iter().map(|g| g.pose.translation.x).collect();
        assert_eq!(p.iter().map(|g| g.opening).collect::<Vec<_>>(), vec![1.0, 1.0, 0.0, 0.0]);
        assert!((z[0] - 0.08).abs() < 1e-12 && z[1].abs() < 1e-12 && x[..3].iter().all(|x| x.abs() < 1e-12), "{x:?} {z:?}");
        // Never closed: left whole.
        let mut open = vec![at(0.0, 0.0, 1.0), at(0.1, 0.0, 1.0)];
        assert_eq!(approach_along_axis(&mut open, 0.08, &Vector3::z()), 0);
        assert_eq!(open.len(), 2);
        // The closing axis tilted 14° out of level, the approach 40° down: the approach keeps
        // each jaw's sideways place (no part along the level closing direction).
        let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -50f64.to_radians()) * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI);
        let tilt = r * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 14f64.to_radians());
        let mut tilted = vec![GripperPose { pose: Pose::from_parts(Translation3::identity(), tilt), opening: 0.0 }];
        approach_along_axis(&mut tilted, 0.08, &Vector3::z());
        let back = tilted[0].pose.translation.vector;
        let level_closing = { let c = tilt * Vector3::y(); (c - Vector3::z() * c.z).normalize() };
        assert!((back.norm() - 0.08).abs() < 1e-9 && back.dot(&level_closing).abs() < 1e-9, "{back:?}");
        assert!(back.z > 0.0, "from above: {back:?}");
    }

    #[test]
    fn the_palm_centre_lies_between_the_wrist_and_the_knuckles() {
        let mut h = HandPose::new(Handedness::Right);
        let mut set = |j: HandJoint, p: [f32; 3]| h.joints[j.index()] = p;
        set(HandJoint::Wrist, [0.0, 0.0, 0.0]);
        set(HandJoint::IndexMcp, [0.09, 0.03, 0.0]);
        set(HandJoint::MiddleMcp, [0.095, 0.01, 0.0]);
        set(HandJoint::RingMcp, [0.09, -0.01, 0.0]);
        set(HandJoint::PinkyMcp, [0.08, -0.03, 0.0]);
        // Fingertips far out must not move it.
        set(HandJoint::IndexTip, [0.18, 0.03, 0.0]);
        let c = palm_centre(&h);
        assert!((c - Point3::new(0.044375, 0.0, 0.0)).norm() < 1e-6, "{c}");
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
