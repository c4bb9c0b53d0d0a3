//! Skill indexes synthesised from the simulated world (feature `sim`), for tests, benchmarks and
//! demos while no compiled index of real footage is at hand.
//!
//! Each demonstration clip is a task scene (rpx-sim, a seed) seen from the head camera: its
//! first frame is a real render with real DINO descriptors and per-patch 3D points from the
//! rendered depth (exactly what the compiler's `descriptors` stage stores); its hand trajectory
//! M is the scene's scripted oracle (ground truth gripper waypoints), sampled every 0.1 s, moved
//! into the camera frame and written as a 21-joint hand that [`crate::gripper`] maps back to
//! that gripper pose (the inverse of the mapping, see [`hand_for_gripper`]). Caption-only
//! clips (no trajectory, no descriptors) can be added so retrieval has something to reject.
//! Captions are embedded with the same MiniLM model the executor embeds commands with.
//!
//! The index is written in the compiler's format (objects, clip table, root manifest, ref).
//!
//! ```no_run
//! use rpx_executor::sim_demos::{write_index, DemoClip};
//! use rpx_sim::tasks::TaskKind;
//! # let (dino, embedder): (rpx_models::dino::DinoDescriptor, rpx_models::text_embedding::TextEmbedder) = todo!();
//! let demos: Vec<DemoClip> = (0..3).map(|s| DemoClip::new(TaskKind::GraspCan, s, "grasp the red can", "grasp")).collect();
//! write_index(std::path::Path::new("/tmp/index"), "sim", &demos, &[], &dino, &embedder, 320, 240).unwrap();
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use rpx_core::geometry::Pose;
use rpx_core::hand::{HandJoint, HandPose, Handedness, NUM_JOINTS};
use rpx_core::index::manifest::{ArrayRef, ClipRecord, ClipTable, RootManifest, FORMAT};
use rpx_core::index::object::ObjectId;
use rpx_core::index::ref_path;
use rpx_core::index::skill::{FirstFrameDescriptorsDoc, HandTrajectoryDoc, SKILL_FORMAT};
use rpx_models::dino::DinoDescriptor;
use rpx_models::text_embedding::TextEmbedder;
use rpx_sim::observe::render_observation;
use rpx_sim::tasks::{TaskInstance, TaskKind};

use crate::gripper::{GripperParams, Interaction, STROKE_M};
use crate::keypoints::patch_points;

/// Grip width of the synthesised hand when the oracle's gripper is open / closed, metres.
pub const OPEN_GAP_M: f64 = 0.08;
pub const CLOSED_GAP_M: f64 = 0.05;
/// Sampling period of the synthesised hand trajectories.
pub const SAMPLE_S: f64 = 0.1;

/// The executor's grip-site frame in the sim's TCP frame: the same point and approach axis,
/// turned a quarter turn about it so that the executor's closing axis (y) is the sim TCP's x,
/// along which robosuite's 2F-85 pads close (`the_executor_closing_axis_is_the_pads_axis`).
pub fn sim_tcp_to_grip_site() -> Pose {
    Pose::from_parts(Translation3::identity(), nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2))
}

/// One demonstration clip to synthesise.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoClip {
    pub task: TaskKind,
    pub seed: u64,
    pub caption: String,
    /// Stored as the clip's `primitive`; also decides how the hand is built.
    pub primitive: String,
    /// Added to every oracle waypoint (base frame), e.g. to make a demonstration that goes
    /// through the table.
    pub offset_base: [f64; 3],
}

impl DemoClip {
    pub fn new(task: TaskKind, seed: u64, caption: &str, primitive: &str) -> Self {
        Self { task, seed, caption: caption.into(), primitive: primitive.into(), offset_base: [0.0; 3] }
    }
}

/// Why a synthetic index could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SimDemoError {
    #[error("{task} seed {seed}: {msg}")]
    Clip { task: String, seed: u64, msg: String },
    #[error("{path}: {msg}")]
    Write { path: String, msg: String },
    #[error("embedding captions: {0}")]
    Embed(String),
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenIndex {
    pub root: ObjectId,
    pub clips: usize,
    pub demonstrations: usize,
}

fn put(dir: &Path, bytes: &[u8]) -> Result<ObjectId, SimDemoError> {
    let id = ObjectId::of(bytes);
    let p = id.path_in(dir);
    let err = |e: std::io::Error| SimDemoError::Write { path: p.display().to_string(), msg: e.to_string() };
    if p.exists() {
        return Ok(id);
    }
    std::fs::create_dir_all(p.parent().unwrap_or(dir)).map_err(err)?;
    rpx_core::files::replace_file(&p, bytes).map_err(err)?;
    Ok(id)
}

/// A right hand that `crate::gripper` maps to gripper pose `g` (grip-site frame, approach offset
/// included) with finger gap `gap` (grasp) — the inverse of the mapping. Press puts the index
/// finger on the contact line; push puts the index and middle fingers either side of it.
pub fn hand_for_gripper(g: &Pose, gap: f64, interaction: Interaction, params: &GripperParams) -> HandPose {
    // The mapping adds the approach offset along +z; undo it first.
    let base = g * Translation3::new(0.0, 0.0, -params.approach_offset);
    let h = 0.5 * gap.max(params.min_tip_distance * 2.0);
    let local = |j: HandJoint| -> [f64; 3] {
        use HandJoint::*;
        match interaction {
            Interaction::Grasp => match j {
                IndexTip => [0.0, h, 0.0],
                ThumbTip => [0.0, -h, 0.0],
                IndexDip => [0.0, h, -0.02],
                ThumbIp => [0.0, -0.6 * h, -0.04],
                IndexMcp => [0.0, 0.6 * h + 0.01, -0.08],
                Wrist => [0.0, 0.0, -0.15],
                other => [0.0, 0.02 - 0.005 * other.index() as f64, -0.06 - 0.003 * other.index() as f64],
            },
            Interaction::Press | Interaction::Push => {
                // Finger line along z (tip at the origin), palm across y.
                let side = if interaction == Interaction::Push { 0.01 } else { 0.0 };
                let along = |d: f64, y: f64| [0.0, y, -d];
                match j {
                    IndexTip => along(0.0, side),
                    IndexDip => along(0.025, side),
                    IndexPip => along(0.05, side),
                    IndexMcp => along(0.09, side),
                    MiddleTip => along(0.0, -side),
                    MiddleDip => along(0.025, -side),
                    MiddlePip => along(0.05, -side),
                    MiddleMcp => along(0.09, -side),
                    PinkyMcp => [0.0, -0.07, -0.09],
                    Wrist => [0.0, -0.03, -0.17],
                    other => [0.01, -0.02 - 0.002 * other.index() as f64, -0.10 - 0.002 * other.index() as f64],
                }
            }
        }
    };
    let pts: [Point3<f64>; NUM_JOINTS] = std::array::from_fn(|j| base * Point3::from(local(HandJoint::ALL[j])));
    HandPose::from_points(Handedness::Right, &pts)
}

/// The oracle's gripper path of `task` (base frame), sampled every [`SAMPLE_S`]: pose and
/// closed state (0/1), starting at its first waypoint.
pub fn oracle_path(task: &TaskInstance, world: &rpx_sim::world::World, offset: [f64; 3]) -> Vec<(Isometry3<f64>, f64)> {
    let shift = Vector3::from(offset);
    let wps = task.oracle_waypoints(world);
    let mut out = Vec::new();
    let Some(first) = wps.first() else { return out };
    let mut prev = first.pose;
    out.push((prev, first.gripper));
    for wp in &wps[1..] {
        let n = ((wp.duration / SAMPLE_S).round() as usize).max(1);
        for k in 1..=n {
            let a = k as f64 / n as f64;
            let p = prev.translation.vector.lerp(&wp.pose.translation.vector, a);
            let r = prev.rotation.slerp(&wp.pose.rotation, a);
            out.push((Isometry3::from_parts(p.into(), r), wp.gripper));
        }
        prev = wp.pose;
    }
    for (p, _) in out.iter_mut() {
        p.translation.vector += shift;
    }
    out
}

/// Write an index of `demos` plus caption-only clips `(caption, primitive)` to `dir` under
/// `dataset`. Renders are `width`×`height`; descriptors use `dino` as configured.
#[allow(clippy::too_many_arguments)]
pub fn write_index(
    dir: &Path,
    dataset: &str,
    demos: &[DemoClip],
    caption_only: &[(&str, &str)],
    dino: &DinoDescriptor,
    embedder: &TextEmbedder,
    width: u32,
    height: u32,
) -> Result<WrittenIndex, SimDemoError> {
    let params = GripperParams::default();
    let mut clips = Vec::new();
    for (i, d) in demos.iter().enumerate() {
        let cerr = |msg: String| SimDemoError::Clip { task: d.task.name().into(), seed: d.seed, msg };
        let task = TaskInstance::new(d.task, d.seed);
        let (world, frame, cam) = render_observation(&task, width, height).map_err(|e| cerr(e.to_string()))?;
        let intrinsics = cam.intrinsics(&world);
        let base_to_cam = cam.camera_to_base(&world).inverse();
        let rgb = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone()).ok_or_else(|| cerr("bad render size".into()))?;
        let mut desc = dino.describe(&rgb).map_err(|e| cerr(e.to_string()))?;
        desc.l2_normalize();
        let points: Vec<Option<[f32; 3]>> = patch_points(&desc.grid, &frame.depth_m, &intrinsics, 5.0)
            .into_iter()
            .map(|p| p.map(|p| [p.x as f32, p.y as f32, p.z as f32]))
            .collect();
        let desc_obj = put(dir, &desc.to_f16_bytes())?;
        let clip_id = ObjectId::of(format!("sim demo {i} {} {} {:?}", d.task, d.seed, d.offset_base).as_bytes());
        let interaction = crate::pipeline::interaction_for_primitive(&d.primitive).unwrap_or(Interaction::Grasp);
        let path = oracle_path(&task, &world, d.offset_base);
        let joints: Vec<[[f32; 3]; 21]> = path
            .iter()
            .map(|(p, closed)| {
                let gap = if *closed > 0.5 { CLOSED_GAP_M } else { OPEN_GAP_M };
                hand_for_gripper(&(base_to_cam * p * sim_tcp_to_grip_site()), gap.min(STROKE_M), interaction, &params).joints
            })
            .collect();
        let n = joints.len();
        let timestamps_ns: Vec<u64> = (0..n).map(|k| (k as f64 * SAMPLE_S * 1e9).round() as u64).collect();
        let traj = HandTrajectoryDoc {
            format: SKILL_FORMAT,
            clip: clip_id,
            handedness: "right".into(),
            frames: (0..n as u64).collect(),
            timestamps_ns: timestamps_ns.clone(),
            joints,
            measured: vec![true; n],
            residual_m: vec![0.0; n],
        };
        let traj_id = put(dir, &traj.to_bytes())?;
        let ddoc = FirstFrameDescriptorsDoc { format: SKILL_FORMAT, clip: clip_id, frame: 0, descriptors: desc_obj, intrinsics, points };
        let ddoc_id = put(dir, &ddoc.to_bytes())?;
        clips.push(ClipRecord {
            id: clip_id,
            recording: format!("sim_{}_{}.mcap", d.task, d.seed),
            index: 0,
            start_ns: 0,
            end_ns: timestamps_ns.last().copied().unwrap_or(0),
            first_frame: 0,
            last_frame: n.saturating_sub(1) as u64,
            caption: Some(d.caption.clone()),
            primitive: Some(d.primitive.clone()),
            trajectory: Some(traj_id),
            descriptors: Some(ddoc_id),
        });
    }
    for (i, (caption, primitive)) in caption_only.iter().enumerate() {
        clips.push(ClipRecord {
            id: ObjectId::of(format!("caption clip {i} {caption}").as_bytes()),
            recording: format!("captions_{i}.mcap"),
            index: i as u32,
            start_ns: 0,
            end_ns: 2_000_000_000,
            first_frame: 0,
            last_frame: 59,
            caption: Some((*caption).into()),
            primitive: Some((*primitive).into()),
            trajectory: None,
            descriptors: None,
        });
    }
    let texts: Vec<&str> = clips.iter().map(|c| c.caption.as_deref().unwrap_or("")).collect();
    let emb = embedder.embed(&texts).map_err(|e| SimDemoError::Embed(e.to_string()))?;
    let bytes: Vec<u8> = emb.iter().flat_map(|v| v.iter().flat_map(|x| x.to_le_bytes())).collect();
    let emb_id = put(dir, &bytes)?;
    let table = put(dir, &ClipTable { format: FORMAT, clips: clips.clone() }.to_bytes())?;
    let mut arrays = BTreeMap::new();
    arrays.insert("embeddings".to_string(), ArrayRef { object: emb_id, dtype: "f32".into(), shape: vec![clips.len() as u64, rpx_models::text_embedding::EMBEDDING_DIM as u64] });
    let root = RootManifest { format: FORMAT, dataset: dataset.into(), pipeline: "sim-demos".into(), complete: true, recordings: vec![], clips: Some(table), arrays };
    let root_id = put(dir, &root.to_bytes())?;
    let rp = ref_path(dir, dataset);
    let werr = |e: std::io::Error| SimDemoError::Write { path: rp.display().to_string(), msg: e.to_string() };
    std::fs::create_dir_all(dir.join("refs")).map_err(werr)?;
    std::fs::write(&rp, root_id.to_string()).map_err(werr)?;
    Ok(WrittenIndex { root: root_id, clips: clips.len(), demonstrations: demos.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gripper::hand_to_gripper;
    use rpx_core::geometry::{pose_distance, pose_from_axis_angle};

    #[test]
    fn synthesised_hands_map_back_to_their_gripper_pose() {
        let params = GripperParams::default();
        let g = pose_from_axis_angle(Vector3::new(2.5, 0.3, -0.4), Vector3::new(0.1, -0.2, 0.9));
        for (kind, gap) in [(Interaction::Grasp, 0.05), (Interaction::Grasp, 0.08), (Interaction::Press, 0.0), (Interaction::Push, 0.0)] {
            let hand = hand_for_gripper(&g, gap, kind, &params);
            let back = hand_to_gripper(&hand, kind, &params).unwrap();
            let (dt, dr) = pose_distance(&back.pose, &g);
            assert!(dt < 1e-5 && dr < 1e-4, "{kind:?}: {dt} m {dr} rad");
            if kind == Interaction::Grasp {
                assert!((back.opening - gap / STROKE_M).abs() < 1e-5);
            } else {
                assert_eq!(back.opening, 0.0);
            }
        }
    }

    #[test]
    fn executor_grip_site_matches_the_sim_tcp() {
        // The executor's URDF kinematics and the sim's MJCF must agree on the grip-site frame,
        // or plans would drive the simulated gripper somewhere else.
        let arm = crate::sawyer::Sawyer::load_default().unwrap();
        let w = TaskInstance::new(TaskKind::GraspCan, 0).build_world().unwrap();
        for q in [crate::pipeline::READY_JOINTS, rpx_sim::robot::HOME_QPOS, [0.3, -0.5, 0.2, 1.2, -0.4, 0.9, 1.0]] {
            let (dt, dr) = pose_distance(&arm.forward(&q), &(w.tcp_pose_at(q) * sim_tcp_to_grip_site()));
            let rel = w.tcp_pose_at(q).rotation.inverse() * arm.forward(&q).rotation;
            assert!(dt < 2e-3 && dr < 1e-2, "q {q:?}: {dt} m, {dr} rad (sim → executor rotation {:?})", rel.scaled_axis());
        }
        assert_eq!(crate::pipeline::READY_JOINTS, rpx_sim::robot::READY_QPOS);
    }

    #[test]
    fn the_executor_closing_axis_is_the_pads_axis() {
        // The executor's gripper frame (gripper.rs) closes along its y axis: in the sim the two
        // finger pads must lie on that axis, either side of the grip site, whatever the arm's
        // configuration (a quarter turn off, a side grasp would close one pad above the other).
        let arm = crate::sawyer::Sawyer::load_default().unwrap();
        let mut w = TaskInstance::new(TaskKind::GraspCan, 0).build_world().unwrap();
        let (left, right) = (w.geom_id("left_fingerpad_collision").unwrap(), w.geom_id("right_fingerpad_collision").unwrap());
        for q in [crate::pipeline::READY_JOINTS, [0.3, -0.5, 0.2, 1.2, -0.4, 0.9, 1.0]] {
            w.teleport_arm(q);
            let to_base = w.world_to_base();
            let pads = to_base * Point3::from(w.geom_pos(left)) - to_base * Point3::from(w.geom_pos(right));
            let site = arm.forward(&q);
            let (closing, approach) = (site.rotation * Vector3::y(), site.rotation * Vector3::z());
            assert!(pads.normalize().dot(&closing).abs() > 0.999, "q {q:?}: pads {pads:?}, closing axis {closing:?}");
            assert!(pads.dot(&approach).abs() < 1e-3 && pads.norm() > 0.08, "q {q:?}: pads {pads:?}");
        }
    }
}
