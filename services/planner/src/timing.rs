//! Time laws: how a path's progress `s` in [0, 1] depends on normalised time `u` in [0, 1].
//!
//! The default is the seed paper's cosine law `s(u) = 0.5 - 0.5 cos(pi u)`, whose velocity is zero
//! at both ends.

use std::f64::consts::PI;

/// Cosine progress `s(u) = 0.5 - 0.5 cos(pi u)`, with `u` clamped to [0, 1].
pub fn cosine_progress(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    0.5 - 0.5 * (PI * u).cos()
}

/// `ds/du` of the cosine law: `0.5 pi sin(pi u)`.
pub fn cosine_progress_rate(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    0.5 * PI * (PI * u).sin()
}

/// `d2s/du2` of the cosine law: `0.5 pi^2 cos(pi u)`.
pub fn cosine_progress_accel(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    0.5 * PI * PI * (PI * u).cos()
}
