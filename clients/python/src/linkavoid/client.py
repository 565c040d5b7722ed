"""The gRPC client of the `linkavoid.v1.LinkAvoidance` service.

Array-likes in (numpy arrays, lists, tuples: whatever `numpy.asarray` takes), the types of
`linkavoid.types` out: every vector a float64 numpy array, scalars Python floats and ints, the
status an enum. Every gRPC error becomes a [`ServiceError`][] subclass that carries the server's
message. All protobuf conversion of the package happens in this module; only the `*_request`
and `echo` methods (benchmarks, raw tests) take and give protobuf messages.

Example:
    >>> with Client("127.0.0.1:50051") as client:  # doctest: +SKIP
    ...     result = client.step(q, [Sphere([0.5, 0.0, 0.6], 0.1)], goal=[0.4, 0.2, 0.5])
    ...     result.qdot
"""

from __future__ import annotations

import queue
from collections.abc import Iterator, Sequence
from types import TracebackType

import grpc
import numpy as np
import numpy.typing as npt
from grpc_health.v1 import health_pb2, health_pb2_grpc

from linkavoid._proto.v1 import linkavoid_pb2 as pb
from linkavoid._proto.v1 import linkavoid_pb2_grpc as pb_grpc
from linkavoid.errors import (
    CancelledError,
    InternalError,
    error_from_code,
    error_from_rpc,
)
from linkavoid.types import (
    ActivePoint,
    ArrayLike,
    AvoidanceMode,
    Box,
    Capsule,
    ConvexHull,
    Cylinder,
    Dmp,
    DmpParams,
    JointInfo,
    Obstacle,
    Params,
    Proximity,
    RobotInfo,
    Sphere,
    StepResult,
    StepStatus,
    as_obstacle_list,
)

__all__ = ["DEFAULT_TARGET", "Client", "StepSession"]

DEFAULT_TARGET = "127.0.0.1:50051"
_PARAM_FIELDS = [
    name for name in Params.__dataclass_fields__ if name not in ("mode", "safety_layer")
]
_JOINT_KINDS = {1: "revolute", 2: "continuous", 3: "prismatic"}


# ----------------------------------------------------------------------------------------------
# Conversions (the one place where protobuf meets the package's types)


def obstacle_to_proto(obstacle: Obstacle) -> pb.Obstacle:
    """One obstacle as its protobuf message."""
    message = pb.Obstacle(
        pose=pb.Pose(position=obstacle.center.tolist(), orientation=obstacle.orientation.tolist())
    )
    if np.any(obstacle.velocity):
        message.velocity.extend(obstacle.velocity.tolist())
    if isinstance(obstacle, Sphere):
        message.sphere.radius = obstacle.radius
    elif isinstance(obstacle, Box):
        message.box.half_extents.extend(obstacle.half_extents.tolist())
    elif isinstance(obstacle, Capsule):
        message.capsule.half_length = obstacle.half_length
        message.capsule.radius = obstacle.radius
    elif isinstance(obstacle, Cylinder):
        message.cylinder.half_length = obstacle.half_length
        message.cylinder.radius = obstacle.radius
    elif isinstance(obstacle, ConvexHull):
        message.convex.points.extend(obstacle.points.reshape(-1).tolist())
    else:
        raise TypeError(f"not an obstacle: {obstacle!r}")
    return message


def params_to_proto(params: Params | None) -> pb.Params | None:
    """The overrides in `params` (unset fields stay unset), or None."""
    if params is None:
        return None
    message = pb.Params()
    for name in _PARAM_FIELDS:
        value = getattr(params, name)
        if value is not None:
            setattr(message, name, float(value))
    if params.mode is not None:
        message.mode = params.mode.value
    if params.safety_layer is not None:
        message.safety_layer = bool(params.safety_layer)
    return message


def params_from_proto(message: pb.Params) -> Params:
    """A protobuf parameter set as [`Params`][] (fields the message leaves unset stay None)."""
    values: dict[str, float | AvoidanceMode | None] = {
        name: getattr(message, name) if message.HasField(name) else None for name in _PARAM_FIELDS
    }
    values["mode"] = AvoidanceMode(message.mode) if message.mode else None
    values["safety_layer"] = message.safety_layer if message.HasField("safety_layer") else None
    return Params(**values)  # type: ignore[arg-type]


def task_to_proto(velocity: ArrayLike | None, goal: ArrayLike | None) -> pb.Task:
    """The task: exactly one of a desired end-effector velocity or a goal position."""
    if (velocity is None) == (goal is None):
        raise ValueError("task: give exactly one of velocity= or goal=")
    if velocity is not None:
        return pb.Task(velocity=pb.EndEffectorVelocity(linear=_floats(velocity)))
    return pb.Task(goal=pb.GoalPosition(position=_floats(goal)))


def request_to_proto(
    robot: str,
    q: ArrayLike,
    obstacles: Obstacle | Sequence[Obstacle] | None,
    velocity: ArrayLike | None,
    goal: ArrayLike | None,
    params: Params | None,
) -> pb.ComputeJointVelocitiesRequest:
    """One step's request."""
    return pb.ComputeJointVelocitiesRequest(
        robot=robot,
        q=_floats(q),
        obstacles=[obstacle_to_proto(o) for o in as_obstacle_list(obstacles)],
        task=task_to_proto(velocity, goal),
        params=params_to_proto(params),
    )


def batch_request_to_proto(
    robot: str,
    qs: ArrayLike,
    obstacles: Sequence[Obstacle | Sequence[Obstacle] | None] | None,
    velocities: ArrayLike | None,
    goals: ArrayLike | None,
    params: Params | None,
) -> pb.ComputeJointVelocitiesBatchRequest:
    """B steps' request: arm `i` at `qs[i]`, around `obstacles[i]`, with its task row."""
    if (velocities is None) == (goals is None):
        raise ValueError("task: give exactly one of velocities= or goals=")
    rows = np.asarray(qs, dtype=np.float64)
    tasks = np.asarray(velocities if goals is None else goals, dtype=np.float64)
    arms = obstacles if obstacles is not None else [None] * len(rows)
    requests = [
        request_to_proto(
            robot,
            q,
            arm,
            None if goals is not None else task,
            task if goals is not None else None,
            params,
        )
        for q, arm, task in zip(rows, arms, tasks, strict=True)
    ]
    return pb.ComputeJointVelocitiesBatchRequest(requests=requests)


def proximity_from_proto(message: pb.Proximity) -> Proximity:
    """A protobuf proximity as [`Proximity`][]."""
    return Proximity(
        link=message.link,
        link_name=message.link_name,
        obstacle=message.obstacle,
        distance=message.distance,
        point_on_link=np.array(message.point_on_link),
        point_on_obstacle=np.array(message.point_on_obstacle),
        normal=np.array(message.normal),
    )


def result_from_proto(message: pb.ComputeJointVelocitiesResponse) -> StepResult:
    """A protobuf step response as [`StepResult`][]."""
    return StepResult(
        qdot=np.array(message.qdot),
        status=StepStatus(message.status),
        min_distance=(
            proximity_from_proto(message.min_distance) if message.HasField("min_distance") else None
        ),
        active_points=[
            ActivePoint(
                proximity=proximity_from_proto(a.proximity),
                desired_velocity=np.array(a.desired_velocity),
                weight=a.weight,
            )
            for a in message.active_points
        ],
        end_effector_velocity=np.array(message.end_effector_velocity),
        task_residual=message.task_residual,
        velocity_scale=message.velocity_scale,
        position_limited=message.position_limited,
        task_damping=message.task_damping,
        avoidance_damping=message.avoidance_damping,
        escape_weight=message.escape_weight,
        safety_active=message.safety_active,
        constraint_violation=message.constraint_violation,
    )


def robot_from_proto(message: pb.Robot) -> RobotInfo:
    """A protobuf robot description as [`RobotInfo`][]."""
    return RobotInfo(
        name=message.name,
        description_name=message.description_name,
        joints=[
            JointInfo(
                name=j.name,
                kind=_JOINT_KINDS.get(j.kind, "unspecified"),
                lower=j.lower,
                upper=j.upper,
                velocity=j.velocity,
                axis=np.array(j.axis),
            )
            for j in message.joints
        ],
        links=[link.name for link in message.links],
        end_effector=message.end_effector.name,
        end_effector_link=message.end_effector.link,
        default_params=params_from_proto(message.default_params),
        max_obstacles=message.max_obstacles,
        end_effector_offset_position=_pose_position(message.end_effector.offset),
        end_effector_offset_orientation=_pose_orientation(message.end_effector.offset),
    )


def _pose_position(pose: pb.Pose) -> npt.NDArray[np.float64]:
    """A pose's origin; an empty one is the origin."""
    return np.array(pose.position) if len(pose.position) else np.zeros(3)


def _pose_orientation(pose: pb.Pose) -> npt.NDArray[np.float64]:
    """A pose's quaternion [x, y, z, w]; an empty one is the identity."""
    return np.array(pose.orientation) if len(pose.orientation) else np.array([0.0, 0.0, 0.0, 1.0])


def dmp_from_proto(message: pb.Dmp) -> Dmp:
    """A protobuf DMP as [`Dmp`][]."""
    p, w, demo = message.params, message.weights, message.demonstration
    return Dmp(
        params=DmpParams(
            n_basis=p.n_basis,
            alpha_z=p.alpha_z,
            beta_z=p.beta_z,
            alpha_x=p.alpha_x,
            min_amplitude=p.min_amplitude,
        ),
        weights=np.column_stack([np.array(w.x), np.array(w.y), np.array(w.z)]).reshape(-1, 3),
        start=np.array(demo.start),
        goal=np.array(demo.goal),
        tau=demo.tau,
        centers=np.array(message.centers),
        widths=np.array(message.widths),
    )


def dmp_to_proto(dmp: Dmp) -> pb.Dmp:
    """[`Dmp`][] as its protobuf message (every field set, as the server returned it)."""
    p = dmp.params
    weights = np.asarray(dmp.weights, dtype=np.float64).reshape(-1, 3)
    return pb.Dmp(
        params=pb.DmpParams(
            n_basis=p.n_basis,
            alpha_z=p.alpha_z,
            beta_z=p.beta_z,
            alpha_x=p.alpha_x,
            min_amplitude=p.min_amplitude,
        ),
        weights=pb.DmpWeights(
            x=weights[:, 0].tolist(), y=weights[:, 1].tolist(), z=weights[:, 2].tolist()
        ),
        demonstration=pb.Movement(start=_floats(dmp.start), goal=_floats(dmp.goal), tau=dmp.tau),
        centers=_floats(dmp.centers),
        widths=_floats(dmp.widths),
    )


def _floats(value: ArrayLike) -> list[float]:
    return np.asarray(value, dtype=np.float64).reshape(-1).tolist()


# ----------------------------------------------------------------------------------------------
# The client


class Client:
    """A connection to a linkavoid server, or to several replicas of it.

    Use it as a context manager (the channels are closed on exit), or call [`close`][].

    The service is stateless, so any replica answers any call: given several targets the
    client sends its unary calls round-robin, and a call that finds its replica gone
    (`UNAVAILABLE`: refused, reset, shutting down) is sent again to the next one, so a step
    is not lost while any replica is up. A [`session`][] stream stays on one replica.

    Args:
        target: `host:port` of the server, or several (a sequence, or comma-separated).
        robot: the robot the steps are for, as the server knows it (see [`robots`][]).
        timeout: deadline of each unary call, s; `None` waits for ever.
        channel: an existing channel to use instead of opening one on `target`.
    """

    def __init__(
        self,
        target: str | Sequence[str] = DEFAULT_TARGET,
        *,
        robot: str = "iiwa14",
        timeout: float | None = 10.0,
        channel: grpc.Channel | None = None,
    ) -> None:
        targets = target.split(",") if isinstance(target, str) else list(target)
        if not targets or not all(targets):
            raise ValueError(f"target: expected host:port, or several, got {target!r}")
        self.targets = targets
        self.target = targets[0]
        self.robot = robot
        self.timeout = timeout
        self._own_channel = channel is None
        channels = [channel] if channel is not None else [grpc.insecure_channel(t) for t in targets]
        self._replicas = [_Replica(t, c) for t, c in zip(targets, channels, strict=True)]
        self._next = 0
        self.last_target = self.target
        """The replica that answered the last unary call."""
        first = self._replicas[0]
        self._channel = first.channel
        self._stub = first.stub
        self._echo = first.echo
        self._health = first.health

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Closes the channels (if the client opened them)."""
        if self._own_channel:
            for replica in self._replicas:
                replica.channel.close()

    # -- service ------------------------------------------------------------------------------

    def health(self, service: str = "") -> str:
        """The standard gRPC health status of `service` ("" = the server): e.g. `SERVING`."""
        try:
            response = self._health.Check(
                health_pb2.HealthCheckRequest(service=service), timeout=self.timeout
            )
        except grpc.RpcError as error:
            raise error_from_rpc(error) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(response.status)

    def robots(self) -> list[RobotInfo]:
        """Every robot the server serves."""
        response = self._call("ListRobots", pb.ListRobotsRequest())
        return [robot_from_proto(r) for r in response.robots]

    def robot_info(self, name: str | None = None) -> RobotInfo:
        """The description of robot `name` (default: this client's robot)."""
        return robot_from_proto(self._call("GetRobot", pb.GetRobotRequest(name=name or self.robot)))

    def step(
        self,
        q: ArrayLike,
        obstacles: Obstacle | Sequence[Obstacle] | None = None,
        *,
        velocity: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        params: Params | None = None,
    ) -> StepResult:
        """One control step (eq. 26): joint velocities for `q` around `obstacles`.

        Args:
            q: joint positions, rad, one per joint.
            obstacles: the obstacles, world frame.
            velocity: the desired end-effector velocity `xdot_e`, m/s (or give `goal`).
            goal: the end-effector goal position, m (eq. 5-10 turn it into `xdot_e`).
            params: overrides of the robot's default parameters.

        Raises:
            ServiceError: the subclass for the server's status, with its message.
        """
        request = request_to_proto(self.robot, q, obstacles, velocity, goal, params)
        return result_from_proto(self.step_request(request))

    def step_request(
        self, request: pb.ComputeJointVelocitiesRequest
    ) -> pb.ComputeJointVelocitiesResponse:
        """One step from a prepared protobuf request; returns the protobuf response.

        For benchmarks and raw tests, as [`StepSession.step_request`][].
        """
        return self._call("ComputeJointVelocities", request)

    def step_many(
        self,
        qs: ArrayLike,
        obstacles: Sequence[Obstacle | Sequence[Obstacle] | None] | None = None,
        *,
        velocities: ArrayLike | None = None,
        goals: ArrayLike | None = None,
        params: Params | None = None,
    ) -> list[StepResult]:
        """B steps in one call (`ComputeJointVelocitiesBatch`), as `Controller.step_many`.

        Args:
            qs: (B, n) joint positions.
            obstacles: B entries, each None, one obstacle or a sequence of them.
            velocities: (B, 3) desired end-effector velocities, m/s (or give `goals`).
            goals: (B, 3) end-effector goal positions, m.
            params: overrides of the robot's default parameters, for every arm.

        Returns:
            Each arm's [`StepResult`][], in order.

        Raises:
            ServiceError: for the first refused arm, its message under `arms[i].` (as the
                server answered that request alone).
        """
        request = batch_request_to_proto(self.robot, qs, obstacles, velocities, goals, params)
        return self.step_batch_request(request)

    def step_batch_request(
        self, request: pb.ComputeJointVelocitiesBatchRequest
    ) -> list[StepResult]:
        """B steps from a prepared protobuf batch request (for benchmarks and raw tests)."""
        response = self._call("ComputeJointVelocitiesBatch", request)
        results = []
        for i, slot in enumerate(response.results):
            if slot.HasField("error"):
                raise error_from_code(slot.error.code, f"arms[{i}].{slot.error.message}")
            results.append(result_from_proto(slot.response))
        return results

    def echo(self, request: pb.ComputeJointVelocitiesRequest) -> int:
        """The Echo service (server started with `--enable-echo`): returns len(qdot)."""
        return len(self._call("ComputeJointVelocities", request, echo=True).qdot)

    def session(self, *, echo: bool = False) -> StepSession:
        """A streaming session for a control loop: one bidirectional stream, one answer per step.

        Args:
            echo: stream to the Echo service instead (benchmarks only).
        """
        replica = self._replicas[self._next % len(self._replicas)]
        self._next += 1
        stub = replica.echo if echo else replica.stub
        return StepSession(stub.StreamJointVelocities, self.robot)

    def fit_dmp(
        self,
        times: ArrayLike,
        positions: ArrayLike,
        *,
        n_basis: int = 0,
    ) -> Dmp:
        """Fits a DMP (eq. 1) to one demonstrated end-effector path.

        Args:
            times: N sample times, s, strictly increasing (N >= 5).
            positions: N x 3 positions, m.
            n_basis: basis functions per axis (0: the server's default).

        Returns:
            The fitted DMP (pass it to [`rollout_dmp`][]).
        """
        request = pb.FitDmpRequest(
            demonstrations=[pb.Demonstration(times=_floats(times), positions=_floats(positions))],
            params=pb.DmpParams(n_basis=n_basis),
        )
        return dmp_from_proto(self._call("FitDmp", request).dmp)

    def rollout_dmp(
        self,
        dmp: Dmp,
        *,
        dt: float,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        tau: float | None = None,
        steps: int = 0,
        obstacles: Obstacle | Sequence[Obstacle] | None = None,
        coupling_gain: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrates a DMP (eq. 1), with the coupling term Phi when obstacles are given.

        Args:
            dmp: from [`fit_dmp`][].
            dt: integration step, s.
            start: new start y0, m (default: the demonstration's).
            goal: new goal g, m (default: the demonstration's).
            tau: new duration, s (default: the demonstration's).
            steps: number of steps (0: ceil(tau / dt)).
            obstacles: obstacles for Phi (dynamic potential field, Park et al.); none: Phi = 0.
            coupling_gain: lambda of the dynamic potential (default: the server's).

        Returns:
            times (N), positions (N x 3), velocities (N x 3).
        """
        movement = pb.Movement(
            start=_floats(dmp.start if start is None else start),
            goal=_floats(dmp.goal if goal is None else goal),
            tau=dmp.tau if tau is None else float(tau),
        )
        obstacle_list = as_obstacle_list(obstacles)
        request = pb.RolloutDmpRequest(
            dmp=dmp_to_proto(dmp),
            movement=movement,
            obstacles=[obstacle_to_proto(o) for o in obstacle_list],
            dt=dt,
            steps=steps,
        )
        if obstacle_list:
            potential = pb.DynamicPotential()
            if coupling_gain is not None:
                potential.__setattr__("lambda", coupling_gain)
            request.coupling.dynamic_potential.CopyFrom(potential)
        response = self._call("RolloutDmp", request)
        times = np.array(response.times)
        positions = np.array(response.positions).reshape(-1, 3)
        velocities = np.array(response.velocities).reshape(-1, 3)
        return times, positions, velocities

    def _call(self, method: str, request: object, *, echo: bool = False) -> object:
        """`method` on the next replica; on `UNAVAILABLE` on each other one in turn."""
        error: grpc.RpcError | None = None
        for _ in range(len(self._replicas)):
            replica = self._replicas[self._next % len(self._replicas)]
            self._next += 1
            stub = replica.echo if echo else replica.stub
            try:
                response = getattr(stub, method)(request, timeout=self.timeout)
            except grpc.RpcError as rpc_error:
                error = rpc_error
                if rpc_error.code() == grpc.StatusCode.UNAVAILABLE:
                    continue
                break
            self.last_target = replica.target
            return response
        assert error is not None
        raise error_from_rpc(error) from None


class _Replica:
    """One server of a [`Client`][]: its channel and stubs."""

    def __init__(self, target: str, channel: grpc.Channel) -> None:
        self.target = target
        self.channel = channel
        self.stub = pb_grpc.LinkAvoidanceStub(channel)
        self.echo = pb_grpc.EchoStub(channel)
        self.health = health_pb2_grpc.HealthStub(channel)


_END = object()


class StepSession:
    """A bidirectional stream of steps: [`step`][] sends one request and waits for its answer.

    A refused request raises its [`ServiceError`][] and the stream goes on. Use it as a context
    manager, or call [`close`][].
    """

    def __init__(self, method: grpc.StreamStreamMultiCallable, robot: str) -> None:
        self.robot = robot
        self._requests: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._responses: Iterator[pb.StreamJointVelocitiesResponse] = method(self._feed())
        self._sequence = 0
        self._closed = False

    def __enter__(self) -> StepSession:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def _feed(self) -> Iterator[pb.StreamJointVelocitiesRequest]:
        while True:
            item = self._requests.get()
            if item is _END:
                return
            yield item  # type: ignore[misc]

    def step(
        self,
        q: ArrayLike,
        obstacles: Obstacle | Sequence[Obstacle] | None = None,
        *,
        velocity: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        params: Params | None = None,
    ) -> StepResult:
        """One step through the stream; the arguments are those of [`Client.step`][]."""
        request = request_to_proto(self.robot, q, obstacles, velocity, goal, params)
        return result_from_proto(self.step_request(request))

    def step_request(
        self, request: pb.ComputeJointVelocitiesRequest
    ) -> pb.ComputeJointVelocitiesResponse:
        """One step from a prepared protobuf request; returns the protobuf response."""
        if self._closed:
            raise CancelledError(grpc.StatusCode.CANCELLED, "the session is closed")
        self._sequence += 1
        self._requests.put(
            pb.StreamJointVelocitiesRequest(sequence=self._sequence, request=request)
        )
        try:
            response = next(self._responses)
        except StopIteration:
            self._closed = True
            raise CancelledError(grpc.StatusCode.CANCELLED, "the server ended the stream") from None
        except grpc.RpcError as error:
            self._closed = True
            raise error_from_rpc(error) from None
        if response.sequence != self._sequence:
            raise InternalError(
                grpc.StatusCode.INTERNAL,
                f"stream out of order: sent {self._sequence}, got {response.sequence}",
            )
        if response.HasField("error"):
            raise error_from_code(response.error.code, response.error.message)
        return response.response

    def close(self) -> None:
        """Ends the stream (the server finishes it in order)."""
        if self._closed:
            return
        self._closed = True
        self._requests.put(_END)
        try:
            for _ in self._responses:
                pass
        except grpc.RpcError as error:
            if error_from_rpc(error).code != grpc.StatusCode.CANCELLED:
                raise error_from_rpc(error) from None
