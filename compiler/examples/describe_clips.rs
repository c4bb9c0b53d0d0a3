//! Diagnostic: the embedded describer's features and primitive for every clip of a built index.
//!
//! `cargo run --release -p rpx-compiler --example describe_clips -- INDEX_DIR RECORDINGS_DIR [DUMP_DIR]`
//! prints one line per clip; with DUMP_DIR it also writes each clip's joints and up direction as
//! JSON (for looking at a misclassified clip frame by frame).
use std::path::PathBuf;

use anyhow::{Context, Result};
use rpx_compiler::stages::captions::describe::{classify, features};
use rpx_compiler::stages::captions::up_direction;
use rpx_core::index::Index;
use rpx_core::recording::Recording;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (index_dir, rec_dir) = (PathBuf::from(args.get(1).context("INDEX_DIR")?), PathBuf::from(args.get(2).context("RECORDINGS_DIR")?));
    let dump = args.get(3).map(PathBuf::from);
    let index = Index::open(&index_dir, None)?;
    for clip in index.clips() {
        let Some(traj) = index.trajectory(clip)? else { continue };
        let path = rec_dir.join(&clip.recording);
        let path = if path.exists() { path } else { rec_dir.join(clip.recording.rsplit('/').next().unwrap_or(&clip.recording)) };
        let rec = Recording::open(&path).with_context(|| path.display().to_string())?;
        let first = rec.frames_between(clip.start_ns, clip.end_ns, clip.first_frame)?.next().context("no frame")??;
        let up = up_direction(&first);
        let f = features(&traj.joints, up);
        println!("{}#{} frames {} stored {:?} now {:?}\n  {:?}", clip.recording, clip.index, traj.joints.len(), clip.primitive, classify(&f), f);
        if let Some(d) = &dump {
            std::fs::create_dir_all(d)?;
            let v = serde_json::json!({ "up": up, "joints": traj.joints, "caption": clip.caption });
            std::fs::write(d.join(format!("clip{}.json", clip.index)), serde_json::to_vec(&v)?)?;
        }
    }
    Ok(())
}
