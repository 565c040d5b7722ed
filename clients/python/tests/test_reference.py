"""`linkavoid.reference` against independent checks: finite differences, PyBullet's own
collision engine, numpy's pseudo-inverse, and the properties eq. 26 promises."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest

from linkavoid import reference
from linkavoid.reference import ReferenceModel, dls, fade_weight, link_repulsion_speed
from linkavoid.types import Params, Sphere, StepStatus


@pytest.fixture(scope="module")
def model():
    m = ReferenceModel()
    yield m
    m.close()


def _random_q(rng: np.random.Generator, model: ReferenceModel) -> np.ndarray:
    return rng.uniform(0.8 * model.lower, 0.8 * model.upper)


def _point_fixed_to_link(model: ReferenceModel, q: np.ndarray, link: int, local: np.ndarray):
    model.set_q(q)
    position, rotation = model.link_frames()[link]
    return position + rotation @ local


@pytest.mark.parametrize(
    ("kinematics", "h", "atol"),
    [
        ("numpy", 1e-6, 1e-8),
        # PyBullet keeps the URDF's origins in single precision: no smaller step, looser match.
        ("pybullet", 1e-3, 5e-5),
    ],
)
def test_jacobian_matches_finite_differences(kinematics: str, h: float, atol: float) -> None:
    model = ReferenceModel(kinematics=kinematics)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _random_q(rng, model)
        link = int(rng.integers(1, model.dof + 1))
        local = rng.uniform(-0.1, 0.1, 3)
        point = _point_fixed_to_link(model, q, link, local)
        model.set_q(q)
        jacobian = model.jacobian(link - 1, point, q)
        numeric = np.zeros((3, model.dof))
        for j in range(model.dof):
            dq = np.zeros(model.dof)
            dq[j] = h
            numeric[:, j] = (
                _point_fixed_to_link(model, q + dq, link, local)
                - _point_fixed_to_link(model, q - dq, link, local)
            ) / (2 * h)
        np.testing.assert_allclose(jacobian, numeric, atol=atol)
    model.close()


def test_numpy_kinematics_match_pybullets(model: ReferenceModel) -> None:
    """Frames, end effector and Jacobians: numpy (double) against PyBullet (single origins)."""
    bullet = ReferenceModel(kinematics="pybullet")
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(model.lower, model.upper)
        model.set_q(q)
        bullet.set_q(q)
        for (p1, r1), (p2, r2) in zip(model.link_frames(), bullet.link_frames(), strict=True):
            np.testing.assert_allclose(p1, p2, atol=1e-6)
            np.testing.assert_allclose(r1, r2, atol=1e-6)
        x_e = model.end_effector_position()
        np.testing.assert_allclose(x_e, bullet.end_effector_position(), atol=1e-6)
        for link in range(model.dof + 1):
            np.testing.assert_allclose(
                model.jacobian(link, x_e, q), bullet.jacobian(link, x_e, q), atol=1e-6
            )
    bullet.close()


def test_capsule_sphere_distance_matches_pybullets_collision_engine(model: ReferenceModel) -> None:
    """PyBullet loads the same capsules from the URDF; its closest points are the oracle."""
    rng = np.random.default_rng(2)
    client = pybullet.connect(pybullet.DIRECT)
    robot = pybullet.loadURDF(str(model.urdf), useFixedBase=True, physicsClientId=client)
    checked = 0
    try:
        for _ in range(30):
            q = _random_q(rng, model)
            model.set_q(q)
            for j, value in zip(model.joint_indices, q, strict=True):
                pybullet.resetJointState(robot, j, float(value), physicsClientId=client)
            center = rng.uniform([-0.5, -0.5, 0.0], [0.8, 0.5, 1.2])
            radius = float(rng.uniform(0.03, 0.15))
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_SPHERE, radius=radius, physicsClientId=client
            )
            body = pybullet.createMultiBody(0, shape, -1, center.tolist(), physicsClientId=client)
            try:
                ours = {p.link: p for p in model.proximities([Sphere(center, radius)], 0.3)}
                for link, proximity in ours.items():
                    points = pybullet.getClosestPoints(
                        robot, body, 0.5, linkIndexA=link - 1, physicsClientId=client
                    )
                    truth = min(p[8] for p in points)
                    assert proximity.distance == pytest.approx(truth, abs=1e-4)
                    checked += 1
            finally:
                pybullet.removeBody(body, physicsClientId=client)
    finally:
        pybullet.disconnect(client)
    assert checked > 20


def test_dls_is_the_pseudo_inverse_when_well_conditioned_and_damps_below_the_threshold() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(size=(3, 7))
    inverse, lam = dls(m, 0.05, 0.05)
    assert lam == 0.0
    np.testing.assert_allclose(inverse, np.linalg.pinv(m), atol=1e-12)
    # A matrix with singular values (1, 0.5, 0.03): damping (1 - (0.03/0.05)^2) * 0.05^2.
    u, _, vt = np.linalg.svd(rng.normal(size=(3, 7)))
    m = u @ np.diag([1.0, 0.5, 0.03]) @ vt[:3]
    inverse, lam = dls(m, 0.05, 0.05)
    assert lam == pytest.approx(0.05 * np.sqrt(1 - 0.36))
    assert np.linalg.norm(inverse, 2) < 1 / 0.03
    empty, lam = dls(np.zeros((0, 7)), 0.05, 0.05)
    assert empty.shape == (7, 0) and lam == 0.0


def test_fade_weight_and_repulsion_speed_are_bounded_and_continuous() -> None:
    params = Params().merged(reference.DEFAULT_PARAMS)
    assert fade_weight(0.2, 0.2) == 0.0
    assert fade_weight(0.1, 0.2) == 1.0
    assert fade_weight(0.15, 0.2) == pytest.approx(0.5)
    assert link_repulsion_speed(0.2, params) == 0.0
    assert link_repulsion_speed(-0.01, params) == params.max_repulsion_speed
    ps = np.linspace(1e-4, 0.25, 2000)
    speeds = np.array([link_repulsion_speed(p, params) for p in ps])
    assert np.all(speeds <= params.max_repulsion_speed) and np.all(np.diff(speeds) <= 1e-12)


def test_tracking_without_obstacles_follows_the_task(model: ReferenceModel) -> None:
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = _random_q(rng, model) * 0.7
        velocity = rng.uniform(-0.05, 0.05, 3)
        result = model.step(q, [], velocity=velocity)
        assert result.status is StepStatus.TRACKING
        if result.task_damping == 0 and result.velocity_scale == 1 and not result.position_limited:
            assert result.task_residual < 1e-9


def test_one_active_point_gets_its_normal_velocity_eq_26(model: ReferenceModel) -> None:
    """With one well-conditioned row, eq. 26 meets n^T J_0 qdot = w s exactly."""
    q = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 0.9, 0.0])
    model.set_q(q)
    elbow = model.link_frames()[4][0]
    sphere = Sphere(elbow + np.array([0.0, 0.0, 0.2]), 0.05)
    result = model.step(q, [sphere], velocity=[0.0, 0.0, 0.0])
    assert result.active_points, "the sphere should be within the influence distance"
    assert result.status is StepStatus.AVOIDING
    for point in result.active_points:
        pr = point.proximity
        model.set_q(q)
        j_0 = model.jacobian(pr.link - 1, pr.point_on_link, q)
        achieved = float(pr.normal @ j_0 @ result.qdot) * point.weight
        target = point.weight * float(np.linalg.norm(point.desired_velocity))
        if result.avoidance_damping == 0.0 and result.velocity_scale == 1.0:
            assert achieved == pytest.approx(target, rel=1e-6, abs=1e-9)
