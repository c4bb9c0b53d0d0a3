//! Helpers for the cross-crate end-to-end tests in `tests/`.
use std::path::PathBuf;

/// The workspace root (where the top-level Cargo.toml is).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Path of a workspace binary built by `cargo build --workspace --bins` (the Makefile does this
/// before running tests), in the same profile as the running test.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current test executable");
    // target/<profile>/deps/<test>-hash -> target/<profile>/<name>
    let dir = exe.parent().and_then(|d| d.parent()).expect("target profile dir");
    dir.join(name)
}

/// Fail loudly, with what to do, when a tool a test needs is missing from PATH.
pub fn require(tool: &str, package: &str) {
    let found = std::env::var_os("PATH").is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()));
    assert!(found, "`{tool}` is not on PATH: this test needs it. Run `make setup` (setup/setup.sh installs Debian's `{package}`) or `sudo apt-get install {package}`");
}

/// A real ROS 1 master (`rosmaster --core`, Debian's `ros-core`) on a free loopback port,
/// killed on drop.
pub struct RosMaster {
    child: std::process::Child,
    /// Its URI, e.g. `http://127.0.0.1:40123`.
    pub uri: String,
}

impl RosMaster {
    pub fn start() -> RosMaster {
        use std::net::{TcpListener, TcpStream};
        use std::time::{Duration, Instant};
        require("rosmaster", "ros-core");
        let port = TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr()).map(|a| a.port()).expect("a free local port");
        let child = std::process::Command::new("rosmaster")
            .args(["--core", "-p", &port.to_string()])
            .env("ROS_HOME", std::env::temp_dir().join("rpx-ros-home"))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("rosmaster starts");
        let t0 = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(t0.elapsed() < Duration::from_secs(15), "rosmaster did not listen on {port}");
            std::thread::sleep(Duration::from_millis(50));
        }
        RosMaster { child, uri: format!("http://127.0.0.1:{port}") }
    }
}

impl Drop for RosMaster {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
