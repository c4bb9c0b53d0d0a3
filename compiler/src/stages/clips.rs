//! `clips`: split a recording into clips where a per-frame signal is active (e.g. the device's
//! hand tracking sees a hand, or valid depth is above a fraction). Gaps shorter than `max_gap_s`
//! are merged, clips shorter than `min_clip_s` dropped. Each clip is its own object (so per-clip
//! stages downstream are addressed by the clip, not by the whole list) and a list object names
//! them in order.
//!
//! Hand trackers report a hand only once enough of it is in view (a headset's tracking wants
//! most joints visible, and takes a moment to lock on; a palm detector wants the palm), so the
//! raw runs start after the hand has entered the image and end before it has left. With
//! `extend_max_s > 0` and the `hands` stage as input, a clip whose hand is at the image border at
//! its first (last) report — entering (leaving) the view — is extended while the hand, moved on
//! at the image velocity fitted to its first (last) `extend_fit_s` of reports, would still have
//! a landmark inside the image: up to `extend_max_s`, never into a neighbouring clip
//! ([`extend_runs`]). A hand that is lost in the middle of the image is not extended (the
//! tracker's "no hand" there is evidence). What a user means by "the frames with a hand" is then
//! what the clip holds, hand entering and leaving included.
//!
//! ```
//! use rpx_compiler::stages::clips::{extend_runs, split};
//! // 10 fps; the hand is reported in frames 5..=8, moving 20 px per frame to the right, its
//! // landmarks from x = 0 to 40 px at frame 5 in a 100 px wide image.
//! let ts: Vec<u64> = (0..20).map(|i| i * 100_000_000).collect();
//! let active: Vec<bool> = (0..20).map(|i| (5..=8).contains(&i)).collect();
//! let hands: Vec<Vec<Vec<[f32; 2]>>> = (0..20)
//!     .map(|i| if active[i] { vec![(0..5).map(|j| [10.0 * j as f32 + 20.0 * (i as f32 - 5.0), 50.0]).collect()] } else { vec![] })
//!     .collect();
//! let runs = split(&active, &ts, 0, 0);
//! assert_eq!(runs, vec![(5, 8)]);
//! // Backwards, the rightmost landmark (40 px at frame 5) is last in the image at frame 3;
//! // forwards, the leftmost (60 px at frame 8) is last in it at frame 9.
//! assert_eq!(extend_runs(&runs, &ts, &hands, [100, 100], 1_000_000_000, 300_000_000, 20.0), vec![(3, 9)]);
//! ```
use serde::{Deserialize, Serialize};

use super::frame_stats::FrameSignals;
use super::hands::landmarks_input;
use crate::stage::{ParamKind, ParamSpec, Stage, StageContext, StageError};
use crate::store::ObjectId;

pub struct Clips;

/// One clip's object.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClipSpan {
    /// BLAKE3 of the recording file.
    pub source: ObjectId,
    pub index: u32,
    pub start_ns: u64,
    pub end_ns: u64,
    pub first_frame: u64,
    pub last_frame: u64,
    pub signal: String,
}

/// The `clips` artifact: the clips of a recording in time order.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClipList {
    pub clips: Vec<ClipEntry>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ClipEntry {
    pub id: ObjectId,
    pub span: ClipSpan,
}

static PARAMS: &[ParamSpec] = &[
    ParamSpec { name: "signal", kind: ParamKind::Str, default: "\"device_hands\"", doc: "column of the frame signals to split on" },
    ParamSpec { name: "threshold", kind: ParamKind::Float, default: "0.5", doc: "a frame is active when the signal is above (or below) this" },
    ParamSpec { name: "above", kind: ParamKind::Bool, default: "true", doc: "active when above the threshold (false: below)" },
    ParamSpec { name: "max_gap_s", kind: ParamKind::Float, default: "0.3", doc: "inactive gaps up to this long are merged into the clip" },
    ParamSpec { name: "min_clip_s", kind: ParamKind::Float, default: "0.5", doc: "shorter clips are dropped" },
    ParamSpec { name: "extend_max_s", kind: ParamKind::Float, default: "0.0", doc: "extend each clip at both ends while the hand, extrapolated at its fitted image velocity, would still be in view, by at most this long (0: off; needs the hands stage as input)" },
    ParamSpec { name: "extend_fit_s", kind: ParamKind::Float, default: "0.3", doc: "the hand's image velocity at a clip end is fitted to the reports within this long of it" },
    ParamSpec { name: "extend_min_speed_px_s", kind: ParamKind::Float, default: "20.0", doc: "a hand slower than this (mean landmark speed, pixels/s) at a clip end is not entering or leaving: no extension there" },
];

/// Frame ranges (inclusive) of active runs, gaps ≤ `max_gap_ns` merged, runs < `min_len_ns` dropped.
pub fn split(active: &[bool], ts: &[u64], max_gap_ns: u64, min_len_ns: u64) -> Vec<(usize, usize)> {
    let mut runs = merged_runs(active, ts, max_gap_ns);
    runs.retain(|&(a, b)| ts[b].saturating_sub(ts[a]) >= min_len_ns);
    runs
}

/// Active runs with gaps ≤ `max_gap_ns` merged (none dropped).
fn merged_runs(active: &[bool], ts: &[u64], max_gap_ns: u64) -> Vec<(usize, usize)> {
    let n = active.len().min(ts.len());
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for i in (0..n).filter(|&i| active[i]) {
        match runs.last_mut() {
            Some(last) if last.1 + 1 == i => last.1 = i,
            _ => runs.push((i, i)),
        }
    }
    merge_close(&runs, ts, max_gap_ns)
}

/// `runs` (inclusive, in order) with each gap of at most `max_gap_ns` (last frame of one to the
/// first of the next) merged: the active runs, and again after [`extend_runs`], which can bring
/// two runs that close.
pub fn merge_close(runs: &[(usize, usize)], ts: &[u64], max_gap_ns: u64) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = Vec::with_capacity(runs.len());
    for &(a, b) in runs {
        match out.last_mut() {
            Some(l) if ts.get(a).zip(ts.get(l.1)).is_some_and(|(ta, tl)| ta.saturating_sub(*tl) <= max_gap_ns) => l.1 = l.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// Per-landmark least-squares position at `t0` and velocity (pixels per ns) over the frames
/// `frames` (each with its first hand's landmarks); `None` with fewer than two frames or hands
/// of different landmark counts.
fn fit_motion(frames: &[(u64, &[[f32; 2]])], t0: u64) -> Option<Vec<([f64; 2], [f64; 2])>> {
    let n = frames.first()?.1.len();
    if frames.len() < 2 || n == 0 || frames.iter().any(|f| f.1.len() != n) {
        return None;
    }
    let dt: Vec<f64> = frames.iter().map(|f| f.0 as f64 - t0 as f64).collect();
    let mt = dt.iter().sum::<f64>() / dt.len() as f64;
    let stt: f64 = dt.iter().map(|d| (d - mt) * (d - mt)).sum();
    if !(stt > 0.0) {
        return None;
    }
    Some(
        (0..n)
            .map(|j| {
                let mut out = ([0.0; 2], [0.0; 2]);
                for c in 0..2 {
                    let m = frames.iter().map(|f| f.1[j][c] as f64).sum::<f64>() / frames.len() as f64;
                    let v = frames.iter().zip(&dt).map(|(f, d)| (d - mt) * (f.1[j][c] as f64 - m)).sum::<f64>() / stt;
                    // The line's value at t0 (dt = 0).
                    out.0[c] = m - v * mt;
                    out.1[c] = v;
                }
                out
            })
            .collect(),
    )
}

/// Landmarks this close to the image border (pixels) or beyond count as at the border.
pub const BORDER_PX: f64 = 5.0;

/// `runs` (inclusive frame ranges, in order) extended at each end where the hand is at the image
/// border (a landmark within [`BORDER_PX`] of it or outside) and moving (its landmarks' mean
/// fitted speed at least `min_speed_px_s`), while the hand, moved on from that
/// end at the image velocity fitted to the reports within `fit_ns` of it, would still have a
/// landmark inside the `size` image — at most `max_ns` further, and never into the previous or
/// next run. `hands[i]` is frame `i`'s hands (2D landmarks; the first hand is followed). Runs
/// that come to touch are merged.
pub fn extend_runs(runs: &[(usize, usize)], ts: &[u64], hands: &[Vec<Vec<[f32; 2]>>], size: [u32; 2], max_ns: u64, fit_ns: u64, min_speed_px_s: f64) -> Vec<(usize, usize)> {
    let n = ts.len().min(hands.len());
    let inside = |p: [f64; 2]| p[0] >= 0.0 && p[1] >= 0.0 && p[0] <= size[0] as f64 - 1.0 && p[1] <= size[1] as f64 - 1.0;
    let reports = |a: usize, b: usize| -> Vec<(u64, &[[f32; 2]])> { (a..=b).filter_map(|i| hands[i].first().map(|h| (ts[i], h.as_slice()))).collect() };
    let mut out: Vec<(usize, usize)> = Vec::with_capacity(runs.len());
    for (r, &(a, b)) in runs.iter().enumerate() {
        if a > b || b >= n {
            out.push((a, b));
            continue;
        }
        let lo = out.last().map_or(0, |l| l.1 + 1);
        let hi = runs.get(r + 1).map_or(n - 1, |nx| nx.0.saturating_sub(1));
        let visible_at = |motion: &[([f64; 2], [f64; 2])], t0: u64, t: u64| {
            let d = t as f64 - t0 as f64;
            motion.iter().any(|(p, v)| inside([p[0] + v[0] * d, p[1] + v[1] * d]))
        };
        // At the border and moving: a still hand at the border (a hand resting at the image
        // edge, a photo) is not entering or leaving.
        let at_border = |motion: &[([f64; 2], [f64; 2])]| {
            let speed = motion.iter().map(|(_, v)| (v[0] * v[0] + v[1] * v[1]).sqrt()).sum::<f64>() / motion.len().max(1) as f64 * 1e9;
            speed >= min_speed_px_s && motion.iter().any(|(p, _)| p[0] < BORDER_PX || p[1] < BORDER_PX || p[0] > size[0] as f64 - 1.0 - BORDER_PX || p[1] > size[1] as f64 - 1.0 - BORDER_PX)
        };
        // Backwards from the first report.
        let mut start = a;
        let head: Vec<_> = reports(a, b).into_iter().filter(|f| f.0.saturating_sub(ts[a]) <= fit_ns).collect();
        if let Some(m) = fit_motion(&head, ts[a]).filter(|m| at_border(m)) {
            while start > lo && ts[a] - ts[start - 1] <= max_ns && visible_at(&m, ts[a], ts[start - 1]) {
                start -= 1;
            }
        }
        let mut end = b;
        let tail: Vec<_> = reports(a, b).into_iter().filter(|f| ts[b].saturating_sub(f.0) <= fit_ns).collect();
        if let Some(m) = fit_motion(&tail, ts[b]).filter(|m| at_border(m)) {
            while end < hi && ts[end + 1] - ts[b] <= max_ns && visible_at(&m, ts[b], ts[end + 1]) {
                end += 1;
            }
        }
        match out.last_mut() {
            Some(l) if start <= l.1 + 1 => l.1 = end,
            _ => out.push((start, end)),
        }
    }
    out
}

impl Stage for Clips {
    fn name(&self) -> &'static str {
        "clips"
    }
    fn version(&self) -> u32 {
        // 2: clips extended to where the hand enters and leaves the view (`extend_max_s`).
        // 3: extended clips that come within `max_gap_s` of each other are merged.
        3
    }
    fn doc(&self) -> &'static str {
        "split a recording into clips on a per-frame signal"
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["frame_signals"]
    }
    fn output(&self) -> &'static str {
        "clips"
    }
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError> {
        let sig: FrameSignals = ctx.json_input(0)?;
        let name = ctx.str("signal")?.to_string();
        let col = sig.columns.get(&name).ok_or_else(|| {
            StageError::failed(format!("{}: no frame signal `{name}` (have: {})", ctx.recording.name, sig.columns.keys().cloned().collect::<Vec<_>>().join(", ")))
        })?;
        let (thr, above) = (ctx.f64("threshold")?, ctx.bool("above")?);
        let active: Vec<bool> = col.iter().map(|&v| if above { v > thr } else { v < thr }).collect();
        let ns = |s: f64| (s.max(0.0) * 1e9) as u64;
        let ts = &sig.timestamps_ns;
        let (max_gap, min_len) = (ns(ctx.f64("max_gap_s")?), ns(ctx.f64("min_clip_s")?));
        let extend_max = ns(ctx.f64("extend_max_s")?);
        let mut runs = merged_runs(&active, ts, max_gap);
        if extend_max > 0 {
            // The hand landmarks the signal came from (the `hands` stage names them).
            let named = serde_json::from_slice::<serde_json::Value>(&ctx.read_input(0)?).ok().is_some_and(|v| v.get("landmarks").is_some());
            if !named {
                return Err(StageError::failed(format!("{}: stages.clips: extend_max_s > 0 needs the `hands` stage as input (its landmarks say where the hand is); set extend_max_s = 0 for other signals", ctx.recording.name)));
            }
            let doc = landmarks_input(ctx, 0)?;
            let size = doc.image_size.ok_or_else(|| StageError::failed(format!("{}: stages.clips: the hand landmarks record no image size (rebuild the `hands` stage)", ctx.recording.name)))?;
            let hands: Vec<Vec<Vec<[f32; 2]>>> = doc.frames.iter().map(|f| f.iter().map(|h| h.image_landmarks.iter().map(|l| [l[0], l[1]]).collect()).collect()).collect();
            runs = extend_runs(&runs, ts, &hands, size, extend_max, ns(ctx.f64("extend_fit_s")?), ctx.f64("extend_min_speed_px_s")?);
            // A hand that left the view and came back within max_gap_s is one clip, as a
            // dropout of that length is.
            runs = merge_close(&runs, ts, max_gap);
        }
        runs.retain(|&(a, b)| ts[b].saturating_sub(ts[a]) >= min_len);
        let mut list = ClipList { clips: Vec::with_capacity(runs.len()) };
        for (i, (a, b)) in runs.into_iter().enumerate() {
            let span = ClipSpan { source: ctx.recording.source, index: i as u32, start_ns: sig.timestamps_ns[a], end_ns: sig.timestamps_ns[b], first_frame: a as u64, last_frame: b as u64, signal: name.clone() };
            let id = ctx.put_json(&span)?;
            ctx.add_output(id);
            list.clips.push(ClipEntry { id, span });
        }
        ctx.put_json(&list)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn merges_short_gaps_and_drops_short_clips() {
        let ts: Vec<u64> = (0..12).map(|i| i * 100).collect();
        let a = [true, true, false, true, true, false, false, false, true, false, false, false];
        assert_eq!(split(&a, &ts, 200, 0), vec![(0, 4), (8, 8)]);
        assert_eq!(split(&a, &ts, 200, 100), vec![(0, 4)]);
        assert_eq!(split(&a, &ts, 50, 100), vec![(0, 1), (3, 4)]);
    }

    #[test]
    fn extended_runs_that_come_within_the_gap_merge() {
        let ts: Vec<u64> = (0..10).map(|i| i * 100).collect();
        assert_eq!(merge_close(&[(0, 2), (4, 5), (8, 9)], &ts, 200), vec![(0, 5), (8, 9)]);
        assert_eq!(merge_close(&[(0, 2), (4, 5), (8, 9)], &ts, 100), vec![(0, 2), (4, 5), (8, 9)]);
        assert_eq!(merge_close(&[], &ts, 100), vec![]);
    }

    #[test]
    fn extension_covers_hands_crossing_the_border_only() {
        // 10 fps, a 100 px image; each hand is two landmarks.
        let ts: Vec<u64> = (0..40).map(|i| i * 100_000_000).collect();
        let mut hands: Vec<Vec<Vec<[f32; 2]>>> = vec![vec![]; 40];
        let at = |x: f32| vec![vec![[x, 30.0f32], [x + 20.0, 40.0]]];
        for i in 10..=14 {
            hands[i] = at(10.0 * (i as f32 - 10.0)); // entering from the left: 0..20 px at frame 10
        }
        for i in 16..=18 {
            hands[i] = at(10.0 * (i as f32 - 16.0) - 10.0); // entering again: −10..10 px at 16
        }
        for i in 19..=22 {
            hands[i] = at(10.0 * (i as f32 - 22.0) + 80.0); // leaving on the right: 80..100 px at 22
        }
        for i in 30..=33 {
            hands[i] = at(40.0); // still, in the middle: lost there, not extended
        }
        hands[36] = at(0.0); // one report: no velocity, no extension
        for i in 38..=39 {
            hands[i] = at(0.5 * (i as f32 - 38.0)); // at the border, 5 px/s: resting there
        }
        let s = |runs: &[(usize, usize)], max_ns: u64| extend_runs(runs, &ts, &hands, [100, 100], max_ns, 300_000_000, 20.0);
        // Back to frame 8 (its right landmark at 0 px); forwards it is in the middle: no change.
        assert_eq!(s(&[(10, 14)], 1_000_000_000), vec![(8, 14)]);
        // On to frame 23 (its left landmark at 90 px; 100 px at frame 24 is outside).
        assert_eq!(s(&[(19, 22)], 1_000_000_000), vec![(19, 23)]);
        let runs = [(10, 14), (19, 22), (30, 33), (36, 36)];
        assert_eq!(s(&runs, 1_000_000_000), vec![(8, 14), (19, 23), (30, 33), (36, 36)]);
        assert_eq!(s(&[(10, 14)], 100_000_000), vec![(9, 14)], "at most 0.1 s");
        // The second run reaches back to the frame after the first: they touch and merge.
        assert_eq!(s(&[(10, 14), (16, 18)], 1_000_000_000), vec![(8, 18)]);
        assert_eq!(s(&runs, 0), runs.to_vec(), "off");
        assert_eq!(s(&[(38, 39)], 1_000_000_000), vec![(38, 39)], "still at the border");
    }

    proptest! {
        #[test]
        fn clips_are_ordered_disjoint_active_and_long_enough(active in proptest::collection::vec(any::<bool>(), 0..200), gap in 0u64..500, min in 0u64..500) {
            let ts: Vec<u64> = (0..active.len() as u64).map(|i| i * 33).collect();
            let runs = split(&active, &ts, gap, min);
            for w in runs.windows(2) {
                prop_assert!(w[0].1 < w[1].0);
                prop_assert!(ts[w[1].0] - ts[w[0].1] > gap);
            }
            for &(a, b) in &runs {
                prop_assert!(active[a] && active[b]);
                prop_assert!(ts[b] - ts[a] >= min);
            }
            // Every active frame outside the clips belongs to a dropped short run.
            if min == 0 {
                for (i, &x) in active.iter().enumerate() {
                    if x { prop_assert!(runs.iter().any(|&(a, b)| a <= i && i <= b)); }
                }
            }
        }
    }
}
