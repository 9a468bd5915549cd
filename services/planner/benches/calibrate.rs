//! Calibration fit timing: 1,000 point pairs (the request limit) with 5% outliers and 5 mm
//! noise, plus a typical 12-pair session and the plain Kabsch cost for comparison.
//!
//! Run: `cargo bench -p holoplan-planner --bench calibrate`.
// Benchmarks measure wall time; the clock never reaches a result.
#![allow(clippy::disallowed_types, clippy::disallowed_methods)]

use std::hint::black_box;
use std::time::Instant;

use holoplan_planner::calibration::{CalibrationOptions, PointPair, fit};
use holoplan_planner::math::{Point, Pose, Real, Vec3};
use holoplan_planner::seeds;
use nalgebra::{Quaternion, UnitQuaternion};
use rand_chacha::ChaCha8Rng;
use rand_core::Rng;

struct Noise(ChaCha8Rng);

impl Noise {
    fn unit(&mut self) -> Real {
        (self.0.next_u64() >> 11) as Real * (1.0 / (1u64 << 53) as Real)
    }
    fn normal(&mut self) -> Real {
        let u1 = 1.0 - self.unit();
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    fn vec(&mut self, sigma: Real) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

/// `n` pairs over a 1 m workspace, 5 mm noise on the hologram side, the first
/// `outlier_fraction * n` moved by 10-50 cm.
fn scenario(seed: u64, n: usize, outlier_fraction: Real) -> Vec<PointPair> {
    let mut noise = Noise(seeds::rng(seed, 7));
    let q = Quaternion::new(
        noise.normal(),
        noise.normal(),
        noise.normal(),
        noise.normal(),
    );
    let base_from_world = Pose::from_parts(
        Vec3::new(1.0, -2.0, 0.5).into(),
        UnitQuaternion::from_quaternion(q),
    );
    let world_from_base = base_from_world.inverse();
    let outliers = (outlier_fraction * n as Real) as usize;
    (0..n)
        .map(|i| {
            let base_m = Point::new(noise.unit(), noise.unit() - 0.5, noise.unit() - 0.1);
            let mut world_m = world_from_base * base_m + noise.vec(0.005);
            if i < outliers {
                world_m += noise.vec(1.0).normalize() * (0.1 + 0.4 * noise.unit());
            }
            PointPair {
                world_m,
                base_m,
                weight: 1.0,
            }
        })
        .collect()
}

fn time(label: &str, pairs: &[PointPair], options: &CalibrationOptions, runs: usize) {
    let mut samples_us = Vec::with_capacity(runs);
    let mut last = None;
    for run in 0..runs + runs / 10 {
        let start = Instant::now();
        let report = fit(black_box(pairs), &[], options, run as u64);
        let elapsed = start.elapsed();
        if run >= runs / 10 {
            samples_us.push(elapsed.as_secs_f64() * 1e6);
        }
        last = Some(report);
    }
    samples_us.sort_by(Real::total_cmp);
    let median = samples_us[samples_us.len() / 2];
    let p90 = samples_us[samples_us.len() * 9 / 10];
    let mean = samples_us.iter().sum::<Real>() / samples_us.len() as Real;
    let summary = match last {
        Some(Ok(r)) => format!(
            "outliers {:4}, rms {:.2} mm, ransac iterations {}",
            r.outliers.len(),
            r.rms_m * 1e3,
            r.ransac_iterations_run
        ),
        Some(Err(e)) => format!("error: {e}"),
        None => String::new(),
    };
    println!(
        "{label:<44} median {median:9.1} us  p90 {p90:9.1} us  mean {mean:9.1} us  ({summary})"
    );
}

fn main() {
    let defaults = CalibrationOptions::default();
    let no_rejection = CalibrationOptions {
        ransac_iterations: 0,
        ..defaults
    };
    let big = scenario(1, 1000, 0.05);
    time("1000 pairs, 5% outliers, defaults", &big, &defaults, 200);
    let heavy = scenario(2, 1000, 0.30);
    time("1000 pairs, 30% outliers, defaults", &heavy, &defaults, 100);
    time(
        "1000 pairs, Kabsch only (no rejection)",
        &big,
        &no_rejection,
        1000,
    );
    let small = scenario(3, 12, 2.0 / 12.0);
    time("12 pairs, 2 outliers, defaults", &small, &defaults, 5000);
}
