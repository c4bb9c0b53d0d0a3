//! Whole-compile benchmark (prints a table): `pipelines/rplusx.toml` — MediaPipe hands on every
//! frame, stabilise, hand3d, DINO descriptors, captions, embeddings — over a 640×480 30 fps RGB-D
//! recording, with the seconds and frames of input video per second of every stage and of the
//! whole compile, against real time. It also builds once with the palm detector searching on
//! every frame without a tracked hand and one sequential tracker (`search_interval = 1,
//! segment_frames = 0`), for the ratio.
//!
//! `cargo bench -p rpx-compiler --bench compile` (or `make bench`; needs `make setup`). The
//! recording is `rpx-sim record-human --tasks grasp_can,wipe_marker --demos-per-task 2 --seed 3`
//! (1,207 frames, 40.2 s), generated once with the workspace's `rpx-sim` binary (built by
//! `make bench`; else `cargo build --release -p rpx-sim`) into `target/bench-data/`, or
//! `RPX_BENCH_RECORDING=path.mcap`. `RPX_BENCH_RUNS` (default 3) timed builds, each into a fresh
//! index; the table shows the median run. `RPX_BENCH_JOBS` sets `-j` (default: all cores).
use std::path::{Path, PathBuf};
use std::process::Command;

use rpx_compiler::build::{build, BuildOptions, BuildReport};
use rpx_compiler::dataset::Dataset;
use rpx_compiler::pipeline::Pipeline;
use rpx_compiler::stages::hands::{HandLandmarksDoc, HandSignals};
use rpx_compiler::store::Store;

const SPARSE: &str = "search_interval = 3, segment_frames = 300";
const EVERY_FRAME: &str = "search_interval = 1, segment_frames = 0";

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `RPX_BENCH_RECORDING`, or the generated recording (made once, then kept).
fn recording() -> PathBuf {
    if let Some(p) = std::env::var_os("RPX_BENCH_RECORDING") {
        return PathBuf::from(p);
    }
    let data = workspace().join("target/bench-data");
    let rec = data.join("human-640x480-grasp_can-wipe_marker-2-seed3.mcap");
    if rec.is_file() {
        return rec;
    }
    std::fs::create_dir_all(&data).unwrap_or_else(|e| panic!("cannot create {}: {e}", data.display()));
    // Next to this bench's executable (target/<profile>/deps/…) or in the other profile.
    let exe = std::env::current_exe().expect("bench executable");
    let dirs = [exe.parent().and_then(Path::parent).map(Path::to_path_buf), Some(workspace().join("target/release")), Some(workspace().join("target/debug"))];
    let sim = dirs.into_iter().flatten().map(|d| d.join("rpx-sim")).find(|p| p.is_file()).unwrap_or_else(|| {
        panic!("no rpx-sim binary to generate the benchmark recording: `cargo build --release -p rpx-sim`, or give RPX_BENCH_RECORDING=path.mcap")
    });
    let tmp = rec.with_extension("mcap.part");
    eprintln!("generating {} with {} (about 2 min)", rec.display(), sim.display());
    let status = Command::new(&sim)
        .args(["record-human", "--tasks", "grasp_can,wipe_marker", "--demos-per-task", "2", "--seed", "3", "--no-progress", "--output"])
        .arg(&tmp)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", sim.display()));
    assert!(status.success(), "{} record-human failed", sim.display());
    std::fs::rename(&tmp, &rec).expect("rename the finished recording into place");
    rec
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One build of `pipeline_text` over `dataset` into a fresh index: its report and the hands it
/// found.
fn build_once(pipeline_text: &str, dataset: &Dataset, jobs: usize) -> (BuildReport, HandLandmarksDoc) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("rplusx.toml");
    std::fs::write(&path, pipeline_text).expect("write the pipeline");
    let pipeline = Pipeline::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let report = build(&dir.path().join("index"), &pipeline, dataset, &BuildOptions { jobs, progress: false, dry_run: false }).unwrap_or_else(|e| panic!("build: {e}"));
    assert!(report.complete && report.failures.is_empty(), "the build did not complete: {:?}", report.failures);
    let index = dir.path().join("index");
    let ix = rpx_core::index::Index::open(&index, Some("bench")).expect("the built index");
    let store = Store::open(&index).expect("the index's store");
    let id = ix.root().recordings[0].stages["hands"][0].outputs[0];
    let signals: HandSignals = serde_json::from_slice(&store.get(&id).expect("hands output")).expect("hands signals");
    let hands = serde_json::from_slice(&store.get(&signals.landmarks).expect("hand landmarks")).expect("hand landmarks document");
    (report, hands)
}

/// How the hands of `a` and `b` (the same frames) differ: frames with a hand in only one, and the
/// mean distance (px) of the joints of each hand of `a` to the nearest hand of `b` (by wrist).
fn agreement(a: &HandLandmarksDoc, b: &HandLandmarksDoc) -> (usize, f64) {
    let only_one = a.frames.iter().zip(&b.frames).filter(|(x, y)| x.is_empty() != y.is_empty()).count();
    let px = |p: &[f32; 3], q: &[f32; 3]| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() as f64;
    let mut dists = Vec::new();
    for (x, y) in a.frames.iter().zip(&b.frames) {
        for h in x {
            if let Some(g) = y.iter().min_by(|g1, g2| px(&g1.image_landmarks[0], &h.image_landmarks[0]).total_cmp(&px(&g2.image_landmarks[0], &h.image_landmarks[0]))) {
                dists.push(h.image_landmarks.iter().zip(&g.image_landmarks).map(|(p, q)| px(p, q)).sum::<f64>() / h.image_landmarks.len() as f64);
            }
        }
    }
    (only_one, dists.iter().sum::<f64>() / dists.len().max(1) as f64)
}

fn main() {
    if std::env::var_os("RPX_DIR").is_none() {
        // The pipeline's model paths are ${RPX_DIR}/models/… (make sets it; a bare cargo bench may not).
        std::env::set_var("RPX_DIR", workspace().join(".rpx"));
    }
    let rec = recording();
    let info = rpx_core::recording::inspect(&rec).unwrap_or_else(|e| panic!("{}: {e}", rec.display()));
    let video_s = info.frames as f64 / info.fps.max(1e-9);
    let dir = tempfile::tempdir().expect("temp dir");
    let name = rec.file_name().expect("recording file name").to_string_lossy().to_string();
    if std::fs::hard_link(&rec, dir.path().join(&name)).is_err() {
        std::fs::copy(&rec, dir.path().join(&name)).unwrap_or_else(|e| panic!("cannot copy {}: {e}", rec.display()));
    }
    let ds_path = dir.path().join("bench.toml");
    std::fs::write(&ds_path, format!("name = \"bench\"\nrecordings = [\"{name}\"]\n")).expect("write the dataset");
    let dataset = Dataset::load(&ds_path).unwrap_or_else(|e| panic!("{e}"));

    let text = std::fs::read_to_string(workspace().join("pipelines/rplusx.toml")).expect("pipelines/rplusx.toml");
    assert!(text.contains(SPARSE), "pipelines/rplusx.toml's hands parameters are not `{SPARSE}`: update this benchmark");
    let runs: usize = std::env::var("RPX_BENCH_RUNS").ok().and_then(|s| s.parse().ok()).unwrap_or(3).max(1);
    let jobs: usize = std::env::var("RPX_BENCH_JOBS").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));

    let (mut reports, sparse_hands): (Vec<BuildReport>, Vec<HandLandmarksDoc>) = (0..runs).map(|_| build_once(&text, &dataset, jobs)).unzip();
    let (every, every_hands) = build_once(&text.replace(SPARSE, EVERY_FRAME), &dataset, jobs);
    let walls: Vec<f64> = reports.iter().map(|r| r.seconds).collect();
    let wall = median(walls.clone());
    reports.sort_by(|a, b| a.seconds.total_cmp(&b.seconds));
    let mid = &reports[reports.len() / 2];
    let roots: Vec<_> = reports.iter().map(|r| r.root).collect();
    assert!(roots.windows(2).all(|w| w[0] == w[1]), "the runs built different roots: {roots:?}");

    let (w, h) = info.color_resolution.unwrap_or((0, 0));
    println!("\nwhole compile of {} ({w}×{h}, {} frames = {video_s:.1} s of video at {:.1} fps), pipelines/rplusx.toml, -j {jobs}, {runs} runs", rec.display(), info.frames, info.fps);
    println!("| {:<12} | {:>9} | {:>9} | {:>14} | {:>22} |", "stage", "instances", "seconds", "video frames/s", "every-frame search (s)");
    println!("|{:-<14}|{:->11}|{:->11}|{:->16}|{:->24}|", "", "", "", "", "");
    for s in &mid.stages {
        let base = every.stages.iter().find(|b| b.stage == s.stage).map_or(f64::NAN, |b| b.seconds);
        println!("| {:<12} | {:>9} | {:>9.2} | {:>14.1} | {:>22.2} |", s.stage, s.executed + s.cached, s.seconds, info.frames as f64 / s.seconds.max(1e-9), base);
    }
    println!(
        "| {:<12} | {:>9} | {:>9.2} | {:>14.1} | {:>22.2} |",
        "whole (wall)",
        format!("{} clips", mid.clips),
        wall,
        info.frames as f64 / wall,
        every.seconds
    );
    println!(
        "\nwhole compile: median {wall:.1} s of {runs} (min {:.1}, max {:.1}) = {:.2}× real time; every-frame palm search {:.1} s = {:.2}× real time; speed-up {:.2}×. Stage seconds are summed over a stage's instances (clips run in parallel).",
        walls.iter().copied().fold(f64::INFINITY, f64::min),
        walls.iter().copied().fold(0.0, f64::max),
        video_s / wall,
        every.seconds,
        video_s / every.seconds,
        every.seconds / wall
    );
    let with_hand = |d: &HandLandmarksDoc| d.frames.iter().filter(|f| !f.is_empty()).count();
    let (only_one, px) = agreement(&every_hands, &sparse_hands[0]);
    println!(
        "hands: palm searches {} (every-frame search: {}); a hand in {} frames ({}); in only one of the two: {only_one} frames; joints {px:.2} px apart on average",
        sparse_hands[0].detections_run,
        every_hands.detections_run,
        with_hand(&sparse_hands[0]),
        with_hand(&every_hands)
    );
}

