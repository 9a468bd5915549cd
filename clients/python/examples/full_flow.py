"""The whole holoplan session flow from Python: create a session, calibrate, check it, place a
camera-sized obstacle, plan around it from a pick to a place pose, select the shortest reachable
candidate, solve, execute with confirmation, close.

    pip install ./clients/python          # or the wheel python -m build makes
    python examples/full_flow.py --server 127.0.0.1:50051

Nothing is skipped: if a step fails (an RPC the server does not offer yet answers
UNIMPLEMENTED), the example says which step and code, closes the session and exits non-zero.
"""

from __future__ import annotations

import argparse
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

    # Lift straight up from the pick and lower straight onto the place (the paper's middle states).
    vias = [pose((PICK_M[0], PICK_M[1], 0.32), TOOL_DOWN), pose((PLACE_M[0], PLACE_M[1], 0.32), TOOL_DOWN)]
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

    last = None
    for progress in client.execute(session_id, solved.trajectory_id, confirm=True, approach=True):
        last = progress
    status = pb.ExecutionStatus.Name(last.status) if last else "no progress"
    print(f"executed: {status}")
    if last is None or last.status != pb.EXECUTION_DONE:
        raise SystemExit(f"full_flow: execution ended with {status}")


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
