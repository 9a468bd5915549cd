//! Posture: the self-motion of an arm with one redundant joint, used to move the arm away from
//! obstacles without moving the tool.
//!
//! Contract:
//! - [`Posture::null_direction`]: for an arm of exactly 7 joints, the unit joint-space direction
//!   along which the tool pose does not change to first order (the null space of the 6 x 7
//!   geometric Jacobian, by cofactors: `n_k = (-1)^k det(J without column k)`, allocation-free
//!   and exact up to rounding). Its sign is fixed (largest component positive), so the result
//!   depends on the configuration only. `None` for other arms, and at a singular configuration
//!   (the cofactors vanish: the self-motion is not one direction there).
//! - [`Posture::clear`]: from a configuration that reaches `target`, while the arm's clearance
//!   (nearest distance of any body to any object, or of two bodies that pair for self
//!   collision plus the scene's margin: [`ArmChecker::arm_clearance`]) is below the
//!   scene's margin plus [`PostureOptions::activation_m`], steps `±step_rad` along the null
//!   direction, re-solves the pose from there with a warm local solve (no restarts), and keeps
//!   the clearer of the two if it is clearer than the current one and brings no joint within
//!   [`LIMIT_MARGIN_RAD`] of its usable limit (closer than it was); at most
//!   [`PostureOptions::max_rounds`] rounds. A configuration already that clear is returned
//!   unchanged, bit for bit, so a path far from everything is solved exactly as without
//!   posture. Continuous joints stay within pi of the input (no wrap jumps).
//! - Clearance measures separation only: in contact it is 0 and no trial can show progress, so
//!   the resolver is for use before contact, as a path comes near an obstacle.
//! - Deterministic: no randomness, a fixed order of trials, bounded work (at most `2 *
//!   max_rounds` warm solves and clearance queries).
//!
//! Why: a local IK from the previous configuration resolves the redundancy by the smallest
//! joint change, so along a tool path the elbow goes where that rule takes it; an obstacle
//! beside the elbow (the `wall_beside_elbow` bench cell) is then hit whatever the tool path.
//! Path IK ([`crate::path_ik::solve_path_in`], so SolveIK and the candidates' assessment) and
//! the search's arm steering use it alike, so SolveIK reproduces what the planner judged.

use nalgebra::Matrix6;

use crate::collision::ArmChecker;
use crate::ik::{IkError, IkMethod, IkOptions, IkSolver};
use crate::math::{Pose, Real, nearest_turn};
use crate::model::RobotModel;
use crate::scene::PreparedScene;

/// Clearance (m) beyond the scene's margin below which [`Posture::clear`] moves the arm.
pub const DEFAULT_ACTIVATION_M: Real = 0.06;
/// Joint-space step (rad, along the unit null direction) of one trial.
pub const DEFAULT_STEP_RAD: Real = 0.04;
/// Rounds of trials per configuration.
pub const DEFAULT_MAX_ROUNDS: u32 = 1;
/// Distance (rad) from a joint's usable limit that a trial may not come within (nor closer
/// than the configuration it starts from already is): the executor's cubic between two
/// samples held at a limit overshoots it.
pub const LIMIT_MARGIN_RAD: Real = 0.1;

/// Tuning of [`Posture::clear`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureOptions {
    /// See [`DEFAULT_ACTIVATION_M`].
    pub activation_m: Real,
    /// See [`DEFAULT_STEP_RAD`].
    pub step_rad: Real,
    /// See [`DEFAULT_MAX_ROUNDS`].
    pub max_rounds: u32,
}

impl Default for PostureOptions {
    fn default() -> Self {
        PostureOptions {
            activation_m: DEFAULT_ACTIVATION_M,
            step_rad: DEFAULT_STEP_RAD,
            max_rounds: DEFAULT_MAX_ROUNDS,
        }
    }
}

/// What [`Posture::clear`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureOutcome {
    /// The arm's clearance (m) at the returned configuration, or the activation distance (a
    /// lower bound) when nothing was near or the arm already stood that clear.
    pub clearance_m: Real,
    /// Trials that were kept.
    pub steps: u32,
    /// Whether every body was found farther than the activation distance from every object
    /// and every other body it pairs with (the configuration is then returned as it came, and
    /// is clear for [`ArmChecker::check_strict`] too: its floor is below that distance).
    pub far: bool,
}

/// The posture resolver of one model (buffers sized at construction).
#[derive(Debug, Clone)]
pub struct Posture<'m> {
    model: &'m RobotModel,
    solver: IkSolver<'m>,
    checker: ArmChecker<'m>,
    options: PostureOptions,
    continuous: Vec<bool>,
    /// Usable limits per joint (infinite for continuous joints).
    bounds: Vec<(Real, Real)>,
    jacobian: Vec<Real>,
    direction: Vec<Real>,
    trial: Vec<Real>,
    best: Vec<Real>,
}

impl<'m> Posture<'m> {
    /// A resolver whose warm solves use `ik`'s tolerances and weights with `warm_iterations`
    /// iterations and no restarts.
    pub fn new(
        model: &'m RobotModel,
        ik: &IkOptions,
        warm_iterations: u32,
        options: PostureOptions,
    ) -> Result<Self, IkError> {
        let solver = IkSolver::new(
            model,
            IkOptions {
                max_iterations: warm_iterations.max(1),
                max_restarts: 0,
                method: IkMethod::Lm,
                seed_rad: None,
                ..ik.clone()
            },
        )?;
        let dof = model.dof();
        Ok(Posture {
            model,
            solver,
            checker: ArmChecker::new(model),
            options,
            continuous: model.joints().iter().map(|j| j.is_continuous()).collect(),
            bounds: model
                .joints()
                .iter()
                .map(|j| j.usable_bounds_rad())
                .collect(),
            jacobian: vec![0.0; 6 * dof],
            direction: vec![0.0; dof],
            trial: vec![0.0; dof],
            best: vec![0.0; dof],
        })
    }

    /// The unit self-motion direction at `q` (see the module contract).
    pub fn null_direction(&mut self, q: &[Real]) -> Option<&[Real]> {
        if self.model.dof() != 7 || q.len() != 7 {
            return None;
        }
        self.model.tool_pose_and_jacobian(q, &mut self.jacobian);
        let mut norm2 = 0.0;
        for k in 0..7 {
            let mut minor = Matrix6::<Real>::zeros();
            for (c, col) in (0..7).filter(|&c| c != k).enumerate() {
                for r in 0..6 {
                    minor[(r, c)] = self.jacobian[col * 6 + r];
                }
            }
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            self.direction[k] = sign * minor.determinant();
            norm2 += self.direction[k] * self.direction[k];
        }
        let norm = norm2.sqrt();
        // Singular (or NaN from a NaN configuration): no single self-motion direction.
        if norm.is_nan() || norm <= 1e-12 {
            return None;
        }
        let largest = self
            .direction
            .iter()
            .copied()
            .fold(0.0, |m: Real, v| if v.abs() > m.abs() { v } else { m });
        let scale = largest.signum() / norm;
        for v in &mut self.direction {
            *v *= scale;
        }
        Some(&self.direction)
    }

    /// Moves `q` (which reaches `target`) along the self-motion until the arm is clear by the
    /// activation distance or no trial is clearer (see the module contract).
    pub fn clear(
        &mut self,
        scene: &PreparedScene,
        target: &Pose,
        q: &mut [Real],
    ) -> PostureOutcome {
        let activation_m = scene.margin_m() + self.options.activation_m;
        // Most configurations are far from everything: a contact check with the activation
        // distance as extra margin settles them without measuring the clearance. Otherwise
        // the clearance is measured on the same placement, up to the activation distance
        // (beyond it nothing is moved, so its exact value would change nothing).
        let Some(mut clearance_m) = self.checker.near_clearance(
            scene,
            q,
            self.options.activation_m,
            activation_m,
            scene.margin_m(),
        ) else {
            return PostureOutcome {
                clearance_m: activation_m,
                steps: 0,
                far: true,
            };
        };
        let mut steps = 0;
        for _ in 0..self.options.max_rounds {
            if clearance_m >= activation_m || self.null_direction(q).is_none() {
                break;
            }
            let mut best_m = clearance_m;
            for side in [1.0, -1.0] {
                for (t, (&qj, &dj)) in self.trial.iter_mut().zip(q.iter().zip(&self.direction)) {
                    *t = qj + side * self.options.step_rad * dj;
                }
                let out = self.solver.solve_raw(target, &self.trial, 0, 0);
                if !out.converged {
                    continue;
                }
                for (j, (t, &solved)) in self
                    .trial
                    .iter_mut()
                    .zip(self.solver.last_rad())
                    .enumerate()
                {
                    *t = if self.continuous[j] {
                        nearest_turn(solved, q[j])
                    } else {
                        solved
                    };
                }
                if self.nears_a_limit(q) {
                    continue;
                }
                let trial_m = self
                    .checker
                    .arm_clearance(scene, &self.trial, scene.margin_m());
                if trial_m > best_m {
                    best_m = trial_m;
                    self.best.copy_from_slice(&self.trial);
                }
            }
            if best_m <= clearance_m {
                break;
            }
            q.copy_from_slice(&self.best);
            clearance_m = best_m;
            steps += 1;
        }
        PostureOutcome {
            clearance_m,
            steps,
            far: false,
        }
    }

    /// Whether the trial brings a joint within [`LIMIT_MARGIN_RAD`] of a limit, closer than
    /// `from` is.
    fn nears_a_limit(&self, from: &[Real]) -> bool {
        let room = |q: Real, (lo, hi): (Real, Real)| (q - lo).min(hi - q);
        self.trial
            .iter()
            .zip(from)
            .zip(&self.bounds)
            .any(|((&t, &f), &b)| room(t, b) < LIMIT_MARGIN_RAD.min(room(f, b)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Point, Vec3};
    use crate::test_util::box_scene;

    fn posture(model: &RobotModel) -> Posture<'_> {
        Posture::new(model, &IkOptions::default(), 30, PostureOptions::default()).unwrap()
    }

    #[test]
    fn the_null_direction_leaves_the_tool_where_it_is() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut p = posture(&model);
        let q = model.home_rad().to_vec();
        let n = p.null_direction(&q).unwrap().to_vec();
        assert!((n.iter().map(|v| v * v).sum::<Real>().sqrt() - 1.0).abs() < 1e-12);
        let eps = 1e-5;
        let moved: Vec<Real> = q.iter().zip(&n).map(|(a, d)| a + eps * d).collect();
        let (a, b) = (model.tool_pose(&q), model.tool_pose(&moved));
        // First order: the tool moves by O(eps^2) while the joints move by eps.
        assert!((b.translation.vector - a.translation.vector).norm() < 1e-8);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-8);
        // Fixed sign, so the same configuration gives the same direction.
        let again = p.null_direction(&q).unwrap().to_vec();
        assert_eq!(
            n.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            again.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_configuration_of_the_wrong_length_has_no_direction() {
        let model = RobotModel::gen3_robotiq_2f85();
        let mut q = model.home_rad().to_vec();
        q.truncate(6);
        assert!(posture(&model).null_direction(&q).is_none());
    }

    #[test]
    fn a_clear_arm_is_left_alone_bit_for_bit() {
        let model = RobotModel::gen3_robotiq_2f85();
        let scene = box_scene(Point::new(-1.0, -1.0, 1.2), Vec3::new(0.05, 0.05, 0.05));
        let mut p = posture(&model);
        let q0 = model.home_rad().to_vec();
        let mut q = q0.clone();
        let out = p.clear(&scene, &model.tool_pose(&q0), &mut q);
        assert_eq!(out.steps, 0);
        assert!(out.clearance_m >= DEFAULT_ACTIVATION_M);
        assert_eq!(
            q.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            q0.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn an_obstacle_at_the_elbow_is_moved_away_from_with_the_tool_kept() {
        let model = RobotModel::gen3_robotiq_2f85();
        let q0 = model.home_rad().to_vec();
        let target = model.tool_pose(&q0);
        // A box near (not touching) the elbow, the forearm link's origin, at home.
        let frames = model.link_frames(&q0);
        let elbow = model.link_index("forearm_link").unwrap();
        let e = frames[elbow].translation.vector;
        let scene = box_scene(
            Point::new(e.x, e.y + 0.13, e.z),
            Vec3::new(0.03, 0.03, 0.03),
        );
        let mut p = posture(&model);
        let mut checker = ArmChecker::new(&model);
        let before = checker.arm_clearance(&scene, &q0, scene.margin_m());
        assert!(
            before < DEFAULT_ACTIVATION_M,
            "the box is not near: {before}"
        );
        let mut q = q0.clone();
        let out = p.clear(&scene, &target, &mut q);
        assert!(out.steps > 0, "before {before}, after {}", out.clearance_m);
        assert!(out.clearance_m > before, "{} <= {before}", out.clearance_m);
        assert_eq!(
            out.clearance_m,
            checker.arm_clearance(&scene, &q, scene.margin_m())
        );
        let reached = model.tool_pose(&q);
        let ik = IkOptions::default();
        assert!(
            (reached.translation.vector - target.translation.vector).norm()
                <= ik.position_tolerance_m
        );
        assert!(reached.rotation.angle_to(&target.rotation) <= ik.orientation_tolerance_rad);
        // Deterministic.
        let mut again = q0.clone();
        posture(&model).clear(&scene, &target, &mut again);
        assert_eq!(
            q.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            again.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    /// With nothing near but the arm itself (the gripper beside the shoulder, say), posture
    /// moves the arm away from its own links as from an obstacle: the search and path IK then
    /// avoid self contacts instead of only refusing them.
    #[test]
    fn a_self_pair_near_contact_is_moved_away_from_with_the_tool_kept() {
        let model = RobotModel::gen3_robotiq_2f85();
        let scene = box_scene(Point::new(0.0, 0.0, 1.8), Vec3::new(0.05, 0.05, 0.05));
        let home = model.home_rad().to_vec();
        let mut checker = ArmChecker::new(&model);
        let mut rng = crate::seeds::rng(7, 1);
        let ik = IkOptions::default();
        let mut moved = 0;
        for _ in 0..2000 {
            let q0: Vec<Real> = home
                .iter()
                .map(|h| h + 4.0 * (crate::seeds::unit_f64(&mut rng) - 0.5))
                .collect();
            let objects_m = checker.clearance(&scene, &q0);
            let before = checker.arm_clearance(&scene, &q0, scene.margin_m());
            let near = before < scene.margin_m() + DEFAULT_ACTIVATION_M;
            if !near || objects_m < scene.margin_m() + DEFAULT_ACTIVATION_M || before <= 0.0 {
                continue;
            }
            let target = model.tool_pose(&q0);
            let mut q = q0.clone();
            let out = posture(&model).clear(&scene, &target, &mut q);
            assert!(out.clearance_m >= before, "{} < {before}", out.clearance_m);
            if out.steps == 0 {
                continue;
            }
            moved += 1;
            assert!(out.clearance_m > before);
            let reached = model.tool_pose(&q);
            assert!(
                (reached.translation.vector - target.translation.vector).norm()
                    <= ik.position_tolerance_m
            );
            assert!(reached.rotation.angle_to(&target.rotation) <= ik.orientation_tolerance_rad);
        }
        assert!(
            moved >= 20,
            "{moved} configurations moved away from a self pair"
        );
    }

    #[test]
    fn an_arm_found_far_from_everything_passes_the_strict_check() {
        // The arm steering skips `check_strict` when posture found the arm far: that must
        // never let a contact through. Configurations around home against boxes from touching
        // the arm to well clear of it, so both verdicts occur.
        let model = RobotModel::gen3_robotiq_2f85();
        let home = model.home_rad().to_vec();
        let mut checker = ArmChecker::new(&model);
        let (mut far, mut near) = (0, 0);
        for (k, gap) in [0.0, 0.03, 0.05, 0.07, 0.1, 0.2].iter().enumerate() {
            let tool = model.tool_pose(&home).translation.vector;
            let scene = box_scene(
                Point::new(tool.x + 0.1 + gap, tool.y, tool.z),
                Vec3::new(0.05, 0.3, 0.3),
            );
            let mut p = posture(&model);
            for n in 0..40 {
                let q: Vec<Real> = home
                    .iter()
                    .enumerate()
                    .map(|(j, h)| h + 0.3 * ((n * (j + 1) + k) as Real).sin())
                    .collect();
                let mut moved = q.clone();
                let out = p.clear(&scene, &model.tool_pose(&q), &mut moved);
                if out.far {
                    far += 1;
                    assert_eq!(moved, q, "a far arm is returned as it came");
                    assert_eq!(checker.check_strict(&scene, &q), None, "gap {gap}, n {n}");
                } else {
                    near += 1;
                }
            }
        }
        assert!(far > 20 && near > 20, "far {far}, near {near}");
    }
}
