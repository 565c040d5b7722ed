"""DMP calls return the package's dataclasses, and a fitted DMP travels back unchanged."""

from __future__ import annotations

import numpy as np

from linkavoid import Client, Dmp, DmpParams, Sphere
from linkavoid.client import dmp_from_proto, dmp_to_proto


def _demonstration() -> tuple[np.ndarray, np.ndarray]:
    times = np.linspace(0.0, 2.0, 201)
    s = times / 2.0
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    start, goal = np.array([0.5, -0.2, 0.4]), np.array([0.4, 0.3, 0.6])
    return times, start + blend[:, None] * (goal - start)


def test_fit_returns_a_dmp_whose_rollout_reproduces_the_demonstration(client: Client) -> None:
    times, positions = _demonstration()
    dmp = client.fit_dmp(times, positions, n_basis=40)
    assert isinstance(dmp, Dmp) and isinstance(dmp.params, DmpParams)
    assert dmp.params.n_basis == 40 and dmp.weights.shape == (40, 3)
    assert dmp.centers.shape == dmp.widths.shape == (40,)
    np.testing.assert_array_equal(dmp.start, positions[0])
    np.testing.assert_array_equal(dmp.goal, positions[-1])
    assert dmp.tau == 2.0
    t, y, v = client.rollout_dmp(dmp, dt=0.01)
    assert y.shape == v.shape == (len(t), 3)
    along = np.column_stack([np.interp(t, times, positions[:, k]) for k in range(3)])
    assert np.abs(y - along).max() < 0.01, np.abs(y - along).max()
    assert np.linalg.norm(y[-1] - positions[-1]) < 0.005
    # A new goal and an obstacle on the way: the path ends near the new goal and moves aside.
    new_goal = np.array([0.3, 0.3, 0.6])
    _, moved, _ = client.rollout_dmp(
        dmp, dt=0.01, goal=new_goal, obstacles=[Sphere(positions[100], 0.05)]
    )
    assert np.linalg.norm(moved[-1] - new_goal) < 0.01
    assert np.abs(moved - along).max() > 0.01


def test_a_dmp_converts_to_its_message_and_back_without_loss(client: Client) -> None:
    times, positions = _demonstration()
    dmp = client.fit_dmp(times, positions, n_basis=12)
    again = dmp_from_proto(dmp_to_proto(dmp))
    for name in ("weights", "start", "goal", "centers", "widths"):
        np.testing.assert_array_equal(getattr(again, name), getattr(dmp, name))
    assert again.params == dmp.params and again.tau == dmp.tau
