//! Regression floors: named bounds on metrics of `results.json`, checked by `rpx-eval quick`
//! and `rpx-eval check`. A metric that is missing (a stage did not produce it) fails its floor.
//!
//! ```
//! use rpx_eval::floors::{check, Floor};
//! let results = serde_json::json!({ "metrics": { "segmentation": { "frame": { "f1": 0.95 } } } });
//! let ok = check(&results, &[Floor::at_least("clip_f1", "/metrics/segmentation/frame/f1", 0.9)]);
//! assert!(ok.iter().all(|c| c.passed));
//! let bad = check(&results, &[Floor::at_least("clip_f1", "/metrics/segmentation/frame/f1", 1.5)]);
//! assert!(!bad[0].passed);
//! ```
use serde::{Deserialize, Serialize};

/// Which side of the bound passes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Op {
    AtLeast,
    AtMost,
}

/// One named bound on the number at a JSON pointer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Floor {
    pub name: String,
    pub pointer: String,
    pub op: Op,
    pub bound: f64,
}

impl Floor {
    pub fn at_least(name: &str, pointer: &str, bound: f64) -> Floor {
        Floor { name: name.into(), pointer: pointer.into(), op: Op::AtLeast, bound }
    }
    pub fn at_most(name: &str, pointer: &str, bound: f64) -> Floor {
        Floor { name: name.into(), pointer: pointer.into(), op: Op::AtMost, bound }
    }
}

/// The floors of `rpx-eval quick` (and `make eval-quick`, seed 1). They are regression floors,
/// set from what the quick run measured on 2026-12-22 (the chest camera with the D455's 58°
/// field, captions v5) with a margin, not targets. Recording seeds 1 / 2 / 3 gave clip F1
/// 0.970 / 0.955 / 0.921, ATE 0.22 / 1.18 / 0.68 cm and 0.09 / 0.60 / 0.31° (RMS), hand error
/// 1.45 / 1.90 / 1.58 cm (mean), primitive accuracy 1.000 / 0.875 / 1.000, retrieval precision
/// 1.00 on all three, recall 1.000 / 0.875 / 1.000. Retrieval recall's floor is issue 7's 0.9 on
/// direct commands, which seed 2 (0.875) falls under: these floors guard
/// seed 1. Issue 5's targets (F1 ≥ 0.95, ATE ≤ 1 cm / 1°, hand ≤ 1.5 cm) are met on seed 1, not
/// yet on every recording.
pub fn quick_defaults() -> Vec<Floor> {
    vec![
        Floor::at_least("clip_f1", "/metrics/segmentation/frame/f1", 0.90),
        Floor::at_most("ate_cm", "/metrics/stabilisation/ate_cm/rms", 2.0),
        Floor::at_most("ate_deg", "/metrics/stabilisation/ate_deg/rms", 1.0),
        Floor::at_most("hand_mean_cm", "/metrics/hands/error_cm/mean", 2.2),
        Floor::at_least("primitive_accuracy", "/metrics/captions/accuracy", 0.75),
        Floor::at_least("retrieval_precision", "/metrics/retrieval/mean_precision", 0.9),
        Floor::at_least("retrieval_recall", "/metrics/retrieval/mean_recall", 0.9),
    ]
}

/// The bound of the execution floor when the quick run executes episodes: the geometric
/// imitator's mean Table 1 success at seed 1 was 0.75 (6 of 8 episodes) on 2026-12-22.
pub const QUICK_EXEC_FLOOR: f64 = 0.6;

/// The execution floor: the geometric imitator's mean success over tasks (Table 1) at least
/// `bound`. `rpx-eval quick` adds it (at [`QUICK_EXEC_FLOOR`] unless `--exec-floor` says
/// otherwise) whenever it runs episodes.
pub fn exec_floor(bound: f64) -> Floor {
    Floor::at_least("exec_success_mean", "/execution/mean_success/geometric", bound)
}

/// Why a floor override was refused.
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    #[error("--floor {0:?}: expected NAME=VALUE, e.g. clip_f1=0.9")]
    Syntax(String),
    #[error("--floor {given:?}: unknown floor; known: {known}")]
    Unknown { given: String, known: String },
}

/// Apply `NAME=VALUE` overrides to `floors` (the direction of each floor stays as it is).
pub fn apply_overrides(floors: &mut [Floor], overrides: &[String]) -> Result<(), FloorError> {
    for o in overrides {
        let (name, value) = o.split_once('=').ok_or_else(|| FloorError::Syntax(o.clone()))?;
        let value: f64 = value.trim().parse().map_err(|_| FloorError::Syntax(o.clone()))?;
        let known = floors.iter().map(|f| f.name.clone()).collect::<Vec<_>>().join(", ");
        let f = floors.iter_mut().find(|f| f.name == name.trim()).ok_or_else(|| FloorError::Unknown { given: o.clone(), known })?;
        f.bound = value;
    }
    Ok(())
}

/// The outcome of one floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checked {
    pub floor: Floor,
    pub value: Option<f64>,
    pub passed: bool,
}

/// Check every floor against `results`.
pub fn check(results: &serde_json::Value, floors: &[Floor]) -> Vec<Checked> {
    floors
        .iter()
        .map(|f| {
            let value = results.pointer(&f.pointer).and_then(|v| v.as_f64()).filter(|v| v.is_finite());
            let passed = match (value, f.op) {
                (Some(v), Op::AtLeast) => v >= f.bound,
                (Some(v), Op::AtMost) => v <= f.bound,
                (None, _) => false,
            };
            Checked { floor: f.clone(), value, passed }
        })
        .collect()
}

/// One line per floor, for the terminal and the report.
pub fn describe(c: &Checked) -> String {
    let op = match c.floor.op {
        Op::AtLeast => "≥",
        Op::AtMost => "≤",
    };
    let v = c.value.map_or("missing".to_string(), |v| format!("{v:.4}"));
    format!("{} {}: {} {} {}", if c.passed { "PASS" } else { "FAIL" }, c.floor.name, v, op, c.floor.bound)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_missing_and_directions() {
        let r = serde_json::json!({ "a": 1.0, "b": null });
        let mut f = vec![Floor::at_least("a", "/a", 0.5), Floor::at_most("lo", "/a", 2.0), Floor::at_least("b", "/b", 0.0)];
        let c = check(&r, &f);
        assert_eq!(c.iter().map(|c| c.passed).collect::<Vec<_>>(), vec![true, true, false]);
        apply_overrides(&mut f, &["lo=0.5".into()]).unwrap();
        assert!(!check(&r, &f)[1].passed);
        assert!(apply_overrides(&mut f, &["nope=1".into()]).is_err());
        assert!(apply_overrides(&mut f, &["a".into()]).is_err());
    }

    #[test]
    fn the_execution_floor_reads_the_geometric_mean() {
        let r = serde_json::json!({ "execution": { "mean_success": { "geometric": 0.5, "oracle": 0.9 } } });
        assert!(!check(&r, &[exec_floor(0.6)])[0].passed);
        assert!(check(&r, &[exec_floor(0.5)])[0].passed);
        // No geometric run (execution skipped): the floor fails rather than passing silently.
        assert!(!check(&serde_json::json!({ "execution": { "mean_success": {} } }), &[exec_floor(0.0)])[0].passed);
        assert!(!quick_defaults().iter().any(|f| f.name == "exec_success_mean"), "added only when episodes run");
    }
}
