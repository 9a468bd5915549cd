//! `demo`: the paper's pick-and-place flow against a running server, in one command.
//!
//! 1. CreateSession (a fixed seed, so the demo is reproducible).
//! 2. Calibrate from five synthetic point pairs: world points mapped through a known
//!    `base_from_world` (a quarter turn about z and an offset), as if the operator had aligned
//!    holograms with the tool.
//! 3. PlanCandidates from a pick pose to a place pose, via the poses above them, all given as
//!    holograms (WORLD frame), around a camera-sized obstacle: a 0.10 x 0.10 x 0.15 m box
//!    standing between them (the scene of `examples/pick_place.toml`).
//! 4. SelectPath: the shortest candidate that is OK and reachable.
//! 5. The arm goes to the pick pose first: SolveIK of a tool move (with SLERP) from its measured
//!    tool pose (FK of GetRobotState's joints with the default model) up to the carry height,
//!    across and down onto the pick pose (so it clears the camera from wherever a previous demo
//!    left the arm), then Execute with `confirm`: an explicit-pose trajectory, as an operator
//!    would send.
//! 6. SolveIK of the selection from the robot's measured joints (now at the pick pose), timed
//!    optimally within the joint limits (the cosine law over the plan's own duration can exceed
//!    the acceleration limits).
//! 7. Execute with `confirm`, with a progress bar; then GetSession and CloseSession.
//!
//! Any step failing stops the demo with that step's gRPC code and message.

use anyhow::Context as _;
use holoplan_proto::pb;
use serde::Serialize;

use crate::{
    cli::DemoArgs,
    rpc::{Client, failed},
    view::{
        CalibrationView, ExecutionView, PlanView, Render, SelectionView, SessionView, SolveView,
        best_candidate, emit,
    },
};

/// A quaternion `[w, x, y, z]`.
type Quat = [f64; 4];

fn quat_mul(a: Quat, b: Quat) -> Quat {
    let [aw, ax, ay, az] = a;
    let [bw, bx, by, bz] = b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

fn quat_conj([w, x, y, z]: Quat) -> Quat {
    [w, -x, -y, -z]
}

fn rotate(q: Quat, [x, y, z]: [f64; 3]) -> [f64; 3] {
    let [_, rx, ry, rz] = quat_mul(quat_mul(q, [0.0, x, y, z]), quat_conj(q));
    [rx, ry, rz]
}

/// The synthetic calibration: `base = rotation * world + translation_m`.
#[derive(Debug, Clone, Copy)]
struct Rigid {
    rotation: Quat,
    translation_m: [f64; 3],
}

impl Rigid {
    /// A quarter turn about z and an offset: the headset's world origin sits off the robot.
    fn demo() -> Self {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        Self {
            rotation: [h, 0.0, 0.0, h],
            translation_m: [0.30, -0.40, 0.05],
        }
    }

    fn base_from_world_point(&self, world: [f64; 3]) -> [f64; 3] {
        let r = rotate(self.rotation, world);
        [
            r[0] + self.translation_m[0],
            r[1] + self.translation_m[1],
            r[2] + self.translation_m[2],
        ]
    }

    fn world_from_base_point(&self, base: [f64; 3]) -> [f64; 3] {
        let t = self.translation_m;
        rotate(
            quat_conj(self.rotation),
            [base[0] - t[0], base[1] - t[1], base[2] - t[2]],
        )
    }

    fn world_from_base_rotation(&self, base: Quat) -> Quat {
        quat_mul(quat_conj(self.rotation), base)
    }
}

/// World points of the calibration targets (not coplanar, so the fit is well posed).
const CALIBRATION_WORLD_M: [[f64; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [0.4, 0.0, 0.1],
    [0.0, 0.5, 0.2],
    [0.3, 0.3, 0.6],
    [-0.2, 0.4, 0.4],
];

/// Tool pointing down (180 degrees about the base x axis), for picking from above.
const TOOL_DOWN: Quat = [0.0, 1.0, 0.0, 0.0];
/// Where the part is picked, BASE frame, metres.
const PICK_M: [f64; 3] = [0.45, -0.25, 0.12];
/// Where it is placed, BASE frame, metres.
const PLACE_M: [f64; 3] = [0.45, 0.25, 0.12];
/// Height the part is carried at, BASE frame, metres: the demo lifts straight up from the pick
/// pose and lowers straight down onto the place pose (the paper's middle states), since beside
/// the camera the gripper's body above the tool point would come within the margin.
const CARRY_Z_M: f64 = 0.32;
/// The camera's centre, BASE frame: a box standing on the table between pick and place.
const CAMERA_CENTRE_M: [f64; 3] = [0.45, 0.0, 0.075];
/// The camera's half extents: a 0.10 x 0.10 x 0.15 m box.
const CAMERA_HALF_EXTENTS_M: [f64; 3] = [0.05, 0.05, 0.075];

fn vector([x, y, z]: [f64; 3]) -> pb::Vector3 {
    pb::Vector3 { x, y, z }
}

fn world_pose(position_m: [f64; 3], [w, x, y, z]: Quat) -> pb::Pose {
    pb::Pose {
        position_m: Some(vector(position_m)),
        orientation: Some(pb::Quaternion { w, x, y, z }),
        frame: pb::Frame::World as i32,
    }
}

/// The demo's Calibrate request.
fn calibrate_request(session_id: &str, calibration: &Rigid) -> pb::CalibrateRequest {
    pb::CalibrateRequest {
        session_id: session_id.to_owned(),
        point_pairs: CALIBRATION_WORLD_M
            .iter()
            .map(|&w| pb::CalibrationPointPair {
                world_m: Some(vector(w)),
                base_m: Some(vector(calibration.base_from_world_point(w))),
                use_measured_tool_position: false,
                weight: None,
            })
            .collect(),
        ..Default::default()
    }
}

/// The demo's PlanCandidates request: every pose a hologram in the WORLD frame.
fn plan_request(
    session_id: &str,
    calibration: &Rigid,
    args: &DemoArgs,
) -> pb::PlanCandidatesRequest {
    let to_world = |p: [f64; 3], q: Quat| {
        world_pose(
            calibration.world_from_base_point(p),
            calibration.world_from_base_rotation(q),
        )
    };
    let camera = pb::Obstacle {
        id: "camera".to_owned(),
        // An axis-aligned box in the base frame is turned in the world frame.
        pose: Some(to_world(CAMERA_CENTRE_M, [1.0, 0.0, 0.0, 0.0])),
        shape: Some(pb::obstacle::Shape::Box(pb::Box {
            half_extents: Some(vector(CAMERA_HALF_EXTENTS_M)),
        })),
    };
    pb::PlanCandidatesRequest {
        session_id: session_id.to_owned(),
        start: Some(to_world(PICK_M, TOOL_DOWN)),
        goal: Some(to_world(PLACE_M, TOOL_DOWN)),
        vias: vec![
            to_world([PICK_M[0], PICK_M[1], CARRY_Z_M], TOOL_DOWN),
            to_world([PLACE_M[0], PLACE_M[1], CARRY_Z_M], TOOL_DOWN),
        ],
        scene: Some(pb::Scene {
            obstacles: vec![camera],
            ..Default::default()
        }),
        candidates: args.candidates,
        iterations: args.iterations,
        ..Default::default()
    }
}

/// Everything the demo did, for `--json`.
#[derive(Debug, Serialize)]
#[serde(rename_all = "camelCase")]
struct DemoView {
    session: SessionView,
    calibration: CalibrationView,
    plan: PlanView,
    selection: SelectionView,
    solve: SolveView,
    execution: ExecutionView,
    closed: bool,
}

impl Render for DemoView {
    fn text(&self) -> String {
        format!(
            "demo done: session {} is {}; executed {} ({}) to {:.0}%{}\n",
            self.session.session_id,
            self.session.state,
            self.selection.candidate_id,
            self.execution.status,
            self.execution.fraction * 100.0,
            if self.closed { "; session closed" } else { "" }
        )
    }
}

/// Prints a step's view as text (the JSON run prints one summary at the end).
fn step(title: &str, view: &impl Render, json: bool) {
    if !json {
        println!("== {title}");
        print!("{}", view.text());
    }
}

/// Samples of the move to the pick pose (evenly spaced along it).
const MOVE_SAMPLES: u32 = 60;

/// The tool's move from `from` to `to` (BASE frame) over the camera: straight to the carry
/// height, across to above `to`, down onto it, orientation by SLERP along the way, timed 0..1 s
/// by distance (SolveIK retimes it within the joint limits). A straight line would do from the
/// arm's start, but from the place pose (where a first demo leaves the arm) it runs through the
/// camera.
fn carry_move(
    from: &holoplan_planner::math::Pose,
    to: &holoplan_planner::math::Pose,
) -> Vec<pb::TimedPose> {
    let (a, b) = (from.translation.vector, to.translation.vector);
    let corners = [
        a,
        nalgebra::Vector3::new(a.x, a.y, CARRY_Z_M),
        nalgebra::Vector3::new(b.x, b.y, CARRY_Z_M),
        b,
    ];
    let total: f64 = corners.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    // The point at distance `d` along the corners.
    let at = |mut d: f64| {
        for w in corners.windows(2) {
            let length = (w[1] - w[0]).norm();
            if d <= length && length > 0.0 {
                return w[0].lerp(&w[1], d / length);
            }
            d -= length;
        }
        b
    };
    (0..=MOVE_SAMPLES)
        .map(|k| {
            let s = f64::from(k) / f64::from(MOVE_SAMPLES);
            let pose = holoplan_planner::math::Pose::from_parts(
                at(s * total).into(),
                from.rotation.slerp(&to.rotation, s),
            );
            pb::TimedPose {
                time_s: s,
                pose: Some(holoplan_proto::convert::pose_to_wire(
                    &pose,
                    pb::Frame::Base,
                )),
            }
        })
        .collect()
}

/// How one of the demo's two motions is named in its output and its errors.
struct Motion {
    /// The SolveIK call, as a failed call names it.
    solve_rpc: &'static str,
    /// The heading of the solve step.
    solve_title: &'static str,
    /// What is not executable when the solve refuses it.
    what: &'static str,
    /// The heading of the confirmed execution.
    execute_title: &'static str,
}

/// Step 5: the move to the pick pose.
const TO_PICK: Motion = Motion {
    solve_rpc: "SolveIK (the move to the pick pose)",
    solve_title: "solve the move to the pick pose",
    what: "the move to the pick pose",
    execute_title: "move to the pick pose",
};

/// Steps 6 and 7: the selected candidate.
const SELECTION: Motion = Motion {
    solve_rpc: "SolveIK",
    solve_title: "solve",
    what: "the selected candidate's trajectory",
    execute_title: "execute",
};

/// SolveIK of `request`, refused unless executable, then Execute of its trajectory with
/// `confirm` (both motions of the demo go through these same checks).
async fn solve_and_execute(
    client: &mut Client,
    id: &str,
    request: pb::SolveIkRequest,
    motion: &Motion,
    json: bool,
) -> anyhow::Result<(SolveView, ExecutionView)> {
    let solved = client
        .solve_ik(request)
        .await
        .with_context(failed(motion.solve_rpc))?
        .into_inner();
    let solve = SolveView::new(&solved);
    step(motion.solve_title, &solve, json);
    anyhow::ensure!(
        solve.valid && !solve.trajectory_id.is_empty(),
        "{} is not executable: {}",
        motion.what,
        solve.validation_errors.join("; ")
    );
    if !json {
        println!("== {} (confirmed)", motion.execute_title);
    }
    let execution = super::execute::run_execution(
        client,
        pb::ExecuteRequest {
            session_id: id.to_owned(),
            trajectory_id: solve.trajectory_id.clone(),
            confirm: true,
            ..Default::default()
        },
        json,
    )
    .await?;
    Ok((solve, execution))
}

/// Moves the arm from where it is to the pick pose: SolveIK of [`carry_move`], then Execute.
async fn move_to_pick(client: &mut Client, id: &str, json: bool) -> anyhow::Result<()> {
    let state = client
        .get_robot_state(pb::GetRobotStateRequest {
            session_id: id.to_owned(),
            ..Default::default()
        })
        .await
        .with_context(failed("GetRobotState"))?
        .into_inner();
    let joints = state
        .state
        .and_then(|s| s.joints)
        .context("the robot reports no joints")?
        .positions_rad;
    let model = holoplan_planner::model::RobotModel::gen3_robotiq_2f85();
    model
        .check_joints("measured joints", &joints)
        .context("the robot's joints do not fit the Gen3 model")?;
    let here = model.tool_pose(&joints);
    let [w, x, y, z] = TOOL_DOWN;
    let pick = holoplan_planner::math::Pose::from_parts(
        nalgebra::Translation3::new(PICK_M[0], PICK_M[1], PICK_M[2]),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
    );
    let request = pb::SolveIkRequest {
        session_id: id.to_owned(),
        poses: carry_move(&here, &pick),
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..Default::default()
    };
    let (_, moved) = solve_and_execute(client, id, request, &TO_PICK, json).await?;
    anyhow::ensure!(
        moved.status == pb::ExecutionStatus::ExecutionDone.as_str_name(),
        "the move to the pick pose ended {}",
        moved.status
    );
    Ok(())
}

/// Runs the demo.
pub(crate) async fn run(client: &mut Client, args: DemoArgs, json: bool) -> anyhow::Result<()> {
    let created = client
        .create_session(pb::CreateSessionRequest {
            label: "holoctl demo: pick and place".to_owned(),
            seed: Some(args.seed),
            ..Default::default()
        })
        .await
        .with_context(failed("CreateSession"))?
        .into_inner();
    let session = SessionView::new(created.session.as_ref());
    step("session", &session, json);
    let id = session.session_id.clone();

    let calibration = Rigid::demo();
    let calibrated = client
        .calibrate(calibrate_request(&id, &calibration))
        .await
        .with_context(failed("Calibrate"))?
        .into_inner();
    let calibration_view = CalibrationView::new(&calibrated);
    step(
        "calibrate (5 synthetic point pairs)",
        &calibration_view,
        json,
    );

    let planned = client
        .plan_candidates(plan_request(&id, &calibration, &args))
        .await
        .with_context(failed("PlanCandidates"))?
        .into_inner();
    let plan = PlanView::new(&planned);
    step(
        "plan around the camera (0.10 x 0.10 x 0.15 m box)",
        &plan,
        json,
    );
    let best = best_candidate(&plan.candidates)
        .context("no candidate is OK and reachable: nothing to execute")?
        .candidate_id
        .clone();

    let selected = client
        .select_path(pb::SelectPathRequest {
            session_id: id.clone(),
            candidate_id: best,
        })
        .await
        .with_context(failed("SelectPath"))?
        .into_inner();
    let selection = SelectionView::new(selected.selection.as_ref());
    step("select", &selection, json);

    move_to_pick(client, &id, json).await?;

    let request = pb::SolveIkRequest {
        session_id: id.clone(),
        time_law: pb::TimeLaw::TimeOptimal as i32,
        ..Default::default()
    };
    let (solve, execution) = solve_and_execute(client, &id, request, &SELECTION, json).await?;
    if !json {
        print!("{}", execution.text());
    }

    let info = client
        .get_session(pb::GetSessionRequest {
            session_id: id.clone(),
        })
        .await
        .with_context(failed("GetSession"))?
        .into_inner();
    let session = SessionView::new(info.session.as_ref());
    if !args.keep_session {
        client
            .close_session(pb::CloseSessionRequest { session_id: id })
            .await
            .with_context(failed("CloseSession"))?;
    }
    let summary = DemoView {
        session,
        calibration: calibration_view,
        plan,
        selection,
        solve,
        execution,
        closed: !args.keep_session,
    };
    emit(&summary, json);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn the_synthetic_calibration_is_a_quarter_turn_about_z() {
        let c = Rigid::demo();
        // x turns to y: world (1, 0, 0) lands at t + (0, 1, 0).
        assert!(close(
            &c.base_from_world_point([1.0, 0.0, 0.0]),
            &[0.30, 0.60, 0.05]
        ));
        for p in [PICK_M, PLACE_M, CAMERA_CENTRE_M] {
            assert!(close(
                &c.base_from_world_point(c.world_from_base_point(p)),
                &p
            ));
        }
    }

    #[test]
    fn world_rotations_map_back_to_the_tool_down_pose() {
        let c = Rigid::demo();
        let world = c.world_from_base_rotation(TOOL_DOWN);
        let back = quat_mul(c.rotation, world);
        assert!(close(&back, &TOOL_DOWN));
        let norm: f64 = world.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_camera_blocks_the_straight_line_from_pick_to_place() {
        // The straight segment passes through the box's footprint below its top.
        let mid = [
            0.5 * (PICK_M[0] + PLACE_M[0]),
            0.5 * (PICK_M[1] + PLACE_M[1]),
            0.5 * (PICK_M[2] + PLACE_M[2]),
        ];
        for i in 0..3 {
            assert!((mid[i] - CAMERA_CENTRE_M[i]).abs() < CAMERA_HALF_EXTENTS_M[i]);
        }
        let full: Vec<f64> = CAMERA_HALF_EXTENTS_M.iter().map(|h| 2.0 * h).collect();
        assert!(close(&full, &[0.10, 0.10, 0.15]));
    }

    #[test]
    fn the_move_to_the_pick_pose_goes_over_the_camera() {
        let pose = |[x, y, z]: [f64; 3], [w, qx, qy, qz]: Quat| {
            holoplan_planner::math::Pose::from_parts(
                nalgebra::Translation3::new(x, y, z),
                nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, qx, qy, qz)),
            )
        };
        let pick = pose(PICK_M, TOOL_DOWN);
        // From the place pose, where a first demo leaves the arm, and from above the pick.
        for from in [
            pose(PLACE_M, TOOL_DOWN),
            pose([0.58, 0.0, 0.43], [0.5, 0.5, 0.5, 0.5]),
        ] {
            let moves = carry_move(&from, &pick);
            assert_eq!(moves.len(), MOVE_SAMPLES as usize + 1);
            for pair in moves.windows(2) {
                assert!(pair[1].time_s > pair[0].time_s);
            }
            let points: Vec<[f64; 3]> = moves
                .iter()
                .map(|m| {
                    let p = m.pose.unwrap().position_m.unwrap();
                    [p.x, p.y, p.z]
                })
                .collect();
            let t = from.translation.vector;
            assert!(close(&points[0], &[t.x, t.y, t.z]));
            assert!(close(points.last().unwrap(), &PICK_M));
            // Nothing below the carry height within reach of the camera's footprint.
            for p in &points {
                let beside = (0..2)
                    .any(|i| (p[i] - CAMERA_CENTRE_M[i]).abs() > CAMERA_HALF_EXTENTS_M[i] + 0.15);
                assert!(beside || p[2] >= CARRY_Z_M - 1e-9, "{p:?}");
            }
        }
    }

    #[test]
    fn requests_are_in_the_world_frame_with_five_pairs() {
        let c = Rigid::demo();
        let args = DemoArgs {
            seed: 7,
            candidates: 4,
            iterations: 0,
            keep_session: false,
        };
        let plan = plan_request("s", &c, &args);
        assert_eq!(plan.start.unwrap().frame, pb::Frame::World as i32);
        assert_eq!(plan.vias.len(), 2);
        // The first via is straight above the pick pose.
        let via = plan.vias[0].position_m.unwrap();
        let base = c.base_from_world_point([via.x, via.y, via.z]);
        assert!(close(&base, &[PICK_M[0], PICK_M[1], CARRY_Z_M]));
        assert_eq!(plan.scene.unwrap().obstacles.len(), 1);
        let cal = calibrate_request("s", &c);
        assert_eq!(cal.point_pairs.len(), 5);
    }
}
