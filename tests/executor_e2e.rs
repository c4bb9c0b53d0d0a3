//! `rpx-exec` end to end on a skill index synthesised from the simulated world (real renders,
//! real DINO descriptors, oracle hand trajectories; see `rpx_executor::sim_demos`) and a live
//! observation written by `rpx-sim observe`: the dry run writes a plan that passes safety and
//! grasps where the live can is; unknown commands and unsafe demonstrations stop with a clear
//! error, exit non-zero and write no plan; `--rrd` writes a Rerun recording that decodes and holds
//! the plan's entities; `--imitate kat` runs against a real llama.cpp server.
mod executor_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use nalgebra::Point3;
use rpx_executor::backend::MotionPlan;
use rpx_executor::sawyer::Sawyer;
use rpx_executor::sim_demos::DemoClip;
use rpx_sim::tasks::{TaskInstance, TaskKind};

const LIVE_SEED: u64 = 11;
const TABLE_Z: f64 = -0.10;

/// One index with two datasets: `cans` (five grasp-can demonstrations and caption-only clips of
/// other tasks) and `unsafe` (two of them moved 15 cm down, through the table).
/// It lives in cargo's per-target scratch directory (a static is never dropped, so a temporary
/// directory would be left behind in /tmp), rebuilt by each run.
fn fixture() -> &'static (Scratch, PathBuf) {
    static F: OnceLock<(Scratch, PathBuf)> = OnceLock::new();
    F.get_or_init(|| {
        let dir = Scratch(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("executor_e2e"));
        let _ = std::fs::remove_dir_all(dir.path());
        std::fs::create_dir_all(dir.path()).unwrap();
        let demos: Vec<DemoClip> = [1u64, 2, 3, 4, 5].iter().map(|&s| DemoClip::new(TaskKind::GraspCan, s, "grasp the can on the table", "grasp")).collect();
        let others = [("wipe the marker off the table", "wipe"), ("open the box lid", "grasp"), ("turn on the light switch", "press")];
        executor_common::build(dir.path(), "cans", &demos, &others);
        let low: Vec<DemoClip> = demos[..2].iter().map(|d| DemoClip { offset_base: [0.0, 0.0, -0.15], ..d.clone() }).collect();
        executor_common::build(dir.path(), "unsafe", &low, &others);
        let obs = dir.path().join("obs.mcap");
        let st = Command::new(rpx::bin("rpx-sim"))
            .args(["observe", "--task", "grasp_can", "--seed", &LIVE_SEED.to_string(), "-o"])
            .arg(&obs)
            .status()
            .expect("run rpx-sim");
        assert!(st.success(), "rpx-sim observe failed");
        (dir, obs)
    })
}

/// The fixture's directory.
struct Scratch(PathBuf);

impl Scratch {
    fn path(&self) -> &Path {
        &self.0
    }
}

fn exec(dataset: &str, extra: &[&str], command: &str, plan: &Path) -> Output {
    let (dir, obs) = fixture();
    Command::new(rpx::bin("rpx-exec"))
        .arg("--index")
        .arg(dir.path())
        .args(["--dataset", dataset, "--backend", "dry-run", "--observation"])
        .arg(obs)
        .arg("--plan-out")
        .arg(plan)
        .args(extra)
        .arg(command)
        .output()
        .expect("run rpx-exec")
}

#[test]
fn dry_run_writes_a_safe_plan_that_grasps_the_live_can() {
    let (dir, _) = fixture();
    let plan_path = dir.path().join("plan.json");
    let out = exec("cans", &[], "grasp the can", &plan_path);
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}");
    assert!(out.status.success(), "rpx-exec failed:\n{err}");
    for step in ["retrieve", "keypoints", "imitate", "gripper", "IK", "safety", "execute"] {
        assert!(err.contains(&format!("{step}]")), "step {step} not reported:\n{err}");
    }
    assert!(err.contains("grasp the can on the table"), "retrieved clips listed with their captions");
    let plan: MotionPlan = serde_json::from_slice(&std::fs::read(&plan_path).unwrap()).unwrap();
    let arm = Sawyer::load_default().unwrap();
    plan.validate(&arm).unwrap();
    // Safety re-checked from the file: every sample keeps the grip site above the table.
    for s in &plan.joints {
        let z = arm.forward(&s.q).translation.z;
        assert!(z > TABLE_Z + 0.015, "t = {:.2}: grip site at z = {z:.3}", s.t);
    }
    // The gripper closes once, where the live can is.
    let close = plan.gripper.iter().find(|g| g.closed > 0.5).expect("the plan closes the gripper");
    let q = plan.joint_target(close.t).unwrap();
    let site = arm.forward(&q).translation.vector;
    let live = TaskInstance::new(TaskKind::GraspCan, LIVE_SEED);
    let can = Point3::new(live.xy[0], live.xy[1], live.rest_z());
    let dxy = ((site.x - can.x).powi(2) + (site.y - can.y).powi(2)).sqrt();
    eprintln!("grasp at {site:?}, live can at {can:?}: {dxy:.3} m in the table plane");
    // Measured: 0.022 m (patch quantisation and keypoint mismatches; the 2F-85 closes 85 mm
    // around a 66 mm can).
    assert!(dxy < 0.03, "grasp {dxy:.3} m from the live can");
    // The file is also an `rpx-sim run --plan` input.
    let run = Command::new(rpx::bin("rpx-sim"))
        .args(["run", "--task", "grasp_can", "--seed", &LIVE_SEED.to_string(), "--plan"])
        .arg(&plan_path)
        .output()
        .expect("run rpx-sim");
    assert!(run.status.success(), "rpx-sim run rejected the plan: {}", String::from_utf8_lossy(&run.stderr));
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).expect("episode report JSON");
    assert!(report["check"]["success"].is_boolean(), "{report}");
}

/// `--rrd`: the dry run also writes a Rerun recording, which decodes (every message) and holds
/// the live frame, the keypoints, each demonstration, the predicted hand, the gripper poses and
/// one grip-site pose and joint-angle row per joint sample of the plan.
#[test]
fn dry_run_writes_a_rerun_recording_of_the_plan() {
    let (dir, _) = fixture();
    let plan_path = dir.path().join("rrd-plan.json");
    let rrd = dir.path().join("plan.rrd");
    let rrd_arg = rrd.to_str().unwrap();
    let out = exec("cans", &["--rrd", rrd_arg, "--json"], "grasp the can", &plan_path);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "rpx-exec failed:\n{err}");
    assert!(err.contains("rrd]") && err.contains("Rerun recording"), "the recording step is reported:\n{err}");
    let bytes = std::fs::read(&rrd).expect("the .rrd file is written");
    eprintln!("{}: {} bytes", rrd.display(), bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "Rerun's file magic");
    assert!(!dir.path().join("plan.rrd.tmp").exists(), "the temporary file is renamed into place");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--json report");
    let plan: MotionPlan = serde_json::from_value(report["planned"]["plan"].clone()).unwrap();
    let scene = &report["planned"]["scene"];
    let demos = scene["demos"].as_array().unwrap().len();
    let hand_poses = scene["predicted_hand"].as_array().unwrap().len();
    assert!(demos >= 2 && hand_poses >= 2 && !scene["gripper_poses"].as_array().unwrap().is_empty(), "{scene}");

    let rec = rpx_executor::viz::read_rrd(&rrd).expect("the recording decodes");
    assert_eq!(rec.application_id.as_deref(), Some("rpx-exec"));
    let names: Vec<&str> = rec.entities.keys().map(String::as_str).collect();
    eprintln!("entities: {names:?}");
    let entity = |path: &str| rec.entities.get(path).unwrap_or_else(|| panic!("no entity {path} in {names:?}"));
    for path in [
        "world",
        "world/camera",
        "world/keypoints/live",
        "world/gripper/poses",
        "world/gripper/path",
        "world/hand/predicted/wrist",
        "world/hand/predicted/index_tip",
        "world/robot/grip_site_path",
        "world/robot/arm",
        "robot/gripper/closed",
        "plan/summary",
    ] {
        assert!(entity(path).rows >= 1, "{path}");
    }
    let image = entity("world/camera/image");
    assert!(image.components.iter().any(|c| c.starts_with("Pinhole:")) && image.components.iter().any(|c| c.starts_with("Image:")), "{:?}", image.components);
    assert!(entity("world/camera/image/depth").components.iter().any(|c| c.starts_with("DepthImage:")));
    assert!(entity("world/keypoints/live").components.contains("Points3D:positions"));
    // Every retrieved demonstration, as recorded; the accepted ones also aligned onto the live scene.
    for i in 0..demos {
        assert!(entity(&format!("demos/{i}/keypoints")).components.contains("Points3D:positions"), "demo {i}");
        assert!(entity(&format!("demos/{i}/index_tip")).components.contains("LineStrips3D:strips"), "demo {i}");
    }
    let fits = report["planned"]["fits"].as_array().unwrap();
    for (i, f) in fits.iter().enumerate() {
        if f["rejected"].is_null() {
            assert!(entity(&format!("world/demos/{i}/index_tip")).rows == 1 && entity(&format!("world/keypoints/demos/{i}")).rows == 1, "demo {i}");
        }
    }
    // One skeleton per imitated hand pose, one grip-site pose and joint-angle row per joint sample.
    let skeleton = entity("world/hand/predicted/skeleton");
    assert_eq!(skeleton.rows, hand_poses);
    assert!(skeleton.timelines.contains("hand_pose"), "{:?}", skeleton.timelines);
    let site = entity("world/robot/grip_site");
    assert_eq!(site.rows, plan.joints.len());
    assert!(site.timelines.contains("plan_time") && site.components.iter().any(|c| c.starts_with("Transform3D:")), "{site:?}");
    for j in 0..7 {
        let joint = entity(&format!("robot/joints/right_j{j}"));
        assert_eq!(joint.rows, plan.joints.len(), "right_j{j}");
        assert!(joint.components.contains("Scalars:scalars"), "{:?}", joint.components);
    }
    assert_eq!(entity("robot/gripper/closed").rows, plan.gripper.len());

    // A cut-short file is not taken for a recording.
    let cut = dir.path().join("cut.rrd");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert!(rpx_executor::viz::read_rrd(&cut).is_err(), "half a recording decodes");
}

#[test]
fn unknown_command_is_a_clear_error_and_nothing_moves() {
    let (dir, _) = fixture();
    let plan_path = dir.path().join("juggle.json");
    let rrd = dir.path().join("juggle.rrd");
    let out = exec("cans", &["--rrd", rrd.to_str().unwrap()], "juggle three balls", &plan_path);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("no clip matches \"juggle three balls\"") && err.contains("closest captions"), "{err}");
    assert!(err.contains("nothing was executed"), "{err}");
    assert!(!err.contains("keypoints]"), "no step after retrieval ran:\n{err}");
    assert!(!plan_path.exists(), "no plan may be written");
    assert!(!rrd.exists() && !dir.path().join("juggle.rrd.tmp").exists(), "no recording without a plan");
}

#[test]
fn combining_is_refused_where_nothing_is_combined() {
    let (dir, _) = fixture();
    let plan_path = dir.path().join("replay.json");
    let out = exec("cans", &["--imitate", "replay", "--combine", "mean"], "grasp the can", &plan_path);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("--combine applies to --imitate geometric only"), "{err}");
    assert!(!err.contains("retrieve]"), "refused before any step:\n{err}");
    assert!(!plan_path.exists(), "no plan may be written");
}

#[test]
fn a_trajectory_through_the_table_is_rejected_by_name() {
    let (dir, _) = fixture();
    let plan_path = dir.path().join("unsafe.json");
    let out = exec("unsafe", &[], "grasp the can", &plan_path);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("safety: waypoint") && err.contains("above the table plane, below the"), "{err}");
    assert!(err.contains("nothing moved"), "{err}");
    assert!(!plan_path.exists(), "no plan may be written");
}

/// llama.cpp's OpenAI-compatible server (`python -m llama_cpp.server` from the venv that
/// setup/llm.sh builds) on a free loopback port; killed when dropped.
struct LlamaServer {
    child: std::process::Child,
    url: String,
    log: PathBuf,
}

impl LlamaServer {
    fn start(log: PathBuf) -> Self {
        let env_file = rpx::workspace_root().join(".rpx/llm.env");
        let env = std::fs::read_to_string(&env_file).unwrap_or_else(|e| panic!("{}: {e}: run `make setup` (setup/llm.sh builds the LLM server's venv)", env_file.display()));
        let var = |k: &str| env.lines().find_map(|l| l.strip_prefix(&format!("{k}="))).unwrap_or_else(|| panic!("{} has no {k}", env_file.display())).to_string();
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let out = std::fs::File::create(&log).unwrap();
        let child = Command::new(var("RPX_LLM_PYTHON"))
            .args(["-m", "llama_cpp.server", "--model", &var("RPX_LLM_GGUF"), "--host", "127.0.0.1", "--port", &port.to_string()])
            .args(["--n_ctx", "8192", "--n_threads", "2"])
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .expect("start python -m llama_cpp.server");
        let server = LlamaServer { child, url: format!("http://127.0.0.1:{port}"), log };
        // Up when /v1/models answers (the model loads in well under a second; Python imports take longer).
        let t0 = std::time::Instant::now();
        loop {
            if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
                use std::io::{Read, Write};
                let mut reply = String::new();
                if s.write_all(b"GET /v1/models HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").is_ok() && s.read_to_string(&mut reply).is_ok() && reply.starts_with("HTTP/1.1 200") {
                    assert!(reply.contains("SmolLM2-135M"), "{reply}");
                    return server;
                }
            }
            assert!(t0.elapsed().as_secs() < 180, "llama_cpp.server did not answer /v1/models in 180 s: {}", std::fs::read_to_string(&server.log).unwrap_or_default());
            std::thread::sleep(std::time::Duration::from_millis(250));
        }
    }
}

impl Drop for LlamaServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `--imitate kat` against a real local LLM: llama.cpp's server with SmolLM2-135M-Instruct (the
/// GGUF that ships offline). That model is far too small to imitate, so this is a plumbing
/// check: the prompt reaches the server, its answers are parsed and validated, and the outcome
/// is either a checked plan or the clear "answered garbage after N tries" error with no plan.
#[test]
fn kat_through_a_local_llama_cpp_server_plans_or_reports_garbage() {
    let (dir, obs) = fixture();
    let server = LlamaServer::start(dir.path().join("llama-server.log"));
    let plan_path = dir.path().join("kat.json");
    let _ = std::fs::remove_file(&plan_path);
    let t0 = std::time::Instant::now();
    // A short prompt (3 demos × 8 keypoints), few steps and tries: on 2 busy cores the server
    // reads ~35 prompt tokens/s and writes 3–20 tokens/s (measured with 5 × 16 keypoints: 110 s).
    let out = Command::new(rpx::bin("rpx-exec"))
        .arg("--index")
        .arg(dir.path())
        .args(["--dataset", "cans", "--backend", "dry-run", "--observation"])
        .arg(obs)
        .arg("--plan-out")
        .arg(&plan_path)
        .args(["--imitate", "kat", "--llm-url", &server.url, "--llm-model", "smollm2", "--kat-steps", "4", "--kat-tries", "2", "-z", "3", "--keypoints", "8"])
        .arg("grasp the can")
        .env("RPX_LLM_TIMEOUT_S", "900")
        .output()
        .expect("run rpx-exec");
    let secs = t0.elapsed().as_secs_f64();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("{err}\n(rpx-exec --imitate kat took {secs:.1} s)");
    drop(server);
    let log = std::fs::read_to_string(dir.path().join("llama-server.log")).unwrap();
    // The requests reached the server and it answered them.
    let answered = log.matches("\"POST /v1/chat/completions HTTP/1.1\" 200").count();
    assert!((1..=2).contains(&answered), "{answered} chat completions answered; server log:\n{log}");
    if out.status.success() {
        assert!(err.contains("gave a valid trajectory at try"), "{err}");
        let plan: MotionPlan = serde_json::from_slice(&std::fs::read(&plan_path).unwrap()).unwrap();
        plan.validate(&Sawyer::load_default().unwrap()).unwrap();
        eprintln!("outcome: a checked plan from the LLM's trajectory");
    } else if err.contains("kat: the LLM answered garbage after 2 tries") {
        assert_eq!(answered, 2, "both tries asked the server");
        assert!(err.contains("try 1 (temperature 0.0)") && err.contains("try 2 (temperature 0.4)"), "{err}");
        assert!(err.contains("nothing was executed"), "{err}");
        assert!(!plan_path.exists(), "no plan may be written");
        eprintln!("outcome: garbage, as expected of a 135M model");
    } else {
        // A well-formed answer inside the workspace that the later checks refuse.
        assert!(err.contains("gave a valid trajectory at try"), "neither a plan nor the garbage error: {err}");
        assert!(["gripper:", "IK:", "safety:", "timing:"].iter().any(|s| err.contains(s)) && err.contains("nothing was executed"), "{err}");
        assert!(!plan_path.exists(), "no plan may be written");
        eprintln!("outcome: a valid-looking trajectory that a later check refused");
    }
}

/// Without a server URL KAT stops before anything else runs, saying what to give.
#[test]
fn kat_without_an_llm_url_is_a_clear_error_and_stops_before_motion() {
    let plan_path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("kat-nourl.json");
    let out = Command::new(rpx::bin("rpx-exec"))
        .args(["--index", "/nonexistent", "--observation", "/nonexistent.mcap", "--imitate", "kat", "--plan-out"])
        .arg(&plan_path)
        .arg("grasp the can")
        .env_remove("RPX_LLM_URL")
        .output()
        .expect("run rpx-exec");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--imitate kat needs --llm-url URL (or RPX_LLM_URL)"), "{err}");
    assert!(!plan_path.exists());
}

/// A scene that cannot be stacked is refused before the index or the models are opened (the
/// index here does not exist: its error would come first otherwise).
#[test]
fn stacked_on_a_fixture_task_is_refused_before_the_index_opens() {
    let out = Command::new(rpx::bin("rpx-exec"))
        .args(["--index", "/nonexistent", "--backend", "sim", "--scene", "wipe_marker", "--stacked", "wipe the marker off the table"])
        .output()
        .expect("run rpx-exec");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--scene wipe_marker --stacked"), "{err}");
    assert!(!err.contains("opening the skill index"), "{err}");
}

#[test]
fn sim_backend_lifts_the_can_in_a_new_scene() {
    let (dir, _) = fixture();
    let out = Command::new(rpx::bin("rpx-exec"))
        .arg("--index")
        .arg(dir.path())
        .args(["--dataset", "cans", "--backend", "sim", "--scene", "grasp_can", "--seed", "12", "grasp the can"])
        .output()
        .expect("run rpx-exec");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("outcome: success") && err.contains("held between both fingers: true"), "{err}");
}
