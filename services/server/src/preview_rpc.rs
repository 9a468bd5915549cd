//! Preview: the robot's link poses at K evenly timed samples of a candidate or a solved
//! trajectory, for the headset's ghost robot.
//!
//! Contract:
//! - A candidate (of the current plan, status OK) is solved on the fly along its whole timed path
//!   ([`solve_path_in`], default options, in the session's scene) from the robot's measured
//!   joints (UNAVAILABLE when the robot cannot be read; the joints read are recorded as the
//!   call's robot feedback), with the request seed derived from the session seed and the call's
//!   sequence number. A trajectory is taken as SolveIK stored it.
//! - Sample k of K is at `t0 + (t1 - t0) k / (K - 1)` over the source's time span (K = 1: `t0`);
//!   joint positions are interpolated linearly in time between the bracketing points.
//! - A sample is reachable when IK converged at the path points bracketing it (a stored
//!   trajectory's samples are all reachable: SolveIK stores the solved configurations). A sample
//!   is colliding when [`ArmChecker::check`] finds a contact with the session's scene (obstacles
//!   within their margin, protection zones) or between the arm's own bodies; `collision` names it.
//! - Link poses are in the request's `output_frame` (BASE, or WORLD through the inverse of the
//!   session's calibration: [`OutputFrame`]; FAILED_PRECONDITION without one, before any
//!   work), in `link_names` order. A response that would exceed the
//!   message limit is refused naming `samples` and the largest count that fits.

use holoplan_planner::{
    collision::{ArmChecker, Contact, ContactWith},
    math::Pose,
    model::RobotModel,
    path_ik::{PathIkOptions, solve_path_in},
    scene::{ObjectList, PreparedScene},
};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb::{self, preview_request::Source},
};
use prost::Message;
use std::sync::Arc;

use crate::{
    call::Call, error::ServiceError, frames::OutputFrame, session::Session, state::ServerState,
};

/// Samples of a preview when the request says 0.
pub(crate) const DEFAULT_PREVIEW_SAMPLES: usize = 30;

/// What is previewed: per point its time and configuration, and whether IK reached it.
struct JointPath {
    times_s: Vec<f64>,
    joints_rad: Vec<Vec<f64>>,
    reachable: Vec<bool>,
}

/// Preview on the call's session.
pub(crate) async fn preview(
    call: &mut Call,
    request: &mut pb::PreviewRequest,
) -> Result<pb::PreviewResponse, ServiceError> {
    preview_on(&call.state, &call.session, call.sequence, request).await
}

/// Preview on `session` (call `sequence`).
async fn preview_on(
    state: &ServerState,
    session: &Session,
    sequence: u64,
    request: &pb::PreviewRequest,
) -> Result<pb::PreviewResponse, ServiceError> {
    let root = FieldPath::root();
    let samples = match usize::try_from(request.samples).unwrap_or(usize::MAX) {
        0 => DEFAULT_PREVIEW_SAMPLES,
        n => n,
    };
    convert::at_most(
        &root.field("samples"),
        samples,
        state.config.limits.max_samples,
    )?;
    let output = session
        .frames()
        .output(&root.field("output_frame"), request.output_frame)?;
    let model = session.spec.model.as_ref();
    // Prepared once: a candidate's path is solved in it, and every sample is checked in it.
    let scene = Arc::new(
        session
            .scene
            .prepare(state.config.limits.max_scene_objects)
            .map_err(|e| ServiceError::Internal(format!("the session's scene is invalid: {e}")))?,
    );
    let source = match &request.source {
        None => {
            return Err(root
                .field("source")
                .error("candidate_id or trajectory_id is required")
                .into());
        }
        Some(Source::CandidateId(id)) => {
            candidate_path(state, session, &scene, sequence, id).await?
        }
        Some(Source::TrajectoryId(id)) => trajectory_path(session, id)?,
    };
    let owned_model = session.spec.model.clone();
    let response = crate::blocking::cpu("preview", move || {
        sample(&owned_model, &scene, &source, samples, output)
    })
    .await??;
    let bytes = response.encoded_len();
    let limit = state.config.limits.max_message_bytes;
    if bytes > limit {
        let per_frame = bytes.div_ceil(samples.max(1)).max(1);
        return Err(root
            .field("samples")
            .error(format!(
                "{samples} samples of {} links make a {bytes}-byte response, over the \
                 {limit}-byte message limit; at most {} fit",
                model.link_names().len(),
                limit.saturating_sub(bytes.saturating_sub(per_frame * samples)) / per_frame
            ))
            .into());
    }
    Ok(response)
}

/// A candidate of the current plan, solved along its path from the measured joints.
async fn candidate_path(
    state: &ServerState,
    session: &Session,
    scene: &Arc<PreparedScene>,
    sequence: u64,
    id: &str,
) -> Result<JointPath, ServiceError> {
    const WHAT: &str = "Preview of a candidate";
    let plan = session.current_plan(WHAT)?;
    if id.is_empty() {
        return Err(FieldPath::root()
            .field("candidate_id")
            .error("is required")
            .into());
    }
    let candidate = plan.candidate(id)?;
    candidate.require_selectable(WHAT, session.state.wire_name())?;
    let model = session.spec.model.as_ref();
    let start = state.robot_joints().await?;
    model
        .check_joints("robot joints", &start)
        .map_err(|e| ServiceError::Internal(format!("the robot reported unusable joints: {e}")))?;
    let seed = session.request_seed(None, sequence);
    let (owned_model, path) = (session.spec.model.clone(), candidate.path.clone());
    // In the session's scene, as SolveIK solves the selection.
    let scene = Arc::clone(scene);
    let solved = crate::blocking::cpu("preview IK", move || {
        let options = PathIkOptions::default();
        solve_path_in(&owned_model, Some(&scene), &path, &start, &options, seed)
    })
    .await?
    .map_err(|e| ServiceError::Internal(format!("candidate {id}'s path: {e}")))?;
    let mut reachable = vec![true; solved.joints_rad.len()];
    for &i in &solved.unreachable {
        if let Some(r) = reachable.get_mut(i) {
            *r = false;
        }
    }
    Ok(JointPath {
        times_s: candidate.path.iter().map(|p| p.time_s).collect(),
        joints_rad: solved.joints_rad,
        reachable,
    })
}

/// A trajectory SolveIK stored in the session.
fn trajectory_path(session: &Session, id: &str) -> Result<JointPath, ServiceError> {
    if id.is_empty() {
        return Err(FieldPath::root()
            .field("trajectory_id")
            .error("is required")
            .into());
    }
    let trajectory = session
        .trajectories
        .get(id)
        .ok_or_else(|| ServiceError::not_found("trajectory", id))?;
    let points = &trajectory.wire.points;
    if points.is_empty() {
        return Err(ServiceError::Internal(format!(
            "trajectory {id} has no points"
        )));
    }
    Ok(JointPath {
        times_s: points.iter().map(|p| p.time_from_start_s).collect(),
        joints_rad: points.iter().map(|p| p.positions_rad.clone()).collect(),
        reachable: vec![true; points.len()],
    })
}

/// The indices bracketing `t` in increasing `times` and the fraction of the way from the first
/// to the second (the same index twice outside the span or at a point).
fn bracket(times: &[f64], t: f64) -> (usize, usize, f64) {
    let above = times.partition_point(|&x| x <= t);
    let last = times.len().saturating_sub(1);
    if above == 0 {
        return (0, 0, 0.0);
    }
    if above > last {
        return (last, last, 0.0);
    }
    let (lo, hi) = (above - 1, above);
    let (t_lo, t_hi) = (times[lo], times[hi]);
    let f = if t_hi > t_lo {
        ((t - t_lo) / (t_hi - t_lo)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    if f == 0.0 { (lo, lo, 0.0) } else { (lo, hi, f) }
}

/// The time of sample `k` of `count` evenly spaced over `[t0, t1]`.
fn sample_time(t0: f64, t1: f64, k: usize, count: usize) -> f64 {
    if count <= 1 || k == 0 {
        t0
    } else if k + 1 >= count {
        t1
    } else {
        t0 + (t1 - t0) * (k as f64 / (count - 1) as f64)
    }
}

/// What a contact touches, in words.
fn describe(model: &RobotModel, scene: &PreparedScene, contact: Contact) -> String {
    let bodies = model.collision_bodies();
    let body = bodies.get(contact.body).map_or("?", |b| b.name.as_str());
    match contact.with {
        ContactWith::Object(k) => {
            let object = scene.objects().get(k);
            let kind = match object.map(|o| o.list) {
                Some(ObjectList::ProtectionZones) => "protection zone",
                _ => "obstacle",
            };
            format!(
                "{body} touches {kind} {:?}",
                object.map_or("?", |o| o.id.as_str())
            )
        }
        ContactWith::Body(b) => format!(
            "{body} touches {} (self-collision)",
            bodies.get(b).map_or("?", |b| b.name.as_str())
        ),
    }
}

/// The frames of `path` at `samples` evenly timed samples, link poses in `output`.
fn sample(
    model: &RobotModel,
    scene: &PreparedScene,
    path: &JointPath,
    samples: usize,
    output: OutputFrame,
) -> Result<pb::PreviewResponse, ServiceError> {
    let dof = model.dof();
    if path.joints_rad.iter().any(|q| q.len() != dof) || path.times_s.len() != path.joints_rad.len()
    {
        return Err(ServiceError::Internal(
            "a previewed path's configurations do not match the model".into(),
        ));
    }
    let (Some(&t0), Some(&t1)) = (path.times_s.first(), path.times_s.last()) else {
        return Err(ServiceError::Internal("a previewed path is empty".into()));
    };
    let link_names = model.link_names();
    let mut checker = ArmChecker::new(model);
    let mut links = vec![Pose::identity(); link_names.len()];
    let mut q = vec![0.0; dof];
    let mut frames = Vec::with_capacity(samples);
    for k in 0..samples {
        let t = sample_time(t0, t1, k, samples);
        let (lo, hi, f) = bracket(&path.times_s, t);
        let (a, b) = (&path.joints_rad[lo], &path.joints_rad[hi]);
        for (j, qj) in q.iter_mut().enumerate() {
            *qj = a[j] + (b[j] - a[j]) * f;
        }
        model.link_frames_into(&q, &mut links);
        let contact = checker.check(scene, &q);
        frames.push(pb::PreviewFrame {
            time_s: t - t0,
            joints_rad: q.clone(),
            link_poses: links.iter().map(|p| output.pose_to_wire(p)).collect(),
            reachable: path.reachable[lo] && path.reachable[hi],
            colliding: contact.is_some(),
            collision: contact.map_or_else(String::new, |c| describe(model, scene, c)),
        });
    }
    Ok(pb::PreviewResponse {
        link_names: link_names.to_vec(),
        frames,
    })
}

#[cfg(test)]
mod tests {
    use holoplan_planner::{
        path_ik::TimedPose,
        scene::{ObjectShape, SceneObject},
    };

    use super::*;
    use crate::{
        selection_rpc::tests::{plan_with, server_state, session_with},
        session::{FlowState, StoredTrajectory},
    };

    /// A plan whose candidate 0 follows the tool along FK of a joint sweep from the sim arm's
    /// measured joints (so it is reachable).
    async fn reachable_plan(state: &ServerState, model: &RobotModel) -> crate::session::StoredPlan {
        let start = state.robot_joints().await.unwrap();
        let mut plan = plan_with(2);
        plan.candidates[0].path = (0..20)
            .map(|i| {
                let s = f64::from(i) / 19.0;
                let mut q = start.clone();
                q[0] += 0.4 * s;
                q[1] += 0.2 * s;
                TimedPose {
                    time_s: 2.0 * s,
                    base_from_tool: model.tool_pose(&q),
                }
            })
            .collect();
        plan
    }

    /// A PLANNED session whose plan's candidate 0 is [`reachable_plan`].
    async fn session_with_reachable_plan(state: &ServerState) -> crate::session::Session {
        let mut s = session_with(FlowState::Planned, None);
        let model = s.spec.model.clone();
        s.plan = Some(reachable_plan(state, &model).await);
        s
    }

    /// A Preview of candidate `id` in `samples` samples (0: the default).
    fn candidate(id: &str, samples: u32) -> pb::PreviewRequest {
        request(Source::CandidateId(id.into()), samples)
    }

    /// A Preview of stored trajectory `id` in `samples` samples (0: the default).
    fn trajectory(id: &str, samples: u32) -> pb::PreviewRequest {
        request(Source::TrajectoryId(id.into()), samples)
    }

    fn request(source: Source, samples: u32) -> pb::PreviewRequest {
        pb::PreviewRequest {
            session_id: "s".into(),
            source: Some(source),
            samples,
            output_frame: pb::Frame::Base as i32,
        }
    }

    #[tokio::test]
    async fn a_candidate_previews_k_frames_of_every_link() {
        let state = server_state();
        let s = session_with_reachable_plan(&state).await;
        let model = s.spec.model.clone();
        let r = preview_on(&state, &s, 3, &candidate("plan-1.c0", 0))
            .await
            .unwrap();
        assert_eq!(r.frames.len(), DEFAULT_PREVIEW_SAMPLES);
        assert_eq!(r.link_names, model.link_names());
        assert!(r.link_names.len() >= 9);
        let start = state.robot_joints().await.unwrap();
        for (k, f) in r.frames.iter().enumerate() {
            assert_eq!(f.link_poses.len(), r.link_names.len());
            assert_eq!(f.joints_rad.len(), model.dof());
            assert!(f.reachable, "sample {k}");
            assert!(!f.colliding, "sample {k}: {}", f.collision);
            assert!((f.time_s - 2.0 * k as f64 / 29.0).abs() < 1e-12);
            assert!(
                f.link_poses
                    .iter()
                    .all(|p| p.frame == pb::Frame::Base as i32)
            );
        }
        // The first sample is where the robot is; the last link pose of each frame is FK's.
        let first = &r.frames[0];
        for (a, b) in first.joints_rad.iter().zip(&start) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        let tool = model.link_index("tool_frame").unwrap();
        for f in &r.frames {
            let expected = model.tool_pose(&f.joints_rad).translation.vector;
            let got = f.link_poses[tool].position_m.as_ref().unwrap();
            assert!((got.x - expected.x).abs() < 1e-9);
            assert!((got.y - expected.y).abs() < 1e-9);
            assert!((got.z - expected.z).abs() < 1e-9);
        }
        // Deterministic for the same call.
        let again = preview_on(&state, &s, 3, &candidate("plan-1.c0", 0))
            .await
            .unwrap();
        assert_eq!(again.encode_to_vec(), r.encode_to_vec());
    }

    #[tokio::test]
    async fn a_trajectory_interpolates_linearly_in_time_and_marks_collisions() {
        let state = server_state();
        let mut s = session_with(FlowState::Solved, Some(plan_with(1)));
        let model = s.spec.model.clone();
        let home = model.home_rad().to_vec();
        let mut end = home.clone();
        end[0] += 1.0;
        let point = |t: f64, q: &[f64]| pb::JointTrajectoryPoint {
            time_from_start_s: t,
            positions_rad: q.to_vec(),
            ..pb::JointTrajectoryPoint::default()
        };
        s.trajectories.insert(
            "traj-1".into(),
            StoredTrajectory {
                id: "traj-1".into(),
                source: None,
                calibration_version: 0,
                scene_version: 0,
                wire: pb::JointTrajectory {
                    joint_names: Vec::new(),
                    points: vec![point(0.0, &home), point(1.0, &home), point(3.0, &end)],
                },
                valid: true,
                validation_errors: Vec::new(),
            },
        );
        // A box around the tool at the end configuration.
        let tool_end = model.tool_pose(&end).translation.vector;
        s.scene.obstacles.push(SceneObject {
            id: "crate".into(),
            base_from_object: Pose::translation(tool_end.x, tool_end.y, tool_end.z),
            shape: ObjectShape::Box {
                half_extents_m: holoplan_planner::math::Vec3::new(0.05, 0.05, 0.05),
            },
        });
        let r = preview_on(&state, &s, 2, &trajectory("traj-1", 7))
            .await
            .unwrap();
        assert_eq!(r.frames.len(), 7);
        // Sample 4 is at t = 2 s: halfway between the points at 1 s and 3 s.
        let mid = &r.frames[4];
        assert!((mid.time_s - 2.0).abs() < 1e-12);
        assert!((mid.joints_rad[0] - (home[0] + 0.5)).abs() < 1e-12);
        assert_eq!(mid.joints_rad[1].to_bits(), home[1].to_bits());
        let last = r.frames.last().unwrap();
        assert!(last.colliding);
        assert!(
            last.collision.contains("obstacle \"crate\""),
            "{}",
            last.collision
        );
        assert!(!r.frames[0].colliding, "{}", r.frames[0].collision);
        assert!(r.frames.iter().all(|f| f.reachable));
    }

    #[tokio::test]
    async fn refusals_name_the_field_state_or_id() {
        let state = server_state();
        let s = session_with(FlowState::Created, None);
        let e = preview_on(&state, &s, 1, &candidate("plan-1.c0", 0))
            .await
            .unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }));
        assert!(e.to_string().contains("SESSION_CREATED"), "{e}");

        let mut plan = plan_with(2);
        plan.candidates[1].wire.status = pb::CandidateStatus::NoPath as i32;
        let s = session_with(FlowState::Planned, Some(plan));
        let e = preview_on(&state, &s, 1, &candidate("plan-1.c5", 0))
            .await
            .unwrap_err();
        assert!(
            matches!(
                e,
                ServiceError::NotFound {
                    kind: "candidate",
                    ..
                }
            ),
            "{e}"
        );
        let e = preview_on(&state, &s, 1, &candidate("plan-1.c1", 0))
            .await
            .unwrap_err();
        assert!(e.to_string().contains("NO_PATH"), "{e}");
        let e = preview_on(&state, &s, 1, &trajectory("traj-1", 0))
            .await
            .unwrap_err();
        assert!(
            matches!(
                e,
                ServiceError::NotFound {
                    kind: "trajectory",
                    ..
                }
            ),
            "{e}"
        );
        let mut none = request(Source::TrajectoryId(String::new()), 0);
        none.source = None;
        let e = preview_on(&state, &s, 1, &none).await.unwrap_err();
        assert!(e.to_string().starts_with("source:"), "{e}");
    }

    #[tokio::test]
    async fn sample_count_at_and_past_the_limit() {
        let state = server_state();
        let s = session_with_reachable_plan(&state).await;
        let limit = state.config.limits.max_samples;
        let past = u32::try_from(limit + 1).unwrap();
        let e = preview_on(&state, &s, 1, &candidate("plan-1.c0", past))
            .await
            .unwrap_err();
        assert!(e.to_string().starts_with("samples:"), "{e}");
        assert!(e.to_string().contains(&limit.to_string()), "{e}");
        // At the limit the count is accepted; it either fits the message limit or is refused
        // naming how many fit.
        let at = u32::try_from(limit).unwrap();
        match preview_on(&state, &s, 1, &candidate("plan-1.c0", at)).await {
            Ok(r) => assert_eq!(r.frames.len(), limit),
            Err(e) => {
                assert!(e.to_string().contains("message limit"), "{e}");
                let fit: usize = e
                    .to_string()
                    .rsplit("at most ")
                    .next()
                    .and_then(|t| t.split_whitespace().next())
                    .and_then(|n| n.parse().ok())
                    .unwrap();
                let r = preview_on(
                    &state,
                    &s,
                    1,
                    &candidate("plan-1.c0", u32::try_from(fit).unwrap()),
                )
                .await
                .unwrap();
                assert!(r.encoded_len() <= state.config.limits.max_message_bytes);
            }
        }
    }

    #[test]
    fn brackets_and_sample_times() {
        let times = [0.0, 1.0, 3.0];
        assert_eq!(bracket(&times, -1.0), (0, 0, 0.0));
        assert_eq!(bracket(&times, 0.0), (0, 0, 0.0));
        assert_eq!(bracket(&times, 1.0), (1, 1, 0.0));
        assert_eq!(bracket(&times, 2.0), (1, 2, 0.5));
        assert_eq!(bracket(&times, 3.0), (2, 2, 0.0));
        assert_eq!(bracket(&times, 9.0), (2, 2, 0.0));
        assert_eq!(sample_time(0.0, 3.0, 0, 1), 0.0);
        assert_eq!(sample_time(0.0, 3.0, 6, 7).to_bits(), 3.0f64.to_bits());
        assert_eq!(sample_time(0.0, 3.0, 2, 7), 1.0);
    }
}
