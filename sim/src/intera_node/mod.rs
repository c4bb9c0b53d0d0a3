//! `rpx-sim intera-node`: the MuJoCo Sawyer of a task scene behind the Sawyer's own ROS 1
//! interface, so `rpx-exec --backend intera` runs the exact code path it runs on the real robot.
//!
//! What it serves (the Intera SDK's names and types, `rpx_robot::intera::ros`):
//! - subscribes `/robot/limb/right/joint_command` (`intera_core_msgs/JointCommand`); POSITION_MODE
//!   commands drive the arm's joint servos (the velocity fed forward is estimated from successive
//!   commands, as the real joint controller interpolates them); other modes, commands for unknown
//!   joints and commands while disabled are counted as rejected and ignored. When commands stop
//!   for `command_timeout` the arm holds the last one (Intera leaves command mode and holds);
//! - subscribes `/robot/set_super_enable` (`std_msgs/Bool`) and publishes `/robot/state`
//!   (`intera_core_msgs/AssemblyState`) at 10 Hz: what the SDK's `RobotEnable.enable()` uses;
//! - publishes `/robot/joint_states` (`sensor_msgs/JointState`: `head_pan` and `right_j0…6`, as the
//!   Sawyer does) and `/robot/limb/right/endpoint_state` (`intera_core_msgs/EndpointState`, the
//!   `right_hand` body in the base frame) at `state_rate_hz` (100 Hz);
//! - the Robotiq 2F-85's Modbus RTU register map on a serial device (a pty of a `socat` pair it
//!   starts, or one given), backed by the MuJoCo gripper ([`gripper`]), slave 9 at 115200 baud.
//!
//! MuJoCo steps in real time (wall clock) on the calling thread. At the end (a stop request such as
//! SIGINT, `duration_s`, or `exit_after_idle_s` without commands after the first one) it steps
//! `settle_s` more, evaluates the task's success check and returns a [`NodeReport`] that includes
//! every JointCommand's arrival time, so the command rate is measured where the robot receives it.
//!
//! ```no_run
//! use std::sync::{atomic::AtomicBool, Arc};
//! use rpx_sim::intera_node::{run, NodeOptions};
//! use rpx_sim::tasks::{TaskInstance, TaskKind};
//! let opts = NodeOptions::new(TaskInstance::new(TaskKind::GraspCan, 12), "http://127.0.0.1:11311");
//! let report = run(&opts, Arc::new(AtomicBool::new(false)), |ready| eprintln!("{ready:?}"))?;
//! println!("success {} at {:.1} Hz", report.check.success, report.commands.rate_hz);
//! # Ok::<(), rpx_sim::intera_node::NodeError>(())
//! ```

pub mod gripper;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use rpx_robot::intera::ros::roslibrust::ros1::NodeHandle;
use rpx_robot::intera::ros::{
    header, AssemblyState, Bool, EndpointState, JointCommand, JointState, Point, Pose, Quaternion, Twist, Vector3,
};
use rpx_robot::robotiq::device::{serve_service, GripperService};
use rpx_robot::robotiq::registers::{BAUD_RATE, SLAVE_ID};
use serde::Serialize;

use self::gripper::MujocoGripper;
use crate::robot::ARM_JOINTS;
use crate::tasks::{TaskCheck, TaskInstance};
use crate::world::World;

/// Why the node could not run.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("sim: {0}")]
    Sim(#[from] crate::SimError),
    #[error("ROS: {0}; is roscore running at the master URI (ROS_MASTER_URI / --master)?")]
    Ros(String),
    #[error("gripper pty: {0}")]
    Gripper(String),
    #[error("cannot start the ROS runtime: {0}")]
    Runtime(std::io::Error),
}

/// Where the simulated gripper listens.
#[derive(Debug, Clone)]
pub enum GripperPort {
    /// Start `socat` with a pty pair; the client's end appears at this path (a symlink).
    Link(PathBuf),
    /// Serve on this existing serial device (e.g. one end of a pty pair someone else made).
    Device(String),
}

/// Settings of the node.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    pub task: TaskInstance,
    pub master_uri: String,
    pub node_name: String,
    pub gripper: Option<GripperPort>,
    pub state_rate_hz: f64,
    /// Commands older than this are stale: the arm holds the last one.
    pub command_timeout: Duration,
    /// Simulated seconds stepped after the end condition, before the success check.
    pub settle_s: f64,
    /// Stop after this many seconds (wall clock).
    pub duration_s: Option<f64>,
    /// Stop when no command arrived for this long, once one has.
    pub exit_after_idle_s: Option<f64>,
}

impl NodeOptions {
    pub fn new(task: TaskInstance, master_uri: &str) -> Self {
        Self {
            task,
            master_uri: master_uri.to_string(),
            node_name: "/rpx_sim_sawyer".into(),
            gripper: None,
            state_rate_hz: 100.0,
            command_timeout: Duration::from_millis(200),
            settle_s: 0.5,
            duration_s: None,
            exit_after_idle_s: None,
        }
    }
}

/// Printed once the node serves everything.
#[derive(Debug, Clone)]
pub struct Ready {
    pub master_uri: String,
    /// The serial device a Robotiq client opens (the link, or the given device's peer is the
    /// caller's business).
    pub gripper_port: Option<String>,
}

/// The JointCommand stream as the node received it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CommandStats {
    /// POSITION_MODE commands applied.
    pub count: usize,
    /// Commands ignored (disabled robot, other modes, unknown joints), with the first reason.
    pub rejected: usize,
    pub first_rejection: Option<String>,
    /// Receive errors: subscriber queue overflows (messages dropped) or undecodable messages.
    pub receive_errors: u64,
    /// Mean rate over the stream: (count − 1) / (last − first), Hz.
    pub rate_hz: f64,
    /// Largest and 99th-percentile gap between consecutive commands, s.
    pub max_gap_s: f64,
    pub p99_gap_s: f64,
    /// Arrival time of every applied command, seconds since the node started.
    pub times_s: Vec<f64>,
}

impl CommandStats {
    fn finish(&mut self) {
        let t = &self.times_s;
        self.count = t.len();
        if t.len() >= 2 {
            let span = t[t.len() - 1] - t[0];
            self.rate_hz = if span > 0.0 { (t.len() - 1) as f64 / span } else { 0.0 };
            let mut gaps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
            gaps.sort_by(f64::total_cmp);
            self.max_gap_s = gaps[gaps.len() - 1];
            self.p99_gap_s = gaps[((gaps.len() as f64 * 0.99).ceil() as usize).clamp(1, gaps.len()) - 1];
        }
    }
}

/// The outcome of a node run.
#[derive(Debug, Clone, Serialize)]
pub struct NodeReport {
    pub task: String,
    pub seed: u64,
    pub check: TaskCheck,
    pub commands: CommandStats,
    pub enabled: bool,
    /// Joint tracking (rad): RMS and max over the physics steps of the worst joint's
    /// |q − q_cmd| while commands were fresh.
    pub tracking_rms: f64,
    pub tracking_max: f64,
    pub sim_time_s: f64,
    pub wall_s: f64,
    /// Largest amount the simulation fell behind the wall clock, ms.
    pub max_lag_ms: f64,
    pub gripper_modbus_requests: usize,
    pub gripper_opening_mm: f64,
}

#[derive(Debug, Clone, Copy)]
struct Cmd {
    q: [f64; 7],
    qd: [f64; 7],
    at: Instant,
    stamp: f64,
}

/// What the ROS side and the physics loop share.
struct Shared {
    enabled: bool,
    cmd: Option<Cmd>,
    stats: CommandStats,
    /// Latest physics state, for the publishers.
    q: [f64; 7],
    qd: [f64; 7],
    hand: Isometry3<f64>,
    hand_twist: [f64; 6],
}

fn ros_err(what: &str, e: impl std::fmt::Display) -> NodeError {
    NodeError::Ros(format!("{what}: {e}"))
}

/// `socat` making a pty pair with both ends as symlinks; killed on drop, and (through
/// PR_SET_PDEATHSIG) when the node dies without dropping it.
struct Socat(Child);

impl Drop for Socat {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_socat(client: &std::path::Path, device: &std::path::Path) -> Result<Socat, NodeError> {
    use std::os::unix::process::CommandExt;
    for p in [client, device] {
        // A link left by an earlier run would make socat fail.
        let _ = std::fs::remove_file(p);
    }
    let mut cmd = Command::new("socat");
    cmd.arg(format!("pty,raw,echo=0,link={}", client.display()))
        .arg(format!("pty,raw,echo=0,link={}", device.display()))
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    // SAFETY: prctl is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .map_err(|e| NodeError::Gripper(format!("cannot run socat ({e}); install it (apt-get install socat, setup/setup.sh does)")))?;
    let socat = Socat(child);
    let t0 = Instant::now();
    while !(client.exists() && device.exists()) {
        if t0.elapsed() > Duration::from_secs(5) {
            return Err(NodeError::Gripper(format!("socat made no pty links at {} and {} within 5 s", client.display(), device.display())));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(socat)
}

fn ros_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation;
    Pose { position: Point { x: t.x, y: t.y, z: t.z }, orientation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w } }
}

/// Apply one received JointCommand to the shared state.
fn on_command(shared: &Mutex<Shared>, c: JointCommand, t_node: Instant) {
    let now = Instant::now();
    let Ok(mut s) = shared.lock() else { return };
    let reject = |s: &mut Shared, why: String| {
        s.stats.rejected += 1;
        s.stats.first_rejection.get_or_insert(why);
    };
    if !s.enabled {
        return reject(&mut s, "the robot is not enabled (publish true on /robot/set_super_enable)".into());
    }
    if c.mode != JointCommand::POSITION_MODE {
        return reject(&mut s, format!("mode {} (only POSITION_MODE = 1 is simulated)", c.mode));
    }
    if c.names.len() != c.position.len() {
        return reject(&mut s, format!("{} names but {} positions", c.names.len(), c.position.len()));
    }
    let mut q = s.cmd.map(|p| p.q).unwrap_or(s.q);
    for (n, v) in c.names.iter().zip(&c.position) {
        match ARM_JOINTS.iter().position(|j| j == n) {
            Some(i) if v.is_finite() => q[i] = *v,
            _ => return reject(&mut s, format!("joint {n:?} = {v} is not a finite value for one of {ARM_JOINTS:?}")),
        }
    }
    let stamp = f64::from(c.header.stamp.secs) + f64::from(c.header.stamp.nsecs) * 1e-9;
    // Velocity fed forward: the slope between this command and the previous one, by the sender's
    // stamps (steadier than arrival times), when they are a plausible streaming period apart.
    let qd = match s.cmd {
        Some(p) => {
            let dt = if stamp > 0.0 && p.stamp > 0.0 { stamp - p.stamp } else { now.duration_since(p.at).as_secs_f64() };
            if (0.002..=0.05).contains(&dt) {
                std::array::from_fn(|i| (q[i] - p.q[i]) / dt)
            } else {
                [0.0; 7]
            }
        }
        None => [0.0; 7],
    };
    s.cmd = Some(Cmd { q, qd, at: now, stamp });
    s.stats.times_s.push(now.duration_since(t_node).as_secs_f64());
}

/// Serve the task's simulated Sawyer over ROS until `stop` (or an end condition), then report.
/// `on_ready` is called once everything is advertised and the gripper serves.
pub fn run(opts: &NodeOptions, stop: Arc<AtomicBool>, on_ready: impl FnOnce(&Ready)) -> Result<NodeReport, NodeError> {
    let task = &opts.task;
    let mut w: World = task.build_world()?;
    let start_z = task.rest_z();
    let mut progress = task.start_progress(&w);
    let hand_body = w.body_id("right_hand")?;
    // The opening the 2F-85 reports is between its finger pads: measured from the pad geoms,
    // zeroed so the open gripper at start reads the full 85 mm stroke.
    let pads = [w.geom_id("left_fingerpad_collision")?, w.geom_id("right_fingerpad_collision")?];
    let pad_distance = |w: &World| (w.geom_pos(pads[0]) - w.geom_pos(pads[1])).norm() * 1e3;
    let pad_offset = pad_distance(&w) - rpx_robot::robotiq::registers::STROKE_MM;
    let mut opening = rpx_robot::robotiq::registers::STROKE_MM;
    let mut opening_rate = 0.0f64;
    let t_node = Instant::now();

    // The gripper: the register map over the MuJoCo fingers, on a pty.
    let grip = Arc::new(Mutex::new(MujocoGripper::new(t_node)));
    let mut _socat = None;
    let gripper_port = match &opts.gripper {
        None => None,
        Some(port) => {
            let (device, client) = match port {
                GripperPort::Link(link) => {
                    let dev = PathBuf::from(format!("{}.device", link.display()));
                    _socat = Some(start_socat(link, &dev)?);
                    (dev.display().to_string(), Some(link.display().to_string()))
                }
                GripperPort::Device(d) => (d.clone(), None),
            };
            let service = GripperService::with_model(SLAVE_ID, grip.clone());
            let dev = device.clone();
            std::thread::Builder::new()
                .name("robotiq-modbus".into())
                .spawn(move || {
                    if let Err(e) = serve_service(&dev, BAUD_RATE, service) {
                        eprintln!("rpx-sim intera-node: the simulated gripper stopped serving on {dev}: {e}");
                    }
                })
                .map_err(|e| NodeError::Gripper(e.to_string()))?;
            client.or(Some(device))
        }
    };

    let hand0 = w.world_to_base() * w.body_pose(hand_body);
    let shared = Arc::new(Mutex::new(Shared {
        enabled: false,
        cmd: None,
        stats: CommandStats::default(),
        q: w.arm_qpos(),
        qd: [0.0; 7],
        hand: hand0,
        hand_twist: [0.0; 6],
    }));

    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().map_err(NodeError::Runtime)?;
    let period = Duration::from_secs_f64(1.0 / opts.state_rate_hz.max(1.0));
    let lagged = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let node = rt.block_on(async {
        let nh = NodeHandle::new(&opts.master_uri, &opts.node_name).await.map_err(|e| ros_err(&format!("registering {} with {}", opts.node_name, opts.master_uri), e))?;
        let mut commands = nh.subscribe::<JointCommand>("/robot/limb/right/joint_command", 1000).await.map_err(|e| ros_err("subscribing to the joint commands", e))?;
        let mut enable = nh.subscribe::<Bool>("/robot/set_super_enable", 10).await.map_err(|e| ros_err("subscribing to /robot/set_super_enable", e))?;
        let joint_states = nh.advertise::<JointState>("/robot/joint_states", 10, false).await.map_err(|e| ros_err("advertising /robot/joint_states", e))?;
        let endpoint = nh.advertise::<EndpointState>("/robot/limb/right/endpoint_state", 10, false).await.map_err(|e| ros_err("advertising the endpoint state", e))?;
        let robot_state = nh.advertise::<AssemblyState>("/robot/state", 10, true).await.map_err(|e| ros_err("advertising /robot/state", e))?;
        let sh = shared.clone();
        let lg = lagged.clone();
        tokio::spawn(async move {
            while let Some(m) = commands.next().await {
                match m {
                    Ok(c) => on_command(&sh, c, t_node),
                    // The queue overflowed (messages dropped) or a message did not decode.
                    Err(_) => {
                        lg.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        });
        let sh = shared.clone();
        tokio::spawn(async move {
            while let Some(m) = enable.next().await {
                if let (Ok(b), Ok(mut s)) = (m, sh.lock()) {
                    s.enabled = b.data;
                }
            }
        });
        let sh = shared.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            let mut names = vec!["head_pan".to_string()];
            names.extend(ARM_JOINTS.iter().map(|s| s.to_string()));
            let mut seq = 0u32;
            loop {
                tick.tick().await;
                let Ok((q, qd, hand, tw)) = sh.lock().map(|s| (s.q, s.qd, s.hand, s.hand_twist)) else { return };
                let mut position = vec![0.0];
                position.extend(q);
                let mut velocity = vec![0.0];
                velocity.extend(qd);
                let js = JointState { header: header(seq, ""), name: names.clone(), position, velocity, effort: vec![] };
                let es = EndpointState {
                    header: header(seq, "base"),
                    pose: ros_pose(&hand),
                    twist: Twist { linear: Vector3 { x: tw[0], y: tw[1], z: tw[2] }, angular: Vector3 { x: tw[3], y: tw[4], z: tw[5] } },
                    valid: true,
                    ..Default::default()
                };
                let _ = joint_states.publish(&js).await;
                let _ = endpoint.publish(&es).await;
                seq = seq.wrapping_add(1);
            }
        });
        let sh = shared.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            loop {
                tick.tick().await;
                let Ok(enabled) = sh.lock().map(|s| s.enabled) else { return };
                let st = AssemblyState { ready: enabled, enabled, ..Default::default() };
                let _ = robot_state.publish(&st).await;
            }
        });
        Ok::<_, NodeError>(nh)
    })?;
    on_ready(&Ready { master_uri: opts.master_uri.clone(), gripper_port });

    // Physics in real time: step until simulated time catches up with the wall clock.
    let dt = w.timestep();
    let sim0 = w.time();
    let wall0 = Instant::now();
    let (mut se, mut emax, mut n_err) = (0.0, 0.0f64, 0usize);
    let mut max_lag = 0.0f64;
    let mut hold = w.arm_qpos();
    let mut end_at: Option<f64> = None;
    let mut last_hand = hand0;
    let mut last_hand_t = 0.0;
    loop {
        let wall = wall0.elapsed().as_secs_f64();
        if end_at.is_none() {
            let (first_cmd, last_cmd) = shared.lock().map(|s| (s.stats.times_s.first().copied(), s.cmd.map(|c| c.at))).unwrap_or((None, None));
            let idle = opts.exit_after_idle_s.zip(last_cmd).is_some_and(|(idle, at)| first_cmd.is_some() && at.elapsed().as_secs_f64() > idle);
            if stop.load(Ordering::SeqCst) || opts.duration_s.is_some_and(|d| wall >= d) || idle {
                end_at = Some(w.time() - sim0 + opts.settle_s);
            }
        }
        if let Some(e) = end_at {
            if w.time() - sim0 >= e {
                break;
            }
        }
        let lag = wall - (w.time() - sim0);
        max_lag = max_lag.max(lag * 1e3);
        // Catch up at most 50 ms per pass, so a stalled machine slows the sim, not the ROS side.
        let mut budget = (0.05 / dt) as usize;
        while w.time() - sim0 < wall && budget > 0 {
            budget -= 1;
            let now = Instant::now();
            let cmd = shared.lock().ok().and_then(|s| s.cmd);
            match cmd {
                Some(c) if now.duration_since(c.at) <= opts.command_timeout => {
                    // Between commands, follow the commanded velocity for up to one period.
                    let age = now.duration_since(c.at).as_secs_f64().min(period.as_secs_f64() * 1.2);
                    let q: [f64; 7] = std::array::from_fn(|i| c.q[i] + c.qd[i] * age);
                    w.set_arm_target_vel(q, c.qd);
                    hold = c.q;
                    let m = w.arm_qpos();
                    let e = (0..7).map(|i| (m[i] - q[i]).abs()).fold(0.0, f64::max);
                    se += e * e;
                    emax = emax.max(e);
                    n_err += 1;
                }
                _ => w.set_arm_target(hold),
            }
            let closed = grip.lock().map(|mut g| g.setpoint_closed(now)).unwrap_or(0.0);
            w.set_gripper(closed);
            w.step();
            task.update_progress(&w, &mut progress, start_z);
            let o = pad_distance(&w) - pad_offset;
            // Rate smoothed over ~20 ms: contact chatter is not motion.
            opening_rate += ((o - opening) / dt - opening_rate) * 0.1;
            opening = o;
            if let Ok(mut g) = grip.lock() {
                g.measured(opening, opening_rate, Instant::now());
            }
        }
        let hand = w.world_to_base() * w.body_pose(hand_body);
        let t = w.time() - sim0;
        let twist = if t > last_hand_t {
            let h = t - last_hand_t;
            let v = (hand.translation.vector - last_hand.translation.vector) / h;
            let r = (hand.rotation * last_hand.rotation.inverse()).scaled_axis() / h;
            [v.x, v.y, v.z, r.x, r.y, r.z]
        } else {
            [0.0; 6]
        };
        last_hand = hand;
        last_hand_t = t;
        if let Ok(mut s) = shared.lock() {
            s.q = w.arm_qpos();
            s.qd = w.arm_qvel();
            s.hand = hand;
            s.hand_twist = twist;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let check = task.evaluate(&w, &progress);
    let (mut stats, enabled) = shared.lock().map(|s| (s.stats.clone(), s.enabled)).unwrap_or_default();
    stats.receive_errors = lagged.load(Ordering::Relaxed);
    stats.finish();
    let (requests, opening) = grip.lock().map(|g| (g.requests, g.measured_mm())).unwrap_or((0, 0.0));
    drop(node);
    Ok(NodeReport {
        task: task.kind.name().into(),
        seed: task.seed,
        check,
        commands: stats,
        enabled,
        tracking_rms: if n_err > 0 { (se / n_err as f64).sqrt() } else { 0.0 },
        tracking_max: emax,
        sim_time_s: w.time() - sim0,
        wall_s: wall0.elapsed().as_secs_f64(),
        max_lag_ms: max_lag,
        gripper_modbus_requests: requests,
        gripper_opening_mm: opening,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_stats_measure_rate_and_gaps() {
        let mut s = CommandStats { times_s: (0..101).map(|i| i as f64 * 0.01).collect(), ..Default::default() };
        s.times_s[50] += 0.004;
        s.finish();
        assert_eq!(s.count, 101);
        assert!((s.rate_hz - 100.0).abs() < 1e-9, "{}", s.rate_hz);
        assert!((s.max_gap_s - 0.014).abs() < 1e-9, "{}", s.max_gap_s);
        assert!(s.p99_gap_s >= 0.01 - 1e-12);
    }
}
