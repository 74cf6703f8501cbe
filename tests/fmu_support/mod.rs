//! Test FMUs: the mass-spring-damper of `msd_model.h` as FMI 2.0 (`msd2.c`) and FMI 3.0
//! (`msd3.c`) FMUs offering Model Exchange and Co-Simulation, compiled with the C compiler the
//! `cc` crate finds (`-shared -fPIC`) and zipped with the `zip` crate. Every function the
//! standard defines is exported: those kairos calls are implemented against the standard
//! headers (`headers/`, BSD-2-Clause, from the FMI standard), the others are stubs returning
//! an error status, written here into `stubs.c` (a separate file without the headers, so each
//! stub needs no signature: it is never called). A variant can hide exported functions
//! (`omit`, by a linker version script) or break the archive, for the bad-FMU tests.
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Every function of the FMI 2.0 standard (`fmi2Functions.h`).
pub const FMI2_FUNCTIONS: &[&str] = &[
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2GetInteger",
    "fmi2GetBoolean",
    "fmi2GetString",
    "fmi2SetReal",
    "fmi2SetInteger",
    "fmi2SetBoolean",
    "fmi2SetString",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative",
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
    "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives",
    "fmi2DoStep",
    "fmi2CancelStep",
    "fmi2GetStatus",
    "fmi2GetRealStatus",
    "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus",
    "fmi2GetStringStatus",
];

/// The FMI 2.0 functions `msd2.c` implements.
const FMI2_IMPLEMENTED: &[&str] = &[
    "fmi2GetTypesPlatform",
    "fmi2GetVersion",
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "fmi2FreeInstance",
    "fmi2SetupExperiment",
    "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2Reset",
    "fmi2GetReal",
    "fmi2SetReal",
    "fmi2EnterEventMode",
    "fmi2NewDiscreteStates",
    "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep",
    "fmi2SetTime",
    "fmi2SetContinuousStates",
    "fmi2GetDerivatives",
    "fmi2GetEventIndicators",
    "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates",
    "fmi2DoStep",
];

/// Every function of the FMI 3.0 standard (`fmi3Functions.h`).
pub const FMI3_FUNCTIONS: &[&str] = &[
    "fmi3GetVersion",
    "fmi3SetDebugLogging",
    "fmi3InstantiateModelExchange",
    "fmi3InstantiateCoSimulation",
    "fmi3InstantiateScheduledExecution",
    "fmi3FreeInstance",
    "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode",
    "fmi3EnterEventMode",
    "fmi3Terminate",
    "fmi3Reset",
    "fmi3GetFloat32",
    "fmi3GetFloat64",
    "fmi3GetInt8",
    "fmi3GetUInt8",
    "fmi3GetInt16",
    "fmi3GetUInt16",
    "fmi3GetInt32",
    "fmi3GetUInt32",
    "fmi3GetInt64",
    "fmi3GetUInt64",
    "fmi3GetBoolean",
    "fmi3GetString",
    "fmi3GetBinary",
    "fmi3GetClock",
    "fmi3SetFloat32",
    "fmi3SetFloat64",
    "fmi3SetInt8",
    "fmi3SetUInt8",
    "fmi3SetInt16",
    "fmi3SetUInt16",
    "fmi3SetInt32",
    "fmi3SetUInt32",
    "fmi3SetInt64",
    "fmi3SetUInt64",
    "fmi3SetBoolean",
    "fmi3SetString",
    "fmi3SetBinary",
    "fmi3SetClock",
    "fmi3GetNumberOfVariableDependencies",
    "fmi3GetVariableDependencies",
    "fmi3GetFMUState",
    "fmi3SetFMUState",
    "fmi3FreeFMUState",
    "fmi3SerializedFMUStateSize",
    "fmi3SerializeFMUState",
    "fmi3DeserializeFMUState",
    "fmi3GetDirectionalDerivative",
    "fmi3GetAdjointDerivative",
    "fmi3EnterConfigurationMode",
    "fmi3ExitConfigurationMode",
    "fmi3GetIntervalDecimal",
    "fmi3GetIntervalFraction",
    "fmi3GetShiftDecimal",
    "fmi3GetShiftFraction",
    "fmi3SetIntervalDecimal",
    "fmi3SetIntervalFraction",
    "fmi3SetShiftDecimal",
    "fmi3SetShiftFraction",
    "fmi3EvaluateDiscreteStates",
    "fmi3UpdateDiscreteStates",
    "fmi3EnterContinuousTimeMode",
    "fmi3CompletedIntegratorStep",
    "fmi3SetTime",
    "fmi3SetContinuousStates",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3GetContinuousStates",
    "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators",
    "fmi3GetNumberOfContinuousStates",
    "fmi3EnterStepMode",
    "fmi3GetOutputDerivatives",
    "fmi3DoStep",
    "fmi3ActivateModelPartition",
];

/// The FMI 3.0 functions `msd3.c` implements.
const FMI3_IMPLEMENTED: &[&str] = &[
    "fmi3GetVersion",
    "fmi3SetDebugLogging",
    "fmi3InstantiateModelExchange",
    "fmi3InstantiateCoSimulation",
    "fmi3FreeInstance",
    "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode",
    "fmi3EnterEventMode",
    "fmi3Terminate",
    "fmi3Reset",
    "fmi3GetFloat64",
    "fmi3SetFloat64",
    "fmi3UpdateDiscreteStates",
    "fmi3EnterContinuousTimeMode",
    "fmi3CompletedIntegratorStep",
    "fmi3SetTime",
    "fmi3SetContinuousStates",
    "fmi3GetContinuousStateDerivatives",
    "fmi3GetEventIndicators",
    "fmi3GetContinuousStates",
    "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators",
    "fmi3GetNumberOfContinuousStates",
    "fmi3EnterStepMode",
    "fmi3DoStep",
];

/// The model's parameters as the FMU starts them (m, k, c).
pub const M: f64 = 1.0;
pub const K: f64 = 4.0;
pub const C: f64 = 0.4;

/// How to build a test FMU.
#[derive(Clone, Debug)]
pub struct Variant {
    /// 2 or 3.
    pub version: u8,
    /// Exported functions to hide.
    pub omit: Vec<&'static str>,
    /// `fmiVersion` to write instead of the version's own.
    pub fmi_version_text: Option<String>,
    /// Leave `modelDescription.xml` out.
    pub no_model_description: bool,
    /// Leave the binary out.
    pub no_binary: bool,
    /// An extra archive entry (name, content).
    pub extra: Option<(String, Vec<u8>)>,
}

impl Variant {
    /// The good FMU of FMI `version`.
    pub fn good(version: u8) -> Variant {
        Variant {
            version,
            omit: Vec::new(),
            fmi_version_text: None,
            no_model_description: false,
            no_binary: false,
            extra: None,
        }
    }
}

fn support_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fmu_support")
}

/// The platform folder of the binary.
pub fn platform(version: u8) -> &'static str {
    if version == 2 {
        "linux64"
    } else {
        "x86_64-linux"
    }
}

/// Compiles the shared library of `v` in `work`; returns its path.
pub fn compile(work: &Path, v: &Variant) -> PathBuf {
    let (all, implemented, src) = if v.version == 2 {
        (FMI2_FUNCTIONS, FMI2_IMPLEMENTED, "msd2.c")
    } else {
        (FMI3_FUNCTIONS, FMI3_IMPLEMENTED, "msd3.c")
    };
    let mut stubs = String::from(
        "/* Stubs of the FMI functions the test model does not implement: never called by kairos,\n \
         * exported so that the binary has every function of the standard. Each returns the\n \
         * error status (3). */\n",
    );
    for f in all.iter().filter(|f| !implemented.contains(f)) {
        stubs.push_str(&format!("int {f}(void) {{ return 3; }}\n"));
    }
    std::fs::write(work.join("stubs.c"), stubs).unwrap();
    let exported: Vec<&str> = all
        .iter()
        .copied()
        .filter(|f| !v.omit.contains(f))
        .collect();
    std::fs::write(
        work.join("exports.map"),
        format!("{{ global: {}; local: *; }};\n", exported.join("; ")),
    )
    .unwrap();
    let out = work.join("msd.so");
    let triple = format!("{}-unknown-linux-gnu", std::env::consts::ARCH);
    let compiler = cc::Build::new()
        .opt_level(2)
        .cargo_metadata(false)
        .cargo_warnings(false)
        .target(&triple)
        .host(&triple)
        .get_compiler();
    let d = support_dir();
    let st = Command::new(compiler.path())
        .args([
            "-shared",
            "-fPIC",
            "-O2",
            "-ffp-contract=off",
            "-std=c99",
            "-Wall",
        ])
        .arg(format!("-I{}", d.join("headers").display()))
        .arg(d.join(src))
        .arg(work.join("stubs.c"))
        .arg(format!(
            "-Wl,--version-script={}",
            work.join("exports.map").display()
        ))
        .arg("-o")
        .arg(&out)
        .arg("-lm")
        .status()
        .expect("the C compiler runs");
    assert!(st.success(), "the test FMU compiles");
    out
}

/// `modelDescription.xml` of FMI `version`.
pub fn model_description(version: u8, fmi_version_text: Option<&str>) -> String {
    if version == 2 {
        let fv = fmi_version_text.unwrap_or("2.0");
        let var = |name: &str, vr: u32, caus: &str, var: &str, init: &str, real: &str| {
            format!(
                "    <ScalarVariable name=\"{name}\" valueReference=\"{vr}\" causality=\"{caus}\" variability=\"{var}\"{init}>{real}</ScalarVariable>\n"
            )
        };
        let mut s = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription fmiVersion=\"{fv}\" modelName=\"msd\" guid=\"{{8c4e810f-3df3-4a00-8276-176fa3c9f000}}\" numberOfEventIndicators=\"1\">\n  <ModelExchange modelIdentifier=\"msd\"/>\n  <CoSimulation modelIdentifier=\"msd\" canHandleVariableCommunicationStepSize=\"true\"/>\n  <ModelVariables>\n"
        );
        let ex = " initial=\"exact\"";
        s += &var("x", 0, "output", "continuous", ex, "<Real start=\"0\"/>");
        s += &var("v", 1, "output", "continuous", ex, "<Real start=\"0\"/>");
        s += &var(
            "der(x)",
            2,
            "local",
            "continuous",
            "",
            "<Real derivative=\"1\"/>",
        );
        s += &var(
            "der(v)",
            3,
            "local",
            "continuous",
            "",
            "<Real derivative=\"2\"/>",
        );
        s += &var("F", 4, "input", "continuous", "", "<Real start=\"0\"/>");
        s += &var("m", 5, "parameter", "fixed", ex, "<Real start=\"1\"/>");
        s += &var("k", 6, "parameter", "fixed", ex, "<Real start=\"4\"/>");
        s += &var("c", 7, "parameter", "fixed", ex, "<Real start=\"0.4\"/>");
        s += &var(
            "crossings",
            8,
            "output",
            "discrete",
            ex,
            "<Real start=\"0\"/>",
        );
        s += &var(
            "t_event",
            9,
            "output",
            "discrete",
            ex,
            "<Real start=\"-1\"/>",
        );
        s += &var(
            "label",
            10,
            "parameter",
            "fixed",
            "",
            "<String start=\"msd\"/>",
        );
        s += "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n      <Unknown index=\"1\"/>\n      <Unknown index=\"2\"/>\n      <Unknown index=\"9\"/>\n      <Unknown index=\"10\"/>\n    </Outputs>\n    <Derivatives>\n      <Unknown index=\"3\"/>\n      <Unknown index=\"4\"/>\n    </Derivatives>\n  </ModelStructure>\n</fmiModelDescription>\n";
        s
    } else {
        let fv = fmi_version_text.unwrap_or("3.0");
        let var = |name: &str, vr: u32, caus: &str, var: &str, extra: &str| {
            format!(
                "    <Float64 name=\"{name}\" valueReference=\"{vr}\" causality=\"{caus}\" variability=\"{var}\"{extra}/>\n"
            )
        };
        let mut s = format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<fmiModelDescription fmiVersion=\"{fv}\" modelName=\"msd\" instantiationToken=\"{{8c4e810f-3df3-4a00-8276-176fa3c9f003}}\">\n  <ModelExchange modelIdentifier=\"msd\"/>\n  <CoSimulation modelIdentifier=\"msd\" canHandleVariableCommunicationStepSize=\"true\"/>\n  <ModelVariables>\n"
        );
        s += &var("time", 10, "independent", "continuous", "");
        s += &var(
            "x",
            0,
            "output",
            "continuous",
            " initial=\"exact\" start=\"0\"",
        );
        s += &var(
            "v",
            1,
            "output",
            "continuous",
            " initial=\"exact\" start=\"0\"",
        );
        s += &var("der(x)", 2, "local", "continuous", " derivative=\"0\"");
        s += &var("der(v)", 3, "local", "continuous", " derivative=\"1\"");
        s += &var("F", 4, "input", "continuous", " start=\"0\"");
        s += &var(
            "m",
            5,
            "parameter",
            "fixed",
            " initial=\"exact\" start=\"1\"",
        );
        s += &var(
            "k",
            6,
            "parameter",
            "fixed",
            " initial=\"exact\" start=\"4\"",
        );
        s += &var(
            "c",
            7,
            "parameter",
            "fixed",
            " initial=\"exact\" start=\"0.4\"",
        );
        s += &var(
            "crossings",
            8,
            "output",
            "discrete",
            " initial=\"exact\" start=\"0\"",
        );
        s += &var(
            "t_event",
            9,
            "output",
            "discrete",
            " initial=\"exact\" start=\"-1\"",
        );
        s += "    <String name=\"label\" valueReference=\"11\" causality=\"parameter\" variability=\"fixed\"><Start value=\"msd\"/></String>\n";
        s += "  </ModelVariables>\n  <ModelStructure>\n    <Output valueReference=\"0\"/>\n    <Output valueReference=\"1\"/>\n    <Output valueReference=\"8\"/>\n    <Output valueReference=\"9\"/>\n    <ContinuousStateDerivative valueReference=\"2\"/>\n    <ContinuousStateDerivative valueReference=\"3\"/>\n    <EventIndicator valueReference=\"0\"/>\n  </ModelStructure>\n</fmiModelDescription>\n";
        s
    }
}

/// Builds the FMU `v` at `out` (`work` holds the build files).
pub fn build(work: &Path, out: &Path, v: &Variant) {
    std::fs::create_dir_all(work).unwrap();
    let lib = compile(work, v);
    let f = std::fs::File::create(out).unwrap();
    let mut z = zip::ZipWriter::new(f);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    if !v.no_model_description {
        z.start_file("modelDescription.xml", opts).unwrap();
        z.write_all(model_description(v.version, v.fmi_version_text.as_deref()).as_bytes())
            .unwrap();
    }
    if !v.no_binary {
        z.start_file(format!("binaries/{}/msd.so", platform(v.version)), opts)
            .unwrap();
        z.write_all(&std::fs::read(lib).unwrap()).unwrap();
    }
    z.start_file("resources/readme.txt", opts).unwrap();
    z.write_all(b"test resources\n").unwrap();
    if let Some((name, data)) = &v.extra {
        z.start_file(name.as_str(), opts).unwrap();
        z.write_all(data).unwrap();
    }
    z.finish().unwrap();
}
