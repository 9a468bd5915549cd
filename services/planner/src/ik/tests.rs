use super::*;
use crate::math::Vec3;
use proptest::prelude::*;

fn model() -> RobotModel {
    RobotModel::gen3_robotiq_2f85()
}

#[test]
fn rejects_bad_options_and_targets() {
    let m = model();
    let bad = |options: IkOptions| IkSolver::new(&m, options).unwrap_err();
    assert!(matches!(
        bad(IkOptions {
            position_tolerance_m: 0.0,
            ..IkOptions::default()
        }),
        IkError::InvalidOption {
            field: "position_tolerance_m",
            ..
        }
    ));
    assert!(matches!(
        bad(IkOptions {
            orientation_tolerance_rad: f64::NAN,
            ..IkOptions::default()
        }),
        IkError::InvalidOption {
            field: "orientation_tolerance_rad",
            ..
        }
    ));
    assert!(matches!(
        bad(IkOptions {
            max_iterations: 0,
            ..IkOptions::default()
        }),
        IkError::InvalidOption {
            field: "max_iterations",
            ..
        }
    ));
    assert!(matches!(
        bad(IkOptions {
            seed_rad: Some(vec![0.0; 6]),
            ..IkOptions::default()
        }),
        IkError::WrongLength {
            field: "seed_rad",
            expected: 7,
            got: 6
        }
    ));
    assert!(matches!(
        bad(IkOptions {
            joint_weights: Some(vec![1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0]),
            ..IkOptions::default()
        }),
        IkError::InvalidOption {
            field: "joint_weights",
            ..
        }
    ));
    let mut solver = IkSolver::new(&m, IkOptions::default()).unwrap();
    let mut target = m.tool_pose(m.home_rad());
    target.translation.vector.y = f64::INFINITY;
    assert_eq!(
        solver.solve(&target, 0),
        Err(IkError::NonFinite {
            field: "base_from_tool.translation",
            index: 1,
            value: f64::INFINITY
        })
    );
    let mut target = m.tool_pose(m.home_rad());
    target.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0., 0., 0.));
    assert!(matches!(
        solver.solve(&target, 0),
        Err(IkError::NonFinite {
            field: "base_from_tool.rotation",
            ..
        })
    ));
    let ok = m.tool_pose(m.home_rad());
    assert!(matches!(
        solver.solve_from(&ok, &[0.0, f64::NAN, 0., 0., 0., 0., 0.], 0),
        Err(IkError::NonFinite {
            field: "seed_rad",
            index: 1,
            ..
        })
    ));
}

#[test]
fn unreachable_target_is_a_result_not_an_error() {
    let m = model();
    for method in [IkMethod::Lm, IkMethod::SqpBfgs] {
        let options = IkOptions {
            max_restarts: 5,
            method,
            ..IkOptions::default()
        };
        let mut solver = IkSolver::new(&m, options).unwrap();
        let target = Pose::translation(3.0, 0.0, 0.5);
        let sol = solver.solve(&target, 1).unwrap();
        assert!(!sol.converged);
        assert_eq!(sol.restarts, 5);
        assert!(sol.position_error_m > 1.5);
        assert!(sol.iterations <= 6 * 100);
    }
}

#[test]
fn home_pose_is_solved_in_place() {
    let m = model();
    let target = m.tool_pose(m.home_rad());
    let sol = solve_ik(&m, &target, &IkOptions::default(), 0).unwrap();
    assert!(sol.converged);
    assert_eq!(sol.iterations, 0);
    assert_eq!(sol.joints_rad, m.home_rad());
}

#[test]
fn same_seed_same_bits() {
    let m = model();
    let target = m.tool_pose(&[2.0, -1.0, 0.5, 2.0, -2.5, 1.5, 3.0]);
    for method in [IkMethod::Lm, IkMethod::SqpBfgs] {
        let options = IkOptions {
            method,
            ..IkOptions::default()
        };
        let a = solve_ik(&m, &target, &options, 9).unwrap();
        let b = solve_ik(&m, &target, &options, 9).unwrap();
        let bits = |s: &IkSolution| s.joints_rad.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.iterations, b.iterations);
    }
}

#[test]
fn wraps_to_half_open_interval() {
    use std::f64::consts::PI;
    assert_eq!(wrap_pi(PI), PI);
    assert_eq!(wrap_pi(-PI), PI);
    assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
    assert_eq!(wrap_pi(0.25), 0.25);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Whatever the target (reachable or not), revolute joints stay within their limits and the
    /// reported errors are the FK errors of the returned joints.
    #[test]
    fn limits_hold_and_errors_are_honest(
        x in -1.5f64..1.5, y in -1.5f64..1.5, z in -0.5f64..1.5,
        rx in -3.0f64..3.0, ry in -3.0f64..3.0, rz in -3.0f64..3.0,
        sqp in proptest::bool::ANY, seed in 0u64..1000,
    ) {
        let m = model();
        let options = IkOptions {
            max_restarts: 3,
            method: if sqp { IkMethod::SqpBfgs } else { IkMethod::Lm },
            ..IkOptions::default()
        };
        let target = Pose::from_parts(
            nalgebra::Translation3::new(x, y, z),
            UnitQuaternion::from_scaled_axis(Vec3::new(rx, ry, rz)),
        );
        let sol = solve_ik(&m, &target, &options, seed).unwrap();
        for (q, j) in sol.joints_rad.iter().zip(m.joints()) {
            let (lo, hi) = j.usable_bounds_rad();
            prop_assert!(*q >= lo && *q <= hi);
        }
        let pose = m.tool_pose(&sol.joints_rad);
        let dp = (pose.translation.vector - target.translation.vector).norm();
        prop_assert!((dp - sol.position_error_m).abs() < 1e-9);
        prop_assert!(sol.iterations <= 4 * options.max_iterations);
    }
}

#[test]
fn targets_at_joint_limits_are_solved_within_limits() {
    let m = model();
    for method in [IkMethod::Lm, IkMethod::SqpBfgs] {
        let options = IkOptions {
            method,
            ..IkOptions::default()
        };
        for q in [
            [0.3, 2.24, 0.5, -2.57, 0.2, 2.09, -1.0],
            [-1.0, -2.24, 1.0, 2.57, -0.7, -2.09, 2.0],
        ] {
            let target = m.tool_pose(&q);
            let sol = solve_ik(&m, &target, &options, 4).unwrap();
            assert!(sol.converged, "{method:?} {q:?}");
            for (v, j) in sol.joints_rad.iter().zip(m.joints()) {
                let (lo, hi) = j.usable_bounds_rad();
                assert!(*v >= lo && *v <= hi, "{method:?}: {v} outside [{lo}, {hi}]");
            }
        }
    }
}

#[test]
fn joint_weights_hold_heavy_joints_back() {
    // A small move solved with joint 1 made 1000x heavier moves joint 1 less.
    let m = model();
    let home = m.home_rad().to_vec();
    let mut q = home.clone();
    q[0] += 0.05;
    q[2] += 0.05;
    let target = m.tool_pose(&q);
    let plain = solve_ik(&m, &target, &IkOptions::default(), 0).unwrap();
    let mut weights = vec![1.0; 7];
    weights[0] = 1000.0;
    let heavy = IkOptions {
        joint_weights: Some(weights),
        ..IkOptions::default()
    };
    let held = solve_ik(&m, &target, &heavy, 0).unwrap();
    assert!(plain.converged && held.converged);
    assert!((held.joints_rad[0] - home[0]).abs() < (plain.joints_rad[0] - home[0]).abs());
}
