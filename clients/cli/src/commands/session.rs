//! `session create|get|close`.

use anyhow::Context as _;
use holoplan_proto::pb;

use crate::{
    cli::{CreateArgs, HandednessArg, ModelArg, SessionCommand},
    rpc::{Client, failed},
    view::{SessionView, emit},
};

/// The CreateSession request for `args`.
pub(crate) fn create_request(args: &CreateArgs) -> pb::CreateSessionRequest {
    let handedness = match args.handedness {
        HandednessArg::Right => pb::Handedness::RightHanded,
        HandednessArg::Unity => pb::Handedness::UnityLeftHanded,
    };
    let robot_model = args.model.map(|m| {
        let builtin = match m {
            ModelArg::Gen3Robotiq => pb::BuiltinModel::Gen3Robotiq2f85,
            ModelArg::Gen3NoGripper => pb::BuiltinModel::Gen3NoGripper,
        };
        pb::RobotModelSpec {
            model: Some(pb::robot_model_spec::Model::Builtin(builtin as i32)),
            ..Default::default()
        }
    });
    pb::CreateSessionRequest {
        label: args.label.clone(),
        seed: args.seed,
        handedness: handedness as i32,
        robot_model,
        motion_threshold_m: args.motion_threshold_m,
    }
}

/// Runs a `session` subcommand.
pub(crate) async fn run(
    client: &mut Client,
    cmd: SessionCommand,
    json: bool,
) -> anyhow::Result<()> {
    let info = match cmd {
        SessionCommand::Create(args) => {
            client
                .create_session(create_request(&args))
                .await
                .with_context(failed("CreateSession"))?
                .into_inner()
                .session
        }
        SessionCommand::Get { session } => {
            client
                .get_session(pb::GetSessionRequest {
                    session_id: session,
                })
                .await
                .with_context(failed("GetSession"))?
                .into_inner()
                .session
        }
        SessionCommand::Close { session } => {
            client
                .close_session(pb::CloseSessionRequest {
                    session_id: session,
                })
                .await
                .with_context(failed("CloseSession"))?
                .into_inner()
                .session
        }
    };
    emit(&SessionView::new(info.as_ref()), json);
    Ok(())
}
