//! Every conversion between Python values and the core's types, in one place.
//!
//! The in-process step must answer exactly as the service does, errors included, so that a
//! program moves between `Controller` and `StepSession` by changing one line. The rules below
//! therefore follow the client (`linkavoid.client`: what it sends) and the server's conversion
//! (`server/src/convert.rs`: the field paths and messages of the checks done before the core's
//! own validation): the same values reach `linkavoid::step`, and a bad one is refused with the
//! same message. `clients/python/tests` runs the same cases through both.

use linkavoid::{
    ActivePoint, AvoidanceMode, Error, Obstacle, ObstacleShape, Params, Proximity, RobotModel,
    StepOutput, StepStatus, Task,
};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyFloat, PyList, PyString, PyTuple};

/// gRPC status codes (google.rpc.Code) of the refusals the in-process step shares with the
/// service; `linkavoid.errors.error_from_code` turns them into the same exception classes.
pub const INVALID_ARGUMENT: i32 = 3;
pub const NOT_FOUND: i32 = 5;

/// Every floating-point field of [`Params`] a caller may override, by the name the Python
/// `Params` dataclass (and the `.proto`) gives it. A new field of the core is one line here.
type FloatField = fn(&mut Params) -> &mut f64;
const FLOAT_PARAMS: [(&str, FloatField); 14] = [
    ("influence_distance", |p| &mut p.influence_distance),
    ("link_gain", |p| &mut p.link_gain),
    ("link_rate", |p| &mut p.link_rate),
    ("max_repulsion_speed", |p| &mut p.max_repulsion_speed),
    ("critical_distance", |p| &mut p.critical_distance),
    ("attractive_gain", |p| &mut p.attractive_gain),
    ("end_effector_repulsive_gain", |p| {
        &mut p.end_effector_repulsive_gain
    }),
    ("max_end_effector_speed", |p| &mut p.max_end_effector_speed),
    ("damping", |p| &mut p.max_damping),
    ("singular_value_threshold", |p| {
        &mut p.singular_value_threshold
    }),
    ("velocity_limit_fraction", |p| {
        &mut p.velocity_limit_fraction
    }),
    ("position_limit_margin", |p| &mut p.position_limit_margin),
    ("damper_gain", |p| &mut p.damper_gain),
    ("stopping_distance", |p| &mut p.stopping_distance),
];

/// Every on/off field of [`Params`], likewise.
type BoolField = fn(&mut Params) -> &mut bool;
const BOOL_PARAMS: [(&str, BoolField); 1] = [("safety_layer", |p| &mut p.safety_layer)];

/// The Python classes the conversions build or recognise, looked up once.
pub struct PyTypes {
    sphere: Py<PyAny>,
    box_: Py<PyAny>,
    capsule: Py<PyAny>,
    cylinder: Py<PyAny>,
    convex_hull: Py<PyAny>,
    params: Py<PyAny>,
    avoidance_modes: [Py<PyAny>; 2],
    step_result: Py<PyAny>,
    proximity: Py<PyAny>,
    active_point: Py<PyAny>,
    /// `StepStatus` members, by value (0 UNSPECIFIED .. 5 INFEASIBLE).
    statuses: Vec<Py<PyAny>>,
    error_from_code: Py<PyAny>,
    asarray: Py<PyAny>,
    float64: Py<PyAny>,
}

static TYPES: PyOnceLock<PyTypes> = PyOnceLock::new();

/// The cached Python classes (imports `linkavoid.types` and `linkavoid.errors` on first use).
pub fn types(py: Python<'_>) -> PyResult<&PyTypes> {
    TYPES.get_or_try_init(py, || {
        let t = py.import("linkavoid.types")?;
        let errors = py.import("linkavoid.errors")?;
        let numpy = py.import("numpy")?;
        let get = |name: &str| -> PyResult<Py<PyAny>> { Ok(t.getattr(name)?.unbind()) };
        let status = t.getattr("StepStatus")?;
        let mode = t.getattr("AvoidanceMode")?;
        Ok(PyTypes {
            sphere: get("Sphere")?,
            box_: get("Box")?,
            capsule: get("Capsule")?,
            cylinder: get("Cylinder")?,
            convex_hull: get("ConvexHull")?,
            params: get("Params")?,
            avoidance_modes: [
                mode.getattr("ALL_LINKS")?.unbind(),
                mode.getattr("CLOSEST_POINT")?.unbind(),
            ],
            step_result: get("StepResult")?,
            proximity: get("Proximity")?,
            active_point: get("ActivePoint")?,
            statuses: (0..6)
                .map(|v| Ok(status.call1((v,))?.unbind()))
                .collect::<PyResult<_>>()?,
            error_from_code: errors.getattr("error_from_code")?.unbind(),
            asarray: numpy.getattr("asarray")?.unbind(),
            float64: numpy.getattr("float64")?.unbind(),
        })
    })
}

/// The package's exception for a status `code` and message (`InvalidArgumentError`, ...), as
/// the client raises it for the service's answer.
pub fn service_error(py: Python<'_>, code: i32, message: String) -> PyErr {
    match types(py).and_then(|t| t.error_from_code.bind(py).call1((code, message))) {
        Ok(error) => PyErr::from_value(error),
        Err(err) => err,
    }
}

/// A refused input: `INVALID_ARGUMENT` with the core's message (field path, then reason).
pub fn invalid(py: Python<'_>, error: &Error) -> PyErr {
    service_error(py, INVALID_ARGUMENT, error.to_string())
}

/// Float values of a numpy array or any sequence, as the client reads them
/// (`np.asarray(value, dtype=float64).reshape(-1)`); a contiguous float64 array is not copied.
pub struct Floats<'py> {
    array: Bound<'py, PyArray1<f64>>,
}

impl<'py> Floats<'py> {
    pub fn new(value: &Bound<'py, PyAny>) -> PyResult<Self> {
        if let Ok(array) = value.cast::<PyArray1<f64>>() {
            if array.is_c_contiguous() {
                return Ok(Self {
                    array: array.clone(),
                });
            }
        }
        let py = value.py();
        let t = types(py)?;
        let array = t
            .asarray
            .bind(py)
            .call1((value, t.float64.bind(py)))?
            .call_method0(intern!(py, "ravel"))?;
        Ok(Self {
            array: array.cast_into::<PyArray1<f64>>()?,
        })
    }

    /// Runs `f` on the values at once, the GIL held: `f` calls no Python code, so nothing can
    /// change them meanwhile, and numpy's borrow tracking (a third of the cost of reading a
    /// small obstacle) is not needed.
    pub fn read_now<R>(&self, f: impl FnOnce(&[f64]) -> R) -> PyResult<R> {
        // SAFETY: the array is C-contiguous float64 (checked in `new`), the GIL is held for the
        // whole call and `f` runs no Python code, so no Python code can resize or write the
        // array while the slice lives; the slice does not outlive this call.
        Ok(f(unsafe { self.array.as_slice() }?))
    }

    /// Runs `f` on the values without copying them (the array must not change meanwhile: the
    /// step holds no Python object while the GIL is released, as any numpy function).
    pub fn with<R>(&self, f: impl FnOnce(&[f64]) -> R) -> PyResult<R> {
        Ok(f(self.array.readonly().as_slice()?))
    }
}

/// A (rows, cols) float array, read as [`Floats`] row after row.
pub struct Floats2<'py> {
    pub rows: usize,
    pub cols: usize,
    pub values: Floats<'py>,
}

impl<'py> Floats2<'py> {
    /// `value` as a 2-D float64 array (a C-contiguous one is not copied); `field` names it in
    /// the error for another number of dimensions.
    pub fn new(value: &Bound<'py, PyAny>, field: &str) -> PyResult<Self> {
        let py = value.py();
        let t = types(py)?;
        let array = t.asarray.bind(py).call1((value, t.float64.bind(py)))?;
        let array = array.cast_into::<numpy::PyArrayDyn<f64>>()?;
        let shape = array.shape().to_vec();
        let [rows, cols] = shape[..] else {
            return Err(service_error(
                py,
                INVALID_ARGUMENT,
                format!("{field}: expected a 2-D array (one row per arm), got shape {shape:?}"),
            ));
        };
        Ok(Self {
            rows,
            cols,
            values: Floats::new(&array.call_method0(intern!(py, "ravel"))?)?,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// The checks the service makes before the core's validation (server/src/convert.rs), with its
// field paths and messages.

fn all_finite(field: &str, values: &[f64]) -> Result<(), Error> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("must be finite, got {}", values[i]),
        )),
    }
}

fn finite(field: impl FnOnce() -> String, value: f64) -> Result<f64, Error> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::invalid(
            field(),
            format!("must be finite, got {value}"),
        ))
    }
}

fn vector3(field: &str, values: &[f64]) -> Result<Vector3<f64>, Error> {
    if values.len() != 3 {
        return Err(Error::invalid(
            field,
            format!("must have 3 values [x, y, z], got {}", values.len()),
        ));
    }
    all_finite(field, values)?;
    Ok(Vector3::new(values[0], values[1], values[2]))
}

fn optional_vector3(field: impl FnOnce() -> String, values: &[f64]) -> Result<Vector3<f64>, Error> {
    if values.is_empty() {
        return Ok(Vector3::zeros());
    }
    if values.len() == 3 && values.iter().all(|v| v.is_finite()) {
        return Ok(Vector3::new(values[0], values[1], values[2]));
    }
    vector3(&field(), values)
}

fn rotation(field: impl FnOnce() -> String, values: &[f64]) -> Result<UnitQuaternion<f64>, Error> {
    match values {
        [] => Ok(UnitQuaternion::identity()),
        [x, y, z, w] => {
            if !values.iter().all(|v| v.is_finite()) {
                return Err(all_finite(&field(), values).unwrap_err());
            }
            let q = Quaternion::new(*w, *x, *y, *z);
            let norm = q.norm();
            if !norm.is_finite() || norm <= 1e-9 {
                return Err(Error::invalid(
                    field(),
                    format!("must be a non-zero quaternion [x, y, z, w], got norm {norm}"),
                ));
            }
            Ok(UnitQuaternion::from_quaternion(q))
        }
        _ => Err(Error::invalid(
            field(),
            format!(
                "must have 4 values [x, y, z, w] or none, got {}",
                values.len()
            ),
        )),
    }
}

/// Joint positions: one finite value per joint of `model`, served under `robot`.
pub fn joint_positions(robot: &str, model: &RobotModel, q: &[f64]) -> Result<(), Error> {
    if q.len() != model.dof() {
        return Err(Error::invalid(
            "q",
            format!("robot {robot} has {} joints, got {}", model.dof(), q.len()),
        ));
    }
    all_finite("q", q)
}

/// The task from exactly one of `velocity` (m/s) and `goal` (m).
pub fn task(
    velocity: Option<&Bound<'_, PyAny>>,
    goal: Option<&Bound<'_, PyAny>>,
) -> PyResult<Result<Task, Error>> {
    Ok(match (velocity, goal) {
        (Some(v), None) => Floats::new(v)?
            .read_now(|values| vector3("task.velocity.linear", values).map(Task::Velocity))?,
        (None, Some(g)) => Floats::new(g)?.read_now(|values| {
            vector3("task.goal.position", values).map(|p| Task::Goal(Point3::from(p)))
        })?,
        _ => {
            return Err(PyValueError::new_err(
                "task: give exactly one of velocity= or goal=",
            ))
        }
    })
}

/// `defaults` with the overrides of a Python `Params` (fields left `None` keep the default).
pub fn params(
    value: Option<&Bound<'_, PyAny>>,
    defaults: &Params,
) -> PyResult<Result<Params, Error>> {
    let mut params = *defaults;
    let Some(value) = value.filter(|v| !v.is_none()) else {
        return Ok(Ok(params));
    };
    let py = value.py();
    let t = types(py)?;
    if !value.is_instance(t.params.bind(py))? {
        return Err(PyTypeError::new_err(format!(
            "params: expected linkavoid.Params, got {}",
            value.get_type().name()?
        )));
    }
    for (name, slot) in FLOAT_PARAMS {
        let field = value.getattr(name)?;
        if field.is_none() {
            continue;
        }
        match finite(|| format!("params.{name}"), field.extract::<f64>()?) {
            Ok(v) => *slot(&mut params) = v,
            Err(e) => return Ok(Err(e)),
        }
    }
    for (name, slot) in BOOL_PARAMS {
        let field = value.getattr(name)?;
        if !field.is_none() {
            // As the client sends it: `bool(value)`.
            *slot(&mut params) = field.is_truthy()?;
        }
    }
    let mode = value.getattr(intern!(py, "mode"))?;
    if !mode.is_none() {
        params.mode = if mode.is(t.avoidance_modes[0].bind(py)) {
            AvoidanceMode::AllLinks
        } else if mode.is(t.avoidance_modes[1].bind(py)) {
            AvoidanceMode::ClosestPoint
        } else {
            return Err(PyTypeError::new_err(format!(
                "params.mode: expected a linkavoid.AvoidanceMode, got {}",
                mode.repr()?
            )));
        };
    }
    Ok(Ok(params))
}

/// Every field of `params` as a Python `Params`.
pub fn params_to_py<'py>(py: Python<'py>, params: &Params) -> PyResult<Bound<'py, PyAny>> {
    let t = types(py)?;
    let object = t.params.bind(py).call0()?;
    let mut copy = *params;
    for (name, slot) in FLOAT_PARAMS {
        object.setattr(name, *slot(&mut copy))?;
    }
    for (name, slot) in BOOL_PARAMS {
        object.setattr(name, *slot(&mut copy))?;
    }
    let mode = match params.mode {
        AvoidanceMode::AllLinks => &t.avoidance_modes[0],
        AvoidanceMode::ClosestPoint => &t.avoidance_modes[1],
    };
    object.setattr(intern!(py, "mode"), mode.bind(py))?;
    Ok(object)
}

/// The obstacles argument: `None`, one obstacle, or a sequence of them.
pub fn obstacles(value: Option<&Bound<'_, PyAny>>) -> PyResult<Result<Vec<Obstacle>, Error>> {
    let Some(value) = value.filter(|v| !v.is_none()) else {
        return Ok(Ok(Vec::new()));
    };
    if shape_kind(value)?.is_some() {
        return Ok(obstacle(0, value)?.map(|o| vec![o]));
    }
    let mut out = Vec::new();
    // A list or tuple is read in place (no temporary sequence: at a batch's rate the garbage
    // collector would notice); any other iterable is collected first.
    let mut push = |index: usize, item: &Bound<'_, PyAny>| -> PyResult<Option<Error>> {
        match obstacle(index, item)? {
            Ok(o) => {
                out.push(o);
                Ok(None)
            }
            Err(e) => Ok(Some(e)),
        }
    };
    if let Ok(list) = value.cast::<PyList>() {
        for (index, item) in list.iter().enumerate() {
            if let Some(e) = push(index, &item)? {
                return Ok(Err(e));
            }
        }
    } else if let Ok(tuple) = value.cast::<PyTuple>() {
        for (index, item) in tuple.iter().enumerate() {
            if let Some(e) = push(index, &item)? {
                return Ok(Err(e));
            }
        }
    } else {
        for (index, item) in value.try_iter()?.enumerate() {
            if let Some(e) = push(index, &item?)? {
                return Ok(Err(e));
            }
        }
    }
    Ok(Ok(out))
}

#[derive(Clone, Copy)]
enum Kind {
    Sphere,
    Box,
    Capsule,
    Cylinder,
    ConvexHull,
}

fn shape_kind(value: &Bound<'_, PyAny>) -> PyResult<Option<Kind>> {
    let py = value.py();
    let t = types(py)?;
    for (class, kind) in [
        (&t.sphere, Kind::Sphere),
        (&t.box_, Kind::Box),
        (&t.capsule, Kind::Capsule),
        (&t.cylinder, Kind::Cylinder),
        (&t.convex_hull, Kind::ConvexHull),
    ] {
        if value.is_instance(class.bind(py))? {
            return Ok(Some(kind));
        }
    }
    Ok(None)
}

fn float_attr(value: &Bound<'_, PyAny>, name: &Bound<'_, PyString>) -> PyResult<f64> {
    value.getattr(name)?.extract()
}

/// Runs `f` on the float values of attribute `name` of `value`, read at once.
fn with_floats_attr<R>(
    value: &Bound<'_, PyAny>,
    name: &Bound<'_, PyString>,
    f: impl FnOnce(&[f64]) -> R,
) -> PyResult<R> {
    Floats::new(&value.getattr(name)?)?.read_now(f)
}

/// One obstacle, `index` being its place in the obstacles (for the field path).
pub fn obstacle(index: usize, value: &Bound<'_, PyAny>) -> PyResult<Result<Obstacle, Error>> {
    let py = value.py();
    let Some(kind) = shape_kind(value)? else {
        return Err(PyTypeError::new_err(format!(
            "not an obstacle: {}",
            value.repr()?
        )));
    };
    let prefix = || format!("obstacles[{index}]");
    let shape = match kind {
        Kind::Sphere => finite(
            || format!("{}.sphere.radius", prefix()),
            float_attr(value, intern!(py, "radius"))?,
        )
        .map(|radius| ObstacleShape::Sphere { radius }),
        Kind::Box => with_floats_attr(value, intern!(py, "half_extents"), |values| {
            let field = format!("{}.box.half_extents", prefix());
            let half_extents = vector3(&field, values)?;
            // Sizes travel as a vector, so they are named by index ([0], [1], [2]).
            if let Some(i) = values.iter().position(|v| *v <= 0.0) {
                return Err(Error::invalid(
                    format!("{field}[{i}]"),
                    format!("must be positive, got {}", values[i]),
                ));
            }
            Ok(ObstacleShape::Box { half_extents })
        })?,
        Kind::Capsule | Kind::Cylinder => {
            let name = if matches!(kind, Kind::Capsule) {
                "capsule"
            } else {
                "cylinder"
            };
            let half_length = float_attr(value, intern!(py, "half_length"))?;
            let radius = float_attr(value, intern!(py, "radius"))?;
            finite(|| format!("{}.{name}.half_length", prefix()), half_length).and_then(
                |half_length| {
                    let radius = finite(|| format!("{}.{name}.radius", prefix()), radius)?;
                    Ok(if matches!(kind, Kind::Capsule) {
                        ObstacleShape::Capsule {
                            half_length,
                            radius,
                        }
                    } else {
                        ObstacleShape::Cylinder {
                            half_length,
                            radius,
                        }
                    })
                },
            )
        }
        Kind::ConvexHull => with_floats_attr(value, intern!(py, "points"), |values| {
            let field = format!("{}.convex.points", prefix());
            if !values.len().is_multiple_of(3) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "must hold [x, y, z] triples, got {} values (not a multiple of 3)",
                        values.len()
                    ),
                ));
            }
            all_finite(&field, values)?;
            let points: Vec<Point3<f64>> = values
                .chunks_exact(3)
                .map(|p| Point3::new(p[0], p[1], p[2]))
                .collect();
            ObstacleShape::convex_hull(&field, &points)
        })?,
    };
    let shape = match shape {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    let position = with_floats_attr(value, intern!(py, "center"), |v| {
        optional_vector3(|| format!("{}.pose.position", prefix()), v)
    })?;
    let orientation = with_floats_attr(value, intern!(py, "orientation"), |v| {
        rotation(|| format!("{}.pose.orientation", prefix()), v)
    })?;
    // The client sends a velocity only when one of its values is not zero.
    let velocity = with_floats_attr(value, intern!(py, "velocity"), |v| {
        if v.iter().all(|x| *x == 0.0) {
            Ok(Vector3::zeros())
        } else {
            optional_vector3(|| format!("{}.velocity", prefix()), v)
        }
    })?;
    Ok((|| {
        Ok(Obstacle {
            shape,
            pose: Isometry3::from_parts(Translation3::from(position?), orientation?),
            velocity: velocity?,
        })
    })())
}

// ---------------------------------------------------------------------------------------------
// The step's answer as the package's `StepResult` (what `linkavoid.client` builds from the
// service's response).

fn vector_to_py<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyAny> {
    PyArray1::from_slice(py, v).into_any()
}

fn proximity_to_py<'py>(
    py: Python<'py>,
    t: &PyTypes,
    link_names: &[Py<PyString>],
    p: &Proximity,
) -> PyResult<Bound<'py, PyAny>> {
    let link_name = match link_names.get(p.link) {
        Some(name) => name.bind(py).clone(),
        None => PyString::new(py, ""),
    };
    t.proximity.bind(py).call1((
        p.link,
        link_name,
        p.obstacle,
        p.distance,
        vector_to_py(py, p.point_on_link.coords.as_slice()),
        vector_to_py(py, p.point_on_obstacle.coords.as_slice()),
        vector_to_py(py, p.normal.as_slice()),
    ))
}

fn active_point_to_py<'py>(
    py: Python<'py>,
    t: &PyTypes,
    link_names: &[Py<PyString>],
    a: &ActivePoint,
) -> PyResult<Bound<'py, PyAny>> {
    t.active_point.bind(py).call1((
        proximity_to_py(py, t, link_names, &a.proximity)?,
        vector_to_py(py, a.desired_velocity.as_slice()),
        a.weight,
    ))
}

/// The `StepStatus` value of a core status (the numbering of the `.proto`).
pub fn status_value(status: StepStatus) -> u8 {
    match status {
        StepStatus::Tracking => 1,
        StepStatus::Avoiding => 2,
        StepStatus::TaskSuspended => 3,
        StepStatus::Stuck => 4,
        StepStatus::Infeasible => 5,
    }
}

/// A `StepResult`; `qdot` becomes the numpy array without a copy.
pub fn step_result<'py>(
    py: Python<'py>,
    link_names: &[Py<PyString>],
    out: StepOutput,
) -> PyResult<Bound<'py, PyAny>> {
    let t = types(py)?;
    let min_distance = match &out.min_distance {
        Some(p) => proximity_to_py(py, t, link_names, p)?,
        None => py.None().into_bound(py),
    };
    let active = PyList::empty(py);
    for a in &out.active_points {
        active.append(active_point_to_py(py, t, link_names, a)?)?;
    }
    let status = t.statuses[usize::from(status_value(out.status))].bind(py);
    let float = |v: f64| PyFloat::new(py, v).into_any();
    let boolean = |v: bool| PyBool::new(py, v).to_owned().into_any();
    // In the order of the dataclass's fields.
    let fields = [
        PyArray1::from_vec(py, out.qdot).into_any(),
        status.clone(),
        min_distance,
        active.into_any(),
        vector_to_py(py, out.end_effector_velocity.as_slice()),
        float(out.task_residual),
        float(out.velocity_scale),
        boolean(out.position_limited),
        float(out.task_damping),
        float(out.avoidance_damping),
        float(out.escape_weight),
        boolean(out.safety_active),
        float(out.constraint_violation),
    ];
    t.step_result.bind(py).call1(PyTuple::new(py, fields)?)
}
