//! The paper's experiments in simulation, run through the real binaries: Table 1 (every task ×
//! N scene seeds, per executor configuration), success against the number of retrieved clips Z,
//! with against without distractors, and the per-step latency and memory of `rpx-exec`.
//!
//! A configuration is an index plus `rpx-exec` flags:
//! - `geometric`: R+X with the embedded geometric imitator (default);
//! - `kat`: R+X with KAT through an LLM (only when an LLM URL is given; `RPX_LLM_URL`,
//!   `RPX_LLM_MODEL` and `RPX_LLM_API_KEY` are passed to `rpx-exec --imitate kat`);
//! - `replay`: the best-retrieved demo replayed without keypoint alignment;
//! - `oracle`: the geometric imitator on the ground-truth oracle index ([`crate::oracle`]);
//! - `aligned`: the upper bound of the executor's lower half — per episode, the task's true hand
//!   trajectories carried into the live camera by the true object poses
//!   ([`crate::oracle::write_aligned_index`]) and replayed: only gripper mapping, IK, safety and
//!   control are measured.
//!
//! Scene seeds are 0..N for every task; `rpx_sim::tasks::TaskInstance` puts distractors in about
//! half of them, which splits the same episodes into the with/without-distractor ablation.
//!
//! ```
//! use rpx_eval::experiments::parse_steps;
//! let steps = parse_steps("[ retrieve]    0.0123 s  3 clips\n[keypoints]    1.5000 s  K = 16\nother line");
//! assert_eq!(steps.len(), 2);
//! assert_eq!(steps[1].name, "keypoints");
//! ```
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use rpx_sim::tasks::{TaskInstance, TaskKind};
use serde::{Deserialize, Serialize};

use crate::measure::run_measured;
use crate::metrics::{mean_std, Stats};
use crate::run::{Episode, TaskExecution};

/// One executor configuration of Table 1 or an ablation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExecSpec {
    /// Short name: geometric, kat, replay, oracle, geometric-z5, …
    pub name: String,
    /// What it is, for the report.
    pub description: String,
    /// `rpx-exec --imitate` value.
    pub imitate: String,
    /// `rpx-exec -z`.
    pub z: usize,
    pub index: PathBuf,
    pub dataset: String,
    /// `rpx-exec --stacked`: the task object on top of another object (hard spatial generalisation).
    #[serde(default)]
    pub stacked: bool,
    /// Extra environment for rpx-exec (the LLM endpoint of KAT).
    #[serde(skip)]
    pub env: Vec<(String, String)>,
}

/// One timed executor step, as rpx-exec prints it (`[     name] seconds s  summary`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepTime {
    pub name: String,
    pub seconds: f64,
}

/// The steps rpx-exec printed, in order.
pub fn parse_steps(stderr: &str) -> Vec<StepTime> {
    stderr
        .lines()
        .filter_map(|l| {
            let rest = l.strip_prefix('[')?;
            let (name, after) = rest.split_once(']')?;
            let secs: f64 = after.split_whitespace().next()?.parse().ok()?;
            Some(StepTime { name: name.trim().to_string(), seconds: secs })
        })
        .collect()
}

/// Classify rpx-exec's output: (outcome, detail).
pub fn classify(stderr: &str) -> (&'static str, String) {
    let last = |prefix: &str| stderr.lines().rev().find(|l| l.starts_with(prefix)).map(str::to_string);
    if stderr.lines().any(|l| l.trim() == "outcome: success") {
        ("success", last("[  execute]").unwrap_or_default())
    } else if stderr.lines().any(|l| l.trim() == "outcome: failure") {
        ("failure", last("rpx-exec: error:").or_else(|| last("[  execute]")).unwrap_or_default())
    } else {
        ("error", last("rpx-exec: error:").unwrap_or_else(|| stderr.lines().last().unwrap_or("").to_string()))
    }
}

/// Number of distractor objects in `task`'s scene for `seed`.
pub fn distractors(task: TaskKind, seed: u64) -> usize {
    TaskInstance::new(task, seed).distractors.len()
}

/// Run one `rpx-exec --backend sim` episode.
pub fn run_episode(exec: &Path, spec: &ExecSpec, task: &str, seed: u64, size: (u32, u32)) -> Episode {
    let kind = TaskKind::parse(task).ok();
    let command = kind.map(|k| k.command().to_string()).unwrap_or_else(|| task.to_string());
    let mut c = Command::new(exec);
    c.arg(&command).arg("--index").arg(&spec.index).args(["--dataset", &spec.dataset, "--backend", "sim", "--scene", task, "--seed", &seed.to_string()]);
    c.args(["--width", &size.0.to_string(), "--height", &size.1.to_string(), "--imitate", &spec.imitate, "-z", &spec.z.to_string()]);
    if spec.stacked {
        c.arg("--stacked");
    }
    for (k, v) in &spec.env {
        c.env(k, v);
    }
    let n_distractors = kind.map_or(0, |k| distractors(k, seed));
    match run_measured(c) {
        Ok(m) => {
            let (outcome, detail) = classify(&m.stderr);
            Episode { scene_seed: seed, outcome: outcome.into(), detail: detail.trim().to_string(), seconds: m.seconds, distractors: n_distractors, steps: parse_steps(&m.stderr), max_rss_mb: Some(m.max_rss_mb) }
        }
        Err(e) => Episode { scene_seed: seed, outcome: "error".into(), detail: format!("could not start {}: {e}", exec.display()), seconds: 0.0, distractors: n_distractors, steps: vec![], max_rss_mb: None },
    }
}

/// One configuration over tasks × seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ConfigRun {
    pub spec: ExecSpec,
    pub tasks: Vec<TaskExecution>,
    /// Mean over tasks of the per-task success rate.
    pub mean: Option<f64>,
    /// Standard deviation over tasks of the per-task success rate.
    pub std: Option<f64>,
    pub episodes: usize,
    pub successes: usize,
}

impl ConfigRun {
    pub fn from_tasks(spec: ExecSpec, tasks: Vec<TaskExecution>) -> ConfigRun {
        let rates: Vec<f64> = tasks.iter().filter(|t| !t.episodes.is_empty()).map(|t| t.success_rate).collect();
        let ms = mean_std(&rates);
        let episodes = tasks.iter().map(|t| t.episodes.len()).sum();
        let successes = tasks.iter().map(TaskExecution::successes).sum();
        ConfigRun { spec, tasks, mean: ms.map(|m| m.0), std: ms.map(|m| m.1), episodes, successes }
    }
    /// The task's row.
    pub fn task(&self, name: &str) -> Option<&TaskExecution> {
        self.tasks.iter().find(|t| t.task == name)
    }
}

/// Run `spec` on every task in `tasks` for scene seeds `seeds`; progress to stderr.
pub fn run_config(exec: &Path, spec: &ExecSpec, tasks: &[String], seeds: &[u64], size: (u32, u32)) -> ConfigRun {
    run_config_with(spec, tasks, seeds, &|task, command, s| {
        eprintln!("rpx-eval: [{}] rpx-exec {command:?} --scene {task} --seed {s}{} --imitate {} -z {}", spec.name, if spec.stacked { " --stacked" } else { "" }, spec.imitate, spec.z);
        run_episode(exec, spec, task, s, size)
    })
}

/// Every task × seed of `spec` through `episode(task, command, seed)`, collected into rows.
pub fn run_config_with(spec: &ExecSpec, tasks: &[String], seeds: &[u64], episode: &dyn Fn(&str, &str, u64) -> Episode) -> ConfigRun {
    let rows = tasks
        .iter()
        .map(|task| {
            let command = TaskKind::parse(task).map(|k| k.command().to_string()).unwrap_or_else(|_| task.clone());
            let episodes: Vec<Episode> = seeds.iter().map(|&s| episode(task, &command, s)).collect();
            TaskExecution::new(task.clone(), command, episodes)
        })
        .collect();
    ConfigRun::from_tasks(spec.clone(), rows)
}

/// A configuration restricted to the episodes whose seed is below `n` (reusing episodes that
/// another experiment already ran with the same flags).
pub fn first_seeds(run: &ConfigRun, n: u64, spec: ExecSpec) -> ConfigRun {
    let tasks = run
        .tasks
        .iter()
        .map(|t| {
            TaskExecution::new(t.task.clone(), t.command.clone(), t.episodes.iter().filter(|e| e.scene_seed < n).cloned().collect())
        })
        .collect();
    ConfigRun::from_tasks(spec, tasks)
}

/// The configuration's rows of `tasks` only (in `tasks`' order; a task it did not run is left out).
pub fn only_tasks(run: &ConfigRun, tasks: &[String], spec: ExecSpec) -> ConfigRun {
    ConfigRun::from_tasks(spec, tasks.iter().filter_map(|t| run.task(t).cloned()).collect())
}

/// The hard spatial generalisation ablation: the grasp tasks' scenes with the object stood on
/// another object (rpx-sim's stacked scenes; the demonstrations had it on the table), beside the
/// same scene seeds with the object on the table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HardSpatial {
    /// Height of the support the object stands on (m).
    pub support_height_m: f64,
    pub on_table: ConfigRun,
    pub stacked: ConfigRun,
}

/// One point of the Z ablation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ZPoint {
    pub z: usize,
    /// Per task: success rate.
    pub per_task: BTreeMap<String, f64>,
    /// Mean and standard deviation over tasks.
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub episodes: usize,
}

impl ZPoint {
    pub fn of(z: usize, run: &ConfigRun) -> ZPoint {
        ZPoint { z, per_task: run.tasks.iter().map(|t| (t.task.clone(), t.success_rate)).collect(), mean: run.mean, std: run.std, episodes: run.episodes }
    }
}

/// Success with and without distractors, from one configuration's episodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DistractorSplit {
    pub config: String,
    pub with_episodes: usize,
    pub with_successes: usize,
    pub without_episodes: usize,
    pub without_successes: usize,
}

impl DistractorSplit {
    pub fn of(run: &ConfigRun) -> DistractorSplit {
        let eps = run.tasks.iter().flat_map(|t| &t.episodes);
        let mut s = DistractorSplit { config: run.spec.name.clone(), with_episodes: 0, with_successes: 0, without_episodes: 0, without_successes: 0 };
        for e in eps {
            let ok = (e.outcome == "success") as usize;
            if e.distractors > 0 {
                s.with_episodes += 1;
                s.with_successes += ok;
            } else {
                s.without_episodes += 1;
                s.without_successes += ok;
            }
        }
        s
    }
    pub fn with_rate(&self) -> Option<f64> {
        (self.with_episodes > 0).then(|| self.with_successes as f64 / self.with_episodes as f64)
    }
    pub fn without_rate(&self) -> Option<f64> {
        (self.without_episodes > 0).then(|| self.without_successes as f64 / self.without_episodes as f64)
    }
}

/// Latency of one executor step over every episode that reached it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepLatency {
    pub step: String,
    pub seconds: Stats,
}

/// Per-step latency over `runs` (steps in first-seen order).
pub fn step_latency<'a>(runs: impl IntoIterator<Item = &'a ConfigRun>) -> Vec<StepLatency> {
    let mut order: Vec<String> = vec![];
    let mut by: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for r in runs {
        for s in r.tasks.iter().flat_map(|t| &t.episodes).flat_map(|e| &e.steps) {
            if !by.contains_key(&s.name) {
                order.push(s.name.clone());
            }
            by.entry(s.name.clone()).or_default().push(s.seconds);
        }
    }
    order.into_iter().filter_map(|n| Stats::of(&by[&n]).map(|seconds| StepLatency { step: n, seconds })).collect()
}

/// Learning in succession: a second batch of demonstrations added to the dataset.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Succession {
    /// Tasks and demos per task of the added batch, and its recording seed.
    pub batch_tasks: Vec<String>,
    pub batch_demos_per_task: usize,
    pub batch_seed: u64,
    pub batch_frames: usize,
    pub record_s: f64,
    /// Incremental rebuild (the first build's index and metadata, plus the new recording).
    pub incremental_build_s: f64,
    pub incremental_executed: Option<u64>,
    pub incremental_cached: Option<u64>,
    /// Cold build of both recordings into an empty index.
    pub cold_build_s: f64,
    pub cold_executed: Option<u64>,
    /// Whether both builds produced the same root (they should: content addressing).
    pub same_root: Option<bool>,
    pub clips_before: usize,
    pub clips_after: usize,
    /// Old tasks before (first index) and after (index with the batch), same seeds.
    pub before: Option<ConfigRun>,
    pub after: Option<ConfigRun>,
    /// Tasks of the batch that were not in the first recording, on the new index.
    pub new_tasks: Option<ConfigRun>,
    pub errors: Vec<String>,
}

/// `summary executed=.. cached=.. … root=..` of rpx-build's output.
pub fn build_summary(text: &str) -> (Option<u64>, Option<u64>, Option<String>) {
    let Some(line) = text.lines().rev().find(|l| l.starts_with("summary ")) else { return (None, None, None) };
    let field = |k: &str| line.split_whitespace().find_map(|w| w.strip_prefix(k).map(str::to_string));
    (field("executed=").and_then(|v| v.parse().ok()), field("cached=").and_then(|v| v.parse().ok()), field("root="))
}

/// One row of rpx-build's per-stage table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTiming {
    pub stage: String,
    pub instances: u64,
    pub executed: u64,
    pub cached: u64,
    pub failed: u64,
    /// The stage's seconds as rpx-build reports them.
    pub seconds: f64,
    /// What it processed (frames or clips) and how many per second.
    pub items: u64,
    pub unit: String,
    pub per_s: Option<f64>,
}

/// Parse rpx-build's stage table (`stage instances executed cached failed blocked seconds`).
/// `frames` = recording frames, `clip_frames` = frames inside clips, `clips` = clips: what each
/// stage processes (per-recording stages read every frame; stabilise and hand3d every clip frame;
/// the others one item per clip).
pub fn stage_table(text: &str, frames: u64, clip_frames: u64, clips: u64) -> Vec<StageTiming> {
    let mut rows = vec![];
    let mut in_table = false;
    for l in text.lines() {
        let w: Vec<&str> = l.split_whitespace().collect();
        if w.first() == Some(&"stage") && w.contains(&"executed") {
            in_table = true;
            continue;
        }
        if !in_table {
            continue;
        }
        if w.len() != 7 {
            if !rows.is_empty() {
                break;
            }
            continue;
        }
        let n = |i: usize| w[i].parse::<u64>().ok();
        let (Some(instances), Some(executed), Some(cached), Some(failed), Ok(seconds)) = (n(1), n(2), n(3), n(4), w[6].parse::<f64>()) else { break };
        let stage = w[0].to_string();
        let (items, unit) = match stage.as_str() {
            "ingest" | "frame_stats" | "hands" | "clips" => (frames, "frames"),
            "stabilise" | "hand3d" => (clip_frames, "clip frames"),
            _ => (clips, "clips"),
        };
        let per_s = (executed > 0 && seconds > 0.0).then(|| items as f64 / seconds);
        rows.push(StageTiming { stage, instances, executed, cached, failed, seconds, items, unit: unit.into(), per_s });
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(seed: u64, ok: bool, distractors: usize) -> Episode {
        Episode { scene_seed: seed, outcome: if ok { "success" } else { "failure" }.into(), detail: String::new(), seconds: 1.0, distractors, steps: vec![StepTime { name: "retrieve".into(), seconds: 0.1 * (seed + 1) as f64 }], max_rss_mb: None }
    }

    fn spec(name: &str) -> ExecSpec {
        ExecSpec { name: name.into(), description: String::new(), imitate: "geometric".into(), z: 10, index: "ix".into(), dataset: "d".into(), stacked: false, env: vec![] }
    }

    #[test]
    fn config_mean_split_reuse_and_latency() {
        let t = |name: &str, eps: Vec<Episode>| {
            let ok = eps.iter().filter(|e| e.outcome == "success").count();
            TaskExecution { task: name.into(), command: name.into(), success_rate: ok as f64 / eps.len() as f64, episodes: eps }
        };
        let run = ConfigRun::from_tasks(spec("geometric"), vec![t("a", vec![ep(0, true, 0), ep(1, true, 2)]), t("b", vec![ep(0, false, 1), ep(1, true, 0)])]);
        assert_eq!((run.episodes, run.successes), (4, 3));
        assert!((run.mean.unwrap() - 0.75).abs() < 1e-12 && (run.std.unwrap() - 0.25).abs() < 1e-12);
        let d = DistractorSplit::of(&run);
        assert_eq!((d.with_episodes, d.with_successes, d.without_episodes, d.without_successes), (2, 1, 2, 2));
        assert_eq!(d.with_rate(), Some(0.5));
        let first = first_seeds(&run, 1, spec("z"));
        assert_eq!(first.episodes, 2);
        assert_eq!(first.mean, Some(0.5));
        let z = ZPoint::of(10, &first);
        assert_eq!(z.per_task["a"], 1.0);
        let lat = step_latency([&run]);
        assert_eq!(lat.len(), 1);
        assert_eq!(lat[0].seconds.n, 4);
        assert!((lat[0].seconds.max - 0.2).abs() < 1e-12);
    }

    #[test]
    fn classify_and_parse_rpx_exec_output() {
        let ok = "[   models]    0.5000 s  MiniLM\n[  execute]    3.2000 s  sim: can lifted 12 cm\noutcome: success\n";
        assert_eq!(classify(ok).0, "success");
        assert!(classify(ok).1.contains("lifted"));
        assert_eq!(parse_steps(ok).iter().map(|s| s.name.as_str()).collect::<Vec<_>>(), vec!["models", "execute"]);
        let bad = "[ retrieve]    0.0100 s  x\nrpx-exec: error: keypoints: too few\n";
        assert_eq!(classify(bad), ("error", "rpx-exec: error: keypoints: too few".to_string()));
        let fail = "outcome: failure\nrpx-exec: error: the task's success check failed: can not lifted\n";
        assert_eq!(classify(fail).0, "failure");
    }

    #[test]
    fn build_output_is_parsed() {
        let text = "stage            instances  executed    cached  failed  blocked   seconds\ningest                   1         1         0       0        0     2.500\nhands                    1         0         1       0        0     0.000\nstabilise                9         9         0       0        0     4.000\ndescriptors              9         9         0       0        0     3.000\nsummary executed=19 cached=1 failed=0 blocked=0 clips=9 recordings=1 seconds=9.5 root=abc\n";
        let rows = stage_table(text, 1000, 400, 9);
        assert_eq!(rows.len(), 4);
        assert_eq!(rows[0].per_s, Some(400.0));
        assert_eq!(rows[1].per_s, None, "cached stages have no rate");
        assert_eq!((rows[2].items, rows[2].per_s), (400, Some(100.0)));
        assert_eq!((rows[3].unit.as_str(), rows[3].per_s), ("clips", Some(3.0)));
        assert_eq!(build_summary(text), (Some(19), Some(1), Some("abc".into())));
        assert_eq!(build_summary("nothing"), (None, None, None));
    }

    #[test]
    fn distractors_follow_the_sim_scenes() {
        let with = (0..40).filter(|&s| distractors(TaskKind::GraspCan, s) > 0).count();
        assert!((10..=30).contains(&with), "{with}/40");
        assert_eq!(distractors(TaskKind::GraspCan, 7), TaskInstance::new(TaskKind::GraspCan, 7).distractors.len());
    }
}
