//! The ground-truth oracle index: a copy of a built index whose per-clip hand trajectories M
//! (`hand3d`) and camera trajectories (`stabilise`) are replaced by the recording's ground truth
//! — the true hand joints expressed in the true first camera frame of each clip. Retrieval,
//! captions and first-frame descriptors stay as built, so executing from it measures what the
//! perception stages (hand tracking, stabilisation) cost the executor.
//!
//! The copy stays a valid content-addressed index: existing objects are hard-linked (they are
//! immutable), the new documents are written under their BLAKE3, the clip table and root
//! manifest are rewritten to name them, and the dataset's ref points at the new root. The
//! source index is not touched.
//!
//! ```no_run
//! use rpx_eval::{oracle::write_oracle_index, truth::Truth};
//! let truth = Truth::read(std::path::Path::new("recordings/long.mcap")).unwrap();
//! let s = write_oracle_index(std::path::Path::new("index"), std::path::Path::new("index-oracle"), "synthetic", &truth).unwrap();
//! println!("{} trajectories replaced, root {}", s.trajectories, s.root);
//! ```
use std::path::{Path, PathBuf};

use rpx_core::index::manifest::{ClipTable, RootManifest};
use rpx_core::index::object::ObjectId;
use rpx_core::index::skill::{CameraTrajectoryDoc, HandTrajectoryDoc};
use rpx_core::index::{ref_path, Index, IndexError};
use serde::{Deserialize, Serialize};

use nalgebra::{Isometry3, Point3};

use crate::truth::{hand_in_first, relative, FrameTruth, Truth};

/// Why the oracle index could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OracleError {
    #[error(transparent)]
    Index(#[from] IndexError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{dst} already exists; the oracle index is written into a new directory")]
    Exists { dst: PathBuf },
    #[error("clip {clip}: {msg}")]
    Clip { clip: String, msg: String },
}

/// What the rewrite did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OracleSummary {
    /// Clips whose hand trajectory now comes from the ground truth.
    pub trajectories: usize,
    /// Clips whose camera trajectory now comes from the ground truth.
    pub camera_trajectories: usize,
    /// Frames without a true hand pose, filled from the nearest frame that has one.
    pub filled_frames: usize,
    /// The new root manifest (hex).
    pub root: String,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> OracleError + '_ {
    move |source| OracleError::Io { path: path.to_path_buf(), source }
}

/// Copy the index directory `src` to `dst` (which must not exist): files under `objects/` are
/// hard-linked (copied where linking fails, e.g. across file systems), everything else copied;
/// `meta.redb` (the compiler's metadata store) only when `with_meta`.
pub fn copy_index(src: &Path, dst: &Path, with_meta: bool) -> Result<(), OracleError> {
    if dst.exists() {
        return Err(OracleError::Exists { dst: dst.to_path_buf() });
    }
    fn walk(src: &Path, dst: &Path, link: bool, top: bool, with_meta: bool) -> Result<(), OracleError> {
        std::fs::create_dir_all(dst).map_err(io(dst))?;
        for entry in std::fs::read_dir(src).map_err(io(src))? {
            let entry = entry.map_err(io(src))?;
            let name = entry.file_name();
            let (from, to) = (entry.path(), dst.join(&name));
            let kind = entry.file_type().map_err(io(&from))?;
            if top && name == "meta.redb" && !with_meta {
                continue;
            }
            if kind.is_dir() {
                walk(&from, &to, link || (top && name == "objects"), false, with_meta)?;
            } else if link && std::fs::hard_link(&from, &to).is_ok() {
            } else {
                std::fs::copy(&from, &to).map_err(io(&from))?;
            }
        }
        Ok(())
    }
    walk(src, dst, false, true, with_meta)
}

/// Write `bytes` as a content-addressed object of the index at `dir` (temporary name, then
/// rename, so a reader never sees half an object); its id.
pub fn put_object(dir: &Path, bytes: &[u8]) -> Result<ObjectId, OracleError> {
    let id = ObjectId::of(bytes);
    let path = id.path_in(dir);
    if path.exists() {
        return Ok(id);
    }
    let parent = path.parent().unwrap_or(dir);
    std::fs::create_dir_all(parent).map_err(io(parent))?;
    crate::replace_file(&path, bytes).map_err(io(&path))?;
    Ok(id)
}

/// Name `new` instead of `old` as the output of `clip`'s `hand3d` instance in `root`, so the
/// root's record of the build matches the clip table.
fn replace_hand3d_output(root: &mut RootManifest, clip: &rpx_core::index::manifest::ClipRecord, old: ObjectId, new: ObjectId) {
    let Some(tree) = root.recordings.iter_mut().find(|r| r.name == clip.recording) else { return };
    for inst in tree.stages.get_mut("hand3d").into_iter().flatten().filter(|i| i.clip == Some(clip.index)) {
        if inst.outputs.first() == Some(&old) {
            inst.outputs[0] = new;
        }
    }
}

/// Write `root` into the index at `dir` and point dataset `dataset`'s ref at it (temporary
/// file, then rename, so a reader sees the old root or the new one); the root's id.
fn publish_root(dir: &Path, dataset: &str, root: &RootManifest) -> Result<ObjectId, OracleError> {
    let root_id = put_object(dir, &root.to_bytes())?;
    let refp = ref_path(dir, dataset);
    crate::replace_file(&refp, root_id.to_string().as_bytes()).map_err(io(&refp))?;
    Ok(root_id)
}

/// The true joints of `frames` in the camera frame of `first`, filling a frame without a true
/// hand from the nearest one that has one; `(joints, filled)`, or None when no frame has a hand.
fn true_joints(first: &FrameTruth, frames: &[&FrameTruth]) -> Option<(Vec<[[f32; 3]; 21]>, usize)> {
    let per: Vec<Option<[[f32; 3]; 21]>> = frames.iter().map(|f| hand_in_first(first, f).map(|j| j.map(|p| [p.x as f32, p.y as f32, p.z as f32]))).collect();
    let have: Vec<usize> = (0..per.len()).filter(|&i| per[i].is_some()).collect();
    if have.is_empty() {
        return None;
    }
    let mut filled = 0;
    let joints = (0..per.len())
        .map(|i| match per[i] {
            Some(j) => j,
            None => {
                filled += 1;
                let near = have.iter().copied().min_by_key(|&h| h.abs_diff(i)).unwrap_or(have[0]);
                per[near].unwrap_or([[0.0; 3]; 21])
            }
        })
        .collect();
    Some((joints, filled))
}

/// The truth of `clip`'s first frame, whose camera frame its hand trajectory M is expressed in.
fn clip_first_frame<'t>(truth: &'t Truth, clip: &rpx_core::index::manifest::ClipRecord) -> Result<&'t FrameTruth, String> {
    truth.frame_at(clip.start_ns).ok_or_else(|| format!("the clip's first frame ({} ns) is no frame of the ground truth (another recording?)", clip.start_ns))
}

/// Write the oracle copy of dataset `dataset` of the index at `src` into `dst`, using `truth`
/// (the ground truth of the recording the index was built from).
pub fn write_oracle_index(src: &Path, dst: &Path, dataset: &str, truth: &Truth) -> Result<OracleSummary, OracleError> {
    let index = Index::open(src, Some(dataset))?;
    copy_index(src, dst, false)?;
    let mut root: RootManifest = index.root().clone();
    let mut table = ClipTable { format: rpx_core::index::manifest::FORMAT, clips: index.clips().to_vec() };
    let mut summary = OracleSummary::default();
    for clip in &mut table.clips {
        let name = format!("{}#{}", clip.recording, clip.index);
        let cerr = |msg: String| OracleError::Clip { clip: name.clone(), msg };
        if let Some(old) = clip.trajectory {
            let doc = HandTrajectoryDoc::from_bytes(&index.object(&old)?, &old.to_string())?;
            let frames: Vec<&FrameTruth> = doc.timestamps_ns.iter().map(|t| truth.frame_at(*t).ok_or_else(|| cerr(format!("hand trajectory timestamp {t} ns is no frame of the ground truth (another recording?)")))).collect::<Result<_, _>>()?;
            // M is in the clip's first camera frame, which the trajectory need not start at
            // (hand3d's lead_in = "drop").
            let first = clip_first_frame(truth, clip).map_err(cerr)?;
            let Some((joints, filled)) = true_joints(first, &frames) else { continue };
            let n = joints.len();
            let new = HandTrajectoryDoc { joints, measured: vec![true; n], residual_m: vec![0.0; n], ..doc };
            let id = put_object(dst, &new.to_bytes())?;
            summary.trajectories += 1;
            summary.filled_frames += filled;
            clip.trajectory = Some(id);
            replace_hand3d_output(&mut root, clip, old, id);
        }
        // The camera trajectory (the stabilise stage's output), for the record: the executor
        // reads only M, but the oracle index should not carry an estimate it claims is true.
        let Some(tree) = root.recordings.iter_mut().find(|r| r.name == clip.recording) else { continue };
        for inst in tree.stages.get_mut("stabilise").into_iter().flatten().filter(|i| i.clip == Some(clip.index)) {
            let Some(old) = inst.outputs.first().copied() else { continue };
            let doc = CameraTrajectoryDoc::from_bytes(&index.object(&old)?, &old.to_string())?;
            let frames: Vec<&FrameTruth> = doc.timestamps_ns.iter().map(|t| truth.frame_at(*t).ok_or_else(|| cerr(format!("camera trajectory timestamp {t} ns is no frame of the ground truth")))).collect::<Result<_, _>>()?;
            let Some(first) = frames.first() else { continue };
            let poses: Vec<_> = frames.iter().map(|f| relative(first, f)).collect();
            let new = CameraTrajectoryDoc {
                rotation_wxyz: poses.iter().map(|p| [p.rotation.w, p.rotation.i, p.rotation.j, p.rotation.k]).collect(),
                translation_m: poses.iter().map(|p| p.translation.vector.into()).collect(),
                ..doc
            };
            inst.outputs[0] = put_object(dst, &new.to_bytes())?;
            summary.camera_trajectories += 1;
        }
    }
    root.clips = Some(put_object(dst, &table.to_bytes())?);
    root.pipeline = format!("{} (oracle: hand3d and stabilise replaced by ground truth)", root.pipeline);
    let root_id = publish_root(dst, dataset, &root)?;
    summary.root = root_id.to_string();
    Ok(summary)
}

/// The live scene an aligned index is written for: the task and, in the live world, the head
/// camera's and the task object's poses.
#[derive(Debug, Clone)]
pub struct LiveScene {
    pub task: String,
    /// T_world_camera of the live head camera.
    pub camera: Isometry3<f64>,
    /// T_world_object of the live task object.
    pub object: Isometry3<f64>,
}

impl LiveScene {
    /// The true demonstration → live transform: a clip's first camera (T_world_camera) into the
    /// live camera, carried by the demo's task object (T_world_object, at rest before the hand
    /// reaches it) onto the live one: `T_cam_live⁻¹ · T_obj_live · T_obj_demo⁻¹ · T_cam_first`.
    pub fn from_demo(&self, first_camera: &Isometry3<f64>, demo_object: &Isometry3<f64>) -> Isometry3<f64> {
        self.camera.inverse() * self.object * demo_object.inverse() * first_camera
    }
}

/// What [`write_aligned_index`] kept.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AlignedSummary {
    /// Clips of the live task, their trajectories moved into the live camera frame.
    pub clips: usize,
    pub root: String,
}

/// The perception-free upper bound of the executor's lower half: from the oracle index `src`
/// (true hand joints in each clip's true first camera frame), a copy holding only the clips of
/// `live.task` whose hand trajectories are carried by the *true* object alignment into the
/// live camera frame: `T_cam_live⁻¹ · T_obj_live · T_obj_demo⁻¹ · T_cam_first · M`. Replayed
/// without alignment (`rpx-exec --imitate replay`), it measures what gripper mapping, IK, safety
/// and control achieve when retrieval, hand tracking, stabilisation and keypoints are perfect.
/// The demo's object pose is its first true pose in the clip (the object is at rest before the
/// hand reaches it); clips without one are dropped.
pub fn write_aligned_index(src: &Path, dst: &Path, dataset: &str, truth: &Truth, live: &LiveScene) -> Result<AlignedSummary, OracleError> {
    let index = Index::open(src, Some(dataset))?;
    copy_index(src, dst, false)?;
    let mut root: RootManifest = index.root().clone();
    let mut kept = Vec::new();
    let mut rows = Vec::new();
    for (row, clip) in index.clips().iter().enumerate() {
        let name = format!("{}#{}", clip.recording, clip.index);
        let cerr = |msg: String| OracleError::Clip { clip: name.clone(), msg };
        let same_task = truth.best_task(clip.start_ns, clip.end_ns).is_some_and(|(s, _)| s.label == live.task || crate::evaluate::task_of_label(&s.label).is_some_and(|k| k.name() == live.task));
        let Some(traj) = clip.trajectory.filter(|_| same_task) else { continue };
        let doc = HandTrajectoryDoc::from_bytes(&index.object(&traj)?, &traj.to_string())?;
        let frames: Vec<&FrameTruth> = doc.timestamps_ns.iter().map(|t| truth.frame_at(*t).ok_or_else(|| cerr(format!("timestamp {t} ns is no frame of the ground truth")))).collect::<Result<_, _>>()?;
        let first = clip_first_frame(truth, clip).map_err(cerr)?;
        let Some(object) = frames.iter().find_map(|f| f.object) else { continue };
        let to_live = live.from_demo(&first.camera, &object);
        let joints = doc.joints.iter().map(|j| j.map(|p| {
            let q = to_live * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })).collect();
        let id = put_object(dst, &HandTrajectoryDoc { joints, ..doc }.to_bytes())?;
        replace_hand3d_output(&mut root, clip, traj, id);
        kept.push(rpx_core::index::manifest::ClipRecord { trajectory: Some(id), ..clip.clone() });
        rows.push(row);
    }
    let clips = kept.len();
    // Every per-clip array keeps the kept clips' rows (the caption embeddings).
    for (name, aref) in root.arrays.iter_mut() {
        let arr = index.f32_array(name)?;
        let mut bytes = Vec::new();
        for &r in &rows {
            let values = arr.row(r).ok_or_else(|| OracleError::Clip { clip: format!("row {r}"), msg: format!("array `{name}` has no row {r}") })?;
            bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        }
        aref.shape[0] = rows.len() as u64;
        aref.object = put_object(dst, &bytes)?;
    }
    root.clips = Some(put_object(dst, &ClipTable { format: rpx_core::index::manifest::FORMAT, clips: kept }.to_bytes())?);
    root.pipeline = format!("{} (aligned oracle: {} clips carried into the live camera by the true object poses)", root.pipeline, live.task);
    let root_id = publish_root(dst, dataset, &root)?;
    Ok(AlignedSummary { clips, root: root_id.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
    use rpx_core::index::manifest::{ClipRecord, InstanceRef, RecordingTree, FORMAT};
    use rpx_core::recording::TaskSegment;
    use std::collections::BTreeMap;

    /// A one-clip index (recording "rec.mcap", dataset "d") whose hand trajectory is the truth
    /// plus 3 cm, and whose camera trajectory is the identity; and the matching truth.
    fn fixture(dir: &Path) -> (Truth, ObjectId) {
        fixture_from(dir, 0)
    }

    /// [`fixture`] with the hand trajectory starting at frame `from` (hand3d's lead_in = "drop"
    /// where the hand was measured first there); the clip still starts at frame 0.
    fn fixture_from(dir: &Path, from: usize) -> (Truth, ObjectId) {
        let frames: Vec<FrameTruth> = (0..4)
            .map(|i| {
                let cam = Isometry3::from_parts(Translation3::new(0.02 * i as f64, 0.0, 1.0), UnitQuaternion::from_euler_angles(0.0, 0.05 * i as f64, 0.0));
                let hand = std::array::from_fn(|j| [0.01 * j as f32, -0.1 + 0.01 * i as f32, 0.6]);
                FrameTruth { timestamp_ns: 1_000 + i * 66_000_000, camera: cam, hand: (i != 2).then_some(hand), object: None }
            })
            .collect();
        let ts: Vec<u64> = frames.iter().map(|f| f.timestamp_ns).collect();
        let truth = Truth::from_parts(frames, vec![]);
        let clip_id = put_object(dir, b"clip").unwrap();
        let est = HandTrajectoryDoc { format: 1, clip: clip_id, handedness: "right".into(), frames: (from as u64..4).collect(), timestamps_ns: ts[from..].to_vec(), joints: vec![[[0.03, 0.0, 0.6]; 21]; 4 - from], measured: [true, true, false, true][from..].to_vec(), residual_m: vec![0.004; 4 - from] };
        let traj = put_object(dir, &est.to_bytes()).unwrap();
        let cam = CameraTrajectoryDoc { format: 1, clip: clip_id, frames: vec![0, 1, 2, 3], timestamps_ns: ts, rotation_wxyz: vec![[1.0, 0.0, 0.0, 0.0]; 4], translation_m: vec![[0.0; 3]; 4], tracked: vec![100; 4], inliers: vec![90; 4] };
        let cam = put_object(dir, &cam.to_bytes()).unwrap();
        let clip = ClipRecord { id: clip_id, recording: "rec.mcap".into(), index: 0, start_ns: 1_000, end_ns: 1_000 + 3 * 66_000_000, first_frame: 0, last_frame: 3, caption: Some("grasp".into()), primitive: Some("grasp".into()), trajectory: Some(traj), descriptors: None };
        let table = put_object(dir, &ClipTable { format: FORMAT, clips: vec![clip] }.to_bytes()).unwrap();
        let mut stages = BTreeMap::new();
        stages.insert("hand3d".to_string(), vec![InstanceRef { key: ObjectId::of(b"k1"), clip: Some(0), outputs: vec![traj] }]);
        stages.insert("stabilise".to_string(), vec![InstanceRef { key: ObjectId::of(b"k2"), clip: Some(0), outputs: vec![cam] }]);
        let root = RootManifest { format: FORMAT, dataset: "d".into(), pipeline: "p".into(), complete: true, recordings: vec![RecordingTree { name: "rec.mcap".into(), source: ObjectId::of(b"rec"), stages }], clips: Some(table), arrays: BTreeMap::new() };
        let root = put_object(dir, &root.to_bytes()).unwrap();
        std::fs::create_dir_all(dir.join("refs")).unwrap();
        std::fs::write(ref_path(dir, "d"), root.to_string()).unwrap();
        std::fs::write(dir.join("meta.redb"), b"not copied").unwrap();
        (truth, traj)
    }

    #[test]
    fn aligned_index_carries_the_task_clips_by_the_true_object_poses() {
        let tmp = tempfile::tempdir().unwrap();
        let (src, oracle, aligned) = (tmp.path().join("index"), tmp.path().join("oracle"), tmp.path().join("aligned"));
        let (truth, _) = fixture(&src);
        // The demo's object stands at (0.5, 0, 0) turned a quarter about z; the live one at
        // (0.7, 0.1, 0) unturned, seen by a camera 1 m above the world origin.
        let demo_obj = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let frames: Vec<FrameTruth> = truth.frames.iter().map(|f| FrameTruth { object: Some(demo_obj), ..f.clone() }).collect();
        let end = frames.last().unwrap().timestamp_ns;
        let truth = Truth::from_parts(frames, vec![TaskSegment { label: "t".into(), start_ns: 0, end_ns: end }]);
        write_oracle_index(&src, &oracle, "d", &truth).unwrap();
        let live = LiveScene { task: "t".into(), camera: Isometry3::translation(0.0, 0.0, 1.0), object: Isometry3::translation(0.7, 0.1, 0.0) };
        let s = write_aligned_index(&oracle, &aligned, "d", &truth, &live).unwrap();
        assert_eq!(s.clips, 1);
        let idx = Index::open(&aligned, Some("d")).unwrap();
        assert_eq!(idx.root_id().to_string(), s.root);
        let doc = idx.trajectory(&idx.clips()[0]).unwrap().unwrap();
        let first = &truth.frames[0];
        let want = hand_in_first(first, &truth.frames[1]).unwrap();
        let to_live = live.camera.inverse() * live.object * demo_obj.inverse() * first.camera;
        for (p, g) in doc.joints[1].iter().zip(&want) {
            let g = to_live * g;
            assert!((Point3::new(p[0] as f64, p[1] as f64, p[2] as f64) - g).norm() < 1e-5);
        }
        // Another task keeps no clip.
        let other = LiveScene { task: "other".into(), ..live };
        assert_eq!(write_aligned_index(&oracle, &tmp.path().join("none"), "d", &truth, &other).unwrap().clips, 0);
    }

    #[test]
    fn oracle_index_carries_the_true_hand_in_the_true_first_frame() {
        let tmp = tempfile::tempdir().unwrap();
        let (src, dst) = (tmp.path().join("index"), tmp.path().join("oracle"));
        let (truth, old_traj) = fixture(&src);
        let s = write_oracle_index(&src, &dst, "d", &truth).unwrap();
        assert_eq!((s.trajectories, s.camera_trajectories, s.filled_frames), (1, 1, 1));

        let oracle = Index::open(&dst, Some("d")).unwrap();
        assert_eq!(oracle.root_id().to_string(), s.root);
        assert!(oracle.root().pipeline.contains("oracle"));
        let clip = &oracle.clips()[0];
        assert_ne!(clip.trajectory, Some(old_traj));
        let doc = oracle.trajectory(clip).unwrap().unwrap();
        assert_eq!(doc.measured, vec![true; 4]);
        for (i, joints) in doc.joints.iter().enumerate() {
            // Frame 2 has no true hand: filled from a neighbour (frame 1 or 3).
            let f = if i == 2 { 1 } else { i };
            let want = hand_in_first(&truth.frames[0], &truth.frames[f]).unwrap();
            for (p, g) in joints.iter().zip(&want) {
                assert!((Point3::new(p[0] as f64, p[1] as f64, p[2] as f64) - g).norm() < 1e-5, "frame {i}");
            }
        }
        // Frame 3's true hand, in the first camera: the camera moved 6 cm, so it is not the raw joint.
        assert!((doc.joints[3][0][0] - 0.0).abs() > 0.01);
        // The root's hand3d instance names the new document; the copy verifies object by object.
        let tree = &oracle.root().recordings[0];
        assert_eq!(tree.stages["hand3d"][0].outputs[0], clip.trajectory.unwrap());
        let cam = CameraTrajectoryDoc::from_bytes(&oracle.object(&tree.stages["stabilise"][0].outputs[0]).unwrap(), "cam").unwrap();
        assert!((cam.translation_m[3][0] - 0.06).abs() < 1e-9, "{:?}", cam.translation_m);
        assert!(!dst.join("meta.redb").exists());
        // The source is untouched.
        let before = Index::open(&src, Some("d")).unwrap();
        assert_eq!(before.clips()[0].trajectory, Some(old_traj));
        // Writing over an existing directory is refused.
        assert!(matches!(write_oracle_index(&src, &dst, "d", &truth), Err(OracleError::Exists { .. })));
    }

    #[test]
    fn an_oracle_trajectory_that_starts_late_is_still_in_the_clips_first_camera() {
        let tmp = tempfile::tempdir().unwrap();
        let (src, dst) = (tmp.path().join("index"), tmp.path().join("oracle"));
        let (truth, _) = fixture_from(&src, 1);
        write_oracle_index(&src, &dst, "d", &truth).unwrap();
        let oracle = Index::open(&dst, Some("d")).unwrap();
        let doc = oracle.trajectory(&oracle.clips()[0]).unwrap().unwrap();
        assert_eq!(doc.frames, vec![1, 2, 3]);
        // Frame 3's hand in frame 0's camera (not frame 1's: the camera moved 2 cm between them).
        let want = hand_in_first(&truth.frames[0], &truth.frames[3]).unwrap();
        let wrong = hand_in_first(&truth.frames[1], &truth.frames[3]).unwrap();
        let p = doc.joints[2][0];
        let p = Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        assert!((p - want[0]).norm() < 1e-5 && (p - wrong[0]).norm() > 0.01, "{p:?}");
    }

    #[test]
    fn a_clip_outside_the_truth_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let src = tmp.path().join("index");
        let (truth, _) = fixture(&src);
        let other = Truth::from_parts(truth.frames[..1].to_vec(), vec![]);
        let e = write_oracle_index(&src, &tmp.path().join("o"), "d", &other).unwrap_err();
        assert!(e.to_string().contains("rec.mcap#0") && e.to_string().contains("no frame of the ground truth"), "{e}");
    }
}
