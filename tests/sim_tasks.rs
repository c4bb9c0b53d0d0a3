//! The simulated world's tasks: for each of the eight tasks the scripted oracle succeeds and doing
//! nothing (holding still at the ready pose, or an empty plan) fails, on a few seeds, so every
//! success check is shown able both to pass and to fail. 10-seed figures come from
//! `cargo run --release -p rpx-sim --example oracle -- all 10`.
//!
//! Plus: the head camera's rendered depth back-projects onto a task object's known position.
use nalgebra::{Point3, Vector3};
use rpx_sim::camera::RgbdCamera;
use rpx_sim::episode::{oracle_plan, run_episode, EpisodeOptions, Fault, Plan};
use rpx_sim::scene::{HEAD_CAMERA, HEAD_HEIGHT, HEAD_WIDTH};
use rpx_sim::tasks::{TaskInstance, TaskKind};

const SEEDS: std::ops::Range<u64> = 0..3;

fn oracle_succeeds_and_doing_nothing_fails(kind: TaskKind) {
    let opts = EpisodeOptions::default();
    for seed in SEEDS {
        let task = TaskInstance::new(kind, seed);
        let plan = oracle_plan(&task).unwrap_or_else(|e| panic!("{kind} seed {seed}: no oracle plan: {e}"));
        let r = run_episode(&task, &plan, &opts).unwrap();
        assert!(r.check.success, "{kind} seed {seed}: the oracle failed: {}", r.check.detail);
        // Touching the table is allowed for the fingers only; the arm must not hit anything.
        let collisions: Vec<&Fault> = r
            .faults
            .iter()
            .filter(|f| matches!(f, Fault::TableCollision { .. } | Fault::SelfCollision { .. } | Fault::DroppedObject { .. }))
            .collect();
        assert!(collisions.is_empty(), "{kind} seed {seed}: oracle faults {collisions:?}");
        assert!(r.succeeded(), "{kind} seed {seed}: the oracle was obstructed: {:?}", r.obstruction());
        assert!(
            r.tracking_mean.is_finite() && r.tracking_mean <= r.tracking_max && r.tracking_max < 0.3,
            "{kind} seed {seed}: joint tracking mean {} max {} rad",
            r.tracking_mean,
            r.tracking_max
        );
        for (what, plan) in [("holding still", Plan::hold(1.0)), ("an empty plan", Plan::default())] {
            let idle = run_episode(&task, &plan, &opts).unwrap();
            assert!(!idle.check.success, "{kind} seed {seed}: {what} succeeded: {}", idle.check.detail);
        }
    }
}

#[test]
fn grasp_can() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::GraspCan);
}

#[test]
fn grasp_beer() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::GraspBeer);
}

#[test]
fn pick_up_phone() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::PickUpPhone);
}

#[test]
fn open_box() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::OpenBox);
}

#[test]
fn close_microwave() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::CloseMicrowave);
}

#[test]
fn push_rack() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::PushRack);
}

#[test]
fn wipe_marker() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::WipeMarker);
}

#[test]
fn turn_on_light() {
    oracle_succeeds_and_doing_nothing_fails(TaskKind::TurnOnLight);
}

/// In a task scene, the depth the head camera renders at the pixel of the can's top centre
/// back-projects (with the camera's intrinsics and extrinsics) to within 5 mm of that point.
#[test]
fn head_depth_back_projects_onto_the_can_top() {
    for seed in [0, 5] {
        let task = TaskInstance::new(TaskKind::GraspCan, seed);
        let mut w = task.build_world().unwrap();
        let mut cam = RgbdCamera::new(&w, HEAD_CAMERA, HEAD_WIDTH, HEAD_HEIGHT).unwrap();
        let frame = cam.render(&mut w);
        let k = cam.intrinsics(&w);
        let cam_to_base = cam.camera_to_base(&w);
        let can = w.body_id("can").unwrap();
        // The can is a 12.2 cm cylinder: its top face centre is 6.1 cm above its origin.
        let top = (w.world_to_base() * w.body_pose(can)) * Point3::new(0.0, 0.0, 0.061);
        let top_cam = cam_to_base.inverse() * top;
        let [u, v] = k.project([top_cam.x, top_cam.y, top_cam.z]).expect("can top in front of the camera");
        let (ui, vi) = (u.round() as usize, v.round() as usize);
        assert!(ui < frame.width as usize && vi < frame.height as usize, "seed {seed}: can top at ({u}, {v}) is off the image");
        let z = frame.depth_m[vi * frame.width as usize + ui] as f64;
        assert!(z > 0.1, "seed {seed}: no depth at the can top's pixel ({ui}, {vi})");
        let p = cam_to_base * Point3::from(Vector3::from(k.back_project(ui as f64, vi as f64, z)));
        let err = (p - top).norm();
        assert!(err < 0.005, "seed {seed}: back-projected can top {p} is {err:.4} m from the true {top}");
    }
}

/// A gripper driven down through the table is stopped by it: the episode reports the
/// obstruction and, whatever the task check says, no success (an arm swung into the microwave
/// once knocked its door shut and counted).
#[test]
fn an_arm_the_table_stops_is_obstructed() {
    use nalgebra::{Isometry3, Translation3};
    use rpx_sim::episode::{plan_waypoints, OBSTRUCTED_RAD};
    use rpx_sim::tasks::{gripper_down, Waypoint};
    let task = TaskInstance::new(TaskKind::GraspCan, 0);
    let w = task.build_world().unwrap();
    let down = gripper_down(&w);
    let [x, y] = task.xy;
    let at = |z: f64, duration: f64| Waypoint { pose: Isometry3::from_parts(Translation3::new(x, y + 0.15, z), down), gripper: 1.0, duration };
    // From above the table to 40 cm into it, beside the can.
    let plan = plan_waypoints(&w, &[at(task.rest_z() + 0.25, 2.0), at(task.rest_z() - 0.40, 2.0), at(task.rest_z() - 0.40, 1.0)]).unwrap();
    let r = run_episode(&task, &plan, &EpisodeOptions::default()).unwrap();
    let (t, joint, error) = r.obstruction().unwrap_or_else(|| panic!("not obstructed: tracking max {} rad, faults {:?}", r.tracking_max, r.faults));
    assert!(error > OBSTRUCTED_RAD && t > 0.0 && joint < 7, "{t} {joint} {error}");
    assert!(!r.succeeded());
    // Free motion is not: holding the ready pose lags by far less.
    let idle = run_episode(&task, &Plan::hold(1.0), &EpisodeOptions::default()).unwrap();
    assert!(idle.obstruction().is_none(), "{:?}", idle.faults);
}

#[test]
fn stacked_grasp_scenes_stand_the_object_on_a_box_the_oracle_lifts_it_from() {
    use rpx_sim::tasks::STACK_SUPPORT_HEIGHT;
    for kind in [TaskKind::GraspCan, TaskKind::GraspBeer, TaskKind::PickUpPhone] {
        let seed = 1;
        let flat = TaskInstance::new(kind, seed);
        let task = flat.clone().stacked().unwrap();
        assert!(task.is_stacked() && !flat.is_stacked());
        assert!((task.rest_z() - flat.rest_z() - STACK_SUPPORT_HEIGHT).abs() < 1e-12);
        // After settling, the object rests on the box, not on the table.
        let w = task.build_world().unwrap();
        let z = w.body_pose(w.body_id(task.object_body()).unwrap()).translation.z;
        assert!((z - task.rest_z()).abs() < 0.005, "{kind}: object at z {z}, resting height {}", task.rest_z());
        let r = run_episode(&task, &oracle_plan(&task).unwrap(), &EpisodeOptions::default()).unwrap();
        assert!(r.succeeded(), "{kind} stacked: the oracle failed: {} {:?}", r.check.detail, r.faults);
        let idle = run_episode(&task, &Plan::hold(1.0), &EpisodeOptions::default()).unwrap();
        assert!(!idle.check.success, "{kind} stacked: holding still succeeded: {}", idle.check.detail);
    }
    // The fixtures and the marker spot have no stacked scene, and say so.
    let e = TaskInstance::new(TaskKind::WipeMarker, 0).stacked().unwrap_err().to_string();
    assert!(e.contains("wipe_marker") && e.contains("grasp_can, grasp_beer, pick_up_phone"), "{e}");
}
