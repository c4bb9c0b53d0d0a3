//! The `hands` stage on a recording made from real photos: MediaPipe's palm detector and hand
//! landmark model (converted by `make setup`, run through tract) decide the clips.
//!
//! The recording is `scripts/demo_frames.py`'s: 30 frames of a table without hands, 45 frames of
//! a real hand on a table (opencv-doc's handSrc.jpg), 15 frames without hands, at 30 fps.
use std::process::Command;

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{cmd:?} failed:\n{text}");
    text
}

#[test]
fn hands_stage_puts_the_clip_on_the_hand_frames() {
    let root = rpx::workspace_root();
    let python = root.join(".rpx/venv-perception/bin/python");
    assert!(python.exists(), "{} is missing: run `make setup`", python.display());
    let tmp = tempfile::tempdir().unwrap();
    let frames = tmp.path().join("frames");
    run(Command::new(&python).arg(root.join("scripts/demo_frames.py")).arg(&frames));
    std::fs::create_dir(tmp.path().join("photos")).unwrap();
    let rec = tmp.path().join("photos/hand.mcap");
    run(Command::new(rpx::bin("rpx-build")).arg("import-frames").arg(&frames).arg("-o").arg(&rec).args(["--fps", "30"]));
    let dataset = tmp.path().join("photos.toml");
    std::fs::write(&dataset, "name = \"photos\"\nrecordings = [\"photos/*.mcap\"]\n").unwrap();
    let index = tmp.path().join("index");
    let build = run(Command::new(rpx::bin("rpx-build"))
        .current_dir(&root)
        .arg("--index")
        .arg(&index)
        .arg("build")
        .arg("--dataset")
        .arg(&dataset)
        .arg("--pipeline")
        .arg(root.join("pipelines/rplusx.toml"))
        .args(["--no-progress"]));
    assert!(build.contains("clips=1 "), "{build}");

    let ix = rpx_core::index::Index::open(&index, Some("photos")).unwrap();
    let clips = ix.clips();
    assert_eq!(clips.len(), 1, "{clips:?}");
    let c = &clips[0];
    // The hand is in frames 30..=74; allow the tracker a frame of slack at either end.
    assert!((29..=31).contains(&c.first_frame), "{c:?}");
    assert!((73..=75).contains(&c.last_frame), "{c:?}");
    // hand3d lifted the model's landmarks with the depth (a table plane 0.55–0.8 m away): every
    // frame from the hand's first measurement (lead_in = "drop"; at most a frame after the
    // clip's start here) to the clip's end has 21 joints in front of the first camera, at the
    // table's depth.
    let m = ix.trajectory(c).unwrap().expect("hand3d's trajectory is in the clip table");
    assert_eq!(m.frames.last().copied(), Some(c.last_frame), "{:?}", m.frames);
    assert!(m.frames.first().is_some_and(|&f| (c.first_frame..=c.first_frame + 1).contains(&f)), "{:?} ({c:?})", m.frames);
    assert_eq!(m.joints.len(), m.frames.len());
    assert!(m.measured.iter().filter(|&&b| b).count() * 10 >= m.measured.len() * 9, "{:?}", m.measured);
    for j in m.joints.iter().flatten() {
        assert!(j.iter().all(|v| v.is_finite()) && (0.45..=0.95).contains(&j[2]), "{j:?}");
    }

    // A sparser palm search (every 4th frame while no hand is tracked: 0, 4, …, 28, 32, so the
    // hand entering at frame 30 is first found at 32 and followed back to 30) and segments of 50
    // frames (the second starts at 50, in the middle of the hand, with a fresh search): the same
    // clip, as fully measured.
    let sparse = tmp.path().join("sparse.toml");
    let text = std::fs::read_to_string(root.join("pipelines/rplusx.toml")).unwrap();
    assert!(text.contains("search_interval = 3, segment_frames = 300"), "pipelines/rplusx.toml's hands parameters changed: update this test");
    std::fs::write(&sparse, text.replace("search_interval = 3, segment_frames = 300", "search_interval = 4, segment_frames = 50")).unwrap();
    let sparse_index = tmp.path().join("sparse-index");
    let build = run(Command::new(rpx::bin("rpx-build")).current_dir(&root).arg("--index").arg(&sparse_index).arg("build").arg("--dataset").arg(&dataset).arg("--pipeline").arg(&sparse).args(["--no-progress"]));
    assert!(build.contains("clips=1 "), "{build}");
    let ix = rpx_core::index::Index::open(&sparse_index, Some("photos")).unwrap();
    let s = &ix.clips()[0];
    assert!((29..=31).contains(&s.first_frame) && (73..=75).contains(&s.last_frame), "{s:?} (every frame searched: {c:?})");
    let m = ix.trajectory(s).unwrap().expect("trajectory");
    assert!(m.measured.iter().filter(|&&b| b).count() * 10 >= m.measured.len() * 9, "{:?}", m.measured);

    // The user's own model file for a role: its hash enters the addresses, so `hands` and what
    // depends on it run again, and nothing upstream does.
    let build_with = |extra: &[&str]| {
        let mut cmd = Command::new(rpx::bin("rpx-build"));
        cmd.current_dir(&root).arg("--index").arg(&index).arg("build").arg("--dataset").arg(&dataset);
        cmd.arg("--pipeline").arg(root.join("pipelines/rplusx.toml")).args(["--no-progress"]).args(extra);
        cmd.output().expect("run rpx-build")
    };
    let lite = root.join(".rpx/models/hand_landmark_lite.onnx");
    let lite_arg = format!("hand_landmarks={}", lite.display());
    let out = build_with(&["--model", &lite_arg]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let executed = |stage: &str| -> u64 {
        let line = text.lines().find(|l| l.split_whitespace().next() == Some(stage)).unwrap_or_else(|| panic!("no `{stage}` row in\n{text}"));
        line.split_whitespace().nth(2).and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("bad row {line}"))
    };
    assert_eq!(executed("ingest"), 0, "{text}");
    assert_eq!(executed("hands"), 1, "{text}");
    assert_eq!(executed("clips"), 1, "{text}");
    assert!(text.contains("clips=1 "), "the lite model finds the same hand stretch:\n{text}");

    let bad = build_with(&["--model", "dino_v9=/nonexistent.onnx"]);
    let err = String::from_utf8_lossy(&bad.stderr).to_string();
    assert!(!bad.status.success());
    assert!(err.contains("--model dino_v9"), "{err}");
    let bad = build_with(&["--model", &format!("no_such_role={}", lite.display())]);
    let err = String::from_utf8_lossy(&bad.stderr).to_string();
    assert!(err.contains("no stage of") && err.contains("hand_landmarks"), "{err}");
}
