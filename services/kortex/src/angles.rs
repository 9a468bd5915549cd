//! Angle conventions at the Kortex boundary: the robot speaks degrees in [0, 360), holoplan
//! radians. Every joint is converted in both directions (230° is -130°).

use std::f64::consts::PI;

/// Radians (any value) to Kortex degrees in [0, 360).
pub fn radians_to_kortex_degrees(angle_rad: f64) -> f64 {
    let deg = angle_rad.to_degrees().rem_euclid(360.0);
    // rem_euclid can round up to exactly 360.0 for tiny negative inputs.
    if deg >= 360.0 { 0.0 } else { deg }
}

/// Degrees (any value, e.g. Kortex's [0, 360)) to radians in (-π, π].
pub fn degrees_to_radians_signed(angle_deg: f64) -> f64 {
    let mut deg = angle_deg.rem_euclid(360.0);
    if deg > 180.0 {
        deg -= 360.0;
    }
    let rad = deg.to_radians();
    if rad <= -PI { rad + 2.0 * PI } else { rad }
}

pub(crate) use holoplan_math::wrap_pi;

/// Absolute difference of two angles modulo 2π, in [0, π].
pub(crate) fn angular_distance(a_rad: f64, b_rad: f64) -> f64 {
    wrap_pi(a_rad - b_rad).abs()
}

/// Degrees to radians, choosing the representative (mod 2π) nearest to `near_rad`: used for
/// continuous joints along a path so that a trajectory is unwrapped, not wrapped.
pub(crate) fn degrees_to_radians_near(angle_deg: f64, near_rad: f64) -> f64 {
    let base = degrees_to_radians_signed(angle_deg);
    let turns = ((near_rad - base) / (2.0 * PI)).round();
    base + turns * 2.0 * PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn two_hundred_thirty_degrees_is_minus_one_thirty() {
        assert!((degrees_to_radians_signed(230.0) - (-130f64).to_radians()).abs() < 1e-12);
        assert!((radians_to_kortex_degrees((-130f64).to_radians()) - 230.0).abs() < 1e-9);
        assert_eq!(radians_to_kortex_degrees(0.0), 0.0);
        assert!((degrees_to_radians_signed(180.0) - PI).abs() < 1e-12);
        assert!((radians_to_kortex_degrees(-PI) - 180.0).abs() < 1e-9);
        assert_eq!(radians_to_kortex_degrees(-1e-300), 0.0);
    }

    #[test]
    fn wrap_and_distance() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(0.2).to_bits(), 0.2f64.to_bits());
        assert_eq!(wrap_pi(-PI), PI);
        assert!((wrap_pi(3.5) - (3.5 - 2.0 * PI)).abs() < 1e-12);
        assert!((angular_distance(3.1, -3.1) - (2.0 * PI - 6.2)).abs() < 1e-12);
    }

    #[test]
    fn near_unwraps_continuous_joints() {
        // 200.5° is -159.5°, but next to 3.0 rad it is 3.4994 rad.
        let rad = degrees_to_radians_near(200.5, 3.0);
        assert!((rad - 200.5f64.to_radians()).abs() < 1e-12);
        let rad = degrees_to_radians_near(10.0, -6.0);
        assert!((rad - (10f64.to_radians() - 2.0 * PI)).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn round_trip_preserves_angle_mod_two_pi(rad in -20.0f64..20.0) {
            let deg = radians_to_kortex_degrees(rad);
            prop_assert!((0.0..360.0).contains(&deg));
            let back = degrees_to_radians_signed(deg);
            prop_assert!(back > -PI && back <= PI);
            let diff = (back - rad).rem_euclid(2.0 * PI);
            prop_assert!(diff < 1e-9 || (2.0 * PI - diff) < 1e-9);
            let near = degrees_to_radians_near(deg, rad);
            prop_assert!((near - rad).abs() < 1e-9);
        }
    }
}
