//! Single-pose inverse kinematics: `base_from_tool` target + start configuration + seed ->
//! joint angles.
//!
//! Contract:
//! - The problem is `min 1/2 |e(q)|^2` over the joint box, where `e = [p_target - p(q);
//!   L log(R_target R(q)^T)]` is the 6-D twist error in the base frame with orientation scaled by
//!   [`ORIENTATION_SCALE_M`]. Two local methods solve it ([`IkMethod`]): an SQP with a BFGS
//!   Hessian (box-constrained quasi-Newton with an active set and a projected line search, the
//!   seed paper's method) and a damped least-squares / Levenberg-Marquardt iteration. The default
//!   is chosen by benchmark (`benches/ik.rs`; see [`IkMethod`]).
//! - Revolute joints never leave their limits: every iterate is projected onto the box.
//!   Continuous joints are unbounded while solving and reported in (-pi, pi].
//! - A local minimum (progress stalled for a few iterations, or the iteration budget spent) starts
//!   a random restart drawn from `seeds::rng(seed, seeds::IK_RESTARTS)`, uniform in the limits
//!   (continuous joints in [-pi, pi]). Work is bounded by `(max_restarts + 1) * max_iterations`
//!   iterations, each a bounded number of FK evaluations.
//! - Not converging is a result (`converged == false`, with the best configuration found and its
//!   errors), never an error. Invalid options and non-finite targets are [`IkError`]s naming the
//!   field.
//! - The solver keeps its scratch buffers: a solve allocates only its returned solution.

mod linalg;
mod lm;
mod sqp;

use nalgebra::{UnitQuaternion, Vector6};
use rand_chacha::ChaCha8Rng;

use crate::math::Pose;
use crate::math::wrap_pi;
use crate::model::RobotModel;
use crate::seeds::{self, unit_f64};

/// Length (m) by which orientation errors (rad) are scaled in the cost, so that a 1e-4 rad
/// orientation tolerance weighs like a 1e-5 m position tolerance.
pub const ORIENTATION_SCALE_M: f64 = 0.1;

/// Consecutive iterations with less than [`SLOW_PROGRESS`] relative cost decrease (or rejected
/// steps) after which an attempt is declared stuck in a local minimum.
const STALL_ITERATIONS: u32 = 6;
/// Relative cost decrease below which an iteration counts as no progress.
const SLOW_PROGRESS: f64 = 1e-2;
/// Largest joint step (rad) of one iteration: keeps a linearisation from flinging the arm.
const MAX_STEP_RAD: f64 = 1.0;

/// The local method of an IK attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IkMethod {
    /// Damped least squares (Levenberg-Marquardt) with damping `mu * E + bias` and step
    /// acceptance. The default: on 10,000 random reachable poses from home (`cargo bench
    /// --bench ik`, Gen3 + 2F-85) both methods solved 100%, LM with a median of 5.4 us and 21
    /// iterations, SQP/BFGS 25.7 us and 41 iterations (each LM iteration is one 6 x 6 Cholesky
    /// and one FK; the quasi-Newton model needs more iterations to learn the curvature that
    /// Gauss-Newton gets from the Jacobian directly).
    #[default]
    Lm,
    /// SQP with a BFGS Hessian (Gauss-Newton initial Hessian), active-set box constraints and a
    /// projected Armijo line search: the seed paper's method, kept selectable (same success
    /// rate, fewer restarts, about 4x slower per solve).
    SqpBfgs,
}

/// Options of a single-pose solve.
#[derive(Debug, Clone, PartialEq)]
pub struct IkOptions {
    /// Position tolerance (m), > 0.
    pub position_tolerance_m: f64,
    /// Orientation tolerance (rad), > 0.
    pub orientation_tolerance_rad: f64,
    /// Iterations per attempt, >= 1.
    pub max_iterations: u32,
    /// Random restarts after the first attempt.
    pub max_restarts: u32,
    /// Start configuration (rad); `None` = the model's home.
    pub seed_rad: Option<Vec<f64>>,
    /// Relative cost of moving each joint (> 0); `None` = all 1. A heavier joint moves less in
    /// each step.
    pub joint_weights: Option<Vec<f64>>,
    /// The local method.
    pub method: IkMethod,
}

impl Default for IkOptions {
    fn default() -> Self {
        Self {
            position_tolerance_m: 1e-5,
            orientation_tolerance_rad: 1e-4,
            max_iterations: 100,
            max_restarts: 100,
            seed_rad: None,
            joint_weights: None,
            method: IkMethod::default(),
        }
    }
}

/// Why a solve was refused (bad input, not a failure to converge).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// A per-joint vector has the wrong length.
    #[error("{field}: expected {expected} values, got {got}")]
    WrongLength {
        /// Which vector.
        field: &'static str,
        /// The model's dof.
        expected: usize,
        /// What arrived.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("{field}[{index}] = {value}: must be finite")]
    NonFinite {
        /// Which value (`base_from_tool.translation`, `base_from_tool.rotation`, `seed_rad`, ...).
        field: &'static str,
        /// Component index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A rotation is the zero quaternion.
    #[error("{field}: must not be a zero quaternion")]
    ZeroRotation {
        /// Which rotation.
        field: &'static str,
    },
    /// An option is out of range.
    #[error("{field} = {value}: {reason}")]
    InvalidOption {
        /// Which option.
        field: &'static str,
        /// The value.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

/// The result of a single-pose solve.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Joint angles (rad): revolute within limits, continuous in (-pi, pi]. When not converged,
    /// the best configuration found.
    pub joints_rad: Vec<f64>,
    /// Both tolerances met.
    pub converged: bool,
    /// Distance (m) between the target and the FK of `joints_rad`.
    pub position_error_m: f64,
    /// Rotation angle (rad) between the target and the FK of `joints_rad`.
    pub orientation_error_rad: f64,
    /// Iterations spent over all attempts.
    pub iterations: u32,
    /// Random restarts used.
    pub restarts: u32,
}

/// What one local attempt ended with (its configuration is in the scratch `q`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Attempt {
    pub(crate) converged: bool,
    pub(crate) iterations: u32,
    pub(crate) eval: Eval,
}

impl Attempt {
    /// An attempt that stopped after `iterations`, converged if `problem` says `eval` is.
    pub(crate) fn ended(problem: &Problem<'_>, iterations: u32, eval: Eval) -> Self {
        Attempt {
            converged: problem.converged(&eval),
            iterations,
            eval,
        }
    }

    /// An attempt that gave up after `iterations` (its step could make no progress).
    pub(crate) fn gave_up(iterations: u32, eval: Eval) -> Self {
        Attempt {
            converged: false,
            iterations,
            eval,
        }
    }
}

/// Error of one configuration.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Eval {
    /// Scaled twist error `[e_p; L e_o]`.
    pub(crate) e: Vector6<f64>,
    /// `1/2 |e|^2`.
    pub(crate) cost: f64,
    pub(crate) position_error_m: f64,
    pub(crate) orientation_error_rad: f64,
}

/// The fixed parts of one solve.
pub(crate) struct Problem<'a> {
    pub(crate) model: &'a RobotModel,
    pub(crate) target: Pose,
    pub(crate) lower: &'a [f64],
    pub(crate) upper: &'a [f64],
    /// Inverse joint weights.
    pub(crate) inv_weight: &'a [f64],
    pub(crate) position_tolerance_m: f64,
    pub(crate) orientation_tolerance_rad: f64,
}

impl Problem<'_> {
    /// FK, error and scaled Jacobian (orientation rows times L) at `q`.
    pub(crate) fn eval(&self, q: &[f64], jac: &mut [f64]) -> Eval {
        let pose = self.model.tool_pose_and_jacobian(q, jac);
        for col in jac.chunks_exact_mut(6) {
            for v in &mut col[3..6] {
                *v *= ORIENTATION_SCALE_M;
            }
        }
        let ep = self.target.translation.vector - pose.translation.vector;
        let eo = (self.target.rotation * pose.rotation.inverse()).scaled_axis();
        let e = Vector6::new(
            ep.x,
            ep.y,
            ep.z,
            ORIENTATION_SCALE_M * eo.x,
            ORIENTATION_SCALE_M * eo.y,
            ORIENTATION_SCALE_M * eo.z,
        );
        Eval {
            e,
            cost: 0.5 * e.norm_squared(),
            position_error_m: ep.norm(),
            orientation_error_rad: eo.norm(),
        }
    }

    pub(crate) fn converged(&self, ev: &Eval) -> bool {
        ev.position_error_m <= self.position_tolerance_m
            && ev.orientation_error_rad <= self.orientation_tolerance_rad
    }

    /// `q + dq` projected onto the box, into `out`; the step is first scaled down so that no
    /// joint moves more than [`MAX_STEP_RAD`].
    pub(crate) fn step_into(&self, q: &[f64], dq: &[f64], alpha: f64, out: &mut [f64]) {
        let largest = dq.iter().fold(0.0f64, |m, d| m.max(d.abs()));
        let scale = if largest > MAX_STEP_RAD {
            alpha * MAX_STEP_RAD / largest
        } else {
            alpha
        };
        for (i, o) in out.iter_mut().enumerate() {
            *o = (q[i] + scale * dq[i]).clamp(self.lower[i], self.upper[i]);
        }
    }
}

/// Stall bookkeeping shared by the local methods.
#[derive(Debug, Default)]
pub(crate) struct Progress {
    slow: u32,
}

impl Progress {
    /// Records a step from `before` to `after` (rejected steps pass `after >= before`); true when
    /// the attempt should give up.
    pub(crate) fn stalled(&mut self, before: f64, after: f64) -> bool {
        if after < (1.0 - SLOW_PROGRESS) * before {
            self.slow = 0;
        } else {
            self.slow += 1;
        }
        self.slow >= STALL_ITERATIONS
    }
}

/// Buffers of one solver, sized for the model at construction.
#[derive(Debug, Clone)]
pub(crate) struct Scratch {
    pub(crate) q: Vec<f64>,
    pub(crate) q_new: Vec<f64>,
    pub(crate) dq: Vec<f64>,
    pub(crate) grad: Vec<f64>,
    pub(crate) grad_new: Vec<f64>,
    pub(crate) s: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) bs: Vec<f64>,
    pub(crate) hessian: Vec<f64>,
    pub(crate) factor: Vec<f64>,
    pub(crate) free: Vec<usize>,
    pub(crate) rhs: Vec<f64>,
    pub(crate) jac: Vec<f64>,
    pub(crate) jac_new: Vec<f64>,
    best_q: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Self {
            q: vec![0.0; n],
            q_new: vec![0.0; n],
            dq: vec![0.0; n],
            grad: vec![0.0; n],
            grad_new: vec![0.0; n],
            s: vec![0.0; n],
            y: vec![0.0; n],
            bs: vec![0.0; n],
            hessian: vec![0.0; n * n],
            factor: vec![0.0; n * n],
            free: Vec::with_capacity(n),
            rhs: vec![0.0; n],
            jac: vec![0.0; 6 * n],
            jac_new: vec![0.0; 6 * n],
            best_q: vec![0.0; n],
        }
    }
}

/// The outcome of [`IkSolver::solve_raw`]: the configuration is [`IkSolver::last_rad`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct RawOutcome {
    pub(crate) converged: bool,
    pub(crate) position_error_m: f64,
    pub(crate) orientation_error_rad: f64,
    pub(crate) iterations: u32,
    pub(crate) restarts: u32,
}

/// A reusable single-pose IK solver for one model and one set of options.
#[derive(Debug, Clone)]
pub struct IkSolver<'m> {
    model: &'m RobotModel,
    options: IkOptions,
    lower: Vec<f64>,
    upper: Vec<f64>,
    inv_weight: Vec<f64>,
    start: Vec<f64>,
    scratch: Scratch,
}

fn positive(field: &'static str, value: f64) -> Result<(), IkError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(IkError::InvalidOption {
            field,
            value,
            reason: "must be finite and > 0",
        })
    }
}

fn check_finite(field: &'static str, values: &[f64]) -> Result<(), IkError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(IkError::NonFinite {
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

impl<'m> IkSolver<'m> {
    /// A solver for `model` with validated `options`.
    pub fn new(model: &'m RobotModel, options: IkOptions) -> Result<Self, IkError> {
        positive("position_tolerance_m", options.position_tolerance_m)?;
        positive(
            "orientation_tolerance_rad",
            options.orientation_tolerance_rad,
        )?;
        if options.max_iterations == 0 {
            return Err(IkError::InvalidOption {
                field: "max_iterations",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        let n = model.dof();
        let len = |field, got: usize| {
            if got == n {
                Ok(())
            } else {
                Err(IkError::WrongLength {
                    field,
                    expected: n,
                    got,
                })
            }
        };
        let start = match &options.seed_rad {
            Some(seed) => {
                len("seed_rad", seed.len())?;
                check_finite("seed_rad", seed)?;
                seed.clone()
            }
            None => model.home_rad().to_vec(),
        };
        let inv_weight = match &options.joint_weights {
            Some(w) => {
                len("joint_weights", w.len())?;
                for &v in w {
                    positive("joint_weights", v)?;
                }
                w.iter().map(|v| 1.0 / v).collect()
            }
            None => vec![1.0; n],
        };
        // The usable bounds, not the bare limits: a solution must pass Execute's margin check.
        let (lower, upper) = model.joints().iter().map(|j| j.usable_bounds_rad()).unzip();
        Ok(Self {
            model,
            options,
            lower,
            upper,
            inv_weight,
            start,
            scratch: Scratch::new(n),
        })
    }

    /// The options in use.
    pub fn options(&self) -> &IkOptions {
        &self.options
    }

    /// Solves from the options' start configuration (or home).
    pub fn solve(&mut self, base_from_tool: &Pose, seed: u64) -> Result<IkSolution, IkError> {
        let start = std::mem::take(&mut self.start);
        let result = self.solve_from(base_from_tool, &start, seed);
        self.start = start;
        result
    }

    /// Solves from `start_rad` (projected into the limits).
    pub fn solve_from(
        &mut self,
        base_from_tool: &Pose,
        start_rad: &[f64],
        seed: u64,
    ) -> Result<IkSolution, IkError> {
        let target = validate_target(base_from_tool)?;
        if start_rad.len() != self.model.dof() {
            return Err(IkError::WrongLength {
                field: "seed_rad",
                expected: self.model.dof(),
                got: start_rad.len(),
            });
        }
        check_finite("seed_rad", start_rad)?;
        let out = self.solve_raw(&target, start_rad, seed, self.options.max_restarts);
        let joints_rad = self
            .last_rad()
            .iter()
            .zip(self.model.joints())
            .map(|(&q, j)| if j.is_continuous() { wrap_pi(q) } else { q })
            .collect();
        Ok(IkSolution {
            joints_rad,
            converged: out.converged,
            position_error_m: out.position_error_m,
            orientation_error_rad: out.orientation_error_rad,
            iterations: out.iterations,
            restarts: out.restarts,
        })
    }

    /// The configuration of the last [`Self::solve_raw`] (continuous joints not wrapped).
    pub(crate) fn last_rad(&self) -> &[f64] {
        &self.scratch.best_q
    }

    /// Solves a validated target without allocating; the answer is [`Self::last_rad`].
    pub(crate) fn solve_raw(
        &mut self,
        target: &Pose,
        start_rad: &[f64],
        seed: u64,
        max_restarts: u32,
    ) -> RawOutcome {
        let problem = Problem {
            model: self.model,
            target: *target,
            lower: &self.lower,
            upper: &self.upper,
            inv_weight: &self.inv_weight,
            position_tolerance_m: self.options.position_tolerance_m,
            orientation_tolerance_rad: self.options.orientation_tolerance_rad,
        };
        let sc = &mut self.scratch;
        let mut rng: Option<ChaCha8Rng> = None;
        let mut best_cost = f64::INFINITY;
        let mut outcome = RawOutcome {
            converged: false,
            position_error_m: f64::INFINITY,
            orientation_error_rad: f64::INFINITY,
            iterations: 0,
            restarts: 0,
        };
        for attempt in 0..=max_restarts {
            if attempt == 0 {
                for (i, q) in sc.q.iter_mut().enumerate() {
                    *q = start_rad
                        .get(i)
                        .copied()
                        .unwrap_or(0.0)
                        .clamp(problem.lower[i], problem.upper[i]);
                }
            } else {
                let rng = rng.get_or_insert_with(|| seeds::rng(seed, seeds::IK_RESTARTS));
                for (i, q) in sc.q.iter_mut().enumerate() {
                    let lo = problem.lower[i].max(-std::f64::consts::PI);
                    let hi = problem.upper[i].min(std::f64::consts::PI);
                    *q = lo + (hi - lo) * unit_f64(rng);
                }
                outcome.restarts = attempt;
            }
            let result = match self.options.method {
                IkMethod::Lm => lm::run(&problem, sc, self.options.max_iterations),
                IkMethod::SqpBfgs => sqp::run(&problem, sc, self.options.max_iterations),
            };
            outcome.iterations += result.iterations;
            if result.eval.cost < best_cost || result.converged {
                best_cost = result.eval.cost;
                sc.best_q.copy_from_slice(&sc.q);
                outcome.position_error_m = result.eval.position_error_m;
                outcome.orientation_error_rad = result.eval.orientation_error_rad;
            }
            if result.converged {
                outcome.converged = true;
                break;
            }
        }
        outcome
    }
}

/// Refuses non-finite targets and renormalises the rotation.
pub(crate) fn validate_target(base_from_tool: &Pose) -> Result<Pose, IkError> {
    let t = base_from_tool.translation.vector;
    check_finite("base_from_tool.translation", &[t.x, t.y, t.z])?;
    let q = base_from_tool.rotation.quaternion();
    check_finite("base_from_tool.rotation", &[q.w, q.i, q.j, q.k])?;
    if q.norm() < 1e-12 {
        return Err(IkError::ZeroRotation {
            field: "base_from_tool.rotation",
        });
    }
    let mut target = *base_from_tool;
    target.rotation = UnitQuaternion::new_normalize(*q);
    Ok(target)
}

/// One-shot convenience: builds a solver and solves from the options' start.
pub fn solve_ik(
    model: &RobotModel,
    base_from_tool: &Pose,
    options: &IkOptions,
    seed: u64,
) -> Result<IkSolution, IkError> {
    IkSolver::new(model, options.clone())?.solve(base_from_tool, seed)
}

#[cfg(test)]
mod tests;
