//! Synthetic capture generator.
