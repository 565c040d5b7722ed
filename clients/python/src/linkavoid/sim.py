"""The PyBullet harness: the iiwa, obstacles, random scenarios, controllers and the closed loop.

The simulated robot is PyBullet's own `kuka_iiwa/model.urdf`, with its real link meshes: it is
velocity-controlled through PyBullet's motors, as in the report, and it is the collision truth
(`getClosestPoints` between its meshes and the obstacle bodies). Its joint frames are those of
`urdf/iiwa14.urdf` (same zero pose), so its `q` is sent to the service unchanged, where the step
computes with our capsule envelope. Contact forces between the arm and the obstacles are switched
off: a collision is recorded, not bounced off, so the run shows what the controller did.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pybullet
import pybullet_data

from linkavoid.reference import (
    DEFAULT_PARAMS,
    default_urdf,
    dls,
    end_effector_velocity,
    link_point_jacobian,
)
from linkavoid.types import Box, Obstacle, Params, Sphere, StepStatus

__all__ = [
    "END_EFFECTOR_OFFSET",
    "REST_POSE",
    "Controller",
    "DmpController",
    "EndEffectorFieldController",
    "LinkAvoidanceController",
    "PseudoInverseController",
    "RunResult",
    "Scenario",
    "Simulation",
    "random_scenario",
    "report_scenario",
]

Array = npt.NDArray[np.float64]

# iiwa_link_ee of urdf/iiwa14.urdf: 0.045 m beyond the last link's frame along its z axis.
END_EFFECTOR_OFFSET = np.array([0.0, 0.0, 0.045])
# Elbow up, wrist bent: the posture the start configurations are solved around.
REST_POSE = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])
# The report's start/target bounds: x fixed at 0.4 m, y and z drawn within reach (section 3.1.3).
TASK_X = 0.4
TASK_Y = (-0.3, 0.3)
TASK_Z = (0.35, 0.75)


@dataclass
class Scenario:
    """One closed-loop run's set-up: the end effector goes from `start` to `target`."""

    start: Array
    target: Array
    obstacles: list[Obstacle]
    seed: int | None = None
    duration: float = 8.0

    def copy_obstacles(self) -> list[Obstacle]:
        """Fresh copies of the obstacles (a run moves them)."""
        out: list[Obstacle] = []
        for o in self.obstacles:
            if isinstance(o, Sphere):
                out.append(Sphere(o.center, o.radius, velocity=o.velocity))
            elif isinstance(o, Box):
                out.append(
                    Box(o.center, o.half_extents, orientation=o.orientation, velocity=o.velocity)
                )
            else:
                raise NotImplementedError(f"the harness draws spheres and boxes, not {o!r}")
        return out


def report_scenario() -> Scenario:
    """The report's set-up (Figure 1, 3): a sphere beside the arm's path between start and target.

    The end effector crosses from one side to the other at x = 0.4 m; the sphere (r = 5 cm)
    stands 0.1 m nearer the base than that plane and 0.1 m above the path, where the forearm
    sweeps when nothing avoids it (the plain pseudo-inverse hits it with link 5).
    """
    return Scenario(
        start=np.array([TASK_X, -0.3, 0.45]),
        target=np.array([TASK_X, 0.3, 0.45]),
        obstacles=[Sphere([0.3, 0.0, 0.55], 0.05)],
    )


def random_scenario(
    seed: int, *, moving: bool = False, sim: Simulation | None = None, min_clearance: float = 0.05
) -> Scenario:
    """A seeded random scenario as in the report: x = 0.4, y and z random within bounds.

    The start and target are at least 0.3 m apart; one sphere (radius 0.04-0.08 m) stands near
    the middle of the way, 0.05-0.2 m nearer the base and up to 0.25 m higher, where the links
    pass. With `sim`, draws are repeated until the arm, solved at the start and at the target,
    keeps `min_clearance` (m, meshes) from the sphere: a run never starts or ends in contact.
    With `moving`, the sphere drifts at up to 3 cm/s.
    """
    rng = np.random.default_rng(seed)
    while True:
        start = np.array([TASK_X, rng.uniform(*TASK_Y), rng.uniform(*TASK_Z)])
        target = np.array([TASK_X, rng.uniform(*TASK_Y), rng.uniform(*TASK_Z)])
        if np.linalg.norm(target - start) < 0.3:
            continue
        radius = rng.uniform(0.04, 0.08)
        middle = 0.5 * (start + target)
        center = middle + np.array(
            [-rng.uniform(0.05, 0.2), rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.25)]
        )
        velocity = rng.uniform(-0.03, 0.03, 3) if moving else None
        scenario = Scenario(start, target, [Sphere(center, radius, velocity=velocity)], seed=seed)
        if sim is None or sim.clear_at_both_ends(scenario, min_clearance):
            return scenario


@dataclass
class State:
    """What a controller sees at one control step."""

    t: float
    q: Array
    x_e: Array
    j_e: Array
    target: Array
    obstacles: list[Obstacle]


Controller = Callable[[State], Array]
"""A controller: the joint velocities (rad/s) for one step."""


@dataclass
class RunResult:
    """The record of one closed-loop run."""

    controller: str
    times: Array
    q: Array
    x_e: Array
    clearance: Array
    """Mesh truth: the smallest distance between the arm's links and any obstacle, m."""
    obstacle_centers: Array
    target: Array
    statuses: list[StepStatus] = field(default_factory=list)
    tolerance: float = 0.01

    @property
    def collided(self) -> bool:
        """True when a link touched an obstacle (distance <= 0 on the meshes)."""
        return bool(np.any(self.clearance <= 0.0))

    @property
    def min_clearance(self) -> float:
        """The smallest clearance of the run, m."""
        return float(np.min(self.clearance))

    @property
    def errors(self) -> Array:
        """Distance of the end effector to the target over time, m."""
        return np.linalg.norm(self.x_e - self.target, axis=1)

    @property
    def reached(self) -> bool:
        """True when the end effector came within the tolerance of the target."""
        return bool(np.any(self.errors < self.tolerance))

    @property
    def time_to_target(self) -> float:
        """The first time the end effector was within the tolerance, s (NaN if never)."""
        hits = np.nonzero(self.errors < self.tolerance)[0]
        return float(self.times[hits[0]]) if hits.size else math.nan


class Simulation:
    """The iiwa in PyBullet with obstacles; one instance runs many scenarios.

    Args:
        gui: open PyBullet's window (default: DIRECT, no window).
        dt: the simulation and control period, s (PyBullet's default 1/240).
        realtime: in the GUI, sleep so that the run plays at its real speed.
    """

    def __init__(
        self, *, gui: bool = False, dt: float = 1.0 / 240.0, realtime: bool = False
    ) -> None:
        self.dt = dt
        self.realtime = realtime
        self.client = pybullet.connect(pybullet.GUI if gui else pybullet.DIRECT)
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        pybullet.setGravity(0.0, 0.0, -9.81, physicsClientId=self.client)
        pybullet.setTimeStep(dt, physicsClientId=self.client)
        self.robot = pybullet.loadURDF(
            "kuka_iiwa/model.urdf", useFixedBase=True, physicsClientId=self.client
        )
        self.joints = list(range(pybullet.getNumJoints(self.robot, physicsClientId=self.client)))
        self.ee_link = self.joints[-1]
        self.forces = [
            pybullet.getJointInfo(self.robot, j, physicsClientId=self.client)[10]
            for j in self.joints
        ]
        self.velocity_limits = _urdf_velocity_limits(default_urdf())
        self._bodies: list[int] = []

    def close(self) -> None:
        """Disconnects PyBullet."""
        if pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)

    def __enter__(self) -> Simulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- state --------------------------------------------------------------------------------

    def set_q(self, q: Array) -> None:
        """Puts the arm at `q`, at rest."""
        for j, value in zip(self.joints, q, strict=True):
            pybullet.resetJointState(self.robot, j, float(value), 0.0, physicsClientId=self.client)

    def q(self) -> Array:
        """The joint positions now."""
        states = pybullet.getJointStates(self.robot, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def end_effector(self, q: Array) -> tuple[Array, Array]:
        """The end-effector position and its linear Jacobian (3 x 7) at `q` (the arm's state)."""
        state = pybullet.getLinkState(
            self.robot, self.ee_link, computeForwardKinematics=1, physicsClientId=self.client
        )
        frame_rotation = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        x_e = np.array(state[4]) + frame_rotation @ END_EFFECTOR_OFFSET
        return x_e, link_point_jacobian(self.client, self.robot, self.ee_link, x_e, q)

    def solve_start(self, position: Array, *, iterations: int = 300) -> Array:
        """A configuration near [`REST_POSE`][] with the end effector at `position` (DLS IK)."""
        q = REST_POSE.copy()
        for _ in range(iterations):
            self.set_q(q)
            x_e, j_e = self.end_effector(q)
            error = position - x_e
            if np.linalg.norm(error) < 1e-5:
                break
            j_pinv, _ = dls(j_e, 0.05, 0.05)
            null = np.eye(len(q)) - j_pinv @ j_e
            q = q + j_pinv @ np.clip(error, -0.05, 0.05) + 0.1 * null @ (REST_POSE - q)
        self.set_q(q)
        return q

    def clear_at_both_ends(self, scenario: Scenario, min_clearance: float) -> bool:
        """True when the arm, solved at the start and at the target, keeps `min_clearance`."""
        self.set_obstacles(scenario.obstacles)
        for position in (scenario.start, scenario.target):
            q = self.solve_start(position)
            x_e, _ = self.end_effector(q)
            if np.linalg.norm(x_e - position) > 1e-3 or self.clearance() < min_clearance:
                return False
        return True

    # -- obstacles ----------------------------------------------------------------------------

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Replaces the obstacle bodies (no contact forces with the arm)."""
        for body in self._bodies:
            pybullet.removeBody(body, physicsClientId=self.client)
        self._bodies = []
        for obstacle in obstacles:
            if isinstance(obstacle, Sphere):
                kwargs = {"radius": obstacle.radius}
                shape_type = pybullet.GEOM_SPHERE
            elif isinstance(obstacle, Box):
                kwargs = {"halfExtents": obstacle.half_extents.tolist()}
                shape_type = pybullet.GEOM_BOX
            else:
                raise NotImplementedError(f"the harness draws spheres and boxes, not {obstacle!r}")
            collision = pybullet.createCollisionShape(
                shape_type, physicsClientId=self.client, **kwargs
            )
            visual = pybullet.createVisualShape(
                shape_type, rgbaColor=[0.9, 0.2, 0.2, 0.6], physicsClientId=self.client, **kwargs
            )
            body = pybullet.createMultiBody(
                0.0,
                collision,
                visual,
                obstacle.center.tolist(),
                obstacle.orientation.tolist(),
                physicsClientId=self.client,
            )
            for link in [-1, *self.joints]:
                pybullet.setCollisionFilterPair(
                    self.robot, body, link, -1, 0, physicsClientId=self.client
                )
            self._bodies.append(body)

    def move_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Moves every obstacle by its velocity over one period."""
        for obstacle, body in zip(obstacles, self._bodies, strict=True):
            if np.any(obstacle.velocity):
                obstacle.center = obstacle.center + obstacle.velocity * self.dt
                pybullet.resetBasePositionAndOrientation(
                    body,
                    obstacle.center.tolist(),
                    obstacle.orientation.tolist(),
                    physicsClientId=self.client,
                )

    def clearance(self, horizon: float = 1.0) -> float:
        """Mesh truth: the smallest distance between the arm's links and any obstacle, m.

        The base link (which cannot move) is left out. `horizon` caps the search (m).
        """
        best = horizon
        for body in self._bodies:
            for point in pybullet.getClosestPoints(
                self.robot, body, horizon, physicsClientId=self.client
            ):
                if point[3] >= 0:  # link index on the arm; -1 is the base
                    best = min(best, point[8])
        return best

    # -- the closed loop ----------------------------------------------------------------------

    def run(
        self,
        scenario: Scenario,
        controller: Controller,
        *,
        name: str = "",
        duration: float | None = None,
        stop_at_target: bool = False,
        tolerance: float = 0.01,
    ) -> RunResult:
        """Runs `controller` on `scenario`: velocity control through PyBullet's motors.

        Args:
            scenario: start, target and obstacles.
            controller: called once per period with the [`State`][].
            name: the controller's name in the result.
            duration: how long to run, s (default: the scenario's).
            stop_at_target: end the run once the target is within `tolerance` (and 0.2 s more).
            tolerance: how close counts as reached, m.
        """
        obstacles = scenario.copy_obstacles()
        self.set_obstacles(obstacles)
        q = self.solve_start(scenario.start)
        steps = round((duration or scenario.duration) / self.dt)
        times, qs, xs, clearances, centers, statuses = [], [], [], [], [], []
        reached_at: float | None = None
        for k in range(steps + 1):
            t = k * self.dt
            q = self.q()
            x_e, j_e = self.end_effector(q)
            times.append(t)
            qs.append(q)
            xs.append(x_e)
            clearances.append(self.clearance())
            centers.append(np.array([o.center for o in obstacles]))
            if np.linalg.norm(x_e - scenario.target) < tolerance and reached_at is None:
                reached_at = t
            if stop_at_target and reached_at is not None and t - reached_at > 0.2:
                break
            if k == steps:
                break
            qdot = controller(State(t, q, x_e, j_e, scenario.target, obstacles))
            status = getattr(controller, "last_status", None)
            if status is not None:
                statuses.append(status)
            pybullet.setJointMotorControlArray(
                self.robot,
                self.joints,
                pybullet.VELOCITY_CONTROL,
                targetVelocities=qdot.tolist(),
                forces=self.forces,
                physicsClientId=self.client,
            )
            pybullet.stepSimulation(physicsClientId=self.client)
            self.move_obstacles(obstacles)
            if self.realtime:
                time.sleep(self.dt)
        return RunResult(
            controller=name,
            times=np.array(times),
            q=np.array(qs),
            x_e=np.array(xs),
            clearance=np.array(clearances),
            obstacle_centers=np.array(centers),
            target=scenario.target,
            statuses=statuses,
            tolerance=tolerance,
        )


def _urdf_velocity_limits(urdf: Path) -> Array:
    import xml.etree.ElementTree as ET

    root = ET.parse(urdf).getroot()
    return np.array(
        [
            float(j.find("limit").get("velocity", "inf"))  # type: ignore[union-attr]
            for j in root.findall("joint")
            if j.get("type") != "fixed"
        ]
    )


def _scaled(qdot: Array, limits: Array) -> Array:
    """One common factor that brings `qdot` within `limits` (the direction is kept)."""
    ratio = np.max(np.abs(qdot) / limits)
    return qdot / ratio if ratio > 1.0 else qdot


def _attraction(state: State, gain: float, max_speed: float) -> Array:
    force = gain * (state.target - state.x_e)
    size = float(np.linalg.norm(force))
    return force * min(1.0, max_speed / size) if size > 0 else force


# ----------------------------------------------------------------------------------------------
# Controllers


class PseudoInverseController:
    """No avoidance: `qdot = J_e+ xdot_e` (eq. 12) with `xdot_e` the saturated attraction (eq. 7).

    The report's "field off" (Figure 3a, 4 left).
    """

    name = "pseudo-inverse"

    def __init__(self, velocity_limits: Array, params: Params | None = None) -> None:
        self.params = (params or Params()).merged(DEFAULT_PARAMS)
        self.velocity_limits = velocity_limits

    def __call__(self, state: State) -> Array:
        """The joint velocities for this step."""
        xdot_e = _attraction(
            state,
            float(self.params.attractive_gain or 0),
            float(self.params.max_end_effector_speed or 0),
        )
        return _scaled(np.linalg.pinv(state.j_e) @ xdot_e, self.velocity_limits)


class EndEffectorFieldController:
    """The report's end-effector field only: `xdot_e` from eq. 5-10, then `qdot = J_e+ xdot_e`.

    The links are not avoided. Sphere obstacles only (the field's closed form).
    """

    name = "end-effector field"

    def __init__(self, velocity_limits: Array, params: Params | None = None) -> None:
        self.params = (params or Params()).merged(DEFAULT_PARAMS)
        self.velocity_limits = velocity_limits

    def __call__(self, state: State) -> Array:
        """The joint velocities for this step."""
        spheres = [o for o in state.obstacles if isinstance(o, Sphere)]
        xdot_e = end_effector_velocity(state.x_e, state.target, spheres, self.params)
        return _scaled(np.linalg.pinv(state.j_e) @ xdot_e, self.velocity_limits)


class LinkAvoidanceController:
    """Full link avoidance through the service (streaming): the goal task and eq. 26.

    Args:
        session: a [`linkavoid.StepSession`][] (or a `Client`: then unary calls).
        params: overrides of the service's parameters.
    """

    name = "link avoidance"

    def __init__(self, session: object, params: Params | None = None) -> None:
        self.session = session
        self.params = params
        self.last_status: StepStatus | None = None

    def __call__(self, state: State) -> Array:
        """The joint velocities for this step."""
        result = self.session.step(  # type: ignore[attr-defined]
            state.q, state.obstacles, goal=state.target, params=self.params
        )
        self.last_status = result.status
        return result.qdot


class DmpController:
    """The DMP-driven task, followed with link avoidance through the service.

    A DMP is fitted to a straight demonstration from start to target and rolled out by the
    service with the obstacle coupling term Phi (eq. 1); the end effector follows it
    (`xdot_e = ydot(t) + K (y(t) - x_e)`).

    Args:
        client: a [`linkavoid.Client`][] (fit and rollout).
        session: the streaming session for the steps.
        scenario: start, target and obstacles.
        duration: the demonstration's duration, s.
        gain: K of the tracking term, 1/s.
        params: overrides of the service's parameters.
    """

    name = "DMP + link avoidance"

    def __init__(
        self,
        client: object,
        session: object,
        scenario: Scenario,
        *,
        duration: float = 4.0,
        dt: float = 1.0 / 240.0,
        gain: float = 5.0,
        params: Params | None = None,
    ) -> None:
        self.session = session
        self.params = params
        self.gain = gain
        # A minimum-jerk demonstration from start to target.
        times = np.linspace(0.0, duration, 101)
        s = times / duration
        blend = 10 * s**3 - 15 * s**4 + 6 * s**5
        demo = scenario.start + blend[:, None] * (scenario.target - scenario.start)
        dmp = client.fit_dmp(times, demo)  # type: ignore[attr-defined]
        self.times, self.positions, self.velocities = client.rollout_dmp(  # type: ignore[attr-defined]
            dmp, dt=dt, obstacles=scenario.obstacles
        )
        self.last_status: StepStatus | None = None

    def reference(self, t: float) -> tuple[Array, Array]:
        """The DMP's position and velocity at time `t` (held at the end)."""
        k = min(int(np.searchsorted(self.times, t)), len(self.times) - 1)
        return self.positions[k], self.velocities[k]

    def __call__(self, state: State) -> Array:
        """The joint velocities for this step."""
        y, ydot = self.reference(state.t)
        if state.t > self.times[-1]:
            y, ydot = state.target, np.zeros(3)
        result = self.session.step(  # type: ignore[attr-defined]
            state.q,
            state.obstacles,
            velocity=ydot + self.gain * (y - state.x_e),
            params=self.params,
        )
        self.last_status = result.status
        return result.qdot
