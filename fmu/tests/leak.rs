//! `Reset`, `Terminate` and `FreeInstance` free everything: the bytes a counting
//! allocator sees live return to the same figure after every instantiate, initialise,
//! step, get/set/serialise state, reset, terminate, free cycle of the FMI 3.0 and 2.0
//! functions (called directly, as a master does). One test in this file: the allocator
//! counts the whole process.

use imps::fmi::instance::token;
use imps::fmi::Variables;
use imps::scene::Scene;
use imps_fmu::{fmi2, fmi3, Status};
use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::{c_void, CString};
use std::path::PathBuf;
use std::sync::atomic::{AtomicIsize, Ordering};

struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

// SAFETY: forwards to the system allocator, counting bytes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::SeqCst);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::SeqCst);
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LIVE.fetch_add(new as isize - l.size() as isize, Ordering::SeqCst);
        System.realloc(p, l, new)
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The coarse paper's case with a short relaxation, as the FMU's `resources/`.
fn resources() -> (PathBuf, CString) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let set: Vec<(String, String)> = [
        ("numerics.spacing", "0.02"),
        ("wall.correction.surface_iterations", "100"),
        ("wall.correction.volume_iterations", "100"),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    let scene = Scene::load(&root.join("cases/hydrostatic_circle.toml"), &set).unwrap();
    let vars = Variables::of(&scene).unwrap();
    let dir = std::env::temp_dir().join(format!("imps-fmu-leak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("case.toml"), &scene.text).unwrap();
    (dir, CString::new(token(&scene.text, &vars)).unwrap())
}

/// One FMI 3.0 cycle; returns the bytes live while the instance runs (with a saved state).
unsafe fn cycle3(resources: &CString, token: &CString, radius_input: u32) -> isize {
    let name = c"leak3";
    let inst = fmi3::fmi3InstantiateCoSimulation(
        name.as_ptr(),
        token.as_ptr(),
        resources.as_ptr(),
        false,
        false,
        false,
        false,
        std::ptr::null(),
        0,
        std::ptr::null_mut(),
        None,
        std::ptr::null_mut(),
    );
    assert!(!inst.is_null());
    ok(fmi3::fmi3EnterInitializationMode(
        inst, false, 0.0, 0.0, false, 0.0,
    ));
    ok(fmi3::fmi3ExitInitializationMode(inst));
    let h = 0.03;
    let (mut a, mut b, mut c, mut t) = (false, false, false, 0.0);
    ok(fmi3::fmi3DoStep(
        inst, 0.0, h, false, &mut a, &mut b, &mut c, &mut t,
    ));
    let mut state: *mut c_void = std::ptr::null_mut();
    ok(fmi3::fmi3GetFMUState(inst, &mut state));
    let v = 0.401;
    ok(fmi3::fmi3SetFloat64(inst, &radius_input, 1, &v, 1));
    ok(fmi3::fmi3DoStep(
        inst, h, h, false, &mut a, &mut b, &mut c, &mut t,
    ));
    ok(fmi3::fmi3SetFMUState(inst, state));
    let mut size = 0;
    ok(fmi3::fmi3SerializedFMUStateSize(inst, state, &mut size));
    let mut bytes = vec![0u8; size];
    ok(fmi3::fmi3SerializeFMUState(
        inst,
        state,
        bytes.as_mut_ptr(),
        size,
    ));
    let mut back: *mut c_void = std::ptr::null_mut();
    ok(fmi3::fmi3DeserializeFMUState(
        inst,
        bytes.as_ptr(),
        size,
        &mut back,
    ));
    ok(fmi3::fmi3SetFMUState(inst, back));
    let running = LIVE.load(Ordering::SeqCst);
    ok(fmi3::fmi3FreeFMUState(inst, &mut back));
    ok(fmi3::fmi3FreeFMUState(inst, &mut state));
    // A refused call leaves nothing behind either.
    let bad = f64::NAN;
    assert_eq!(
        fmi3::fmi3SetFloat64(inst, &radius_input, 1, &bad, 1),
        Status::Error
    );
    ok(fmi3::fmi3Reset(inst));
    ok(fmi3::fmi3EnterInitializationMode(
        inst, false, 0.0, 0.0, false, 0.0,
    ));
    ok(fmi3::fmi3ExitInitializationMode(inst));
    ok(fmi3::fmi3DoStep(
        inst, 0.0, h, false, &mut a, &mut b, &mut c, &mut t,
    ));
    ok(fmi3::fmi3Terminate(inst));
    fmi3::fmi3FreeInstance(inst);
    running
}

unsafe fn cycle2(uri: &CString, token: &CString) {
    let name = c"leak2";
    let callbacks = fmi2::CallbackFunctions {
        logger: None,
        allocate_memory: std::ptr::null_mut(),
        free_memory: std::ptr::null_mut(),
        step_finished: std::ptr::null_mut(),
        component_environment: std::ptr::null_mut(),
    };
    let c = fmi2::fmi2Instantiate(
        name.as_ptr(),
        1,
        token.as_ptr(),
        uri.as_ptr(),
        &callbacks,
        0,
        0,
    );
    assert!(!c.is_null());
    ok(fmi2::fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
    ok(fmi2::fmi2EnterInitializationMode(c));
    ok(fmi2::fmi2ExitInitializationMode(c));
    ok(fmi2::fmi2DoStep(c, 0.0, 0.03, 1));
    let mut state: *mut c_void = std::ptr::null_mut();
    ok(fmi2::fmi2GetFMUstate(c, &mut state));
    ok(fmi2::fmi2GetFMUstate(c, &mut state));
    ok(fmi2::fmi2SetFMUstate(c, state));
    ok(fmi2::fmi2FreeFMUstate(c, &mut state));
    ok(fmi2::fmi2Terminate(c));
    fmi2::fmi2FreeInstance(c);
}

fn ok(s: Status) {
    assert_eq!(s, Status::Ok, "a call failed");
}

#[test]
fn cycles_free_everything() {
    let (dir, token) = resources();
    let path = CString::new(format!("{}/", dir.display())).unwrap();
    let uri = CString::new(format!("file://{}", dir.display())).unwrap();
    let vars = {
        let text = std::fs::read_to_string(dir.join("case.toml")).unwrap();
        Variables::of(&Scene::parse(&text, "case.toml", "case", &[]).unwrap()).unwrap()
    };
    let radius_input = vars.reference("input.radius").unwrap();
    let mut live = Vec::new();
    let mut running = 0;
    for _ in 0..10 {
        unsafe {
            running = cycle3(&path, &token, radius_input);
            cycle2(&uri, &token);
        }
        std::thread::sleep(std::time::Duration::from_millis(300));
        live.push(LIVE.load(Ordering::SeqCst));
    }
    let _ = std::fs::remove_dir_all(&dir);
    let instance = running - live[9];
    eprintln!("live bytes after each cycle: {live:?}; an instance with two states: {instance}");
    // The first cycles leave lazily made process-wide tables behind (std's, the thread
    // pool's). After them a cycle leaves nothing of its own; the thread pool's work queues
    // are freed through a process-wide epoch collector that frees some of them a few
    // cycles later (a few KB that come and go). A leaked instance, state or grid would be
    // an instance's size per cycle.
    let growth = live[9] - live[2];
    assert!(instance > 100_000, "an instance takes {instance} bytes");
    assert!(
        growth < instance / 20,
        "live bytes grew by {growth} over seven cycles (an instance is {instance}): {live:?}"
    );
}
