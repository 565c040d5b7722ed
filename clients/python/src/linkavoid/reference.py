"""An independent numpy implementation of the step: the test oracle and the baseline.

Written from the report (`shared/reference/collision-avoidance-potential-field.md`, eq. 5-10 and
20-26) and from the step's specification `docs/step.md` (the multi-point form, its damping,
fade-in weights, priority swap and limits), not from the Rust code:

- kinematics and Jacobians are computed here from the URDF's joint origins and axes (the default,
  numpy alone), or taken from PyBullet (`getLinkState`, `calculateJacobian`) with
  `kinematics="pybullet"`, which needs the `sim` extra (`pip install linkavoid[sim]`);
- distances between the robot's capsules and sphere obstacles are computed in closed form here
  (segment-point), not by parry.

Only sphere obstacles are supported (the closed form above); others raise `NotImplementedError`.
Link indices follow the service: 0 is the base, link `k` is PyBullet's link `k - 1`, and the
fixed end-effector frame `iiwa_link_ee` is merged into the last link.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from linkavoid.types import (
    ActivePoint,
    ArrayLike,
    AvoidanceMode,
    Obstacle,
    Params,
    Proximity,
    Sphere,
    StepResult,
    StepStatus,
    as_obstacle_list,
    vec3,
)

__all__ = [
    "DEFAULT_PARAMS",
    "FADE_FRACTION",
    "FEASIBILITY_TOLERANCE",
    "LIMIT_PUSH_SPEED",
    "RANK_TOLERANCE",
    "STUCK_FLOOR",
    "STUCK_RATIO",
    "UNLIMITED_JOINT_SPEED",
    "VIOLATION_WEIGHT",
    "CapsuleShape",
    "InfeasibleQpError",
    "ReferenceModel",
    "default_urdf",
    "dls",
    "end_effector_velocity",
    "fade_weight",
    "link_point_jacobian",
    "link_repulsion_speed",
    "safety_qp",
    "solve_qp",
]

Array = npt.NDArray[np.float64]

# docs/step.md section 0: the defaults and the fixed constants.
DEFAULT_PARAMS = Params(
    influence_distance=0.2,
    link_gain=2e-5,
    link_rate=1.0,
    max_repulsion_speed=0.5,
    critical_distance=0.02,
    attractive_gain=2.0,
    end_effector_repulsive_gain=0.0005,
    max_end_effector_speed=0.3,
    damping=0.05,
    singular_value_threshold=0.05,
    mode=AvoidanceMode.ALL_LINKS,
    velocity_limit_fraction=1.0,
    position_limit_margin=0.1,
    safety_layer=True,
    damper_gain=2.0,
    stopping_distance=0.005,
    goal_repulsion_exponent=2.0,
    orientation_gain=2.0,
    max_end_effector_angular_speed=1.0,
)
FADE_FRACTION = 0.5
LIMIT_PUSH_SPEED = 0.5
STUCK_RATIO = 0.01
STUCK_FLOOR = 1e-9
RANK_TOLERANCE = 1e-12
UNLIMITED_JOINT_SPEED = 1.0
VIOLATION_WEIGHT = 1e8
FEASIBILITY_TOLERANCE = 1e-12


def default_urdf() -> Path:
    """The shipped iiwa14 description (`urdf/iiwa14.urdf` of the repository, in the package)."""
    return Path(__file__).resolve().parent / "data" / "iiwa14.urdf"


def _pybullet():  # noqa: ANN202 (the module)
    """PyBullet, from the `sim` extra."""
    try:
        import pybullet
    except ImportError as error:
        raise ImportError(
            "kinematics='pybullet' needs PyBullet: pip install 'linkavoid[sim]'"
        ) from error
    return pybullet


# ----------------------------------------------------------------------------------------------
# The fields (eq. 5-10, 20-22) and the linear algebra (docs/step.md sections 3-5)


def end_effector_velocity(
    x_e: Array, goal: Array, spheres: Sequence[Sphere], params: Params
) -> Array:
    """`xdot_e` from a goal: attraction (eq. 7) plus bounded repulsion (eq. 8-10), saturated.

    `F = K_att (g - x_e) + sum_i sigma m_e(d_i) u_i`, `xdot_e = F min(1, v_e / |F|)`, with
    `m_e(d) = min(K_obst (1/d - 1/p0) / d^2, v_e)` inside the influence distance and
    `sigma = min(1, |x_e - g| / p0)^n_g` (Ge & Cui's scaling near the goal; docs/step.md
    section 3.1).
    """
    p0 = _f(params.influence_distance)
    v_e = _f(params.max_end_effector_speed)
    k_obst = _f(params.end_effector_repulsive_gain)
    force = _f(params.attractive_gain) * (goal - x_e)
    sigma = min(1.0, float(np.linalg.norm(goal - x_e)) / p0) ** _f(params.goal_repulsion_exponent)
    for sphere in spheres:
        offset = x_e - sphere.center
        norm = float(np.linalg.norm(offset))
        if norm == 0.0:
            continue  # at the centre: no direction
        d = norm - sphere.radius
        if d >= p0:
            magnitude = 0.0
        elif d > 0.0:
            magnitude = min(k_obst * (1.0 / d - 1.0 / p0) / d**2, v_e)
        else:
            magnitude = v_e
        force = force + (sigma * magnitude) * offset / norm
    size = float(np.linalg.norm(force))
    if size == 0.0:
        return np.zeros(3)
    return force * min(1.0, v_e / size)


def link_repulsion_speed(p: float, params: Params) -> float:
    """`m(p)`: the bounded speed of eq. 21-22, `min(gamma eta (1/p - 1/p0) / p^2, v_rep)`."""
    p0 = _f(params.influence_distance)
    v_rep = _f(params.max_repulsion_speed)
    if p >= p0:
        return 0.0
    if p <= 0.0:
        return v_rep
    return min(_f(params.link_rate) * _f(params.link_gain) * (1.0 / p - 1.0 / p0) / p**2, v_rep)


def fade_weight(p: float, p0: float) -> float:
    """Smoothstep fade-in over the outer band `FADE_FRACTION * p0` (docs/step.md section 4)."""
    t = min(max((p0 - p) / (FADE_FRACTION * p0), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


def dls(matrix: Array, lam_max: float, eps: float) -> tuple[Array, float]:
    """Damped least-squares pseudo-inverse and its damping `lam` (docs/step.md section 5).

    The damping grows as the smallest singular value `s_min` falls below `eps`:
    `lam^2 = (1 - (s_min/eps)^2) lam_max^2`.
    """
    rows, cols = matrix.shape
    if rows == 0:
        return np.zeros((cols, 0)), 0.0
    gram = matrix @ matrix.T if rows <= cols else matrix.T @ matrix
    s_min = math.sqrt(max(0.0, float(np.linalg.eigvalsh(gram)[0])))
    lam2 = (1.0 - (s_min / eps) ** 2) * lam_max**2 if s_min < eps else 0.0
    if rows <= cols:
        inverse = matrix.T @ np.linalg.inv(gram + lam2 * np.eye(rows))
    else:
        inverse = np.linalg.inv(gram + lam2 * np.eye(cols)) @ matrix.T
    return inverse, math.sqrt(lam2)


def _f(value: float | None) -> float:
    if value is None:
        raise ValueError("reference: every parameter must be set (merge with DEFAULT_PARAMS)")
    return float(value)


# ----------------------------------------------------------------------------------------------
# The robot in PyBullet, with our capsules read from the URDF


@dataclass(frozen=True)
class CapsuleShape:
    """A capsule of the URDF: `linkMshape` as (position, 3x3 rotation), segment along its z."""

    link: int
    position: Array
    rotation: Array
    half_length: float
    radius: float


def _rpy_matrix(rpy: Sequence[float]) -> Array:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def _axis_angle(axis: Array, angle: float) -> Array:
    """Rotation by `angle` about the unit `axis` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _chain(root: ET.Element) -> list[tuple[str, str, str]]:
    """(name, type, child link) of every joint from the root link to the tip, in order."""
    joints = root.findall("joint")
    children = {j.find("child").get("link") for j in joints}  # type: ignore[union-attr]
    link = next(
        name
        for element in root.findall("link")
        if (name := element.get("name", "")) not in children
    )
    chain = []
    while True:
        below = [j for j in joints if j.find("parent").get("link") == link]  # type: ignore[union-attr]
        if not below:
            return chain
        if len(below) > 1:
            raise NotImplementedError(f"link {link}: the reference takes a serial chain only")
        joint = below[0]
        link = joint.find("child").get("link")  # type: ignore[union-attr]
        chain.append((joint.get("name", ""), joint.get("type", ""), link))


def _floats_attr(element: ET.Element | None, name: str, default: str) -> list[float]:
    text = default if element is None else element.get(name, default)
    return [float(v) for v in text.split()]


class ReferenceModel:
    """The iiwa14 of `urdf/iiwa14.urdf` in its own PyBullet DIRECT client.

    Args:
        urdf: the robot description (default [`default_urdf`][]).
        kinematics: `"numpy"` (default): link frames and Jacobians computed here in double
            precision from the URDF's joint origins and axes; `"pybullet"`: from PyBullet's
            `getLinkState` and `calculateJacobian`. PyBullet keeps the URDF's origins in single
            precision (0.1575 m becomes 0.15749999881 m), which alone moves `qdot` by up to
            ~1e-5 rad/s; the two are checked against each other in `tests/test_reference.py`.
    """

    def __init__(self, urdf: Path | None = None, *, kinematics: str = "numpy") -> None:
        if kinematics not in ("numpy", "pybullet"):
            raise ValueError(f"kinematics: 'numpy' or 'pybullet', got {kinematics!r}")
        self.kinematics = kinematics
        self._q = np.zeros(0)
        self.last_safety_rule = 0
        self.urdf = Path(urdf or default_urdf())
        root = ET.parse(self.urdf).getroot()
        # The serial chain from the root link, every joint in order (fixed ones too): PyBullet
        # numbers its joints (and their child links) the same way.
        chain = _chain(root)
        self.joint_indices = [k for k, (_, kind, _) in enumerate(chain) if kind != "fixed"]
        self.joint_names = [chain[k][0] for k in self.joint_indices]
        self.link_names = ["base"] + [child for _, _, child in chain]
        self.dof = len(self.joint_indices)
        # PyBullet link of the end effector: the fixed child of the last joint.
        self.ee_link = next(k for k, (_, _, child) in enumerate(chain) if child == "iiwa_link_ee")
        self.client: int | None = None
        if kinematics == "pybullet":
            pb = _pybullet()
            self.client = pb.connect(pb.DIRECT)
            self.body = pb.loadURDF(str(self.urdf), useFixedBase=True, physicsClientId=self.client)
            names = [
                pb.getJointInfo(self.body, j, physicsClientId=self.client)[1].decode()
                for j in range(pb.getNumJoints(self.body, physicsClientId=self.client))
            ]
            if names != [name for name, _, _ in chain]:
                raise ValueError(f"{self.urdf}: PyBullet orders the joints as {names}")
        self._parse_urdf(root)

    def _parse_urdf(self, root: ET.Element) -> None:
        lower, upper, velocity = [], [], []
        for name in self.joint_names:
            joint = root.find(f"joint[@name='{name}']")
            limit = joint.find("limit") if joint is not None else None
            if limit is None:
                raise ValueError(f"{self.urdf}: joint {name} has no <limit>")
            lower.append(float(limit.get("lower", "-inf")))
            upper.append(float(limit.get("upper", "inf")))
            velocity.append(float(limit.get("velocity", "inf")))
        self.lower = np.array(lower)
        self.upper = np.array(upper)
        self.velocity_limits = np.array(velocity)
        self._origins: list[tuple[Array, Array]] = []
        self._axes: list[Array] = []
        for name in self.joint_names:
            joint = root.find(f"joint[@name='{name}']")
            origin = joint.find("origin") if joint is not None else None
            axis = joint.find("axis") if joint is not None else None
            self._origins.append(
                (
                    np.array(_floats_attr(origin, "xyz", "0 0 0")),
                    _rpy_matrix(_floats_attr(origin, "rpy", "0 0 0")),
                )
            )
            direction = np.array(_floats_attr(axis, "xyz", "1 0 0"))
            self._axes.append(direction / np.linalg.norm(direction))
        ee_joint = next(
            j
            for j in root.findall("joint")
            if j.find("child").get("link") == "iiwa_link_ee"  # type: ignore[union-attr]
        )
        ee_origin = ee_joint.find("origin")
        self._ee_offset = np.array(_floats_attr(ee_origin, "xyz", "0 0 0"))
        # Service link k <- URDF link of PyBullet link k - 1 (base: k = 0).
        urdf_link_names = [root.find("link").get("name")] + [  # type: ignore[union-attr]
            self.link_names[j + 1] for j in self.joint_indices
        ]
        self.shapes: list[CapsuleShape] = []
        for k, link_name in enumerate(urdf_link_names):
            link = root.find(f"link[@name='{link_name}']")
            for collision in link.findall("collision") if link is not None else []:
                capsule = collision.find("geometry/capsule")
                if capsule is None:
                    raise NotImplementedError(f"{link_name}: only capsule collision shapes")
                origin = collision.find("origin")
                self.shapes.append(
                    CapsuleShape(
                        link=k,
                        position=np.array(_floats_attr(origin, "xyz", "0 0 0")),
                        rotation=_rpy_matrix(_floats_attr(origin, "rpy", "0 0 0")),
                        half_length=float(capsule.get("length", "0")) / 2.0,
                        radius=float(capsule.get("radius", "0")),
                    )
                )

    def close(self) -> None:
        """Disconnects the PyBullet client (if any)."""
        if self.client is not None:
            pb = _pybullet()
            if pb.isConnected(self.client):
                pb.disconnect(self.client)
            self.client = None

    # -- kinematics --------------------------------------------------------------------------

    def set_q(self, q: Array) -> None:
        """Puts the robot (and the PyBullet body, in that mode) at `q`."""
        self._q = np.array(q, dtype=np.float64)
        if self._q.shape != (self.dof,):
            raise ValueError(f"q: expected {self.dof} values, got {self._q.size}")
        if self.kinematics == "numpy":
            self._numpy_frames()
            return
        pb = _pybullet()
        for j, value in zip(self.joint_indices, q, strict=True):
            pb.resetJointState(self.body, j, float(value), physicsClientId=self.client)

    def _numpy_frames(self) -> None:
        """Forward kinematics in double precision.

        `worldMlink_k = worldMlink_(k-1) origin_k Rot(axis_k, q_k)`; joint `k`'s world origin
        and axis are kept for the Jacobians.
        """
        position, rotation = np.zeros(3), np.eye(3)
        self._frames = [(position, rotation)]
        self._joint_origins: list[Array] = []
        self._joint_axes: list[Array] = []
        for (xyz, rpy), axis, value in zip(self._origins, self._axes, self._q, strict=True):
            position = position + rotation @ xyz
            rotation = rotation @ rpy
            self._joint_origins.append(position)
            self._joint_axes.append(rotation @ axis)
            rotation = rotation @ _axis_angle(axis, float(value))
            self._frames.append((position, rotation))

    def link_frames(self) -> list[tuple[Array, Array]]:
        """`worldMlink` (position, rotation) of every service link at the current q."""
        if self.kinematics == "numpy":
            return list(self._frames)
        pb = _pybullet()
        frames = [(np.zeros(3), np.eye(3))]
        states = pb.getLinkStates(
            self.body, self.joint_indices, computeForwardKinematics=1, physicsClientId=self.client
        )
        for state in states:
            frames.append((np.array(state[4]), self._rotation(state[5])))
        return frames

    def end_effector_position(self) -> Array:
        """World position of `iiwa_link_ee` at the current q."""
        if self.kinematics == "numpy":
            position, rotation = self._frames[-1]
            return position + rotation @ self._ee_offset
        pb = _pybullet()
        state = pb.getLinkState(
            self.body, self.ee_link, computeForwardKinematics=1, physicsClientId=self.client
        )
        return np.array(state[4])

    def _rotation(self, quaternion: Sequence[float]) -> Array:
        return np.array(_pybullet().getMatrixFromQuaternion(quaternion)).reshape(3, 3)

    def jacobian(self, pybullet_link: int, point: Array, q: Array) -> Array:
        """Linear Jacobian (3 x n, world frame) of world `point` fixed to a PyBullet link.

        `calculateJacobian` takes the point in the link's URDF frame (checked against finite
        differences in `tests/test_reference.py`: with this PyBullet it is the link frame, not
        the centre-of-mass frame), so the world point is expressed in that frame first. The body
        must be at `q` (see `set_q`).
        """
        if self.kinematics == "numpy":
            # The geometric Jacobian: column j = axis_j x (point - origin_j) for the joints
            # that move the link (PyBullet link i is moved by joints 0..i).
            jacobian = np.zeros((3, self.dof))
            for j in range(min(pybullet_link + 1, self.dof)):
                jacobian[:, j] = np.cross(self._joint_axes[j], point - self._joint_origins[j])
            return jacobian
        return link_point_jacobian(self.client, self.body, pybullet_link, point, q)

    # -- proximity ---------------------------------------------------------------------------

    def proximities(self, spheres: Sequence[Sphere], p0: float) -> list[Proximity]:
        """Every (link, sphere) pair closer than `p0`, in (link, obstacle) order.

        Closed form: the capsule's segment point `c` closest to the sphere centre `s`;
        `p = |c - s| - r_capsule - r_sphere`, `n = (c - s)/|c - s|`, `x0 = c - r_capsule n`,
        `x_obs = s + r_sphere n`. A link's shapes compete; its smallest distance is kept.
        """
        frames = self.link_frames()
        out: list[Proximity] = []
        for k in range(len(frames)):
            shapes = [s for s in self.shapes if s.link == k]
            if not shapes:
                continue
            position, rotation = frames[k]
            for i, sphere in enumerate(spheres):
                best: Proximity | None = None
                for shape in shapes:
                    center = position + rotation @ shape.position
                    axis = rotation @ shape.rotation[:, 2]
                    a = center - shape.half_length * axis
                    b = center + shape.half_length * axis
                    c = _closest_on_segment(a, b, sphere.center)
                    offset = c - sphere.center
                    norm = float(np.linalg.norm(offset))
                    if norm == 0.0:
                        continue  # centre on the axis: no direction (never in practice)
                    normal = offset / norm
                    distance = norm - shape.radius - sphere.radius
                    if distance >= p0 or (best is not None and best.distance <= distance):
                        continue
                    best = Proximity(
                        link=k,
                        link_name=self.link_names[k] if k else "iiwa_link_0",
                        obstacle=i,
                        distance=distance,
                        point_on_link=c - shape.radius * normal,
                        point_on_obstacle=sphere.center + sphere.radius * normal,
                        normal=normal,
                    )
                if best is not None:
                    out.append(best)
        return out

    # -- the step ----------------------------------------------------------------------------

    def step(
        self,
        q: ArrayLike,
        obstacles: Obstacle | Sequence[Obstacle] | None = None,
        *,
        velocity: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        params: Params | None = None,
    ) -> StepResult:
        """One step, as the service computes it (docs/step.md sections 2-9; eq. 5-10, 20-26).

        The arguments are those of `Client.step`; `params` overrides [`DEFAULT_PARAMS`][].
        """
        prm = (params or Params()).merged(DEFAULT_PARAMS)
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (self.dof,):
            raise ValueError(f"q: robot iiwa14 has {self.dof} joints, got {q.size}")
        spheres = as_obstacle_list(obstacles)
        if not all(isinstance(o, Sphere) for o in spheres):
            raise NotImplementedError("the reference handles sphere obstacles only")
        if (velocity is None) == (goal is None):
            raise ValueError("task: give exactly one of velocity= or goal=")
        spheres_: list[Sphere] = spheres  # type: ignore[assignment]
        p0 = _f(prm.influence_distance)
        lam_max = _f(prm.damping)
        eps = _f(prm.singular_value_threshold)

        # Section 2: kinematics and proximity.
        self.set_q(q)
        x_e = self.end_effector_position()
        j_e = self.jacobian(self.ee_link, x_e, q)
        pairs = self.proximities(spheres_, p0)
        min_distance = min(pairs, key=lambda pr: pr.distance) if pairs else None

        # Section 3: the fields.
        if goal is not None:
            xdot_e = end_effector_velocity(x_e, vec3(goal, "goal"), spheres_, prm)
        else:
            xdot_e = vec3(velocity, "velocity")

        # Section 4: active points, weights and the stacked rows.
        candidates = [pr for pr in pairs if pr.link >= 1]
        if prm.mode == AvoidanceMode.CLOSEST_POINT and candidates:
            candidates = [min(candidates, key=lambda pr: pr.distance)]
        active: list[ActivePoint] = []
        rows: list[Array] = []
        targets: list[Array] = []
        for pr in candidates:
            v_obs = spheres_[pr.obstacle].velocity
            s = link_repulsion_speed(pr.distance, prm) + max(0.0, float(pr.normal @ v_obs))
            w = fade_weight(pr.distance, p0)
            active.append(ActivePoint(proximity=pr, desired_velocity=s * pr.normal, weight=w))
            j_0 = self.jacobian(pr.link - 1, pr.point_on_link, q)
            if prm.mode == AvoidanceMode.CLOSEST_POINT:
                rows.append(w * j_0)
                targets.append(w * s * pr.normal)
            else:
                rows.append((w * pr.normal @ j_0)[None, :])
                targets.append(np.array([w * s]))
        a = np.vstack(rows) if rows else np.zeros((0, self.dof))
        b = np.concatenate(targets) if targets else np.zeros(0)

        # Section 7 (first half): the null-space push away from position limits.
        delta = _f(prm.position_limit_margin)
        finite = np.isfinite(self.lower) & np.isfinite(self.upper)
        d_lo = q - self.lower
        d_hi = self.upper - q
        r_lo = np.clip(1.0 - d_lo / delta, 0.0, 1.0)
        r_hi = np.clip(1.0 - d_hi / delta, 0.0, 1.0)
        e_lim = np.where(finite, LIMIT_PUSH_SPEED * (r_lo - r_hi), 0.0)

        # Section 6: the solve (eq. 26), the escape stack and the blended priority swap.
        p_c = _f(prm.critical_distance)
        movable = [pr for pr in pairs if pr.link >= 1]
        normal_rows = [
            pr.normal @ self.jacobian(pr.link - 1, pr.point_on_link, q) for pr in movable
        ]
        speeds = [
            link_repulsion_speed(pr.distance, prm)
            + max(0.0, float(pr.normal @ spheres_[pr.obstacle].velocity))
            for pr in movable
        ]
        identity = np.eye(self.dof)
        je_pinv, task_damping = dls(j_e, lam_max, eps)
        null = identity - je_pinv @ j_e
        qdot_1 = je_pinv @ xdot_e + null @ e_lim
        m_pinv, avoidance_damping = dls(a @ null, lam_max, eps)
        qdot_raw = qdot_1 + m_pinv @ (b - a @ qdot_1)
        escape_rows, escape_targets, omegas = [], [], []
        for link in sorted({pr.link for pr in movable}):
            k = min(
                (i for i, pr in enumerate(movable) if pr.link == link),
                key=lambda i: movable[i].distance,
            )
            if p_c > 0.0 and movable[k].distance < 2.0 * p_c:
                t = min(max((2.0 * p_c - movable[k].distance) / p_c, 0.0), 1.0)
                omega = t * t * (3.0 - 2.0 * t)
                escape_rows.append(omega * normal_rows[k])
                # The link asked to move away at omega^2 s (docs/step.md, section 6).
                escape_targets.append(omega**3 * speeds[k])
                omegas.append(omega)
        beta = max(omegas, default=0.0)
        if beta > 0.0:
            qdot_swap, task_damping, avoidance_damping = self._swap(
                np.vstack(escape_rows), np.array(escape_targets), j_e, xdot_e, e_lim, prm
            )
            qdot_raw = (1.0 - beta) * qdot_raw + beta * qdot_swap
        suspended = beta > 0.0

        limits = _f(prm.velocity_limit_fraction) * self.velocity_limits
        # Which rule of section 8 gave the command (1-4; 0 with the layer off), for tests.
        self.last_safety_rule = 0
        infeasible = False
        safety_active = False
        violation = 0.0
        if not prm.safety_layer:
            # Section 7 (second half): slow the motion towards a limit; 7.1: one common scale.
            qdot = qdot_raw.copy()
            factor = np.ones(self.dof)
            towards_lo = finite & (qdot < 0.0)
            towards_hi = finite & (qdot > 0.0)
            factor[towards_lo] = np.clip(d_lo[towards_lo] / delta, 0.0, 1.0)
            factor[towards_hi] = np.clip(d_hi[towards_hi] / delta, 0.0, 1.0)
            position_limited = bool(np.any((factor < 1.0) & (qdot != 0.0)))
            qdot = qdot * factor
            scale = _common_scale(qdot, limits)
            qdot = scale * qdot
        else:
            # Section 8: the safety layer.
            lo, hi = _joint_bounds(q, self.lower, self.upper, limits, delta)
            p0_s = _f(prm.stopping_distance)
            xi = _f(prm.damper_gain)
            g = np.vstack(normal_rows) if normal_rows else np.zeros((0, self.dof))
            h = np.array(
                [
                    float(pr.normal @ spheres_[pr.obstacle].velocity)
                    - xi * (pr.distance - p0_s) / (p0 - p0_s)
                    for pr in movable
                ]
            )
            lowered = (hi < limits) & (qdot_raw > hi) | (-lo < limits) & (qdot_raw < lo)
            position_limited = bool(np.any(lowered))
            scale = 1.0
            qdot = qdot_raw
            self.last_safety_rule = 1
            if not _meets(qdot_raw, lo, hi, g, h):
                safety_active = True
                scale = _common_scale(qdot_raw, limits)
                qdot = scale * qdot_raw
                self.last_safety_rule = 2
                if not _meets(qdot, lo, hi, g, h):
                    qdot, infeasible = safety_qp(qdot, lo, hi, g, h)
                    self.last_safety_rule = 4 if infeasible else 3
                    if infeasible:
                        violation = max(0.0, float(np.max(h - g @ qdot)))

        # Section 9: status.
        computed = [
            qdot_raw,
            qdot,
            xdot_e,
            np.array([task_damping, avoidance_damping, violation]),
        ]
        if not all(np.all(np.isfinite(v)) for v in computed):
            residual = float(np.linalg.norm(xdot_e)) if np.all(np.isfinite(xdot_e)) else 0.0
            return StepResult(
                qdot=np.zeros(self.dof),
                status=StepStatus.STUCK,
                min_distance=min_distance,
                active_points=active,
                end_effector_velocity=xdot_e,
                task_residual=residual,
                velocity_scale=1.0,
                position_limited=position_limited,
                task_damping=task_damping,
                avoidance_damping=avoidance_damping,
                escape_weight=beta,
                safety_active=safety_active,
            )
        raw_norm = float(np.linalg.norm(qdot_raw))
        if infeasible:
            status = StepStatus.INFEASIBLE
        elif raw_norm > STUCK_FLOOR and float(np.linalg.norm(qdot)) < STUCK_RATIO * raw_norm:
            status = StepStatus.STUCK
        elif suspended:
            status = StepStatus.TASK_SUSPENDED
        elif active:
            status = StepStatus.AVOIDING
        else:
            status = StepStatus.TRACKING
        return StepResult(
            qdot=qdot,
            status=status,
            min_distance=min_distance,
            active_points=active,
            end_effector_velocity=xdot_e,
            task_residual=float(np.linalg.norm(j_e @ qdot - xdot_e)),
            velocity_scale=scale,
            position_limited=position_limited,
            task_damping=task_damping,
            avoidance_damping=avoidance_damping,
            escape_weight=beta,
            safety_active=safety_active,
            constraint_violation=violation,
        )

    def _swap(
        self, e: Array, t: Array, j_e: Array, xdot_e: Array, e_lim: Array, prm: Params
    ) -> tuple[Array, float, float]:
        """The priority swap of docs/step.md section 6: the escape stack `E` first.

        Returns `qdot_sw`, the task damping (of `dls(J_e N_E)`) and the escape's largest damping.
        """
        lam_max = _f(prm.damping)
        eps = _f(prm.singular_value_threshold)
        u, sigma, vt = np.linalg.svd(e, full_matrices=False)
        e_pinv = np.zeros((self.dof, e.shape[0]))
        projector = np.eye(self.dof)
        largest = 0.0
        sigma_max = float(sigma[0]) if sigma.size else 0.0
        for i, s_i in enumerate(sigma):
            if s_i <= RANK_TOLERANCE * sigma_max:
                continue
            lam2 = (1.0 - (s_i / eps) ** 2) * lam_max**2 if s_i < eps else 0.0
            largest = max(largest, math.sqrt(lam2))
            e_pinv += s_i / (s_i**2 + lam2) * np.outer(vt[i], u[:, i])
            projector -= s_i**2 / (s_i**2 + lam2) * np.outer(vt[i], vt[i])
        qdot_1 = e_pinv @ t + projector @ e_lim
        m_pinv, task_damping = dls(j_e @ projector, lam_max, eps)
        return qdot_1 + m_pinv @ (xdot_e - j_e @ qdot_1), task_damping, largest


def _common_scale(qdot: Array, limits: Array) -> float:
    """docs/step.md 7.1: `min(1, min over moving joints of v_j / |qdot_j|)`."""
    moving = qdot != 0.0
    if not moving.any():
        return 1.0
    return min(1.0, float(np.min(limits[moving] / np.abs(qdot[moving]))))


def _joint_bounds(
    q: Array, lower: Array, upper: Array, limits: Array, delta: float
) -> tuple[Array, Array]:
    """docs/step.md section 8: `lo <= qdot <= hi`, lowered near a position limit."""
    lo, hi = -limits.copy(), limits.copy()
    for j in range(len(q)):
        if not (math.isfinite(lower[j]) and math.isfinite(upper[j])):
            continue
        speed = limits[j] if math.isfinite(limits[j]) else UNLIMITED_JOINT_SPEED
        f_hi = min(max((upper[j] - q[j]) / delta, 0.0), 1.0)
        f_lo = min(max((q[j] - lower[j]) / delta, 0.0), 1.0)
        if f_hi != 1.0:
            hi[j] = f_hi * speed
        if f_lo != 1.0:
            lo[j] = -f_lo * speed
    return lo, hi


def _meets(qdot: Array, lo: Array, hi: Array, g: Array, h: Array) -> bool:
    """Every bound and damper holds, compared exactly."""
    return bool(np.all(lo <= qdot) and np.all(qdot <= hi) and np.all(g @ qdot >= h))


def safety_qp(qdot_s: Array, lo: Array, hi: Array, g: Array, h: Array) -> tuple[Array, bool]:
    """docs/step.md section 8, steps 3-4: the command nearest `qdot_s` under the constraints.

    `min |qdot - qdot_s|^2` under `lo <= qdot <= hi` and the dampers `g qdot >= h`; when they
    cannot all hold, the dampers become soft with weight `VIOLATION_WEIGHT` on their squared
    shortfall (a slack `s_k >= h_k - g_k qdot` per damper, `min |qdot - qdot_s|^2 + W |s|^2`;
    a negative slack is never optimal, so `s >= 0` needs no row). Either result is clamped to
    the bounds (rounding only).

    Returns:
        The command, and True when the dampers had to be softened (status `Infeasible`).
    """
    n, m = len(qdot_s), len(h)
    eye = np.eye(n)
    finite_hi, finite_lo = np.isfinite(hi), np.isfinite(lo)
    bound_rows = np.vstack([eye[finite_lo], -eye[finite_hi]])
    bound_values = np.concatenate([lo[finite_lo], -hi[finite_hi]])
    try:
        qdot, _, _ = solve_qp(
            eye,
            -qdot_s,
            np.vstack([g, bound_rows]),
            np.concatenate([h, bound_values]),
            tol=FEASIBILITY_TOLERANCE,
        )
        infeasible = False
    except InfeasibleQpError:
        hessian = np.diag(np.concatenate([np.ones(n), np.full(m, VIOLATION_WEIGHT)]))
        rows = np.vstack(
            [np.hstack([g, np.eye(m)]), np.hstack([bound_rows, np.zeros((len(bound_values), m))])]
        )
        solution, _, _ = solve_qp(
            hessian,
            np.concatenate([-qdot_s, np.zeros(m)]),
            rows,
            np.concatenate([h, bound_values]),
            tol=FEASIBILITY_TOLERANCE,
        )
        qdot, infeasible = solution[:n], True
    return np.clip(qdot, lo, hi), infeasible


def link_point_jacobian(
    client: int, body: int, pybullet_link: int, point: Array, q: Array
) -> Array:
    """Linear Jacobian (3 x n, world) of world `point` fixed to a link of a PyBullet body at `q`."""
    pb = _pybullet()
    state = pb.getLinkState(body, pybullet_link, computeForwardKinematics=1, physicsClientId=client)
    rotation = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
    local = rotation.T @ (point - np.array(state[4]))
    zeros = [0.0] * len(q)
    linear, _ = pb.calculateJacobian(
        body,
        pybullet_link,
        local.tolist(),
        [float(v) for v in q],
        zeros,
        zeros,
        physicsClientId=client,
    )
    return np.array(linear)


def _closest_on_segment(a: Array, b: Array, point: Array) -> Array:
    """The point of segment [a, b] closest to `point`."""
    ab = b - a
    length2 = float(ab @ ab)
    if length2 == 0.0:
        return a
    t = min(max(float((point - a) @ ab) / length2, 0.0), 1.0)
    return a + t * ab


# ----------------------------------------------------------------------------------------------
# The safety layer's quadratic program, solved exactly


class InfeasibleQpError(ValueError):
    """The constraints of [`solve_qp`][] cannot all hold at once."""


def solve_qp(
    hessian: Array, linear: Array, rows: Array, bounds: Array, *, tol: float = 1e-12
) -> tuple[Array, list[int], Array]:
    """`min 1/2 x^T H x + c^T x` subject to `rows @ x >= bounds`, exactly (H positive definite).

    The dual active-set method of Goldfarb and Idnani (Math. Programming 27, 1983): start at the
    unconstrained minimum, add the most violated constraint, step in primal and dual until it
    holds, dropping constraints whose multiplier would turn negative. Each iterate is optimal
    for the constraints in its active set, so the method ends at the optimum or proves that no
    point satisfies every constraint. It works in the coordinates `y = L^T x` (`H = L L^T`),
    where the Hessian is the identity, with orthogonal (QR) projections onto the active normals;
    the answer is re-solved from the final active set, so it carries no rounding of the steps.
    A constraint short by at most `tol` counts as met.

    Returns:
        The minimizer, the indices of the active constraints and their multipliers (>= 0).

    Raises:
        InfeasibleQpError: when the constraints contradict each other.
    """
    n = linear.shape[0]
    count = bounds.shape[0]
    l_inv = np.linalg.inv(np.linalg.cholesky(hessian))
    normals_y = rows @ l_inv.T if count else np.zeros((0, n))  # a_i in y coordinates
    c_y = l_inv @ linear
    y = -c_y
    active: list[int] = []
    duals: list[float] = []
    for _ in range(10 * (count + n) + 10):
        violation = normals_y @ y - bounds if count else np.zeros(0)
        candidates = [i for i in range(count) if i not in active and violation[i] < -tol]
        if not candidates:
            y, multipliers = _active_set_solution(normals_y[active], bounds[active], c_y)
            return l_inv.T @ y, active, multipliers
        p = min(candidates, key=lambda i: float(violation[i]))
        n_p = normals_y[p]
        u_p = 0.0
        while True:
            if active:
                # r: n_p's coordinates on the active normals; z: the part orthogonal to them.
                r = np.linalg.lstsq(normals_y[active].T, n_p, rcond=None)[0]
                z = n_p - normals_y[active].T @ r
            else:
                r = np.zeros(0)
                z = n_p.copy()
            # The dual step that first zeroes an active multiplier (a partial step).
            t_dual, drop = math.inf, -1
            for j, r_j in enumerate(r):
                if r_j > 0.0 and duals[j] / r_j < t_dual:
                    t_dual, drop = duals[j] / r_j, j
            if float(np.linalg.norm(z)) <= 1e-10 * float(np.linalg.norm(n_p)):
                # n_p lies in the span of the active normals: only the dual can move.
                if drop < 0:
                    raise InfeasibleQpError(f"constraint {p} contradicts the active ones {active}")
                duals = [d - t_dual * r_j for d, r_j in zip(duals, r, strict=True)]
                u_p += t_dual
                del active[drop], duals[drop]
                continue
            t_primal = -(float(n_p @ y) - float(bounds[p])) / float(z @ z)
            t = min(t_dual, t_primal)
            y = y + t * z
            duals = [d - t * r_j for d, r_j in zip(duals, r, strict=True)]
            u_p += t
            if t_primal <= t_dual:
                active.append(p)
                duals.append(u_p)
                break
            del active[drop], duals[drop]
    raise RuntimeError("solve_qp: no convergence (cycling)")


def _active_set_solution(normals: Array, bounds: Array, c: Array) -> tuple[Array, Array]:
    """`min 1/2 |y|^2 + c^T y` with `normals @ y = bounds` (independent rows).

    With `normals^T = Q R`: `y = -(I - Q Q^T) c + Q R^-T b`; returns `y` and the multipliers.
    """
    if normals.shape[0] == 0:
        return -c, np.zeros(0)
    q, r = np.linalg.qr(normals.T)
    w = np.linalg.solve(r.T, bounds)
    y = -c + q @ (q.T @ c) + q @ w
    multipliers = np.linalg.solve(r, w + q.T @ c)
    return y, multipliers
