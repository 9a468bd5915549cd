"""Build hooks of holoplan-client: the protobuf/gRPC stubs (with .pyi type stubs) are generated
from the v1 proto files by grpcio-tools while the package is built, into
``holoplan_client/gen/`` of the built tree, so an installed package needs neither the
repository nor grpcio-tools.

The proto files are found in ``proto/`` beside this file (an sdist, which copies them there) or
in the repository's ``proto/`` two levels up (a checkout: ``pip install ./clients/python``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

HERE = Path(__file__).resolve().parent
PROTO_SUBDIR = Path("holoplan") / "v1"


def proto_root() -> Path:
    """The directory holding ``holoplan/v1/*.proto``: the sdist's copy, else the checkout's."""
    for root in (HERE / "proto", HERE.parent.parent / "proto"):
        if (root / PROTO_SUBDIR / "holoplan.proto").is_file():
            return root
    raise SystemExit(
        "holoplan-client: no proto/holoplan/v1/holoplan.proto beside setup.py or in the "
        "repository two levels up; build from a holoplan checkout or its sdist"
    )


def generate(out: Path) -> None:
    """Runs grpcio-tools' protoc on every v1 proto file into ``out`` (.py, _grpc.py, .pyi)."""
    from grpc_tools import protoc  # a build requirement (pyproject.toml), never a runtime one

    root = proto_root()
    files = sorted(str(p) for p in (root / PROTO_SUBDIR).glob("*.proto"))
    out.mkdir(parents=True, exist_ok=True)
    args = [
        "grpc_tools.protoc",
        f"-I{root}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        f"--grpc_python_out={out}",
        *files,
    ]
    code = protoc.main(args)
    if code != 0:
        raise SystemExit(f"holoplan-client: protoc failed with status {code}: {' '.join(args)}")
    # Regular packages, so that tools which do not follow namespace packages find the stubs.
    for package in (out / "holoplan", out / PROTO_SUBDIR):
        (package / "__init__.py").touch()


class BuildPyWithStubs(build_py):
    """build_py that also generates the stubs into the built package."""

    def run(self) -> None:
        super().run()
        generate(Path(self.build_lib) / "holoplan_client" / "gen")


class SdistWithProtos(sdist):
    """sdist that carries the proto files, so a wheel builds from it alone."""

    def make_release_tree(self, base_dir: str, files: list[str]) -> None:
        super().make_release_tree(base_dir, files)
        source = proto_root() / PROTO_SUBDIR
        target = Path(base_dir) / "proto" / PROTO_SUBDIR
        target.mkdir(parents=True, exist_ok=True)
        for proto in sorted(source.glob("*.proto")):
            shutil.copy2(proto, target / proto.name)


setup(cmdclass={"build_py": BuildPyWithStubs, "sdist": SdistWithProtos})
