"""The clutter benchmark: shelves, a tunnel and boxes on a table, for five arms (issue 10).

Each problem is a seeded scene of PyBullet boxes and a start/goal pair for the end effector: the
goal lies near the boxes (a shelf compartment, inside the tunnel, beside or above a box on the
table) but clear of them, and the arm is solved collision-free at the start and at the goal. The
end effector follows a saturated velocity task towards the goal, `xdot_e = K (g - x_e)` bounded by
`v_e` (the service's `attractive_gain` and `max_end_effector_speed` defaults); the service turns
it into joint velocities on its own model of the arm (the iiwa14's capsules, the other arms' convex
hulls of their URDF meshes), and the joints are integrated exactly,
`q <- q + qdot dt`: the benchmark measures the commanded motion, not a motor model.

The collision truth is PyBullet's own description of each arm with its real meshes
(`kuka_iiwa/model.urdf`, `franka_panda/panda.urdf`, `xarm/xarm6_robot.urdf`,
`xarm/xarm6_with_gripper.urdf` from pybullet_data):
`getClosestPoints` between every link and every box, every step.

Each row of the table is one way of asking the service: its parameters, and whether it is told
about the obstacles at all ([`ROWS`][]).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np
import numpy.typing as npt
import pybullet
import pybullet_data

from linkavoid.reference import DEFAULT_PARAMS, dls
from linkavoid.types import Box, Params, StepStatus

__all__ = [
    "ARMS",
    "ROWS",
    "SCENES",
    "Arm",
    "ArmWorld",
    "ClutterRow",
    "Problem",
    "Row",
    "RunRecord",
    "format_by_scene",
    "format_clutter_table",
    "make_problem",
    "run_benchmark",
    "run_problem",
    "summarize",
]

Array = npt.NDArray[np.float64]
_RowT = TypeVar("_RowT")

SCENES = ("shelves", "tunnel", "table")
BOARD = 0.03
"""Thickness of every shelf board, tunnel wall and table top, m (thicker than a link moves in
one step, so that a penetration is always seen)."""
GOAL_CLEARANCE = 0.015
"""Least mesh clearance of the arm solved at the goal, m."""
START_CLEARANCE = 0.03
"""Least mesh clearance of the arm at the start, m."""
LIMIT_TOLERANCE = 1e-6
"""A joint counts as over its position limit beyond this, rad (PyBullet keeps the limits of
its description rounded: 2.96705972839 for the service's 2.9670597283903604)."""
GOAL_POINT_CLEARANCE = (0.04, 0.12)
"""The goal point's distance to the nearest box lies in this range, m: near, but clear."""


@dataclass(frozen=True)
class Arm:
    """One arm of the benchmark: its PyBullet description and how the service serves it.

    Attributes:
        name: the robot's name in the service.
        urdf: PyBullet's description (the collision truth), relative to pybullet_data.
        tip_link: the PyBullet link whose frame (plus `tip_offset`) is the service's end effector.
        tip_offset: the end effector in `tip_link`'s frame, m.
        postures: the postures inverse kinematics starts from and is pulled towards, rad: the
            rest posture (tool down) first, then one reaching forward (tool level, for the
            tunnel and the shelves).
        scale: size of the scenes relative to the iiwa's (its reach relative to the iiwa's).
        center: the middle of the region the scenes stand in, m, robot frame.
        server_urdf: the description the service loads (relative to pybullet_data), or None for
            a robot the server has built in.
        server_options: `,key=value` options after the path in `--robot NAME=PATH`.
    """

    name: str
    urdf: str
    tip_link: str
    tip_offset: tuple[float, float, float]
    postures: tuple[tuple[float, ...], ...]
    scale: float
    center: tuple[float, float, float]
    server_urdf: str | None = None
    server_options: str = ""

    def server_args(self, data_path: Path | None = None) -> list[str]:
        """The server's command-line arguments that make it serve this arm."""
        if self.server_urdf is None:
            return []
        data = Path(data_path or pybullet_data.getDataPath())
        return ["--robot", f"{self.name}={data / self.server_urdf}{self.server_options}"]


_IIWA14 = Arm(
    # urdf/iiwa14.urdf: iiwa_link_ee is 0.045 m beyond link 7's frame along z (linkavoid.sim).
    name="iiwa14",
    urdf="kuka_iiwa/model.urdf",
    tip_link="lbr_iiwa_link_7",
    tip_offset=(0.0, 0.0, 0.045),
    postures=((0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0), (0.0, 0.5, 0.0, -1.8, 0.0, -0.6, 0.0)),
    scale=1.0,
    center=(0.6, 0.0, 0.45),
)
_XARM6 = Arm(
    name="xarm6",
    urdf="xarm/xarm6_robot.urdf",
    tip_link="link6",
    tip_offset=(0.0, 0.0, 0.0),
    postures=((0.0, 0.0, -1.0, 0.0, 1.0, 0.0), (0.0, 0.0, -1.0, 0.0, -0.5, 0.0)),
    scale=0.75,
    center=(0.45, 0.0, 0.35),
    server_urdf="xarm/xarm6_robot.urdf",
)
ARMS = {
    "iiwa14": _IIWA14,
    # The panda's "ready" posture (franka_ros); fingers closed, as PyBullet loads them.
    "panda": Arm(
        name="panda",
        urdf="franka_panda/panda.urdf",
        tip_link="panda_hand",
        tip_offset=(0.0, 0.0, 0.0),
        postures=(
            (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785),
            (0.0, 0.3, 0.0, -2.0, 0.0, 3.1, 0.785),
        ),
        scale=0.9,
        center=(0.5, 0.0, 0.4),
        server_urdf="franka_panda/panda.urdf",
        server_options=",tip=panda_hand",
    ),
    "xarm6": _XARM6,
    # PyBullet's own iiwa served from its description (the "iiwa14" row serves the project's
    # urdf/iiwa14.urdf capsules): its meshes are the service's model as well as the truth, and
    # its velocity limits are the description's 10 rad/s. lbr_iiwa_link_7 (the flange) is its
    # only leaf and has no tool frame beyond it. The same arm as "iiwa14": its postures and
    # scenes.
    "kuka_iiwa": dataclasses.replace(
        _IIWA14,
        name="kuka_iiwa",
        tip_offset=(0.0, 0.0, 0.0),
        server_urdf="kuka_iiwa/model.urdf",
        server_options=",tip=lbr_iiwa_link_7",
    ),
    # The xarm6 with its gripper, as shipped: the description has no frame between the fingers,
    # so the tip is the gripper's base (on the flange, where a user mounting a tool sets the
    # TCP from); the fingers (revolute joints past it) stay open at 0 and the service avoids
    # them where they stand. The same arm as "xarm6": its postures and scenes.
    "xarm6_gripper": dataclasses.replace(
        _XARM6,
        name="xarm6_gripper",
        urdf="xarm/xarm6_with_gripper.urdf",
        tip_link="xarm_gripper_base_link",
        server_urdf="xarm/xarm6_with_gripper.urdf",
        server_options=",tip=xarm_gripper_base_link",
    ),
}


class ArmWorld:
    """One arm in a PyBullet DIRECT world with box obstacles (no physics is stepped)."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        self.client = pybullet.connect(pybullet.DIRECT)
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self.robot = pybullet.loadURDF(arm.urdf, useFixedBase=True, physicsClientId=self.client)
        count = pybullet.getNumJoints(self.robot, physicsClientId=self.client)
        infos = [
            pybullet.getJointInfo(self.robot, j, physicsClientId=self.client) for j in range(count)
        ]
        self.link_names = [info[12].decode() for info in infos]
        movable = [j for j, info in enumerate(infos) if info[2] != pybullet.JOINT_FIXED]
        self.tip = self.link_names.index(arm.tip_link)
        # The arm's joints are the moving ones between the base and the tip, as the service's
        # chain has them; the fingers past the tip (the panda's prismatic ones, the xarm
        # gripper's revolute knuckles) stay at 0, where the service holds them too.
        path, link = set(), self.tip
        while link >= 0:
            path.add(link)
            link = infos[link][16]
        self.joints = [j for j in movable if j in path]
        self._columns = [movable.index(j) for j in self.joints]
        self._movable = len(movable)
        self.lower = np.array([infos[j][8] for j in self.joints])
        self.upper = np.array([infos[j][9] for j in self.joints])
        self.tip_offset = np.array(arm.tip_offset)
        self.postures = [np.array(p) for p in arm.postures]
        if any(len(p) != self.dof for p in self.postures):
            raise ValueError(f"{arm.name}: every posture needs {self.dof} values")
        self.boxes: list[Box] = []
        self._bodies: list[int] = []

    @property
    def dof(self) -> int:
        """Number of arm joints."""
        return len(self.joints)

    def close(self) -> None:
        """Disconnects PyBullet."""
        if pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)

    def __enter__(self) -> ArmWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_q(self, q: Array) -> None:
        """Puts the arm at `q`."""
        for j, value in zip(self.joints, q, strict=True):
            pybullet.resetJointState(self.robot, j, float(value), 0.0, physicsClientId=self.client)

    def end_effector(self) -> Array:
        """The end-effector position at the arm's configuration, m."""
        state = pybullet.getLinkState(
            self.robot, self.tip, computeForwardKinematics=1, physicsClientId=self.client
        )
        rotation = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]) + rotation @ self.tip_offset

    def jacobian(self, q: Array) -> Array:
        """The end effector's linear Jacobian (3 x dof, world) at `q` (the arm's configuration)."""
        full = np.zeros(self._movable)
        full[self._columns] = q
        zeros = [0.0] * self._movable
        linear, _ = pybullet.calculateJacobian(
            self.robot,
            self.tip,
            self.tip_offset.tolist(),
            full.tolist(),
            zeros,
            zeros,
            physicsClientId=self.client,
        )
        return np.array(linear)[:, self._columns]

    def set_boxes(self, boxes: Sequence[Box]) -> None:
        """Replaces the obstacle bodies (static boxes; no contact with the arm is simulated)."""
        for body in self._bodies:
            pybullet.removeBody(body, physicsClientId=self.client)
        self.boxes = list(boxes)
        self._bodies = []
        for box in self.boxes:
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_BOX,
                halfExtents=box.half_extents.tolist(),
                physicsClientId=self.client,
            )
            self._bodies.append(
                pybullet.createMultiBody(
                    0.0,
                    shape,
                    -1,
                    box.center.tolist(),
                    box.orientation.tolist(),
                    physicsClientId=self.client,
                )
            )

    def clearance(self, horizon: float = 0.3) -> tuple[float, str]:
        """Mesh truth: the smallest distance between any link and any box, m, and that link.

        Every link of the arm counts (the fixed base too: a scene never overlaps it at the
        start, and it cannot move). `horizon` caps the search: farther is reported as `horizon`.
        """
        best, link = horizon, ""
        for body in self._bodies:
            for point in pybullet.getClosestPoints(
                self.robot, body, horizon, physicsClientId=self.client
            ):
                if point[8] < best:
                    best = point[8]
                    link = "base" if point[3] < 0 else self.link_names[point[3]]
        return float(best), link

    def solve(self, position: Array, seed_q: Array, *, iterations: int = 200) -> Array | None:
        """A configuration with the end effector at `position` (DLS, pulled towards `seed_q`).

        Returns None when it does not converge to 1 mm within the joint limits (less 0.15 rad,
        outside the service's default position-limit margin of 0.1 rad).
        """
        lower, upper = self.lower + 0.15, self.upper - 0.15
        q = np.clip(seed_q, lower, upper)
        for _ in range(iterations):
            self.set_q(q)
            error = position - self.end_effector()
            if np.linalg.norm(error) < 1e-3:
                return q
            j_e = self.jacobian(q)
            j_pinv, _ = dls(j_e, 0.05, 0.05)
            null = np.eye(self.dof) - j_pinv @ j_e
            q = np.clip(
                q + j_pinv @ np.clip(error, -0.05, 0.05) + 0.1 * null @ (seed_q - q), lower, upper
            )
        return None

    def solve_clear(
        self, position: Array, rng: np.random.Generator, clearance: float, *, tries: int = 2
    ) -> Array | None:
        """[`solve`][] from each posture, then from perturbed ones, until `clearance` holds."""
        for k in range(tries):
            for posture in self.postures:
                seed_q = posture + (rng.uniform(-0.4, 0.4, self.dof) if k else 0.0)
                q = self.solve(position, seed_q)
                if q is not None and self.clearance()[0] >= clearance:
                    return q
        return None


# ----------------------------------------------------------------------------------------------
# Scenes and problems


def _yaw(angle: float) -> Array:
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def _rotate_z(angle: float, point: Array) -> Array:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * point[0] - s * point[1], s * point[0] + c * point[1], point[2]])


def point_box_distance(point: Array, box: Box) -> float:
    """Distance from `point` to the box (0 inside), m."""
    x, y, z, w = box.orientation
    rotation = np.array(pybullet.getMatrixFromQuaternion([x, y, z, w])).reshape(3, 3)
    local = rotation.T @ (point - box.center)
    return float(np.linalg.norm(np.maximum(np.abs(local) - box.half_extents, 0.0)))


@dataclass
class _Layout:
    """A scene in its own frame (x away from the robot, z up), with start and goal samplers."""

    boxes: list[tuple[Array, Array, float]]
    """(centre, half extents, yaw) in the scene frame."""
    goals: list[tuple[Array, Array]]
    """Regions (low corner, high corner) goals are drawn in."""
    starts: list[tuple[Array, Array]]
    """Regions starts are drawn in."""


def _shelves(rng: np.random.Generator, arm: Arm) -> _Layout:
    s = arm.scale
    front = arm.center[0] - rng.uniform(0.05, 0.15) * s
    depth = rng.uniform(0.28, 0.35) * s
    width = rng.uniform(0.5, 0.7) * s
    height = rng.uniform(0.28, 0.34) * s
    levels = 3
    bottom = arm.center[2] - 1.5 * height
    cx = front + depth / 2
    boxes = []
    for k in range(levels + 1):
        z = bottom + k * height
        boxes.append((np.array([cx, 0.0, z]), np.array([depth / 2, width / 2, BOARD / 2]), 0.0))
    top = bottom + levels * height
    mid_z = 0.5 * (bottom + top)
    for side in (-1.0, 1.0):
        boxes.append(
            (
                np.array([cx, side * (width / 2 + BOARD / 2), mid_z]),
                np.array([depth / 2, BOARD / 2, (top - bottom) / 2 + BOARD / 2]),
                0.0,
            )
        )
    boxes.append(
        (
            np.array([front + depth + BOARD / 2, 0.0, mid_z]),
            np.array([BOARD / 2, width / 2 + BOARD, (top - bottom) / 2 + BOARD / 2]),
            0.0,
        )
    )
    compartments = [
        (
            np.array([front + 0.05 * s, -width / 2 + 0.08, bottom + k * height + 0.07]),
            np.array([front + 0.16 * s, width / 2 - 0.08, bottom + (k + 1) * height - 0.07]),
        )
        for k in range(levels)
    ]
    outside = (
        np.array([front - 0.3 * s, -width / 2, bottom + 0.1]),
        np.array([front - 0.12 * s, width / 2, top - 0.1]),
    )
    return _Layout(boxes, goals=compartments, starts=[outside, *compartments])


def _tunnel(rng: np.random.Generator, arm: Arm) -> _Layout:
    s = arm.scale
    mouth = arm.center[0] - rng.uniform(0.0, 0.1) * s
    length = rng.uniform(0.25, 0.4) * s
    inner_w = rng.uniform(0.32, 0.4) * s
    inner_h = rng.uniform(0.3, 0.38) * s
    floor = arm.center[2] - rng.uniform(0.15, 0.25) * s
    cx = mouth + length / 2
    slab = np.array([length / 2, inner_w / 2 + BOARD, BOARD / 2])
    boxes = [
        (np.array([cx, 0.0, floor - BOARD / 2]), slab, 0.0),
        (np.array([cx, 0.0, floor + inner_h + BOARD / 2]), slab, 0.0),
    ]
    for side in (-1.0, 1.0):
        boxes.append(
            (
                np.array([cx, side * (inner_w / 2 + BOARD / 2), floor + inner_h / 2]),
                np.array([length / 2, BOARD / 2, inner_h / 2]),
                0.0,
            )
        )
    inside = (
        np.array([mouth + 0.2 * length, -inner_w / 2 + 0.07, floor + 0.07]),
        np.array([mouth + 0.6 * length, inner_w / 2 - 0.07, floor + inner_h - 0.07]),
    )
    outside = (
        np.array([mouth - 0.25 * s, -0.35 * s, floor - 0.05]),
        np.array([mouth - 0.1 * s, 0.35 * s, floor + inner_h + 0.25 * s]),
    )
    return _Layout(boxes, goals=[inside], starts=[outside])


def _table(rng: np.random.Generator, arm: Arm) -> _Layout:
    s = arm.scale
    near, far = 0.3 * s, arm.center[0] + 0.4 * s
    top = arm.center[2] - rng.uniform(0.2, 0.32) * s
    boxes = [
        (
            np.array([(near + far) / 2, 0.0, top - BOARD / 2]),
            np.array([(far - near) / 2, 0.45 * s, BOARD / 2]),
            0.0,
        )
    ]
    goals = []
    for _ in range(int(rng.integers(3, 7))):
        half = np.array([rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.08), rng.uniform(0.04, 0.12)])
        center = np.array(
            [rng.uniform(near + 0.15 * s, far - 0.1), rng.uniform(-0.35, 0.35) * s, top + half[2]]
        )
        boxes.append((center, half, float(rng.uniform(-math.pi, math.pi))))
        reach = half[:2].max() + 0.12
        goals.append(
            (
                center + np.array([-reach, -reach, -half[2] + 0.06]),
                center + np.array([reach, reach, half[2] + 0.1]),
            )
        )
    starts = [
        (
            np.array([near + 0.1 * s, -0.35 * s, top + 0.15 * s]),
            np.array([far - 0.1, 0.35 * s, top + 0.4 * s]),
        )
    ]
    return _Layout(boxes, goals=goals, starts=starts)


_LAYOUTS = {"shelves": _shelves, "tunnel": _tunnel, "table": _table}


@dataclass
class Problem:
    """One start/goal problem in one scene."""

    seed: int
    scene: str
    boxes: list[Box]
    start_q: Array
    start: Array
    goal: Array
    goal_q: Array | None = None
    """The collision-free configuration solved at the goal (its orientation is the pose
    benchmark's goal orientation)."""


def _draw(rng: np.random.Generator, regions: Sequence[tuple[Array, Array]]) -> Array:
    low, high = regions[int(rng.integers(len(regions)))]
    return rng.uniform(low, high)


def make_problem(world: ArmWorld, seed: int, *, attempts: int = 1000) -> Problem:
    """The seeded problem `seed`: scene `SCENES[seed % 3]`, its layout, start and goal.

    Scenes are redrawn until a goal point lies within [`GOAL_POINT_CLEARANCE`][] of the boxes
    with the arm solved there keeping [`GOAL_CLEARANCE`][], and a start at least 0.2 m from it
    has the arm keeping [`START_CLEARANCE`][] (meshes).

    Raises:
        RuntimeError: when no such problem is found in `attempts` draws.
    """
    scene = SCENES[seed % len(SCENES)]
    rng = np.random.default_rng(seed)
    arm = world.arm
    for _ in range(attempts):
        layout = _LAYOUTS[scene](rng, arm)
        azimuth = float(rng.uniform(-0.5, 0.5))
        boxes = [
            Box(_rotate_z(azimuth, c), h, orientation=_yaw(azimuth + yaw))
            for c, h, yaw in layout.boxes
        ]
        world.set_boxes(boxes)
        goal = _rotate_z(azimuth, _draw(rng, layout.goals))
        nearest = min(point_box_distance(goal, b) for b in boxes)
        if not GOAL_POINT_CLEARANCE[0] <= nearest <= GOAL_POINT_CLEARANCE[1]:
            continue
        goal_q = world.solve_clear(goal, rng, GOAL_CLEARANCE)
        if goal_q is None:
            continue
        for _ in range(5):
            start = _rotate_z(azimuth, _draw(rng, layout.starts))
            if np.linalg.norm(start - goal) < 0.2:
                continue
            if min(point_box_distance(start, b) for b in boxes) < 0.04:
                continue
            start_q = world.solve_clear(start, rng, START_CLEARANCE)
            if start_q is not None:
                return Problem(
                    seed, scene, boxes, start_q, world.end_effector(), goal, goal_q=goal_q
                )
    raise RuntimeError(f"{arm.name}: no {scene} problem for seed {seed} in {attempts} draws")


# ----------------------------------------------------------------------------------------------
# Rows, runs and the table


@dataclass(frozen=True)
class Row:
    """One controller row: how the service is asked.

    Attributes:
        name: the row's label.
        params: the parameter overrides sent with every step.
        avoid: send the obstacles (False: the task alone, a plain pseudo-inverse).
    """

    name: str
    params: Params | None
    avoid: bool


ROWS = (
    Row("plain pseudo-inverse", Params(safety_layer=False), avoid=False),
    Row("eq. 26, safety layer off", Params(safety_layer=False), avoid=True),
    Row("eq. 26 + safety layer", Params(safety_layer=True), avoid=True),
)
"""The table's rows: no avoidance (the task alone, the report's limit scaling), the report's
eq. 26 (docs/step.md sections 6-7), and eq. 26 with the safety layer (section 8)."""


@dataclass
class RunRecord:
    """What one run of one row on one problem did."""

    row: str
    seed: int
    scene: str
    reached: bool
    time_to_goal: float
    """s; NaN if the goal was not reached."""
    min_clearance: float
    """Mesh truth, m (negative: penetration depth)."""
    closest_link: str
    """The link at the smallest clearance."""
    collision_link: str | None
    """The link of the first step in contact, if any."""
    collision_status: StepStatus | None
    """The service's status at that step."""
    over_limits: bool
    """A joint left its position limits by more than [`LIMIT_TOLERANCE`][]."""
    final_error: float
    """Distance from the end effector to the goal at the end, m."""
    final_status: StepStatus | None
    """The service's status at the last step."""
    step_ms: list[float] = field(default_factory=list)

    @property
    def collided(self) -> bool:
        """True when a link touched a box (mesh distance <= 0)."""
        return self.min_clearance <= 0.0


def _task_velocity(x_e: Array, goal: Array) -> Array:
    """`xdot_e = K (g - x_e)`, saturated at `v_e` (eq. 7 with the service's defaults)."""
    force = float(DEFAULT_PARAMS.attractive_gain or 0) * (goal - x_e)
    size = float(np.linalg.norm(force))
    v_e = float(DEFAULT_PARAMS.max_end_effector_speed or 0)
    return force * min(1.0, v_e / size) if size > 0.0 else force


def run_problem(
    world: ArmWorld,
    session: object,
    problem: Problem,
    row: Row,
    *,
    dt: float = 0.01,
    duration: float = 6.0,
    tolerance: float = 0.01,
) -> RunRecord:
    """Runs one row on one problem until the goal is within `tolerance` or `duration` is over."""
    world.set_boxes(problem.boxes)
    obstacles = problem.boxes if row.avoid else []
    q = problem.start_q.copy()
    best, closest = math.inf, ""
    collision_link: str | None = None
    collision_status: StepStatus | None = None
    status: StepStatus | None = None
    excess = -math.inf
    step_ms: list[float] = []
    steps = round(duration / dt)
    reached_at = math.nan
    error = math.inf
    for k in range(steps + 1):
        world.set_q(q)
        clearance, link = world.clearance()
        if clearance < best:
            best, closest = clearance, link
        if clearance <= 0.0 and collision_link is None:
            collision_link, collision_status = link, status
        excess = max(excess, float(np.max(np.maximum(world.lower - q, q - world.upper))))
        x_e = world.end_effector()
        error = float(np.linalg.norm(x_e - problem.goal))
        if error < tolerance:
            reached_at = k * dt
            break
        if k == steps:
            break
        velocity = _task_velocity(x_e, problem.goal)
        started = time.perf_counter()
        result = session.step(q, obstacles, velocity=velocity, params=row.params)  # type: ignore[attr-defined]
        step_ms.append((time.perf_counter() - started) * 1e3)
        status = result.status
        q = q + result.qdot * dt
    return RunRecord(
        row=row.name,
        seed=problem.seed,
        scene=problem.scene,
        reached=not math.isnan(reached_at),
        time_to_goal=reached_at,
        min_clearance=best,
        closest_link=closest,
        collision_link=collision_link,
        collision_status=collision_status,
        over_limits=excess > LIMIT_TOLERANCE,
        final_error=error,
        final_status=status,
        step_ms=step_ms,
    )


@dataclass(frozen=True)
class ClutterRow:
    """One row's figures over the problems."""

    controller: str
    runs: int
    collision_free: int
    reached: int
    reached_collision_free: int
    """Runs that reached the goal with no link in a box on the way: the benchmark's success
    (a run that reached its goal through a box did not succeed)."""
    median_time_to_goal: float
    """Over the runs that reached the goal, s."""
    worst_clearance: float
    """The smallest mesh clearance over every run, m."""
    ms_per_step: float
    """Median wall time of one service call (round trip), ms."""
    over_limits: int
    collision_links: dict[str, int]
    collision_statuses: dict[str, int]


def summarize(records: Sequence[RunRecord], rows: Sequence[Row]) -> list[ClutterRow]:
    """The table's rows from the runs' records."""
    out = []
    for row in rows:
        runs = [r for r in records if r.row == row.name]
        times = [r.time_to_goal for r in runs if r.reached]
        steps = [ms for r in runs for ms in r.step_ms]
        collided = [r for r in runs if r.collided]
        out.append(
            ClutterRow(
                controller=row.name,
                runs=len(runs),
                collision_free=len(runs) - len(collided),
                reached=sum(r.reached for r in runs),
                reached_collision_free=sum(r.reached and not r.collided for r in runs),
                median_time_to_goal=statistics.median(times) if times else math.nan,
                worst_clearance=min((r.min_clearance for r in runs), default=math.nan),
                ms_per_step=statistics.median(steps) if steps else math.nan,
                over_limits=sum(r.over_limits for r in runs),
                collision_links=dict(Counter(r.collision_link or "" for r in collided)),
                collision_statuses=dict(
                    Counter(
                        r.collision_status.name if r.collision_status else "-" for r in collided
                    )
                ),
            )
        )
    return out


def format_clutter_table(rows: Sequence[ClutterRow]) -> str:
    """The benchmark's table, as Markdown, and the links and statuses at the collisions."""
    lines = [
        "| controller | runs | collision-free | reached | reached and collision-free "
        "| median time to reach (s) | worst clearance (mm) | ms per step | over joint limits |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.controller} | {r.runs} | {r.collision_free / r.runs:.0%} "
            f"| {r.reached / r.runs:.0%} | {r.reached_collision_free / r.runs:.0%} "
            f"| {r.median_time_to_goal:.2f} "
            f"| {r.worst_clearance * 1e3:+.1f} | {r.ms_per_step:.3f} "
            f"| {r.over_limits / r.runs:.0%} |"
        )
    for r in rows:
        if r.collision_links:
            links = ", ".join(f"{k} {v}" for k, v in sorted(r.collision_links.items()))
            statuses = ", ".join(f"{k} {v}" for k, v in sorted(r.collision_statuses.items()))
            lines.append(f"\n{r.controller}: first contact by link: {links}; status: {statuses}")
    return "\n".join(lines)


def format_by_scene(records: Sequence[RunRecord], rows: Sequence[Row]) -> str:
    """Collision-free, reached, and reached collision-free per scene and row, as Markdown."""
    lines = [
        "| scene | " + " | ".join(r.name for r in rows) + " |",
        "|---|" + "---:|" * len(rows),
    ]
    for scene in SCENES:
        cells = []
        for row in rows:
            runs = [r for r in records if r.row == row.name and r.scene == scene]
            free = sum(not r.collided for r in runs)
            reached = sum(r.reached for r in runs)
            success = sum(r.reached and not r.collided for r in runs)
            cells.append(
                f"{free}/{len(runs)} free, {reached}/{len(runs)} reached, "
                f"{success}/{len(runs)} reached and free"
            )
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run_benchmark(
    world: ArmWorld,
    session: object,
    n: int,
    *,
    seed: int = 0,
    rows: Sequence[Row] | None = None,
    dt: float = 0.01,
    duration: float = 6.0,
    progress: bool = False,
) -> tuple[list[ClutterRow], list[RunRecord], list[Problem]]:
    """Problems `seed .. seed + n - 1`, each run with every row.

    Returns:
        The table's rows, every run's record and the problems.
    """
    rows = list(rows or ROWS)
    problems: dict[int, Problem] = {}
    records = []
    for problem, row in _problems_and_rows(world, n, seed, rows, progress):
        problems.setdefault(problem.seed, problem)
        records.append(run_problem(world, session, problem, row, dt=dt, duration=duration))
    return summarize(records, rows), records, list(problems.values())


def _problems_and_rows(
    world: ArmWorld, n: int, seed: int, rows: Sequence[_RowT], progress: bool
) -> Iterator[tuple[Problem, _RowT]]:
    """Problems `seed .. seed + n - 1`, each with every row in turn, under a progress bar.

    The problems are made one at a time: the stream then never idles for the server's idle
    timeout (making all 100 first took longer than its 30 s on a busy machine).
    """
    from tqdm import tqdm

    with tqdm(total=n * len(rows), desc=world.arm.name, unit="run", disable=not progress) as bar:
        for i in range(n):
            problem = make_problem(world, seed + i)
            for row in rows:
                yield problem, row
                bar.update()


# ----------------------------------------------------------------------------------------------
# The pose benchmark: the same problems, the goal given as a pose


POSE_POSITION_TOLERANCE = 0.01
"""m: a goal pose is reached within this distance..."""
POSE_ANGLE_TOLERANCE = 0.05
"""rad: ...and this angle."""

POSE_ROWS = (("full pose", "full"), ("position only", "position"))
"""The pose table's rows: the goal pose task on all six rows, and on the three linear ones (the
goal task: the orientation left to the avoidance)."""


@dataclass
class PoseRecord:
    """What one goal-pose run did."""

    row: str
    seed: int
    scene: str
    reached: bool
    """Within [`POSE_POSITION_TOLERANCE`][] and [`POSE_ANGLE_TOLERANCE`][]."""
    position_reached: bool
    """Within [`POSE_POSITION_TOLERANCE`][] at some step."""
    time_to_goal: float
    """s, to the pose; NaN if not reached."""
    min_clearance: float
    """Mesh truth, m."""
    final_error: float
    """m."""
    final_angle: float
    """rad."""

    @property
    def collided(self) -> bool:
        """True when a link touched a box (mesh distance <= 0)."""
        return self.min_clearance <= 0.0


def _rotation(world: ArmWorld) -> Array:
    """PyBullet's orientation of the tip link at the arm's configuration (3 x 3)."""
    state = pybullet.getLinkState(
        world.robot, world.tip, computeForwardKinematics=1, physicsClientId=world.client
    )
    return np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)


def _angle(r1: Array, r2: Array) -> float:
    """The angle of `r1 r2^T`, rad."""
    return float(np.arccos(np.clip((np.trace(r1 @ r2.T) - 1.0) / 2.0, -1.0, 1.0)))


def run_pose_problem(
    world: ArmWorld,
    session: object,
    problem: Problem,
    row: tuple[str, str],
    *,
    dt: float = 0.01,
    duration: float = 6.0,
) -> PoseRecord:
    """Runs the goal pose task on one problem (the goal orientation: the tip's at `goal_q`).

    The goal orientation is the core's end-effector frame at `goal_q` (as the service reports
    it); the errors are measured with PyBullet, the angle as that of the tip link's rotation
    relative to its rotation at `goal_q` (which does not depend on how the tip frame is fixed to
    the link).
    """
    assert problem.goal_q is not None
    name, rows = row
    world.set_boxes(problem.boxes)
    world.set_q(problem.goal_q)
    goal_rotation = _rotation(world)
    at_goal = session.step(problem.goal_q, velocity=[0.0, 0.0, 0.0])  # type: ignore[attr-defined]
    pose = np.concatenate([problem.goal, at_goal.end_effector_pose[3:]])
    q = problem.start_q.copy()
    best = math.inf
    reached_at, position_reached = math.nan, False
    error, angle = math.inf, math.inf
    steps = round(duration / dt)
    for k in range(steps + 1):
        world.set_q(q)
        best = min(best, world.clearance()[0])
        error = float(np.linalg.norm(world.end_effector() - problem.goal))
        angle = _angle(_rotation(world), goal_rotation)
        position_reached |= error < POSE_POSITION_TOLERANCE
        if error < POSE_POSITION_TOLERANCE and angle < POSE_ANGLE_TOLERANCE:
            reached_at = k * dt
            break
        if k == steps:
            break
        result = session.step(q, problem.boxes, pose=pose, rows=rows)  # type: ignore[attr-defined]
        q = q + result.qdot * dt
    return PoseRecord(
        row=name,
        seed=problem.seed,
        scene=problem.scene,
        reached=not math.isnan(reached_at),
        position_reached=position_reached,
        time_to_goal=reached_at,
        min_clearance=best,
        final_error=error,
        final_angle=angle,
    )


def run_pose_benchmark(
    world: ArmWorld, session: object, n: int, *, seed: int = 0, progress: bool = False
) -> list[PoseRecord]:
    """Problems `seed .. seed + n - 1`, each run with every row of [`POSE_ROWS`][]."""
    return [
        run_pose_problem(world, session, problem, row)
        for problem, row in _problems_and_rows(world, n, seed, POSE_ROWS, progress)
    ]


def format_pose_table(records: Sequence[PoseRecord]) -> str:
    """Markdown: per row, pose reached, position reached, collision-free, median time."""
    lines = [
        "| task rows | pose reached (1 cm, 0.05 rad) | position reached (1 cm) "
        "| collision-free | median time to the pose (s) | median final angle (rad) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, _ in POSE_ROWS:
        runs = [r for r in records if r.row == name]
        times = [r.time_to_goal for r in runs if r.reached]
        lines.append(
            f"| {name} | {sum(r.reached for r in runs) / len(runs):.0%} "
            f"| {sum(r.position_reached for r in runs) / len(runs):.0%} "
            f"| {sum(not r.collided for r in runs) / len(runs):.0%} "
            f"| {statistics.median(times) if times else math.nan:.2f} "
            f"| {statistics.median(r.final_angle for r in runs):.3f} |"
        )
    return "\n".join(lines)
