//! Cross-crate integration, fault-injection and end-to-end tests live in `tests/tests/`.
