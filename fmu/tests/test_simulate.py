"""`fmpy simulate` runs both FMUs from an input file, and their outputs equal the core's
answer (``linkavoid-step-json``, the core called without FMI) for the same inputs.

In co-simulation the outputs read at t[k+1] come from the inputs set at t[k] (doStep computes,
Get only reads), and the inputs recorded at t[k+1] are the values last set, those of t[k]:
so each output row pairs the inputs used with the answer given, whatever fmpy's input
interpolation did. FMI 2 results are written with ``str`` (shortest round-trip form), so the
comparison is bit for bit; fmpy writes FMI 3 arrays with ``%.16g`` (16 significant digits,
one short of exact), so that comparison is to 1e-12, and the in-process ``simulate_fmu`` result
of FMI 3 is compared bit for bit.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

BIN = Path(sys.executable).parent
Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
QDOT_IN = np.array([0.3, -0.2, 0.25, 0.3, -0.3, 0.2, 0.1])
TIMES = np.linspace(0.0, 0.5, 11)
# Two spheres beside the forearm and the wrist of the iiwa in Q0 (world frame, m).
OBSTACLES = [
    ((0.35, 0.18, 0.75), 0.06, (0.0, -0.1, 0.0)),
    ((0.55, -0.15, 0.45), 0.05, (0, 0, 0)),
]
XDOT_E = (0.05, 0.02, -0.03)


def scalar_columns() -> tuple[list[str], list[list[float]]]:
    """The FMI 2 input file: one column per scalar."""
    names = [f"q[{i + 1}]" for i in range(7)] + [f"xdot_e[{i + 1}]" for i in range(3)]
    names.append("n_obstacles")
    for k, _ in enumerate(OBSTACLES):
        names += [f"obstacle[{k + 1}].center[{j + 1}]" for j in range(3)]
        names += [f"obstacle[{k + 1}].radius"]
        names += [f"obstacle[{k + 1}].velocity[{j + 1}]" for j in range(3)]
    rows = []
    for t in TIMES:
        row = [*(Q0 + QDOT_IN * t), *XDOT_E, len(OBSTACLES)]
        for c, r, v in OBSTACLES:
            row += [*c, r, *v]
        rows.append(row)
    return names, rows


def oracle_inputs(q_rows, obstacles=OBSTACLES, xdot_e=XDOT_E) -> list[dict]:
    return [
        {
            "q": [float(x) for x in q],
            "task": {"velocity": list(xdot_e)},
            "obstacles": [
                {"center": list(c), "radius": r, "velocity": list(v)}
                for c, r, v in obstacles
            ],
        }
        for q in q_rows
    ]


def run_cli(
    fmu: Path, input_csv: Path, out_csv: Path, outputs: list[str], extra=()
) -> list[dict]:
    cmd = [
        BIN / "fmpy",
        "simulate",
        str(fmu),
        "--validate",
        "--input-file",
        str(input_csv),
    ]
    cmd += list(extra)
    cmd += [
        "--output-file",
        str(out_csv),
        "--output-interval",
        "0.05",
        "--stop-time",
        "0.5",
    ]
    cmd += ["--output-variables", *outputs]
    done = subprocess.run(cmd, check=False, capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    with open(out_csv) as f:
        return list(csv.DictReader(f))


def test_fmi2_simulate_cli_equals_the_core_bit_for_bit(fmu2, core_step, tmp):
    names, rows = scalar_columns()
    with open(tmp / "in.csv", "w") as f:
        f.write(",".join(["time", *names]) + "\n")
        f.writelines(
            ",".join(repr(float(x)) for x in [t, *row]) + "\n"
            for t, row in zip(TIMES, rows)
        )
    q_names = [f"q[{i + 1}]" for i in range(7)]
    qdot_names = [f"qdot[{i + 1}]" for i in range(7)]
    scalars = [
        "min_distance",
        "task_residual",
        "velocity_scale",
        "status",
        "n_active_points",
    ]
    out = run_cli(fmu2, tmp / "in.csv", tmp / "out.csv", q_names + qdot_names + scalars)
    assert len(out) == 11
    q_rows = [[float(r[n]) for n in q_names] for r in out]
    # The inputs really changed over the run (rows are not all the first one).
    assert q_rows[-1] != q_rows[0]
    want = core_step(oracle_inputs(q_rows))
    for r, w in zip(out, want):
        assert [float(r[n]) for n in qdot_names] == w["qdot"]
        assert float(r["min_distance"]) == w["min_distance"]
        assert float(r["task_residual"]) == w["task_residual"]
        assert float(r["velocity_scale"]) == w["velocity_scale"]
        assert int(r["status"]) == w["status"]
        assert int(r["n_active_points"]) == w["n_active_points"]
    # The scenario exercises the avoidance, not the task alone.
    assert any(w["n_active_points"] > 0 for w in want)


def join(values) -> str:
    return " ".join(repr(float(x)) for x in values)


def test_fmi3_simulate_cli_equals_the_core(fmu3, core_step, tmp):
    # fmpy stacks all continuous array inputs of a file into one table, so they must share a
    # shape: q varies in the file, the task and the obstacles come as start values.
    with open(tmp / "in.csv", "w") as f:
        f.write("time,q\n")
        f.writelines(f"{float(t)!r},{join(Q0 + QDOT_IN * t)}\n" for t in TIMES)
    centers, radii, vel = np.zeros((16, 3)), np.full(16, 0.05), np.zeros((16, 3))
    for k, (c, r, v) in enumerate(OBSTACLES):
        centers[k], radii[k], vel[k] = c, r, v
    start = {"xdot_e": join(XDOT_E), "n_obstacles": str(len(OBSTACLES))}
    start |= {
        "obstacle_center": join(centers.flatten()),
        "obstacle_radius": join(radii),
    }
    start |= {"obstacle_velocity": join(vel.flatten())}
    extra = ["--start-values", *[x for kv in start.items() for x in kv]]
    outputs = ["q", "qdot", "min_distance", "status", "n_active_points"]
    out = run_cli(fmu3, tmp / "in.csv", tmp / "out.csv", outputs, extra)
    assert len(out) == 11
    q_rows = [[float(x) for x in r["q"].split()] for r in out]
    assert q_rows[-1] != q_rows[0]
    want = core_step(oracle_inputs(q_rows))
    for r, w in zip(out, want):
        # 1e-12: the CSV's q and qdot carry 16 significant digits (fmpy's %.16g for arrays).
        np.testing.assert_allclose(
            [float(x) for x in r["qdot"].split()], w["qdot"], atol=1e-12
        )
        assert float(r["min_distance"]) == pytest.approx(w["min_distance"], abs=1e-12)
        assert int(r["status"]) == w["status"]
        assert int(r["n_active_points"]) == w["n_active_points"]
    assert any(w["n_active_points"] > 0 for w in want)


@pytest.mark.parametrize("version", [2, 3])
def test_simulate_fmu_in_process_equals_the_core_bit_for_bit(
    fmu2, fmu3, core_step, version
):
    fmu = {2: fmu2, 3: fmu3}[version]
    goal = (0.45, 0.1, 0.6)
    obstacles = OBSTACLES[:1]
    start = {"use_goal": True, "n_obstacles": 1, "damping": 0.04}
    if version == 2:
        start |= {f"goal[{i + 1}]": g for i, g in enumerate(goal)}
        start |= {f"q[{i + 1}]": q for i, q in enumerate(Q0)}
        start |= {
            f"obstacle[1].center[{j + 1}]": x for j, x in enumerate(obstacles[0][0])
        }
        start |= {"obstacle[1].radius": obstacles[0][1]}
        start |= {
            f"obstacle[1].velocity[{j + 1}]": x for j, x in enumerate(obstacles[0][2])
        }
        outs = [f"q[{i + 1}]" for i in range(7)] + [f"qdot[{i + 1}]" for i in range(7)]
    else:
        c = np.zeros(48)
        c[:3] = obstacles[0][0]
        v = np.zeros(48)
        v[:3] = obstacles[0][2]
        r = np.full(16, 0.05)
        r[0] = obstacles[0][1]
        start |= {"goal": list(goal), "q": list(Q0), "obstacle_center": list(c)}
        start |= {"obstacle_radius": list(r), "obstacle_velocity": list(v)}
        outs = ["q", "qdot"]
    result = simulate_fmu(
        str(fmu), start_values=start, stop_time=0.01, output_interval=0.005, output=outs
    )
    if version == 2:
        qdot = [[row[f"qdot[{i + 1}]"] for i in range(7)] for row in result]
    else:
        qdot = [list(row["qdot"]) for row in result]
    inputs = oracle_inputs([Q0] * len(result), obstacles)
    for i in inputs:
        i["task"] = {"goal": list(goal)}
        i["params"] = {"damping": 0.04}
    want = core_step(inputs)
    assert [[float(x) for x in row] for row in qdot] == [w["qdot"] for w in want]
    assert np.linalg.norm(want[0]["qdot"]) > 0
