//! The sim backend: an rpx-sim task scene (`--scene TASK --seed S`). It renders the live
//! observation from the scene's head camera and runs the plan with `rpx_sim::episode::run_episode`
//! (joint servos, gripper, contacts), then reports the task's success check and any faults.
//!
//! ```no_run
//! use rpx_executor::backend::sim::SimBackend;
//! let sim = SimBackend::new("grasp_can", 3).unwrap();
//! let obs = sim.observe(640, 480).unwrap(); // O_live
//! ```

use rpx_sim::episode::{run_episode, EpisodeOptions, GripperCommand as SimGripper, JointPoint, Plan};
use rpx_sim::observe::render_observation;
use rpx_sim::tasks::{TaskInstance, TaskKind};

use super::{Backend, BackendError, MotionPlan, Outcome};
use crate::observation::Observation;

/// A task scene of the simulated world.
pub struct SimBackend {
    pub task: TaskInstance,
}

impl SimBackend {
    /// The scene `task` (an rpx-sim task name) randomised by `seed`.
    pub fn new(task: &str, seed: u64) -> Result<Self, BackendError> {
        let kind = TaskKind::parse(task).map_err(|e| BackendError::Sim(e.to_string()))?;
        Ok(Self { task: TaskInstance::new(kind, seed) })
    }

    /// The same scene with the task object on top of another object (rpx-sim's stacked scenes,
    /// grasp tasks only): the paper's hard spatial generalisation.
    pub fn stacked(self) -> Result<Self, BackendError> {
        Ok(Self { task: self.task.stacked().map_err(|e| BackendError::Sim(e.to_string()))? })
    }

    /// Render the scene's start state from the head camera as the live observation.
    pub fn observe(&self, width: u32, height: u32) -> Result<Observation, BackendError> {
        let (w, frame, cam) = render_observation(&self.task, width, height).map_err(|e| BackendError::Sim(e.to_string()))?;
        let rgb = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb).ok_or_else(|| BackendError::Sim("rendered colour buffer has the wrong size".into()))?;
        Observation::new(
            format!("sim scene {} seed {}{}", self.task.kind, self.task.seed, if self.task.is_stacked() { " (stacked)" } else { "" }),
            rgb,
            frame.depth_m,
            cam.intrinsics(&w),
            cam.camera_to_base(&w),
        )
        .map_err(|e| BackendError::Sim(e.to_string()))
    }

    /// The plan as rpx-sim's episode plan.
    pub fn episode_plan(plan: &MotionPlan) -> Plan {
        Plan {
            joints: plan.joints.iter().map(|s| JointPoint { t: s.t, q: s.q }).collect(),
            gripper: plan.gripper.iter().map(|g| SimGripper { t: g.t, closed: g.closed }).collect(),
        }
    }
}

impl Backend for SimBackend {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn execute(&mut self, plan: &MotionPlan) -> Result<Outcome, BackendError> {
        let report = run_episode(&self.task, &Self::episode_plan(plan), &EpisodeOptions::default()).map_err(|e| BackendError::Sim(e.to_string()))?;
        let faults = if report.faults.is_empty() {
            String::new()
        } else {
            format!("; faults: {}", serde_json::to_string(&report.faults).unwrap_or_default())
        };
        // A check passed by an arm the scene stopped (it struck the door shut) is no success.
        let obstructed = report.voided().map_or(String::new(), |why| format!(" — but {why}"));
        Ok(Outcome {
            backend: self.name().into(),
            success: Some(report.succeeded()),
            detail: format!(
                "{} seed {}: {}{obstructed} ({:.1} s simulated, joint tracking rms {:.4} rad){faults}",
                report.task, report.seed, report.check.detail, report.sim_time, report.tracking_rms
            ),
            output: None,
        })
    }
}
