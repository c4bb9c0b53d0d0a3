//! One demo's compiled world: the room, the task's objects, clutter, the hand and the chest
//! camera in one MuJoCo model, posed kinematically frame by frame (no dynamics: the person's
//! hand is scripted, the objects follow it), and its offscreen RGB-D renderer.
use std::sync::Arc;

use mujoco_rs::mujoco_c::mjtObj;
use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use rpx_core::camera::CameraIntrinsics;
use rpx_core::hand::NUM_JOINTS;
use xmltree::{Element, XMLNode};

use super::hand::{hand_body_poses, hand_mjcf, Appearance, ArmGeometry, HandArticulation, HandSkeleton};
use super::room::{RoomStyle, CHEST_BODY, CHEST_CAMERA, CHEST_FOVY_DEG};
use super::script::{Script, SceneFacts};
use crate::camera::{OffscreenRgbd, RgbdFrame};
use crate::scene::look_at_quat;
use crate::tasks::TaskInstance;
use crate::world::{id, iso, Model};
use crate::SimError;

type Data = MjData<Model>;

fn mat3(m: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8])
}

/// The optical frame flip between MuJoCo's camera (−z forward, y up) and OpenCV's.
fn flip() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// The wipe task's ink cells as separate mocap bodies (so wiped cells can be hidden in the
/// table), replacing the task's single `marker_spot` body. Returns the new worldbody text and
/// the cells' names.
fn split_marker_spot(bodies: &str) -> Result<(String, Vec<String>), SimError> {
    let bad = |e: String| SimError::Model(format!("task scene XML: {e}"));
    let root = Element::parse(format!("<root>{bodies}</root>").as_bytes()).map_err(|e| bad(e.to_string()))?;
    let mut out = String::new();
    let mut names = Vec::new();
    for node in &root.children {
        let XMLNode::Element(el) = node else { continue };
        if el.attributes.get("name").map(String::as_str) == Some("marker_spot") {
            let pos: Vec<f64> = el.attributes.get("pos").map(|p| p.split_whitespace().filter_map(|v| v.parse().ok()).collect()).unwrap_or_default();
            if pos.len() != 3 {
                return Err(bad("marker_spot has no pos".into()));
            }
            // Keep the spot as an empty body (its pose is ground truth), cells as mocap bodies.
            out.push_str(&format!("<body name=\"marker_spot\" pos=\"{} {} {}\"/>\n", pos[0], pos[1], pos[2]));
            for (i, g) in el.children.iter().filter_map(|n| n.as_element()).enumerate() {
                let gp: Vec<f64> = g.attributes.get("pos").map(|p| p.split_whitespace().filter_map(|v| v.parse().ok()).collect()).unwrap_or_default();
                let (size, rgba) = (g.attributes.get("size").cloned().unwrap_or_default(), g.attributes.get("rgba").cloned().unwrap_or_default());
                if gp.len() != 3 {
                    return Err(bad(format!("marker cell {i} has no pos")));
                }
                let name = format!("ink_cell{i}");
                out.push_str(&format!(
                    "<body name=\"{name}\" mocap=\"true\" pos=\"{} {} {}\"><geom type=\"box\" size=\"{size}\" rgba=\"{rgba}\" contype=\"0\" conaffinity=\"0\"/></body>\n",
                    pos[0] + gp[0],
                    pos[1] + gp[1],
                    pos[2] + gp[2]
                ));
                names.push(name);
            }
        } else {
            let mut buf = Vec::new();
            el.write_with_config(&mut buf, xmltree::EmitterConfig::new().write_document_declaration(false))
                .map_err(|e| bad(e.to_string()))?;
            out.push_str(&String::from_utf8_lossy(&buf));
            out.push('\n');
        }
    }
    Ok((out, names))
}

/// The MJCF of one demo.
pub fn demo_mjcf(task: &TaskInstance, room: &RoomStyle, clutter: &str, skel: &HandSkeleton, arm: &ArmGeometry, look: &Appearance, size: [u32; 2]) -> Result<(String, Vec<String>), SimError> {
    let scene = task.scene();
    let (task_bodies, cells) = split_marker_spot(&scene.bodies)?;
    let [ow, oh] = size;
    let q = look_at_quat([0.0, 0.0, 0.0], [1.0, 0.0, -1.0]);
    let xml = format!(
        r#"<mujoco model="rpx_human_demo">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002"/>
  <statistic extent="2" center="0.5 0 0"/>
  <visual>
    <global offwidth="{ow}" offheight="{oh}"/>
    <quality shadowsize="1024"/>
    <map znear="0.01" zfar="10"/>
    <headlight ambient="{amb} {amb} {amb}" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <asset>
    <material name="rpx_skin" specular="0.15" shininess="0.2"/>
{room_assets}{task_assets}  </asset>
  <worldbody>
{room_bodies}{clutter}{task_bodies}{hand}    <body name="{CHEST_BODY}" mocap="true" pos="0 0 1" quat="{q0} {q1} {q2} {q3}">
      <camera name="{CHEST_CAMERA}" fovy="{CHEST_FOVY_DEG}"/>
    </body>
  </worldbody>
</mujoco>
"#,
        amb = room.ambient(),
        room_assets = room.assets(),
        task_assets = scene.assets,
        room_bodies = room.bodies(),
        hand = hand_mjcf(skel, arm, look),
        q0 = q[0],
        q1 = q[1],
        q2 = q[2],
        q3 = q[3],
    );
    Ok((xml, cells))
}

/// A compiled demo world.
pub struct DemoWorld {
    pub model: Model,
    pub data: Data,
    cam_id: usize,
    chest_mocap: usize,
    hand_mocap: Vec<(String, usize)>,
    cells: Vec<(usize, [f64; 3])>,
    pub skeleton: HandSkeleton,
    pub arm: ArmGeometry,
}

impl DemoWorld {
    pub fn new(xml: &str, cell_names: &[String], skeleton: HandSkeleton, arm: ArmGeometry) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(xml).map_err(|e| SimError::Model(format!("MuJoCo rejected the human demo MJCF: {e}")))?;
        let model = Arc::new(model);
        let mut data = MjData::new(model.clone());
        data.forward();
        let mocap = |name: &str| -> Result<usize, SimError> {
            let b = id(&model, mjtObj::mjOBJ_BODY, name)?;
            let m = model.body_mocapid()[b];
            if m < 0 {
                return Err(SimError::Model(format!("body '{name}' is not a mocap body")));
            }
            Ok(m as usize)
        };
        let cam_id = id(&model, mjtObj::mjOBJ_CAMERA, CHEST_CAMERA)?;
        let chest_mocap = mocap(CHEST_BODY)?;
        let dummy = hand_body_poses(&arm, &Isometry3::identity(), &[Point3::origin(); NUM_JOINTS], &Point3::new(0.0, 0.0, 1.0), &Vector3::y());
        let mut hand_mocap = Vec::new();
        for (name, _) in dummy {
            hand_mocap.push((name.clone(), mocap(&name)?));
        }
        let mut cells = Vec::new();
        for c in cell_names {
            let m = mocap(c)?;
            cells.push((m, data.mocap_pos()[m]));
        }
        Ok(Self { model, data, cam_id, chest_mocap, hand_mocap, cells, skeleton, arm })
    }

    /// Position-level kinematics including cameras and lights (what rendering needs).
    pub fn kinematics(&mut self) {
        self.data.kinematics();
        self.data.com_pos();
        self.data.camlight();
    }

    pub fn body_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_BODY, name)
    }
    pub fn body_pose(&self, b: usize) -> Isometry3<f64> {
        iso(self.data.xpos()[b], mat3(&self.data.xmat()[b]))
    }

    /// The facts a choreography reads about this world at its current (initial) state.
    pub fn facts(&self) -> InitialScene {
        InitialScene { model: self.model.clone(), initial: self.data.clone(), scratch: std::cell::RefCell::new(self.data.clone()) }
    }

    /// The chest camera's intrinsics for a `width`×`height` render.
    pub fn intrinsics(&self, width: u32, height: u32) -> CameraIntrinsics {
        let fovy = self.model.cam_fovy()[self.cam_id].to_radians();
        let f = (height as f64 / 2.0) / (fovy / 2.0).tan();
        CameraIntrinsics::pinhole(width, height, f, f, (width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0)
    }

    /// The camera's optical frame in the world, as rendered (after [`DemoWorld::kinematics`]).
    pub fn camera_pose(&self) -> Isometry3<f64> {
        let p = self.data.cam_xpos()[self.cam_id];
        let m = mat3(&self.data.cam_xmat()[self.cam_id]);
        iso(p, m * flip())
    }

    fn set_mocap(&mut self, m: usize, pose: &Isometry3<f64>) {
        let t = pose.translation.vector;
        let q = pose.rotation;
        self.data.mocap_pos_mut()[m] = [t.x, t.y, t.z];
        self.data.mocap_quat_mut()[m] = [q.w, q.i, q.j, q.k];
    }

    /// Pose everything for time `t` of `script`; returns the true hand joints (world frame).
    /// `erased` keeps which wipe cells the palm has passed over so far.
    pub fn pose_at(&mut self, script: &Script, t: f64, erased: &mut [bool]) -> [Point3<f64>; NUM_JOINTS] {
        let torso = script.body.torso(t);
        let cam = script.body.camera(t);
        let rmj = cam.rotation.to_rotation_matrix().into_inner() * flip();
        let cam_mj = iso(cam.translation.vector.into(), rmj);
        self.set_mocap(self.chest_mocap, &cam_mj);
        for j in &script.joints {
            self.data.qpos_mut()[j.qadr] = j.value(t);
        }
        self.data.kinematics();
        let poses: Vec<Isometry3<f64>> = (0..self.model.ffi().nbody as usize).map(|b| self.body_pose(b)).collect();
        let (wrist, art): (Isometry3<f64>, HandArticulation) = script.hand_at(t, &torso, &|b| poses[b]);
        if let Some(c) = &script.carry {
            if t >= c.from {
                let o = wrist * c.hand_to_obj;
                let q = o.rotation;
                let v = o.translation.vector;
                let qp = self.data.qpos_mut();
                qp[c.qadr..c.qadr + 7].copy_from_slice(&[v.x, v.y, v.z, q.w, q.i, q.j, q.k]);
            }
        }
        let local = self.skeleton.joints(&art);
        let joints = local.map(|p| wrist * p);
        let shoulder = torso * Point3::from(self.arm.shoulder);
        let out_dir = torso.rotation * -Vector3::y();
        for (name, pose) in hand_body_poses(&self.arm, &wrist, &joints, &shoulder, &out_dir) {
            if let Some((_, m)) = self.hand_mocap.iter().find(|(n, _)| *n == name) {
                let m = *m;
                self.set_mocap(m, &pose);
            }
        }
        // Wiping: cells under the palm and fingers (within 2.5 cm of the palm's surface) are
        // wiped off and sink into the table top.
        let inv = wrist.inverse();
        let s = self.skeleton.scale();
        for (i, (m, rest)) in self.cells.iter().enumerate() {
            if !erased[i] {
                let p = inv * Point3::from(*rest);
                if p.x.abs() < 0.045 * s && p.y > 0.0 && p.y < 0.17 * s && p.z > 0.0 && p.z < 0.025 + super::hand::PALM_HALF_THICKNESS {
                    erased[i] = true;
                }
            }
            let z = if erased[i] { rest[2] - 0.004 } else { rest[2] };
            self.data.mocap_pos_mut()[*m] = [rest[0], rest[1], z];
        }
        self.kinematics();
        joints
    }

    pub fn n_cells(&self) -> usize {
        self.cells.len()
    }
}

/// A demo world's initial state, queried by the choreography ([`SceneFacts`]).
pub struct InitialScene {
    model: Model,
    initial: Data,
    scratch: std::cell::RefCell<Data>,
}

impl SceneFacts for InitialScene {
    fn body(&self, name: &str) -> Result<(usize, Isometry3<f64>), SimError> {
        let b = id(&self.model, mjtObj::mjOBJ_BODY, name)?;
        Ok((b, iso(self.initial.xpos()[b], mat3(&self.initial.xmat()[b]))))
    }
    fn body_at(&self, name: &str, joint: &str, value: f64) -> Result<Isometry3<f64>, SimError> {
        let b = id(&self.model, mjtObj::mjOBJ_BODY, name)?;
        let j = id(&self.model, mjtObj::mjOBJ_JOINT, joint)?;
        let adr = self.model.jnt_qposadr()[j] as usize;
        let mut d = self.scratch.borrow_mut();
        d.qpos_mut()[adr] = value;
        d.kinematics();
        let p = iso(d.xpos()[b], mat3(&d.xmat()[b]));
        d.qpos_mut()[adr] = self.initial.qpos()[adr];
        Ok(p)
    }
    fn geom_size(&self, name: &str) -> Result<[f64; 3], SimError> {
        Ok(self.model.geom_size()[id(&self.model, mjtObj::mjOBJ_GEOM, name)?])
    }
    fn geom_local(&self, name: &str) -> Result<Isometry3<f64>, SimError> {
        let g = id(&self.model, mjtObj::mjOBJ_GEOM, name)?;
        let (p, q) = (self.model.geom_pos()[g], self.model.geom_quat()[g]);
        let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        Ok(Isometry3::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), r))
    }
    fn qadr(&self, name: &str) -> Result<usize, SimError> {
        Ok(self.model.jnt_qposadr()[id(&self.model, mjtObj::mjOBJ_JOINT, name)?] as usize)
    }
}

/// An offscreen renderer of the chest camera.
pub struct ChestRenderer(OffscreenRgbd);

impl ChestRenderer {
    pub fn new(world: &DemoWorld, width: u32, height: u32) -> Result<Self, SimError> {
        Ok(Self(OffscreenRgbd::new(&world.model, world.cam_id, width, height)?))
    }

    /// Render the world's current state (rows top first, depth in metres along the optical axis).
    pub fn render(&mut self, world: &mut DemoWorld) -> RgbdFrame {
        self.0.render(&mut world.data)
    }
}
