//! The FMI 3.0 interface: all 75 functions of `fmi3Functions.h` (FMI 3.0.2, 2.5: an FMU
//! implements every one, whatever it supports). Co-simulation is real, with native arrays;
//! model exchange, scheduled execution, clocks, events and the types this FMU has no variable
//! of log why and return `fmi3Error` (the instantiate functions NULL).

#![allow(non_snake_case)]

use std::ffi::{c_char, c_int, c_void};
use std::path::PathBuf;

use crate::ffi::{guard, opt_str, resource_dir, slice, slice_mut, with_instance};
use crate::fmi2::{free_state, saved, store_state, write_serialized};
use crate::instance::{check_float, check_int, Failure, Instance, SavedState, State, Status};
use crate::log::{c_string, Category, Fmi3LogMessage, Logger, Sink};
use crate::model_description::{token, FmiVersion};
use crate::variables::{table, Kind};

/// `fmi3Instance`.
pub type Instance3 = *mut c_void;
/// `fmi3FMUState`.
pub type FmuState = *mut c_void;
/// `fmi3ValueReference`.
pub type ValueReference = u32;

/// `fmi3GetVersion`.
#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// `fmi3SetDebugLogging`.
///
/// # Safety
/// `instance` is an instance of this FMU; `categories` holds `n_categories` C strings.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: Instance3,
    logging_on: bool,
    n_categories: usize,
    categories: *const *const c_char,
) -> Status {
    with_instance(instance, "fmi3SetDebugLogging", |inst| {
        // SAFETY: per this function's contract.
        let cats = unsafe { slice(categories, n_categories, "categories") }?;
        let names: Vec<String> = cats
            .iter()
            // SAFETY: each entry is a C string per this function's contract.
            .map(|&p| unsafe { opt_str(p) }.unwrap_or_default())
            .collect();
        inst.logger
            .set_debug_logging(logging_on, &names)
            .map_err(Failure::error)
    })
}

fn refuse_instantiate(
    call: &str,
    instance_name: *const c_char,
    environment: *mut c_void,
    log_message: Option<Fmi3LogMessage>,
) -> Instance3 {
    let sink = log_message.map_or(Sink::None, Sink::Fmi3);
    // SAFETY: NULL or NUL-terminated per the instantiate functions' contract.
    let name = unsafe { opt_str(instance_name) }.unwrap_or_else(|| "?".into());
    Logger::new(sink, environment, &name, true).log(
        Status::Error,
        Category::Error,
        &format!("{call}: not supported: this FMU implements co-simulation only"),
    );
    std::ptr::null_mut()
}

/// `fmi3InstantiateModelExchange`: not supported; logs why and returns NULL.
///
/// # Safety
/// The strings are NULL or NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    instance_name: *const c_char,
    _instantiation_token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: Option<Fmi3LogMessage>,
) -> Instance3 {
    guard(std::ptr::null_mut(), || {
        refuse_instantiate(
            "fmi3InstantiateModelExchange",
            instance_name,
            instance_environment,
            log_message,
        )
    })
}

/// `fmi3InstantiateCoSimulation`: checks the token, takes the resource path (a path with a
/// trailing separator, or NULL; a `file:` URI is accepted too) and loads the robot file; logs
/// the reason and returns NULL when any of that fails.
///
/// # Safety
/// The strings are NULL or NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: *const c_char,
    instantiation_token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    _event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate_variables: *const ValueReference,
    _n_required_intermediate_variables: usize,
    instance_environment: *mut c_void,
    log_message: Option<Fmi3LogMessage>,
    _intermediate_update: *const c_void,
) -> Instance3 {
    guard(std::ptr::null_mut(), || {
        let sink = log_message.map_or(Sink::None, Sink::Fmi3);
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let name = unsafe { opt_str(instance_name) };
        let error_logger = Logger::new(
            sink,
            instance_environment,
            name.as_deref().unwrap_or("?"),
            true,
        );
        let fail = |message: String| {
            error_logger.log(
                Status::Error,
                Category::Error,
                &format!("fmi3InstantiateCoSimulation: {message}"),
            );
            std::ptr::null_mut()
        };
        let Some(name) = name.as_deref() else {
            return fail("instanceName is NULL".into());
        };
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let token_given = unsafe { opt_str(instantiation_token) }.unwrap_or_default();
        if token_given != token(FmiVersion::V3) {
            return fail(format!(
                "instantiationToken '{token_given}' does not match this binary's '{}' (modelDescription.xml from another build?)",
                token(FmiVersion::V3)
            ));
        }
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let resources: Option<PathBuf> = match unsafe { opt_str(resource_path) } {
            None => None,
            Some(p) => match resource_dir(&p) {
                Ok(dir) => Some(dir),
                Err(e) => return fail(e),
            },
        };
        let logger = Logger::new(sink, instance_environment, name, logging_on);
        match Instance::new(FmiVersion::V3, logger, resources) {
            Ok(instance) => Box::into_raw(Box::new(instance)).cast(),
            Err(e) => fail(e),
        }
    })
}

/// `fmi3InstantiateScheduledExecution`: not supported; logs why and returns NULL.
///
/// # Safety
/// The strings are NULL or NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    instance_name: *const c_char,
    _instantiation_token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: Option<Fmi3LogMessage>,
    _clock_update: *const c_void,
    _lock_preemption: *const c_void,
    _unlock_preemption: *const c_void,
) -> Instance3 {
    guard(std::ptr::null_mut(), || {
        refuse_instantiate(
            "fmi3InstantiateScheduledExecution",
            instance_name,
            instance_environment,
            log_message,
        )
    })
}

/// `fmi3FreeInstance`.
///
/// # Safety
/// `instance` is NULL or an instance of this FMU, not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: Instance3) {
    if instance.is_null() {
        return;
    }
    guard((), || {
        // SAFETY: made by `Box::into_raw` in fmi3InstantiateCoSimulation and freed only here.
        drop(unsafe { Box::from_raw(instance.cast::<Instance>()) });
    });
}

/// `fmi3EnterInitializationMode`.
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: Instance3,
    _tolerance_defined: bool,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: bool,
    _stop_time: f64,
) -> Status {
    with_instance(instance, "fmi3EnterInitializationMode", |inst| {
        inst.enter_initialization("fmi3EnterInitializationMode", start_time)
    })
}

/// `fmi3ExitInitializationMode`: computes the outputs at the start time and enters Step Mode
/// (the FMU has no event mode).
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: Instance3) -> Status {
    with_instance(instance, "fmi3ExitInitializationMode", |inst| {
        inst.exit_initialization("fmi3ExitInitializationMode")
    })
}

/// `fmi3Terminate`.
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: Instance3) -> Status {
    with_instance(instance, "fmi3Terminate", |inst| {
        inst.require("fmi3Terminate", &[State::Step])?;
        inst.state = State::Terminated;
        Ok(())
    })
}

/// `fmi3Reset`.
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: Instance3) -> Status {
    with_instance(instance, "fmi3Reset", Instance::reset)
}

/// `fmi3GetFloat64`: arrays are returned whole, row-major, one after the other.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFloat64(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *mut f64,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3GetFloat64", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, out) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice_mut(values, n_values, "values")?,
            )
        };
        inst.get("fmi3GetFloat64", Kind::Float, vrs, out, |v, i| v.floats[i])
    })
}

/// `fmi3GetInt32`.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetInt32(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *mut i32,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3GetInt32", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, out) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice_mut(values, n_values, "values")?,
            )
        };
        inst.get("fmi3GetInt32", Kind::Int, vrs, out, |v, i| v.ints[i])
    })
}

/// `fmi3GetBoolean`.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetBoolean(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *mut bool,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3GetBoolean", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, out) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice_mut(values, n_values, "values")?,
            )
        };
        inst.get("fmi3GetBoolean", Kind::Bool, vrs, out, |v, i| v.bools[i])
    })
}

/// `fmi3GetString`: the strings stay valid until the next call on this instance.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetString(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *mut *const c_char,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3GetString", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, out) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice_mut(values, n_values, "values")?,
            )
        };
        let mut strings = vec![String::new(); n_values];
        inst.get("fmi3GetString", Kind::Str, vrs, &mut strings, |v, i| {
            v.strings[i].clone()
        })?;
        inst.string_buffer = strings.iter().map(|s| c_string(s)).collect();
        for (slot, s) in out.iter_mut().zip(&inst.string_buffer) {
            *slot = s.as_ptr();
        }
        Ok(())
    })
}

/// `fmi3SetFloat64`: refuses NaN, infinities and values outside the declared bounds, naming
/// the element (`obstacle_center[2,3]`); nothing is set when one value is refused.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFloat64(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *const f64,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3SetFloat64", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, values) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice(values, n_values, "values")?,
            )
        };
        inst.set(Kind::Float, vrs, values, check_float, |v, i, x| {
            v.floats[i] = x
        })
    })
}

/// `fmi3SetInt32`.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetInt32(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *const i32,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3SetInt32", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, values) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice(values, n_values, "values")?,
            )
        };
        inst.set(Kind::Int, vrs, values, check_int, |v, i, x| v.ints[i] = x)
    })
}

/// `fmi3SetBoolean` (read as bytes: any non-zero byte is true).
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetBoolean(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *const u8,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3SetBoolean", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, values) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice(values, n_values, "values")?,
            )
        };
        inst.set(
            Kind::Bool,
            vrs,
            values,
            |_, x| Ok(x != 0),
            |v, i, x| v.bools[i] = x,
        )
    })
}

/// `fmi3SetString`.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` C strings.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetString(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    values: *const *const c_char,
    n_values: usize,
) -> Status {
    with_instance(instance, "fmi3SetString", |inst| {
        // SAFETY: per this function's contract.
        let (vrs, values) = unsafe {
            (
                slice(vrs, nvr, "valueReferences")?,
                slice(values, n_values, "values")?,
            )
        };
        inst.set(
            Kind::Str,
            vrs,
            values,
            |_, p| {
                // SAFETY: each entry is NULL or a C string per this function's contract.
                unsafe { opt_str(p) }.ok_or_else(|| "NULL string".to_string())
            },
            |v, i, s| v.strings[i] = s,
        )
    })
}

/// Get/Set of a type the FMU has no variable of: fine for no references, an error naming
/// each reference's real type otherwise.
///
/// # Safety
/// `vrs` holds `nvr` elements.
unsafe fn no_variable_of_type(
    inst: &Instance,
    call: &str,
    vrs: *const ValueReference,
    nvr: usize,
    type_name: &str,
) -> Result<(), Failure> {
    // SAFETY: per this function's contract.
    let vrs = unsafe { slice(vrs, nvr, "valueReferences") }?;
    let _ = inst;
    match vrs.first() {
        None => Ok(()),
        Some(&vr) => Err(Failure::error(match table().by_fmi3_vr(vr) {
            Some(v) => format!("{call}: value reference {vr} is {} of type {:?}, and this FMU has no {type_name} variable", v.name, v.kind),
            None => format!("{call}: unknown value reference {vr} (this FMU has no {type_name} variable)"),
        })),
    }
}

macro_rules! no_such_type {
    ($get:ident, $set:ident, $ty:ty, $type_name:literal) => {
        #[doc = concat!("`", stringify!($get), "`: this FMU has no ", $type_name, " variable.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            _values: *mut $ty,
            _n_values: usize,
        ) -> Status {
            with_instance(instance, stringify!($get), |inst| {
                // SAFETY: per this function's contract.
                unsafe { no_variable_of_type(inst, stringify!($get), vrs, nvr, $type_name) }
            })
        }

        #[doc = concat!("`", stringify!($set), "`: this FMU has no ", $type_name, " variable.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
        #[no_mangle]
        pub unsafe extern "C" fn $set(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            _values: *const $ty,
            _n_values: usize,
        ) -> Status {
            with_instance(instance, stringify!($set), |inst| {
                // SAFETY: per this function's contract.
                unsafe { no_variable_of_type(inst, stringify!($set), vrs, nvr, $type_name) }
            })
        }
    };
}

no_such_type!(fmi3GetFloat32, fmi3SetFloat32, f32, "Float32");
no_such_type!(fmi3GetInt8, fmi3SetInt8, i8, "Int8");
no_such_type!(fmi3GetUInt8, fmi3SetUInt8, u8, "UInt8");
no_such_type!(fmi3GetInt16, fmi3SetInt16, i16, "Int16");
no_such_type!(fmi3GetUInt16, fmi3SetUInt16, u16, "UInt16");
no_such_type!(fmi3GetUInt32, fmi3SetUInt32, u32, "UInt32");
no_such_type!(fmi3GetInt64, fmi3SetInt64, i64, "Int64");
no_such_type!(fmi3GetUInt64, fmi3SetUInt64, u64, "UInt64");

/// `fmi3GetBinary`: this FMU has no Binary variable.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetBinary(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    _value_sizes: *mut usize,
    _values: *mut *const u8,
    _n_values: usize,
) -> Status {
    with_instance(instance, "fmi3GetBinary", |inst| {
        // SAFETY: per this function's contract.
        unsafe { no_variable_of_type(inst, "fmi3GetBinary", vrs, nvr, "Binary") }
    })
}

/// `fmi3SetBinary`: this FMU has no Binary variable.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetBinary(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    _value_sizes: *const usize,
    _values: *const *const u8,
    _n_values: usize,
) -> Status {
    with_instance(instance, "fmi3SetBinary", |inst| {
        // SAFETY: per this function's contract.
        unsafe { no_variable_of_type(inst, "fmi3SetBinary", vrs, nvr, "Binary") }
    })
}

/// `fmi3GetClock`: this FMU has no clock.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetClock(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    _values: *mut bool,
) -> Status {
    with_instance(instance, "fmi3GetClock", |inst| {
        // SAFETY: per this function's contract.
        unsafe { no_variable_of_type(inst, "fmi3GetClock", vrs, nvr, "Clock") }
    })
}

/// `fmi3SetClock`: this FMU has no clock.
///
/// # Safety
/// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetClock(
    instance: Instance3,
    vrs: *const ValueReference,
    nvr: usize,
    _values: *const bool,
) -> Status {
    with_instance(instance, "fmi3SetClock", |inst| {
        // SAFETY: per this function's contract.
        unsafe { no_variable_of_type(inst, "fmi3SetClock", vrs, nvr, "Clock") }
    })
}

const STATE_CALLS: &[State] = &[
    State::Instantiated,
    State::Initialization,
    State::Step,
    State::Terminated,
];

/// `fmi3GetFMUState`: allocates a state when `*state` is NULL, overwrites it otherwise.
///
/// # Safety
/// `instance` is an instance of this FMU; `state` points to NULL or to a state made by it.
#[no_mangle]
pub unsafe extern "C" fn fmi3GetFMUState(instance: Instance3, state: *mut FmuState) -> Status {
    with_instance(instance, "fmi3GetFMUState", |inst| {
        inst.require("fmi3GetFMUState", STATE_CALLS)?;
        // SAFETY: per this function's contract.
        let slot = unsafe { state.as_mut() }.ok_or_else(|| Failure::error("FMUState is NULL"))?;
        store_state(slot, inst.save());
        Ok(())
    })
}

/// `fmi3SetFMUState`.
///
/// # Safety
/// `instance` is an instance of this FMU; `state` was made by this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3SetFMUState(instance: Instance3, state: FmuState) -> Status {
    with_instance(instance, "fmi3SetFMUState", |inst| {
        inst.require("fmi3SetFMUState", STATE_CALLS)?;
        // SAFETY: per this function's contract.
        let s = unsafe { saved(state) }?;
        inst.restore(s)
    })
}

/// `fmi3FreeFMUState`: frees the state and sets `*state` to NULL.
///
/// # Safety
/// `instance` is an instance of this FMU; `state` points to NULL or to a state made by it.
#[no_mangle]
pub unsafe extern "C" fn fmi3FreeFMUState(instance: Instance3, state: *mut FmuState) -> Status {
    with_instance(instance, "fmi3FreeFMUState", |_| {
        // SAFETY: per this function's contract.
        free_state(unsafe { state.as_mut() });
        Ok(())
    })
}

/// `fmi3SerializedFMUStateSize`.
///
/// # Safety
/// `instance` is an instance of this FMU; `state` was made by it; `size` is writable.
#[no_mangle]
pub unsafe extern "C" fn fmi3SerializedFMUStateSize(
    instance: Instance3,
    state: FmuState,
    size: *mut usize,
) -> Status {
    with_instance(instance, "fmi3SerializedFMUStateSize", |_| {
        // SAFETY: per this function's contract.
        let (s, size) = unsafe { (saved(state)?, size.as_mut()) };
        *size.ok_or_else(|| Failure::error("size is NULL"))? = s.serialize().len();
        Ok(())
    })
}

/// `fmi3SerializeFMUState`.
///
/// # Safety
/// `instance` is an instance of this FMU; `state` was made by it; `bytes` holds `size` bytes.
#[no_mangle]
pub unsafe extern "C" fn fmi3SerializeFMUState(
    instance: Instance3,
    state: FmuState,
    bytes: *mut u8,
    size: usize,
) -> Status {
    with_instance(instance, "fmi3SerializeFMUState", |_| {
        // SAFETY: per this function's contract.
        let (s, out) = unsafe { (saved(state)?, slice_mut(bytes, size, "serializedState")?) };
        write_serialized(s, out)
    })
}

/// `fmi3DeserializeFMUState`: checks the bytes (format, table, sizes) before making a state.
///
/// # Safety
/// `instance` is an instance of this FMU; `bytes` holds `size` bytes; `state` points to NULL
/// or to a state made by it.
#[no_mangle]
pub unsafe extern "C" fn fmi3DeserializeFMUState(
    instance: Instance3,
    bytes: *const u8,
    size: usize,
    state: *mut FmuState,
) -> Status {
    with_instance(instance, "fmi3DeserializeFMUState", |_| {
        // SAFETY: per this function's contract.
        let (b, slot) = unsafe { (slice(bytes, size, "serializedState")?, state.as_mut()) };
        let slot = slot.ok_or_else(|| Failure::error("FMUState is NULL"))?;
        let s = SavedState::deserialize(b)
            .map_err(|e| Failure::error(format!("bad serialized state: {e}")))?;
        store_state(slot, s);
        Ok(())
    })
}

/// `fmi3DoStep`: computes the outputs for `[t, t + h]` from the current inputs. Writes all
/// four out-arguments: no event, no termination, no early return, `t + h` reached.
///
/// # Safety
/// `instance` is an instance of this FMU; the out-pointers are NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: Instance3,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> Status {
    with_instance(instance, "fmi3DoStep", |inst| {
        let result = inst.do_step(
            "fmi3DoStep",
            current_communication_point,
            communication_step_size,
        );
        // SAFETY: NULL or writable per this function's contract.
        unsafe {
            for flag in [event_handling_needed, terminate_simulation, early_return] {
                if let Some(f) = flag.as_mut() {
                    *f = false;
                }
            }
            if let Some(t) = last_successful_time.as_mut() {
                *t = inst.time();
            }
        }
        result
    })
}

/// `fmi3EnterConfigurationMode`: the FMU has no structural parameter (the obstacle table has a
/// fixed capacity), so there is nothing to configure.
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3EnterConfigurationMode(instance: Instance3) -> Status {
    with_instance(instance, "fmi3EnterConfigurationMode", |_| {
        Err(Failure::error(
            "not allowed: this FMU has no structural parameters (FMI 3.0 5.2.2)",
        ))
    })
}

/// `fmi3ExitConfigurationMode`: never in Configuration Mode (see EnterConfigurationMode).
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitConfigurationMode(instance: Instance3) -> Status {
    with_instance(instance, "fmi3ExitConfigurationMode", |inst| {
        inst.require("fmi3ExitConfigurationMode", &[State::Configuration])
    })
}

macro_rules! unsupported {
    ($name:ident, $why:literal, ($($arg:ident : $ty:ty),* $(,)?)) => {
        #[doc = concat!("`", stringify!($name), "`: not supported (", $why, "); logs why and returns `fmi3Error`.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU.
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: Instance3, $($arg: $ty),*) -> Status {
            $(let _ = $arg;)*
            with_instance(instance, stringify!($name), |_| {
                Err(Failure::error(concat!("not supported: ", $why)))
            })
        }
    };
}

unsupported!(fmi3EnterEventMode, "hasEventMode is false", ());
unsupported!(fmi3GetNumberOfVariableDependencies, "dependencies are declared in modelDescription.xml only", (
    dependent: ValueReference, n_dependencies: *mut usize));
unsupported!(fmi3GetVariableDependencies, "dependencies are declared in modelDescription.xml only", (
    dependent: ValueReference, element_indices_of_dependent: *mut usize, independents: *mut ValueReference,
    element_indices_of_independents: *mut usize, dependency_kinds: *mut c_int, n_dependencies: usize));
unsupported!(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives is false", (
    unknowns: *const ValueReference, n_unknowns: usize, knowns: *const ValueReference, n_knowns: usize,
    seed: *const f64, n_seed: usize, sensitivity: *mut f64, n_sensitivity: usize));
unsupported!(fmi3GetAdjointDerivative, "providesAdjointDerivatives is false", (
    unknowns: *const ValueReference, n_unknowns: usize, knowns: *const ValueReference, n_knowns: usize,
    seed: *const f64, n_seed: usize, sensitivity: *mut f64, n_sensitivity: usize));
unsupported!(fmi3GetIntervalDecimal, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, intervals: *mut f64, qualifiers: *mut c_int));
unsupported!(fmi3GetIntervalFraction, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, counters: *mut u64, resolutions: *mut u64, qualifiers: *mut c_int));
unsupported!(fmi3GetShiftDecimal, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, shifts: *mut f64));
unsupported!(fmi3GetShiftFraction, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, counters: *mut u64, resolutions: *mut u64));
unsupported!(fmi3SetIntervalDecimal, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, intervals: *const f64));
unsupported!(fmi3SetIntervalFraction, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, counters: *const u64, resolutions: *const u64));
unsupported!(fmi3SetShiftDecimal, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, shifts: *const f64));
unsupported!(fmi3SetShiftFraction, "this FMU has no clock", (
    vrs: *const ValueReference, nvr: usize, counters: *const u64, resolutions: *const u64));
unsupported!(fmi3EvaluateDiscreteStates, "hasEventMode is false", ());
unsupported!(fmi3UpdateDiscreteStates, "hasEventMode is false", (
    discrete_states_need_update: *mut bool, terminate_simulation: *mut bool,
    nominals_of_continuous_states_changed: *mut bool, values_of_continuous_states_changed: *mut bool,
    next_event_time_defined: *mut bool, next_event_time: *mut f64));
unsupported!(
    fmi3EnterContinuousTimeMode,
    "model exchange is not implemented",
    ()
);
unsupported!(fmi3CompletedIntegratorStep, "model exchange is not implemented", (
    no_set_fmu_state_prior_to_current_point: bool, enter_event_mode: *mut bool, terminate_simulation: *mut bool));
unsupported!(fmi3SetTime, "model exchange is not implemented", (time: f64));
unsupported!(fmi3SetContinuousStates, "model exchange is not implemented", (
    continuous_states: *const f64, n_continuous_states: usize));
unsupported!(fmi3GetContinuousStateDerivatives, "model exchange is not implemented", (
    derivatives: *mut f64, n_continuous_states: usize));
unsupported!(fmi3GetEventIndicators, "model exchange is not implemented", (
    event_indicators: *mut f64, n_event_indicators: usize));
unsupported!(fmi3GetContinuousStates, "model exchange is not implemented", (
    continuous_states: *mut f64, n_continuous_states: usize));
unsupported!(fmi3GetNominalsOfContinuousStates, "model exchange is not implemented", (
    nominals: *mut f64, n_continuous_states: usize));
unsupported!(fmi3GetNumberOfEventIndicators, "model exchange is not implemented", (
    n_event_indicators: *mut usize));
unsupported!(fmi3GetNumberOfContinuousStates, "model exchange is not implemented", (
    n_continuous_states: *mut usize));
unsupported!(
    fmi3EnterStepMode,
    "hasEventMode is false: ExitInitializationMode enters Step Mode",
    ()
);
unsupported!(fmi3GetOutputDerivatives, "maxOutputDerivativeOrder is 0", (
    vrs: *const ValueReference, nvr: usize, orders: *const i32, values: *mut f64, n_values: usize));
unsupported!(fmi3ActivateModelPartition, "scheduled execution is not implemented", (
    clock_reference: ValueReference, activation_time: f64));
