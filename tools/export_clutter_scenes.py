"""The clutter benchmark's problems as data, for the Rust test that replays them in closed loop.

    .venv/bin/python tools/export_clutter_scenes.py            # write tests/reference/clutter_scenes.json
    .venv/bin/python tools/export_clutter_scenes.py --check    # regenerate in memory, compare
    .venv/bin/python tools/export_clutter_scenes.py --first 100 --n 200 --out /tmp/more.json

`linkavoid experiment clutter` draws its seeded problems (shelves, a tunnel, boxes on a table;
start and goal solved by PyBullet's inverse kinematics on the real meshes) with
`linkavoid.clutter.make_problem`. This writes the same problems, seeds 0 .. n-1 per robot, with
everything a replay needs: the start configuration, the goal point, the configuration solved
there (clear of the meshes by `GOAL_CLEARANCE`) and each box's centre, half
extents and orientation (quaternion x, y, z, w), world frame (the robot's base at the origin).
`core/tests/closed_loop_clutter.rs` runs the step on them with the model's own distances as the
truth; the Python benchmark keeps PyBullet's meshes as its truth.
"""

import argparse
import json
import sys
from pathlib import Path

from linkavoid import clutter

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "tests" / "reference" / "clutter_scenes.json"
ROBOTS = ("iiwa14", "panda", "xarm6")
PROBLEMS = 100


def _floats(values) -> list[float]:
    return [float(v) for v in values]


def scenes(n: int, first: int = 0) -> dict:
    out = {"problems_per_robot": n, "robots": {}}
    for name in ROBOTS:
        arm = clutter.ARMS[name]
        problems = []
        with clutter.ArmWorld(arm) as world:
            for seed in range(first, first + n):
                problem = clutter.make_problem(world, seed)
                problems.append(
                    {
                        "seed": seed,
                        "scene": problem.scene,
                        "start_q": _floats(problem.start_q),
                        "goal": _floats(problem.goal),
                        "goal_q": _floats(problem.goal_q),
                        "boxes": [
                            {
                                "center": _floats(box.center),
                                "half_extents": _floats(box.half_extents),
                                "orientation": _floats(box.orientation),
                            }
                            for box in problem.boxes
                        ],
                    }
                )
        out["robots"][name] = {
            "urdf": arm.server_urdf,
            "tip": arm.tip_link if arm.server_urdf else None,
            "problems": problems,
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="compare with the committed file"
    )
    parser.add_argument("--n", type=int, default=PROBLEMS, help="problems per robot")
    parser.add_argument("--first", type=int, default=0, help="the first seed")
    parser.add_argument(
        "--out",
        type=Path,
        default=OUT,
        help="where to write (default: the committed file)",
    )
    args = parser.parse_args()
    data = scenes(args.n, args.first)
    text = json.dumps(data, separators=(",", ":")) + "\n"
    if args.check:
        if args.out.read_text() != text:
            print(f"{args.out} differs from what the script makes now", file=sys.stderr)
            return 1
        print(f"{args.out}: unchanged")
        return 0
    args.out.write_text(text)
    print(f"wrote {args.out} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
