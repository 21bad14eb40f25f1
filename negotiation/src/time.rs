//! Time as the state machine sees it: a clock reading passed in by the caller.

use std::fmt;
use std::ops::Add;

/// A reading of the caller's monotonic clock, in milliseconds from an arbitrary origin.
///
/// The negotiator never reads a clock itself: every input carries `now`, and
/// [`Negotiator::next_wakeup`](crate::Negotiator::next_wakeup) says when the caller should
/// call [`tick`](crate::Negotiator::tick) next. Tests drive it with a fake clock; the agent
/// passes `Instant` differences. Readings must not go backwards; a reading earlier than
/// a previous one is treated as equal to it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Millis(pub u64);

impl Millis {
    /// Zero, the origin.
    pub const ZERO: Millis = Millis(0);

    /// The reading `ms` milliseconds later (saturating).
    pub fn after(self, ms: u64) -> Millis {
        Millis(self.0.saturating_add(ms))
    }

    /// Milliseconds from `earlier` to `self`, 0 if `earlier` is later.
    pub fn since(self, earlier: Millis) -> u64 {
        self.0.saturating_sub(earlier.0)
    }
}

impl Add<u64> for Millis {
    type Output = Millis;
    fn add(self, ms: u64) -> Millis {
        self.after(ms)
    }
}

impl fmt::Display for Millis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ms", self.0)
    }
}
