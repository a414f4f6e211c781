//! Cross-crate tests for locomotion (filled in by its issue).
