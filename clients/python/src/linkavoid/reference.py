"""An independent numpy implementation of the step: the test oracle and the baseline.

Written from the report (`shared/reference/collision-avoidance-potential-field.md`, eq. 5-10 and
20-26) and from the step's specification `docs/step.md` (the multi-point form, its damping,
fade-in weights, priority swap, limits, safety layer with its corner and edge dampers, and the
twist and pose tasks), not from the Rust code:

- the robot is read here from its URDF: the serial chain from the root to the tip (the only
  leaf, or the `tip=` link), fixed joints folded into the body before them, links hanging off
  the chain joining the body they hang from (held at rest behind a moving joint);
- kinematics and Jacobians are computed here from the URDF's joint origins and axes (the default,
  numpy alone), or taken from PyBullet (`getLinkState`, `calculateJacobian`) with
  `kinematics="pybullet"`, which needs the `sim` extra (`pip install linkavoid[sim]`);
- distances are computed here, not by parry: in closed form between capsules (the links', an
  obstacle's, or a hull's edge as a capsule of radius 0) and spheres or capsules (segment-point,
  segment-segment); exactly against the facets of convex hulls (a link's mesh, one hull per
  object or group of an OBJ file, or box; qhull through scipy) for spheres; and through the
  Minkowski difference of two polytopes' corners (qhull again) for a box or a convex-hull
  obstacle, or a capsule or an edge against a hull.

Sphere, box, capsule and convex-hull obstacles are supported; cylinders raise
`NotImplementedError`. Link indices follow the service: 0 is the base, link `k` is the body
moved by the k-th moving joint (PyBullet's link `k - 1` on the iiwa14), and a fixed end-effector
frame such as `iiwa_link_ee` is merged into the last link.
"""

from __future__ import annotations

import dataclasses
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
    Box,
    Capsule,
    ConvexHull,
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
    "CORNERS_PER_SHAPE",
    "CORNER_BAND_FLOOR",
    "DEFAULT_PARAMS",
    "FADE_FRACTION",
    "FEASIBILITY_TOLERANCE",
    "LIMIT_PUSH_SPEED",
    "QUATERNION_NORM_TOLERANCE",
    "RANK_TOLERANCE",
    "ROBOT_DEFAULTS",
    "STUCK_FLOOR",
    "STUCK_RATIO",
    "TASK_METRIC_ANGLE",
    "TASK_METRIC_LENGTH",
    "UNLIMITED_JOINT_SPEED",
    "VIOLATION_WEIGHT",
    "CapsuleShape",
    "HullShape",
    "InfeasibleQpError",
    "ReferenceModel",
    "default_urdf",
    "dls",
    "end_effector_velocity",
    "fade_weight",
    "link_point_jacobian",
    "link_repulsion_speed",
    "orientation_velocity",
    "safety_qp",
    "solve_qp",
    "task_rows",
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
# docs/step.md section 0: the robots with defaults of their own, by the name their description
# gives itself (`<robot name="...">`); the core's `Params::for_robot`.
ROBOT_DEFAULTS = {
    "panda": Params(singular_value_threshold=0.1, damper_gain=4.0),
    "xarm6": Params(critical_distance=0.015),
}
FADE_FRACTION = 0.5
LIMIT_PUSH_SPEED = 0.5
STUCK_RATIO = 0.01
STUCK_FLOOR = 1e-9
RANK_TOLERANCE = 1e-12
UNLIMITED_JOINT_SPEED = 1.0
VIOLATION_WEIGHT = 1e8
# The safety layer's metric W = I + J_e^T S J_e (section 8): a task row's change of velocity
# by this much (m/s for a linear row, rad/s for an angular one) costs as much as one joint's
# change by 1 rad/s.
TASK_METRIC_LENGTH = 0.3
TASK_METRIC_ANGLE = 0.3
FEASIBILITY_TOLERANCE = 1e-12
QUATERNION_NORM_TOLERANCE = 1e-6
# proximity::CORNERS_PER_SHAPE: the corners of one hull held back against one obstacle.
CORNERS_PER_SHAPE = 4
# proximity::CORNER_BAND_FLOOR: corners are held back within max(2 p_c, this) m, so that a
# small critical distance does not shrink the band below a fast hand corner's travel per step.
CORNER_BAND_FLOOR = 0.03
# proximity::EDGES_PER_SHAPE, EDGE_SPREAD, EDGE_CANDIDATES, EDGE_END: the edge points of one hull
# held back against one obstacle: of the EDGE_CANDIDATES nearest that are at least EDGE_SPREAD
# (m) from the pair's witness, nearest first, each at least EDGE_SPREAD from those taken, up to
# EDGES_PER_SHAPE; a closest point within EDGE_END (m) of an edge's end is that end, a corner.
EDGES_PER_SHAPE = 4
EDGE_SPREAD = 0.01
EDGE_CANDIDATES = 16
EDGE_END = 1e-6
# An edge of a hull is real when the normals of its two triangles have a dot product at most
# 1 minus this (the threshold under which parry merges two triangles into one flat face).
COPLANAR_DOT = 1.49e-8
# Below this, two points are one (a corner that is its pair's witness) and a gap has no
# direction (the corner's normal is the pair's).
DEGENERATE = 1e-12
# A mesh of more convex pieces than this is one hull (urdf::MAX_MESH_PIECES).
MAX_MESH_PIECES = 16
SUPPORTED_OBSTACLES = "the reference handles sphere, box, capsule and convex-hull obstacles only"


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
    x_e: Array, goal: Array, obstacles: Sequence[Obstacle], params: Params
) -> Array:
    """`xdot_e` from a goal: attraction (eq. 7) plus bounded repulsion (eq. 8-10), saturated.

    `F = K_att (g - x_e) + sum_i sigma m_e(d_i) u_i`, `xdot_e = F min(1, v_e / |F|)`, with
    `m_e(d) = min(K_obst (1/d - 1/p0) / d^2, v_e)` inside the influence distance and
    `sigma = min(1, |x_e - g| / p0)^n_g` (Ge & Cui's scaling near the goal; docs/step.md
    section 3.1). A sphere's `d` and `u` in closed form; another obstacle's from the closest
    point `c` of its surface (`u` from `c` to `x_e`, outwards when `x_e` is inside).
    """
    p0 = _f(params.influence_distance)
    v_e = _f(params.max_end_effector_speed)
    k_obst = _f(params.end_effector_repulsive_gain)
    force = _f(params.attractive_gain) * (goal - x_e)
    sigma = min(1.0, float(np.linalg.norm(goal - x_e)) / p0) ** _f(params.goal_repulsion_exponent)
    for obstacle in obstacles:
        if isinstance(obstacle, Sphere):
            offset = x_e - obstacle.center
            norm = float(np.linalg.norm(offset))
            d = norm - obstacle.radius
        else:
            projections, inside = _project(obstacle, x_e[None, :])
            offset = x_e - projections[0]
            norm = float(np.linalg.norm(offset))
            if inside[0]:
                offset, d = -offset, -norm
            else:
                d = norm
        if norm == 0.0:
            continue  # at a sphere's centre, or on another obstacle's surface: no direction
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


def task_rows(rows: str | Sequence[bool] | None) -> npt.NDArray[np.bool_]:
    """The six-row mask of a twist or pose task (docs/step.md 3.4).

    "full" (the default), "position", "orientation", or six booleans [linear x, y, z,
    angular x, y, z].
    """
    named = {
        None: [True] * 6,
        "full": [True] * 6,
        "position": [True, True, True, False, False, False],
        "orientation": [False, False, False, True, True, True],
    }
    if rows is None or isinstance(rows, str):
        if rows not in named:
            raise ValueError(f"rows: {rows!r} is not 'full', 'position' or 'orientation'")
        return np.array(named[rows])
    mask = np.array([bool(r) for r in rows])
    if mask.shape != (6,) or not mask.any():
        raise ValueError(f"rows: six booleans with at least one true, got {list(rows)}")
    return mask


def orientation_velocity(r_e: Array, goal: Array, params: Params) -> Array:
    """`omega_e` towards a goal orientation `[x, y, z, w]` (docs/step.md 3.2).

    The rotation vector `e_o` of `R_g R_e^T` (its quaternion taken with `w >= 0`, the shorter
    way round), and `K_ori e_o` saturated at `w_e`.
    """
    norm = float(np.linalg.norm(goal))
    if not (math.isfinite(norm) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
        raise ValueError(f"pose: the orientation must be a unit quaternion, got norm {norm}")
    x, y, z, w = _quaternion(_quaternion_matrix(goal / norm) @ r_e.T)
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    v = np.array([x, y, z])
    size = float(np.linalg.norm(v))
    if size == 0.0:
        return np.zeros(3)
    command = _f(params.orientation_gain) * 2.0 * math.atan2(size, w) * v / size
    speed = float(np.linalg.norm(command))
    if speed == 0.0:
        return np.zeros(3)
    return command * min(1.0, _f(params.max_end_effector_angular_speed) / speed)


def _quaternion_matrix(quaternion: Array) -> Array:
    """The rotation of a unit quaternion `[x, y, z, w]`."""
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quaternion(rotation: Array) -> Array:
    """The unit quaternion `[x, y, z, w]` of a rotation matrix, with `w >= 0`.

    Shepperd's method: from the largest of the four diagonal combinations, for accuracy.
    """
    m = rotation
    trace = float(np.trace(m))
    candidates = [trace, m[0, 0], m[1, 1], m[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        w = math.sqrt(1.0 + trace) / 2.0
        q = [
            (m[2, 1] - m[1, 2]) / (4 * w),
            (m[0, 2] - m[2, 0]) / (4 * w),
            (m[1, 0] - m[0, 1]) / (4 * w),
            w,
        ]
    elif k == 1:
        x = math.sqrt(1.0 + 2 * m[0, 0] - trace) / 2.0
        q = [
            x,
            (m[0, 1] + m[1, 0]) / (4 * x),
            (m[0, 2] + m[2, 0]) / (4 * x),
            (m[2, 1] - m[1, 2]) / (4 * x),
        ]
    elif k == 2:
        y = math.sqrt(1.0 + 2 * m[1, 1] - trace) / 2.0
        q = [
            (m[0, 1] + m[1, 0]) / (4 * y),
            y,
            (m[1, 2] + m[2, 1]) / (4 * y),
            (m[0, 2] - m[2, 0]) / (4 * y),
        ]
    else:
        z = math.sqrt(1.0 + 2 * m[2, 2] - trace) / 2.0
        q = [
            (m[0, 2] + m[2, 0]) / (4 * z),
            (m[1, 2] + m[2, 1]) / (4 * z),
            z,
            (m[1, 0] - m[0, 1]) / (4 * z),
        ]
    quaternion = np.array(q)
    return -quaternion if quaternion[3] < 0.0 else quaternion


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
# The robot: its serial chain and collision shapes, read from the URDF here


@dataclass(frozen=True)
class CapsuleShape:
    """A capsule of the URDF: `linkMshape` as (position, 3x3 rotation), segment along its z."""

    link: int
    position: Array
    rotation: Array
    half_length: float
    radius: float


@dataclass(frozen=True)
class HullShape:
    """A convex polyhedron fixed to a link (one convex piece of a mesh, or a box).

    Everything in the link's frame: `vertices` (k x 3) are its corners, `planes` (f x 4) its
    facets `a . x + b = 0` with outward unit normals `a`, `triangles` (f x 3 x 3) the same
    facets as triangles (qhull's triangulation of the hull's surface).
    """

    link: int
    vertices: Array
    planes: Array
    triangles: Array
    center: Array
    """With `radius`, a sphere (link frame) that holds every vertex: for a bound on distances."""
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


def _chain(root: ET.Element, tip: str | None) -> tuple[str, list[ET.Element]]:
    """The root link and every joint from it to the tip, in order (fixed ones too).

    Without `tip` the tree must have one leaf, which is the tip (PyBullet then numbers its
    joints, and their child links, in this order).
    """
    joints = root.findall("joint")
    parent_joint = {j.find("child").get("link"): j for j in joints}  # type: ignore[union-attr]
    names = [name for element in root.findall("link") if (name := element.get("name", ""))]
    base = next(name for name in names if name not in parent_joint)
    if tip is None:
        parents = {j.find("parent").get("link") for j in joints}  # type: ignore[union-attr]
        leaves = [name for name in names if name not in parents]
        if len(leaves) != 1:
            raise ValueError(f"the tree has {len(leaves)} leaves {leaves}: choose the tip")
        tip = leaves[0]
    if tip not in names:
        raise ValueError(f"tip: no link {tip!r}")
    chain: list[ET.Element] = []
    link = tip
    while link != base:
        joint = parent_joint[link]
        chain.append(joint)
        link = joint.find("parent").get("link")  # type: ignore[union-attr]
    return base, chain[::-1]


def _floats_attr(element: ET.Element | None, name: str, default: str) -> list[float]:
    text = default if element is None else element.get(name, default)
    return [float(v) for v in text.split()]


def _origin(element: ET.Element | None) -> tuple[Array, Array]:
    """An `<origin>` as (position, rotation); the identity when absent."""
    origin = element.find("origin") if element is not None else None
    return (
        np.array(_floats_attr(origin, "xyz", "0 0 0")),
        _rpy_matrix(_floats_attr(origin, "rpy", "0 0 0")),
    )


def _compose(a: tuple[Array, Array], b: tuple[Array, Array]) -> tuple[Array, Array]:
    """`aMb`-style composition of (position, rotation) transforms: a * b."""
    return a[0] + a[1] @ b[0], a[1] @ b[1]


def _obj_pieces(path: Path) -> list[Array]:
    """The vertices of each object or group of an OBJ file (the vertices its faces use).

    A new `o` or `g` line starts a piece once the current one has faces; an OBJ without faces
    is one piece of every vertex (the rule `RobotModel::from_urdf_file` documents: one hull per
    piece).
    """
    vertices: list[list[float]] = []
    pieces: list[set[int]] = [set()]
    for line in path.read_text().splitlines():
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            vertices.append([float(w) for w in words[1:4]])
        elif words[0] in ("o", "g"):
            if pieces[-1]:
                pieces.append(set())
        elif words[0] == "f":
            for word in words[1:]:
                index = int(word.split("/")[0])
                pieces[-1].add(index - 1 if index > 0 else len(vertices) + index)
    points = np.array(vertices)
    kept = [sorted(piece) for piece in pieces if piece]
    if not kept:
        return [points]
    return [points[piece] for piece in kept]


def _hull(link: int, points: Array) -> HullShape:
    """The convex hull of `points` (link frame), by qhull (scipy), not by parry."""
    try:
        from scipy.spatial import ConvexHull as Qhull
    except ImportError as error:
        raise ImportError("the reference needs scipy for mesh and box shapes") from error
    hull = Qhull(np.unique(points, axis=0))
    vertices = hull.points[hull.vertices]
    center = vertices.mean(axis=0)
    return HullShape(
        link=link,
        vertices=vertices,
        planes=hull.equations,
        triangles=hull.points[hull.simplices],
        center=center,
        radius=float(np.max(np.linalg.norm(vertices - center, axis=1))),
    )


def _closest_on_triangles(triangles: Array, point: Array) -> tuple[Array, float, int]:
    """The point of a union of triangles (f x 3 x 3) closest to `point`.

    Returns the point, its distance and the index of its triangle.

    Every triangle's closest point by its Voronoi regions (vertex, edge, face: Ericson,
    "Real-Time Collision Detection", 5.1.5), vectorised; the nearest of them.
    """
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, point - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = point - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = point - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        face = a + ab * (vb * denom)[:, None] + ac * (vc * denom)[:, None]
        on_ab = a + ab * (d1 / (d1 - d3))[:, None]
        on_ac = a + ac * (d2 / (d2 - d6))[:, None]
        on_bc = b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None]
    # The regions, tested in Ericson's order (the first that holds wins).
    choices = [
        ((d1 <= 0) & (d2 <= 0), a),
        ((d3 >= 0) & (d4 <= d3), b),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), on_ab),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), on_ac),
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), on_bc),
    ]
    closest = face
    decided = np.zeros(len(triangles), dtype=bool)
    for condition, candidate in choices:
        take = condition & ~decided
        closest = np.where(take[:, None], candidate, closest)
        decided |= take
    distances = np.linalg.norm(closest - point, axis=1)
    best = int(np.argmin(distances))
    return closest[best], float(distances[best]), best


def _point_to_hull(shape: HullShape, point: Array) -> tuple[Array, float, Array]:
    """Signed distance from a point (link frame) to the hull's solid, exactly.

    Returns the closest point of the hull's surface, the signed distance (negative inside)
    and the outward unit normal there (from the surface towards an outside point; the facet's
    outward normal for an inside point).
    """
    heights = shape.planes[:, :3] @ point + shape.planes[:, 3]
    if float(np.max(heights)) <= 0.0:
        # Inside: the nearest facet plane is the nearest boundary (the solid is convex).
        facet = int(np.argmax(heights))
        normal = shape.planes[facet, :3]
        return point - heights[facet] * normal, float(heights[facet]), normal
    closest, distance, _ = _closest_on_triangles(shape.triangles, point)
    return closest, distance, (point - closest) / distance


def _polytope_pair(
    link_points: Array, link_radius: float, obstacle_points: Array, obstacle_radius: float = 0.0
) -> tuple[Array, Array, Array, float]:
    """The closest pair of a link shape and a polyhedral obstacle (or a capsule's segment), exactly.

    The link shape is the hull of `link_points` swept by `link_radius`, the obstacle the hull
    of `obstacle_points` swept by `obstacle_radius`.

    Their distance is that of the origin to the Minkowski difference `D = A - B`, the hull of
    every difference of their points (qhull): outside, the closest point `z` of `D`'s surface,
    `p = |z| - r_link - r_obstacle`, `n = z/|z|`; overlapping (the origin in `D`), the nearest
    facet of `D` (the penetration depth), `n` against its outward normal. The witnesses are
    `z`'s barycentric weights on its triangle of `D`, applied to the points of each side that
    made its corners, then moved out by the radii along `n`. Returns (point on the link, point
    on the obstacle, normal from the obstacle towards the link, signed distance).
    """
    try:
        from scipy.spatial import ConvexHull as Qhull
    except ImportError as error:
        raise ImportError("the reference needs scipy for polytope distances") from error
    count = len(obstacle_points)
    differences = (link_points[:, None, :] - obstacle_points[None, :, :]).reshape(-1, 3)
    hull = Qhull(differences)
    offsets = hull.equations[:, 3]  # a . 0 + b: the origin's height over each facet
    if float(np.max(offsets)) <= 0.0:
        facet = int(np.argmax(offsets))
        outward = hull.equations[facet, :3]
        z = -offsets[facet] * outward
        gap, normal, triangle = float(offsets[facet]), -outward, facet
    else:
        z, gap, triangle = _closest_on_triangles(differences[hull.simplices], np.zeros(3))
        normal = z / gap
    corners = hull.simplices[triangle]
    v = differences[corners]
    edges = np.column_stack([v[1] - v[0], v[2] - v[0]])
    along = np.linalg.lstsq(edges, z - v[0], rcond=None)[0]
    weights = np.array([1.0 - along.sum(), *along])
    on_link = weights @ link_points[corners // count]
    on_obstacle = weights @ obstacle_points[corners % count]
    return (
        on_link - link_radius * normal,
        on_obstacle + obstacle_radius * normal,
        normal,
        gap - link_radius - obstacle_radius,
    )


class ReferenceModel:
    """A serial arm read from its URDF, with an optional PyBullet DIRECT client.

    Args:
        urdf: the robot description (default [`default_urdf`][], the iiwa14).
        tip: the end-effector link (default: the tree's only leaf). Fixed joints on the way
            join their child to the body before them; the chain from the tip to the last moving
            joint is the end-effector offset.
        kinematics: `"numpy"` (default): link frames and Jacobians computed here in double
            precision from the URDF's joint origins and axes; `"pybullet"`: from PyBullet's
            `getLinkState` and `calculateJacobian` (serial descriptions only). PyBullet keeps
            the URDF's origins in single precision (0.1575 m becomes 0.15749999881 m), which
            alone moves `qdot` by up to ~1e-5 rad/s; the two are checked against each other in
            `tests/test_reference.py`.
        package_paths: folders searched first for `package://NAME/...` meshes (then the URDF's
            folder and its parents).

    Collision shapes: capsules, and meshes (OBJ) and boxes as convex hulls (one per object or
    group of an OBJ, qhull's hull). Their distances to obstacles are exact: see
    [`ReferenceModel.proximities`][].
    """

    def __init__(
        self,
        urdf: Path | None = None,
        *,
        tip: str | None = None,
        kinematics: str = "numpy",
        package_paths: Sequence[Path] = (),
    ) -> None:
        if kinematics not in ("numpy", "pybullet"):
            raise ValueError(f"kinematics: 'numpy' or 'pybullet', got {kinematics!r}")
        self.kinematics = kinematics
        self._q = np.zeros(0)
        self.last_safety_rule = 0
        self.last_corner_count = 0
        # Whether the safety layer stacks corner rows (and edge rows), and edge rows: switches
        # for the tests, which show what the rows change.
        self.corner_dampers = True
        self.edge_dampers = True
        self.urdf = Path(urdf or default_urdf())
        self.package_paths = [Path(p) for p in package_paths]
        root = ET.parse(self.urdf).getroot()
        self.default_params = ROBOT_DEFAULTS.get(root.get("name", ""), Params()).merged(
            DEFAULT_PARAMS
        )
        """The step's defaults for this robot: [`DEFAULT_PARAMS`][] with its
        [`ROBOT_DEFAULTS`][] entry, if its description's robot name has one."""
        base, chain = _chain(root, tip)
        # PyBullet numbers the joints of a serial description in chain order.
        self.joint_indices = [k for k, j in enumerate(chain) if j.get("type") != "fixed"]
        self.dof = len(self.joint_indices)
        # The PyBullet link of the end effector: the tip's joint (-1: the base).
        self.ee_link = len(chain) - 1
        self.client: int | None = None
        if kinematics == "pybullet":
            pb = _pybullet()
            self.client = pb.connect(pb.DIRECT)
            self.body = pb.loadURDF(str(self.urdf), useFixedBase=True, physicsClientId=self.client)
            names = [
                pb.getJointInfo(self.body, j, physicsClientId=self.client)[1].decode()
                for j in range(pb.getNumJoints(self.body, physicsClientId=self.client))
            ]
            if names != [j.get("name") for j in chain]:
                raise ValueError(f"{self.urdf}: PyBullet orders the joints as {names}")
        self._parse_urdf(root, base, chain)

    def _parse_urdf(self, root: ET.Element, base: str, chain: list[ET.Element]) -> None:
        lower, upper, velocity = [], [], []
        self.joint_names: list[str] = []
        self._kinds: list[str] = []
        self._axes: list[Array] = []
        # Body k's frame to joint k's frame (fixed joints on the way, then its origin).
        self._origins: list[tuple[Array, Array]] = []
        identity = (np.zeros(3), np.eye(3))
        pending = identity
        # (URDF link, its body, bodyMlink) of every link on the chain.
        links = [(base, 0, identity)]
        for joint in chain:
            pending = _compose(pending, _origin(joint))
            child = joint.find("child").get("link")  # type: ignore[union-attr]
            kind = joint.get("type", "")
            if kind != "fixed":
                if kind not in ("revolute", "continuous", "prismatic"):
                    raise NotImplementedError(f"joint {joint.get('name')}: type {kind}")
                limit = joint.find("limit")
                if limit is None and kind != "continuous":
                    raise ValueError(f"{self.urdf}: joint {joint.get('name')} has no <limit>")
                continuous = kind == "continuous"
                lower.append(-math.inf if continuous else float(limit.get("lower", "-inf")))  # type: ignore[union-attr]
                upper.append(math.inf if continuous else float(limit.get("upper", "inf")))  # type: ignore[union-attr]
                velocity.append(
                    float(limit.get("velocity", "inf")) if limit is not None else math.inf
                )
                self.joint_names.append(joint.get("name", ""))
                self._kinds.append(kind)
                direction = np.array(_floats_attr(joint.find("axis"), "xyz", "1 0 0"))
                self._axes.append(direction / np.linalg.norm(direction))
                self._origins.append(pending)
                pending = identity
            links.append((child, len(self.joint_names), pending))
        self._ee_offset = pending
        self.lower = np.array(lower)
        self.upper = np.array(upper)
        self.velocity_limits = np.array(velocity)
        # Service link k: the body moved by joint k - 1, named by its first URDF link.
        self.body_names = [base] + [
            next(j.find("child").get("link") for j in chain if j.get("name") == name)  # type: ignore[union-attr]
            for name in self.joint_names
        ]
        self.tip = links[-1][0]
        # The links hanging off the chain move with the body they hang from: through fixed
        # joints as they are, through moving ones (a gripper's fingers) held where the joint's
        # value is 0, or its nearest limit; behind other joint types they are left out.
        on_chain = {j.get("name") for j in chain}
        hanging = []
        stack = list(links)
        while stack:
            parent, body, body_m_parent = stack.pop(0)
            for joint in root.findall("joint"):
                if joint.find("parent").get("link") != parent or joint.get("name") in on_chain:  # type: ignore[union-attr]
                    continue
                frame = _compose(body_m_parent, _origin(joint))
                kind = joint.get("type", "")
                if kind in ("revolute", "continuous", "prismatic"):
                    limit = joint.find("limit")
                    lo, hi = (
                        (float(limit.get("lower", "-inf")), float(limit.get("upper", "inf")))
                        if limit is not None and kind != "continuous"
                        else (-math.inf, math.inf)
                    )
                    rest = min(max(0.0, lo), hi)
                    axis = np.array(_floats_attr(joint.find("axis"), "xyz", "1 0 0"))
                    axis = axis / np.linalg.norm(axis)
                    motion = (
                        (rest * axis, np.eye(3))
                        if kind == "prismatic"
                        else (np.zeros(3), _axis_angle(axis, rest))
                    )
                    frame = _compose(frame, motion)
                elif kind != "fixed":
                    continue
                child = (joint.find("child").get("link"), body, frame)  # type: ignore[union-attr]
                hanging.append(child)
                stack.append(child)
        self.shapes: list[CapsuleShape | HullShape] = []
        for link_name, body, body_m_link in links + hanging:
            link = root.find(f"link[@name='{link_name}']")
            for collision in link.findall("collision") if link is not None else []:
                self._add_collision(collision, body, _compose(body_m_link, _origin(collision)))

    def _add_collision(
        self, collision: ET.Element, body: int, body_m_shape: tuple[Array, Array]
    ) -> None:
        position, rotation = body_m_shape
        if (capsule := collision.find("geometry/capsule")) is not None:
            self.shapes.append(
                CapsuleShape(
                    link=body,
                    position=position,
                    rotation=rotation,
                    half_length=float(capsule.get("length", "0")) / 2.0,
                    radius=float(capsule.get("radius", "0")),
                )
            )
        elif (box := collision.find("geometry/box")) is not None:
            half = np.array(_floats_attr(box, "size", "0 0 0")) / 2.0
            signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            self.shapes.append(_hull(body, position + (signs * half) @ rotation.T))
        elif (mesh := collision.find("geometry/mesh")) is not None:
            scale = np.array(_floats_attr(mesh, "scale", "1 1 1"))
            pieces = _obj_pieces(self._mesh_path(mesh.get("filename", "")))
            if len(pieces) > MAX_MESH_PIECES:
                pieces = [np.vstack(pieces)]
            for piece in pieces:
                self.shapes.append(_hull(body, position + (piece * scale) @ rotation.T))
        else:
            raise NotImplementedError("collision shapes: capsules, boxes and OBJ meshes only")

    def _mesh_path(self, filename: str) -> Path:
        """A mesh's file.

        `package://NAME/rest` under a package path, the URDF's folder or a parent of it; other
        names relative to the URDF's folder.
        """
        if not filename.startswith("package://"):
            return (self.urdf.parent / filename).resolve()
        rest = filename.removeprefix("package://")
        folders = [*self.package_paths, self.urdf.parent, *self.urdf.parent.parents]
        for folder in folders:
            if (folder / rest).is_file():
                return folder / rest
        raise FileNotFoundError(f"{filename}: not found under {[str(f) for f in folders]}")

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

        `worldMbody_k = worldMbody_(k-1) origin_k Rot(axis_k, q_k)` (or a translation along the
        axis for a prismatic joint); joint `k`'s world origin and axis are kept for the
        Jacobians.
        """
        frame = (np.zeros(3), np.eye(3))
        self._frames = [frame]
        self._joint_origins: list[Array] = []
        self._joint_axes: list[Array] = []
        for origin, axis, kind, value in zip(
            self._origins, self._axes, self._kinds, self._q, strict=True
        ):
            position, rotation = _compose(frame, origin)
            self._joint_origins.append(position)
            self._joint_axes.append(rotation @ axis)
            if kind == "prismatic":
                frame = (position + rotation @ (float(value) * axis), rotation)
            else:
                frame = (position, rotation @ _axis_angle(axis, float(value)))
            self._frames.append(frame)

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

    def end_effector_frame(self) -> tuple[Array, Array]:
        """`worldMee` (position, rotation) of the tip at the current q."""
        if self.kinematics == "numpy":
            return _compose(self._frames[-1], self._ee_offset)
        pb = _pybullet()
        state = pb.getLinkState(
            self.body, self.ee_link, computeForwardKinematics=1, physicsClientId=self.client
        )
        return np.array(state[4]), self._rotation(state[5])

    def end_effector_position(self) -> Array:
        """World position of the tip at the current q."""
        return self.end_effector_frame()[0]

    def _rotation(self, quaternion: Sequence[float]) -> Array:
        return np.array(_pybullet().getMatrixFromQuaternion(quaternion)).reshape(3, 3)

    def jacobian(self, pybullet_link: int, point: Array, q: Array) -> Array:
        """Linear Jacobian (3 x n, world frame) of world `point` fixed to a PyBullet link.

        `calculateJacobian` takes the point in the link's URDF frame (checked against finite
        differences in `tests/test_reference.py`: with this PyBullet it is the link frame, not
        the centre-of-mass frame), so the world point is expressed in that frame first. The body
        must be at `q` (see `set_q`).
        """
        return self.full_jacobian(pybullet_link, point, q)[:3]

    def full_jacobian(self, pybullet_link: int, point: Array, q: Array) -> Array:
        """The geometric Jacobian (6 x n) of world `point` fixed to a PyBullet link.

        Linear rows, then angular, world axes (PyBullet's `calculateJacobian`, docs/step.md
        section 2).
        """
        if self.kinematics == "numpy":
            # Column j = (axis_j x (point - origin_j), axis_j) for a revolute joint, (axis_j, 0)
            # for a prismatic one, for the joints that move the link (up to its own joint).
            jacobian = np.zeros((6, self.dof))
            moving = int(np.searchsorted(self.joint_indices, pybullet_link, side="right"))
            axes = np.array(self._joint_axes[:moving]).reshape(-1, 3)
            origins = np.array(self._joint_origins[:moving]).reshape(-1, 3)
            jacobian[:3, :moving] = np.cross(axes, point - origins).T
            jacobian[3:, :moving] = axes.T
            prismatic = np.flatnonzero(np.array(self._kinds[:moving]) == "prismatic")
            jacobian[:3, prismatic] = axes[prismatic].T
            jacobian[3:, prismatic] = 0.0
            return jacobian
        return link_point_jacobian(self.client, self.body, pybullet_link, point, q, angular=True)

    def body_jacobian(self, link: int, point: Array, q: Array) -> Array:
        """Linear Jacobian of world `point` fixed to service link `link` (0: the base)."""
        pybullet_link = self.joint_indices[link - 1] if link >= 1 else -1
        return self.jacobian(pybullet_link, point, q)

    # -- proximity ---------------------------------------------------------------------------

    def _shape_frames(self) -> list[tuple[CapsuleShape | HullShape, Array, Array]]:
        frames = self.link_frames()
        return [(shape, *frames[shape.link]) for shape in self.shapes]

    def proximities(self, obstacles: Sequence[Obstacle], p0: float) -> list[Proximity]:
        """Every (link, obstacle) pair closer than `p0`, in (link, obstacle) order.

        Capsule and sphere, closed form: the segment point `c` closest to the sphere centre `s`;
        `p = |c - s| - r_capsule - r_sphere`, `n = (c - s)/|c - s|`, `x0 = c - r_capsule n`.
        Hull and sphere: the closest point `c` of its surface to `s`, exactly (`_point_to_hull`);
        `p = |c - s| - r_sphere` (signed), `n` from `s` towards `c` (inside: the facet's inward
        normal, the way the link must go); `x_obs = s + r_sphere n` for both. A box and a hull or
        a capsule: the Minkowski difference of their corners (`_polytope_pair`). A link's shapes
        compete; its smallest distance (the first on ties) is kept.
        """
        shapes = self._shape_frames()
        out: list[Proximity] = []
        for k in range(self.dof + 1):
            own = [entry for entry in shapes if entry[0].link == k]
            for i, obstacle in enumerate(obstacles):
                best: Proximity | None = None
                for shape, position, rotation in own:
                    if _distance_bound(shape, position, rotation, obstacle) >= p0:
                        continue  # the pair is beyond p0: skip its exact query
                    found = _pair_proximity(shape, position, rotation, obstacle)
                    if found is None:
                        continue
                    on_link, on_obstacle, normal, distance = found
                    if distance >= p0 or (best is not None and best.distance <= distance):
                        continue
                    best = Proximity(
                        link=k,
                        link_name=self.body_names[k],
                        obstacle=i,
                        distance=distance,
                        point_on_link=on_link,
                        point_on_obstacle=on_obstacle,
                        normal=normal,
                    )
                if best is not None:
                    out.append(best)
        return out

    def corner_proximities(
        self, obstacles: Sequence[Obstacle], pairs: Sequence[Proximity], band: float
    ) -> list[Proximity]:
        """The corners the safety layer holds back (docs/step.md section 8).

        For every pair closer than `band` (max(2 p_c, CORNER_BAND_FLOOR)) and every hull of
        its link: the `CORNERS_PER_SHAPE` vertices nearest the pair's obstacle that are
        themselves closer than `band`, nearest first (the first on ties), the pair's own
        witness point left out.
        A corner `c` with projection `c'` on the obstacle's surface: distance `|c - c'|`
        (negative inside), normal `(c - c')/|c - c'|` (outwards when inside; the pair's normal
        where `c` lies on the surface). After each hull's corners, its edge points
        ([`_edge_proximities`][]).
        """
        shapes = self._shape_frames()
        out: list[Proximity] = []
        for pair in pairs:
            if pair.distance >= band:
                continue
            obstacle = obstacles[pair.obstacle]
            for shape, position, rotation in shapes:
                if shape.link != pair.link or not isinstance(shape, HullShape):
                    continue
                corners = position + shape.vertices @ rotation.T
                projections, inside = _project(obstacle, corners)
                offsets = corners - projections
                gaps = np.linalg.norm(offsets, axis=1)
                signs = np.where(inside, -1.0, 1.0)
                distances = signs * gaps
                witness = np.linalg.norm(corners - pair.point_on_link, axis=1) <= DEGENERATE
                order = [
                    int(c)
                    for c in np.argsort(distances, kind="stable")
                    if distances[c] < band and not witness[c]
                ][:CORNERS_PER_SHAPE]
                for c in order:
                    normal = (
                        offsets[c] * (signs[c] / gaps[c]) if gaps[c] > DEGENERATE else pair.normal
                    )
                    out.append(
                        Proximity(
                            link=pair.link,
                            link_name=pair.link_name,
                            obstacle=pair.obstacle,
                            distance=float(distances[c]),
                            point_on_link=corners[c],
                            point_on_obstacle=projections[c],
                            normal=normal,
                        )
                    )
                if self.edge_dampers:
                    out.extend(_edge_proximities(shape, position, rotation, obstacle, pair, band))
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
        twist: ArrayLike | None = None,
        pose: ArrayLike | None = None,
        rows: str | Sequence[bool] | None = None,
        base_pose: ArrayLike | None = None,
        joint_velocity_limits: ArrayLike | None = None,
    ) -> StepResult:
        """One step, as the service computes it (docs/step.md sections 2-9; eq. 5-10, 20-26).

        The arguments are those of `Client.step`; `params` overrides the robot's defaults
        ([`ReferenceModel.default_params`][]).
        With `base_pose` (the root's `worldMbase`, `[x, y, z, qx, qy, qz, qw]`), the obstacles
        and the task are taken into the root's frame, the step runs there and the answer's
        points, vectors and poses are taken back (docs/step.md section 2).
        """
        task = {"velocity": velocity, "goal": goal, "twist": twist, "pose": pose}
        if base_pose is None:
            return self._step(q, obstacles, task, params, rows, joint_velocity_limits)
        values = np.asarray(base_pose, dtype=np.float64).reshape(-1)
        if values.shape != (7,) or not np.all(np.isfinite(values)):
            raise ValueError("base_pose: 7 finite values [x, y, z, qx, qy, qz, qw]")
        if abs(float(np.linalg.norm(values[3:])) - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise ValueError("base_pose.orientation: must be a unit quaternion")
        p_b, r_b = values[:3], _quaternion_matrix(values[3:] / np.linalg.norm(values[3:]))
        local: list[Obstacle] = []
        for obstacle in as_obstacle_list(obstacles):
            velocity_b = r_b.T @ obstacle.velocity
            if isinstance(obstacle, Sphere):
                local.append(
                    Sphere(r_b.T @ (obstacle.center - p_b), obstacle.radius, velocity=velocity_b)
                )
            elif isinstance(obstacle, Box):
                rotation = r_b.T @ _obstacle_frame(obstacle)[1]
                local.append(
                    Box(
                        r_b.T @ (obstacle.center - p_b),
                        obstacle.half_extents,
                        orientation=_quaternion(rotation),
                        velocity=velocity_b,
                    )
                )
            elif isinstance(obstacle, ConvexHull):
                rotation = r_b.T @ _obstacle_frame(obstacle)[1]
                local.append(
                    ConvexHull(
                        obstacle.points,
                        center=r_b.T @ (obstacle.center - p_b),
                        orientation=_quaternion(rotation),
                        velocity=velocity_b,
                    )
                )
            elif isinstance(obstacle, Capsule):
                rotation = r_b.T @ _obstacle_frame(obstacle)[1]
                local.append(
                    Capsule(
                        r_b.T @ (obstacle.center - p_b),
                        obstacle.half_length,
                        obstacle.radius,
                        orientation=_quaternion(rotation),
                        velocity=velocity_b,
                    )
                )
            else:
                raise NotImplementedError(SUPPORTED_OBSTACLES)
        if velocity is not None:
            task["velocity"] = r_b.T @ vec3(velocity, "velocity")
        if goal is not None:
            task["goal"] = r_b.T @ (vec3(goal, "goal") - p_b)
        if twist is not None:
            t = np.asarray(twist, dtype=np.float64).reshape(-1)
            task["twist"] = np.concatenate([r_b.T @ t[:3], r_b.T @ t[3:]])
        if pose is not None:
            g = np.asarray(pose, dtype=np.float64).reshape(-1)
            rotation = r_b.T @ _quaternion_matrix(g[3:] / np.linalg.norm(g[3:]))
            task["pose"] = np.concatenate([r_b.T @ (g[:3] - p_b), _quaternion(rotation)])
        result = self._step(q, local, task, params, rows, joint_velocity_limits)
        return _to_world(result, p_b, r_b)

    def _step(
        self,
        q: ArrayLike,
        obstacles: Obstacle | Sequence[Obstacle] | None,
        task: dict[str, ArrayLike | None],
        params: Params | None,
        rows: str | Sequence[bool] | None,
        joint_velocity_limits: ArrayLike | None,
    ) -> StepResult:
        """The step in the root's frame (`task`: the one given of velocity, goal, twist, pose)."""
        velocity, goal, twist, pose = (task[k] for k in ("velocity", "goal", "twist", "pose"))
        prm = (params or Params()).merged(self.default_params)
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (self.dof,):
            raise ValueError(f"q: the robot has {self.dof} joints, got {q.size}")
        listed = as_obstacle_list(obstacles)
        if not all(isinstance(o, (Sphere, Box, Capsule, ConvexHull)) for o in listed):
            raise NotImplementedError(SUPPORTED_OBSTACLES)
        tasks = [velocity, goal, twist, pose]
        if sum(t is not None for t in tasks) != 1:
            raise ValueError("task: give exactly one of velocity=, goal=, twist= or pose=")
        if rows is not None and twist is None and pose is None:
            raise ValueError("rows: only a twist or pose task selects rows")
        mask = task_rows(rows)
        obstacles_: list[Obstacle] = listed  # type: ignore[assignment]
        p0 = _f(prm.influence_distance)
        lam_max = _f(prm.damping)
        eps = _f(prm.singular_value_threshold)

        # Section 2: kinematics and proximity.
        self.set_q(q)
        x_e, r_e = self.end_effector_frame()
        jacobian = self.full_jacobian(self.ee_link, x_e, q)
        pairs = self.proximities(obstacles_, p0)
        min_distance = min(pairs, key=lambda pr: pr.distance) if pairs else None

        # Section 3: the fields, the task vector and its tracked rows (3.4).
        omega_e = np.zeros(3)
        if goal is not None:
            xdot_e = end_effector_velocity(x_e, vec3(goal, "goal"), obstacles_, prm)
        elif velocity is not None:
            xdot_e = vec3(velocity, "velocity")
        elif twist is not None:
            values = np.asarray(twist, dtype=np.float64).reshape(-1)
            if values.shape != (6,):
                raise ValueError(f"twist: 6 values [vx, vy, vz, wx, wy, wz], got {values.size}")
            xdot_e, omega_e = values[:3].copy(), values[3:].copy()
        else:
            values = np.asarray(pose, dtype=np.float64).reshape(-1)
            if values.shape != (7,):
                raise ValueError(f"pose: 7 values [x, y, z, qx, qy, qz, qw], got {values.size}")
            xdot_e = end_effector_velocity(x_e, values[:3], obstacles_, prm)
            omega_e = orientation_velocity(r_e, values[3:], prm)
        if twist is None and pose is None:
            mask = np.array([True, True, True, False, False, False])
        j_e = jacobian[mask]
        xdot_t = np.concatenate([xdot_e, omega_e])[mask]

        # Section 4: active points, weights and the stacked rows.
        candidates = [pr for pr in pairs if pr.link >= 1]
        if prm.mode == AvoidanceMode.CLOSEST_POINT and candidates:
            candidates = [min(candidates, key=lambda pr: pr.distance)]
        active: list[ActivePoint] = []
        rows: list[Array] = []
        targets: list[Array] = []
        for pr in candidates:
            v_obs = obstacles_[pr.obstacle].velocity
            s = link_repulsion_speed(pr.distance, prm) + max(0.0, float(pr.normal @ v_obs))
            w = fade_weight(pr.distance, p0)
            active.append(ActivePoint(proximity=pr, desired_velocity=s * pr.normal, weight=w))
            j_0 = self.body_jacobian(pr.link, pr.point_on_link, q)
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
            pr.normal @ self.body_jacobian(pr.link, pr.point_on_link, q) for pr in movable
        ]
        speeds = [
            link_repulsion_speed(pr.distance, prm)
            + max(0.0, float(pr.normal @ obstacles_[pr.obstacle].velocity))
            for pr in movable
        ]
        identity = np.eye(self.dof)
        je_pinv, task_damping = dls(j_e, lam_max, eps)
        null = identity - je_pinv @ j_e
        qdot_1 = je_pinv @ xdot_t + null @ e_lim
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
                # The link asked to move away at omega^5 s (docs/step.md, section 6).
                escape_targets.append(omega**6 * speeds[k])
                omegas.append(omega)
        beta = max(omegas, default=0.0)
        if beta > 0.0:
            qdot_swap, task_damping, avoidance_damping = self._swap(
                np.vstack(escape_rows), np.array(escape_targets), j_e, xdot_t, e_lim, prm
            )
            qdot_raw = (1.0 - beta) * qdot_raw + beta * qdot_swap
        suspended = beta > 0.0

        limits = _f(prm.velocity_limit_fraction) * self._speed_limits(joint_velocity_limits)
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
            # The dampers: every movable pair, then the corners of its link's hulls (section 8).
            corners = [
                c
                for c in self.corner_proximities(
                    obstacles_, pairs, max(2.0 * p_c, CORNER_BAND_FLOOR)
                )
                if c.link >= 1 and self.corner_dampers
            ]
            self.last_corner_count = len(corners)
            dampers = movable + corners
            g = (
                np.vstack(
                    normal_rows
                    + [c.normal @ self.body_jacobian(c.link, c.point_on_link, q) for c in corners]
                )
                if dampers
                else np.zeros((0, self.dof))
            )
            h = np.array(
                [
                    float(pr.normal @ obstacles_[pr.obstacle].velocity)
                    - xi * (pr.distance - p0_s) / (p0 - p0_s)
                    for pr in dampers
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
                    # The task-weighted metric: linear rows in m/s, angular ones in rad/s.
                    linear_row = np.arange(6)[mask] < 3
                    task_scale = np.where(linear_row, TASK_METRIC_LENGTH, TASK_METRIC_ANGLE)
                    metric = np.eye(self.dof) + j_e.T @ (j_e / task_scale[:, None] ** 2)
                    qdot, infeasible = safety_qp(qdot, lo, hi, g, h, metric)
                    self.last_safety_rule = 4 if infeasible else 3
                    if infeasible:
                        violation = max(0.0, float(np.max(h - g @ qdot)))

        # Section 9: status.
        computed = [
            qdot_raw,
            qdot,
            xdot_e,
            omega_e,
            np.array([task_damping, avoidance_damping, violation]),
        ]
        ee_pose = np.concatenate([x_e, _quaternion(r_e)])
        if not all(np.all(np.isfinite(v)) for v in computed):
            residual = float(np.linalg.norm(xdot_t)) if np.all(np.isfinite(xdot_t)) else 0.0
            return StepResult(
                qdot=np.zeros(self.dof),
                status=StepStatus.STUCK,
                min_distance=min_distance,
                active_points=active,
                end_effector_velocity=np.where(np.isfinite(xdot_e), xdot_e, 0.0),
                end_effector_angular_velocity=np.where(np.isfinite(omega_e), omega_e, 0.0),
                end_effector_pose=ee_pose,
                end_effector_twist=np.zeros(6),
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
            end_effector_angular_velocity=omega_e,
            end_effector_pose=ee_pose,
            end_effector_twist=jacobian @ qdot,
            task_residual=float(np.linalg.norm(j_e @ qdot - xdot_t)),
            velocity_scale=scale,
            position_limited=position_limited,
            task_damping=task_damping,
            avoidance_damping=avoidance_damping,
            escape_weight=beta,
            safety_active=safety_active,
            constraint_violation=violation,
        )

    def _speed_limits(self, request: ArrayLike | None) -> Array:
        """The description's joint speed limits, tightened by the request's.

        docs/step.md 7.1: one value for every joint, or one per joint.
        """
        if request is None:
            return self.velocity_limits
        values = np.asarray(request, dtype=np.float64).reshape(-1)
        if values.size not in (0, 1, self.dof):
            raise ValueError(f"joint_velocity_limits: 1 or {self.dof} values, got {values.size}")
        if not np.all(np.isfinite(values) & (values > 0.0)):
            raise ValueError("joint_velocity_limits: every value must be finite and positive")
        return np.minimum(self.velocity_limits, values) if values.size else self.velocity_limits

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


def _to_world(result: StepResult, p_b: Array, r_b: Array) -> StepResult:
    """A step's answer in the root's frame taken into the world by `worldMbase = (p_b, r_b)`."""

    def proximity(pr: Proximity) -> Proximity:
        return dataclasses.replace(
            pr,
            point_on_link=p_b + r_b @ pr.point_on_link,
            point_on_obstacle=p_b + r_b @ pr.point_on_obstacle,
            normal=r_b @ pr.normal,
        )

    pose = result.end_effector_pose
    rotation = r_b @ _quaternion_matrix(pose[3:])
    return dataclasses.replace(
        result,
        min_distance=proximity(result.min_distance) if result.min_distance else None,
        active_points=[
            dataclasses.replace(
                a, proximity=proximity(a.proximity), desired_velocity=r_b @ a.desired_velocity
            )
            for a in result.active_points
        ],
        end_effector_velocity=r_b @ result.end_effector_velocity,
        end_effector_angular_velocity=r_b @ result.end_effector_angular_velocity,
        end_effector_pose=np.concatenate([p_b + r_b @ pose[:3], _quaternion(rotation)]),
        end_effector_twist=np.concatenate(
            [r_b @ result.end_effector_twist[:3], r_b @ result.end_effector_twist[3:]]
        ),
    )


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


def safety_qp(
    qdot_s: Array, lo: Array, hi: Array, g: Array, h: Array, metric: Array | None = None
) -> tuple[Array, bool]:
    """docs/step.md section 8, steps 3-4: the command nearest `qdot_s` under the constraints.

    `min (qdot - qdot_s)^T W (qdot - qdot_s)` (`W = metric`, the identity if None) under
    `lo <= qdot <= hi` and the dampers `g qdot >= h`; when they cannot all hold, the dampers
    become soft with weight `VIOLATION_WEIGHT` on their squared shortfall (a slack
    `s_k >= h_k - g_k qdot` per damper, `... + VIOLATION_WEIGHT |s|^2`; a negative slack is
    never optimal, so `s >= 0` needs no row). Either result is clamped to the bounds (rounding
    only).

    Returns:
        The command, and True when the dampers had to be softened (status `Infeasible`).
    """
    n, m = len(qdot_s), len(h)
    weight = np.eye(n) if metric is None else metric
    eye = np.eye(n)
    finite_hi, finite_lo = np.isfinite(hi), np.isfinite(lo)
    bound_rows = np.vstack([eye[finite_lo], -eye[finite_hi]])
    bound_values = np.concatenate([lo[finite_lo], -hi[finite_hi]])
    try:
        qdot, _, _ = solve_qp(
            weight,
            -weight @ qdot_s,
            np.vstack([g, bound_rows]),
            np.concatenate([h, bound_values]),
            tol=FEASIBILITY_TOLERANCE,
        )
        infeasible = False
    except InfeasibleQpError:
        hessian = np.block(
            [[weight, np.zeros((n, m))], [np.zeros((m, n)), VIOLATION_WEIGHT * np.eye(m)]]
        )
        rows = np.vstack(
            [np.hstack([g, np.eye(m)]), np.hstack([bound_rows, np.zeros((len(bound_values), m))])]
        )
        solution, _, _ = solve_qp(
            hessian,
            np.concatenate([-weight @ qdot_s, np.zeros(m)]),
            rows,
            np.concatenate([h, bound_values]),
            tol=FEASIBILITY_TOLERANCE,
        )
        qdot, infeasible = solution[:n], True
    return np.clip(qdot, lo, hi), infeasible


def link_point_jacobian(
    client: int, body: int, pybullet_link: int, point: Array, q: Array, *, angular: bool = False
) -> Array:
    """Linear Jacobian (3 x n, world) of world `point` fixed to a link of a PyBullet body at `q`.

    With `angular`, the 6 x n Jacobian (the angular rows below the linear ones).
    """
    pb = _pybullet()
    state = pb.getLinkState(body, pybullet_link, computeForwardKinematics=1, physicsClientId=client)
    rotation = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
    local = rotation.T @ (point - np.array(state[4]))
    zeros = [0.0] * len(q)
    linear, rotational = pb.calculateJacobian(
        body,
        pybullet_link,
        local.tolist(),
        [float(v) for v in q],
        zeros,
        zeros,
        physicsClientId=client,
    )
    return np.vstack([linear, rotational]) if angular else np.array(linear)


def _obstacle_frame(obstacle: Box | Capsule | ConvexHull) -> tuple[Array, Array]:
    """`worldMobstacle` (centre, rotation); the orientation normalised, as the service does."""
    quaternion = np.asarray(obstacle.orientation, dtype=np.float64)
    return obstacle.center, _quaternion_matrix(quaternion / np.linalg.norm(quaternion))


def _hull_points(hull: ConvexHull) -> Array:
    """A convex-hull obstacle's points, world frame.

    Its corners are among them; the others lie inside, and the Minkowski difference's hull
    absorbs them.
    """
    center, rotation = _obstacle_frame(hull)
    return center + hull.points @ rotation.T


def _capsule_ends(capsule: Capsule) -> Array:
    """The two ends of a capsule obstacle's segment (along its frame's z axis), world frame."""
    center, rotation = _obstacle_frame(capsule)
    axis = capsule.half_length * rotation[:, 2]
    return np.array([center - axis, center + axis])


def _closest_between_segments(p1: Array, q1: Array, p2: Array, q2: Array) -> tuple[Array, Array]:
    """The closest points of segments [p1, q1] and [p2, q2].

    Ericson, "Real-Time Collision Detection", 5.1.9; degenerate segments are points.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    if a == 0.0 and e == 0.0:
        return p1, p2
    if a == 0.0:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e == 0.0:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom != 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return p1 + s * d1, p2 + t * d2


def _real_edges(shape: HullShape) -> list[tuple[Array, Array]]:
    """The edges of a hull's solid, link frame: those whose two triangles are not coplanar.

    The diagonal of a flat face (a box's, or a mesh's quad split by qhull) is no edge of the
    solid: its normals agree to within `COPLANAR_DOT`.
    """
    neighbours: dict[tuple[tuple[float, ...], tuple[float, ...]], list[int]] = {}
    for facet, triangle in enumerate(shape.triangles):
        for i in range(3):
            ends = sorted((tuple(triangle[i]), tuple(triangle[(i + 1) % 3])))
            neighbours.setdefault((ends[0], ends[1]), []).append(facet)
    normals = shape.planes[:, :3]
    return [
        (np.array(a), np.array(b))
        for (a, b), facets in neighbours.items()
        if len(facets) != 2 or float(normals[facets[0]] @ normals[facets[1]]) <= 1.0 - COPLANAR_DOT
    ]


def _edge_proximities(
    shape: HullShape,
    position: Array,
    rotation: Array,
    obstacle: Obstacle,
    pair: Proximity,
    band: float,
) -> list[Proximity]:
    """The edge rows of one hull against `pair`'s obstacle (docs/step.md section 8).

    For every real edge ([`_real_edges`][]) whose closest point to the obstacle is closer than
    `band`, outside the obstacle (distance above 0), and inside the edge (more than `EDGE_END`
    from both ends, which are corners), that point; of those, the `EDGE_CANDIDATES` nearest at least
    `EDGE_SPREAD` from the pair's witness (the first on ties), then, nearest first, each at
    least `EDGE_SPREAD` from those taken, up to `EDGES_PER_SHAPE`. The point pair is the
    segment's exact closest pair with the obstacle (`_segment_pair`).
    """
    found: list[Proximity] = []
    for a_local, b_local in _real_edges(shape):
        a, b = position + rotation @ a_local, position + rotation @ b_local
        # The distance is 1-Lipschitz: no point of the edge is nearer than an end less half
        # its length. Only a bound to skip far edges; it changes no answer.
        projections, inside = _project(obstacle, np.array([a, b]))
        ends = np.where(inside, -1.0, 1.0) * np.linalg.norm(np.array([a, b]) - projections, axis=1)
        if float(np.min(ends)) - 0.5 * float(np.linalg.norm(b - a)) >= band:
            continue
        closest = _segment_pair(np.array([a, b]), 0.0, obstacle)
        if closest is None:
            continue
        on_link, on_obstacle, normal, distance = closest
        if (
            distance >= band
            or distance <= 0.0
            or np.linalg.norm(on_link - a) <= EDGE_END
            or np.linalg.norm(on_link - b) <= EDGE_END
            or np.linalg.norm(on_link - pair.point_on_link) < EDGE_SPREAD
        ):
            continue
        found.append(
            Proximity(
                link=pair.link,
                link_name=pair.link_name,
                obstacle=pair.obstacle,
                distance=float(distance),
                point_on_link=on_link,
                point_on_obstacle=on_obstacle,
                normal=normal,
            )
        )
    candidates = sorted(found, key=lambda c: c.distance)[:EDGE_CANDIDATES]
    taken: list[Proximity] = []
    for candidate in candidates:
        if len(taken) == EDGES_PER_SHAPE:
            break
        if all(
            np.linalg.norm(t.point_on_link - candidate.point_on_link) >= EDGE_SPREAD for t in taken
        ):
            taken.append(candidate)
    return taken


def _box_corners(box: Box) -> Array:
    """The 8 corners of a box, world frame."""
    center, rotation = _obstacle_frame(box)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return center + (signs * box.half_extents) @ rotation.T


def _project(obstacle: Obstacle, points: Array) -> tuple[Array, Array]:
    """The closest points of an obstacle's surface to `points` (k x 3), and which are inside.

    A point inside a box projects on the box's nearest face.
    """
    if isinstance(obstacle, Sphere):
        offsets = points - obstacle.center
        gaps = np.linalg.norm(offsets, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            directions = offsets / gaps[:, None]
        return obstacle.center + obstacle.radius * directions, gaps < obstacle.radius
    if isinstance(obstacle, ConvexHull):
        center, rotation = _obstacle_frame(obstacle)
        solid = _hull(-1, obstacle.points)
        found = [_point_to_hull(solid, rotation.T @ (p - center)) for p in points]
        projections = np.array([center + rotation @ closest for closest, _, _ in found])
        return projections, np.array([distance < 0.0 for _, distance, _ in found])
    if isinstance(obstacle, Capsule):
        a, b = _capsule_ends(obstacle)
        axis = np.array([_closest_on_segment(a, b, p) for p in points])
        offsets = points - axis
        gaps = np.linalg.norm(offsets, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            directions = offsets / gaps[:, None]
        return axis + obstacle.radius * directions, gaps < obstacle.radius
    center, rotation = _obstacle_frame(obstacle)
    half = obstacle.half_extents
    local = (points - center) @ rotation
    inside = np.all(np.abs(local) <= half, axis=1)
    projected = np.clip(local, -half, half)
    for k in np.flatnonzero(inside):
        axis = int(np.argmin(half - np.abs(local[k])))
        projected[k, axis] = half[axis] if local[k, axis] >= 0.0 else -half[axis]
    return center + projected @ rotation.T, inside


def _distance_bound(
    shape: CapsuleShape | HullShape, position: Array, rotation: Array, obstacle: Obstacle
) -> float:
    """A lower bound on a shape's distance to an obstacle, from the sphere around the shape.

    0 for a sphere obstacle, whose exact query is cheap.
    """
    if isinstance(obstacle, Sphere):
        return 0.0
    if isinstance(shape, CapsuleShape):
        center, radius = shape.position, shape.half_length + shape.radius
    else:
        center, radius = shape.center, shape.radius
    point = position + rotation @ center
    projection, inside = _project(obstacle, point[None, :])
    gap = float(np.linalg.norm(point - projection[0]))
    return (-gap if inside[0] else gap) - radius


def _segment_pair(
    ends: Array, radius: float, obstacle: Obstacle
) -> tuple[Array, Array, Array, float] | None:
    """The closest pair of a segment (2 x 3, world frame) swept by `radius` and an obstacle.

    As [`_pair_proximity`][] returns it; None without a direction (a sphere's centre on the
    segment, or two crossing segments).
    """
    if isinstance(obstacle, Box):
        return _polytope_pair(ends, radius, _box_corners(obstacle))
    if isinstance(obstacle, ConvexHull):
        return _polytope_pair(ends, radius, _hull_points(obstacle))
    if isinstance(obstacle, Capsule):
        c, on_axis = _closest_between_segments(ends[0], ends[1], *_capsule_ends(obstacle))
    else:
        c, on_axis = _closest_on_segment(ends[0], ends[1], obstacle.center), obstacle.center
    offset = c - on_axis
    norm = float(np.linalg.norm(offset))
    if norm == 0.0:
        return None
    normal = offset / norm
    return (
        c - radius * normal,
        on_axis + obstacle.radius * normal,
        normal,
        norm - radius - obstacle.radius,
    )


def _pair_proximity(
    shape: CapsuleShape | HullShape,
    position: Array,
    rotation: Array,
    obstacle: Obstacle,
) -> tuple[Array, Array, Array, float] | None:
    """The closest pair of one shape at `worldMlink = (position, rotation)` and an obstacle.

    Returns (point on the link, point on the obstacle, normal from the obstacle towards the
    link, signed distance), or None without a direction (a sphere's centre on a capsule's
    axis, or two crossing axes, never in practice).
    """
    if isinstance(shape, CapsuleShape):
        center = position + rotation @ shape.position
        axis = rotation @ shape.rotation[:, 2]
        ends = np.array([center - shape.half_length * axis, center + shape.half_length * axis])
        return _segment_pair(ends, shape.radius, obstacle)
    vertices = position + shape.vertices @ rotation.T
    if isinstance(obstacle, Box):
        return _polytope_pair(vertices, 0.0, _box_corners(obstacle))
    if isinstance(obstacle, ConvexHull):
        return _polytope_pair(vertices, 0.0, _hull_points(obstacle))
    if isinstance(obstacle, Capsule):
        return _polytope_pair(vertices, 0.0, _capsule_ends(obstacle), obstacle.radius)
    local = rotation.T @ (obstacle.center - position)
    closest, distance, outward = _point_to_hull(shape, local)
    # Outside, `outward` points from the hull to the centre; inside, it is the nearest facet's
    # normal, along which the sphere would leave: the link's way out is the opposite in both.
    normal = -(rotation @ outward)
    return (
        position + rotation @ closest,
        obstacle.center + obstacle.radius * normal,
        normal,
        distance - obstacle.radius,
    )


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
