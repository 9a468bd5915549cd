//! Synthetic calibration data for tests: seeded ChaCha8 noise (Box–Muller normals), random
//! rotations, point clouds over a 1 m robot workspace.

use nalgebra::{Quaternion, UnitQuaternion};
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

use super::{PointPair, PosePair};
use crate::math::{Point, Pose, Real, Vec3};

/// The paper's HoloLens placement noise: 5 mm isotropic (per axis).
pub(crate) const SIGMA_M: Real = 0.005;

/// A seeded source of test randomness.
pub(crate) struct Noise(ChaCha8Rng);

impl Noise {
    pub(crate) fn new(seed: u64) -> Self {
        Self(ChaCha8Rng::seed_from_u64(seed))
    }

    /// Uniform in [0, 1).
    pub(crate) fn unit(&mut self) -> Real {
        (self.0.next_u64() >> 11) as Real * (1.0 / (1u64 << 53) as Real)
    }

    pub(crate) fn uniform(&mut self, lo: Real, hi: Real) -> Real {
        lo + (hi - lo) * self.unit()
    }

    /// Standard normal by Box–Muller (one of the pair; simplicity over speed).
    pub(crate) fn normal(&mut self) -> Real {
        // 1 - unit() is in (0, 1], so the log is finite.
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    pub(crate) fn normal_vec(&mut self, sigma: Real) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal()) * sigma
    }

    /// A uniformly random rotation (normalised 4D Gaussian).
    pub(crate) fn rotation(&mut self) -> UnitQuaternion<Real> {
        loop {
            let q = Quaternion::new(self.normal(), self.normal(), self.normal(), self.normal());
            if q.norm() > 1e-3 {
                return UnitQuaternion::from_quaternion(q);
            }
        }
    }

    /// A random `base_from_world`: any rotation, translation within 3 m.
    pub(crate) fn transform(&mut self) -> Pose {
        let t = Vec3::new(
            self.uniform(-3.0, 3.0),
            self.uniform(-3.0, 3.0),
            self.uniform(-3.0, 3.0),
        );
        Pose::from_parts(t.into(), self.rotation())
    }

    /// A point of the robot's 1 m workspace cube in f_0 (centred 0.5 m in front, 0.4 m up).
    pub(crate) fn workspace_point(&mut self) -> Point {
        Point::new(
            self.uniform(0.0, 1.0),
            self.uniform(-0.5, 0.5),
            self.uniform(-0.1, 0.9),
        )
    }
}

/// `n` point pairs over the workspace: base points exact, world points
/// `world_from_base * base + N(0, sigma^2 I)` (the hologram carries the placement noise).
pub(crate) fn point_pairs(
    noise: &mut Noise,
    base_from_world: &Pose,
    n: usize,
    sigma_m: Real,
) -> Vec<PointPair> {
    let world_from_base = base_from_world.inverse();
    (0..n)
        .map(|_| {
            let base_m = noise.workspace_point();
            let world_m = world_from_base * base_m + noise.normal_vec(sigma_m);
            PointPair {
                world_m,
                base_m,
                weight: 1.0,
            }
        })
        .collect()
}

/// A noise-free pose pair of a random frame x in the workspace.
pub(crate) fn pose_pair(noise: &mut Noise, base_from_world: &Pose) -> PosePair {
    let base_from_x = Pose::from_parts(noise.workspace_point().coords.into(), noise.rotation());
    PosePair {
        world_from_x: base_from_world.inverse() * base_from_x,
        base_from_x,
        weight: 1.0,
    }
}
