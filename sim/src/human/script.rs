//! What the person does in one demo: the hand's keyframes (each relative to the torso, the world
//! or a moving part of the scene), the articulated parts' joint tracks, the object the hand
//! carries, and the wipe spot — one choreography per task, with speed, approach direction and
//! offsets drawn per demo.
//!
//! A keyframe anchored to a part (the box lid, the microwave door, the rack, the light button)
//! moves with it, so while the hand manipulates the part it stays in contact; a carried object
//! follows the hand rigidly from the moment the fingers close. Between keyframes the wrist and
//! the finger articulation follow minimum-jerk profiles.
use nalgebra::{Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::hand::{HandArticulation, HandSkeleton, PALM_HALF_THICKNESS, THUMB_PHALANGES};
use super::motion::{interpolate, min_jerk_between, BodyMotion};
use super::room::{FLOOR_Z, ROOM_HALF_Y, ROOM_X};
use crate::scene::TABLE_TOP_Z;
use crate::tasks::{TaskInstance, TaskKind};
use crate::SimError;

/// What a keyframe's pose is relative to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Anchor {
    Torso,
    World,
    /// A body of the model (id), at its current pose.
    Body(usize),
}

/// One hand keyframe: the wrist pose (hand frame in the anchor's frame) and the articulation.
#[derive(Debug, Clone)]
pub struct HandKey {
    pub t: f64,
    pub anchor: Anchor,
    pub pose: Isometry3<f64>,
    pub art: HandArticulation,
}

/// A scalar joint driven through keyframes (qpos address, (time, value) pairs).
#[derive(Debug, Clone)]
pub struct JointTrack {
    pub qadr: usize,
    pub keys: Vec<(f64, f64)>,
}

impl JointTrack {
    pub fn value(&self, t: f64) -> f64 {
        let k = &self.keys;
        if t <= k[0].0 {
            return k[0].1;
        }
        for w in k.windows(2) {
            if t <= w[1].0 {
                return w[0].1 + (w[1].1 - w[0].1) * min_jerk_between(t, w[0].0, w[1].0);
            }
        }
        k[k.len() - 1].1
    }
}

/// A free object the hand carries from `from` on: its pose is the wrist pose times `hand_to_obj`.
#[derive(Debug, Clone)]
pub struct Carry {
    pub from: f64,
    pub qadr: usize,
    pub hand_to_obj: Isometry3<f64>,
}

/// The world-frame facts about the scene a choreography needs (at the scene's initial state).
pub trait SceneFacts {
    /// Id and world pose of a body by name.
    fn body(&self, name: &str) -> Result<(usize, Isometry3<f64>), SimError>;
    /// World pose of a body with a (hinge or slide) joint set to a value.
    fn body_at(&self, name: &str, joint: &str, value: f64) -> Result<Isometry3<f64>, SimError>;
    /// Half sizes of a geom by name.
    fn geom_size(&self, name: &str) -> Result<[f64; 3], SimError>;
    /// Pose of a geom in its body's frame.
    fn geom_local(&self, name: &str) -> Result<Isometry3<f64>, SimError>;
    /// qpos address of a joint by name.
    fn qadr(&self, name: &str) -> Result<usize, SimError>;
}

/// One demo's full script.
#[derive(Debug, Clone)]
pub struct Script {
    pub body: BodyMotion,
    pub hand: Vec<HandKey>,
    pub joints: Vec<JointTrack>,
    pub carry: Option<Carry>,
    /// Wipe: the marker cells' world positions (the hand's palm erases them).
    pub wipe_cells: Vec<[f64; 3]>,
    pub duration: f64,
}

/// Roll of the palm from facing sideways towards facing down in a side grasp of a can or bottle
/// (rad), and the grip height as a fraction of the object's half height about its centre.
pub const ROLL_MIN: f64 = 0.25;
pub const ROLL_MAX: f64 = 0.6;
pub const GRIP_LOW: f64 = -0.35;
pub const GRIP_HIGH: f64 = 0.05;

/// A hand orientation from its finger direction `y` and a palm-normal hint `z`.
pub fn hand_frame(y: Vector3<f64>, z_hint: Vector3<f64>) -> UnitQuaternion<f64> {
    let y = y.normalize();
    let z = (z_hint - y * y.dot(&z_hint)).normalize();
    let x = y.cross(&z);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z])))
}

fn at(p: Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p), r)
}

/// Wrist pose placing the hand-frame point `local` at world point `target` with orientation `r`.
fn place(local: &Point3<f64>, target: &Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    at(target - r * local.coords, r)
}

/// The hand at rest (hanging beside the hip), in the torso frame.
pub fn rest_pose() -> Isometry3<f64> {
    at(Vector3::new(0.08, -0.24, -0.6), hand_frame(Vector3::new(0.15, 0.0, -1.0), Vector3::y()))
}

/// Demo timing and person-level parameters drawn up front (so the recording's length is known
/// before any model is built).
#[derive(Debug, Clone)]
pub struct Timing {
    pub walk: f64,
    pub settle: f64,
    pub reach: f64,
    pub approach: f64,
    pub close: f64,
    pub manipulate: f64,
    pub release: f64,
    pub retreat: f64,
    pub lower: f64,
    pub post: f64,
    pub walk_from: Point2<f64>,
}

impl Timing {
    pub fn sample(kind: TaskKind, rng: &mut ChaCha8Rng) -> Self {
        let k = rng.random_range(0.8..1.25); // this demo's speed
        let manipulate = match kind {
            TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone => rng.random_range(1.0..1.5),
            TaskKind::OpenBox | TaskKind::CloseMicrowave => rng.random_range(1.3..1.9),
            TaskKind::PushRack => rng.random_range(1.0..1.5),
            TaskKind::WipeMarker => rng.random_range(2.0..3.0),
            TaskKind::TurnOnLight => rng.random_range(0.7..1.0),
        };
        let d = rng.random_range(1.4..2.4);
        let ang = rng.random_range(2.3..4.0f64); // behind the person, to either side
        let walk_from = Point2::new(0.2 + d * ang.cos(), (d * ang.sin()).clamp(-ROOM_HALF_Y + 0.5, ROOM_HALF_Y - 0.5));
        let walk_from = Point2::new(walk_from.x.max(ROOM_X[0] + 0.5), walk_from.y);
        Timing {
            walk: d / rng.random_range(0.8..1.1) + 0.6,
            settle: rng.random_range(0.3..0.7),
            reach: rng.random_range(0.9..1.3) * k,
            approach: rng.random_range(0.45..0.7) * k,
            close: rng.random_range(0.3..0.45) * k,
            manipulate: manipulate * k,
            release: rng.random_range(0.25..0.4) * k,
            retreat: rng.random_range(0.35..0.5) * k,
            lower: rng.random_range(0.9..1.3) * k,
            post: rng.random_range(1.0..1.6),
            walk_from,
        }
    }

    pub fn total(&self) -> f64 {
        self.walk + self.settle + self.reach + self.approach + self.close + self.manipulate + self.release + self.retreat + self.lower + self.post
    }
}

/// The person (constant through a recording).
#[derive(Debug, Clone)]
pub struct Person {
    pub skeleton: HandSkeleton,
    pub chest_height: f64,
    pub camera_pitch: f64,
    pub step_hz: f64,
}

/// Build the demo's script from the task's scene.
pub fn plan(task: &TaskInstance, facts: &dyn SceneFacts, person: &Person, timing: &Timing, rng: &mut ChaCha8Rng) -> Result<Script, SimError> {
    let z0 = TABLE_TOP_Z;
    let [ox, oy] = task.xy;
    // The point the hand works at: the object, or for the microwave the push point on its open
    // door (the door swings out towards the person).
    let work = match task.kind {
        TaskKind::CloseMicrowave => {
            let door = facts.body_at("microwave_door", "microwave_hinge", -task.initial_joint)?;
            let p = door * Point3::new(-0.01, -0.30, 0.0);
            Point2::new(p.x, p.y)
        }
        _ => Point2::new(ox, oy),
    };
    // Where the person stands: close to the table, a little left of the work point so the right
    // hand reaches it; further back from the microwave, whose open door sticks out.
    let (sx, sy) = match task.kind {
        TaskKind::CloseMicrowave => (0.08 + rng.random_range(0.0..0.04), work.y + 0.05 + rng.random_range(-0.03..0.03)),
        _ => (0.26 + rng.random_range(0.0..0.04), work.y + 0.10 + rng.random_range(-0.05..0.05)),
    };
    let stand = Point2::new(sx, sy);
    let facing = (work.y - sy).atan2(work.x - sx) + rng.random_range(-0.12..0.12);
    let beta: f64 = rng.random_range(-0.35..0.35); // approach direction
    let t = timing;
    let t_reach = t.walk + t.settle;
    let t_pre = t_reach + t.reach;
    let t_contact = t_pre + t.approach;
    let t_closed = t_contact + t.close;
    let t_done = t_closed + t.manipulate;
    let t_released = t_done + t.release;
    let t_retreated = t_released + t.retreat;
    let t_rest = t_retreated + t.lower;
    let duration = t.total();
    // Reach direction from the right shoulder to the object, turned by the approach angle.
    let shoulder_xy = Vector3::new(sx, sy - 0.19, 0.0);
    let to_obj = Vector3::new(work.x, work.y, 0.0) - shoulder_xy;
    let reach_dist = to_obj.norm();
    let a = UnitQuaternion::from_euler_angles(0.0, 0.0, beta) * to_obj.normalize();
    let up = Vector3::z();
    let left = up.cross(&a);
    let s = &person.skeleton;
    let open = HandArticulation::open();
    let mut joints = Vec::new();
    let mut carry = None;
    let mut wipe_cells = Vec::new();
    let pre_back = rng.random_range(0.06..0.10);
    let pre_up = rng.random_range(0.02..0.06);
    // (pre-contact, contact) keys and the manipulation keys after the closed contact.
    let palm = Point3::new(-0.004 * s.scale(), 0.05 * s.scale(), PALM_HALF_THICKNESS + 0.002);
    let mut keys: Vec<HandKey> = Vec::new();
    let k = |t: f64, anchor: Anchor, pose: Isometry3<f64>, art: HandArticulation| HandKey { t, anchor, pose, art };
    match task.kind {
        TaskKind::GraspCan | TaskKind::GraspBeer => {
            let name = task.object_body();
            let (_, obj) = facts.body(name)?;
            let size = facts.geom_size(&format!("{name}_geom"))?;
            let (r, h) = (size[0], size[1]);
            let c = obj.translation.vector;
            // Side grasp: fingers along the reach and curled round the far side, palm towards
            // the can, the thumb opposed round the near side (a cylindrical grip held with the
            // fingers: thumb and index tips straddle the can), the palm rolled down a little
            // (the hand comes from above the table).
            let y = (a - up * 0.15).normalize();
            let roll: f64 = rng.random_range(ROLL_MIN..ROLL_MAX);
            let rot = hand_frame(y, left * roll.cos() - up * roll.sin());
            let gh = rng.random_range(GRIP_LOW..GRIP_HIGH) * h;
            // The rolled palm meets the upright can at a slant: its edge must still clear it.
            let off = (PALM_HALF_THICKNESS + 0.004 + r) / roll.cos() + 0.035 * roll.tan();
            let hand_axis = rot.inverse() * (obj.rotation * Vector3::z());
            // Reached for with the hand wide open, the thumb opposed, wider than the can (a
            // person's grip aperture peaks a few centimetres over the object's size); the fingers
            // close round it, then the thumb comes to rest across from the index tip. A hand too
            // small for the thumb to reach round holds the can further out along its fingers.
            let wide = HandArticulation { mcp: [-0.15; 4], pip: [0.0; 4], thumb_opposition: 1.0, thumb_flex: 0.6 };
            let grip = |out: f64| {
                let axis_local = Point3::new(0.0, 0.11 * s.scale() + out, off);
                let grasp = place(&axis_local, &(c + up * gh), rot);
                let centre = grasp.inverse() * Point3::from(c);
                let sdf = move |p: &Point3<f64>| cylinder_distance(&(p - centre), &hand_axis, r, h);
                let fingers = s.close_on(&wide, &sdf);
                let tip = s.joints(&fingers)[8];
                let across = centre + hand_axis * 2.0 * hand_axis.dot(&(tip - centre)) - (tip - centre);
                // The open thumb arrives clear of the can (swung further back where needed).
                let reach = (0..=8).map(|k| HandArticulation { thumb_flex: wide.thumb_flex + 0.05 * k as f64, ..wide }).find(|r| s.clearance(r, &sdf, &THUMB_PHALANGES) > 0.0).unwrap_or(wide);
                s.oppose_thumb(&fingers, &sdf, &across).map(|closed| (grasp, reach, closed))
            };
            let (grasp, reach, closed) = (0..=8)
                .find_map(|k| grip(0.005 * k as f64))
                .ok_or_else(|| SimError::Task { task: task.kind.name().into(), msg: format!("no thumb posture of this hand rests on the {name} across from the index tip") })?;
            let pre = at(grasp.translation.vector - rot * Vector3::z() * pre_back - a * 0.04 + up * pre_up, rot);
            let lift = at(grasp.translation.vector + up * rng.random_range(0.12..0.18) - a * 0.05, grasp.rotation);
            keys.push(k(t_pre, Anchor::World, pre, reach));
            keys.push(k(t_contact, Anchor::World, grasp, reach));
            keys.push(k(t_closed, Anchor::World, grasp, closed));
            keys.push(k(t_done, Anchor::World, lift, closed));
            carry = Some(Carry { from: t_contact + 0.6 * t.close, qadr: facts.qadr(&format!("{name}_free"))?, hand_to_obj: grasp.inverse() * obj });
            // The hand takes the object away (it leaves the view carried).
            keys.push(k(t_released, Anchor::World, at(lift.translation.vector - a * 0.08 + up * 0.02, lift.rotation), closed));
        }
        TaskKind::PickUpPhone => {
            let (_, obj) = facts.body("phone")?;
            let size = facts.geom_size("phone_geom")?;
            let c = obj.translation.vector;
            let y = (a - up * 0.25).normalize();
            let rot = hand_frame(y, -up);
            let local = Point3::new(0.0, 0.06 * s.scale(), PALM_HALF_THICKNESS + size[2] + 0.006);
            let grasp = place(&local, &c, rot);
            let pre = at(grasp.translation.vector - a * pre_back + up * (pre_up + 0.04), rot);
            let inv = grasp.inverse() * obj;
            let sdf = move |p: &Point3<f64>| {
                let q = inv.inverse() * p;
                let d = Vector3::new(q.x.abs() - size[0], q.y.abs() - size[1], q.z.abs() - size[2]);
                let out = Vector3::new(d.x.max(0.0), d.y.max(0.0), d.z.max(0.0)).norm();
                out + d.x.max(d.y).max(d.z).min(0.0)
            };
            let closed = s.close_on(&open, &sdf);
            let lift = at(grasp.translation.vector + up * rng.random_range(0.12..0.18) - a * 0.06, grasp.rotation);
            keys.push(k(t_pre, Anchor::World, pre, open));
            keys.push(k(t_contact, Anchor::World, grasp, open));
            keys.push(k(t_closed, Anchor::World, grasp, closed));
            keys.push(k(t_done, Anchor::World, lift, closed));
            carry = Some(Carry { from: t_contact + 0.6 * t.close, qadr: facts.qadr("phone_free")?, hand_to_obj: grasp.inverse() * obj });
            keys.push(k(t_released, Anchor::World, at(lift.translation.vector - a * 0.08, lift.rotation), closed));
        }
        TaskKind::OpenBox => {
            let (lid, lid_pose) = facts.body("box_lid")?;
            let tab = lid_pose * facts.geom_local("box_tab")?;
            let bx = lid_pose.rotation * Vector3::x();
            // Palm up, fingertips hooked under the tab.
            let hook = HandArticulation { mcp: [0.35, 0.35, 0.6, 0.7], pip: [0.5, 0.5, 0.8, 0.9], thumb_opposition: 0.4, thumb_flex: 0.3 };
            let j = s.joints(&hook);
            // The index and middle fingertips (the hand's highest points in this pose) press up
            // against the tab's underside.
            let contact_local = Point3::from((j[8].coords + j[12].coords) * 0.5);
            let rot = hand_frame(bx - up * 0.1, up);
            let tab_half = facts.geom_size("box_tab")?;
            let under = tab.translation.vector - up * (tab_half[2] + s.radius_to(8) + 0.001) + bx * rng.random_range(-0.005..0.005);
            let grasp = place(&contact_local, &under, rot);
            let pre = at(grasp.translation.vector - bx * pre_back - up * 0.01, rot);
            let rel = lid_pose.inverse() * grasp;
            let open_to = rng.random_range(0.9..1.25);
            let q = facts.qadr("box_hinge")?;
            joints.push(JointTrack { qadr: q, keys: vec![(t_closed, 0.0), (t_done, open_to)] });
            let released = HandArticulation::open();
            keys.push(k(t_pre, Anchor::World, pre, HandArticulation::open()));
            keys.push(k(t_contact, Anchor::Body(lid), rel, HandArticulation::open()));
            keys.push(k(t_closed, Anchor::Body(lid), rel, hook));
            keys.push(k(t_done, Anchor::Body(lid), rel, hook));
            let end = facts.body_at("box_lid", "box_hinge", open_to)? * rel;
            // Pull the fingertips back out from under the tab before the hand relaxes.
            keys.push(k(t_released, Anchor::World, at(end.translation.vector - bx * 0.04 - up * 0.02, end.rotation), hook));
            keys.push(k(t_retreated, Anchor::World, at(end.translation.vector - bx * 0.12 - up * 0.04, end.rotation), released));
        }
        TaskKind::CloseMicrowave => {
            let q = facts.qadr("microwave_hinge")?;
            let a0 = task.initial_joint;
            let door = facts.body_at("microwave_door", "microwave_hinge", -a0)?;
            let (door_id, _) = facts.body("microwave_door")?;
            let face = door.rotation * -Vector3::x(); // outer face normal, towards the person
            let along = rng.random_range(0.26..0.34);
            let hz = rng.random_range(-0.03..0.04);
            let contact = door * Point3::new(-0.01, -along, hz);
            let tilt = rng.random_range(-0.4..0.1);
            let y = (up + door.rotation * Vector3::y() * tilt).normalize();
            let rot = hand_frame(y, -face);
            let grasp = place(&palm, &contact.coords, rot);
            let pre = at(grasp.translation.vector + face * pre_back + up * pre_up, rot);
            let rel = door.inverse() * grasp;
            let flat = HandArticulation::flat();
            joints.push(JointTrack { qadr: q, keys: vec![(t_contact, -a0), (t_done, 0.0)] });
            keys.push(k(t_pre, Anchor::World, pre, open));
            keys.push(k(t_contact, Anchor::Body(door_id), rel, flat));
            keys.push(k(t_closed, Anchor::Body(door_id), rel, flat));
            keys.push(k(t_done, Anchor::Body(door_id), rel, flat));
            let end = facts.body_at("microwave_door", "microwave_hinge", 0.0)? * rel;
            let face_end = facts.body_at("microwave_door", "microwave_hinge", 0.0)?.rotation * -Vector3::x();
            keys.push(k(t_released, Anchor::World, at(end.translation.vector + face_end * 0.03, end.rotation), open));
            keys.push(k(t_retreated, Anchor::World, at(end.translation.vector + face_end * 0.12 + up * 0.05, end.rotation), open));
        }
        TaskKind::PushRack => {
            let q = facts.qadr("rack_slide")?;
            let out = task.initial_joint;
            let rack = facts.body_at("rack", "rack_slide", out)?;
            let (rack_id, _) = facts.body("rack")?;
            let front = facts.geom_local("rack_front")?;
            let fs = facts.geom_size("rack_front")?;
            let push_dir = rack.rotation * Vector3::x();
            let contact = rack * front * Point3::new(-fs[0], rng.random_range(-0.06..0.06), rng.random_range(0.0..0.5) * fs[2]);
            // Fingers pointing forward and down, the palm's heel pushing the front bar.
            let y = (push_dir * 0.5 - up * 0.87).normalize();
            let rot = hand_frame(y, push_dir);
            let grasp = place(&palm, &contact.coords, rot);
            let pre = at(grasp.translation.vector - push_dir * pre_back + up * (pre_up + 0.03), rot);
            let rel = rack.inverse() * grasp;
            let flat = HandArticulation::flat();
            joints.push(JointTrack { qadr: q, keys: vec![(t_contact, out), (t_done, 0.0)] });
            keys.push(k(t_pre, Anchor::World, pre, open));
            keys.push(k(t_contact, Anchor::Body(rack_id), rel, flat));
            keys.push(k(t_closed, Anchor::Body(rack_id), rel, flat));
            keys.push(k(t_done, Anchor::Body(rack_id), rel, flat));
            let end = facts.body_at("rack", "rack_slide", 0.0)? * rel;
            keys.push(k(t_released, Anchor::World, at(end.translation.vector - push_dir * 0.03 + up * 0.01, end.rotation), open));
            keys.push(k(t_retreated, Anchor::World, at(end.translation.vector - push_dir * 0.12 + up * 0.06, end.rotation), open));
        }
        TaskKind::TurnOnLight => {
            let q = facts.qadr("light_press")?;
            let (button, bpose) = facts.body("light_button")?;
            let bs = facts.geom_size("light_button_geom")?;
            let point = HandArticulation::point();
            let j = s.joints(&point);
            let dir = (j[8] - j[7]).normalize();
            let tip_local = j[8] + dir * s.radius_to(8);
            let y = (a * 0.45 - up * 0.89).normalize();
            let rot = hand_frame(y, -up);
            let top = bpose.translation.vector + up * bs[2];
            let press = place(&tip_local, &top, rot);
            let pre = at(press.translation.vector - a * 0.03 + up * (pre_up + 0.05), rot);
            let rel = bpose.inverse() * press;
            let depth = rng.random_range(0.010..0.012);
            let mid = (t_closed + t_done) / 2.0;
            joints.push(JointTrack { qadr: q, keys: vec![(t_closed, 0.0), (mid - 0.1, depth), (mid + 0.1, depth), (t_done, 0.0)] });
            keys.push(k(t_pre, Anchor::World, pre, point));
            keys.push(k(t_contact, Anchor::Body(button), rel, point));
            keys.push(k(t_closed, Anchor::Body(button), rel, point));
            keys.push(k(t_done, Anchor::Body(button), rel, point));
            keys.push(k(t_released, Anchor::World, at(press.translation.vector + up * 0.03, press.rotation), point));
            keys.push(k(t_retreated, Anchor::World, at(press.translation.vector + up * 0.10 - a * 0.05, press.rotation), open));
        }
        TaskKind::WipeMarker => {
            let cells = task.wipe_cells();
            wipe_cells = cells.iter().map(|c| [c[0], c[1], z0 + 0.0005]).collect();
            let centre = Vector3::new(ox, oy, z0 + 0.001);
            let y = (a - up * 0.2).normalize();
            let rot = hand_frame(y, -up);
            let flat = HandArticulation::flat();
            let side = up.cross(&a);
            let start = place(&palm, &(centre + side * 0.05 - a * 0.03), rot);
            let pre = at(start.translation.vector - a * pre_back + up * (pre_up + 0.05), rot);
            keys.push(k(t_pre, Anchor::World, pre, open));
            keys.push(k(t_contact, Anchor::World, start, flat));
            // Back-and-forth strokes across the spot, drifting along the reach direction.
            let n = rng.random_range(4..=6);
            let span = t.manipulate + t.close;
            for i in 1..=n {
                let f = i as f64 / n as f64;
                let sgn = if i % 2 == 0 { 1.0 } else { -1.0 };
                let p = centre + side * (0.05 * sgn) + a * (-0.03 + 0.06 * f) + up * 0.0;
                let pose = place(&palm, &p, rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.08 * sgn));
                keys.push(k(t_contact + span * f, Anchor::World, pose, flat));
            }
            let last = keys[keys.len() - 1].pose;
            keys.push(k(t_released, Anchor::World, at(last.translation.vector + up * 0.03, last.rotation), open));
            keys.push(k(t_retreated, Anchor::World, at(last.translation.vector + up * 0.10 - a * 0.08, last.rotation), open));
        }
    }
    let mut hand = vec![
        HandKey { t: 0.0, anchor: Anchor::Torso, pose: rest_pose(), art: open },
        HandKey { t: t_reach, anchor: Anchor::Torso, pose: rest_pose(), art: open },
    ];
    hand.extend(keys);
    hand.push(HandKey { t: t_rest, anchor: Anchor::Torso, pose: rest_pose(), art: hand.last().map(|h| h.art).unwrap_or(open) });
    hand.sort_by(|a, b| a.t.total_cmp(&b.t));
    let body = BodyMotion {
        chest_z: FLOOR_Z + person.chest_height,
        start: timing.walk_from,
        stand,
        facing,
        walk_end: t.walk,
        turn_start: t_rest + 0.1,
        turn_end: duration,
        turn_by: rng.random_range(0.9..1.6) * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
        lean: [t_reach, t_contact, t_retreated, t_rest],
        // Pushing tasks end further away than they start: lean further.
        lean_m: (reach_dist - 0.30 + if matches!(task.kind, TaskKind::CloseMicrowave | TaskKind::PushRack) { 0.1 } else { 0.0 }).clamp(0.03, 0.22),
        pitch: person.camera_pitch,
        phases: std::array::from_fn(|_| rng.random_range(0.0..std::f64::consts::TAU)),
        step_hz: person.step_hz,
    };
    Ok(Script { body, hand, joints, carry, wipe_cells, duration })
}

/// Signed distance from a capped cylinder (radius `r`, half height `h`, along the unit `axis`)
/// to the point `d` from its centre: negative inside.
pub(crate) fn cylinder_distance(d: &Vector3<f64>, axis: &Vector3<f64>, r: f64, h: f64) -> f64 {
    let along = d.dot(axis);
    let (radial, axial) = ((d - axis * along).norm() - r, along.abs() - h);
    Vector3::new(radial.max(0.0), axial.max(0.0), 0.0).norm() + radial.max(axial).min(0.0)
}

impl Script {
    /// Wrist pose and articulation at `t`, given the torso pose and body poses (by id).
    pub fn hand_at(&self, t: f64, torso: &Isometry3<f64>, body_pose: &dyn Fn(usize) -> Isometry3<f64>) -> (Isometry3<f64>, HandArticulation) {
        let resolve = |k: &HandKey| match k.anchor {
            Anchor::Torso => torso * k.pose,
            Anchor::World => k.pose,
            Anchor::Body(b) => body_pose(b) * k.pose,
        };
        let h = &self.hand;
        if t <= h[0].t {
            return (resolve(&h[0]), h[0].art);
        }
        for w in h.windows(2) {
            if t <= w[1].t {
                let s = min_jerk_between(t, w[0].t, w[1].t);
                return (interpolate(&resolve(&w[0]), &resolve(&w[1]), s), w[0].art.lerp(&w[1].art, s));
            }
        }
        let last = &h[h.len() - 1];
        (resolve(last), last.art)
    }
}
