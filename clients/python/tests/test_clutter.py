"""The clutter benchmark, small: two problems on the iiwa14, and each arm's end effector agreeing
between PyBullet and the service."""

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
    format_clutter_table,
    format_pose_table,
    make_problem,
    point_box_distance,
    run_benchmark,
    run_pose_problem,
)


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
    """J_e qdot from PyBullet's description equals the task velocity the service tracked."""
    arm = ARMS[name]
    with ArmWorld(arm) as world:
        problem = make_problem(world, 3)
        world.set_q(problem.start_q)
        velocity = np.array([0.05, -0.03, 0.02])
        if arm.server_urdf is None:
            result = server.client(robot=name).step(problem.start_q, velocity=velocity)
        else:
            with ServerProcess(extra_args=arm.server_args()) as own, own.client(robot=name) as c:
                result = c.step(problem.start_q, velocity=velocity)
        np.testing.assert_allclose(
            world.jacobian(problem.start_q) @ result.qdot, velocity, atol=1e-9
        )
