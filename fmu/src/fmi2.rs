//! The FMI 2.0 co-simulation interface: all 34 functions of the common and co-simulation API
//! (FMI 2.0.5, 2.3 and 4.2). Each converts its C arguments and calls [`Instance`] or the
//! bodies both standards share ([`crate::calls`]); the model-exchange-only and asynchronous
//! ones log and return `fmi2Error`.

#![allow(non_snake_case)]

use std::ffi::{c_char, c_int, c_uint, c_void};

use crate::calls::{self, common_calls, unsupported, Element, Float64, Fmi2Boolean, Int32, Text};
use crate::ffi::with_instance;
use crate::instance::{Failure, Instance, State, Status};
use crate::log::{Fmi2Logger, Sink};
use crate::model_description::FmiVersion;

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
    // SAFETY: per this function's contract.
    unsafe {
        calls::set_debug_logging(
            c,
            "fmi2SetDebugLogging",
            logging_on != 0,
            n_categories,
            categories,
        )
    }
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
    // SAFETY: NULL or a valid struct per this function's contract.
    let callbacks = unsafe { functions.as_ref() };
    let sink = callbacks
        .and_then(|f| f.logger)
        .map_or(Sink::None, Sink::Fmi2);
    let environment = callbacks.map_or(std::ptr::null_mut(), |f| f.component_environment);
    let fmu_type_ok = if fmu_type == FMI2_CO_SIMULATION {
        Ok(())
    } else {
        Err(format!(
            "fmuType {fmu_type} requested; this FMU supports co-simulation ({FMI2_CO_SIMULATION}) only"
        ))
    };
    // SAFETY: per this function's contract.
    unsafe {
        calls::instantiate(
            FmiVersion::V2,
            "fmi2Instantiate",
            instance_name,
            fmu_type_ok,
            fmu_guid,
            fmu_resource_location,
            sink,
            environment,
            logging_on != 0,
        )
    }
}

common_calls! {
    terminate: fmi2Terminate, reset: fmi2Reset, free_instance: fmi2FreeInstance,
    get_state: fmi2GetFMUstate, set_state: fmi2SetFMUstate, free_state: fmi2FreeFMUstate,
    state_size: fmi2SerializedFMUstateSize, serialize: fmi2SerializeFMUstate,
    deserialize: fmi2DeSerializeFMUstate, byte: c_char,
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
        inst.require(&[State::Instantiated])?;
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
        inst.enter_initialization(t)
    })
}

/// `fmi2ExitInitializationMode`: computes the outputs at the start time.
///
/// # Safety
/// `c` is an instance of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    with_instance(
        c,
        "fmi2ExitInitializationMode",
        Instance::exit_initialization,
    )
}

/// The Get and Set calls of one FMI 2 type (one value per reference).
macro_rules! get_set {
    ($get:ident, $set:ident, $element:ty, $set_doc:literal) => {
        #[doc = concat!("`", stringify!($get), "`.")]
        ///
        /// # Safety
        /// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
        #[no_mangle]
        pub unsafe extern "C" fn $get(
            c: Component,
            vr: *const c_uint,
            nvr: usize,
            value: *mut <$element as Element>::Out,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { calls::get::<$element>(c, stringify!($get), vr, nvr, value, nvr) }
        }

        #[doc = concat!("`", stringify!($set), "`", $set_doc)]
        ///
        /// # Safety
        /// `c` is an instance of this FMU; `vr` and `value` hold `nvr` elements.
        #[no_mangle]
        pub unsafe extern "C" fn $set(
            c: Component,
            vr: *const c_uint,
            nvr: usize,
            value: *const <$element as Element>::In,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { calls::set::<$element>(c, stringify!($set), vr, nvr, value, nvr) }
        }
    };
}

get_set!(fmi2GetReal, fmi2SetReal, Float64, ": refuses NaN, infinities and values outside the declared bounds, naming the variable; nothing is set when one value is refused.");
get_set!(
    fmi2GetInteger,
    fmi2SetInteger,
    Int32,
    ": refuses values outside the declared bounds."
);
get_set!(
    fmi2GetBoolean,
    fmi2SetBoolean,
    Fmi2Boolean,
    ": any non-zero value is true."
);
get_set!(
    fmi2GetString,
    fmi2SetString,
    Text,
    ": the strings Get hands out stay valid until the next call on this instance."
);

unsupported!(fmi2GetDirectionalDerivative, "providesDirectionalDerivative is false", (
    v_unknown_ref: *const c_uint, n_unknown: usize, v_known_ref: *const c_uint, n_known: usize,
    dv_known: *const f64, dv_unknown: *mut f64));
unsupported!(fmi2SetRealInputDerivatives, "canInterpolateInputs is false", (
    vr: *const c_uint, nvr: usize, order: *const c_int, value: *const f64));
unsupported!(fmi2GetRealOutputDerivatives, "maxOutputDerivativeOrder is 0", (
    vr: *const c_uint, nvr: usize, order: *const c_int, value: *mut f64));
unsupported!(
    fmi2CancelStep,
    "doStep is synchronous (canRunAsynchronuously is false)",
    ()
);
unsupported!(fmi2GetStatus, "doStep is synchronous, never pending", (kind: c_int, value: *mut c_int));
unsupported!(fmi2GetIntegerStatus, "FMI 2.0 defines no Integer status", (
    kind: c_int, value: *mut c_int));
unsupported!(fmi2GetStringStatus, "doStep is synchronous, never pending", (
    kind: c_int, value: *mut *const c_char));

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
        inst.do_step(current_communication_point, communication_step_size)
    })
}

const FMI2_LAST_SUCCESSFUL_TIME: c_int = 2;
const FMI2_TERMINATED: c_int = 3;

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
