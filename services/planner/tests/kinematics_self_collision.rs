//! The Gen3 self-collision pair list against the capsule/box geometry: home and retract are free,
//! and no listed pair is in contact in most of the configuration space (which would mean the list
//! keeps a pair that touches by construction).

use holoplan_planner::math::Pose;
use holoplan_planner::model::{BodyShape, RobotModel};
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid, SharedShape};

fn shapes(model: &RobotModel) -> Vec<(usize, Pose, SharedShape)> {
    model
        .collision_bodies()
        .iter()
        .map(|b| match &b.shape {
            BodyShape::Capsule { a_m, b_m, radius_m } => (
                b.link,
                Pose::identity(),
                SharedShape::new(Capsule::new(*a_m, *b_m, *radius_m)),
            ),
            BodyShape::Cuboid {
                link_from_box,
                half_extents_m,
            } => (
                b.link,
                *link_from_box,
                SharedShape::new(Cuboid::new(*half_extents_m)),
            ),
        })
        .collect()
}

fn colliding_pairs(model: &RobotModel, q: &[f64]) -> Vec<usize> {
    let mut frames = vec![Pose::identity(); model.link_names().len()];
    model.link_frames_into(q, &mut frames);
    let shapes = shapes(model);
    let mut hits = Vec::new();
    for (k, &(i, j)) in model.self_collision_pairs().iter().enumerate() {
        let (li, pi, si) = &shapes[i];
        let (lj, pj, sj) = &shapes[j];
        let d = query::distance(&(frames[*li] * pi), &**si, &(frames[*lj] * pj), &**sj).unwrap();
        if d <= 0.0 {
            hits.push(k);
        }
    }
    hits
}

#[test]
// Retract as published in the Menagerie keyframe (6-digit radians), not exact pi.
#[allow(clippy::approx_constant)]
fn home_and_retract_are_free() {
    let model = RobotModel::gen3_robotiq_2f85();
    assert!(colliding_pairs(&model, model.home_rad()).is_empty());
    let retract = [
        0.0, -0.349066, 3.141593, -2.548181, 0.0, -0.872665, 1.570796,
    ];
    assert!(colliding_pairs(&model, &retract).is_empty());
}

#[test]
fn no_pair_touches_everywhere() {
    let model = RobotModel::gen3_robotiq_2f85();
    let mut rng = holoplan_planner::seeds::rng(5, 0);
    let n = 300;
    let mut counts = vec![0usize; model.self_collision_pairs().len()];
    for _ in 0..n {
        let q = holoplan_planner::test_util::random_joints_rad(&model, &mut rng);
        for k in colliding_pairs(&model, &q) {
            counts[k] += 1;
        }
    }
    for (k, c) in counts.iter().enumerate() {
        assert!(*c < n / 2, "pair {k} collides in {c}/{n} samples");
    }
}
