"""The whole holoplan session flow from Python: create a session, calibrate, check it, place a
camera-sized obstacle, move the arm to the pick pose, plan around the camera from the pick to a
place pose, select the shortest reachable candidate, solve, execute with confirmation, close.

    pip install ./clients/python          # or the wheel python -m build makes
    python examples/full_flow.py --server 127.0.0.1:50051

Nothing is skipped: if a step fails (an RPC the server does not offer yet answers
UNIMPLEMENTED), the example says which step and code, closes the session and exits non-zero.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

try:
    import holoplan_client  # noqa: F401  (the installed package: pip install ./clients/python)
except ImportError:
    # Run from a checkout without installing: the package beside this example.
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from holoplan_client import HoloplanClient, HoloplanError, box_obstacle, pose  # noqa: E402
from holoplan_client.client import pb  # noqa: E402

TOOL_DOWN = (0.0, 1.0, 0.0, 0.0)  # 180 degrees about x: the gripper points at the table
PICK_M = (0.45, -0.25, 0.12)
PLACE_M = (0.45, 0.25, 0.12)
CARRY_Z_M = 0.32  # the height the tool crosses the camera at
MOVE_SAMPLES = 20  # per leg of a move

# The kinematic chain of the server's default model (Kinova Gen3 7-DOF with a Robotiq 2F-85,
# from its URDF): each joint's origin (xyz metres, rpy radians) in its parent link and whether it
# turns (about its z axis). Only for the arm's tool pose at its measured joints, which
# GetRobotState does not report (yet): holoctl demo computes it the same way.
GEN3_ROBOTIQ_CHAIN = (
    ((0.0, 0.0, 0.15643), (3.1416, 0.0, 0.0), True),
    ((0.0, 0.005375, -0.12838), (1.5708, 0.0, 0.0), True),
    ((0.0, -0.21038, -0.006375), (-1.5708, 0.0, 0.0), True),
    ((0.0, 0.006375, -0.21038), (1.5708, 0.0, 0.0), True),
    ((0.0, -0.20843, -0.006375), (-1.5708, 0.0, 0.0), True),
    ((0.0, 0.00017505, -0.10593), (1.5708, 0.0, 0.0), True),
    ((0.0, -0.10593, -0.00017505), (-1.5708, 0.0, 0.0), True),
    ((0.0, 0.0, -0.061525), (math.pi, 0.0, 0.0), False),  # end_effector_link
    ((0.0, 0.0, 0.120), (0.0, 0.0, 0.0), False),  # tool_frame: 0.120 m past it
)


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def rotate(q, v):
    _, x, y, z = quat_mul(quat_mul(q, (0.0, *v)), (q[0], -q[1], -q[2], -q[3]))
    return (x, y, z)


def about(axis, angle):
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s)


def tool_pose(joints_rad):
    """The tool frame's pose (position, quaternion) at ``joints_rad``, BASE frame."""
    position, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    joints = iter(joints_rad)
    for xyz, (roll, pitch, yaw), turns in GEN3_ROBOTIQ_CHAIN:
        position = tuple(p + d for p, d in zip(position, rotate(q, xyz)))
        q = quat_mul(q, quat_mul(quat_mul(about((0, 0, 1), yaw), about((0, 1, 0), pitch)),
                                 about((1, 0, 0), roll)))
        if turns:
            q = quat_mul(q, about((0, 0, 1), next(joints)))
    return position, q


def slerp(a, b, s):
    dot = sum(x * y for x, y in zip(a, b))
    if dot < 0:  # the shorter way round
        b, dot = tuple(-x for x in b), -dot
    if dot > 0.9995:
        mixed = tuple(x + s * (y - x) for x, y in zip(a, b))
    else:
        theta = math.acos(dot)
        wa, wb = math.sin((1 - s) * theta) / math.sin(theta), math.sin(s * theta) / math.sin(theta)
        mixed = tuple(wa * x + wb * y for x, y in zip(a, b))
    norm = math.sqrt(sum(x * x for x in mixed))
    return tuple(x / norm for x in mixed)


def execute(client: HoloplanClient, session_id: str, trajectory_id: str, what: str) -> None:
    """Executes a trajectory (confirmed) to its end; exits unless it ended DONE."""
    last = None
    for progress in client.execute(session_id, trajectory_id, confirm=True, approach=True):
        last = progress
    status = pb.ExecutionStatus.Name(last.status) if last else "no progress"
    print(f"executed {what}: {status}")
    if last is None or last.status != pb.EXECUTION_DONE:
        raise SystemExit(f"full_flow: {what} ended with {status}")


def move_to(client: HoloplanClient, session_id: str, goal_m, goal_q) -> None:
    """Moves the tool from where the arm is to ``goal`` over the camera: straight to the carry
    height, across to above the goal, down onto it (orientation by SLERP along the way), so a
    second run, which starts at the place pose, clears the camera too. SolveIK of the explicit
    poses from the measured joints, then Execute."""
    joints = client.robot_state(session_id).joints.positions_rad
    here_m, here_q = tool_pose(joints)
    corners = [here_m, (here_m[0], here_m[1], CARRY_Z_M), (goal_m[0], goal_m[1], CARRY_Z_M), goal_m]
    legs = list(zip(corners, corners[1:]))
    lengths = [math.dist(a, b) for a, b in legs]
    total = sum(lengths) or 1.0
    poses, done = [], 0.0
    for (a, b), length in zip(legs, lengths):
        for k in range(MOVE_SAMPLES):
            s = k / MOVE_SAMPLES
            t = (done + s * length) / total
            poses.append((t, pose(tuple(x + s * (y - x) for x, y in zip(a, b)), slerp(here_q, goal_q, t))))
        done += length
    poses.append((1.0, pose(goal_m, goal_q)))
    # Legs of zero length (already at the carry height) would repeat a time: keep the first.
    poses = [p for i, p in enumerate(poses) if i == 0 or p[0] > poses[i - 1][0]]
    solved = client.solve(session_id, poses=poses, time_optimal=True)
    print(f"solved the move to the pick pose: valid {solved.valid}, {solved.duration_s:.2f} s")
    if not solved.valid or not solved.trajectory_id:
        raise SystemExit(f"full_flow: the move is not executable: {list(solved.validation_errors)}")
    execute(client, session_id, solved.trajectory_id, "the move to the pick pose")


def base_from_world(w):
    """The synthetic calibration: a quarter turn about z plus an offset."""
    x, y, z = w
    return (-y + 0.3, x - 0.4, z + 0.05)


def run(client: HoloplanClient, session_id: str) -> None:
    world = [(0.0, 0.0, 0.0), (0.4, 0.0, 0.1), (0.0, 0.5, 0.2), (0.3, 0.3, 0.6), (-0.2, 0.4, 0.4)]
    cal = client.calibrate(session_id, [(w, base_from_world(w)) for w in world])
    print(f"calibrated: version {cal.calibration_version}, rms {cal.report.rms_m:.2e} m")
    info = client.get_session(session_id)
    print(f"session state {pb.SessionState.Name(info.state)}, calibration v{info.calibration_version}")

    # A 0.10 x 0.10 x 0.15 m camera standing between the pick and the place.
    scene = client.update_scene(session_id, [box_obstacle("camera", (0.45, 0.0, 0.075), (0.05, 0.05, 0.075))])
    print(f"scene v{scene.scene_version}: {scene.obstacle_count} obstacle")

    # The plan starts at the pick pose, so the arm goes there first (the selected path is
    # solved from the measured joints, and Execute refuses a trajectory that starts far away).
    move_to(client, session_id, PICK_M, TOOL_DOWN)

    # Lift straight up from the pick and lower straight onto the place (the paper's middle states).
    vias = [pose((PICK_M[0], PICK_M[1], CARRY_Z_M), TOOL_DOWN), pose((PLACE_M[0], PLACE_M[1], CARRY_Z_M), TOOL_DOWN)]
    plan = client.plan(session_id, pose(PICK_M, TOOL_DOWN), pose(PLACE_M, TOOL_DOWN), vias=vias, candidates=4)
    for c in plan.candidates:
        print(f"  candidate {c.index} {c.candidate_id}: {pb.CandidateStatus.Name(c.status)}, "
              f"{c.length_m:.3f} m, ik {c.reachability.ik_reachable}, arm clear {c.reachability.arm_clear}")
    usable = [c for c in plan.candidates
              if c.status == pb.OK and c.reachability.ik_reachable and c.reachability.arm_clear]
    if not usable:
        raise SystemExit("full_flow: no candidate is OK and reachable")
    best = min(usable, key=lambda c: (c.length_m, c.index))

    selection = client.select(session_id, best.candidate_id)
    print(f"selected {selection.candidate_id}")
    # Time-optimal: the cosine law over this path exceeds the Gen3's acceleration limits.
    solved = client.solve(session_id, time_optimal=True)
    print(f"solved: trajectory {solved.trajectory_id!r}, valid {solved.valid}, {solved.duration_s:.2f} s")
    if not solved.valid or not solved.trajectory_id:
        raise SystemExit(f"full_flow: trajectory not executable: {list(solved.validation_errors)}")

    execute(client, session_id, solved.trajectory_id, f"candidate {selection.candidate_id}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="127.0.0.1:50051")
    args = parser.parse_args()
    with HoloplanClient(args.server) as client:
        try:
            session = client.create_session(label="python full flow", seed=7)
        except HoloplanError as e:
            print(f"full_flow: {e}", file=sys.stderr)
            return 1
        print(f"session {session.session_id} (seed {session.seed})")
        try:
            run(client, session.session_id)
        except HoloplanError as e:
            print(f"full_flow: {e}", file=sys.stderr)
            return 1
        finally:
            try:
                client.close_session(session.session_id)
                print("session closed")
            except HoloplanError as e:
                print(f"full_flow: {e}", file=sys.stderr)
    print("full flow done")
    return 0


if __name__ == "__main__":
    sys.exit(main())
