//! rpx-executor: the live half of R+X — from a language command and one RGB-D frame of the
//! robot's head camera to a checked, time-parameterised Sawyer trajectory, and its execution.
//!
//! The steps, one module each, in order ([`pipeline`] runs them and times each):
//! - [`retrieve`]: the command → the Z best clips of the skill index (MiniLM cosine, threshold).
//! - [`keypoints`]: K keypoints common to the clips' first frames (best buddies, k-means) and
//!   their matches in the live frame, lifted to 3D (Λ, K_live).
//! - [`imitate`]: in-context imitation → hand trajectory in the live camera frame
//!   ([`imitate::geometric`], or [`imitate::kat`]: KAT prompts to an OpenAI-compatible LLM).
//! - [`gripper`]: hand joints → Robotiq 2F-85 poses (grasp / press / push); [`grasp_centring`]
//!   centres a grasp's jaws on the object the live depth shows between them.
//! - [`sawyer`], [`plan`]: the arm's kinematics, IK along the path, time parameterisation.
//! - [`safety`]: joint limits, workspace, table plane, joint jumps, speed and acceleration —
//!   any violation stops the plan before anything moves.
//! - [`backend`]: what executes a checked plan (`dry-run`, `sim`, and `intera`: the real Sawyer
//!   over ROS 1 with the Robotiq 2F-85 over Modbus RTU).
//!
//! Also: [`observation`] (the live RGB-D frame and its calibration), [`calibration`] (the
//! camera-to-base transform from a TOML file), [`viz`] (the plan's geometry and, with the `rrd`
//! feature, a Rerun recording of it: `rpx-exec --rrd`) and, with the `sim` feature,
//! [`sim_demos`] (skill indexes synthesised from the simulated world for tests and benchmarks).
//!
//! ```no_run
//! use rpx_executor::{backend::{dry_run::DryRun, Backend}, observation::Observation, pipeline};
//! let index = rpx_core::index::Index::open(std::path::Path::new(".rpx/index"), None)?;
//! let models = pipeline::Models::from_env()?;
//! let obs = Observation::from_recording(std::path::Path::new("obs.mcap"))?;
//! let planned = pipeline::plan_command(&index, &models, &obs, "wipe the table", &Default::default(), &mut |_| {})?;
//! let outcome = DryRun::new(Some("plan.json".into())).execute(&planned.plan)?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod backend;
pub mod calibration;
pub mod grasp_centring;
pub mod gripper;
pub mod imitate;
pub mod keypoints;
pub mod observation;
pub mod pipeline;
pub mod plan;
pub mod retrieve;
pub mod safety;
pub mod sawyer;
pub mod viz;
#[cfg(feature = "sim")]
pub mod sim_demos;
