"""Every error the server can return reaches the caller as a clear exception."""

from __future__ import annotations

import math
import socket

import grpc
import numpy as np
import pytest

from linkavoid import (
    Box,
    Capsule,
    Client,
    Controller,
    ConvexHull,
    Cylinder,
    DeadlineExceededError,
    InvalidArgumentError,
    NotFoundError,
    Params,
    ResourceExhaustedError,
    ServerProcess,
    Sphere,
    UnavailableError,
    UnimplementedError,
)
from linkavoid._proto.v1 import linkavoid_pb2 as pb
from linkavoid.errors import ServiceError, error_from_code
from linkavoid.server import free_port

Q = np.array([0.0, 0.6, 0.0, -1.5, 0.0, 0.9, 0.0])
GOAL = [0.4, 0.0, 0.5]


@pytest.mark.parametrize(
    ("kwargs", "field", "words"),
    [
        ({"q": Q[:6]}, "q", "7"),
        ({"q": np.where(np.arange(7) == 3, math.nan, Q)}, "q[3]", "finite"),
        ({"obstacles": [Sphere([0.5, 0, 0.5], -0.1)]}, "obstacles[0].sphere.radius", "positive"),
        (
            {"obstacles": [Sphere([0.5, 0, 0.5], 0.1), Sphere([math.inf, 0, 0], 0.1)]},
            "obstacles[1].pose.position",
            "finite",
        ),
        (
            {"obstacles": [Box([0.5, 0, 0.5], [0.1, 0.0, 0.1])]},
            "obstacles[0].box.half_extents",
            "positive",
        ),
        (
            {"obstacles": [ConvexHull([[0, 0, 0], [1, 0, 0], [0, 1, 0]])]},
            "obstacles[0].convex",
            "4",
        ),
        ({"params": Params(influence_distance=-0.2)}, "params.influence_distance", ""),
        (
            {"params": Params(influence_distance=0.1, critical_distance=0.2)},
            "params.critical_distance",
            "",
        ),
        ({"params": Params(velocity_limit_fraction=1.5)}, "params.velocity_limit_fraction", ""),
        ({"goal": [0.4, math.nan, 0.5]}, "task.goal", "finite"),
    ],
)
def test_invalid_argument_names_the_field(stepper, kwargs: dict, field: str, words: str):
    args = {"q": Q, "obstacles": [], "goal": GOAL, **kwargs}
    q = args.pop("q")
    obstacles = args.pop("obstacles")
    with pytest.raises(InvalidArgumentError) as caught:
        stepper.step(q, obstacles, **args)
    error = caught.value
    assert error.code is grpc.StatusCode.INVALID_ARGUMENT
    assert error.message.startswith(field), error.message
    assert error.field is not None and error.field.startswith(field.split("[")[0])
    assert words in error.message
    assert field in str(error)


def test_the_service_and_the_core_in_process_refuse_alike(
    client: Client, controller: Controller
) -> None:
    """Same exception class, same message, for every kind of bad value."""
    cases = [
        {"q": Q[:6], "goal": GOAL},
        {"q": np.where(np.arange(7) == 3, math.nan, Q), "goal": GOAL},
        {"q": Q, "velocity": [0.1, 0.0], "goal": None},
        {"q": Q, "velocity": [0.1, math.inf, 0.0], "goal": None},
        {"q": Q, "goal": GOAL, "obstacles": [Sphere([0.5, 0, 0.5], math.nan)]},
        {"q": Q, "goal": GOAL, "obstacles": [Box([0.5, 0, 0.5], [0.1, -0.1, 0.1])]},
        {"q": Q, "goal": GOAL, "obstacles": [Capsule([0.5, 0, 0.5], -0.1, 0.05)]},
        {"q": Q, "goal": GOAL, "obstacles": [Cylinder([0.5, 0, 0.5], 0.1, 0.0)]},
        {"q": Q, "goal": GOAL, "obstacles": [ConvexHull([[0, 0, 0], [1, 0, 0], [2, 0, 0]])]},
        {"q": Q, "goal": GOAL, "obstacles": [Sphere([0, 0, 0], 0.1, velocity=[0, math.nan, 0])]},
        {"q": Q, "goal": GOAL, "params": Params(link_gain=math.nan)},
        {"q": Q, "goal": GOAL, "params": Params(damping=-1.0)},
    ]
    for kwargs in cases:
        args = dict(kwargs)
        q, obstacles = args.pop("q"), args.pop("obstacles", [])
        errors = []
        for stepper in (client, controller):
            with pytest.raises(InvalidArgumentError) as caught:
                stepper.step(q, obstacles, **args)
            errors.append(caught.value)
        service, in_process = errors
        assert type(service) is type(in_process), kwargs
        assert service.message == in_process.message, kwargs
        assert service.field == in_process.field is not None, kwargs
    for stepper in (client, controller):
        with pytest.raises(ValueError, match="exactly one of velocity=, goal=, twist= or pose="):
            stepper.step(Q, velocity=[0, 0, 0.1], goal=GOAL)
    with pytest.raises(TypeError, match="not an obstacle"):
        controller.step(Q, ["sphere"], goal=GOAL)


def test_missing_task_and_zero_quaternion_are_invalid(client: Client) -> None:
    request = pb.ComputeJointVelocitiesRequest(robot="iiwa14", q=Q.tolist())
    with pytest.raises(InvalidArgumentError, match="task"):
        client.step_request(request)
    obstacle = Sphere([0.5, 0.0, 0.5], 0.1)
    obstacle.orientation = np.zeros(4)
    for stepper in (client, Controller()):
        with pytest.raises(InvalidArgumentError, match=r"obstacles\[0\]\.pose\.orientation"):
            stepper.step(Q, [obstacle], goal=GOAL)


def test_unknown_robot_is_not_found_and_lists_the_known_ones(server: ServerProcess) -> None:
    with pytest.raises(NotFoundError, match=r"nonesuch.*iiwa14"):
        Controller("nonesuch")
    with server.client(robot="nonesuch") as other:
        with pytest.raises(NotFoundError) as caught:
            other.step(Q, goal=GOAL)
        assert "nonesuch" in caught.value.message and "iiwa14" in caught.value.message
        with pytest.raises(NotFoundError, match="iiwa14"):
            other.robot_info()


def test_too_many_obstacles_is_resource_exhausted(client: Client) -> None:
    cap = client.robot_info().max_obstacles
    assert cap > 0
    obstacles = [Sphere([2.0 + i, 0.0, 0.0], 0.05) for i in range(cap + 1)]
    with pytest.raises(ResourceExhaustedError, match=str(cap)):
        client.step(Q, obstacles, goal=GOAL)


def test_a_bad_request_in_a_stream_raises_and_the_stream_goes_on(client: Client) -> None:
    with client.session() as session:
        ok = session.step(Q, goal=GOAL)
        with pytest.raises(InvalidArgumentError) as caught:
            session.step(Q[:5], goal=GOAL)
        assert caught.value.field == "q"
        again = session.step(Q, goal=GOAL)
        np.testing.assert_allclose(again.qdot, ok.qdot)


def test_echo_off_is_unimplemented(tmp_path) -> None:
    with ServerProcess() as plain, plain.client() as c:
        request = pb.ComputeJointVelocitiesRequest(robot="iiwa14", q=Q.tolist())
        with pytest.raises(UnimplementedError):
            c.echo(request)


def test_no_server_is_unavailable() -> None:
    with Client(f"127.0.0.1:{free_port()}", timeout=2.0) as c:
        with pytest.raises(UnavailableError):
            c.step(Q, goal=GOAL)


def test_no_answer_within_the_timeout_is_deadline_exceeded() -> None:
    """A peer that accepts the connection and never answers: the client's deadline expires."""
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        port = silent.getsockname()[1]
        with Client(f"127.0.0.1:{port}", timeout=0.5) as c:
            with pytest.raises(DeadlineExceededError) as caught:
                c.step(Q, goal=GOAL)
    assert caught.value.code is grpc.StatusCode.DEADLINE_EXCEEDED


def test_bad_dmp_demonstration_is_invalid(client: Client) -> None:
    with pytest.raises(InvalidArgumentError) as caught:
        client.fit_dmp([0.0, 1.0], [[0, 0, 0], [1, 1, 1]])
    assert "demonstrations[0]" in caught.value.message


def test_stream_error_codes_map_to_the_same_classes() -> None:
    assert isinstance(error_from_code(3, "q: bad"), InvalidArgumentError)
    assert isinstance(error_from_code(5, "robot: x"), NotFoundError)
    assert isinstance(error_from_code(8, "obstacles: many"), ResourceExhaustedError)
    error = error_from_code(13, "boom")
    assert isinstance(error, ServiceError) and error.message == "boom" and error.field is None
