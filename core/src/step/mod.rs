//! The one control step every front calls: joint state, obstacles and task in; joint
//! velocities of eq. 26 and diagnostics out. The exact mathematics, with every constant, is
//! `docs/step.md`; the section numbers below are its sections.

mod fields;
mod limits;
mod params;
mod pinv;
mod qp;
mod rows;
mod safety;
mod solve;
mod task;

use nalgebra::{Isometry3, Vector3};

use crate::error::{Error, Result};
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::Obstacle;
use crate::proximity::{corner_band, corner_proximities, link_obstacle_proximity, Proximity};

pub use fields::FADE_FRACTION;
pub use limits::LIMIT_PUSH_SPEED;
pub use params::{AvoidanceMode, Params};
pub use qp::{LeastDistanceQp, QpOutcome, FEASIBILITY_TOLERANCE};
pub use safety::{TASK_METRIC_ANGLE, TASK_METRIC_LENGTH, UNLIMITED_JOINT_SPEED, VIOLATION_WEIGHT};
pub use task::{Task, TaskRows, Twist, QUATERNION_NORM_TOLERANCE};

/// Less than this fraction of the solve's motion surviving the limits makes the step `Stuck`.
pub const STUCK_RATIO: f64 = 0.01;
/// A solve's result below this norm (rad/s) counts as no motion asked.
pub const STUCK_FLOOR: f64 = 1e-9;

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
    /// `worldMbase`: the robot's root (its base link) in the world frame, in which the
    /// obstacles, the task and every output are then given. `None`: the world frame is the
    /// root's.
    pub base_pose: Option<Isometry3<f64>>,
    /// This step's joint velocity limits, rad/s (m/s), each finite and > 0: empty for the
    /// description's, one value for every joint, or one per joint. A joint moves within
    /// `f_v min(description's limit, this)` (`docs/step.md`, section 7.1).
    pub joint_velocity_limits: &'a [f64],
}

/// How the step went (the first rule of `docs/step.md`, section 9 that holds).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// No obstacle within the influence distance: the task alone.
    Tracking,
    /// Avoidance active in the null space of the task.
    Avoiding,
    /// A link is within the hand-over band (closer than twice the critical distance): its
    /// escape outranks the task in part ([`StepOutput::escape_weight`] below 1) or wholly, and
    /// the task residual says how much tracking was given up.
    TaskSuspended,
    /// The limits took (nearly) all the motion, or the arithmetic went non-finite; `qdot` is
    /// the best safe command (possibly zero).
    Stuck,
    /// The velocity dampers and the joint bounds cannot all hold (a pair already inside the
    /// stopping distance, or limits that forbid the escape): `qdot` is the least-violating
    /// command and [`StepOutput::constraint_violation`] the violation left.
    Infeasible,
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
    pub status: StepStatus,
    /// The closest (link, obstacle) pair of the whole arm, if any obstacle is within the
    /// influence distance.
    pub min_distance: Option<Proximity>,
    /// The points that took part in the avoidance.
    pub active_points: Vec<ActivePoint>,
    /// `xdot_e` the step tracked (m/s): the task's velocity, or the one the goal fields produced
    /// (on the rows the task tracks; the others are the task's values, not tracked).
    pub end_effector_velocity: Vector3<f64>,
    /// `omega_e` the step tracked (rad/s): the twist's angular part, or the angular attraction
    /// to a goal orientation; zero for the linear tasks.
    pub end_effector_angular_velocity: Vector3<f64>,
    /// `|J_e qdot - xdot_e|` over the tracked rows (m/s and rad/s together).
    pub task_residual: f64,
    /// `worldMee`: the end-effector frame at `q`.
    pub end_effector_pose: Isometry3<f64>,
    /// `J qdot` with the final `qdot`: the end effector's twist (6-D, world frame's axes) that
    /// the command produces.
    pub end_effector_twist: Twist,
    /// The common factor in (0, 1] applied to the whole command to meet the joint limits
    /// (1 when the safety layer projected it instead).
    pub velocity_scale: f64,
    /// True when a joint was slowed near its position limit.
    pub position_limited: bool,
    /// Damping used in the end-effector pseudo-inverse.
    pub task_damping: f64,
    /// Damping used in the avoidance pseudo-inverse `(J_0 N)+` (or, in the priority swap,
    /// the largest damping of the escape stack).
    pub avoidance_damping: f64,
    /// `beta` in [0, 1]: the share of the priority swap in the command (0: eq. 26 alone).
    pub escape_weight: f64,
    /// True when the safety layer changed the eq. 26 command.
    pub safety_active: bool,
    /// The largest velocity-damper violation left, m/s: 0 unless the status is `Infeasible`.
    pub constraint_violation: f64,
}

/// Scratch data of the step, owned by the caller and reused across steps (no state is carried
/// from one step to the next).
#[derive(Debug, Clone)]
pub struct StepData {
    /// Forward kinematics of the current step.
    pub kinematics: KinematicsData,
    /// The closest pairs found this step.
    pub proximities: Vec<Proximity>,
    pairs: rows::Pairs,
    /// The tracked rows of `[xdot_e; omega_e]`.
    task_target: Vec<f64>,
    /// The velocity limits in force, one per joint.
    velocity_limits: Vec<f64>,
    /// The obstacles in the root frame, when the input has a base pose.
    root_obstacles: Vec<Obstacle>,
    corners: Vec<Proximity>,
    dampers: rows::Dampers,
    solve: solve::SolveScratch,
    safety: safety::SafetyScratch,
}

impl StepData {
    /// Scratch sized for `model`.
    pub fn new(model: &RobotModel) -> Self {
        Self {
            kinematics: KinematicsData::new(model),
            proximities: Vec::new(),
            pairs: rows::Pairs::default(),
            task_target: Vec::new(),
            velocity_limits: Vec::new(),
            root_obstacles: Vec::new(),
            corners: Vec::new(),
            dampers: rows::Dampers::default(),
            solve: solve::SolveScratch::default(),
            safety: safety::SafetyScratch::default(),
        }
    }
}

impl StepInput<'_> {
    /// Checks the whole input against `model` in the order of `docs/step.md`, section 1:
    /// parameters, `q`, task, obstacles, base pose, joint velocity limits.
    ///
    /// # Errors
    /// [`crate::Error`] naming the first bad field.
    pub fn validate(&self, model: &RobotModel) -> Result<()> {
        self.params.validate()?;
        model.check_joint_positions(self.q)?;
        self.task.validate()?;
        for (i, obstacle) in self.obstacles.iter().enumerate() {
            obstacle.validate(i)?;
        }
        if let Some(base) = &self.base_pose {
            task::validate_pose("base_pose", base)?;
        }
        let limits = self.joint_velocity_limits;
        if limits.len() > 1 && limits.len() != model.dof() {
            return Err(Error::WrongLength {
                field: "joint_velocity_limits".into(),
                expected: model.dof(),
                got: limits.len(),
            });
        }
        for (i, &v) in limits.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    crate::error::FieldPath::new("joint_velocity_limits").index(i),
                    format!("must be finite and positive, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// One control step (the pipeline of the design; eq. 5-10, 20-26; `docs/step.md`).
///
/// # Behavior
/// With no obstacle within the influence distance the end effector follows the task alone
/// (`Tracking`); otherwise every active point is pushed away in the null space of the task
/// (`Avoiding`, eq. 26), and as a link comes within twice the critical distance its escape
/// takes over from the task, wholly once it is closer than the critical distance
/// (`TaskSuspended`). The safety layer then makes the smallest change that keeps every pair
/// within its velocity damper and every joint within its bounds (`Infeasible` when they
/// cannot all hold). A step that cannot move, or whose arithmetic went non-finite, is `Stuck`
/// and returns the best safe command (zero in the latter case). Nothing is carried over to
/// the next step.
///
/// # Errors
/// [`crate::Error`] naming the bad field of `input` (`q`, `q[i]`, `task.velocity`,
/// `task.goal`, `obstacles[i]...`, `params.<field>`).
pub fn step(model: &RobotModel, data: &mut StepData, input: &StepInput) -> Result<StepOutput> {
    let mut out = StepOutput::default();
    step_into(model, data, input, &mut out)?;
    Ok(out)
}

/// [`step`], its answer written into `out`, whose vectors (`qdot`, `active_points`) keep their
/// memory from one step to the next: a caller at a control rate that keeps one `StepOutput`
/// (as it keeps its [`StepData`]) allocates nothing per step. The answer is the same as
/// [`step`]'s, bit for bit; nothing of what `out` held before enters it.
///
/// # Errors
/// As [`step`]; `out` is then left as it was (the input is checked before anything is written).
pub fn step_into(
    model: &RobotModel,
    data: &mut StepData,
    input: &StepInput,
    out: &mut StepOutput,
) -> Result<()> {
    input.validate(model)?;
    let Some(base) = input.base_pose else {
        step_in_root_frame(model, data, input, out);
        return Ok(());
    };
    // Section 2: the obstacles and the task into the root frame, the answer back out. Working
    // in the root frame makes the answer independent of where the robot stands (the distance
    // queries iterate to a tolerance, so the same scene in two frames differs beyond rounding).
    let root_m_world = base.inverse();
    let mut obstacles = std::mem::take(&mut data.root_obstacles);
    obstacles.clear();
    obstacles.extend(input.obstacles.iter().map(|o| Obstacle {
        shape: o.shape.clone(),
        pose: root_m_world * o.pose,
        velocity: root_m_world.rotation * o.velocity,
    }));
    let local = StepInput {
        obstacles: &obstacles,
        task: input.task.transformed(&root_m_world),
        base_pose: None,
        ..*input
    };
    step_in_root_frame(model, data, &local, out);
    data.root_obstacles = obstacles;
    out.transform(&base);
    Ok(())
}

/// The step of a valid input whose obstacles and task are in the root frame, into `out`.
fn step_in_root_frame(
    model: &RobotModel,
    data: &mut StepData,
    input: &StepInput,
    out: &mut StepOutput,
) {
    let params = input.params;

    // Section 2: kinematics and proximity (`q` was checked with the whole input).
    model.forward_kinematics_of_valid_q(input.q, &mut data.kinematics);
    link_obstacle_proximity(
        model,
        &data.kinematics,
        input.obstacles,
        params.influence_distance,
        &mut data.proximities,
    );
    // Section 3: the end-effector velocity.
    let task_rows = input.task.rows();
    let desired = task::desired_twist(
        &data.kinematics.end_effector_pose,
        &input.task,
        input.obstacles,
        params,
    );
    data.task_target.clear();
    data.task_target
        .extend(task_rows.indices().map(|i| desired.component(i)));
    let xdot = &data.task_target;
    // Section 4: the rows.
    let s = &mut data.solve;
    rows::end_effector_jacobian(model, &data.kinematics, &task_rows, &mut s.je);
    rows::movable_pairs(
        model,
        &data.kinematics,
        &data.proximities,
        input,
        &mut data.pairs,
    );
    // Built straight into the output's kept vector (no copy; no allocation once it has grown).
    let mut active_points = std::mem::take(&mut out.active_points);
    active_points.clear();
    active_points.reserve(data.pairs.proximity.len());
    rows::avoidance_rows(
        model,
        &data.kinematics,
        &data.proximities,
        &data.pairs,
        params,
        &mut active_points,
        s,
    );
    // Sections 6-7: the limit push, eq. 26, and the priority swap blended in.
    s.e_lim.clear();
    s.e_lim.resize(model.dof(), 0.0);
    limits::position_limit_push(model, input.q, params.position_limit_margin, &mut s.e_lim);
    let escape_weight = rows::escape_rows(
        &data.proximities,
        &data.pairs,
        params.critical_distance,
        &mut s.escape,
        &mut s.escape_target,
    );
    // At beta = 1 the blend keeps nothing of eq. 26: it is not computed.
    let mut damping = if escape_weight < 1.0 {
        solve::solve(s, xdot, params.max_damping, params.singular_value_threshold)
    } else {
        s.qdot.clear();
        s.qdot.resize(model.dof(), 0.0);
        solve::Damping {
            task: 0.0,
            avoidance: 0.0,
        }
    };
    let mut qdot = std::mem::take(&mut out.qdot);
    qdot.clone_from(&s.qdot);
    if escape_weight > 0.0 {
        damping = solve::escape_first(s, xdot, params.max_damping, params.singular_value_threshold);
        for (q, &e) in qdot.iter_mut().zip(&s.qdot_escape) {
            *q = (1.0 - escape_weight) * *q + escape_weight * e;
        }
    }
    let raw_norm = norm(&qdot);

    // Sections 7-8: the limits, or the safety layer with the limits as its bounds.
    limits::joint_speed_limits(
        model,
        params.velocity_limit_fraction,
        input.joint_velocity_limits,
        &mut data.velocity_limits,
    );
    let limited = if params.safety_layer {
        corner_proximities(
            model,
            &data.kinematics,
            input.obstacles,
            &data.proximities,
            corner_band(params.critical_distance),
            &mut data.corners,
        );
        rows::dampers(
            model,
            &data.proximities,
            &data.pairs,
            &data.corners,
            &mut data.dampers,
        );
        safety::enforce(
            model,
            input.q,
            &data.velocity_limits,
            input.obstacles,
            &data.dampers,
            &s.je,
            &task_rows,
            params,
            &mut data.safety,
            &mut qdot,
        )
    } else {
        let position_limited = limits::slow_near_position_limits(
            model,
            input.q,
            params.position_limit_margin,
            &mut qdot,
        );
        let scale = limits::scale_to_velocity_limits(&data.velocity_limits, &mut qdot);
        safety::Report {
            active: false,
            scale,
            position_limited,
            infeasible: false,
            violation: 0.0,
        }
    };

    // Section 9: diagnostics and status.
    *out = StepOutput {
        task_residual: task_residual(&s.je, &qdot, xdot),
        end_effector_pose: data.kinematics.end_effector_pose,
        end_effector_twist: end_effector_twist(model, &data.kinematics, &qdot),
        qdot,
        status: StepStatus::Tracking,
        min_distance: closest(&data.proximities),
        active_points,
        end_effector_velocity: desired.linear,
        end_effector_angular_velocity: desired.angular,
        velocity_scale: limited.scale,
        position_limited: limited.position_limited,
        task_damping: damping.task,
        avoidance_damping: damping.avoidance,
        escape_weight,
        safety_active: limited.active,
        constraint_violation: limited.violation,
    };
    out.status = if !all_finite(out) {
        make_stuck_and_finite(out, xdot);
        StepStatus::Stuck
    } else if limited.infeasible {
        StepStatus::Infeasible
    } else if raw_norm > STUCK_FLOOR && norm(&out.qdot) < STUCK_RATIO * raw_norm {
        StepStatus::Stuck
    } else if escape_weight > 0.0 {
        StepStatus::TaskSuspended
    } else if !out.active_points.is_empty() {
        StepStatus::Avoiding
    } else {
        StepStatus::Tracking
    };
}

impl Default for StepOutput {
    /// An answer of no joints and no points, tracking: a place for [`step_into`] to write
    /// into (the answer of no step).
    fn default() -> Self {
        Self {
            qdot: Vec::new(),
            status: StepStatus::Tracking,
            min_distance: None,
            active_points: Vec::new(),
            end_effector_velocity: Vector3::zeros(),
            end_effector_angular_velocity: Vector3::zeros(),
            task_residual: 0.0,
            end_effector_pose: Isometry3::identity(),
            end_effector_twist: Twist::default(),
            velocity_scale: 1.0,
            position_limited: false,
            task_damping: 0.0,
            avoidance_damping: 0.0,
            escape_weight: 0.0,
            safety_active: false,
            constraint_violation: 0.0,
        }
    }
}

impl StepOutput {
    /// Every pose, point and vector of the answer taken from the root frame into the world
    /// frame where the root is at `world_m_root` (`qdot` and the scalars are frame-free).
    fn transform(&mut self, world_m_root: &Isometry3<f64>) {
        let r = world_m_root.rotation;
        let proximity = |p: &mut Proximity| {
            p.point_on_link = world_m_root * p.point_on_link;
            p.point_on_obstacle = world_m_root * p.point_on_obstacle;
            p.normal = r * p.normal;
        };
        if let Some(p) = self.min_distance.as_mut() {
            proximity(p);
        }
        for point in &mut self.active_points {
            proximity(&mut point.proximity);
            point.desired_velocity = r * point.desired_velocity;
        }
        self.end_effector_velocity = r * self.end_effector_velocity;
        self.end_effector_angular_velocity = r * self.end_effector_angular_velocity;
        self.end_effector_pose = world_m_root * self.end_effector_pose;
        self.end_effector_twist = Twist {
            linear: r * self.end_effector_twist.linear,
            angular: r * self.end_effector_twist.angular,
        };
    }
}

/// Section 2: the pair of smallest distance, the first one on ties.
fn closest(proximities: &[Proximity]) -> Option<Proximity> {
    // By reference, one copy at the end: a pair is 15 numbers.
    proximities
        .iter()
        .reduce(|best, p| if p.distance < best.distance { p } else { best })
        .copied()
}

/// `|J_e qdot - xdot_e|` over the tracked rows.
fn task_residual(je: &pinv::Mat, qdot: &[f64], xdot_e: &[f64]) -> f64 {
    (0..je.rows)
        .map(|i| (pinv::dot(je.row(i), qdot) - xdot_e[i]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// `J qdot` at the end-effector point (section 9), from the 6 × n Jacobian's columns.
fn end_effector_twist(model: &RobotModel, kinematics: &KinematicsData, qdot: &[f64]) -> Twist {
    let point = kinematics.end_effector_position();
    let mut twist = Twist::default();
    let columns = model.jacobian_columns(kinematics, &point);
    for (&v, column) in qdot
        .iter()
        .zip(columns)
        .take(model.end_effector.link.min(model.dof()))
    {
        twist.linear += Vector3::new(column[0], column[1], column[2]) * v;
        twist.angular += Vector3::new(column[3], column[4], column[5]) * v;
    }
    twist
}

/// Whether every number of `out` is finite (section 9, rule 1).
fn all_finite(out: &StepOutput) -> bool {
    out.qdot.iter().all(|v| v.is_finite())
        && out.task_residual.is_finite()
        && out.velocity_scale.is_finite()
        && out.task_damping.is_finite()
        && out.avoidance_damping.is_finite()
        && out.constraint_violation.is_finite()
        && out.end_effector_velocity.iter().all(|v| v.is_finite())
        && out
            .end_effector_angular_velocity
            .iter()
            .all(|v| v.is_finite())
        && out.end_effector_twist.linear.iter().all(|v| v.is_finite())
        && out.end_effector_twist.angular.iter().all(|v| v.is_finite())
        && out
            .active_points
            .iter()
            .all(|p| p.desired_velocity.iter().all(|v| v.is_finite()))
}

/// Section 9, rule 1: zero command, and every non-finite number replaced by its neutral value
/// (`xdot_e`: the tracked rows of the task's velocity).
fn make_stuck_and_finite(out: &mut StepOutput, xdot_e: &[f64]) {
    let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
    out.qdot.iter_mut().for_each(|v| *v = 0.0);
    out.velocity_scale = 1.0;
    for point in out.active_points.iter_mut() {
        if !point.desired_velocity.iter().all(|v| v.is_finite()) {
            point.desired_velocity = Vector3::zeros();
        }
    }
    out.task_residual = finite_or_zero(norm(xdot_e));
    if !out.end_effector_velocity.iter().all(|v| v.is_finite()) {
        out.end_effector_velocity = Vector3::zeros();
    }
    if !out
        .end_effector_angular_velocity
        .iter()
        .all(|v| v.is_finite())
    {
        out.end_effector_angular_velocity = Vector3::zeros();
    }
    out.end_effector_twist = Twist::default();
    out.task_damping = finite_or_zero(out.task_damping);
    out.avoidance_damping = finite_or_zero(out.avoidance_damping);
    out.constraint_violation = finite_or_zero(out.constraint_violation);
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
