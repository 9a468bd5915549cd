//! The robot link breaking under the server (issue 16, points 5 and 10): the in-process
//! server drives the project's Kortex simulator over TCP, as `holoplan serve --robot
//! kortex://` does, through a proxy that can stall or cut the link. What must hold is in
//! [`support::faults::robot_link`]: the Execute ends UNAVAILABLE soon after the silence, and
//! the robot, still moving, is told to stop when the link returns.

mod support;

use std::time::Duration;

use support::faults::{LinkFault, robot_link};

/// One generous bound per test, so a hang fails instead of blocking CI.
const BOUND: Duration = Duration::from_secs(120);

async fn run(fault: LinkFault) {
    let figures = tokio::time::timeout(BOUND, robot_link(fault))
        .await
        .expect("the link scenario finished within its bound")
        .unwrap_or_else(|broken| panic!("{fault:?}: a promise broke: {broken}"));
    eprintln!("{fault:?}: {figures:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_half_open_robot_link_ends_execute_unavailable_and_the_arm_is_stopped_on_return() {
    run(LinkFault::HalfOpen).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_robot_link_ends_execute_unavailable_and_the_arm_is_stopped_on_return() {
    run(LinkFault::Stall).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_robot_link_ends_execute_unavailable_and_the_arm_is_stopped_on_return() {
    run(LinkFault::Drop).await;
}
