//! `stabilise` benchmark (prints a table): frames per second of the camera-motion estimator
//! (pyramid, Lucas–Kanade with forward–backward check, masks, RANSAC + refinement, re-seeding),
//! with and without the point-to-plane ICP refinement and the moving-region mask, at 640×480, on frames ray-cast from a
//! textured plane seen by a moving camera, and the pyramidal LK alone. Frames are rendered before timing; decoding the recording is not included.
//!
//! Last rows: the per-clip cost of a clip late in a long recording (3,000 frames 320×240 at
//! 15 fps, synthesised with the recording writer, or `RPX_BENCH_RECORDING=path`, e.g. an
//! `rpx-sim record-human` file): reaching the clip's 60 frames by decoding from frame 0 (what
//! the per-clip stages did) vs `Recording::frames_between` (chunk-index seek), reading alone
//! and reading + stabilising.
use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Vector3;
use rpx_compiler::stages::stabilise::lk::{track_forward_backward, GrayImage, LkParams, Pyramid};
use rpx_compiler::stages::stabilise::{StabiliseParams, Stabiliser};
use rpx_core::camera::CameraIntrinsics;
use rpx_core::geometry::{pose_from_axis_angle, Pose};
use rpx_core::recording::{ColorImage, DepthImage, Recording, RecordingWriter, RgbdFrame, WriterOptions};

fn render(k: &CameraIntrinsics, pose: &Pose) -> (GrayImage, Vec<f32>) {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut depth = vec![0f32; w * h];
    let tex = |x: f64, y: f64| 120.0 + 50.0 * (23.0 * x).sin() * (19.0 * y).cos() + 40.0 * (61.0 * x + 7.0).sin() * (53.0 * y + 3.0).sin();
    let img = GrayImage::from_fn(w, h, |u, v| {
        let d = pose.rotation * Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
        let o = pose.translation.vector;
        let s = (1.2 + 0.3 * o.x - o.z) / (d.z - 0.3 * d.x);
        let p = o + s * d;
        depth[v * w + u] = s as f32;
        tex(p.x, p.y) as f32
    });
    (img, depth)
}

fn main() {
    let k = CameraIntrinsics::pinhole(640, 480, 560.0, 560.0, 319.5, 239.5);
    let n = 40;
    let frames: Vec<(GrayImage, Vec<f32>)> = (0..n)
        .map(|i| {
            let a = i as f64 / (n - 1) as f64;
            render(&k, &pose_from_axis_angle(Vector3::new(0.01 * a, 0.05 * a, 0.02 * a), Vector3::new(0.05 * a, -0.02 * a, 0.03 * a)))
        })
        .collect();
    let hand = [[260.0f32, 200.0], [380.0, 200.0], [380.0, 330.0], [260.0, 330.0]];
    println!("stabilise benchmark: {n} frames 640×480, LK 4 levels 15×15, forward–backward check");
    println!("{:<44} {:>12} {:>12}", "measure", "value", "per frame");
    for (points, icp, moving) in [(200usize, false, false), (400, false, false), (200, true, false), (400, true, false), (200, true, true), (400, true, true)] {
        let base = StabiliseParams::default();
        let mut s = Stabiliser::new(StabiliseParams { points, icp: if icp { base.icp.clone() } else { None }, moving: if moving { base.moving.clone() } else { None }, ..base });
        let t = Instant::now();
        let mut inliers = 0u64;
        for (img, depth) in &frames {
            inliers += s.step(img, depth, &k, &[&hand[..]]).inliers as u64;
        }
        let dt = t.elapsed().as_secs_f64();
        println!("{:<44} {:>8.1} f/s {:>9.1} ms   (mean inliers {})", format!("stabilise, points = {points}, ICP {}{}", if icp { "on" } else { "off" }, if moving { " + moving mask" } else { "" }), n as f64 / dt, dt / n as f64 * 1e3, inliers / n as u64);
    }
    let p = LkParams::default();
    let t = Instant::now();
    let pyrs: Vec<Pyramid> = frames.iter().take(10).map(|(img, _)| Pyramid::new(img, p.levels)).collect();
    let pyr_ms = t.elapsed().as_secs_f64() / 10.0 * 1e3;
    println!("{:<44} {:>12} {:>9.1} ms", "pyramid + gradients (4 levels)", "", pyr_ms);
    let pts: Vec<[f32; 2]> = (0..20).flat_map(|i| (0..20).map(move |j| [30.0 + 29.0 * i as f32, 30.0 + 21.0 * j as f32])).collect();
    let t = Instant::now();
    let mut kept = 0;
    for w in pyrs.windows(2) {
        kept += track_forward_backward(&w[0], &w[1], &pts, &p).iter().filter(|q| q.is_some()).count();
    }
    let dt = t.elapsed().as_secs_f64() / 9.0;
    println!("{:<44} {:>8.0} pt/s {:>9.1} ms   ({} of {} kept)", "LK forward+backward, 400 points", 400.0 / dt, dt * 1e3, kept / 9, pts.len());
    late_clip_rows();
}

fn synthesise(path: &std::path::Path, n: u64) {
    let k = CameraIntrinsics::pinhole(320, 240, 280.0, 280.0, 159.5, 119.5);
    let mut w = RecordingWriter::create(path, WriterOptions::default()).expect("create bench recording");
    for i in 0..n {
        let a = (i % 300) as f64 / 300.0;
        let (img, depth) = render(&k, &pose_from_axis_angle(Vector3::new(0.01 * a, 0.05 * a, 0.02 * a), Vector3::new(0.05 * a, -0.02 * a, 0.03 * a)));
        let color: Vec<u8> = img.data.iter().flat_map(|&g| { let g = g.clamp(0.0, 255.0) as u8; [g, g, g] }).collect();
        let frame = RgbdFrame {
            index: i,
            timestamp_ns: 1_700_000_000_000_000_000 + i * 1_000_000_000 / 15,
            color: ColorImage::new(320, 240, color).expect("colour size"),
            depth: DepthImage::millimetres(320, 240, depth.iter().map(|d| (d * 1000.0) as u16).collect()).expect("depth size"),
            intrinsics: k,
        };
        w.write_frame(&frame).expect("write bench frame");
    }
    w.finish().expect("finish bench recording");
}

fn late_clip_rows() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = match std::env::var("RPX_BENCH_RECORDING") {
        Ok(p) => PathBuf::from(p),
        Err(_) => {
            let p = dir.path().join("long.mcap");
            synthesise(&p, 3000);
            p
        }
    };
    let rec = Recording::open(&path).expect("open bench recording");
    let t = Instant::now();
    let ts: Vec<u64> = rec.frames().expect("frames").map(|f| f.expect("frame").timestamp_ns).collect();
    let full_s = t.elapsed().as_secs_f64();
    let n = ts.len();
    let (a, b) = (n * 9 / 10, (n * 9 / 10 + 59).min(n - 1));
    println!();
    println!("per-clip read of frames {a}..={b} of {n} ({}; a full pass takes {full_s:.2} s)", path.display());
    let before = || -> Vec<RgbdFrame> { rec.frames().expect("frames").take(b + 1).skip(a).map(|f| f.expect("frame")).collect() };
    let after = || -> Vec<RgbdFrame> { rec.frames_between(ts[a], ts[b], a as u64).expect("frames_between").map(|f| f.expect("frame")).collect() };
    let stabilise = |frames: &[RgbdFrame]| {
        let mut s = Stabiliser::new(StabiliseParams::default());
        frames.iter().map(|f| {
            let g = GrayImage::from_rgb(f.color.width as usize, f.color.height as usize, &f.color.data);
            s.step(&g, &f.depth.to_metres(), &f.intrinsics, &[]).inliers as u64
        }).sum::<u64>()
    };
    let mut got = Vec::new();
    for (name, read) in [("frames() from frame 0 (before)", &before as &dyn Fn() -> Vec<RgbdFrame>), ("frames_between (after)", &after)] {
        let t = Instant::now();
        let frames = read();
        let read_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let inliers = stabilise(&frames);
        let stab_s = t.elapsed().as_secs_f64();
        println!("{:<44} {:>9.3} s read {:>9.3} s read + stabilise   ({} frames, {} inliers)", name, read_s, read_s + stab_s, frames.len(), inliers);
        got.push(frames);
    }
    assert_eq!(got[0], got[1], "frames_between differs from frames()");
}
