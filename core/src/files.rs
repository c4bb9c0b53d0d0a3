//! Writing files so that nothing half-written is ever seen.
//!
//! ```
//! let dir = tempfile::tempdir().unwrap();
//! let p = dir.path().join("plan.json");
//! rpx_core::files::replace_file(&p, b"{}").unwrap();
//! rpx_core::files::replace_file(&p, b"{\"v\": 2}").unwrap();
//! assert_eq!(std::fs::read(&p).unwrap(), b"{\"v\": 2}");
//! assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1); // no temporary file left
//! ```

use std::path::Path;

/// Write `path` through a temporary file beside it and rename it into place, so a reader (or a
/// run stopped mid-write) sees the old file or the new one, never half of one.
pub fn replace_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}
