//! Running a child process and measuring it: wall time and peak resident memory (the kernel's
//! `ru_maxrss` of that one child, from `wait4`, so concurrent children do not mix).
//!
//! ```
//! let m = rpx_eval::measure::run_measured(std::process::Command::new("true")).unwrap();
//! assert!(m.success && m.max_rss_mb >= 0.0);
//! ```
use std::io::Read;
use std::process::{Command, Stdio};
use std::time::Instant;

use serde::{Deserialize, Serialize};

/// A finished child.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Measured {
    pub success: bool,
    /// Exit code; None when killed by a signal.
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
    pub seconds: f64,
    /// Peak resident set size, MB (MiB).
    pub max_rss_mb: f64,
}

/// Run `cmd` to completion, capturing its output; an error only when it could not be started
/// or waited for.
pub fn run_measured(mut cmd: Command) -> std::io::Result<Measured> {
    let t = Instant::now();
    let mut child = cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn()?;
    let (mut out, mut err) = (child.stdout.take(), child.stderr.take());
    // Read both pipes on their own threads: a child filling one pipe while we block on the
    // other would deadlock.
    let ho = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(o) = out.as_mut() {
            let _ = o.read_to_end(&mut s);
        }
        s
    });
    let he = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(e) = err.as_mut() {
            let _ = e.read_to_end(&mut s);
        }
        s
    });
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: rusage is plain data; wait4 fills it for this child only. `child` is not waited
    // on through std afterwards (dropping a Child does not wait).
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = loop {
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if r == -1 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            continue;
        }
        break r;
    };
    if r == -1 {
        return Err(std::io::Error::last_os_error());
    }
    let stdout = String::from_utf8_lossy(&ho.join().unwrap_or_default()).to_string();
    let stderr = String::from_utf8_lossy(&he.join().unwrap_or_default()).to_string();
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    Ok(Measured { success: code == Some(0), code, stdout, stderr, seconds: t.elapsed().as_secs_f64(), max_rss_mb: usage.ru_maxrss as f64 / 1024.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_memory_exit_code_and_output() {
        // A child that allocates ~64 MB of touched memory reports at least that much.
        let mut c = Command::new("python3");
        c.args(["-c", "import sys; b = bytearray(64 * 1024 * 1024); print('hi'); sys.stderr.write('err'); sys.exit(3)"]);
        let Ok(m) = run_measured(c) else {
            eprintln!("python3 not available; skipped");
            return;
        };
        assert_eq!(m.code, Some(3));
        assert!(!m.success);
        assert_eq!(m.stdout.trim(), "hi");
        assert_eq!(m.stderr, "err");
        assert!(m.max_rss_mb > 60.0, "{} MB", m.max_rss_mb);
        let small = run_measured(Command::new("true")).unwrap();
        assert!(small.success && small.max_rss_mb < m.max_rss_mb);
        assert!(run_measured(Command::new("/nonexistent/binary")).is_err());
    }
}
