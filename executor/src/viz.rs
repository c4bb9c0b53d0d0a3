//! What a plan looked like, for people: the geometry [`crate::pipeline::plan_command`] computed
//! ([`PlanScene`], always kept in [`crate::pipeline::Planned::scene`]) and, with the `rrd`
//! feature (on by default), a [Rerun](https://rerun.io) recording of it ([`record_plan`], what
//! `rpx-exec --rrd plan.rrd` writes) and a reader of such recordings ([`read_rrd`]).
//!
//! The recording holds, by entity path (open it with `rerun plan.rrd`, Rerun 0.36 or newer):
//!
//! | entity | what | frame / timeline |
//! |---|---|---|
//! | `world` | view coordinates (Z up) | robot base frame: everything under `world/` except `world/camera/**` |
//! | `world/camera` | camera-to-base transform (`Observation::camera_to_base`) | |
//! | `world/camera/image` | pinhole intrinsics and the live RGB image | live camera (optical: x right, y down, z forward) |
//! | `world/camera/image/depth` | the live depth image (metres) | live camera |
//! | `world/camera/image/keypoints` | the live keypoints' pixels, labelled `k0…` | image pixels |
//! | `world/keypoints/live` | the K live keypoints (rejected matches left out), labelled `k0…` | base |
//! | `world/keypoints/demos/<i>` | demo *i*'s first-frame keypoints moved by its fit onto the live scene | base |
//! | `world/demos/<i>/wrist`, `…/index_tip` | demo *i*'s hand path after alignment (grey: rejected) | base |
//! | `world/hand/predicted/wrist`, `…/index_tip` | the imitated hand's path (J_live) | base |
//! | `world/hand/predicted/skeleton` | the imitated hand's 21 joints as bone line strips | base, timeline `hand_pose` |
//! | `world/gripper/poses` | the gripper poses as axis arrows (x red, y green, z = approach blue) | base |
//! | `world/gripper/path` | their positions, green open / red closed | base |
//! | `world/robot/grip_site` | the grip site by forward kinematics of the plan's joint samples (axes) | base, timeline `plan_time` |
//! | `world/robot/grip_site_path` | the whole grip-site path | base |
//! | `world/robot/arm` | the arm's joint origins as a line strip (every 5th sample) | base, timeline `plan_time` |
//! | `demos/<i>/keypoints`, `demos/<i>/index_tip` | demo *i*'s keypoints and hand path as recorded | demo *i*'s first camera frame |
//! | `robot/joints/right_j0…6` | joint angles (rad) | timeline `plan_time` |
//! | `robot/gripper/closed` | gripper command (0 open, 1 closed) | timeline `plan_time` |
//! | `plan/summary` | the command, retrieved clips, demo fits and step times (markdown) | |
//!
//! Demo *i* is the *i*-th retrieved clip (`Planned::retrieval.clips`, `Planned::fits`).
//!
//! ```no_run
//! # #[cfg(feature = "rrd")] {
//! use rpx_executor::{observation::Observation, pipeline, viz};
//! let index = rpx_core::index::Index::open(std::path::Path::new(".rpx/index"), None)?;
//! let models = pipeline::Models::from_env()?;
//! let obs = Observation::from_recording(std::path::Path::new("obs.mcap"))?;
//! let planned = pipeline::plan_command(&index, &models, &obs, "grasp the can", &Default::default(), &mut |_| {})?;
//! viz::record_plan(std::path::Path::new("plan.rrd"), &obs, &planned, models.robot())?;
//! let contents = viz::read_rrd(std::path::Path::new("plan.rrd"))?;
//! assert!(contents.entities.contains_key("world/robot/grip_site"));
//! # }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use rpx_core::geometry::Pose;
use rpx_core::hand::{Finger, HandJoint, HandPose, NUM_JOINTS};
use serde::Serialize;

use crate::gripper::GripperPose;
use crate::imitate::{DemoFit, Demonstration};

/// A rigid pose as plain numbers (for JSON): translation (m) and unit quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseRecord {
    pub translation: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
}

impl From<&Pose> for PoseRecord {
    fn from(p: &Pose) -> Self {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        Self { translation: [t.x, t.y, t.z], quaternion_xyzw: [q.i, q.j, q.k, q.w] }
    }
}

impl PoseRecord {
    pub fn to_pose(&self) -> Pose {
        let [x, y, z] = self.translation;
        let [i, j, k, w] = self.quaternion_xyzw;
        Pose::from_parts(nalgebra::Translation3::new(x, y, z), nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, i, j, k)))
    }
}

/// One retrieved demonstration's geometry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DemoScene {
    pub label: String,
    /// The K keypoints in the clip's first camera frame (Λ_c); `None` where its depth was invalid.
    pub keypoints: Vec<Option<[f64; 3]>>,
    /// The imitator's demonstration-camera → live-camera transform; `None` when it found none.
    pub to_live: Option<PoseRecord>,
    /// Whether the imitator left this demonstration out of the combination.
    pub rejected: bool,
    /// Wrist and index-fingertip paths in the clip's first camera frame, as recorded.
    pub wrist: Vec<[f64; 3]>,
    pub index_tip: Vec<[f64; 3]>,
}

impl DemoScene {
    /// The wrist or index-tip path carried into the live camera frame by `to_live` (empty
    /// without a transform): the demonstration after alignment.
    pub fn aligned(&self, path: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let Some(t) = self.to_live.map(|t| t.to_pose()) else { return Vec::new() };
        path.iter().map(|p| arr(&(t * nalgebra::Point3::from(*p)))).collect()
    }
}

/// A gripper pose in the robot base frame and its opening (0 closed … 1 open).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GripperSample {
    pub pose: PoseRecord,
    pub opening: f64,
}

/// The intermediate geometry of a plan that the plan itself does not carry, kept for
/// visualisation and reports.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct PlanScene {
    /// Per retrieved clip, in retrieval order.
    pub demos: Vec<DemoScene>,
    /// J_live: the imitated hand's 21 joints per pose, live camera frame, and each pose's time (s).
    pub predicted_hand: Vec<[[f64; 3]; NUM_JOINTS]>,
    pub predicted_times_s: Vec<f64>,
    /// The gripper poses the IK followed (before densification), base frame.
    pub gripper_poses: Vec<GripperSample>,
}

fn arr(p: &nalgebra::Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn joint(h: &HandPose, j: HandJoint) -> [f64; 3] {
    arr(&h.point(j))
}

impl PlanScene {
    /// From the demonstrations as imitated (their keypoints set), the imitator's fits (matched
    /// by label), the imitated hand poses and the final gripper poses in the base frame.
    pub fn new(demos: &[Demonstration], fits: &[DemoFit], hands: &[HandPose], times_s: &[f64], gripper_in_base: &[GripperPose]) -> Self {
        let demos = demos
            .iter()
            .map(|d| {
                let fit = fits.iter().find(|f| f.label == d.label);
                DemoScene {
                    label: d.label.clone(),
                    keypoints: d.keypoints.iter().map(|k| k.as_ref().map(arr)).collect(),
                    to_live: fit.and_then(|f| f.transform.as_ref()).map(PoseRecord::from),
                    rejected: fit.is_none_or(|f| f.rejected.is_some()),
                    wrist: d.hands.iter().map(|h| joint(h, HandJoint::Wrist)).collect(),
                    index_tip: d.hands.iter().map(|h| joint(h, Finger::Index.tip())).collect(),
                }
            })
            .collect();
        Self {
            demos,
            predicted_hand: hands.iter().map(|h| std::array::from_fn(|j| joint(h, HandJoint::ALL[j]))).collect(),
            predicted_times_s: times_s.to_vec(),
            gripper_poses: gripper_in_base.iter().map(|g| GripperSample { pose: PoseRecord::from(&g.pose), opening: g.opening }).collect(),
        }
    }
}

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("{path}: {msg}")]
    Io { path: std::path::PathBuf, msg: String },
    #[error("rerun: {0}")]
    Rerun(String),
    #[error("{path}: not a readable Rerun recording: {msg}")]
    Decode { path: std::path::PathBuf, msg: String },
}

/// What [`read_rrd`] found in a recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RrdContents {
    /// The recording's application id (`rpx-exec`).
    pub application_id: Option<String>,
    /// Per entity path: the rows logged and the timelines they were logged on.
    pub entities: std::collections::BTreeMap<String, EntityRows>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct EntityRows {
    pub rows: usize,
    pub timelines: std::collections::BTreeSet<String>,
    /// Components logged, e.g. `Points3D:positions`.
    pub components: std::collections::BTreeSet<String>,
}

#[cfg(feature = "rrd")]
pub use self::rrd::{read_rrd, record_plan};

#[cfg(feature = "rrd")]
mod rrd {
    use std::path::Path;

    use rerun::{Color, RecordingStream};

    use super::{EntityRows, PlanScene, RrdContents, VizError};
    use crate::observation::Observation;
    use crate::pipeline::Planned;
    use crate::sawyer::{Sawyer, ARM_JOINTS};
    use rpx_core::geometry::Pose;
    use rpx_core::hand::bones;

    /// Application id of the recordings rpx-exec writes.
    pub const APPLICATION_ID: &str = "rpx-exec";

    /// Demonstration colours, cycled.
    const DEMO_COLOURS: [(u8, u8, u8); 6] = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194)];

    fn rr(e: impl std::fmt::Display) -> VizError {
        VizError::Rerun(e.to_string())
    }

    fn f32x3(p: [f64; 3]) -> [f32; 3] {
        [p[0] as f32, p[1] as f32, p[2] as f32]
    }

    fn in_base(c2b: &Pose, p: [f64; 3]) -> [f32; 3] {
        let q = c2b * nalgebra::Point3::from(p);
        [q.x as f32, q.y as f32, q.z as f32]
    }

    fn transform(p: &Pose) -> rerun::Transform3D {
        let t = p.translation.vector;
        let q = p.rotation.quaternion();
        rerun::Transform3D::from_translation_rotation([t.x as f32, t.y as f32, t.z as f32], rerun::Quaternion::from_xyzw([q.i as f32, q.j as f32, q.k as f32, q.w as f32]))
    }

    fn demo_colour(i: usize, rejected: bool) -> Color {
        if rejected {
            return Color::from_unmultiplied_rgba(150, 150, 150, 160);
        }
        let (r, g, b) = DEMO_COLOURS[i % DEMO_COLOURS.len()];
        Color::from_rgb(r, g, b)
    }

    /// Write the Rerun recording of `planned` (see the module docs for what it holds) to `path`,
    /// atomically: a temporary file renamed into place once complete, so a reader never sees
    /// half a recording. `robot` gives the grip-site and arm poses of the plan's joint samples.
    pub fn record_plan(path: &Path, obs: &Observation, planned: &Planned, robot: &Sawyer) -> Result<(), VizError> {
        let io = |msg: String| VizError::Io { path: path.to_path_buf(), msg };
        let tmp = path.with_extension("rrd.tmp");
        let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID).save(&tmp).map_err(rr)?;
        log_all(&rec, obs, planned, robot)?;
        rec.flush_blocking().map_err(rr)?;
        // Dropping the last handle closes the file sink (it joins its writer thread).
        drop(rec);
        std::fs::rename(&tmp, path).map_err(|e| io(format!("renaming {} into place: {e}", tmp.display())))?;
        Ok(())
    }

    fn log_all(rec: &RecordingStream, obs: &Observation, planned: &Planned, robot: &Sawyer) -> Result<(), VizError> {
        let c2b = obs.camera_to_base;
        let scene: &PlanScene = &planned.scene;
        rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP()).map_err(rr)?;

        // The live camera: pose, intrinsics, RGB and depth.
        let k = &obs.intrinsics;
        let (w, h) = (k.width, k.height);
        rec.log_static("world/camera", &transform(&c2b)).map_err(rr)?;
        rec.log_static(
            "world/camera/image",
            &rerun::Pinhole::from_focal_length_and_resolution([k.fx as f32, k.fy as f32], [w as f32, h as f32]).with_principal_point([k.cx as f32, k.cy as f32]),
        )
        .map_err(rr)?;
        rec.log_static("world/camera/image", &rerun::Image::from_rgb24(obs.rgb.as_raw().clone(), [obs.rgb.width(), obs.rgb.height()])).map_err(rr)?;
        if obs.depth_m.len() == (w as usize) * (h as usize) {
            let bytes: Vec<u8> = obs.depth_m.iter().flat_map(|d| d.to_le_bytes()).collect();
            rec.log_static("world/camera/image/depth", &rerun::DepthImage::from_data_type_and_bytes(bytes, [w, h], rerun::ChannelDatatype::F32).with_meter(1.0)).map_err(rr)?;
        }

        // The live keypoints: pixels on the image, points in the base frame.
        let live: Vec<(usize, &crate::keypoints::LiveKeypoint)> = planned.live_keypoints.iter().enumerate().filter(|(_, l)| l.rejected.is_none()).collect();
        let pixels: Vec<([f32; 2], String)> = live.iter().filter_map(|(i, l)| l.pixel.map(|(u, v)| ([u, v], format!("k{i}")))).collect();
        rec.log_static(
            "world/camera/image/keypoints",
            &rerun::Points2D::new(pixels.iter().map(|p| p.0)).with_labels(pixels.iter().map(|p| p.1.clone())).with_radii([4.0]).with_colors([Color::from_rgb(255, 220, 0)]),
        )
        .map_err(rr)?;
        let points: Vec<([f32; 3], String)> = live.iter().filter_map(|(i, l)| l.point.map(|p| (in_base(&c2b, [p.x, p.y, p.z]), format!("k{i}")))).collect();
        rec.log_static(
            "world/keypoints/live",
            &rerun::Points3D::new(points.iter().map(|p| p.0)).with_labels(points.iter().map(|p| p.1.clone())).with_radii([0.008]).with_colors([Color::from_rgb(255, 220, 0)]),
        )
        .map_err(rr)?;

        // The demonstrations: as recorded (their own first camera frame) and aligned (base).
        for (i, d) in scene.demos.iter().enumerate() {
            let colour = demo_colour(i, d.rejected);
            let kp: Vec<([f64; 3], String)> = d.keypoints.iter().enumerate().filter_map(|(j, p)| p.map(|p| (p, format!("k{j}")))).collect();
            rec.log_static(format!("demos/{i}/keypoints"), &rerun::Points3D::new(kp.iter().map(|p| f32x3(p.0))).with_labels(kp.iter().map(|p| p.1.clone())).with_radii([0.006]).with_colors([colour]))
                .map_err(rr)?;
            rec.log_static(format!("demos/{i}/index_tip"), &rerun::LineStrips3D::new([d.index_tip.iter().map(|p| f32x3(*p)).collect::<Vec<_>>()]).with_colors([colour]).with_labels([d.label.clone()]))
                .map_err(rr)?;
            if let Some(t) = d.to_live.map(|t| t.to_pose()) {
                let moved: Vec<([f32; 3], String)> = kp.iter().map(|(p, l)| (in_base(&c2b, super::arr(&(t * nalgebra::Point3::from(*p)))), l.clone())).collect();
                rec.log_static(format!("world/keypoints/demos/{i}"), &rerun::Points3D::new(moved.iter().map(|p| p.0)).with_labels(moved.iter().map(|p| p.1.clone())).with_radii([0.005]).with_colors([colour]))
                    .map_err(rr)?;
                for (name, path) in [("wrist", &d.wrist), ("index_tip", &d.index_tip)] {
                    let strip: Vec<[f32; 3]> = d.aligned(path).into_iter().map(|p| in_base(&c2b, p)).collect();
                    rec.log_static(format!("world/demos/{i}/{name}"), &rerun::LineStrips3D::new([strip]).with_colors([colour]).with_labels([d.label.clone()]).with_radii([0.002])).map_err(rr)?;
                }
            }
        }

        // The imitated hand: its wrist and index-tip paths, and the skeleton per pose.
        let hand_base: Vec<Vec<[f32; 3]>> = scene.predicted_hand.iter().map(|h| h.iter().map(|p| in_base(&c2b, *p)).collect()).collect();
        let red = Color::from_rgb(220, 30, 30);
        for (name, j) in [("wrist", rpx_core::hand::HandJoint::Wrist), ("index_tip", rpx_core::hand::Finger::Index.tip())] {
            let strip: Vec<[f32; 3]> = hand_base.iter().map(|h| h[j.index()]).collect();
            rec.log_static(format!("world/hand/predicted/{name}"), &rerun::LineStrips3D::new([strip]).with_colors([red]).with_radii([0.003])).map_err(rr)?;
        }
        for (n, h) in hand_base.iter().enumerate() {
            rec.set_time_sequence("hand_pose", n as i64);
            let strips = bones().map(|(a, b)| vec![h[a.index()], h[b.index()]]);
            rec.log("world/hand/predicted/skeleton", &rerun::LineStrips3D::new(strips).with_colors([red]).with_radii([0.002])).map_err(rr)?;
        }
        rec.disable_timeline("hand_pose");

        // The gripper poses: axes as arrows, positions coloured by the opening.
        let mut origins = Vec::new();
        let mut vectors = Vec::new();
        let mut colours = Vec::new();
        for g in &scene.gripper_poses {
            let p = g.pose.to_pose();
            let o = p.translation.vector;
            for (axis, colour) in [(nalgebra::Vector3::x(), Color::from_rgb(230, 40, 40)), (nalgebra::Vector3::y(), Color::from_rgb(40, 200, 40)), (nalgebra::Vector3::z(), Color::from_rgb(40, 90, 230))] {
                let v = p.rotation * axis * 0.03;
                origins.push([o.x as f32, o.y as f32, o.z as f32]);
                vectors.push([v.x as f32, v.y as f32, v.z as f32]);
                colours.push(colour);
            }
        }
        rec.log_static("world/gripper/poses", &rerun::Arrows3D::from_vectors(vectors).with_origins(origins).with_colors(colours).with_radii([0.001])).map_err(rr)?;
        let positions: Vec<[f32; 3]> = scene.gripper_poses.iter().map(|g| f32x3(g.pose.translation)).collect();
        let opening: Vec<Color> = scene.gripper_poses.iter().map(|g| if g.opening < 0.5 { Color::from_rgb(220, 30, 30) } else { Color::from_rgb(30, 180, 30) }).collect();
        rec.log_static("world/gripper/path", &rerun::Points3D::new(positions).with_colors(opening).with_radii([0.004])).map_err(rr)?;

        // The robot's motion: forward kinematics of every joint sample on the plan's timeline.
        let plan = &planned.plan;
        let mut site_path = Vec::with_capacity(plan.joints.len());
        for (n, s) in plan.joints.iter().enumerate() {
            rec.set_duration_secs("plan_time", s.t);
            let site = robot.forward(&s.q);
            let t = site.translation.vector;
            site_path.push([t.x as f32, t.y as f32, t.z as f32]);
            rec.log("world/robot/grip_site", &[&transform(&site) as &dyn rerun::AsComponents, &rerun::TransformAxes3D::new(0.08)]).map_err(rr)?;
            if n % 5 == 0 || n + 1 == plan.joints.len() {
                let arm: Vec<[f32; 3]> = robot.frames(&s.q).iter().map(|(_, p)| {
                    let v = p.translation.vector;
                    [v.x as f32, v.y as f32, v.z as f32]
                }).collect();
                rec.log("world/robot/arm", &rerun::LineStrips3D::new([arm]).with_colors([Color::from_rgb(90, 90, 90)]).with_radii([0.02])).map_err(rr)?;
            }
            for (j, name) in ARM_JOINTS.iter().enumerate() {
                rec.log(format!("robot/joints/{name}"), &rerun::Scalars::single(s.q[j])).map_err(rr)?;
            }
        }
        for g in &plan.gripper {
            rec.set_duration_secs("plan_time", g.t);
            rec.log("robot/gripper/closed", &rerun::Scalars::single(g.closed)).map_err(rr)?;
        }
        rec.disable_timeline("plan_time");
        rec.log_static("world/robot/grip_site_path", &rerun::LineStrips3D::new([site_path]).with_colors([Color::from_rgb(0, 0, 0)]).with_radii([0.002])).map_err(rr)?;

        rec.log_static("plan/summary", &rerun::TextDocument::from_markdown(summary(planned))).map_err(rr)?;
        Ok(())
    }

    /// The plan in a few lines of markdown.
    fn summary(planned: &Planned) -> String {
        use std::fmt::Write as _;
        let mut s = format!("# {:?}\n\n{:?}, {} joint samples over {:.2} s\n\n## Retrieved clips\n\n", planned.plan.command, planned.interaction, planned.plan.joints.len(), planned.plan.duration());
        for (i, c) in planned.retrieval.clips.iter().enumerate() {
            let _ = writeln!(s, "{i}. `{}#{}` {:.3} {:?}", c.recording, c.index, c.score, c.caption);
        }
        s.push_str("\n## Demonstration fits\n\n");
        for f in &planned.fits {
            match &f.rejected {
                None => writeln!(s, "- `{}`: {} inliers of {}, rms {:.4} m, weight {:.2}", f.label, f.inliers, f.used, f.rms_m, f.weight),
                Some(r) => writeln!(s, "- `{}`: rejected ({r})", f.label),
            }
            .ok();
        }
        s.push_str("\n## Steps\n\n");
        for st in &planned.steps {
            let _ = writeln!(s, "- **{}** {:.3} s: {}", st.name, st.seconds, st.summary);
        }
        s
    }

    /// Decode a recording (every message, and its end-of-stream footer: a corrupt or cut-short
    /// file is an error) and list its entities.
    pub fn read_rrd(path: &Path) -> Result<RrdContents, VizError> {
        use rerun::external::re_log_encoding::DecoderApp;
        use rerun::log::{Chunk, LogMsg};
        let bad = |msg: String| VizError::Decode { path: path.to_path_buf(), msg };
        let file = std::fs::File::open(path).map_err(|e| VizError::Io { path: path.to_path_buf(), msg: e.to_string() })?;
        let mut out = RrdContents::default();
        let mut messages = 0usize;
        let mut decoder = DecoderApp::decode_eager(std::io::BufReader::new(file)).map_err(|e| bad(e.to_string()))?;
        for msg in decoder.by_ref() {
            messages += 1;
            match msg.map_err(|e| bad(e.to_string()))? {
                LogMsg::SetStoreInfo(info) => out.application_id = Some(info.info.application_id().to_string()),
                LogMsg::ArrowMsg(_, arrow) => {
                    let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| bad(e.to_string()))?;
                    let e = out.entities.entry(chunk.entity_path().to_string().trim_start_matches('/').to_string()).or_insert_with(EntityRows::default);
                    e.rows += chunk.num_rows();
                    e.timelines.extend(chunk.timelines().keys().map(|t| t.to_string()));
                    e.components.extend(chunk.component_descriptors().map(|d| d.display_name().to_string()));
                }
                LogMsg::BlueprintActivationCommand(_) => {}
            }
        }
        if messages == 0 {
            return Err(bad("no messages".into()));
        }
        // The decoder stops quietly at the end of the bytes, even mid-stream; the footer the
        // file sink writes when it is closed is what says the recording is whole.
        if decoder.rrd_manifests().map_err(|e| bad(e.to_string()))?.is_empty() {
            return Err(bad(format!("no end-of-stream footer after {messages} messages: the file was cut short or is still being written")));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_core::hand::Handedness;

    fn hand(x: f32) -> HandPose {
        let mut joints = [[0.0f32; 3]; NUM_JOINTS];
        for (j, p) in joints.iter_mut().enumerate() {
            *p = [x + 0.01 * j as f32, 0.2, 0.5];
        }
        HandPose { handedness: Handedness::Right, joints, confidence: [1.0; NUM_JOINTS] }
    }

    fn demo(label: &str) -> Demonstration {
        Demonstration { label: label.into(), keypoints: vec![Some(nalgebra::Point3::new(0.1, 0.2, 0.3)), None], hands: vec![hand(0.0), hand(0.05)], times_s: vec![0.0, 0.1] }
    }

    #[test]
    fn scene_carries_each_demo_by_its_own_fit() {
        let shift = Pose::translation(0.1, -0.2, 0.0) * Pose::rotation(nalgebra::Vector3::z() * 0.5);
        // Fits in another order than the demos: matched by label.
        let mut fitted = DemoFit::unfitted("b", false);
        fitted.transform = Some(shift);
        let mut rejected = DemoFit::unfitted("a", false);
        rejected.rejected = Some("too far".into());
        let g = GripperPose { pose: Pose::translation(0.5, 0.0, 0.1), opening: 0.25 };
        let s = PlanScene::new(&[demo("a"), demo("b")], &[fitted, rejected], &[hand(0.3)], &[0.0], &[g]);
        assert_eq!(s.demos.len(), 2);
        let (a, b) = (&s.demos[0], &s.demos[1]);
        assert!(a.rejected && a.to_live.is_none() && a.aligned(&a.wrist).is_empty());
        assert!(!b.rejected);
        assert_eq!(b.keypoints, vec![Some([0.1, 0.2, 0.3]), None]);
        // The index tip is joint 8; the aligned path is the recorded one moved by the fit.
        assert!((b.index_tip[1][0] - (0.05 + 0.08)).abs() < 1e-6);
        let moved = b.aligned(&b.index_tip);
        for (m, p) in moved.iter().zip(&b.index_tip) {
            let want = shift * nalgebra::Point3::from(*p);
            assert!((nalgebra::Point3::from(*m) - want).norm() < 1e-9, "{m:?} vs {want:?}");
        }
        assert!((b.to_live.unwrap().to_pose().to_homogeneous() - shift.to_homogeneous()).norm() < 1e-12);
        assert_eq!(s.predicted_hand.len(), 1);
        assert!((s.predicted_hand[0][20][0] - 0.5).abs() < 1e-6);
        assert_eq!(s.gripper_poses[0].pose.translation, [0.5, 0.0, 0.1]);
        assert_eq!(s.gripper_poses[0].opening, 0.25);
    }

    #[cfg(feature = "rrd")]
    #[test]
    fn read_rrd_refuses_what_is_not_a_recording() {
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty.rrd");
        std::fs::write(&empty, b"").unwrap();
        assert!(matches!(read_rrd(&empty), Err(VizError::Decode { .. })));
        let json = dir.path().join("plan.rrd");
        std::fs::write(&json, br#"{"command": "grasp the can"}"#).unwrap();
        assert!(matches!(read_rrd(&json), Err(VizError::Decode { .. })));
        assert!(matches!(read_rrd(&dir.path().join("missing.rrd")), Err(VizError::Io { .. })));
    }
}
