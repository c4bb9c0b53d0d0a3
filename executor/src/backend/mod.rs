//! Robot backends: what executes a checked [`MotionPlan`] (a time-parameterised joint trajectory
//! sampled at a fixed period, plus gripper commands).
//!
//! - [`dry_run`]: validates the plan and writes it as JSON; moves nothing.
//! - [`sim`] (feature `sim`): runs the plan in an rpx-sim task scene and reports the task's
//!   success check.
//! - [`intera`] (feature `intera`): the real Sawyer over ROS 1 and the Robotiq 2F-85 over Modbus
//!   RTU; see its module docs for what it was exercised against and how to run it on a robot.
//!
//! **The intera backend** implements the same trait: on `execute` it
//! enables the robot (`/robot/set_super_enable`), streams `plan.joint_target(t)` as
//! `intera_core_msgs/JointCommand` in POSITION_MODE on `/robot/limb/right/joint_command` at
//! ≥ 100 Hz (Intera times out otherwise; `sample_period_s` is the plan's own resolution, the
//! backend interpolates between samples), sends each [`GripperCommand`] to the Robotiq 2F-85's
//! Modbus driver at its time, watches `/robot/joint_states` for tracking error, and stops (holds
//! position) on the first fault, returning it as an error. The plan it receives has already
//! passed [`crate::safety`]; the backend re-checks nothing but its own connection (and how far
//! the arm is from the plan's start).
//!
//! ```
//! use rpx_executor::backend::{Backend, MotionPlan, JointSample, GripperCommand, dry_run::DryRun};
//! use rpx_executor::gripper::Interaction;
//! let q = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
//! let plan = MotionPlan { command: "hold".into(), interaction: Interaction::Grasp, sample_period_s: 0.5,
//!     joints: vec![JointSample { t: 0.0, q }, JointSample { t: 0.5, q }], gripper: vec![GripperCommand { t: 0.0, closed: 0.0 }] };
//! let outcome = DryRun::new(None).execute(&plan).unwrap();
//! assert_eq!(outcome.success, None); // nothing ran
//! ```

pub mod dry_run;
#[cfg(feature = "intera")]
pub mod intera;
#[cfg(feature = "sim")]
pub mod sim;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::gripper::Interaction;
use crate::sawyer::{Joints, Sawyer, ARM_JOINTS, DOF};

/// One joint target: time from the plan's start (s) and the 7 arm joints (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointSample {
    pub t: f64,
    pub q: Joints,
}

/// Gripper command from time `t` on: 0 = open, 1 = closed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperCommand {
    pub t: f64,
    pub closed: f64,
}

/// A checked plan, ready to execute. Its JSON is also a valid `rpx-sim run --plan` input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionPlan {
    pub command: String,
    pub interaction: Interaction,
    /// Spacing of `joints`, seconds (the first sample is the robot's start configuration).
    pub sample_period_s: f64,
    pub joints: Vec<JointSample>,
    pub gripper: Vec<GripperCommand>,
}

impl MotionPlan {
    pub fn duration(&self) -> f64 {
        self.joints.last().map(|s| s.t).unwrap_or(0.0).max(self.gripper.last().map(|g| g.t).unwrap_or(0.0))
    }

    /// The joint target at `t` (linear between samples; held after the end).
    pub fn joint_target(&self, t: f64) -> Option<Joints> {
        let first = self.joints.first()?;
        if t <= first.t {
            return Some(first.q);
        }
        let k = self.joints.partition_point(|s| s.t <= t);
        let Some(b) = self.joints.get(k) else { return self.joints.last().map(|s| s.q) };
        let a = &self.joints[k - 1];
        let s = if b.t > a.t { (t - a.t) / (b.t - a.t) } else { 1.0 };
        Some(std::array::from_fn(|i| a.q[i] + (b.q[i] - a.q[i]) * s))
    }

    /// Check what any backend relies on: samples exist, times are finite and increasing,
    /// joints finite and inside the robot's limits, gripper values in [0, 1].
    pub fn validate(&self, robot: &Sawyer) -> Result<(), BackendError> {
        let bad = |m: String| BackendError::InvalidPlan(m);
        if self.joints.is_empty() {
            return Err(bad("no joint samples".into()));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, s) in self.joints.iter().enumerate() {
            if !s.t.is_finite() || s.t <= last || (i == 0 && s.t != 0.0) {
                return Err(bad(format!("joint sample {i}: time {} does not increase from {last} (the first must be 0)", s.t)));
            }
            last = s.t;
            for (j, (v, l)) in s.q.iter().zip(robot.limits()).enumerate().take(DOF) {
                if !v.is_finite() || *v < l.lower - 1e-9 || *v > l.upper + 1e-9 {
                    return Err(bad(format!("joint sample {i} (t = {:.3} s): {} = {v} outside [{}, {}]", s.t, ARM_JOINTS[j], l.lower, l.upper)));
                }
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, g) in self.gripper.iter().enumerate() {
            if !g.t.is_finite() || g.t < last || !(0.0..=1.0).contains(&g.closed) {
                return Err(bad(format!("gripper command {i}: time {} or value {} invalid", g.t, g.closed)));
            }
            last = g.t;
        }
        Ok(())
    }
}

/// What happened when a plan was executed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    pub backend: String,
    /// The task's success check, where the backend has one (sim); `None` otherwise.
    pub success: Option<bool>,
    pub detail: String,
    /// Where the backend wrote something (the dry-run's plan file).
    pub output: Option<PathBuf>,
}

/// Why a backend could not execute.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("invalid plan: {0}")]
    InvalidPlan(String),
    #[error("{path}: {msg}")]
    Write { path: PathBuf, msg: String },
    #[error("sim: {0}")]
    Sim(String),
    #[error("{0}")]
    Unavailable(String),
    /// The real robot (intera backend) failed or stopped on a fault.
    #[error("{0}")]
    Robot(String),
}

/// Something that executes a checked plan.
pub trait Backend {
    /// Short name (`dry-run`, `sim`, …).
    fn name(&self) -> &'static str;
    /// Execute `plan` (already safety-checked) and report the outcome.
    fn execute(&mut self, plan: &MotionPlan) -> Result<Outcome, BackendError>;
}
