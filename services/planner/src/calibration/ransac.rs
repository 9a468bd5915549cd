//! RANSAC consensus for the calibration fit.
//!
//! Contract: [`consensus`] draws minimal samples of three correspondences (a partial
//! Fisher–Yates shuffle on `seeds::rng(seed, CALIBRATION_RANSAC)`), fits each with Kabsch, skips
//! degenerate samples, and scores every model by MSAC (`sum min(e^2, 1)` with `e` the residual
//! over its threshold), which unlike a plain inlier count prefers the tighter of two models with
//! the same support. The best model's inliers are returned. It stops after
//! `ransac_iterations` draws, or earlier once an all-inlier sample has been drawn with
//! probability `confidence` given the best inlier ratio so far (the standard adaptive bound
//! `k = ln(1 - confidence) / ln(1 - ratio^3)`). Deterministic: same input and seed, same
//! result; no allocation per iteration.

use rand_core::Rng;

use super::CalibrationOptions;
use super::kabsch::{Correspondence, fit_selection};
use crate::math::{Pose, Real};
use crate::seeds;

/// The best model's support.
#[derive(Debug, Clone)]
pub(super) struct Consensus {
    /// Per correspondence: within the thresholds of the best model. All false if no sample was
    /// usable.
    pub(super) inlier: Vec<bool>,
    /// Samples drawn.
    pub(super) iterations_run: u32,
}

/// Residual over its threshold: a point's distance over `outlier_threshold_m`; for a pose the
/// larger of that and its angle over `outlier_threshold_rad`. Inlier iff <= 1.
fn normalised_error(c: &Correspondence, base_from_world: &Pose, o: &CalibrationOptions) -> Real {
    let (position_m, rotation_rad) = c.residual(base_from_world);
    let e = position_m / o.outlier_threshold_m;
    match c {
        Correspondence::Point { .. } => e,
        Correspondence::Pose { .. } => e.max(rotation_rad / o.outlier_threshold_rad),
    }
}

/// Whether `c` agrees with `base_from_world` within the thresholds.
pub(super) fn is_inlier(
    c: &Correspondence,
    base_from_world: &Pose,
    o: &CalibrationOptions,
) -> bool {
    normalised_error(c, base_from_world, o) <= 1.0
}

/// A uniform index in `0..n` (`n >= 1`) by the multiply-shift map; its bias, below `n / 2^64`,
/// is irrelevant for sampling and keeps one draw per index (no rejection loop).
fn uniform_below(rng: &mut impl Rng, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// Runs RANSAC over `all` (at least 4 correspondences; fewer gives no usable sample).
pub(super) fn consensus(
    all: &[Correspondence],
    options: &CalibrationOptions,
    seed: u64,
) -> Result<Consensus, super::CalibrationError> {
    let n = all.len();
    let mut rng = seeds::rng(seed, seeds::CALIBRATION_RANSAC);
    let threshold_m2 = options.min_spread_m * options.min_spread_m;
    let mut order: Vec<usize> = (0..n).collect();
    let mut best: Option<(Real, usize, Pose)> = None;
    let mut budget = options.ransac_iterations;
    let mut iterations_run = 0u32;
    while iterations_run < budget && n >= 3 {
        iterations_run += 1;
        for slot in 0..3 {
            let j = slot + uniform_below(&mut rng, n - slot);
            order.swap(slot, j);
        }
        let sample = order.get(..3).unwrap_or(&[]);
        let fit = fit_selection(all, sample.iter().copied())?;
        let spread_m2 = fit.singular_values_m2[1];
        if spread_m2.is_nan() || spread_m2 < threshold_m2 {
            continue;
        }
        let mut cost = 0.0;
        let mut support = 0usize;
        for c in all {
            let e = normalised_error(c, &fit.base_from_world, options);
            cost += (e * e).min(1.0);
            support += usize::from(e <= 1.0);
        }
        if best
            .as_ref()
            .is_none_or(|(best_cost, ..)| cost < *best_cost)
        {
            best = Some((cost, support, fit.base_from_world));
            budget = budget.min(adaptive_budget(support, n, options.confidence));
        }
    }
    let inlier = match best {
        Some((_, _, base_from_world)) => all
            .iter()
            .map(|c| is_inlier(c, &base_from_world, options))
            .collect(),
        None => vec![false; n],
    };
    Ok(Consensus {
        inlier,
        iterations_run,
    })
}

/// Draws needed for an all-inlier sample of 3 with probability `confidence` at inlier ratio
/// `support / n` (saturating at `u32::MAX`).
fn adaptive_budget(support: usize, n: usize, confidence: Real) -> u32 {
    let ratio = support as Real / n as Real;
    let p_clean = ratio * ratio * ratio;
    if p_clean >= 1.0 {
        return 1;
    }
    if p_clean <= 0.0 {
        return u32::MAX;
    }
    let k = ((1.0 - confidence).ln() / (1.0 - p_clean).ln()).ceil();
    if k.is_finite() && k < u32::MAX as Real {
        (k as u32).max(1)
    } else {
        u32::MAX
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_budget_follows_the_standard_bound() {
        // 10 of 12 inliers: ratio^3 = 0.5787; ln(0.001) / ln(0.4213) = 7.98 -> 8.
        assert_eq!(adaptive_budget(10, 12, 0.999), 8);
        assert_eq!(adaptive_budget(12, 12, 0.999), 1);
        assert_eq!(adaptive_budget(0, 12, 0.999), u32::MAX);
        // Half inliers: ln(0.001) / ln(0.875) = 51.7 -> 52.
        assert_eq!(adaptive_budget(6, 12, 0.999), 52);
    }

    #[test]
    fn uniform_below_stays_in_range_and_covers_it() {
        let mut rng = seeds::rng(3, seeds::CALIBRATION_RANSAC);
        let mut seen = [0u32; 5];
        for _ in 0..1000 {
            let i = uniform_below(&mut rng, 5);
            seen[i] += 1;
        }
        // Each bucket expects 200; 120 is more than 6 sigma below.
        assert!(seen.iter().all(|&c| c > 120), "{seen:?}");
    }
}
