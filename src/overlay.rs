//! TODO: overlay
