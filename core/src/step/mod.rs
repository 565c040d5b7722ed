//! The one control step every front calls: joint state, obstacles and task in; joint
//! velocities of eq. 26 and diagnostics out. The exact mathematics, with every constant, is
//! `docs/step.md`; the section numbers below are its sections.

mod fields;
mod limits;
mod pinv;
mod solve;

use nalgebra::{Matrix3xX, Point3, Vector3};

use crate::error::{ensure_non_negative, ensure_positive, Error, Result};
use crate::kinematics::KinematicsData;
use crate::model::RobotModel;
use crate::obstacle::Obstacle;
use crate::proximity::{link_obstacle_proximity, Proximity};

pub use fields::FADE_FRACTION;
pub use limits::LIMIT_PUSH_SPEED;

/// Less than this fraction of the solve's motion surviving the limits makes the step `Stuck`.
pub const STUCK_RATIO: f64 = 0.01;
/// A solve's result below this norm (rad/s) counts as no motion asked.
pub const STUCK_FLOOR: f64 = 1e-9;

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
    /// `eta` of eq. 20: strength of the link repulsive potential, m^4/s. Default 2e-5:
    /// the repulsion ramps from 1 cm/s at 0.1 m to its bound at about 3 cm (with 1e-3 it sits
    /// at the bound over most of the influence distance and drives the arm into its joint
    /// limits; measured in the random scenarios of the Python experiments).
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
            link_gain: 2e-5,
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
    solve: solve::SolveScratch,
    jacobian: Matrix3xX<f64>,
    active: Vec<ActivePoint>,
}

impl StepData {
    /// Scratch sized for `model`.
    pub fn new(model: &RobotModel) -> Self {
        Self {
            kinematics: KinematicsData::new(model),
            proximities: Vec::new(),
            solve: solve::SolveScratch::default(),
            jacobian: Matrix3xX::zeros(model.dof()),
            active: Vec::new(),
        }
    }
}

impl Params {
    /// Checks every field, naming the first bad one as `params.<field>` (`docs/step.md`,
    /// section 0, gives the rule of each).
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self) -> Result<()> {
        if self.all_valid() {
            return Ok(());
        }
        // Something is bad: the checks below find and name the first bad field.
        ensure_positive("params.influence_distance", self.influence_distance)?;
        ensure_non_negative("params.link_gain", self.link_gain)?;
        ensure_non_negative("params.link_rate", self.link_rate)?;
        ensure_positive("params.max_repulsion_speed", self.max_repulsion_speed)?;
        ensure_non_negative("params.critical_distance", self.critical_distance)?;
        if self.critical_distance >= self.influence_distance {
            return Err(Error::invalid(
                "params.critical_distance",
                format!(
                    "must be below params.influence_distance ({}), got {}",
                    self.influence_distance, self.critical_distance
                ),
            ));
        }
        ensure_non_negative("params.attractive_gain", self.attractive_gain)?;
        ensure_non_negative(
            "params.end_effector_repulsive_gain",
            self.end_effector_repulsive_gain,
        )?;
        ensure_positive("params.max_end_effector_speed", self.max_end_effector_speed)?;
        ensure_positive("params.damping", self.damping)?;
        ensure_positive(
            "params.singular_value_threshold",
            self.singular_value_threshold,
        )?;
        ensure_positive(
            "params.velocity_limit_fraction",
            self.velocity_limit_fraction,
        )?;
        if self.velocity_limit_fraction > 1.0 {
            return Err(Error::invalid(
                "params.velocity_limit_fraction",
                format!("must be at most 1, got {}", self.velocity_limit_fraction),
            ));
        }
        ensure_positive("params.position_limit_margin", self.position_limit_margin)
    }
}

impl Params {
    /// The rules of [`Params::validate`] as one test, without naming anything.
    fn all_valid(&self) -> bool {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        positive(self.influence_distance)
            && non_negative(self.link_gain)
            && non_negative(self.link_rate)
            && positive(self.max_repulsion_speed)
            && non_negative(self.critical_distance)
            && self.critical_distance < self.influence_distance
            && non_negative(self.attractive_gain)
            && non_negative(self.end_effector_repulsive_gain)
            && positive(self.max_end_effector_speed)
            && positive(self.damping)
            && positive(self.singular_value_threshold)
            && positive(self.velocity_limit_fraction)
            && self.velocity_limit_fraction <= 1.0
            && positive(self.position_limit_margin)
    }
}

impl Task {
    /// Checks that the task's vector is finite, naming `task.velocity` or `task.goal`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self) -> Result<()> {
        let (field, values) = match self {
            Task::Velocity(v) => ("task.velocity", [v.x, v.y, v.z]),
            Task::Goal(g) => ("task.goal", [g.x, g.y, g.z]),
        };
        for (axis, value) in ["x", "y", "z"].iter().zip(values) {
            if !value.is_finite() {
                return Err(Error::invalid(
                    field,
                    format!("{axis} must be finite, got {value}"),
                ));
            }
        }
        Ok(())
    }
}

impl StepInput<'_> {
    /// Checks the whole input against `model` in the order of `docs/step.md`, section 1:
    /// parameters, `q`, task, obstacles.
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
        Ok(())
    }
}

/// One control step (the pipeline of the design; eq. 5-10, 20-26; `docs/step.md`).
///
/// # Behavior
/// With no obstacle within the influence distance the end effector follows the task alone
/// (`Tracking`); otherwise every active point is pushed away in the null space of the task
/// (`Avoiding`, eq. 26), or, once one is closer than the critical distance, ahead of the task
/// (`TaskSuspended`). Joint limits then slow and scale the command. A step that cannot move,
/// or whose arithmetic went non-finite, is `Stuck` and returns the best safe command (zero in
/// the latter case). Nothing is carried over to the next step.
///
/// # Errors
/// [`crate::Error`] naming the bad field of `input` (`q`, `q[i]`, `task.velocity`,
/// `task.goal`, `obstacles[i]...`, `params.<field>`).
pub fn step(model: &RobotModel, data: &mut StepData, input: &StepInput) -> Result<StepOutput> {
    input.validate(model)?;
    let params = input.params;
    let n = model.dof();
    let p0 = params.influence_distance;

    // Section 2: kinematics and proximity.
    model.forward_kinematics(input.q, &mut data.kinematics)?;
    link_obstacle_proximity(
        model,
        &data.kinematics,
        input.obstacles,
        p0,
        &mut data.proximities,
    );
    let min_distance =
        data.proximities
            .iter()
            .copied()
            .reduce(|best, p| if p.distance < best.distance { p } else { best });

    // Section 3: the end-effector velocity.
    let x_e = data.kinematics.end_effector_position();
    let xdot_e = match input.task {
        Task::Velocity(v) => v,
        Task::Goal(goal) => fields::goal_velocity(&x_e, &goal, input.obstacles, params),
    };

    // Section 4: active points (links that can move), their speeds, weights and rows.
    data.active.clear();
    let movable = data.proximities.iter().filter(|p| p.link >= 1);
    match params.mode {
        AvoidanceMode::AllLinks => data
            .active
            .extend(movable.map(|p| active_point(p, input, params))),
        AvoidanceMode::ClosestPoint => {
            let closest =
                movable
                    .copied()
                    .reduce(|best, p| if p.distance < best.distance { p } else { best });
            data.active
                .extend(closest.map(|p| active_point(&p, input, params)));
        }
    }
    let rows_per_point = match params.mode {
        AvoidanceMode::AllLinks => 1,
        AvoidanceMode::ClosestPoint => 3,
    };
    let s = &mut data.solve;
    end_effector_jacobian(model, &data.kinematics, &mut data.jacobian, &mut s.je);
    s.a.reset(rows_per_point * data.active.len(), n);
    s.b.clear();
    for (k, point) in data.active.iter().enumerate() {
        let proximity = &point.proximity;
        let w = point.weight;
        let link = proximity.link;
        let x0 = &proximity.point_on_link;
        let direct = link < model.links.len()
            && data.kinematics.joint_axes.len() == n
            && x0.iter().all(|v| v.is_finite());
        if !direct {
            // Only reached with a bad point: the checked Jacobian names what is wrong.
            model.linear_jacobian(&data.kinematics, link, x0, &mut data.jacobian)?;
        }
        // The rows are built column by column of the linear Jacobian (zero for the joints
        // that do not move the link; `a` is all zeros already).
        if rows_per_point == 1 {
            let normal = proximity.normal.into_inner();
            for j in 0..link.min(n) {
                let column = model.linear_jacobian_column(&data.kinematics, j, x0);
                s.a.set(k, j, w * normal.dot(&column));
            }
            s.b.push(w * point.desired_velocity.dot(&normal));
        } else {
            for j in 0..link.min(n) {
                let column = model.linear_jacobian_column(&data.kinematics, j, x0);
                for r in 0..3 {
                    s.a.set(3 * k + r, j, w * column[r]);
                }
            }
            for r in 0..3 {
                s.b.push(w * point.desired_velocity[r]);
            }
        }
    }
    let critical = data
        .active
        .iter()
        .any(|p| p.proximity.distance < params.critical_distance);

    // Sections 6-7: the limit push, the solve.
    s.e_lim.clear();
    s.e_lim.resize(n, 0.0);
    limits::position_limit_push(model, input.q, params.position_limit_margin, &mut s.e_lim);
    let damping = solve::solve(
        s,
        &[xdot_e.x, xdot_e.y, xdot_e.z],
        critical,
        params.damping,
        params.singular_value_threshold,
    );
    let mut qdot = s.qdot.clone();
    let raw_norm = norm(&qdot);

    // Sections 7-8: limits.
    let position_limited =
        limits::slow_near_position_limits(model, input.q, params.position_limit_margin, &mut qdot);
    let velocity_scale =
        limits::scale_to_velocity_limits(model, params.velocity_limit_fraction, &mut qdot);

    // Section 9: residual and status.
    let mut task_residual = (0..3)
        .map(|i| (pinv::dot(s.je.row(i), &qdot) - xdot_e[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    let finite = qdot.iter().all(|v| v.is_finite())
        && task_residual.is_finite()
        && velocity_scale.is_finite()
        && damping.task.is_finite()
        && damping.avoidance.is_finite()
        && data
            .active
            .iter()
            .all(|p| p.desired_velocity.iter().all(|v| v.is_finite()));
    let mut velocity_scale = velocity_scale;
    let status = if !finite {
        qdot.iter_mut().for_each(|v| *v = 0.0);
        velocity_scale = 1.0;
        for point in data.active.iter_mut() {
            if !point.desired_velocity.iter().all(|v| v.is_finite()) {
                point.desired_velocity = Vector3::zeros();
            }
        }
        let speed = xdot_e.norm();
        task_residual = if speed.is_finite() { speed } else { 0.0 };
        Status::Stuck
    } else if raw_norm > STUCK_FLOOR && norm(&qdot) < STUCK_RATIO * raw_norm {
        Status::Stuck
    } else if critical {
        Status::TaskSuspended
    } else if !data.active.is_empty() {
        Status::Avoiding
    } else {
        Status::Tracking
    };
    let finite_or_zero = |v: f64| if v.is_finite() { v } else { 0.0 };
    Ok(StepOutput {
        qdot,
        status,
        min_distance,
        active_points: data.active.clone(),
        end_effector_velocity: if xdot_e.iter().all(|v| v.is_finite()) {
            xdot_e
        } else {
            Vector3::zeros()
        },
        task_residual,
        velocity_scale,
        position_limited,
        task_damping: finite_or_zero(damping.task),
        avoidance_damping: finite_or_zero(damping.avoidance),
    })
}

/// Section 3.3 and 4: `xdot_0 = s n` and the fade-in weight of one pair.
fn active_point(proximity: &Proximity, input: &StepInput, params: &Params) -> ActivePoint {
    let normal = proximity.normal.into_inner();
    let speed = fields::link_repulsion_speed(
        proximity.distance,
        &normal,
        &input.obstacles[proximity.obstacle].velocity,
        params,
    );
    ActivePoint {
        proximity: *proximity,
        desired_velocity: speed * normal,
        weight: fields::fade_weight(proximity.distance, params.influence_distance),
    }
}

/// `J_e` (3 × n) into `out`, as [`RobotModel::end_effector_jacobian`] gives it, built
/// straight into the solve's matrix; `scratch` only serves the checked fallback.
fn end_effector_jacobian(
    model: &RobotModel,
    kinematics: &KinematicsData,
    scratch: &mut Matrix3xX<f64>,
    out: &mut pinv::Mat,
) {
    let n = model.dof();
    let link = model.end_effector.link;
    let point = kinematics.end_effector_position();
    out.reset(3, n);
    let direct = link < model.links.len()
        && kinematics.joint_axes.len() == n
        && point.iter().all(|v| v.is_finite());
    if !direct {
        model.end_effector_jacobian(kinematics, scratch);
        for r in 0..3 {
            for c in 0..scratch.ncols().min(n) {
                out.set(r, c, scratch[(r, c)]);
            }
        }
        return;
    }
    for j in 0..link.min(n) {
        let column = model.linear_jacobian_column(kinematics, j, &point);
        for r in 0..3 {
            out.set(r, j, column[r]);
        }
    }
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
