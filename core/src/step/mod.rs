//! The one control step every front calls: joint state, obstacles and task in; joint
//! velocities of eq. 26 and diagnostics out. See `../shared/design.md` for the pipeline.

use nalgebra::{Point3, Vector3};

use crate::error::Result;
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::Obstacle;
use crate::proximity::Proximity;

/// What the end effector should do this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Task {
    /// `xdot_e`: the desired end-effector linear velocity in m/s, world frame.
    Velocity(Vector3<f64>),
    /// Go to this world position (m): attraction (eq. 5-7) plus end-effector repulsion from
    /// every obstacle (eq. 8-10) give `xdot_e`.
    Goal(Point3<f64>),
}

/// Which points of the arm are pushed away from obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AvoidanceMode {
    /// Every link's closest pair within the influence distance, stacked, each faded in
    /// smoothly as it enters the influence distance.
    #[default]
    AllLinks,
    /// Only the single closest point of the whole arm, as in the report.
    ClosestPoint,
}

/// Tuning of one step. Every field has a documented default ([`Params::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// `p0`, m: obstacles farther than this from a link do not act on it. Default 0.2 (the
    /// report's setting).
    pub influence_distance: f64,
    /// `eta` of eq. 20: strength of the link repulsive potential. Default 0.01.
    pub link_gain: f64,
    /// `gamma_L` of eq. 21: rate that turns the potential gradient into a velocity. Default 1.0.
    pub link_rate: f64,
    /// Largest repulsion speed of a link point, m/s: keeps eq. 22 bounded as `p -> 0`.
    /// Default 0.5.
    pub max_repulsion_speed: f64,
    /// Below this distance (m) the escape of that point outranks the end-effector task.
    /// Must be below `influence_distance`. Default 0.02.
    pub critical_distance: f64,
    /// `K_att` of eq. 5-7, 1/s: attraction towards a goal. Default 2.0.
    pub attractive_gain: f64,
    /// `K_obst` of eq. 9: end-effector repulsion from obstacles. Default 0.0005.
    pub end_effector_repulsive_gain: f64,
    /// Saturation of the end-effector speed produced from a goal, m/s. Default 0.3.
    pub max_end_effector_speed: f64,
    /// Largest damping `lambda` of the damped least-squares pseudo-inverses. Default 0.05.
    pub damping: f64,
    /// Smallest singular value below which damping sets in. Default 0.05.
    pub singular_value_threshold: f64,
    /// Which points are avoided.
    pub mode: AvoidanceMode,
    /// Fraction of each joint's velocity limit that may be used, in (0, 1]. Default 1.0.
    pub velocity_limit_fraction: f64,
    /// Distance to a joint position limit (rad or m) over which the joint is slowed down.
    /// Default 0.1.
    pub position_limit_margin: f64,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            influence_distance: 0.2,
            link_gain: 0.01,
            link_rate: 1.0,
            max_repulsion_speed: 0.5,
            critical_distance: 0.02,
            attractive_gain: 2.0,
            end_effector_repulsive_gain: 0.0005,
            max_end_effector_speed: 0.3,
            damping: 0.05,
            singular_value_threshold: 0.05,
            mode: AvoidanceMode::AllLinks,
            velocity_limit_fraction: 1.0,
            position_limit_margin: 0.1,
        }
    }
}

/// Everything one step needs.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// Joint positions, rad (m for prismatic joints), one per joint of the model.
    pub q: &'a [f64],
    /// The obstacles, world frame.
    pub obstacles: &'a [Obstacle],
    /// The end-effector task.
    pub task: Task,
    /// Tuning.
    pub params: &'a Params,
}

/// How the step went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// No obstacle within the influence distance: the task alone.
    Tracking,
    /// Avoidance active in the null space of the task.
    Avoiding,
    /// A point is closer than the critical distance: its escape outranked the task, and the
    /// task residual says how much tracking was given up.
    TaskSuspended,
    /// No safe motion was found; `qdot` is the best safe command (possibly zero).
    Stuck,
}

/// One point of the arm pushed away from an obstacle this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActivePoint {
    /// The closest pair it comes from.
    pub proximity: Proximity,
    /// `xdot_0`: the velocity the field asked of the point, m/s, world frame.
    pub desired_velocity: Vector3<f64>,
    /// Weight in (0, 1] with which it entered the solve (fades in near the influence distance).
    pub weight: f64,
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// Joint velocities, rad/s (m/s), within the velocity limits.
    pub qdot: Vec<f64>,
    /// How the step went.
    pub status: Status,
    /// The closest (link, obstacle) pair of the whole arm, if any obstacle is within the
    /// influence distance.
    pub min_distance: Option<Proximity>,
    /// The points that took part in the avoidance.
    pub active_points: Vec<ActivePoint>,
    /// `xdot_e` the step tracked (m/s): the task's velocity, or the one the goal fields produced.
    pub end_effector_velocity: Vector3<f64>,
    /// `|J_e qdot - xdot_e|`, m/s.
    pub task_residual: f64,
    /// The common factor in (0, 1] that brought the joint velocities within their limits.
    pub velocity_scale: f64,
    /// True when a joint was slowed near its position limit.
    pub position_limited: bool,
    /// Damping used in the end-effector pseudo-inverse.
    pub task_damping: f64,
    /// Damping used in the avoidance pseudo-inverse `(J_0 N)+`.
    pub avoidance_damping: f64,
}

/// Scratch data of the step, owned by the caller and reused across steps (no state is carried
/// from one step to the next).
#[derive(Debug, Clone)]
pub struct StepData {
    /// Forward kinematics of the current step.
    pub kinematics: KinematicsData,
    /// The closest pairs found this step.
    pub proximities: Vec<Proximity>,
}

impl StepData {
    /// Scratch sized for `model`.
    pub fn new(model: &RobotModel) -> Self {
        Self {
            kinematics: KinematicsData::new(model),
            proximities: Vec::new(),
        }
    }
}

impl Params {
    /// Checks every field, naming the first bad one as `params.<field>`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self) -> Result<()> {
        todo_validate(self)
    }
}

fn todo_validate(_params: &Params) -> Result<()> {
    Ok(())
}

/// One control step (the pipeline of the design; eq. 5-10, 20-26).
///
/// # Errors
/// [`crate::Error`] naming the bad field of `input`.
pub fn step(model: &RobotModel, data: &mut StepData, input: &StepInput) -> Result<StepOutput> {
    let _ = (model, data, input);
    Err(crate::Error::invalid("step", "not yet implemented"))
}
