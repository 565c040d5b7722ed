//! The tuning of one step (`docs/step.md`, section 0): every field, its default and its rule.

use crate::error::{
    check_size, ensure_non_negative, ensure_positive, Error, FieldPath, Names, Result, SizeRule,
};

/// Which points of the arm are pushed away from obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AvoidanceMode {
    /// Every (link, obstacle) pair within the influence distance, stacked, each faded in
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
    /// `p_c`, m: below this distance the escape of a link outranks the end-effector task
    /// (blended in over the band `[p_c, 2 p_c]`). Must be below `influence_distance`.
    /// Default 0.02.
    pub critical_distance: f64,
    /// `K_att` of eq. 5-7, 1/s: attraction towards a goal. Default 2.0.
    pub attractive_gain: f64,
    /// `K_obst` of eq. 9: end-effector repulsion from obstacles. Default 0.0005.
    pub end_effector_repulsive_gain: f64,
    /// Saturation of the end-effector speed produced from a goal, m/s. Default 0.3.
    pub max_end_effector_speed: f64,
    /// `n_g`: the end-effector repulsion is scaled by `min(1, |x_e - g| / p0)^n_g` so that it
    /// vanishes at the goal (Ge & Cui's remedy for goals next to obstacles; `docs/step.md`,
    /// section 3.1). Default 2.0; 0 gives the report's field, which holds the end effector
    /// off a goal a few cm from an obstacle.
    pub goal_repulsion_exponent: f64,
    /// `K_ori`, 1/s: angular attraction towards a goal orientation (`docs/step.md`, section
    /// 3.2). Default 2.0 (the linear attraction's rate).
    pub orientation_gain: f64,
    /// Saturation of the end-effector angular speed produced from a goal orientation, rad/s.
    /// Default 1.0.
    pub max_end_effector_angular_speed: f64,
    /// Largest damping `lambda_max` of the damped least-squares pseudo-inverses. Default 0.05.
    /// (`damping` in the service's `Params`, the FMU and the Python client.)
    pub max_damping: f64,
    /// Smallest singular value below which damping sets in. Default 0.05.
    pub singular_value_threshold: f64,
    /// Which points are avoided.
    pub mode: AvoidanceMode,
    /// Fraction of each joint's velocity limit that may be used, in (0, 1]. Default 1.0.
    pub velocity_limit_fraction: f64,
    /// Distance to a joint position limit (rad or m) over which the joint is slowed down.
    /// Default 0.1.
    pub position_limit_margin: f64,
    /// The safety layer after the solve (`docs/step.md`, section 8): the smallest change of the
    /// eq. 26 command that keeps every pair within its velocity damper and every joint within
    /// its bounds. Default on; off gives the report's eq. 26 with the limits applied as a
    /// scale afterwards.
    pub safety_layer: bool,
    /// `xi`, m/s: the velocity damper's approach speed at the influence distance; a pair at
    /// distance `p` may approach at most at `xi (p - p_s) / (p0 - p_s)`. Default 2: at the
    /// task's default 0.3 m/s the damper bites only within about 3.4 cm, leaving eq. 26's own
    /// avoidance in charge farther out, and one step of `dt` shrinks `p - p_s` at most by the
    /// factor `1 - xi dt / (p0 - p_s)` (0.9 at 10 ms), so it never crosses `p_s` for
    /// `dt < (p0 - p_s) / xi` (97 ms) (`docs/step.md`, section 8).
    pub damper_gain: f64,
    /// `p_s`, m: the stopping distance of the velocity damper, below the critical distance;
    /// closer than this a pair must move apart. Default 0.005.
    pub stopping_distance: f64,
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
            goal_repulsion_exponent: 2.0,
            orientation_gain: 2.0,
            max_end_effector_angular_speed: 1.0,
            max_damping: 0.05,
            singular_value_threshold: 0.05,
            mode: AvoidanceMode::AllLinks,
            velocity_limit_fraction: 1.0,
            position_limit_margin: 0.1,
            safety_layer: true,
            damper_gain: 2.0,
            stopping_distance: 0.005,
        }
    }
}

impl Params {
    /// Checks every field in the order of `docs/step.md`, section 0, naming the first bad one
    /// as `params.<field>`.
    ///
    /// # Errors
    /// [`crate::Error::InvalidInput`].
    pub fn validate(&self) -> Result<()> {
        ensure_positive(Param("influence_distance"), self.influence_distance)?;
        ensure_non_negative(Param("link_gain"), self.link_gain)?;
        ensure_non_negative(Param("link_rate"), self.link_rate)?;
        ensure_positive(Param("max_repulsion_speed"), self.max_repulsion_speed)?;
        ensure_non_negative(Param("critical_distance"), self.critical_distance)?;
        ensure_below(
            Param("critical_distance"),
            self.critical_distance,
            Param("influence_distance"),
            self.influence_distance,
        )?;
        ensure_non_negative(Param("attractive_gain"), self.attractive_gain)?;
        ensure_non_negative(
            Param("end_effector_repulsive_gain"),
            self.end_effector_repulsive_gain,
        )?;
        ensure_positive(Param("max_end_effector_speed"), self.max_end_effector_speed)?;
        ensure_non_negative(
            Param("goal_repulsion_exponent"),
            self.goal_repulsion_exponent,
        )?;
        ensure_non_negative(Param("orientation_gain"), self.orientation_gain)?;
        ensure_positive(
            Param("max_end_effector_angular_speed"),
            self.max_end_effector_angular_speed,
        )?;
        ensure_positive(Param("damping"), self.max_damping)?;
        ensure_positive(
            Param("singular_value_threshold"),
            self.singular_value_threshold,
        )?;
        check_size(
            Param("velocity_limit_fraction"),
            self.velocity_limit_fraction,
            SizeRule::Positive,
            1.0,
        )?;
        ensure_positive(Param("position_limit_margin"), self.position_limit_margin)?;
        ensure_positive(Param("damper_gain"), self.damper_gain)?;
        ensure_non_negative(Param("stopping_distance"), self.stopping_distance)?;
        ensure_below(
            Param("stopping_distance"),
            self.stopping_distance,
            Param("influence_distance"),
            self.influence_distance,
        )
    }
}

/// `params.<name>`, as a check names it: one string, which travels in registers to the error
/// built out of line (a pair of names is stored on the stack before every check).
#[derive(Clone, Copy)]
struct Param(&'static str);

impl Names for Param {
    fn path(self) -> FieldPath {
        FieldPath::new("params").field(self.0)
    }
}

/// `value < limit`, naming both fields otherwise.
#[inline]
fn ensure_below(field: impl Names, value: f64, limit_field: impl Names, limit: f64) -> Result<()> {
    if value < limit {
        Ok(())
    } else {
        Err(not_below(field, value, limit_field, limit))
    }
}

/// The error of a failed [`ensure_below`], built out of line from the values themselves (a
/// closure over them would make every valid check store them first).
#[cold]
#[inline(never)]
fn not_below(field: impl Names, value: f64, limit_field: impl Names, limit: f64) -> Error {
    Error::invalid(
        field.path(),
        format!(
            "must be below {} ({limit}), got {value}",
            limit_field.path()
        ),
    )
}
