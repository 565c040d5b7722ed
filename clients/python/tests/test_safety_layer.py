"""The reference safety layer: its QP solver against brute force, and the service against it."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from linkavoid.reference import InfeasibleQpError, solve_qp


def _brute_force_qp(
    hessian: np.ndarray, linear: np.ndarray, rows: np.ndarray, bounds: np.ndarray
) -> np.ndarray | None:
    """Every active set of at most n constraints; the one whose KKT point is primal and dual
    feasible is the optimum (strictly convex: unique). None when no set is."""
    n = linear.shape[0]
    for k in range(min(n, len(bounds)) + 1):
        for subset in itertools.combinations(range(len(bounds)), k):
            s = list(subset)
            kkt = np.block([[hessian, -rows[s].T], [rows[s], np.zeros((k, k))]])
            try:
                solution = np.linalg.solve(kkt, np.concatenate([-linear, bounds[s]]))
            except np.linalg.LinAlgError:
                continue
            x, multipliers = solution[:n], solution[n:]
            if np.all(rows @ x - bounds >= -1e-9) and np.all(multipliers >= -1e-9):
                return x
    return None


def test_qp_solver_matches_brute_force_over_active_sets() -> None:
    rng = np.random.default_rng(7)
    solved = infeasible = 0
    for trial in range(600):
        n, m = int(rng.integers(1, 5)), int(rng.integers(0, 7))
        factor = rng.normal(size=(n, n))
        hessian = factor @ factor.T + 0.1 * np.eye(n)
        linear = rng.normal(size=n)
        rows, bounds = rng.normal(size=(m, n)), rng.normal(size=m)
        if trial % 3 == 0 and m >= 2:  # opposed rows: a slab, empty when its bounds cross
            rows[1], bounds[1] = -rows[0], -bounds[0] + rng.normal()
        expected = _brute_force_qp(hessian, linear, rows, bounds)
        if expected is None:
            with pytest.raises(InfeasibleQpError):
                solve_qp(hessian, linear, rows, bounds)
            infeasible += 1
            continue
        x, active, multipliers = solve_qp(hessian, linear, rows, bounds)
        np.testing.assert_allclose(x, expected, atol=1e-9)
        assert np.all(multipliers >= -1e-12)
        np.testing.assert_allclose(rows[active] @ x, bounds[active], atol=1e-9)
        solved += 1
    assert solved > 300 and infeasible > 50
