//! rpx-build end to end: reproducible roots, no-op rebuilds, incremental growth, parameter
//! changes, failing recordings, the full R+X pipeline, status, explain, gc.
mod compiler_common;
use compiler_common::*;

#[test]
fn builds_are_reproducible_incremental_and_minimal() {
    let ws = Workspace::new(3, 40);
    let first = ws.build("ix1").ok();
    assert!(first.executed() >= 9, "{}", first.stdout);
    assert!(first.summary("clips").parse::<u64>().unwrap() >= 3);
    let root = first.root();
    assert_eq!(root.len(), 64);

    // Same dataset, fresh index: same root.
    let second = ws.build("ix2").ok();
    assert_eq!(second.root(), root);

    // Nothing changed: zero instances executed, and the build says so.
    let noop = ws.build("ix1").ok();
    assert_eq!(noop.executed(), 0, "{}", noop.stdout);
    assert!(noop.stdout.contains("nothing to do"), "{}", noop.stdout);
    assert_eq!(noop.root(), root);

    // One new recording: only its instances run.
    write_recording(&ws.path().join("recordings/rec100.mcap"), 40, 100);
    let grown = ws.build("ix1").ok();
    assert_eq!(grown.stage_executed("ingest"), 1, "{}", grown.stdout);
    assert_eq!(grown.stage_executed("frame_stats"), 1);
    assert_eq!(grown.stage_executed("clips"), 1);
    let new_clips = grown.summary("clips").parse::<u64>().unwrap() - first.summary("clips").parse::<u64>().unwrap();
    assert!(new_clips >= 1);
    assert_eq!(grown.stage_executed("clip_summary"), new_clips, "{}", grown.stdout);
    assert_ne!(grown.root(), root);

    // status: all built.
    let st = ws.run(&["--index", "ix1", "status", "--dataset", "d.toml", "--pipeline", "light.toml"]).ok();
    assert_eq!(st.kv("status")["stale"], "0", "{}", st.stdout);
    assert_eq!(st.kv("status")["missing"], "0");

    // One parameter of one stage: only that stage (and what depends on it) re-runs.
    let p = ws.path().join("light.toml");
    let text = std::fs::read_to_string(&p).unwrap().replace("min_clip_s = 0.5", "min_clip_s = 0.4");
    std::fs::write(&p, text).unwrap();
    let st = ws.run(&["--index", "ix1", "status", "--dataset", "d.toml", "--pipeline", "light.toml"]).ok();
    assert!(st.stdout.contains("stale") && st.stdout.contains("parameter `min_clip_s` 0.5 → 0.4"), "{}", st.stdout);
    assert_eq!(st.kv("status")["stale"], "4", "{}", st.stdout);
    let changed = ws.build("ix1").ok();
    assert_eq!(changed.stage_executed("ingest"), 0, "{}", changed.stdout);
    assert_eq!(changed.stage_executed("frame_stats"), 0);
    assert_eq!(changed.stage_executed("clips"), 4);

    // The index reads back through rpx-core's reader (as the executor will).
    let ix = rpx_core::index::Index::open(&ws.index("ix1"), None).unwrap();
    assert_eq!(ix.root_id().to_string(), changed.root());
    assert!(ix.clips().iter().all(|c| c.seconds() >= 0.4 && c.frames() >= 13));
    let ls = ws.run(&["--index", "ix1", "ls"]).ok();
    assert!(ls.stdout.contains("recordings/rec100.mcap"), "{}", ls.stdout);
    assert_eq!(ls.kv("ls")["clips"].parse::<usize>().unwrap(), ix.clips().len());

    // explain: the chain from a clip back to the recording file.
    let clip = ix.clips()[0].id.to_string();
    let ex = ws.run(&["--index", "ix1", "explain", &clip[..10]]).ok();
    for needle in ["stage `clips`", "stage `frame_stats`", "stage `ingest`", "source", "min_clip_s"] {
        assert!(ex.stdout.contains(needle), "explain lacks {needle}:\n{}", ex.stdout);
    }

    // gc removes what the old parameter produced, keeps the root's tree; verify stays clean.
    let gc = ws.run(&["--index", "ix1", "gc"]).ok();
    assert!(gc.kv("gc")["removed"].parse::<u64>().unwrap() > 0, "{}", gc.stdout);
    let v = ws.run(&["--index", "ix1", "verify"]).ok();
    assert_eq!(v.kv("verify")["problems"], "0");
    let again = ws.build("ix1").ok();
    assert_eq!(again.executed(), 0, "{}", again.stdout);
    assert_eq!(again.root(), changed.root());
}

#[test]
fn a_recording_that_fails_half_way_does_not_stop_the_others() {
    let ws = Workspace::new(3, 40);
    let bad = ws.path().join("recordings/rec001.mcap");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let run = ws.build("ix");
    assert_eq!(run.code, 1, "{}\n{}", run.stdout, run.stderr);
    assert!(run.stdout.contains("failed: recordings/rec001.mcap / ingest"), "{}", run.stdout);
    assert!(run.stdout.contains("rec001.mcap"), "{}", run.stdout);
    assert_eq!(run.stage_executed("ingest"), 2);
    assert_eq!(run.stage_executed("clips"), 2);
    // Nothing built is lost: fixing the file runs only its instances.
    std::fs::write(&bad, &bytes).unwrap();
    let fixed = ws.build("ix").ok();
    assert_eq!(fixed.stage_executed("ingest"), 1, "{}", fixed.stdout);
    assert_eq!(fixed.stage_executed("frame_stats"), 1);
    let st = ws.run(&["--index", "ix", "status", "--dataset", "d.toml", "--pipeline", "light.toml"]).ok();
    assert_eq!(st.kv("status")["missing"], "0");
}

#[test]
fn rplusx_builds_completely_and_a_second_build_does_nothing() {
    let ws = Workspace::new(1, 30);
    let rplusx = rpx::workspace_root().join("pipelines/rplusx.toml");
    let run = ws.run(&["--index", "ix", "build", "--dataset", "d.toml", "--pipeline", rplusx.to_str().unwrap(), "--no-progress"]);
    assert_eq!(run.code, 0, "{}\n{}", run.stdout, run.stderr);
    assert_eq!(run.stage_executed("ingest"), 1);
    assert_eq!(run.stage_executed("hands"), 1);
    let again = ws.run(&["--index", "ix", "build", "--dataset", "d.toml", "--pipeline", rplusx.to_str().unwrap(), "--no-progress"]);
    assert_eq!((again.code, again.executed()), (0, 0), "{}", again.stdout);
    let ix = rpx_core::index::Index::open(&ws.index("ix"), None).unwrap();
    assert!(ix.root().complete);
}
