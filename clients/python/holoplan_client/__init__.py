"""holoplan_client: a small typed client for the holoplan gRPC service.

The protobuf/gRPC stubs are generated from the repository's ``proto/`` tree with grpcio-tools
(see :mod:`holoplan_client.stubs`); nothing generated is checked in. Typical use::

    from holoplan_client import HoloplanClient, pose

    with HoloplanClient("127.0.0.1:50051") as client:
        session = client.create_session(label="demo", seed=42)
        client.calibrate(session.session_id, pairs)
        plan = client.plan(session.session_id, pose((0.45, -0.25, 0.12)), pose((0.45, 0.25, 0.12)))

Every failed call raises :class:`HoloplanError` with the gRPC code's name and the server's
message, which names the offending field (``motion_threshold_m: must be > 0``).
"""

from .client import HoloplanClient, HoloplanError, box_obstacle, pose, vector3
from .stubs import load as load_stubs

__all__ = [
    "HoloplanClient",
    "HoloplanError",
    "box_obstacle",
    "load_stubs",
    "pose",
    "vector3",
]
