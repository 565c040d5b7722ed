//! The bodies of the calls FMI 2.0 and FMI 3.0 share, written once: instantiate, debug
//! logging, Get and Set of every type, FMU states and the calls that are not supported.
//! `fmi2.rs` and `fmi3.rs` export thin `extern "C"` shells that only spell each standard's
//! signature; the macros here generate the shells whose signatures the standards share.
//!
//! Every function here takes the arguments of the exported call it implements, under the same
//! contract (pointers NULL or valid for the call, as the standard says); `call` is the
//! exported name, which prefixes every line the call logs.

use std::ffi::{c_char, c_int, c_void};
use std::path::PathBuf;

use crate::ffi::{guard, opt_str, resource_dir, slice, slice_mut, with_instance};
use crate::instance::Status;
use crate::instance::{check_float, check_int, Failure, Instance, Outcome, SavedState, Values};
use crate::log::{c_string, Category, Logger, Sink};
use crate::model_description::{token_of, FmiVersion};
use crate::variables::{Kind, Layout, Table, Variable};

/// How one standard's C type of values is read and written: the base type it addresses, the
/// C types `Get` writes and `Set` reads, and the conversion to what the instance stores.
pub trait Element {
    const KIND: Kind;
    /// What `Get` writes.
    type Out;
    /// What `Set` reads.
    type In: Copy;
    /// What the instance keeps.
    type Stored;

    /// Copies the values of `vrs` into `out` (checked by [`Instance::get`]).
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [Self::Out]) -> Outcome;

    /// Checks one element given to `Set`: the stored value, or the reason it is refused.
    ///
    /// # Safety
    /// A pointer `x` is NULL or valid for the call (per the exported call's contract).
    unsafe fn check(var: &Variable, x: Self::In) -> Result<Self::Stored, String>;

    /// Stores one checked element at storage `index`.
    fn store(values: &mut Values, index: usize, x: Self::Stored);
}

/// FMI 2 `fmi2Real`, FMI 3 `fmi3Float64`: finite and within the declared bounds.
pub struct Float64;
/// FMI 2 `fmi2Integer`, FMI 3 `fmi3Int32`: within the declared bounds.
pub struct Int32;
/// FMI 2 `fmi2Boolean` (`int`: any non-zero value is true).
pub struct Fmi2Boolean;
/// FMI 3 `fmi3Boolean` (C99 `bool`; read as bytes on Set: any non-zero byte is true).
pub struct Fmi3Boolean;
/// `fmi2String` / `fmi3String`; the strings Get hands out stay valid until the next call on
/// the instance (FMI 2.0 2.1.7, FMI 3.0 2.2.7).
pub struct Text;

impl Element for Float64 {
    const KIND: Kind = Kind::Float;
    type Out = f64;
    type In = f64;
    type Stored = f64;
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [f64]) -> Outcome {
        inst.get(Self::KIND, vrs, out, |v, i| v.floats[i])
    }
    unsafe fn check(var: &Variable, x: f64) -> Result<f64, String> {
        check_float(var, x)
    }
    fn store(values: &mut Values, index: usize, x: f64) {
        values.floats[index] = x;
    }
}

impl Element for Int32 {
    const KIND: Kind = Kind::Int;
    type Out = i32;
    type In = i32;
    type Stored = i32;
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [i32]) -> Outcome {
        inst.get(Self::KIND, vrs, out, |v, i| v.ints[i])
    }
    unsafe fn check(var: &Variable, x: i32) -> Result<i32, String> {
        check_int(var, x)
    }
    fn store(values: &mut Values, index: usize, x: i32) {
        values.ints[index] = x;
    }
}

impl Element for Fmi2Boolean {
    const KIND: Kind = Kind::Bool;
    type Out = c_int;
    type In = c_int;
    type Stored = bool;
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [c_int]) -> Outcome {
        inst.get(Self::KIND, vrs, out, |v, i| c_int::from(v.bools[i]))
    }
    unsafe fn check(_: &Variable, x: c_int) -> Result<bool, String> {
        Ok(x != 0)
    }
    fn store(values: &mut Values, index: usize, x: bool) {
        values.bools[index] = x;
    }
}

impl Element for Fmi3Boolean {
    const KIND: Kind = Kind::Bool;
    type Out = bool;
    type In = u8;
    type Stored = bool;
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [bool]) -> Outcome {
        inst.get(Self::KIND, vrs, out, |v, i| v.bools[i])
    }
    unsafe fn check(_: &Variable, x: u8) -> Result<bool, String> {
        Ok(x != 0)
    }
    fn store(values: &mut Values, index: usize, x: bool) {
        values.bools[index] = x;
    }
}

impl Element for Text {
    const KIND: Kind = Kind::Str;
    type Out = *const c_char;
    type In = *const c_char;
    type Stored = String;
    fn get(inst: &mut Instance, vrs: &[u32], out: &mut [*const c_char]) -> Outcome {
        let mut strings = vec![String::new(); out.len()];
        inst.get(Self::KIND, vrs, &mut strings, |v, i| v.strings[i].clone())?;
        inst.string_buffer = strings.iter().map(|s| c_string(s)).collect();
        for (slot, s) in out.iter_mut().zip(&inst.string_buffer) {
            *slot = s.as_ptr();
        }
        Ok(())
    }
    unsafe fn check(_: &Variable, p: *const c_char) -> Result<String, String> {
        // SAFETY: NULL or a C string per this function's contract.
        unsafe { opt_str(p) }.ok_or_else(|| "NULL string".to_string())
    }
    fn store(values: &mut Values, index: usize, x: String) {
        values.strings[index] = x;
    }
}

/// The standard's names of the value-reference and value arguments, for NULL-pointer messages.
fn array_arg_names(version: FmiVersion) -> (&'static str, &'static str) {
    match version {
        FmiVersion::V2 => ("vr", "value"),
        FmiVersion::V3 => ("valueReferences", "values"),
    }
}

/// `Get` of one type. FMI 2 passes one value per reference (`n_values == nvr`); FMI 3 arrays
/// come whole, row-major, one after the other.
///
/// # Safety
/// `ptr` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements.
pub unsafe fn get<E: Element>(
    ptr: *mut c_void,
    call: &str,
    vrs: *const u32,
    nvr: usize,
    values: *mut E::Out,
    n_values: usize,
) -> Status {
    with_instance(ptr, call, |inst| {
        let (vr_name, values_name) = array_arg_names(inst.version);
        // SAFETY: per this function's contract.
        let (vrs, out) = unsafe {
            (
                slice(vrs, nvr, vr_name)?,
                slice_mut(values, n_values, values_name)?,
            )
        };
        E::get(inst, vrs, out)
    })
}

/// `Set` of one type: refuses a value that is NaN, infinite or outside the declared bounds,
/// naming the element (`q[3]`, `obstacle_center[2,3]`); nothing is set when one is refused.
///
/// # Safety
/// `ptr` is an instance of this FMU; `vrs` holds `nvr`, `values` `n_values` elements (C
/// strings for [`Text`]).
pub unsafe fn set<E: Element>(
    ptr: *mut c_void,
    call: &str,
    vrs: *const u32,
    nvr: usize,
    values: *const E::In,
    n_values: usize,
) -> Status {
    with_instance(ptr, call, |inst| {
        let (vr_name, values_name) = array_arg_names(inst.version);
        // SAFETY: per this function's contract.
        let (vrs, values) = unsafe {
            (
                slice(vrs, nvr, vr_name)?,
                slice(values, n_values, values_name)?,
            )
        };
        inst.set(
            E::KIND,
            vrs,
            values,
            // SAFETY: each value is valid per this function's contract.
            |v, x| unsafe { E::check(v, x) },
            E::store,
        )
    })
}

/// `Instantiate` (co-simulation): checks the name and `precheck` (FMI 2's fmuType), reads the
/// resource location and the FMU's layout there, checks the token against the layout's and
/// loads the robot file; logs the reason and returns NULL when any of that fails.
///
/// # Safety
/// The strings are NULL or NUL-terminated.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate(
    version: FmiVersion,
    call: &str,
    instance_name: *const c_char,
    precheck: Result<(), String>,
    instantiation_token: *const c_char,
    resource_location: *const c_char,
    sink: Sink,
    environment: *mut c_void,
    logging_on: bool,
) -> *mut c_void {
    guard(std::ptr::null_mut(), || {
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let name = unsafe { opt_str(instance_name) };
        let fail = |message: String| {
            let logger = Logger::new(sink, environment, name.as_deref().unwrap_or("?"), true);
            logger.log(
                Status::Error,
                Category::Error,
                &format!("{call}: {message}"),
            );
            std::ptr::null_mut()
        };
        let Some(name) = name.as_deref() else {
            return fail("instanceName is NULL".into());
        };
        if let Err(e) = precheck {
            return fail(e);
        }
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let resources: Option<PathBuf> = match unsafe { opt_str(resource_location) } {
            None => None,
            Some(location) => match resource_dir(&location) {
                Ok(dir) => Some(dir),
                Err(e) => return fail(e),
            },
        };
        let table = match Layout::from_resources(resources.as_deref()) {
            Ok(layout) => Table::of(&layout),
            Err(e) => return fail(e),
        };
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let given = unsafe { opt_str(instantiation_token) }.unwrap_or_default();
        let expected = token_of(table, version);
        if given != expected {
            let what = match version {
                FmiVersion::V2 => "GUID",
                FmiVersion::V3 => "instantiationToken",
            };
            return fail(format!(
                "{what} '{given}' does not match this binary's '{expected}' for the layout in its resources (modelDescription.xml from another build?)"
            ));
        }
        let logger = Logger::new(sink, environment, name, logging_on);
        match Instance::with_table(version, logger, resources, table) {
            Ok(instance) => Box::into_raw(Box::new(instance)).cast(),
            Err(e) => fail(e),
        }
    })
}

/// A model-exchange or scheduled-execution instantiate of FMI 3: logs that it is not
/// supported and returns NULL.
///
/// # Safety
/// `instance_name` is NULL or NUL-terminated.
pub unsafe fn refuse_instantiate(
    call: &str,
    instance_name: *const c_char,
    environment: *mut c_void,
    sink: Sink,
) -> *mut c_void {
    guard(std::ptr::null_mut(), || {
        // SAFETY: NULL or NUL-terminated per this function's contract.
        let name = unsafe { opt_str(instance_name) }.unwrap_or_else(|| "?".into());
        Logger::new(sink, environment, &name, true).log(
            Status::Error,
            Category::Error,
            &format!("{call}: not supported: this FMU implements co-simulation only"),
        );
        std::ptr::null_mut()
    })
}

/// `FreeInstance`.
///
/// # Safety
/// `ptr` is NULL or an instance of this FMU, not used afterwards.
pub unsafe fn free_instance(ptr: *mut c_void) {
    if ptr.is_null() {
        return;
    }
    guard((), || {
        // SAFETY: made by `Box::into_raw` in `instantiate` and freed only here.
        drop(unsafe { Box::from_raw(ptr.cast::<Instance>()) });
    });
}

/// `SetDebugLogging`: `categories` empty means all of them.
///
/// # Safety
/// `ptr` is an instance of this FMU; `categories` holds `n_categories` C strings.
pub unsafe fn set_debug_logging(
    ptr: *mut c_void,
    call: &str,
    logging_on: bool,
    n_categories: usize,
    categories: *const *const c_char,
) -> Status {
    with_instance(ptr, call, |inst| {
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

/// A call this FMU does not support: logs `not supported: {why}` and returns Error.
pub fn not_supported(ptr: *mut c_void, call: &str, why: &str) -> Status {
    with_instance(ptr, call, |_| {
        Err(Failure::error(format!("not supported: {why}")))
    })
}

/// Get or Set of an FMI 3 type the FMU has no variable of: fine for no references, an error
/// naming the first reference's real type otherwise.
///
/// # Safety
/// `ptr` is an instance of this FMU; `vrs` holds `nvr` elements.
pub unsafe fn no_variable_of_type(
    ptr: *mut c_void,
    call: &str,
    vrs: *const u32,
    nvr: usize,
    type_name: &str,
) -> Status {
    with_instance(ptr, call, |inst| {
        // SAFETY: per this function's contract.
        let vrs = unsafe { slice(vrs, nvr, "valueReferences") }?;
        match vrs.first() {
            None => Ok(()),
            Some(&vr) => Err(Failure::error(match inst.table.by_fmi3_vr(vr) {
                Some(v) => format!(
                    "value reference {vr} is {} of type {:?}, and this FMU has no {type_name} variable",
                    v.name, v.kind
                ),
                None => format!(
                    "unknown value reference {vr} (this FMU has no {type_name} variable)"
                ),
            })),
        }
    })
}

/// The saved state behind `state`.
///
/// # Safety
/// `state` is NULL or a state made by this FMU and not yet freed.
unsafe fn saved<'a>(state: *mut c_void) -> Outcome<&'a SavedState> {
    // SAFETY: per this function's contract.
    unsafe { state.cast::<SavedState>().as_ref() }
        .ok_or_else(|| Failure::error("the FMU state is NULL"))
}

/// Writes `saved` into the state `slot` points at, allocating when it is NULL.
///
/// # Safety
/// `slot` is NULL or points to NULL or to a state made by this FMU.
unsafe fn store_state(slot: *mut *mut c_void, saved: SavedState) -> Outcome {
    // SAFETY: per this function's contract.
    let slot = unsafe { slot.as_mut() }.ok_or_else(|| Failure::error("the FMU state is NULL"))?;
    if slot.is_null() {
        *slot = Box::into_raw(Box::new(saved)).cast();
    } else {
        // SAFETY: a non-null state was made by this FMU (`Box<SavedState>`).
        unsafe { *slot.cast::<SavedState>() = saved };
    }
    Ok(())
}

/// `GetFMUState`: allocates a state when `*state` is NULL, overwrites it otherwise.
///
/// # Safety
/// `ptr` is an instance of this FMU; `state` points to NULL or to a state made by this FMU.
pub unsafe fn get_state(ptr: *mut c_void, call: &str, state: *mut *mut c_void) -> Status {
    with_instance(ptr, call, |inst| {
        let saved = inst.save()?;
        // SAFETY: per this function's contract.
        unsafe { store_state(state, saved) }
    })
}

/// `SetFMUState`.
///
/// # Safety
/// `ptr` is an instance of this FMU; `state` was made by this FMU.
pub unsafe fn set_state(ptr: *mut c_void, call: &str, state: *mut c_void) -> Status {
    with_instance(ptr, call, |inst| {
        // SAFETY: per this function's contract.
        inst.restore(unsafe { saved(state) }?)
    })
}

/// `FreeFMUState`: frees the state and sets `*state` to NULL.
///
/// # Safety
/// `ptr` is an instance of this FMU; `state` is NULL or points to NULL or to a state made by
/// this FMU.
pub unsafe fn free_state(ptr: *mut c_void, call: &str, state: *mut *mut c_void) -> Status {
    with_instance(ptr, call, |_| {
        // SAFETY: per this function's contract.
        if let Some(slot) = unsafe { state.as_mut() } {
            if !slot.is_null() {
                // SAFETY: a non-null state was made by this FMU with `Box::into_raw`.
                drop(unsafe { Box::from_raw(slot.cast::<SavedState>()) });
                *slot = std::ptr::null_mut();
            }
        }
        Ok(())
    })
}

/// `SerializedFMUStateSize`.
///
/// # Safety
/// `ptr` is an instance of this FMU; `state` was made by this FMU; `size` is writable.
pub unsafe fn state_size(
    ptr: *mut c_void,
    call: &str,
    state: *mut c_void,
    size: *mut usize,
) -> Status {
    with_instance(ptr, call, |inst| {
        // SAFETY: per this function's contract.
        let (s, size) = unsafe { (saved(state)?, size.as_mut()) };
        *size.ok_or_else(|| Failure::error("size is NULL"))? = s.serialize(inst.table).len();
        Ok(())
    })
}

/// `SerializeFMUState`: the bytes of [`SavedState::serialize`], into exactly their size.
///
/// # Safety
/// `ptr` is an instance of this FMU; `state` was made by this FMU; `bytes` holds `size` bytes.
pub unsafe fn serialize_state(
    ptr: *mut c_void,
    call: &str,
    state: *mut c_void,
    bytes: *mut u8,
    size: usize,
) -> Status {
    with_instance(ptr, call, |inst| {
        // SAFETY: per this function's contract.
        let (s, out) = unsafe { (saved(state)?, slice_mut(bytes, size, "serializedState")?) };
        let b = s.serialize(inst.table);
        if b.len() != out.len() {
            return Err(Failure::error(format!(
                "size {} given, the serialized state has {} bytes",
                out.len(),
                b.len()
            )));
        }
        out.copy_from_slice(&b);
        Ok(())
    })
}

/// `DeserializeFMUState`: checks the bytes (format, table, sizes, every value's range) before
/// making a state.
///
/// # Safety
/// `ptr` is an instance of this FMU; `bytes` holds `size` bytes; `state` points to NULL or to
/// a state made by this FMU.
pub unsafe fn deserialize_state(
    ptr: *mut c_void,
    call: &str,
    bytes: *const u8,
    size: usize,
    state: *mut *mut c_void,
) -> Status {
    with_instance(ptr, call, |inst| {
        // SAFETY: per this function's contract.
        let b = unsafe { slice(bytes, size, "serializedState") }?;
        let s = SavedState::deserialize(b, inst.table, inst.version)
            .map_err(|e| Failure::error(format!("bad serialized state: {e}")))?;
        // SAFETY: per this function's contract.
        unsafe { store_state(state, s) }
    })
}

/// The calls whose signatures FMI 2 and FMI 3 share, exported under one standard's names:
/// Terminate, Reset, FreeInstance and the six FMU state calls (`byte` is the standard's byte
/// type of serialized states).
macro_rules! common_calls {
    (
        terminate: $terminate:ident, reset: $reset:ident, free_instance: $free_instance:ident,
        get_state: $get_state:ident, set_state: $set_state:ident, free_state: $free_state:ident,
        state_size: $state_size:ident, serialize: $serialize:ident,
        deserialize: $deserialize:ident, byte: $byte:ty $(,)?
    ) => {
        #[doc = concat!("`", stringify!($terminate), "`: from Step Mode to Terminated.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU.
        #[no_mangle]
        pub unsafe extern "C" fn $terminate(instance: *mut ::std::ffi::c_void) -> Status {
            $crate::ffi::with_instance(instance, stringify!($terminate), |inst| inst.terminate())
        }

        #[doc = concat!("`", stringify!($reset), "`: back to the state after instantiation, with the start values.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU.
        #[no_mangle]
        pub unsafe extern "C" fn $reset(instance: *mut ::std::ffi::c_void) -> Status {
            $crate::ffi::with_instance(instance, stringify!($reset), |inst| inst.reset())
        }

        #[doc = concat!("`", stringify!($free_instance), "`.")]
        ///
        /// # Safety
        /// `instance` is NULL or an instance of this FMU, not used afterwards.
        #[no_mangle]
        pub unsafe extern "C" fn $free_instance(instance: *mut ::std::ffi::c_void) {
            // SAFETY: per this function's contract.
            unsafe { $crate::calls::free_instance(instance) }
        }

        #[doc = concat!("`", stringify!($get_state), "`: allocates a state when `*state` is NULL, overwrites it otherwise.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `state` points to NULL or to a state made by it.
        #[no_mangle]
        pub unsafe extern "C" fn $get_state(
            instance: *mut ::std::ffi::c_void,
            state: *mut *mut ::std::ffi::c_void,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { $crate::calls::get_state(instance, stringify!($get_state), state) }
        }

        #[doc = concat!("`", stringify!($set_state), "`.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `state` was made by it.
        #[no_mangle]
        pub unsafe extern "C" fn $set_state(
            instance: *mut ::std::ffi::c_void,
            state: *mut ::std::ffi::c_void,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { $crate::calls::set_state(instance, stringify!($set_state), state) }
        }

        #[doc = concat!("`", stringify!($free_state), "`: frees the state and sets `*state` to NULL.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `state` points to NULL or to a state made by it.
        #[no_mangle]
        pub unsafe extern "C" fn $free_state(
            instance: *mut ::std::ffi::c_void,
            state: *mut *mut ::std::ffi::c_void,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { $crate::calls::free_state(instance, stringify!($free_state), state) }
        }

        #[doc = concat!("`", stringify!($state_size), "`.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `state` was made by it; `size` is writable.
        #[no_mangle]
        pub unsafe extern "C" fn $state_size(
            instance: *mut ::std::ffi::c_void,
            state: *mut ::std::ffi::c_void,
            size: *mut usize,
        ) -> Status {
            // SAFETY: per this function's contract.
            unsafe { $crate::calls::state_size(instance, stringify!($state_size), state, size) }
        }

        #[doc = concat!("`", stringify!($serialize), "`: versioned little-endian bytes, no pointers.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `state` was made by it; `bytes` holds `size`
        /// bytes.
        #[no_mangle]
        pub unsafe extern "C" fn $serialize(
            instance: *mut ::std::ffi::c_void,
            state: *mut ::std::ffi::c_void,
            bytes: *mut $byte,
            size: usize,
        ) -> Status {
            // SAFETY: per this function's contract; the byte types have the layout of `u8`.
            unsafe {
                $crate::calls::serialize_state(
                    instance,
                    stringify!($serialize),
                    state,
                    bytes.cast(),
                    size,
                )
            }
        }

        #[doc = concat!("`", stringify!($deserialize), "`: checks the bytes (format, table, sizes, value ranges) before making a state.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU; `bytes` holds `size` bytes; `state` points to
        /// NULL or to a state made by it.
        #[no_mangle]
        pub unsafe extern "C" fn $deserialize(
            instance: *mut ::std::ffi::c_void,
            bytes: *const $byte,
            size: usize,
            state: *mut *mut ::std::ffi::c_void,
        ) -> Status {
            // SAFETY: per this function's contract; the byte types have the layout of `u8`.
            unsafe {
                $crate::calls::deserialize_state(
                    instance,
                    stringify!($deserialize),
                    bytes.cast(),
                    size,
                    state,
                )
            }
        }
    };
}
pub(crate) use common_calls;

/// A call this FMU does not support, exported with its full signature (the arguments are not
/// read): logs why and returns Error.
macro_rules! unsupported {
    ($name:ident, $why:literal, ($($arg:ident : $ty:ty),* $(,)?)) => {
        #[doc = concat!("`", stringify!($name), "`: not supported (", $why, "); logs why and returns an error.")]
        ///
        /// # Safety
        /// `instance` is an instance of this FMU.
        #[no_mangle]
        #[allow(unused_variables)]
        pub unsafe extern "C" fn $name(instance: *mut ::std::ffi::c_void, $($arg: $ty),*) -> Status {
            $crate::calls::not_supported(instance, stringify!($name), $why)
        }
    };
}
pub(crate) use unsupported;
