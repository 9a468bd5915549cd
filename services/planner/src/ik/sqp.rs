//! SQP attempt with a BFGS Hessian on the box-constrained least-squares cost.
//!
//! Each iteration solves the quadratic model `min g^T d + 1/2 d^T B d` on the free joints (joints
//! at a bound whose gradient pushes outward are held: the active set), then searches along the
//! projected path `P(q + alpha d)` with an Armijo condition. `B` starts at the Gauss-Newton matrix
//! `J^T J` (plus a small weighted regulariser) and is updated by BFGS when the curvature condition
//! holds; it is reset to Gauss-Newton when it stops producing descent.

use super::linalg::{cholesky_in_place, cholesky_solve_in_place};
use super::{Attempt, Problem, Progress, Scratch};

/// Regulariser of the initial Hessian, times the joint weight (m^2/rad^2).
const HESSIAN_REGULARISER: f64 = 1e-9;
/// Step halvings of the line search.
const MAX_HALVINGS: u32 = 12;
/// Armijo sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;

/// `g = -J^T e`: the gradient of `1/2 |e|^2` (exact, also for the orientation part: the
/// rotation-vector Jacobian maps the error vector to itself).
fn gradient(jac: &[f64], e: &nalgebra::Vector6<f64>, out: &mut [f64]) {
    for (g, col) in out.iter_mut().zip(jac.chunks_exact(6)) {
        *g = -(0..6).map(|k| col[k] * e[k]).sum::<f64>();
    }
}

fn gauss_newton(jac: &[f64], inv_weight: &[f64], n: usize, out: &mut [f64]) {
    for i in 0..n {
        for j in 0..=i {
            let v: f64 = (0..6).map(|k| jac[6 * i + k] * jac[6 * j + k]).sum();
            out[i * n + j] = v;
            out[j * n + i] = v;
        }
        out[i * n + i] += HESSIAN_REGULARISER / inv_weight[i];
    }
}

/// Runs one attempt from `sc.q`; on return `sc.q` holds the attempt's final configuration.
pub(crate) fn run(problem: &Problem<'_>, sc: &mut Scratch, max_iterations: u32) -> Attempt {
    let n = sc.q.len();
    let mut ev = problem.eval(&sc.q, &mut sc.jac);
    gradient(&sc.jac, &ev.e, &mut sc.grad);
    gauss_newton(&sc.jac, problem.inv_weight, n, &mut sc.hessian);
    let mut fresh_hessian = true;
    let mut progress = Progress::default();
    for iteration in 0..max_iterations {
        if problem.converged(&ev) {
            return Attempt::ended(problem, iteration, ev);
        }
        sc.free.clear();
        for i in 0..n {
            let held = (sc.q[i] <= problem.lower[i] && sc.grad[i] > 0.0)
                || (sc.q[i] >= problem.upper[i] && sc.grad[i] < 0.0);
            if !held {
                sc.free.push(i);
            }
        }
        let m = sc.free.len();
        if m == 0 {
            break;
        }
        let mut factored = false;
        for _ in 0..2 {
            for (a, &i) in sc.free.iter().enumerate() {
                for (b, &j) in sc.free.iter().enumerate() {
                    sc.factor[a * m + b] = sc.hessian[i * n + j];
                }
            }
            if cholesky_in_place(&mut sc.factor, m) {
                factored = true;
                break;
            }
            gauss_newton(&sc.jac, problem.inv_weight, n, &mut sc.hessian);
            fresh_hessian = true;
        }
        if !factored {
            break;
        }
        for (a, &i) in sc.free.iter().enumerate() {
            sc.rhs[a] = -sc.grad[i];
        }
        cholesky_solve_in_place(&sc.factor, m, &mut sc.rhs[..m]);
        sc.dq.iter_mut().for_each(|d| *d = 0.0);
        for (a, &i) in sc.free.iter().enumerate() {
            sc.dq[i] = sc.rhs[a];
        }

        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..MAX_HALVINGS {
            problem.step_into(&sc.q, &sc.dq, alpha, &mut sc.q_new);
            let trial = problem.eval(&sc.q_new, &mut sc.jac_new);
            let predicted: f64 = (0..n).map(|i| sc.grad[i] * (sc.q_new[i] - sc.q[i])).sum();
            if trial.cost < ev.cost && trial.cost <= ev.cost + ARMIJO * predicted {
                accepted = Some(trial);
                break;
            }
            alpha *= 0.5;
        }
        let before = ev.cost;
        match accepted {
            Some(trial) => {
                gradient(&sc.jac_new, &trial.e, &mut sc.grad_new);
                let mut sy = 0.0;
                for i in 0..n {
                    sc.s[i] = sc.q_new[i] - sc.q[i];
                    sc.y[i] = sc.grad_new[i] - sc.grad[i];
                    sy += sc.s[i] * sc.y[i];
                }
                let s_norm = sc.s.iter().map(|v| v * v).sum::<f64>().sqrt();
                let y_norm = sc.y.iter().map(|v| v * v).sum::<f64>().sqrt();
                if sy > 1e-12 * s_norm * y_norm {
                    let mut sbs = 0.0;
                    for i in 0..n {
                        sc.bs[i] = (0..n).map(|j| sc.hessian[i * n + j] * sc.s[j]).sum();
                        sbs += sc.s[i] * sc.bs[i];
                    }
                    if sbs > 0.0 {
                        for i in 0..n {
                            for j in 0..n {
                                sc.hessian[i * n + j] +=
                                    sc.y[i] * sc.y[j] / sy - sc.bs[i] * sc.bs[j] / sbs;
                            }
                        }
                        fresh_hessian = false;
                    }
                }
                std::mem::swap(&mut sc.q, &mut sc.q_new);
                std::mem::swap(&mut sc.jac, &mut sc.jac_new);
                std::mem::swap(&mut sc.grad, &mut sc.grad_new);
                ev = trial;
            }
            None if !fresh_hessian => {
                gauss_newton(&sc.jac, problem.inv_weight, n, &mut sc.hessian);
                fresh_hessian = true;
            }
            None => {
                return Attempt::gave_up(iteration + 1, ev);
            }
        }
        if progress.stalled(before, ev.cost) {
            return Attempt::ended(problem, iteration + 1, ev);
        }
    }
    Attempt::ended(problem, max_iterations, ev)
}
