//! The one table of the FMU's variables. Both `modelDescription.xml` files, the value
//! references of both interfaces, the start values and the storage layout of an instance are
//! derived from a [`Table`]; nothing about a variable is written anywhere else. A table is
//! built for a [`Layout`] (the robot's joint count, the obstacle capacity, the robot file and
//! its tip), chosen when the FMU is packed; [`table`] is the default one (the iiwa14).
//!
//! A variable is an array in FMI 3.0 (`q`, dimension 7) and a set of scalars in FMI 2.0
//! (`q[1]` .. `q[7]`, 1-based, row-major for 2-D arrays: `obstacle_center[2,3]`).

use std::sync::{Mutex, OnceLock};

use linkavoid::{AvoidanceMode, Params};

/// Joints of the default robot (the iiwa14).
pub const N_JOINTS: usize = 7;
/// Obstacle capacity of the default FMU.
pub const MAX_OBSTACLES: usize = 16;

/// What a packed FMU is built for: the sizes of its arrays and the robot it loads.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Layout {
    /// Joints of the robot: the size of `q` and `qdot`; a robot file with another count is
    /// refused.
    pub joints: usize,
    /// Rows of the obstacle table; `n_obstacles` says how many are in use.
    pub obstacles: usize,
    /// The start value of `robot_file` (relative to the FMU's `resources/`).
    pub robot_file: String,
    /// The end-effector link of the robot; `None`: the only leaf of its tree.
    pub tip_link: Option<String>,
    /// The name the robot's description gives itself (`<robot name="...">`), which picks the
    /// start values of the parameters (`Params::for_robot_name`: the panda's and the xarm6's
    /// own, the common defaults for any other name); `None`: the common defaults.
    pub robot_name: Option<String>,
}

impl Default for Layout {
    /// The iiwa14 with 16 obstacles.
    fn default() -> Self {
        Self {
            joints: N_JOINTS,
            obstacles: MAX_OBSTACLES,
            robot_file: DEFAULT_ROBOT_FILE.to_string(),
            tip_link: None,
            robot_name: None,
        }
    }
}

/// The base type of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// FMI 2 `Real`, FMI 3 `Float64`.
    Float,
    /// FMI 2 `Integer`, FMI 3 `Int32`.
    Int,
    /// FMI 2 `Boolean`, FMI 3 `Boolean`.
    Bool,
    /// FMI 2 `String`, FMI 3 `String`.
    Str,
}

/// FMI causality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Independent,
    Input,
    Parameter,
    Output,
}

/// FMI variability.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    Fixed,
    Tunable,
    Discrete,
    Continuous,
}

/// A start value, the same for every element of an array.
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    /// Calculated outputs and the independent variable have none.
    None,
    Float(f64),
    Int(i32),
    Bool(bool),
    Str(String),
}

/// Where a parameter variable lives in the core's [`Params`]: the start value is read from the
/// layout's robot's defaults ([`Layout::robot_name`]), the step's `Params` written from the
/// variable. A new core parameter is
/// one row of `param` or `bool_param` in the table.
#[derive(Debug, Clone, Copy)]
pub enum ParamField {
    Float(fn(&mut Params) -> &mut f64),
    Bool {
        get: fn(&Params) -> bool,
        set: fn(&mut Params, bool),
    },
}

/// One row of the table.
#[derive(Debug, Clone)]
pub struct Variable {
    /// Which variable it is.
    pub var: Var,
    /// The FMI name (of the array in FMI 3; FMI 2 appends the indices).
    pub name: &'static str,
    pub description: &'static str,
    pub kind: Kind,
    pub causality: Causality,
    pub variability: Variability,
    /// Declared unit, from [`UNITS`].
    pub unit: Option<&'static str>,
    /// Array dimensions; empty for a scalar.
    pub dims: Vec<usize>,
    pub start: Start,
    /// Inclusive bounds, checked when the value is set.
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// FMI 2 only: (record, field) when each row of the array is a record element
    /// (`obstacle[k].center[j]`).
    pub record: Option<(&'static str, &'static str)>,
    /// For a parameter of the core's `Params`: how it is read and written.
    pub param: Option<ParamField>,
    /// Offset of the first element in the instance's storage of its kind. In FMI 2 the value
    /// reference of element `k` is `offset + k` (references are unique per base type there).
    pub offset: usize,
}

impl Variable {
    /// Number of scalar elements.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// False: every variable has at least one element.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The FMI 3 value reference (unique across all variables).
    pub fn fmi3_vr(&self) -> u32 {
        self.var as u32
    }

    /// The FMI 2 name of element `k` (1-based indices; a row of the obstacle table is a
    /// record, `obstacle[2].center[3]`, which also keeps commas out of the names that CSV
    /// tools split on).
    pub fn element_name(&self, k: usize) -> String {
        match (self.record, self.dims.as_slice()) {
            (Some((record, field)), [_]) => format!("{record}[{}].{field}", k + 1),
            (Some((record, field)), [_, cols]) => {
                format!("{record}[{}].{field}[{}]", k / cols + 1, k % cols + 1)
            }
            _ => self.element_label(k),
        }
    }

    /// Element `k` as FMI 3 messages name it (`obstacle_center[2,3]`, 1-based).
    pub fn element_label(&self, k: usize) -> String {
        match self.dims.as_slice() {
            [] => self.name.to_string(),
            [_] => format!("{}[{}]", self.name, k + 1),
            [_, cols] => format!("{}[{},{}]", self.name, k / cols + 1, k % cols + 1),
            _ => unreachable!("the table has no arrays of rank > 2"),
        }
    }

    /// Element `k` named as the standard `version` names it.
    pub fn element_name_in(
        &self,
        version: crate::model_description::FmiVersion,
        k: usize,
    ) -> String {
        match version {
            crate::model_description::FmiVersion::V2 => self.element_name(k),
            crate::model_description::FmiVersion::V3 => self.element_label(k),
        }
    }
}

/// Units used by the table: (name, SI base unit exponents kg, m, s, rad).
pub const UNITS: &[(&str, [i32; 4])] = &[
    ("s", [0, 0, 1, 0]),
    ("m", [0, 1, 0, 0]),
    ("m/s", [0, 1, -1, 0]),
    ("rad", [0, 0, 0, 1]),
    ("rad/s", [0, 0, -1, 1]),
    ("1/s", [0, 0, -1, 0]),
];

/// The status output's codes, in [`linkavoid::StepStatus`] order.
pub fn status_code(status: linkavoid::StepStatus) -> i32 {
    match status {
        linkavoid::StepStatus::Tracking => 0,
        linkavoid::StepStatus::Avoiding => 1,
        linkavoid::StepStatus::TaskSuspended => 2,
        linkavoid::StepStatus::Stuck => 3,
        linkavoid::StepStatus::Infeasible => 4,
    }
}

/// The variable table of a layout and its derived look-ups, built once per layout (immutable
/// afterwards, shared by every instance of that layout).
#[derive(Debug)]
pub struct Table {
    pub layout: Layout,
    pub variables: Vec<Variable>,
    /// Storage sizes per kind: floats, ints, bools, strings.
    pub sizes: [usize; 4],
    /// For each kind, storage index -> (variable index, element).
    pub owners: [Vec<(usize, usize)>; 4],
    /// The FMI 2 GUID and FMI 3 token of the table's model descriptions (computed on first use
    /// by [`crate::model_description::token_of`]).
    pub tokens: [OnceLock<String>; 2],
}

impl Table {
    /// The row of `var`.
    pub fn get(&self, var: Var) -> &Variable {
        &self.variables[var as usize]
    }

    /// The variable with FMI 3 value reference `vr`.
    pub fn by_fmi3_vr(&self, vr: u32) -> Option<&Variable> {
        self.variables.get(vr as usize)
    }

    /// The (variable, element) with FMI 2 value reference `vr` of `kind`.
    pub fn by_fmi2_vr(&self, kind: Kind, vr: u32) -> Option<(&Variable, usize)> {
        self.owners[kind_index(kind)]
            .get(vr as usize)
            .map(|&(v, k)| (&self.variables[v], k))
    }
}

/// Index of `kind` in per-kind arrays.
pub fn kind_index(kind: Kind) -> usize {
    match kind {
        Kind::Float => 0,
        Kind::Int => 1,
        Kind::Bool => 2,
        Kind::Str => 3,
    }
}

/// The default robot file, relative to the FMU's `resources/`.
pub const DEFAULT_ROBOT_FILE: &str = "iiwa14.urdf";

/// The table of the default layout (built on first use).
pub fn table() -> &'static Table {
    static TABLE: OnceLock<&'static Table> = OnceLock::new();
    TABLE.get_or_init(|| Table::of(&Layout::default()))
}

impl Table {
    /// The table of `layout`, built on first use and kept for the process (one per layout a
    /// process packs or loads: immutable, shared by the instances of that layout).
    pub fn of(layout: &Layout) -> &'static Table {
        static TABLES: Mutex<Vec<&'static Table>> = Mutex::new(Vec::new());
        let mut tables = TABLES.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(t) = tables.iter().find(|t| t.layout == *layout) {
            return t;
        }
        let t: &'static Table = Box::leak(Box::new(build(layout)));
        tables.push(t);
        t
    }
}

/// Declares [`Var`] and the rows of the table at once, in one order: each variable is written
/// once, as `Name: constructor(arguments)` followed by its bounds and record; the macro passes
/// `Var::Name` as the constructor's first argument. `|layout|` names the [`Layout`] the rows
/// may read.
macro_rules! variables {
    (
        |$layout:ident|
        $($var:ident: $constructor:ident($($argument:expr),* $(,)?)
            $(.$method:ident($($value:expr),*))*;)*
    ) => {
        /// Which variable an entry is: the instance code addresses variables by this, the
        /// table by its index (`Var as usize`).
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[repr(usize)]
        pub enum Var {
            $($var,)*
        }

        /// The rows of `layout`'s table, in [`Var`] order.
        fn rows($layout: &Layout) -> Vec<Variable> {
            vec![$($constructor(Var::$var, $($argument),*)$(.$method($($value),*))*,)*]
        }
    };
}

impl Variable {
    /// The smallest value a set accepts.
    fn at_least(self, min: f64) -> Self {
        Self {
            min: Some(min),
            ..self
        }
    }

    /// The largest value a set accepts.
    fn at_most(self, max: f64) -> Self {
        Self {
            max: Some(max),
            ..self
        }
    }

    /// One row per obstacle slot (`dims[0]`): `obstacle_<field>` is, in FMI 2, the record
    /// element `obstacle[k].<field>`.
    fn obstacle_field(self) -> Self {
        let field = self
            .name
            .strip_prefix("obstacle_")
            .expect("an obstacle slot's variable is named obstacle_<field>");
        Self {
            record: Some(("obstacle", field)),
            ..self
        }
    }
}

/// A row with no bounds, no record and no parameter field.
#[allow(clippy::too_many_arguments)]
fn row(
    var: Var,
    name: &'static str,
    description: &'static str,
    kind: Kind,
    causality: Causality,
    variability: Variability,
    unit: Option<&'static str>,
    dims: &[usize],
    start: Start,
) -> Variable {
    Variable {
        var,
        name,
        description,
        kind,
        causality,
        variability,
        unit,
        dims: dims.to_vec(),
        start,
        min: None,
        max: None,
        record: None,
        param: None,
        offset: 0,
    }
}

/// An input: continuous when it is a float, discrete otherwise.
fn input(
    var: Var,
    name: &'static str,
    description: &'static str,
    kind: Kind,
    unit: Option<&'static str>,
    dims: &[usize],
    start: Start,
) -> Variable {
    let variability = if kind == Kind::Float {
        Variability::Continuous
    } else {
        Variability::Discrete
    };
    row(
        var,
        name,
        description,
        kind,
        Causality::Input,
        variability,
        unit,
        dims,
        start,
    )
}

/// An output: calculated (no start value), of the variability an input of its kind has.
fn output(
    var: Var,
    name: &'static str,
    description: &'static str,
    kind: Kind,
    unit: Option<&'static str>,
    dims: &[usize],
) -> Variable {
    Variable {
        causality: Causality::Output,
        ..input(var, name, description, kind, unit, dims, Start::None)
    }
}

/// A tunable float parameter of the core, at least 0.
fn param(
    var: Var,
    name: &'static str,
    description: &'static str,
    unit: Option<&'static str>,
    field: fn(&mut Params) -> &mut f64,
) -> Variable {
    let start = *field(&mut Params::default());
    Variable {
        param: Some(ParamField::Float(field)),
        ..row(
            var,
            name,
            description,
            Kind::Float,
            Causality::Parameter,
            Variability::Tunable,
            unit,
            &[],
            Start::Float(start),
        )
    }
    .at_least(0.0)
}

/// A tunable boolean parameter of the core.
fn bool_param(
    var: Var,
    name: &'static str,
    description: &'static str,
    get: fn(&Params) -> bool,
    set: fn(&mut Params, bool),
) -> Variable {
    Variable {
        param: Some(ParamField::Bool { get, set }),
        ..row(
            var,
            name,
            description,
            Kind::Bool,
            Causality::Parameter,
            Variability::Tunable,
            None,
            &[],
            Start::Bool(get(&Params::default())),
        )
    }
}

// The table. A row's arguments are those of its constructor after `var`; `.at_least` and
// `.at_most` are the bounds a set checks, `.obstacle_field()` marks a row per obstacle slot.
variables! {
    |layout|
    Time: row("time", "Simulation time", Kind::Float, Causality::Independent,
        Variability::Continuous, Some("s"), &[], Start::None);
    Q: input("q", "Joint positions, base to tip", Kind::Float, Some("rad"), &[layout.joints],
        Start::Float(0.0));
    UseGoal: input("use_goal", "Task switch: false tracks xdot_e, true goes to goal (eq. 5-10)",
        Kind::Bool, None, &[], Start::Bool(false));
    EndEffectorVelocity: input("xdot_e", "Desired end-effector linear velocity, world frame",
        Kind::Float, Some("m/s"), &[3], Start::Float(0.0));
    Goal: input("goal", "End-effector goal position, world frame (used when use_goal)",
        Kind::Float, Some("m"), &[3], Start::Float(0.0));
    NObstacles: input("n_obstacles", "Rows of the obstacle table in use", Kind::Int, None, &[],
        Start::Int(0)).at_least(0.0).at_most(layout.obstacles as f64);
    ObstacleCenter: input("obstacle_center",
        "Sphere obstacle centres, world frame, one row per obstacle", Kind::Float, Some("m"),
        &[layout.obstacles, 3], Start::Float(0.0)).obstacle_field();
    ObstacleRadius: input("obstacle_radius",
        "Sphere obstacle radii (rows in use must be positive)", Kind::Float, Some("m"),
        &[layout.obstacles], Start::Float(0.05)).obstacle_field().at_least(0.0);
    ObstacleVelocity: input("obstacle_velocity",
        "Sphere obstacle linear velocities, world frame", Kind::Float, Some("m/s"),
        &[layout.obstacles, 3], Start::Float(0.0)).obstacle_field();
    InfluenceDistance: param("influence_distance",
        "p0: obstacles farther than this from a link do not act on it", Some("m"),
        |p| &mut p.influence_distance);
    LinkGain: param("link_gain", "eta of eq. 20: strength of the link repulsive potential", None,
        |p| &mut p.link_gain);
    LinkRate: param("link_rate", "gamma_L of eq. 21: potential gradient to velocity", None,
        |p| &mut p.link_rate);
    MaxRepulsionSpeed: param("max_repulsion_speed",
        "Largest repulsion speed of a link point (bounds eq. 22)", Some("m/s"),
        |p| &mut p.max_repulsion_speed);
    CriticalDistance: param("critical_distance",
        "Below this distance a point's escape outranks the task (below influence_distance)",
        Some("m"), |p| &mut p.critical_distance);
    AttractiveGain: param("attractive_gain", "K_att of eq. 5-7: attraction towards the goal",
        Some("1/s"), |p| &mut p.attractive_gain);
    EndEffectorRepulsiveGain: param("end_effector_repulsive_gain",
        "K_obst of eq. 9: end-effector repulsion from obstacles", None,
        |p| &mut p.end_effector_repulsive_gain);
    MaxEndEffectorSpeed: param("max_end_effector_speed",
        "Saturation of the end-effector speed produced from a goal", Some("m/s"),
        |p| &mut p.max_end_effector_speed);
    Damping: param("damping", "Largest damping of the damped least-squares pseudo-inverses",
        None, |p| &mut p.max_damping);
    SingularValueThreshold: param("singular_value_threshold",
        "Smallest singular value below which damping sets in", None,
        |p| &mut p.singular_value_threshold);
    VelocityLimitFraction: param("velocity_limit_fraction",
        "Fraction of each joint's velocity limit that may be used, in (0, 1]", None,
        |p| &mut p.velocity_limit_fraction).at_most(1.0);
    PositionLimitMargin: param("position_limit_margin",
        "Distance to a joint position limit over which the joint is slowed down", Some("rad"),
        |p| &mut p.position_limit_margin);
    AvoidClosestPointOnly: bool_param("avoid_closest_point_only",
        "Avoid only the single closest point of the arm (the report's mode) instead of all links",
        |p| p.mode == AvoidanceMode::ClosestPoint,
        |p, on| p.mode = if on { AvoidanceMode::ClosestPoint } else { AvoidanceMode::AllLinks });
    RobotFile: row("robot_file",
        "URDF of the robot: relative to the FMU's resources folder, or absolute", Kind::Str,
        Causality::Parameter, Variability::Fixed, None, &[],
        Start::Str(layout.robot_file.clone()));
    Qdot: output("qdot",
        "Joint velocity command (eq. 26), computed from the inputs of the previous communication point",
        Kind::Float, Some("rad/s"), &[layout.joints]);
    MinDistance: output("min_distance",
        "Smallest link-obstacle distance (influence_distance when no obstacle is within it)",
        Kind::Float, Some("m"), &[]);
    Status: output("status",
        "0 tracking, 1 avoiding, 2 task suspended (within twice the critical distance), 3 stuck, 4 infeasible (constraint_violation says by how much)",
        Kind::Int, None, &[]).at_least(0.0).at_most(4.0);
    NActivePoints: output("n_active_points",
        "Points of the arm pushed away from obstacles this step", Kind::Int, None, &[])
        .at_least(0.0);
    TaskResidual: output("task_residual", "|J_e qdot - xdot_e|: end-effector tracking given up",
        Kind::Float, Some("m/s"), &[]);
    VelocityScale: output("velocity_scale",
        "Common factor in (0, 1] that brought qdot within the velocity limits", Kind::Float,
        None, &[]);
    SafetyLayer: bool_param("safety_layer",
        "The safety layer after eq. 26: velocity dampers and joint bounds as a QP (off: the report's eq. 26, limits as a scale)",
        |p| p.safety_layer, |p, on| p.safety_layer = on);
    DamperGain: param("damper_gain",
        "xi: a pair at distance p may approach at most at xi (p - p_s) / (p0 - p_s)",
        Some("m/s"), |p| &mut p.damper_gain);
    StoppingDistance: param("stopping_distance",
        "p_s: closer than this a pair must move apart (below influence_distance)", Some("m"),
        |p| &mut p.stopping_distance);
    ConstraintViolation: output("constraint_violation",
        "Largest velocity-damper violation left (0 unless status is 4, infeasible)", Kind::Float,
        Some("m/s"), &[]);
    EscapeWeight: output("escape_weight",
        "Share of the priority swap (escape first) in the command, in [0, 1]", Kind::Float,
        None, &[]);
    GoalRepulsionExponent: param("goal_repulsion_exponent",
        "n_g: near the goal the end-effector repulsion is scaled by min(1, |x_e - goal| / influence_distance)^n_g (0: the report's field)",
        None, |p| &mut p.goal_repulsion_exponent);
    OrientationGain: param("orientation_gain",
        "K_ori: angular attraction towards a goal orientation", Some("1/s"),
        |p| &mut p.orientation_gain);
    MaxEndEffectorAngularSpeed: param("max_end_effector_angular_speed",
        "Saturation of the angular speed produced from a goal orientation", Some("rad/s"),
        |p| &mut p.max_end_effector_angular_speed);
    ObstacleShape: input("obstacle_shape",
        "0 sphere (obstacle_radius), 1 box (obstacle_half_extents), 2 capsule and 3 cylinder (obstacle_radius, obstacle_half_length, along the obstacle's z axis)",
        Kind::Int, None, &[layout.obstacles], Start::Int(0))
        .obstacle_field().at_least(0.0).at_most(3.0);
    ObstacleHalfExtents: input("obstacle_half_extents",
        "Box obstacle half extents along the obstacle's x, y, z axes", Kind::Float, Some("m"),
        &[layout.obstacles, 3], Start::Float(0.05)).obstacle_field().at_least(0.0);
    ObstacleHalfLength: input("obstacle_half_length",
        "Capsule and cylinder obstacle half lengths along the obstacle's z axis", Kind::Float,
        Some("m"), &[layout.obstacles], Start::Float(0.05)).obstacle_field().at_least(0.0);
    ObstacleRotation: input("obstacle_rotation",
        "Obstacle orientations as rotation vectors (axis times angle), world frame",
        Kind::Float, Some("rad"), &[layout.obstacles, 3], Start::Float(0.0)).obstacle_field();
    TaskMode: input("task_mode",
        "0 the linear task (use_goal chooses xdot_e or goal), 1 twist (xdot_e, omega_e), 2 goal pose (goal, goal_rotation); modes 1 and 2 track task_rows",
        Kind::Int, None, &[], Start::Int(0)).at_least(0.0).at_most(2.0);
    AngularVelocity: input("omega_e",
        "Desired end-effector angular velocity, world frame (task_mode 1)", Kind::Float,
        Some("rad/s"), &[3], Start::Float(0.0));
    GoalRotation: input("goal_rotation",
        "Goal orientation of the end effector as a rotation vector (axis times angle), world frame (task_mode 2)",
        Kind::Float, Some("rad"), &[3], Start::Float(0.0));
    TaskRows: input("task_rows",
        "Rows tracked by task modes 1 and 2: linear x, y, z, angular x, y, z", Kind::Bool,
        None, &[6], Start::Bool(true));
}

fn build(layout: &Layout) -> Table {
    let mut variables = rows(layout);
    // The rows carry the common defaults; a robot with defaults of its own starts from those,
    // the same values the service's `Robot.default_params` and the Python client give it.
    let mut defaults = Params::for_robot_name(layout.robot_name.as_deref().unwrap_or_default());
    for v in &mut variables {
        match v.param {
            Some(ParamField::Float(field)) => v.start = Start::Float(*field(&mut defaults)),
            Some(ParamField::Bool { get, .. }) => v.start = Start::Bool(get(&defaults)),
            None => {}
        }
    }
    let mut sizes = [0usize; 4];
    let mut owners: [Vec<(usize, usize)>; 4] = Default::default();
    for (i, v) in variables.iter_mut().enumerate() {
        let k = kind_index(v.kind);
        v.offset = sizes[k];
        sizes[k] += v.len();
        owners[k].extend((0..v.len()).map(|e| (i, e)));
    }
    Table {
        layout: layout.clone(),
        variables,
        sizes,
        owners,
        tokens: Default::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_var_order_and_fmi2_refs_are_dense() {
        let t = table();
        for (i, v) in t.variables.iter().enumerate() {
            assert_eq!(v.var as usize, i);
        }
        let (v, k) = t.by_fmi2_vr(Kind::Float, 1 + 6).unwrap();
        assert_eq!((v.var, k), (Var::Q, 6));
        assert_eq!(v.element_name(k), "q[7]");
        let c = t.get(Var::ObstacleCenter);
        assert_eq!(c.element_name(5), "obstacle[2].center[3]");
        assert_eq!(c.element_label(5), "obstacle_center[2,3]");
        assert_eq!(
            t.get(Var::ObstacleRadius).element_name(2),
            "obstacle[3].radius"
        );
    }

    #[test]
    fn parameter_starts_are_the_core_defaults() {
        let t = table();
        let d = Params::default();
        assert_eq!(
            t.get(Var::InfluenceDistance).start,
            Start::Float(d.influence_distance)
        );
        assert_eq!(t.get(Var::Damping).start, Start::Float(d.max_damping));
    }
}
