//! Selection end to end over gRPC: SelectPath by id, selection by dragging a path's holograms
//! (the paper's rule), ambiguity, jitter, WatchSelection, Preview, limits, and the state
//! machine's refusals.

#[path = "support/mcap_rewrite.rs"]
mod mcap_rewrite;
mod support;

use holoplan_proto::pb;
use support::{Client, TestServer, TestSession, answer, plan_simple, refusal};
use tokio_stream::StreamExt;
use tonic::Code;

/// Holograms drawn per path: waypoints spread along it.
const HOLOGRAMS: usize = 8;

/// Each OK candidate's holograms: `HOLOGRAMS` of its waypoints, evenly spread.
fn holograms_of(plan: &pb::PlanCandidatesResponse) -> Vec<(String, Vec<[f64; 3]>)> {
    plan.candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
        .map(|c| {
            let n = c.waypoints.len();
            let points = (0..HOLOGRAMS)
                .map(|h| {
                    let p = c.waypoints[h * (n - 1) / (HOLOGRAMS - 1)]
                        .pose
                        .as_ref()
                        .unwrap()
                        .position_m
                        .unwrap();
                    [p.x, p.y, p.z]
                })
                .collect();
            (c.candidate_id.clone(), points)
        })
        .collect()
}

/// Frames `first..first + count` at 60 Hz: every path at rest plus, per path, `offset(path,
/// frame)` added to each of its holograms.
fn frames(
    paths: &[(String, Vec<[f64; 3]>)],
    first: usize,
    count: usize,
    offset: impl Fn(usize, usize, usize) -> [f64; 3],
) -> Vec<pb::HologramFrame> {
    (first..first + count)
        .map(|f| pb::HologramFrame {
            time_s: f as f64 / 60.0,
            paths: paths
                .iter()
                .enumerate()
                .map(|(c, (id, points))| pb::PathHolograms {
                    candidate_id: id.clone(),
                    positions_m: points
                        .iter()
                        .enumerate()
                        .map(|(h, p)| {
                            let d = offset(c, h, f);
                            pb::Vector3 {
                                x: p[0] + d[0],
                                y: p[1] + d[1],
                                z: p[2] + d[2],
                            }
                        })
                        .collect(),
                })
                .collect(),
            frame: pb::Frame::Base as i32,
        })
        .collect()
}

/// ReportHologramMotion of `frames` in `session`: the answer, or the refusal the test checks.
async fn report(
    client: &mut Client,
    session: &TestSession,
    frames: Vec<pb::HologramFrame>,
) -> Result<pb::ReportHologramMotionResponse, tonic::Status> {
    client
        .report_hologram_motion(session.report_motion(frames))
        .await
        .map(tonic::Response::into_inner)
}

/// A session with a plan of three candidates, and their holograms (at least two OK paths).
async fn planned(
    client: &mut Client,
) -> (
    TestSession,
    pb::PlanCandidatesResponse,
    Vec<(String, Vec<[f64; 3]>)>,
) {
    let session = TestSession::seeded(client, 11).await;
    let plan = plan_simple(client, &session.id, 3).await;
    let holograms = holograms_of(&plan);
    assert!(
        holograms.len() >= 2,
        "the simple plan has OK candidates: {plan:?}"
    );
    (session, plan, holograms)
}

#[tokio::test]
async fn a_scripted_drag_selects_that_path_at_the_expected_frame() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, _, paths) = planned(&mut client).await;
    let dragged = 1;
    // From frame 25 on, path 1's holograms move 1 mm per frame in y: 8 holograms x 1 mm = 8 mm
    // per frame > 5 mm. Sent in two batches (20 + 40 frames): frame indices are session-wide.
    let drag = move |c: usize, _h: usize, f: usize| {
        let step = if c == dragged && f >= 25 {
            0.001 * (f - 24) as f64
        } else {
            0.0
        };
        [0.0, step, 0.0]
    };
    let first = report(&mut client, &session, frames(&paths, 0, 20, drag))
        .await
        .unwrap();
    assert!(first.events.is_empty());
    assert!(first.selection.is_none());
    assert_eq!(first.frames_total, 20);
    let second = report(&mut client, &session, frames(&paths, 20, 40, drag))
        .await
        .unwrap();
    assert_eq!(second.frames_total, 60);
    assert_eq!(
        second.events.len(),
        1,
        "holding the drag is one selection: {:?}",
        second.events
    );
    let event = &second.events[0];
    assert_eq!(event.kind, pb::SelectionEventKind::Selected as i32);
    assert_eq!(event.frame_index, Some(25));
    assert_eq!(event.moved_candidate_ids, vec![paths[dragged].0.clone()]);
    assert!((event.displacements_m[0] - 0.008).abs() < 1e-9);
    let selection = second.selection.unwrap();
    assert_eq!(selection.candidate_id, paths[dragged].0);
    assert_eq!(selection.source, pb::SelectionSource::HologramMotion as i32);
    assert_eq!(selection.frame_index, Some(25));
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionSelected
    );

    // The same frames in another session with the same plan select the same path at the same
    // frame.
    let (other, _, other_paths) = planned(&mut client).await;
    let points =
        |p: &[(String, Vec<[f64; 3]>)]| p.iter().map(|(_, h)| h.clone()).collect::<Vec<_>>();
    assert_eq!(points(&other_paths), points(&paths), "same seed, same plan");
    let replayed = report(&mut client, &other, frames(&other_paths, 0, 60, drag))
        .await
        .unwrap();
    assert_eq!(replayed.events.len(), second.events.len());
    for (a, b) in replayed.events.iter().zip(&second.events) {
        assert_eq!((a.kind, a.frame_index), (b.kind, b.frame_index));
        assert_eq!(a.moved_candidate_ids, vec![other_paths[dragged].0.clone()]);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.displacements_m), bits(&b.displacements_m));
    }
    server.shutdown().await;
}

#[tokio::test]
async fn jitter_under_the_threshold_selects_nothing() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, _, paths) = planned(&mut client).await;
    // Every hologram of every path trembles within +-0.15 mm per axis: between two frames a
    // hologram moves at most 2 x 0.15 x sqrt(3) mm, a path of 8 at most 4.2 mm < 5 mm.
    let jitter = |c: usize, h: usize, f: usize| {
        let phase = (c * 31 + h * 7 + f * 13) as f64;
        let a = 0.000_15;
        [
            a * phase.sin(),
            a * (1.3 * phase).cos(),
            a * (0.7 * phase).sin(),
        ]
    };
    let r = report(&mut client, &session, frames(&paths, 0, 240, jitter))
        .await
        .unwrap();
    assert!(r.events.is_empty(), "{:?}", r.events);
    assert!(r.selection.is_none());
    assert_eq!(r.frames_total, 240);
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionPlanned
    );
    server.shutdown().await;
}

#[tokio::test]
async fn two_paths_moving_is_ambiguous_and_selects_nothing() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, _, paths) = planned(&mut client).await;
    let mut watch = answer(client.watch_selection(session.watch())).await;
    let both = |c: usize, _h: usize, f: usize| {
        let step = if c < 2 && f >= 3 {
            0.002 * (f - 2) as f64
        } else {
            0.0
        };
        [step, 0.0, 0.0]
    };
    let r = report(&mut client, &session, frames(&paths, 0, 5, both))
        .await
        .unwrap();
    assert!(r.selection.is_none());
    assert_eq!(r.events.len(), 2, "frames 3 and 4");
    for (event, frame) in r.events.iter().zip([3, 4]) {
        assert_eq!(event.kind, pb::SelectionEventKind::Ambiguous as i32);
        assert_eq!(event.frame_index, Some(frame));
        assert_eq!(
            event.moved_candidate_ids,
            vec![paths[0].0.clone(), paths[1].0.clone()]
        );
        assert_eq!(event.displacements_m.len(), 2);
        assert!(
            event.message.contains("nothing selected"),
            "{}",
            event.message
        );
    }
    let streamed = watch.next().await.unwrap().unwrap();
    assert_eq!(streamed, r.events[0]);
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionPlanned
    );
    server.shutdown().await;
}

#[tokio::test]
async fn select_by_id_is_watched_and_the_stream_ends_with_the_session() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, plan, paths) = planned(&mut client).await;
    let mut watch = answer(client.watch_selection(session.watch())).await;
    let chosen = paths[0].0.clone();
    let selected = answer(client.select_path(session.select(&chosen)))
        .await
        .selection
        .unwrap();
    assert_eq!(selected.candidate_id, chosen);
    assert_eq!(selected.plan_id, plan.plan_id);
    assert_eq!(selected.source, pb::SelectionSource::Menu as i32);
    let event = watch.next().await.unwrap().unwrap();
    assert_eq!(event.kind, pb::SelectionEventKind::Selected as i32);
    assert_eq!(event.selection, Some(selected.clone()));
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionSelected
    );

    // A scene change drops the selection, and the watchers hear it.
    client
        .update_scene(session.scene(pb::Scene::default()))
        .await
        .unwrap();
    let cleared = watch.next().await.unwrap().unwrap();
    assert_eq!(cleared.kind, pb::SelectionEventKind::Cleared as i32);
    assert_eq!(cleared.selection, Some(selected));
    assert!(
        cleared.message.contains("scene changed"),
        "{}",
        cleared.message
    );
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionCreated
    );

    // So does a new plan over a selection.
    let replanned = plan_simple(&mut client, &session.id, 3).await;
    let again = replanned.candidates[0].candidate_id.clone();
    client.select_path(session.select(&again)).await.unwrap();
    let event = watch.next().await.unwrap().unwrap();
    assert_eq!(event.kind, pb::SelectionEventKind::Selected as i32);
    plan_simple(&mut client, &session.id, 3).await;
    let cleared = watch.next().await.unwrap().unwrap();
    assert_eq!(cleared.kind, pb::SelectionEventKind::Cleared as i32);
    assert_eq!(
        cleared.selection.map(|s| s.candidate_id),
        Some(again.clone())
    );
    assert!(
        cleared.message.contains("a new plan"),
        "{}",
        cleared.message
    );

    // Closing the session ends the stream.
    client.close_session(session.close()).await.unwrap();
    let mut rest = Vec::new();
    while let Some(item) = watch.next().await {
        rest.push(item.unwrap());
    }
    assert!(
        rest.iter()
            .all(|e| e.kind == pb::SelectionEventKind::Cleared as i32),
        "{rest:?}"
    );
    server.shutdown().await;
}

#[tokio::test]
async fn preview_of_a_candidate_gives_k_frames_of_every_link() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, _, paths) = planned(&mut client).await;
    let r = answer(client.preview(session.preview_candidate(&paths[0].0, 12))).await;
    assert_eq!(r.frames.len(), 12);
    assert!(r.link_names.len() >= 9, "{:?}", r.link_names);
    assert!(r.link_names.iter().any(|n| n == "tool_frame"));
    let mut last_time = -1.0;
    for frame in &r.frames {
        assert_eq!(frame.link_poses.len(), r.link_names.len());
        assert_eq!(frame.joints_rad.len(), 7);
        assert!(frame.time_s > last_time);
        last_time = frame.time_s;
        assert!(
            frame
                .link_poses
                .iter()
                .all(|p| p.frame == pb::Frame::Base as i32)
        );
    }
    // The tool link follows the candidate: its last sample is at the goal.
    let tool = r.link_names.iter().position(|n| n == "tool_frame").unwrap();
    let end = r.frames.last().unwrap();
    if end.reachable {
        let p = end.link_poses[tool].position_m.unwrap();
        let goal = paths[0].1.last().unwrap();
        let d =
            ((p.x - goal[0]).powi(2) + (p.y - goal[1]).powi(2) + (p.z - goal[2]).powi(2)).sqrt();
        assert!(d < 1e-3, "tool {p:?} vs goal {goal:?}");
    }
    // Default K is 30.
    let default = answer(client.preview(session.preview_candidate(&paths[0].0, 0))).await;
    assert_eq!(default.frames.len(), 30);
    server.shutdown().await;
}

#[tokio::test]
async fn batch_and_hologram_limits_at_and_past() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, _, paths) = planned(&mut client).await;
    let still = |_: usize, _: usize, _: usize| [0.0; 3];
    let at = frames(&paths[..1], 0, 600, still);
    assert_eq!(
        report(&mut client, &session, at)
            .await
            .unwrap()
            .frames_total,
        600
    );
    let past = frames(&paths[..1], 600, 601, still);
    let e = report(&mut client, &session, past).await.unwrap_err();
    support::assert_refused_at(&e, Code::InvalidArgument, "frames:");

    let one = |n: usize, t: f64| pb::HologramFrame {
        time_s: t,
        paths: vec![pb::PathHolograms {
            candidate_id: paths[1].0.clone(),
            positions_m: vec![pb::Vector3::default(); n],
        }],
        frame: pb::Frame::Base as i32,
    };
    report(&mut client, &session, vec![one(64, 100.0)])
        .await
        .unwrap();
    let e = report(&mut client, &session, vec![one(65, 101.0)])
        .await
        .unwrap_err();
    support::assert_refused_at(&e, Code::InvalidArgument, "frames[0].paths[0].positions_m:");
    // A changed hologram count for a path names the field.
    let e = report(&mut client, &session, vec![one(3, 102.0)])
        .await
        .unwrap_err();
    support::assert_refused(&e, Code::InvalidArgument, "had 64 holograms");
    server.shutdown().await;
}

/// Asserts a FAILED_PRECONDITION naming `state`.
fn assert_precondition(result: Result<impl std::fmt::Debug, tonic::Status>, state: &str) {
    let e = result.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains(state), "{}", e.message());
}

#[tokio::test]
async fn illegal_transitions_are_refused_naming_the_state() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 5).await;

    // Before a plan.
    assert_precondition(
        client.select_path(session.select("plan-1.c0")).await,
        "SESSION_CREATED",
    );
    assert_precondition(
        report(&mut client, &session, Vec::new()).await,
        "SESSION_CREATED",
    );
    assert_precondition(
        client
            .preview(session.preview_candidate("plan-1.c0", 0))
            .await,
        "SESSION_CREATED",
    );

    // SolveIK of the selection before a plan, and before a selection.
    assert_precondition(
        client.solve_ik(session.solve_selection()).await,
        "SESSION_CREATED",
    );

    // With a plan: unknown ids, and another session's, are NOT_FOUND.
    plan_simple(&mut client, &session.id, 2).await;
    assert_precondition(
        client.solve_ik(session.solve_selection()).await,
        "SESSION_PLANNED",
    );
    let other = TestSession::seeded(&mut client, 6).await;
    plan_simple(&mut client, &other.id, 2).await;
    for candidate in ["plan-1.c9", "nope"] {
        let e = refusal(client.select_path(session.select(candidate))).await;
        assert_eq!(e.code(), Code::NotFound, "{e:?}");
        let e = refusal(client.preview(session.preview_candidate(candidate, 0))).await;
        assert_eq!(e.code(), Code::NotFound, "{e:?}");
    }
    let e = refusal(client.preview(session.preview_trajectory("traj-1", 0))).await;
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // The other session's second plan has ids this session never handed out.
    let other_plan = plan_simple(&mut client, &other.id, 2).await;
    let foreign = &other_plan.candidates[0].candidate_id;
    assert!(foreign.starts_with(&other_plan.plan_id));
    let e = refusal(client.select_path(session.select(foreign))).await;
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    server.shutdown().await;
}

#[tokio::test]
async fn a_solved_selection_previews_and_a_new_selection_drops_it() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let (session, plan, mut paths) = planned(&mut client).await;
    // Solve a candidate the plan itself reports reachable (the operator would not pick another).
    let reachable = plan
        .candidates
        .iter()
        .find(|c| {
            c.status == pb::CandidateStatus::Ok as i32
                && c.reachability.as_ref().is_some_and(|r| r.ik_reachable)
        })
        .map(|c| c.candidate_id.clone())
        .expect("the simple plan has a reachable candidate");
    let at = paths.iter().position(|(c, _)| *c == reachable).unwrap();
    paths.swap(0, at);
    client
        .select_path(session.select(&paths[0].0))
        .await
        .unwrap();
    let solved = answer(client.solve_ik(session.solve_selection())).await;
    assert_eq!(solved.candidate_id, paths[0].0);
    // SolveIK on the selected candidate: every waypoint solved within the default tolerances,
    // a stored, valid trajectory, no joint jumps between neighbours.
    assert!(!solved.trajectory_id.is_empty(), "{solved:?}");
    assert!(solved.valid, "{:?}", solved.validation_errors);
    assert!(solved.unreachable_samples.is_empty());
    assert!(solved.worst_position_error_m <= 1e-5, "{solved:?}");
    assert!(solved.worst_orientation_error_rad <= 1e-4, "{solved:?}");
    let selected_waypoints = plan
        .candidates
        .iter()
        .find(|c| c.candidate_id == paths[0].0)
        .map(|c| c.waypoints.len())
        .unwrap();
    let points = &solved.trajectory.as_ref().unwrap().points;
    assert_eq!(points.len(), selected_waypoints);
    for pair in points.windows(2) {
        for (a, b) in pair[0].positions_rad.iter().zip(&pair[1].positions_rad) {
            assert!((a - b).abs() < 0.1, "joint jump {a} -> {b}");
        }
    }
    let r = answer(client.preview(session.preview_trajectory(&solved.trajectory_id, 10))).await;
    assert_eq!(r.frames.len(), 10);
    let duration_s = solved.duration_s;
    assert!((r.frames.last().unwrap().time_s - duration_s).abs() < 1e-9);
    assert!(r.frames.iter().all(|f| f.reachable));
    // The trajectory's first point is where it starts.
    let first = &solved.trajectory.as_ref().unwrap().points[0];
    for (a, b) in r.frames[0].joints_rad.iter().zip(&first.positions_rad) {
        assert_eq!(a.to_bits(), b.to_bits());
    }

    // Selecting another candidate drops the solved trajectory.
    client
        .select_path(session.select(&paths[1].0))
        .await
        .unwrap();
    let e = refusal(client.preview(session.preview_trajectory(&solved.trajectory_id, 10))).await;
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionSelected
    );

    // Another session that solved no trajectory does not know this one's id; once it solved
    // one, that id names its own trajectory.
    let (other, other_plan, _) = planned(&mut client).await;
    let e = refusal(client.preview(other.preview_trajectory(&solved.trajectory_id, 10))).await;
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    client
        .select_path(other.select(&other_plan.candidates[0].candidate_id))
        .await
        .unwrap();
    let theirs = answer(client.solve_ik(other.solve_selection())).await;
    assert_eq!(
        theirs.trajectory_id, solved.trajectory_id,
        "per-session counters"
    );
    let preview = answer(client.preview(other.preview_trajectory(&theirs.trajectory_id, 10))).await;
    let first = &theirs.trajectory.as_ref().unwrap().points[0];
    assert_eq!(preview.frames[0].joints_rad, first.positions_rad);
    server.shutdown().await;
}

/// A new plan clears the selection, and a watcher hears it before the planning call's own
/// records (its effective request is logged when it ends): the replay must not wait for that
/// event before it replays the call that causes it. Unary and streamed planning both.
#[tokio::test]
async fn a_watched_selection_that_a_new_plan_clears_replays() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 9).await;
    let mut watch = answer(client.watch_selection(session.watch())).await;
    let plan = plan_simple(&mut client, &session.id, 2).await;
    client
        .select_path(session.select(&plan.candidates[0].candidate_id))
        .await
        .unwrap();
    // Planned again (unary): the selection is cleared.
    let again = plan_simple(&mut client, &session.id, 2).await;
    client
        .select_path(session.select(&again.candidates[1].candidate_id))
        .await
        .unwrap();
    // And streamed.
    let mut streamed = answer(client.stream_candidates(pb::PlanCandidatesRequest {
        candidates: 2,
        iterations: 1500,
        seed: Some(2),
        ..session.plan(
            support::pose(0.6, -0.2, 0.35),
            support::pose(0.6, 0.2, 0.35),
        )
    }))
    .await;
    while streamed.next().await.transpose().unwrap().is_some() {}
    let kinds: Vec<i32> = (&mut watch)
        .take(4)
        .map(|e| e.unwrap().kind)
        .collect()
        .await;
    use pb::SelectionEventKind::{Cleared, Selected};
    assert_eq!(
        kinds,
        [Selected, Cleared, Selected, Cleared].map(|k| k as i32)
    );
    client.close_session(session.close()).await.unwrap();
    let file = server.recording_of(&session.id);
    let recorded = std::fs::read(&file).unwrap();
    // The race the console's test met: the watcher's CLEARED logged a moment before the request
    // record of the plan that caused it. Laid out here on purpose, and as recorded.
    let planned_ns: Vec<u64> = mcap::MessageStream::new(&recorded)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("Candidates/request"))
        .map(|m| m.log_time)
        .collect();
    assert_eq!(planned_ns.len(), 3);
    let raced = mcap_rewrite::retime(&recorded, |topic, data, log_time| {
        let cleared = topic.ends_with("/WatchSelection/response")
            && prost::Message::decode(data)
                .is_ok_and(|e: pb::SelectionEvent| e.kind == Cleared as i32);
        // The plan that caused it is the one whose request is logged nearest to it.
        match planned_ns.iter().min_by_key(|t| t.abs_diff(log_time)) {
            Some(&request_ns) if cleared => request_ns - 1,
            _ => log_time,
        }
    });
    for bytes in [recorded, raced] {
        support::assert_replays_ok(bytes).await;
    }
    server.shutdown().await;
}
