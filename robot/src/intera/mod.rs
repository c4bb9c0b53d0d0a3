//! The Sawyer arm through Intera (ROS 1): a time-parameterised joint trajectory with the
//! joint-state watchdog ([`trajectory`], always built), and the ROS client that streams
//! `intera_core_msgs/JointCommand` ([`ros`], feature `intera`: roslibrust takes minutes to build).
//!
//! ```
//! use rpx_robot::intera::trajectory::JointTrajectory;
//! let names: Vec<String> = (0..7).map(|i| format!("right_j{i}")).collect();
//! let t = JointTrajectory::new(names, vec![(0.0, vec![0.0; 7]), (1.0, vec![0.2; 7])])?;
//! assert_eq!(t.duration(), 1.0);
//! # Ok::<(), rpx_robot::intera::trajectory::TrajectoryError>(())
//! ```

#[cfg(feature = "intera")]
pub mod camera;
#[cfg(feature = "intera")]
pub mod ros;
pub mod trajectory;
