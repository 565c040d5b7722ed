"""The reference safety layer: its QP solver against brute force, and the service against it."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest

from linkavoid import Client, Params, Sphere, StepStatus
from linkavoid.reference import InfeasibleQpError, ReferenceModel, solve_qp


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


# ----------------------------------------------------------------------------------------------
# The service against the reference, on inputs that make the layer act

LAYER_TOLERANCE = 1e-9
# The soft QP of rule 4 weighs a damper's squared shortfall by VIOLATION_WEIGHT = 1e8: its
# optimality conditions mix entries of 1 and 1e8, so rounding (1e-16) reaches ~1e-8 in qdot in
# either implementation (measured: at most 7.2e-8 over these inputs, each side the lower
# objective in about half of them). docs/step.md promises 1e-6 overall.
SOFT_TOLERANCE = 1e-6
LAYER_COUNT = 400


def _sphere_at_link(
    rng, model: ReferenceModel, q, clearance: float, direction=None, shape_index=None
) -> Sphere:
    """A sphere beside one of the arm's capsules (random, not the base's), `clearance` m from
    its surface along `direction` (random if None) from the capsule's centre."""
    model.set_q(q)
    frames = model.link_frames()
    if shape_index is None:
        shape_index = int(rng.integers(2, len(model.shapes)))
    shape = model.shapes[shape_index]
    position, rotation = frames[shape.link]
    center = position + rotation @ shape.position
    if direction is None:
        direction = rng.normal(size=3)
    direction = direction / np.linalg.norm(direction)
    radius = float(rng.uniform(0.03, 0.1))
    return Sphere(center + direction * (shape.radius + radius + clearance), radius)


def make_layer_cases(model: ReferenceModel, count: int, seed: int = 20261217) -> list[dict]:
    """Seeded inputs, in turn: a crowd of spheres, spheres inside the stopping distance, joints
    at their position limits, fast tasks, approaching spheres, a link pinched between two
    spheres inside the stopping distance (often infeasible), and one sphere well clear with a
    slow task (the layer lets eq. 26 through)."""
    rng = np.random.default_rng(seed)
    kinds = ["crowd", "inside", "limits", "fast", "moving", "pinched", "clear"]
    cases = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        q = rng.uniform(0.85 * model.lower, 0.85 * model.upper)
        if kind == "limits":
            margin = rng.uniform(-0.03, 0.1, model.dof)
            q = np.where(rng.random(model.dof) < 0.5, model.lower + margin, model.upper - margin)
        if kind == "crowd":
            spheres = [
                _sphere_at_link(rng, model, q, rng.uniform(-0.01, 0.08))
                for _ in range(int(rng.integers(3, 11)))
            ]
        elif kind == "inside":
            spheres = [
                _sphere_at_link(rng, model, q, rng.uniform(-0.02, 0.005))
                for _ in range(int(rng.integers(1, 4)))
            ]
        elif kind == "pinched":
            direction = rng.normal(size=3)
            shape = int(rng.integers(2, len(model.shapes)))
            spheres = [
                _sphere_at_link(rng, model, q, rng.uniform(-0.01, 0.004), side * direction, shape)
                for side in (1.0, -1.0)
            ]
        elif kind == "clear":
            spheres = [_sphere_at_link(rng, model, q, rng.uniform(0.08, 0.19))]
        else:
            spheres = [
                _sphere_at_link(rng, model, q, rng.uniform(0.0, 0.1))
                for _ in range(int(rng.integers(1, 5)))
            ]
        if kind == "moving":
            for sphere in spheres:
                sphere.velocity = rng.uniform(-0.3, 0.3, 3)
        speed = {"fast": 2.0, "clear": 0.05}.get(kind, 0.3)
        params = Params(
            damper_gain=float(rng.uniform(0.1, 1.0)),
            stopping_distance=float(rng.uniform(0.0, 0.02)),
            velocity_limit_fraction=float(rng.uniform(0.3, 1.0)),
        )
        if rng.random() < 0.3:
            params = Params()
        cases.append(
            {
                "kind": kind,
                "q": q,
                "obstacles": spheres,
                "velocity": rng.uniform(-speed, speed, 3),
                "params": params,
            }
        )
    return cases


@pytest.fixture(scope="module")
def layer_outcomes(client: Client, reference_model: ReferenceModel):
    out = []
    for case in make_layer_cases(reference_model, LAYER_COUNT):
        kwargs = {"velocity": case["velocity"], "params": case["params"]}
        service = client.step(case["q"], case["obstacles"], **kwargs)
        ref = reference_model.step(case["q"], case["obstacles"], **kwargs)
        out.append((case, service, ref, reference_model.last_safety_rule))
    return out


def _layer_problems(service, ref, rule: int) -> list[str]:
    """The differences between the service and the reference beyond the tolerance."""
    problems = []
    tolerance = SOFT_TOLERANCE if rule == 4 else LAYER_TOLERANCE
    if not np.allclose(service.qdot, ref.qdot, rtol=0, atol=tolerance):
        problems.append(f"qdot differs by {float(np.max(np.abs(service.qdot - ref.qdot))):.2e}")
    if service.status != ref.status:
        problems.append(f"status {service.status.name} vs {ref.status.name}")
    if abs(service.constraint_violation - ref.constraint_violation) > tolerance:
        problems.append(f"violation {service.constraint_violation} vs {ref.constraint_violation}")
    if service.safety_active != ref.safety_active:
        problems.append("safety_active differs")
    if service.position_limited != ref.position_limited:
        problems.append("position_limited differs")
    for name in ("velocity_scale", "escape_weight", "task_damping", "avoidance_damping"):
        a, b = getattr(service, name), getattr(ref, name)
        if abs(a - b) > LAYER_TOLERANCE:
            problems.append(f"{name} {a} vs {b}")
    return problems


def _unflagged_violation(service) -> bool:
    """A violation left without the INFEASIBLE status: docs/step.md section 8 allows neither."""
    return service.constraint_violation > 0.0 and service.status is not StepStatus.INFEASIBLE


def test_service_agrees_with_the_reference_layer(layer_outcomes) -> None:
    """Same qdot (1e-9; 1e-7 for the soft QP), status, violation and diagnostics."""
    failures = []
    for i, (case, service, ref, rule) in enumerate(layer_outcomes):
        problems = _layer_problems(service, ref, rule)
        if problems:
            failures.append(f"input {i} ({case['kind']}, rule {rule}): " + "; ".join(problems))
    assert not failures, f"{len(failures)} of {len(layer_outcomes)} disagree:\n" + "\n".join(
        failures[:15]
    )


def test_service_flags_every_infeasible_step(layer_outcomes) -> None:
    """No violation is left without the INFEASIBLE status.

    Regression: the service's QP once let a dependent row into its active set (its Gram matrix
    squared the rows' conditioning), declared a violated step solved and answered
    TASK_SUSPENDED with a violation > 0 and a command that was not the least-violating one (19
    of these inputs; an LP confirmed each was infeasible). The hard phase now uses a QR of the
    active rows."""
    wrong = [
        f"input {i} ({case['kind']}): " + "; ".join(_layer_problems(service, ref, rule))
        for i, (case, service, ref, rule) in enumerate(layer_outcomes)
        if _unflagged_violation(service)
    ]
    assert not wrong, f"{len(wrong)} unflagged:\n" + "\n".join(wrong[:10])


def test_the_layer_inputs_cover_every_rule(layer_outcomes) -> None:
    rules = Counter(rule for _, _, _, rule in layer_outcomes)
    violations = [r.constraint_violation for _, _, r, rule in layer_outcomes if rule == 4]
    count = {
        "eq. 26 unchanged (rule 1)": rules[1],
        "scaled into the constraints (rule 2)": rules[2],
        "QP (rule 3)": rules[3],
        "infeasible (rule 4)": rules[4],
        "infeasible with a violation": sum(v > 0.0 for v in violations),
        "priority swap": sum(r.escape_weight > 0.0 for _, _, r, _ in layer_outcomes),
        "position limited": sum(r.position_limited for _, _, r, _ in layer_outcomes),
    }
    assert all(v >= 10 for v in count.values()), count
