"""End-to-end checks of holoplan_client against a running server.

Run as a plain script (no pytest needed): ``HOLOPLAN_SERVER=http://127.0.0.1:50051
HOLOPLAN_CLIENT_GEN=/tmp/gen python tests/test_client.py``. Prints one line per test and
``N passed, M failed``; exits non-zero when any failed (or none ran).
"""

from __future__ import annotations

import math
import os
import sys
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from holoplan_client import HoloplanClient, HoloplanError, box_obstacle, pose  # noqa: E402
from holoplan_client.client import pb  # noqa: E402

SERVER = os.environ.get("HOLOPLAN_SERVER", "http://127.0.0.1:50051")
TESTS = []


def test(fn):
    TESTS.append(fn)
    return fn


def expect_error(code: str, call, *args, **kwargs) -> HoloplanError:
    try:
        call(*args, **kwargs)
    except HoloplanError as e:
        assert e.code == code, f"expected {code}, got {e}"
        return e
    raise AssertionError(f"expected {code}, the call succeeded")


def base_from_world(w):
    """A quarter turn about z plus an offset: the synthetic calibration."""
    x, y, z = w
    return (-y + 0.3, x - 0.4, z + 0.05)


WORLD_POINTS = [(0.0, 0.0, 0.0), (0.4, 0.0, 0.1), (0.0, 0.5, 0.2), (0.3, 0.3, 0.6)]


@test
def create_get_close(client: HoloplanClient) -> None:
    s = client.create_session(label="python", seed=42)
    assert s.session_id, s
    assert s.seed == 42
    assert s.label == "python"
    assert s.state == pb.SESSION_CREATED
    assert s.handedness == pb.RIGHT_HANDED
    assert len(s.joints) == 7, s.joints
    got = client.get_session(s.session_id)
    assert got.session_id == s.session_id and got.seed == 42
    closed = client.close_session(s.session_id)
    assert closed.session_id == s.session_id
    e = expect_error("NOT_FOUND", client.get_session, s.session_id)
    assert "GetSession" in str(e)


@test
def seed_zero_is_a_seed_and_absent_is_drawn(client: HoloplanClient) -> None:
    assert client.create_session(seed=0).seed == 0
    unity = client.create_session(unity_left_handed=True)
    assert unity.handedness == pb.UNITY_LEFT_HANDED


@test
def bad_input_names_the_field(client: HoloplanClient) -> None:
    e = expect_error("INVALID_ARGUMENT", client.create_session, motion_threshold_m=-1.0)
    assert e.message == "motion_threshold_m: must be > 0", e.message
    e = expect_error("INVALID_ARGUMENT", client.create_session, label="x" * 300)
    assert e.message.startswith("label"), e.message
    e = expect_error("INVALID_ARGUMENT", client.get_session, "")
    assert e.message.startswith("session_id"), e.message


@test
def calibrate_recovers_the_transform(client: HoloplanClient) -> None:
    s = client.create_session(seed=1)
    pairs = [(w, base_from_world(w)) for w in WORLD_POINTS]
    r = client.calibrate(s.session_id, pairs, seed=9)
    assert r.calibration_version == 1
    assert r.seed == 9
    assert r.report.rms_m < 1e-9, r.report
    t = r.report.base_from_world.position_m
    assert max(abs(t.x - 0.3), abs(t.y + 0.4), abs(t.z - 0.05)) < 1e-9, t
    q = r.report.base_from_world.orientation
    h = math.sqrt(0.5)
    assert max(abs(q.w - h), abs(q.x), abs(q.y), abs(q.z - h)) < 1e-9, q
    assert len(r.report.residuals_m) == 4
    assert client.get_session(s.session_id).calibration_version == 1
    # A second fit is a new version.
    assert client.calibrate(s.session_id, pairs).calibration_version == 2


@test
def calibrate_refuses_bad_pairs(client: HoloplanClient) -> None:
    s = client.create_session()
    pairs = [(w, base_from_world(w)) for w in WORLD_POINTS]
    pairs[2] = ((0.0, float("nan"), 0.2), pairs[2][1])
    e = expect_error("INVALID_ARGUMENT", client.calibrate, s.session_id, pairs)
    assert "point_pairs[2].world_m.y" in e.message, e.message
    expect_error("NOT_FOUND", client.calibrate, "no-such-session", pairs)


@test
def scene_and_plan_around_the_camera(client: HoloplanClient) -> None:
    s = client.create_session(seed=3)
    scene = client.update_scene(s.session_id, [box_obstacle("camera", (0.45, 0.0, 0.075), (0.05, 0.05, 0.075))])
    assert scene.scene_version == 1 and scene.obstacle_count == 1, scene
    down = (0.0, 1.0, 0.0, 0.0)
    vias = [pose((0.45, -0.25, 0.32), down), pose((0.45, 0.25, 0.32), down)]
    plan = client.plan(s.session_id, pose((0.45, -0.25, 0.12), down), pose((0.45, 0.25, 0.12), down),
                       vias=vias, candidates=2, iterations=1500, seed=5)
    assert plan.seed == 5 and plan.scene_version == 1, plan.plan_id
    assert [c.index for c in plan.candidates] == [0, 1]
    ok = [c for c in plan.candidates if c.status == pb.OK]
    assert ok and all(len(c.waypoints) > 2 and c.length_m > 0.5 for c in ok), plan
    # A bad obstacle names its field.
    e = expect_error("INVALID_ARGUMENT", client.update_scene, s.session_id,
                     [box_obstacle("flat", (0.0, 0.0, 0.5), (0.1, 0.0, 0.1))])
    assert "obstacles[0].box.half_extents.y" in e.message, e.message


@test
def solve_takes_explicit_poses(client: HoloplanClient) -> None:
    s = client.create_session(seed=4)
    down = (0.0, 1.0, 0.0, 0.0)
    above_pick = pose((0.45, -0.25, 0.32), down)
    e = expect_error("INVALID_ARGUMENT", client.solve, s.session_id,
                     poses=[(0.0, above_pick), (0.0, above_pick)])
    assert e.message.startswith("poses[1].time_s"), e.message
    solved = client.solve(s.session_id, seed=11,
                          poses=[(0.0, above_pick), (1.0, pose((0.45, -0.25, 0.12), down))])
    assert solved.seed == 11 and not solved.candidate_id, solved
    # One sample per pose (the cosine law keeps the given times).
    assert len(solved.errors) == 2, solved.errors


@test
def pose_helper_builds_wire_poses(_client: HoloplanClient) -> None:
    p = pose((1.0, 2.0, 3.0), (0.0, 1.0, 0.0, 0.0), frame="world")
    assert p.frame == pb.WORLD and p.position_m.z == 3.0 and p.orientation.x == 1.0
    assert not pose((0.0, 0.0, 0.0)).HasField("orientation")
    try:
        pose((0.0, 0.0, 0.0), frame="tool")
    except ValueError:
        pass
    else:
        raise AssertionError("an unknown frame is refused")


def main() -> int:
    passed = failed = 0
    with HoloplanClient(SERVER) as client:
        for fn in TESTS:
            try:
                fn(client)
            except Exception:  # report every failure, then go on
                failed += 1
                print(f"FAIL {fn.__name__}")
                traceback.print_exc()
            else:
                passed += 1
                print(f"ok   {fn.__name__}")
    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 and passed > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
