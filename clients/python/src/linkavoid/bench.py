"""`linkavoid bench`: the core in process and the service against `linkavoid.reference`.

On the same seeded inputs in one run: the PyBullet + numpy implementation of eq. 26 (the
reference with PyBullet's kinematics), the numpy reference, the core in process
(`Controller.step`, and `step_many` for batches of 1, 64 and 1024 arms, per arm), the service
unary and streaming (p50, p99), the no-op Echo stream, and one batch call of 64 arms against
64 single calls.

The server-side cost of the step is estimated as the step's round trip minus the Echo service's
round trip for the same request (Echo answers without computing; the server must run with
`--enable-echo`), so that gRPC's own cost is not counted as the step's.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from linkavoid._core import Controller
from linkavoid.client import Client, batch_request_to_proto, request_to_proto
from linkavoid.errors import UnimplementedError
from linkavoid.reference import ReferenceModel
from linkavoid.types import Params, Sphere

__all__ = ["BenchInput", "Timing", "bench_inputs", "run_bench"]


@dataclass
class BenchInput:
    """One seeded step input: q, sphere obstacles and a goal."""

    q: np.ndarray
    obstacles: list[Sphere]
    goal: np.ndarray


@dataclass
class Timing:
    """Per-call times, µs."""

    name: str
    samples: list[float]

    @property
    def p50(self) -> float:
        """Median, µs."""
        return float(np.percentile(self.samples, 50))

    @property
    def p99(self) -> float:
        """99th percentile, µs."""
        return float(np.percentile(self.samples, 99))

    @property
    def mean(self) -> float:
        """Mean, µs."""
        return statistics.fmean(self.samples)


def bench_inputs(model: ReferenceModel, count: int, *, seed: int = 0) -> list[BenchInput]:
    """`count` seeded inputs: random q, 1-4 spheres near the arm's links, a goal ahead."""
    rng = np.random.default_rng(seed)
    inputs = []
    for _ in range(count):
        q = rng.uniform(0.7 * model.lower, 0.7 * model.upper)
        model.set_q(q)
        frames = model.link_frames()
        spheres = []
        for _ in range(int(rng.integers(1, 5))):
            anchor = frames[int(rng.integers(2, len(frames)))][0]
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            radius = float(rng.uniform(0.04, 0.1))
            spheres.append(Sphere(anchor + direction * rng.uniform(0.15, 0.35), radius))
        goal = model.end_effector_position() + rng.uniform(-0.2, 0.2, 3)
        inputs.append(BenchInput(q, spheres, goal))
    return inputs


def _time(name: str, calls: list[Callable[[], object]], repeat: int, *, per: int = 1) -> Timing:
    """Each call's time, µs, divided by `per` (the arms of a batch)."""
    samples = []
    for _ in range(repeat):
        for call in calls:
            start = time.perf_counter_ns()
            call()
            samples.append((time.perf_counter_ns() - start) / 1e3 / per)
    return Timing(name, samples)


BATCH_SIZES = (1, 64, 1024)


def _in_process(
    inputs: list[BenchInput], params: Params, repeat: int, timings: dict[str, Timing]
) -> None:
    """The core in process: single steps, and `step_many` for each of `BATCH_SIZES`."""
    controller = Controller("iiwa14")
    for i in inputs[:20]:
        controller.step(i.q, i.obstacles, goal=i.goal, params=params)
    timings["in process"] = _time(
        "in process, Controller.step",
        [lambda i=i: controller.step(i.q, i.obstacles, goal=i.goal, params=params) for i in inputs],
        repeat,
    )
    for size in BATCH_SIZES:
        chosen = [inputs[k % len(inputs)] for k in range(size)]
        qs = np.array([i.q for i in chosen])
        obstacles = [i.obstacles for i in chosen]
        goals = np.array([i.goal for i in chosen])
        calls = max(3, min(200, 20_000 // size))
        controller.step_many(qs, obstacles, goals=goals, params=params)
        timings[f"step_many {size}"] = _time(
            f"in process, step_many B = {size} (per arm)",
            [lambda q=qs, o=obstacles, g=goals: controller.step_many(q, o, goals=g, params=params)]
            * calls,
            max(1, repeat // 2),
            per=size,
        )


def run_bench(
    client: Client, *, count: int = 200, repeat: int = 5, seed: int = 0
) -> dict[str, object]:
    """Times the reference and the service on the same `count` inputs, `repeat` times each.

    Returns:
        A dict of [`Timing`][]s (`reference`, `unary`, `stream`, and `echo unary`,
        `echo stream` when the server offers Echo), plus the derived figures.
    """
    model = ReferenceModel()
    inputs = bench_inputs(model, count, seed=seed)
    params = Params()
    requests = [
        request_to_proto(client.robot, i.q, i.obstacles, None, i.goal, params) for i in inputs
    ]
    # Warm-up: connection, caches.
    for request in requests[:20]:
        client.step_request(request)
    timings: dict[str, Timing] = {}
    bullet = ReferenceModel(kinematics="pybullet")
    timings["pybullet"] = _time(
        "PyBullet + numpy eq. 26 (the reference on PyBullet's kinematics)",
        [lambda i=i: bullet.step(i.q, i.obstacles, goal=i.goal) for i in inputs],
        max(1, repeat // 2),
    )
    bullet.close()
    timings["reference"] = _time(
        "numpy reference (its own kinematics)",
        [lambda i=i: model.step(i.q, i.obstacles, goal=i.goal) for i in inputs],
        max(1, repeat // 2),
    )
    _in_process(inputs, params, repeat, timings)
    timings["unary"] = _time(
        "service, unary", [lambda r=r: client.step_request(r) for r in requests], repeat
    )
    with client.session() as session:
        for request in requests[:20]:
            session.step_request(request)
        timings["stream"] = _time(
            "service, stream", [lambda r=r: session.step_request(r) for r in requests], repeat
        )
    try:
        client.echo(requests[0])
        timings["echo unary"] = _time(
            "Echo, unary", [lambda r=r: client.echo(r) for r in requests], repeat
        )
        with client.session(echo=True) as session:
            for request in requests[:20]:
                session.step_request(request)
            timings["echo stream"] = _time(
                "Echo, stream", [lambda r=r: session.step_request(r) for r in requests], repeat
            )
        # Paired: each request through the step stream, then through the Echo stream, in
        # turn, so that the load of the machine (shared cores) drifts alike for both.
        with client.session() as steps, client.session(echo=True) as echoes:
            differences = []
            for _ in range(repeat):
                for request in requests:
                    start = time.perf_counter_ns()
                    steps.step_request(request)
                    middle = time.perf_counter_ns()
                    echoes.step_request(request)
                    end = time.perf_counter_ns()
                    differences.append(((middle - start) - (end - middle)) / 1e3)
            timings["step minus echo"] = Timing("stream step minus Echo, paired", differences)
    except UnimplementedError:
        pass
    # One batch call of 64 arms against 64 single unary calls, on the same 64 inputs.
    chosen = [inputs[k % len(inputs)] for k in range(64)]
    batch = batch_request_to_proto(
        client.robot,
        [i.q for i in chosen],
        [i.obstacles for i in chosen],
        None,
        [i.goal for i in chosen],
        params,
    )
    client.step_batch_request(batch)
    calls = max(5, 10 * repeat)
    timings["batch 64"] = _time(
        "service, one batch call of 64 arms", [lambda: client.step_batch_request(batch)], calls
    )
    timings["64 unary"] = _time(
        "service, 64 unary calls",
        [lambda: [client.step_request(r) for r in batch.requests]],
        calls,
    )
    model.close()
    result: dict[str, object] = {"timings": timings, "inputs": count}
    reference = timings["reference"].p50
    baseline = timings["pybullet"].p50
    result["ratio PyBullet + numpy / in process"] = baseline / timings["in process"].p50
    result["step_many B = 1024, us per arm"] = timings["step_many 1024"].p50
    result["ratio 64 unary calls / one batch of 64"] = (
        timings["64 unary"].p50 / timings["batch 64"].p50
    )
    result["ratio end to end (stream)"] = reference / timings["stream"].p50
    if "step minus echo" in timings:
        step = timings["step minus echo"].p50
        result["server step estimate (us)"] = step
        if step > 0:
            result["ratio step (reference / server step)"] = reference / step
    return result


def format_bench(result: dict[str, object]) -> str:
    """The bench's figures as Markdown."""
    timings: dict[str, Timing] = result["timings"]  # type: ignore[assignment]
    lines = [
        f"inputs: {result['inputs']} seeded (1-4 spheres near the links, goal task)",
        "",
        "| what | mean (µs) | p50 (µs) | p99 (µs) |",
        "|---|---:|---:|---:|",
    ]
    for t in timings.values():
        lines.append(f"| {t.name} | {t.mean:.1f} | {t.p50:.1f} | {t.p99:.1f} |")
    lines.append("")
    for key in (
        "ratio PyBullet + numpy / in process",
        "step_many B = 1024, us per arm",
        "ratio 64 unary calls / one batch of 64",
        "server step estimate (us)",
        "ratio step (reference / server step)",
        "ratio end to end (stream)",
    ):
        if key in result:
            lines.append(f"- {key}: {result[key]:.1f}")
    return "\n".join(lines)


__all__ += ["format_bench"]
