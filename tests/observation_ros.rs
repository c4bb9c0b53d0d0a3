//! `Observation::from_ros` (and `rpx-exec --ros-camera`'s source) against a real ROS 1 master on
//! loopback: the test publishes a frame rendered by `rpx-sim observe` (read back with
//! `Observation::from_recording`) as `sensor_msgs/Image` colour (bgr8) and depth (16UC1 mm) and
//! `sensor_msgs/CameraInfo` with roslibrust, and checks the received observation is that frame;
//! a wrong depth encoding, a silent topic and a missing calibration are clear errors.
//!
//! Needs `rosmaster` on PATH (setup/setup.sh installs Debian's `ros-core`) and the workspace
//! binaries (`cargo build --workspace --bins`).

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rpx::RosMaster;
use rpx_executor::observation::ros::{CameraTopics, RosCameraOptions};
use rpx_executor::observation::Observation;
use rpx_robot::intera::ros::roslibrust::ros1::NodeHandle;
use rpx_robot::intera::ros::{now_stamp, CameraInfo, Image};


/// A frame rendered by `rpx-sim observe` (small, so the test is quick).
fn rendered_frame() -> Observation {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("observation_ros");
    std::fs::create_dir_all(&dir).unwrap();
    let obs = dir.join("obs.mcap");
    let st = Command::new(rpx::bin("rpx-sim"))
        .args(["observe", "--task", "grasp_can", "--seed", "3", "--width", "160", "--height", "120", "-o"])
        .arg(&obs)
        .status()
        .expect("run rpx-sim observe (cargo build --workspace --bins)");
    assert!(st.success(), "rpx-sim observe failed");
    Observation::from_recording(&obs).expect("read the rendered frame")
}

fn messages(f: &Observation, depth_encoding: &str) -> (Image, Image, CameraInfo) {
    let (w, h) = (f.intrinsics.width, f.intrinsics.height);
    let bgr: Vec<u8> = f.rgb.pixels().flat_map(|p| [p.0[2], p.0[1], p.0[0]]).collect();
    let color = Image { height: h, width: w, encoding: "bgr8".into(), is_bigendian: 0, step: w * 3, data: bgr, ..Default::default() };
    let mm: Vec<u8> = f.depth_m.iter().flat_map(|&m| rpx_core::camera::depth_m_to_mm(m).to_le_bytes()).collect();
    let depth = Image { height: h, width: w, encoding: depth_encoding.into(), is_bigendian: 0, step: w * 2, data: mm, ..Default::default() };
    let info = CameraInfo {
        height: h,
        width: w,
        distortion_model: "plumb_bob".into(),
        D: vec![0.0; 5],
        K: f.intrinsics.k_matrix().into(),
        R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0].into(),
        P: f.intrinsics.p_matrix().into(),
        ..Default::default()
    };
    (color, depth, info)
}

/// Publishes the pair (same stamp, every 50 ms) and the CameraInfo on `topics` until dropped;
/// `info: false` leaves the CameraInfo topic silent.
struct Camera {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Camera {
    fn start(master: &str, name: &str, topics: &CameraTopics, msgs: (Image, Image, CameraInfo), info: bool) -> Camera {
        let stop = Arc::new(AtomicBool::new(false));
        let (master, name, topics, s) = (master.to_string(), name.to_string(), topics.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
            rt.block_on(async move {
                let node = NodeHandle::new(&master, &name).await.expect("camera node registers");
                let cp = node.advertise::<Image>(&topics.color, 2, false).await.expect("advertise colour");
                let dp = node.advertise::<Image>(&topics.depth, 2, false).await.expect("advertise depth");
                let ip = node.advertise::<CameraInfo>(&topics.info, 2, false).await.expect("advertise info");
                let (mut c, mut d, mut i) = msgs;
                let mut seq = 0;
                while !s.load(Ordering::Relaxed) {
                    let stamp = now_stamp();
                    for m in [&mut c.header, &mut d.header, &mut i.header] {
                        m.stamp = stamp.clone();
                        m.seq = seq;
                        m.frame_id = "camera_color_optical_frame".into();
                    }
                    seq += 1;
                    let _ = cp.publish(&c).await;
                    let _ = dp.publish(&d).await;
                    if info {
                        let _ = ip.publish(&i).await;
                    }
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            });
        });
        Camera { stop, thread: Some(thread) }
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn opts(topics: &CameraTopics, node: &str) -> RosCameraOptions {
    RosCameraOptions { topics: topics.clone(), timeout: Duration::from_secs(5), node_name: node.into(), ..Default::default() }
}

#[test]
fn the_ros_head_camera_gives_the_published_frame_and_clear_errors() {
    let frame = rendered_frame();
    let master = RosMaster::start();
    let topics = CameraTopics::default();
    // A calibration that is not the recording's, to check it is the one used.
    let calib = rpx_core::geometry::Pose::translation(0.1, -0.2, 0.9) * frame.camera_to_base;

    // No calibration: refused before any ROS traffic, naming --calibration.
    let e = Observation::from_ros(&master.uri, &opts(&topics, "rpx_test_nocal"), None).unwrap_err().to_string();
    assert!(e.contains("--calibration"), "{e}");

    {
        let _cam = Camera::start(&master.uri, "fake_camera", &topics, messages(&frame, "16UC1"), true);
        let obs = Observation::from_ros(&master.uri, &opts(&topics, "rpx_test_ok"), Some(calib)).expect("observation from ROS");
        assert_eq!(obs.intrinsics, frame.intrinsics);
        assert_eq!(obs.rgb.dimensions(), frame.rgb.dimensions());
        assert!(obs.rgb.as_raw() == frame.rgb.as_raw(), "the colour pixels differ from the published frame");
        assert_eq!(obs.depth_m.len(), frame.depth_m.len());
        let worst = obs.depth_m.iter().zip(&frame.depth_m).map(|(a, b)| if *b > 0.0 && b.is_finite() { (a - b).abs() } else { a.abs() }).fold(0.0f32, f32::max);
        assert!(worst <= 0.0005 + 1e-6, "depth differs by up to {worst} m");
        assert!(frame.depth_m.iter().filter(|&&d| d > 0.0).count() > frame.depth_m.len() / 2, "the rendered depth is mostly empty");
        assert_eq!(obs.camera_to_base, calib);
        assert!(obs.source.contains(&master.uri), "{}", obs.source);
    }
    {
        // A depth encoding that is not 16UC1/32FC1: the error names it and the topic.
        let _cam = Camera::start(&master.uri, "fake_camera_8u", &topics, messages(&frame, "8UC1"), true);
        let e = Observation::from_ros(&master.uri, &opts(&topics, "rpx_test_enc"), Some(calib)).unwrap_err().to_string();
        assert!(e.contains("8UC1") && e.contains(&topics.depth), "{e}");
    }
    {
        // CameraInfo silent: the error names that topic (and not the ones that spoke).
        let _cam = Camera::start(&master.uri, "fake_camera_noinfo", &topics, messages(&frame, "16UC1"), false);
        let mut o = opts(&topics, "rpx_test_silent");
        o.timeout = Duration::from_secs(2);
        let e = Observation::from_ros(&master.uri, &o, Some(calib)).unwrap_err().to_string();
        assert!(e.contains(&topics.info) && !e.contains(&topics.color) && e.contains("no message"), "{e}");
    }
}
