//! Cross-crate integration tests for CaPE fleet live in `tests/tests/`.
