//! The HTTP side of the `openai` language backend: a blocking client for any
//! OpenAI-compatible `/v1/chat/completions` server (vLLM, Ollama, llama.cpp's server, hosted
//! APIs), behind [`cape_negotiation::openai::chat::ChatTransport`]. The prompts, pictures
//! and answer parsing are the negotiation crate's; this module only carries the request.
//!
//! The deadline is the step's whole budget (`timeout_s`): every attempt, and every pause
//! before a retry, must fit in it, so a step that cannot be answered ends in a
//! [`BackendError`] (and the caller's offline fallback) no later than the deadline, however
//! the server misbehaves. Retried: connection failures, HTTP 429 (after its `Retry-After`, or
//! a short growing pause) and 5xx. Not retried: other 4xx (a wrong model name, an image part a
//! text-only model refuses, a bad key), a timeout (the budget is gone), and a 200 whose body
//! is not a chat completion.
//!
//! The API key comes from the environment variable the config names (`api_key_env`); it is
//! sent as a bearer token and never logged or printed.

use cape_negotiation::backend::{BackendError, Step, TokenUsage};
use cape_negotiation::openai::chat::{ChatTransport, Message};
use cape_planner::fleet::OpenAiConfig;
use serde::{Deserialize, Serialize};
use std::error::Error as _;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

#[derive(Serialize)]
struct Request<'a> {
    model: &'a str,
    messages: &'a [Message],
    temperature: f64,
    max_tokens: u32,
    stream: bool,
}

#[derive(Deserialize)]
struct Response {
    #[serde(default)]
    choices: Vec<Choice>,
    #[serde(default)]
    usage: Option<Usage>,
}

#[derive(Deserialize)]
struct Choice {
    message: AnswerMessage,
}

#[derive(Deserialize)]
struct AnswerMessage {
    #[serde(default)]
    content: Option<String>,
}

#[derive(Deserialize)]
struct Usage {
    #[serde(default)]
    prompt_tokens: u64,
    #[serde(default)]
    completion_tokens: u64,
}

/// The largest answer body read, bytes; a longer one is unusable.
const MAX_BODY: usize = 1 << 20;

/// The first pause before a retry without `Retry-After`; doubled each time.
const FIRST_BACKOFF: Duration = Duration::from_millis(200);

/// Why the client could not be built from `[language.openai]`.
#[derive(Debug, thiserror::Error)]
pub enum LlmSetupError {
    /// `timeout_s` is not a positive number of seconds.
    #[error("[language.openai] timeout_s = {0} is not a positive number of seconds")]
    Timeout(f64),
    /// `base_url` is not an http(s) URL.
    #[error("[language.openai] base_url {0:?} must start with http:// or https://")]
    BaseUrl(String),
}

/// The blocking HTTP client of the `openai` backend: a [`ChatTransport`] to
/// `{base_url}/chat/completions`. Call it from a thread that may block (the agent runs
/// language steps on tokio's blocking pool), never from inside an async task.
pub struct HttpChat {
    cfg: OpenAiConfig,
    timeout: Duration,
    url: String,
    /// Never printed: `Debug` says only whether it is set.
    api_key: Option<String>,
    /// Built on first use, on the calling (blocking) thread: reqwest's blocking client may
    /// not be built inside an async context, and the agent builds its languages in one.
    http: OnceLock<Result<reqwest::blocking::Client, String>>,
    usage: Mutex<TokenUsage>,
}

impl std::fmt::Debug for HttpChat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HttpChat")
            .field("url", &self.url)
            .field("model", &self.cfg.model)
            .field("api_key", &self.api_key.as_ref().map(|_| "(set)"))
            .finish()
    }
}

impl HttpChat {
    /// The client `cfg` describes, with the API key read from the environment variable
    /// `cfg.api_key_env`. No key (unset or empty), no `Authorization` header: local servers
    /// (Ollama, llama.cpp, vLLM without `--api-key`) need none.
    pub fn from_config(cfg: &OpenAiConfig) -> Result<HttpChat, LlmSetupError> {
        let key = std::env::var(&cfg.api_key_env)
            .ok()
            .filter(|k| !k.trim().is_empty());
        if key.is_none() {
            tracing::info!(
                variable = %cfg.api_key_env,
                "no API key in the environment: requests carry no Authorization header"
            );
        }
        HttpChat::with_key(cfg, key)
    }

    /// The client `cfg` describes, sending `api_key` as a bearer token when there is one.
    pub fn with_key(
        cfg: &OpenAiConfig,
        api_key: Option<String>,
    ) -> Result<HttpChat, LlmSetupError> {
        let timeout = Duration::try_from_secs_f64(cfg.timeout_s)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or(LlmSetupError::Timeout(cfg.timeout_s))?;
        let base = cfg.base_url.trim_end_matches('/');
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(LlmSetupError::BaseUrl(cfg.base_url.clone()));
        }
        let url = format!("{base}/chat/completions");
        Ok(HttpChat {
            cfg: cfg.clone(),
            timeout,
            url,
            api_key,
            http: OnceLock::new(),
            usage: Mutex::new(TokenUsage::default()),
        })
    }

    fn http(&self) -> Result<&reqwest::blocking::Client, BackendError> {
        self.http
            .get_or_init(|| {
                reqwest::blocking::Client::builder()
                    .connect_timeout(self.timeout)
                    .build()
                    .map_err(|e| format!("building the HTTP client: {}", error_chain(&e)))
            })
            .as_ref()
            .map_err(|e| BackendError::Unavailable(e.clone()))
    }

    fn record(&self, requests: u64, prompt: u64, completion: u64) {
        if let Ok(mut u) = self.usage.lock() {
            *u = u.add(&TokenUsage {
                prompt_tokens: prompt,
                completion_tokens: completion,
                requests,
            });
        }
    }

    /// Sends `messages` for `step` and returns the answer's text.
    fn send(&self, step: Step, messages: &[Message]) -> Result<String, BackendError> {
        let started = Instant::now();
        let deadline = started + self.timeout;
        let budget_s = self.timeout.as_secs_f64();
        let body = serde_json::to_vec(&Request {
            model: &self.cfg.model,
            messages,
            temperature: self.cfg.temperature,
            max_tokens: self.cfg.max_tokens,
            stream: false,
        })
        .map_err(|e| BackendError::InvalidContext {
            step,
            reason: format!("the request cannot be encoded: {e}"),
        })?;
        let mut last_failure = String::new();
        for attempt in 0..=self.cfg.max_retries {
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                break;
            };
            if left.is_zero() {
                break;
            }
            let mut req = self
                .http()?
                .post(&self.url)
                .timeout(left)
                .header(reqwest::header::CONTENT_TYPE, "application/json")
                .body(body.clone());
            if let Some(key) = &self.api_key {
                req = req.bearer_auth(key);
            }
            self.record(1, 0, 0);
            let pause = match req.send() {
                Err(e) if e.is_timeout() => {
                    return Err(BackendError::Timeout { seconds: budget_s });
                }
                Err(e) => {
                    // reqwest's own message repeats the URL; its sources say why.
                    let why = e.source().map_or_else(|| e.to_string(), error_chain);
                    last_failure = format!("request to {} failed: {why}", self.url);
                    backoff(attempt)
                }
                Ok(resp) => {
                    let status = resp.status();
                    let retry_after = retry_after(&resp);
                    let text = read_body(resp, budget_s)?;
                    if status.is_success() {
                        return self.answer(step, &text);
                    }
                    last_failure = format!("HTTP {status}: {}", excerpt(&text));
                    if status.as_u16() == 429 || status.is_server_error() {
                        retry_after.unwrap_or_else(|| backoff(attempt))
                    } else {
                        return Err(BackendError::Unavailable(last_failure));
                    }
                }
            };
            if attempt == self.cfg.max_retries {
                break;
            }
            let now = Instant::now();
            if now + pause >= deadline {
                // The pause alone would use up the budget: give up now, not at the deadline.
                break;
            }
            tracing::debug!(%step, attempt, pause_ms = pause.as_millis() as u64, failure = %last_failure, "retrying");
            std::thread::sleep(pause);
        }
        if last_failure.is_empty() {
            Err(BackendError::Timeout { seconds: budget_s })
        } else {
            Err(BackendError::Unavailable(format!(
                "{last_failure} (gave up after {:.1} s)",
                started.elapsed().as_secs_f64()
            )))
        }
    }

    /// The text of a 200 answer, recording its usage.
    fn answer(&self, step: Step, body: &str) -> Result<String, BackendError> {
        let bad = |reason: String| BackendError::BadResponse { step, reason };
        let resp: Response = serde_json::from_str(body)
            .map_err(|e| bad(format!("not a chat completion ({e}): {}", excerpt(body))))?;
        if let Some(u) = &resp.usage {
            self.record(0, u.prompt_tokens, u.completion_tokens);
        }
        let text = resp
            .choices
            .into_iter()
            .next()
            .and_then(|c| c.message.content)
            .ok_or_else(|| bad("the answer has no choices[0].message.content".into()))?;
        if text.trim().is_empty() {
            return Err(bad("the answer is empty".into()));
        }
        Ok(text)
    }
}

impl ChatTransport for HttpChat {
    fn complete(&self, step: Step, messages: &[Message]) -> Result<String, BackendError> {
        self.send(step, messages)
    }

    fn model(&self) -> &str {
        &self.cfg.model
    }

    fn usage(&self) -> TokenUsage {
        self.usage.lock().map(|u| *u).unwrap_or_default()
    }
}

/// Reads at most [`MAX_BODY`] bytes of the body as text (lossy: a model's bytes are not
/// trusted to be UTF-8).
fn read_body(resp: reqwest::blocking::Response, budget_s: f64) -> Result<String, BackendError> {
    use std::io::Read;
    let mut buf = Vec::new();
    let mut limited = resp.take(MAX_BODY as u64 + 1);
    if let Err(e) = limited.read_to_end(&mut buf) {
        let timed_out = e.kind() == std::io::ErrorKind::TimedOut
            || e.get_ref()
                .and_then(|inner| inner.downcast_ref::<reqwest::Error>())
                .is_some_and(reqwest::Error::is_timeout);
        return Err(if timed_out {
            BackendError::Timeout { seconds: budget_s }
        } else {
            BackendError::Unavailable(format!("reading the answer: {}", error_chain(&e)))
        });
    }
    buf.truncate(MAX_BODY);
    Ok(String::from_utf8_lossy(&buf).into_owned())
}

/// The pause a 429 or 503 asks for, in whole seconds (an HTTP date is not honoured).
fn retry_after(resp: &reqwest::blocking::Response) -> Option<Duration> {
    let v = resp.headers().get(reqwest::header::RETRY_AFTER)?;
    let secs: f64 = v.to_str().ok()?.trim().parse().ok()?;
    (secs.is_finite() && secs >= 0.0).then(|| Duration::from_secs_f64(secs.min(3600.0)))
}

fn backoff(attempt: u32) -> Duration {
    FIRST_BACKOFF.saturating_mul(1 << attempt.min(6))
}

/// The error and its sources on one line (reqwest's top-level message alone rarely says
/// why, e.g. "connection refused").
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(cause) = src {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        src = cause.source();
    }
    s
}

/// The first 200 characters of a body, on one line, for an error message.
fn excerpt(body: &str) -> String {
    let one_line: String = body
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .take(200)
        .collect();
    if body.chars().count() > 200 {
        format!("{one_line}…")
    } else {
        one_line
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(base_url: &str) -> OpenAiConfig {
        OpenAiConfig {
            base_url: base_url.into(),
            model: "m".into(),
            api_key_env: "CAPE_TEST_UNUSED_KEY".into(),
            timeout_s: 1.0,
            max_retries: 0,
            temperature: 0.0,
            max_tokens: 16,
            images: false,
        }
    }

    #[test]
    fn the_key_is_not_in_debug_output() {
        let c = HttpChat::with_key(&cfg("http://127.0.0.1:9/v1"), Some("sk-secret-123".into()))
            .expect("client");
        let d = format!("{c:?}");
        assert!(!d.contains("sk-secret-123"), "{d}");
        assert!(d.contains("(set)"));
    }

    #[test]
    fn bad_settings_are_refused_with_the_key_that_is_wrong() {
        let e = HttpChat::with_key(&cfg("localhost:11434/v1"), None).expect_err("no scheme");
        assert!(e.to_string().contains("base_url"), "{e}");
        let bad_timeout = OpenAiConfig {
            timeout_s: f64::NAN,
            ..cfg("http://127.0.0.1:9/v1")
        };
        let e = HttpChat::with_key(&bad_timeout, None).expect_err("NaN timeout");
        assert!(e.to_string().contains("timeout_s"), "{e}");
    }

    #[test]
    fn excerpts_are_short_and_on_one_line() {
        let long = "x\n".repeat(500);
        let e = excerpt(&long);
        assert!(!e.contains('\n'));
        assert!(e.chars().count() <= 201);
    }
}
