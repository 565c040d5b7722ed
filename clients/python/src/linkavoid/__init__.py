"""linkavoid: real-time link collision avoidance for redundant robot arms (Python side).

The client of the gRPC service, an independent reference of the step, a PyBullet harness and
the report's experiments.
"""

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
    "ConvexHull",
    "Cylinder",
    "DeadlineExceededError",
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
    "StepResult",
    "StepSession",
    "StepStatus",
    "UnavailableError",
    "UnimplementedError",
]
__version__ = "0.1.0"
