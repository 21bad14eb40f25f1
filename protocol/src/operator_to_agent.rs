//! What a human or operator sends an agent.

use serde::{Deserialize, Serialize};

use crate::codec::{Message, MAX_TEXT_BYTES};
use crate::id::AgentId;

/// A natural-language instruction from a human or operator to one agent, published on
/// `cape/<fleet>/agent/<to>/say` (`cape-agent say --to <to> "..."`).
///
/// | field | type | meaning |
/// |---|---|---|
/// | `v`, `id`, `seq` | | version, who is speaking (the operator's id), its sequence number |
/// | `to` | string | the agent addressed; must equal the `<id>` of the key |
/// | `text` | string | the instruction, at most 4096 bytes |
///
/// ```
/// use cape_protocol::{decode, Instruction};
/// let json = r#"{"v":1,"id":"operator","seq":0,"to":"car_1","text":"Keep to the right of island_1."}"#;
/// let i: Instruction = decode(json.as_bytes(), Some("car_1"))?;
/// assert_eq!(i.id.as_str(), "operator");
/// # Ok::<(), cape_protocol::DecodeError>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Instruction {
    /// Protocol version.
    pub v: u32,
    /// Who sends the instruction ("from"): an operator or human id.
    pub id: AgentId,
    /// Sender's sequence number.
    pub seq: u64,
    /// The agent addressed.
    pub to: AgentId,
    /// The instruction text.
    pub text: String,
}

impl Message for Instruction {
    fn sender(&self) -> &AgentId {
        &self.id
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn version(&self) -> u32 {
        self.v
    }
    fn key_id(&self) -> Option<&str> {
        Some(self.to.as_str())
    }
    fn validate(&self) -> Result<(), String> {
        if self.text.len() > MAX_TEXT_BYTES {
            return Err(format!(
                "`text` is {} bytes; at most {MAX_TEXT_BYTES} are allowed",
                self.text.len()
            ));
        }
        Ok(())
    }
}
