//! The FMI 2.0 co-simulation interface: all 34 functions of the common and co-simulation API
//! (FMI 2.0.5, 2.3 and 4.2). Each converts its C arguments and calls [`Instance`]; the
//! model-exchange-only and asynchronous ones log and return `fmi2Error`.

#![allow(non_snake_case)]

use std::ffi::{c_char, c_int, c_uint, c_void};
use std::path::PathBuf;

use crate::ffi::{guard, opt_str, resource_dir, slice, slice_mut, with_instance};
use crate::instance::{check_float, check_int, Failure, Instance, SavedState, State, Status};
use crate::log::{c_string, Category, Fmi2Logger, Logger, Sink};
use crate::model_description::{token, FmiVersion};
use crate::variables::Kind;

/// `fmi2Component`.
pub type Component = *mut c_void;
/// `fmi2FMUstate`.
pub type FmuState = *mut c_void;

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<Fmi2Logger>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, c_int)>,
    pub component_environment: *mut c_void,
}

const FMI2_CO_SIMULATION: c_int = 1;

/// `fmi2GetTypesPlatform`.
#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

/// `fmi2GetVersion`.
#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// `fmi2SetDebugLogging`.
///
/// # Safety
/// `c` is an instance of this FMU; `categories` holds `n_categories` C strings.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: Component,
    logging_on: c_int,
    n_categories: usize,
    categories: *const *const c_char,
) -> Status {
    with_instance(c, "fmi2SetDebugLogging", |inst| {
        // SAFETY: per this function's contract.
        let cats = unsafe { slice(categories, n_categories, "categories") }?;
        let names: Vec<String> = cats
            .iter()
            // SAFETY: each entry is a C string per this function's contract.
            .map(|&p| unsafe { opt_str(p) }.unwrap_or_default())
            .collect();
        inst.logger
            .set_debug_logging(logging_on != 0, &names)
            .map_err(Failure::error)
    })
}

/// `fmi2Instantiate`: checks the type and GUID, reads the resource URI and loads the robot
/// file; logs the reason and returns NULL when any of that fails.
///
/// # Safety
/// The strings are NULL or NUL-terminated; `functions` is NULL or a valid
/// `fmi2CallbackFunctions`.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    fmu_guid: *const c_char,
    fmu_resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> Component {
    guard(std::ptr::null_mut(), || {
        // SAFETY: NULL or a valid struct per this function's contract.
        let callbacks = unsafe { functions.as_ref() };
        let sink = match callbacks.and_then(|f| f.logger) {
            Some(l) => Sink::Fmi2(l),
            None => Sink::None,
        };
        let environment = callbacks.map_or(std::ptr::null_mut(), |f| f.component_environment);
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let name = unsafe { opt_str(instance_name) };
        let logger = Logger::new(
            sink,
            environment,
            name.as_deref().unwrap_or("?"),
            logging_on != 0,
        );
        let fail = |message: String| {
            logger.log(
                Status::Error,
                Category::Error,
                &format!("fmi2Instantiate: {message}"),
            );
            std::ptr::null_mut()
        };
        if name.is_none() {
            return fail("instanceName is NULL".into());
        }
        if fmu_type != FMI2_CO_SIMULATION {
            return fail(format!(
                "fmuType {fmu_type} requested; this FMU supports co-simulation ({FMI2_CO_SIMULATION}) only"
            ));
        }
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let guid = unsafe { opt_str(fmu_guid) }.unwrap_or_default();
        if guid != token(FmiVersion::V2) {
            return fail(format!(
                "GUID '{guid}' does not match this binary's '{}' (modelDescription.xml from another build?)",
                token(FmiVersion::V2)
            ));
        }
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let resources: Option<PathBuf> = match unsafe { opt_str(fmu_resource_location) } {
            None => None,
            Some(uri) => match resource_dir(&uri) {
                Ok(dir) => Some(dir),
                Err(e) => return fail(e),
            },
        };
        match Instance::new(FmiVersion::V2, logger, resources) {
            Ok(instance) => Box::into_raw(Box::new(instance)).cast(),
            Err(e) => {
                let logger = Logger::new(sink, environment, name.as_deref().unwrap_or("?"), true);
                logger.log(
                    Status::Error,
                    Category::Error,
                    &format!("fmi2Instantiate: {e}"),
                );
                std::ptr::null_mut()
            }
        }
    })
}

/// `fmi2FreeInstance`.
///
/// # Safety
/// `c` is NULL or an instance of this FMU, not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
    if c.is_null() {
        return;
    }
    guard((), || {
        // SAFETY: made by `Box::into_raw` in fmi2Instantiate and freed only here.
        drop(unsafe { Box::from_raw(c.cast::<Instance>()) });
    });
}

/// `fmi2SetupExperiment`: records the start time (tolerance and stop time are not used).
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Component,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: c_int,
    _stop_time: f64,
) -> Status {
    with_instance(c, "fmi2SetupExperiment", |inst| {
        inst.require("fmi2SetupExperiment", &[State::Instantiated])?;
        if !start_time.is_finite() {
            return Err(Failure::error(format!(
                "startTime must be finite, got {start_time}"
            )));
        }
        inst.set_time(start_time);
        Ok(())
    })
}

/// `fmi2EnterInitializationMode`.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
    with_instance(c, "fmi2EnterInitializationMode", |inst| {
        let t = inst.time();
        inst.enter_initialization("fmi2EnterInitializationMode", t)
    })
}

/// `fmi2ExitInitializationMode`: computes the outputs at the start time.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    with_instance(c, "fmi2ExitInitializationMode", |inst| {
        inst.exit_initialization("fmi2ExitInitializationMode")
    })
}

/// `fmi2Terminate`.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: Component) -> Status {
    with_instance(c, "fmi2Terminate", |inst| {
        inst.require("fmi2Terminate", &[State::Step])?;
        inst.state = State::Terminated;
        Ok(())
    })
}

/// `fmi2Reset`: back to the state after instantiation, with the start values.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: Component) -> Status {
    with_instance(c, "fmi2Reset", Instance::reset)
}

/// `fmi2GetReal`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *mut f64,
) -> Status {
    with_instance(c, "fmi2GetReal", |inst| {
        // SAFETY: per this function's contract.
        let (vr, out) = unsafe { (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?) };
        inst.get("fmi2GetReal", Kind::Float, vr, out, |v, i| v.floats[i])
    })
}

/// `fmi2GetInteger`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *mut c_int,
) -> Status {
    with_instance(c, "fmi2GetInteger", |inst| {
        // SAFETY: per this function's contract.
        let (vr, out) = unsafe { (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?) };
        inst.get("fmi2GetInteger", Kind::Int, vr, out, |v, i| v.ints[i])
    })
}

/// `fmi2GetBoolean`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *mut c_int,
) -> Status {
    with_instance(c, "fmi2GetBoolean", |inst| {
        // SAFETY: per this function's contract.
        let (vr, out) = unsafe { (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?) };
        inst.get("fmi2GetBoolean", Kind::Bool, vr, out, |v, i| {
            c_int::from(v.bools[i])
        })
    })
}

/// `fmi2GetString`: the strings stay valid until the next call on this instance.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *mut *const c_char,
) -> Status {
    with_instance(c, "fmi2GetString", |inst| {
        // SAFETY: per this function's contract.
        let (vr, out) = unsafe { (slice(vr, nvr, "vr")?, slice_mut(value, nvr, "value")?) };
        let mut strings = vec![String::new(); nvr];
        inst.get("fmi2GetString", Kind::Str, vr, &mut strings, |v, i| {
            v.strings[i].clone()
        })?;
        inst.string_buffer = strings.iter().map(|s| c_string(s)).collect();
        for (slot, s) in out.iter_mut().zip(&inst.string_buffer) {
            *slot = s.as_ptr();
        }
        Ok(())
    })
}

/// `fmi2SetReal`: refuses NaN, infinities and values outside the declared bounds, naming the
/// variable; nothing is set when one value is refused.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *const f64,
) -> Status {
    with_instance(c, "fmi2SetReal", |inst| {
        // SAFETY: per this function's contract.
        let (vr, values) = unsafe { (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?) };
        inst.set(Kind::Float, vr, values, check_float, |v, i, x| {
            v.floats[i] = x
        })
    })
}

/// `fmi2SetInteger`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *const c_int,
) -> Status {
    with_instance(c, "fmi2SetInteger", |inst| {
        // SAFETY: per this function's contract.
        let (vr, values) = unsafe { (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?) };
        inst.set(Kind::Int, vr, values, check_int, |v, i, x| v.ints[i] = x)
    })
}

/// `fmi2SetBoolean`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *const c_int,
) -> Status {
    with_instance(c, "fmi2SetBoolean", |inst| {
        // SAFETY: per this function's contract.
        let (vr, values) = unsafe { (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?) };
        inst.set(
            Kind::Bool,
            vr,
            values,
            |_, x| Ok(x != 0),
            |v, i, x| v.bools[i] = x,
        )
    })
}

/// `fmi2SetString`.
///
/// # Safety
/// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements, each a C string.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: Component,
    vr: *const c_uint,
    nvr: usize,
    value: *const *const c_char,
) -> Status {
    with_instance(c, "fmi2SetString", |inst| {
        // SAFETY: per this function's contract.
        let (vr, values) = unsafe { (slice(vr, nvr, "vr")?, slice(value, nvr, "value")?) };
        inst.set(
            Kind::Str,
            vr,
            values,
            |_, p| {
                // SAFETY: each entry is NULL or a C string per this function's contract.
                unsafe { opt_str(p) }.ok_or_else(|| "NULL string".to_string())
            },
            |v, i, s| v.strings[i] = s,
        )
    })
}

const STATE_CALLS: &[State] = &[
    State::Instantiated,
    State::Initialization,
    State::Step,
    State::Terminated,
];

/// `fmi2GetFMUstate`: allocates a state when `*state` is NULL, overwrites it otherwise.
///
/// # Safety
/// `c` is an instance of this FMU; `state` points to NULL or to a state made by this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, state: *mut FmuState) -> Status {
    with_instance(c, "fmi2GetFMUstate", |inst| {
        inst.require("fmi2GetFMUstate", STATE_CALLS)?;
        // SAFETY: per this function's contract.
        let slot = unsafe { state.as_mut() }.ok_or_else(|| Failure::error("FMUstate is NULL"))?;
        store_state(slot, inst.save());
        Ok(())
    })
}

/// Writes `saved` into the state `slot` points at, allocating when it is NULL.
pub(crate) fn store_state(slot: &mut *mut c_void, saved: SavedState) {
    if slot.is_null() {
        *slot = Box::into_raw(Box::new(saved)).cast();
    } else {
        // SAFETY: a non-null state was made by this FMU (`Box<SavedState>`), per the caller's
        // contract.
        unsafe { *slot.cast::<SavedState>() = saved };
    }
}

/// The saved state behind `state`.
///
/// # Safety
/// `state` is NULL or a state made by this FMU and not yet freed.
pub(crate) unsafe fn saved<'a>(state: *mut c_void) -> Result<&'a SavedState, Failure> {
    // SAFETY: per this function's contract.
    unsafe { state.cast::<SavedState>().as_ref() }.ok_or_else(|| Failure::error("FMUstate is NULL"))
}

/// `fmi2SetFMUstate`.
///
/// # Safety
/// `c` is an instance of this FMU; `state` was made by this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, state: FmuState) -> Status {
    with_instance(c, "fmi2SetFMUstate", |inst| {
        inst.require("fmi2SetFMUstate", STATE_CALLS)?;
        // SAFETY: per this function's contract.
        let s = unsafe { saved(state) }?;
        inst.restore(s)
    })
}

/// `fmi2FreeFMUstate`: frees the state and sets `*state` to NULL.
///
/// # Safety
/// `c` is an instance of this FMU; `state` points to NULL or to a state made by this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, state: *mut FmuState) -> Status {
    with_instance(c, "fmi2FreeFMUstate", |_| {
        // SAFETY: per this function's contract.
        free_state(unsafe { state.as_mut() });
        Ok(())
    })
}

/// Frees the state `slot` points at and clears it.
pub(crate) fn free_state(slot: Option<&mut *mut c_void>) {
    if let Some(slot) = slot {
        if !slot.is_null() {
            // SAFETY: a non-null state was made by this FMU with `Box::into_raw`.
            drop(unsafe { Box::from_raw(slot.cast::<SavedState>()) });
            *slot = std::ptr::null_mut();
        }
    }
}

/// `fmi2SerializedFMUstateSize`.
///
/// # Safety
/// `c` is an instance of this FMU; `state` was made by this FMU; `size` is writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: Component,
    state: FmuState,
    size: *mut usize,
) -> Status {
    with_instance(c, "fmi2SerializedFMUstateSize", |_| {
        // SAFETY: per this function's contract.
        let (s, size) = unsafe { (saved(state)?, size.as_mut()) };
        *size.ok_or_else(|| Failure::error("size is NULL"))? = s.serialize().len();
        Ok(())
    })
}

/// `fmi2SerializeFMUstate`.
///
/// # Safety
/// `c` is an instance of this FMU; `state` was made by this FMU; `bytes` holds `size` bytes.
#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: Component,
    state: FmuState,
    bytes: *mut c_char,
    size: usize,
) -> Status {
    with_instance(c, "fmi2SerializeFMUstate", |_| {
        // SAFETY: per this function's contract.
        let (s, out) = unsafe {
            (
                saved(state)?,
                slice_mut(bytes.cast::<u8>(), size, "serializedState")?,
            )
        };
        write_serialized(s, out)
    })
}

/// Copies `s`'s bytes into `out`, which must have exactly their size.
pub(crate) fn write_serialized(s: &SavedState, out: &mut [u8]) -> Result<(), Failure> {
    let b = s.serialize();
    if b.len() != out.len() {
        return Err(Failure::error(format!(
            "size {} given, the serialized state has {} bytes",
            out.len(),
            b.len()
        )));
    }
    out.copy_from_slice(&b);
    Ok(())
}

/// `fmi2DeSerializeFMUstate`: checks the bytes (format, table, sizes) before making a state.
///
/// # Safety
/// `c` is an instance of this FMU; `bytes` holds `size` bytes; `state` points to NULL or to a
/// state made by this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: Component,
    bytes: *const c_char,
    size: usize,
    state: *mut FmuState,
) -> Status {
    with_instance(c, "fmi2DeSerializeFMUstate", |_| {
        // SAFETY: per this function's contract.
        let (b, slot) = unsafe {
            (
                slice(bytes.cast::<u8>(), size, "serializedState")?,
                state.as_mut(),
            )
        };
        let slot = slot.ok_or_else(|| Failure::error("FMUstate is NULL"))?;
        let s = SavedState::deserialize(b)
            .map_err(|e| Failure::error(format!("bad serialized state: {e}")))?;
        store_state(slot, s);
        Ok(())
    })
}

fn unsupported(c: Component, call: &str, why: &str) -> Status {
    with_instance(c, call, |_| {
        Err(Failure::error(format!("not supported: {why}")))
    })
}

/// `fmi2GetDirectionalDerivative`: not provided (`providesDirectionalDerivative` is false).
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Component,
    _v_unknown_ref: *const c_uint,
    _n_unknown: usize,
    _v_known_ref: *const c_uint,
    _n_known: usize,
    _dv_known: *const f64,
    _dv_unknown: *mut f64,
) -> Status {
    unsupported(
        c,
        "fmi2GetDirectionalDerivative",
        "providesDirectionalDerivative is false",
    )
}

/// `fmi2SetRealInputDerivatives`: not provided (`canInterpolateInputs` is false).
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Component,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _value: *const f64,
) -> Status {
    unsupported(
        c,
        "fmi2SetRealInputDerivatives",
        "canInterpolateInputs is false",
    )
}

/// `fmi2GetRealOutputDerivatives`: not provided (`maxOutputDerivativeOrder` is 0).
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Component,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _value: *mut f64,
) -> Status {
    unsupported(
        c,
        "fmi2GetRealOutputDerivatives",
        "maxOutputDerivativeOrder is 0",
    )
}

/// `fmi2DoStep`: computes the outputs for `[t, t + h]` from the current inputs.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: Component,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: c_int,
) -> Status {
    with_instance(c, "fmi2DoStep", |inst| {
        inst.do_step(
            "fmi2DoStep",
            current_communication_point,
            communication_step_size,
        )
    })
}

/// `fmi2CancelStep`: doStep never returns `fmi2Pending`, so there is nothing to cancel.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: Component) -> Status {
    unsupported(
        c,
        "fmi2CancelStep",
        "doStep is synchronous (canRunAsynchronuously is false)",
    )
}

const FMI2_LAST_SUCCESSFUL_TIME: c_int = 2;
const FMI2_TERMINATED: c_int = 3;

/// `fmi2GetStatus`: doStep never returns `fmi2Pending`, so there is no status to ask for.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: Component, _kind: c_int, _value: *mut c_int) -> Status {
    unsupported(c, "fmi2GetStatus", "doStep is synchronous, never pending")
}

/// `fmi2GetRealStatus`: `fmi2LastSuccessfulTime` gives the last communication point reached.
///
/// # Safety
/// `c` is an instance of this FMU; `value` is writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: Component, kind: c_int, value: *mut f64) -> Status {
    with_instance(c, "fmi2GetRealStatus", |inst| {
        if kind != FMI2_LAST_SUCCESSFUL_TIME {
            return Err(Failure::error(format!(
                "status kind {kind} is not a Real status"
            )));
        }
        // SAFETY: per this function's contract.
        *unsafe { value.as_mut() }.ok_or_else(|| Failure::error("value is NULL"))? = inst.time();
        Ok(())
    })
}

/// `fmi2GetIntegerStatus`: no Integer status exists.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: Component,
    _kind: c_int,
    _value: *mut c_int,
) -> Status {
    unsupported(
        c,
        "fmi2GetIntegerStatus",
        "FMI 2.0 defines no Integer status",
    )
}

/// `fmi2GetBooleanStatus`: `fmi2Terminated` is always false (the FMU never asks to stop).
///
/// # Safety
/// `c` is an instance of this FMU; `value` is writable.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: Component,
    kind: c_int,
    value: *mut c_int,
) -> Status {
    with_instance(c, "fmi2GetBooleanStatus", |_| {
        if kind != FMI2_TERMINATED {
            return Err(Failure::error(format!(
                "status kind {kind} is not a Boolean status"
            )));
        }
        // SAFETY: per this function's contract.
        *unsafe { value.as_mut() }.ok_or_else(|| Failure::error("value is NULL"))? = 0;
        Ok(())
    })
}

/// `fmi2GetStringStatus`: doStep is never pending, so there is no pending status text.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: Component,
    _kind: c_int,
    _value: *mut *const c_char,
) -> Status {
    unsupported(
        c,
        "fmi2GetStringStatus",
        "doStep is synchronous, never pending",
    )
}
