//! End to end: the holoctl binary against the real server, for the RPCs the server answers
//! today (sessions, calibration) and the error paths (field-naming INVALID_ARGUMENT,
//! NOT_FOUND, an unreachable server).

mod support;

use support::{TestServer, holoctl_at};

/// The world -> base transform the calibration pairs are made from: base = R w + t, with R a
/// quarter turn about z (x -> y, y -> -x).
fn pair(world: [f64; 3]) -> String {
    let [x, y, z] = world;
    let base = [-y + 0.3, x - 0.4, z + 0.05];
    format!("{x},{y},{z}={},{},{}", base[0], base[1], base[2])
}

#[test]
fn session_create_get_calibrate_close() {
    let server = TestServer::start();
    let created = server
        .holoctl(&[
            "--json", "session", "create", "--label", "e2e", "--seed", "42",
        ])
        .json();
    let id = created["sessionId"].as_str().unwrap().to_owned();
    assert!(!id.is_empty());
    assert_eq!(created["seed"], "42");
    assert_eq!(created["label"], "e2e");
    assert_eq!(created["state"], "SESSION_CREATED");
    assert_eq!(created["handedness"], "RIGHT_HANDED");
    assert_eq!(created["joints"].as_array().unwrap().len(), 7);
    assert_eq!(created["calibrationVersion"], 0);

    let got = server.holoctl(&["session", "get", &id, "--json"]).json();
    assert_eq!(got["sessionId"], id.as_str());
    assert_eq!(got["seed"], "42");

    let pairs: Vec<String> = [
        [0.0, 0.0, 0.0],
        [0.4, 0.0, 0.1],
        [0.0, 0.5, 0.2],
        [0.3, 0.3, 0.6],
    ]
    .into_iter()
    .map(pair)
    .collect();
    let mut args = vec!["--json", "calibrate", "--session", &id, "--seed", "5"];
    for p in &pairs {
        args.extend(["--pair", p]);
    }
    let fit = server.holoctl(&args).json();
    assert_eq!(fit["calibrationVersion"], 1);
    assert_eq!(fit["seed"], "5", "the given seed is echoed");
    assert!(fit["rmsM"].as_f64().unwrap() < 1e-9, "{fit}");
    let t = fit["translationM"].as_array().unwrap();
    for (got, want) in t.iter().zip([0.3, -0.4, 0.05]) {
        assert!((got.as_f64().unwrap() - want).abs() < 1e-9, "{fit}");
    }
    // A quarter turn about z: (w, z) = (cos 45, sin 45).
    let q = fit["rotation"].as_array().unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (got, want) in q.iter().zip([h, 0.0, 0.0, h]) {
        assert!((got.as_f64().unwrap() - want).abs() < 1e-9, "{fit}");
    }
    assert_eq!(fit["inliers"].as_array().unwrap().len(), 4);

    // Text output for people.
    let text = server.holoctl(&["session", "get", &id]);
    assert_eq!(text.code, Some(0), "{text:?}");
    assert!(
        text.stdout.contains(&format!("session     {id}")),
        "{text:?}"
    );
    assert!(text.stdout.contains("calibration 1"), "{text:?}");

    let closed = server.holoctl(&["--json", "session", "close", &id]).json();
    assert_eq!(closed["sessionId"], id.as_str());

    // Closed: the id is unknown now.
    let gone = server.holoctl(&["session", "get", &id]);
    let stderr = gone.failure();
    assert!(stderr.contains("GetSession failed: NOT_FOUND"), "{stderr}");
}

#[test]
fn unity_sessions_declare_their_handedness() {
    let server = TestServer::start();
    let created = server
        .holoctl(&[
            "--json",
            "session",
            "create",
            "--handedness",
            "unity",
            "--motion-threshold-m",
            "0.01",
        ])
        .json();
    assert_eq!(created["handedness"], "UNITY_LEFT_HANDED");
    assert_eq!(created["motionThresholdM"], 0.01);
    // No seed given: the server draws one and says which (a decimal string).
    let seed = created["seed"].as_str().unwrap();
    assert!(seed.parse::<u64>().is_ok(), "{created}");
}

#[test]
fn bad_input_prints_the_code_and_the_field() {
    let server = TestServer::start();
    let run = server.holoctl(&["session", "create", "--motion-threshold-m", "-1"]);
    let stderr = run.failure();
    assert!(
        stderr.contains("CreateSession failed: INVALID_ARGUMENT: motion_threshold_m: must be > 0"),
        "{stderr}"
    );

    // --json: scripts also get the error as a document on stdout.
    let run = server.holoctl(&["--json", "session", "create", "--motion-threshold-m", "-1"]);
    run.failure();
    let doc: serde_json::Value = serde_json::from_str(&run.stdout).unwrap();
    assert_eq!(doc["error"]["code"], "INVALID_ARGUMENT");
    assert!(
        doc["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("motion_threshold_m")
    );

    // A calibration pair with a non-finite coordinate is refused naming the pair's field.
    let id = server.holoctl(&["--json", "session", "create"]).json()["sessionId"]
        .as_str()
        .unwrap()
        .to_owned();
    let run = server.holoctl(&[
        "calibrate",
        "--session",
        &id,
        "--pair",
        "0,0,0=0,0,0",
        "--pair",
        "1,0,0=1,0,0",
        "--pair",
        "0,1,0=0,1,0",
        "--pair",
        "0,0,inf=0,0,1",
    ]);
    let stderr = run.failure();
    assert!(
        stderr.contains("Calibrate failed: INVALID_ARGUMENT"),
        "{stderr}"
    );
    assert!(stderr.contains("point_pairs[3].world_m.z"), "{stderr}");

    // A malformed pair never reaches the server.
    let run = server.holoctl(&["calibrate", "--session", &id, "--pair", "1,2,3"]);
    assert!(
        run.failure().contains("expected WX,WY,WZ=BX,BY,BZ"),
        "{run:?}"
    );

    // Another id is NOT_FOUND.
    let run = server.holoctl(&["session", "close", "no-such-session"]);
    assert!(
        run.failure().contains("CloseSession failed: NOT_FOUND"),
        "{run:?}"
    );
}

#[test]
fn an_unreachable_server_is_reported() {
    // Bind and drop a listener to get a port nobody serves.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let run = holoctl_at(
        &format!("http://127.0.0.1:{port}"),
        &["session", "get", "x"],
    );
    assert!(
        run.failure()
            .contains("cannot connect to http://127.0.0.1:"),
        "{run:?}"
    );
}

/// The example scene file, planned twice with one seed: the same candidates; shown as a table.
#[test]
fn plan_the_example_scene() {
    let server = TestServer::start();
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/pick_place.toml");
    let mut plans = Vec::new();
    for _ in 0..2 {
        let id = server
            .holoctl(&["--json", "session", "create", "--seed", "11"])
            .json()["sessionId"]
            .as_str()
            .unwrap()
            .to_owned();
        let plan = server
            .holoctl(&["--json", "plan", "--session", &id, scene, "--seed", "3"])
            .json();
        assert_eq!(plan["seed"], "3");
        assert_eq!(
            plan["sceneVersion"], 1,
            "the file's scene became the session's"
        );
        assert_eq!(plan["iterations"], 1500, "from the file's [plan]");
        let candidates = plan["candidates"].as_array().unwrap();
        assert_eq!(candidates.len(), 4);
        for (i, c) in candidates.iter().enumerate() {
            assert_eq!(c["index"], i);
            assert!(
                c["candidateId"].as_str().unwrap().starts_with("plan-"),
                "{c}"
            );
        }
        // The straight line crosses the camera: an OK path must go around it.
        let ok = candidates
            .iter()
            .find(|c| c["status"] == "OK")
            .expect("a path");
        assert!(ok["lengthM"].as_f64().unwrap() > 0.5, "{ok}");
        assert!(ok["waypoints"].as_u64().unwrap() > 2, "{ok}");
        // Lifting over the camera through the file's vias, the arm can follow.
        assert!(
            candidates.iter().any(|c| c["reachable"] == true),
            "{candidates:?}"
        );
        plans.push(plan["candidates"].clone());

        let text = server.holoctl(&["plan", "--session", &id, scene, "--candidates", "2"]);
        assert_eq!(text.code, Some(0), "{text:?}");
        // Shown with --nocapture, for a look at the table.
        println!("{}", text.stdout);
        let mut lines = text.stdout.lines();
        assert!(lines.next().unwrap().starts_with("plan "), "{text:?}");
        assert!(lines.next().unwrap().starts_with("index  id  "), "{text:?}");
        let rows = text
            .stdout
            .lines()
            .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
            .count();
        assert_eq!(rows, 2, "--candidates overrides the file: {text:?}");
    }
    assert_eq!(plans[0], plans[1], "same seeds, same candidates");
}

#[test]
fn a_bad_scene_is_refused_naming_the_field() {
    let server = TestServer::start();
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("bad.json");
    std::fs::write(
        &scene,
        r#"{"start": {"position_m": [0.45, -0.25, 0.3]}, "goal": {"position_m": [0.45, 0.25, 0.3]},
            "obstacles": [{"id": "a", "sphere": {"radius_m": 0.05}},
                          {"id": "b", "box": {"half_extents": [0.1, -0.1, 0.1]}}]}"#,
    )
    .unwrap();
    let id = server.holoctl(&["--json", "session", "create"]).json()["sessionId"]
        .as_str()
        .unwrap()
        .to_owned();
    let run = server.holoctl(&["plan", "--session", &id, scene.to_str().unwrap()]);
    let stderr = run.failure();
    assert!(
        stderr.contains("PlanCandidates failed: INVALID_ARGUMENT"),
        "{stderr}"
    );
    assert!(
        stderr.contains("obstacles[1].box.half_extents.y"),
        "{stderr}"
    );

    // A shape-less obstacle is caught before any call, naming the entry.
    std::fs::write(
        &scene,
        r#"{"start": {"position_m": [0, 0, 0]}, "goal": {"position_m": [0, 0, 0]},
        "obstacles": [{"id": "a"}]}"#,
    )
    .unwrap();
    let run = server.holoctl(&["plan", "--session", &id, scene.to_str().unwrap()]);
    assert!(
        run.failure()
            .contains("obstacles[0]: exactly one of box, sphere, cylinder, capsule"),
        "{run:?}"
    );
}
