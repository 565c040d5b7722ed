"""FMUs packed for other robots: the panda (tip panda_hand, 7 joints) and the xarm6 (6 joints,
4 obstacles), from PyBullet's data with their meshes. Each passes fmpy's validation and
fmutool's check, and through fmpy, in both standards, gives the core's answers bit for bit
(the core loaded from the original files, through ``linkavoid-step-json``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pybullet_data
import pytest
from conftest import target_dir
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

DATA = Path(pybullet_data.getDataPath())
BIN = Path(sys.executable).parent

# name: (URDF, folder shipped in resources/, tip, obstacle capacity, joints, a start q, and
# spheres beside its links at that q)
ROBOTS = {
    "panda": (
        DATA / "franka_panda" / "panda.urdf",
        DATA / "franka_panda",
        "panda_hand",
        16,
        7,
        [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8],
        [([0.45, 0.12, 0.45], 0.05), ([0.2, -0.15, 0.6], 0.04)],
    ),
    "xarm6": (
        DATA / "xarm" / "xarm6_robot.urdf",
        DATA / "xarm",
        None,
        4,
        6,
        [0.0, -0.4, -0.6, 0.0, 0.9, 0.0],
        [([0.3, 0.1, 0.3], 0.05), ([0.15, -0.1, 0.45], 0.04)],
    ),
}
XDOT_E = [0.03, -0.02, 0.01]
STEPS = 40
H = 1e-3


@pytest.fixture(scope="module")
def packed(fmu_dir: Path, tmp_path_factory) -> dict[str, Path]:
    """Each robot's FMUs, packed from the library the session built."""
    out = {}
    for name, (urdf, folder, tip, capacity, *_) in ROBOTS.items():
        d = tmp_path_factory.mktemp(name)
        args = [str(target_dir() / "release" / "pack-fmu"), "--out", str(d)]
        args += ["--lib", str(target_dir() / "release" / "liblinkavoid_fmu.so")]
        args += ["--urdf", str(urdf), "--resources", str(folder)]
        args += ["--obstacles", str(capacity)] + (["--tip", tip] if tip else [])
        subprocess.run(args, check=True, capture_output=True)
        out[name] = d
    return out


def q_at(q0: list[float], k: int) -> list[float]:
    return [q + 2e-3 * k * (1 + i / 7) for i, q in enumerate(q0)]


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_for_another_robot_is_valid_and_equals_the_core_bit_for_bit(
    packed, core_step, robot, version
):
    urdf, _, tip, capacity, joints, q0, spheres = ROBOTS[robot]
    fmu = packed[robot] / ("linkavoid.fmu" if version == 2 else "linkavoid-fmi3.fmu")
    assert validate_fmu(str(fmu)) == []
    check = subprocess.run(
        [BIN / "fmutool", "-input", str(fmu), "-check"],
        check=False,
        capture_output=True,
        text=True,
    )
    assert check.returncode == 0, check.stdout + check.stderr

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    d = extract(str(fmu))
    cls = FMU2Slave if version == 2 else FMU3Slave
    s = cls(
        guid=md.guid,
        unzipDirectory=d,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=robot,
    )
    s.instantiate()
    got = []
    try:
        if version == 2:
            assert f"q[{joints}]" in vr and f"q[{joints + 1}]" not in vr
            assert f"obstacle[{capacity}].radius" in vr
            assert f"obstacle[{capacity + 1}].radius" not in vr
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.setInteger([vr["n_obstacles"]], [len(spheres)])
            for k, (c, r) in enumerate(spheres, start=1):
                s.setReal([vr[f"obstacle[{k}].center[{j}]"] for j in (1, 2, 3)], c)
                s.setReal([vr[f"obstacle[{k}].radius"]], [r])
            s.setReal([vr[f"xdot_e[{j}]"] for j in (1, 2, 3)], XDOT_E)
            s.exitInitializationMode()
            q_vrs = [vr[f"q[{i + 1}]"] for i in range(joints)]
            qdot_vrs = [vr[f"qdot[{i + 1}]"] for i in range(joints)]
            for k in range(STEPS):
                s.setReal(q_vrs, q_at(q0, k))
                s.doStep(k * H, H)
                got.append(
                    (s.getReal(qdot_vrs), s.getInteger([vr["n_active_points"]])[0])
                )
        else:
            dims = {v.name: [x.start for x in v.dimensions] for v in md.modelVariables}
            assert dims["q"] == [joints] and dims["obstacle_center"] == [capacity, 3]
            s.enterInitializationMode(startTime=0.0)
            s.setInt32([vr["n_obstacles"]], [len(spheres)])
            centers = [0.0] * (3 * capacity)
            radii = [0.05] * capacity
            for k, (c, r) in enumerate(spheres):
                centers[3 * k : 3 * k + 3] = c
                radii[k] = r
            s.setFloat64([vr["obstacle_center"]], centers)
            s.setFloat64([vr["obstacle_radius"]], radii)
            s.setFloat64([vr["xdot_e"]], XDOT_E)
            s.exitInitializationMode()
            for k in range(STEPS):
                s.setFloat64([vr["q"]], q_at(q0, k))
                s.doStep(k * H, H)
                got.append(
                    (
                        s.getFloat64([vr["qdot"]], joints),
                        s.getInt32([vr["n_active_points"]])[0],
                    )
                )
        s.terminate()
    finally:
        s.freeInstance()

    want = core_step(
        [
            {
                "robot": str(urdf),
                "tip": tip,
                "q": q_at(q0, k),
                "task": {"velocity": XDOT_E},
                "obstacles": [
                    {"center": c, "radius": r, "velocity": [0, 0, 0]}
                    for c, r in spheres
                ],
            }
            for k in range(STEPS)
        ]
    )
    for k, ((qdot, active), w) in enumerate(zip(got, want, strict=True)):
        assert list(qdot) == w["qdot"], f"step {k}"
        assert active == w["n_active_points"], f"step {k}"
    # The comparison covers the avoidance, not only the task.
    assert any(w["n_active_points"] > 0 for w in want)


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("version", [2, 3])
def test_an_fmu_for_another_robot_starts_from_that_robots_defaults(
    packed, robot, version
):
    """The start values are the robot's own defaults, as the service and the Python client
    give them: the numpy reference's table (`ROBOT_DEFAULTS` over `DEFAULT_PARAMS`), written
    independently of the core's `Params::for_robot`."""
    from linkavoid.reference import DEFAULT_PARAMS, ROBOT_DEFAULTS
    from linkavoid.types import Params

    fmu = packed[robot] / ("linkavoid.fmu" if version == 2 else "linkavoid-fmi3.fmu")
    starts = {v.name: v.start for v in read_model_description(str(fmu)).modelVariables}
    want = ROBOT_DEFAULTS.get(robot, Params()).merged(DEFAULT_PARAMS)
    own = ROBOT_DEFAULTS[robot]
    changed = [f for f in own.__dataclass_fields__ if getattr(own, f) is not None]
    assert changed, "the robot has defaults of its own"
    for name in changed + ["influence_distance", "stopping_distance"]:
        assert float(starts[name]) == getattr(want, name), name
