"""The pose task, the base pose and the request's joint speed limits through both fronts.

The real server and the in-process extension get the same seeded inputs (twists on row masks,
goal poses, a rotated and offset base, per-request limits): every field of the answers is equal
bit for bit, and bad values are refused with the same exception and field path by both. The
selected rows of a twist are tracked, and a closed loop on a goal pose reaches position and
orientation.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_inprocess import _same_bits, differences

from linkavoid import (
    Box,
    Client,
    Controller,
    InvalidArgumentError,
    Sphere,
    StepResult,
)

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])
MASKS = ["full", "position", "orientation", [True, False, True, False, True, True]]


def _unit_quaternion(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _cases(count: int) -> list[dict]:
    rng = np.random.default_rng(11)
    cases = []
    for i in range(count):
        q = Q + rng.uniform(-0.4, 0.4, 7)
        base = np.concatenate([rng.uniform(-1.0, 1.0, 3), _unit_quaternion(rng)])
        centre = np.array([0.45, 0.1, 0.6]) + rng.uniform(-0.2, 0.2, 3)
        obstacles = [
            Sphere(centre, 0.06),
            Box(centre + np.array([0.0, -0.3, 0.0]), [0.05, 0.04, 0.08]),
        ]
        kwargs: dict = {"rows": MASKS[i % len(MASKS)]}
        if i % 2:
            kwargs["twist"] = rng.uniform(-0.1, 0.1, 6)
        else:
            kwargs["pose"] = np.concatenate(
                [centre + np.array([0.0, 0.0, 0.2]), _unit_quaternion(rng)]
            )
        if i % 3 == 0:
            kwargs["joint_velocity_limits"] = 0.4 if i % 2 else rng.uniform(0.2, 1.0, 7)
        if i % 4 == 0:
            # The scene placed in the world by the base pose.
            kwargs["base_pose"] = base
            obstacles = []
        cases.append({"q": q, "obstacles": obstacles, **kwargs})
    return cases


def _all_differences(one: StepResult, other: StepResult) -> list[str]:
    problems = differences(one, other)
    for name in ("end_effector_angular_velocity", "end_effector_pose", "end_effector_twist"):
        if not _same_bits(getattr(one, name), getattr(other, name)):
            problems.append(name)
    return problems


def test_service_and_in_process_agree_bit_for_bit(client: Client, controller: Controller) -> None:
    for i, case in enumerate(_cases(80)):
        case = dict(case)
        q, obstacles = case.pop("q"), case.pop("obstacles")
        service = client.step(q, obstacles, **case)
        local = controller.step(q, obstacles, **case)
        assert _all_differences(service, local) == [], f"case {i}"
        assert service.end_effector_twist.shape == (6,)
        assert service.end_effector_pose.shape == (7,)


def test_twist_rows_are_tracked(controller: Controller) -> None:
    twist = np.array([0.03, -0.02, 0.01, 0.05, 0.0, -0.04])
    for rows, tracked in [
        ("full", range(6)),
        ("position", range(3)),
        ("orientation", range(3, 6)),
        ([True, False, False, False, False, True], (0, 5)),
    ]:
        result = controller.step(Q, twist=twist, rows=rows)
        for i in tracked:
            assert result.end_effector_twist[i] == pytest.approx(twist[i], abs=1e-9), (rows, i)
    # Position only: the velocity task's answer, bit for bit.
    linear = controller.step(Q, velocity=twist[:3])
    assert _same_bits(controller.step(Q, twist=twist, rows="position").qdot, linear.qdot)


def test_joint_velocity_limits_bound_the_command(client: Client) -> None:
    fast = np.array([0.5, -0.4, 0.3, 0.0, 1.2, 0.6])
    result = client.step(Q, twist=fast, joint_velocity_limits=0.15)
    assert np.max(np.abs(result.qdot)) <= 0.15 + 1e-15
    assert np.max(np.abs(result.qdot)) == pytest.approx(0.15)


def test_a_goal_pose_is_reached(controller: Controller) -> None:
    goal = np.array([0.45, 0.15, 0.55, 0.0, 1.0, 0.0, 0.0])  # pointing down
    q = Q.copy()
    for _ in range(600):
        result = controller.step(q, pose=goal)
        q = q + 0.01 * result.qdot
    final = controller.step(q, pose=goal).end_effector_pose
    assert np.linalg.norm(final[:3] - goal[:3]) < 1e-3
    # |<q, q_goal>| = cos(angle / 2).
    assert abs(float(np.dot(final[3:], goal[3:]))) > np.cos(1e-3 / 2)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"twist": [0.0, 0.0, 0.1, 0.0, 0.2]}, "task.twist.angular"),
        ({"pose": [0.4, 0.0, 0.5, 0.0, 0.0, 0.0, 2.0]}, "task.pose.orientation"),
        ({"pose": [0.4, 0.0, 0.5, 0.0, 0.0, 1.0]}, "task.pose.orientation"),
        ({"twist": [0.0] * 6, "rows": [True] * 5}, "task.twist.rows.mask"),
        ({"twist": [0.0] * 6, "rows": [False] * 6}, "task.rows"),
        (
            {"velocity": [0.0, 0.0, 0.1], "joint_velocity_limits": [0.1, 0.2]},
            "joint_velocity_limits",
        ),
        ({"velocity": [0.0, 0.0, 0.1], "joint_velocity_limits": -1.0}, "joint_velocity_limits[0]"),
        ({"velocity": [0.0, 0.0, 0.1], "base_pose": [0.0, 0.0, np.nan]}, "base_pose.position[2]"),
        ({"velocity": [0.0, 0.0, 0.1], "base_pose": [0.0] * 7}, "base_pose.orientation"),
    ],
)
def test_bad_values_are_refused_alike(
    client: Client, controller: Controller, kwargs: dict, field: str
) -> None:
    messages = []
    for front in (client, controller):
        with pytest.raises(InvalidArgumentError) as error:
            front.step(Q, **kwargs)
        messages.append(str(error.value))
        assert field in str(error.value), str(error.value)
    assert messages[0] == messages[1]


def test_rows_need_a_pose_task(client: Client, controller: Controller) -> None:
    for front in (client, controller):
        with pytest.raises(ValueError, match="rows"):
            front.step(Q, velocity=[0.0, 0.0, 0.1], rows="position")
        with pytest.raises(ValueError, match="rows"):
            front.step(Q, twist=[0.0] * 6, rows="wrist")


def _reference_cases(count: int) -> list[dict]:
    """Twists and goal poses on every row mask, spheres near the arm, some per-request limits."""
    rng = np.random.default_rng(12)
    cases = []
    for i in range(count):
        q = Q + rng.uniform(-0.5, 0.5, 7)
        centre = np.array([0.45, 0.1, 0.6]) + rng.uniform(-0.25, 0.25, 3)
        obstacles = [Sphere(centre, float(rng.uniform(0.04, 0.12)))]
        kwargs: dict = {"rows": MASKS[i % len(MASKS)]}
        if i % 2:
            kwargs["twist"] = rng.uniform(-0.3, 0.3, 6)
        else:
            kwargs["pose"] = np.concatenate(
                [centre + rng.uniform(-0.3, 0.3, 3), _unit_quaternion(rng)]
            )
        if i % 3 == 0:
            kwargs["joint_velocity_limits"] = 0.4 if i % 2 else rng.uniform(0.2, 1.0, 7)
        cases.append({"q": q, "obstacles": obstacles, **kwargs})
    return cases


def test_service_agrees_with_the_numpy_reference_on_twists_and_poses(
    client: Client, reference_model
) -> None:
    """The reference's own twist and pose tasks (docs/step.md 3.2-3.4) against the service.

    The iiwa14's capsules have closed-form distances on both sides, so everything agrees to
    rounding: 1e-9 allowed (1e-6 for an infeasible step's soft QP, see `test_safety_layer.py`).
    Measured over these 60 inputs: qdot 9.6e-14 (1.6e-9 in the 6 infeasible ones), the task's
    velocities 9.4e-16; statuses TRACKING 16, AVOIDING 27, TASK_SUSPENDED 11, INFEASIBLE 6.
    """
    failures, statuses = [], set()
    for i, case in enumerate(_reference_cases(60)):
        case = dict(case)
        q, obstacles = case.pop("q"), case.pop("obstacles")
        service = client.step(q, obstacles, **case)
        ref = reference_model.step(q, obstacles, **case)
        statuses.add(service.status)
        tolerance = 1e-6 if reference_model.last_safety_rule == 4 else 1e-9
        problems = [
            name
            for name in (
                "qdot",
                "end_effector_velocity",
                "end_effector_angular_velocity",
                "end_effector_twist",
            )
            if not np.allclose(getattr(service, name), getattr(ref, name), rtol=0, atol=tolerance)
        ]
        if abs(service.task_residual - ref.task_residual) > tolerance:
            problems.append("task_residual")
        if service.status != ref.status:
            problems.append(f"status {service.status.name} vs {ref.status.name}")
        if abs(service.velocity_scale - ref.velocity_scale) > 1e-9:
            problems.append("velocity_scale")
        if not np.allclose(service.end_effector_pose[:3], ref.end_effector_pose[:3], atol=1e-12):
            problems.append("end_effector_pose position")
        if abs(abs(float(service.end_effector_pose[3:] @ ref.end_effector_pose[3:])) - 1) > 1e-12:
            problems.append("end_effector_pose orientation")
        if problems:
            failures.append(f"case {i}: {problems}")
    assert not failures, "\n".join(failures)
    assert len(statuses) == 4, statuses


def test_service_agrees_with_the_numpy_reference_on_a_placed_base(
    client: Client, reference_model
) -> None:
    """A rotated and offset base: the reference (which takes the scene into the root's frame and
    its answer back, docs/step.md section 2) against the service, every task kind; the closest
    pair's points and normal and the end-effector pose in the world frame. Tolerance 1e-9 as
    above (1e-6 for an infeasible step). Measured over these 40 inputs: qdot 3.7e-13 (4.5e-9 in
    the 2 infeasible ones), the closest points 4.4e-16 m.
    """
    rng = np.random.default_rng(13)
    failures = []
    for i, case in enumerate(_reference_cases(40)):
        case = dict(case)
        q, obstacles = case.pop("q"), case.pop("obstacles")
        base = np.concatenate([rng.uniform(-1.0, 1.0, 3), _unit_quaternion(rng)])
        rotation = _rotation(base[3:])
        placed = [Sphere(base[:3] + rotation @ s.center, s.radius) for s in obstacles]
        if "twist" in case:
            t = case["twist"]
            case["twist"] = np.concatenate([rotation @ t[:3], rotation @ t[3:]])
        if i % 4 == 1:  # the linear tasks too
            case = {"velocity": rotation @ rng.uniform(-0.3, 0.3, 3)}
        elif i % 4 == 3:
            case = {"goal": base[:3] + rotation @ rng.uniform([0.2, -0.4, 0.2], [0.7, 0.4, 0.9])}
        service = client.step(q, placed, base_pose=base, **case)
        ref = reference_model.step(q, placed, base_pose=base, **case)
        tolerance = 1e-6 if reference_model.last_safety_rule == 4 else 1e-9
        problems = [
            name
            for name in ("qdot", "end_effector_velocity", "end_effector_twist")
            if not np.allclose(getattr(service, name), getattr(ref, name), rtol=0, atol=tolerance)
        ]
        if service.status != ref.status:
            problems.append("status")
        if (service.min_distance is None) != (ref.min_distance is None):
            problems.append("min_distance")
        elif service.min_distance is not None:
            for name in ("point_on_link", "point_on_obstacle", "normal"):
                a, b = getattr(service.min_distance, name), getattr(ref.min_distance, name)
                if not np.allclose(a, b, rtol=0, atol=1e-9):
                    problems.append(f"min_distance.{name}")
        if not np.allclose(service.end_effector_pose[:3], ref.end_effector_pose[:3], atol=1e-12):
            problems.append("end_effector_pose position")
        if abs(abs(float(service.end_effector_pose[3:] @ ref.end_effector_pose[3:])) - 1) > 1e-12:
            problems.append("end_effector_pose orientation")
        if problems:
            failures.append(f"case {i}: {problems}")
    assert not failures, "\n".join(failures)


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
