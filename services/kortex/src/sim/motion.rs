//! Pure trajectory interpolation and the progress plan of the simulated arm.
//!
//! The plan is a pure function of `(trajectory, progress_period_s)`: `Started` at t = 0, a
//! `Moving` event at every trajectory-time tick `k * period` strictly inside (0, T), a
//! `WaypointReached { index }` at each point's time strictly inside (0, T) (before a tick at
//! the same time), and `Done` at T. Tick times are `k as f64 * period` (never accumulated), so
//! the same inputs give bit-identical events whatever the wall clock does.

use crate::types::{JointState, JointTrajectory, Progress, ProgressStatus};

/// Joint state at trajectory time `t_s`: cubic Hermite between points when both have
/// velocities, linear otherwise; held at the first point before it and at the last after it.
/// The trajectory must have passed structure validation (non-empty, consistent counts).
/// Public (as `holoplan_kortex::sim_joint_state_at`) so that tests can check the motion the
/// simulated arm follows between points, not a copy of it.
pub fn sample(trajectory: &JointTrajectory, t_s: f64) -> JointState {
    let points = &trajectory.points;
    let Some(first) = points.first() else {
        return JointState::default();
    };
    if t_s <= first.time_from_start_s {
        return JointState::at_rest(first.positions_rad.clone());
    }
    // Index of the first point with time > t_s: the segment is [i - 1, i].
    let i = points.partition_point(|p| p.time_from_start_s <= t_s);
    let (Some(a), Some(b)) = (points.get(i.wrapping_sub(1)), points.get(i)) else {
        let last = points.last().unwrap_or(first);
        let velocities_rad_s = if last.velocities_rad_s.is_empty() {
            vec![0.0; last.positions_rad.len()]
        } else {
            last.velocities_rad_s.clone()
        };
        return JointState {
            positions_rad: last.positions_rad.clone(),
            velocities_rad_s,
        };
    };
    let h = b.time_from_start_s - a.time_from_start_s;
    let s = (t_s - a.time_from_start_s) / h;
    let hermite = !a.velocities_rad_s.is_empty() && !b.velocities_rad_s.is_empty();
    let n = a.positions_rad.len();
    let mut positions_rad = Vec::with_capacity(n);
    let mut velocities_rad_s = Vec::with_capacity(n);
    for j in 0..n {
        let q0 = a.positions_rad.get(j).copied().unwrap_or(0.0);
        let q1 = b.positions_rad.get(j).copied().unwrap_or(q0);
        if hermite {
            let v0 = a.velocities_rad_s.get(j).copied().unwrap_or(0.0);
            let v1 = b.velocities_rad_s.get(j).copied().unwrap_or(0.0);
            let (s2, s3) = (s * s, s * s * s);
            let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
            let h10 = s3 - 2.0 * s2 + s;
            let h01 = -2.0 * s3 + 3.0 * s2;
            let h11 = s3 - s2;
            positions_rad.push(h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1);
            let d00 = 6.0 * s2 - 6.0 * s;
            let d10 = 3.0 * s2 - 4.0 * s + 1.0;
            let d01 = -6.0 * s2 + 6.0 * s;
            let d11 = 3.0 * s2 - 2.0 * s;
            velocities_rad_s.push((d00 * q0 + d01 * q1) / h + d10 * v0 + d11 * v1);
        } else {
            positions_rad.push(q0 + s * (q1 - q0));
            velocities_rad_s.push((q1 - q0) / h);
        }
    }
    JointState {
        positions_rad,
        velocities_rad_s,
    }
}

fn fraction(t_s: f64, duration_s: f64) -> f64 {
    if duration_s > 0.0 {
        (t_s / duration_s).clamp(0.0, 1.0)
    } else {
        1.0
    }
}

/// The progress events the simulated arm emits for `trajectory` when nothing interrupts it,
/// in order (see the module doc). `progress_period_s` must be > 0; the trajectory must be
/// structurally valid. Public so that tests and replays can compare against it. The arm itself
/// never builds this list: it steps a [`PlanCursor`], one event per tick.
pub fn progress_plan(trajectory: &JointTrajectory, progress_period_s: f64) -> Vec<Progress> {
    let mut cursor = PlanCursor::new(trajectory, progress_period_s);
    std::iter::from_fn(|| cursor.next_event(trajectory)).collect()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Start,
    Moving,
    Finished,
}

/// The progress plan one event at a time: constant state and constant work per event (one
/// [`sample`], a look at the next point), so nothing is done or allocated up front in
/// proportion to a trajectory's duration. Stepped with the trajectory it was made for.
#[derive(Clone, Debug)]
pub(crate) struct PlanCursor {
    period_s: f64,
    period_ok: bool,
    duration_s: f64,
    /// Next tick: `k * period_s`.
    k: u64,
    /// Next point index that may be a waypoint event.
    next_point: usize,
    seq: u32,
    phase: Phase,
}

impl PlanCursor {
    /// A cursor at the start of `trajectory`'s plan.
    pub(crate) fn new(trajectory: &JointTrajectory, progress_period_s: f64) -> Self {
        Self {
            period_s: progress_period_s,
            period_ok: progress_period_s.is_finite() && progress_period_s > 0.0,
            duration_s: trajectory.duration_s(),
            k: 1,
            next_point: 0,
            seq: 0,
            phase: Phase::Start,
        }
    }

    fn event(
        &mut self,
        trajectory: &JointTrajectory,
        t_s: f64,
        status: ProgressStatus,
    ) -> Progress {
        let seq = self.seq;
        self.seq = self.seq.saturating_add(1);
        Progress {
            seq,
            time_from_start_s: t_s,
            fraction: fraction(t_s, self.duration_s),
            joints: sample(trajectory, t_s),
            status,
        }
    }

    /// The next waypoint strictly inside (0, T) at or after `next_point`: points' times
    /// strictly increase, so only the first point can be at 0 and only the last at T.
    fn peek_waypoint(&mut self, trajectory: &JointTrajectory) -> Option<(usize, f64)> {
        while let Some(point) = trajectory.points.get(self.next_point) {
            let t_s = point.time_from_start_s;
            if t_s > 0.0 && t_s < self.duration_s {
                return Some((self.next_point, t_s));
            }
            if t_s >= self.duration_s {
                return None;
            }
            self.next_point += 1;
        }
        None
    }

    /// The next event of the plan, `None` after `Done`.
    pub(crate) fn next_event(&mut self, trajectory: &JointTrajectory) -> Option<Progress> {
        match self.phase {
            Phase::Start => {
                self.phase = Phase::Moving;
                Some(self.event(trajectory, 0.0, ProgressStatus::Started))
            }
            Phase::Moving => {
                #[allow(clippy::cast_precision_loss)] // tick counts stay far below 2^52
                let tick_s = self.k as f64 * self.period_s;
                let tick_inside = self.period_ok && tick_s < self.duration_s;
                match self.peek_waypoint(trajectory) {
                    Some((index, t_s)) if !tick_inside || t_s <= tick_s => {
                        self.next_point = index + 1;
                        Some(self.event(trajectory, t_s, ProgressStatus::WaypointReached { index }))
                    }
                    _ if tick_inside => {
                        self.k += 1;
                        Some(self.event(trajectory, tick_s, ProgressStatus::Moving))
                    }
                    _ => {
                        self.phase = Phase::Finished;
                        let duration_s = self.duration_s;
                        Some(self.event(trajectory, duration_s, ProgressStatus::Done))
                    }
                }
            }
            Phase::Finished => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::TrajectoryPoint;

    fn traj() -> JointTrajectory {
        JointTrajectory {
            points: vec![
                TrajectoryPoint {
                    time_from_start_s: 0.0,
                    positions_rad: vec![0.0, 1.0],
                    velocities_rad_s: vec![0.0, 0.0],
                },
                TrajectoryPoint {
                    time_from_start_s: 0.1,
                    positions_rad: vec![0.05, 1.0],
                    velocities_rad_s: vec![0.5, 0.0],
                },
                TrajectoryPoint {
                    time_from_start_s: 0.23,
                    positions_rad: vec![0.1, 0.9],
                    velocities_rad_s: vec![0.0, 0.0],
                },
            ],
        }
    }

    #[test]
    fn plan_has_start_ticks_waypoints_and_done_in_time_order() {
        let plan = progress_plan(&traj(), 0.05);
        let statuses: Vec<_> = plan.iter().map(|p| p.status.clone()).collect();
        assert_eq!(
            statuses,
            vec![
                ProgressStatus::Started,
                ProgressStatus::Moving,
                ProgressStatus::WaypointReached { index: 1 },
                ProgressStatus::Moving,
                ProgressStatus::Moving,
                ProgressStatus::Moving,
                ProgressStatus::Done,
            ]
        );
        for (i, p) in plan.iter().enumerate() {
            assert_eq!(p.seq as usize, i);
        }
        for w in plan.windows(2) {
            assert!(w[0].time_from_start_s <= w[1].time_from_start_s);
            assert!(w[0].fraction <= w[1].fraction);
        }
        let last = plan.last().unwrap();
        assert_eq!(last.fraction, 1.0);
        assert_eq!(last.joints.positions_rad, vec![0.1, 0.9]);
        // The waypoint event carries exactly the waypoint.
        assert_eq!(plan[2].joints.positions_rad, vec![0.05, 1.0]);
        assert_eq!(plan[2].joints.velocities_rad_s, vec![0.5, 0.0]);
    }

    /// The plan as it was built before the cursor existed (all at once), kept as the
    /// reference the cursor must reproduce bit for bit.
    fn reference_plan(trajectory: &JointTrajectory, progress_period_s: f64) -> Vec<Progress> {
        let duration_s = trajectory.duration_s();
        let mut events = Vec::new();
        let push = |events: &mut Vec<Progress>, t_s: f64, status: ProgressStatus| {
            let seq = u32::try_from(events.len()).unwrap();
            events.push(Progress {
                seq,
                time_from_start_s: t_s,
                fraction: fraction(t_s, duration_s),
                joints: sample(trajectory, t_s),
                status,
            });
        };
        push(&mut events, 0.0, ProgressStatus::Started);
        let mut waypoints = trajectory
            .points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.time_from_start_s > 0.0 && p.time_from_start_s < duration_s)
            .map(|(index, p)| (index, p.time_from_start_s))
            .peekable();
        let mut k: u64 = 1;
        loop {
            let tick_s = k as f64 * progress_period_s;
            let tick_inside = tick_s < duration_s;
            match waypoints.peek() {
                Some(&(index, t_s)) if !tick_inside || t_s <= tick_s => {
                    push(&mut events, t_s, ProgressStatus::WaypointReached { index });
                    waypoints.next();
                }
                _ if tick_inside => {
                    push(&mut events, tick_s, ProgressStatus::Moving);
                    k += 1;
                }
                _ => break,
            }
        }
        push(&mut events, duration_s, ProgressStatus::Done);
        events
    }

    #[test]
    fn cursor_reproduces_the_all_at_once_plan_bit_for_bit() {
        let mut dense = traj();
        // Waypoints on tick times, between ticks, and several between two ticks.
        for (i, t) in [0.3, 0.32, 0.33, 0.34, 0.4, 0.45].iter().enumerate() {
            dense.points.push(TrajectoryPoint {
                time_from_start_s: *t,
                positions_rad: vec![0.1 + 0.01 * i as f64, 0.9],
                velocities_rad_s: vec![0.0, 0.0],
            });
        }
        for (trajectory, period) in [(traj(), 0.05), (traj(), 0.02), (dense, 0.04)] {
            let got = progress_plan(&trajectory, period);
            let want = reference_plan(&trajectory, period);
            assert_eq!(got, want);
            for (x, y) in got.iter().zip(&want) {
                assert_eq!(x.time_from_start_s.to_bits(), y.time_from_start_s.to_bits());
                assert_eq!(x.fraction.to_bits(), y.fraction.to_bits());
            }
        }
    }

    #[test]
    fn plan_is_a_pure_function_bit_for_bit() {
        let a = progress_plan(&traj(), 0.02);
        let b = progress_plan(&traj(), 0.02);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.time_from_start_s.to_bits(), y.time_from_start_s.to_bits());
            for (p, q) in x.joints.positions_rad.iter().zip(&y.joints.positions_rad) {
                assert_eq!(p.to_bits(), q.to_bits());
            }
        }
    }

    #[test]
    fn hermite_sample_is_continuous_and_hits_points() {
        let t = traj();
        let eps = 1e-9;
        for p in &t.points {
            let s = sample(&t, p.time_from_start_s);
            for (a, b) in s.positions_rad.iter().zip(&p.positions_rad) {
                assert!((a - b).abs() < 1e-12);
            }
            let before = sample(&t, p.time_from_start_s - eps);
            for (a, b) in before.positions_rad.iter().zip(&s.positions_rad) {
                assert!((a - b).abs() < 1e-6);
            }
        }
        // Held before the start and after the end.
        assert_eq!(sample(&t, -1.0).positions_rad, vec![0.0, 1.0]);
        assert_eq!(sample(&t, 9.0).positions_rad, vec![0.1, 0.9]);
    }

    #[test]
    fn linear_sample_without_velocities() {
        let mut t = traj();
        for p in &mut t.points {
            p.velocities_rad_s.clear();
        }
        let s = sample(&t, 0.05);
        assert!((s.positions_rad[0] - 0.025).abs() < 1e-12);
        assert!((s.velocities_rad_s[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn single_point_trajectory_starts_and_ends() {
        let t = JointTrajectory {
            points: vec![TrajectoryPoint {
                time_from_start_s: 0.0,
                positions_rad: vec![0.0],
                velocities_rad_s: vec![],
            }],
        };
        let plan = progress_plan(&t, 0.05);
        assert_eq!(plan.len(), 2);
        assert_eq!(plan[1].status, ProgressStatus::Done);
        assert_eq!(plan[1].fraction, 1.0);
    }
}
