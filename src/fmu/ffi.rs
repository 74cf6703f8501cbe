//! The FMI 2.0 and 3.0 C interfaces, loaded with `libloading`: the functions kairos calls,
//! each looked up by name before anything is called (a missing one is an error naming it, not
//! a crash), and an [`Instance`] that wraps one FMU instance behind version-independent calls.
//!
//! Types follow the standard headers (`fmi2FunctionTypes.h`, `fmi3FunctionTypes.h`):
//! `fmi2Boolean` is a C `int`, `fmi3Boolean` a C `bool`; value references are `unsigned int`
//! (FMI 2) and `uint32_t` (FMI 3); statuses are C enums (`int`), 0 = OK, 1 = Warning,
//! 2 = Discard, 3 = Error, 4 = Fatal. Warning is accepted; anything above it is an error.

use std::ffi::{CString, c_char, c_int, c_uint, c_void};
use std::path::{Path, PathBuf};

use libloading::Library;

/// The FMI major version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    /// FMI 2.0.
    V2,
    /// FMI 3.0.
    V3,
}

/// The interface of an instance.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Model Exchange: kairos integrates the continuous states.
    ModelExchange,
    /// Co-Simulation: the FMU integrates itself between communication points.
    CoSimulation,
}

impl Mode {
    /// The name used in scenario files.
    pub fn name(self) -> &'static str {
        match self {
            Mode::ModelExchange => "model_exchange",
            Mode::CoSimulation => "co_simulation",
        }
    }
}

/// Why an FMU binary could not be loaded ([`Binary::load`]).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The shared library does not load.
    #[error("the binary {} does not load: {source}", .path.display())]
    DoesNotLoad {
        /// The library.
        path: PathBuf,
        /// The loader's error.
        source: libloading::Error,
    },
    /// A function the mode needs is not exported (the first missing one).
    #[error(
        "the binary {} does not export `{name}`, which {} needs",
        .path.display(),
        .mode.name()
    )]
    MissingSymbol {
        /// The library.
        path: PathBuf,
        /// The C name of the function.
        name: &'static str,
        /// The mode that needs it.
        mode: Mode,
    },
    /// `fmi2GetVersion` / `fmi3GetVersion` disagrees with `modelDescription.xml`.
    #[error(
        "the binary {} reports FMI version `{got}`; modelDescription.xml declares {declared}",
        .path.display()
    )]
    Version {
        /// The library.
        path: PathBuf,
        /// What the binary reports (at most 32 characters).
        got: String,
        /// The major version declared: "2" or "3".
        declared: &'static str,
    },
}

/// An FMI status above Warning.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// 2.
    Discard,
    /// 3.
    Error,
    /// 4.
    Fatal,
    /// Not a status of the standard.
    Unknown(c_int),
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Status::Discard => f.write_str("Discard"),
            Status::Error => f.write_str("Error"),
            Status::Fatal => f.write_str("Fatal"),
            Status::Unknown(s) => write!(f, "the unknown status {s}"),
        }
    }
}

/// Why a call into an FMU instance failed.
#[derive(Debug, Clone, thiserror::Error)]
pub enum CallError {
    /// A function returned a status above Warning.
    #[error("{function} returned {status}")]
    Status {
        /// The C name of the function.
        function: &'static str,
        /// What it returned.
        status: Status,
    },
    /// The instantiate function returned a null instance.
    #[error("the FMU's instantiate function returned no instance")]
    NoInstance,
    /// A Model Exchange call on a Co-Simulation instance.
    #[error("not a Model Exchange instance")]
    NotModelExchange,
    /// A Co-Simulation call on a Model Exchange instance.
    #[error("not a Co-Simulation instance")]
    NotCoSimulation,
    /// The event-mode iteration still asked for new discrete states after the last round.
    #[error("the event iteration did not converge in {rounds} rounds")]
    EventIteration {
        /// [`super::MAX_EVENT_ITERATIONS`].
        rounds: usize,
    },
    /// `fmi3DoStep` stopped before the end of the step (kairos allows no early return).
    #[error("fmi3DoStep returned early at t = {last} s, which kairos did not allow")]
    EarlyReturn {
        /// The time it stopped at (s).
        last: f64,
    },
}

type Comp = *mut c_void;
type St = c_int;

/// `fmi2CallbackFunctions`.
#[repr(C)]
struct Fmi2Callbacks {
    logger: unsafe extern "C" fn(*mut c_void, *const c_char, St, *const c_char, *const c_char),
    allocate: unsafe extern "C" fn(usize, usize) -> *mut c_void,
    free: unsafe extern "C" fn(*mut c_void),
    step_finished: Option<unsafe extern "C" fn(*mut c_void, St)>,
    env: *mut c_void,
}

/// `fmi2EventInfo`.
#[repr(C)]
#[derive(Default)]
struct Fmi2EventInfo {
    new_discrete_states_needed: c_int,
    terminate_simulation: c_int,
    nominals_changed: c_int,
    values_changed: c_int,
    next_event_time_defined: c_int,
    next_event_time: f64,
}

unsafe extern "C" {
    fn calloc(n: usize, size: usize) -> *mut c_void;
    fn free(p: *mut c_void);
}

/// The FMI 2 logger. The standard declares it variadic (a printf format and its arguments);
/// kairos writes no FMU messages (outputs stay deterministic and free of FMU chatter), so it
/// reads none of its arguments: the fixed ones arrive in the same registers either way.
unsafe extern "C" fn fmi2_logger(
    _env: *mut c_void,
    _name: *const c_char,
    _status: St,
    _category: *const c_char,
    _message: *const c_char,
) {
}

/// The FMI 3 logger: messages are dropped, as for FMI 2.
unsafe extern "C" fn fmi3_logger(
    _env: *mut c_void,
    _status: St,
    _category: *const c_char,
    _message: *const c_char,
) {
}

/// Declares a table of C functions, each loaded by its symbol name.
macro_rules! api {
    ($table:ident { $($field:ident : $sym:literal => fn($($arg:ty),*) $(-> $ret:ty)?;)* }) => {
        #[allow(non_snake_case)]
        struct $table {
            $($field: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }
        impl $table {
            /// Every symbol of the table; the first missing one is the error.
            fn load(lib: &Library) -> Result<$table, &'static str> {
                Ok($table {
                    $($field: unsafe {
                        *lib.get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(
                            concat!($sym, "\0").as_bytes(),
                        )
                        .map_err(|_| $sym)?
                    },)*
                })
            }
        }
    };
}

api!(Fmi2Common {
    get_version: "fmi2GetVersion" => fn() -> *const c_char;
    instantiate: "fmi2Instantiate" => fn(*const c_char, c_int, *const c_char, *const c_char, *const Fmi2Callbacks, c_int, c_int) -> Comp;
    free_instance: "fmi2FreeInstance" => fn(Comp);
    setup_experiment: "fmi2SetupExperiment" => fn(Comp, c_int, f64, f64, c_int, f64) -> St;
    enter_init: "fmi2EnterInitializationMode" => fn(Comp) -> St;
    exit_init: "fmi2ExitInitializationMode" => fn(Comp) -> St;
    terminate: "fmi2Terminate" => fn(Comp) -> St;
    get_real: "fmi2GetReal" => fn(Comp, *const c_uint, usize, *mut f64) -> St;
    set_real: "fmi2SetReal" => fn(Comp, *const c_uint, usize, *const f64) -> St;
});

api!(Fmi2Me {
    enter_event_mode: "fmi2EnterEventMode" => fn(Comp) -> St;
    new_discrete_states: "fmi2NewDiscreteStates" => fn(Comp, *mut Fmi2EventInfo) -> St;
    enter_continuous: "fmi2EnterContinuousTimeMode" => fn(Comp) -> St;
    completed_step: "fmi2CompletedIntegratorStep" => fn(Comp, c_int, *mut c_int, *mut c_int) -> St;
    set_time: "fmi2SetTime" => fn(Comp, f64) -> St;
    set_states: "fmi2SetContinuousStates" => fn(Comp, *const f64, usize) -> St;
    get_derivatives: "fmi2GetDerivatives" => fn(Comp, *mut f64, usize) -> St;
    get_indicators: "fmi2GetEventIndicators" => fn(Comp, *mut f64, usize) -> St;
    get_states: "fmi2GetContinuousStates" => fn(Comp, *mut f64, usize) -> St;
});

api!(Fmi2Cs {
    do_step: "fmi2DoStep" => fn(Comp, f64, f64, c_int) -> St;
});

api!(Fmi3Common {
    get_version: "fmi3GetVersion" => fn() -> *const c_char;
    free_instance: "fmi3FreeInstance" => fn(Comp);
    enter_init: "fmi3EnterInitializationMode" => fn(Comp, bool, f64, f64, bool, f64) -> St;
    exit_init: "fmi3ExitInitializationMode" => fn(Comp) -> St;
    terminate: "fmi3Terminate" => fn(Comp) -> St;
    get_f64: "fmi3GetFloat64" => fn(Comp, *const u32, usize, *mut f64, usize) -> St;
    set_f64: "fmi3SetFloat64" => fn(Comp, *const u32, usize, *const f64, usize) -> St;
});

api!(Fmi3Me {
    instantiate: "fmi3InstantiateModelExchange" => fn(*const c_char, *const c_char, *const c_char, bool, bool, *mut c_void, Option<unsafe extern "C" fn(*mut c_void, St, *const c_char, *const c_char)>) -> Comp;
    enter_event_mode: "fmi3EnterEventMode" => fn(Comp) -> St;
    update_discrete: "fmi3UpdateDiscreteStates" => fn(Comp, *mut bool, *mut bool, *mut bool, *mut bool, *mut bool, *mut f64) -> St;
    enter_continuous: "fmi3EnterContinuousTimeMode" => fn(Comp) -> St;
    completed_step: "fmi3CompletedIntegratorStep" => fn(Comp, bool, *mut bool, *mut bool) -> St;
    set_time: "fmi3SetTime" => fn(Comp, f64) -> St;
    set_states: "fmi3SetContinuousStates" => fn(Comp, *const f64, usize) -> St;
    get_derivatives: "fmi3GetContinuousStateDerivatives" => fn(Comp, *mut f64, usize) -> St;
    get_indicators: "fmi3GetEventIndicators" => fn(Comp, *mut f64, usize) -> St;
    get_states: "fmi3GetContinuousStates" => fn(Comp, *mut f64, usize) -> St;
});

type IntermediateUpdate =
    Option<unsafe extern "C" fn(*mut c_void, f64, bool, bool, bool, bool, *mut bool, *mut f64)>;

api!(Fmi3Cs {
    instantiate: "fmi3InstantiateCoSimulation" => fn(*const c_char, *const c_char, *const c_char, bool, bool, bool, bool, *const u32, usize, *mut c_void, Option<unsafe extern "C" fn(*mut c_void, St, *const c_char, *const c_char)>, IntermediateUpdate) -> Comp;
    do_step: "fmi3DoStep" => fn(Comp, f64, f64, bool, *mut bool, *mut bool, *mut bool, *mut f64) -> St;
});

enum Tables {
    V2(Fmi2Common, Option<Fmi2Me>, Option<Fmi2Cs>),
    V3(Fmi3Common, Option<Fmi3Me>, Option<Fmi3Cs>),
}

/// A loaded FMU binary with the functions of one mode, all present.
pub struct Binary {
    tables: Tables,
    mode: Mode,
    // Dropped last: the function pointers above point into it.
    _lib: Library,
}

impl std::fmt::Debug for Binary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Binary").field("mode", &self.mode).finish()
    }
}

impl Binary {
    /// Loads the shared library at `path` and looks up every function `mode` needs for an FMU
    /// of `version`. Errors: the library does not load, or the name of the first missing
    /// function.
    pub fn load(path: &Path, version: FmiVersion, mode: Mode) -> Result<Binary, LoadError> {
        // SAFETY: loading an FMU runs its initialisers; running the FMU is the point.
        let lib = unsafe { Library::new(path) }.map_err(|source| LoadError::DoesNotLoad {
            path: path.to_path_buf(),
            source,
        })?;
        let missing = |name: &'static str| LoadError::MissingSymbol {
            path: path.to_path_buf(),
            name,
            mode,
        };
        let tables = match version {
            FmiVersion::V2 => {
                let c = Fmi2Common::load(&lib).map_err(missing)?;
                let (me, cs) = match mode {
                    Mode::ModelExchange => (Some(Fmi2Me::load(&lib).map_err(missing)?), None),
                    Mode::CoSimulation => (None, Some(Fmi2Cs::load(&lib).map_err(missing)?)),
                };
                Tables::V2(c, me, cs)
            }
            FmiVersion::V3 => {
                let c = Fmi3Common::load(&lib).map_err(missing)?;
                let (me, cs) = match mode {
                    Mode::ModelExchange => (Some(Fmi3Me::load(&lib).map_err(missing)?), None),
                    Mode::CoSimulation => (None, Some(Fmi3Cs::load(&lib).map_err(missing)?)),
                };
                Tables::V3(c, me, cs)
            }
        };
        let b = Binary {
            tables,
            mode,
            _lib: lib,
        };
        let want = match version {
            FmiVersion::V2 => "2.",
            FmiVersion::V3 => "3.",
        };
        let got = b.version_string();
        if !got.starts_with(want) {
            return Err(LoadError::Version {
                path: path.to_path_buf(),
                got,
                declared: &want[..1],
            });
        }
        Ok(b)
    }

    /// What `fmi2GetVersion` / `fmi3GetVersion` returns.
    fn version_string(&self) -> String {
        let p = match &self.tables {
            Tables::V2(c, ..) => unsafe { (c.get_version)() },
            Tables::V3(c, ..) => unsafe { (c.get_version)() },
        };
        if p.is_null() {
            return String::new();
        }
        // SAFETY: the standard returns a NUL-terminated static string.
        unsafe { std::ffi::CStr::from_ptr(p) }
            .to_string_lossy()
            .chars()
            .take(32)
            .collect()
    }
}

/// What the event-mode iteration ended with.
#[derive(Debug, Clone, Copy, Default)]
pub struct EventResult {
    /// The FMU asked to stop.
    pub terminate: bool,
    /// The continuous states changed (read them again).
    pub values_changed: bool,
    /// The next time event, if any.
    pub next_time: Option<f64>,
}

/// One FMU instance. Not `Send`: the FMI functions are called from the thread that made it.
pub struct Instance {
    bin: std::rc::Rc<Binary>,
    raw: Comp,
    initialized: bool,
    // Kept alive for the instance's life: FMI 2 FMUs may keep the pointer to the callbacks.
    _callbacks: Box<Fmi2Callbacks>,
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("mode", &self.bin.mode)
            .finish()
    }
}

fn status(function: &'static str, s: St) -> Result<(), CallError> {
    let status = match s {
        0 | 1 => return Ok(()),
        2 => Status::Discard,
        3 => Status::Error,
        4 => Status::Fatal,
        _ => Status::Unknown(s),
    };
    Err(CallError::Status { function, status })
}

fn cstr(s: &str) -> CString {
    CString::new(s.replace('\0', "")).unwrap_or_default()
}

impl Instance {
    /// Instantiates the binary: `token` is the GUID (FMI 2) or instantiation token (FMI 3),
    /// `resources` the FMU's extracted `resources` directory.
    pub fn new(
        bin: std::rc::Rc<Binary>,
        name: &str,
        token: &str,
        resources: &Path,
    ) -> Result<Instance, CallError> {
        let callbacks = Box::new(Fmi2Callbacks {
            logger: fmi2_logger,
            allocate: calloc,
            free,
            step_finished: None,
            env: std::ptr::null_mut(),
        });
        let name = cstr(name);
        let token = cstr(token);
        let raw = match &bin.tables {
            Tables::V2(c, ..) => {
                let uri = cstr(&format!("file://{}/", resources.display()));
                let kind = match bin.mode {
                    Mode::ModelExchange => 0,
                    Mode::CoSimulation => 1,
                };
                unsafe {
                    (c.instantiate)(
                        name.as_ptr(),
                        kind,
                        token.as_ptr(),
                        uri.as_ptr(),
                        &*callbacks,
                        0,
                        0,
                    )
                }
            }
            Tables::V3(_, me, cs) => {
                let path = cstr(&format!("{}/", resources.display()));
                match (me, cs) {
                    (Some(me), _) => unsafe {
                        (me.instantiate)(
                            name.as_ptr(),
                            token.as_ptr(),
                            path.as_ptr(),
                            false,
                            false,
                            std::ptr::null_mut(),
                            Some(fmi3_logger),
                        )
                    },
                    (_, Some(cs)) => unsafe {
                        (cs.instantiate)(
                            name.as_ptr(),
                            token.as_ptr(),
                            path.as_ptr(),
                            false,
                            false,
                            false,
                            false,
                            std::ptr::null(),
                            0,
                            std::ptr::null_mut(),
                            Some(fmi3_logger),
                            None,
                        )
                    },
                    _ => std::ptr::null_mut(),
                }
            }
        };
        if raw.is_null() {
            return Err(CallError::NoInstance);
        }
        Ok(Instance {
            bin,
            raw,
            initialized: false,
            _callbacks: callbacks,
        })
    }

    /// Sets the start values, runs the initialization mode at `t0` (with `tolerance` for
    /// Model Exchange) and, for Model Exchange, the first event iteration, then enters the
    /// continuous-time mode.
    pub fn initialize(
        &mut self,
        t0: f64,
        tolerance: Option<f64>,
        start: &[(u32, f64)],
    ) -> Result<EventResult, CallError> {
        let (vrs, vals): (Vec<u32>, Vec<f64>) = start.iter().copied().unzip();
        match &self.bin.tables {
            Tables::V2(c, ..) => {
                let (td, tol) = (tolerance.is_some() as c_int, tolerance.unwrap_or(0.0));
                status("fmi2SetupExperiment", unsafe {
                    (c.setup_experiment)(self.raw, td, tol, t0, 0, 0.0)
                })?;
                self.set_real(&vrs, &vals)?;
                status("fmi2EnterInitializationMode", unsafe {
                    (c.enter_init)(self.raw)
                })?;
                status("fmi2ExitInitializationMode", unsafe {
                    (c.exit_init)(self.raw)
                })?;
            }
            Tables::V3(c, ..) => {
                self.set_real(&vrs, &vals)?;
                status("fmi3EnterInitializationMode", unsafe {
                    (c.enter_init)(
                        self.raw,
                        tolerance.is_some(),
                        tolerance.unwrap_or(0.0),
                        t0,
                        false,
                        0.0,
                    )
                })?;
                status("fmi3ExitInitializationMode", unsafe {
                    (c.exit_init)(self.raw)
                })?;
            }
        }
        self.initialized = true;
        if self.bin.mode == Mode::ModelExchange {
            // FMI 2 ME and FMI 3 ME leave initialization in event mode.
            let r = self.event_iteration()?;
            self.enter_continuous()?;
            return Ok(r);
        }
        Ok(EventResult::default())
    }

    /// Sets real (Float64) variables.
    pub fn set_real(&self, vrs: &[u32], vals: &[f64]) -> Result<(), CallError> {
        debug_assert_eq!(vrs.len(), vals.len());
        if vrs.is_empty() {
            return Ok(());
        }
        match &self.bin.tables {
            Tables::V2(c, ..) => status("fmi2SetReal", unsafe {
                (c.set_real)(self.raw, vrs.as_ptr(), vrs.len(), vals.as_ptr())
            }),
            Tables::V3(c, ..) => status("fmi3SetFloat64", unsafe {
                (c.set_f64)(self.raw, vrs.as_ptr(), vrs.len(), vals.as_ptr(), vals.len())
            }),
        }
    }

    /// Reads real (Float64) variables into `out` (one entry per reference).
    pub fn get_real(&self, vrs: &[u32], out: &mut [f64]) -> Result<(), CallError> {
        debug_assert_eq!(vrs.len(), out.len());
        if vrs.is_empty() {
            return Ok(());
        }
        match &self.bin.tables {
            Tables::V2(c, ..) => status("fmi2GetReal", unsafe {
                (c.get_real)(self.raw, vrs.as_ptr(), vrs.len(), out.as_mut_ptr())
            }),
            Tables::V3(c, ..) => status("fmi3GetFloat64", unsafe {
                (c.get_f64)(
                    self.raw,
                    vrs.as_ptr(),
                    vrs.len(),
                    out.as_mut_ptr(),
                    out.len(),
                )
            }),
        }
    }

    /// Model Exchange: sets the time.
    pub fn set_time(&self, t: f64) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => {
                status("fmi2SetTime", unsafe { (m.set_time)(self.raw, t) })
            }
            Tables::V3(_, Some(m), _) => {
                status("fmi3SetTime", unsafe { (m.set_time)(self.raw, t) })
            }
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: sets the continuous states.
    pub fn set_states(&self, x: &[f64]) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2SetContinuousStates", unsafe {
                (m.set_states)(self.raw, x.as_ptr(), x.len())
            }),
            Tables::V3(_, Some(m), _) => status("fmi3SetContinuousStates", unsafe {
                (m.set_states)(self.raw, x.as_ptr(), x.len())
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: reads the continuous states.
    pub fn get_states(&self, x: &mut [f64]) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2GetContinuousStates", unsafe {
                (m.get_states)(self.raw, x.as_mut_ptr(), x.len())
            }),
            Tables::V3(_, Some(m), _) => status("fmi3GetContinuousStates", unsafe {
                (m.get_states)(self.raw, x.as_mut_ptr(), x.len())
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: the state derivatives at the time and states set.
    pub fn get_derivatives(&self, dx: &mut [f64]) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2GetDerivatives", unsafe {
                (m.get_derivatives)(self.raw, dx.as_mut_ptr(), dx.len())
            }),
            Tables::V3(_, Some(m), _) => status("fmi3GetContinuousStateDerivatives", unsafe {
                (m.get_derivatives)(self.raw, dx.as_mut_ptr(), dx.len())
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: the event indicators at the time and states set.
    pub fn get_indicators(&self, z: &mut [f64]) -> Result<(), CallError> {
        if z.is_empty() {
            return Ok(());
        }
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2GetEventIndicators", unsafe {
                (m.get_indicators)(self.raw, z.as_mut_ptr(), z.len())
            }),
            Tables::V3(_, Some(m), _) => status("fmi3GetEventIndicators", unsafe {
                (m.get_indicators)(self.raw, z.as_mut_ptr(), z.len())
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: an accepted step; `(enter event mode, terminate)`.
    pub fn completed_step(&self) -> Result<(bool, bool), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => {
                let (mut e, mut t) = (0, 0);
                status("fmi2CompletedIntegratorStep", unsafe {
                    (m.completed_step)(self.raw, 1, &mut e, &mut t)
                })?;
                Ok((e != 0, t != 0))
            }
            Tables::V3(_, Some(m), _) => {
                let (mut e, mut t) = (false, false);
                status("fmi3CompletedIntegratorStep", unsafe {
                    (m.completed_step)(self.raw, true, &mut e, &mut t)
                })?;
                Ok((e, t))
            }
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange: enters event mode.
    pub fn enter_event_mode(&self) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2EnterEventMode", unsafe {
                (m.enter_event_mode)(self.raw)
            }),
            Tables::V3(_, Some(m), _) => status("fmi3EnterEventMode", unsafe {
                (m.enter_event_mode)(self.raw)
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Model Exchange, in event mode: new discrete states until none is needed (at most
    /// [`super::MAX_EVENT_ITERATIONS`] rounds).
    pub fn event_iteration(&self) -> Result<EventResult, CallError> {
        let mut r = EventResult::default();
        for _ in 0..super::MAX_EVENT_ITERATIONS {
            let (needed, terminate, values, next) = match &self.bin.tables {
                Tables::V2(_, Some(m), _) => {
                    let mut ei = Fmi2EventInfo::default();
                    status("fmi2NewDiscreteStates", unsafe {
                        (m.new_discrete_states)(self.raw, &mut ei)
                    })?;
                    (
                        ei.new_discrete_states_needed != 0,
                        ei.terminate_simulation != 0,
                        ei.values_changed != 0,
                        (ei.next_event_time_defined != 0).then_some(ei.next_event_time),
                    )
                }
                Tables::V3(_, Some(m), _) => {
                    let (mut needed, mut term, mut nom, mut val, mut def) =
                        (false, false, false, false, false);
                    let mut next = 0.0;
                    status("fmi3UpdateDiscreteStates", unsafe {
                        (m.update_discrete)(
                            self.raw,
                            &mut needed,
                            &mut term,
                            &mut nom,
                            &mut val,
                            &mut def,
                            &mut next,
                        )
                    })?;
                    (needed, term, val, def.then_some(next))
                }
                _ => return Err(CallError::NotModelExchange),
            };
            r.terminate |= terminate;
            r.values_changed |= values;
            r.next_time = next;
            if !needed || terminate {
                return Ok(r);
            }
        }
        Err(CallError::EventIteration {
            rounds: super::MAX_EVENT_ITERATIONS,
        })
    }

    /// Model Exchange: enters continuous-time mode.
    pub fn enter_continuous(&self) -> Result<(), CallError> {
        match &self.bin.tables {
            Tables::V2(_, Some(m), _) => status("fmi2EnterContinuousTimeMode", unsafe {
                (m.enter_continuous)(self.raw)
            }),
            Tables::V3(_, Some(m), _) => status("fmi3EnterContinuousTimeMode", unsafe {
                (m.enter_continuous)(self.raw)
            }),
            _ => Err(CallError::NotModelExchange),
        }
    }

    /// Co-Simulation: one communication step from `t` of length `h`; true if the FMU asks
    /// to terminate.
    pub fn do_step(&self, t: f64, h: f64) -> Result<bool, CallError> {
        match &self.bin.tables {
            Tables::V2(_, _, Some(c)) => {
                status("fmi2DoStep", unsafe { (c.do_step)(self.raw, t, h, 1) })?;
                Ok(false)
            }
            Tables::V3(_, _, Some(c)) => {
                let (mut ev, mut term, mut early) = (false, false, false);
                let mut last = 0.0;
                status("fmi3DoStep", unsafe {
                    (c.do_step)(
                        self.raw, t, h, true, &mut ev, &mut term, &mut early, &mut last,
                    )
                })?;
                if early {
                    return Err(CallError::EarlyReturn { last });
                }
                Ok(term)
            }
            _ => Err(CallError::NotCoSimulation),
        }
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // Statuses are ignored: nothing can be done about a failing terminate at the end.
        unsafe {
            match &self.bin.tables {
                Tables::V2(c, ..) => {
                    if self.initialized {
                        (c.terminate)(self.raw);
                    }
                    (c.free_instance)(self.raw);
                }
                Tables::V3(c, ..) => {
                    if self.initialized {
                        (c.terminate)(self.raw);
                    }
                    (c.free_instance)(self.raw);
                }
            }
        }
    }
}
