"""The closed loop in PyBullet, the service doing the link avoidance (streaming).

Collision truth is PyBullet's, on the real link meshes of `kuka_iiwa/model.urdf`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from linkavoid import Box, Client, Sphere, experiments
from linkavoid.sim import (
    LinkAvoidanceController,
    PseudoInverseController,
    Scenario,
    Simulation,
    report_scenario,
)


@pytest.fixture(scope="module")
def sim():
    s = Simulation()
    yield s
    s.close()


@pytest.fixture(scope="module")
def report_runs(sim: Simulation, client: Client):
    return experiments.report_runs(sim, client, report_scenario())


def test_with_the_field_off_a_link_collides(report_runs) -> None:
    off = report_runs["off"]
    assert off.collided, f"expected a collision, min clearance {off.min_clearance:.3f} m"


def test_with_the_field_on_the_target_is_reached_and_no_link_touches(report_runs) -> None:
    on = report_runs["on"]
    assert not on.collided, f"a link touched the obstacle: {on.min_clearance:.3f} m"
    assert on.min_clearance > 0.005
    assert on.reached, f"target missed by {on.errors.min():.3f} m"


def test_figures_3_to_5_are_written(sim, report_runs, tmp_path: Path) -> None:
    scenario = report_scenario()
    paths = [
        experiments.figure3(sim, report_runs, scenario, tmp_path),
        experiments.figure4(report_runs, tmp_path),
        experiments.figure5(report_runs, scenario, tmp_path),
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10_000


def test_a_small_batch_avoids_better_than_the_plain_pseudo_inverse(sim, client) -> None:
    rows, _ = experiments.batch(
        sim,
        client,
        10,
        seed=1000,
        controllers=["pseudo-inverse", "link avoidance"],
        progress=False,
    )
    by_name = {r.controller: r for r in rows}
    avoid, plain = by_name["link avoidance"], by_name["pseudo-inverse"]
    assert avoid.collision_free_rate >= 0.9, experiments.format_table(rows)
    assert avoid.collision_free_rate > plain.collision_free_rate, experiments.format_table(rows)
    assert avoid.reached_rate >= 0.8, experiments.format_table(rows)


def test_a_box_obstacle_is_avoided_too(sim: Simulation, client: Client) -> None:
    scenario = Scenario(
        np.array([0.4, -0.3, 0.45]),
        np.array([0.4, 0.3, 0.45]),
        [Box([0.3, 0.0, 0.58], [0.04, 0.04, 0.04])],
    )
    off = sim.run(scenario, PseudoInverseController(sim.velocity_limits))
    with client.session() as session:
        on = sim.run(scenario, LinkAvoidanceController(session, experiments.FIELD_ON))
    assert off.collided
    assert not on.collided and on.reached


def test_the_arm_dodges_a_moving_sphere_while_holding_the_end_effector(
    sim: Simulation, client: Client
) -> None:
    """The sphere sweeps across the forearm at 0.1 m/s; the end effector holds its position."""
    hold = np.array([0.4, 0.0, 0.45])
    scenario = Scenario(hold, hold, [Sphere([0.25, 0.5, 0.65], 0.05, velocity=[0, -0.1, 0])])
    off = sim.run(scenario, PseudoInverseController(sim.velocity_limits))
    with client.session() as session:
        on = sim.run(scenario, LinkAvoidanceController(session, experiments.FIELD_ON))
    assert off.collided
    assert not on.collided
    assert on.errors.max() < 0.02
