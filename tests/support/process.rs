//! The real `holoplan serve` process, for tests and benches that need what only a process
//! has: signals (SIGTERM, SIGKILL), its own resource limits, a sessions directory on a file
//! system of the test's choosing.
//!
//! Contract: [`ServeProcess::spawn`] starts the binary on a free loopback port with the given
//! sessions directory (a fresh temporary one by default) and returns at once;
//! [`ServeProcess::client`] waits (bounded) until it answers. Dropping it kills the process
//! and reaps it, so no test leaves a server behind.
#![allow(dead_code, unreachable_pub)]

use std::{
    net::SocketAddr,
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::Duration,
};

use holoplan_proto::pb::holo_plan_client::HoloPlanClient;
use tokio::time::Instant;
use tonic::transport::Channel;

use super::Client;

/// How to start `holoplan serve`.
#[derive(Debug, Default)]
pub struct Spawn {
    /// The sessions directory; `None`: a fresh temporary directory the process owns.
    pub sessions_dir: Option<PathBuf>,
    /// More `serve` arguments.
    pub args: Vec<String>,
    /// Start with SIGXFSZ ignored, so that a write past RLIMIT_FSIZE fails with EFBIG instead
    /// of killing the server (the disk-full tests lower that limit on the running process).
    pub ignore_sigxfsz: bool,
    /// Append the server's log (stderr) to this file instead of the test's stderr: a log on a
    /// disk, as under a service manager, whose writes can fail too.
    pub log_file: Option<PathBuf>,
}

/// `holoplan serve` on a free loopback port.
pub struct ServeProcess {
    child: Child,
    pub addr: SocketAddr,
    sessions_dir: PathBuf,
    _temp: Option<tempfile::TempDir>,
}

impl ServeProcess {
    /// `holoplan serve` with the defaults, recording into a temporary directory.
    pub fn start() -> Self {
        Self::spawn(Spawn::default())
    }

    /// `holoplan serve` as `spawn` says.
    pub fn spawn(spawn: Spawn) -> Self {
        // A port the kernel just handed out and took back: free for the child to bind.
        let addr = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let (temp, sessions_dir) = match spawn.sessions_dir {
            Some(dir) => (None, dir),
            None => {
                let temp = tempfile::tempdir().unwrap();
                let dir = temp.path().to_path_buf();
                (Some(temp), dir)
            }
        };
        let binary = env!("CARGO_BIN_EXE_holoplan");
        let mut command = if spawn.ignore_sigxfsz {
            // An ignored signal stays ignored across exec: the server inherits it, and the
            // child's pid is the server's.
            let mut bash = Command::new("bash");
            bash.args(["-c", "trap '' XFSZ; exec \"$0\" \"$@\"", binary]);
            bash
        } else {
            Command::new(binary)
        };
        let stderr = match &spawn.log_file {
            Some(path) => Stdio::from(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .expect("the server's log file opens"),
            ),
            None => Stdio::inherit(),
        };
        let child = command
            .args(["serve", "--listen", &addr.to_string(), "--sessions-dir"])
            .arg(&sessions_dir)
            .args(&spawn.args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("holoplan serve starts");
        Self {
            child,
            addr,
            sessions_dir,
            _temp: temp,
        }
    }

    /// The server's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Where it records.
    pub fn sessions_dir(&self) -> &Path {
        &self.sessions_dir
    }

    /// A connected client, once the server answers (within 60 s).
    pub async fn client(&self) -> Client {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            match Channel::from_shared(format!("http://{}", self.addr))
                .unwrap()
                .connect()
                .await
            {
                Ok(channel) => return HoloPlanClient::new(channel),
                Err(e) if Instant::now() < deadline => {
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
                Err(e) => panic!("holoplan serve did not come up: {e}"),
            }
        }
    }

    /// Sends `signal` (`-TERM`, `-KILL`, ...) to the server.
    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([signal, &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill {signal}");
    }

    /// Waits (bounded) for the process to end; its exit status.
    pub async fn wait(&mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(Instant::now() < deadline, "the server did not exit");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// The recordings in the sessions directory.
    pub fn recordings(&self) -> Vec<PathBuf> {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&self.sessions_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        files.sort();
        files
    }

    /// The one recording in the sessions directory.
    pub fn recording(&self) -> PathBuf {
        let files = self.recordings();
        assert_eq!(files.len(), 1, "{files:?}");
        files[0].clone()
    }

    /// The recording of session `id`.
    pub fn recording_of(&self, id: &str) -> PathBuf {
        self.sessions_dir.join(format!("session_{id}.mcap"))
    }
}

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `holoplan inspect FILE`'s output; panics unless it succeeds.
pub fn inspect(file: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_holoplan"))
        .arg("inspect")
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "holoplan inspect failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}
