//! Scene files: the planning problem an operator writes by hand, in JSON or TOML.
//!
//! A scene file holds the start, goal and via poses of the tool, the obstacles and protection
//! zones (each a box, sphere, cylinder or capsule with an id and a pose), optional workspace
//! bounds, the margin and optional planner settings. Vectors are arrays: positions `[x, y, z]`
//! in metres, quaternions `[w, x, y, z]` (Hamilton). Every pose may say `frame = "world"`;
//! the file's top-level `frame` is the default (BASE when absent).
//!
//! ```toml
//! margin_m = 0.05
//! start = { position_m = [0.45, -0.25, 0.15], orientation = [0, 1, 0, 0] }
//! goal = { position_m = [0.45, 0.25, 0.15], orientation = [0, 1, 0, 0] }
//!
//! [[obstacles]]
//! id = "camera"
//! pose = { position_m = [0.45, 0.0, 0.075] }
//! box = { half_extents = [0.05, 0.05, 0.075] }
//! ```
//!
//! Parsing checks the file's shape (unknown keys, exactly one shape per obstacle) and names the
//! offending entry; the numbers themselves are checked by the server, which names the proto field.

use std::path::Path;

use holoplan_proto::pb;
use serde::Deserialize;

/// Why a scene file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid JSON.
    #[error("{path}: invalid JSON: {message}")]
    Json {
        /// The file.
        path: String,
        /// serde_json's message (with line and column).
        message: String,
    },
    /// The file is not valid TOML.
    #[error("{path}: invalid TOML: {message}")]
    Toml {
        /// The file.
        path: String,
        /// toml's message (with line and column).
        message: String,
    },
    /// An obstacle or zone has no shape or several.
    #[error("{field}: exactly one of box, sphere, cylinder, capsule must be given, found {found}")]
    Shape {
        /// The entry, e.g. `obstacles[2]`.
        field: String,
        /// How many shapes it had.
        found: usize,
    },
    /// A required pose is missing.
    #[error("{field}: is required")]
    Missing {
        /// The missing key.
        field: &'static str,
    },
}

/// The syntax of a scene file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// JSON.
    Json,
    /// TOML.
    Toml,
}

impl Format {
    /// TOML for `*.toml`, JSON otherwise.
    pub fn of_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("toml") => Self::Toml,
            _ => Self::Json,
        }
    }
}

/// A frame name in a file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameSpec {
    /// The robot base (the default).
    #[default]
    Base,
    /// The headset world; needs a calibration.
    World,
}

impl FrameSpec {
    fn to_wire(self) -> pb::Frame {
        match self {
            Self::Base => pb::Frame::Base,
            Self::World => pb::Frame::World,
        }
    }
}

/// A pose in a file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Hamilton quaternion `[w, x, y, z]`; absent means the identity.
    pub orientation: Option<[f64; 4]>,
    /// The frame; absent means the file's default frame.
    pub frame: Option<FrameSpec>,
}

impl PoseSpec {
    /// The wire pose, with `default_frame` when the pose names none.
    pub fn to_wire(&self, default_frame: FrameSpec) -> pb::Pose {
        let [x, y, z] = self.position_m;
        pb::Pose {
            position_m: Some(pb::Vector3 { x, y, z }),
            orientation: self
                .orientation
                .map(|[w, x, y, z]| pb::Quaternion { w, x, y, z }),
            frame: self.frame.unwrap_or(default_frame).to_wire() as i32,
        }
    }
}

/// A box given by its half extents.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Half extents along local x, y, z, metres.
    pub half_extents: [f64; 3],
}

/// A sphere.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    /// Radius, metres.
    pub radius_m: f64,
}

/// A cylinder or capsule along local z.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoundSpec {
    /// Radius, metres.
    pub radius_m: f64,
    /// Half of the height (cylinder) or segment length (capsule), metres.
    pub half_height_m: f64,
}

/// An obstacle or a protection zone in a file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeEntry {
    /// The client's id.
    pub id: String,
    /// Where the shape's local frame is; absent means the origin of the default frame.
    pub pose: Option<PoseSpec>,
    /// A box.
    #[serde(rename = "box")]
    pub box_: Option<BoxSpec>,
    /// A sphere.
    pub sphere: Option<SphereSpec>,
    /// A cylinder.
    pub cylinder: Option<RoundSpec>,
    /// A capsule.
    pub capsule: Option<RoundSpec>,
}

/// The shape of a wire obstacle or zone (their oneofs have the same cases).
enum Shape {
    Box(pb::Box),
    Sphere(pb::Sphere),
    Cylinder(pb::Cylinder),
    Capsule(pb::Capsule),
}

impl ShapeEntry {
    fn shape(&self, field: impl FnOnce() -> String) -> Result<Shape, SceneError> {
        let found = usize::from(self.box_.is_some())
            + usize::from(self.sphere.is_some())
            + usize::from(self.cylinder.is_some())
            + usize::from(self.capsule.is_some());
        if found != 1 {
            return Err(SceneError::Shape {
                field: field(),
                found,
            });
        }
        let shape = if let Some(b) = &self.box_ {
            let [x, y, z] = b.half_extents;
            Shape::Box(pb::Box {
                half_extents: Some(pb::Vector3 { x, y, z }),
            })
        } else if let Some(s) = &self.sphere {
            Shape::Sphere(pb::Sphere {
                radius_m: s.radius_m,
            })
        } else if let Some(c) = &self.cylinder {
            Shape::Cylinder(pb::Cylinder {
                radius_m: c.radius_m,
                half_height_m: c.half_height_m,
            })
        } else if let Some(c) = &self.capsule {
            Shape::Capsule(pb::Capsule {
                radius_m: c.radius_m,
                half_height_m: c.half_height_m,
            })
        } else {
            return Err(SceneError::Shape {
                field: field(),
                found: 0,
            });
        };
        Ok(shape)
    }

    fn pose(&self, default_frame: FrameSpec) -> pb::Pose {
        self.pose.clone().unwrap_or_default().to_wire(default_frame)
    }
}

/// Workspace bounds in a file (BASE frame).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsSpec {
    /// Low corner, metres.
    pub low_m: [f64; 3],
    /// High corner, metres.
    pub high_m: [f64; 3],
}

/// Planner settings in a file; command-line flags override them. Absent or 0 means the server's
/// default.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSettings {
    /// Number of candidates.
    pub candidates: Option<u32>,
    /// RRT* iterations per candidate.
    pub iterations: Option<u32>,
    /// Seed.
    pub seed: Option<u64>,
    /// Waypoints per smoothed path.
    pub samples_per_path: Option<u32>,
    /// Duration of each path, seconds.
    pub duration_s: Option<f64>,
    /// RRT* steering step, metres.
    pub step_m: Option<f64>,
    /// Probability of sampling the goal.
    pub goal_bias: Option<f64>,
    /// Tool speed limit, m/s.
    pub max_tool_speed_m_s: Option<f64>,
    /// Deprecated and ignored by the server (the arm steers the search); still passed on.
    pub tool_clearance_m: Option<f64>,
    /// Anytime planning: plan for at most this many milliseconds (1 to 10,000).
    pub time_budget_ms: Option<u32>,
}

/// A whole scene file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// The default frame of the file's poses.
    #[serde(default)]
    pub frame: FrameSpec,
    /// The tool's start pose (required to plan).
    pub start: Option<PoseSpec>,
    /// The tool's goal pose (required to plan).
    pub goal: Option<PoseSpec>,
    /// Via poses, in order.
    #[serde(default)]
    pub vias: Vec<PoseSpec>,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<ShapeEntry>,
    /// Protection zones.
    #[serde(default)]
    pub protection_zones: Vec<ShapeEntry>,
    /// Workspace bounds; absent means the server's default.
    pub bounds: Option<BoundsSpec>,
    /// Safety margin, metres; absent means the server's default.
    pub margin_m: Option<f64>,
    /// Planner settings.
    #[serde(default)]
    pub plan: PlanSettings,
}

impl SceneFile {
    /// Reads and parses `path` (TOML for `*.toml`, JSON otherwise).
    pub fn read(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, Format::of_path(path), &path.display().to_string())
    }

    /// Parses `text`; `origin` names it in errors.
    pub fn parse(text: &str, format: Format, origin: &str) -> Result<Self, SceneError> {
        match format {
            Format::Json => serde_json::from_str(text).map_err(|e| SceneError::Json {
                path: origin.to_owned(),
                message: e.to_string(),
            }),
            Format::Toml => toml::from_str(text).map_err(|e| SceneError::Toml {
                path: origin.to_owned(),
                message: e.to_string().trim_end().to_owned(),
            }),
        }
    }

    /// The wire scene.
    pub fn to_scene(&self) -> Result<pb::Scene, SceneError> {
        let mut obstacles = Vec::with_capacity(self.obstacles.len());
        for (i, entry) in self.obstacles.iter().enumerate() {
            let shape = match entry.shape(|| format!("obstacles[{i}]"))? {
                Shape::Box(b) => pb::obstacle::Shape::Box(b),
                Shape::Sphere(s) => pb::obstacle::Shape::Sphere(s),
                Shape::Cylinder(c) => pb::obstacle::Shape::Cylinder(c),
                Shape::Capsule(c) => pb::obstacle::Shape::Capsule(c),
            };
            obstacles.push(pb::Obstacle {
                id: entry.id.clone(),
                pose: Some(entry.pose(self.frame)),
                shape: Some(shape),
            });
        }
        let mut protection_zones = Vec::with_capacity(self.protection_zones.len());
        for (i, entry) in self.protection_zones.iter().enumerate() {
            let shape = match entry.shape(|| format!("protection_zones[{i}]"))? {
                Shape::Box(b) => pb::protection_zone::Shape::Box(b),
                Shape::Sphere(s) => pb::protection_zone::Shape::Sphere(s),
                Shape::Cylinder(c) => pb::protection_zone::Shape::Cylinder(c),
                Shape::Capsule(c) => pb::protection_zone::Shape::Capsule(c),
            };
            protection_zones.push(pb::ProtectionZone {
                id: entry.id.clone(),
                pose: Some(entry.pose(self.frame)),
                shape: Some(shape),
            });
        }
        let bounds = self.bounds.as_ref().map(|b| {
            let v = |[x, y, z]: [f64; 3]| pb::Vector3 { x, y, z };
            pb::Bounds {
                low_m: Some(v(b.low_m)),
                high_m: Some(v(b.high_m)),
            }
        });
        Ok(pb::Scene {
            obstacles,
            protection_zones,
            bounds,
            margin_m: self.margin_m,
        })
    }

    /// A PlanCandidates request for `session_id` from this file (scene included); flags are
    /// applied on top by the caller.
    pub fn to_plan_request(
        &self,
        session_id: &str,
    ) -> Result<pb::PlanCandidatesRequest, SceneError> {
        let start = self
            .start
            .as_ref()
            .ok_or(SceneError::Missing { field: "start" })?;
        let goal = self
            .goal
            .as_ref()
            .ok_or(SceneError::Missing { field: "goal" })?;
        let p = &self.plan;
        Ok(pb::PlanCandidatesRequest {
            session_id: session_id.to_owned(),
            start: Some(start.to_wire(self.frame)),
            goal: Some(goal.to_wire(self.frame)),
            vias: self.vias.iter().map(|v| v.to_wire(self.frame)).collect(),
            scene: Some(self.to_scene()?),
            candidates: p.candidates.unwrap_or(0),
            iterations: p.iterations.unwrap_or(0),
            iterations_per_candidate: Vec::new(),
            seed: p.seed,
            samples_per_path: p.samples_per_path.unwrap_or(0),
            duration_s: p.duration_s.unwrap_or(0.0),
            step_m: p.step_m.unwrap_or(0.0),
            goal_bias: p.goal_bias,
            max_tool_speed_m_s: p.max_tool_speed_m_s.unwrap_or(0.0),
            replacement_tries_per_candidate: Vec::new(),
            tool_clearance_m: p.tool_clearance_m,
            // The server plans from the arm's measured joints.
            start_joints_rad: Vec::new(),
            include_joints: false,
            time_budget_ms: p.time_budget_ms,
            output_frame: pb::Frame::Base as i32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOML_SCENE: &str = r#"
frame = "world"
margin_m = 0.03
start = { position_m = [0.45, -0.25, 0.15], orientation = [0, 1, 0, 0] }
goal = { position_m = [0.45, 0.25, 0.15], frame = "base" }
vias = [{ position_m = [0.45, 0.0, 0.4] }]

[[obstacles]]
id = "camera"
pose = { position_m = [0.45, 0.0, 0.075] }
box = { half_extents = [0.05, 0.05, 0.075] }

[[obstacles]]
id = "ball"
sphere = { radius_m = 0.1 }

[[obstacles]]
id = "pipe"
cylinder = { radius_m = 0.02, half_height_m = 0.3 }

[[protection_zones]]
id = "operator"
pose = { position_m = [-0.5, 0.0, 0.5], frame = "base" }
capsule = { radius_m = 0.3, half_height_m = 0.5 }

[bounds]
low_m = [-1, -1, 0]
high_m = [1, 1, 1.2]

[plan]
candidates = 6
seed = 0
"#;

    #[test]
    fn toml_scene_maps_to_the_wire_request() {
        let file = SceneFile::parse(TOML_SCENE, Format::Toml, "t.toml").unwrap();
        let req = file.to_plan_request("s1").unwrap();
        assert_eq!(req.session_id, "s1");
        let start = req.start.unwrap();
        assert_eq!(start.frame, pb::Frame::World as i32, "file default frame");
        assert_eq!(
            start.orientation,
            Some(pb::Quaternion {
                w: 0.0,
                x: 1.0,
                y: 0.0,
                z: 0.0
            })
        );
        let goal = req.goal.unwrap();
        assert_eq!(goal.frame, pb::Frame::Base as i32, "pose's own frame wins");
        assert_eq!(goal.orientation, None);
        assert_eq!(req.vias.len(), 1);
        assert_eq!(req.candidates, 6);
        assert_eq!(req.seed, Some(0), "0 is a seed, not absent");
        assert_eq!(req.iterations, 0);
        let scene = req.scene.unwrap();
        assert_eq!(scene.margin_m, Some(0.03));
        assert_eq!(scene.obstacles.len(), 3);
        let camera = &scene.obstacles[0];
        assert_eq!(camera.id, "camera");
        assert_eq!(
            camera.shape,
            Some(pb::obstacle::Shape::Box(pb::Box {
                half_extents: Some(pb::Vector3 {
                    x: 0.05,
                    y: 0.05,
                    z: 0.075
                })
            }))
        );
        assert_eq!(
            camera.pose.as_ref().unwrap().position_m,
            Some(pb::Vector3 {
                x: 0.45,
                y: 0.0,
                z: 0.075
            })
        );
        // No pose: the origin of the file's default frame.
        let ball = &scene.obstacles[1];
        assert_eq!(ball.pose.as_ref().unwrap().frame, pb::Frame::World as i32);
        assert!(matches!(
            scene.obstacles[2].shape,
            Some(pb::obstacle::Shape::Cylinder(pb::Cylinder { radius_m, half_height_m }))
                if radius_m == 0.02 && half_height_m == 0.3
        ));
        let zone = &scene.protection_zones[0];
        assert_eq!(zone.pose.as_ref().unwrap().frame, pb::Frame::Base as i32);
        assert!(matches!(
            zone.shape,
            Some(pb::protection_zone::Shape::Capsule(_))
        ));
        let bounds = scene.bounds.unwrap();
        assert_eq!(bounds.high_m.unwrap().z, 1.2);
    }

    #[test]
    fn json_and_toml_give_the_same_scene() {
        let json = r#"{
            "frame": "world",
            "margin_m": 0.03,
            "start": {"position_m": [0.45, -0.25, 0.15], "orientation": [0, 1, 0, 0]},
            "goal": {"position_m": [0.45, 0.25, 0.15], "frame": "base"},
            "vias": [{"position_m": [0.45, 0.0, 0.4]}],
            "obstacles": [
                {"id": "camera", "pose": {"position_m": [0.45, 0.0, 0.075]},
                 "box": {"half_extents": [0.05, 0.05, 0.075]}},
                {"id": "ball", "sphere": {"radius_m": 0.1}},
                {"id": "pipe", "cylinder": {"radius_m": 0.02, "half_height_m": 0.3}}
            ],
            "protection_zones": [
                {"id": "operator", "pose": {"position_m": [-0.5, 0.0, 0.5], "frame": "base"},
                 "capsule": {"radius_m": 0.3, "half_height_m": 0.5}}
            ],
            "bounds": {"low_m": [-1, -1, 0], "high_m": [1, 1, 1.2]},
            "plan": {"candidates": 6, "seed": 0}
        }"#;
        let a = SceneFile::parse(json, Format::Json, "j.json").unwrap();
        let b = SceneFile::parse(TOML_SCENE, Format::Toml, "t.toml").unwrap();
        assert_eq!(a, b);
        assert_eq!(
            a.to_plan_request("s").unwrap(),
            b.to_plan_request("s").unwrap()
        );
    }

    #[test]
    fn an_obstacle_needs_exactly_one_shape() {
        let none = r#"{"obstacles": [{"id": "a", "sphere": {"radius_m": 1}}, {"id": "b"}]}"#;
        let err = SceneFile::parse(none, Format::Json, "x")
            .unwrap()
            .to_scene()
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "obstacles[1]: exactly one of box, sphere, cylinder, capsule must be given, found 0"
        );
        let two = r#"{"protection_zones": [{"id": "z", "sphere": {"radius_m": 1},
                      "box": {"half_extents": [1, 1, 1]}}]}"#;
        let err = SceneFile::parse(two, Format::Json, "x")
            .unwrap()
            .to_scene()
            .unwrap_err();
        assert!(
            matches!(err, SceneError::Shape { ref field, found: 2 } if field == "protection_zones[0]")
        );
    }

    #[test]
    fn typos_and_bad_syntax_are_refused_with_the_place() {
        let err = SceneFile::parse(r#"{"margn_m": 0.1}"#, Format::Json, "s.json").unwrap_err();
        let text = err.to_string();
        assert!(
            text.starts_with("s.json: invalid JSON: unknown field `margn_m`"),
            "{text}"
        );
        let err = SceneFile::parse("[[obstacles]]\nid = 3\n", Format::Toml, "s.toml").unwrap_err();
        let text = err.to_string();
        assert!(text.starts_with("s.toml: invalid TOML"), "{text}");
        assert!(text.contains("line 2"), "{text}");
        let err = SceneFile::parse(
            r#"{"start": {"position_m": [1, 2]}}"#,
            Format::Json,
            "s.json",
        )
        .unwrap_err();
        assert!(matches!(err, SceneError::Json { .. }));
    }

    #[test]
    fn planning_needs_start_and_goal() {
        let file =
            SceneFile::parse(r#"{"goal": {"position_m": [0, 0, 0]}}"#, Format::Json, "x").unwrap();
        assert_eq!(
            file.to_plan_request("s").unwrap_err().to_string(),
            "start: is required"
        );
    }

    #[test]
    fn format_follows_the_extension() {
        assert_eq!(Format::of_path(Path::new("a/scene.TOML")), Format::Toml);
        assert_eq!(Format::of_path(Path::new("scene.json")), Format::Json);
        assert_eq!(Format::of_path(Path::new("scene")), Format::Json);
    }
}
