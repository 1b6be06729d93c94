//! What the FMI 3.0 and 2.0 functions share: the instance handle behind the C pointer,
//! the logger, the panic guard, and reading the packaged case.

use imps::fmi::{FmiError, Instance, Severity};
use std::ffi::{c_char, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

/// The status of a call, in the order both versions number it (OK, Warning, Discard,
/// Error, Fatal).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(i32)]
pub enum Status {
    Ok,
    Warning,
    Discard,
    Error,
    Fatal,
}

/// FMI 3.0's logger.
pub type Fmi3Logger = unsafe extern "C" fn(
    env: *mut c_void,
    status: i32,
    category: *const c_char,
    message: *const c_char,
);

/// FMI 2.0's logger (a printf-style variadic function).
pub type Fmi2Logger = unsafe extern "C" fn(
    env: *mut c_void,
    instance_name: *const c_char,
    status: i32,
    category: *const c_char,
    message: *const c_char,
    ...
);

/// Where messages go.
pub enum Logger {
    V3(Option<Fmi3Logger>, *mut c_void),
    V2(Option<Fmi2Logger>, *mut c_void),
}

/// An FMU instance behind the C pointer.
pub struct Handle {
    pub instance: Instance,
    pub name: CString,
    pub logger: Logger,
    /// `loggingOn`: whether informational messages are logged (errors always are).
    pub logging_on: bool,
    /// The last `doStep` ended the simulation (FMI 2.0 `fmi2Terminated` status).
    pub terminated: bool,
    /// FMI 2.0: the start time given to `fmi2SetupExperiment`.
    pub start_time: f64,
}

fn c_string(s: &str) -> CString {
    CString::new(s.replace('\0', " ")).expect("no interior NUL")
}

impl Handle {
    /// Log `message` under `category` (errors and warnings always; the rest only with
    /// logging on).
    pub fn log(&self, status: Status, category: &str, message: &str) {
        if status == Status::Ok && !self.logging_on {
            return;
        }
        emit(&self.logger, &self.name, status, category, message);
    }

    /// Log a failed call and give its status.
    pub fn fail(&self, e: &FmiError) -> Status {
        let status = match e.severity {
            Severity::Discard => Status::Discard,
            Severity::Error => Status::Error,
        };
        let category = if status == Status::Discard {
            "logStatusWarning"
        } else {
            "logStatusError"
        };
        self.log(status, category, &e.message);
        status
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Run `f` on the instance behind `ptr`: an error is logged and turned into its status,
/// a panic into `Error` (never unwinding into the master), a null pointer into `Error`.
pub fn guard(ptr: *mut c_void, f: impl FnOnce(&mut Handle) -> Result<Status, FmiError>) -> Status {
    if ptr.is_null() {
        return Status::Error;
    }
    // SAFETY: a non-null instance pointer is one this library's instantiate returned and
    // the master has not freed (FMI); the master calls an instance from one thread at a
    // time.
    let handle = unsafe { &mut *(ptr as *mut Handle) };
    match catch_unwind(AssertUnwindSafe(|| f(&mut *handle))) {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => handle.fail(&e),
        Err(p) => {
            let msg = format!("internal error (please report): {}", panic_message(&*p));
            handle.log(Status::Error, "logStatusError", &msg);
            Status::Error
        }
    }
}

/// A C string argument (`None` for a null pointer or one that is not UTF-8).
///
/// # Safety
/// `p` is null or a NUL-terminated string valid for the call.
pub unsafe fn str_arg<'a>(p: *const c_char) -> Option<&'a str> {
    if p.is_null() {
        None
    } else {
        CStr::from_ptr(p).to_str().ok()
    }
}

/// A slice argument of `n` elements (empty for `n = 0`, even with a null pointer).
///
/// # Safety
/// `p` points to `n` valid elements when `n > 0`.
pub unsafe fn slice<'a, T>(p: *const T, n: usize) -> Result<&'a [T], FmiError> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err(error("a null array was passed with a non-zero length"))
    } else {
        Ok(std::slice::from_raw_parts(p, n))
    }
}

/// A mutable slice argument of `n` elements.
///
/// # Safety
/// `p` points to `n` valid, writable elements when `n > 0`.
pub unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Result<&'a mut [T], FmiError> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err(error("a null array was passed with a non-zero length"))
    } else {
        Ok(std::slice::from_raw_parts_mut(p, n))
    }
}

pub fn error(message: impl Into<String>) -> FmiError {
    FmiError {
        severity: Severity::Error,
        message: message.into(),
    }
}

/// The path of a `file:` URI (FMI 2.0's `fmuResourceLocation`), percent-decoded.
pub fn path_of_uri(uri: &str) -> Result<PathBuf, String> {
    let rest = uri
        .strip_prefix("file://localhost/")
        .map(|r| format!("/{r}"))
        .or_else(|| uri.strip_prefix("file://").map(String::from))
        .or_else(|| uri.strip_prefix("file:").map(String::from))
        .ok_or_else(|| format!("resource location {uri:?} is not a file: URI"))?;
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).unwrap_or("");
            if let Ok(b) = u8::from_str_radix(hex, 16) {
                out.push(b);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    let s =
        String::from_utf8(out).map_err(|_| format!("resource location {uri:?} is not UTF-8"))?;
    Ok(PathBuf::from(s))
}

/// Instantiate from the packaged case `resources/case.toml` in `resources`.
pub fn instantiate(resources: &Path, token: &str) -> Result<Instance, String> {
    let case = resources.join("case.toml");
    let text = std::fs::read_to_string(&case)
        .map_err(|e| format!("cannot read the FMU's case {}: {e}", case.display()))?;
    Instance::new(&text, &case.display().to_string(), token).map_err(|e| e.message)
}

/// Log through a logger before an instance exists (instantiation errors).
pub fn log_early(logger: &Logger, name: &str, message: &str) {
    emit(
        logger,
        &c_string(name),
        Status::Error,
        "logStatusError",
        message,
    );
}

/// Call the master's logger.
fn emit(logger: &Logger, name: &CStr, status: Status, category: &str, message: &str) {
    let category = c_string(category);
    let message = c_string(message);
    // SAFETY: the master's callbacks take these NUL-terminated strings for the call; the
    // FMI 2.0 one formats "%s" with the message, so a `%` in it is not a directive.
    unsafe {
        match *logger {
            Logger::V3(Some(f), env) => f(env, status as i32, category.as_ptr(), message.as_ptr()),
            Logger::V2(Some(f), env) => f(
                env,
                name.as_ptr(),
                status as i32,
                category.as_ptr(),
                c"%s".as_ptr(),
                message.as_ptr(),
            ),
            _ => {}
        }
    }
}

/// The instance pointer of a new handle made by `make`, or null with the reason logged
/// (a panic in `make` included).
pub fn new_instance(
    logger: &Logger,
    name: &str,
    make: impl FnOnce() -> Result<Handle, String>,
) -> *mut c_void {
    match catch_unwind(AssertUnwindSafe(make)) {
        Ok(Ok(h)) => Box::into_raw(Box::new(h)) as *mut c_void,
        Ok(Err(m)) => {
            log_early(logger, name, &m);
            std::ptr::null_mut()
        }
        Err(p) => {
            let m = format!("internal error while instantiating: {}", panic_message(&*p));
            log_early(logger, name, &m);
            std::ptr::null_mut()
        }
    }
}

/// A handle's name as a C string.
pub fn name_of(name: &str) -> CString {
    c_string(name)
}

/// Free a handle from [`new_instance`].
///
/// # Safety
/// `ptr` is null or from [`new_instance`], not freed before.
pub unsafe fn free(ptr: *mut c_void) {
    if !ptr.is_null() {
        let _ = catch_unwind(AssertUnwindSafe(|| drop(Box::from_raw(ptr as *mut Handle))));
    }
}

/// Get the values of `vrs` as type `ty` into `out` (of the same length).
pub fn get_values<T>(
    h: &Handle,
    vrs: &[u32],
    out: &mut [T],
    ty: imps::fmi::Type,
    from: fn(f64) -> T,
) -> Result<Status, FmiError> {
    for (o, &vr) in out.iter_mut().zip(vrs) {
        *o = from(h.instance.get(vr, ty)?);
    }
    Ok(Status::Ok)
}

/// Set the variables `vrs` of type `ty` to `values`, in order; the first bad one stops.
pub fn set_values<T: Copy>(
    h: &mut Handle,
    vrs: &[u32],
    values: &[T],
    ty: imps::fmi::Type,
    to: fn(T) -> f64,
) -> Result<Status, FmiError> {
    for (&vr, &v) in vrs.iter().zip(values) {
        h.instance.set(vr, ty, to(v))?;
    }
    Ok(Status::Ok)
}

/// The FMU-state functions of both versions (`fmi3FMUState`, `fmi2FMUstate`: a boxed
/// [`imps::fmi::Saved`]).
pub mod state {
    use super::{error, slice, slice_mut, Handle, Status};
    use imps::fmi::{FmiError, Saved};
    use std::ffi::c_void;

    /// Store `saved` at `*state`: a new box, or over the state already there (FMI allows
    /// both).
    unsafe fn put(state: *mut *mut c_void, saved: Saved) {
        if (*state).is_null() {
            *state = Box::into_raw(Box::new(saved)) as *mut c_void;
        } else {
            *((*state) as *mut Saved) = saved;
        }
    }

    /// # Safety
    /// `state` is null or points to null or to a state of this library.
    pub unsafe fn get(h: &Handle, state: *mut *mut c_void) -> Result<Status, FmiError> {
        if state.is_null() {
            return Err(error("GetFMUState: the state argument is a null pointer"));
        }
        put(state, h.instance.save());
        Ok(Status::Ok)
    }

    /// # Safety
    /// `state` is null or a state of this library.
    pub unsafe fn set(h: &mut Handle, state: *mut c_void) -> Result<Status, FmiError> {
        if state.is_null() {
            return Err(error("SetFMUState: the state is a null pointer"));
        }
        h.instance.restore(&*(state as *const Saved))?;
        h.terminated = false;
        Ok(Status::Ok)
    }

    /// # Safety
    /// As [`get`]; the state is freed and `*state` set to null.
    pub unsafe fn free(state: *mut *mut c_void) -> Result<Status, FmiError> {
        if !state.is_null() && !(*state).is_null() {
            drop(Box::from_raw((*state) as *mut Saved));
            *state = std::ptr::null_mut();
        }
        Ok(Status::Ok)
    }

    /// # Safety
    /// `state` is null or a state of this library; `size` is null or writable.
    pub unsafe fn size(
        h: &Handle,
        state: *mut c_void,
        size: *mut usize,
    ) -> Result<Status, FmiError> {
        if state.is_null() || size.is_null() {
            return Err(error("SerializedFMUStateSize: a null pointer"));
        }
        *size = h.instance.serialize(&*(state as *const Saved)).len();
        Ok(Status::Ok)
    }

    /// # Safety
    /// `state` is null or a state of this library; `out` holds `size` writable bytes.
    pub unsafe fn serialize(
        h: &Handle,
        state: *mut c_void,
        out: *mut u8,
        size: usize,
    ) -> Result<Status, FmiError> {
        if state.is_null() {
            return Err(error("SerializeFMUState: the state is a null pointer"));
        }
        let bytes = h.instance.serialize(&*(state as *const Saved));
        if bytes.len() != size {
            return Err(error(format!(
                "SerializeFMUState: size {size}, but the state takes {} bytes \
                 (SerializedFMUStateSize)",
                bytes.len()
            )));
        }
        slice_mut(out, size)?.copy_from_slice(&bytes);
        Ok(Status::Ok)
    }

    /// # Safety
    /// `bytes` holds `size` readable bytes; `state` as in [`get`].
    pub unsafe fn deserialize(
        h: &Handle,
        bytes: *const u8,
        size: usize,
        state: *mut *mut c_void,
    ) -> Result<Status, FmiError> {
        if state.is_null() {
            return Err(error(
                "DeserializeFMUState: the state argument is a null pointer",
            ));
        }
        put(state, h.instance.deserialize(slice(bytes, size)?)?);
        Ok(Status::Ok)
    }
}
