//! Safety checks before any motion. A plan passes only if every waypoint has an IK solution,
//! every joint is inside its URDF limits, the grip site is inside the workspace box, the gripper
//! and arm links stay `table_margin` above the table plane, no joint jumps more than
//! `max_joint_step` between waypoints, and the timed trajectory keeps every joint within its
//! speed and acceleration limits. The first violation is returned as an error naming the
//! waypoint (or time) and the limit; nothing may move after an error.
//!
//! The table check tests the arm links' volumes and the gripper's points: the lowest point of
//! every arm link's URDF collision primitive (spheres and cylinders, [`Sawyer::collisions`]; the
//! same shapes as rpx-sim's Sawyer), the flange and wrist joints (j4–j6), the grip site and the
//! two fingertips at the gripper's widest opening. The gripper's points keep `table_margin`,
//! which must cover the fingers' radii; the arm's links and joint origins keep `link_margin`
//! (5 mm): their collision primitives already bound the links' volumes, and a grasp from the
//! side holds the wrist low (its 2 cm refused can grasps whose link 5 sphere cleared the table
//! by 1.4–1.9 cm, `make eval-quick` at 59f2751).
//!
//! ```
//! use rpx_core::geometry::Plane;
//! use rpx_executor::safety::{check_path, SafetyLimits};
//! use rpx_executor::plan::{IkParams, Planner};
//! use rpx_executor::sawyer::Sawyer;
//! let arm = Sawyer::load_default().unwrap();
//! let limits = SafetyLimits::sawyer(Plane::horizontal(-0.60));
//! let q0 = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
//! let path = Planner::new(&arm, IkParams::default()).solve_path(&[arm.forward(&q0)], &q0);
//! assert!(check_path(&arm, &path, &q0, &limits).is_ok());
//! ```

use crate::gripper::STROKE_M;
use crate::plan::{JointPath, TimedTrajectory, TimingLimits};
use crate::sawyer::{Joints, Sawyer, ARM_JOINTS, DOF};
use nalgebra::{Point3, Vector3};
use rpx_core::geometry::{Plane, Pose};

/// The limits a plan must respect (base frame of the robot).
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyLimits {
    /// Lower corner of the box the grip site must stay in, metres.
    pub workspace_min: [f64; 3],
    /// Upper corner.
    pub workspace_max: [f64; 3],
    /// The table top, normal pointing up (away from the table).
    pub table: Plane,
    /// Clearance the gripper's points (grip site, fingertips) keep above the table, metres.
    pub table_margin: f64,
    /// Clearance the arm's links (their collision primitives) and joint origins keep, metres.
    pub link_margin: f64,
    /// Largest change of any joint between consecutive waypoints, radians.
    pub max_joint_step: f64,
    /// Keep joints this far inside the URDF limits, radians.
    pub joint_margin: f64,
}

impl SafetyLimits {
    /// Defaults for a Sawyer at a table: a box in front of the robot within its reach
    /// (x −0.15–1.1 m, y ±0.9 m, z −0.5–0.9 m), 2 cm table clearance for the gripper and 5 mm
    /// for the links, 0.5 rad per waypoint.
    /// The box reaches 30 cm behind the base's y–z plane because rpx-sim's ready pose holds the
    /// grip site at x ≈ 0 (y ≈ −0.5 m) and the joint-space move out of it swings the wrist
    /// behind the base by up to ~25 cm: a box starting at x = 0 refused the robot's own moves.
    pub fn sawyer(table: Plane) -> Self {
        Self {
            workspace_min: [-0.3, -0.9, -0.5],
            workspace_max: [1.1, 0.9, 0.9],
            table,
            table_margin: 0.02,
            link_margin: 0.005,
            max_joint_step: 0.5,
            joint_margin: 0.0,
        }
    }
}

/// A limit a plan violates.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SafetyViolation {
    #[error("plan is empty: nothing to check")]
    Empty,
    #[error("waypoint {waypoint}: IK failed: {reason}")]
    IkFailed { waypoint: usize, reason: String },
    #[error("waypoint {waypoint}: joint {joint} at {value:.4} rad is outside its limits [{lower:.4}, {upper:.4}]")]
    JointLimit { waypoint: usize, joint: &'static str, value: f64, lower: f64, upper: f64 },
    #[error("waypoint {waypoint}: grip site at ({:.3}, {:.3}, {:.3}) m is outside the workspace box [{:?} .. {:?}]", .position[0], .position[1], .position[2], .min, .max)]
    Workspace { waypoint: usize, position: [f64; 3], min: [f64; 3], max: [f64; 3] },
    #[error("waypoint {waypoint}: {point} is {height:.3} m above the table plane, below the {margin:.3} m margin")]
    Table { waypoint: usize, point: String, height: f64, margin: f64 },
    #[error("waypoint {waypoint}: joint {joint} jumps {jump:.3} rad from the previous waypoint (limit {limit:.3} rad)")]
    JointJump { waypoint: usize, joint: &'static str, jump: f64, limit: f64 },
    #[error("segment {segment} (t = {time:.3} s): joint {joint} speed {value:.3} rad/s exceeds {limit:.3} rad/s")]
    Velocity { segment: usize, time: f64, joint: &'static str, value: f64, limit: f64 },
    #[error("segment {segment} (t = {time:.3} s): joint {joint} acceleration {value:.3} rad/s² exceeds {limit:.3} rad/s²")]
    Acceleration { segment: usize, time: f64, joint: &'static str, value: f64, limit: f64 },
}

/// The points checked against the table (upward unit normal `up`) at configuration `q`, with
/// names: the wrist joints, the grip site and fingertips, and the lowest point of every arm
/// link's collision primitive from the URDF (link 5's sphere reaches 16 cm from the right_j5
/// frame; its origin alone let the link touch the table).
fn table_points(robot: &Sawyer, q: &Joints, up: &Vector3<f64>) -> Vec<(String, Point3<f64>)> {
    let frames = robot.frames(q);
    let poses: Vec<Pose> = frames.iter().map(|(_, p)| *p).collect();
    let mut out: Vec<(String, Point3<f64>)> =
        link_lowest_points(robot, &poses, up).into_iter().map(|(c, p)| (format!("{} collision {}", c.link, c.shape.name()), p)).collect();
    for (name, pose) in &frames {
        match name.as_str() {
            "right_j4" | "right_j5" | "right_j6" | "right_hand" => out.push((name.clone(), Point3::from(pose.translation.vector))),
            "grip_site" => {
                out.push(("grip site".to_string(), Point3::from(pose.translation.vector)));
                // Fingertips at full opening, along the closing axis (y).
                out.push(("fingertip +y".to_string(), pose * Point3::new(0.0, STROKE_M / 2.0, 0.0)));
                out.push(("fingertip -y".to_string(), pose * Point3::new(0.0, -STROKE_M / 2.0, 0.0)));
            }
            _ => {}
        }
    }
    out
}

/// Height above `table` of each arm link's lowest point (the lowest point of its collision
/// primitive: the volumes [`check_configuration`] holds to `link_margin`), metres, in
/// [`Sawyer::collisions`] order. IK keeps them up with null-space motion
/// ([`crate::plan::Planner::with_clearance`]).
pub fn link_heights(robot: &Sawyer, q: &Joints, table: &Plane) -> Vec<f64> {
    link_lowest_points(robot, &robot.frame_poses(q), &table.normal.into_inner()).into_iter().map(|(_, p)| table.signed_distance(&p)).collect()
}

/// The lowest point along `-up` of every arm link's collision primitive, from the chain's node
/// poses ([`Sawyer::frame_poses`]).
fn link_lowest_points<'a>(robot: &'a Sawyer, poses: &[Pose], up: &Vector3<f64>) -> Vec<(&'a crate::sawyer::LinkCollision, Point3<f64>)> {
    robot
        .collision_poses(poses)
        .into_iter()
        .map(|(c, pose)| {
            let down = pose.rotation.inverse() * -up;
            (c, Point3::from(pose.translation.vector) - up * c.shape.reach(&down))
        })
        .collect()
}

/// The gripper's points among [`table_points`] (the rest are the arm's links and joints).
fn is_gripper_point(name: &str) -> bool {
    name == "grip site" || name.starts_with("fingertip")
}

/// Check one configuration as waypoint `waypoint` (limits, workspace, table).
pub fn check_configuration(robot: &Sawyer, waypoint: usize, q: &Joints, limits: &SafetyLimits) -> Result<(), SafetyViolation> {
    for (j, (v, l)) in q.iter().zip(robot.limits()).enumerate() {
        let (lower, upper) = (l.lower + limits.joint_margin, l.upper - limits.joint_margin);
        if !v.is_finite() || *v < lower || *v > upper {
            return Err(SafetyViolation::JointLimit { waypoint, joint: ARM_JOINTS[j], value: *v, lower, upper });
        }
    }
    let site = robot.forward(q).translation.vector;
    let inside = (0..3).all(|i| site[i] >= limits.workspace_min[i] && site[i] <= limits.workspace_max[i]);
    if !inside {
        return Err(SafetyViolation::Workspace { waypoint, position: [site.x, site.y, site.z], min: limits.workspace_min, max: limits.workspace_max });
    }
    for (point, p) in table_points(robot, q, &limits.table.normal.into_inner()) {
        let height = limits.table.signed_distance(&p);
        let margin = if is_gripper_point(&point) { limits.table_margin } else { limits.link_margin };
        if height < margin {
            return Err(SafetyViolation::Table { waypoint, point, height, margin });
        }
    }
    Ok(())
}

/// Check an IK'd path, starting from the robot's current configuration `start` (waypoint 0's
/// jump is measured from it). Returns the joint configurations when everything passes.
pub fn check_path(robot: &Sawyer, path: &JointPath, start: &Joints, limits: &SafetyLimits) -> Result<Vec<Joints>, SafetyViolation> {
    if path.solutions.is_empty() {
        return Err(SafetyViolation::Empty);
    }
    let mut prev = *start;
    let mut out = Vec::with_capacity(path.solutions.len());
    for (waypoint, s) in path.solutions.iter().enumerate() {
        let q = s.as_ref().map_err(|e| SafetyViolation::IkFailed { waypoint, reason: e.to_string() })?;
        check_configuration(robot, waypoint, q, limits)?;
        for j in 0..DOF {
            let jump = (q[j] - prev[j]).abs();
            if jump > limits.max_joint_step {
                return Err(SafetyViolation::JointJump { waypoint, joint: ARM_JOINTS[j], jump, limit: limits.max_joint_step });
            }
        }
        prev = *q;
        out.push(*q);
    }
    Ok(out)
}

/// Check a timed trajectory against speed and acceleration limits (exact spline peaks).
pub fn check_timing(traj: &TimedTrajectory, timing: &TimingLimits) -> Result<(), SafetyViolation> {
    // Small relative slack: the timing itself targets the limits exactly.
    const SLACK: f64 = 1.0 + 1e-6;
    for k in 0..traj.times.len().saturating_sub(1) {
        let one = TimedTrajectory {
            times: traj.times[k..k + 2].to_vec(),
            positions: traj.positions[k..k + 2].to_vec(),
            velocities: traj.velocities[k..k + 2].to_vec(),
        };
        let (v, a) = one.peaks();
        for j in 0..DOF {
            if !(v[j] <= timing.velocity[j] * SLACK) {
                return Err(SafetyViolation::Velocity { segment: k, time: traj.times[k], joint: ARM_JOINTS[j], value: v[j], limit: timing.velocity[j] });
            }
            if !(a[j] <= timing.acceleration[j] * SLACK) {
                return Err(SafetyViolation::Acceleration { segment: k, time: traj.times[k], joint: ARM_JOINTS[j], value: a[j], limit: timing.acceleration[j] });
            }
        }
    }
    Ok(())
}

/// How far closed 2F-85 fingertips reach past the grip site along its approach axis, metres
/// (rpx-sim's oracles: the closed fingertips are 18 mm past the TCP).
pub const CLOSED_FINGERTIP_REACH_M: f64 = 0.018;

/// Height above `table` of the lowest gripper point at pose `g`: the points [`check_path`]
/// tests (grip site, fingertips at the widest opening) and, when closed, the fingertips' reach.
pub fn lowest_gripper_height(g: &crate::gripper::GripperPose, table: &Plane) -> f64 {
    let p = &g.pose;
    let mut pts = vec![p * Point3::origin(), p * Point3::new(0.0, STROKE_M / 2.0, 0.0), p * Point3::new(0.0, -STROKE_M / 2.0, 0.0)];
    if g.is_closed() {
        pts.push(p * Point3::new(0.0, 0.0, CLOSED_FINGERTIP_REACH_M));
    }
    pts.iter().map(|q| table.signed_distance(q)).fold(f64::INFINITY, f64::min)
}

/// How a trajectory was moved onto the live table by [`fit_to_table`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableFit {
    /// Lowest gripper point above the table before the shift, metres.
    pub lowest_before_m: f64,
    /// Shift applied along the table normal (positive: up), metres.
    pub shift_m: f64,
    /// The shift needed was larger than the bound: nothing was moved.
    pub exceeded: bool,
}

/// Move a gripper trajectory along the table normal so that its lowest point (see
/// [`lowest_gripper_height`]) is `target` above the live table: up when it is lower (a
/// demonstration whose recovered hand went under the table — camera drift in stabilisation,
/// depth noise — would otherwise be refused by safety), and with `snap` also down when it is
/// higher (contact tasks such as wiping must touch the table). A shift larger than
/// `max_shift` is not applied (`exceeded`): the trajectory is too far off to be trusted, and
/// safety reports it.
///
/// ```
/// use rpx_core::geometry::{Plane, Pose};
/// use rpx_executor::{gripper::GripperPose, safety::{fit_to_table, lowest_gripper_height}};
/// let table = Plane::horizontal(-0.1);
/// let mut path = vec![GripperPose { pose: Pose::translation(0.6, 0.0, -0.15), opening: 1.0 }];
/// let fit = fit_to_table(&mut path, &table, 0.02, false, 0.12);
/// assert!((fit.shift_m - 0.07).abs() < 1e-9);
/// assert!((lowest_gripper_height(&path[0], &table) - 0.02).abs() < 1e-9);
/// ```
pub fn fit_to_table(poses: &mut [crate::gripper::GripperPose], table: &Plane, target: f64, snap: bool, max_shift: f64) -> TableFit {
    let lowest = poses.iter().map(|g| lowest_gripper_height(g, table)).fold(f64::INFINITY, f64::min);
    if !lowest.is_finite() {
        return TableFit { lowest_before_m: lowest, shift_m: 0.0, exceeded: false };
    }
    let shift = if lowest < target || snap { target - lowest } else { 0.0 };
    if shift.abs() > max_shift {
        return TableFit { lowest_before_m: lowest, shift_m: 0.0, exceeded: true };
    }
    let v = table.normal.into_inner() * shift;
    for g in poses.iter_mut() {
        g.pose.translation.vector += v;
    }
    TableFit { lowest_before_m: lowest, shift_m: shift, exceeded: false }
}

/// Drop the leading and trailing poses whose lowest gripper point ([`lowest_gripper_height`]) is
/// more than `tolerance` under `table`, and return how many went from the start and the end. In
/// a clip from a person's chest camera the hand enters and leaves the view from below the
/// table's edge (clips start where the hand appears): a path no arm over the table can follow,
/// and not part of the task; the robot's own approach replaces it. Poses in between are kept as
/// they are, and a trajectory that is under the table throughout is left whole for
/// [`fit_to_table`] and the safety check to judge.
///
/// ```
/// use rpx_core::geometry::{Plane, Pose};
/// use rpx_executor::{gripper::GripperPose, safety::trim_under_table};
/// let at = |z: f64| GripperPose { pose: Pose::translation(0.6, 0.0, z), opening: 1.0 };
/// let table = Plane::horizontal(0.0);
/// let mut path = vec![at(-0.15), at(-0.05), at(0.05), at(0.02), at(0.06), at(-0.12)];
/// assert_eq!(trim_under_table(&mut path, &table, 0.02), (2, 1));
/// assert_eq!(path.len(), 3);
/// ```
pub fn trim_under_table(poses: &mut Vec<crate::gripper::GripperPose>, table: &Plane, tolerance: f64) -> (usize, usize) {
    crate::gripper::keep_span(poses, |g| lowest_gripper_height(g, table) >= -tolerance)
}

/// Raise each pose whose lowest gripper point ([`lowest_gripper_height`]) is below `target`
/// above the table just enough to reach it (along the table normal); returns how many were
/// raised. After [`fit_to_table`], this is for trajectories whose shape, not just their height,
/// is off: a demonstration whose camera drifted during stabilisation sinks through the table as
/// the clip goes on, so no single shift puts it on the table; clamping keeps what is above and
/// lays what is below onto the table (for a wipe, that is the stroke along it).
pub fn clamp_to_table(poses: &mut [crate::gripper::GripperPose], table: &Plane, target: f64) -> usize {
    lay_onto(poses, table, target, |h| h < target)
}

/// Move each pose whose lowest gripper point's height `h` satisfies `pick` along the table
/// normal until that point is `target` above the table; returns how many moved.
fn lay_onto(poses: &mut [crate::gripper::GripperPose], table: &Plane, target: f64, pick: impl Fn(f64) -> bool) -> usize {
    let n = table.normal.into_inner();
    let mut moved = 0;
    for g in poses.iter_mut() {
        let h = lowest_gripper_height(g, table);
        if h.is_finite() && pick(h) {
            g.pose.translation.vector += n * (target - h);
            moved += 1;
        }
    }
    moved
}

/// Whether pose `g`'s lowest gripper point lies at `target` above the table (within 1 mm): on
/// it, after [`press_onto_table`] / [`clamp_to_table`].
pub fn lies_at(g: &crate::gripper::GripperPose, table: &Plane, target: f64) -> bool {
    (lowest_gripper_height(g, table) - target).abs() < 1e-3
}

/// The centroid of `points` projected onto the table and their principal axis in its plane
/// (unit; `None` for fewer than 2 points or no spread).
fn principal_axis_on(points: &[Vector3<f64>], table: &Plane) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if points.len() < 2 {
        return None;
    }
    let n = table.normal.into_inner();
    let flat: Vec<Vector3<f64>> = points.iter().map(|p| p - n * table.signed_distance(&Point3::from(*p))).collect();
    let centroid = flat.iter().sum::<Vector3<f64>>() / flat.len() as f64;
    let cov = flat.iter().fold(nalgebra::Matrix3::zeros(), |c, p| c + (p - centroid) * (p - centroid).transpose());
    let eig = cov.symmetric_eigen();
    let axis = eig.eigenvectors.column(eig.eigenvalues.imax()).into_owned();
    Some((centroid, (axis - n * n.dot(&axis)).try_normalize(1e-9)?))
}

/// Lay each pose whose lowest gripper point is less than `band` above `target` onto `target`
/// (along the table normal), and return how many moved. For wiping: the person's hand was on
/// the table through every stroke, but the recovered trajectory wobbles by the stabilisation
/// error (a centimetre or two), and [`fit_to_table`] puts only its lowest pose on the table —
/// the strokes would pass above the spot. Poses higher than the band (the approach and the
/// lift-off) keep their height.
pub fn press_onto_table(poses: &mut [crate::gripper::GripperPose], table: &Plane, target: f64, band: f64) -> usize {
    lay_onto(poses, table, target, |h| h > target && h < target + band)
}

/// Scrub: where the path lies on the table at `target` (wiping strokes after
/// [`press_onto_table`]), add a side-to-side sweep of ± `amplitude` across the strokes' main
/// direction (the principal axis of the contact points on the table), one sweep every
/// `wavelength` of path, resampled finely enough to follow it. A person wipes with a palm and
/// fingers some 15 cm long across each stroke; the closed 2F-85's fingertip pads are 2 cm wide,
/// so following the palm's path alone leaves stripes of the spot untouched.
pub fn scrub(poses: &[crate::gripper::GripperPose], table: &Plane, target: f64, amplitude: f64, wavelength: f64) -> Vec<crate::gripper::GripperPose> {
    let on_table = |g: &crate::gripper::GripperPose| lies_at(g, table, target);
    let contacts: Vec<nalgebra::Vector3<f64>> = poses.iter().filter(|g| on_table(g)).map(|g| g.pose.translation.vector).collect();
    if contacts.len() < 3 || amplitude <= 0.0 || wavelength <= 0.0 {
        return poses.to_vec();
    }
    let n = table.normal.into_inner();
    let Some((_, main)) = principal_axis_on(&contacts, table) else { return poses.to_vec() };
    let across = n.cross(&main);
    let step = wavelength / 8.0;
    let mut out = Vec::with_capacity(poses.len() * 2);
    let mut s = 0.0;
    let sweep = |g: crate::gripper::GripperPose, s: f64| {
        let mut g = g;
        g.pose.translation.vector += across * amplitude * (std::f64::consts::TAU * s / wavelength).sin();
        g
    };
    for (i, g) in poses.iter().enumerate() {
        if i > 0 && on_table(&poses[i - 1]) && on_table(g) {
            let a = &poses[i - 1];
            let d = (g.pose.translation.vector - a.pose.translation.vector).norm();
            let k = (d / step).ceil().max(1.0) as usize;
            for j in 1..k {
                let t = j as f64 / k as f64;
                out.push(sweep(crate::gripper::interpolate_gripper(a, g, t), s + d * t));
            }
            s += d;
            out.push(sweep(*g, s));
        } else {
            out.push(if on_table(g) { sweep(*g, s) } else { *g });
        }
    }
    out
}

/// The back-and-forth part of a wiping path (`palm`: the hand's palm per pose): from its first
/// to its last turn, where the motion in the table plane (over ± `window` poses) reverses, i.e.
/// turns by more than 120° while moving at least `min_move` per window. `None` with fewer than
/// two turns: no strokes. The hand's approach to the table and its lift-off lie outside: on the
/// full eval's wipes, with those poses kept, the footprint [`cover`] rasters was 38–42 cm long
/// instead of 22 cm: the palm slides along the table at its wiping height on the way in.
pub fn stroke_span(palm: &[Point3<f64>], table: &Plane, window: usize, min_move: f64) -> Option<(usize, usize)> {
    let n = table.normal.into_inner();
    let w = window.max(1);
    if palm.len() < 2 * w + 2 {
        return None;
    }
    let flat = |v: Vector3<f64>| v - n * n.dot(&v);
    // Motion over the window behind and ahead of each pose.
    let turns: Vec<usize> = (w..palm.len() - w)
        .filter(|&i| {
            let (back, ahead) = (flat(palm[i] - palm[i - w]), flat(palm[i + w] - palm[i]));
            back.norm() >= min_move && ahead.norm() >= min_move && back.dot(&ahead) < -0.5 * back.norm() * ahead.norm()
        })
        .collect();
    match (turns.first(), turns.last()) {
        // Neighbouring indices of one turn are one turn: two need some poses between them.
        (Some(&a), Some(&b)) if b > a + w => Some((a, b)),
        _ => None,
    }
}

/// How [`cover`] replaced a wipe's strokes: the raster's lines and the footprint's extent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coverage {
    pub lines: usize,
    /// Extent of the footprint along its long and its short axis, m.
    pub extent_m: [f64; 2],
}

/// Cover what the hand wiped: the on-table run of `poses` (wiping strokes after
/// [`press_onto_table`], lowest point at `target`) replaced by a back-and-forth raster, at the
/// run's height and first orientation, over the rectangle on the table that holds `footprint`
/// (the demonstrated hand's joints while it was on the table; fitted by its principal axes in
/// the table plane), lines along its long axis `pitch` apart, from the corner nearest the run's
/// first pose. The approach before the run and the lift-off after it are kept.
///
/// Why: a person wipes with palm and fingers, a patch about 9 × 17 cm; the closed 2F-85 touches
/// with two 2 cm pads. Following one point of the hand, even with [`scrub`]'s sweep, covers a
/// band about 7 cm wide: on the full eval's wipes whose fit was right it left the
/// 10 cm spot's far 2–5 cm with the contact at the palm's middle, and its near 3–4 cm with it
/// at the mean of the hand's joints. `None` (the caller keeps the strokes) when fewer than 3
/// poses lie on the table, the footprint has fewer than 3 points or is longer than `max_extent`
/// (a hand sliding across the table is not a wipe to raster).
pub fn cover(poses: &[crate::gripper::GripperPose], footprint: &[Point3<f64>], table: &Plane, target: f64, pitch: f64, max_extent: f64) -> Option<(Vec<crate::gripper::GripperPose>, Coverage)> {
    let on_table = |g: &crate::gripper::GripperPose| lies_at(g, table, target);
    let first = poses.iter().position(on_table)?;
    let last = poses.iter().rposition(on_table)?;
    if poses[first..=last].iter().filter(|g| on_table(g)).count() < 3 || footprint.len() < 3 || !(pitch > 0.0) {
        return None;
    }
    let n = table.normal.into_inner();
    let flat: Vec<Vector3<f64>> = footprint.iter().map(|p| p.coords - n * table.signed_distance(p)).collect();
    let (centroid, long) = principal_axis_on(&flat, table)?;
    let short = n.cross(&long);
    let span = |axis: &nalgebra::Vector3<f64>| flat.iter().map(|p| axis.dot(&(p - centroid))).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| (a.min(d), b.max(d)));
    let (l0, l1) = span(&long);
    let (s0, s1) = span(&short);
    if l1 - l0 > max_extent || s1 - s0 > max_extent {
        return None;
    }
    // Start at the corner nearest the run's first pose, so the approach ends where it begins.
    let start = poses[first].pose.translation.vector - centroid;
    let (l_from, l_to) = if long.dot(&start) <= (l0 + l1) / 2.0 { (l0, l1) } else { (l1, l0) };
    let (s_from, s_to) = if short.dot(&start) <= (s0 + s1) / 2.0 { (s0, s1) } else { (s1, s0) };
    let lines = (((s1 - s0) / pitch).ceil() as usize).max(1) + 1;
    // The grip site sits where the run's first pose has it above the table.
    let height = n * table.signed_distance(&Point3::from(poses[first].pose.translation.vector));
    let mut raster = Vec::with_capacity(2 * lines);
    for k in 0..lines {
        let s = s_from + (s_to - s_from) * k as f64 / (lines - 1).max(1) as f64;
        let (a, b) = if k % 2 == 0 { (l_from, l_to) } else { (l_to, l_from) };
        for l in [a, b] {
            let mut g = poses[first];
            // The centroid lies in the table plane (projected above): add the run's height.
            g.pose.translation.vector = centroid + long * l + short * s + height;
            raster.push(g);
        }
    }
    let mut out = poses[..first].to_vec();
    out.extend(raster);
    out.extend_from_slice(&poses[last + 1..]);
    Some((out, Coverage { lines, extent_m: [l1 - l0, s1 - s0] }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{time_parameterise, IkParams, Planner};
    use rpx_core::geometry::{interpolate_pose, Pose};

    const HOME: Joints = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];

    /// The arm with the grip site at (0.6, 0, 0.1) m pointing straight down (fingers' closing
    /// axis horizontal), and the configuration that reaches it.
    fn setup() -> (Sawyer, Joints, Pose) {
        let arm = Sawyer::load_default().unwrap();
        let down = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI);
        let start = Pose::from_parts(nalgebra::Translation3::new(0.6, 0.0, 0.1), down);
        let q = Planner::new(&arm, IkParams::default()).solve(&start, &HOME).unwrap();
        (arm, q, start)
    }

    /// Link 5's collision sphere reaches 16 cm from the right_j5 frame: a configuration whose
    /// sphere dips into the table is refused although every joint origin clears it.
    #[test]
    fn a_link_touching_the_table_is_rejected_by_its_collision_shape() {
        use rand::{Rng, SeedableRng};
        let arm = Sawyer::load_default().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let up = Vector3::z();
        let margin = 0.005;
        let found = (0..20_000).find_map(|_| {
            let q: Joints = std::array::from_fn(|j| rng.random_range(arm.limits()[j].lower..arm.limits()[j].upper));
            let points = table_points(&arm, &q, &up);
            let sphere = points.iter().find(|(n, _)| n == "right_l5 collision sphere")?.1.z;
            // The table 1 cm above the sphere's lowest point, and everything else 2 cm over it.
            let table = sphere + 0.01;
            points.iter().filter(|(n, _)| n != "right_l5 collision sphere").all(|(_, p)| p.z > table + margin + 0.02).then_some((q, table))
        });
        let (q, table_z) = found.expect("a configuration where link 5 is the arm's lowest part");
        let limits = SafetyLimits { table_margin: margin, link_margin: margin, ..SafetyLimits::sawyer(Plane::horizontal(table_z)) };
        let j5 = arm.frames(&q).into_iter().find(|(n, _)| n == "right_j5").unwrap().1.translation.z;
        assert!(j5 > table_z + margin, "right_j5's origin clears the table");
        match check_configuration(&arm, 3, &q, &limits) {
            Err(SafetyViolation::Table { waypoint: 3, point, height, .. }) => {
                assert_eq!(point, "right_l5 collision sphere");
                assert!((height + 0.01).abs() < 1e-9, "{height}");
            }
            other => panic!("expected the link 5 sphere on the table, got {other:?}"),
        }
    }

    /// The links keep `link_margin` (their collision shapes are volumes already), the gripper
    /// `table_margin`: link 5's sphere 1 cm over the table passes the defaults, and the same
    /// clearance fails once the links are held to the gripper's 2 cm.
    #[test]
    fn a_link_a_centimetre_over_the_table_passes_the_link_margin() {
        use rand::{Rng, SeedableRng};
        let arm = Sawyer::load_default().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let up = Vector3::z();
        let found = (0..20_000).find_map(|_| {
            let q: Joints = std::array::from_fn(|j| rng.random_range(arm.limits()[j].lower..arm.limits()[j].upper));
            let points = table_points(&arm, &q, &up);
            let sphere = points.iter().find(|(n, _)| n == "right_l5 collision sphere")?.1.z;
            let table = sphere - 0.01;
            points.iter().filter(|(n, _)| n != "right_l5 collision sphere").all(|(_, p)| p.z > table + 0.025).then_some((q, table))
        });
        let (q, table_z) = found.expect("a configuration where link 5 is the arm's lowest part");
        let defaults = SafetyLimits::sawyer(Plane::horizontal(table_z));
        assert_eq!((defaults.table_margin, defaults.link_margin), (0.02, 0.005));
        assert_eq!(check_configuration(&arm, 0, &q, &defaults), Ok(()));
        let strict = SafetyLimits { link_margin: 0.02, ..defaults };
        match check_configuration(&arm, 0, &q, &strict) {
            Err(SafetyViolation::Table { point, height, margin, .. }) => {
                assert_eq!(point, "right_l5 collision sphere");
                assert!((height - 0.01).abs() < 1e-9 && margin == 0.02, "{height} {margin}");
            }
            other => panic!("expected link 5 under the 2 cm margin, got {other:?}"),
        }
    }

    #[test]
    fn trajectory_through_the_table_is_rejected_at_its_waypoint() {
        let (arm, q0, start) = setup();
        // The table 10.5 cm below the grip site; a straight descent of 30 cm in 1 cm steps
        // passes through it. With a 2 cm margin, waypoint 9 (1.5 cm above) is the first too low.
        let table_z = start.translation.z - 0.105;
        let limits = SafetyLimits::sawyer(Plane::horizontal(table_z));
        let end = Pose::from_parts((start.translation.vector - nalgebra::Vector3::new(0.0, 0.0, 0.30)).into(), start.rotation);
        let targets: Vec<_> = (0..=30).map(|k| interpolate_pose(&start, &end, k as f64 / 30.0)).collect();
        let path = Planner::new(&arm, IkParams::default()).solve_path(&targets, &q0);
        assert!(path.solutions.iter().all(|s| s.is_ok()), "the descent itself is reachable");
        let err = check_path(&arm, &path, &q0, &limits).unwrap_err();
        let SafetyViolation::Table { waypoint, ref point, height, margin } = err else { panic!("expected a table violation, got {err}") };
        assert_eq!(waypoint, 9, "{err}");
        assert_eq!(point, "grip site");
        assert!((height - 0.015).abs() < 1e-3 && margin == 0.02, "{height}");
        let msg = err.to_string();
        assert!(msg.starts_with("waypoint 9: grip site is 0.015 m above the table plane"), "{msg}");
        // The same trajectory over a lower table is accepted.
        let low = SafetyLimits::sawyer(Plane::horizontal(table_z - 0.5));
        assert_eq!(check_path(&arm, &path, &q0, &low).unwrap().len(), 31);
    }

    #[test]
    fn other_limits_name_the_waypoint() {
        let (arm, q0, start) = setup();
        let limits = SafetyLimits::sawyer(Plane::horizontal(start.translation.z - 0.5));
        let ok = Planner::new(&arm, IkParams::default()).solve_path(&[start, start], &q0);
        // Joint limit.
        let mut bad = ok.clone();
        let mut q = *bad.solutions[1].as_ref().unwrap();
        q[1] = 2.5;
        bad.solutions[1] = Ok(q);
        let e = check_path(&arm, &bad, &q0, &limits).unwrap_err();
        assert!(matches!(e, SafetyViolation::JointLimit { waypoint: 1, joint: "right_j1", .. }), "{e}");
        // IK failure.
        let mut bad = ok.clone();
        bad.solutions[0] = Err(crate::plan::IkFailure::NotConverged { attempts: 1, position_error: 0.2, rotation_error: 0.1 });
        let e = check_path(&arm, &bad, &q0, &limits).unwrap_err();
        assert!(e.to_string().starts_with("waypoint 0: IK failed"), "{e}");
        // Joint jump.
        let mut bad = ok.clone();
        let mut q = q0;
        q[6] += if q[6] > 0.0 { -0.8 } else { 0.8 };
        bad.solutions[1] = Ok(q);
        let e = check_path(&arm, &bad, &q0, &limits).unwrap_err();
        assert!(matches!(e, SafetyViolation::JointJump { waypoint: 1, joint: "right_j6", .. }), "{e}");
        // Workspace box.
        let mut tight = limits.clone();
        tight.workspace_max[2] = start.translation.z - 0.01;
        let e = check_path(&arm, &ok, &q0, &tight).unwrap_err();
        assert!(matches!(e, SafetyViolation::Workspace { waypoint: 0, .. }), "{e}");
        assert!(matches!(check_path(&arm, &JointPath { targets: vec![], solutions: vec![] }, &q0, &limits), Err(SafetyViolation::Empty)));
    }

    #[test]
    fn timing_check_catches_speeding() {
        let arm = Sawyer::load_default().unwrap();
        let timing = TimingLimits::from_robot(&arm, 0.5, 1.0);
        let mut q1 = HOME;
        q1[0] += 1.0;
        let traj = time_parameterise(&[HOME, q1, HOME], &timing).unwrap();
        assert!(check_timing(&traj, &timing).is_ok());
        let mut fast = traj.clone();
        for t in fast.times.iter_mut() {
            *t *= 0.5;
        }
        let e = check_timing(&fast, &timing).unwrap_err();
        assert!(matches!(e, SafetyViolation::Velocity { segment: 0, joint: "right_j0", .. } | SafetyViolation::Acceleration { segment: 0, joint: "right_j0", .. }), "{e}");
    }

    #[test]
    fn trajectories_are_fitted_onto_the_table_within_a_bound() {
        use crate::gripper::GripperPose;
        let table = Plane::horizontal(-0.10);
        // A closed gripper pointing down: its fingertips reach 18 mm below the grip site.
        let down = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI);
        let at = |z: f64| GripperPose { pose: rpx_core::geometry::Pose::from_parts(nalgebra::Translation3::new(0.6, 0.0, z), down), opening: 0.0 };
        let low = vec![at(0.0), at(-0.15), at(-0.05)];
        assert!((lowest_gripper_height(&low[1], &table) - (-0.05 - 0.018)).abs() < 1e-9);
        // Raised so the lowest fingertip is 5 mm above the table; the shape is kept.
        let mut p = low.clone();
        let fit = fit_to_table(&mut p, &table, 0.005, false, 0.12);
        assert!(!fit.exceeded && (fit.shift_m - 0.073).abs() < 1e-9, "{fit:?}");
        assert!((lowest_gripper_height(&p[1], &table) - 0.005).abs() < 1e-9);
        assert!((p[0].pose.translation.z - p[1].pose.translation.z - 0.15).abs() < 1e-9);
        // High enough already: untouched unless snapped down onto the table.
        let mut high = vec![at(0.1)];
        assert_eq!(fit_to_table(&mut high, &table, 0.005, false, 0.12).shift_m, 0.0);
        let fit = fit_to_table(&mut high, &table, -0.0005, true, 0.12);
        assert!(fit.exceeded && fit.shift_m == 0.0 && (fit.lowest_before_m - 0.182).abs() < 1e-9, "{fit:?}");
        let mut near = vec![at(-0.05)];
        let fit = fit_to_table(&mut near, &table, -0.0005, true, 0.12);
        assert!((lowest_gripper_height(&near[0], &table) + 0.0005).abs() < 1e-9 && fit.shift_m < 0.0, "{fit:?}");
        // Too far under the table: not moved, flagged.
        let mut deep = vec![at(-0.5)];
        let fit = fit_to_table(&mut deep, &table, 0.005, false, 0.12);
        assert!(fit.exceeded && deep[0].pose.translation.z == -0.5);
    }

    #[test]
    fn poses_under_the_table_are_laid_onto_it() {
        use crate::gripper::GripperPose;
        let table = Plane::horizontal(-0.10);
        let at = |z: f64| GripperPose { pose: rpx_core::geometry::Pose::translation(0.6, 0.0, z), opening: 1.0 };
        // A drifting demonstration: it sinks 30 cm through the table.
        let mut p: Vec<GripperPose> = (0..7).map(|k| at(0.1 - 0.05 * k as f64)).collect();
        assert_eq!(clamp_to_table(&mut p, &table, 0.005), 3);
        for (k, g) in p.iter().enumerate() {
            let h = lowest_gripper_height(g, &table);
            let expected = (0.2 - 0.05 * k as f64).max(0.005);
            assert!((h - expected).abs() < 1e-9, "pose {k}: {h} vs {expected}");
        }
    }

    /// A palm that slides in along x, strokes ± 5 cm along y three times, and leaves: the
    /// strokes span from the first turn to the last.
    #[test]
    fn the_strokes_span_the_palms_turns_not_its_way_in_and_out() {
        let table = Plane::horizontal(0.0);
        let mut palm: Vec<Point3<f64>> = (0..10).map(|i| Point3::new(0.4 + 0.02 * i as f64, 0.0, 0.0)).collect();
        let way_in = palm.len();
        for stroke in 0..4 {
            let (a, b) = if stroke % 2 == 0 { (-0.05, 0.05) } else { (0.05, -0.05) };
            palm.extend((1..=10).map(|k| Point3::new(0.58, a + (b - a) * k as f64 / 10.0, 0.0)));
        }
        let strokes_end = palm.len();
        palm.extend((1..=10).map(|i| Point3::new(0.58 - 0.02 * i as f64, 0.05, 0.0)));
        let (a, b) = stroke_span(&palm, &table, 3, 0.01).expect("strokes");
        assert!(a >= way_in && a < way_in + 12, "first turn at {a} (strokes from {way_in})");
        assert!(b > strokes_end - 12 && b <= strokes_end + 1, "last turn at {b} (strokes end at {strokes_end})");
        // A palm that only slides, or stands still, has no strokes.
        let line: Vec<Point3<f64>> = (0..30).map(|i| Point3::new(0.01 * i as f64, 0.0, 0.0)).collect();
        assert_eq!(stroke_span(&line, &table, 3, 0.01), None);
        assert_eq!(stroke_span(&vec![Point3::origin(); 30], &table, 3, 0.01), None);
    }

    /// The strokes on the table become a raster over the footprint's rectangle: lines along its
    /// long axis, pitch apart, at the strokes' height, from the corner nearest where they began;
    /// the approach and the lift-off stay.
    #[test]
    fn covering_rasters_the_footprint_at_the_strokes_height() {
        let table = Plane::horizontal(0.0);
        let down = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI);
        let at = |x: f64, y: f64, z: f64| crate::gripper::GripperPose { pose: Pose::from_parts(nalgebra::Translation3::new(x, y, z + CLOSED_FINGERTIP_REACH_M), down), opening: 0.0 };
        let mut p = vec![at(0.5, -0.1, 0.1)];
        for y in [-0.05, 0.05, -0.05, 0.05] {
            p.push(at(0.6, y, -0.002));
        }
        p.push(at(0.6, 0.05, 0.1));
        // A footprint 20 cm along y, 9 cm along x, centred at (0.62, 0).
        let footprint: Vec<Point3<f64>> = (0..=20).flat_map(|i| (0..=9).map(move |j| Point3::new(0.575 + 0.01 * j as f64, -0.1 + 0.01 * i as f64, 0.01))).collect();
        let (out, c) = cover(&p, &footprint, &table, -0.002, 0.015, 0.3).expect("covered");
        assert!((c.extent_m[0] - 0.20).abs() < 1e-9 && (c.extent_m[1] - 0.09).abs() < 1e-9, "{c:?}");
        // ceil(9 / 1.5) + 1 = 7 lines, two ends each, between the kept approach and lift-off.
        assert_eq!(c.lines, 7);
        assert_eq!(out.len(), 2 + 2 * 7);
        assert_eq!((out[0], out[out.len() - 1]), (p[0], p[5]));
        let raster = &out[1..out.len() - 1];
        for g in raster {
            assert!((lowest_gripper_height(g, &table) + 0.002).abs() < 1e-9, "{g:?}");
            let t = g.pose.translation;
            assert!((0.575 - 1e-9..=0.665 + 1e-9).contains(&t.x) && (-0.1 - 1e-9..=0.1 + 1e-9).contains(&t.y), "{t:?}");
        }
        // Lines run along y, from the corner nearest the first stroke pose (0.6, -0.05): low y, low x.
        assert!((raster[0].pose.translation.y + 0.1).abs() < 1e-9 && (raster[0].pose.translation.x - 0.575).abs() < 1e-9, "{:?}", raster[0]);
        assert!((raster[1].pose.translation.y - 0.1).abs() < 1e-9 && (raster[1].pose.translation.x - 0.575).abs() < 1e-9);
        assert!((raster[2].pose.translation.x - 0.59).abs() < 1e-9);
        // Too large a footprint, or too few poses on the table: the strokes stay.
        assert!(cover(&p, &footprint, &table, -0.002, 0.015, 0.15).is_none());
        assert!(cover(&p[..2], &footprint, &table, -0.002, 0.015, 0.3).is_none());
    }

    #[test]
    fn scrubbing_sweeps_across_the_strokes_and_only_on_the_table() {
        let table = Plane::horizontal(0.0);
        let down = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI);
        let at = |x: f64, y: f64, z: f64| crate::gripper::GripperPose { pose: Pose::from_parts(nalgebra::Translation3::new(x, y, z + CLOSED_FINGERTIP_REACH_M), down), opening: 0.0 };
        // In the air, then three strokes back and forth along y on the table, then up.
        let mut p = vec![at(0.6, 0.0, 0.1)];
        for (k, y) in [-0.05, 0.05, -0.05, 0.05].iter().enumerate() {
            p.push(at(0.6 + 0.001 * k as f64, *y, -0.002));
        }
        p.push(at(0.6, 0.05, 0.1));
        assert_eq!(p.iter().filter(|g| (lowest_gripper_height(g, &table) + 0.002).abs() < 1e-3).count(), 4);
        let out = scrub(&p, &table, -0.002, 0.015, 0.03);
        // Resampled along the 30 cm of strokes at 3.75 mm.
        assert!(out.len() > 80, "{}", out.len());
        // Ends in the air untouched; the sweep is across the strokes (x), within the amplitude,
        // and reaches it; every scrubbed pose stays on the table.
        assert_eq!(out[0], p[0]);
        assert_eq!(out[out.len() - 1], p[5]);
        let xs: Vec<f64> = out[1..out.len() - 1].iter().map(|g| g.pose.translation.x - 0.6).collect();
        assert!(xs.iter().all(|x| x.abs() <= 0.015 + 0.004), "{xs:?}");
        assert!(xs.iter().any(|x| x.abs() > 0.013));
        for g in &out[1..out.len() - 1] {
            assert!((lowest_gripper_height(g, &table) + 0.002).abs() < 1e-6);
        }
    }

    #[test]
    fn strokes_near_the_table_are_pressed_onto_it_and_the_approach_is_not() {
        let table = Plane::horizontal(0.0);
        let down = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI);
        // Closed and pointing down: the lowest point is the fingertips, 18 mm past the site.
        let at = |z: f64| crate::gripper::GripperPose { pose: Pose::from_parts(nalgebra::Translation3::new(0.6, 0.0, z + CLOSED_FINGERTIP_REACH_M), down), opening: 0.0 };
        let mut p = vec![at(0.10), at(0.025), at(0.012), at(0.004), at(-0.003), at(0.05)];
        assert_eq!(press_onto_table(&mut p, &table, -0.002, 0.03), 3);
        let heights: Vec<f64> = p.iter().map(|g| lowest_gripper_height(g, &table)).collect();
        for (h, want) in heights.iter().zip([0.10, -0.002, -0.002, -0.002, -0.003, 0.05]) {
            assert!((h - want).abs() < 1e-9, "{heights:?}");
        }
    }
}
