"""The core in process (`linkavoid.Controller`) answers exactly as the service does.

The same 600 seeded inputs as `test_agreement.py` go through the service and through the
extension module: every field of every answer must be equal bit for bit (both call the same
Rust step on the same values). `step_many` must equal single steps, in one thread and spread
over the cores.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from linkavoid._core import PARALLEL_FROM
from test_agreement import COUNT, make_cases

from linkavoid import (
    AvoidanceMode,
    Box,
    Capsule,
    Client,
    Controller,
    ConvexHull,
    Cylinder,
    InvalidArgumentError,
    Params,
    Sphere,
    StepBatch,
    StepResult,
    StepStatus,
)
from linkavoid.reference import DEFAULT_PARAMS, ReferenceModel, default_urdf

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def differences(one: StepResult, other: StepResult) -> list[str]:
    """Every field that differs in any bit."""
    problems = []
    for name in (
        "qdot",
        "end_effector_velocity",
        "task_residual",
        "velocity_scale",
        "task_damping",
        "avoidance_damping",
        "escape_weight",
        "safety_active",
        "constraint_violation",
    ):
        if not _same_bits(getattr(one, name), getattr(other, name)):
            problems.append(f"{name}: {getattr(one, name)!r} vs {getattr(other, name)!r}")
    if one.status is not other.status or one.position_limited != other.position_limited:
        problems.append(f"status: {one.status}, {one.position_limited} vs {other.status}")
    points = zip(one.active_points, other.active_points, strict=False)
    pairs = [(one.min_distance, other.min_distance)] + [
        (a.proximity, b.proximity) for a, b in points
    ]
    if len(one.active_points) != len(other.active_points):
        problems.append("number of active points")
    for a, b in pairs:
        if (a is None) != (b is None):
            problems.append("min_distance presence")
        elif a is not None and b is not None:
            if (a.link, a.link_name, a.obstacle) != (b.link, b.link_name, b.obstacle):
                problems.append(f"pair {a.link, a.obstacle} vs {b.link, b.obstacle}")
            for name in ("distance", "point_on_link", "point_on_obstacle", "normal"):
                if not _same_bits(getattr(a, name), getattr(b, name)):
                    problems.append(f"proximity.{name}")
    for a, b in zip(one.active_points, other.active_points, strict=False):
        if not _same_bits(a.desired_velocity, b.desired_velocity) or a.weight != b.weight:
            problems.append("active point velocity or weight")
    return problems


@pytest.fixture(scope="module")
def cases(reference_model: ReferenceModel):
    return make_cases(reference_model, COUNT)


def _kwargs(case) -> dict:
    return {"velocity": case.velocity, "goal": case.goal, "params": case.params}


def test_in_process_equals_the_service_bit_for_bit(
    cases, client: Client, controller: Controller
) -> None:
    failures = []
    with client.session() as session:
        for i, case in enumerate(cases):
            remote = session.step(case.q, case.obstacles, **_kwargs(case))
            local = controller.step(case.q, case.obstacles, **_kwargs(case))
            problems = differences(remote, local)
            if problems:
                failures.append(f"input {i} ({case.kind}): " + "; ".join(problems[:3]))
    assert not failures, f"{len(failures)} of {len(cases)} differ:\n" + "\n".join(failures[:10])
    statuses = {controller.step(c.q, c.obstacles, **_kwargs(c)).status for c in cases}
    assert {StepStatus.TRACKING, StepStatus.AVOIDING, StepStatus.TASK_SUSPENDED} <= statuses


def test_every_obstacle_shape_equals_the_service(client: Client, controller: Controller) -> None:
    quarter = [0.0, 0.0, np.sin(np.pi / 8), np.cos(np.pi / 8)]
    obstacles = [
        Sphere([0.35, 0.0, 0.55], 0.05, velocity=[0.0, 0.1, 0.0]),
        Box([0.3, 0.2, 0.7], [0.05, 0.1, 0.02], orientation=quarter),
        Capsule([0.2, -0.25, 0.6], 0.1, 0.03, orientation=[1.0, 0.0, 0.0, 1.0]),
        Cylinder([0.5, 0.1, 0.4], 0.08, 0.04, velocity=[-0.2, 0.0, 0.0]),
        ConvexHull([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], center=[0.4, -0.1, 0.8]),
    ]
    for k in range(len(obstacles) + 1):
        chosen = obstacles[:k] or obstacles[-1]
        remote = client.step(Q, chosen, velocity=[0.0, 0.05, 0.0])
        local = controller.step(Q, chosen, velocity=[0.0, 0.05, 0.0])
        assert not differences(remote, local), k
    # The scene puts pairs inside the stopping distance; with the default damper gain (2 m/s)
    # the separation they must make can exceed the joint limits, so INFEASIBLE is a status of
    # this scene too. What matters here is that avoidance acts and both sides agree.
    assert local.active_points
    assert local.status in (
        StepStatus.AVOIDING,
        StepStatus.TASK_SUSPENDED,
        StepStatus.INFEASIBLE,
    )


def test_the_defaults_are_the_specs_and_the_description_the_urdfs(
    controller: Controller, reference_model: ReferenceModel
) -> None:
    assert controller.default_params == DEFAULT_PARAMS
    assert controller.robot == "iiwa14" and controller.dof == 7
    assert controller.joint_names == reference_model.joint_names
    np.testing.assert_array_equal(controller.lower, reference_model.lower)
    np.testing.assert_array_equal(controller.upper, reference_model.upper)
    np.testing.assert_array_equal(controller.velocity_limits, reference_model.velocity_limits)


def test_from_urdf_loads_the_same_robot(controller: Controller) -> None:
    loaded = Controller.from_urdf(default_urdf(), tip="iiwa_link_ee", base="iiwa_link_0")
    assert loaded.robot == "iiwa14"
    obstacles = [Sphere([0.35, 0.0, 0.55], 0.05)]
    one = loaded.step(Q, obstacles, goal=[0.4, 0.2, 0.5])
    other = controller.step(Q, obstacles, goal=[0.4, 0.2, 0.5])
    assert not differences(one, other)
    short = Controller.from_urdf(default_urdf(), tip="iiwa_link_5", name="arm5")
    assert short.dof == 5
    with pytest.raises(InvalidArgumentError, match="robot arm5 has 5 joints, got 7"):
        short.step(Q, goal=[0.4, 0.2, 0.5])
    with pytest.raises(InvalidArgumentError, match="unknown link 'nonesuch'"):
        Controller.from_urdf(default_urdf(), tip="nonesuch")
    with pytest.raises(InvalidArgumentError, match="cannot read robot description"):
        Controller.from_urdf(default_urdf().with_name("missing.urdf"))


def _batch_inputs(cases, count: int):
    chosen = [cases[i % len(cases)] for i in range(count)]
    qs = np.array([c.q for c in chosen])
    goals = np.array([c.goal if c.goal is not None else np.array([0.4, 0.1, 0.5]) for c in chosen])
    return chosen, qs, [c.obstacles for c in chosen], goals


@pytest.mark.parametrize("count", [1, 3, PARALLEL_FROM, 97])
def test_step_many_equals_single_steps(cases, controller: Controller, count: int) -> None:
    _, qs, obstacles, goals = _batch_inputs(cases, count)
    batch = controller.step_many(qs, obstacles, goals=goals)
    assert isinstance(batch, StepBatch) and len(batch) == count
    assert batch.qdot.shape == (count, 7) and batch.end_effector_velocity.shape == (count, 3)
    for i in range(count):
        single = controller.step(qs[i], obstacles[i], goal=goals[i])
        assert not differences(batch[i], single), i
        assert _same_bits(batch.qdot[i], single.qdot)
        assert batch.status[i] == single.status.value
        expected = np.inf if single.min_distance is None else single.min_distance.distance
        assert batch.min_distance[i] == expected
        assert batch.active_points[i] == len(single.active_points)
        assert batch.task_residual[i] == single.task_residual
        assert batch.velocity_scale[i] == single.velocity_scale
        assert batch.position_limited[i] == single.position_limited
    assert not differences(batch[-1], batch[count - 1])
    assert len(batch.results()) == count


def test_step_many_with_velocities_and_one_params(cases, controller: Controller) -> None:
    _, qs, obstacles, _ = _batch_inputs(cases, 40)
    velocities = np.tile([0.0, 0.1, -0.05], (40, 1))
    params = next(c.params for c in cases if c.params is not None)
    batch = controller.step_many(qs, obstacles, velocities=velocities, params=params)
    for i in range(40):
        single = controller.step(qs[i], obstacles[i], velocity=velocities[i], params=params)
        assert not differences(batch[i], single), i
    free = controller.step_many(qs, velocities=velocities)
    assert (free.status == StepStatus.TRACKING.value).all()
    assert np.isinf(free.min_distance).all()


def test_step_many_names_the_arm_of_a_bad_value(controller: Controller) -> None:
    qs = np.tile(Q, (20, 1))
    goals = np.tile([0.4, 0.0, 0.5], (20, 1))
    bad_q = qs.copy()
    bad_q[7, 2] = np.nan
    with pytest.raises(InvalidArgumentError) as caught:
        controller.step_many(bad_q, goals=goals)
    assert caught.value.message.startswith("arms[7].q[2]: must be finite")
    assert caught.value.field == "arms[7].q[2]"
    obstacles = [[] for _ in range(20)]
    obstacles[12] = [Sphere([0.5, 0.0, 0.5], -0.1)]
    with pytest.raises(InvalidArgumentError, match=r"arms\[12\]\.obstacles\[0\]\.sphere\.radius"):
        controller.step_many(qs, obstacles, goals=goals)
    bad_goals = goals.copy()
    bad_goals[3, 1] = np.inf
    with pytest.raises(InvalidArgumentError, match=r"arms\[3\]\.task\.goal\.position\[1\]"):
        controller.step_many(qs, goals=bad_goals)
    with pytest.raises(InvalidArgumentError, match=r"qs: robot iiwa14 has 7 joints, got 6"):
        controller.step_many(qs[:, :6], goals=goals)
    with pytest.raises(InvalidArgumentError, match=r"qs: expected a 2-D array"):
        controller.step_many(Q, goals=goals[:1])
    with pytest.raises(InvalidArgumentError, match=r"goals: expected shape \(20, 3\)"):
        controller.step_many(qs, goals=goals[:19])
    with pytest.raises(InvalidArgumentError, match=r"obstacles: expected 20 entries"):
        controller.step_many(qs, obstacles[:3], goals=goals)
    with pytest.raises(ValueError, match="exactly one of velocities= or goals="):
        controller.step_many(qs)


def test_threads_share_a_controller(cases, controller: Controller) -> None:
    """The step runs without the GIL; calls from several threads give the same answers."""
    _, qs, obstacles, goals = _batch_inputs(cases, 64)
    expected = controller.step_many(qs, obstacles, goals=goals).qdot
    results: dict[int, list] = {}

    def work(k: int) -> None:
        results[k] = [controller.step_many(qs, obstacles, goals=goals).qdot for _ in range(5)]
        results[k] += [
            np.array([controller.step(qs[i], obstacles[i], goal=goals[i]).qdot for i in range(64)])
        ]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 4
    for answers in results.values():
        for qdot in answers:
            assert _same_bits(qdot, expected)


def test_a_control_loop_switches_by_one_line(client: Client, controller: Controller) -> None:
    """`with stepper.session() as s: s.step(...)` runs with either."""
    answers = []
    for stepper in (client, controller):
        q = Q.copy()
        with stepper.session() as session:
            for _ in range(20):
                result = session.step(q, [Sphere([0.35, 0.0, 0.55], 0.05)], goal=[0.4, 0.2, 0.5])
                q = q + 0.01 * result.qdot
        answers.append(q)
    assert _same_bits(answers[0], answers[1])


def test_numpy_inputs_are_read_in_place_and_any_layout_is_accepted(controller: Controller) -> None:
    goal = [0.4, 0.2, 0.5]
    strided = np.zeros(14)
    strided[::2] = Q
    as_list = controller.step(Q.tolist(), goal=goal)
    for q in (Q, strided[::2], Q.reshape(7, 1), tuple(Q)):
        assert _same_bits(controller.step(q, goal=goal).qdot, as_list.qdot)


@pytest.mark.parametrize(
    "params",
    [
        Params(safety_layer=False),
        Params(safety_layer=True, damper_gain=0.2, stopping_distance=0.01),
        Params(mode=AvoidanceMode.CLOSEST_POINT, critical_distance=0.05, damping=0.02),
    ],
)
def test_every_parameter_reaches_the_core_as_through_the_service(
    client: Client, controller: Controller, params: Params
) -> None:
    obstacles = [Sphere([0.35, 0.0, 0.55], 0.05), Sphere([0.2, 0.2, 0.7], 0.05)]
    for goal in ([0.4, 0.2, 0.5], [0.3, -0.3, 0.6]):
        remote = client.step(Q, obstacles, goal=goal, params=params)
        local = controller.step(Q, obstacles, goal=goal, params=params)
        assert not differences(remote, local)
        if params.safety_layer is False:
            assert not local.safety_active
            assert controller.step(Q, obstacles, goal=goal).safety_active
