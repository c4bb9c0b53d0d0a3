//! A blocking client for OpenAI-compatible chat completions (`POST {base}/v1/chat/completions`),
//! the wire format that OpenAI, vLLM, llama.cpp's server, Ollama and most hosted VLMs speak.
//! The compiler's `captions` stage asks a VLM what task the hand performs through it; the
//! executor reuses it for KAT (an LLM continuing keypoint action tokens) and VLM reranking.
//!
//! ```no_run
//! use rpx_models::openai::{ChatClient, ChatConfig, ChatMessage, ContentPart};
//! // RPX_VLM_URL=http://localhost:8000 RPX_VLM_MODEL=qwen2-vl RPX_VLM_API_KEY=… (key optional)
//! let client = ChatClient::new(ChatConfig::from_env("RPX_VLM")?)?;
//! let frame = image::RgbImage::new(64, 48);
//! let reply = client.complete(&[ChatMessage::user(vec![
//!     ContentPart::text("What does the hand do?"),
//!     ContentPart::jpeg(&frame, 85)?,
//! ])])?;
//! println!("{}", reply.text);
//! # Ok::<(), rpx_models::openai::OpenAiError>(())
//! ```
//!
//! Transport: `ureq` (rustls for https). Each attempt has a total timeout; 429 and 5xx answers
//! and transport failures are retried with exponential backoff, honouring a `Retry-After` header
//! given in seconds. Answers that are not the chat-completions JSON are an error quoting what came
//! back. Nothing ships a VLM offline, so the tests (`models/tests/openai_loopback.rs`) run this
//! client against a real HTTP/1.1 server on loopback that answers canned OpenAI-format JSON, a
//! 429 before a 200, a 503, garbage, and silence: the most real stand-in possible without a model.
use std::io::Cursor;
use std::time::Duration;

use base64::Engine as _;
use image::RgbImage;
use serde_json::{json, Value};

/// Everything that can go wrong talking to a chat-completions server; each names the URL.
#[derive(Debug, thiserror::Error)]
pub enum OpenAiError {
    #[error("no {what} configured: set {var} ({hint})")]
    NotConfigured { what: &'static str, var: String, hint: &'static str },
    #[error("{url}: HTTP {status}: {body}")]
    Status { url: String, status: u16, body: String },
    #[error("{url}: gave up after {attempts} attempts; last: {last}")]
    GaveUp { url: String, attempts: u32, last: String },
    #[error("{url}: {message}")]
    Transport { url: String, message: String },
    #[error("{url}: the answer is not an OpenAI chat completion ({message}): {excerpt:?}")]
    Garbage { url: String, message: String, excerpt: String },
    #[error("cannot encode an image for the request: {0}")]
    Image(String),
}

pub type Result<T, E = OpenAiError> = std::result::Result<T, E>;

/// Where and how to reach the server.
#[derive(Clone, Debug, PartialEq)]
pub struct ChatConfig {
    /// e.g. `http://127.0.0.1:8000` or `https://api.openai.com` (a trailing `/v1` is accepted).
    pub base_url: String,
    pub model: String,
    /// Sent as `Authorization: Bearer …` when set.
    pub api_key: Option<String>,
    /// Total time one attempt may take (connect, send, wait, read).
    pub timeout: Duration,
    /// Retries after the first attempt (429, 5xx, transport failures).
    pub max_retries: u32,
    /// First backoff; doubled each retry up to `max_backoff`.
    pub initial_backoff: Duration,
    pub max_backoff: Duration,
    pub max_tokens: Option<u32>,
    pub temperature: Option<f32>,
    /// Sampling seed, sent as `seed` (OpenAI, llama.cpp and vLLM honour it); KAT changes it
    /// between its retries so a resent prompt is sampled differently.
    pub seed: Option<u64>,
}

impl ChatConfig {
    /// A configuration with the default timeouts and retries (60 s an attempt, 4 retries from 0.5 s).
    pub fn new(base_url: &str, model: &str) -> Self {
        ChatConfig {
            base_url: base_url.to_string(),
            model: model.to_string(),
            api_key: None,
            timeout: Duration::from_secs(60),
            max_retries: 4,
            initial_backoff: Duration::from_millis(500),
            max_backoff: Duration::from_secs(30),
            max_tokens: Some(300),
            temperature: Some(0.0),
            seed: None,
        }
    }

    /// From `{prefix}_URL`, `{prefix}_MODEL` and optionally `{prefix}_API_KEY` and
    /// `{prefix}_TIMEOUT_S` (e.g. prefix `RPX_VLM`; the executor's LLM uses `RPX_LLM`).
    pub fn from_env(prefix: &str) -> Result<Self> {
        Self::from_env_with_model(prefix, None)
    }

    /// As [`ChatConfig::from_env`], with the model given by the caller (then `{prefix}_MODEL` is
    /// not needed), e.g. a pipeline parameter that is part of a cache address.
    pub fn from_env_with_model(prefix: &str, model: Option<&str>) -> Result<Self> {
        let get = |k: &str| std::env::var(format!("{prefix}_{k}")).ok().filter(|v| !v.trim().is_empty());
        let url = get("URL").ok_or_else(|| OpenAiError::NotConfigured {
            what: "OpenAI-compatible server",
            var: format!("{prefix}_URL"),
            hint: "the base URL of a chat-completions server, e.g. http://127.0.0.1:8000; with _MODEL and, if it needs one, _API_KEY",
        })?;
        let model = model.map(str::to_string).filter(|m| !m.is_empty()).or_else(|| get("MODEL")).ok_or_else(|| OpenAiError::NotConfigured {
            what: "model name",
            var: format!("{prefix}_MODEL"),
            hint: "the model the server should run, as its /v1/models lists it",
        })?;
        let mut c = ChatConfig::new(&url, &model);
        c.api_key = get("API_KEY");
        if let Some(t) = get("TIMEOUT_S").and_then(|t| t.parse::<f64>().ok()).filter(|t| *t > 0.0) {
            c.timeout = Duration::from_secs_f64(t);
        }
        Ok(c)
    }

    /// The endpoint URL.
    pub fn endpoint(&self) -> String {
        let base = self.base_url.trim_end_matches('/');
        let base = base.strip_suffix("/v1").unwrap_or(base);
        format!("{base}/v1/chat/completions")
    }
}

/// One part of a message's content.
#[derive(Clone, Debug, PartialEq)]
pub enum ContentPart {
    Text(String),
    /// A URL the server fetches, or a `data:image/...;base64,` URL.
    ImageUrl(String),
}

impl ContentPart {
    pub fn text(t: impl Into<String>) -> Self {
        ContentPart::Text(t.into())
    }

    /// An image as a base64 PNG data URL (lossless; larger).
    pub fn png(image: &RgbImage) -> Result<Self> {
        let mut buf = Cursor::new(Vec::new());
        image.write_to(&mut buf, image::ImageFormat::Png).map_err(|e| OpenAiError::Image(e.to_string()))?;
        Ok(Self::data_url("image/png", buf.get_ref()))
    }

    /// An image as a base64 JPEG data URL at `quality` (1–100).
    pub fn jpeg(image: &RgbImage, quality: u8) -> Result<Self> {
        let mut buf = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality.clamp(1, 100))
            .encode_image(image)
            .map_err(|e| OpenAiError::Image(e.to_string()))?;
        Ok(Self::data_url("image/jpeg", &buf))
    }

    fn data_url(mime: &str, bytes: &[u8]) -> Self {
        ContentPart::ImageUrl(format!("data:{mime};base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)))
    }

    fn to_json(&self) -> Value {
        match self {
            ContentPart::Text(t) => json!({"type": "text", "text": t}),
            ContentPart::ImageUrl(u) => json!({"type": "image_url", "image_url": {"url": u}}),
        }
    }
}

/// One chat message.
#[derive(Clone, Debug, PartialEq)]
pub struct ChatMessage {
    /// "system", "user" or "assistant".
    pub role: String,
    pub content: Vec<ContentPart>,
}

impl ChatMessage {
    pub fn system(text: impl Into<String>) -> Self {
        ChatMessage { role: "system".into(), content: vec![ContentPart::Text(text.into())] }
    }
    pub fn user(content: Vec<ContentPart>) -> Self {
        ChatMessage { role: "user".into(), content }
    }
    pub fn assistant(text: impl Into<String>) -> Self {
        ChatMessage { role: "assistant".into(), content: vec![ContentPart::Text(text.into())] }
    }

    fn to_json(&self) -> Value {
        // A text-only message as a plain string: every server accepts that form.
        match self.content.as_slice() {
            [ContentPart::Text(t)] => json!({"role": self.role, "content": t}),
            parts => json!({"role": self.role, "content": parts.iter().map(ContentPart::to_json).collect::<Vec<_>>()}),
        }
    }
}

/// The first choice of a completion.
#[derive(Clone, Debug, PartialEq)]
pub struct ChatReply {
    pub text: String,
    /// The model the server says answered.
    pub model: Option<String>,
    pub finish_reason: Option<String>,
    /// Attempts it took (1 = no retry).
    pub attempts: u32,
}

/// A chat-completions client; cheap to clone (the connection pool is shared).
#[derive(Clone, Debug)]
pub struct ChatClient {
    config: ChatConfig,
    agent: ureq::Agent,
}

/// Statuses worth retrying: rate limiting and server-side failures.
fn retryable(status: u16) -> bool {
    status == 429 || status == 408 || (500..600).contains(&status)
}

impl ChatClient {
    pub fn new(config: ChatConfig) -> Result<Self> {
        let url = config.endpoint();
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(OpenAiError::Transport { url, message: "the base URL must start with http:// or https://".into() });
        }
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(config.timeout))
            // Statuses are read and judged here (retry or report with the server's body).
            .http_status_as_error(false)
            .build()
            .into();
        Ok(ChatClient { config, agent })
    }

    pub fn config(&self) -> &ChatConfig {
        &self.config
    }

    /// The request body for `messages` (public so callers can log or cache on it).
    pub fn request_body(&self, messages: &[ChatMessage]) -> Value {
        let mut body = json!({
            "model": self.config.model,
            "messages": messages.iter().map(ChatMessage::to_json).collect::<Vec<_>>(),
        });
        if let Some(t) = self.config.max_tokens {
            body["max_tokens"] = json!(t);
        }
        if let Some(t) = self.config.temperature {
            body["temperature"] = json!(t);
        }
        if let Some(s) = self.config.seed {
            body["seed"] = json!(s);
        }
        body
    }

    /// Send `messages`, retrying as configured, and return the first choice's text.
    pub fn complete(&self, messages: &[ChatMessage]) -> Result<ChatReply> {
        let url = self.config.endpoint();
        let body = serde_json::to_string(&self.request_body(messages)).map_err(|e| OpenAiError::Transport { url: url.clone(), message: e.to_string() })?;
        let mut backoff = self.config.initial_backoff;
        let attempts = self.config.max_retries + 1;
        let mut last = String::new();
        for attempt in 1..=attempts {
            let mut req = self.agent.post(&url).header("Content-Type", "application/json");
            if let Some(key) = &self.config.api_key {
                req = req.header("Authorization", format!("Bearer {key}"));
            }
            let wait = match req.send(body.as_str()) {
                Ok(resp) => {
                    let status = resp.status().as_u16();
                    let retry_after = resp
                        .headers()
                        .get("retry-after")
                        .and_then(|v| v.to_str().ok())
                        .and_then(|v| v.trim().parse::<f64>().ok())
                        .filter(|s| s.is_finite() && *s >= 0.0)
                        .map(Duration::from_secs_f64);
                    let text = resp.into_body().read_to_string().map_err(|e| OpenAiError::Transport { url: url.clone(), message: format!("reading the answer: {e}") });
                    if (200..300).contains(&status) {
                        let mut reply = parse_reply(&url, &text?)?;
                        reply.attempts = attempt;
                        return Ok(reply);
                    }
                    let text = text.unwrap_or_default();
                    if !retryable(status) {
                        return Err(OpenAiError::Status { url, status, body: excerpt(&text) });
                    }
                    last = format!("HTTP {status}: {}", excerpt(&text));
                    // The server's own hint wins, within reason (a bound keeps a build from hanging).
                    retry_after.map(|d| d.min(self.config.max_backoff.max(Duration::from_secs(60)))).unwrap_or(backoff)
                }
                Err(e) => {
                    last = e.to_string();
                    if matches!(e, ureq::Error::BadUri(_) | ureq::Error::Http(_)) {
                        return Err(OpenAiError::Transport { url, message: last });
                    }
                    backoff
                }
            };
            if attempt < attempts {
                std::thread::sleep(wait);
                backoff = (backoff * 2).min(self.config.max_backoff);
            }
        }
        Err(OpenAiError::GaveUp { url, attempts, last })
    }
}

fn excerpt(text: &str) -> String {
    let t = text.trim();
    match t.char_indices().nth(300) {
        Some((i, _)) => format!("{}…", &t[..i]),
        None => t.to_string(),
    }
}

fn parse_reply(url: &str, text: &str) -> Result<ChatReply> {
    let garbage = |message: &str| OpenAiError::Garbage { url: url.to_string(), message: message.to_string(), excerpt: excerpt(text) };
    let v: Value = serde_json::from_str(text).map_err(|e| garbage(&format!("not JSON: {e}")))?;
    if let Some(err) = v.get("error") {
        return Err(garbage(&format!("the server reports an error: {err}")));
    }
    let choice = v.get("choices").and_then(|c| c.get(0)).ok_or_else(|| garbage("no choices[0]"))?;
    let content = choice.get("message").and_then(|m| m.get("content")).ok_or_else(|| garbage("no choices[0].message.content"))?;
    // Some servers answer content as a list of text parts.
    let text_out = match content {
        Value::String(s) => s.clone(),
        Value::Array(parts) => parts.iter().filter_map(|p| p.get("text").and_then(Value::as_str)).collect::<Vec<_>>().join(""),
        _ => return Err(garbage("choices[0].message.content is not text")),
    };
    Ok(ChatReply {
        text: text_out,
        model: v.get("model").and_then(Value::as_str).map(str::to_string),
        finish_reason: choice.get("finish_reason").and_then(Value::as_str).map(str::to_string),
        attempts: 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_accepts_base_with_or_without_v1() {
        assert_eq!(ChatConfig::new("http://h:1", "m").endpoint(), "http://h:1/v1/chat/completions");
        assert_eq!(ChatConfig::new("http://h:1/v1/", "m").endpoint(), "http://h:1/v1/chat/completions");
    }

    #[test]
    fn missing_url_names_the_variable() {
        let err = ChatConfig::from_env("RPX_TEST_SURELY_UNSET").unwrap_err().to_string();
        assert!(err.contains("RPX_TEST_SURELY_UNSET_URL"), "{err}");
    }

    #[test]
    fn replies_parse_string_and_part_content_and_reject_garbage() {
        let r = parse_reply("u", r#"{"model":"m","choices":[{"message":{"role":"assistant","content":"hi"},"finish_reason":"stop"}]}"#).unwrap();
        assert_eq!((r.text.as_str(), r.model.as_deref(), r.finish_reason.as_deref()), ("hi", Some("m"), Some("stop")));
        let r = parse_reply("u", r#"{"choices":[{"message":{"content":[{"type":"text","text":"a"},{"type":"text","text":"b"}]}}]}"#).unwrap();
        assert_eq!(r.text, "ab");
        assert!(matches!(parse_reply("u", "<html>oops</html>"), Err(OpenAiError::Garbage { .. })));
        assert!(matches!(parse_reply("u", r#"{"choices":[]}"#), Err(OpenAiError::Garbage { .. })));
        let e = parse_reply("u", r#"{"error":{"message":"model not found"}}"#).unwrap_err().to_string();
        assert!(e.contains("model not found"), "{e}");
    }

    #[test]
    fn text_only_messages_are_plain_strings_and_images_are_parts() {
        let c = ChatClient::new(ChatConfig::new("http://127.0.0.1:9", "m")).unwrap();
        let img = RgbImage::from_pixel(4, 3, image::Rgb([200, 10, 10]));
        let body = c.request_body(&[ChatMessage::system("s"), ChatMessage::user(vec![ContentPart::text("q"), ContentPart::png(&img).unwrap()])]);
        assert_eq!(body["messages"][0]["content"], "s");
        assert_eq!(body["messages"][1]["content"][1]["type"], "image_url");
        let url = body["messages"][1]["content"][1]["image_url"]["url"].as_str().unwrap();
        let png = base64::engine::general_purpose::STANDARD.decode(url.strip_prefix("data:image/png;base64,").unwrap()).unwrap();
        let back = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(back, img);
    }
}
