//! `execute`, `watch`, `stop`: the robot side. Execution progress is a bar on stderr; the
//! outcome goes to stdout. A stream that ends with an error (ABORTED when stopped mid-way)
//! makes the command fail with that code.

use anyhow::Context as _;
use holoplan_proto::pb;

use crate::{
    cli::{ExecuteArgs, StopArgs, WatchCommand},
    progress::Progress,
    rpc::{Client, failed},
    view::{ExecutionView, RobotStateView, SelectionEventView, StopView, emit},
};

/// Runs Execute for `request`, drawing progress unless `json`; returns the outcome.
pub(crate) async fn run_execution(
    client: &mut Client,
    request: pb::ExecuteRequest,
    json: bool,
) -> anyhow::Result<ExecutionView> {
    let mut outcome = ExecutionView {
        trajectory_id: request.trajectory_id.clone(),
        status: pb::ExecutionStatus::Unspecified.as_str_name().to_owned(),
        fraction: 0.0,
        messages: 0,
        joints_rad: Vec::new(),
        message: String::new(),
    };
    // holoctl asks for the heartbeat watchdog, and beats while it reads: a holoctl frozen
    // (Ctrl-Z, a hung terminal) then stops the arm within the server's heartbeat timeout.
    let request = pb::ExecuteRequest {
        heartbeat: true,
        ..request
    };
    let heartbeat = tokio::spawn(beat(client.clone(), request.session_id.clone()));
    let _stop_beating = AbortOnDrop(heartbeat);
    let mut stream = client
        .execute(request)
        .await
        .with_context(failed("Execute"))?
        .into_inner();
    let mut bar = Progress::new(!json);
    loop {
        let progress = match stream.message().await {
            Ok(Some(p)) => p,
            Ok(None) => break,
            Err(status) => {
                bar.finish();
                return Err(anyhow::Error::new(status).context(format!(
                    "Execute stopped at {:.0}% ({})",
                    outcome.fraction * 100.0,
                    outcome.status
                )));
            }
        };
        outcome.messages += 1;
        outcome.status = pb::ExecutionStatus::try_from(progress.status).map_or_else(
            |_| progress.status.to_string(),
            |s| s.as_str_name().to_owned(),
        );
        outcome.fraction = progress.fraction;
        if let Some(joints) = progress.joint_state {
            outcome.joints_rad = joints.positions_rad;
        }
        if !progress.message.is_empty() {
            outcome.message = progress.message;
        }
        let label = outcome.status.trim_start_matches("EXECUTION_");
        bar.update(outcome.fraction, label);
    }
    bar.finish();
    anyhow::ensure!(
        outcome.status == pb::ExecutionStatus::ExecutionDone.as_str_name(),
        "Execute ended without completing: last status {}",
        outcome.status
    );
    Ok(outcome)
}

/// How often holoctl sends Heartbeat while an execution runs: well inside the server's
/// 1 s contract, so one late beat is no stop.
const HEARTBEAT_PERIOD: std::time::Duration = std::time::Duration::from_millis(400);

/// Sends Heartbeat for `session_id` every [`HEARTBEAT_PERIOD`] until aborted. A failed beat is
/// not fatal (the next one may pass); the server stops the arm if too many fail.
async fn beat(mut client: Client, session_id: String) {
    let mut tick = tokio::time::interval(HEARTBEAT_PERIOD);
    loop {
        tick.tick().await;
        let request = pb::HeartbeatRequest {
            session_id: session_id.clone(),
        };
        // The outcome shows in the Execute stream: a stop for want of beats ends it ABORTED.
        let _ = client.heartbeat(request).await;
    }
}

/// Aborts its task when dropped (the heartbeat ends with the execution, however it ends).
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Runs `execute`.
pub(crate) async fn execute(
    client: &mut Client,
    args: ExecuteArgs,
    json: bool,
) -> anyhow::Result<()> {
    let request = pb::ExecuteRequest {
        session_id: args.session,
        trajectory_id: args.trajectory,
        confirm: args.confirm,
        approach: args.approach,
        program: Vec::new(),
        cycles: 0,
        heartbeat: true,
    };
    let outcome = run_execution(client, request, json).await?;
    emit(&outcome, json);
    Ok(())
}

/// Runs `watch robot|selection`, printing one line (or JSON document) per message.
pub(crate) async fn watch(
    client: &mut Client,
    cmd: WatchCommand,
    json: bool,
) -> anyhow::Result<()> {
    match cmd {
        WatchCommand::Robot {
            session,
            rate_hz,
            count,
        } => {
            let mut stream = client
                .watch_robot(pb::WatchRobotRequest {
                    session_id: session,
                    max_rate_hz: rate_hz,
                    ..Default::default()
                })
                .await
                .with_context(failed("WatchRobot"))?
                .into_inner();
            let mut seen = 0u64;
            while let Some(state) = stream.message().await.with_context(failed("WatchRobot"))? {
                emit(&RobotStateView::new(&state), json);
                seen += 1;
                if count != 0 && seen >= count {
                    break;
                }
            }
        }
        WatchCommand::Selection { session, count } => {
            let mut stream = client
                .watch_selection(pb::WatchSelectionRequest {
                    session_id: session,
                })
                .await
                .with_context(failed("WatchSelection"))?
                .into_inner();
            let mut seen = 0u64;
            while let Some(event) = stream
                .message()
                .await
                .with_context(failed("WatchSelection"))?
            {
                emit(&SelectionEventView::new(&event), json);
                seen += 1;
                if count != 0 && seen >= count {
                    break;
                }
            }
        }
    }
    Ok(())
}

/// Runs `stop`.
pub(crate) async fn stop(client: &mut Client, args: StopArgs, json: bool) -> anyhow::Result<()> {
    let view = if args.emergency {
        client
            .emergency_stop(pb::EmergencyStopRequest {
                session_id: args.session,
            })
            .await
            .with_context(failed("EmergencyStop"))?;
        StopView {
            was_moving: false,
            emergency: true,
        }
    } else {
        let response = client
            .stop(pb::StopRequest {
                session_id: args.session,
            })
            .await
            .with_context(failed("Stop"))?
            .into_inner();
        StopView {
            was_moving: response.was_moving,
            emergency: false,
        }
    };
    emit(&view, json);
    Ok(())
}
