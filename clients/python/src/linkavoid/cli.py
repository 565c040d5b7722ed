"""The `linkavoid` command: `linkavoid experiment ...` and `linkavoid bench`."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from linkavoid.client import Client

if TYPE_CHECKING:
    from linkavoid.client import StepSession
    from linkavoid.clutter import Arm, ArmWorld

__all__ = ["main"]

# The keys of `linkavoid.clutter.ARMS` (that module needs PyBullet, the `sim` extra; the
# command parses its arguments without it). tests/test_clutter.py checks that they agree.
CLUTTER_ARMS = ["iiwa14", "kuka_iiwa", "panda", "xarm6", "xarm6_gripper"]


@contextlib.contextmanager
def _service(args: argparse.Namespace, *, echo: bool = False) -> Iterator[Client]:
    """A client of `--server`, or of a server started (and stopped) for the command."""
    if args.server:
        with Client(args.server) as client:
            yield client
        return
    from linkavoid.server import ServerProcess

    with ServerProcess(extra_args=["--enable-echo"] if echo else None) as server:
        print(f"started {server.binary} on {server.target}", file=sys.stderr)
        with server.client() as client:
            yield client


def _experiment(args: argparse.Namespace) -> int:
    if args.which == "clutter":
        return _clutter(args)
    if args.which == "pose":
        return _pose(args)
    from linkavoid import experiments
    from linkavoid.sim import Simulation, report_scenario

    out = Path(args.out)
    with _service(args) as client, Simulation(gui=args.gui, realtime=args.gui) as sim:
        if args.which in ("figures", "all"):
            scenario = report_scenario()
            runs = experiments.report_runs(sim, client, scenario)
            paths = [
                experiments.figure3(sim, runs, scenario, out),
                experiments.figure4(runs, out),
                experiments.figure5(runs, scenario, out),
            ]
            path6, _ = experiments.figure6(sim, client, scenario, out)
            paths.append(path6)
            for key, run in runs.items():
                print(
                    f"report scenario, field {key}: "
                    f"{'collision' if run.collided else 'no collision'}, "
                    f"min clearance {run.min_clearance:+.3f} m, "
                    f"{'target reached' if run.reached else 'target missed'}"
                    + (f" in {run.time_to_target:.2f} s" if run.reached else "")
                )
            for path in paths:
                print(f"wrote {path}")
        if args.which in ("batch", "all"):
            controllers = args.controllers.split(",")
            rows, _ = experiments.batch(
                sim,
                client,
                args.n,
                seed=args.seed,
                controllers=controllers,
                moving=args.moving,
                progress=not args.no_progress,
            )
            print(
                f"\n{args.n} seeded random scenarios (seeds {args.seed}..{args.seed + args.n - 1}"
                f"{', moving obstacle' if args.moving else ''}):\n"
            )
            print(experiments.format_table(rows))
    return 0


@contextlib.contextmanager
def _arm_session(args: argparse.Namespace) -> Iterator[tuple[Arm, ArmWorld, StepSession]]:
    """`--robot`'s arm, its PyBullet world and a session serving it.

    The session is of `--server`, or of a server started (and stopped) for the command.
    """
    from linkavoid import clutter
    from linkavoid.server import ServerProcess

    arm = clutter.ARMS[args.robot]
    with contextlib.ExitStack() as stack:
        if args.server:
            target = args.server
        else:
            server = stack.enter_context(ServerProcess(extra_args=arm.server_args()))
            print(f"started {' '.join(server.command())}", file=sys.stderr)
            target = server.target
        client = stack.enter_context(Client(target, robot=arm.name))
        session = stack.enter_context(client.session())
        world = stack.enter_context(clutter.ArmWorld(arm))
        yield arm, world, session


def _clutter(args: argparse.Namespace) -> int:
    from linkavoid import clutter

    with _arm_session(args) as (arm, world, session):
        rows = clutter.ROWS
        table, records, _ = clutter.run_benchmark(
            world, session, args.n, seed=args.seed, rows=rows, progress=not args.no_progress
        )
    print(
        f"\n{arm.name}: {args.n} clutter problems (seeds {args.seed}..{args.seed + args.n - 1}; "
        f"scenes {', '.join(clutter.SCENES)} in turn):\n"
    )
    print(clutter.format_clutter_table(table))
    print()
    print(clutter.format_by_scene(records, rows))
    return 0


def _pose(args: argparse.Namespace) -> int:
    from linkavoid import clutter

    with _arm_session(args) as (arm, world, session):
        records = clutter.run_pose_benchmark(
            world, session, args.n, seed=args.seed, progress=not args.no_progress
        )
    print(
        f"\n{arm.name}: goal poses on {args.n} clutter problems (seeds {args.seed}.."
        f"{args.seed + args.n - 1}; the orientation of the arm solved at the goal):\n"
    )
    print(clutter.format_pose_table(records))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from linkavoid.bench import format_bench, run_bench

    with _service(args, echo=True) as client:
        result = run_bench(client, count=args.count, repeat=args.repeat, seed=args.seed)
    print(format_bench(result))
    return 0


def _health(args: argparse.Namespace) -> int:
    import time

    from linkavoid.errors import ServiceError

    target = args.server or "127.0.0.1:50051"
    deadline = time.monotonic() + args.wait
    with Client(target, timeout=1.0) as client:
        while True:
            try:
                status = client.health()
            except ServiceError as error:
                status = f"unreachable ({error.code.name})"
            if status == "SERVING" or time.monotonic() >= deadline:
                print(f"{target}: {status}")
                return 0 if status == "SERVING" else 1
            time.sleep(0.1)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `linkavoid` command."""
    parser = argparse.ArgumentParser(prog="linkavoid", description=__doc__)
    parser.add_argument(
        "--server", help="host:port of a running server (default: start one on a free port)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    exp = sub.add_parser(
        "experiment", help="the report's figures, the random batch, the clutter benchmark"
    )
    exp.add_argument("which", choices=["figures", "batch", "all", "clutter", "pose"])
    exp.add_argument("--out", default="out", help="folder for the PNG files (default out/)")
    exp.add_argument("--n", type=int, default=100, help="batch, clutter: number of scenarios")
    exp.add_argument("--seed", type=int, default=0, help="batch, clutter: first seed")
    exp.add_argument(
        "--controllers",
        default="pseudo-inverse,end-effector field,link avoidance",
        help="batch: comma-separated controllers (also: DMP + link avoidance)",
    )
    exp.add_argument("--moving", action="store_true", help="batch: the obstacle drifts")
    exp.add_argument(
        "--robot",
        choices=CLUTTER_ARMS,
        default="iiwa14",
        help="clutter: the arm (the server is started serving it)",
    )
    exp.add_argument("--gui", action="store_true", help="show PyBullet's window")
    exp.add_argument("--no-progress", action="store_true", help="no progress bar")
    exp.set_defaults(func=_experiment)
    bench = sub.add_parser(
        "bench", help="in process, service, batches vs the PyBullet + numpy reference"
    )
    bench.add_argument("--count", type=int, default=200, help="seeded inputs")
    bench.add_argument("--repeat", type=int, default=5, help="passes over the inputs")
    bench.add_argument("--seed", type=int, default=0)
    bench.set_defaults(func=_bench)
    health = sub.add_parser("health", help="the server's health (exit 0 when SERVING)")
    health.add_argument("--wait", type=float, default=0.0, help="wait up to this long, s")
    health.set_defaults(func=_health)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
