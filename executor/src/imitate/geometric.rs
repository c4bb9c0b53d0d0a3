//! Geometric in-context imitation (the embedded default): no model, no training.
//!
//! Per demonstration `c`:
//! 1. **Relevance.** Pairs (Λ_c[k], K_live[k]) with a valid point on both sides. Without KAT's
//!    LLM to learn which keypoints matter, relevance comes from the demonstration itself: a
//!    keypoint's weight is its live match quality × exp(−(d/σ)²), d its distance to the
//!    demonstrated fingertips — the object the hand acts on. Static background keypoints would
//!    otherwise outvote a moved object.
//! 2. **Robust rigid fit** of the keypoints to the live ones: the consensus (inlier threshold
//!    `inlier_threshold`) with the largest total weight over every triple of pairs (exhaustive,
//!    K is small; count-based [`ransac_rigid`] would let many static keypoints win), then
//!    weighted Kabsch on its inliers. When the weighted inliers span less than `min_spread` (a
//!    small object: position is fixed, orientation is not), the rotation comes from
//!    [`ransac_rigid`] over all keypoints (the scene's: the camera viewpoint change) and the
//!    translation from the weighted centroids.
//! 3. **Carry** the hand trajectory M_c through the transform into the live camera frame.
//!
//! **On the table** ([`imitate_on_tables`], what `rpx-exec` uses): where the table is found
//! under both the clip's first frame and the live frame, step 2 is replaced by a fit that needs
//! two agreeing matches instead of three — tilt and height from the two tables, the yaw about
//! the table normal searched within ± `yaw_search` of the cameras' headings, in-plane
//! translation from a weighted one-point consensus ([`table_aligned_fit`]) over the keypoints,
//! which must hold `min_table_inliers` of them (one match alone may as well be wrong).
//! Its limit: a trajectory the compiler recovered badly (camera drift in stabilisation sinks the
//! hand through the table as the clip goes on) is carried as badly.
//!
//! Then all carried trajectories are **resampled** to a common length (the median) in normalised
//! time and **time-warped** onto the most confident one (dynamic time warping within
//! `warp_band`: each clip starts where its hand was first seen, at its own point of the motion),
//! demonstrations with a residual above `max_rms` or further than `max_disagreement` from
//! the per-frame median of the others are **rejected** (of two that disagree, the better fit is
//! kept), and the rest are **averaged**, weighted by support / (rms² + σ²) (support: the total
//! weight of the fit's inlier keypoints).
//!
//! **Oscillating motions** ([`Combination::Medoid`], what `rpx-exec` uses for a wipe): each
//! demonstration strokes back and forth its own number of times, out of phase with the others,
//! so their mean in normalised time cancels the strokes (on the full eval's index, 8–9 wipe
//! demonstrations averaged erased 0–80% of the spot) and so does the per-frame median the
//! outliers are judged by. Instead the one demonstration is carried whose trajectory's centroid
//! lies nearest the others' (weighted by their confidence): where most of the evidence says the
//! wiping happens, strokes intact.
//!
//! ```
//! use nalgebra::{Point3, Vector3};
//! use rpx_core::geometry::pose_from_axis_angle;
//! use rpx_core::hand::{HandPose, Handedness};
//! use rpx_executor::imitate::{geometric::{imitate, GeometricParams}, Demonstration, LivePoints};
//! let live: Vec<Point3<f64>> = vec![[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.1], [0.1, 0.1, 0.9]].into_iter().map(Point3::from).collect();
//! let t = pose_from_axis_angle(Vector3::new(0.0, 0.3, 0.0), Vector3::new(0.2, 0.0, 0.0));
//! let hand = HandPose::from_points(Handedness::Right, &[Point3::new(0.05, 0.05, 1.0); 21]);
//! let demo = Demonstration {
//!     label: "demo".into(),
//!     keypoints: live.iter().map(|p| Some(t.inverse() * p)).collect(),
//!     hands: vec![hand.transformed(&t.inverse()); 2],
//!     times_s: vec![0.0, 1.0],
//! };
//! let lp = LivePoints { points: live.iter().map(|p| Some(*p)).collect(), weights: vec![1.0; 4] };
//! let out = imitate(&[demo], &lp, &GeometricParams::default()).unwrap();
//! assert!((out.hands[0].point(rpx_core::hand::HandJoint::Wrist) - Point3::new(0.05, 0.05, 1.0)).norm() < 1e-5);
//! ```

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rpx_core::geometry::{kabsch, ransac_rigid, Plane, Pose, RansacParams};
use rpx_core::hand::{HandJoint, HandPose, NUM_JOINTS};

use super::{DemoFit, Demonstration, ImitateError, Imitation, LivePoints};

/// Settings of the geometric imitation.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricParams {
    /// Relevance of a keypoint: exp(−(d/σ)²) with d its distance to the demonstrated
    /// fingertips (closest over the trajectory); σ in metres.
    pub relevance_sigma: f64,
    /// RANSAC inlier threshold, metres (patch quantisation is ~1 cm at 1 m on a 32-patch grid).
    pub inlier_threshold: f64,
    /// Below this spread (RMS distance from the centroid) the task keypoints fix no rotation, m.
    pub min_spread: f64,
    /// Demonstrations whose fit residual exceeds this are rejected, metres.
    pub max_rms: f64,
    /// … and those further than this from the median trajectory, metres.
    pub max_disagreement: f64,
    /// σ of the combination weights 1 / (rms² + σ²), metres.
    pub weight_sigma: f64,
    pub seed: u64,
    /// Inlier distance of the in-plane one-point consensus of [`table_aligned_fit`], metres.
    pub table_inlier_threshold: f64,
    /// [`table_aligned_fit`] searches the yaw about the table normal within ± this of the
    /// cameras' headings (rad; 0: the headings alone), in steps of `yaw_step`. A person faces
    /// what they work on from beside it, the robot's camera faces its table: with the headings
    /// alone the fits' rotations were 21° off (median of rpx-eval's live alignment with the
    /// search off, `quick --seed 1`, 10 scene seeds per task), and the object is turned in the
    /// live scene too.
    pub yaw_search: f64,
    pub yaw_step: f64,
    /// A turn away from the headings must gain this much consensus weight, in units of the
    /// strongest pair's weight.
    pub yaw_min_gain: f64,
    /// [`table_aligned_fit`] rejects a consensus of fewer keypoints than this. One match alone
    /// cannot be told right from wrong: over rpx-eval's live alignment (`quick --seed 1`, 5
    /// scenes per task, 02315f0) 1 of 15 accepted one-keypoint fits lay within 2 cm of the
    /// truth, and having no residual it outweighed a right three-keypoint fit.
    pub min_table_inliers: usize,
    /// How the carried demonstrations become one trajectory (`rpx-exec`'s pipeline overrides it
    /// per command: `pipeline::Config::combine`, or the medoid for a wipe).
    pub combination: Combination,
    /// [`Combination::WeightedMean`] time-warps each demonstration onto the most confident one
    /// before judging and averaging them ([`warp_onto`]), with the warp kept within ± this
    /// fraction of the common length (0: normalised time alone). A clip starts where the hand
    /// was first seen, at a different point of the motion in each: in normalised time the
    /// average blurs the grasp across phases.
    pub warp_band: f64,
}

impl Default for GeometricParams {
    fn default() -> Self {
        Self {
            relevance_sigma: 0.05,
            inlier_threshold: 0.03,
            min_spread: 0.04,
            max_rms: 0.03,
            max_disagreement: 0.10,
            weight_sigma: 0.01,
            seed: 0,
            table_inlier_threshold: 0.03,
            yaw_search: 0.6,
            yaw_step: 2f64.to_radians(),
            yaw_min_gain: 1.0,
            min_table_inliers: 2,
            combination: Combination::WeightedMean,
            warp_band: 0.3,
        }
    }
}

/// How the carried demonstrations are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Combination {
    /// Resampled in normalised time, outliers against the per-frame median rejected, the rest
    /// averaged by confidence: for motions done once (reach, grasp, push, press).
    #[default]
    WeightedMean,
    /// The demonstration whose trajectory's centroid is nearest the others' (weighted by their
    /// confidence), alone: for oscillating motions (a wipe), whose strokes a mean cancels.
    Medoid,
}

/// The joints whose agreement decides outliers: where the hand acts.
const AGREEMENT_JOINTS: [HandJoint; 3] = [HandJoint::Wrist, HandJoint::IndexTip, HandJoint::ThumbTip];

/// Imitate: fit, carry, resample, reject outliers, combine.
pub fn imitate(demos: &[Demonstration], live: &LivePoints, params: &GeometricParams) -> Result<Imitation, ImitateError> {
    combine(demos, live, params, &|_, d| fit_demo(d, live, params))
}

/// The table planes under each demonstration's first frame (its camera frame; `None` where
/// none was found) and under the live frame (live camera frame), normals towards the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Tables {
    pub demos: Vec<Option<Plane>>,
    pub live: Plane,
}

/// Imitate with the demonstrations aligned on the table ([`table_aligned_fit`]) where both
/// tables are known, else by the rigid keypoint fit.
///
/// Why: the human clips are recorded in other rooms, from a chest camera, so most keypoint
/// matches between a clip's first frame and the robot's view are wrong, and a 6-DoF fit through
/// three of them (the rigid fit) puts the hand anywhere — under the table, or half a metre off
/// (measured on `rpx-eval quick` recordings: no three of 16 keypoints agreed within 3 cm).
/// The table fixes three of the six degrees of freedom without any match (its normal: two
/// rotations; its height), the cameras' headings (optical axis projected on the table: the
/// person and the robot both face the table) give the yaw up to how the object is turned, and
/// the in-plane translation is left to the matches: one fixes it, so per yaw of a search around
/// the headings' a weighted one-point consensus over the relevant matches (those near the
/// demonstrated fingertips) finds the object from the few that are right, and the yaw whose
/// consensus carries the most weight wins.
pub fn imitate_on_tables(demos: &[Demonstration], live: &LivePoints, tables: &Tables, params: &GeometricParams) -> Result<Imitation, ImitateError> {
    combine(demos, live, params, &|c, d| match tables.demos.get(c).copied().flatten() {
        Some(t) => table_aligned_fit(d, &t, &tables.live, live, params),
        None => fit_demo(d, live, params),
    })
}

fn combine(demos: &[Demonstration], live: &LivePoints, params: &GeometricParams, fit_one: &dyn Fn(usize, &Demonstration) -> DemoFit) -> Result<Imitation, ImitateError> {
    if demos.is_empty() {
        return Err(ImitateError::NoDemonstrations);
    }
    let valid_live = live.points.iter().zip(&live.weights).filter(|(p, w)| p.is_some() && **w > 0.0).count();
    if valid_live < 3 {
        return Err(ImitateError::TooFewLive { valid: valid_live, total: live.points.len() });
    }
    let mut fits = Vec::with_capacity(demos.len());
    let mut carried: Vec<Option<Vec<HandPose>>> = Vec::with_capacity(demos.len());
    for (c, d) in demos.iter().enumerate() {
        validate(d)?;
        let mut fit = fit_one(c, d);
        let hands = match (&fit.transform, &fit.rejected) {
            (Some(t), None) if fit.rms_m <= params.max_rms => Some(d.hands.iter().map(|h| h.transformed(t)).collect::<Vec<_>>()),
            (Some(_), None) => {
                fit.rejected = Some(format!("fit residual {:.3} m above {:.3} m", fit.rms_m, params.max_rms));
                None
            }
            _ => None,
        };
        carried.push(hands);
        fits.push(fit);
    }
    let accepted: Vec<usize> = (0..demos.len()).filter(|&c| carried[c].is_some()).collect();
    if accepted.is_empty() {
        return Err(ImitateError::AllRejected(fits.iter().map(|f| format!("{}: {}", f.label, f.rejected.as_deref().unwrap_or("?"))).collect()));
    }
    if params.combination == Combination::Medoid {
        return medoid(demos, &accepted, carried, fits, params);
    }
    let mut lengths: Vec<usize> = accepted.iter().map(|&c| demos[c].hands.len()).collect();
    lengths.sort_unstable();
    let len = lengths[lengths.len() / 2].max(2);
    let normalised: Vec<Option<Vec<HandPose>>> = carried.iter().map(|h| h.as_ref().map(|h| resample(h, len))).collect();
    let band = (params.warp_band * len as f64).round() as usize;
    let confidences: Vec<f64> = fits.iter().map(|f| confidence(f, params)).collect();
    // Each demonstration in the timing of the most confident kept one (warp_onto).
    let align = |keep: &[usize]| -> Vec<Option<Vec<HandPose>>> {
        let reference = keep.iter().copied().max_by(|&a, &b| confidences[a].total_cmp(&confidences[b]));
        let Some(reference) = reference.and_then(|r| normalised[r].as_ref()).filter(|_| band > 0) else { return normalised.clone() };
        normalised.iter().map(|r| r.as_ref().map(|r| warp_onto(r, reference, band))).collect()
    };

    // Outliers against the per-frame median of the accepted demonstrations.
    let mut keep = accepted.clone();
    let mut warped = align(&keep);
    loop {
        let median = median_track(&keep.iter().filter_map(|&c| warped[c].as_ref()).collect::<Vec<_>>());
        for &c in &keep {
            if let Some(h) = &warped[c] {
                fits[c].disagreement_m = track_distance(h, &median);
            }
        }
        let Some(&worst) = keep.iter().max_by(|&&a, &&b| fits[a].disagreement_m.total_cmp(&fits[b].disagreement_m)) else { break };
        if keep.len() < 2 || fits[worst].disagreement_m <= params.max_disagreement {
            break;
        }
        // Of two, the median is their midpoint: keep the better fit.
        let drop = if keep.len() == 2 {
            let (a, b) = (keep[0], keep[1]);
            if confidence(&fits[a], params) < confidence(&fits[b], params) { a } else { b }
        } else {
            worst
        };
        fits[drop].rejected = Some(format!("trajectory {:.3} m from the other demonstrations' median (limit {:.3} m)", fits[drop].disagreement_m, params.max_disagreement));
        keep.retain(|&c| c != drop);
        warped = align(&keep);
    }

    for &c in &keep {
        fits[c].weight = confidence(&fits[c], params);
    }
    let total: f64 = keep.iter().map(|&c| fits[c].weight).sum();
    for &c in &keep {
        // No support anywhere (every inlier's relevance underflowed): weigh them alike.
        fits[c].weight = if total > 0.0 { fits[c].weight / total } else { 1.0 / keep.len() as f64 };
    }
    let first = &demos[keep[0]].hands[0];
    let mut hands = Vec::with_capacity(len);
    for t in 0..len {
        let mut h = HandPose::new(first.handedness);
        for j in 0..NUM_JOINTS {
            let mut p = Vector3::zeros();
            let mut conf = 0.0f64;
            for &c in &keep {
                let Some(r) = &warped[c] else { continue };
                let w = fits[c].weight;
                let q = r[t].joints[j];
                p += Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) * w;
                conf += r[t].confidence[j] as f64 * w;
            }
            h.joints[j] = [p.x as f32, p.y as f32, p.z as f32];
            h.confidence[j] = conf.clamp(0.0, 1.0) as f32;
        }
        hands.push(h);
    }
    let duration: f64 = keep.iter().map(|&c| fits[c].weight * demos[c].times_s.last().copied().unwrap_or(0.0)).sum();
    let times_s = (0..len).map(|t| duration * t as f64 / (len - 1) as f64).collect();
    for f in fits.iter_mut() {
        if f.rejected.is_some() {
            f.weight = 0.0;
        }
    }
    Ok(Imitation { hands, times_s, fits })
}

/// [`Combination::Medoid`]: the accepted demonstration (indices into `demos`) whose trajectory's
/// centroid (of the agreement joints) has the least confidence-weighted distance to the other
/// accepted ones' centroids, carried alone with its own timing; the others keep weight 0.
/// `disagreement_m` is each one's centroid distance to the chosen one's.
fn medoid(demos: &[Demonstration], accepted: &[usize], carried: Vec<Option<Vec<HandPose>>>, mut fits: Vec<DemoFit>, params: &GeometricParams) -> Result<Imitation, ImitateError> {
    let centroid = |h: &[HandPose]| -> Point3<f64> {
        let sum = h.iter().flat_map(|p| AGREEMENT_JOINTS.map(|j| p.point(j).coords)).fold(Vector3::zeros(), |a, v| a + v);
        Point3::from(sum / (h.len() * AGREEMENT_JOINTS.len()).max(1) as f64)
    };
    let centres: Vec<(usize, Point3<f64>, f64)> = accepted.iter().filter_map(|&c| carried[c].as_ref().map(|h| (c, centroid(h), confidence(&fits[c], params)))).collect();
    let cost = |a: &Point3<f64>| centres.iter().map(|(_, b, w)| w * (a - b).norm()).sum::<f64>();
    // Ties (e.g. two demonstrations) go to the more confident fit.
    let Some(&(chosen, centre, _)) = centres.iter().min_by(|x, y| cost(&x.1).total_cmp(&cost(&y.1)).then(y.2.total_cmp(&x.2))) else {
        return Err(ImitateError::AllRejected(fits.iter().map(|f| format!("{}: {}", f.label, f.rejected.as_deref().unwrap_or("not carried"))).collect()));
    };
    // Only accepted fits carry weight: the rejected ones keep DemoFit::unfitted's 0.
    for (c, p, _) in &centres {
        fits[*c].disagreement_m = (p - centre).norm();
        fits[*c].weight = if *c == chosen { 1.0 } else { 0.0 };
    }
    let hands = carried.into_iter().nth(chosen).flatten().unwrap_or_default();
    Ok(Imitation { hands, times_s: demos[chosen].times_s.clone(), fits })
}

/// A fit's combination weight before normalising: its support over (rms² + σ²), the
/// inverse-variance weight of a mean of `support` agreeing matches. By the residual alone a
/// one-match consensus (no residual) outweighed a three-match fit with a centimetre of it.
fn confidence(fit: &DemoFit, params: &GeometricParams) -> f64 {
    fit.support / (fit.rms_m * fit.rms_m + params.weight_sigma * params.weight_sigma)
}

fn validate(d: &Demonstration) -> Result<(), ImitateError> {
    let bad = |msg: String| ImitateError::BadDemonstration { label: d.label.clone(), msg };
    if d.hands.is_empty() {
        return Err(bad("empty hand trajectory".into()));
    }
    if d.times_s.len() != d.hands.len() {
        return Err(bad(format!("{} timestamps for {} hand poses", d.times_s.len(), d.hands.len())));
    }
    for (i, h) in d.hands.iter().enumerate() {
        h.validate().map_err(|e| bad(format!("hand pose {i}: {e}")))?;
    }
    Ok(())
}

/// The fingertips: what touches the object.
const FINGERTIPS: [HandJoint; 5] = [HandJoint::ThumbTip, HandJoint::IndexTip, HandJoint::MiddleTip, HandJoint::RingTip, HandJoint::PinkyTip];
/// Relevance floor, so far keypoints still hold a fit together numerically.
const MIN_RELEVANCE: f64 = 1e-3;

fn fit_demo(d: &Demonstration, live: &LivePoints, params: &GeometricParams) -> DemoFit {
    let mut fit = DemoFit::unfitted(&d.label, false);
    let pairs = relevant_pairs(d, live, params);
    fit.pairs = pairs.len();
    fit.used = pairs.iter().filter(|p| p.2 >= 0.1).count();
    if pairs.len() < 3 {
        fit.rejected = Some(format!("only {} keypoints valid in both the demonstration and the live frame (needs 3)", pairs.len()));
        return fit;
    }
    let Some((model, inliers)) = weighted_consensus(&pairs, params.inlier_threshold) else {
        fit.rejected = Some(format!("no rigid fit of its {} keypoints to the live ones: no 3 of them agree within {:.3} m", pairs.len(), params.inlier_threshold));
        return fit;
    };
    fit.inliers = inliers.len();
    let src: Vec<_> = inliers.iter().map(|&i| pairs[i].0).collect();
    let dst: Vec<_> = inliers.iter().map(|&i| pairs[i].1).collect();
    let w: Vec<f64> = inliers.iter().map(|&i| pairs[i].2).collect();
    let wsum: f64 = w.iter().sum();
    fit.support = wsum;
    let cs = src.iter().zip(&w).fold(Vector3::zeros(), |a, (p, w)| a + p.coords * *w) / wsum;
    let cd = dst.iter().zip(&w).fold(Vector3::zeros(), |a, (p, w)| a + p.coords * *w) / wsum;
    let spread = (src.iter().zip(&w).map(|(p, w)| (p.coords - cs).norm_squared() * w).sum::<f64>() / wsum).sqrt();
    let transform = if spread >= params.min_spread {
        kabsch(&src, &dst, Some(&w)).unwrap_or(model)
    } else {
        // Rotation from the whole scene (its consensus: the viewpoint change), when it has more
        // support than the task keypoints; translation from the task keypoints' centroids.
        let all_src: Vec<_> = pairs.iter().map(|p| p.0).collect();
        let all_dst: Vec<_> = pairs.iter().map(|p| p.1).collect();
        let rp = RansacParams { threshold: params.inlier_threshold, max_iterations: 500, confidence: 0.999, min_inliers: 3, seed: params.seed };
        let rotation = match ransac_rigid(&all_src, &all_dst, &rp) {
            Ok(scene) if scene.inliers.len() > inliers.len() => {
                fit.rotation_from_scene = true;
                scene.model.rotation
            }
            _ => model.rotation,
        };
        Pose::from_parts(Translation3::from(cd - rotation * cs), rotation)
    };
    fit.rms_m = (src.iter().zip(&dst).zip(&w).map(|((s, t), w)| (transform * s - t).norm_squared() * w).sum::<f64>() / wsum).sqrt();
    fit.transform = Some(transform);
    fit
}

/// The demonstration → live transform that puts the demonstration's table onto the live one
/// (normals and heights), turns the demonstration camera's heading (optical axis projected on
/// its table) onto the live camera's and then about the table normal by the yaw (within
/// ± `yaw_search`, steps of `yaw_step`) whose weighted one-point consensus (inlier distance
/// `table_inlier_threshold`) of the relevant keypoint pairs' in-plane displacements carries the
/// most weight, and shifts along the table by that consensus,
/// refined as the weighted mean over its inliers (see [`imitate_on_tables`]).
pub fn table_aligned_fit(d: &Demonstration, demo_table: &Plane, live_table: &Plane, live: &LivePoints, params: &GeometricParams) -> DemoFit {
    let mut fit = DemoFit::unfitted(&d.label, true);
    let frame = |n: &Vector3<f64>| -> Option<Rotation3<f64>> {
        let z = Vector3::z();
        let f = (z - n * n.dot(&z)).try_normalize(1e-6)?;
        let l = n.cross(&f);
        Some(Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[f, l, *n])))
    };
    let (Some(fd), Some(fl)) = (frame(&demo_table.normal), frame(&live_table.normal)) else {
        fit.rejected = Some("a camera looks straight along its table's normal: no heading to align".into());
        return fit;
    };
    let heading = UnitQuaternion::from_rotation_matrix(&(fl * fd.inverse()));
    let n = live_table.normal.into_inner();
    let lift = n * (live_table.offset - demo_table.offset);
    let pairs = relevant_pairs(d, live, params);
    fit.pairs = pairs.len();
    fit.used = pairs.iter().filter(|p| p.2 >= 0.1).count();
    if pairs.is_empty() {
        fit.rejected = Some("no keypoint valid in both the demonstration and the live frame".into());
        return fit;
    }
    let thr = params.table_inlier_threshold;
    // In-plane displacement each pair asks for under `rotation`.
    let shifts_under = |rotation: &UnitQuaternion<f64>| -> Vec<Vector3<f64>> {
        pairs
            .iter()
            .map(|(a, b, _)| {
                let v = b.coords - (rotation * a.coords + lift);
                v - n * n.dot(&v)
            })
            .collect()
    };
    let score = |shifts: &[Vector3<f64>], t: &Vector3<f64>| -> (f64, Vec<usize>) {
        let mut total = 0.0;
        let mut inl = Vec::new();
        for (k, s) in shifts.iter().enumerate() {
            let r = (s - t).norm();
            if r <= thr {
                total += pairs[k].2 * (1.0 - (r / thr).powi(2));
                inl.push(k);
            }
        }
        (total, inl)
    };
    // The heading's yaw, and turns of it about the table normal (nearest the heading first, so
    // ties keep it): per yaw the weighted one-point consensus of the shifts. A turn replaces the
    // heading only when its consensus outweighs the heading's by `yaw_min_gain` of the strongest
    // pair's weight: a small object's matches (a can's) agree under any yaw about as well, and
    // a turn the matches do not ask for turns the whole approach.
    let steps = if params.yaw_search > 0.0 && params.yaw_step > 0.0 { (params.yaw_search / params.yaw_step).floor() as i64 } else { 0 };
    let strongest = pairs.iter().map(|p| p.2).fold(0.0, f64::max);
    let mut heading_score = f64::INFINITY;
    let mut best: Option<(f64, UnitQuaternion<f64>, Vec<Vector3<f64>>, Vec<usize>)> = None;
    for k in std::iter::once(0).chain((1..=steps).flat_map(|k| [k, -k])) {
        let rotation = UnitQuaternion::from_axis_angle(&live_table.normal, k as f64 * params.yaw_step) * heading;
        let shifts = shifts_under(&rotation);
        let Some((sc, inl)) = shifts.iter().map(|t| score(&shifts, t)).max_by(|a, b| a.0.total_cmp(&b.0)) else { continue };
        if k == 0 {
            heading_score = sc;
        } else if sc < heading_score + params.yaw_min_gain * strongest {
            continue;
        }
        if best.as_ref().is_none_or(|b| sc > b.0 + 1e-9) {
            best = Some((sc, rotation, shifts, inl));
        }
    }
    let Some((_, rotation, shifts, mut inl)) = best else {
        fit.rejected = Some("no keypoint consensus".into());
        return fit;
    };
    let mut t = Vector3::zeros();
    for _ in 0..3 {
        let wsum: f64 = inl.iter().map(|&k| pairs[k].2).sum();
        if wsum <= 0.0 {
            break;
        }
        t = inl.iter().fold(Vector3::zeros(), |a, &k| a + shifts[k] * pairs[k].2) / wsum;
        let (_, next) = score(&shifts, &t);
        if next.is_empty() || next == inl {
            break;
        }
        inl = next;
    }
    fit.inliers = inl.len();
    fit.support = inl.iter().map(|&k| pairs[k].2).sum();
    let wsum = fit.support.max(f64::MIN_POSITIVE);
    fit.rms_m = (inl.iter().map(|&k| (shifts[k] - t).norm_squared() * pairs[k].2).sum::<f64>() / wsum).sqrt();
    fit.transform = Some(Pose::from_parts(Translation3::from(lift + t), rotation));
    if fit.inliers < params.min_table_inliers {
        fit.rejected = Some(format!(
            "only {} of its {} keypoints agree on where the demonstrated scene lies in the live view (needs {}): the live view may not show what the demonstration shows",
            fit.inliers,
            pairs.len(),
            params.min_table_inliers
        ));
    }
    fit
}

/// (demonstration point, live point, weight = relevance × live match quality) of every keypoint
/// valid on both sides (see the module docs).
fn relevant_pairs(d: &Demonstration, live: &LivePoints, params: &GeometricParams) -> Vec<(Point3<f64>, Point3<f64>, f64)> {
    d.keypoints
        .iter()
        .zip(&live.points)
        .zip(&live.weights)
        .filter_map(|((a, b), &w)| Some(((*a)?, (*b)?, w)).filter(|_| w > 0.0))
        .map(|(a, b, w)| {
            let near = d.hands.iter().flat_map(|h| FINGERTIPS.map(|j| (h.point(j) - a).norm())).fold(f64::INFINITY, f64::min);
            let sigma = params.relevance_sigma.max(1e-6);
            (a, b, w * (-(near / sigma).powi(2)).exp().max(MIN_RELEVANCE))
        })
        .collect()
}

/// The rigid transform whose inliers (residual ≤ `threshold`) carry the most weight (each
/// scaled by 1 − (r/threshold)²): every
/// triple of pairs is a hypothesis (K ≤ ~20 keypoints make at most a few thousand), so unlike
/// count-based RANSAC a few relevant keypoints on the object outweigh many static ones.
fn weighted_consensus(pairs: &[(Point3<f64>, Point3<f64>, f64)], threshold: f64) -> Option<(Pose, Vec<usize>)> {
    let n = pairs.len();
    let mut best: Option<(f64, usize, Pose, Vec<usize>)> = None;
    // MSAC-style: an inlier counts w·(1 − (r/threshold)²), so exact fits beat marginal ones.
    let score = |t: &Pose| -> (f64, Vec<usize>) {
        let mut total = 0.0;
        let mut inl = Vec::new();
        for (k, p) in pairs.iter().enumerate() {
            let r = (t * p.0 - p.1).norm();
            if r <= threshold {
                total += p.2 * (1.0 - (r / threshold).powi(2));
                inl.push(k);
            }
        }
        (total, inl)
    };
    for i in 0..n {
        for j in i + 1..n {
            for l in j + 1..n {
                let src = [pairs[i].0, pairs[j].0, pairs[l].0];
                let dst = [pairs[i].1, pairs[j].1, pairs[l].1];
                let Ok(t) = kabsch(&src, &dst, None) else { continue };
                let (s, inl) = score(&t);
                // A triple whose shape differs between the frames fits none of its own points.
                if inl.len() < 3 {
                    continue;
                }
                if best.as_ref().is_none_or(|b| s > b.0 + 1e-12 || ((s - b.0).abs() <= 1e-12 && inl.len() > b.1)) {
                    best = Some((s, inl.len(), t, inl));
                }
            }
        }
    }
    let (_, _, mut t, mut inl) = best?;
    // Refit on the inliers (weighted) while the consensus grows.
    for _ in 0..3 {
        let src: Vec<_> = inl.iter().map(|&k| pairs[k].0).collect();
        let dst: Vec<_> = inl.iter().map(|&k| pairs[k].1).collect();
        let w: Vec<_> = inl.iter().map(|&k| pairs[k].2).collect();
        let Ok(refit) = kabsch(&src, &dst, Some(&w)) else { break };
        let (_, new) = score(&refit);
        if new.len() < inl.len() {
            break;
        }
        let grew = new.len() > inl.len();
        t = refit;
        inl = new;
        if !grew {
            break;
        }
    }
    (inl.len() >= 3).then_some((t, inl))
}

/// Linear resampling of a hand trajectory to `len` poses over normalised time.
fn resample(h: &[HandPose], len: usize) -> Vec<HandPose> {
    if h.len() == 1 {
        return vec![h[0].clone(); len];
    }
    (0..len)
        .map(|t| {
            let s = t as f64 * (h.len() - 1) as f64 / (len - 1) as f64;
            let i = (s.floor() as usize).min(h.len() - 2);
            let a = s - i as f64;
            let mut out = h[i].clone();
            for j in 0..NUM_JOINTS {
                for c in 0..3 {
                    out.joints[j][c] = (h[i].joints[j][c] as f64 * (1.0 - a) + h[i + 1].joints[j][c] as f64 * a) as f32;
                }
                out.confidence[j] = (h[i].confidence[j] as f64 * (1.0 - a) + h[i + 1].confidence[j] as f64 * a) as f32;
            }
            out
        })
        .collect()
}

/// `track` time-warped onto `reference` (both `len` poses): dynamic time warping over the
/// agreement joints' mean distance, the alignment kept within ± `band` frames of the diagonal;
/// per reference frame, the mean of the track's poses the cheapest monotone alignment pairs
/// with it. Written here: DTW is a few lines, and no well-kept crate does it over 3-D tracks.
fn warp_onto(track: &[HandPose], reference: &[HandPose], band: usize) -> Vec<HandPose> {
    let (n, m) = (track.len(), reference.len());
    if n == 0 || m == 0 {
        return track.to_vec();
    }
    let dist = |i: usize, j: usize| AGREEMENT_JOINTS.iter().map(|&k| (track[i].point(k) - reference[j].point(k)).norm()).sum::<f64>();
    let within = |i: usize, j: usize| i.abs_diff(j * (n - 1) / (m - 1).max(1)) <= band;
    // cost[i][j]: the cheapest alignment of track[..=i] with reference[..=j] ending in (i, j).
    let mut cost = vec![vec![f64::INFINITY; m]; n];
    for i in 0..n {
        for j in 0..m {
            if !within(i, j) {
                continue;
            }
            let before = match (i, j) {
                (0, 0) => 0.0,
                (0, _) => cost[0][j - 1],
                (_, 0) => cost[i - 1][0],
                _ => cost[i - 1][j - 1].min(cost[i - 1][j]).min(cost[i][j - 1]),
            };
            cost[i][j] = before + dist(i, j);
        }
    }
    if !cost[n - 1][m - 1].is_finite() {
        return track.to_vec();
    }
    // Back from the end: the track's poses paired with each reference frame.
    let mut paired: Vec<Vec<usize>> = vec![Vec::new(); m];
    let (mut i, mut j) = (n - 1, m - 1);
    loop {
        paired[j].push(i);
        if i == 0 && j == 0 {
            break;
        }
        let steps = [(i.wrapping_sub(1), j.wrapping_sub(1)), (i.wrapping_sub(1), j), (i, j.wrapping_sub(1))];
        let (bi, bj) = steps.into_iter().filter(|&(a, b)| a < n && b < m).min_by(|&(a, b), &(c, d)| cost[a][b].total_cmp(&cost[c][d])).unwrap_or((0, 0));
        (i, j) = (bi, bj);
    }
    paired
        .iter()
        .map(|ids| {
            let mut out = track[ids[0]].clone();
            let k = ids.len() as f64;
            for jn in 0..NUM_JOINTS {
                for c in 0..3 {
                    out.joints[jn][c] = (ids.iter().map(|&i| track[i].joints[jn][c] as f64).sum::<f64>() / k) as f32;
                }
                out.confidence[jn] = (ids.iter().map(|&i| track[i].confidence[jn] as f64).sum::<f64>() / k) as f32;
            }
            out
        })
        .collect()
}

/// Per-frame, per-coordinate median of the agreement joints.
fn median_track(tracks: &[&Vec<HandPose>]) -> Vec<[Point3<f64>; 3]> {
    let len = tracks.first().map(|t| t.len()).unwrap_or(0);
    (0..len)
        .map(|t| {
            AGREEMENT_JOINTS.map(|j| {
                let mut c = [0.0; 3];
                for (axis, v) in c.iter_mut().enumerate() {
                    let mut xs: Vec<f64> = tracks.iter().map(|tr| tr[t].point(j)[axis]).collect();
                    xs.sort_by(|a, b| a.total_cmp(b));
                    let m = xs.len() / 2;
                    *v = if xs.len().is_multiple_of(2) { 0.5 * (xs[m - 1] + xs[m]) } else { xs[m] };
                }
                Point3::from(c)
            })
        })
        .collect()
}

/// RMS over frames and agreement joints of the distance to the median track.
fn track_distance(h: &[HandPose], median: &[[Point3<f64>; 3]]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for (p, m) in h.iter().zip(median) {
        for (j, mj) in AGREEMENT_JOINTS.iter().zip(m) {
            sum += (p.point(*j) - mj).norm_squared();
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rpx_core::geometry::pose_from_axis_angle;
    use rpx_core::hand::Handedness;

    fn hand_at(c: Point3<f64>, t: f64) -> HandPose {
        let pts: [Point3<f64>; NUM_JOINTS] = std::array::from_fn(|j| c + Vector3::new(0.01 * j as f64, 0.02 * t, -0.005 * j as f64 + 0.01 * t));
        HandPose::from_points(Handedness::Right, &pts)
    }

    fn demo_from(live: &[Point3<f64>], truth: &[HandPose], t: &Pose, label: &str) -> Demonstration {
        let inv = t.inverse();
        Demonstration {
            label: label.into(),
            keypoints: live.iter().map(|p| Some(inv * p)).collect(),
            hands: truth.iter().map(|h| h.transformed(&inv)).collect(),
            times_s: (0..truth.len()).map(|i| i as f64 * 0.1).collect(),
        }
    }

    #[test]
    fn one_agreeing_match_does_not_outweigh_three() {
        let params = GeometricParams::default();
        let fit = |inliers: usize, support: f64, rms_m: f64| DemoFit { inliers, support, rms_m, ..DemoFit::unfitted("d", true) };
        // A one-point consensus has no residual; three matches agreeing to a centimetre are
        // still the better evidence, and more matches at the same residual are better still.
        assert!(confidence(&fit(3, 2.7, 0.01), &params) > confidence(&fit(1, 0.9, 0.0), &params));
        assert!(confidence(&fit(6, 5.4, 0.01), &params) > confidence(&fit(3, 2.7, 0.01), &params));
        assert_eq!(confidence(&fit(0, 0.0, 0.0), &params), 0.0);
    }

    fn coord() -> impl Strategy<Value = f64> {
        -0.25f64..0.25
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// A demonstration set that is a rigid transform of the live keypoints (and of the true
        /// trajectory) is reproduced exactly.
        #[test]
        fn rigid_transforms_of_the_live_scene_are_reproduced(
            kps in proptest::collection::vec((coord(), coord(), coord()), 6..14),
            rots in proptest::collection::vec((-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 1..6),
            frames in 2usize..30,
        ) {
            let live: Vec<Point3<f64>> = kps.iter().map(|&(x, y, z)| Point3::new(x, y, z + 1.0)).collect();
            prop_assume!(live.iter().map(|p| (p - live[0]).norm()).fold(0.0, f64::max) > 0.15);
            let truth: Vec<HandPose> = (0..frames).map(|t| hand_at(live[0], t as f64 / frames as f64)).collect();
            let demos: Vec<Demonstration> = rots.iter().enumerate().map(|(i, &(a, b, c, x, y, z))| {
                demo_from(&live, &truth, &pose_from_axis_angle(Vector3::new(a, b, c), Vector3::new(x, y, z)), &format!("d{i}"))
            }).collect();
            let lp = LivePoints { points: live.iter().map(|p| Some(*p)).collect(), weights: vec![1.0; live.len()] };
            let out = imitate(&demos, &lp, &GeometricParams { relevance_sigma: 10.0, ..Default::default() }).unwrap();
            prop_assert_eq!(out.hands.len(), frames);
            for (h, t) in out.hands.iter().zip(&truth) {
                for j in HandJoint::ALL {
                    prop_assert!((h.point(j) - t.point(j)).norm() < 2e-5, "joint {:?}: {} vs {}", j, h.point(j), t.point(j));
                }
            }
            prop_assert!(out.fits.iter().all(|f| f.rejected.is_none() && f.rms_m < 1e-5));
            let wsum: f64 = out.fits.iter().map(|f| f.weight).sum();
            prop_assert!((wsum - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn outlier_demo_is_rejected_and_bad_keypoints_ignored() {
        let live: Vec<Point3<f64>> = (0..10).map(|k| Point3::new(0.05 * (k % 4) as f64, 0.07 * (k / 4) as f64, 1.0 + 0.03 * (k % 3) as f64)).collect();
        let truth: Vec<HandPose> = (0..20).map(|t| hand_at(live[1], t as f64 / 20.0)).collect();
        let mut demos: Vec<Demonstration> = (0..4)
            .map(|i| demo_from(&live, &truth, &pose_from_axis_angle(Vector3::new(0.1 * i as f64, -0.2, 0.3), Vector3::new(0.1, 0.0, -0.05 * i as f64)), &format!("d{i}")))
            .collect();
        // d3 demonstrates something else: its trajectory is 30 cm off.
        for h in demos[3].hands.iter_mut() {
            *h = h.transformed(&Pose::translation(0.3, 0.0, 0.0));
        }
        // d1 has two wrong keypoint matches: RANSAC ignores them.
        demos[1].keypoints[2] = Some(Point3::new(5.0, 5.0, 5.0));
        demos[1].keypoints[5] = None;
        let mut lp = LivePoints { points: live.iter().map(|p| Some(*p)).collect(), weights: vec![1.0; 10] };
        lp.weights[7] = 0.0;
        let out = imitate(&demos, &lp, &GeometricParams { relevance_sigma: 10.0, ..Default::default() }).unwrap();
        assert!(out.fits[3].rejected.as_deref().unwrap().contains("median"), "{:?}", out.fits[3]);
        assert_eq!(out.fits[3].weight, 0.0);
        assert_eq!(out.fits[1].pairs, 8);
        assert_eq!(out.fits[1].inliers, 7);
        for (h, t) in out.hands.iter().zip(&truth) {
            assert!((h.point(HandJoint::IndexTip) - t.point(HandJoint::IndexTip)).norm() < 1e-4);
        }
    }

    #[test]
    fn a_demonstration_that_starts_late_is_warped_into_step_before_averaging() {
        let live: Vec<Point3<f64>> = (0..10).map(|k| Point3::new(0.05 * (k % 4) as f64, 0.07 * (k / 4) as f64, 1.0 + 0.03 * (k % 3) as f64)).collect();
        // A reach down to a grasp at live[1] (frame 30) and a lift; d1's clip starts 20 frames
        // into the reach (its hand first seen there), d0's at the start.
        let grasp = live[1];
        let path = |t: usize| grasp + Vector3::new(0.0, 0.0, 0.2 * (t as f64 - 30.0).abs() / 30.0);
        let motion: Vec<HandPose> = (0..60).map(|t| hand_at(path(t), 0.0)).collect();
        let demos = [
            demo_from(&live, &motion, &pose_from_axis_angle(Vector3::new(0.0, -0.2, 0.3), Vector3::new(0.1, 0.0, 0.0)), "d0"),
            demo_from(&live, &motion[20..], &pose_from_axis_angle(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.1, 0.0, -0.05)), "d1"),
        ];
        let lp = LivePoints { points: live.iter().map(|p| Some(*p)).collect(), weights: vec![1.0; 10] };
        let lowest = |hands: &[HandPose]| hands.iter().map(|h| h.point(HandJoint::Wrist).z).fold(f64::INFINITY, f64::min) - motion[30].point(HandJoint::Wrist).z;
        let plain = imitate(&demos, &lp, &GeometricParams { relevance_sigma: 10.0, warp_band: 0.0, ..Default::default() }).unwrap();
        let warped = imitate(&demos, &lp, &GeometricParams { relevance_sigma: 10.0, ..Default::default() }).unwrap();
        assert_eq!(plain.fits.iter().filter(|f| f.weight > 0.0).count(), 2);
        // In normalised time the mean never comes down to the grasp: when one demonstration is
        // at it, the other is already lifting.
        assert!(lowest(&plain.hands) > 0.02, "plain mean {:.4} m above the grasp", lowest(&plain.hands));
        assert!(lowest(&warped.hands) < 0.005, "warped mean {:.4} m above the grasp", lowest(&warped.hands));
    }

    #[test]
    fn out_of_phase_strokes_are_carried_by_the_medoid_not_averaged_away() {
        let live: Vec<Point3<f64>> = (0..10).map(|k| Point3::new(0.05 * (k % 4) as f64, 0.07 * (k / 4) as f64, 1.0 + 0.03 * (k % 3) as f64)).collect();
        // Wipes stroking ±8 cm along x around live[1], each starting at its own phase; d3 wipes
        // 25 cm off (a wrong fit) and, stroking in phase with nobody, must not be the one carried.
        let wipe = |phase: f64, off: f64| -> Vec<HandPose> { (0..60).map(|t| hand_at(live[1] + Vector3::new(off + 0.08 * (t as f64 * 0.4 + phase).sin(), 0.0, 0.0), 0.0)).collect() };
        let phases = [0.0, 2.1, 4.2, 1.0];
        let demos: Vec<Demonstration> = phases
            .iter()
            .enumerate()
            .map(|(i, &ph)| demo_from(&live, &wipe(ph, if i == 3 { 0.25 } else { 0.0 }), &pose_from_axis_angle(Vector3::new(0.1 * i as f64, -0.2, 0.3), Vector3::new(0.1, 0.0, -0.05 * i as f64)), &format!("d{i}")))
            .collect();
        let lp = LivePoints { points: live.iter().map(|p| Some(*p)).collect(), weights: vec![1.0; 10] };
        let x_span = |hands: &[HandPose]| {
            let xs: Vec<f64> = hands.iter().map(|h| h.point(HandJoint::Wrist).x).collect();
            xs.iter().copied().fold(f64::MIN, f64::max) - xs.iter().copied().fold(f64::MAX, f64::min)
        };
        let mean = imitate(&demos[..3], &lp, &GeometricParams { relevance_sigma: 10.0, warp_band: 0.0, ..Default::default() }).unwrap();
        // Three strokes a third of a cycle apart sum to nothing in normalised time: the mean
        // hardly moves.
        assert!(x_span(&mean.hands) < 0.02, "mean span {}", x_span(&mean.hands));
        let warped = imitate(&demos[..3], &lp, &GeometricParams { relevance_sigma: 10.0, ..Default::default() }).unwrap();
        // Time-warped onto the most confident one first (GeometricParams::warp_band), they
        // stroke together.
        assert!(x_span(&warped.hands) > 0.14, "warped mean span {}", x_span(&warped.hands));
        let out = imitate(&demos, &lp, &GeometricParams { relevance_sigma: 10.0, combination: Combination::Medoid, ..Default::default() }).unwrap();
        assert!((x_span(&out.hands) - 0.16).abs() < 0.01, "medoid span {}", x_span(&out.hands));
        let chosen: Vec<usize> = (0..4).filter(|&c| out.fits[c].weight > 0.0).collect();
        assert_eq!(chosen.len(), 1, "{:?}", out.fits);
        assert_ne!(chosen[0], 3, "the off-spot wipe was carried");
        assert!(out.fits[3].disagreement_m > 0.2 && out.fits[3].rejected.is_none(), "{:?}", out.fits[3]);
        // Its own trajectory, carried intact into the live frame, with its own timing.
        let truth = wipe(phases[chosen[0]], 0.0);
        assert_eq!(out.hands.len(), truth.len());
        assert_eq!(out.times_s, demos[chosen[0]].times_s);
        for (h, t) in out.hands.iter().zip(&truth) {
            assert!((h.point(HandJoint::IndexTip) - t.point(HandJoint::IndexTip)).norm() < 1e-4);
        }
    }

    #[test]
    fn far_background_keypoints_do_not_decide_the_fit() {
        // 6 background keypoints that stay put and 4 object keypoints that moved 20 cm; the hand
        // acts on the object. The fit follows the object.
        let object: Vec<Point3<f64>> = vec![[0.0, 0.0, 1.0], [0.06, 0.0, 1.0], [0.0, 0.06, 1.02], [0.06, 0.06, 0.98]].into_iter().map(Point3::from).collect();
        let background: Vec<Point3<f64>> = (0..6).map(|k| Point3::new(-0.6 + 0.2 * k as f64, 0.5 + 0.1 * (k % 2) as f64, 1.5 + 0.1 * (k % 3) as f64)).collect();
        let moved = Vector3::new(0.2, 0.0, 0.0);
        let demo_kps: Vec<Option<Point3<f64>>> = object.iter().chain(&background).map(|p| Some(*p)).collect();
        let live: Vec<Option<Point3<f64>>> = object.iter().map(|p| Some(p + moved)).chain(background.iter().map(|p| Some(*p))).collect();
        // The fingertips reach the object (hand_at puts the thumb tip 4 cm along x, 2 cm nearer).
        let hands: Vec<HandPose> = (0..10).map(|t| hand_at(Point3::new(-0.01 * t as f64, 0.0, 1.0 - 0.01 * t as f64), 0.0)).collect();
        let demo = Demonstration { label: "d".into(), keypoints: demo_kps, hands: hands.clone(), times_s: (0..10).map(|t| t as f64).collect() };
        let lp = LivePoints { points: live, weights: vec![1.0; 10] };
        let out = imitate(&[demo], &lp, &GeometricParams::default()).unwrap();
        // Only object keypoints are relevant; background ones are not.
        assert!((1..=4).contains(&out.fits[0].used), "{:?}", out.fits[0]);
        let got = out.hands[0].point(HandJoint::Wrist);
        assert!((got - (hands[0].point(HandJoint::Wrist) + moved)).norm() < 1e-5, "{got} {:?}", out.fits[0]);
    }

    /// A camera looking down 50° onto a table 0.9 m away: the table's normal, the plane, the
    /// point under the optical axis and two unit directions along the table.
    fn table_seen_from_above() -> (nalgebra::Unit<Vector3<f64>>, Plane, Point3<f64>, Vector3<f64>, Vector3<f64>) {
        let n = nalgebra::Unit::new_normalize(Vector3::new(0.0, -50f64.to_radians().sin(), -50f64.to_radians().cos()));
        let centre = Point3::from(-n.into_inner() * 0.9);
        (n, Plane { normal: n, offset: 0.9 }, centre, Vector3::x(), n.cross(&Vector3::x()))
    }

    #[test]
    fn on_the_table_the_yaw_search_turns_the_object_as_the_matches_say() {
        // A camera looking down 50° onto a table 0.9 m away; the same camera in the
        // demonstration and live (the headings agree), the object turned 20° about the table
        // normal and moved 6 cm along the table.
        let (n, table, centre, u, v) = table_seen_from_above();
        let object: Vec<Point3<f64>> = (0..12).map(|k| centre + u * (0.03 * (k % 4) as f64 - 0.045) + v * (0.03 * (k / 4) as f64 - 0.03)).collect();
        let truth = Pose::from_parts(Translation3::from(u * 0.06), UnitQuaternion::identity())
            * Pose::from_parts(Translation3::from(centre.coords), UnitQuaternion::from_axis_angle(&n, 20f64.to_radians()))
            * Pose::from_parts(Translation3::from(-centre.coords), UnitQuaternion::identity());
        let hands: Vec<HandPose> = (0..10).map(|t| hand_at(centre + n.into_inner() * 0.05, t as f64 / 10.0)).collect();
        // Twelve keypoints on the object, two of them matched wrongly.
        let demo = Demonstration { label: "d".into(), keypoints: object.iter().map(|p| Some(*p)).collect(), hands, times_s: (0..10).map(|t| t as f64).collect() };
        let mut live: Vec<Point3<f64>> = object.iter().map(|p| truth * p).collect();
        live[4] += u * 0.2;
        live[9] -= v * 0.15;
        let lp = LivePoints { points: live.into_iter().map(Some).collect(), weights: vec![0.8; 12] };
        let params = GeometricParams { relevance_sigma: 10.0, ..Default::default() };
        let worst = |fit: &DemoFit| object.iter().map(|p| (fit.transform.unwrap() * p - truth * p).norm()).fold(0.0, f64::max);
        let searched = table_aligned_fit(&demo, &table, &table, &lp, &params);
        assert!(worst(&searched) < 0.005, "{searched:?}: {}", worst(&searched));
        assert_eq!(searched.inliers, 10, "{searched:?}");
        // The headings alone leave the object turned: its corners 1–2 cm off.
        let heading = table_aligned_fit(&demo, &table, &table, &lp, &GeometricParams { yaw_search: 0.0, ..params });
        assert!(worst(&heading) > 0.01, "{heading:?}");
    }

    #[test]
    fn a_small_object_keeps_the_headings_yaw() {
        // Six keypoints within 2 cm of a can's axis, matched with a few millimetres of noise,
        // the object only moved: some turn fits the noise a little better, not by a match.
        let (n, table, centre, u, v) = table_seen_from_above();
        let object: Vec<Point3<f64>> = (0..6).map(|k| centre + u * (0.004 * k as f64 - 0.01) + v * (0.02 * (k % 2) as f64 - 0.01) + n.into_inner() * (0.02 * k as f64)).collect();
        let noise = [0.003, -0.002, 0.0025, -0.003, 0.001, -0.0015];
        let live: Vec<Option<Point3<f64>>> = object.iter().zip(noise).map(|(p, e)| Some(p + u * (0.08 + e) + v * (0.05 - e))).collect();
        let hands: Vec<HandPose> = (0..10).map(|t| hand_at(centre + n.into_inner() * 0.05, t as f64 / 10.0)).collect();
        let demo = Demonstration { label: "d".into(), keypoints: object.iter().map(|p| Some(*p)).collect(), hands, times_s: (0..10).map(|t| t as f64).collect() };
        let lp = LivePoints { points: live, weights: vec![0.8; 6] };
        let fit = table_aligned_fit(&demo, &table, &table, &lp, &GeometricParams { relevance_sigma: 10.0, ..Default::default() });
        assert!(fit.transform.unwrap().rotation.angle() < 1e-9, "{fit:?}");
        assert_eq!(fit.inliers, 6);
    }

    #[test]
    fn a_consensus_of_one_keypoint_is_rejected() {
        // Four keypoints matched to four scattered live points: every shift is its own
        // consensus, one keypoint each, so no two agree on where the demonstration lies.
        let (_, table, centre, u, v) = table_seen_from_above();
        let object: Vec<Point3<f64>> = (0..4).map(|k| centre + u * (0.02 * k as f64)).collect();
        let live: Vec<Option<Point3<f64>>> = object.iter().enumerate().map(|(k, p)| Some(p + u * (0.15 * k as f64) + v * (0.2 * (k % 2) as f64))).collect();
        let hands: Vec<HandPose> = (0..10).map(|t| hand_at(centre, t as f64 / 10.0)).collect();
        let demo = Demonstration { label: "d".into(), keypoints: object.iter().map(|p| Some(*p)).collect(), hands, times_s: (0..10).map(|t| t as f64).collect() };
        let lp = LivePoints { points: live.clone(), weights: vec![0.8; 4] };
        let params = GeometricParams { relevance_sigma: 10.0, yaw_search: 0.0, ..Default::default() };
        let fit = table_aligned_fit(&demo, &table, &table, &lp, &params);
        assert_eq!(fit.inliers, 1, "{fit:?}");
        let why = fit.rejected.as_deref().unwrap_or_default();
        assert!(why.contains("only 1 of its 4 keypoints agree"), "{fit:?}");
        // Two of them moved alike: a consensus of two is accepted.
        let mut agreeing = live;
        agreeing[1] = Some(object[1] + (agreeing[0].unwrap() - object[0]));
        let fit = table_aligned_fit(&demo, &table, &table, &LivePoints { points: agreeing, weights: vec![0.8; 4] }, &params);
        assert_eq!((fit.inliers, fit.rejected.as_deref()), (2, None), "{fit:?}");
    }

    #[test]
    fn too_few_live_keypoints_is_a_clear_error() {
        let lp = LivePoints { points: vec![Some(Point3::origin()), None, Some(Point3::origin())], weights: vec![1.0, 1.0, 0.0] };
        let d = Demonstration { label: "d".into(), keypoints: vec![None; 3], hands: vec![HandPose::new(Handedness::Left)], times_s: vec![0.0] };
        let e = imitate(&[d], &lp, &GeometricParams::default()).unwrap_err();
        assert!(e.to_string().contains("only 1 of 3 live keypoints"), "{e}");
        assert!(matches!(imitate(&[], &lp, &GeometricParams::default()), Err(ImitateError::NoDemonstrations)));
    }
}
