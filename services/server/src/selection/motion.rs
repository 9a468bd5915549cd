//! The paper's selection by hologram motion, as a pure function of the frames and the previous
//! frame.
//!
//! Contract:
//! - Frames are numbered over the session (`frame_index` 0, 1, ...), whether accepted or skipped,
//!   so an index names the frame as the headset sent it.
//! - A frame less than [`MIN_FRAME_INTERVAL_S`] after the previous *accepted* frame is skipped
//!   (counted, not an error): the rule compares frames at most [`MAX_FRAME_RATE_HZ`] apart, so a
//!   headset rendering faster cannot spread one drag over sub-threshold steps.
//! - For an accepted frame with a predecessor (the previous accepted frame of the same plan), each
//!   candidate present in both gets the sum over its holograms of `|p_now - p_prev|` (same index).
//!   Exactly one sum above the threshold chooses that candidate; two or more is ambiguous and
//!   chooses nothing; none changes nothing. The first frame of a plan has no predecessor.
//! - Positions are compared in the base frame: a frame's `frame` says what they are, BASE taken
//!   as it is (any fixed frame, the same in every frame, works), WORLD mapped through the
//!   session's handedness and calibration ([`SessionFrames`]; FAILED_PRECONDITION naming
//!   `frames[i].frame` without a calibration).
//! - A choice of the candidate already selected is no event (a drag lasts many frames).
//! - The whole batch is validated as it is applied; on any error nothing changes (the caller keeps
//!   the old state). No clock: the same frames after the same previous frame give the same
//!   events at the same indices.

use holoplan_planner::math::Point;
use holoplan_proto::{
    convert::{self, FieldPath},
    pb,
};

use crate::{error::ServiceError, frames::SessionFrames, limits::Limits, stored::StoredPlan};

/// The highest frame rate the motion rule looks at, Hz.
pub(crate) const MAX_FRAME_RATE_HZ: f64 = 120.0;
/// Frames closer than this (s) after the previous accepted frame are skipped.
pub(crate) const MIN_FRAME_INTERVAL_S: f64 = 1.0 / MAX_FRAME_RATE_HZ;
/// Timestamp jitter tolerated at the frame-rate limit (s), so that a headset at exactly
/// [`MAX_FRAME_RATE_HZ`] is not skipped by rounding.
pub(crate) const FRAME_INTERVAL_TOLERANCE_S: f64 = 1e-6;

/// One path's holograms inside a [`TrackedFrame`]'s flat position list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PathSpan {
    /// Index of the candidate in its plan.
    candidate: usize,
    /// First position.
    start: usize,
    /// Number of holograms.
    len: usize,
}

/// The positions of one frame, flat (no allocation per path).
#[derive(Debug, Clone, Default, PartialEq)]
struct TrackedFrame {
    time_s: f64,
    paths: Vec<PathSpan>,
    positions: Vec<Point>,
}

impl TrackedFrame {
    fn clear(&mut self) {
        self.paths.clear();
        self.positions.clear();
    }

    fn span(&self, candidate: usize) -> Option<PathSpan> {
        self.paths
            .iter()
            .copied()
            .find(|s| s.candidate == candidate)
    }

    fn positions(&self, span: PathSpan) -> &[Point] {
        self.positions
            .get(span.start..span.start + span.len)
            .unwrap_or(&[])
    }
}

/// What the motion rule remembers between batches.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct MotionState {
    /// The plan the remembered frame belongs to.
    plan_id: Option<String>,
    /// Frames received in the session (the next frame's index).
    frames_total: u64,
    /// Frames skipped by the frame-rate limit in the session.
    frames_skipped: u64,
    /// Time of the last frame received for this plan (frames must not go back in time).
    last_time_s: Option<f64>,
    /// The last accepted frame of this plan.
    previous: Option<TrackedFrame>,
}

/// Something a frame caused.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum MotionEvent {
    /// Exactly one path moved beyond the threshold and it was not already selected.
    Selected {
        /// The frame.
        frame_index: u64,
        /// The candidate's index in the plan.
        candidate: usize,
        /// Its summed displacement, m.
        displacement_m: f64,
    },
    /// Several paths moved beyond the threshold in one frame.
    Ambiguous {
        /// The frame.
        frame_index: u64,
        /// The candidates that moved (by index in the plan, ascending) and their displacements.
        moved: Vec<(usize, f64)>,
    },
}

/// The result of one batch.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MotionOutcome {
    /// Events in frame order.
    pub events: Vec<MotionEvent>,
    /// The selected candidate (index in the plan) after the batch.
    pub selected: Option<usize>,
}

/// What a batch is checked against.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MotionContext<'a> {
    /// The session's current plan.
    pub plan: &'a StoredPlan,
    /// A path moving more than this (m) between frames is chosen.
    pub threshold_m: f64,
    /// Batch and path limits.
    pub limits: &'a Limits,
    /// The selected candidate of this plan before the batch, if any.
    pub selected: Option<usize>,
    /// The session state's wire name (for FAILED_PRECONDITION messages).
    pub state_name: &'static str,
    /// The session's frames, for WORLD frames.
    pub frames: SessionFrames,
}

impl MotionState {
    /// Frames received in the session so far.
    pub(crate) fn frames_total(&self) -> u64 {
        self.frames_total
    }

    /// Frames skipped by the frame-rate limit so far.
    pub(crate) fn frames_skipped(&self) -> u64 {
        self.frames_skipped
    }

    /// Applies `frames` after this state: the new state and what happened, or the first problem
    /// (and then this state stays as it was).
    pub(crate) fn apply(
        &self,
        context: &MotionContext<'_>,
        frames: &[pb::HologramFrame],
    ) -> Result<(MotionState, MotionOutcome), ServiceError> {
        let plan = context.plan;
        let root = FieldPath::root();
        convert::at_most(
            &root.field("frames"),
            frames.len(),
            context.limits.max_frames_per_batch,
        )?;
        // A frame remembered for another plan is not a predecessor: a new plan starts afresh.
        let mut next = if self.plan_id.as_deref() == Some(plan.id.as_str()) {
            self.clone()
        } else {
            MotionState {
                plan_id: Some(plan.id.clone()),
                frames_total: self.frames_total,
                frames_skipped: self.frames_skipped,
                last_time_s: None,
                previous: None,
            }
        };
        let mut selected = context.selected;
        let mut events = Vec::new();
        let mut current = TrackedFrame::default();
        let mut moved: Vec<(usize, f64)> = Vec::new();
        for (i, frame) in frames.iter().enumerate() {
            let frame_path = root.field("frames").index(i);
            let time_s = convert::finite(&frame_path.field("time_s"), frame.time_s)?;
            let frame_field = frame_path.field("frame");
            let positions_frame = convert::frame(&frame_field, frame.frame)?;
            if let Some(last_s) = next.last_time_s
                && time_s < last_s
            {
                return Err(frame_path
                    .field("time_s")
                    .error(format!(
                        "= {time_s}: must not be earlier than the previous frame's ({last_s})"
                    ))
                    .into());
            }
            current.clear();
            current.time_s = time_s;
            for (j, path) in frame.paths.iter().enumerate() {
                let path_path = frame_path.field("paths").index(j);
                let candidate = candidate_index(context, &path_path, &path.candidate_id)?;
                if current.span(candidate).is_some() {
                    return Err(path_path
                        .field("candidate_id")
                        .error(format!(
                            "candidate {:?} appears more than once in the frame",
                            path.candidate_id
                        ))
                        .into());
                }
                let positions_path = path_path.field("positions_m");
                convert::at_most(
                    &positions_path,
                    path.positions_m.len(),
                    context.limits.max_holograms_per_path,
                )?;
                if let Some(before) = next.previous.as_ref().and_then(|p| p.span(candidate))
                    && before.len != path.positions_m.len()
                {
                    return Err(positions_path
                        .error(format!(
                            "candidate {:?} had {} holograms in the previous frame, got {}; a \
                             path's hologram count must not change within a plan",
                            path.candidate_id,
                            before.len,
                            path.positions_m.len()
                        ))
                        .into());
                }
                let start = current.positions.len();
                for (k, p) in path.positions_m.iter().enumerate() {
                    let v = convert::vector3(&positions_path.index(k), p)?;
                    let p = context.frames.point_to_base(
                        &frame_field,
                        positions_frame,
                        Point::from(v),
                    )?;
                    current.positions.push(p);
                }
                current.paths.push(PathSpan {
                    candidate,
                    start,
                    len: path.positions_m.len(),
                });
            }

            let frame_index = next.frames_total;
            next.frames_total += 1;
            next.last_time_s = Some(time_s);
            let Some(previous) = next.previous.as_mut() else {
                next.previous = Some(std::mem::take(&mut current));
                continue;
            };
            if time_s - previous.time_s < MIN_FRAME_INTERVAL_S - FRAME_INTERVAL_TOLERANCE_S {
                next.frames_skipped += 1;
                continue;
            }
            moved.clear();
            for span in &current.paths {
                let Some(before) = previous.span(span.candidate) else {
                    continue;
                };
                let displacement_m: f64 = current
                    .positions(*span)
                    .iter()
                    .zip(previous.positions(before))
                    .map(|(now, prev)| (now - prev).norm())
                    .sum();
                if displacement_m > context.threshold_m {
                    moved.push((span.candidate, displacement_m));
                }
            }
            match moved.as_slice() {
                [] => {}
                &[(candidate, displacement_m)] => {
                    if selected != Some(candidate) {
                        selected = Some(candidate);
                        events.push(MotionEvent::Selected {
                            frame_index,
                            candidate,
                            displacement_m,
                        });
                    }
                }
                _ => {
                    moved.sort_by_key(|&(c, _)| c);
                    events.push(MotionEvent::Ambiguous {
                        frame_index,
                        moved: moved.clone(),
                    });
                }
            }
            std::mem::swap(previous, &mut current);
        }
        Ok((next, MotionOutcome { events, selected }))
    }
}

/// The index in the plan of the candidate a frame names: NOT_FOUND for an unknown id,
/// FAILED_PRECONDITION for a candidate without a path.
fn candidate_index(
    context: &MotionContext<'_>,
    path: &FieldPath,
    id: &str,
) -> Result<usize, ServiceError> {
    if id.is_empty() {
        return Err(path.field("candidate_id").error("is required").into());
    }
    let index = context
        .plan
        .candidates
        .iter()
        .position(|c| c.id == id)
        .ok_or_else(|| ServiceError::not_found("candidate", id))?;
    let candidate = context
        .plan
        .candidates
        .get(index)
        .ok_or_else(|| ServiceError::not_found("candidate", id))?;
    candidate.require_selectable(&format!("{path}.candidate_id"), context.state_name)?;
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{
        selection_rpc::tests::{plan_with, session_with},
        session::FlowState,
    };

    fn frame(time_s: f64, paths: Vec<(&str, Vec<[f64; 3]>)>) -> pb::HologramFrame {
        pb::HologramFrame {
            time_s,
            paths: paths
                .into_iter()
                .map(|(id, ps)| pb::PathHolograms {
                    candidate_id: (*id).to_owned(),
                    positions_m: ps
                        .iter()
                        .map(|p| pb::Vector3 {
                            x: p[0],
                            y: p[1],
                            z: p[2],
                        })
                        .collect(),
                })
                .collect(),
            frame: pb::Frame::Base as i32,
        }
    }

    fn context<'a>(plan: &'a StoredPlan, limits: &'a Limits) -> MotionContext<'a> {
        MotionContext {
            plan,
            threshold_m: 0.005,
            limits,
            selected: None,
            state_name: "SESSION_PLANNED",
            frames: session_with(FlowState::Planned, None).frames(),
        }
    }

    #[test]
    fn world_frames_are_compared_in_base_and_need_a_calibration() {
        let plan = plan_with(3);
        let limits = Limits::default();
        let mut world = drag(20, &["plan-1.c1"], 0.002, 7);
        for f in &mut world {
            f.frame = pb::Frame::World as i32;
        }
        // Not calibrated: refused, naming the frame's field; nothing applied.
        let e = MotionState::default()
            .apply(&context(&plan, &limits), &world)
            .unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }), "{e}");
        assert!(e.to_string().starts_with("frames[0].frame is WORLD"), "{e}");
        // A Unity session calibrated with a rotation: the same drag selects the same path at the
        // same frame (distances survive the rigid map), measured in base.
        let mut session = session_with(FlowState::Planned, None);
        session.spec.handedness = crate::session::ClientHandedness::UnityLeftHanded;
        session.calibration = Some(crate::session::SessionCalibration {
            base_from_world: holoplan_planner::math::Pose::from_parts(
                nalgebra::Translation3::new(0.3, 0.1, -0.2),
                nalgebra::UnitQuaternion::from_euler_angles(0.2, 0.1, 1.0),
            ),
        });
        let ctx = MotionContext {
            frames: session.frames(),
            ..context(&plan, &limits)
        };
        let (_, outcome) = MotionState::default().apply(&ctx, &world).unwrap();
        assert_eq!(outcome.selected, Some(1));
        let MotionEvent::Selected { frame_index, .. } = outcome.events[0] else {
            panic!("{:?}", outcome.events);
        };
        assert_eq!(frame_index, 7);
        assert!((outcome_displacement(&outcome) - 0.006).abs() < 1e-12);
    }

    /// Frames at 60 Hz where candidate `dragged` moves by `step_m` in x per frame from
    /// `start_frame` on, and the others hold still (3 holograms each).
    fn drag(
        frames: usize,
        dragged: &[&str],
        step_m: f64,
        start_frame: usize,
    ) -> Vec<pb::HologramFrame> {
        let ids = ["plan-1.c0", "plan-1.c1", "plan-1.c2"];
        (0..frames)
            .map(|f| {
                let paths: Vec<(&str, Vec<[f64; 3]>)> = ids
                    .iter()
                    .enumerate()
                    .map(|(c, id)| {
                        let dx = if dragged.contains(id) && f >= start_frame {
                            step_m * (f - start_frame + 1) as f64
                        } else {
                            0.0
                        };
                        let base = 0.1 * c as f64;
                        let ps = (0..3).map(|h| [base + dx, 0.05 * h as f64, 0.3]).collect();
                        (*id, ps)
                    })
                    .collect();
                frame(f as f64 / 60.0, paths)
            })
            .collect()
    }

    #[test]
    fn a_drag_selects_that_path_at_the_frame_it_starts() {
        let frames = drag(20, &["plan-1.c1"], 0.002, 7);
        let (state, outcome) = fresh_apply(&frames).unwrap();
        // Three holograms moving 2 mm each: 6 mm > 5 mm, from frame 7 on (frame 7 is the first
        // displaced one relative to frame 6).
        assert_eq!(
            outcome.events,
            vec![MotionEvent::Selected {
                frame_index: 7,
                candidate: 1,
                displacement_m: outcome_displacement(&outcome),
            }]
        );
        assert!((outcome_displacement(&outcome) - 0.006).abs() < 1e-12);
        assert_eq!(outcome.selected, Some(1));
        assert_eq!(state.frames_total(), 20);
        assert_eq!(state.frames_skipped(), 0);
    }

    /// What a fresh motion state makes of `frames` over `plan_with(3)` with the default limits:
    /// the setting of most tests here.
    fn fresh_apply(
        frames: &[pb::HologramFrame],
    ) -> Result<(MotionState, MotionOutcome), ServiceError> {
        let plan = plan_with(3);
        let limits = Limits::default();
        MotionState::default().apply(&context(&plan, &limits), frames)
    }

    fn outcome_displacement(outcome: &MotionOutcome) -> f64 {
        match outcome.events.first() {
            Some(MotionEvent::Selected { displacement_m, .. }) => *displacement_m,
            _ => f64::NAN,
        }
    }

    #[test]
    fn jitter_under_the_threshold_selects_nothing() {
        // 3 holograms x 1.6 mm = 4.8 mm per frame: under 5 mm.
        let frames = drag(30, &["plan-1.c0", "plan-1.c2"], 0.0016, 0);
        let (_, outcome) = fresh_apply(&frames).unwrap();
        assert!(outcome.events.is_empty(), "{:?}", outcome.events);
        assert_eq!(outcome.selected, None);
    }

    #[test]
    fn two_paths_moving_is_ambiguous_and_selects_nothing() {
        let frames = drag(5, &["plan-1.c2", "plan-1.c0"], 0.01, 2);
        let (_, outcome) = fresh_apply(&frames).unwrap();
        assert_eq!(outcome.selected, None);
        assert_eq!(outcome.events.len(), 3, "frames 2, 3, 4");
        let MotionEvent::Ambiguous { frame_index, moved } = &outcome.events[0] else {
            panic!("{:?}", outcome.events);
        };
        assert_eq!(*frame_index, 2);
        assert_eq!(moved.iter().map(|m| m.0).collect::<Vec<_>>(), vec![0, 2]);
        assert!(moved.iter().all(|m| (m.1 - 0.03).abs() < 1e-12));
    }

    #[test]
    fn holding_a_selected_path_is_no_new_event_and_another_drag_switches() {
        let plan = plan_with(3);
        let limits = Limits::default();
        let ctx = context(&plan, &limits);
        let (state, first) = MotionState::default()
            .apply(&ctx, &drag(10, &["plan-1.c0"], 0.01, 1))
            .unwrap();
        assert_eq!(first.events.len(), 1);
        assert_eq!(first.selected, Some(0));
        // The next batch continues in time: drag candidate 2 instead.
        let mut later = drag(10, &["plan-1.c2"], 0.01, 3);
        for f in &mut later {
            f.time_s += 1.0;
            // Candidate 0 rests where the first batch left it.
            for (k, p) in f.paths[0].positions_m.iter_mut().enumerate() {
                p.x = 0.1 * 0.0 + 0.01 * 9.0;
                p.y = 0.05 * k as f64;
            }
        }
        let ctx = MotionContext {
            selected: first.selected,
            ..ctx
        };
        let (state, second) = state.apply(&ctx, &later).unwrap();
        // Frame 10 (first of the batch) compares with frame 9: no motion; frame 13 starts the
        // drag of candidate 2.
        assert_eq!(second.selected, Some(2));
        assert!(matches!(
            second.events.as_slice(),
            [MotionEvent::Selected {
                frame_index: 13,
                candidate: 2,
                ..
            }]
        ));
        assert_eq!(state.frames_total(), 20);
    }

    #[test]
    fn the_first_frame_of_a_plan_has_no_predecessor() {
        let plan = plan_with(2);
        let limits = Limits::default();
        let ctx = context(&plan, &limits);
        let (state, _) = MotionState::default()
            .apply(&ctx, &[frame(0.0, vec![("plan-1.c0", vec![[0.0; 3]])])])
            .unwrap();
        // Another plan: the remembered frame is not a predecessor, even far away.
        let mut other = plan_with(2);
        other.id = "plan-2".into();
        for (i, c) in other.candidates.iter_mut().enumerate() {
            c.id = format!("plan-2.c{i}");
        }
        let ctx2 = context(&other, &limits);
        let (state, outcome) = state
            .apply(
                &ctx2,
                &[frame(1.0, vec![("plan-2.c0", vec![[1.0, 1.0, 1.0]])])],
            )
            .unwrap();
        assert!(outcome.events.is_empty());
        assert_eq!(state.frames_total(), 2, "frame indices are session-wide");
        assert_eq!(state.plan_id.as_deref(), Some("plan-2"));
        // And the old plan's ids are unknown now.
        let e = state
            .apply(
                &ctx2,
                &[frame(2.0, vec![("plan-1.c0", vec![[1.0, 1.0, 1.0]])])],
            )
            .unwrap_err();
        assert!(matches!(e, ServiceError::NotFound { .. }), "{e}");
    }

    #[test]
    fn frames_faster_than_the_rate_limit_are_skipped_and_counted() {
        let plan = plan_with(1);
        let limits = Limits::default();
        let ctx = context(&plan, &limits);
        let id = "plan-1.c0";
        // 240 Hz: every other frame is skipped; the drag is compared over 1/120 s steps.
        let frames: Vec<_> = (0..9)
            .map(|f| {
                frame(
                    f as f64 / 240.0,
                    vec![(id, vec![[0.004 * f as f64, 0.0, 0.0]])],
                )
            })
            .collect();
        let (state, outcome) = MotionState::default().apply(&ctx, &frames).unwrap();
        assert_eq!(state.frames_total(), 9);
        assert_eq!(state.frames_skipped(), 4, "frames 1, 3, 5, 7");
        // Each accepted step covers two 4 mm steps: 8 mm > 5 mm at frame 2 (frame 1 skipped,
        // alone it would have been 4 mm, under the threshold).
        assert!(matches!(
            outcome.events.as_slice(),
            [MotionEvent::Selected { frame_index: 2, .. }]
        ));
        // Exactly 120 Hz is not skipped.
        let frames: Vec<_> = (0..4)
            .map(|f| frame(10.0 + f as f64 / 120.0, vec![(id, vec![[0.0; 3]])]))
            .collect();
        let (after, _) = state.apply(&ctx, &frames).unwrap();
        assert_eq!(after.frames_skipped(), 4);
    }

    #[test]
    fn the_same_frames_give_the_same_events_bit_for_bit() {
        let frames = drag(40, &["plan-1.c2"], 0.00171, 5);
        let run = || fresh_apply(&frames).unwrap();
        let (a_state, a) = run();
        let (b_state, b) = run();
        assert_eq!(a_state, b_state);
        assert_eq!(a.events.len(), b.events.len());
        for (x, y) in a.events.iter().zip(&b.events) {
            match (x, y) {
                (
                    MotionEvent::Selected {
                        frame_index: fa,
                        candidate: ca,
                        displacement_m: da,
                    },
                    MotionEvent::Selected {
                        frame_index: fb,
                        candidate: cb,
                        displacement_m: db,
                    },
                ) => {
                    assert_eq!((fa, ca, da.to_bits()), (fb, cb, db.to_bits()));
                }
                _ => panic!("{x:?} {y:?}"),
            }
        }
        assert_eq!(a.selected, Some(2));
    }

    #[test]
    fn batch_and_hologram_limits_at_and_past() {
        let plan = plan_with(1);
        let limits = Limits::default();
        let ctx = context(&plan, &limits);
        let id = "plan-1.c0";
        let at: Vec<_> = (0..limits.max_frames_per_batch)
            .map(|f| frame(f as f64, vec![(id, vec![[0.0; 3]])]))
            .collect();
        MotionState::default().apply(&ctx, &at).unwrap();
        let mut past = at.clone();
        past.push(frame(1e6, vec![(id, vec![[0.0; 3]])]));
        let e = MotionState::default().apply(&ctx, &past).unwrap_err();
        assert!(e.to_string().starts_with("frames:"), "{e}");
        assert!(e.to_string().contains("600"), "{e}");

        let holograms = vec![[0.0; 3]; limits.max_holograms_per_path];
        MotionState::default()
            .apply(&ctx, &[frame(0.0, vec![(id, holograms)])])
            .unwrap();
        let too_many = vec![[0.0; 3]; limits.max_holograms_per_path + 1];
        let e = MotionState::default()
            .apply(&ctx, &[frame(0.0, vec![(id, too_many)])])
            .unwrap_err();
        assert!(
            e.to_string().starts_with("frames[0].paths[0].positions_m:"),
            "{e}"
        );
        assert!(e.to_string().contains("64"), "{e}");
    }

    #[test]
    fn bad_frames_are_refused_naming_the_field_and_change_nothing() {
        let plan = plan_with(2);
        let limits = Limits::default();
        let ctx = context(&plan, &limits);
        let id = "plan-1.c0";
        let (state, _) = MotionState::default()
            .apply(&ctx, &[frame(1.0, vec![(id, vec![[0.0; 3], [0.0; 3]])])])
            .unwrap();
        let refuse = |frames: &[pb::HologramFrame]| state.apply(&ctx, frames).unwrap_err();

        let e = refuse(&[frame(2.0, vec![(id, vec![[0.0; 3]])])]);
        assert!(
            e.to_string().starts_with("frames[0].paths[0].positions_m:"),
            "{e}"
        );
        assert!(e.to_string().contains("had 2 holograms"), "{e}");

        let e = refuse(&[frame(0.5, vec![(id, vec![[0.0; 3], [0.0; 3]])])]);
        assert!(e.to_string().starts_with("frames[0].time_s"), "{e}");

        let e = refuse(&[frame(2.0, vec![]), frame(1.5, vec![])]);
        assert!(e.to_string().starts_with("frames[1].time_s"), "{e}");

        let e = refuse(&[frame(f64::NAN, vec![])]);
        assert!(e.to_string().starts_with("frames[0].time_s"), "{e}");

        let e = refuse(&[frame(
            2.0,
            vec![(id, vec![[0.0, f64::INFINITY, 0.0], [0.0; 3]])],
        )]);
        assert!(
            e.to_string()
                .starts_with("frames[0].paths[0].positions_m[0]"),
            "{e}"
        );

        let e = refuse(&[frame(
            2.0,
            vec![("plan-1.c0", vec![[0.0; 3]; 2]), ("plan-9.c0", vec![])],
        )]);
        assert!(
            matches!(
                e,
                ServiceError::NotFound {
                    kind: "candidate",
                    ..
                }
            ),
            "{e}"
        );

        let e = refuse(&[frame(2.0, vec![("", vec![])])]);
        assert!(
            e.to_string().starts_with("frames[0].paths[0].candidate_id"),
            "{e}"
        );

        let e = refuse(&[frame(
            2.0,
            vec![("plan-1.c1", vec![]), ("plan-1.c1", vec![])],
        )]);
        assert!(
            e.to_string().starts_with("frames[0].paths[1].candidate_id"),
            "{e}"
        );

        // A candidate without a path has no holograms to move.
        let mut no_path = plan_with(2);
        no_path.candidates[1].wire.status = pb::CandidateStatus::NoPath as i32;
        let ctx = context(&no_path, &limits);
        let e = MotionState::default()
            .apply(&ctx, &[frame(0.0, vec![("plan-1.c1", vec![])])])
            .unwrap_err();
        assert!(matches!(e, ServiceError::FailedPrecondition { .. }), "{e}");
        assert!(e.to_string().contains("NO_PATH"), "{e}");
    }
}
