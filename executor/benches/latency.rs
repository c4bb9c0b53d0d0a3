//! Latency from a language command to the first joint command, per step, with the embedded
//! backends (MiniLM retrieval, DINO keypoints, geometric imitation, IK, safety, dry-run).
//!
//! Set-up (not timed): a skill index synthesised from the simulated world (4 grasp-can clips,
//! 640×480 renders, DINO at 644×476, see `rpx_executor::sim_demos`) and a live frame of another
//! seed. Then the whole live path runs `RUNS` times; the first run also loads the DINO model
//! (its cost is shown as the "cold" column). Prints a table; run with
//! `cargo bench -p rpx-executor --bench latency` (needs RPX_MODELS, MuJoCo, MUJOCO_GL=egl).

use std::time::Instant;

use rpx_core::index::Index;
use rpx_executor::backend::{dry_run::DryRun, sim::SimBackend, Backend};
use rpx_executor::pipeline::{plan_command, Config, Models};
use rpx_executor::sim_demos::{write_index, DemoClip};
use rpx_models::dino::{DinoConfig, DinoDescriptor, InputSize};
use rpx_models::registry::Registry;
use rpx_models::text_embedding::TextEmbedder;
use rpx_sim::tasks::TaskKind;

const RUNS: usize = 8;

fn main() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let registry = Registry::from_env().expect("model registry (RPX_MODELS)");
    let dino = DinoDescriptor::from_registry(&registry, DinoConfig { input: InputSize::Exact { width: 644, height: 476 }, ..DinoConfig::default() }).expect("DINO");
    let embedder = TextEmbedder::from_registry(&registry).expect("MiniLM");
    let demos: Vec<DemoClip> = (1..=4).map(|s| DemoClip::new(TaskKind::GraspCan, s, "grasp the can on the table", "grasp")).collect();
    let t = Instant::now();
    write_index(dir.path(), "bench", &demos, &[("wipe the marker off the table", "wipe"), ("turn on the light switch", "press")], &dino, &embedder, 640, 480).expect("synthetic index");
    let build_s = t.elapsed().as_secs_f64();
    drop((dino, embedder));

    let t = Instant::now();
    let models = Models::from_env().expect("models");
    let models_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let index = Index::open(dir.path(), Some("bench")).expect("index");
    let open_s = t.elapsed().as_secs_f64();
    let obs = SimBackend::new("grasp_can", 11).expect("scene").observe(640, 480).expect("render");

    // The steps plan_command reports, in order (the live frame is described first: retrieval
    // ranks the clips by how well they match it), then the dry run.
    let names = ["describe", "retrieve", "keypoints", "imitate", "gripper", "IK", "safety", "execute"];
    let mut runs: Vec<Vec<f64>> = Vec::new();
    for _ in 0..RUNS {
        let mut steps = Vec::new();
        let planned = plan_command(&index, &models, &obs, "grasp the can", &Config::default(), &mut |s| steps.push(s.seconds)).expect("plan");
        assert_eq!(steps.len(), names.len() - 1, "plan_command's steps changed; update the bench's names");
        let t = Instant::now();
        DryRun::new(None).execute(&planned.plan).expect("dry run");
        steps.push(t.elapsed().as_secs_f64());
        runs.push(steps);
    }
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    println!("rpx-exec latency, command → first joint command ({cpus} CPUs; index of {} clips; {RUNS} runs)", index.clips().len());
    println!("set-up (not in the latency): synthetic index {build_s:.2} s, models (MiniLM + Sawyer) {models_s:.3} s, index open {:.4} s", open_s);
    println!();
    println!("| step | cold (run 1) s | warm mean s | warm min s | warm max s |");
    println!("|---|---|---|---|---|");
    let warm = &runs[1..];
    for (i, name) in names.iter().enumerate() {
        let w: Vec<f64> = warm.iter().map(|r| r[i]).collect();
        let mean = w.iter().sum::<f64>() / w.len() as f64;
        let min = w.iter().copied().fold(f64::INFINITY, f64::min);
        let max = w.iter().copied().fold(0.0, f64::max);
        println!("| {name} | {:.4} | {mean:.4} | {min:.4} | {max:.4} |", runs[0][i]);
    }
    let total = |r: &Vec<f64>| r.iter().sum::<f64>();
    let wt: Vec<f64> = warm.iter().map(total).collect();
    println!(
        "| **total** | {:.3} | {:.3} | {:.3} | {:.3} |",
        total(&runs[0]),
        wt.iter().sum::<f64>() / wt.len() as f64,
        wt.iter().copied().fold(f64::INFINITY, f64::min),
        wt.iter().copied().fold(0.0, f64::max)
    );
    // p95 over the warm runs (nearest rank: with 7 warm runs, the slowest).
    let mut sorted = wt.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let rank = ((0.95 * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    println!("\nwarm total p95 (nearest rank over {} runs): {:.3} s (goal: < 1 s)", sorted.len(), sorted[rank - 1]);
    println!("\ncold = first run, including loading the DINO model at the index's input size inside `describe`.");
}
