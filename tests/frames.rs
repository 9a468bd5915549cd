//! Answers in the client's frame and what a client needs to draw the arm, over real gRPC
//! against the real server (issue 18, points 2 and 3):
//!
//! - `output_frame: WORLD` answers (waypoints, Preview link poses, robot tool poses) are the
//!   inverse of the entry mapping: a WORLD answer sent back as WORLD lands on the BASE answer
//!   (within [`ROUND_TRIP_M`]), in a UNITY_LEFT_HANDED session with a rotated calibration;
//! - WORLD without a calibration (or without a session) is FAILED_PRECONDITION naming the field;
//! - RobotState's tool pose is FK of its joints; GetRobotModel's link frames redo Preview's link
//!   poses, and its shapes are where the planner's collision check finds the arm.

mod support;

use holoplan_proto::{
    convert::{self, FieldPath, FramedPose},
    pb,
};
use prost::Message;
use support::{
    Client, TestServer, TestSession, answer, ok_candidates, point_pair, pose, refusal,
    rise_from_home, vector3 as v,
};
use tokio_stream::StreamExt;
use tonic::Code;

/// How far a BASE pose sent out as WORLD and mapped back in may land from itself: the
/// calibration and its inverse each round by a few ulps. Metres, and radians for orientations.
const ROUND_TRIP_M: f64 = 1e-12;

/// The Unity headset of these tests: a point in Unity's left-handed coordinates, made
/// right-handed ((x, y, z) -> (z, -x, y)), turned 30 degrees about z and moved by (0.4, -0.1,
/// 0.2) m, in the base frame.
fn base_from_unity(p: [f64; 3]) -> [f64; 3] {
    let [x, y, z] = [p[2], -p[0], p[1]];
    let (s, c) = 30f64.to_radians().sin_cos();
    [c * x - s * y + 0.4, s * x + c * y - 0.1, z + 0.2]
}

/// A UNITY_LEFT_HANDED session calibrated on exact point pairs of [`base_from_unity`].
async fn unity_session(client: &mut Client) -> TestSession {
    let session = TestSession::open(
        client,
        pb::CreateSessionRequest {
            seed: Some(18),
            handedness: pb::Handedness::UnityLeftHanded as i32,
            ..Default::default()
        },
    )
    .await;
    let point_pairs = (0..8)
        .map(|i| {
            let f = f64::from(i);
            let w = [0.3 * (f * 0.9).cos(), 0.05 * f, 0.3 * (f * 1.3).sin()];
            point_pair(w, base_from_unity(w))
        })
        .collect();
    let calibrated = answer(client.calibrate(session.calibrate_points(point_pairs))).await;
    assert_eq!(calibrated.calibration_version, 1);
    session
}

/// A wire pose as the server reads it (position and normalised orientation, and its frame).
fn read(wire: &pb::Pose) -> FramedPose {
    convert::pose(&FieldPath::root(), wire).unwrap()
}

/// Where a WORLD answer lands in the base frame: Unity's coordinates mapped by the test's own
/// headset transform (not the server's code), orientation aside.
fn unity_position_in_base(wire: &pb::Pose) -> [f64; 3] {
    assert_eq!(wire.frame, pb::Frame::World as i32);
    let p = wire.position_m.unwrap();
    base_from_unity([p.x, p.y, p.z])
}

fn assert_near(a: [f64; 3], b: [f64; 3], tolerance: f64, what: &str) {
    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
    assert!(d <= tolerance, "{what}: {a:?} vs {b:?} ({d} m apart)");
}

fn position(wire: &pb::Pose) -> [f64; 3] {
    let p = wire.position_m.unwrap();
    [p.x, p.y, p.z]
}

fn wxyz(wire: &pb::Pose) -> [f64; 4] {
    let q = wire.orientation.unwrap();
    [q.w, q.x, q.y, q.z]
}

/// The Hamilton product `a b`.
fn hamilton([aw, ax, ay, az]: [f64; 4], [bw, bx, by, bz]: [f64; 4]) -> [f64; 4] {
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

/// A WORLD answer's orientation in the base frame by the test's headset transform: Unity's
/// quaternion made right-handed ((w, x, y, z) -> (w, -z, x, -y)), then turned 30 degrees about z.
fn unity_orientation_in_base(wire: &pb::Pose) -> [f64; 4] {
    let [w, x, y, z] = wxyz(wire);
    let (s, c) = 15f64.to_radians().sin_cos();
    hamilton([c, 0.0, 0.0, s], [w, -z, x, -y])
}

/// Two orientations within `tolerance` (of the quaternions' components, either sign).
fn assert_same_rotation(a: [f64; 4], b: [f64; 4], tolerance: f64, what: &str) {
    let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    let s = dot.signum();
    let d = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - s * y).abs())
        .fold(0.0, f64::max);
    assert!(d <= tolerance, "{what}: {a:?} vs {b:?}");
}

/// The robot's state as GetRobotState answers `request`.
/// PlanCandidates of `candidates` at `iterations` and `seed` across the arm's front, from
/// (0.6, -0.2, 0.35) to (0.6, 0.2, 0.35) m in BASE, answered in `frame`.
fn plan_across(
    session: &TestSession,
    candidates: u32,
    iterations: u32,
    seed: u64,
    frame: pb::Frame,
) -> pb::PlanCandidatesRequest {
    pb::PlanCandidatesRequest {
        candidates,
        iterations,
        seed: Some(seed),
        output_frame: frame as i32,
        ..session.plan(pose(0.6, -0.2, 0.35), pose(0.6, 0.2, 0.35))
    }
}

async fn robot_state(client: &mut Client, request: pb::GetRobotStateRequest) -> pb::RobotState {
    answer(client.get_robot_state(request)).await.state.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tool_pose_is_fk_of_the_joints_and_world_answers_come_back_to_base() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = unity_session(&mut client).await;

    // BASE: the tool pose is the planner's FK of the reported joints, bit for bit.
    let base = robot_state(&mut client, session.robot_state(pb::Frame::Base)).await;
    let joints = base.joints.as_ref().unwrap().positions_rad.clone();
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let fk = convert::pose_to_wire(&model.tool_pose(&joints), pb::Frame::Base);
    let tool_base = base.tool_pose.expect("a session's state has a tool pose");
    assert_eq!(tool_base.encode_to_vec(), fk.encode_to_vec());
    // The default is BASE.
    let default = robot_state(
        &mut client,
        pb::GetRobotStateRequest {
            session_id: session.id.clone(),
            ..Default::default()
        },
    )
    .await;
    assert_eq!(default.tool_pose, Some(tool_base));
    // Without a session there is no model, so no tool pose.
    let anonymous = robot_state(&mut client, pb::GetRobotStateRequest::default()).await;
    assert_eq!(anonymous.tool_pose, None);

    // WORLD: in Unity's coordinates, where the test's own headset transform puts the tool.
    let world = robot_state(&mut client, session.robot_state(pb::Frame::World)).await;
    let tool_world = world.tool_pose.unwrap();
    assert_eq!(world.joints, base.joints);
    // The calibration is a least-squares fit of exact pairs: within a micrometre of the truth.
    assert_near(
        unity_position_in_base(&tool_world),
        position(&tool_base),
        1e-6,
        "the WORLD tool pose in the test's headset frame",
    );
    assert_same_rotation(
        unity_orientation_in_base(&tool_world),
        wxyz(&tool_base),
        1e-6,
        "the WORLD tool orientation in the test's headset frame",
    );
    // And back through the server's entry mapping (a ReportAccuracy of the WORLD pose as the
    // hologram against the BASE pose as the robot): the same pose.
    let accuracy = answer(client.report_accuracy(session.accuracy(vec![
        pb::AccuracySample {
            hologram_tool: Some(tool_world),
            robot_tool: Some(tool_base),
        };
        2
    ])))
    .await;
    let norm = accuracy.norm.unwrap();
    assert!(norm.mean_m <= ROUND_TRIP_M, "{} m", norm.mean_m);

    // WatchRobot answers the same tool pose in the same frame (the robot is idle).
    let mut watch = answer(client.watch_robot(pb::WatchRobotRequest {
        max_rate_hz: 10,
        ..session.watch_robot(pb::Frame::World)
    }))
    .await;
    let first = watch.next().await.unwrap().unwrap();
    assert_eq!(first.tool_pose, Some(tool_world));
    drop(watch);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn waypoints_and_preview_link_poses_round_trip_base_world_base() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = unity_session(&mut client).await;
    let plan = |frame: pb::Frame| plan_across(&session, 2, 400, 3, frame);
    let in_base = answer(client.plan_candidates(plan(pb::Frame::Base))).await;
    let in_world = answer(client.plan_candidates(plan(pb::Frame::World))).await;
    let ok: Vec<usize> = (0..in_base.candidates.len())
        .filter(|&i| in_base.candidates[i].status == pb::CandidateStatus::Ok as i32)
        .collect();
    assert!(!ok.is_empty(), "a path in the empty scene");
    for &i in &ok {
        let (b, w) = (&in_base.candidates[i], &in_world.candidates[i]);
        // The same path (the plan is made in BASE either way): equal metrics, bit for bit.
        assert_eq!(b.length_m.to_bits(), w.length_m.to_bits(), "candidate {i}");
        assert_eq!(b.waypoints.len(), w.waypoints.len());
        for (k, (bw, ww)) in b.waypoints.iter().zip(&w.waypoints).enumerate() {
            assert_eq!(bw.time_s.to_bits(), ww.time_s.to_bits());
            let (bp, wp) = (bw.pose.as_ref().unwrap(), ww.pose.as_ref().unwrap());
            assert_eq!(bp.frame, pb::Frame::Base as i32);
            assert_eq!(read(wp).frame, convert::PoseFrame::World);
            assert_near(
                unity_position_in_base(wp),
                position(bp),
                1e-6,
                &format!("candidate {i} waypoint {k} in the test's headset frame"),
            );
        }
    }

    // Back in through the server's entry mapping (ReportAccuracy of the WORLD waypoints as
    // holograms against the BASE ones as the robot): the same points, within ROUND_TRIP_M.
    let c = &in_world.candidates[ok[0]];
    let start_w = c.waypoints.first().unwrap().pose.unwrap();
    let goal_w = c.waypoints.last().unwrap().pose.unwrap();
    let accuracy = answer(client.report_accuracy(session.accuracy(vec![
        pb::AccuracySample {
            hologram_tool: Some(start_w),
            robot_tool: in_base.candidates[ok[0]].waypoints[0].pose,
        },
        pb::AccuracySample {
            hologram_tool: Some(goal_w),
            robot_tool: in_base.candidates[ok[0]].waypoints.last().unwrap().pose,
        },
    ])))
    .await;
    assert!(
        accuracy.norm.unwrap().mean_m <= ROUND_TRIP_M,
        "WORLD waypoints mapped back to BASE"
    );

    // StreamCandidates answers the same WORLD waypoints as PlanCandidates, bit for bit.
    let mut stream = answer(client.stream_candidates(plan(pb::Frame::World))).await;
    let mut streamed = Vec::new();
    while let Some(item) = stream.next().await {
        streamed.push(item.unwrap().candidate.unwrap());
    }
    assert_eq!(streamed.len(), in_world.candidates.len());
    for (s, w) in streamed.iter().zip(&in_world.candidates) {
        assert_eq!(
            s.waypoints.encode_to_vec_all(),
            w.waypoints.encode_to_vec_all()
        );
    }

    // Preview link poses: WORLD ones map back to the BASE ones.
    let candidate_id = streamed[ok[0]].candidate_id.clone();
    let preview = |frame: pb::Frame| pb::PreviewRequest {
        output_frame: frame as i32,
        ..session.preview_candidate(&candidate_id, 5)
    };
    let pb_base = answer(client.preview(preview(pb::Frame::Base))).await;
    let pw = answer(client.preview(preview(pb::Frame::World))).await;
    assert_eq!(pb_base.link_names, pw.link_names);
    for (fb, fw) in pb_base.frames.iter().zip(&pw.frames) {
        assert_eq!(fb.joints_rad, fw.joints_rad);
        for (k, (lb, lw)) in fb.link_poses.iter().zip(&fw.link_poses).enumerate() {
            assert_eq!(lb.frame, pb::Frame::Base as i32);
            assert_near(
                unity_position_in_base(lw),
                position(lb),
                1e-6,
                &format!("link {}", pw.link_names[k]),
            );
        }
    }
    // Mapped back by the server: a pair of link poses through ReportAccuracy.
    let last = pw.frames.last().unwrap();
    let base_last = pb_base.frames.last().unwrap();
    let samples = last
        .link_poses
        .iter()
        .zip(&base_last.link_poses)
        .map(|(w, b)| pb::AccuracySample {
            hologram_tool: Some(*w),
            robot_tool: Some(*b),
        })
        .collect();
    let accuracy = answer(client.report_accuracy(session.accuracy(samples))).await;
    let norm = accuracy.norm.unwrap();
    assert!(norm.mean_m <= ROUND_TRIP_M, "{} m", norm.mean_m);
    server.shutdown().await;
}

/// Encodes a list of messages, for bit-for-bit comparisons.
trait EncodeAll {
    fn encode_to_vec_all(&self) -> Vec<u8>;
}

impl<M: Message> EncodeAll for Vec<M> {
    fn encode_to_vec_all(&self) -> Vec<u8> {
        self.iter().flat_map(Message::encode_to_vec).collect()
    }
}

fn assert_precondition(result: Result<impl std::fmt::Debug, tonic::Status>, field: &str) {
    let e = result.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(
        e.message().starts_with(&format!("{field} is WORLD")),
        "{}",
        e.message()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn world_without_a_calibration_is_failed_precondition_naming_the_field() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 4).await;
    let world = pb::Frame::World as i32;
    assert_precondition(
        client
            .get_robot_state(session.robot_state(pb::Frame::World))
            .await,
        "output_frame",
    );
    // Without a session there is no calibration to use either.
    let e = refusal(client.get_robot_state(pb::GetRobotStateRequest {
        session_id: String::new(),
        output_frame: world,
    }))
    .await;
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("session_id"), "{}", e.message());
    assert_precondition(
        client
            .watch_robot(session.watch_robot(pb::Frame::World))
            .await
            .map(|_| ()),
        "output_frame",
    );
    let plan = plan_across(&session, 2, 300, 1, pb::Frame::World);
    assert_precondition(client.plan_candidates(plan.clone()).await, "output_frame");
    assert_precondition(
        client.stream_candidates(plan.clone()).await.map(|_| ()),
        "output_frame",
    );
    // Nothing was planned by the refused calls: the session is still CREATED.
    assert_eq!(
        session.state(&mut client).await,
        pb::SessionState::SessionCreated
    );
    let planned = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        output_frame: pb::Frame::Base as i32,
        ..plan
    }))
    .await;
    let ok = ok_candidates(&planned).next().expect("a path");
    assert_precondition(
        client
            .preview(pb::PreviewRequest {
                output_frame: world,
                ..session.preview_candidate(&ok.candidate_id, 3)
            })
            .await,
        "output_frame",
    );
    // Hologram frames in WORLD need the calibration too, named by the frame's field.
    assert_precondition(
        client
            .report_hologram_motion(session.report_motion(vec![pb::HologramFrame {
                time_s: 0.0,
                paths: vec![pb::PathHolograms {
                    candidate_id: ok.candidate_id.clone(),
                    positions_m: vec![pb::Vector3::default()],
                }],
                frame: world,
            }]))
            .await,
        "frames[0].frame",
    );
    // An unknown frame is bad input, named.
    let e = refusal(client.get_robot_state(pb::GetRobotStateRequest {
        output_frame: 7,
        ..session.robot_state(pb::Frame::Base)
    }))
    .await;
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().starts_with("output_frame:"), "{}", e.message());
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dragging_world_holograms_of_world_waypoints_selects_that_path() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = unity_session(&mut client).await;
    let planned =
        answer(client.plan_candidates(plan_across(&session, 3, 400, 2, pb::Frame::World))).await;
    let ok: Vec<&pb::Candidate> = ok_candidates(&planned).collect();
    assert!(ok.len() >= 2, "two OK candidates to choose between");
    // Holograms at every 20th WORLD waypoint, as a Unity client draws them; the second OK
    // path's dragged 2 mm per frame along Unity's up (y) from frame 5 on.
    let dragged = ok[1].candidate_id.clone();
    let frames = (0..12u32)
        .map(|f| pb::HologramFrame {
            time_s: f64::from(f) / 30.0,
            paths: ok
                .iter()
                .map(|c| pb::PathHolograms {
                    candidate_id: c.candidate_id.clone(),
                    positions_m: c
                        .waypoints
                        .iter()
                        .step_by(20)
                        .map(|w| {
                            let mut p = w.pose.as_ref().unwrap().position_m.unwrap();
                            if c.candidate_id == dragged && f >= 5 {
                                p.y += 0.002 * f64::from(f - 4);
                            }
                            p
                        })
                        .collect(),
                })
                .collect(),
            frame: pb::Frame::World as i32,
        })
        .collect();
    let moved = answer(client.report_hologram_motion(session.report_motion(frames))).await;
    assert_eq!(
        moved.selection.map(|s| s.candidate_id),
        Some(dragged.clone())
    );
    let event = &moved.events[0];
    assert_eq!(event.frame_index, Some(5));
    assert_eq!(event.selection.as_ref().unwrap().candidate_id, dragged);
    server.shutdown().await;
}

/// Redoes forward kinematics from GetRobotModel's link frames (the message's own recipe).
fn link_poses_from_model(model: &pb::RobotModelInfo, joints_rad: &[f64]) -> Vec<FramedPose> {
    let identity = read(&pb::Pose {
        position_m: v([0.0; 3]),
        ..Default::default()
    });
    let mut poses = vec![identity];
    for link in &model.links[1..] {
        let parent = poses.last().unwrap().pose;
        let mut pose = parent * read(link.parent_from_link.as_ref().unwrap()).pose;
        if let Some(j) = link.joint_index {
            let a = link.axis.unwrap();
            let (s, c) = (0.5 * joints_rad[j as usize]).sin_cos();
            let turn = read(&pb::Pose {
                position_m: v([0.0; 3]),
                orientation: Some(pb::Quaternion {
                    w: c,
                    x: s * a.x,
                    y: s * a.y,
                    z: s * a.z,
                }),
                frame: 0,
            });
            pose *= turn.pose;
        }
        poses.push(FramedPose {
            frame: convert::PoseFrame::Base,
            pose,
        });
    }
    poses
}

/// A sphere obstacle `probe` of `radius_m` at `at` (BASE), in a scene without margin.
fn probe_scene(at: [f64; 3], radius_m: f64) -> pb::Scene {
    pb::Scene {
        obstacles: vec![pb::Obstacle {
            id: "probe".into(),
            pose: Some(pb::Pose {
                position_m: v(at),
                ..Default::default()
            }),
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere { radius_m })),
        }],
        margin_m: Some(0.0),
        ..Default::default()
    }
}

/// The first Preview frame (the trajectory's first point) of a rise solved from home in the
/// session's current scene.
async fn first_preview_frame(client: &mut Client, session: &TestSession) -> pb::PreviewFrame {
    let model = holoplan_server::state::gen3_robotiq_2f85();
    let solved = answer(client.solve_ik(pb::SolveIkRequest {
        start_joints_rad: model.home_rad().to_vec(),
        seed: Some(1),
        ..session.solve(rise_from_home(0.05, 2.0))
    }))
    .await;
    assert!(!solved.trajectory_id.is_empty(), "reachable");
    let preview =
        answer(client.preview(session.preview_trajectory(&solved.trajectory_id, 2))).await;
    preview.frames[0].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_model_draws_the_arm_where_fk_and_the_collision_check_put_it() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = TestSession::seeded(&mut client, 9).await;
    let info = session.info(&mut client).await;
    let model = answer(client.get_robot_model(session.robot_model()))
        .await
        .model
        .unwrap();
    assert_eq!(model.digest, info.robot_model_digest);
    assert_eq!(model.name, info.robot_model_name);
    // Its joints are the session's, in order.
    let joint_names: Vec<&str> = model
        .links
        .iter()
        .filter(|l| l.joint_index.is_some())
        .map(|l| l.joint_name.as_str())
        .collect();
    let session_joints: Vec<&str> = info.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(joint_names, session_joints);

    // The links are Preview's, and their frames redo Preview's link poses.
    let solved = answer(client.solve_ik(session.solve(rise_from_home(0.05, 2.0)))).await;
    let preview =
        answer(client.preview(session.preview_trajectory(&solved.trajectory_id, 4))).await;
    let names: Vec<&str> = model.links.iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, preview.link_names);
    for frame in &preview.frames {
        let redone = link_poses_from_model(&model, &frame.joints_rad);
        for (k, (mine, theirs)) in redone.iter().zip(&frame.link_poses).enumerate() {
            let theirs = read(theirs).pose;
            let dt = (mine.pose.translation.vector - theirs.translation.vector).norm();
            let dr = mine.pose.rotation.angle_to(&theirs.rotation);
            assert!(
                dt < 1e-9 && dr < 1e-9,
                "link {}: {dt} m, {dr} rad",
                names[k]
            );
        }
    }

    // The shapes are where the planner checks the arm: a probe just beyond the gripper box's
    // far face (1 cm clear) touches nothing; one reaching 1 cm into it touches that body.
    let frame0 = first_preview_frame(&mut client, &session).await;
    let (tool_link, gripper) = model
        .links
        .iter()
        .enumerate()
        .find_map(|(k, l)| {
            l.shapes
                .iter()
                .find(|s| matches!(s.shape, Some(pb::link_shape::Shape::Box(_))))
                .map(|s| (k, s.clone()))
        })
        .expect("the 2F-85's box");
    let Some(pb::link_shape::Shape::Box(b)) = &gripper.shape else {
        unreachable!()
    };
    let half = b.half_extents.unwrap();
    let base_from_box = read(&frame0.link_poses[tool_link]).pose
        * read(gripper.link_from_shape.as_ref().unwrap()).pose;
    let wrist = read(&frame0.link_poses[tool_link - 1])
        .pose
        .translation
        .vector;
    let centre = base_from_box.translation.vector;
    let z_axis = base_from_box.rotation * nalgebra::Vector3::z();
    // The face away from the wrist.
    let away = if (centre + z_axis - wrist).norm() > (centre - z_axis - wrist).norm() {
        z_axis
    } else {
        -z_axis
    };
    let radius_m = 0.01;
    let probe_at = |depth_m: f64| {
        let p = centre + away * (half.z + radius_m - depth_m);
        [p.x, p.y, p.z]
    };
    let gripper_body = format!("{} touches obstacle \"probe\"", gripper.name);
    for (depth_m, touches) in [(-0.01, false), (0.01, true)] {
        client
            .update_scene(session.scene(probe_scene(probe_at(depth_m), radius_m)))
            .await
            .unwrap();
        let f = first_preview_frame(&mut client, &session).await;
        assert_eq!(f.joints_rad, frame0.joints_rad);
        assert_eq!(f.colliding, touches, "depth {depth_m}: {}", f.collision);
        if touches {
            assert_eq!(f.collision, gripper_body);
        }
    }

    // A capsule too: a probe beside the middle of the forearm's segment, 1 cm clear of its
    // radius, then 1 cm inside it.
    let (forearm, capsule) = model
        .links
        .iter()
        .enumerate()
        .find(|(_, l)| l.name == "forearm_link")
        .and_then(|(k, l)| l.shapes.first().map(|s| (k, s.clone())))
        .expect("the forearm's capsule");
    let Some(pb::link_shape::Shape::Capsule(c)) = &capsule.shape else {
        panic!("{capsule:?}")
    };
    let base_from_capsule = read(&frame0.link_poses[forearm]).pose
        * read(capsule.link_from_shape.as_ref().unwrap()).pose;
    let side = base_from_capsule.rotation * nalgebra::Vector3::x();
    let mid = base_from_capsule.translation.vector;
    let forearm_body = format!("{} touches obstacle \"probe\"", capsule.name);
    for (depth_m, touches) in [(-0.01, false), (0.01, true)] {
        let p = mid + side * (c.radius_m + radius_m - depth_m);
        client
            .update_scene(session.scene(probe_scene([p.x, p.y, p.z], radius_m)))
            .await
            .unwrap();
        let f = first_preview_frame(&mut client, &session).await;
        assert_eq!(f.colliding, touches, "depth {depth_m}: {}", f.collision);
        if touches {
            assert_eq!(f.collision, forearm_body);
        }
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_of_world_answers_and_the_model_replays_ok() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = unity_session(&mut client).await;
    client.get_robot_model(session.robot_model()).await.unwrap();
    robot_state(&mut client, session.robot_state(pb::Frame::World)).await;
    let planned =
        answer(client.plan_candidates(plan_across(&session, 2, 300, 5, pb::Frame::World))).await;
    if let Some(ok) = ok_candidates(&planned).next() {
        client
            .preview(pb::PreviewRequest {
                output_frame: pb::Frame::World as i32,
                ..session.preview_candidate(&ok.candidate_id, 3)
            })
            .await
            .unwrap();
    }
    // A refused output frame is recorded too (its status replays).
    let e = refusal(client.get_robot_state(pb::GetRobotStateRequest {
        output_frame: 7,
        ..session.robot_state(pb::Frame::Base)
    }))
    .await;
    assert_eq!(e.code(), Code::InvalidArgument);
    client.close_session(session.close()).await.unwrap();
    let recording = server.read_recording(&session.id);
    let rpcs: Vec<&str> = recording.calls.iter().map(|c| c.rpc.as_str()).collect();
    assert!(rpcs.contains(&"GetRobotModel"), "{rpcs:?}");
    let effective: pb::PlanCandidatesRequest =
        server.recorded_request(&session.id, "PlanCandidates");
    assert_eq!(effective.output_frame, pb::Frame::World as i32);
    server.assert_session_replays(&session.id).await;
    server.shutdown().await;
}
