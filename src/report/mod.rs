//! Report (placeholder)
