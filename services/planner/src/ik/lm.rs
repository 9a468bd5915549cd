//! Damped least squares (Levenberg-Marquardt) attempt.
//!
//! Step: `dq = W^-1 J^T (J W^-1 J^T + lambda I)^-1 e` (a 6 x 6 system whatever the dof), with
//! `lambda = mu E + bias`, `E = 1/2 |e|^2` (Sugihara's choice: damping vanishes near the solution,
//! so the iteration turns into Gauss-Newton there). A step that does not lower `E` is rejected and
//! `mu` grows; an accepted one shrinks it.

use nalgebra::{Matrix6, Vector6};

use super::{Attempt, Problem, Progress, Scratch};

/// Damping floor (m^2): keeps the 6 x 6 system well posed at singular configurations.
const DAMPING_BIAS: f64 = 1e-9;
const MU_MIN: f64 = 1e-3;
const MU_MAX: f64 = 1e6;

/// Runs one attempt from `sc.q`; on return `sc.q` holds the attempt's final configuration.
pub(crate) fn run(problem: &Problem<'_>, sc: &mut Scratch, max_iterations: u32) -> Attempt {
    let n = sc.q.len();
    let mut ev = problem.eval(&sc.q, &mut sc.jac);
    let mut mu = 1.0;
    let mut progress = Progress::default();
    for iteration in 0..max_iterations {
        if problem.converged(&ev) {
            return Attempt::ended(problem, iteration, ev);
        }
        let lambda = mu * ev.cost + DAMPING_BIAS;
        let mut a = Matrix6::from_diagonal_element(lambda);
        for (j, col) in sc.jac.chunks_exact(6).enumerate().take(n) {
            let c = Vector6::from_column_slice(col);
            a.ger(problem.inv_weight[j], &c, &c, 1.0);
        }
        let Some(chol) = a.cholesky() else {
            break;
        };
        let y = chol.solve(&ev.e);
        for (j, col) in sc.jac.chunks_exact(6).enumerate().take(n) {
            sc.dq[j] = problem.inv_weight[j] * Vector6::from_column_slice(col).dot(&y);
        }
        problem.step_into(&sc.q, &sc.dq, 1.0, &mut sc.q_new);
        let trial = problem.eval(&sc.q_new, &mut sc.jac_new);
        let before = ev.cost;
        if trial.cost < ev.cost {
            std::mem::swap(&mut sc.q, &mut sc.q_new);
            std::mem::swap(&mut sc.jac, &mut sc.jac_new);
            ev = trial;
            mu = (mu * 0.5).max(MU_MIN);
        } else {
            mu *= 8.0;
            if mu > MU_MAX {
                return Attempt::gave_up(iteration + 1, ev);
            }
        }
        if progress.stalled(before, ev.cost) {
            return Attempt::ended(problem, iteration + 1, ev);
        }
    }
    Attempt::ended(problem, max_iterations, ev)
}
