//! Tests of the calibration fit on synthetic ground truth.
//!
//! # The noise bound
//! World points carry isotropic noise `eps ~ N(0, sigma^2 I)`, `sigma` = 5 mm. To first order the
//! fitted rotation's error `dtheta` (a rotation vector) solves the linearised least squares
//! `min sum |eps_i - eps_bar - [a_i]x dtheta|^2` over the centred world points `a_i`, so
//! `Cov(dtheta) = sigma^2 J^-1` with `J = sum (|a_i|^2 I - a_i a_i^T)`, and
//! `E|dtheta|^2 = sigma^2 tr(J^-1)`. The fit maps the noisy centroid onto the base centroid, so
//! at the true centroid the fitted transform errs by exactly the mean noise: `E|e_c|^2 = 3
//! sigma^2 / n`. (For 12 points in a 1 m cube, `J ~ n/6 I`: ~6 mrad RMS and ~2.5 mm RMS.) Each
//! seed must stay within 5 times the RMS (`|dtheta|^2 / E` is a chi^2 mixture of total weight
//! 1, so exceeding 25 is at most P(chi^2_1 > 25) ~ 6e-7 per seed), and the mean of the
//! normalised squared errors over many seeds must be 1 within 20%, which checks both that the
//! fit is the least-squares optimum and the derivation.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use proptest::prelude::*;

use super::synthetic::{Noise, SIGMA_M, point_pairs, pose_pair};
use super::*;
use crate::handedness::Handedness;
use crate::math::Vec3;

fn no_rejection() -> CalibrationOptions {
    CalibrationOptions {
        ransac_iterations: 0,
        ..CalibrationOptions::default()
    }
}

fn rotation_error_rad(report: &CalibrationReport, truth: &Pose) -> Real {
    report.base_from_world.rotation.angle_to(&truth.rotation)
}

/// Largest distance between the fitted and the true image of the given world points.
fn max_transfer_error_m(report: &CalibrationReport, truth: &Pose, world: &[Point]) -> Real {
    world
        .iter()
        .map(|p| (report.base_from_world * p - truth * p).norm())
        .fold(0.0, Real::max)
}

/// (E|dtheta|^2, E|e_c|^2) for noise `sigma_m` on these true world points (module doc).
fn expected_errors(world: &[Point], sigma_m: Real) -> (Real, Real) {
    let n = world.len() as Real;
    let centroid = world.iter().map(|p| p.coords).sum::<Vec3>() / n;
    let j: Matrix3<Real> = world
        .iter()
        .map(|p| {
            let a = p.coords - centroid;
            Matrix3::identity() * a.norm_squared() - a * a.transpose()
        })
        .sum();
    let j_inv = j.try_inverse().unwrap();
    (
        sigma_m * sigma_m * j_inv.trace(),
        3.0 * sigma_m * sigma_m / n,
    )
}

/// Expected RMS residual of a fit of `n` pairs with 5 mm noise: the fit absorbs 6 of the `3n`
/// noise dimensions, so `E r^2 = 3 sigma^2 (n - 2) / n` (8.1 mm for n = 15: the default 10 mm
/// limit sits only ~25% above what HoloLens noise gives).
fn expected_rms_m(n: usize) -> Real {
    let n = n as Real;
    (3.0 * SIGMA_M * SIGMA_M * (n - 2.0) / n).sqrt()
}

fn true_world(pairs: &[PointPair], truth: &Pose) -> Vec<Point> {
    let world_from_base = truth.inverse();
    pairs.iter().map(|p| world_from_base * p.base_m).collect()
}

fn centroid_error_m(report: &CalibrationReport, truth: &Pose, world: &[Point]) -> Real {
    let c = Point::from(world.iter().map(|p| p.coords).sum::<Vec3>() / world.len() as Real);
    (report.base_from_world * c - truth * c).norm()
}

fn report_bits(r: &CalibrationReport) -> Vec<u64> {
    let mut bits: Vec<u64> = r
        .base_from_world
        .translation
        .vector
        .iter()
        .chain(r.base_from_world.rotation.coords.iter())
        .map(|v| v.to_bits())
        .collect();
    bits.extend(r.residuals_m.iter().map(|v| v.to_bits()));
    bits.extend([
        r.rms_m.to_bits(),
        r.max_m.to_bits(),
        r.scale_diagnostic.to_bits(),
    ]);
    bits
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Noise-free point pairs under any transform are recovered to 1e-9, with unit scale.
    #[test]
    fn noise_free_points_recover_any_transform(
        q in prop::array::uniform4(-1.0f64..1.0),
        t in prop::array::uniform3(-3.0f64..3.0),
        n in 4usize..20,
        seed in any::<u64>(),
    ) {
        let q = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
        prop_assume!(q.norm() > 0.1);
        let truth = Pose::from_parts(Vec3::from(t).into(), UnitQuaternion::from_quaternion(q));
        let mut noise = Noise::new(seed);
        let pairs = point_pairs(&mut noise, &truth, n, 0.0);
        let report = fit(&pairs, &[], &CalibrationOptions::default(), seed).unwrap();
        prop_assert!(rotation_error_rad(&report, &truth) < 1e-9);
        prop_assert!((report.base_from_world.translation.vector - truth.translation.vector).norm() < 1e-9);
        prop_assert!(report.max_m < 1e-9);
        prop_assert!((report.scale_diagnostic - 1.0).abs() < 1e-9);
        prop_assert!(!report.reflection_fixed);
        prop_assert!(report.outliers.is_empty());
        prop_assert_eq!(report.inliers.len(), n);
    }

    /// One pose pair alone determines the transform.
    #[test]
    fn one_pose_pair_determines_the_transform(seed in any::<u64>()) {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let pose = pose_pair(&mut noise, &truth);
        let report = fit(&[], &[pose], &CalibrationOptions::default(), seed).unwrap();
        prop_assert!(rotation_error_rad(&report, &truth) < 1e-9);
        prop_assert!((report.base_from_world.translation.vector - truth.translation.vector).norm() < 1e-9);
        prop_assert!(report.pose_residuals[0].position_m < 1e-9);
        prop_assert!(report.pose_residuals[0].rotation_rad < 1e-9);
        prop_assert_eq!(&report.pose_inliers, &vec![0]);
    }

    /// Points and poses together, noise-free, recover the transform; poses are never degenerate
    /// even when the points alone are (here: two points only).
    #[test]
    fn points_and_poses_together(seed in any::<u64>(), poses in 1usize..4) {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let points = point_pairs(&mut noise, &truth, 2, 0.0);
        let poses: Vec<PosePair> = (0..poses).map(|_| pose_pair(&mut noise, &truth)).collect();
        let report = fit(&points, &poses, &CalibrationOptions::default(), seed).unwrap();
        prop_assert!(rotation_error_rad(&report, &truth) < 1e-9);
        prop_assert!(report.max_m < 1e-9);
        prop_assert_eq!(report.residuals_m.len(), 2);
        prop_assert_eq!(report.pose_residuals.len(), poses.len());
    }
}

#[test]
fn five_mm_noise_stays_within_the_derived_bound() {
    let options = no_rejection();
    let (mut rotation_ratio_sum, mut centroid_ratio_sum, mut rms_ratio_sum) = (0.0, 0.0, 0.0);
    let seeds = 400u64;
    for seed in 0..seeds {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let pairs = point_pairs(&mut noise, &truth, 12, SIGMA_M);
        let world = true_world(&pairs, &truth);
        let (rotation_ms, centroid_ms) = expected_errors(&world, SIGMA_M);
        let report = fit(&pairs, &[], &options, seed).unwrap();
        let rotation = rotation_error_rad(&report, &truth);
        let centroid = centroid_error_m(&report, &truth, &world);
        assert!(
            rotation <= 5.0 * rotation_ms.sqrt(),
            "seed {seed}: {rotation} rad"
        );
        assert!(
            centroid <= 5.0 * centroid_ms.sqrt(),
            "seed {seed}: {centroid} m"
        );
        // Over the 1 m workspace the rotation error moves points by at most ~0.9 m * dtheta.
        assert!(
            max_transfer_error_m(&report, &truth, &world) < 0.03,
            "seed {seed}"
        );
        rotation_ratio_sum += rotation * rotation / rotation_ms;
        rms_ratio_sum += (report.rms_m / expected_rms_m(12)).powi(2);
        centroid_ratio_sum += centroid * centroid / centroid_ms;
        assert!((report.scale_diagnostic - 1.0).abs() < 0.05, "seed {seed}");
    }
    let rms_ratio_mean = rms_ratio_sum / seeds as Real;
    assert!((0.9..1.1).contains(&rms_ratio_mean), "{rms_ratio_mean}");
    let rotation_mean = rotation_ratio_sum / seeds as Real;
    let centroid_mean = centroid_ratio_sum / seeds as Real;
    assert!((0.8..1.2).contains(&rotation_mean), "{rotation_mean}");
    assert!((0.8..1.2).contains(&centroid_mean), "{centroid_mean}");
}

#[test]
fn five_mm_noise_rejects_no_good_pair_with_default_options() {
    for seed in 0..200u64 {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let pairs = point_pairs(&mut noise, &truth, 15, SIGMA_M);
        let report = fit(&pairs, &[], &CalibrationOptions::default(), seed).unwrap();
        assert!(
            report.outliers.is_empty(),
            "seed {seed}: {:?}",
            report.outliers
        );
        assert!(
            report.rms_m < 1.5 * expected_rms_m(15),
            "seed {seed}: {}",
            report.rms_m
        );
        assert!(report.ransac_iterations_run >= 1);
    }
}

#[test]
fn two_of_twelve_moved_by_10_cm_are_found_and_the_fit_stays_good() {
    for seed in 0..200u64 {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let mut pairs = point_pairs(&mut noise, &truth, 12, SIGMA_M);
        let first = (seed % 12) as usize;
        let second = (first + 1 + (seed / 12 % 11) as usize) % 12;
        for i in [first, second] {
            let direction = noise.normal_vec(1.0).normalize();
            pairs[i].world_m += direction * 0.10;
        }
        let report = fit(&pairs, &[], &CalibrationOptions::default(), seed).unwrap();
        let mut expected = vec![first as u32, second as u32];
        expected.sort_unstable();
        assert_eq!(report.outliers, expected, "seed {seed}");
        assert_eq!(report.inliers.len(), 10);
        let inlier_world: Vec<Point> = true_world(&pairs, &truth)
            .into_iter()
            .enumerate()
            .filter(|(i, _)| !expected.contains(&(*i as u32)))
            .map(|(_, p)| p)
            .collect();
        let (rotation_ms, centroid_ms) = expected_errors(&inlier_world, SIGMA_M);
        assert!(rotation_error_rad(&report, &truth) <= 5.0 * rotation_ms.sqrt());
        assert!(centroid_error_m(&report, &truth, &inlier_world) <= 5.0 * centroid_ms.sqrt());
        // The outliers' residuals are reported, and are large.
        for &i in &expected {
            assert!(report.residuals_m[i as usize] > 0.05, "seed {seed}");
        }
    }
}

#[test]
fn thirty_percent_outliers_are_found() {
    for seed in 0..50u64 {
        let mut noise = Noise::new(seed);
        let truth = noise.transform();
        let mut pairs = point_pairs(&mut noise, &truth, 20, SIGMA_M);
        for pair in pairs.iter_mut().take(6) {
            pair.world_m += noise.normal_vec(1.0).normalize() * noise.uniform(0.1, 0.5);
        }
        let report = fit(&pairs, &[], &CalibrationOptions::default(), seed).unwrap();
        assert_eq!(report.outliers, vec![0, 1, 2, 3, 4, 5], "seed {seed}");
        assert!(
            report.rms_m < 1.5 * expected_rms_m(14),
            "seed {seed}: {}",
            report.rms_m
        );
    }
}

#[test]
fn the_outliers_found_do_not_depend_on_the_seed() {
    let mut noise = Noise::new(99);
    let truth = noise.transform();
    let mut pairs = point_pairs(&mut noise, &truth, 12, SIGMA_M);
    pairs[4].world_m.x += 0.1;
    pairs[9].world_m.z -= 0.1;
    let reference = fit(&pairs, &[], &CalibrationOptions::default(), 0).unwrap();
    assert_eq!(reference.outliers, vec![4, 9]);
    for seed in 1..30 {
        let report = fit(&pairs, &[], &CalibrationOptions::default(), seed).unwrap();
        assert_eq!(report.outliers, reference.outliers);
        // Same inliers, same least-squares refit.
        assert_eq!(report_bits(&report), report_bits(&reference), "seed {seed}");
    }
}

#[test]
fn same_input_and_seed_give_bit_identical_reports() {
    let mut noise = Noise::new(5);
    let truth = noise.transform();
    let mut pairs = point_pairs(&mut noise, &truth, 40, SIGMA_M);
    for pair in pairs.iter_mut().take(10) {
        pair.world_m.y += 0.3;
    }
    let a = fit(&pairs, &[], &CalibrationOptions::default(), 1234).unwrap();
    let b = fit(&pairs, &[], &CalibrationOptions::default(), 1234).unwrap();
    assert_eq!(report_bits(&a), report_bits(&b));
    assert_eq!(a.outliers, b.outliers);
    assert_eq!(a.ransac_iterations_run, b.ransac_iterations_run);
    assert_eq!(a.outliers, (0..10).collect::<Vec<u32>>());
}

#[test]
fn unrelated_pairs_have_no_consensus_and_carry_the_all_pairs_fit() {
    let mut noise = Noise::new(8);
    let pairs: Vec<PointPair> = (0..12)
        .map(|_| PointPair {
            world_m: noise.workspace_point(),
            base_m: noise.workspace_point(),
            weight: 1.0,
        })
        .collect();
    match fit(&pairs, &[], &CalibrationOptions::default(), 3) {
        Err(CalibrationError::NoConsensus {
            best_inliers,
            needed,
            all_pairs_fit,
        }) => {
            assert!(best_inliers < needed);
            assert_eq!(needed, 6);
            assert_eq!(all_pairs_fit.residuals_m.len(), 12);
            assert_eq!(all_pairs_fit.inliers.len(), 12);
            assert!(all_pairs_fit.rms_m > 0.1);
            assert_eq!(all_pairs_fit.ransac_iterations_run, 0);
        }
        other => panic!("expected NoConsensus, got {other:?}"),
    }
}

#[test]
fn too_few_pairs_is_refused_with_the_count() {
    let mut noise = Noise::new(1);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 2, 0.0);
    let err = fit(&pairs, &[], &CalibrationOptions::default(), 0).unwrap_err();
    assert_eq!(
        err,
        CalibrationError::NotEnoughPairs {
            points: 2,
            poses: 0
        }
    );
    assert_eq!(
        err.to_string(),
        "points: need at least 3 pairs (or at least 1 pose pair), got 2 point pairs and 0 pose pairs"
    );
    assert!(matches!(
        fit(&[], &[], &CalibrationOptions::default(), 0),
        Err(CalibrationError::NotEnoughPairs {
            points: 0,
            poses: 0
        })
    ));
}

fn degeneracy(pairs: &[PointPair]) -> Option<(Degeneracy, [Real; 3])> {
    match fit(pairs, &[], &CalibrationOptions::default(), 0) {
        Err(CalibrationError::Degenerate {
            set: PairSet::All,
            kind,
            singular_values_m2,
            threshold_m2,
        }) => {
            assert_eq!(threshold_m2, 1e-4);
            Some((kind, singular_values_m2))
        }
        Ok(_) => None,
        Err(other) => panic!("unexpected {other}"),
    }
}

fn pairs_at(truth: &Pose, base: &[Point]) -> Vec<PointPair> {
    base.iter()
        .map(|&base_m| PointPair {
            world_m: truth.inverse() * base_m,
            base_m,
            weight: 1.0,
        })
        .collect()
}

#[test]
fn coincident_points_are_degenerate() {
    let truth = Noise::new(2).transform();
    let base = vec![Point::new(0.4, 0.1, 0.3); 5];
    let (kind, sv) = degeneracy(&pairs_at(&truth, &base)).unwrap();
    assert_eq!(kind, Degeneracy::Coincident);
    assert!(sv[0] < 1e-20, "{sv:?}");
    // Within 5 mm of each other is still coincident at the 1 cm threshold.
    let mut noise = Noise::new(3);
    let base: Vec<Point> = (0..6)
        .map(|_| Point::new(0.4, 0.1, 0.3) + noise.normal_vec(0.002))
        .collect();
    assert_eq!(
        degeneracy(&pairs_at(&truth, &base)).unwrap().0,
        Degeneracy::Coincident
    );
}

#[test]
fn collinear_and_near_collinear_points_are_degenerate() {
    let truth = Noise::new(4).transform();
    let along = Vector3::new(0.6, -0.3, 0.2).normalize();
    let across = along.cross(&Vector3::z()).normalize();
    let line = |offset_m: Real| -> Vec<Point> {
        (0..8)
            .map(|i| {
                let s = i as Real / 7.0;
                let side = if i % 2 == 0 { offset_m } else { -offset_m };
                Point::new(0.2, 0.0, 0.3) + along * s + across * side
            })
            .collect()
    };
    let (kind, sv) = degeneracy(&pairs_at(&truth, &line(0.0))).unwrap();
    assert_eq!(kind, Degeneracy::Collinear);
    // Exactly collinear up to rounding (a spread of ~1e-9 m).
    assert!(sv[0] > 0.05 && sv[1] < 1e-15, "{sv:?}");
    // 1 mm off the line: second singular value ~1e-6 m^2, below (1 cm)^2.
    let (kind, sv) = degeneracy(&pairs_at(&truth, &line(0.001))).unwrap();
    assert_eq!(kind, Degeneracy::Collinear);
    assert!((sv[1] - 1e-6).abs() < 1e-7, "{sv:?}");
    // 5 cm off the line is a thin but usable set, recovered exactly.
    assert_eq!(degeneracy(&pairs_at(&truth, &line(0.05))), None);
    let err = fit(
        &pairs_at(&truth, &line(0.001)),
        &[],
        &CalibrationOptions::default(),
        0,
    )
    .unwrap_err()
    .to_string();
    assert!(err.starts_with("points: degenerate (collinear): cross-covariance singular values ["));
    assert!(err.ends_with("the second must be at least 0.0001 m^2 (min_spread_m squared)"));
}

#[test]
fn planar_points_are_fine() {
    let mut noise = Noise::new(6);
    let truth = noise.transform();
    // A table top: z constant.
    let base: Vec<Point> = (0..10)
        .map(|_| Point::new(noise.uniform(0.2, 0.8), noise.uniform(-0.4, 0.4), 0.02))
        .collect();
    let report = fit(
        &pairs_at(&truth, &base),
        &[],
        &CalibrationOptions::default(),
        0,
    )
    .unwrap();
    assert!(rotation_error_rad(&report, &truth) < 1e-9);
    assert!(report.max_m < 1e-9);
    assert!(report.singular_values_m2[2] < 1e-20);
}

#[test]
fn a_weight_of_two_equals_listing_the_pair_twice() {
    let mut noise = Noise::new(10);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 8, SIGMA_M);
    let mut weighted = pairs.clone();
    weighted[3].weight = 2.0;
    let mut duplicated = pairs.clone();
    duplicated.push(pairs[3]);
    let a = fit(&weighted, &[], &no_rejection(), 0).unwrap();
    let b = fit(&duplicated, &[], &no_rejection(), 0).unwrap();
    assert!(
        a.base_from_world
            .rotation
            .angle_to(&b.base_from_world.rotation)
            < 1e-12
    );
    let dt = a.base_from_world.translation.vector - b.base_from_world.translation.vector;
    assert!(dt.norm() < 1e-12);
    // And it changes the fit compared with weight 1.
    let c = fit(&pairs, &[], &no_rejection(), 0).unwrap();
    assert!(
        a.base_from_world
            .rotation
            .angle_to(&c.base_from_world.rotation)
            > 1e-6
    );
}

#[test]
fn weights_are_relative() {
    let mut noise = Noise::new(11);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 8, SIGMA_M);
    let scaled: Vec<PointPair> = pairs
        .iter()
        .map(|p| PointPair {
            weight: 1000.0,
            ..*p
        })
        .collect();
    let a = fit(&pairs, &[], &CalibrationOptions::default(), 0).unwrap();
    let b = fit(&scaled, &[], &CalibrationOptions::default(), 0).unwrap();
    assert_eq!(report_bits(&a), report_bits(&b));
}

#[test]
fn a_light_pair_barely_moves_the_fit_a_heavy_one_does() {
    let mut noise = Noise::new(12);
    let truth = noise.transform();
    let mut pairs = point_pairs(&mut noise, &truth, 6, 0.0);
    pairs[0].world_m.x += 0.05;
    let world = true_world(&pairs, &truth);
    pairs[0].weight = 1e-6;
    let light = fit(&pairs, &[], &no_rejection(), 0).unwrap();
    assert!(max_transfer_error_m(&light, &truth, &world) < 1e-6);
    pairs[0].weight = 1.0;
    let even = fit(&pairs, &[], &no_rejection(), 0).unwrap();
    assert!(max_transfer_error_m(&even, &truth, &world) > 1e-3);
}

#[test]
fn two_pose_pairs_are_averaged() {
    let mut noise = Noise::new(13);
    let truth = noise.transform();
    let a = pose_pair(&mut noise, &truth);
    // Same origin, physical orientation turned by 0.2 rad about x's own z: the fit sits halfway.
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2);
    let b = PosePair {
        base_from_x: a.base_from_x * Pose::from_parts(Vec3::zeros().into(), turn),
        ..a
    };
    let report = fit(&[], &[a, b], &CalibrationOptions::default(), 0).unwrap();
    let half = a.base_from_x
        * Pose::from_parts(
            Vec3::zeros().into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1),
        )
        * a.world_from_x.inverse();
    assert!(report.base_from_world.rotation.angle_to(&half.rotation) < 1e-12);
    assert!((report.base_from_world.translation.vector - half.translation.vector).norm() < 1e-12);
    assert!((report.pose_residuals[0].rotation_rad - 0.1).abs() < 1e-12);
    assert!((report.pose_residuals[1].rotation_rad - 0.1).abs() < 1e-12);
    assert!(report.pose_residuals[0].position_m < 1e-12);
    // Origins 2 cm apart, same orientation: the fit splits the difference.
    let shift = Vec3::new(0.02, 0.0, 0.0);
    let c = PosePair {
        base_from_x: Pose::from_parts(
            (a.base_from_x.translation.vector + shift).into(),
            a.base_from_x.rotation,
        ),
        ..a
    };
    let report = fit(&[], &[a, c], &CalibrationOptions::default(), 0).unwrap();
    assert!(rotation_error_rad(&report, &truth) < 1e-12);
    let dt = report.base_from_world.translation.vector - truth.translation.vector;
    assert!((dt - shift / 2.0).norm() < 1e-12);
    assert!((report.rms_m - 0.01).abs() < 1e-12);
}

#[test]
fn a_pose_pair_turned_30_degrees_is_an_outlier() {
    let mut noise = Noise::new(14);
    let truth = noise.transform();
    let mut poses: Vec<PosePair> = (0..6).map(|_| pose_pair(&mut noise, &truth)).collect();
    let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
    poses[2].world_from_x.rotation *= turn;
    let report = fit(&[], &poses, &CalibrationOptions::default(), 0).unwrap();
    assert_eq!(report.pose_outliers, vec![2]);
    assert_eq!(report.pose_inliers, vec![0, 1, 3, 4, 5]);
    assert!(rotation_error_rad(&report, &truth) < 1e-9);
    assert!((report.pose_residuals[2].rotation_rad - 30f64.to_radians()).abs() < 1e-9);
    // Its origin is right: the rotation threshold, not the distance, rejected it.
    assert!(report.pose_residuals[2].position_m < 1e-9);
}

#[test]
fn a_mirrored_world_is_flagged_as_a_reflection() {
    let mut noise = Noise::new(15);
    let truth = noise.transform();
    let mut pairs = point_pairs(&mut noise, &truth, 12, 0.0);
    for p in &mut pairs {
        p.world_m.x = -p.world_m.x;
    }
    let report = fit(&pairs, &[], &no_rejection(), 0).unwrap();
    assert!(report.reflection_fixed);
    let [s0, s1, s2] = report.singular_values_m2;
    assert!(report.scale_diagnostic < 0.9, "{}", report.scale_diagnostic);
    // Noise-free: the Umeyama scale of a mirror is (s0 + s1 - s2) / (s0 + s1 + s2).
    let expected = (s0 + s1 - s2) / (s0 + s1 + s2);
    assert!((report.scale_diagnostic - expected).abs() < 1e-9);
    assert!(report.rms_m > 0.05);
}

#[test]
fn centimetres_given_as_metres_show_in_the_scale_diagnostic() {
    let mut noise = Noise::new(16);
    let truth = noise.transform();
    let mut pairs = point_pairs(&mut noise, &truth, 10, 0.0);
    for p in &mut pairs {
        p.world_m = Point::from(p.world_m.coords * 100.0);
    }
    let report = fit(&pairs, &[], &no_rejection(), 0).unwrap();
    assert!((report.scale_diagnostic - 0.01).abs() < 1e-9);
    assert!(!report.reflection_fixed);
}

/// `pairs` with each world point mapped through `f`.
fn with_world_points(pairs: &[PointPair], f: impl Fn(Point) -> Point) -> Vec<PointPair> {
    pairs
        .iter()
        .map(|p| PointPair {
            world_m: f(p.world_m),
            ..*p
        })
        .collect()
}

#[test]
fn unity_points_fit_after_conversion_and_look_mirrored_without_it() {
    let mut noise = Noise::new(17);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 10, 0.0);
    let unity = Handedness::UnityLeftHanded;
    let as_sent = with_world_points(&pairs, |p| unity.point_from_right_handed(p));
    let converted = with_world_points(&as_sent, |p| unity.point_to_right_handed(p));
    let report = fit(&converted, &[], &CalibrationOptions::default(), 0).unwrap();
    assert!(rotation_error_rad(&report, &truth) < 1e-9);
    assert!(report.max_m < 1e-9);
    let raw = fit(&as_sent, &[], &no_rejection(), 0).unwrap();
    assert!(raw.reflection_fixed);
}

#[test]
fn invalid_pairs_name_the_index_and_field() {
    let mut noise = Noise::new(18);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 5, 0.0);
    let options = CalibrationOptions::default();
    let mut bad = pairs.clone();
    bad[3].weight = 0.0;
    assert_eq!(
        fit(&bad, &[], &options, 0).unwrap_err().to_string(),
        "points[3].weight: must be > 0"
    );
    bad[3].weight = Real::NAN;
    assert_eq!(
        fit(&bad, &[], &options, 0).unwrap_err().to_string(),
        "points[3].weight: must be finite"
    );
    let mut bad = pairs.clone();
    bad[1].world_m.y = Real::INFINITY;
    assert_eq!(
        fit(&bad, &[], &options, 0).unwrap_err().to_string(),
        "points[1].world_m.y: must be finite"
    );
    let mut bad = pairs.clone();
    bad[4].base_m.z = 2.0e4;
    assert_eq!(
        fit(&bad, &[], &options, 0).unwrap_err(),
        CalibrationError::InvalidPair {
            list: PairList::Points,
            index: 4,
            field: PairField::of(PairPart::BasePoint, Component::Z),
            problem: Problem::OutOfRange {
                min: -MAX_COORDINATE_M,
                max: MAX_COORDINATE_M
            },
        }
    );
    let mut pose = pose_pair(&mut noise, &truth);
    pose.base_from_x.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.1, 0.0, 0.0, 0.0));
    let err = fit(&pairs, &[pose], &options, 0).unwrap_err().to_string();
    assert!(
        err.starts_with("poses[0].base_from_x.rotation: must be a unit quaternion (norm 1.1"),
        "{err}"
    );
    let mut pose = pose_pair(&mut noise, &truth);
    pose.world_from_x.translation.vector.x = Real::NAN;
    assert_eq!(
        fit(&[], &[pose], &options, 0).unwrap_err().to_string(),
        "poses[0].world_from_x.translation.x: must be finite"
    );
}

#[test]
fn invalid_options_are_named() {
    let mut noise = Noise::new(19);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 5, 0.0);
    let check = |options: CalibrationOptions, message: &str| {
        assert_eq!(
            fit(&pairs, &[], &options, 0).unwrap_err().to_string(),
            message
        );
    };
    let d = CalibrationOptions::default();
    check(
        CalibrationOptions {
            outlier_threshold_m: 0.0,
            ..d
        },
        "options.outlier_threshold_m: must be > 0",
    );
    check(
        CalibrationOptions {
            min_spread_m: Real::NAN,
            ..d
        },
        "options.min_spread_m: must be finite",
    );
    check(
        CalibrationOptions {
            confidence: 1.0,
            ..d
        },
        "options.confidence: must be within [0, 1]",
    );
    check(
        CalibrationOptions {
            min_inlier_fraction: 1.5,
            ..d
        },
        "options.min_inlier_fraction: must be within [0, 1]",
    );
}

#[test]
fn check_rms_passes_at_the_limit_and_refuses_past_it_with_the_report() {
    let mut noise = Noise::new(20);
    let truth = noise.transform();
    let pairs = point_pairs(&mut noise, &truth, 12, SIGMA_M);
    let report = fit(&pairs, &[], &CalibrationOptions::default(), 0).unwrap();
    let rms = report.rms_m;
    assert!(rms > 0.0);
    assert_eq!(check_rms(report.clone(), rms), Ok(report.clone()));
    let limit = rms * 0.999;
    match check_rms(report.clone(), limit) {
        Err(CalibrationError::RmsTooHigh {
            rms_m,
            limit_m,
            report: inside,
        }) => {
            assert_eq!(rms_m, rms);
            assert_eq!(limit_m, limit);
            assert_eq!(*inside, report);
        }
        other => panic!("{other:?}"),
    }
    let refused = check_rms(report.clone(), limit).unwrap_err();
    assert_eq!(refused.report(), Some(&report));
    assert!(refused.to_string().starts_with("calibration rms "));
    assert!(check_rms(report, Real::NAN).is_err());
}
