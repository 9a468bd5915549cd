//! Disk full for real (issue 16, points 5 and 10): the `holoplan serve` process's sessions
//! directory runs out of space while the arm moves. What must hold is in
//! [`support::faults::disk_full`]: the motion is stopped and ends ABORTED, GetSession reports
//! the recording FAILED with a reason, Execute and CommandGripper are refused
//! FAILED_PRECONDITION, Stop works, and the server keeps serving other sessions.
//!
//! Two ways to fill the disk (see `support::disk`): a small tmpfs where this process may mount
//! one, else the server's RLIMIT_FSIZE; the second test always uses the limit, so both paths
//! run wherever mounting works. Neither is ever skipped.

mod support;

use std::time::Duration;

use support::disk::{DiskMode, SmallDisk};

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

async fn run(disk: SmallDisk) -> support::faults::DiskFullFigures {
    let figures = tokio::time::timeout(BOUND, support::faults::disk_full(disk))
        .await
        .expect("the disk-full scenario finished within its bound")
        .unwrap_or_else(|broken| panic!("a disk-full promise broke: {broken}"));
    eprintln!("disk full: {figures:?}");
    figures
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_sessions_disk_stops_the_arm_and_refuses_motion_but_not_stop() {
    // 4 MiB: room for the recordings, and little to fill.
    run(SmallDisk::new(4 << 20)).await;
}

/// Also the case of a log on the full disk: the server's log file is over the limit too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_file_size_limit_fails_the_recording_the_same_way() {
    let figures = run(SmallDisk::file_size_limit()).await;
    assert_eq!(figures.mode, DiskMode::FileSizeLimit);
}
