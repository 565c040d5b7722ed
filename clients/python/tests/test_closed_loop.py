"""The closed loop in PyBullet, the service doing the link avoidance (streaming).

Collision truth is PyBullet's, on the real link meshes of `kuka_iiwa/model.urdf`.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from linkavoid import Client, experiments
from linkavoid.sim import Simulation, report_scenario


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
