//! `rpx-eval quick|full --seed S --out DIR`: record a synthetic recording, compile it, measure
//! every stage against the ground truth, run sim episodes, write the report and check floors.
//! `rpx-eval check --results DIR/results.json` re-checks the floors of an earlier run.
//!
//! ```text
//! rpx-eval quick --seed 1 --out eval/
//! rpx-eval check --results eval/results.json --floor clip_f1=0.95
//! ```
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use rpx_eval::floors::{apply_overrides, check, describe, exec_floor, quick_defaults, Checked, QUICK_EXEC_FLOOR};
use rpx_eval::run::{run, RunConfig};

#[derive(Parser)]
#[command(name = "rpx-eval", version, about = "Stage metrics of rpx against the ground truth of synthetic recordings")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Small run for CI: 4 tasks × 2 demos at 320×240, 15 fps; Table 1 (geometric, replay,
    /// oracle) with 2 scene seeds per task; Z ablation and learning in succession with 1.
    Quick(RunArgs),
    /// The full report (`make eval`): 8 tasks × 10 demos; Table 1 with 10 scene seeds per task;
    /// ablations with 5. The quick run's floors are reported, not enforced (they were set for
    /// its 4 tasks × 2 demos), unless --floor or --exec-floor is given.
    Full(RunArgs),
    /// Check the floors of an existing results.json (exit 1 when one fails).
    Check {
        #[arg(long)]
        results: PathBuf,
        /// Override a floor: NAME=VALUE (e.g. clip_f1=0.95); repeatable.
        #[arg(long = "floor")]
        floors: Vec<String>,
        /// Also require the geometric imitator's mean success over tasks to reach this.
        #[arg(long)]
        exec_floor: Option<f64>,
    },
}

#[derive(Args)]
struct RunArgs {
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where report.md, results.json and the plots go.
    #[arg(long, default_value = "eval")]
    out: PathBuf,
    /// Comma-separated tasks (default: the mode's).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    #[arg(long)]
    demos_per_task: Option<usize>,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    #[arg(long)]
    fps: Option<u32>,
    /// Table 1 trials: scene seeds 0..N per executed task (0: no execution).
    #[arg(long, alias = "trials")]
    episodes: Option<usize>,
    /// Live-alignment metric: scene seeds 0..N per executed task (the executor's steps up to
    /// imitation against the true alignment; 0: skipped).
    #[arg(long)]
    alignment_seeds: Option<usize>,
    /// Comma-separated tasks to execute (default: every recorded task).
    #[arg(long, value_delimiter = ',')]
    exec_tasks: Vec<String>,
    /// Comma-separated Table 1 configurations: geometric, replay, oracle (kat joins with --llm-url).
    #[arg(long, value_delimiter = ',')]
    configs: Vec<String>,
    /// Comma-separated Z values of the retrieval ablation (default 1,5,10,20).
    #[arg(long, value_delimiter = ',')]
    z_values: Vec<usize>,
    /// Scene seeds per task of the Z ablation and learning in succession (0: skip both).
    #[arg(long)]
    ablation_trials: Option<usize>,
    /// Tasks of the second batch for learning in succession ("none" skips it).
    #[arg(long, value_delimiter = ',')]
    succession_tasks: Vec<String>,
    #[arg(long)]
    succession_demos: Option<usize>,
    /// Size of the live frame rendered for rpx-exec.
    #[arg(long)]
    exec_width: Option<u32>,
    #[arg(long)]
    exec_height: Option<u32>,
    /// An OpenAI-compatible LLM server: adds the KAT configuration (rpx-exec --imitate kat with
    /// RPX_LLM_URL / RPX_LLM_MODEL set).
    #[arg(long)]
    llm_url: Option<String>,
    /// The LLM's model name (named in the report).
    #[arg(long, requires = "llm_url")]
    llm_model: Option<String>,
    /// The geometric imitator's mean Table 1 success over tasks must reach this whenever its
    /// episodes run (default 0.6; 0 switches it off).
    #[arg(long)]
    exec_floor: Option<f64>,
    /// Keep the recording and index in this directory (default: a temporary one, removed).
    #[arg(long)]
    work: Option<PathBuf>,
    /// Build with this pipeline file instead of the embedded eval/pipelines/synthetic.toml
    /// (the report names it).
    #[arg(long)]
    pipeline: Option<PathBuf>,
    /// With --work: keep its recording if it was recorded with the same tasks, demos, seed,
    /// size and fps (its stamp, recordings/long.json, says), and build incrementally: measures a
    /// compiler or pipeline change in minutes. Record again after changing rpx-sim.
    #[arg(long, requires = "work")]
    reuse_recording: bool,
    /// Override a floor: NAME=VALUE (e.g. clip_f1=0.95); repeatable.
    #[arg(long = "floor")]
    floors: Vec<String>,
    /// Report the floors but exit 0 even when one fails.
    #[arg(long)]
    no_floors: bool,
}

fn print_floors(checked: &[Checked]) -> bool {
    for c in checked {
        eprintln!("rpx-eval: {}", describe(c));
    }
    checked.iter().all(|c| c.passed)
}

fn run_mode(mut cfg: RunConfig, a: RunArgs) -> Result<bool> {
    if !a.tasks.is_empty() {
        cfg.tasks = a.tasks.clone();
    }
    cfg.demos_per_task = a.demos_per_task.unwrap_or(cfg.demos_per_task);
    cfg.width = a.width.unwrap_or(cfg.width);
    cfg.height = a.height.unwrap_or(cfg.height);
    cfg.fps = a.fps.unwrap_or(cfg.fps);
    cfg.episodes = a.episodes.unwrap_or(cfg.episodes);
    cfg.alignment_seeds = a.alignment_seeds.unwrap_or(cfg.alignment_seeds);
    if !a.exec_tasks.is_empty() {
        cfg.exec_tasks = a.exec_tasks.clone();
    } else if !a.tasks.is_empty() {
        cfg.exec_tasks = cfg.tasks.clone();
    }
    if !a.configs.is_empty() {
        cfg.configs = a.configs.clone();
    }
    if !a.z_values.is_empty() {
        cfg.z_values = a.z_values.clone();
    }
    cfg.ablation_trials = a.ablation_trials.unwrap_or(cfg.ablation_trials);
    if a.succession_tasks.iter().any(|t| t == "none") {
        cfg.succession_tasks.clear();
    } else if !a.succession_tasks.is_empty() {
        cfg.succession_tasks = a.succession_tasks.clone();
    }
    cfg.succession_demos = a.succession_demos.unwrap_or(cfg.succession_demos);
    cfg.exec_width = a.exec_width.unwrap_or(cfg.exec_width);
    cfg.exec_height = a.exec_height.unwrap_or(cfg.exec_height);
    cfg.llm_url = a.llm_url.clone();
    cfg.llm_model = a.llm_model.clone();
    if let Some(p) = &a.pipeline {
        anyhow::ensure!(p.is_file(), "--pipeline {}: no such file (give a pipeline TOML such as eval/pipelines/synthetic.toml)", p.display());
        cfg.pipeline = Some(std::fs::canonicalize(p).with_context(|| format!("--pipeline {}", p.display()))?);
    }
    cfg.reuse_recording = a.reuse_recording;
    for t in cfg.tasks.iter().chain(&cfg.exec_tasks).chain(&cfg.succession_tasks) {
        rpx_sim::tasks::TaskKind::parse(t).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let mut floors = quick_defaults();
    let exec_bound = a.exec_floor.unwrap_or(QUICK_EXEC_FLOOR);
    if cfg.episodes > 0 && exec_bound > 0.0 && cfg.configs.iter().any(|c| c == "geometric") {
        floors.push(exec_floor(exec_bound));
    }
    apply_overrides(&mut floors, &a.floors)?;
    if let Some(w) = &a.work {
        std::fs::create_dir_all(w).with_context(|| format!("creating --work {}", w.display()))?;
    }
    let mut results = run(&cfg, a.work.as_deref())?;
    let value = serde_json::to_value(&results).context("serialising the results")?;
    results.floors = check(&value, &floors);
    // The command as typed, with the program's directory dropped (the report is shared).
    let command = std::env::args()
        .enumerate()
        .map(|(i, a)| if i == 0 { a.rsplit('/').next().unwrap_or(&a).to_string() } else if a.contains(' ') { format!("{a:?}") } else { a })
        .collect::<Vec<_>>()
        .join(" ");
    let written = rpx_eval::report::write_all(&results, &a.out, &command)?;
    for e in &results.stage_errors {
        eprintln!("rpx-eval: stage error: {e}");
    }
    for p in &written {
        eprintln!("rpx-eval: wrote {}", p.display());
    }
    let ok = print_floors(&results.floors);
    Ok(ok || a.no_floors)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.cmd {
        Cmd::Quick(a) => run_mode(RunConfig::quick(a.seed), a),
        Cmd::Full(mut a) => {
            a.no_floors |= a.floors.is_empty() && a.exec_floor.is_none();
            run_mode(RunConfig::full(a.seed), a)
        }
        Cmd::Check { results, floors: overrides, exec_floor: ef } => (|| {
            let text = std::fs::read_to_string(&results).with_context(|| format!("reading {}", results.display()))?;
            let value: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{} is not JSON", results.display()))?;
            let mut floors = quick_defaults();
            if let Some(x) = ef {
                floors.push(exec_floor(x));
            }
            apply_overrides(&mut floors, &overrides)?;
            Ok(print_floors(&check(&value, &floors)))
        })(),
    };
    match outcome {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            eprintln!("rpx-eval: a floor failed");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("rpx-eval: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
