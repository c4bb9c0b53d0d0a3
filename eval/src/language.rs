//! Hard language: indirect commands that never name the task's object or verb the way the
//! demonstrations' captions do (the paper's "give me something to call my mom" → the phone).
//! Each is run through the executor's retrieval ([`rpx_executor::retrieve`], MiniLM over the
//! captions) and scored against the ground-truth task of the retrieved clips.
//!
//! The list is documented here and in the report; a command counts only when its task was
//! recorded.
//!
//! ```
//! use rpx_eval::language::HARD_COMMANDS;
//! assert!(HARD_COMMANDS.iter().any(|(c, t)| c.contains("call my mom") && *t == "pick_up_phone"));
//! ```
use rpx_core::index::Index;
use rpx_executor::retrieve::{retrieve, RetrievalParams};
use rpx_models::text_embedding::TextEmbedder;
use serde::{Deserialize, Serialize};

use crate::evaluate::ClipLabel;
use crate::metrics::{retrieval_scores, RetrievalScores};

/// Indirect command → the task (rpx-sim name) it asks for.
pub const HARD_COMMANDS: &[(&str, &str)] = &[
    ("give me something to call my mom", "pick_up_phone"),
    ("I could do with a cold drink from the fridge, the one in the bottle", "grasp_beer"),
    ("hand me that soda", "grasp_can"),
    ("it is too dark in here", "turn_on_light"),
    ("there is ink all over the table, get rid of it", "wipe_marker"),
    ("I want to see what is inside the cardboard box", "open_box"),
    ("the food is warm now, shut it so the kitchen stays tidy", "close_microwave"),
    ("the dishes are loaded, put the rack back in", "push_rack"),
];

/// One indirect command's retrieval.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LanguageResult {
    pub command: String,
    pub task: String,
    /// Retrieved clips, best first: (clip, its ground-truth task, cosine).
    pub retrieved: Vec<(String, Option<String>, f32)>,
    /// The best clip's ground-truth task.
    pub top_task: Option<String>,
    pub top_correct: bool,
    pub scores: RetrievalScores,
    pub error: Option<String>,
}

/// Retrieve every hard command whose task is in `recorded`; `labels` are the index's clip labels.
pub fn hard_language(index: &Index, embedder: &TextEmbedder, labels: &[ClipLabel], recorded: &[String], params: &RetrievalParams) -> Vec<LanguageResult> {
    HARD_COMMANDS
        .iter()
        .filter(|(_, t)| recorded.iter().any(|r| r == t))
        .map(|(command, task)| {
            let relevant = labels.iter().filter(|l| l.task.as_deref() == Some(task)).count();
            let (retrieved, error) = match retrieve(index, embedder, command, params) {
                Ok(r) => (r.clips.iter().map(|c| (format!("{}#{}", c.recording, c.index), labels.get(c.row).and_then(|l| l.task.clone()), c.score)).collect::<Vec<_>>(), None),
                Err(e) => (vec![], Some(e.to_string())),
            };
            let hits: Vec<bool> = retrieved.iter().map(|r| r.1.as_deref() == Some(task)).collect();
            let top_task = retrieved.first().and_then(|r| r.1.clone());
            LanguageResult { command: command.to_string(), task: task.to_string(), top_correct: top_task.as_deref() == Some(task), top_task, scores: retrieval_scores(&hits, relevant), retrieved, error }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpx_sim::tasks::TaskKind;

    #[test]
    fn every_hard_command_names_a_real_task_and_differs_from_its_direct_command() {
        for (c, t) in HARD_COMMANDS {
            let kind = TaskKind::parse(t).unwrap_or_else(|e| panic!("{c:?}: {e}"));
            assert_ne!(kind.command(), *c);
        }
        // Every simulated task has an indirect command.
        for k in TaskKind::ALL {
            assert!(HARD_COMMANDS.iter().any(|(_, t)| *t == k.name()), "{k}");
        }
    }
}
