//! rpx-eval: the evaluation harness. It measures each compiler stage against the ground truth
//! of a synthetic `rpx-sim record-human` recording — clip segmentation F1, stabilisation ATE/RPE,
//! hand-joint error, keypoint consistency, caption primitive accuracy, retrieval precision/recall
//! (direct and indirect commands), the executor's live alignment against the true one — runs
//! the paper's experiments as `rpx-exec --backend sim`
//! episodes (Table 1 per configuration: geometric, KAT, replay baseline, ground-truth oracle;
//! success against Z; with/without distractors; learning in succession), writes `report.md`,
//! `results.json` and PNG plots, and checks regression floors.
//!
//! ```
//! use rpx_eval::metrics::frame_f1;
//! // Clip frames against ground-truth task frames.
//! let s = frame_f1(&[false, true, true, true], &[false, true, true, false]);
//! assert!((s.f1 - 0.8).abs() < 1e-12);
//! ```
pub mod alignment;
pub mod consistency;
pub mod evaluate;
pub mod experiments;
pub mod floors;
pub mod language;
pub mod measure;
pub mod metrics;
pub mod oracle;
pub mod plot;
pub mod report;
pub mod run;
pub mod truth;

pub(crate) use rpx_core::files::replace_file;
