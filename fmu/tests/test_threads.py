"""Several instances in one process, on 8 threads of 2000 steps each, through fmpy (ctypes
releases the GIL in FMI calls, so the instances really run at the same time): every answer
equals the core's for that thread's inputs, bit for bit."""

from __future__ import annotations

import threading

import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
SPHERES = [
    ((0.35, 0.18, 0.75), 0.06, (0.0, -0.1, 0.0)),
    ((0.55, -0.15, 0.45), 0.05, (0, 0, 0)),
]
STEPS = 2000


def drive(version, path, unzip_dir, thread, results):
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    cls = FMU2Slave if version == 2 else FMU3Slave
    s = cls(
        guid=md.guid,
        unzipDirectory=unzip_dir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=f"t{thread}",
    )
    s.instantiate()
    sphere = SPHERES[thread % 2]
    xdot = [0.01 * thread, 0.02, -0.01]
    direction = (1 if thread % 2 == 0 else -1) * (1 + thread / 8) * 0.1
    rows = []
    if version == 2:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setInteger([vr["n_obstacles"]], [1])
        s.setReal(
            [vr[f"obstacle[1].center[{j + 1}]"] for j in range(3)], list(sphere[0])
        )
        s.setReal([vr["obstacle[1].radius"]], [sphere[1]])
        s.setReal(
            [vr[f"obstacle[1].velocity[{j + 1}]"] for j in range(3)], list(sphere[2])
        )
        s.setReal([vr[f"xdot_e[{j + 1}]"] for j in range(3)], xdot)
        s.exitInitializationMode()
        q_vrs = [vr[f"q[{i + 1}]"] for i in range(7)]
        qdot_vrs = [vr[f"qdot[{i + 1}]"] for i in range(7)]
    else:
        s.enterInitializationMode(startTime=0.0)
        s.setInt32([vr["n_obstacles"]], [1])
        c, r, w = np.zeros(48), np.full(16, 0.05), np.zeros(48)
        c[:3], r[0], w[:3] = sphere[0], sphere[1], sphere[2]
        s.setFloat64([vr["obstacle_center"], vr["obstacle_radius"]], [*c, *r])
        s.setFloat64([vr["obstacle_velocity"], vr["xdot_e"]], [*w, *xdot])
        s.exitInitializationMode()
    scale = 1e-4 * (1 + np.arange(7) / 7)
    for k in range(STEPS):
        q = Q0 + direction * k * scale
        if version == 2:
            s.setReal(q_vrs, list(q))
            s.doStep(k * 1e-3, 1e-3)
            qdot = s.getReal(qdot_vrs)
        else:
            s.setFloat64([vr["q"]], list(q))
            s.doStep(k * 1e-3, 1e-3)
            qdot = s.getFloat64([vr["qdot"]], 7)
        rows.append((q.tolist(), list(qdot)))
    s.terminate()
    s.freeInstance()
    results[thread] = (sphere, xdot, rows)


def test_eight_threads_of_2000_steps_give_the_core_answers(
    unzipped, fmu2, fmu3, core_step
):
    results = {}
    threads = [
        threading.Thread(
            target=drive,
            args=(
                2 if t % 2 == 0 else 3,
                fmu2 if t % 2 == 0 else fmu3,
                unzipped[2 if t % 2 == 0 else 3],
                t,
                results,
            ),
        )
        for t in range(8)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == list(range(8))
    inputs, got = [], []
    for sphere, xdot, rows in results.values():
        for q, qdot in rows:
            obstacle = {
                "center": list(sphere[0]),
                "radius": sphere[1],
                "velocity": list(sphere[2]),
            }
            inputs.append({"q": q, "task": {"velocity": xdot}, "obstacles": [obstacle]})
            got.append(qdot)
    want = core_step(inputs)
    assert len(want) == 8 * STEPS
    mismatches = [i for i, (g, w) in enumerate(zip(got, want)) if g != w["qdot"]]
    assert mismatches == []
    # The threads' inputs differ, and so do their answers.
    assert len({tuple(g) for g in got[::STEPS]}) == 8
