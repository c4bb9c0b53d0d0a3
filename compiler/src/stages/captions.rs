//! `captions` (per clip): the text language retrieval searches and the interaction type the
//! executor maps to a gripper behaviour, as a [`CaptionDoc`].
//!
//! Two backends (parameter `backend`):
//! - `embedded` (default): the describer ([`describe`]): the motion primitive classified from the
//!   clip's metric hand trajectory (the `hand3d` stage's [`HandTrajectoryDoc`]) plus the colour
//!   and size of what the fingertips first touch in the first frame, e.g. "grasp and lift a small
//!   red object". Deterministic, offline, no model.
//! - `vlm`: `frames` frames of the clip, evenly spaced, shown as JPEG to an OpenAI-compatible VLM
//!   (`rpx_models::openai`; server from `RPX_VLM_URL`, key from `RPX_VLM_API_KEY`) with `prompt`,
//!   asking for the task and its interaction type as JSON. The model is the `model` parameter so
//!   that it is part of the address: answers are cached by the store per model, prompt and frames.
//!   The server URL is not: the same model name behind another URL counts as the same model.
//!
//! ```toml
//! [stages.captions]
//! inputs = ["clips", "ingest", "hand3d"]
//! params = { backend = "vlm", model = "qwen2.5-vl-7b-instruct", frames = 8 }
//! ```
pub mod describe;

use image::imageops::FilterType;
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::{ransac, PlaneEstimator, RansacParams};
use rpx_core::index::skill::{CaptionDoc, HandTrajectoryDoc, SKILL_FORMAT};
use rpx_core::recording::RgbdFrame;
use rpx_models::openai::{ChatClient, ChatConfig, ChatMessage, ContentPart};

use super::clips::ClipSpan;
use super::descriptors::{read_frames, rgb_image};
use super::ingest::FrameIndex;
use crate::stage::{Fanout, ParamKind, ParamSpec, Stage, StageContext, StageError};
use crate::store::ObjectId;
use describe::{appearance, caption, classify, contact, features, Appearance, Primitive};

pub struct Captions;

static PARAMS: &[ParamSpec] = &[
    ParamSpec { name: "backend", kind: ParamKind::Str, default: "\"embedded\"", doc: "embedded (the describer) | vlm (OpenAI-compatible server at RPX_VLM_URL)" },
    ParamSpec { name: "frames", kind: ParamKind::Int, default: "8", doc: "frames shown to the VLM, evenly spaced over the clip" },
    ParamSpec { name: "prompt", kind: ParamKind::Str, default: "\"These frames show a person's hand performing a task, in time order. What task does the hand perform, and what type of interaction is it?\"", doc: "VLM prompt" },
    ParamSpec { name: "model", kind: ParamKind::Str, default: "\"\"", doc: "VLM model name (backend = vlm; part of the address)" },
    ParamSpec { name: "max_side", kind: ParamKind::Int, default: "512", doc: "frames are downscaled to at most this many pixels a side for the VLM" },
];

/// Env variable prefix of the VLM server (`RPX_VLM_URL`, `RPX_VLM_API_KEY`, `RPX_VLM_TIMEOUT_S`).
pub const VLM_ENV: &str = "RPX_VLM";

/// "Up" in the first camera frame: the normal of the dominant plane of the first frame's depth
/// (the table), oriented towards the camera; the camera's −y when no plane is found.
pub fn up_direction(frame: &RgbdFrame) -> [f32; 3] {
    let (d, k) = (&frame.depth, &frame.intrinsics);
    let step = ((d.width.max(d.height) / 80).max(1)) as usize;
    let mut pts = Vec::new();
    for y in (0..d.height).step_by(step) {
        for x in (0..d.width).step_by(step) {
            if let Some(z) = d.metres_at(x, y) {
                let p = k.back_project(x as f64, y as f64, z as f64);
                pts.push(nalgebra::Point3::new(p[0], p[1], p[2]));
            }
        }
    }
    let fallback = [0.0, -1.0, 0.0];
    let params = RansacParams { threshold: 0.01, max_iterations: 300, min_inliers: pts.len() / 5, ..RansacParams::default() };
    match ransac(&PlaneEstimator, &pts, &params) {
        Ok(c) if pts.len() >= 50 => {
            let plane = c.model.oriented_towards(&nalgebra::Point3::origin());
            let n = plane.normal.into_inner();
            [n.x as f32, n.y as f32, n.z as f32]
        }
        _ => fallback,
    }
}

/// The embedded describer over a trajectory and the clip's first frame.
pub fn describe_clip(traj: &HandTrajectoryDoc, first: &RgbdFrame) -> (Primitive, Appearance, String) {
    let up = up_direction(first);
    let f = features(&traj.joints, up);
    let p = classify(&f);
    let k: &CameraIntrinsics = &first.intrinsics;
    let a = contact(&traj.joints, &f, Some((&first.depth, k))).map(|(_, point)| appearance(&first.color, &first.depth, k, point)).unwrap_or_default();
    let text = caption(p, &a);
    (p, a, text)
}

/// Evenly spaced frame indices over `first..=last`, `n` of them (fewer if the clip is shorter).
pub fn spread(first: u64, last: u64, n: usize) -> Vec<u64> {
    let len = last.saturating_sub(first) + 1;
    let n = (n as u64).clamp(1, len);
    let mut v: Vec<u64> = (0..n).map(|i| if n == 1 { first } else { first + i * (len - 1) / (n - 1) }).collect();
    v.dedup();
    v
}

/// The caption a VLM's answer gives: the JSON object it was asked for, or failing that its text
/// with the first interaction word it mentions.
pub fn parse_vlm_answer(answer: &str) -> (String, Option<String>) {
    let json = answer.find('{').and_then(|a| answer.rfind('}').map(|b| (a, b))).and_then(|(a, b)| serde_json::from_str::<serde_json::Value>(&answer[a..=b]).ok());
    if let Some(v) = json {
        if let Some(task) = v.get("task").and_then(|t| t.as_str()).filter(|t| !t.trim().is_empty()) {
            let primitive = v.get("interaction").and_then(|t| t.as_str()).map(|s| s.trim().to_lowercase()).and_then(|s| Primitive::ALL.into_iter().find(|p| s.contains(p.as_str()))).map(|p| p.as_str().to_string());
            return (task.trim().to_string(), primitive);
        }
    }
    let lower = answer.to_lowercase();
    let primitive = Primitive::ALL.into_iter().filter_map(|p| lower.find(p.as_str()).map(|i| (i, p))).min_by_key(|(i, _)| *i).map(|(_, p)| p.as_str().to_string());
    (answer.trim().to_string(), primitive)
}

fn vlm_caption(ctx: &StageContext<'_>, span: &ClipSpan, idx: &FrameIndex) -> Result<CaptionDoc, StageError> {
    let model = ctx.str("model")?.to_string();
    if model.is_empty() {
        return Err(StageError::failed("stages.captions: backend = \"vlm\" needs params.model (the VLM's model name; it is part of the address, so cached captions are per model)"));
    }
    let config = ChatConfig::from_env_with_model(VLM_ENV, Some(&model)).map_err(|e| StageError::failed(format!("stages.captions (backend = \"vlm\"): {e}")))?;
    let client = ChatClient::new(config).map_err(|e| StageError::failed(e.to_string()))?;
    let n = ctx.i64("frames")?;
    let max_side = ctx.i64("max_side")?;
    if n < 1 || max_side < 16 {
        return Err(StageError::failed(format!("stages.captions: frames ({n}) must be >= 1 and max_side ({max_side}) >= 16")));
    }
    let wanted = spread(span.first_frame, span.last_frame, n as usize);
    let frames = read_frames(ctx.recording_path(), &ctx.recording.name, idx, &wanted)?;
    let kinds = Primitive::ALL.map(|p| p.as_str()).join("|");
    let mut parts = vec![ContentPart::text(format!(
        "{}\nAnswer only with JSON: {{\"task\": \"<the task as a short imperative sentence, e.g. pick up the red can>\", \"interaction\": \"<one of {kinds}>\"}}",
        ctx.str("prompt")?
    ))];
    for f in &frames {
        let mut img = rgb_image(f)?;
        let side = img.width().max(img.height());
        if side > max_side as u32 {
            let s = max_side as f32 / side as f32;
            img = image::imageops::resize(&img, ((img.width() as f32 * s).round() as u32).max(1), ((img.height() as f32 * s).round() as u32).max(1), FilterType::Triangle);
        }
        parts.push(ContentPart::jpeg(&img, 85).map_err(|e| StageError::failed(e.to_string()))?);
    }
    let reply = client
        .complete(&[ChatMessage::system("You watch first-person videos of hands manipulating objects and name the task."), ChatMessage::user(parts)])
        .map_err(|e| StageError::failed(format!("{}: clip {}: {e}", ctx.recording.name, span.index)))?;
    let (text, primitive) = parse_vlm_answer(&reply.text);
    if text.is_empty() {
        return Err(StageError::failed(format!("{}: clip {}: the VLM answered an empty caption", ctx.recording.name, span.index)));
    }
    Ok(CaptionDoc { format: SKILL_FORMAT, text, primitive, backend: format!("vlm:{model}") })
}

impl Stage for Captions {
    fn name(&self) -> &'static str {
        "captions"
    }
    fn version(&self) -> u32 {
        // 2: a grip counts only when the hand is still; pointing before back-and-forth.
        // 3: turns counted along the table plane; no rotate without a grip.
        // 4: a grip needs the fingers to curl, not straighten (a pointing hand relaxing after a
        //    press is no grasp); swing only while the held hand rises; a grip may be let go
        //    before the clip ends; pointing judged where the hand dwells.
        // 5: turns counted along the palm's plane (a door pushed and drawn back is no wipe).
        // 6: a wipe needs four turns (describe::WIPE_TURNS), not three.
        6
    }
    fn doc(&self) -> &'static str {
        "a caption and interaction type of each clip (the embedded describer, or a VLM over OpenAI-compatible HTTP)"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["clips", "frame_index", "hand_trajectory"]
    }
    fn output(&self) -> &'static str {
        "caption"
    }
    fn fanout(&self) -> Fanout {
        Fanout::PerClip
    }
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError> {
        let span: ClipSpan = ctx.json_input(0)?;
        let idx: FrameIndex = ctx.json_input(1)?;
        let doc = match ctx.str("backend")? {
            "embedded" => {
                let bytes = ctx.read_input(2)?;
                let traj = HandTrajectoryDoc::from_bytes(&bytes, &ctx.inputs[2].to_string()).map_err(|e| StageError::failed(e.to_string()))?;
                if traj.clip != ctx.inputs[0] {
                    return Err(StageError::failed(format!("{}: clip {}: the hand trajectory {} belongs to clip {}, not {} (check stages.captions.inputs)", ctx.recording.name, span.index, ctx.inputs[2], traj.clip, ctx.inputs[0])));
                }
                if traj.joints.is_empty() {
                    return Err(StageError::failed(format!("{}: clip {}: the hand trajectory {} has no frames", ctx.recording.name, span.index, ctx.inputs[2])));
                }
                let first = read_frames(ctx.recording_path(), &ctx.recording.name, &idx, &[span.first_frame])?.into_iter().next().ok_or_else(|| StageError::failed("first frame missing"))?;
                let (p, _, text) = describe_clip(&traj, &first);
                CaptionDoc { format: SKILL_FORMAT, text, primitive: Some(p.as_str().to_string()), backend: "embedded".into() }
            }
            "vlm" => vlm_caption(ctx, &span, &idx)?,
            other => return Err(StageError::failed(format!("stages.captions.params.backend = {other:?}: expected \"embedded\" or \"vlm\""))),
        };
        Ok(ctx.store.put(&doc.to_bytes())?)
    }
}
