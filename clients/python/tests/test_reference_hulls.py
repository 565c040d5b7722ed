"""The service against the numpy reference on robots of convex hulls, corner dampers acting.

Two arms of PyBullet's data, loaded as shipped, are served by the real server
(`--robot NAME=FILE[,tip=LINK]`): the 6-DOF xarm6 (`xarm/xarm6_robot.urdf`, 21 convex pieces
of its links' V-HACD meshes) and the panda (`franka_panda/panda.urdf` up to `panda_hand`, one
hull per link mesh, its fingers held at rest on the last link). The reference reads the same
files itself: its own OBJ reader, qhull's hulls (scipy), exact distances from a sphere's centre
to each hull's facets, and for the other obstacles the Minkowski difference of the hull's
corners and the obstacle's corners, points or segment (qhull again), where the core uses
parry's hulls and its GJK/EPA queries. Spheres, turned boxes, capsules and convex hulls are put
beside a random corner of a random hull, a few millimetres to centimetres clear of it (or into
it), so that the corner dampers of docs/step.md section 8 take part; the tasks cycle through
velocity, goal, twist and pose.

Tolerances, and why: between two polytopes GJK ends on the exact closest feature (and EPA, in
an overlap, on the exact facet of the Minkowski difference), so parry's distances and the
reference's agree to rounding (measured 1.4e-16 m on the xarm6, 2.2e-16 m on the panda; 1e-12
allowed), and the hard QP's answer is a linear solve of those numbers: qdot agrees to 1e-9
(measured 2.1e-13 and 2.2e-13). Between two segments (a hull's edge and a capsule's axis) GJK
stops at its tolerance, so both sides take the closed form there (docs/step.md section 8, the
edge rows). The soft QP of an infeasible step weighs the shortfalls by 1e8 and amplifies
rounding (measured 5.4e-9 and 1.4e-8; 1e-6 allowed, as in `test_safety_layer.py`). Measured
over the 48 inputs per arm (xarm6 / panda): corner rows in 48 / 48; rules 1, 2, 3, 4 of
section 8 in 9, 11, 6, 22 / 12, 11, 12, 13; the corner and edge rows move the QP's answer by
more than 1e-3 rad/s in 5 of 6 / 8 of 12.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pybullet_data
import pytest
from test_safety_layer import _layer_problems

from linkavoid import (
    AvoidanceMode,
    Box,
    Capsule,
    Client,
    Controller,
    ConvexHull,
    Params,
    Sphere,
    StepStatus,
)
from linkavoid.reference import (
    DEFAULT_PARAMS,
    HullShape,
    ReferenceModel,
    _edge_proximities,
    _hull,
    _real_edges,
)
from linkavoid.server import ServerProcess
from linkavoid.types import Proximity

XARM6 = Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_robot.urdf"
PANDA = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
# name: (description, tip); both as shipped.
ROBOTS = {"xarm6": (XARM6, None), "panda": (PANDA, "panda_hand")}
CASES = 48


@pytest.fixture(scope="module")
def xarm6() -> ReferenceModel:
    return ReferenceModel(XARM6)


# PyBullet's convex hulls carry a collision margin of 1 mm: its distances read that much less.
PYBULLET_HULL_MARGIN = 1e-3


def test_hull_distances_match_pybullets_collision_engine(xarm6: ReferenceModel) -> None:
    """The reference's hulls are the shapes PyBullet loads from the same file.

    PyBullet (Bullet's GJK on its own hulls of the same OBJ pieces, single precision) is the
    oracle: every (link, sphere) distance is PyBullet's plus its 1 mm margin, to 5e-5 m
    (measured: 0.9783 to 1.0000 mm over these 30 spheres).
    """
    rng = np.random.default_rng(2)
    client = pybullet.connect(pybullet.DIRECT)
    checked = 0
    try:
        robot = pybullet.loadURDF(str(XARM6), useFixedBase=True, physicsClientId=client)
        names = [
            pybullet.getJointInfo(robot, j, physicsClientId=client)[1].decode()
            for j in range(pybullet.getNumJoints(robot, physicsClientId=client))
        ]
        moving = [names.index(n) for n in xarm6.joint_names]
        # PyBullet's links of each body: from its joint's child up to the next moving joint.
        starts = [-1, *moving, len(names)]
        for _ in range(30):
            q = rng.uniform(0.8 * np.maximum(xarm6.lower, -3), 0.8 * np.minimum(xarm6.upper, 3))
            xarm6.set_q(q)
            for j, value in zip(moving, q, strict=True):
                pybullet.resetJointState(robot, j, float(value), physicsClientId=client)
            centre = rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 0.9])
            radius = float(rng.uniform(0.03, 0.1))
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_SPHERE, radius=radius, physicsClientId=client
            )
            body = pybullet.createMultiBody(0, shape, -1, centre.tolist(), physicsClientId=client)
            for proximity in xarm6.proximities([Sphere(centre, radius)], 0.3):
                points = [
                    point
                    for link in range(starts[proximity.link], starts[proximity.link + 1])
                    for point in pybullet.getClosestPoints(
                        robot, body, 0.5, linkIndexA=link, physicsClientId=client
                    )
                ]
                truth = min(point[8] for point in points) + PYBULLET_HULL_MARGIN
                assert proximity.distance == pytest.approx(truth, abs=5e-5)
                checked += 1
            pybullet.removeBody(body, physicsClientId=client)
    finally:
        pybullet.disconnect(client)
    assert checked > 30


def _unit_quaternion(rng: np.random.Generator) -> np.ndarray:
    quaternion = rng.normal(size=4)
    return quaternion / np.linalg.norm(quaternion)


def make_hull_cases(model: ReferenceModel, count: int, seed: int = 20261217) -> list[dict]:
    """Seeded inputs: one or two obstacles (spheres, turned boxes, capsules and convex hulls)
    beside a hull's corner."""
    rng = np.random.default_rng(seed)
    movable = [s for s in model.shapes if isinstance(s, HullShape) and s.link >= 1]
    cases = []
    for i in range(count):
        q = rng.uniform(0.8 * np.maximum(model.lower, -3.0), 0.8 * np.minimum(model.upper, 3.0))
        model.set_q(q)
        frames = model.link_frames()
        obstacles: list[Sphere | Box] = []
        for j in range(1 + i % 2):
            shape = movable[int(rng.integers(len(movable)))]
            position, rotation = frames[shape.link]
            corner = shape.vertices[int(rng.integers(len(shape.vertices)))]
            outwards = rotation @ (corner - shape.vertices.mean(axis=0))
            outwards /= np.linalg.norm(outwards)
            clearance = float(rng.uniform(-0.005, 0.03))
            anchor = position + rotation @ corner
            if (i + j) % 4 == 3:
                points = rng.normal(size=(12, 3)) * rng.uniform(0.02, 0.06, 3)
                reach = float(np.max(np.linalg.norm(points, axis=1)))
                centre = anchor + (reach + clearance) * outwards
                turn = _unit_quaternion(rng)
                obstacles.append(ConvexHull(points, center=centre, orientation=turn))
            elif (i + j) % 4 == 1:
                half = rng.uniform(0.02, 0.08, 3)
                # The box's centre beyond the corner by its half-diagonal: the corner is
                # `clearance` or more from it, depending on the box's (random) turn.
                centre = anchor + (float(np.linalg.norm(half)) + clearance) * outwards
                obstacles.append(Box(centre, half, orientation=_unit_quaternion(rng)))
            elif (i + j) % 4 == 2:
                radius, half_length = rng.uniform(0.02, 0.06), rng.uniform(0.02, 0.1)
                centre = anchor + (radius + clearance) * outwards
                turn = _unit_quaternion(rng)
                obstacles.append(Capsule(centre, half_length, radius, orientation=turn))
            else:
                radius = float(rng.uniform(0.02, 0.08))
                obstacles.append(Sphere(anchor + (radius + clearance) * outwards, radius))
        kwargs: dict = {}
        kind = ("velocity", "goal", "twist", "pose")[i % 4]
        model.set_q(q)
        x_e = model.end_effector_position()
        if kind == "velocity":
            kwargs["velocity"] = rng.uniform(-0.3, 0.3, 3)
        elif kind == "goal":
            kwargs["goal"] = x_e + rng.uniform(-0.3, 0.3, 3)
        elif kind == "twist":
            kwargs["twist"] = rng.uniform(-0.2, 0.2, 6)
            kwargs["rows"] = ["full", "position", [True, False, True, False, True, True]][i % 3]
        else:
            position = x_e + rng.uniform(-0.2, 0.2, 3)
            kwargs["pose"] = np.concatenate([position, _unit_quaternion(rng)])
            kwargs["rows"] = ["full", "orientation"][i % 2]
        if i % 3 == 0:
            kwargs["params"] = Params(damper_gain=float(rng.uniform(0.5, 3.0)))
        cases.append({"kind": kind, "q": q, "obstacles": obstacles, **kwargs})
    return cases


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def hull_outcomes(request: pytest.FixtureRequest):
    name = request.param
    urdf, tip = ROBOTS[name]
    model = ReferenceModel(urdf, tip=tip)
    option = f"{name}={urdf}" + (f",tip={tip}" if tip else "")
    out = []
    with (
        ServerProcess(extra_args=["--robot", option]) as server,
        Client(server.target, robot=name) as client,
    ):
        for case in make_hull_cases(model, CASES):
            kwargs = {k: v for k, v in case.items() if k not in ("kind", "q", "obstacles")}
            service = client.step(case["q"], case["obstacles"], **kwargs)
            ref = model.step(case["q"], case["obstacles"], **kwargs)
            rule, corners = model.last_safety_rule, model.last_corner_count
            # The same step without the corner rows: what they change.
            model.corner_dampers = False
            pairs_only = model.step(case["q"], case["obstacles"], **kwargs)
            model.corner_dampers = True
            # And without the edge rows alone.
            model.edge_dampers = False
            no_edges = model.step(case["q"], case["obstacles"], **kwargs)
            edges = corners - model.last_corner_count
            model.edge_dampers = True
            out.append((case, service, ref, rule, corners, pairs_only, edges, no_edges))
    return out


def test_service_agrees_with_the_reference_on_hulls(hull_outcomes) -> None:
    """qdot (1e-9; 1e-6 for the soft QP), status, violation, diagnostics, the closest pair and
    the end effector's pose and twist."""
    failures = []
    for i, (case, service, ref, rule, *_) in enumerate(hull_outcomes):
        problems = _layer_problems(service, ref, rule)
        if service.min_distance is None or ref.min_distance is None:
            problems.append("no closest pair")
        else:
            if abs(service.min_distance.distance - ref.min_distance.distance) > 1e-12:
                problems.append(
                    f"min_distance {service.min_distance.distance} vs {ref.min_distance.distance}"
                )
            if service.min_distance.link_name != ref.min_distance.link_name:
                problems.append("closest link differs")
        tolerance = 1e-6 if rule == 4 else 1e-9
        if not np.allclose(service.end_effector_twist, ref.end_effector_twist, atol=tolerance):
            problems.append("end_effector_twist")
        if not np.allclose(service.end_effector_pose[:3], ref.end_effector_pose[:3], atol=1e-12):
            problems.append("end_effector_pose position")
        # q and -q are one rotation.
        if abs(abs(float(service.end_effector_pose[3:] @ ref.end_effector_pose[3:])) - 1) > 1e-12:
            problems.append("end_effector_pose orientation")
        if problems:
            failures.append(f"input {i} ({case['kind']}, rule {rule}): " + "; ".join(problems))
    assert not failures, f"{len(failures)} of {len(hull_outcomes)} disagree:\n" + "\n".join(
        failures[:15]
    )


def test_the_corner_dampers_act(hull_outcomes) -> None:
    """Corner rows are stacked in most inputs, and in many they decide the answer: without them
    the reference is far from the service (which holds them), with them it agrees."""
    stacked = sum(corners > 0 for _, _, _, _, corners, *_ in hull_outcomes)
    deciding = [
        float(np.max(np.abs(service.qdot - pairs_only.qdot)))
        for _, service, _, rule, _, pairs_only, *_ in hull_outcomes
        if rule == 3
    ]
    infeasible = sum(service.status is StepStatus.INFEASIBLE for _, service, *_ in hull_outcomes)
    counts = {
        "with corner rows": stacked,
        "QP whose answer the corners change by > 1e-3 rad/s": sum(d > 1e-3 for d in deciding),
        "eq. 26 unchanged (rule 1)": sum(rule == 1 for _, _, _, rule, *_ in hull_outcomes),
        "infeasible": infeasible,
    }
    assert stacked >= 0.75 * len(hull_outcomes), counts
    assert all(v >= 3 for v in counts.values()), counts


def test_the_edge_rows_act(hull_outcomes) -> None:
    """Edge rows (docs/step.md section 8) are stacked in most inputs, and in some they change
    the answer: the agreement above holds them too (measured, xarm6 / panda: edge rows in 46 /
    47 of 48 inputs, 398 / 367 rows; the answer moved by more than 1e-3 rad/s in 17 / 8)."""
    stacked = sum(edges > 0 for *_, edges, _ in hull_outcomes)
    deciding = sum(
        float(np.max(np.abs(service.qdot - no_edges.qdot))) > 1e-3
        for _, service, *_, no_edges in hull_outcomes
    )
    assert stacked >= 0.75 * len(hull_outcomes), stacked
    assert deciding >= 3, deciding


def test_capsules_against_boxes_and_capsules_agree(
    client: Client, reference_model: ReferenceModel
) -> None:
    """The iiwa14's capsules against turned boxes, capsules and convex hulls.

    The Minkowski difference of a capsule's segment and a box or a hull is a polytope too; two
    capsules' segments have closest points in closed form. The service
    and the reference agree as above, 1e-9 in qdot (1e-6 for the soft QP); measured 1.5e-12
    (3.7e-9 in the 7 infeasible ones) over these 30 inputs.
    """
    rng = np.random.default_rng(8)
    failures, rules = [], set()
    for i in range(30):
        q = rng.uniform(0.8 * reference_model.lower, 0.8 * reference_model.upper)
        reference_model.set_q(q)
        frames = reference_model.link_frames()
        shape = reference_model.shapes[int(rng.integers(2, len(reference_model.shapes)))]
        position, rotation = frames[shape.link]
        outwards = rng.normal(size=3)
        outwards /= np.linalg.norm(outwards)
        half = rng.uniform(0.02, 0.1, 3)
        gap = shape.radius + float(np.linalg.norm(half)) + float(rng.uniform(-0.01, 0.03))
        centre = position + rotation @ shape.position + gap * outwards
        turn = _unit_quaternion(rng)
        if i % 3 == 0:
            obstacle = Capsule(centre - half[0] * outwards, half[1], half[0], orientation=turn)
        elif i % 3 == 1:
            obstacle = Box(centre, half, orientation=turn)
        else:
            points = rng.normal(size=(12, 3)) * half
            obstacle = ConvexHull(points, center=centre, orientation=turn)
        x_e = reference_model.end_effector_position()
        task = (
            {"velocity": rng.uniform(-0.3, 0.3, 3)}
            if i % 2
            else {"goal": x_e + rng.uniform(-0.3, 0.3, 3)}
        )
        service = client.step(q, [obstacle], **task)
        ref = reference_model.step(q, [obstacle], **task)
        rule = reference_model.last_safety_rule
        rules.add(rule)
        problems = _layer_problems(service, ref, rule)
        if problems:
            failures.append(f"input {i} (rule {rule}): " + "; ".join(problems))
    assert not failures, "\n".join(failures)
    assert rules == {1, 2, 3, 4}, rules


def test_xarm6_kinematics_match_pybullets(xarm6: ReferenceModel) -> None:
    """The reference's own kinematics of the xarm6 (the linear and angular rows of the 6 x n
    Jacobian, the end-effector frame) against PyBullet's `calculateJacobian` and `getLinkState`
    on the same file, to 1e-6 (PyBullet keeps the URDF's origins in single precision)."""
    bullet = ReferenceModel(XARM6, kinematics="pybullet")
    rng = np.random.default_rng(4)
    try:
        for _ in range(20):
            q = rng.uniform(np.maximum(xarm6.lower, -3.0), np.minimum(xarm6.upper, 3.0))
            xarm6.set_q(q)
            bullet.set_q(q)
            (x_e, r_e), (x_b, r_b) = xarm6.end_effector_frame(), bullet.end_effector_frame()
            np.testing.assert_allclose(x_e, x_b, atol=1e-6)
            np.testing.assert_allclose(r_e, r_b, atol=1e-6)
            np.testing.assert_allclose(
                xarm6.full_jacobian(xarm6.ee_link, x_e, q),
                bullet.full_jacobian(bullet.ee_link, x_e, q),
                atol=1e-6,
            )
    finally:
        bullet.close()


CLUTTER_SCENES = Path(__file__).resolve().parents[3] / "tests" / "reference" / "clutter_scenes.json"


def test_reference_follows_the_core_on_the_pandas_tunnel_problem() -> None:
    """The clutter benchmark's panda problem of seed 1, in a tunnel of boxes.

    It is the trace in which the hand, nearly parallel to a box, walked into it while only the
    pairs' witnesses were held back (issue 10). 400 steps of 10 ms in closed loop on the core's
    command (in process: bit for bit the service's, `test_pose_task.py`), with the benchmark's
    velocity task `K (g - x_e)` saturated at `v_e`. At every 10th step the reference computes
    the same command, 1e-9 as above (1e-6 in an infeasible step); the corner rows are stacked
    there and decide the command in several. Measured: 4.7e-12 rad/s; corner rows in 37 of the
    40 compared steps, moving the command by more than 1e-6 rad/s in 8 (comparing all 400
    steps of the same loop on the core's own `x_e`: 3.7e-12, 366 and 103). Since the hand-over
    band asks for `omega^2 s` (docs/step.md, section 6) the loop takes another path: corner
    rows in 37 of the 40, deciding in 3; since it asks for `omega^5 s`, 37 and 2. The loop runs
    on the common defaults (the table of docs/step.md section 0): with the panda's own the loop
    takes another path, on which the corner rows decide in none of the 40.
    """
    import json

    robot = json.loads(CLUTTER_SCENES.read_text())["robots"]["panda"]
    problem = next(p for p in robot["problems"] if int(p["seed"]) == 1)
    urdf = Path(pybullet_data.getDataPath()) / robot["urdf"]
    model = ReferenceModel(urdf, tip=robot["tip"])
    core = Controller.from_urdf(str(urdf), name="panda", tip=robot["tip"])
    boxes = [
        Box(b["center"], b["half_extents"], orientation=b["orientation"]) for b in problem["boxes"]
    ]
    q, goal = np.array(problem["start_q"]), np.array(problem["goal"])
    params = DEFAULT_PARAMS
    compared = stacked = deciding = 0
    failures = []
    for k in range(400):
        model.set_q(q)
        force = params.attractive_gain * (goal - model.end_effector_position())
        velocity = force * min(1.0, params.max_end_effector_speed / np.linalg.norm(force))
        result = core.step(q, boxes, velocity=velocity, params=params)
        if k % 10 == 0:
            ref = model.step(q, boxes, velocity=velocity, params=params)
            tolerance = 1e-6 if model.last_safety_rule == 4 else 1e-9
            if not np.allclose(result.qdot, ref.qdot, rtol=0, atol=tolerance):
                failures.append(f"step {k}: {np.max(np.abs(result.qdot - ref.qdot)):.1e}")
            compared += 1
            if model.last_corner_count:
                stacked += 1
                model.corner_dampers = False
                pairs_only = model.step(q, boxes, velocity=velocity, params=params)
                model.corner_dampers = True
                deciding += bool(np.max(np.abs(pairs_only.qdot - result.qdot)) > 1e-6)
        q = q + 0.01 * result.qdot
    assert not failures, failures
    assert compared == 40 and stacked >= 30 and deciding >= 2, (compared, stacked, deciding)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_the_other_modes_agree_on_hulls(name: str) -> None:
    """The report's closest-point mode (three rows, eq. 19-26) and the layer switched off
    (section 7's limits), on the same kind of inputs, against the core in process (bit for bit
    the service's, `test_pose_task.py`): 1e-9 in qdot (1e-6 for the soft QP) and the same
    status. Measured over these 24 inputs per arm (xarm6 / panda): 1.4e-13 / 5.5e-13 with the
    layer off, 1.4e-13 / 4.6e-14 closest-point (1.0e-8 / 4.5e-8 in the infeasible steps)."""
    urdf, tip = ROBOTS[name]
    model = ReferenceModel(urdf, tip=tip)
    core = Controller.from_urdf(str(urdf), name=name, tip=tip)
    failures = []
    for i, case in enumerate(make_hull_cases(model, 24, seed=5)):
        kwargs = {k: v for k, v in case.items() if k not in ("kind", "q", "obstacles")}
        kwargs["params"] = (
            Params(mode=AvoidanceMode.CLOSEST_POINT) if i % 2 else Params(safety_layer=False)
        )
        expected = core.step(case["q"], case["obstacles"], **kwargs)
        ref = model.step(case["q"], case["obstacles"], **kwargs)
        tolerance = 1e-6 if model.last_safety_rule == 4 else 1e-9
        if not np.allclose(expected.qdot, ref.qdot, rtol=0, atol=tolerance):
            failures.append(f"input {i}: qdot {np.max(np.abs(expected.qdot - ref.qdot)):.1e}")
        if expected.status != ref.status:
            failures.append(f"input {i}: {expected.status.name} vs {ref.status.name}")
    assert not failures, failures


def test_edge_rows_hold_the_far_end_of_a_contact_along_a_box_edge() -> None:
    """A sheared bar lying across a box's top edge (docs/step.md section 8, the edge rows).

    The bar's two lower long edges cross the box's edge `x = 0.1, z = 0` at heights `z_e` of
    3 and 5 mm, sloping down by `s = -0.2` along x; the pair's witness is on the lower one.
    Each crossing's closest point to the box is the foot of the perpendicular from the box's
    edge in the xz plane: at `x - 0.1 = -s z_e / (1 + s^2)`, distance `z_e / sqrt(1 + s^2)`.
    Every other edge's closest point is one of its ends (a corner) or outside the band, so the
    far crossing is the one edge row.
    """
    slope, tilt, height = -0.2, 0.05, 0.05

    def bottom(x: float, y: float) -> float:
        return 0.004 + slope * (x - 0.1) + tilt * y

    corners = np.array(
        [
            [x, y, bottom(x, y) + dz]
            for x in (0.05, 0.25)
            for y in (-0.02, 0.02)
            for dz in (0.0, height)
        ]
    )
    bar = _hull(1, corners)
    assert len(_real_edges(bar)) == 12  # a parallelepiped's, no face diagonal among them
    box = Box([0.0, 0.0, -0.1], [0.1, 0.1, 0.1])

    def crossing(y: float) -> tuple[np.ndarray, float]:
        z_e = bottom(0.1, y)
        dx = -slope * z_e / (1.0 + slope**2)
        point = np.array([0.1 + dx, y, z_e + slope * dx])
        return point, z_e / np.sqrt(1.0 + slope**2)

    witness, witness_distance = crossing(-0.02)
    pair = Proximity(
        link=1,
        link_name="bar",
        obstacle=0,
        distance=witness_distance,
        point_on_link=witness,
        point_on_obstacle=np.array([0.1, -0.02, 0.0]),
        normal=(witness - [0.1, -0.02, 0.0]) / witness_distance,
    )
    rows = _edge_proximities(bar, np.zeros(3), np.eye(3), box, pair, 0.04)
    far, far_distance = crossing(0.02)
    assert len(rows) == 1
    assert rows[0].distance == pytest.approx(far_distance, abs=1e-12)
    np.testing.assert_allclose(rows[0].point_on_link, far, atol=1e-12)
    np.testing.assert_allclose(rows[0].point_on_obstacle, [0.1, 0.02, 0.0], atol=1e-12)
    np.testing.assert_allclose(rows[0].normal, (far - [0.1, 0.02, 0.0]) / far_distance, atol=1e-12)
