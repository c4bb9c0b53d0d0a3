//! The `rpx-build` subcommands over the library: each prints its report and returns the process
//! exit code (0 ok, 1 failures or corruption, 130 interrupted), so the
//! binary stays a thin dispatcher.
use std::path::Path;

use crate::build::{self, BuildError, BuildOptions, BuildReport};
use crate::dataset::Dataset;
use crate::pipeline::Pipeline;

pub const EXIT_FAILED: i32 = 1;
pub const EXIT_INTERRUPTED: i32 = 130;

/// Load the pipeline and dataset, applying `ROLE=PATH` model overrides.
fn load(pipeline: &Path, dataset: &Path, models: &[String]) -> Result<(Pipeline, Dataset), BuildError> {
    let mut p = Pipeline::load(pipeline).map_err(|e| BuildError::Other(e.to_string()))?;
    for m in models {
        let (role, file) = m.split_once('=').ok_or_else(|| BuildError::Other(format!("--model {m}: expected ROLE=PATH, e.g. dino=path/to/dino_vits8.onnx")))?;
        p.override_model(role, Path::new(file)).map_err(BuildError::Other)?;
    }
    let d = Dataset::load(dataset).map_err(|e| BuildError::Other(e.to_string()))?;
    Ok((p, d))
}

fn table(report: &BuildReport) {
    println!("{:<16} {:>9} {:>9} {:>9} {:>7} {:>8} {:>9}", "stage", "instances", "executed", "cached", "failed", "blocked", "seconds");
    for s in &report.stages {
        println!("{:<16} {:>9} {:>9} {:>9} {:>7} {:>8} {:>9.3}", s.stage, s.executed + s.cached + s.failed + s.blocked, s.executed, s.cached, s.failed, s.blocked, s.seconds);
    }
}

/// `rpx-build build`.
pub fn build(index: &Path, pipeline: &Path, dataset: &Path, models: &[String], jobs: usize, progress: bool) -> Result<i32, BuildError> {
    let (p, d) = load(pipeline, dataset, models)?;
    let report = build::build(index, &p, &d, &BuildOptions { jobs, progress, dry_run: false })?;
    table(&report);
    for f in &report.failures {
        let clip = f.clip.map(|c| format!(" clip #{c}")).unwrap_or_default();
        println!("failed: {} / {}{clip}: {}", f.recording, f.stage, f.message);
    }
    let total = report.executed() + report.cached();
    if report.executed() == 0 && !report.interrupted {
        println!("nothing to do: all {total} stage instances up to date");
    }
    let root = report.root.map(|r| r.to_string()).unwrap_or_else(|| "none".into());
    println!(
        "summary executed={} cached={} failed={} blocked={} clips={} recordings={} seconds={:.3} root={root}",
        report.executed(),
        report.cached(),
        report.failures.len(),
        report.blocked(),
        report.clips,
        d.recordings.len(),
        report.seconds
    );
    if report.interrupted {
        println!("interrupted: what was built is kept; run the same command again to resume");
        return Ok(EXIT_INTERRUPTED);
    }
    if let Some(r) = report.root {
        println!("root {r} → {}", index.join("refs").join(&d.name).display());
    }
    if !report.failures.is_empty() {
        return Ok(EXIT_FAILED);
    }
    Ok(0)
}

/// `rpx-build status`.
pub fn status(index: &Path, pipeline: &Path, dataset: &Path, models: &[String]) -> Result<i32, BuildError> {
    let (p, d) = load(pipeline, dataset, models)?;
    let report = build::build(index, &p, &d, &BuildOptions { jobs: 1, progress: false, dry_run: true })?;
    let (mut stale, mut missing) = (0, 0);
    for s in &report.pending {
        let clip = s.clip.map(|c| format!(" #{c}")).unwrap_or_default();
        println!("{:<8} {} / {}{clip}: {}", s.state, s.recording, s.stage, s.why.join("; "));
        if s.state == "stale" {
            stale += 1;
        } else {
            missing += 1;
        }
    }
    let waiting = (report.blocked() as usize).saturating_sub(report.pending.len());
    println!("status built={} stale={stale} missing={missing} waiting={waiting}", report.cached());
    if waiting > 0 {
        println!("({waiting} instances wait for an upstream instance; their addresses are known once it is built)");
    }
    match rpx_core::index::read_ref(index, &d.name) {
        Ok(r) => println!("root {r} (refs/{})", d.name),
        Err(_) => println!("root none (dataset `{}` never built here)", d.name),
    }
    Ok(0)
}

/// `rpx-build verify`.
pub fn verify(index: &Path, delete_corrupt: bool) -> Result<i32, BuildError> {
    let r = crate::verify::verify(index)?;
    for p in &r.problems {
        println!("{p}");
    }
    if delete_corrupt {
        let store = crate::store::Store::open(index)?;
        for p in &r.problems {
            if let crate::verify::Problem::Corrupt { id, .. } = p {
                store.remove(id)?;
                println!("deleted corrupt object {id}; the next build recreates it");
            }
        }
    }
    println!("verify objects={} bytes={} problems={} temporaries={}", r.objects, r.bytes, r.problems.len(), r.temporaries);
    Ok(if r.problems.is_empty() { 0 } else { EXIT_FAILED })
}

/// `rpx-build gc`.
pub fn gc(index: &Path, dry_run: bool) -> Result<i32, BuildError> {
    let r = crate::gc::gc(index, dry_run)?;
    let verb = if dry_run { "would remove" } else { "removed" };
    println!("gc kept={} {verb}={} bytes={} temporaries={} cache_entries={}", r.kept, r.removed, r.bytes_removed, r.temporaries_removed, r.actions_forgotten);
    Ok(0)
}

/// `rpx-build ls`: the clips of the index, read the way the executor reads them.
pub fn ls(index: &Path, dataset: Option<&str>) -> Result<i32, BuildError> {
    let ix = rpx_core::index::Index::open(index, dataset).map_err(|e| BuildError::Store(e.into()))?;
    println!("{:<32} {:>4} {:>9} {:>9} {:>7} {:>6}  caption", "recording", "clip", "start_s", "end_s", "len_s", "frames");
    for c in ix.clips() {
        println!("{:<32} {:>4} {:>9.3} {:>9.3} {:>7.3} {:>6}  {}", c.recording, c.index, c.start_ns as f64 * 1e-9, c.end_ns as f64 * 1e-9, c.seconds(), c.frames(), c.caption.as_deref().unwrap_or("(no caption yet)"));
    }
    let root = ix.root();
    println!("ls clips={} recordings={} dataset={} pipeline={} complete={} root={}", ix.clips().len(), root.recordings.len(), root.dataset, root.pipeline, root.complete, ix.root_id());
    Ok(0)
}

/// `rpx-build explain ARTIFACT`.
pub fn explain(index: &Path, what: &str) -> Result<i32, BuildError> {
    print!("{}", crate::explain::explain(index, what)?);
    Ok(0)
}
