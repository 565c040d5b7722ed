//! Every conversion between the protobuf messages of `linkavoid.v1` and the core's types, in one
//! place. Each conversion from a message names the field path of the first bad value, in the
//! spelling of the `.proto` (`obstacles[3].sphere.radius`, `task.velocity.linear[1]`), so that
//! the client can find it without knowing the core.
//!
//! Conversions from messages check shape (lengths, presence, enum values, finiteness) and leave
//! the physical rules of the step (positive sizes, parameter ranges) to the core's own
//! validation, which names the same paths.

use linkavoid::dmp::{Coupling, Demonstration, Dmp, DmpParams, Movement, Rollout};
use linkavoid::{
    ActivePoint, AvoidanceMode, Error, JointKind, Obstacle, ObstacleShape, Params, Proximity,
    RobotModel, StepOutput, StepStatus, Task, TaskRows, Twist,
};
use linkavoid_proto::v1 as pb;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

type Result<T> = std::result::Result<T, Error>;

/// A field path, spelt out only when an error needs it: valid requests (the common case at a
/// control rate) then format no strings.
pub trait FieldPath: Copy {
    /// The path as the error message gives it.
    fn path(self) -> String;
}

impl FieldPath for &str {
    fn path(self) -> String {
        self.to_string()
    }
}

/// `(owner, name)`: the path `owner.name`.
impl<P: FieldPath> FieldPath for (P, &str) {
    fn path(self) -> String {
        format!("{}.{}", self.0.path(), self.1)
    }
}

/// A path by reference: handing `&path` on moves a pointer, not the path's parts (which the
/// hot path of a valid request would otherwise copy from one stack slot to the next).
impl<P: FieldPath> FieldPath for &P {
    fn path(self) -> String {
        (*self).path()
    }
}

/// A path spelt out by a function when an error needs it, e.g.
/// `Spelt(move || format!("obstacles[{index}]"))`. It carries only what the function captures
/// (an index), so that the checks of a valid request hand it to their cold branches in a
/// register: an `(owner, name)` pair was assembled in memory first, on every obstacle.
#[derive(Debug, Clone, Copy)]
pub struct Spelt<F>(pub F);

impl<F: Fn() -> String + Copy> FieldPath for Spelt<F> {
    fn path(self) -> String {
        (self.0)()
    }
}

/// `owner.name` as a [`Spelt`] path: the name is in the function's code, not carried.
macro_rules! within {
    ($owner:expr, $name:literal) => {{
        let owner = $owner;
        Spelt(move || format!(concat!("{}.", $name), FieldPath::path(owner)))
    }};
}

// The checks below are inlined into their callers and test the values only; the field path is
// built in the error branch alone, so that a valid request neither formats nor even assembles
// one (assembling the path structs on the stack cost more than the checks themselves). The
// cold branches take the path by value: a small one (a `Spelt`) then travels in a register.

/// Whether every value is finite, tested without a branch per value: `v - v` is 0 for a
/// finite `v` and NaN for an infinite or NaN one, and a NaN makes the sum NaN.
#[inline(always)]
#[expect(clippy::eq_op, reason = "v - v is the test: NaN unless v is finite")]
fn all_finite_sum<const N: usize>(values: [f64; N]) -> bool {
    values.iter().map(|v| v - v).sum::<f64>() == 0.0
}

/// Checks that `values` are finite, naming `field[i]` of the first that is not.
#[inline(always)]
fn all_finite(field: impl FieldPath, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(not_all_finite(field, values))
    }
}

#[cold]
#[inline(never)]
fn not_all_finite(field: impl FieldPath, values: &[f64]) -> Error {
    let i = values.iter().position(|v| !v.is_finite()).unwrap_or(0);
    Error::invalid(
        format!("{}[{i}]", field.path()),
        format!("must be finite, got {}", values[i]),
    )
}

/// A finite scalar.
#[inline(always)]
fn finite(field: impl FieldPath, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(not_finite(field, value))
    }
}

#[cold]
#[inline(never)]
fn not_finite(field: impl FieldPath, value: f64) -> Error {
    Error::invalid(field.path(), format!("must be finite, got {value}"))
}

/// A 3-vector from exactly three finite values.
#[inline(always)]
pub fn vector3(field: impl FieldPath, values: &[f64]) -> Result<Vector3<f64>> {
    match values {
        [x, y, z] if all_finite_sum([*x, *y, *z]) => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(not_vector3(field, values)),
    }
}

#[cold]
#[inline(never)]
fn not_vector3(field: impl FieldPath, values: &[f64]) -> Error {
    if values.len() != 3 {
        return Error::invalid(
            field.path(),
            format!("must have 3 values [x, y, z], got {}", values.len()),
        );
    }
    not_all_finite(field, values)
}

/// A 3-vector that may be left empty (then zero).
#[inline(always)]
fn optional_vector3(field: impl FieldPath, values: &[f64]) -> Result<Vector3<f64>> {
    if values.is_empty() {
        Ok(Vector3::zeros())
    } else {
        vector3(field, values)
    }
}

/// A pose as it travels: `position` [x, y, z] (empty: origin) and `orientation` [x, y, z, w]
/// (empty: identity), borrowed from a message or from the hand decoder's buffers.
#[derive(Debug, Clone, Copy, Default)]
pub struct PoseView<'a> {
    /// The position's values.
    pub position: &'a [f64],
    /// The orientation's values.
    pub orientation: &'a [f64],
}

impl<'a> From<&'a pb::Pose> for PoseView<'a> {
    fn from(msg: &'a pb::Pose) -> Self {
        Self {
            position: &msg.position,
            orientation: &msg.orientation,
        }
    }
}

/// The pose `owner.pose` from `position` [x, y, z] (empty: origin) and `orientation`
/// [x, y, z, w] (empty: identity), the quaternion normalised.
pub fn pose_from_proto(owner: impl FieldPath, msg: Option<&pb::Pose>) -> Result<Isometry3<f64>> {
    pose_from_view(owner, msg.map(PoseView::from))
}

/// [`pose_from_proto`] over a [`PoseView`].
#[inline(always)]
pub fn pose_from_view(owner: impl FieldPath, view: Option<PoseView<'_>>) -> Result<Isometry3<f64>> {
    let Some(view) = view else {
        return Ok(Isometry3::identity());
    };
    pose_fields_from_proto(
        within!(owner, "pose.position"),
        within!(owner, "pose.orientation"),
        view,
    )
}

/// The request's `base_pose` (`worldMbase`), if given.
pub fn base_pose_from_proto(msg: Option<&pb::Pose>) -> Result<Option<Isometry3<f64>>> {
    base_pose_from_view(msg.map(PoseView::from))
}

/// [`base_pose_from_proto`] over a [`PoseView`].
pub fn base_pose_from_view(view: Option<PoseView<'_>>) -> Result<Option<Isometry3<f64>>> {
    view.map(|v| pose_fields_from_proto("base_pose.position", "base_pose.orientation", v))
        .transpose()
}

/// A pose whose two fields have the given paths.
#[inline(always)]
fn pose_fields_from_proto(
    position_field: impl FieldPath,
    orientation_field: impl FieldPath,
    msg: PoseView<'_>,
) -> Result<Isometry3<f64>> {
    let position = optional_vector3(position_field, msg.position)?;
    let rotation = match msg.orientation {
        [] => UnitQuaternion::identity(),
        values @ [x, y, z, w] => {
            if !all_finite_sum([*x, *y, *z, *w]) {
                return Err(not_all_finite(orientation_field, values));
            }
            let q = Quaternion::new(*w, *x, *y, *z);
            let norm_squared = q.norm_squared();
            // Already unit to the last bit (as clients' quaternions mostly are): its norm is
            // exactly 1 and dividing by it would give the same bits, so neither is computed.
            if norm_squared == 1.0 {
                UnitQuaternion::new_unchecked(q)
            } else {
                let norm = norm_squared.sqrt();
                if !norm.is_finite() || norm <= 1e-9 {
                    return Err(Error::invalid(
                        orientation_field.path(),
                        format!("must be a non-zero quaternion [x, y, z, w], got norm {norm:?}"),
                    ));
                }
                // The norm is known finite and non-zero: dividing by it is the normalisation.
                UnitQuaternion::new_unchecked(q / norm)
            }
        }
        values => {
            return Err(Error::invalid(
                orientation_field.path(),
                format!(
                    "must have 4 values [x, y, z, w] or none, got {}",
                    values.len()
                ),
            ))
        }
    };
    Ok(Isometry3::from_parts(
        Translation3::from(position),
        rotation,
    ))
}

/// An obstacle's shape as it travels, borrowed from a message or from the hand decoder's
/// buffers.
#[derive(Debug, Clone, Copy)]
pub enum ShapeView<'a> {
    /// No shape was given.
    Missing,
    /// `sphere`.
    Sphere {
        /// `sphere.radius`.
        radius: f64,
    },
    /// `box`.
    Box {
        /// `box.half_extents`.
        half_extents: &'a [f64],
    },
    /// `capsule`.
    Capsule {
        /// `capsule.half_length`.
        half_length: f64,
        /// `capsule.radius`.
        radius: f64,
    },
    /// `cylinder`.
    Cylinder {
        /// `cylinder.half_length`.
        half_length: f64,
        /// `cylinder.radius`.
        radius: f64,
    },
    /// `convex`.
    Convex {
        /// `convex.points`, flattened.
        points: &'a [f64],
    },
}

/// An obstacle as it travels.
#[derive(Debug, Clone, Copy)]
pub struct ObstacleView<'a> {
    /// Its shape.
    pub shape: ShapeView<'a>,
    /// Its pose, if given.
    pub pose: Option<PoseView<'a>>,
    /// Its velocity's values.
    pub velocity: &'a [f64],
}

impl<'a> From<&'a pb::Obstacle> for ObstacleView<'a> {
    fn from(msg: &'a pb::Obstacle) -> Self {
        use pb::obstacle::Shape;
        Self {
            shape: match &msg.shape {
                None => ShapeView::Missing,
                Some(Shape::Sphere(s)) => ShapeView::Sphere { radius: s.radius },
                Some(Shape::Box(b)) => ShapeView::Box {
                    half_extents: &b.half_extents,
                },
                Some(Shape::Capsule(c)) => ShapeView::Capsule {
                    half_length: c.half_length,
                    radius: c.radius,
                },
                Some(Shape::Cylinder(c)) => ShapeView::Cylinder {
                    half_length: c.half_length,
                    radius: c.radius,
                },
                Some(Shape::Convex(c)) => ShapeView::Convex { points: &c.points },
            },
            pose: msg.pose.as_ref().map(PoseView::from),
            velocity: &msg.velocity,
        }
    }
}

/// One obstacle, `index` being its place in `obstacles` (for the field path).
pub fn obstacle_from_proto(index: usize, msg: &pb::Obstacle) -> Result<Obstacle> {
    obstacle_from_view(index, ObstacleView::from(msg))
}

/// [`obstacle_from_proto`] over an [`ObstacleView`].
pub fn obstacle_from_view(index: usize, msg: ObstacleView<'_>) -> Result<Obstacle> {
    let mut obstacle = Obstacle::sphere(Point3::origin(), 0.0);
    obstacle_into(index, msg, &mut obstacle)?;
    Ok(obstacle)
}

/// [`obstacle_from_view`] into `slot`, which a caller converting into kept storage passes so that
/// the obstacle is built in place rather than moved there; on a refusal `slot` may hold part of
/// it.
#[inline(always)]
pub fn obstacle_into(index: usize, msg: ObstacleView<'_>, slot: &mut Obstacle) -> Result<()> {
    // Spelt out only for an error: a valid obstacle is converted without allocating a name.
    let p = Spelt(move || format!("obstacles[{index}]"));
    let shape = match msg.shape {
        ShapeView::Missing => {
            return Err(Error::invalid(
                within!(p, "shape").path(),
                "is required: one of sphere, box, capsule, cylinder, convex",
            ))
        }
        ShapeView::Sphere { radius } => ObstacleShape::Sphere {
            radius: finite(within!(p, "sphere.radius"), radius)?,
        },
        ShapeView::Box { half_extents } => ObstacleShape::Box {
            half_extents: vector3(within!(p, "box.half_extents"), half_extents)?,
        },
        ShapeView::Capsule {
            half_length,
            radius,
        } => ObstacleShape::Capsule {
            half_length: finite(within!(p, "capsule.half_length"), half_length)?,
            radius: finite(within!(p, "capsule.radius"), radius)?,
        },
        ShapeView::Cylinder {
            half_length,
            radius,
        } => ObstacleShape::Cylinder {
            half_length: finite(within!(p, "cylinder.half_length"), half_length)?,
            radius: finite(within!(p, "cylinder.radius"), radius)?,
        },
        ShapeView::Convex { points } => {
            let field = within!(p, "convex.points").path();
            if !points.len().is_multiple_of(3) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "must hold [x, y, z] triples, got {} values (not a multiple of 3)",
                        points.len()
                    ),
                ));
            }
            all_finite(field.as_str(), points)?;
            let points: Vec<Point3<f64>> = points
                .chunks_exact(3)
                .map(|p| Point3::new(p[0], p[1], p[2]))
                .collect();
            ObstacleShape::convex_hull(&field, &points)?
        }
    };
    // Box sizes are named by index here ([0], [1], [2]) since they travel as a vector.
    if let ObstacleShape::Box { half_extents } = &shape {
        for (i, v) in half_extents.iter().enumerate() {
            if *v <= 0.0 {
                return Err(Error::invalid(
                    format!("{}.box.half_extents[{i}]", p.path()),
                    format!("must be positive, got {v:?}"),
                ));
            }
        }
    }
    // The shape goes in first, and a hull (the only shape that owns memory) is the only one
    // dropped: dropping a shape is a call, across which the pose's values would otherwise be
    // saved to the stack and loaded back.
    if matches!(slot.shape, ObstacleShape::ConvexHull(_)) {
        slot.shape = shape;
    } else {
        std::mem::forget(std::mem::replace(&mut slot.shape, shape));
    }
    slot.pose = pose_from_view(p, msg.pose)?;
    slot.velocity = optional_vector3(within!(p, "velocity"), msg.velocity)?;
    // Sizes and the rest are checked by the core's step (`Obstacle::validate`), which names the
    // same paths; a caller that does not step calls `validate` itself.
    Ok(())
}

/// Every obstacle of a request, into `obstacles` (cleared first, so that a caller that keeps the
/// vector from one request to the next converts without allocating).
pub fn obstacles_from_proto(msgs: &[pb::Obstacle], obstacles: &mut Vec<Obstacle>) -> Result<()> {
    obstacles_from_views(msgs.iter().map(ObstacleView::from), obstacles)
}

/// [`obstacles_from_proto`] over [`ObstacleView`]s.
pub fn obstacles_from_views<'a>(
    views: impl ExactSizeIterator<Item = ObstacleView<'a>>,
    obstacles: &mut Vec<Obstacle>,
) -> Result<()> {
    obstacles.clear();
    obstacles.reserve(views.len());
    for (index, view) in views.enumerate() {
        obstacles.push(obstacle_from_view(index, view)?);
    }
    Ok(())
}

/// The rows of a twist or pose task as they travel: `set`'s number and `mask`.
#[derive(Debug, Clone, Copy)]
pub struct RowsView<'a> {
    /// `rows.set`, an enum's number (unknown ones are refused).
    pub set: i32,
    /// `rows.mask`.
    pub mask: &'a [bool],
}

/// The task as it travels, borrowed from a message or from the hand decoder's buffers.
#[derive(Debug, Clone, Copy)]
pub enum TaskView<'a> {
    /// No task (or a task with no kind) was given.
    Missing,
    /// `velocity`.
    Velocity {
        /// `velocity.linear`.
        linear: &'a [f64],
    },
    /// `goal`.
    Goal {
        /// `goal.position`.
        position: &'a [f64],
    },
    /// `twist`.
    Twist {
        /// `twist.linear`.
        linear: &'a [f64],
        /// `twist.angular`.
        angular: &'a [f64],
        /// `twist.rows`, if given.
        rows: Option<RowsView<'a>>,
    },
    /// `pose`.
    Pose {
        /// `pose.position`.
        position: &'a [f64],
        /// `pose.orientation`.
        orientation: &'a [f64],
        /// `pose.rows`, if given.
        rows: Option<RowsView<'a>>,
    },
}

impl<'a> From<Option<&'a pb::Task>> for TaskView<'a> {
    fn from(msg: Option<&'a pb::Task>) -> Self {
        use pb::task::Kind;
        let rows = |r: &'a Option<pb::TaskRows>| {
            r.as_ref().map(|r| RowsView {
                set: r.set,
                mask: &r.mask,
            })
        };
        match msg.and_then(|t| t.kind.as_ref()) {
            None => TaskView::Missing,
            Some(Kind::Velocity(v)) => TaskView::Velocity { linear: &v.linear },
            Some(Kind::Goal(g)) => TaskView::Goal {
                position: &g.position,
            },
            Some(Kind::Twist(t)) => TaskView::Twist {
                linear: &t.linear,
                angular: &t.angular,
                rows: rows(&t.rows),
            },
            Some(Kind::Pose(p)) => TaskView::Pose {
                position: &p.position,
                orientation: &p.orientation,
                rows: rows(&p.rows),
            },
        }
    }
}

/// The task; it is required.
pub fn task_from_proto(msg: Option<&pb::Task>) -> Result<Task> {
    task_from_view(TaskView::from(msg))
}

/// [`task_from_proto`] over a [`TaskView`].
pub fn task_from_view(view: TaskView<'_>) -> Result<Task> {
    match view {
        TaskView::Missing => Err(Error::invalid(
            "task",
            "is required: one of velocity (m/s), goal (m), twist or pose",
        )),
        TaskView::Velocity { linear } => {
            Ok(Task::Velocity(vector3("task.velocity.linear", linear)?))
        }
        TaskView::Goal { position } => Ok(Task::Goal(Point3::from(vector3(
            "task.goal.position",
            position,
        )?))),
        TaskView::Twist {
            linear,
            angular,
            rows,
        } => Ok(Task::Twist {
            twist: Twist {
                linear: vector3("task.twist.linear", linear)?,
                angular: vector3("task.twist.angular", angular)?,
            },
            rows: task_rows_from_view("task.twist.rows", rows)?,
        }),
        TaskView::Pose {
            position,
            orientation,
            rows,
        } => Ok(Task::Pose {
            position: Point3::from(vector3("task.pose.position", position)?),
            orientation: match orientation {
                [x, y, z, w] => UnitQuaternion::new_unchecked(Quaternion::new(*w, *x, *y, *z)),
                values => {
                    return Err(Error::invalid(
                        "task.pose.orientation",
                        format!("must have 4 values [x, y, z, w], got {}", values.len()),
                    ))
                }
            },
            rows: task_rows_from_view("task.pose.rows", rows)?,
        }),
    }
}

/// The rows of a twist or pose task (unset: all six). The core checks that one is selected
/// (`task.rows`) and that a goal orientation is a unit quaternion.
fn task_rows_from_view(field: &str, msg: Option<RowsView<'_>>) -> Result<TaskRows> {
    let Some(msg) = msg else {
        return Ok(TaskRows::FULL);
    };
    let set = pb::TaskRowSet::try_from(msg.set).map_err(|_| {
        Error::invalid(
            format!("{field}.set"),
            format!(
                "unknown value {}; values are 1 (FULL), 2 (POSITION), 3 (ORIENTATION)",
                msg.set
            ),
        )
    })?;
    match (set, msg.mask) {
        (pb::TaskRowSet::Unspecified, []) | (pb::TaskRowSet::Full, []) => Ok(TaskRows::FULL),
        (pb::TaskRowSet::Position, []) => Ok(TaskRows::POSITION),
        (pb::TaskRowSet::Orientation, []) => Ok(TaskRows::ORIENTATION),
        (pb::TaskRowSet::Unspecified, mask) => {
            let mask: [bool; 6] = mask.try_into().map_err(|_| {
                Error::invalid(
                    format!("{field}.mask"),
                    format!(
                        "must have 6 values [linear x, y, z, angular x, y, z], got {}",
                        mask.len()
                    ),
                )
            })?;
            Ok(TaskRows { mask })
        }
        (_, _) => Err(Error::invalid(
            format!("{field}.mask"),
            "give either set or mask, not both",
        )),
    }
}

/// `defaults` with the overrides of `msg` applied, then checked by the core.
pub fn params_from_proto(msg: Option<&pb::Params>, defaults: &Params) -> Result<Params> {
    let mut params = *defaults;
    let Some(msg) = msg else {
        return Ok(params);
    };
    let overrides: [(&str, Option<f64>, &mut f64); 17] = [
        (
            "influence_distance",
            msg.influence_distance,
            &mut params.influence_distance,
        ),
        ("link_gain", msg.link_gain, &mut params.link_gain),
        ("link_rate", msg.link_rate, &mut params.link_rate),
        (
            "max_repulsion_speed",
            msg.max_repulsion_speed,
            &mut params.max_repulsion_speed,
        ),
        (
            "critical_distance",
            msg.critical_distance,
            &mut params.critical_distance,
        ),
        (
            "attractive_gain",
            msg.attractive_gain,
            &mut params.attractive_gain,
        ),
        (
            "end_effector_repulsive_gain",
            msg.end_effector_repulsive_gain,
            &mut params.end_effector_repulsive_gain,
        ),
        (
            "max_end_effector_speed",
            msg.max_end_effector_speed,
            &mut params.max_end_effector_speed,
        ),
        ("damping", msg.damping, &mut params.max_damping),
        (
            "singular_value_threshold",
            msg.singular_value_threshold,
            &mut params.singular_value_threshold,
        ),
        (
            "velocity_limit_fraction",
            msg.velocity_limit_fraction,
            &mut params.velocity_limit_fraction,
        ),
        (
            "position_limit_margin",
            msg.position_limit_margin,
            &mut params.position_limit_margin,
        ),
        ("damper_gain", msg.damper_gain, &mut params.damper_gain),
        (
            "stopping_distance",
            msg.stopping_distance,
            &mut params.stopping_distance,
        ),
        (
            "goal_repulsion_exponent",
            msg.goal_repulsion_exponent,
            &mut params.goal_repulsion_exponent,
        ),
        (
            "orientation_gain",
            msg.orientation_gain,
            &mut params.orientation_gain,
        ),
        (
            "max_end_effector_angular_speed",
            msg.max_end_effector_angular_speed,
            &mut params.max_end_effector_angular_speed,
        ),
    ];
    for (name, value, slot) in overrides {
        if let Some(value) = value {
            *slot = finite(("params", name), value)?;
        }
    }
    if let Some(on) = msg.safety_layer {
        params.safety_layer = on;
    }
    params.mode = match pb::AvoidanceMode::try_from(msg.mode) {
        Ok(pb::AvoidanceMode::Unspecified) => defaults.mode,
        Ok(pb::AvoidanceMode::AllLinks) => AvoidanceMode::AllLinks,
        Ok(pb::AvoidanceMode::ClosestPoint) => AvoidanceMode::ClosestPoint,
        Err(_) => {
            return Err(Error::invalid(
                "params.mode",
                format!(
                    "unknown value {}; values are 1 (ALL_LINKS), 2 (CLOSEST_POINT)",
                    msg.mode
                ),
            ))
        }
    };
    // The ranges are checked by the core's step (`Params::validate`).
    Ok(params)
}

/// Every field of `params` set, as the robot description reports its defaults.
pub fn params_to_proto(params: &Params) -> pb::Params {
    pb::Params {
        influence_distance: Some(params.influence_distance),
        link_gain: Some(params.link_gain),
        link_rate: Some(params.link_rate),
        max_repulsion_speed: Some(params.max_repulsion_speed),
        critical_distance: Some(params.critical_distance),
        attractive_gain: Some(params.attractive_gain),
        end_effector_repulsive_gain: Some(params.end_effector_repulsive_gain),
        max_end_effector_speed: Some(params.max_end_effector_speed),
        damping: Some(params.max_damping),
        singular_value_threshold: Some(params.singular_value_threshold),
        mode: match params.mode {
            AvoidanceMode::AllLinks => pb::AvoidanceMode::AllLinks,
            AvoidanceMode::ClosestPoint => pb::AvoidanceMode::ClosestPoint,
        } as i32,
        velocity_limit_fraction: Some(params.velocity_limit_fraction),
        position_limit_margin: Some(params.position_limit_margin),
        safety_layer: Some(params.safety_layer),
        damper_gain: Some(params.damper_gain),
        stopping_distance: Some(params.stopping_distance),
        goal_repulsion_exponent: Some(params.goal_repulsion_exponent),
        orientation_gain: Some(params.orientation_gain),
        max_end_effector_angular_speed: Some(params.max_end_effector_angular_speed),
    }
}

/// Joint positions: one finite value per joint of `model`, whose server name is `robot`.
pub fn joint_positions(robot: &str, model: &RobotModel, q: &[f64]) -> Result<()> {
    if q.len() != model.dof() {
        return Err(Error::invalid(
            "q",
            format!("robot {robot} has {} joints, got {}", model.dof(), q.len()),
        ));
    }
    all_finite("q", q)
}

fn status_to_proto(status: StepStatus) -> pb::StepStatus {
    match status {
        StepStatus::Tracking => pb::StepStatus::Tracking,
        StepStatus::Avoiding => pb::StepStatus::Avoiding,
        StepStatus::TaskSuspended => pb::StepStatus::TaskSuspended,
        StepStatus::Stuck => pb::StepStatus::Stuck,
        StepStatus::Infeasible => pb::StepStatus::Infeasible,
    }
}

fn proximity_to_proto(p: &Proximity, model: &RobotModel) -> pb::Proximity {
    pb::Proximity {
        link: p.link as u32,
        link_name: model
            .links
            .get(p.link)
            .map(|l| l.name.clone())
            .unwrap_or_default(),
        obstacle: p.obstacle as u32,
        distance: p.distance,
        point_on_link: p.point_on_link.coords.as_slice().to_vec(),
        point_on_obstacle: p.point_on_obstacle.coords.as_slice().to_vec(),
        normal: p.normal.as_slice().to_vec(),
    }
}

fn active_point_to_proto(a: &ActivePoint, model: &RobotModel) -> pb::ActivePoint {
    pb::ActivePoint {
        proximity: Some(proximity_to_proto(&a.proximity, model)),
        desired_velocity: a.desired_velocity.as_slice().to_vec(),
        weight: a.weight,
    }
}

/// The step's answer, every diagnostic included.
pub fn step_output_to_proto(
    out: StepOutput,
    model: &RobotModel,
) -> pb::ComputeJointVelocitiesResponse {
    pb::ComputeJointVelocitiesResponse {
        qdot: out.qdot,
        status: status_to_proto(out.status) as i32,
        min_distance: out
            .min_distance
            .as_ref()
            .map(|p| proximity_to_proto(p, model)),
        active_points: out
            .active_points
            .iter()
            .map(|a| active_point_to_proto(a, model))
            .collect(),
        end_effector_velocity: out.end_effector_velocity.as_slice().to_vec(),
        end_effector_angular_velocity: out.end_effector_angular_velocity.as_slice().to_vec(),
        end_effector_pose: Some(pose_to_proto(&out.end_effector_pose)),
        end_effector_twist: [
            out.end_effector_twist.linear,
            out.end_effector_twist.angular,
        ]
        .iter()
        .flat_map(|v| v.iter().copied())
        .collect(),
        task_residual: out.task_residual,
        velocity_scale: out.velocity_scale,
        position_limited: out.position_limited,
        task_damping: out.task_damping,
        avoidance_damping: out.avoidance_damping,
        escape_weight: out.escape_weight,
        safety_active: out.safety_active,
        constraint_violation: out.constraint_violation,
    }
}

fn pose_to_proto(pose: &Isometry3<f64>) -> pb::Pose {
    let q = pose.rotation.quaternion();
    pb::Pose {
        position: pose.translation.vector.as_slice().to_vec(),
        orientation: vec![q.i, q.j, q.k, q.w],
    }
}

/// The description of a robot served under `name`.
pub fn robot_to_proto(
    name: &str,
    model: &RobotModel,
    defaults: &Params,
    max_obstacles: usize,
) -> pb::Robot {
    pb::Robot {
        name: name.to_string(),
        description_name: model.name.clone(),
        joints: model
            .joints
            .iter()
            .map(|j| pb::JointInfo {
                name: j.name.clone(),
                kind: match j.kind {
                    JointKind::Revolute => pb::JointKind::Revolute,
                    JointKind::Continuous => pb::JointKind::Continuous,
                    JointKind::Prismatic => pb::JointKind::Prismatic,
                } as i32,
                lower: j.limits.lower,
                upper: j.limits.upper,
                velocity: j.limits.velocity,
                axis: j.axis.as_slice().to_vec(),
            })
            .collect(),
        links: model
            .links
            .iter()
            .map(|l| pb::LinkInfo {
                name: l.name.clone(),
                merged_links: l.merged_links.clone(),
                collision_shapes: l.shapes.len() as u32,
            })
            .collect(),
        end_effector: Some(pb::EndEffectorInfo {
            name: model.end_effector.name.clone(),
            link: model.end_effector.link as u32,
            offset: Some(pose_to_proto(&model.end_effector.offset)),
        }),
        default_params: Some(params_to_proto(defaults)),
        max_obstacles: max_obstacles.min(u32::MAX as usize) as u32,
    }
}

// ---------------------------------------------------------------------------------------------
// DMP

/// DMP parameters: the core's defaults with the fields `msg` sets.
pub fn dmp_params_from_proto(msg: Option<&pb::DmpParams>) -> Result<DmpParams> {
    let mut params = DmpParams::default();
    let Some(msg) = msg else {
        return Ok(params);
    };
    if msg.n_basis != 0 {
        params.n_basis = msg.n_basis as usize;
    }
    if let Some(alpha_z) = msg.alpha_z {
        params.alpha_z = alpha_z;
        // beta_z follows alpha_z (critical damping) unless given too.
        params.beta_z = alpha_z / 4.0;
    }
    if let Some(beta_z) = msg.beta_z {
        params.beta_z = beta_z;
    }
    if let Some(alpha_x) = msg.alpha_x {
        params.alpha_x = alpha_x;
    }
    if let Some(min_amplitude) = msg.min_amplitude {
        params.min_amplitude = min_amplitude;
    }
    params.validate()?;
    Ok(params)
}

/// Every field set.
pub fn dmp_params_to_proto(params: &DmpParams) -> pb::DmpParams {
    pb::DmpParams {
        n_basis: params.n_basis.min(u32::MAX as usize) as u32,
        alpha_z: Some(params.alpha_z),
        beta_z: Some(params.beta_z),
        alpha_x: Some(params.alpha_x),
        min_amplitude: Some(params.min_amplitude),
    }
}

/// Flattened [x0, y0, z0, x1, ...] points.
fn points(field: &str, values: &[f64]) -> Result<Vec<Point3<f64>>> {
    if !values.len().is_multiple_of(3) {
        return Err(Error::invalid(
            field,
            format!(
                "must hold [x, y, z] triples, got {} values (not a multiple of 3)",
                values.len()
            ),
        ));
    }
    all_finite(field, values)?;
    Ok(values
        .chunks_exact(3)
        .map(|p| Point3::new(p[0], p[1], p[2]))
        .collect())
}

fn flatten<'a>(vectors: impl Iterator<Item = &'a Vector3<f64>>) -> Vec<f64> {
    vectors.flat_map(|v| [v.x, v.y, v.z]).collect()
}

/// One demonstration, named `demonstrations[index]`; the core checks times and counts.
pub fn demonstration_from_proto(index: usize, msg: &pb::Demonstration) -> Result<Demonstration> {
    let prefix = format!("demonstrations[{index}]");
    let positions = points(&format!("{prefix}.positions"), &msg.positions)?;
    if positions.len() != msg.times.len() {
        return Err(Error::invalid(
            format!("{prefix}.positions"),
            format!(
                "must hold 3 values per time: {} times, {} values",
                msg.times.len(),
                msg.positions.len()
            ),
        ));
    }
    Ok(Demonstration::new(msg.times.clone(), positions))
}

/// A movement, named under `field`.
pub fn movement_from_proto(field: &str, msg: &pb::Movement) -> Result<Movement> {
    let start = vector3((field, "start"), &msg.start)?;
    let goal = vector3((field, "goal"), &msg.goal)?;
    let tau = finite((field, "tau"), msg.tau)?;
    if tau <= 0.0 {
        return Err(Error::invalid(
            format!("{field}.tau"),
            format!("must be positive, got {tau:?}"),
        ));
    }
    Ok(Movement::new(Point3::from(start), Point3::from(goal), tau))
}

fn movement_to_proto(movement: &Movement) -> pb::Movement {
    pb::Movement {
        start: movement.start.coords.as_slice().to_vec(),
        goal: movement.goal.coords.as_slice().to_vec(),
        tau: movement.tau,
    }
}

/// The DMP a client sent back (`dmp.*`).
pub fn dmp_from_proto(msg: Option<&pb::Dmp>) -> Result<Dmp> {
    let msg = msg.ok_or_else(|| Error::invalid("dmp", "is required: the DMP FitDmp returned"))?;
    let params = dmp_params_from_proto(msg.params.as_ref()).map_err(|e| e.within("dmp"))?;
    let weights = msg.weights.clone().unwrap_or_default();
    let demonstration = movement_from_proto(
        "dmp.demonstration",
        msg.demonstration.as_ref().ok_or_else(|| {
            Error::invalid(
                "dmp.demonstration",
                "is required: the demonstrated movement",
            )
        })?,
    )?;
    Dmp::from_weights(&params, [weights.x, weights.y, weights.z], demonstration)
        .map_err(|e| e.within("dmp"))
}

/// A fitted DMP, for the client to keep.
pub fn dmp_to_proto(dmp: &Dmp) -> pb::Dmp {
    let [x, y, z] = dmp.weights().clone();
    pb::Dmp {
        params: Some(dmp_params_to_proto(dmp.params())),
        weights: Some(pb::DmpWeights { x, y, z }),
        demonstration: Some(movement_to_proto(dmp.demonstration())),
        centers: dmp.centers().to_vec(),
        widths: dmp.widths().to_vec(),
    }
}

/// The coupling term; no kind set is none. Unset gains take the core's defaults.
pub fn coupling_from_proto(msg: Option<&pb::Coupling>) -> Result<Coupling> {
    use pb::coupling::Kind;
    let coupling = match msg.and_then(|c| c.kind.as_ref()) {
        None => Coupling::None,
        Some(Kind::DynamicPotential(p)) => {
            let (lambda, beta) = match Coupling::dynamic_potential() {
                Coupling::DynamicPotential { lambda, beta } => (lambda, beta),
                _ => (0.0, 1.0),
            };
            Coupling::DynamicPotential {
                lambda: p.lambda.unwrap_or(lambda),
                beta: p.beta.unwrap_or(beta),
            }
        }
        Some(Kind::SteeringAngle(p)) => {
            let (gamma, beta) = match Coupling::steering_angle() {
                Coupling::SteeringAngle { gamma, beta } => (gamma, beta),
                _ => (0.0, 0.0),
            };
            Coupling::SteeringAngle {
                gamma: p.gamma.unwrap_or(gamma),
                beta: p.beta.unwrap_or(beta),
            }
        }
    };
    coupling.validate()?;
    Ok(coupling)
}

/// The generated path.
/// The encoded size of the `RolloutDmpResponse` of `samples` samples, bytes: five packed
/// `repeated double` fields (`times` and `phase` one value per sample, the three others three),
/// each a one-byte tag, the varint of its length and 8 bytes per value. Known before the
/// rollout runs, so a rollout whose answer could not be sent is refused before it starts.
pub fn rollout_encoded_len(samples: usize) -> usize {
    let field = |values: usize| {
        let bytes = values.saturating_mul(8);
        if bytes == 0 {
            0
        } else {
            1 + prost::encoding::encoded_len_varint(bytes as u64) + bytes
        }
    };
    let scalar = field(samples);
    let vector = field(samples.saturating_mul(3));
    (2 * scalar).saturating_add(3 * vector)
}

pub fn rollout_to_proto(rollout: Rollout) -> pb::RolloutDmpResponse {
    pb::RolloutDmpResponse {
        positions: flatten(rollout.positions.iter().map(|p| &p.coords)),
        velocities: flatten(rollout.velocities.iter()),
        accelerations: flatten(rollout.accelerations.iter()),
        times: rollout.times,
        phase: rollout.phase,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rollout_size_is_known_before_the_rollout() {
        for samples in [0, 1, 2, 15, 16, 1000, 47_000] {
            let response = pb::RolloutDmpResponse {
                times: vec![0.5; samples],
                positions: vec![0.5; 3 * samples],
                velocities: vec![0.5; 3 * samples],
                accelerations: vec![0.5; 3 * samples],
                phase: vec![0.5; samples],
            };
            assert_eq!(
                rollout_encoded_len(samples),
                prost::Message::encoded_len(&response),
                "{samples}"
            );
        }
    }

    #[test]
    fn vector_of_wrong_length_names_the_field() {
        let err = vector3("task.velocity.linear", &[1.0, 2.0]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "task.velocity.linear: must have 3 values [x, y, z], got 2"
        );
    }

    #[test]
    fn non_finite_element_is_named_by_index() {
        let err = vector3("v", &[1.0, f64::NAN, 2.0]).unwrap_err();
        assert_eq!(err.field().unwrap(), "v[1]");
    }

    /// The branch-free test takes what `is_finite` takes, at the edges: the largest values,
    /// signed zeros and subnormals pass; an infinity of either sign or a NaN anywhere fails.
    #[test]
    fn the_finite_test_agrees_with_is_finite() {
        let values = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE / 2.0,
            1.0,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for &a in &values {
            for &b in &values {
                for &c in &values {
                    let expected = [a, b, c].iter().all(|v| v.is_finite());
                    assert_eq!(all_finite_sum([a, b, c]), expected, "{a} {b} {c}");
                    assert_eq!(all_finite_sum([c, 1.0, a, b]), expected, "{c} 1 {a} {b}");
                }
            }
        }
    }

    #[test]
    fn quaternion_is_normalised_and_ordered_xyzw() {
        let pose = pose_from_proto(
            "obstacles[1]",
            Some(&pb::Pose {
                position: vec![1.0, 2.0, 3.0],
                orientation: vec![0.0, 0.0, 2.0, 0.0],
            }),
        )
        .unwrap();
        // [0, 0, 1, 0] in xyzw is a half turn about z.
        let x = pose.rotation * Vector3::x();
        assert!((x - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(pose.translation.vector, Vector3::new(1.0, 2.0, 3.0));
    }

    /// A quaternion whose squared norm is exactly 1 is kept as it came: dividing it by its norm
    /// (exactly 1) would give the same bits, which this checks on many such quaternions.
    #[test]
    fn a_unit_quaternion_is_kept_bit_for_bit() {
        let mut kept = 0;
        for i in 0..2000 {
            let (a, b) = (f64::from(i) * 0.37, f64::from(i) * 0.11);
            let values = [
                (a / 2.0).sin() * b.cos(),
                (a / 2.0).sin() * b.sin(),
                0.0,
                (a / 2.0).cos(),
            ];
            let q = Quaternion::new(values[3], values[0], values[1], values[2]);
            if q.norm_squared() != 1.0 {
                continue;
            }
            kept += 1;
            let divided = q / q.norm();
            let pose = pose_from_proto(
                "obstacles[0]",
                Some(&pb::Pose {
                    position: vec![],
                    orientation: values.to_vec(),
                }),
            )
            .unwrap();
            let coords = pose.rotation.coords;
            assert_eq!(coords.map(f64::to_bits), divided.coords.map(f64::to_bits));
            assert_eq!(coords.map(f64::to_bits), q.coords.map(f64::to_bits));
        }
        assert!(kept > 500, "{kept} of 2000 had a squared norm of exactly 1");
    }

    #[test]
    fn zero_quaternion_is_refused() {
        let err = pose_from_proto(
            "obstacles[0]",
            Some(&pb::Pose {
                position: vec![],
                orientation: vec![0.0; 4],
            }),
        )
        .unwrap_err();
        assert_eq!(err.field().unwrap(), "obstacles[0].pose.orientation");
    }

    #[test]
    fn params_overrides_apply_and_unset_fields_keep_defaults() {
        let defaults = Params::default();
        let msg = pb::Params {
            influence_distance: Some(0.3),
            ..Default::default()
        };
        let params = params_from_proto(Some(&msg), &defaults).unwrap();
        assert_eq!(params.influence_distance, 0.3);
        assert_eq!(params.max_damping, defaults.max_damping);
        assert_eq!(params.mode, defaults.mode);
    }

    #[test]
    fn params_round_trip_through_the_description() {
        let defaults = Params::default();
        let msg = params_to_proto(&defaults);
        assert_eq!(params_from_proto(Some(&msg), &defaults).unwrap(), defaults);
    }
}
