//! What both C interfaces share: the panic guard around every exported body, pointer and
//! string conversion, and resource locations.

use std::any::Any;
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use crate::instance::{Failure, Instance, Outcome, State, Status};
use crate::log::Category;

/// Runs `f` on the instance behind `ptr`, catching panics, and logs a failure through the
/// instance's callback, prefixed with the name of the call.
///
/// A panic is a bug: it is logged, the instance goes to the `Error` state (only Reset and
/// FreeInstance remain meaningful) and `Error` is returned; it never unwinds into the importer.
pub fn with_instance(
    ptr: *mut c_void,
    call: &str,
    f: impl FnOnce(&mut Instance) -> Outcome,
) -> Status {
    if ptr.is_null() {
        return Status::Error;
    }
    // SAFETY: a non-null instance pointer was made by our instantiate (`Box::into_raw`) and
    // is not yet freed; FMI lets the importer call one instance from one thread at a time
    // (FMI 2.0 2.1, FMI 3.0 2.2.1), so this is the only reference while the call runs.
    let instance = unsafe { &mut *ptr.cast::<Instance>() };
    match catch_unwind(AssertUnwindSafe(|| f(&mut *instance))) {
        Ok(Ok(())) => {
            instance.log(Status::Ok, Category::Events, call);
            Status::Ok
        }
        Ok(Err(Failure { status, message })) => {
            instance.log(
                status,
                Category::for_status(status),
                &format!("{call}: {message}"),
            );
            status
        }
        Err(panic) => {
            instance.state = State::Error;
            instance.log(
                Status::Error,
                Category::Error,
                &format!(
                    "{call}: internal error ({}); the instance must be reset or freed",
                    panic_message(&panic)
                ),
            );
            Status::Error
        }
    }
}

/// Runs `f` catching panics, for calls without an instance (instantiate, free): a panic
/// gives `fallback`.
pub fn guard<T>(fallback: T, f: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(fallback)
}

fn panic_message(panic: &Box<dyn Any + Send>) -> String {
    if let Some(s) = panic.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = panic.downcast_ref::<String>() {
        s.clone()
    } else {
        "panic".to_string()
    }
}

/// The string behind `p`, or `None` for NULL.
///
/// # Safety
/// `p` is NULL or points to a NUL-terminated string valid for the call.
pub unsafe fn opt_str(p: *const c_char) -> Option<String> {
    if p.is_null() {
        None
    } else {
        // SAFETY: non-null and NUL-terminated per this function's contract.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }
}

/// The slice behind (`p`, `n`); NULL is accepted when `n` is 0.
///
/// # Safety
/// `p` is NULL or points to `n` readable elements valid for the call.
pub unsafe fn slice<'a, T>(p: *const T, n: usize, what: &str) -> Outcome<&'a [T]> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(Failure::error(format!(
            "{what} is NULL but {n} elements were announced"
        )))
    } else {
        // SAFETY: non-null with `n` readable elements per this function's contract.
        Ok(unsafe { std::slice::from_raw_parts(p, n) })
    }
}

/// The mutable slice behind (`p`, `n`); NULL is accepted when `n` is 0.
///
/// # Safety
/// `p` is NULL or points to `n` writable elements valid for the call, aliased by nothing else.
pub unsafe fn slice_mut<'a, T>(p: *mut T, n: usize, what: &str) -> Outcome<&'a mut [T]> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(Failure::error(format!(
            "{what} is NULL but {n} elements were announced"
        )))
    } else {
        // SAFETY: non-null with `n` writable, unaliased elements per this function's contract.
        Ok(unsafe { std::slice::from_raw_parts_mut(p, n) })
    }
}

/// The folder a resource location names: a `file:` URI (FMI 2; `file:///p`, `file:/p` and
/// `file://localhost/p`, percent-decoded) or a plain path (FMI 3, and lenient for FMI 2).
///
/// # Errors
/// A URI of another scheme or host, or a bad percent escape.
pub fn resource_dir(location: &str) -> Result<PathBuf, String> {
    let path = if let Some(rest) = location.strip_prefix("file://") {
        if rest.starts_with('/') {
            percent_decode(rest)?
        } else if let Some(p) = rest.strip_prefix("localhost/") {
            percent_decode(&format!("/{p}"))?
        } else {
            return Err(format!(
                "resource location '{location}' names a remote host; only local files are supported"
            ));
        }
    } else if let Some(rest) = location.strip_prefix("file:") {
        if !rest.starts_with('/') {
            return Err(format!(
                "resource location '{location}' is not an absolute file URI"
            ));
        }
        percent_decode(rest)?
    } else if location.contains("://") {
        return Err(format!(
            "resource location '{location}' is not a file URI or a path"
        ));
    } else {
        location.to_string()
    };
    Ok(PathBuf::from(path))
}

fn percent_decode(s: &str) -> Result<String, String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes
                .get(i + 1..i + 3)
                .and_then(|h| std::str::from_utf8(h).ok())
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| format!("bad percent escape at byte {i} of '{s}'"))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("'{s}' does not decode to UTF-8"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::{Logger, Sink};
    use crate::model_description::FmiVersion;

    #[test]
    fn a_panic_inside_a_call_becomes_an_error_and_the_error_state() {
        let resources = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../urdf");
        let logger = Logger::new(Sink::None, std::ptr::null_mut(), "p", false);
        let instance = Instance::new(FmiVersion::V3, logger, Some(resources)).unwrap();
        let ptr: *mut c_void = Box::into_raw(Box::new(instance)).cast();
        let st = with_instance(ptr, "fmi3DoStep", |_| panic!("boom"));
        assert_eq!(st, Status::Error);
        // SAFETY: made by Box::into_raw above, freed below.
        let instance = unsafe { Box::from_raw(ptr.cast::<Instance>()) };
        assert_eq!(instance.state, State::Error);
        assert_eq!(
            with_instance(std::ptr::null_mut(), "x", |_| Ok(())),
            Status::Error
        );
    }

    #[test]
    fn resource_uris_of_every_spelling_decode() {
        let want = PathBuf::from("/tmp/a b/resources");
        assert_eq!(resource_dir("file:///tmp/a%20b/resources").unwrap(), want);
        assert_eq!(resource_dir("file:/tmp/a%20b/resources").unwrap(), want);
        assert_eq!(
            resource_dir("file://localhost/tmp/a%20b/resources").unwrap(),
            want
        );
        assert_eq!(resource_dir("/tmp/a b/resources").unwrap(), want);
        assert!(resource_dir("file://server/share").is_err());
        assert!(resource_dir("http://x/y").is_err());
        assert!(resource_dir("file:///bad%2").is_err());
    }
}
