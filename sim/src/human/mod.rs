//! Synthetic first-person human RGB-D recordings with ground truth (`rpx-sim record-human`).
//!
//! A person wearing a chest camera walks through rooms and does the robot's tasks with the same
//! objects ([`crate::tasks`] scenes): an articulated 21-joint right hand ([`hand`]) with forearm
//! reaches, grasps (fingers closing onto the object's surface), manipulates (lift, push, wipe,
//! press, open/close a hinge) and retreats under minimum-jerk profiles ([`script`]); the chest
//! camera walks, sways, breathes, turns and leans ([`motion`]); between demos the hand hangs out
//! of view. Each demo is its own room ([`room`]), so the recording cuts between rooms while no
//! hand is visible, as a paused and resumed recording does.
//!
//! Written (one MCAP, [`rpx_core::recording`] topics), every frame: colour, depth (mm, from the
//! same render), calibration once, `/device/pose` (true pose plus a slow drift),
//! `/device/hands` (the [`tracker`]'s noisy, sometimes missing report, camera frame), and ground
//! truth: `/groundtruth/camera_pose`, `/groundtruth/hands` (exact joints in the camera frame, in
//! view or not), `/groundtruth/objects` (the task object and movable distractors) and, once per
//! demo, `/groundtruth/task`: the task's command from the first to the last frame in which any
//! true hand joint projects into the image.
//!
//! Everything derives from the seed (ChaCha8), and frames stream to the writer one at a time:
//! a seed always gives the same bytes, and memory does not grow with the recording's length.
//!
//! ```no_run
//! use rpx_sim::human::{record_human, RecordOptions};
//! use rpx_sim::tasks::TaskKind;
//! let opts = RecordOptions { tasks: vec![TaskKind::GraspCan, TaskKind::WipeMarker], demos_per_task: 2, ..Default::default() };
//! let summary = record_human(&opts, std::path::Path::new("long.mcap")).unwrap();
//! println!("{} frames, {} demos", summary.frames, summary.segments.len());
//! ```
pub mod demo;
pub mod hand;
pub mod motion;
pub mod room;
pub mod script;
pub mod tracker;

use std::path::Path;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpx_core::hand::{HandPose, Handedness, NUM_JOINTS};
use rpx_core::recording::{
    ColorImage, DepthImage, HandsSample, ObjectPose, ObjectPoses, RecordingError, RecordingWriter, RgbdFrame, StampedPose, TaskSegment,
    WriterOptions,
};
use serde::Serialize;

use crate::observe::to_pose;
use crate::tasks::{TaskInstance, TaskKind};
use crate::SimError;
use demo::{demo_mjcf, ChestRenderer, DemoWorld};
use hand::{Appearance, ArmGeometry, HandSkeleton};
use room::RoomStyle;
use script::{plan, Person, Timing};
use tracker::DeviceHandTracker;

/// Frame id of the ground-truth world and of the device's (drifting) odometry frame.
pub const WORLD_FRAME: &str = "world";
pub const DEVICE_FRAME: &str = "odom";
/// Timestamp of the first frame (ns).
pub const START_NS: u64 = 1_000_000_000;
/// Distinct rooms in one recording.
pub const ROOMS: usize = 4;

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub tasks: Vec<TaskKind>,
    pub demos_per_task: usize,
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    /// Show an indicatif progress bar on stderr.
    pub progress: bool,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self { tasks: TaskKind::ALL.to_vec(), demos_per_task: 1, seed: 0, width: 640, height: 480, fps: 30, progress: false }
    }
}

/// What was written.
#[derive(Debug, Clone, Serialize)]
pub struct RecordSummary {
    pub frames: u64,
    pub segments: Vec<TaskSegment>,
    /// Frames in which a true hand joint is in view / in which the device reported a hand.
    pub hand_visible_frames: u64,
    pub device_hand_frames: u64,
    pub wall_s: f64,
    pub frames_per_s: f64,
}

fn rec_err(out: &Path) -> impl Fn(RecordingError) -> SimError + '_ {
    move |e| SimError::Render(format!("writing {}: {e}", out.display()))
}

fn frame_ns(i: u64, fps: u32) -> u64 {
    START_NS + i * 1_000_000_000 / fps as u64
}

struct DemoSpec {
    task: TaskInstance,
    room: usize,
    timing: Timing,
    seed: u64,
    frames: u64,
}

/// Record the demos of `opts` into one MCAP file at `out`.
pub fn record_human(opts: &RecordOptions, out: &Path) -> Result<RecordSummary, SimError> {
    if opts.tasks.is_empty() || opts.demos_per_task == 0 {
        return Err(SimError::Task { task: "record-human".into(), msg: "nothing to record: give at least one task and --demos-per-task ≥ 1".into() });
    }
    if opts.width < 32 || opts.height < 24 || opts.fps == 0 || opts.fps > 120 {
        return Err(SimError::Render(format!(
            "unusable image size / rate {}x{} at {} fps (need ≥ 32x24 and 1–120 fps)",
            opts.width, opts.height, opts.fps
        )));
    }
    let started = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    // The person: hand size, chest camera height and tilt, gait, colours.
    let scale = rng.random_range(0.92..1.08);
    let skin_tones = [[0.87, 0.68, 0.55], [0.76, 0.57, 0.42], [0.58, 0.40, 0.28], [0.40, 0.27, 0.18], [0.93, 0.76, 0.65]];
    let skin = skin_tones[rng.random_range(0..skin_tones.len())].map(|c: f32| (c + rng.random_range(-0.03..0.03f32)).clamp(0.0, 1.0));
    let look = Appearance {
        skin,
        sleeve: [rng.random_range(0.05..0.8), rng.random_range(0.05..0.8), rng.random_range(0.05..0.8)],
        bare_forearm: rng.random_bool(0.5),
    };
    let person = Person {
        skeleton: HandSkeleton::adult(scale),
        chest_height: rng.random_range(1.20..1.30),
        camera_pitch: rng.random_range(0.70..0.80),
        step_hz: rng.random_range(1.7..2.0),
    };
    let arm = ArmGeometry::adult(scale);
    let rooms: Vec<RoomStyle> = (0..ROOMS).map(|i| RoomStyle::sample(i, &mut rng)).collect();
    // The demos in shuffled order, each with its own task randomisation, room and timing.
    let mut order: Vec<TaskKind> = opts.tasks.iter().flat_map(|t| std::iter::repeat_n(*t, opts.demos_per_task)).collect();
    order.shuffle(&mut rng);
    let mut specs = Vec::with_capacity(order.len());
    for kind in order {
        let task = TaskInstance::new(kind, rng.random());
        let timing = Timing::sample(kind, &mut rng);
        let frames = (timing.total() * opts.fps as f64).ceil() as u64;
        specs.push(DemoSpec { task, room: rng.random_range(0..ROOMS), timing, seed: rng.random(), frames });
    }
    let total: u64 = specs.iter().map(|s| s.frames).sum();
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template("{msg:>16} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let err = rec_err(out);
    let mut wr = RecordingWriter::create(out, WriterOptions::default()).map_err(&err)?;
    let mut tracker = DeviceHandTracker::new(ChaCha8Rng::seed_from_u64(opts.seed ^ 0x7261_636b_6572), opts.fps);
    let mut drift_rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x6f64_6f6d);
    let mut drift = Isometry3::identity();
    let mut n: u64 = 0;
    let mut summary = RecordSummary { frames: 0, segments: Vec::new(), hand_visible_frames: 0, device_hand_frames: 0, wall_s: 0.0, frames_per_s: 0.0 };
    let dt = 1.0 / opts.fps as f64;
    for spec in &specs {
        bar.set_message(spec.task.kind.name());
        let mut drng = ChaCha8Rng::seed_from_u64(spec.seed);
        let n_clutter = drng.random_range(1..=3);
        let clutter = room::table_clutter(&mut drng, spec.task.xy, n_clutter);
        let (xml, cells) = demo_mjcf(&spec.task, &rooms[spec.room], &clutter, &person.skeleton, &arm, &look, [opts.width, opts.height])?;
        let mut world = DemoWorld::new(&xml, &cells, person.skeleton.clone(), arm.clone())?;
        let facts = world.facts();
        let script = plan(&spec.task, &facts, &person, &spec.timing, &mut drng)?;
        drop(facts);
        let k = world.intrinsics(opts.width, opts.height);
        // Pass 1 (kinematics only): which frames show the hand, for the task segment.
        let mut erased = vec![false; world.n_cells()];
        let mut visible = Vec::with_capacity(spec.frames as usize);
        for i in 0..spec.frames {
            let joints = world.pose_at(&script, i as f64 * dt, &mut erased);
            let cam_inv = world.camera_pose().inverse();
            let inside = in_view(&joints.map(|p| cam_inv * p), &k);
            visible.push(inside.iter().any(|v| *v));
        }
        let first = visible.iter().position(|v| *v);
        let last = visible.iter().rposition(|v| *v);
        let segment = match (first, last) {
            (Some(a), Some(b)) => Some((a as u64, b as u64)),
            _ => None,
        };
        // Pass 2: pose again from the start, render and write — in a fresh world, because pass 1
        // left the state where the demo ended (a carried object where the hand took it, wiped
        // cells sunk), which the first frames would otherwise show.
        let mut world = DemoWorld::new(&xml, &cells, person.skeleton.clone(), arm.clone())?;
        let mut world_objects = vec![(spec.task.object_body().to_string(), world.body_id(spec.task.object_body())?)];
        for i in 0..spec.task.distractors.len() {
            let name = format!("distractor{i}");
            if let Ok(b) = world.body_id(&name) {
                world_objects.push((name, b));
            }
        }
        let mut renderer = ChestRenderer::new(&world, opts.width, opts.height)?;
        let mut erased = vec![false; world.n_cells()];
        for i in 0..spec.frames {
            let t_ns = frame_ns(n, opts.fps);
            if let Some((a, b)) = segment {
                if i == a {
                    let seg = TaskSegment { label: spec.task.kind.command().into(), start_ns: t_ns, end_ns: frame_ns(n + (b - a), opts.fps) };
                    wr.write_gt_task(&seg).map_err(&err)?;
                    summary.segments.push(seg);
                }
            }
            let joints = world.pose_at(&script, i as f64 * dt, &mut erased);
            let f = renderer.render(&mut world);
            let cam = world.camera_pose();
            let cam_inv = cam.inverse();
            let cam_joints = joints.map(|p| cam_inv * p);
            let inside = in_view(&cam_joints, &k);
            let frame = RgbdFrame {
                index: n,
                timestamp_ns: t_ns,
                color: ColorImage::new(f.width, f.height, f.rgb).map_err(&err)?,
                depth: DepthImage::millimetres(f.width, f.height, f.depth_m.iter().map(|&d| rpx_core::camera::depth_m_to_mm(d)).collect()).map_err(&err)?,
                intrinsics: k,
            };
            wr.write_frame(&frame).map_err(&err)?;
            // Device odometry drifts slowly (a random walk of ~1 mm and 0.01° per second).
            let step = Isometry3::from_parts(
                Vector3::new(
                    drift_rng.random_range(-1.0..1.0),
                    drift_rng.random_range(-1.0..1.0),
                    drift_rng.random_range(-0.5..0.5),
                )
                .scale(0.0017 * dt.sqrt())
                .into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, drift_rng.random_range(-1.0..1.0) * 3e-4 * dt.sqrt()),
            );
            drift = step * drift;
            wr.write_device_pose(&StampedPose { timestamp_ns: t_ns, frame_id: DEVICE_FRAME.into(), pose: to_pose(&(drift * cam)) }).map_err(&err)?;
            let arr = cam_joints.map(|p| [p.x, p.y, p.z]);
            let device = tracker.observe(&arr, &inside);
            if device.is_some() {
                summary.device_hand_frames += 1;
            }
            wr.write_device_hands(&HandsSample { timestamp_ns: t_ns, hands: device.into_iter().collect() }).map_err(&err)?;
            wr.write_gt_camera_pose(&StampedPose { timestamp_ns: t_ns, frame_id: WORLD_FRAME.into(), pose: to_pose(&cam) }).map_err(&err)?;
            let gt = HandPose::from_points(Handedness::Right, &cam_joints);
            wr.write_gt_hands(&HandsSample { timestamp_ns: t_ns, hands: vec![gt] }).map_err(&err)?;
            let objects = world_objects.iter().map(|(name, b)| ObjectPose { name: name.clone(), pose: to_pose(&world.body_pose(*b)) }).collect();
            wr.write_gt_objects(&ObjectPoses { timestamp_ns: t_ns, objects }).map_err(&err)?;
            if inside.iter().any(|v| *v) {
                summary.hand_visible_frames += 1;
            }
            n += 1;
            bar.inc(1);
        }
    }
    wr.finish().map_err(&err)?;
    bar.finish_and_clear();
    summary.frames = n;
    summary.wall_s = started.elapsed().as_secs_f64();
    summary.frames_per_s = n as f64 / summary.wall_s.max(1e-9);
    Ok(summary)
}

/// Which joints (camera frame) project inside the image, in front of the camera.
pub fn in_view(joints: &[Point3<f64>; NUM_JOINTS], k: &rpx_core::camera::CameraIntrinsics) -> [bool; NUM_JOINTS] {
    joints.map(|p| {
        p.z > 0.05
            && k.project([p.x, p.y, p.z]).is_some_and(|[u, v]| u >= 0.0 && v >= 0.0 && u <= k.width as f64 - 1.0 && v <= k.height as f64 - 1.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::human::script::{HandKey, SceneFacts};

    /// A can or bottle is held the way the paper's grasp mapping reads a hand (FACTS.md "Hand →
    /// gripper"): thumb tip and index tip across the object from each other near level, the
    /// knuckles above and beside it (the gripper's base comes from there), the hand opened
    /// wider on the reach than on the object (what the describer takes for a grip), and no
    /// finger sunk into it.
    #[test]
    fn side_grasps_straddle_the_object_with_thumb_and_index() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let arm = ArmGeometry::adult(1.0);
        let look = Appearance { skin: [0.8, 0.6, 0.5], sleeve: [0.2, 0.2, 0.6], bare_forearm: false };
        let room = RoomStyle::sample(0, &mut rng);
        let mut bad = Vec::new();
        for (n, kind) in [TaskKind::GraspCan, TaskKind::GraspBeer].into_iter().cycle().take(16).enumerate() {
            let scale = [0.9, 1.0, 1.1, 0.95][n % 4];
            let person = Person { skeleton: HandSkeleton::adult(scale), chest_height: 1.25, camera_pitch: 0.75, step_hz: 1.8 };
            let task = TaskInstance::new(kind, n as u64);
            let timing = Timing::sample(kind, &mut rng);
            let (xml, cells) = demo_mjcf(&task, &room, "", &person.skeleton, &arm, &look, [64, 48]).unwrap();
            let w = DemoWorld::new(&xml, &cells, person.skeleton.clone(), arm.clone()).unwrap();
            let facts = w.facts();
            let script = plan(&task, &facts, &person, &timing, &mut rng).unwrap();
            let name = task.object_body();
            let (_, obj) = facts.body(name).unwrap();
            let [r, h, _] = facts.geom_size(&format!("{name}_geom")).unwrap();
            let (c, z) = (Point3::from(obj.translation.vector), obj.rotation * Vector3::z());
            // Keys: rest, rest, pre-contact, contact (the reach's shape), closed, ...
            let world = |k: &HandKey| person.skeleton.joints(&k.art).map(|p| k.pose * p);
            let (reach, held) = (world(&script.hand[3]), world(&script.hand[4]));
            let depth = |pose: &[Point3<f64>; 21]| {
                (1..21)
                    .map(|i| (i, crate::human::script::cylinder_distance(&(pose[i] - c), &z, r, h) - person.skeleton.radius_to(i)))
                    .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
            };
            let (thumb, index) = (held[4], held[8]);
            let mid = nalgebra::center(&thumb, &index);
            let radial = |p: &Point3<f64>| (p - c) - z * z.dot(&(p - c));
            let off_axis = radial(&mid).norm();
            let tips = index - thumb;
            let tilt = (tips.dot(&z).abs() / tips.norm()).asin().to_degrees();
            let knuckles = nalgebra::center(&held[5], &held[3]) - mid;
            let base = (knuckles - tips * tips.dot(&knuckles) / tips.norm_squared()).normalize();
            let from_above = base.dot(&z).asin().to_degrees();
            let (open, shut) = ((reach[4] - reach[8]).norm(), tips.norm());
            let (deepest, sunk) = depth(&held);
            let (_, reach_sunk) = depth(&reach);
            let height = (mid - c).dot(&z) + h;
            let what = format!("{kind} #{n} (hand ×{scale}): tips' midpoint {:.1} cm off the axis, {:.1} cm up the {:.1} cm object, tilt {tilt:.0}°, knuckles {from_above:.0}° above level, aperture {:.1} → {:.1} cm, deepest joint ({deepest}) {:.1} mm into the object ({:.1} mm on the reach)", off_axis * 100.0, height * 100.0, 2.0 * h * 100.0, open * 100.0, shut * 100.0, -sunk * 1000.0, -reach_sunk * 1000.0);
            eprintln!("{what}");
            // The describer's grip: the aperture closes by ≥ 2 cm and ≥ 25% of its widest.
            let ok = off_axis < 0.02 && tilt < 20.0 && from_above > 15.0 && open - shut >= 0.02_f64.max(0.25 * open) && sunk > -0.004 && reach_sunk > -0.004;
            if !ok {
                bad.push(what);
            }
        }
        assert!(bad.is_empty(), "{}", bad.join("\n"));
    }

    /// Every task's choreography really does the task to the scene: objects lifted, lid opened,
    /// door closed, rack pushed in, button pressed, marker wiped (kinematics only, no render).
    #[test]
    fn every_task_moves_its_object() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let person = Person { skeleton: HandSkeleton::adult(1.0), chest_height: 1.25, camera_pitch: 0.75, step_hz: 1.8 };
        let arm = ArmGeometry::adult(1.0);
        let look = Appearance { skin: [0.8, 0.6, 0.5], sleeve: [0.2, 0.2, 0.6], bare_forearm: false };
        let room = RoomStyle::sample(0, &mut rng);
        for kind in TaskKind::ALL {
            let task = TaskInstance::new(kind, 7);
            let timing = Timing::sample(kind, &mut rng);
            let (xml, cells) = demo_mjcf(&task, &room, "", &person.skeleton, &arm, &look, [64, 48]).unwrap();
            let mut w = DemoWorld::new(&xml, &cells, person.skeleton.clone(), arm.clone()).unwrap();
            let facts = w.facts();
            let script = plan(&task, &facts, &person, &timing, &mut rng).unwrap();
            let t = &timing;
            let t_done = t.walk + t.settle + t.reach + t.approach + t.close + t.manipulate;
            let mut erased = vec![false; w.n_cells()];
            let joint = task.task_joint().map(|j| facts.qadr(j).unwrap());
            let obj = w.body_id(task.object_body()).unwrap();
            let (mut max_joint, mut start, mut lift) = (f64::NEG_INFINITY, f64::NAN, 0.0f64);
            let start_z = w.body_pose(obj).translation.z;
            let mut frame = 0;
            while frame as f64 * 0.05 <= t_done + 0.05 {
                let tt = frame as f64 * 0.05;
                w.pose_at(&script, tt, &mut erased);
                if let Some(a) = joint {
                    let v = w.data.qpos()[a];
                    if frame == 0 {
                        start = v;
                    }
                    max_joint = max_joint.max(v);
                }
                lift = lift.max(w.body_pose(obj).translation.z - start_z);
                frame += 1;
            }
            let end = joint.map(|a| w.data.qpos()[a]).unwrap_or(f64::NAN);
            let wiped = erased.iter().filter(|e| **e).count() as f64 / erased.len().max(1) as f64;
            let ok = match kind {
                TaskKind::GraspCan | TaskKind::GraspBeer | TaskKind::PickUpPhone => lift > 0.08,
                TaskKind::OpenBox => start.abs() < 1e-9 && end > 0.5,
                TaskKind::CloseMicrowave => start < -0.5 && end > -0.05,
                TaskKind::PushRack => start > 0.1 && end <= 0.05,
                TaskKind::TurnOnLight => max_joint > 0.006 && end < 0.002,
                TaskKind::WipeMarker => wiped > 0.8,
            };
            assert!(ok, "{kind}: lift {lift:.3} m, joint {start:.3} → {end:.3} (max {max_joint:.3}), wiped {wiped:.2}");
        }
    }
}
