//! Parse + validate any bytes as a URDF robot description: never a panic, a stack overflow or
//! an unbounded allocation, and every error names the input (`<string>`). An accepted robot's
//! mass matrix at q = 0 is computed too (it must not panic). Seed the corpus with
//! `scenarios/robots/*.urdf`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(xml) = std::str::from_utf8(data) else {
        return;
    };
    match kairos::dynamics::Chain::from_urdf_str(xml) {
        Ok(chain) => {
            let q = nalgebra::DVector::zeros(chain.dof());
            let m = chain.mass_matrix(&q);
            assert_eq!(m.nrows(), chain.dof());
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("<string>"), "an error without the file: {msg}");
        }
    }
});
