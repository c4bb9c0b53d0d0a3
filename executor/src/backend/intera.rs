//! The real Sawyer backend (feature `intera`): Intera over ROS 1 for the arm
//! (`rpx_robot::intera::ros::InteraArm`) and the Robotiq 2F-85 over Modbus RTU for the gripper
//! (`rpx_robot::robotiq::Gripper`), the clients a lab's Sawyer needs.
//!
//! `execute` does, in order, stopping at the first fault:
//! 1. connect to the ROS master, open the gripper's serial port and activate the gripper;
//! 2. enable the robot (`std_msgs/Bool` on `/robot/set_super_enable` until `/robot/state` says
//!    enabled, as the Intera SDK's `RobotEnable` does);
//! 3. read `/robot/joint_states` and prepend a move from there to the plan's start (joint space,
//!    cosine time law, at most `start_speed` rad/s); a start further than `max_start_move` rad on
//!    any joint is refused (that move is not checked against the table: put the arm near the
//!    ready pose first);
//! 4. stream the plan, slowed by `speed_scale`, as `intera_core_msgs/JointCommand` POSITION_MODE on
//!    `/robot/limb/right/joint_command` at 110 Hz (linear between the plan's samples), while a
//!    second thread sends each gripper command at its time on the same clock;
//! 5. stop on: joint states silent for `state_timeout` (the robot or its node is gone: stop
//!    sending at once), tracking error above `max_tracking_error`, a gripper fault or no Modbus
//!    reply, or the cancel flag (Ctrl-C in `rpx-exec`) — holding the measured position where
//!    the robot still answers — and return the fault as an error.
//!
//! No success check exists on a real robot: the outcome's `success` is `None` and its detail
//! says what was streamed.
//!
//! **What this was exercised against** (tests/executor_intera.rs): a real ROS 1 master
//! (`rosmaster` from Debian's `ros-core`), real TCPROS encoding of the Intera message types
//! (definitions in `robot/msg`, MD5 sums checked against the published ones), and
//! `rpx-sim intera-node` standing in for the arm (MuJoCo Sawyer of the task scene); the gripper
//! over Modbus RTU on a `socat` pty pair to the register map backed by the MuJoCo 2F-85. Not
//! exercised here: a real Sawyer's controller, its timing, its e-stop, and a real RS-485 line.
//!
//! **On a real Sawyer**: `export ROS_MASTER_URI=http://<robot>:11311` and `ROS_IP=<this host>`,
//! connect the 2F-85's USB–RS485 adapter, put the arm near the ready pose with the head camera
//! seeing the table, record the observation, then
//! `rpx-exec --backend intera --observation obs.mcap --calibration camera_to_base.toml
//!  --gripper-port /dev/ttyUSB0 --speed-scale 0.3 "grasp the can"` (a dry run: it checks and
//! prints the plan) and, with a hand on the e-stop, the same with `--execute`.
//!
//! ```no_run
//! use rpx_executor::backend::{Backend, intera::{InteraBackend, InteraOptions}};
//! # let plan: rpx_executor::backend::MotionPlan = unimplemented!();
//! let mut opts = InteraOptions::new("http://localhost:11311");
//! opts.gripper_port = Some("/dev/ttyUSB0".into());
//! opts.speed_scale = 0.3;
//! let mut robot = InteraBackend::new(opts)?;
//! let outcome = robot.execute(&plan)?;
//! println!("{}", outcome.detail);
//! # Ok::<(), rpx_executor::backend::BackendError>(())
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use rpx_robot::intera::ros::{InteraArm, InteraConfig, InteraError, StreamOptions};
use rpx_robot::intera::trajectory::JointTrajectory;
use rpx_robot::robotiq::{ClientConfig, Gripper, RobotiqError, Target};

use super::{Backend, BackendError, MotionPlan, Outcome};
use crate::sawyer::{Joints, ARM_JOINTS};

/// Settings of the intera backend.
#[derive(Debug, Clone)]
pub struct InteraOptions {
    pub master_uri: String,
    /// The Robotiq's serial device; `None` refuses plans that command the gripper.
    pub gripper_port: Option<String>,
    /// Plan time is stretched by 1 / `speed_scale` (0 < scale ≤ 1: the plan was checked at 1).
    pub speed_scale: f64,
    /// JointCommand rate. Intera leaves command mode below 100 Hz; 110 Hz keeps the mean above
    /// that when the machine delays a tick (a late tick is sent late, not bunched).
    pub rate_hz: f64,
    /// Joint states silent this long mean the robot is gone.
    pub state_timeout: Duration,
    /// Largest |measured − commanded| joint position, rad.
    pub max_tracking_error: f64,
    /// Joint speed of the move to the plan's start, rad/s.
    pub start_speed: f64,
    /// Largest joint distance (rad) from the measured position to the plan's start.
    pub max_start_move: f64,
    pub enable_timeout: Duration,
    /// Robotiq speed and force bytes (0–255) for the plan's gripper commands.
    pub gripper_speed: u8,
    pub gripper_force: u8,
}

impl InteraOptions {
    pub fn new(master_uri: &str) -> Self {
        Self {
            master_uri: master_uri.to_string(),
            gripper_port: None,
            speed_scale: 1.0,
            rate_hz: 110.0,
            state_timeout: Duration::from_millis(100),
            max_tracking_error: 0.2,
            start_speed: 0.3,
            max_start_move: 1.0,
            enable_timeout: Duration::from_secs(3),
            gripper_speed: 255,
            gripper_force: 128,
        }
    }
}

/// The Sawyer + 2F-85 backend.
pub struct InteraBackend {
    opts: InteraOptions,
    cancel: Arc<AtomicBool>,
}

fn robot_err(e: InteraError) -> BackendError {
    BackendError::Robot(format!("intera: {e}"))
}

fn gripper_err(port: &str, e: RobotiqError) -> BackendError {
    BackendError::Robot(format!("gripper on {port}: {e}"))
}

/// The commanded trajectory: a move from `from` to the plan's start (cosine time law at most
/// `speed` rad/s on the furthest joint), then the plan with its times divided by `scale`.
/// Returns it and the time the plan itself starts.
pub fn build_trajectory(plan: &MotionPlan, from: &Joints, scale: f64, speed: f64) -> Result<(JointTrajectory, f64), BackendError> {
    let start = plan.joints.first().ok_or_else(|| BackendError::InvalidPlan("no joint samples".into()))?.q;
    let dist = from.iter().zip(&start).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let mut points: Vec<(f64, Vec<f64>)> = vec![(0.0, from.to_vec())];
    let mut offset = 0.0;
    if dist > 1e-4 {
        // A cosine profile peaks at π/2 × the mean speed.
        let duration = (dist / speed * std::f64::consts::FRAC_PI_2).max(0.5);
        let n = (duration / 0.02).ceil() as usize;
        for k in 1..=n {
            let tau = k as f64 / n as f64;
            let a = (1.0 - (std::f64::consts::PI * tau).cos()) / 2.0;
            points.push((duration * tau, from.iter().zip(&start).map(|(f, s)| f + (s - f) * a).collect()));
        }
        offset = duration;
    }
    for s in &plan.joints {
        let t = offset + s.t / scale;
        if points.last().is_some_and(|p| t > p.0) {
            points.push((t, s.q.to_vec()));
        }
    }
    let names = ARM_JOINTS.iter().map(|s| s.to_string()).collect();
    let traj = JointTrajectory::new(names, points).map_err(|e| BackendError::InvalidPlan(format!("trajectory: {e}")))?;
    Ok((traj, offset))
}

/// The Robotiq target of a plan's gripper value (0 open … 1 closed).
pub fn gripper_target(closed: f64, speed: u8, force: u8) -> Target {
    Target::raw((closed.clamp(0.0, 1.0) * 255.0).round() as u8, speed, force)
}

impl InteraBackend {
    pub fn new(opts: InteraOptions) -> Result<Self, BackendError> {
        if !(opts.speed_scale > 0.0 && opts.speed_scale <= 1.0) {
            return Err(BackendError::InvalidPlan(format!(
                "speed scale {} is outside (0, 1]: the plan's speeds were checked at 1, so it may only be slowed",
                opts.speed_scale
            )));
        }
        Ok(Self { opts, cancel: Arc::new(AtomicBool::new(false)) })
    }

    /// Set it (e.g. from a Ctrl-C handler) to stop the arm: it holds where it is.
    pub fn cancel_flag(&self) -> Arc<AtomicBool> {
        self.cancel.clone()
    }
}

/// Why the gripper thread stopped the arm.
type GripperFault = Arc<Mutex<Option<String>>>;

/// Send each `(time, closed)` at its time after the stream's start; after each, watch the fingers
/// until they stop or the next command is due. A fault sets `fault` and `cancel`.
///
/// Returns what each command ended in (the fingers' report over Modbus).
// Everything the thread owns, passed once; a struct would only rename the arguments.
#[allow(clippy::too_many_arguments)]
fn gripper_thread(mut g: Gripper, port: String, schedule: Vec<(f64, f64)>, speed: u8, force: u8, started: mpsc::Receiver<Instant>, done: Arc<AtomicBool>, cancel: Arc<AtomicBool>, fault: GripperFault) -> Vec<String> {
    let Ok(t0) = started.recv() else { return Vec::new() };
    let mut sent = Vec::new();
    for (i, &(t, closed)) in schedule.iter().enumerate() {
        let at = t0 + Duration::from_secs_f64(t);
        while Instant::now() < at {
            if done.load(Ordering::SeqCst) || cancel.load(Ordering::SeqCst) {
                return sent;
            }
            std::thread::sleep((at - Instant::now()).min(Duration::from_millis(10)));
        }
        let fail = |e: RobotiqError| {
            if let Ok(mut f) = fault.lock() {
                f.get_or_insert(format!("gripper on {port}: command {i} (closed = {closed:.2} at t = {t:.2} s): {e}"));
            }
            cancel.store(true, Ordering::SeqCst);
        };
        if let Err(e) = g.go_to(gripper_target(closed, speed, force)) {
            fail(e);
            return sent;
        }
        let next = schedule.get(i + 1).map(|n| t0 + Duration::from_secs_f64(n.0));
        let window = next.map(|n| n.saturating_duration_since(Instant::now())).unwrap_or(Duration::from_secs(2)).min(Duration::from_secs(2));
        match g.wait_until_stopped(window) {
            Ok(s) => sent.push(format!(
                "{closed:.0} → {:.1} mm{}",
                s.opening_mm(),
                if s.object_detected() { ", object detected" } else { "" }
            )),
            // Still moving when the next command is due (or the window ended): not a fault.
            Err(RobotiqError::Timeout { status, .. }) => sent.push(format!("{closed:.0} → still moving at {:.1} mm", status.opening_mm())),
            Err(e) => {
                fail(e);
                return sent;
            }
        }
    }
    sent
}

impl Backend for InteraBackend {
    fn name(&self) -> &'static str {
        "intera"
    }

    fn execute(&mut self, plan: &MotionPlan) -> Result<Outcome, BackendError> {
        let o = &self.opts;
        let gripper = match (&o.gripper_port, plan.gripper.is_empty()) {
            (Some(port), _) => {
                let mut g = Gripper::connect(port, ClientConfig::default()).map_err(|e| gripper_err(port, e))?;
                g.activate(Duration::from_secs(5)).map_err(|e| gripper_err(port, e))?;
                Some((g, port.clone()))
            }
            (None, true) => None,
            (None, false) => {
                return Err(BackendError::Robot("the plan commands the gripper: give --gripper-port (the Robotiq 2F-85's serial device, e.g. /dev/ttyUSB0)".into()))
            }
        };
        let cfg = InteraConfig {
            master_uri: o.master_uri.clone(),
            node_name: "/rpx_exec".into(),
            rate_hz: o.rate_hz,
            state_timeout: o.state_timeout,
            max_tracking_error: Some(o.max_tracking_error),
            ..InteraConfig::default()
        };
        let mut arm = InteraArm::connect(cfg).map_err(robot_err)?;
        arm.enable(o.enable_timeout).map_err(robot_err)?;
        let names: Vec<String> = ARM_JOINTS.iter().map(|s| s.to_string()).collect();
        let q = arm.joint_positions(&names).map_err(robot_err)?;
        let from: Joints = std::array::from_fn(|i| q[i]);
        let start = plan.joints[0].q;
        if let Some((j, d)) = from.iter().zip(&start).map(|(a, b)| (a - b).abs()).enumerate().find(|(_, d)| *d > o.max_start_move) {
            return Err(BackendError::Robot(format!(
                "the arm is {d:.2} rad from the plan's start on {} (at most {:.2} rad is moved without a safety check); move it near the ready pose first",
                ARM_JOINTS[j], o.max_start_move
            )));
        }
        let (traj, offset) = build_trajectory(plan, &from, o.speed_scale, o.start_speed)?;
        let schedule: Vec<(f64, f64)> = plan.gripper.iter().map(|g| (offset + g.t / o.speed_scale, g.closed)).collect();

        let (tx, rx) = mpsc::channel();
        let done = Arc::new(AtomicBool::new(false));
        let fault: GripperFault = Arc::default();
        let worker = gripper.map(|(g, port)| {
            let (done, cancel, fault) = (done.clone(), self.cancel.clone(), fault.clone());
            let (speed, force) = (o.gripper_speed, o.gripper_force);
            std::thread::spawn(move || gripper_thread(g, port, schedule, speed, force, rx, done, cancel, fault))
        });
        let streamed = arm.stream_with(&traj, &StreamOptions { cancel: Some(self.cancel.clone()), started: Some(tx) });
        done.store(true, Ordering::SeqCst);
        if streamed.is_err() {
            // Dropping the node unregisters it from the master with synchronous XML-RPC calls
            // (tens of ms): off the stopping path, so the fault reaches the caller at once.
            std::thread::spawn(move || drop(arm));
        }
        let gripper_fault = fault.lock().ok().and_then(|f| f.clone());
        let report = match (streamed, gripper_fault) {
            // A gripper fault cancelled the stream: it is the cause.
            (Err(_), Some(g)) | (Ok(_), Some(g)) => return Err(BackendError::Robot(format!("{g}; the arm stopped and held"))),
            // Not joined: a gripper thread waiting on a dead device must not delay the stop.
            (Err(e), None) => return Err(robot_err(e)),
            (Ok(r), None) => r,
        };
        let gripper_done = match worker {
            Some(h) => h.join().map_err(|_| BackendError::Robot("the gripper thread panicked".into()))?,
            None => Vec::new(),
        };
        if let Some(g) = fault.lock().ok().and_then(|f| f.clone()) {
            return Err(BackendError::Robot(g));
        }
        let secs = report.elapsed.as_secs_f64();
        Ok(Outcome {
            backend: self.name().into(),
            success: None,
            detail: format!(
                "streamed {} joint commands in {secs:.2} s ({:.1} Hz) at speed scale {}, move to start {offset:.2} s, max tracking error {:.3} rad; {} of {} gripper commands sent ({})",
                report.commands_sent,
                (report.commands_sent.saturating_sub(1)) as f64 / secs.max(1e-9),
                o.speed_scale,
                report.max_tracking_error,
                gripper_done.len(),
                plan.gripper.len(),
                gripper_done.join("; ")
            ),
            output: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::{GripperCommand, JointSample};
    use crate::gripper::Interaction;

    fn plan() -> MotionPlan {
        let a = [0.0, -0.8, 0.0, 1.6, 0.0, 0.8, 0.0];
        let mut b = a;
        b[0] = 0.4;
        MotionPlan {
            command: "test".into(),
            interaction: Interaction::Grasp,
            sample_period_s: 1.0,
            joints: vec![JointSample { t: 0.0, q: a }, JointSample { t: 1.0, q: b }],
            gripper: vec![GripperCommand { t: 0.0, closed: 0.0 }, GripperCommand { t: 1.0, closed: 1.0 }],
        }
    }

    #[test]
    fn the_trajectory_moves_to_the_start_then_runs_the_plan_slowed() {
        let p = plan();
        let mut from = p.joints[0].q;
        from[1] -= 0.3;
        let (t, offset) = build_trajectory(&p, &from, 0.5, 0.3).unwrap();
        // 0.3 rad at 0.3 rad/s mean × π/2 for the cosine peak.
        assert!((offset - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{offset}");
        assert!((t.duration() - (offset + 2.0)).abs() < 1e-9, "{}", t.duration());
        assert_eq!(t.sample(0.0).0, from.to_vec());
        assert!((t.sample(offset).0[1] - p.joints[0].q[1]).abs() < 1e-9);
        // Halfway through the slowed plan: halfway along it.
        assert!((t.sample(offset + 1.0).0[0] - 0.2).abs() < 1e-9);
        // Already at the start: no move.
        let (t, offset) = build_trajectory(&p, &p.joints[0].q, 1.0, 0.3).unwrap();
        assert_eq!(offset, 0.0);
        assert!((t.duration() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn speed_scale_must_only_slow_the_plan() {
        for s in [0.0, -1.0, 1.5, f64::NAN] {
            let mut o = InteraOptions::new("http://127.0.0.1:9");
            o.speed_scale = s;
            let e = InteraBackend::new(o).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains("outside (0, 1]"), "{s}: {e}");
        }
        assert_eq!(gripper_target(1.0, 255, 128), Target::raw(255, 255, 128));
        assert_eq!(gripper_target(0.0, 255, 128).position, 0);
    }

    #[test]
    fn no_gripper_port_or_no_master_is_a_clear_error_before_motion() {
        let mut b = InteraBackend::new(InteraOptions::new("http://127.0.0.1:9")).unwrap();
        let e = b.execute(&plan()).unwrap_err().to_string();
        assert!(e.contains("--gripper-port"), "{e}");
        let mut p = plan();
        p.gripper.clear();
        let e = b.execute(&p).unwrap_err().to_string();
        assert!(e.contains("http://127.0.0.1:9") && e.contains("roscore"), "{e}");
    }
}
