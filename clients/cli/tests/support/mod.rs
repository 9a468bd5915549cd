//! Shared plumbing of holoctl's end-to-end tests: the real holoplan server on a port-0 loopback
//! listener (in its own runtime thread, so tests stay plain and synchronous), and the holoctl
//! binary run against it.
#![allow(dead_code, unreachable_pub)]

#[path = "../../../../tests/support/ci_tools.rs"]
mod ci_tools;

use std::{
    net::SocketAddr,
    path::{Path, PathBuf},
    process::{Command, Output},
};

use tokio::sync::oneshot;

/// A running server; dropping it shuts the server down and waits for it.
pub struct TestServer {
    pub addr: SocketAddr,
    pub sessions_dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TestServer {
    /// Starts a server with the default configuration.
    pub fn start() -> Self {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .unwrap();
        let addr = listener.local_addr().unwrap();
        let sessions_dir = tempfile::tempdir().unwrap();
        let config = holoplan_server::Config::new(addr, sessions_dir.path().to_path_buf());
        let (stop, stopped) = oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            runtime
                .block_on(holoplan_server::run(listener, config, async move {
                    let _ = stopped.await;
                }))
                .unwrap();
        });
        Self {
            addr,
            sessions_dir,
            stop: Some(stop),
            thread: Some(thread),
        }
    }

    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Runs holoctl against this server with `args`.
    pub fn holoctl(&self, args: &[&str]) -> Run {
        holoctl_at(&self.url(), args)
    }
}

impl Drop for TestServer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(thread) = self.thread.take() {
            // A panic in the server thread fails the test here.
            if let Err(panic) = thread.join()
                && !std::thread::panicking()
            {
                std::panic::resume_unwind(panic);
            }
        }
    }
}

/// What a holoctl run did.
#[derive(Debug)]
pub struct Run {
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    /// Asserts success and returns stdout parsed as JSON.
    pub fn json(&self) -> serde_json::Value {
        assert_eq!(self.code, Some(0), "holoctl failed: {self:#?}");
        serde_json::from_str(&self.stdout)
            .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {self:#?}"))
    }

    /// Asserts a failure with exit status 1 and returns stderr.
    pub fn failure(&self) -> &str {
        assert_eq!(self.code, Some(1), "holoctl should have failed: {self:#?}");
        &self.stderr
    }
}

/// Runs holoctl with `--server url` and `args`.
pub fn holoctl_at(url: &str, args: &[&str]) -> Run {
    let Output {
        status,
        stdout,
        stderr,
    } = Command::new(env!("CARGO_BIN_EXE_holoctl"))
        .arg("--server")
        .arg(url)
        .args(args)
        .env_remove("HOLOPLAN_SERVER")
        .env_remove("HOLOPLAN_TOKEN")
        .output()
        .expect("holoctl runs");
    Run {
        code: status.code(),
        stdout: String::from_utf8(stdout).unwrap(),
        stderr: String::from_utf8(stderr).unwrap(),
    }
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The venv of Python test tools (grpcio, grpcio-tools), created on first use by
/// `.ci/py-tools` under a file lock, so parallel test binaries install it once.
pub fn py_tools() -> PathBuf {
    ci_tools::ready(&repo_root(), "py-tools", "HOLOPLAN_PY_TOOLS")
        .unwrap_or_else(|why| panic!("{why}"))
}
