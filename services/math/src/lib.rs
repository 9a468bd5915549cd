//! holoplan's scalar and pose types, shared by the core (`holoplan-planner`), the wire
//! (`holoplan-proto`) and the driver (`holoplan-kortex`), the validation of quaternions on entry,
//! angle wrapping, and the Gen3 home configuration (here so that the planner's model and the
//! driver's simulated arm, which must not depend on each other, start from the same one). A leaf:
//! it depends on nalgebra alone.
//!
//! Every pose is an `Isometry3<f64>` named `<to>_from_<from>` (so `base_from_tool * p_tool` is
//! `p_base`). Quaternions are Hamilton (w, x, y, z). A quaternion arriving from outside is
//! normalised on entry; zero, non-finite, or a norm far from 1 is rejected, because such a value is
//! almost always a client bug (wrong field order, degrees, uninitialised memory) rather than a
//! rotation.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// The scalar of the core.
pub type Real = f64;
/// A rigid transform `a_from_b`.
pub type Pose = Isometry3<Real>;
/// A point in some frame, metres.
pub type Point = Point3<Real>;
/// A vector in some frame.
pub type Vec3 = Vector3<Real>;

/// Gen3 home configuration (rad): Kinova's 0, 15, 180, 230, 0, 55, 90 degrees, joint 4 written as
/// -130 degrees (the only representative inside its limit).
pub const GEN3_HOME_RAD: [Real; 7] = [
    0.0,
    0.2617993877991494,
    PI,
    -2.2689280275926285,
    0.0,
    0.9599310885968813,
    std::f64::consts::FRAC_PI_2,
];

/// How far from 1 the norm of an incoming quaternion may be before it is rejected.
pub const QUATERNION_NORM_TOLERANCE: Real = 1e-3;

/// Why an incoming quaternion was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum QuaternionError {
    /// A component is NaN or infinite.
    #[error("must be finite")]
    NonFinite,
    /// All four components are (near) zero.
    #[error("must not be zero")]
    Zero,
    /// The norm is far from 1.
    #[error("must have norm 1 (got {norm}, tolerance {tolerance})")]
    NotUnit {
        /// The norm that arrived.
        norm: Real,
        /// The allowed distance from 1.
        tolerance: Real,
    },
}

/// Normalises a Hamilton quaternion given as (w, x, y, z), refusing zero, non-finite and
/// non-unit input (see [`QUATERNION_NORM_TOLERANCE`]).
pub fn unit_quaternion_wxyz(
    w: Real,
    x: Real,
    y: Real,
    z: Real,
) -> Result<UnitQuaternion<Real>, QuaternionError> {
    if ![w, x, y, z].iter().all(|c| c.is_finite()) {
        return Err(QuaternionError::NonFinite);
    }
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if norm < 1e-12 {
        return Err(QuaternionError::Zero);
    }
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(QuaternionError::NotUnit {
            norm,
            tolerance: QUATERNION_NORM_TOLERANCE,
        });
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Builds a pose from a position (m) and a validated rotation.
pub fn pose_from_parts(position_m: Vec3, rotation: UnitQuaternion<Real>) -> Pose {
    Isometry3::from_parts(Translation3::from(position_m), rotation)
}

/// The (w, x, y, z) components of a rotation, sign fixed so that w >= 0 (a canonical form for
/// output; both signs denote the same rotation).
pub fn wxyz_canonical(rotation: &UnitQuaternion<Real>) -> [Real; 4] {
    let q = rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// The angle (rad) of the rotation taking `a` to `b`, in [0, pi].
pub fn rotation_distance_rad(a: &UnitQuaternion<Real>, b: &UnitQuaternion<Real>) -> Real {
    a.angle_to(b)
}

/// `angle_rad` wrapped into (-π, π]. An angle already in range is returned bit for bit (the
/// arithmetic would round it): wrapping a joint angle twice, or one that needs no wrapping,
/// changes nothing.
pub fn wrap_pi(angle_rad: Real) -> Real {
    if angle_rad > -PI && angle_rad <= PI {
        return angle_rad;
    }
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    if wrapped <= -PI {
        wrapped + TAU
    } else {
        wrapped
    }
}

/// The value of a continuous joint's `angle_rad` (plus a whole number of turns) nearest
/// `reference_rad`: how a solved angle is unwrapped so that a joint path does not jump by a
/// turn between neighbouring samples. Exact for an angle already within half a turn (no turn
/// is added: `round` gives 0).
pub fn nearest_turn(angle_rad: Real, reference_rad: Real) -> Real {
    angle_rad + TAU * ((reference_rad - angle_rad) / TAU).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_turn_adds_whole_turns_towards_the_reference() {
        assert_eq!(nearest_turn(0.3, 0.1).to_bits(), 0.3f64.to_bits());
        assert!((nearest_turn(0.3, 2.0 * TAU) - (0.3 + 2.0 * TAU)).abs() < 1e-12);
        assert!((nearest_turn(3.0, -3.0) - (3.0 - TAU)).abs() < 1e-12);
        for k in 0..200 {
            let (a, r) = (
                (k as Real * 0.37).sin() * 20.0,
                (k as Real * 0.11).cos() * 20.0,
            );
            let n = nearest_turn(a, r);
            assert!((n - r).abs() <= PI + 1e-9, "{a} {r} {n}");
            assert!((((n - a) / TAU).round() * TAU - (n - a)).abs() < 1e-9);
        }
    }

    #[test]
    fn wrap_pi_is_half_open_and_keeps_in_range_bits() {
        assert_eq!(wrap_pi(PI).to_bits(), PI.to_bits());
        assert_eq!(wrap_pi(-PI).to_bits(), PI.to_bits());
        assert_eq!(wrap_pi(0.25).to_bits(), 0.25f64.to_bits());
        assert_eq!(wrap_pi(-0.1).to_bits(), (-0.1f64).to_bits());
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_pi(3.5) - (3.5 - TAU)).abs() < 1e-12);
        assert!((wrap_pi(-7.0) - (-7.0 + TAU)).abs() < 1e-12);
    }

    #[test]
    fn accepts_and_normalises_near_unit() {
        let q = unit_quaternion_wxyz(1.0005, 0.0, 0.0, 0.0).unwrap();
        assert_eq!(q.quaternion().w.to_bits(), 1.0f64.to_bits());
    }

    #[test]
    fn rejects_zero_nan_and_far_from_unit() {
        assert_eq!(
            unit_quaternion_wxyz(0.0, 0.0, 0.0, 0.0),
            Err(QuaternionError::Zero)
        );
        assert_eq!(
            unit_quaternion_wxyz(Real::NAN, 0.0, 0.0, 0.0),
            Err(QuaternionError::NonFinite)
        );
        assert!(matches!(
            unit_quaternion_wxyz(2.0, 0.0, 0.0, 0.0),
            Err(QuaternionError::NotUnit { .. })
        ));
    }

    #[test]
    fn canonical_sign() {
        let q = unit_quaternion_wxyz(-0.5, 0.5, 0.5, 0.5).unwrap();
        assert_eq!(wxyz_canonical(&q), [0.5, -0.5, -0.5, -0.5]);
    }
}
