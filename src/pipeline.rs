//! The thread pipeline: capture thread → bounded queue → detection workers → reordering →
//! sinks, with drop counting and per-stage latency statistics.

use crate::config::{check_range, Invalid};
use serde::{Deserialize, Serialize};

/// The `[pipeline]` section of the config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Detection worker threads; 0 means one per core.
    pub workers: usize,
    /// Frames waiting for a worker before the oldest is dropped.
    pub queue: usize,
    /// Seconds between statistics log lines (0 = never).
    pub stats_interval_s: f64,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            workers: 0,
            queue: 2,
            stats_interval_s: 10.0,
        }
    }
}

impl PipelineConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("workers", self.workers, 0, 256)?;
        check_range("queue", self.queue, 1, 64)?;
        check_range("stats_interval_s", self.stats_interval_s, 0.0, 86400.0)?;
        Ok(())
    }
}
