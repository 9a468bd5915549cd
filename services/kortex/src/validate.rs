//! Trajectory checks shared by the simulated arm and the Kortex client: structure (counts,
//! finiteness, increasing times) and, for the sim, joint position/velocity limits and the start
//! point. The first failure is reported with its point index and joint.

use crate::error::{DriverError, TrajectoryIssue};
use crate::types::{JointLimits, JointTrajectory};

fn invalid(index: usize, joint: Option<usize>, issue: TrajectoryIssue) -> DriverError {
    DriverError::InvalidTrajectory {
        index,
        joint,
        issue,
    }
}

/// Checks that every point has `joint_count` finite positions, no or `joint_count` finite
/// velocities, and that times are finite, start at >= 0 and strictly increase.
pub(crate) fn check_structure(
    trajectory: &JointTrajectory,
    joint_count: usize,
) -> Result<(), DriverError> {
    if trajectory.points.is_empty() {
        return Err(invalid(0, None, TrajectoryIssue::Empty));
    }
    let mut previous_s = 0.0;
    for (index, point) in trajectory.points.iter().enumerate() {
        let time_s = point.time_from_start_s;
        if !time_s.is_finite() {
            return Err(invalid(
                index,
                None,
                TrajectoryIssue::NotFinite {
                    field: "time_from_start_s",
                },
            ));
        }
        let increasing = if index == 0 {
            time_s >= 0.0
        } else {
            time_s > previous_s
        };
        if !increasing {
            return Err(invalid(
                index,
                None,
                TrajectoryIssue::TimeNotIncreasing { time_s, previous_s },
            ));
        }
        previous_s = time_s;
        if point.positions_rad.len() != joint_count {
            return Err(invalid(
                index,
                None,
                TrajectoryIssue::JointCount {
                    field: "positions_rad",
                    expected: joint_count,
                    got: point.positions_rad.len(),
                },
            ));
        }
        if !point.velocities_rad_s.is_empty() && point.velocities_rad_s.len() != joint_count {
            return Err(invalid(
                index,
                None,
                TrajectoryIssue::JointCount {
                    field: "velocities_rad_s",
                    expected: joint_count,
                    got: point.velocities_rad_s.len(),
                },
            ));
        }
        for (field, values) in [
            ("positions_rad", &point.positions_rad),
            ("velocities_rad_s", &point.velocities_rad_s),
        ] {
            if let Some(joint) = values.iter().position(|v| !v.is_finite()) {
                return Err(invalid(
                    index,
                    Some(joint),
                    TrajectoryIssue::NotFinite { field },
                ));
            }
        }
    }
    Ok(())
}

/// Checks positions against the limits, given velocities and each segment's average velocity
/// against the velocity limits. Call after [`check_structure`].
pub(crate) fn check_limits(
    trajectory: &JointTrajectory,
    limits: &JointLimits,
) -> Result<(), DriverError> {
    let mut previous: Option<(f64, &[f64])> = None;
    for (index, point) in trajectory.points.iter().enumerate() {
        for (joint, &q) in point.positions_rad.iter().enumerate() {
            let lower_rad = limits
                .lower_rad
                .get(joint)
                .copied()
                .unwrap_or(f64::NEG_INFINITY);
            let upper_rad = limits
                .upper_rad
                .get(joint)
                .copied()
                .unwrap_or(f64::INFINITY);
            if q < lower_rad || q > upper_rad {
                return Err(invalid(
                    index,
                    Some(joint),
                    TrajectoryIssue::PositionLimit {
                        value_rad: q,
                        lower_rad,
                        upper_rad,
                    },
                ));
            }
            let limit_rad_s = limits
                .max_velocity_rad_s
                .get(joint)
                .copied()
                .unwrap_or(f64::INFINITY);
            if let Some(&v) = point.velocities_rad_s.get(joint)
                && v.abs() > limit_rad_s
            {
                return Err(invalid(
                    index,
                    Some(joint),
                    TrajectoryIssue::VelocityLimit {
                        value_rad_s: v.abs(),
                        limit_rad_s,
                    },
                ));
            }
            if let Some((t0, q0)) = previous
                && let Some(&q_prev) = q0.get(joint)
            {
                let average = ((q - q_prev) / (point.time_from_start_s - t0)).abs();
                if average > limit_rad_s {
                    return Err(invalid(
                        index,
                        Some(joint),
                        TrajectoryIssue::VelocityLimit {
                            value_rad_s: average,
                            limit_rad_s,
                        },
                    ));
                }
            }
        }
        previous = Some((point.time_from_start_s, &point.positions_rad));
    }
    Ok(())
}

/// Checks that the first point is within `tolerance_rad` (per joint) of `measured_rad`;
/// continuous joints compare modulo 2π (a path may be unwrapped past ±π).
pub(crate) fn check_start(
    trajectory: &JointTrajectory,
    limits: &JointLimits,
    measured_rad: &[f64],
    tolerance_rad: f64,
) -> Result<(), DriverError> {
    let Some(first) = trajectory.points.first() else {
        return Err(invalid(0, None, TrajectoryIssue::Empty));
    };
    for (joint, (&q, &m)) in first.positions_rad.iter().zip(measured_rad).enumerate() {
        let distance_rad = if limits.is_continuous(joint) {
            crate::angles::angular_distance(q, m)
        } else {
            (q - m).abs()
        };
        if distance_rad > tolerance_rad {
            return Err(invalid(
                0,
                Some(joint),
                TrajectoryIssue::StartMismatch {
                    distance_rad,
                    tolerance_rad,
                },
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::TrajectoryPoint;

    fn point(t: f64, q: Vec<f64>) -> TrajectoryPoint {
        TrajectoryPoint::without_velocities(t, q)
    }

    fn limits2() -> JointLimits {
        JointLimits {
            lower_rad: vec![f64::NEG_INFINITY, -1.0],
            upper_rad: vec![f64::INFINITY, 1.0],
            max_velocity_rad_s: vec![1.0, 1.0],
        }
    }

    #[test]
    fn structure_errors_name_point_and_joint() {
        let empty = JointTrajectory::default();
        assert!(matches!(
            check_structure(&empty, 2),
            Err(DriverError::InvalidTrajectory {
                issue: TrajectoryIssue::Empty,
                ..
            })
        ));
        let t = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.0]), point(0.0, vec![0.0, 0.0])],
        };
        assert!(matches!(
            check_structure(&t, 2),
            Err(DriverError::InvalidTrajectory {
                index: 1,
                issue: TrajectoryIssue::TimeNotIncreasing { .. },
                ..
            })
        ));
        let t = JointTrajectory {
            points: vec![point(0.0, vec![0.0, f64::NAN])],
        };
        assert_eq!(
            check_structure(&t, 2),
            Err(invalid(
                0,
                Some(1),
                TrajectoryIssue::NotFinite {
                    field: "positions_rad"
                }
            ))
        );
        let t = JointTrajectory {
            points: vec![point(0.0, vec![0.0])],
        };
        assert!(matches!(
            check_structure(&t, 2),
            Err(DriverError::InvalidTrajectory {
                issue: TrajectoryIssue::JointCount { got: 1, .. },
                ..
            })
        ));
    }

    #[test]
    fn limits_cover_position_given_and_average_velocity() {
        let over_position = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.0]), point(2.0, vec![0.0, 1.01])],
        };
        assert!(matches!(
            check_limits(&over_position, &limits2()),
            Err(DriverError::InvalidTrajectory {
                index: 1,
                joint: Some(1),
                issue: TrajectoryIssue::PositionLimit { .. }
            })
        ));
        let too_fast = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.0]), point(1.0, vec![1.5, 0.0])],
        };
        assert!(matches!(
            check_limits(&too_fast, &limits2()),
            Err(DriverError::InvalidTrajectory {
                index: 1,
                joint: Some(0),
                issue: TrajectoryIssue::VelocityLimit { .. }
            })
        ));
        let mut given = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.0])],
        };
        given.points[0].velocities_rad_s = vec![0.0, -1.2];
        assert!(check_limits(&given, &limits2()).is_err());
        let ok = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.0]), point(1.0, vec![0.9, -0.9])],
        };
        assert_eq!(check_limits(&ok, &limits2()), Ok(()));
    }

    #[test]
    fn start_must_match_measured() {
        let t = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.02])],
        };
        assert_eq!(check_start(&t, &limits2(), &[0.0, 0.015], 0.01), Ok(()));
        assert!(check_start(&t, &limits2(), &[0.0, 0.0], 0.01).is_err());
        // Joint 0 is continuous: 2π away is the same place; joint 1 is not.
        let two_pi = 2.0 * std::f64::consts::PI;
        assert_eq!(check_start(&t, &limits2(), &[two_pi, 0.02], 0.01), Ok(()));
        let t2 = JointTrajectory {
            points: vec![point(0.0, vec![0.0, 0.02 + two_pi])],
        };
        assert!(check_start(&t2, &limits2(), &[0.0, 0.02], 0.01).is_err());
    }
}
