//! `InteraArm` against a real ROS 1 master (`rosmaster` from Debian's `ros-core`) and a stand-in
//! Sawyer node (roslibrust, in this test) that publishes `/robot/joint_states` and records the
//! `JointCommand`s it receives.
//!
//! Feature `intera` only: `cargo test -p rpx-robot --features intera --test intera_ros`
//! (needs `apt-get install ros-core`).
#![cfg(feature = "intera")]

use std::net::{TcpListener, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use roslibrust::ros1::NodeHandle;
use rpx_robot::intera::ros::{InteraArm, InteraConfig, InteraError, JointCommand, JointState};
use rpx_robot::intera::trajectory::JointTrajectory;

/// `rosmaster --core` on a free port; killed on drop.
struct Master {
    child: Child,
    uri: String,
}

impl Master {
    fn start() -> Master {
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .expect("a free local port");
        let child = Command::new("rosmaster")
            .args(["--core", "-p", &port.to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("rosmaster runs (apt-get install ros-core)");
        let t0 = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(10),
                "rosmaster did not listen on {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        Master {
            child,
            uri: format!("http://127.0.0.1:{port}"),
        }
    }
}

impl Drop for Master {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

type CommandLog = Arc<Mutex<Vec<(Instant, JointCommand)>>>;

/// One test at a time: each runs a master and nodes, and the rate checks need the cores.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The stand-in robot: joint states at 200 Hz while `publishing` is set; records commands.
fn fake_robot(
    rt: &tokio::runtime::Runtime,
    uri: &str,
    publishing: Arc<AtomicBool>,
) -> (NodeHandle, CommandLog) {
    let log: CommandLog = Arc::default();
    let log2 = log.clone();
    let nh = rt.block_on(async move {
        let nh = NodeHandle::new(uri, "/fake_sawyer")
            .await
            .expect("fake robot registers");
        let states = nh
            .advertise::<JointState>("/robot/joint_states", 10, false)
            .await
            .expect("advertise");
        let mut commands = nh
            .subscribe::<JointCommand>("/robot/limb/right/joint_command", 1000)
            .await
            .expect("subscribe");
        tokio::spawn(async move {
            while let Some(Ok(c)) = commands.next().await {
                log2.lock().expect("log lock").push((Instant::now(), c));
            }
        });
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(5));
            let names: Vec<String> = (0..7).map(|i| format!("right_j{i}")).collect();
            loop {
                tick.tick().await;
                if publishing.load(Ordering::SeqCst) {
                    let s = JointState {
                        name: names.clone(),
                        position: vec![0.0; 7],
                        ..Default::default()
                    };
                    let _ = states.publish(&s).await;
                }
            }
        });
        nh
    });
    (nh, log)
}

fn ramp(duration: f64) -> JointTrajectory {
    let names: Vec<String> = (0..7).map(|i| format!("right_j{i}")).collect();
    JointTrajectory::new(names, vec![(0.0, vec![0.0; 7]), (duration, vec![0.5; 7])]).expect("valid")
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn streams_position_commands_at_100_hz_along_the_trajectory() {
    let _one = serial();
    let master = Master::start();
    let rt = runtime();
    let (_robot, log) = fake_robot(&rt, &master.uri, Arc::new(AtomicBool::new(true)));
    let cfg = InteraConfig {
        master_uri: master.uri.clone(),
        state_timeout: Duration::from_millis(300),
        ..Default::default()
    };
    let mut arm = InteraArm::connect(cfg).expect("arm node registers");
    // Let the robot's subscriber connect to the command publisher (a real Sawyer does the same).
    std::thread::sleep(Duration::from_millis(700));

    let report = arm
        .stream(&ramp(1.0))
        .expect("stream completes while joint states flow");
    assert!((95..=110).contains(&report.commands_sent), "{report:?}");
    assert!(
        report.elapsed >= Duration::from_millis(990)
            && report.elapsed < Duration::from_millis(1300),
        "{report:?}"
    );
    assert!(
        report.states_received > 100,
        "{} states",
        report.states_received
    );
    std::thread::sleep(Duration::from_millis(200));

    let log = log.lock().expect("log lock").clone();
    assert!(
        log.len() >= 90,
        "robot got {} of {} commands",
        log.len(),
        report.commands_sent
    );
    let span = log[log.len() - 1].0.duration_since(log[0].0).as_secs_f64();
    let rate = (log.len() - 1) as f64 / span;
    assert!(rate >= 95.0, "command rate {rate:.1} Hz");
    for (_, c) in &log {
        assert_eq!(c.mode, JointCommand::POSITION_MODE);
        assert_eq!(c.names.len(), 7);
        assert_eq!(c.position.len(), 7);
    }
    // Positions follow the ramp: non-decreasing, ending at the last point.
    assert!(log
        .windows(2)
        .all(|w| w[1].1.position[0] >= w[0].1.position[0] - 1e-12));
    let last = &log[log.len() - 1].1.position;
    assert!((last[3] - 0.5).abs() < 1e-9, "last command {last:?}");
    eprintln!("robot received {} commands at {rate:.1} Hz", log.len());
}

#[test]
fn stops_streaming_when_joint_states_stop() {
    let _one = serial();
    let master = Master::start();
    let rt = runtime();
    let publishing = Arc::new(AtomicBool::new(true));
    let (_robot, log) = fake_robot(&rt, &master.uri, publishing.clone());
    let timeout = Duration::from_millis(150);
    let cfg = InteraConfig {
        master_uri: master.uri.clone(),
        state_timeout: timeout,
        ..Default::default()
    };
    let mut arm = InteraArm::connect(cfg).expect("arm node registers");
    std::thread::sleep(Duration::from_millis(700));

    let cut = Arc::new(Mutex::new(None));
    let (p, c) = (publishing.clone(), cut.clone());
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(500));
        p.store(false, Ordering::SeqCst);
        *c.lock().expect("cut lock") = Some(Instant::now());
    });
    let err = arm.stream(&ramp(3.0)).expect_err("the robot went silent");
    let ended = Instant::now();
    let cut = cut.lock().expect("cut lock").expect("states were cut");
    match &err {
        InteraError::JointStatesStopped { at, silence, .. } => {
            assert!(*at > 0.45 && *at < 1.0, "stopped at t = {at}");
            assert!(
                *silence > timeout && *silence < timeout + Duration::from_millis(100),
                "{silence:?}"
            );
        }
        other => panic!("expected JointStatesStopped, got {other}"),
    }
    assert!(err.to_string().contains("/robot/joint_states"), "{err}");
    let reaction = ended.duration_since(cut);
    assert!(
        reaction < timeout + Duration::from_millis(100),
        "stopped {reaction:?} after the cut"
    );
    // Nothing is sent after the stop.
    std::thread::sleep(Duration::from_millis(200));
    let log = log.lock().expect("log lock");
    assert!(
        log.iter()
            .all(|(t, _)| *t <= ended + Duration::from_millis(20)),
        "commands after the stop"
    );
}

#[test]
fn no_joint_states_at_all_is_a_clear_error() {
    let _one = serial();
    let master = Master::start();
    let cfg = InteraConfig {
        master_uri: master.uri.clone(),
        state_timeout: Duration::from_millis(200),
        ..Default::default()
    };
    let mut arm = InteraArm::connect(cfg).expect("arm node registers");
    let t0 = Instant::now();
    let err = arm
        .stream(&ramp(1.0))
        .expect_err("nobody publishes joint states");
    assert!(matches!(err, InteraError::NoJointStates { .. }), "{err}");
    assert!(t0.elapsed() < Duration::from_millis(600));
    assert!(err.to_string().contains("is the robot enabled"), "{err}");
}

#[test]
fn tracking_error_and_stop_requests_hold_the_measured_position() {
    let _one = serial();
    let master = Master::start();
    let rt = runtime();
    // The stand-in robot never moves: its joint states stay at 0 while the ramp goes to 0.5.
    let (_robot, log) = fake_robot(&rt, &master.uri, Arc::new(AtomicBool::new(true)));
    let cfg = InteraConfig {
        master_uri: master.uri.clone(),
        state_timeout: Duration::from_millis(300),
        max_tracking_error: Some(0.1),
        ..Default::default()
    };
    let mut arm = InteraArm::connect(cfg).expect("arm node registers");
    // Let the robot's subscriber connect to the command publisher first: the tracking error
    // comes 0.2–0.4 s in, and commands sent before the TCPROS link is up are lost (1 run in 4
    // found none logged without this wait).
    std::thread::sleep(Duration::from_millis(700));
    let err = arm.stream(&ramp(1.0)).expect_err("the arm does not follow");
    match &err {
        // 0.1 rad of a 0.5 rad/s ramp: 0.2 s in, plus a state period or two.
        InteraError::Tracking {
            error, bound, at, ..
        } => {
            assert!(*error > *bound && *at > 0.18 && *at < 0.4, "{err}");
        }
        other => panic!("expected a tracking error, got {other}"),
    }
    assert!(
        err.to_string().contains("right_j0") && err.to_string().contains("held"),
        "{err}"
    );
    std::thread::sleep(Duration::from_millis(100));
    let holds: Vec<f64> = log
        .lock()
        .expect("log")
        .iter()
        .rev()
        .take(5)
        .map(|(_, c)| c.position[3])
        .collect();
    assert_eq!(
        holds,
        vec![0.0; 5],
        "the last commands hold the measured position"
    );

    // A stop request: the same hold, then Cancelled.
    let mut arm = InteraArm::connect(InteraConfig {
        node_name: "rpx_intera_2".into(),
        max_tracking_error: None,
        ..arm.config().clone()
    })
    .expect("second arm node registers");
    std::thread::sleep(Duration::from_millis(700));
    let cancel = Arc::new(AtomicBool::new(false));
    let cut = Arc::new(Mutex::new(None));
    let (c, k) = (cancel.clone(), cut.clone());
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(1200));
        c.store(true, Ordering::SeqCst);
        *k.lock().expect("cut lock") = Some(Instant::now());
    });
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = rpx_robot::intera::ros::StreamOptions {
        cancel: Some(cancel),
        started: Some(tx),
    };
    let err = arm
        .stream_with(&ramp(5.0), &opts)
        .expect_err("stopped on request");
    let stopped = Instant::now();
    let started = rx.try_recv().expect("the start instant was sent");
    assert!(matches!(err, InteraError::Cancelled { .. }), "{err}");
    let asked = cut
        .lock()
        .expect("cut lock")
        .expect("the stop was requested");
    // Five hold commands at 100 Hz after the request, then the error; long before the ramp's end.
    assert!(
        stopped.duration_since(asked) < Duration::from_millis(120),
        "stopped {:?} after the request",
        stopped.duration_since(asked)
    );
    assert!(stopped.duration_since(started) < Duration::from_secs(3));
    std::thread::sleep(Duration::from_millis(100));
    let log = log.lock().expect("log");
    let last = &log[log.len() - 1].1;
    assert_eq!(
        last.position[3], 0.0,
        "held at the measured position, not the ramp's"
    );
}

#[test]
fn enable_publishes_until_the_robot_state_says_enabled() {
    use rpx_robot::intera::ros::{AssemblyState, Bool};
    let _one = serial();
    let master = Master::start();
    let rt = runtime();
    let estop = Arc::new(AtomicBool::new(false));
    let e2 = estop.clone();
    let uri = master.uri.clone();
    let _robot = rt.block_on(async move {
        let nh = NodeHandle::new(&uri, "/fake_sawyer_state")
            .await
            .expect("registers");
        let state = nh
            .advertise::<AssemblyState>("/robot/state", 10, false)
            .await
            .expect("advertise");
        let mut enable = nh
            .subscribe::<Bool>("/robot/set_super_enable", 10)
            .await
            .expect("subscribe");
        let enabled = Arc::new(AtomicBool::new(false));
        let en = enabled.clone();
        tokio::spawn(async move {
            while let Some(Ok(b)) = enable.next().await {
                en.store(b.data, Ordering::SeqCst);
            }
        });
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(20));
            loop {
                tick.tick().await;
                let stopped = e2.load(Ordering::SeqCst);
                let s = AssemblyState {
                    enabled: enabled.load(Ordering::SeqCst) && !stopped,
                    stopped,
                    estop_button: if stopped {
                        AssemblyState::ESTOP_BUTTON_PRESSED
                    } else {
                        0
                    },
                    estop_source: if stopped {
                        AssemblyState::ESTOP_SOURCE_USER
                    } else {
                        0
                    },
                    ..Default::default()
                };
                let _ = state.publish(&s).await;
            }
        });
        nh
    });
    let mut arm = InteraArm::connect(InteraConfig {
        master_uri: master.uri.clone(),
        ..Default::default()
    })
    .expect("arm node registers");
    let s = arm
        .enable(Duration::from_secs(3))
        .expect("the robot enables");
    assert!(s.enabled && !s.stopped);
    estop.store(true, Ordering::SeqCst);
    std::thread::sleep(Duration::from_millis(100));
    let err = arm.enable(Duration::from_secs(3)).expect_err("e-stopped");
    assert!(
        matches!(
            err,
            InteraError::EStopped {
                button: 1,
                source_code: 1
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("release the e-stop"), "{err}");
}
