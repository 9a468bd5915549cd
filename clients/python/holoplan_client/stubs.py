"""Importing (and, in a checkout, generating) the holoplan v1 stubs.

The stubs are the ``holoplan/v1/*_pb2*.py`` modules (with ``.pyi`` type stubs) that grpcio-tools
generates from ``proto/holoplan/v1/*.proto``. An installed package carries them in
``holoplan_client/gen/``: they are generated when the package is built (``setup.py``), so
neither the repository nor grpcio-tools is needed at run time. :func:`load` imports them from
``$HOLOPLAN_CLIENT_GEN`` when set, else from ``holoplan_client/gen/``, putting that directory on
``sys.path``.

Used from a checkout without installing, the stubs are generated on first use into that
directory (gitignored) from the repository's ``proto/``, which needs grpcio-tools
(``pip install ./clients/python[generate]``); run ``python -m holoplan_client.stubs [OUT_DIR]``
to generate them explicitly.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import SimpleNamespace

#: The proto files of the v1 API when this client was written. The stubs of every proto file
#: are generated and loaded (a file added to ``proto/holoplan/v1`` is picked up), so this is only
#: the set :func:`load` checks is there.
PROTO_FILES = (
    "common",
    "session",
    "scene",
    "calibration",
    "planning",
    "selection",
    "kinematics",
    "robot",
    "recording",
    "holoplan",
)

_PACKAGE_DIR = Path(__file__).resolve().parent


def proto_root() -> Path:
    """The repository's ``proto/`` directory (this package lives in ``clients/python``)."""
    return _PACKAGE_DIR.parent.parent.parent / "proto"


def gen_dir() -> Path:
    """Where the stubs are: ``$HOLOPLAN_CLIENT_GEN`` or ``holoplan_client/gen``."""
    env = os.environ.get("HOLOPLAN_CLIENT_GEN")
    return Path(env) if env else _PACKAGE_DIR / "gen"


def generate(out_dir: Path | None = None, root: Path | None = None) -> Path:
    """Runs grpcio-tools' protoc on every v1 proto file into ``out_dir``; returns it."""
    try:
        from grpc_tools import protoc  # imported here: only generation needs grpcio-tools
    except ImportError as e:
        raise RuntimeError(
            "holoplan_client: the generated stubs are missing and grpcio-tools is not installed "
            "to generate them; install the package (pip install ./clients/python) or "
            "grpcio-tools"
        ) from e

    out = Path(out_dir) if out_dir is not None else gen_dir()
    src = Path(root) if root is not None else proto_root()
    if not (src / "holoplan" / "v1" / "holoplan.proto").is_file():
        raise RuntimeError(f"holoplan_client: no holoplan/v1/holoplan.proto under {src}")
    out.mkdir(parents=True, exist_ok=True)
    files = sorted(str(p) for p in (src / "holoplan" / "v1").glob("*.proto"))
    args = ["grpc_tools.protoc", f"-I{src}", f"--python_out={out}", f"--pyi_out={out}",
            f"--grpc_python_out={out}", *files]
    code = protoc.main(args)
    if code != 0:
        raise RuntimeError(f"protoc failed with status {code}: {' '.join(args)}")
    return out


def load(directory: Path | None = None) -> SimpleNamespace:
    """Imports the stubs (generating them first if ``directory`` has none).

    Returns a namespace with ``pb`` (one attribute per message/enum of every ``*_pb2``) and
    ``grpc`` (the ``holoplan_pb2_grpc`` module with ``HoloPlanStub``).
    """
    directory = Path(directory) if directory is not None else gen_dir()
    if not (directory / "holoplan" / "v1" / "holoplan_pb2_grpc.py").exists():
        generate(directory)
    if str(directory) not in sys.path:
        sys.path.insert(0, str(directory))
    names = sorted(p.name[: -len("_pb2.py")] for p in (directory / "holoplan" / "v1").glob("*_pb2.py"))
    missing = sorted(set(PROTO_FILES) - set(names))
    if missing:
        raise RuntimeError(f"holoplan_client: no stubs of {missing} in {directory}")
    pb = SimpleNamespace()
    for name in names:
        module = importlib.import_module(f"holoplan.v1.{name}_pb2")
        for attr in dir(module):
            if not attr.startswith("_") and attr[0].isupper():
                setattr(pb, attr, getattr(module, attr))
    grpc_module = importlib.import_module("holoplan.v1.holoplan_pb2_grpc")
    return SimpleNamespace(pb=pb, grpc=grpc_module)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else None
    print(generate(target))
