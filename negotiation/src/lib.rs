//! CaPE fleet negotiation.
