//! CaPE fleet wire protocol.
