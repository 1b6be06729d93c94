//! FMI 2.0 Co-Simulation (`fmi2Functions.h`): the common and co-simulation functions.
//! Those this FMU does not provide (input and output derivatives, directional derivatives,
//! asynchronous steps, Boolean and String variables) return `fmi2Error` with a message.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use crate::common::{
    error, free, get_values, guard, instantiate, name_of, new_instance, path_of_uri, set_values,
    slice, slice_mut, state, str_arg, Fmi2Logger, Handle, Logger, Status,
};
use imps::fmi::{Severity, Type};
use std::ffi::{c_char, c_int, c_uint, c_void};

type Component = *mut c_void;
type FmuState = *mut c_void;
type Vr = c_uint;
type Boolean = c_int;

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<Fmi2Logger>,
    pub allocate_memory: *mut c_void,
    pub free_memory: *mut c_void,
    pub step_finished: *mut c_void,
    pub component_environment: *mut c_void,
}

/// `fmi2CoSimulation` of `fmi2Type`.
const CO_SIMULATION: c_int = 1;

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: Component,
    logging_on: Boolean,
    _n_categories: usize,
    _categories: *const *const c_char,
) -> Status {
    guard(c, |h| {
        h.logging_on = logging_on != 0;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: Boolean,
    logging_on: Boolean,
) -> Component {
    let (log, env) = if functions.is_null() {
        (None, std::ptr::null_mut())
    } else {
        ((*functions).logger, (*functions).component_environment)
    };
    let logger = Logger::V2(log, env);
    let name = str_arg(instance_name).unwrap_or("imps").to_string();
    new_instance(&logger, &name, || {
        if fmu_type != CO_SIMULATION {
            return Err("this FMU supports Co-Simulation only".into());
        }
        let uri = str_arg(resource_location)
            .ok_or("the FMU needs its resource location (resources/case.toml)")?;
        let resources = path_of_uri(uri)?;
        let instance = instantiate(&resources, str_arg(guid).unwrap_or(""))?;
        Ok(Handle {
            instance,
            name: name_of(&name),
            logger: Logger::V2(log, env),
            logging_on: logging_on != 0,
            terminated: false,
            start_time: 0.0,
        })
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
    free(c)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: Component,
    _tolerance_defined: Boolean,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: Boolean,
    _stop_time: f64,
) -> Status {
    guard(c, |h| {
        if !start_time.is_finite() {
            return Err(error(format!("start time {start_time} is not finite")));
        }
        h.start_time = start_time;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
    guard(c, |h| {
        h.instance.enter_initialization(h.start_time)?;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
    guard(c, |h| {
        h.instance.exit_initialization()?;
        h.log(Status::Ok, "logEvents", "initialised");
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: Component) -> Status {
    guard(c, |h| {
        h.instance.terminate()?;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: Component) -> Status {
    guard(c, |h| {
        h.instance.reset();
        h.terminated = false;
        h.start_time = 0.0;
        Ok(Status::Ok)
    })
}

unsafe fn get<T: Copy>(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *mut T,
    ty: Type,
    from: fn(f64) -> T,
) -> Status {
    guard(c, |h| {
        get_values(h, slice(vrs, n)?, slice_mut(values, n)?, ty, from)
    })
}

unsafe fn set<T: Copy>(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *const T,
    ty: Type,
    to: fn(T) -> f64,
) -> Status {
    guard(c, |h| {
        set_values(h, slice(vrs, n)?, slice(values, n)?, ty, to)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *mut f64,
) -> Status {
    get(c, vrs, n, values, Type::Float64, |x| x)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *const f64,
) -> Status {
    set(c, vrs, n, values, Type::Float64, |x| x)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *mut c_int,
) -> Status {
    get(c, vrs, n, values, Type::Int32, |x| x as c_int)
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(
    c: Component,
    vrs: *const Vr,
    n: usize,
    values: *const c_int,
) -> Status {
    set(c, vrs, n, values, Type::Int32, f64::from)
}

/// Get or set of a type this FMU has no variables of: fine for zero references.
macro_rules! no_variables_of {
    ($($name:ident($ty:ty, $what:literal)),* $(,)?) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name(c: Component, _vrs: *const Vr, n: usize, _values: $ty) -> Status {
            guard(c, |_| {
                if n == 0 {
                    Ok(Status::Ok)
                } else {
                    Err(error(concat!("this FMU has no ", $what, " variables")))
                }
            })
        }
    )*};
}

no_variables_of!(
    fmi2GetBoolean(*mut Boolean, "Boolean"),
    fmi2SetBoolean(*const Boolean, "Boolean"),
    fmi2GetString(*mut *const c_char, "String"),
    fmi2SetString(*const *const c_char, "String"),
);

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: Component,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: Boolean,
) -> Status {
    guard(c, |h| {
        let r = h
            .instance
            .do_step(current_communication_point, communication_step_size);
        if let Err(e) = &r {
            h.terminated = e.severity == Severity::Discard;
        }
        r.map(|_| Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: Component) -> Status {
    guard(c, |_| {
        Err(error("fmi2CancelStep: doStep never returns fmi2Pending"))
    })
}

/// `fmi2StatusKind`.
const DO_STEP_STATUS: c_int = 0;
const LAST_SUCCESSFUL_TIME: c_int = 2;
const TERMINATED: c_int = 3;

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: Component, kind: c_int, value: *mut Status) -> Status {
    guard(c, |_| {
        if kind != DO_STEP_STATUS || value.is_null() {
            return Err(error("fmi2GetStatus: only fmi2DoStepStatus is a Status"));
        }
        // doStep is synchronous: its status was its return value.
        *value = Status::Ok;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: Component, kind: c_int, value: *mut f64) -> Status {
    guard(c, |h| {
        if kind != LAST_SUCCESSFUL_TIME || value.is_null() {
            return Err(error(
                "fmi2GetRealStatus: only fmi2LastSuccessfulTime is a Real",
            ));
        }
        *value = h.instance.solver_time();
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: Component,
    _kind: c_int,
    _value: *mut c_int,
) -> Status {
    guard(c, |_| {
        Err(error("fmi2GetIntegerStatus: no Integer status is defined"))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: Component,
    kind: c_int,
    value: *mut Boolean,
) -> Status {
    guard(c, |h| {
        if kind != TERMINATED || value.is_null() {
            return Err(error(
                "fmi2GetBooleanStatus: only fmi2Terminated is a Boolean",
            ));
        }
        *value = h.terminated as Boolean;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: Component,
    _kind: c_int,
    _value: *mut *const c_char,
) -> Status {
    guard(c, |_| {
        Err(error(
            "fmi2GetStringStatus: doStep never returns fmi2Pending",
        ))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, s: *mut FmuState) -> Status {
    guard(c, |h| state::get(h, s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, s: FmuState) -> Status {
    guard(c, |h| state::set(h, s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, s: *mut FmuState) -> Status {
    guard(c, |_| state::free(s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: Component,
    s: FmuState,
    size: *mut usize,
) -> Status {
    guard(c, |h| state::size(h, s, size))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: Component,
    s: FmuState,
    serialized: *mut u8,
    size: usize,
) -> Status {
    guard(c, |h| state::serialize(h, s, serialized, size))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: Component,
    serialized: *const u8,
    size: usize,
    s: *mut FmuState,
) -> Status {
    guard(c, |h| state::deserialize(h, serialized, size, s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: Component,
    _unknowns: *const Vr,
    _n_unknowns: usize,
    _knowns: *const Vr,
    _n_knowns: usize,
    _dv_known: *const f64,
    _dv_unknown: *mut f64,
) -> Status {
    guard(c, |_| {
        Err(error(
            "fmi2GetDirectionalDerivative is not provided by this FMU",
        ))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: Component,
    _vrs: *const Vr,
    _n: usize,
    _orders: *const c_int,
    _values: *const f64,
) -> Status {
    guard(c, |_| {
        Err(error("fmi2SetRealInputDerivatives is not provided by this FMU (canInterpolateInputs = false)"))
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: Component,
    _vrs: *const Vr,
    _n: usize,
    _orders: *const c_int,
    _values: *mut f64,
) -> Status {
    guard(c, |_| {
        Err(error("fmi2GetRealOutputDerivatives is not provided by this FMU (maxOutputDerivativeOrder = 0)"))
    })
}
