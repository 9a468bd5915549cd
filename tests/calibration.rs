//! Calibrate and ReportAccuracy over real gRPC: a synthetic headset frame recovered from point
//! pairs, Unity handedness, refusals with their report in the Status details, WORLD poses
//! mapped through the calibration, and the accuracy statistics.

mod support;

use holoplan_proto::pb;
use prost::Message;
use support::{Client, TestServer, TestSession, answer, point_pair, pose, refusal, vector3 as v};
use tonic::Code;

/// The headset world frame used in these tests: base_from_world = rotation of 30 degrees about
/// z, then a translation (0.4, -0.1, 0.2) m.
fn base_from_world(p: [f64; 3]) -> [f64; 3] {
    let (s, c) = 30f64.to_radians().sin_cos();
    [
        c * p[0] - s * p[1] + 0.4,
        s * p[0] + c * p[1] - 0.1,
        p[2] + 0.2,
    ]
}

/// The exact pair of a hologram at `world_m`: the robot point [`base_from_world`] puts there.
fn pair(world_m: [f64; 3]) -> pb::CalibrationPointPair {
    point_pair(world_m, base_from_world(world_m))
}

/// Points spread over a 0.6 m cube, with a deterministic sub-millimetre "placement noise".
fn world_points() -> Vec<[f64; 3]> {
    (0..12)
        .map(|i| {
            let f = i as f64;
            let jitter = 0.0008 * ((f * 1.7).sin());
            [
                0.3 * (f * 0.9).cos() + jitter,
                0.3 * (f * 1.3).sin() - jitter,
                0.05 * f + jitter,
            ]
        })
        .collect()
}

async fn session(client: &mut Client, handedness: pb::Handedness) -> TestSession {
    let request = pb::CreateSessionRequest {
        seed: Some(5),
        handedness: handedness as i32,
        ..Default::default()
    };
    TestSession::open(client, request).await
}

#[tokio::test]
async fn calibrate_recovers_the_frame_and_world_poses_map_through_it() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = session(&mut client, pb::Handedness::RightHanded).await;
    let pairs = world_points().into_iter().map(pair).collect();
    let response = answer(client.calibrate(session.calibrate_points(pairs))).await;
    assert_eq!(response.calibration_version, 1);
    let report = response.report.unwrap();
    assert!(report.rms_m < 0.002, "rms {}", report.rms_m);
    assert!((report.scale_diagnostic - 1.0).abs() < 0.01);
    assert!(report.outliers.is_empty());
    let t = report.base_from_world.unwrap().position_m.unwrap();
    assert!((t.x - 0.4).abs() < 0.003 && (t.y + 0.1).abs() < 0.003 && (t.z - 0.2).abs() < 0.003);

    // A WORLD obstacle now lands where the calibration puts it.
    let scene = answer(client.update_scene(session.scene(pb::Scene {
        obstacles: vec![pb::Obstacle {
            id: "cup".into(),
            pose: Some(pb::Pose {
                position_m: v([0.1, 0.2, 0.1]),
                orientation: None,
                frame: pb::Frame::World as i32,
            }),
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere { radius_m: 0.04 })),
        }],
        ..Default::default()
    })))
    .await;
    assert_eq!(scene.obstacle_count, 1);

    let info = session.info(&mut client).await;
    assert_eq!(info.calibration_version, 1);

    // A plan remembers the calibration it used.
    let plan = answer(client.plan_candidates(pb::PlanCandidatesRequest {
        candidates: 1,
        iterations: 500,
        ..session.plan(pose(0.5, -0.2, 0.35), pose(0.5, 0.2, 0.35))
    }))
    .await;
    assert_eq!(plan.calibration_version, 1);
}

#[tokio::test]
async fn unity_left_handed_points_are_converted_on_entry() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = session(&mut client, pb::Handedness::UnityLeftHanded).await;
    // Unity (x, y, z) is right-handed (z, -x, y): send the Unity coordinates of the same points.
    let pairs: Vec<pb::CalibrationPointPair> = world_points()
        .into_iter()
        .map(|w| point_pair([-w[1], w[2], w[0]], base_from_world(w)))
        .collect();
    let report = answer(client.calibrate(session.calibrate_points(pairs)))
        .await
        .report
        .unwrap();
    assert!(report.rms_m < 0.002, "rms {}", report.rms_m);
    assert!(
        (report.scale_diagnostic - 1.0).abs() < 0.01,
        "{}",
        report.scale_diagnostic
    );
}

#[tokio::test]
async fn bad_fits_are_refused_with_the_report_and_degenerate_sets_named() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = session(&mut client, pb::Handedness::RightHanded).await;
    // Centimetres sent as metres on one side: the fit is poor and refused.
    let pairs: Vec<pb::CalibrationPointPair> = world_points()
        .into_iter()
        .map(|w| {
            let b = base_from_world(w);
            point_pair(w, [b[0] * 1.3, b[1] * 1.3, b[2] * 1.3])
        })
        .collect();
    let status = refusal(client.calibrate(pb::CalibrateRequest {
        outlier_threshold_m: Some(0.5),
        ..session.calibrate_points(pairs)
    }))
    .await;
    assert_eq!(status.code(), Code::FailedPrecondition, "{status:?}");
    let details = tonic_types::pb::Status::decode(status.details()).unwrap();
    let report = details
        .details
        .iter()
        .find(|a| a.type_url.ends_with("holoplan.v1.CalibrationReport"))
        .expect("the report travels in the details");
    let report = pb::CalibrationReport::decode(report.value.as_slice()).unwrap();
    assert!(report.rms_m > 0.010);
    assert_eq!(report.residuals_m.len(), 12);

    // Collinear points: INVALID_ARGUMENT saying why.
    let line = (0..5).map(|i| pair([0.1 * i as f64, 0.0, 0.0])).collect();
    let status = refusal(client.calibrate(session.calibrate_points(line))).await;
    support::assert_refused(&status, Code::InvalidArgument, "collinear");

    // Too few pairs, a bad weight, and the pair limit at and one past it.
    let two = world_points()[..2].iter().copied().map(pair).collect();
    let status = refusal(client.calibrate(session.calibrate_points(two))).await;
    support::assert_refused_at(&status, Code::InvalidArgument, "point_pairs:");
    let weighted = vec![
        pb::CalibrationPointPair {
            world_m: v([0.0; 3]),
            base_m: v([0.0; 3]),
            weight: Some(-1.0),
            ..Default::default()
        };
        3
    ];
    let status = refusal(client.calibrate(session.calibrate_points(weighted))).await;
    assert_eq!(status.message(), "point_pairs[0].weight: must be > 0");
    let many = |n: usize| -> Vec<pb::CalibrationPointPair> {
        (0..n)
            .map(|i| {
                let f = i as f64;
                pair([
                    (f * 0.37).sin() * 0.4,
                    (f * 0.71).cos() * 0.4,
                    (f * 0.13).sin() * 0.3,
                ])
            })
            .collect()
    };
    client
        .calibrate(session.calibrate_points(many(1000)))
        .await
        .unwrap();
    let status = refusal(client.calibrate(session.calibrate_points(many(1001)))).await;
    support::assert_refused(&status, Code::InvalidArgument, "at most 1000");
}

#[tokio::test]
async fn measured_tool_position_and_accuracy_report() {
    let server = TestServer::start().await;
    let mut client = server.client().await;
    let session = session(&mut client, pb::Handedness::RightHanded).await;
    // The simulated arm rests at home: one pair may take its tool position as the base point.
    let mut pairs: Vec<pb::CalibrationPointPair> = world_points().into_iter().map(pair).collect();
    // The home tool point of the Gen3 with 2F-85, from FK.
    let home_tool = [
        0.576_665_171_470_817,
        0.001_346_507_494_466_2,
        0.433_724_277_764_473_9,
    ];
    let (s, c) = 30f64.to_radians().sin_cos();
    let d = [home_tool[0] - 0.4, home_tool[1] + 0.1, home_tool[2] - 0.2];
    let world_of_home = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
    pairs.push(pb::CalibrationPointPair {
        world_m: v(world_of_home),
        use_measured_tool_position: true,
        ..Default::default()
    });
    let report = answer(client.calibrate(session.calibrate_points(pairs)))
        .await
        .report
        .unwrap();
    assert!(report.rms_m < 0.002, "rms {}", report.rms_m);
    assert!(report.residuals_m[12] < 0.003, "{}", report.residuals_m[12]);

    // Accuracy: holograms 1 mm off along base x, robot tool at home orientation (tool z = base x).
    let tool = |x: f64| pose(x, 0.0, 0.4);
    let samples = (0..4)
        .map(|i| pb::AccuracySample {
            hologram_tool: Some(tool(0.5 + 0.001 + 0.0005 * i as f64)),
            robot_tool: Some(tool(0.5)),
        })
        .collect();
    let accuracy = answer(client.report_accuracy(session.accuracy(samples))).await;
    assert_eq!(accuracy.count, 4);
    let z = accuracy.z.unwrap();
    assert!((z.mean_m - 0.00175).abs() < 1e-9, "{}", z.mean_m);
    assert!(z.std_dev_m > 0.0);
    let x = accuracy.x.unwrap();
    assert!(x.mean_m.abs() < 1e-9);

    let status = refusal(
        client.report_accuracy(session.accuracy(vec![pb::AccuracySample {
            hologram_tool: Some(tool(0.5)),
            robot_tool: Some(tool(0.5)),
        }])),
    )
    .await;
    support::assert_refused_at(&status, Code::InvalidArgument, "samples:");
}
