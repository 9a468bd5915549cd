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

/// How a joint-space path is timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeLaw {
    /// The cosine law over the whole path, as slow as the slowest joint requires: at rest at both
    /// ends, smooth, but not time-optimal.
    #[default]
    Cosine,
    /// Time-optimal parameterisation under per-joint velocity and acceleration limits (TOPP-RA:
    /// reachability analysis on a grid, Pham and Pham 2018), at rest at both ends.
    TimeOptimal,
}

/// Options of [`retime`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetimeOptions {
    /// The law.
    pub law: TimeLaw,
    /// Grid intervals per spline segment (>= 1): the parameterisation is exact on this grid.
    pub grid_per_segment: u32,
}

impl Default for RetimeOptions {
    fn default() -> Self {
        Self {
            law: TimeLaw::Cosine,
            grid_per_segment: 4,
        }
    }
}

/// A timed joint-space path, sampled on the parameterisation grid.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedJointPath {
    /// Sample times (s), from 0 to `duration_s`, increasing.
    pub times_s: Vec<f64>,
    /// Joint positions per sample (rad).
    pub positions_rad: Vec<Vec<f64>>,
    /// Joint velocities per sample (rad/s); zero at both ends.
    pub velocities_rad_s: Vec<Vec<f64>>,
    /// Joint accelerations per sample (rad/s^2). For the time-optimal law: the value at the start
    /// of the grid interval beginning at the sample (the last sample repeats the last interval's).
    pub accelerations_rad_s2: Vec<Vec<f64>>,
    /// Total duration (s).
    pub duration_s: f64,
}

/// Why a path could not be timed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimingError {
    /// No waypoints.
    #[error("waypoints: must not be empty")]
    Empty,
    /// A waypoint has the wrong number of joints.
    #[error("waypoints[{index}]: expected {expected} joints, got {got}")]
    WrongLength {
        /// Waypoint index.
        index: usize,
        /// Joints of the limits.
        expected: usize,
        /// What arrived.
        got: usize,
    },
    /// A waypoint value is not finite.
    #[error("waypoints[{index}][{joint}]: must be finite")]
    NonFinite {
        /// Waypoint index.
        index: usize,
        /// Joint index.
        joint: usize,
    },
    /// A limit is not > 0 (infinite means unconstrained).
    #[error("{field}[{joint}] = {value}: must be > 0")]
    InvalidLimit {
        /// `velocity_limits_rad_s` or `acceleration_limits_rad_s2`.
        field: &'static str,
        /// Joint index.
        joint: usize,
        /// The value.
        value: f64,
    },
    /// `grid_per_segment` is 0.
    #[error("grid_per_segment: must be >= 1")]
    InvalidGrid,
}

/// A natural cubic spline through the waypoints, parameterised by cumulative joint-space chord
/// length `s` (rad).
#[derive(Debug, Clone)]
pub(crate) struct JointSpline {
    knots: Vec<f64>,
    /// Waypoints, row-major (knot, joint).
    values: Vec<f64>,
    /// Second derivatives at the knots, row-major.
    second: Vec<f64>,
    dof: usize,
}

impl JointSpline {
    /// Builds the spline; consecutive duplicate waypoints are dropped. `waypoints` must be
    /// validated (non-empty, equal lengths, finite).
    fn new(waypoints: &[Vec<f64>], dof: usize) -> Self {
        let mut knots = Vec::with_capacity(waypoints.len());
        let mut values = Vec::with_capacity(waypoints.len() * dof);
        for w in waypoints {
            let s = match knots.last() {
                None => 0.0,
                Some(&last) => {
                    let prev = &values[values.len() - dof..];
                    let d = w
                        .iter()
                        .zip(prev)
                        .map(|(a, b): (&f64, &f64)| (a - b) * (a - b))
                        .sum::<f64>()
                        .sqrt();
                    if d < 1e-12 {
                        continue;
                    }
                    last + d
                }
            };
            knots.push(s);
            values.extend_from_slice(w);
        }
        let m = knots.len();
        let mut second = vec![0.0; m * dof];
        if m >= 3 {
            // Thomas algorithm on the natural-spline system, one joint at a time.
            let mut c_prime = vec![0.0; m];
            let mut d_prime = vec![0.0; m];
            for j in 0..dof {
                for i in 1..m - 1 {
                    let h0 = knots[i] - knots[i - 1];
                    let h1 = knots[i + 1] - knots[i];
                    let (a, b, c) = (h0, 2.0 * (h0 + h1), h1);
                    let rhs = 6.0
                        * ((values[(i + 1) * dof + j] - values[i * dof + j]) / h1
                            - (values[i * dof + j] - values[(i - 1) * dof + j]) / h0);
                    let denom = b - a * c_prime[i - 1];
                    c_prime[i] = c / denom;
                    d_prime[i] = (rhs - a * d_prime[i - 1]) / denom;
                }
                for i in (1..m - 1).rev() {
                    second[i * dof + j] = d_prime[i] - c_prime[i] * second[(i + 1) * dof + j];
                }
            }
        }
        Self {
            knots,
            values,
            second,
            dof,
        }
    }

    /// Path length (the last knot).
    pub(crate) fn length(&self) -> f64 {
        self.knots.last().copied().unwrap_or(0.0)
    }

    /// The knots (cumulative chord length of the kept waypoints).
    pub(crate) fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// Position, first and second derivative with respect to `s` at `s` (clamped to the path),
    /// written into the three slices (dof each).
    pub(crate) fn eval_into(&self, s: f64, q: &mut [f64], dq: &mut [f64], ddq: &mut [f64]) {
        let m = self.knots.len();
        let n = self.dof;
        if m < 2 {
            for j in 0..n {
                q[j] = self.values.get(j).copied().unwrap_or(0.0);
                dq[j] = 0.0;
                ddq[j] = 0.0;
            }
            return;
        }
        let s = s.clamp(0.0, self.length());
        let i = match self.knots.partition_point(|&k| k <= s) {
            0 => 0,
            p => (p - 1).min(m - 2),
        };
        let h = self.knots[i + 1] - self.knots[i];
        let (t0, t1) = (s - self.knots[i], self.knots[i + 1] - s);
        for j in 0..n {
            let (y0, y1) = (self.values[i * n + j], self.values[(i + 1) * n + j]);
            let (m0, m1) = (self.second[i * n + j], self.second[(i + 1) * n + j]);
            q[j] = m0 * t1 * t1 * t1 / (6.0 * h)
                + m1 * t0 * t0 * t0 / (6.0 * h)
                + (y0 / h - m0 * h / 6.0) * t1
                + (y1 / h - m1 * h / 6.0) * t0;
            dq[j] = -m0 * t1 * t1 / (2.0 * h) + m1 * t0 * t0 / (2.0 * h) + (y1 - y0) / h
                - (m1 - m0) * h / 6.0;
            ddq[j] = (m0 * t1 + m1 * t0) / h;
        }
    }
}

fn validate(
    waypoints: &[Vec<f64>],
    velocity_limits_rad_s: &[f64],
    acceleration_limits_rad_s2: &[f64],
    options: &RetimeOptions,
) -> Result<usize, TimingError> {
    let n = velocity_limits_rad_s.len();
    if waypoints.is_empty() {
        return Err(TimingError::Empty);
    }
    if options.grid_per_segment == 0 {
        return Err(TimingError::InvalidGrid);
    }
    if acceleration_limits_rad_s2.len() != n {
        return Err(TimingError::WrongLength {
            index: 0,
            expected: n,
            got: acceleration_limits_rad_s2.len(),
        });
    }
    for (field, limits) in [
        ("velocity_limits_rad_s", velocity_limits_rad_s),
        ("acceleration_limits_rad_s2", acceleration_limits_rad_s2),
    ] {
        if let Some(joint) = limits.iter().position(|v| v.is_nan() || *v <= 0.0) {
            return Err(TimingError::InvalidLimit {
                field,
                joint,
                value: limits[joint],
            });
        }
    }
    for (index, w) in waypoints.iter().enumerate() {
        if w.len() != n {
            return Err(TimingError::WrongLength {
                index,
                expected: n,
                got: w.len(),
            });
        }
        if let Some(joint) = w.iter().position(|v| !v.is_finite()) {
            return Err(TimingError::NonFinite { index, joint });
        }
    }
    Ok(n)
}

/// Times the joint path through `waypoints` (a natural cubic spline through them, parameterised
/// by cumulative joint-space chord length) under the limits, with the chosen law. The path starts
/// and ends at rest.
pub fn retime(
    waypoints: &[Vec<f64>],
    velocity_limits_rad_s: &[f64],
    acceleration_limits_rad_s2: &[f64],
    options: &RetimeOptions,
) -> Result<TimedJointPath, TimingError> {
    let n = validate(
        waypoints,
        velocity_limits_rad_s,
        acceleration_limits_rad_s2,
        options,
    )?;
    let spline = JointSpline::new(waypoints, n);
    let segments = spline.knots().len().saturating_sub(1);
    if segments == 0 {
        let q = waypoints[0].clone();
        return Ok(TimedJointPath {
            times_s: vec![0.0],
            positions_rad: vec![q],
            velocities_rad_s: vec![vec![0.0; n]],
            accelerations_rad_s2: vec![vec![0.0; n]],
            duration_s: 0.0,
        });
    }
    let per = options.grid_per_segment as usize;
    let mut grid = Vec::with_capacity(segments * per + 1);
    for w in spline.knots().windows(2) {
        for k in 0..per {
            grid.push(w[0] + (w[1] - w[0]) * k as f64 / per as f64);
        }
    }
    grid.push(spline.length());
    Ok(match options.law {
        TimeLaw::TimeOptimal => topp_ra(
            &spline,
            &grid,
            velocity_limits_rad_s,
            acceleration_limits_rad_s2,
        ),
        TimeLaw::Cosine => cosine_timing(
            &spline,
            &grid,
            velocity_limits_rad_s,
            acceleration_limits_rad_s2,
        ),
    })
}

/// The model's joint velocity and acceleration limits times the given fractions (for
/// [`retime`]; execution runs at a configurable fraction of the limits).
pub fn model_limits(
    model: &crate::model::RobotModel,
    velocity_scale: f64,
    acceleration_scale: f64,
) -> (Vec<f64>, Vec<f64>) {
    model
        .joints()
        .iter()
        .map(|j| {
            (
                velocity_scale * j.velocity_limit_rad_s,
                acceleration_scale * j.acceleration_limit_rad_s2,
            )
        })
        .unzip()
}

/// Path derivatives on the grid, row-major (grid point, joint).
fn derivatives_on(spline: &JointSpline, grid: &[f64], n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut q = vec![0.0; grid.len() * n];
    let mut dq = vec![0.0; grid.len() * n];
    let mut ddq = vec![0.0; grid.len() * n];
    for (i, &s) in grid.iter().enumerate() {
        let r = i * n..(i + 1) * n;
        spline.eval_into(s, &mut q[r.clone()], &mut dq[r.clone()], &mut ddq[r]);
    }
    (q, dq, ddq)
}

/// A bound `u >= alpha + beta x` (lower) or `u <= alpha + beta x` (upper) on the path
/// acceleration `u = s''` as a function of `x = s'^2`.
#[derive(Debug, Clone, Copy)]
struct Line {
    alpha: f64,
    beta: f64,
}

/// The acceleration constraints of one grid point as lines in (x, u), plus the largest x the
/// velocity limits (and joints with no leverage on u) allow.
fn constraint_lines(
    dq: &[f64],
    ddq: &[f64],
    v_max: &[f64],
    a_max: &[f64],
    lower: &mut Vec<Line>,
    upper: &mut Vec<Line>,
) -> f64 {
    lower.clear();
    upper.clear();
    let mut x_max = f64::INFINITY;
    for j in 0..dq.len() {
        let (a, b) = (dq[j], ddq[j]);
        if a.abs() > 1e-12 && v_max[j].is_finite() {
            x_max = x_max.min((v_max[j] / a).powi(2));
        }
        if !a_max[j].is_finite() {
            continue;
        }
        if a.abs() > 1e-12 {
            let lo = Line {
                alpha: -a_max[j] / a,
                beta: -b / a,
            };
            let hi = Line {
                alpha: a_max[j] / a,
                beta: -b / a,
            };
            if a > 0.0 {
                lower.push(lo);
                upper.push(hi);
            } else {
                lower.push(hi);
                upper.push(lo);
            }
        } else if b.abs() > 1e-12 {
            x_max = x_max.min(a_max[j] / b.abs());
        }
    }
    x_max
}

/// TOPP-RA with collocation: backward pass of controllable sets `[0, hi_i]`, forward greedy pass
/// taking the largest admissible `u` at each grid point.
fn topp_ra(spline: &JointSpline, grid: &[f64], v_max: &[f64], a_max: &[f64]) -> TimedJointPath {
    let n = v_max.len();
    let m = grid.len();
    let (q, dq, ddq) = derivatives_on(spline, grid, n);
    let mut lower = Vec::with_capacity(n + 1);
    let mut upper = Vec::with_capacity(n + 1);
    let mut hi = vec![0.0; m];
    // Rest at the end: hi[m - 1] = 0.
    for i in (0..m - 1).rev() {
        let delta = grid[i + 1] - grid[i];
        let r = i * n..(i + 1) * n;
        let mut x_max = constraint_lines(
            &dq[r.clone()],
            &ddq[r],
            v_max,
            a_max,
            &mut lower,
            &mut upper,
        );
        // Reaching the next controllable set: 0 <= x + 2 delta u <= hi[i + 1].
        lower.push(Line {
            alpha: 0.0,
            beta: -1.0 / (2.0 * delta),
        });
        upper.push(Line {
            alpha: hi[i + 1] / (2.0 * delta),
            beta: -1.0 / (2.0 * delta),
        });
        // Feasible iff every upper line is above every lower line; each pair is linear in x and
        // holds at x = 0, so the largest feasible x is the first crossing.
        for up in &upper {
            for lo in &lower {
                let c = up.alpha - lo.alpha;
                let d = up.beta - lo.beta;
                if d < 0.0 {
                    x_max = x_max.min((-c / d).max(0.0));
                }
            }
        }
        hi[i] = x_max;
    }
    let mut x = vec![0.0; m];
    let mut u = vec![0.0; m];
    for i in 0..m - 1 {
        let delta = grid[i + 1] - grid[i];
        let r = i * n..(i + 1) * n;
        constraint_lines(
            &dq[r.clone()],
            &ddq[r],
            v_max,
            a_max,
            &mut lower,
            &mut upper,
        );
        let mut u_max = (hi[i + 1] - x[i]) / (2.0 * delta);
        let mut u_min = -x[i] / (2.0 * delta);
        for up in &upper {
            u_max = u_max.min(up.alpha + up.beta * x[i]);
        }
        for lo in &lower {
            u_min = u_min.max(lo.alpha + lo.beta * x[i]);
        }
        // Rounding can leave u_max a hair below u_min; the lower bound keeps x >= 0.
        u[i] = u_max.max(u_min);
        x[i + 1] = (x[i] + 2.0 * delta * u[i]).clamp(0.0, hi[i + 1]);
    }
    let mut times_s = Vec::with_capacity(m);
    let mut t = 0.0;
    times_s.push(0.0);
    for i in 0..m - 1 {
        let delta = grid[i + 1] - grid[i];
        let speed = x[i].sqrt() + x[i + 1].sqrt();
        t += if speed > 0.0 {
            2.0 * delta / speed
        } else {
            0.0
        };
        times_s.push(t);
    }
    let rows = |f: &dyn Fn(usize, usize) -> f64| -> Vec<Vec<f64>> {
        (0..m).map(|i| (0..n).map(|j| f(i, j)).collect()).collect()
    };
    TimedJointPath {
        positions_rad: rows(&|i, j| q[i * n + j]),
        velocities_rad_s: rows(&|i, j| dq[i * n + j] * x[i].sqrt()),
        accelerations_rad_s2: rows(&|i, j| {
            // The grid constrains each interval at its start; the last sample has no interval of
            // its own and repeats the last one's.
            let k = i.min(m - 2);
            ddq[k * n + j] * x[k] + dq[k * n + j] * u[k]
        }),
        duration_s: t,
        times_s,
    }
}

/// The cosine law `s = L s_c(t / T)` with the smallest `T` that respects the limits on a grid
/// four times as fine as the parameterisation grid (in normalised time).
fn cosine_timing(
    spline: &JointSpline,
    grid: &[f64],
    v_max: &[f64],
    a_max: &[f64],
) -> TimedJointPath {
    let n = v_max.len();
    let length = spline.length();
    let checks = 4 * grid.len();
    let (mut q, mut dq, mut ddq) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut duration_s = 0.0f64;
    for k in 0..=checks {
        let w = k as f64 / checks as f64;
        spline.eval_into(length * cosine_progress(w), &mut q, &mut dq, &mut ddq);
        let (sr, sa) = (
            length * cosine_progress_rate(w),
            length * cosine_progress_accel(w),
        );
        for j in 0..n {
            duration_s = duration_s.max((dq[j] * sr).abs() / v_max[j]);
            duration_s = duration_s.max(((ddq[j] * sr * sr + dq[j] * sa).abs() / a_max[j]).sqrt());
        }
    }
    // Samples at the parameterisation grid's count, uniform in time.
    let m = grid.len();
    let mut out = TimedJointPath {
        times_s: Vec::with_capacity(m),
        positions_rad: Vec::with_capacity(m),
        velocities_rad_s: Vec::with_capacity(m),
        accelerations_rad_s2: Vec::with_capacity(m),
        duration_s,
    };
    for i in 0..m {
        let w = i as f64 / (m - 1) as f64;
        spline.eval_into(length * cosine_progress(w), &mut q, &mut dq, &mut ddq);
        let (mut sr, sa) = (
            length * cosine_progress_rate(w),
            length * cosine_progress_accel(w),
        );
        let t_scale = if duration_s > 0.0 {
            1.0 / duration_s
        } else {
            0.0
        };
        if i == 0 || i == m - 1 {
            // sin(pi) is 1.2e-16, not 0: the law is at rest at both ends by definition.
            sr = 0.0;
        }
        out.times_s.push(w * duration_s);
        out.positions_rad.push(q.clone());
        out.velocities_rad_s
            .push((0..n).map(|j| dq[j] * sr * t_scale).collect());
        out.accelerations_rad_s2.push(
            (0..n)
                .map(|j| (ddq[j] * sr * sr + dq[j] * sa) * t_scale * t_scale)
                .collect(),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wave(m: usize) -> Vec<Vec<f64>> {
        (0..m)
            .map(|i| {
                let t = i as f64 / (m - 1) as f64;
                (0..7)
                    .map(|j| (1.0 + 0.2 * j as f64) * (3.0 * t + j as f64).sin())
                    .collect()
            })
            .collect()
    }

    const V: [f64; 7] = [1.3963, 1.3963, 1.3963, 1.3963, 1.2218, 1.2218, 1.2218];
    const A: [f64; 7] = [1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0];

    fn max_ratio(p: &TimedJointPath) -> (f64, f64) {
        let mut rv = 0.0f64;
        let mut ra = 0.0f64;
        for (v, a) in p.velocities_rad_s.iter().zip(&p.accelerations_rad_s2) {
            for j in 0..7 {
                rv = rv.max(v[j].abs() / V[j]);
                ra = ra.max(a[j].abs() / A[j]);
            }
        }
        (rv, ra)
    }

    #[test]
    fn model_limits_are_scaled() {
        let (v, a) = model_limits(&crate::model::RobotModel::gen3_robotiq_2f85(), 0.5, 1.0);
        assert_eq!(v[0], 0.5 * 1.3963);
        assert_eq!(a, A);
    }

    #[test]
    fn spline_interpolates_with_natural_ends() {
        let w = wave(10);
        let s = JointSpline::new(&w, 7);
        let (mut q, mut dq, mut ddq) = ([0.0; 7], [0.0; 7], [0.0; 7]);
        for (k, &knot) in s.knots().iter().enumerate() {
            s.eval_into(knot, &mut q, &mut dq, &mut ddq);
            for j in 0..7 {
                assert!((q[j] - w[k][j]).abs() < 1e-12);
            }
        }
        s.eval_into(s.length(), &mut q, &mut dq, &mut ddq);
        assert!(ddq.iter().all(|v| v.abs() < 1e-9));
        // Derivatives agree with central differences mid-segment.
        let x = 0.37 * s.length();
        let h = 1e-6;
        let (mut qp, mut qm) = ([0.0; 7], [0.0; 7]);
        let (mut t1, mut t2) = ([0.0; 7], [0.0; 7]);
        s.eval_into(x + h, &mut qp, &mut t1, &mut t2);
        s.eval_into(x - h, &mut qm, &mut t1, &mut t2);
        s.eval_into(x, &mut q, &mut dq, &mut ddq);
        for j in 0..7 {
            assert!(((qp[j] - qm[j]) / (2.0 * h) - dq[j]).abs() < 1e-6);
        }
    }

    #[test]
    fn time_optimal_respects_limits_and_beats_cosine() {
        let w = wave(100);
        let opt = RetimeOptions {
            law: TimeLaw::TimeOptimal,
            ..RetimeOptions::default()
        };
        let fast = retime(&w, &V, &A, &opt).unwrap();
        let (rv, ra) = max_ratio(&fast);
        assert!(rv <= 1.0 + 1e-9 && ra <= 1.0 + 1e-9, "{rv} {ra}");
        // Time-optimal: some limit is active.
        assert!(rv > 0.99 || ra > 0.99);
        assert_eq!(fast.velocities_rad_s[0], vec![0.0; 7]);
        assert!(
            fast.velocities_rad_s
                .last()
                .unwrap()
                .iter()
                .all(|v| v.abs() < 1e-12)
        );
        assert!(fast.times_s.windows(2).all(|t| t[1] > t[0]));
        assert_eq!(*fast.times_s.last().unwrap(), fast.duration_s);

        let slow = retime(&w, &V, &A, &RetimeOptions::default()).unwrap();
        let (rv, ra) = max_ratio(&slow);
        assert!(rv <= 1.0 + 1e-6 && ra <= 1.0 + 1e-6, "{rv} {ra}");
        assert!(
            rv > 0.98 || ra > 0.98,
            "cosine duration is not the smallest: {rv} {ra}"
        );
        assert!(fast.duration_s < slow.duration_s);
        assert_eq!(slow.velocities_rad_s[0], vec![0.0; 7]);
        assert_eq!(*slow.velocities_rad_s.last().unwrap(), vec![0.0; 7]);
    }

    #[test]
    fn straight_line_is_bang_coast_bang() {
        // One joint moves 2 rad, v = 0.5, a = 1: T = D / v + v / a = 4.5 s.
        let w = vec![vec![0.0], vec![2.0]];
        let opt = RetimeOptions {
            law: TimeLaw::TimeOptimal,
            grid_per_segment: 2000,
        };
        let p = retime(&w, &[0.5], &[1.0], &opt).unwrap();
        assert!((p.duration_s - 4.5).abs() < 2e-3, "{}", p.duration_s);
        // Short move, never reaching v: T = 2 sqrt(D / a).
        let p = retime(&w, &[5.0], &[1.0], &opt).unwrap();
        assert!(
            (p.duration_s - 2.0 * 2.0f64.sqrt()).abs() < 2e-3,
            "{}",
            p.duration_s
        );
    }

    #[test]
    fn degenerate_and_bad_input() {
        let p = retime(
            &vec![vec![1.0, 2.0]; 3],
            &[1.0; 2],
            &[1.0; 2],
            &RetimeOptions::default(),
        )
        .unwrap();
        assert_eq!(p.duration_s, 0.0);
        assert_eq!(p.positions_rad, vec![vec![1.0, 2.0]]);
        let o = RetimeOptions::default();
        assert_eq!(retime(&[], &[1.0], &[1.0], &o), Err(TimingError::Empty));
        assert_eq!(
            retime(&[vec![0.0], vec![0.0, 1.0]], &[1.0], &[1.0], &o),
            Err(TimingError::WrongLength {
                index: 1,
                expected: 1,
                got: 2
            })
        );
        assert_eq!(
            retime(&[vec![0.0], vec![f64::NAN]], &[1.0], &[1.0], &o),
            Err(TimingError::NonFinite { index: 1, joint: 0 })
        );
        assert!(matches!(
            retime(&[vec![0.0]], &[0.0], &[1.0], &o),
            Err(TimingError::InvalidLimit {
                field: "velocity_limits_rad_s",
                ..
            })
        ));
        let g = RetimeOptions {
            grid_per_segment: 0,
            ..o
        };
        assert_eq!(
            retime(&[vec![0.0]], &[1.0], &[1.0], &g),
            Err(TimingError::InvalidGrid)
        );
    }

    #[test]
    fn cosine_functions_are_consistent() {
        let h = 1e-6;
        for k in 1..10 {
            let u = k as f64 / 10.0;
            let d = (cosine_progress(u + h) - cosine_progress(u - h)) / (2.0 * h);
            assert!((d - cosine_progress_rate(u)).abs() < 1e-6);
            let dd = (cosine_progress_rate(u + h) - cosine_progress_rate(u - h)) / (2.0 * h);
            assert!((dd - cosine_progress_accel(u)).abs() < 1e-5);
        }
        assert_eq!(cosine_progress(0.0), 0.0);
        assert_eq!(cosine_progress(1.0), 1.0);
    }
}
