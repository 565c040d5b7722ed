from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class TaskRowSet(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    TASK_ROW_SET_UNSPECIFIED: _ClassVar[TaskRowSet]
    TASK_ROW_SET_FULL: _ClassVar[TaskRowSet]
    TASK_ROW_SET_POSITION: _ClassVar[TaskRowSet]
    TASK_ROW_SET_ORIENTATION: _ClassVar[TaskRowSet]

class AvoidanceMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    AVOIDANCE_MODE_UNSPECIFIED: _ClassVar[AvoidanceMode]
    AVOIDANCE_MODE_ALL_LINKS: _ClassVar[AvoidanceMode]
    AVOIDANCE_MODE_CLOSEST_POINT: _ClassVar[AvoidanceMode]

class StepStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    STEP_STATUS_UNSPECIFIED: _ClassVar[StepStatus]
    STEP_STATUS_TRACKING: _ClassVar[StepStatus]
    STEP_STATUS_AVOIDING: _ClassVar[StepStatus]
    STEP_STATUS_TASK_SUSPENDED: _ClassVar[StepStatus]
    STEP_STATUS_STUCK: _ClassVar[StepStatus]
    STEP_STATUS_INFEASIBLE: _ClassVar[StepStatus]

class JointKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    JOINT_KIND_UNSPECIFIED: _ClassVar[JointKind]
    JOINT_KIND_REVOLUTE: _ClassVar[JointKind]
    JOINT_KIND_CONTINUOUS: _ClassVar[JointKind]
    JOINT_KIND_PRISMATIC: _ClassVar[JointKind]
TASK_ROW_SET_UNSPECIFIED: TaskRowSet
TASK_ROW_SET_FULL: TaskRowSet
TASK_ROW_SET_POSITION: TaskRowSet
TASK_ROW_SET_ORIENTATION: TaskRowSet
AVOIDANCE_MODE_UNSPECIFIED: AvoidanceMode
AVOIDANCE_MODE_ALL_LINKS: AvoidanceMode
AVOIDANCE_MODE_CLOSEST_POINT: AvoidanceMode
STEP_STATUS_UNSPECIFIED: StepStatus
STEP_STATUS_TRACKING: StepStatus
STEP_STATUS_AVOIDING: StepStatus
STEP_STATUS_TASK_SUSPENDED: StepStatus
STEP_STATUS_STUCK: StepStatus
STEP_STATUS_INFEASIBLE: StepStatus
JOINT_KIND_UNSPECIFIED: JointKind
JOINT_KIND_REVOLUTE: JointKind
JOINT_KIND_CONTINUOUS: JointKind
JOINT_KIND_PRISMATIC: JointKind

class ComputeJointVelocitiesRequest(_message.Message):
    __slots__ = ("robot", "q", "obstacles", "task", "params", "base_pose", "joint_velocity_limits")
    ROBOT_FIELD_NUMBER: _ClassVar[int]
    Q_FIELD_NUMBER: _ClassVar[int]
    OBSTACLES_FIELD_NUMBER: _ClassVar[int]
    TASK_FIELD_NUMBER: _ClassVar[int]
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    BASE_POSE_FIELD_NUMBER: _ClassVar[int]
    JOINT_VELOCITY_LIMITS_FIELD_NUMBER: _ClassVar[int]
    robot: str
    q: _containers.RepeatedScalarFieldContainer[float]
    obstacles: _containers.RepeatedCompositeFieldContainer[Obstacle]
    task: Task
    params: Params
    base_pose: Pose
    joint_velocity_limits: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, robot: _Optional[str] = ..., q: _Optional[_Iterable[float]] = ..., obstacles: _Optional[_Iterable[_Union[Obstacle, _Mapping]]] = ..., task: _Optional[_Union[Task, _Mapping]] = ..., params: _Optional[_Union[Params, _Mapping]] = ..., base_pose: _Optional[_Union[Pose, _Mapping]] = ..., joint_velocity_limits: _Optional[_Iterable[float]] = ...) -> None: ...

class ComputeJointVelocitiesResponse(_message.Message):
    __slots__ = ("qdot", "status", "min_distance", "active_points", "end_effector_velocity", "task_residual", "velocity_scale", "position_limited", "task_damping", "avoidance_damping", "escape_weight", "safety_active", "constraint_violation", "end_effector_angular_velocity", "end_effector_pose", "end_effector_twist")
    QDOT_FIELD_NUMBER: _ClassVar[int]
    STATUS_FIELD_NUMBER: _ClassVar[int]
    MIN_DISTANCE_FIELD_NUMBER: _ClassVar[int]
    ACTIVE_POINTS_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    TASK_RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_SCALE_FIELD_NUMBER: _ClassVar[int]
    POSITION_LIMITED_FIELD_NUMBER: _ClassVar[int]
    TASK_DAMPING_FIELD_NUMBER: _ClassVar[int]
    AVOIDANCE_DAMPING_FIELD_NUMBER: _ClassVar[int]
    ESCAPE_WEIGHT_FIELD_NUMBER: _ClassVar[int]
    SAFETY_ACTIVE_FIELD_NUMBER: _ClassVar[int]
    CONSTRAINT_VIOLATION_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_ANGULAR_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_POSE_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_TWIST_FIELD_NUMBER: _ClassVar[int]
    qdot: _containers.RepeatedScalarFieldContainer[float]
    status: StepStatus
    min_distance: Proximity
    active_points: _containers.RepeatedCompositeFieldContainer[ActivePoint]
    end_effector_velocity: _containers.RepeatedScalarFieldContainer[float]
    task_residual: float
    velocity_scale: float
    position_limited: bool
    task_damping: float
    avoidance_damping: float
    escape_weight: float
    safety_active: bool
    constraint_violation: float
    end_effector_angular_velocity: _containers.RepeatedScalarFieldContainer[float]
    end_effector_pose: Pose
    end_effector_twist: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, qdot: _Optional[_Iterable[float]] = ..., status: _Optional[_Union[StepStatus, str]] = ..., min_distance: _Optional[_Union[Proximity, _Mapping]] = ..., active_points: _Optional[_Iterable[_Union[ActivePoint, _Mapping]]] = ..., end_effector_velocity: _Optional[_Iterable[float]] = ..., task_residual: _Optional[float] = ..., velocity_scale: _Optional[float] = ..., position_limited: _Optional[bool] = ..., task_damping: _Optional[float] = ..., avoidance_damping: _Optional[float] = ..., escape_weight: _Optional[float] = ..., safety_active: _Optional[bool] = ..., constraint_violation: _Optional[float] = ..., end_effector_angular_velocity: _Optional[_Iterable[float]] = ..., end_effector_pose: _Optional[_Union[Pose, _Mapping]] = ..., end_effector_twist: _Optional[_Iterable[float]] = ...) -> None: ...

class StreamJointVelocitiesRequest(_message.Message):
    __slots__ = ("sequence", "request")
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    REQUEST_FIELD_NUMBER: _ClassVar[int]
    sequence: int
    request: ComputeJointVelocitiesRequest
    def __init__(self, sequence: _Optional[int] = ..., request: _Optional[_Union[ComputeJointVelocitiesRequest, _Mapping]] = ...) -> None: ...

class StreamJointVelocitiesResponse(_message.Message):
    __slots__ = ("sequence", "response", "error")
    SEQUENCE_FIELD_NUMBER: _ClassVar[int]
    RESPONSE_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    sequence: int
    response: ComputeJointVelocitiesResponse
    error: StreamError
    def __init__(self, sequence: _Optional[int] = ..., response: _Optional[_Union[ComputeJointVelocitiesResponse, _Mapping]] = ..., error: _Optional[_Union[StreamError, _Mapping]] = ...) -> None: ...

class StreamError(_message.Message):
    __slots__ = ("code", "message")
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    code: int
    message: str
    def __init__(self, code: _Optional[int] = ..., message: _Optional[str] = ...) -> None: ...

class Pose(_message.Message):
    __slots__ = ("position", "orientation")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    position: _containers.RepeatedScalarFieldContainer[float]
    orientation: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, position: _Optional[_Iterable[float]] = ..., orientation: _Optional[_Iterable[float]] = ...) -> None: ...

class Obstacle(_message.Message):
    __slots__ = ("sphere", "box", "capsule", "cylinder", "convex", "pose", "velocity")
    SPHERE_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    CAPSULE_FIELD_NUMBER: _ClassVar[int]
    CYLINDER_FIELD_NUMBER: _ClassVar[int]
    CONVEX_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    sphere: Sphere
    box: Box
    capsule: Capsule
    cylinder: Cylinder
    convex: ConvexPoints
    pose: Pose
    velocity: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, sphere: _Optional[_Union[Sphere, _Mapping]] = ..., box: _Optional[_Union[Box, _Mapping]] = ..., capsule: _Optional[_Union[Capsule, _Mapping]] = ..., cylinder: _Optional[_Union[Cylinder, _Mapping]] = ..., convex: _Optional[_Union[ConvexPoints, _Mapping]] = ..., pose: _Optional[_Union[Pose, _Mapping]] = ..., velocity: _Optional[_Iterable[float]] = ...) -> None: ...

class Sphere(_message.Message):
    __slots__ = ("radius",)
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    radius: float
    def __init__(self, radius: _Optional[float] = ...) -> None: ...

class Box(_message.Message):
    __slots__ = ("half_extents",)
    HALF_EXTENTS_FIELD_NUMBER: _ClassVar[int]
    half_extents: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, half_extents: _Optional[_Iterable[float]] = ...) -> None: ...

class Capsule(_message.Message):
    __slots__ = ("half_length", "radius")
    HALF_LENGTH_FIELD_NUMBER: _ClassVar[int]
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    half_length: float
    radius: float
    def __init__(self, half_length: _Optional[float] = ..., radius: _Optional[float] = ...) -> None: ...

class Cylinder(_message.Message):
    __slots__ = ("half_length", "radius")
    HALF_LENGTH_FIELD_NUMBER: _ClassVar[int]
    RADIUS_FIELD_NUMBER: _ClassVar[int]
    half_length: float
    radius: float
    def __init__(self, half_length: _Optional[float] = ..., radius: _Optional[float] = ...) -> None: ...

class ConvexPoints(_message.Message):
    __slots__ = ("points",)
    POINTS_FIELD_NUMBER: _ClassVar[int]
    points: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, points: _Optional[_Iterable[float]] = ...) -> None: ...

class Task(_message.Message):
    __slots__ = ("velocity", "goal", "twist", "pose")
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    TWIST_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    velocity: EndEffectorVelocity
    goal: GoalPosition
    twist: EndEffectorTwist
    pose: GoalPose
    def __init__(self, velocity: _Optional[_Union[EndEffectorVelocity, _Mapping]] = ..., goal: _Optional[_Union[GoalPosition, _Mapping]] = ..., twist: _Optional[_Union[EndEffectorTwist, _Mapping]] = ..., pose: _Optional[_Union[GoalPose, _Mapping]] = ...) -> None: ...

class EndEffectorTwist(_message.Message):
    __slots__ = ("linear", "angular", "rows")
    LINEAR_FIELD_NUMBER: _ClassVar[int]
    ANGULAR_FIELD_NUMBER: _ClassVar[int]
    ROWS_FIELD_NUMBER: _ClassVar[int]
    linear: _containers.RepeatedScalarFieldContainer[float]
    angular: _containers.RepeatedScalarFieldContainer[float]
    rows: TaskRows
    def __init__(self, linear: _Optional[_Iterable[float]] = ..., angular: _Optional[_Iterable[float]] = ..., rows: _Optional[_Union[TaskRows, _Mapping]] = ...) -> None: ...

class GoalPose(_message.Message):
    __slots__ = ("position", "orientation", "rows")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    ROWS_FIELD_NUMBER: _ClassVar[int]
    position: _containers.RepeatedScalarFieldContainer[float]
    orientation: _containers.RepeatedScalarFieldContainer[float]
    rows: TaskRows
    def __init__(self, position: _Optional[_Iterable[float]] = ..., orientation: _Optional[_Iterable[float]] = ..., rows: _Optional[_Union[TaskRows, _Mapping]] = ...) -> None: ...

class TaskRows(_message.Message):
    __slots__ = ("set", "mask")
    SET_FIELD_NUMBER: _ClassVar[int]
    MASK_FIELD_NUMBER: _ClassVar[int]
    set: TaskRowSet
    mask: _containers.RepeatedScalarFieldContainer[bool]
    def __init__(self, set: _Optional[_Union[TaskRowSet, str]] = ..., mask: _Optional[_Iterable[bool]] = ...) -> None: ...

class EndEffectorVelocity(_message.Message):
    __slots__ = ("linear",)
    LINEAR_FIELD_NUMBER: _ClassVar[int]
    linear: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, linear: _Optional[_Iterable[float]] = ...) -> None: ...

class GoalPosition(_message.Message):
    __slots__ = ("position",)
    POSITION_FIELD_NUMBER: _ClassVar[int]
    position: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, position: _Optional[_Iterable[float]] = ...) -> None: ...

class Params(_message.Message):
    __slots__ = ("influence_distance", "link_gain", "link_rate", "max_repulsion_speed", "critical_distance", "attractive_gain", "end_effector_repulsive_gain", "max_end_effector_speed", "damping", "singular_value_threshold", "mode", "velocity_limit_fraction", "position_limit_margin", "safety_layer", "damper_gain", "stopping_distance", "goal_repulsion_exponent", "orientation_gain", "max_end_effector_angular_speed")
    INFLUENCE_DISTANCE_FIELD_NUMBER: _ClassVar[int]
    LINK_GAIN_FIELD_NUMBER: _ClassVar[int]
    LINK_RATE_FIELD_NUMBER: _ClassVar[int]
    MAX_REPULSION_SPEED_FIELD_NUMBER: _ClassVar[int]
    CRITICAL_DISTANCE_FIELD_NUMBER: _ClassVar[int]
    ATTRACTIVE_GAIN_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_REPULSIVE_GAIN_FIELD_NUMBER: _ClassVar[int]
    MAX_END_EFFECTOR_SPEED_FIELD_NUMBER: _ClassVar[int]
    DAMPING_FIELD_NUMBER: _ClassVar[int]
    SINGULAR_VALUE_THRESHOLD_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_LIMIT_FRACTION_FIELD_NUMBER: _ClassVar[int]
    POSITION_LIMIT_MARGIN_FIELD_NUMBER: _ClassVar[int]
    SAFETY_LAYER_FIELD_NUMBER: _ClassVar[int]
    DAMPER_GAIN_FIELD_NUMBER: _ClassVar[int]
    STOPPING_DISTANCE_FIELD_NUMBER: _ClassVar[int]
    GOAL_REPULSION_EXPONENT_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_GAIN_FIELD_NUMBER: _ClassVar[int]
    MAX_END_EFFECTOR_ANGULAR_SPEED_FIELD_NUMBER: _ClassVar[int]
    influence_distance: float
    link_gain: float
    link_rate: float
    max_repulsion_speed: float
    critical_distance: float
    attractive_gain: float
    end_effector_repulsive_gain: float
    max_end_effector_speed: float
    damping: float
    singular_value_threshold: float
    mode: AvoidanceMode
    velocity_limit_fraction: float
    position_limit_margin: float
    safety_layer: bool
    damper_gain: float
    stopping_distance: float
    goal_repulsion_exponent: float
    orientation_gain: float
    max_end_effector_angular_speed: float
    def __init__(self, influence_distance: _Optional[float] = ..., link_gain: _Optional[float] = ..., link_rate: _Optional[float] = ..., max_repulsion_speed: _Optional[float] = ..., critical_distance: _Optional[float] = ..., attractive_gain: _Optional[float] = ..., end_effector_repulsive_gain: _Optional[float] = ..., max_end_effector_speed: _Optional[float] = ..., damping: _Optional[float] = ..., singular_value_threshold: _Optional[float] = ..., mode: _Optional[_Union[AvoidanceMode, str]] = ..., velocity_limit_fraction: _Optional[float] = ..., position_limit_margin: _Optional[float] = ..., safety_layer: _Optional[bool] = ..., damper_gain: _Optional[float] = ..., stopping_distance: _Optional[float] = ..., goal_repulsion_exponent: _Optional[float] = ..., orientation_gain: _Optional[float] = ..., max_end_effector_angular_speed: _Optional[float] = ...) -> None: ...

class Proximity(_message.Message):
    __slots__ = ("link", "link_name", "obstacle", "distance", "point_on_link", "point_on_obstacle", "normal")
    LINK_FIELD_NUMBER: _ClassVar[int]
    LINK_NAME_FIELD_NUMBER: _ClassVar[int]
    OBSTACLE_FIELD_NUMBER: _ClassVar[int]
    DISTANCE_FIELD_NUMBER: _ClassVar[int]
    POINT_ON_LINK_FIELD_NUMBER: _ClassVar[int]
    POINT_ON_OBSTACLE_FIELD_NUMBER: _ClassVar[int]
    NORMAL_FIELD_NUMBER: _ClassVar[int]
    link: int
    link_name: str
    obstacle: int
    distance: float
    point_on_link: _containers.RepeatedScalarFieldContainer[float]
    point_on_obstacle: _containers.RepeatedScalarFieldContainer[float]
    normal: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, link: _Optional[int] = ..., link_name: _Optional[str] = ..., obstacle: _Optional[int] = ..., distance: _Optional[float] = ..., point_on_link: _Optional[_Iterable[float]] = ..., point_on_obstacle: _Optional[_Iterable[float]] = ..., normal: _Optional[_Iterable[float]] = ...) -> None: ...

class ActivePoint(_message.Message):
    __slots__ = ("proximity", "desired_velocity", "weight")
    PROXIMITY_FIELD_NUMBER: _ClassVar[int]
    DESIRED_VELOCITY_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_FIELD_NUMBER: _ClassVar[int]
    proximity: Proximity
    desired_velocity: _containers.RepeatedScalarFieldContainer[float]
    weight: float
    def __init__(self, proximity: _Optional[_Union[Proximity, _Mapping]] = ..., desired_velocity: _Optional[_Iterable[float]] = ..., weight: _Optional[float] = ...) -> None: ...

class ListRobotsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ListRobotsResponse(_message.Message):
    __slots__ = ("robots",)
    ROBOTS_FIELD_NUMBER: _ClassVar[int]
    robots: _containers.RepeatedCompositeFieldContainer[Robot]
    def __init__(self, robots: _Optional[_Iterable[_Union[Robot, _Mapping]]] = ...) -> None: ...

class GetRobotRequest(_message.Message):
    __slots__ = ("name",)
    NAME_FIELD_NUMBER: _ClassVar[int]
    name: str
    def __init__(self, name: _Optional[str] = ...) -> None: ...

class Robot(_message.Message):
    __slots__ = ("name", "description_name", "joints", "links", "end_effector", "default_params", "max_obstacles")
    NAME_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTION_NAME_FIELD_NUMBER: _ClassVar[int]
    JOINTS_FIELD_NUMBER: _ClassVar[int]
    LINKS_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_FIELD_NUMBER: _ClassVar[int]
    DEFAULT_PARAMS_FIELD_NUMBER: _ClassVar[int]
    MAX_OBSTACLES_FIELD_NUMBER: _ClassVar[int]
    name: str
    description_name: str
    joints: _containers.RepeatedCompositeFieldContainer[JointInfo]
    links: _containers.RepeatedCompositeFieldContainer[LinkInfo]
    end_effector: EndEffectorInfo
    default_params: Params
    max_obstacles: int
    def __init__(self, name: _Optional[str] = ..., description_name: _Optional[str] = ..., joints: _Optional[_Iterable[_Union[JointInfo, _Mapping]]] = ..., links: _Optional[_Iterable[_Union[LinkInfo, _Mapping]]] = ..., end_effector: _Optional[_Union[EndEffectorInfo, _Mapping]] = ..., default_params: _Optional[_Union[Params, _Mapping]] = ..., max_obstacles: _Optional[int] = ...) -> None: ...

class JointInfo(_message.Message):
    __slots__ = ("name", "kind", "lower", "upper", "velocity", "axis")
    NAME_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    LOWER_FIELD_NUMBER: _ClassVar[int]
    UPPER_FIELD_NUMBER: _ClassVar[int]
    VELOCITY_FIELD_NUMBER: _ClassVar[int]
    AXIS_FIELD_NUMBER: _ClassVar[int]
    name: str
    kind: JointKind
    lower: float
    upper: float
    velocity: float
    axis: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, name: _Optional[str] = ..., kind: _Optional[_Union[JointKind, str]] = ..., lower: _Optional[float] = ..., upper: _Optional[float] = ..., velocity: _Optional[float] = ..., axis: _Optional[_Iterable[float]] = ...) -> None: ...

class LinkInfo(_message.Message):
    __slots__ = ("name", "merged_links", "collision_shapes")
    NAME_FIELD_NUMBER: _ClassVar[int]
    MERGED_LINKS_FIELD_NUMBER: _ClassVar[int]
    COLLISION_SHAPES_FIELD_NUMBER: _ClassVar[int]
    name: str
    merged_links: _containers.RepeatedScalarFieldContainer[str]
    collision_shapes: int
    def __init__(self, name: _Optional[str] = ..., merged_links: _Optional[_Iterable[str]] = ..., collision_shapes: _Optional[int] = ...) -> None: ...

class EndEffectorInfo(_message.Message):
    __slots__ = ("name", "link", "offset")
    NAME_FIELD_NUMBER: _ClassVar[int]
    LINK_FIELD_NUMBER: _ClassVar[int]
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    name: str
    link: int
    offset: Pose
    def __init__(self, name: _Optional[str] = ..., link: _Optional[int] = ..., offset: _Optional[_Union[Pose, _Mapping]] = ...) -> None: ...

class DmpParams(_message.Message):
    __slots__ = ("n_basis", "alpha_z", "beta_z", "alpha_x", "min_amplitude")
    N_BASIS_FIELD_NUMBER: _ClassVar[int]
    ALPHA_Z_FIELD_NUMBER: _ClassVar[int]
    BETA_Z_FIELD_NUMBER: _ClassVar[int]
    ALPHA_X_FIELD_NUMBER: _ClassVar[int]
    MIN_AMPLITUDE_FIELD_NUMBER: _ClassVar[int]
    n_basis: int
    alpha_z: float
    beta_z: float
    alpha_x: float
    min_amplitude: float
    def __init__(self, n_basis: _Optional[int] = ..., alpha_z: _Optional[float] = ..., beta_z: _Optional[float] = ..., alpha_x: _Optional[float] = ..., min_amplitude: _Optional[float] = ...) -> None: ...

class Movement(_message.Message):
    __slots__ = ("start", "goal", "tau")
    START_FIELD_NUMBER: _ClassVar[int]
    GOAL_FIELD_NUMBER: _ClassVar[int]
    TAU_FIELD_NUMBER: _ClassVar[int]
    start: _containers.RepeatedScalarFieldContainer[float]
    goal: _containers.RepeatedScalarFieldContainer[float]
    tau: float
    def __init__(self, start: _Optional[_Iterable[float]] = ..., goal: _Optional[_Iterable[float]] = ..., tau: _Optional[float] = ...) -> None: ...

class Demonstration(_message.Message):
    __slots__ = ("times", "positions")
    TIMES_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    times: _containers.RepeatedScalarFieldContainer[float]
    positions: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, times: _Optional[_Iterable[float]] = ..., positions: _Optional[_Iterable[float]] = ...) -> None: ...

class DmpWeights(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: _containers.RepeatedScalarFieldContainer[float]
    y: _containers.RepeatedScalarFieldContainer[float]
    z: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, x: _Optional[_Iterable[float]] = ..., y: _Optional[_Iterable[float]] = ..., z: _Optional[_Iterable[float]] = ...) -> None: ...

class Dmp(_message.Message):
    __slots__ = ("params", "weights", "demonstration", "centers", "widths")
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    DEMONSTRATION_FIELD_NUMBER: _ClassVar[int]
    CENTERS_FIELD_NUMBER: _ClassVar[int]
    WIDTHS_FIELD_NUMBER: _ClassVar[int]
    params: DmpParams
    weights: DmpWeights
    demonstration: Movement
    centers: _containers.RepeatedScalarFieldContainer[float]
    widths: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, params: _Optional[_Union[DmpParams, _Mapping]] = ..., weights: _Optional[_Union[DmpWeights, _Mapping]] = ..., demonstration: _Optional[_Union[Movement, _Mapping]] = ..., centers: _Optional[_Iterable[float]] = ..., widths: _Optional[_Iterable[float]] = ...) -> None: ...

class FitDmpRequest(_message.Message):
    __slots__ = ("demonstrations", "params")
    DEMONSTRATIONS_FIELD_NUMBER: _ClassVar[int]
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    demonstrations: _containers.RepeatedCompositeFieldContainer[Demonstration]
    params: DmpParams
    def __init__(self, demonstrations: _Optional[_Iterable[_Union[Demonstration, _Mapping]]] = ..., params: _Optional[_Union[DmpParams, _Mapping]] = ...) -> None: ...

class FitDmpResponse(_message.Message):
    __slots__ = ("dmp",)
    DMP_FIELD_NUMBER: _ClassVar[int]
    dmp: Dmp
    def __init__(self, dmp: _Optional[_Union[Dmp, _Mapping]] = ...) -> None: ...

class Coupling(_message.Message):
    __slots__ = ("dynamic_potential", "steering_angle")
    DYNAMIC_POTENTIAL_FIELD_NUMBER: _ClassVar[int]
    STEERING_ANGLE_FIELD_NUMBER: _ClassVar[int]
    dynamic_potential: DynamicPotential
    steering_angle: SteeringAngle
    def __init__(self, dynamic_potential: _Optional[_Union[DynamicPotential, _Mapping]] = ..., steering_angle: _Optional[_Union[SteeringAngle, _Mapping]] = ...) -> None: ...

class DynamicPotential(_message.Message):
    __slots__ = ("beta",)
    LAMBDA_FIELD_NUMBER: _ClassVar[int]
    BETA_FIELD_NUMBER: _ClassVar[int]
    beta: float
    def __init__(self, beta: _Optional[float] = ..., **kwargs) -> None: ...

class SteeringAngle(_message.Message):
    __slots__ = ("gamma", "beta")
    GAMMA_FIELD_NUMBER: _ClassVar[int]
    BETA_FIELD_NUMBER: _ClassVar[int]
    gamma: float
    beta: float
    def __init__(self, gamma: _Optional[float] = ..., beta: _Optional[float] = ...) -> None: ...

class RolloutDmpRequest(_message.Message):
    __slots__ = ("dmp", "movement", "coupling", "obstacles", "dt", "steps")
    DMP_FIELD_NUMBER: _ClassVar[int]
    MOVEMENT_FIELD_NUMBER: _ClassVar[int]
    COUPLING_FIELD_NUMBER: _ClassVar[int]
    OBSTACLES_FIELD_NUMBER: _ClassVar[int]
    DT_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    dmp: Dmp
    movement: Movement
    coupling: Coupling
    obstacles: _containers.RepeatedCompositeFieldContainer[Obstacle]
    dt: float
    steps: int
    def __init__(self, dmp: _Optional[_Union[Dmp, _Mapping]] = ..., movement: _Optional[_Union[Movement, _Mapping]] = ..., coupling: _Optional[_Union[Coupling, _Mapping]] = ..., obstacles: _Optional[_Iterable[_Union[Obstacle, _Mapping]]] = ..., dt: _Optional[float] = ..., steps: _Optional[int] = ...) -> None: ...

class RolloutDmpResponse(_message.Message):
    __slots__ = ("times", "positions", "velocities", "accelerations", "phase")
    TIMES_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    VELOCITIES_FIELD_NUMBER: _ClassVar[int]
    ACCELERATIONS_FIELD_NUMBER: _ClassVar[int]
    PHASE_FIELD_NUMBER: _ClassVar[int]
    times: _containers.RepeatedScalarFieldContainer[float]
    positions: _containers.RepeatedScalarFieldContainer[float]
    velocities: _containers.RepeatedScalarFieldContainer[float]
    accelerations: _containers.RepeatedScalarFieldContainer[float]
    phase: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, times: _Optional[_Iterable[float]] = ..., positions: _Optional[_Iterable[float]] = ..., velocities: _Optional[_Iterable[float]] = ..., accelerations: _Optional[_Iterable[float]] = ..., phase: _Optional[_Iterable[float]] = ...) -> None: ...

class ComputeJointVelocitiesBatchRequest(_message.Message):
    __slots__ = ("requests",)
    REQUESTS_FIELD_NUMBER: _ClassVar[int]
    requests: _containers.RepeatedCompositeFieldContainer[ComputeJointVelocitiesRequest]
    def __init__(self, requests: _Optional[_Iterable[_Union[ComputeJointVelocitiesRequest, _Mapping]]] = ...) -> None: ...

class ComputeJointVelocitiesBatchResponse(_message.Message):
    __slots__ = ("results",)
    RESULTS_FIELD_NUMBER: _ClassVar[int]
    results: _containers.RepeatedCompositeFieldContainer[BatchStepResult]
    def __init__(self, results: _Optional[_Iterable[_Union[BatchStepResult, _Mapping]]] = ...) -> None: ...

class BatchStepResult(_message.Message):
    __slots__ = ("response", "error")
    RESPONSE_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    response: ComputeJointVelocitiesResponse
    error: StreamError
    def __init__(self, response: _Optional[_Union[ComputeJointVelocitiesResponse, _Mapping]] = ..., error: _Optional[_Union[StreamError, _Mapping]] = ...) -> None: ...
