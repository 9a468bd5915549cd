"""A typed wrapper over the generated holoplan stub.

Each method is one RPC with keyword arguments for the optional fields; absent optionals stay
absent on the wire (so the server applies its defaults and, for seeds, derives and echoes one).
Answers are the generated protobuf messages. A failed call raises :class:`HoloplanError`.
"""

from __future__ import annotations

from typing import Any, Iterator, Optional, Sequence, Tuple

import grpc

from .stubs import load

Vec3 = Tuple[float, float, float]
Quat = Tuple[float, float, float, float]
"""A Hamilton quaternion (w, x, y, z)."""

_STUBS = load()
pb = _STUBS.pb


class HoloplanError(Exception):
    """A failed RPC: ``code`` is the gRPC code's name (``"INVALID_ARGUMENT"``), ``message`` the
    server's message, which names the field by its proto path."""

    def __init__(self, rpc: str, code: str, message: str) -> None:
        super().__init__(f"{rpc} failed: {code}: {message}")
        self.rpc = rpc
        self.code = code
        self.message = message


def vector3(v: Vec3) -> Any:
    """A ``Vector3`` from ``(x, y, z)``, metres."""
    x, y, z = v
    return pb.Vector3(x=x, y=y, z=z)


def pose(position_m: Vec3, orientation: Optional[Quat] = None, frame: str = "base") -> Any:
    """A ``Pose``; ``frame`` is ``"base"`` (robot base) or ``"world"`` (headset, needs a
    calibration); an absent orientation is the identity."""
    frames = {"base": pb.BASE, "world": pb.WORLD}
    if frame not in frames:
        raise ValueError(f"frame {frame!r}: expected 'base' or 'world'")
    message = pb.Pose(position_m=vector3(position_m), frame=frames[frame])
    if orientation is not None:
        w, x, y, z = orientation
        message.orientation.CopyFrom(pb.Quaternion(w=w, x=x, y=y, z=z))
    return message


def box_obstacle(obstacle_id: str, centre_m: Vec3, half_extents_m: Vec3,
                 orientation: Optional[Quat] = None, frame: str = "base") -> Any:
    """A box ``Obstacle`` (given by half extents, as on the wire)."""
    return pb.Obstacle(
        id=obstacle_id,
        pose=pose(centre_m, orientation, frame),
        box=pb.Box(half_extents=vector3(half_extents_m)),
    )


def _target(server: str) -> str:
    """grpcio wants ``host:port``; accept ``http://host:port`` too (as holoctl does)."""
    for prefix in ("http://", "grpc://"):
        if server.startswith(prefix):
            return server[len(prefix):].rstrip("/")
    return server


class HoloplanClient:
    """A connection to a holoplan server (plaintext HTTP/2 gRPC)."""

    def __init__(self, server: str = "127.0.0.1:50051", *, timeout_s: float = 60.0) -> None:
        self._channel = grpc.insecure_channel(_target(server))
        self._stub = _STUBS.grpc.HoloPlanStub(self._channel)
        self.timeout_s = timeout_s

    def close(self) -> None:
        """Closes the channel."""
        self._channel.close()

    def __enter__(self) -> "HoloplanClient":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _call(self, rpc: str, request: Any) -> Any:
        try:
            return getattr(self._stub, rpc)(request, timeout=self.timeout_s)
        except grpc.RpcError as e:  # a grpc.Call: it has code() and details()
            raise HoloplanError(rpc, e.code().name, e.details() or "") from None

    def _stream(self, rpc: str, request: Any) -> Iterator[Any]:
        try:
            yield from getattr(self._stub, rpc)(request, timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise HoloplanError(rpc, e.code().name, e.details() or "") from None

    # Sessions

    def create_session(self, *, label: str = "", seed: Optional[int] = None,
                       unity_left_handed: bool = False,
                       motion_threshold_m: Optional[float] = None) -> Any:
        """Opens a session; returns its ``SessionInfo``."""
        request = pb.CreateSessionRequest(
            label=label,
            handedness=pb.UNITY_LEFT_HANDED if unity_left_handed else pb.RIGHT_HANDED,
        )
        if seed is not None:
            request.seed = seed
        if motion_threshold_m is not None:
            request.motion_threshold_m = motion_threshold_m
        return self._call("CreateSession", request).session

    def get_session(self, session_id: str) -> Any:
        """The session's ``SessionInfo``."""
        return self._call("GetSession", pb.GetSessionRequest(session_id=session_id)).session

    def close_session(self, session_id: str) -> Any:
        """Closes the session; returns its last ``SessionInfo``."""
        return self._call("CloseSession", pb.CloseSessionRequest(session_id=session_id)).session

    # Calibration

    def calibrate(self, session_id: str, pairs: Sequence[Tuple[Vec3, Vec3]], *,
                  seed: Optional[int] = None, outlier_threshold_m: Optional[float] = None,
                  max_rms_m: Optional[float] = None) -> Any:
        """Fits base_from_world from ``(world_m, base_m)`` point pairs; returns the
        ``CalibrateResponse``."""
        request = pb.CalibrateRequest(
            session_id=session_id,
            point_pairs=[
                pb.CalibrationPointPair(world_m=vector3(w), base_m=vector3(b)) for w, b in pairs
            ],
        )
        if seed is not None:
            request.seed = seed
        if outlier_threshold_m is not None:
            request.outlier_threshold_m = outlier_threshold_m
        if max_rms_m is not None:
            request.max_rms_m = max_rms_m
        return self._call("Calibrate", request)

    # Planning and selection

    def update_scene(self, session_id: str, obstacles: Sequence[Any] = (),
                     protection_zones: Sequence[Any] = (),
                     margin_m: Optional[float] = None) -> Any:
        """Replaces the session's scene; returns the ``UpdateSceneResponse``."""
        scene = pb.Scene(obstacles=list(obstacles), protection_zones=list(protection_zones))
        if margin_m is not None:
            scene.margin_m = margin_m
        return self._call("UpdateScene", pb.UpdateSceneRequest(session_id=session_id, scene=scene))

    def plan(self, session_id: str, start: Any, goal: Any, *, vias: Sequence[Any] = (),
             candidates: int = 0, iterations: int = 0, seed: Optional[int] = None) -> Any:
        """Plans candidates in the session's scene; returns the ``PlanCandidatesResponse``."""
        request = pb.PlanCandidatesRequest(
            session_id=session_id, start=start, goal=goal, vias=list(vias),
            candidates=candidates, iterations=iterations,
        )
        if seed is not None:
            request.seed = seed
        return self._call("PlanCandidates", request)

    def select(self, session_id: str, candidate_id: str) -> Any:
        """Selects a candidate; returns the ``Selection``."""
        request = pb.SelectPathRequest(session_id=session_id, candidate_id=candidate_id)
        return self._call("SelectPath", request).selection

    # Kinematics and execution

    def solve(self, session_id: str, *, poses: Sequence[Tuple[float, Any]] = (),
              seed: Optional[int] = None, time_optimal: bool = False) -> Any:
        """Solves the selected candidate, or the explicit tool ``poses`` (``(time_s, Pose)``
        pairs) when given, from the measured joints (with the paper's cosine time law, or the
        fastest within the joint limits when ``time_optimal``); returns the
        ``SolveIKResponse``."""
        request = pb.SolveIKRequest(
            session_id=session_id,
            poses=[pb.TimedPose(time_s=t, pose=p) for t, p in poses],
        )
        if seed is not None:
            request.seed = seed
        if time_optimal:
            request.time_law = pb.TIME_OPTIMAL
        return self._call("SolveIK", request)

    def execute(self, session_id: str, trajectory_id: str, *, confirm: bool,
                approach: bool = False) -> Iterator[Any]:
        """Executes a trajectory; yields ``ExecuteProgress`` messages until it ends."""
        request = pb.ExecuteRequest(session_id=session_id, trajectory_id=trajectory_id,
                                    confirm=confirm, approach=approach)
        return self._stream("Execute", request)

    def stop(self, session_id: str = "") -> bool:
        """Stops the robot; returns whether it was moving."""
        return self._call("Stop", pb.StopRequest(session_id=session_id)).was_moving

    def robot_state(self, session_id: str = "") -> Any:
        """The robot's ``RobotState``."""
        return self._call("GetRobotState", pb.GetRobotStateRequest(session_id=session_id)).state
