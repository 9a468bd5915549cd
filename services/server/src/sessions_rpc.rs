//! CreateSession, GetSession, CloseSession.

use std::sync::Arc;

use holoplan_planner::model::{JointKind, RobotModel};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

use crate::{
    call::Call,
    error::ServiceError,
    recording::SessionRecording,
    session::{self, ClientHandedness, FlowState, Session, SessionHandle, SessionSpec},
    state::{self, ServerState},
};

/// Default hologram-motion selection threshold, metres (5 mm: a drag the headset tells from jitter).
pub(crate) const DEFAULT_MOTION_THRESHOLD_M: f64 = 0.005;

/// Validates a CreateSession request into a session spec (the seed drawn if absent).
pub(crate) fn session_spec(
    state: &ServerState,
    request: &pb::CreateSessionRequest,
) -> Result<SessionSpec, ServiceError> {
    let root = FieldPath::root();
    let limits = &state.config.limits;
    convert::short_string(&root.field("label"), &request.label, limits.max_label_bytes)?;
    let handedness = match pb::Handedness::try_from(request.handedness) {
        Ok(pb::Handedness::RightHanded) => ClientHandedness::RightHanded,
        Ok(pb::Handedness::UnityLeftHanded) => ClientHandedness::UnityLeftHanded,
        Err(_) => {
            return Err(root
                .field("handedness")
                .error(format!(
                    "unknown handedness {} (RIGHT_HANDED or UNITY_LEFT_HANDED)",
                    request.handedness
                ))
                .into());
        }
    };
    let motion_threshold_m = match request.motion_threshold_m {
        None => DEFAULT_MOTION_THRESHOLD_M,
        Some(t) => {
            let path = root.field("motion_threshold_m");
            let t = convert::positive(&path, t)?;
            if t > 1.0 {
                return Err(path.error("must be in (0, 1] metres").into());
            }
            t
        }
    };
    let model = robot_model(state, request.robot_model.as_ref())?;
    let seed = match request.seed {
        Some(seed) => seed,
        None => session::random_seed()?,
    };
    Ok(SessionSpec {
        label: request.label.clone(),
        seed,
        handedness,
        model,
        motion_threshold_m,
    })
}

fn robot_model(
    state: &ServerState,
    spec: Option<&pb::RobotModelSpec>,
) -> Result<Arc<RobotModel>, ServiceError> {
    let path = FieldPath::root().field("robot_model");
    let Some(spec) = spec else {
        return Ok(state::gen3_robotiq_2f85());
    };
    match &spec.model {
        None => Ok(state::gen3_robotiq_2f85()),
        Some(pb::robot_model_spec::Model::Builtin(b)) => match pb::BuiltinModel::try_from(*b) {
            Ok(pb::BuiltinModel::Gen3Robotiq2f85) => Ok(state::gen3_robotiq_2f85()),
            Ok(pb::BuiltinModel::Gen3NoGripper) => Ok(state::gen3_no_gripper()),
            Err(_) => Err(path
                .field("builtin")
                .error(format!("unknown built-in model {b}"))
                .into()),
        },
        Some(pb::robot_model_spec::Model::Urdf(urdf)) => {
            let limit = state.config.limits.max_urdf_bytes;
            convert::short_string(&path.field("urdf"), urdf, limit)?;
            for (name, value) in [("base_link", &spec.base_link), ("tip_link", &spec.tip_link)] {
                if value.is_empty() {
                    return Err(path.field(name).error("is required with urdf").into());
                }
            }
            let model = RobotModel::from_urdf(urdf, &spec.base_link, &spec.tip_link)
                .map_err(|e| ServiceError::from(path.field("urdf").error(e.to_string())))?;
            let limit = crate::limits::MAX_URDF_JOINTS;
            if model.dof() > limit {
                return Err(path
                    .field("urdf")
                    .error(format!(
                        "at most {limit} movable joints allowed, got {}",
                        model.dof()
                    ))
                    .into());
            }
            Ok(Arc::new(model))
        }
    }
}

/// The wire description of a session.
pub(crate) fn session_info(session: &Session) -> pb::SessionInfo {
    let model = &session.spec.model;
    pb::SessionInfo {
        session_id: session.id.clone(),
        label: session.spec.label.clone(),
        seed: session.spec.seed,
        handedness: match session.spec.handedness {
            ClientHandedness::RightHanded => pb::Handedness::RightHanded,
            ClientHandedness::UnityLeftHanded => pb::Handedness::UnityLeftHanded,
        } as i32,
        robot_model_name: model.name().to_owned(),
        robot_model_digest: model.digest_hex().to_owned(),
        joints: model
            .joints()
            .iter()
            .map(|j| {
                let (lower_rad, upper_rad) = match j.kind {
                    JointKind::Revolute {
                        lower_rad,
                        upper_rad,
                    } => (Some(lower_rad), Some(upper_rad)),
                    JointKind::Continuous => (None, None),
                };
                pb::JointInfo {
                    name: j.name.clone(),
                    lower_rad,
                    upper_rad,
                    velocity_limit_rad_s: j.velocity_limit_rad_s,
                    acceleration_limit_rad_s2: j.acceleration_limit_rad_s2,
                }
            })
            .collect(),
        state: wire_state(session.state) as i32,
        calibration_version: session.calibration_version,
        scene_version: session.scene_version,
        request_count: session.request_count(),
        motion_threshold_m: session.spec.motion_threshold_m,
        recording: Some(recording_info(session)),
    }
}

/// The session's recording state: failed with its fault, otherwise OK (also for a server
/// that does not record, a replay: it answers as the recorded session did).
fn recording_info(session: &Session) -> pb::RecordingInfo {
    match session.recording.as_ref().and_then(|r| r.fault()) {
        Some(failure) => pb::RecordingInfo {
            state: pb::RecordingState::RecordingFailed as i32,
            failure,
        },
        None => pb::RecordingInfo {
            state: pb::RecordingState::RecordingOk as i32,
            failure: String::new(),
        },
    }
}

/// The wire value of a flow state.
pub(crate) fn wire_state(state: FlowState) -> pb::SessionState {
    match state {
        FlowState::Created => pb::SessionState::SessionCreated,
        FlowState::Planned => pb::SessionState::SessionPlanned,
        FlowState::Selected => pb::SessionState::SessionSelected,
        FlowState::Solved => pb::SessionState::SessionSolved,
        FlowState::Executing => pb::SessionState::SessionExecuting,
        FlowState::Done => pb::SessionState::SessionDone,
        FlowState::Aborted => pb::SessionState::SessionAborted,
    }
}

/// CreateSession, once its session is open: the new session.
pub(crate) fn created(
    call: &mut Call,
    _request: &mut pb::CreateSessionRequest,
) -> Result<pb::CreateSessionResponse, ServiceError> {
    Ok(pb::CreateSessionResponse {
        session: Some(session_info(&call.session)),
    })
}

/// GetSession.
pub(crate) fn get_session(
    call: &mut Call,
    _request: &mut pb::GetSessionRequest,
) -> Result<pb::GetSessionResponse, ServiceError> {
    Ok(pb::GetSessionResponse {
        session: Some(session_info(&call.session)),
    })
}

/// CloseSession: the session leaves the table (its recording is finished once the call is
/// recorded).
pub(crate) fn close_session(
    call: &mut Call,
    request: &mut pb::CloseSessionRequest,
) -> Result<pb::CloseSessionResponse, ServiceError> {
    call.state.sessions.remove(&request.session_id)?;
    Ok(pb::CloseSessionResponse {
        session: Some(session_info(&call.session)),
    })
}

/// CreateSession: validates, opens the session and starts its recording. The request becomes
/// the effective one (the drawn seed filled in). Refusals here have no session to be recorded
/// in.
pub(crate) fn create_session(
    state: &ServerState,
    request: &mut pb::CreateSessionRequest,
) -> Result<SessionHandle, ServiceError> {
    let spec = session_spec(state, request)?;
    request.seed = Some(spec.seed);
    let id = match &state.config.forced_session_id {
        Some(id) => id.clone(),
        None => session::random_session_id()?,
    };
    if state.config.record_sessions {
        if state.config.sessions_rotate {
            rotate_recordings(&state.config, &state.sessions.ids());
        }
        check_sessions_quota(&state.config)?;
    }
    let seed = spec.seed;
    let model = spec.model.clone();
    // The session limit first: a refused CreateSession leaves no file behind.
    let handle = state.sessions.open(id.clone(), spec)?;
    if state.config.record_sessions {
        match SessionRecording::start(&state.config, &id, seed, model.digest_hex()) {
            Ok(recording) => {
                if let Ok(mut session) = handle.try_lock() {
                    session.recording = Some(recording);
                }
            }
            Err(e) => {
                let _ = state.sessions.remove(&id);
                return Err(e);
            }
        }
    }
    Ok(handle)
}

/// With `--sessions-rotate` only: deletes the oldest closed recordings (by modification time,
/// then name; never one of an open session, never a file that is not a `session_*.mcap`) until
/// the sessions directory is under its quota. Each deletion goes to the operator log.
// Files' modification times order the recordings (oldest first); no clock is read.
#[allow(clippy::disallowed_types)]
fn rotate_recordings(config: &crate::Config, open_ids: &[String]) {
    let dir = &config.sessions_dir;
    let mut used = directory_bytes(dir);
    if used < config.sessions_max_bytes {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let open: Vec<String> = open_ids
        .iter()
        .map(|id| format!("session_{id}.mcap"))
        .collect();
    let mut closed: Vec<(std::time::SystemTime, String, u64)> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let meta = e.metadata().ok()?;
            let ours = name.starts_with("session_") && name.ends_with(".mcap");
            if !ours || !meta.is_file() || open.contains(&name) {
                return None;
            }
            Some((meta.modified().ok()?, name, meta.len()))
        })
        .collect();
    closed.sort();
    for (_, name, bytes) in closed {
        if used < config.sessions_max_bytes {
            break;
        }
        match std::fs::remove_file(dir.join(&name)) {
            Ok(()) => {
                used = used.saturating_sub(bytes);
                tracing::warn!(file = %name, bytes, "--sessions-rotate: deleted an old recording");
            }
            Err(e) => tracing::error!(file = %name, "--sessions-rotate could not delete: {e}"),
        }
    }
}

/// Refuses a new recording while the sessions directory holds `sessions_max_bytes` or more
/// (recordings are data: nothing is deleted to make room unless `--sessions-rotate`). The
/// directory is named by its last component only: no full path reaches a client.
fn check_sessions_quota(config: &crate::Config) -> Result<(), ServiceError> {
    let used_bytes = directory_bytes(&config.sessions_dir);
    if used_bytes < config.sessions_max_bytes {
        return Ok(());
    }
    let dir = config
        .sessions_dir
        .file_name()
        .map_or_else(|| ".".to_owned(), |n| n.to_string_lossy().into_owned());
    tracing::warn!(
        dir = %config.sessions_dir.display(),
        used_bytes,
        quota_bytes = config.sessions_max_bytes,
        "sessions directory over its quota"
    );
    Err(ServiceError::SessionsQuota {
        dir,
        used_bytes,
        quota_bytes: config.sessions_max_bytes,
    })
}

/// The bytes of the regular files directly in `dir` (recordings are not nested); 0 when it
/// does not exist yet.
fn directory_bytes(dir: &std::path::Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .filter_map(|e| e.metadata().ok())
        .filter(std::fs::Metadata::is_file)
        .map(|m| m.len())
        .fold(0u64, u64::saturating_add)
}
