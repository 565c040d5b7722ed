"""linkavoid: real-time link collision avoidance for redundant robot arms (Python side).

The core in process ([`Controller`][]), the client of the gRPC service ([`Client`][]; the wheel
carries the server binary, [`ServerProcess`][] runs it), an independent numpy reference of the
step, and (with the `sim` extra) a PyBullet harness and the report's experiments.

`Controller(...).step` and `Client(...).session().step` take and return the same values and
raise the same exceptions: switching between the two is one line.
"""

from linkavoid._core import Controller, StepBatch
from linkavoid.client import Client, StepSession
from linkavoid.errors import (
    DeadlineExceededError,
    InternalError,
    InvalidArgumentError,
    LinkAvoidError,
    NotFoundError,
    ResourceExhaustedError,
    ServerProcessError,
    ServiceError,
    UnavailableError,
    UnimplementedError,
)
from linkavoid.server import ServerProcess
from linkavoid.types import (
    ActivePoint,
    AvoidanceMode,
    Box,
    Capsule,
    ConvexHull,
    Cylinder,
    Dmp,
    DmpParams,
    Params,
    Proximity,
    RobotInfo,
    Sphere,
    StepResult,
    StepStatus,
)

__all__ = [
    "ActivePoint",
    "AvoidanceMode",
    "Box",
    "Capsule",
    "Client",
    "Controller",
    "ConvexHull",
    "Cylinder",
    "DeadlineExceededError",
    "Dmp",
    "DmpParams",
    "InternalError",
    "InvalidArgumentError",
    "LinkAvoidError",
    "NotFoundError",
    "Params",
    "Proximity",
    "ResourceExhaustedError",
    "RobotInfo",
    "ServerProcess",
    "ServerProcessError",
    "ServiceError",
    "Sphere",
    "StepBatch",
    "StepResult",
    "StepSession",
    "StepStatus",
    "UnavailableError",
    "UnimplementedError",
]
__version__ = "0.1.0"
