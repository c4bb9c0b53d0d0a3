//! Development check of the `stabilise` estimator on the clips of a compiled synthetic
//! recording, against its ground truth, without running the whole evaluation:
//! `cargo run --release -p rpx-compiler --example stab_clips -- RECORDING.mcap INDEX_DIR [DATASET]`.
//! Clip spans come from the index (so they are the clips the compiler found), hands from the
//! recording's `/device/hands`, the truth from `/groundtruth/camera_pose`. Prints per-clip ATE
//! (translation RMS / max, rotation RMS) of the estimate relative to each clip's first frame,
//! exactly as `rpx-eval` computes it, and the pooled RMS. `STAB_NO_MOVING=1` turns the
//! moving-region mask off for comparison, `STAB_NO_PHOTO=1` the photometric step (`STAB_CLEARANCE` its hand clearance); `STAB_MARGIN` sets `hand_margin_px` (default 30, the
//! synthetic pipeline's).
use std::collections::HashMap;
use std::path::PathBuf;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use rpx_compiler::stages::hands::device_hand;
use rpx_compiler::stages::stabilise::lk::GrayImage;
use rpx_compiler::stages::stabilise::{clip_hand_masks, StabiliseParams, Stabiliser};
use rpx_core::index::Index;
use rpx_core::recording::ground_truth::{GroundTruth, GroundTruthReader};
use rpx_core::recording::{DeviceSample, Recording};

fn iso_xyzw(q: [f64; 4], t: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(args.len() >= 3, "usage: stab_clips RECORDING.mcap INDEX_DIR [DATASET]");
    let rec_path = PathBuf::from(&args[1]);
    let index = Index::open(&PathBuf::from(&args[2]), Some(args.get(3).map(String::as_str).unwrap_or("synthetic")))?;
    let mut truth: HashMap<u64, Isometry3<f64>> = HashMap::new();
    for gt in GroundTruthReader::open(&rec_path)? {
        if let GroundTruth::CameraPose(p) = gt? {
            truth.insert(p.timestamp_ns, iso_xyzw(p.pose.orientation, p.pose.position));
        }
    }
    let rec = Recording::open(&rec_path)?;
    let mut samples = Vec::new();
    for s in rec.device_streams()? {
        if let DeviceSample::Hands(h) = s? {
            samples.push(h);
        }
    }
    samples.sort_by_key(|s| s.timestamp_ns);
    let frames: Vec<_> = rec.frames()?.collect::<Result<Vec<_>, _>>()?;
    let margin: f32 = std::env::var("STAB_MARGIN").ok().and_then(|s| s.parse().ok()).unwrap_or(30.0);
    let mut params = StabiliseParams { hand_margin_px: margin, ..StabiliseParams::default() };
    let env = |k: &str| std::env::var(k).ok().and_then(|s| s.parse::<f64>().ok());
    if let Some(m) = params.moving.as_mut() {
        m.min_residual_m = env("STAB_MINRES").unwrap_or(m.min_residual_m);
        m.max_fraction = env("STAB_MAXFRAC").unwrap_or(m.max_fraction);
        m.cells_across = env("STAB_CELLS").map_or(m.cells_across, |c| c as usize);
    }
    if std::env::var("STAB_NO_MOVING").is_ok() {
        params.moving = None;
    }
    if std::env::var("STAB_NO_PHOTO").is_ok() {
        params.photometric = None;
    }
    if let (Some(c), Some(pp)) = (env("STAB_CLEARANCE"), params.photometric.as_mut()) {
        pp.hand_clearance = c;
    }
    let (mut all_t, mut all_r) = (Vec::new(), Vec::new());
    let t0 = std::time::Instant::now();
    let mut nframes = 0;
    let only: Option<u32> = std::env::var("STAB_CLIP").ok().and_then(|s| s.parse().ok());
    for clip in index.clips() {
        if only.is_some_and(|c| c != clip.index) {
            continue;
        }
        let (a, b) = (clip.first_frame as usize, clip.last_frame as usize);
        let hands: Vec<Vec<Vec<[f32; 2]>>> = frames[a..=b]
            .iter()
            .map(|f| {
                let i = samples.partition_point(|s| s.timestamp_ns < f.timestamp_ns);
                let near = [i.checked_sub(1), Some(i)].into_iter().flatten().filter_map(|j| samples.get(j)).filter(|s| s.timestamp_ns.abs_diff(f.timestamp_ns) <= 50_000_000).min_by_key(|s| s.timestamp_ns.abs_diff(f.timestamp_ns));
                near.map(|s| s.hands.iter().filter_map(|h| device_hand(h, &f.intrinsics)).map(|h| h.image_landmarks.iter().map(|l| [l[0], l[1]]).collect()).collect()).unwrap_or_default()
            })
            .collect();
        let mut s = Stabiliser::new(params.clone());
        let first = truth[&frames[a].timestamp_ns];
        let (mut et, mut er) = (Vec::new(), Vec::new());
        let mut worst = (0usize, 0f64);
        for (j, f) in frames[a..=b].iter().enumerate() {
            let gray = GrayImage::from_rgb(f.color.width as usize, f.color.height as usize, &f.color.data);
            let hand_px = clip_hand_masks(&hands, j);
            let refs: Vec<&[[f32; 2]]> = hand_px.iter().map(|v| v.as_slice()).collect();
            let r = s.step(&gray, &f.depth.to_metres(), &f.intrinsics, &refs);
            let gt = first.inverse() * truth[&f.timestamp_ns];
            let e = (r.pose.translation.vector - gt.translation.vector).norm();
            if e > worst.1 {
                worst = (j, e);
            }
            et.push(e);
            er.push(r.pose.rotation.angle_to(&gt.rotation).to_degrees());
            if std::env::var("STAB_VERBOSE").is_ok() {
                let d = (r.pose.translation.vector - gt.translation.vector) * 100.0;
                println!("  {j:3} err {:.2} cm ({:+.1} {:+.1} {:+.1}) {:.2}° tracked {} inl {} icp {} held {} refined {} dyn {:.2} free {}", e * 100.0, d.x, d.y, d.z, er[er.len() - 1], r.tracked, r.inliers, r.icp_inliers, r.held, r.refined, r.dynamic_fraction, r.free_dims);
            }
            if std::env::var("STAB_DUMP").is_ok() {
                // Grey | depth | moving mask (white) over the hand mask input (grey), side by side.
                let (w, h) = (gray.width, gray.height);
                let depth = f.depth.to_metres();
                let mm = s.moving_mask();
                let img = image::GrayImage::from_fn(3 * w as u32, h as u32, |x, y| {
                    let (x, y) = (x as usize, y as usize);
                    let v = match x / w {
                        0 => gray.data[y * w + x].clamp(0.0, 255.0),
                        1 => (depth[y * w + x - w] * 120.0).clamp(0.0, 255.0),
                        _ => if mm.is_some_and(|m| m.contains(x - 2 * w, y)) { 255.0 } else { gray.data[y * w + x - 2 * w] * 0.4 },
                    };
                    image::Luma([v as u8])
                });
                let _ = std::fs::create_dir_all("/tmp/stabdump");
                let _ = img.save(format!("/tmp/stabdump/c{}_{j:03}.png", clip.index));
            }
            nframes += 1;
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        println!(
            "clip {} frames {a}..={b} ({}): ATE {:.3} cm RMS, max {:.3} cm (frame {}), {:.3}° RMS",
            clip.index,
            b - a + 1,
            rms(&et) * 100.0,
            worst.1 * 100.0,
            worst.0,
            rms(&er)
        );
        all_t.extend(et);
        all_r.extend(er);
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    println!("pooled: ATE {:.3} cm RMS, {:.3}° RMS over {} frames; {:.1} frames/s", rms(&all_t) * 100.0, rms(&all_r), all_t.len(), nframes as f64 / t0.elapsed().as_secs_f64());
    Ok(())
}
