"""Makes the PyBullet reference data under tests/reference/ that the Rust tests compare against.

    .venv/bin/python tools/make_reference.py            # write the files
    .venv/bin/python tools/make_reference.py --check    # regenerate in memory, compare, exit 1
                                                        # if the committed files differ (JSON
                                                        # numbers by 1e-14, copies in bytes)

Everything is seeded, so two runs with the same PyBullet give the same files. PyBullet runs in
DIRECT mode with fixed bases at the world origin.

Kinematics (`kinematics_<robot>.json`, four robots: our iiwa14, PyBullet's kuka_iiwa, panda and
xarm6). Per sample: `q`, the URDF link frame of
every link on the base-tip chain (fixed links included), and linear and angular Jacobians at two
world points: on a random link of the chain before the tip, and on the tip link, each within
0.1 m of its link's origin along every axis of the link frame.

- Link frames. PyBullet's `getLinkState(...)[4:6]` (`worldLinkFramePosition/Orientation`) holds
  the URDF link frame but only in single precision (it differs from the double-precision frame by
  up to ~1e-7). We therefore derive the link frame in double precision from the centre-of-mass
  frame `[0:2]` and the link's inertial frame `[2:4]` (`worldMlink = worldMcom * inv(linkMcom)`),
  and assert that it agrees with `[4:6]` to single precision. Quaternions are written with w >= 0.
- Jacobians. PyBullet's guide says `calculateJacobian` takes the point in the link's
  centre-of-mass frame, but PyBullet 3.2.7 takes it from the URDF link frame's origin along the
  axes of the inertial frame (PyBullet turns that frame to the inertia's principal axes when the
  tensor has products of inertia, as the xarm6's links do; for the iiwa and the panda it is the
  link frame's axes). With the COM-frame reading the linear Jacobians are off by centimetres at
  links whose COM is off their origin, with the link frame's axes by up to 2.4 cm on the xarm6.
  We convert the world point accordingly, and check both Jacobians against central finite
  differences of the double-precision link frames (to 1e-6), so a change of convention in
  PyBullet would stop the script rather than slip into the data.
- For the Panda, PyBullet also counts the two finger joints as degrees of freedom: their
  Jacobian columns (always zero on the arm's chain) are dropped and the fingers stay at 0.

The script also checks that urdf/iiwa14.urdf gives the same link frames as PyBullet's
kuka_iiwa/model.urdf (lbr_iiwa_* names) at random q. That model writes pi/2 and pi with 11
decimals (1.57079632679, 3.14159265359); ours writes them in full, so the two agree to 1e-11
(measured 9.4e-12, checked < 1e-10); loaded with its literals written in full, the model agrees
with ours to 1e-12 (measured: bit for bit), which is checked. It checks too that PyBullet reads
our URDF capsules as we mean them (`length` = the segment, along the collision frame's z).

Proximity (`proximity_primitives.json`): `getClosestPoints` between spheres, capsules and boxes
(sphere-sphere, sphere-capsule, capsule-capsule, sphere-box at faces, edges and corners, and
capsule-box), with a quarter penetrating. Capsules stand along their local z with `half_length`
half the segment's length (PyBullet's GEOM_CAPSULE `height` is the full segment length).

PyBullet rounds every box by a collision margin of 1 mm (its box is the box shrunk by 1 mm,
swept by a 1 mm ball), which is wrong by up to 0.73 mm at corners. Minkowski sums are
associative, so we ask PyBullet about a box 1 mm larger in each half extent against a sphere or
capsule 1 mm thinner: that pair has exactly the distance of the pair we record, and both of its
points lie 1 mm along the normal from ours, which we subtract. Every pair is also computed in
closed form here (point-segment, segment-segment and point-box distances; for a capsule and a
box, the distance of the box to the capsule's segment, which the generator keeps out of the
box, found by golden-section search on that convex function); a pair is kept only where
PyBullet and the closed form agree within PROXIMITY_TOL, and the largest disagreement kept is
printed (measured: 3e-16 m in distance, 3e-10 m in points, 3e-10 in the normal). So the data
supports comparisons to 1e-9 m in distance and points and 1e-9 in the normal's components.
Of 306 pairs drawn, 5 are dropped: 2 penetrating capsule-box pairs where PyBullet's GJK/EPA is
wrong (by 0.06 m and 0.16 m in distance), and 3 spheres with their centre inside a box where
PyBullet's points are off by 1.5e-9 to 2e-8 m. No cylinder pairs are made (the schema allows them).
The file's top-level `tolerance` is PROXIMITY_TOL.

PyBullet's own files (`pybullet_data/`). The Rust tests load some of PyBullet's robot
descriptions and meshes with our loader (PYBULLET_FILES: the URDFs of the kinematics references
and the collision meshes they name, and the kuka_iiwa meshes the envelope test reads). So that
`cargo test` needs no Python environment, the script copies them byte for byte from the installed
`pybullet_data` (PyBullet 3.2.7) into tests/reference/pybullet_data/ under the same relative
paths, with PyBullet's license (zlib) and a README naming the source; `--check` compares the
copies too.
"""

import argparse
import importlib.metadata
import json
import math
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "tests" / "reference"
PB_DATA = Path(pybullet_data.getDataPath())
N_SAMPLES = 1000
FD_STEP = 1e-6
FD_TOL = 1e-6
FRAME_TOL = 1e-12
FLOAT32_TOL = 1e-6
BOX_MARGIN = 0.001  # PyBullet's collision margin of a GEOM_BOX
PROXIMITY_TOL = 1e-9

ROBOTS = [
    # robot, urdf (as written into the file), base link, tip link, seed
    ("iiwa14", "urdf/iiwa14.urdf", "iiwa_link_0", "iiwa_link_ee", 14),
    (
        "kuka_iiwa",
        "pybullet_data/kuka_iiwa/model.urdf",
        "lbr_iiwa_link_0",
        "lbr_iiwa_link_7",
        15,
    ),
    ("panda", "pybullet_data/franka_panda/panda.urdf", "panda_link0", "panda_hand", 16),
    ("xarm6", "pybullet_data/xarm/xarm6_robot.urdf", "world", "link6", 17),
]


# PyBullet's files the Rust tests read, relative to pybullet_data (copied by `pybullet_files`).
PYBULLET_FILES = [
    "kuka_iiwa/model.urdf",
    *(f"kuka_iiwa/meshes/link_{i}.{ext}" for i in range(8) for ext in ("stl", "obj")),
    "franka_panda/LICENSE.txt",
    "franka_panda/panda.urdf",
    *(
        f"franka_panda/meshes/collision/{name}.obj"
        for name in ["finger", "hand"] + [f"link{i}" for i in range(8)]
    ),
    "xarm/xarm6_robot.urdf",
    *(
        f"xarm/xarm_description/meshes/xarm6/collision/{name}_vhacd.obj"
        for name in ["base"] + [f"link{i}" for i in range(1, 7)]
    ),
]


def urdf_path(name):
    if name.startswith("pybullet_data/"):
        return PB_DATA / name[len("pybullet_data/") :]
    return REPO / name


# ----------------------------------------------------------------------------------------------
# Rigid transforms in double precision (PyBullet's own helpers work in single precision)


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def quat_conj(q):
    return (-q[0], -q[1], -q[2], q[3])


def quat_matrix(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def canonical(q):
    n = math.sqrt(sum(c * c for c in q))
    q = [c / n for c in q]
    return [-c for c in q] if q[3] < 0 else q


def rotation_vector(r):
    """Axis times angle of rotation matrix r (small angles are all we need here)."""
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2
    s = np.linalg.norm(w)
    c = (np.trace(r) - 1) / 2
    angle = math.atan2(s, c)
    return w if s < 1e-15 else w * angle / s


# ----------------------------------------------------------------------------------------------
# Kinematics


class Chain:
    """A robot loaded in PyBullet, seen as the chain from `base` to `tip`."""

    def __init__(self, client, path, base, tip):
        self.c = client
        self.body = p.loadURDF(
            str(path),
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
        n = p.getNumJoints(self.body, physicsClientId=client)
        info = [p.getJointInfo(self.body, j, physicsClientId=client) for j in range(n)]
        self.link_index = {i[12].decode(): i[0] for i in info}
        root = p.getBodyInfo(self.body, physicsClientId=client)[0].decode()
        self.link_index[root] = -1
        if base != root:
            raise SystemExit(f"{path}: base {base} is not the root {root}")
        parent = {i[0]: i[16] for i in info}
        chain = []
        j = self.link_index[tip]
        while j != -1:
            chain.append(j)
            j = parent[j]
        self.chain = [-1] + chain[::-1]  # PyBullet link indices, base first
        self.names = {v: k for k, v in self.link_index.items()}
        # Movable joints in PyBullet's order (the Jacobian's columns); ours are those on the chain.
        self.movable = [i[0] for i in info if i[2] != p.JOINT_FIXED]
        self.joints = [j for j in self.chain[1:] if info[j][2] != p.JOINT_FIXED]
        self.joint_names = [info[j][1].decode() for j in self.joints]
        self.limits = [(info[j][8], info[j][9]) for j in self.joints]
        self.columns = [self.movable.index(j) for j in self.joints]

    def set_q(self, q):
        full = dict.fromkeys(self.movable, 0.0)
        full.update(zip(self.joints, q))
        for j, v in full.items():
            p.resetJointState(self.body, j, v, physicsClientId=self.c)
        return [full[j] for j in self.movable]

    def frame(self, link):
        """The URDF link frame (position, quaternion xyzw), in double precision."""
        if link == -1:
            com_p, com_q = p.getBasePositionAndOrientation(
                self.body, physicsClientId=self.c
            )
            dyn = p.getDynamicsInfo(self.body, -1, physicsClientId=self.c)
            loc_p, loc_q = dyn[3], dyn[4]
            single = None
        else:
            s = p.getLinkState(
                self.body, link, computeForwardKinematics=True, physicsClientId=self.c
            )
            com_p, com_q, loc_p, loc_q = s[0], s[1], s[2], s[3]
            single = (s[4], s[5])
        q = quat_mul(com_q, quat_conj(loc_q))
        pos = np.array(com_p) - quat_matrix(q) @ np.array(loc_p)
        if single is not None:
            d = max(
                np.abs(pos - single[0]).max(),
                min(
                    np.abs(np.subtract(q, single[1])).max(),
                    np.abs(np.add(q, single[1])).max(),
                ),
            )
            assert d < FLOAT32_TOL, f"link frame differs from getLinkState[4:6] by {d}"
        return pos, np.array(q)

    def inertial_orientation(self, link):
        """The inertial frame's orientation in the link frame (PyBullet's, principal axes)."""
        return p.getDynamicsInfo(self.body, link, physicsClientId=self.c)[4]

    def frames(self):
        return {j: self.frame(j) for j in self.chain}

    def jacobian(self, full_q, link, world_point):
        # PyBullet's guide says localPosition is relative to the centre of mass; this PyBullet
        # takes it from the URDF link frame's origin along the axes of the inertial frame
        # (finite differences below tell the readings apart).
        pos, quat = self.frame(link)
        inertial = self.inertial_orientation(link)
        local = quat_matrix(quat_mul(quat, inertial)).T @ (world_point - pos)
        zeros = [0.0] * len(full_q)
        lin, ang = p.calculateJacobian(
            self.body,
            link,
            local.tolist(),
            full_q,
            zeros,
            zeros,
            physicsClientId=self.c,
        )
        lin, ang = np.array(lin)[:, self.columns], np.array(ang)[:, self.columns]
        return lin, ang


def fd_jacobian(chain, q, link, world_point):
    pos, quat = chain.frame(link)
    r0 = quat_matrix(quat)
    in_link = r0.T @ (world_point - pos)
    lin = np.zeros((3, len(q)))
    ang = np.zeros((3, len(q)))
    for k in range(len(q)):
        plus, minus = list(q), list(q)
        plus[k] += FD_STEP
        minus[k] -= FD_STEP
        chain.set_q(plus)
        pp, qp = chain.frame(link)
        chain.set_q(minus)
        pm, qm = chain.frame(link)
        rp, rm = quat_matrix(qp), quat_matrix(qm)
        lin[:, k] = ((pp + rp @ in_link) - (pm + rm @ in_link)) / (2 * FD_STEP)
        ang[:, k] = rotation_vector(rp @ rm.T) / (2 * FD_STEP)
    chain.set_q(q)
    return lin, ang


def floats(a):
    return [float(x) for x in np.asarray(a).ravel()]


def kinematics(client, robot, urdf, base, tip, seed):
    chain = Chain(client, urdf_path(urdf), base, tip)
    rng = np.random.default_rng(seed)
    moving = [j for j in chain.chain if j != -1]
    worst_fd = 0.0
    samples = []
    for _ in range(N_SAMPLES):
        q = [float(rng.uniform(lo, hi)) for lo, hi in chain.limits]
        full_q = chain.set_q(q)
        frames = chain.frames()
        links = {
            chain.names[j]: {
                "position": floats(pos),
                "quaternion_xyzw": canonical(floats(quat)),
            }
            for j, (pos, quat) in frames.items()
        }
        jac_links = [int(rng.choice(moving[:-1])), moving[-1]]
        jacobians = []
        for j in jac_links:
            pos, quat = frames[j]
            point = pos + quat_matrix(quat) @ rng.uniform(-0.1, 0.1, 3)
            lin, ang = chain.jacobian(full_q, j, point)
            fd_lin, fd_ang = fd_jacobian(chain, q, j, point)
            err = max(np.abs(lin - fd_lin).max(), np.abs(ang - fd_ang).max())
            worst_fd = max(worst_fd, err)
            assert err < FD_TOL, f"{robot}: Jacobian of {chain.names[j]} off by {err}"
            jacobians.append(
                {
                    "link": chain.names[j],
                    "point": floats(point),
                    "linear": [floats(row) for row in lin],
                    "angular": [floats(row) for row in ang],
                }
            )
        samples.append({"q": q, "links": links, "jacobians": jacobians})
    print(
        f"{robot}: {len(samples)} samples; Jacobians agree with finite differences to {worst_fd:.1e}"
    )
    return {
        "robot": robot,
        "urdf": urdf,
        "base_link": base,
        "tip_link": tip,
        "joint_names": chain.joint_names,
        "samples": samples,
    }


def check_same_frames(client):
    """urdf/iiwa14.urdf and PyBullet's kuka_iiwa/model.urdf give the same link frames."""
    ours = Chain(client, REPO / "urdf/iiwa14.urdf", "iiwa_link_0", "iiwa_link_7")
    model = PB_DATA / "kuka_iiwa/model.urdf"
    text = model.read_text()
    text = text.replace("1.57079632679", repr(math.pi / 2)).replace(
        "3.14159265359", repr(math.pi)
    )
    text = text.replace('filename="meshes/', f'filename="{model.parent}/meshes/')
    with tempfile.TemporaryDirectory() as tmp:
        full = Path(tmp) / "model_full_pi.urdf"
        full.write_text(text)
        theirs = {
            "as shipped": Chain(client, model, "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
            "pi in full": Chain(client, full, "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
        }
    rng = np.random.default_rng(3)
    worst = dict.fromkeys(theirs, 0.0)
    for _ in range(300):
        q = [float(rng.uniform(lo, hi)) for lo, hi in ours.limits]
        ours.set_q(q)
        mine = ours.frames()
        for key, other in theirs.items():
            other.set_q(q)
            for j, (pos, quat) in other.frames().items():
                name = other.names[j].replace("lbr_iiwa_", "iiwa_")
                mp, mq = mine[ours.link_index[name]]
                dq = min(np.abs(mq - quat).max(), np.abs(mq + quat).max())
                worst[key] = max(worst[key], np.abs(mp - pos).max(), dq)
    print(
        "iiwa14 vs kuka_iiwa/model.urdf link frames: "
        + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
    )
    assert worst["pi in full"] < FRAME_TOL, worst
    assert worst["as shipped"] < 1e-10, worst


def check_capsules_load(client):
    """PyBullet reads our URDF capsules as we mean them: `length` is the segment, along z.

    Each link's capsule is probed with a tiny sphere placed beyond one end of its segment and
    beside its middle; the distances must be those of the capsule as urdf/NOTES.md describes it.
    """
    ours = Chain(client, REPO / "urdf/iiwa14.urdf", "iiwa_link_0", "iiwa_link_ee")
    ours.set_q([0.0] * len(ours.joints))
    probe = p.createCollisionShape(p.GEOM_SPHERE, radius=0.001, physicsClientId=client)
    worst = 0.0
    for link in ET.parse(REPO / "urdf/iiwa14.urdf").getroot().findall("link"):
        for col in link.findall("collision"):
            geom = col.find("geometry/capsule")
            xyz = np.array([float(v) for v in col.find("origin").get("xyz").split()])
            r, p_, y = (float(v) for v in col.find("origin").get("rpy").split())
            # URDF rpy as a quaternion (fixed axes x, y, z), in double precision.
            qx = (math.sin(r / 2), 0.0, 0.0, math.cos(r / 2))
            qy = (0.0, math.sin(p_ / 2), 0.0, math.cos(p_ / 2))
            qz = (0.0, 0.0, math.sin(y / 2), math.cos(y / 2))
            rot = quat_matrix(quat_mul(qz, quat_mul(qy, qx)))
            radius, half = float(geom.get("radius")), float(geom.get("length")) / 2
            pos, quat = ours.frame(ours.link_index[link.get("name")])
            to_world = quat_matrix(quat)
            x_axis = rot[:, 0]
            for local, want in [
                (xyz + rot[:, 2] * (half + radius + 0.05), 0.05),
                (xyz + x_axis * (radius + 0.03), 0.03),
            ]:
                at = pos + to_world @ local
                body = p.createMultiBody(
                    0, probe, basePosition=at.tolist(), physicsClientId=client
                )
                hits = p.getClosestPoints(
                    ours.body,
                    body,
                    1.0,
                    linkIndexA=ours.link_index[link.get("name")],
                    physicsClientId=client,
                )
                p.removeBody(body, physicsClientId=client)
                d = min(h[8] for h in hits) + 0.001
                worst = max(worst, abs(d - want))
    print(
        f"iiwa14 capsules as PyBullet loads them: probe distances agree to {worst:.1e}"
    )
    assert worst < 1e-9, worst


# ----------------------------------------------------------------------------------------------
# Proximity: closed forms


def random_quat(rng):
    q = rng.normal(size=4)
    return canonical(list(q / np.linalg.norm(q)))


def seg_closest(p0, p1, x):
    d = p1 - p0
    t = np.clip((x - p0) @ d / (d @ d), 0.0, 1.0)
    return p0 + t * d


def seg_seg(p1, q1, p2, q2):
    """Closest points of segments p1-q1 and p2-q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c = d1 @ r
    b = d1 @ d2
    if a < 1e-14 and e < 1e-14:
        return p1, p2
    if a < 1e-14:
        return p1, p2 + np.clip(f / e, 0, 1) * d2
    if e < 1e-14:
        return p1 + np.clip(-c / a, 0, 1) * d1, p2
    denom = a * e - b * b
    s = np.clip((b * f - c * e) / denom, 0, 1) if denom > 1e-14 else 0.0
    t = (b * s + f) / e
    if t < 0:
        t, s = 0.0, np.clip(-c / a, 0, 1)
    elif t > 1:
        t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return p1 + s * d1, p2 + t * d2


def segment(shape):
    z = quat_matrix(shape["quaternion_xyzw"])[:, 2]
    c = np.array(shape["position"])
    return c - shape["half_length"] * z, c + shape["half_length"] * z


def box_frame(shape):
    return np.array(shape["position"]), quat_matrix(shape["quaternion_xyzw"])


def box_closest(box, x):
    """Closest point of the box to x, and the signed distance (negative inside)."""
    c, r = box_frame(box)
    h = np.array(box["half_extents"])
    local = r.T @ (x - c)
    clamped = np.clip(local, -h, h)
    if np.any(local != clamped):
        return c + r @ clamped, np.linalg.norm(local - clamped)
    # Inside: the nearest face.
    gaps = h - np.abs(local)
    k = int(np.argmin(gaps))
    face = local.copy()
    face[k] = math.copysign(h[k], local[k])
    return c + r @ face, -gaps[k]


def segment_box(box, a, b):
    """Closest points of segment a-b and the box, when the segment stays outside the box."""
    # The distance to a convex set is convex along the segment: golden-section search, then the
    # exact closest point of the box to the best point of the segment.
    lo, hi = 0.0, 1.0
    g = (math.sqrt(5) - 1) / 2

    def f(t):
        return box_closest(box, a + t * (b - a))[1]

    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(200):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
    best = min([(f(t), t) for t in (0.0, 1.0, (lo + hi) / 2)])
    t = best[1]
    ps = a + t * (b - a)
    # Refine: the closest point of the segment to the box's closest point, a few times.
    for _ in range(50):
        pb, _ = box_closest(box, ps)
        ps = seg_closest(a, b, pb)
    pb, d = box_closest(box, ps)
    return ps, pb, d


def exact(shape1, shape2):
    """Closed-form (distance, point1, point2, normal_2_to_1) of a pair."""
    k1, k2 = shape1["kind"], shape2["kind"]
    if k2 == "box" and k1 != "box":
        r1 = shape1["radius"]
        if k1 == "sphere":
            c = np.array(shape1["position"])
            pb, sd = box_closest(shape2, c)
            n = (
                c - pb
            ) / sd  # also right inside, where sd < 0 and c - pb points inwards
            return sd - r1, c - r1 * n, pb, n
        a, b = segment(shape1)
        ps, pb, d = segment_box(shape2, a, b)
        assert d > 0, "a capsule's segment inside the box is not generated"
        n = (ps - pb) / d
        return d - r1, ps - r1 * n, pb, n
    if k1 == "box":
        d, p2, p1, n = exact(shape2, shape1)
        return d, p1, p2, -n
    c1 = segment(shape1) if k1 == "capsule" else (np.array(shape1["position"]),) * 2
    c2 = segment(shape2) if k2 == "capsule" else (np.array(shape2["position"]),) * 2
    x1, x2 = seg_seg(c1[0], c1[1], c2[0], c2[1])
    dist = np.linalg.norm(x1 - x2)
    n = (x1 - x2) / dist
    r1, r2 = shape1["radius"], shape2["radius"]
    return dist - r1 - r2, x1 - r1 * n, x2 + r2 * n, n


# ----------------------------------------------------------------------------------------------
# Proximity: PyBullet


def pb_body(client, shape, grow):
    """A PyBullet body for `shape`; boxes grow and round shapes shrink by `grow` (the margin)."""
    kind = shape["kind"]
    if kind == "sphere":
        col = p.createCollisionShape(
            p.GEOM_SPHERE, radius=shape["radius"] - grow, physicsClientId=client
        )
    elif kind == "capsule":
        col = p.createCollisionShape(
            p.GEOM_CAPSULE,
            radius=shape["radius"] - grow,
            height=2 * shape["half_length"],
            physicsClientId=client,
        )
    else:
        col = p.createCollisionShape(
            p.GEOM_BOX,
            halfExtents=[h + BOX_MARGIN for h in shape["half_extents"]],
            physicsClientId=client,
        )
    return p.createMultiBody(
        0,
        col,
        basePosition=shape["position"],
        baseOrientation=shape["quaternion_xyzw"],
        physicsClientId=client,
    )


def pybullet_pair(client, shape1, shape2):
    with_box = "box" in (shape1["kind"], shape2["kind"])
    grow = BOX_MARGIN if with_box else 0.0
    a = pb_body(client, shape1, grow)
    b = pb_body(client, shape2, grow)
    points = p.getClosestPoints(a, b, 10.0, physicsClientId=client)
    p.removeBody(a, physicsClientId=client)
    p.removeBody(b, physicsClientId=client)
    best = min(points, key=lambda c: c[8])
    n = np.array(best[7])  # contactNormalOnB: from B (shape2) towards A (shape1)
    # Both of PyBullet's points lie `grow` from ours, in the direction from the box to the
    # round shape.
    shift = grow * n if shape2["kind"] == "box" else -grow * n
    p1 = np.array(best[5]) - shift
    p2 = np.array(best[6]) - shift
    return best[8], p1, p2, n


def make_shape(rng, kind, centre=None):
    s = {"kind": kind}
    if kind in ("sphere", "capsule"):
        s["radius"] = float(rng.uniform(0.02, 0.15))
    if kind == "capsule":
        s["half_length"] = float(rng.uniform(0.02, 0.25))
    if kind == "box":
        s["half_extents"] = floats(rng.uniform(0.03, 0.3, 3))
    s["position"] = floats(rng.uniform(-0.3, 0.3, 3) if centre is None else centre)
    s["quaternion_xyzw"] = random_quat(rng)
    return s


def place_near(rng, fixed, moving_kind, penetrate):
    """A shape of `moving_kind` near `fixed`, penetrating (shallowly) or apart by up to 0.3 m."""
    for _ in range(1000):
        s = make_shape(rng, moving_kind)
        want = (
            -rng.uniform(0.002, 0.5 * s["radius"])
            if penetrate
            else rng.uniform(0.002, 0.3)
        )
        try:
            # Move along the normal (from s towards `fixed`) to the wanted distance, then check.
            d, _, _, n = exact(fixed, s)
            s["position"] = floats(np.array(s["position"]) + (d - want) * n)
            d2, *_ = exact(fixed, s)
        except AssertionError:
            continue  # a capsule's segment went into the box
        if (d2 < 0) == penetrate and abs(d2) > 1e-3:
            return s
    raise RuntimeError("could not place a shape")


def box_feature_sphere(rng, box, feature, penetrate):
    """A sphere whose closest box feature is a face, an edge or a corner."""
    c, r = box_frame(box)
    h = np.array(box["half_extents"])
    radius = float(rng.uniform(0.02, 0.15))
    signs = rng.choice([-1.0, 1.0], 3)
    n_out = {"face": 1, "edge": 2, "corner": 3}[feature]
    axes = rng.permutation(3)[:n_out]
    local = rng.uniform(-0.9, 0.9, 3) * h
    direction = np.zeros(3)
    for k in axes:
        local[k] = signs[k] * h[k]
        direction[k] = signs[k] * rng.uniform(0.3, 1.0)
    direction /= np.linalg.norm(direction)
    gap = -rng.uniform(0.1, 0.9) * radius if penetrate else rng.uniform(0.002, 0.3)
    centre = c + r @ (local + (radius + gap) * direction)
    return {
        "kind": "sphere",
        "radius": radius,
        "position": floats(centre),
        "quaternion_xyzw": random_quat(rng),
    }


def proximity(client, verbose=False):
    rng = np.random.default_rng(42)
    pairs = []
    plan = []
    for kinds in [("sphere", "sphere"), ("sphere", "capsule"), ("capsule", "capsule")]:
        plan += [(kinds, None)] * 50
    for feature in ("face", "edge", "corner"):
        plan += [(("sphere", "box"), feature)] * 30
    plan += [(("sphere", "box"), "inside")] * 6
    plan += [(("capsule", "box"), None)] * 60
    worst = {"distance": 0.0, "points": 0.0, "normal": 0.0}
    dropped = 0
    for (k1, k2), feature in plan:
        penetrate = rng.uniform() < 0.25
        if k2 == "box":
            box = make_shape(rng, "box")
            if feature == "inside":
                local = rng.uniform(-0.8, 0.8, 3) * np.array(box["half_extents"])
                c, r = box_frame(box)
                s1 = make_shape(rng, "sphere", centre=c + r @ local)
            elif feature is not None:
                s1 = box_feature_sphere(rng, box, feature, penetrate)
            else:
                s1 = place_near(rng, box, k1, penetrate)
            shape1, shape2 = (s1, box) if rng.uniform() < 0.5 else (box, s1)
        else:
            shape1 = make_shape(rng, k1)
            shape2 = place_near(rng, shape1, k2, penetrate)
        d, p1, p2, n = pybullet_pair(client, shape1, shape2)
        ed, ep1, ep2, en = exact(shape1, shape2)
        errs = {
            "distance": abs(d - ed),
            "points": max(np.abs(p1 - ep1).max(), np.abs(p2 - ep2).max()),
            "normal": np.abs(n - en).max(),
        }
        if max(errs.values()) > PROXIMITY_TOL:
            dropped += 1
            if verbose:
                print(
                    f"  dropped {k1}-{k2} {feature} d={ed:.4f}",
                    {k: f"{v:.1e}" for k, v in errs.items()},
                )
            continue
        for key, v in errs.items():
            worst[key] = max(worst[key], v)
        pairs.append(
            {
                "shape1": shape1,
                "shape2": shape2,
                "distance": float(d),
                "point1": floats(p1),
                "point2": floats(p2),
                "normal_2_to_1": floats(n),
            }
        )
    penetrating = sum(1 for q in pairs if q["distance"] < 0)
    print(
        f"proximity: {len(pairs)} pairs ({penetrating} penetrating), {dropped} dropped; "
        "PyBullet vs closed form: "
        + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
    )
    assert len(pairs) >= 200
    return {"tolerance": PROXIMITY_TOL, "pairs": pairs}


# ----------------------------------------------------------------------------------------------


def pybullet_files():
    """The copies of PYBULLET_FILES, PyBullet's license and a README, as {relative path: bytes}."""
    version = importlib.metadata.version("pybullet")
    dist = importlib.metadata.distribution("pybullet")
    license_text = next(f for f in dist.files if f.name == "LICENSE.txt").read_text()
    readme = f"""# PyBullet's robot descriptions, for the Rust tests

Copied byte for byte by `tools/make_reference.py` from the `pybullet_data` folder of PyBullet
{version} (the `pybullet` package; its license, zlib, is in `LICENSE-pybullet.txt`), so that the
core's tests run with cargo alone. `franka_panda/LICENSE.txt` is the Panda description's own
license (Apache 2.0), shipped with it in `pybullet_data`. Do not edit: `make_reference.py
--check` compares these files with the installed PyBullet's.

Files: {", ".join(PYBULLET_FILES)}.
"""
    files = {
        f"pybullet_data/{name}": (PB_DATA / name).read_bytes()
        for name in PYBULLET_FILES
    }
    files["pybullet_data/LICENSE-pybullet.txt"] = license_text.encode()
    files["pybullet_data/README.md"] = readme.encode()
    return files


def same_values(a, b, tol=1e-14):
    """Whether two JSON values agree, numbers to `tol`: numpy and BLAS builds differ in the
    last bit of some sums, so a regenerated file can differ from the committed one by 1e-16."""
    if isinstance(a, dict):
        return (
            isinstance(b, dict)
            and a.keys() == b.keys()
            and all(same_values(a[k], b[k], tol) for k in a)
        )
    if isinstance(a, list):
        return (
            isinstance(b, list)
            and len(a) == len(b)
            and all(same_values(x, y, tol) for x, y in zip(a, b))
        )
    if isinstance(a, float) or isinstance(b, float):
        return abs(a - b) <= tol
    return a == b


def same_file(path, text):
    """Whether the committed file at `path` holds `text`: JSON to 1e-14, copies byte for byte."""
    if not path.is_file():
        return False
    if path.suffix == ".json":
        return same_values(json.loads(path.read_bytes()), json.loads(text))
    return path.read_bytes() == text


def dumps(data):
    return json.dumps(data, separators=(",", ":")) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="compare with the committed files"
    )
    args = parser.parse_args()
    client = p.connect(p.DIRECT)
    check_same_frames(client)
    check_capsules_load(client)
    files = {}
    for robot, urdf, base, tip, seed in ROBOTS:
        files[f"kinematics_{robot}.json"] = dumps(
            kinematics(client, robot, urdf, base, tip, seed)
        ).encode()
    files["proximity_primitives.json"] = dumps(proximity(client)).encode()
    p.disconnect(client)
    files.update(pybullet_files())
    status = 0
    for name, text in files.items():
        path = OUT / name
        if args.check:
            same = same_file(path, text)
            print(f"{path.relative_to(REPO)}: {'matches' if same else 'DIFFERS'}")
            status |= not same
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(text)
            print(f"wrote {path.relative_to(REPO)} ({len(text) / 1e6:.1f} MB)")
    return status


if __name__ == "__main__":
    sys.exit(main())
