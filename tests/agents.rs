//! Cross-crate tests for agents (filled in by its issue).
