//! The weighted least-squares rigid fit (Kabsch, with Umeyama's reflection fix and scale
//! diagnostic) of a selection of correspondences.
//!
//! Contract: given correspondences `world -> base` with positive weights, [`fit_selection`] returns
//! the proper rotation `R` (det = +1) and translation `t` minimising
//! `sum_i w_i |R a_i + t - b_i|^2` (no scale), plus the singular values of the weighted
//! cross-covariance (m^2, descending) that the caller judges degeneracy by, and the Umeyama
//! best-fit scale as a diagnostic only.
//!
//! A pose correspondence counts as six virtual points at `+-L` along each of its axes, each of
//! weight `w / 6` (`L` = the lever arm). Their centroid is the pose's origin, so a pose weighs its
//! origin exactly like a point pair of the same weight, and adds `w L^2 / 3 * R_w R_b^T` to the
//! cross-covariance and `w L^2` to the world spread. The six points are never materialised.

use nalgebra::{Matrix3, Rotation3, SVD, Translation3, UnitQuaternion};

use crate::math::{Pose, Real, Vec3};

/// One correspondence between the headset world and the robot base, validated and with its
/// weight normalised to (0, 1].
#[derive(Debug, Clone, Copy)]
pub(super) enum Correspondence {
    /// A point pair.
    Point {
        world_m: Vec3,
        base_m: Vec3,
        weight: Real,
    },
    /// A pose pair; `cross_m2` is `L^2 / 3 * R_w R_b^T`, `lever_m2` is `L^2`.
    Pose {
        world_from_x: Pose,
        base_from_x: Pose,
        weight: Real,
        cross_m2: Matrix3<Real>,
        lever_m2: Real,
    },
}

impl Correspondence {
    pub(super) fn point(world_m: Vec3, base_m: Vec3, weight: Real) -> Self {
        Self::Point {
            world_m,
            base_m,
            weight,
        }
    }

    pub(super) fn pose(world_from_x: Pose, base_from_x: Pose, weight: Real, lever_m: Real) -> Self {
        let lever_m2 = lever_m * lever_m;
        let cross_m2 = world_from_x.rotation.to_rotation_matrix().into_inner()
            * base_from_x
                .rotation
                .to_rotation_matrix()
                .into_inner()
                .transpose()
            * (lever_m2 / 3.0);
        Self::Pose {
            world_from_x,
            base_from_x,
            weight,
            cross_m2,
            lever_m2,
        }
    }

    /// (world origin, base origin, weight).
    fn origins(&self) -> (Vec3, Vec3, Real) {
        match self {
            Self::Point {
                world_m,
                base_m,
                weight,
            } => (*world_m, *base_m, *weight),
            Self::Pose {
                world_from_x,
                base_from_x,
                weight,
                ..
            } => (
                world_from_x.translation.vector,
                base_from_x.translation.vector,
                *weight,
            ),
        }
    }

    /// Position residual (m) and, for a pose, rotation residual (rad; 0 for a point) under
    /// `base_from_world`.
    pub(super) fn residual(&self, base_from_world: &Pose) -> (Real, Real) {
        match self {
            Self::Point {
                world_m, base_m, ..
            } => {
                let predicted =
                    base_from_world.rotation * world_m + base_from_world.translation.vector;
                ((predicted - base_m).norm(), 0.0)
            }
            Self::Pose {
                world_from_x,
                base_from_x,
                ..
            } => {
                let predicted = base_from_world * world_from_x;
                (
                    (predicted.translation.vector - base_from_x.translation.vector).norm(),
                    predicted.rotation.angle_to(&base_from_x.rotation),
                )
            }
        }
    }
}

/// The result of one rigid fit.
#[derive(Debug, Clone, Copy)]
pub(super) struct RigidFit {
    pub(super) base_from_world: Pose,
    /// Singular values of the weight-normalised cross-covariance, m^2, descending.
    pub(super) singular_values_m2: [Real; 3],
    /// Umeyama's best-fit scale (1 for consistent units and handedness).
    pub(super) scale: Real,
    /// The unconstrained orthogonal optimum was a reflection and was turned into a rotation.
    pub(super) reflection_fixed: bool,
}

/// The SVD did not converge (only non-finite input could cause it; input is validated).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct SvdFailed;

/// Iteration cap of the 3x3 SVD; it converges in a handful of sweeps for finite input.
const SVD_MAX_ITERATIONS: usize = 1_000;

/// Fits the selected correspondences (`selection` yields indices into `all`; it is walked twice,
/// hence `Clone`). The selection must have a positive total weight.
pub(super) fn fit_selection<I>(all: &[Correspondence], selection: I) -> Result<RigidFit, SvdFailed>
where
    I: Iterator<Item = usize> + Clone,
{
    // Two passes (centroids, then centred sums) rather than raw moments: the clouds may sit
    // metres from the origin while spreading centimetres, and raw moments would cancel badly.
    let mut total_weight = 0.0;
    let mut world_sum = Vec3::zeros();
    let mut base_sum = Vec3::zeros();
    for c in selection.clone().filter_map(|i| all.get(i)) {
        let (a, b, w) = c.origins();
        total_weight += w;
        world_sum += a * w;
        base_sum += b * w;
    }
    if total_weight.is_nan() || total_weight <= 0.0 {
        return Err(SvdFailed);
    }
    let world_centroid = world_sum / total_weight;
    let base_centroid = base_sum / total_weight;

    let mut cross = Matrix3::zeros();
    let mut world_spread_m2 = 0.0;
    for c in selection.filter_map(|i| all.get(i)) {
        let (a, b, w) = c.origins();
        let da = a - world_centroid;
        let db = b - base_centroid;
        cross += (da * db.transpose()) * w;
        world_spread_m2 += w * da.norm_squared();
        if let Correspondence::Pose {
            cross_m2, lever_m2, ..
        } = c
        {
            cross += cross_m2 * w;
            world_spread_m2 += w * lever_m2;
        }
    }
    cross /= total_weight;
    world_spread_m2 /= total_weight;

    let (u, s, v) = svd_sorted(cross).ok_or(SvdFailed)?;
    // cross = U S V^T maximises tr(R cross) at R = V U^T; if that is a reflection, flip the axis
    // of the smallest singular value (Umeyama 1991).
    let reflection_fixed = u.determinant() * v.determinant() < 0.0;
    let d = if reflection_fixed { -1.0 } else { 1.0 };
    let mut v_d = v;
    v_d.column_mut(2).scale_mut(d);
    let r = v_d * u.transpose();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = base_centroid - rotation * world_centroid;
    let scale = if world_spread_m2 > 0.0 {
        (s[0] + s[1] + d * s[2]) / world_spread_m2
    } else {
        Real::NAN
    };
    Ok(RigidFit {
        base_from_world: Pose::from_parts(Translation3::from(translation), rotation),
        singular_values_m2: s,
        scale,
        reflection_fixed,
    })
}

/// `m = U diag(s) V^T` with `s` descending. nalgebra's 3x3 SVD (eigen-decomposition of
/// `m^T m`, then QR) orders its columns by norm before the QR, so values at rounding level (a
/// rank-deficient `m`) can come out of order; the reflection fix needs the smallest last, so
/// sort here (a stable sort: ties keep nalgebra's order, deterministically).
fn svd_sorted(m: Matrix3<Real>) -> Option<(Matrix3<Real>, [Real; 3], Matrix3<Real>)> {
    let svd = SVD::try_new(m, true, true, Real::EPSILON, SVD_MAX_ITERATIONS)?;
    let (u, v) = (svd.u?, svd.v_t?.transpose());
    let values = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| values[j].total_cmp(&values[i]));
    let mut u_sorted = Matrix3::zeros();
    let mut v_sorted = Matrix3::zeros();
    let mut s = [0.0; 3];
    for (to, &from) in order.iter().enumerate() {
        u_sorted.set_column(to, &u.column(from));
        v_sorted.set_column(to, &v.column(from));
        s[to] = values[from];
    }
    Some((u_sorted, s, v_sorted))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn reconstructs(m: Matrix3<Real>) {
        let (u, s, v) = svd_sorted(m).unwrap();
        let back = u * Matrix3::from_diagonal(&Vector3::from(s)) * v.transpose();
        assert!(
            (back - m).norm() <= 1e-12 * (1.0 + m.norm()),
            "{m} -> {back}"
        );
        assert!(s[0] >= s[1] && s[1] >= s[2] && s[2] >= 0.0, "{s:?}");
        assert!((u.transpose() * u - Matrix3::identity()).norm() < 1e-12);
        assert!((v.transpose() * v - Matrix3::identity()).norm() < 1e-12);
    }

    /// nalgebra's 3x3 SVD goes through an eigen-decomposition of `M^T M` and a QR; the fit relies
    /// on `U S V^T == M` with non-negative, descending singular values even for the awkward
    /// matrices the fit produces: rotations (equal singular values, from pose pairs), reflections, rank 1 and 2.
    #[test]
    fn svd_reconstructs_the_fit_s_awkward_matrices() {
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), 2.0).into_inner();
        reconstructs(rot);
        reconstructs(-rot);
        reconstructs(rot * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0)));
        reconstructs(Matrix3::identity());
        reconstructs(-Matrix3::identity());
        reconstructs(Matrix3::zeros());
        let a = Vector3::new(0.3, -0.2, 0.9);
        let b = Vector3::new(-0.5, 0.1, 0.4);
        reconstructs(a * b.transpose());
        reconstructs(a * b.transpose() + b * a.transpose() * 0.5);
        reconstructs(Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0));
        for k in 0..50 {
            let angle = 0.13 * k as Real;
            let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, angle.sin(), angle.cos()));
            let r = Rotation3::from_axis_angle(&axis, angle).into_inner();
            reconstructs(r);
            reconstructs(r * Matrix3::from_diagonal(&Vector3::new(0.3, 0.2, 1e-9)));
            reconstructs(r * Matrix3::from_diagonal(&Vector3::new(-0.3, 0.3, 0.0)));
        }
    }
}
