//! FMI 3.0 Co-Simulation (`fmi3Functions.h`): every function of the standard's common and
//! co-simulation sets is exported; those this FMU does not provide (Model Exchange,
//! Scheduled Execution, event mode, clocks, derivatives, configuration mode, types it has
//! no variables of) return `fmi3Error` with a message naming the function.

#![allow(non_snake_case, clippy::missing_safety_doc, clippy::too_many_arguments)]

use crate::common::{
    error, free, get_values, guard, instantiate, log_early, name_of, new_instance, set_values,
    slice, slice_mut, state, str_arg, Handle, Logger, Status,
};
use imps::fmi::{Severity, Type};
use std::ffi::{c_char, c_void};
use std::path::Path;

type Instance = *mut c_void;
type FmuState = *mut c_void;
type Vr = u32;

#[no_mangle]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    instance: Instance,
    logging_on: bool,
    _n_categories: usize,
    _categories: *const *const c_char,
) -> Status {
    guard(instance, |h| {
        h.logging_on = logging_on;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    instance_name: *const c_char,
    instantiation_token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate_variables: *const Vr,
    _n_required_intermediate_variables: usize,
    instance_environment: *mut c_void,
    log_message: Option<crate::common::Fmi3Logger>,
    _intermediate_update: *mut c_void,
) -> Instance {
    let logger = Logger::V3(log_message, instance_environment);
    let name = str_arg(instance_name).unwrap_or("imps").to_string();
    new_instance(&logger, &name, || {
        if event_mode_used {
            return Err("this FMU has no event mode (hasEventMode = false)".into());
        }
        let resources = str_arg(resource_path)
            .ok_or("the FMU needs its resource path (resources/case.toml)")?;
        let token = str_arg(instantiation_token).unwrap_or("");
        let instance = instantiate(Path::new(resources), token)?;
        Ok(Handle {
            instance,
            name: name_of(&name),
            logger: Logger::V3(log_message, instance_environment),
            logging_on,
            terminated: false,
            start_time: 0.0,
        })
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateModelExchange(
    instance_name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: Option<crate::common::Fmi3Logger>,
) -> Instance {
    co_simulation_only(instance_name, instance_environment, log_message)
}

/// No instance of another interface type: null, with the reason logged.
unsafe fn co_simulation_only(
    instance_name: *const c_char,
    instance_environment: *mut c_void,
    log_message: Option<crate::common::Fmi3Logger>,
) -> Instance {
    let name = str_arg(instance_name).unwrap_or("imps");
    let logger = Logger::V3(log_message, instance_environment);
    log_early(&logger, name, "this FMU supports Co-Simulation only");
    std::ptr::null_mut()
}

#[no_mangle]
pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
    instance_name: *const c_char,
    _token: *const c_char,
    _resource_path: *const c_char,
    _visible: bool,
    _logging_on: bool,
    instance_environment: *mut c_void,
    log_message: Option<crate::common::Fmi3Logger>,
    _clock_update: *mut c_void,
    _lock_preemption: *mut c_void,
    _unlock_preemption: *mut c_void,
) -> Instance {
    co_simulation_only(instance_name, instance_environment, log_message)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3FreeInstance(instance: Instance) {
    free(instance)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    instance: Instance,
    _tolerance_defined: bool,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: bool,
    _stop_time: f64,
) -> Status {
    guard(instance, |h| {
        h.instance.enter_initialization(start_time)?;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3ExitInitializationMode(instance: Instance) -> Status {
    guard(instance, |h| {
        h.instance.exit_initialization()?;
        let n = h
            .instance
            .get(particle_count_vr(h), Type::Float64)
            .unwrap_or(0.0);
        h.log(
            Status::Ok,
            "logEvents",
            &format!("initialised: {n} fluid particles"),
        );
        Ok(Status::Ok)
    })
}

fn particle_count_vr(h: &Handle) -> u32 {
    h.instance
        .variables()
        .reference("particle_count")
        .unwrap_or(0)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3Terminate(instance: Instance) -> Status {
    guard(instance, |h| {
        h.instance.terminate()?;
        Ok(Status::Ok)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3Reset(instance: Instance) -> Status {
    guard(instance, |h| {
        h.instance.reset();
        h.terminated = false;
        Ok(Status::Ok)
    })
}

/// The value references and values of a get or set: scalars only, so
/// `nValues == nValueReferences`.
fn check_scalars(n_vrs: usize, n_values: usize) -> Result<(), imps::fmi::FmiError> {
    if n_values == n_vrs {
        Ok(())
    } else {
        Err(error(format!(
            "nValues = {n_values} but {n_vrs} value references: every variable is a scalar"
        )))
    }
}

unsafe fn get<T: Copy>(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *mut T,
    n_values: usize,
    ty: Type,
    from: fn(f64) -> T,
) -> Status {
    guard(instance, |h| {
        check_scalars(n_vrs, n_values)?;
        get_values(
            h,
            slice(vrs, n_vrs)?,
            slice_mut(values, n_values)?,
            ty,
            from,
        )
    })
}

unsafe fn set<T: Copy>(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *const T,
    n_values: usize,
    ty: Type,
    to: fn(T) -> f64,
) -> Status {
    guard(instance, |h| {
        check_scalars(n_vrs, n_values)?;
        set_values(h, slice(vrs, n_vrs)?, slice(values, n_values)?, ty, to)
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetFloat64(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *mut f64,
    n_values: usize,
) -> Status {
    get(instance, vrs, n_vrs, values, n_values, Type::Float64, |x| x)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetFloat64(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *const f64,
    n_values: usize,
) -> Status {
    set(instance, vrs, n_vrs, values, n_values, Type::Float64, |x| x)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetInt32(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *mut i32,
    n_values: usize,
) -> Status {
    get(instance, vrs, n_vrs, values, n_values, Type::Int32, |x| {
        x as i32
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetInt32(
    instance: Instance,
    vrs: *const Vr,
    n_vrs: usize,
    values: *const i32,
    n_values: usize,
) -> Status {
    set(
        instance,
        vrs,
        n_vrs,
        values,
        n_values,
        Type::Int32,
        f64::from,
    )
}

/// Get or set of a type this FMU has no variables of: fine for zero references.
macro_rules! no_variables_of {
    ($($name:ident($ty:ty, $what:literal)),* $(,)?) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name(
            instance: Instance,
            _vrs: *const Vr,
            n_vrs: usize,
            _values: $ty,
            _n_values: usize,
        ) -> Status {
            guard(instance, |_| {
                if n_vrs == 0 {
                    Ok(Status::Ok)
                } else {
                    Err(error(concat!("this FMU has no ", $what, " variables")))
                }
            })
        }
    )*};
}

no_variables_of!(
    fmi3GetFloat32(*mut f32, "Float32"),
    fmi3GetInt8(*mut i8, "Int8"),
    fmi3GetUInt8(*mut u8, "UInt8"),
    fmi3GetInt16(*mut i16, "Int16"),
    fmi3GetUInt16(*mut u16, "UInt16"),
    fmi3GetUInt32(*mut u32, "UInt32"),
    fmi3GetInt64(*mut i64, "Int64"),
    fmi3GetUInt64(*mut u64, "UInt64"),
    fmi3GetBoolean(*mut bool, "Boolean"),
    fmi3GetString(*mut *const c_char, "String"),
    fmi3SetFloat32(*const f32, "Float32"),
    fmi3SetInt8(*const i8, "Int8"),
    fmi3SetUInt8(*const u8, "UInt8"),
    fmi3SetInt16(*const i16, "Int16"),
    fmi3SetUInt16(*const u16, "UInt16"),
    fmi3SetUInt32(*const u32, "UInt32"),
    fmi3SetInt64(*const i64, "Int64"),
    fmi3SetUInt64(*const u64, "UInt64"),
    fmi3SetBoolean(*const bool, "Boolean"),
    fmi3SetString(*const *const c_char, "String"),
);

#[no_mangle]
pub unsafe extern "C" fn fmi3GetBinary(
    instance: Instance,
    _vrs: *const Vr,
    n_vrs: usize,
    _sizes: *mut usize,
    _values: *mut *const u8,
    _n_values: usize,
) -> Status {
    no_binary(instance, n_vrs)
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetBinary(
    instance: Instance,
    _vrs: *const Vr,
    n_vrs: usize,
    _sizes: *const usize,
    _values: *const *const u8,
    _n_values: usize,
) -> Status {
    no_binary(instance, n_vrs)
}

fn no_binary(instance: Instance, n_vrs: usize) -> Status {
    guard(instance, |_| {
        if n_vrs == 0 {
            Ok(Status::Ok)
        } else {
            Err(error("this FMU has no Binary variables"))
        }
    })
}

#[no_mangle]
pub unsafe extern "C" fn fmi3DoStep(
    instance: Instance,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior_to_current_point: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> Status {
    let mut reached = f64::NAN;
    let mut terminate = false;
    let status = guard(instance, |h| {
        let r = h
            .instance
            .do_step(current_communication_point, communication_step_size);
        reached = h.instance.solver_time();
        match r {
            Ok(_) => Ok(Status::Ok),
            Err(e) => {
                // A step that failed numerically ends the run unless the master rolls it back.
                terminate = e.severity == Severity::Discard;
                Err(e)
            }
        }
    });
    let ok = status == Status::Ok;
    for (p, v) in [
        (event_handling_needed, false),
        (early_return, false),
        (terminate_simulation, !ok && terminate),
    ] {
        if !p.is_null() {
            *p = v;
        }
    }
    if !last_successful_time.is_null() {
        *last_successful_time = if ok {
            current_communication_point + communication_step_size
        } else {
            reached
        };
    }
    status
}

#[no_mangle]
pub unsafe extern "C" fn fmi3GetFMUState(instance: Instance, s: *mut FmuState) -> Status {
    guard(instance, |h| state::get(h, s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SetFMUState(instance: Instance, s: FmuState) -> Status {
    guard(instance, |h| state::set(h, s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3FreeFMUState(instance: Instance, s: *mut FmuState) -> Status {
    guard(instance, |_| state::free(s))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SerializedFMUStateSize(
    instance: Instance,
    s: FmuState,
    size: *mut usize,
) -> Status {
    guard(instance, |h| state::size(h, s, size))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3SerializeFMUState(
    instance: Instance,
    s: FmuState,
    serialized: *mut u8,
    size: usize,
) -> Status {
    guard(instance, |h| state::serialize(h, s, serialized, size))
}

#[no_mangle]
pub unsafe extern "C" fn fmi3DeserializeFMUState(
    instance: Instance,
    serialized: *const u8,
    size: usize,
    s: *mut FmuState,
) -> Status {
    guard(instance, |h| state::deserialize(h, serialized, size, s))
}

/// Functions this FMU does not provide: `fmi3Error` with a message naming them.
macro_rules! unsupported {
    ($($name:ident($($arg:ident: $ty:ty),*)),* $(,)?) => {$(
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: Instance $(, $arg: $ty)*) -> Status {
            $(let _ = $arg;)*
            guard(instance, |_| {
                Err(error(concat!(stringify!($name), " is not provided by this FMU (Co-Simulation without event mode, clocks or derivatives)")))
            })
        }
    )*};
}

unsupported!(
    fmi3EnterEventMode(),
    fmi3EnterStepMode(),
    fmi3EnterConfigurationMode(),
    fmi3ExitConfigurationMode(),
    fmi3EnterContinuousTimeMode(),
    fmi3EvaluateDiscreteStates(),
    fmi3GetClock(vrs: *const Vr, n: usize, values: *mut bool),
    fmi3SetClock(vrs: *const Vr, n: usize, values: *const bool),
    fmi3GetNumberOfVariableDependencies(vr: Vr, n: *mut usize),
    fmi3GetVariableDependencies(
        dependent: Vr,
        element_indices_of_dependent: *mut usize,
        independents: *mut Vr,
        element_indices_of_independents: *mut usize,
        dependency_kinds: *mut i32,
        n: usize
    ),
    fmi3GetDirectionalDerivative(
        unknowns: *const Vr,
        n_unknowns: usize,
        knowns: *const Vr,
        n_knowns: usize,
        seed: *const f64,
        n_seed: usize,
        sensitivity: *mut f64,
        n_sensitivity: usize
    ),
    fmi3GetAdjointDerivative(
        unknowns: *const Vr,
        n_unknowns: usize,
        knowns: *const Vr,
        n_knowns: usize,
        seed: *const f64,
        n_seed: usize,
        sensitivity: *mut f64,
        n_sensitivity: usize
    ),
    fmi3GetIntervalDecimal(vrs: *const Vr, n: usize, intervals: *mut f64, qualifiers: *mut i32),
    fmi3GetIntervalFraction(
        vrs: *const Vr,
        n: usize,
        counters: *mut u64,
        resolutions: *mut u64,
        qualifiers: *mut i32
    ),
    fmi3GetShiftDecimal(vrs: *const Vr, n: usize, shifts: *mut f64),
    fmi3GetShiftFraction(vrs: *const Vr, n: usize, counters: *mut u64, resolutions: *mut u64),
    fmi3SetIntervalDecimal(vrs: *const Vr, n: usize, intervals: *const f64),
    fmi3SetIntervalFraction(vrs: *const Vr, n: usize, counters: *const u64, resolutions: *const u64),
    fmi3SetShiftDecimal(vrs: *const Vr, n: usize, shifts: *const f64),
    fmi3SetShiftFraction(vrs: *const Vr, n: usize, counters: *const u64, resolutions: *const u64),
    fmi3UpdateDiscreteStates(
        discrete_states_need_update: *mut bool,
        terminate_simulation: *mut bool,
        nominals_changed: *mut bool,
        values_changed: *mut bool,
        next_event_time_defined: *mut bool,
        next_event_time: *mut f64
    ),
    fmi3CompletedIntegratorStep(
        no_set_prior: bool,
        enter_event_mode: *mut bool,
        terminate_simulation: *mut bool
    ),
    fmi3SetTime(time: f64),
    fmi3SetContinuousStates(states: *const f64, n: usize),
    fmi3GetContinuousStateDerivatives(derivatives: *mut f64, n: usize),
    fmi3GetEventIndicators(indicators: *mut f64, n: usize),
    fmi3GetContinuousStates(states: *mut f64, n: usize),
    fmi3GetNominalsOfContinuousStates(nominals: *mut f64, n: usize),
    fmi3GetNumberOfEventIndicators(n: *mut usize),
    fmi3GetNumberOfContinuousStates(n: *mut usize),
    fmi3GetOutputDerivatives(
        vrs: *const Vr,
        n_vrs: usize,
        orders: *const i32,
        values: *mut f64,
        n_values: usize
    ),
    fmi3ActivateModelPartition(clock_reference: Vr, activation_time: f64),
);
