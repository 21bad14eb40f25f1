//! The `openai` backend (design §7): any OpenAI-compatible `/v1/chat/completions` server —
//! vLLM, Ollama, llama.cpp's server, hosted APIs — behind [`LanguageBackend`].
//!
//! - [`prompts`]: the words of each step (the only prompts in the workspace).
//! - [`images`]: the rendered top-down context, PNG data URLs.
//! - [`chat`]: the request messages and the [`ChatTransport`] that sends them (the HTTP
//!   client is the agent's: this crate does no I/O).
//! - [`answer`]: reading a model's answer (fences, labels, prose, runaway length).
//!
//! Every failure is a [`BackendError`]; the agent then runs that step on the offline backend
//! and the decision log names the failure. An answer that parses is still only a proposal:
//! the program goes through the DSL parser and the verifier like any other, and an inferred
//! goal must be one of the map's places.
//!
//! Blocking: the methods block the calling thread as long as the transport does (the
//! agent's HTTP transport: up to `timeout_s`, on tokio's blocking pool).

pub mod answer;
pub mod chat;
pub mod images;
pub mod prompts;

use crate::backend::{
    BackendError, Goal, GoalContext, InferredGoal, InstructionContext, LanguageBackend,
    ProgramContext, Step, TokenUsage, UtteranceContext,
};
use chat::{ChatTransport, Content, ImageUrl, Message, Part};
use prompts::Prompt;
use std::sync::Arc;

/// The confidence given to a goal the model named without one.
pub const DEFAULT_CONFIDENCE: f64 = 0.5;

/// What a model answers for a peer it takes to be staying where it is.
const STAY: &str = "stay";

/// The OpenAI-compatible backend over a [`ChatTransport`]. Cheap to share (`Arc`); safe
/// to call from several threads.
pub struct OpenAiBackend {
    chat: Arc<dyn ChatTransport>,
    images: bool,
}

impl std::fmt::Debug for OpenAiBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenAiBackend")
            .field("model", &self.chat.model())
            .field("images", &self.images)
            .finish()
    }
}

impl OpenAiBackend {
    /// The backend over `chat`; with `images` false (text-only models) no picture is sent.
    pub fn new(chat: Arc<dyn ChatTransport>, images: bool) -> OpenAiBackend {
        OpenAiBackend { chat, images }
    }

    /// Asks the model for `step`: the pictures `draw` makes (none for a text-only model)
    /// beside the text `prompt` writes (told whether there are pictures to refer to).
    fn ask(
        &self,
        step: Step,
        draw: impl FnOnce() -> Vec<Vec<u8>>,
        prompt: impl FnOnce(bool) -> Prompt,
    ) -> Result<String, BackendError> {
        let pictures = if self.images { draw() } else { vec![] };
        let prompt = prompt(!pictures.is_empty());
        let user = if pictures.is_empty() {
            Content::Text(prompt.user)
        } else {
            let mut parts = vec![Part::Text { text: prompt.user }];
            parts.extend(pictures.iter().map(|png| Part::ImageUrl {
                image_url: ImageUrl {
                    url: images::data_url(png),
                },
            }));
            Content::Parts(parts)
        };
        let messages = [
            Message {
                role: "system",
                content: Content::Text(prompt.system),
            },
            Message {
                role: "user",
                content: user,
            },
        ];
        let answer = self.chat.complete(step, &messages)?;
        tracing::debug!(%step, answer = %answer, "model answer");
        Ok(answer)
    }
}

impl LanguageBackend for OpenAiBackend {
    fn name(&self) -> &str {
        "openai"
    }

    fn utterance(&self, ctx: &UtteranceContext<'_>) -> Result<String, BackendError> {
        let text = self.ask(
            Step::Utterance,
            || images::utterance(ctx),
            |with_image| prompts::utterance(ctx, with_image),
        )?;
        answer::sentence(Step::Utterance, &text)
    }

    fn infer_goals(&self, ctx: &GoalContext<'_>) -> Result<Vec<InferredGoal>, BackendError> {
        let s = &ctx.situation;
        // The session's other members; with no member peers listed, every peer (as the
        // offline backend does).
        let member_peers: Vec<&str> = s
            .peers
            .iter()
            .map(|p| p.id.as_str())
            .filter(|id| *id != s.me && s.members.iter().any(|m| m == id))
            .collect();
        let targets: Vec<&str> = if member_peers.is_empty() {
            s.peers
                .iter()
                .map(|p| p.id.as_str())
                .filter(|id| *id != s.me)
                .collect()
        } else {
            member_peers
        };
        if targets.is_empty() {
            return Ok(vec![]);
        }
        let text = self.ask(
            Step::Goal,
            || images::goals(ctx, &targets),
            |with_image| prompts::goals(ctx, &targets, with_image),
        )?;
        let mut names: Vec<&str> = s.map().places.iter().map(|p| p.name.as_str()).collect();
        names.push(STAY);
        let mut out = Vec::with_capacity(targets.len());
        for id in &targets {
            let named =
                answer::goal_for(&text, id, &names, targets.len() == 1).ok_or_else(|| {
                    BackendError::BadResponse {
                        step: Step::Goal,
                        reason: format!("no place named for {id}"),
                    }
                })?;
            let confidence = named.confidence.unwrap_or(DEFAULT_CONFIDENCE);
            let goal = s.map().place(&named.place).map(|p| Goal {
                pose: p.pose,
                place: Some(p.name.clone()),
            });
            out.push(InferredGoal {
                agent: (*id).to_string(),
                ranking: goal
                    .as_ref()
                    .map(|_| vec![(named.place.clone(), confidence)])
                    .unwrap_or_default(),
                goal,
                confidence,
            });
        }
        Ok(out)
    }

    fn instruction(&self, ctx: &InstructionContext<'_>) -> Result<String, BackendError> {
        let text = self.ask(
            Step::Instruction,
            || images::instruction(ctx),
            |with_image| prompts::instruction(ctx, with_image),
        )?;
        answer::sentence(Step::Instruction, &text)
    }

    fn program(&self, ctx: &ProgramContext<'_>) -> Result<String, BackendError> {
        if ctx.candidates.is_empty() {
            return Err(BackendError::InvalidContext {
                step: Step::Program,
                reason: "no candidate paths to choose from".into(),
            });
        }
        let text = self.ask(
            Step::Program,
            || images::program(ctx),
            |with_image| prompts::program(ctx, with_image),
        )?;
        answer::program(&text)
    }

    fn model(&self) -> Option<&str> {
        Some(self.chat.model())
    }

    fn usage(&self) -> TokenUsage {
        self.chat.usage()
    }
}
