//! One FMU instance: its state machine, its variable values, its robot model and scratch data,
//! and the step. Written once for both standards; `fmi2.rs` and `fmi3.rs` only convert C
//! arguments and call in here. No global mutable state: everything lives in this struct, which
//! the importer holds through the instance pointer.

use std::ffi::CString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use linkavoid::{
    FieldPath, Obstacle, ObstacleShape, Params, RobotModel, Segment, StepData, StepInput, Task,
    TaskRows, Twist, UrdfOptions,
};
use nalgebra::{Point3, UnitQuaternion, Vector3};

use crate::log::{Category, Logger};
use crate::model_description::token_of;
use crate::model_description::FmiVersion;
use crate::variables::{
    status_code, Causality, Kind, Layout, ParamField, Start, Table, Var, Variability, Variable,
};

/// FMI status codes (the same numbers in FMI 2.0 and 3.0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(i32)]
pub enum Status {
    Ok = 0,
    Warning = 1,
    Discard = 2,
    Error = 3,
    Fatal = 4,
}

/// Why a call failed: the status to return and the line to log.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    pub status: Status,
    pub message: String,
}

impl Failure {
    /// An `Error` with `message`.
    pub fn error(message: impl Into<String>) -> Self {
        Self {
            status: Status::Error,
            message: message.into(),
        }
    }
}

/// Result of an instance operation.
pub type Outcome<T = ()> = Result<T, Failure>;

/// The states of the calling sequence (FMI 2.0 4.2.4, FMI 3.0 4.2; FMI 2's stepComplete is
/// `Step`; FMI 3's Configuration Mode is never entered: the FMU has no structural parameter).
/// A rejected call leaves the state as it was; only a panic moves to `Error`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    Instantiated,
    Initialization,
    Step,
    Terminated,
    Error,
}

/// Every variable value of an instance, by kind, in the table's storage layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Values {
    pub floats: Vec<f64>,
    pub ints: Vec<i32>,
    pub bools: Vec<bool>,
    pub strings: Vec<String>,
}

impl Values {
    /// The start values of `t`.
    pub fn start(t: &Table) -> Self {
        let mut v = Values {
            floats: vec![0.0; t.sizes[0]],
            ints: vec![0; t.sizes[1]],
            bools: vec![false; t.sizes[2]],
            strings: vec![String::new(); t.sizes[3]],
        };
        for var in &t.variables {
            let range = var.offset..var.offset + var.len();
            match &var.start {
                Start::None => {}
                Start::Float(s) => v.floats[range].fill(*s),
                Start::Int(s) => v.ints[range].fill(*s),
                Start::Bool(s) => v.bools[range].fill(*s),
                Start::Str(s) => v.strings[range].fill(s.clone()),
            }
        }
        v
    }

    /// The float elements of `var` in `t`'s layout.
    pub fn floats_of(&self, t: &Table, var: Var) -> &[f64] {
        let v = t.get(var);
        &self.floats[v.offset..v.offset + v.len()]
    }
}

/// The states in which an FMU state may be saved and restored (FMI 2.0 4.2.4, FMI 3.0 4.2).
const STATE_CALLS: &[State] = &[
    State::Instantiated,
    State::Initialization,
    State::Step,
    State::Terminated,
];

/// A saved FMU state (`fmi2FMUstate` / `fmi3FMUState` point at one of these).
#[derive(Debug, Clone, PartialEq)]
pub struct SavedState {
    pub values: Values,
}

const STATE_MAGIC: &[u8; 4] = b"LAFS";
const STATE_FORMAT: u32 = 1;

impl SavedState {
    /// Versioned little-endian bytes: magic, format, the variable table's token (`t`'s FMI 2
    /// GUID: both standards share the table, so a state moves between them), the storage
    /// sizes, then every value (time included). No pointers, so they restore in any process.
    pub fn serialize(&self, t: &'static Table) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(STATE_MAGIC);
        b.extend_from_slice(&STATE_FORMAT.to_le_bytes());
        b.extend_from_slice(token_of(t, FmiVersion::V2).as_bytes());
        let v = &self.values;
        for n in [v.floats.len(), v.ints.len(), v.bools.len(), v.strings.len()] {
            b.extend_from_slice(&(n as u32).to_le_bytes());
        }
        for x in &v.floats {
            b.extend_from_slice(&x.to_le_bytes());
        }
        for x in &v.ints {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b.extend(v.bools.iter().map(|&x| u8::from(x)));
        for s in &v.strings {
            b.extend_from_slice(&(s.len() as u32).to_le_bytes());
            b.extend_from_slice(s.as_bytes());
        }
        b
    }

    /// Reads [`SavedState::serialize`]'s bytes, checking magic, format, table and sizes, then
    /// every value as Set would check it (`check_values`): well-formed bytes
    /// from elsewhere may still hold `n_obstacles = 1000` or a NaN time.
    ///
    /// # Errors
    /// A message saying what does not match, naming a bad value as `version` names it.
    pub fn deserialize(
        bytes: &[u8],
        t: &'static Table,
        version: FmiVersion,
    ) -> Result<Self, String> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(4)? != STATE_MAGIC {
            return Err("not a linkavoid FMU state (bad magic)".into());
        }
        let format = r.u32()?;
        if format != STATE_FORMAT {
            return Err(format!(
                "state format {format}, this FMU reads format {STATE_FORMAT}"
            ));
        }
        let token = token_of(t, FmiVersion::V2);
        if r.take(token.len())? != token.as_bytes() {
            return Err("state saved by an FMU with another variable table".into());
        }
        for (i, kind) in ["float", "integer", "boolean", "string"].iter().enumerate() {
            let n = r.u32()? as usize;
            if n != t.sizes[i] {
                return Err(format!("{n} {kind} values, expected {}", t.sizes[i]));
            }
        }
        let floats = (0..t.sizes[0])
            .map(|_| r.array().map(f64::from_le_bytes))
            .collect::<Result<_, _>>()?;
        let ints = (0..t.sizes[1])
            .map(|_| r.array().map(i32::from_le_bytes))
            .collect::<Result<_, _>>()?;
        let bools = (0..t.sizes[2])
            .map(|_| match r.take(1)?[0] {
                0 => Ok(false),
                1 => Ok(true),
                b => Err(format!("boolean byte {b}")),
            })
            .collect::<Result<_, _>>()?;
        let strings = (0..t.sizes[3])
            .map(|_| {
                let n = r.u32()? as usize;
                String::from_utf8(r.take(n)?.to_vec()).map_err(|e| e.to_string())
            })
            .collect::<Result<_, _>>()?;
        if r.at != bytes.len() {
            return Err(format!("{} bytes left over", bytes.len() - r.at));
        }
        let state = SavedState {
            values: Values {
                floats,
                ints,
                bools,
                strings,
            },
        };
        state.check_values(t, version)?;
        Ok(state)
    }

    /// Checks every number against the table, as Set checks it: floats finite (outputs and
    /// time included: no NaN ever comes out), numbers within the declared bounds. Booleans
    /// and strings are checked when read.
    ///
    /// # Errors
    /// The first bad element, named as `version` names it, and why.
    fn check_values(&self, t: &Table, version: FmiVersion) -> Result<(), String> {
        let v = &self.values;
        for var in &t.variables {
            for k in 0..var.len() {
                let i = var.offset + k;
                let checked = match var.kind {
                    Kind::Float => check_float(var, v.floats[i]).map(drop),
                    Kind::Int => check_int(var, v.ints[i]).map(drop),
                    Kind::Bool | Kind::Str => Ok(()),
                };
                checked.map_err(|e| format!("{}: {e}", var.element_name_in(version, k)))?;
            }
        }
        Ok(())
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| format!("truncated at byte {}", self.at))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        Ok(self.take(N)?.try_into().expect("take returned N bytes"))
    }
    fn u32(&mut self) -> Result<u32, String> {
        self.array().map(u32::from_le_bytes)
    }
}

/// The sphere obstacle the FMU builds from a table row; the JSON oracle uses the same
/// function, so both feed the core identical values.
pub fn sphere_obstacle(center: [f64; 3], radius: f64, velocity: [f64; 3]) -> Obstacle {
    let mut o = Obstacle::sphere(Point3::from(center), radius);
    o.velocity = Vector3::from(velocity);
    o
}

/// One row of the obstacle table: `obstacle_shape` 0 sphere, 1 box, 2 capsule, 3 cylinder
/// (the table's bounds keep the code within 0..=3), its sizes, centre, orientation as a
/// rotation vector and velocity. The JSON oracle builds obstacles with the same function.
pub struct ObstacleRow {
    pub shape: i32,
    pub center: [f64; 3],
    pub radius: f64,
    pub half_extents: [f64; 3],
    pub half_length: f64,
    pub rotation: [f64; 3],
    pub velocity: [f64; 3],
}

impl ObstacleRow {
    /// The core's obstacle.
    pub fn obstacle(&self) -> Obstacle {
        let mut o = sphere_obstacle(self.center, self.radius, self.velocity);
        o.pose.rotation = UnitQuaternion::from_scaled_axis(Vector3::from(self.rotation));
        o.shape = match self.shape {
            0 => o.shape,
            1 => ObstacleShape::Box {
                half_extents: Vector3::from(self.half_extents),
            },
            2 => ObstacleShape::Capsule {
                half_length: self.half_length,
                radius: self.radius,
            },
            _ => ObstacleShape::Cylinder {
                half_length: self.half_length,
                radius: self.radius,
            },
        };
        o
    }
}

/// The task of the FMU's task inputs: `task_mode` 0 the linear task (`use_goal` chooses),
/// 1 a twist, 2 a goal pose (orientation as a rotation vector), on `task_rows`. The JSON oracle
/// builds tasks with the same function.
pub fn fmu_task(
    mode: i32,
    use_goal: bool,
    xdot_e: [f64; 3],
    omega_e: [f64; 3],
    goal: [f64; 3],
    goal_rotation: [f64; 3],
    rows: [bool; 6],
) -> Task {
    let rows = TaskRows { mask: rows };
    match (mode, use_goal) {
        (1, _) => Task::Twist {
            twist: Twist {
                linear: Vector3::from(xdot_e),
                angular: Vector3::from(omega_e),
            },
            rows,
        },
        (2, _) => Task::Pose {
            position: Point3::from(goal),
            orientation: UnitQuaternion::from_scaled_axis(Vector3::from(goal_rotation)),
            rows,
        },
        (_, true) => Task::Goal(Point3::from(goal)),
        (_, false) => Task::Velocity(Vector3::from(xdot_e)),
    }
}

/// Loads the robot description at `path`, from its base to `tip_link` (`None`: its only
/// leaf). The JSON oracle loads robots with the same function.
pub fn load_robot(path: &Path, tip_link: Option<&str>) -> Result<RobotModel, String> {
    let options = UrdfOptions {
        tip_link: tip_link.map(str::to_string),
        ..UrdfOptions::default()
    };
    RobotModel::from_urdf_file(path, &options).map_err(|e| format!("robot_file: {e}"))
}

/// Loads the robot description at `path` for `layout`, checking that it fits the table.
fn load_robot_for(path: &Path, layout: &Layout) -> Result<RobotModel, String> {
    let model = load_robot(path, layout.tip_link.as_deref())?;
    if model.dof() != layout.joints {
        return Err(format!(
            "robot_file: {} has {} joints; this FMU's q and qdot have {}",
            path.display(),
            model.dof(),
            layout.joints
        ));
    }
    Ok(model)
}

/// The name, in the FMU's `resources/`, of the file that records its [`Layout`] (written by
/// `pack-fmu`; without it the FMU has the default layout).
pub const LAYOUT_FILE: &str = "linkavoid-layout.json";

impl Layout {
    /// The layout recorded in `resources` ([`LAYOUT_FILE`]), the default one without it.
    ///
    /// # Errors
    /// An unreadable or malformed file, naming it and the field.
    pub fn from_resources(resources: Option<&Path>) -> Result<Self, String> {
        let Some(path) = resources.map(|r| r.join(LAYOUT_FILE)) else {
            return Ok(Self::default());
        };
        if !path.exists() {
            return Ok(Self::default());
        }
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Reads [`Layout::to_json`]'s text.
    ///
    /// # Errors
    /// The field that is missing or of the wrong type.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let count = |name: &str| {
            v.get(name)
                .and_then(serde_json::Value::as_u64)
                .and_then(|n| usize::try_from(n).ok())
                .filter(|&n| n > 0)
                .ok_or(format!("{name}: expected a positive integer"))
        };
        let robot_file = v
            .get("robot_file")
            .and_then(serde_json::Value::as_str)
            .ok_or("robot_file: expected a string")?
            .to_string();
        let optional_text = |name: &str| match v.get(name) {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(t) => t
                .as_str()
                .map(|t| Some(t.to_string()))
                .ok_or(format!("{name}: expected a string or null")),
        };
        Ok(Self {
            joints: count("joints")?,
            obstacles: count("obstacles")?,
            robot_file,
            tip_link: optional_text("tip_link")?,
            // Absent in the layouts of FMUs packed before robots had defaults of their own.
            robot_name: optional_text("robot_name")?,
        })
    }

    /// The layout as the JSON text of [`LAYOUT_FILE`].
    pub fn to_json(&self) -> String {
        serde_json::json!({
            "joints": self.joints,
            "obstacles": self.obstacles,
            "robot_file": self.robot_file,
            "tip_link": self.tip_link,
            "robot_name": self.robot_name,
        })
        .to_string()
    }
}

/// One instance.
pub struct Instance {
    pub version: FmiVersion,
    /// The variable table of the FMU's layout.
    pub table: &'static Table,
    pub logger: Logger,
    pub state: State,
    /// The FMU's `resources/` folder, where relative robot files are found.
    resources: Option<PathBuf>,
    /// The robot file the model was loaded from (as given in `robot_file`).
    loaded_robot_file: String,
    model: Arc<RobotModel>,
    data: StepData,
    pub values: Values,
    /// Reused by every step so that the step allocates nothing for obstacles.
    obstacles: Vec<Obstacle>,
    /// Keeps strings handed out by Get alive until the next call (FMI 2.0 2.1.7, FMI 3.0 2.2.7).
    pub string_buffer: Vec<CString>,
}

impl Instance {
    /// A new instance in `Instantiated` with the start values, for the layout recorded in
    /// `resources` ([`Layout::from_resources`]), loading the default robot file from there.
    ///
    /// # Errors
    /// The reason when the layout or the robot file cannot be read.
    pub fn new(
        version: FmiVersion,
        logger: Logger,
        resources: Option<PathBuf>,
    ) -> Result<Self, String> {
        let table = Table::of(&Layout::from_resources(resources.as_deref())?);
        Self::with_table(version, logger, resources, table)
    }

    /// A new instance of `table`'s layout (see [`Instance::new`]).
    ///
    /// # Errors
    /// The reason when the robot file cannot be loaded.
    pub fn with_table(
        version: FmiVersion,
        logger: Logger,
        resources: Option<PathBuf>,
        table: &'static Table,
    ) -> Result<Self, String> {
        let values = Values::start(table);
        let robot_file = values.strings[table.get(Var::RobotFile).offset].clone();
        let path = robot_path(resources.as_deref(), &robot_file)?;
        let model = load_robot_for(&path, &table.layout)?;
        let data = StepData::new(&model);
        Ok(Self {
            version,
            table,
            logger,
            state: State::Instantiated,
            resources,
            loaded_robot_file: robot_file,
            model: Arc::new(model),
            data,
            values,
            obstacles: Vec::with_capacity(table.layout.obstacles),
            string_buffer: Vec::new(),
        })
    }

    /// Logs `message` at `status` through the importer's callback.
    pub fn log(&self, status: Status, category: Category, message: &str) {
        self.logger.log(status, category, message);
    }

    /// Fails unless the instance is in one of `allowed`, naming the state (the caller's log
    /// line names the call).
    pub fn require(&self, allowed: &[State]) -> Outcome {
        if allowed.contains(&self.state) {
            Ok(())
        } else {
            Err(Failure::error(format!(
                "not allowed in state {:?} (allowed in {})",
                self.state,
                allowed
                    .iter()
                    .map(|s| format!("{s:?}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )))
        }
    }

    /// Back to `Instantiated` with the start values (keeps the model when the robot file is
    /// the default one).
    pub fn reset(&mut self) -> Outcome {
        self.values = Values::start(self.table);
        self.state = State::Instantiated;
        self.ensure_robot_loaded()
    }

    /// Loads the model again when `robot_file` changed since it was loaded.
    pub fn ensure_robot_loaded(&mut self) -> Outcome {
        let wanted = self.values.strings[self.table.get(Var::RobotFile).offset].clone();
        if wanted == self.loaded_robot_file {
            return Ok(());
        }
        let model = robot_path(self.resources.as_deref(), &wanted)
            .and_then(|p| load_robot_for(&p, &self.table.layout))
            .map_err(Failure::error)?;
        self.data = StepData::new(&model);
        self.model = Arc::new(model);
        self.loaded_robot_file = wanted;
        Ok(())
    }

    /// Whether `v` may be set now (causality and variability against the state); the reason
    /// when not.
    fn check_settable(&self, v: &Variable) -> Result<(), String> {
        use State::*;
        let allowed: &[State] = match (v.causality, v.variability) {
            (Causality::Independent, _) | (Causality::Output, _) => {
                return Err(format!("cannot be set: its causality is {:?}", v.causality))
            }
            (Causality::Input, _) | (Causality::Parameter, Variability::Tunable) => {
                &[Instantiated, Initialization, Step]
            }
            (Causality::Parameter, _) => &[Instantiated, Initialization],
        };
        if allowed.contains(&self.state) {
            Ok(())
        } else {
            Err(format!(
                "a {:?} {:?} cannot be set in state {:?}",
                v.variability, v.causality, self.state
            ))
        }
    }

    /// Whether values may be read now.
    pub fn check_gettable(&self) -> Outcome {
        self.require(&[
            State::Initialization,
            State::Step,
            State::Terminated,
            State::Error,
        ])
    }

    /// Resolves value references to (variable, first element, element count): FMI 2 refers to
    /// one scalar per reference, FMI 3 to a whole array.
    pub fn resolve(
        &self,
        kind: Kind,
        vrs: &[u32],
    ) -> Outcome<Vec<(&'static Variable, usize, usize)>> {
        let t = self.table;
        vrs.iter()
            .map(|&vr| {
                let found = match self.version {
                    FmiVersion::V2 => t.by_fmi2_vr(kind, vr).map(|(v, k)| (v, k, 1)),
                    FmiVersion::V3 => t.by_fmi3_vr(vr).map(|v| (v, 0, v.len())),
                };
                match found {
                    Some((v, k, n)) if v.kind == kind => Ok((v, k, n)),
                    Some((v, _, _)) => Err(Failure::error(format!(
                        "value reference {vr} is {} of type {:?}, not {kind:?}",
                        v.name, v.kind
                    ))),
                    None => Err(Failure::error(format!(
                        "unknown {kind:?} value reference {vr}"
                    ))),
                }
            })
            .collect()
    }

    /// Checks the element count of an FMI 3 call (FMI 2 has one value per reference).
    pub fn check_count(resolved: &[(&Variable, usize, usize)], n_values: usize) -> Outcome {
        let want: usize = resolved.iter().map(|r| r.2).sum();
        if want == n_values {
            Ok(())
        } else {
            Err(Failure::error(format!(
                "{n_values} values given for value references holding {want}"
            )))
        }
    }

    /// Sets values of `kind` after checking every one (nothing is written when one is bad).
    /// `convert` checks one element and gives the stored value, or the reason it is refused;
    /// the element's name is put before the reason only then (the happy path formats nothing).
    pub fn set<T: Copy, S>(
        &mut self,
        kind: Kind,
        vrs: &[u32],
        values: &[T],
        mut convert: impl FnMut(&Variable, T) -> Result<S, String>,
        mut store: impl FnMut(&mut Values, usize, S),
    ) -> Outcome {
        let resolved = self.resolve(kind, vrs)?;
        Self::check_count(&resolved, values.len())?;
        let mut checked = Vec::with_capacity(values.len());
        let mut it = values.iter();
        for &(v, first, n) in &resolved {
            for k in first..first + n {
                let value = *it.next().expect("count checked");
                match self.check_settable(v).and_then(|()| convert(v, value)) {
                    Ok(x) => checked.push((v.offset + k, x)),
                    Err(reason) => {
                        return Err(Failure::error(format!(
                            "{}: {reason}",
                            v.element_name_in(self.version, k)
                        )))
                    }
                }
            }
        }
        for (index, value) in checked {
            store(&mut self.values, index, value);
        }
        Ok(())
    }

    /// Copies values of `kind` out.
    pub fn get<T>(
        &self,
        kind: Kind,
        vrs: &[u32],
        out: &mut [T],
        mut load: impl FnMut(&Values, usize) -> T,
    ) -> Outcome {
        self.check_gettable()?;
        let resolved = self.resolve(kind, vrs)?;
        Self::check_count(&resolved, out.len())?;
        let mut slots = out.iter_mut();
        for (v, first, n) in resolved {
            for k in first..first + n {
                *slots.next().expect("count checked") = load(&self.values, v.offset + k);
            }
        }
        Ok(())
    }

    /// `Terminate`: from Step Mode to Terminated (only Reset and FreeInstance remain).
    pub fn terminate(&mut self) -> Outcome {
        self.require(&[State::Step])?;
        self.state = State::Terminated;
        Ok(())
    }

    /// The last communication point reached (stored as the `time` variable).
    pub fn time(&self) -> f64 {
        self.values.floats[self.table.get(Var::Time).offset]
    }

    pub(crate) fn set_time(&mut self, t: f64) {
        self.values.floats[self.table.get(Var::Time).offset] = t;
    }

    /// `EnterInitializationMode`.
    pub fn enter_initialization(&mut self, start_time: f64) -> Outcome {
        self.require(&[State::Instantiated])?;
        if !start_time.is_finite() {
            return Err(Failure::error(format!(
                "startTime must be finite, got {start_time}"
            )));
        }
        self.set_time(start_time);
        self.state = State::Initialization;
        Ok(())
    }

    /// `ExitInitializationMode`: loads the robot file if it was changed, then computes the
    /// outputs from the current inputs so that their values at the start time mean something.
    pub fn exit_initialization(&mut self) -> Outcome {
        self.require(&[State::Initialization])?;
        self.ensure_robot_loaded()?;
        self.compute()?;
        self.state = State::Step;
        Ok(())
    }

    /// `DoStep`: the controller's command for `[t, t + h]` from the inputs set at `t`.
    pub fn do_step(&mut self, t: f64, h: f64) -> Outcome {
        self.require(&[State::Step])?;
        if !(h > 0.0 && h.is_finite()) {
            return Err(Failure::error(format!(
                "communicationStepSize must be positive and finite, got {h}"
            )));
        }
        if !t.is_finite() {
            return Err(Failure::error(format!(
                "currentCommunicationPoint must be finite, got {t}"
            )));
        }
        self.compute()?;
        self.set_time(t + h);
        Ok(())
    }

    /// The step's parameters from the parameter variables.
    pub fn params(&self) -> Params {
        let mut p = Params::default();
        for v in &self.table.variables {
            match v.param {
                Some(ParamField::Float(field)) => *field(&mut p) = self.values.floats[v.offset],
                Some(ParamField::Bool { set, .. }) => set(&mut p, self.values.bools[v.offset]),
                None => {}
            }
        }
        p
    }

    /// The task from the task inputs.
    pub fn task(&self) -> Task {
        let t = self.table;
        let v = &self.values;
        let three = |var| -> [f64; 3] {
            let x = v.floats_of(t, var);
            [x[0], x[1], x[2]]
        };
        let rows = t.get(Var::TaskRows);
        let mut mask = [true; 6];
        mask.copy_from_slice(&v.bools[rows.offset..rows.offset + 6]);
        fmu_task(
            v.ints[t.get(Var::TaskMode).offset],
            v.bools[t.get(Var::UseGoal).offset],
            three(Var::EndEffectorVelocity),
            three(Var::AngularVelocity),
            three(Var::Goal),
            three(Var::GoalRotation),
            mask,
        )
    }

    /// Runs the core step on the current values and writes the outputs; on failure the
    /// outputs keep their previous values.
    pub fn compute(&mut self) -> Outcome {
        let t = self.table;
        let n = self.values.ints[t.get(Var::NObstacles).offset];
        let n = usize::try_from(n)
            .unwrap_or(usize::MAX)
            .min(t.layout.obstacles);
        self.obstacles.clear();
        {
            let v = &self.values;
            let c = v.floats_of(t, Var::ObstacleCenter);
            let r = v.floats_of(t, Var::ObstacleRadius);
            let w = v.floats_of(t, Var::ObstacleVelocity);
            let e = v.floats_of(t, Var::ObstacleHalfExtents);
            let l = v.floats_of(t, Var::ObstacleHalfLength);
            let a = v.floats_of(t, Var::ObstacleRotation);
            let shapes = t.get(Var::ObstacleShape).offset;
            let three = |x: &[f64], i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
            for i in 0..n {
                let row = ObstacleRow {
                    shape: v.ints[shapes + i],
                    center: three(c, i),
                    radius: r[i],
                    half_extents: three(e, i),
                    half_length: l[i],
                    rotation: three(a, i),
                    velocity: three(w, i),
                };
                self.obstacles.push(row.obstacle());
            }
        }
        let params = self.params();
        let input = StepInput {
            q: self.values.floats_of(t, Var::Q),
            obstacles: &self.obstacles,
            task: self.task(),
            params: &params,
            base_pose: None,
            joint_velocity_limits: &[],
        };
        let out = linkavoid::step(&self.model, &mut self.data, &input).map_err(|e| {
            let field = e.field().map(|f| fmu_variable_name(t, self.version, f));
            Failure::error(match field {
                Some(name) => format!("input rejected by the step: {name}: {e}"),
                None => format!("the step failed: {e}"),
            })
        })?;
        if let Some(i) = out.qdot.iter().position(|x| !x.is_finite()) {
            return Err(Failure::error(format!(
                "the step produced a non-finite qdot[{}]; outputs left unchanged",
                i + 1
            )));
        }
        let v = &mut self.values;
        let qdot = t.get(Var::Qdot);
        v.floats[qdot.offset..qdot.offset + qdot.len()].copy_from_slice(&out.qdot);
        v.floats[t.get(Var::MinDistance).offset] = out
            .min_distance
            .map_or(params.influence_distance, |p| p.distance);
        v.ints[t.get(Var::Status).offset] = status_code(out.status);
        v.ints[t.get(Var::NActivePoints).offset] = out.active_points.len() as i32;
        v.floats[t.get(Var::TaskResidual).offset] = out.task_residual;
        v.floats[t.get(Var::VelocityScale).offset] = out.velocity_scale;
        v.floats[t.get(Var::ConstraintViolation).offset] = out.constraint_violation;
        v.floats[t.get(Var::EscapeWeight).offset] = out.escape_weight;
        Ok(())
    }

    /// A copy of the dynamic state (`GetFMUState`).
    pub fn save(&self) -> Outcome<SavedState> {
        self.require(STATE_CALLS)?;
        Ok(SavedState {
            values: self.values.clone(),
        })
    }

    /// Restores a saved state (`SetFMUState`; loading its robot file if it differs).
    pub fn restore(&mut self, saved: &SavedState) -> Outcome {
        self.require(STATE_CALLS)?;
        let before = std::mem::replace(&mut self.values, saved.values.clone());
        if let Err(e) = self.ensure_robot_loaded() {
            self.values = before;
            return Err(e);
        }
        Ok(())
    }

    /// The current minimum distance output (for tests and benches).
    pub fn min_distance(&self) -> f64 {
        self.values.floats[self.table.get(Var::MinDistance).offset]
    }
}

/// Where `robot_file` is: absolute as given, relative under `resources`.
fn robot_path(resources: Option<&Path>, robot_file: &str) -> Result<PathBuf, String> {
    let p = Path::new(robot_file);
    if p.is_absolute() {
        return Ok(p.to_path_buf());
    }
    match resources {
        Some(r) => Ok(r.join(p)),
        None => Err(format!(
            "robot_file: '{robot_file}' is relative but the importer gave no resource location"
        )),
    }
}

/// Checks one float element against the table: finite and within `min`/`max`.
///
/// # Errors
/// The reason, without the element's name.
pub fn check_float(v: &Variable, x: f64) -> Result<f64, String> {
    if !x.is_finite() {
        return Err(format!("must be finite, got {x}"));
    }
    check_range(v, x)?;
    Ok(x)
}

/// Checks one integer element against `min`/`max`.
///
/// # Errors
/// The reason, without the element's name.
pub fn check_int(v: &Variable, x: i32) -> Result<i32, String> {
    check_range(v, f64::from(x))?;
    Ok(x)
}

fn check_range(v: &Variable, x: f64) -> Result<(), String> {
    if let Some(min) = v.min.filter(|&m| x < m) {
        return Err(format!("{x} is below the minimum {min}"));
    }
    if let Some(max) = v.max.filter(|&m| x > m) {
        return Err(format!("{x} is above the maximum {max}"));
    }
    Ok(())
}

/// The FMU variable element a core field path is about (`obstacles[2].sphere.radius` ->
/// obstacle_radius element 2, `q[0]` -> q element 0, `params.damping` -> damping).
pub fn fmu_element(t: &Table, field: &FieldPath) -> Option<(Var, usize)> {
    use Segment::{Index, Name};
    let name = |segment: &Segment, wanted: &str| matches!(segment, Name(n) if n == wanted);
    // The element of an [x, y, z] vector (its index, or 0 when the whole vector is meant).
    let axis = |rest: &[Segment]| match rest {
        [Index(j)] => *j,
        [Name(n)] if n == "y" => 1,
        [Name(n)] if n == "z" => 2,
        _ => 0,
    };
    match field.segments() {
        [params, Name(p)] if name(params, "params") => {
            if p == "mode" {
                return Some((Var::AvoidClosestPointOnly, 0));
            }
            t.variables
                .iter()
                .find(|v| v.param.is_some() && v.name == p.as_ref())
                .map(|v| (v.var, 0))
        }
        [q, Index(i)] if name(q, "q") => Some((Var::Q, *i)),
        [obstacles, Index(o), rest @ ..] if name(obstacles, "obstacles") => match rest {
            [_, radius] if name(radius, "radius") => Some((Var::ObstacleRadius, *o)),
            [pose, position, rest @ ..] if name(pose, "pose") && name(position, "position") => {
                Some((Var::ObstacleCenter, 3 * o + axis(rest)))
            }
            [velocity, rest @ ..] if name(velocity, "velocity") => {
                Some((Var::ObstacleVelocity, 3 * o + axis(rest)))
            }
            [_, half_extents, rest @ ..] if name(half_extents, "half_extents") => {
                Some((Var::ObstacleHalfExtents, 3 * o + axis(rest)))
            }
            [_, half_length] if name(half_length, "half_length") => {
                Some((Var::ObstacleHalfLength, *o))
            }
            _ => None,
        },
        [task, pose, part, ..] if name(task, "task") && name(pose, "pose") => {
            if name(part, "orientation") {
                Some((Var::GoalRotation, 0))
            } else {
                Some((Var::Goal, 0))
            }
        }
        [task, twist, part, ..] if name(task, "task") && name(twist, "twist") => {
            if name(part, "angular") {
                Some((Var::AngularVelocity, 0))
            } else {
                Some((Var::EndEffectorVelocity, 0))
            }
        }
        [task, rows, ..] if name(task, "task") && name(rows, "rows") => Some((Var::TaskRows, 0)),
        [task, goal, ..] if name(task, "task") && name(goal, "goal") => Some((Var::Goal, 0)),
        [task, velocity, ..] if name(task, "task") && name(velocity, "velocity") => {
            Some((Var::EndEffectorVelocity, 0))
        }
        _ => None,
    }
}

/// The FMU's name (as `version` spells it) for a core field path, or the path itself.
pub fn fmu_variable_name(t: &Table, version: FmiVersion, field: &FieldPath) -> String {
    match fmu_element(t, field) {
        Some((var, k)) => t.get(var).element_name_in(version, k),
        None => field.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::variables::table;

    #[test]
    fn core_fields_map_to_fmu_variables() {
        use FmiVersion::{V2, V3};
        let obstacle = |o: usize| FieldPath::new("obstacles").index(o);
        let name = |version, path: FieldPath| fmu_variable_name(table(), version, &path);
        assert_eq!(name(V2, FieldPath::new("q").index(0)), "q[1]");
        let radius = obstacle(2).field("sphere").field("radius");
        assert_eq!(name(V2, radius.clone()), "obstacle[3].radius");
        assert_eq!(name(V3, radius), "obstacle_radius[3]");
        assert_eq!(
            name(V2, obstacle(0).field("pose").field("position").index(2)),
            "obstacle[1].center[3]"
        );
        assert_eq!(
            name(V3, obstacle(1).field("velocity").index(0)),
            "obstacle_velocity[2,1]"
        );
        assert_eq!(name(V2, ("params", "damping").into()), "damping");
        assert_eq!(
            name(V2, ("params", "mode").into()),
            t_name(Var::AvoidClosestPointOnly)
        );
        assert_eq!(name(V2, ("task", "goal").into()), t_name(Var::Goal));
        // A path the FMU has no variable for is given as the core spells it.
        assert_eq!(name(V2, ("params", "no_such").into()), "params.no_such");
    }

    fn t_name(var: Var) -> String {
        table().get(var).element_name_in(FmiVersion::V2, 0)
    }

    #[test]
    fn state_bytes_round_trip_and_garbage_is_refused() {
        let mut values = Values::start(table());
        values.floats[3] = 0.25;
        values.strings[0] = "other.urdf".into();
        let s = SavedState { values };
        let b = s.serialize(table());
        assert_eq!(
            SavedState::deserialize(&b, table(), FmiVersion::V3).unwrap(),
            s
        );
        assert!(SavedState::deserialize(&b[..b.len() - 1], table(), FmiVersion::V3).is_err());
        let mut bad = b.clone();
        bad[4] = 9;
        assert!(SavedState::deserialize(&bad, table(), FmiVersion::V3)
            .unwrap_err()
            .contains("format"));
        assert!(SavedState::deserialize(b"junk", table(), FmiVersion::V3).is_err());
    }

    #[test]
    fn a_layout_reads_back_and_a_bad_one_names_the_field() {
        let layout = Layout {
            joints: 6,
            obstacles: 4,
            robot_file: "xarm/xarm6.urdf".into(),
            tip_link: Some("link6".into()),
            robot_name: Some("xarm6".into()),
        };
        assert_eq!(Layout::from_json(&layout.to_json()).unwrap(), layout);
        let bad = layout.to_json().replace("\"joints\":6", "\"joints\":0");
        assert!(Layout::from_json(&bad).unwrap_err().contains("joints"));
        let bad = layout
            .to_json()
            .replace("\"robot_name\":\"xarm6\"", "\"robot_name\":6");
        assert!(Layout::from_json(&bad).unwrap_err().contains("robot_name"));
        // A layout written before robots had defaults of their own has no robot name.
        let older = layout
            .to_json()
            .replace(",\"robot_name\":\"xarm6\"", "")
            .replace("\"robot_name\":\"xarm6\",", "");
        assert_eq!(Layout::from_json(&older).unwrap().robot_name, None);
        assert_eq!(Layout::from_resources(None).unwrap(), Layout::default());
        let t = Table::of(&layout);
        assert_eq!(t.get(Var::Q).dims, vec![6]);
        assert_eq!(t.get(Var::ObstacleCenter).dims, vec![4, 3]);
        assert_eq!(t.get(Var::NObstacles).max, Some(4.0));
        assert!(std::ptr::eq(t, Table::of(&layout)));
        assert_ne!(
            token_of(t, FmiVersion::V2),
            token_of(table(), FmiVersion::V2)
        );
    }
}
