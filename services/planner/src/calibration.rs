//! Fitting the headset world frame f_w to the robot base f_0.
//!
//! Contract: [`fit`] takes point pairs (a hologram point in f_w, the same physical point in f_0)
//! and/or pose pairs (a hologram pose in f_w aligned with the physical one in f_0), each with a
//! weight > 0, and returns `base_from_world` (a proper rigid transform: det = +1, no scale) with
//! per-pair residuals, RMS and max over the inliers, the outliers it rejected, and diagnostics
//! (Umeyama's best-fit scale, whether the best orthogonal fit was a reflection, the
//! cross-covariance singular values). `inputs + seed -> output`: the only randomness is RANSAC on
//! [`seeds::CALIBRATION_RANSAC`](crate::seeds::CALIBRATION_RANSAC).
//!
//! # Method
//! 1. Validate (finite, within [`MAX_COORDINATE_M`], weights > 0) and normalise weights by the
//!    largest one (weights are relative; this keeps sums far from overflow).
//! 2. Weighted Kabsch through the SVD of the 3x3 cross-covariance (submodule `kabsch`): the rotation
//!    is `V diag(1, 1, d) U^T` with `d = sign det(V U^T)`, so a reflection is fixed into the
//!    nearest rotation. A pose pair counts as six virtual points at `+-L` along its axes
//!    (`L` = [`CalibrationOptions::pose_lever_arm_m`]), so one pose pair alone determines the
//!    transform and several are averaged in the same least-squares sense as points.
//! 3. Degeneracy: the weight-normalised cross-covariance `H = sum w (a - a_bar)(b - b_bar)^T / W`
//!    has, for consistent data, the world cloud's principal variances (m^2) as singular values.
//!    The rotation is determined iff the second one is at least `min_spread_m^2` (a rank-2, i.e.
//!    planar, set is fine: the third axis follows from det = +1). Below that the set is
//!    coincident (first singular value too small) or collinear (second too small).
//! 4. Outliers: RANSAC (minimal samples of 3 pairs, MSAC scoring, adaptive stop at
//!    [`CalibrationOptions::confidence`], at most [`CalibrationOptions::ransac_iterations`]),
//!    then refits on the consensus and reclassification until the inlier set is stable. RANSAC
//!    rather than iterative trimming: trimming starts from the least-squares fit of all pairs,
//!    which a 10 cm outlier among a dozen pairs drags by centimetres, so trimming can drop good
//!    pairs and keep the bad one (masking); a minimal sample that avoids the outliers is immune
//!    to them. The consensus must hold at least `max(min_inliers, min_inlier_fraction * n)`
//!    pairs, so a few pairs that happen to agree cannot outvote the rest.
//!
//! The planner does not refuse a fit on its RMS; [`check_rms`] is the server's gate (default
//! limit [`DEFAULT_MAX_RMS_M`]), returning the full report inside the error.

mod fields;
mod kabsch;
mod ransac;
#[cfg(test)]
pub(crate) mod synthetic;
#[cfg(test)]
mod tests;

use std::fmt;

use nalgebra::UnitQuaternion;

use kabsch::{Correspondence, RigidFit, fit_selection};

pub(crate) use fields::check_pose;
pub use fields::{Component, MAX_COORDINATE_M, PairField, PairPart, Problem};
use fields::{check_point, check_weight};

use crate::math::{Point, Pose, Real};
/// Default RMS limit (m) above which the server refuses a calibration ([`check_rms`]).
pub const DEFAULT_MAX_RMS_M: Real = 0.010;
/// Bound on refit/reclassify rounds after RANSAC; the inlier set is normally stable after one or
/// two.
const MAX_REFIT_ROUNDS: u32 = 10;

/// A hologram point in the headset world f_w and the same physical point in the robot base f_0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPair {
    /// The hologram point in f_w (m), already right-handed (see [`crate::handedness`]).
    pub world_m: Point,
    /// The physical point in f_0 (m).
    pub base_m: Point,
    /// Relative weight, > 0 (e.g. `1 / sigma^2` of the placement).
    pub weight: Real,
}

/// A hologram pose of some frame x (tool or base) in f_w, aligned by the operator with the
/// physical frame x whose pose in f_0 is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePair {
    /// The hologram's pose in f_w.
    pub world_from_x: Pose,
    /// The physical frame's pose in f_0.
    pub base_from_x: Pose,
    /// Relative weight, > 0, on the same scale as point weights: a pose pair weighs its origin
    /// like a point pair of this weight, plus its orientation (see
    /// [`CalibrationOptions::pose_lever_arm_m`]).
    pub weight: Real,
}

/// Tuning of [`fit`]. Every field is validated; [`Default`] gives the values documented per
/// field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// A point pair (or a pose pair's origin) is an inlier if its residual is at most this (m).
    /// Default 0.025 m: 5 sigma of the HoloLens' 5 mm isotropic placement noise, so a good pair
    /// is misclassified with probability P(chi^2_3 > 25) ~ 2e-5, while a 10 cm error is caught.
    pub outlier_threshold_m: Real,
    /// A pose pair is an inlier only if, in addition, its rotation residual is at most this
    /// (rad). Default 0.1 rad (~5.7 deg).
    pub outlier_threshold_rad: Real,
    /// Upper bound on RANSAC iterations; 0 disables outlier rejection. Default 1,000.
    pub ransac_iterations: u32,
    /// RANSAC stops early once an all-inlier sample has been drawn with this probability (given
    /// the best inlier ratio so far). In (0, 1); default 0.999.
    pub confidence: Real,
    /// Smallest consensus set accepted. Default 3. Inputs with at most `max(min_inliers, 3)`
    /// pairs are fitted without outlier rejection: no pair can be outvoted.
    pub min_inliers: u32,
    /// The consensus must also hold at least this fraction of all pairs, in [0, 1]. Default 0.5.
    pub min_inlier_fraction: Real,
    /// Degeneracy threshold (m): the second principal spread (square root of the second singular
    /// value of the cross-covariance) must be at least this. Default 0.01 m, twice the 5 mm
    /// placement noise: a set thinner than that is collinear as far as the noise can tell.
    pub min_spread_m: Real,
    /// Lever arm L (m) weighting a pose pair's orientation against positions: a rotation error
    /// theta costs like a point error of about `L * theta * sqrt(2/3)`. Default 0.3 m, about the
    /// ratio of a hologram's position noise (5 mm) to its orientation noise (~1 deg).
    pub pose_lever_arm_m: Real,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            outlier_threshold_m: 0.025,
            outlier_threshold_rad: 0.1,
            ransac_iterations: 1_000,
            confidence: 0.999,
            min_inliers: 3,
            min_inlier_fraction: 0.5,
            min_spread_m: 0.01,
            pose_lever_arm_m: 0.3,
        }
    }
}

/// Residual of one pose pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseResidual {
    /// Distance between the fitted and the physical origin (m).
    pub position_m: Real,
    /// Angle between the fitted and the physical orientation (rad), in [0, pi].
    pub rotation_rad: Real,
}

/// The outcome of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationReport {
    /// The fitted transform: `base_from_world * p_world = p_base`.
    pub base_from_world: Pose,
    /// Umeyama's best-fit scale of the inliers (diagnostic only; the fit has no scale). Far from
    /// 1 means wrong units (0.01: centimetres given as metres) or handedness (~1/3 for a mirrored
    /// isotropic cloud).
    pub scale_diagnostic: Real,
    /// The best orthogonal fit was a reflection, turned into the nearest rotation: almost always
    /// a handedness mistake (see [`crate::handedness`]).
    pub reflection_fixed: bool,
    /// Residual (m) of every point pair, indexed like the input, outliers included.
    pub residuals_m: Vec<Real>,
    /// Residual of every pose pair, indexed like the input, outliers included.
    pub pose_residuals: Vec<PoseResidual>,
    /// Unweighted RMS (m) over the inliers' position residuals (points and pose origins).
    pub rms_m: Real,
    /// Largest inlier position residual (m).
    pub max_m: Real,
    /// Indices of the inlier point pairs, ascending.
    pub inliers: Vec<u32>,
    /// Indices of the rejected point pairs, ascending.
    pub outliers: Vec<u32>,
    /// Indices of the inlier pose pairs, ascending.
    pub pose_inliers: Vec<u32>,
    /// Indices of the rejected pose pairs, ascending.
    pub pose_outliers: Vec<u32>,
    /// Singular values of the inliers' weight-normalised cross-covariance (m^2, descending).
    pub singular_values_m2: [Real; 3],
    /// RANSAC iterations run (0 when outlier rejection did not run).
    pub ransac_iterations_run: u32,
}

/// Which input list an index refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairList {
    /// `points`.
    Points,
    /// `poses`.
    Poses,
}

impl fmt::Display for PairList {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Points => "points",
            Self::Poses => "poses",
        })
    }
}

/// Which set was found degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairSet {
    /// All pairs given.
    All,
    /// The inliers left after outlier rejection.
    Inliers,
}

impl fmt::Display for PairSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::All => "points",
            Self::Inliers => "points (inliers)",
        })
    }
}

/// How a set is degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degeneracy {
    /// All points (nearly) coincide: the first singular value is below the threshold.
    Coincident,
    /// The points lie (nearly) on a line: the second singular value is below the threshold, so
    /// the rotation about that line is undetermined.
    Collinear,
}

impl fmt::Display for Degeneracy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Coincident => "coincident",
            Self::Collinear => "collinear",
        })
    }
}

/// Why [`fit`] or [`check_rms`] refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Fewer than 3 point pairs and no pose pair.
    #[error(
        "points: need at least 3 pairs (or at least 1 pose pair), got {points} point pairs and {poses} pose pairs"
    )]
    NotEnoughPairs {
        /// Point pairs given.
        points: usize,
        /// Pose pairs given.
        poses: usize,
    },
    /// A pair's field is invalid: `points[3].weight: must be > 0`.
    #[error("{list}[{index}].{field}: {problem}")]
    InvalidPair {
        /// The list.
        list: PairList,
        /// Index in the list.
        index: usize,
        /// The field inside the pair (printed `weight`, `world_m.x`, `base_from_x.rotation`).
        field: PairField,
        /// What is wrong.
        problem: Problem,
    },
    /// An option is invalid: `options.confidence: must be within [0, 1]`.
    #[error("options.{field}: {problem}")]
    InvalidOption {
        /// The option's field name.
        field: &'static str,
        /// What is wrong.
        problem: Problem,
    },
    /// The set does not determine a rotation.
    #[error(
        "{set}: degenerate ({kind}): cross-covariance singular values {singular_values_m2:?} m^2, \
         the {} must be at least {threshold_m2} m^2 (min_spread_m squared)",
        if matches!(kind, Degeneracy::Coincident) { "first" } else { "second" }
    )]
    Degenerate {
        /// All pairs, or the inliers.
        set: PairSet,
        /// Coincident or collinear.
        kind: Degeneracy,
        /// The singular values judged (m^2, descending).
        singular_values_m2: [Real; 3],
        /// `min_spread_m^2`.
        threshold_m2: Real,
    },
    /// No model was supported by enough pairs. Carries the fit of all pairs (no rejection) so
    /// the operator sees the residuals and the scale diagnostic.
    #[error(
        "points: no consensus: the best model had {best_inliers} inliers within the thresholds, need {needed}"
    )]
    NoConsensus {
        /// Inliers of the best RANSAC model after refitting.
        best_inliers: u32,
        /// `max(min_inliers, ceil(min_inlier_fraction * n))`.
        needed: u32,
        /// Fit of all pairs, without outlier rejection.
        all_pairs_fit: Box<CalibrationReport>,
    },
    /// The fit's RMS exceeds the server's limit ([`check_rms`]).
    #[error("calibration rms {rms_m} m exceeds the limit {limit_m} m")]
    RmsTooHigh {
        /// The report's RMS.
        rms_m: Real,
        /// The limit.
        limit_m: Real,
        /// The full report, for Status details.
        report: Box<CalibrationReport>,
    },
    /// The SVD did not converge: a bug (input is validated finite), INTERNAL.
    #[error("internal: the SVD of the cross-covariance did not converge")]
    SvdFailed,
}

impl CalibrationError {
    /// The report carried by a refusal ([`Self::RmsTooHigh`]: the fit; [`Self::NoConsensus`]:
    /// the fit of all pairs), for the server's Status details.
    pub fn report(&self) -> Option<&CalibrationReport> {
        match self {
            Self::RmsTooHigh { report, .. } => Some(report),
            Self::NoConsensus { all_pairs_fit, .. } => Some(all_pairs_fit),
            _ => None,
        }
    }
}

impl From<kabsch::SvdFailed> for CalibrationError {
    fn from(_: kabsch::SvdFailed) -> Self {
        Self::SvdFailed
    }
}

/// Fits `base_from_world` to `points` and `poses` (see the module doc). `seed` seeds RANSAC on
/// stream [`seeds::CALIBRATION_RANSAC`](crate::seeds::CALIBRATION_RANSAC).
pub fn fit(
    points: &[PointPair],
    poses: &[PosePair],
    options: &CalibrationOptions,
    seed: u64,
) -> Result<CalibrationReport, CalibrationError> {
    validate_options(options)?;
    if poses.is_empty() && points.len() < 3 {
        return Err(CalibrationError::NotEnoughPairs {
            points: points.len(),
            poses: poses.len(),
        });
    }
    let correspondences = correspondences(points, poses, options.pose_lever_arm_m)?;
    let n = correspondences.len();

    let all = fit_selection(&correspondences, 0..n)?;
    check_degeneracy(&all, PairSet::All, options)?;

    let min_inliers = options.min_inliers.max(3) as usize;
    if options.ransac_iterations == 0 || n <= min_inliers {
        let inlier = vec![true; n];
        return Ok(report(&correspondences, points.len(), &all, &inlier, 0));
    }

    let needed = needed_inliers(options, n);
    let consensus = ransac::consensus(&correspondences, options, seed)?;
    let mut inlier = consensus.inlier;
    let mut refitted = false;
    for _ in 0..MAX_REFIT_ROUNDS {
        if inlier.iter().filter(|&&x| x).count() < needed {
            break;
        }
        let refit = fit_selection(&correspondences, selected(&inlier))?;
        let mut changed = false;
        for (flag, c) in inlier.iter_mut().zip(&correspondences) {
            let now = ransac::is_inlier(c, &refit.base_from_world, options);
            changed |= now != *flag;
            *flag = now;
        }
        refitted = true;
        if !changed {
            break;
        }
    }
    let count = inlier.iter().filter(|&&x| x).count();
    if count < needed || !refitted {
        let all_inliers = vec![true; n];
        return Err(CalibrationError::NoConsensus {
            best_inliers: u32::try_from(count).unwrap_or(u32::MAX),
            needed: u32::try_from(needed).unwrap_or(u32::MAX),
            all_pairs_fit: Box::new(report(
                &correspondences,
                points.len(),
                &all,
                &all_inliers,
                0,
            )),
        });
    }
    // The reported transform is the least-squares fit of exactly the reported inliers (if the
    // refit loop hit its bound, the last reclassification is fitted once more).
    let final_fit = fit_selection(&correspondences, selected(&inlier))?;
    check_degeneracy(&final_fit, PairSet::Inliers, options)?;
    Ok(report(
        &correspondences,
        points.len(),
        &final_fit,
        &inlier,
        consensus.iterations_run,
    ))
}

/// Passes `report` through if its RMS is within `max_rms_m`, otherwise refuses with the whole
/// report inside the error (for the server's Status details).
pub fn check_rms(
    report: CalibrationReport,
    max_rms_m: Real,
) -> Result<CalibrationReport, CalibrationError> {
    // A NaN RMS or limit refuses.
    if report.rms_m.is_nan() || max_rms_m.is_nan() || report.rms_m > max_rms_m {
        return Err(CalibrationError::RmsTooHigh {
            rms_m: report.rms_m,
            limit_m: max_rms_m,
            report: Box::new(report),
        });
    }
    Ok(report)
}

fn needed_inliers(options: &CalibrationOptions, n: usize) -> usize {
    let fraction = (options.min_inlier_fraction * n as Real).ceil() as usize;
    (options.min_inliers.max(3) as usize).max(fraction)
}

fn selected(inlier: &[bool]) -> impl Iterator<Item = usize> + Clone + '_ {
    inlier
        .iter()
        .enumerate()
        .filter_map(|(i, &keep)| keep.then_some(i))
}

fn check_degeneracy(
    fit: &RigidFit,
    set: PairSet,
    options: &CalibrationOptions,
) -> Result<(), CalibrationError> {
    let threshold_m2 = options.min_spread_m * options.min_spread_m;
    let [s0, s1, _] = fit.singular_values_m2;
    // A NaN singular value counts as degenerate.
    let too_small = |s: Real| s.is_nan() || s < threshold_m2;
    let kind = if too_small(s0) {
        Degeneracy::Coincident
    } else if too_small(s1) {
        Degeneracy::Collinear
    } else {
        return Ok(());
    };
    Err(CalibrationError::Degenerate {
        set,
        kind,
        singular_values_m2: fit.singular_values_m2,
        threshold_m2,
    })
}

fn report(
    correspondences: &[Correspondence],
    point_count: usize,
    fit: &RigidFit,
    inlier: &[bool],
    ransac_iterations_run: u32,
) -> CalibrationReport {
    let mut report = CalibrationReport {
        base_from_world: fit.base_from_world,
        scale_diagnostic: fit.scale,
        reflection_fixed: fit.reflection_fixed,
        residuals_m: Vec::with_capacity(point_count),
        pose_residuals: Vec::with_capacity(correspondences.len().saturating_sub(point_count)),
        rms_m: 0.0,
        max_m: 0.0,
        inliers: Vec::new(),
        outliers: Vec::new(),
        pose_inliers: Vec::new(),
        pose_outliers: Vec::new(),
        singular_values_m2: fit.singular_values_m2,
        ransac_iterations_run,
    };
    let mut sum_sq = 0.0;
    let mut count = 0usize;
    for (i, (c, &keep)) in correspondences.iter().zip(inlier).enumerate() {
        let (position_m, rotation_rad) = c.residual(&fit.base_from_world);
        let (index, is_point) = if i < point_count {
            (i, true)
        } else {
            (i - point_count, false)
        };
        let index = u32::try_from(index).unwrap_or(u32::MAX);
        match (is_point, keep) {
            (true, true) => report.inliers.push(index),
            (true, false) => report.outliers.push(index),
            (false, true) => report.pose_inliers.push(index),
            (false, false) => report.pose_outliers.push(index),
        }
        if is_point {
            report.residuals_m.push(position_m);
        } else {
            report.pose_residuals.push(PoseResidual {
                position_m,
                rotation_rad,
            });
        }
        if keep {
            sum_sq += position_m * position_m;
            count += 1;
            report.max_m = report.max_m.max(position_m);
        }
    }
    if count > 0 {
        report.rms_m = (sum_sq / count as Real).sqrt();
    }
    report
}

fn validate_options(o: &CalibrationOptions) -> Result<(), CalibrationError> {
    let positive = |field, value: Real| {
        if !value.is_finite() {
            Err(CalibrationError::InvalidOption {
                field,
                problem: Problem::NonFinite,
            })
        } else if value <= 0.0 {
            Err(CalibrationError::InvalidOption {
                field,
                problem: Problem::NotPositive,
            })
        } else {
            Ok(())
        }
    };
    positive("outlier_threshold_m", o.outlier_threshold_m)?;
    positive("outlier_threshold_rad", o.outlier_threshold_rad)?;
    positive("min_spread_m", o.min_spread_m)?;
    positive("pose_lever_arm_m", o.pose_lever_arm_m)?;
    // The lever arm enters squared into sums of m^2; bound it like a coordinate.
    if o.pose_lever_arm_m > MAX_COORDINATE_M {
        return Err(CalibrationError::InvalidOption {
            field: "pose_lever_arm_m",
            problem: Problem::OutOfRange {
                min: 0.0,
                max: MAX_COORDINATE_M,
            },
        });
    }
    if !(o.confidence > 0.0 && o.confidence < 1.0) {
        return Err(CalibrationError::InvalidOption {
            field: "confidence",
            problem: Problem::OutOfRange { min: 0.0, max: 1.0 },
        });
    }
    if !(0.0..=1.0).contains(&o.min_inlier_fraction) {
        return Err(CalibrationError::InvalidOption {
            field: "min_inlier_fraction",
            problem: Problem::OutOfRange { min: 0.0, max: 1.0 },
        });
    }
    Ok(())
}

/// Validates the pairs and turns them into correspondences, points first, weights divided by the
/// largest weight.
fn correspondences(
    points: &[PointPair],
    poses: &[PosePair],
    lever_m: Real,
) -> Result<Vec<Correspondence>, CalibrationError> {
    let mut max_weight: Real = 0.0;
    for (index, p) in points.iter().enumerate() {
        let bad = |(field, problem)| CalibrationError::InvalidPair {
            list: PairList::Points,
            index,
            field,
            problem,
        };
        check_point(&p.world_m, PairPart::WorldPoint).map_err(bad)?;
        check_point(&p.base_m, PairPart::BasePoint).map_err(bad)?;
        check_weight(p.weight).map_err(bad)?;
        max_weight = max_weight.max(p.weight);
    }
    for (index, p) in poses.iter().enumerate() {
        let bad = |(field, problem)| CalibrationError::InvalidPair {
            list: PairList::Poses,
            index,
            field,
            problem,
        };
        check_pose(&p.world_from_x, PairPart::WorldPose).map_err(bad)?;
        check_pose(&p.base_from_x, PairPart::BasePose).map_err(bad)?;
        check_weight(p.weight).map_err(bad)?;
        max_weight = max_weight.max(p.weight);
    }
    let mut out = Vec::with_capacity(points.len() + poses.len());
    out.extend(
        points.iter().map(|p| {
            Correspondence::point(p.world_m.coords, p.base_m.coords, p.weight / max_weight)
        }),
    );
    out.extend(poses.iter().map(|p| {
        Correspondence::pose(
            renormalised(&p.world_from_x),
            renormalised(&p.base_from_x),
            p.weight / max_weight,
            lever_m,
        )
    }));
    Ok(out)
}

/// The pose with its quaternion rescaled to norm 1 (validation allowed a small deviation).
fn renormalised(pose: &Pose) -> Pose {
    Pose::from_parts(
        pose.translation,
        UnitQuaternion::new_normalize(*pose.rotation.quaternion()),
    )
}
