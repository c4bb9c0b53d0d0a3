//! The dry-run backend: validate the plan against the robot model and write it as JSON (when
//! given a path). Moves nothing. The file is also an `rpx-sim run --plan` input.
//!
//! ```
//! use rpx_executor::backend::{Backend, dry_run::DryRun, MotionPlan};
//! let plan = MotionPlan { command: "x".into(), interaction: rpx_executor::gripper::Interaction::Press,
//!     sample_period_s: 0.01, joints: vec![], gripper: vec![] };
//! assert!(DryRun::new(None).execute(&plan).unwrap_err().to_string().contains("no joint samples"));
//! ```

use std::path::PathBuf;

use super::{Backend, BackendError, MotionPlan, Outcome};
use crate::sawyer::Sawyer;

/// Validate and (optionally) write the plan.
pub struct DryRun {
    out: Option<PathBuf>,
}

impl DryRun {
    pub fn new(out: Option<PathBuf>) -> Self {
        Self { out }
    }
}

impl Backend for DryRun {
    fn name(&self) -> &'static str {
        "dry-run"
    }

    fn execute(&mut self, plan: &MotionPlan) -> Result<Outcome, BackendError> {
        let robot = Sawyer::load_default().map_err(|e| BackendError::Unavailable(format!("robot model: {e}")))?;
        plan.validate(&robot)?;
        if let Some(path) = &self.out {
            let err = |msg: String| BackendError::Write { path: path.clone(), msg };
            let json = serde_json::to_vec_pretty(plan).map_err(|e| err(e.to_string()))?;
            // A reader never sees half a plan.
            rpx_core::files::replace_file(path, &json).map_err(|e| err(e.to_string()))?;
        }
        Ok(Outcome {
            backend: self.name().into(),
            success: None,
            detail: format!("plan valid: {} joint samples over {:.2} s, {} gripper commands; nothing moved", plan.joints.len(), plan.duration(), plan.gripper.len()),
            output: self.out.clone(),
        })
    }
}
