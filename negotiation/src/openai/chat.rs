//! The chat messages of the `openai` backend, and the transport that carries them: the
//! backend builds [`Message`]s (text and image parts, in the OpenAI chat-completions shape)
//! and hands them to a [`ChatTransport`], which does the I/O. The crate itself opens no
//! socket; the agent's HTTP client (`cape_agent::llm`) is the transport in a vehicle, and
//! tests may put anything behind the trait.

use crate::backend::{BackendError, Step, TokenUsage};
use serde::Serialize;

/// One part of a user message: text, or an image as a data URL.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Part {
    /// Plain text.
    Text {
        /// The text.
        text: String,
    },
    /// An image, `data:image/png;base64,…`.
    ImageUrl {
        /// The image's URL.
        image_url: ImageUrl,
    },
}

/// The `image_url` object of an image part.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImageUrl {
    /// A data URL.
    pub url: String,
}

/// A chat message: the system prompt (text) or the user's turn (parts).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Message {
    /// `system` or `user`.
    pub role: &'static str,
    /// The content: text for the system message, parts for the user.
    pub content: Content,
}

/// Message content: a string, or a list of parts (text and images).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Content {
    /// Plain text.
    Text(String),
    /// Text and image parts.
    Parts(Vec<Part>),
}

/// Sends one chat request and returns the answer's text. Implementations enforce their own
/// deadline and retries and report every failure as a [`BackendError`]; they may block the
/// calling thread (the agent runs language steps on a blocking pool).
pub trait ChatTransport: Send + Sync {
    /// The answer to `messages`, for `step` (for error messages and logs).
    fn complete(&self, step: Step, messages: &[Message]) -> Result<String, BackendError>;

    /// The model's name, for the decision log.
    fn model(&self) -> &str;

    /// Tokens and requests so far (zeros when the transport does not know).
    fn usage(&self) -> TokenUsage {
        TokenUsage::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_has_text_and_image_parts_in_openai_form() {
        let m = Message {
            role: "user",
            content: Content::Parts(vec![
                Part::Text { text: "hi".into() },
                Part::ImageUrl {
                    image_url: ImageUrl {
                        url: "data:image/png;base64,AAAA".into(),
                    },
                },
            ]),
        };
        let v = serde_json::to_value(&m).expect("serialises");
        assert_eq!(
            v,
            serde_json::json!({"role": "user", "content": [
                {"type": "text", "text": "hi"},
                {"type": "image_url", "image_url": {"url": "data:image/png;base64,AAAA"}}
            ]})
        );
    }
}
