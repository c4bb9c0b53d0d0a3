//! `rpx-sim record-human`: a synthetic first-person recording is deterministic per seed, readable
//! by `rpx-build inspect` and the recording reader, and its ground truth agrees with what was
//! rendered (task segments cover the hand-visible frames, depth at the true joints lands on
//! them, device hand tracking is close to the truth with dropouts). Small images keep it fast.
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use rpx_core::camera::CameraIntrinsics;
use rpx_core::recording::ground_truth::{GroundTruth, GroundTruthReader};
use rpx_core::recording::{HandsSample, ReadOptions, Recording, TaskSegment};

fn record(tasks: &str, seed: u64, out: &Path) {
    let st = Command::new(rpx::bin("rpx-sim"))
        .args(["record-human", "--tasks", tasks, "--demos-per-task", "1", "--seed", &seed.to_string()])
        .args(["--width", "160", "--height", "120", "--fps", "10", "--no-progress", "-o"])
        .arg(out)
        .status()
        .expect("run rpx-sim");
    assert!(st.success(), "rpx-sim record-human failed");
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"), dir.path().join("c.mcap"));
    record("turn_on_light", 5, &a);
    record("turn_on_light", 5, &b);
    record("turn_on_light", 6, &c);
    let (a, b, c) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), std::fs::read(c).unwrap());
    assert!(a.len() > 100_000, "recording too small: {} bytes", a.len());
    assert!(a == b, "same seed must give byte-identical recordings");
    assert!(a != c, "different seeds must differ");
}

/// Pixel of a camera-frame point, if inside the image.
fn pixel(k: &CameraIntrinsics, p: [f32; 3]) -> Option<(u32, u32)> {
    if p[2] <= 0.05 {
        return None;
    }
    let [u, v] = k.project([p[0] as f64, p[1] as f64, p[2] as f64])?;
    let (u, v) = (u.round(), v.round());
    (u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64).then_some((u as u32, v as u32))
}

#[test]
fn recording_is_readable_and_ground_truth_matches_the_render() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.mcap");
    record("grasp_can,push_rack", 11, &path);

    // rpx-build inspect lists the topics.
    let out = Command::new(rpx::bin("rpx-build")).arg("inspect").arg(&path).output().expect("run rpx-build inspect");
    assert!(out.status.success(), "inspect failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for topic in ["/camera/color/image", "/camera/depth/image", "/device/hands", "/device/pose", "/groundtruth/hands", "/groundtruth/task"] {
        assert!(text.contains(topic), "inspect output lacks {topic}:\n{text}");
    }

    // Ground truth, by timestamp.
    let mut segments: Vec<TaskSegment> = Vec::new();
    let mut gt_hands: HashMap<u64, HandsSample> = HashMap::new();
    let mut gt_poses = 0;
    let mut cameras: HashMap<u64, rpx_core::recording::StampedPose> = HashMap::new();
    let mut objects: HashMap<u64, rpx_core::recording::ObjectPoses> = HashMap::new();
    for g in GroundTruthReader::open(&path).unwrap() {
        match g.unwrap() {
            GroundTruth::Task(s) => segments.push(s),
            GroundTruth::Hands(h) => {
                gt_hands.insert(h.timestamp_ns, h);
            }
            GroundTruth::CameraPose(p) => {
                gt_poses += 1;
                cameras.insert(p.timestamp_ns, p);
            }
            GroundTruth::Objects(o) => {
                objects.insert(o.timestamp_ns, o);
            }
        }
    }
    // Where the hand first appears, the can stands on the table at its scene placement, in view:
    // keypoints and descriptors are computed from that first frame (a world left in the demo's
    // end state once kept it where the hand had carried it, under the table's edge).
    let grasp = segments.iter().find(|s| s.label == "grasp the can").expect("a grasp-can segment");
    let can = objects[&grasp.start_ns].objects.iter().find(|o| o.name == "can").expect("the can's ground-truth pose");
    let p = can.pose.position;
    assert!(p[2] > rpx_sim::scene::TABLE_TOP_Z && p[2] < rpx_sim::scene::TABLE_TOP_Z + 0.15, "the can is not on the table at the segment's start: {p:?}");
    let cam = &cameras[&grasp.start_ns].pose;
    let (q, t) = (cam.orientation, cam.position);
    let cam = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(t[0], t[1], t[2]), nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])));
    let c = cam.inverse() * nalgebra::Point3::new(p[0], p[1], p[2]);
    let k = Recording::open_with(&path, ReadOptions::default()).unwrap().frames().unwrap().next().unwrap().unwrap().intrinsics;
    assert!(pixel(&k, [c.x as f32, c.y as f32, c.z as f32]).is_some(), "the can is out of view at the segment's start (camera frame {c:?})");
    assert_eq!(segments.len(), 2, "one task segment per demo: {segments:?}");
    let labels: Vec<&str> = segments.iter().map(|s| s.label.as_str()).collect();
    assert!(labels.contains(&"grasp the can") && labels.contains(&"push the rack into the dishwasher"), "{labels:?}");

    let rec = Recording::open_with(&path, ReadOptions::default()).unwrap();
    let device: HashMap<u64, HandsSample> =
        rec.device_streams().unwrap().filter_map(|s| match s.unwrap() {
            rpx_core::recording::DeviceSample::Hands(h) => Some((h.timestamp_ns, h)),
            _ => None,
        })
        .collect();
    let (mut frames, mut visible, mut covered) = (0u64, 0u64, 0u64);
    let mut visible_ts = Vec::new();
    let (mut depth_ok, mut depth_n) = (0u64, 0u64);
    let mut per_joint = [(0u64, 0u64); 21];
    let (mut dev_err_sum, mut dev_err_n, mut dev_max, mut dropouts, mut trackable) = (0.0f64, 0u64, 0.0f64, 0u64, 0u64);
    for f in rec.frames().unwrap() {
        let f = f.unwrap();
        frames += 1;
        let k = f.intrinsics;
        let hand = &gt_hands.get(&f.timestamp_ns).expect("ground-truth hands at every frame").hands[0];
        let pix: Vec<Option<(u32, u32)>> = hand.joints.iter().map(|j| pixel(&k, *j)).collect();
        let n_in = pix.iter().filter(|p| p.is_some()).count();
        if n_in == 0 {
            continue;
        }
        visible += 1;
        visible_ts.push(f.timestamp_ns);
        if segments.iter().any(|s| s.start_ns <= f.timestamp_ns && f.timestamp_ns <= s.end_ns) {
            covered += 1;
        }
        // Depth at a visible, unoccluded finger joint back-projects onto it (the finger joints
        // sit inside phalanges of 6.5–11.5 mm radius; the wrist and MCPs are deeper in the hand).
        for (idx, (j, p)) in hand.joints.iter().zip(&pix).enumerate() {
            if !FINGER_JOINTS.contains(&idx) {
                continue;
            }
            let Some((u, v)) = p else { continue };
            let Some(d) = f.depth.metres_at(*u, *v) else { continue };
            if (d as f64) < p_z(j) - 0.010 {
                // More than a finger's half thickness in front: another finger or the object
                // occludes this joint.
                continue;
            }
            let q = k.back_project(*u as f64, *v as f64, d as f64);
            let e = ((q[0] - j[0] as f64).powi(2) + (q[1] - j[1] as f64).powi(2) + (q[2] - j[2] as f64).powi(2)).sqrt();
            depth_n += 1;
            per_joint[idx].1 += 1;
            // Within the thickest phalanx's radius (the thumb's, 11.5 mm) of the joint: the seen
            // surface is the phalanx around it, a pixel-rounding off its centre (the fingers
            // wrapped round a can are seen side-on, their samples 9–10 mm in front, 10–11 mm off).
            if e < 0.012 {
                depth_ok += 1;
                per_joint[idx].0 += 1;
            }
        }
        // Device tracking against the truth.
        if n_in >= 12 {
            trackable += 1;
            match device.get(&f.timestamp_ns).and_then(|s| s.hands.first()) {
                None => dropouts += 1,
                Some(d) => {
                    for (a, b) in d.joints.iter().zip(&hand.joints) {
                        let e = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() as f64;
                        dev_err_sum += e;
                        dev_err_n += 1;
                        dev_max = dev_max.max(e);
                    }
                }
            }
        }
    }
    assert_eq!(frames, gt_poses, "one synchronised frame per ground-truth camera pose");
    assert!(frames > 100, "{frames} frames");
    assert!(visible > 20 && visible < frames, "hand visible in {visible} of {frames} frames");
    let coverage = covered as f64 / visible as f64;
    assert!(coverage >= 0.95, "segments cover {coverage:.3} of the hand-visible frames");
    // Hand-free frames between the two segments.
    let mut segs = segments.clone();
    segs.sort_by_key(|s| s.start_ns);
    let gap: Vec<u64> = gt_hands.keys().copied().filter(|t| *t > segs[0].end_ns && *t < segs[1].start_ns).collect();
    assert!(gap.len() >= 10, "only {} frames between the segments", gap.len());
    assert!(gap.iter().all(|t| !visible_ts.contains(t)), "a hand is visible between the segments");
    // Depth consistency.
    assert!(depth_n > 100, "only {depth_n} unoccluded joint samples");
    let frac = depth_ok as f64 / depth_n as f64;
    assert!(frac >= 0.95, "depth at the true joints is within 12 mm of them for only {frac:.3} of {depth_n} samples (per joint ok/n: {per_joint:?})");
    // Device hands: close to the truth, with dropouts.
    let mean = dev_err_sum / dev_err_n.max(1) as f64;
    assert!(dev_err_n > 0 && mean < 0.03 && dev_max < 0.10, "device hand error mean {mean} m, max {dev_max} m");
    assert!(dropouts > 0 && (dropouts as f64) < 0.5 * trackable as f64, "{dropouts} dropouts in {trackable} trackable frames");
}

/// MediaPipe joints inside a phalanx: thumb IP and tip, the fingers' PIP, DIP and tip.
const FINGER_JOINTS: [usize; 14] = [3, 4, 6, 7, 8, 10, 11, 12, 14, 15, 16, 18, 19, 20];

fn p_z(j: &[f32; 3]) -> f64 {
    j[2] as f64
}

#[test]
fn unknown_task_is_a_clear_error() {
    let out = Command::new(rpx::bin("rpx-sim"))
        .args(["record-human", "--tasks", "grasp_can,juggle", "-o", "/dev/null"])
        .output()
        .expect("run rpx-sim");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown task") && err.contains("juggle") && err.contains("wipe_marker"), "{err}");
}
