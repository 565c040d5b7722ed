"""Three replicas on loopback, one client balancing round-robin across them: a replica killed
mid-run loses no step, and the loop goes on on the two left."""

from __future__ import annotations

import contextlib

import numpy as np

from linkavoid import Client, Sphere
from linkavoid.server import ServerProcess

Q = np.array([0.1, 0.5, -0.2, -1.2, 0.3, 0.8, 0.0])
OBSTACLE = Sphere([0.35, 0.1, 0.75], 0.08)
STEPS = 300
KILL_AT = 100


def test_a_replica_killed_mid_run_loses_no_step() -> None:
    with contextlib.ExitStack() as stack:
        servers = [stack.enter_context(ServerProcess()) for _ in range(3)]
        client = stack.enter_context(Client([s.target for s in servers], timeout=5.0))
        answered_by: list[str] = []
        qdots = []
        for step in range(STEPS):
            if step == KILL_AT:
                # SIGKILL: no goodbye, the connection just breaks.
                victim = servers[1]._process
                assert victim is not None
                victim.kill()
                victim.wait()
            q = Q + 1e-3 * step
            result = client.step(q, [OBSTACLE], velocity=[0.05, 0.0, -0.02])
            qdots.append(result.qdot)
            answered_by.append(client.last_target)
        # Every step answered (none raised), round-robin over all three before the kill and
        # over the two left after it.
        assert len(qdots) == STEPS
        before, after = answered_by[:KILL_AT], answered_by[KILL_AT + 1 :]
        assert set(before) == {s.target for s in servers}
        assert set(after) == {servers[0].target, servers[2].target}
        assert abs(after.count(servers[0].target) - after.count(servers[2].target)) <= 2
        # Stateless: the replicas give the same answer for the same step.
        with Client(servers[2].target) as single:
            for step in (0, KILL_AT, STEPS - 1):
                expected = single.step(Q + 1e-3 * step, [OBSTACLE], velocity=[0.05, 0.0, -0.02])
                np.testing.assert_array_equal(qdots[step], expected.qdot)
