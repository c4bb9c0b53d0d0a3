//! The Sawyer arm's kinematic model: the URDF in `robots/sawyer/` (vendored, Apache-2.0, Rethink
//! Robotics) read by `urdf-rs` 0.9 and `k` 0.32, chain `right_j0` … `right_j6` → `right_hand`,
//! with the Robotiq 2F-85 grip site as the tool frame.
//!
//! `k` is built on nalgebra 0.30; everything here converts through plain arrays so that callers
//! only see nalgebra 0.35 types ([`Pose`]).
//!
//! ```
//! use rpx_executor::sawyer::Sawyer;
//! let arm = Sawyer::load_default().unwrap();
//! let tool = arm.forward(&[0.0; 7]);
//! assert!(tool.translation.vector.norm() > 0.5); // the grip site is well away from the base
//! ```

use nalgebra::{Matrix6x1, Quaternion, SMatrix, Translation3, UnitQuaternion, Vector3};
use rpx_core::geometry::Pose;
use std::path::{Path, PathBuf};

/// Degrees of freedom of the arm.
pub const DOF: usize = 7;
/// A joint configuration `right_j0` … `right_j6`, radians.
pub type Joints = [f64; DOF];
/// The arm joints in chain order.
pub const ARM_JOINTS: [&str; DOF] = ["right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6"];
/// Offset of the Robotiq 2F-85 grip site from `right_hand` (robosuite's mounting, robots/sawyer/README.md).
pub const GRIP_SITE_OFFSET_M: f64 = 0.145;

/// The 6×7 geometric Jacobian (rows: linear velocity, angular velocity; base frame).
pub type Jacobian = SMatrix<f64, 6, DOF>;

/// One joint's limits from the URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimit {
    pub name: String,
    pub lower: f64,
    pub upper: f64,
    /// Maximum speed, rad/s.
    pub velocity: f64,
}

/// Why the robot model could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error("{path}: cannot read URDF: {message}")]
    Urdf { path: PathBuf, message: String },
    #[error("{path}: joint {joint:?} {problem}")]
    Joint { path: PathBuf, joint: String, problem: &'static str },
    #[error("{path}: the chain to right_hand has {dof} movable joints, expected 7")]
    Dof { path: PathBuf, dof: usize },
}

/// A collision primitive of the URDF, centred on its own frame (a cylinder's axis is its z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    Sphere { radius: f64 },
    Cylinder { radius: f64, length: f64 },
    Box { size: [f64; 3] },
}

impl Shape {
    pub fn name(&self) -> &'static str {
        match self {
            Shape::Sphere { .. } => "sphere",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Box { .. } => "box",
        }
    }

    /// How far the shape reaches from its centre along the unit direction `dir` (in the
    /// shape's frame): its support function.
    pub fn reach(&self, dir: &Vector3<f64>) -> f64 {
        match *self {
            Shape::Sphere { radius } => radius,
            Shape::Cylinder { radius, length } => 0.5 * length * dir.z.abs() + radius * (1.0 - dir.z * dir.z).max(0.0).sqrt(),
            Shape::Box { size } => 0.5 * (size[0] * dir.x.abs() + size[1] * dir.y.abs() + size[2] * dir.z.abs()),
        }
    }
}

/// One arm link's collision primitive: on chain frame `frame` (an index into
/// [`Sawyer::frames`]) at `origin`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkCollision {
    pub link: String,
    frame: usize,
    origin: Pose,
    pub shape: Shape,
}

/// The Sawyer arm with the gripper's grip site as tool frame.
pub struct Sawyer {
    arm: k::SerialChain<f64>,
    limits: Vec<JointLimit>,
    /// right_hand → grip site.
    tool: Pose,
    collisions: Vec<LinkCollision>,
}

fn urdf_pose(p: &urdf_rs::Pose) -> Pose {
    // URDF rpy: fixed-axis roll, pitch, yaw — nalgebra's Euler angle convention.
    Pose::from_parts(Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2]), UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2]))
}

/// The collision primitives of the arm's links (`right_l0` … `right_l6` and the `right_l*_2`
/// shapes fixed to them) on the chain's frames. `right_hand`'s cylinder is left out: it stands
/// for Rethink's own gripper, and the 2F-85 that replaces it is checked on its own (its
/// fingertips and grip site). Meshes and capsules are skipped: the Sawyer URDF has none on the arm.
fn arm_collisions(robot: &urdf_rs::Robot, frame_names: &[String]) -> Vec<LinkCollision> {
    let child_of = |link: &str| robot.joints.iter().find(|j| j.child.link == link);
    let mut out = Vec::new();
    for link in robot.links.iter().filter(|l| l.name.starts_with("right_l")) {
        let Some(joint) = child_of(&link.name) else { continue };
        // The link's frame: its joint's chain frame, or a fixed joint off a chain link.
        let on_chain = frame_names.iter().position(|n| *n == joint.name).map(|f| (f, Pose::identity()));
        let off_chain = || {
            let parent = child_of(&joint.parent.link)?;
            let f = frame_names.iter().position(|n| *n == parent.name)?;
            (joint.joint_type == urdf_rs::JointType::Fixed).then(|| (f, urdf_pose(&joint.origin)))
        };
        let Some((frame, link_frame)) = on_chain.or_else(off_chain) else { continue };
        for c in &link.collision {
            let shape = match &c.geometry {
                urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder { radius: *radius, length: *length },
                urdf_rs::Geometry::Box { size } => Shape::Box { size: **size },
                _ => continue,
            };
            out.push(LinkCollision { link: link.name.clone(), frame, origin: link_frame * urdf_pose(&c.origin), shape });
        }
    }
    out
}

impl std::fmt::Debug for Sawyer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sawyer").field("limits", &self.limits).field("tool", &self.tool).finish()
    }
}

/// The repository's copy of the Sawyer URDF.
pub fn default_urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots/sawyer/sawyer.urdf")
}

fn from_k(t: &k::nalgebra::Isometry3<f64>) -> Pose {
    let v = t.translation.vector;
    let q = t.rotation.quaternion().coords;
    // Arrays at the boundary: k's nalgebra 0.30 → our nalgebra 0.35. coords order is (i, j, k, w).
    Pose::from_parts(Translation3::new(v[0], v[1], v[2]), UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])))
}

impl Sawyer {
    /// Load the repository's URDF (`robots/sawyer/sawyer.urdf`).
    pub fn load_default() -> Result<Self, RobotError> {
        Self::load(&default_urdf_path())
    }

    /// Load a Sawyer URDF; the tool is the 2F-85 grip site (0, 0, 0.145) m in `right_hand`,
    /// turned half a turn about z so that its y axis is the fingers' closing axis (robosuite's
    /// `grip_site`, a quarter turn from this, closes its pads along its own x axis).
    pub fn load(path: &Path) -> Result<Self, RobotError> {
        let robot = urdf_rs::read_file(path).map_err(|e| RobotError::Urdf { path: path.to_path_buf(), message: e.to_string() })?;
        let mut limits = Vec::with_capacity(DOF);
        for name in ARM_JOINTS {
            let j = robot.joints.iter().find(|j| j.name == name).ok_or(RobotError::Joint {
                path: path.to_path_buf(),
                joint: name.to_string(),
                problem: "is missing",
            })?;
            let l = &j.limit;
            if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper && l.velocity > 0.0) {
                return Err(RobotError::Joint { path: path.to_path_buf(), joint: name.to_string(), problem: "has no valid lower < upper and velocity > 0 limits" });
            }
            limits.push(JointLimit { name: name.to_string(), lower: l.lower, upper: l.upper, velocity: l.velocity });
        }
        if !robot.joints.iter().any(|j| j.name == "right_hand") {
            return Err(RobotError::Joint { path: path.to_path_buf(), joint: "right_hand".into(), problem: "is missing" });
        }
        let chain = k::Chain::<f64>::from(&robot);
        let end = chain.find("right_hand").ok_or(RobotError::Joint {
            path: path.to_path_buf(),
            joint: "right_hand".into(),
            problem: "is not in the kinematic tree",
        })?;
        let arm = k::SerialChain::from_end(end);
        let names: Vec<String> = arm.iter_joints().map(|j| j.name.clone()).collect();
        if names != ARM_JOINTS {
            return Err(RobotError::Dof { path: path.to_path_buf(), dof: names.len() });
        }
        let tool = Pose::from_parts(Translation3::new(0.0, 0.0, GRIP_SITE_OFFSET_M), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI));
        let frame_names: Vec<String> = arm.iter().map(|n| n.joint().name.clone()).collect();
        let collisions = arm_collisions(&robot, &frame_names);
        Ok(Self { arm, limits, tool, collisions })
    }

    /// The arm links' collision primitives.
    pub fn collisions(&self) -> &[LinkCollision] {
        &self.collisions
    }

    /// Each arm link collision primitive's pose in the base frame, with the primitive, from the
    /// chain's node poses at a configuration ([`Sawyer::frame_poses`], or [`Sawyer::frames`]'
    /// poses in their order; taken, not recomputed, so a caller that also needs the frames runs
    /// the forward kinematics once).
    pub fn collision_poses(&self, poses: &[Pose]) -> Vec<(&LinkCollision, Pose)> {
        self.collisions.iter().filter_map(|c| poses.get(c.frame).map(|f| (c, f * c.origin))).collect()
    }

    /// Joint limits in chain order.
    pub fn limits(&self) -> &[JointLimit] {
        &self.limits
    }

    /// right_hand → grip site.
    pub fn tool(&self) -> &Pose {
        &self.tool
    }

    /// Whether every joint is within its limits (with `margin` rad inside).
    pub fn within_limits(&self, q: &Joints, margin: f64) -> bool {
        q.iter().zip(&self.limits).all(|(v, l)| *v >= l.lower + margin && *v <= l.upper - margin)
    }

    /// `q` clamped into the joint limits.
    pub fn clamp(&self, q: &Joints) -> Joints {
        let mut out = *q;
        for (v, l) in out.iter_mut().zip(&self.limits) {
            *v = v.clamp(l.lower, l.upper);
        }
        out
    }

    /// The midpoint of every joint's range.
    pub fn mid_configuration(&self) -> Joints {
        let mut q = [0.0; DOF];
        for (v, l) in q.iter_mut().zip(&self.limits) {
            *v = 0.5 * (l.lower + l.upper);
        }
        q
    }

    /// Grip-site pose in the base frame.
    pub fn forward(&self, q: &Joints) -> Pose {
        self.forward_flange(q) * self.tool
    }

    /// `right_hand` (flange) pose in the base frame.
    pub fn forward_flange(&self, q: &Joints) -> Pose {
        self.arm.set_joint_positions_unchecked(q);
        from_k(&self.arm.end_transform())
    }

    /// World poses of every node of the chain (fixed and movable joints, base to `right_hand`),
    /// with their names, followed by the grip site as `"grip_site"`.
    pub fn frames(&self, q: &Joints) -> Vec<(String, Pose)> {
        self.arm.set_joint_positions_unchecked(q);
        let transforms = self.arm.update_transforms();
        let mut out: Vec<(String, Pose)> = self.arm.iter().zip(&transforms).map(|(n, t)| (n.joint().name.clone(), from_k(t))).collect();
        if let Some((_, flange)) = out.last() {
            let site = flange * self.tool;
            out.push(("grip_site".to_string(), site));
        }
        out
    }

    /// The chain's node poses as [`Sawyer::frames`] orders them, without names or the grip
    /// site: what [`Sawyer::collision_poses`] needs, in IK's inner loop.
    pub fn frame_poses(&self, q: &Joints) -> Vec<Pose> {
        self.arm.set_joint_positions_unchecked(q);
        self.arm.update_transforms().iter().map(from_k).collect()
    }

    /// Grip-site pose and its geometric Jacobian at `q`.
    pub fn forward_with_jacobian(&self, q: &Joints) -> (Pose, Jacobian) {
        self.arm.set_joint_positions_unchecked(q);
        // k's Jacobian is for the chain end (right_hand).
        let jk = k::jacobian(&self.arm);
        let flange = from_k(&self.arm.end_transform());
        let site = flange * self.tool;
        let lever = site.translation.vector - flange.translation.vector;
        let mut j = Jacobian::zeros();
        for c in 0..DOF {
            let v = Vector3::new(jk[(0, c)], jk[(1, c)], jk[(2, c)]);
            let w = Vector3::new(jk[(3, c)], jk[(4, c)], jk[(5, c)]);
            // Velocity of the grip site: v_flange + ω × (p_site − p_flange).
            let v_site = v + w.cross(&lever);
            j.set_column(c, &Matrix6x1::new(v_site.x, v_site.y, v_site.z, w.x, w.y, w.z));
        }
        (site, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_the_repository_urdf() {
        let arm = Sawyer::load_default().unwrap();
        assert_eq!(arm.limits().len(), 7);
        assert_eq!(arm.limits()[0].name, "right_j0");
        assert!((arm.limits()[6].upper - 4.7124).abs() < 1e-9);
        assert!((arm.limits()[1].lower + 3.8095).abs() < 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = Sawyer::load_default().unwrap();
        let q = [0.3, -0.5, 0.2, 1.1, -0.4, 0.7, 1.0];
        let (p0, j) = arm.forward_with_jacobian(&q);
        let h = 1e-6;
        for c in 0..DOF {
            let mut q1 = q;
            q1[c] += h;
            let p1 = arm.forward(&q1);
            let dv = (p1.translation.vector - p0.translation.vector) / h;
            let dw = (p1.rotation * p0.rotation.inverse()).scaled_axis() / h;
            for r in 0..3 {
                assert!((dv[r] - j[(r, c)]).abs() < 1e-4, "linear {r},{c}: {} vs {}", dv[r], j[(r, c)]);
                assert!((dw[r] - j[(r + 3, c)]).abs() < 1e-4, "angular {r},{c}");
            }
        }
    }

    #[test]
    fn tool_is_ahead_of_flange() {
        let arm = Sawyer::load_default().unwrap();
        let q = [0.1, 0.2, -0.3, 0.4, 0.5, -0.6, 0.7];
        let flange = arm.forward_flange(&q);
        let site = arm.forward(&q);
        let d = flange.inverse() * site;
        assert!((d.translation.vector - Vector3::new(0.0, 0.0, 0.145)).norm() < 1e-12);
        let frames = arm.frames(&q);
        assert_eq!(frames.last().unwrap().0, "grip_site");
        assert!(rpx_core::geometry::pose_distance(&frames.last().unwrap().1, &site).0 < 1e-12);
    }

    #[test]
    fn bad_urdf_names_the_file() {
        let dir = std::env::temp_dir().join(format!("rpx-sawyer-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("broken.urdf");
        std::fs::write(&p, "<robot name=\"x\"><link name=\"a\"/></robot>").unwrap();
        let e = Sawyer::load(&p).unwrap_err().to_string();
        assert!(e.contains("broken.urdf") && e.contains("right_j0"), "{e}");
        std::fs::write(&p, "not xml").unwrap();
        assert!(Sawyer::load(&p).unwrap_err().to_string().contains("cannot read URDF"));
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[cfg(test)]
mod collision_tests {
    use super::*;

    #[test]
    fn the_arm_links_collision_shapes_come_from_the_urdf() {
        let arm = Sawyer::load_default().unwrap();
        let links: Vec<&str> = arm.collisions().iter().map(|c| c.link.as_str()).collect();
        for l in ["right_l0", "right_l1", "right_l2", "right_l3", "right_l4", "right_l5", "right_l6", "right_l1_2", "right_l2_2", "right_l4_2"] {
            assert!(links.contains(&l), "{l} missing from {links:?}");
        }
        assert!(!links.contains(&"right_hand"), "right_hand's cylinder stands for Rethink's gripper");
        let l5 = arm.collisions().iter().find(|c| c.link == "right_l5").unwrap();
        assert_eq!(l5.shape, Shape::Sphere { radius: 0.06 });
        // At any configuration the sphere is 10 cm along right_l5's z from the right_j5 frame.
        let q = [0.3, -0.5, 0.2, 1.2, -0.4, 0.9, 0.1];
        let j5 = arm.frames(&q).into_iter().find(|(n, _)| n == "right_j5").unwrap().1;
        let (_, pose) = arm.collision_poses(&arm.frame_poses(&q)).into_iter().find(|(c, _)| c.link == "right_l5").unwrap();
        assert!((pose.translation.vector - (j5 * nalgebra::Point3::new(0.0, 0.0, 0.1)).coords).norm() < 1e-9);
    }

    #[test]
    fn reach_is_the_support_of_each_shape() {
        let diag = Vector3::new(1.0, 1.0, 1.0).normalize();
        assert_eq!(Shape::Sphere { radius: 0.06 }.reach(&diag), 0.06);
        let cyl = Shape::Cylinder { radius: 0.05, length: 0.3 };
        assert!((cyl.reach(&Vector3::z()) - 0.15).abs() < 1e-12);
        assert!((cyl.reach(&-Vector3::x()) - 0.05).abs() < 1e-12);
        // Along a diagonal: the rim point (r·x̂ + L/2·ẑ) projected.
        let d = Vector3::new(1.0, 0.0, 1.0).normalize();
        assert!((cyl.reach(&d) - (0.15 + 0.05) / 2f64.sqrt()).abs() < 1e-12);
        let b = Shape::Box { size: [0.2, 0.4, 0.6] };
        assert!((b.reach(&diag) - (0.1 + 0.2 + 0.3) / 3f64.sqrt()).abs() < 1e-12);
    }
}
