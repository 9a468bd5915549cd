//! What holoctl prints: view structs built from the wire messages, shown as text for people or
//! as JSON (`--json`) for scripts.
//!
//! The JSON follows proto3 JSON conventions where they matter to scripts: lowerCamelCase keys,
//! enums by name, 64-bit integers (seeds, counters) as strings so that no JSON reader rounds
//! them. Only what an operator needs is shown; waypoints are counted, not listed.

use std::fmt::Write as _;

use holoplan_proto::pb;
use serde::Serialize;

pub use crate::table::{CandidateView, best_candidate};

/// Something holoctl prints.
pub trait Render: Serialize {
    /// The human-readable form (ends with a newline).
    fn text(&self) -> String;
}

/// Prints `view` to stdout, as JSON when `json`.
pub fn emit(view: &impl Render, json: bool) {
    if json {
        match serde_json::to_string_pretty(view) {
            Ok(s) => println!("{s}"),
            // A view is plain data; serialising it cannot fail short of a bug, which the
            // operator should still see rather than a panic.
            Err(e) => eprintln!("holoctl: cannot encode the answer as JSON: {e}"),
        }
    } else {
        print!("{}", view.text());
    }
}

fn enum_name<E: TryFrom<i32>>(value: i32, name: impl Fn(&E) -> &'static str) -> String {
    E::try_from(value).map_or_else(|_| value.to_string(), |e| name(&e).to_owned())
}

/// A position `[x, y, z]`.
fn vec3(v: Option<&pb::Vector3>) -> [f64; 3] {
    v.map_or([0.0; 3], |v| [v.x, v.y, v.z])
}

/// A session.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct SessionView {
    /// Session id.
    pub session_id: String,
    /// Label.
    pub label: String,
    /// Session seed (a string, like proto3 JSON's uint64).
    pub seed: String,
    /// Handedness name.
    pub handedness: String,
    /// Robot model name.
    pub robot_model_name: String,
    /// Robot model digest.
    pub robot_model_digest: String,
    /// Joint names.
    pub joints: Vec<String>,
    /// State name.
    pub state: String,
    /// Calibration version.
    pub calibration_version: u32,
    /// Scene version.
    pub scene_version: u32,
    /// Requests seen.
    pub request_count: String,
    /// Motion threshold, metres.
    pub motion_threshold_m: f64,
}

impl SessionView {
    /// The view of `info` (an absent session is shown empty).
    pub fn new(info: Option<&pb::SessionInfo>) -> Self {
        let default = pb::SessionInfo::default();
        let s = info.unwrap_or(&default);
        Self {
            session_id: s.session_id.clone(),
            label: s.label.clone(),
            seed: s.seed.to_string(),
            handedness: enum_name(s.handedness, pb::Handedness::as_str_name),
            robot_model_name: s.robot_model_name.clone(),
            robot_model_digest: s.robot_model_digest.clone(),
            joints: s.joints.iter().map(|j| j.name.clone()).collect(),
            state: enum_name(s.state, pb::SessionState::as_str_name),
            calibration_version: s.calibration_version,
            scene_version: s.scene_version,
            request_count: s.request_count.to_string(),
            motion_threshold_m: s.motion_threshold_m,
        }
    }
}

impl Render for SessionView {
    fn text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "session     {}", self.session_id);
        if !self.label.is_empty() {
            let _ = writeln!(out, "label       {}", self.label);
        }
        let _ = writeln!(out, "state       {}", self.state);
        let _ = writeln!(out, "seed        {}", self.seed);
        let _ = writeln!(out, "handedness  {}", self.handedness);
        let _ = writeln!(
            out,
            "robot       {} ({} joints, sha256 {})",
            self.robot_model_name,
            self.joints.len(),
            self.robot_model_digest
        );
        let _ = writeln!(
            out,
            "versions    calibration {}, scene {}; {} requests",
            self.calibration_version, self.scene_version, self.request_count
        );
        out
    }
}

/// A calibration result.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct CalibrationView {
    /// The new calibration version.
    pub calibration_version: u32,
    /// The seed used.
    pub seed: String,
    /// base_from_world translation, metres.
    pub translation_m: [f64; 3],
    /// base_from_world rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Umeyama scale diagnostic.
    pub scale_diagnostic: f64,
    /// Inlier RMS, metres.
    pub rms_m: f64,
    /// Largest inlier residual, metres.
    pub max_m: f64,
    /// Residual per pair, metres.
    pub residuals_m: Vec<f64>,
    /// Inlier indices.
    pub inliers: Vec<u32>,
    /// Outlier indices.
    pub outliers: Vec<u32>,
}

impl CalibrationView {
    /// The view of a Calibrate answer.
    pub fn new(r: &pb::CalibrateResponse) -> Self {
        let default = pb::CalibrationReport::default();
        let report = r.report.as_ref().unwrap_or(&default);
        let pose = report.base_from_world.unwrap_or_default();
        let q = pose.orientation.unwrap_or(pb::Quaternion {
            w: 1.0,
            x: 0.0,
            y: 0.0,
            z: 0.0,
        });
        Self {
            calibration_version: r.calibration_version,
            seed: r.seed.to_string(),
            translation_m: vec3(pose.position_m.as_ref()),
            rotation: [q.w, q.x, q.y, q.z],
            scale_diagnostic: report.scale_diagnostic,
            rms_m: report.rms_m,
            max_m: report.max_m,
            residuals_m: report.residuals_m.clone(),
            inliers: report.inliers.clone(),
            outliers: report.outliers.clone(),
        }
    }
}

impl Render for CalibrationView {
    fn text(&self) -> String {
        let [x, y, z] = self.translation_m;
        let [qw, qx, qy, qz] = self.rotation;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "calibration version {} (seed {})",
            self.calibration_version, self.seed
        );
        let _ = writeln!(out, "base_from_world  t = ({x:.4}, {y:.4}, {z:.4}) m");
        let _ = writeln!(
            out,
            "                 q = ({qw:.5}, {qx:.5}, {qy:.5}, {qz:.5})"
        );
        let _ = writeln!(
            out,
            "rms {:.6} m, max {:.6} m, scale {:.5}; {} inliers, {} outliers",
            self.rms_m,
            self.max_m,
            self.scale_diagnostic,
            self.inliers.len(),
            self.outliers.len()
        );
        if !self.outliers.is_empty() {
            let _ = writeln!(out, "outliers: {:?}", self.outliers);
        }
        out
    }
}

/// A plan.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct PlanView {
    /// Plan id.
    pub plan_id: String,
    /// Seed used.
    pub seed: String,
    /// Calibration version used.
    pub calibration_version: u32,
    /// Scene version used.
    pub scene_version: u32,
    /// Iteration budget per candidate.
    pub iterations: u32,
    /// The candidates.
    pub candidates: Vec<CandidateView>,
}

impl PlanView {
    /// The view of a PlanCandidates answer.
    pub fn new(r: &pb::PlanCandidatesResponse) -> Self {
        Self {
            plan_id: r.plan_id.clone(),
            seed: r.seed.to_string(),
            calibration_version: r.calibration_version,
            scene_version: r.scene_version,
            iterations: r.iterations,
            candidates: r.candidates.iter().map(CandidateView::new).collect(),
        }
    }
}

impl Render for PlanView {
    fn text(&self) -> String {
        let mut out = format!(
            "plan {} (seed {}, {} iterations per candidate, scene v{}, calibration v{})\n",
            self.plan_id, self.seed, self.iterations, self.scene_version, self.calibration_version
        );
        out.push_str(&crate::table::candidates(&self.candidates));
        match best_candidate(&self.candidates) {
            Some(best) => {
                let _ = writeln!(
                    out,
                    "best reachable: {} (index {})",
                    best.candidate_id, best.index
                );
            }
            None => out.push_str("no reachable candidate\n"),
        }
        out
    }
}

/// A selection.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct SelectionView {
    /// Plan id.
    pub plan_id: String,
    /// Candidate id.
    pub candidate_id: String,
    /// Source name.
    pub source: String,
}

impl SelectionView {
    /// The view of `s` (absent is shown empty).
    pub fn new(s: Option<&pb::Selection>) -> Self {
        let default = pb::Selection::default();
        let s = s.unwrap_or(&default);
        Self {
            plan_id: s.plan_id.clone(),
            candidate_id: s.candidate_id.clone(),
            source: enum_name(s.source, pb::SelectionSource::as_str_name),
        }
    }
}

impl Render for SelectionView {
    fn text(&self) -> String {
        format!(
            "selected {} of plan {} ({})\n",
            self.candidate_id, self.plan_id, self.source
        )
    }
}

/// A SolveIK result.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct SolveView {
    /// Trajectory id (empty when not executable).
    pub trajectory_id: String,
    /// Candidate solved.
    pub candidate_id: String,
    /// Seed used.
    pub seed: String,
    /// Passed validation.
    pub valid: bool,
    /// Why not valid.
    pub validation_errors: Vec<String>,
    /// Points in the trajectory.
    pub points: usize,
    /// Duration, seconds.
    pub duration_s: f64,
    /// Time law name.
    pub time_law: String,
    /// Largest position error, metres.
    pub worst_position_error_m: f64,
    /// Largest orientation error, radians.
    pub worst_orientation_error_rad: f64,
    /// Unreachable sample indices.
    pub unreachable_samples: Vec<u32>,
    /// Samples the warm solve from the previous one could not reach, solved again with
    /// restarts (unreachable ones among them): the arm may swing off the path before them.
    pub restarted_samples: Vec<u32>,
    /// Number of limit violations.
    pub violations: usize,
    /// Time scale that would remove the violations.
    pub suggested_time_scale: f64,
}

impl SolveView {
    /// The view of a SolveIK answer.
    pub fn new(r: &pb::SolveIkResponse) -> Self {
        Self {
            trajectory_id: r.trajectory_id.clone(),
            candidate_id: r.candidate_id.clone(),
            seed: r.seed.to_string(),
            valid: r.valid,
            validation_errors: r.validation_errors.clone(),
            points: r.trajectory.as_ref().map_or(0, |t| t.points.len()),
            duration_s: r.duration_s,
            time_law: enum_name(r.time_law, pb::TimeLaw::as_str_name),
            worst_position_error_m: r.worst_position_error_m,
            worst_orientation_error_rad: r.worst_orientation_error_rad,
            unreachable_samples: r.unreachable_samples.clone(),
            restarted_samples: r.restarted_samples.clone(),
            violations: r.violations.len(),
            suggested_time_scale: r.suggested_time_scale,
        }
    }
}

impl Render for SolveView {
    fn text(&self) -> String {
        let mut out = String::new();
        let id = if self.trajectory_id.is_empty() {
            "(none: not executable)"
        } else {
            &self.trajectory_id
        };
        let _ = writeln!(out, "trajectory  {id}");
        let _ = writeln!(
            out,
            "valid       {}; {} points, {:.3} s, {}",
            if self.valid { "yes" } else { "no" },
            self.points,
            self.duration_s,
            self.time_law
        );
        let _ = writeln!(
            out,
            "worst error {:.2e} m, {:.2e} rad (seed {})",
            self.worst_position_error_m, self.worst_orientation_error_rad, self.seed
        );
        if !self.unreachable_samples.is_empty() {
            let _ = writeln!(out, "unreachable samples: {:?}", self.unreachable_samples);
        }
        if !self.restarted_samples.is_empty() {
            let _ = writeln!(
                out,
                "restarted samples (the arm may swing off the path before them): {:?}",
                self.restarted_samples
            );
        }
        if self.violations > 0 {
            let _ = writeln!(
                out,
                "{} limit violations; slow down by {:.3}x",
                self.violations, self.suggested_time_scale
            );
        }
        for e in &self.validation_errors {
            let _ = writeln!(out, "invalid: {e}");
        }
        out
    }
}

/// The end of an execution.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct ExecutionView {
    /// The trajectory run.
    pub trajectory_id: String,
    /// Last status name.
    pub status: String,
    /// Last fraction done.
    pub fraction: f64,
    /// Progress messages received.
    pub messages: usize,
    /// Final joints, radians.
    pub joints_rad: Vec<f64>,
    /// Last detail text.
    pub message: String,
}

impl Render for ExecutionView {
    fn text(&self) -> String {
        let joints: Vec<String> = self.joints_rad.iter().map(|j| format!("{j:.4}")).collect();
        let mut out = format!(
            "execution {}: {} ({:.0}% , {} progress messages)\n",
            self.trajectory_id,
            self.status,
            self.fraction * 100.0,
            self.messages
        );
        let _ = writeln!(out, "joints [{}] rad", joints.join(", "));
        if !self.message.is_empty() {
            let _ = writeln!(out, "{}", self.message);
        }
        out
    }
}

/// The robot's state.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct RobotStateView {
    /// Connection name.
    pub connection: String,
    /// Which robot.
    pub robot: String,
    /// Joint positions, radians.
    pub joints_rad: Vec<f64>,
    /// Faulted.
    pub faulted: bool,
    /// Fault text.
    pub fault: String,
    /// Gripper position.
    pub gripper_position: f64,
    /// Executing.
    pub executing: bool,
}

impl RobotStateView {
    /// The view of `s`.
    pub fn new(s: &pb::RobotState) -> Self {
        Self {
            connection: enum_name(s.connection, pb::ConnectionState::as_str_name),
            robot: s.robot.clone(),
            joints_rad: s
                .joints
                .as_ref()
                .map(|j| j.positions_rad.clone())
                .unwrap_or_default(),
            faulted: s.faulted,
            fault: s.fault.clone(),
            gripper_position: s.gripper_position,
            executing: s.executing,
        }
    }
}

impl Render for RobotStateView {
    fn text(&self) -> String {
        let joints: Vec<String> = self.joints_rad.iter().map(|j| format!("{j:.4}")).collect();
        let mut flags = Vec::new();
        if self.executing {
            flags.push("executing".to_owned());
        }
        if self.faulted {
            flags.push(format!("FAULT: {}", self.fault));
        }
        format!(
            "{} {} joints [{}] gripper {:.2}{}{}\n",
            self.robot,
            self.connection,
            joints.join(", "),
            self.gripper_position,
            if flags.is_empty() { "" } else { " " },
            flags.join(" ")
        )
    }
}

/// A selection event.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct SelectionEventView {
    /// Kind name.
    pub kind: String,
    /// Selected candidate, for SELECTED.
    pub candidate_id: String,
    /// Moved candidates, for AMBIGUOUS.
    pub moved_candidate_ids: Vec<String>,
    /// Explanation.
    pub message: String,
}

impl SelectionEventView {
    /// The view of `e`.
    pub fn new(e: &pb::SelectionEvent) -> Self {
        Self {
            kind: enum_name(e.kind, pb::SelectionEventKind::as_str_name),
            candidate_id: e
                .selection
                .as_ref()
                .map(|s| s.candidate_id.clone())
                .unwrap_or_default(),
            moved_candidate_ids: e.moved_candidate_ids.clone(),
            message: e.message.clone(),
        }
    }
}

impl Render for SelectionEventView {
    fn text(&self) -> String {
        format!("{} {} {}\n", self.kind, self.candidate_id, self.message)
    }
}

/// A one-line acknowledgement (`stop`, `session close`).
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct StopView {
    /// Whether a motion was stopped (false for an emergency stop, which does not say).
    pub was_moving: bool,
    /// Whether it was the emergency stop.
    pub emergency: bool,
}

impl Render for StopView {
    fn text(&self) -> String {
        match (self.emergency, self.was_moving) {
            (true, _) => "emergency stop applied; clear faults before moving again\n".to_owned(),
            (false, true) => "stopped the motion\n".to_owned(),
            (false, false) => "the robot was not moving\n".to_owned(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(
        index: u32,
        status: pb::CandidateStatus,
        length_m: f64,
        reachable: bool,
    ) -> pb::Candidate {
        pb::Candidate {
            candidate_id: format!("c{index}"),
            index,
            status: status as i32,
            length_m,
            reachability: Some(pb::Reachability {
                ik_reachable: reachable,
                first_unreachable_sample: (!reachable).then_some(7),
                arm_clear: true,
                checked: true,
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    #[test]
    fn best_is_the_shortest_usable_candidate() {
        let views: Vec<CandidateView> = [
            candidate(0, pb::CandidateStatus::Ok, 0.9, true),
            candidate(1, pb::CandidateStatus::Ok, 0.5, false),
            candidate(2, pb::CandidateStatus::NoPath, 0.0, true),
            candidate(3, pb::CandidateStatus::Ok, 0.7, true),
            candidate(4, pb::CandidateStatus::Ok, 0.7, true),
        ]
        .iter()
        .map(CandidateView::new)
        .collect();
        let best = best_candidate(&views).unwrap();
        assert_eq!(
            best.index, 3,
            "shortest reachable OK one, lower index on a tie"
        );
        assert_eq!(
            views[1].unreachable_reason.as_deref(),
            Some("IK fails at sample 7")
        );
        assert!(best_candidate(&views[1..3]).is_none());
    }

    #[test]
    fn unknown_reachability_is_not_usable() {
        let mut c = candidate(0, pb::CandidateStatus::Ok, 1.0, true);
        c.reachability = None;
        let v = CandidateView::new(&c);
        assert_eq!(v.reachable, None);
        assert!(!v.usable());
        // Present but not assessed is unknown too.
        let mut c = candidate(0, pb::CandidateStatus::Ok, 1.0, true);
        if let Some(r) = c.reachability.as_mut() {
            r.checked = false;
        }
        assert_eq!(CandidateView::new(&c).reachable, None);
    }

    #[test]
    fn arm_contacts_are_explained() {
        let mut c = candidate(0, pb::CandidateStatus::Ok, 1.0, true);
        if let Some(r) = c.reachability.as_mut() {
            r.arm_clear = false;
            r.first_colliding_sample = Some(4);
            r.first_contact = "forearm_link ~ camera".to_owned();
        }
        let v = CandidateView::new(&c);
        assert_eq!(v.reachable, Some(false));
        assert_eq!(
            v.unreachable_reason.as_deref(),
            Some("arm collides at sample 4: forearm_link ~ camera")
        );
    }

    #[test]
    fn session_json_uses_proto3_conventions() {
        let info = pb::SessionInfo {
            session_id: "s-1".into(),
            seed: u64::MAX,
            state: pb::SessionState::SessionCreated as i32,
            handedness: pb::Handedness::UnityLeftHanded as i32,
            ..Default::default()
        };
        let json = serde_json::to_value(SessionView::new(Some(&info))).unwrap();
        assert_eq!(json["sessionId"], "s-1");
        assert_eq!(
            json["seed"], "18446744073709551615",
            "u64 as a string, unrounded"
        );
        assert_eq!(json["state"], "SESSION_CREATED");
        assert_eq!(json["handedness"], "UNITY_LEFT_HANDED");
    }

    #[test]
    fn unknown_enum_values_show_as_numbers() {
        let info = pb::SessionInfo {
            state: 99,
            ..Default::default()
        };
        assert_eq!(SessionView::new(Some(&info)).state, "99");
    }
}
