//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

/// The shared dev set (`../shared/eval/dev` beside the checkout), if this machine has it.
pub fn dev_dir() -> Option<PathBuf> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        here.join("../shared/eval/dev"),
        PathBuf::from("/work/shared/eval/dev"),
    ]
    .into_iter()
    .find(|p| p.join("README.md").exists())
}
