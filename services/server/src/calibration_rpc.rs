//! Calibrate and ReportAccuracy.
//!
//! Calibrate fits `base_from_world` (planner::calibration) from the request's pairs, refuses a
//! fit whose RMS exceeds the limit with FAILED_PRECONDITION carrying the report in the Status
//! details, and otherwise makes it the session's new calibration version. A new calibration
//! invalidates the plan and everything after it.

use holoplan_planner::{
    accuracy::{self, AccuracyError, AccuracyPair},
    calibration::{self, CalibrationError, CalibrationOptions, PointPair, PosePair},
    math::{Point, Pose},
};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};
use prost::Message;

use crate::{
    call::Call,
    error::ServiceError,
    session::{FlowState, Session, SessionCalibration},
    wire,
};

/// Default outlier threshold of a Calibrate request, metres.
pub(crate) const DEFAULT_OUTLIER_THRESHOLD_M: f64 = 0.02;
/// Default RMS limit of a fit, metres.
pub(crate) const DEFAULT_MAX_RMS_M: f64 = calibration::DEFAULT_MAX_RMS_M;

/// Calibrate on the call's session. Pairs that ask for it get the tool position of the robot's
/// measured joints.
pub(crate) async fn calibrate(
    call: &mut Call,
    request: &mut pb::CalibrateRequest,
) -> Result<pb::CalibrateResponse, ServiceError> {
    // The robot is read once, before anything else, if any pair asks for its tool position.
    let measured = if request
        .point_pairs
        .iter()
        .any(|p| p.use_measured_tool_position)
    {
        let joints = call.measured_joints().await?;
        let session = &call.session;
        session
            .spec
            .model
            .check_joints("robot joints", &joints)
            .map_err(|e| {
                ServiceError::Internal(format!("the robot reported unusable joints: {e}"))
            })?;
        Some(Point::from(
            session.spec.model.tool_pose(&joints).translation.vector,
        ))
    } else {
        None
    };
    let (state, sequence, session) = (&*call.state, call.sequence, &mut *call.session);
    let root = FieldPath::root();
    let total = request.point_pairs.len() + request.pose_pairs.len();
    let limit = state.config.limits.max_calibration_pairs;
    if total > limit {
        return Err(root
            .field("point_pairs")
            .error(format!(
                "at most {limit} pairs (point_pairs + pose_pairs) allowed, got {total}"
            ))
            .into());
    }
    let frames = session.frames();
    let mut points = Vec::with_capacity(request.point_pairs.len());
    for (i, pair) in request.point_pairs.iter_mut().enumerate() {
        let path = root.field("point_pairs").index(i);
        let world = convert::required_vector3(&path.field("world_m"), pair.world_m.as_ref())?;
        if let (true, Some(p)) = (pair.use_measured_tool_position, measured) {
            // The recorded (effective) request holds the position that was used, and keeps the
            // flag: a replay then reads the robot again (served from the recorded feedback), so
            // the re-recording has the same feedback record and the same request bytes.
            pair.base_m = Some(convert::vector3_to_wire(&p.coords));
        }
        let base = convert::required_vector3(&path.field("base_m"), pair.base_m.as_ref())?;
        let weight = match pair.weight {
            None => 1.0,
            Some(w) => convert::positive(&path.field("weight"), w)?,
        };
        points.push(PointPair {
            world_m: frames.world_point_right_handed(Point::from(world)),
            base_m: Point::from(base),
            weight,
        });
    }
    let mut poses = Vec::with_capacity(request.pose_pairs.len());
    for (i, pair) in request.pose_pairs.iter().enumerate() {
        let path = root.field("pose_pairs").index(i);
        let world = convert::required_pose(&path.field("world_pose"), pair.world_pose.as_ref())?;
        let base = convert::required_pose(&path.field("base_pose"), pair.base_pose.as_ref())?;
        let weight = match pair.weight {
            None => 1.0,
            Some(w) => convert::positive(&path.field("weight"), w)?,
        };
        poses.push(PosePair {
            world_from_x: frames.world_pose_right_handed(&world.pose),
            base_from_x: base.pose,
            weight,
        });
    }
    let mut options = CalibrationOptions::default();
    if let Some(t) = request.outlier_threshold_m {
        options.outlier_threshold_m = convert::positive(&root.field("outlier_threshold_m"), t)?;
    } else {
        options.outlier_threshold_m = DEFAULT_OUTLIER_THRESHOLD_M;
    }
    let max_rms_m = match request.max_rms_m {
        Some(m) => convert::positive(&root.field("max_rms_m"), m)?,
        None => DEFAULT_MAX_RMS_M,
    };
    let seed = session.request_seed(request.seed, sequence);
    request.seed = Some(seed);
    if request.outlier_threshold_m.is_none() {
        request.outlier_threshold_m = Some(options.outlier_threshold_m);
    }
    request.max_rms_m = Some(max_rms_m);

    // A robust fit over up to the pair limit: off the runtime threads.
    let fitted = crate::blocking::cpu("calibration", move || {
        calibration::fit(&points, &poses, &options, seed)
            .and_then(|r| calibration::check_rms(r, max_rms_m))
    })
    .await?;
    let report = fitted.map_err(|e| calibration_error(session, e))?;

    session.calibration_version += 1;
    session.calibration = Some(SessionCalibration {
        base_from_world: report.base_from_world,
    });
    // Poses already mapped through the old calibration are stale: back to the start of the flow.
    session.invalidate_and_notify(FlowState::Created, "a new calibration");
    Ok(pb::CalibrateResponse {
        calibration_version: session.calibration_version,
        report: Some(wire::calibration::report_to_wire(&report)),
        seed,
    })
}

fn calibration_error(session: &Session, error: CalibrationError) -> ServiceError {
    let root = FieldPath::root();
    match &error {
        CalibrationError::NotEnoughPairs { points, poses } => root
            .field("point_pairs")
            .error(format!(
                "need at least 3 point pairs or 1 pose pair, got {points} point pairs and {poses} pose pairs"
            ))
            .into(),
        CalibrationError::InvalidPair {
            list,
            index,
            field,
            problem,
        } => wire::calibration::pair_path(*list, *index, *field)
            .error(problem.to_string())
            .into(),
        CalibrationError::InvalidOption { field, problem } => {
            root.field(field).error(problem.to_string()).into()
        }
        CalibrationError::Degenerate { .. } => root
            .field("point_pairs")
            .error(format!(
                "{error}; spread the points out (not all at one place or on one line)"
            ))
            .into(),
        CalibrationError::NoConsensus { .. } | CalibrationError::RmsTooHigh { .. } => {
            let report = error.report().map(wire::calibration::report_to_wire).unwrap_or_default();
            ServiceError::precondition_with_details(
                "Calibrate refused the fit",
                session.state.wire_name(),
                format!(
                    "{error}; check the pairs (units, handedness, outliers: see the report in the details)"
                ),
                vec![prost_types::Any {
                    type_url: "type.googleapis.com/holoplan.v1.CalibrationReport".into(),
                    value: report.encode_to_vec(),
                }],
            )
        }
        CalibrationError::SvdFailed => ServiceError::Internal(error.to_string()),
    }
}

/// ReportAccuracy on the call's session.
pub(crate) fn report_accuracy(
    call: &mut Call,
    request: &mut pb::ReportAccuracyRequest,
) -> Result<pb::ReportAccuracyResponse, ServiceError> {
    let (state, session) = (&*call.state, &*call.session);
    let root = FieldPath::root();
    convert::at_most(
        &root.field("samples"),
        request.samples.len(),
        state.config.limits.max_calibration_pairs,
    )?;
    let frames = session.frames();
    let mut pairs = Vec::with_capacity(request.samples.len());
    for (i, sample) in request.samples.iter().enumerate() {
        let path = root.field("samples").index(i);
        let pose_at = |name: &str, p: Option<&pb::Pose>| -> Result<Pose, ServiceError> {
            let path = path.field(name);
            let framed = convert::required_pose(&path, p)?;
            frames.pose_in_base(&path, &framed)
        };
        pairs.push(AccuracyPair {
            base_from_hologram_tool: pose_at("hologram_tool", sample.hologram_tool.as_ref())?,
            base_from_robot_tool: pose_at("robot_tool", sample.robot_tool.as_ref())?,
        });
    }
    let report = accuracy::accuracy(&pairs).map_err(|e| -> ServiceError {
        match e {
            AccuracyError::NotEnoughPairs { got, need } => root
                .field("samples")
                .error(format!("need at least {need} samples, got {got}"))
                .into(),
            AccuracyError::InvalidPair {
                index,
                field,
                problem,
            } => wire::calibration::pair_field_path(root.field("samples").index(index), field)
                .error(problem.to_string())
                .into(),
        }
    })?;
    let stats = |s: &accuracy::Stats| pb::ErrorStatistics {
        mean_m: s.mean,
        variance_m2: s.variance,
        std_dev_m: s.std_dev,
    };
    Ok(pb::ReportAccuracyResponse {
        count: report.n,
        x: Some(stats(&report.x_m)),
        y: Some(stats(&report.y_m)),
        z: Some(stats(&report.z_m)),
        norm: Some(stats(&report.norm_m)),
    })
}
