//! Forward kinematics and the geometric Jacobian of a [`RobotModel`].
//!
//! Contract:
//! - `q` holds one angle (rad) per actuated joint, in chain order. These functions do not validate
//!   it (they sit in the inner loops of IK and planning): a missing entry reads as 0 and extra
//!   entries are ignored. Validate client input with [`RobotModel::check_joints`] first.
//! - Poses are `base_from_<link>`; the Jacobian maps joint rates to the tool frame's twist in the
//!   base frame, linear rows first: `[v; w] = J q'`, with `v` the velocity of the tool origin.
//! - No function here allocates.

use nalgebra::{Matrix6xX, UnitQuaternion};

use crate::math::{Pose, Vec3};
use crate::model::RobotModel;

/// The rotation of an actuated joint at angle `q` (rad).
#[inline]
pub(crate) fn joint_rotation(axis: &nalgebra::Unit<Vec3>, q: f64) -> UnitQuaternion<f64> {
    let (s, c) = (0.5 * q).sin_cos();
    let a = axis.as_ref();
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, s * a.x, s * a.y, s * a.z))
}

impl RobotModel {
    /// `base_from_tool` at `q`.
    pub fn tool_pose(&self, q: &[f64]) -> Pose {
        let mut base_from = Pose::identity();
        for (i, step) in self.actuated.iter().enumerate() {
            let qi = q.get(i).copied().unwrap_or(0.0);
            base_from *= step.prev_from_joint;
            base_from.rotation *= joint_rotation(&step.axis, qi);
        }
        base_from * self.last_from_tip
    }

    /// Writes `base_from_<link>` of every entry of [`RobotModel::link_names`] into `out` (which
    /// should have that length; extra entries are left alone, missing ones are not computed).
    pub fn link_frames_into(&self, q: &[f64], out: &mut [Pose]) {
        let mut base_from = Pose::identity();
        if let Some(first) = out.first_mut() {
            *first = base_from;
        }
        for (i, step) in self.steps.iter().enumerate() {
            base_from *= step.parent_from_joint;
            if let Some((joint, axis)) = &step.actuated {
                let qj = q.get(*joint).copied().unwrap_or(0.0);
                base_from.rotation *= joint_rotation(axis, qj);
            }
            match out.get_mut(i + 1) {
                Some(slot) => *slot = base_from,
                None => return,
            }
        }
    }

    /// `base_from_link` for every link at `q`, in a new vector: for set-up code (loops use
    /// [`Self::link_frames_into`], which allocates nothing).
    pub fn link_frames(&self, q: &[f64]) -> Vec<Pose> {
        let mut frames = vec![Pose::identity(); self.link_names().len()];
        self.link_frames_into(q, &mut frames);
        frames
    }

    /// The tool pose and the 6 x dof geometric Jacobian at `q`, written into `jac` (column-major,
    /// `6 * dof` entries; column `i` is `[a_i x (p_tool - p_i); a_i]`).
    pub(crate) fn tool_pose_and_jacobian(&self, q: &[f64], jac: &mut [f64]) -> Pose {
        let mut base_from = Pose::identity();
        // First pass: joint axes and origins into the Jacobian columns (origin in the linear
        // slots, patched once the tool position is known).
        for (i, step) in self.actuated.iter().enumerate() {
            let qi = q.get(i).copied().unwrap_or(0.0);
            base_from *= step.prev_from_joint;
            base_from.rotation *= joint_rotation(&step.axis, qi);
            let axis = base_from.rotation * step.axis.as_ref();
            let p = base_from.translation.vector;
            if let Some(col) = jac.get_mut(6 * i..6 * i + 6) {
                col.copy_from_slice(&[p.x, p.y, p.z, axis.x, axis.y, axis.z]);
            }
        }
        let base_from_tool = base_from * self.last_from_tip;
        let tool = base_from_tool.translation.vector;
        for col in jac.chunks_exact_mut(6).take(self.actuated.len()) {
            let r = tool - Vec3::new(col[0], col[1], col[2]);
            let a = Vec3::new(col[3], col[4], col[5]);
            let v = a.cross(&r);
            col[0] = v.x;
            col[1] = v.y;
            col[2] = v.z;
        }
        base_from_tool
    }

    /// The tool frame's geometric Jacobian at `q` into `out` (6 x dof; linear rows first, base
    /// frame). An `out` with the wrong column count is left as is.
    pub fn jacobian_into(&self, q: &[f64], out: &mut Matrix6xX<f64>) {
        if out.ncols() != self.dof() {
            return;
        }
        self.tool_pose_and_jacobian(q, out.as_mut_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::unit_quaternion_wxyz;

    fn reference() -> serde_json::Value {
        serde_json::from_str(include_str!("../data/gen3_fk_reference.json")).unwrap()
    }

    fn vec_of(v: &serde_json::Value) -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    }

    fn check(model: &RobotModel, key: Option<&str>) {
        let json = reference();
        let samples = json["samples"].as_array().unwrap();
        assert_eq!(samples.len(), 25);
        for s in samples {
            let q = vec_of(&s["joints_rad"]);
            let expected = match key {
                Some(k) => &s[k],
                None => s,
            };
            let p = vec_of(&expected["position_m"]);
            let w = vec_of(&expected["quat_wxyz"]);
            let rot = unit_quaternion_wxyz(w[0], w[1], w[2], w[3]).unwrap();
            let pose = model.tool_pose(&q);
            let dp = (pose.translation.vector - Vec3::new(p[0], p[1], p[2])).norm();
            let dr = pose.rotation.angle_to(&rot);
            assert!(dp < 1e-9, "{}: position off by {dp}", s["name"]);
            assert!(dr < 1e-9, "{}: rotation off by {dr}", s["name"]);
            // The frames pass agrees with the fast path.
            let mut frames = vec![Pose::identity(); model.link_names().len()];
            model.link_frames_into(&q, &mut frames);
            let last = frames.last().unwrap();
            assert!((last.translation.vector - pose.translation.vector).norm() < 1e-12);
            assert!(last.rotation.angle_to(&pose.rotation) < 1e-12);
        }
    }

    #[test]
    fn fk_matches_reference_without_gripper() {
        check(&RobotModel::gen3_no_gripper(), None);
    }

    #[test]
    fn fk_matches_reference_with_robotiq_2f85() {
        check(&RobotModel::gen3_robotiq_2f85(), Some("with_robotiq_2f_85"));
    }

    #[test]
    fn end_effector_frame_is_shared_by_both_variants() {
        let a = RobotModel::gen3_no_gripper();
        let b = RobotModel::gen3_robotiq_2f85();
        let q = [0.3, -0.5, 1.0, 1.2, -2.0, 0.7, 2.5];
        let mut fa = vec![Pose::identity(); 10];
        let mut fb = vec![Pose::identity(); 10];
        a.link_frames_into(&q, &mut fa);
        b.link_frames_into(&q, &mut fb);
        for k in 0..9 {
            assert!((fa[k].translation.vector - fb[k].translation.vector).norm() < 1e-15);
        }
        let offset = fb[9].translation.vector - fb[8].translation.vector;
        assert!((offset - fb[8].rotation * Vec3::new(0.0, 0.0, 0.12)).norm() < 1e-15);
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let model = RobotModel::gen3_robotiq_2f85();
        let json = reference();
        let h = 1e-6;
        let mut jac = Matrix6xX::zeros(7);
        for s in json["samples"].as_array().unwrap() {
            let q = vec_of(&s["joints_rad"]);
            model.jacobian_into(&q, &mut jac);
            for i in 0..7 {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[i] += h;
                qm[i] -= h;
                let (tp, tm) = (model.tool_pose(&qp), model.tool_pose(&qm));
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                // Angular rate: log of the relative rotation, in the base frame.
                let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                let col = jac.column(i);
                for k in 0..3 {
                    assert!((col[k] - v[k]).abs() < 1e-7, "v {i} {k}");
                    assert!((col[3 + k] - w[k]).abs() < 1e-7, "w {i} {k}");
                }
            }
        }
    }
}

#[cfg(test)]
mod proptests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The Jacobian is the derivative of FK everywhere, and every link frame is a proper rigid
        /// transform whose tool entry equals `tool_pose`.
        #[test]
        fn jacobian_is_the_fk_derivative(q in proptest::collection::vec(-3.2f64..3.2, 7)) {
            let model = RobotModel::gen3_robotiq_2f85();
            let mut jac = Matrix6xX::zeros(7);
            model.jacobian_into(&q, &mut jac);
            let h = 1e-6;
            for i in 0..7 {
                let (mut qp, mut qm) = (q.clone(), q.clone());
                qp[i] += h;
                qm[i] -= h;
                let (tp, tm) = (model.tool_pose(&qp), model.tool_pose(&qm));
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for k in 0..3 {
                    prop_assert!((jac[(k, i)] - v[k]).abs() < 1e-7);
                    prop_assert!((jac[(3 + k, i)] - w[k]).abs() < 1e-7);
                }
            }
            let frames = model.link_frames(&q);
            for f in &frames {
                prop_assert!((f.rotation.quaternion().norm() - 1.0).abs() < 1e-12);
            }
            let tool = model.tool_pose(&q);
            prop_assert!((frames[9].translation.vector - tool.translation.vector).norm() < 1e-12);
        }
    }
}
