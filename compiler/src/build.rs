//! The scheduler: plans the DAG of stage instances (per recording, per clip), runs independent
//! instances in parallel, skips every instance whose output already exists, and writes the root
//! manifest and clip table.
//!
//! Parallelism: recordings run concurrently on a rayon pool of `-j N` threads; within a recording
//! stages run in topological order and the instances of a per-clip stage run concurrently. A
//! recording's stages form a chain in every R+X pipeline, so this keeps all cores busy without a
//! general work queue.
//!
//! Crash safety: instance outputs are written as immutable objects before the action cache entry
//! that names them; the ref is updated last, atomically. Killed at any point, the next run finds
//! what exists and redoes the rest.
//!
//! The same traversal without running anything gives `status`.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use rpx_core::index::manifest::{ArrayRef, ClipRecord, ClipTable, InstanceRef, RecordingTree, RootManifest, FORMAT};
use serde_json::Value;

use crate::address::ActionSpec;
use crate::dataset::{Dataset, DatasetRecording};
use crate::meta::{ActionRecord, FileStamp, Meta, MetaError};
use crate::pipeline::{Pipeline, PipelineStage, RECORDING};
use crate::stage::{Fanout, RecordingInput, StageContext, StageError};
use crate::stages::clips::ClipList;
use crate::store::{ObjectId, Store, StoreError};

/// Set by the Ctrl-C handler: no new instance starts once it is true.
pub static INTERRUPTED: AtomicBool = AtomicBool::new(false);

#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Meta(#[from] MetaError),
    #[error("{0}")]
    Other(String),
}

#[derive(Clone, Debug)]
pub struct BuildOptions {
    pub jobs: usize,
    pub progress: bool,
    /// Plan only (for `status`): nothing runs, nothing is written.
    pub dry_run: bool,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions { jobs: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1), progress: false, dry_run: false }
    }
}

/// Per-stage instance counts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StageCounts {
    pub stage: String,
    pub executed: u64,
    pub cached: u64,
    pub failed: u64,
    /// Not run: the stage is not implemented, or an input failed or is not built.
    pub blocked: u64,
    pub seconds: f64,
}

/// A failed instance.
#[derive(Clone, Debug)]
pub struct Failure {
    pub recording: String,
    pub stage: String,
    pub clip: Option<u32>,
    pub message: String,
}

/// An instance `status` found not built.
#[derive(Clone, Debug)]
pub struct Pending {
    pub recording: String,
    pub stage: String,
    pub clip: Option<u32>,
    /// "stale" (built before with other inputs/parameters) or "missing".
    pub state: &'static str,
    pub why: Vec<String>,
}

#[derive(Debug, Default)]
pub struct BuildReport {
    pub stages: Vec<StageCounts>,
    pub failures: Vec<Failure>,
    pub pending: Vec<Pending>,
    pub root: Option<ObjectId>,
    pub complete: bool,
    pub interrupted: bool,
    pub clips: usize,
    pub seconds: f64,
}

impl BuildReport {
    pub fn executed(&self) -> u64 {
        self.stages.iter().map(|s| s.executed).sum()
    }
    pub fn cached(&self) -> u64 {
        self.stages.iter().map(|s| s.cached).sum()
    }
    pub fn blocked(&self) -> u64 {
        self.stages.iter().map(|s| s.blocked).sum()
    }
}

struct Counter {
    executed: AtomicU64,
    cached: AtomicU64,
    failed: AtomicU64,
    blocked: AtomicU64,
    micros: AtomicU64,
    bar: ProgressBar,
}

impl Counter {
    fn touch(&self) {
        self.bar.set_message(format!(
            "ran {} cached {} failed {}",
            self.executed.load(Ordering::Relaxed),
            self.cached.load(Ordering::Relaxed),
            self.failed.load(Ordering::Relaxed)
        ));
        self.bar.inc(1);
    }
}

/// Results of one stage for one recording.
#[derive(Clone)]
enum Done {
    /// One entry per instance (one, or one per clip): its outputs.
    Built(Vec<InstanceRef>),
    /// Not available, and why (for status and dependents).
    Unavailable(String),
}

struct Engine<'a> {
    store: &'a Store,
    meta: &'a Meta,
    pipeline: &'a Pipeline,
    dataset: &'a Dataset,
    models: BTreeMap<String, BTreeMap<String, (PathBuf, ObjectId)>>,
    counters: Vec<Counter>,
    failures: Mutex<Vec<Failure>>,
    pending: Mutex<Vec<Pending>>,
    dry_run: bool,
}

/// Hash a file, through the stamp cache when the stamp is unchanged.
pub fn file_hash(meta: &Meta, path: &Path, dry_run: bool) -> Result<ObjectId, BuildError> {
    let abs = std::fs::canonicalize(path).map_err(|e| StoreError::Io { path: path.into(), source: e })?;
    let key = abs.to_string_lossy().to_string();
    let stamp = FileStamp::of(&abs).map_err(|e| StoreError::Io { path: path.into(), source: e })?;
    if let Some(h) = meta.file_hash(&key, &stamp)? {
        return Ok(h);
    }
    let f = std::fs::File::open(&abs).map_err(|e| StoreError::Io { path: path.into(), source: e })?;
    let mut h = blake3::Hasher::new();
    h.update_reader(std::io::BufReader::with_capacity(1 << 20, f)).map_err(|e| StoreError::Io { path: path.into(), source: e })?;
    let id = ObjectId::from(h.finalize());
    if !dry_run {
        meta.record_file(&key, &stamp, &id)?;
    }
    Ok(id)
}

/// Build (or, with `dry_run`, plan) `dataset` through `pipeline` into `index_dir`.
pub fn build(index_dir: &Path, pipeline: &Pipeline, dataset: &Dataset, opts: &BuildOptions) -> Result<BuildReport, BuildError> {
    let t0 = Instant::now();
    let store = Store::open(index_dir)?;
    let meta = Meta::open(&index_dir.join("meta.redb"))?;

    // Model files of every stage: their hashes go into the addresses.
    let mut models = BTreeMap::new();
    for ps in &pipeline.stages {
        let mut m = BTreeMap::new();
        for (role, pin) in &ps.models {
            let h = file_hash(&meta, &pin.file, opts.dry_run).map_err(|e| BuildError::Other(format!("{}: stages.{}.models.{role}: {e}", pipeline.file.display(), ps.name)))?;
            if let Some(want) = &pin.blake3 {
                if *want != h.to_string() {
                    return Err(BuildError::Other(format!("{}: stages.{}.models.{role}: {} has BLAKE3 {h}, the pipeline pins {want}", pipeline.file.display(), ps.name, pin.file.display())));
                }
            }
            m.insert(role.clone(), (pin.file.clone(), h));
        }
        models.insert(ps.name.clone(), m);
    }

    let mp = MultiProgress::with_draw_target(if opts.progress { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() });
    let style = ProgressStyle::with_template("{prefix:>14} [{bar:28}] {pos}/{len} {per_sec:>10} {msg}").unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("=> ");
    let counters = pipeline
        .stages
        .iter()
        .map(|ps| {
            let bar = mp.add(ProgressBar::new(0).with_style(style.clone()).with_prefix(ps.name.clone()));
            Counter { executed: AtomicU64::new(0), cached: AtomicU64::new(0), failed: AtomicU64::new(0), blocked: AtomicU64::new(0), micros: AtomicU64::new(0), bar }
        })
        .collect();
    let engine = Engine { store: &store, meta: &meta, pipeline, dataset, models, counters, failures: Mutex::new(vec![]), pending: Mutex::new(vec![]), dry_run: opts.dry_run };

    let pool = rayon::ThreadPoolBuilder::new().num_threads(opts.jobs.max(1)).build().map_err(|e| BuildError::Other(e.to_string()))?;
    let trees: Vec<Result<(RecordingTree, Option<ClipList>), BuildError>> = pool.install(|| dataset.recordings.par_iter().map(|r| engine.recording(r)).collect());
    let mut recs = Vec::new();
    for t in trees {
        recs.push(t?);
    }
    for c in &engine.counters {
        c.bar.finish();
    }

    let mut report = BuildReport { interrupted: INTERRUPTED.load(Ordering::SeqCst), ..Default::default() };
    report.failures = engine.failures.into_inner().unwrap_or_default();
    report.failures.sort_by(|a, b| (&a.recording, &a.stage, a.clip).cmp(&(&b.recording, &b.stage, b.clip)));
    report.pending = engine.pending.into_inner().unwrap_or_default();
    report.pending.sort_by(|a, b| (&a.recording, &a.stage, a.clip).cmp(&(&b.recording, &b.stage, b.clip)));
    for (ps, c) in pipeline.stages.iter().zip(&engine.counters) {
        report.stages.push(StageCounts {
            stage: ps.name.clone(),
            executed: c.executed.load(Ordering::Relaxed),
            cached: c.cached.load(Ordering::Relaxed),
            failed: c.failed.load(Ordering::Relaxed),
            blocked: c.blocked.load(Ordering::Relaxed),
            seconds: c.micros.load(Ordering::Relaxed) as f64 * 1e-6,
        });
    }
    report.complete = report.failures.is_empty() && report.blocked() == 0;

    if report.interrupted || opts.dry_run {
        if !opts.dry_run {
            meta.flush()?;
        }
        report.seconds = t0.elapsed().as_secs_f64();
        return Ok(report);
    }

    // The index: clip table (+ captions, embeddings when those stages are built).
    let mut table = Vec::new();
    let mut trees = Vec::new();
    for (tree, clips) in recs {
        if let Some(list) = clips {
            let per_clip = |role: &str, i: usize| pipeline.index.get(role).and_then(|s| tree.stages.get(s)).and_then(|c| c.iter().find(|r| r.clip == Some(i as u32))).and_then(|c| c.outputs.first().copied());
            for e in list.clips.iter() {
                let (caption, primitive) = match per_clip("captions", e.span.index as usize) {
                    // Caption objects are `CaptionDoc`s; plain text is accepted for older stages.
                    Some(id) => {
                        let bytes = store.get(&id)?;
                        match rpx_core::index::skill::CaptionDoc::from_bytes(&bytes, &id.to_string()) {
                            Ok(doc) => (Some(doc.text), doc.primitive),
                            Err(_) => (Some(String::from_utf8_lossy(&bytes).trim().to_string()), None),
                        }
                    }
                    None => (None, None),
                };
                table.push(ClipRecord {
                    id: e.id,
                    recording: tree.name.clone(),
                    index: e.span.index,
                    start_ns: e.span.start_ns,
                    end_ns: e.span.end_ns,
                    first_frame: e.span.first_frame,
                    last_frame: e.span.last_frame,
                    caption,
                    primitive,
                    trajectory: per_clip("trajectories", e.span.index as usize),
                    descriptors: per_clip("descriptors", e.span.index as usize),
                });
            }
        }
        trees.push(tree);
    }
    let mut arrays = BTreeMap::new();
    if let Some(stage) = pipeline.index.get("embeddings") {
        let rows: Option<Vec<ObjectId>> = trees.iter().flat_map(|t| t.stages.get(stage).cloned().unwrap_or_default()).map(|i| i.outputs.first().copied()).collect();
        if let Some(rows) = rows.filter(|r| r.len() == table.len() && !r.is_empty()) {
            let mut w = store.writer()?;
            let mut dim = None;
            for id in &rows {
                let b = store.get(id)?;
                if *dim.get_or_insert(b.len() / 4) != b.len() / 4 {
                    return Err(BuildError::Other(format!("embedding {id} has {} values, others {}", b.len() / 4, dim.unwrap_or(0))));
                }
                std::io::Write::write_all(&mut w, &b).map_err(|e| StoreError::Io { path: index_dir.into(), source: e })?;
            }
            let object = w.commit()?;
            arrays.insert("embeddings".to_string(), ArrayRef { object, dtype: "f32".into(), shape: vec![rows.len() as u64, dim.unwrap_or(0) as u64] });
        }
    }
    report.clips = table.len();
    let clips = if pipeline.index.contains_key("clips") { Some(store.put(&ClipTable { format: FORMAT, clips: table.clone() }.to_bytes())?) } else { None };
    let root = RootManifest { format: FORMAT, dataset: dataset.name.clone(), pipeline: pipeline.name.clone(), complete: report.complete, recordings: trees, clips, arrays };
    let root_id = store.put(&root.to_bytes())?;
    store.set_ref(&dataset.name, &root_id)?;
    meta.clear_clips(&format!("{}/", dataset.name))?;
    for c in &table {
        meta.record_clip(&format!("{}/{}/{:06}", dataset.name, c.recording, c.index), serde_json::to_vec(c).unwrap_or_default())?;
    }
    meta.flush()?;
    report.root = Some(root_id);
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(report)
}

impl Engine<'_> {
    fn recording(&self, r: &DatasetRecording) -> Result<(RecordingTree, Option<ClipList>), BuildError> {
        let source = file_hash(self.meta, &r.path, self.dry_run)?;
        let input = RecordingInput { name: r.name.clone(), path: r.path.clone(), source };
        let mut done: BTreeMap<&str, Done> = BTreeMap::new();
        let mut tree = RecordingTree { name: r.name.clone(), source, stages: BTreeMap::new() };
        let mut clip_list = None;
        for (si, ps) in self.pipeline.stages.iter().enumerate() {
            let result = self.stage(si, ps, &input, &done)?;
            if let Done::Built(instances) = &result {
                tree.stages.insert(ps.name.clone(), instances.clone());
                if self.pipeline.index.get("clips") == Some(&ps.name) {
                    if let Some(id) = instances.first().and_then(|i| i.outputs.first()) {
                        clip_list = Some(self.clip_list(id)?);
                    }
                }
            }
            done.insert(ps.name.as_str(), result);
        }
        Ok((tree, clip_list))
    }

    fn clip_list(&self, id: &ObjectId) -> Result<ClipList, BuildError> {
        serde_json::from_slice(&self.store.get(id)?).map_err(|e| BuildError::Other(format!("clip list {id}: {e}")))
    }

    fn block(&self, si: usize, n: u64) {
        let c = &self.counters[si];
        c.blocked.fetch_add(n, Ordering::Relaxed);
        c.bar.inc_length(n);
        c.bar.inc(n);
    }

    fn stage(&self, si: usize, ps: &PipelineStage, rec: &RecordingInput, done: &BTreeMap<&str, Done>) -> Result<Done, BuildError> {
        // Upstream availability.
        let mut ups = Vec::new();
        for inp in &ps.inputs {
            if inp == RECORDING {
                ups.push(None);
                continue;
            }
            match done.get(inp.as_str()) {
                Some(Done::Built(v)) => ups.push(Some((inp.as_str(), v))),
                Some(Done::Unavailable(why)) => {
                    self.block(si, 1);
                    return Ok(Done::Unavailable(format!("waits for `{inp}` ({why})")));
                }
                None => return Err(BuildError::Other(format!("stage order: `{inp}` before `{}`", ps.name))),
            }
        }
        match ps.stage.fanout() {
            Fanout::PerRecording => {
                let inputs = ups.iter().map(|u| match u {
                    None => rec.source,
                    Some((_, v)) => v.first().and_then(|i| i.outputs.first()).copied().unwrap_or(rec.source),
                });
                match self.instance(si, ps, rec, inputs.collect(), None)? {
                    Ok(i) => Ok(Done::Built(vec![i])),
                    Err(why) => Ok(Done::Unavailable(why)),
                }
            }
            Fanout::PerClip => {
                // Clip count from the first clip-list input (or a per-clip input).
                let mut lists: Vec<Option<ClipList>> = Vec::new();
                let mut n = None;
                for (u, inp) in ups.iter().zip(&ps.inputs) {
                    let list = match u {
                        Some((name, v)) if self.pipeline.stage(name).map(|s| s.stage.output()) == Some("clips") => {
                            let id = v.first().and_then(|i| i.outputs.first()).ok_or_else(|| BuildError::Other(format!("{}: `{inp}` has no output", rec.name)))?;
                            let l = self.clip_list(id)?;
                            n.get_or_insert(l.clips.len());
                            Some(l)
                        }
                        Some((name, v)) if self.pipeline.stage(name).map(|s| s.stage.fanout()) == Some(Fanout::PerClip) => {
                            n.get_or_insert(v.len());
                            None
                        }
                        _ => None,
                    };
                    lists.push(list);
                }
                let n = n.unwrap_or(0);
                let results: Vec<Result<Result<InstanceRef, String>, BuildError>> = (0..n)
                    .into_par_iter()
                    .map(|ci| {
                        let inputs: Vec<ObjectId> = ups
                            .iter()
                            .zip(&lists)
                            .map(|(u, l)| match (u, l) {
                                (None, _) => rec.source,
                                (Some(_), Some(l)) => l.clips[ci].id,
                                (Some((name, v)), None) => {
                                    let per_clip = self.pipeline.stage(name).map(|s| s.stage.fanout()) == Some(Fanout::PerClip);
                                    let inst = if per_clip { v.get(ci) } else { v.first() };
                                    inst.and_then(|i| i.outputs.first()).copied().unwrap_or(rec.source)
                                }
                            })
                            .collect();
                        self.instance(si, ps, rec, inputs, Some(ci as u32))
                    })
                    .collect();
                let mut built = Vec::new();
                let mut why = None;
                for r in results {
                    match r? {
                        Ok(i) => built.push(i),
                        Err(w) => why = why.or(Some(w)),
                    }
                }
                Ok(match why {
                    Some(w) => Done::Unavailable(w),
                    None => Done::Built(built),
                })
            }
        }
    }

    /// Run (or find) one instance. `Ok(Err(why))`: not available (failed, interrupted, not built).
    fn instance(&self, si: usize, ps: &PipelineStage, rec: &RecordingInput, inputs: Vec<ObjectId>, clip: Option<u32>) -> Result<Result<InstanceRef, String>, BuildError> {
        let c = &self.counters[si];
        c.bar.inc_length(1);
        let models = self.models.get(&ps.name).cloned().unwrap_or_default();
        let spec = ActionSpec { stage: ps.stage.name().to_string(), version: ps.stage.version(), params: Value::Object(ps.params.clone()), inputs, clip, models: models.iter().map(|(k, (_, h))| (k.clone(), *h)).collect() };
        let key = spec.key();
        let slot = match clip {
            Some(ci) => format!("{}/{}/{}#{ci}", self.dataset.name, rec.name, ps.name),
            None => format!("{}/{}/{}", self.dataset.name, rec.name, ps.name),
        };
        if let Some(hit) = self.meta.action(&key)? {
            if hit.outputs.iter().all(|o| self.store.contains(o)) {
                if !self.dry_run && self.meta.slot(&slot)? != Some(key) {
                    self.meta.record_slot(&slot, &key, &hit.outputs)?;
                }
                c.cached.fetch_add(1, Ordering::Relaxed);
                c.touch();
                return Ok(Ok(InstanceRef { key, clip, outputs: hit.outputs }));
            }
        }
        if self.dry_run {
            let old = match self.meta.slot(&slot)? {
                Some(k) => self.meta.action(&k)?,
                None => None,
            };
            let (state, why) = match old {
                Some(old) if old.spec.key() != key => {
                    let mut why = spec.differences(&old.spec);
                    for w in why.iter_mut() {
                        if w.starts_with("input changed") && ps.inputs.iter().any(|i| i == RECORDING) {
                            *w = format!("recording file {} changed", rec.name);
                        }
                    }
                    ("stale", why)
                }
                Some(_) => ("missing", vec!["outputs were deleted (gc or verify --delete-corrupt)".into()]),
                None => ("missing", vec!["never built".into()]),
            };
            if let Ok(mut p) = self.pending.lock() {
                p.push(Pending { recording: rec.name.clone(), stage: ps.name.clone(), clip, state, why: why.clone() });
            }
            c.blocked.fetch_add(1, Ordering::Relaxed);
            c.touch();
            return Ok(Err(format!("`{}` is {state}", ps.name)));
        }
        if INTERRUPTED.load(Ordering::SeqCst) {
            c.blocked.fetch_add(1, Ordering::Relaxed);
            return Ok(Err("interrupted".into()));
        }
        let t = Instant::now();
        let mut ctx = StageContext::new(self.store, rec, &ps.params, spec.inputs.clone());
        ctx.models = models.iter().map(|(k, (p, _))| (k.clone(), p.clone())).collect();
        ctx.clip = clip;
        let result = ps.stage.run(&mut ctx);
        let elapsed = t.elapsed();
        c.micros.fetch_add(elapsed.as_micros() as u64, Ordering::Relaxed);
        match result {
            Ok(primary) => {
                let mut outputs = vec![primary];
                outputs.extend(ctx.extra_outputs);
                let record = ActionRecord { spec, outputs: outputs.clone(), instance: ps.name.clone(), recording: rec.name.clone(), seconds: elapsed.as_secs_f64() };
                self.meta.record_action(&key, &record, &slot)?;
                c.executed.fetch_add(1, Ordering::Relaxed);
                c.touch();
                Ok(Ok(InstanceRef { key, clip, outputs }))
            }
            Err(e) => {
                let message = match &e {
                    StageError::Store(s) => format!("{s}"),
                    other => other.to_string(),
                };
                if let Ok(mut f) = self.failures.lock() {
                    f.push(Failure { recording: rec.name.clone(), stage: ps.name.clone(), clip, message: message.clone() });
                }
                c.failed.fetch_add(1, Ordering::Relaxed);
                c.touch();
                Ok(Err(format!("`{}` failed", ps.name)))
            }
        }
    }
}
