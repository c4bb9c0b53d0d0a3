//! rpx-sim: the simulated world rpx is evaluated in (MuJoCo 3.3.7 through `mujoco-rs`).
//!
//! - [`assets`]: where robosuite's installed Sawyer and Robotiq 2F-85 MJCF files are.
//! - [`robot`]: the Sawyer + 2F-85 assembled from them, with joint position servos.
//! - [`scene`]: the robot's world (table, head camera) as one MJCF, plus task pieces.
//! - [`world`]: a compiled world: servo commands, TCP pose, MuJoCo-Jacobian IK, contacts.
//! - [`camera`]: offscreen RGB + metric depth, intrinsics and camera-to-base extrinsics.
//! - [`tasks`]: the paper's task scenes, randomisation, success checks and scripted oracles.
//! - [`episode`]: the episode runner (joint trajectory + gripper commands → report).
//! - [`observe`]: the head camera's live observation written as a recording.
//! - [`human`]: synthetic first-person human RGB-D recordings of the tasks, with ground truth.
//! - `intera_node` (feature `intera`): the simulated Sawyer behind the Intera ROS 1 topics, with
//!   the Robotiq 2F-85's Modbus register map on a pty (`rpx-sim intera-node`).
//!
//! ```no_run
//! use rpx_sim::{scene::SceneXml, world::World};
//! let w = World::new(&SceneXml::default()).unwrap();
//! println!("TCP at {}", w.tcp_pose().translation.vector);
//! ```
pub mod assets;
pub mod camera;
pub mod robot;
pub mod scene;
pub mod tasks;
pub mod episode;
pub mod human;
pub mod observe;
pub mod world;
/// `rpx-sim intera-node`: the simulated Sawyer over ROS 1 (feature `intera`).
#[cfg(feature = "intera")]
pub mod intera_node;

/// Errors of the simulated world.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("robosuite assets: {0}")]
    Assets(String),
    #[error("MuJoCo model: {0}")]
    Model(String),
    #[error("rendering: {0}")]
    Render(String),
    #[error("task '{task}': {msg}")]
    Task { task: String, msg: String },
    #[error("trajectory: {0}")]
    Trajectory(String),
    #[error("not implemented: {0}")]
    NotImplemented(String),
}
