//! A compiled MuJoCo world with the Sawyer in it: joint position servos, the gripper command,
//! kinematic queries (TCP pose, Jacobian IK through MuJoCo itself) and contact queries.
//!
//! ```no_run
//! use rpx_sim::{scene::SceneXml, world::World};
//! let mut w = World::new(&SceneXml::default()).unwrap();
//! let q = w.arm_qpos();
//! w.set_arm_target(q);
//! w.set_gripper(1.0); // close
//! w.step_n(250);      // 0.5 s
//! ```
use std::sync::Arc;

use mujoco_rs::mujoco_c::mjtObj;
use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::assets::RobosuiteAssets;
use crate::robot::{self, RobotMjcf, ARM_ACTUATORS, ARM_JOINTS, GRIPPER_ACTUATORS, READY_QPOS};
use crate::scene::SceneXml;
use crate::SimError;

pub type Model = Arc<MjModel>;
pub type Data = MjData<Model>;

/// One simulated world (model + state).
pub struct World {
    pub model: Model,
    pub data: Data,
    arm_qadr: [usize; 7],
    arm_dofadr: [usize; 7],
    arm_act: [usize; 7],
    grip_act: [usize; 1],
    tcp_site: usize,
    base_body: usize,
    /// The arm's commanded joint positions (the servo setpoints before velocity feedforward).
    arm_cmd: [f64; 7],
    /// kv / kp of each arm servo: the setpoint offset per rad/s that turns the servo's damping
    /// into damping of the velocity error (see [`World::set_arm_target_vel`]).
    arm_kv_over_kp: [f64; 7],
    pub joint_ranges: [[f64; 2]; 7],
    /// Physics steps taken so far.
    pub steps: u64,
}

pub(crate) fn id(model: &MjModel, kind: mjtObj, name: &str) -> Result<usize, SimError> {
    let i = model.name_to_id(kind, name);
    if i < 0 {
        Err(SimError::Model(format!("model has no {kind:?} named '{name}'")))
    } else {
        Ok(i as usize)
    }
}

fn mat3(m: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8])
}

/// The MJCF of `scene` with the robot, as compiled by [`World::new`] (for debugging and tests).
pub fn scene_mjcf(scene: &SceneXml) -> Result<String, SimError> {
    let robot = RobotMjcf::build(&RobosuiteAssets::locate()?)?;
    Ok(scene.to_mjcf(&robot))
}

impl World {
    /// Compile the robot's world with a task's scene pieces; the arm starts at its home pose with
    /// the gripper open.
    pub fn new(scene: &SceneXml) -> Result<Self, SimError> {
        let xml = scene_mjcf(scene)?;
        let model = MjModel::from_xml_string(&xml)
            .map_err(|e| SimError::Model(format!("MuJoCo rejected the scene MJCF: {e}")))?;
        let model = Arc::new(model);
        let mut data = MjData::new(model.clone());
        let robot_ranges = {
            let mut r = [[0.0; 2]; 7];
            for (i, j) in ARM_JOINTS.iter().enumerate() {
                let jid = id(&model, mjtObj::mjOBJ_JOINT, j)?;
                r[i] = model.jnt_range()[jid];
            }
            r
        };
        let mut arm_qadr = [0; 7];
        let mut arm_dofadr = [0; 7];
        let mut arm_act = [0; 7];
        for i in 0..7 {
            let jid = id(&model, mjtObj::mjOBJ_JOINT, ARM_JOINTS[i])?;
            arm_qadr[i] = model.jnt_qposadr()[jid] as usize;
            arm_dofadr[i] = model.jnt_dofadr()[jid] as usize;
            arm_act[i] = id(&model, mjtObj::mjOBJ_ACTUATOR, ARM_ACTUATORS[i])?;
        }
        let grip_act = [id(&model, mjtObj::mjOBJ_ACTUATOR, GRIPPER_ACTUATORS[0])?];
        let tcp_site = id(&model, mjtObj::mjOBJ_SITE, robot::TCP_SITE)?;
        let base_body = id(&model, mjtObj::mjOBJ_BODY, robot::BASE_BODY)?;
        for i in 0..7 {
            data.qpos_mut()[arm_qadr[i]] = READY_QPOS[i];
            data.ctrl_mut()[arm_act[i]] = READY_QPOS[i];
        }
        data.forward();
        // A position actuator's force is kp·(ctrl − q) + biasprm[2]·q̇ with biasprm[2] = −kv.
        let arm_kv_over_kp = std::array::from_fn(|i| {
            let kp = model.actuator_gainprm()[arm_act[i]][0];
            let kv = -model.actuator_biasprm()[arm_act[i]][2];
            if kp > 0.0 { kv / kp } else { 0.0 }
        });
        Ok(Self {
            model,
            data,
            arm_qadr,
            arm_dofadr,
            arm_act,
            grip_act,
            tcp_site,
            base_body,
            arm_cmd: READY_QPOS,
            arm_kv_over_kp,
            joint_ranges: robot_ranges,
            steps: 0,
        })
    }

    /// Physics time step (s).
    pub fn timestep(&self) -> f64 {
        self.model.opt().timestep
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    pub fn arm_qpos(&self) -> [f64; 7] {
        let q = self.data.qpos();
        std::array::from_fn(|i| q[self.arm_qadr[i]])
    }

    pub fn arm_qvel(&self) -> [f64; 7] {
        let v = self.data.qvel();
        std::array::from_fn(|i| v[self.arm_dofadr[i]])
    }

    /// Command the arm's joint position servos (rad), clamped to the joint ranges, to hold still
    /// there (zero target velocity).
    pub fn set_arm_target(&mut self, q: [f64; 7]) {
        self.set_arm_target_vel(q, [0.0; 7]);
    }

    /// Command joint positions `q` (clamped to the joint ranges) moving at `qd` (rad/s).
    ///
    /// The servo's damping acts on the joint velocity, so a setpoint moving at `qd` lags by
    /// kv/kp·qd (0.2 rad seen on a 1.5 s swing). Offsetting the setpoint by that amount makes the
    /// force kp·(q − q_j) + kv·(qd − q̇_j): a PD on position and velocity error, which is how a
    /// real joint position controller follows a trajectory.
    pub fn set_arm_target_vel(&mut self, q: [f64; 7], qd: [f64; 7]) {
        for i in 0..7 {
            let [lo, hi] = self.joint_ranges[i];
            let q = q[i].clamp(lo, hi);
            // No feed-forward into a limit the setpoint already sits at.
            let v = if (q <= lo && qd[i] < 0.0) || (q >= hi && qd[i] > 0.0) { 0.0 } else { qd[i] };
            self.arm_cmd[i] = q;
            self.data.ctrl_mut()[self.arm_act[i]] = q + self.arm_kv_over_kp[i] * v;
        }
    }

    /// The arm's commanded joint positions (without the velocity feed-forward).
    pub fn arm_target(&self) -> [f64; 7] {
        self.arm_cmd
    }

    /// Gripper command: 0 = fully open, 1 = fully closed (the 2F-85's stroke between them).
    pub fn set_gripper(&mut self, closed: f64) {
        let a = closed.clamp(0.0, 1.0) * robot::GRIPPER_CLOSED_RAD;
        for &g in &self.grip_act {
            self.data.ctrl_mut()[g] = a;
        }
    }

    /// Put the arm at `q` at rest, with the servos holding it (no dynamics; for set-up and IK).
    pub fn teleport_arm(&mut self, q: [f64; 7]) {
        for i in 0..7 {
            self.data.qpos_mut()[self.arm_qadr[i]] = q[i];
            self.data.qvel_mut()[self.arm_dofadr[i]] = 0.0;
        }
        self.set_arm_target(q);
        self.data.forward();
    }

    pub fn step(&mut self) {
        self.data.step();
        self.steps += 1;
    }

    pub fn step_n(&mut self, n: usize) {
        for _ in 0..n {
            self.step();
        }
    }

    /// The TCP (between the 2F-85's fingertips) in the base frame. Its z axis is the approach
    /// direction (out of the fingers).
    pub fn tcp_pose(&self) -> Isometry3<f64> {
        let p = self.data.site_xpos()[self.tcp_site];
        let r = mat3(&self.data.site_xmat()[self.tcp_site]);
        self.world_to_base() * iso(p, r)
    }

    /// The TCP pose (base frame) the arm would have at joints `q` (forward kinematics on a
    /// scratch copy; the world's state is untouched).
    pub fn tcp_pose_at(&self, q: [f64; 7]) -> Isometry3<f64> {
        let mut scratch = self.data.clone();
        for i in 0..7 {
            scratch.qpos_mut()[self.arm_qadr[i]] = q[i];
        }
        scratch.kinematics();
        let p = scratch.site_xpos()[self.tcp_site];
        let r = mat3(&scratch.site_xmat()[self.tcp_site]);
        self.world_to_base() * iso(p, r)
    }

    /// World → robot base transform (identity in the scenes built here, kept general).
    pub fn world_to_base(&self) -> Isometry3<f64> {
        let p = self.data.xpos()[self.base_body];
        let r = mat3(&self.data.xmat()[self.base_body]);
        iso(p, r).inverse()
    }

    pub fn body_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_BODY, name)
    }
    pub fn geom_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_GEOM, name)
    }
    pub fn site_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_SITE, name)
    }
    pub fn joint_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_JOINT, name)
    }

    /// Camera `cam`'s optical frame (x right, y down, z forward) → world, at the current state.
    pub fn camera_pose(&self, cam: usize) -> Isometry3<f64> {
        // MuJoCo cameras look along −z with y up; the optical frame flips y and z.
        let flip = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        iso(self.data.cam_xpos()[cam], mat3(&self.data.cam_xmat()[cam]) * flip)
    }
    pub fn camera_id(&self, name: &str) -> Result<usize, SimError> {
        id(&self.model, mjtObj::mjOBJ_CAMERA, name)
    }

    /// A body's pose in the world frame.
    pub fn body_pose(&self, body: usize) -> Isometry3<f64> {
        iso(self.data.xpos()[body], mat3(&self.data.xmat()[body]))
    }
    pub fn site_pos(&self, site: usize) -> Vector3<f64> {
        Vector3::from(self.data.site_xpos()[site])
    }
    pub fn geom_pos(&self, geom: usize) -> Vector3<f64> {
        Vector3::from(self.data.geom_xpos()[geom])
    }

    /// Position of a (hinge or slide) joint.
    pub fn joint_qpos(&self, joint: usize) -> f64 {
        self.data.qpos()[self.model.jnt_qposadr()[joint] as usize]
    }

    /// The body each geom belongs to.
    pub fn geom_body(&self, geom: usize) -> usize {
        self.model.geom_bodyid()[geom] as usize
    }

    /// Whether `body` is the robot (the base's subtree: arm and gripper).
    pub fn is_robot_body(&self, body: usize) -> bool {
        let parents = self.model.body_parentid();
        let mut b = body;
        while b != 0 {
            if b == self.base_body {
                return true;
            }
            b = parents[b] as usize;
        }
        false
    }

    /// Active contacts as geom pairs (with penetration depth ≥ 0 means touching).
    pub fn contact_pairs(&self) -> Vec<(usize, usize, f64)> {
        self.data
            .contacts()
            .iter()
            .map(|c| (c.geom1 as usize, c.geom2 as usize, c.dist))
            .collect()
    }

    /// Damped least-squares IK of the TCP to `target` (base frame) through MuJoCo's Jacobian on a
    /// scratch copy of the state, starting at `seed`. Returns the joints and the remaining
    /// position (m) and orientation (rad) errors; respects joint ranges.
    pub fn ik(&self, target: &Isometry3<f64>, seed: [f64; 7], iters: usize) -> ([f64; 7], f64, f64) {
        let mut scratch = self.data.clone();
        let base = self.world_to_base().inverse();
        let tw = base * target;
        let mut q = seed;
        let (mut pe, mut re) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..iters {
            for i in 0..7 {
                scratch.qpos_mut()[self.arm_qadr[i]] = q[i];
            }
            scratch.kinematics();
            scratch.com_pos();
            let p = Vector3::from(scratch.site_xpos()[self.tcp_site]);
            let r = Rotation3::from_matrix_unchecked(mat3(&scratch.site_xmat()[self.tcp_site]));
            let dp = tw.translation.vector - p;
            let dr = (tw.rotation.to_rotation_matrix() * r.inverse()).scaled_axis();
            pe = dp.norm();
            re = dr.norm();
            if pe < 1e-4 && re < 1e-3 {
                break;
            }
            let (jp, jr) = scratch.jac_site(true, true, self.tcp_site as i32);
            let nv = self.model.ffi().nv as usize;
            let mut j = nalgebra::SMatrix::<f64, 6, 7>::zeros();
            for c in 0..7 {
                let d = self.arm_dofadr[c];
                for r in 0..3 {
                    j[(r, c)] = jp[r * nv + d];
                    j[(r + 3, c)] = jr[r * nv + d];
                }
            }
            let mut e = nalgebra::SVector::<f64, 6>::zeros();
            // Limit the step so the linearisation holds.
            let dp = if dp.norm() > 0.05 { dp * (0.05 / dp.norm()) } else { dp };
            let dr = if dr.norm() > 0.2 { dr * (0.2 / dr.norm()) } else { dr };
            e.fixed_rows_mut::<3>(0).copy_from(&dp);
            e.fixed_rows_mut::<3>(3).copy_from(&(dr * 0.5));
            let lambda = 1e-3;
            let jjt = j * j.transpose() + nalgebra::SMatrix::<f64, 6, 6>::identity() * lambda;
            let Some(inv) = jjt.try_inverse() else { break };
            let dq = j.transpose() * inv * e;
            for i in 0..7 {
                let [lo, hi] = self.joint_ranges[i];
                q[i] = (q[i] + dq[i]).clamp(lo, hi);
            }
        }
        (q, pe, re)
    }
}

pub(crate) fn iso(p: [f64; 3], r: Matrix3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}
