//! Logging through the importer's callback, the only place an instance writes messages to.
//! FMI 2's logger is variadic with a printf format: the message always goes as the argument of
//! `"%s"` (never as the format), with `#` doubled (FMI 2's variable-reference escape).

use std::ffi::{c_char, c_int, c_void, CString};

use crate::instance::Status;
use crate::model_description::LOG_CATEGORIES;

/// `fmi2CallbackLogger`.
pub type Fmi2Logger = unsafe extern "C" fn(
    component_environment: *mut c_void,
    instance_name: *const c_char,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
    ...
);

/// `fmi3LogMessageCallback`.
pub type Fmi3LogMessage = unsafe extern "C" fn(
    instance_environment: *mut c_void,
    status: c_int,
    category: *const c_char,
    message: *const c_char,
);

/// A declared log category ([`LOG_CATEGORIES`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Category {
    Events,
    Warning,
    Error,
    Fatal,
}

impl Category {
    fn index(self) -> usize {
        match self {
            Category::Events => 0,
            Category::Warning => 1,
            Category::Error => 2,
            Category::Fatal => 3,
        }
    }

    /// The category matching a failure status.
    pub fn for_status(status: Status) -> Self {
        match status {
            Status::Ok => Category::Events,
            Status::Warning | Status::Discard => Category::Warning,
            Status::Error => Category::Error,
            Status::Fatal => Category::Fatal,
        }
    }
}

/// Where messages go.
#[derive(Clone, Copy)]
pub enum Sink {
    /// The importer gave no callback.
    None,
    Fmi2(Fmi2Logger),
    Fmi3(Fmi3LogMessage),
}

/// The instance's logger.
pub struct Logger {
    sink: Sink,
    environment: *mut c_void,
    instance_name: CString,
    category_names: Vec<CString>,
    /// `loggingOn` of instantiate / SetDebugLogging: gates the debug (event) messages.
    logging_on: bool,
    /// Categories switched on by SetDebugLogging (all by default).
    enabled: [bool; 4],
}

impl Logger {
    /// A logger for the instance `instance_name`.
    pub fn new(
        sink: Sink,
        environment: *mut c_void,
        instance_name: &str,
        logging_on: bool,
    ) -> Self {
        Self {
            sink,
            environment,
            instance_name: c_string(instance_name),
            category_names: LOG_CATEGORIES.iter().map(|(n, _)| c_string(n)).collect(),
            logging_on,
            enabled: [true; 4],
        }
    }

    /// `SetDebugLogging`: `categories` empty means all of them.
    ///
    /// # Errors
    /// The name of a category that is not declared (nothing is changed then).
    pub fn set_debug_logging(&mut self, on: bool, categories: &[String]) -> Result<(), String> {
        let mut enabled = [categories.is_empty(); 4];
        for c in categories {
            let i = LOG_CATEGORIES
                .iter()
                .position(|(n, _)| n == c)
                .ok_or_else(|| {
                    format!(
                        "unknown log category '{c}'; categories are: {}",
                        LOG_CATEGORIES
                            .iter()
                            .map(|(n, _)| *n)
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                })?;
            enabled[i] = true;
        }
        self.logging_on = on;
        self.enabled = enabled;
        Ok(())
    }

    /// Logs `message`. Failures (warning and worse) are always reported, unless their category
    /// was switched off; debug messages only while logging is on.
    pub fn log(&self, status: Status, category: Category, message: &str) {
        if !self.enabled[category.index()] || (category == Category::Events && !self.logging_on) {
            return;
        }
        let category_name = self.category_names[category.index()].as_ptr();
        match self.sink {
            Sink::None => {}
            Sink::Fmi2(logger) => {
                let text = c_string(&message.replace('#', "##"));
                // SAFETY: the importer's logger, called with valid NUL-terminated strings that
                // outlive the call; the message is passed as the argument of "%s", never as the
                // format.
                unsafe {
                    logger(
                        self.environment,
                        self.instance_name.as_ptr(),
                        status as c_int,
                        category_name,
                        c"%s".as_ptr(),
                        text.as_ptr(),
                    );
                }
            }
            Sink::Fmi3(log_message) => {
                let text = c_string(message);
                // SAFETY: the importer's callback, called with valid NUL-terminated strings that
                // outlive the call.
                unsafe {
                    log_message(
                        self.environment,
                        status as c_int,
                        category_name,
                        text.as_ptr(),
                    );
                }
            }
        }
    }

    /// The instance name the importer gave.
    pub fn instance_name(&self) -> String {
        self.instance_name.to_string_lossy().into_owned()
    }
}

/// A C string of `s`, with interior NULs replaced (they cannot be passed through C).
pub fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', "\u{FFFD}")).expect("NULs were replaced")
}
