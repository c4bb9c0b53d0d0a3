//! The KAT imitator's retry loop against a real HTTP/1.1 chat-completions server on loopback (a
//! `TcpListener` thread in this process that speaks the OpenAI JSON; its answer is computed from
//! each request). The whole path runs: prompt → `rpx_models::openai` client → HTTP → answer →
//! parse → validate → retry with a higher temperature and a new seed → rebuilt hands.
//!
//! The "valid" answer is what a perfect in-context imitator would write for a live scene that is
//! a demonstration moved rigidly: the stand-in copies the last example's trajectory from the
//! prompt it received. The imitated hands must then land on the demonstration's hands moved the
//! same way (within the prompt's 1 mm precision) — which checks the normalisation and its undoing,
//! not only the plumbing.
//!
//! The real local LLM (llama.cpp's server with SmolLM2-135M) runs in tests/executor_e2e.rs.
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::sync::mpsc;

use nalgebra::{Point3, Vector3};
use rpx_core::geometry::Pose;
use rpx_core::hand::{HandJoint, HandPose, Handedness, NUM_JOINTS};
use rpx_executor::imitate::kat::{imitate, KatError, KatParams, Workspace};
use rpx_executor::imitate::{Demonstration, LivePoints};
use rpx_models::openai::ChatConfig;
use serde_json::Value;

/// Serve chat completions: `answer(i, request_body)` is the text of answer `i`. Every request
/// body is sent back on the channel.
fn serve(answer: impl Fn(usize, &Value) -> String + Send + 'static) -> (String, mpsc::Receiver<Value>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let url = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut n = 0;
        for stream in listener.incoming() {
            let Ok(stream) = stream else { return };
            let mut reader = BufReader::new(stream.try_clone().expect("clone stream"));
            let mut stream = stream;
            // Requests on this connection until the client closes it (ureq keeps it alive).
            loop {
                let mut request_line = String::new();
                if reader.read_line(&mut request_line).unwrap_or(0) == 0 {
                    break;
                }
                assert!(request_line.starts_with("POST /v1/chat/completions "), "{request_line}");
                let mut len = 0usize;
                loop {
                    let mut l = String::new();
                    reader.read_line(&mut l).expect("header line");
                    let l = l.trim_end();
                    if l.is_empty() {
                        break;
                    }
                    if let Some((k, v)) = l.split_once(':') {
                        if k.trim().eq_ignore_ascii_case("content-length") {
                            len = v.trim().parse().expect("content length");
                        }
                    }
                }
                let mut body = vec![0u8; len];
                reader.read_exact(&mut body).expect("body");
                let body: Value = serde_json::from_slice(&body).expect("request is JSON");
                let text = answer(n, &body);
                n += 1;
                let _ = tx.send(body);
                let reply = serde_json::json!({
                    "id": "chatcmpl-kat", "object": "chat.completion", "model": "loopback-llm",
                    "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
                })
                .to_string();
                let msg = format!("HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{reply}", reply.len());
                if stream.write_all(msg.as_bytes()).is_err() {
                    break;
                }
            }
        }
    });
    (url, rx)
}

/// The last assistant message of the prompt: the trajectory of the example nearest the query.
fn last_example(body: &Value) -> String {
    body["messages"].as_array().expect("messages").iter().rev().find(|m| m["role"] == "assistant").expect("an example")["content"].as_str().expect("text").to_string()
}

fn hand(at: Point3<f64>, t: f64) -> HandPose {
    // A hand-sized, non-degenerate pose that closes over time (index tip towards the thumb tip).
    let pts: [Point3<f64>; NUM_JOINTS] = std::array::from_fn(|j| at + Vector3::new(0.012 * (j % 5) as f64, 0.01 * (j / 5) as f64, -0.004 * j as f64));
    let mut h = HandPose::from_points(Handedness::Right, &pts);
    let thumb = h.point(HandJoint::ThumbTip);
    let tip = thumb + Vector3::new(0.0, 0.08 - 0.05 * t, 0.01);
    h.joints[HandJoint::IndexTip.index()] = [tip.x as f32, tip.y as f32, tip.z as f32];
    h
}

/// One demonstration in its own camera frame and the live scene: the same keypoints moved by
/// `live_from_demo`. Returns the demo, the live points, and the demo's hands moved to the live frame.
fn scene(live_from_demo: &Pose) -> (Demonstration, LivePoints, Vec<HandPose>) {
    let kps: Vec<Point3<f64>> = (0..8).map(|k| Point3::new(-0.1 + 0.03 * k as f64, 0.02 * (k % 3) as f64, 0.9 + 0.01 * (k % 2) as f64)).collect();
    let hands: Vec<HandPose> = (0..25).map(|i| hand(Point3::new(0.05, -0.1 + 0.004 * i as f64, 0.85 - 0.002 * i as f64), i as f64 / 24.0)).collect();
    let demo = Demonstration { label: "demo#0".into(), keypoints: kps.iter().map(|p| Some(*p)).collect(), hands: hands.clone(), times_s: (0..25).map(|i| i as f64 * 0.1).collect() };
    let live = LivePoints { points: kps.iter().map(|p| Some(live_from_demo * p)).collect(), weights: vec![1.0; kps.len()] };
    (demo, live, hands.iter().map(|h| h.transformed(live_from_demo)).collect())
}

fn llm(url: &str) -> ChatConfig {
    let mut c = ChatConfig::new(url, "loopback-llm");
    c.max_retries = 0;
    c
}

#[test]
fn garbage_then_a_valid_continuation_is_retried_and_imitated() {
    // A pure translation: normalisation removes it, so copying the example is the right answer.
    let shift = Pose::translation(0.12, -0.05, 0.03);
    let (demo, live, truth) = scene(&shift);
    let (url, seen) = serve(|i, body| match i {
        0 => "I am sorry, but as a language model I cannot control robots.".to_string(),
        _ => format!("Here it is.\n{}\nLet me know if you need more.", last_example(body)),
    });
    let params = KatParams { steps: 8, seed: 7, ..Default::default() };
    let (out, report) = imitate(std::slice::from_ref(&demo), &live, &params, &llm(&url)).expect("imitated at the second try");
    let requests: Vec<Value> = seen.try_iter().collect();
    assert_eq!(requests.len(), 2);
    assert_eq!(report.tries, 2);
    assert_eq!(report.rejected.len(), 1);
    assert!(report.rejected[0].contains("try 1 (temperature 0.0): no numbers"), "{:?}", report.rejected);
    // The retry was sampled differently.
    assert_eq!(requests[0]["temperature"].as_f64(), Some(0.0));
    assert!(requests[1]["temperature"].as_f64().unwrap() > 0.3, "{}", requests[1]["temperature"]);
    assert_eq!((requests[0]["seed"].as_u64(), requests[1]["seed"].as_u64()), (Some(7), Some(8)));
    assert_eq!(requests[0]["model"], "loopback-llm");
    // system, (user, assistant) for the demonstration, the live user message.
    let msgs = requests[0]["messages"].as_array().unwrap();
    assert_eq!(msgs.iter().map(|m| m["role"].as_str().unwrap()).collect::<Vec<_>>(), ["system", "user", "assistant", "user"]);
    assert!(msgs[3]["content"].as_str().unwrap().starts_with("keypoints: "));
    assert!(requests[0]["max_tokens"].as_u64().unwrap() >= 8 * 9 * 4, "room for the numbers");

    // The hands are the demonstration's moved into the live frame: 1 mm precision in the text.
    assert_eq!(out.hands.len(), 8);
    assert!((out.times_s[7] - 2.4).abs() < 1e-9, "duration of the demonstration");
    for (s, h) in out.hands.iter().enumerate() {
        let t = s as f64 * 24.0 / 7.0;
        let (i, a) = ((t.floor() as usize).min(23), t - t.floor().min(23.0));
        for j in [HandJoint::Wrist, HandJoint::ThumbTip, HandJoint::IndexTip, HandJoint::IndexMcp, HandJoint::ThumbIp] {
            let want = truth[i].point(j) + (truth[i + 1].point(j) - truth[i].point(j)) * a;
            // Action joints: the answer's 1 mm rounding; the others ride on a fit to them.
            let tol = if rpx_executor::imitate::kat::DEFAULT_JOINTS.contains(&j) { 1e-3 } else { 4e-3 };
            assert!((h.point(j) - want).norm() < tol, "step {s} {j:?}: {} vs {want}", h.point(j));
        }
    }
    assert_eq!(out.fits.len(), 1);
    assert_eq!(out.fits[0].weight, 1.0);
}

#[test]
fn garbage_every_time_is_a_clear_error_after_the_tries_naming_each_fault() {
    let (demo, live, _) = scene(&Pose::identity());
    // The workspace: the live camera 1 m above the base, box as the safety check's.
    let ws = Workspace { camera_to_base: Pose::translation(0.0, 0.0, -0.2), min: [-1.0, -1.0, -1.0], max: [1.0, 1.0, 1.0] };
    let (url, seen) = serve(|i, body| match i {
        0 => "trajectory: 1 2 3; 4 5 6".to_string(),
        1 => last_example(body).replacen("trajectory: ", "trajectory: nan ", 1),
        _ => last_example(body).replacen("trajectory: ", "trajectory: 90000 ", 1).rsplit_once(' ').map(|(a, _)| a.to_string()).unwrap(),
    });
    let params = KatParams { steps: 5, workspace: Some(ws), ..Default::default() };
    let e = imitate(&[demo], &live, &params, &llm(&url)).unwrap_err();
    let requests: Vec<Value> = seen.try_iter().collect();
    assert_eq!(requests.len(), 3, "exactly max_tries requests");
    let KatError::Garbage { tries, ref reasons, .. } = e else { panic!("{e}") };
    assert_eq!(tries, 3);
    let msg = e.to_string();
    assert!(msg.starts_with("the LLM answered garbage after 3 tries (loopback-llm at http://127.0.0.1:"), "{msg}");
    assert!(reasons[0].contains("6 numbers where 45 were asked for (5 steps × 3 joints × 3)"), "{msg}");
    assert!(reasons[1].contains("\"nan\" in the answer is not a finite number"), "{msg}");
    assert!(reasons[2].contains("step 0, WRIST") && reasons[2].contains("outside the workspace box"), "{msg}");
    assert!(msg.contains("--imitate geometric"), "says what to do: {msg}");
}

#[test]
fn an_unreachable_server_is_a_clear_error_naming_the_url() {
    // A port nobody listens on: bind, read the port, close.
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let (demo, live, _) = scene(&Pose::identity());
    let e = imitate(&[demo], &live, &KatParams::default(), &llm(&format!("http://127.0.0.1:{port}"))).unwrap_err();
    assert!(matches!(e, KatError::Server(_)), "{e}");
    let msg = e.to_string();
    assert!(msg.starts_with("the LLM server failed:") && msg.contains(&format!("127.0.0.1:{port}/v1/chat/completions")), "{msg}");
}
