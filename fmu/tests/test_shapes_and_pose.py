"""Obstacles of every primitive shape and the pose task through both FMUs, bit for bit.

A box, a capsule and a cylinder (shape codes 1-3, with their sizes and a rotation vector) and
a sphere sit around the iiwa; the task is a goal pose (task_mode 2) on a row mask, then a twist
(task_mode 1). ``fmpy.simulate_fmu`` runs each FMU in process and its ``qdot`` equals the core's
(``linkavoid-step-json``) bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu

Q0 = [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]
CAPACITY = 16
# (shape, centre, radius, half extents, half length, rotation vector), world frame.
OBSTACLES = [
    (1, (0.35, 0.2, 0.75), 0.05, (0.04, 0.06, 0.03), 0.05, (0.3, 0.0, 0.5)),
    (2, (0.55, -0.15, 0.45), 0.03, (0.05, 0.05, 0.05), 0.06, (0.0, 1.2, 0.0)),
    (3, (0.2, -0.3, 0.9), 0.04, (0.05, 0.05, 0.05), 0.05, (0.7, 0.0, 0.0)),
    (0, (0.6, 0.25, 0.6), 0.06, (0.05, 0.05, 0.05), 0.05, (0.0, 0.0, 0.0)),
]
TASKS = [
    {
        "task_mode": 2,
        "goal": [0.45, 0.1, 0.6],
        "goal_rotation": [0.0, 3.0, 0.0],
        "task_rows": [True, True, True, False, True, True],
    },
    {
        "task_mode": 1,
        "xdot_e": [0.05, 0.0, -0.02],
        "omega_e": [0.0, 0.1, 0.2],
        "task_rows": [True] * 6,
    },
]


def fmi2_start(task: dict) -> dict:
    start: dict = {"n_obstacles": len(OBSTACLES)}
    start |= {f"q[{i + 1}]": q for i, q in enumerate(Q0)}
    for k, (shape, c, r, e, h, a) in enumerate(OBSTACLES):
        o = f"obstacle[{k + 1}]"
        start |= {f"{o}.shape": shape, f"{o}.radius": r, f"{o}.half_length": h}
        for j in range(3):
            start |= {f"{o}.center[{j + 1}]": c[j], f"{o}.half_extents[{j + 1}]": e[j]}
            start[f"{o}.rotation[{j + 1}]"] = a[j]
    for name, value in task.items():
        if isinstance(value, list):
            start |= {f"{name}[{i + 1}]": v for i, v in enumerate(value)}
        else:
            start[name] = value
    return start


def fmi3_start(task: dict) -> dict:
    def table(values: list, width: int, fill) -> list:
        out = [fill] * (CAPACITY * width)
        for k, v in enumerate(values):
            out[k * width : (k + 1) * width] = list(v) if width > 1 else [v]
        return out

    shapes, centres, radii, extents, lengths, rotations = zip(*OBSTACLES, strict=True)
    start: dict = {"n_obstacles": len(OBSTACLES), "q": Q0}
    start |= {
        "obstacle_shape": table(list(shapes), 1, 0),
        "obstacle_center": table(list(centres), 3, 0.0),
        "obstacle_radius": table(list(radii), 1, 0.05),
        "obstacle_half_extents": table(list(extents), 3, 0.05),
        "obstacle_half_length": table(list(lengths), 1, 0.05),
        "obstacle_rotation": table(list(rotations), 3, 0.0),
    }
    return start | task


def oracle_input(task: dict) -> dict:
    return {
        "q": Q0,
        "task": task,
        "obstacles": [
            {
                "shape": shape,
                "center": list(c),
                "radius": r,
                "half_extents": list(e),
                "half_length": h,
                "rotation": list(a),
            }
            for shape, c, r, e, h, a in OBSTACLES
        ],
    }


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("task", TASKS, ids=["goal pose", "twist"])
def test_shapes_and_pose_task_equal_the_core_bit_for_bit(
    fmu2, fmu3, core_step, version, task
):
    fmu = {2: fmu2, 3: fmu3}[version]
    if version == 2:
        start = fmi2_start(task)
        outs = [f"qdot[{i + 1}]" for i in range(7)] + ["n_active_points", "status"]
    else:
        start = fmi3_start(task)
        outs = ["qdot", "n_active_points", "status"]
    result = simulate_fmu(
        str(fmu), start_values=start, stop_time=0.01, output_interval=0.005, output=outs
    )
    if version == 2:
        qdot = [[float(row[f"qdot[{i + 1}]"]) for i in range(7)] for row in result]
    else:
        qdot = [[float(x) for x in row["qdot"]] for row in result]
    want = core_step([oracle_input(task)])[0]
    assert "error" not in want, want
    assert qdot == [want["qdot"]] * len(qdot)
    # The shapes were seen: at least one of them is within the influence distance.
    assert want["n_active_points"] > 0
    assert int(result[-1]["n_active_points"]) == want["n_active_points"]
    assert np.linalg.norm(want["qdot"]) > 0
