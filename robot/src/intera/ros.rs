//! The Sawyer over ROS 1 (Intera SDK), with `roslibrust` (feature `intera`).
//!
//! Message types are generated at compile time from the `.msg` definitions in `robot/msg/`
//! (written from the public Intera and ROS 1 docs); their MD5 sums must match the robot's for
//! TCPROS to connect, which the tests check against the published sums.
//!
//! - [`InteraArm::enable`]: as the Intera SDK's `RobotEnable.enable()`: `std_msgs/Bool(true)` on
//!   `/robot/set_super_enable` until `/robot/state` (`intera_core_msgs/AssemblyState`) says
//!   enabled; an e-stopped robot is an error (resetting it is the operator's call).
//! - [`InteraArm::stream`] / [`InteraArm::stream_with`] publish `intera_core_msgs/JointCommand`
//!   (POSITION_MODE) on `/robot/limb/right/joint_command` at `rate_hz` (Intera drops out of
//!   command mode below 100 Hz) along a [`JointTrajectory`], once the robot has connected to the
//!   topic. They stop with an error when `/robot/joint_states` falls silent for longer than
//!   `state_timeout` (nothing more is sent), and — after sending `hold_commands` commands at the
//!   measured position, so the arm holds where it is — when a joint is further than
//!   `max_tracking_error` from its command or when the stop flag of [`StreamOptions`] is set.
//!
//! ```no_run
//! use rpx_robot::intera::{ros::{InteraArm, InteraConfig}, trajectory::JointTrajectory};
//! let names: Vec<String> = (0..7).map(|i| format!("right_j{i}")).collect();
//! let traj = JointTrajectory::new(names, vec![(0.0, vec![0.0; 7]), (2.0, vec![0.1; 7])])?;
//! let mut arm = InteraArm::connect(InteraConfig::default())?;
//! let report = arm.stream(&traj)?;
//! println!("{} commands in {:?}", report.commands_sent, report.elapsed);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use roslibrust::ros1::{NodeHandle, Publisher, Subscriber};

use super::trajectory::{JointTrajectory, Watchdog};

roslibrust::generate_ros_types!("robot/msg");

pub use geometry_msgs::{Point, Pose, Quaternion, Twist, Vector3, Wrench};
pub use intera_core_msgs::{AssemblyState, EndpointState, JointCommand};
/// The roslibrust this crate was built with (for nodes that serve these messages, such as
/// `rpx-sim intera-node`).
pub use roslibrust;
pub use sensor_msgs::{CameraInfo, Image, JointState};
pub use std_msgs::Bool;

/// The ROS `time` of now (zero if the clock is before 1970 or past 2106).
pub fn now_stamp() -> roslibrust::codegen::integral_types::Time {
    roslibrust::codegen::integral_types::Time::try_from(SystemTime::now()).unwrap_or_default()
}

/// A `std_msgs/Header` stamped now.
pub fn header(seq: u32, frame_id: &str) -> std_msgs::Header {
    std_msgs::Header {
        seq,
        stamp: now_stamp(),
        frame_id: frame_id.to_string(),
    }
}

#[derive(Debug, thiserror::Error)]
pub enum InteraError {
    #[error("cannot start the ROS client runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot register node {node} with the ROS master at {master}: {detail}; is roscore (or the robot) up and ROS_MASTER_URI right?")]
    Master {
        master: String,
        node: String,
        detail: String,
    },
    #[error("cannot {what} {topic}: {detail}")]
    Topic {
        what: &'static str,
        topic: String,
        detail: String,
    },
    #[error("no joint state on {topic} within {timeout:?}; is the robot enabled and publishing?")]
    NoJointStates { topic: String, timeout: Duration },
    #[error("joint states on {topic} stopped for {silence:?} at t = {at:.3} s of the trajectory after {commands_sent} commands; stopped streaming")]
    JointStatesStopped {
        topic: String,
        silence: Duration,
        at: f64,
        commands_sent: usize,
    },
    #[error("the rate {0} Hz is below the 100 Hz Intera needs to stay in command mode")]
    RateTooLow(f64),
    #[error("no robot state on {topic} within {timeout:?}; is this the Sawyer's ROS master (or is rpx-sim intera-node running)?")]
    NoRobotState { topic: String, timeout: Duration },
    #[error("the robot is e-stopped (estop_button {button}, estop_source {source_code}); release the e-stop and reset the robot (intera.sh: enable_robot.py -r), then try again")]
    EStopped { button: u8, source_code: u8 },
    #[error("the robot did not report enabled on {state_topic} within {timeout:?} after enable requests on {enable_topic} (last state: {last:?})")]
    NotEnabled {
        enable_topic: String,
        state_topic: String,
        timeout: Duration,
        last: Box<AssemblyState>,
    },
    #[error("nobody subscribed to {topic} within {timeout:?}; the robot (or rpx-sim intera-node) is not listening for joint commands")]
    NoCommandSubscriber { topic: String, timeout: Duration },
    #[error("joint {joint} is not in the joint states on {topic} (it has {have:?})")]
    MissingJoint {
        joint: String,
        topic: String,
        have: Vec<String>,
    },
    #[error("tracking error {error:.3} rad on {joint} exceeds the bound {bound:.3} rad at t = {at:.3} s of the trajectory (after {commands_sent} commands); stopped and held the measured position")]
    Tracking {
        joint: String,
        error: f64,
        bound: f64,
        at: f64,
        commands_sent: usize,
    },
    #[error("stopped on request at t = {at:.3} s of the trajectory (after {commands_sent} commands); held the measured position")]
    Cancelled { at: f64, commands_sent: usize },
}

/// Where and how fast to stream, and when to stop.
#[derive(Debug, Clone)]
pub struct InteraConfig {
    pub master_uri: String,
    pub node_name: String,
    pub command_topic: String,
    pub state_topic: String,
    /// `intera_core_msgs/AssemblyState`, read by [`InteraArm::enable`].
    pub robot_state_topic: String,
    /// `std_msgs/Bool`, written by [`InteraArm::enable`] (Intera SDK `RobotEnable`).
    pub enable_topic: String,
    pub endpoint_topic: String,
    pub rate_hz: f64,
    /// Joint states (≈ 100 Hz on a Sawyer) silent this long: the robot is gone, stop.
    pub state_timeout: Duration,
    /// Largest |measured − commanded| joint position (rad) before the stream stops and holds;
    /// `None`: not checked.
    pub max_tracking_error: Option<f64>,
    /// How long [`InteraArm::stream`] waits for the robot to connect to the command topic.
    pub subscriber_timeout: Duration,
    /// Hold commands (the measured position) sent when a stream stops on a fault or a request.
    pub hold_commands: usize,
}

impl Default for InteraConfig {
    fn default() -> Self {
        Self {
            master_uri: std::env::var("ROS_MASTER_URI")
                .unwrap_or_else(|_| "http://localhost:11311".into()),
            node_name: "rpx_intera".into(),
            command_topic: "/robot/limb/right/joint_command".into(),
            state_topic: "/robot/joint_states".into(),
            robot_state_topic: "/robot/state".into(),
            enable_topic: "/robot/set_super_enable".into(),
            endpoint_topic: "/robot/limb/right/endpoint_state".into(),
            rate_hz: 100.0,
            state_timeout: Duration::from_millis(200),
            max_tracking_error: None,
            subscriber_timeout: Duration::from_secs(3),
            hold_commands: 5,
        }
    }
}

/// Per-stream hooks: a stop request (Ctrl-C, a gripper fault) and the stream's start time (so
/// gripper commands can run on the same clock in another thread).
#[derive(Debug, Default, Clone)]
pub struct StreamOptions {
    /// Set it to stop: the stream holds the measured position and returns
    /// [`InteraError::Cancelled`].
    pub cancel: Option<Arc<AtomicBool>>,
    /// Receives the instant of t = 0 of the trajectory, once the first command is due.
    pub started: Option<std::sync::mpsc::Sender<Instant>>,
}

/// What a finished stream did.
#[derive(Debug, Clone)]
pub struct StreamReport {
    pub commands_sent: usize,
    pub states_received: usize,
    pub elapsed: Duration,
    pub last_state: Option<JointState>,
    /// Largest |measured − commanded| seen (rad), over the trajectory's joints.
    pub max_tracking_error: f64,
}

/// A JointCommand for positions `q` (POSITION_MODE: only `position` is read by Intera).
pub fn position_command(seq: u32, names: &[String], q: Vec<f64>) -> JointCommand {
    JointCommand {
        header: header(seq, ""),
        mode: JointCommand::POSITION_MODE,
        names: names.to_vec(),
        position: q,
        ..Default::default()
    }
}

/// Where each of `names` sits in a joint state's `name` list.
fn joint_indices(
    names: &[String],
    state: &JointState,
    topic: &str,
) -> Result<Vec<usize>, InteraError> {
    let at: HashMap<&str, usize> = state
        .name
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), i))
        .collect();
    names
        .iter()
        .map(|n| {
            at.get(n.as_str())
                .copied()
                .filter(|&i| i < state.position.len())
                .ok_or_else(|| InteraError::MissingJoint {
                    joint: n.clone(),
                    topic: topic.to_string(),
                    have: state.name.clone(),
                })
        })
        .collect()
}

/// A ROS 1 node that commands the right arm.
pub struct InteraArm {
    config: InteraConfig,
    rt: tokio::runtime::Runtime,
    node: NodeHandle,
    commands: Publisher<JointCommand>,
    states: Subscriber<JointState>,
}

impl InteraArm {
    /// Register with the master, advertise the command topic and subscribe to joint states.
    pub fn connect(config: InteraConfig) -> Result<Self, InteraError> {
        if config.rate_hz < 100.0 {
            return Err(InteraError::RateTooLow(config.rate_hz));
        }
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(InteraError::Runtime)?;
        let (node, commands, states) = rt.block_on(async {
            let node = NodeHandle::new(&config.master_uri, &config.node_name)
                .await
                .map_err(|e| InteraError::Master {
                    master: config.master_uri.clone(),
                    node: config.node_name.clone(),
                    detail: e.to_string(),
                })?;
            let commands = node
                .advertise::<JointCommand>(&config.command_topic, 10, false)
                .await
                .map_err(|e| InteraError::Topic {
                    what: "advertise",
                    topic: config.command_topic.clone(),
                    detail: e.to_string(),
                })?;
            let states = node
                .subscribe::<JointState>(&config.state_topic, 10)
                .await
                .map_err(|e| InteraError::Topic {
                    what: "subscribe to",
                    topic: config.state_topic.clone(),
                    detail: e.to_string(),
                })?;
            Ok::<_, InteraError>((node, commands, states))
        })?;
        Ok(Self {
            config,
            rt,
            node,
            commands,
            states,
        })
    }

    pub fn config(&self) -> &InteraConfig {
        &self.config
    }

    /// Enable the robot as the Intera SDK's `RobotEnable.enable()` does: read
    /// `intera_core_msgs/AssemblyState` on `/robot/state`, and publish `std_msgs/Bool(true)` on
    /// `/robot/set_super_enable` (every 50 ms) until the state says `enabled`. An e-stopped
    /// robot is an error (it needs a reset by the operator, which this never does by itself).
    pub fn enable(&mut self, timeout: Duration) -> Result<AssemblyState, InteraError> {
        let cfg = self.config.clone();
        let node = &self.node;
        self.rt.block_on(async move {
            let topic_err = |what: &'static str, topic: &str, e: String| InteraError::Topic {
                what,
                topic: topic.to_string(),
                detail: e,
            };
            let mut state_sub = node
                .subscribe::<AssemblyState>(&cfg.robot_state_topic, 10)
                .await
                .map_err(|e| topic_err("subscribe to", &cfg.robot_state_topic, e.to_string()))?;
            let enable = node
                .advertise::<Bool>(&cfg.enable_topic, 10, false)
                .await
                .map_err(|e| topic_err("advertise", &cfg.enable_topic, e.to_string()))?;
            let deadline = tokio::time::Instant::now() + timeout;
            let mut last: Option<AssemblyState> = None;
            let mut tick = tokio::time::interval(Duration::from_millis(50));
            loop {
                tokio::select! {
                    msg = state_sub.next() => match msg {
                        Some(Ok(s)) => {
                            if s.stopped {
                                return Err(InteraError::EStopped { button: s.estop_button, source_code: s.estop_source });
                            }
                            if s.enabled {
                                return Ok(s);
                            }
                            last = Some(s);
                        }
                        Some(Err(_)) => {}
                        None => tokio::time::sleep(Duration::from_millis(5)).await,
                    },
                    _ = tick.tick() => {
                        if tokio::time::Instant::now() >= deadline {
                            return Err(match last {
                                None => InteraError::NoRobotState { topic: cfg.robot_state_topic.clone(), timeout },
                                Some(s) => InteraError::NotEnabled {
                                    enable_topic: cfg.enable_topic.clone(),
                                    state_topic: cfg.robot_state_topic.clone(),
                                    timeout,
                                    last: Box::new(s),
                                },
                            });
                        }
                        enable
                            .publish(&Bool { data: true })
                            .await
                            .map_err(|e| topic_err("publish on", &cfg.enable_topic, e.to_string()))?;
                    }
                }
            }
        })
    }

    /// The latest joint positions of `names` (in that order), waiting up to the state timeout
    /// for a fresh joint state.
    pub fn joint_positions(&mut self, names: &[String]) -> Result<Vec<f64>, InteraError> {
        let cfg = &self.config;
        let states = &mut self.states;
        let s = self
            .rt
            .block_on(async move { fresh_state(states, cfg).await })?;
        let idx = joint_indices(names, &s, &cfg.state_topic)?;
        Ok(idx.iter().map(|&i| s.position[i]).collect())
    }

    /// The next endpoint state (`intera_core_msgs/EndpointState`), within `timeout`.
    pub fn endpoint_state(&mut self, timeout: Duration) -> Result<EndpointState, InteraError> {
        let cfg = &self.config;
        let node = &self.node;
        self.rt.block_on(async move {
            let mut sub = node
                .subscribe::<EndpointState>(&cfg.endpoint_topic, 10)
                .await
                .map_err(|e| InteraError::Topic {
                    what: "subscribe to",
                    topic: cfg.endpoint_topic.clone(),
                    detail: e.to_string(),
                })?;
            let got = tokio::time::timeout(timeout, async {
                loop {
                    match sub.next().await {
                        Some(Ok(s)) => return Some(s),
                        Some(Err(_)) => continue,
                        None => return None,
                    }
                }
            })
            .await;
            match got {
                Ok(Some(s)) => Ok(s),
                _ => Err(InteraError::Topic {
                    what: "read",
                    topic: cfg.endpoint_topic.clone(),
                    detail: format!("no endpoint state within {timeout:?}"),
                }),
            }
        })
    }

    /// Stream the trajectory from its start; returns after its last point was sent.
    pub fn stream(&mut self, traj: &JointTrajectory) -> Result<StreamReport, InteraError> {
        self.stream_with(traj, &StreamOptions::default())
    }

    /// Stream the trajectory at `rate_hz` with the joint-state watchdog, the tracking bound and
    /// the stop request of `opts`. On a tracking fault or a stop request it sends
    /// `hold_commands` commands at the measured position (so the arm holds where it is instead
    /// of going on to the last target) and returns the error; on silent joint states it stops
    /// sending at once (the robot is gone; Intera holds by itself when commands stop).
    pub fn stream_with(
        &mut self,
        traj: &JointTrajectory,
        opts: &StreamOptions,
    ) -> Result<StreamReport, InteraError> {
        let cfg = &self.config;
        let (commands, states) = (&self.commands, &mut self.states);
        self.rt.block_on(async move {
            let first = fresh_state(states, cfg).await?;
            let idx = joint_indices(traj.names(), &first, &cfg.state_topic)?;
            // Commands published before the robot's subscriber connected are dropped: wait.
            let t_sub = Instant::now();
            while !commands.has_connected_clients() {
                if t_sub.elapsed() > cfg.subscriber_timeout {
                    return Err(InteraError::NoCommandSubscriber { topic: cfg.command_topic.clone(), timeout: cfg.subscriber_timeout });
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            let measured = |s: &JointState| -> Vec<f64> { idx.iter().map(|&i| s.position.get(i).copied().unwrap_or(f64::NAN)).collect() };
            let mut last_q = measured(&first);
            let mut last_state = Some(first);
            let mut dog = Watchdog::new(cfg.state_timeout, Instant::now());
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / cfg.rate_hz));
            // A late tick is sent late, not bunched: commands are positions, not increments.
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let start = Instant::now();
            if let Some(tx) = &opts.started {
                let _ = tx.send(start);
            }
            let (mut sent, mut received) = (0usize, 1usize);
            let mut last_cmd: Option<Vec<f64>> = None;
            let mut worst = 0.0f64;
            let publish = |seq: usize, q: Vec<f64>| {
                let msg = position_command(seq as u32, traj.names(), q);
                async move {
                    commands.publish(&msg).await.map_err(|e| InteraError::Topic {
                        what: "publish on", topic: cfg.command_topic.clone(), detail: e.to_string(),
                    })
                }
            };
            loop {
                tokio::select! {
                    biased;
                    msg = states.next() => match msg {
                        Some(Ok(s)) => {
                            dog.feed(Instant::now());
                            received += 1;
                            last_q = measured(&s);
                            last_state = Some(s);
                            if let (Some(bound), Some(cmd)) = (cfg.max_tracking_error, &last_cmd) {
                                let (j, e) = last_q.iter().zip(cmd).map(|(m, c)| (m - c).abs()).enumerate()
                                    .fold((0, 0.0f64), |a, (j, e)| if e > a.1 || e.is_nan() { (j, e) } else { a });
                                worst = worst.max(e);
                                if e > bound || e.is_nan() {
                                    let at = start.elapsed().as_secs_f64();
                                    for _ in 0..cfg.hold_commands {
                                        publish(sent, last_q.clone()).await?;
                                        sent += 1;
                                        tick.tick().await;
                                    }
                                    return Err(InteraError::Tracking { joint: traj.names()[j].clone(), error: e, bound, at, commands_sent: sent });
                                }
                            }
                        }
                        // Lagged (dropped old states) or an undecodable message: not a state.
                        Some(Err(_)) => {}
                        // Subscription closed: the watchdog trips on the silence.
                        None => tokio::time::sleep(Duration::from_millis(1)).await,
                    },
                    _ = tick.tick() => {
                        let now = Instant::now();
                        let t = now.duration_since(start).as_secs_f64();
                        if let Err(silence) = dog.check(now) {
                            return Err(InteraError::JointStatesStopped {
                                topic: cfg.state_topic.clone(), silence, at: t, commands_sent: sent,
                            });
                        }
                        if opts.cancel.as_ref().is_some_and(|c| c.load(Ordering::SeqCst)) {
                            for _ in 0..cfg.hold_commands {
                                publish(sent, last_q.clone()).await?;
                                sent += 1;
                                tick.tick().await;
                            }
                            return Err(InteraError::Cancelled { at: t, commands_sent: sent });
                        }
                        let (q, _) = traj.sample(t);
                        last_cmd = Some(q.clone());
                        publish(sent, q).await?;
                        sent += 1;
                        if t >= traj.duration() {
                            return Ok(StreamReport { commands_sent: sent, states_received: received, elapsed: start.elapsed(), last_state, max_tracking_error: worst });
                        }
                    }
                }
            }
        })
    }
}

/// A joint state that arrived after this call began (queued ones are skipped), within the state
/// timeout.
async fn fresh_state(
    states: &mut Subscriber<JointState>,
    cfg: &InteraConfig,
) -> Result<JointState, InteraError> {
    // States queued since connect overflow the subscriber's queue: the first reads can be
    // "lagged" errors, which only mean older messages were dropped. Drain what is queued, then
    // wait for a real one.
    while let Ok(Some(_)) = tokio::time::timeout(Duration::ZERO, states.next()).await {}
    let first = tokio::time::timeout(cfg.state_timeout, async {
        loop {
            match states.next().await {
                Some(Ok(s)) => return Some(s),
                Some(Err(_)) => continue,
                None => return None,
            }
        }
    })
    .await;
    match first {
        Ok(Some(s)) => Ok(s),
        _ => Err(InteraError::NoJointStates {
            topic: cfg.state_topic.clone(),
            timeout: cfg.state_timeout,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roslibrust::RosMessageType;

    #[test]
    fn generated_messages_carry_the_published_md5_sums() {
        // The sums ROS 1 tools report for the official definitions (rosmsg md5).
        assert_eq!(
            JointCommand::DESCRIPTION.md5sum,
            "c8c85922d297da6209a089a906207e5d"
        );
        assert_eq!(
            JointState::DESCRIPTION.md5sum,
            "3066dcd76a6cfaef579bd0f34173e9fd"
        );
        assert_eq!(
            std_msgs::Header::DESCRIPTION.md5sum,
            "2176decaecbce78abc3b96ef049fabed"
        );
        assert_eq!(JointCommand::POSITION_MODE, 1);
        // EndpointState, Bool, Pose: the sums other ROS 1 clients ship for the published
        // definitions; AssemblyState: computed by genmsg (Debian python3-genmsg, ROS's own
        // implementation) from intera_common's definition, which robot/msg copies.
        assert_eq!(
            EndpointState::DESCRIPTION.md5sum,
            "ec04f0f9bc02b3e335181c07d68c2c98"
        );
        assert_eq!(Bool::DESCRIPTION.md5sum, "8b94c1b53db61fb6aed406028ad6332a");
        assert_eq!(Pose::DESCRIPTION.md5sum, "e45d45a5a1ce597b249e23fb30fc871f");
        assert_eq!(
            AssemblyState::DESCRIPTION.md5sum,
            "1dd1da5d897074cd1eece6cc0449a2eb"
        );
        assert_eq!(AssemblyState::ESTOP_SOURCE_BRAIN, 4);
    }

    #[test]
    fn position_commands_fill_names_and_positions_only() {
        let names = vec!["right_j0".to_string(), "right_j1".to_string()];
        let c = position_command(7, &names, vec![0.1, 0.2]);
        assert_eq!((c.mode, c.header.seq), (1, 7));
        assert_eq!(c.names, names);
        assert_eq!(c.position, vec![0.1, 0.2]);
        assert!(c.velocity.is_empty() && c.acceleration.is_empty() && c.effort.is_empty());
        assert!(c.header.stamp.secs > 1_600_000_000);
    }

    #[test]
    fn no_master_is_a_clear_error() {
        let cfg = InteraConfig {
            master_uri: "http://127.0.0.1:9".into(),
            ..InteraConfig::default()
        };
        let err = InteraArm::connect(cfg)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            err.contains("http://127.0.0.1:9") && err.contains("roscore"),
            "{err}"
        );
        let slow = InteraConfig {
            rate_hz: 50.0,
            ..InteraConfig::default()
        };
        assert!(matches!(
            InteraArm::connect(slow),
            Err(InteraError::RateTooLow(_))
        ));
    }
}
