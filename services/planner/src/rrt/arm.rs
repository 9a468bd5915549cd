//! Arm steering for the tool-point RRT*: every tree vertex carries a joint configuration of the
//! arm, and an edge is in the tree only if the arm can follow it.
//!
//! Contract:
//! - The root carries the leg's start joints. A new vertex's joints come from its parent's: the
//!   tool segment is cut into pieces of at most [`ArmSteerSpec::piece_m`]; each piece end is
//!   solved by a warm-started IK from the previous piece's joints (no random restarts: a
//!   restart lands on another branch, a jump the arm cannot follow), moved along the arm's
//!   self-motion where it is near an obstacle ([`crate::posture`], as path IK does), and must
//!   converge within
//!   the path-IK tolerances, turn no joint more than [`ArmSteerSpec::max_joint_step_rad`], and
//!   leave the whole arm, the gripper and self pairs clear along the joint-space chord from the
//!   previous piece ([`ArmChecker::check_strict`] at the end, then
//!   [`ArmChecker::check_path_to_checked_end`]: obstacles by the scene's margin, protection
//!   zones and self pairs by 0). A failure rejects the edge, so arm collisions and IK failures
//!   change where the tree grows, not only what it keeps. An edge with a piece end that
//!   [`ReachBound`] excludes is rejected before any solve: that solve could not converge, so
//!   the verdict is the same, without the solver's whole budget spent to find it. So is one
//!   with a piece end at which the gripper's bodies, placed by the target pose alone, touch
//!   something by more than the IK tolerances can move them ([`ArmChecker::tool_contact`]):
//!   the end check of any configuration reaching that pose fails.
//! - Orientation law during the search: a vertex reached at cost-to-come `c` with `d` left to
//!   the goal gets `slerp(start, goal, c / (c + d))` (shortest arc); the goal gets the goal's
//!   orientation; the pieces of an edge SLERP between its ends' orientations. This approximates
//!   the final path's law (SLERP by the arc-length fraction of the leg, [`crate::smoothing`]);
//!   the final timed path is assessed again with its own orientations, so the tree is a
//!   witness that a whole-arm motion exists near the tool path, not the judge.
//! - Rewiring keeps a vertex's joints: the edge from its new parent must arrive within
//!   [`ArmSteerSpec::rewire_tolerance_rad`] of them, except at a vertex with no children (the
//!   goal, a leaf), which takes the new joints.
//! - No allocation per edge: all buffers are sized at construction.

use crate::collision::{ArmChecker, MIN_ADVANCE_CLEARANCE_M};
use crate::ik::{IkMethod, IkOptions, IkSolver};
use crate::math::{Point, Pose, Real, nearest_turn, pose_from_parts};
use crate::model::RobotModel;
use crate::path_ik::PathIkOptions;
use crate::posture::{Posture, PostureOptions};
use crate::reach::ReachBound;
use crate::scene::PreparedScene;
use crate::smoothing::slerp_shortest;
use nalgebra::UnitQuaternion;

/// Longest tool-point piece (m) between IK solves along an edge. 4 cm keeps the warm start
/// on its branch; the final path is re-solved densely and assessed, so the tree's chords only
/// have to be close to it.
pub const DEFAULT_PIECE_M: Real = 0.04;
/// Largest joint change (rad) over one piece: beyond it the solve jumped branch.
pub const DEFAULT_MAX_JOINT_STEP_RAD: Real = 0.35;
/// How far (rad, any joint) a rewired vertex's joints may be from the new edge's arrival.
pub const DEFAULT_REWIRE_TOLERANCE_RAD: Real = 0.05;
/// Allowance (m) for the distances' own error (parry's GJK is accurate to about 1e-8 m) when
/// a tool contact at a target pose stands for the end check of a configuration reaching it.
const TOOL_CONTACT_SLACK_M: Real = 1e-7;

/// What the arm steering of one leg needs.
#[derive(Debug, Clone)]
pub struct ArmSteerSpec<'s> {
    /// The robot.
    pub model: &'s RobotModel,
    /// The scene the arm must clear (plain margin).
    pub scene: &'s PreparedScene,
    /// IK tolerances, method, weights and the warm-start iteration budget (path IK's).
    pub options: PathIkOptions,
    /// The leg's start joints (rad).
    pub start_rad: Vec<Real>,
    /// The leg's start and goal tool orientations.
    pub start_orientation: UnitQuaternion<Real>,
    /// See `start_orientation`.
    pub goal_orientation: UnitQuaternion<Real>,
    /// See [`DEFAULT_PIECE_M`].
    pub piece_m: Real,
    /// See [`DEFAULT_MAX_JOINT_STEP_RAD`].
    pub max_joint_step_rad: Real,
    /// See [`DEFAULT_REWIRE_TOLERANCE_RAD`].
    pub rewire_tolerance_rad: Real,
}

impl<'s> ArmSteerSpec<'s> {
    /// A spec with the default piece length and tolerances.
    pub fn new(
        model: &'s RobotModel,
        scene: &'s PreparedScene,
        options: PathIkOptions,
        start_rad: Vec<Real>,
        start_orientation: UnitQuaternion<Real>,
        goal_orientation: UnitQuaternion<Real>,
    ) -> Self {
        ArmSteerSpec {
            model,
            scene,
            options,
            start_rad,
            start_orientation,
            goal_orientation,
            piece_m: DEFAULT_PIECE_M,
            max_joint_step_rad: DEFAULT_MAX_JOINT_STEP_RAD,
            rewire_tolerance_rad: DEFAULT_REWIRE_TOLERANCE_RAD,
        }
    }
}

/// Counters of the arm's edge checks (for benchmarks and reports).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ArmSteerStats {
    /// Edges checked.
    pub edges: u64,
    /// Edges rejected.
    pub rejected: u64,
    /// IK solves run.
    pub solves: u64,
    /// Edges rejected because a piece's IK did not converge.
    pub unconverged: u64,
    /// Edges rejected before any solve because a piece's end is beyond the arm's reach
    /// ([`ReachBound`]).
    pub out_of_reach: u64,
    /// Edges rejected before any solve because the tool's bodies touch something at a piece's
    /// end ([`ArmChecker::tool_contact`]).
    pub tool_contacts: u64,
    /// Edges rejected because a piece turned a joint too far (a branch jump).
    pub jumps: u64,
    /// Edges rejected because the arm touched something.
    pub contacts: u64,
    /// Arm configurations placed and checked against the scene and itself.
    pub configurations: u64,
}

/// The arm state of one tree (see the module contract).
#[derive(Debug, Clone)]
pub struct ArmSteer<'s> {
    scene: &'s PreparedScene,
    solver: IkSolver<'s>,
    checker: ArmChecker<'s>,
    posture: Posture<'s>,
    reach: Option<ReachBound>,
    position_tolerance_m: Real,
    orientation_tolerance_rad: Real,
    /// The floor of [`ArmChecker::tool_contact`] at which a piece end's tool contact means
    /// its end check fails (see [`TOOL_CONTACT_SLACK_M`]).
    tool_floor_m: Real,
    continuous: Vec<bool>,
    dof: usize,
    start_orientation: UnitQuaternion<Real>,
    goal_orientation: UnitQuaternion<Real>,
    piece_m: Real,
    max_joint_step_rad: Real,
    rewire_tolerance_rad: Real,
    /// Joints of vertex `v` at `joints[v * dof..(v + 1) * dof]`.
    joints: Vec<Real>,
    orientation: Vec<UnitQuaternion<Real>>,
    /// The joints the last successful [`Self::edge`] arrived at.
    arrival: Vec<Real>,
    chord: Vec<Vec<Real>>,
    stats: ArmSteerStats,
}

/// The options of a warm-started solve (path IK's: no restarts, its warm iteration budget).
fn warm_options(options: &PathIkOptions) -> IkOptions {
    IkOptions {
        max_iterations: options.warm_iterations.max(1),
        max_restarts: 0,
        method: IkMethod::Lm,
        seed_rad: None,
        ..options.ik.clone()
    }
}

impl<'s> ArmSteer<'s> {
    /// Steering for a tree of at most `capacity` vertices; `None` if the spec's options are
    /// invalid or its start joints have the wrong length.
    pub fn new(spec: ArmSteerSpec<'s>, capacity: usize) -> Option<Self> {
        let dof = spec.model.dof();
        if spec.start_rad.len() != dof {
            return None;
        }
        let solver = IkSolver::new(spec.model, warm_options(&spec.options)).ok()?;
        let mut checker = ArmChecker::new(spec.model);
        checker.set_report_clearance(false);
        let tool_floor_m = MIN_ADVANCE_CLEARANCE_M
            - (spec.options.ik.position_tolerance_m
                + spec.options.ik.orientation_tolerance_rad * checker.tool_reach_m()
                + TOOL_CONTACT_SLACK_M);
        let posture = Posture::new(
            spec.model,
            &spec.options.ik,
            spec.options.warm_iterations,
            PostureOptions::default(),
        )
        .ok()?;
        let mut steer = ArmSteer {
            scene: spec.scene,
            solver,
            checker,
            posture,
            reach: ReachBound::new(spec.model),
            position_tolerance_m: spec.options.ik.position_tolerance_m,
            orientation_tolerance_rad: spec.options.ik.orientation_tolerance_rad,
            tool_floor_m,
            continuous: spec
                .model
                .joints()
                .iter()
                .map(|j| j.is_continuous())
                .collect(),
            dof,
            start_orientation: spec.start_orientation,
            goal_orientation: spec.goal_orientation,
            piece_m: spec.piece_m.max(1e-4),
            max_joint_step_rad: spec.max_joint_step_rad,
            rewire_tolerance_rad: spec.rewire_tolerance_rad,
            joints: Vec::with_capacity(capacity * dof),
            orientation: Vec::with_capacity(capacity),
            arrival: vec![0.0; dof],
            chord: vec![vec![0.0; dof], vec![0.0; dof]],
            stats: ArmSteerStats::default(),
        };
        steer.joints.extend_from_slice(&spec.start_rad);
        steer.orientation.push(spec.start_orientation);
        Some(steer)
    }

    /// Whether the arm at the root (the leg's start) is clear.
    pub fn root_clear(&mut self) -> bool {
        let q = &self.joints[..self.dof];
        self.checker.check(self.scene, q).is_none()
    }

    /// The orientation law for a vertex at cost-to-come `cost_m` with `to_goal_m` left.
    pub fn orientation_at(&self, cost_m: Real, to_goal_m: Real) -> UnitQuaternion<Real> {
        let total = cost_m + to_goal_m;
        let f = if total > 0.0 { cost_m / total } else { 1.0 };
        slerp_shortest(&self.start_orientation, &self.goal_orientation, f)
    }

    /// The goal's orientation.
    pub fn goal_orientation(&self) -> UnitQuaternion<Real> {
        self.goal_orientation
    }

    /// The joints of vertex `v`.
    pub fn joints(&self, v: u32) -> &[Real] {
        let v = v as usize;
        &self.joints[v * self.dof..(v + 1) * self.dof]
    }

    /// The counters so far.
    pub fn stats(&self) -> ArmSteerStats {
        self.stats
    }

    /// Whether the arm can follow the tool segment from vertex `from` (at `from_m`) to `to_m`
    /// arriving with orientation `to_orientation`; on success [`Self::arrival`] holds the joints.
    pub fn edge(
        &mut self,
        from: u32,
        from_m: &Point,
        to_m: &Point,
        to_orientation: &UnitQuaternion<Real>,
    ) -> bool {
        self.stats.edges += 1;
        let ok = self.follow(from, from_m, to_m, to_orientation);
        if !ok {
            self.stats.rejected += 1;
        }
        ok
    }

    fn follow(
        &mut self,
        from: u32,
        from_m: &Point,
        to_m: &Point,
        to_orientation: &UnitQuaternion<Real>,
    ) -> bool {
        let dof = self.dof;
        let f = from as usize;
        let from_orientation = self.orientation[f];
        self.chord[0].copy_from_slice(&self.joints[f * dof..(f + 1) * dof]);
        let length = (to_m - from_m).norm();
        let pieces = ((length / self.piece_m).ceil() as usize).max(1);
        let piece_target = |i: usize| {
            let t = i as Real / pieces as Real;
            let p = from_m + (to_m - from_m) * t;
            let r = slerp_shortest(&from_orientation, to_orientation, t);
            pose_from_parts(p.coords, r)
        };
        // A piece end beyond the arm's reach fails its solve whatever the warm start, after
        // the solver's whole budget; one where the gripper touches something fails its end
        // check, whatever joints reach it. Both verdicts need no joints: refuse the edge
        // before solving any piece.
        if let Some(reach) = &self.reach {
            let beyond = (1..=pieces).any(|i| {
                reach.excludes(
                    &piece_target(i),
                    self.position_tolerance_m,
                    self.orientation_tolerance_rad,
                )
            });
            if beyond {
                self.stats.out_of_reach += 1;
                return false;
            }
        }
        if (1..=pieces).any(|i| {
            self.checker
                .tool_contact(self.scene, &piece_target(i), self.tool_floor_m)
                .is_some()
        }) {
            self.stats.tool_contacts += 1;
            return false;
        }
        for i in 1..=pieces {
            let target: Pose = piece_target(i);
            self.stats.solves += 1;
            let out = self.solver.solve_raw(&target, &self.chord[0], 0, 0);
            if !out.converged {
                self.stats.unconverged += 1;
                return false;
            }
            let solved = self.solver.last_rad();
            let (prev, next) = self.chord.split_at_mut(1);
            for (j, (&solved_j, out)) in solved.iter().zip(next[0].iter_mut()).enumerate() {
                let prev_j = prev[0][j];
                *out = if self.continuous[j] {
                    nearest_turn(solved_j, prev_j)
                } else {
                    solved_j
                };
            }
            // As path IK does: near an obstacle, the elbow moves along the self-motion.
            let far = self.posture.clear(self.scene, &target, &mut next[0]).far;
            let worst = prev[0]
                .iter()
                .zip(&next[0])
                .map(|(a, b)| (b - a).abs())
                .fold(0.0, Real::max);
            if worst > self.max_joint_step_rad {
                self.stats.jumps += 1;
                return false;
            }
            // The piece's end alone first: most rejected pieces end in contact, and one
            // placement finds that where the advancement along the chord takes many. Held to
            // the path check's floor, the end need not be placed again by the advancement.
            // Posture's own check already found an end far from everything clear by more
            // than that floor, so only an end near something is checked again.
            if !far {
                self.stats.configurations += 1;
                if self.checker.check_strict(self.scene, &next[0]).is_some() {
                    self.stats.contacts += 1;
                    return false;
                }
            }
            let check = self
                .checker
                .check_path_to_checked_end(self.scene, &self.chord);
            self.stats.configurations += check.configurations_checked as u64;
            if check.first_contact.is_some() {
                self.stats.contacts += 1;
                return false;
            }
            let (a, b) = self.chord.split_at_mut(1);
            a[0].copy_from_slice(&b[0]);
        }
        self.arrival.copy_from_slice(&self.chord[0]);
        true
    }

    /// The joints the last successful edge arrived at.
    pub fn arrival(&self) -> &[Real] {
        &self.arrival
    }

    /// Appends a vertex with the last arrival's joints and `orientation`.
    pub fn push(&mut self, orientation: UnitQuaternion<Real>) {
        self.joints.extend_from_slice(&self.arrival);
        self.orientation.push(orientation);
    }

    /// Appends a vertex with `joints` (an edge already checked elsewhere, the tree's own) and
    /// `orientation`; they also become the arrival.
    pub fn push_joints(&mut self, joints: &[Real], orientation: UnitQuaternion<Real>) {
        self.arrival.copy_from_slice(joints);
        self.push(orientation);
    }

    /// Whether vertex `to` (at `to_m`) can hang from `from` (at `from_m`): the edge is
    /// followable and arrives at `to`'s joints (within the rewire tolerance) or `to` has no
    /// children (`leaf`), whose joints then become the arrival's.
    pub fn rewire(&mut self, from: u32, from_m: &Point, to: u32, to_m: &Point, leaf: bool) -> bool {
        let orientation = self.orientation[to as usize];
        if !self.edge(from, from_m, to_m, &orientation) {
            return false;
        }
        let dof = self.dof;
        let t = to as usize;
        let current = &mut self.joints[t * dof..(t + 1) * dof];
        if leaf {
            current.copy_from_slice(&self.arrival);
            return true;
        }
        current
            .iter()
            .zip(&self.arrival)
            .all(|(a, b)| (a - b).abs() <= self.rewire_tolerance_rad)
    }
}

/// The arm steering of a chain of legs (start, vias..., goal).
#[derive(Debug, Clone)]
pub struct LegsArmSpec<'s> {
    /// The robot.
    pub model: &'s RobotModel,
    /// The scene the arm must clear (plain margin).
    pub scene: &'s PreparedScene,
    /// Path IK's options.
    pub options: PathIkOptions,
    /// The joints the arm starts from (rad).
    pub start_rad: Vec<Real>,
    /// The tool orientation at each waypoint (start, vias, goal).
    pub orientations: Vec<UnitQuaternion<Real>>,
}

impl<'s> LegsArmSpec<'s> {
    /// The spec of leg `leg` (waypoints `leg` -> `leg + 1`, the first at `via_m`). Leg 0
    /// starts from the start pose solved warm from the start joints; a later leg from an IK solution at its via (warm from the start joints, then the
    /// options' restarts on the seed `leg`): the final path is solved again from the start
    /// joints and assessed, so a via's root only has to be a configuration the arm can stand in.
    /// `None` when the via has no converged solution (the leg then plans for the tool point
    /// alone and the assessment reports the failure).
    pub fn leg(&self, leg: usize, via_m: &Point) -> Option<ArmSteerSpec<'s>> {
        let (from, to) = (self.orientations.get(leg)?, self.orientations.get(leg + 1)?);
        let start_rad = if leg == 0 {
            // The root is the start pose solved warm from the start joints, as the path IK's
            // first sample is: the same joints when they already reach it.
            let mut solver = IkSolver::new(self.model, warm_options(&self.options)).ok()?;
            let target = pose_from_parts(via_m.coords, *from);
            if !solver.solve_raw(&target, &self.start_rad, 0, 0).converged {
                return None;
            }
            let mut q = solver.last_rad().to_vec();
            for ((v, j), prev) in q.iter_mut().zip(self.model.joints()).zip(&self.start_rad) {
                if j.is_continuous() {
                    *v = nearest_turn(*v, *prev);
                }
            }
            q
        } else {
            let mut solver = IkSolver::new(
                self.model,
                IkOptions {
                    seed_rad: None,
                    ..self.options.ik.clone()
                },
            )
            .ok()?;
            let target = pose_from_parts(via_m.coords, *from);
            let out = solver.solve_raw(
                &target,
                &self.start_rad,
                leg as u64,
                self.options.ik.max_restarts,
            );
            if !out.converged {
                return None;
            }
            solver.last_rad().to_vec()
        };
        Some(ArmSteerSpec::new(
            self.model,
            self.scene,
            self.options.clone(),
            start_rad,
            *from,
            *to,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Bounds, ObjectShape, Scene, SceneObject};

    fn open_scene() -> PreparedScene {
        PreparedScene::new_unchecked(&Scene {
            obstacles: vec![],
            protection_zones: vec![],
            bounds: Bounds {
                low_m: Point::new(-1.5, -1.5, -0.5),
                high_m: Point::new(1.5, 1.5, 1.5),
            },
            margin_m: 0.02,
        })
    }

    fn steer<'s>(model: &'s RobotModel, scene: &'s PreparedScene) -> (ArmSteer<'s>, Point) {
        let home = model.home_rad().to_vec();
        let tool = model.tool_pose(&home);
        let spec = ArmSteerSpec::new(
            model,
            scene,
            PathIkOptions::default(),
            home,
            tool.rotation,
            tool.rotation,
        );
        (
            ArmSteer::new(spec, 16).expect("valid spec"),
            Point::from(tool.translation.vector),
        )
    }

    #[test]
    fn a_short_free_move_is_followed_and_arrives_at_the_target() {
        let model = RobotModel::gen3_robotiq_2f85();
        let scene = open_scene();
        let (mut s, start) = steer(&model, &scene);
        assert!(s.root_clear());
        let to = start + crate::math::Vec3::new(0.0, 0.05, -0.05);
        let r = s.goal_orientation();
        assert!(s.edge(0, &start, &to, &r));
        let reached = model.tool_pose(s.arrival());
        assert!((Point::from(reached.translation.vector) - to).norm() < 1e-4);
        s.push(r);
        assert_eq!(s.joints(1), s.arrival());
        assert!(s.stats().solves >= 2, "a 7 cm move is cut into 4 cm pieces");
    }

    #[test]
    fn an_obstacle_on_the_forearm_rejects_an_edge_the_tool_point_clears() {
        let model = RobotModel::gen3_robotiq_2f85();
        let open = open_scene();
        let (mut free, start) = steer(&model, &open);
        let to = start + crate::math::Vec3::new(0.0, 0.05, 0.0);
        let r = free.goal_orientation();
        assert!(free.edge(0, &start, &to, &r));
        // A box around the elbow of the configuration reached: the tool point is far from it.
        let frames = model.link_frames(free.arrival());
        let elbow = frames[frames.len() / 2].translation.vector;
        assert!(
            (Point::from(elbow) - to).norm() > 0.2,
            "the box is off the tool path"
        );
        let blocked = PreparedScene::new_unchecked(&Scene {
            obstacles: vec![SceneObject {
                id: "post".into(),
                base_from_object: Pose::translation(elbow.x, elbow.y, elbow.z),
                shape: ObjectShape::Box {
                    half_extents_m: crate::math::Vec3::new(0.08, 0.08, 0.08),
                },
            }],
            ..Scene {
                obstacles: vec![],
                protection_zones: vec![],
                bounds: Bounds {
                    low_m: Point::new(-1.5, -1.5, -0.5),
                    high_m: Point::new(1.5, 1.5, 1.5),
                },
                margin_m: 0.02,
            }
        });
        let (mut s, _) = steer(&model, &blocked);
        assert!(!s.edge(0, &start, &to, &r));
        assert_eq!(s.stats().rejected, 1);
    }
}
