//! `linkavoid._core`: the linkavoid core in process for Python, a front like the service and the
//! FMU. It converts at its edge (Python and numpy values <-> the core's types, all in
//! `convert`) and calls the same `linkavoid::step` the service calls, with the GIL released.
//!
//! `linkavoid.Controller` is `Controller`: its `step` takes and returns what
//! `linkavoid.StepSession.step` does (the same `StepResult`, the same exceptions), so a program
//! moves between the service and the core in process by changing the line that makes the
//! stepper. `step_many` steps a batch of arms, each with its own obstacles and task, over the
//! cores.

mod convert;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use linkavoid::{Error, Obstacle, Params, RobotModel, StepData, StepInput, StepOutput, Task};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyIndexError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyString};
use rayon::prelude::*;

use convert::{Floats, Floats2};

/// The name the shipped iiwa14 goes by (as on the server).
const IIWA14_NAME: &str = "iiwa14";

/// Batches from this size on are spread over the cores; below it one thread is faster than
/// waking the pool (a step costs about a microsecond).
const PARALLEL_FROM: usize = 16;

/// The core in process for one robot: the model (loaded once, shared read-only) and the scratch
/// data of its steps.
///
/// `Controller(robot="iiwa14")` is the shipped KUKA LBR iiwa 14; `Controller.from_urdf(path)`
/// any serial arm. Safe to share between threads: the step runs without the GIL, and calls on
/// one controller take turns on its scratch data (use one controller per thread for parallel
/// single steps, or `step_many`).
#[pyclass(frozen, module = "linkavoid._core")]
struct Controller {
    name: String,
    model: Arc<RobotModel>,
    defaults: Params,
    data: Mutex<StepData>,
    link_names: Vec<Py<PyString>>,
}

impl Controller {
    fn new_for(py: Python<'_>, name: String, model: RobotModel) -> Self {
        let link_names = model
            .links
            .iter()
            .map(|l| PyString::new(py, &l.name).unbind())
            .collect();
        Self {
            name,
            data: Mutex::new(StepData::new(&model)),
            // The robot's own defaults, as the service gives them (by the description's name).
            defaults: Params::for_robot(&model),
            model: Arc::new(model),
            link_names,
        }
    }

    /// One arm's input, in the order the service checks it: q, task, obstacles, params.
    fn check_q(&self, q: &[f64]) -> Result<(), Error> {
        convert::joint_positions(&self.name, &self.model, q)
    }
}

/// Turns a refusal of the core (or of the conversion) into the package's exception.
fn refused<T>(py: Python<'_>, result: Result<T, Error>) -> PyResult<T> {
    result.map_err(|e| convert::invalid(py, &e))
}

/// The same, the message under `arms[index].` (a batch names the arm).
fn refused_arm<T>(py: Python<'_>, index: usize, result: Result<T, Error>) -> PyResult<T> {
    result.map_err(|e| {
        convert::service_error(py, convert::INVALID_ARGUMENT, format!("arms[{index}].{e}"))
    })
}

#[pymethods]
impl Controller {
    /// The core in process for a robot the package ships (`"iiwa14"`).
    ///
    /// Raises:
    ///     NotFoundError: an unknown robot (the message lists the known ones).
    #[new]
    #[pyo3(signature = (robot = IIWA14_NAME))]
    fn new(py: Python<'_>, robot: &str) -> PyResult<Self> {
        if robot != IIWA14_NAME {
            return Err(convert::service_error(
                py,
                convert::NOT_FOUND,
                format!("robot: unknown robot '{robot}'; robots are: {IIWA14_NAME}"),
            ));
        }
        let model = refused(py, RobotModel::iiwa14())?;
        Ok(Self::new_for(py, IIWA14_NAME.to_string(), model))
    }

    /// The core in process for the serial arm of a URDF file, from `base` (default: the tree's
    /// root) to `tip` (default: the only leaf); `package_paths` are searched for
    /// `package://NAME/...` meshes. `name` (default: the description's robot name) is the one
    /// error messages use, as the server's `--robot NAME=...`.
    ///
    /// Raises:
    ///     InvalidArgumentError: the file cannot be read or is not a usable chain (the message
    ///         says why).
    #[staticmethod]
    #[pyo3(signature = (path, *, tip = None, base = None, name = None, package_paths = None))]
    fn from_urdf(
        py: Python<'_>,
        path: PathBuf,
        tip: Option<String>,
        base: Option<String>,
        name: Option<String>,
        package_paths: Option<Vec<PathBuf>>,
    ) -> PyResult<Self> {
        let options = linkavoid::UrdfOptions {
            base_link: base,
            tip_link: tip,
            package_paths: package_paths.unwrap_or_default(),
            ..Default::default()
        };
        let model = py.detach(|| RobotModel::from_urdf_file(&path, &options));
        let model = refused(py, model)?;
        let name = name.unwrap_or_else(|| model.name.clone());
        Ok(Self::new_for(py, name, model))
    }

    /// One control step (eq. 26): joint velocities for `q` around `obstacles`.
    ///
    /// The arguments and the answer are those of `StepSession.step` and `Client.step`.
    ///
    /// Args:
    ///     q: joint positions, rad, one per joint (a contiguous float64 array is not copied).
    ///     obstacles: the obstacles, world frame (one, a sequence, or None).
    ///     velocity: the desired end-effector velocity `xdot_e`, m/s (or give `goal`).
    ///     goal: the end-effector goal position, m (eq. 5-10 turn it into `xdot_e`).
    ///     params: overrides of the robot's default parameters (`linkavoid.Params`).
    ///     twist: a twist task `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s, world frame).
    ///     pose: a goal pose `[x, y, z, qx, qy, qz, qw]` (m, unit quaternion, world frame).
    ///     rows: the rows a twist or pose tracks: "full" (default), "position",
    ///         "orientation", or six booleans [linear x, y, z, angular x, y, z].
    ///     base_pose: the robot's root in the world `[x, y, z, qx, qy, qz, qw]`; the
    ///         obstacles, the task and the answer are then in the world frame.
    ///     joint_velocity_limits: this step's joint speed limits, rad/s: one value, or one
    ///         per joint (the tighter of these and the description's apply).
    ///
    /// Returns:
    ///     StepResult.
    ///
    /// Raises:
    ///     InvalidArgumentError: a bad value, the message starting with its field path.
    #[pyo3(signature = (
        q, obstacles = None, *, velocity = None, goal = None, params = None, twist = None,
        pose = None, rows = None, base_pose = None, joint_velocity_limits = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        obstacles: Option<&Bound<'py, PyAny>>,
        velocity: Option<&Bound<'py, PyAny>>,
        goal: Option<&Bound<'py, PyAny>>,
        params: Option<&Bound<'py, PyAny>>,
        twist: Option<&Bound<'py, PyAny>>,
        pose: Option<&Bound<'py, PyAny>>,
        rows: Option<&Bound<'py, PyAny>>,
        base_pose: Option<&Bound<'py, PyAny>>,
        joint_velocity_limits: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let q = Floats::new(q)?;
        let extra = convert::PoseTask { twist, pose, rows };
        let task = convert::pose_task(velocity, goal, &extra)?;
        let obstacles = convert::obstacles(obstacles)?;
        let params = convert::params(params, &self.defaults)?;
        let base_pose = convert::base_pose(base_pose)?;
        let limits = joint_velocity_limits.map(Floats::new).transpose()?;
        let limits = match &limits {
            Some(l) => l.read_now(<[f64]>::to_vec)?,
            None => Vec::new(),
        };
        let output = q.with(|q| -> PyResult<StepOutput> {
            refused(py, self.check_q(q))?;
            let task = refused(py, task)?;
            let obstacles = refused(py, obstacles)?;
            let params = refused(py, params)?;
            let base_pose = refused(py, base_pose)?;
            let input = StepInput {
                q,
                obstacles: &obstacles,
                task,
                params: &params,
                base_pose,
                joint_velocity_limits: &limits,
            };
            let result = py.detach(|| {
                let mut data = self.data.lock().unwrap_or_else(|p| p.into_inner());
                linkavoid::step(&self.model, &mut data, &input)
            });
            refused(py, result)
        })??;
        convert::step_result(py, &self.link_names, output)
    }

    /// B control steps in one call: arm `i` at `qs[i]` around `obstacles[i]`, with the task
    /// `velocities[i]` or `goals[i]`, all with the same `params`. Large batches are spread over
    /// the cores, without the GIL.
    ///
    /// Args:
    ///     qs: (B, n) joint positions (a C-contiguous float64 array is not copied).
    ///     obstacles: B entries, each None, one obstacle or a sequence of them (None: no
    ///         obstacle for any arm).
    ///     velocities: (B, 3) desired end-effector velocities, m/s (or give `goals`).
    ///     goals: (B, 3) end-effector goal positions, m.
    ///     params: overrides of the default parameters, for every arm.
    ///
    /// Returns:
    ///     StepBatch: the answers as (B, ...) arrays, and `batch[i]` the full `StepResult`.
    ///
    /// Raises:
    ///     InvalidArgumentError: the first bad value, its path under `arms[i].` (the same
    ///         check and message as the single step's); nothing is stepped then.
    #[pyo3(signature = (qs, obstacles = None, *, velocities = None, goals = None, params = None))]
    fn step_many<'py>(
        slf: &Bound<'py, Self>,
        qs: &Bound<'py, PyAny>,
        obstacles: Option<&Bound<'py, PyAny>>,
        velocities: Option<&Bound<'py, PyAny>>,
        goals: Option<&Bound<'py, PyAny>>,
        params: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<StepBatch> {
        let py = slf.py();
        let this = slf.get();
        let dof = this.model.dof();
        let qs = Floats2::new(qs, "qs")?;
        let arms = qs.rows;
        if qs.cols != dof {
            return Err(convert::service_error(
                py,
                convert::INVALID_ARGUMENT,
                format!(
                    "qs: robot {} has {dof} joints, got {} per arm (shape ({arms}, {}))",
                    this.name, qs.cols, qs.cols
                ),
            ));
        }
        let (task_values, goal) = match (velocities, goals) {
            (Some(v), None) => (Floats2::new(v, "velocities")?, false),
            (None, Some(g)) => (Floats2::new(g, "goals")?, true),
            _ => {
                return Err(pyo3::exceptions::PyValueError::new_err(
                    "task: give exactly one of velocities= or goals=",
                ))
            }
        };
        let task_field = if goal { "goals" } else { "velocities" };
        if task_values.rows != arms || task_values.cols != 3 {
            return Err(convert::service_error(
                py,
                convert::INVALID_ARGUMENT,
                format!(
                    "{task_field}: expected shape ({arms}, 3), got ({}, {})",
                    task_values.rows, task_values.cols
                ),
            ));
        }
        let obstacle_lists: Option<Vec<Bound<'py, PyAny>>> = match obstacles {
            Some(o) if !o.is_none() => {
                let items: Vec<Bound<'py, PyAny>> = o.try_iter()?.collect::<PyResult<_>>()?;
                if items.len() != arms {
                    return Err(convert::service_error(
                        py,
                        convert::INVALID_ARGUMENT,
                        format!(
                            "obstacles: expected {arms} entries (one per arm), got {}",
                            items.len()
                        ),
                    ));
                }
                Some(items)
            }
            _ => None,
        };
        let params = refused(py, convert::params(params, &this.defaults)?)?;

        let t_all = task_values.values.with(|v| v.to_vec())?;
        qs.values.with(|q_all| -> PyResult<StepBatch> {
            let mut tasks = Vec::with_capacity(arms);
            let mut obstacles: Vec<Vec<Obstacle>> = Vec::with_capacity(arms);
            for i in 0..arms {
                refused_arm(py, i, this.check_q(&q_all[i * dof..(i + 1) * dof]))?;
                let t = &t_all[i * 3..i * 3 + 3];
                let task = if goal {
                    task_row("task.goal.position", t).map(|p| Task::Goal(p.into()))
                } else {
                    task_row("task.velocity.linear", t).map(Task::Velocity)
                };
                tasks.push(refused_arm(py, i, task)?);
                obstacles.push(match &obstacle_lists {
                    Some(lists) => refused_arm(py, i, convert::obstacles(Some(&lists[i]))?)?,
                    None => Vec::new(),
                });
            }
            let model = &this.model;
            let results: Vec<Result<StepOutput, Error>> = py.detach(|| {
                let one = |data: &mut StepData, i: usize| {
                    linkavoid::step(
                        model,
                        data,
                        &StepInput {
                            q: &q_all[i * dof..(i + 1) * dof],
                            obstacles: &obstacles[i],
                            task: tasks[i],
                            params: &params,
                            base_pose: None,
                            joint_velocity_limits: &[],
                        },
                    )
                };
                if arms < PARALLEL_FROM {
                    let mut data = StepData::new(model);
                    (0..arms).map(|i| one(&mut data, i)).collect()
                } else {
                    (0..arms)
                        .into_par_iter()
                        .map_init(|| StepData::new(model), one)
                        .collect()
                }
            });
            let mut outputs = Vec::with_capacity(arms);
            for (i, result) in results.into_iter().enumerate() {
                outputs.push(refused_arm(py, i, result)?);
            }
            Ok(StepBatch {
                controller: slf.clone().unbind(),
                outputs,
                dof,
            })
        })?
    }

    /// The robot's name (as in error messages).
    #[getter]
    fn robot(&self) -> &str {
        &self.name
    }

    /// Number of actuated joints (the length of q).
    #[getter]
    fn dof(&self) -> usize {
        self.model.dof()
    }

    /// The actuated joints' names, base to tip (the order of q).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// The rigid bodies' names, base (0) to tip: `Proximity.link` indexes this list.
    #[getter]
    fn link_names(&self) -> Vec<String> {
        self.model.links.iter().map(|l| l.name.clone()).collect()
    }

    /// Lower joint position limits, rad (m).
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_iter(py, self.model.joints.iter().map(|j| j.limits.lower))
    }

    /// Upper joint position limits, rad (m).
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_iter(py, self.model.joints.iter().map(|j| j.limits.upper))
    }

    /// Joint speed limits, rad/s (m/s).
    #[getter]
    fn velocity_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_iter(py, self.model.joints.iter().map(|j| j.limits.velocity))
    }

    /// The step's parameters when a call overrides none, every field set (`linkavoid.Params`).
    #[getter]
    fn default_params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        convert::params_to_py(py, &self.defaults)
    }

    /// This controller: the counterpart of `Client.session()`, so that a control loop written
    /// `with stepper.session() as session:` runs in process unchanged.
    fn session(slf: Bound<'_, Self>) -> Bound<'_, Self> {
        slf
    }

    /// Nothing to release (the counterpart of `StepSession.close`).
    fn close(&self) {}

    fn __enter__(slf: Bound<'_, Self>) -> Bound<'_, Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&self, _args: &Bound<'_, pyo3::types::PyTuple>) {}

    fn __repr__(&self) -> String {
        format!(
            "Controller(robot={:?}, dof={}, links={})",
            self.name,
            self.model.dof(),
            self.model.links.len()
        )
    }
}

/// One task row: three finite values (the service's check of `task.velocity.linear` and
/// `task.goal.position`).
fn task_row(field: &str, values: &[f64]) -> Result<nalgebra::Vector3<f64>, Error> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(nalgebra::Vector3::new(values[0], values[1], values[2])),
        Some(i) => Err(Error::invalid(
            format!("{field}[{i}]"),
            format!("must be finite, got {}", values[i]),
        )),
    }
}

/// The answers of `Controller.step_many`: every diagnostic as a (B, ...) array, and each arm's
/// full `StepResult` as `batch[i]`.
#[pyclass(frozen, module = "linkavoid._core")]
struct StepBatch {
    controller: Py<Controller>,
    outputs: Vec<StepOutput>,
    dof: usize,
}

impl StepBatch {
    fn column<'py>(
        &self,
        py: Python<'py>,
        f: impl Fn(&StepOutput) -> f64,
    ) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_iter(py, self.outputs.iter().map(f))
    }
}

#[pymethods]
impl StepBatch {
    fn __len__(&self) -> usize {
        self.outputs.len()
    }

    /// Arm `index`'s answer as a `StepResult` (negative indices count from the end).
    fn __getitem__<'py>(&self, py: Python<'py>, index: isize) -> PyResult<Bound<'py, PyAny>> {
        let len = self.outputs.len() as isize;
        let i = if index < 0 { index + len } else { index };
        if !(0..len).contains(&i) {
            return Err(PyIndexError::new_err(format!(
                "arm {index} out of range for a batch of {len}"
            )));
        }
        let output = self.outputs[i as usize].clone();
        convert::step_result(py, &self.controller.get().link_names, output)
    }

    /// Every arm's `StepResult`, in order.
    fn results<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        let names = &self.controller.get().link_names;
        for output in &self.outputs {
            list.append(convert::step_result(py, names, output.clone())?)?;
        }
        Ok(list)
    }

    /// (B, n) joint velocities, rad/s.
    #[getter]
    fn qdot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut all = Vec::with_capacity(self.outputs.len() * self.dof);
        for o in &self.outputs {
            all.extend_from_slice(&o.qdot);
        }
        PyArray1::from_vec(py, all).reshape([self.outputs.len(), self.dof])
    }

    /// (B,) `StepStatus` values (1 TRACKING, 2 AVOIDING, 3 TASK_SUSPENDED, 4 STUCK,
    /// 5 INFEASIBLE).
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u8>> {
        PyArray1::from_iter(
            py,
            self.outputs.iter().map(|o| convert::status_value(o.status)),
        )
    }

    /// (B,) smallest signed distance of each arm, m; +inf where no obstacle was within the
    /// influence distance.
    #[getter]
    fn min_distance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.min_distance.map_or(f64::INFINITY, |p| p.distance))
    }

    /// (B,) number of active points of each arm.
    #[getter]
    fn active_points<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        PyArray1::from_iter(
            py,
            self.outputs.iter().map(|o| o.active_points.len() as u32),
        )
    }

    /// (B, 3) the `xdot_e` each arm tracked, m/s.
    #[getter]
    fn end_effector_velocity<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let all: Vec<f64> = self
            .outputs
            .iter()
            .flat_map(|o| o.end_effector_velocity.iter().copied())
            .collect();
        PyArray1::from_vec(py, all).reshape([self.outputs.len(), 3])
    }

    /// (B,) `|J_e qdot - xdot_e|`, m/s.
    #[getter]
    fn task_residual<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.task_residual)
    }

    /// (B,) the factor that brought each arm's joint velocities within their limits.
    #[getter]
    fn velocity_scale<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.velocity_scale)
    }

    /// (B,) whether a joint was slowed near its position limit.
    #[getter]
    fn position_limited<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_iter(py, self.outputs.iter().map(|o| o.position_limited))
    }

    /// (B,) damping of the end-effector pseudo-inverse.
    #[getter]
    fn task_damping<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.task_damping)
    }

    /// (B,) damping of the avoidance pseudo-inverse.
    #[getter]
    fn avoidance_damping<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.avoidance_damping)
    }

    /// (B,) weight of the escape over the task (the blended priority swap), in [0, 1].
    #[getter]
    fn escape_weight<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.escape_weight)
    }

    /// (B,) whether the safety layer changed the eq. 26 command.
    #[getter]
    fn safety_active<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_iter(py, self.outputs.iter().map(|o| o.safety_active))
    }

    /// (B,) the largest velocity-damper violation left, m/s (0 unless INFEASIBLE).
    #[getter]
    fn constraint_violation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.column(py, |o| o.constraint_violation)
    }

    fn __repr__(&self) -> String {
        format!("StepBatch(arms={}, dof={})", self.outputs.len(), self.dof)
    }
}

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Controller>()?;
    m.add_class::<StepBatch>()?;
    m.add("IIWA14_URDF", linkavoid::IIWA14_URDF)?;
    m.add("PARALLEL_FROM", PARALLEL_FROM)?;
    Ok(())
}
