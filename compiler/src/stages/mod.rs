//! The stages the engine knows, by name: ingest and frame statistics, then the perception
//! stages of R+X (hands, clips, stabilise, hand3d, descriptors, captions, embeddings).
pub mod captions;
pub mod clip_summary;
pub mod clips;
pub mod descriptors;
pub mod embeddings;
pub mod frame_stats;
pub mod hand3d;
pub mod hands;
pub mod ingest;
pub mod stabilise;

use crate::stage::Stage;

static INGEST: ingest::Ingest = ingest::Ingest;
static FRAME_STATS: frame_stats::FrameStats = frame_stats::FrameStats;
static CLIPS: clips::Clips = clips::Clips;
static CLIP_SUMMARY: clip_summary::ClipSummary = clip_summary::ClipSummary;
static HANDS: hands::Hands = hands::Hands;
static DESCRIPTORS: descriptors::Descriptors = descriptors::Descriptors;
static CAPTIONS: captions::Captions = captions::Captions;
static EMBEDDINGS: embeddings::Embeddings = embeddings::Embeddings;
static STABILISE: stabilise::Stabilise = stabilise::Stabilise;
static HAND3D: hand3d::Hand3d = hand3d::Hand3d;

/// Every known stage.
pub fn all() -> Vec<&'static dyn Stage> {
    vec![&INGEST, &FRAME_STATS, &HANDS, &CLIPS, &CLIP_SUMMARY, &STABILISE, &HAND3D, &DESCRIPTORS, &CAPTIONS, &EMBEDDINGS]
}

/// The stage called `name`.
pub fn find(name: &str) -> Option<&'static dyn Stage> {
    all().into_iter().find(|s| s.name() == name)
}

pub fn names() -> Vec<&'static str> {
    all().iter().map(|s| s.name()).collect()
}
