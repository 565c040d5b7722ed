"""PyBullet's distances to the collision meshes of robots whose links are made of several convex
pieces, for the Rust test that measures how closely our hulls follow them.

    .venv/bin/python tools/measure_mesh_gap.py            # write tests/reference/mesh_gap.json
    .venv/bin/python tools/measure_mesh_gap.py --check    # regenerate in memory, compare

For PyBullet's kuka_iiwa (STL meshes) and xarm6 (OBJ meshes made of several convex objects by
V-HACD), at q = 0 with the base at the world origin: per link that has collision meshes, seeded
points drawn uniformly in the link's axis-aligned box grown by 0.1 m, and PyBullet's distance
from each point to the link's collision shapes (`getClosestPoints` against a probe sphere of
0.1 mm radius, whose radius is added back). Points inside PyBullet's shapes or farther than
0.1 m from them are left out. PyBullet builds a compound of one convex hull per object of an OBJ
file, and one convex hull of an STL file.

`core/tests/mesh_pieces.rs` computes our distance to the same links (one hull per mesh piece,
and, for comparison, the one hull of all the mesh's vertices that the loader used to build) and
prints the gap (PyBullet's distance minus ours: how much too close ours reads) per link.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pybullet as p

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_reference import Chain, floats, same_values, urdf_path

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "tests" / "reference" / "mesh_gap.json"
ROBOTS = [
    # robot, urdf, base, tip, seed
    (
        "kuka_iiwa",
        "pybullet_data/kuka_iiwa/model.urdf",
        "lbr_iiwa_link_0",
        "lbr_iiwa_link_7",
        31,
    ),
    ("xarm6", "pybullet_data/xarm/xarm6_robot.urdf", "world", "link6", 32),
]
POINTS_PER_LINK = 400
GROW = 0.1
PROBE_RADIUS = 1e-4


def measure(client, robot, urdf, base, tip, seed):
    chain = Chain(client, urdf_path(urdf), base, tip)
    chain.set_q([0.0] * len(chain.joints))
    probe_shape = p.createCollisionShape(
        p.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=client
    )
    probe = p.createMultiBody(0, probe_shape, physicsClientId=client)
    rng = np.random.default_rng(seed)
    links = {}
    for j in chain.chain:
        if not p.getCollisionShapeData(chain.body, j, physicsClientId=client):
            continue
        lo, hi = p.getAABB(chain.body, j, physicsClientId=client)
        lo, hi = np.array(lo) - GROW, np.array(hi) + GROW
        points, distances = [], []
        for x in rng.uniform(lo, hi, size=(POINTS_PER_LINK, 3)):
            p.resetBasePositionAndOrientation(
                probe, x.tolist(), [0, 0, 0, 1], physicsClientId=client
            )
            hits = p.getClosestPoints(
                chain.body,
                probe,
                2 * GROW,
                linkIndexA=j,
                physicsClientId=client,
            )
            if not hits:
                continue
            d = min(h[8] for h in hits) + PROBE_RADIUS
            if 0.0 < d < GROW:
                points.append(floats(x))
                distances.append(float(d))
        links[chain.names[j]] = {"points": points, "distances": distances}
    p.removeBody(probe, physicsClientId=client)
    print(
        f"{robot}: {len(links)} links, "
        f"{sum(len(v['points']) for v in links.values())} points outside the shapes"
    )
    return {"urdf": urdf, "base_link": base, "tip_link": tip, "links": links}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the file")
    args = parser.parse_args()
    client = p.connect(p.DIRECT)
    data = {
        robot: measure(client, robot, urdf, base, tip, seed)
        for robot, urdf, base, tip, seed in ROBOTS
    }
    p.disconnect(client)
    text = json.dumps(data, separators=(",", ":")) + "\n"
    if args.check:
        same = OUT.is_file() and same_values(json.loads(OUT.read_text()), data)
        print(f"{OUT.relative_to(REPO)}: {'matches' if same else 'DIFFERS'}")
        return 0 if same else 1
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(REPO)} ({len(text) / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
