//! A calibration on the wire: the planner's report as `pb::CalibrationReport` (pairs numbered
//! points first, then poses) and the proto path of a pair field the planner refused (calibration
//! and accuracy pairs alike).

use holoplan_planner::calibration::{CalibrationReport, Component, PairField, PairList, PairPart};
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

/// The proto path of field `field` of pair `index` of `list`.
pub(crate) fn pair_path(list: PairList, index: usize, field: PairField) -> FieldPath {
    let list = match list {
        PairList::Points => "point_pairs",
        PairList::Poses => "pose_pairs",
    };
    pair_field_path(FieldPath::root().field(list).index(index), field)
}

/// The proto path of `field` inside the pair at `pair`.
pub(crate) fn pair_field_path(pair: FieldPath, field: PairField) -> FieldPath {
    let part = match field.part {
        PairPart::Weight => "weight",
        PairPart::WorldPoint => "world_m",
        PairPart::BasePoint => "base_m",
        PairPart::WorldPose => "world_pose",
        PairPart::BasePose => "base_pose",
        PairPart::HologramToolPose => "hologram_tool",
        PairPart::RobotToolPose => "robot_tool",
    };
    let part = pair.field(part);
    match field.component {
        None => part,
        Some(Component::Rotation) => part.field("orientation"),
        Some(axis) if field.part.is_pose() => part.field("position_m").field(axis.name()),
        Some(axis) => part.field(axis.name()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_fields_map_to_their_proto_paths() {
        let cases = [
            (PairList::Points, PairField::WEIGHT, "point_pairs[2].weight"),
            (
                PairList::Points,
                PairField::of(PairPart::BasePoint, Component::Z),
                "point_pairs[2].base_m.z",
            ),
            (
                PairList::Poses,
                PairField::of(PairPart::WorldPose, Component::X),
                "pose_pairs[2].world_pose.position_m.x",
            ),
            (
                PairList::Poses,
                PairField::of(PairPart::BasePose, Component::Rotation),
                "pose_pairs[2].base_pose.orientation",
            ),
        ];
        for (list, field, path) in cases {
            assert_eq!(pair_path(list, 2, field).to_string(), path);
        }
        let sample = FieldPath::root().field("samples").index(1);
        assert_eq!(
            pair_field_path(sample, PairField::of(PairPart::RobotToolPose, Component::Y))
                .to_string(),
            "samples[1].robot_tool.position_m.y"
        );
    }
}
