//! The exported C functions called through the Rust ABI, in this process: several instances,
//! threads, saved states and the error paths, each answer compared with `linkavoid::step`
//! called directly on the same inputs (bit for bit: same code, same inputs).

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::PathBuf;
use std::sync::Mutex;

use linkavoid::{Params, RobotModel, StepData, StepInput, Task, UrdfOptions};
use linkavoid_fmu::fmi2::*;
use linkavoid_fmu::fmi3::*;
use linkavoid_fmu::instance::{sphere_obstacle, Status};
use linkavoid_fmu::model_description::{token, FmiVersion};
use linkavoid_fmu::variables::{table, Kind, Var};
use nalgebra::Vector3;

fn urdf_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../urdf")
}

fn model() -> RobotModel {
    RobotModel::from_urdf_file(urdf_dir().join("iiwa14.urdf"), &UrdfOptions::default()).unwrap()
}

/// Messages an FMI 3 instance logged, through `instanceEnvironment`.
#[derive(Default)]
struct Log(Mutex<Vec<(i32, String)>>);

impl Log {
    fn text(&self) -> String {
        let lines = self.0.lock().unwrap();
        lines
            .iter()
            .map(|(_, m)| m.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    }
    fn clear(&self) {
        self.0.lock().unwrap().clear();
    }
}

unsafe extern "C" fn log3(
    env: *mut c_void,
    status: c_int,
    _cat: *const c_char,
    msg: *const c_char,
) {
    // SAFETY: `env` is the `Log` the test passed at instantiation; `msg` a C string.
    let (log, msg) = unsafe { (&*env.cast::<Log>(), CStr::from_ptr(msg)) };
    log.0
        .lock()
        .unwrap()
        .push((status, msg.to_string_lossy().into_owned()));
}

/// A co-simulation instance of either standard, driven the same way.
struct Fmu {
    version: FmiVersion,
    c: *mut c_void,
}

// SAFETY: an instance may be used from any thread, one thread at a time (FMI 2.0 2.1,
// FMI 3.0 2.2.1); each test thread owns its `Fmu`.
unsafe impl Send for Fmu {}

impl Fmu {
    fn new(version: FmiVersion, log: Option<&Log>) -> Self {
        Self::with_resources(version, log, &urdf_dir())
    }

    fn with_resources(version: FmiVersion, log: Option<&Log>, dir: &std::path::Path) -> Self {
        let name = CString::new("test").unwrap();
        let tok = CString::new(token(version)).unwrap();
        let c = match version {
            FmiVersion::V2 => {
                let uri = CString::new(format!("file://{}", dir.display())).unwrap();
                // FMI 2's logger is variadic, which Rust cannot define: these instances log
                // nowhere (the Python tests read FMI 2 log lines through fmpy).
                let callbacks = CallbackFunctions {
                    logger: None,
                    allocate_memory: None,
                    free_memory: None,
                    step_finished: None,
                    component_environment: std::ptr::null_mut(),
                };
                // SAFETY: valid C strings and callbacks for the duration of the call.
                unsafe {
                    fmi2Instantiate(
                        name.as_ptr(),
                        1,
                        tok.as_ptr(),
                        uri.as_ptr(),
                        &callbacks,
                        0,
                        0,
                    )
                }
            }
            FmiVersion::V3 => {
                let path = CString::new(format!("{}/", dir.display())).unwrap();
                let env = log.map_or(std::ptr::null_mut(), |l| {
                    (l as *const Log).cast_mut().cast()
                });
                // SAFETY: valid C strings; `env` outlives the instance in every test.
                unsafe {
                    fmi3InstantiateCoSimulation(
                        name.as_ptr(),
                        tok.as_ptr(),
                        path.as_ptr(),
                        false,
                        false,
                        false,
                        false,
                        std::ptr::null(),
                        0,
                        env,
                        log.map(|_| log3 as linkavoid_fmu::log::Fmi3LogMessage),
                        std::ptr::null(),
                    )
                }
            }
        };
        Self { version, c }
    }

    fn init(&self) {
        // SAFETY: `self.c` is a live instance.
        let st = unsafe {
            match self.version {
                FmiVersion::V2 => {
                    assert_eq!(fmi2SetupExperiment(self.c, 0, 0.0, 0.0, 0, 0.0), Status::Ok);
                    assert_eq!(fmi2EnterInitializationMode(self.c), Status::Ok);
                    fmi2ExitInitializationMode(self.c)
                }
                FmiVersion::V3 => {
                    assert_eq!(
                        fmi3EnterInitializationMode(self.c, false, 0.0, 0.0, false, 0.0),
                        Status::Ok
                    );
                    fmi3ExitInitializationMode(self.c)
                }
            }
        };
        assert_eq!(st, Status::Ok);
    }

    /// Sets the float elements of `var` starting at element `first`.
    fn set(&self, var: Var, first: usize, values: &[f64]) -> Status {
        let v = table().get(var);
        // SAFETY: `self.c` is a live instance; the slices are valid for the call.
        unsafe {
            match self.version {
                FmiVersion::V2 => {
                    let vrs: Vec<u32> = (0..values.len())
                        .map(|k| (v.offset + first + k) as u32)
                        .collect();
                    fmi2SetReal(self.c, vrs.as_ptr(), vrs.len(), values.as_ptr())
                }
                FmiVersion::V3 => {
                    let mut all = self.get(var);
                    all[first..first + values.len()].copy_from_slice(values);
                    let vr = v.fmi3_vr();
                    fmi3SetFloat64(self.c, &vr, 1, all.as_ptr(), all.len())
                }
            }
        }
    }

    fn set_int(&self, var: Var, value: i32) -> Status {
        let v = table().get(var);
        // SAFETY: `self.c` is a live instance.
        unsafe {
            match self.version {
                FmiVersion::V2 => fmi2SetInteger(self.c, &(v.offset as u32), 1, &value),
                FmiVersion::V3 => fmi3SetInt32(self.c, &v.fmi3_vr(), 1, &value, 1),
            }
        }
    }

    fn set_bool(&self, var: Var, value: bool) -> Status {
        let v = table().get(var);
        // SAFETY: `self.c` is a live instance.
        unsafe {
            match self.version {
                FmiVersion::V2 => {
                    fmi2SetBoolean(self.c, &(v.offset as u32), 1, &c_int::from(value))
                }
                FmiVersion::V3 => fmi3SetBoolean(self.c, &v.fmi3_vr(), 1, &u8::from(value), 1),
            }
        }
    }

    fn get(&self, var: Var) -> Vec<f64> {
        let v = table().get(var);
        assert_eq!(v.kind, Kind::Float);
        let mut out = vec![f64::NAN; v.len()];
        // SAFETY: `self.c` is a live instance; `out` holds the variable's elements.
        let st = unsafe {
            match self.version {
                FmiVersion::V2 => {
                    let vrs: Vec<u32> = (0..v.len()).map(|k| (v.offset + k) as u32).collect();
                    fmi2GetReal(self.c, vrs.as_ptr(), vrs.len(), out.as_mut_ptr())
                }
                FmiVersion::V3 => {
                    fmi3GetFloat64(self.c, &v.fmi3_vr(), 1, out.as_mut_ptr(), out.len())
                }
            }
        };
        assert_eq!(st, Status::Ok);
        out
    }

    fn do_step(&self, t: f64, h: f64) -> Status {
        // SAFETY: `self.c` is a live instance; the out-pointers are valid.
        unsafe {
            match self.version {
                FmiVersion::V2 => fmi2DoStep(self.c, t, h, 1),
                FmiVersion::V3 => {
                    let (mut a, mut b, mut e, mut last) = (true, true, true, f64::NAN);
                    let st = fmi3DoStep(self.c, t, h, true, &mut a, &mut b, &mut e, &mut last);
                    if st == Status::Ok {
                        assert!(!a && !b && !e, "doStep out-flags must be written false");
                        assert_eq!(last, t + h);
                    }
                    st
                }
            }
        }
    }

    fn serialized_state(&self) -> Vec<u8> {
        let mut state: *mut c_void = std::ptr::null_mut();
        let mut size = 0usize;
        // SAFETY: `self.c` is a live instance; `state` is made and freed here.
        unsafe {
            let (get, size_of, ser, free): (StateSlotFn, StateSizeFn, SerializeFn, StateSlotFn) =
                match self.version {
                    FmiVersion::V2 => (
                        fmi2GetFMUstate,
                        fmi2SerializedFMUstateSize,
                        serialize2,
                        fmi2FreeFMUstate,
                    ),
                    FmiVersion::V3 => (
                        fmi3GetFMUState,
                        fmi3SerializedFMUStateSize,
                        fmi3SerializeFMUState,
                        fmi3FreeFMUState,
                    ),
                };
            assert_eq!(get(self.c, &mut state), Status::Ok);
            assert_eq!(size_of(self.c, state, &mut size), Status::Ok);
            let mut bytes = vec![0u8; size];
            assert_eq!(ser(self.c, state, bytes.as_mut_ptr(), size), Status::Ok);
            assert_eq!(free(self.c, &mut state), Status::Ok);
            assert!(state.is_null());
            bytes
        }
    }

    fn restore_serialized(&self, bytes: &[u8]) -> Status {
        let mut state: *mut c_void = std::ptr::null_mut();
        // SAFETY: `self.c` is a live instance; `state` is made and freed here.
        unsafe {
            let st = match self.version {
                FmiVersion::V2 => {
                    fmi2DeSerializeFMUstate(self.c, bytes.as_ptr().cast(), bytes.len(), &mut state)
                }
                FmiVersion::V3 => {
                    fmi3DeserializeFMUState(self.c, bytes.as_ptr(), bytes.len(), &mut state)
                }
            };
            if st != Status::Ok {
                return st;
            }
            let st = match self.version {
                FmiVersion::V2 => fmi2SetFMUstate(self.c, state),
                FmiVersion::V3 => fmi3SetFMUState(self.c, state),
            };
            match self.version {
                FmiVersion::V2 => fmi2FreeFMUstate(self.c, &mut state),
                FmiVersion::V3 => fmi3FreeFMUState(self.c, &mut state),
            };
            st
        }
    }
}

type StateSlotFn = unsafe extern "C" fn(*mut c_void, *mut *mut c_void) -> Status;
type StateSizeFn = unsafe extern "C" fn(*mut c_void, *mut c_void, *mut usize) -> Status;
type SerializeFn = unsafe extern "C" fn(*mut c_void, *mut c_void, *mut u8, usize) -> Status;

/// `fmi2SerializeFMUstate` with FMI 3's byte type.
unsafe extern "C" fn serialize2(c: *mut c_void, s: *mut c_void, b: *mut u8, n: usize) -> Status {
    // SAFETY: forwarded unchanged; `c_char` and `u8` have the same layout.
    unsafe { fmi2SerializeFMUstate(c, s, b.cast(), n) }
}

impl Drop for Fmu {
    fn drop(&mut self) {
        // SAFETY: `self.c` is a live instance (or NULL), not used afterwards.
        unsafe {
            match self.version {
                FmiVersion::V2 => fmi2FreeInstance(self.c),
                FmiVersion::V3 => fmi3FreeInstance(self.c),
            }
        }
    }
}

/// One sphere obstacle: centre, radius, velocity.
type Sphere = ([f64; 3], f64, [f64; 3]);

fn set_obstacles(fmu: &Fmu, spheres: &[Sphere]) {
    assert_eq!(
        fmu.set_int(Var::NObstacles, spheres.len() as i32),
        Status::Ok
    );
    for (k, (c, r, v)) in spheres.iter().enumerate() {
        assert_eq!(fmu.set(Var::ObstacleCenter, 3 * k, c), Status::Ok);
        assert_eq!(fmu.set(Var::ObstacleRadius, k, &[*r]), Status::Ok);
        assert_eq!(fmu.set(Var::ObstacleVelocity, 3 * k, v), Status::Ok);
    }
}

/// The core's own answer.
fn core_qdot(
    model: &RobotModel,
    q: &[f64],
    spheres: &[Sphere],
    task: Task,
    params: &Params,
) -> Vec<f64> {
    let obstacles: Vec<_> = spheres
        .iter()
        .map(|(c, r, v)| sphere_obstacle(*c, *r, *v))
        .collect();
    let mut data = StepData::new(model);
    let input = StepInput {
        q,
        obstacles: &obstacles,
        task,
        params,
    };
    linkavoid::step(model, &mut data, &input).unwrap().qdot
}

const Q0: [f64; 7] = [0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0];
const NEAR_FOREARM: Sphere = ([0.35, 0.18, 0.75], 0.06, [0.0, -0.1, 0.0]);
const NEAR_WRIST: Sphere = ([0.55, -0.15, 0.45], 0.05, [0.0, 0.0, 0.0]);

fn q_at(k: usize, dir: f64) -> Vec<f64> {
    Q0.iter()
        .enumerate()
        .map(|(i, q)| q + dir * 1e-4 * k as f64 * (1.0 + i as f64 / 7.0))
        .collect()
}

#[test]
fn two_instances_with_different_inputs_give_their_own_answers() {
    let model = model();
    for version in [FmiVersion::V2, FmiVersion::V3] {
        let a = Fmu::new(version, None);
        let b = Fmu::new(version, None);
        a.init();
        b.init();
        set_obstacles(&a, &[NEAR_FOREARM]);
        set_obstacles(&b, &[NEAR_WRIST]);
        let xdot = [0.05, 0.0, -0.02];
        assert_eq!(a.set(Var::EndEffectorVelocity, 0, &xdot), Status::Ok);
        assert_eq!(b.set_bool(Var::UseGoal, true), Status::Ok);
        assert_eq!(b.set(Var::Goal, 0, &[0.4, 0.1, 0.6]), Status::Ok);
        let params = Params::default();
        for k in 0..20 {
            let (qa, qb) = (q_at(k, 1.0), q_at(k, -1.0));
            assert_eq!(a.set(Var::Q, 0, &qa), Status::Ok);
            assert_eq!(b.set(Var::Q, 0, &qb), Status::Ok);
            let t = k as f64 * 1e-3;
            assert_eq!(a.do_step(t, 1e-3), Status::Ok);
            assert_eq!(b.do_step(t, 1e-3), Status::Ok);
            let want_a = core_qdot(
                &model,
                &qa,
                &[NEAR_FOREARM],
                Task::Velocity(Vector3::from(xdot)),
                &params,
            );
            let want_b = core_qdot(
                &model,
                &qb,
                &[NEAR_WRIST],
                Task::Goal([0.4, 0.1, 0.6].into()),
                &params,
            );
            assert_ne!(want_a, want_b);
            assert_eq!(a.get(Var::Qdot), want_a, "{version:?} instance a, step {k}");
            assert_eq!(b.get(Var::Qdot), want_b, "{version:?} instance b, step {k}");
        }
    }
}

#[test]
fn eight_threads_of_2000_steps_each_give_the_core_answers() {
    let handles: Vec<_> = (0..8)
        .map(|thread| {
            std::thread::spawn(move || {
                let model = model();
                let version = if thread % 2 == 0 {
                    FmiVersion::V2
                } else {
                    FmiVersion::V3
                };
                let fmu = Fmu::new(version, None);
                fmu.init();
                let sphere = if thread % 3 == 0 {
                    NEAR_WRIST
                } else {
                    NEAR_FOREARM
                };
                set_obstacles(&fmu, &[sphere]);
                let xdot = [0.01 * thread as f64, 0.02, -0.01];
                assert_eq!(fmu.set(Var::EndEffectorVelocity, 0, &xdot), Status::Ok);
                let dir = if thread % 2 == 0 { 1.0 } else { -1.0 } * (1.0 + thread as f64 / 8.0);
                let params = Params::default();
                let task = Task::Velocity(Vector3::from(xdot));
                let mut active = 0;
                for k in 0..2000 {
                    let q = q_at(k, dir * 0.1);
                    assert_eq!(fmu.set(Var::Q, 0, &q), Status::Ok);
                    assert_eq!(fmu.do_step(k as f64 * 1e-3, 1e-3), Status::Ok);
                    let want = core_qdot(&model, &q, &[sphere], task, &params);
                    assert_eq!(fmu.get(Var::Qdot), want, "thread {thread} step {k}");
                    active += usize::from(fmu.get(Var::MinDistance)[0] < params.influence_distance);
                }
                active
            })
        })
        .collect();
    let active: Vec<usize> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    // Every thread's run had its obstacle within the influence distance at some step.
    assert!(active.iter().all(|&n| n > 0), "{active:?}");
}

#[test]
fn a_restored_state_continues_exactly_in_a_fresh_instance() {
    for version in [FmiVersion::V2, FmiVersion::V3] {
        let a = Fmu::new(version, None);
        a.init();
        set_obstacles(&a, &[NEAR_FOREARM, NEAR_WRIST]);
        assert_eq!(a.set_bool(Var::UseGoal, true), Status::Ok);
        assert_eq!(a.set(Var::Goal, 0, &[0.4, 0.1, 0.6]), Status::Ok);
        assert_eq!(a.set(Var::Damping, 0, &[0.03]), Status::Ok);
        let mut q = Q0.to_vec();
        let h = 1e-3;
        // The loop integrates qdot into q: the state carries what the next step needs.
        let step = |fmu: &Fmu, k: usize, q: &mut Vec<f64>| {
            assert_eq!(fmu.set(Var::Q, 0, q), Status::Ok);
            assert_eq!(fmu.do_step(k as f64 * h, h), Status::Ok);
            let qdot = fmu.get(Var::Qdot);
            for (qi, vi) in q.iter_mut().zip(&qdot) {
                *qi += h * vi;
            }
            (qdot, fmu.get(Var::Time)[0])
        };
        for k in 0..30 {
            step(&a, k, &mut q);
        }
        let bytes = a.serialized_state();
        let q_saved = q.clone();
        let original: Vec<_> = (30..60).map(|k| step(&a, k, &mut q)).collect();

        let b = Fmu::new(version, None);
        b.init();
        assert_eq!(b.restore_serialized(&bytes), Status::Ok);
        let mut q = q_saved.clone();
        let continued: Vec<_> = (30..60).map(|k| step(&b, k, &mut q)).collect();
        assert_eq!(continued, original, "{version:?}");

        // The same bytes also restore the original instance, and garbage is refused.
        assert_eq!(a.restore_serialized(&bytes), Status::Ok);
        let mut q = q_saved;
        let again: Vec<_> = (30..60).map(|k| step(&a, k, &mut q)).collect();
        assert_eq!(again, original);
        assert_eq!(
            b.restore_serialized(&bytes[..bytes.len() - 3]),
            Status::Error
        );
        assert_eq!(b.restore_serialized(b"not a state"), Status::Error);
    }
}

#[test]
fn calls_in_the_wrong_state_are_refused_and_logged() {
    let log = Log::default();
    let fmu = Fmu::new(FmiVersion::V3, Some(&log));
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Error);
    assert!(
        log.text()
            .contains("fmi3DoStep: not allowed in state Instantiated"),
        "{}",
        log.text()
    );
    log.clear();
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi3ExitInitializationMode(fmu.c) }, Status::Error);
    assert!(
        log.text()
            .contains("fmi3ExitInitializationMode: not allowed"),
        "{}",
        log.text()
    );
    fmu.init();
    log.clear();
    assert_eq!(
        // SAFETY: live instance.
        unsafe { fmi3EnterInitializationMode(fmu.c, false, 0.0, 0.0, false, 0.0) },
        Status::Error
    );
    assert!(
        log.text().contains("not allowed in state Step"),
        "{}",
        log.text()
    );
    // A fixed parameter cannot change after initialization.
    log.clear();
    let name = CString::new("other.urdf").unwrap();
    let vr = table().get(Var::RobotFile).fmi3_vr();
    assert_eq!(
        // SAFETY: live instance, valid string array.
        unsafe { fmi3SetString(fmu.c, &vr, 1, &name.as_ptr(), 1) },
        Status::Error
    );
    assert!(
        log.text()
            .contains("robot_file: a Fixed Parameter cannot be set in state Step"),
        "{}",
        log.text()
    );
    // The instance is still usable after refused calls.
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Ok);
    assert_eq!(fmu.do_step(1e-3, 0.0), Status::Error);
    assert!(
        log.text()
            .contains("communicationStepSize must be positive"),
        "{}",
        log.text()
    );
    // Terminate, then nothing but Reset / Free; Reset starts over from the start values.
    log.clear();
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi3Terminate(fmu.c) }, Status::Ok);
    assert_eq!(fmu.do_step(2e-3, 1e-3), Status::Error);
    assert!(
        log.text().contains("not allowed in state Terminated"),
        "{}",
        log.text()
    );
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi3Reset(fmu.c) }, Status::Ok);
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Error);
    fmu.init();
    assert_eq!(fmu.get(Var::Damping), vec![Params::default().max_damping]);
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Ok);
    // Unsupported functions say so.
    log.clear();
    // SAFETY: live instance.
    assert_eq!(unsafe { fmi3EnterEventMode(fmu.c) }, Status::Error);
    assert!(
        log.text().contains("fmi3EnterEventMode: not supported"),
        "{}",
        log.text()
    );
}

#[test]
fn bad_references_nan_and_out_of_range_inputs_are_refused_naming_the_variable() {
    let log = Log::default();
    let fmu = Fmu::new(FmiVersion::V3, Some(&log));
    fmu.init();
    set_obstacles(&fmu, &[NEAR_FOREARM]);
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Ok);
    let before = fmu.get(Var::Qdot);

    let mut q = Q0.to_vec();
    q[2] = f64::NAN;
    assert_eq!(fmu.set(Var::Q, 0, &q), Status::Error);
    assert!(
        log.text().contains("q[3]: must be finite, got NaN"),
        "{}",
        log.text()
    );
    // Nothing was set: the next step is computed from the old q and is finite.
    assert_eq!(fmu.do_step(1e-3, 1e-3), Status::Ok);
    let after = fmu.get(Var::Qdot);
    assert_eq!(after, before);
    assert!(after.iter().all(|x| x.is_finite()));

    log.clear();
    assert_eq!(
        fmu.set(Var::ObstacleCenter, 4, &[f64::INFINITY]),
        Status::Error
    );
    assert!(
        log.text()
            .contains("obstacle_center[2,2]: must be finite, got inf"),
        "{}",
        log.text()
    );

    log.clear();
    assert_eq!(fmu.set_int(Var::NObstacles, 17), Status::Error);
    assert!(
        log.text()
            .contains("n_obstacles: 17 is above the maximum 16"),
        "{}",
        log.text()
    );

    log.clear();
    let mut out = [0.0; 1];
    assert_eq!(
        // SAFETY: live instance; `out` holds one element.
        unsafe { fmi3GetFloat64(fmu.c, &9999, 1, out.as_mut_ptr(), 1) },
        Status::Error
    );
    assert!(
        log.text().contains("unknown Float value reference 9999"),
        "{}",
        log.text()
    );
    log.clear();
    let mut n = [0i32; 7];
    let q_vr = table().get(Var::Q).fmi3_vr();
    assert_eq!(
        // SAFETY: live instance; `n` holds seven elements.
        unsafe { fmi3GetInt32(fmu.c, &q_vr, 1, n.as_mut_ptr(), 7) },
        Status::Error
    );
    assert!(
        log.text().contains("is q of type Float, not Int"),
        "{}",
        log.text()
    );
    log.clear();
    assert_eq!(
        // SAFETY: live instance; `out` holds one element but q has seven.
        unsafe { fmi3GetFloat64(fmu.c, &q_vr, 1, out.as_mut_ptr(), 1) },
        Status::Error
    );
    assert!(
        log.text()
            .contains("1 values given for value references holding 7"),
        "{}",
        log.text()
    );

    // A value only the core can judge: a zero radius in a row in use.
    log.clear();
    assert_eq!(fmu.set(Var::ObstacleRadius, 0, &[0.0]), Status::Ok);
    assert_eq!(fmu.do_step(2e-3, 1e-3), Status::Error);
    assert!(log.text().contains("obstacle_radius[1]"), "{}", log.text());
    assert_eq!(fmu.get(Var::Qdot), before);
}

#[test]
fn a_missing_robot_file_or_a_wrong_token_refuses_to_instantiate_with_a_reason() {
    let log = Log::default();
    let fmu = Fmu::with_resources(
        FmiVersion::V3,
        Some(&log),
        std::path::Path::new("/nonexistent/resources"),
    );
    assert!(fmu.c.is_null());
    let text = log.text();
    assert!(
        text.contains("fmi3InstantiateCoSimulation: robot_file:"),
        "{text}"
    );
    assert!(
        text.contains("/nonexistent/resources/iiwa14.urdf"),
        "{text}"
    );

    log.clear();
    let name = CString::new("x").unwrap();
    let bad = CString::new("not-the-token").unwrap();
    let env = (&log as *const Log).cast_mut().cast();
    // SAFETY: valid C strings; `log` outlives the call.
    let c = unsafe {
        fmi3InstantiateCoSimulation(
            name.as_ptr(),
            bad.as_ptr(),
            std::ptr::null(),
            false,
            false,
            false,
            false,
            std::ptr::null(),
            0,
            env,
            Some(log3),
            std::ptr::null(),
        )
    };
    assert!(c.is_null());
    assert!(
        log.text()
            .contains("instantiationToken 'not-the-token' does not match"),
        "{}",
        log.text()
    );

    // A robot file changed before initialization is loaded at ExitInitializationMode.
    log.clear();
    let fmu = Fmu::new(FmiVersion::V3, Some(&log));
    let missing = CString::new("missing.urdf").unwrap();
    let vr = table().get(Var::RobotFile).fmi3_vr();
    // SAFETY: live instance, valid strings.
    unsafe {
        assert_eq!(
            fmi3SetString(fmu.c, &vr, 1, &missing.as_ptr(), 1),
            Status::Ok
        );
        assert_eq!(
            fmi3EnterInitializationMode(fmu.c, false, 0.0, 0.0, false, 0.0),
            Status::Ok
        );
        assert_eq!(fmi3ExitInitializationMode(fmu.c), Status::Error);
    }
    assert!(
        log.text().contains("robot_file:") && log.text().contains("missing.urdf"),
        "{}",
        log.text()
    );
}

#[test]
fn every_log_line_names_its_call_once() {
    let log = Log::default();
    let fmu = Fmu::new(FmiVersion::V3, Some(&log));
    let q_vr = table().get(Var::Q).fmi3_vr();
    let mut out = [0.0f64; 7];
    let mut out32 = [0.0f32; 7];
    // SAFETY: live instance; the arrays hold what is announced.
    unsafe {
        assert_eq!(
            fmi3GetFloat64(fmu.c, &q_vr, 1, out.as_mut_ptr(), 7),
            Status::Error
        );
        assert_eq!(
            fmi3GetFloat32(fmu.c, &q_vr, 1, out32.as_mut_ptr(), 7),
            Status::Error
        );
        assert_eq!(fmi3Terminate(fmu.c), Status::Error);
        assert_eq!(fmi3ExitConfigurationMode(fmu.c), Status::Error);
    }
    assert_eq!(fmu.do_step(0.0, 1e-3), Status::Error);
    let text = log.text();
    assert!(
        text.contains("fmi3GetFloat32: value reference 1 is q of type Float"),
        "{text}"
    );
    let lines: Vec<_> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    for line in lines {
        let (call, rest) = line.split_once(": ").expect("a line starts with its call");
        assert!(call.starts_with("fmi3"), "{line}");
        assert!(!rest.contains(call), "{line}");
    }
}

/// Byte offset, in a serialized state, of storage element `index` of `kind` (the layout of
/// `SavedState::serialize`: magic, format, table token, four sizes, then floats, ints, ...).
fn state_offset(kind: Kind, index: usize) -> usize {
    let header = 4 + 4 + token(FmiVersion::V2).len() + 4 * 4;
    match kind {
        Kind::Float => header + 8 * index,
        Kind::Int => header + 8 * table().sizes[0] + 4 * index,
        _ => unreachable!("only numbers are tampered with"),
    }
}

#[test]
fn a_tampered_but_well_formed_state_is_refused_naming_the_value() {
    let n_obstacles = state_offset(Kind::Int, table().get(Var::NObstacles).offset);
    let time = state_offset(Kind::Float, table().get(Var::Time).offset);
    let radius_2 = state_offset(Kind::Float, table().get(Var::ObstacleRadius).offset + 1);
    let q_5 = state_offset(Kind::Float, table().get(Var::Q).offset + 4);
    let status = state_offset(Kind::Int, table().get(Var::Status).offset);
    let cases: [(usize, Vec<u8>, &str); 5] = [
        (
            n_obstacles,
            1000i32.to_le_bytes().to_vec(),
            "n_obstacles: 1000 is above the maximum 16",
        ),
        (
            time,
            f64::NAN.to_le_bytes().to_vec(),
            "time: must be finite, got NaN",
        ),
        (
            radius_2,
            (-1.0f64).to_le_bytes().to_vec(),
            "obstacle_radius[2]: -1 is below the minimum 0",
        ),
        (
            q_5,
            f64::INFINITY.to_le_bytes().to_vec(),
            "q[5]: must be finite, got inf",
        ),
        (
            status,
            7i32.to_le_bytes().to_vec(),
            "status: 7 is above the maximum 4",
        ),
    ];
    let log = Log::default();
    for version in [FmiVersion::V2, FmiVersion::V3] {
        let fmu = Fmu::new(version, Some(&log));
        fmu.init();
        set_obstacles(&fmu, &[NEAR_FOREARM]);
        assert_eq!(fmu.do_step(0.0, 1e-3), Status::Ok);
        let bytes = fmu.serialized_state();
        assert_eq!(fmu.restore_serialized(&bytes), Status::Ok);
        for (at, value, fmi3_message) in &cases {
            let mut tampered = bytes.clone();
            tampered[*at..*at + value.len()].copy_from_slice(value);
            log.clear();
            assert_eq!(
                fmu.restore_serialized(&tampered),
                Status::Error,
                "{version:?} {fmi3_message}"
            );
            if version == FmiVersion::V3 {
                // FMI 2 instances here log nowhere (see `Fmu::with_resources`); the Python
                // tests read the FMI 2 line through fmpy.
                let want = format!("fmi3DeserializeFMUState: bad serialized state: {fmi3_message}");
                assert!(log.text().contains(&want), "{}", log.text());
            }
        }
        // Nothing was restored: the instance steps on from where it was.
        assert_eq!(fmu.do_step(1e-3, 1e-3), Status::Ok);
        assert_eq!(fmu.get(Var::Time), vec![2e-3]);
    }
}
