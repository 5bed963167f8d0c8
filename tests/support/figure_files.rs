//! Checks that a command wrote its figures: `DIR/<prefix>-<figure>.png` and
//! `.svg`, each more than a stub.

use std::path::Path;

/// Panics naming the first figure file that is missing or under 1000 bytes.
pub fn assert_written(dir: &Path, prefix: &str, figures: &[&str]) {
    for figure in figures {
        for ext in ["png", "svg"] {
            let path = dir.join(format!("{prefix}-{figure}.{ext}"));
            let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{} missing or empty", path.display());
        }
    }
}
