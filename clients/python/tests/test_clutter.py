"""The clutter benchmark, small: two problems on the iiwa14, each arm's end effector agreeing
between PyBullet and the service, and one problem on each arm served as PyBullet ships it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from linkavoid import Client, ServerProcess
from linkavoid.cli import CLUTTER_ARMS
from linkavoid.clutter import (
    ARMS,
    GOAL_POINT_CLEARANCE,
    POSE_ANGLE_TOLERANCE,
    POSE_ROWS,
    ROWS,
    START_CLEARANCE,
    ArmWorld,
    RunRecord,
    format_by_scene,
    format_clutter_table,
    format_pose_table,
    make_problem,
    point_box_distance,
    run_benchmark,
    run_pose_problem,
    run_problem,
    summarize,
)
from linkavoid.reference import DEFAULT_PARAMS, ROBOT_DEFAULTS
from linkavoid.types import Params


def test_the_command_offers_every_arm() -> None:
    assert sorted(ARMS) == CLUTTER_ARMS


def test_two_iiwa_problems_give_a_sane_table(client: Client) -> None:
    with ArmWorld(ARMS["iiwa14"]) as world, client.session() as session:
        rows, records, problems = run_benchmark(world, session, 2, seed=0)
        for problem in problems:
            world.set_boxes(problem.boxes)
            world.set_q(problem.start_q)
            assert world.clearance()[0] >= START_CLEARANCE
            nearest = min(point_box_distance(problem.goal, b) for b in problem.boxes)
            assert GOAL_POINT_CLEARANCE[0] <= nearest <= GOAL_POINT_CLEARANCE[1]
    assert [r.controller for r in rows] == [r.name for r in ROWS]
    assert len(records) == 2 * len(rows)
    for row in rows:
        assert row.runs == 2
        assert 0 <= row.collision_free <= 2 and 0 <= row.reached <= 2
        assert row.reached_collision_free <= min(row.reached, row.collision_free)
        assert math.isfinite(row.worst_clearance) and row.worst_clearance < 0.3
        assert 0.0 < row.ms_per_step < 100.0
        if row.reached:
            assert 0.0 < row.median_time_to_goal <= 6.0
    # The plain pseudo-inverse drives straight at the goal: it reaches both.
    assert rows[0].reached == 2
    table = format_clutter_table(rows)
    assert sum(line.startswith("| ") for line in table.splitlines()) == len(rows) + 1
    for row in rows:
        assert f"| {row.controller} | 2 |" in table


def _record(row: str, seed: int, *, reached: bool, min_clearance: float) -> RunRecord:
    return RunRecord(
        row=row,
        seed=seed,
        scene="table",
        reached=reached,
        time_to_goal=1.0 if reached else math.nan,
        min_clearance=min_clearance,
        closest_link="link3",
        collision_link="link3" if min_clearance <= 0.0 else None,
        collision_status=None,
        over_limits=False,
        final_error=0.005 if reached else 0.1,
        final_status=None,
        step_ms=[1.0],
    )


def test_a_goal_reached_through_a_box_is_no_success() -> None:
    # Four runs of one row: reached clear, reached through a box, missed clear, missed in a box.
    records = [
        _record(ROWS[1].name, 0, reached=True, min_clearance=0.02),
        _record(ROWS[1].name, 1, reached=True, min_clearance=-0.003),
        _record(ROWS[1].name, 2, reached=False, min_clearance=0.01),
        _record(ROWS[1].name, 3, reached=False, min_clearance=0.0),
    ]
    (row,) = summarize(records, [ROWS[1]])
    assert (row.runs, row.collision_free, row.reached, row.reached_collision_free) == (4, 2, 2, 1)
    table = format_clutter_table([row])
    assert "| reached and collision-free |" in table.splitlines()[0]
    assert f"| {ROWS[1].name} | 4 | 50% | 50% | 25% | 1.00 | -3.0 |" in table
    assert "1/4 reached and free" in format_by_scene(records, [ROWS[1]])


def test_a_goal_pose_is_reached_where_the_position_alone_leaves_the_orientation(
    client: Client,
) -> None:
    # Seed 2 (the table scene): the full pose is reached; the goal task reaches the position
    # with the orientation off by more than the tolerance.
    with ArmWorld(ARMS["iiwa14"]) as world, client.session() as session:
        problem = make_problem(world, 2)
        full, position = (run_pose_problem(world, session, problem, row) for row in POSE_ROWS)
    assert full.reached and full.final_angle < POSE_ANGLE_TOLERANCE and full.final_error < 0.01
    assert 0.0 < full.time_to_goal < 6.0 and not full.collided
    assert position.position_reached and not position.reached
    assert position.final_angle > 4 * POSE_ANGLE_TOLERANCE
    table = format_pose_table([full, position])
    assert "| full pose | 100% | 100% | 100% |" in table
    assert "| position only | 0% | 100% | 100% |" in table


@pytest.mark.parametrize("name", ["iiwa14", "panda", "xarm6"])
def test_end_effector_is_the_services(name: str, server: ServerProcess) -> None:
    """J_e qdot from PyBullet's description equals the task velocity the service tracked, and
    the service's defaults for the arm are the reference's."""
    arm = ARMS[name]
    with ArmWorld(arm) as world:
        problem = make_problem(world, 3)
        world.set_q(problem.start_q)
        velocity = np.array([0.05, -0.03, 0.02])
        if arm.server_urdf is None:
            result = server.client(robot=name).step(problem.start_q, velocity=velocity)
            info = server.client(robot=name).robot_info()
        else:
            with ServerProcess(extra_args=arm.server_args()) as own, own.client(robot=name) as c:
                result = c.step(problem.start_q, velocity=velocity)
                info = c.robot_info()
        # The service gives the arm its own defaults by its description's name, as the
        # reference does (docs/step.md section 0): the iiwa14 the report's, the others theirs.
        own_defaults = ROBOT_DEFAULTS.get(info.description_name)
        assert (own_defaults is None) == (name == "iiwa14")
        assert info.default_params == (own_defaults or Params()).merged(DEFAULT_PARAMS)
        np.testing.assert_allclose(
            world.jacobian(problem.start_q) @ result.qdot, velocity, atol=1e-9
        )


@pytest.mark.parametrize(
    ("name", "seed", "closest_at_start"),
    [
        # Seed 18 (shelves) for PyBullet's iiwa, seed 2 (table) for the xarm6 with its gripper:
        # the task alone drives a link into a box, and at the start a finger is the xarm's
        # closest link (both found with `linkavoid experiment clutter --robot NAME`).
        ("kuka_iiwa", 18, None),
        ("xarm6_gripper", 2, "left_finger"),
    ],
)
def test_an_arm_as_shipped_runs_a_clutter_problem_clear(
    name: str, seed: int, closest_at_start: str | None
) -> None:
    """Served from PyBullet's description (the gripper's fingers as it ships them), the arm sees
    the boxes where PyBullet's meshes are, and eq. 26 with the safety layer reaches the goal
    with no link in a box, where the plain pseudo-inverse runs into one."""
    arm = ARMS[name]
    with (
        ArmWorld(arm) as world,
        ServerProcess(extra_args=arm.server_args()) as server,
        server.client(robot=name) as client,
        client.session() as session,
    ):
        # Only the arm's joints move (the gripper's six knuckle joints stay at rest).
        assert world.dof == len(client.robot_info().joints)
        problem = make_problem(world, seed)
        world.set_boxes(problem.boxes)
        world.set_q(problem.start_q)
        truth, link = world.clearance()
        result = client.step(problem.start_q, problem.boxes, velocity=[0.05, -0.03, 0.02])
        np.testing.assert_allclose(
            world.jacobian(problem.start_q) @ result.qdot, [0.05, -0.03, 0.02], atol=1e-9
        )
        assert result.min_distance is not None
        assert result.min_distance.distance == pytest.approx(truth, abs=2e-3)
        if closest_at_start is not None:
            assert link == closest_at_start
        plain, layer = (run_problem(world, session, problem, row) for row in (ROWS[0], ROWS[2]))
    assert plain.collided
    assert not layer.collided and layer.min_clearance > 0.01, layer
    assert layer.reached and not layer.over_limits
