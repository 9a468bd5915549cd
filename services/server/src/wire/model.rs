//! A robot model on the wire (GetRobotModel): the chain's link frames and the collision shapes
//! riding on them, so that a client draws the arm from link poses.
//!
//! Contract: `links` are [`RobotModel::link_names`] in order (Preview's `link_names`), each
//! with its origin in the previous link ([`RobotModel::link_origin`]) and the collision bodies
//! of that link ([`RobotModel::collision_bodies`], the planner's own, in model order). A capsule
//! goes out as a frame on its segment's midpoint with local z along it and its half length
//! ([`holoplan_planner::model::BodyShape::capsule_frame`]), the scene's capsule convention; a box
//! as its frame and half extents. Poses in link frames say BASE (their `frame` is unused).

use holoplan_planner::model::{BodyShape, RobotModel};
use holoplan_proto::{convert, pb};

/// `model` on the wire.
pub(crate) fn robot_model_to_wire(model: &RobotModel) -> pb::RobotModelInfo {
    let links = model
        .link_names()
        .iter()
        .enumerate()
        .map(|(index, name)| {
            let origin = model.link_origin(index);
            let joint = origin.and_then(|o| o.joint);
            pb::LinkInfo {
                name: name.clone(),
                parent_from_link: origin
                    .map(|o| convert::pose_to_wire(&o.parent_from_link, pb::Frame::Base)),
                joint_name: joint
                    .and_then(|(j, _)| model.joints().get(j))
                    .map(|j| j.name.clone())
                    .unwrap_or_default(),
                joint_index: joint.and_then(|(j, _)| u32::try_from(j).ok()),
                axis: joint.map(|(_, axis)| convert::vector3_to_wire(axis.as_ref())),
                shapes: model
                    .collision_bodies()
                    .iter()
                    .filter(|b| b.link == index)
                    .map(|b| shape_to_wire(&b.name, &b.shape))
                    .collect(),
            }
        })
        .collect();
    pb::RobotModelInfo {
        name: model.name().to_owned(),
        digest: model.digest_hex().to_owned(),
        links,
    }
}

fn shape_to_wire(name: &str, shape: &BodyShape) -> pb::LinkShape {
    use pb::link_shape::Shape;
    let (link_from_shape, wire) = match shape {
        BodyShape::Capsule { radius_m, .. } => {
            let (frame, half_height_m) = shape
                .capsule_frame()
                .unwrap_or((holoplan_planner::math::Pose::identity(), 0.0));
            (
                frame,
                Shape::Capsule(pb::Capsule {
                    radius_m: *radius_m,
                    half_height_m,
                }),
            )
        }
        BodyShape::Cuboid {
            link_from_box,
            half_extents_m,
        } => (
            *link_from_box,
            Shape::Box(pb::Box {
                half_extents: Some(convert::vector3_to_wire(half_extents_m)),
            }),
        ),
    };
    pb::LinkShape {
        name: name.to_owned(),
        link_from_shape: Some(convert::pose_to_wire(&link_from_shape, pb::Frame::Base)),
        shape: Some(wire),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_and_body_goes_out_in_model_order() {
        let model = crate::state::gen3_robotiq_2f85();
        let wire = robot_model_to_wire(&model);
        assert_eq!(wire.digest, model.digest_hex());
        let names: Vec<&str> = wire.links.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, model.link_names());
        assert!(wire.links[0].parent_from_link.is_none());
        assert!(wire.links[1..].iter().all(|l| l.parent_from_link.is_some()));
        // One link per actuated joint turns, in chain order, named after it.
        let turned: Vec<(u32, &str)> = wire
            .links
            .iter()
            .filter_map(|l| Some((l.joint_index?, l.joint_name.as_str())))
            .collect();
        assert_eq!(turned.len(), model.dof());
        for (k, (index, name)) in turned.iter().enumerate() {
            assert_eq!(*index as usize, k);
            assert_eq!(*name, model.joints()[k].name);
        }
        let shapes: Vec<&str> = wire
            .links
            .iter()
            .flat_map(|l| l.shapes.iter().map(|s| s.name.as_str()))
            .collect();
        let bodies: Vec<&str> = model
            .collision_bodies()
            .iter()
            .map(|b| b.name.as_str())
            .collect();
        let mut sorted_bodies = bodies.clone();
        let mut sorted_shapes = shapes.clone();
        sorted_bodies.sort_unstable();
        sorted_shapes.sort_unstable();
        assert_eq!(sorted_shapes, sorted_bodies);
        // The gripper is a box, the arm capsules.
        let boxes = wire
            .links
            .iter()
            .flat_map(|l| &l.shapes)
            .filter(|s| matches!(s.shape, Some(pb::link_shape::Shape::Box(_))))
            .count();
        assert_eq!(boxes, 1);
    }
}
