//! `rpx-exec "COMMAND"`: retrieve demonstrations for a language command from a skill index,
//! imitate them in the live scene and execute the checked plan on a backend.
//!
//! ```text
//! rpx-exec --index index --backend sim --scene grasp_can --seed 3 "grasp the can"
//! rpx-exec --index index --backend intera --observation obs.mcap --gripper-port /dev/ttyUSB0 \
//!     --speed-scale 0.3 --execute "grasp the can"     # the real Sawyer (ROS_MASTER_URI)
//! rpx-exec --index index --backend dry-run --observation obs.mcap --plan-out plan.json "wipe the table"
//! rpx-exec --index index --observation obs.mcap --rrd plan.rrd "grasp the can"   # then: rerun plan.rrd
//! rpx-exec --index index --ros-camera --calibration calib.toml "grasp the can"     # the head camera over ROS
//! ```
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use rpx_core::index::Index;
use rpx_executor::backend::{dry_run::DryRun, Backend};
use rpx_executor::gripper::Interaction;
use rpx_executor::imitate::{geometric, Method};
use rpx_executor::observation::Observation;
use rpx_executor::pipeline::{plan_command, Config, Models, Step};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum BackendKind {
    /// The simulated Sawyer (rpx-sim): needs --scene; reports the task's success check.
    Sim,
    /// Validate the plan and write it (--plan-out, and a Rerun recording with --rrd); nothing moves.
    DryRun,
    /// The real Sawyer over ROS 1 (Intera) with the Robotiq 2F-85 over Modbus RTU. A dry run
    /// (validate, print, --plan-out) unless --execute is given.
    Intera,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ImitateKind {
    /// Robust rigid fit of each demo's keypoints to the live ones; demos combined (default).
    Geometric,
    /// Keypoint Action Tokens: the demos as text for an LLM at --llm-url, which continues the
    /// live trajectory; its answer is parsed and validated, retried on garbage (README: KAT).
    Kat,
    /// Baseline for the evaluation: the best-retrieved demo's hand trajectory replayed in the
    /// live camera frame without keypoint alignment.
    Replay,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum CombineKind {
    /// By the retrieved primitive: medoid for a wipe, mean otherwise.
    Auto,
    /// Resampled in time, outliers rejected, averaged by fit confidence.
    Mean,
    /// The one demonstration nearest the others, carried alone (strokes kept in phase).
    Medoid,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum InteractionKind {
    Grasp,
    Press,
    Push,
}

/// Execute a language command on a Sawyer from a skill index: retrieve the Z best clips, find K
/// keypoints common to their first frames and in the live RGB-D frame, imitate the demonstrated
/// hand trajectories in the live scene, map them to Robotiq 2F-85 poses, solve IK, check safety
/// (joint limits, workspace, table plane, joint jumps, speed and acceleration) and execute.
/// Any failed step stops with an error and nothing moves. Each step is printed with its time.
#[derive(Parser, Debug)]
#[command(name = "rpx-exec", version)]
struct Cli {
    /// The task, in plain language, e.g. "wipe the table".
    command: String,
    /// The skill index directory (written by rpx-build).
    #[arg(long, default_value = "index", env = "RPX_INDEX")]
    index: PathBuf,
    /// Dataset (root) of the index to use; needed when the index holds several.
    #[arg(long)]
    dataset: Option<String>,
    /// Where the plan goes.
    #[arg(long, value_enum, default_value_t = BackendKind::DryRun)]
    backend: BackendKind,
    /// An rpx-sim task scene (e.g. grasp_can): the live observation is rendered from it, and
    /// the sim backend runs the plan in it.
    #[arg(long, conflicts_with = "observation")]
    scene: Option<String>,
    /// Seed of the scene's randomisation.
    #[arg(long, default_value_t = 0, requires = "scene")]
    seed: u64,
    /// Stand the scene's task object on top of another object (a fixed box; grasp tasks only):
    /// the paper's hard spatial generalisation, with demonstrations that had it on the table.
    #[arg(long, requires = "scene")]
    stacked: bool,
    /// A live observation recording (MCAP: one RGB-D frame, calibration, camera-to-base pose;
    /// `rpx-sim observe` writes one).
    #[arg(long)]
    observation: Option<PathBuf>,
    /// Take the live observation from the robot's head camera over ROS 1 (at --ros-master): one
    /// colour image (rgb8/bgr8) on --color-topic, the registered depth (16UC1 mm or 32FC1 m) on
    /// --depth-topic within 50 ms of it, and --camera-info-topic. Needs --calibration (the
    /// topics carry no camera-to-base transform).
    #[arg(long, conflicts_with_all = ["observation", "scene"], requires = "calibration")]
    ros_camera: bool,
    /// --ros-camera: the colour `sensor_msgs/Image` topic.
    #[arg(long, default_value = "/camera/color/image_raw")]
    color_topic: String,
    /// --ros-camera: the depth `sensor_msgs/Image` topic (registered to the colour image).
    #[arg(long, default_value = "/camera/aligned_depth_to_color/image_raw")]
    depth_topic: String,
    /// --ros-camera: the colour camera's `sensor_msgs/CameraInfo` topic.
    #[arg(long, default_value = "/camera/color/camera_info")]
    camera_info_topic: String,
    /// --ros-camera: how long to wait for the three topics (ms).
    #[arg(long, default_value_t = 5000)]
    ros_camera_timeout_ms: u64,
    /// Camera-to-base calibration (TOML, see `rpx_executor::calibration`): replaces the
    /// observation's own; needed for recordings that carry none (a real head camera's).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Size of the frame rendered from --scene.
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// In-context imitation method.
    #[arg(long = "imitate", value_enum, default_value_t = ImitateKind::Geometric)]
    imitate: ImitateKind,
    /// Base URL of the OpenAI-compatible chat-completions server for --imitate kat, e.g.
    /// http://127.0.0.1:8000 (`python -m llama_cpp.server --model M.gguf`). An API key, if it
    /// needs one, comes from RPX_LLM_API_KEY; the time one request may take from
    /// RPX_LLM_TIMEOUT_S (default 60).
    #[arg(long, env = "RPX_LLM_URL")]
    llm_url: Option<String>,
    /// Model name sent to the LLM server (llama.cpp's server answers with its loaded model
    /// whatever the name; others want a name their /v1/models lists).
    #[arg(long, env = "RPX_LLM_MODEL", default_value = "default")]
    llm_model: String,
    /// How --imitate geometric combines the demonstrations: a wipe's strokes are out of phase
    /// between demonstrations and a mean cancels them, so auto carries the medoid one for wipes.
    /// Refused with kat and replay, which combine nothing.
    #[arg(long, value_enum, default_value_t = CombineKind::Auto)]
    combine: CombineKind,
    /// --combine mean: how far (fraction of the trajectory's length) each demonstration may be
    /// time-warped onto the most confident one before they are averaged; 0 averages them in
    /// normalised time (their clips start at different points of the motion).
    #[arg(long, default_value_t = geometric::GeometricParams::default().warp_band)]
    warp_band: f64,
    /// KAT: trajectory steps the LLM writes.
    #[arg(long, default_value_t = 10)]
    kat_steps: usize,
    /// KAT: attempts at a valid answer (temperature raised, seed changed each retry).
    #[arg(long, default_value_t = 3)]
    kat_tries: u32,
    /// KAT: extra randomly rotated copies of each demo in the prompt.
    #[arg(long, default_value_t = 0)]
    kat_augment: usize,
    /// Number of clips to retrieve (the paper's Z).
    #[arg(short = 'z', default_value_t = 10)]
    z: usize,
    /// Lowest caption cosine a retrieved clip may have.
    #[arg(long, default_value_t = 0.45)]
    threshold: f32,
    /// Also drop clips more than this below the best clip's cosine (other tasks sharing words).
    #[arg(long, default_value_t = 0.2)]
    retrieval_margin: f32,
    /// Number of keypoints K.
    #[arg(long, default_value_t = 16)]
    keypoints: usize,
    /// Override the interaction type the retrieved clips give.
    #[arg(long, value_enum)]
    interaction: Option<InteractionKind>,
    /// Grasps whose fingers wrap round the object (a power grasp) close the jaws across the
    /// curl and reach the hold by the robot's own approach, instead of the paper's index-tip /
    /// thumb-tip rule (rpx_executor::gripper, "wrap"). Experimental: off by default.
    #[arg(long)]
    wrap_grasps: bool,
    /// Table height in the robot base frame (m); default: the dominant horizontal plane of the
    /// live depth.
    #[arg(long, allow_negative_numbers = true)]
    table_height: Option<f64>,
    /// Clearance the gripper keeps above the table (m); default 0.02 for grasps, 0.005 for
    /// press/push/wipe, which touch it.
    #[arg(long)]
    table_margin: Option<f64>,
    /// Write the checked plan here as JSON (dry-run; with sim, too, before running it).
    #[arg(long)]
    plan_out: Option<PathBuf>,
    /// Write a Rerun recording (.rrd; open it with `rerun FILE`) of the plan: the live RGB-D frame
    /// with its intrinsics and camera pose, the live keypoints and each demo's first-frame ones,
    /// the demos' hand paths after alignment, the predicted hand, the gripper poses, and the
    /// robot's grip site and joint angles over the plan's time (entity paths:
    /// `rpx_executor::viz`). Any backend: written once the plan passes safety, before the backend
    /// runs it; when a step fails (no plan) nothing is written.
    #[arg(long, value_name = "FILE")]
    rrd: Option<PathBuf>,
    /// Also print the full report (retrieval, keypoints, fits, steps, outcome) as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// --backend intera: really move the robot. Without it the intera backend only validates
    /// and prints the plan (and writes --plan-out).
    #[arg(long)]
    execute: bool,
    /// --backend intera and --ros-camera: the robot's ROS master.
    #[arg(long, env = "ROS_MASTER_URI", default_value = "http://localhost:11311")]
    ros_master: String,
    /// --backend intera: the Robotiq 2F-85's serial device (its USB–RS485 adapter, e.g.
    /// /dev/ttyUSB0; `rpx-sim intera-node --gripper-link` makes a pty for the simulated one).
    #[arg(long)]
    gripper_port: Option<String>,
    /// --backend intera: slow the plan down by this factor (0 < s ≤ 1).
    #[arg(long, default_value_t = 1.0)]
    speed_scale: f64,
    /// --backend intera: stop when joint states are silent this long (ms).
    #[arg(long, default_value_t = 100)]
    state_timeout_ms: u64,
    /// --backend intera: stop and hold when a joint is further than this from its command (rad).
    #[arg(long, default_value_t = 0.2)]
    max_tracking_error: f64,
}

fn print_step(s: &Step) {
    eprintln!("[{:>9}] {:>9.4} s  {}", s.name, s.seconds, s.summary);
}

fn run(cli: Cli) -> Result<()> {
    if cli.command.trim().is_empty() {
        bail!("the command is empty; say what to do, e.g. \"grasp the can\"");
    }
    if cli.backend == BackendKind::Sim && cli.scene.is_none() {
        bail!("--backend sim needs --scene TASK (an rpx-sim task, e.g. grasp_can)");
    }
    if cli.scene.is_none() && cli.observation.is_none() && !cli.ros_camera {
        bail!("no live observation: give --observation obs.mcap, --ros-camera --calibration FILE.toml or --scene TASK --seed S");
    }
    if cli.imitate == ImitateKind::Kat && cli.llm_url.as_deref().is_none_or(|u| u.trim().is_empty()) {
        bail!("--imitate kat needs --llm-url URL (or RPX_LLM_URL): an OpenAI-compatible chat-completions server, e.g. `python -m llama_cpp.server --model M.gguf --port 8000` and --llm-url http://127.0.0.1:8000");
    }
    #[cfg(not(feature = "rrd"))]
    if cli.rrd.is_some() {
        bail!("--rrd needs rpx-exec built with the `rrd` feature (Rerun)");
    }
    // The scene (and --stacked) is checked before the index and the models load.
    #[cfg(feature = "sim")]
    let sim = match &cli.scene {
        Some(task) => {
            let s = rpx_executor::backend::sim::SimBackend::new(task, cli.seed).with_context(|| format!("--scene {task}"))?;
            Some(if cli.stacked { s.stacked().with_context(|| format!("--scene {task} --stacked"))? } else { s })
        }
        None => None,
    };
    #[cfg(not(feature = "sim"))]
    if cli.scene.is_some() {
        bail!("--scene needs rpx-exec built with the `sim` feature");
    }

    let index = Index::open(&cli.index, cli.dataset.as_deref()).with_context(|| format!("opening the skill index {}", cli.index.display()))?;
    let t_models = std::time::Instant::now();
    let models = Models::from_env().context("loading the models (RPX_MODELS)")?;
    eprintln!("[   models] {:>9.4} s  MiniLM + Sawyer model loaded", t_models.elapsed().as_secs_f64());

    let calibration = match &cli.calibration {
        Some(p) => Some(rpx_executor::calibration::load_camera_to_base(p).context("--calibration")?),
        None => None,
    };
    let t_obs = std::time::Instant::now();
    let mut obs = match &cli.observation {
        Some(p) => Observation::from_recording_with(p, calibration).with_context(|| format!("--observation {}", p.display()))?,
        None if cli.ros_camera => {
            #[cfg(feature = "intera")]
            {
                use rpx_executor::observation::ros::{CameraTopics, RosCameraOptions};
                let opts = RosCameraOptions {
                    topics: CameraTopics { color: cli.color_topic.clone(), depth: cli.depth_topic.clone(), info: cli.camera_info_topic.clone() },
                    timeout: std::time::Duration::from_millis(cli.ros_camera_timeout_ms),
                    ..Default::default()
                };
                Observation::from_ros(&cli.ros_master, &opts, calibration).context("--ros-camera")?
            }
            #[cfg(not(feature = "intera"))]
            bail!("--ros-camera needs rpx-exec built with the `intera` feature")
        }
        None => {
            #[cfg(feature = "sim")]
            {
                let s = sim.as_ref().context("--scene is required without --observation")?;
                s.observe(cli.width, cli.height).context("rendering the live observation")?
            }
            #[cfg(not(feature = "sim"))]
            unreachable!("checked above")
        }
    };
    if let Some(c) = calibration {
        obs.camera_to_base = c;
    }
    eprintln!("[  observe] {:>9.4} s  {} ({}×{})", t_obs.elapsed().as_secs_f64(), obs.source, obs.intrinsics.width, obs.intrinsics.height);

    let mut cfg = Config::default();
    cfg.retrieval.z = cli.z;
    cfg.retrieval.threshold = cli.threshold;
    cfg.retrieval.relative_margin = cli.retrieval_margin;
    cfg.keypoints.k = cli.keypoints;
    cfg.method = match cli.imitate {
        ImitateKind::Geometric => Method::Geometric,
        ImitateKind::Kat => Method::Kat,
        ImitateKind::Replay => Method::Replay,
    };
    cfg.interaction = cli.interaction.map(|i| match i {
        InteractionKind::Grasp => Interaction::Grasp,
        InteractionKind::Press => Interaction::Press,
        InteractionKind::Push => Interaction::Push,
    });
    if cli.combine != CombineKind::Auto && cli.imitate != ImitateKind::Geometric {
        bail!("--combine applies to --imitate geometric only: kat writes one trajectory and replay carries the best-retrieved clip, so there is nothing to combine; leave --combine out");
    }
    cfg.combine = match cli.combine {
        CombineKind::Auto => None,
        CombineKind::Mean => Some(geometric::Combination::WeightedMean),
        CombineKind::Medoid => Some(geometric::Combination::Medoid),
    };
    if !(0.0..=1.0).contains(&cli.warp_band) {
        bail!("--warp-band {}: expected a fraction of the trajectory's length from 0 to 1", cli.warp_band);
    }
    cfg.geometric.warp_band = cli.warp_band;
    cfg.table_height = cli.table_height;
    cfg.table_margin = cli.table_margin;
    cfg.gripper.wrap_grasps = cli.wrap_grasps;
    cfg.kat.steps = cli.kat_steps;
    cfg.kat.max_tries = cli.kat_tries;
    cfg.kat.augment = cli.kat_augment;
    if let (ImitateKind::Kat, Some(url)) = (cli.imitate, cli.llm_url.as_deref()) {
        let mut llm = rpx_models::openai::ChatConfig::new(url, &cli.llm_model);
        llm.api_key = std::env::var("RPX_LLM_API_KEY").ok().filter(|k| !k.is_empty());
        if let Ok(t) = std::env::var("RPX_LLM_TIMEOUT_S") {
            let secs: f64 = t.trim().parse().ok().filter(|s: &f64| s.is_finite() && *s > 0.0).with_context(|| format!("RPX_LLM_TIMEOUT_S={t:?} is not a positive number of seconds"))?;
            llm.timeout = std::time::Duration::from_secs_f64(secs);
        }
        cfg.llm = Some(llm);
    }

    let planned = match plan_command(&index, &models, &obs, &cli.command, &cfg, &mut print_step) {
        Ok(p) => p,
        Err(e) => bail!("{e}\nnothing was executed"),
    };
    eprintln!("retrieved clips:");
    for c in &planned.retrieval.clips {
        eprintln!("  {:.3}  {}#{}  {:?}  ({})", c.score, c.recording, c.index, c.caption, c.primitive.as_deref().unwrap_or("-"));
    }
    for f in &planned.fits {
        match &f.rejected {
            None => eprintln!("  demo {}: {} inliers of {} used, rms {:.4} m, weight {:.2}", f.label, f.inliers, f.used, f.rms_m, f.weight),
            Some(r) => eprintln!("  demo {}: rejected ({r})", f.label),
        }
    }

    #[cfg(feature = "rrd")]
    if let Some(path) = &cli.rrd {
        let t = std::time::Instant::now();
        rpx_executor::viz::record_plan(path, &obs, &planned, models.robot()).with_context(|| format!("--rrd {}", path.display()))?;
        let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        print_step(&Step { name: "rrd", seconds: t.elapsed().as_secs_f64(), summary: format!("Rerun recording {} ({:.1} MB)", path.display(), bytes as f64 / 1e6) });
    }

    let t_exec = std::time::Instant::now();
    let mut executed = cli.backend == BackendKind::Sim;
    let outcome = match cli.backend {
        BackendKind::DryRun => DryRun::new(cli.plan_out.clone()).execute(&planned.plan)?,
        BackendKind::Intera if !cli.execute => {
            let o = DryRun::new(cli.plan_out.clone()).execute(&planned.plan)?;
            eprintln!(
                "intera: dry run: the plan ({} joint samples over {:.2} s, {} gripper commands) is valid; nothing was sent to the robot at {}. Add --execute to move it.",
                planned.plan.joints.len(),
                planned.plan.duration(),
                planned.plan.gripper.len(),
                cli.ros_master
            );
            o
        }
        BackendKind::Intera => {
            if let Some(p) = &cli.plan_out {
                DryRun::new(Some(p.clone())).execute(&planned.plan)?;
            }
            #[cfg(feature = "intera")]
            {
                use rpx_executor::backend::intera::{InteraBackend, InteraOptions};
                let mut o = InteraOptions::new(&cli.ros_master);
                o.gripper_port = cli.gripper_port.clone();
                o.speed_scale = cli.speed_scale;
                o.state_timeout = std::time::Duration::from_millis(cli.state_timeout_ms);
                o.max_tracking_error = cli.max_tracking_error;
                let mut robot = InteraBackend::new(o)?;
                let cancel = robot.cancel_flag();
                // Ctrl-C (or SIGTERM) while streaming: the backend holds the arm and returns an error.
                ctrlc::set_handler(move || {
                    eprintln!("rpx-exec: stop requested: holding the arm");
                    cancel.store(true, std::sync::atomic::Ordering::SeqCst);
                })
                .context("installing the Ctrl-C handler")?;
                eprintln!("intera: executing on {} (speed scale {})", cli.ros_master, cli.speed_scale);
                executed = true;
                match robot.execute(&planned.plan) {
                    Ok(o) => o,
                    // A fault stopped the arm: say so and exit now (the models and the index need
                    // no clean-up; dropping them would only delay the operator's message).
                    Err(e) => {
                        eprintln!("rpx-exec: error: {e}\nno further commands are sent to the robot");
                        std::process::exit(1);
                    }
                }
            }
            #[cfg(not(feature = "intera"))]
            bail!("--backend intera needs rpx-exec built with the `intera` feature")
        }
        BackendKind::Sim => {
            if let Some(p) = &cli.plan_out {
                DryRun::new(Some(p.clone())).execute(&planned.plan)?;
            }
            #[cfg(feature = "sim")]
            {
                let mut s = sim.context("--backend sim needs --scene")?;
                s.execute(&planned.plan)?
            }
            #[cfg(not(feature = "sim"))]
            bail!("--backend sim needs rpx-exec built with the `sim` feature")
        }
    };
    print_step(&Step { name: "execute", seconds: t_exec.elapsed().as_secs_f64(), summary: format!("{}: {}", outcome.backend, outcome.detail) });
    let verdict = match outcome.success {
        Some(true) => "success",
        Some(false) => "failure",
        None if executed => "executed (this backend has no success check)",
        None => "not executed (dry run)",
    };
    eprintln!("outcome: {verdict}");
    if cli.json {
        let report = serde_json::json!({ "planned": planned, "outcome": outcome });
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    if outcome.success == Some(false) {
        bail!("the task's success check failed: {}", outcome.detail);
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rpx-exec: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
