//! A calibration on the wire: the planner's report as `pb::CalibrationReport` (pairs numbered
//! points first, then poses) and the proto path of a pair field the planner refused.

use holoplan_planner::calibration::{CalibrationReport, PairList};
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

/// The wire form of a calibration report.
pub(crate) fn report_to_wire(report: &CalibrationReport) -> pb::CalibrationReport {
    pb::CalibrationReport {
        base_from_world: Some(convert::pose_to_wire(
            &report.base_from_world,
            pb::Frame::Base,
        )),
        scale_diagnostic: report.scale_diagnostic,
        residuals_m: report.residuals_m.clone(),
        rms_m: report.rms_m,
        max_m: report.max_m,
        inliers: merged_indices(
            &report.inliers,
            &report.pose_inliers,
            report.residuals_m.len(),
        ),
        outliers: merged_indices(
            &report.outliers,
            &report.pose_outliers,
            report.residuals_m.len(),
        ),
        singular_values: report.singular_values_m2.to_vec(),
    }
}

/// Point indices, then pose indices offset past the points (the wire numbers pairs that way).
fn merged_indices(points: &[u32], poses: &[u32], point_count: usize) -> Vec<u32> {
    let offset = u32::try_from(point_count).unwrap_or(u32::MAX);
    points
        .iter()
        .copied()
        .chain(poses.iter().map(|i| i.saturating_add(offset)))
        .collect()
}

/// The proto path of field `field` (as the planner names it) of pair `index` of `list`.
pub(crate) fn pair_path(list: PairList, index: usize, field: &str) -> FieldPath {
    let list = match list {
        PairList::Points => "point_pairs",
        PairList::Poses => "pose_pairs",
    };
    FieldPath::root()
        .field(list)
        .index(index)
        .field(&pair_field_path(field))
}

/// The proto name of a pair's field as the planner names it.
fn pair_field_path(field: &str) -> String {
    field
        .replace("world_from_x.translation", "world_pose.position_m")
        .replace("base_from_x.translation", "base_pose.position_m")
        .replace("world_from_x.rotation", "world_pose.orientation")
        .replace("base_from_x.rotation", "base_pose.orientation")
        .replace("world_from_x", "world_pose")
        .replace("base_from_x", "base_pose")
}
