//! TODO: tune
