//! `rpx-exec --backend intera --execute` end to end through ROS 1, on loopback:
//! - a real ROS master (`rosmaster` from Debian's `ros-core`, installed by setup/setup.sh);
//! - `rpx-sim intera-node`: the MuJoCo Sawyer of the grasp_can scene behind the Intera topics
//!   (real TCPROS encoding of the Intera message types), and the MuJoCo 2F-85 behind the Robotiq
//!   register map on a `socat` pty pair (Modbus RTU);
//! - `rpx-exec` with the same skill index fixture as tests/executor_e2e.rs (five grasp-can demos
//!   synthesised from the simulated world) and an observation from `rpx-sim observe`.
//!
//! Checked: the task's success check passes at the node (the can is lifted and held by both
//! fingers), the JointCommand stream measured where the node receives it is ≥ 100 Hz; when the
//! node is killed mid-trajectory, rpx-exec stops with an error naming the silent joint states
//! within 200 ms of the kill; Ctrl-C stops the arm where it is; without `--execute` nothing is
//! sent.
//!
//! Needs `rosmaster` and `socat` on PATH (setup/setup.sh installs both) and the workspace
//! binaries (`cargo build --workspace --bins`).
mod executor_common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use rpx::{require, RosMaster};
use rpx_executor::sim_demos::DemoClip;
use rpx_robot::intera::ros::roslibrust::ros1::NodeHandle;
use rpx_robot::intera::ros::{InteraArm, InteraConfig, JointCommand};
use rpx_sim::robot::{ARM_JOINTS, READY_QPOS};
use rpx_sim::tasks::TaskKind;

/// The live scene (the sim backend's e2e test grasps this one too).
const LIVE_SEED: u64 = 12;

/// One ROS master at a time: the two tests share the 2 cores and the real-time simulation.
static SERIAL: Mutex<()> = Mutex::new(());

fn fixture() -> &'static (PathBuf, PathBuf) {
    static F: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    F.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("executor_intera");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let demos: Vec<DemoClip> = [1u64, 2, 3, 4, 5].iter().map(|&s| DemoClip::new(TaskKind::GraspCan, s, "grasp the can on the table", "grasp")).collect();
        let others = [("wipe the marker off the table", "wipe"), ("open the box lid", "grasp"), ("turn on the light switch", "press")];
        executor_common::build(&dir, "cans", &demos, &others);
        let obs = dir.join("obs.mcap");
        let st = Command::new(rpx::bin("rpx-sim"))
            .args(["observe", "--task", "grasp_can", "--seed", &LIVE_SEED.to_string(), "-o"])
            .arg(&obs)
            .status()
            .expect("run rpx-sim observe");
        assert!(st.success(), "rpx-sim observe failed");
        (dir, obs)
    })
}



/// `rpx-sim intera-node` with its stderr echoed; killed on drop.
struct SimNode {
    child: Child,
    gripper: PathBuf,
    report: PathBuf,
}

impl SimNode {
    fn start(master: &str, dir: &Path, name: &str) -> SimNode {
        let gripper = dir.join(format!("{name}-gripper"));
        let report = dir.join(format!("{name}-report.json"));
        let _ = std::fs::remove_file(&report);
        let mut child = Command::new(rpx::bin("rpx-sim"))
            .args(["intera-node", "--task", "grasp_can", "--seed", &LIVE_SEED.to_string(), "--master", master, "--gripper-link"])
            .arg(&gripper)
            .arg("--report")
            .arg(&report)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("rpx-sim intera-node starts (cargo build --workspace --bins)");
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().expect("piped stderr");
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("[node] {line}");
                if line.contains(": ready:") {
                    let _ = tx.send(());
                }
            }
        });
        rx.recv_timeout(Duration::from_secs(60)).expect("rpx-sim intera-node reported ready within 60 s");
        SimNode { child, gripper, report }
    }

    /// SIGINT (the node's normal end), then its report.
    fn finish(mut self) -> serde_json::Value {
        let st = Command::new("kill").args(["-INT", &self.child.id().to_string()]).status().expect("kill runs");
        assert!(st.success());
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("wait for the node") {
                assert!(s.success(), "intera-node exited with {s}");
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(20), "intera-node did not stop on SIGINT");
            std::thread::sleep(Duration::from_millis(20));
        }
        serde_json::from_slice(&std::fs::read(&self.report).expect("the node wrote its report")).expect("report JSON")
    }
}

impl Drop for SimNode {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn rpx_exec(index: &Path, obs: &Path, master: &str, gripper: &Path) -> Command {
    let mut c = Command::new(rpx::bin("rpx-exec"));
    c.arg("--index")
        .arg(index)
        .args(["--dataset", "cans", "--backend", "intera", "--observation"])
        .arg(obs)
        .args(["--ros-master", master, "--gripper-port"])
        .arg(gripper)
        .args(["--execute", "grasp the can"]);
    c
}

#[test]
fn the_ros_path_grasps_the_can_with_commands_at_100_hz() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, obs) = fixture();
    require("socat", "socat");
    let master = RosMaster::start();
    let node = SimNode::start(&master.uri, dir, "ok");
    {
        // What the node publishes, read back over TCPROS: joint states by name (head_pan first,
        // as on the Sawyer) at the scene's start pose, and the endpoint state.
        let cfg = InteraConfig { master_uri: master.uri.clone(), node_name: "/test_probe".into(), state_timeout: Duration::from_secs(2), ..Default::default() };
        let mut probe = InteraArm::connect(cfg).expect("probe registers");
        let names: Vec<String> = ARM_JOINTS.iter().map(|s| s.to_string()).collect();
        let q = probe.joint_positions(&names).expect("joint states");
        for (i, (a, b)) in q.iter().zip(READY_QPOS).enumerate() {
            assert!((a - b).abs() < 0.02, "right_j{i} at {a}, ready pose {b}");
        }
        let e = probe.endpoint_state(Duration::from_secs(2)).expect("endpoint state");
        let o = &e.pose.orientation;
        let p = &e.pose.position;
        assert!(e.valid && ((o.x * o.x + o.y * o.y + o.z * o.z + o.w * o.w).sqrt() - 1.0).abs() < 1e-6, "{e:?}");
        assert!((p.x * p.x + p.y * p.y + p.z * p.z).sqrt() < 1.3 && p.x.abs() + p.y.abs() > 0.1, "right_hand at {p:?}");
    }
    let out = rpx_exec(dir, obs, &master.uri, &node.gripper).output().expect("run rpx-exec");
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(out.status.success(), "rpx-exec --backend intera failed:\n{err}");
    assert!(err.contains("intera: executing on") && err.contains("streamed") && err.contains("outcome: executed"), "{err}");
    // The MuJoCo fingers stopped on the can, and the register map said so over Modbus (gOBJ).
    assert!(err.contains("1 → ") && err.contains("mm, object detected"), "{err}");
    let report = node.finish();
    eprintln!("node report: {}", serde_json::to_string(&report["check"]).unwrap());
    let c = &report["commands"];
    let (count, rate, max_gap) = (c["count"].as_u64().unwrap(), c["rate_hz"].as_f64().unwrap(), c["max_gap_s"].as_f64().unwrap());
    eprintln!("JointCommand at the node: {count} commands, {rate:.1} Hz, max gap {:.1} ms, p99 gap {:.1} ms", max_gap * 1e3, c["p99_gap_s"].as_f64().unwrap() * 1e3);
    assert_eq!(report["enabled"], true, "rpx-exec enabled the robot through /robot/set_super_enable");
    assert_eq!(c["rejected"], 0, "{c}");
    assert!(rate >= 100.0, "JointCommand rate at the node {rate:.1} Hz is below 100 Hz");
    // The grasp plan streams for several seconds.
    assert!(count > 300, "{count} commands");
    assert!(report["gripper_modbus_requests"].as_u64().unwrap() > 5, "the gripper was driven over Modbus: {report}");
    assert_eq!(report["check"]["success"], true, "the task failed through the ROS path: {}", report["check"]);
    assert!(report["check"]["detail"].as_str().unwrap().contains("held between both fingers: true"));
}

#[test]
fn killing_the_node_mid_trajectory_stops_rpx_exec_within_200_ms() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, obs) = fixture();
    require("socat", "socat");
    let master = RosMaster::start();
    let mut node = SimNode::start(&master.uri, dir, "kill");
    // Watch the command stream as a second subscriber, to kill the node mid-trajectory.
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let seen = Arc::new(Mutex::new(0usize));
    let s2 = seen.clone();
    let _watcher = rt.block_on(async {
        let nh = NodeHandle::new(&master.uri, "/test_watcher").await.expect("watcher registers");
        let mut sub = nh.subscribe::<JointCommand>("/robot/limb/right/joint_command", 1000).await.expect("subscribe");
        tokio::spawn(async move {
            while let Some(m) = sub.next().await {
                if m.is_ok() {
                    *s2.lock().unwrap() += 1;
                }
            }
        });
        nh
    });
    let mut exec = rpx_exec(dir, obs, &master.uri, &node.gripper).stderr(Stdio::piped()).spawn().expect("run rpx-exec");
    let err = exec.stderr.take().unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let l2 = log.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("[exec] {line}");
            l2.lock().unwrap().push_str(&(line + "\n"));
        }
    });
    // 150 commands: 1.5 s into the stream, well before the grasp plan ends.
    let t0 = Instant::now();
    while *seen.lock().unwrap() < 150 {
        assert!(exec.try_wait().unwrap().is_none(), "rpx-exec ended before the kill:\n{}", log.lock().unwrap());
        assert!(t0.elapsed() < Duration::from_secs(300), "no command stream from rpx-exec");
        std::thread::sleep(Duration::from_millis(2));
    }
    let killed = Instant::now();
    node.child.kill().expect("SIGKILL the node");
    let status = loop {
        if let Some(s) = exec.try_wait().unwrap() {
            break s;
        }
        assert!(killed.elapsed() < Duration::from_secs(5), "rpx-exec kept running after the node died");
        std::thread::sleep(Duration::from_millis(1));
    };
    let reaction = killed.elapsed();
    std::thread::sleep(Duration::from_millis(100));
    let log = log.lock().unwrap().clone();
    eprintln!("rpx-exec exited {:.1} ms after the node was killed ({status})", reaction.as_secs_f64() * 1e3);
    assert!(!status.success(), "{log}");
    assert!(log.contains("joint states on /robot/joint_states stopped"), "the error names the silent joint states:\n{log}");
    assert!(reaction < Duration::from_millis(200), "rpx-exec took {reaction:?} to stop after the kill");
}

#[test]
fn without_execute_the_intera_backend_is_a_dry_run_and_sends_nothing() {
    // Serial too: its planning would take the cores from the timing checks of the others.
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, obs) = fixture();
    let plan = dir.join("intera-dry-run.json");
    let _ = std::fs::remove_file(&plan);
    // No master at this address: a dry run must not even connect.
    let out = Command::new(rpx::bin("rpx-exec"))
        .arg("--index")
        .arg(dir)
        .args(["--dataset", "cans", "--backend", "intera", "--observation"])
        .arg(obs)
        .args(["--ros-master", "http://127.0.0.1:9", "--plan-out"])
        .arg(&plan)
        .arg("grasp the can")
        .output()
        .expect("run rpx-exec");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("intera: dry run") && err.contains("nothing was sent to the robot") && err.contains("Add --execute"), "{err}");
    assert!(err.contains("outcome: not executed (dry run)"), "{err}");
    let written: rpx_executor::backend::MotionPlan = serde_json::from_slice(&std::fs::read(&plan).expect("the plan was written")).expect("plan JSON");
    assert!(written.joints.len() > 10 && written.gripper.iter().any(|g| g.closed > 0.5));
}

#[test]
fn ctrl_c_stops_the_arm_where_it_is() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, obs) = fixture();
    require("socat", "socat");
    let master = RosMaster::start();
    let node = SimNode::start(&master.uri, dir, "sigint");
    let mut exec = rpx_exec(dir, obs, &master.uri, &node.gripper).stderr(Stdio::piped()).spawn().expect("run rpx-exec");
    let err = exec.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    let log = Arc::new(Mutex::new(String::new()));
    let l2 = log.clone();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("[exec] {line}");
            if line.contains("intera: executing on") {
                let _ = tx.send(());
            }
            l2.lock().unwrap().push_str(&(line + "\n"));
        }
    });
    rx.recv_timeout(Duration::from_secs(300)).expect("rpx-exec started executing");
    // Enable + gripper activation take under a second; then 2 s into the 14 s grasp plan.
    std::thread::sleep(Duration::from_secs(3));
    let st = Command::new("kill").args(["-INT", &exec.id().to_string()]).status().expect("kill runs");
    assert!(st.success());
    let asked = Instant::now();
    let status = loop {
        if let Some(s) = exec.try_wait().unwrap() {
            break s;
        }
        assert!(asked.elapsed() < Duration::from_secs(5), "rpx-exec did not stop on SIGINT");
        std::thread::sleep(Duration::from_millis(5));
    };
    eprintln!("rpx-exec stopped {:.1} ms after SIGINT", asked.elapsed().as_secs_f64() * 1e3);
    std::thread::sleep(Duration::from_millis(100));
    let log = log.lock().unwrap().clone();
    assert!(!status.success(), "{log}");
    assert!(log.contains("stopped on request") && log.contains("held the measured position"), "{log}");
    let report = node.finish();
    // Stopped early: far fewer commands than the whole plan's ~1,570, and the can was not lifted.
    let count = report["commands"]["count"].as_u64().unwrap();
    // (How many before the stop depends on how long enabling and activating the gripper took.)
    assert!(count > 20 && count < 800, "{count} commands");
    assert_eq!(report["check"]["success"], false, "{}", report["check"]);
}
