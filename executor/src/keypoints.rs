//! Visual 3D keypoints common to the retrieved clips' first frames, and their matches in the live
//! RGB-D frame (the paper's Λ ∈ R^{Z×K×3} and K_live).
//!
//! Written by hand because it is the paper's contribution (after Amir et al.'s best-buddies
//! correspondences, FACTS.md); nalgebra does the similarity matrices (its f32 GEMM).
//!
//! 1. **Best buddies** between the first clip (the reference) and every other clip: cosine
//!    similarity of all patch pairs; patch `i` of the reference and `j` of the other clip are
//!    buddies when each is the other's nearest neighbour (`nn2[nn1[i]] == i`) and their cosine is
//!    at least `min_buddy_similarity`.
//! 2. **Focus** (optional): only reference patches near the reference clip's demonstrated hand
//!    are candidates. Amir et al. restrict to salient (foreground) patches with the ViT's CLS
//!    attention, which the shipped DINOv2 export does not expose; where the background is the
//!    same in every clip (a fixed camera, the simulated scenes) the most consistent patches are
//!    background, so the hand's neighbourhood — what it acts on — stands in for saliency.
//! 3. **Support**: the fraction of the other clips in which a reference patch has a buddy. The
//!    candidates are the patches with a valid 3D point and support at least the strictest level
//!    (≥ `min_support`, default ½: "in most other clips") that still leaves K of them; if fewer
//!    than K reach `min_support`, the K best-supported valid patches are taken.
//! 4. **k-means** (k-means++ seeding, seeded, Lloyd iterations) into K clusters on the
//!    L2-normalised concatenation of the reference descriptor and the mean of its buddies'
//!    descriptors (Amir et al. cluster the concatenation of both descriptors of a pair).
//! 5. **One representative per cluster**: the most consistent member (highest support, then
//!    highest mean buddy similarity). Amir et al. rank by the ViT's CLS-attention saliency; the
//!    shipped DINOv2 export exposes no attention map, so consistency across clips stands in.
//! 6. **Λ**: in every clip, the nearest neighbour of each keypoint descriptor and the 3D point of
//!    that patch from the clip's descriptors document (`None` where its depth was invalid).
//! 7. **Live**: the nearest live patch of each keypoint descriptor, lifted with the live depth;
//!    a match is rejected where the depth is invalid or the cosine is below `min_similarity`, and
//!    its weight is the cosine, halved when the match is not mutual (the live patch's nearest
//!    reference patch is another one).
//!
//! ```
//! use rpx_executor::keypoints::{common_keypoints, KeypointParams, PatchSet};
//! use nalgebra::Point3;
//! // Two "images" of four patches: the second holds the first's patches 0, 1, 3 shuffled.
//! let a = PatchSet::from_rows(4, 3, vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, -1.0, -1.0, 0.0, 0.0, 1.0], vec![Some(Point3::origin()); 4]).unwrap();
//! let b = PatchSet::from_rows(4, 3, vec![0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, -1.0, 0.0, 1.0, 0.0], (0..4).map(|i| Some(Point3::new(i as f64, 0.0, 1.0))).collect()).unwrap();
//! let k = common_keypoints(&[a, b], &KeypointParams { k: 3, ..Default::default() }).unwrap();
//! let mut found = k.reference.clone();
//! found.sort();
//! assert_eq!(found, vec![0, 1, 3]); // the three shared patches
//! assert_eq!(k.per_clip[1].points[k.reference.iter().position(|&p| p == 3).unwrap()], Some(Point3::new(0.0, 0.0, 1.0)));
//! ```

use nalgebra::{DMatrix, Point3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rpx_core::camera::CameraIntrinsics;
use rpx_core::hand::{HandJoint, HandPose, NUM_JOINTS};
use rpx_core::index::skill::FirstFrameDescriptorsDoc;
use rpx_models::dino::{PatchDescriptors, PatchGrid, PatchView};
use serde::Serialize;

/// Keypoint settings.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointParams {
    /// Number of keypoints K (KAT found 10–20 best; Amir et al. use 10 pairs).
    pub k: usize,
    /// Fraction of the other clips in which a reference patch must have a best buddy.
    pub min_support: f32,
    /// A best buddy counts only with at least this cosine: mutual nearest neighbours between
    /// unrelated patches (two images' background) are common but dissimilar.
    pub min_buddy_similarity: f32,
    /// Lloyd iterations of k-means.
    pub kmeans_iterations: usize,
    /// Seed of the k-means++ initialisation.
    pub seed: u64,
    /// Live matches with a lower cosine are rejected.
    pub min_similarity: f32,
    /// With a focus (the reference clip's demonstrated hand), only patches whose 3D point lies
    /// this close to it are candidates, metres.
    pub focus_radius: f64,
}

impl Default for KeypointParams {
    fn default() -> Self {
        Self { k: 16, min_support: 0.5, min_buddy_similarity: 0.5, kmeans_iterations: 50, seed: 0, min_similarity: 0.2, focus_radius: 0.12 }
    }
}

/// Why keypoints could not be found.
#[derive(Debug, thiserror::Error)]
pub enum KeypointError {
    #[error("{what}: {rows} descriptor values do not make {patches} patches of dimension {dim}, or {points} points for {patches} patches")]
    Shape { what: String, rows: usize, patches: usize, dim: usize, points: usize },
    #[error("{what}: descriptors: {msg}")]
    Descriptors { what: String, msg: String },
    #[error("clip {clip}: descriptors have {found} (layer {found_layer:?}, grid {found_grid}); the first clip has {expected} (layer {expected_layer:?}, grid {expected_grid}); the index mixes descriptor models")]
    Mismatch { clip: usize, found: usize, found_layer: String, found_grid: String, expected: usize, expected_layer: String, expected_grid: String },
    #[error("no clips to find keypoints in")]
    NoClips,
    #[error("K = {0}: ask for at least 3 keypoints (a rigid fit needs 3)")]
    TooFewRequested(usize),
    #[error("the first clip has only {valid} patches with a valid 3D point; {needed} keypoints need that many")]
    TooFewValid { valid: usize, needed: usize },
}

/// The unit-length patch descriptors of one image with the 3D point under each patch centre.
#[derive(Debug, Clone)]
pub struct PatchSet {
    pub grid: Option<PatchGrid>,
    pub layer: String,
    dim: usize,
    /// Row-major, unit rows (zero rows stay zero).
    data: Vec<f32>,
    /// Per patch, in the image's camera frame (metres); `None` where depth is invalid.
    pub points: Vec<Option<Point3<f64>>>,
}

fn normalise_rows(data: &mut [f32], dim: usize) {
    for r in data.chunks_exact_mut(dim) {
        let n = r.iter().map(|v| v * v).sum::<f32>().sqrt();
        if n > 0.0 && n.is_finite() {
            r.iter_mut().for_each(|v| *v /= n);
        } else {
            r.iter_mut().for_each(|v| *v = 0.0);
        }
    }
}

impl PatchSet {
    /// From raw rows (`patches × dim`, normalised here) and per-patch points.
    pub fn from_rows(patches: usize, dim: usize, mut data: Vec<f32>, points: Vec<Option<Point3<f64>>>) -> Result<Self, KeypointError> {
        if dim == 0 || data.len() != patches * dim || points.len() != patches {
            return Err(KeypointError::Shape { what: "patch set".into(), rows: data.len(), patches, dim, points: points.len() });
        }
        normalise_rows(&mut data, dim);
        Ok(Self { grid: None, layer: String::new(), dim, data, points })
    }

    /// From live descriptors and the points under their patch centres.
    pub fn from_descriptors(d: PatchDescriptors, points: Vec<Option<Point3<f64>>>) -> Result<Self, KeypointError> {
        let mut s = Self::from_rows(d.len(), d.dim, d.data, points)?;
        s.grid = Some(d.grid);
        s.layer = d.layer;
        Ok(s)
    }

    /// From an index document and the bytes of its descriptor object; `what` names it in errors.
    pub fn from_document(doc: &FirstFrameDescriptorsDoc, object: &[u8], what: &str) -> Result<Self, KeypointError> {
        let view = PatchView::parse(object).map_err(|e| KeypointError::Descriptors { what: what.into(), msg: e.to_string() })?;
        let mut data = vec![0.0f32; view.len() * view.dim];
        for (i, row) in data.chunks_exact_mut(view.dim.max(1)).enumerate().take(view.len()) {
            view.row_into(i, row);
        }
        let points = doc.points.iter().map(|p| p.and_then(|[x, y, z]| finite_point(x, y, z))).collect();
        let mut s = Self::from_rows(view.len(), view.dim, data, points).map_err(|e| match e {
            KeypointError::Shape { rows, patches, dim, points, .. } => KeypointError::Shape { what: what.into(), rows, patches, dim, points },
            other => other,
        })?;
        s.grid = Some(view.grid);
        s.layer = view.layer.to_string();
        Ok(s)
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Unit descriptor of patch `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
    fn matrix(&self) -> DMatrix<f32> {
        DMatrix::from_row_slice(self.len(), self.dim, &self.data)
    }
    fn describe(&self) -> String {
        self.grid.map(|g| format!("{}×{}", g.grid_w, g.grid_h)).unwrap_or_else(|| format!("{} patches", self.len()))
    }

    /// Forget the 3D points of the patches that show the person's `hand` or forearm (same camera
    /// frame as the points), so no keypoint lands on them: the hand is in a different place in
    /// every clip's first frame and absent from the live frame. Returns how many were masked.
    pub fn mask_hand(&mut self, hand: &HandPose) -> usize {
        let region = HandRegion::new(hand);
        let mut masked = 0;
        for p in self.points.iter_mut() {
            if p.is_some_and(|q| region.contains(&q)) {
                *p = None;
                masked += 1;
            }
        }
        masked
    }
}

/// The space a hand and its forearm take up: a ball around every joint and a capsule from the
/// wrist back along the forearm (the forearm has no joints of its own in MediaPipe's 21).
struct HandRegion {
    joints: [Point3<f64>; NUM_JOINTS],
    wrist: Point3<f64>,
    elbow: Point3<f64>,
}

impl HandRegion {
    /// Around each joint: the finger's half thickness and the depth's patch-level blur.
    const JOINT_RADIUS: f64 = 0.035;
    const FOREARM_RADIUS: f64 = 0.05;
    const FOREARM_LENGTH: f64 = 0.30;

    fn new(hand: &HandPose) -> Self {
        let joints = HandJoint::ALL.map(|j| hand.point(j));
        let wrist = hand.point(HandJoint::Wrist);
        let back = (wrist - hand.point(HandJoint::MiddleMcp)).try_normalize(1e-9).unwrap_or_else(nalgebra::Vector3::zeros);
        Self { joints, wrist, elbow: wrist + back * Self::FOREARM_LENGTH }
    }

    fn contains(&self, p: &Point3<f64>) -> bool {
        let axis = self.elbow - self.wrist;
        let t = if axis.norm_squared() > 0.0 { ((p - self.wrist).dot(&axis) / axis.norm_squared()).clamp(0.0, 1.0) } else { 0.0 };
        (p - (self.wrist + axis * t)).norm() < Self::FOREARM_RADIUS || self.joints.iter().any(|j| (p - j).norm() < Self::JOINT_RADIUS)
    }
}

fn finite_point(x: f32, y: f32, z: f32) -> Option<Point3<f64>> {
    (x.is_finite() && y.is_finite() && z.is_finite() && z > 0.0).then(|| Point3::new(x as f64, y as f64, z as f64))
}

/// The 3D point under each patch centre of `grid`: the median of the valid depths in a 3×3
/// pixel window (robust at object edges) back-projected with `intrinsics`. Depth values that are
/// zero, non-finite or beyond `max_depth_m` are invalid.
pub fn patch_points(grid: &PatchGrid, depth_m: &[f32], intrinsics: &CameraIntrinsics, max_depth_m: f32) -> Vec<Option<Point3<f64>>> {
    let (w, h) = (intrinsics.width as i64, intrinsics.height as i64);
    (0..grid.len())
        .map(|idx| {
            let (x, y) = grid.patch_center_px(idx)?;
            let z = depth_median(depth_m, w, h, x, y, max_depth_m)?;
            let [px, py, pz] = intrinsics.back_project(x as f64, y as f64, z as f64);
            Some(Point3::new(px, py, pz))
        })
        .collect()
}

/// Median valid depth in the 3×3 window around pixel (x, y).
pub fn depth_median(depth_m: &[f32], w: i64, h: i64, x: f32, y: f32, max_depth_m: f32) -> Option<f32> {
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    let mut v: Vec<f32> = Vec::with_capacity(9);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (px, py) = (cx + dx, cy + dy);
            if px < 0 || py < 0 || px >= w || py >= h {
                continue;
            }
            let d = *depth_m.get((py * w + px) as usize)?;
            if d.is_finite() && d > 0.0 && d <= max_depth_m {
                v.push(d);
            }
        }
    }
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    Some(v[v.len() / 2])
}

/// For each patch of `a`, its best buddy in `b` (mutual nearest neighbour) and their cosine.
pub fn best_buddies(a: &PatchSet, b: &PatchSet) -> Vec<Option<(usize, f32)>> {
    if a.is_empty() || b.is_empty() || a.dim != b.dim {
        return vec![None; a.len()];
    }
    let s = a.matrix() * b.matrix().transpose();
    let nn1: Vec<(usize, f32)> = (0..s.nrows()).map(|i| argmax(s.row(i).iter().copied())).collect();
    let nn2: Vec<usize> = (0..s.ncols()).map(|j| argmax(s.column(j).iter().copied()).0).collect();
    nn1.iter().enumerate().map(|(i, &(j, sim))| (nn2[j] == i).then_some((j, sim))).collect()
}

fn argmax(it: impl Iterator<Item = f32>) -> (usize, f32) {
    it.enumerate().fold((0, f32::NEG_INFINITY), |best, (i, v)| if v > best.1 { (i, v) } else { best })
}

/// The matches of the K keypoints in one clip.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClipMatches {
    /// Patch of each keypoint in this clip.
    pub patches: Vec<usize>,
    /// Cosine of each match (1 in the reference clip).
    pub similarity: Vec<f32>,
    /// 3D point of each match in the clip's first camera frame; `None` where depth was invalid.
    #[serde(skip)]
    pub points: Vec<Option<Point3<f64>>>,
}

/// K keypoints common to the clips, and their matches in each (Λ).
#[derive(Debug, Clone)]
pub struct CommonKeypoints {
    /// Patch of each keypoint in the reference (first) clip.
    pub reference: Vec<usize>,
    /// Fraction of the other clips in which each keypoint has a best buddy.
    pub support: Vec<f32>,
    /// Unit descriptors, K × dim.
    pub descriptors: Vec<f32>,
    pub dim: usize,
    /// One per clip, in the order given (clip 0 is the reference).
    pub per_clip: Vec<ClipMatches>,
}

impl CommonKeypoints {
    pub fn len(&self) -> usize {
        self.reference.len()
    }
    pub fn is_empty(&self) -> bool {
        self.reference.is_empty()
    }
    pub fn descriptor(&self, k: usize) -> &[f32] {
        &self.descriptors[k * self.dim..(k + 1) * self.dim]
    }
}

/// Find K common keypoints in `clips` (clip 0 is the reference) and match them in every clip.
pub fn common_keypoints(clips: &[PatchSet], params: &KeypointParams) -> Result<CommonKeypoints, KeypointError> {
    common_keypoints_near(clips, None, params)
}

/// As [`common_keypoints`], with candidates restricted to the reference patches within
/// `focus_radius` of any `focus` point (reference camera frame) — the demonstrated hand, so the
/// keypoints lie on what it acts on. If fewer than K valid patches are that close, the K
/// nearest are the candidates.
pub fn common_keypoints_near(clips: &[PatchSet], focus: Option<&[Point3<f64>]>, params: &KeypointParams) -> Result<CommonKeypoints, KeypointError> {
    let reference = clips.first().ok_or(KeypointError::NoClips)?;
    if params.k < 3 {
        return Err(KeypointError::TooFewRequested(params.k));
    }
    for (c, s) in clips.iter().enumerate().skip(1) {
        if s.dim != reference.dim || s.layer != reference.layer {
            return Err(KeypointError::Mismatch {
                clip: c,
                found: s.dim,
                found_layer: s.layer.clone(),
                found_grid: s.describe(),
                expected: reference.dim,
                expected_layer: reference.layer.clone(),
                expected_grid: reference.describe(),
            });
        }
    }
    let n = reference.len();
    let dim = reference.dim;
    let others = &clips[1..];
    let floor = params.min_buddy_similarity;
    let buddies: Vec<Vec<Option<(usize, f32)>>> =
        others.par_iter().map(|c| best_buddies(reference, c).into_iter().map(|b| b.filter(|&(_, s)| s >= floor)).collect()).collect();

    // Support and consistency of every reference patch.
    let mut support = vec![1.0f32; n];
    let mut mean_sim = vec![1.0f32; n];
    if !others.is_empty() {
        for i in 0..n {
            let found: Vec<f32> = buddies.iter().filter_map(|b| b[i].map(|(_, s)| s)).collect();
            support[i] = found.len() as f32 / others.len() as f32;
            mean_sim[i] = if found.is_empty() { 0.0 } else { found.iter().sum::<f32>() / found.len() as f32 };
        }
    }
    let mut valid: Vec<usize> = (0..n).filter(|&i| reference.points[i].is_some()).collect();
    if valid.len() < params.k {
        return Err(KeypointError::TooFewValid { valid: valid.len(), needed: params.k });
    }
    if let Some(focus) = focus.filter(|f| !f.is_empty()) {
        let dist = |i: usize| reference.points[i].map_or(f64::INFINITY, |p| focus.iter().map(|f| (f - p).norm()).fold(f64::INFINITY, f64::min));
        let mut by_distance: Vec<(usize, f64)> = valid.iter().map(|&i| (i, dist(i))).collect();
        by_distance.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        let close = by_distance.iter().filter(|(_, d)| *d <= params.focus_radius).count();
        valid = by_distance[..close.max(params.k)].iter().map(|(i, _)| *i).collect();
        valid.sort_unstable();
    }
    let consistency = |i: usize| (support[i], mean_sim[i]);
    let better = |a: usize, b: usize| consistency(a).partial_cmp(&consistency(b)).unwrap_or(std::cmp::Ordering::Equal);
    // The strictest support level (at least `min_support`) that still leaves K candidates:
    // patches found in every clip beat patches found in most.
    let mut levels: Vec<f32> = valid.iter().map(|&i| support[i]).filter(|&s| s >= params.min_support).collect();
    levels.sort_by(|a, b| b.total_cmp(a));
    let level = levels.get(params.k - 1).copied().unwrap_or(f32::INFINITY);
    let mut candidates: Vec<usize> = valid.iter().copied().filter(|&i| support[i] >= level).collect();
    if candidates.len() < params.k {
        let mut ranked = valid.clone();
        ranked.sort_by(|&a, &b| better(b, a).then(a.cmp(&b)));
        candidates = ranked[..params.k].to_vec();
        candidates.sort_unstable();
    }

    let mut chosen: Vec<usize> = if candidates.len() == params.k {
        candidates
    } else {
        // Features: normalised [reference descriptor, mean buddy descriptor].
        let features: Vec<Vec<f32>> = candidates
            .iter()
            .map(|&i| {
                let mut f = reference.row(i).to_vec();
                let mut mean = vec![0.0f32; dim];
                for (b, c) in buddies.iter().zip(others) {
                    if let Some((j, _)) = b[i] {
                        mean.iter_mut().zip(c.row(j)).for_each(|(m, v)| *m += v);
                    }
                }
                let mn = mean.iter().map(|v| v * v).sum::<f32>().sqrt();
                if mn > 0.0 {
                    mean.iter_mut().for_each(|v| *v /= mn);
                } else {
                    mean.copy_from_slice(reference.row(i));
                }
                f.extend_from_slice(&mean);
                let fnorm = f.iter().map(|v| v * v).sum::<f32>().sqrt().max(f32::MIN_POSITIVE);
                f.iter_mut().for_each(|v| *v /= fnorm);
                f
            })
            .collect();
        let labels = kmeans(&features, params.k, params.kmeans_iterations, params.seed);
        (0..params.k)
            .filter_map(|c| {
                candidates.iter().zip(&labels).filter(|(_, &l)| l == c).map(|(&i, _)| i).max_by(|&a, &b| better(a, b).then(b.cmp(&a)))
            })
            .collect()
    };
    // Most supported first (stable, deterministic order).
    chosen.sort_by(|&a, &b| better(b, a).then(a.cmp(&b)));

    let descriptors: Vec<f32> = chosen.iter().flat_map(|&i| reference.row(i).iter().copied()).collect();
    let kp = CommonKeypoints { support: chosen.iter().map(|&i| support[i]).collect(), reference: chosen.clone(), descriptors, dim, per_clip: Vec::new() };
    let per_clip: Vec<ClipMatches> = clips
        .par_iter()
        .enumerate()
        .map(|(c, set)| {
            if c == 0 {
                ClipMatches { patches: chosen.clone(), similarity: vec![1.0; chosen.len()], points: chosen.iter().map(|&i| reference.points[i]).collect() }
            } else {
                let (patches, similarity) = nearest_patches(&kp, set);
                let points = patches.iter().map(|&p| set.points[p]).collect();
                ClipMatches { patches, similarity, points }
            }
        })
        .collect();
    Ok(CommonKeypoints { per_clip, ..kp })
}

/// Nearest patch of `set` to each keypoint descriptor, with the cosine.
fn nearest_patches(kp: &CommonKeypoints, set: &PatchSet) -> (Vec<usize>, Vec<f32>) {
    let q = DMatrix::from_row_slice(kp.len(), kp.dim, &kp.descriptors);
    let s = q * set.matrix().transpose();
    (0..s.nrows()).map(|k| argmax(s.row(k).iter().copied())).unzip()
}

/// Lloyd's k-means with k-means++ seeding (squared Euclidean); returns a label per point.
/// Clusters that empty out are re-seeded with the point farthest from its centre.
pub fn kmeans(points: &[Vec<f32>], k: usize, iterations: usize, seed: u64) -> Vec<usize> {
    let n = points.len();
    if n == 0 || k == 0 {
        return vec![0; n];
    }
    let d2 = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centres: Vec<Vec<f32>> = vec![points[rng.random_range(0..n)].clone()];
    let mut nearest: Vec<f32> = points.iter().map(|p| d2(p, &centres[0])).collect();
    while centres.len() < k.min(n) {
        let total: f32 = nearest.iter().sum();
        let next = if total > 0.0 {
            let mut r = rng.random_range(0.0..total);
            nearest.iter().position(|&d| {
                r -= d;
                r <= 0.0
            })
            .unwrap_or(n - 1)
        } else {
            centres.len()
        };
        centres.push(points[next].clone());
        for (m, p) in nearest.iter_mut().zip(points) {
            *m = m.min(d2(p, &points[next]));
        }
    }
    let mut labels = vec![0usize; n];
    for it in 0..iterations.max(1) {
        let mut changed = false;
        for (i, p) in points.iter().enumerate() {
            let l = (0..centres.len()).min_by(|&a, &b| d2(p, &centres[a]).total_cmp(&d2(p, &centres[b]))).unwrap_or(0);
            if l != labels[i] || it == 0 {
                changed |= l != labels[i];
                labels[i] = l;
            }
        }
        let dim = points[0].len();
        let mut sums = vec![vec![0.0f32; dim]; centres.len()];
        let mut counts = vec![0usize; centres.len()];
        for (p, &l) in points.iter().zip(&labels) {
            counts[l] += 1;
            sums[l].iter_mut().zip(p).for_each(|(s, v)| *s += v);
        }
        for c in 0..centres.len() {
            if counts[c] > 0 {
                centres[c] = sums[c].iter().map(|s| s / counts[c] as f32).collect();
            } else {
                // Re-seed an empty cluster with the worst-fitted point.
                let far = (0..n).max_by(|&a, &b| d2(&points[a], &centres[labels[a]]).total_cmp(&d2(&points[b], &centres[labels[b]]))).unwrap_or(0);
                centres[c] = points[far].clone();
                labels[far] = c;
                changed = true;
            }
        }
        if !changed && it > 0 {
            break;
        }
    }
    labels
}

/// One keypoint found in the live frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveKeypoint {
    pub patch: usize,
    /// Source-image pixel of the patch centre.
    pub pixel: Option<(f32, f32)>,
    /// Cosine between the keypoint descriptor and the live patch.
    pub similarity: f32,
    /// Whether the live patch's nearest reference patch is the keypoint's own.
    pub mutual: bool,
    /// Live camera frame, metres; `None` when rejected.
    #[serde(skip)]
    pub point: Option<Point3<f64>>,
    /// Fit weight: the cosine, halved when not mutual; 0 when rejected.
    pub weight: f64,
    /// Why the match was rejected.
    pub rejected: Option<String>,
}

/// Match the keypoints in the live frame (`live.points` from the live depth, see
/// [`patch_points`]); `reference` is the first clip's patch set (for the mutual check).
pub fn match_live(kp: &CommonKeypoints, reference: &PatchSet, live: &PatchSet, params: &KeypointParams) -> Result<Vec<LiveKeypoint>, KeypointError> {
    if live.dim != kp.dim || (!reference.layer.is_empty() && !live.layer.is_empty() && live.layer != reference.layer) {
        return Err(KeypointError::Mismatch {
            clip: usize::MAX,
            found: live.dim,
            found_layer: live.layer.clone(),
            found_grid: live.describe(),
            expected: kp.dim,
            expected_layer: reference.layer.clone(),
            expected_grid: reference.describe(),
        });
    }
    let (patches, sims) = nearest_patches(kp, live);
    // Mutual check: nearest reference patch of each matched live patch.
    let back = DMatrix::from_row_slice(patches.len(), live.dim, &patches.iter().flat_map(|&p| live.row(p).iter().copied()).collect::<Vec<_>>())
        * reference.matrix().transpose();
    Ok(patches
        .iter()
        .zip(&sims)
        .enumerate()
        .map(|(k, (&patch, &similarity))| {
            let mutual = argmax(back.row(k).iter().copied()).0 == kp.reference[k];
            let point = live.points[patch];
            let rejected = if point.is_none() {
                Some("no valid depth under the matched patch".to_string())
            } else if similarity < params.min_similarity {
                Some(format!("cosine {similarity:.2} below {:.2}", params.min_similarity))
            } else {
                None
            };
            let weight = if rejected.is_some() { 0.0 } else { similarity as f64 * if mutual { 1.0 } else { 0.5 } };
            LiveKeypoint {
                patch,
                pixel: live.grid.and_then(|g| g.patch_center_px(patch)),
                similarity,
                mutual,
                point: if rejected.is_some() { None } else { point },
                weight,
                rejected,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::seq::SliceRandom;

    fn random_unit(rng: &mut ChaCha8Rng, dim: usize) -> Vec<f32> {
        let v: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.into_iter().map(|x| x / n).collect()
    }

    /// `z` images of `n` patches; `planted` object descriptors appear (with noise) in every image
    /// at random patches whose 3D point encodes (clip, keypoint). Returns the sets and where each
    /// planted descriptor went.
    fn planted(z: usize, n: usize, dim: usize, planted: usize, seed: u64) -> (Vec<PatchSet>, Vec<Vec<usize>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let objects: Vec<Vec<f32>> = (0..planted).map(|_| random_unit(&mut rng, dim)).collect();
        let mut sets = Vec::new();
        let mut where_ = Vec::new();
        for c in 0..z {
            let mut data: Vec<f32> = Vec::with_capacity(n * dim);
            for _ in 0..n {
                data.extend(random_unit(&mut rng, dim));
            }
            let mut slots: Vec<usize> = (0..n).collect();
            slots.shuffle(&mut rng);
            let slots = slots[..planted].to_vec();
            let mut points: Vec<Option<Point3<f64>>> = (0..n).map(|i| Some(Point3::new(i as f64, -1.0, 1.0))).collect();
            for (k, &s) in slots.iter().enumerate() {
                let noisy: Vec<f32> = objects[k].iter().map(|v| v + rng.random_range(-0.05f32..0.05)).collect();
                data[s * dim..(s + 1) * dim].copy_from_slice(&noisy);
                points[s] = Some(Point3::new(c as f64, k as f64, 1.0));
            }
            sets.push(PatchSet::from_rows(n, dim, data, points).unwrap());
            where_.push(slots);
        }
        (sets, where_)
    }

    #[test]
    fn planted_common_patches_are_found_in_every_clip() {
        let (sets, where_) = planted(6, 200, 128, 8, 3);
        let kp = common_keypoints(&sets, &KeypointParams { k: 8, ..Default::default() }).unwrap();
        let mut found: Vec<usize> = kp.reference.clone();
        found.sort_unstable();
        let mut expected = where_[0].clone();
        expected.sort_unstable();
        assert_eq!(found, expected, "the keypoints are exactly the planted patches of clip 1");
        assert!(kp.support.iter().all(|&s| s == 1.0), "{:?}", kp.support);
        // Λ: in every clip, keypoint k's point is the planted object's own patch there.
        for (c, m) in kp.per_clip.iter().enumerate() {
            for (k, p) in m.points.iter().enumerate() {
                let obj = where_[0].iter().position(|&s| s == kp.reference[k]).unwrap();
                assert_eq!(*p, Some(Point3::new(c as f64, obj as f64, 1.0)), "clip {c} keypoint {k}");
                assert!(m.similarity[k] > 0.8, "{}", m.similarity[k]);
            }
        }
    }

    #[test]
    fn more_candidates_than_k_are_clustered_to_k_distinct_objects() {
        // 12 planted objects, K = 5: five distinct planted patches, each matched consistently.
        let (sets, where_) = planted(6, 150, 128, 12, 9);
        let kp = common_keypoints(&sets, &KeypointParams { k: 5, ..Default::default() }).unwrap();
        assert_eq!(kp.len(), 5);
        let mut r = kp.reference.clone();
        r.dedup();
        assert_eq!(r.len(), 5);
        for p in &kp.reference {
            assert!(where_[0].contains(p), "keypoint patch {p} is not a planted one");
        }
        for m in &kp.per_clip[1..] {
            for (k, p) in m.points.iter().enumerate() {
                let obj = where_[0].iter().position(|&s| s == kp.reference[k]).unwrap();
                assert_eq!(p.unwrap().y, obj as f64);
            }
        }
    }

    #[test]
    fn live_matching_rejects_invalid_depth_and_weak_matches() {
        let (mut sets, where_) = planted(4, 120, 128, 6, 5);
        let live = sets.pop().unwrap();
        let kp = common_keypoints(&sets, &KeypointParams { k: 6, ..Default::default() }).unwrap();
        let mut live_bad = live.clone();
        let obj0 = where_[0].iter().position(|&s| s == kp.reference[0]).unwrap();
        live_bad.points[where_[3][obj0]] = None;
        let m = match_live(&kp, &sets[0], &live_bad, &KeypointParams::default()).unwrap();
        assert_eq!(m.len(), 6);
        assert!(m[0].rejected.as_deref().unwrap().contains("depth"), "{:?}", m[0]);
        assert_eq!(m[0].weight, 0.0);
        for (k, lk) in m.iter().enumerate().skip(1) {
            let obj = where_[0].iter().position(|&s| s == kp.reference[k]).unwrap();
            assert_eq!(lk.patch, where_[3][obj]);
            assert!(lk.mutual && lk.weight > 0.8 && lk.rejected.is_none(), "{lk:?}");
        }
        let strict = KeypointParams { min_similarity: 1.01, ..Default::default() };
        assert!(match_live(&kp, &sets[0], &live, &strict).unwrap().iter().all(|l| l.rejected.is_some()));
    }

    #[test]
    fn errors_name_the_problem() {
        let (sets, _) = planted(2, 20, 8, 3, 1);
        assert!(matches!(common_keypoints(&[], &KeypointParams::default()), Err(KeypointError::NoClips)));
        assert!(matches!(common_keypoints(&sets, &KeypointParams { k: 2, ..Default::default() }), Err(KeypointError::TooFewRequested(2))));
        let e = common_keypoints(&sets, &KeypointParams { k: 21, ..Default::default() }).unwrap_err();
        assert!(e.to_string().contains("only 20 patches"), "{e}");
        let other = PatchSet::from_rows(20, 4, vec![1.0; 80], vec![None; 20]).unwrap();
        let e = common_keypoints(&[sets[0].clone(), other], &KeypointParams { k: 3, ..Default::default() }).unwrap_err();
        assert!(matches!(e, KeypointError::Mismatch { clip: 1, .. }), "{e}");
        assert!(PatchSet::from_rows(3, 2, vec![0.0; 5], vec![None; 3]).is_err());
    }

    #[test]
    fn mask_hand_forgets_the_hand_and_forearm_only() {
        // A straight hand along +y at 0.5 m: wrist at y = 0, fingertips at y = 0.2.
        let joints: [Point3<f64>; NUM_JOINTS] = std::array::from_fn(|j| Point3::new(0.0, 0.01 * j as f64, 0.5));
        let hand = HandPose::from_points(rpx_core::hand::Handedness::Right, &joints);
        let points = vec![
            Some(Point3::new(0.01, 0.1, 0.5)),  // on the fingers
            Some(Point3::new(0.0, -0.2, 0.52)), // on the forearm, behind the wrist
            Some(Point3::new(0.0, 0.35, 0.5)),  // 15 cm past the fingertips
            Some(Point3::new(0.2, 0.0, 0.5)),   // beside the wrist
            None,
        ];
        let mut set = PatchSet::from_rows(5, 1, vec![1.0; 5], points).unwrap();
        assert_eq!(set.mask_hand(&hand), 2);
        assert_eq!(set.points.iter().map(|p| p.is_some()).collect::<Vec<_>>(), vec![false, false, true, true, false]);
    }

    #[test]
    fn focus_keeps_keypoints_near_the_hand() {
        // 8 planted objects; the "hand" is near the points of objects 0..4 in clip 1.
        let (sets, where_) = planted(5, 150, 128, 8, 11);
        let focus: Vec<Point3<f64>> = (0..4).map(|k| Point3::new(0.0, k as f64, 1.05)).collect();
        let kp = common_keypoints_near(&sets, Some(&focus), &KeypointParams { k: 4, focus_radius: 0.1, ..Default::default() }).unwrap();
        let mut got: Vec<usize> = kp.reference.iter().map(|p| where_[0].iter().position(|s| s == p).unwrap()).collect();
        got.sort_unstable();
        assert_eq!(got, vec![0, 1, 2, 3]);
    }

    #[test]
    fn kmeans_separates_blobs() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let pts: Vec<Vec<f32>> = (0..60).map(|i| vec![(i / 20) as f32 * 10.0 + rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5)]).collect();
        let l = kmeans(&pts, 3, 50, 4);
        for b in 0..3 {
            assert!(l[b * 20..(b + 1) * 20].iter().all(|&x| x == l[b * 20]), "{l:?}");
        }
        assert!(l[0] != l[20] && l[20] != l[40] && l[0] != l[40]);
    }

    #[test]
    fn depth_median_ignores_holes() {
        let depth = vec![0.0, 1.0, 1.2, f32::NAN, 1.1, 0.0, 9.0, 1.0, 1.0];
        assert_eq!(depth_median(&depth, 3, 3, 1.0, 1.0, 5.0), Some(1.0));
        assert_eq!(depth_median(&[0.0; 9], 3, 3, 1.0, 1.0, 5.0), None);
    }
}
