//! One evaluation run: record a synthetic recording with `rpx-sim record-human`, build it with
//! `rpx-build` through the synthetic pipeline (device hand tracking) into a temporary index,
//! measure every stage against the ground truth, run a few `rpx-exec --backend sim` episodes,
//! and check the floors. The binaries are the ones next to the running executable (the same
//! target directory).
//!
//! ```no_run
//! use rpx_eval::run::{run, RunConfig};
//! let results = run(&RunConfig::quick(1), None).unwrap();
//! println!("{}", serde_json::to_string_pretty(&results).unwrap());
//! ```
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use std::collections::BTreeMap;

use crate::consistency::{keypoint_consistency, TaskSpread};
use crate::evaluate::{evaluate_index, StageMetrics};
use crate::experiments::{build_summary, first_seeds, only_tasks, run_config, run_config_with, stage_table, step_latency, ConfigRun, DistractorSplit, ExecSpec, HardSpatial, StageTiming, StepLatency, Succession, ZPoint};
use crate::floors::Checked;
use crate::language::{hard_language, LanguageResult};
use crate::measure::run_measured;
use crate::oracle::{copy_index, write_aligned_index, write_oracle_index, LiveScene, OracleSummary};
use crate::truth::Truth;
use crate::experiments::{distractors, run_episode};
use rpx_sim::tasks::{TaskInstance, TaskKind};

/// The synthetic pipeline (`eval/pipelines/synthetic.toml`), built into the binary so a run
/// works from any directory.
pub const SYNTHETIC_PIPELINE: &str = include_str!("../pipelines/synthetic.toml");

/// What to record, build and execute.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// "quick" or "full".
    pub mode: String,
    pub seed: u64,
    pub tasks: Vec<String>,
    pub demos_per_task: usize,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    /// Tasks executed with `rpx-exec --backend sim` (only those also recorded).
    pub exec_tasks: Vec<String>,
    /// Episodes (scene seeds 0..n) per executed task; 0 skips execution.
    pub episodes: usize,
    /// Width and height of the live frame rendered for rpx-exec.
    pub exec_width: u32,
    pub exec_height: u32,
    /// Parallel jobs of rpx-build.
    pub jobs: usize,
    /// Table 1 configurations to run, in order (geometric, replay, oracle, aligned; kat is added when
    /// `llm_url` is set).
    #[serde(default = "default_configs")]
    pub configs: Vec<String>,
    /// Z values of the retrieval ablation (Z = 10 reuses Table 1's geometric episodes).
    #[serde(default)]
    pub z_values: Vec<usize>,
    /// Scene seeds (0..n) per task of the Z ablation and of learning in succession.
    #[serde(default)]
    pub ablation_trials: usize,
    /// Learning in succession: tasks and demos per task of the second batch (none: skipped).
    #[serde(default)]
    pub succession_tasks: Vec<String>,
    #[serde(default)]
    pub succession_demos: usize,
    /// An OpenAI-compatible LLM server for the KAT configuration, and its model name.
    #[serde(default)]
    pub llm_url: Option<String>,
    #[serde(default)]
    pub llm_model: Option<String>,
    /// Scene seeds (0..n) per executed task of the live-alignment metric (crate::alignment: the
    /// steps up to imitation in-process, about 2 s each; 0 skips it).
    #[serde(default)]
    pub alignment_seeds: usize,
    /// A pipeline file to build with instead of the embedded `eval/pipelines/synthetic.toml`
    /// (to measure a pipeline change without rebuilding rpx-eval).
    #[serde(default)]
    pub pipeline: Option<PathBuf>,
    /// Keep the work directory's recording when its stamp (`recordings/long.json`) says it was
    /// recorded with this run's tasks, demos, seed, size and fps (to measure a compiler change
    /// without recording again; the build is then incremental).
    #[serde(default)]
    pub reuse_recording: bool,
}

fn default_configs() -> Vec<String> {
    ["geometric", "replay", "oracle", "aligned"].map(String::from).to_vec()
}

impl RunConfig {
    /// `rpx-eval quick` (CI): 4 tasks × 2 demos at 320×240, 15 fps; Table 1 with 2 scene seeds
    /// per task (geometric, replay, oracle); Z ∈ {1, 5, 10, 20} and learning in succession (one
    /// new task, 2 demos) with 1 seed per task; the live alignment on 5 scene seeds per task.
    pub fn quick(seed: u64) -> Self {
        RunConfig {
            mode: "quick".into(),
            seed,
            tasks: ["grasp_can", "wipe_marker", "close_microwave", "turn_on_light"].map(String::from).to_vec(),
            demos_per_task: 2,
            width: 320,
            height: 240,
            fps: 15,
            exec_tasks: ["grasp_can", "wipe_marker", "close_microwave", "turn_on_light"].map(String::from).to_vec(),
            episodes: 2,
            exec_width: 320,
            exec_height: 240,
            jobs: 2,
            configs: default_configs(),
            z_values: vec![1, 5, 10, 20],
            ablation_trials: 1,
            succession_tasks: vec!["pick_up_phone".into()],
            succession_demos: 2,
            llm_url: None,
            llm_model: None,
            alignment_seeds: 5,
            pipeline: None,
            reuse_recording: false,
        }
    }
    /// `rpx-eval full` (`make eval`): all eight tasks × 10 demos at 320×240, 15 fps; Table 1 with
    /// 10 scene seeds per task; the Z ablation with 5; learning in succession adds 3 more demos
    /// of two tasks (every task is already in the first batch) and re-runs all tasks with 5; the
    /// live alignment on 10 scene seeds per task.
    pub fn full(seed: u64) -> Self {
        let all: Vec<String> = ["grasp_can", "grasp_beer", "pick_up_phone", "open_box", "close_microwave", "push_rack", "wipe_marker", "turn_on_light"].map(String::from).to_vec();
        RunConfig {
            mode: "full".into(),
            tasks: all.clone(),
            exec_tasks: all,
            demos_per_task: 10,
            episodes: 10,
            exec_width: 640,
            exec_height: 480,
            ablation_trials: 5,
            succession_tasks: vec!["grasp_can".into(), "open_box".into()],
            succession_demos: 3,
            alignment_seeds: 10,
            ..Self::quick(seed)
        }
    }
    /// The tasks executed (those also recorded).
    pub fn executed_tasks(&self) -> Vec<String> {
        self.exec_tasks.iter().filter(|t| self.tasks.contains(t)).cloned().collect()
    }
}

/// The machine the numbers were measured on.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Machine {
    pub cpu: String,
    pub logical_cpus: usize,
    /// `git describe --always --dirty` of the checkout rpx-eval was built from ("unknown"
    /// outside one): a dirty tree means the binaries carried uncommitted changes.
    #[serde(default)]
    pub source: String,
}

impl Machine {
    /// From /proc/cpuinfo ("unknown" elsewhere).
    pub fn detect() -> Machine {
        let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = info.lines().find_map(|l| l.strip_prefix("model name").and_then(|r| r.split_once(':')).map(|(_, v)| v.trim().to_string())).unwrap_or_else(|| "unknown".into());
        let logical_cpus = info.lines().filter(|l| l.starts_with("processor")).count();
        let source = Command::new("git")
            .args(["-C", concat!(env!("CARGO_MANIFEST_DIR"), "/.."), "describe", "--always", "--dirty"])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_else(|| "unknown".into());
        Machine { cpu, logical_cpus, source }
    }
}

/// Wall time of each step (seconds).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Timings {
    pub record_s: f64,
    pub build_s: f64,
    #[serde(default)]
    pub oracle_s: f64,
    #[serde(default)]
    pub succession_s: f64,
    #[serde(default)]
    pub alignment_s: f64,
    pub metrics_s: f64,
    pub exec_s: f64,
    pub total_s: f64,
}

/// The recording that was evaluated.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RecordingInfo {
    pub frames: usize,
    pub task_segments: usize,
    pub seconds: f64,
    /// Kept from the work directory (`--reuse-recording`), not recorded by this run.
    #[serde(default)]
    pub reused: bool,
}

/// One `rpx-exec --backend sim` episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Episode {
    pub scene_seed: u64,
    /// "success", "failure" (the task's check failed) or "error" (nothing executed).
    pub outcome: String,
    /// The last line rpx-exec printed about it.
    pub detail: String,
    pub seconds: f64,
    /// Distractor objects in the scene (rpx_sim::tasks::TaskInstance of this seed).
    #[serde(default)]
    pub distractors: usize,
    /// rpx-exec's timed steps, as it printed them.
    #[serde(default)]
    pub steps: Vec<crate::experiments::StepTime>,
    /// Peak resident memory of the rpx-exec process, MB.
    #[serde(default)]
    pub max_rss_mb: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TaskExecution {
    pub task: String,
    pub command: String,
    pub episodes: Vec<Episode>,
    pub success_rate: f64,
}

impl TaskExecution {
    /// The row of `episodes`, with their success rate (0 without episodes).
    pub fn new(task: String, command: String, episodes: Vec<Episode>) -> Self {
        let rate = if episodes.is_empty() { 0.0 } else { episodes.iter().filter(|e| e.outcome == "success").count() as f64 / episodes.len() as f64 };
        TaskExecution { task, command, episodes, success_rate: rate }
    }
    /// How many of its episodes succeeded.
    pub fn successes(&self) -> usize {
        self.episodes.iter().filter(|e| e.outcome == "success").count()
    }
}

/// Everything executed: Table 1 per configuration and the ablations.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Execution {
    /// Table 1: one run per configuration (geometric first).
    pub configs: Vec<ConfigRun>,
    /// Configuration name → mean success over tasks (what the execution floor reads).
    pub mean_success: BTreeMap<String, f64>,
    pub z_ablation: Vec<ZPoint>,
    pub distractors: Vec<DistractorSplit>,
    /// The grasp tasks with their object on top of another object (seeds 0..ablation_trials).
    #[serde(default)]
    pub hard_spatial: Option<HardSpatial>,
    pub succession: Option<Succession>,
    /// rpx-exec's per-step latency over every episode.
    pub latency: Vec<StepLatency>,
    /// Configurations that could not run, with why.
    pub skipped: Vec<(String, String)>,
    /// Why no episode ran, when none did.
    pub not_run: Option<String>,
}

impl Execution {
    pub fn config(&self, name: &str) -> Option<&ConfigRun> {
        self.configs.iter().find(|c| c.spec.name == name)
    }
}

/// Peak resident memory of each child process, MB.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct MemoryPeaks {
    pub record_mb: Option<f64>,
    pub build_mb: Option<f64>,
    /// The largest over every rpx-exec episode.
    pub exec_mb: Option<f64>,
}

/// Everything a run produced; `results.json` is this, serialised.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Results {
    pub format: u32,
    pub config: RunConfig,
    pub machine: Machine,
    pub recording: RecordingInfo,
    pub timings: Timings,
    /// Steps that failed, each with its error (the metrics they would feed are missing).
    pub stage_errors: Vec<String>,
    pub metrics: Option<StageMetrics>,
    /// rpx-build's per-stage table of the first (cold) build.
    #[serde(default)]
    pub build_stages: Vec<StageTiming>,
    #[serde(default)]
    pub memory: MemoryPeaks,
    /// Keypoint consistency per task (spread after ground-truth alignment).
    #[serde(default)]
    pub keypoint_consistency: Vec<TaskSpread>,
    /// Retrieval of the indirect commands (crate::language::HARD_COMMANDS).
    #[serde(default)]
    pub hard_language: Vec<LanguageResult>,
    /// The ground-truth oracle index.
    #[serde(default)]
    pub oracle: Option<OracleSummary>,
    /// The executor's demonstration → live fits against the true ones (crate::alignment).
    #[serde(default)]
    pub alignment: Option<crate::alignment::Alignment>,
    pub execution: Execution,
    /// Filled by the caller after checking.
    pub floors: Vec<Checked>,
}

impl Results {
    /// A run that has measured nothing yet.
    pub fn empty(config: RunConfig, machine: Machine) -> Self {
        Self {
            format: 2,
            config,
            machine,
            recording: RecordingInfo::default(),
            timings: Timings::default(),
            stage_errors: vec![],
            metrics: None,
            build_stages: vec![],
            memory: MemoryPeaks::default(),
            keypoint_consistency: vec![],
            hard_language: vec![],
            oracle: None,
            alignment: None,
            execution: Execution::default(),
            floors: vec![],
        }
    }
}

/// Why a run could not even start or produce results.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{bin} not found next to {exe} (build the workspace binaries: cargo build --workspace --bins)")]
    MissingBinary { bin: String, exe: String },
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("--reuse-recording: {path} was recorded with {recorded}, this run asks for {wanted} (drop --reuse-recording to record again, or use another --work)")]
    StaleRecording { path: String, recorded: String, wanted: String },
}

/// What `rpx-sim record-human` was asked for, as stamped next to a kept recording. It names
/// the request, not the build of rpx-sim: after changing `sim/`, record again.
fn recording_stamp(cfg: &RunConfig) -> serde_json::Value {
    serde_json::json!({ "tasks": cfg.tasks, "demos_per_task": cfg.demos_per_task, "seed": cfg.seed, "width": cfg.width, "height": cfg.height, "fps": cfg.fps })
}

/// Whether `rec` can be reused: it exists with a stamp equal to `wanted`. A recording without a
/// stamp (or with another) is an error, so that nothing is measured against the wrong recording.
fn reusable(rec: &Path, stamp: &Path, wanted: &serde_json::Value) -> Result<bool, RunError> {
    if !rec.is_file() {
        return Ok(false);
    }
    let recorded = std::fs::read(stamp).ok().and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
    match recorded {
        Some(r) if &r == wanted => Ok(true),
        r => Err(RunError::StaleRecording { path: rec.display().to_string(), recorded: r.map_or("no stamp".to_string(), |r| r.to_string()), wanted: wanted.to_string() }),
    }
}

/// Path of workspace binary `name` next to the running executable (or in its parent, for a
/// test harness in target/<profile>/deps).
pub fn sibling_binary(name: &str) -> Result<PathBuf, RunError> {
    let exe = std::env::current_exe().map_err(|e| RunError::Io { what: "locating the running executable".into(), source: e })?;
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    for d in [Some(dir.as_path()), dir.parent()].into_iter().flatten() {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(RunError::MissingBinary { bin: name.into(), exe: exe.display().to_string() })
}

/// Run `cmd`, measured; Ok((output, peak MB)) on success, Err(the tail of the output) otherwise.
fn run_logged(cmd: Command, what: &str) -> Result<(String, f64), String> {
    let out = run_measured(cmd).map_err(|e| format!("{what}: could not start: {e}"))?;
    let text = format!("{}{}", out.stderr, out.stdout);
    if out.success {
        Ok((text, out.max_rss_mb))
    } else {
        let tail: Vec<&str> = text.lines().rev().take(12).collect::<Vec<_>>().into_iter().rev().collect();
        let status = out.code.map_or("killed by a signal".to_string(), |c| format!("exit status {c}"));
        Err(format!("{what} failed ({status}): {}", tail.join("\n")))
    }
}

/// `rpx-sim record-human` into `out`.
fn record(sim: &Path, tasks: &[String], demos: usize, seed: u64, cfg: &RunConfig, out: &Path) -> Result<(String, f64), String> {
    let mut c = Command::new(sim);
    c.arg("record-human").arg("--tasks").arg(tasks.join(",")).args(["--demos-per-task", &demos.to_string(), "--seed", &seed.to_string()]);
    c.args(["--width", &cfg.width.to_string(), "--height", &cfg.height.to_string(), "--fps", &cfg.fps.to_string(), "--no-progress", "-o"]).arg(out);
    run_logged(c, "rpx-sim record-human")
}

/// `rpx-build build` of `dir/dataset.toml` into `dir/<index>`.
fn build(bin: &Path, dir: &Path, index: &str, jobs: usize) -> Result<(String, f64), String> {
    let mut c = Command::new(bin);
    c.current_dir(dir).args(["--index", index, "build", "--dataset", "dataset.toml", "--pipeline", "synthetic.toml", "--no-progress", "-j", &jobs.to_string()]);
    run_logged(c, "rpx-build build")
}

/// The dataset and pipeline files of a work directory.
fn write_dataset(dir: &Path, pipeline: Option<&Path>) -> Result<(), RunError> {
    let io = |what: String| move |e| RunError::Io { what, source: e };
    let text = match pipeline {
        Some(p) => std::fs::read_to_string(p).map_err(io(format!("reading the pipeline {}", p.display())))?,
        None => SYNTHETIC_PIPELINE.to_string(),
    };
    std::fs::write(dir.join("synthetic.toml"), text).map_err(io("writing the pipeline".into()))?;
    std::fs::write(dir.join("dataset.toml"), "name = \"synthetic\"\nlicence = \"CC0-1.0\"\nprovenance = \"rpx-sim record-human (rpx-eval)\"\nrecordings = [\"recordings/*.mcap\"]\n").map_err(io("writing the dataset".into()))
}

/// Record, build, measure and execute. `work` keeps the recording and index there (else a
/// temporary directory that is removed afterwards). Progress goes to stderr.
pub fn run(cfg: &RunConfig, work: Option<&Path>) -> Result<Results, RunError> {
    let started = Instant::now();
    let sim = sibling_binary("rpx-sim")?;
    let build_bin = sibling_binary("rpx-build")?;
    let exec = sibling_binary("rpx-exec")?;
    let tmp;
    let dir = match work {
        Some(w) => w.to_path_buf(),
        None => {
            tmp = tempfile::tempdir().map_err(|e| RunError::Io { what: "creating a temporary directory".into(), source: e })?;
            tmp.path().to_path_buf()
        }
    };
    let io = |what: String| move |e| RunError::Io { what, source: e };
    std::fs::create_dir_all(dir.join("recordings")).map_err(io(format!("creating {}", dir.display())))?;
    let mut results = Results::empty(cfg.clone(), Machine::detect());

    // 1. The synthetic long recording.
    let rec = dir.join("recordings/long.mcap");
    let stamp_path = dir.join("recordings/long.json");
    let stamp = recording_stamp(cfg);
    let t = Instant::now();
    let reused = cfg.reuse_recording && reusable(&rec, &stamp_path, &stamp)?;
    results.recording.reused = reused;
    let recorded = if reused {
        eprintln!("rpx-eval: reusing {} ({stamp})", rec.display());
        Ok(None)
    } else {
        eprintln!("rpx-eval: recording {} tasks × {} demos at {}×{}, {} fps (seed {})", cfg.tasks.len(), cfg.demos_per_task, cfg.width, cfg.height, cfg.fps, cfg.seed);
        // The stamp goes first: a recording stopped half-way must not pass for a whole one.
        let _ = std::fs::remove_file(&stamp_path);
        record(&sim, &cfg.tasks, cfg.demos_per_task, cfg.seed, cfg, &rec).map(|(_, mb)| Some(mb))
    };
    results.timings.record_s = t.elapsed().as_secs_f64();
    match recorded {
        Ok(mb) => {
            results.memory.record_mb = mb;
            if mb.is_some() {
                crate::replace_file(&stamp_path, stamp.to_string().as_bytes()).map_err(io(format!("writing {}", stamp_path.display())))?;
            }
        }
        Err(e) => {
            results.stage_errors.push(e);
            results.execution.not_run = Some("no recording".into());
            results.timings.total_s = started.elapsed().as_secs_f64();
            return Ok(results);
        }
    }

    // 2. Compile it.
    write_dataset(&dir, cfg.pipeline.as_deref())?;
    let t = Instant::now();
    eprintln!("rpx-eval: building the index ({})", dir.join("index").display());
    let built = build(&build_bin, &dir, "index", cfg.jobs);
    results.timings.build_s = t.elapsed().as_secs_f64();
    let build_text = match built {
        Ok((text, mb)) => {
            results.memory.build_mb = Some(mb);
            text
        }
        Err(e) => {
            // A failed stage still leaves a (partial) index when others completed; measure that.
            results.stage_errors.push(e.clone());
            e
        }
    };

    // 3. Stage metrics.
    let t = Instant::now();
    let truth = match Truth::read(&rec) {
        Ok(t) => Some(t),
        Err(e) => {
            results.stage_errors.push(format!("reading the ground truth of {}: {e}", rec.display()));
            None
        }
    };
    let mut index_ok = false;
    if let Some(truth) = &truth {
        results.recording = RecordingInfo {
            frames: truth.frames.len(),
            task_segments: truth.tasks.len(),
            seconds: match (truth.frames.first(), truth.frames.last()) {
                (Some(a), Some(b)) => (b.timestamp_ns - a.timestamp_ns) as f64 * 1e-9,
                _ => 0.0,
            },
            reused,
        };
        match rpx_core::index::Index::open(&dir.join("index"), Some("synthetic")) {
            Ok(index) => {
                let clip_frames: u64 = index.clips().iter().map(|c| c.frames()).sum();
                results.build_stages = stage_table(&build_text, truth.frames.len() as u64, clip_frames, index.clips().len() as u64);
                let embedder = rpx_models::Registry::from_env().map_err(|e| e.to_string()).and_then(|r| rpx_models::text_embedding::TextEmbedder::from_registry(&r).map_err(|e| e.to_string()));
                if let Err(e) = &embedder {
                    results.stage_errors.push(format!("loading the text embedder for retrieval: {e}"));
                }
                match evaluate_index(&index, truth, embedder.as_ref().ok()) {
                    Ok(m) => {
                        index_ok = !m.segmentation.clip_labels.is_empty();
                        results.keypoint_consistency = keypoint_consistency(&index, truth, &m.segmentation.clip_labels);
                        if let Ok(e) = &embedder {
                            results.hard_language = hard_language(&index, e, &m.segmentation.clip_labels, &cfg.tasks, &rpx_executor::retrieve::RetrievalParams::default());
                        }
                        results.metrics = Some(m);
                    }
                    Err(e) => results.stage_errors.push(format!("evaluating the index: {e}")),
                }
            }
            Err(e) => results.stage_errors.push(format!("opening the index: {e}")),
        }
    }
    results.timings.metrics_s = t.elapsed().as_secs_f64();

    // 4. The ground-truth oracle index.
    let t = Instant::now();
    let oracle_dir = dir.join("index-oracle");
    if let (true, Some(truth)) = (index_ok, &truth) {
        let _ = std::fs::remove_dir_all(&oracle_dir);
        match write_oracle_index(&dir.join("index"), &oracle_dir, "synthetic", truth) {
            Ok(s) => results.oracle = Some(s),
            Err(e) => results.stage_errors.push(format!("writing the oracle index: {e}")),
        }
    }
    results.timings.oracle_s = t.elapsed().as_secs_f64();

    // 4b. The executor's live alignment against the truth, on the executed tasks' scenes.
    let t = Instant::now();
    let tasks = cfg.executed_tasks();
    if let (true, Some(truth), false) = (index_ok, &truth, cfg.alignment_seeds == 0 || tasks.is_empty()) {
        let opened: Vec<(&str, Result<rpx_core::index::Index, String>)> = [("index", dir.join("index")), ("oracle", oracle_dir.clone())]
            .into_iter()
            .filter(|(n, _)| *n == "index" || results.oracle.is_some())
            .map(|(n, p)| (n, rpx_core::index::Index::open(&p, Some("synthetic")).map_err(|e| e.to_string())))
            .collect();
        let indexes: Vec<(&str, &rpx_core::index::Index)> = opened.iter().filter_map(|(n, i)| i.as_ref().ok().map(|i| (*n, i))).collect();
        let commands: Vec<(String, String)> = tasks.iter().map(|t| (t.clone(), TaskKind::parse(t).map(|k| k.command().to_string()).unwrap_or_else(|_| t.clone()))).collect();
        let seeds: Vec<u64> = (0..cfg.alignment_seeds as u64).collect();
        let labels = results.metrics.as_ref().map_or(&[][..], |m| &m.segmentation.clip_labels[..]);
        match crate::alignment::measure(&indexes, truth, labels, &commands, &seeds, (cfg.exec_width, cfg.exec_height)) {
            Ok(a) => results.alignment = Some(a),
            Err(e) => results.stage_errors.push(format!("live alignment: {e}")),
        }
    }
    results.timings.alignment_s = t.elapsed().as_secs_f64();

    // 5. Executor episodes in the simulated world.
    let t = Instant::now();
    let tasks = cfg.executed_tasks();
    if cfg.episodes == 0 || tasks.is_empty() {
        results.execution.not_run = Some("no episodes requested (--episodes 0 or no executed task among the recorded ones)".into());
    } else if !index_ok {
        results.execution.not_run = Some("no index with clips to execute from".into());
    } else {
        execute(cfg, &exec, &dir, &oracle_dir, truth.as_ref().filter(|_| results.oracle.is_some()), &tasks, &mut results.execution);
    }
    results.timings.exec_s = t.elapsed().as_secs_f64();

    // 6. Learning in succession.
    let t = Instant::now();
    if index_ok && !cfg.succession_tasks.is_empty() && cfg.succession_demos > 0 {
        results.execution.succession = Some(succession(cfg, &sim, &build_bin, &exec, &dir, &rec, &results.execution));
    }
    results.timings.succession_s = t.elapsed().as_secs_f64();

    let all: Vec<&ConfigRun> = results.execution.configs.iter().chain(results.execution.hard_spatial.iter().map(|h| &h.stacked)).chain(results.execution.succession.iter().flat_map(|s| s.before.iter().chain(&s.after).chain(&s.new_tasks))).collect();
    results.execution.latency = step_latency(all.iter().copied());
    results.memory.exec_mb = all.iter().flat_map(|c| c.tasks.iter()).flat_map(|t| &t.episodes).filter_map(|e| e.max_rss_mb).reduce(f64::max);
    results.timings.total_s = started.elapsed().as_secs_f64();
    Ok(results)
}

/// Table 1's configurations and the Z ablation.
fn execute(cfg: &RunConfig, exec: &Path, dir: &Path, oracle_dir: &Path, oracle_truth: Option<&Truth>, tasks: &[String], out: &mut Execution) {
    let oracle_ok = oracle_truth.is_some();
    let size = (cfg.exec_width, cfg.exec_height);
    let seeds: Vec<u64> = (0..cfg.episodes as u64).collect();
    let spec = |name: &str, description: &str, imitate: &str, index: &Path, z: usize| ExecSpec { name: name.into(), description: description.into(), imitate: imitate.into(), z, index: index.to_path_buf(), dataset: "synthetic".into(), stacked: false, env: vec![] };
    let main = dir.join("index");
    let mut names = cfg.configs.clone();
    if cfg.llm_url.is_some() && !names.iter().any(|n| n == "kat") {
        let at = names.iter().position(|n| n == "geometric").map_or(0, |p| p + 1);
        names.insert(at, "kat".into());
    }
    for name in &names {
        let s = match name.as_str() {
            "geometric" => spec("geometric", "R+X, geometric imitator (embedded default)", "geometric", &main, 10),
            "replay" => spec("replay", "baseline: best-retrieved demo replayed in the live camera frame, no keypoint alignment", "replay", &main, 10),
            "oracle" if oracle_ok => spec("oracle", "R+X geometric on the ground-truth oracle index (true hand joints in the true first camera frame)", "geometric", oracle_dir, 10),
            "oracle" | "aligned" if !oracle_ok => {
                out.skipped.push((name.clone(), "the oracle index could not be written (see the stage errors)".into()));
                continue;
            }
            "aligned" => {
                let s = spec("aligned", "upper bound of the executor's lower half: the task's true hand trajectories carried into the live camera by the true object poses, replayed (gripper mapping, IK, safety and control only)", "replay", oracle_dir, 10);
                let Some(truth) = oracle_truth else { continue };
                let run = run_aligned(exec, &s, oracle_dir, &dir.join("index-aligned"), truth, tasks, &seeds, size);
                if let Some(m) = run.mean {
                    out.mean_success.insert(run.spec.name.clone(), m);
                }
                out.distractors.push(DistractorSplit::of(&run));
                out.configs.push(run);
                continue;
            }
            "kat" => match &cfg.llm_url {
                Some(url) => {
                    let model = cfg.llm_model.clone().unwrap_or_else(|| "(server default)".into());
                    let mut s = spec("kat", &format!("R+X, KAT through the LLM {model} at {url}"), "kat", &main, 10);
                    s.env.push(("RPX_LLM_URL".into(), url.clone()));
                    if let Some(m) = &cfg.llm_model {
                        s.env.push(("RPX_LLM_MODEL".into(), m.clone()));
                    }
                    s
                }
                None => {
                    out.skipped.push((name.clone(), "no --llm-url given".into()));
                    continue;
                }
            },
            other => {
                out.skipped.push((other.to_string(), "unknown configuration (known: geometric, kat, replay, oracle, aligned)".into()));
                continue;
            }
        };
        let run = run_config(exec, &s, tasks, &seeds, size);
        if let Some(m) = run.mean {
            out.mean_success.insert(run.spec.name.clone(), m);
        }
        out.distractors.push(DistractorSplit::of(&run));
        out.configs.push(run);
    }
    // Success against Z, geometric imitator, seeds 0..ablation_trials.
    let n = cfg.ablation_trials as u64;
    if n > 0 {
        for &z in &cfg.z_values {
            let name = format!("geometric-z{z}");
            let s = spec(&name, &format!("R+X geometric, Z = {z}"), "geometric", &main, z);
            let reuse = out.config("geometric").filter(|g| z == g.spec.z && n <= cfg.episodes as u64);
            let run = match reuse {
                Some(g) => first_seeds(g, n, s),
                None => run_config(exec, &s, tasks, &(0..n).collect::<Vec<_>>(), size),
            };
            out.z_ablation.push(ZPoint::of(z, &run));
        }
    }
    // Hard spatial generalisation: the grasp tasks' objects stood on a box, geometric, the same
    // seeds as on the table (those reuse the geometric configuration's episodes).
    let grasps: Vec<String> = tasks.iter().filter(|t| TaskKind::parse(t).is_ok_and(TaskKind::is_grasp)).cloned().collect();
    if let (true, Some(g)) = (n > 0 && !grasps.is_empty(), out.config("geometric")) {
        let table = spec("geometric-on-table", "R+X geometric, object on the table", "geometric", &main, g.spec.z);
        let on_table = if n <= cfg.episodes as u64 { only_tasks(&first_seeds(g, n, table.clone()), &grasps, table) } else { run_config(exec, &table, &grasps, &(0..n).collect::<Vec<_>>(), size) };
        let stacked = ExecSpec { stacked: true, ..spec("geometric-stacked", &format!("R+X geometric, object on a {:.0} cm box", rpx_sim::tasks::STACK_SUPPORT_HEIGHT * 100.0), "geometric", &main, g.spec.z) };
        let stacked = run_config(exec, &stacked, &grasps, &(0..n).collect::<Vec<_>>(), size);
        out.hard_spatial = Some(HardSpatial { support_height_m: rpx_sim::tasks::STACK_SUPPORT_HEIGHT, on_table, stacked });
    }
}

/// The `aligned` configuration: per episode, an aligned oracle index for the live scene
/// ([`write_aligned_index`]) replayed by rpx-exec. An episode whose index cannot be written is an
/// error episode saying why.
#[allow(clippy::too_many_arguments)]
fn run_aligned(exec: &Path, spec: &ExecSpec, oracle_dir: &Path, dir: &Path, truth: &Truth, tasks: &[String], seeds: &[u64], size: (u32, u32)) -> ConfigRun {
    run_config_with(spec, tasks, seeds, &|task, command, seed| {
        eprintln!("rpx-eval: [{}] rpx-exec {command:?} --scene {task} --seed {seed} --imitate replay (aligned oracle index)", spec.name);
        let at = dir.join(format!("{task}-{seed}"));
        let _ = std::fs::remove_dir_all(&at);
        let written = live_scene(task, seed).and_then(|live| write_aligned_index(oracle_dir, &at, &spec.dataset, truth, &live).map_err(|e| e.to_string()));
        let failed = |detail: String| Episode { scene_seed: seed, outcome: "error".into(), detail, seconds: 0.0, distractors: TaskKind::parse(task).map_or(0, |k| distractors(k, seed)), steps: vec![], max_rss_mb: None };
        match written {
            Ok(w) if w.clips > 0 => run_episode(exec, &ExecSpec { index: at, ..spec.clone() }, task, seed, size),
            Ok(_) => failed(format!("no clip of {task} in the oracle index")),
            Err(e) => failed(format!("aligned index: {e}")),
        }
    })
}

/// The live scene of `task` at `seed` as rpx-exec's sim backend builds it: head camera and task
/// object in the world frame.
pub fn live_scene(task: &str, seed: u64) -> Result<LiveScene, String> {
    let kind = TaskKind::parse(task).map_err(|e| e.to_string())?;
    let inst = TaskInstance::new(kind, seed);
    let world = inst.build_world().map_err(|e| e.to_string())?;
    let cam = world.camera_id(rpx_sim::scene::HEAD_CAMERA).map_err(|e| e.to_string())?;
    let object = world.body_pose(world.body_id(inst.object_body()).map_err(|e| e.to_string())?);
    Ok(LiveScene { task: task.to_string(), camera: world.camera_pose(cam), object })
}

/// Learning in succession: record a second batch, rebuild the index incrementally (from a copy
/// of the first build's index and metadata) and cold, and run the old tasks again.
fn succession(cfg: &RunConfig, sim: &Path, build_bin: &Path, exec: &Path, dir: &Path, rec: &Path, exec_out: &Execution) -> Succession {
    let mut s = Succession { batch_tasks: cfg.succession_tasks.clone(), batch_demos_per_task: cfg.succession_demos, batch_seed: cfg.seed + 1000, ..Default::default() };
    let sdir = dir.join("succession");
    let _ = std::fs::remove_dir_all(&sdir);
    if let Err(e) = std::fs::create_dir_all(sdir.join("recordings")).and_then(|_| std::fs::hard_link(rec, sdir.join("recordings/long.mcap")).or_else(|_| std::fs::copy(rec, sdir.join("recordings/long.mcap")).map(|_| ()))) {
        s.errors.push(format!("preparing {}: {e}", sdir.display()));
        return s;
    }
    if let Err(e) = write_dataset(&sdir, cfg.pipeline.as_deref()) {
        s.errors.push(e.to_string());
        return s;
    }
    let batch = sdir.join("recordings/batch2.mcap");
    let t = Instant::now();
    eprintln!("rpx-eval: succession: recording {} × {} more demos (seed {})", cfg.succession_tasks.join(","), cfg.succession_demos, s.batch_seed);
    if let Err(e) = record(sim, &cfg.succession_tasks, cfg.succession_demos, s.batch_seed, cfg, &batch) {
        s.errors.push(e);
        return s;
    }
    s.record_s = t.elapsed().as_secs_f64();
    s.batch_frames = Truth::read(&batch).map(|t| t.frames.len()).unwrap_or(0);
    s.clips_before = rpx_core::index::Index::open(&dir.join("index"), Some("synthetic")).map(|i| i.clips().len()).unwrap_or(0);
    if let Err(e) = copy_index(&dir.join("index"), &sdir.join("index"), true) {
        s.errors.push(format!("copying the index: {e}"));
        return s;
    }
    eprintln!("rpx-eval: succession: incremental rebuild");
    let t = Instant::now();
    let inc = build(build_bin, &sdir, "index", cfg.jobs);
    s.incremental_build_s = t.elapsed().as_secs_f64();
    let inc_root = match &inc {
        Ok((text, _)) => {
            let (e, c, r) = build_summary(text);
            (s.incremental_executed, s.incremental_cached) = (e, c);
            r
        }
        Err(e) => {
            s.errors.push(format!("incremental: {e}"));
            None
        }
    };
    eprintln!("rpx-eval: succession: cold build");
    let t = Instant::now();
    let cold = build(build_bin, &sdir, "cold-index", cfg.jobs);
    s.cold_build_s = t.elapsed().as_secs_f64();
    match &cold {
        Ok((text, _)) => {
            let (e, _, r) = build_summary(text);
            s.cold_executed = e;
            s.same_root = match (&inc_root, &r) {
                (Some(a), Some(b)) => Some(a == b),
                _ => None,
            };
        }
        Err(e) => s.errors.push(format!("cold: {e}")),
    }
    s.clips_after = rpx_core::index::Index::open(&sdir.join("index"), Some("synthetic")).map(|i| i.clips().len()).unwrap_or(0);
    if inc.is_err() || cfg.ablation_trials == 0 {
        return s;
    }
    let n = cfg.ablation_trials as u64;
    let seeds: Vec<u64> = (0..n).collect();
    let size = (cfg.exec_width, cfg.exec_height);
    let old = cfg.executed_tasks();
    let spec = |name: &str, index: PathBuf| ExecSpec { name: name.into(), description: format!("R+X geometric, {name}"), imitate: "geometric".into(), z: 10, index, dataset: "synthetic".into(), stacked: false, env: vec![] };
    // Before: Table 1's geometric episodes of the same seeds (the first index), else run them.
    s.before = Some(match exec_out.config("geometric").filter(|_| n <= cfg.episodes as u64) {
        Some(g) => first_seeds(g, n, spec("before (first batch only)", dir.join("index"))),
        None => run_config(exec, &spec("before (first batch only)", dir.join("index")), &old, &seeds, size),
    });
    s.after = Some(run_config(exec, &spec("after (both batches)", sdir.join("index")), &old, &seeds, size));
    let new: Vec<String> = cfg.succession_tasks.iter().filter(|t| !cfg.tasks.contains(t)).cloned().collect();
    if !new.is_empty() {
        s.new_tasks = Some(run_config(exec, &spec("new tasks (second batch)", sdir.join("index")), &new, &seeds, size));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_is_reused_only_under_its_own_stamp() {
        let dir = tempfile::tempdir().unwrap();
        let (rec, stamp) = (dir.path().join("long.mcap"), dir.path().join("long.json"));
        let cfg = RunConfig::quick(1);
        let wanted = recording_stamp(&cfg);
        assert!(!reusable(&rec, &stamp, &wanted).unwrap(), "no recording: record it");
        std::fs::write(&rec, b"mcap").unwrap();
        let err = reusable(&rec, &stamp, &wanted).unwrap_err().to_string();
        assert!(err.contains("no stamp") && err.contains("long.mcap"), "{err}");
        std::fs::write(&stamp, wanted.to_string()).unwrap();
        assert!(reusable(&rec, &stamp, &wanted).unwrap());
        let other = recording_stamp(&RunConfig { seed: 2, ..cfg });
        let err = reusable(&rec, &stamp, &other).unwrap_err().to_string();
        assert!(err.contains("\"seed\":1") && err.contains("\"seed\":2"), "{err}");
    }
}
