//! The stage interface: what every pipeline stage declares and how it runs.
//!
//! A stage declares its name and code version, a parameter schema (unknown parameters are errors
//! naming the pipeline file and key), the artifact kinds it consumes and produces, the model roles
//! it needs (their file hashes go into its address), and whether it runs once per recording or
//! once per clip. `run` streams: it opens its inputs as verified readers (or the recording file
//! itself through rpx-core's reader) and writes output objects through [`StageContext::writer`].
//!
//! ```
//! use rpx_compiler::stage::{ParamKind, ParamSpec};
//! let p = ParamSpec { name: "threshold", kind: ParamKind::Float, default: "0.5", doc: "activity threshold" };
//! assert_eq!(p.default_value().unwrap(), serde_json::json!(0.5));
//! ```
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::store::{ObjectId, ObjectWriter, Store, StoreError};

/// Whether a stage runs once per recording or once per clip of the recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fanout {
    PerRecording,
    PerClip,
}

/// Type of a parameter value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKind {
    Int,
    Float,
    Bool,
    Str,
    StrList,
}

/// One declared parameter.
#[derive(Clone, Copy, Debug)]
pub struct ParamSpec {
    pub name: &'static str,
    pub kind: ParamKind,
    /// Default as a JSON literal.
    pub default: &'static str,
    pub doc: &'static str,
}

impl ParamSpec {
    pub fn default_value(&self) -> Result<Value, serde_json::Error> {
        serde_json::from_str(self.default)
    }

    /// Check and normalise a value given in a pipeline file (ints become floats for float
    /// parameters, so `1` and `1.0` give the same address).
    pub fn normalise(&self, v: &Value) -> Result<Value, String> {
        let bad = || Err(format!("expected {:?}, got {v}", self.kind));
        match self.kind {
            ParamKind::Int => match v.as_i64() {
                Some(i) => Ok(Value::from(i)),
                None => bad(),
            },
            ParamKind::Float => match v.as_f64() {
                Some(f) if f.is_finite() => Ok(serde_json::Number::from_f64(f).map(Value::Number).unwrap_or(Value::Null)),
                _ => bad(),
            },
            ParamKind::Bool => match v {
                Value::Bool(_) => Ok(v.clone()),
                _ => bad(),
            },
            ParamKind::Str => match v {
                Value::String(_) => Ok(v.clone()),
                _ => bad(),
            },
            ParamKind::StrList => match v {
                Value::Array(a) if a.iter().all(Value::is_string) => Ok(v.clone()),
                _ => bad(),
            },
        }
    }
}

/// A stage failure; the engine adds recording and stage to the message.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Failed(String),
}

impl StageError {
    pub fn failed(msg: impl Into<String>) -> Self {
        StageError::Failed(msg.into())
    }
}

/// The recording an instance belongs to.
#[derive(Clone, Debug)]
pub struct RecordingInput {
    /// Path relative to the dataset file (the recording's name in the index).
    pub name: String,
    /// Where the file is on this machine.
    pub path: PathBuf,
    /// BLAKE3 of the file.
    pub source: ObjectId,
}

/// A stage implementation.
pub trait Stage: Send + Sync {
    fn name(&self) -> &'static str;
    /// Bump when the code changes its output: it is part of every address.
    fn version(&self) -> u32;
    fn doc(&self) -> &'static str;
    fn params(&self) -> &'static [ParamSpec];
    /// Artifact kinds consumed, in order (`"recording"` is the source file).
    fn inputs(&self) -> &'static [&'static str];
    /// Artifact kind produced.
    fn output(&self) -> &'static str;
    fn fanout(&self) -> Fanout {
        Fanout::PerRecording
    }
    /// Model roles this stage needs files for.
    fn models(&self) -> &'static [&'static str] {
        &[]
    }
    /// Produce the primary output object (extra objects via [`StageContext::add_output`]).
    fn run(&self, ctx: &mut StageContext<'_>) -> Result<ObjectId, StageError>;
}

/// What an instance sees while it runs.
pub struct StageContext<'a> {
    pub store: &'a Store,
    pub recording: &'a RecordingInput,
    /// Canonical parameters, defaults filled in.
    pub params: &'a Map<String, Value>,
    /// Input objects in declared order (`"recording"` inputs carry the source hash).
    pub inputs: Vec<ObjectId>,
    /// Clip number within the recording, for per-clip instances (the clip object is an input).
    pub clip: Option<u32>,
    /// Model role → file.
    pub models: BTreeMap<String, PathBuf>,
    pub(crate) extra_outputs: Vec<ObjectId>,
}

impl<'a> StageContext<'a> {
    pub fn new(store: &'a Store, recording: &'a RecordingInput, params: &'a Map<String, Value>, inputs: Vec<ObjectId>) -> Self {
        StageContext { store, recording, params, inputs, clip: None, models: BTreeMap::new(), extra_outputs: vec![] }
    }

    fn param(&self, name: &str) -> Result<&Value, StageError> {
        self.params.get(name).ok_or_else(|| StageError::failed(format!("parameter `{name}` missing (not in the stage's schema?)")))
    }
    pub fn f64(&self, name: &str) -> Result<f64, StageError> {
        self.param(name)?.as_f64().ok_or_else(|| StageError::failed(format!("parameter `{name}` is not a number")))
    }
    pub fn i64(&self, name: &str) -> Result<i64, StageError> {
        self.param(name)?.as_i64().ok_or_else(|| StageError::failed(format!("parameter `{name}` is not an integer")))
    }
    pub fn bool(&self, name: &str) -> Result<bool, StageError> {
        self.param(name)?.as_bool().ok_or_else(|| StageError::failed(format!("parameter `{name}` is not a boolean")))
    }
    pub fn str(&self, name: &str) -> Result<&str, StageError> {
        self.param(name)?.as_str().ok_or_else(|| StageError::failed(format!("parameter `{name}` is not a string")))
    }

    /// The recording file (its hash was checked when the build was planned).
    pub fn recording_path(&self) -> &Path {
        &self.recording.path
    }

    /// A verified streaming reader on input `i`.
    pub fn open_input(&self, i: usize) -> Result<impl Read, StageError> {
        let id = self.inputs.get(i).ok_or_else(|| StageError::failed(format!("no input #{i}")))?;
        Ok(self.store.reader(id)?)
    }

    /// Input `i` read whole and verified (for small documents).
    pub fn read_input(&self, i: usize) -> Result<Vec<u8>, StageError> {
        let id = self.inputs.get(i).ok_or_else(|| StageError::failed(format!("no input #{i}")))?;
        Ok(self.store.get(id)?)
    }

    /// Input `i` parsed as JSON.
    pub fn json_input<T: serde::de::DeserializeOwned>(&self, i: usize) -> Result<T, StageError> {
        let bytes = self.read_input(i)?;
        serde_json::from_slice(&bytes).map_err(|e| StageError::failed(format!("input #{i} ({}): {e}", self.inputs[i])))
    }

    /// A new output object.
    pub fn writer(&self) -> Result<ObjectWriter, StageError> {
        Ok(self.store.writer()?)
    }

    /// Write a JSON document as an object.
    pub fn put_json<T: serde::Serialize>(&self, v: &T) -> Result<ObjectId, StageError> {
        let bytes = serde_json::to_vec(v).map_err(|e| StageError::failed(e.to_string()))?;
        Ok(self.store.put(&bytes)?)
    }

    /// Register an extra output object (kept by gc through the root manifest).
    pub fn add_output(&mut self, id: ObjectId) {
        self.extra_outputs.push(id);
    }
}
