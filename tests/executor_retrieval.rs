//! Retrieval on a constructed index of captions (MiniLM embeddings, as the compiler stores
//! them): a command finds the clips of its task above the threshold, an unrelated one gets a
//! clear error naming the closest captions. Also prints the cosines behind the default threshold.
mod executor_common;

use rpx_core::index::Index;
use rpx_executor::retrieve::{retrieve, RetrieveError, RetrievalParams};

const CAPTIONS: [(&str, &str); 9] = [
    ("wipe the marker off the table", "wipe"),
    ("wipe the table with a sponge", "wipe"),
    ("wiping the kitchen table clean", "wipe"),
    ("grasp the can on the table", "grasp"),
    ("pick up the phone", "grasp"),
    ("open the box lid", "grasp"),
    ("close the microwave door", "push"),
    ("push the rack into the dishwasher", "push"),
    ("turn on the light switch", "press"),
];

fn index() -> (tempfile::TempDir, Index) {
    let dir = tempfile::tempdir().unwrap();
    executor_common::build(dir.path(), "captions", &[], &CAPTIONS);
    let index = Index::open(dir.path(), None).unwrap();
    (dir, index)
}

#[test]
fn wipe_the_table_finds_the_wipe_clips_and_juggling_finds_nothing() {
    let (_dir, index) = index();
    let params = RetrievalParams { require_demonstration: false, ..Default::default() };
    let e = executor_common::embedder();
    let r = retrieve(&index, e, "wipe the table", &params).unwrap();
    for c in &r.clips {
        eprintln!("{:.3} {:?}", c.score, c.caption);
    }
    assert!(!r.clips.is_empty());
    assert!(r.clips.iter().all(|c| c.caption.contains("wip")), "only wipe clips pass the threshold: {:?}", r.clips);
    assert_eq!(r.clips.len(), 3, "all three wipe clips: {:?}", r.clips);
    assert!(r.clips.windows(2).all(|w| w[0].score >= w[1].score), "best first");
    assert!(r.clips.iter().all(|c| c.score >= params.threshold));
    assert_eq!(r.primitive.as_deref(), Some("wipe"));

    // Z bounds the count.
    let one = retrieve(&index, e, "wipe the table", &RetrievalParams { z: 1, ..params.clone() }).unwrap();
    assert_eq!(one.clips.len(), 1);
    assert_eq!(one.clips[0], r.clips[0]);

    let err = retrieve(&index, e, "juggle three balls", &params).unwrap_err();
    let RetrieveError::NoMatch { ref closest, threshold, .. } = err else { panic!("expected NoMatch, got {err}") };
    eprintln!("juggle: {err}");
    assert_eq!(closest.len(), 3);
    assert!(closest.iter().all(|(_, s)| *s < threshold));
    assert!(err.to_string().contains("closest captions") && err.to_string().contains(&closest[0].0), "{err}");

    // With demonstrations required, a caption-only index says what to build.
    let err = retrieve(&index, e, "wipe the table", &RetrievalParams::default()).unwrap_err();
    assert!(matches!(err, RetrieveError::NoDemonstrations), "{err}");
    assert!(err.to_string().contains("hand3d and descriptors"), "{err}");
}

/// The patch set of a task scene's head-camera render, as the live frame is described.
fn live_view(task: rpx_sim::tasks::TaskKind, seed: u64) -> rpx_executor::keypoints::PatchSet {
    let t = rpx_sim::tasks::TaskInstance::new(task, seed);
    let (w, f, cam) = rpx_sim::observe::render_observation(&t, executor_common::WIDTH, executor_common::HEIGHT).unwrap();
    let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone()).unwrap();
    let d = executor_common::dino().describe(&rgb).unwrap();
    let pts = rpx_executor::keypoints::patch_points(&d.grid, &f.depth_m, &cam.intrinsics(&w), 5.0);
    rpx_executor::keypoints::PatchSet::from_descriptors(d, pts).unwrap()
}

/// Captions like the embedded describer's name no object, so the command's verb picks the
/// primitive and the live view picks the object: "pick up the can" takes the grasp clips
/// (whose captions score below the threshold), and of those the can's rank first when a can
/// is in view and the phone's when a phone is; "close the microwave" finds the push clips
/// however unlike its words their caption is; "juggle three balls" is still refused.
#[test]
fn primitive_from_the_verb_and_the_object_from_the_live_view() {
    use rpx_executor::retrieve::{command_primitive, retrieve_with_view};
    use rpx_executor::sim_demos::DemoClip;
    use rpx_sim::tasks::TaskKind;
    let dir = tempfile::tempdir().unwrap();
    let mut demos: Vec<DemoClip> = [1u64, 2].iter().map(|&s| DemoClip::new(TaskKind::GraspCan, s, "grasp and lift a small red object", "grasp")).collect();
    demos.extend([1u64, 2].iter().map(|&s| DemoClip::new(TaskKind::PickUpPhone, s, "grasp and lift a small black object", "grasp")));
    demos.push(DemoClip::new(TaskKind::CloseMicrowave, 1, "push the small black object", "push"));
    executor_common::build(dir.path(), "mixed", &demos, &[("press the blue button", "press")]);
    let index = Index::open(dir.path(), None).unwrap();
    let e = executor_common::embedder();
    let params = RetrievalParams::default();
    assert_eq!(command_primitive("pick up the can"), Some("grasp"));

    let task_of = |r: &rpx_executor::retrieve::RetrievedClip| demos[r.row].task;
    for (live_task, seed) in [(TaskKind::GraspCan, 9u64), (TaskKind::PickUpPhone, 9)] {
        let live = live_view(live_task, seed);
        let r = retrieve_with_view(&index, e, "pick up the can", &params, Some(&live)).unwrap();
        for c in &r.candidates {
            eprintln!("live {live_task:?}: {:?} score {:.3} caption {:.3} visual {:?}", task_of(c), c.score, c.caption_score, c.visual);
        }
        assert_eq!(r.primitive.as_deref(), Some("grasp"));
        assert_eq!(r.candidates.len(), 4, "every grasp clip is a candidate: {:?}", r.candidates);
        assert!(r.candidates.iter().all(|c| c.visual.is_some() && c.caption_score < params.threshold), "captions alone would have found nothing");
        assert_eq!(task_of(&r.clips[0]), live_task, "the clip of what is in view ranks first: {:?}", r.clips);
        // By sight alone, the best clip shows the object in view, and that object's clips
        // match better on average. The margins are small (measured: visual 0.94–0.98; can in
        // view: can clips 0.978/0.974, phone clips 0.966/0.963; phone in view: 0.978/0.954 vs
        // 0.958/0.939): the patches near the demonstrated fingertips include the table around
        // the object, which every scene shares.
        let best = r.candidates.iter().max_by(|a, b| a.visual.unwrap_or(0.0).total_cmp(&b.visual.unwrap_or(0.0))).unwrap();
        assert_eq!(task_of(best), live_task, "{:?}", r.candidates);
        let (mine, other): (Vec<_>, Vec<_>) = r.candidates.iter().partition(|c| task_of(c) == live_task);
        let mean = |v: &[&rpx_executor::retrieve::RetrievedClip]| v.iter().filter_map(|c| c.visual).sum::<f32>() / v.len() as f32;
        assert!(mean(&mine) > mean(&other) + 0.005, "visual: {} vs {}", mean(&mine), mean(&other));
    }
    let live = live_view(TaskKind::CloseMicrowave, 4);
    let r = retrieve_with_view(&index, e, "close the microwave", &params, Some(&live)).unwrap();
    assert_eq!(r.clips.len(), 1);
    assert_eq!(task_of(&r.clips[0]), TaskKind::CloseMicrowave);
    assert!(r.clips[0].caption_score < params.threshold, "{:?}", r.clips[0]);
    let err = retrieve_with_view(&index, e, "juggle three balls", &params, Some(&live)).unwrap_err();
    assert!(matches!(err, RetrieveError::NoMatch { .. }), "{err}");
}
