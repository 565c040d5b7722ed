//! The end-effector task of one step (`docs/step.md`, section 3): what the end effector should
//! do, which of its six velocity rows are tracked, and the velocity `xdot_e` it asks for.

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};

use super::{fields, Params};
use crate::error::{Error, FieldPath, Names, Result};
use crate::obstacle::Obstacle;

/// A quaternion whose norm is further than this from 1 is refused (rather than silently
/// normalised: a typo in one component should not turn into another orientation).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// A velocity of the end-effector frame: the linear velocity of the end-effector point and the
/// angular velocity of the frame, both in the world frame's axes (pinocchio's
/// `LOCAL_WORLD_ALIGNED`; what PyBullet's `calculateJacobian` maps `qdot` to).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3<f64>,
    /// rad/s.
    pub angular: Vector3<f64>,
}

impl Twist {
    /// Component `i` of `[linear; angular]` (0-2 linear x, y, z; 3-5 angular x, y, z).
    pub fn component(&self, i: usize) -> f64 {
        if i < 3 {
            self.linear[i]
        } else {
            self.angular[i - 3]
        }
    }
}

/// Which rows of the end effector's 6-D velocity the step tracks, in the order linear x, y, z,
/// angular x, y, z. The rows left out are free for the avoidance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskRows {
    /// `mask[i]`: row `i` is tracked.
    pub mask: [bool; 6],
}

impl TaskRows {
    /// The three linear rows (the end-effector position; the report's task).
    pub const POSITION: TaskRows = TaskRows {
        mask: [true, true, true, false, false, false],
    };
    /// The three angular rows (the end-effector orientation).
    pub const ORIENTATION: TaskRows = TaskRows {
        mask: [false, false, false, true, true, true],
    };
    /// All six rows.
    pub const FULL: TaskRows = TaskRows { mask: [true; 6] };

    /// How many rows are tracked.
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&m| m).count()
    }

    /// The tracked rows' indices in 0..6, in order.
    pub fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        (0..6).filter(|&i| self.mask[i])
    }

    /// Checks that at least one row is tracked, naming `field` otherwise.
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self, field: impl Into<FieldPath>) -> Result<()> {
        self.check(|| field.into())
    }

    /// [`TaskRows::validate`] with the path made only on failure.
    pub(crate) fn check(&self, field: impl Names) -> Result<()> {
        if self.count() == 0 {
            Err(Error::invalid(
                field.path(),
                "must select at least one of the six rows",
            ))
        } else {
            Ok(())
        }
    }
}

impl Default for TaskRows {
    fn default() -> Self {
        TaskRows::POSITION
    }
}

/// What the end effector should do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Task {
    /// `xdot_e`: the desired end-effector linear velocity in m/s, world frame (the position
    /// rows only).
    Velocity(Vector3<f64>),
    /// Go to this world position (m): attraction (eq. 5-7) plus end-effector repulsion from
    /// every obstacle (eq. 8-10) give `xdot_e` (the position rows only).
    Goal(Point3<f64>),
    /// Follow this twist of the end-effector frame (world frame's axes), on the selected rows.
    Twist {
        /// The desired velocity.
        twist: Twist,
        /// The rows tracked.
        rows: TaskRows,
    },
    /// Go to this world pose: the position as [`Task::Goal`], the orientation by a saturated
    /// angular attraction on the orientation error (`docs/step.md`, section 3.2), on the
    /// selected rows.
    Pose {
        /// The goal position of the end-effector point, m, world frame.
        position: Point3<f64>,
        /// The goal orientation of the end-effector frame in the world frame (`worldRee`);
        /// its norm must be within [`QUATERNION_NORM_TOLERANCE`] of 1 (it is normalised).
        orientation: UnitQuaternion<f64>,
        /// The rows tracked.
        rows: TaskRows,
    },
}

impl Task {
    /// The rows this task tracks.
    pub fn rows(&self) -> TaskRows {
        match self {
            Task::Velocity(_) | Task::Goal(_) => TaskRows::POSITION,
            Task::Twist { rows, .. } | Task::Pose { rows, .. } => *rows,
        }
    }

    /// The same task in another frame: `frame_m_world` maps world coordinates into it.
    pub fn transformed(&self, frame_m_world: &Isometry3<f64>) -> Task {
        let r = frame_m_world.rotation;
        match *self {
            Task::Velocity(v) => Task::Velocity(r * v),
            Task::Goal(g) => Task::Goal(frame_m_world * g),
            Task::Twist { twist, rows } => Task::Twist {
                twist: Twist {
                    linear: r * twist.linear,
                    angular: r * twist.angular,
                },
                rows,
            },
            Task::Pose {
                position,
                orientation,
                rows,
            } => Task::Pose {
                position: frame_m_world * position,
                orientation: r * orientation,
                rows,
            },
        }
    }

    /// Checks that the task's numbers are finite, the orientation a unit quaternion and at
    /// least one row selected, naming `task.velocity`, `task.goal`, `task.twist.linear`,
    /// `task.twist.angular`, `task.pose.position`, `task.pose.orientation` or `task.rows`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self) -> Result<()> {
        match self {
            Task::Velocity(v) => ensure_finite_xyz(|| task_field(&["velocity"]), v),
            Task::Goal(g) => ensure_finite_xyz(|| task_field(&["goal"]), &g.coords),
            Task::Twist { twist, rows } => {
                ensure_finite_xyz(|| task_field(&["twist", "linear"]), &twist.linear)?;
                ensure_finite_xyz(|| task_field(&["twist", "angular"]), &twist.angular)?;
                rows.check(|| task_field(&["rows"]))
            }
            Task::Pose {
                position,
                orientation,
                rows,
            } => {
                ensure_finite_xyz(|| task_field(&["pose", "position"]), &position.coords)?;
                validate_unit_quaternion(|| task_field(&["pose", "orientation"]), orientation)?;
                rows.check(|| task_field(&["rows"]))
            }
        }
    }
}

/// Checks that `pose` is finite and its rotation a unit quaternion, naming `field.position`
/// or `field.orientation`.
pub(crate) fn validate_pose(field: &str, pose: &Isometry3<f64>) -> Result<()> {
    let path = || FieldPath::new(field.to_owned());
    ensure_finite_xyz(|| path().field("position"), &pose.translation.vector)?;
    validate_unit_quaternion(|| path().field("orientation"), &pose.rotation)
}

/// `task.<names...>`.
fn task_field(names: &[&'static str]) -> FieldPath {
    names
        .iter()
        .fold(FieldPath::new("task"), |path, &name| path.field(name))
}

fn validate_unit_quaternion(field: impl Names, orientation: &UnitQuaternion<f64>) -> Result<()> {
    let q = orientation.quaternion();
    for (name, value) in ["x", "y", "z", "w"].iter().zip(q.coords.iter()) {
        if !value.is_finite() {
            return Err(Error::invalid(
                field.path(),
                format!("{name} must be finite, got {value}"),
            ));
        }
    }
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::invalid(
            field.path(),
            format!(
                "must be a unit quaternion (norm within {QUATERNION_NORM_TOLERANCE} of 1), \
                 got norm {norm}"
            ),
        ));
    }
    Ok(())
}

fn ensure_finite_xyz(field: impl Names, v: &Vector3<f64>) -> Result<()> {
    for (axis, value) in ["x", "y", "z"].iter().zip(v.iter()) {
        if !value.is_finite() {
            return Err(Error::invalid(
                field.path(),
                format!("{axis} must be finite, got {value}"),
            ));
        }
    }
    Ok(())
}

/// Section 3: the end-effector velocity the task asks for, `[xdot_e; omega_e]` (the rows left
/// out are computed too, and ignored by the solve).
pub(crate) fn desired_twist(
    end_effector: &Isometry3<f64>,
    task: &Task,
    obstacles: &[Obstacle],
    params: &Params,
) -> Twist {
    let position = Point3::from(end_effector.translation.vector);
    match *task {
        Task::Velocity(v) => Twist {
            linear: v,
            angular: Vector3::zeros(),
        },
        Task::Goal(goal) => Twist {
            linear: fields::goal_velocity(&position, &goal, obstacles, params),
            angular: Vector3::zeros(),
        },
        Task::Twist { twist, .. } => twist,
        Task::Pose {
            position: goal,
            orientation,
            ..
        } => Twist {
            linear: fields::goal_velocity(&position, &goal, obstacles, params),
            angular: fields::orientation_velocity(
                &end_effector.rotation,
                &UnitQuaternion::new_normalize(orientation.into_inner()),
                params,
            ),
        },
    }
}
