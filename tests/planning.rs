//! UpdateScene, PlanCandidates, StreamCandidates and SolveIK over real gRPC.

mod support;

use holoplan_proto::pb;
use support::{
    TestServer, TestSession, answer, at, box_obstacle, pose, refusal, scene_of, vector3,
};
use tokio_stream::StreamExt;
use tonic::Code;

/// The pose `pose` at `time_s` along a SolveIK path.
fn timed(time_s: f64, pose: pb::Pose) -> pb::TimedPose {
    pb::TimedPose {
        time_s,
        pose: Some(pose),
    }
}

/// A 6 x 6 x 16 cm box `id` (a camera, a crate) standing at (x, y, z) m, axis-aligned.
fn crate_box(id: &str, x: f64, y: f64, z: f64) -> pb::Obstacle {
    box_obstacle(id, at([x, y, z]), [0.03, 0.03, 0.08])
}

/// A plan in `session` around a camera box standing between the start and the goal.
fn plan_request(session: &TestSession) -> pb::PlanCandidatesRequest {
    pb::PlanCandidatesRequest {
        scene: Some(scene_of(vec![crate_box("camera", 0.5, 0.0, 0.35)])),
        iterations: 1500,
        ..session.plan(pose(0.5, -0.2, 0.35), pose(0.5, 0.2, 0.35))
    }
}

#[tokio::test]
async fn plan_candidates_default_four_deterministic_and_streamed_alike() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let a = TestSession::seeded(&mut client, 7).await;
    let plan = answer(client.plan_candidates(plan_request(&a))).await;
    assert_eq!(plan.candidates.len(), 4);
    assert_eq!(plan.plan_id, "plan-1");
    let ok: Vec<_> = plan
        .candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
        .collect();
    assert!(
        ok.len() >= 3,
        "{:?}",
        plan.candidates.iter().map(|c| c.status).collect::<Vec<_>>()
    );
    for c in &ok {
        assert_eq!(c.waypoints.len(), 100, "default samples per path");
        assert!(c.length_m > 0.4, "must go around the box: {}", c.length_m);
        assert!(
            c.min_clearance_m >= 0.05 - 1e-9,
            "margin kept: {}",
            c.min_clearance_m
        );
        assert!(c.reachability.as_ref().unwrap().checked);
    }
    // The start and goal are 0.17 m from the camera, within the gripper's reach (0.148 m) plus
    // the margin: the plan kept the margin alone, and says so.
    assert_eq!(plan.tool_clearance_m, 0.0);

    // Same session seed, same request sequence: the same bytes.
    let b = TestSession::seeded(&mut client, 7).await;
    let again = answer(client.plan_candidates(plan_request(&b))).await;
    assert_eq!(
        prost::Message::encode_to_vec(&again),
        prost::Message::encode_to_vec(&plan)
    );

    // Streamed: the same candidates, one message each, in candidate order.
    let c = TestSession::seeded(&mut client, 7).await;
    let mut stream = answer(client.stream_candidates(plan_request(&c))).await;
    let mut streamed = Vec::new();
    while let Some(m) = stream.next().await {
        let m = m.unwrap();
        assert_eq!(m.total, 4);
        assert_eq!(m.seed, plan.seed);
        streamed.push(m.candidate.unwrap());
    }
    assert_eq!(streamed, plan.candidates);
}

/// A wall in the plane y = 0 with a 0.2 m window (0.14 m once the 0.03 m margin is taken off
/// each side), from y = -0.3 to y = 0.3: the tool point fits through, the gripper's reach does
/// not.
fn window_request(
    session: &TestSession,
    tool_clearance_m: Option<f64>,
) -> pb::PlanCandidatesRequest {
    let pane = |id: &str, x: [f64; 2], z: [f64; 2]| pb::Obstacle {
        id: id.into(),
        pose: Some(pb::Pose {
            position_m: Some(pb::Vector3 {
                x: (x[0] + x[1]) / 2.0,
                y: 0.0,
                z: (z[0] + z[1]) / 2.0,
            }),
            ..Default::default()
        }),
        shape: Some(pb::obstacle::Shape::Box(pb::Box {
            half_extents: Some(pb::Vector3 {
                x: (x[1] - x[0]) / 2.0,
                y: 0.02,
                z: (z[1] - z[0]) / 2.0,
            }),
        })),
    };
    pb::PlanCandidatesRequest {
        scene: Some(pb::Scene {
            obstacles: vec![
                pane("left", [0.2, 0.45], [0.0, 0.8]),
                pane("right", [0.65, 0.9], [0.0, 0.8]),
                pane("below", [0.45, 0.65], [0.0, 0.35]),
                pane("above", [0.45, 0.65], [0.55, 0.8]),
            ],
            bounds: Some(pb::Bounds {
                low_m: Some(pb::Vector3 {
                    x: 0.3,
                    y: -0.5,
                    z: 0.1,
                }),
                high_m: Some(pb::Vector3 {
                    x: 0.8,
                    y: 0.5,
                    z: 0.7,
                }),
            }),
            margin_m: Some(0.03),
            ..Default::default()
        }),
        candidates: 3,
        iterations: 1500,
        tool_clearance_m,
        ..session.plan(pose(0.55, -0.3, 0.45), pose(0.55, 0.3, 0.45))
    }
}

#[tokio::test]
async fn a_window_narrower_than_the_gripper_has_no_path_whatever_the_tool_clearance() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let s = TestSession::seeded(&mut client, 3).await;
    // The arm steers the search, gripper included, so the tool point's clearance decides
    // nothing: the answer says none was kept, asked for or not, and no candidate goes through
    // a window the gripper does not fit (the tool point alone would).
    for asked in [None, Some(0.148), Some(0.0)] {
        let plan = answer(client.plan_candidates(window_request(&s, asked))).await;
        assert_eq!(plan.tool_clearance_m, 0.0, "{asked:?}");
        for c in &plan.candidates {
            assert_ne!(
                c.status,
                pb::CandidateStatus::Ok as i32,
                "{asked:?} {}",
                c.index
            );
        }
    }
    // The same request in a fresh session with the same seed gives the same candidates whatever
    // the clearance asked.
    let a = TestSession::seeded(&mut client, 3).await;
    let b = TestSession::seeded(&mut client, 3).await;
    let none = answer(client.plan_candidates(window_request(&a, None))).await;
    let some = answer(client.plan_candidates(window_request(&b, Some(0.148)))).await;
    assert_eq!(none.candidates, some.candidates);
}

#[tokio::test]
async fn plan_limits_at_and_one_past() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 1).await;
    let base = || session.plan(pose(0.5, -0.2, 0.35), pose(0.5, 0.2, 0.35));
    let cases: Vec<(pb::PlanCandidatesRequest, &str)> = vec![
        (
            pb::PlanCandidatesRequest {
                candidates: 33,
                ..base()
            },
            "candidates: at most 32 allowed, got 33",
        ),
        (
            pb::PlanCandidatesRequest {
                iterations: 100_001,
                ..base()
            },
            "iterations: at most 100000 allowed, got 100001",
        ),
        (
            pb::PlanCandidatesRequest {
                vias: vec![pose(0.5, 0.0, 0.4); 17],
                ..base()
            },
            "vias: at most 16 allowed, got 17",
        ),
        (
            pb::PlanCandidatesRequest {
                samples_per_path: 5_001,
                ..base()
            },
            "samples_per_path: at most 5000 allowed, got 5001",
        ),
        (
            pb::PlanCandidatesRequest {
                goal: None,
                ..base()
            },
            "goal: is required",
        ),
        (
            pb::PlanCandidatesRequest {
                tool_clearance_m: Some(-0.01),
                ..base()
            },
            "tool_clearance_m: must be in [0, 0.5]",
        ),
        (
            pb::PlanCandidatesRequest {
                tool_clearance_m: Some(0.51),
                ..base()
            },
            "tool_clearance_m: must be in [0, 0.5]",
        ),
        (
            pb::PlanCandidatesRequest {
                duration_s: 600.5,
                ..base()
            },
            "duration_s: must be at most 600 s, got 600.5",
        ),
        (
            pb::PlanCandidatesRequest {
                duration_s: 1e9,
                ..base()
            },
            "duration_s: must be at most 600 s, got 1000000000",
        ),
        (
            pb::PlanCandidatesRequest {
                max_tool_speed_m_s: 0.000_9,
                ..base()
            },
            "max_tool_speed_m_s: must be in [0.001, 1]",
        ),
        (
            pb::PlanCandidatesRequest {
                max_tool_speed_m_s: 1.01,
                ..base()
            },
            "max_tool_speed_m_s: must be in [0.001, 1]",
        ),
    ];
    for (request, message) in cases {
        let status = refusal(client.plan_candidates(request)).await;
        assert_eq!(status.code(), Code::InvalidArgument, "{message}");
        assert_eq!(status.message(), message);
    }
    // At the limits (an obstacle-free straight line needs no iterations, so this is quick).
    let at = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        candidates: 32,
        iterations: 100,
        vias: vec![pose(0.5, 0.0, 0.4); 16],
        samples_per_path: 1_250,
        ..base()
    }))
    .await;
    assert_eq!(at.candidates.len(), 32);
    // The motion bounds at their limits: 600 s, 0.001 m/s and 1 m/s are accepted.
    for request in [
        pb::PlanCandidatesRequest {
            candidates: 1,
            duration_s: 600.0,
            ..base()
        },
        pb::PlanCandidatesRequest {
            candidates: 1,
            max_tool_speed_m_s: 0.001,
            ..base()
        },
        pb::PlanCandidatesRequest {
            candidates: 1,
            max_tool_speed_m_s: 1.0,
            ..base()
        },
    ] {
        let answer = answer(client.plan_candidates(request)).await;
        assert_eq!(answer.candidates.len(), 1);
    }
    let one_long = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        candidates: 1,
        samples_per_path: 5_000,
        ..base()
    }))
    .await;
    assert!(one_long.candidates[0].waypoints.len() >= 5_000);
    // One answer must fit the message limit: past it, the request is refused up front...
    let too_big = refusal(client.plan_candidates(pb::PlanCandidatesRequest {
        candidates: 32,
        samples_per_path: 5_000,
        ..base()
    }))
    .await;
    support::assert_refused(&too_big, Code::InvalidArgument, "StreamCandidates");
    // ...while the stream, one candidate per message, takes the full limits.
    let mut stream = answer(client.stream_candidates(pb::PlanCandidatesRequest {
        candidates: 32,
        samples_per_path: 5_000,
        ..base()
    }))
    .await;
    let mut n = 0;
    while let Some(m) = stream.next().await {
        assert!(m.unwrap().candidate.unwrap().waypoints.len() >= 5_000);
        n += 1;
    }
    assert_eq!(n, 32);
}

#[tokio::test]
async fn scene_errors_name_the_field_and_limits_hold() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 1).await;
    let mut bad = crate_box("b", 0.5, 0.0, 0.3);
    bad.shape = Some(pb::obstacle::Shape::Box(pb::Box {
        half_extents: vector3([0.0, 0.1, 0.1]),
    }));
    let scene = |obstacles: Vec<pb::Obstacle>| session.scene(scene_of(obstacles));
    let status =
        refusal(client.update_scene(scene(vec![crate_box("a", 0.5, 0.0, 0.3), bad]))).await;
    assert_eq!(status.code(), Code::InvalidArgument);
    assert_eq!(
        status.message(),
        "scene.obstacles[1].box.half_extents.x: must be > 0"
    );
    let dup = refusal(client.update_scene(scene(vec![
        crate_box("a", 0.5, 0.0, 0.3),
        crate_box("a", -0.5, 0.0, 0.3),
    ])))
    .await;
    support::assert_refused_at(&dup, Code::InvalidArgument, "scene.obstacles[1].id");

    let many = |n: usize| {
        (0..n)
            .map(|i| crate_box(&format!("o{i}"), -0.9 + 0.005 * i as f64, -0.9, 1.0))
            .collect::<Vec<_>>()
    };
    let ok = answer(client.update_scene(scene(many(256)))).await;
    assert_eq!(ok.obstacle_count, 256);
    assert_eq!(ok.scene_version, 1);
    let over = refusal(client.update_scene(scene(many(257)))).await;
    support::assert_refused(&over, Code::InvalidArgument, "at most 256");

    // WORLD poses need a calibration.
    let mut world = crate_box("w", 0.5, 0.0, 0.3);
    world.pose.as_mut().unwrap().frame = pb::Frame::World as i32;
    let status = refusal(client.update_scene(scene(vec![world]))).await;
    support::assert_refused(&status, Code::FailedPrecondition, "scene.obstacles[0].pose");
    assert!(
        status.message().contains("Calibrate"),
        "{}",
        status.message()
    );
}

#[tokio::test]
async fn solve_ik_for_explicit_poses_and_before_a_selection() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 3).await;
    // Nothing selected yet: SolveIK of the selection is refused, naming the state.
    let status = refusal(client.solve_ik(session.solve_selection())).await;
    support::assert_refused(&status, Code::FailedPrecondition, "SESSION_CREATED");

    // A 2 s straight line from near the home tool pose, 120 samples, cosine-timed.
    let n = 120;
    let poses: Vec<pb::TimedPose> = (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let u = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            timed(2.0 * s, pose(0.55, -0.05 + 0.1 * u, 0.40))
        })
        .collect();
    let solved = answer(client.solve_ik(session.solve(poses.clone()))).await;
    assert!(solved.unreachable_samples.is_empty());
    assert!(solved.restarted_samples.is_empty());
    assert!(!solved.trajectory_id.is_empty());
    let trajectory = solved.trajectory.unwrap();
    assert_eq!(trajectory.points.len(), n);
    assert_eq!(trajectory.joint_names.len(), 7);
    assert!(solved.worst_position_error_m <= 1e-5);
    let first = &trajectory.points[0];
    assert!(first.velocities_rad_s.iter().all(|v| *v == 0.0));
    // Neighbouring samples move little: no flips.
    for w in trajectory.points.windows(2) {
        for (a, b) in w[0].positions_rad.iter().zip(&w[1].positions_rad) {
            assert!((a - b).abs() < 0.1, "joint jump {a} -> {b}");
        }
    }
    assert!(solved.valid, "{:?}", solved.validation_errors);

    // Time-optimal retiming is shorter than the cosine law's 2 s.
    let fast = answer(client.solve_ik(pb::SolveIkRequest {
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..session.solve(poses)
    }))
    .await;
    assert!(fast.duration_s < 2.0, "{}", fast.duration_s);

    // A pose far outside the workspace: an OK answer naming the sample.
    let far = answer(client.solve_ik(session.solve(vec![
        timed(0.0, pose(0.55, 0.0, 0.40)),
        timed(1.0, pose(3.0, 0.0, 0.40)),
    ])))
    .await;
    assert_eq!(far.unreachable_samples, vec![1]);
    assert_eq!(
        far.restarted_samples,
        vec![1],
        "restarts were tried there too"
    );
    assert!(far.trajectory_id.is_empty());
    assert!(!far.valid);

    // In one step the tool rises 0.45 m and turns a quarter about the vertical: the short warm
    // solve from sample 0 cannot follow, a restart solve reaches the pose, and the answer says
    // where the arm may swing off the tool path.
    let swing = answer(client.solve_ik(session.solve(vec![
        timed(0.0, pose(0.55, 0.0, 0.40)),
        timed(
            2.0,
            pb::Pose {
                position_m: vector3([0.3, 0.0, 0.8]),
                orientation: Some(pb::Quaternion {
                    w: std::f64::consts::FRAC_1_SQRT_2,
                    x: 0.0,
                    y: 0.0,
                    z: std::f64::consts::FRAC_1_SQRT_2,
                }),
                frame: pb::Frame::Base as i32,
            },
        ),
    ])))
    .await;
    assert!(swing.unreachable_samples.is_empty());
    assert_eq!(swing.restarted_samples, vec![1]);

    // Bad input names the field.
    let nan =
        refusal(client.solve_ik(session.solve(vec![timed(f64::NAN, pose(0.55, 0.0, 0.40))]))).await;
    assert_eq!(nan.code(), Code::InvalidArgument);
    assert_eq!(nan.message(), "poses[0].time_s: must be finite");
    // The pose times span at most 600 s: at the limit a (slow) trajectory, past it refused.
    let span = |end_s: f64| {
        session.solve(vec![
            timed(1.0, pose(0.55, -0.05, 0.40)),
            timed(end_s, pose(0.55, 0.05, 0.40)),
        ])
    };
    let at = answer(client.solve_ik(span(601.0))).await;
    assert_eq!(at.duration_s, 600.0);
    let past = refusal(client.solve_ik(span(601.5))).await;
    assert_eq!(past.code(), Code::InvalidArgument);
    assert_eq!(
        past.message(),
        "poses[1].time_s: the pose times must span at most 600 s, got 600.5 s"
    );
    // A time-optimal trajectory over 600 s (a crawl) is refused naming the speed fraction.
    let crawl = refusal(client.solve_ik(pb::SolveIkRequest {
        time_law: pb::TimeLaw::TimeOptimal as i32,
        speed_fraction: 1e-6,
        ..span(2.0)
    }))
    .await;
    assert_eq!(crawl.code(), Code::InvalidArgument);
    assert!(
        crawl
            .message()
            .starts_with("speed_fraction: the trajectory would last"),
        "{}",
        crawl.message()
    );
    let zero_q = refusal(client.solve_ik(session.solve(vec![pb::TimedPose {
        time_s: 0.0,
        pose: Some(pb::Pose {
            position_m: Some(pb::Vector3::default()),
            orientation: Some(pb::Quaternion::default()),
            frame: 0,
        }),
    }])))
    .await;
    assert_eq!(zero_q.code(), Code::InvalidArgument);
    assert!(zero_q.message().starts_with("poses[0].pose.orientation:"));
}

/// A session keeps its last 64 SolveIK trajectories: the 65th drops the first, whose id then
/// answers NOT_FOUND, while the second is still there.
#[tokio::test]
async fn at_most_64_trajectories_are_stored_per_session() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 9).await;
    let poses = vec![
        timed(0.0, pose(0.55, -0.02, 0.40)),
        timed(0.5, pose(0.55, 0.02, 0.40)),
    ];
    let mut ids = Vec::new();
    for _ in 0..65 {
        let solved = answer(client.solve_ik(session.solve(poses.clone()))).await;
        assert!(!solved.trajectory_id.is_empty());
        ids.push(solved.trajectory_id);
    }
    let preview = |trajectory_id: &str| session.preview_trajectory(trajectory_id, 2);
    let dropped = refusal(client.preview(preview(&ids[0]))).await;
    assert_eq!(dropped.code(), Code::NotFound, "{}", dropped.message());
    for kept in [&ids[1], &ids[64]] {
        client.preview(preview(kept)).await.unwrap();
    }
}

/// Every OK candidate, once selected, gives `valid: true` from SolveIK with default options and
/// the plan's start joints, and its trajectory is the joint path the plan found for it
/// (`include_joints`), bit for bit: what the human picked is what the arm is asked to do.
#[tokio::test]
async fn solve_ik_of_each_ok_candidate_is_valid_and_follows_the_plan_s_joints() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    for seed in [11, 12, 13] {
        each_ok_candidate_solves_to_the_plan_s_joints(&mut client, seed).await;
    }
}

async fn each_ok_candidate_solves_to_the_plan_s_joints(client: &mut support::Client, seed: u64) {
    let session = TestSession::seeded(client, seed).await;
    let request = pb::PlanCandidatesRequest {
        include_joints: true,
        ..plan_request(&session)
    };
    let plan = answer(client.plan_candidates(request)).await;
    let ok: Vec<_> = plan
        .candidates
        .iter()
        .filter(|c| c.status == pb::CandidateStatus::Ok as i32)
        .collect();
    assert!(!ok.is_empty(), "no OK candidate to check");
    for candidate in &plan.candidates {
        let is_ok = candidate.status == pb::CandidateStatus::Ok as i32;
        assert_eq!(
            candidate.joints.is_empty(),
            !is_ok,
            "{}: joints only for OK candidates",
            candidate.candidate_id
        );
    }
    for candidate in ok {
        client
            .select_path(session.select(&candidate.candidate_id))
            .await
            .unwrap();
        let solved = answer(client.solve_ik(session.solve_selection())).await;
        assert!(
            solved.valid,
            "{}: SolveIK of an OK candidate is invalid: {:?}",
            candidate.candidate_id, solved.validation_errors
        );
        let points = &solved.trajectory.as_ref().unwrap().points;
        assert_eq!(
            points.len(),
            candidate.joints.len(),
            "{}",
            candidate.candidate_id
        );
        for (k, (got, planned)) in points.iter().zip(&candidate.joints).enumerate() {
            let bits = |q: &[f64]| q.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&got.positions_rad),
                bits(&planned.positions_rad),
                "{} sample {k}: SolveIK's joints differ from the plan's",
                candidate.candidate_id
            );
        }
    }
}
