//! Converting a client's world coordinates to the core's right-handed frame and back.
//!
//! Contract: a session declares its client's [`Handedness`] once. [`Handedness::RightHanded`]
//! passes everything through untouched. [`Handedness::UnityLeftHanded`] (Unity: x right, y up,
//! z forward, left-handed) maps on entry
//!
//! - point `(x, y, z)_unity -> (z, -x, y)` (forward, left, up: a right-handed frame with z up),
//! - quaternion `(w, x, y, z)_unity -> (w, -z, x, -y)`,
//!
//! and back on output by the inverse maps, `(x, y, z) -> (-y, z, x)` and
//! `(w, x, y, z) -> (w, y, -z, -x)`. Every map is a permutation with sign flips, so conversions
//! and round trips are bit-exact (no renormalisation, no rounding).
//!
//! # Why the two maps agree
//! The point map is the matrix [`UNITY_TO_RIGHT_HANDED`] `M` (rows `(0,0,1), (-1,0,0),
//! (0,1,0)`), det M = -1: it flips handedness, as it must. Unity builds the rotation matrix `R_u`
//! of a quaternion with the ordinary Hamilton formula applied to its own coordinates, so the same
//! physical rotation in our frame is `R = M R_u M^-1`. Writing `M = -P` with `P` a proper
//! rotation, `M R_u M^-1 = P R_u P^-1`: the rotation by the same angle about the axis `P a`
//! where `a` is `R_u`'s axis; `P (x, y, z) = (-z, x, -y)`, which is the quaternion map above.
//! (Equivalently the axis is `-M a`: a pseudo-vector picks up the sign of det M.) The tests
//! check this numerically and on the design's vectors: point (1, 2, 3) -> (3, -1, 2); +90 deg
//! about Unity's up axis -> -90 deg about z (forward turns right in both frames).
//!
//! A pose converts by converting its position and its quaternion. That is a change of basis
//! applied to both the world and the pose's own frame, so the converted hologram's local axes are
//! also the `M`-images of its Unity axes: whoever aligns a hologram with a physical frame must
//! model the hologram in the same convention.

use nalgebra::{Matrix3, Quaternion, Translation3, UnitQuaternion};

use crate::math::{Point, Pose, Real};

/// The handedness convention of a client's world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, PartialOrd, Ord)]
pub enum Handedness {
    /// Already right-handed: no conversion (the default).
    #[default]
    RightHanded,
    /// Unity: left-handed, x right, y up, z forward.
    UnityLeftHanded,
}

/// The point map from Unity to the right-handed frame as a matrix (det = -1).
pub const UNITY_TO_RIGHT_HANDED: Matrix3<Real> = Matrix3::new(
    0.0, 0.0, 1.0, //
    -1.0, 0.0, 0.0, //
    0.0, 1.0, 0.0,
);

impl Handedness {
    /// A client point (m) in the right-handed frame.
    pub fn point_to_right_handed(self, p: Point) -> Point {
        match self {
            Self::RightHanded => p,
            Self::UnityLeftHanded => Point::new(p.z, -p.x, p.y),
        }
    }

    /// A right-handed point (m) in the client's convention.
    pub fn point_from_right_handed(self, p: Point) -> Point {
        match self {
            Self::RightHanded => p,
            Self::UnityLeftHanded => Point::new(-p.y, p.z, p.x),
        }
    }

    /// A client quaternion `[w, x, y, z]` in the right-handed frame. Works on the raw
    /// components, so it can run before validation ([`crate::math::unit_quaternion_wxyz`]).
    pub fn quaternion_wxyz_to_right_handed(self, [w, x, y, z]: [Real; 4]) -> [Real; 4] {
        match self {
            Self::RightHanded => [w, x, y, z],
            Self::UnityLeftHanded => [w, -z, x, -y],
        }
    }

    /// A right-handed quaternion `[w, x, y, z]` in the client's convention.
    pub fn quaternion_wxyz_from_right_handed(self, [w, x, y, z]: [Real; 4]) -> [Real; 4] {
        match self {
            Self::RightHanded => [w, x, y, z],
            Self::UnityLeftHanded => [w, y, -z, -x],
        }
    }

    /// A client pose (position and rotation in its convention) in the right-handed frame.
    pub fn pose_to_right_handed(self, pose: &Pose) -> Pose {
        self.map_pose(
            pose,
            Self::point_to_right_handed,
            Self::quaternion_wxyz_to_right_handed,
        )
    }

    /// A right-handed pose in the client's convention.
    pub fn pose_from_right_handed(self, pose: &Pose) -> Pose {
        self.map_pose(
            pose,
            Self::point_from_right_handed,
            Self::quaternion_wxyz_from_right_handed,
        )
    }

    fn map_pose(
        self,
        pose: &Pose,
        point: fn(Self, Point) -> Point,
        quaternion: fn(Self, [Real; 4]) -> [Real; 4],
    ) -> Pose {
        let q = pose.rotation.quaternion();
        let [w, x, y, z] = quaternion(self, [q.w, q.i, q.j, q.k]);
        let position = point(self, Point::from(pose.translation.vector));
        // A signed permutation of a unit quaternion's components is unit: no renormalisation,
        // so the map stays bit-exact.
        Pose::from_parts(
            Translation3::from(position.coords),
            UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;
    use nalgebra::{Rotation3, Vector3};
    use proptest::prelude::*;

    const UNITY: Handedness = Handedness::UnityLeftHanded;

    fn bits3(p: &Point) -> [u64; 3] {
        [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
    }

    fn bits4(q: &[Real; 4]) -> [u64; 4] {
        q.map(Real::to_bits)
    }

    /// Unity's `rotation * v`: the Hamilton rotation applied in Unity's own coordinates.
    fn unity_rotate(q: [Real; 4], v: Vec3) -> Vec3 {
        let [w, x, y, z] = q;
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)) * v
    }

    // 0.7071 is the design's test vector as written, not an approximation of 1/sqrt(2) to fix.
    #[allow(clippy::approx_constant)]
    #[test]
    fn design_test_vectors() {
        let p = UNITY.point_to_right_handed(Point::new(1.0, 2.0, 3.0));
        assert_eq!(bits3(&p), bits3(&Point::new(3.0, -1.0, 2.0)));
        assert_eq!(
            bits3(&UNITY.point_from_right_handed(Point::new(3.0, -1.0, 2.0))),
            bits3(&Point::new(1.0, 2.0, 3.0))
        );
        let h = 0.7071;
        // Exact (==, not bits: the map negates a zero into -0.0, which is the same number).
        let q = UNITY.quaternion_wxyz_to_right_handed([h, 0.0, h, 0.0]);
        assert_eq!(q, [h, 0.0, 0.0, -h]);
        assert_eq!(
            UNITY.quaternion_wxyz_from_right_handed([h, 0.0, 0.0, -h]),
            [h, 0.0, h, 0.0]
        );
        // That is -90 deg about z: forward (x) turns right (-y).
        let [w, x, y, z] = q;
        let r = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -90f64.to_radians());
        assert!(r.angle_to(&expected) < 1e-4);
        assert!((r * Vector3::x() - (-Vector3::y())).norm() < 1e-4);
        // And in Unity, +90 deg about up turns forward (z) to the right (x).
        let forward = unity_rotate([h, 0.0, h, 0.0], Vector3::z());
        assert!((forward - Vector3::x()).norm() < 1e-4);
    }

    #[test]
    fn right_handed_is_the_identity() {
        let h = Handedness::default();
        assert_eq!(h, Handedness::RightHanded);
        let p = Point::new(-0.0, 1.5, -2.25);
        assert_eq!(bits3(&h.point_to_right_handed(p)), bits3(&p));
        assert_eq!(bits3(&h.point_from_right_handed(p)), bits3(&p));
        let q = [0.5, -0.5, 0.5, -0.5];
        assert_eq!(bits4(&h.quaternion_wxyz_to_right_handed(q)), bits4(&q));
        assert_eq!(bits4(&h.quaternion_wxyz_from_right_handed(q)), bits4(&q));
    }

    #[test]
    fn the_point_map_is_the_matrix_and_flips_handedness() {
        assert_eq!(UNITY_TO_RIGHT_HANDED.determinant(), -1.0);
        let p = Point::new(0.3, -1.7, 2.9);
        assert_eq!(
            bits3(&UNITY.point_to_right_handed(p)),
            bits3(&Point::from(UNITY_TO_RIGHT_HANDED * p.coords))
        );
        // Unity's axes: right -> -y (right of forward), up -> z, forward -> x.
        assert_eq!(UNITY_TO_RIGHT_HANDED * Vector3::x(), -Vector3::y());
        assert_eq!(UNITY_TO_RIGHT_HANDED * Vector3::y(), Vector3::z());
        assert_eq!(UNITY_TO_RIGHT_HANDED * Vector3::z(), Vector3::x());
    }

    fn quaternion() -> impl Strategy<Value = [Real; 4]> {
        prop::array::uniform4(-1.0f64..1.0)
            .prop_filter("non-zero", |q| q.iter().map(|c| c * c).sum::<Real>() > 0.01)
            .prop_map(|q| {
                let n = q.iter().map(|c| c * c).sum::<Real>().sqrt();
                q.map(|c| c / n)
            })
    }

    proptest! {
        /// The quaternion map equals conjugation by the point map: `R = M R_u M^-1`.
        #[test]
        fn quaternion_map_is_the_change_of_basis(q in quaternion()) {
            let [w, x, y, z] = q;
            let r_u = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
                .to_rotation_matrix()
                .into_inner();
            let m = UNITY_TO_RIGHT_HANDED;
            let conjugated = m * r_u * m.try_inverse().unwrap();
            let [w, x, y, z] = UNITY.quaternion_wxyz_to_right_handed(q);
            let r = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
                .to_rotation_matrix()
                .into_inner();
            prop_assert!((r - conjugated).norm() < 1e-12);
            // A proper rotation stays proper.
            prop_assert!((Rotation3::from_matrix_unchecked(r).matrix().determinant() - 1.0).abs() < 1e-12);
        }

        /// Converting a pose and applying it to a converted point equals converting the
        /// transformed point.
        #[test]
        fn pose_conversion_commutes_with_applying_the_pose(
            q in quaternion(),
            t in prop::array::uniform3(-5.0f64..5.0),
            p in prop::array::uniform3(-5.0f64..5.0),
        ) {
            let [w, x, y, z] = q;
            let pose_u = Pose::from_parts(
                Vec3::from(t).into(),
                UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)),
            );
            let p_u = Point::from(Vec3::from(p));
            let transformed_u = Point::from(unity_rotate(q, p_u.coords) + Vec3::from(t));
            let lhs = UNITY.pose_to_right_handed(&pose_u) * UNITY.point_to_right_handed(p_u);
            let rhs = UNITY.point_to_right_handed(transformed_u);
            prop_assert!((lhs - rhs).norm() < 1e-12);
            // And back: applying the converted-back pose in Unity coordinates.
            let back = UNITY.pose_from_right_handed(&UNITY.pose_to_right_handed(&pose_u));
            prop_assert!((back * p_u - transformed_u).norm() < 1e-12);
        }

        /// Round trips are bit-exact in both directions.
        #[test]
        fn round_trips_are_bit_exact(
            q in prop::array::uniform4(-2.0f64..2.0),
            p in prop::array::uniform3(-1e3f64..1e3),
        ) {
            let p = Point::from(Vec3::from(p));
            prop_assert_eq!(bits3(&UNITY.point_from_right_handed(UNITY.point_to_right_handed(p))), bits3(&p));
            prop_assert_eq!(bits3(&UNITY.point_to_right_handed(UNITY.point_from_right_handed(p))), bits3(&p));
            prop_assert_eq!(bits4(&UNITY.quaternion_wxyz_from_right_handed(UNITY.quaternion_wxyz_to_right_handed(q))), bits4(&q));
            prop_assert_eq!(bits4(&UNITY.quaternion_wxyz_to_right_handed(UNITY.quaternion_wxyz_from_right_handed(q))), bits4(&q));
            let n = q.iter().map(|c| c * c).sum::<Real>().sqrt();
            prop_assume!(n > 0.1);
            let [w, x, y, z] = q.map(|c| c / n);
            let pose = Pose::from_parts(p.coords.into(), UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z)));
            let back = UNITY.pose_from_right_handed(&UNITY.pose_to_right_handed(&pose));
            prop_assert_eq!(bits3(&Point::from(back.translation.vector)), bits3(&p));
            let (a, b) = (back.rotation.quaternion(), pose.rotation.quaternion());
            prop_assert_eq!(bits4(&[a.w, a.i, a.j, a.k]), bits4(&[b.w, b.i, b.j, b.k]));
        }
    }
}
