//! A plan on the wire: the planner's candidates as `pb::Candidate`s, and the planner's
//! refusals ([`PlanError`]: a field and a rule) as field errors on the request's proto path.

use holoplan_planner::candidates::{self, CandidateStatus, PlanError, PlanField};
use holoplan_proto::{convert::FieldPath, pb};

use crate::{error::ServiceError, frames::OutputFrame};

/// A planner refusal as the client's field error on the PlanCandidatesRequest. The planner's
/// own parameters that the client does not send (`joint_limit_fraction`, from the config) are
/// the server's fault, INTERNAL.
pub(crate) fn plan_error(e: &PlanError) -> ServiceError {
    let root = FieldPath::root();
    let listed = |name: &str, index: Option<usize>| {
        let p = root.field(name);
        index.map_or(p.clone(), |i| p.index(i))
    };
    let path = match e.field() {
        PlanField::Scene(field) => super::scene::scene_field(&root.field("scene"), field),
        PlanField::Candidates => root.field("candidates"),
        PlanField::Iterations(i) => listed("iterations_per_candidate", i),
        PlanField::ReplacementTries(i) => listed("replacement_tries_per_candidate", i),
        PlanField::Vias(i) => listed("vias", i),
        PlanField::SamplesPerPath => root.field("samples_per_path"),
        PlanField::Parameter("joint_limit_fraction") => {
            return ServiceError::Internal(format!(
                "the planner refused the server's request: {e}"
            ));
        }
        PlanField::Parameter(name) => root.field(name),
        PlanField::Start => root.field("start"),
        PlanField::Goal => root.field("goal"),
        PlanField::StartJoints => root.field("start_joints_rad"),
    };
    path.error(e.rule()).into()
}

/// The id of candidate `index` of plan `plan_id`.
fn candidate_id(plan_id: &str, index: u32) -> String {
    format!("{plan_id}.c{index}")
}

/// The wire form of a plan's start offset.
pub(crate) fn start_offset_to_wire(o: &candidates::StartOffset) -> pb::StartOffset {
    pb::StartOffset {
        tool_position_m: o.tool_position_m,
        tool_rotation_rad: o.tool_rotation_rad,
        reached: o.reached,
        approach_rad: o.approach_rad,
        approach_joint: o.approach_joint as u32,
        approach_contact: o.approach_contact.clone().unwrap_or_default(),
    }
}

/// The wire form of candidate `c` of plan `plan_id`, its waypoints in `output`'s frame and
/// its joints only when asked (`include_joints`: the answer's size cap).
pub(crate) fn candidate_to_wire(
    plan_id: &str,
    c: &candidates::Candidate,
    output: &OutputFrame,
    include_joints: bool,
) -> pb::Candidate {
    let status = match c.status {
        CandidateStatus::Ok => pb::CandidateStatus::Ok,
        CandidateStatus::NoPath => pb::CandidateStatus::NoPath,
        CandidateStatus::StartInCollision => pb::CandidateStatus::StartInCollision,
        CandidateStatus::GoalInCollision => pb::CandidateStatus::GoalInCollision,
        CandidateStatus::ViaInCollision => pb::CandidateStatus::ViaInCollision,
        CandidateStatus::OutOfBounds => pb::CandidateStatus::OutOfBounds,
        CandidateStatus::ArmBlocked => pb::CandidateStatus::ArmBlocked,
        CandidateStatus::StartUnreachable => pb::CandidateStatus::StartUnreachable,
        CandidateStatus::GoalUnreachable => pb::CandidateStatus::GoalUnreachable,
        CandidateStatus::ViaUnreachable => pb::CandidateStatus::ViaUnreachable,
    };
    let r = &c.reachability;
    let joints = if include_joints && c.status == CandidateStatus::Ok {
        c.waypoints
            .iter()
            .zip(&r.joints_rad)
            .map(|(w, q)| pb::JointTrajectoryPoint {
                time_from_start_s: w.time_s,
                positions_rad: q.clone(),
                ..Default::default()
            })
            .collect()
    } else {
        Vec::new()
    };
    pb::Candidate {
        candidate_id: candidate_id(plan_id, c.index),
        index: c.index,
        status: status as i32,
        waypoints: c
            .waypoints
            .iter()
            .map(|w| pb::TimedPose {
                time_s: w.time_s,
                pose: Some(
                    output.pose_to_wire(&holoplan_planner::math::pose_from_parts(
                        w.position_m.coords,
                        w.orientation,
                    )),
                ),
            })
            .collect(),
        length_m: c.length_m,
        min_clearance_m: finite_or_max(c.min_clearance_m),
        duration_s: c.duration_s,
        iterations_run: c.iterations_run,
        tree_size: c.tree_size,
        reachability: Some(pb::Reachability {
            ik_reachable: r.checked && r.first_unreachable_sample.is_none(),
            first_unreachable_sample: r.first_unreachable_sample,
            arm_clear: r.checked && r.arm_clear,
            first_colliding_sample: r.first_contact.as_ref().map(|c| c.sample),
            first_contact: r
                .first_contact
                .as_ref()
                .map(|c| format!("{} ~ {}", c.body, c.with))
                .unwrap_or_default(),
            checked: r.checked,
            arm_min_clearance_m: r.arm_min_clearance_m.map(finite_or_max),
            failure: r
                .failure
                .as_ref()
                .map(ToString::to_string)
                .unwrap_or_default(),
        }),
        similar_to: c.similar_to,
        replacements: c.replacement_tries_run,
        blocked_by: c.blocked_by.clone().unwrap_or_default(),
        first_failing_sample: (c.status == CandidateStatus::ArmBlocked)
            .then(|| r.failure.as_ref().map(|f| f.sample))
            .flatten(),
        joints,
    }
}

/// JSON has no infinity: an empty scene's clearance is reported as f64::MAX.
fn finite_or_max(v: f64) -> f64 {
    if v.is_finite() { v } else { f64::MAX }
}

#[cfg(test)]
mod tests {
    use super::*;
    use holoplan_planner::candidates::PerCandidate;

    fn field_error(e: PlanError) -> (String, String) {
        match plan_error(&e) {
            ServiceError::InvalidArgument(f) => (f.path, f.rule),
            other => panic!("not a field error: {other:?}"),
        }
    }

    #[test]
    fn planner_refusals_name_the_proto_field() {
        assert_eq!(
            field_error(PlanError::Iterations {
                index: 2,
                value: 7,
                limit: 5
            }),
            (
                "iterations_per_candidate[2]".to_owned(),
                "at most 5 allowed, got 7".to_owned()
            )
        );
        assert_eq!(
            field_error(PlanError::ListLength {
                field: PerCandidate::ReplacementTries,
                len: 3,
                candidates: 4
            })
            .0,
            "replacement_tries_per_candidate"
        );
        assert_eq!(
            field_error(PlanError::Pose {
                field: PlanField::Vias(Some(1))
            }),
            ("vias[1]".to_owned(), "must be finite".to_owned())
        );
        assert_eq!(
            field_error(PlanError::Parameter {
                field: "step_m",
                value: -1.0,
                rule: "must be finite and > 0"
            }),
            ("step_m".to_owned(), "-1 must be finite and > 0".to_owned())
        );
        assert!(matches!(
            plan_error(&PlanError::Parameter {
                field: "joint_limit_fraction",
                value: 2.0,
                rule: "must be in (0, 1]"
            }),
            ServiceError::Internal(_)
        ));
    }

    /// One wording for a count past its limit, whichever layer refuses it.
    #[test]
    fn the_planner_words_limits_as_the_server_does() {
        let server =
            holoplan_proto::convert::at_most(&FieldPath::root().field("vias"), 17, 16).unwrap_err();
        let planner = field_error(PlanError::TooManyVias {
            count: 17,
            limit: 16,
        });
        assert_eq!((server.path, server.rule), planner);
    }
}
