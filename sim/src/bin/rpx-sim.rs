//! `rpx-sim`: the simulated Sawyer world — live observations, episodes, synthetic recordings.
//!
//! ```text
//! rpx-sim observe --task grasp_can --seed 3 -o obs.mcap
//! rpx-sim oracle --task close_microwave --seed 3          # run the scripted oracle, print the report
//! rpx-sim run --task grasp_can --seed 3 --plan plan.json  # run a joint plan (rpx_sim::episode::Plan JSON)
//! rpx-sim tasks                                           # list the tasks
//! rpx-sim record-human --tasks grasp_can,wipe_marker --demos-per-task 3 --seed 1 -o long.mcap
//! rpx-sim intera-node --task grasp_can --seed 3 --gripper-link /tmp/gripper --report out.json
//! ```
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use rpx_sim::episode::{oracle_plan, run_episode, EpisodeOptions, Plan};
use rpx_sim::human::{record_human, RecordOptions};
use rpx_sim::observe::write_observation;
use rpx_sim::tasks::{TaskInstance, TaskKind};

#[derive(Parser)]
#[command(name = "rpx-sim", version, about = "The MuJoCo world of rpx: simulated Sawyer + Robotiq 2F-85, task scenes, recordings")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Render the head camera's RGB-D observation of a task scene (+ calibration, camera-to-base).
    Observe {
        #[arg(long)]
        task: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The task object on top of another object (a fixed box; grasp tasks only): the
        /// paper's hard spatial generalisation.
        #[arg(long)]
        stacked: bool,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 480)]
        height: u32,
    },
    /// Run the task's scripted oracle and print the episode report (JSON).
    Oracle {
        #[arg(long)]
        task: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The task object on top of another object (a fixed box; grasp tasks only): the
        /// paper's hard spatial generalisation.
        #[arg(long)]
        stacked: bool,
    },
    /// Run a joint plan (JSON of rpx_sim::episode::Plan) and print the episode report (JSON).
    Run {
        #[arg(long)]
        task: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The task object on top of another object (a fixed box; grasp tasks only): the
        /// paper's hard spatial generalisation.
        #[arg(long)]
        stacked: bool,
        #[arg(long)]
        plan: PathBuf,
        /// Write head-camera snapshots of the episode here (PNG, named by plan time).
        #[arg(long)]
        snapshots: Option<PathBuf>,
        /// Seconds of plan time between snapshots.
        #[arg(long, default_value_t = 1.0, requires = "snapshots")]
        every: f64,
        /// Snapshot size (width height).
        #[arg(long, num_args = 2, default_values_t = [640, 480], requires = "snapshots")]
        snapshot_size: Vec<u32>,
    },
    /// List the tasks and their commands.
    Tasks,
    /// Serve the task scene's Sawyer over ROS 1 as the real robot does (Intera topics:
    /// joint commands in, joint and endpoint states out, /robot/set_super_enable) and its Robotiq
    /// 2F-85 over Modbus RTU on a pty; steps MuJoCo in real time. On SIGINT/SIGTERM (or
    /// --duration / --exit-after-idle) it settles, evaluates the task's success check and writes
    /// the report (with every JointCommand's arrival time) to --report and stdout.
    #[cfg(feature = "intera")]
    InteraNode {
        #[arg(long)]
        task: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The task object on top of another object (a fixed box; grasp tasks only), as
        /// `rpx-exec --stacked` plans for.
        #[arg(long)]
        stacked: bool,
        /// The ROS master.
        #[arg(long, env = "ROS_MASTER_URI", default_value = "http://localhost:11311")]
        master: String,
        /// Start a socat pty pair and make the gripper's client end this symlink (give it to
        /// rpx-exec --gripper-port).
        #[arg(long, conflicts_with = "gripper_device")]
        gripper_link: Option<PathBuf>,
        /// Serve the gripper on this existing serial device instead (one end of your pty pair).
        #[arg(long)]
        gripper_device: Option<String>,
        /// Write the report (JSON) here too.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Stop when no joint command arrived for this many seconds (after the first one).
        #[arg(long)]
        exit_after_idle: Option<f64>,
        /// Simulated seconds to run after the stop before the success check.
        #[arg(long, default_value_t = 0.5)]
        settle: f64,
    },
    /// Generate one long first-person RGB-D recording (MCAP) of a person doing the tasks, with
    /// device hand tracking and ground truth (camera poses, hand joints, task segments, objects).
    RecordHuman {
        /// Comma-separated task names (`rpx-sim tasks`); all eight when left out.
        #[arg(long, value_delimiter = ',')]
        tasks: Vec<String>,
        #[arg(long, default_value_t = 1)]
        demos_per_task: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(short, long)]
        output: PathBuf,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 480)]
        height: u32,
        #[arg(long, default_value_t = 30)]
        fps: u32,
        /// No progress bar.
        #[arg(long)]
        no_progress: bool,
    },
}

/// The scene `task` randomised by `seed`, its object on a support when `stacked`.
fn task_scene(task: &str, seed: u64, stacked: bool) -> Result<TaskInstance> {
    let t = TaskInstance::new(TaskKind::parse(task)?, seed);
    Ok(if stacked { t.stacked()? } else { t })
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Observe { task, seed, stacked, output, width, height } => {
            let t = task_scene(&task, seed, stacked)?;
            write_observation(&t, &output, width, height)
                .with_context(|| format!("observing task {task} seed {seed}"))?;
            eprintln!("wrote {}", output.display());
        }
        Cmd::Oracle { task, seed, stacked } => {
            let t = task_scene(&task, seed, stacked)?;
            let plan = oracle_plan(&t)?;
            let r = run_episode(&t, &plan, &EpisodeOptions::default())?;
            println!("{}", serde_json::to_string_pretty(&r)?);
        }
        Cmd::Run { task, seed, stacked, plan, snapshots, every, snapshot_size } => {
            let t = task_scene(&task, seed, stacked)?;
            let text = std::fs::read_to_string(&plan).with_context(|| format!("reading {}", plan.display()))?;
            let p: Plan = serde_json::from_str(&text).with_context(|| format!("{}: not a joint plan", plan.display()))?;
            let r = match snapshots {
                None => run_episode(&t, &p, &EpisodeOptions::default())?,
                Some(dir) => {
                    anyhow::ensure!(every > 0.0 && every.is_finite(), "--every {every}: give a positive number of seconds");
                    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
                    let mut w = t.build_world()?;
                    let mut cam = rpx_sim::camera::RgbdCamera::new(&w, rpx_sim::scene::HEAD_CAMERA, snapshot_size[0], snapshot_size[1])?;
                    let mut failed: Option<anyhow::Error> = None;
                    let r = rpx_sim::episode::run_in_world_observed(&t, &mut w, &p, &EpisodeOptions::default(), every, &mut |time, w| {
                        let f = cam.render(w);
                        let path = dir.join(format!("t{time:07.2}.png"));
                        let saved = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone()).ok_or_else(|| anyhow::anyhow!("rendered buffer is not {}×{} RGB", f.width, f.height)).and_then(|img| img.save(&path).with_context(|| format!("writing {}", path.display())));
                        if let (Err(e), None) = (saved, &failed) {
                            failed = Some(e);
                        }
                    })?;
                    if let Some(e) = failed {
                        return Err(e);
                    }
                    eprintln!("rpx-sim: snapshots every {every} s in {}", dir.display());
                    r
                }
            };
            println!("{}", serde_json::to_string_pretty(&r)?);
            // The JSON's check is the task's alone; an obstructed arm voids it (Fault::Obstructed).
            let verdict = match (r.succeeded(), r.voided()) {
                (true, _) => "success".to_string(),
                (false, Some(why)) => format!("failure: the check passed, but {why}"),
                (false, None) => "failure".to_string(),
            };
            eprintln!("rpx-sim: {verdict} ({})", r.check.detail);
        }
        #[cfg(feature = "intera")]
        Cmd::InteraNode { task, seed, stacked, master, gripper_link, gripper_device, report, duration, exit_after_idle, settle } => {
            let t = task_scene(&task, seed, stacked)?;
            intera_node(t, master, gripper_link, gripper_device, report, duration, exit_after_idle, settle)?;
        }
        Cmd::Tasks => {
            for k in TaskKind::ALL {
                println!("{:<16} {}", k.name(), k.command());
            }
        }
        Cmd::RecordHuman { tasks, demos_per_task, seed, output, width, height, fps, no_progress } => {
            let tasks = if tasks.is_empty() {
                TaskKind::ALL.to_vec()
            } else {
                tasks.iter().map(|t| TaskKind::parse(t)).collect::<Result<Vec<_>, _>>()?
            };
            if demos_per_task == 0 {
                bail!("--demos-per-task must be at least 1");
            }
            let opts = RecordOptions { tasks, demos_per_task, seed, width, height, fps, progress: !no_progress };
            let s = record_human(&opts, &output).with_context(|| format!("recording {}", output.display()))?;
            eprintln!(
                "wrote {}: {} frames ({} demos, hand in view in {}, device hand in {}) in {:.1} s, {:.1} frames/s",
                output.display(),
                s.frames,
                s.segments.len(),
                s.hand_visible_frames,
                s.device_hand_frames,
                s.wall_s,
                s.frames_per_s
            );
        }
    }
    Ok(())
}

#[cfg(feature = "intera")]
#[allow(clippy::too_many_arguments)]
fn intera_node(
    t: TaskInstance,
    master: String,
    gripper_link: Option<PathBuf>,
    gripper_device: Option<String>,
    report: Option<PathBuf>,
    duration: Option<f64>,
    exit_after_idle: Option<f64>,
    settle: f64,
) -> Result<()> {
    use rpx_sim::intera_node::{run, GripperPort, NodeOptions};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    for (name, v) in [("--duration", duration), ("--exit-after-idle", exit_after_idle), ("--settle", Some(settle))] {
        if let Some(v) = v {
            if !(v.is_finite() && v >= 0.0) {
                bail!("{name} must be a non-negative number of seconds, got {v}");
            }
        }
    }
    let label = format!("task {} seed {}{}", t.kind, t.seed, if t.is_stacked() { " (stacked)" } else { "" });
    let mut opts = NodeOptions::new(t, &master);
    opts.gripper = gripper_link.map(GripperPort::Link).or(gripper_device.map(GripperPort::Device));
    opts.duration_s = duration;
    opts.exit_after_idle_s = exit_after_idle;
    opts.settle_s = settle;
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)).context("installing the SIGINT/SIGTERM handler")?;
    let r = run(&opts, stop, |ready| {
        eprintln!(
            "rpx-sim intera-node: ready: {label} on {}; gripper {}",
            ready.master_uri,
            ready.gripper_port.as_deref().map(|p| format!("on {p}")).unwrap_or_else(|| "not served".into())
        );
    })
    .with_context(|| format!("intera-node for {label}"))?;
    let json = serde_json::to_string_pretty(&r)?;
    if let Some(p) = &report {
        std::fs::write(p, &json).with_context(|| format!("writing the report {}", p.display()))?;
    }
    eprintln!(
        "rpx-sim intera-node: {} ({}); {} joint commands at {:.1} Hz (max gap {:.1} ms), {} rejected",
        if r.check.success { "success" } else { "failure" },
        r.check.detail,
        r.commands.count,
        r.commands.rate_hz,
        r.commands.max_gap_s * 1e3,
        r.commands.rejected
    );
    println!("{json}");
    Ok(())
}
