"""Fixtures of the FMU tests: the packed FMUs, the core's own answer, log capture.

The session packs both FMUs once with the project's pack command (cargo is a no-op when
nothing changed), into ``$CARGO_TARGET_DIR/fmu`` (default ``<repo>/target/fmu``), release
profile, so that CI builds once. Set ``LINKAVOID_FMU_DIR`` to test FMUs packed elsewhere.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
URDF = REPO / "urdf" / "iiwa14.urdf"
N_JOINTS = 7
MAX_OBSTACLES = 16


def target_dir() -> Path:
    return Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))


def _cargo(*args: str) -> None:
    subprocess.run(["cargo", *args], cwd=REPO, check=True)


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    given = os.environ.get("LINKAVOID_FMU_DIR")
    if given:
        return Path(given)
    out = target_dir() / "fmu"
    _cargo("build", "--release", "--quiet", "-p", "linkavoid-fmu", "--bins")
    _cargo(
        "run", "--release", "--quiet", "-p", "linkavoid-fmu", "--bin", "pack-fmu",
        "--", "--out", str(out),
    )  # fmt: skip
    return out


@pytest.fixture(scope="session")
def fmu2(fmu_dir: Path) -> Path:
    return fmu_dir / "linkavoid.fmu"


@pytest.fixture(scope="session")
def fmu3(fmu_dir: Path) -> Path:
    return fmu_dir / "linkavoid-fmi3.fmu"


@pytest.fixture(scope="session")
def unzipped(fmu2: Path, fmu3: Path):
    """Extracted FMUs, by FMI version."""
    from fmpy import extract

    dirs = {2: extract(str(fmu2)), 3: extract(str(fmu3))}
    yield dirs
    for d in dirs.values():
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="session")
def core_step(fmu_dir: Path):
    """The core's answer for a list of step inputs, from ``linkavoid-step-json`` (the core
    called directly, no FMI in between); floats arrive exactly (shortest round-trip form)."""
    exe = target_dir() / "release" / "linkavoid-step-json"
    if not exe.exists():
        _cargo("build", "--release", "--quiet", "-p", "linkavoid-fmu", "--bins")

    def run(inputs: list[dict]) -> list[dict]:
        for i in inputs:
            i.setdefault("robot", str(URDF))
        done = subprocess.run(
            [str(exe)],
            input=json.dumps(inputs),
            capture_output=True,
            text=True,
            check=True,
        )
        return json.loads(done.stdout)

    return run


@pytest.fixture
def tmp(tmp_path: Path) -> Path:
    return tmp_path


def fresh_copy(unzip_dir: str) -> str:
    """A private copy of an extracted FMU (for tests that change its resources)."""
    d = tempfile.mkdtemp()
    shutil.copytree(unzip_dir, d, dirs_exist_ok=True)
    return d
