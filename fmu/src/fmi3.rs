//! The FMI 3.0 interface: all 75 functions of `fmi3Functions.h` (FMI 3.0.2, 2.5: an FMU
//! implements every one, whatever it supports). Co-simulation is real, with native arrays;
//! model exchange, scheduled execution, clocks, events and the types this FMU has no variable
//! of log why and return `fmi3Error` (the instantiate functions NULL).

#![allow(non_snake_case)]

use std::ffi::{c_char, c_int, c_void};

use crate::calls::{self, common_calls, unsupported, Element, Float64, Fmi3Boolean, Int32, Text};
use crate::ffi::with_instance;
use crate::instance::{Failure, Instance, Status};
use crate::log::{Fmi3LogMessage, Sink};
use crate::model_description::FmiVersion;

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
    // SAFETY: per this function's contract.
    unsafe {
        calls::set_debug_logging(
            instance,
            "fmi3SetDebugLogging",
            logging_on,
            n_categories,
            categories,
        )
    }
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
    let sink = log_message.map_or(Sink::None, Sink::Fmi3);
    // SAFETY: per this function's contract.
    unsafe {
        calls::refuse_instantiate(
            "fmi3InstantiateModelExchange",
            instance_name,
            instance_environment,
            sink,
        )
    }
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
    let sink = log_message.map_or(Sink::None, Sink::Fmi3);
    // SAFETY: per this function's contract.
    unsafe {
        calls::instantiate(
            FmiVersion::V3,
            "fmi3InstantiateCoSimulation",
            instance_name,
            Ok(()),
            instantiation_token,
            resource_path,
            sink,
            instance_environment,
            logging_on,
        )
    }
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
    let sink = log_message.map_or(Sink::None, Sink::Fmi3);
    // SAFETY: per this function's contract.
    unsafe {
        calls::refuse_instantiate(
            "fmi3InstantiateScheduledExecution",
            instance_name,
            instance_environment,
            sink,
        )
    }
}

common_calls! {
    terminate: fmi3Terminate, reset: fmi3Reset, free_instance: fmi3FreeInstance,
    get_state: fmi3GetFMUState, set_state: fmi3SetFMUState, free_state: fmi3FreeFMUState,
    state_size: fmi3SerializedFMUStateSize, serialize: fmi3SerializeFMUState,
    deserialize: fmi3DeserializeFMUState, byte: u8,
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
        inst.enter_initialization(start_time)
    })
}

/// `fmi3ExitInitializationMode`: computes the outputs at the start time and enters Step Mode
/// (the FMU has no event mode).
///
/// # Safety
/// `instance` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: Instance3) -> Status {
    with_instance(
        instance,
        "fmi3ExitInitializationMode",
        Instance::exit_initialization,
    )
}

/// The Get and Set calls of one FMI 3 type: arrays are passed whole, row-major, one after
/// the other.
macro_rules! get_set {
    ($get:ident, $set:ident, $element:ty, $set_doc:literal) => {
        #[doc = concat!("`", stringify!($get), "`.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values`
        /// elements.
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            values: *mut <$element as Element>::Out,
            n_values: usize,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe {
                calls::get::<$element>(instance, stringify!($get), vrs, nvr, values, n_values)
            }
        }

        #[doc = concat!("`", stringify!($set), "`", $set_doc)]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values`
        /// elements.
        #[no_mangle]
        pub unsafe extern "C" fn $set(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            values: *const <$element as Element>::In,
            n_values: usize,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe {
                calls::set::<$element>(instance, stringify!($set), vrs, nvr, values, n_values)
            }
        }
    };
}

get_set!(fmi3GetFloat64, fmi3SetFloat64, Float64, ": refuses NaN, infinities and values outside the declared bounds, naming the element (`obstacle_center[2,3]`); nothing is set when one value is refused.");
get_set!(
    fmi3GetInt32,
    fmi3SetInt32,
    Int32,
    ": refuses values outside the declared bounds."
);
get_set!(
    fmi3GetBoolean,
    fmi3SetBoolean,
    Fmi3Boolean,
    " (read as bytes: any non-zero byte is true)."
);
get_set!(
    fmi3GetString,
    fmi3SetString,
    Text,
    ": the strings Get hands out stay valid until the next call on this instance."
);

/// The Get and Set calls of a type this FMU has no variable of; the arguments after the value
/// references are the type's own (not read).
macro_rules! no_such_type {
    ($get:ident, $set:ident, $type_name:literal, ($($get_arg:ident : $get_ty:ty),*), ($($set_arg:ident : $set_ty:ty),*)) => {
        #[doc = concat!("`", stringify!($get), "`: this FMU has no ", $type_name, " variable.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
        #[no_mangle]
        #[allow(unused_variables)]
        pub unsafe extern "C" fn $get(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            $($get_arg: $get_ty),*
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { calls::no_variable_of_type(instance, stringify!($get), vrs, nvr, $type_name) }
        }

        #[doc = concat!("`", stringify!($set), "`: this FMU has no ", $type_name, " variable.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `vrs` holds `nvr` elements.
        #[no_mangle]
        #[allow(unused_variables)]
        pub unsafe extern "C" fn $set(
            instance: Instance3,
            vrs: *const ValueReference,
            nvr: usize,
            $($set_arg: $set_ty),*
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { calls::no_variable_of_type(instance, stringify!($set), vrs, nvr, $type_name) }
        }
    };
    ($get:ident, $set:ident, $ty:ty, $type_name:literal) => {
        no_such_type!($get, $set, $type_name,
            (values: *mut $ty, n_values: usize), (values: *const $ty, n_values: usize));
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
no_such_type!(fmi3GetBinary, fmi3SetBinary, "Binary",
    (value_sizes: *mut usize, values: *mut *const u8, n_values: usize),
    (value_sizes: *const usize, values: *const *const u8, n_values: usize));
no_such_type!(fmi3GetClock, fmi3SetClock, "Clock", (values: *mut bool), (values: *const bool));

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
        let result = inst.do_step(current_communication_point, communication_step_size);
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

unsupported!(
    fmi3ExitConfigurationMode,
    "never in Configuration Mode: this FMU has no structural parameters",
    ()
);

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
