"""Plain data of the step: obstacles, task, parameters and results, as numpy arrays.

These types know nothing of protobuf; [`linkavoid.client`][] converts them at its edge. Units:
m, rad, s; everything in the world frame (the robot's base frame); quaternions `[x, y, z, w]`.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
import numpy.typing as npt

__all__ = [
    "ActivePoint",
    "ArrayLike",
    "AvoidanceMode",
    "Box",
    "Capsule",
    "ConvexHull",
    "Cylinder",
    "Dmp",
    "DmpParams",
    "JointInfo",
    "Obstacle",
    "Params",
    "Proximity",
    "RobotInfo",
    "Sphere",
    "StepResult",
    "StepStatus",
    "vec3",
]

ArrayLike: TypeAlias = npt.ArrayLike
Vector: TypeAlias = npt.NDArray[np.float64]
_IDENTITY_QUATERNION = (0.0, 0.0, 0.0, 1.0)


def vec3(value: ArrayLike, name: str = "value") -> Vector:
    """`value` as a float 3-vector (copied), or ValueError naming `name`."""
    array = np.array(value, dtype=np.float64).reshape(-1)
    if array.shape != (3,):
        raise ValueError(f"{name}: expected 3 values [x, y, z], got {array.size}")
    return array


def _quaternion(value: ArrayLike | None) -> Vector:
    array = np.array(_IDENTITY_QUATERNION if value is None else value, dtype=np.float64).reshape(-1)
    if array.shape != (4,):
        raise ValueError(f"orientation: expected a quaternion [x, y, z, w], got {array.size}")
    return array


class _Posed:
    """A rigid obstacle frame: origin, orientation and linear velocity (world frame)."""

    center: Vector
    orientation: Vector
    velocity: Vector

    def _init_pose(
        self, center: ArrayLike, orientation: ArrayLike | None, velocity: ArrayLike | None
    ) -> None:
        self.center = vec3(center, "center")
        self.orientation = _quaternion(orientation)
        self.velocity = np.zeros(3) if velocity is None else vec3(velocity, "velocity")


class Sphere(_Posed):
    """A sphere obstacle of `radius` m centred at `center`."""

    def __init__(
        self,
        center: ArrayLike,
        radius: float,
        *,
        velocity: ArrayLike | None = None,
    ) -> None:
        self._init_pose(center, None, velocity)
        self.radius = float(radius)

    def __repr__(self) -> str:
        return f"Sphere(center={self.center.tolist()}, radius={self.radius})"


class Box(_Posed):
    """A box obstacle with `half_extents` (m) along its frame's axes."""

    def __init__(
        self,
        center: ArrayLike,
        half_extents: ArrayLike,
        *,
        orientation: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
    ) -> None:
        self._init_pose(center, orientation, velocity)
        self.half_extents = vec3(half_extents, "half_extents")

    def __repr__(self) -> str:
        return f"Box(center={self.center.tolist()}, half_extents={self.half_extents.tolist()})"


class _AxialShape(_Posed):
    """A shape round about its frame's z axis, `2 * half_length` long, of `radius`."""

    def __init__(
        self,
        center: ArrayLike,
        half_length: float,
        radius: float,
        *,
        orientation: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
    ) -> None:
        self._init_pose(center, orientation, velocity)
        self.half_length = float(half_length)
        self.radius = float(radius)


class Capsule(_AxialShape):
    """A capsule along its frame's z axis: a segment of `2 * half_length` swept by `radius`."""


class Cylinder(_AxialShape):
    """A cylinder along its frame's z axis, `2 * half_length` high."""


class ConvexHull(_Posed):
    """The convex hull of `points` (k x 3, obstacle frame)."""

    def __init__(
        self,
        points: ArrayLike,
        *,
        center: ArrayLike = (0.0, 0.0, 0.0),
        orientation: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
    ) -> None:
        self._init_pose(center, orientation, velocity)
        self.points = np.array(points, dtype=np.float64).reshape(-1, 3)


Obstacle: TypeAlias = Sphere | Box | Capsule | Cylinder | ConvexHull


class AvoidanceMode(enum.Enum):
    """Which points of the arm are pushed away from obstacles."""

    ALL_LINKS = 1
    """Every link's closest pair within the influence distance, stacked and faded in."""
    CLOSEST_POINT = 2
    """Only the single closest point of the whole arm, as in the report."""


class StepStatus(enum.Enum):
    """How a step went."""

    UNSPECIFIED = 0
    TRACKING = 1
    """No obstacle within the influence distance: the task alone."""
    AVOIDING = 2
    """Avoidance active in the null space of the task."""
    TASK_SUSPENDED = 3
    """A link is within twice the critical distance: its escape outranks the task (in part)."""
    STUCK = 4
    """The limits took (nearly) all the motion; qdot is the best safe command (possibly 0)."""
    INFEASIBLE = 5
    """The dampers and joint bounds cannot all hold: qdot is the least-violating command."""


@dataclass
class Params:
    """Overrides of the robot's default parameters; `None` keeps the server's default.

    The fields, units and defaults are those of `linkavoid.v1.Params` (see the .proto).
    """

    influence_distance: float | None = None
    link_gain: float | None = None
    link_rate: float | None = None
    max_repulsion_speed: float | None = None
    critical_distance: float | None = None
    attractive_gain: float | None = None
    end_effector_repulsive_gain: float | None = None
    max_end_effector_speed: float | None = None
    damping: float | None = None
    singular_value_threshold: float | None = None
    mode: AvoidanceMode | None = None
    velocity_limit_fraction: float | None = None
    position_limit_margin: float | None = None
    safety_layer: bool | None = None
    damper_gain: float | None = None
    stopping_distance: float | None = None
    goal_repulsion_exponent: float | None = None
    orientation_gain: float | None = None
    max_end_effector_angular_speed: float | None = None

    def merged(self, defaults: Params) -> Params:
        """These overrides on top of `defaults` (for a fully set parameter set)."""
        values = {
            name: getattr(self, name)
            if getattr(self, name) is not None
            else getattr(defaults, name)
            for name in self.__dataclass_fields__
        }
        return Params(**values)


@dataclass(frozen=True)
class Proximity:
    """The closest pair of points between one link and one obstacle (world frame)."""

    link: int
    link_name: str
    obstacle: int
    distance: float
    """Signed distance, m; negative when penetrating."""
    point_on_link: Vector
    point_on_obstacle: Vector
    normal: Vector
    """Unit normal from the obstacle towards the link."""


@dataclass(frozen=True)
class ActivePoint:
    """A point of the arm pushed away from an obstacle this step."""

    proximity: Proximity
    desired_velocity: Vector
    """`xdot_0` of eq. 21-22, m/s."""
    weight: float


@dataclass(frozen=True)
class StepResult:
    """The answer of one step."""

    qdot: Vector
    """Joint velocities of eq. 26, rad/s, within the velocity limits."""
    status: StepStatus
    min_distance: Proximity | None
    active_points: list[ActivePoint]
    end_effector_velocity: Vector
    """The `xdot_e` the step tracked, m/s."""
    task_residual: float
    velocity_scale: float
    position_limited: bool
    task_damping: float
    avoidance_damping: float
    escape_weight: float = 0.0
    """The share of the priority swap (escape first) in the command, in [0, 1]."""
    safety_active: bool = False
    """True when the safety layer changed the eq. 26 command."""
    constraint_violation: float = 0.0
    """The largest velocity-damper violation left, m/s (0 unless INFEASIBLE)."""
    end_effector_angular_velocity: Vector = dataclasses.field(default_factory=lambda: np.zeros(3))
    """The `omega_e` the step tracked, rad/s (zero for the velocity and goal tasks)."""
    end_effector_pose: Vector = dataclasses.field(
        default_factory=lambda: np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    )
    """The end-effector frame at `q`, `[x, y, z, qx, qy, qz, qw]`, world frame."""
    end_effector_twist: Vector = dataclasses.field(default_factory=lambda: np.zeros(6))
    """`J qdot`: the end effector's velocity under `qdot`, `[vx, vy, vz, wx, wy, wz]`."""


@dataclass(frozen=True)
class JointInfo:
    """One actuated joint of a robot."""

    name: str
    kind: str
    lower: float
    upper: float
    velocity: float
    axis: Vector


@dataclass(frozen=True)
class RobotInfo:
    """A robot as the server describes it."""

    name: str
    description_name: str
    joints: list[JointInfo]
    links: list[str]
    end_effector: str
    """The tip: the description's link that is the end effector (`tip=` of `--robot`)."""
    end_effector_link: int
    """Index in `links` of the body the tip is fixed to."""
    default_params: Params
    max_obstacles: int
    end_effector_offset_position: Vector = dataclasses.field(default_factory=lambda: np.zeros(3))
    """The tip's origin in the frame of `links[end_effector_link]`, m."""
    end_effector_offset_orientation: Vector = dataclasses.field(
        default_factory=lambda: np.array(_IDENTITY_QUATERNION)
    )
    """The tip's orientation in that frame, quaternion [x, y, z, w]."""

    @property
    def dof(self) -> int:
        """Number of actuated joints (the length of q)."""
        return len(self.joints)

    @property
    def lower(self) -> Vector:
        """Lower joint position limits."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> Vector:
        """Upper joint position limits."""
        return np.array([j.upper for j in self.joints])

    @property
    def velocity_limits(self) -> Vector:
        """Joint speed limits."""
        return np.array([j.velocity for j in self.joints])


@dataclass(frozen=True)
class DmpParams:
    """The parameters of a fitted DMP (eq. 1); the fields of `linkavoid.v1.DmpParams`."""

    n_basis: int
    alpha_z: float
    beta_z: float
    alpha_x: float
    min_amplitude: float


@dataclass(frozen=True)
class Dmp:
    """A fitted dynamic movement primitive of the end-effector position (eq. 1).

    Everything a rollout needs: the client keeps it and sends it back with each rollout.
    """

    params: DmpParams
    weights: Vector
    """Forcing-term weights `w_i`, m: (n_basis, 3), one column per axis."""
    start: Vector
    """The demonstration's start `y0_d`, m."""
    goal: Vector
    """The demonstration's goal `g_d`, m."""
    tau: float
    """The demonstration's duration `tau_d`, s."""
    centers: Vector
    """Basis centres `c_i` (phase values), for information."""
    widths: Vector
    """Basis widths `h_i`, for information."""


def as_obstacle_list(obstacles: Obstacle | Sequence[Obstacle] | None) -> list[Obstacle]:
    """`obstacles` as a list (one obstacle, a sequence, or None)."""
    if obstacles is None:
        return []
    if isinstance(obstacles, _Posed):
        return [obstacles]  # type: ignore[list-item]
    return list(obstacles)
