//! Clients for the real robot hardware, kept out of the executor so their dependencies (tokio,
//! serial ports, ROS 1) stay off the default build paths.
//!
//! - [`robotiq`]: the Robotiq 2F-85 gripper over Modbus RTU, and a simulated device that speaks
//!   the same protocol on a serial port (binary `rpx-robotiq-sim`).
//! - [`intera`]: the Sawyer over ROS 1: joint trajectories and (feature `intera`) a roslibrust
//!   client streaming `intera_core_msgs/JointCommand` at ≥ 100 Hz.
//!
//! How this plugs into the executor: `rpx-exec --backend intera --execute`
//! (`rpx_executor::backend::intera`) enables the Sawyer ([`intera`]: `ros::InteraArm::enable`),
//! streams the plan with `ros::InteraArm::stream_with` and sends the plan's gripper commands with
//! [`robotiq::Gripper::go_to`] on the same clock from a second thread.
//!
//! **What was exercised against what** (no robot is here):
//! - Intera: a real ROS 1 master (`rosmaster`, Debian `ros-core`), real TCPROS connections and
//!   message encoding (roslibrust; the `.msg` definitions in `robot/msg` have the published MD5
//!   sums, which TCPROS checks), against a stand-in Sawyer node (robot/tests/intera_ros.rs) and
//!   against `rpx-sim intera-node`, the MuJoCo Sawyer of a task scene behind the same topics
//!   (tests/executor_intera.rs). A real Sawyer's controller, timing and e-stop were not.
//! - Robotiq: Modbus RTU over a `socat` pseudo-terminal pair to the register map served by
//!   [`robotiq::device`], backed by a kinematic finger model (`rpx-robotiq-sim`,
//!   tests/robot_robotiq.rs) or by the MuJoCo 2F-85 (`rpx-sim intera-node`); malformed and
//!   missing replies from a misbehaving device on the pty. A real RS-485 adapter was not.
//!
//! **On a real Sawyer**: run from a machine on the robot's network with
//! `ROS_MASTER_URI=http://<robot>.local:11311` and `ROS_IP=<this machine's address>` (the robot
//! connects back to this node for the command topic), the 2F-85 on its USB–RS485 adapter
//! (`/dev/ttyUSB0`, user in group `dialout`), and the e-stop at hand; `rpx-exec --backend intera`
//! without `--execute` first (it validates and prints the plan), then with `--execute` and
//! `--speed-scale 0.2`–`0.5` until the motion is trusted.
//!
//! ```no_run
//! use rpx_robot::robotiq::{ClientConfig, Gripper, Target};
//! let mut g = Gripper::connect("/dev/ttyUSB0", ClientConfig::default())?;
//! g.activate(std::time::Duration::from_secs(5))?;
//! g.go_to(Target::mm(40.0, 100.0, 50.0)?)?;
//! let status = g.wait_until_stopped(std::time::Duration::from_secs(2))?;
//! println!("{:.1} mm, object: {}", status.opening_mm(), status.object_detected());
//! # Ok::<(), rpx_robot::robotiq::RobotiqError>(())
//! ```

pub mod intera;
pub mod robotiq;
