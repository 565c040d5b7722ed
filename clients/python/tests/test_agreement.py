"""The service agrees with `linkavoid.reference` to 1e-6 on 600 seeded random inputs.

The inputs cover: no obstacle in range, one and several active points, points near the
critical distance (the priority swap), joints near their position limits, joint velocities
over their limits, velocity and goal tasks, moving obstacles, parameter overrides and the
report's single-closest-point mode. Coverage of each case is asserted.

Excluded inputs (documented criterion, counted in the test): those where the step is
discontinuous, so that 1e-9 of difference in a distance may flip the answer:
- an active distance within 1e-6 of the critical distance (the priority swap switches there);
- in closest-point mode, two candidate distances within 1e-6 of each other (the choice flips).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from linkavoid import AvoidanceMode, Client, Params, Sphere, StepResult, StepStatus
from linkavoid.reference import DEFAULT_PARAMS, ReferenceModel

TOLERANCE = 1e-6
COUNT = 600


@dataclass
class Case:
    kind: str
    q: np.ndarray
    obstacles: list[Sphere]
    velocity: np.ndarray | None
    goal: np.ndarray | None
    params: Params | None


def _sphere_near_link(rng, model: ReferenceModel, q, clearance: float, moving: bool) -> Sphere:
    model.set_q(q)
    frames = model.link_frames()
    shape = model.shapes[int(rng.integers(2, len(model.shapes)))]
    position, rotation = frames[shape.link]
    center = position + rotation @ shape.position
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    radius = float(rng.uniform(0.03, 0.1))
    # Off the capsule's middle, outward: the distance is about `clearance`.
    offset = shape.radius + radius + clearance
    velocity = rng.uniform(-0.2, 0.2, 3) if moving else None
    return Sphere(center + direction * offset, radius, velocity=velocity)


def _params(rng) -> Params:
    p0 = float(rng.uniform(0.1, 0.3))
    return Params(
        influence_distance=p0,
        link_gain=float(rng.uniform(0.0002, 0.005)),
        link_rate=float(rng.uniform(0.5, 2.0)),
        max_repulsion_speed=float(rng.uniform(0.2, 1.0)),
        critical_distance=float(rng.uniform(0.005, 0.04)),
        attractive_gain=float(rng.uniform(0.5, 4.0)),
        end_effector_repulsive_gain=float(rng.uniform(0.0, 0.002)),
        max_end_effector_speed=float(rng.uniform(0.1, 0.5)),
        damping=float(rng.uniform(0.01, 0.1)),
        singular_value_threshold=float(rng.uniform(0.01, 0.1)),
        mode=AvoidanceMode.CLOSEST_POINT if rng.random() < 0.25 else AvoidanceMode.ALL_LINKS,
        velocity_limit_fraction=float(rng.uniform(0.3, 1.0)),
        position_limit_margin=float(rng.uniform(0.05, 0.3)),
    )


def make_cases(model: ReferenceModel, count: int, seed: int = 20261213) -> list[Case]:
    rng = np.random.default_rng(seed)
    kinds = ["free", "one", "several", "critical", "limits", "fast", "moving"]
    cases = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        q = rng.uniform(0.85 * model.lower, 0.85 * model.upper)
        obstacles: list[Sphere] = []
        if kind == "free":
            obstacles = [Sphere(rng.uniform(-1, 1, 3) + np.array([0.0, 0.0, 3.0]), 0.1)]
        elif kind in ("one", "moving"):
            obstacles = [
                _sphere_near_link(rng, model, q, rng.uniform(0.02, 0.18), kind == "moving")
            ]
        elif kind == "several":
            obstacles = [
                _sphere_near_link(rng, model, q, rng.uniform(0.0, 0.2), False)
                for _ in range(int(rng.integers(2, 6)))
            ]
        elif kind == "critical":
            obstacles = [_sphere_near_link(rng, model, q, rng.uniform(-0.01, 0.04), False)]
        elif kind == "limits":
            margin = rng.uniform(-0.05, 0.12, model.dof)
            side = rng.random(model.dof) < 0.5
            q = np.where(side, model.lower + margin, model.upper - margin)
            obstacles = [_sphere_near_link(rng, model, q, rng.uniform(0.02, 0.2), False)]
        elif kind == "fast":
            obstacles = [_sphere_near_link(rng, model, q, rng.uniform(0.0, 0.1), False)]
        model.set_q(q)
        x_e = model.end_effector_position()
        if kind == "fast" or rng.random() < 0.4:
            scale = 2.0 if kind == "fast" else 0.3
            velocity, goal = rng.uniform(-scale, scale, 3), None
        else:
            velocity, goal = None, x_e + rng.uniform(-0.4, 0.4, 3)
        params = _params(rng) if rng.random() < 0.6 else None
        cases.append(Case(kind, q, obstacles, velocity, goal, params))
    return cases


def _excluded(result: StepResult, params: Params | None) -> bool:
    full = (params or Params()).merged(DEFAULT_PARAMS)
    p_c = full.critical_distance
    return any(abs(a.proximity.distance - p_c) < 1e-6 for a in result.active_points)


def _closest_point_tie(model: ReferenceModel, case: Case) -> bool:
    full = (case.params or Params()).merged(DEFAULT_PARAMS)
    if full.mode is not AvoidanceMode.CLOSEST_POINT:
        return False
    model.set_q(case.q)
    distances = sorted(
        pr.distance
        for pr in model.proximities(case.obstacles, full.influence_distance)
        if pr.link >= 1
    )
    return len(distances) >= 2 and distances[1] - distances[0] < 1e-6


def compare(service: StepResult, ref: StepResult) -> list[str]:
    """Differences beyond the tolerance, as messages."""
    problems = []

    def close(name: str, a, b) -> None:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if a.shape != b.shape or not np.allclose(a, b, rtol=0, atol=TOLERANCE):
            problems.append(f"{name}: service {a} vs reference {b}")

    close("qdot", service.qdot, ref.qdot)
    if service.status != ref.status:
        problems.append(f"status: service {service.status} vs reference {ref.status}")
    close("end_effector_velocity", service.end_effector_velocity, ref.end_effector_velocity)
    close("task_residual", service.task_residual, ref.task_residual)
    close("velocity_scale", service.velocity_scale, ref.velocity_scale)
    close("task_damping", service.task_damping, ref.task_damping)
    close("avoidance_damping", service.avoidance_damping, ref.avoidance_damping)
    if service.position_limited != ref.position_limited:
        problems.append("position_limited differs")
    if (service.min_distance is None) != (ref.min_distance is None):
        problems.append("min_distance presence differs")
    elif service.min_distance is not None and ref.min_distance is not None:
        close("min_distance", service.min_distance.distance, ref.min_distance.distance)
        if service.min_distance.link != ref.min_distance.link:
            problems.append("min_distance link differs")
    if len(service.active_points) != len(ref.active_points):
        problems.append(
            f"active points: service {len(service.active_points)} vs "
            f"reference {len(ref.active_points)}"
        )
    else:
        for k, (a, b) in enumerate(zip(service.active_points, ref.active_points, strict=True)):
            if (a.proximity.link, a.proximity.obstacle) != (b.proximity.link, b.proximity.obstacle):
                problems.append(f"active point {k}: pair differs")
                continue
            close(f"active[{k}].distance", a.proximity.distance, b.proximity.distance)
            close(
                f"active[{k}].point_on_link", a.proximity.point_on_link, b.proximity.point_on_link
            )
            close(f"active[{k}].normal", a.proximity.normal, b.proximity.normal)
            close(f"active[{k}].desired_velocity", a.desired_velocity, b.desired_velocity)
            close(f"active[{k}].weight", a.weight, b.weight)
    return problems


@pytest.fixture(scope="module")
def outcomes(client: Client, reference_model: ReferenceModel):
    cases = make_cases(reference_model, COUNT)
    results = []
    for case in cases:
        kwargs = {"velocity": case.velocity, "goal": case.goal, "params": case.params}
        service = client.step(case.q, case.obstacles, **kwargs)
        ref = reference_model.step(case.q, case.obstacles, **kwargs)
        excluded = _excluded(ref, case.params) or _closest_point_tie(reference_model, case)
        results.append((case, service, ref, excluded))
    return results


def test_service_agrees_with_the_reference_to_1e_6(outcomes) -> None:
    compared = [(c, s, r) for c, s, r, excluded in outcomes if not excluded]
    excluded = len(outcomes) - len(compared)
    assert len(compared) >= 500, f"only {len(compared)} inputs compared ({excluded} excluded)"
    failures = []
    for i, (case, service, ref) in enumerate(compared):
        problems = compare(service, ref)
        if problems:
            failures.append(f"input {i} ({case.kind}): " + "; ".join(problems[:3]))
    assert not failures, f"{len(failures)} of {len(compared)} disagree:\n" + "\n".join(
        failures[:15]
    )


def test_the_inputs_cover_every_case(outcomes) -> None:
    refs = [r for _, _, r, excluded in outcomes if not excluded]
    modes = [(c.params or Params()).merged(DEFAULT_PARAMS).mode for c, _, _, e in outcomes if not e]
    count = {
        "no active point": sum(not r.active_points for r in refs),
        "one active point": sum(len(r.active_points) == 1 for r in refs),
        "several active points": sum(len(r.active_points) >= 2 for r in refs),
        "priority swap": sum(r.status is StepStatus.TASK_SUSPENDED for r in refs),
        "position limited": sum(r.position_limited for r in refs),
        "velocity scaled": sum(r.velocity_scale < 1.0 for r in refs),
        "avoidance damped": sum(r.avoidance_damping > 0.0 for r in refs),
        "faded in": sum(any(0 < a.weight < 1 for a in r.active_points) for r in refs),
        "closest-point mode": sum(m is AvoidanceMode.CLOSEST_POINT for m in modes),
    }
    low = {k: v for k, v in count.items() if v < 20}
    assert not low, f"too few inputs of these cases: {low} (all: {count})"
