//! What the planner's tests and benches share (feature `test-util`; always in the crate's own
//! unit tests): the tool-point benchmark scenes of `data/scenes.json`, the wall with a window
//! that many tests plan through, one box near the arm, a tool-point plan call, a straight tool
//! line as timed poses, and random configurations within the limits. Test support, not product: a malformed scenes file or a refused plan
//! panics with what is wrong.

use std::sync::atomic::AtomicBool;

use serde_json::Value;

use crate::candidates::{Candidate, NoReachability, PlanLimits, PlanOutcome, PlanRequest};
use crate::math::{Point, Pose, Real, Vec3};
use crate::model::RobotModel;
use crate::path_ik::TimedPose;
use crate::scene::{Bounds, ObjectShape, PreparedScene, Scene, SceneObject};
use crate::timing::cosine_progress;

/// The committed benchmark scenes of the tool-point RRT* (`data/scenes.json`).
pub const BENCH_SCENES_JSON: &str = include_str!("../data/scenes.json");

/// One benchmark scene: boxes inflated (L-infinity) by the file's margin, which is its rule of
/// validity, and a tool margin of 0.
#[derive(Debug, Clone)]
pub struct BenchScene {
    /// The scene's name in the file.
    pub name: String,
    /// The scene.
    pub scene: Scene,
    /// The tool point's start, base frame (m).
    pub start_m: Point,
    /// The tool point's goal, base frame (m).
    pub goal_m: Point,
    /// The file's reference path length (its optimum, or best known cost), m; NaN if none.
    pub reference_m: Real,
}

impl BenchScene {
    /// The start as a pose (identity orientation).
    pub fn start_pose(&self) -> Pose {
        Pose::translation(self.start_m.x, self.start_m.y, self.start_m.z)
    }

    /// The goal as a pose (identity orientation).
    pub fn goal_pose(&self) -> Pose {
        Pose::translation(self.goal_m.x, self.goal_m.y, self.goal_m.z)
    }
}

fn point(v: &Value, what: &str) -> Point {
    let f = |i: usize| {
        v[i].as_f64()
            .unwrap_or_else(|| panic!("{what}[{i}]: not a number"))
    };
    Point::new(f(0), f(1), f(2))
}

/// The scenes of a scenes file in the `data/scenes.json` format.
pub fn bench_scenes_from(json: &str) -> Vec<BenchScene> {
    let doc: Value = serde_json::from_str(json).expect("a scenes file is JSON");
    let margin_m = doc["margin"].as_f64().unwrap_or(0.0);
    let bounds = Bounds {
        low_m: point(&doc["bounds"]["low"], "bounds.low"),
        high_m: point(&doc["bounds"]["high"], "bounds.high"),
    };
    let scenes = doc["scenes"].as_array().expect("scenes: a list");
    scenes
        .iter()
        .map(|s| {
            let obstacles = s["boxes"]
                .as_array()
                .into_iter()
                .flatten()
                .enumerate()
                .map(|(i, b)| {
                    let c = point(&b["center"], "boxes[].center");
                    let h = point(&b["half_extents"], "boxes[].half_extents");
                    SceneObject {
                        id: format!("box{i}"),
                        base_from_object: Pose::translation(c.x, c.y, c.z),
                        shape: ObjectShape::Box {
                            half_extents_m: Vec3::new(
                                h.x + margin_m,
                                h.y + margin_m,
                                h.z + margin_m,
                            ),
                        },
                    }
                })
                .collect();
            BenchScene {
                name: s["name"].as_str().unwrap_or("?").to_owned(),
                scene: Scene {
                    obstacles,
                    protection_zones: vec![],
                    bounds,
                    margin_m: 0.0,
                },
                start_m: point(&s["start"], "start"),
                goal_m: point(&s["goal"], "goal"),
                reference_m: s["reference_optimum"]
                    .as_f64()
                    .or_else(|| s["best_known_cost"].as_f64())
                    .unwrap_or(Real::NAN),
            }
        })
        .collect()
}

/// The committed benchmark scene `name`.
pub fn bench_scene(name: &str) -> BenchScene {
    bench_scenes_from(BENCH_SCENES_JSON)
        .into_iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no bench scene {name:?}"))
}

/// A wall across the workspace (x in [-0.02, 0.02]) with a window at y in [0.25, 0.55], z in
/// [0.65, 0.95], as `wall_gap` in `data/scenes.json`: four boxes `a` to `d`, each inflated by
/// `inflate_m`, in the default bounds, with tool margin `margin_m`.
pub fn wall_gap(inflate_m: Real, margin_m: Real) -> Scene {
    let b = |c: [Real; 3], h: [Real; 3], id: &str| SceneObject {
        id: id.into(),
        base_from_object: Pose::translation(c[0], c[1], c[2]),
        shape: ObjectShape::Box {
            half_extents_m: Vec3::new(h[0] + inflate_m, h[1] + inflate_m, h[2] + inflate_m),
        },
    };
    Scene {
        obstacles: vec![
            b([0.0, -0.375, 0.6], [0.02, 0.625, 0.6], "a"),
            b([0.0, 0.775, 0.6], [0.02, 0.225, 0.6], "b"),
            b([0.0, 0.4, 0.325], [0.02, 0.15, 0.325], "c"),
            b([0.0, 0.4, 1.075], [0.02, 0.15, 0.125], "d"),
        ],
        protection_zones: vec![],
        bounds: Bounds {
            low_m: Point::new(-1.0, -1.0, 0.0),
            high_m: Point::new(1.0, 1.0, 1.2),
        },
        margin_m,
    }
}

/// A scene of one box `id` ("box") centred at `center` (base frame, m) with half extents `half`
/// (m), no margin, bounds of 1.5 m around the base.
pub fn box_scene(center: Point, half: Vec3) -> PreparedScene {
    PreparedScene::new_unchecked(&Scene {
        obstacles: vec![SceneObject {
            id: "box".into(),
            base_from_object: Pose::translation(center.x, center.y, center.z),
            shape: ObjectShape::Box {
                half_extents_m: half,
            },
        }],
        protection_zones: vec![],
        bounds: Bounds {
            low_m: Point::new(-1.5, -1.5, -0.5),
            high_m: Point::new(1.5, 1.5, 1.5),
        },
        margin_m: 0.0,
    })
}

/// A tool-point plan (no arm: [`NoReachability`]) at the default limits on `threads` threads,
/// never stopped, telling `on_candidate` each candidate as it is decided.
pub fn plan_tool_point_with(
    request: &PlanRequest,
    threads: usize,
    on_candidate: &mut dyn FnMut(&Candidate),
) -> PlanOutcome {
    crate::candidates::plan_candidates_with(
        request,
        &PlanLimits::default(),
        threads,
        &AtomicBool::new(false),
        &NoReachability,
        on_candidate,
    )
    .unwrap_or_else(|e| panic!("the plan was refused: {e}"))
}

/// [`plan_tool_point_with`], nobody told of the candidates.
pub fn plan_tool_point(request: &PlanRequest, threads: usize) -> PlanOutcome {
    plan_tool_point_with(request, threads, &mut |_| {})
}

/// `n >= 2` timed tool poses from the FK of `qa` to that of `qb` over `duration_s`: positions on
/// the straight line, orientations by SLERP, both on the cosine time law.
pub fn tool_line(
    model: &RobotModel,
    qa: &[f64],
    qb: &[f64],
    duration_s: f64,
    n: usize,
) -> Vec<TimedPose> {
    let (a, b) = (model.tool_pose(qa), model.tool_pose(qb));
    (0..n)
        .map(|i| {
            let u = i as f64 / (n - 1) as f64;
            let s = cosine_progress(u);
            let p = a.translation.vector.lerp(&b.translation.vector, s);
            let r = a.rotation.slerp(&b.rotation, s);
            TimedPose {
                time_s: u * duration_s,
                base_from_tool: Pose::from_parts(p.into(), r),
            }
        })
        .collect()
}

/// A configuration drawn uniformly within the joint limits, continuous joints within
/// [-pi, pi], one [`crate::seeds`] draw per joint in joint order.
pub fn random_joints_rad(model: &RobotModel, rng: &mut rand_chacha::ChaCha8Rng) -> Vec<f64> {
    model
        .joints()
        .iter()
        .map(|j| {
            let (lo, hi) = j.bounds_rad();
            let (lo, hi) = (lo.max(-std::f64::consts::PI), hi.min(std::f64::consts::PI));
            lo + (hi - lo) * crate::seeds::unit_f64(rng)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written wall is the file's: same boxes once inflated by the file's margin.
    #[test]
    fn the_wall_gap_is_the_files() {
        let file = bench_scene("wall_gap");
        let margin_m = serde_json::from_str::<Value>(BENCH_SCENES_JSON).unwrap()["margin"]
            .as_f64()
            .unwrap();
        let ours = wall_gap(margin_m, 0.0);
        assert_eq!(file.scene.obstacles.len(), ours.obstacles.len());
        for (a, b) in file.scene.obstacles.iter().zip(&ours.obstacles) {
            assert_eq!(a.base_from_object, b.base_from_object);
            assert_eq!(a.shape, b.shape);
        }
        assert_eq!(file.scene.bounds, ours.bounds);
    }
}
