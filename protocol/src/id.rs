//! Validated identifiers: fleet, agent and session ids.
//!
//! Each id is exactly one key-expression segment, so it can be spliced into a key such as
//! `cape/<fleet>/agent/<id>/pose` without changing the key's shape. The rule, the same for all
//! three kinds:
//!
//! - not empty, at most [`MAX_ID_LEN`] bytes (UTF-8);
//! - none of `/` (segment separator), `*` and `$` (wildcards), `#` and `?` (reserved by
//!   Zenoh for fragments and selectors), no whitespace and no control characters;
//! - does not start with `@` (a Zenoh verbatim chunk).
//!
//! Ids are validated when they are built ([`AgentId::new`], [`str::parse`], `TryFrom`) and
//! when a message is decoded, so a value of these types is always a safe segment.
//!
//! Ids order by byte-wise lexicographic order of their text (Rust's `str` order). Every
//! tie-break in the fleet ("the smallest id opens", "the smaller session id wins") uses this
//! order, so it is the same on every agent and in every language.

use std::borrow::Borrow;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Longest id accepted, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// Why a string is not a valid id.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IdError {
    /// The id is the empty string.
    #[error("{kind} id is empty")]
    Empty {
        /// Which kind of id ("fleet", "agent", "session").
        kind: &'static str,
    },
    /// The id is longer than [`MAX_ID_LEN`] bytes.
    #[error("{kind} id {id:?} is {len} bytes long; at most {MAX_ID_LEN} are allowed")]
    TooLong {
        /// Which kind of id.
        kind: &'static str,
        /// The offending id.
        id: String,
        /// Its length in bytes.
        len: usize,
    },
    /// The id contains a character that would change the shape of a key expression.
    #[error("{kind} id {id:?} contains {ch:?}, which is not allowed in a key segment")]
    ForbiddenChar {
        /// Which kind of id.
        kind: &'static str,
        /// The offending id.
        id: String,
        /// The first forbidden character.
        ch: char,
    },
    /// The id starts with `@`, which Zenoh reserves for verbatim chunks.
    #[error("{kind} id {id:?} starts with '@', which Zenoh reserves")]
    Reserved {
        /// Which kind of id.
        kind: &'static str,
        /// The offending id.
        id: String,
    },
}

/// Checks that `s` is a valid single key segment (see the module docs).
///
/// `kind` only names the id in the error message.
pub fn validate_segment(kind: &'static str, s: &str) -> Result<(), IdError> {
    if s.is_empty() {
        return Err(IdError::Empty { kind });
    }
    if s.len() > MAX_ID_LEN {
        return Err(IdError::TooLong {
            kind,
            id: s.to_owned(),
            len: s.len(),
        });
    }
    if let Some(ch) = s
        .chars()
        .find(|&c| matches!(c, '/' | '*' | '$' | '#' | '?') || c.is_whitespace() || c.is_control())
    {
        return Err(IdError::ForbiddenChar {
            kind,
            id: s.to_owned(),
            ch,
        });
    }
    if s.starts_with('@') {
        return Err(IdError::Reserved {
            kind,
            id: s.to_owned(),
        });
    }
    Ok(())
}

macro_rules! segment_id {
    ($(#[$meta:meta])* $name:ident, $kind:literal) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// Validates `s` as one key segment (see the [module docs](self)).
            pub fn new(s: impl Into<String>) -> Result<Self, IdError> {
                let s = s.into();
                validate_segment($kind, &s)?;
                Ok(Self(s))
            }

            /// The id as text.
            pub fn as_str(&self) -> &str {
                &self.0
            }

            /// The id as an owned string.
            pub fn into_string(self) -> String {
                self.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }

        impl AsRef<str> for $name {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }

        impl Borrow<str> for $name {
            fn borrow(&self) -> &str {
                &self.0
            }
        }

        impl FromStr for $name {
            type Err = IdError;
            fn from_str(s: &str) -> Result<Self, IdError> {
                Self::new(s)
            }
        }

        impl TryFrom<String> for $name {
            type Error = IdError;
            fn try_from(s: String) -> Result<Self, IdError> {
                Self::new(s)
            }
        }

        impl TryFrom<&str> for $name {
            type Error = IdError;
            fn try_from(s: &str) -> Result<Self, IdError> {
                Self::new(s)
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> String {
                id.0
            }
        }

        impl PartialEq<str> for $name {
            fn eq(&self, other: &str) -> bool {
                self.0 == other
            }
        }

        impl PartialEq<&str> for $name {
            fn eq(&self, other: &&str) -> bool {
                self.0 == *other
            }
        }
    };
}

segment_id!(
    /// A fleet name: the second segment of every key, `cape/<fleet>/...`.
    ///
    /// ```
    /// use cape_protocol::FleetId;
    /// let fleet: FleetId = "demo".parse()?;
    /// assert_eq!(fleet.as_str(), "demo");
    /// assert!("de/mo".parse::<FleetId>().is_err());
    /// # Ok::<(), cape_protocol::IdError>(())
    /// ```
    FleetId,
    "fleet"
);

segment_id!(
    /// The id of a participant: a vehicle agent (`car_1`), the simulator (`sim`) or a human
    /// operator sending instructions. Every message's `id` field is one.
    ///
    /// ```
    /// use cape_protocol::AgentId;
    /// let a = AgentId::new("car_1")?;
    /// let b = AgentId::new("car_2")?;
    /// assert!(a < b); // byte-wise order, used by every tie-break
    /// assert!(AgentId::new("car*").is_err());
    /// assert!(AgentId::new("").is_err());
    /// # Ok::<(), cape_protocol::IdError>(())
    /// ```
    AgentId,
    "agent"
);

segment_id!(
    /// The id of a negotiation session: the last segment of `cape/<fleet>/session/<id>`.
    ///
    /// Session ids are not chosen freely: [`crate::session::derive_session_id`] computes
    /// them from the content of the `SessionOpen`, and decoding rejects an open whose id
    /// does not match.
    SessionId,
    "session"
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_ordinary_ids() {
        for s in ["car_1", "a", "robot-7.left", "Δ", &"x".repeat(MAX_ID_LEN)] {
            assert!(AgentId::new(s).is_ok(), "{s}");
        }
    }

    #[test]
    fn rejects_bad_segments() {
        let long = "x".repeat(MAX_ID_LEN + 1);
        for s in [
            "", "a/b", "a*", "**", "$*", "a#b", "a?b", "a b", "a\tb", "a\nb", "@x", &long,
        ] {
            assert!(AgentId::new(s).is_err(), "{s:?}");
            assert!(FleetId::new(s).is_err(), "{s:?}");
            assert!(SessionId::new(s).is_err(), "{s:?}");
        }
    }

    #[test]
    fn error_names_kind_and_char() {
        let e = FleetId::new("a/b").unwrap_err();
        assert_eq!(
            e.to_string(),
            "fleet id \"a/b\" contains '/', which is not allowed in a key segment"
        );
    }

    #[test]
    fn serde_validates() {
        let ok: AgentId = serde_json::from_str("\"car_1\"").unwrap();
        assert_eq!(ok, "car_1");
        assert!(serde_json::from_str::<AgentId>("\"car/1\"").is_err());
        assert_eq!(serde_json::to_string(&ok).unwrap(), "\"car_1\"");
    }
}
