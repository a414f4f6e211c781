//! Cross-crate tests for arcade (filled in by its issue).
