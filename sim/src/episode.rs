//! The episode runner: load a task scene with a seed, follow a time-stamped joint trajectory
//! and gripper commands with the joint servos, and report success, the final object state and
//! what went wrong. Used by the executor's sim backend and by the benchmarks.
//!
//! ```no_run
//! use rpx_sim::episode::{run_episode, Plan, EpisodeOptions};
//! use rpx_sim::tasks::{TaskInstance, TaskKind};
//! let task = TaskInstance::new(TaskKind::GraspCan, 3);
//! let plan = Plan::hold(2.0); // do nothing for 2 s
//! let report = run_episode(&task, &plan, &EpisodeOptions::default()).unwrap();
//! assert!(!report.check.success);
//! ```
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::robot::READY_QPOS;
use crate::tasks::{TaskCheck, TaskInstance, Waypoint};
use crate::world::World;
use crate::SimError;

/// One sample of a joint trajectory: time from the episode start (s) and the 7 arm joints (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointPoint {
    pub t: f64,
    pub q: [f64; 7],
}

/// A gripper command from time `t` on: 0 = open, 1 = closed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperCommand {
    pub t: f64,
    pub closed: f64,
}

/// What the robot is told to do in an episode.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Joint targets, linearly interpolated between samples; before the first sample the arm
    /// moves from where it is, after the last it holds the last.
    pub joints: Vec<JointPoint>,
    pub gripper: Vec<GripperCommand>,
}

impl Plan {
    /// Stay at the ready pose, gripper open, for `seconds`.
    pub fn hold(seconds: f64) -> Plan {
        Plan {
            joints: vec![JointPoint { t: 0.0, q: READY_QPOS }, JointPoint { t: seconds, q: READY_QPOS }],
            gripper: vec![GripperCommand { t: 0.0, closed: 0.0 }],
        }
    }

    /// Duration of the plan (s).
    pub fn duration(&self) -> f64 {
        let a = self.joints.last().map(|p| p.t).unwrap_or(0.0);
        let b = self.gripper.last().map(|g| g.t).unwrap_or(0.0);
        a.max(b)
    }

    /// Check times (finite, non-decreasing, ≥ 0) and values; name the offending sample.
    pub fn validate(&self) -> Result<(), SimError> {
        let mut last = 0.0;
        for (i, p) in self.joints.iter().enumerate() {
            if !p.t.is_finite() || p.t < last {
                return Err(SimError::Trajectory(format!(
                    "joint sample {i}: time {} is not finite or goes back (previous {last})",
                    p.t
                )));
            }
            if let Some(j) = p.q.iter().position(|v| !v.is_finite()) {
                return Err(SimError::Trajectory(format!("joint sample {i}: joint {j} is not finite")));
            }
            last = p.t;
        }
        let mut last = 0.0;
        for (i, g) in self.gripper.iter().enumerate() {
            if !g.t.is_finite() || g.t < last || !g.closed.is_finite() {
                return Err(SimError::Trajectory(format!("gripper command {i}: bad time {} or value {}", g.t, g.closed)));
            }
            last = g.t;
        }
        Ok(())
    }

    /// The joint target at time `t` (None before the first sample).
    pub fn joint_target(&self, t: f64) -> Option<[f64; 7]> {
        let first = self.joints.first()?;
        if t <= first.t {
            return Some(first.q);
        }
        let k = self.joints.partition_point(|p| p.t <= t);
        if k >= self.joints.len() {
            return self.joints.last().map(|p| p.q);
        }
        let (a, b) = (&self.joints[k - 1], &self.joints[k]);
        let s = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 1.0 };
        Some(std::array::from_fn(|i| a.q[i] + (b.q[i] - a.q[i]) * s))
    }

    /// The joint velocity of the trajectory at time `t` (rad/s; zero outside it): the slope of
    /// the segment `t` lies in, fed forward to the servos.
    pub fn joint_velocity(&self, t: f64) -> [f64; 7] {
        let k = self.joints.partition_point(|p| p.t <= t);
        if k == 0 || k >= self.joints.len() {
            return [0.0; 7];
        }
        let (a, b) = (&self.joints[k - 1], &self.joints[k]);
        if b.t - a.t < 1e-9 {
            return [0.0; 7];
        }
        std::array::from_fn(|i| (b.q[i] - a.q[i]) / (b.t - a.t))
    }

    pub fn gripper_at(&self, t: f64) -> f64 {
        let k = self.gripper.partition_point(|g| g.t <= t);
        if k == 0 {
            0.0
        } else {
            self.gripper[k - 1].closed
        }
    }
}

/// Something that went wrong in an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// A robot link (not the fingertips wiping or pressing) touched the table.
    TableCollision { t: f64, geom: String },
    /// A commanded joint position lay outside the joint's range (it was clamped).
    JointLimit { t: f64, joint: usize, commanded: f64, range: [f64; 2] },
    /// Two robot links touched (beyond the contacts the robot has at rest).
    SelfCollision { t: f64, geoms: [String; 2] },
    /// A held object was lifted and then fell.
    DroppedObject { t: f64, height: f64 },
    /// The IK of a scripted waypoint did not converge.
    IkFailed { waypoint: usize, position_error: f64 },
    /// A joint lagged its commanded position by more than [`OBSTRUCTED_RAD`]: something in
    /// the scene stopped the arm. Whatever the task check says then, it was not done by the
    /// plan (an arm swung into the microwave can knock its door shut).
    Obstructed { t: f64, joint: usize, error: f64 },
}

/// A joint this far from its commanded position (rad) is held back by the scene: the position
/// servos follow a plan within the URDF's speed limits to under 0.02 rad in free motion and
/// to 0.16 rad while pressing a wipe into the table; arms that struck the microwave lagged by
/// 0.9–1.1 rad.
pub const OBSTRUCTED_RAD: f64 = 0.5;

/// Options of an episode run.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOptions {
    /// Extra simulated time after the plan ends (s), so objects come to rest.
    pub settle: f64,
    /// Stop at the first fault instead of recording it and carrying on.
    pub stop_on_fault: bool,
}

impl Default for EpisodeOptions {
    fn default() -> Self {
        Self { settle: 0.5, stop_on_fault: false }
    }
}

/// Final state of the task object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectState {
    pub body: String,
    /// Position (m) and orientation quaternion (w, x, y, z) in the base frame.
    pub position: [f64; 3],
    pub quaternion: [f64; 4],
    /// Value of the task's articulated joint, if it has one.
    pub joint: Option<f64>,
}

/// The result of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    pub task: String,
    pub seed: u64,
    pub check: TaskCheck,
    pub object: ObjectState,
    pub faults: Vec<Fault>,
    /// Joint tracking error of the position control (rad): mean, RMS and max over the episode's
    /// steps of the worst joint's |q − q_cmd| (q_cmd: the plan's position, not the feed-forward).
    pub tracking_mean: f64,
    pub tracking_rms: f64,
    pub tracking_max: f64,
    /// Simulated seconds and physics steps.
    pub sim_time: f64,
    pub steps: u64,
}

impl EpisodeReport {
    /// The task check passed and the plan did it: no [`Fault::Obstructed`].
    pub fn succeeded(&self) -> bool {
        self.check.success && self.obstruction().is_none()
    }

    /// The first obstruction: time (s), joint and its lag (rad).
    pub fn obstruction(&self) -> Option<(f64, usize, f64)> {
        self.faults.iter().find_map(|f| match f {
            Fault::Obstructed { t, joint, error } => Some((*t, *joint, *error)),
            _ => None,
        })
    }

    /// Why a passed task check does not count ("not by the plan: …"), when an obstruction voids it.
    pub fn voided(&self) -> Option<String> {
        let (t, joint, error) = self.obstruction().filter(|_| self.check.success)?;
        Some(format!("not by the plan: joint {} lagged its command by {error:.2} rad at {t:.1} s (obstructed)", joint + 1))
    }
}

/// Run `plan` in the task's world (built from its seed).
pub fn run_episode(task: &TaskInstance, plan: &Plan, opts: &EpisodeOptions) -> Result<EpisodeReport, SimError> {
    let mut w = task.build_world()?;
    run_in_world(task, &mut w, plan, opts)
}

/// Run `plan` in an already built world of `task` (to render or inspect it afterwards).
pub fn run_in_world(
    task: &TaskInstance,
    w: &mut World,
    plan: &Plan,
    opts: &EpisodeOptions,
) -> Result<EpisodeReport, SimError> {
    run_in_world_observed(task, w, plan, opts, f64::INFINITY, &mut |_, _| {})
}

/// [`run_in_world`], calling `observe(t, world)` before the physics step at plan time 0 and
/// every `every` seconds after (to render snapshots of the episode, say).
pub fn run_in_world_observed(
    task: &TaskInstance,
    w: &mut World,
    plan: &Plan,
    opts: &EpisodeOptions,
    every: f64,
    observe: &mut dyn FnMut(f64, &mut World),
) -> Result<EpisodeReport, SimError> {
    plan.validate()?;
    let mut next_observation = 0.0;
    let dt = w.timestep();
    let t_end = plan.duration() + opts.settle;
    let n = (t_end / dt).ceil() as usize;
    let table = w.geom_id("table_top")?;
    // Geoms allowed to touch the table: the fingers' pads and tips (wiping, pressing, grasping
    // flat objects); any other robot geom touching it is a collision.
    let allowed: Vec<usize> = (0..w.model.ffi().ngeom as usize)
        .filter(|&g| {
            w.model
                .id_to_name(mujoco_rs::mujoco_c::mjtObj::mjOBJ_GEOM, g as i32)
                .map(|n| n.contains("finger") || n.contains("knuckle"))
                .unwrap_or(false)
        })
        .collect();
    let obj = w.body_id(task.object_body())?;
    let start_z = task.rest_z();
    let mut progress = task.start_progress(w);
    let mut faults: Vec<Fault> = Vec::new();
    let mut limit_reported = [false; 7];
    let mut collided = false;
    let mut self_collided = false;
    let mut obstructed = false;
    let robot_pair = |w: &World, a: usize, b: usize| w.is_robot_body(w.geom_body(a)) && w.is_robot_body(w.geom_body(b));
    // Robot–robot contacts present at rest (the base's collision geoms overlap by design).
    let at_rest: Vec<(usize, usize)> =
        w.contact_pairs().iter().filter(|(a, b, _)| robot_pair(w, *a, *b)).map(|(a, b, _)| (*a, *b)).collect();
    let geom_name = |w: &World, g: usize| {
        w.model.id_to_name(mujoco_rs::mujoco_c::mjtObj::mjOBJ_GEOM, g as i32).unwrap_or("?").to_string()
    };
    let (mut sum, mut se, mut emax, mut count) = (0.0, 0.0, 0.0f64, 0usize);
    let t0 = w.time();
    for _ in 0..n {
        let t = w.time() - t0;
        if let Some(q) = plan.joint_target(t) {
            for i in 0..7 {
                let r = w.joint_ranges[i];
                if (q[i] < r[0] || q[i] > r[1]) && !limit_reported[i] {
                    limit_reported[i] = true;
                    faults.push(Fault::JointLimit { t, joint: i, commanded: q[i], range: r });
                }
            }
            w.set_arm_target_vel(q, plan.joint_velocity(t));
        }
        w.set_gripper(plan.gripper_at(t));
        if t >= next_observation {
            observe(t, w);
            next_observation += every;
        }
        w.step();
        task.update_progress(w, &mut progress, start_z);
        let (q, c) = (w.arm_qpos(), w.arm_target());
        let (worst, e) = (0..7).map(|i| (i, (q[i] - c[i]).abs())).fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        if !obstructed && e > OBSTRUCTED_RAD {
            obstructed = true;
            faults.push(Fault::Obstructed { t, joint: worst, error: e });
        }
        sum += e;
        se += e * e;
        emax = emax.max(e);
        count += 1;
        if !collided {
            for (g1, g2, _) in w.contact_pairs() {
                let other = if g1 == table { g2 } else if g2 == table { g1 } else { continue };
                if w.is_robot_body(w.geom_body(other)) && !allowed.contains(&other) {
                    collided = true;
                    let name = w
                        .model
                        .id_to_name(mujoco_rs::mujoco_c::mjtObj::mjOBJ_GEOM, other as i32)
                        .unwrap_or("?")
                        .to_string();
                    faults.push(Fault::TableCollision { t, geom: name });
                    break;
                }
            }
        }
        if !self_collided {
            if let Some((a, b, _)) = w
                .contact_pairs()
                .into_iter()
                .find(|(a, b, _)| robot_pair(w, *a, *b) && !at_rest.contains(&(*a, *b)))
            {
                self_collided = true;
                faults.push(Fault::SelfCollision { t, geoms: [geom_name(w, a), geom_name(w, b)] });
            }
        }
        if task.is_grasp() && progress.max_lift > 0.03 {
            let z = w.body_pose(obj).translation.z - start_z;
            if z < 0.01 && !faults.iter().any(|f| matches!(f, Fault::DroppedObject { .. })) {
                faults.push(Fault::DroppedObject { t, height: progress.max_lift });
            }
        }
        if opts.stop_on_fault && !faults.is_empty() {
            break;
        }
    }
    let check = task.evaluate(w, &progress);
    let pose: Isometry3<f64> = w.world_to_base() * w.body_pose(obj);
    let joint = task.task_joint().and_then(|j| w.joint_id(j).ok()).map(|j| w.joint_qpos(j));
    let q = pose.rotation;
    Ok(EpisodeReport {
        task: task.kind.name().into(),
        seed: task.seed,
        check,
        object: ObjectState {
            body: task.object_body().into(),
            position: pose.translation.vector.into(),
            quaternion: [q.w, q.i, q.j, q.k],
            joint,
        },
        faults,
        tracking_mean: if count > 0 { sum / count as f64 } else { 0.0 },
        tracking_rms: if count > 0 { (se / count as f64).sqrt() } else { 0.0 },
        tracking_max: emax,
        sim_time: w.time() - t0,
        steps: count as u64,
    })
}

/// Turn gripper waypoints into a joint plan with MuJoCo-Jacobian IK, seeded from the ready pose
/// and each previous solution; moves between waypoints are interpolated in Cartesian space
/// (every ≤ 1 cm) with a smooth (cosine) time law so pushes and wipes stay straight.
pub fn plan_waypoints(w: &World, waypoints: &[Waypoint]) -> Result<Plan, SimError> {
    let mut plan = Plan::default();
    let mut q = w.arm_qpos();
    let mut t = 0.0;
    let mut prev = w.tcp_pose();
    plan.joints.push(JointPoint { t: 0.0, q });
    plan.gripper.push(GripperCommand { t: 0.0, closed: waypoints.first().map(|w| w.gripper).unwrap_or(0.0) });
    let mut grip = plan.gripper[0].closed;
    for (k, wp) in waypoints.iter().enumerate() {
        let dist = (wp.pose.translation.vector - prev.translation.vector).norm();
        let ang = prev.rotation.angle_to(&wp.pose.rotation);
        // Samples every ≤ 1 cm / 0.05 rad of the path, at least 6 on a move so the time law
        // below is followed smoothly (a pure gripper wait is one sample).
        let steps = (dist / 0.01).max(ang / 0.05).ceil() as usize;
        let steps = if steps == 0 { 1 } else { steps.max(6) };
        if (wp.gripper - grip).abs() > 1e-9 {
            plan.gripper.push(GripperCommand { t, closed: wp.gripper });
            grip = wp.gripper;
        }
        for s in 1..=steps {
            // Cosine time law: the path fraction a = (1 − cos πτ)/2 at segment time fraction τ,
            // so each move starts and ends at rest (samples evenly spaced in time).
            let tau = s as f64 / steps as f64;
            let a = (1.0 - (std::f64::consts::PI * tau).cos()) / 2.0;
            let p = prev.translation.vector.lerp(&wp.pose.translation.vector, a);
            let r = prev.rotation.slerp(&wp.pose.rotation, a);
            let target = Isometry3::from_parts(p.into(), r);
            let (qs, pe, _re) = w.ik(&target, q, 200);
            if s == steps && pe > 0.01 {
                return Err(SimError::Trajectory(format!(
                    "waypoint {k}: IK did not reach {:?} (position error {pe:.3} m)",
                    wp.pose.translation.vector.as_slice()
                )));
            }
            q = qs;
            let ts = t + wp.duration * tau;
            plan.joints.push(JointPoint { t: ts, q });
        }
        t += wp.duration;
        prev = wp.pose;
    }
    Ok(plan)
}

/// The task's scripted oracle plan (from the scene's ground truth).
pub fn oracle_plan(task: &TaskInstance) -> Result<Plan, SimError> {
    let w = task.build_world()?;
    plan_waypoints(&w, &task.oracle_waypoints(&w))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::TaskKind;

    // Oracle success and do-nothing failure per task: tests/sim_tasks.rs (every task, 3 seeds).

    #[test]
    fn bad_plan_is_rejected_with_the_sample_named() {
        let mut p = Plan::hold(1.0);
        p.joints[1].t = -1.0;
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("joint sample 1"), "{e}");
    }

    #[test]
    fn same_seed_same_episode_different_seed_differs() {
        let a = TaskInstance::new(TaskKind::GraspCan, 5);
        let b = TaskInstance::new(TaskKind::GraspCan, 5);
        let c = TaskInstance::new(TaskKind::GraspCan, 6);
        assert_eq!(a, b);
        assert_ne!(a.xy, c.xy);
        let ra = run_episode(&a, &Plan::hold(0.2), &EpisodeOptions::default()).unwrap();
        let rb = run_episode(&b, &Plan::hold(0.2), &EpisodeOptions::default()).unwrap();
        assert_eq!(ra, rb);
    }

    /// The observer sees plan time 0 and then every period (through the settling time too),
    /// and observing changes nothing about the episode.
    #[test]
    fn the_observer_is_called_every_period_without_changing_the_episode() {
        let task = TaskInstance::new(TaskKind::GraspCan, 5);
        let opts = EpisodeOptions { settle: 0.25, ..Default::default() };
        let mut w = task.build_world().unwrap();
        let mut times = Vec::new();
        let observed = run_in_world_observed(&task, &mut w, &Plan::hold(0.5), &opts, 0.2, &mut |t, _| times.push(t)).unwrap();
        assert_eq!(times.len(), 4, "{times:?}");
        assert_eq!(times[0], 0.0);
        for (k, t) in times.iter().enumerate() {
            assert!((t - 0.2 * k as f64).abs() <= w.timestep() + 1e-9, "{times:?}");
        }
        assert_eq!(observed, run_episode(&task, &Plan::hold(0.5), &opts).unwrap());
    }
}
