//! SolveIK: the selected candidate (or explicit timed poses) into a joint trajectory.
//!
//! IK runs along the path warm-started from the start configuration (the robot's measured
//! joints unless the request gives them; the recorded request holds the values used), in the
//! session's scene (near an obstacle the elbow moves along the arm's self-motion, as in the
//! planner's assessment of its candidates), under
//! the cosine law of the path's own times or retimed time-optimally. The result is validated
//! (reachability, joint velocity and acceleration limits at the speed fraction, whole-arm
//! collision along the joint path, then Execute's own limit check, so that a valid trajectory
//! is one Execute takes) and stored under a trajectory id that Preview and Execute take. An
//! unreachable or over-limit path is an OK answer that says so.

use std::sync::Arc;

use holoplan_planner::{
    collision::{ArmChecker, ContactWith},
    ik::IkOptions,
    model::RobotModel,
    path_ik::{self, LimitKind, PathIkOptions, PathIkResult, TimedPose},
    timing::{self, RetimeOptions, TimeLaw},
};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

use crate::{
    call::Call,
    error::ServiceError,
    limits::MAX_MOTION_DURATION_S,
    robot_rpc::checks,
    session::{FlowState, Session, StoredTrajectory},
    state::ServerState,
};

/// Largest IK iteration budget a request may ask for.
const MAX_IK_ITERATIONS: u32 = 10_000;
/// Largest IK restart budget a request may ask for.
const MAX_IK_RESTARTS: u32 = 1_000;

/// The validated inputs of a solve, ready to run off the async threads.
struct Solve {
    model: Arc<RobotModel>,
    poses: Vec<TimedPose>,
    start_rad: Vec<f64>,
    options: PathIkOptions,
    law: TimeLaw,
    seed: u64,
    source: Option<(String, String)>,
}

fn ik_options(
    model: &RobotModel,
    wire: Option<&pb::IkOptions>,
    speed_fraction: f64,
) -> Result<PathIkOptions, ServiceError> {
    let root = FieldPath::root().field("options");
    let mut options = PathIkOptions {
        velocity_scale: speed_fraction,
        acceleration_scale: speed_fraction,
        ..PathIkOptions::default()
    };
    let Some(w) = wire else {
        return Ok(options);
    };
    let ik: &mut IkOptions = &mut options.ik;
    if w.position_tolerance_m != 0.0 {
        ik.position_tolerance_m = convert::in_range(
            &root.field("position_tolerance_m"),
            w.position_tolerance_m,
            1e-9,
            0.1,
        )?;
    }
    if w.orientation_tolerance_rad != 0.0 {
        ik.orientation_tolerance_rad = convert::in_range(
            &root.field("orientation_tolerance_rad"),
            w.orientation_tolerance_rad,
            1e-9,
            1.0,
        )?;
    }
    if w.max_iterations != 0 {
        convert::at_most(
            &root.field("max_iterations"),
            w.max_iterations as usize,
            MAX_IK_ITERATIONS as usize,
        )?;
        ik.max_iterations = w.max_iterations;
    }
    if w.max_restarts != 0 {
        convert::at_most(
            &root.field("max_restarts"),
            w.max_restarts as usize,
            MAX_IK_RESTARTS as usize,
        )?;
        ik.max_restarts = w.max_restarts;
    }
    if !w.joint_weights.is_empty() {
        let p = root.field("joint_weights");
        if w.joint_weights.len() != model.dof() {
            return Err(p
                .error(format!(
                    "must have one weight per joint ({}), got {}",
                    model.dof(),
                    w.joint_weights.len()
                ))
                .into());
        }
        for (i, weight) in w.joint_weights.iter().enumerate() {
            convert::positive(&p.index(i), *weight)?;
        }
        ik.joint_weights = Some(w.joint_weights.clone());
    }
    Ok(options)
}

/// Validates a SolveIK request against the session (reading the robot's joints if needed),
/// filling in the effective values.
async fn prepare(
    state: &ServerState,
    session: &Session,
    sequence: u64,
    request: &mut pb::SolveIkRequest,
) -> Result<Solve, ServiceError> {
    let root = FieldPath::root();
    let model = session.spec.model.clone();
    let limits = &state.config.limits;
    convert::at_most(
        &root.field("poses"),
        request.poses.len(),
        limits.max_samples,
    )?;
    let (poses, source) = if request.poses.is_empty() {
        session.require_state(
            "SolveIK",
            &[
                FlowState::Selected,
                FlowState::Solved,
                FlowState::Done,
                FlowState::Aborted,
            ],
            "select a candidate first (SelectPath or ReportHologramMotion), or give poses",
        )?;
        let selection = session.selection.as_ref().ok_or_else(|| {
            ServiceError::precondition(
                "SolveIK",
                session.state.wire_name(),
                "select a candidate first (SelectPath or ReportHologramMotion)",
            )
        })?;
        let plan = session.current_plan("SolveIK")?;
        let candidate = plan.candidate(&selection.candidate_id)?;
        (
            candidate.path.clone(),
            Some((plan.id.clone(), candidate.id.clone())),
        )
    } else {
        let frames = session.frames();
        let mut poses = Vec::with_capacity(request.poses.len());
        let mut previous = f64::NEG_INFINITY;
        for (i, p) in request.poses.iter().enumerate() {
            let path = root.field("poses").index(i);
            let time_s = convert::non_negative(&path.field("time_s"), p.time_s)?;
            if time_s <= previous {
                return Err(path
                    .field("time_s")
                    .error(format!("must be > the previous pose's time ({previous} s)"))
                    .into());
            }
            if let Some(first) = poses.first().map(|p: &TimedPose| p.time_s)
                && time_s - first > MAX_MOTION_DURATION_S
            {
                return Err(path
                    .field("time_s")
                    .error(format!(
                        "the pose times must span at most {MAX_MOTION_DURATION_S} s, got {} s",
                        time_s - first
                    ))
                    .into());
            }
            previous = time_s;
            let pose_path = path.field("pose");
            let framed = convert::required_pose(&pose_path, p.pose.as_ref())?;
            poses.push(TimedPose {
                time_s,
                base_from_tool: frames.pose_in_base(&pose_path, &framed)?,
            });
        }
        (poses, None)
    };
    if poses.is_empty() {
        return Err(ServiceError::precondition(
            "SolveIK",
            session.state.wire_name(),
            "the selected candidate has no path (status is not OK); select another",
        ));
    }
    let start_path = root.field("start_joints_rad");
    let start_rad = if request.start_joints_rad.is_empty() {
        // The recorded request holds the configuration used, so a replay needs no robot (and
        // the read is not on the robot tape).
        let joints = crate::robot_tape::unobserved(state.robot_joints()).await?;
        request.start_joints_rad = joints.clone();
        joints
    } else {
        request.start_joints_rad.clone()
    };
    if start_rad.len() != model.dof() {
        return Err(start_path
            .error(format!(
                "must have one value per joint ({}), got {}",
                model.dof(),
                start_rad.len()
            ))
            .into());
    }
    for (i, q) in start_rad.iter().enumerate() {
        convert::finite(&start_path.index(i), *q)?;
    }
    model
        .check_joints("start_joints_rad", &start_rad)
        .map_err(|e| start_path.error(e.to_string()))?;
    let speed_fraction = match request.speed_fraction {
        0.0 => state.config.speed_fraction,
        f => {
            let p = root.field("speed_fraction");
            let f = convert::positive(&p, f)?;
            if f > 1.0 {
                return Err(p.error("must be in (0, 1]").into());
            }
            f
        }
    };
    request.speed_fraction = speed_fraction;
    let options = ik_options(&model, request.options.as_ref(), speed_fraction)?;
    let law = match pb::TimeLaw::try_from(request.time_law) {
        Ok(pb::TimeLaw::Cosine) => TimeLaw::Cosine,
        Ok(pb::TimeLaw::TimeOptimal) => TimeLaw::TimeOptimal,
        Err(_) => {
            return Err(root
                .field("time_law")
                .error(format!("unknown time law {}", request.time_law))
                .into());
        }
    };
    let seed = session.request_seed(request.seed, sequence);
    request.seed = Some(seed);
    Ok(Solve {
        model,
        poses,
        start_rad,
        options,
        law,
        seed,
        source,
    })
}

/// What a solve produced, before it is stored.
struct Solved {
    result: PathIkResult,
    times_s: Vec<f64>,
    positions: Vec<Vec<f64>>,
    velocities: Vec<Vec<f64>>,
    accelerations: Vec<Vec<f64>>,
    collision: Option<String>,
    retime_error: Option<String>,
}

fn run(
    solve: &Solve,
    scene: &holoplan_planner::scene::Scene,
    max_objects: usize,
) -> Result<Solved, ServiceError> {
    let root = FieldPath::root();
    let prepared = scene
        .prepare(max_objects)
        .map_err(|e| ServiceError::Internal(format!("session scene invalid: {e}")))?;
    // In the session's scene, as the planner assessed its candidates: near an obstacle the
    // elbow moves along the arm's self-motion.
    let result = path_ik::solve_path_in(
        &solve.model,
        Some(&prepared),
        &solve.poses,
        &solve.start_rad,
        &solve.options,
        solve.seed,
    )
    .map_err(|e| match e {
        path_ik::PathIkError::InvalidOption { .. } => {
            root.field("options").error(e.to_string()).into()
        }
        other => ServiceError::from(root.field("poses").error(other.to_string())),
    })?;
    let mut times_s: Vec<f64> = solve
        .poses
        .iter()
        .map(|p| p.time_s - solve.poses[0].time_s)
        .collect();
    let mut positions = result.joints_rad.clone();
    let mut velocities = result.velocities_rad_s.clone();
    let mut accelerations = result.accelerations_rad_s2.clone();
    let mut retime_error = None;
    if solve.law == TimeLaw::TimeOptimal && result.unreachable.is_empty() {
        let (v, a) = timing::model_limits(
            &solve.model,
            solve.options.velocity_scale,
            solve.options.acceleration_scale,
        );
        match timing::retime(
            &result.joints_rad,
            &v,
            &a,
            &RetimeOptions {
                law: TimeLaw::TimeOptimal,
                ..RetimeOptions::default()
            },
        ) {
            Ok(timed) => {
                times_s = timed.times_s;
                positions = timed.positions_rad;
                velocities = timed.velocities_rad_s;
                accelerations = timed.accelerations_rad_s2;
            }
            Err(e) => retime_error = Some(format!("time-optimal retiming failed: {e}")),
        }
    }
    let collision = if result.unreachable.is_empty() {
        let mut checker = ArmChecker::new(&solve.model);
        let check = checker.check_path(&prepared, &positions);
        check.first_contact.map(|c| {
            let body = solve
                .model
                .collision_bodies()
                .get(c.contact.body)
                .map_or("?", |b| b.name.as_str());
            let with = match c.contact.with {
                ContactWith::Object(k) => prepared.object_id(k).unwrap_or("?").to_owned(),
                ContactWith::Body(b) => solve
                    .model
                    .collision_bodies()
                    .get(b)
                    .map_or("?".to_owned(), |b| b.name.clone()),
            };
            format!(
                "the arm collides between samples {} and {}: {body} touches {with}",
                c.sample,
                c.sample + 1
            )
        })
    } else {
        None
    };
    Ok(Solved {
        result,
        times_s,
        positions,
        velocities,
        accelerations,
        collision,
        retime_error,
    })
}

fn u32_of(i: usize) -> u32 {
    u32::try_from(i).unwrap_or(u32::MAX)
}

/// SolveIK on the call's session.
pub(crate) async fn solve_ik(
    call: &mut Call,
    request: &mut pb::SolveIkRequest,
) -> Result<pb::SolveIkResponse, ServiceError> {
    let (state, sequence, session) = (&*call.state, call.sequence, &mut *call.session);
    let solve = prepare(state, session, sequence, request).await?;
    let scene = session.scene.clone();
    let max_objects = state.config.limits.max_scene_objects;
    let (solve, solved) = crate::blocking::cpu("IK", move || {
        let solved = run(&solve, &scene, max_objects);
        (solve, solved)
    })
    .await?;
    let solved = solved?;
    let duration_s = solved.times_s.last().copied().unwrap_or(0.0);
    if duration_s > MAX_MOTION_DURATION_S {
        // Nothing stored: a motion that long is refused before it could be executed. Name
        // what sets the time: the speed fraction (time-optimal), else the poses' times (given,
        // or the selected candidate's when `poses` is empty).
        let field = if solve.law == TimeLaw::TimeOptimal {
            "speed_fraction"
        } else {
            "poses"
        };
        return Err(FieldPath::root()
            .field(field)
            .error(format!(
                "the trajectory would last {duration_s:.1} s, over the {MAX_MOTION_DURATION_S} s \
                 limit; plan with a shorter duration_s or a higher max_tool_speed_m_s, or move less"
            ))
            .into());
    }
    let r = &solved.result;
    let model = &solve.model;
    let joint_names: Vec<String> = model.joints().iter().map(|j| j.name.clone()).collect();
    let points = solved
        .times_s
        .iter()
        .enumerate()
        .map(|(i, t)| pb::JointTrajectoryPoint {
            time_from_start_s: *t,
            positions_rad: solved.positions.get(i).cloned().unwrap_or_default(),
            velocities_rad_s: solved.velocities.get(i).cloned().unwrap_or_default(),
            accelerations_rad_s2: solved.accelerations.get(i).cloned().unwrap_or_default(),
        })
        .collect();
    let trajectory = pb::JointTrajectory {
        joint_names,
        points,
    };
    // Per-sample errors belong to the IK samples (the poses), whatever the time law.
    let errors = r
        .position_error_m
        .iter()
        .zip(&r.orientation_error_rad)
        .enumerate()
        .map(|(i, (p, o))| pb::SampleError {
            position_error_m: *p,
            orientation_error_rad: *o,
            reachable: !r.unreachable.contains(&i),
        })
        .collect();
    let violations: Vec<pb::LimitViolation> =
        if solve.law == TimeLaw::TimeOptimal && solved.retime_error.is_none() {
            // Retimed within the limits by construction.
            Vec::new()
        } else {
            r.limit_violations
                .iter()
                .map(|v| pb::LimitViolation {
                    sample: u32_of(v.sample),
                    joint: u32_of(v.joint),
                    kind: match v.kind {
                        LimitKind::Velocity => pb::LimitKind::Velocity,
                        LimitKind::Acceleration => pb::LimitKind::Acceleration,
                    } as i32,
                    value: v.value,
                    limit: v.limit,
                })
                .collect()
        };
    let mut validation_errors = Vec::new();
    if !r.unreachable.is_empty() {
        validation_errors.push(format!(
            "{} samples are unreachable (first: {})",
            r.unreachable.len(),
            r.unreachable[0]
        ));
    }
    if let Some(v) = violations.first() {
        validation_errors.push(format!(
            "{} joint limit violations (first: sample {} joint {} {} {:.4} > {:.4}); slow down by {:.3}x or use TIME_OPTIMAL",
            violations.len(),
            v.sample,
            v.joint,
            if v.kind == pb::LimitKind::Velocity as i32 { "velocity" } else { "acceleration" },
            v.value,
            v.limit,
            r.time_scale_factor
        ));
    }
    validation_errors.extend(solved.collision.clone());
    validation_errors.extend(solved.retime_error.clone());
    let mut violations = violations;
    if validation_errors.is_empty()
        && let Err(problem) = checks::check_limits(model, &trajectory)
    {
        // Execute's own limit check, so that `valid` promises Execute will take it (for
        // example a time-optimal spline that swings past a position bound between IK samples).
        if let checks::Problem::Limits(found) = &problem {
            violations.extend(found.iter().map(|v| v.to_wire()));
        }
        validation_errors.push(format!(
            "Execute would refuse it: {}",
            problem.describe(model)
        ));
    }
    let valid = validation_errors.is_empty();
    let trajectory_id = if r.unreachable.is_empty() {
        let id = session.next_trajectory_id();
        session.trajectories.insert(
            id.clone(),
            StoredTrajectory {
                id: id.clone(),
                source: solve.source.clone(),
                calibration_version: session.calibration_version,
                scene_version: session.scene_version,
                wire: trajectory.clone(),
                valid,
                validation_errors: validation_errors.clone(),
            },
        );
        id
    } else {
        String::new()
    };
    if solve.source.is_some() && !trajectory_id.is_empty() {
        session.state = FlowState::Solved;
    }
    Ok(pb::SolveIkResponse {
        trajectory_id,
        seed: solve.seed,
        trajectory: Some(trajectory),
        errors,
        unreachable_samples: r.unreachable.iter().map(|i| u32_of(*i)).collect(),
        violations,
        suggested_time_scale: r.time_scale_factor.max(1.0),
        worst_position_error_m: r.worst_position_error_m,
        worst_orientation_error_rad: r.worst_orientation_error_rad,
        duration_s,
        time_law: request.time_law,
        valid,
        validation_errors,
        candidate_id: solve.source.map(|(_, c)| c).unwrap_or_default(),
        restarted_samples: r.restarted.iter().map(|i| u32_of(*i)).collect(),
    })
}
