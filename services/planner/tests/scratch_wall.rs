#![allow(missing_docs)]
#[path = "support/cells.rs"]
mod cells;
use holoplan_planner::collision::ArmChecker;
use holoplan_planner::ik::{IkMethod, IkOptions, IkSolver};
use holoplan_planner::math::Pose;
use holoplan_planner::model::RobotModel;
use holoplan_planner::scene::PreparedScene;
use nalgebra::{DMatrix, Vector3};

fn twist(a: &Pose, b: &Pose) -> [f64; 6] {
    let dp = b.translation.vector - a.translation.vector;
    let dr = (b.rotation * a.rotation.inverse()).scaled_axis();
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
}

fn null_dir(model: &RobotModel, q: &[f64]) -> Vec<f64> {
    let n = q.len();
    let p0 = model.tool_pose(q);
    let mut j = DMatrix::<f64>::zeros(6, n);
    for k in 0..n {
        let mut qk = q.to_vec();
        qk[k] += 1e-6;
        let t = twist(&p0, &model.tool_pose(&qk));
        for r in 0..6 {
            j[(r, k)] = t[r] / 1e-6;
        }
    }
    // Null space of J (6 x 7): the right singular vector of the zero singular value.
    let jt_j = j.transpose() * &j;
    let eig = jt_j.symmetric_eigen();
    let (mut best, mut bi) = (f64::INFINITY, 0);
    for (i, v) in eig.eigenvalues.iter().enumerate() {
        if *v < best {
            best = *v;
            bi = i;
        }
    }
    eig.eigenvectors.column(bi).iter().copied().collect()
}

fn wrapd(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    a - t * (a / t).round()
}

#[test]
fn scratch() {
    let _ = Vector3::<f64>::zeros();
    let model = RobotModel::gen3_robotiq_2f85();
    for cell in cells::cells() {
        let scene = PreparedScene::new_unchecked(&cell.scene);
        let mut checker = ArmChecker::new(&model);
        checker.set_report_clearance(true);
        let mut solver = IkSolver::new(
            &model,
            IkOptions {
                max_iterations: 30,
                max_restarts: 0,
                method: IkMethod::Lm,
                seed_rad: None,
                ..IkOptions::default()
            },
        )
        .unwrap();
        for (activate, label) in [(0.0, "plain"), (0.06, "posture")] {
            let n = 400;
            let a = cell.start.translation.vector;
            let b = cell.goal.translation.vector;
            let mut q = cell.start_joints_rad.clone();
            let (mut contacts, mut unconv, mut jumps, mut minc) = (0, 0, 0, f64::INFINITY);
            let mut first = None;
            for i in 1..n {
                let u = i as f64 / (n - 1) as f64;
                let p = a.lerp(&b, u);
                let rot = cell.start.rotation.slerp(&cell.goal.rotation, u);
                let target = Pose::from_parts(p.into(), rot);
                let sol = solver.solve_from(&target, &q, 0).unwrap();
                let mut qn = sol.joints_rad.clone();
                if !sol.converged {
                    unconv += 1;
                }
                let mut c = checker.clearance(&scene, &qn);
                let mut rounds = 0;
                while c < activate && rounds < 6 {
                    rounds += 1;
                    let nd = null_dir(&model, &qn);
                    let mut best = (c, qn.clone());
                    for s in [0.04, -0.04] {
                        let seed: Vec<f64> = qn.iter().zip(&nd).map(|(x, d)| x + s * d).collect();
                        let sol = solver.solve_from(&target, &seed, 0).unwrap();
                        if !sol.converged {
                            continue;
                        }
                        let cc = checker.clearance(&scene, &sol.joints_rad);
                        if cc > best.0 {
                            best = (cc, sol.joints_rad.clone());
                        }
                    }
                    if best.0 <= c {
                        break;
                    }
                    c = best.0;
                    qn = best.1;
                }
                let step = q
                    .iter()
                    .zip(&qn)
                    .map(|(x, y)| wrapd(y - x).abs())
                    .fold(0.0, f64::max);
                if step > 0.35 {
                    jumps += 1;
                }
                if c <= 0.0 {
                    contacts += 1;
                    if first.is_none() {
                        first = Some(i);
                    }
                }
                minc = minc.min(c);
                q = qn;
            }
            println!(
                "{:22} {label:8}: contacts {contacts}/{} first {:?} unconverged {unconv} jumps {jumps} min clearance {minc:.3}",
                cell.name,
                n - 1,
                first
            );
        }
    }
}
