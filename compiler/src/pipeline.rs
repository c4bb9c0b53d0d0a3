//! Declarative pipelines (`pipelines/*.toml`): stages, their inputs, parameters and model pins.
//!
//! ```toml
//! [pipeline]
//! name = "light"
//!
//! [stages.ingest]                 # the table name is the stage instance; `kind` defaults to it
//!
//! [stages.frame_stats]
//! inputs = ["ingest"]
//!
//! [stages.clips]
//! inputs = ["frame_stats"]
//! params = { signal = "valid_depth", threshold = 0.5 }
//!
//! [stages.hands.models]          # model pins: file (relative to the pipeline, `${VAR}` expanded)
//! palm_detector = { file = "${RPX_DIR}/models/palm.onnx", blake3 = "…optional pin…" }
//!
//! [index]                         # which stage outputs form the executor's index
//! clips = "clips"
//! ```
//!
//! Every error names the file, the line where it can be found and the key.
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::{Map, Value};

use crate::stage::{Fanout, Stage};
use crate::stages;

/// A configuration error with its location.
#[derive(Debug, thiserror::Error)]
#[error("{file}{}: {msg}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub msg: String,
}

/// A model file a stage instance uses.
#[derive(Clone, Debug)]
pub struct ModelPin {
    pub file: PathBuf,
    /// Expected BLAKE3 (hex), checked when given.
    pub blake3: Option<String>,
}

/// One stage instance of the pipeline.
pub struct PipelineStage {
    /// Instance name (the `[stages.NAME]` table).
    pub name: String,
    pub stage: &'static dyn Stage,
    /// Names of the stages feeding it (`"recording"` is the source file).
    pub inputs: Vec<String>,
    /// Canonical parameters: every declared parameter, defaults filled in.
    pub params: Map<String, Value>,
    pub models: BTreeMap<String, ModelPin>,
}

/// A validated pipeline in topological order.
pub struct Pipeline {
    pub file: PathBuf,
    pub name: String,
    /// Stages, every one after all of its inputs.
    pub stages: Vec<PipelineStage>,
    /// `[index]`: role (`clips`, `captions`, `embeddings`) → stage instance.
    pub index: BTreeMap<String, String>,
}

/// The source file pseudo-stage.
pub const RECORDING: &str = "recording";

/// Find the line of `key` inside the table `[section]` (or its inline table), for messages.
pub fn line_of(text: &str, section: &[&str], key: Option<&str>) -> Option<usize> {
    let header = format!("[{}]", section.join("."));
    let mut start = None;
    for (i, l) in text.lines().enumerate() {
        if l.trim().starts_with(&header) {
            start = Some(i);
            break;
        }
    }
    // `params = { … }` inline inside the parent table.
    let (start, parent_key) = match start {
        Some(s) => (s, None),
        None if section.len() > 1 => {
            let parent = format!("[{}]", section[..section.len() - 1].join("."));
            let s = text.lines().position(|l| l.trim().starts_with(&parent))?;
            (s, section.last().copied())
        }
        None => return None,
    };
    let Some(key) = key.or(parent_key) else { return Some(start + 1) };
    for (i, l) in text.lines().enumerate().skip(start + 1) {
        let t = l.trim_start();
        if t.starts_with('[') && !t.starts_with("[[") {
            break;
        }
        let k_eq = |s: &str| s.starts_with(key) && s[key.len()..].trim_start().starts_with('=');
        if k_eq(t) || t.contains(&format!(" {key} =")) || t.contains(&format!("{{{key} =")) || t.contains(&format!(", {key} =")) {
            return Some(i + 1);
        }
    }
    Some(start + 1)
}

fn toml_to_json(v: &toml::Value) -> Value {
    match v {
        toml::Value::String(s) => Value::String(s.clone()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(f) => serde_json::Number::from_f64(*f).map(Value::Number).unwrap_or(Value::Null),
        toml::Value::Boolean(b) => Value::Bool(*b),
        toml::Value::Datetime(d) => Value::String(d.to_string()),
        toml::Value::Array(a) => Value::Array(a.iter().map(toml_to_json).collect()),
        toml::Value::Table(t) => Value::Object(t.iter().map(|(k, v)| (k.clone(), toml_to_json(v))).collect()),
    }
}

/// `RPX_DIR` when it is not set: the nearest `.rpx/` (where `make setup` puts the models) at or
/// above the current directory, else above the running executable (`target/debug/rpx-build` of
/// a checkout), so `rpx-build` works from anywhere.
fn default_rpx_dir() -> Option<String> {
    let cwd = std::env::current_dir().ok();
    let exe = std::env::current_exe().ok();
    [cwd, exe]
        .into_iter()
        .flatten()
        .find_map(|start| start.ancestors().map(|d| d.join(".rpx")).find(|d| d.is_dir()))
        .map(|d| d.display().to_string())
}

/// Expand `${VAR}` from the environment (`RPX_DIR` defaults to the checkout's `.rpx/`).
pub fn expand_env(s: &str) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let j = rest[i..].find('}').ok_or_else(|| format!("unclosed `${{` in `{s}`"))? + i;
        let var = &rest[i + 2..j];
        let value = match std::env::var(var) {
            Ok(v) => v,
            Err(_) if var == "RPX_DIR" => default_rpx_dir().ok_or_else(|| format!("`{s}`: RPX_DIR is not set and no `.rpx/` folder (made by `make setup`) is above the current directory; run `make setup` or set RPX_DIR"))?,
            Err(_) => return Err(format!("environment variable `{var}` (used in `{s}`) is not set")),
        };
        out.push_str(&value);
        rest = &rest[j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

impl Pipeline {
    /// Point model role `role` at the user's own file for every stage that uses that role (as
    /// `rpx-build build --model dino=path/to/dino_vits8.onnx` does). The file's own BLAKE3 is what
    /// goes into the addresses; a pin written in the pipeline no longer applies. Returns how many
    /// stages now use the file, or an error listing the roles this pipeline knows.
    pub fn override_model(&mut self, role: &str, file: &Path) -> Result<usize, String> {
        if !file.is_file() {
            return Err(format!("--model {role}={}: no such file", file.display()));
        }
        let mut n = 0;
        for ps in &mut self.stages {
            if ps.stage.models().contains(&role) {
                ps.models.insert(role.to_string(), ModelPin { file: file.to_path_buf(), blake3: None });
                n += 1;
            }
        }
        if n == 0 {
            let mut roles: Vec<&str> = self.stages.iter().flat_map(|ps| ps.stage.models().iter().copied()).collect();
            roles.sort_unstable();
            roles.dedup();
            return Err(format!("--model {role}=…: no stage of {} uses model role `{role}` (roles: {})", self.file.display(), roles.join(", ")));
        }
        Ok(n)
    }

    /// Read and validate a pipeline file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError { file: path.into(), line: None, msg: e.to_string() })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Self, ConfigError> {
        let err = |line: Option<usize>, msg: String| ConfigError { file: path.into(), line, msg };
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let line = e.span().map(|s| text[..s.start].matches('\n').count() + 1);
            err(line, e.message().to_string())
        })?;
        for k in doc.keys() {
            if !["pipeline", "stages", "index"].contains(&k.as_str()) {
                return Err(err(line_of(text, &[k], None).or_else(|| text.lines().position(|l| l.trim_start().starts_with(k.as_str())).map(|i| i + 1)), format!("unknown top-level key `{k}` (expected pipeline, stages, index)")));
            }
        }
        let name = doc.get("pipeline").and_then(|p| p.get("name")).and_then(|n| n.as_str()).map(str::to_string).unwrap_or_else(|| path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default());
        let table = doc.get("stages").and_then(|s| s.as_table()).ok_or_else(|| err(None, "no [stages.NAME] tables".into()))?;
        let dir = path.parent().unwrap_or(Path::new("."));

        let mut parsed: BTreeMap<String, PipelineStage> = BTreeMap::new();
        for (sname, sv) in table {
            let at = |key: Option<&str>| line_of(text, &["stages", sname], key);
            let st = sv.as_table().ok_or_else(|| err(at(None), format!("`stages.{sname}` must be a table")))?;
            for k in st.keys() {
                if !["kind", "inputs", "params", "models"].contains(&k.as_str()) {
                    return Err(err(at(Some(k)), format!("stages.{sname}: unknown key `{k}` (expected kind, inputs, params, models)")));
                }
            }
            let kind = st.get("kind").and_then(|k| k.as_str()).unwrap_or(sname);
            let stage = stages::find(kind).ok_or_else(|| {
                err(at(Some("kind")), format!("stages.{sname}: unknown stage `{kind}` (known: {})", stages::names().join(", ")))
            })?;
            let inputs: Vec<String> = match st.get("inputs") {
                None if stage.inputs() == [RECORDING] => vec![RECORDING.into()],
                None => return Err(err(at(None), format!("stages.{sname}: `inputs` missing (stage `{kind}` takes {:?})", stage.inputs()))),
                Some(v) => v
                    .as_array()
                    .and_then(|a| a.iter().map(|x| x.as_str().map(str::to_string)).collect::<Option<Vec<_>>>())
                    .ok_or_else(|| err(at(Some("inputs")), format!("stages.{sname}.inputs must be a list of stage names")))?,
            };
            let mut params = Map::new();
            let given = match st.get("params") {
                None => toml::Table::new(),
                Some(toml::Value::Table(t)) => t.clone(),
                Some(_) => return Err(err(at(Some("params")), format!("stages.{sname}.params must be a table"))),
            };
            for (k, v) in &given {
                let spec = stage.params().iter().find(|p| p.name == k).ok_or_else(|| {
                    let known: Vec<_> = stage.params().iter().map(|p| p.name).collect();
                    err(line_of(text, &["stages", sname, "params"], Some(k)), format!("stages.{sname}.params: unknown parameter `{k}` for stage `{kind}` (known: {})", known.join(", ")))
                })?;
                let v = spec.normalise(&toml_to_json(v)).map_err(|m| err(line_of(text, &["stages", sname, "params"], Some(k)), format!("stages.{sname}.params.{k}: {m}")))?;
                params.insert(k.clone(), v);
            }
            for spec in stage.params() {
                if !params.contains_key(spec.name) {
                    let d = spec.default_value().map_err(|e| err(None, format!("stage `{kind}`: bad built-in default for `{}`: {e}", spec.name)))?;
                    params.insert(spec.name.to_string(), d);
                }
            }
            let mut models = BTreeMap::new();
            if let Some(m) = st.get("models") {
                let m = m.as_table().ok_or_else(|| err(at(Some("models")), format!("stages.{sname}.models must be a table")))?;
                for (role, pin) in m {
                    let mline = line_of(text, &["stages", sname, "models"], Some(role));
                    if !stage.models().contains(&role.as_str()) {
                        return Err(err(mline, format!("stages.{sname}.models: stage `{kind}` has no model role `{role}` (roles: {})", stage.models().join(", "))));
                    }
                    let file = pin.get("file").and_then(|f| f.as_str()).ok_or_else(|| err(mline, format!("stages.{sname}.models.{role}: needs `file = \"…\"`")))?;
                    let blake3 = pin.get("blake3").and_then(|f| f.as_str()).map(str::to_string);
                    let file = expand_env(file).map_err(|m| err(mline, format!("stages.{sname}.models.{role}: {m}")));
                    let file = dir.join(file?);
                    models.insert(role.clone(), ModelPin { file, blake3 });
                }
            }
            for role in stage.models() {
                if !models.contains_key(*role) {
                    return Err(err(at(None), format!("stages.{sname}: model role `{role}` of stage `{kind}` has no pin in [stages.{sname}.models]")));
                }
            }
            parsed.insert(sname.clone(), PipelineStage { name: sname.clone(), stage, inputs, params, models });
        }

        // Inputs name existing stages.
        for ps in parsed.values() {
            for inp in &ps.inputs {
                if inp != RECORDING && !parsed.contains_key(inp) {
                    return Err(err(line_of(text, &["stages", &ps.name], Some("inputs")), format!("stages.{}.inputs: no stage named `{inp}`", ps.name)));
                }
            }
        }
        // Topological order (Kahn), reporting a cycle by its members.
        let mut order = Vec::new();
        let mut done: BTreeSet<String> = BTreeSet::new();
        while done.len() < parsed.len() {
            let ready: Vec<String> = parsed.values().filter(|s| !done.contains(&s.name) && s.inputs.iter().all(|i| i == RECORDING || done.contains(i))).map(|s| s.name.clone()).collect();
            if ready.is_empty() {
                let stuck: Vec<String> = parsed.keys().filter(|k| !done.contains(*k)).cloned().collect();
                return Err(err(line_of(text, &["stages", &stuck[0]], Some("inputs")), format!("the stages {} form a cycle through their `inputs`", stuck.join(" → "))));
            }
            for r in ready {
                done.insert(r.clone());
                order.push(r);
            }
        }
        // Inputs are of the kinds the stages take.
        for ps in parsed.values() {
            let at = line_of(text, &["stages", &ps.name], Some("inputs"));
            let want = ps.stage.inputs();
            if ps.inputs.len() != want.len() {
                return Err(err(at, format!("stages.{}: stage `{}` takes {} input(s) of kinds {:?}, got {:?}", ps.name, ps.stage.name(), want.len(), want, ps.inputs)));
            }
            for (inp, kind) in ps.inputs.iter().zip(want) {
                let got = if inp == RECORDING {
                    RECORDING
                } else {
                    parsed.get(inp).ok_or_else(|| err(at, format!("stages.{}.inputs: no stage named `{inp}`", ps.name)))?.stage.output()
                };
                if got != *kind {
                    return Err(err(at, format!("stages.{}.inputs: `{inp}` produces `{got}`, stage `{}` needs `{kind}` here", ps.name, ps.stage.name())));
                }
                if ps.stage.fanout() == Fanout::PerRecording && inp != RECORDING && parsed[inp].stage.fanout() == Fanout::PerClip {
                    return Err(err(at, format!("stages.{}.inputs: `{inp}` runs per clip but `{}` runs per recording", ps.name, ps.stage.name())));
                }
            }
            if ps.stage.fanout() == Fanout::PerClip && !ps.inputs.iter().any(|i| i != RECORDING && (parsed[i].stage.output() == "clips" || parsed[i].stage.fanout() == Fanout::PerClip)) {
                return Err(err(at, format!("stages.{}: a per-clip stage needs a `clips` input or a per-clip input", ps.name)));
            }
        }

        let mut stages_in_order = Vec::new();
        for n in order {
            if let Some(s) = parsed.remove(&n) {
                stages_in_order.push(s);
            }
        }

        let mut index = BTreeMap::new();
        if let Some(ix) = doc.get("index") {
            let ix = ix.as_table().ok_or_else(|| err(line_of(text, &["index"], None), "[index] must be a table".into()))?;
            for (role, v) in ix {
                let line = line_of(text, &["index"], Some(role));
                let want = match role.as_str() {
                    "clips" => "clips",
                    "captions" => "caption",
                    "embeddings" => "embedding",
                    "trajectories" => "hand_trajectory",
                    "descriptors" => "descriptors",
                    _ => return Err(err(line, format!("[index]: unknown role `{role}` (expected clips, captions, embeddings, trajectories, descriptors)"))),
                };
                let s = v.as_str().ok_or_else(|| err(line, format!("[index].{role} must name a stage")))?;
                let st = stages_in_order.iter().find(|p| p.name == s).ok_or_else(|| err(line, format!("[index].{role}: no stage named `{s}`")))?;
                if st.stage.output() != want {
                    return Err(err(line, format!("[index].{role}: `{s}` produces `{}`, not `{want}`", st.stage.output())));
                }
                index.insert(role.clone(), s.to_string());
            }
        }
        Ok(Pipeline { file: path.into(), name, stages: stages_in_order, index })
    }

    pub fn stage(&self, name: &str) -> Option<&PipelineStage> {
        self.stages.iter().find(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(t: &str) -> Result<Pipeline, ConfigError> {
        Pipeline::parse(Path::new("p.toml"), t)
    }

    const OK: &str = "[pipeline]\nname = \"t\"\n[stages.ingest]\n[stages.frame_stats]\ninputs = [\"ingest\"]\n[stages.clips]\ninputs = [\"frame_stats\"]\nparams = { threshold = 1 }\n[index]\nclips = \"clips\"\n";

    #[test]
    fn orders_and_fills_defaults() {
        let p = parse(OK).unwrap();
        let names: Vec<_> = p.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["ingest", "frame_stats", "clips"]);
        let c = p.stage("clips").unwrap();
        assert_eq!(c.params["threshold"], serde_json::json!(1.0));
        assert!(c.params.contains_key("min_clip_s"));
    }

    #[test]
    fn unknown_parameter_names_file_line_and_key() {
        let e = parse(&OK.replace("threshold = 1", "treshold = 1")).err().unwrap().to_string();
        assert!(e.starts_with("p.toml:8:") && e.contains("`treshold`"), "{e}");
    }

    #[test]
    fn unknown_stage_and_cycle_are_reported() {
        let e = parse("[stages.ingest]\nkind = \"ingestt\"\n").err().unwrap().to_string();
        assert!(e.contains("unknown stage `ingestt`") && e.contains("p.toml:2"), "{e}");
        let cyc = "[stages.ingest]\n[stages.a]\nkind = \"frame_stats\"\ninputs = [\"ingest\"]\n[stages.c1]\nkind = \"clips\"\ninputs = [\"c2\"]\n[stages.c2]\nkind = \"clip_summary\"\ninputs = [\"c1\", \"a\"]\n";
        let e = parse(cyc).err().unwrap().to_string();
        assert!(e.contains("cycle") && e.contains("c1 → c2"), "{e}");
    }

    #[test]
    fn a_real_cycle_is_named() {
        // frame_stats ⇄ frame_stats through two instances of a kind taking its own kind is not
        // expressible, so build the cycle from two clip_summary-free stages: a → b → a.
        let t = "[stages.a]\nkind = \"clips\"\ninputs = [\"b\"]\n[stages.b]\nkind = \"frame_stats\"\ninputs = [\"a\"]\n";
        let e = parse(t).err().unwrap().to_string();
        assert!(e.contains("form a cycle") && e.contains("p.toml:3"), "{e}");
    }

    #[test]
    fn line_of_finds_inline_and_block_keys() {
        let t = "[stages.a]\nparams = { x = 1, y = 2 }\n[stages.b.params]\nz = 3\n";
        assert_eq!(line_of(t, &["stages", "a", "params"], Some("y")), Some(2));
        assert_eq!(line_of(t, &["stages", "b", "params"], Some("z")), Some(4));
    }
}
