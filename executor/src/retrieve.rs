//! Retrieval: the language command → the Z clips of the index that show it.
//!
//! The paper asks a VLM for the clips; the embedded default embeds the command with the same
//! sentence model the index's captions were embedded with (all-MiniLM-L6-v2, registry role
//! `text_embedding`), takes the cosine against every row of the index's `embeddings` array (row
//! `i` = clip `i`; an exact scan, which beats approximate indexes below ~10⁶ clips) and keeps the
//! best `z` clips whose cosine is at least `threshold` and within `relative_margin` (0.2) of the
//! best clip's (captions of other tasks that share words with the command, "… the table", score
//! 0.5–0.55 against "wipe the table" while its own clips score 0.72–0.88, see
//! `tests/executor_retrieval.rs`). Nothing above the threshold is an error
//! that lists the closest captions, so no motion starts from an unrelated demonstration.
//!
//! **Threshold 0.45 (default)**: MiniLM puts paraphrases of one manipulation around 0.5–0.8
//! ("pick up the cup" / "grasp the mug" 0.59) and different actions on shared words around
//! 0.2–0.4 ("pick up the cup" / "open the drawer" 0.24); 0.45 keeps paraphrases and drops tasks
//! that merely share an object or a verb.
//!
//! **By primitive, then by sight** ([`retrieve_with_view`]). The embedded describer's captions
//! name the motion and a colour ("push the small black object", "press the blue button"), never
//! the object, so "close the microwave" shares no words with its own clips. The command's verbs
//! therefore name a motion primitive through a documented lexicon ([`command_primitive`]:
//! close/shut/push/slide → push, turn on/off ("turn the light on" too), switch, press → press,
//! pick up/grasp/take → grasp, wipe/clean → wipe, open/pull → open, …). When they do and the
//! index has clips of that primitive, those clips are the candidates, whatever their caption's
//! cosine; each is scored by
//! sight against the live frame ([`visual_match`]: the mean best-match cosine of the clip's
//! first-frame DINO patches near the demonstrated fingertips — what the hand acts on — among
//! the live frame's patches; the object must be in view) and the score is
//! `caption_weight`·cosine + (1 − `caption_weight`)·visual. Candidates more than
//! `visual_margin` below the best visual match, or under `min_visual`, are dropped. A command
//! without a lexicon verb, or whose primitive no clip has, falls back to the caption cosine and
//! its threshold, so "juggle three balls" is still refused with the closest captions.
//!
//! **What this cannot resolve without a VLM**: which object a command names when several of
//! the same primitive are in view (a can and a beer: "grasp the beer" picks whichever
//! demonstrated object looks most like something in view — the nouns are never read);
//! indirect commands without a motion verb ("give me something to call my mom" has no lexicon
//! verb and no caption names a phone: refused); verbs the lexicon does not list; clips whose
//! primitive the describer got wrong (they are candidates for the wrong verbs).
//!
//! The interaction type (grasp / press / push) is the command's primitive when the lexicon
//! gives one, else the majority `primitive` of the retrieved clips (ties go to the
//! best-scoring clip's), the stand-in for the paper's VLM choice.
//!
//! ```
//! use rpx_executor::retrieve::{rank, RetrievalParams};
//! let rows = [[1.0f32, 0.0], [0.6, 0.8], [0.0, 1.0]];
//! let ranked = rank(&[1.0, 0.0], rows.iter().map(|r| &r[..]), &RetrievalParams { z: 2, threshold: 0.5, relative_margin: 0.5, ..Default::default() });
//! assert_eq!(ranked.iter().map(|(i, _)| *i).collect::<Vec<_>>(), vec![0, 1]);
//! ```

use nalgebra::{DMatrix, Point3};
use rpx_core::hand::{HandJoint, Handedness, HandPose};
use rpx_core::index::manifest::ClipRecord;
use rpx_core::index::{Index, IndexError};
use rpx_models::text_embedding::{TextEmbedder, TextEmbeddingError};
use serde::Serialize;

use crate::keypoints::PatchSet;

/// Retrieval settings.
#[derive(Debug, Clone, PartialEq)]
pub struct RetrievalParams {
    /// Number of clips to keep (the paper's Z; 10 already gives strong results).
    pub z: usize,
    /// Lowest cosine a clip's caption may have to the command (see the module docs).
    pub threshold: f32,
    /// Clips more than this below the best clip's cosine are dropped too: they share words
    /// with the command ("… the table"), not the task.
    pub relative_margin: f32,
    /// Only consider clips that carry a hand trajectory and first-frame descriptors (what the
    /// later steps need); caption-only clips still appear among the "closest" of an error.
    pub require_demonstration: bool,
    /// Map the command's verbs to a primitive and take that primitive's clips (module docs).
    pub by_primitive: bool,
    /// Weight of the caption cosine against the visual match in a candidate's score. 0.3:
    /// among one primitive's clips the embedded captions differ only in colour and size words,
    /// whose cosine to a command naming an object ("pick up the can") varies by about 0.01 either
    /// way — as much as the visual match tells the objects apart by (0.5 let "a small black
    /// object" outrank the can clips with the can in view). Over `rpx-eval`'s eight tasks live
    /// retrieval kept the same clips with 0.5 and 0.3 (precision 0.37, recall 0.70).
    pub caption_weight: f32,
    /// Candidates whose visual match is further than this below the best one's are dropped.
    /// 0.25: the visual match does not tell objects apart (see [`visual_match`]), and with
    /// DINO tokens a task's own clips spread up to 0.23 below the best candidate (a light's
    /// second clip 0.12 below its first, a microwave's 0.23; `rpx-eval` live retrieval).
    pub visual_margin: f32,
    /// A candidate needs at least this visual match (mean best-match cosine) to be plausible.
    pub min_visual: f32,
    /// Clip patches within this distance of the demonstrated fingertips are matched, metres.
    pub focus_radius: f64,
}

impl Default for RetrievalParams {
    fn default() -> Self {
        Self {
            z: 10,
            threshold: 0.45,
            relative_margin: 0.2,
            require_demonstration: true,
            by_primitive: true,
            caption_weight: 0.3,
            visual_margin: 0.25,
            min_visual: 0.3,
            focus_radius: 0.12,
        }
    }
}

/// One retrieved clip.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RetrievedClip {
    /// Row of the clip in the index's clip table.
    pub row: usize,
    pub recording: String,
    /// Clip number within its recording.
    pub index: u32,
    pub caption: String,
    pub primitive: Option<String>,
    /// The ranking score: the caption cosine, or with a live view the weighted sum of the
    /// caption cosine and the visual match (module docs).
    pub score: f32,
    /// Cosine between the command and the caption embeddings.
    pub caption_score: f32,
    /// Mean best-match cosine of the clip's patches near the demonstrated hand in the live
    /// frame (`None` without a live view).
    pub visual: Option<f32>,
}

/// The clips retrieved for a command.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Retrieval {
    pub command: String,
    /// Best first.
    pub clips: Vec<RetrievedClip>,
    /// The command's primitive (lexicon) when it chose the candidates, else the majority
    /// primitive of the clips, when any clip has one.
    pub primitive: Option<String>,
    /// The primitive the command's verbs name, when the lexicon knows one.
    pub command_primitive: Option<String>,
    /// Every candidate of the command's primitive with its scores, best first, including
    /// the ones dropped by the visual margin (for the report).
    pub candidates: Vec<RetrievedClip>,
}

impl Retrieval {
    /// Whether the clips show wiping (back-and-forth strokes), which the later steps treat apart.
    pub fn is_wipe(&self) -> bool {
        self.primitive.as_deref() == Some("wipe")
    }
}

/// Why retrieval found nothing to imitate.
#[derive(Debug, thiserror::Error)]
pub enum RetrieveError {
    #[error(transparent)]
    Index(#[from] IndexError),
    #[error("embedding the command: {0}")]
    Embed(#[from] TextEmbeddingError),
    #[error("the index's `embeddings` array has shape {shape:?}; expected [{clips}, {dim}] (one {dim}-d row per clip); rebuild the index with the embeddings stage")]
    Shape { shape: Vec<u64>, clips: usize, dim: usize },
    #[error("the index has no clips with a hand trajectory and first-frame descriptors; build it with the hand3d and descriptors stages")]
    NoDemonstrations,
    #[error("no clip matches {command:?} (best cosine below the threshold {threshold:.2}); closest captions: {}", format_closest(.closest))]
    NoMatch { command: String, threshold: f32, closest: Vec<(String, f32)> },
    #[error("no {primitive:?} clip shows what is in view for {command:?}: best visual match {best:.2} below {min:.2} (is the object in the camera's view?); candidates: {}", format_closest(.closest))]
    NotInView { command: String, primitive: String, best: f32, min: f32, closest: Vec<(String, f32)> },
    #[error("clip {clip}: {msg}")]
    Clip { clip: String, msg: String },
}

fn format_closest(c: &[(String, f32)]) -> String {
    if c.is_empty() {
        return "none (the index has no captions)".into();
    }
    c.iter().map(|(t, s)| format!("{t:?} ({s:.2})")).collect::<Vec<_>>().join(", ")
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f32]) -> f32 {
    dot(a, a).sqrt()
}

/// Rows sorted by cosine to `query` (best first), those at or above the threshold and within
/// `relative_margin` of the best, at most `z`.
pub fn rank<'a>(query: &[f32], rows: impl Iterator<Item = &'a [f32]>, params: &RetrievalParams) -> Vec<(usize, f32)> {
    let mut all = cosines(query, rows);
    let best = all.first().map_or(f32::NEG_INFINITY, |x| x.1);
    let floor = params.threshold.max(best - params.relative_margin);
    all.retain(|(_, s)| *s >= floor);
    all.truncate(params.z);
    all
}

/// Every clip's caption cosine to the embedded command, best first, after checking that the
/// index's embeddings fit the query and that it holds a demonstration where one is required.
fn caption_cosines(index: &Index, query: &[f32], params: &RetrievalParams) -> Result<Vec<(usize, f32)>, RetrieveError> {
    let clips = index.clips();
    let emb = index.f32_array("embeddings")?;
    if emb.shape.len() != 2 || emb.shape[0] as usize != clips.len() || emb.shape[1] as usize != query.len() {
        return Err(RetrieveError::Shape { shape: emb.shape.clone(), clips: clips.len(), dim: query.len() });
    }
    if params.require_demonstration && !clips.iter().any(has_demonstration) {
        return Err(RetrieveError::NoDemonstrations);
    }
    Ok(cosines(query, emb.as_slice().chunks_exact(query.len())))
}

/// Every row's cosine to `query`, best first (NaN rows last).
fn cosines<'a>(query: &[f32], rows: impl Iterator<Item = &'a [f32]>) -> Vec<(usize, f32)> {
    let qn = norm(query).max(f32::MIN_POSITIVE);
    let mut all: Vec<(usize, f32)> = rows
        .enumerate()
        .map(|(i, r)| {
            let s = dot(r, query) / (norm(r).max(f32::MIN_POSITIVE) * qn);
            (i, if s.is_finite() { s } else { f32::NEG_INFINITY })
        })
        .collect();
    all.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    all
}

fn has_demonstration(c: &ClipRecord) -> bool {
    c.trajectory.is_some() && c.descriptors.is_some()
}

/// The verb lexicon: (phrase, primitive), multi-word phrases first. A command's primitive is
/// that of its earliest phrase (word-aligned).
pub const VERB_LEXICON: &[(&str, &str)] = &[
    ("turn on", "press"),
    ("turn off", "press"),
    ("switch on", "press"),
    ("switch off", "press"),
    ("pick up", "grasp"),
    ("put down", "place"),
    ("set down", "place"),
    ("press", "press"),
    ("switch", "press"),
    ("click", "press"),
    ("tap", "press"),
    ("close", "push"),
    ("shut", "push"),
    ("push", "push"),
    ("slide", "push"),
    ("shove", "push"),
    ("nudge", "push"),
    ("grasp", "grasp"),
    ("grab", "grasp"),
    ("take", "grasp"),
    ("lift", "grasp"),
    ("pick", "grasp"),
    ("hold", "grasp"),
    ("fetch", "grasp"),
    ("wipe", "wipe"),
    ("clean", "wipe"),
    ("scrub", "wipe"),
    ("erase", "wipe"),
    ("rub", "wipe"),
    ("open", "open"),
    ("pull", "open"),
    ("place", "place"),
    ("put", "place"),
    ("rotate", "rotate"),
    ("twist", "rotate"),
    ("turn", "rotate"),
];

/// Phrasal verbs whose particle may come after the object ("turn the light on"): (verb,
/// particle, primitive). They count only when the particle ends the clause, so that "turn the
/// knob on the stove" (a preposition) stays a rotation.
pub const SPLIT_VERBS: &[(&str, &str, &str)] = &[("turn", "on", "press"), ("turn", "off", "press"), ("switch", "on", "press"), ("switch", "off", "press")];

/// Words after which a particle still ends its clause.
const CLAUSE_END: &[&str] = &["and", "then", "please", "now"];

/// The primitive a command's verbs name ([`VERB_LEXICON`], [`SPLIT_VERBS`]), if any.
///
/// ```
/// use rpx_executor::retrieve::command_primitive;
/// assert_eq!(command_primitive("Close the microwave"), Some("push"));
/// assert_eq!(command_primitive("turn on the light"), Some("press"));
/// assert_eq!(command_primitive("turn the light on"), Some("press"));
/// assert_eq!(command_primitive("wipe the marker off the table"), Some("wipe"));
/// assert_eq!(command_primitive("juggle three balls"), None);
/// ```
pub fn command_primitive(command: &str) -> Option<&'static str> {
    let words: Vec<String> = command.to_lowercase().split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(String::from).collect();
    for start in 0..words.len() {
        // The particle within four words of its verb, at the end of the clause.
        for (verb, particle, primitive) in SPLIT_VERBS {
            if words[start] == *verb {
                let split = (start + 2..words.len().min(start + 6)).any(|i| words[i] == *particle && words.get(i + 1).is_none_or(|w| CLAUSE_END.contains(&w.as_str())));
                if split {
                    return Some(primitive);
                }
            }
        }
        for (phrase, primitive) in VERB_LEXICON {
            let p: Vec<&str> = phrase.split(' ').collect();
            if words.len() >= start + p.len() && p.iter().zip(&words[start..]).all(|(a, b)| a == b) {
                return Some(primitive);
            }
        }
    }
    None
}

/// How well a clip's first frame matches the live view: the mean, over the clip's patches with
/// a 3D point within `radius` of any `focus` point (the demonstrated fingertips; the 16 nearest
/// patches when none is that close), of their best cosine among the live patches. `None` when
/// the clip has no patch with a point or the descriptors differ in dimension.
///
/// It says whether a clip's scene looks like the live one, not which object it shows: over all
/// eight simulated tasks (object colours drawn per scene, the person's view much closer than
/// the robot's), a can's, a beer's and a phone's clips match each other's live scenes alike
/// (0.83–0.89 with DINO keys; keeping only the patches above the clip's table did not separate
/// them either; `rpx-eval`'s live retrieval precision, seed 1).
pub fn visual_match(clip: &PatchSet, focus: &[Point3<f64>], radius: f64, live: &PatchSet) -> Option<f32> {
    if clip.dim() != live.dim() || live.is_empty() {
        return None;
    }
    let mut near: Vec<(usize, f64)> = clip
        .points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.map(|p| (i, focus.iter().map(|f| (f - p).norm()).fold(f64::INFINITY, f64::min))))
        .collect();
    if near.is_empty() {
        return None;
    }
    near.sort_by(|a, b| a.1.total_cmp(&b.1));
    let within = near.iter().filter(|(_, d)| *d <= radius).count().max(16.min(near.len()));
    let rows: Vec<f32> = near[..within].iter().flat_map(|(i, _)| clip.row(*i).iter().copied()).collect();
    let q = DMatrix::from_row_slice(within, clip.dim(), &rows);
    let l = DMatrix::from_row_slice(live.len(), live.dim(), &(0..live.len()).flat_map(|i| live.row(i).iter().copied()).collect::<Vec<_>>());
    let s = q * l.transpose();
    let total: f32 = (0..s.nrows()).map(|r| s.row(r).iter().copied().fold(f32::NEG_INFINITY, f32::max)).sum();
    Some(total / within as f32)
}

/// The fingertips of a clip's hand trajectory (its first camera frame), every frame.
pub fn clip_fingertips(index: &Index, clip: &ClipRecord) -> Result<Vec<Point3<f64>>, RetrieveError> {
    let label = format!("{}#{}", clip.recording, clip.index);
    let traj = index.trajectory(clip).map_err(|e| RetrieveError::Clip { clip: label.clone(), msg: e.to_string() })?;
    let Some(traj) = traj else { return Ok(Vec::new()) };
    let tips = [HandJoint::ThumbTip, HandJoint::IndexTip, HandJoint::MiddleTip];
    Ok(traj.joints.iter().flat_map(|j| {
        let h = HandPose { handedness: Handedness::Right, joints: *j, confidence: [1.0; 21] };
        tips.map(|t| h.point(t))
    }).filter(|p| p.coords.iter().all(|v| v.is_finite())).collect())
}

/// A clip's first-frame patch set from the index.
pub fn clip_patches(index: &Index, clip: &ClipRecord) -> Result<Option<PatchSet>, RetrieveError> {
    let label = format!("{}#{}", clip.recording, clip.index);
    let cerr = |msg: String| RetrieveError::Clip { clip: label.clone(), msg };
    let Some(doc) = index.descriptors(clip).map_err(|e| cerr(e.to_string()))? else { return Ok(None) };
    let bytes = index.object(&doc.descriptors).map_err(|e| cerr(e.to_string()))?;
    PatchSet::from_document(&doc, &bytes, &label).map(Some).map_err(|e| cerr(e.to_string()))
}

fn record(clips: &[ClipRecord], row: usize, score: f32, caption_score: f32, visual: Option<f32>) -> RetrievedClip {
    let c = &clips[row];
    RetrievedClip { row, recording: c.recording.clone(), index: c.index, caption: c.caption.clone().unwrap_or_default(), primitive: c.primitive.clone(), score, caption_score, visual }
}

/// Retrieve the clips for an already embedded command, by primitive and — with `live`, the live
/// frame's patch descriptors — by sight (module docs).
pub fn retrieve_embedded_with_view(index: &Index, command: &str, query: &[f32], params: &RetrievalParams, live: Option<&PatchSet>) -> Result<Retrieval, RetrieveError> {
    let clips = index.clips();
    let all = caption_cosines(index, query, params)?;
    let verb = if params.by_primitive { command_primitive(command) } else { None };
    let Some(primitive) = verb else {
        return by_caption(index, command, params, all);
    };
    let usable = |row: usize| !params.require_demonstration || has_demonstration(&clips[row]);
    let of_primitive: Vec<(usize, f32)> =
        all.iter().copied().filter(|&(row, _)| usable(row) && clips[row].primitive.as_deref().is_some_and(|p| p.trim().eq_ignore_ascii_case(primitive))).collect();
    if of_primitive.is_empty() {
        // No clip of that primitive: the caption cosine decides, with its threshold.
        let mut r = retrieve_embedded(index, command, query, params)?;
        r.command_primitive = Some(primitive.to_string());
        return Ok(r);
    }
    let mut candidates: Vec<RetrievedClip> = Vec::with_capacity(of_primitive.len());
    for &(row, cos) in &of_primitive {
        let visual = match live {
            Some(live) => {
                let set = clip_patches(index, &clips[row])?;
                let tips = clip_fingertips(index, &clips[row])?;
                set.and_then(|s| visual_match(&s, &tips, params.focus_radius, live))
            }
            None => None,
        };
        let score = match visual {
            Some(v) => params.caption_weight * cos + (1.0 - params.caption_weight) * v,
            None => cos,
        };
        candidates.push(record(clips, row, score, cos, visual));
    }
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.row.cmp(&b.row)));
    let best_visual = candidates.iter().filter_map(|c| c.visual).fold(f32::NEG_INFINITY, f32::max);
    let picked: Vec<RetrievedClip> = if live.is_some() && best_visual.is_finite() {
        if best_visual < params.min_visual {
            let closest = candidates.iter().take(3).map(|c| (c.caption.clone(), c.visual.unwrap_or(0.0))).collect();
            return Err(RetrieveError::NotInView { command: command.into(), primitive: primitive.into(), best: best_visual, min: params.min_visual, closest });
        }
        candidates.iter().filter(|c| c.visual.is_some_and(|v| v >= best_visual - params.visual_margin)).take(params.z).cloned().collect()
    } else {
        candidates.iter().take(params.z).cloned().collect()
    };
    Ok(Retrieval { command: command.to_string(), clips: picked, primitive: Some(primitive.to_string()), command_primitive: Some(primitive.to_string()), candidates })
}

/// Retrieve the clips for an already embedded command by the caption cosine alone.
pub fn retrieve_embedded(index: &Index, command: &str, query: &[f32], params: &RetrievalParams) -> Result<Retrieval, RetrieveError> {
    by_caption(index, command, params, caption_cosines(index, query, params)?)
}

/// The caption-threshold retrieval over `all` (every clip's caption cosine, best first).
fn by_caption(index: &Index, command: &str, params: &RetrievalParams, all: Vec<(usize, f32)>) -> Result<Retrieval, RetrieveError> {
    let clips = index.clips();
    let usable = |row: usize| !params.require_demonstration || has_demonstration(&clips[row]);
    let best = all.iter().find(|(row, _)| usable(*row)).map_or(f32::NEG_INFINITY, |(_, s)| *s);
    let floor = params.threshold.max(best - params.relative_margin);
    let picked: Vec<RetrievedClip> = all
        .iter()
        .filter(|(row, s)| *s >= floor && usable(*row))
        .take(params.z)
        .map(|&(row, score)| record(clips, row, score, score, None))
        .collect();
    if picked.is_empty() {
        // Distinct captions, best first: an index has many clips of one caption.
        let mut closest: Vec<(String, f32)> = Vec::new();
        for &(row, s) in &all {
            let text = clips[row].caption.clone().unwrap_or_else(|| format!("<uncaptioned clip {row}>"));
            if !closest.iter().any(|(t, _)| *t == text) {
                closest.push((text, s));
            }
            if closest.len() == 3 {
                break;
            }
        }
        return Err(RetrieveError::NoMatch { command: command.to_string(), threshold: params.threshold, closest });
    }
    let primitive = majority_primitive(&picked);
    Ok(Retrieval { command: command.to_string(), clips: picked, primitive, command_primitive: None, candidates: Vec::new() })
}

/// Embed `command` with `embedder` (the index's sentence model) and retrieve (by primitive
/// and caption, no live view).
pub fn retrieve(index: &Index, embedder: &TextEmbedder, command: &str, params: &RetrievalParams) -> Result<Retrieval, RetrieveError> {
    retrieve_with_view(index, embedder, command, params, None)
}

/// Embed `command` and retrieve, ranking the command primitive's clips by sight against
/// `live` (the live frame's patch descriptors) when given.
pub fn retrieve_with_view(index: &Index, embedder: &TextEmbedder, command: &str, params: &RetrievalParams, live: Option<&PatchSet>) -> Result<Retrieval, RetrieveError> {
    let q = embedder.embed_one(command)?;
    retrieve_embedded_with_view(index, command, &q, params, live)
}

/// Most frequent primitive (case-folded); ties go to the one that appears first (best score).
pub fn majority_primitive(clips: &[RetrievedClip]) -> Option<String> {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for p in clips.iter().filter_map(|c| c.primitive.as_deref()) {
        let p = p.trim().to_ascii_lowercase();
        match counts.iter_mut().find(|(q, _)| *q == p) {
            Some((_, n)) => *n += 1,
            None => counts.push((p, 1)),
        }
    }
    // max_by_key keeps the last maximum; iterate reversed so the first (best-scored) wins ties.
    counts.into_iter().rev().max_by_key(|(_, n)| *n).map(|(p, _)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(p: Option<&str>, score: f32) -> RetrievedClip {
        RetrievedClip { row: 0, recording: "r".into(), index: 0, caption: String::new(), primitive: p.map(Into::into), score, caption_score: score, visual: None }
    }

    #[test]
    fn majority_and_ties() {
        let c = [clip(Some("push"), 0.9), clip(Some("Grasp"), 0.8), clip(Some("grasp"), 0.7), clip(None, 0.6)];
        assert_eq!(majority_primitive(&c).as_deref(), Some("grasp"));
        let tie = [clip(Some("push"), 0.9), clip(Some("grasp"), 0.8)];
        assert_eq!(majority_primitive(&tie).as_deref(), Some("push"));
        assert_eq!(majority_primitive(&[clip(None, 1.0)]), None);
    }

    #[test]
    fn light_switch_commands_name_the_describers_press() {
        // The embedded describer captions a light switch's demos with the primitive "press"
        // ("press the small grey button"); each way of asking for it must name that primitive.
        for c in ["turn on the light", "Turn the light on", "switch on the lamp", "switch the light off please", "press the button", "turn the lights on and wait", "switch off the light"] {
            assert_eq!(command_primitive(c), Some("press"), "{c}");
        }
        // A particle that is a preposition leaves "turn" a rotation; other verbs are unaffected.
        assert_eq!(command_primitive("turn the knob on the stove"), Some("rotate"));
        assert_eq!(command_primitive("turn the dial"), Some("rotate"));
        assert_eq!(command_primitive("pick the cup up"), Some("grasp"));
        assert_eq!(command_primitive("put the phone on the table"), Some("place"));
    }

    #[test]
    fn rank_threshold_and_z() {
        let rows = [[0.0f32, 1.0], [1.0, 0.1], [1.0, 0.0], [f32::NAN, 0.0]];
        let p = RetrievalParams { z: 5, threshold: 0.9, relative_margin: 1.0, require_demonstration: false, ..Default::default() };
        let r = rank(&[1.0, 0.0], rows.iter().map(|r| &r[..]), &p);
        assert_eq!(r.iter().map(|x| x.0).collect::<Vec<_>>(), vec![2, 1]);
        assert!((r[0].1 - 1.0).abs() < 1e-6);
        let p1 = RetrievalParams { z: 1, ..p };
        assert_eq!(rank(&[1.0, 0.0], rows.iter().map(|r| &r[..]), &p1).len(), 1);
    }
}
