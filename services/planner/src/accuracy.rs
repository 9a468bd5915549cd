//! Hologram-versus-robot accuracy statistics, as in the seed paper's uncertainty study.
//!
//! Contract: [`accuracy`] takes `n >= 2` pairs of (hologram tool pose, tool pose the robot
//! reached), both in the robot base f_0, and returns the statistics of the position error
//! `e = p_hologram - p_robot` expressed along the robot tool frame's axes
//! (`e_tool = R_robot^T e_base`, so "x" is the reached tool's own x axis), of its norm `|e|`, and of
//! the rotation error angle between the two orientations. Means, and *sample* variances and
//! standard deviations (divisor `n - 1`: the pairs are a sample of the operator's placement
//! error, and the mean is estimated from the same data), plus min and max. Computed in two passes
//! (mean, then centred squares) in input order, so the result is deterministic and does not lose
//! precision when the spread is small against the mean.

use crate::calibration::{PairField, PairPart, Problem, check_pose};
use crate::math::{Pose, Real, Vec3};

/// One accuracy measurement: where the hologram put the tool, and where the robot tool got to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccuracyPair {
    /// The hologram tool pose in f_0 (after calibration).
    pub base_from_hologram_tool: Pose,
    /// The tool pose the robot reached, in f_0 (measured, e.g. by forward kinematics).
    pub base_from_robot_tool: Pose,
}

/// Summary statistics of one scalar over the pairs (units those of the report field).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Arithmetic mean.
    pub mean: Real,
    /// Sample variance (divisor `n - 1`), in the unit squared.
    pub variance: Real,
    /// Sample standard deviation, `sqrt(variance)`.
    pub std_dev: Real,
    /// Smallest value.
    pub min: Real,
    /// Largest value.
    pub max: Real,
}

/// The outcome of [`accuracy`].
#[derive(Debug, Clone, PartialEq)]
pub struct AccuracyReport {
    /// Number of pairs.
    pub n: u32,
    /// Position error along the robot tool's x axis (m; variance m^2).
    pub x_m: Stats,
    /// Position error along the robot tool's y axis (m).
    pub y_m: Stats,
    /// Position error along the robot tool's z axis (m).
    pub z_m: Stats,
    /// Norm of the position error (m).
    pub norm_m: Stats,
    /// Angle between the hologram's and the robot's tool orientation (rad, in [0, pi]).
    pub rotation_rad: Stats,
    /// Every pair's position error in its robot tool frame (m), in input order.
    pub errors_tool_m: Vec<Vec3>,
}

/// Why [`accuracy`] refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AccuracyError {
    /// Fewer than 2 pairs: a sample variance needs two.
    #[error("pairs: need at least {need} pairs, got {got}")]
    NotEnoughPairs {
        /// Pairs given.
        got: usize,
        /// 2.
        need: usize,
    },
    /// A pose is invalid: `pairs[1].base_from_robot_tool.translation.y: must be finite`.
    #[error("pairs[{index}].{field}: {problem}")]
    InvalidPair {
        /// Index of the pair.
        index: usize,
        /// The field inside the pair.
        field: PairField,
        /// What is wrong.
        problem: Problem,
    },
}

/// Statistics of the hologram-versus-robot error over `pairs` (see the module doc).
pub fn accuracy(pairs: &[AccuracyPair]) -> Result<AccuracyReport, AccuracyError> {
    if pairs.len() < 2 {
        return Err(AccuracyError::NotEnoughPairs {
            got: pairs.len(),
            need: 2,
        });
    }
    for (index, pair) in pairs.iter().enumerate() {
        let bad = |(field, problem)| AccuracyError::InvalidPair {
            index,
            field,
            problem,
        };
        check_pose(&pair.base_from_hologram_tool, PairPart::HologramToolPose).map_err(bad)?;
        check_pose(&pair.base_from_robot_tool, PairPart::RobotToolPose).map_err(bad)?;
    }
    let errors_tool_m: Vec<Vec3> = pairs
        .iter()
        .map(|p| {
            let e_base = p.base_from_hologram_tool.translation.vector
                - p.base_from_robot_tool.translation.vector;
            p.base_from_robot_tool
                .rotation
                .inverse_transform_vector(&e_base)
        })
        .collect();
    let rotation = |p: &AccuracyPair| {
        p.base_from_hologram_tool
            .rotation
            .angle_to(&p.base_from_robot_tool.rotation)
    };
    Ok(AccuracyReport {
        n: u32::try_from(pairs.len()).unwrap_or(u32::MAX),
        x_m: stats(errors_tool_m.iter().map(|e| e.x)),
        y_m: stats(errors_tool_m.iter().map(|e| e.y)),
        z_m: stats(errors_tool_m.iter().map(|e| e.z)),
        norm_m: stats(errors_tool_m.iter().map(|e| e.norm())),
        rotation_rad: stats(pairs.iter().map(rotation)),
        errors_tool_m,
    })
}

/// Two-pass statistics of at least two finite values.
fn stats<I: Iterator<Item = Real> + Clone>(values: I) -> Stats {
    let mut n = 0usize;
    let mut sum = 0.0;
    let mut min = Real::INFINITY;
    let mut max = Real::NEG_INFINITY;
    for v in values.clone() {
        n += 1;
        sum += v;
        min = min.min(v);
        max = max.max(v);
    }
    let mean = sum / n as Real;
    let squares: Real = values.map(|v| (v - mean) * (v - mean)).sum();
    let variance = squares / (n as Real - 1.0);
    Stats {
        mean,
        variance,
        std_dev: variance.sqrt(),
        min,
        max,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::synthetic::Noise;
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    use proptest::prelude::*;

    fn pose(t: Vec3, r: UnitQuaternion<Real>) -> Pose {
        Pose::from_parts(t.into(), r)
    }

    fn pairs_with_tool_errors(noise: &mut Noise, errors_tool_m: &[Vec3]) -> Vec<AccuracyPair> {
        errors_tool_m
            .iter()
            .map(|e| {
                let robot = pose(noise.workspace_point().coords, noise.rotation());
                AccuracyPair {
                    base_from_hologram_tool: pose(
                        robot.translation.vector + robot.rotation * e,
                        robot.rotation,
                    ),
                    base_from_robot_tool: robot,
                }
            })
            .collect()
    }

    #[test]
    fn errors_are_expressed_in_the_robot_tool_frame() {
        // Tool turned 90 deg about z: tool x is base y, tool y is base -x.
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let robot = pose(Vec3::new(0.4, 0.1, 0.3), turn);
        let hologram = pose(Vec3::new(0.41, 0.1, 0.3), turn);
        let pair = AccuracyPair {
            base_from_hologram_tool: hologram,
            base_from_robot_tool: robot,
        };
        let report = accuracy(&[pair, pair]).unwrap();
        let e = report.errors_tool_m[0];
        assert!((e - Vec3::new(0.0, -0.01, 0.0)).norm() < 1e-15, "{e}");
        assert!((report.y_m.mean + 0.01).abs() < 1e-15);
        assert_eq!(report.y_m.variance, 0.0);
        assert!((report.norm_m.mean - 0.01).abs() < 1e-15);
        assert_eq!(report.rotation_rad.max, 0.0);
    }

    #[test]
    fn variance_is_the_sample_variance() {
        let mut noise = Noise::new(1);
        let errors: Vec<Vec3> = [1.0, 2.0, 3.0, 4.0]
            .iter()
            .map(|mm| Vec3::new(mm * 1e-3, 0.0, -mm * 2e-3))
            .collect();
        let report = accuracy(&pairs_with_tool_errors(&mut noise, &errors)).unwrap();
        assert_eq!(report.n, 4);
        // Mean 2.5 mm; squares 2.25 + 0.25 + 0.25 + 2.25 = 5 mm^2; / (n - 1) = 5/3 mm^2.
        assert!((report.x_m.mean - 2.5e-3).abs() < 1e-15);
        assert!((report.x_m.variance - 5.0 / 3.0 * 1e-6).abs() < 1e-15);
        assert!((report.x_m.std_dev - (5.0f64 / 3.0).sqrt() * 1e-3).abs() < 1e-15);
        assert!((report.z_m.variance - 4.0 * 5.0 / 3.0 * 1e-6).abs() < 1e-15);
        assert!((report.x_m.min - 1e-3).abs() < 1e-15 && (report.x_m.max - 4e-3).abs() < 1e-15);
        // Norms are sqrt(5) * {1, 2, 3, 4} mm.
        assert!((report.norm_m.mean - 5f64.sqrt() * 2.5e-3).abs() < 1e-15);
        assert!((report.norm_m.variance - 5.0 * 5.0 / 3.0 * 1e-6).abs() < 1e-15);
    }

    #[test]
    fn recovers_mean_and_spread_of_synthetic_noise() {
        let mut noise = Noise::new(2);
        let mean_m = Vec3::new(0.001, -0.002, 0.003);
        let sigma_m = Vec3::new(0.001, 0.002, 0.003);
        let n = 4000;
        let errors: Vec<Vec3> = (0..n)
            .map(|_| mean_m + noise.normal_vec(1.0).component_mul(&sigma_m))
            .collect();
        let report = accuracy(&pairs_with_tool_errors(&mut noise, &errors)).unwrap();
        for (axis, stats) in [&report.x_m, &report.y_m, &report.z_m]
            .into_iter()
            .enumerate()
        {
            let sigma = sigma_m[axis];
            // Standard errors: sigma / sqrt(n) for the mean, sigma / sqrt(2 (n - 1)) for the
            // standard deviation; allow 5 of them.
            let se_mean = sigma / (n as Real).sqrt();
            let se_std = sigma / (2.0 * (n as Real - 1.0)).sqrt();
            assert!(
                (stats.mean - mean_m[axis]).abs() < 5.0 * se_mean,
                "{axis}: {stats:?}"
            );
            assert!(
                (stats.std_dev - sigma).abs() < 5.0 * se_std,
                "{axis}: {stats:?}"
            );
        }
    }

    #[test]
    fn rotation_error_angles() {
        let robot = pose(Vec3::new(0.5, 0.0, 0.2), UnitQuaternion::identity());
        let pairs: Vec<AccuracyPair> = [0.01, 0.03]
            .iter()
            .map(|&angle| AccuracyPair {
                base_from_hologram_tool: pose(
                    robot.translation.vector,
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle),
                ),
                base_from_robot_tool: robot,
            })
            .collect();
        let report = accuracy(&pairs).unwrap();
        assert!((report.rotation_rad.mean - 0.02).abs() < 1e-12);
        // Two values 0.02 apart: sample variance 0.01^2 * 2 / 1.
        assert!((report.rotation_rad.variance - 2e-4).abs() < 1e-12);
        assert_eq!(report.norm_m.max, 0.0);
    }

    #[test]
    fn fewer_than_two_pairs_is_refused() {
        let p = AccuracyPair {
            base_from_hologram_tool: Pose::identity(),
            base_from_robot_tool: Pose::identity(),
        };
        let err = accuracy(&[p]).unwrap_err();
        assert_eq!(err, AccuracyError::NotEnoughPairs { got: 1, need: 2 });
        assert_eq!(err.to_string(), "pairs: need at least 2 pairs, got 1");
        assert!(accuracy(&[]).is_err());
    }

    #[test]
    fn invalid_poses_name_the_index_and_field() {
        let p = AccuracyPair {
            base_from_hologram_tool: Pose::identity(),
            base_from_robot_tool: Pose::identity(),
        };
        let mut bad = p;
        bad.base_from_robot_tool.translation.vector.y = Real::NAN;
        assert_eq!(
            accuracy(&[p, bad]).unwrap_err().to_string(),
            "pairs[1].base_from_robot_tool.translation.y: must be finite"
        );
        let mut bad = p;
        bad.base_from_hologram_tool.rotation =
            UnitQuaternion::new_unchecked(Quaternion::new(0.0, 0.0, 0.0, 0.0));
        assert!(matches!(
            accuracy(&[bad, p]),
            Err(AccuracyError::InvalidPair {
                index: 0,
                field: PairField {
                    part: PairPart::HologramToolPose,
                    component: Some(crate::calibration::Component::Rotation),
                },
                problem: Problem::NotUnitQuaternion { .. }
            })
        ));
    }

    proptest! {
        /// Moving both poses by the same rigid transform (another base frame) changes nothing:
        /// the errors live in the tool frame.
        #[test]
        fn statistics_do_not_depend_on_the_base_frame(seed in any::<u64>()) {
            let mut noise = Noise::new(seed);
            let errors: Vec<Vec3> = (0..6).map(|_| noise.normal_vec(0.005)).collect();
            let pairs = pairs_with_tool_errors(&mut noise, &errors);
            let moved_by = noise.transform();
            let moved: Vec<AccuracyPair> = pairs
                .iter()
                .map(|p| AccuracyPair {
                    base_from_hologram_tool: moved_by * p.base_from_hologram_tool,
                    base_from_robot_tool: moved_by * p.base_from_robot_tool,
                })
                .collect();
            let a = accuracy(&pairs).unwrap();
            let b = accuracy(&moved).unwrap();
            for (x, y) in a.errors_tool_m.iter().zip(&b.errors_tool_m) {
                prop_assert!((x - y).norm() < 1e-12);
            }
            prop_assert!((a.norm_m.mean - b.norm_m.mean).abs() < 1e-12);
            prop_assert!((a.x_m.variance - b.x_m.variance).abs() < 1e-12);
            for (x, e) in a.errors_tool_m.iter().zip(&errors) {
                prop_assert!((x - e).norm() < 1e-12);
            }
        }
    }
}
