//! The Gen3 bench cells of `data/cells.json` (the arm anchor's cell format: base frame, metres,
//! z up, the table top at z = 0) as planner scenes, with their start/goal poses and joints.
//! Shared by the cells tests and the plan bench (`#[path]`-included), so both read the same
//! cells the same way.

#![allow(dead_code)]

use holoplan_planner::candidates::PlanRequest;
use holoplan_planner::math::{Point, Pose, Real, Vec3};
use holoplan_planner::scene::{Bounds, ObjectShape, Scene, SceneObject};
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;

/// The cells file, embedded (the project never reads the shared reference at run time).
pub(crate) const CELLS_JSON: &str = include_str!("../../data/cells.json");

/// Workspace bounds of every cell: the Gen3's reach around the base, above the table top.
pub(crate) fn cell_bounds() -> Bounds {
    Bounds {
        low_m: Point::new(-1.0, -1.0, 0.0),
        high_m: Point::new(1.0, 1.0, 1.2),
    }
}

/// One bench cell.
#[derive(Debug, Clone)]
pub(crate) struct Cell {
    /// The cell's name.
    pub(crate) name: String,
    /// Obstacles (with the cell's margin), no zones, [`cell_bounds`].
    pub(crate) scene: Scene,
    /// Tool start pose (base frame).
    pub(crate) start: Pose,
    /// Tool goal pose (base frame).
    pub(crate) goal: Pose,
    /// A collision-free configuration at the start pose.
    pub(crate) start_joints_rad: Vec<Real>,
    /// A collision-free configuration at the goal pose.
    pub(crate) goal_joints_rad: Vec<Real>,
    /// Reference tool-path length (m) from a named long run, when committed.
    pub(crate) reference_tool_path_m: Option<Real>,
}

impl Cell {
    /// A request for `candidates` plans of `seed` from the cell's start pose and joints to its
    /// goal pose (the request's default iterations).
    pub(crate) fn request(&self, seed: u64, candidates: u32) -> PlanRequest {
        let mut r = PlanRequest::new(self.scene.clone(), self.start, self.goal, seed);
        r.candidates = candidates;
        r.start_joints_rad = Some(self.start_joints_rad.clone());
        r
    }
}

fn f(v: &Value) -> Real {
    v.as_f64().expect("a number")
}

fn v3(v: &Value) -> Vec3 {
    Vec3::new(f(&v[0]), f(&v[1]), f(&v[2]))
}

fn quat(v: &Value) -> UnitQuaternion<Real> {
    UnitQuaternion::from_quaternion(Quaternion::new(f(&v[0]), f(&v[1]), f(&v[2]), f(&v[3])))
}

fn pose(v: &Value) -> Pose {
    Pose::from_parts(
        Translation3::from(v3(&v["position_m"])),
        quat(&v["quat_wxyz"]),
    )
}

fn joints(v: &Value) -> Vec<Real> {
    v.as_array()
        .map(|a| a.iter().map(f).collect())
        .unwrap_or_default()
}

/// Every cell of the file, in file order.
/// The cell called `name` (panics if the file has none: a test names a cell it relies on).
#[allow(dead_code)] // not every test binary that includes the support looks a cell up by name
pub(crate) fn cell(name: &str) -> Cell {
    cells()
        .into_iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no cell {name} in data/cells.json"))
}

pub(crate) fn cells() -> Vec<Cell> {
    let doc: Value = serde_json::from_str(CELLS_JSON).expect("cells.json parses");
    let margin_m = f(&doc["margin_m"]);
    doc["cells"]
        .as_array()
        .expect("cells")
        .iter()
        .map(|c| {
            let obstacles = c["obstacles"]
                .as_array()
                .expect("obstacles")
                .iter()
                .map(|o| {
                    // The anchor's allowed contacts: the checker never tests the base link's
                    // bodies against the scene (no joint moves them), so that is the one touch
                    // link a cell may name; any other would be a contact we do not allow.
                    if let Some(links) = o["touch_links"].as_array() {
                        assert!(
                            links.iter().all(|l| l == "base_link"),
                            "obstacle {}: touch_links {links:?}; only base_link is allowed",
                            o["name"]
                        );
                    }
                    let rotation = if o["quat_wxyz"].is_null() {
                        UnitQuaternion::identity()
                    } else {
                        quat(&o["quat_wxyz"])
                    };
                    SceneObject {
                        id: o["name"].as_str().expect("name").to_owned(),
                        base_from_object: Pose::from_parts(
                            Translation3::from(v3(&o["center"])),
                            rotation,
                        ),
                        shape: ObjectShape::Box {
                            half_extents_m: v3(&o["half_extents"]),
                        },
                    }
                })
                .collect();
            Cell {
                name: c["name"].as_str().expect("name").to_owned(),
                scene: Scene {
                    obstacles,
                    protection_zones: vec![],
                    bounds: cell_bounds(),
                    margin_m,
                },
                start: pose(&c["start_pose"]),
                goal: pose(&c["goal_pose"]),
                start_joints_rad: joints(&c["start_joints"]),
                goal_joints_rad: joints(&c["goal_joints"]),
                reference_tool_path_m: c["reference_tool_path_m"].as_f64(),
            }
        })
        .collect()
}
