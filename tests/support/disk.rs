//! A sessions directory that really runs out of space when a test says so, for a
//! `holoplan serve` child process (issue 16, points 5 and 10).
//!
//! Two ways, both real failures of the server's own writes (not a simulated error):
//!
//! - [`DiskMode::Tmpfs`]: the directory is a small tmpfs this test mounts (needs the right to
//!   mount, e.g. root); [`SmallDisk::fill`] writes a filler file until the file system says
//!   ENOSPC, [`SmallDisk::free`] deletes it.
//! - [`DiskMode::FileSizeLimit`], where mounting is not permitted: `fill` lowers the server's
//!   RLIMIT_FSIZE (with `prlimit --pid`) to the size of the smallest recording, so no
//!   recording can grow and every write past the limit fails with EFBIG; `free` lifts the
//!   limit. The server must have been started with SIGXFSZ ignored
//!   ([`super::process::Spawn::ignore_sigxfsz`]), or the first such write kills it.
//!
//! [`SmallDisk::new`] picks tmpfs when it can mount, else the limit; if neither works it panics
//! saying why: a disk-full test never silently passes without a full disk. The tmpfs is
//! unmounted on drop (drop the server first: a mounted directory in use cannot be unmounted
//! cleanly, and a lazy unmount is the fallback).
#![allow(dead_code, unreachable_pub)]

use std::{
    io::Write,
    path::{Path, PathBuf},
    process::Command,
};

/// How the disk is made full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiskMode {
    /// A small tmpfs filled by a filler file.
    Tmpfs,
    /// The server's RLIMIT_FSIZE lowered to the size of its files.
    FileSizeLimit,
}

/// The sessions directory of a disk-full test.
pub struct SmallDisk {
    dir: tempfile::TempDir,
    mode: DiskMode,
}

/// The filler's name: no `.mcap`, so the server's quota and rotation take it for an operator's
/// file, as they would any other file on a shared disk.
const FILLER: &str = "filler.bin";

impl SmallDisk {
    /// A tmpfs of `size_bytes` if this process may mount one, else a file-size-limited
    /// directory; `HOLOPLAN_TEST_DISK=fsize` forces the latter (to test the fallback).
    pub fn new(size_bytes: u64) -> Self {
        let forced = std::env::var("HOLOPLAN_TEST_DISK").ok();
        if forced.as_deref() != Some("fsize") {
            let dir = tempfile::tempdir().unwrap();
            let mounted = Command::new("mount")
                .args(["-t", "tmpfs", "-o", &format!("size={size_bytes}"), "tmpfs"])
                .arg(dir.path())
                .stderr(std::process::Stdio::null())
                .status()
                .is_ok_and(|s| s.success());
            if mounted {
                return Self {
                    dir,
                    mode: DiskMode::Tmpfs,
                };
            }
        }
        Self::file_size_limit()
    }

    /// A directory whose server gets its RLIMIT_FSIZE lowered by [`SmallDisk::fill`].
    pub fn file_size_limit() -> Self {
        let prlimit = Command::new("prlimit").arg("--version").output();
        assert!(
            prlimit.is_ok_and(|o| o.status.success()),
            "cannot make a disk full: mounting a tmpfs is not permitted here and `prlimit` \
             (util-linux) is missing; install util-linux or run as root"
        );
        Self {
            dir: tempfile::tempdir().unwrap(),
            mode: DiskMode::FileSizeLimit,
        }
    }

    /// The sessions directory.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// How the disk is made full.
    pub fn mode(&self) -> DiskMode {
        self.mode
    }

    /// Makes the disk full now for the server process `pid`: no recording can grow.
    pub fn fill(&self, pid: u32) {
        match self.mode {
            DiskMode::Tmpfs => {
                let mut filler = std::fs::File::create(self.path().join(FILLER)).unwrap();
                // Big blocks first, then small ones, to take the last free page too.
                for block in [1 << 20, 4096, 1] {
                    let bytes = vec![0u8; block];
                    loop {
                        match filler.write_all(&bytes) {
                            Ok(()) => {}
                            Err(e) if e.kind() == std::io::ErrorKind::StorageFull => break,
                            Err(e) => panic!("filling the tmpfs: {e}"),
                        }
                    }
                }
            }
            DiskMode::FileSizeLimit => {
                let smallest = self
                    .recordings()
                    .iter()
                    .map(|p| std::fs::metadata(p).unwrap().len())
                    .min()
                    .expect("a recording to stop");
                prlimit(pid, &format!("{smallest}:"));
            }
        }
    }

    /// Gives the space back.
    pub fn free(&self, pid: u32) {
        match self.mode {
            DiskMode::Tmpfs => std::fs::remove_file(self.path().join(FILLER)).unwrap(),
            DiskMode::FileSizeLimit => prlimit(pid, "unlimited:"),
        }
    }

    fn recordings(&self) -> Vec<PathBuf> {
        std::fs::read_dir(self.path())
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect()
    }
}

/// Sets the soft RLIMIT_FSIZE of process `pid` (`SOFT:` in prlimit's syntax).
fn prlimit(pid: u32, soft: &str) {
    let status = Command::new("prlimit")
        .args(["--pid", &pid.to_string(), &format!("--fsize={soft}")])
        .status()
        .expect("prlimit runs");
    assert!(status.success(), "prlimit --fsize={soft} failed: {status}");
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        if self.mode == DiskMode::Tmpfs {
            let path = self.dir.path();
            let unmounted = Command::new("umount")
                .arg(path)
                .status()
                .is_ok_and(|s| s.success());
            if !unmounted {
                let _ = Command::new("umount").arg("-l").arg(path).status();
            }
        }
    }
}
