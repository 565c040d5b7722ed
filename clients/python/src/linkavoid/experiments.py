"""The report's experiments, reproduced: Figures 3-6 and a batch of seeded random scenarios.

Every function takes a running [`Simulation`][linkavoid.sim.Simulation] and a
[`Client`][linkavoid.Client] (the service does the link avoidance), writes PNG files into
`out` and returns the runs so that callers (tests, the CLI) can check them.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pybullet
from tqdm import tqdm

from linkavoid.client import Client
from linkavoid.sim import (
    Controller,
    DmpController,
    EndEffectorFieldController,
    LinkAvoidanceController,
    PseudoInverseController,
    RunResult,
    Scenario,
    Simulation,
    random_scenario,
    report_scenario,
)
from linkavoid.types import Params, Sphere

__all__ = [
    "BatchRow",
    "batch",
    "figure3",
    "figure4",
    "figure5",
    "figure6",
    "format_table",
    "report_runs",
]

# The report's "field on": influence distance 0.2 m, with the core's default eta = 2e-5 m^4/s.
# With eta = 1e-3 every link within 0.1 m is pushed away at the full 0.5 m/s, the null space
# motion drives the arm into its joint limits and most random runs stall short of the target
# (measured: 4 of 12 reached, against 12 of 12 with 2e-5, both without a collision).
FIELD_ON = Params(influence_distance=0.2, link_gain=2e-5)
CONTROLLERS = ("pseudo-inverse", "end-effector field", "link avoidance", "DMP + link avoidance")


def report_runs(
    sim: Simulation, client: Client, scenario: Scenario | None = None
) -> dict[str, RunResult]:
    """The report's scenario with the field off (plain pseudo-inverse) and on (p0 = 0.2 m)."""
    scenario = scenario or report_scenario()
    off = sim.run(scenario, PseudoInverseController(sim.velocity_limits), name="field off")
    with client.session() as session:
        on = sim.run(scenario, LinkAvoidanceController(session, FIELD_ON), name="field on (0.2)")
    return {"off": off, "on": on}


def _snapshot(
    sim: Simulation, q: np.ndarray, obstacles_at: np.ndarray, scenario: Scenario
) -> np.ndarray:
    """A rendered picture of the arm at `q` with the obstacles at their recorded centres."""
    obstacles = scenario.copy_obstacles()
    for obstacle, center in zip(obstacles, obstacles_at, strict=True):
        obstacle.center = center
    sim.set_obstacles(obstacles)
    sim.set_q(q)
    view = pybullet.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=[0.25, 0.0, 0.5],
        distance=1.6,
        yaw=60,
        pitch=-20,
        roll=0,
        upAxisIndex=2,
    )
    projection = pybullet.computeProjectionMatrixFOV(fov=50, aspect=4 / 3, nearVal=0.05, farVal=5.0)
    _, _, rgba, _, _ = pybullet.getCameraImage(
        640, 480, view, projection, renderer=pybullet.ER_TINY_RENDERER, physicsClientId=sim.client
    )
    return np.reshape(np.asarray(rgba, dtype=np.uint8), (480, 640, 4))[:, :, :3]


def figure3(sim: Simulation, runs: dict[str, RunResult], scenario: Scenario, out: Path) -> Path:
    """Figure 3: the arm at its closest approach, field off (collision) and on (avoided)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    for ax, (key, title) in zip(
        axes, [("off", "(a) field off"), ("on", "(b) field on, p0 = 0.2 m")], strict=True
    ):
        run = runs[key]
        k = int(np.argmin(run.clearance))
        ax.imshow(_snapshot(sim, run.q[k], run.obstacle_centers[k], scenario))
        verdict = "collision" if run.collided else "no collision"
        reached = "target reached" if run.reached else "target missed"
        ax.set_title(
            f"{title}\n{verdict} (min clearance {run.min_clearance * 100:.1f} cm), {reached}"
        )
        ax.axis("off")
    fig.suptitle("Figure 3: the arm at its closest approach to the obstacle (red)", y=0.99)
    return _save(fig, out / "figure3_collision_vs_avoidance.png")


def figure4(runs: dict[str, RunResult], out: Path) -> Path:
    """Figure 4: joint trajectories over time, without and with the field."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (key, title) in zip(
        axes, [("off", "field off (collides)"), ("on", "field on, p0 = 0.2 m")], strict=True
    ):
        run = runs[key]
        for j in range(run.q.shape[1]):
            ax.plot(
                run.times, run.q[:, j], label=f"joint {j + 1}", linewidth=2.2 if j == 1 else 1.2
            )
        ax.set_title(title)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("joint position (rad)")
    axes[1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.suptitle("Figure 4: joint trajectories")
    return _save(fig, out / "figure4_joint_trajectories.png")


def figure5(runs: dict[str, RunResult], scenario: Scenario, out: Path) -> Path:
    """Figure 5: the end-effector paths in 3D around the obstacle."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for key, color, label in [("off", "green", "field off"), ("on", "red", "field on, p0 = 0.2 m")]:
        x = runs[key].x_e
        ax.plot(x[:, 0], x[:, 1], x[:, 2], color=color, label=label, linewidth=2)
    for obstacle in scenario.obstacles:
        if isinstance(obstacle, Sphere):
            u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
            c, r = obstacle.center, obstacle.radius
            ax.plot_wireframe(
                c[0] + r * np.cos(u) * np.sin(v),
                c[1] + r * np.sin(u) * np.sin(v),
                c[2] + r * np.cos(v),
                color="gray",
                alpha=0.4,
                linewidth=0.6,
            )
    ax.scatter(*scenario.start, color="black", marker="o", s=40, label="start")
    ax.scatter(*scenario.target, color="blue", marker="*", s=120, label="target")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_box_aspect((1, 1, 1))
    _equal_axes(
        ax, np.vstack([runs["off"].x_e, runs["on"].x_e, [o.center for o in scenario.obstacles]])
    )
    ax.legend(loc="upper left")
    ax.set_title("Figure 5: end-effector paths around the obstacle")
    return _save(fig, out / "figure5_end_effector_paths.png")


def figure6(
    sim: Simulation,
    client: Client,
    scenario: Scenario,
    out: Path,
    influence_distances: Sequence[float] = (0.1, 0.15, 0.2, 0.25, 0.3),
) -> tuple[Path, dict[float, RunResult]]:
    """Figure 6: the distance to the obstacle over time as the influence distance grows."""
    runs: dict[float, RunResult] = {}
    with client.session() as session:
        for p0 in influence_distances:
            params = Params(influence_distance=p0, link_gain=FIELD_ON.link_gain)
            controller = LinkAvoidanceController(session, params)
            runs[p0] = sim.run(scenario, controller, name=f"p0 = {p0}")
    off = sim.run(scenario, PseudoInverseController(sim.velocity_limits), name="field off")
    fig, (ax, ax_min) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [2, 1]})
    ax.plot(off.times, off.clearance, color="black", linestyle="--", label="field off")
    for p0, run in runs.items():
        ax.plot(run.times, run.clearance, label=f"p0 = {p0:.2f} m")
    ax.axhline(0.0, color="red", linewidth=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("smallest link-obstacle distance (m, meshes)")
    ax.legend()
    ax.grid(alpha=0.3)
    p0s = list(runs)
    ax_min.plot(p0s, [runs[p].min_clearance for p in p0s], marker="o")
    ax_min.set_xlabel("influence distance p0 (m)")
    ax_min.set_ylabel("minimum clearance of the run (m)")
    ax_min.grid(alpha=0.3)
    fig.suptitle("Figure 6: distance to the obstacle as the influence distance grows")
    return _save(fig, out / "figure6_distance_over_time.png"), runs


@dataclass
class BatchRow:
    """One controller's figures over a batch of scenarios."""

    controller: str
    runs: int
    collision_free: int
    reached: int
    min_clearance: float
    """The smallest clearance over every run, m."""
    median_min_clearance: float
    """The median over runs of each run's smallest clearance, m."""
    median_time_to_target: float
    """Over the runs that reached the target, s."""

    @property
    def collision_free_rate(self) -> float:
        """Fraction of runs without any link touching an obstacle."""
        return self.collision_free / self.runs if self.runs else math.nan

    @property
    def reached_rate(self) -> float:
        """Fraction of runs that reached the target."""
        return self.reached / self.runs if self.runs else math.nan


def batch(
    sim: Simulation,
    client: Client,
    n: int,
    *,
    seed: int = 0,
    controllers: Sequence[str] = CONTROLLERS[:3],
    moving: bool = False,
    progress: bool = True,
    duration: float = 8.0,
) -> tuple[list[BatchRow], dict[str, list[RunResult]]]:
    """Runs `n` seeded random scenarios (seeds `seed .. seed + n - 1`) with each controller."""
    results: dict[str, list[RunResult]] = {name: [] for name in controllers}
    with client.session() as session:
        makers: dict[str, Callable[[Scenario], Controller]] = {
            "pseudo-inverse": lambda s: PseudoInverseController(sim.velocity_limits),
            "end-effector field": lambda s: EndEffectorFieldController(sim.velocity_limits),
            "link avoidance": lambda s: LinkAvoidanceController(session, FIELD_ON),
            "DMP + link avoidance": lambda s: DmpController(client, session, s, params=FIELD_ON),
        }
        scenarios = [random_scenario(seed + i, moving=moving, sim=sim) for i in range(n)]
        bar = tqdm(total=n * len(controllers), desc="scenarios", unit="run", disable=not progress)
        for scenario in scenarios:
            scenario.duration = duration
            for name in controllers:
                run = sim.run(scenario, makers[name](scenario), name=name, stop_at_target=True)
                results[name].append(run)
                bar.update()
        bar.close()
    rows = []
    for name, runs in results.items():
        times = [r.time_to_target for r in runs if r.reached]
        rows.append(
            BatchRow(
                controller=name,
                runs=len(runs),
                collision_free=sum(not r.collided for r in runs),
                reached=sum(r.reached for r in runs),
                min_clearance=min(r.min_clearance for r in runs),
                median_min_clearance=statistics.median(r.min_clearance for r in runs),
                median_time_to_target=statistics.median(times) if times else math.nan,
            )
        )
    return rows, results


def format_table(rows: Sequence[BatchRow]) -> str:
    """The batch's table, as Markdown."""
    lines = [
        "| controller | runs | collision-free | target reached | min clearance (m) "
        "| median min clearance (m) | median time to target (s) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r.controller} | {r.runs} | {r.collision_free_rate:.0%} | {r.reached_rate:.0%} "
            f"| {r.min_clearance:+.3f} | {r.median_min_clearance:+.3f} "
            f"| {r.median_time_to_target:.2f} |"
        )
    return "\n".join(lines)


def _equal_axes(ax: object, points: np.ndarray) -> None:
    center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    half = max(float(np.ptp(points, axis=0).max()) / 2, 0.1) * 1.1
    ax.set_xlim(center[0] - half, center[0] + half)  # type: ignore[attr-defined]
    ax.set_ylim(center[1] - half, center[1] + half)  # type: ignore[attr-defined]
    ax.set_zlim(center[2] - half, center[2] + half)  # type: ignore[attr-defined]


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
