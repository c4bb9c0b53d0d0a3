//! Live alignment against the ground truth: how far the executor's demonstration → live fits
//! are from the true ones, the quantity that decides whether a carried hand trajectory reaches
//! the object.
//!
//! For an episode (task scene and seed) the executor's steps up to imitation run in-process
//! ([`rpx_executor::pipeline::imitate_command`], the same defaults as `rpx-exec --imitate
//! geometric -z 10`) on the rendered live frame. Each demonstration `c`'s fit `T_c` (its first
//! camera → the live camera) is compared with the true one,
//! `T*_c = T_cam_live⁻¹ · T_obj_live · T_obj_c⁻¹ · T_cam_c` (the oracle's alignment,
//! [`crate::oracle::LiveScene::from_demo`]), at the demonstration's task object: the object's
//! origin in the demonstration's first camera, `p_c`, goes to `T_c p_c`, and truly to the live
//! object's origin `p*` (the same point for every demonstration). The combined error is that of
//! the fit weights' mean, `|Σ w_c T_c p_c − p*|`: where the imitated trajectory is centred.
//!
//! ```
//! use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
//! use rpx_eval::alignment::fit_error;
//! let truth = Isometry3::from_parts(Translation3::new(0.1, 0.0, 0.0), UnitQuaternion::identity());
//! let fit = Isometry3::from_parts(Translation3::new(0.13, 0.04, 0.0), UnitQuaternion::identity());
//! let (cm, deg) = fit_error(&fit, &truth, &Point3::new(0.0, 0.0, 1.0));
//! assert!((cm - 5.0).abs() < 1e-9 && deg.abs() < 1e-9);
//! ```
use nalgebra::{Isometry3, Point3, Vector3};
use rpx_core::index::Index;
use rpx_executor::pipeline::{imitate_command, Config, Models};
use serde::{Deserialize, Serialize};

use crate::evaluate::ClipLabel;
use crate::oracle::LiveScene;
use crate::truth::Truth;

/// One demonstration's fit in one episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DemoAlignment {
    /// `recording#clip`.
    pub clip: String,
    /// Keypoint pairs with a point on both sides, and the fit's inliers among them.
    pub pairs: usize,
    pub inliers: usize,
    /// Kept in the combination (not rejected).
    pub accepted: bool,
    pub weight: f64,
    /// Distance between the fitted and the true position of the demonstration's object in the
    /// live camera, cm; and the angle between the fitted and the true rotation, degrees.
    pub error_cm: Option<f64>,
    pub rotation_deg: Option<f64>,
    /// Keypoint pairs whose live match lies within [`TRUE_MATCH_M`] of where the true alignment
    /// puts the demonstration's keypoint: the right matches a fit could have found.
    #[serde(default)]
    pub true_matches: Option<usize>,
}

/// A live keypoint match within this of its true position counts as right, metres (the fits'
/// inlier distance).
pub const TRUE_MATCH_M: f64 = 0.03;

/// One retrieval candidate of an episode (a clip of the command's primitive) with its
/// ground-truth task: what the visual match ranked, and whether it was kept.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Candidate {
    /// `recording#clip`.
    pub clip: String,
    /// The clip's ground-truth task (best-overlapping segment), `None` outside every segment.
    pub task: Option<String>,
    /// Visual match against the live frame (mean best-match cosine), when there was a view.
    pub visual: Option<f32>,
    /// Among the retrieved clips.
    pub retrieved: bool,
}

/// One episode: the live scene of `task` at `seed`, through one index.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeAlignment {
    /// `index` (perceived) or `oracle` (true hands and camera poses).
    pub index: String,
    pub task: String,
    pub seed: u64,
    pub demos: Vec<DemoAlignment>,
    /// Retrieval with the live view: every candidate clip, best first.
    #[serde(default)]
    pub candidates: Vec<Candidate>,
    /// Clips of the episode's task in the index (the relevant ones for recall).
    #[serde(default)]
    pub relevant: usize,
    /// Error of the weighted mean of the accepted fits at the live object, cm.
    pub combined_cm: Option<f64>,
    /// Why the steps stopped before imitating (no demonstrations combined).
    pub error: Option<String>,
}

/// Per index: how the fits compare with the truth, over all episodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AlignmentSummary {
    pub index: String,
    pub episodes: usize,
    /// Demonstrations fitted (a transform, accepted or not) and accepted.
    pub fitted: usize,
    pub accepted: usize,
    /// Median error at the object of the fitted and of the accepted demonstrations, cm.
    pub median_fitted_cm: Option<f64>,
    pub median_accepted_cm: Option<f64>,
    /// Fraction of the fitted demonstrations within 2 cm of the truth at the object.
    pub fitted_within_2cm: Option<f64>,
    /// Keypoint pairs over all demonstrations, and those whose live match is right
    /// ([`DemoAlignment::true_matches`]).
    #[serde(default)]
    pub pairs: usize,
    #[serde(default)]
    pub true_matches: usize,
    /// Median rotation error of the fitted demonstrations, degrees.
    pub median_rotation_deg: Option<f64>,
    /// Retrieval with the live view, pooled over the episodes that retrieved: retrieved clips of
    /// the episode's task over retrieved clips, and over the index's clips of that task.
    #[serde(default)]
    pub retrieval_precision: Option<f64>,
    #[serde(default)]
    pub retrieval_recall: Option<f64>,
    /// Median combined error at the live object, cm, over the episodes that imitated.
    pub median_combined_cm: Option<f64>,
    /// Episodes whose combined error is within 2 cm.
    pub combined_within_2cm: usize,
    pub imitated: usize,
}

/// Everything [`measure`] found.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Alignment {
    pub summaries: Vec<AlignmentSummary>,
    pub episodes: Vec<EpisodeAlignment>,
}

/// Distance (cm) between `fit · p` and `truth · p`, and the angle (degrees) between their
/// rotations.
pub fn fit_error(fit: &Isometry3<f64>, truth: &Isometry3<f64>, p: &Point3<f64>) -> (f64, f64) {
    ((fit * p - truth * p).norm() * 100.0, fit.rotation.angle_to(&truth.rotation).to_degrees())
}

/// The true demonstration → live transform of the clip `label` (`recording#index`) and its
/// object's origin in its first camera: `None` when the truth has no object pose in the clip.
fn true_alignment(index: &Index, truth: &Truth, label: &str, live: &LiveScene) -> Option<(Isometry3<f64>, Point3<f64>)> {
    let clip = index.clips().iter().find(|c| format!("{}#{}", c.recording, c.index) == label)?;
    let doc = index.trajectory(clip).ok()??;
    let first = truth.frame_at(*doc.timestamps_ns.first()?)?;
    let object = doc.timestamps_ns.iter().filter_map(|t| truth.frame_at(*t)).find_map(|f| f.object)?;
    Some((live.from_demo(&first.camera, &object), first.camera.inverse() * Point3::from(object.translation.vector)))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// One episode through `index` (named `name`): the steps up to imitation on the rendered live
/// frame of `task` at `seed` (`size` pixels), each fit against the truth.
#[allow(clippy::too_many_arguments)]
pub fn episode(name: &str, index: &Index, models: &Models, truth: &Truth, labels: &[ClipLabel], task: &str, command: &str, seed: u64, size: (u32, u32)) -> EpisodeAlignment {
    let task_of = |clip: &str| labels.iter().find(|l| l.clip == clip).and_then(|l| l.task.clone());
    let relevant = labels.iter().filter(|l| l.task.as_deref() == Some(task)).count();
    let mut out = EpisodeAlignment { index: name.into(), task: task.into(), seed, demos: vec![], candidates: vec![], relevant, combined_cm: None, error: None };
    let prepared = (|| -> Result<_, String> {
        let live = crate::run::live_scene(task, seed)?;
        let sim = rpx_executor::backend::sim::SimBackend::new(task, seed).map_err(|e| e.to_string())?;
        let obs = sim.observe(size.0, size.1).map_err(|e| e.to_string())?;
        Ok((live, obs))
    })();
    let (live, obs) = match prepared {
        Ok(p) => p,
        Err(e) => {
            out.error = Some(format!("live scene: {e}"));
            return out;
        }
    };
    let imitated = match imitate_command(index, models, &obs, command, &Config::default(), &mut |_| {}) {
        Ok(i) => i,
        Err(e) => {
            out.error = Some(e.to_string());
            return out;
        }
    };
    let label = |recording: &str, i: u32| format!("{recording}#{i}");
    let kept: Vec<String> = imitated.retrieval.clips.iter().map(|c| label(&c.recording, c.index)).collect();
    // Without a primitive the caption cosine decided and the retrieved clips are the candidates.
    let ranked = if imitated.retrieval.candidates.is_empty() { &imitated.retrieval.clips } else { &imitated.retrieval.candidates };
    out.candidates = ranked
        .iter()
        .map(|c| {
            let clip = label(&c.recording, c.index);
            Candidate { task: task_of(&clip), retrieved: kept.contains(&clip), visual: c.visual, clip }
        })
        .collect();
    let target = live.camera.inverse() * Point3::from(live.object.translation.vector);
    let mut mean = Vector3::zeros();
    let mut wsum = 0.0;
    for (f, demo) in imitated.imitation.fits.iter().zip(&imitated.demos) {
        let mut d = DemoAlignment { clip: f.label.clone(), pairs: f.pairs, inliers: f.inliers, accepted: f.rejected.is_none(), weight: f.weight, error_cm: None, rotation_deg: None, true_matches: None };
        let truth_fit = true_alignment(index, truth, &f.label, &live);
        if let Some((truth_t, _)) = &truth_fit {
            let right = demo.keypoints.iter().zip(&imitated.live_keypoints).filter(|(a, l)| matches!((a, l.point), (Some(a), Some(b)) if (truth_t * a - b).norm() <= TRUE_MATCH_M)).count();
            d.true_matches = Some(right);
        }
        if let (Some(t), Some((truth_t, p))) = (&f.transform, truth_fit) {
            let (cm, deg) = fit_error(t, &truth_t, &p);
            d.error_cm = Some(cm);
            d.rotation_deg = Some(deg);
            if d.accepted {
                mean += (t * p).coords * f.weight;
                wsum += f.weight;
            }
        }
        out.demos.push(d);
    }
    if wsum > 0.0 {
        out.combined_cm = Some((mean / wsum - target.coords).norm() * 100.0);
    }
    out
}

/// The summary of `episodes` of one index.
pub fn summarise(name: &str, episodes: &[&EpisodeAlignment]) -> AlignmentSummary {
    let fitted: Vec<&DemoAlignment> = episodes.iter().flat_map(|e| &e.demos).filter(|d| d.error_cm.is_some()).collect();
    let errs = |only_accepted: bool| fitted.iter().filter(|d| d.accepted || !only_accepted).filter_map(|d| d.error_cm).collect::<Vec<_>>();
    let all = errs(false);
    let combined: Vec<f64> = episodes.iter().filter_map(|e| e.combined_cm).collect();
    let retrieved = |e: &&EpisodeAlignment| e.candidates.iter().filter(|c| c.retrieved).count();
    let right = |e: &&EpisodeAlignment| e.candidates.iter().filter(|c| c.retrieved && c.task.as_deref() == Some(&e.task)).count();
    let (n_retrieved, n_right, n_relevant) = episodes.iter().filter(|e| retrieved(e) > 0).fold((0, 0, 0), |(a, b, c), e| (a + retrieved(e), b + right(e), c + e.relevant));
    AlignmentSummary {
        index: name.into(),
        episodes: episodes.len(),
        fitted: fitted.len(),
        accepted: fitted.iter().filter(|d| d.accepted).count(),
        median_fitted_cm: median(all.clone()),
        median_accepted_cm: median(errs(true)),
        fitted_within_2cm: (!all.is_empty()).then(|| all.iter().filter(|&&e| e <= 2.0).count() as f64 / all.len() as f64),
        pairs: episodes.iter().flat_map(|e| &e.demos).filter(|d| d.true_matches.is_some()).map(|d| d.pairs).sum(),
        true_matches: episodes.iter().flat_map(|e| &e.demos).filter_map(|d| d.true_matches).sum(),
        median_rotation_deg: median(fitted.iter().filter_map(|d| d.rotation_deg).collect()),
        retrieval_precision: (n_retrieved > 0).then(|| n_right as f64 / n_retrieved as f64),
        retrieval_recall: (n_relevant > 0).then(|| n_right as f64 / n_relevant as f64),
        median_combined_cm: median(combined.clone()),
        combined_within_2cm: combined.iter().filter(|&&e| e <= 2.0).count(),
        imitated: combined.len(),
    }
}

/// Every task × seed through each `(name, index)`; progress to stderr.
pub fn measure(indexes: &[(&str, &Index)], truth: &Truth, labels: &[ClipLabel], tasks: &[(String, String)], seeds: &[u64], size: (u32, u32)) -> Result<Alignment, String> {
    let models = Models::from_env().map_err(|e| format!("loading the executor's models: {e}"))?;
    let mut out = Alignment::default();
    for (name, index) in indexes {
        for (task, command) in tasks {
            for &seed in seeds {
                eprintln!("rpx-eval: alignment [{name}] {task} seed {seed}");
                out.episodes.push(episode(name, index, &models, truth, labels, task, command, seed, size));
            }
        }
        let mine: Vec<&EpisodeAlignment> = out.episodes.iter().filter(|e| e.index == *name).collect();
        out.summaries.push(summarise(name, &mine));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn a_rotation_error_moves_the_object_by_its_lever_arm() {
        let truth = Isometry3::identity();
        let fit = Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.0, 0.0, 10f64.to_radians()));
        let (cm, deg) = fit_error(&fit, &truth, &Point3::new(0.5, 0.0, 0.0));
        assert!((deg - 10.0).abs() < 1e-9);
        assert!((cm - 100.0 * 2.0 * 0.5 * (5f64.to_radians()).sin()).abs() < 1e-9, "{cm}");
    }

    #[test]
    fn the_summary_counts_fits_within_two_centimetres() {
        let d = |e: f64, accepted: bool| DemoAlignment { clip: "r#0".into(), pairs: 8, inliers: 3, accepted, weight: 0.5, error_cm: Some(e), rotation_deg: Some(1.0), true_matches: Some(2) };
        let cand = |clip: &str, task: &str, retrieved: bool| Candidate { clip: clip.into(), task: Some(task.into()), visual: Some(0.5), retrieved };
        let a = EpisodeAlignment { index: "index".into(), task: "t".into(), seed: 0, demos: vec![d(1.0, true), d(9.0, false)], candidates: vec![cand("r#0", "t", true), cand("r#1", "u", true), cand("r#2", "t", false)], relevant: 2, combined_cm: Some(1.5), error: None };
        let b = EpisodeAlignment { index: "index".into(), task: "t".into(), seed: 1, demos: vec![d(3.0, true)], candidates: vec![cand("r#0", "t", true)], relevant: 2, combined_cm: Some(3.0), error: None };
        let c = EpisodeAlignment { index: "index".into(), task: "t".into(), seed: 2, demos: vec![], candidates: vec![], relevant: 2, combined_cm: None, error: Some("no clip".into()) };
        let s = summarise("index", &[&a, &b, &c]);
        assert_eq!((s.episodes, s.fitted, s.accepted, s.imitated, s.combined_within_2cm), (3, 3, 2, 2, 1));
        assert_eq!(s.median_fitted_cm, Some(3.0));
        assert_eq!(s.median_accepted_cm, Some(2.0));
        assert!((s.fitted_within_2cm.unwrap() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.median_combined_cm, Some(2.25));
        assert_eq!((s.pairs, s.true_matches), (24, 6));
        // Retrieved 3 clips, 2 of the task; 4 relevant over the two episodes that retrieved.
        assert!((s.retrieval_precision.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.retrieval_recall.unwrap() - 0.5).abs() < 1e-12);
    }
}
